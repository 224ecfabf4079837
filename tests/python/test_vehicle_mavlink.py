"""End-to-end tests of the vehicle (docs/autopilot-mavlink.md): the real `sitl serve` and `autopilot` binaries on
free ports, pymavlink (and MAVProxy) talking to it over real UDP. The plant runs at --speed 1,
so vehicle time and wall time agree; timing assertions read vehicle time (time_boot_ms)."""

import hashlib
import math
import os
import pathlib
import random
import select
import socket
import subprocess
import sys
import time
import tty

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)
from conftest import free_tcp_port, free_udp_port  # noqa: E402
from kestrel import GCS_SYSID, Vehicle, arm_guided, attitude_target, climb, command, read_param, set_param, wait_for  # noqa: E402,F401

@pytest.fixture
def vehicle(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path)
    yield v
    v.close()


def test_heartbeat_identity_and_first_packet_is_mavlink2(vehicle):
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.settimeout(0.5)
    # A MAVLink 1 GCS heartbeat: v1 is accepted, and it makes the vehicle learn our address.
    v1 = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.link_port}", source_system=GCS_SYSID)
    v1.mav = mavutil.mavlink.MAVLink(None, srcSystem=GCS_SYSID)
    buf = v1.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(v1.mav, force_mavlink1=True)
    assert buf[0] == 0xFE
    deadline = time.time() + 10
    first = None
    while first is None and time.time() < deadline:
        raw.sendto(buf, ("127.0.0.1", vehicle.link_port))
        try:
            first = raw.recv(512)
        except socket.timeout:
            pass
    assert first is not None, "the vehicle never answered a MAVLink 1 peer"
    assert first[0] == 0xFD, "the first packet must be MAVLink 2"
    m = vehicle.gcs()
    hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1)
    assert hb.get_srcComponent() == 1
    assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == 0  # STABILIZE
    assert hb.system_status == mavutil.mavlink.MAV_STATE_STANDBY
    # 1 Hz on vehicle time (the plant runs at --speed 1 here).
    beats = [wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1) for _ in range(2)]
    assert all(beats)


def download_params(m):
    m.mav.param_request_list_send(1, 0)
    got = {}
    count = None
    t0 = time.time()
    while True:
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
        if p is None:
            break
        count = p.param_count
        assert p.param_type == mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        got[p.param_index] = p
        if len(got) == count:
            break
    return got, count, time.time() - t0


def test_full_parameter_download_has_every_index(vehicle):
    m = vehicle.gcs()
    got, count, seconds = download_params(m)
    print(f"\nfull parameter download: {count} parameters in {seconds * 1000:.1f} ms on loopback")
    assert count and count > 50
    assert sorted(got) == list(range(count))
    names = {p.param_id for p in got.values()}
    assert {"SYSID_THISMAV", "FRAME_CLASS", "FRAME_TYPE", "FS_GCS_ENABLE", "GUID_TIMEOUT"} <= names
    # Read by index gives the same name back.
    m.mav.param_request_read_send(1, 1, b"", 3)
    p = wait_for(m, "PARAM_VALUE", lambda p: p.param_index == 3)
    assert p.param_id == got[3].param_id


def test_parameter_set_survives_a_restart(vehicle):
    m = vehicle.gcs()
    p = set_param(m, "LAND_SPEED", 80)
    assert p is not None and p.param_value == 80
    m.close()
    assert vehicle.stop_autopilot() == 0
    assert "LAND_SPEED 80" in vehicle.params.read_text()
    vehicle.start_autopilot()
    m = vehicle.gcs()
    p = read_param(m, "LAND_SPEED")
    assert p is not None and p.param_value == 80


def test_out_of_range_and_non_finite_sets_are_refused(vehicle):
    m = vehicle.gcs()
    before = read_param(m, "LAND_SPEED").param_value
    value = set_param(m, "LAND_SPEED", 1000)
    assert value is not None and value.param_value == before
    text = wait_for(m, "STATUSTEXT", lambda s: "LAND_SPEED" in s.text)
    assert text is not None and text.severity <= mavutil.mavlink.MAV_SEVERITY_WARNING
    p = set_param(m, "LAND_SPEED", float("nan"))
    assert p is not None and p.param_value == before


def test_arm_disarm_and_guided_nogps(vehicle):
    m = vehicle.gcs()
    time.sleep(0.5)  # the estimator's first samples
    m.set_mode("GUIDED_NOGPS")
    ack = wait_for(m, "COMMAND_ACK", lambda a: a.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE)
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1 and h.base_mode & 128)
    assert hb.custom_mode == 20 and hb.system_status == mavutil.mavlink.MAV_STATE_ACTIVE
    assert m.flightmode == "GUIDED_NOGPS"
    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    assert wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1 and not h.base_mode & 128)
    # LAND refuses to arm, and says why.
    m.set_mode("LAND")
    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavutil.mavlink.MAV_RESULT_FAILED
    assert wait_for(m, "STATUSTEXT", lambda s: s.text.startswith("PreArm"))


def test_unknown_commands_are_unsupported(vehicle):
    m = vehicle.gcs()
    # 60123 is in no dialect: rust-mavlink cannot parse it, the vehicle still ACKs it.
    ack = command(m, 60123, 1)
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
    m.mav.command_int_send(1, 1, 0, 60124, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = wait_for(m, "COMMAND_ACK", lambda a: a.command == 60124)
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
    # A known command we do not implement, and one for another system (no answer).
    ack = command(m, mavutil.mavlink.MAV_CMD_DO_PARACHUTE, 1)
    assert ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
    m.mav.command_long_send(7, 1, 42426, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wait_for(m, "COMMAND_ACK", lambda a: a.command == 42426, timeout=1) is None


def test_autopilot_version_and_message_interval(vehicle):
    m = vehicle.gcs()
    ack = command(m, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    v = wait_for(m, "AUTOPILOT_VERSION")
    caps = mavutil.mavlink
    assert v.capabilities & caps.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert v.capabilities & caps.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert not v.capabilities & caps.MAV_PROTOCOL_CAPABILITY_FTP
    ack = command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 20000)
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    command(m, mavutil.mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 30)
    mi = wait_for(m, "MESSAGE_INTERVAL", lambda x: x.message_id == 30)
    assert mi.interval_us == 20000
    # Intervals on vehicle time (time_boot_ms), within 10 %.
    stamps = []
    deadline = time.time() + 3
    while time.time() < deadline:
        a = m.recv_match(type="ATTITUDE", blocking=True, timeout=1)
        if a is not None:
            stamps.append(a.time_boot_ms)
    stamps = stamps[5:]
    mean = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
    print(f"\nATTITUDE at 20 ms: mean interval {mean:.2f} ms over {len(stamps)} messages")
    assert abs(mean - 20.0) <= 2.0
    # -1 stops a stream.
    command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1)
    time.sleep(0.3)
    while m.recv_match(type="ATTITUDE", blocking=False):
        pass
    assert wait_for(m, "ATTITUDE", timeout=1.0) is None


def test_empty_mission_protocol(vehicle):
    m = vehicle.gcs()
    for mission_type in (0, 1, 2):
        m.mav.mission_request_list_send(1, 1, mission_type)
        c = wait_for(m, "MISSION_COUNT")
        # MISSION always holds home as item 0 (ArduPilot's count 1); FENCE and RALLY are empty.
        assert c.count == (1 if mission_type == 0 else 0) and c.mission_type == mission_type
    m.mav.mission_clear_all_send(1, 1, 0)
    a = wait_for(m, "MISSION_ACK")
    assert a.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
    # An upload starts: the vehicle asks for item 0 (test_mission.py goes on from here).
    m.mav.mission_count_send(1, 1, 3, 0)
    r = wait_for(m, "MISSION_REQUEST_INT")
    assert r is not None and r.seq == 0


def test_mavftp_open_gets_file_not_found(vehicle):
    m = vehicle.gcs()
    payload = bytearray(251)
    payload[0:2] = (7).to_bytes(2, "little")  # seq
    payload[3] = 4  # OpenFileRO
    path = b"@PARAM/param.pck"
    payload[4] = len(path)
    payload[12:12 + len(path)] = path
    m.mav.file_transfer_protocol_send(0, 1, 1, payload)
    r = wait_for(m, "FILE_TRANSFER_PROTOCOL")
    data = bytes(r.payload)
    assert int.from_bytes(data[0:2], "little") == 8
    assert data[3] == 129 and data[5] == 4 and data[4] == 1 and data[12] == 10


def test_attitude_targets_are_followed_and_their_loss_is_a_failsafe(vehicle):
    m = vehicle.gcs()
    set_param(m, "GUID_TIMEOUT", 0.5)
    arm_guided(m)
    # Climb for 2 s, then lean 10 degrees right while holding height.
    rolls = []
    t0 = time.time()
    while time.time() - t0 < 4.0:
        climbing = time.time() - t0 < 2.0
        attitude_target(m, 0 if climbing else 10, 0.8 if climbing else 0.5)
        a = m.recv_match(type="ATTITUDE", blocking=True, timeout=0.05)
        if a is not None and time.time() - t0 > 3.2:
            rolls.append(math.degrees(a.roll))
    assert rolls and abs(sum(rolls) / len(rolls) - 10.0) < 3.0, rolls
    # Silence: GUID_TIMEOUT later the vehicle holds level and says so.
    s = wait_for(m, "STATUSTEXT", lambda s: "attitude target" in s.text, timeout=3)
    assert s is not None and s.severity <= mavutil.mavlink.MAV_SEVERITY_CRITICAL
    hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1)
    assert hb.system_status == mavutil.mavlink.MAV_STATE_CRITICAL
    level = wait_for(m, "ATTITUDE", lambda a: abs(math.degrees(a.roll)) < 3, timeout=3)
    assert level is not None


def test_gcs_loss_lands(vehicle):
    m = vehicle.gcs()
    # 5: LAND where it is (1 comes home with a position: sitl/tests/position.rs).
    set_param(m, "FS_GCS_ENABLE", 5)
    set_param(m, "FS_GCS_TIMEOUT", 2)
    arm_guided(m)
    # While the GCS beats, nothing happens.
    t0 = time.time()
    while time.time() - t0 < 3:
        m.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert wait_for(m, "STATUSTEXT", lambda s: "GCS" in s.text, timeout=0.5) is None
    # No more GCS heartbeats from here: FS_GCS_TIMEOUT later, LAND.
    s = wait_for(m, "STATUSTEXT", lambda s: "GCS" in s.text, timeout=6)
    assert s is not None and s.severity <= mavutil.mavlink.MAV_SEVERITY_CRITICAL
    assert time.time() - t0 > 4.5
    hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1)
    assert hb.custom_mode == 9 and hb.system_status in (5, 3)
    m.mav.heartbeat_send(6, 8, 0, 0, 0)
    assert wait_for(m, "STATUSTEXT", lambda s: "GCS back" in s.text, timeout=3)


def test_signing_with_pymavlink(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path)
    try:
        m = v.gcs()
        key = hashlib.sha256(b"kestrel test passphrase").digest()
        now = int((time.time() - 1420070400) * 100 * 1000)
        m.mav.setup_signing_send(1, 1, key, now)
        assert wait_for(m, "STATUSTEXT", lambda s: "Signing key set" in s.text)
        m.setup_signing(key, sign_outgoing=True)
        ack = command(m, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        assert m.mav.signing.goodsig_count > 0 and m.mav.signing.badsig_count == 0
        # Unsigned: refused, no ACK.
        m.disable_signing()
        assert command(m, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148, timeout=1.5) is None
        m.mav.param_set_send(1, 1, b"LAND_SPEED", 90, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        assert wait_for(m, "PARAM_VALUE", lambda p: p.param_id == "LAND_SPEED", timeout=1.0) is None
        # The key and timestamp are on disk for the next boot.
        m.close()
        assert v.stop_autopilot() == 0
        stored = pathlib.Path(str(v.params) + ".signing").read_text().split()
        assert stored[0] == key.hex() and int(stored[1]) >= now
        v.start_autopilot()
        m = v.gcs()
        m.setup_signing(key, sign_outgoing=True)
        ack = command(m, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    finally:
        v.close()


def test_tlog_records_both_directions(bin_path, tmp_path):
    tlog = tmp_path / "flight.tlog"
    v = Vehicle(bin_path, tmp_path, extra_args=["--tlog", str(tlog)])
    try:
        m = v.gcs()
        command(m, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        m.close()
        assert v.stop_autopilot() == 0
    finally:
        v.close()
    log = mavutil.mavlink_connection(str(tlog))
    types = {}
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        types[msg.get_type()] = types.get(msg.get_type(), 0) + 1
    assert types.get("HEARTBEAT", 0) >= 2  # ours and the GCS's
    assert types.get("COMMAND_LONG") == 1 and types.get("COMMAND_ACK") == 1
    assert types.get("AUTOPILOT_VERSION") == 1


def test_mavproxy_connects_downloads_arms_and_changes_mode(vehicle, tmp_path):
    mavproxy = pathlib.Path(sys.executable).parent / "mavproxy.py"
    out_path = tmp_path / "mavproxy.out"
    out = open(out_path, "w")
    # Scripted through stdin: the commands a user would type.
    mp = subprocess.Popen(
        [sys.executable, str(mavproxy), "--master", f"udpout:127.0.0.1:{vehicle.link_port}",
         "--state-basedir", str(tmp_path / "mavproxy"), "--default-modules", "param,mode,arm,ftp"],
        stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, text=True,
    )
    try:
        def seen(text, timeout):
            deadline = time.time() + timeout
            while time.time() < deadline:
                if text in out_path.read_text():
                    return True
                time.sleep(0.1)
            return False

        assert seen("Received ", 20), out_path.read_text()
        text = out_path.read_text()
        n = int(text.split("Received ")[1].split()[0])
        m = vehicle.gcs()
        assert n == read_param(m, "SYSID_THISMAV").param_count
        mp.stdin.write("mode GUIDED_NOGPS\n")
        mp.stdin.flush()
        assert wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1 and h.custom_mode == 20, 5)
        mp.stdin.write("arm throttle\n")
        mp.stdin.flush()
        assert wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1 and h.base_mode & 128, 5)
    finally:
        mp.kill()
        mp.wait(timeout=10)
        out.close()


def test_garbage_flood_while_flying(vehicle):
    m = vehicle.gcs()
    arm_guided(m)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = random.Random(4)
    good = m.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(m.mav)
    sent = 0
    start = wait_for(m, "ATTITUDE")
    t0 = time.time()
    rolls = []
    while sent < 100_000:
        for _ in range(500):
            kind = sent % 4
            if kind == 0:
                data = rng.randbytes(rng.randrange(1, 300))
            elif kind == 1:
                data = good[: rng.randrange(1, len(good))]  # truncated
            elif kind == 2:
                data = bytearray(good)
                data[-1] ^= 0xFF  # bad CRC
                data = bytes(data)
            else:
                data = b"\xfe\x09" + rng.randbytes(20)  # v1 start, junk
            junk.sendto(data, ("127.0.0.1", vehicle.link_port))
            sent += 1
        attitude_target(m, 0, 0.6)
        while (a := m.recv_match(type="ATTITUDE", blocking=False)) is not None:
            rolls.append(abs(math.degrees(a.roll)))
    end = wait_for(m, "ATTITUDE")
    wall = time.time() - t0
    print(f"\n100000 garbage datagrams in {wall:.1f} s")
    # The control loop kept its pace through the flood: at --speed 1 the plant paces vehicle
    # time to the wall clock, so a starved loop would fall behind it.
    flown = (end.time_boot_ms - start.time_boot_ms) / 1000.0
    assert flown >= 0.9 * wall, f"vehicle time {flown:.2f} s over {wall:.2f} s of flood"
    hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1)
    assert hb.base_mode & 128
    a1 = wait_for(m, "ATTITUDE")
    time.sleep(1.0)
    a2 = wait_for(m, "ATTITUDE")
    assert a2.time_boot_ms > a1.time_boot_ms
    assert rolls and max(rolls) < 10.0


def test_killed_during_parameter_writes_leaves_a_whole_file(vehicle):
    m = vehicle.gcs()
    count = read_param(m, "SYSID_THISMAV").param_count
    for round_ in range(5):
        for k in range(20):
            m.mav.param_set_send(1, 1, b"LAND_SPEED", 40 + k + round_, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        time.sleep(0.01 * round_)
        m.close()
        vehicle.stop_autopilot(sig_kill=True)
        lines = vehicle.params.read_text().splitlines() if vehicle.params.exists() else None
        assert lines is None or len(lines) == count, lines
        vehicle.start_autopilot()
        m = vehicle.gcs()
    assert 40 <= read_param(m, "LAND_SPEED").param_value <= 63


class PtyPeer:
    """The GCS end of a pseudo-terminal pair whose other end the autopilot opens by a stable
    path (a symlink we can point at a new pair, like a USB radio that comes back)."""

    def __init__(self, link_path):
        from pymavlink.dialects.v20 import ardupilotmega as mav2

        self.link_path = link_path
        self.mav = mav2.MAVLink(None, srcSystem=GCS_SYSID)
        self.open()

    def open(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.master)
        if self.link_path.is_symlink():
            self.link_path.unlink()
        self.link_path.symlink_to(os.ttyname(self.slave))

    def close(self):
        os.close(self.master)
        os.close(self.slave)

    def send(self, msg):
        os.write(self.master, msg.pack(self.mav))

    def recv(self, type_, cond=lambda m: True, timeout=5.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            r, _, _ = select.select([self.master], [], [], 0.1)
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == type_ and cond(msg):
                    return msg
        return None


def test_serial_link_over_a_pty_survives_the_device_coming_back(bin_path, tmp_path):
    link_path = tmp_path / "ttyRADIO"
    peer = PtyPeer(link_path)
    v = Vehicle(bin_path, tmp_path, extra_args=["--link", f"serial:{link_path}:57600"])
    try:
        assert peer.recv("HEARTBEAT", lambda h: h.get_srcSystem() == 1, timeout=10)
        peer.send(peer.mav.param_request_read_encode(1, 1, b"SCHED_LOOP_RATE", -1))
        p = peer.recv("PARAM_VALUE", lambda p: p.param_id == "SCHED_LOOP_RATE")
        assert p is not None and p.param_value == 400
        peer.send(peer.mav.command_long_encode(1, 1, 60123, 0, 0, 0, 0, 0, 0, 0, 0))
        ack = peer.recv("COMMAND_ACK", lambda a: a.command == 60123)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
        # The device disappears and comes back under the same name.
        peer.close()
        time.sleep(1.0)
        peer.open()
        assert peer.recv("HEARTBEAT", lambda h: h.get_srcSystem() == 1, timeout=10)
        peer.send(peer.mav.param_request_read_encode(1, 1, b"SCHED_LOOP_RATE", -1))
        assert peer.recv("PARAM_VALUE", lambda p: p.param_id == "SCHED_LOOP_RATE")
        assert v.autopilot.poll() is None
    finally:
        v.close()
        peer.close()


def test_tcp_server_with_two_clients_and_a_reconnecting_tcp_client(bin_path, tmp_path):
    tcpin, tcpout = free_tcp_port(), free_tcp_port()
    v = Vehicle(bin_path, tmp_path, extra_args=[
        "--link", f"tcpin:127.0.0.1:{tcpin}", "--link", f"tcpout:127.0.0.1:{tcpout}",
    ])
    try:
        time.sleep(0.5)
        clients = [mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcpin}", source_system=GCS_SYSID - k)
                   for k in range(2)]
        for c in clients:
            assert wait_for(c, "HEARTBEAT", lambda h: h.get_srcSystem() == 1, 5)
            c.mav.param_request_read_send(1, 1, b"SCHED_LOOP_RATE", -1)
            assert wait_for(c, "PARAM_VALUE", lambda p: p.param_id == "SCHED_LOOP_RATE", 5)
        # The tcpout peer appears after the autopilot started: it connects within its retry.
        from pymavlink.dialects.v20 import ardupilotmega as mav2
        for _ in range(2):
            server = socket.socket()
            server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            server.bind(("127.0.0.1", tcpout))
            server.listen(1)
            server.settimeout(5)
            conn, _ = server.accept()
            conn.settimeout(3)
            parser = mav2.MAVLink(None)
            beat = None
            while beat is None:
                for msg in parser.parse_buffer(conn.recv(4096)) or []:
                    if msg.get_type() == "HEARTBEAT":
                        beat = msg
            conn.close()
            server.close()
        for c in clients:
            c.close()
    finally:
        v.close()


def test_plant_silence_is_reported_and_recovers(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path)
    try:
        m = v.gcs()
        assert wait_for(m, "SYS_STATUS", lambda s: s.onboard_control_sensors_health & 1)
        v.sitl.kill()
        v.sitl.wait()
        s = wait_for(m, "STATUSTEXT", lambda s: "Sensors lost" in s.text, 5)
        assert s is not None and s.severity == mavutil.mavlink.MAV_SEVERITY_EMERGENCY
        # Heartbeats go on without the plant, and say so.
        hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1, 3)
        assert hb.system_status == mavutil.mavlink.MAV_STATE_CRITICAL
        st = wait_for(m, "SYS_STATUS", timeout=3)
        assert not st.onboard_control_sensors_health & 1
        # The plant comes back (a fresh one, its clock at 0): vehicle time stays monotonic.
        t_before = wait_for(m, "SYSTEM_TIME", timeout=3).time_boot_ms
        v.sitl = subprocess.Popen(
            [str(bin_path("sitl")), "serve", "--port", str(v.sim_port), "--speed", "1"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        assert wait_for(m, "STATUSTEXT", lambda s: "Sensors back" in s.text, 10)
        assert wait_for(m, "SYSTEM_TIME", timeout=3).time_boot_ms > t_before
        assert wait_for(m, "SYS_STATUS", lambda s: s.onboard_control_sensors_health & 1, 3)
    finally:
        v.close()


def test_killed_autopilot_leaves_the_plant_waiting_and_a_new_one_resets_and_flies(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path)
    try:
        m = v.gcs()
        arm_guided(m)
        up = climb(m, 2.5)
        assert up.z < -0.8, f"climbed to only {-up.z:.2f} m"
        v.stop_autopilot(sig_kill=True)
        m.close()
        # The plant waits for frames, alive.
        time.sleep(1.0)
        assert v.sitl.poll() is None, "the plant exited when its autopilot died"
        v.start_autopilot()
        m = v.gcs()
        # A fresh vehicle: on the ground, disarmed, its clock from 0 again.
        hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1)
        assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        pos = wait_for(m, "LOCAL_POSITION_NED", timeout=2)
        # The estimate's height is about the new boot's barometer datum (within its noise), so
        # it cannot tell where the plant is; the reset itself is the sitl.log line below.
        assert abs(pos.z) < 0.5, f"not on its boot datum: z {pos.z:.2f}"
        assert pos.time_boot_ms < 10_000
        arm_guided(m)
        assert climb(m, 2.5).z < -0.8, "the restarted vehicle does not fly"
    finally:
        v.close()
    assert "autopilot restarted, resetting the vehicle" in (tmp_path / "sitl.log").read_text()

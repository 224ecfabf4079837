"""End-to-end tests of gcs-bridge: the real binary, a vehicle behind a real pseudo-terminal (or a
UDP socket), ground stations on real UDP sockets, pymavlink and MAVProxy as clients."""

import hashlib
import json
import os
import pathlib
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import tty

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav2  # noqa: E402
from conftest import free_port  # noqa: E402

VEHICLE = (1, 1)
UNKNOWN_MSGID = 0x0F1234  # in no dialect: the bridge cannot check its CRC, only pass it on


def wait_until(pred, timeout, step=0.01):
    """Polls `pred` until it returns something truthy; returns it, or None after `timeout`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(step)
    return None


def unknown_frame(payload: bytes) -> bytes:
    """A MAVLink 2 frame of an id no dialect has (CRC as if its extra CRC were 0)."""
    body = bytes([len(payload), 0, 0, 0, 1, 1]) + UNKNOWN_MSGID.to_bytes(3, "little") + payload
    crc = mavutil.x25crc(body)
    crc.accumulate(bytes([0]))
    return b"\xfd" + body + crc.crc.to_bytes(2, "little")


def strict_frames(data: bytes):
    """Splits bytes that must be nothing but whole, CRC-correct MAVLink 2 frames back to back;
    raises AssertionError at the first byte that is not."""
    frames, pos = [], 0
    while pos < len(data):
        assert data[pos] == 0xFD, f"byte {pos} is {data[pos]:#x}, not the start of a frame"
        length, flags = data[pos + 1], data[pos + 2]
        total = 12 + length + (13 if flags & 1 else 0)
        assert pos + total <= len(data), "frame cut off"
        frame = data[pos:pos + total]
        msgid = int.from_bytes(frame[7:10], "little")
        crc = mavutil.x25crc(frame[1:10 + length])
        crc.accumulate(bytes([mav2.mavlink_map[msgid].crc_extra]))
        assert crc.crc == int.from_bytes(frame[10 + length:12 + length], "little"), "bad CRC"
        frames.append((msgid, frame))
        pos += total
    return frames


class Bridge:
    """The gcs-bridge process with a stats socket, stopped with SIGTERM at the end."""

    def __init__(self, binary, tmp: pathlib.Path, args):
        self.stats_path = tmp / "stats.sock"
        self.log = open(tmp / "bridge.log", "wb")
        self.proc = subprocess.Popen(
            [str(binary), "--stats-socket", str(self.stats_path), *args],
            stdout=self.log, stderr=subprocess.STDOUT,
        )
        assert wait_until(self._try_stats, 10), "bridge did not come up"

    def _try_stats(self):
        try:
            return self.stats()
        except OSError:
            return None

    def stats(self) -> dict:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(2)
            s.connect(str(self.stats_path))
            data = b""
            while not data.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                data += chunk
        report = json.loads(data)
        return {e["name"]: e for e in report["endpoints"]} | {"_tlog": report["tlog"]}

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(10)
        finally:
            self.log.close()


@pytest.fixture
def start_bridge(bin_path, tmp_path):
    bridges = []

    def start(*args):
        b = Bridge(bin_path("gcs-bridge"), tmp_path, args)
        bridges.append(b)
        return b

    yield start
    for b in bridges:
        if b.alive():
            b.proc.kill()
            b.proc.wait()


class Vehicle(threading.Thread):
    """A vehicle (sysid 1, compid 1): sends HEARTBEAT every `period`, answers COMMAND_LONG with
    a COMMAND_ACK addressed to the sender, records what it receives. `write`/`read` are the
    transport (a pty master, a UDP socket)."""

    def __init__(self, period=0.05):
        super().__init__(daemon=True)
        self.mav = mav2.MAVLink(None, *VEHICLE)
        self.parser = mav2.MAVLink(None)
        self.parser.robust_parsing = True
        self.period = period
        self.received = []
        self.lock = threading.Lock()
        self.stopped = threading.Event()

    def send(self, msg):
        self.write(msg.pack(self.mav))

    def run(self):
        next_hb = 0.0
        while not self.stopped.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self.heartbeat()
                next_hb = now + self.period
            data = self.read(min(0.01, max(0.0, next_hb - now)))
            for msg in self.parser.parse_buffer(data) or [] if data else []:
                self.on_message(msg)

    def heartbeat(self):
        try:
            self.send(self.mav.heartbeat_encode(
                mav2.MAV_TYPE_QUADROTOR, mav2.MAV_AUTOPILOT_GENERIC, 0, 0, mav2.MAV_STATE_STANDBY))
        except OSError:
            pass  # the device is being swapped

    def on_message(self, msg):
        if msg.get_type() == "BAD_DATA":
            return
        with self.lock:
            self.received.append(msg)
        if msg.get_type() == "COMMAND_LONG":
            self.send(self.mav.command_ack_encode(
                msg.command, mav2.MAV_RESULT_ACCEPTED,
                target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent()))

    def commands_from(self, sysid):
        with self.lock:
            return [m for m in self.received if m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == sysid]


class PtyVehicle(Vehicle):
    """A vehicle behind a pseudo-terminal whose slave is reached through a symlink, as a radio
    is through /dev/serial/by-id; `replug` swaps in a new pty like an unplugged USB radio."""

    def __init__(self, link: pathlib.Path, **kw):
        super().__init__(**kw)
        self.link = link
        self.fd_lock = threading.Lock()
        self.plug()

    def plug(self):
        master, slave = os.openpty()
        # Raw before anyone opens it: no echo, no newline translation of binary frames.
        tty.setraw(slave)
        tmp = self.link.with_suffix(".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(slave))
        os.replace(tmp, self.link)
        with self.fd_lock:
            self.master, self.slave = master, slave

    def unplug(self):
        with self.fd_lock:
            os.close(self.master)
            os.close(self.slave)
            self.master = self.slave = None
        self.link.unlink()

    def write(self, data):
        with self.fd_lock:
            if self.master is None:
                raise OSError("unplugged")
            os.write(self.master, data)

    def read(self, timeout):
        with self.fd_lock:
            fd = self.master
        if fd is None:
            time.sleep(timeout)
            return b""
        try:
            r, _, _ = select.select([fd], [], [], timeout)
            return os.read(fd, 4096) if r else b""
        except OSError:
            return b""  # EIO while no one has the slave open, or closed by unplug


class UdpVehicle(Vehicle):
    """A vehicle reaching the bridge over UDP (the bridge's `udpin`)."""

    def __init__(self, port, **kw):
        super().__init__(**kw)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", port)

    def write(self, data):
        self.sock.sendto(data, self.dest)

    def read(self, timeout):
        r, _, _ = select.select([self.sock], [], [], timeout)
        return self.sock.recv(65536) if r else b""


class Station:
    """A ground station on a raw UDP socket talking to the bridge's `udpin` port."""

    def __init__(self, port, sysid, compid=190, sock=None):
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
        self.sock = sock
        self.sock.setblocking(False)
        self.last_sender = None
        self.dest = ("127.0.0.1", port)
        self.mav = mav2.MAVLink(None, sysid, compid)
        self.parser = mav2.MAVLink(None)
        self.parser.robust_parsing = True
        self.datagrams = []
        self.messages = []

    def send(self, msg):
        self.sock.sendto(msg.pack(self.mav), self.dest)

    def heartbeat(self):
        self.send(self.mav.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def poll(self):
        """Takes in everything waiting; returns the new messages."""
        new = []
        while True:
            try:
                data, self.last_sender = self.sock.recvfrom(65536)
            except BlockingIOError:
                break
            self.datagrams.append(data)
            new += [m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        self.messages += new
        return new

    def wait_for(self, pred, timeout=2.0):
        def found():
            self.poll()
            return next((m for m in self.messages if pred(m)), None)
        return wait_until(found, timeout)

    def clear(self):
        self.poll()
        self.datagrams.clear()
        self.messages.clear()

    def close(self):
        self.sock.close()


def from_vehicle(msg_type):
    return lambda m: m.get_type() == msg_type and (m.get_srcSystem(), m.get_srcComponent()) == VEHICLE


def command(station, target=VEHICLE):
    return station.mav.command_long_encode(*target, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


@pytest.fixture
def pty_vehicle(tmp_path):
    v = PtyVehicle(tmp_path / "serial-by-id-vehicle")
    v.start()
    yield v
    v.stopped.set()
    v.join(2)


def test_three_stations_share_a_vehicle_behind_a_serial_port(start_bridge, pty_vehicle):
    port = free_port()
    bridge = start_bridge("-e", f"serial:{pty_vehicle.link}:921600", "-e", f"udpin:127.0.0.1:{port}")
    stations = [Station(port, 250 + i) for i in range(3)]
    for s in stations:
        s.heartbeat()

    # All see the vehicle.
    for s in stations:
        assert s.wait_for(from_vehicle("HEARTBEAT")), "station did not see the vehicle"

    # Each station's command reaches the vehicle; its ACK goes back to that station only.
    for s in stations:
        s.clear()
    for s in stations:
        s.send(command(s))
    for s in stations:
        sysid = s.mav.srcSystem
        assert wait_until(lambda: pty_vehicle.commands_from(sysid), 2), f"command from {sysid} lost"
        assert s.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.target_system == sysid)
    time.sleep(0.2)
    for s in stations:
        s.poll()
        acks = [m for m in s.messages if m.get_type() == "COMMAND_ACK"]
        assert acks and all(m.target_system == s.mav.srcSystem for m in acks), \
            f"station {s.mav.srcSystem} got someone else's ACK: {[m.target_system for m in acks]}"

    # A frame of an unknown id arrives intact, byte for byte.
    odd = unknown_frame(bytes(range(40)))
    pty_vehicle.write(odd)
    for s in stations:
        assert wait_until(lambda: s.poll() is not None and any(odd in d for d in s.datagrams), 2), \
            "unknown-id frame did not arrive intact"

    stats = bridge.stats()
    assert stats["cli0"]["framing"]["unknown_ids"] >= 1
    assert stats["cli1"]["links"] == 3
    assert stats["cli0"]["sources"]["1/1"]["frames"] > 0
    assert bridge.stop() == 0


def test_serial_device_replaced_mid_stream_and_station_on_a_new_port(start_bridge, pty_vehicle):
    port = free_port()
    bridge = start_bridge("-e", f"serial:{pty_vehicle.link}:921600", "-e", f"udpin:127.0.0.1:{port}")
    station = Station(port, 250)
    station.heartbeat()
    assert station.wait_for(from_vehicle("HEARTBEAT"))

    # Unplug: the device and its by-id link vanish; the bridge must keep running.
    pty_vehicle.unplug()
    time.sleep(0.7)
    assert bridge.alive()
    station.clear()
    pty_vehicle.plug()
    replugged = time.monotonic()
    assert station.wait_for(from_vehicle("HEARTBEAT"), timeout=2.0), "no traffic 2 s after replug"
    assert time.monotonic() - replugged <= 2.0
    # Commands flow to the new device too.
    station.send(command(station))
    assert station.wait_for(lambda m: m.get_type() == "COMMAND_ACK", timeout=2.0)

    # The station restarts on a new source port: traffic reaches it again at once.
    station.close()
    restarted = Station(port, 250)
    restarted.heartbeat()
    assert restarted.wait_for(from_vehicle("HEARTBEAT"), timeout=0.5), "new port not served at once"
    assert bridge.alive()
    assert bridge.stop() == 0


def test_saturated_57600_radio_keeps_frames_whole_and_control_fast(start_bridge, tmp_path):
    """A 57,600-baud link (5,760 B/s) fed 10 kB/s of ATTITUDE at 50 Hz: the pty sees only whole
    frames, and HEARTBEAT and COMMAND_ACK cross it in at most 0.5 s."""
    radio = PtyVehicle(tmp_path / "radio")  # the pty end is the GCS behind the radio
    vport = free_port()
    bridge = start_bridge("-e", f"serial:{radio.link}:57600", "-e", f"udpin:127.0.0.1:{vport}")
    vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle_sock.bind(("127.0.0.1", 0))
    vehicle_sock.setblocking(False)
    vmavs = [mav2.MAVLink(None, 1, comp) for comp in range(1, 6)]
    gcs = mav2.MAVLink(None, 255, 190)

    def vsend(msg, comp=0):
        vehicle_sock.sendto(msg.pack(vmavs[comp]), ("127.0.0.1", vport))

    received = bytearray()
    parser = mav2.MAVLink(None)
    sent_hb, sent_cmd, hb_latency, ack_latency = {}, {}, [], []
    deadline = time.monotonic() + 4.0
    next_tick = time.monotonic()
    tick = 0
    while time.monotonic() < deadline:
        now = time.monotonic()
        if now >= next_tick:
            tick += 1
            next_tick += 0.02  # 50 Hz
            for comp in range(5):  # five ATTITUDE sources: 5 x 40 B x 50 Hz = 10 kB/s
                vsend(vmavs[comp].attitude_encode(int(now * 1000) & 0xFFFFFFFF, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03), comp)
            if tick % 10 == 0:  # HEARTBEAT at 5 Hz; custom_mode carries its tick
                sent_hb[tick] = now
                vsend(vmavs[0].heartbeat_encode(mav2.MAV_TYPE_QUADROTOR, mav2.MAV_AUTOPILOT_GENERIC, 0, tick, 0))
            if tick % 25 == 5:  # the GCS behind the radio sends a command; the vehicle ACKs it
                sent_cmd[31000 + tick] = now
                radio.write(gcs.command_long_encode(1, 1, 31000 + tick, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs))
        # The vehicle answers commands as they arrive through the bridge.
        try:
            for m in mav2.MAVLink(None).parse_buffer(vehicle_sock.recv(65536)) or []:
                if m.get_type() == "COMMAND_LONG":
                    vsend(vmavs[0].command_ack_encode(m.command, 0, target_system=255, target_component=190))
        except BlockingIOError:
            pass
        chunk = radio.read(0.002)
        received += chunk
        arrived = time.monotonic()
        for m in parser.parse_buffer(chunk) or [] if chunk else []:
            if m.get_type() == "HEARTBEAT" and m.custom_mode in sent_hb:
                hb_latency.append(arrived - sent_hb[m.custom_mode])
            elif m.get_type() == "COMMAND_ACK" and m.command in sent_cmd:
                ack_latency.append(arrived - sent_cmd[m.command])

    frames = strict_frames(bytes(received))  # raises on any cut or corrupt frame
    assert [m for m, _ in frames].count(30) > 100, "the ATTITUDE stream did not come through"
    # Every HEARTBEAT but the last couple in flight, and every command's ACK, came through fast.
    assert len(hb_latency) >= len(sent_hb) - 2 and len(ack_latency) >= len(sent_cmd) - 1
    print(f"HEARTBEAT latency max {max(hb_latency):.3f} s, COMMAND_ACK round trip max {max(ack_latency):.3f} s")
    assert max(hb_latency) <= 0.5, f"HEARTBEAT latency {max(hb_latency):.3f} s"
    assert max(ack_latency) <= 0.5, f"COMMAND_ACK round trip {max(ack_latency):.3f} s"
    stats = bridge.stats()
    radio_stats = stats["cli0"]
    assert radio_stats["drops"]["queue_full"]["stream"] > 0, "link was not saturated"
    assert radio_stats["drops"]["queue_full"]["control"] == 0
    assert bridge.stop() == 0


def test_pymavlink_connection_works_through_the_bridge(start_bridge):
    vport, gport = free_port(), free_port()
    bridge = start_bridge("-e", f"udpin:127.0.0.1:{vport}", "-e", f"udpin:127.0.0.1:{gport}")
    vehicle = UdpVehicle(vport)
    vehicle.start()
    try:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gport}", source_system=245)
        conn.mav.heartbeat_send(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.wait_heartbeat(timeout=5)
        assert hb is not None and conn.target_system == 1
        conn.mav.command_long_send(1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.target_system == 245
        conn.close()
    finally:
        vehicle.stopped.set()
    assert bridge.stop() == 0


def test_mavproxy_works_through_the_bridge(start_bridge, tmp_path):
    vport, gport, out = free_port(), free_port(), free_port()
    bridge = start_bridge("-e", f"udpin:127.0.0.1:{vport}", "-e", f"udpin:127.0.0.1:{gport}")
    vehicle = UdpVehicle(vport)
    vehicle.start()
    mavproxy = pathlib.Path(sys.executable).with_name("mavproxy.py")
    proc = subprocess.Popen(
        [sys.executable, str(mavproxy), f"--master=udpout:127.0.0.1:{gport}",
         f"--out=udpout:127.0.0.1:{out}", "--daemon", "--non-interactive",
         "--default-modules=", f"--state-basedir={tmp_path}", "--source-system=244"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        # A pymavlink client behind MAVProxy, behind the bridge, sees the vehicle.
        client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out}", source_system=243)
        hb = client.wait_heartbeat(timeout=20)
        assert hb is not None and hb.get_srcSystem() == 1, "no vehicle heartbeat via MAVProxy"
        # And MAVProxy forwards its clients' commands to the vehicle through the bridge.
        for _ in range(20):
            client.mav.command_long_send(1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            if wait_until(lambda: vehicle.commands_from(243), 0.5):
                break
        assert vehicle.commands_from(243), "command via MAVProxy did not reach the vehicle"
        client.close()
    finally:
        proc.terminate()
        proc.wait(10)
        vehicle.stopped.set()
    assert bridge.stop() == 0


def test_tlog_is_readable_by_mavlogdump_and_flushed_on_sigterm(start_bridge, tmp_path, pty_vehicle):
    port = free_port()
    logs = tmp_path / "logs"
    bridge = start_bridge("-e", f"serial:{pty_vehicle.link}:921600", "-e", f"udpin:127.0.0.1:{port}",
                          "--tlog", str(logs))
    station = Station(port, 250)
    station.heartbeat()
    assert station.wait_for(from_vehicle("HEARTBEAT"))
    time.sleep(0.3)
    assert bridge.stop() == 0
    (tlog,) = list(logs.glob("*.tlog"))
    dump = pathlib.Path(sys.executable).with_name("mavlogdump.py")
    out = subprocess.run([sys.executable, str(dump), "--types=HEARTBEAT", str(tlog)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = [line for line in out.stdout.splitlines() if "HEARTBEAT" in line]
    assert len(lines) >= 3, out.stdout[-2000:]


def test_config_file_filters_and_signing_policy(start_bridge, tmp_path):
    """An endpoint that requires signatures drops unsigned commands (and counts them) but passes
    signed ones; an outbound filter keeps ATTITUDE off an endpoint."""
    vport, radio_port, quiet_port = free_port(), free_port(), free_port()
    (tmp_path / "key").write_text("kestrel-secret\n")
    config = tmp_path / "bridge.toml"
    config.write_text(f"""
[[endpoint]]
name = "vehicle"
url = "udpin:127.0.0.1:{vport}"

[[endpoint]]
name = "radio"
url = "udpin:127.0.0.1:{radio_port}"
[endpoint.signing]
key_file = "key"

[[endpoint]]
name = "quiet"
url = "udpin:127.0.0.1:{quiet_port}"
[endpoint.filter.out]
msg_id = {{ block = [30] }}
""")
    bridge = start_bridge("--config", str(config))
    vehicle = UdpVehicle(vport)
    vehicle.start()
    try:
        radio = Station(radio_port, 240)
        radio.mav.signing.secret_key = hashlib.sha256(b"kestrel-secret").digest()
        radio.mav.signing.link_id = 1
        radio.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        unsigned = Station(radio_port, 241)
        quiet = Station(quiet_port, 242)
        for s in (unsigned, quiet):
            s.heartbeat()
        # Unsigned traffic from the radio is refused: the bridge never learns station 241.
        unsigned.send(command(unsigned))
        time.sleep(0.3)
        assert not vehicle.commands_from(241), "unsigned command got through"
        radio_stats = bridge.stats()["radio"]
        assert radio_stats["drops"]["unsigned"] >= 2
        # Counted against the station that sent them, at the endpoint they came in on.
        assert radio_stats["sources"]["241/190"]["drops"]["unsigned"] >= 2
        radio.mav.signing.sign_outgoing = True
        radio.heartbeat()
        radio.send(command(radio))
        assert wait_until(lambda: vehicle.commands_from(240), 2), "signed command was dropped"

        # The vehicle streams ATTITUDE; "quiet" gets its HEARTBEATs but never an ATTITUDE.
        for _ in range(10):
            vehicle.send(vehicle.mav.attitude_encode(0, 0, 0, 0, 0, 0, 0))
        assert quiet.wait_for(from_vehicle("HEARTBEAT"))
        time.sleep(0.2)
        quiet.poll()
        assert not [m for m in quiet.messages if m.get_type() == "ATTITUDE"]
        quiet_stats = bridge.stats()["quiet"]
        assert quiet_stats["drops"]["filtered_out"] >= 10
        # Outbound drops count against the vehicle at the endpoint the frames were going out of.
        vehicle_at_quiet = quiet_stats["sources"]["%d/%d" % VEHICLE]
        assert vehicle_at_quiet["drops"]["filtered_out"] >= 10
        assert vehicle_at_quiet["frames"] == 0, "the vehicle sends nothing in through 'quiet'"
    finally:
        vehicle.stopped.set()
    assert bridge.stop() == 0


def test_bad_config_names_the_line_and_sighup_reload_survives_a_typo(start_bridge, tmp_path, bin_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[endpoint]]\nname = "gcs"\nurl = "udp:127.0.0.1:14550"\n')
    out = subprocess.run([str(bin_path("gcs-bridge")), "--config", str(bad)],
                         capture_output=True, text=True, timeout=10)
    assert out.returncode != 0
    assert f"{bad}:3:" in out.stderr and "unknown scheme" in out.stderr, out.stderr

    port, port2 = free_port(), free_port()
    good = tmp_path / "bridge.toml"
    good.write_text(f'[[endpoint]]\nname = "a"\nurl = "udpin:127.0.0.1:{port}"\n')
    bridge = start_bridge("--config", str(good))
    good.write_text("this is not toml")
    bridge.proc.send_signal(signal.SIGHUP)
    time.sleep(0.3)
    assert bridge.alive() and "a" in bridge.stats()
    good.write_text(f'[[endpoint]]\nname = "b"\nurl = "udpin:127.0.0.1:{port2}"\n')
    bridge.proc.send_signal(signal.SIGHUP)
    assert wait_until(lambda: "b" in bridge.stats() and "a" not in bridge.stats(), 3)
    assert bridge.stop() == 0


class TcpStation:
    """A ground station on a TCP connection (to the bridge's `tcpin`, or accepted from its
    `tcpout`)."""

    def __init__(self, sock, sysid):
        self.sock = sock
        self.sock.settimeout(0.05)
        self.mav = mav2.MAVLink(None, sysid, 190)
        self.parser = mav2.MAVLink(None)
        self.messages = []

    def send(self, msg):
        self.sock.sendall(msg.pack(self.mav))

    def wait_for(self, pred, timeout=3.0):
        def found():
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                data = b""
            self.messages += [m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
            return next((m for m in self.messages if pred(m)), None)
        return wait_until(found, timeout, step=0)


def test_tcp_server_serves_many_clients_and_tcp_client_reconnects(start_bridge):
    vport, tport, out_port = free_port(), free_port(), free_port()
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    bridge = start_bridge("-e", f"udpin:127.0.0.1:{vport}", "-e", f"tcpin:127.0.0.1:{tport}",
                          "-e", f"tcpout:127.0.0.1:{out_port}")
    vehicle = UdpVehicle(vport)
    vehicle.start()
    try:
        clients = [TcpStation(socket.create_connection(("127.0.0.1", tport)), 230 + i) for i in range(2)]
        for c in clients:
            assert c.wait_for(from_vehicle("HEARTBEAT")), "TCP client did not see the vehicle"
        clients[0].send(command(clients[0]))
        assert clients[0].wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.target_system == 230)
        time.sleep(0.2)
        assert not clients[1].wait_for(lambda m: m.get_type() == "COMMAND_ACK", timeout=0.2)

        # The tcpout endpoint had nobody to connect to; it keeps retrying and gets through.
        listener.bind(("127.0.0.1", out_port))
        listener.listen()
        listener.settimeout(8)
        conn, _ = listener.accept()
        remote = TcpStation(conn, 220)
        assert remote.wait_for(from_vehicle("HEARTBEAT"))
        # Drop the connection: the bridge reconnects.
        conn.close()
        conn, _ = listener.accept()
        assert TcpStation(conn, 220).wait_for(from_vehicle("HEARTBEAT"))
        conn.close()
        assert bridge.stats()["cli1"]["links"] == 2
    finally:
        vehicle.stopped.set()
        listener.close()
    assert bridge.stop() == 0


def test_udp_client_endpoint_sends_to_a_fixed_station_and_takes_its_replies(start_bridge):
    vport = free_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    bridge = start_bridge("-e", f"udpin:127.0.0.1:{vport}", "-e", f"udpout:127.0.0.1:{gcs.getsockname()[1]}")
    vehicle = UdpVehicle(vport)
    vehicle.start()
    try:
        station = Station(0, 210, sock=gcs)
        assert station.wait_for(from_vehicle("HEARTBEAT")), "udpout endpoint sent nothing"
        # Replies go back to the address the bridge sends from.
        station.dest = station.last_sender
        station.send(command(station))
        assert wait_until(lambda: vehicle.commands_from(210), 2)
    finally:
        vehicle.stopped.set()
    assert bridge.stop() == 0



def test_udp_server_learns_only_mavlink_peers_and_forgets_silent_ones(start_bridge, tmp_path):
    port = free_port()
    config = tmp_path / "bridge.toml"
    config.write_text(f'peer_timeout_s = 0.3\n[[endpoint]]\nname = "gcs"\nurl = "udpin:127.0.0.1:{port}"\n')
    bridge = start_bridge("--config", str(config))
    # A sender of anything but MAVLink (a port scan) never becomes a peer.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as scan:
        scan.sendto(b"GET / HTTP/1.0\r\n\r\n", ("127.0.0.1", port))
    stations = [Station(port, 200 + i) for i in range(2)]
    for s in stations:
        s.heartbeat()
    assert wait_until(lambda: bridge.stats()["gcs"]["links"] == 2, 2)
    time.sleep(0.1)
    assert bridge.stats()["gcs"]["links"] == 2
    # Only one keeps talking; the other expires after its silence.
    end = time.monotonic() + 1.2
    while time.monotonic() < end:
        stations[0].heartbeat()
        time.sleep(0.05)
    assert bridge.stats()["gcs"]["links"] == 1
    assert bridge.stop() == 0


def test_redundant_links_in_a_group_are_deduplicated(start_bridge, tmp_path):
    """The vehicle's frames arrive over two links (radio and LTE, one group): with a de-dup
    window the station gets each once; the same run without the window gets them twice."""
    counts = {}
    for dedup in (200, 0):
        radio, lte, gcs = free_port(), free_port(), free_port()
        config = tmp_path / f"bridge-{dedup}.toml"
        config.write_text(f"""
dedup_ms = {dedup}
[[endpoint]]
name = "radio"
url = "udpin:127.0.0.1:{radio}"
group = "vehicle"
[[endpoint]]
name = "lte"
url = "udpin:127.0.0.1:{lte}"
group = "vehicle"
[[endpoint]]
name = "gcs"
url = "udpin:127.0.0.1:{gcs}"
""")
        bridge = start_bridge("--config", str(config))
        station = Station(gcs, 250)
        station.heartbeat()
        time.sleep(0.1)
        mav = mav2.MAVLink(None, *VEHICLE)
        links = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
        for i in range(20):
            frame = mav.attitude_encode(i, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav)
            for sock, port in zip(links, (radio, lte)):
                sock.sendto(frame, ("127.0.0.1", port))
            time.sleep(0.005)
        time.sleep(0.3)
        station.poll()
        counts[dedup] = len([m for m in station.messages if m.get_type() == "ATTITUDE"])
        if dedup:
            assert bridge.stats()["lte"]["drops"]["duplicate"] + bridge.stats()["radio"]["drops"]["duplicate"] == 20
        assert bridge.stop() == 0
    assert counts == {200: 20, 0: 40}


def test_radio_status_from_the_radio_slows_its_link(start_bridge, tmp_path):
    """A saturated 57,600-baud link runs at about 5,760 B/s until the radio reports a nearly
    full buffer (RADIO_STATUS txbuf 10 %), after which the bridge sends far less."""
    radio = PtyVehicle(tmp_path / "radio")
    vport = free_port()
    bridge = start_bridge("-e", f"serial:{radio.link}:57600", "-e", f"udpin:127.0.0.1:{vport}")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vmav = mav2.MAVLink(None, *VEHICLE)
    radio_mav = mav2.MAVLink(None, 51, 68)  # a SiK radio's own identity

    def rate_over(seconds, txbuf=None):
        """Feeds 10 kB/s of ATTITUDE for `seconds`; returns the bytes/s that came out of the
        link in the second half (after the queue and budget settled)."""
        got, start = 0, time.monotonic()
        next_tick = start
        while (now := time.monotonic()) < start + seconds:
            if now >= next_tick:
                next_tick += 0.02
                for _ in range(5):
                    sock.sendto(vmav.attitude_encode(0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03).pack(vmav),
                                ("127.0.0.1", vport))
                if txbuf is not None:
                    radio.write(radio_mav.radio_status_encode(200, 180, txbuf, 20, 10, 0, 0).pack(radio_mav))
            data = radio.read(0.002)
            if now >= start + seconds / 2:
                got += len(data)
        return got / (seconds / 2)

    full = rate_over(2.0)
    slowed = rate_over(2.0, txbuf=10)
    print(f"link rate {full:.0f} B/s, after RADIO_STATUS txbuf=10: {slowed:.0f} B/s")
    assert 4500 < full < 6500, f"budget of a 57,600-baud link should be ~5,760 B/s, got {full:.0f}"
    assert slowed < full * 0.5
    assert bridge.stop() == 0


def voluntary_switches(pid, tid):
    for line in open(f"/proc/{pid}/task/{tid}/status"):
        if line.startswith("voluntary_ctxt_switches:"):
            return int(line.split()[1])
    raise AssertionError("no voluntary_ctxt_switches")


def test_the_supervisor_thread_sleeps_while_a_radio_feeds_udp(start_bridge):
    """Seen: with no tlog, the supervisor's thread still woke 2-4 times a second for a 1 s tick
    (tlog flush, per-source aging); at a radio's 50 frames/s each wake-up of a second thread
    was a few percent of the bridge's CPU. The UDP thread ages the sources with the clock its
    frames bring; the main thread sleeps until a signal or the stats socket."""
    vport = free_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    bridge = start_bridge("-e", f"udpin:127.0.0.1:{vport}", "-e", f"udpout:127.0.0.1:{gcs.getsockname()[1]}")
    vehicle = UdpVehicle(vport, period=0.02)
    vehicle.start()
    try:
        station = Station(0, 210, sock=gcs)
        assert station.wait_for(from_vehicle("HEARTBEAT")), "udpout endpoint sent nothing"
        pid = bridge.proc.pid
        before = voluntary_switches(pid, pid)
        station.clear()
        time.sleep(3.0)
        woke = voluntary_switches(pid, pid) - before
        station.poll()
        heard = len([m for m in station.messages if m.get_type() == "HEARTBEAT"])
        print(f"main thread woke {woke} times in 3 s while {heard} heartbeats went through")
        assert heard > 100, heard
        assert woke <= 1, f"the supervisor thread woke {woke} times in 3 s of traffic"
    finally:
        vehicle.stopped.set()
    assert bridge.stop() == 0

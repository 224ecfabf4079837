"""The key file mode, the parameter writer under a PARAM_SET flood,
the files the autopilot leaves and writes, and its links' peers — the real `sitl serve` and
`autopilot` binaries on free ports, raw UDP and pymavlink from outside."""

import os
import pathlib
import socket
import stat
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)
from conftest import free_udp_port  # noqa: E402
from kestrel import GCS_SYSID, Vehicle, wait_for  # noqa: E402

RSS_LIMIT_KIB = 16 * 1024


def vm_rss_kib(pid):
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def parse_params_file(path):
    """{name: value} of a parameter file as the autopilot writes it; every line must be
    `NAME value` (a torn or junk file fails here)."""
    values = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        name, value = line.split(" ")
        assert name.isupper() or "_" in name, (n, line)
        values[name] = float(value)
    return values


def test_param_set_flood_keeps_rss_bounded_and_the_file_ends_at_the_final_value(bin_path, tmp_path):
    # Seen: valid LAND_SPEED PARAM_SETs, 20 per datagram, for 20 s: RSS 5.7 MB -> 1.54 GB and
    # the writer still rewriting the file 30 s after the flood.
    v = Vehicle(bin_path, tmp_path)
    try:
        m = v.gcs()
        m.mav.param_request_read_send(1, 1, b"SYSID_THISMAV", -1)
        count = wait_for(m, "PARAM_VALUE", lambda p: p.param_id == "SYSID_THISMAV").param_count
        m.close()
        mav = mavutil.mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
        flood = [
            b"".join(mav.param_set_encode(1, 1, b"LAND_SPEED", 30 + (k * 20 + j) % 160, 9).pack(mav)
                     for j in range(20))
            for k in range(64)
        ]
        final = 137
        last = b"".join(mav.param_set_encode(1, 1, b"LAND_SPEED", final, 9).pack(mav) for _ in range(20))
        samples, stop = [], threading.Event()

        def sample():
            while not stop.is_set():
                samples.append(vm_rss_kib(v.autopilot.pid))
                time.sleep(0.1)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setblocking(False)
        dest = ("127.0.0.1", v.link_port)
        sent, end, i = 0, time.time() + 20, 0
        while time.time() < end:
            for _ in range(256):
                try:
                    s.sendto(flood[i % 64], dest)
                    sent += 1
                except BlockingIOError:
                    pass
                i += 1
        # The flood ends on the final value (UDP under a flood is lossy: a few copies).
        s.setblocking(True)
        for _ in range(5):
            s.sendto(last, dest)
            time.sleep(0.01)
        flood_end = time.time()
        values = None
        while time.time() < flood_end + 1.0:
            if v.params.exists():
                values = parse_params_file(v.params)
                if values.get("LAND_SPEED") == final:
                    break
            time.sleep(0.02)
        took = time.time() - flood_end
        time.sleep(0.5)
        stop.set()
        sampler.join()
        assert v.autopilot.poll() is None, "the autopilot died under the flood"
        print(f"{sent} datagrams ({sent * 20} PARAM_SETs) in 20 s; RSS max {max(samples)} KiB "
              f"of {len(samples)} samples; file final after {took:.2f} s")
        assert sent > 10_000, "not a flood"
        assert max(samples) < RSS_LIMIT_KIB, f"RSS reached {max(samples)} KiB"
        assert values is not None and len(values) == count, values
        assert values["LAND_SPEED"] == final, f"file not at the final value {took:.2f} s after"
        # And it stays there: the writer is not still rewriting older values.
        time.sleep(1.0)
        assert parse_params_file(v.params)["LAND_SPEED"] == final
    finally:
        v.close()


def test_a_strangers_datagram_to_a_udpout_links_socket_changes_nothing(bin_path, tmp_path):
    # Seen: a stranger's DO_SET_MODE to the 0.0.0.0 socket behind a udpout link changed the mode.
    gcs_port = free_udp_port()
    v = Vehicle(bin_path, tmp_path, extra_args=["--link", f"udpout:127.0.0.1:{gcs_port}"])
    try:
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=GCS_SYSID)
        hb = gcs.wait_heartbeat(timeout=10)
        assert hb is not None and hb.custom_mode == 0  # STABILIZE
        vehicle_addr = next(iter(gcs.clients))  # the udpout link's socket
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        smav = mavutil.mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
        alt_hold = smav.command_long_encode(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                            mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2,
                                            0, 0, 0, 0, 0).pack(smav)
        for _ in range(5):
            stranger.sendto(alt_hold, vehicle_addr)
            time.sleep(0.05)
        time.sleep(1.5)
        while gcs.recv_match(blocking=False) is not None:
            pass
        hb = wait_for(gcs, "HEARTBEAT", lambda h: h.get_srcSystem() == 1, timeout=3)
        assert hb.custom_mode == 0, f"a stranger changed the mode to {hb.custom_mode}"
        # The link's own peer still commands it (so the check above can fail).
        gcs.target_system, gcs.target_component = 1, 1
        gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                  mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2, 0, 0, 0, 0, 0)
        ack = wait_for(gcs, "COMMAND_ACK", lambda a: a.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE)
        assert ack is not None and ack.result == 0
        assert wait_for(gcs, "HEARTBEAT", lambda h: h.custom_mode == 2, timeout=3)
    finally:
        v.close()


def test_one_byte_datagrams_from_20_ports_do_not_lock_out_a_new_gcs(bin_path, tmp_path):
    # Seen: 20 one-byte datagrams from 20 ports filled the 16-peer udpin table, so a new GCS
    # got no heartbeat for 30 s.
    v = Vehicle(bin_path, tmp_path)
    try:
        v.gcs().close()  # the vehicle is up
        junk = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(20)]
        for s in junk:
            s.sendto(b"\x00", ("127.0.0.1", v.link_port))
        time.sleep(0.2)
        start = time.time()
        m = v.gcs()
        took = time.time() - start
        assert took < 3.0, f"the new GCS waited {took:.1f} s for a heartbeat"
        m.close()
    finally:
        v.close()


def test_leftover_temp_files_are_removed_at_start(bin_path, tmp_path):
    # Seen: kill -9 during a write leaves `.params.parm.tmpPID` behind, for ever.
    dead_pid = 4_194_300  # above the default pid_max of small machines: no such process
    while pathlib.Path(f"/proc/{dead_pid}").exists():
        dead_pid -= 1
    params = tmp_path / "vehicle.parm"
    left = [tmp_path / f".vehicle.parm.tmp{dead_pid}", tmp_path / f".vehicle.parm.signing.tmp{dead_pid}"]
    for f in left:
        f.write_text("LAND_SPEED 5")
    other = tmp_path / ".vehicle.parm.tmpnotapid"
    other.write_text("keep")
    v = Vehicle(bin_path, tmp_path, params=params)
    try:
        v.gcs().close()
        assert not any(f.exists() for f in left), [f for f in left if f.exists()]
        assert other.exists(), "only files of the temp pattern are removed"
    finally:
        v.close()


def test_signing_key_file_is_0600(bin_path, tmp_path):
    # Seen: the key file was world-readable (0644).
    os.umask(0o022)
    v = Vehicle(bin_path, tmp_path)
    key_file = pathlib.Path(str(v.params) + ".signing")
    try:
        m = v.gcs()
        key = bytes(range(1, 33))
        now = int((time.time() - 1420070400) * 100 * 1000)
        m.mav.setup_signing_send(1, 1, key, now)
        deadline = time.time() + 5
        while time.time() < deadline and not (key_file.exists() and key_file.read_text().strip()):
            time.sleep(0.05)
        assert key_file.read_text().split()[0] == key.hex()
        mode = stat.S_IMODE(key_file.stat().st_mode)
        assert mode == 0o600, f"key file mode {mode:o}"
        m.close()
        assert v.stop_autopilot() == 0
        # A key file others can read (an older version's, or copied) is tightened at start.
        key_file.chmod(0o644)
        v.start_autopilot()
        v.gcs().close()
        mode = stat.S_IMODE(key_file.stat().st_mode)
        assert mode == 0o600, f"key file mode {mode:o} after a start"
    finally:
        v.close()


def test_tcpin_serves_16_clients_and_refuses_more(bin_path, tmp_path):
    # Bounded: each client holds a task, a queue and a framer; a connection flood must not grow it.
    port = free_udp_port()
    v = Vehicle(bin_path, tmp_path, extra_args=["--link", f"tcpin:127.0.0.1:{port}"])
    clients = []
    try:
        v.gcs().close()
        for _ in range(16):
            clients.append(socket.create_connection(("127.0.0.1", port), timeout=5))
        time.sleep(0.3)
        extra = socket.create_connection(("127.0.0.1", port), timeout=5)
        extra.settimeout(3)
        try:
            data = extra.recv(4096)
        except ConnectionResetError:
            data = b""
        assert data == b"", "a 17th client was served"
        for c in clients:
            c.settimeout(3)
            assert c.recv(4096)[:1] == b"\xfd", "the 16 clients get the vehicle's frames"
        # One leaves: a new client is served again.
        clients.pop().close()
        time.sleep(1.5)
        again = socket.create_connection(("127.0.0.1", port), timeout=5)
        again.settimeout(3)
        clients.append(again)
        assert again.recv(4096)[:1] == b"\xfd"
    finally:
        for c in clients:
            c.close()
        v.close()

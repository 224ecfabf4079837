"""The on-board log download (ArduPilot's log protocol) against the real autopilot: MAVProxy's
`log list` / `log download` / `log erase` over UDP, a download through gcs-bridge on a
57,600-baud pseudo-terminal while telemetry keeps its rates, and pymavlink driving the raw
protocol (resume, LOG_REQUEST_END, unknown ids, hostile values). The logs are bytes placed in
the vehicle's --log-dir before it starts: the transfer is byte-level."""

import os
import pathlib
import random
import select
import subprocess
import threading
import time
import tty

import pytest
from pymavlink import mavutil

from conftest import free_udp_port
from kestrel import MavProxy, Vehicle

ALL = 0xFFFFFFFF


def place_logs(log_dir: pathlib.Path, sizes, seed=7):
    """Files 00000001.BIN… of random bytes; their contents by number."""
    log_dir.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed)
    logs = {}
    for n, size in enumerate(sizes, 1):
        logs[n] = rng.randbytes(size)
        (log_dir / f"{n:08}.BIN").write_bytes(logs[n])
    (log_dir / "LASTLOG.TXT").write_text(f"{len(sizes)}\r\n")
    return logs


@pytest.mark.xdist_group("up-11")
def test_mavproxy_lists_downloads_byte_identical_logs_and_erases_them(bin_path, tmp_path):
    logs = place_logs(tmp_path / "logs", [3_000, 61_001, 7_777])
    v = Vehicle(bin_path, tmp_path, extra_args=["--log-dir", str(tmp_path / "logs")])
    mp = MavProxy(tmp_path, f"udpout:127.0.0.1:{v.link_port}", "log", "online system 1")
    try:
        mp.type("log list")
        for n, data in logs.items():
            mp.wait(f"Log {n}  numLogs 3 lastLog 3 size {len(data)}")
        for n, data in logs.items():
            got = tmp_path / f"got{n}.bin"
            mp.type(f"log download {n} {got}")
            mp.wait(f"Finished downloading {got}", 20)
            assert got.read_bytes() == data, f"log {n} differs"
        mp.type("log erase")
        deadline = time.time() + 5
        while list((tmp_path / "logs").glob("*.BIN")) and time.time() < deadline:
            time.sleep(0.1)
        assert not list((tmp_path / "logs").glob("*.BIN")), "the logs are gone"
        mp.type("log list")
        mp.wait("No logs")
    finally:
        mp.close()
        v.close()


def pty_pair(tmp_path):
    """Two pseudo-terminals joined back to back by a relay thread, as a radio pair is: their
    slave paths (the autopilot's end, the bridge's end)."""
    ends = []
    for name in ("vehicle", "bridge"):
        master, slave = os.openpty()
        tty.setraw(slave)
        link = tmp_path / name
        link.symlink_to(os.ttyname(slave))
        ends.append((master, slave, link))
    stop = threading.Event()

    def relay():
        a, b = ends[0][0], ends[1][0]
        while not stop.is_set():
            r, _, _ = select.select([a, b], [], [], 0.1)
            for fd in r:
                try:
                    data = memoryview(os.read(fd, 4096))
                    while data:  # a tty takes part of a write when its buffer is full
                        data = data[os.write(b if fd == a else a, data):]
                except OSError:
                    pass  # EIO while no one has the other end open yet

    t = threading.Thread(target=relay, daemon=True)
    t.start()
    return ends[0][2], ends[1][2], stop


def download(gcs, log_id, size, timeout):
    """A download as MAVProxy starts one: all from 0; after 0.7 s of silence, from the first gap
    on. The bytes, and the messages seen meanwhile (`Seen`)."""
    got, seen = {}, Seen()
    gcs.mav.log_request_data_send(1, 1, log_id, 0, ALL)
    last = time.time()
    deadline = time.time() + timeout
    while sum(len(c) for c in got.values()) < size and time.time() < deadline:
        m = gcs.recv_match(blocking=True, timeout=0.1)
        if m is not None:
            seen.add(m)
            if m.get_type() == "LOG_DATA" and m.id == log_id and m.count:
                got[m.ofs] = bytes(m.data[:m.count])
                last = time.time()
        if time.time() - last > 0.7:
            # From the first gap on (MAVProxy asks for each gap; one request covers them all).
            first = next(o for o in range(0, size, 90) if o not in got)
            gcs.mav.log_request_data_send(1, 1, log_id, first, ALL)
            last = time.time()
    data = b"".join(got[o] for o in sorted(got))
    return data, seen


class Seen:
    """Messages counted by type on the vehicle's clock (ATTITUDE's time_boot_ms): in lockstep
    with the plant that clock runs slower than the wall on a loaded machine, and the rates are
    the vehicle's."""

    def __init__(self):
        self.counts, self.boot_ms = {}, []

    def add(self, m):
        self.counts[m.get_type()] = self.counts.get(m.get_type(), 0) + 1
        if m.get_type() == "ATTITUDE":
            self.boot_ms.append(m.time_boot_ms)

    def rate(self, type_):
        """Per second of vehicle time."""
        return self.counts.get(type_, 0) / self.vehicle_seconds()

    def vehicle_seconds(self):
        return (max(self.boot_ms) - min(self.boot_ms)) / 1000.0


@pytest.mark.xdist_group("up-12")
def test_download_through_the_bridge_on_a_57600_baud_pty_while_telemetry_keeps_its_rates(
        bin_path, tmp_path):
    logs = place_logs(tmp_path / "logs", [12_345])
    vehicle_end, bridge_end, stop_relay = pty_pair(tmp_path)
    gcs_port = free_udp_port()
    bridge = subprocess.Popen(
        [str(bin_path("gcs-bridge")), "--endpoint", f"serial:{bridge_end}:57600",
         "--endpoint", f"udpin:127.0.0.1:{gcs_port}"], stderr=open(tmp_path / "bridge.log", "ab"))
    v = Vehicle(bin_path, tmp_path, extra_args=[
        "--log-dir", str(tmp_path / "logs"), "--link", f"serial:{vehicle_end}:57600"])
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255)
    try:
        deadline = time.time() + 15
        hb = None
        while hb is None and time.time() < deadline:
            gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert hb is not None, "no vehicle heartbeat through the bridge"
        # What MAVProxy asks a vehicle for on a radio: ATTITUDE (EXTRA1) at 10 Hz.
        for stream, hz in [(mavutil.mavlink.MAV_DATA_STREAM_EXTRA1, 10),
                           (mavutil.mavlink.MAV_DATA_STREAM_EXTRA2, 4),
                           (mavutil.mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, 2)]:
            gcs.mav.request_data_stream_send(1, 1, stream, hz, 1)
        time.sleep(1)
        # The rates without a download, measured the same way.
        while gcs.recv_match(blocking=False) is not None:
            pass
        before, q0 = Seen(), time.time()
        while time.time() - q0 < 3:
            m = gcs.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                before.add(m)
        att_before = before.rate("ATTITUDE")
        t0 = time.time()
        data, seen = download(gcs, 1, len(logs[1]), timeout=30)
        t1 = time.time()
        assert data == logs[1], f"{len(data)} of {len(logs[1])} bytes, or they differ"
        elapsed = seen.vehicle_seconds()
        log_rate = len(data) / elapsed
        att, hbs = seen.rate("ATTITUDE"), seen.rate("HEARTBEAT")
        print(f"log {len(data)} B in {elapsed:.1f} s of vehicle time ({t1 - t0:.1f} s wall, "
              f"{log_rate:.0f} B/s); ATTITUDE "
              f"{att_before:.1f} Hz before, {att:.1f} Hz during it; HEARTBEAT {hbs:.2f} Hz")
        assert log_rate <= 0.8 * 5760, "the vehicle keeps to 80 % of the line (its serial budget)"
        assert att_before >= 8.0, f"ATTITUDE at {att_before:.1f} Hz before (10 Hz asked)"
        assert att >= 8.0, f"ATTITUDE at {att:.1f} Hz while downloading (10 Hz asked)"
        assert hbs >= 0.7, f"HEARTBEAT at {hbs:.2f} Hz while downloading"
    finally:
        gcs.close()
        v.close()
        bridge.terminate()
        bridge.wait(timeout=5)
        stop_relay.set()


def data_of(gcs, log_id, ofs, count, quiet=0.5, timeout=10):
    """The LOG_DATA answering one request: until `quiet` s without one."""
    gcs.mav.log_request_data_send(1, 1, log_id, ofs, count)
    chunks, last = [], time.time()
    deadline = time.time() + timeout
    while time.time() - last < quiet and time.time() < deadline:
        m = gcs.recv_match(type="LOG_DATA", blocking=True, timeout=0.1)
        if m is not None:
            chunks.append(m)
            last = time.time()
    return chunks


@pytest.mark.xdist_group("up-11")
def test_raw_protocol_resume_end_unknown_ids_and_hostile_values(bin_path, tmp_path):
    logs = place_logs(tmp_path / "logs", [20_000, 500])
    v = Vehicle(bin_path, tmp_path, extra_args=["--log-dir", str(tmp_path / "logs")])
    gcs = v.gcs()
    try:
        # Resume from an odd offset: the bytes from there, in 90-byte chunks.
        c = data_of(gcs, 1, 12_345, 1_000)
        assert [m.ofs for m in c] == list(range(12_345, 13_345, 90))
        assert b"".join(bytes(m.data[:m.count]) for m in c) == logs[1][12_345:13_345]
        # At the end: one LOG_DATA of count 0.
        c = data_of(gcs, 2, 500, ALL)
        assert [(m.id, m.ofs, m.count) for m in c] == [(2, 500, 0)]
        # LOG_REQUEST_END stops the stream.
        gcs.mav.log_request_data_send(1, 1, 1, 0, ALL)
        gcs.recv_match(type="LOG_DATA", blocking=True, timeout=2)
        gcs.mav.log_request_end_send(1, 1)
        time.sleep(0.3)
        while gcs.recv_match(type="LOG_DATA", blocking=False) is not None:
            pass
        assert gcs.recv_match(type="LOG_DATA", blocking=True, timeout=1.0) is None, "stopped"
        # Unknown ids: no answer.
        for bad in (0, 3, 0xFFFF):
            assert data_of(gcs, bad, 0, ALL) == [], f"id {bad}"
        # Hostile values: huge offsets and counts are answered, and the vehicle flies on.
        assert [(m.ofs, m.count) for m in data_of(gcs, 1, 0xFFFFFFF0, ALL)] == [(0xFFFFFFF0, 0)]
        assert [(m.ofs, m.count) for m in data_of(gcs, 1, 19_990, ALL)] == [(19_990, 10)]
        gcs.mav.log_request_list_send(1, 1, 0xFFFE, 0)
        gcs.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        entries = []
        while (m := gcs.recv_match(type="LOG_ENTRY", blocking=True, timeout=1)) is not None:
            entries.append((m.id, m.num_logs, m.size))
        assert entries == [(1, 2, 20_000), (2, 2, 500)]
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=2) is not None
        assert v.autopilot.poll() is None, "the autopilot is alive"
    finally:
        gcs.close()
        v.close()

"""The on-board DataFlash log (docs/logs.md) as an ArduCopter user meets it: a short flight
(arm, climb, a mode change, land) leaves a `.bin` in the vehicle's log directory that
pymavlink's DFReader reads without a warning and `mavlogdump.py` prints; every record's type
is declared by an FMT before it; IMU and ATT come at their documented rates; ATT's Roll and
Pitch are the ATTITUDE the vehicle sent at the same instants. A SIGKILL mid-flight leaves a
log DFReader reads to its last record. A disk that fills mid-flight stops logging with
ArduPilot's "Out of space for logging", and the vehicle lands as if nothing happened.

The vehicle is `sitl serve` + `autopilot` on free ports (`Vehicle`, the autopilot `sitl up`
starts, with `--log-dir` under the test's tmp path): `sitl up` takes instances 0-9 only and
those belong to other tests."""

import math
import os
import resource
import signal
import struct
import subprocess
import sys
import time
import warnings

import pytest
from pymavlink import DFReader, mavutil

from kestrel import Vehicle, attitude_target, command, wait_for

# The vehicle's clock runs at twice the wall's: every check is on the log's TimeUS.
SPEED = "2"
GUIDED_NOGPS, LAND = 20, 9
# The default LOG_BITMASK and ATTITUDE_FAST: ATT at the loop rate (400 Hz), IMU at 25 Hz (the
# recorder's documented rates, docs/logs.md).
LOG_BITMASK = 176126 | 1
ATT_HZ, IMU_HZ = 400.0, 25.0
# ATT's Roll and Pitch are float32 degrees, ATTITUDE's float32 radians: the log's resolution.
ATT_RESOLUTION_DEG = 1e-3
HEAD = b"\xa3\x95"
FMT_ID, FMT_LEN = 128, 89


def log_files(log_dir):
    return sorted(log_dir.glob("*.BIN"))


def newest_log(log_dir):
    """The file LASTLOG.TXT names."""
    n = int((log_dir / "LASTLOG.TXT").read_text().strip())
    return log_dir / f"{n:08}.BIN"


def walk(data):
    """Every whole record of a log, strictly: (offset, type) per record, the bytes after the
    last whole one. Asserts every record starts with the head and its type was declared by an
    FMT before it (no bytes between records, no record of an unknown type)."""
    lengths = {FMT_ID: FMT_LEN}
    names = {FMT_ID: "FMT"}
    out, pos = [], 0
    while len(data) - pos >= 3:
        assert data[pos:pos + 2] == HEAD, f"no record head at {pos}"
        t = data[pos + 2]
        assert t in lengths, f"record of type {t} at {pos} before (or without) its FMT"
        n = lengths[t]
        if len(data) - pos < n:
            break
        if t == FMT_ID:
            typ, length = data[pos + 3], data[pos + 4]
            lengths[typ] = length
            names[typ] = data[pos + 5:pos + 9].rstrip(b"\0").decode()
        out.append((pos, names[t]))
        pos += n
    return out, len(data) - pos


# A count of what DFReader reads, in a process of its own: it prints its complaints ("bad
# header", "Skipped N bad bytes", "out of data", ...) rather than raising them.
READ = """
import sys, warnings
warnings.simplefilter("error")
from pymavlink import DFReader
log = DFReader.DFReader_binary(sys.argv[1], zero_time_base=True)
n = 0
while log.recv_msg() is not None:
    n += 1
log.close()
print("records", n)
"""


def dfreader_count(path):
    """How many messages DFReader reads from `path`; it must say nothing else (its notice
    that the fast indexer is not installed is about this machine, not the log)."""
    r = subprocess.run([sys.executable, "-W", "error", "-c", READ, str(path)], capture_output=True,
                       text=True, timeout=60)
    out = [line for line in r.stdout.splitlines() + r.stderr.splitlines()
           if "dfindexer" not in line and "PYMAVLINK_FAST_INDEX" not in line]
    assert r.returncode == 0 and len(out) == 1 and out[0].startswith("records "), out[:10]
    return int(out[0].split()[1])


def read_dfreader(path):
    """Every message DFReader gives (in this process, for their fields)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = DFReader.DFReader_binary(str(path), zero_time_base=True)
        msgs = []
        while True:
            m = log.recv_msg()
            if m is None:
                break
            msgs.append(m)
        log.close()
    return msgs


def fly(m, climb_s=2.0, seconds_landing=15.0, attitudes=None):
    """GUIDED_NOGPS, armed, a climb at thrust 0.8 for `climb_s` wall s, a hover, then LAND
    (the mode change) until disarmed. ATTITUDE messages go to `attitudes` as (ms, roll, pitch)."""
    ack = command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                  mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    assert ack is not None and ack.result == 0
    time.sleep(0.5)
    m.set_mode(GUIDED_NOGPS)
    assert wait_for(m, "COMMAND_ACK", lambda a: a.command == 176).result == 0
    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == 0, ack

    def pump(seconds, thrust=None, until=None):
        end = time.time() + seconds
        next_hb = 0.0
        while time.time() < end:
            if time.time() > next_hb:
                m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                     mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = time.time() + 0.5
            if thrust is not None:
                attitude_target(m, 0, thrust)
            msg = m.recv_match(blocking=True, timeout=0.02)
            while msg is not None:
                if msg.get_type() == "ATTITUDE" and attitudes is not None:
                    attitudes.append((msg.time_boot_ms, math.degrees(msg.roll),
                                      math.degrees(msg.pitch)))
                if msg.get_type() == "STATUSTEXT":
                    m.__dict__.setdefault("kestrel_texts", []).append(msg)
                if until is not None and until(msg):
                    return msg
                msg = m.recv_match(blocking=False)
        return None

    pump(climb_s, thrust=0.8)
    pump(1.0, thrust=0.5)
    m.set_mode(LAND)
    disarmed = pump(seconds_landing, until=lambda msg: msg.get_type() == "HEARTBEAT"
                    and msg.get_srcSystem() == 1 and msg.custom_mode == LAND
                    and not msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert disarmed is not None, "did not land and disarm"
    pump(0.5)


def texts(m):
    return [t.text for t in m.__dict__.get("kestrel_texts", [])]


@pytest.mark.xdist_group("up-10")
def test_a_flight_leaves_a_log_pymavlink_reads_clean_at_the_documented_rates(bin_path, tmp_path):
    params = tmp_path / "vehicle.parm"
    params.write_text(f"LOG_BITMASK {LOG_BITMASK}\n")
    v = Vehicle(bin_path, tmp_path, speed=SPEED, params=params)
    attitudes = []
    try:
        m = v.gcs()
        fly(m, attitudes=attitudes)
    finally:
        v.close()
    files = log_files(v.log_dir)
    assert files, f"no log in {v.log_dir}: {sorted(p.name for p in v.log_dir.iterdir())}"
    path = newest_log(v.log_dir)
    data = path.read_bytes()
    records, tail = walk(data)
    assert tail == 0, f"{tail} bytes after the last whole record of a closed log"
    kinds = {name for _, name in records}
    for needed in ("FMT", "PARM", "MODE", "EV", "ATT", "IMU", "MSG"):
        assert needed in kinds, f"no {needed} in {sorted(kinds)}"

    assert dfreader_count(path) == len(records)
    msgs = read_dfreader(path)
    dump = subprocess.run([sys.executable, os.path.join(os.path.dirname(sys.executable), "mavlogdump.py"),
                           "--types", "ATT,MODE", str(path)], capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0 and dump.stderr == "", dump.stderr
    assert "ATT {" in dump.stdout and "MODE {" in dump.stdout, dump.stdout[:500]

    modes = [m.ModeNum for m in msgs if m.get_type() == "MODE"]
    assert modes[-1] == LAND and GUIDED_NOGPS in modes, modes

    def rate(kind):
        t = [x.TimeUS for x in msgs if x.get_type() == kind]
        assert len(t) > 20, (kind, len(t))
        return (len(t) - 1) / ((t[-1] - t[0]) * 1e-6)

    att_hz, imu_hz = rate("ATT"), rate("IMU")
    print(f"{path.name}: {len(data)} bytes, {len(records)} records; ATT {att_hz:.2f} Hz, IMU {imu_hz:.2f} Hz")
    assert abs(att_hz - ATT_HZ) < 0.02 * ATT_HZ, att_hz
    assert abs(imu_hz - IMU_HZ) < 0.02 * IMU_HZ, imu_hz

    # ATT and ATTITUDE of the same steps (2.5 ms apart, so one ATT per millisecond of
    # ATTITUDE's time_boot_ms): the same estimate, to the log's resolution.
    att = {x.TimeUS // 1000: x for x in msgs if x.get_type() == "ATT"}
    common = [(a, att[a[0]]) for a in attitudes if a[0] in att]
    assert len(common) >= 10, f"{len(common)} common instants of {len(attitudes)} ATTITUDEs"
    worst = max(max(abs(r.Roll - roll), abs(r.Pitch - pitch)) for (_, roll, pitch), r in common)
    print(f"ATT vs ATTITUDE at {len(common)} instants: worst {worst:.4f}°")
    assert worst <= ATT_RESOLUTION_DEG, worst


@pytest.mark.xdist_group("up-10")
def test_a_sigkill_mid_flight_leaves_a_log_dfreader_reads_to_its_end(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path, speed=SPEED)
    try:
        m = v.gcs()
        time.sleep(0.5)
        m.set_mode(GUIDED_NOGPS)
        assert wait_for(m, "COMMAND_ACK", lambda a: a.command == 176).result == 0
        ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == 0, ack
        end = time.time() + 2.0
        while time.time() < end:
            attitude_target(m, 0, 0.7)
            time.sleep(0.05)
        v.autopilot.send_signal(signal.SIGKILL)
        v.autopilot.wait(timeout=10)
    finally:
        v.close()
    path = newest_log(v.log_dir)
    data = path.read_bytes()
    records, tail = walk(data)
    # Every whole record, to the last one; at most a cut-off one after it.
    assert dfreader_count(path) == len(records) and len(records) > 100, len(records)
    msgs = read_dfreader(path)
    assert tail < 256, tail
    assert {x.get_type() for x in msgs} >= {"ATT", "IMU", "MODE"}
    print(f"killed: {path.name} {len(data)} bytes, {len(records)} records, {tail} bytes cut off")


def file_size_limit(size_bytes):
    """A preexec_fn that limits the files the autopilot writes to `size_bytes` (RLIMIT_FSIZE;
    SIGXFSZ ignored, so the write that passes it fails with EFBIG, as one on a full disk fails
    with ENOSPC): a disk that fills mid-flight, for any user."""

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (size_bytes, size_bytes))

    return limit


@pytest.mark.xdist_group("up-10")
def test_a_disk_that_fills_mid_flight_stops_logging_and_the_vehicle_lands(bin_path, tmp_path):
    size = 2 << 20
    # The attitude and the IMU at the loop rate fill 2 MiB in seconds.
    params = tmp_path / "vehicle.parm"
    params.write_text(f"LOG_BITMASK {176126 | 1 | (1 << 18)}\nLOG_FILE_MB_FREE 10\n")
    v = Vehicle(bin_path, tmp_path, speed=SPEED, params=params, preexec_fn=file_size_limit(size))
    try:
        m = v.gcs()
        fly(m, climb_s=4.0)
        said = texts(m)
        assert v.autopilot.poll() is None, "the autopilot died"
    finally:
        v.close()
    assert "Out of space for logging" in said, said
    path = newest_log(v.log_dir)
    data = path.read_bytes()
    records, tail = walk(data)
    # What got in is whole records only, and DFReader reads it all.
    assert tail == 0 and dfreader_count(path) == len(records)
    assert size - 64 * 1024 < len(data) <= size, len(data)
    print(f"full at {len(data)} bytes of {size}: {len(records)} records")


@pytest.mark.xdist_group("up-10")
def test_a_disk_below_the_free_space_floor_refuses_the_log_at_arming(bin_path, tmp_path):
    """A real small file system (a tmpfs: needs root) with less free than LOG_FILE_MB_FREE."""
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs",
                                            str(log_dir)], capture_output=True).returncode != 0:
        pytest.skip("no tmpfs to mount (not root); the floor is tested in log_writer.rs")
    try:
        # An old log the floor removes first, then there is still too little.
        (log_dir / "00000001.BIN").write_bytes(b"\0" * 100_000)
        (log_dir / "LASTLOG.TXT").write_text("1\r\n")
        params = tmp_path / "vehicle.parm"
        params.write_text("LOG_FILE_MB_FREE 10\n")
        v = Vehicle(bin_path, tmp_path, speed=SPEED, params=params, log_dir=log_dir)
        try:
            m = v.gcs()
            fly(m, climb_s=1.5)
            said = texts(m)
        finally:
            v.close()
        assert "Out of space for logging" in said, said
        assert log_files(log_dir) == [], "the old log removed, no new one"
    finally:
        subprocess.run(["umount", str(log_dir)], check=False)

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
# With the default LOG_BITMASK (ATTITUDE_MED, IMU): ATT at 10 Hz, IMU at 25 Hz (the
# recorder's documented rates, docs/logs.md).
ATT_HZ, IMU_HZ = 10.0, 25.0
# ATT's Roll and Pitch are centidegrees: the log's resolution.
ATT_RESOLUTION_DEG = 0.01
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
    v = Vehicle(bin_path, tmp_path, speed=SPEED)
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

    # ATT and ATTITUDE at the same vehicle instants: the same estimate, to the log's resolution.
    att = {x.TimeUS // 1000: x for x in msgs if x.get_type() == "ATT" and x.TimeUS % 1000 == 0}
    common = [(a, att[a[0]]) for a in attitudes if a[0] in att]
    assert len(common) >= 10, f"{len(common)} common instants of {len(attitudes)} ATTITUDEs"
    worst = max(max(abs(r.Roll - roll), abs(r.Pitch - pitch)) for (_, roll, pitch), r in common)
    print(f"ATT vs ATTITUDE at {len(common)} instants: worst {worst:.4f}°")
    assert worst <= ATT_RESOLUTION_DEG / 2 + 1e-4, worst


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


def small_disk(log_dir, floor_bytes, room_bytes):
    """A log directory with `room_bytes` to fill above the free-space floor: a tmpfs of floor +
    room where we may mount one (root); else a file-size limit of `room_bytes` on the
    autopilot (RLIMIT_FSIZE, SIGXFSZ ignored, so the write fails with EFBIG as a full disk's
    with ENOSPC). Returns (preexec_fn, unmount, size)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    if os.geteuid() == 0:
        size = floor_bytes + room_bytes
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(log_dir)],
                           capture_output=True)
        if r.returncode == 0:
            return None, lambda: subprocess.run(["umount", str(log_dir)], check=False), size

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (room_bytes, room_bytes))

    return limit, lambda: None, room_bytes


@pytest.mark.xdist_group("up-10")
def test_a_disk_that_fills_mid_flight_stops_logging_and_the_vehicle_lands(bin_path, tmp_path):
    log_dir = tmp_path / "logs"
    # LOG_FILE_MB_FREE's least, 10 MB, is kept free; then 2 MiB fill (a tmpfs), or a file-size
    # limit of 2 MiB where no tmpfs can be mounted.
    floor_mb = 10
    preexec, unmount, size = small_disk(log_dir, floor_mb * (1 << 20), 2 << 20)
    # The attitude and the IMU at the loop rate fill 2 MiB in seconds.
    params = tmp_path / "vehicle.parm"
    params.write_text(f"LOG_BITMASK {176126 | 1 | (1 << 18)}\nLOG_FILE_MB_FREE {floor_mb}\n")
    try:
        v = Vehicle(bin_path, tmp_path, speed=SPEED, params=params, log_dir=log_dir,
                    preexec_fn=preexec)
        try:
            m = v.gcs()
            fly(m, climb_s=4.0)
            said = texts(m)
            assert v.autopilot.poll() is None, "the autopilot died"
        finally:
            v.close()
        assert "Out of space for logging" in said, said
        path = newest_log(log_dir)
        data = path.read_bytes()
        records, tail = walk(data)
        # What got in is whole records only, and DFReader reads it all.
        assert tail == 0 and dfreader_count(path) == len(records)
        print(f"full at {len(data)} bytes of {size}: {len(records)} records")
    finally:
        unmount()

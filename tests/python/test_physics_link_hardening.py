"""Physics-link hardening: while `sitl up` hovers a vehicle, a stranger
floods both ends of the physics link: 1,000 junk datagrams and 1,000 foreign servo packets at
each of the plant's and the autopilot's sockets, and 1,000 spoofed state replies (the seen
values: timestamp 1e300 and 1e6, gyro/accel 1e308, a zero quaternion, and a plausible 90° roll
at 30 m) from the stranger's address at the autopilot's. The vehicle must not notice: altitude
within 0.5 m, tilt within 5°, no plant reset, no frame offset (no resends), nothing taken.
Seeded: the seed is printed."""

import json
import math
import os
import random
import re
import socket
import struct
import threading
import time

import pytest
from pymavlink import mavutil

from kestrel import SitlUp, arm_guided, command, up_ports

INSTANCE = 9
ALT_BAND_M = 0.5
TILT_MAX_DEG = 5.0
N = 1000
SEED = int(os.environ.get("KESTREL_FUZZ_SEED", "11"))


def children(pid):
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(p) for p in f.read().split()]


def udp_sockets(pid):
    """(local port, remote port) of every UDP socket of process `pid`, from /proc/net/udp."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    found = []
    with open("/proc/net/udp") as f:
        next(f)
        for line in f:
            cols = line.split()
            if cols[9] in inodes:
                found.append((int(cols[1].split(":")[1], 16), int(cols[2].split(":")[1], 16)))
    return found


def autopilot_physics_ports(up, plant_port):
    """The autopilot's physics socket: the one connected to the plant. (A build whose socket is
    not connected gets every UDP socket of the autopilot flooded.)"""
    deadline = time.monotonic() + 5
    while not (kids := children(up.proc.pid)):
        assert time.monotonic() < deadline, "no autopilot child"
        time.sleep(0.1)
    socks = udp_sockets(kids[0])
    connected = [local for local, remote in socks if remote == plant_port]
    return connected or [local for local, _ in socks]


def servo(rate, count, pwm):
    return struct.pack("<HHI16H", 18458, rate, count, *([pwm] * 4 + [0] * 12))


def junk(rng):
    return bytes(rng.getrandbits(8) for _ in range(rng.choice([1, 7, 39, 41, 100, 300])))


def foreign_servo(rng):
    # Well-formed packets a plant would take from its peer: the seen reset (count 1, 1500),
    # a counter at 2³² − 1 with motors off, full throttle at counts just ahead.
    return servo(400, rng.choice([1, 0xFFFFFFFF, rng.randrange(1, 1 << 20)]), rng.choice([0, 1000, 1500, 2000]))


def spoofed_reply(rng, i):
    q = [1.0, 0.0, 0.0, 0.0]
    r = {"timestamp": 5.0 + i / 400, "imu": {"gyro": [0, 0, 0], "accel_body": [0, 0, -9.81]},
         "position": [0, 0, -1], "velocity": [0, 0, 0], "quaternion": q}
    kind = i % 5
    if kind == 0:
        r["timestamp"] = 1e300
    elif kind == 1:
        r["timestamp"] = 1e6
    elif kind == 2:
        r["imu"] = {"gyro": [1e308, 1e308, 0], "accel_body": [1e308, 0, -1e308]}
    elif kind == 3:
        r["quaternion"] = [0, 0, 0, 0]
    else:
        r["quaternion"] = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]
        r["position"] = [0, 0, -30]
    return ("\n" + json.dumps(r) + "\n").encode()


def flood(plant_port, ap_ports, seed, done):
    rng = random.Random(seed)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    sends = []
    for i in range(N):
        sends.append((junk(rng), plant_port))
        sends.append((foreign_servo(rng), plant_port))
        for p in ap_ports:
            sends.append((junk(rng), p))
            sends.append((foreign_servo(rng), p))
            sends.append((spoofed_reply(rng, i), p))
    rng.shuffle(sends)
    t0 = time.monotonic()
    for k, (data, port) in enumerate(sends):
        try:
            s.sendto(data, ("127.0.0.1", port))
        except OSError:
            pass  # ICMP port unreachable from a connected socket's refusal
        if k % 10 == 9:
            time.sleep(0.008)  # ~6 s for the 6,000 datagrams: the flood spans the hover
    done.append(time.monotonic() - t0)
    s.close()


class Recorder:
    def __init__(self, m):
        self.m = m
        self.height = []
        self.tilt = []
        self.texts = []
        self.modes = []
        self.last_beat = 0.0

    def fly(self, seconds, thrust=0.5):
        end = time.monotonic() + seconds
        next_target = 0.0
        while (now := time.monotonic()) < end:
            if now - self.last_beat >= 1.0:
                self.m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.last_beat = now
            if now >= next_target:
                self.m.mav.set_attitude_target_send(0, self.m.target_system, 1, 0b00000111, [1, 0, 0, 0], 0, 0, 0,
                                                    thrust)
                next_target = now + 0.05
            msg = self.m.recv_match(blocking=True, timeout=0.01)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                self.height.append((msg.time_boot_ms, -msg.z))
            elif kind == "ATTITUDE":
                tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(msg.roll) * math.cos(msg.pitch)))))
                self.tilt.append((msg.time_boot_ms, tilt))
            elif kind == "STATUSTEXT":
                self.texts.append(msg.text)
            elif kind == "HEARTBEAT" and msg.get_srcSystem() == self.m.target_system:
                self.modes.append((msg.custom_mode, bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)))


@pytest.mark.xdist_group("up-9")
def test_a_strangers_flood_of_both_physics_sockets_changes_nothing_while_hovering(bin_path):
    print(f"seed {SEED} (KESTREL_FUZZ_SEED={SEED} replays it)")
    plant_port = up_ports(INSTANCE)[0]
    up = SitlUp(bin_path, "--instance", str(INSTANCE))
    err = ""
    try:
        m = up.connect(INSTANCE)
        for msgid in (mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            assert command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 20_000).result == 0
        ap_ports = autopilot_physics_ports(up, plant_port)
        print(f"autopilot physics socket(s): {ap_ports}")
        rec = Recorder(m)
        arm_guided(m)
        rec.fly(3.0, thrust=0.8)
        rec.fly(2.5)  # settle into the hover
        t_ref = rec.height[-1][0]
        ref = [h for t, h in rec.height if t >= t_ref - 500]
        h0 = sum(ref) / len(ref)
        assert h0 > 1.0, f"hovering at only {h0:.2f} m"
        since = rec.height[-1][0]
        done = []
        flooder = threading.Thread(target=flood, args=(plant_port, ap_ports, SEED, done))
        flooder.start()
        while flooder.is_alive():
            rec.fly(0.5)
        flooder.join()
        rec.fly(2.0)
        print(f"flood of {N * (2 + 3 * len(ap_ports))} datagrams took {done[0]:.1f} s")
        heights = [h for t, h in rec.height if t >= since]
        tilts = [a for t, a in rec.tilt if t >= since]
        worst_h = max(abs(h - h0) for h in heights)
        worst_tilt = max(tilts)
        print(f"hover at {h0:.2f} m: altitude within {worst_h:.3f} m, tilt within {worst_tilt:.2f}° "
              f"({len(heights)} positions, {len(tilts)} attitudes)")
        assert len(heights) > 100 and len(tilts) > 100, "telemetry kept coming"
        assert worst_h <= ALT_BAND_M, f"altitude off by {worst_h:.2f} m"
        assert worst_tilt <= TILT_MAX_DEG, f"tilted {worst_tilt:.1f}°"
        assert rec.modes[-1] == (20, True), f"still GUIDED_NOGPS and armed: {rec.modes[-3:]}"
        assert not any("plant" in t.lower() or "Sensors" in t for t in rec.texts), rec.texts
    finally:
        code, _, err = up.stop()
    assert code == 0, err
    stats = re.search(r"plant \d+: stepped (\d+) frames, (\d+) duplicates, (\d+) resets.*", err)
    assert stats, err
    print(stats.group(0))
    duplicates, resets = int(stats.group(2)), int(stats.group(3))
    assert resets == 0, f"the plant was reset: {stats.group(0)}"
    # Each foreign datagram used to cost a resend and a frame of lag: now none does.
    assert duplicates < 20, f"the autopilot resent frames: {stats.group(0)}"
    assert f"rejected {N} foreign_peer" in stats.group(0), stats.group(0)
    junk_kinds = sum(int(n) for n in re.findall(r"rejected (\d+) (?:short|oversize|bad_magic|length_mismatch)",
                                                 stats.group(0)))
    assert junk_kinds == N, stats.group(0)
    # The autopilot never saw a spoofed reply: the kernel dropped them at its connected socket.
    assert "0 undecodable" in err and "bad plant data: none" in err, err

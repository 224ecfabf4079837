"""End to end: structured MAVLink fuzz of a hovering vehicle.

`sitl up --speed 4`, arm and hover in GUIDED_NOGPS (as test_flight.py does), then 60 s of vehicle
time of structured fuzz at 800 frames per vehicle second (3200/s wall at speed 4) from pymavlink:
every message class of `mavutil.mavlink.mavlink_map` with extreme values per field type, seeded
(the seed is printed; KESTREL_FUZZ_SEED overrides it), with a level attitude target at 20 Hz of
vehicle time among them. Throughout, the tilt from ATTITUDE never passes ANGLE_MAX + 5°.

Left out of the fuzz, because they end a hover on purpose (docs/autopilot-mavlink.md): a disarm
with the force code (COMPONENT_ARM_DISARM p1 0, p2 21196), NAV_LAND, DO_SET_MODE and SET_MODE to
STABILIZE, ALT_HOLD or LAND; PARAM_SET (parameters retune the vehicle itself: gains, ANGLE_MAX);
SETUP_SIGNING (a key would make the vehicle drop this script's own unsigned frames)."""

import math
import os
import random
import struct
import time

os.environ.setdefault("MAVLINK20", "1")
import pytest
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)

from kestrel import SitlUp, arm_guided, attitude_target, latest, wait_for

SPEED = 4
FRAMES_PER_VEHICLE_S = 800
FUZZ_VEHICLE_S = 60.0
ANGLE_MAX_DEG = 30.0
POOL = 6000
WALL_MAX_S = 100.0

mav = mavutil.mavlink
FLOATS = [0.0, -0.0, 1.0, -1.0, 0.5, 1e-30, 1e30, -1e30, 3.4028235e38, math.nan, math.inf, -math.inf]
INTS = {
    "int8_t": [0, 1, -1, 127, -128],
    "uint8_t": [0, 1, 2, 4, 7, 20, 127, 128, 255],
    "int16_t": [0, 1, -1, 1000, -1000, 32767, -32768],
    "uint16_t": [0, 1, 400, 1000, 1500, 2000, 21196, 65535],
    "int32_t": [0, 1, -1, 2**31 - 1, -(2**31)],
    "uint32_t": [0, 1, 2, 4, 9, 20, 2**32 - 1],
    "int64_t": [0, -1, 2**63 - 1, -(2**63)],
    "uint64_t": [0, 1, 2**64 - 1],
}
COMMANDS = [400, 176, 511, 510, 512, 520, 22, 21]


def value(rng, ftype):
    if ftype in ("float", "double"):
        return rng.choice(FLOATS)
    if ftype == "char":
        return None
    return rng.choice(INTS[ftype])


def hostile(rng, cls):
    """One instance of `cls` with extreme values in every field, or None if left out."""
    args = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        length = lengths.get(name, 0)
        if ftype == "char":
            args.append(bytes(rng.choice([0, 0xFF, 0x41, 0x80]) for _ in range(max(length, 1))))
        elif length:
            args.append([value(rng, ftype) for _ in range(length)])
        elif name == "command" and cls.msgname in ("COMMAND_LONG", "COMMAND_INT"):
            args.append(rng.choice(COMMANDS) if rng.random() < 0.5 else rng.randrange(65536))
        elif name in ("target_system", "target") and rng.random() < 0.7:
            args.append(1)
        elif name == "target_component" and rng.random() < 0.7:
            args.append(1)
        else:
            args.append(value(rng, ftype))
    msg = cls(*args)
    if cls.msgname in ("PARAM_SET", "SETUP_SIGNING"):
        return None
    if cls.msgname == "SET_MODE" and msg.custom_mode in (0, 2, 9):
        return None
    if cls.msgname in ("COMMAND_LONG", "COMMAND_INT"):
        if msg.command == 21 or (msg.command == 176 and msg.param2 in (0.0, 2.0, 9.0)):
            return None
        if msg.command == 400 and msg.param1 == 0.0 and msg.param2 == 21196.0:
            return None
    return msg


def half_turn(rng, m):
    """The sweep's flip: a half turn about a horizontal axis (q = [0, cos a, sin a, 0]), type_mask 7."""
    a = rng.uniform(-math.pi, math.pi)
    return mav.MAVLink_set_attitude_target_message(
        0, 1, 1, 7, [0.0, math.cos(a), math.sin(a), 0.0], 0, 0, 0, 0.5).pack(m.mav)


def pool(m, seed):
    """Packed frames: every message class once, then random ones; one in 20 a half-turn target
    (what tumbled the vehicle before)."""
    rng = random.Random(seed)
    classes = [mav.mavlink_map[k] for k in sorted(mav.mavlink_map)]
    frames, left_out = [], 0
    k = 0
    while len(frames) < POOL:
        if k > len(classes) and rng.random() < 0.05:
            frames.append(half_turn(rng, m))
        cls = classes[k] if k < len(classes) else rng.choice(classes)
        k += 1
        try:
            msg = hostile(rng, cls)
        except (struct.error, TypeError, ValueError):
            left_out += 1
            continue
        if msg is None:
            left_out += 1
            continue
        try:
            frames.append(msg.pack(m.mav))
        except (struct.error, TypeError, ValueError, OverflowError):
            left_out += 1
    return frames, left_out, len(classes)


def tilt_deg(a):
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(a.roll) * math.cos(a.pitch)))))


@pytest.mark.xdist_group("up-6")
def test_structured_fuzz_at_800_frames_per_s_while_hovering_keeps_the_tilt_within_angle_max(bin_path):
    seed = int(os.environ.get("KESTREL_FUZZ_SEED", "1111"))
    print(f"seed {seed} (KESTREL_FUZZ_SEED={seed} to reproduce)")
    up = SitlUp(bin_path, "--instance", "6", "--speed", str(SPEED))
    try:
        m = up.connect(6)
        m.mav.command_long_send(m.target_system, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                mav.MAVLINK_MSG_ID_ATTITUDE, 20_000, 0, 0, 0, 0, 0)
        arm_guided(m)
        # Climb for 4 s of vehicle time, then hover.
        for _ in range(20):
            attitude_target(m, 0, 0.8)
            time.sleep(0.05)
        attitude_target(m, 0, 0.5)
        frames, left_out, classes = pool(m, seed)
        start = latest(m, "ATTITUDE", timeout=5).time_boot_ms / 1000.0
        t, sent, worst, nexttarget = start, 0, 0.0, start
        # 15 s at speed 4 on a quiet machine; a loaded one runs slower (vehicle time counts).
        wall_end = time.monotonic() + WALL_MAX_S
        while t - start < FUZZ_VEHICLE_S and time.monotonic() < wall_end:
            while (a := m.recv_match(type="ATTITUDE", blocking=False)) is not None:
                t = max(t, a.time_boot_ms / 1000.0)
                worst = max(worst, tilt_deg(a))
                assert not math.isnan(a.roll), "ATTITUDE NaN"
                assert worst <= ANGLE_MAX_DEG + 5.0, (
                    f"seed {seed}: tilt {worst:.1f} deg after {t - start:.1f} s of fuzz")
            due = int((t - start) * FRAMES_PER_VEHICLE_S) + 40
            while sent < due:
                m.write(frames[sent % len(frames)])
                sent += 1
            if t >= nexttarget:
                attitude_target(m, 0, 0.5)
                nexttarget = t + 0.05
            time.sleep(0.002)
        print(f"{sent} frames of {classes} classes ({left_out} left out) over {t - start:.1f} s "
              f"of vehicle time; worst tilt {worst:.1f} deg")
        assert t - start >= FUZZ_VEHICLE_S, f"only {t - start:.1f} s of vehicle time in {WALL_MAX_S} s wall"
        hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == m.target_system, timeout=5)
        assert hb is not None and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, "still armed"
    finally:
        up.stop()

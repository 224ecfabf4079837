"""Flight tests: `sitl up` as a user runs it, flown by pymavlink over its API port at
--speed 1 (a live vehicle: wall and vehicle time agree). Arm in GUIDED_NOGPS, climb with
thrust-as-climb-rate, hold hover, follow 10° roll and pitch steps measured from ATTITUDE
telemetry, LAND; the GCS failsafe; two vehicles at once. Timing is read from the vehicle's own
clock (time_boot_ms), never from the script's."""

import math
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil

from conftest import REPO
from kestrel import SitlUp, arm_guided, attitude_target, command, set_param, wait_for

# Telemetry for the step measurements: ATTITUDE and the ATTITUDE_TARGET echo at 100 Hz.
INTERVAL_US = 10_000
RESOLUTION_S = INTERVAL_US / 1e6
STEP_DEG = 10.0
# The controller bounds (docs/design.md §7) for the default controller (feed-forward on): rise 10-90 %,
# overshoot, settling into ±2 % for good, steady error. Measured on the attitude the vehicle
# reports, which is its estimate from the noisy IMU.
RISE_MAX_S = 0.18
OVERSHOOT_MAX_PCT = 2.0
SETTLE_BAND_DEG = 0.02 * STEP_DEG
SETTLE_MAX_S = 0.33
STEADY_MAX_DEG = 0.05
# Landed: the estimated height (barometer, datum from one sample at boot) within this of 0, m.
LANDED_HEIGHT_M = 0.4


def stream_fast(m):
    for msgid in (mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET):
        ack = command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, INTERVAL_US)
        assert ack is not None and ack.result == 0


class Pilot:
    """Sends a GCS heartbeat (1 Hz) and the attitude target (20 Hz) while it records the
    vehicle's telemetry, on the vehicle's clock."""

    def __init__(self, m):
        self.m = m
        self.attitude = []  # (t_s, roll_deg, pitch_deg)
        self.target = []  # (t_s, roll_deg, pitch_deg)
        self.position = []  # (t_s, z_m, vz_m_s) NED
        self.heartbeats = []  # (t_s wall, HEARTBEAT)
        self.texts = []  # STATUSTEXT texts
        self.last_beat = 0.0
        self.beating = True

    def fly(self, seconds, roll=0.0, pitch=0.0, thrust=0.5):
        end = time.monotonic() + seconds
        next_target = 0.0
        while (now := time.monotonic()) < end:
            if self.beating and now - self.last_beat >= 1.0:
                self.m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.last_beat = now
            if thrust is not None and now >= next_target:
                attitude_target(self.m, roll, thrust, pitch)
                next_target = now + 0.05
            msg = self.m.recv_match(blocking=True, timeout=0.01)
            if msg is not None:
                self.record(msg)

    def record(self, msg):
        kind = msg.get_type()
        if msg.get_srcSystem() != self.m.target_system:
            raise AssertionError(f"{kind} from sysid {msg.get_srcSystem()} on vehicle {self.m.target_system}'s port")
        if kind == "ATTITUDE":
            self.attitude.append((msg.time_boot_ms / 1e3, math.degrees(msg.roll), math.degrees(msg.pitch)))
        elif kind == "ATTITUDE_TARGET":
            w, x, y, z = msg.q
            roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
            pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
            self.target.append((msg.time_boot_ms / 1e3, math.degrees(roll), math.degrees(pitch)))
        elif kind == "LOCAL_POSITION_NED":
            self.position.append((msg.time_boot_ms / 1e3, msg.z, msg.vz))
        elif kind == "HEARTBEAT":
            self.heartbeats.append((time.monotonic(), msg))
        elif kind == "STATUSTEXT":
            self.texts.append(msg.text)

    def height(self):
        return -self.position[-1][1]

    def step_metrics(self, axis, since_s):
        """Rise (10-90 %), overshoot, settling into the band and steady error of the step that
        the target echo shows after `since_s`, from ATTITUDE (axis 1 roll, 2 pitch)."""
        t_step = next(t for t, *tg in self.target if t > since_s and tg[axis - 1] > STEP_DEG / 2)
        # The echo is sampled every interval: the step was accepted within one interval before.
        t_step -= RESOLUTION_S
        hold = [(t, a[axis - 1]) for t, *a in self.attitude if t_step <= t]
        end = next((t for t, *tg in self.target if t > t_step and tg[axis - 1] < STEP_DEG / 2), hold[-1][0])
        hold = [(t, a) for t, a in hold if t < end]
        assert end - t_step > 1.0 and len(hold) > 80, "the step was not held for a second at 100 Hz"

        def crossing(level):
            for (t0, a0), (t1, a1) in zip(hold, hold[1:]):
                if a0 < level <= a1:
                    return t0 + (t1 - t0) * (level - a0) / (a1 - a0)
            raise AssertionError(f"never crossed {level}°")

        rise = crossing(0.9 * STEP_DEG) - crossing(0.1 * STEP_DEG)
        overshoot = 100 * (max(a for _, a in hold) - STEP_DEG) / STEP_DEG
        outside = [t for t, a in hold if abs(a - STEP_DEG) > SETTLE_BAND_DEG]
        settling = (outside[-1] - t_step) if outside else 0.0
        tail = [a for t, a in hold if t > end - 0.4]
        steady = abs(sum(tail) / len(tail) - STEP_DEG)
        return rise, overshoot, settling, steady


def check_step(pilot, axis, since, label="", settle=True):
    """The step after `since` (axis 1 roll, 2 pitch) within the controller bounds plus one
    telemetry period (`settle` False: rise and overshoot only, not settling and steady error)."""
    rise, overshoot, settling, steady = pilot.step_metrics(axis, since)
    name = label + ("roll" if axis == 1 else "pitch")
    print(f"{name}: rise {rise:.3f} s, overshoot {overshoot:.1f} %, settling {settling:.3f} s, steady {steady:.3f}°")
    assert rise <= RISE_MAX_S + RESOLUTION_S, f"{name} rise {rise:.3f} s"
    assert overshoot <= OVERSHOOT_MAX_PCT, f"{name} overshoot {overshoot:.1f} %"
    assert not settle or settling <= SETTLE_MAX_S + RESOLUTION_S, f"{name} settling {settling:.3f} s"
    assert not settle or steady <= STEADY_MAX_DEG, f"{name} steady error {steady:.3f}°"


@pytest.mark.xdist_group("up-3-4")
def test_arm_climb_hover_steps_and_land(bin_path):
    arm_climb_hover_steps_and_land(bin_path, 4)


def arm_climb_hover_steps_and_land(bin_path, instance, *up_args, label="", hover_band_m=0.3, settle=True):
    """The flight of the test above on `sitl up --instance N [up_args]` (test_hw_sim.py flies
    it with `--hw-sim`); `hover_band_m` None leaves the hover's height band unchecked, `settle`
    False the steps' settling time and steady error."""
    up = SitlUp(bin_path, "--instance", str(instance), *up_args)
    try:
        m = up.connect(instance)
        stream_fast(m)
        pilot = Pilot(m)
        arm_guided(m)
        # Climb: thrust above 0.5 is a climb rate.
        pilot.fly(3.0, thrust=0.8)
        climbed = pilot.height()
        assert climbed > 1.0, f"climbed only {climbed:.2f} m in 3 s at thrust 0.8"
        assert pilot.position[-1][2] < -0.3, "still climbing while thrust stays above 0.5"
        # Hover: thrust 0.5 holds the height.
        pilot.fly(1.0)
        held_from = pilot.height()
        pilot.fly(2.0)
        print(f"{label}hover: {abs(pilot.height() - held_from):.3f} m in 2 s")
        if hover_band_m is not None:
            assert abs(pilot.height() - held_from) < hover_band_m, "hover drifted in height"
        # 10° roll step and back, then a 10° pitch step and back.
        for axis, kw in ((1, {"roll": STEP_DEG}), (2, {"pitch": STEP_DEG})):
            since = pilot.attitude[-1][0]
            pilot.fly(1.5, **kw)
            pilot.fly(1.5)
            check_step(pilot, axis, since, label, settle)
        # LAND: down at LAND_SPEED, disarmed on touchdown.
        m.set_mode("LAND")
        assert wait_for(m, "COMMAND_ACK", lambda a: a.command == 176).result == 0
        pilot.fly(12.0, thrust=None)
        # The height is the estimate's, on the barometer: its datum is the first sample at boot,
        # so a vehicle on the ground reads within a few decimetres of 0, not exactly 0.
        assert pilot.height() < LANDED_HEIGHT_M, f"still {pilot.height():.2f} m up"
        last = [hb for _, hb in pilot.heartbeats][-1]
        assert not last.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "landed but still armed"
        assert last.custom_mode == 9
    finally:
        code, out, err = up.stop()
    assert code == 0, err


@pytest.mark.xdist_group("up-3-4")
def test_gcs_failsafe_lands_and_disarms_when_the_script_stops_its_heartbeat(bin_path):
    up = SitlUp(bin_path, "--instance", "4")
    try:
        m = up.connect(4)
        pilot = Pilot(m)
        # 5: LAND where it is (1 comes home, RTL: sitl/tests/position.rs flies that).
        assert set_param(m, "FS_GCS_ENABLE", 5).param_value == 5
        assert set_param(m, "FS_GCS_TIMEOUT", 2).param_value == 2
        arm_guided(m)
        pilot.fly(2.5, thrust=0.8)
        assert pilot.height() > 0.8
        # The script stops its heartbeat (its attitude targets go on, so only the GCS is lost).
        pilot.beating = False
        pilot.fly(14.0)
        assert any("GCS" in t for t in pilot.texts), f"no GCS failsafe said: {pilot.texts}"
        modes = [(hb.custom_mode, bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
                 for _, hb in pilot.heartbeats]
        assert (9, True) in modes, f"never switched to LAND: {modes}"
        assert modes[-1] == (9, False), f"did not disarm after landing: {modes[-3:]}"
        assert pilot.height() < LANDED_HEIGHT_M
    finally:
        code, _, err = up.stop()
    assert code == 0, err


@pytest.mark.xdist_group("up-3-4")
def test_two_vehicles_fly_at_once_without_crosstalk(bin_path):
    up = SitlUp(bin_path, "--instance", "3", "--count", "2")
    try:
        pilots = [Pilot(up.connect(n)) for n in (3, 4)]
        for p in pilots:
            arm_guided(p.m)

        failures = []

        def mission(pilot, kw):
            try:
                # 3 s: from the ground a 2 s climb ends at 0.6-1.0 m, too near the 0.8 m check below
                # (the climb rate itself is test_arm_climb's); this test is about crosstalk.
                pilot.fly(3.0, thrust=0.8)
                pilot.fly(2.0, **kw)
            except Exception as e:  # a thread's assertion must fail the test, not just the thread
                failures.append(e)

        flights = [threading.Thread(target=mission, args=(p, kw))
                   for p, kw in zip(pilots, ({"roll": STEP_DEG}, {"pitch": -STEP_DEG}))]
        for f in flights:
            f.start()
        for f in flights:
            f.join()
        assert not failures, failures
        for p, (want_roll, want_pitch) in zip(pilots, ((STEP_DEG, 0.0), (0.0, -STEP_DEG))):
            end = p.attitude[-1][0]
            tail = [(r, q) for t, r, q in p.attitude if t > end - 0.5]
            roll = sum(r for r, _ in tail) / len(tail)
            pitch = sum(q for _, q in tail) / len(tail)
            assert abs(roll - want_roll) < 0.5 and abs(pitch - want_pitch) < 0.5, \
                f"vehicle {p.m.target_system}: roll {roll:.2f}, pitch {pitch:.2f}"
            assert p.height() > 0.8
        # Landing one leaves the other flying.
        first, second = pilots
        first.m.set_mode("LAND")
        assert wait_for(first.m, "COMMAND_ACK", lambda a: a.command == 176).result == 0
        second.fly(0.5)
        assert wait_for(second.m, "HEARTBEAT", lambda h: h.custom_mode == 20 and
                        h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, timeout=3)
    finally:
        code, _, err = up.stop()
    assert code == 0, err


@pytest.mark.xdist_group("up-3-4")
def test_readme_script_flies_its_attitude_step(bin_path):
    script = (REPO / "examples" / "attitude_step.py").read_text()
    assert len(script.splitlines()) <= 20
    assert script in (REPO / "README.md").read_text(), "README must show examples/attitude_step.py as it is"
    up = SitlUp(bin_path, "--instance", "3")
    try:
        run = subprocess.run([sys.executable, str(REPO / "examples" / "attitude_step.py"), "udpin:0.0.0.0:14543"],
                             capture_output=True, text=True, timeout=60)
    finally:
        code, _, err = up.stop()
    assert run.returncode == 0, run.stderr
    rolls = [float(line.split("roll")[1].rstrip("°")) for line in run.stdout.splitlines() if "roll" in line]
    assert max(rolls) > 9.5 and abs(rolls[-1]) < 1.0, rolls
    assert code == 0, err

"""RC override and manual control expire and release as in ArduCopter: the
real `sitl serve` and `autopilot` binaries at --speed 5, pymavlink as the GCS. Seen: one
RC_CHANNELS_OVERRIDE with ch3 = 1700 in ALT_HOLD climbed for over 13 s; ch3 = 0 did not stop
it; a value left over from one client made a later client's ALT_HOLD climb 4.5 m with no input.
Every time here is the vehicle's (time_boot_ms); RC_OVERRIDE_TIME is 3 s."""

import time

import pytest
from pymavlink import mavutil

from kestrel import Vehicle, attitude_target, command, wait_position_ok

SPEED = 5
RC_OVERRIDE_TIME_S = 3.0
RTL = 6
ALT_HOLD = 2
UNTOUCHED = 65535


@pytest.fixture
def vehicle(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path, speed=str(SPEED))
    yield v
    v.close()


class Gcs:
    """One pymavlink client; `watch` reads its telemetry on the vehicle's clock."""

    def __init__(self, vehicle, settle=True):
        self.m = vehicle.gcs()
        if settle:
            # The GPS taken into the estimate first: a climb while the filter first fuses it
            # can read as a GPS glitch (not what these tests are about).
            wait_position_ok(self.m)
        self.track = []  # (t_s, height_m, climb_m_s) from LOCAL_POSITION_NED
        self.texts = []  # (t_s, text)
        self.modes = []  # (t_s, custom_mode, armed)
        self.t = 0.0
        ack = command(self.m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
        assert ack is not None and ack.result == 0

    def rc(self, ch1=UNTOUCHED, ch3=UNTOUCHED):
        self.m.mav.rc_channels_override_send(1, 1, ch1, UNTOUCHED, ch3, UNTOUCHED,
                                             UNTOUCHED, UNTOUCHED, UNTOUCHED, UNTOUCHED)

    def manual(self, z):
        self.m.mav.manual_control_send(1, 0, 0, z, 0, 0)

    def mode(self, number):
        self.m.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        time.sleep(0.1)

    def arm(self):
        ack = command(self.m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == 0, self.texts

    def watch(self, secs, until=lambda g: False, every=None):
        """Read telemetry for `secs` of vehicle time (or until `until(self)`); `every` is
        called about every 0.5 s of vehicle time meanwhile. Returns the vehicle time."""
        start, next_call = None, 0.0
        # Generous in wall time: a loaded machine runs the plant slower than --speed.
        deadline = time.time() + secs + 15
        while time.time() < deadline:
            msg = self.m.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            kind = msg.get_type()
            if hasattr(msg, "time_boot_ms"):
                self.t = max(self.t, msg.time_boot_ms / 1e3)
            if kind == "LOCAL_POSITION_NED":
                self.track.append((self.t, -msg.z, -msg.vz))
            elif kind == "STATUSTEXT":
                self.texts.append((self.t, msg.text))
            elif kind == "HEARTBEAT" and msg.get_srcSystem() == 1:
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.modes.append((self.t, msg.custom_mode, armed))
            if self.t == 0.0:
                continue
            start = self.t if start is None else start
            if every is not None and self.t >= next_call:
                every(self)
                next_call = self.t + 0.5
            if until(self) or self.t - start >= secs:
                return self.t
        raise AssertionError(f"telemetry stopped at {self.t:.1f} s")

    def height(self):
        return self.track[-1][1]

    def between(self, t0, t1):
        return [(t, h, vz) for t, h, vz in self.track if t0 <= t <= t1]


def hold_after(g, t0, t1):
    """Height change and largest climb rate between vehicle times t0 and t1."""
    seg = g.between(t0, t1)
    assert len(seg) > 5, f"no telemetry between {t0:.1f} and {t1:.1f} s"
    return seg[-1][1] - seg[0][1], max(abs(vz) for _, _, vz in seg)


def test_one_override_in_alt_hold_stops_climbing_within_rc_override_time(vehicle):
    g = Gcs(vehicle)
    g.mode(ALT_HOLD)
    g.arm()
    g.watch(1.0)
    g.rc(ch3=1700)
    t0 = g.t
    g.watch(8.0)
    assert g.height() > 1.0, f"ch3 = 1700 never climbed: {g.track[-1]}"
    # Stopped within RC_OVERRIDE_TIME + 1 s of the one frame, and holds there.
    change, climb = hold_after(g, t0 + RC_OVERRIDE_TIME_S + 1.0, t0 + 8.0)
    assert abs(change) < 0.3 and climb < 0.3, (
        f"still climbing {change:+.2f} m (up to {climb:.2f} m/s) from "
        f"{RC_OVERRIDE_TIME_S + 1:.0f} s after one override; texts {g.texts}")
    assert g.modes[-1][1:] == (ALT_HOLD, True)


def test_ch3_zero_releases_the_throttle_at_once(vehicle):
    g = Gcs(vehicle)
    g.mode(ALT_HOLD)
    g.arm()
    g.watch(1.0)
    g.watch(10.0, until=lambda g: g.height() > 2.0, every=lambda g: g.rc(ch3=1700))
    g.rc(ch3=1700)
    g.rc(ch3=0)
    t0 = g.t
    g.watch(2.6)
    # Before the last 1700 could have expired: the release acted, not the timeout.
    change, climb = hold_after(g, t0 + 1.2, t0 + 2.4)
    assert abs(change) < 0.2 and climb < 0.3, (
        f"ch3 = 0 did not release: {change:+.2f} m, up to {climb:.2f} m/s")


def test_a_later_client_alt_hold_does_not_climb_on_a_leftover(vehicle):
    a = Gcs(vehicle)
    a.mode(4 + 16)  # GUIDED_NOGPS
    a.arm()
    a.watch(3.0, every=lambda g: attitude_target(g.m, 0, 0.8))
    attitude_target(a.m, 0, 0.5)
    a.watch(1.0, every=lambda g: attitude_target(g.m, 0, 0.5))
    # The first client's joystick touched the throttle once; then it went away.
    a.rc(ch3=1700)
    left_at = a.t
    a.m.close()
    b = Gcs(vehicle, settle=False)
    b.watch(RC_OVERRIDE_TIME_S + 0.5, until=lambda g: g.t > left_at + RC_OVERRIDE_TIME_S + 0.5)
    b.mode(ALT_HOLD)
    t0 = b.t
    b.watch(6.0)
    assert b.modes[-1][1:] == (ALT_HOLD, True)
    change, climb = hold_after(b, t0 + 1.5, t0 + 6.0)
    assert abs(change) < 0.3 and climb < 0.3, (
        f"the later client's ALT_HOLD moved {change:+.2f} m (up to {climb:.2f} m/s)")


def test_stabilize_with_expired_input_comes_home_by_the_radio_failsafe(vehicle):
    # FS_THR_ENABLE 1 (the default) is ArduCopter's RTL: this vehicle armed with a GPS position,
    # so it has a home and comes back to it (without one it would LAND).
    g = Gcs(vehicle)
    g.mode(0)  # STABILIZE
    g.arm()
    g.watch(0.5)
    g.watch(8.0, until=lambda g: g.height() > 1.5, every=lambda g: g.manual(700))
    assert g.height() > 1.5, "STABILIZE at z = 700 never lifted off"
    g.manual(700)
    last = g.t
    g.watch(RC_OVERRIDE_TIME_S + 2.0, until=lambda g: g.modes and g.modes[-1][1] == RTL)
    fs = [t for t, text in g.texts if text == "Radio Failsafe"]
    assert fs, f"no radio failsafe: {g.texts}"
    assert fs[0] <= last + RC_OVERRIDE_TIME_S + 1.0
    assert g.modes[-1][1:] == (RTL, True), g.modes[-3:]
    # Input back: the failsafe clears, the mode stays RTL.
    g.manual(500)
    g.watch(2.0, until=lambda g: any(t == "Radio Failsafe Cleared" for _, t in g.texts))
    assert any(t == "Radio Failsafe Cleared" for _, t in g.texts), g.texts
    g.watch(1.5)
    assert g.modes[-1][1] == RTL

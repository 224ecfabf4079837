"""The pilot's radio on `sitl up`, driven as a person at the vehicle works the transmitter
(`sitl ctl --instance N rc ...`, the plant's simulated receiver): RC_CHANNELS carries the
sticks (and, with --hw-sim, the same sticks through the SBUS bytes), a pulse out of range is
refused and said, QGroundControl's radio calibration writes RCn_* that take effect at once, the
mode switch changes modes without fighting the GCS, the sticks arm and disarm, and losing the
receiver in flight (silent, its own failsafe flag, or a throttle cut below FS_THR_VALUE) lands."""

import subprocess
import time

import pytest
from pymavlink import mavutil

from conftest import REPO
from kestrel import EKF_ATTITUDE, SitlUp, command, set_param, wait_for

# h17-radio's instance: test_gps_nav.py's, in its xdist group.
INSTANCE = 1
BOARD = REPO / "boards" / "gy86-pca9685.toml"
ARMED = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
STABILIZE, ALT_HOLD, LAND = 0, 2, 9


def ctl(bin_path, *words):
    """`sitl ctl --instance N WORDS`, as a person at MAVProxy's shell would type it."""
    out = subprocess.run([str(bin_path("sitl")), "ctl", "--instance", str(INSTANCE), *words],
                         capture_output=True, text=True, timeout=10)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def rc(bin_path, *us):
    assert ctl(bin_path, "rc", *map(str, us)) == "ok"


def heartbeat(m, cond, timeout):
    return wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == m.target_system and cond(h),
                    timeout=timeout)


def texts(m):
    return [t.text for t in m.__dict__.get("kestrel_texts", [])]


def rc_channels(m, cond=lambda c: True, timeout=5):
    return wait_for(m, "RC_CHANNELS", cond, timeout=timeout)


@pytest.mark.xdist_group("up-1")
def test_the_transmitter_reaches_rc_channels_the_switch_changes_modes_and_the_sticks_arm(bin_path):
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--speed", "2")
    try:
        m = up.connect(INSTANCE)
        assert wait_for(m, "EKF_STATUS_REPORT", lambda e: e.flags & EKF_ATTITUDE, timeout=15)
        # No transmitter switched on: a vehicle flown from a GCS alone, RSSI unknown.
        c = rc_channels(m)
        assert c is not None, "RC_CHANNELS streams in SRn_RC_CHAN"
        assert (c.chancount, c.rssi, c.chan1_raw) == (0, 255, 65535), c

        set_param(m, "FLTMODE2", ALT_HOLD)
        rc(bin_path, 1100, 1900, 1000, 1500, 1300, 1600)
        c = rc_channels(m, lambda c: c.chancount == 6)
        assert c is not None, "the receiver's six channels"
        assert [c.chan1_raw, c.chan2_raw, c.chan3_raw, c.chan4_raw, c.chan5_raw, c.chan6_raw] == \
            [1100, 1900, 1000, 1500, 1300, 1600], c
        assert c.rssi == 254 and c.chan7_raw == 65535, c
        # The mode switch at 1300 µs: position 2, FLTMODE2.
        assert heartbeat(m, lambda h: h.custom_mode == ALT_HOLD, 5), "the switch chose ALT_HOLD"
        # The GCS's mode change stands: the switch did not move.
        m.set_mode("STABILIZE")
        assert heartbeat(m, lambda h: h.custom_mode == STABILIZE, 3)
        assert heartbeat(m, lambda h: h.custom_mode != STABILIZE, 2) is None

        # Throttle down, yaw right for 2 s (1 s wall at --speed 2): armed.
        rc(bin_path, 1500, 1500, 1000, 2000, 1300)
        hb = heartbeat(m, lambda h: h.base_mode & ARMED, 5)
        assert hb is not None, f"the sticks did not arm: {texts(m)}"
        rc(bin_path, 1500, 1500, 1000, 1500, 1300)
        time.sleep(0.5)
        assert heartbeat(m, lambda h: not h.base_mode & ARMED, 1) is None, "stays armed"
        rc(bin_path, 1500, 1500, 1000, 1000, 1300)
        assert heartbeat(m, lambda h: not h.base_mode & ARMED, 5), "yaw left disarms on the ground"

        # A pulse no receiver gives: refused (the stick reads as not sent), counted and said.
        rc(bin_path, 2500, 1500, 1000, 1500, 1300)
        t = wait_for(m, "STATUSTEXT", lambda t: t.text.startswith("RC1 pulse 2500 us out of range"),
                     timeout=5)
        assert t is not None, texts(m)
        assert rc_channels(m, lambda c: c.chan1_raw == 65535 and c.chan2_raw == 1500)

        # QGroundControl's radio calibration: PARAM_SET of RCn_*, range-checked, applied at once
        # (RC_CHANNELS_SCALED shows the scaling: 1900 µs is full stick until RC1_MAX says 2000).
        rc(bin_path, 1900, 1500, 1000, 1500, 1300)
        m.mav.command_long_send(m.target_system, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                0, mavutil.mavlink.MAVLINK_MSG_ID_RC_CHANNELS_SCALED, 100_000,
                                0, 0, 0, 0, 0)
        assert wait_for(m, "RC_CHANNELS_SCALED", lambda s: s.chan1_scaled == 10000, timeout=5)
        assert set_param(m, "RC1_MAX", 2000).param_value == 2000
        assert wait_for(m, "RC_CHANNELS_SCALED", lambda s: s.chan1_scaled == 7917, timeout=3), \
            "(1900 - 1520) / (2000 - 1520)"
        refused = set_param(m, "RC1_MIN", 700)
        assert refused is not None and refused.param_value == 1100, refused
        assert wait_for(m, "STATUSTEXT", lambda t: "RC1_MIN" in t.text, timeout=2), texts(m)

        # An uncalibrated throttle: arming refused in ArduCopter's words.
        set_param(m, "RC3_MIN", 1400)
        ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result != 0, ack
        assert wait_for(m, "STATUSTEXT", lambda t: t.text == "PreArm: Throttle radio min too high",
                        timeout=2), texts(m)
    finally:
        code, _, err = up.stop()
    assert code == 0, err


@pytest.mark.xdist_group("up-1")
@pytest.mark.parametrize("loss", ["silent", "failsafe", "throttle-cut"])
def test_losing_the_receiver_in_flight_lands(bin_path, loss):
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--speed", "3")
    try:
        m = up.connect(INSTANCE)
        assert wait_for(m, "EKF_STATUS_REPORT", lambda e: e.flags & EKF_ATTITUDE, timeout=15)
        # FS_THR_ENABLE 3: LAND where it is (1, the default, comes home by RTL first).
        set_param(m, "FS_THR_ENABLE", 3)
        set_param(m, "FLTMODE4", ALT_HOLD)
        rc(bin_path, 1500, 1500, 1000, 1500, 1500)
        assert heartbeat(m, lambda h: h.custom_mode == ALT_HOLD, 5)
        rc(bin_path, 1500, 1500, 1000, 2000, 1500)
        assert heartbeat(m, lambda h: h.base_mode & ARMED, 5), texts(m)
        # Throttle up: ALT_HOLD takes off and climbs; at mid stick it holds.
        rc(bin_path, 1500, 1500, 1800, 1500, 1500)
        high = wait_for(m, "GLOBAL_POSITION_INT", lambda p: p.relative_alt > 4000, timeout=10)
        assert high is not None, "did not climb"
        rc(bin_path, 1500, 1500, 1500, 1500, 1500)
        time.sleep(0.5)
        ctl(bin_path, "rc", *{"silent": ["silent"], "failsafe": ["failsafe"],
                               "throttle-cut": ["1500", "1500", "900", "1500", "1500"]}[loss])
        t = wait_for(m, "STATUSTEXT", lambda t: t.text == "Radio Failsafe", timeout=5)
        assert t is not None, texts(m)
        assert heartbeat(m, lambda h: h.custom_mode == LAND, 3), "LAND"
        # Down and disarmed (LAND_SPEED 0.5 m/s from ~4 m, then the land detector).
        hb = heartbeat(m, lambda h: not h.base_mode & ARMED, 15)
        assert hb is not None, "landed and disarmed"
        pos = wait_for(m, "GLOBAL_POSITION_INT", timeout=3)
        assert abs(pos.relative_alt) < 1000, pos.relative_alt
    finally:
        code, _, err = up.stop()
    assert code == 0, err


@pytest.mark.xdist_group("up-1")
def test_hw_sim_carries_the_transmitter_through_the_sbus_bytes(bin_path):
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--hw-sim", str(BOARD))
    try:
        m = up.connect(INSTANCE, timeout=20)
        # Before any `rc`: hw-sim's constant transmitter (sticks centred, throttle low).
        c = rc_channels(m, lambda c: c.chancount > 0, timeout=10)
        assert c is not None and abs(c.chan3_raw - 1000) <= 1, c
        rc(bin_path, 1100, 1900, 1250, 1500, 1800)
        want = [1100, 1900, 1250, 1500, 1800]
        c = rc_channels(m, lambda c: abs(c.chan1_raw - 1100) <= 1, timeout=5)
        assert c is not None
        got = [c.chan1_raw, c.chan2_raw, c.chan3_raw, c.chan4_raw, c.chan5_raw]
        # SBUS's 11-bit steps: within a microsecond.
        assert all(abs(g - w) <= 1 for g, w in zip(got, want)), got
        # SBUS sends 16 proportional channels and two digital ones.
        assert c.chancount in (16, 18) and c.rssi == 254, c
        # The receiver's failsafe flag in the SBUS frame: the pilot lost.
        rc(bin_path, "failsafe")
        assert rc_channels(m, lambda c: c.rssi == 0 and c.chancount == 0, timeout=5), "lost"
    finally:
        code, _, err = up.stop()
    assert code == 0, err

"""The GPS and the navigation filter as an ArduCopter user's scripts see them on `sitl up`:
GPS_RAW_INT reaches a 3-D fix after the receiver's cold start, pymavlink's `wait_gps_fix()`
returns, EKF_STATUS_REPORT says attitude, velocity and absolute position are good,
GLOBAL_POSITION_INT is where the plant really is, and arming in GUIDED needs that fix while
STABILIZE does not; and none of it changes when the physics link's truth keys lie."""

import math
import threading
import time

import pytest
from pymavlink import mavutil

from kestrel import (EKF_ATTITUDE, EKF_POS_HORIZ_ABS, EKF_VELOCITY_HORIZ, SitlUp, command, latest,
                     takeoff, wait_for, wait_position_ok)

# `sitl up` accepts instances 0-9 only (API ports 14540+N stay below the GCS ports); 1 is
# used by no other test.
INSTANCE = 1
# Where the plant starts (and, standing on the ground, stays): not ArduPilot's CMAC default,
# so a position that is only the default cannot pass.
HOME = (47.397742, 8.545594, 488.0)
# The receiver's cold start: airframes/paper-quad.toml, [gps] cold_start.
COLD_START_S = 3.0
# Standing still, the estimate is the GPS's: σ ≈ 0.5-1.5 m horizontal walk, more vertical.
HORIZONTAL_ERROR_M = 5.0
VERTICAL_ERROR_M = 8.0

ARM = mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM
MAV_RESULT_FAILED = 4


def start(bin_path, *args):
    return SitlUp(bin_path, "--instance", str(INSTANCE), "--home", ",".join(map(str, HOME)), *args)


def metres(lat_e7, lon_e7, lat_deg, lon_deg):
    """Horizontal distance, m, between a degE7 position and one in degrees (flat earth)."""
    north = math.radians(lat_e7 * 1e-7 - lat_deg) * 6_378_100.0
    east = math.radians(lon_e7 * 1e-7 - lon_deg) * 6_378_100.0 * math.cos(math.radians(lat_deg))
    return math.hypot(north, east)


@pytest.mark.xdist_group("up-1")
def test_gps_fix_ekf_and_global_position_where_the_plant_is(bin_path):
    up = start(bin_path)
    try:
        m = up.connect(INSTANCE)
        fix = wait_for(m, "GPS_RAW_INT", lambda g: g.fix_type >= 3 and g.satellites_visible >= 6,
                       timeout=COLD_START_S + 5)
        assert fix is not None, f"no 3-D fix with 6 satellites within {COLD_START_S + 5} s"
        # The fix came within the cold start on the vehicle's own clock.
        att = wait_for(m, "ATTITUDE", timeout=2)
        # (GPS_RAW_INT streams at 2 Hz, epochs come at 5 Hz: up to 0.7 s after the fix.)
        assert att.time_boot_ms / 1e3 <= COLD_START_S + 1.0, att.time_boot_ms
        assert 0 < fix.eph < 300 and fix.h_acc > 0, fix  # HDOP × 100, mm

        # pymavlink's own helper (it blocks for ever, so on a thread with a deadline).
        done = threading.Event()
        threading.Thread(target=lambda: (m.wait_gps_fix(), done.set()), daemon=True).start()
        assert done.wait(15), "mavutil's wait_gps_fix() did not return"

        ekf = wait_position_ok(m, timeout=30)
        for bit in (EKF_ATTITUDE, EKF_VELOCITY_HORIZ, EKF_POS_HORIZ_ABS):
            assert ekf.flags & bit, f"EKF flags {ekf.flags:#x} lack {bit}"

        # Standing on the ground where it started: the estimate is where the plant is.
        pos = wait_for(m, "GLOBAL_POSITION_INT", lambda p: p.lat != 0, timeout=5)
        assert pos is not None
        off = metres(pos.lat, pos.lon, HOME[0], HOME[1])
        assert off < HORIZONTAL_ERROR_M, f"{off:.1f} m from the plant"
        assert abs(pos.alt / 1e3 - HOME[2]) < VERTICAL_ERROR_M, pos.alt
        assert abs(pos.relative_alt) < 1000, f"{pos.relative_alt} mm above home, on the ground"
        print(f"fix ({fix.satellites_visible} satellites) by {att.time_boot_ms / 1e3:.2f} s; "
              f"GLOBAL_POSITION_INT {off:.2f} m, {pos.alt / 1e3 - HOME[2]:+.2f} m from the plant")
        home = wait_for(m, "HOME_POSITION", timeout=12)
        assert home is not None, "HOME_POSITION once there is a position"
        assert metres(home.latitude, home.longitude, HOME[0], HOME[1]) < HORIZONTAL_ERROR_M
        origin = None
        for _ in range(3):
            m.mav.command_long_send(m.target_system, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                    mavutil.mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0)
            origin = wait_for(m, "GPS_GLOBAL_ORIGIN", timeout=2)
            if origin:
                break
        assert origin is not None and metres(origin.latitude, origin.longitude, HOME[0], HOME[1]) < 10

        # The clock is the GPS's now: SYSTEM_TIME agrees with the receiver's epoch time.
        gps = latest(m, "GPS_RAW_INT")
        clock = wait_for(m, "SYSTEM_TIME", timeout=3)
        assert gps.time_usec > 1_704_067_200_000_000, gps.time_usec  # after 2024: a Unix time
        assert abs(clock.time_unix_usec - gps.time_usec) < 2_000_000, (clock.time_unix_usec, gps.time_usec)
    finally:
        code, _, err = up.stop()
    assert code == 0, err


@pytest.mark.xdist_group("up-1")
def test_guided_arming_needs_a_fix_stabilize_does_not(bin_path):
    # The receiver silent from the start: attitude, no position.
    up = start(bin_path, "--fault", "gps=silent@0")
    try:
        m = up.connect(INSTANCE)
        assert wait_for(m, "EKF_STATUS_REPORT", lambda e: e.flags & EKF_ATTITUDE, timeout=10)
        gps = wait_for(m, "GPS_RAW_INT", timeout=3)
        assert gps is not None and gps.fix_type < 3, gps

        m.set_mode("GUIDED")
        assert wait_for(m, "COMMAND_ACK", lambda a: a.command == 176).result == 0
        ack = command(m, ARM, 1)
        assert ack is not None and ack.result == MAV_RESULT_FAILED, ack
        text = wait_for(m, "STATUSTEXT", lambda t: t.text.startswith("PreArm:"), timeout=2)
        assert text is not None, "no PreArm text"
        assert text.text in ("PreArm: Need 3D Fix", "PreArm: Need Position Estimate"), text.text
        assert text.severity == mavutil.mavlink.MAV_SEVERITY_CRITICAL
        # Once per attempt, not a stream of them.
        assert wait_for(m, "STATUSTEXT", lambda t: t.text.startswith("PreArm:"), timeout=1.5) is None
        hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == m.target_system, timeout=2)
        assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED

        m.set_mode("STABILIZE")
        assert wait_for(m, "COMMAND_ACK", lambda a: a.command == 176).result == 0
        ack = command(m, ARM, 1)
        assert ack is not None and ack.result == 0, [t.text for t in m.kestrel_texts]
        assert command(m, ARM, 0).result == 0
    finally:
        code, _, err = up.stop()
    assert code == 0, err


@pytest.mark.xdist_group("up-1")
@pytest.mark.parametrize("truth", ["right", "wrong"])
def test_guided_takeoff_after_the_fix_climbs_to_its_height_above_home(bin_path, truth):
    # "wrong": the physics link's truth keys (position, velocity, quaternion) are off by 20 m
    # north, 5 m up, 1 m/s and 30° of yaw while every sensor key is right. A vehicle that read
    # them would put home 20 m away and fly to the wrong height; one on its sensors flies the same.
    # Seed 2 ("right"): the take-off whose lift-off hops once fed the IMU touchdown shocks and
    # ran the filter's height away (5.8 m, then −6 m).
    up = start(bin_path, *(["--fault", "truth=offset@0"] if truth == "wrong" else ["--seed", "2"]))
    try:
        m = up.connect(INSTANCE)
        takeoff(m, 3.0)  # waits for the fix and the EKF, arms in GUIDED, NAV_TAKEOFF
        home = wait_for(m, "HOME_POSITION", timeout=6)
        assert home is not None
        up_there = wait_for(m, "GLOBAL_POSITION_INT", lambda p: p.relative_alt > 2700, timeout=15)
        assert up_there is not None, "never reached 2.7 m above home"
        time.sleep(4.0)
        latest(m, "GLOBAL_POSITION_INT")
        hold = [wait_for(m, "GLOBAL_POSITION_INT", timeout=1).relative_alt / 1e3 for _ in range(8)]
        assert all(abs(h - 3.0) < 0.5 for h in hold), hold
        # Above home means above the ground it took off from (the plant's start, HOME).
        assert abs(home.altitude / 1e3 - HOME[2]) < VERTICAL_ERROR_M, home.altitude
        assert metres(home.latitude, home.longitude, HOME[0], HOME[1]) < HORIZONTAL_ERROR_M
    finally:
        code, _, err = up.stop()
    assert code == 0, err

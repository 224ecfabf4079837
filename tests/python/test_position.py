"""Position flight as a DroneKit / pymavlink script and a GCS fly it.

- GUIDED position targets on `sitl up`: take off in GUIDED, send SET_POSITION_TARGET_GLOBAL_INT
  20 m away (`simple_goto`'s message: position only, relative altitude) and the vehicle arrives
  within 1.5 m and holds there. Before, the target was silently ignored and GUIDED drifted.
- RTL asked for on the API port (MAV_CMD_NAV_RETURN_TO_LAUNCH) brings the vehicle home from
  25 m away: it lands within 2.5 m of HOME_POSITION and disarms.
- The GCS failsafe (FS_GCS_ENABLE 1) brings a vehicle that lost its GCS home the same way."""

import math
import time

import pytest
from pymavlink import mavutil

from kestrel import SitlUp, Vehicle, command, latest, set_param, takeoff, wait_for

# `sitl up` accepts instances 0-9; 5 is used by no other test.
INSTANCE = 5
ALTITUDE_M = 5.0
ARRIVED_M = 1.5
# Where a vehicle sent home must land (the position-flight requirement for RTL).
HOME_M = 2.5
# The flights home run at this speed (their checks are in vehicle time: positions and modes).
SPEED = 4
# simple_goto's type_mask: velocity, acceleration, yaw and yaw rate ignored.
POSITION_ONLY = 0b0000_1111_1111_1000


def offset(lat_e7, lon_e7, north_m, east_m):
    """degE7 of the point `north_m`, `east_m` from (lat_e7, lon_e7) (flat earth)."""
    lat = lat_e7 * 1e-7
    dlat = math.degrees(north_m / 6_378_137.0)
    dlon = math.degrees(east_m / (6_378_137.0 * math.cos(math.radians(lat))))
    return round((lat + dlat) * 1e7), round((lon_e7 * 1e-7 + dlon) * 1e7)


def metres(a_lat, a_lon, b_lat, b_lon):
    """Horizontal distance between two degE7 points, m (flat earth)."""
    north = math.radians((a_lat - b_lat) * 1e-7) * 6_378_137.0
    east = math.radians((a_lon - b_lon) * 1e-7) * 6_378_137.0 * math.cos(math.radians(a_lat * 1e-7))
    return math.hypot(north, east)


@pytest.mark.xdist_group("up-5")
def test_guided_set_position_target_global_int_arrives_within_1_5_m(bin_path):
    up = SitlUp(bin_path, "--instance", str(INSTANCE))
    try:
        m = up.connect(INSTANCE)
        takeoff(m, ALTITUDE_M)
        up_there = wait_for(m, "GLOBAL_POSITION_INT",
                            lambda p: p.relative_alt > (ALTITUDE_M - 0.5) * 1e3, timeout=20)
        assert up_there is not None, "never reached the take-off height"
        time.sleep(2.0)
        here = latest(m, "GLOBAL_POSITION_INT")
        lat, lon = offset(here.lat, here.lon, 12.0, -16.0)  # 20 m away
        m.mav.set_position_target_global_int_send(
            0, m.target_system, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            POSITION_ONLY, lat, lon, ALTITUDE_M, 0, 0, 0, 0, 0, 0, 0, 0)
        arrived = wait_for(m, "GLOBAL_POSITION_INT",
                           lambda p: metres(p.lat, p.lon, lat, lon) <= ARRIVED_M, timeout=20)
        assert arrived is not None, "never got within 1.5 m of the target"
        # And it stays: 5 s of positions, every one within 1.5 m, at the height asked.
        end = time.time() + 5.0
        while time.time() < end:
            p = wait_for(m, "GLOBAL_POSITION_INT", timeout=2)
            assert metres(p.lat, p.lon, lat, lon) <= ARRIVED_M, metres(p.lat, p.lon, lat, lon)
            assert abs(p.relative_alt / 1e3 - ALTITUDE_M) < 1.0, p.relative_alt
        # The controller's reports agree, as ArduPilot's: NAV_CONTROLLER_OUTPUT.wp_dist (m) and
        # the point flown to (POSITION_TARGET_GLOBAL_INT, the shaped target: at the goal by now).
        nav = wait_for(m, "NAV_CONTROLLER_OUTPUT", timeout=3)
        assert nav is not None and nav.wp_dist <= 2, nav
        target = wait_for(m, "POSITION_TARGET_GLOBAL_INT", timeout=3)
        assert target is not None, "no POSITION_TARGET_GLOBAL_INT"
        assert metres(target.lat_int, target.lon_int, lat, lon) < 0.5, (target.lat_int, target.lon_int)
    finally:
        code, _, err = up.stop()
    assert code == 0, err


def armed(hb):
    return bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def fly_out(m, north_m, east_m, timeout):
    """Take off in GUIDED to ALTITUDE_M and fly to (north_m, east_m) from the take-off point;
    returns HOME_POSITION (degE7) once there."""
    takeoff(m, ALTITUDE_M)
    home = wait_for(m, "HOME_POSITION", timeout=timeout)
    assert home is not None, "no HOME_POSITION after arming"
    assert wait_for(m, "GLOBAL_POSITION_INT",
                    lambda p: p.relative_alt > (ALTITUDE_M - 0.5) * 1e3, timeout=timeout)
    lat, lon = offset(home.latitude, home.longitude, north_m, east_m)
    m.mav.set_position_target_global_int_send(
        0, m.target_system, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        POSITION_ONLY, lat, lon, ALTITUDE_M, 0, 0, 0, 0, 0, 0, 0, 0)
    there = wait_for(m, "GLOBAL_POSITION_INT",
                     lambda p: metres(p.lat, p.lon, lat, lon) <= ARRIVED_M, timeout=timeout)
    assert there is not None, "never got to the point it was sent to"
    return home


def lands_home_and_disarms(m, home, timeout):
    """Waits for RTL (mode 6) to end disarmed; the last position is within HOME_M of home."""
    rtl = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == m.target_system
                   and h.custom_mode == 6, timeout=5)
    assert rtl is not None, "the vehicle did not enter RTL"
    far = latest(m, "GLOBAL_POSITION_INT")
    assert metres(far.lat, far.lon, home.latitude, home.longitude) > 20, "it was not away"
    down = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == m.target_system
                    and not armed(h), timeout=timeout)
    assert down is not None, "RTL never ended disarmed"
    p = latest(m, "GLOBAL_POSITION_INT")
    off = metres(p.lat, p.lon, home.latitude, home.longitude)
    assert off <= HOME_M, f"landed {off:.2f} m from home"
    assert abs(p.relative_alt) < 1000, f"disarmed {p.relative_alt} mm above home"


@pytest.mark.xdist_group("up-5")
def test_rtl_from_the_api_port_lands_at_home_and_disarms(bin_path):
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--speed", str(SPEED))
    try:
        m = up.connect(INSTANCE)
        home = fly_out(m, -15.0, 20.0, timeout=40 / SPEED + 10)
        ack = command(m, mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED, ack
        # Climb to RTL_ALT (15 m), 25 m home at WPNAV_SPEED, 15 m down: about 45 s.
        lands_home_and_disarms(m, home, timeout=120 / SPEED + 10)
    finally:
        code, _, err = up.stop()
    assert code == 0, err


def test_a_lost_gcs_brings_the_vehicle_home(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path, speed=str(SPEED))
    try:
        m = v.gcs()
        set_param(m, "FS_GCS_TIMEOUT", 2)
        home = fly_out(m, 20.0, 15.0, timeout=40 / SPEED + 10)
        # The GCS beats while the failsafe is turned on; nothing happens while it does.
        end = time.time() + 1.0
        while time.time() < end:
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                 mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            set_param(m, "FS_GCS_ENABLE", 1)
            time.sleep(0.1)
        hb = latest(m, "HEARTBEAT")
        assert hb.custom_mode == 4, "left GUIDED while the GCS was there"
        # Silence from here: FS_GCS_TIMEOUT (2 s vehicle time) later, RTL, announced.
        s = wait_for(m, "STATUSTEXT", lambda s: "GCS" in s.text, timeout=10)
        assert s is not None and "RTL" in s.text, s
        assert s.severity <= mavutil.mavlink.MAV_SEVERITY_CRITICAL
        lands_home_and_disarms(m, home, timeout=120 / SPEED + 10)
    finally:
        v.close()

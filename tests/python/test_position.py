"""GUIDED position targets as a DroneKit / pymavlink script flies them on `sitl up`:
take off in GUIDED, send SET_POSITION_TARGET_GLOBAL_INT 20 m away (`simple_goto`'s message:
position only, relative altitude) and the vehicle arrives within 1.5 m and holds there. Before,
the target was silently ignored and GUIDED drifted sideways."""

import math
import time

import pytest
from pymavlink import mavutil

from kestrel import SitlUp, latest, takeoff, wait_for

# `sitl up` accepts instances 0-9; 5 is used by no other test.
INSTANCE = 5
ALTITUDE_M = 5.0
ARRIVED_M = 1.5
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

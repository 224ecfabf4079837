"""The geofence end to end on `sitl up`, as a pymavlink script sets one up: an inclusion circle
uploaded as mission type FENCE, FENCE_ENABLE 1, a GUIDED flight out past it. The breach is
announced (STATUSTEXT), FENCE_STATUS says breached, the vehicle switches to RTL, and
SYS_STATUS's geofence bits go from present / enabled / healthy to breached. Before, fences were
stored but nothing enforced them and SYS_STATUS called the geofence healthy with none. A
polygon of two vertices is refused with the protocol's result and a STATUSTEXT. A GPS outage
(`--fault gps=silent@40`) in GUIDED lands by the EKF failsafe. MAVProxy's `fence load` sends a
fence file (an inclusion circle and an exclusion polygon) and `fence list` reads it back."""

import math
import time

import pytest
from pymavlink import mavutil

from kestrel import SitlUp, Vehicle, latest, set_param, takeoff, wait_for, wait_position_ok
from test_mission import download, upload, wpl_items
from test_parity_texts import run_mavproxy

mav = mavutil.mavlink
# `sitl up` accepts instances 0-9; 0 is used by no other test.
INSTANCE = 0
RADIUS_M = 25.0
RTL = 6
LAND = 9
GEOFENCE = mav.MAV_SYS_STATUS_GEOFENCE
POSITION_ONLY = 0b0000_1111_1111_1000


def offset(lat_e7, lon_e7, north_m):
    """degE7 of the point `north_m` north of (lat_e7, lon_e7)."""
    return round(lat_e7 + math.degrees(north_m / 6_378_137.0) * 1e7), lon_e7


def fence_bits(m):
    """(present, enabled, healthy) of the geofence in the next SYS_STATUS."""
    s = latest(m, "SYS_STATUS")
    assert s is not None, "no SYS_STATUS"
    return tuple(bool(b & GEOFENCE) for b in (s.onboard_control_sensors_present,
                                              s.onboard_control_sensors_enabled,
                                              s.onboard_control_sensors_health))


def item(command, p1, lat, lon):
    return dict(command=command, frame=mav.MAV_FRAME_GLOBAL_INT, p=(p1, 0, 0, 0),
                x=lat, y=lon, z=0.0)


@pytest.mark.xdist_group("up-0")
def test_a_guided_flight_past_an_uploaded_circle_fence_is_announced_and_comes_home(bin_path):
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--speed", "2")
    try:
        m = up.connect(INSTANCE)
        wait_position_ok(m)
        here = latest(m, "GLOBAL_POSITION_INT")
        circle = [item(mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, RADIUS_M, here.lat, here.lon)]
        result, texts = upload(m, circle, mav.MAV_MISSION_TYPE_FENCE)
        assert result == mav.MAV_MISSION_ACCEPTED, (result, texts)
        # The uploaded zones only (FENCE_TYPE 4), enforced.
        assert set_param(m, "FENCE_TYPE", 4).param_value == 4
        assert fence_bits(m) == (True, False, True), "present, not yet enabled, healthy"
        assert set_param(m, "FENCE_ENABLE", 1).param_value == 1
        assert fence_bits(m) == (True, True, True), "present, enabled, healthy"
        status = wait_for(m, "FENCE_STATUS", timeout=3)
        assert status is not None and status.breach_status == 0, status
        takeoff(m, 5)
        up_there = wait_for(m, "GLOBAL_POSITION_INT", lambda p: p.relative_alt > 4000, timeout=20)
        assert up_there is not None, "never reached 5 m"
        lat, lon = offset(here.lat, here.lon, 3 * RADIUS_M)
        m.mav.set_position_target_global_int_send(
            0, m.target_system, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_ONLY,
            lat, lon, 5.0, 0, 0, 0, 0, 0, 0, 0, 0)
        said = wait_for(m, "STATUSTEXT", lambda t: t.text == "Polygon fence breached", timeout=30)
        assert said is not None, "no breach announced"
        hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == m.target_system
                      and h.custom_mode == RTL, timeout=3)
        assert hb is not None, "not in RTL after the breach"
        status = wait_for(m, "FENCE_STATUS", lambda s: s.breach_status == 1, timeout=3)
        assert status is not None, "FENCE_STATUS never said breached"
        assert status.breach_count >= 1
        assert status.breach_type == mav.FENCE_BREACH_BOUNDARY
        assert fence_bits(m)[2] is False, "SYS_STATUS geofence still healthy while breached"
        # RTL brings it back inside: the breach clears.
        cleared = wait_for(m, "STATUSTEXT", lambda t: t.text == "Fence breach cleared", timeout=40)
        assert cleared is not None, "never back inside"
        assert fence_bits(m) == (True, True, True)
    finally:
        up.stop()


@pytest.mark.xdist_group("up-0")
def test_a_fence_polygon_of_two_vertices_is_refused_with_a_result_and_a_text(bin_path):
    up = SitlUp(bin_path, "--instance", str(INSTANCE))
    try:
        m = up.connect(INSTANCE)
        time.sleep(1.0)
        here = latest(m, "GLOBAL_POSITION_INT")
        two = [item(mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 2, here.lat + d, here.lon)
               for d in (0, 1000)]
        result, texts = upload(m, two, mav.MAV_MISSION_TYPE_FENCE)
        assert result == mav.MAV_MISSION_INVALID, (result, texts)
        # One text, in 50-byte STATUSTEXT chunks.
        said = "".join(texts)
        assert "fence item 0" in said and "at least 3" in said, texts
    finally:
        up.stop()


@pytest.mark.xdist_group("up-0")
def test_a_gps_outage_in_guided_lands_by_the_ekf_failsafe(bin_path):
    # The GPS goes silent at 40 s of vehicle time, after the take-off: the filter loses its
    # absolute position in a mode that flies on one, and 1 s later (ArduCopter's ekf_check) the
    # EKF failsafe lands (FS_EKF_ACTION 1), announced.
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--speed", "2", "--fault", "gps=silent@40")
    try:
        m = up.connect(INSTANCE)
        takeoff(m, 5)
        up_there = wait_for(m, "GLOBAL_POSITION_INT", lambda p: p.relative_alt > 4000, timeout=20)
        assert up_there is not None, "never reached 5 m"
        assert up_there.time_boot_ms < 38_000, "took off too late for the outage at 40 s"
        said = wait_for(m, "STATUSTEXT", lambda t: t.text == "EKF Failsafe: changed to LAND mode",
                        timeout=30)
        assert said is not None, "no EKF failsafe after the GPS outage"
        hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == m.target_system
                      and h.custom_mode == LAND, timeout=3)
        assert hb is not None, "not in LAND after the EKF failsafe"
    finally:
        up.stop()


def test_mavproxy_fence_load_and_fence_list(bin_path, tmp_path):
    # A fence file as MAVProxy's `fence save` writes it (QGC WPL 110, fence commands): an
    # inclusion circle of 80 m about CMAC and a triangle excluded inside it.
    c_lat, c_lon = -35.363261, 149.165230
    lines = ["QGC WPL 110",
             f"0\t0\t0\t{mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION}\t80\t0\t0\t0\t{c_lat}\t{c_lon}\t0\t1"]
    for i, (dn, de) in enumerate([(20, 20), (40, 20), (30, 40)]):
        lat = c_lat + math.degrees(dn / 6_378_137.0)
        lon = c_lon + math.degrees(de / (6_378_137.0 * math.cos(math.radians(c_lat))))
        lines.append(f"{i + 1}\t0\t0\t{mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION}\t3\t0\t0\t0"
                     f"\t{lat:.7f}\t{lon:.7f}\t0\t1")
    path = tmp_path / "fence.txt"
    path.write_text("\n".join(lines) + "\n")
    v = Vehicle(bin_path, tmp_path)
    try:
        text, after = run_mavproxy(v, tmp_path, "param,fence", [f"fence load {path}", "fence list"],
                                   settle=4.0)
        assert "Loaded 4 fence items" in after or "Sent all 4" in after, after
        assert "Requesting 4" in after, after
        m = v.gcs()
        got = download(m, mav.MAV_MISSION_TYPE_FENCE)
        want = wpl_items(path)
        assert [i["command"] for i in got] == [i["command"] for i in want], got
        assert [(i["x"], i["y"], i["p"][0]) for i in got] == [(i["x"], i["y"], i["p"][0]) for i in want]
    finally:
        v.close()

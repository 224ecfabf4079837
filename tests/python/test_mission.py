"""The mission protocol end to end (docs/design.md §11): a mission read from a `QGC WPL 110`
file uploaded with pymavlink and downloaded back identical (home as item 0), MAVProxy's
`wp load` / `wp list`, the mission kept over an autopilot restart, and bad uploads refused
with the protocol's result and a STATUSTEXT while the vehicle flies on."""

import math
import pathlib
import time

from kestrel import SitlUp, Vehicle, arm_guided, command, mavutil, takeoff, wait_for, wait_position_ok
from pymavlink import mavwp  # noqa: E402  (after kestrel: MAVLINK20 first)
from test_parity_texts import run_mavproxy

mav = mavutil.mavlink
REPO = pathlib.Path(__file__).resolve().parents[2]
SQUARE = REPO / "examples" / "missions" / "square.waypoints"
INSTANCE = 8
GLOBAL_FRAMES = {0, 3, 5, 6}


def wpl_items(path):
    """The file's items as MISSION_ITEM_INT fields, read by pymavlink's own loader."""
    loader = mavwp.MAVWPLoader()
    loader.load(str(path))
    out = []
    for i in range(loader.count()):
        w = loader.wp(i)
        scale = 1e7 if w.frame in GLOBAL_FRAMES else 1
        out.append(dict(command=w.command, frame=w.frame,
                        p=(w.param1, w.param2, w.param3, w.param4),
                        x=int(round(w.x * scale)), y=int(round(w.y * scale)), z=w.z))
    return out


def upload(m, items, mission_type=mav.MAV_MISSION_TYPE_MISSION, timeout=15.0):
    """MISSION_COUNT, each requested item, until the vehicle's MISSION_ACK: (result, texts)."""
    m.mav.mission_count_send(m.target_system, m.target_component, len(items), mission_type)
    texts = []
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "STATUSTEXT"],
                           blocking=True, timeout=0.5)
        if msg is None:
            continue
        t = msg.get_type()
        if t == "STATUSTEXT":
            texts.append(msg.text)
        elif t == "MISSION_ACK" and msg.mission_type == mission_type:
            # The refusal's text follows its ACK in the same poll.
            end = time.time() + 1.0
            while time.time() < end:
                s = m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
                if s is not None:
                    texts.append(s.text)
            return msg.type, texts
        elif t.startswith("MISSION_REQUEST"):
            it = items[msg.seq]
            m.mav.mission_item_int_send(m.target_system, m.target_component, msg.seq, it["frame"],
                                        it["command"], 0, 1, *it["p"], it["x"], it["y"], it["z"],
                                        mission_type)
    raise AssertionError(f"no MISSION_ACK within {timeout} s; texts {texts}")


def download(m, mission_type=mav.MAV_MISSION_TYPE_MISSION):
    """MISSION_REQUEST_LIST, then every item by MISSION_REQUEST_INT, then our ACK."""
    m.mav.mission_request_list_send(m.target_system, m.target_component, mission_type)
    c = wait_for(m, "MISSION_COUNT", lambda c: c.mission_type == mission_type)
    assert c is not None, "no MISSION_COUNT"
    items = []
    for seq in range(c.count):
        for _ in range(3):
            m.mav.mission_request_int_send(m.target_system, m.target_component, seq, mission_type)
            it = wait_for(m, "MISSION_ITEM_INT", lambda i: i.seq == seq, timeout=1.5)
            if it is not None:
                break
        assert it is not None, f"no item {seq}"
        items.append(dict(command=it.command, frame=it.frame,
                          p=(it.param1, it.param2, it.param3, it.param4), x=it.x, y=it.y, z=it.z))
    m.mav.mission_ack_send(m.target_system, m.target_component, mav.MAV_MISSION_ACCEPTED, mission_type)
    return items


def test_a_wpl_mission_uploads_and_downloads_back_identical_with_home_first(bin_path):
    items = wpl_items(SQUARE)
    assert len(items) == 8
    up = SitlUp(bin_path, "--instance", str(INSTANCE))
    try:
        m = up.connect(INSTANCE)
        wait_position_ok(m)
        result, texts = upload(m, items)
        assert result == mav.MAV_MISSION_ACCEPTED, texts
        back = download(m)
        assert back[1:] == items[1:]
        # Item 0 is home, where the vehicle is (sitl up's home is ArduPilot's CMAC).
        home = wait_for(m, "HOME_POSITION", timeout=8.0)
        assert home is not None
        assert back[0]["command"] == mav.MAV_CMD_NAV_WAYPOINT
        assert (back[0]["x"], back[0]["y"]) == (home.latitude, home.longitude)
        assert abs(back[0]["x"] * 1e-7 - (-35.363261)) < 1e-3
        cur = wait_for(m, "MISSION_CURRENT", timeout=3.0)
        assert cur is not None and cur.total == 7, cur
    finally:
        up.stop()


def test_bad_uploads_are_refused_with_the_result_and_a_text_while_the_vehicle_flies(bin_path):
    good = wpl_items(SQUARE)
    servo = [dict(i) for i in good]
    servo[3] = dict(servo[3], command=mav.MAV_CMD_DO_SET_SERVO)
    nan = [dict(i) for i in good]
    nan[4] = dict(nan[4], z=math.nan)
    up = SitlUp(bin_path, "--instance", str(INSTANCE))
    try:
        m = up.connect(INSTANCE)
        assert upload(m, good)[0] == mav.MAV_MISSION_ACCEPTED
        takeoff(m, 5)
        time.sleep(4.0)
        for bad, code, names in [(servo, mav.MAV_MISSION_UNSUPPORTED, "item 3"),
                                 (nan, mav.MAV_MISSION_INVALID_PARAM7, "item 4")]:
            result, texts = upload(m, bad)
            assert result == code, (result, texts)
            assert any(names in t for t in texts), texts
        assert download(m)[1:] == good[1:], "the old mission was kept whole"
        hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == m.target_system)
        assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, "still armed"
        pos = wait_for(m, "GLOBAL_POSITION_INT")
        assert pos.relative_alt > 3000, f"still flying: {pos.relative_alt} mm"
    finally:
        up.stop()


def test_the_mission_survives_an_autopilot_restart(bin_path, tmp_path):
    items = wpl_items(SQUARE)
    v = Vehicle(bin_path, tmp_path)
    try:
        m = v.gcs()
        assert upload(m, items)[0] == mav.MAV_MISSION_ACCEPTED
        stored = pathlib.Path(str(v.params) + ".mission")
        deadline = time.time() + 5
        while not stored.exists() and time.time() < deadline:
            time.sleep(0.1)
        assert stored.exists(), "no mission file next to the parameters"
        m.close()
        v.stop_autopilot()
        v.start_autopilot()
        m = v.gcs()
        assert download(m)[1:] == items[1:]
        # A corrupt file: a warning naming it and the line, and an empty mission.
        m.close()
        v.stop_autopilot()
        stored.write_text(stored.read_text().replace("mission 2 3 16", "mission 2 3 ?", 1))
        v.start_autopilot()
        m = v.gcs()
        assert len(download(m)) == 1
        log = (tmp_path / "autopilot.log").read_text()
        assert f"{stored}:4:" in log, log[-2000:]
    finally:
        v.close()


def test_mavproxy_wp_load_and_wp_list(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path)
    try:
        text, after = run_mavproxy(v, tmp_path, "param,wp", [f"wp load {SQUARE}", "wp list"], settle=4.0)
        assert "Sent all 8 waypoints" in after or "Loaded 8 waypoints" in after, after
        assert "Requesting 8 waypoints" in after, after
        m = v.gcs()
        assert download(m)[1:] == wpl_items(SQUARE)[1:]
    finally:
        v.close()


def offset(lat, lon, north, east):
    """(lat, lon) degE7 `north`, `east` m from a point (flat Earth: a few tens of metres)."""
    dlat = north / 111_319.5
    dlon = east / (111_319.5 * math.cos(math.radians(lat * 1e-7)))
    return int(round(lat + dlat * 1e7)), int(round(lon + dlon * 1e7))


def test_auto_flies_the_mission_from_the_ground_and_lands(bin_path, tmp_path):
    """As ArduCopter for a GCS without sticks: armed in GUIDED on the ground, AUTO, then
    MAV_CMD_MISSION_START; every nav item reached in order (MISSION_ITEM_REACHED), MISSION_CURRENT
    advancing, NAV_CONTROLLER_OUTPUT with the distance to the waypoint, and at the end the vehicle
    lands and disarms. The mission goes up as `QGC WPL 110` text, read by pymavlink's loader."""
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--speed", "5")
    try:
        m = up.connect(INSTANCE)
        wait_position_ok(m)
        home = wait_for(m, "HOME_POSITION", timeout=8.0)
        assert home is not None
        lat, lon = home.latitude, home.longitude
        legs = [(20, 0), (20, 20), (0, 20), (0, 0)]
        lines = ["QGC WPL 110",
                 f"0\t1\t0\t16\t0\t0\t0\t0\t{lat * 1e-7:.8f}\t{lon * 1e-7:.8f}\t{home.altitude * 1e-3:.2f}\t1",
                 "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t8\t1"]
        for k, (n, e) in enumerate(legs):
            la, lo = offset(lat, lon, n, e)
            lines.append(f"{k + 2}\t0\t3\t16\t0\t0\t0\t0\t{la * 1e-7:.8f}\t{lo * 1e-7:.8f}\t8\t1")
        lines.append("6\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1")
        path = tmp_path / "box.waypoints"
        path.write_text("\n".join(lines) + "\n")
        items = wpl_items(path)
        result, texts = upload(m, items)
        assert result == mav.MAV_MISSION_ACCEPTED, texts
        # LAND at 1 m/s: the test's wall time (ArduCopter lands at LAND_SPEED too).
        m.mav.param_set_send(m.target_system, 1, b"LAND_SPEED", 100, mav.MAV_PARAM_TYPE_INT16)
        assert wait_for(m, "PARAM_VALUE", lambda p: p.param_id == "LAND_SPEED") is not None
        arm_guided(m, "GUIDED")
        m.set_mode("AUTO")
        ack = wait_for(m, "COMMAND_ACK", lambda a: a.command == 176)
        assert ack is not None and ack.result == 0, ack
        # Landed in AUTO it waits for MISSION_START (well inside DISARM_DELAY's 10 s).
        time.sleep(0.4)
        pos = wait_for(m, "GLOBAL_POSITION_INT")
        assert pos.relative_alt < 1000, pos
        ack = command(m, mav.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None and ack.result == 0, ack
        reached, current, dists, texts = [], [], [], []
        armed, alt_max = True, 0
        deadline = time.time() + 50.0
        while time.time() < deadline:
            msg = m.recv_match(type=["MISSION_ITEM_REACHED", "MISSION_CURRENT", "NAV_CONTROLLER_OUTPUT",
                                     "HEARTBEAT", "STATUSTEXT", "GLOBAL_POSITION_INT"],
                               blocking=True, timeout=0.5)
            if msg is None or msg.get_srcSystem() != m.target_system:
                continue
            t = msg.get_type()
            if t == "MISSION_ITEM_REACHED":
                reached.append(msg.seq)
            elif t == "MISSION_CURRENT" and (not current or current[-1] != msg.seq):
                current.append(msg.seq)
            elif t == "NAV_CONTROLLER_OUTPUT":
                dists.append(msg.wp_dist)
            elif t == "STATUSTEXT":
                texts.append(msg.text)
            elif t == "GLOBAL_POSITION_INT":
                alt_max = max(alt_max, msg.relative_alt)
            elif t == "HEARTBEAT" and msg.type != mav.MAV_TYPE_GCS:
                armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                if not armed and 6 in reached:
                    break
        assert reached == [1, 2, 3, 4, 5, 6], (reached, texts)
        assert [s for s in current if s >= 1] == [1, 2, 3, 4, 5, 6], current
        assert "Mission: 2 WP" in texts and "Reached command #5" in texts, texts
        assert max(dists) >= 15, f"NAV_CONTROLLER_OUTPUT.wp_dist never showed a leg: {dists}"
        assert 6_500 < alt_max < 10_000, f"climbed to {alt_max} mm (take-off to 8 m)"
        assert not armed, "landed but still armed"
    finally:
        up.stop()

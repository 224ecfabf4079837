"""The 3-D view in headless Chromium (docs/view.md): the page of `sitl up` loads with no
console error and renders; a 10° roll step flown by pymavlink shows on its HUD and in its
pixels; a scenario's replay seeks with its slider; two vehicles share one scene; the page
reconnects when the simulator restarts; a mission and fence uploaded by pymavlink are drawn and
follow the next upload. Screenshots go to target/test-artefacts/view/."""

import contextlib
import csv
import json
import math
import pathlib
import subprocess
import time
import urllib.request

import pytest

import browser
from kestrel import SitlUp, arm_guided, attitude_target, mavutil, set_param
from test_mission import upload
from conftest import free_port

REPO = pathlib.Path(__file__).resolve().parents[2]
mav = mavutil.mavlink
ROLL = "return parseFloat(document.getElementById('hud-roll').textContent)"


def open_view(driver, port):
    # 15 frames a second: the flight tests beside these need the CPU more.
    driver.get(f"http://127.0.0.1:{port}/?fps=15")
    browser.wait_until(driver, "return window.kestrelView && kestrelView.renders > 10",
                       what="the page renders")


@contextlib.contextmanager
def live_view(bin_path, tmp_path, chromium):
    """`sitl up --instance 0` with its page open and live: (pymavlink connection, web port)."""
    port = free_port()
    up = SitlUp(bin_path, "--instance", "0", "--web", f"127.0.0.1:{port}",
                log_dir=tmp_path / "logs")
    try:
        m = up.connect(0)
        open_view(chromium, port)
        browser.wait_until(chromium, "return kestrelView.connected && kestrelView.messages > 20",
                           what="live frames")
        yield m, port
    finally:
        up.stop()


@pytest.fixture
def chromium():
    driver = browser.chromium()
    yield driver
    driver.quit()


@pytest.mark.xdist_group("up-0")
def test_the_page_shows_a_roll_step_flown_by_pymavlink(bin_path, tmp_path, chromium):
    with live_view(bin_path, tmp_path, chromium) as (m, port):
        assert browser.console_errors(chromium) == []
        still = browser.pixels(chromium)
        assert browser.distinct_colours(still) > 100, "a blank canvas"
        browser.screenshot(chromium, "live-on-the-ground.png")
        assert chromium.find_element("id", "hud-armed").text == "disarmed"

        arm_guided(m)
        end = time.time() + 3.0
        while time.time() < end:
            attitude_target(m, 0, 0.8)
            time.sleep(0.05)
        level = browser.pixels(chromium)
        rolls = []
        end = time.time() + 6.0
        while time.time() < end:
            attitude_target(m, 10, 0.5)
            rolls.append(chromium.execute_script(ROLL))
            if len(rolls) > 20 and all(abs(r - 10) <= 1 for r in rolls[-5:]):
                break
            time.sleep(0.05)
        assert abs(rolls[-1] - 10) <= 1, f"the HUD's roll: {rolls[-10:]}"
        # The vehicle's own telemetry: its estimate (the ghost) and its target (the outline).
        estimate, target = chromium.execute_script(
            "const f = kestrelView.vehicles.get(0).frame;"
            " return [f.estimate && f.estimate.attitude_deg[0], f.target_attitude_deg && f.target_attitude_deg[0]]")
        assert abs(estimate - 10) <= 2 and abs(target - 10) <= 0.5, (estimate, target)
        assert chromium.find_element("id", "hud-armed").text == "ARMED"
        assert chromium.find_element("id", "hud-mode").text == "GUIDED_NOGPS"
        rolled = browser.pixels(chromium)
        moved = browser.changed_fraction(level, rolled)
        assert moved > 0.01, f"only {moved:.3%} of the pixels changed"
        browser.screenshot(chromium, "live-roll-step.png")
        assert browser.console_errors(chromium) == []
    # The vehicle's own on-board log of the flight replays in the view: the same roll step.
    logs = sorted((tmp_path / "logs").glob("*.BIN"))
    assert logs, list((tmp_path / "logs").iterdir())
    frames = replay_frames(bin_path, logs[-1])
    assert any(f["armed"] and f["mode"] == "GUIDED_NOGPS" and abs(f["truth"]["attitude_deg"][0] - 10) < 1
               for f in frames), f"{len(frames)} frames, none rolled 10°"


def replay_frames(bin_path, log):
    """The frames `sitl view LOG` serves."""
    port = free_port()
    view = subprocess.Popen([str(bin_path("sitl")), "view", str(log), "--web", f"127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert f"http://127.0.0.1:{port}/" in view.stdout.readline(), view.stderr.read()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/replay.json", timeout=10) as r:
            return json.load(r)
    finally:
        view.terminate()
        view.wait(timeout=10)


@pytest.mark.xdist_group("up-0")
def test_the_page_reconnects_when_the_simulator_restarts(bin_path, tmp_path, chromium):
    port = free_port()
    args = ("--instance", "0", "--web", f"127.0.0.1:{port}", "--speed", "2")
    up = SitlUp(bin_path, *args, log_dir=tmp_path / "logs1")
    try:
        up.connect(0)
        open_view(chromium, port)
        browser.wait_until(chromium, "return kestrelView.messages > 20", what="live frames")
    finally:
        up.stop()
    browser.wait_until(chromium, "return !kestrelView.connected", what="the page sees it go")
    # "simulator gone; reconnecting", then each failed try "simulator not reachable; retrying".
    status = chromium.find_element("id", "hud-status").text
    assert "reconnecting" in status or "retrying" in status, status
    before = chromium.execute_script("return kestrelView.messages")
    up = SitlUp(bin_path, *args, log_dir=tmp_path / "logs2")
    try:
        up.connect(0)
        browser.wait_until(chromium, f"return kestrelView.connected && kestrelView.messages > {before + 20}",
                           timeout=20, what="frames from the new simulator")
        assert chromium.find_element("id", "hud-status").text == "live"
    finally:
        up.stop()


@pytest.mark.xdist_group("up-3-4")
def test_two_vehicles_appear_in_one_scene(bin_path, tmp_path, chromium):
    port = free_port()
    up = SitlUp(bin_path, "--instance", "3", "--count", "2", "--web", f"127.0.0.1:{port}",
                log_dir=tmp_path / "logs")
    try:
        up.connect(3)
        open_view(chromium, port)
        browser.wait_until(chromium, "return [...kestrelView.vehicles.values()].every(v => v.frame)"
                           " && kestrelView.vehicles.size == 2", what="frames of both vehicles")
        options = [o.text for o in chromium.find_elements("css selector", "#vehicle option")]
        assert [o.split()[0] for o in options] == ["3", "4"], options
        chromium.find_element("css selector", "[data-camera=top]").click()
        time.sleep(0.5)
        # Both drawn inside the top-down camera's picture.
        inside = chromium.execute_script("""
            return [...kestrelView.vehicles.values()].map(v => {
              const p = v.truth.group.position.clone().project(kestrelView.camera);
              return Math.abs(p.x) < 1 && Math.abs(p.y) < 1;
            });""")
        assert inside == [True, True]
        browser.screenshot(chromium, "two-vehicles-top-down.png")
        assert browser.console_errors(chromium) == []
    finally:
        up.stop()


def test_a_scenario_replay_seeks_with_the_slider(bin_path, tmp_path, chromium):
    run = tmp_path / "bench.csv"
    subprocess.run([str(bin_path("sitl")), "scenario", str(REPO / "scenarios" / "bench.toml"),
                    "--csv", str(run)], check=True, capture_output=True)
    rows = list(csv.DictReader(run.open()))
    stepped = next(float(r["t_s"]) for r in rows if float(r["roll_deg"]) > 9.5)
    port = free_port()
    view = subprocess.Popen([str(bin_path("sitl")), "view", str(run), "--web", f"127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert f"http://127.0.0.1:{port}/" in view.stdout.readline()
        open_view(chromium, port)
        browser.wait_until(chromium, "return kestrelView.replay && kestrelView.replay.frames.length",
                           what="the replay's frames")
        chromium.find_element("id", "play").click()
        assert chromium.find_element("id", "play").text == "play"
        shots = {}
        for t in (stepped - 2.0, stepped + 1.0):
            chromium.execute_script(
                "const s = document.getElementById('seek'); s.value = arguments[0];"
                " s.dispatchEvent(new Event('input'));", t)
            time.sleep(0.3)
            shown = chromium.find_element("id", "hud-time").text
            assert abs(float(shown.split()[1]) - t) <= 0.03, (t, shown)
            expected = min(rows, key=lambda r: abs(float(r["t_s"]) - t))
            assert abs(chromium.execute_script(ROLL) - float(expected["roll_deg"])) <= 0.2
            shots[t] = browser.pixels(chromium)
        browser.screenshot(chromium, "replay-after-the-step.png")
        # The frame rolls 10° on its bench: a small part of the picture, but it moves.
        assert browser.changed_fraction(*shots.values()) > 0.002
        assert browser.console_errors(chromium) == []
    finally:
        view.terminate()
        view.wait(timeout=10)


def offset_e7(north_m, east_m, home=(-35.363261, 149.165230)):
    """Latitude and longitude ×10⁷ of a point north_m, east_m of `home` (sitl up's, CMAC)."""
    lat = home[0] + north_m / 111_319.5
    lon = home[1] + east_m / (111_319.5 * math.cos(math.radians(home[0])))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def item(command, frame, north_m, east_m, z, p1=0.0):
    x, y = offset_e7(north_m, east_m) if (north_m or east_m) else (0, 0)
    return dict(command=command, frame=frame, p=(p1, 0.0, 0.0, 0.0), x=x, y=y, z=z)


def session_plan(port, vehicle, ready, timeout=8.0):
    """The vehicle's plan in /session.json once `ready(plan)` holds."""
    deadline = time.time() + timeout
    while True:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/session.json", timeout=5) as r:
            plan = next(v["plan"] for v in json.load(r)["vehicles"] if v["vehicle"] == vehicle)
        if ready(plan) or time.time() > deadline:
            return plan
        time.sleep(0.2)


def near(a, b, tol=0.5):
    return len(a) == len(b) and all(abs(x - y) <= tol for x, y in zip(a, b))


@pytest.mark.xdist_group("up-0")
def test_a_mission_and_fence_uploaded_by_pymavlink_are_drawn_and_follow_the_next_upload(
        bin_path, tmp_path, chromium):
    with live_view(bin_path, tmp_path, chromium) as (m, port):
        hud = lambda: chromium.find_element("id", "hud-plan").text  # noqa: E731
        browser.wait_until(chromium, "return document.getElementById('hud-plan').textContent"
                           " == 'no mission · no fence'", what="an empty plan on the HUD")
        chromium.find_element("css selector", "[data-camera=top]").click()
        time.sleep(0.5)
        before = browser.pixels(chromium)

        rel, glob = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_INT
        mission = [
            item(mav.MAV_CMD_NAV_WAYPOINT, glob, 0.001, 0, 584.0),
            item(mav.MAV_CMD_NAV_TAKEOFF, rel, 0, 0, 10.0),
            item(mav.MAV_CMD_NAV_WAYPOINT, rel, 40, 0, 10.0),
            item(mav.MAV_CMD_NAV_WAYPOINT, rel, 40, 30, 15.0),
            item(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, rel, 0, 0, 0.0),
        ]
        assert upload(m, mission)[0] == mav.MAV_MISSION_ACCEPTED
        vertex = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
        square = [(60, -60), (60, 60), (-60, 60), (-60, -60)]
        fence = [item(vertex, mav.MAV_FRAME_GLOBAL, n, e, 0.0, p1=4) for n, e in square]
        fence.append(item(mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, mav.MAV_FRAME_GLOBAL, 20, 20, 0.0, p1=10))
        assert upload(m, fence, mav.MAV_MISSION_TYPE_FENCE)[0] == mav.MAV_MISSION_ACCEPTED
        for name, value in [("FENCE_TYPE", 7), ("FENCE_RADIUS", 80), ("FENCE_ALT_MAX", 40),
                            ("FENCE_ENABLE", 1)]:
            assert set_param(m, name, value) is not None, name

        plan = session_plan(port, 0, lambda p: p["fence"]["alt_max_m"] and len(p["waypoints_ned_m"]) == 4
                            and p["fence"]["polygons"])
        expected = [[0, 0, -10], [40, 0, -10], [40, 30, -15], [0, 0, -15]]
        assert all(near(a, b) for a, b in zip(plan["waypoints_ned_m"], expected)) and \
            len(plan["waypoints_ned_m"]) == 4, plan["waypoints_ned_m"]
        f = plan["fence"]
        assert f["enabled"] and f["home_radius_m"] == 80 and f["alt_max_m"] == 40, f
        assert [p["inclusion"] for p in f["polygons"]] == [True]
        assert all(near(v, s) for v, s in zip(f["polygons"][0]["vertices_ne_m"], square)), f
        assert [(c["inclusion"], c["radius_m"]) for c in f["circles"]] == [(False, 10)]
        assert near(f["circles"][0]["centre_ne_m"], [20, 20])

        browser.wait_until(chromium, "return document.getElementById('hud-plan').textContent =="
                           " 'mission 4 wp · fence 1 polygon, 1 circle, r 80 m, ceiling 40 m'",
                           what="the plan on the HUD")
        time.sleep(0.5)
        browser.screenshot(chromium, "plan-top-down.png")
        # Top-down from 14 m, the take-off point 10 m above home and the path from it show.
        assert browser.changed_fraction(before, browser.pixels(chromium)) > 0.002

        # Another ground station's upload: the page follows within seconds, no reload.
        assert upload(m, mission[:3])[0] == mav.MAV_MISSION_ACCEPTED
        browser.wait_until(chromium, "return document.getElementById('hud-plan').textContent"
                           ".startsWith('mission 2 wp')", timeout=8, what="the new mission")
        assert len(session_plan(port, 0, lambda p: True)["waypoints_ned_m"]) == 2
        assert browser.console_errors(chromium) == []
        assert "mission 2 wp" in hud()

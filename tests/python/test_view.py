"""The 3-D view in headless Chromium (docs/view.md): the page of `sitl up` loads with no
console error and renders; a 10° roll step flown by pymavlink shows on its HUD and in its
pixels; a scenario's replay seeks with its slider; two vehicles share one scene; the page
reconnects when the simulator restarts. Screenshots go to target/test-artefacts/view/."""

import csv
import json
import pathlib
import subprocess
import time
import urllib.request

import pytest

import browser
from kestrel import SitlUp, arm_guided, attitude_target
from conftest import free_port

REPO = pathlib.Path(__file__).resolve().parents[2]
ROLL = "return parseFloat(document.getElementById('hud-roll').textContent)"


def open_view(driver, port):
    # 15 frames a second: the flight tests beside these need the CPU more.
    driver.get(f"http://127.0.0.1:{port}/?fps=15")
    browser.wait_until(driver, "return window.kestrelView && kestrelView.renders > 10",
                       what="the page renders")


@pytest.fixture
def chromium():
    driver = browser.chromium()
    yield driver
    driver.quit()


@pytest.mark.xdist_group("up-0")
def test_the_page_shows_a_roll_step_flown_by_pymavlink(bin_path, tmp_path, chromium):
    port = free_port()
    up = SitlUp(bin_path, "--instance", "0", "--web", f"127.0.0.1:{port}",
                log_dir=tmp_path / "logs")
    try:
        m = up.connect(0)
        open_view(chromium, port)
        browser.wait_until(chromium, "return kestrelView.connected && kestrelView.messages > 20",
                           what="live frames")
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
    finally:
        up.stop()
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
    assert "reconnecting" in chromium.find_element("id", "hud-status").text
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

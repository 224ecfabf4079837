"""Headless Chromium for the 3-D view's tests and benchmark: Debian's `chromium` and
`chromedriver`, driven by Selenium; WebGL through SwiftShader (there is no GPU)."""

import os
import pathlib
import tempfile
import time

from selenium import webdriver
from selenium.webdriver.chrome.service import Service

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
# What works as root on a closed network: no sandbox, no background connections of
# Chromium's own, software WebGL.
FLAGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader", "--window-size=1024,640",
]

ARTEFACTS = pathlib.Path(__file__).resolve().parents[2] / "target" / "test-artefacts" / "view"


def chromium():
    """A fresh headless Chromium (its own profile) that keeps the console's messages."""
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tempfile.mkdtemp(prefix='kestrel-chromium-')}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    # Scheduled only when nothing else wants the CPU (SCHED_IDLE, which Chromium's own
    # priority changes keep): software WebGL takes whole cores, and the flight tests that run
    # beside these (at --speed 1, on the wall clock) must not wait for it.
    idle = lambda: os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # noqa: E731
    service = Service(CHROMEDRIVER, popen_kw={"preexec_fn": idle})
    return webdriver.Chrome(service=service, options=options)


def console_errors(driver):
    """The console's errors since the last call (warnings such as SwiftShader's are not)."""
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def wait_until(driver, script, timeout=15.0, what=None):
    """Polls `script` (JavaScript returning a value) until it is truthy; returns it."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = driver.execute_script(script)
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"{what or script} not true within {timeout} s")


# The canvas's pixels, sampled on a grid: what a person sees of the scene.
PIXELS = """
const c = document.getElementById('scene');
const w = 160, h = 100;
const copy = document.createElement('canvas');
copy.width = w; copy.height = h;
const g = copy.getContext('2d');
g.drawImage(c, 0, 0, w, h);
return Array.from(g.getImageData(0, 0, w, h).data);
"""


def pixels(driver):
    """The scene's pixels (160 x 100 RGBA, scaled down)."""
    return driver.execute_script(PIXELS)


def distinct_colours(px):
    return len({tuple(px[i:i + 3]) for i in range(0, len(px), 4)})


def changed_fraction(a, b, threshold=24):
    """Fraction of pixels whose colour moved by more than `threshold` in a channel."""
    n = len(a) // 4
    moved = sum(1 for i in range(0, len(a), 4)
                if max(abs(a[i + k] - b[i + k]) for k in range(3)) > threshold)
    return moved / n


def screenshot(driver, name):
    """Saves a screenshot among the test artefacts; returns its path."""
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTEFACTS / name
    driver.save_screenshot(str(path))
    return path

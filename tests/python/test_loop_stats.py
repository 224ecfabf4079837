"""The flight loop's timing as a GCS sees it on `sitl up`: SYS_STATUS.load is the loop's busy
share (ArduPilot's scheduler load, permille), and every 10 s of vehicle time the loop's window
figures arrive as NAMED_VALUE_FLOATs named after ArduPilot's PM log fields."""

import time

import pytest

from conftest import REPO
from kestrel import SitlUp

# Instance 2 shares its ports with test_mavsdk.py: the same xdist group runs them in turn.
INSTANCE = 2

NAMES = ["PM_NLoop", "PM_NLon", "PM_MaxT", "PM_MeanT", "PM_J50", "PM_J99", "PM_JMax", "PM_Load"]


def named_values(m, timeout):
    """One window's figures {name: value}: from its first name (PM_NLoop) to its last."""
    got = {}
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=1.0)
        if msg is None:
            continue
        name = msg.name.rstrip("\0") if isinstance(msg.name, str) else msg.name.decode().rstrip("\0")
        if name == NAMES[0]:
            got = {}
        if got or name == NAMES[0]:
            got[name] = msg.value
        if len(got) == len(NAMES):
            return got
    return got


# The physics link, and the board backend over the device models (`--hw-sim`): the jitter of
# both at --speed 1 is what docs/PERFORMANCE.md reports (this test prints it).
BACKENDS = {"physics-link": (), "hw-sim": ("--hw-sim", str(REPO / "boards" / "gy86-pca9685.toml"))}


@pytest.mark.xdist_group("up-2")
@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_load_and_loop_figures_reach_the_gcs(bin_path, backend):
    up = SitlUp(bin_path, "--instance", str(INSTANCE), *BACKENDS[backend])
    try:
        m = up.connect(INSTANCE, timeout=10.0)
        # The loop's busy share: a control step takes time, so the load is above 0, and a
        # 400 Hz loop on the physics link is far from saturated.
        loads = []
        deadline = time.time() + 5
        while time.time() < deadline and len(loads) < 4:
            s = m.recv_match(type="SYS_STATUS", blocking=True, timeout=1.0)
            if s is not None:
                loads.append(s.load)
        assert loads, "no SYS_STATUS"
        assert loads[-1] > 0, f"SYS_STATUS.load stays 0: {loads}"
        assert max(loads) < 1000, loads
        # The first window closes 10 s of vehicle time after the first step.
        v = named_values(m, timeout=25.0)
        print(backend, "SYS_STATUS.load", loads, "window", v)
        assert sorted(v) == sorted(NAMES), f"window figures incomplete: {v}"
        assert v["PM_NLoop"] >= 1000, v
        # At --speed 1 the plant paces the loop at its 400 Hz; a loaded machine may fall
        # behind, never run ahead.
        assert 2400 <= v["PM_MeanT"] <= 5000, v
        assert v["PM_MaxT"] >= v["PM_MeanT"], v
        assert 0 <= v["PM_J50"] <= v["PM_J99"] <= v["PM_JMax"], v
        assert 0 <= v["PM_NLon"] <= v["PM_NLoop"], v
        assert 0 < v["PM_Load"] < 1000, v
    finally:
        rc, out, err = up.stop()
    assert rc == 0, err
    # The same window in the autopilot's log, as ArduPilot writes its PM every 10 s.
    logged = [line for line in err.splitlines() if "loop: " in line and " loops at " in line]
    assert logged, f"no loop statistics in the log: {err[-2000:]}"
    assert f"{int(v['PM_NLoop'])} loops at" in "\n".join(logged), (logged, v)

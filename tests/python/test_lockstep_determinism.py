"""Lockstep over the real physics link is deterministic: the same flight at
`--speed max` twice gives the same telemetry, and `--speed 1` gives the same attitude trajectory
in simulated time as `--speed max`. The vehicle sits on its noisy IMU, so the telemetry carries
the seeded sensor noise through the estimator."""

import socket
import subprocess
import time

from pymavlink import mavutil

from conftest import free_udp_port


def wait_bound(port, timeout=10.0):
    """Until a process holds UDP `port` (our own bind fails): the plant is listening. The
    autopilot starts after that, so lockstep begins with its first frame (an autopilot that
    starts first holds its clock at 0 and only says, once a wall second, that it waits)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return
        finally:
            s.close()
        time.sleep(0.01)
    raise AssertionError(f"nothing bound UDP {port}")


def fly(bin_path, tmp_path, name, speed, until_s, extra_args=()):
    """Runs plant + autopilot until the vehicle clock passes `until_s`; returns the ATTITUDE
    records of the autopilot's tlog up to `until_s` of vehicle time. `extra_args` go to the
    autopilot (test_hw_sim.py: `--board B --hw-sim`)."""
    physics, gcs = free_udp_port(), free_udp_port()
    tlog = tmp_path / f"{name}.tlog"
    plant = subprocess.Popen([str(bin_path("sitl")), "serve", "--port", str(physics), "--speed", speed,
                              "--seed", "3"], stderr=subprocess.DEVNULL)
    wait_bound(physics)
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}")
    autopilot = subprocess.Popen([str(bin_path("autopilot")), "--sim", f"127.0.0.1:{physics}",
                                  "--link", f"udpout:127.0.0.1:{gcs}", "--tlog", str(tlog),
                                  "--log-dir", str(tmp_path / f"{name}-logs"), *extra_args],
                                 stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            m = listener.recv_match(type="ATTITUDE", blocking=True, timeout=1)
            if m is not None and m.time_boot_ms > until_s * 1000 + 500:
                break
        else:
            raise AssertionError("the vehicle clock did not reach the end of the flight")
    finally:
        autopilot.terminate()
        autopilot.wait(timeout=10)
        plant.terminate()
        plant.wait(timeout=10)
        listener.close()
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    while (m := log.recv_match(type="ATTITUDE")) is not None:
        if m.time_boot_ms > until_s * 1000:
            break
        out.append((m.time_boot_ms, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed))
    return out


def test_same_flight_twice_at_max_speed_gives_identical_telemetry(bin_path, tmp_path):
    a = fly(bin_path, tmp_path, "a", "max", 60.0)
    b = fly(bin_path, tmp_path, "b", "max", 60.0)
    assert len(a) > 500, "a minute of ATTITUDE at the default rate"
    assert a == b
    assert len({r[1:] for r in a}) > 100, "noise makes the records differ from each other"


def test_real_time_and_max_speed_fly_the_same_trajectory(bin_path, tmp_path):
    fast = fly(bin_path, tmp_path, "max", "max", 5.0)
    live = fly(bin_path, tmp_path, "live", "1", 5.0)
    assert len(fast) > 30
    assert live == fast

"""Stream rates as ArduCopter's SRn_* parameters, one set per link: what a
pymavlink client measures on each link of the real `sitl serve` + `autopilot` binaries."""

import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)
from conftest import free_udp_port  # noqa: E402
from kestrel import GCS_SYSID, Vehicle, set_param, wait_for  # noqa: E402

GROUPS = ["RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2",
          "EXTRA3", "PARAMS", "ADSB"]
DEFAULTS = {"EXT_STAT": 2, "RC_CHAN": 2, "POSITION": 4, "EXTRA1": 10, "EXTRA2": 4, "EXTRA3": 1}
SPEED = "5"


def connect(port):
    """A GCS on a udpin link of the vehicle: it speaks first so the link learns its address."""
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=GCS_SYSID)
    deadline = time.time() + 15
    while time.time() < deadline:
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is not None:
            m.target_system, m.target_component = 1, 1
            return m
    raise AssertionError(f"no HEARTBEAT on udp {port}")


def attitude_rate(m, vehicle_secs=3.0):
    """ATTITUDE messages per second of vehicle time (their time_boot_ms), from now on."""
    while m.recv_match(blocking=False) is not None:
        pass
    times = []
    deadline = time.time() + 30
    while time.time() < deadline:
        msg = m.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
        if msg is None:
            if times or time.time() > deadline - 25:
                # Nothing for a wall second at speed 5: the stream is off (or very slow).
                break
            continue
        times.append(msg.time_boot_ms)
        if times[-1] - times[0] >= vehicle_secs * 1000:
            break
    if len(times) < 2:
        return 0.0
    return (len(times) - 1) / ((times[-1] - times[0]) / 1000.0)


def test_sr_parameters_set_each_links_rate_at_once_and_survive_a_restart(bin_path, tmp_path):
    second = free_udp_port()
    v = Vehicle(bin_path, tmp_path, speed=SPEED, extra_args=["--link", f"udpin:127.0.0.1:{second}"])
    try:
        m0, m1 = v.gcs(), connect(second)
        r0, r1 = attitude_rate(m0), attitude_rate(m1)
        assert abs(r0 - 10) < 1.5 and abs(r1 - 10) < 1.5, (r0, r1)
        # Link 0 (the first --link) is SR0_*, the second SR1_*.
        echo = set_param(m0, "SR0_EXTRA1", 25)
        assert echo is not None and echo.param_value == 25
        r0, r1 = attitude_rate(m0), attitude_rate(m1)
        assert abs(r0 - 25) < 2.5, f"link 0 after SR0_EXTRA1 25: {r0:.1f} Hz"
        assert abs(r1 - 10) < 1.5, f"link 1 keeps SR1_EXTRA1: {r1:.1f} Hz"
        assert set_param(m0, "SR1_EXTRA1", 2).param_value == 2
        r1 = attitude_rate(m1, vehicle_secs=4.0)
        assert abs(r1 - 2) < 0.5, f"link 1 after SR1_EXTRA1 2: {r1:.1f} Hz"
        m0.close()
        m1.close()
        # Saved like every parameter: the next start streams at the set rates.
        v.stop_autopilot()
        v.start_autopilot()
        m0 = v.gcs()
        r0 = attitude_rate(m0)
        assert abs(r0 - 25) < 2.5, f"after a restart: {r0:.1f} Hz"
        m0.close()
    finally:
        v.close()


def test_param_request_list_lists_every_links_sr_parameters(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path, speed=SPEED)
    try:
        m = v.gcs()
        m.mav.param_request_list_send(1, 1)
        values, indices, count = {}, set(), None
        deadline = time.time() + 20
        while time.time() < deadline and (count is None or len(values) < count):
            p = wait_for(m, "PARAM_VALUE", timeout=2.0)
            if p is None:
                if count is None:
                    break
                # What a starved client's socket dropped is asked for by index, as MAVProxy
                # and QGroundControl do after a list.
                for i in sorted(set(range(count)) - indices)[:50]:
                    m.mav.param_request_read_send(1, 1, b"", i)
                continue
            count = p.param_count
            values[p.param_id] = p.param_value
            indices.add(p.param_index)
        assert count is not None and len(values) == count, (count, len(values))
        for n in range(6):
            for g in GROUPS:
                name = f"SR{n}_{g}"
                assert name in values, f"{name} not listed"
                assert values[name] == DEFAULTS.get(g, 0), (name, values[name])
        assert "SR6_EXTRA1" not in values
        m.close()
    finally:
        v.close()

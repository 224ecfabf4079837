"""End-to-end battery: the real `sitl serve` (a Li-Po pack) and `autopilot`
on free ports at --speed 10, read as a GCS reads BATTERY_STATUS, SYS_STATUS and STATUSTEXT.
Seen before: BATTERY_STATUS fault_bitmask 1 (DEEP_DISCHARGE) at 12.57 V and battery_remaining
-1 in every client, and no battery failsafe."""

import os
import re
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)
from kestrel import Vehicle, arm_guided, attitude_target, set_param, wait_for  # noqa: E402

BATTERY_BIT = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
LAND = 9


def test_a_full_pack_reads_healthy_with_its_charge(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path, speed="10")
    try:
        m = v.gcs()
        b = wait_for(m, "BATTERY_STATUS", timeout=10)
        assert b is not None, "no BATTERY_STATUS"
        assert b.fault_bitmask == 0, f"fault bits on a full pack: {b.fault_bitmask}"
        assert 0 <= b.battery_remaining <= 100, b.battery_remaining
        assert b.battery_remaining >= 95, f"a full pack at {b.battery_remaining} %"
        # The default airframe's 3S pack, full, at rest or idle: 4.2 V a cell less a little sag.
        assert 12.3 <= b.voltages[0] / 1000 <= 12.6, b.voltages
        assert all(c == 65535 for c in b.voltages[1:]), b.voltages
        assert b.current_consumed >= 0, b.current_consumed
        assert b.charge_state == mavutil.mavlink.MAV_BATTERY_CHARGE_STATE_OK, b.charge_state
        s = wait_for(m, "SYS_STATUS", timeout=5)
        assert 95 <= s.battery_remaining <= 100, s.battery_remaining
        assert 12.3 <= s.voltage_battery / 1000 <= 12.6, s.voltage_battery
        assert s.onboard_control_sensors_present & BATTERY_BIT
        assert s.onboard_control_sensors_health & BATTERY_BIT
    finally:
        v.close()


# A full 3S pack rests near 12.6 V and sags below 12.4 V under a hover's ~11 A, so this
# threshold is crossed only in flight; or a 100 mAh BATT_CAPACITY with 90 mAh as BATT_LOW_MAH:
# low once 10 mAh are used (a few seconds of flight at ~11 A).
@pytest.mark.parametrize("settings", [
    [("BATT_LOW_VOLT", 12.4), ("BATT_LOW_TIMER", 3), ("BATT_FS_LOW_ACT", 1)],
    [("BATT_CAPACITY", 100), ("BATT_LOW_MAH", 90), ("BATT_FS_LOW_ACT", 1)],
], ids=["voltage", "capacity"])
def test_low_battery_in_flight_lands_with_arducopters_text(bin_path, tmp_path, settings):
    v = Vehicle(bin_path, tmp_path, speed="10")
    try:
        m = v.gcs()
        for name, value in settings:
            p = set_param(m, name, value)
            assert p is not None and abs(p.param_value - value) < 1e-4, (name, p)
        arm_guided(m)
        text = None
        landed_mode = None
        status = None
        deadline = time.time() + 8.0  # 80 s of vehicle time
        while time.time() < deadline and (text is None or landed_mode is None):
            attitude_target(m, 0, 0.7)
            msg = m.recv_match(type=["STATUSTEXT", "HEARTBEAT"], blocking=True, timeout=0.05)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT" and msg.text.startswith("Battery 1"):
                text = text or msg.text
            if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1 and msg.custom_mode == LAND:
                landed_mode = landed_mode or msg
                status = msg.system_status
        assert text is not None, "no battery failsafe text in flight"
        match = re.fullmatch(r"Battery 1 is low (\d+\.\d\d)V used (\d+) mAh", text)
        assert match, text
        assert 11.0 < float(match.group(1)) < 12.6, text
        used = int(match.group(2))
        assert used > 0, text
        if dict(settings).get("BATT_LOW_MAH"):
            assert 10 <= used <= 12, text
        else:
            assert float(match.group(1)) < 12.4, text
        assert landed_mode is not None, "the failsafe did not switch to LAND"
        assert status == mavutil.mavlink.MAV_STATE_CRITICAL, status
        b = wait_for(m, "BATTERY_STATUS", timeout=5)
        assert b.charge_state == mavutil.mavlink.MAV_BATTERY_CHARGE_STATE_LOW, b.charge_state
        assert b.fault_bitmask == 0
        capacity = dict(settings).get("BATT_CAPACITY", 3300)
        want = 100 * (capacity - b.current_consumed) / capacity
        assert abs(b.battery_remaining - want) <= 1.5, (b.battery_remaining, b.current_consumed)
        s = wait_for(m, "SYS_STATUS", timeout=5)
        assert not s.onboard_control_sensors_health & BATTERY_BIT, "battery healthy in failsafe"
    finally:
        v.close()

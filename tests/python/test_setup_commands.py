"""Vehicle setup commands on `sitl up` as QGroundControl's Setup pages and MAVProxy send them:
the motor test spins exactly the named motor in the plant and stops at its
timeout, and is refused armed; the reboot restarts the autopilot (the heartbeat comes back
with a fresh boot time, parameters kept, on the ground, disarmed) and is refused armed; ESC
calibration set disarmed runs at the next boot (every output MOT_PWM_MAX, then MOT_PWM_MIN,
the parameter back to 0) and is refused armed; RUN_PREARM_CHECKS through pymavlink and
MAVProxy's `arm prearms`.

One `sitl up --instance 9` for the module, in order: the reboot tests change its state."""

import time
import types

import pytest

from conftest import _bin_path, free_udp_port
from kestrel import (SitlUp, command, mavutil, plant_control_port, plant_state, read_param,
                     set_param, wait_for)
from test_parity_texts import run_mavproxy

INSTANCE = 9
CONTROL_PORT = plant_control_port(INSTANCE)
FORCE_ARM = 21196
MAV = mavutil.mavlink

pytestmark = pytest.mark.xdist_group("up-9")


def rpm():
    return plant_state(CONTROL_PORT)["motor_rpm"]


@pytest.fixture(scope="module")
def up(tmp_path_factory):
    bin_path = _bin_path
    tmp = tmp_path_factory.mktemp("setup")
    link = free_udp_port()
    # MOT_PWM_MAX 1500: the ESC calibration's full-throttle phase then lifts nothing (the
    # plant has no propellers to take off).
    params = tmp / "vehicle.parm"
    params.write_text("MOT_PWM_MAX 1500\n")
    sitl = SitlUp(bin_path, "--instance", str(INSTANCE), "--speed", "2", "--params", str(params),
                  "--link", f"udpin:127.0.0.1:{link}")
    m = sitl.connect(INSTANCE)
    ns = types.SimpleNamespace(sitl=sitl, m=m, link_port=link, tmp=tmp, params=params)
    yield ns
    code, _, err = sitl.stop()
    assert code == 0, err


def arm(m, force=True):
    return command(m, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_ARM if force else 0)


def disarm(m):
    ack = command(m, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED


def text(m, starts, timeout=3.0):
    return wait_for(m, "STATUSTEXT", lambda s: s.text.startswith(starts), timeout)


def test_motor_test_spins_exactly_the_named_motor_and_stops_after_its_timeout(up):
    m = up.m
    assert max(rpm()) == 0.0
    # MAVProxy's `motortest 3 0 60 2`: test motor 3 (rear left, servo channel 2) at 60 % for
    # 2 s of vehicle time.
    ack = command(m, MAV.MAV_CMD_DO_MOTOR_TEST, 3, 0, 60, 2, 1, 0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    assert text(m, "starting motor test")
    time.sleep(0.4)
    spinning = rpm()
    assert spinning[1] > 500, spinning
    assert [spinning[i] for i in (0, 2, 3)] == [0.0, 0.0, 0.0], spinning
    servo = wait_for(m, "SERVO_OUTPUT_RAW", lambda s: s.servo2_raw != 1000)
    # 60 % of MOT_PWM_MIN..MAX (1000..1500 here).
    assert (servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw) == (
        1000, 1300, 1000, 1000)
    assert text(m, "finished motor test", timeout=5.0)
    # Spinning down with the motor lag: the plant's time, not the wall's, says when.
    deadline = time.time() + 10
    while max(rpm()) >= 50 and time.time() < deadline:
        time.sleep(0.2)
    assert max(rpm()) < 50, rpm()


def test_motor_test_and_reboot_and_esc_calibration_are_refused_armed(up):
    m = up.m
    assert arm(m).result == MAV.MAV_RESULT_ACCEPTED
    try:
        ack = command(m, MAV.MAV_CMD_DO_MOTOR_TEST, 1, 0, 30, 2, 1, 0)
        assert ack.result == MAV.MAV_RESULT_FAILED
        assert text(m, "Motor Test: vehicle armed")
        ack = command(m, MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        assert ack.result == MAV.MAV_RESULT_FAILED
        # Armed, RUN_PREARM_CHECKS is ArduPilot's TEMPORARILY_REJECTED.
        ack = command(m, MAV.MAV_CMD_RUN_PREARM_CHECKS)
        assert ack.result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
        value = set_param(m, "ESC_CALIBRATION", 3)
        assert value.param_value == 0
        assert text(m, "Param ESC_CALIBRATION: refused while armed")
    finally:
        disarm(m)


def boot_ms(m, timeout=5.0):
    st = wait_for(m, "SYSTEM_TIME", timeout=timeout)
    assert st is not None
    return st.time_boot_ms


def reboot(m):
    """pymavlink's reboot_autopilot(); the ACK, then the heartbeat back after a restart."""
    before = boot_ms(m)
    m.reboot_autopilot()
    ack = wait_for(m, "COMMAND_ACK", lambda a: a.command == MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED
    # The restarted autopilot says it waits for the plant (MAV_STATE_BOOT), then flies on
    # plant time again: the boot time starts near 0.
    assert wait_for(m, "HEARTBEAT", lambda h: h.system_status == MAV.MAV_STATE_BOOT, 10)
    assert wait_for(m, "HEARTBEAT", lambda h: h.system_status == MAV.MAV_STATE_STANDBY, 10)
    after = boot_ms(m)
    assert after < before and after < 5000, (before, after)


def test_reboot_restarts_the_autopilot_on_the_ground_disarmed_with_its_parameters(up):
    m = up.m
    pid = up.sitl.proc.pid
    assert set_param(m, "LAND_SPEED", 70).param_value == 70
    reboot(m)
    assert read_param(m, "LAND_SPEED").param_value == 70
    hb = wait_for(m, "HEARTBEAT")
    assert not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    state = plant_state(CONTROL_PORT)
    assert state["on_ground"] and max(state["motor_rpm"]) == 0.0, state
    # The same `sitl up`, still running: the autopilot restarted in place (execv, same PID).
    assert up.sitl.proc.poll() is None and up.sitl.proc.pid == pid
    assert "LAND_SPEED 70" in up.params.read_text()


def test_esc_calibration_set_disarmed_runs_at_the_next_boot_max_then_min(up):
    m = up.m
    assert set_param(m, "ESC_CALIBRATION", 3).param_value == 3
    reboot(m)
    # From the first step every output at MOT_PWM_MAX (1500 here), the plant's rotors all
    # spinning, and arming refused.
    servo = wait_for(m, "SERVO_OUTPUT_RAW", lambda s: s.servo1_raw == 1500, 3)
    assert servo and (servo.servo2_raw, servo.servo3_raw, servo.servo4_raw) == (1500,) * 3
    assert min(rpm()) > 1000, rpm()
    assert arm(m, force=True).result == MAV.MAV_RESULT_FAILED
    assert read_param(m, "ESC_CALIBRATION").param_value == 0
    # 5 s of vehicle time later, MOT_PWM_MIN until the next restart.
    assert text(m, "ESC calibration: Restart board", timeout=6.0)
    servo = wait_for(m, "SERVO_OUTPUT_RAW", lambda s: s.servo1_raw == 1000, 3)
    assert servo and (servo.servo2_raw, servo.servo3_raw, servo.servo4_raw) == (1000,) * 3
    assert "ESC_CALIBRATION 0" in up.params.read_text()
    # Restarted again: a normal boot.
    reboot(m)
    servo = wait_for(m, "SERVO_OUTPUT_RAW")
    assert servo.servo1_raw == 1000


def rc_throttle(m, pwm):
    m.mav.rc_channels_override_send(m.target_system, 1, 65535, 65535, pwm, 65535, 65535,
                                    65535, 65535, 65535)


def test_run_prearm_checks_reports_the_failures_to_pymavlink_and_mavproxy(up):
    m = up.m
    # The throttle stick up (an override that does not lapse meanwhile): STABILIZE's check
    # fails, and every run reports it.
    assert set_param(m, "RC_OVERRIDE_TIME", -1).param_value == -1
    rc_throttle(m, 1600)
    try:
        ack = command(m, MAV.MAV_CMD_RUN_PREARM_CHECKS)
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        assert text(m, "PreArm: throttle not low")
        _, after = run_mavproxy(up, up.tmp, "param,arm", ["arm prearms"], settle=2.0)
        assert "PreArm: throttle not low" in after, after
        assert "RUN_PREARM_CHECKS: ACCEPTED" in after, after
        # The SYS_STATUS pre-arm bit: present, enabled, not healthy while a check fails.
        bit = MAV.MAV_SYS_STATUS_PREARM_CHECK
        st = wait_for(m, "SYS_STATUS")
        assert st.onboard_control_sensors_present & bit and st.onboard_control_sensors_enabled & bit
        assert not st.onboard_control_sensors_health & bit
    finally:
        rc_throttle(m, 0)
        set_param(m, "RC_OVERRIDE_TIME", 3)

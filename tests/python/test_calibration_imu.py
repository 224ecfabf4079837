"""Sensor calibration of the IMU and barometer as a new user does it: `sitl up` on an
airframe whose IMU has the errors a real one has (gyro and accelerometer offsets, accelerometer
scale, a mounting tilt), calibrated with pymavlink and with MAVProxy's `gyrocal`, `calpress`,
`ahrstrim`, `accelcalsimple` and `accelcal`, the plant held in each position through its control
port (`sitl ctl hand …`, here the same line as a datagram). The results must cancel the plant's
errors, a 10° step must still meet the controller bounds after it, and refused or interrupted
calibrations must leave the parameters and their file as they were."""

import math
import time

import pytest
from pymavlink import mavutil

import kestrel
from conftest import REPO
from kestrel import (SitlUp, Vehicle, arm_guided, command, plant_control_port, plant_ctl,
                     read_param, up_ports, wait_for)
from test_flight import STEP_DEG, Pilot, check_step, stream_fast

mav = mavutil.mavlink
INSTANCE = 6
GCS_PORT = up_ports(INSTANCE)[1]
CAL = mav.MAV_CMD_PREFLIGHT_CALIBRATION
POS = mav.MAV_CMD_ACCELCAL_VEHICLE_POS
POS_SUCCESS, POS_FAILED = 16777215, 16777216
HANDS = ["level", "left", "right", "nose-down", "nose-up", "back"]

GYRO_OFFSET = (0.02, -0.015, 0.01)  # rad/s
ACCEL_OFFSET = (0.5, -0.4, 0.3)  # m/s²
ACCEL_SCALE = (1.03, 0.97, 1.04)
TILT_DEG = (2.0, -1.5, 0.0)  # roll, pitch, yaw of the IMU on the frame


def airframe(tmp_path, scale=(1.0, 1.0, 1.0), tilt=(0.0, 0.0, 0.0)):
    """The default quad with these IMU errors; no random turn-on biases, so what the
    calibration must find is exactly what is configured (the noise stays)."""
    text = (REPO / "airframes" / "paper-quad.toml").read_text()
    lines = []
    for line in text.splitlines():
        if line.startswith(("gyro.bias =", "accel.bias =")):
            key, unit = line.split(" =")[0], "rad/s" if line.startswith("gyro") else "m/s^2"
            line = f'{key} = {{ value = 0.0, unit = "{unit}", source = "test: no random turn-on bias" }}'
        if line.startswith("imu_rate ="):
            lines += [
                f'gyro_offset = {{ value = {list(GYRO_OFFSET)}, unit = "rad/s", source = "test" }}',
                f'accel_offset = {{ value = {list(ACCEL_OFFSET)}, unit = "m/s^2", source = "test" }}',
                f'accel_scale = {{ value = {list(scale)}, unit = "1", source = "test" }}',
                f'imu_misalignment = {{ value = {list(tilt)}, unit = "deg", source = "test" }}',
            ]
        lines.append(line)
    path = tmp_path / "imu-errors.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def hand(port, *words):
    """One line to the plant's control port (what `sitl ctl` sends); it must say ok."""
    assert plant_ctl(port, " ".join(words)) == "ok"


def params(m, *names):
    out = []
    for n in names:
        p = None
        for _ in range(3):
            # What queued up while another client talked is dropped first.
            while m.recv_match(blocking=False) is not None:
                pass
            p = read_param(m, n)
            if p is not None:
                break
        assert p is not None, n
        out.append(p.param_value)
    return out


def wait_text(m, needle, timeout=5.0):
    return wait_for(m, "STATUSTEXT", lambda t: needle in t.text, timeout)


def file_bytes(path):
    """The parameter file's bytes (None before its first write)."""
    return path.read_bytes() if path.exists() else None


def wait_booted(m):
    """The boot gyro calibration (INS_GYR_CAL 1) has run: the offsets are the plant's."""
    deadline = time.time() + 15
    while time.time() < deadline:
        g = params(m, "INS_GYROFFS_X", "INS_GYROFFS_Y", "INS_GYROFFS_Z")
        if all(v != 0 for v in g):
            return g
        time.sleep(0.3)
    raise AssertionError("no gyro calibration at boot")


def MavProxy(tmp_path):  # noqa: N802  (it stands for the class it builds)
    """MAVProxy on `sitl up`'s GCS port, once it has the parameters."""
    return kestrel.MavProxy(tmp_path, f"udpin:127.0.0.1:{GCS_PORT}", "calibration,param,misc",
                            "Received ")


@pytest.mark.xdist_group("up-6")
def test_gyro_baro_and_simple_accel_calibrations_cancel_the_plants_offsets(bin_path, tmp_path):
    """pymavlink and MAVProxy: the gyro offsets at boot and by `gyrocal`, the barometer by
    `calpress`, the accelerometer offsets by `accelcalsimple` (an IMU with offsets only: the
    simple calibration assumes level and scale 1); moving or armed, refused with the reason."""
    ctl = plant_control_port(INSTANCE)
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--airframe", str(airframe(tmp_path)),
                "--params", str(tmp_path / "v.parm"))
    mp = None
    try:
        m = up.connect(INSTANCE)
        g = wait_booted(m)
        for got, want in zip(g, GYRO_OFFSET):
            assert abs(got - want) < 0.1 * abs(want), (g, GYRO_OFFSET)
        mp = MavProxy(tmp_path)
        for cmd in ("gyrocal", "calpress", "accelcalsimple"):
            mp.type(cmd)
            mp.wait("PREFLIGHT_CALIBRATION: ACCEPTED", count=1 + ("gyrocal", "calpress", "accelcalsimple").index(cmd))
        mp.wait("Barometer calibration complete")
        offs = params(m, "INS_ACCOFFS_X", "INS_ACCOFFS_Y", "INS_ACCOFFS_Z")
        scales = params(m, "INS_ACCSCAL_X", "INS_ACCSCAL_Y", "INS_ACCSCAL_Z")
        for got, want in zip(offs, ACCEL_OFFSET):
            assert abs(got - want) < 0.1 * abs(want), (offs, ACCEL_OFFSET)
        assert scales == [1.0, 1.0, 1.0]
        assert abs(params(m, "BARO1_GND_PRESS")[0] - 101325 * (1 - 2.25577e-5 * 30) ** 5.25588) < 30  # home_altitude 30 m
        # The corrected accelerometer reads gravity: the attitude estimate levels (it read the
        # offsets as a 2° tilt before).
        level = wait_for(m, "ATTITUDE", lambda a: max(abs(a.roll), abs(a.pitch)) < math.radians(0.3), 10)
        assert level is not None, "the estimate did not level after the accelerometer calibration"
        # Moving: a hand turning the frame; refused with ArduPilot's text.
        hand(ctl, "hand", "spin", "0", "0", "30")
        time.sleep(1.5)
        ack = command(m, CAL, 1)
        assert ack.result == mav.MAV_RESULT_FAILED, ack
        assert wait_text(m, "did not converge") is not None
        # The 6-position one is taken while the hand still moves (it waits in each
        # position, as AP_AccelCal); cancelled here.
        assert command(m, CAL, 0, 0, 0, 0, 1).result == mav.MAV_RESULT_ACCEPTED
        assert command(m, CAL, 0, 0, 0, 0, 0).result == mav.MAV_RESULT_ACCEPTED
        assert wait_text(m, "Calibration cancelled") is not None
        hand(ctl, "hand", "off")
        # Armed: refused, the vehicle told to disarm first.
        time.sleep(2.0)
        arm_guided(m)
        ack = command(m, CAL, 0, 0, 0, 0, 4)
        assert ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED, ack
        assert wait_text(m, "Disarm to allow calibration") is not None
        assert params(m, "INS_ACCOFFS_X") == offs[:1], "a refused calibration changed nothing"
    finally:
        if mp:
            mp.close()
        code, out, err = up.stop()
    assert code == 0, err


def six_positions(m, ctl):
    """Answer the vehicle's ACCELCAL_VEHICLE_POS requests as QGroundControl does, the frame held
    in each position first."""
    for pos, word in enumerate(HANDS, start=1):
        ask = wait_for(m, "COMMAND_LONG", lambda c: c.command == POS and int(c.param1) == pos, 10)
        assert ask is not None, f"position {pos} not asked for"
        hand(ctl, "hand", word)
        time.sleep(0.3)
        ack = command(m, POS, pos)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, (pos, ack)
    done = wait_for(m, "COMMAND_LONG", lambda c: c.command == POS and int(c.param1) in (POS_SUCCESS, POS_FAILED), 10)
    assert done is not None and int(done.param1) == POS_SUCCESS, done


@pytest.mark.xdist_group("up-6")
def test_six_position_and_level_calibrations_cancel_offsets_scales_and_tilt_and_it_still_flies(bin_path, tmp_path):
    """The 6-position calibration through the ACCELCAL_VEHICLE_POS exchange (pymavlink, then
    MAVProxy's `accelcal` with its COMMAND_ACK answers), after a cancelled one that changed
    nothing; `ahrstrim` finds the mounting tilt; then a 10° step meets the controller bounds."""
    ctl = plant_control_port(INSTANCE)
    parm = tmp_path / "v.parm"
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--airframe",
                str(airframe(tmp_path, ACCEL_SCALE, TILT_DEG)), "--params", str(parm))
    mp = None
    try:
        m = up.connect(INSTANCE)
        wait_booted(m)
        time.sleep(1.0)
        before_file = file_bytes(parm)
        names = ["INS_ACCOFFS_X", "INS_ACCOFFS_Y", "INS_ACCOFFS_Z", "INS_ACCSCAL_X", "INS_ACCSCAL_Y",
                 "INS_ACCSCAL_Z", "AHRS_TRIM_X", "AHRS_TRIM_Y"]
        before = params(m, *names)
        # Started, one position done, then cancelled (QGC's cancel: the command all zeros).
        assert command(m, CAL, 0, 0, 0, 0, 1).result == mav.MAV_RESULT_ACCEPTED
        assert wait_text(m, "Place vehicle level and press any key.") is not None
        assert command(m, POS, 1).result == mav.MAV_RESULT_ACCEPTED
        assert wait_for(m, "COMMAND_LONG", lambda c: c.command == POS and int(c.param1) == 2, 5)
        assert command(m, POS, 5).result == mav.MAV_RESULT_FAILED, "only the position asked for"
        assert command(m, CAL).result == mav.MAV_RESULT_ACCEPTED
        assert wait_text(m, "Calibration cancelled") is not None
        assert params(m, *names) == before and file_bytes(parm) == before_file
        # The whole calibration.
        assert command(m, CAL, 0, 0, 0, 0, 1).result == mav.MAV_RESULT_ACCEPTED
        six_positions(m, ctl)
        assert wait_text(m, "Calibration successful") is not None
        got = params(m, *names)
        for k in range(3):
            assert abs(got[k] - ACCEL_OFFSET[k]) < 0.1 * abs(ACCEL_OFFSET[k]), got
            assert abs(got[3 + k] - 1 / ACCEL_SCALE[k]) < 0.005, got
        for k in range(2):
            assert abs(math.degrees(got[6 + k]) - TILT_DEG[k]) < 0.2, got
        assert file_bytes(parm) != before_file, "the result is in the parameter file"
        # MAVProxy: `accelcal` (answered by COMMAND_ACK on each Enter), then `ahrstrim` on a
        # trim set back to 0.
        hand(ctl, "hand", "level")
        mp = MavProxy(tmp_path)
        mp.type("accelcal")
        for pos, word in enumerate(HANDS, start=1):
            mp.wait("Place vehicle", count=pos)
            hand(ctl, "hand", word)
            time.sleep(0.3)
            mp.type("")
        mp.wait("Calibration successful", 15)
        again = params(m, *names)
        for k in range(6):
            assert abs(again[k] - got[k]) < 0.05, (again, got)
        hand(ctl, "hand", "level")
        mp.type("param set AHRS_TRIM_X 0")
        mp.type("param set AHRS_TRIM_Y 0")
        time.sleep(1.5)
        mp.type("ahrstrim")
        mp.wait("Trim OK", count=2)  # the first came with accelcal's result
        trim = params(m, "AHRS_TRIM_X", "AHRS_TRIM_Y")
        for k in range(2):
            assert abs(math.degrees(trim[k]) - TILT_DEG[k]) < 0.2, trim
        mp.close()
        mp = None
        # Let go, let the estimate settle on the ground, fly a 10° roll and pitch step.
        hand(ctl, "hand", "off")
        time.sleep(4.0)
        stream_fast(m)
        pilot = Pilot(m)
        arm_guided(m)
        pilot.fly(3.0, thrust=0.8)
        pilot.fly(1.0)
        for axis, kw in ((1, {"roll": STEP_DEG}), (2, {"pitch": STEP_DEG})):
            since = pilot.attitude[-1][0]
            pilot.fly(1.5, **kw)
            pilot.fly(1.5)
            check_step(pilot, axis, since, "after calibration: ")
    finally:
        if mp:
            mp.close()
        code, out, err = up.stop()
    assert code == 0, err


def test_a_six_position_calibration_the_gcs_walks_away_from_times_out_and_changes_nothing(bin_path, tmp_path):
    """No answer to a position for the timeout (the GCS gone): "Calibration FAILED", the
    ACCELCAL_VEHICLE_POS FAILED result, the old parameters and file (vehicle time at --speed 20);
    a reboot midway leaves them too."""
    v = Vehicle(bin_path, tmp_path, speed="20")
    try:
        m = v.gcs()
        wait_booted(m)
        time.sleep(0.5)
        before_file = file_bytes(v.params)
        before = params(m, "INS_ACCOFFS_X", "INS_ACCSCAL_X", "AHRS_TRIM_X")
        assert command(m, CAL, 0, 0, 0, 0, 1).result == mav.MAV_RESULT_ACCEPTED
        # Keep the GCS failsafe quiet while not answering the calibration.
        deadline = time.time() + 10
        failed = None
        while failed is None and time.time() < deadline:
            m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            failed = wait_for(m, "COMMAND_LONG", lambda c: c.command == POS and int(c.param1) == POS_FAILED, 0.2)
        assert failed is not None, "no FAILED result"
        assert wait_text(m, "Calibration FAILED") is not None
        assert params(m, "INS_ACCOFFS_X", "INS_ACCSCAL_X", "AHRS_TRIM_X") == before
        assert file_bytes(v.params) == before_file
        # Started again, the level position answered, then the autopilot rebooted: it comes
        # back asking for no position, with the old parameters and file.
        assert command(m, CAL, 0, 0, 0, 0, 1).result == mav.MAV_RESULT_ACCEPTED
        assert wait_for(m, "COMMAND_LONG", lambda c: c.command == POS and int(c.param1) == 1, 3)
        assert command(m, POS, 1).result == mav.MAV_RESULT_ACCEPTED
        boot_ms_before = wait_for(m, "SYSTEM_TIME", lambda t: True, 3).time_boot_ms
        m.reboot_autopilot()
        reboot = mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
        ack = wait_for(m, "COMMAND_ACK", lambda a: a.command == reboot)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
        # A udpin link: the new process learns this GCS again from its heartbeats; it is the
        # new one when its boot time goes back (MAV_STATE_BOOT is too brief to rely on here).
        rebooted = False
        deadline = time.time() + 15
        while not rebooted and time.time() < deadline:
            m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            t = wait_for(m, "SYSTEM_TIME", lambda t: True, 0.3)
            rebooted = t is not None and t.time_boot_ms < boot_ms_before
        assert rebooted, "the autopilot did not come back"
        wait_booted(m)
        assert wait_for(m, "COMMAND_LONG", lambda c: c.command == POS, 3) is None, "still calibrating"
        assert params(m, "INS_ACCOFFS_X", "INS_ACCSCAL_X", "AHRS_TRIM_X") == before
        assert file_bytes(v.params) == before_file
    finally:
        v.close()

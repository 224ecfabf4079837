"""The compass calibration as a user does it on `sitl up`: an airframe whose magnetometer has
hard- and soft-iron errors (ArduPilot SITL's SIM_MAG1_OFS/DIA/ODI model), MAVProxy's `magcal
start`, the frame turned through every orientation by the plant's control port (`sitl ctl hand
spin`), MAG_CAL_PROGRESS and MAG_CAL_REPORT on the vehicle's streams, the result saved to
COMPASS_OFS/DIA/ODI. Then the heading is right and a 10° step still meets the controller bounds.
Bad input: started while armed, cancelled, the vehicle not turned."""

import math
import pathlib
import random
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from conftest import REPO
import kestrel
from kestrel import (SitlUp, arm_guided, command, plant_control_port, plant_ctl, read_param,
                     up_ports, wait_for)
from test_flight import STEP_DEG, Pilot, check_step, stream_fast

# Instance 2 shares its ports with test_loop_stats.py and test_mavsdk.py: one xdist group.
INSTANCE = 2
# The plant's errors: hard iron (mGauss) about the size of the field (273 mGauss here), a mild
# soft iron.
OFFSETS = (150.0, -220.0, 120.0)
DIAGONALS = (1.05, 0.95, 1.02)
OFFDIAGONALS = (0.03, -0.02, 0.04)

START = mavutil.mavlink.MAV_CMD_DO_START_MAG_CAL
ACCEPT = mavutil.mavlink.MAV_CMD_DO_ACCEPT_MAG_CAL
CANCEL = mavutil.mavlink.MAV_CMD_DO_CANCEL_MAG_CAL
COMPASS_PARAMS = [f"COMPASS_{k}_{a}" for k in ("OFS", "DIA", "ODI") for a in "XYZ"]


def compass_ctl(instance, line):
    return plant_ctl(plant_control_port(instance), line)


def plant_state(instance):
    return kestrel.plant_state(plant_control_port(instance))


def distorted_airframe(tmp_path):
    """The default airframe with the magnetometer errors added to its sensor section."""
    text = (REPO / "airframes" / "paper-quad.toml").read_text()
    anchor = next(line for line in text.splitlines() if line.startswith("mag_rate ="))
    vec = lambda v: "[" + ", ".join(str(x) for x in v) + "]"  # noqa: E731
    errors = "\n".join([
        f'mag_offsets = {{ value = {vec(OFFSETS)}, unit = "mGauss", source = "test: hard iron" }}',
        f'mag_diagonals = {{ value = {vec(DIAGONALS)}, unit = "1", source = "test: soft iron" }}',
        f'mag_offdiagonals = {{ value = {vec(OFFDIAGONALS)}, unit = "1", source = "test: soft iron" }}',
    ])
    path = tmp_path / "distorted.toml"
    path.write_text(text.replace(anchor, anchor + "\n" + errors, 1))
    return path


def heading_error(m, instance):
    """Reported heading (ATTITUDE yaw) minus the plant's true one, degrees."""
    att = wait_for(m, "ATTITUDE", timeout=3.0)
    true_yaw = plant_state(instance)["attitude_deg"][2]
    return (math.degrees(att.yaw) - true_yaw + 180.0) % 360.0 - 180.0


def settle(m, seconds, instance):
    """Wait `seconds` of vehicle time, reading the vehicle's messages meanwhile."""
    end = plant_state(instance)["time_s"] + seconds
    while plant_state(instance)["time_s"] < end:
        m.recv_match(blocking=True, timeout=0.1)


def tumble(m, instance, timeout_s):
    """Turn the frame in the hand through changing axes (1.5 s of vehicle time each, 90 °/s)
    until MAG_CAL_REPORT arrives; returns it and the MAG_CAL_PROGRESS seen."""
    progress, texts = [], []
    rng = random.Random(17)
    k = 0
    start = plant_state(instance)["time_s"]
    next_change = start
    beat = 0.0
    while True:
        now = plant_state(instance)["time_s"]
        last = [(p.completion_pct, p.cal_status) for p in progress[-3:]]
        assert now - start < timeout_s, f"no MAG_CAL_REPORT in {timeout_s} s: {last} {texts[-3:]}"
        if time.time() - beat > 0.5:
            # MAVProxy beats once a wall second, which a loaded machine can stretch past the
            # GCS-lost timeout in vehicle time: this GCS beats too.
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            beat = time.time()
        if now >= next_change:
            # A new axis, uniform on the sphere (seeded), at 90 °/s for 1.5 s: the last few of
            # the 300 samples need orientations a quasi-periodic schedule can take minutes to
            # reach, as a person tumbling a frame turns it every way.
            axis = [rng.gauss(0.0, 1.0) for _ in range(3)]
            norm = math.sqrt(sum(a * a for a in axis)) or 1.0
            p, q, r = (90.0 * a / norm for a in axis)
            compass_ctl(instance, f"hand spin {p:.1f} {q:.1f} {r:.1f}")
            k += 1
            next_change = now + 1.5
        msg = m.recv_match(type=["MAG_CAL_PROGRESS", "MAG_CAL_REPORT", "STATUSTEXT"], blocking=True, timeout=0.1)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
            continue
        if msg.get_type() == "MAG_CAL_REPORT":
            return msg, progress
        progress.append(msg)


def mavproxy(tmp_path, instance):
    """MAVProxy on the vehicle's GCS port with its calibration module (`magcal`)."""
    out = open(tmp_path / "mavproxy.out", "w")
    mp = subprocess.Popen(
        [sys.executable, str(pathlib.Path(sys.executable).parent / "mavproxy.py"),
         "--master", f"udpin:127.0.0.1:{up_ports(instance)[1]}",
         "--state-basedir", str(tmp_path / "mavproxy"), "--default-modules", "calibration"],
        stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 20
    while "Received " not in (tmp_path / "mavproxy.out").read_text() and time.time() < deadline:
        time.sleep(0.1)
    return mp, out


def params_file(path):
    values = {}
    for line in path.read_text().splitlines():
        parts = line.replace(",", " ").split()
        if len(parts) >= 2 and parts[0].startswith("COMPASS_"):
            values[parts[0]] = float(parts[1])
    return values


@pytest.mark.xdist_group("up-2")
def test_magcal_recovers_the_plants_offsets_and_the_heading_and_steps_are_right(bin_path, tmp_path):
    airframe = distorted_airframe(tmp_path)
    params = tmp_path / "vehicle.parm"
    # MAVProxy beats once a wall second; at --speed 6 that is 6 s of vehicle time, so the
    # GCS-lost cancel of a calibration waits 10 s here rather than the default 5.
    params.write_text("FS_GCS_TIMEOUT 10\n")
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--airframe", str(airframe),
                "--params", str(params), "--speed", "6")
    mp = out = None
    try:
        m = up.connect(INSTANCE)
        settle(m, 5.0, INSTANCE)
        # Uncalibrated, the hard iron turns the heading by tens of degrees.
        before = heading_error(m, INSTANCE)
        assert abs(before) > 10.0, f"heading error {before:.1f}° without a calibration"
        # Progress and reports at 10 Hz (ArduCopter's EXTRA3 carries them).
        for msgid in (mavutil.mavlink.MAVLINK_MSG_ID_MAG_CAL_PROGRESS,
                      mavutil.mavlink.MAVLINK_MSG_ID_MAG_CAL_REPORT):
            assert command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 100_000).result == 0
        mp, out = mavproxy(tmp_path, INSTANCE)
        mp.stdin.write("magcal start\n")
        mp.stdin.flush()
        # The last samples need orientations far from all others: how soon the tumble finds them
        # depends on when a loaded machine lets it change axis, so give it room.
        report, progress = tumble(m, INSTANCE, timeout_s=300.0)
        # Stopped and let go: the frame drops on its legs (the IMU feels it turn level).
        compass_ctl(INSTANCE, "hand spin 0 0 0")
        compass_ctl(INSTANCE, "hand off")
        pct = [p.completion_pct for p in progress]
        print(f"progress {pct[:3]}…{pct[-3:]}, report {report}")
        assert pct and pct == sorted(pct) and 90 <= pct[-1] < 100, pct
        sections = sum(bin(b).count("1") for b in progress[-1].completion_mask)
        assert sections > 40, progress[-1].completion_mask
        assert report.cal_status == mavutil.mavlink.MAG_CAL_SUCCESS, report
        assert report.autosaved == 1, report
        assert 0 < report.fitness < 16.0, report
        for got, want in zip((report.ofs_x, report.ofs_y, report.ofs_z), OFFSETS):
            assert abs(got - want) < 0.05 * abs(want), (got, want)
        # MAVProxy saw it and accepted it, as it does on every report.
        deadline = time.time() + 10
        while "Calibration of compass 0 SUCCESS" not in (tmp_path / "mavproxy.out").read_text():
            assert time.time() < deadline, (tmp_path / "mavproxy.out").read_text()[-2000:]
            time.sleep(0.2)
        saved = {n: read_param(m, n).param_value for n in COMPASS_PARAMS}
        for axis, want in zip("XYZ", OFFSETS):
            assert abs(saved[f"COMPASS_OFS_{axis}"] - want) < 0.05 * abs(want), saved
        # The soft iron up to the radius's scale: the diagonals' ratios are the plant's.
        scale = saved["COMPASS_DIA_X"] / DIAGONALS[0]
        for axis, want in zip("YZ", DIAGONALS[1:]):
            assert abs(saved[f"COMPASS_DIA_{axis}"] / scale - want) < 0.02, saved
        # Applied at once: the saved calibration realigned the navigation filter's heading on
        # the corrected field; once the frame rests, the heading is right and stays so.
        settle(m, 2.0, INSTANCE)
        errors = []
        for _ in range(5):
            settle(m, 1.0, INSTANCE)
            errors.append(heading_error(m, INSTANCE))
        print(f"heading error before {before:.1f}°, after {[round(e, 1) for e in errors]}; {saved}")
        assert all(abs(e) < 3.0 for e in errors), f"heading errors {errors} after the calibration"
    finally:
        if mp:
            mp.kill()
            mp.wait(timeout=10)
            out.close()
        code, _, err = up.stop()
    assert code == 0, err
    # Saved in the parameter file: the next boot flies with it.
    on_disk = params_file(params)
    for axis, want in zip("XYZ", OFFSETS):
        assert abs(on_disk[f"COMPASS_OFS_{axis}"] - want) < 0.05 * abs(want), on_disk

    # A new boot facing 120°, from the saved file: the heading is right from the start and a
    # 10° step meets the controller bounds.
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--airframe", str(airframe),
                "--params", str(params), "--home", "-35.363261,149.165230,584,120")
    try:
        m = up.connect(INSTANCE)
        time.sleep(3.0)
        err_deg = heading_error(m, INSTANCE)
        print(f"heading error at boot facing 120°: {err_deg:.2f}°")
        assert abs(err_deg) < 3.0, f"heading error {err_deg:.1f}° at boot facing 120°"
        stream_fast(m)
        pilot = Pilot(m)
        arm_guided(m)
        pilot.fly(3.0, thrust=0.8)
        pilot.fly(1.0)
        since = pilot.attitude[-1][0]
        pilot.fly(1.5, roll=STEP_DEG)
        pilot.fly(1.5)
        check_step(pilot, 1, since, "calibrated ")
    finally:
        code, _, err = up.stop()
    assert code == 0, err


@pytest.mark.xdist_group("up-2")
def test_magcal_refused_armed_cancelled_or_not_turned_keeps_the_old_parameters(bin_path, tmp_path):
    airframe = distorted_airframe(tmp_path)
    params = tmp_path / "vehicle.parm"
    # A calibration saved before: what a cancelled or failed one must leave in place.
    old = {"COMPASS_OFS_X": 11.0, "COMPASS_OFS_Y": -22.0, "COMPASS_OFS_Z": 33.0}
    params.write_text("".join(f"{n} {v}\n" for n, v in old.items()))
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--airframe", str(airframe),
                "--params", str(params), "--speed", "10")
    try:
        m = up.connect(INSTANCE)
        settle(m, 3.0, INSTANCE)
        file_before = params.read_text()
        # Armed: refused with ArduPilot's reason.
        arm_guided(m)
        ack = command(m, START, 0, 0, 1)
        assert ack.result == mavutil.mavlink.MAV_RESULT_FAILED, ack
        said = wait_for(m, "STATUSTEXT", lambda t: "compass calibration" in t.text)
        assert said is not None and said.text == "Disarm to allow compass calibration", said
        assert command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == 0
        # Started, turned for a while, cancelled: nothing saved, arming refused meanwhile.
        assert command(m, START, 0, 0, 1).result == 0
        arm = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert arm.result == mavutil.mavlink.MAV_RESULT_FAILED
        assert wait_for(m, "STATUSTEXT", lambda t: t.text == "PreArm: Compass calibration running")
        compass_ctl(INSTANCE, "hand spin 90 40 0")
        got = wait_for(m, "MAG_CAL_PROGRESS", lambda p: p.completion_pct >= 3, timeout=10.0)
        assert got is not None and got.cal_status == mavutil.mavlink.MAG_CAL_RUNNING_STEP_ONE, got
        assert command(m, CANCEL, 0).result == 0
        compass_ctl(INSTANCE, "hand off")
        settle(m, 2.0, INSTANCE)
        assert wait_for(m, "MAG_CAL_PROGRESS", timeout=1.0) is None, "still running after cancel"
        assert wait_for(m, "MAG_CAL_REPORT", timeout=1.0) is None
        # Started and not turned: after the stall time it fails, nothing saved.
        assert command(m, START, 0, 0, 1).result == 0
        # The stall is 30 s of vehicle time: waited for on the plant's clock, which a loaded
        # machine runs slower than --speed says.
        end = plant_state(INSTANCE)["time_s"] + 40.0
        report = None
        while report is None and plant_state(INSTANCE)["time_s"] < end:
            report = wait_for(m, "MAG_CAL_REPORT", timeout=0.5)
        assert report is not None and report.cal_status == mavutil.mavlink.MAG_CAL_FAILED, report
        assert report.autosaved == 0
        text = wait_for(m, "STATUSTEXT", lambda t: t.text.startswith("Mag(0) bad fit:"))
        assert text is not None and "vehicle not turned" in text.text, text
        # An accept of a failed calibration is FAILED and stops it; nothing was written.
        assert command(m, ACCEPT, 0).result == mavutil.mavlink.MAV_RESULT_FAILED
        # Started, turned, and the autopilot rebooted midway: it comes back with no calibration
        # running and the old parameters; the file untouched.
        assert command(m, START, 0, 0, 1).result == 0
        compass_ctl(INSTANCE, "hand spin 90 40 0")
        assert wait_for(m, "MAG_CAL_PROGRESS", lambda p: p.completion_pct >= 3, timeout=10.0)
        m.reboot_autopilot()
        reboot = mavutil.mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
        ack = wait_for(m, "COMMAND_ACK", lambda a: a.command == reboot)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED, ack
        booting = mavutil.mavlink.MAV_STATE_BOOT
        assert wait_for(m, "HEARTBEAT", lambda h: h.system_status == booting, 10)
        assert wait_for(m, "HEARTBEAT", lambda h: h.system_status != booting, 10)
        settle(m, 2.0, INSTANCE)
        assert wait_for(m, "MAG_CAL_PROGRESS", timeout=1.0) is None, "a calibration after reboot"
        for n, v in old.items():
            assert read_param(m, n).param_value == pytest.approx(v), n
        assert params.read_text() == file_before
    finally:
        code, _, err = up.stop()
    assert code == 0, err

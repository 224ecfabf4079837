"""Hardware-level SITL (`sitl up --hw-sim`): the autopilot flies the Linux board backend (the
MPU6050, MS5611, HMC5883L, PCA9685, INA226, SBUS and u-blox drivers, the board file's
orientation and channel map) over register models of those chips, fed by the plant, the
receiver's and the GPS's bytes through pseudo-terminals opened with the flight's UART. It must
fly the 10° roll step within the same bounds as the physics link (test_flight.py), refuse to arm
with a wrong IMU orientation, and on a machine without the board's I2C bus, refuse to start."""

import shutil
import subprocess

import pytest
from pymavlink import mavutil

from conftest import REPO
from kestrel import SitlUp, command, wait_for
from test_lockstep_determinism import fly
from test_flight import arm_climb_hover_steps_and_land

BOARD = REPO / "boards" / "gy86-pca9685.toml"


@pytest.mark.xdist_group("up-5")
def test_hw_sim_arms_climbs_flies_the_steps_and_lands(bin_path):
    # The physics-link flight of test_flight.py on the board backend: arming, the climb, rise
    # and overshoot of both steps, LAND and disarm, with the hover band and the settling time
    # left to the test below, so that a failure there is told apart from one in these.
    arm_climb_hover_steps_and_land(bin_path, 5, "--hw-sim", str(BOARD), label="hw-sim ",
                                   hover_band_m=None, settle=False)


@pytest.mark.xdist_group("up-5")
def test_hw_sim_meets_every_physics_link_bound(bin_path):
    arm_climb_hover_steps_and_land(bin_path, 5, "--hw-sim", str(BOARD), label="hw-sim ")


@pytest.mark.xdist_group("up-6")
def test_a_board_file_with_the_imu_orientation_left_out_refuses_to_arm(bin_path, tmp_path):
    # The GY-86 is mounted upside down relative to its chip axes (ROLL_180): without that line
    # the accelerometer says the vehicle is on its back, and the pre-arm checks must say so.
    text = BOARD.read_text()
    imu = text.index("[imu]")
    line = text.index('orientation = "ROLL_180"', imu)
    wrong = tmp_path / "gy86-pca9685.toml"
    wrong.write_text(text[:line] + text[text.index("\n", line) + 1:])
    up = SitlUp(bin_path, "--instance", "6", "--hw-sim", str(wrong))
    try:
        m = up.connect(6)
        wait_for(m, "ATTITUDE", timeout=5.0)
        m.set_mode("GUIDED_NOGPS")
        assert wait_for(m, "COMMAND_ACK", lambda a: a.command == 176).result == 0
        ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result != 0, "armed on a board file that reads gravity upside down"
        text = wait_for(m, "STATUSTEXT", lambda t: t.text.startswith("PreArm"), timeout=3.0)
        assert text is not None and "leaning" in text.text, text
        hb = wait_for(m, "HEARTBEAT", timeout=3.0)
        assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        code, out, err = up.stop()
    assert code == 0, err


def test_the_board_without_its_i2c_bus_exits_with_the_device_and_the_board_files_line(bin_path, tmp_path):
    if shutil.os.path.exists("/dev/i2c-1"):
        pytest.skip("this machine has /dev/i2c-1")
    run = subprocess.run([str(bin_path("autopilot")), "--board", "boards/gy86-pca9685.toml",
                          "--log-dir", str(tmp_path / "logs")],
                         cwd=REPO, capture_output=True, text=True, timeout=20)
    assert run.returncode != 0
    lines = [l for l in run.stderr.splitlines() if l.startswith("autopilot:")]
    assert lines == ["autopilot: boards/gy86-pca9685.toml:7: I2C bus /dev/i2c-1 (imu): cannot open: "
                     "No such file or directory (os error 2)"], run.stderr


def test_hw_sim_flies_the_same_trajectory_twice_and_at_speed_1_as_at_max(bin_path, tmp_path):
    # The SBUS and UBX bytes go through pseudo-terminals, and hw-sim steps the board only once
    # the slave's input queue holds each step's bytes, so which step sees each SBUS frame and
    # GPS epoch does not depend on the host's load: bit-identical, twice at max speed and
    # against real time.
    hw = ("--board", str(BOARD), "--hw-sim")
    fast = fly(bin_path, tmp_path, "max", "max", 5.0, hw)
    again = fly(bin_path, tmp_path, "again", "max", 5.0, hw)
    live = fly(bin_path, tmp_path, "live", "1", 5.0, hw)
    assert len(fast) > 30
    assert again == fast
    assert live == fast
    assert len({r[1:] for r in fast}) > 10, "noise makes the records differ from each other"

"""The gcs-bridge in front of the real Kestrel vehicle (sitl serve + autopilot): a pymavlink
ground station behind the bridge sees the vehicle, downloads every parameter, changes mode,
arms, and its ACKs come back through the bridge."""

import subprocess
import time

import pytest
from pymavlink import mavutil

from conftest import free_udp_port


@pytest.fixture
def vehicle_behind_bridge(bin_path, tmp_path):
    physics, vehicle_side, gcs_side = free_udp_port(), free_udp_port(), free_udp_port()
    procs = [
        subprocess.Popen([str(bin_path("sitl")), "serve", "--port", str(physics), "--speed", "1"],
                         stderr=subprocess.DEVNULL),
        subprocess.Popen([str(bin_path("gcs-bridge")), "--endpoint", f"udpin:127.0.0.1:{vehicle_side}",
                          "--endpoint", f"udpin:127.0.0.1:{gcs_side}"], stderr=subprocess.DEVNULL),
        subprocess.Popen([str(bin_path("autopilot")), "--sim", f"127.0.0.1:{physics}",
                          "--link", f"udpout:127.0.0.1:{vehicle_side}", "--log-dir", str(tmp_path / "logs")],
                         stderr=subprocess.DEVNULL),
    ]
    yield gcs_side
    for p in reversed(procs):
        p.terminate()
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()


def test_station_behind_the_bridge_flies_the_kestrel_vehicle(vehicle_behind_bridge):
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle_behind_bridge}", source_system=255)
    # A UDP-server endpoint learns a station from its first frame: say hello until the vehicle answers.
    deadline = time.monotonic() + 10
    hb = None
    while hb is None and time.monotonic() < deadline:
        gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
    assert hb is not None, "no vehicle heartbeat through the bridge"
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    gcs.target_system, gcs.target_component = 1, 1

    # Full parameter download through the bridge: every index once.
    gcs.mav.param_request_list_send(1, 1)
    seen, count = set(), None
    deadline = time.monotonic() + 10
    while (count is None or len(seen) < count) and time.monotonic() < deadline:
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
        if m is not None:
            count = m.param_count
            seen.add(m.param_index)
    assert count is not None and seen == set(range(count)), f"{len(seen)} of {count}"

    def command(cmd, *params):
        gcs.mav.command_long_send(1, 1, cmd, 0, *params, *([0] * (7 - len(params))))
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
            if ack is not None and ack.command == cmd:
                return ack.result
        return None

    # GUIDED_NOGPS is ArduCopter mode 20.
    assert command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 20) == 0
    assert command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    deadline = time.monotonic() + 5
    armed = False
    while not armed and time.monotonic() < deadline:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        armed = hb is not None and bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert armed, "the heartbeat through the bridge shows the vehicle armed"
    assert hb.custom_mode == 20
    assert command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0
    gcs.close()

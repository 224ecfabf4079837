"""MAVSDK (mavsdk_server, through its Python gRPC wrapper) flies Kestrel as it flies ArduCopter:
it connects on `sitl up`'s API port, reads telemetry, arms, takes off to the height it set,
lands and sees the vehicle disarm on the ground."""

import asyncio

import pytest
from kestrel import SitlUp

from mavsdk_grpc import System

INSTANCE = 2


async def takeoff_and_land():
    drone = System()
    await drone.connect(system_address=f"udpin://0.0.0.0:{14540 + INSTANCE}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    async for mode in drone.telemetry.flight_mode():
        assert str(mode) == "STABILIZED", mode  # ArduCopter STABILIZE, as Kestrel boots
        break
    # As MAVSDK's own examples: a take-off needs a position, so wait for the GPS fix (SYS_STATUS
    # GPS healthy) and home before arming.
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            break
    await drone.action.set_takeoff_altitude(2.0)
    await drone.action.arm()
    await drone.action.takeoff()
    async for p in drone.telemetry.position():
        if p.relative_altitude_m > 1.8:
            break
    async for a in drone.telemetry.attitude_euler():
        assert abs(a.roll_deg) < 3 and abs(a.pitch_deg) < 3, a
        break
    await drone.action.land()
    async for armed in drone.telemetry.armed():
        if not armed:
            break
    async for p in drone.telemetry.position():
        return p.relative_altitude_m


@pytest.mark.xdist_group("up-2")
def test_mavsdk_takes_off_and_lands(bin_path):
    up = SitlUp(bin_path, "--instance", str(INSTANCE))
    try:
        landed_at = asyncio.run(asyncio.wait_for(takeoff_and_land(), 60))
    finally:
        code, _, err = up.stop()
    # relative_altitude is the estimate (barometer, GPS) above home, not the plant's truth: on
    # the ground it reads within the barometer's noise and drift of 0.
    assert abs(landed_at) < 0.3, f"disarmed {landed_at:.2f} m up"
    assert code == 0, err

"""The ground, landing and take-off as an ArduCopter user sees them:
the exact sequences seen to fail, on `sitl serve` + `autopilot` with free ports at --speed 5.
Heights are the vehicle's own (GLOBAL_POSITION_INT relative_alt: above home, on the estimate);
times are vehicle time (time_boot_ms)."""

import time

from pymavlink import mavutil

from kestrel import Vehicle, command, wait_for, wait_position_ok

SPEED = "5"
ARM = mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mavutil.mavlink.MAV_CMD_NAV_TAKEOFF


def set_mode(m, name):
    m.set_mode(name)
    ack = wait_for(m, "COMMAND_ACK", lambda a: a.command == 176)
    assert ack is not None and ack.result == 0, (name, ack)


def armed(hb):
    return bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def heartbeat(m):
    return wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1)


def positions(m, seconds):
    """(time_boot_ms, relative_alt m) of GLOBAL_POSITION_INT over `seconds` of vehicle time."""
    first = wait_for(m, "GLOBAL_POSITION_INT")
    out = [(first.time_boot_ms, first.relative_alt / 1e3)]
    while out[-1][0] - out[0][0] < seconds * 1e3:
        p = wait_for(m, "GLOBAL_POSITION_INT", timeout=3)
        assert p is not None, "GLOBAL_POSITION_INT stopped"
        out.append((p.time_boot_ms, p.relative_alt / 1e3))
    return out


def start(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path, speed=SPEED)
    m = v.gcs()
    # 10 Hz positions on vehicle time, for the climb figures.
    m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_POSITION, 10, 1)
    return v, m


def test_mode_history_before_arming_does_not_change_a_guided_takeoff_and_land_disarms(bin_path, tmp_path):
    v, m = start(bin_path, tmp_path)
    try:
        # The sequence seen: GUIDED_NOGPS → STABILIZE → GUIDED → arm → NAV_TAKEOFF 3, which
        # stayed on the ground (≤ 0.33 m) in two of three tries.
        set_mode(m, "GUIDED_NOGPS")
        set_mode(m, "STABILIZE")
        wait_position_ok(m)
        set_mode(m, "GUIDED")
        assert command(m, ARM, 1).result == 0
        ack = command(m, TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
        assert ack is not None and ack.result == 0, ack
        track = positions(m, 8.0)
        heights = [h for _, h in track]
        peak = max(heights)
        assert peak > 2.7, f"never left the ground for 3 m: peak {peak:.2f} m"
        assert peak <= 3.3, f"overshot 3 m: peak {peak:.2f} m"
        held = [h for t, h in track if t - track[0][0] > 5000]
        assert all(abs(h - 3.0) <= 0.3 for h in held), held
        # Climb no faster than WPNAV_SPEED_UP (2.5 m/s) + 10 %, over 0.5 s windows.
        rates = [(b[1] - a[1]) / ((b[0] - a[0]) / 1e3) for a, b in zip(track, track[5:])
                 if b[0] - a[0] >= 300]
        assert max(rates) <= 2.75, f"climbed at {max(rates):.2f} m/s"
        # LAND: on the ground and disarmed within 5 s of touchdown (3 m at LAND_SPEED 0.5 m/s).
        set_mode(m, "LAND")
        t0 = wait_for(m, "GLOBAL_POSITION_INT").time_boot_ms
        down_at = None
        while True:
            msg = m.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True, timeout=3)
            assert msg is not None
            if msg.get_type() == "GLOBAL_POSITION_INT":
                now = msg.time_boot_ms
                if down_at is None and msg.relative_alt < 300:
                    down_at = now
                assert now - t0 < 20_000, "LAND did not end disarmed within 20 s"
                if down_at is not None and now - down_at > 5_000 + 1_500:
                    raise AssertionError("still armed 5 s after touchdown")
            elif msg.get_srcSystem() == 1 and not armed(msg):
                assert down_at is not None, "disarmed in the air"
                break
    finally:
        v.close()


def test_disarm_delay_disarms_after_10_s_on_the_ground_at_zero_throttle(bin_path, tmp_path):
    v, m = start(bin_path, tmp_path)
    try:
        set_mode(m, "STABILIZE")
        assert command(m, ARM, 1).result == 0
        t0 = wait_for(m, "GLOBAL_POSITION_INT").time_boot_ms
        while True:
            msg = m.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True, timeout=3)
            assert msg is not None
            if msg.get_type() == "GLOBAL_POSITION_INT":
                assert msg.time_boot_ms - t0 < 13_000, "still armed 13 s after arming on the ground"
                last = msg.time_boot_ms
            elif msg.get_srcSystem() == 1 and not armed(msg):
                break
        # DISARM_DELAY is 10 s: not much earlier either.
        assert last - t0 > 9_000, f"disarmed after only {(last - t0) / 1e3:.1f} s"
    finally:
        v.close()

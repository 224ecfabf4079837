"""With signing on, no unsigned frame changes anything.

`sitl up` with a key stored next to the parameter file and a `?trusted` udpin link (as in the
sweep); a signed GCS hovers the vehicle in GUIDED_NOGPS while a stranger on the same link sends
unsigned frames of every message of the ardupilotmega dialect with extreme values per field
type (seeded, the seed printed), plus the frames seen acting in the sweep. Afterwards mode,
arming, the attitude-target echo, parameters (read back signed), the mission count, the stream
rates, SYSTEM_TIME and the key (a signed frame is still accepted) are what they were.
"""

import collections
import math
import os
import random
import time

import pytest
from conftest import free_udp_port
from kestrel import SitlUp, attitude_target, mavutil, wait_for

INSTANCE = 9
SYSID = 1 + INSTANCE
KEY = bytes(range(1, 33))
SPEED = "4"
GUIDED_NOGPS = 20
LAND = 9

# Extremes per wire type: what a hostile or broken sender puts in a field.
INT_RANGES = {
    "int8_t": (-(1 << 7), (1 << 7) - 1), "uint8_t": (0, (1 << 8) - 1),
    "int16_t": (-(1 << 15), (1 << 15) - 1), "uint16_t": (0, (1 << 16) - 1),
    "int32_t": (-(1 << 31), (1 << 31) - 1), "uint32_t": (0, (1 << 32) - 1),
    "int64_t": (-(1 << 63), (1 << 63) - 1), "uint64_t": (0, (1 << 64) - 1),
    "uint8_t_mavlink_version": (0, 255),
}
FLOATS = [0.0, -1.0, 1.0, math.inf, -math.inf, math.nan, 3.4e38, -3.4e38, 1e-45, 180.0]


def extreme(rng, type_, field):
    """One extreme value of a field's wire type (the target fields aim at the vehicle)."""
    if field in ("target_system", "target"):
        return rng.choice([SYSID, 0, SYSID, 255])
    if field == "target_component":
        return rng.choice([1, 0, 1, 255])
    if type_ == "char":
        return bytes(rng.choice([0x41, 0xFF, 0x00, 0x7F]) for _ in range(rng.randint(0, 16)))
    if type_ in ("float", "double"):
        return rng.choice(FLOATS)
    lo, hi = INT_RANGES[type_]
    return rng.choice([lo, hi, 0, 1, hi // 2, rng.randint(lo, hi)])


def fuzz_message(rng, cls):
    """An instance of message class `cls` with an extreme value in every field."""
    args = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    for name, type_ in zip(cls.fieldnames, cls.fieldtypes):
        base, length = type_.split("[")[0], lengths[name]
        if length and base != "char":
            args.append([extreme(rng, base, name) for _ in range(length)])
        elif length:
            args.append(extreme(rng, "char", name)[:length])
        elif base == "char":
            args.append(rng.choice([b"\x00", b"\xff", b"A"]))
        else:
            args.append(extreme(rng, base, name))
    return cls(*args)


def seen_frames():
    """The unsigned frames seen acting in the sweep, each as the sweep sent it."""
    m = mavutil.mavlink
    now_us = int(time.time() * 1e6)
    return [
        m.MAVLink_set_mode_message(SYSID, 1, LAND),
        m.MAVLink_manual_control_message(SYSID, 0, 0, 0, 0, 0),
        m.MAVLink_rc_channels_override_message(SYSID, 1, 2000, 1500, 1000, 1500, 0, 0, 0, 0),
        m.MAVLink_request_data_stream_message(SYSID, 1, 0, 400, 1),
        m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
        m.MAVLink_system_time_message(946_684_800_000_000, 0),
        m.MAVLink_setup_signing_message(SYSID, 1, bytes(32), 0),
        m.MAVLink_setup_signing_message(SYSID, 1, bytes([7] * 32), now_us // 10),
        m.MAVLink_command_long_message(SYSID, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                       0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(SYSID, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, LAND,
                                       0, 0, 0, 0, 0),
        m.MAVLink_command_int_message(SYSID, 1, 0, m.MAV_CMD_DO_SET_MODE, 0, 0, 1, LAND,
                                      0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(SYSID, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30,
                                       2500, 0, 0, 0, 0, 0),
        m.MAVLink_param_set_message(SYSID, 1, b"LAND_SPEED", 200.0, m.MAV_PARAM_TYPE_REAL32),
        m.MAVLink_param_set_message(SYSID, 1, b"ANGLE_MAX", 8000.0, m.MAV_PARAM_TYPE_REAL32),
        m.MAVLink_mission_count_message(SYSID, 1, 5, 0),
        m.MAVLink_mission_clear_all_message(SYSID, 1, 0),
        m.MAVLink_file_transfer_protocol_message(0, SYSID, 1, [0] * 251),
        m.MAVLink_set_attitude_target_message(0, SYSID, 1, 7, [0, 1, 0, 0], 0, 0, 0, 1.0),
    ]


def drain(m, seconds, on_msg=None, vehicle_time=False):
    """Reads for `seconds` of wall time (or of vehicle time, ATTITUDE's time_boot_ms, which a
    loaded machine slows down), hovering with level targets at 20 Hz. Returns the message
    counts by type and the vehicle seconds they span: rates are in vehicle time."""
    counts = collections.Counter()
    boot_ms = []
    t0 = time.time()
    next_target = 0.0

    def span():
        return (max(boot_ms) - min(boot_ms)) / 1000 if len(boot_ms) > 1 else 0.0

    while time.time() < t0 + (10 * seconds + 5 if vehicle_time else seconds):
        if vehicle_time and span() >= seconds:
            break
        if time.time() >= next_target:
            attitude_target(m, 0, 0.5)
            next_target = time.time() + 0.05
        msg = m.recv_match(blocking=True, timeout=0.02)
        if msg is None or msg.get_srcSystem() != SYSID:
            continue
        counts[msg.get_type()] += 1
        if msg.get_type() == "ATTITUDE":
            boot_ms.append(msg.time_boot_ms)
        if on_msg:
            on_msg(msg)
    return counts, span()


def all_params(m):
    """Every parameter, read back signed: {name: value}. Indexes lost on the way (UDP on a
    loaded machine) are asked for again one by one."""
    m.mav.param_request_list_send(SYSID, 1)
    params, total = {}, None
    t0 = time.time()
    asked = t0
    while time.time() < t0 + 20 and (total is None or len(params) < total):
        attitude_target(m, 0, 0.5)
        p = wait_for(m, "PARAM_VALUE", timeout=0.1)
        if p is not None:
            params[p.param_index] = (p.param_id, p.param_value)
            total = p.param_count
        elif total is not None and time.time() > asked + 0.5:
            asked = time.time()
            for i in sorted(set(range(total)) - set(params))[:10]:
                m.mav.param_request_read_send(SYSID, 1, b"", i)
    assert total is not None and len(params) == total, f"{len(params)} of {total} params"
    print(f"{total} parameters read in {time.time() - t0:.1f} s")
    return dict(params.values())


def mission_count(m):
    m.mav.mission_request_list_send(SYSID, 1, 0)
    c = wait_for(m, "MISSION_COUNT", timeout=3)
    assert c is not None, "signed MISSION_REQUEST_LIST answered"
    return c.count


@pytest.mark.xdist_group("up-9")
def test_no_unsigned_frame_changes_anything_while_hovering(bin_path, tmp_path):
    seed = int(os.environ.get("KESTREL_FUZZ_SEED", random.SystemRandom().randrange(1 << 32)))
    print(f"fuzz seed {seed} (KESTREL_FUZZ_SEED={seed} reproduces)")
    rng = random.Random(seed)

    params_file = tmp_path / "vehicle.parm"
    params_file.write_text("FS_GCS_ENABLE 0\n")
    key_file = tmp_path / "vehicle.parm.signing"
    key_file.write_text(f"{KEY.hex()} 0\n")
    port = free_udp_port()
    up = SitlUp(bin_path, "--instance", str(INSTANCE), "--speed", SPEED,
                "--link", f"udpin:127.0.0.1:{port}?trusted", "--params", str(params_file))
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    stranger = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    up.conns += [gcs, stranger]
    try:
        gcs.setup_signing(KEY, sign_outgoing=True)
        deadline = time.time() + 20
        hb = None
        while hb is None and time.time() < deadline:
            gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                   mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert hb is not None and hb.get_srcSystem() == SYSID, "signed heartbeats from the vehicle"
        gcs.target_system, gcs.target_component = SYSID, 1
        # The stranger is heard by the vehicle's udpin link (its frames reach the vehicle).
        stranger.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                    mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

        # Signed: the clock, the echo stream, GUIDED_NOGPS, arm, climb to a hover.
        gcs.mav.system_time_send(int(time.time() * 1e6), 0)
        gcs.mav.command_long_send(SYSID, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  83, 100_000, 0, 0, 0, 0, 0)
        time.sleep(1.0)
        gcs.mav.command_long_send(SYSID, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1,
                                  GUIDED_NOGPS, 0, 0, 0, 0, 0)
        assert wait_for(gcs, "COMMAND_ACK", lambda a: a.command == 176).result == 0
        gcs.mav.command_long_send(SYSID, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                  1, 0, 0, 0, 0, 0, 0)
        assert wait_for(gcs, "COMMAND_ACK", lambda a: a.command == 400).result == 0
        # Climb to 1 m (in vehicle time: the machine may be slower than --speed).
        end, height = time.time() + 30, 0.0
        while time.time() < end and height < 1.0:
            attitude_target(gcs, 0, 0.8)
            pos = wait_for(gcs, "LOCAL_POSITION_NED", timeout=0.05)
            height = -pos.z if pos is not None else height
        assert height >= 1.0, f"climbed to {height:.2f} m"

        params_before = all_params(gcs)
        missions_before = mission_count(gcs)
        rates_before, span_before = drain(gcs, 3.0, vehicle_time=True)
        assert rates_before["ATTITUDE_TARGET"] > 0 and span_before > 2, rates_before
        key_text = key_file.read_text()

        # The attack: every message of the dialect, extreme values, unsigned, while the
        # signed GCS keeps hovering; the seen frames in between.
        classes = sorted(mavutil.mavlink.mavlink_map.values(), key=lambda c: c.id)
        echoes, tilts, modes = [], [], set()

        def watch(msg):
            t = msg.get_type()
            if t == "ATTITUDE_TARGET":
                echoes.append((msg.type_mask, round(msg.thrust, 3)))
            elif t == "ATTITUDE":
                tilts.append(math.degrees(max(abs(msg.roll), abs(msg.pitch))))
            elif t == "HEARTBEAT":
                modes.add((msg.custom_mode, bool(msg.base_mode & 128)))

        sent = 0
        for round_ in range(3):
            order = classes[:]
            rng.shuffle(order)
            for i, cls in enumerate(order):
                try:
                    msg = fuzz_message(rng, cls)
                    stranger.mav.send(msg)
                    sent += 1
                except Exception:  # noqa: BLE001 - a value pymavlink cannot pack: skip it
                    pass
                if i % 20 == 0:
                    for s in seen_frames():
                        stranger.mav.send(s)
                        sent += 1
                    drain(gcs, 0.05, watch)
        print(f"{sent} unsigned frames sent")
        assert sent > 1000

        rates_after, span_after = drain(gcs, 3.0, watch, vehicle_time=True)
        assert span_after > 2, f"the signed GCS hears the vehicle no more (key replaced?): {rates_after}"
        print(f"messages before: {dict(rates_before)} in {span_before:.1f} s vehicle time\n"
              f"after: {dict(rates_after)} in {span_after:.1f} s")
        total = (sum(rates_before.values()) / span_before, sum(rates_after.values()) / span_after)
        assert total[1] <= 1.3 * total[0] + 5, f"msgs/s before, after: {total}"
        hb = wait_for(gcs, "HEARTBEAT", lambda h: h.get_srcSystem() == SYSID)
        assert (hb.custom_mode, bool(hb.base_mode & 128)) == (GUIDED_NOGPS, True), \
            "still armed in GUIDED_NOGPS"
        assert modes == {(GUIDED_NOGPS, True)}, f"modes seen meanwhile: {modes}"
        # The echo is only ever what the signed GCS sent: type mask 7, hold thrust 0.5.
        assert echoes and set(echoes) == {(7, 0.5)}, collections.Counter(echoes)
        assert tilts and max(tilts) < 10, f"tilt up to {max(tilts):.1f}°"
        assert all_params(gcs) == params_before
        assert mission_count(gcs) == missions_before
        # Stream rates: the same messages at the same rates (within noise of a busy machine).
        # NAMED_VALUE_FLOAT: the loop statistics, a burst of eight every 10 s of vehicle time, not
        # a stream: a 3 s window holds one burst or none. HOME_POSITION: sent once when the home
        # is set (the first GPS fix), which a loaded machine can delay into the second window.
        bursts = ("STATUSTEXT", "PARAM_VALUE", "MISSION_COUNT", "COMMAND_ACK", "NAMED_VALUE_FLOAT",
                  "HOME_POSITION")
        for name, before in rates_before.items():
            if name in bursts:
                continue
            hz = (before / span_before, rates_after.get(name, 0) / span_after)
            assert 0.5 * hz[0] - 1 <= hz[1] <= 1.5 * hz[0] + 1, (name, hz)
        extra = set(rates_after) - set(rates_before) - set(bursts)
        assert not extra, f"new streams: {extra}"
        # The clock is the signed one (now-ish), not 2000.
        st = wait_for(gcs, "SYSTEM_TIME", lambda s: s.get_srcSystem() == SYSID)
        assert st.time_unix_usec > 1_600_000_000_000_000, st.time_unix_usec
        # The key: unchanged on disk, and a signed frame is still accepted.
        assert key_file.read_text().split()[0] == key_text.split()[0]
        ack = None
        for _ in range(3):
            gcs.mav.command_long_send(SYSID, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                      mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                      0, 0, 0, 0, 0, 0)
            ack = wait_for(gcs, "COMMAND_ACK", lambda a: a.command == 512, timeout=2)
            if ack is not None:
                break
        assert ack is not None and ack.result == 0, "a signed command is still accepted"
        # The refusals were counted (SYS_STATUS errors_comm) and announced, without a flood.
        sys_status = wait_for(gcs, "SYS_STATUS")
        assert sys_status.errors_comm > 500, sys_status
    finally:
        code, _, err = up.stop()
        print(err[-2000:])

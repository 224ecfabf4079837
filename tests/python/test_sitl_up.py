"""`sitl up` as a user starts it: a vehicle pymavlink sees at once, clean stop, clear errors."""

import signal
import socket
import subprocess
import time

import pytest
from pymavlink import mavutil

from kestrel import SitlUp, up_ports as ports

# Instances far from the defaults so a developer's own `sitl up` does not collide; each test's
# xdist group names the instances it holds (other files hold the rest).
BASE = 7


def start(bin_path, *args):
    return SitlUp(bin_path, *args).proc


def children_alive(pid):
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return out.stdout.split()


def heartbeat_on(port, timeout):
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    try:
        hb = m.wait_heartbeat(timeout=timeout)
        return m, hb
    except Exception:
        m.close()
        raise


@pytest.mark.xdist_group("up-7")
def test_vehicle_is_seen_within_two_seconds_and_stops_cleanly(bin_path):
    physics, gcs, api = ports(BASE)
    # Listen first, then start: the clock runs from the binaries' start.
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{api}")
    t0 = time.monotonic()
    proc = start(bin_path, "--instance", str(BASE))
    try:
        hb = conn.wait_heartbeat(timeout=2.0)
        assert hb is not None, "no heartbeat within 2 s of starting"
        assert conn.target_system == 1 + BASE
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert not (hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED), "starts disarmed"
        assert time.monotonic() - t0 < 2.0
        # The vehicle rests on the ground.
        pos = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5)
        if pos is not None:
            assert abs(pos.z) < 0.05
        # The GCS port gets the vehicle too.
        gcs_conn, _ = heartbeat_on(gcs, 3.0)
        gcs_conn.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        conn.close()
    assert proc.returncode == 0, err
    assert f"udp {gcs}" in out and f"udp {api}" in out, out
    # kestrel.up_ports is the binary's formula (kestrel_mavlink::endpoint::InstancePorts).
    assert f"plant on udp 127.0.0.1:{physics}\n" in out, out
    assert "mavproxy.py --master" in out
    assert children_alive(proc.pid) == [], "autopilot child left behind"


@pytest.mark.xdist_group("up-3-4")
def test_two_vehicles_in_one_command_without_crosstalk(bin_path):
    first = 3
    instances = [first, first + 1]
    # Every MAVLink port of both vehicles: each must carry its own vehicle only.
    conns = [
        (n, mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}"))
        for n in instances
        for port in ports(n)[1:]
    ]
    proc = start(bin_path, "--instance", str(first), "--count", "2", "--speed", "max")
    try:
        for n, c in conns:
            for _ in range(5):
                assert c.wait_heartbeat(timeout=5.0) is not None
                assert c.target_system == 1 + n, "each vehicle on its own ports with its own sysid"
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
        for _, c in conns:
            c.close()
    assert proc.returncode == 0, err
    assert "2 vehicles" in out
    assert children_alive(proc.pid) == []


@pytest.mark.xdist_group("up-7")
def test_port_in_use_names_the_port_and_suggests_instance(bin_path):
    physics, _, _ = ports(BASE)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", physics))
    try:
        proc = start(bin_path, "--instance", str(BASE))
        out, err = proc.communicate(timeout=10)
    finally:
        taken.close()
    assert proc.returncode != 0
    assert f"UDP port {physics}" in err and "--instance" in err, err


# `--link` is an extra link. Instance 9 only: its ports are 9092, 14640, 14549.
LINK_INSTANCE = 9


def listen(port):
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")


@pytest.mark.xdist_group("up-9")
def test_extra_link_adds_to_the_gcs_and_api_ports(bin_path):
    # Seen: with --link nothing arrived on the default GCS and API ports, the banner listing them.
    from conftest import free_udp_port

    _, gcs, api = ports(LINK_INSTANCE)
    extra = free_udp_port()
    conns = {name: listen(p) for name, p in (("gcs", gcs), ("api", api), ("extra", extra))}
    proc = start(bin_path, "--instance", str(LINK_INSTANCE), "--link", f"udpout:127.0.0.1:{extra}")
    try:
        for name, c in conns.items():
            hb = c.wait_heartbeat(timeout=5.0)
            assert hb is not None, f"no heartbeat on the {name} port"
            assert c.target_system == 1 + LINK_INSTANCE
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        for c in conns.values():
            c.close()
    assert proc.returncode == 0, err
    assert f"udp {gcs}" in out and f"udp {api}" in out, out
    assert f"extra link                  udpout:127.0.0.1:{extra}   [SR2_*]" in out, out


@pytest.mark.xdist_group("up-9")
def test_no_default_links_sends_only_on_the_given_link(bin_path):
    from conftest import free_udp_port

    _, gcs, api = ports(LINK_INSTANCE)
    extra = free_udp_port()
    defaults = [listen(gcs), listen(api)]
    only = listen(extra)
    proc = start(bin_path, "--instance", str(LINK_INSTANCE), "--no-default-links",
                 "--link", f"udpout:127.0.0.1:{extra}")
    try:
        assert only.wait_heartbeat(timeout=5.0) is not None, "no heartbeat on the given link"
        # It has been up for a heartbeat or more: the default ports hear nothing at all.
        time.sleep(2.0)
        for c in defaults:
            assert c.recv_match(blocking=False) is None, "a default port still gets MAVLink"
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        only.close()
        for c in defaults:
            c.close()
    assert proc.returncode == 0, err
    assert f"udp {gcs}" not in out and f"udp {api}" not in out, out
    assert f"extra link                  udpout:127.0.0.1:{extra}   [SR0_*]" in out, out


@pytest.mark.xdist_group("up-9")
def test_no_default_links_without_a_link_is_refused(bin_path):
    proc = start(bin_path, "--instance", str(LINK_INSTANCE), "--no-default-links")
    out, err = proc.communicate(timeout=10)
    assert proc.returncode != 0
    assert "--no-default-links needs at least one --link" in err, err

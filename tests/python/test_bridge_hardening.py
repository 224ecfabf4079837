"""gcs-bridge against hostile and clumsy input: spoofed datagrams to each of
its sockets change no route, and `inf` in a duration is refused with its line, at start and on
SIGHUP (the running bridge keeps routing)."""

import select
import signal
import socket
import subprocess
import time

from test_bridge import (  # noqa: F401  (start_bridge is a fixture)
    VEHICLE,
    Station,
    UdpVehicle,
    Vehicle,
    command,
    free_port,
    from_vehicle,
    mav2,
    start_bridge,
    wait_until,
)

GCS = (255, 190)
FORGED_MODE = 0xDEAD  # custom_mode of the forged vehicle heartbeats, so they can be told apart


class UdpoutVehicle(Vehicle):
    """A vehicle on a UDP port that the bridge's `udpout` sends to; it answers to whatever
    address the bridge sends from."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.bridge = None

    def write(self, data):
        if self.bridge is not None:
            self.sock.sendto(data, self.bridge)

    def read(self, timeout):
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return b""
        data, self.bridge = self.sock.recvfrom(65536)
        return data


def forged_heartbeat(src, custom_mode):
    mav = mav2.MAVLink(None, *src)
    kind = mav2.MAV_TYPE_QUADROTOR if src == VEHICLE else mav2.MAV_TYPE_GCS
    return mav2.MAVLink_heartbeat_message(
        kind, mav2.MAV_AUTOPILOT_GENERIC, 0, custom_mode, mav2.MAV_STATE_STANDBY, 3).pack(mav)


def forged_vehicle(m):
    return m.get_type() == "HEARTBEAT" and m.custom_mode == FORGED_MODE


def test_spoofed_datagrams_to_each_socket_change_no_route(start_bridge):
    """Seen: one HEARTBEAT (src 255/190) from a stranger to the vehicle-side udpout socket
    stopped the real GCS's traffic reaching the vehicle for 15 s and more, and a forged vehicle
    heartbeat reached the GCS as the vehicle."""
    gport = free_port()
    vehicle = UdpoutVehicle()
    bridge = start_bridge("-e", f"udpout:127.0.0.1:{vehicle.port}", "-e", f"udpin:127.0.0.1:{gport}")
    vehicle.start()
    gcs = Station(gport, *GCS)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    try:
        gcs.heartbeat()
        assert wait_until(lambda: vehicle.bridge, 3), "the GCS's heartbeat did not reach the vehicle"
        assert gcs.wait_for(from_vehicle("HEARTBEAT")), "the vehicle's heartbeat did not reach the GCS"
        # One datagram of each kind to each of the bridge's sockets: the vehicle-side udpout
        # socket (its address as the vehicle sees it) and the GCS-side udpin socket.
        sockets = {"udpout": vehicle.bridge, "udpin": ("127.0.0.1", gport)}
        for name, addr in sockets.items():
            for src in (GCS, VEHICLE):
                stranger.sendto(forged_heartbeat(src, FORGED_MODE), addr)
        time.sleep(0.2)
        gcs.clear()
        with vehicle.lock:
            vehicle.received.clear()
        # The real GCS still reaches the vehicle, at once and for the next seconds.
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            gcs.heartbeat()
            gcs.send(command(gcs))
            time.sleep(0.1)
        assert len(vehicle.commands_from(GCS[0])) >= 15, "the GCS's commands stopped reaching the vehicle"
        # The vehicle still reaches the GCS, its ACKs included, and no forged vehicle did.
        assert gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.target_system == GCS[0])
        assert gcs.wait_for(from_vehicle("HEARTBEAT"))
        assert not [m for m in gcs.messages if forged_vehicle(m)], "a forged vehicle reached the GCS"
        # The forged vehicle to the udpin socket was refused and counted; the one to the
        # udpout socket never got past the kernel.
        stats = bridge.stats()
        assert stats["cli1"]["drops"]["spoofed"] == 1, stats["cli1"]["drops"]
        assert stats["cli0"]["rx_frames"] == stats["cli0"]["sources"]["1/1"]["frames"]
        assert "255/190" not in stats["cli0"]["sources"]
    finally:
        vehicle.stopped.set()
        stranger.close()
    assert bridge.stop() == 0


def run_check(bin_path, *args):
    return subprocess.run([str(bin_path("gcs-bridge")), *args], capture_output=True, text=True, timeout=10)


def test_inf_in_a_duration_is_refused_at_start_with_its_line(bin_path, tmp_path):
    """Seen: `peer_timeout_s = inf` (or 1e30) and `stats_interval_s = inf` panicked at start."""
    for key, value in [("peer_timeout_s", "inf"), ("peer_timeout_s", "1e30"), ("stats_interval_s", "inf")]:
        cfg = tmp_path / "bridge.toml"
        cfg.write_text(f'# a bridge\n{key} = {value}\n[[endpoint]]\nurl = "udpin:127.0.0.1:{free_port()}"\n')
        out = run_check(bin_path, "--config", str(cfg))
        assert out.returncode == 1, (key, value, out.returncode, out.stderr)
        assert "panicked" not in out.stderr, out.stderr
        assert f"{cfg}:2:" in out.stderr and "not a duration" in out.stderr, out.stderr
    out = run_check(bin_path, "--stats-interval", "inf", "-e", f"udpin:127.0.0.1:{free_port()}")
    assert out.returncode == 1 and "panicked" not in out.stderr, out.stderr
    assert "--stats-interval: inf" in out.stderr, out.stderr


def test_inf_in_a_duration_on_sighup_keeps_the_running_bridge_routing(start_bridge, tmp_path):
    """Seen: the same values on SIGHUP killed the running bridge; the docs promise the running
    configuration is kept."""
    vport, gport = free_port(), free_port()
    cfg = tmp_path / "bridge.toml"
    good = (f'[[endpoint]]\nname = "vehicle"\nurl = "udpin:127.0.0.1:{vport}"\n'
            f'[[endpoint]]\nname = "gcs"\nurl = "udpin:127.0.0.1:{gport}"\n')
    cfg.write_text(good)
    bridge = start_bridge("--config", str(cfg))
    vehicle = UdpVehicle(vport)
    vehicle.start()
    gcs = Station(gport, *GCS)
    try:
        gcs.heartbeat()
        assert gcs.wait_for(from_vehicle("HEARTBEAT"))
        log = tmp_path / "bridge.log"
        for n, line in enumerate(["peer_timeout_s = inf", "stats_interval_s = inf", "peer_timeout_s = 1e30"], 1):
            cfg.write_text(f"{line}\n{good}")
            bridge.proc.send_signal(signal.SIGHUP)
            refusals = lambda: log.read_text().count(f"keeping the running configuration: {cfg}:1:")  # noqa: E731
            assert wait_until(lambda: refusals() == n, 3), log.read_text()
            assert bridge.alive(), "SIGHUP with an infinite duration ended the bridge"
            # Still routing both ways.
            gcs.clear()
            gcs.heartbeat()
            gcs.send(command(gcs))
            assert gcs.wait_for(from_vehicle("HEARTBEAT")), f"no vehicle traffic after {line!r}"
            assert gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK"), f"no ACK after {line!r}"
    finally:
        vehicle.stopped.set()
    assert "panicked" not in (tmp_path / "bridge.log").read_text()
    assert bridge.stop() == 0


def rss_kib(pid):
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def test_peers_and_sources_are_bounded_and_memory_returns_when_they_go(start_bridge, tmp_path):
    """Seen: 3,000 peers and 65,536 sources took the bridge from 5 to 15 MiB, and it stayed
    there after they had expired."""
    vport, gport = free_port(), free_port()
    cfg = tmp_path / "bridge.toml"
    cfg.write_text(f'peer_timeout_s = 1\n[[endpoint]]\nname = "vehicle"\nurl = "udpin:127.0.0.1:{vport}"\n'
                   f'[[endpoint]]\nname = "gcs"\nurl = "udpin:127.0.0.1:{gport}"\n')
    bridge = start_bridge("--config", str(cfg))
    vehicle = UdpVehicle(vport)
    vehicle.start()
    gcs = Station(gport, *GCS)
    try:
        gcs.heartbeat()
        assert gcs.wait_for(from_vehicle("HEARTBEAT"))
        # The GCS has been talking for a few seconds (1 Hz heartbeats) when the flood comes.
        for _ in range(4):
            time.sleep(1.0)
            gcs.heartbeat()
        idle = rss_kib(bridge.proc.pid)
        # 3,000 peers, one heartbeat each, naming 65,536 sources between them.
        socks = []
        for i in range(3000):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        src = 0
        for i, s in enumerate(socks):
            data = b""
            for _ in range(22 if i < 2978 else 21):
                sysid, compid = divmod(src % 65536, 256)
                data += forged_heartbeat((sysid, compid), 0)
                src += 1
            s.sendto(data[:1400], ("127.0.0.1", gport))
            s.sendto(data[1400:], ("127.0.0.1", gport))
            if i % 100 == 0:
                gcs.heartbeat()
                time.sleep(0.01)
        peak_links = bridge.stats()["gcs"]["links"]
        peak = rss_kib(bridge.proc.pid)
        assert peak_links <= 64 + 1, peak_links
        # The real GCS kept its place and its traffic through the flood.
        gcs.clear()
        gcs.heartbeat()
        gcs.send(command(gcs))
        assert gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK"), "the GCS lost its route in the flood"
        for s in socks:
            s.close()
        # The strangers fall silent: peers expire (1 s) and sources age out (60 s).
        end = time.monotonic() + 3
        while time.monotonic() < end:
            gcs.heartbeat()
            time.sleep(0.2)
        assert bridge.stats()["gcs"]["links"] == 1
        after = rss_kib(bridge.proc.pid)
        print(f"RSS idle {idle} KiB, after the flood {peak} KiB ({peak_links} peers), after expiry {after} KiB")
        assert after - idle < 3 * 1024, f"RSS {idle} KiB idle, {after} KiB after the peers went"
        gcs.clear()
        gcs.send(command(gcs))
        assert gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK")
    finally:
        vehicle.stopped.set()
    assert bridge.stop() == 0

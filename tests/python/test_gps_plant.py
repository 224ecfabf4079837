"""The plant's GPS on the real physics link: `sitl serve --home` answers servo packets with JSON
replies whose `gps` key is left out during the cold start and then carries a 3-D fix about the
given home, epoch after epoch (a new time of week every 200 ms of plant time)."""

import json
import socket
import struct
import subprocess
import time

from conftest import free_udp_port

RATE = 400


def wait_bound(port, timeout=10.0):
    """Until the plant holds UDP `port` (our own bind fails)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return
        finally:
            s.close()
        time.sleep(0.01)
    raise AssertionError(f"nothing bound UDP {port}")


def servo(count):
    return struct.pack("<HHI16H", 18458, RATE, count, *([1000] * 4 + [0] * 12))


def test_serve_reply_has_gps_after_cold_start_about_home(bin_path):
    port = free_udp_port()
    plant = subprocess.Popen([str(bin_path("sitl")), "serve", "--port", str(port), "--speed", "max",
                              "--home", "51.5,-0.12,20"], stderr=subprocess.DEVNULL)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(2.0)
    try:
        wait_bound(port)
        first_fix, tows = None, []
        for count in range(1, 6 * RATE):
            sock.sendto(servo(count), ("127.0.0.1", port))
            reply = json.loads(sock.recv(65536))
            gps = reply.get("gps")
            if gps is None:
                assert first_fix is None, f"fix lost at {reply['timestamp']}"
                continue
            if first_fix is None:
                first_fix = reply["timestamp"]
            assert gps["fix_type"] == 3 and gps["sats"] >= 6, gps
            assert abs(gps["lat"] - 51.5) < 1e-4 and abs(gps["lon"] + 0.12) < 1e-4, gps
            assert abs(gps["alt"] - 20.0) < 10.0, gps
            assert 0.1 <= gps["delay"] <= 0.2 and gps["h_acc"] > 0 and gps["hdop"] > 0
            if not tows or tows[-1] != gps["tow_ms"]:
                tows.append(gps["tow_ms"])
        assert first_fix is not None and 3.0 <= first_fix <= 3.5, first_fix
        steps = {b - a for a, b in zip(tows, tows[1:])}
        assert steps == {200}, steps
    finally:
        sock.close()
        plant.terminate()
        plant.wait(timeout=10)

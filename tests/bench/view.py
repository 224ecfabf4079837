"""Benchmark of the 3-D view (docs/PERFORMANCE.md): the view server's CPU per simulated
second with 0, 1 and 10 viewers reading the WebSocket (`sitl up --speed 1`), the lockstep's
speed at `--speed max` with none and ten, and the page's render time per frame in headless
Chromium (SwiftShader WebGL). Prints the figures.

Usage: .venv/bin/python tests/bench/view.py [--seconds S] [--instance N]
Needs target/release/{sitl,autopilot} (cargo build --release) and the browser of the tests."""

import argparse
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import websocket

HERE = pathlib.Path(__file__).resolve()
sys.path.insert(0, str(HERE.parents[1] / "python"))
import browser  # noqa: E402

SITL = HERE.parents[2] / "target" / "release" / "sitl"
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def thread_cpu_s(pid, prefix):
    """CPU seconds of the threads of `pid` whose name starts with `prefix`."""
    total = 0
    for task in pathlib.Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except FileNotFoundError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        if name.startswith(prefix):
            fields = stat[stat.rindex(")") + 2:].split()
            total += int(fields[11]) + int(fields[12])
    return total * TICK_S


class Viewer(threading.Thread):
    """A WebSocket client that reads every frame; remembers the newest simulated time."""

    def __init__(self, url, parse=False):
        super().__init__(daemon=True)
        self.parse = parse
        self.ws = websocket.create_connection(url)
        self.frames = 0
        self.t_s = 0.0
        self.running = True
        self.start()

    def run(self):
        import json
        while self.running:
            try:
                m = self.ws.recv()
            except Exception:
                return
            self.frames += 1
            if self.parse:
                self.t_s = json.loads(m)["t_s"]

    def close(self):
        self.running = False
        self.ws.close()


def up(speed, instance, port, log_dir):
    web = f"127.0.0.1:{port}" if port else "off"
    proc = subprocess.Popen([str(SITL), "up", "--instance", str(instance), "--speed", speed,
                             "--web", web, "--log-dir", log_dir],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(3)
    return proc


def measure(proc, port, viewers, seconds):
    """(view CPU s per simulated s, telemetry CPU s per simulated s, simulated s per wall s)."""
    url = f"ws://127.0.0.1:{port}/ws"
    probe = Viewer(url, parse=True)
    clients = [Viewer(url) for _ in range(viewers)]
    time.sleep(0.5)
    cpu0, mav0, t0, w0 = (thread_cpu_s(proc.pid, "view"), thread_cpu_s(proc.pid, "view-mav"),
                          probe.t_s, time.time())
    f0 = sum(c.frames for c in clients)
    time.sleep(seconds)
    cpu1, mav1, t1, w1 = (thread_cpu_s(proc.pid, "view"), thread_cpu_s(proc.pid, "view-mav"),
                          probe.t_s, time.time())
    f1 = sum(c.frames for c in clients)
    for c in clients + [probe]:
        c.close()
    sim = max(t1 - t0, 1e-9)
    # "view" also matches "view-mav": the server is the difference.
    mav = mav1 - mav0
    return (cpu1 - cpu0 - mav) / sim, mav / sim, sim / (w1 - w0), (f1 - f0) / (w1 - w0)


def plant_time(instance):
    """The plant's simulated time, from its control port (`sitl ctl state`)."""
    import json
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(2)
        s.sendto(b"state", ("127.0.0.1", 9003 + 10 * instance))
        return json.loads(s.recv(65536))["time_s"]


def lockstep(instance, port, viewers, seconds):
    """Simulated seconds per wall second of `sitl up --speed max` with `viewers` reading."""
    clients = [Viewer(f"ws://127.0.0.1:{port}/ws") for _ in range(viewers)]
    t0, w0 = plant_time(instance), time.time()
    time.sleep(seconds)
    t1, w1 = plant_time(instance), time.time()
    for c in clients:
        c.close()
    return (t1 - t0) / (w1 - w0)


def render(port, seconds):
    driver = browser.chromium()
    try:
        driver.get(f"http://127.0.0.1:{port}/?fps=60")
        browser.wait_until(driver, "return window.kestrelView && kestrelView.messages > 20")
        driver.execute_script("kestrelView.renderMs.length = 0; kestrelView.renders0 = kestrelView.renders;"
                              " kestrelView.t0 = performance.now();")
        time.sleep(seconds)
        ms, fps = driver.execute_script(
            "return [kestrelView.renderMs, (kestrelView.renders - kestrelView.renders0)"
            " / ((performance.now() - kestrelView.t0) / 1000)]")
        return statistics.mean(ms), statistics.quantiles(ms, n=20)[-1], fps
    finally:
        driver.quit()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--instance", type=int, default=8)
    a = ap.parse_args()
    port = browser.free_tcp_port()
    with tempfile.TemporaryDirectory() as logs:
        proc = up("1", a.instance, port, logs)
        try:
            print(f"view server at --speed 1, {a.seconds:.0f} s each (CPU per simulated second):")
            for n in (0, 1, 10):
                view, mav, rate, frames = measure(proc, port, n, a.seconds)
                print(f"  {n:>2} viewers (+1 probe): server {1e3 * view:6.1f} ms   telemetry reader "
                      f"{1e3 * mav:5.1f} ms   {frames / max(n, 1):5.1f} frames/s per viewer")
            mean, p95, fps = render(port, a.seconds)
            print(f"page in headless Chromium (SwiftShader WebGL, 1024x640, ?fps=60): {mean:.1f} ms per frame "
                  f"(p95 {p95:.1f} ms), {fps:.0f} frames/s")
        finally:
            proc.terminate()
            proc.wait(timeout=15)
        print("lockstep at --speed max (simulated seconds per wall second):")
        for web, n in ((None, 0), (port, 0), (port, 1), (port, 10)):
            proc = up("max", a.instance, web, logs)
            try:
                rate = lockstep(a.instance, web, n, a.seconds)
                what = "--web off" if web is None else f"{n:>2} viewers"
                print(f"  {what:<10} {rate:6.1f}x real time")
            finally:
                proc.terminate()
                proc.wait(timeout=15)


if __name__ == "__main__":
    main()

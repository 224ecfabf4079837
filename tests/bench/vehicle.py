"""Benchmark of the MAVLink vehicle (figures in docs/PERFORMANCE.md): the autopilot's CPU per simulated second at
400 Hz with default telemetry, its peak memory, and the full parameter download on loopback.

Figures, not assertions. Run from the repo after `cargo build --release`:

    .venv/bin/python tests/bench/vehicle.py [--seconds 20]

It starts `sitl serve --speed max` and `autopilot` (default telemetry to a pymavlink listener),
reads the autopilot's CPU time and VmHWM from /proc, and times PARAM_REQUEST_LIST until every
index has arrived; then the same flight with `--board boards/gy86-pca9685.toml --hw-sim` (the
board backend's drivers over the register models), whose CPU figure is printed next to the
physics link's.
"""

import argparse
import os
import pathlib
import socket
import statistics
import subprocess
import time

from pymavlink import mavutil

REPO = pathlib.Path(__file__).resolve().parents[2]
BIN = pathlib.Path(os.environ.get("KESTREL_BIN_DIR", REPO / "target" / "release"))
TICKS = os.sysconf("SC_CLK_TCK")


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def cpu_seconds(pid):
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime + stime


def peak_rss_kib(pid):
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return -1


def param_download(conn):
    conn.mav.param_request_list_send(conn.target_system, conn.target_component)
    t0 = time.perf_counter()
    seen, count = set(), None
    while count is None or len(seen) < count:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        if m is None:
            raise RuntimeError(f"parameter download stalled at {len(seen)} of {count}")
        count = m.param_count
        seen.add(m.param_index)
    return time.perf_counter() - t0, count


def fly(seconds, extra_args=(), downloads=0):
    """One autopilot on a fresh `sitl serve --speed max` for `seconds` wall seconds: (CPU ms per
    simulated second, simulated s, peak RSS KiB, parameter download times and count)."""
    physics, gcs = free_port(), free_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=255)
    plant = subprocess.Popen([str(BIN / "sitl"), "serve", "--port", str(physics), "--speed", "max"],
                             stderr=subprocess.DEVNULL)
    autopilot = subprocess.Popen([str(BIN / "autopilot"), "--sim", f"127.0.0.1:{physics}",
                                  "--link", f"udpout:127.0.0.1:{gcs}", *extra_args],
                                 cwd=REPO, stderr=subprocess.DEVNULL)
    try:
        conn.wait_heartbeat(timeout=10)
        t_sim0 = None
        cpu0 = cpu_seconds(autopilot.pid)
        wall0 = time.monotonic()
        last_boot_ms = None
        while time.monotonic() - wall0 < seconds:
            m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=1)
            if m is not None:
                if t_sim0 is None:
                    t_sim0 = m.time_boot_ms
                last_boot_ms = m.time_boot_ms
        cpu = cpu_seconds(autopilot.pid) - cpu0
        simulated = (last_boot_ms - t_sim0) / 1000.0 if last_boot_ms is not None else float("nan")
        got = [param_download(conn) for _ in range(downloads)]
        return 1000 * cpu / simulated, simulated, peak_rss_kib(autopilot.pid), got
    finally:
        for p in (autopilot, plant):
            p.terminate()
            p.wait(timeout=5)
        conn.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="wall seconds of flight at --speed max, per backend")
    args = ap.parse_args()
    cpu, simulated, rss, downloads = fly(args.seconds, downloads=5)
    hw_cpu, hw_simulated, hw_rss, _ = fly(args.seconds, ["--board", "boards/gy86-pca9685.toml", "--hw-sim"])
    times = [d[0] for d in downloads]
    print(f"autopilot CPU per simulated second: {cpu:.2f} ms "
          f"({simulated:.0f} simulated s in {args.seconds:.0f} wall s, {simulated / args.seconds:.0f}x real time, 400 Hz, default telemetry)")
    print(f"autopilot CPU per simulated second, board backend over the device models (--hw-sim): {hw_cpu:.2f} ms "
          f"({hw_simulated:.0f} simulated s in {args.seconds:.0f} wall s, {hw_simulated / args.seconds:.0f}x real time)")
    print(f"autopilot peak RSS (VmHWM): {rss / 1024:.1f} MiB (--hw-sim {hw_rss / 1024:.1f} MiB)")
    print(f"full parameter download on loopback ({downloads[0][1]} parameters): "
          f"median {1000 * statistics.median(times):.1f} ms, max {1000 * max(times):.1f} ms over {len(times)}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Instructions per lone frame: gcs-bridge (and a --baseline build, and mavlink-routerd) under
callgrind, fed N frames one datagram at a time at a radio's rate (one UDP source, three UDP
stations, the traffic of tests/bench/bridge_syscalls.py), minus an idle run of the same
length (start-up, timers, shutdown), divided by N. Counted instructions do not depend on the
machine's load, unlike wall-clock latency; cache misses are not in them.

    tests/bench/bridge_callgrind.py [--bridge PATH] [--baseline PATH] [--router PATH]
                                    [--frames 2000] [--rate 50]
"""
import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bridge_syscalls import REPO, command, drain, feed, free_port, stations  # noqa: E402


def instructions(label, path, frames, rate, idle=False):
    """Total instructions of one run under callgrind (all threads): FRAMES sent at RATE, or
    (IDLE) as long a run with none."""
    sts = stations()
    src = free_port()
    cmd, conf = command(label, path, src, sts)
    out = tempfile.NamedTemporaryFile(suffix=".callgrind", delete=False).name
    p = subprocess.Popen(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"] + cmd,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # valgrind starts slowly: frames sent before the program listens would be lost.
    time.sleep(3.0)
    if idle:
        time.sleep(frames / rate + 0.3)
        got = drain(sts)
    else:
        got = feed(src, sts, frames, rate)
    # valgrind runs the program in its own process (strace runs it as a child).
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=60)
    if conf:
        os.unlink(conf.name)
    total = 0
    for line in open(out):
        m = re.match(r"(summary|totals):\s+(\d+)", line)
        if m:
            total = int(m.group(2))
            break
    os.unlink(out)
    return total, got


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bridge", default=os.path.join(REPO, "target/release/gcs-bridge"))
    ap.add_argument("--baseline", help="another gcs-bridge build, counted the same way")
    ap.add_argument("--router", default=os.path.join(REPO, "../shared/tools/mavlink-routerd"))
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--rate", type=float, default=50.0)
    a = ap.parse_args()
    targets = [("gcs-bridge", a.bridge)]
    if a.baseline:
        targets.append(("gcs-bridge", a.baseline))
    if os.path.exists(a.router):
        targets.append(("mavlink-router", os.path.realpath(a.router)))
    else:
        print(f"mavlink-router: not found at {a.router}: gcs-bridge alone")
    for label, path in targets:
        busy, got = instructions(label, path, a.frames, a.rate)
        idle, _ = instructions(label, path, a.frames, a.rate, idle=True)
        print(f"{path}: {a.frames} frames at {a.rate:g}/s, {got} delivered to 3 stations; "
              f"instructions {busy:,} - idle {idle:,} = {(busy - idle) / a.frames:,.0f} per frame")


if __name__ == "__main__":
    sys.exit(main())

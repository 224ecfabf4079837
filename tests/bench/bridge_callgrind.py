#!/usr/bin/env python3
"""Instructions per lone frame: gcs-bridge (and a --baseline build, and mavlink-routerd) under
callgrind, fed N frames one datagram at a time at a radio's rate (one UDP source, three UDP
stations, the traffic of tests/bench/bridge_syscalls.py), minus an idle run of the same
length (start-up, timers, shutdown), divided by N. Counted instructions do not depend on the
machine's load, unlike wall-clock latency; cache misses are not in them.

--footprint also counts the cache lines a lone frame touches in user space: callgrind's cache
simulation with caches too small to keep anything between two frames 20 ms apart (2 KiB L1,
4 KiB last level), so every line of code and data a frame needs misses once, as it does on a
machine whose other work has emptied the caches meanwhile. Its last-level misses per frame
(instruction, data read, data write) are the lines fetched from memory for each frame.

    tests/bench/bridge_callgrind.py [--bridge PATH] [--baseline PATH] [--router PATH]
                                    [--frames 2000] [--rate 50] [--footprint] [--keep DIR]

--keep DIR leaves each run's callgrind output in DIR (LABEL-N-busy.callgrind, -idle), for
`callgrind_annotate --auto=no FILE` to say which functions the instructions and lines are in.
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


# Caches that keep nothing from one lone frame to the next (size, associativity, line).
COLD_CACHES = ["--cache-sim=yes", "--I1=2048,2,64", "--D1=2048,2,64", "--LL=4096,2,64"]


def instructions(label, path, frames, rate, idle=False, footprint=False, keep=None):
    """The event totals of one run under callgrind (all threads), by event name (Ir, and with
    FOOTPRINT the cache events): FRAMES sent at RATE, or (IDLE) as long a run with none. KEEP:
    where to leave the callgrind output, else it is deleted."""
    sts = stations()
    src = free_port()
    cmd, conf = command(label, path, src, sts)
    out = tempfile.NamedTemporaryFile(suffix=".callgrind", delete=False).name
    p = subprocess.Popen(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
                         + (COLD_CACHES if footprint else []) + cmd,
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
    events, totals = [], []
    for line in open(out):
        if line.startswith("events:"):
            events = line.split()[1:]
        m = re.match(r"(summary|totals):\s+([\d ]+)", line)
        if m:
            totals = [int(x) for x in m.group(2).split()]
            break
    if keep:
        os.replace(out, keep)
    else:
        os.unlink(out)
    return dict(zip(events, totals)), got


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bridge", default=os.path.join(REPO, "target/release/gcs-bridge"))
    ap.add_argument("--baseline", help="another gcs-bridge build, counted the same way")
    ap.add_argument("--router", default=os.path.join(REPO, "../shared/tools/mavlink-routerd"))
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--footprint", action="store_true",
                    help="also count the cache lines a frame touches, with caches kept cold")
    ap.add_argument("--keep", metavar="DIR", help="leave the callgrind outputs in DIR")
    a = ap.parse_args()
    targets = [("gcs-bridge", a.bridge)]
    if a.baseline:
        targets.append(("gcs-bridge", a.baseline))
    if os.path.exists(a.router):
        targets.append(("mavlink-router", os.path.realpath(a.router)))
    else:
        print(f"mavlink-router: not found at {a.router}: gcs-bridge alone")
    if a.keep:
        os.makedirs(a.keep, exist_ok=True)
    for n, (label, path) in enumerate(targets):
        kept = [os.path.join(a.keep, f"{label}-{n}-{run}.callgrind") if a.keep else None
                for run in ("busy", "idle")]
        busy, got = instructions(label, path, a.frames, a.rate, footprint=a.footprint,
                                 keep=kept[0])
        idle, _ = instructions(label, path, a.frames, a.rate, idle=True, footprint=a.footprint,
                               keep=kept[1])
        per = {k: (busy[k] - idle.get(k, 0)) / a.frames for k in busy}
        print(f"{path}: {a.frames} frames at {a.rate:g}/s, {got} delivered to 3 stations; "
              f"instructions {busy['Ir']:,} - idle {idle['Ir']:,} = {per['Ir']:,.0f} per frame")
        if a.footprint:
            lines = per["ILmr"] + per["DLmr"] + per["DLmw"]
            print(f"  lines touched per frame, caches cold: {lines:.0f} (code {per['ILmr']:.0f}, "
                  f"data read {per['DLmr']:.0f}, data written {per['DLmw']:.0f})")


if __name__ == "__main__":
    sys.exit(main())

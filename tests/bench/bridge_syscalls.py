#!/usr/bin/env python3
"""System calls per lone frame: gcs-bridge or mavlink-routerd under `strace -f -c`, fed N
frames one datagram at a time at a radio's rate (one source, three UDP stations), the counts
divided by N. Start-up and shutdown calls are in the totals too; with N in the thousands they
round away.

    tests/bench/bridge_syscalls.py [--router PATH] [--bridge PATH] [--frames 1000] [--rate 200]
"""
import argparse
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def x25(data, extra):
    crc = 0xFFFF
    for b in list(data) + [extra]:
        t = (b ^ (crc & 0xFF)) & 0xFF
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc


def system_time(seq):
    """A MAVLink 2 SYSTEM_TIME (id 2, CRC extra 137) from 1/1, as the bench sends."""
    body = bytes([12, 0, 0, seq & 0xFF, 1, 1, 2, 0, 0]) + struct.pack("<QI", 0, seq)
    return b"\xfd" + body + struct.pack("<H", x25(body, 137))


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def drain(stations):
    """Datagrams waiting at the stations, taken."""
    n = 0
    for s in stations:
        try:
            while True:
                s.recv(4096)
                n += 1
        except BlockingIOError:
            pass
    return n


def command(label, path, src, stations):
    """The command line of either program for one UDP source port and the stations, and the
    temporary config file mavlink-router needs (to be removed after), or None."""
    addrs = [f"127.0.0.1:{s.getsockname()[1]}" for s in stations]
    if label == "gcs-bridge":
        return [path, "-e", f"udpin:127.0.0.1:{src}"] + sum((["-e", f"udpout:{x}"] for x in addrs), []), None
    conf = tempfile.NamedTemporaryFile("w", suffix=".conf", delete=False)
    conf.write("[General]\nTcpServerPort=0\n")
    conf.close()
    cmd = [path, "-c", conf.name, "-t", "0"] + sum((["-e", x] for x in addrs), []) + [f"127.0.0.1:{src}"]
    return cmd, conf


def stations(n=3):
    """N non-blocking UDP sockets on loopback, the stations behind the program."""
    out = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        out.append(s)
    return out


def feed(src, sts, frames, rate):
    """Sends FRAMES lone frames to the program at RATE, draining the stations as it goes;
    returns how many datagrams the stations got."""
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    got = 0
    for i in range(frames):
        tx.sendto(system_time(i), ("127.0.0.1", src))
        time.sleep(1.0 / rate)
        got += drain(sts)
    time.sleep(0.3)
    return got + drain(sts)


def end_child(p, timeout=10):
    """Ends the program run by the tool P (strace, valgrind), not the tool: it writes its
    results when the program exits."""
    with open(f"/proc/{p.pid}/task/{p.pid}/children") as f:
        for child in f.read().split():
            os.kill(int(child), signal.SIGTERM)
    p.wait(timeout=timeout)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bridge", default=os.path.join(REPO, "target/release/gcs-bridge"))
    ap.add_argument("--router", default=os.path.join(REPO, "../shared/tools/mavlink-routerd"))
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=200.0)
    a = ap.parse_args()
    targets = [("gcs-bridge", a.bridge)]
    if os.path.exists(a.router):
        targets.append(("mavlink-router", os.path.realpath(a.router)))
    else:
        print(f"mavlink-router: not found at {a.router}: gcs-bridge alone")
    for label, path in targets:
        sts = stations()
        src = free_port()
        cmd, conf = command(label, path, src, sts)
        out = tempfile.NamedTemporaryFile(suffix=".strace", delete=False).name
        p = subprocess.Popen(["strace", "-f", "-c", "-o", out] + cmd,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(1.0)
        got = feed(src, sts, a.frames, a.rate)
        end_child(p)
        if conf:
            os.unlink(conf.name)
        print(f"{label}: {a.frames} frames in, {got} delivered to 3 stations; calls per frame:")
        for line in open(out):
            f = line.split()
            if len(f) >= 5 and f[3].isdigit():
                calls, name = int(f[3]), f[-1]
                if calls >= a.frames // 10:
                    print(f"  {name:<14} {calls / a.frames:.2f}")
        os.unlink(out)


if __name__ == "__main__":
    sys.exit(main())

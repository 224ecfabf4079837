"""Helpers the end-to-end tests share: Kestrel's processes on this machine (`sitl up`, or
`sitl serve` + `autopilot`), and pymavlink conversations with the vehicle."""

import json
import math
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)

from conftest import free_udp_port  # noqa: E402

GCS_SYSID = 255


class Vehicle:
    """A plant and an autopilot process with a udpin link; `gcs()` connects pymavlink to it."""

    def __init__(self, bin_path, tmp_path, speed="1", extra_args=(), params=None, log_dir=None,
                 preexec_fn=None):
        self.bin_path = bin_path
        self.tmp_path = tmp_path
        self.params = params or tmp_path / "vehicle.parm"
        self.speed = speed
        self.extra_args = list(extra_args)
        # The on-board logs go under the test's tmp path, never the working directory (a test's
        # own --log-dir in extra_args is the one).
        if "--log-dir" in self.extra_args:
            log_dir = pathlib.Path(self.extra_args[self.extra_args.index("--log-dir") + 1])
        self.log_dir = log_dir or tmp_path / "logs"
        self.preexec_fn = preexec_fn
        self.sim_port = free_udp_port()
        self.link_port = free_udp_port()
        self.sitl = subprocess.Popen(
            [str(bin_path("sitl")), "serve", "--port", str(self.sim_port), "--speed", speed],
            stdout=subprocess.DEVNULL,
            stderr=open(tmp_path / "sitl.log", "ab"),
        )
        self.autopilot = None
        self.start_autopilot()

    def start_autopilot(self):
        args = [
            str(self.bin_path("autopilot")),
            "--sim", f"127.0.0.1:{self.sim_port}",
            "--link", f"udpin:127.0.0.1:{self.link_port}?trusted",
            "--params", str(self.params),
        ] + self.extra_args
        if "--log-dir" not in self.extra_args:
            args += ["--log-dir", str(self.log_dir)]
        self.autopilot = subprocess.Popen(
            args, stdout=subprocess.DEVNULL, stderr=open(self.tmp_path / "autopilot.log", "ab"),
            preexec_fn=self.preexec_fn,
        )

    def stop_autopilot(self, sig_kill=False):
        if self.autopilot and self.autopilot.poll() is None:
            if sig_kill:
                self.autopilot.kill()
            else:
                self.autopilot.terminate()
            self.autopilot.wait(timeout=10)
        return self.autopilot.returncode

    def close(self):
        self.stop_autopilot()
        self.sitl.terminate()
        self.sitl.wait(timeout=10)

    def gcs(self, **kw):
        """A pymavlink connection that has seen the vehicle's heartbeat."""
        m = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.link_port}", source_system=GCS_SYSID, **kw
        )
        deadline = time.time() + 15
        while time.time() < deadline:
            # Our heartbeat makes the udpin link learn our address.
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcSystem() == 1:
                m.target_system, m.target_component = 1, 1
                return m
        raise AssertionError("no HEARTBEAT from the vehicle within 15 s")


def wait_for(m, type_, cond=lambda msg: True, timeout=5.0):
    """The first message of `type_` that satisfies `cond`, or None after `timeout` s.
    STATUSTEXTs seen meanwhile are kept (see `wait_text`): they often precede the ACK."""
    texts = m.__dict__.setdefault("kestrel_texts", [])
    if type_ == "STATUSTEXT":
        for i, t in enumerate(texts):
            if cond(t):
                del texts[: i + 1]
                return t
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(blocking=True, timeout=max(0.05, deadline - time.time()))
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT" and type_ != "STATUSTEXT":
            texts.append(msg)
        if msg.get_type() == type_ and cond(msg):
            return msg
    return None


def latest(m, type_, timeout=3.0):
    """The newest `type_` message: what the socket holds is read and dropped first."""
    while m.recv_match(blocking=False) is not None:
        pass
    return wait_for(m, type_, timeout=timeout)


def command(m, cmd, *params, timeout=3.0):
    """Send COMMAND_LONG `cmd` and return its COMMAND_ACK (or None)."""
    p = list(params) + [0] * (7 - len(params))
    m.mav.command_long_send(m.target_system, 1, cmd, 0, *p)
    return wait_for(m, "COMMAND_ACK", lambda a: a.command == cmd, timeout)


def set_param(m, name, value, timeout=3.0):
    """PARAM_SET and the PARAM_VALUE that answers it."""
    m.mav.param_set_send(m.target_system, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    return wait_for(m, "PARAM_VALUE", lambda p: p.param_id == name, timeout)


def read_param(m, name, timeout=3.0):
    """PARAM_REQUEST_READ by name and its PARAM_VALUE."""
    m.mav.param_request_read_send(m.target_system, 1, name.encode(), -1)
    return wait_for(m, "PARAM_VALUE", lambda p: p.param_id == name, timeout)


def attitude_target(m, roll_deg, thrust, pitch_deg=0.0):
    """SET_ATTITUDE_TARGET: attitude (roll, then pitch; yaw 0) and thrust, body rates ignored
    (MAVSDK's type mask 0x07). In GUIDED_NOGPS thrust is a climb rate: 0.5 holds height."""
    r, p = math.radians(roll_deg) / 2, math.radians(pitch_deg) / 2
    quat = [math.cos(r) * math.cos(p), math.sin(r) * math.cos(p), math.cos(r) * math.sin(p),
            -math.sin(r) * math.sin(p)]
    m.mav.set_attitude_target_send(0, m.target_system, 1, 0b00000111, quat, 0, 0, 0, thrust)


# EKF_STATUS_REPORT flags a flight that needs position waits for (ArduPilot's EKF_STATUS_FLAGS).
EKF_ATTITUDE = 1
EKF_VELOCITY_HORIZ = 2
EKF_POS_HORIZ_ABS = 16
EKF_GPS_GLITCHING = 32768
EKF_POSITION_OK = EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_POS_HORIZ_ABS


def wait_position_ok(m, timeout=60.0):
    """What ArduPilot's autotest waits for before a flight that needs position: a 3-D GPS fix
    (GPS_RAW_INT) and EKF_STATUS_REPORT with attitude, horizontal velocity and absolute
    horizontal position good and no glitch. Returns the EKF_STATUS_REPORT."""
    deadline = time.time() + timeout
    fix = wait_for(m, "GPS_RAW_INT", lambda g: g.fix_type >= 3, timeout)
    assert fix is not None, f"no 3-D GPS fix within {timeout} s"
    ekf = wait_for(m, "EKF_STATUS_REPORT",
                   lambda e: e.flags & EKF_POSITION_OK == EKF_POSITION_OK
                   and not e.flags & EKF_GPS_GLITCHING,
                   max(0.1, deadline - time.time()))
    assert ekf is not None, f"EKF position not good within {timeout} s"
    return ekf


def arm_guided(m, mode="GUIDED_NOGPS"):
    """`mode` (GUIDED_NOGPS by default), then arm; both must be accepted. GUIDED needs a
    position, so it waits for a GPS fix and a good EKF first, as ArduPilot's autotest does."""
    time.sleep(0.5)
    if mode == "GUIDED":
        wait_position_ok(m)
    m.set_mode(mode)
    assert wait_for(m, "COMMAND_ACK", lambda a: a.command == 176).result == 0
    ack = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == 0, f"arm refused: {[t.text for t in m.__dict__.get('kestrel_texts', [])]}"


def takeoff(m, altitude):
    """GUIDED, armed after a GPS fix, then NAV_TAKEOFF to `altitude` m above home; the ACK must
    accept it."""
    arm_guided(m, "GUIDED")
    ack = command(m, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude)
    assert ack is not None and ack.result == 0, ack


def climb(m, seconds, thrust=0.8):
    """Level attitude targets at a climbing thrust for `seconds`; returns the newest
    LOCAL_POSITION_NED after it."""
    end = time.time() + seconds
    while time.time() < end:
        attitude_target(m, 0, thrust)
        time.sleep(0.05)
    return latest(m, "LOCAL_POSITION_NED")


def up_ports(instance):
    """(physics, GCS, API) ports of `sitl up --instance N`."""
    return 9002 + 10 * instance, 14550 + 10 * instance, 14540 + instance


def plant_control_port(instance):
    """The plant's control port of `sitl up --instance N` (`sitl serve --port P`: P + 1)."""
    return up_ports(instance)[0] + 1


def plant_ctl(port, line, timeout=2.0):
    """One line to the plant's control port (what `sitl ctl` sends): its answer; an
    `error: ...` answer fails the test."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout)
        s.sendto(line.encode(), ("127.0.0.1", port))
        answer = s.recv(65536).decode().strip()
    assert not answer.startswith("error"), (line, answer)
    return answer


def plant_state(port):
    """The plant's state (`sitl ctl state`): time_s, attitude_deg, motor_rpm, held, ..."""
    return json.loads(plant_ctl(port, "state"))


class SitlUp:
    """`sitl up` as a user starts it; `connect(n)` listens on vehicle n's API port like a script."""

    def __init__(self, bin_path, *args, log_dir=None):
        # The on-board logs (instance 0 in log_dir, N in log_dir/N) go to a directory of the
        # test's, or a temporary one removed at stop: never the working directory.
        self._own_log_dir = log_dir is None
        self.log_dir = pathlib.Path(log_dir or tempfile.mkdtemp(prefix="kestrel-logs-"))
        self.proc = subprocess.Popen([str(bin_path("sitl")), "up", "--log-dir", str(self.log_dir),
                                      *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.conns = []

    def connect(self, instance, timeout=10.0):
        """A pymavlink connection on instance's API port that has seen its heartbeat."""
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{up_ports(instance)[2]}",
                                       source_system=GCS_SYSID)
        self.conns.append(m)
        hb = m.wait_heartbeat(timeout=timeout)
        assert hb is not None, f"no heartbeat from instance {instance}"
        assert m.target_system == 1 + instance
        m.target_component = 1
        return m

    def stop(self, sig=signal.SIGINT):
        """Stops it; returns (returncode, stdout, stderr)."""
        for m in self.conns:
            m.close()
        self.proc.send_signal(sig)
        out, err = self.proc.communicate(timeout=15)
        if self._own_log_dir:
            shutil.rmtree(self.log_dir, ignore_errors=True)
        return self.proc.returncode, out, err


class MavProxy:
    """MAVProxy on `master` with `modules`, typed at over stdin as a user would; started when
    its output shows `ready`."""

    def __init__(self, tmp_path, master, modules, ready, timeout=20.0):
        self.out_path = tmp_path / "mavproxy.out"
        self.out = open(self.out_path, "w")
        self.proc = subprocess.Popen(
            [sys.executable, str(pathlib.Path(sys.executable).parent / "mavproxy.py"),
             "--master", master, "--state-basedir", str(tmp_path / "mavproxy"),
             "--default-modules", modules],
            stdin=subprocess.PIPE, stdout=self.out, stderr=subprocess.STDOUT, text=True)
        self.wait(ready, timeout)

    def text(self):
        return self.out_path.read_text()

    def wait(self, needle, timeout=10.0, count=1):
        deadline = time.time() + timeout
        while self.text().count(needle) < count and time.time() < deadline:
            time.sleep(0.1)
        assert self.text().count(needle) >= count, f"{needle!r} not seen:\n{self.text()[-3000:]}"

    def type(self, line):
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def close(self):
        self.proc.kill()
        self.proc.wait(timeout=10)
        self.out.close()

"""`sitl view` on runs recorded by other tools (docs/view.md): a `.tlog` MAVProxy wrote while a
companion-computer script flew the vehicle through it replays the flight as flown (its span,
the climb, the 10° roll, mode and armed, the targets it was asked for, the mission read back);
`--open` hands the URL
to `xdg-open` once the page is served, and without an `xdg-open` the page is still served with
a warning that names the URL."""

import json
import math
import os
import pathlib
import subprocess
import sys
import time
import urllib.request

from pymavlink import mavutil

from conftest import free_port
from kestrel import GCS_SYSID, Vehicle, arm_guided, attitude_target, command, latest
from test_mission import download, upload

REPO = pathlib.Path(__file__).resolve().parents[2]
MAVPROXY = pathlib.Path(sys.executable).parent / "mavproxy.py"
ROLL_DEG = 10.0
REL = mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
# Home's slot, a take-off to 10 m, a waypoint 40 m north of home at 12 m, RTL.
MISSION = [
    dict(command=mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, frame=0, p=(0, 0, 0, 0), x=-353632610,
         y=1491652300, z=584.0),
    dict(command=mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, frame=REL, p=(0, 0, 0, 0), x=0, y=0, z=10.0),
    dict(command=mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, frame=REL, p=(0, 0, 0, 0),
         x=-353632610 + 3593, y=1491652300, z=12.0),
    dict(command=mavutil.mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=REL, p=(0, 0, 0, 0), x=0, y=0,
         z=0.0),
]


def companion_heartbeat(m):
    """The HEARTBEAT of a companion computer: MAV_TYPE_ONBOARD_CONTROLLER, no autopilot."""
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                         mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def companion(port, timeout=20.0):
    """A pymavlink script behind MAVProxy's `--out udpin:PORT` that introduces itself as a
    companion computer does, once it hears the vehicle through MAVProxy."""
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=GCS_SYSID,
                                   source_component=mavutil.mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
    deadline = time.time() + timeout
    while time.time() < deadline:
        companion_heartbeat(m)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcSystem() == 1:
            m.target_system, m.target_component = 1, 1
            return m
    raise AssertionError(f"no vehicle HEARTBEAT through MAVProxy within {timeout} s")


def hold(m, roll_deg, thrust, seconds):
    """Attitude targets at 20 Hz for `seconds` of the vehicle's time (its ATTITUDE's boot clock:
    in lockstep it runs slower than the wall on a loaded machine, and a 3 s climb by the wall
    climbed 1.2 m instead of 2), and the companion's HEARTBEAT each second as a companion sends
    it; returns the vehicle's boot time (s) at the end."""
    start = now = latest(m, "ATTITUDE").time_boot_ms / 1e3
    beat = 0.0
    deadline = time.time() + 10 * seconds + 10
    while now < start + seconds:
        assert time.time() < deadline, f"the vehicle's clock stood at {now} s"
        if time.time() - beat >= 1.0:
            companion_heartbeat(m)
            beat = time.time()
        attitude_target(m, roll_deg, thrust)
        time.sleep(0.05)
        while (a := m.recv_match(type="ATTITUDE", blocking=False)) is not None:
            now = a.time_boot_ms / 1e3
    return now


def fly_with_mavproxy_logging(bin_path, tmp_path):
    """Flies arm, a 3 s climb and a 10° roll held 4 s in GUIDED_NOGPS while MAVProxy, the
    vehicle's only link, writes its telemetry log. Returns the log and what the script saw:
    the vehicle's boot time (s) at the arm, the roll's start and the end, and the height
    LOCAL_POSITION_NED gave after the climb."""
    v = Vehicle(bin_path, tmp_path)
    out_port = free_port()
    tlog = tmp_path / "flight.tlog"
    # --non-interactive: no shell on stdin (there is no terminal); MAVProxy still logs and
    # forwards. A user's `mavproxy.py --master ... --out ... --logfile F`.
    mavproxy = subprocess.Popen(
        [sys.executable, str(MAVPROXY), "--master", f"udpout:127.0.0.1:{v.link_port}",
         "--out", f"udpin:127.0.0.1:{out_port}", "--logfile", str(tlog),
         "--state-basedir", str(tmp_path / "mavproxy"), "--non-interactive",
         # MAVProxy drops what it has not written when it is stopped: written as it comes.
         "--cmd", "set flushlogs True"],
        stdin=subprocess.DEVNULL, stdout=open(tmp_path / "mavproxy.out", "w"),
        stderr=subprocess.STDOUT)
    seen = {}
    try:
        m = companion(out_port)
        # ATTITUDE_TARGET is in no stream group (as in ArduCopter): the script asks for it.
        ack = command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 100_000)
        assert ack is not None and ack.result == 0, ack
        arm_guided(m)
        seen["armed_s"] = latest(m, "ATTITUDE").time_boot_ms / 1e3
        seen["roll_s"] = hold(m, 0, 0.8, 3.0)
        seen["climbed_m"] = -latest(m, "LOCAL_POSITION_NED").z
        seen["end_s"] = hold(m, ROLL_DEG, 0.5, 4.0)
        # A mission uploaded and read back through MAVProxy: the log holds the vehicle's items.
        assert upload(m, MISSION)[0] == mavutil.mavlink.MAV_MISSION_ACCEPTED
        assert len(download(m)) == len(MISSION)
        # Stopped before its log holds the read-back, MAVProxy loses it (seen on a loaded
        # machine): wait for the vehicle's last item in the file.
        wait_logged(tlog, lambda msg: msg.get_type() == "MISSION_ITEM_INT"
                    and msg.seq == len(MISSION) - 1 and msg.get_srcSystem() == 1)
    finally:
        mavproxy.terminate()
        mavproxy.wait(timeout=10)
        v.close()
    assert tlog.stat().st_size > 0, (tmp_path / "mavproxy.out").read_text()
    return tlog, seen


def wait_logged(tlog, cond, timeout=10.0):
    """Until a message the log holds meets `cond`."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        log = mavutil.mavlink_connection(str(tlog))
        try:
            while (msg := log.recv_match()) is not None:
                if cond(msg):
                    return
        finally:
            log.close()
        time.sleep(0.2)
    raise AssertionError(f"not in {tlog} within {timeout} s")


def attitude_span_s(tlog):
    """First and last ATTITUDE time_boot_ms of the vehicle in `tlog`, s, read by pymavlink."""
    log = mavutil.mavlink_connection(str(tlog))
    stamps = []
    while (msg := log.recv_match(type="ATTITUDE")) is not None:
        if msg.get_srcSystem() == 1:
            stamps.append(msg.time_boot_ms / 1e3)
    return stamps[0], stamps[-1]


def vehicle_origin_lat(tlog):
    """The latitude of the vehicle's GPS_GLOBAL_ORIGIN in `tlog`, degrees, read by pymavlink."""
    log = mavutil.mavlink_connection(str(tlog))
    while (msg := log.recv_match(type="GPS_GLOBAL_ORIGIN")) is not None:
        if msg.get_srcSystem() == 1:
            return msg.latitude * 1e-7
    raise AssertionError("no GPS_GLOBAL_ORIGIN of the vehicle in the log")


class View:
    """`sitl view FILE ARGS...` until closed; `url` is the one it printed."""

    def __init__(self, bin_path, file, *args, env=None):
        self.port = free_port()
        self.proc = subprocess.Popen(
            [str(bin_path("sitl")), "view", str(file), "--web", f"127.0.0.1:{self.port}", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        line = self.proc.stdout.readline()
        self.url = f"http://127.0.0.1:{self.port}/"
        assert self.url in line, (line, self.proc.stderr.read() if self.proc.poll() is not None else "")

    def get(self, path=""):
        with urllib.request.urlopen(self.url + path, timeout=10) as r:
            return r.status, r.headers.get_content_type(), r.read()

    def json(self, path):
        status, kind, body = self.get(path)
        assert (status, kind) == (200, "application/json"), (path, status, kind)
        return json.loads(body)

    def close(self):
        self.proc.terminate()
        _, err = self.proc.communicate(timeout=10)
        return err


def test_a_flight_logged_by_mavproxy_replays_as_flown(bin_path, tmp_path):
    tlog, seen = fly_with_mavproxy_logging(bin_path, tmp_path)
    view = View(bin_path, tlog)
    try:
        session = view.json("session.json")
        frames = view.json("replay.json")
    finally:
        view.close()
    assert session["source"] == "replay" and session["title"] == str(tlog)
    assert [v["vehicle"] for v in session["vehicles"]] == [0]
    times = [f["t_s"] for f in frames]
    assert times == sorted(times) and len(set(times)) == len(times)
    # The frames span the vehicle's attitude records, on its own clock.
    first, last = attitude_span_s(tlog)
    assert abs(times[0] - first) <= 1.0 and abs(times[-1] - last) <= 0.05, (times[0], times[-1], first, last)
    assert times[0] <= seen["armed_s"] and times[-1] >= seen["end_s"] - 0.2
    # A log holds what the vehicle believed, drawn as the vehicle: no ghost, no plant.
    assert all(f["estimate"] is None and f["rotor_rad_s"] is None and f["wind_ned_m_s"] is None
               for f in frames)

    def at(t):
        return min(frames, key=lambda f: abs(f["t_s"] - t))

    # Mode and armed as flown, from the vehicle's first HEARTBEAT after the arm (1 a second) on,
    # in every frame: the companion's HEARTBEATs in the log (MAVProxy records what its clients
    # send) say nothing of the vehicle.
    flown = [f for f in frames if f["t_s"] >= seen["armed_s"] + 1.0]
    wrong = [(f["t_s"], f["mode"], f["armed"]) for f in flown
             if (f["mode"], f["armed"]) != ("GUIDED_NOGPS", True)]
    assert flown, frames[-1]
    assert not wrong, wrong[:10]
    assert not any(f["armed"] for f in frames if f["t_s"] < seen["armed_s"] - 0.2)
    # The climb: LOCAL_POSITION_NED's height, as the script saw it.
    ground = -at(seen["armed_s"])["truth"]["position_ned_m"][2]
    climbed = -at(seen["roll_s"])["truth"]["position_ned_m"][2]
    assert climbed - ground >= 2.0, (ground, climbed)
    assert abs(climbed - seen["climbed_m"]) <= 0.5, (climbed, seen["climbed_m"])
    # The roll: reached and held, with the target the vehicle reported.
    rolled = [f for f in frames if seen["roll_s"] + 1.5 <= f["t_s"] <= seen["end_s"]]
    assert len(rolled) >= 10, len(rolled)
    rolls = [f["truth"]["attitude_deg"][0] for f in rolled]
    assert all(abs(r - ROLL_DEG) <= 2 for r in rolls), rolls
    targets = [f["target_attitude_deg"] for f in rolled]
    assert all(t is not None and abs(t[0] - ROLL_DEG) <= 0.5 for t in targets), targets[:5]
    level = [f["truth"]["attitude_deg"][0] for f in frames if seen["armed_s"] <= f["t_s"] < seen["roll_s"]]
    assert max(abs(r) for r in level) < 3, max(level, key=abs)
    # The motors and the pack, from SERVO_OUTPUT_RAW and SYS_STATUS.
    assert all(1000 < p < 2000 for f in rolled for p in f["pwm_us"]), rolled[0]["pwm_us"]
    assert all(f["battery_v"] is not None and 9 < f["battery_v"] < 13 for f in rolled)
    assert math.isfinite(rolled[0]["battery_pct"])
    # The mission the vehicle sent when it was read back, about the origin its positions are
    # about (GPS_GLOBAL_ORIGIN, where its GPS put it): take-off over home, the waypoint
    # 40 m north of CMAC, RTL back over home.
    origin_lat = vehicle_origin_lat(tlog)
    north = (MISSION[2]["x"] * 1e-7 - origin_lat) * math.radians(1) * 6_378_100
    places = session["vehicles"][0]["plan"]["waypoints_ned_m"]
    expected = [[0, 0, -10], [north, 0, -12], [0, 0, -12]]
    assert len(places) == 3 and all(abs(a - b) <= 0.5 for p, q in zip(places, expected)
                                    for a, b in zip(p, q)), (places, expected)


def fake_xdg_open(bin_dir, record):
    """An `xdg-open` that does what a browser does with its argument: GETs it; writes the
    argument and the answer's status and content type to `record`."""
    bin_dir.mkdir()
    script = bin_dir / "xdg-open"
    script.write_text(f"""#!{sys.executable}
import sys, urllib.request
with urllib.request.urlopen(sys.argv[1], timeout=10) as r:
    answer = f"{{r.status}} {{r.headers.get_content_type()}}"
open({str(record)!r}, "w").write("\\n".join(sys.argv[1:] + [answer]) + "\\n")
""")
    script.chmod(0o755)


def scenario_csv(bin_path, tmp_path):
    run = tmp_path / "bench.csv"
    subprocess.run([str(bin_path("sitl")), "scenario", str(REPO / "scenarios" / "bench.toml"),
                    "--csv", str(run)], check=True, capture_output=True)
    return run


def csv_span_s(run):
    """First and last t_s of a scenario CSV."""
    rows = run.read_text().splitlines()[1:]
    return tuple(float(r.split(",", 1)[0]) for r in (rows[0], rows[-1]))


def wait_file(path, timeout=10.0):
    deadline = time.time() + timeout
    while not path.exists() or not path.read_text().endswith("\n"):
        assert time.time() < deadline, f"{path} not written within {timeout} s"
        time.sleep(0.05)
    return path.read_text().splitlines()


def test_open_hands_the_served_url_to_xdg_open(bin_path, tmp_path):
    run = scenario_csv(bin_path, tmp_path)
    record = tmp_path / "xdg-open.args"
    fake_xdg_open(tmp_path / "bin", record)
    env = dict(os.environ, PATH=f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}")
    view = View(bin_path, run, "--open", env=env)
    try:
        # One argument, the URL printed, which answered the page when xdg-open got it.
        assert wait_file(record) == [view.url, "200 text/html"]
        status, kind, page = view.get()
        assert (status, kind) == (200, "text/html") and b'id="hud-roll"' in page
        # The run's frames, its first sample to its last (a frame each 20 ms).
        frames = view.json("replay.json")
        first, last = csv_span_s(run)
        assert frames[0]["t_s"] == first and 0 <= last - frames[-1]["t_s"] < 0.02, (frames[-1], last)
    finally:
        err = view.close()
    assert "could not open a browser" not in err, err


def test_open_without_xdg_open_serves_and_names_the_url(bin_path, tmp_path):
    run = scenario_csv(bin_path, tmp_path)
    empty = tmp_path / "bin"
    empty.mkdir()
    view = View(bin_path, run, "--open", env=dict(os.environ, PATH=str(empty)))
    try:
        warning = view.proc.stderr.readline()
        assert "could not open a browser" in warning and f"open {view.url} yourself" in warning, warning
        assert view.get()[:2] == (200, "text/html")
        assert view.json("replay.json")
    finally:
        view.close()
    assert view.proc.returncode is not None


def test_a_failing_xdg_open_is_a_warning_naming_the_url(bin_path, tmp_path):
    # A machine with xdg-utils but no desktop: xdg-open exits 3, as it does finding no browser.
    run = scenario_csv(bin_path, tmp_path)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "xdg-open").write_text("#!/bin/sh\nexit 3\n")
    (bin_dir / "xdg-open").chmod(0o755)
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    view = View(bin_path, run, "--open", env=env)
    try:
        warning = view.proc.stderr.readline()
        assert "could not open a browser" in warning and f"open {view.url} yourself" in warning, warning
        assert view.get()[:2] == (200, "text/html")
    finally:
        view.close()

"""What a GCS reads, end to end (docs/autopilot-mavlink.md): `sitl serve` + `autopilot` on free
ports, with pymavlink and MAVProxy as a user would run them. Long texts arrive whole (MAVLink 2
STATUSTEXT chunks), worded as ArduCopter's; MAVProxy's `version` shows the firmware, version and
git hash; its fence view says no fence; AVAILABLE_MODES / CURRENT_MODE answer GCSs that ask."""

import os
import pathlib
import re
import subprocess
import sys
import time
import tomllib

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)

from conftest import REPO  # noqa: E402
from kestrel import Vehicle, command, set_param, wait_for  # noqa: E402

MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
         "POSHOLD": 16, "BRAKE": 17, "GUIDED_NOGPS": 20}


class Reassembly:
    """STATUSTEXTs put back together from id / chunk_seq as MAVLink 2 defines it: id 0 is a
    whole text; the chunks of one id end with one shorter than 50 bytes."""

    def __init__(self):
        self.texts, self.pending = [], {}

    def feed(self, s):
        if s.id == 0:
            self.texts.append(s.text)
            return
        chunks = self.pending.setdefault(s.id, {})
        chunks[s.chunk_seq] = s.text
        if len(s.text.encode()) < 50:
            assert sorted(chunks) == list(range(len(chunks))), f"chunk missing: {chunks}"
            self.texts.append("".join(chunks[k] for k in sorted(chunks)))
            del self.pending[s.id]

    def read(self, m, timeout):
        """Texts `wait_for` kept, then those arriving for `timeout` s."""
        for s in m.__dict__.pop("kestrel_texts", []):
            self.feed(s)
        deadline = time.time() + timeout
        while time.time() < deadline:
            s = m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
            if s is not None:
                self.feed(s)
        return self.texts


def git_hash():
    try:
        out = subprocess.run(["git", "rev-parse", "--short=8", "HEAD"], cwd=REPO,
                             capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip()


def test_refused_mode_arrives_whole_worded_as_arducopter(bin_path, tmp_path):
    # Seen: "mode 6 is not supported (STABILIZE 0, ALT_HOLD 2, " -- cut at 50 characters.
    # CIRCLE (7): an ArduCopter mode Kestrel does not fly.
    v = Vehicle(bin_path, tmp_path)
    try:
        m = v.gcs()
        ack = command(m, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 7)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_DENIED
        texts = Reassembly().read(m, 1.5)
        refusal = [t for t in texts if "CIRCLE" in t]
        assert refusal, texts
        t = refusal[0]
        assert t.startswith("Mode change to CIRCLE failed: "), t
        for name, number in MODES.items():
            assert f"{name} {number}" in t, t
        assert ".." not in t
        # The mode did not change.
        hb = wait_for(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 1)
        assert hb.custom_mode == 0
    finally:
        v.close()


def test_refused_parameter_range_in_words(bin_path, tmp_path):
    # Seen: "-5 is outside 1000..=8000 cdeg".
    v = Vehicle(bin_path, tmp_path)
    try:
        m = v.gcs()
        p = set_param(m, "ANGLE_MAX", -5)
        assert p is not None and p.param_value == 3000
        # 53 bytes: two chunks, whole once put back together.
        texts = [t for t in Reassembly().read(m, 1.5) if "ANGLE_MAX" in t]
        assert texts == ["Param ANGLE_MAX: -5 is out of range 1000 to 8000 cdeg"], texts
    finally:
        v.close()


def run_mavproxy(v, tmp_path, modules, script, settle):
    """MAVProxy on the vehicle's link, `script` typed on its stdin once it is connected;
    what it printed after `settle` s."""
    mavproxy = pathlib.Path(sys.executable).parent / "mavproxy.py"
    out_path = tmp_path / "mavproxy.out"
    out = open(out_path, "w")
    mp = subprocess.Popen(
        [sys.executable, str(mavproxy), "--master", f"udpout:127.0.0.1:{v.link_port}",
         "--state-basedir", str(tmp_path / "mavproxy"), "--default-modules", modules],
        stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, text=True,
    )
    try:
        deadline = time.time() + 20
        while "Received " not in out_path.read_text() and time.time() < deadline:
            time.sleep(0.1)
        assert "Received " in out_path.read_text(), out_path.read_text()
        before = len(out_path.read_text())
        for line in script:
            mp.stdin.write(line + "\n")
            mp.stdin.flush()
            time.sleep(0.3)
        time.sleep(settle)
        text = out_path.read_text()
        return text, text[before:]
    finally:
        mp.kill()
        mp.wait(timeout=10)
        out.close()


def test_mavproxy_version_fence_and_a_long_refusal(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path)
    try:
        text, after = run_mavproxy(v, tmp_path, "param,mode,misc,fence",
                                   ["version", "mode CIRCLE"], settle=2.0)
    finally:
        v.close()
    # No fence (seen: "fence breach" with no fence at all): MAVProxy's fence module reports
    # neither a fence nor a breach.
    assert "fence breach" not in text, text
    assert "fence present" not in text, text
    # `version`: the firmware name, version and git hash, and the frame, as ArduCopter's.
    with open(REPO / "Cargo.toml", "rb") as f:
        version = tomllib.load(f)["workspace"]["package"]["version"]
    firmware = [line for line in after.splitlines() if f"AP: Kestrel V{version}" in line]
    assert firmware, after
    if git_hash():
        # The commit the binary was built from: this one or an earlier one of this history
        # (a commit made since the last build is not in the binary yet).
        built = re.search(rf"Kestrel V{re.escape(version)} \(([0-9a-f]{{8}})\)$", firmware[0])
        assert built, firmware
        assert subprocess.run(["git", "merge-base", "--is-ancestor", built.group(1), "HEAD"],
                              cwd=REPO).returncode == 0, firmware
    assert "AP: Frame: QUAD/X" in after, after
    # The refusal, put back together by MAVProxy's chunk logic.
    refusal = [line for line in after.splitlines() if "Mode change to CIRCLE failed" in line]
    assert refusal, after
    assert "GUIDED_NOGPS 20" in refusal[0], refusal


def test_available_modes_and_current_mode(bin_path, tmp_path):
    v = Vehicle(bin_path, tmp_path)
    try:
        # pymavlink's default dialect here is "all", which has the standard-modes messages
        # (its ardupilotmega lacks them).
        m = v.gcs()
        m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                435, 0, 0, 0, 0, 0, 0)  # param2 0: every mode
        seen = {}
        deadline = time.time() + 3
        while time.time() < deadline and len(seen) < len(MODES):
            a = m.recv_match(type="AVAILABLE_MODES", blocking=True, timeout=0.2)
            if a is not None:
                seen[a.mode_index] = a
        listed = {a.mode_name: a.custom_mode for a in seen.values()}
        assert listed == MODES, listed
        assert {a.number_modes for a in seen.values()} == {len(MODES)}
        assert sorted(seen) == list(range(1, len(MODES) + 1))
        # CURRENT_MODE follows a mode change.
        ack = command(m, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 2)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        c = wait_for(m, "CURRENT_MODE", lambda c: c.custom_mode == 2, timeout=3)
        assert c is not None and c.intended_custom_mode == 2
        assert c.standard_mode == mavutil.mavlink.MAV_STANDARD_MODE_ALTITUDE_HOLD
    finally:
        v.close()

"""Start-up handshake between the recorder and the lockstep graph, under CPU load.

The lockstep plant starts t = 0 only when the recorder subscribes joint_states, and the
recorder subscribes joint_states only once every loop publisher it has discovered is matched
(or, in a lockstep graph, until the servo, player and plant publishers all exist). These tests
start the player late and load both cores, which is what made the recorder give up after
2 s and the run begin before /flexlink/command was matched ('topic /flexlink/command is
missing' in the bag).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexlink_ros.bags import read_recording, read_topics
from flexlink_ros.params import default_params_path
from flexlink_ros.simulation import min_jerk

pytestmark = pytest.mark.ros

SIM = ["--ros-args", "-p", "use_sim_time:=true"]
#: What the recorder logs when its idle wait ends with no lockstep graph in sight.
GAVE_UP = "recording /flexlink/joint_states anyway"
READY_WAIT_S = 30.0   # for the recorder's start-up and 2 s idle wait under both cores' load
BURN = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end: pass\n"


def node(name: str, *args: str) -> list[str]:
    return [sys.executable, "-m", f"flexlink_ros.nodes.{name}", *args]


def cpu_load(seconds: float, n: int = 2) -> list[subprocess.Popen]:
    """``n`` busy loops (one per core) that end by themselves after ``seconds``."""
    return [subprocess.Popen([sys.executable, "-c", BURN.format(s=seconds)],
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL) for _ in range(n)]


def trajectory_file(tmp_path: Path, target: float, duration: float) -> Path:
    theta_c = min_jerk(target, 1.0, duration)
    path = tmp_path / "traj.json"
    path.write_text(json.dumps({"t": (np.arange(theta_c.size) * 0.02).tolist(),
                                "theta_c": theta_c.tolist()}))
    return path


@pytest.mark.parametrize("late", ["player", "recorder_first_alone"])
def test_late_player_under_load_is_recorded_from_t0(spawn, tmp_path, late):
    """Player started 2.6 s after the recorder (longer than the old 2 s give-up), both cores
    busy, the player stopped the moment the plant finishes: every command from t = 0 is in
    the bag."""
    duration = 2.0
    traj = trajectory_file(tmp_path, math.radians(30), duration)
    bag = tmp_path / "bag"
    burners = cpu_load(25.0)
    try:
        rec = spawn(node("recorder", "--output", str(bag), "--params-file",
                         str(default_params_path()), "--ros-args", "-r", "__ns:=/flexlink",
                         "-p", "use_sim_time:=true"))
        if late == "recorder_first_alone":
            # the recorder sees no graph at all for longer than its idle wait, then the graph:
            # waited for, not assumed from a fixed sleep (a 2.6 s sleep left 0.6-0.9 s between
            # the end of its idle wait and the plant's start; a recorder slower to start than
            # that sees the graph first and just waits for it: the other parameter's case)
            deadline = time.monotonic() + READY_WAIT_S
            while GAVE_UP not in Path(rec.stderr_path).read_text():
                assert rec.poll() is None and time.monotonic() < deadline, spawn.output(rec)
                time.sleep(0.05)
        plant = spawn(node("plant", *SIM, "-p", f"duration:={duration}",
                           "-p", "wait_for_observers:=1"))
        servo = spawn(node("servo", *SIM))
        time.sleep(2.6)
        player = spawn(node("player", *SIM, "-p", f"trajectory_file:={traj}",
                            "-p", "autostart:=true"))
        try:
            assert plant.wait(timeout=60) == 0, spawn.output(plant)
        finally:
            # no grace: what the recorder has not matched by now is lost with the writers
            for proc in (player, servo):
                spawn.stop(proc)
        time.sleep(0.5)
        assert spawn.stop(rec) == 0, spawn.output(rec)
    finally:
        for b in burners:
            b.kill()
            b.wait()
    topics = read_topics(bag)
    for name in ("/flexlink/command", "/flexlink/joint_states", "/flexlink/effort_command",
                 "/clock"):
        assert name in topics, (name, sorted(topics), spawn.output(rec))
    log = Path(rec.stderr_path).read_text()
    if late == "recorder_first_alone":
        # it had given up waiting and subscribed joint_states with no graph in sight; when the
        # graph appeared it withdrew that subscription unless every loop publisher was matched
        # already (discovery is often that quick): either way the bag must be whole from t = 0
        assert GAVE_UP in log, log
    recording = read_recording(bag)
    n = int(round(duration * 50)) + 1
    assert len(recording) == n, spawn.output(rec)
    assert all(v == 0 for v in recording.meta["filled"].values()), recording.meta
    assert recording.t[0] == pytest.approx(0.0)

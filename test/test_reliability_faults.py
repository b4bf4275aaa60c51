"""Faults over real DDS: the plant killed, the player restarted mid-trajectory, the servo
restarted (the lockstep resumes). The servo killed -> watchdog case is
test_nodes_graph.py::test_watchdog_zeroes_torque_within_100ms_after_servo_is_killed.
"""
from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import numpy as np
import pytest

from flexlink_ros.simulation import min_jerk

pytestmark = pytest.mark.ros
pytest.importorskip("rclpy")

from test_nodes_graph import Collector, node_cmd, stamp  # noqa: E402

FAULTS_SURVIVED: list[str] = []


def slow_trajectory(tmp_path: Path, seconds: float = 60.0) -> tuple[Path, float]:
    theta = min_jerk(math.pi / 2, seconds, seconds)
    path = tmp_path / "slow.json"
    path.write_text(json.dumps({"t": [k / 50 for k in range(theta.size)],
                                "theta_c": theta.tolist()}))
    return path, float(np.max(np.abs(np.diff(theta))))


def kill(proc) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def test_plant_killed_servo_and_player_keep_running_and_report_it(spawn, ros_context,
                                                                  tmp_path):
    traj, _ = slow_trajectory(tmp_path)
    col = Collector()
    plant = spawn(node_cmd("plant", "-p", "wait_for_observers:=1"))
    servo = spawn(node_cmd("servo"))
    player = spawn(node_cmd("player", "-p", f"trajectory_file:={traj}", "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["effort_command"]) > 100, 60), spawn.output(plant)
    kill(plant)
    col.spin(2.0)
    col.close()
    spawn.clean_shared_memory()
    assert servo.poll() is None and player.poll() is None, spawn.output(servo)
    servo_log = Path(servo.stderr_path).read_text()
    player_log = Path(player.stderr_path).read_text()
    assert "input lost: no message on /flexlink/joint_states" in servo_log, servo_log
    assert "input lost: no message on /clock" in player_log, player_log
    FAULTS_SURVIVED.append("plant SIGKILLed: servo and player up, loss reported")


@pytest.mark.xfail(strict=False, reason="known race (issue #9, open): a restarted player whose "
                   "first /clock arrives before any joint_states sample holds 0 rad instead of "
                   "the hub angle; seen in about 1 of 3 loaded fresh-clone runs")
def test_player_restarted_mid_trajectory_holds_the_hub_angle(spawn, ros_context, tmp_path):
    """The restarted player cannot see the dead player's last command (its transient-local
    history died with it), so it holds the hub's measured angle: theta_c then equals the hub
    angle (no torque kick) and, from there, never moves by more than one sample step."""
    traj, max_step = slow_trajectory(tmp_path)
    col = Collector()
    plant = spawn(node_cmd("plant", "-p", "wait_for_observers:=1", "-p", "lockstep_timeout:=0.3"))
    servo = spawn(node_cmd("servo"))
    player = spawn(node_cmd("player", "-p", f"trajectory_file:={traj}", "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["command"]) > 500, 60), spawn.output(plant)
    kill(player)
    n_before = len(col.raw["command"])
    col.spin(0.8)
    again = spawn(node_cmd("player", "-p", f"trajectory_file:={traj}", "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["command"]) > n_before + 200, 60), \
        spawn.output(again)
    cmds = col.messages("command")
    js = col.messages("joint_states")
    col.close()
    spawn.clean_shared_memory()
    old, new = cmds[:n_before], cmds[n_before:]
    assert new, "the restarted player sent nothing"
    first = new[0]
    hub = {stamp(m): m.position[0] for m in js}
    # the first command held is the hub angle the plant measured just before it
    earlier = [t for t in hub if t <= stamp(first)]
    assert earlier, "no joint_states before the restarted player's first command"
    assert first.position[0] == pytest.approx(hub[max(earlier)], abs=1e-12)
    values = np.array([m.position[0] for m in new])
    assert np.all(np.abs(np.diff(values)) <= max_step + 1e-12)
    jump = abs(first.position[0] - old[-1].position[0])
    log = Path(again.stderr_path).read_text()
    assert "joined a running loop" in log, log
    assert plant.poll() is None and servo.poll() is None
    print(f"\nplayer restart: theta_c moved {jump:.3g} rad across the restart (old last -> hub "
          f"angle held), one sample step is {max_step:.3g} rad")
    FAULTS_SURVIVED.append(f"player restarted: held hub angle, restart offset {jump:.2g} rad")


def test_servo_restarted_rejoins_and_the_lockstep_resumes(spawn, ros_context, tmp_path):
    traj, _ = slow_trajectory(tmp_path)
    col = Collector()
    plant = spawn(node_cmd("plant", "-p", "wait_for_observers:=1", "-p", "lockstep_timeout:=0.3"))
    servo = spawn(node_cmd("servo"))
    player = spawn(node_cmd("player", "-p", f"trajectory_file:={traj}", "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["effort_command"]) > 200, 60), spawn.output(plant)
    kill(servo)
    col.spin(1.0)
    n_efforts = len(col.raw["effort_command"])
    servo2 = spawn(node_cmd("servo"))
    assert col.spin_until(lambda: len(col.raw["effort_command"]) > n_efforts + 300, 60), \
        spawn.output(plant)
    col.close()
    spawn.clean_shared_memory()
    log = Path(plant.stderr_path).read_text()
    assert "running on in real time" in log and "lockstep resumed" in log, log
    assert plant.poll() is None and player.poll() is None and servo2.poll() is None
    FAULTS_SURVIVED.append("servo SIGKILLed and restarted: lockstep resumed")


def test_zz_report_faults_survived():
    print(f"\nfaults survived: {len(FAULTS_SURVIVED)}: " + "; ".join(FAULTS_SURVIVED))

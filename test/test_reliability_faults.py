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

from test_nodes_graph import LOOP_WITH_STATE, Collector, node_cmd, stamp  # noqa: E402

FAULTS_SURVIVED: list[str] = []


def slow_trajectory(tmp_path: Path, seconds: float = 60.0) -> tuple[Path, float]:
    theta = min_jerk(math.pi / 2, seconds, seconds)
    path = tmp_path / "slow.json"
    path.write_text(json.dumps({"t": [k / 50 for k in range(theta.size)],
                                "theta_c": theta.tolist()}))
    return path, float(np.max(np.abs(np.diff(theta))))


def start_loop(spawn, traj: Path, topic: str, count: int, *plant_args: str):
    """A lockstep plant, servo and player (playing ``traj``) observed by a Collector, run
    until the Collector has ``count`` messages on ``topic``; returns (col, plant, servo,
    player)."""
    col = Collector(expect=LOOP_WITH_STATE)
    plant = spawn(node_cmd("plant", "-p", "wait_for_observers:=1", *plant_args))
    servo = spawn(node_cmd("servo"))
    player = spawn(node_cmd("player", "-p", f"trajectory_file:={traj}", "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw[topic]) > count, 60), spawn.output(plant)
    return col, plant, servo, player


def kill(proc) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def test_plant_killed_servo_and_player_keep_running_and_report_it(spawn, ros_context,
                                                                  tmp_path):
    traj, _ = slow_trajectory(tmp_path)
    col, plant, servo, player = start_loop(spawn, traj, "effort_command", 100)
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


def test_player_restarted_mid_trajectory_continues_without_a_jump(spawn, ros_context,
                                                                   tmp_path):
    """The restarted player cannot see the dead player's last command (its transient-local
    history died with it), so it asks the servo for its last setpoint and holds it: theta_c
    moves by at most one sample step across the restart, and not at all from there (the
    trajectory, which starts at 0 rad, would jump: it is refused)."""
    traj, max_step = slow_trajectory(tmp_path)
    col, plant, servo, player = start_loop(spawn, traj, "command", 500,
                                           "-p", "lockstep_timeout:=0.3")
    kill(player)
    col.spin(0.8)   # what the dead player sent is taken first (a loaded collector lags)
    n_before = len(col.raw["command"])
    n_efforts = len(col.raw["effort_command"])
    again = spawn(node_cmd("player", "-p", f"trajectory_file:={traj}", "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["command"]) > n_before + 200, 60), \
        spawn.output(again)
    cmds = col.messages("command")
    col.close()
    spawn.clean_shared_memory()
    old, new = cmds[:n_before], cmds[n_before:]
    assert new, "the restarted player sent nothing"
    values = np.array([m.position[0] for m in new])
    jump = abs(values[0] - old[-1].position[0])
    # the servo's last setpoint is the old player's last or last-but-one command
    assert jump <= max_step + 1e-12, (jump, max_step)
    assert np.all(values == values[0])
    assert len(col.raw["effort_command"]) > n_efforts, "the lockstep did not resume"
    log = Path(again.stderr_path).read_text()
    assert "joined a running loop: holding the servo's last setpoint" in log, log
    assert "would jump" in log, log
    assert plant.poll() is None and servo.poll() is None
    print(f"\nplayer restart: theta_c moved {jump:.3g} rad across the restart, one sample "
          f"step is {max_step:.3g} rad")
    FAULTS_SURVIVED.append(f"player restarted: servo setpoint held, jump {jump:.2g} rad "
                           f"(one step {max_step:.2g} rad)")


def test_player_restarted_in_real_time_continues_without_a_jump(spawn, ros_context, tmp_path):
    """Real time, like hardware: the restarted player hears the running servo's setpoints
    before its first command and holds the newest, so theta_c does not jump back to the
    trajectory's start."""
    traj, max_step = slow_trajectory(tmp_path, 10.0)
    rt = ("-p", "mode:=realtime")
    col = Collector()
    spawn(node_cmd("plant", *rt))
    servo = spawn(node_cmd("servo", *rt))
    player = spawn(node_cmd("player", *rt, "-p", f"trajectory_file:={traj}",
                            "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["command"]) > 150, 60), spawn.output(player)
    kill(player)
    col.spin(0.5)   # what the dead player sent is taken first (a loaded collector lags)
    n_before = len(col.raw["command"])
    again = spawn(node_cmd("player", *rt, "-p", f"trajectory_file:={traj}",
                           "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["command"]) > n_before + 50, 60), \
        spawn.output(again)
    cmds = col.messages("command")
    col.close()
    spawn.clean_shared_memory()
    old, new = cmds[:n_before], cmds[n_before:]
    jump = abs(new[0].position[0] - old[-1].position[0])
    # the servo's setpoint is the newest command it had when it last ran: at most one step old
    assert jump <= max_step + 1e-12, (jump, max_step, old[-1].position[0])
    assert old[-1].position[0] > 10 * max_step   # mid-move: a jump back would show
    log = Path(again.stderr_path).read_text()
    assert "joined a running loop: holding the servo's last setpoint" in log, log
    assert servo.poll() is None
    FAULTS_SURVIVED.append(f"player restarted in real time: jump {jump:.2g} rad")


def test_restarted_player_without_a_servo_holds_the_hub_angle(spawn, ros_context, tmp_path):
    """No servo setpoint to continue from (the servo died too): after REJOIN_PATIENCE_S the
    restarted player holds the hub's measured angle, the latest the plant published."""
    from flexlink_ros.nodes.player import REJOIN_PATIENCE_S
    traj, _ = slow_trajectory(tmp_path)
    col, plant, servo, player = start_loop(spawn, traj, "command", 300,
                                           "-p", "lockstep_timeout:=0.3")
    kill(player)
    kill(servo)
    col.spin(1.0)   # the plant runs on in real time, the watchdog zeroes the torque
    n_before = len(col.raw["command"])
    again = spawn(node_cmd("player", "-p", f"trajectory_file:={traj}", "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["command"]) > n_before + 20,
                          REJOIN_PATIENCE_S + 30), spawn.output(again)
    cmds = col.messages("command")[n_before:]
    js = col.messages("joint_states")
    col.close()
    spawn.clean_shared_memory()
    hub = {stamp(m): m.position[0] for m in js}
    log = Path(again.stderr_path).read_text()
    assert "joined a running loop: holding the hub's measured angle" in log, log
    held = cmds[0].position[0]
    # the hub at rest under zero torque: the held angle is one the plant measured after the
    # restart, and every later command holds it
    assert any(abs(held - v) <= 1e-12 for t, v in hub.items() if t <= stamp(cmds[0])), held
    assert all(m.position[0] == held for m in cmds)
    assert plant.poll() is None
    FAULTS_SURVIVED.append("player and servo killed, player restarted: hub angle held")


def test_servo_restarted_rejoins_and_the_lockstep_resumes(spawn, ros_context, tmp_path):
    traj, _ = slow_trajectory(tmp_path)
    col, plant, servo, player = start_loop(spawn, traj, "effort_command", 200,
                                           "-p", "lockstep_timeout:=0.3")
    kill(servo)
    col.spin(1.0)
    servo2 = spawn(node_cmd("servo"))
    plant_log = Path(plant.stderr_path)
    assert col.spin_until(lambda: "lockstep resumed" in plant_log.read_text(), 60), \
        spawn.output(plant)
    # and it goes on: 100 more ticks answered in lockstep after the resumption
    n_efforts = len(col.raw["effort_command"])
    assert col.spin_until(lambda: len(col.raw["effort_command"]) > n_efforts + 100, 60), \
        spawn.output(plant)
    col.close()
    spawn.clean_shared_memory()
    log = plant_log.read_text()
    assert "running on in real time" in log and "lockstep resumed" in log, log
    assert plant.poll() is None and player.poll() is None and servo2.poll() is None
    FAULTS_SURVIVED.append("servo SIGKILLed and restarted: lockstep resumed")


def test_plant_restarted_servo_and_player_follow_its_new_clock(spawn, ros_context, tmp_path):
    """A new plant process starts its clock at 0 again: the servo (by the writer's sequence
    numbers starting over) and the player (the clock went back) follow it, and the lockstep
    runs again from t = 0 with every tick answered."""
    traj, _ = slow_trajectory(tmp_path)
    col, plant, servo, player = start_loop(spawn, traj, "effort_command", 100,
                                           "-p", "lockstep_timeout:=0.3")
    kill(plant)
    col.spin(1.0)
    n_js, n_eff = len(col.raw["joint_states"]), len(col.raw["effort_command"])
    plant2 = spawn(node_cmd("plant", "-p", "wait_for_observers:=1", "-p", "lockstep_timeout:=5.0"))
    assert col.spin_until(lambda: len(col.raw["effort_command"]) > n_eff + 200, 60), \
        spawn.output(plant2)
    js = [stamp(m) for m in col.messages("joint_states")[n_js:]]
    eff = [stamp(m) for m in col.messages("effort_command")[n_eff:]]
    col.close()
    spawn.clean_shared_memory()
    # the new plant's run from t = 0, tick by tick, each tick answered by the old servo
    assert js[:200] == [k * 20_000_000 for k in range(200)]
    assert eff[:200] == js[:200]
    log = Path(servo.stderr_path).read_text()
    assert "started over" in log, log
    assert "running on in real time" not in Path(plant2.stderr_path).read_text()
    assert servo.poll() is None and player.poll() is None and plant2.poll() is None
    FAULTS_SURVIVED.append("plant SIGKILLed and restarted: servo and player followed its clock")


def test_zz_report_faults_survived():
    print(f"\nfaults survived: {len(FAULTS_SURVIVED)}: " + "; ".join(FAULTS_SURVIVED))

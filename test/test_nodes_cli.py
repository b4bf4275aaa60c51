"""The command lines of the nodes and of bringup: help, bad input, config/ros_params.yaml."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent


def run(*argv, env=None, timeout=60):
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL, env=env)


def test_bringup_help_tells_about_the_discovery_range():
    for argv in (["-m", "flexlink_ros.nodes.bringup", "--help"],
                 ["-m", "flexlink_ros.cli.main", "bringup", "--help"]):
        out = run(*argv)
        assert out.returncode == 0, out.stderr
        text = " ".join(out.stdout.split())
        assert "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in text
        assert "unless your environment already sets ROS_AUTOMATIC_DISCOVERY_RANGE" in text
        for option in ("--single-process", "--record", "--with-optimizer", "--trajectory-file",
                       "--duration", "--realtime"):
            assert option in text


@pytest.mark.parametrize("argv,match", [
    (["--params", "/nonexistent/p.yaml"], "/nonexistent/p.yaml: file not found"),
    (["--trajectory-file", "/nonexistent/t.json"], "/nonexistent/t.json: trajectory file not found"),
    (["--duration", "-1"], "--duration"),
    (["--tf", "0"], "--tf"),
])
def test_bringup_bad_input_is_one_line_and_exit_2(argv, match, capsys):
    from flexlink_ros.cli.main import main as flexlink
    from flexlink_ros.nodes.bringup import main as bringup
    assert bringup(argv) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1, err
    assert flexlink(["bringup", *argv]) == 2
    assert match in capsys.readouterr().err


def test_bad_parameter_file_in_params_file(tmp_path, capsys):
    from flexlink_ros.nodes.bringup import main as bringup
    bad = tmp_path / "bad.yaml"
    bad.write_text((REPO / "config" / "testbed.yaml").read_text().replace(
        "kp: 1.2579", "kp: -1.0"))
    assert bringup(["--params", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "servo.kp" in err


def test_node_help_lists_its_parameters():
    out = run("-m", "flexlink_ros.nodes.plant", "--help")
    assert out.returncode == 0
    for name in ("watchdog_timeout", "sensor_rate", "lockstep_timeout", "publish_state"):
        assert name in out.stdout
    out = run("-m", "flexlink_ros.nodes.servo", "-h")
    assert out.returncode == 0 and "kp" in out.stdout and "params file servo.kp" in out.stdout


@pytest.mark.ros
@pytest.mark.parametrize("node,ros_args,match", [
    ("servo", ["-p", "params_file:=/nonexistent/x.yaml"], "/nonexistent/x.yaml: file not found"),
    ("servo", ["-p", "kp:=-2.0"], "kp"),
    ("servo", ["-p", "rate:=100.0"], "lockstep"),
    ("plant", ["-p", "mode:=fast"], "mode must be one of lockstep, realtime"),
    ("plant", ["-p", "sensor_rate:=75.0"], "whole multiple"),
    ("player", ["-p", "trajectory_file:=/nonexistent/t.csv"], "/nonexistent/t.csv"),
])
def test_node_with_bad_parameters_exits_2_with_the_reason(ros_domain_id, node, ros_args, match,
                                                         capsys):
    import importlib
    main = importlib.import_module(f"flexlink_ros.nodes.{node}").main
    assert main(["--ros-args", *ros_args]) == 2
    assert match in capsys.readouterr().err


def test_ros_params_yaml_names_real_parameters_with_valid_values():
    from flexlink_ros.nodes import plant, player, servo
    doc = yaml.safe_load((REPO / "config" / "ros_params.yaml").read_text())
    assert set(doc) == {"/**/plant", "/**/servo", "/**/player", "/**/optimizer", "/**/recorder"}
    for key, module in (("/**/plant", plant), ("/**/servo", servo), ("/**/player", player)):
        specs = {s.name: s for s in module.PARAMETERS}
        values = doc[key]["ros__parameters"]
        for name, value in values.items():
            if name == "use_sim_time":
                assert value is True
                continue
            assert name in specs, f"{key}: no parameter {name}"
            default = specs[name].default
            assert callable(default) or type(value) is type(default), (key, name)
            assert specs[name].check(value) == "", (key, name, value)


def test_trajectory_message_checks():
    pytest.importorskip("trajectory_msgs")
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from flexlink_ros.loop.cores import BadMessage
    from flexlink_ros.nodes.player import trajectory_message_samples

    def msg(names, points):
        m = JointTrajectory(joint_names=names)
        for k, (pos, vel) in enumerate(points):
            p = JointTrajectoryPoint(positions=pos, velocities=vel)
            p.time_from_start = Duration(sec=0, nanosec=20_000_000 * k)
            m.points.append(p)
        return m
    t, pos, vel = trajectory_message_samples(msg(["hub"], [([0.0], [1.0]), ([0.02], [1.0])]))
    assert t == [0.0, 0.02] and pos == [0.0, 0.02] and vel == [1.0, 1.0]
    t, pos, vel = trajectory_message_samples(msg(["x", "hub"], [([9.0, 0.1], [])]))
    assert pos == [0.1] and vel is None
    for bad, match in ((msg(["arm"], [([0.0], [])]), "do not include 'hub'"),
                       (msg(["hub"], []), "no points"),
                       (msg(["hub", "hub"], [([0.0, 0.0], [])]), "duplicate"),
                       (msg(["hub"], [([0.0, 1.0], [])]), "2 positions for 1 joints"),
                       (msg(["hub"], [([0.0], [1.0, 2.0])]), "2 velocities")):
        with pytest.raises(BadMessage, match=match):
            trajectory_message_samples(bad)


def test_shutdown_guard_returns_when_dds_deletion_hangs():
    pytest.importorskip("rclpy")
    import threading
    import time

    from flexlink_ros.nodes import common

    class StuckNode:  # stands for a participant deletion that never returns
        def destroy_node(self):
            threading.Event().wait()
    before = len(common.SHUTDOWN_HUNG)
    start = time.monotonic()
    assert common.shutdown_rclpy([StuckNode()], timeout_s=0.2) is False
    assert time.monotonic() - start < 2.0
    assert len(common.SHUTDOWN_HUNG) == before + 1
    del common.SHUTDOWN_HUNG[before:]

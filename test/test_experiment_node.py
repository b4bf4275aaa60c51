"""The optimizer node's ~/design_experiment over real DDS: parameters, Trigger, the topic."""
from __future__ import annotations

import json
import sys

import pytest

pytest.importorskip("rclpy", reason="the ROS wheels are not installed")

from flexlink_ros.contract import DESIGN_EXPERIMENT, NAMESPACE, TRAJECTORY  # noqa: E402

from ros_service_client import ServiceClient  # noqa: E402

pytestmark = pytest.mark.ros

SERVICE = f"{NAMESPACE}/{DESIGN_EXPERIMENT}"
NODE = f"{NAMESPACE}/optimizer"
# a small experiment (2 s, 4 rate intervals, one descent step): a few seconds to design
SMALL = ("experiment_duration:=2.0", "experiment_intervals:=4", "experiment_max_iterations:=1",
         "experiment_hypotheses:=stiction", "start_from:=parameter", "start:=0.25")


@pytest.fixture
def client(ros_context):
    c = ServiceClient("experiment_test_client", SERVICE, NODE, TRAJECTORY.full_name())
    c.subscribe()
    yield c
    c.destroy()


def start_optimizer(spawn, client, result_file, settings):
    """The optimizer node with the given experiment settings, once its services answer."""
    argv = [sys.executable, "-m", "flexlink_ros.nodes.optimizer", "--ros-args",
            "-p", f"result_file:={result_file}"]
    for p in settings:
        argv += ["-p", p]
    proc = spawn(argv)
    client.wait()
    return proc


def test_design_experiment_service(spawn, client, tmp_path):
    result_file = tmp_path / "experiment.json"
    proc = start_optimizer(spawn, client, result_file, SMALL)

    # bad parameters: refused with the reason, nothing changes
    (r,) = client.set(experiment_criterion="bogus")
    assert not r.successful and "criterion" in r.reason
    (r,) = client.set(experiment_report=str(tmp_path / "missing.json"))
    assert not r.successful and "experiment_report" in r.reason and "not found" in r.reason
    (r,) = client.set(experiment_duration=0.5)     # outside the descriptor's range
    assert not r.successful

    # the design: published on the trajectory topic, written, answered
    resp = client.call_trigger()
    assert resp.success, resp.message + spawn.output(proc)
    info = json.loads(resp.message)
    assert info["criterion_name"] == "discrimination"
    assert info["hypotheses"] == ["nominal", "stiction"]
    assert info["published"] == TRAJECTORY.full_name() and info["points"] == 101
    assert info["criterion"] >= info["best_comparison_criterion"]
    assert {"step90", "minjerk45", "prbs", "chirp"} <= set(info["comparisons"])
    assert info["start_rad"] == pytest.approx(0.25)
    assert client.spin_until(lambda: client.trajectories), spawn.output(proc)
    msg = client.trajectories[-1]
    saved = json.loads(result_file.read_text())
    assert saved["model"] == "experiment" and saved["criterion"]["feasible"]
    assert list(msg.joint_names) == ["hub"] and len(msg.points) == 101
    assert [p.positions[0] for p in msg.points] == pytest.approx(saved["theta_c"], abs=1e-12)
    assert msg.points[0].positions[0] == pytest.approx(0.25, abs=1e-12)   # starts at start

    # a failed design: success=false with a one-line reason, nothing published, node alive
    n_before = len(client.trajectories)
    (r,) = client.set(experiment_parameters="actuator.viscous")   # one at a time: accepted
    assert r.successful
    resp = client.call_trigger()
    assert not resp.success and "only with experiment_criterion d-optimal" in resp.message
    assert all(r.successful for r in client.set(experiment_criterion="d-optimal",
                                                experiment_parameters="no.such_field"))
    resp = client.call_trigger()
    assert not resp.success and "no.such_field" in resp.message and "\n" not in resp.message
    bad_report = tmp_path / "report.json"
    bad_report.write_text("{not json")
    assert all(r.successful for r in client.set(
        experiment_criterion="discrimination", experiment_parameters="",
        experiment_hypotheses="", experiment_report=str(bad_report)))
    resp = client.call_trigger()
    assert not resp.success and "report.json" in resp.message and "JSON" in resp.message
    assert not client.spin_until(lambda: len(client.trajectories) > n_before, timeout=0.5)

    # d-optimal on the model: the predicted relative standard errors come back
    assert all(r.successful for r in client.set(
        experiment_report="", experiment_criterion="d-optimal",
        experiment_parameters="actuator.viscous,link.structural_damping"))
    resp = client.call_trigger()
    assert resp.success, resp.message
    info = json.loads(resp.message)
    assert set(info["predicted_relative_stderr"]) == {"actuator.viscous",
                                                       "link.structural_damping"}
    assert all(0 < v < 1 for v in info["predicted_relative_stderr"].values())
    assert proc.poll() is None

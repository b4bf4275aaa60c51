"""The optimizer node's ~/design_experiment with the detection criterion and the recordings
already made (experiment_after_standard, experiment_prior_bags), over real DDS (plain rclpy:
a SetParameters client and a Trigger call); the same hypotheses and prior as the CLI."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="the ROS wheels are not installed")

from flexlink_ros.contract import DESIGN_EXPERIMENT, NAMESPACE, TRAJECTORY  # noqa: E402

from ros_service_client import ServiceClient  # noqa: E402
from test_experiment_node import start_optimizer  # noqa: E402

pytestmark = pytest.mark.ros

SERVICE = f"{NAMESPACE}/{DESIGN_EXPERIMENT}"
NODE = f"{NAMESPACE}/optimizer"
# a small experiment (2 s, 4 rate intervals, one descent step): seconds to design
SMALL = ("experiment_duration:=2.0", "experiment_intervals:=4", "experiment_max_iterations:=1",
         "experiment_hypotheses:=stiction", "start_from:=parameter", "start:=0.0",
         "publish:=false")


def _bag(path, theta0: float = 0.3):
    """A 2 s recorded 45 deg minimum-jerk move from theta0 (the bag writer of the recorder)."""
    from flexlink_ros.bags import write_bag_from_sim
    from flexlink_ros.params import testbed_params
    from flexlink_ros.simulation import min_jerk, simulate
    P = testbed_params()
    cmd = theta0 + min_jerk(math.pi / 4, 1.5, 2.0, P.servo.rate)
    res = simulate(P, cmd, 2.0)
    return write_bag_from_sim(res, path, P), cmd


@pytest.fixture
def client(ros_context):
    c = ServiceClient("experiment_prior_test_client", SERVICE, NODE, TRAJECTORY.full_name())
    yield c
    c.destroy()


def _describe(client, names):
    from rcl_interfaces.srv import DescribeParameters
    cli = client.node.create_client(DescribeParameters, f"{NODE}/describe_parameters")
    assert cli.wait_for_service(timeout_sec=30.0)
    return client.call(cli, DescribeParameters.Request(names=names), 30.0).descriptors


def test_detection_and_prior_bags_through_the_service(spawn, client, tmp_path):
    bag, cmd = _bag(tmp_path / "prior_bag")
    result_file = tmp_path / "experiment.json"
    proc = start_optimizer(spawn, client, result_file, SMALL)

    (crit, after, bags) = _describe(client, ["experiment_criterion",
                                             "experiment_after_standard",
                                             "experiment_prior_bags"])
    assert "detection" in crit.additional_constraints and "detection" in crit.description
    assert "standard" in after.description and "bags" in bags.description

    # a bag that does not exist: refused when set, with the name
    (r,) = client.set(experiment_prior_bags=f"{tmp_path / 'nope'}")
    assert not r.successful and "experiment_prior_bags" in r.reason and "nope" in r.reason

    # detection, after the standard three and the bag: four prior recordings, the library
    # effect at its undecided magnitude, as a family over the magnitude prior
    assert all(r.successful for r in client.set(experiment_criterion="detection",
                                                experiment_after_standard=True,
                                                experiment_prior_bags=str(bag)))
    resp = client.call_trigger()
    assert resp.success, resp.message + spawn.output(proc)
    info = json.loads(resp.message)
    assert info["criterion_name"] == "detection" and info["prior_recordings"] == 4
    assert set(info["detection_probability"]) == {"stiction"}
    assert 0.0 <= info["detection_probability"]["stiction"] <= 1.0
    assert info["hypotheses"] == ["nominal", "stiction"]
    saved = json.loads(result_file.read_text())
    assert saved["criterion"]["feasible"] and saved["prior_recordings"] == 4
    assert len(saved["hypotheses"][1]["alternatives"]) == 2      # 3 magnitudes of the prior

    # the same design as the library call the CLI makes (same hypotheses, same prior)
    from flexlink_ros.experiment import (ExperimentProblem, default_hypotheses,
                                         design_experiment, load_slew, prepare_hypotheses,
                                         prior_commands, standard_commands)
    from flexlink_ros.experiment.sources import STANDARD_SLEW_FILES
    from flexlink_ros.params import testbed_params
    P = testbed_params()
    problem = ExperimentProblem(duration=2.0, intervals=4, max_iterations=1,
                                criterion="detection")
    slew = load_slew(None, STANDARD_SLEW_FILES)
    prior = list(standard_commands(2.0, P.servo.rate, slew).values())
    prior += prior_commands([str(bag)], P.servo.rate)
    assert prior[-1] == pytest.approx(cmd - cmd[0], abs=1e-9)     # shifted to start at 0
    noise = {"theta": P.sensor.noise_theta, "tip": P.sensor.noise_tip}
    hyps, _ = prepare_hypotheses(default_hypotheses(P, ["stiction"]),
                                 {k: v for k, v in noise.items() if v > 0}, problem, prior,
                                 False)
    assert [h.name for h in hyps] == info["hypotheses"]
    lib = design_experiment(hyps, {k: v for k, v in noise.items() if v > 0}, problem,
                            slew=slew, prior=prior)
    assert np.asarray(saved["theta_c"]) == pytest.approx(lib.theta_c, abs=1e-9)

    # d-optimal with recordings already made: success=false, one line, node alive
    assert all(r.successful for r in client.set(experiment_criterion="d-optimal",
                                                experiment_hypotheses="",
                                                experiment_parameters="actuator.viscous"))
    resp = client.call_trigger()
    assert not resp.success and "experiment_prior_bags" in resp.message
    assert "\n" not in resp.message
    assert proc.poll() is None

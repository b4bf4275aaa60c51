"""The optimizer node over real DDS: Trigger service, published trajectory, parameters, busy."""
from __future__ import annotations

import json
import math
import sys
import threading
import time

import pytest

pytest.importorskip("rclpy", reason="the ROS wheels are not installed")

import rclpy  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ros_service_client import ServiceClient  # noqa: E402

pytestmark = pytest.mark.ros

SERVICE = "/flexlink/optimizer/optimize"
TOPIC = "/flexlink/trajectory"
NODE = "/flexlink/optimizer"


def node_argv(*params: str) -> list[str]:
    argv = [sys.executable, "-m", "flexlink_ros.nodes.optimizer", "--ros-args"]
    for p in params:
        argv += ["-p", p]
    return argv


@pytest.fixture
def client(ros_context):
    c = ServiceClient("optimizer_test_client", SERVICE, NODE, TOPIC)
    yield c
    c.destroy()


def test_trigger_designs_publishes_and_writes_the_result(spawn, client, tmp_path):
    result_file = tmp_path / "result.json"
    proc = spawn(node_argv(f"result_file:={result_file}", "model:=high_fidelity"))
    client.wait()
    resp = client.call_trigger()
    assert resp.success, resp.message
    info = json.loads(resp.message)
    assert info["model"] == "high_fidelity" and info["published"] == TOPIC
    assert max(abs(v) for v in info["constraint_residuals"].values()) < 1e-8
    assert info["iterations"] > 0 and info["solve_time_s"] > 0
    assert abs(info["playback"]["final_error_rad"]) < 0.020 / 1.2579
    # a subscriber that joins after the publication still gets it (transient local)
    client.subscribe()
    assert client.spin_until(lambda: client.trajectories), spawn.output(proc)
    msg = client.trajectories[-1]
    assert list(msg.joint_names) == ["hub"] and len(msg.points) == 101 == info["points"]
    saved = json.loads(result_file.read_text())
    assert [p.positions[0] for p in msg.points] == pytest.approx(saved["theta_c"], abs=1e-12)
    assert [p.velocities[0] for p in msg.points] == pytest.approx(saved["theta_c_dot"])
    t = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
    assert t[1] == pytest.approx(0.02) and t[-1] == pytest.approx(2.0)
    assert msg.points[-1].positions[0] == pytest.approx(math.pi / 2, abs=1e-12)
    assert proc.poll() is None


def test_bad_parameters_are_rejected_and_infeasible_problems_answer_the_reason(spawn, client):
    proc = spawn(node_argv())
    client.wait()
    (r,) = client.set(target=10.0)
    assert not r.successful and "target" in r.reason
    (r,) = client.set(tf=2.01)
    assert not r.successful and "servo periods" in r.reason
    (r,) = client.set(model="third_order")
    assert not r.successful and "model" in r.reason
    (r,) = client.set(params_file="/nonexistent/testbed.yaml")
    assert not r.successful and "not found" in r.reason
    (r,) = client.set(intervals=0)
    assert not r.successful
    # valid values, infeasible problem: the service says why and publishes nothing
    client.subscribe()
    results = client.set(tf=0.5, torque_limit=0.3)
    assert all(r.successful for r in results)
    resp = client.call_trigger()
    assert not resp.success and "torque" in resp.message and "too fast" in resp.message
    assert not client.spin_until(lambda: client.trajectories, timeout=0.5)
    # the node keeps serving: back to a feasible problem
    assert all(r.successful for r in client.set(tf=2.0, torque_limit=0.0, model="second_order"))
    resp = client.call_trigger()
    assert resp.success, resp.message
    assert json.loads(resp.message)["model"] == "second_order"
    assert proc.poll() is None


def test_a_second_request_while_solving_is_busy_and_parameters_still_answer(spawn, client):
    # a deliberately long problem: 10 s, 250 intervals, fine RK4 (about 2 s on this machine)
    spawn(node_argv("tf:=10.0", "intervals:=250", "substeps:=8", "publish:=false"))
    client.wait()
    first = client.trigger.call_async(Trigger.Request())
    time.sleep(0.3)  # let the first request start solving
    second = client.trigger.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(client.node, second, timeout_sec=30)
    assert not first.done(), "the solve finished too quickly to test 'busy'"
    assert second.done() and not second.result().success
    assert "busy" in second.result().message
    start = time.monotonic()
    got = client.call(client.get_params, GetParameters.Request(names=["tf", "model"]), 10.0)
    assert time.monotonic() - start < 1.0 and not first.done()
    assert got.values[0].double_value == 10.0 and got.values[1].string_value == "high_fidelity"
    rclpy.spin_until_future_complete(client.node, first, timeout_sec=60)
    assert first.done() and first.result().success, first.result().message
    assert json.loads(first.result().message)["published"] is None


def test_in_process_node_on_its_own_executor_thread(ros_context):
    """The node class works in-process too (what a Python user embedding it would do)."""
    from rclpy.executors import MultiThreadedExecutor

    from flexlink_ros.nodes.optimizer import OptimizerNode

    node = OptimizerNode(namespace="flexlink_inproc")
    executor = MultiThreadedExecutor(num_threads=3)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    user = Node("inproc_user")
    try:
        cli = user.create_client(Trigger, "/flexlink_inproc/optimizer/optimize")
        assert cli.wait_for_service(timeout_sec=10)
        node.set_parameters([Parameter("model", value="second_order")])
        future = cli.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(user, future, timeout_sec=30)
        assert future.result().success, future.result().message
        assert node.last_result is not None and node.last_result.model == "second_order"
        bad = node.set_parameters([Parameter("stage1_weights", value=[1.0, -1.0, 1.0])])
        assert not bad[0].successful and "weights" in bad[0].reason
    finally:
        user.destroy_node()
        executor.shutdown()
        node.destroy_node()
        thread.join(timeout=5)


def test_robust_design_parameters_reach_the_problem():
    """robust_frequency / robust_weight as node parameters give the library's robust design;
    a robust second-order request is refused with the reason (no DDS needed)."""
    from flexlink_ros.errors import FlexlinkError
    from flexlink_ros.nodes.optimizer import PARAMETERS, problem_from_values
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    _, problem, model, _ = problem_from_values({**values, "robust_frequency": 0.1,
                                                "robust_weight": 3.0})
    assert model == "high_fidelity"
    assert (problem.robust_frequency, problem.robust_weight) == (0.1, 3.0)
    _, plain, _, _ = problem_from_values(values)
    assert plain.robust_frequency == 0.0   # off by default: the paper's design
    with pytest.raises(FlexlinkError, match="robust_frequency"):
        problem_from_values({**values, "model": "second_order", "robust_frequency": 0.1})


def test_robust_uncertainty_parameters_reach_the_problem():
    """robust_coulomb / robust_tip_mass / robust_inertia / robust_torque_ratio as node
    parameters; all off by default (no DDS needed)."""
    from flexlink_ros.errors import FlexlinkError
    from flexlink_ros.nodes.optimizer import PARAMETERS, problem_from_values
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    _, problem, _, _ = problem_from_values({**values, "robust_frequency": 0.2,
                                            "robust_coulomb": 0.3, "robust_tip_mass": 0.2,
                                            "robust_inertia": 0.1, "robust_torque_ratio": 1.5})
    assert problem.uncertainty().as_dict() == {"frequency": 0.2, "coulomb": 0.3,
                                               "tip_mass": 0.2, "inertia": 0.1}
    assert problem.robust_torque_ratio == 1.5
    _, plain, _, _ = problem_from_values(values)
    assert not plain.robust
    with pytest.raises(FlexlinkError, match="robust_tip_mass"):
        problem_from_values({**values, "model": "second_order", "robust_tip_mass": 0.1})

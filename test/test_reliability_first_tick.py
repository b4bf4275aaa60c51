"""The first lockstep tick when discovery is slow: nothing of t = 0 may be lost for good.

The graph lists an endpoint before a writer matches it; what a writer publishes in between is
lost to a volatile reader. So (1) a lockstep writer's first messages wait for every listed
subscription to be matched (MatchGate), and (2) a plant whose t = 0 goes unanswered publishes
it again, and the servo answers a repeated tick again.
"""
from __future__ import annotations

import sys
import time

import pytest

pytestmark = pytest.mark.ros

SIM = ["--ros-args", "-r", "__ns:=/flexlink", "-p", "use_sim_time:=true"]


def _spin_until(executor, done, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return done()


@pytest.fixture
def two_nodes(ros_context):
    """(writer node, reader node, executor spinning both), torn down after the test."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    writer = Node("gate_writer", context=ros_context)
    reader = Node("gate_reader", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (writer, reader):
        executor.add_node(n)
    try:
        yield writer, reader, executor
    finally:
        executor.shutdown()
        writer.destroy_node()
        reader.destroy_node()


def test_gate_delivers_the_first_messages_to_a_reader_listed_but_not_yet_matched(two_nodes):
    """Published the moment the reader is listed: the reader still gets every message, in
    order (a plain publish at that moment may go to no one)."""
    from sensor_msgs.msg import JointState

    from flexlink_ros.nodes.common import DATA_QOS, INPUT_QOS, MatchGate, joint_state

    writer, reader, executor = two_nodes
    pub = writer.create_publisher(JointState, "/gate_test", DATA_QOS)
    got: list[int] = []
    reader.create_subscription(JointState, "/gate_test",
                               lambda m: got.append(m.header.stamp.nanosec), INPUT_QOS)
    gate = MatchGate(writer, pub, patience_s=10.0)
    assert _spin_until(executor, lambda: writer.count_subscribers("/gate_test") >= 1, 10.0)
    for k in range(5):
        gate.publish(joint_state(k, ["hub"], [0.0], [], []))
    assert _spin_until(executor, lambda: len(got) == 5, 10.0), got
    assert got == [0, 1, 2, 3, 4]
    assert gate.open


def test_gate_opens_after_its_patience_when_a_listed_reader_never_matches(two_nodes):
    """A transient-local reader never matches a volatile writer: the gate waits its patience,
    then publishes what it held to the readers it has."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from flexlink_ros.nodes.common import INPUT_QOS, MatchGate, joint_state

    writer, reader, executor = two_nodes
    pub = writer.create_publisher(JointState, "/gate_test", 10)   # volatile
    got: list[int] = []
    reader.create_subscription(JointState, "/gate_test",
                               lambda m: got.append(m.header.stamp.nanosec), INPUT_QOS)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    reader.create_subscription(JointState, "/gate_test", lambda m: None, latched)
    assert _spin_until(executor, lambda: pub.get_subscription_count() >= 1
                       and writer.count_subscribers("/gate_test") >= 2, 10.0)
    gate = MatchGate(writer, pub, patience_s=0.3)
    start = time.monotonic()
    gate.publish(joint_state(7, ["hub"], [0.0], [], []))
    assert not gate.open
    assert _spin_until(executor, lambda: gate.open, 10.0)
    assert time.monotonic() - start >= 0.3
    assert _spin_until(executor, lambda: got == [7], 10.0), got


def test_an_unanswered_t0_is_published_again_and_the_run_goes_on(spawn, ros_context):
    """A servo that misses t = 0 (here: a stand-in that drops the first copy) gets it again
    from the plant, answers it, and the lockstep runs to its end."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from flexlink_ros.nodes.common import DATA_QOS, INPUT_QOS, joint_state

    plant = spawn([sys.executable, "-m", "flexlink_ros.nodes.plant", *SIM,
                   "-p", "duration:=0.2"])
    stand_in = Node("servo", namespace="/flexlink", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(stand_in)
    seen_t0 = []
    try:
        effort = stand_in.create_publisher(JointState, "effort_command", DATA_QOS)
        command = stand_in.create_publisher(JointState, "command", DATA_QOS)

        def on_joint_state(msg):
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            if stamp == 0:
                seen_t0.append(time.monotonic())
                if len(seen_t0) == 1:
                    return          # lost, as a sample sent before matching would be
            effort.publish(joint_state(stamp, ["hub"], [], [], [0.0]))

        stand_in.create_subscription(JointState, "joint_states", on_joint_state, INPUT_QOS)
        stand_in.create_subscription(JointState, "command", lambda m: None, INPUT_QOS)
        command.publish(joint_state(0, ["hub"], [0.0], [0.0], []))
        assert _spin_until(executor, lambda: plant.poll() is not None, 60.0), spawn.output(plant)
        assert plant.returncode == 0, spawn.output(plant)
        assert len(seen_t0) == 2, seen_t0
        assert "published t = 0 again" in spawn.output(plant)
        assert "reached t = 0.2 s" in spawn.output(plant)
    finally:
        executor.shutdown()
        stand_in.destroy_node()


def test_gate_waits_for_an_expected_reader_it_has_not_discovered_yet(two_nodes):
    """``expected``: a recorder the plant already sees may not be in this node's view of the
    graph yet; the first messages wait for it, so a reader created after they were published
    still gets them all, in order."""
    from sensor_msgs.msg import JointState

    from flexlink_ros.nodes.common import DATA_QOS, INPUT_QOS, MatchGate, joint_state

    writer, reader, executor = two_nodes
    pub = writer.create_publisher(JointState, "/gate_test", DATA_QOS)
    gate = MatchGate(writer, pub, patience_s=10.0, expected=1)
    for k in range(5):
        gate.publish(joint_state(k, ["hub"], [0.0], [], []))
    executor.spin_once(timeout_sec=0.1)
    assert not gate.open   # no reader anywhere yet: held
    got: list[int] = []
    reader.create_subscription(JointState, "/gate_test",
                               lambda m: got.append(m.header.stamp.nanosec), INPUT_QOS)
    assert _spin_until(executor, lambda: len(got) == 5, 10.0), got
    assert got == [0, 1, 2, 3, 4]
    assert gate.open


def test_gate_of_a_node_joining_a_running_loop_does_not_wait_for_expected_readers(two_nodes):
    """A restarted servo or player answers a tick after t = 0: it must answer within the
    plant's lockstep_timeout, so only listed readers are waited for, not expected ones."""
    from sensor_msgs.msg import JointState

    from flexlink_ros.nodes.common import DATA_QOS, MatchGate, joint_state

    writer, _, executor = two_nodes
    pub = writer.create_publisher(JointState, "/gate_test", DATA_QOS)
    gate = MatchGate(writer, pub, patience_s=10.0, expected=1)
    gate.publish(joint_state(2_000_000_000, ["hub"], [0.0], [], []))   # t = 2 s
    assert gate.open

"""The recorder node against real publishers over DDS (each test on its own ROS domain)."""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexlink_ros.bags import open_bag, read_recording, read_topics, repair_bag
from flexlink_ros.bags import types as T
from flexlink_ros.bags.mcapio import scan_mcap
from flexlink_ros.bags.writer import make_joint_state
from flexlink_ros.errors import BagError
from flexlink_ros.params import default_params_path

from test_bags import assert_readers_agree

pytestmark = pytest.mark.ros


def node_argv(node: str, *args) -> list[str]:
    """flexlink-<node> if installed next to this interpreter, else the module."""
    exe = Path(sys.executable).parent / f"flexlink-{node}"
    head = [str(exe)] if exe.exists() else [sys.executable, "-m", f"flexlink_ros.nodes.{node}"]
    return head + [str(a) for a in args]


def recorder_argv(*args) -> list[str]:
    return node_argv("recorder", *args)


def wait_for(cond, timeout: float, what: str, proc=None, spawn=None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.02)
    detail = spawn.output(proc) if spawn is not None and proc is not None else ""
    raise AssertionError(f"timed out waiting for {what}\n{detail}")


def _qos(depth=10, latched=False):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def _joint_state(t: float, names, position, velocity=(), effort=()):
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
    msg.name = list(names)
    msg.position = [float(x) for x in position]
    msg.velocity = [float(x) for x in velocity]
    msg.effort = [float(x) for x in effort]
    return msg


def test_live_recorder(ros_context, spawn, tmp_path):
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    node = Node("bag_test_publisher")
    # a latched trajectory published before the recorder exists: transient local must bring it
    traj_pub = node.create_publisher(JointTrajectory, "/flexlink/trajectory", _qos(1, True))
    traj = JointTrajectory()
    traj.joint_names = ["hub"]
    for k in range(5):
        pt = JointTrajectoryPoint()
        pt.positions = [0.1 * k]
        pt.time_from_start.nanosec = 20_000_000 * k
        traj.points.append(pt)
    traj_pub.publish(traj)
    clock_pub = node.create_publisher(Clock, "/clock", _qos(10))
    js_pub = node.create_publisher(JointState, "/flexlink/joint_states", _qos(10))
    other_pub = node.create_publisher(Float64, "/other/ignored", _qos(10))
    # /clock makes this look like a lockstep graph: the recorder records joint_states only
    # once a servo's and a player's publishers are matched too. The command publisher is
    # volatile, unlike the graph's transient-local one: the recorder must re-subscribe with a
    # QoS that matches it.
    cmd_pub = node.create_publisher(JointState, "/flexlink/command", _qos(10))
    effort_pub = node.create_publisher(JointState, "/flexlink/effort_command", _qos(10, True))
    params_file = default_params_path()
    bag = tmp_path / "live"
    proc = spawn(recorder_argv("--output", bag, "--params-file", params_file,
                               "--description", "live test",
                               "--ros-args", "-p", "use_sim_time:=true"))
    wait_for(lambda: js_pub.get_subscription_count() > 0 and
             clock_pub.get_subscription_count() > 0 and
             traj_pub.get_subscription_count() > 0, 15.0, "the recorder to subscribe", proc,
             spawn)
    assert other_pub.get_subscription_count() == 0
    # set the recorder's simulation clock before the first sample (it is 0 until a /clock)
    first = Clock()
    first.clock.sec, first.clock.nanosec = 99, 980_000_000
    clock_pub.publish(first)
    time.sleep(0.3)

    wait_for(lambda: cmd_pub.get_subscription_count() > 0 and
             effort_pub.get_subscription_count() > 0, 10.0, "QoS-matched subscriptions",
             proc, spawn)
    time.sleep(0.3)
    published = {"/flexlink/joint_states": [], "/flexlink/command": [], "/flexlink/late": []}
    late_pub = None

    def tick(k: int) -> None:
        t = 100.0 + 0.02 * k  # simulation time, far from wall-clock epoch values
        c = Clock()
        c.clock.sec, c.clock.nanosec = int(t), int(round((t - int(t)) * 1e9))
        clock_pub.publish(c)
        msg = _joint_state(t, ("hub", "tip"), (np.sin(k / 10), 1e-3 * k), (k, 0.0), (0.5, 0.0))
        js_pub.publish(msg)
        published["/flexlink/joint_states"].append((t, msg))
        cm = _joint_state(t, ("hub",), (0.01 * k,), (0.5,))
        cmd_pub.publish(cm)
        published["/flexlink/command"].append((t, cm))
        if late_pub is not None:
            late_pub.publish(Float64(data=float(k)))
        other_pub.publish(Float64(data=float(k)))
        time.sleep(0.002)

    for k in range(100):
        tick(k)
    # a topic that appears later is discovered by the periodic graph poll
    late_pub = node.create_publisher(Float64, "/flexlink/late", _qos(10))
    wait_for(lambda: late_pub.get_subscription_count() > 0, 10.0, "discovery of a new topic",
             proc, spawn)
    time.sleep(0.3)
    for k in range(100, 200):
        tick(k)
    time.sleep(0.3)
    hashes = {t: str(node.get_publishers_info_by_topic(t)[0].topic_type_hash)
              for t in ("/flexlink/joint_states", "/flexlink/trajectory", "/clock")}
    assert spawn.stop(proc) == 0, spawn.output(proc)

    # complete, and read identically by rosbags, mcap + mcap_ros2 and flexlink
    assert scan_mcap(next(bag.glob("*.mcap"))).complete
    topics = assert_readers_agree(bag)
    assert "/other/ignored" not in topics
    assert set(topics) >= {"/clock", "/flexlink/joint_states", "/flexlink/command",
                           "/flexlink/trajectory", "/flexlink/late"}
    assert topics["/flexlink/late"]["data"].tolist() == list(range(100, 200))
    # the type hash written is the one rclpy reports for the installed interface
    for topic, digest in hashes.items():
        assert digest.startswith("RIHS01_")
        assert topics[topic].type_description_hash == digest == T.type_hash(topics[topic].msgtype)
    # offered QoS of the publishers; the latched message arrived
    assert topics["/flexlink/trajectory"].offered_qos_profiles[0]["durability"] == \
        "transient_local"
    assert topics["/flexlink/joint_states"].offered_qos_profiles[0]["reliability"] == "reliable"
    assert topics["/flexlink/trajectory"].count == 1
    assert [p["positions"][0] for p in topics["/flexlink/trajectory"]["points"][0]] == \
        pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    # nothing dropped; the exact wire bytes are what rosbags' serializer makes of the message
    js = topics["/flexlink/joint_states"]
    assert js.count == 200 and topics["/flexlink/command"].count == 200
    scan = open_bag(bag).scan
    cid = next(c.id for c in scan.channels.values() if c.topic == "/flexlink/joint_states")
    wire = [m.data for m in scan.messages if m.channel_id == cid]
    for i in (0, 57, 199):
        t, msg = published["/flexlink/joint_states"][i]
        assert wire[i] == T.serialize(make_joint_state(t, msg.name, msg.position, msg.velocity,
                                                       msg.effort), T.JOINT_STATE)
    # log times are on the recorder's (simulation) clock, not the wall clock (1.8e9 s away):
    # near the stamp, as near as the recorder keeps up (the /clock and the sample are separate
    # callbacks; a loaded recorder drains a backlog's /clock first, seen 6 ticks ahead)
    lag = js["header.stamp"] - js.log_time * 1e-9
    assert np.all(np.abs(lag) <= 1.0), lag
    assert 99.9 <= js.log_time.min() * 1e-9 and js.log_time.max() * 1e-9 <= 104.1
    assert js.publish_time.min() > 1e9 * 1e9  # send time: wall clock, like rosbag2
    # run metadata explains the bag
    rec = read_recording(bag)
    assert rec.params_yaml == Path(params_file).read_text()
    assert rec.meta["run"]["use_sim_time"] == "true"
    assert rec.meta["run"]["description"] == "live test"
    assert "--output" in rec.meta["run"]["command"]
    assert len(rec) == 200 and rec.t[0] == pytest.approx(100.0)
    np.testing.assert_allclose(rec.theta, np.sin(np.arange(200) / 10), atol=1e-15)
    node.destroy_node()


def test_sigkill_leaves_a_bag_repair_recovers_all_but_the_last_second(ros_context, spawn,
                                                                       tmp_path):
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    node = Node("bag_kill_publisher")
    pub = node.create_publisher(JointState, "/flexlink/joint_states", _qos(10))
    bag = tmp_path / "killed"
    proc = spawn(recorder_argv("--output", bag, "--topics", "/flexlink/joint_states"))
    wait_for(lambda: pub.get_subscription_count() > 0, 15.0, "the recorder to subscribe", proc,
             spawn)
    time.sleep(0.3)  # the match is seen here first; give the recorder's side time to match too
    sent = []
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < 2.5:
        pub.publish(_joint_state(0.0, ("hub", "tip"), (float(k), 0.0)))
        sent.append(time.monotonic())
        k += 1
        time.sleep(0.004)
    kill_time = time.monotonic()
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError, match="truncated|missing"):
        read_topics(bag)
    report = repair_bag(bag)
    assert report.action == "rebuilt"
    js = read_topics(bag)["/flexlink/joint_states"]
    got = js["position"][:, 0]
    # a prefix of what was sent, and everything sent more than 1 s before the kill
    np.testing.assert_array_equal(got, np.arange(len(got)))
    must = sum(1 for s in sent if s < kill_time - 1.0)
    assert len(got) >= must, (len(got), must, len(sent))
    assert_readers_agree(bag)
    node.destroy_node()


def test_sigterm_finalizes_and_bad_output_is_refused(ros_context, spawn, tmp_path):
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    node = Node("bag_term_publisher")
    pub = node.create_publisher(JointState, "/flexlink/joint_states", _qos(10))
    bag = tmp_path / "term"
    # relative names resolve under the node's namespace
    proc = spawn(recorder_argv("--output", bag, "--topics", "joint_states",
                               "--ros-args", "-r", "__ns:=/flexlink"))
    wait_for(lambda: pub.get_subscription_count() > 0, 15.0, "the recorder to subscribe", proc,
             spawn)
    time.sleep(0.3)  # the match is seen here first; give the recorder's side time to match too
    for k in range(20):
        pub.publish(_joint_state(0.02 * k, ("hub", "tip"), (float(k), 0.0)))
        time.sleep(0.002)
    time.sleep(0.3)
    os.killpg(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=10) == 1  # external shutdown, bag finalized
    assert (bag / "metadata.yaml").exists()
    assert read_topics(bag)["/flexlink/joint_states"].count == 20

    # the same output again: refused with the path named, and the bag untouched
    before = next(bag.glob("*.mcap")).read_bytes()
    again = spawn(recorder_argv("--output", bag))
    assert again.wait(timeout=20) == 2
    assert f"{bag}: exists already; refusing to overwrite" in spawn.output(again)
    assert next(bag.glob("*.mcap")).read_bytes() == before
    bad = spawn(recorder_argv("--output", tmp_path / "x", "--params-file",
                              tmp_path / "missing.yaml"))
    assert bad.wait(timeout=20) == 2
    assert "missing.yaml: file not found" in spawn.output(bad)
    assert not (tmp_path / "x").exists()
    node.destroy_node()


def test_offline_writer_qos_and_topics_mirror_the_graph():
    """The offline writer claims the topics and QoS the graph's publishers offer."""
    from flexlink_ros.nodes import common
    from flexlink_ros.nodes.recorder import offered_qos

    pairs = [(T.CLOCK_TOPIC, common.CLOCK, common.CLOCK_QOS),
             (T.JOINT_STATES, common.JOINT_STATES, common.DATA_QOS),
             (T.COMMAND, common.COMMAND, common.DATA_QOS),
             (T.EFFORT_COMMAND, common.EFFORT_COMMAND, common.DATA_QOS),
             (T.PLANT_STATE, common.PLANT_STATE, common.DATA_QOS),
             (T.TRAJECTORY, common.TRAJECTORY, common.TRAJECTORY_QOS)]
    for spec, name, profile in pairs:
        assert spec.full_name(common.NAMESPACE) == (name if name.startswith("/") else
                                                    f"{common.NAMESPACE}/{name}")
        live = offered_qos(profile)
        for key in ("reliability", "durability"):
            assert spec.qos[key] == live[key], (spec.name, key)


def test_graph_recording_equals_the_offline_reference_bag(spawn, tmp_path):
    """The lockstep graph (plant, servo, player processes) recorded live gives the committed
    reference bag (made by the offline writer) sample by sample."""
    import json
    import math

    from flexlink_ros.simulation import min_jerk

    reference = Path(__file__).resolve().parent.parent / "bags" / "min_jerk_90deg_2s"
    theta_c = min_jerk(math.radians(90), 2.0, 6.0)
    traj = tmp_path / "traj.json"
    traj.write_text(json.dumps({"t": (np.arange(theta_c.size) * 0.02).tolist(),
                                "theta_c": theta_c.tolist()}))
    bag = tmp_path / "graph"
    sim = ["--ros-args", "-p", "use_sim_time:=true"]
    rec = spawn(recorder_argv("--output", bag, "--params-file", default_params_path(),
                              "--ros-args", "-r", "__ns:=/flexlink", "-p", "use_sim_time:=true"))
    servo = spawn(node_argv("servo", *sim))
    player = spawn(node_argv("player", *sim, "-p", f"trajectory_file:={traj}",
                             "-p", "autostart:=true"))
    plant = spawn(node_argv("plant", *sim, "-p", "duration:=6.0", "-p",
                            "wait_for_observers:=1"))
    try:
        assert plant.wait(timeout=60) == 0, spawn.output(plant)
    finally:
        for proc in (servo, player):
            spawn.stop(proc)
    time.sleep(0.3)
    assert spawn.stop(rec) == 0, spawn.output(rec)
    live, ref = read_topics(bag), read_topics(reference)
    for topic, old in ref.items():
        new = live[topic]
        assert new.count >= old.count, topic  # the player may send one command after the end
        for key, col in old.fields.items():
            if isinstance(col, np.ndarray) and col.size:
                np.testing.assert_allclose(new.fields[key][:old.count], col, rtol=0, atol=1e-9,
                                           err_msg=f"{topic} {key}")
    a, b = read_recording(bag), read_recording(reference)
    assert len(a) == len(b) == 301 and all(v == 0 for v in a.meta["filled"].values())
    for name in ("t", "theta_c", "theta", "theta_dot", "tau", "tip"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9,
                                   err_msg=name)


def test_replay_through_the_graph_reproduces_the_reference(ros_domain_id, tmp_path, capsys):
    """`flexlink replay BAG --graph` plays the recorded theta_c through flexlink-bringup and
    the recorder; on the testbed the lockstep graph gives the recording back exactly."""
    from flexlink_ros.cli.main import main as flexlink

    reference = Path(__file__).resolve().parent.parent / "bags" / "step_90deg_6s"
    out = tmp_path / "replayed"
    assert flexlink(["replay", str(reference), "--graph", "--output", str(out),
                     "--timeout", "120"]) == 0
    text = capsys.readouterr().out
    assert "(ROS graph, lockstep)" in text
    again = read_recording(out)
    ref = read_recording(reference)
    for name in ("theta_c", "theta", "theta_dot", "tau", "tip"):
        np.testing.assert_allclose(getattr(again, name), getattr(ref, name), rtol=0, atol=1e-9,
                                   err_msg=name)
    assert again.meta["run"]["command"].startswith("flexlink-recorder --output")

"""The graph as a ROS user drives it: default-QoS publishers (what ``ros2 topic pub`` and
``create_publisher(Msg, topic, 10)`` make: reliable, volatile, depth 10) on every input topic,
inputs no message can use to end the plant, real-time stamps, repeated optimized moves, an
idle optimizer's CPU.
"""
from __future__ import annotations

import json
import math
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from flexlink_ros import contract as C
from flexlink_ros.params import testbed_params

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Duration  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from test_nodes_graph import LOOP, Collector, _set, node_cmd, stamp  # noqa: E402

from flexlink_ros.nodes.optimizer import KERNEL_READY  # noqa: E402

LIMIT = testbed_params().actuator.torque_limit
DEFAULT_QOS = 10   # rclpy's create_publisher(Msg, topic, 10): reliable, volatile, depth 10


def effort(value: float, ns: int = 0) -> JointState:
    m = JointState(name=["hub"], effort=[value])
    m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
    return m


def last_stamp(col: Collector) -> int:
    return stamp(col.messages("joint_states")[-1]) if col.raw["joint_states"] else 0


def efforts(col: Collector) -> list[float]:
    return [m.effort[0] for m in col.messages("joint_states")]


def test_limit_is_above_the_paper_step_peak():
    assert LIMIT > 1.98


def test_link_shape_ends_at_the_tip_deflection():
    from flexlink_ros.model.flexible import FlexibleLinkModel
    from flexlink_ros.model.shape import link_shape
    params = testbed_params()
    q = 0.3
    x, y = link_shape(params.link, q)
    phi_l = FlexibleLinkModel.from_params(params).integrals.phi_L
    assert y[0] == 0.0 and x[0] == params.link.hub_radius
    assert y[-1] == pytest.approx(phi_l * q, rel=1e-12)
    assert x[-1] < params.link.hub_radius + params.link.length   # foreshortened


def test_realtime_plant_takes_a_default_publisher_clamps_1e9_and_survives_bad_input(
        spawn, ros_context):
    plant = spawn(node_cmd("plant", "-p", "mode:=realtime", "-p", "watchdog_timeout:=10.0",
                           "-p", "publish_state:=false", "-p", "use_sim_time:=true"))
    col = Collector()
    markers: list = []
    col.node.create_subscription(Marker, "plant/link_shape", markers.append, DEFAULT_QOS)
    pub = col.node.create_publisher(JointState, "effort_command", DEFAULT_QOS)
    assert col.spin_until(lambda: len(col.raw["joint_states"]) > 5, 30), spawn.output(plant)
    # real time stamps with the wall clock even with use_sim_time:=true (overridden, warned)
    assert abs(last_stamp(col) - time.time_ns()) < 2 * 10**9
    assert col.spin_until(lambda: pub.get_subscription_count() > 0, 10)
    for _ in range(20):
        pub.publish(effort(0.4))
        col.spin(0.01)
    n = len(col.raw["joint_states"])
    col.spin(0.2)
    assert set(efforts(col)[n + 2:]) == {0.4}, "a default (volatile) publisher is not taken"
    # NaN, wrong names, a stamp far from the clock: dropped; 1e9 N m: clamped to the limit
    for m in [effort(math.nan), JointState(name=["motor"], effort=[1.0]),
              effort(1.0, ns=time.time_ns() - 50 * 10**9)]:
        for _ in range(5):
            pub.publish(m)
            col.spin(0.01)
    n = len(col.raw["joint_states"])
    col.spin(0.2)
    assert set(efforts(col)[n + 2:]) == {0.4}
    for _ in range(150):   # 1.5 s of full torque: the link leaves the model's range
        pub.publish(effort(1e9))
        col.spin(0.01)
    col.spin(0.3)
    e = efforts(col)
    js = col.messages("joint_states")
    col.close()
    out = spawn.output(plant)
    assert plant.poll() is None, out
    assert max(abs(v) for v in e) <= LIMIT and LIMIT in e
    # the deflected shape: a LINE_STRIP in the hub frame from the clamp to the tip
    assert markers and markers[-1].type == Marker.LINE_STRIP
    assert markers[-1].header.frame_id == C.HUB_FRAME and len(markers[-1].points) == 21
    tips = {stamp(m): m.position[1] for m in js}
    m = next(m for m in reversed(markers) if stamp(m) in tips)
    assert m.points[-1].y == pytest.approx(tips[stamp(m)], abs=1e-12)
    assert "use_sim_time:=true overridden" in out
    assert "bad message(s) on /flexlink/effort_command" in out
    assert "torque limit" in out and "clamped" in out


def test_lockstep_and_free_run_plant_survive_1e9_and_a_1e6_rad_trajectory(spawn, ros_context):
    # this test process is the servo: it answers every tick with 1e9 N m (a default publisher)
    col = Collector(expect=("command", "/clock"))
    eff = col.node.create_publisher(JointState, "effort_command", DEFAULT_QOS)
    col.node.create_subscription(JointState, "command", lambda m: None, DEFAULT_QOS)
    plant = spawn(node_cmd("plant", "-p", "lockstep_timeout:=0.3", "-p", "wait_for_observers:=0",
                           "-p", "publish_state:=false", "-p", "use_sim_time:=false"))
    player = spawn(node_cmd("player", "-p", "autostart:=true"))
    traj = col.node.create_publisher(JointTrajectory, "trajectory", DEFAULT_QOS)
    answered: set = set()

    def answer_ticks() -> None:
        for m in col.messages("joint_states")[-5:]:
            ns = stamp(m)
            if ns % 20_000_000 == 0 and ns not in answered:
                answered.add(ns)
                if len(answered) <= 10:   # NaN and a wrong name for the awaited tick first
                    eff.publish(effort(math.nan, ns))
                    wrong = effort(1.0, ns)
                    wrong.name = ["motor"]
                    eff.publish(wrong)
                eff.publish(effort(1e9, ns))
    end = time.monotonic() + 60
    while len(answered) < 100 and time.monotonic() < end:
        answer_ticks()
        col.spin(0.002)
    assert len(answered) >= 100, spawn.output(plant)
    # a trajectory from 0.5 to 1e6 rad in 1 s: the player refuses it
    assert col.spin_until(lambda: traj.get_subscription_count() > 0, 10)
    msg = JointTrajectory(joint_names=["hub"])
    for k, th in enumerate(np.linspace(0.5, 1e6, 51)):
        ns = k * 20_000_000
        msg.points.append(JointTrajectoryPoint(positions=[float(th)], time_from_start=Duration(
            sec=ns // 10**9, nanosec=ns % 10**9)))
    traj.publish(msg)
    # free run (no more answers): unstamped 1e9 N m, as `ros2 topic pub` would send it
    assert col.spin_until(lambda: "running on in real time" in Path(plant.stderr_path)
                          .read_text(), 30), spawn.output(plant)
    n = len(col.raw["joint_states"])
    for k in range(150):
        # a wrong name and NaN in free run too, 1.2 s apart: warnings come at most once a
        # second, so the last one reports the total
        if k == 0:
            eff.publish(JointState(name=["motor"], effort=[1.0]))
        if k == 120:
            eff.publish(effort(math.nan))
        eff.publish(effort(1e9))
        col.spin(0.01)
    col.spin(0.3)
    e = efforts(col)
    cmd = [m.position[0] for m in col.messages("command")]
    col.close()
    out = spawn.output(plant)
    assert plant.poll() is None and player.poll() is None, out
    assert max(abs(v) for v in e) <= LIMIT, out
    assert LIMIT in e[:n] and LIMIT in e[n:], out   # clamped in lockstep and in free run
    assert max(abs(v) for v in cmd) < 1.0, "the 1e6 rad trajectory was played"
    assert "refused" in spawn.output(player) and "beyond" in spawn.output(player)
    assert "clamped" in out and "validity range" in out, out
    # 10 NaN and 10 wrong names in lockstep, one of each in free run: all dropped, counted
    log = Path(plant.stderr_path).read_text()
    totals = [int(t) for t in re.findall(r"on /flexlink/effort_command \((\d+) in total\)",
                                         log)]
    assert totals and max(totals) >= 22, out


def test_default_publishers_reach_the_servo_and_the_player(spawn, ros_context, tmp_path):
    params = testbed_params()
    servo = spawn(node_cmd("servo", "-p", "mode:=realtime"))
    # a lockstep player in its own namespace (its commands must not reach this servo)
    player = spawn(node_cmd("player", "-p", "use_sim_time:=false", "-r", "__ns:=/p2"))
    col = Collector()
    js = col.node.create_publisher(JointState, "joint_states", DEFAULT_QOS)
    cmd = col.node.create_publisher(JointState, "command", DEFAULT_QOS)
    clock = col.node.create_publisher(Clock, "/clock", DEFAULT_QOS)
    player_cmds: list = []
    col.node.create_subscription(JointState, "/p2/command", player_cmds.append, 10)
    assert col.spin_until(lambda: js.get_subscription_count() and cmd.get_subscription_count()
                          and clock.get_subscription_count(), 30), spawn.output(servo)
    col.spin(0.3)
    for k in range(40):
        js.publish(JointState(name=["hub", "tip"], position=[0.1, 0.0], velocity=[0.0, 0.0]))
        cmd.publish(JointState(name=["hub"], position=[0.6], velocity=[0.0]))
        c = Clock()
        c.clock.sec, c.clock.nanosec = 0, k * 20_000_000
        clock.publish(c)
        col.spin(0.02)
    col.spin(0.3)
    taus = [m.effort[0] for m in col.messages("effort_command")]
    col.close()
    assert taus and taus[-1] == pytest.approx(params.servo.kp * 0.5), spawn.output(servo)
    assert player_cmds, spawn.output(player)   # the player answered a default /clock


def _call(col: Collector, service: str, timeout: float = 60.0):
    """Call a Trigger service from the collector's node, spinning it (it keeps recording)."""
    client = col.node.create_client(Trigger, service)
    assert col.spin_until(client.service_is_ready, 30), service
    future = client.call_async(Trigger.Request())
    assert col.spin_until(future.done, timeout), service
    col.node.destroy_client(client)
    return future.result()


#: Wall seconds the optimizer may take to load its simulation kernel: a one-off compile on the
#: first use after an install (84 s seen with both cores busy), a second from numba's cache.
#: Its length is no promise of the node (it says when the kernel is ready); the bound only
#: catches a hang. Every request is timed after it.
KERNEL_WAIT_S = 600.0


def wait_for_kernel(col: Collector, spawn, opt) -> None:
    assert col.spin_until(lambda: KERNEL_READY in Path(opt.stderr_path).read_text(),
                          KERNEL_WAIT_S), spawn.output(opt)


def test_three_optimized_moves_in_a_row_each_end_in_the_stiction_band(spawn, ros_context):
    params = testbed_params()
    band = params.actuator.coulomb / params.servo.kp
    col = Collector(expect=LOOP)
    spawn(node_cmd("plant", "-p", "wait_for_observers:=1"))
    spawn(node_cmd("servo"))
    spawn(node_cmd("player", "-p", "autostart:=true"))
    opt = spawn(node_cmd("optimizer", "-p", "model:=second_order", "-p", "tf:=2.0"))
    # parameters from another node: rclpy's spin_until_future_complete takes the node it
    # spins away from the collector's executor
    user = rclpy.create_node("user", namespace="/flexlink")
    assert col.spin_until(lambda: len(col.raw["joint_states"]) > 10, 60)
    # a design's playback runs the simulation kernel: without this wait a cold numba cache
    # (a fresh checkout) made the first request take longer than _call's 60 s
    wait_for_kernel(col, spawn, opt)
    for target_deg in (90.0, 0.0, -45.0):
        target = math.radians(target_deg)
        assert _set(user, "/flexlink/optimizer/set_parameters", target=target) == [(True, "")]
        reply = _call(col, "/flexlink/optimizer/optimize")
        assert reply.success, reply.message + spawn.output(opt)
        start_ns = last_stamp(col)
        # 2 s move plus 4 s to settle, in plant time
        assert col.spin_until(lambda: last_stamp(col) > start_ns + 6 * 10**9, 60)
        js = col.messages("joint_states")
        theta = js[-1].position[0]   # the testbed's encoder is ideal
        assert abs(theta - target) <= band, (target_deg, theta, json.loads(reply.message))
    col.close()
    user.destroy_node()
    assert "the servo's last setpoint" in spawn.output(opt)


def test_optimizer_refuses_a_move_beyond_its_range_with_the_reason(spawn, ros_context):
    user = rclpy.create_node("user", namespace="/flexlink")
    spawn(node_cmd("optimizer", "-p", "model:=second_order", "-p", "start_from:=parameter",
                   "-p", "start:=-3.0"))
    (ok, why), = _set(user, "/flexlink/optimizer/set_parameters", target=3.0)
    user.destroy_node()
    assert not ok and "target" in why, why


def _cpu_ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])   # utime + stime


#: wall seconds the idle CPU is measured over (500 ticks of a 100 Hz process clock: the 2 %
#: bound is 10 of them)
IDLE_WINDOW_S = 5.0


def test_idle_optimizer_uses_almost_no_cpu(spawn, ros_context):
    # with use_sim_time:=true in a running lockstep graph (a /clock at 1 kHz here)
    opt = spawn(node_cmd("optimizer", "-p", "use_sim_time:=true"))
    col = Collector()
    clock = col.node.create_publisher(Clock, "/clock", DEFAULT_QOS)
    # measured once it is up (start-up work on a loaded machine takes seconds)
    assert col.spin_until(lambda: "ready:" in Path(opt.stderr_path).read_text(), 60), \
        spawn.output(opt)
    wait_for_kernel(col, spawn, opt)   # its start-up load (or compile) is not idle time
    col.spin(2.0)
    assert opt.poll() is None, spawn.output(opt)
    hz = os.sysconf("SC_CLK_TCK")
    before, t0 = _cpu_ticks(opt.pid), time.monotonic()
    k = 0
    while time.monotonic() - t0 < IDLE_WINDOW_S:
        c = Clock()
        c.clock.sec, c.clock.nanosec = k // 1000, (k % 1000) * 1_000_000
        clock.publish(c)
        k += 1
        col.spin(0.001)
    cpu = (_cpu_ticks(opt.pid) - before) / hz / (time.monotonic() - t0)
    col.close()
    assert cpu < 0.02, f"idle optimizer used {cpu:.1%} of a core"

"""The ROS 2 graph over real DDS: plant, servo and player processes in lockstep and real time.

Each test runs its graph on its own ROS_DOMAIN_ID with localhost-only discovery (conftest
fixtures); the test process observes the topics with raw subscriptions.
"""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexlink_ros.loop.cores import BadMessage, joint_values, reference_run
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import min_jerk, simulate, step

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from flexlink_ros.nodes.common import DATA_QOS  # noqa: E402

TICK_NS = 20_000_000
TOPICS = {"joint_states": JointState, "effort_command": JointState, "command": JointState,
          "plant/state": JointState, "/clock": Clock}


def node_cmd(name: str, *ros_args: str) -> list[str]:
    return [sys.executable, "-m", f"flexlink_ros.nodes.{name}", "--ros-args", *ros_args]


def bringup_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "flexlink_ros.nodes.bringup", *args]


#: The loop's topics besides joint_states: a lockstep graph publishes all of them.
LOOP = ("effort_command", "command", "/clock")
LOOP_WITH_STATE = LOOP + ("plant/state",)


class Collector:
    """A test-process node that records the graph's topics as raw CDR bytes.

    With ``expect`` (topics whose publishers the graph will have) it joins like the recorder:
    joint_states is subscribed only once every expected topic has a matched publisher. A
    lockstep plant waiting for observers starts t = 0 when joint_states is observed, so the
    run cannot begin before this node hears the servo and the player (discovery between two
    processes can take a whole 3 s announcement period here; the plant seeing this node says
    nothing about the servo's writer having matched it).
    """

    def __init__(self, namespace: str = "/flexlink", name: str = "observer",
                 expect: tuple[str, ...] = (), ready_timeout: float = 30.0):
        self.node = Node(name, namespace=namespace)
        self.raw: dict[str, list[bytes]] = {t: [] for t in TOPICS}
        self.subs = {}
        unknown = set(expect) - set(TOPICS) | ({"joint_states"} & set(expect))
        assert not unknown, f"cannot wait for publishers on {sorted(unknown)}"
        self.expect = tuple(expect)
        self._ready_by = time.monotonic() + ready_timeout
        for topic in TOPICS:
            if topic != "joint_states" or not self.expect:
                self._subscribe(topic)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def _subscribe(self, topic: str) -> None:
        self.subs[topic] = self.node.create_subscription(TOPICS[topic], topic,
                                                         self._drainer(topic), DATA_QOS,
                                                         raw=True)

    def unmatched(self) -> list[str]:
        """Expected topics with no matched publisher yet."""
        return [t for t in self.expect if self.subs[t].get_publisher_count() < 1]

    def _join(self) -> None:
        if "joint_states" in self.subs:
            return
        if not self.unmatched() or time.monotonic() > self._ready_by:
            self._subscribe("joint_states")

    def _spin_once(self, timeout: float = 0.01) -> None:
        self._join()
        self.executor.spin_once(timeout_sec=timeout)

    def _drainer(self, topic: str):
        # take everything queued per callback: the executor's per-callback overhead would let
        # a fast lockstep graph run far ahead of the observer
        def callback(data: bytes) -> None:
            out = self.raw[topic]
            out.append(data)
            sub = self.subs[topic]
            with sub.handle:
                while True:
                    got = sub.handle.take_message(sub.msg_type, True)
                    if got is None:
                        break
                    out.append(got[0])
        return callback

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._spin_once()

    def spin_until_exit(self, proc, timeout: float = 60.0, drain: float = 0.3) -> int:
        end = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < end:
            self._spin_once()
        self.spin(drain)
        return proc.poll()

    def spin_until(self, condition, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self._spin_once()
        return condition()

    def messages(self, topic: str) -> list:
        return [deserialize_message(b, TOPICS[topic]) for b in self.raw[topic]]

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0.5)
        self.node.destroy_node()


def stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def valid(msgs, required=("position", "velocity")):
    """The messages a node would accept (the test's own bad messages filtered out)."""
    out = []
    for m in msgs:
        try:
            joint_values(m.name, {"position": m.position, "velocity": m.velocity,
                                  "effort": m.effort}, "hub", required)
        except BadMessage:
            continue
        if m.header.stamp.sec >= 0:
            out.append(m)
    return out


def assert_matches_simulator(col: Collector, res, ticks: int) -> None:
    """Every stream of a lockstep run agrees with simulate() to 1e-9 (in fact exactly)."""
    js = valid(col.messages("joint_states"))
    eff = valid(col.messages("effort_command"), ("effort",))
    cmd = valid(col.messages("command"), ("position",))
    state = valid(col.messages("plant/state"))
    clock = col.messages("/clock")
    n = ticks + 1
    counts = {t: len(v) for t, v in col.raw.items()}
    assert len(js) == n and len(eff) == n and len(cmd) == n + 1, counts
    assert [stamp(m) for m in js] == [k * TICK_NS for k in range(n)]
    assert [stamp(m) for m in eff] == [k * TICK_NS for k in range(n)]
    # the player sends each command one tick ahead: one more than the plant's ticks
    assert [stamp(m) for m in cmd] == [k * TICK_NS for k in range(n + 1)]
    assert [c.clock.sec * 10**9 + c.clock.nanosec for c in clock] == [k * TICK_NS
                                                                      for k in range(n)]
    assert all(list(m.name) == ["hub", "tip"] for m in js)
    theta = np.array([m.position[0] for m in js])
    tip = np.array([m.position[1] for m in js])
    theta_dot = np.array([m.velocity[0] for m in js])
    applied = np.array([m.effort[0] for m in js])
    tau = np.array([m.effort[0] for m in eff])
    theta_c = np.array([m.position[0] for m in cmd])
    assert np.max(np.abs(theta - res.theta_meas)) <= 1e-9
    assert np.max(np.abs(theta_dot - res.theta_dot_meas)) <= 1e-9
    assert np.max(np.abs(tip - res.tip_meas)) <= 1e-12
    assert np.max(np.abs(tau - res.tau)) <= 1e-9
    assert np.max(np.abs(theta_c[:n] - res.theta_c)) == 0.0
    assert applied[0] == 0.0 and np.max(np.abs(applied[1:] - res.tau[:-1])) <= 1e-9
    true_theta = np.array([m.position[0] for m in state])
    true_q = np.array([m.position[1] for m in state])
    assert np.max(np.abs(true_theta - res.theta)) <= 1e-9
    assert np.max(np.abs(true_q - res.q)) <= 1e-15


def run_bringup(spawn, ros_context, *args, namespace="/flexlink", timeout=90.0):
    col = Collector(namespace, expect=LOOP_WITH_STATE)
    proc = spawn(bringup_cmd(*args, "--namespace", namespace, "--wait-for-observers", "1"))
    rc = col.spin_until_exit(proc, timeout)
    col.close()
    assert rc == 0, spawn.output(proc)
    return col, proc


# ------------------------------------------------------------------------------------------

def test_lockstep_matches_simulator_settles_and_is_deterministic(spawn, ros_context, tmp_path):
    from flexlink_ros.bags import read_recording
    params = testbed_params()
    target = math.pi / 2
    res = simulate(params, min_jerk(target, 2.0, 6.0), 6.0)
    args = ("--command", "min_jerk", "--tf", "2", "--duration", "6")

    bag = tmp_path / "mj90"
    a, proc_a = run_bringup(spawn, ros_context, *args, "--record", str(bag))
    assert_matches_simulator(a, res, 300)
    # the recorder (started first, stopped last) has the same run
    rec = read_recording(bag)
    assert len(rec) == 301
    assert np.max(np.abs(rec.theta - res.theta_meas)) <= 1e-9
    assert np.max(np.abs(rec.tau - res.tau)) <= 1e-9
    assert np.array_equal(rec.theta_c, res.theta_c)
    theta_end = deserialize_message(a.raw["plant/state"][-1], JointState).position[0]
    band = params.actuator.coulomb / params.servo.kp
    assert abs(target - theta_end) <= band
    out = spawn.output(proc_a)
    assert "done: reached t = 6 s" in out

    # again, in another namespace (remapped): the same bytes on every topic
    b, _ = run_bringup(spawn, ros_context, *args, namespace="/other")
    for topic in TOPICS:
        assert b.raw[topic] == a.raw[topic], topic

    # all three nodes in one process: the same bytes too
    c, _ = run_bringup(spawn, ros_context, *args, "--single-process")
    for topic in TOPICS:
        assert c.raw[topic] == a.raw[topic], topic


def test_step_with_faster_sensor_substeps_matches_reference(spawn, ros_context):
    params = testbed_params()
    col, _ = run_bringup(spawn, ros_context, "--command", "step", "--duration", "2",
                         "--sensor-rate", "200", "--single-process")
    ref = reference_run(params, step(math.pi / 2, 2.0), 2.0, sensor_rate=200.0)
    js = col.messages("joint_states")
    assert [stamp(m) for m in js] == list(ref.sample_ns)
    assert np.array_equal([m.position[0] for m in js], ref.position[:, 0])
    assert np.array_equal([m.effort[0] for m in js], ref.effort)
    eff = col.messages("effort_command")
    assert np.array_equal([m.effort[0] for m in eff], ref.tau)
    assert len(col.messages("/clock")) == len(js)


def test_bad_messages_are_dropped_and_the_run_is_unchanged(spawn, ros_context):
    params = testbed_params()
    res = simulate(params, min_jerk(math.pi / 2, 2.0, 6.0), 6.0)
    col = Collector(expect=LOOP_WITH_STATE)
    pubs = {}

    def bad(names, pos=(), vel=(), eff=(), sec=0, nanosec=0):
        m = JointState(name=list(names), position=list(pos), velocity=list(vel),
                       effort=list(eff))
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
        return m
    injected = {
        "joint_states": [bad(["hub", "tip"], [math.nan, 0.0], [0.0, 0.0]),
                         bad(["hub", "tip"], [0.0], [0.0, 0.0]),
                         bad(["arm", "tip"], [0.0, 0.0], [0.0, 0.0]),
                         bad(["hub", "tip"], [0.0, 0.0], [math.inf, 0.0], sec=-3)],
        "effort_command": [bad(["hub"], eff=[math.nan]), bad(["hub"], eff=[]),
                           bad(["motor"], eff=[1.0]), bad(["hub", "hub"], eff=[1.0, 1.0])],
        "command": [bad(["hub"], [math.inf], [0.0]), bad(["hub"], [], []),
                    bad(["link"], [1.0], [0.0])],
    }
    proc = spawn(bringup_cmd("--command", "min_jerk", "--tf", "2", "--duration", "6",
                             "--wait-for-observers", "1"))
    end = time.monotonic() + 90
    while proc.poll() is None and time.monotonic() < end:
        if not pubs and col.raw["joint_states"]:
            # publishers only once the run started (an effort publisher would pass for a servo)
            pubs = {t: col.node.create_publisher(JointState, t, DATA_QOS) for t in injected}
        for topic, msgs in (injected.items() if pubs else ()):
            for m in msgs:
                # stamped at the ticks the graph is at, so only the checks can reject them
                k = len(col.raw["joint_states"])
                m.header.stamp.sec = (k * TICK_NS) // 10**9 if m.header.stamp.sec >= 0 else -3
                m.header.stamp.nanosec = (k * TICK_NS) % 10**9
                pubs[topic].publish(m)
        col.spin(0.01)
    col.spin(0.3)
    col.close()
    out = spawn.output(proc)
    assert proc.returncode == 0, out
    assert_matches_simulator(col, res, 300)
    for topic in ("/flexlink/joint_states", "/flexlink/command", "/flexlink/effort_command"):
        assert f"bad message(s) on {topic}" in out, topic
    assert "bad message(s) dropped" in out


def test_plant_keeps_last_safe_command_on_bad_input(spawn, ros_context):
    plant = spawn(node_cmd("plant", "-p", "mode:=realtime", "-p", "watchdog_timeout:=10.0",
                           "-p", "publish_state:=false"))
    col = Collector()
    pub = col.node.create_publisher(JointState, "effort_command", DATA_QOS)
    assert col.spin_until(lambda: len(col.raw["joint_states"]) > 5, 30), spawn.output(plant)
    for _ in range(20):
        pub.publish(JointState(name=["hub"], effort=[0.4]))
        col.spin(0.01)
    for m in [JointState(name=["hub"], effort=[math.nan]), JointState(name=["x"], effort=[9.0]),
              JointState(name=["hub"], effort=[1.0, 2.0]), JointState(name=["hub"], effort=[])]:
        for _ in range(5):
            pub.publish(m)
            col.spin(0.01)
    n = len(col.raw["joint_states"])
    col.spin(0.3)
    efforts = [m.effort[0] for m in col.messages("joint_states")[n:]]
    col.close()
    assert plant.poll() is None, spawn.output(plant)
    assert len(efforts) > 5 and all(e == 0.4 for e in efforts), efforts
    assert "bad message(s) on /flexlink/effort_command" in spawn.output(plant)


def test_watchdog_zeroes_torque_within_100ms_after_servo_is_killed(spawn, ros_context, tmp_path):
    # a slow 100 s move: the servo's torque is never zero when it is killed
    theta = min_jerk(math.pi / 2, 100.0, 100.0)
    traj = tmp_path / "slow.json"
    traj.write_text(json.dumps({"t": [k / 50 for k in range(theta.size)],
                                "theta_c": theta.tolist()}))
    col = Collector(expect=LOOP)
    plant = spawn(node_cmd("plant", "-p", "lockstep_timeout:=0.3", "-p", "wait_for_observers:=1",
                           "-p", "publish_state:=false"))
    servo = spawn(node_cmd("servo"))
    player = spawn(node_cmd("player", "-p", f"trajectory_file:={traj}", "-p", "autostart:=true"))
    assert col.spin_until(lambda: len(col.raw["effort_command"]) > 200, 60), \
        spawn.output(plant)
    servo.send_signal(signal.SIGKILL)
    servo.wait()
    # 0.3 s wall until the plant gives up on the servo, then real time at 50 Hz: wait for 25
    # samples past the watchdog (a loaded machine delays all of it)
    n_killed = len(col.raw["joint_states"])
    assert col.spin_until(lambda: "running on in real time" in Path(plant.stderr_path).read_text()
                          and len(col.raw["joint_states"]) > n_killed + 40, 30), \
        spawn.output(plant)
    spawn.clean_shared_memory()
    js = [(stamp(m), m.effort[0]) for m in col.messages("joint_states")]
    col.close()
    assert plant.poll() is None and player.poll() is None, spawn.output(plant)
    # joint_states effort is the torque applied over the period ending at the stamp. While the
    # servo runs it changes every tick (the command moves); after the servo's last command the
    # amplifier holds it (ZOH), then the watchdog makes it exactly zero for good.
    k_zero = 1 + max(k for k, (_, e) in enumerate(js) if e != 0.0)
    assert len(js) - k_zero >= 10, "the plant did not run on in real time"
    held = js[k_zero - 1][1]
    k_held = k_zero - 1
    while js[k_held - 1][1] == held:
        k_held -= 1
    assert abs(held) > 1e-3
    command_time = js[k_held][0] - TICK_NS      # the last command arrived at this tick
    zero_from = js[k_zero][0] - TICK_NS          # zero torque from here on
    assert [t for t, _ in js[k_held - 5:]] == list(range(js[k_held - 5][0], js[-1][0] + 1,
                                                         TICK_NS))
    assert zero_from - command_time == 100_000_000, (command_time, zero_from, held)
    out = spawn.output(plant)
    assert "running on in real time" in out and "watchdog" in out


def _set(node, service: str, **values):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = node.create_client(SetParameters, service)
    assert client.wait_for_service(timeout_sec=30), service
    req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                            for k, v in values.items()])
    future = client.call_async(req)
    rclpy.spin_until_future_complete(node, future, timeout_sec=10)
    node.destroy_client(client)
    return [(r.successful, r.reason) for r in future.result().results]


def _get(node, service: str, *names):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    client = node.create_client(GetParameters, service)
    assert client.wait_for_service(timeout_sec=30), service
    future = client.call_async(GetParameters.Request(names=list(names)))
    rclpy.spin_until_future_complete(node, future, timeout_sec=10)
    node.destroy_client(client)
    return [parameter_value_to_python(v) for v in future.result().values]


def test_parameter_updates_out_of_range_are_rejected_with_a_reason(spawn, ros_context, tmp_path):
    # the shipped ros_params.yaml reaches nodes in /flexlink (checked with a changed copy)
    shipped = (Path(__file__).resolve().parent.parent / "config" / "ros_params.yaml").read_text()
    changed = tmp_path / "ros_params.yaml"
    changed.write_text(shipped.replace("hold_position: 0.0", "hold_position: 0.25")
                       .replace("watchdog_timeout: 0.1", "watchdog_timeout: 0.2"))
    spawn(node_cmd("servo", "--params-file", str(changed)))
    spawn(node_cmd("plant", "--params-file", str(changed), "-p", "mode:=realtime"))
    spawn(node_cmd("player", "--params-file", str(changed)))
    node = Node("param_test", namespace="/flexlink")
    try:
        assert _get(node, "/flexlink/player/get_parameters", "hold_position",
                    "use_sim_time") == [0.25, True]
        assert _get(node, "/flexlink/plant/get_parameters", "watchdog_timeout") == [0.2]
        srv = "/flexlink/servo/set_parameters"
        (ok, why), = _set(node, srv, kp=-1.0)
        assert not ok and "kp" in why and "range" in why
        (ok, why), = _set(node, srv, kp=0.0)
        assert not ok and "kp must be > 0" in why
        (ok, why), = _set(node, srv, kd=math.nan)
        assert not ok and "kd" in why
        (ok, why), = _set(node, srv, rate=100.0)
        assert not ok and "lockstep" in why
        assert _set(node, srv, kp=2.0, kd=0.1) == [(True, ""), (True, "")]
        (ok, why), = _set(node, "/flexlink/plant/set_parameters", watchdog_timeout=0.0)
        assert not ok and "watchdog_timeout" in why
        (ok, why), = _set(node, "/flexlink/plant/set_parameters", sensor_rate=100.0)
        assert not ok and "read-only" in why
        missing = tmp_path / "nope.json"
        (ok, why), = _set(node, "/flexlink/player/set_parameters", trajectory_file=str(missing))
        assert not ok and "nope.json" in why and "not found" in why
    finally:
        node.destroy_node()


def test_player_services_start_stop_resume_without_jump(spawn, ros_context, tmp_path):
    from std_srvs.srv import SetBool, Trigger
    ramp = np.linspace(0.0, 0.5, 51)   # 1 s at 50 Hz, 0.01 rad per sample
    traj = tmp_path / "ramp.csv"
    traj.write_text("".join(f"{k / 50!r},{float(v)!r}\n" for k, v in enumerate(ramp)))
    player = spawn(node_cmd("player", "-p", "mode:=realtime", "-p", f"trajectory_file:={traj}"))
    col = Collector()

    def call(srv_type, name, **fields):
        client = col.node.create_client(srv_type, f"/flexlink/player/{name}")
        assert client.wait_for_service(timeout_sec=30)
        future = client.call_async(srv_type.Request(**fields))
        assert col.spin_until(future.done, 10)
        return future.result()
    assert col.spin_until(lambda: len(col.raw["command"]) > 5, 30), spawn.output(player)
    assert call(Trigger, "start").success
    col.spin(0.3)
    assert call(Trigger, "stop").success
    col.spin(0.2)
    assert call(SetBool, "play", data=True).success
    col.spin(1.2)
    values = [m.position[0] for m in col.messages("command")]
    col.close()
    assert player.poll() is None
    assert values[0] == 0.0 and values[-1] == pytest.approx(0.5)
    steps = np.abs(np.diff(values))
    assert steps.max() <= 0.01 + 1e-12          # never more than one sample's step
    held = np.nonzero(steps[10:] == 0.0)[0]
    assert held.size >= 5                        # the stop held the value for a while


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _wait_children(pid: int, count: int, timeout: float) -> list[int]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        kids = _children(pid)
        if len(kids) >= count:
            return kids
        time.sleep(0.05)
    return _children(pid)


def _wait_node_children(pid: int, names: tuple[str, ...], timeout: float) -> dict[str, int]:
    """name -> pid of the children of ``pid`` that run ``flexlink-<name>`` (a child counts
    only once it has exec'd its node: between fork and exec it still shows bringup's command
    line)."""
    end = time.monotonic() + timeout
    found: dict[str, int] = {}
    while time.monotonic() < end and len(found) < len(names):
        for kid in _children(pid):
            line = _cmdline(kid)
            for name in names:
                if f"flexlink-{name} " in line or f"nodes.{name} " in line:
                    found[name] = kid
        time.sleep(0.05)
    return found


def test_bringup_reports_a_dead_node_and_stops_the_rest(spawn, ros_context):
    proc = spawn(bringup_cmd("--realtime", "--duration", "60"))
    kids = _wait_node_children(proc.pid, ("plant", "servo", "player"), 60)
    assert len(kids) == 3, spawn.output(proc)
    # kill the servo once it runs the loop (its torque arrives), not at a fixed time: on a
    # loaded machine it may still be starting DDS after a second
    col = Collector()
    running = col.spin_until(lambda: len(col.raw["effort_command"]) > 5, 60)
    col.close()
    assert running, spawn.output(proc)
    started = {pid: _start_time(pid) for pid in kids.values()}
    os.kill(kids["servo"], signal.SIGKILL)
    assert proc.wait(60) == 1, spawn.output(proc)
    spawn.clean_shared_memory()
    out = spawn.output(proc)
    assert "node 'servo' died (killed by SIGKILL)" in out
    # bringup reaped every node (not even a zombie is left; a pid in /proc with another
    # start time is a new process that reused it)
    assert not [p for p, t in started.items() if _start_time(p) == t], out


def _start_time(pid: int) -> int | None:
    """The start time of process ``pid`` (clock ticks since boot), None if there is none."""
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def test_bringup_ctrl_c_stops_every_node_and_finalizes_the_bag(spawn, ros_context, tmp_path):
    bag = tmp_path / "run"
    proc = spawn(bringup_cmd("--realtime", "--duration", "60", "--record", str(bag)))
    kids = _wait_children(proc.pid, 4, 30)
    assert len(kids) == 4, spawn.output(proc)
    col = Collector()
    assert col.spin_until(lambda: len(col.raw["effort_command"]) > 25, 30), spawn.output(proc)
    col.spin(1.0)   # the recorder polls the graph for topics twice a second
    col.close()
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(30) == 130, spawn.output(proc)
    assert all(not Path(f"/proc/{p}").exists() for p in kids), spawn.output(proc)
    from flexlink_ros.bags import read_topics
    topics = read_topics(bag)
    assert len(topics["/flexlink/joint_states"].stamps()) > 20


def test_with_optimizer_plays_its_trajectory_deterministically(spawn, ros_context):
    col = Collector(expect=LOOP_WITH_STATE)
    proc = spawn(bringup_cmd("--with-optimizer", "--tf", "2", "--target-deg", "90",
                             "--duration", "5", "--wait-for-observers", "1"))
    rc = col.spin_until_exit(proc, 120)
    col.close()
    out = spawn.output(proc)
    assert rc == 0, out
    assert "asking /flexlink/optimizer/optimize" in out
    cmd = col.messages("command")
    theta_c = np.array([m.position[0] for m in cmd])
    # the player waited for the design (nothing before t = 0), then played it from t = 0
    assert stamp(cmd[0]) == 0 and theta_c[0] == 0.0
    assert theta_c[-1] == pytest.approx(math.pi / 2, abs=1e-9)
    # and the run is the offline simulation of that command
    res = simulate(testbed_params(), theta_c[:251], 5.0)
    assert_matches_simulator(col, res, 250)

"""The player node: publishes theta_c on ``command`` at the servo rate from a trajectory.

The trajectory is the latest ``trajectory`` message (trajectory_msgs/JointTrajectory,
transient-local, joint "hub") or the file named by the ``trajectory_file`` parameter (JSON
with "t" and "theta_c" lists as ``flexlink optimize --json`` writes, or CSV t,theta_c).
``command`` is JointState ["hub"]: position [theta_c], velocity [theta_c_dot].

Services: ``~/start`` and ``~/stop`` (std_srvs/Trigger), ``~/play`` (std_srvs/SetBool).
Before start the player holds the first value, after the end the last one; stop holds the
last value sent and start resumes from there, so the command never jumps because of the
player (:class:`flexlink_ros.loop.cores.PlayerCore`).

In lockstep the player answers /clock t_k with the command for the next tick t_(k+1) (and for
t_k itself if it has not sent it), so the servo never waits for it.

A player (re)started while the lockstep loop is already running (its first /clock is past
t = 0) cannot see the last command of the player it replaces (that history died with it): it
asks the servo for the theta_c of its last torque (service ``servo/last_setpoint``,
std_srvs/Trigger, answered as JSON) and holds it, so theta_c goes on where it was, or, with no
answer within REJOIN_PATIENCE_S, the hub's measured angle; it plays its trajectory only if that
starts within one sample step of the held value. In real time a player asks the same before
its first command (waiting up to ``join_wait`` for an answer; 0 for a fresh graph).
It warns when /clock stops arriving (the plant died) and keeps running.
"""
from __future__ import annotations

import json
import math
import sys
import time

from rclpy.event_handler import SubscriptionEventCallbacks
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from ..errors import ParameterError
from .common import (CLOCK, COMMAND, DATA_QOS, HUB, INPUT_QOS, TRAJECTORY_INPUT_QOS, JOINT_STATES, MODE,
                     LAST_SETPOINT, PARAMS_FILE, TRAJECTORY, TRAJECTORY_QOS, FlexlinkNode,
                     InputMonitor, MatchGate, RosParam, check_parameter_update, declare_parameters,
                     joint_state, load_node_params, msg_stamp_ns, node_main, observers_parameter,
                     steady_clock, apply_time_rules)
from ..loop.cores import (BadMessage, PlayerCore, check_trajectory, joint_values,
                          load_trajectory_file, period_ns, stamp_ns, trajectory_from_samples)

MAX_CATCH_UP = 1000  # ticks published at once after a clock jump; more are skipped
#: Rejoining: with no answer from the servo within REJOIN_PATIENCE_S (no servo, or discovery
#: slow: after a SIGKILL it was seen to take over a second here) the hub's measured angle is
#: held instead. Meanwhile nothing is sent: the servo, lacking commands, sends no torque either
#: and the plant's watchdog holds the hub.
REJOIN_PATIENCE_S = 5.0

PARAMETERS = [
    PARAMS_FILE,
    MODE,
    RosParam("trajectory_file", "", "JSON (\"t\", \"theta_c\" lists) or CSV t,theta_c to play; "
             "empty: play what arrives on the trajectory topic", default_text="''"),
    RosParam("autostart", False, "start playing as soon as a trajectory is loaded"),
    RosParam("hold_position", 0.0, "theta_c held while no trajectory is loaded, rad",
             -100.0, 100.0),
    RosParam("wait_for_trajectory", False, "publish nothing until a trajectory is loaded (a "
             "lockstep graph then waits at t = 0 for it: deterministic with the optimizer)"),
    RosParam("join_wait", REJOIN_PATIENCE_S, "real time: before the first command, wait up "
             "to this long for the servo's answer to last_setpoint (a restarted player holds it "
             "instead of jumping); 0: start at once (a graph started fresh, as flexlink-bringup "
             "does)", 0.0, 60.0, read_only=True),
    RosParam("rate", lambda p: float(p.servo.rate), "command rate, Hz (real time; in lockstep "
             "it must equal the params file's servo.rate)", 1.0, 1000.0, read_only=True,
             default_text="params file servo.rate"),
    observers_parameter(COMMAND),
]



def trajectory_message_samples(msg: JointTrajectory):
    """(t, theta_c, theta_c_dot or None) of the hub in a JointTrajectory, or BadMessage."""
    names = list(msg.joint_names)
    if HUB not in names:
        raise BadMessage(f"joint names {names} do not include '{HUB}'")
    if len(set(names)) != len(names):
        raise BadMessage(f"duplicate joint names {names}")
    if not msg.points:
        raise BadMessage("the trajectory has no points")
    i = names.index(HUB)
    t, pos, vel = [], [], []
    with_vel = all(len(p.velocities) for p in msg.points)
    for k, p in enumerate(msg.points):
        if len(p.positions) != len(names):
            raise BadMessage(f"point {k} has {len(p.positions)} positions for {len(names)} joints")
        if with_vel and len(p.velocities) != len(names):
            raise BadMessage(f"point {k} has {len(p.velocities)} velocities for {len(names)} "
                             "joints")
        t.append(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9)
        pos.append(p.positions[i])
        if with_vel:
            vel.append(p.velocities[i])
    return t, pos, (vel if with_vel else None)


def checked_file(path: str, rate: float):
    """A trajectory file within the command bounds (ParameterError naming the file if not)."""
    traj = load_trajectory_file(path, rate)
    reason = check_trajectory(traj)
    if reason:
        raise ParameterError(f"refused: {reason}", file=path, field="theta_c")
    return traj


class _Rejoin:
    """What a player joining a running loop has asked and learnt so far."""

    def __init__(self, since: float, from_ns: int, clock_ns: int):
        self.since = since                 # wall time the running loop was seen
        self.from_ns = from_ns             # its first /clock: hub samples from here on
        self.clock_ns = clock_ns           # the latest /clock
        self.client = None                 # servo/last_setpoint
        self.future = None                 # its pending answer
        self.hub: tuple[int, float] | None = None   # newest (stamp, theta) of the plant
        self.hub_sub = None
        self.timer = None


class PlayerNode(FlexlinkNode):
    """The trajectory player (see the module docstring). ``local=True``: driven in-process."""

    def __init__(self, *, local: bool = False, **kwargs):
        super().__init__("player", **kwargs)
        self.params, self.mode = load_node_params(self)
        v = declare_parameters(self, PARAMETERS[2:], self.params)
        self.lockstep = self.mode == "lockstep"
        if self.lockstep and abs(v["rate"] - self.params.servo.rate) > 1e-9:
            raise ParameterError(
                f"in lockstep the player runs at the params file's servo.rate "
                f"({self.params.servo.rate:g} Hz)", field="player:rate", value=v["rate"])
        self.rate = v["rate"]
        self.tick_ns = period_ns(self.rate)
        self.autostart = v["autostart"]
        self.wait_for_trajectory = v["wait_for_trajectory"]
        self.wait_for_observers = v["wait_for_observers"]   # the servo, then these: the gate
        self.core = PlayerCore(v["hold_position"])
        self.cmd_pub = None
        self.local = local
        self._cmd_gate: MatchGate | None = None   # lockstep: first commands wait for matching
        self._last_clock_ns: int | None = None
        self._last_batch: list[JointState] = []   # lockstep: what that clock was answered with
        self._pending = None   # trajectory loaded by the parameter check, applied after set
        if v["trajectory_file"]:
            self._load(checked_file(v["trajectory_file"], self.rate))
        self.add_on_set_parameters_callback(
            lambda ps: check_parameter_update(PARAMETERS, ps, self._check_update))
        self.add_post_set_parameters_callback(self._apply_update)
        apply_time_rules(self, self.mode)
        self._ensure_publisher()
        self.next_tick: int | None = None   # lockstep: first tick not yet published
        self._rejoin: _Rejoin | None = None  # joining a running loop: what to hold, pending
        self._can_rejoin = self.lockstep and not local
        if self.lockstep and not local:
            self.create_loop_subscription(Clock, CLOCK, self.on_clock, INPUT_QOS)
            self.inputs = InputMonitor(self, "no command is sent until the clock is back")
        elif not self.lockstep:
            self.create_timer(1.0 / self.rate, self._realtime_tick, clock=steady_clock())
            self.join_wait = v["join_wait"]
            if not local and self.join_wait > 0:
                self._start_rejoin(None)
        # latched designs (the optimizer's) and default volatile publishers both reach it
        # (two-argument callbacks: rclpy then passes the message info used to take a design
        # that both subscriptions deliver once)
        # a volatile publisher cannot match the transient-local subscription: its twin takes
        # it, so rclpy's "incompatible QoS" warning would be misleading here
        self.traj_sub = self.create_subscription(
            JointTrajectory, TRAJECTORY, lambda msg, info: self.on_trajectory(msg, info),
            TRAJECTORY_QOS,
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda event: None))
        self.traj_sub_volatile = self.create_subscription(
            JointTrajectory, TRAJECTORY, lambda msg, info: self.on_trajectory(msg, info),
            TRAJECTORY_INPUT_QOS)
        self._seen_trajectories: list[tuple[int, int]] = []
        self.create_service(Trigger, "~/start", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_service(SetBool, "~/play", self._srv_play)

    # -- trajectories -------------------------------------------------------------------------
    def _load(self, traj) -> None:
        message = self.core.load(traj)
        log = self.get_logger()
        # one call site per severity: rclpy refuses a call site whose severity changes
        if self.core.blocked:
            log.warning(message)
        else:
            log.info(message)
        if self.autostart:
            ok, why = self.core.start()
            if ok:
                log.info(f"autostart: {why}")
            else:
                log.warning(f"autostart: {why}")
        self._ensure_publisher()

    def _ensure_publisher(self) -> None:
        # Created only once there is something to play when waiting for a trajectory: a
        # lockstep plant starts when it sees this publisher in the graph.
        if self.cmd_pub is None and (self.core.traj is not None or not self.wait_for_trajectory):
            self.cmd_pub = self.create_publisher(JointState, COMMAND, DATA_QOS)
            if self.lockstep and not self.local:
                self._cmd_gate = MatchGate(self, self.cmd_pub,
                                           expected=1 + self.wait_for_observers)

    def on_trajectory(self, msg: JointTrajectory, info: dict | None = None) -> None:
        if info is not None:   # the same sample through both subscriptions: take it once
            key = (info.get("source_timestamp", 0), info.get("publication_sequence_number", 0))
            if key in self._seen_trajectories:
                return
            self._seen_trajectories = self._seen_trajectories[-15:] + [key]
        try:
            t, pos, vel = trajectory_message_samples(msg)
            traj = trajectory_from_samples(t, pos, self.rate, vel, source=self.traj_sub.topic_name)
            reason = check_trajectory(traj)
            if reason:
                raise BadMessage(f"refused: {reason}")
        except (BadMessage, ParameterError) as exc:
            self.drops.drop(self.traj_sub.topic_name, str(exc))
            return
        self._load(traj)

    def _check_update(self, p) -> str:
        if p.name == "trajectory_file":
            self._pending = None
            if p.value:
                try:
                    self._pending = checked_file(p.value, self.rate)
                except ParameterError as exc:
                    return str(exc)
        return ""

    def _apply_update(self, parameters) -> None:
        for p in parameters:
            if p.name == "trajectory_file" and self._pending is not None:
                traj, self._pending = self._pending, None
                self._load(traj)
            elif p.name == "autostart":
                self.autostart = p.value
            elif p.name == "hold_position" and self.core.traj is None:
                self.core.held = p.value

    # -- services -----------------------------------------------------------------------------
    def _reply(self, response, ok: bool, message: str):
        response.success, response.message = ok, message
        # one call site per severity: rclpy refuses a call site whose severity changes
        if ok:
            self.get_logger().info(message)
        else:
            self.get_logger().warning(message)
        return response

    def _srv_start(self, request, response):
        return self._reply(response, *self.core.start())

    def _srv_stop(self, request, response):
        return self._reply(response, *self.core.stop())

    def _srv_play(self, request, response):
        return self._reply(response, *(self.core.start() if request.data else self.core.stop()))

    # -- publishing ---------------------------------------------------------------------------
    def _send(self, stamp: int) -> float:
        theta_c, theta_c_dot = self.core.next()
        msg = joint_state(stamp, ["hub"], [theta_c], [theta_c_dot], [])
        (self._cmd_gate or self.cmd_pub).publish(msg)
        if self.lockstep:
            self._last_batch.append(msg)
        return theta_c

    def advance_to(self, ns: int) -> list[tuple[int, float]]:
        """The clock reads ``ns``: send the commands up to the tick after it.

        Returns the (stamp, theta_c) sent; empty while there is nothing to play
        (``wait_for_trajectory``).
        """
        if self.cmd_pub is None:
            return []
        if ns == self._last_clock_ns:
            # the plant published this time again (its t = 0 went unanswered): the same
            # commands again, in case they went out before the servo's reader was matched
            if self._cmd_gate is None or self._cmd_gate.open:
                for msg in self._last_batch:
                    self.cmd_pub.publish(msg)
            return []
        self._last_clock_ns = ns
        self._last_batch = []
        k = ns // self.tick_ns
        first = k if ns % self.tick_ns == 0 else k + 1
        if self.next_tick is None and ns > 0 and self._can_rejoin:
            # a restart: the loop ran before this player; hold what the servo last used
            if self._rejoin is None:
                self._start_rejoin(ns)
            self._rejoin.clock_ns = ns
            if not self._decide_rejoin():
                return []
        if self.next_tick is None or first < self.next_tick - 2:
            if self.next_tick is not None:
                self.get_logger().info("the clock went back (a new plant?): following it")
            self.next_tick = first
        last = k + 1   # one tick ahead: the servo has the command before the measurement
        if last - self.next_tick >= MAX_CATCH_UP:
            self.next_tick = last - 1
        sent = []
        while self.next_tick <= last:
            stamp = self.next_tick * self.tick_ns
            sent.append((stamp, self._send(stamp)))
            self.next_tick += 1
        return sent

    # -- joining a running loop ---------------------------------------------------------------
    def _start_rejoin(self, ns: int | None) -> None:
        """Ask the servo for its last setpoint (service ``servo/last_setpoint``): in lockstep
        once the first /clock is past t = 0 (``ns``), in real time (``ns`` None) before the
        first command (a servo of a fresh graph answers that it has none)."""
        r = self._rejoin = _Rejoin(since=time.monotonic(), from_ns=ns or 0, clock_ns=ns or 0)
        r.client = self.create_client(Trigger, LAST_SETPOINT)
        if ns is None:
            return   # _realtime_tick decides
        # Subscribed only now: before t = 0 the plant would count this reader as an observer.
        r.hub_sub = self.create_subscription(JointState, JOINT_STATES, self._on_hub, INPUT_QOS)
        r.timer = self.create_timer(0.05, self._rejoin_tick, clock=steady_clock())
        self.get_logger().info(f"the loop is running (t = {ns / 1e9:.3f} s): asking "
                               f"{r.client.srv_name} for the servo's last setpoint")

    def _on_hub(self, msg: JointState) -> None:
        r = self._rejoin
        try:
            theta = joint_values(msg.name, {"position": msg.position}, HUB,
                                 ("position",))["position"]
            stamp = msg_stamp_ns(msg.header)
        except BadMessage:
            return   # the servo counts and reports bad samples
        # transient-local history arrives oldest first: only samples of the running tick on
        # tell where the hub is now
        if r is not None and stamp >= r.from_ns and (r.hub is None or stamp >= r.hub[0]):
            r.hub = (stamp, theta)

    def _rejoin_tick(self) -> None:
        if self._rejoin is not None:
            self.advance_to(self._rejoin.clock_ns)

    def _servo_answer(self) -> tuple[str, float | None]:
        """("setpoint", value), ("none", None) when the servo has none, ("wait", None)."""
        r = self._rejoin
        if r.future is None:
            if r.client.service_is_ready():
                r.future = r.client.call_async(Trigger.Request())
            return "wait", None
        if not r.future.done():
            return "wait", None
        response = r.future.result()
        if response is not None and response.success:
            try:
                value = float(json.loads(response.message)["theta_c"])
                if math.isfinite(value):
                    return "setpoint", value
            except (ValueError, KeyError, TypeError):
                pass
            self.get_logger().warning(f"{r.client.srv_name}: unreadable answer "
                                      f"{response.message!r}")
        return "none", None

    def _decide_rejoin(self) -> bool:
        """Lockstep: True once the value to hold is known (and held); False while waiting."""
        r = self._rejoin
        answer, value = self._servo_answer()
        if answer == "setpoint":
            self._end_rejoin(value, "the servo's last setpoint")
            return True
        if (answer == "none" or time.monotonic() - r.since >= REJOIN_PATIENCE_S) and \
                r.hub is not None:
            self._end_rejoin(r.hub[1], "the hub's measured angle")
            return True
        return False

    def _decide_realtime_join(self) -> bool:
        """Real time: True once it is known whether a loop is running (its setpoint is held)
        or not (a fresh start: play as usual); False while still asking."""
        r = self._rejoin
        answer, value = self._servo_answer()
        if answer == "setpoint":
            self._end_rejoin(value, "the servo's last setpoint")
            return True
        # Even a servo not in sight yet may be running: after a node was SIGKILLed, discovery
        # between the survivors and a new process was seen to take over a second here.
        waited = time.monotonic() - r.since
        if answer == "none" or waited >= self.join_wait:
            self._end_rejoin(None, "")
            why = "the servo has no setpoint" if answer == "none" else \
                f"no servo answered in {waited:.1f} s"
            self.get_logger().info(f"no running loop to join ({why}): starting")
            return True
        return False

    def _end_rejoin(self, value: float | None, what: str) -> None:
        r = self._rejoin
        if r.hub_sub is not None:
            self.destroy_subscription(r.hub_sub)
        if r.timer is not None:
            self.destroy_timer(r.timer)
        self.destroy_client(r.client)
        self._rejoin, self._can_rejoin = None, False
        if value is not None:
            self.get_logger().warning(f"joined a running loop: {self.core.rejoin(value, what)}")

    def on_clock(self, msg: Clock, info: dict) -> None:
        if self.is_history(info):
            return
        try:
            ns = stamp_ns(msg.clock.sec, msg.clock.nanosec)
        except BadMessage as exc:
            self.drops.drop(CLOCK, str(exc))
            return
        self.inputs.seen(CLOCK)
        self.advance_to(ns)

    def _realtime_tick(self) -> None:
        if self.cmd_pub is None:
            return
        if self._rejoin is not None and not self._decide_realtime_join():
            return
        self._send(self.get_clock().now().nanoseconds)


def main(args: list[str] | None = None) -> int:
    return node_main(PlayerNode, "flexlink-player", __doc__, PARAMETERS, args)


if __name__ == "__main__":
    sys.exit(main())

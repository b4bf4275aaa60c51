"""The player node: publishes theta_c on ``command`` at the servo rate from a trajectory.

The trajectory is the latest ``trajectory`` message (trajectory_msgs/JointTrajectory,
transient-local, joint "hub") or the file named by the ``trajectory_file`` parameter (JSON
with "t" and "theta_c" lists as ``flexlink optimize --json`` writes, or CSV t,theta_c).
``command`` is JointState ["hub"]: position [theta_c], velocity [theta_c_dot].

Services: ``~/start`` and ``~/stop`` (std_srvs/Trigger), ``~/play`` (std_srvs/SetBool).
Before start the player holds the first value, after the end the last one; stop holds the
last value sent and start resumes from there, so the command never jumps because of the
player (:class:`flexlink_ros.nodes.cores.PlayerCore`).

In lockstep the player answers /clock t_k with the command for the next tick t_(k+1) (and for
t_k itself if it has not sent it), so the servo never waits for it.

A player (re)started while the lockstep loop is already running (its first /clock is past
t = 0) cannot see the last command of the player it replaces (that history died with it): it
holds the servo's last setpoint (``servo/setpoint``, the theta_c of the servo's last torque),
so theta_c goes on where it was, or, with no servo setpoint within REJOIN_PATIENCE_S, the
hub's measured angle; it plays its trajectory only if that starts within one sample step of
the held value. It warns when /clock stops arriving (the plant died) and keeps running.
"""
from __future__ import annotations

import sys
import time

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from ..errors import ParameterError
from .common import (CLOCK, CLOCK_QOS, COMMAND, DATA_QOS, HUB, JOINT_STATES, MODE,
                     PARAMS_FILE, SETPOINT, TRAJECTORY, TRAJECTORY_QOS, FlexlinkNode,
                     InputMonitor, RosParam, check_parameter_update, declare_parameters,
                     joint_state, load_node_params, msg_stamp_ns, node_main, steady_clock,
                     use_sim_time)
from .cores import (BadMessage, PlayerCore, joint_values, load_trajectory_file, period_ns,
                    stamp_ns,
                    trajectory_from_samples)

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
    RosParam("rate", lambda p: float(p.servo.rate), "command rate, Hz (real time; in lockstep "
             "it must equal the params file's servo.rate)", 1.0, 1000.0, read_only=True,
             default_text="params file servo.rate"),
]

MAX_CATCH_UP = 1000  # ticks published at once after a clock jump; more are skipped
#: Rejoining: the servo's transient-local setpoint history arrives oldest first, in a burst;
#: the newest is taken once none has arrived for REJOIN_SETTLE_S. With no setpoint within
#: REJOIN_PATIENCE_S (no servo, or discovery slow: a whole 3 s announcement period seen) the
#: hub's measured angle is held instead. Meanwhile nothing is sent: the servo, lacking
#: commands, sends no torque either and the plant's watchdog holds the hub.
REJOIN_SETTLE_S = 0.25
REJOIN_PATIENCE_S = 4.0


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


class _Rejoin:
    """What a player joining a running loop has learnt so far."""

    def __init__(self, since: float, from_ns: int, clock_ns: int):
        self.since = since                 # wall time the running loop was seen
        self.from_ns = from_ns             # its first /clock: hub samples from here on
        self.clock_ns = clock_ns           # the latest /clock
        self.setpoint: tuple[int, float] | None = None   # newest (stamp, theta_c) of the servo
        self.last_arrival = since          # wall time of the last setpoint sample
        self.hub: tuple[int, float] | None = None        # newest (stamp, theta) of the plant
        self.subs: list = []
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
        self.core = PlayerCore(v["hold_position"])
        self.cmd_pub = None
        self._pending = None   # trajectory loaded by the parameter check, applied after set
        if v["trajectory_file"]:
            self._load(load_trajectory_file(v["trajectory_file"], self.rate))
        self.add_on_set_parameters_callback(
            lambda ps: check_parameter_update(PARAMETERS, ps, self._check_update))
        self.add_post_set_parameters_callback(self._apply_update)
        if self.lockstep:
            use_sim_time(self)
        self._ensure_publisher()
        self.next_tick: int | None = None   # lockstep: first tick not yet published
        self._rejoin: _Rejoin | None = None  # joining a running loop: what to hold, pending
        self._can_rejoin = self.lockstep and not local
        if self.lockstep and not local:
            self.hot_subscriptions = [self.create_subscription(Clock, CLOCK, self.on_clock,
                                                               CLOCK_QOS)]
            self.inputs = InputMonitor(self, "no command is sent until the clock is back")
        elif not self.lockstep:
            self.create_timer(1.0 / self.rate, self._realtime_tick, clock=steady_clock())
        self.traj_sub = self.create_subscription(JointTrajectory, TRAJECTORY, self.on_trajectory,
                                                 TRAJECTORY_QOS)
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

    def on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            t, pos, vel = trajectory_message_samples(msg)
            traj = trajectory_from_samples(t, pos, self.rate, vel, source=self.traj_sub.topic_name)
        except (BadMessage, ParameterError) as exc:
            self.drops.drop(self.traj_sub.topic_name, str(exc))
            return
        self._load(traj)

    def _check_update(self, p) -> str:
        if p.name == "trajectory_file":
            self._pending = None
            if p.value:
                try:
                    self._pending = load_trajectory_file(p.value, self.rate)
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
        self.cmd_pub.publish(joint_state(stamp, ["hub"], [theta_c], [theta_c_dot], []))
        return theta_c

    def advance_to(self, ns: int) -> list[tuple[int, float]]:
        """The clock reads ``ns``: send the commands up to the tick after it.

        Returns the (stamp, theta_c) sent; empty while there is nothing to play
        (``wait_for_trajectory``).
        """
        if self.cmd_pub is None:
            return []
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
    def _start_rejoin(self, ns: int) -> None:
        # Subscribed only now: before t = 0 the plant would count these readers as observers.
        r = self._rejoin = _Rejoin(since=time.monotonic(), from_ns=ns, clock_ns=ns)
        r.subs = [self.create_subscription(JointState, SETPOINT, self._on_setpoint, DATA_QOS),
                  self.create_subscription(JointState, JOINT_STATES, self._on_hub, DATA_QOS)]
        r.timer = self.create_timer(0.05, self._rejoin_tick, clock=steady_clock())
        self.get_logger().info(f"the loop is running (t = {ns / 1e9:.3f} s): waiting for the "
                               f"servo's last setpoint on {r.subs[0].topic_name}")

    def _sample(self, msg: JointState) -> tuple[int, float] | None:
        try:
            theta = joint_values(msg.name, {"position": msg.position}, HUB,
                                 ("position",))["position"]
            return msg_stamp_ns(msg.header), theta
        except BadMessage:
            return None   # the servo and the plant count and report bad samples

    def _on_setpoint(self, msg: JointState) -> None:
        r, got = self._rejoin, self._sample(msg)
        if r is None or got is None:
            return
        r.last_arrival = time.monotonic()
        if r.setpoint is None or got[0] >= r.setpoint[0]:
            r.setpoint = got

    def _on_hub(self, msg: JointState) -> None:
        r, got = self._rejoin, self._sample(msg)
        # transient-local history arrives oldest first: only samples of the running tick on
        # tell where the hub is now
        if r is None or got is None or got[0] < r.from_ns:
            return
        if r.hub is None or got[0] >= r.hub[0]:
            r.hub = got

    def _rejoin_tick(self) -> None:
        if self._rejoin is not None:
            self.advance_to(self._rejoin.clock_ns)

    def _decide_rejoin(self) -> bool:
        """True once the value to hold is known (and held); False while still waiting."""
        r, now = self._rejoin, time.monotonic()
        if r.setpoint is not None and now - r.last_arrival >= REJOIN_SETTLE_S:
            value, what = r.setpoint[1], "the servo's last setpoint"
        elif r.setpoint is None and r.hub is not None and now - r.since >= REJOIN_PATIENCE_S:
            value, what = r.hub[1], "the hub's measured angle"
        else:
            return False
        for sub in r.subs:
            self.destroy_subscription(sub)
        self.destroy_timer(r.timer)
        self._rejoin, self._can_rejoin = None, False
        self.get_logger().warning(f"joined a running loop: {self.core.rejoin(value, what)}")
        return True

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
        if self.cmd_pub is not None:
            self._send(self.get_clock().now().nanoseconds)


def main(args: list[str] | None = None) -> int:
    return node_main(PlayerNode, "flexlink-player", __doc__, PARAMETERS, args)


if __name__ == "__main__":
    sys.exit(main())

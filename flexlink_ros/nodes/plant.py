"""The plant node: the simulated testbed hardware (motor, hub, flexible link, encoder, amplifier).

Subscribes ``effort_command`` (JointState ["hub"], effort [tau]) and publishes
``joint_states`` (JointState ["hub", "tip"]: position [theta, tip deflection], velocity
[theta_dot, tip rate], effort [applied torque, 0]) at the sensor rate, optionally the true state
on ``plant/state`` (["hub", "mode_1"]: [theta, q1], [theta_dot, q1_dot]), and in lockstep
``/clock``. The physics is :class:`flexlink_ros.simulation.Plant` behind
:class:`flexlink_ros.loop.cores.PlantCore`; this node only moves messages and keeps time.

Lockstep tick protocol (the default): the plant publishes /clock t_k and the sample stamped t_k,
the player answers /clock t_k with the command for t_(k+1) (so the command of each tick is
already there), the servo answers with effort_command stamped t_k once it holds the sample and
the command of t_k, and the plant advances one servo period (N sensor sub-steps) only when that
effort arrives. If the servo stops answering for ``lockstep_timeout`` wall seconds the plant
runs on in real time with the held torque, and the watchdog zeroes it after
``watchdog_timeout`` of plant time, as an amplifier would. The protocol's state and decisions
are :class:`flexlink_ros.loop.lockstep.Lockstep` (no ROS); this node acts on them.
"""
from __future__ import annotations

import sys
import time

from geometry_msgs.msg import Point
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker

from .common import (ACK_WAIT, CLOCK, CLOCK_QOS, COMMAND, DATA_QOS, EFFORT_COMMAND, INPUT_QOS, HUB,
                     JOINT_STATES, LINK_SHAPE, MARKER_QOS, MATCH_PATIENCE_S, MODE, PARAMS_FILE, PLANT_STATE, FlexlinkNode, RosParam,
                     Throttle, WRITER_DEPTH, await_acks, check_parameter_update, declare_parameters, joint_state, load_node_params,
                     msg_stamp_ns, node_main, steady_clock, apply_time_rules)
from ..contract import HUB_FRAME, owner_node
from ..errors import SimulationError
from ..model.shape import link_shape
from ..loop.cores import NS_PER_S, BadMessage, PlantCore, Sample, joint_values
from ..loop.lockstep import Effort, Lockstep, Wait

PARAMETERS = [
    PARAMS_FILE,
    MODE,
    RosParam("sensor_rate", lambda p: float(p.sensor_rate), "joint_states rate, Hz; in lockstep "
             "a whole multiple of the servo rate (the plant sub-steps between servo ticks)",
             1.0, 1000.0, read_only=True, default_text="params file sensor.rate (0: servo.rate)"),
    RosParam("watchdog_timeout", 0.1, "plant-time seconds without an effort command after which "
             "the amplifier applies zero torque", 0.001, 10.0),
    RosParam("publish_state", True, "also publish the true state on plant/state"),
    RosParam("lockstep_timeout", 1.0, "lockstep: wall seconds without the servo's answer after "
             "which the plant runs on in real time with the held torque (watchdog applies)",
             0.01, 3600.0),
    RosParam("duration", 0.0, "plant-time seconds after which the plant stops and exits "
             "(0: run until stopped)", 0.0, 1.0e6),
    RosParam("wait_for_observers", 0, "nodes besides the servo (recorders) that must subscribe "
             "joint_states (and the loop's other topics) before t = 0; in lockstep they also get to "
             "acknowledge every sample", 0, 100),
    RosParam("initial_theta", 0.0, "hub angle at t = 0, rad", -100.0, 100.0, read_only=True),
    RosParam("shape_rate", 25.0, "plant-time rate of the deflected-shape marker on "
             "plant/link_shape (visualization_msgs/Marker, LINE_STRIP in the hub frame), Hz; "
             "0: off", 0.0, 1000.0),
    RosParam("on_model_limit", "rest", "when the model leaves its validity range (tip beyond "
             "model.max_tip_fraction of L, state not finite): rest = put the link at rest at "
             "the hub's angle, torque off until the next command, and run on (no message can "
             "end the plant); stop = stop and exit with code 3", read_only=True,
             choices=("rest", "stop")),
]

#: Real time: an effort stamped further than this from the plant's clock is refused (a stamp
#: of 0, as ``ros2 topic pub`` sends, means "now" and is taken).
STAMP_TOLERANCE_NS = NS_PER_S

UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # an endpoint discovered before its node's name
OBSERVER_PATIENCE_S = 3.0  # an observer that records only some loop topics is not waited for
STARTUP_GRACE_S = 0.1    # wall time between "graph complete" and t = 0
FIRST_ANSWER_WARN_S = 5.0  # no answer to t = 0 for this long: say what may be wrong
FIRST_RESEND_S = MATCH_PATIENCE_S + 1.0  # no answer to t = 0 for this long: publish it again
ACK_EVERY = WRITER_DEPTH // 4  # lockstep samples between waits for observers


class PlantNode(FlexlinkNode):
    """The plant (see the module docstring). ``local=True``: driven in-process (single process)."""

    def __init__(self, *, local: bool = False, **kwargs):
        super().__init__("plant", **kwargs)
        self.params, self.mode = load_node_params(self)
        v = declare_parameters(self, PARAMETERS[2:], self.params)
        self.core = PlantCore(self.params, v["sensor_rate"], v["watchdog_timeout"],
                              v["initial_theta"], v["on_model_limit"])
        self._faults_reported = 0
        self._fault_log = Throttle(1.0)
        self._saturation_log = Throttle(1.0)
        self._saturations_reported = 0
        self.lockstep = self.mode == "lockstep"
        self.local = local
        self.publish_state = v["publish_state"]
        self.protocol = Lockstep(v["lockstep_timeout"], ACK_EVERY, STAMP_TOLERANCE_NS,
                                 FIRST_ANSWER_WARN_S, FIRST_RESEND_S)
        self.wait_for_observers = v["wait_for_observers"]
        self._set_duration(v["duration"])
        self.add_on_set_parameters_callback(
            lambda ps: check_parameter_update(PARAMETERS, ps, self._check_update))
        self.add_post_set_parameters_callback(self._apply_update)
        apply_time_rules(self, self.mode)

        self.js_pub = self.create_publisher(JointState, JOINT_STATES, DATA_QOS)
        self.shape_pub = self.create_publisher(Marker, LINK_SHAPE, MARKER_QOS)
        self._set_shape_rate(v["shape_rate"])
        self.state_pub = self.create_publisher(JointState, PLANT_STATE, DATA_QOS)
        self.clock_pub = self.create_publisher(Clock, CLOCK, CLOCK_QOS) if self.lockstep else None
        self.effort_sub = None
        if not local:
            make = self.create_loop_subscription if self.lockstep else self.create_subscription
            self.effort_sub = make(JointState, EFFORT_COMMAND, self.on_effort, INPUT_QOS)
        self._watchdog_warn = Throttle(1.0)
        self._ack_warn = Throttle(5.0)
        self._wait_log = Throttle(2.0)
        self.started = False
        self._ready_since: float | None = None
        self._observer_seen: dict = {}
        self._unmatched_since: dict[str, float] = {}
        self._last_sent: tuple = ()   # lockstep: the last (joint_states, /clock) published
        self._started_at = time.monotonic()
        if not local:
            self._supervisor = self.create_timer(self.params.servo.period, self._supervise,
                                                 clock=steady_clock())
        self.get_logger().info(
            f"plant ({self.mode}, {self.params.source}): joint_states at "
            f"{self.core.sensor_rate:g} Hz on {self.js_pub.topic_name}, servo period "
            f"{self.params.servo.period * 1000:g} ms, watchdog {self.core.watchdog_timeout:g} s"
            + (f", stops at t = {self.duration:g} s" if self.duration else ""))

    # -- parameters -------------------------------------------------------------------------
    def _set_duration(self, duration: float) -> None:
        self.duration = duration
        self.end_ns = int(round(duration / self.params.servo.period)) * self.core.tick_ns \
            if duration > 0 else None

    def _check_update(self, p) -> str:
        if p.name == "wait_for_observers" and self.started:
            return "wait_for_observers only matters before t = 0; the plant has started"
        return ""

    def _apply_update(self, parameters) -> None:
        for p in parameters:
            if p.name == "watchdog_timeout":
                self.core.set_watchdog_timeout(p.value)
            elif p.name == "publish_state":
                self.publish_state = p.value
            elif p.name == "lockstep_timeout":
                self.protocol.timeout_s = p.value
            elif p.name == "duration":
                self._set_duration(p.value)
            elif p.name == "wait_for_observers":
                self.wait_for_observers = p.value
            elif p.name == "shape_rate":
                self._set_shape_rate(p.value)

    def _set_shape_rate(self, rate: float) -> None:
        self.shape_period_ns = int(NS_PER_S / rate) if rate > 0 else None
        self._next_shape_ns = 0

    def _publish_shape(self, ns: int, q: float) -> None:
        """The deflected link as a LINE_STRIP marker (flexlink_ros.model.shape), in plant
        time steps of 1 / shape_rate."""
        if self.shape_period_ns is None or self.core.now_ns < self._next_shape_ns:
            return
        self._next_shape_ns = self.core.now_ns + self.shape_period_ns
        x, y = link_shape(self.params.link, q, mode_shape=self.params.model.mode_shape)
        m = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, ns="flexlink", id=0)
        m.header.frame_id = HUB_FRAME
        m.header.stamp.sec, m.header.stamp.nanosec = ns // NS_PER_S, ns % NS_PER_S
        m.pose.orientation.w = 1.0
        m.scale.x = 0.005
        m.color.r, m.color.g, m.color.b, m.color.a = 0.2, 0.6, 1.0, 1.0
        m.points = [Point(x=float(a), y=float(b), z=0.0) for a, b in zip(x, y)]
        self.shape_pub.publish(m)

    # -- publishing -------------------------------------------------------------------------
    def _emit(self) -> Sample:
        """Measure, publish the sample (joint_states first: the servo waits for it; then
        /clock in lockstep, then the true state), return it."""
        s = self.core.measure()
        ns = s.stamp_ns if self.lockstep else self.get_clock().now().nanoseconds
        measured = joint_state(ns, ["hub", "tip"], [s.theta, s.tip], [s.theta_dot, s.tip_rate],
                               [s.tau, 0.0])
        self.js_pub.publish(measured)
        if self.lockstep:
            clock = Clock()
            clock.clock.sec = ns // NS_PER_S
            clock.clock.nanosec = ns % NS_PER_S
            self.clock_pub.publish(clock)
            self._last_sent = (measured, clock)
        if self.publish_state:
            self.state_pub.publish(joint_state(ns, ["hub", "mode_1"], [s.true_theta, s.true_q],
                                               [s.true_theta_dot, s.true_q_dot], []))
        self._publish_shape(ns, s.true_q + getattr(self.core.plant, "tip_gain2", 1.0)
                            * self.core.plant.q2)  # effects.second_mode.tip_gain
        if self.lockstep and self.wait_for_observers and not self.local \
                and self.protocol.ack_due():
            self._await_observers()
        return s

    def _await_observers(self) -> None:
        """Let observers (recorders) acknowledge what they have: a lockstep plant runs far
        ahead of a loaded recorder, and a sample that falls out of the writer's history
        before a reader has it is lost to that reader (seen at 1 kHz on 2 busy cores)."""
        for topic in await_acks((self.js_pub, self.clock_pub,
                                 self.state_pub if self.publish_state else None)):
            if self._ack_warn():
                self.get_logger().warning(
                    f"a subscriber of {topic} has not acknowledged samples for "
                    f"{ACK_WAIT.nanoseconds / NS_PER_S:g} s: it may miss some")

    def _step(self) -> Sample | None:
        """One servo period of N sensor sub-steps, publishing every sample; returns the last
        (None if the simulation had to stop)."""
        for _ in range(self.core.substeps):
            try:
                tripped = self.core.step()
            except SimulationError as exc:
                self._fail(exc)
                return None
            if tripped:
                self._warn_watchdog()
            self._report_faults()
            s = self._emit()
        return s

    def _report_faults(self) -> None:
        """Throttled: the model left its validity range and the link was put at rest."""
        n = self.core.model_faults
        if n != self._faults_reported and self._fault_log():
            self.get_logger().error(
                f"the model left its validity range {n - self._faults_reported} time(s) "
                f"({n} in total): {self.core.last_fault}; the link was put at rest at "
                f"theta = {self.core.plant.theta:.6g} rad with the torque off until the next "
                "command (on_model_limit: rest); the samples around it are not physics")
            self._faults_reported = n

    def _fail(self, exc: SimulationError) -> None:
        """The model left its validity range (or diverged): stop, say why, exit with 3."""
        self.protocol.stop()
        self.failure = f"simulation stopped: {exc}"
        self.get_logger().error(self.failure)
        if not self.finished.done():
            self.finished.set_result(False)

    def _warn_watchdog(self) -> None:
        if self._watchdog_warn():
            self.get_logger().warning(
                f"no effort command for {self.core.watchdog_timeout:g} s of plant time "
                f"(t = {self.core.now_ns / NS_PER_S:.3f} s): watchdog, torque set to zero")

    # -- lockstep -----------------------------------------------------------------------------
    def not_ready(self) -> str:
        """Why the lockstep cannot start yet ('' when the graph is complete).

        In lockstep it needs a servo (subscribing joint_states and command, publishing
        effort_command) and a player (publishing command) unless they run in this process;
        in both modes ``wait_for_observers`` other nodes on joint_states (recorders), each
        also subscribed to the other topics of the loop (or OBSERVER_PATIENCE_S after it
        showed up). In real time the plant, like hardware, does not wait for a servo.
        """
        js = self.js_pub.topic_name
        command = self.resolve_topic_name(COMMAND)
        effort = self.resolve_topic_name(EFFORT_COMMAND)
        in_loop = self.lockstep and not self.local   # real time: the hardware just runs
        if in_loop:
            if self.count_publishers(effort) < 1:
                return f"waiting for a servo publishing {effort}"
            if self.count_publishers(command) < 1:
                return f"waiting for a player publishing {command}"
            if self.count_subscribers(command) < 1:
                return f"waiting for a servo subscribing {command}"
        infos = {t: self.get_subscriptions_info_by_topic(t) for t in (js, command, effort, CLOCK)}
        infos["effort publishers"] = self.get_publishers_info_by_topic(effort)
        if self.publish_state:
            infos[self.state_pub.topic_name] = self.get_subscriptions_info_by_topic(
                self.state_pub.topic_name)
        if any(i.node_name == UNKNOWN_NODE for found in infos.values() for i in found):
            # endpoints seen before their node's name (a DDS app without ROS never gets one)
            since = self._observer_seen.setdefault(("", UNKNOWN_NODE), time.monotonic())
            if time.monotonic() - since < OBSERVER_PATIENCE_S:
                return "waiting for the graph to name every endpoint's node"
        nodes = {t: {(i.node_namespace, owner_node(i.node_name)) for i in found}
                 for t, found in infos.items()}
        servos = nodes.pop("effort publishers")
        readers = nodes[js]
        if in_loop and not readers & servos:
            return f"waiting for the servo to subscribe {js}"
        observers = readers - servos
        if len(observers) < self.wait_for_observers:
            return (f"waiting for {self.wait_for_observers} observer(s) (recorders) on {js}, "
                    f"have {len(observers)}")
        if self.wait_for_observers:
            now = time.monotonic()
            for node in sorted(observers):
                first = self._observer_seen.setdefault(node, now)
                missing = [t for t, subs in nodes.items() if node not in subs and
                           (t != CLOCK or self.lockstep)]
                if missing and now - first < OBSERVER_PATIENCE_S:
                    return f"waiting for {node[0].rstrip('/')}/{node[1]} to subscribe {missing}"
        return self._unmatched(infos)

    def _unmatched(self, infos: dict) -> str:
        """Why the DDS endpoints are not matched yet ('' when they are).

        The graph lists an endpoint once discovery announces it, but this node's writer (or
        reader) may match it later; a sample published before that is lost to a volatile
        reader (a recorder would miss t = 0; a servo that misses it gets it again,
        FIRST_RESEND_S later). An endpoint the graph lists but that never matches (an
        incompatible QoS, or across a link) is not waited for beyond MATCH_PATIENCE_S.
        """
        pairs = [(self.js_pub.topic_name, self.js_pub.get_subscription_count(),
                  len(infos[self.js_pub.topic_name]))]
        if self.clock_pub is not None:
            pairs.append((CLOCK, self.clock_pub.get_subscription_count(), len(infos[CLOCK])))
        if self.publish_state:
            state = self.state_pub.topic_name
            pairs.append((state, self.state_pub.get_subscription_count(), len(infos[state])))
        if self.lockstep and not self.local and self.effort_sub is not None:
            pairs.append((self.effort_sub.topic_name, self.effort_sub.get_publisher_count(),
                          len(infos["effort publishers"])))
        now = time.monotonic()
        for topic, matched, listed in pairs:
            if matched >= listed:
                self._unmatched_since.pop(topic, None)
                continue
            since = self._unmatched_since.setdefault(topic, now)
            if now - since < MATCH_PATIENCE_S:
                return f"waiting for {topic}: {matched} of {listed} endpoint(s) matched"
        return ""

    def start_lockstep(self) -> Sample:
        """Publish the sample of t = 0 and wait for its effort."""
        self.started = True
        self._started_at = time.monotonic()
        s = self._emit()
        self.protocol.wait_for(s.stamp_ns, time.monotonic())
        self.get_logger().info("lockstep started: t = 0 published")
        return s

    def answer(self, tau: float) -> Sample | None:
        """The servo's torque for the awaited tick: advance one servo period.

        Returns the sample of the next tick, or None when the plant has finished (``duration``
        reached, or the simulation had to stop: ``failure``).
        """
        if self.protocol.answer():
            self.get_logger().info(f"servo answered tick t = "
                                   f"{self.protocol.awaiting / NS_PER_S:.3f} s: lockstep resumed")
        self._command(tau)
        if self.protocol.reached(self.end_ns):
            self._finish()
            return None
        s = self._step()
        if s is not None:
            self.protocol.wait_for(s.stamp_ns, time.monotonic())
        return s

    def _finish(self) -> None:
        self.protocol.stop()
        if not self.finished.done():
            sim = self.core.now_ns / NS_PER_S
            wall = time.monotonic() - self._started_at
            self.get_logger().info(
                f"reached t = {sim:g} s: done in {wall:.3f} s of wall time "
                f"({sim / max(wall, 1e-9):.1f}x real time; {self.drops.total} bad message(s) "
                f"dropped, {self.core.watchdog_trips} watchdog trip(s))")
            self.finished.set_result(True)

    def on_effort(self, msg: JointState, info: dict) -> None:
        if self.is_history(info):
            return
        try:
            tau = joint_values(msg.name, {"effort": msg.effort}, HUB, ("effort",))["effort"]
            stamp = msg_stamp_ns(msg.header)
        except BadMessage as exc:
            self.drops.drop(self.effort_sub.topic_name, str(exc))
            return
        topic = self.effort_sub.topic_name
        if not self.lockstep:
            now = self.get_clock().now().nanoseconds
            if stamp and abs(stamp - now) > STAMP_TOLERANCE_NS:
                self.drops.drop(topic, f"stamp {stamp / NS_PER_S:.3f} s is more than "
                                f"{STAMP_TOLERANCE_NS / NS_PER_S:g} s from the plant's clock "
                                f"({now / NS_PER_S:.3f} s)")
                return
            self._command(tau)
            return
        verdict = self.protocol.receive(stamp)
        awaiting = self.protocol.awaiting
        if verdict is Effort.ANSWER:
            self.answer(tau)
        elif verdict is Effort.HOLD:
            # running on in real time: a servo that is back but behind, or an unstamped
            # command (stamp 0, as ``ros2 topic pub`` sends), is held like hardware holds it
            self._command(tau)
        elif verdict is Effort.OUT_OF_WINDOW:
            self.drops.drop(topic, f"stamp {stamp / NS_PER_S:.3f} s is not within "
                            f"{STAMP_TOLERANCE_NS / NS_PER_S:g} s before the plant's t = "
                            f"{awaiting / NS_PER_S:.3f} s")
        elif verdict is Effort.STALE and stamp == 0:
            # what `ros2 topic pub` sends: in lockstep only the servo's answer for the awaited
            # tick moves the plant, so say why nothing happens
            self.drops.drop(topic, "unstamped effort (stamp 0) in lockstep: only the "
                            "servo's answer stamped with the awaited tick is taken")
        elif verdict is Effort.AHEAD:
            self.drops.drop(topic, f"stamp {stamp / NS_PER_S:.3f} s is ahead of the "
                            f"tick the plant waits for ({awaiting / NS_PER_S:.3f} s)")

    def _command(self, tau: float) -> None:
        """Hand a torque to the amplifier; say (throttled) when it had to clamp."""
        if self.core.set_command(tau) and self._saturation_log():
            n = self.core.saturations
            self.get_logger().warning(
                f"{n - self._saturations_reported} effort command(s) beyond the amplifier's "
                f"torque limit +-{self.core.torque_limit:g} N m ({n} in total, last "
                f"{tau:.6g} N m): clamped")
            self._saturations_reported = n

    def _supervise(self) -> None:
        """Lockstep housekeeping at the servo rate (wall clock): start, stalls, free-run."""
        if self.finished.done():
            return
        now = time.monotonic()
        if not self.started:
            reason = self.not_ready()
            if reason:
                self._ready_since = None
                if self._wait_log():
                    self.get_logger().info(reason)
            elif self._ready_since is None:
                self._ready_since = now
            elif now - self._ready_since >= STARTUP_GRACE_S:
                if self.lockstep:
                    self.start_lockstep()
                else:
                    self._start_realtime()
            return
        if not self.lockstep:
            return
        protocol = self.protocol
        waited = now - protocol.wait_since
        action = protocol.supervise(now)
        if action is Wait.NOTHING:
            return
        if action is Wait.RESEND:
            # the same messages again (the sensor noise is not drawn twice): the servo, the
            # player and a recorder that matched late get t = 0; the servo answers a repeat
            measured, clock = self._last_sent
            self.js_pub.publish(measured)
            self.clock_pub.publish(clock)
            self.get_logger().info(f"no effort command for t = 0 after {waited:.1f} s: "
                                   "published t = 0 again")
            return
        if action is Wait.WARN_FIRST:
            self.get_logger().warning(
                f"no effort command for t = 0 after {waited:.0f} s: is the servo running "
                f"in lockstep with the same params file (servo.rate)?")
            return
        if action is Wait.LOST:
            self.get_logger().warning(
                f"no effort command for tick t = {protocol.awaiting / NS_PER_S:.3f} s within "
                f"{protocol.timeout_s:g} s: running on in real time with the held torque")
        if protocol.reached(self.end_ns):
            self._finish()
            return
        s = self._step()
        if s is not None:
            protocol.wait_for(s.stamp_ns, now)

    # -- real time ----------------------------------------------------------------------------
    def _start_realtime(self) -> None:
        self.destroy_timer(self._supervisor)
        self.started = True
        self._started_at = time.monotonic()
        self._last_wall_ns = time.monotonic_ns()
        self.create_timer(1.0 / self.core.sensor_rate, self._realtime_tick, clock=steady_clock())
        self._emit()
        self.get_logger().info("real time started: t = 0 published")

    def _realtime_tick(self) -> None:
        if self.finished.done():
            return
        now = time.monotonic_ns()
        elapsed = now - self._last_wall_ns
        self._last_wall_ns = now
        if elapsed > NS_PER_S // 4:
            self.get_logger().warning(f"timer stalled {elapsed / 1e6:.0f} ms: advancing 250 ms")
            elapsed = NS_PER_S // 4
        try:
            tripped = self.core.step_wall(elapsed)
        except SimulationError as exc:
            self._fail(exc)
            return
        if tripped:
            self._warn_watchdog()
        self._report_faults()
        self._emit()
        if self.end_ns is not None and self.core.now_ns >= self.end_ns:
            self._finish()


def main(args: list[str] | None = None) -> int:
    return node_main(PlantNode, "flexlink-plant", __doc__, PARAMETERS, args)


if __name__ == "__main__":
    sys.exit(main())

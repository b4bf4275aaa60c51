"""The servo node: the PD law tau = Kp (theta_c - theta) - Kd theta_dot at 50 Hz with ZOH.

Subscribes ``joint_states`` (the hub's measured angle and rate) and ``command`` (theta_c),
publishes ``effort_command`` (JointState ["hub"], effort [tau]). Its service
``~/last_setpoint`` (std_srvs/Trigger) answers the theta_c its last torque was computed for, as
JSON ``{"theta_c": rad, "stamp_ns": int}`` (success false before the first torque): a player
restarted mid-run continues from it without a jump. The law is
:func:`flexlink_ros.simulation.pd_torque` behind :class:`flexlink_ros.loop.cores.ServoCore`.

In lockstep the servo answers each servo tick t_k exactly once, when it holds both the
measurement and the command stamped t_k, and stamps the torque t_k. In real time it runs on
its own wall-clock timer and uses the latest measurement and command (transport delay and
timer jitter are then part of the loop, as on hardware).
"""
from __future__ import annotations

import json
import sys
import time

from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from .common import (COMMAND, DATA_QOS, INPUT_QOS, EFFORT_COMMAND, HUB, JOINT_STATES, MODE, PARAMS_FILE,
                     FlexlinkNode, InputMonitor, RosParam, check_parameter_update,
                     declare_parameters, joint_state, MatchGate, load_node_params, msg_stamp_ns, node_main,
                     observers_parameter,
                     steady_clock, apply_time_rules)
from ..loop.cores import BadMessage, PeriodStats, ServoCore, joint_values, period_ns
from ..contract import check_command
from ..errors import ParameterError

PARAMETERS = [
    PARAMS_FILE,
    MODE,
    RosParam("kp", lambda p: float(p.servo.kp), "proportional gain Kp, N m/rad (> 0)",
             0.0, 1000.0, default_text="params file servo.kp"),
    RosParam("kd", lambda p: float(p.servo.kd), "derivative gain Kd, N m s/rad", 0.0, 100.0,
             default_text="params file servo.kd"),
    RosParam("rate", lambda p: float(p.servo.rate), "PD update rate, Hz (real time; in lockstep "
             "it must equal the params file's servo.rate, whose ticks the plant keeps)",
             1.0, 1000.0, default_text="params file servo.rate"),
    observers_parameter(EFFORT_COMMAND),
]


class ServoNode(FlexlinkNode):
    """The PD servo (see the module docstring). ``local=True``: driven in-process."""

    def __init__(self, *, local: bool = False, **kwargs):
        super().__init__("servo", **kwargs)
        self.params, self.mode = load_node_params(self)
        v = declare_parameters(self, PARAMETERS[2:], self.params)
        self.lockstep = self.mode == "lockstep"
        if v["kp"] <= 0:
            raise ParameterError("kp must be > 0", field="servo:kp", value=v["kp"])
        if self.lockstep and abs(v["rate"] - self.params.servo.rate) > 1e-9:
            raise ParameterError(
                f"in lockstep the servo runs at the params file's servo.rate "
                f"({self.params.servo.rate:g} Hz); change the file instead", field="servo:rate",
                value=v["rate"])
        self.rate = v["rate"]
        self.core = ServoCore(v["kp"], v["kd"], period_ns(self.rate))
        self.add_on_set_parameters_callback(
            lambda ps: check_parameter_update(PARAMETERS, ps, self._check_update))
        self.add_post_set_parameters_callback(self._apply_update)
        apply_time_rules(self, self.mode)
        self.effort_pub = self.create_publisher(JointState, EFFORT_COMMAND, DATA_QOS)
        # lockstep: the first torques wait until every listed reader (plant, recorders) is matched
        self._gate = MatchGate(self, self.effort_pub, expected=1 + v["wait_for_observers"]) \
            if self.lockstep and not local else None
        self._last_effort: JointState | None = None
        self._setpoint_stamp: int | None = None
        self.create_service(Trigger, "~/last_setpoint", self._srv_last_setpoint)
        self.js_sub = self.cmd_sub = None
        self._js_seq: int | None = None   # last joint_states publication sequence number
        if not local:
            make = self.create_loop_subscription if self.lockstep else self.create_subscription
            self.js_sub = make(JointState, JOINT_STATES, self.on_joint_state, INPUT_QOS)
            self.cmd_sub = make(JointState, COMMAND, self.on_command, INPUT_QOS)
        self.timing = PeriodStats(1.0 / self.rate)
        self.inputs = InputMonitor(self, "no torque is sent without a fresh measurement "
                                   "and command" if self.lockstep else "torque from the last "
                                   "values received")
        self._timer = None
        if not self.lockstep:
            self._timer = self.create_timer(1.0 / self.rate, self._realtime_tick,
                                            clock=steady_clock())
            self.create_timer(10.0, self._log_timing, clock=steady_clock())
        self.get_logger().info(f"servo ({self.mode}): Kp {self.core.kp:g} N m/rad, "
                               f"Kd {self.core.kd:g} N m s/rad at {self.rate:g} Hz")

    # -- parameters -------------------------------------------------------------------------
    def _check_update(self, p) -> str:
        if p.name == "kp" and not p.value > 0:
            return f"kp must be > 0 (got {p.value!r}): with Kp = 0 the servo holds no position"
        if p.name == "rate" and self.lockstep and abs(p.value - self.params.servo.rate) > 1e-9:
            return (f"in lockstep the servo runs at the params file's servo.rate "
                    f"({self.params.servo.rate:g} Hz), the plant's tick; change the file")
        return ""

    def _apply_update(self, parameters) -> None:
        for p in parameters:
            if p.name == "kp":
                self.core.kp = p.value
            elif p.name == "kd":
                self.core.kd = p.value
            elif p.name == "rate" and p.value != self.rate:
                self.rate = p.value
                self.core.tick_ns = period_ns(p.value)
                self.timing = PeriodStats(1.0 / p.value)
                if self._timer is not None:
                    self.destroy_timer(self._timer)
                    self._timer = self.create_timer(1.0 / p.value, self._realtime_tick,
                                                    clock=steady_clock())
            else:
                continue
            self.get_logger().info(f"{p.name} set to {p.value:g}")

    # -- messages ---------------------------------------------------------------------------
    def _publish(self, stamp: int, tau: float) -> None:
        msg = joint_state(stamp, ["hub"], [], [], [tau])
        (self._gate or self.effort_pub).publish(msg)
        self._last_effort = msg
        self._setpoint_stamp = stamp

    def _srv_last_setpoint(self, request, response):
        if self._setpoint_stamp is None or self.core.setpoint is None:
            response.success = False
            response.message = "no setpoint yet: the servo has not computed a torque"
        else:
            response.success = True
            response.message = json.dumps({"theta_c": self.core.setpoint,
                                           "stamp_ns": self._setpoint_stamp})
        return response

    def on_joint_state(self, msg: JointState, info: dict) -> None:
        if self.is_history(info):
            return
        try:
            v = joint_values(msg.name, {"position": msg.position, "velocity": msg.velocity,
                                        "effort": msg.effort}, HUB, ("position", "velocity"),
                             ("effort",))
            stamp = msg_stamp_ns(msg.header)
        except BadMessage as exc:
            self.drops.drop(self.js_sub.topic_name, str(exc))
            return
        reason = self.core.check_measurement(v["position"], v["velocity"])
        if reason:
            self.drops.drop(self.js_sub.topic_name, reason)
            return
        self.inputs.seen(self.js_sub.topic_name)
        if not self.lockstep:
            self.core.latest_meas = (stamp, v["position"], v["velocity"])
            return
        self._follow_restarted_plant(stamp, info)
        if stamp == self.core.last_ns and self._last_effort is not None and self._gate.open:
            # the plant published this tick again: its answer may have been lost (sent before
            # the plant's reader was matched); the plant ignores a second copy
            self.effort_pub.publish(self._last_effort)
            return
        tau = self.core.add_measurement(stamp, v["position"], v["velocity"])
        if tau is not None:
            self._publish(stamp, tau)

    def _follow_restarted_plant(self, stamp: int, info: dict | None) -> None:
        """A new plant process starts its clock at 0 again: its writer's sequence numbers
        start over too. Only both together reset the pairing (not a late duplicate)."""
        seq = info.get("publication_sequence_number") if info else None
        if (seq is not None and self._js_seq is not None and seq < self._js_seq
                and stamp < self.core.last_ns):
            self.core.reset()
            self.get_logger().info(f"joint_states started over at t = {stamp / 1e9:g} s "
                                   "(a new plant): following its clock")
        if seq is not None:
            self._js_seq = seq

    def on_command(self, msg: JointState, info: dict) -> None:
        if self.is_history(info):
            return
        try:
            v = joint_values(msg.name, {"position": msg.position, "velocity": msg.velocity},
                             HUB, ("position",), ("velocity",))
            stamp = msg_stamp_ns(msg.header)
        except BadMessage as exc:
            self.drops.drop(self.cmd_sub.topic_name, str(exc))
            return
        reason = check_command(v["position"], v["velocity"])
        if reason:
            self.drops.drop(self.cmd_sub.topic_name, reason)
            return
        self.inputs.seen(self.cmd_sub.topic_name)
        if not self.lockstep:
            self.core.latest_cmd = (stamp, v["position"])
            return
        tau = self.core.add_command(stamp, v["position"])
        if tau is not None:
            self._publish(stamp, tau)

    def answer(self, stamp: int, theta_c: float, theta: float, theta_dot: float) -> float:
        """In-process lockstep: the torque of one tick, published and returned."""
        tau = self.core.torque(theta_c, theta, theta_dot)
        self._publish(stamp, tau)
        return tau

    # -- real time ----------------------------------------------------------------------------
    def _realtime_tick(self) -> None:
        self.timing.add(time.monotonic())
        tau = self.core.latest_torque()
        if tau is not None:
            self._publish(self.get_clock().now().nanoseconds, tau)

    def _log_timing(self) -> None:
        s = self.timing.summary()
        if s.get("count", 0) > 2:
            self.get_logger().info(
                f"servo period over the last {s['count']} ticks: p50 {s['period_p50_ms']:.3f} ms,"
                f" jitter p50 {s['jitter_p50_us']:.0f} us, p99 {s['jitter_p99_us']:.0f} us, "
                f"max {s['jitter_max_us']:.0f} us")
        self.timing = PeriodStats(1.0 / self.rate)


def main(args: list[str] | None = None) -> int:
    return node_main(ServoNode, "flexlink-servo", __doc__, PARAMETERS, args)


if __name__ == "__main__":
    sys.exit(main())

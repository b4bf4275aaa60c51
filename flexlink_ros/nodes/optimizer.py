"""The optimizer node: designs a slew on request and publishes it for the player.

    ros2 run flexlink_ros optimizer --ros-args -p model:=high_fidelity -p tf:=2.0
    ros2 service call /flexlink/optimizer/optimize std_srvs/srv/Trigger

The problem is the node's parameters (validated as a whole whenever one changes: a value that
makes the problem invalid is rejected with the reason). ``~/optimize`` (std_srvs/Trigger) runs
:func:`flexlink_ros.optimization.optimize` with a snapshot of them, publishes the 50 Hz command
on ``trajectory`` (/flexlink/trajectory by default: trajectory_msgs/JointTrajectory, joint
"hub", transient-local, reliable, depth 1) and answers with compact JSON (cost, residuals,
iterations, wall time, playback figures), or success=false and the reason. The solve runs on
its own callback group of a multi-threaded executor, so parameter services keep answering;
a request while a solve is running is answered "busy".
"""
from __future__ import annotations

import json
import math
import os
import sys
import threading
import time

import rclpy
from builtin_interfaces.msg import Duration
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ..jsonsafe import plain as _plain, write_json
from ..errors import FlexlinkError
from ..optimization import MODELS, DesignResult, SlewProblem, optimize
from ..params import default_params_path, load_params
from .common import HUB, NAMESPACE, TRAJECTORY, TRAJECTORY_QOS, FlexlinkNode
from .dds import dds_profile_env

_D = SlewProblem()


def _float(desc, lo, hi):
    return ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_DOUBLE,
                               floating_point_range=[FloatingPointRange(from_value=lo,
                                                                        to_value=hi)])


def _int(desc, lo, hi):
    return ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_INTEGER,
                               integer_range=[IntegerRange(from_value=lo, to_value=hi, step=1)])


# name -> (default, descriptor): the problem of flexlink_ros.optimization.SlewProblem
PARAMETERS = {
    "model": ("high_fidelity", ParameterDescriptor(
        description="design model and formulation: " + " | ".join(MODELS),
        type=ParameterType.PARAMETER_STRING)),
    "target": (_D.target, _float("target hub angle, rad", -math.pi, math.pi)),
    "tf": (_D.tf, _float("move time, s (whole servo periods)", 0.0, 60.0)),
    "intervals": (_D.intervals, _int("piecewise-constant rate intervals N", 1, 1000)),
    "terminal_weight": (_D.terminal_weight,
                        _float("second-order: weight on theta_dot(tf)^2", 0.0, 1e6)),
    "stage1_weights": (list(_D.stage1_weights), ParameterDescriptor(
        description="high-fidelity stage 1: weights of theta_dot^2, (tip/L)^2, (tip_rate/L)^2",
        type=ParameterType.PARAMETER_DOUBLE_ARRAY)),
    "effort_weight": (_D.effort_weight, _float("stage 2: weight on int u^2 dt", 0.0, 1e6)),
    "stage2_terminal_weight": (_D.stage2_terminal_weight,
                               _float("stage 2: weight on theta_dot(tf)^2", 0.0, 1e6)),
    "robust_frequency": (_D.robust_frequency, _float(
        "robust high-fidelity design: flexible frequency uncertain by -+r, relative (0: off, "
        "the paper's design)", 0.0, 0.95)),
    "robust_coulomb": (_D.robust_coulomb, _float(
        "robust design: Coulomb friction uncertain by -+c, relative (0: known)", 0.0, 0.95)),
    "robust_tip_mass": (_D.robust_tip_mass, _float(
        "robust design: tip mass uncertain by -+m, relative (0: known)", 0.0, 0.95)),
    "robust_inertia": (_D.robust_inertia, _float(
        "robust design: hub inertia uncertain by -+j, relative (0: known)", 0.0, 0.95)),
    "robust_weight": (_D.robust_weight, _float(
        "robust design: cost of a 1 mm residual tip on every sampled model", 0.0, 1e6)),
    "robust_torque_ratio": (_D.robust_torque_ratio, _float(
        "robust design: |tau| bound in units of the paper design's peak torque", 0.01, 100.0)),
    "torque_limit": (0.0, _float("|tau| bound of the high-fidelity design, N m (0: the "
                                 "parameter file's torque_saturation, else none)", 0.0, 100.0)),
    "friction_smoothing": (_D.friction_smoothing,
                           _float("eps of cd tanh(theta_dot/eps), rad/s", 1e-6, 10.0)),
    "substeps": (_D.substeps, _int("RK4 steps per servo period of the design model", 1, 64)),
    "max_iterations": (_D.max_iterations, _int("SLSQP iterations per stage", 1, 100000)),
    "window": (4.0, _float("playback: residual window after tf, s", 0.02, 600.0)),
    "params_file": ("", ParameterDescriptor(
        description="testbed parameter YAML ('' = the shipped config/testbed.yaml)",
        type=ParameterType.PARAMETER_STRING)),
    "result_file": ("", ParameterDescriptor(
        description="write each result as JSON to this file ('' = do not)",
        type=ParameterType.PARAMETER_STRING)),
    "publish": (True, ParameterDescriptor(
        description="publish a successful design on the trajectory topic",
        type=ParameterType.PARAMETER_BOOL)),
}


def problem_from_values(values: dict):
    """(Params, SlewProblem, model, window) from parameter values; raises FlexlinkError."""
    path = values["params_file"] or str(default_params_path())
    params = load_params(path)
    model = values["model"]
    if model not in MODELS:
        raise FlexlinkError(f"model {model!r}: must be one of {', '.join(MODELS)}")
    weights = tuple(float(w) for w in values["stage1_weights"])
    problem = SlewProblem(
        target=float(values["target"]), tf=float(values["tf"]), intervals=int(values["intervals"]),
        terminal_weight=float(values["terminal_weight"]), stage1_weights=weights,
        effort_weight=float(values["effort_weight"]),
        stage2_terminal_weight=float(values["stage2_terminal_weight"]),
        torque_limit=float(values["torque_limit"]) or None,
        friction_smoothing=float(values["friction_smoothing"]),
        substeps=int(values["substeps"]), max_iterations=int(values["max_iterations"]),
        robust_frequency=float(values["robust_frequency"]),
        robust_weight=float(values["robust_weight"]),
        robust_coulomb=float(values["robust_coulomb"]),
        robust_tip_mass=float(values["robust_tip_mass"]),
        robust_inertia=float(values["robust_inertia"]),
        robust_torque_ratio=float(values["robust_torque_ratio"]))
    problem.validate(params, model)
    if model == "second_order":
        if params.second_order is None:
            raise FlexlinkError(f"{path}: the second_order model needs a 'second_order' section")
        if problem.torque_limit is not None:
            raise FlexlinkError("torque_limit must be 0 for the second_order model (it has no "
                                "torque)")
    return params, problem, model, float(values["window"])


def trajectory_message(result: DesignResult) -> JointTrajectory:
    """One point per servo tick: positions [theta_c], velocities [theta_c_dot], time_from_start."""
    msg = JointTrajectory()
    msg.joint_names = [HUB]  # header.stamp zero: start on receipt
    for t, th, w in zip(result.t, result.theta_c, result.theta_c_dot):
        ns = int(round(float(t) * 1e9))
        point = JointTrajectoryPoint(positions=[float(th)], velocities=[float(w)])
        point.time_from_start = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        msg.points.append(point)
    return msg


def response_text(result: DesignResult, topic: str | None) -> str:
    """Compact JSON for the Trigger response."""
    d = {"model": result.model, "cost": result.cost,
         "constraint_residuals": result.constraint_residuals, "iterations": result.iterations,
         "solve_time_s": round(result.solve_time_s, 6),
         "playback": result.playback.as_dict() if result.playback else None,
         "points": int(result.t.size), "tf_s": result.tf, "target_rad": result.target,
         "published": topic}
    return json.dumps(_plain(d), separators=(",", ":"))


class OptimizerNode(FlexlinkNode):
    """Thin adapter: parameters -> SlewProblem -> optimize() -> JointTrajectory."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", NAMESPACE)
        super().__init__("optimizer", **kwargs)
        for name, (default, desc) in PARAMETERS.items():
            self.declare_parameter(name, default, desc)
        self._values = {name: self.get_parameter(name).value for name in PARAMETERS}
        self._values_lock = threading.Lock()
        self._busy = threading.Lock()
        self._busy_since = 0.0
        self.last_result: DesignResult | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._publisher = self.create_publisher(JointTrajectory, TRAJECTORY, TRAJECTORY_QOS)
        # solves run on their own reentrant group: a second request is answered (busy) while
        # the first one solves, and the default group keeps serving parameter services
        self._solve_group = ReentrantCallbackGroup()
        self._service = self.create_service(Trigger, "~/optimize", self._on_optimize,
                                            callback_group=self._solve_group)
        try:
            problem_from_values(self._values)
        except FlexlinkError as exc:  # keep running: requests answer with the reason
            self.get_logger().error(f"the configured problem is invalid: {exc}")
        self.get_logger().info(
            f"ready: {self.get_fully_qualified_name()}/optimize (std_srvs/Trigger) publishes on "
            f"{self._publisher.topic_name}")

    # -- parameters -----------------------------------------------------------------------
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        with self._values_lock:
            candidate = dict(self._values)
            for p in parameters:
                if p.name in candidate:
                    candidate[p.name] = p.value
            try:
                if len(candidate["stage1_weights"]) != 3:
                    raise FlexlinkError("stage1_weights needs three values")
                problem_from_values(candidate)
            except FlexlinkError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            except (TypeError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=f"bad value: {exc}")
            self._values = candidate
        return SetParametersResult(successful=True)

    # -- service --------------------------------------------------------------------------
    def _on_optimize(self, request, response):
        if not self._busy.acquire(blocking=False):
            response.success = False
            response.message = (f"busy: a solve has been running for "
                                f"{time.monotonic() - self._busy_since:.2f} s")
            return response
        try:
            self._busy_since = time.monotonic()
            with self._values_lock:
                values = dict(self._values)
            self._solve(values, response)
        finally:
            self._busy.release()
        return response

    def _solve(self, values: dict, response) -> None:
        log = self.get_logger()
        try:
            params, problem, model, window = problem_from_values(values)
            result = optimize(params, problem, model, window=window)
        except FlexlinkError as exc:
            response.success = False
            response.message = str(exc)
            log.warning(f"optimize failed: {exc}")
            self._write_result(values, {"model": values["model"], "success": False,
                                        "message": str(exc)})
            return
        except Exception as exc:  # noqa: BLE001 - a node keeps serving whatever happened
            response.success = False
            response.message = f"internal error: {type(exc).__name__}: {exc}"
            log.error(response.message)
            return
        self.last_result = result
        topic = None
        if values["publish"]:
            self._publisher.publish(trajectory_message(result))
            topic = self._publisher.topic_name
        written = self._write_result(values, {**result.to_dict(), "params": params.source})
        response.success = True
        response.message = response_text(result, topic)
        log.info(f"{model}: cost {result.cost:.6g}, {result.iterations} iterations, "
                 f"{result.solve_time_s * 1000:.0f} ms; published {topic}"
                 + (f"; wrote {written}" if written else ""))

    def _write_result(self, values: dict, data: dict) -> str | None:
        path = values["result_file"]
        if not path:
            return None
        try:
            write_json(path, data)
        except OSError as exc:
            self.get_logger().error(f"cannot write result_file {path}: {exc.strerror}")
            return None
        return path


def parameter_help() -> str:
    rows = []
    for name, (default, desc) in PARAMETERS.items():
        rng = ""
        if desc.floating_point_range:
            r = desc.floating_point_range[0]
            rng = f" [{r.from_value:g}, {r.to_value:g}]"
        elif desc.integer_range:
            r = desc.integer_range[0]
            rng = f" [{r.from_value}, {r.to_value}]"
        rows.append(f"  {name:<24} default {default!r}{rng}\n      {desc.description}")
    return "\n".join(rows)


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in own or "--help" in own:
        print(f"usage: flexlink-optimizer [--ros-args -p NAME:=VALUE ... -r __ns:=/NAMESPACE]"
              f"\n\n{__doc__.strip()}\n\nROS parameters:\n{parameter_help()}")
        return 0
    os.environ.update(dds_profile_env(os.environ))
    rclpy.init(args=["flexlink-optimizer", *argv])
    node = None
    code = 0
    try:
        node = OptimizerNode()
        executor = MultiThreadedExecutor(num_threads=4)
        executor.add_node(node)
        executor.spin()
    except ParameterException as exc:  # e.g. -p target:=1 (an int for a double parameter)
        print(f"flexlink-optimizer: bad parameter override: {exc}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        pass
    except ExternalShutdownException:
        code = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())

"""The optimizer node: designs a slew, or an experiment, on request and publishes it.

    ros2 run flexlink_ros optimizer --ros-args -p model:=high_fidelity -p tf:=2.0
    ros2 service call /flexlink/optimizer/optimize std_srvs/srv/Trigger
    ros2 param set /flexlink/optimizer experiment_report diagnosis/report.json
    ros2 service call /flexlink/optimizer/design_experiment std_srvs/srv/Trigger

The problem is the node's parameters (validated as a whole whenever one changes: a value that
makes the problem invalid is rejected with the reason). ``~/optimize`` (std_srvs/Trigger) runs
:func:`flexlink_ros.optimization.optimize` with a snapshot of them, publishes the 50 Hz command
on ``trajectory`` (/flexlink/trajectory by default: trajectory_msgs/JointTrajectory, joint
"hub", transient-local, reliable, depth 1) and answers with compact JSON (cost, residuals,
iterations, wall time, playback figures), or success=false and the reason. The solve runs on
its own callback group of a multi-threaded executor, so parameter services keep answering;
a request while a solve is running is answered "busy".

At start-up a background thread loads the simulation kernel every design's playback runs
(compiling it on the first use after an install: a minute or more on a loaded machine), so the
first request does not pay for it; the log line "simulation kernel ready: ..." says when it is
loaded and whether it was compiled. A request before that waits for it (and says so).

``~/design_experiment`` (std_srvs/Trigger) runs :func:`flexlink_ros.experiment.design_experiment`
with the ``experiment_*`` parameters (the model: ``params_file``; the hypotheses: a diagnosis
report or the library; the criterion: discrimination, detection or d-optimal), shifted to start at the
servo's last setpoint like a slew, and publishes, writes and answers it the same way (the
answer: the criterion of the design and of the comparison commands). A design that misses
its limits is not published (success=false and the reason).
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from builtin_interfaces.msg import Duration
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ..jsonsafe import plain as _plain, write_json
from ..errors import FlexlinkError
from ..optimization import MODELS, DesignResult, SlewProblem, optimize
from ..params import default_params_path, load_params
from .common import (HUB, LAST_SETPOINT, NAMESPACE, TRAJECTORY, TRAJECTORY_QOS, FlexlinkNode,
                     node_main)
from ..loop.cores import check_trajectory, trajectory_from_samples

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
    "start_from": ("servo", ParameterDescriptor(
        description="where the move starts: servo = the servo's last setpoint (service "
        "servo/last_setpoint; no servo or no setpoint yet: the start parameter) | parameter "
        "= the start parameter", type=ParameterType.PARAMETER_STRING,
        additional_constraints="one of servo, parameter")),
    "start": (0.0, _float("start hub angle, rad (start_from parameter, or no servo "
                          "setpoint)", -math.pi, math.pi)),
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


# name -> (default, descriptor): the experiment of flexlink_ros.experiment (~/design_experiment)
EXPERIMENT_PARAMETERS = {
    "experiment_report": ("", ParameterDescriptor(
        description="diagnosis report.json: its improved model and undecided candidates are "
        "the hypotheses, its noise the noise ('' = the params_file model and the library "
        "effects at small magnitudes)", type=ParameterType.PARAMETER_STRING)),
    "experiment_hypotheses": ("", ParameterDescriptor(
        description="without a report: library effects to tell apart, comma-separated ('' = "
        "all with a default magnitude)", type=ParameterType.PARAMETER_STRING)),
    "experiment_criterion": ("discrimination", ParameterDescriptor(
        description="discrimination (tell the hypotheses apart) | detection (the expected "
        "share of effects the finder names, over a magnitude prior) | d-optimal (log det of the "
        "Fisher information of experiment_parameters)", type=ParameterType.PARAMETER_STRING,
        additional_constraints="one of discrimination, detection, d-optimal")),
    "experiment_parameters": ("", ParameterDescriptor(
        description="d-optimal: dotted parameter names to pin down, comma-separated ('' = the "
        "weakly identified ones of experiment_identification)",
        type=ParameterType.PARAMETER_STRING)),
    "experiment_identification": ("", ParameterDescriptor(
        description="d-optimal: grey-box result JSON (flexlink identify --json); its not "
        "identifiable parameters and those above 10 % relative stderr are pinned down",
        type=ParameterType.PARAMETER_STRING)),
    "experiment_duration": (6.0, _float("experiment length, s", 1.0, 60.0)),
    "experiment_torque_limit": (0.0, _float("experiment |tau| bound, N m (0: the 90 deg step's "
                                            "peak on the model)", 0.0, 100.0)),
    "experiment_tip_limit": (0.0, _float("experiment |tip| bound, m (0: 0.1 L)", 0.0, 10.0)),
    "experiment_travel": (math.pi / 2, _float("experiment |theta_c - start| bound, rad",
                                              0.01, math.pi)),
    "experiment_intervals": (12, _int("experiment: rate intervals of the correction", 2, 200)),
    "experiment_max_iterations": (5, _int("experiment: descent iterations", 0, 100)),
    "experiment_standard_slew": ("", ParameterDescriptor(
        description="experiment: the 2 s optimized slew JSON scored among the comparisons "
        "('' = the shipped bags/designs/high_fidelity_90deg_2s.json when found)",
        type=ParameterType.PARAMETER_STRING)),
    "experiment_after_standard": (False, ParameterDescriptor(
        description="experiment: the standard three recordings (90 deg step, 2 s slew, 45 deg "
        "move) are already made: every command is scored jointly with them and, without a "
        "report, each library effect sits at the largest magnitude they leave undecided "
        "(discrimination or detection)", type=ParameterType.PARAMETER_BOOL)),
    "experiment_prior_bags": ("", ParameterDescriptor(
        description="experiment: bags already recorded, comma-separated: their commands are "
        "scored jointly with every command, as with experiment_after_standard ('' = none)",
        type=ParameterType.PARAMETER_STRING)),
}
PARAMETERS.update(EXPERIMENT_PARAMETERS)

START_FROM = ("servo", "parameter")
SETPOINT_WAIT_S = 1.0   # how long a request waits for the servo's last_setpoint service
#: The log line that says the simulation kernel every design's playback runs is loaded.
KERNEL_READY = "simulation kernel ready"


def warm_kernel(params, batch: bool = False) -> tuple[bool, float, int]:
    """Compile, or load from numba's on-disk cache, the simulation kernel that the playback of
    every design runs (:func:`flexlink_ros.simulation.simulate` on ``params``), and with
    ``batch`` its batch entry too (:func:`~flexlink_ros.simulation.batch.simulate_batch`: the
    sampled models of a robust design).

    The first call after an install (or after the kernel's sources changed) compiles: about a
    minute on an idle core, more on a loaded machine; later processes load the cache in about a
    second. Returns (whether the kernel covers ``params`` at all, wall seconds, functions
    compiled rather than loaded from the cache).
    """
    from ..simulation import kernel, simulate
    start = time.monotonic()
    if not kernel.covers(params):   # numba missing, FLEXLINK_KERNEL=0, or effects it lacks
        return False, time.monotonic() - start, 0
    simulate(params, np.zeros(3))    # two servo ticks: every kernel function the loop calls
    if batch:
        from ..simulation.batch import simulate_batch
        cd = params.actuator.coulomb
        simulate_batch(params, np.zeros(3), values={"actuator.coulomb": np.array([cd, cd])})
    compiled = 0
    try:
        from ..simulation import _kernel_jit as kj
        compiled = sum(sum(getattr(f, "stats").cache_misses.values()) for f in vars(kj).values()
                       if hasattr(f, "stats") and hasattr(f.stats, "cache_misses"))
    except Exception:  # noqa: BLE001 - the count is for the log only
        compiled = 0
    return True, time.monotonic() - start, compiled


def problem_from_values(values: dict, start: float | None = None):
    """(Params, SlewProblem, model, window) from parameter values; raises FlexlinkError.

    The slew problem is rest-to-rest from 0 (the design is invariant to a shift of theta):
    the move planned from ``start`` is ``target - start``. Without ``start`` (a parameter
    change) the move is checked with the ``start`` parameter when ``start_from`` is
    "parameter"; with "servo" it is only known, and checked, at the request.
    """
    path = values["params_file"] or str(default_params_path())
    params = load_params(path)
    model = values["model"]
    if values["start_from"] not in START_FROM:
        raise FlexlinkError(f"start_from {values['start_from']!r}: must be one of "
                            f"{', '.join(START_FROM)}")
    if model not in MODELS:
        raise FlexlinkError(f"model {model!r}: must be one of {', '.join(MODELS)}")
    weights = tuple(float(w) for w in values["stage1_weights"])
    target = float(values["target"])
    if start is not None:
        move = target - float(start)
    elif values["start_from"] == "parameter":
        move = target - float(values["start"])
    else:   # the start is known at the request: check the rest with a stand-in move
        move = target if target != 0.0 else 1.0
    problem = SlewProblem(
        target=move, tf=float(values["tf"]), intervals=int(values["intervals"]),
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


def _experiment_problem(values: dict, parameters: tuple[str, ...]):
    """The ExperimentProblem of the experiment_* values, checked; FlexlinkError naming the
    parameter."""
    from ..experiment import ExperimentError, ExperimentProblem
    problem = ExperimentProblem(
        duration=float(values["experiment_duration"]),
        intervals=int(values["experiment_intervals"]),
        torque_limit=float(values["experiment_torque_limit"]) or None,
        tip_limit=float(values["experiment_tip_limit"]) or None,
        travel=float(values["experiment_travel"]),
        max_iterations=int(values["experiment_max_iterations"]),
        criterion=values["experiment_criterion"], parameters=parameters)
    try:
        problem.check()
    except ExperimentError as exc:   # "duration 0.5: ..." -> "experiment_duration 0.5: ..."
        raise FlexlinkError(f"experiment_{exc}") from None
    return problem


def experiment_from_values(values: dict, load: bool = True, warn=None):
    """(Params, hypotheses, noise, ExperimentProblem, slew, prior) from parameter values;
    raises FlexlinkError naming the parameter. ``prior``: the commands of the recordings
    already made (experiment_after_standard, experiment_prior_bags) or None; the hypotheses
    are then those of :func:`flexlink_ros.experiment.prepare_hypotheses`, as in
    `flexlink experiment`.

    ``load=False`` (a parameter change) checks each value and that the named files exist; how
    the values go together (criterion and parameters, report and hypotheses) is checked at
    the request, so `ros2 param set` can change them one at a time.
    """
    from ..experiment import (load_hypotheses, load_slew, parse_effects, parse_paths,
                              prepare_hypotheses, prior_commands, read_json,
                              standard_commands, weak_parameters)
    from ..experiment.sources import STANDARD_SLEW_FILES

    for name in ("experiment_report", "experiment_identification", "experiment_standard_slew"):
        if values[name] and not Path(values[name]).is_file():
            raise FlexlinkError(f"{name} {values[name]}: file not found")
    bags = parse_paths(values["experiment_prior_bags"])
    for b in bags:
        if not Path(b).exists():
            raise FlexlinkError(f"experiment_prior_bags {b}: no such bag")
    criterion = values["experiment_criterion"]
    report, ident = values["experiment_report"], values["experiment_identification"]
    parameters = tuple(parse_effects(values["experiment_parameters"]) or ())
    effects = parse_effects(values["experiment_hypotheses"])
    if not load:
        _experiment_problem(values, ("any",))
        return None
    if report and effects:
        raise FlexlinkError("experiment_hypotheses: only without experiment_report (the report "
                            "names the hypotheses)")
    if criterion != "d-optimal" and (parameters or ident):
        raise FlexlinkError("experiment_parameters and experiment_identification: only with "
                            "experiment_criterion d-optimal")
    if parameters and ident:
        raise FlexlinkError("experiment_parameters or experiment_identification, not both")
    if criterion == "d-optimal" and (values["experiment_after_standard"] or bags):
        raise FlexlinkError("experiment_after_standard and experiment_prior_bags: only with "
                            "experiment_criterion discrimination or detection")
    if ident:
        parameters = tuple(weak_parameters(read_json(ident, "experiment_identification"),
                                           f"experiment_identification {ident}"))
        if not parameters:
            raise FlexlinkError(f"experiment_identification {ident}: every parameter is "
                                "identified to 10 % or better; name experiment_parameters")
    problem = _experiment_problem(values, parameters)
    params = load_params(values["params_file"] or str(default_params_path()))
    hyps, noise = load_hypotheses(params, report or None, effects, what="experiment_report")
    slew = load_slew(values["experiment_standard_slew"] or None, STANDARD_SLEW_FILES,
                     what="experiment_standard_slew")
    prior = []
    if values["experiment_after_standard"]:
        prior = list(standard_commands(problem.duration, params.servo.rate, slew).values())
    prior += prior_commands(bags, params.servo.rate, what="experiment_prior_bags",
                            hypotheses=hyps, warn=warn)
    hyps, _ = prepare_hypotheses(hyps, noise, problem, prior, bool(report))
    return params, hyps, noise, problem, slew, prior or None


def trajectory_message(result) -> JointTrajectory:
    """One point per servo tick: positions [theta_c], velocities [theta_c_dot], time_from_start
    (``result``: anything with t, theta_c and theta_c_dot samples)."""
    msg = JointTrajectory()
    msg.joint_names = [HUB]  # header.stamp zero: start on receipt
    for t, th, w in zip(result.t, result.theta_c, result.theta_c_dot):
        ns = int(round(float(t) * 1e9))
        point = JointTrajectoryPoint(positions=[float(th)], velocities=[float(w)])
        point.time_from_start = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        msg.points.append(point)
    return msg


def response_text(result: DesignResult, topic: str | None, start: float = 0.0) -> str:
    """Compact JSON for the Trigger response."""
    d = {"model": result.model, "cost": result.cost, "start_rad": start,
         "constraint_residuals": result.constraint_residuals, "iterations": result.iterations,
         "solve_time_s": round(result.solve_time_s, 6),
         "playback": result.playback.as_dict() if result.playback else None,
         "points": int(result.t.size), "tf_s": result.tf, "target_rad": result.target,
         "published": topic}
    return json.dumps(_plain(d), separators=(",", ":"))


def shifted(result: DesignResult, start: float) -> DesignResult:
    """The design of a move from 0 made to start at ``start`` (theta_c and target + start)."""
    if start == 0.0:
        return result
    return dataclasses.replace(result, theta_c=np.asarray(result.theta_c) + start,
                               target=result.target + start)


class OptimizerNode(FlexlinkNode):
    """Thin adapter: parameters -> SlewProblem -> optimize() -> JointTrajectory.

    Run on a multi-threaded executor (:func:`main`): the solve blocks one thread while the
    others serve parameter services and the servo's answer; a second request meanwhile is
    answered "busy".
    """

    def __init__(self, *, warm_up: bool = True, **kwargs):
        kwargs.setdefault("namespace", NAMESPACE)
        super().__init__("optimizer", **kwargs)
        for name, (default, desc) in PARAMETERS.items():
            self.declare_parameter(name, default, desc)
        if self.get_parameter("use_sim_time").value:
            # no clock is read here; following /clock would wake it for every lockstep tick
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
            self.get_logger().info("the optimizer reads no clock: use_sim_time set false "
                                   "(it would only wake it for every /clock message)")
        self._values = {name: self.get_parameter(name).value for name in PARAMETERS}
        self._values_lock = threading.Lock()
        self._busy = threading.Lock()
        self._busy_since = 0.0
        self.last_result: DesignResult | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._publisher = self.create_publisher(JointTrajectory, TRAJECTORY, TRAJECTORY_QOS)
        # solves run on their own reentrant group (a multi-threaded executor): a second
        # request is answered (busy) while the first one solves, and the default group keeps
        # serving parameter services and the servo's answer
        self._solve_group = ReentrantCallbackGroup()
        self._setpoint = self.create_client(Trigger, LAST_SETPOINT)
        self._service = self.create_service(Trigger, "~/optimize", self._on_optimize,
                                            callback_group=self._solve_group)
        self._experiment_service = self.create_service(
            Trigger, "~/design_experiment", self._on_design_experiment,
            callback_group=self._solve_group)
        self.last_experiment = None
        try:
            problem_from_values(self._values)
        except FlexlinkError as exc:  # keep running: requests answer with the reason
            self.get_logger().error(f"the configured problem is invalid: {exc}")
        # The first simulation after an install compiles the kernel (a minute or more on a
        # loaded machine): done now, beside discovery, not inside the first request.
        self.kernel_ready = threading.Event()
        self._kernel_started = time.monotonic()
        if warm_up:
            threading.Thread(target=self._warm_kernel, name="kernel-warm-up",
                             daemon=True).start()
        else:
            self.kernel_ready.set()
        self.get_logger().info(
            f"ready: {self.get_fully_qualified_name()}/optimize and /design_experiment "
            f"(std_srvs/Trigger) publish on {self._publisher.topic_name}")

    def _warm_kernel(self) -> None:
        log = self.get_logger()
        with self._values_lock:      # a parameter callback may be writing them
            values = dict(self._values)
        try:
            params = load_params(values["params_file"] or str(default_params_path()))
            try:   # a robust design plays many models at once: its batch entry too
                robust = problem_from_values(values)[1].robust
            except FlexlinkError:
                robust = False
            covered, seconds, compiled = warm_kernel(params, batch=robust)
        except Exception as exc:  # noqa: BLE001 - a request reports its own error later
            try:
                log.warning(f"{KERNEL_READY}: not loaded ahead of the first request ({exc})")
            except Exception:  # noqa: BLE001 - the node was shut down meanwhile
                pass
            return
        finally:
            self.kernel_ready.set()
        if not covered:
            line = f"{KERNEL_READY}: not used for this model (the reference simulation runs)"
        elif compiled:
            line = (f"{KERNEL_READY}: compiled {compiled} function(s) in {seconds:.1f} s "
                    "(first use after an install; later starts load numba's cache)")
        else:
            line = f"{KERNEL_READY}: loaded from numba's cache in {seconds:.1f} s"
        try:
            log.info(line)
        except Exception:  # noqa: BLE001 - the node was shut down meanwhile
            pass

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
                if any(p.name.startswith("experiment_") for p in parameters):
                    experiment_from_values(candidate, load=False)
            except FlexlinkError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            except (TypeError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=f"bad value: {exc}")
            self._values = candidate
        return SetParametersResult(successful=True)

    # -- service --------------------------------------------------------------------------
    def _on_optimize(self, request, response):
        return self._one_at_a_time(self._solve, response)

    def _on_design_experiment(self, request, response):
        return self._one_at_a_time(self._design_experiment, response)

    def _one_at_a_time(self, work, response):
        """Run ``work(values, response)`` on a snapshot of the parameters, unless a solve is
        already running (then answer busy at once: both services share one solver)."""
        if not self._busy.acquire(blocking=False):
            response.success = False
            response.message = (f"busy: a solve has been running for "
                                f"{time.monotonic() - self._busy_since:.2f} s")
            return response
        try:
            self._busy_since = time.monotonic()
            if not self.kernel_ready.is_set():   # the design waits for it: say why
                self.get_logger().info(
                    "the simulation kernel is still loading (started "
                    f"{time.monotonic() - self._kernel_started:.0f} s ago; it compiles on the "
                    "first use after an install): the answer follows once it is ready")
                self.kernel_ready.wait()
            with self._values_lock:
                values = dict(self._values)
            work(values, response)
        finally:
            self._busy.release()
        return response

    def _answer_failure(self, values: dict, response, exc: Exception, service: str,
                        model: str) -> None:
        """success=False with a one-line reason: a FlexlinkError is the request's fault (warned,
        written to result_file), anything else an internal error (logged as one)."""
        response.success = False
        if not self.context.ok() or type(exc).__name__ == "InvalidHandle":
            # Ctrl-C during a solve: the node's handles are gone, nobody waits for the answer
            response.message = f"{service}: the node is shutting down"
            return
        if isinstance(exc, FlexlinkError):
            response.message = str(exc)
            self.get_logger().warning(f"{service} failed: {exc}")
            self._write_result(values, {"model": model, "success": False,
                                        "message": str(exc)})
        else:
            response.message = f"internal error: {type(exc).__name__}: {exc}"
            self.get_logger().error(response.message)

    def _check_start_still_holds(self, values: dict, start: float, source: str, traj) -> None:
        """Raise when the servo's setpoint moved away from ``start`` during the solve: the
        player would refuse a trajectory that starts where the command no longer is."""
        if values["start_from"] == "servo" and source.startswith("the servo"):
            now, _ = self.servo_setpoint()
            if now is not None and abs(now - start) > max(traj.max_step, 1e-9):
                raise FlexlinkError(
                    f"the command moved from {start:.6g} to {now:.6g} rad during the solve "
                    "(a trajectory is playing?): the player would refuse a design from "
                    f"{start:.6g} rad; not published")

    def _design_experiment(self, values: dict, response) -> None:
        """Design the experiment (flexlink_ros.experiment) from the servo's last setpoint,
        publish it as ~/optimize publishes a slew, write result_file, answer compact JSON."""
        from ..experiment import design_experiment
        log = self.get_logger()
        try:
            params, hyps, noise, problem, slew, prior = experiment_from_values(
                values, warn=log.warning)
            start, source = self._start(values)
            result = design_experiment(hyps, noise, problem, slew=slew, prior=prior)
            design = result.as_dict()
            theta_c = np.asarray(result.theta_c) + start   # designed from rest at 0
            design.update(theta_c=theta_c, target_rad=float(theta_c[-1]), start_rad=start,
                          params=params.source)
            samples = SimpleNamespace(t=result.t, theta_c=theta_c,
                                      theta_c_dot=design["theta_c_dot"])
            traj = trajectory_from_samples(samples.t, theta_c, params.servo.rate,
                                           samples.theta_c_dot, source="the experiment")
            refused = check_trajectory(traj)
            if refused:
                raise FlexlinkError(f"the player would refuse the experiment: {refused}")
            if not result.score.feasible:
                raise FlexlinkError("the experiment does not meet its torque, tip and travel "
                                    "limits on every hypothesis; not published")
            self._check_start_still_holds(values, start, source, traj)
        except Exception as exc:  # noqa: BLE001 - a node keeps serving whatever happened
            self._answer_failure(values, response, exc, "design_experiment", "experiment")
            return
        self.last_experiment = result
        topic = None
        if values["publish"]:
            self._publisher.publish(trajectory_message(samples))
            topic = self._publisher.topic_name
        written = self._write_result(values, design)
        sc = result.score
        best = max((c for c in result.comparisons if c.feasible),
                   key=lambda c: c.criterion, default=None)
        info = {"model": "experiment", "criterion_name": problem.criterion,
                "criterion": sc.criterion, "min_distance": sc.min_distance,
                "worst_pair": list(sc.worst_pair),
                "predicted_relative_stderr": sc.stderr or None,
                "best_comparison": best.name if best else None,
                "best_comparison_criterion": best.criterion if best else None,
                "comparisons": {c.name: c.criterion for c in result.comparisons},
                "hypotheses": [h.name for h in result.hypotheses], "start_rad": start,
                "prior_recordings": len(prior or ()),
                "detection_probability": sc.detection or None,
                "points": int(result.t.size), "duration_s": result.duration,
                "iterations": result.iterations, "simulations": result.evaluations,
                "solve_time_s": round(result.design_time_s, 6), "published": topic}
        response.success = True
        response.message = json.dumps(_plain(info), separators=(",", ":"))
        log.info(f"experiment ({problem.criterion}): {sc.line()}, from {start:.6g} rad "
                 f"(start: {source}), {result.design_time_s:.1f} s; published {topic}"
                 + (f"; wrote {written}" if written else ""))

    def servo_setpoint(self) -> tuple[float | None, str]:
        """(theta_c of the servo's last torque, '') or (None, why not); waits up to
        SETPOINT_WAIT_S for the service. Called from the worker thread."""
        if not self._setpoint.wait_for_service(timeout_sec=SETPOINT_WAIT_S):
            return None, f"no {self._setpoint.srv_name} service"
        answered = threading.Event()
        future = self._setpoint.call_async(Trigger.Request())
        future.add_done_callback(lambda _: answered.set())
        if not answered.wait(SETPOINT_WAIT_S) or future.result() is None:
            return None, f"{self._setpoint.srv_name} did not answer"
        reply = future.result()
        if not reply.success:
            return None, reply.message
        try:
            value = float(json.loads(reply.message)["theta_c"])
        except (ValueError, KeyError, TypeError):
            return None, f"unreadable answer {reply.message!r}"
        return (value, "") if math.isfinite(value) else (None, f"setpoint {value}")

    def _start(self, values: dict) -> tuple[float, str]:
        """The angle the move starts from and where it came from."""
        if values["start_from"] == "servo":
            value, why = self.servo_setpoint()
            if value is not None:
                return value, "the servo's last setpoint"
            return float(values["start"]), f"the start parameter ({why})"
        return float(values["start"]), "the start parameter"

    def _solve(self, values: dict, response) -> None:
        log = self.get_logger()
        try:
            start, source = self._start(values)
            params, problem, model, window = problem_from_values(values, start)
            result = shifted(optimize(params, problem, model, window=window), start)
            traj = trajectory_from_samples(result.t, result.theta_c, params.servo.rate,
                                           result.theta_c_dot, source="the design")
            refused = check_trajectory(traj)
            if refused:
                raise FlexlinkError(f"the player would refuse the design: {refused}")
            self._check_start_still_holds(values, start, source, traj)
        except Exception as exc:  # noqa: BLE001 - a node keeps serving whatever happened
            self._answer_failure(values, response, exc, "optimize", values["model"])
            return
        self.last_result = result
        topic = None
        if values["publish"]:
            self._publisher.publish(trajectory_message(result))
            topic = self._publisher.topic_name
        written = self._write_result(values, {**result.to_dict(), "params": params.source,
                                              "start_rad": start})
        response.success = True
        response.message = response_text(result, topic, start)
        log.info(f"{model}: {start:.6g} -> {result.target:.6g} rad (start: {source}), cost "
                 f"{result.cost:.6g}, {result.iterations} iterations, "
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


def main(args: list[str] | None = None) -> int:
    return node_main(OptimizerNode, "flexlink-optimizer", __doc__, (), args,
                     help_table=parameter_help(),
                     executor_factory=lambda: MultiThreadedExecutor(num_threads=3))


if __name__ == "__main__":
    sys.exit(main())

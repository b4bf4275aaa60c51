"""flexlink optimize: design a vibration-free slew with the paper's formulations."""
from __future__ import annotations

import json
import math
import shlex
from types import SimpleNamespace
from typing import TYPE_CHECKING

from ..errors import OptimizationError
from ._choices import OPTIMIZATION_MODELS, ROBUST_DEFAULT_COVERAGE, SLEW_PROBLEM_DEFAULTS

if TYPE_CHECKING:  # imported inside the functions: --help must not import numpy's users
    from ..optimization.problem import SlewProblem
from ._common import add_params_argument, params_from_args, write_json

WINDOW_S = 4.0  # default residual-vibration window after tf, s


def _floats(text: str, count: int, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise OptimizationError(f"{name} {text!r}: expected {count} comma-separated numbers") \
            from None
    if len(values) != count:
        raise OptimizationError(f"{name} {text!r}: expected {count} comma-separated numbers")
    return values


def add_problem_arguments(p) -> None:
    """Options shared by `flexlink optimize` and `flexlink shape --compare`."""
    d = SimpleNamespace(**SLEW_PROBLEM_DEFAULTS)  # SlewProblem's defaults, without numpy
    p.add_argument("--target-deg", type=float, default=math.degrees(d.target),
                   help="target hub angle, degrees (default %(default)g)")
    p.add_argument("--tf", type=float, default=d.tf, help="move time, s (default %(default)g)")
    p.add_argument("--intervals", type=int, default=d.intervals,
                   help="piecewise-constant rate intervals N (default %(default)d)")
    p.add_argument("--terminal-weight", type=float, default=d.terminal_weight,
                   help="second-order cost weight on theta_dot(tf)^2 (default %(default)g)")
    p.add_argument("--stage1-weights", default=",".join(f"{w:g}" for w in d.stage1_weights),
                   metavar="W1,W2,W3", help="stage-1 weights of theta_dot^2, (tip/L)^2, "
                   "(tip_rate/L)^2 (default %(default)s)")
    p.add_argument("--effort-weight", type=float, default=d.effort_weight,
                   help="stage-2 weight on int u^2 dt (default %(default)g)")
    p.add_argument("--stage2-terminal-weight", type=float, default=d.stage2_terminal_weight,
                   help="stage-2 weight on theta_dot(tf)^2 (default %(default)g)")
    p.add_argument("--torque-limit", type=float, default=None, metavar="NM",
                   help="|tau| bound of the high-fidelity design, N m (default: the parameter "
                   "file's torque_saturation effect, else none)")
    p.add_argument("--friction-smoothing", type=float, default=d.friction_smoothing,
                   metavar="EPS", help="eps of cd tanh(theta_dot/eps) in the design model, rad/s "
                   "(default %(default)g)")
    p.add_argument("--substeps", type=int, default=d.substeps,
                   help="RK4 steps per servo period in the design model (default %(default)d)")
    p.add_argument("--max-iterations", type=int, default=d.max_iterations,
                   help="SLSQP iteration limit per stage (default %(default)d)")
    p.add_argument("--robust-frequency", type=float, default=None, metavar="R",
                   help="robust high-fidelity design: the flexible frequency is uncertain by "
                   "-+R (relative, e.g. 0.2); the command is kept quiet and on target on design "
                   "models sampled over every robust range (default 0 = off, the paper's design)")
    p.add_argument("--robust-coulomb", type=float, default=None, metavar="C",
                   help="robust design: Coulomb friction uncertain by -+C (relative, e.g. 0.3)")
    p.add_argument("--robust-tip-mass", type=float, default=None, metavar="M",
                   help="robust design: tip mass uncertain by -+M (relative, e.g. 0.2)")
    p.add_argument("--robust-inertia", type=float, default=None, metavar="J",
                   help="robust design: hub inertia uncertain by -+J (relative)")
    p.add_argument("--robust-from", metavar="JSON", default=None,
                   help=f"robust design: ranges of {ROBUST_DEFAULT_COVERAGE:g} standard errors from an "
                   "identification summary (`flexlink identify ... --json`); a --robust-* "
                   "option given as well overrides its range")
    p.add_argument("--robust-weight", type=float, default=d.robust_weight, metavar="W",
                   help="robust design: cost of a 1 mm residual tip on every sampled model "
                   "(default %(default)g)")
    p.add_argument("--robust-torque-ratio", type=float, default=d.robust_torque_ratio,
                   metavar="K", help="robust design: |tau| bound as K times the paper design's "
                   "peak torque (default %(default)g)")
    p.add_argument("--window", type=float, default=WINDOW_S,
                   help="residual-vibration window after tf, s (default %(default)g)")


def problem_from_args(args, rate: float = 50.0) -> SlewProblem:
    """The problem the options describe; the options are checked here, in their own units."""
    from ..optimization.problem import SlewProblem

    from . import _checks
    _checks.target_deg(args.target_deg, nonzero=True)
    _checks.servo_periods("--tf", args.tf, rate)
    _checks.whole("--intervals", args.intervals, 1, round(args.tf * rate))
    if not (math.isfinite(args.window) and args.window > 0):
        raise OptimizationError(f"--window {args.window!r}: must be > 0 s")
    ranges = robust_ranges(args)
    w, k = args.robust_weight, args.robust_torque_ratio
    if not (math.isfinite(w) and w >= 0.0):
        raise OptimizationError(f"--robust-weight {w!r}: must be a number >= 0")
    if not (math.isfinite(k) and k > 0.0):
        raise OptimizationError(f"--robust-torque-ratio {k!r}: must be a number > 0")
    if not any(ranges.values()):
        for flag, value, default in (("--robust-weight", w, SlewProblem().robust_weight),
                                     ("--robust-torque-ratio", k,
                                      SlewProblem().robust_torque_ratio)):
            if value != default:
                raise OptimizationError(f"{flag} {value!r}: has no effect without a robust "
                                        "range (--robust-frequency R > 0, --robust-coulomb, "
                                        "--robust-tip-mass, --robust-inertia or --robust-from)")
    return SlewProblem(target=math.radians(args.target_deg), tf=args.tf, intervals=args.intervals,
                       terminal_weight=args.terminal_weight,
                       stage1_weights=_floats(args.stage1_weights, 3, "--stage1-weights"),
                       effort_weight=args.effort_weight,
                       stage2_terminal_weight=args.stage2_terminal_weight,
                       torque_limit=args.torque_limit,
                       friction_smoothing=args.friction_smoothing, substeps=args.substeps,
                       max_iterations=args.max_iterations, robust_weight=w, robust_torque_ratio=k,
                       **{f"robust_{name}": value for name, value in ranges.items()})


def robust_ranges(args) -> dict[str, float]:
    """{quantity: relative half-width} from --robust-from and the --robust-* options."""
    from ..optimization.robust import FIELDS, Uncertainty
    ranges = {name: 0.0 for name in FIELDS}
    source = getattr(args, "robust_from", None)
    if source:
        try:
            with open(source, encoding="utf-8") as f:
                data = json.load(f)
        except (OSError, ValueError) as exc:
            raise OptimizationError(f"--robust-from {source}: cannot read an identification "
                                    f"summary: {exc}") from None
        ranges.update(Uncertainty.from_identification(data, source=source).as_dict())
    for name in FIELDS:
        value = getattr(args, f"robust_{name}", None)
        if value is None:
            continue
        flag = f"--robust-{name.replace('_', '-')}"
        if not (math.isfinite(value) and 0.0 <= value < 1.0):
            raise OptimizationError(f"{flag} {value!r}: the relative uncertainty must be >= 0 "
                                    "and < 1 (0 = known exactly; e.g. 0.2 for -+20 %)")
        ranges[name] = float(value)
    return ranges


def register(sub) -> None:
    p = sub.add_parser(
        "optimize", help="design an optimized slew (second-order or high-fidelity)",
        description="Design a rest-to-rest slew u = d(theta_c)/dt, piecewise constant on N "
        "intervals, with SLSQP and exact gradients: the paper's second-order formulation or "
        "its two-stage high-fidelity formulation (sampled PD servo, flexible link, smooth "
        "Coulomb friction). The answer is played on the stick-slip plant of --params; "
        "--json writes the 50 Hz command the player sends and every figure.")
    add_params_argument(p)
    p.add_argument("--model", choices=OPTIMIZATION_MODELS, default="high_fidelity",
                   help="design model and formulation (default %(default)s)")
    add_problem_arguments(p)
    p.add_argument("--finite-differences", action="store_true",
                   help="plain SLSQP with finite-difference gradients (for comparison)")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--series", action="store_true",
                   help="include the played time series (theta, tip, tau) in --json")
    p.set_defaults(func=run)


def _number(v: float) -> str:
    text = f"{v:g}"
    return text if float(text) == v else repr(v)  # short, unless that would round


def optimize_command_line(args) -> str:
    """The canonical command that reproduces a `flexlink optimize` answer (stored in --json).

    The problem's size and target always appear; the tuning options only when they differ
    from their defaults, so the usual command stays short.
    """
    from ..optimization.problem import SlewProblem
    d = SlewProblem()
    parts = ["flexlink", "optimize"]
    if args.params:
        parts += ["--params", args.params]
    parts += ["--model", args.model, "--target-deg", _number(args.target_deg),
              "--tf", _number(args.tf), "--intervals", str(args.intervals)]
    for flag, value, default in (
            ("--terminal-weight", args.terminal_weight, d.terminal_weight),
            ("--effort-weight", args.effort_weight, d.effort_weight),
            ("--stage2-terminal-weight", args.stage2_terminal_weight, d.stage2_terminal_weight),
            ("--torque-limit", args.torque_limit, None),
            ("--friction-smoothing", args.friction_smoothing, d.friction_smoothing),
            ("--substeps", args.substeps, d.substeps),
            ("--max-iterations", args.max_iterations, d.max_iterations),
            ("--robust-frequency", args.robust_frequency, None),
            ("--robust-coulomb", args.robust_coulomb, None),
            ("--robust-tip-mass", args.robust_tip_mass, None),
            ("--robust-inertia", args.robust_inertia, None),
            ("--robust-weight", args.robust_weight, d.robust_weight),
            ("--robust-torque-ratio", args.robust_torque_ratio, d.robust_torque_ratio),
            ("--window", args.window, WINDOW_S)):
        if value is not None and value != default:
            parts += [flag, str(value) if isinstance(value, int) else _number(value)]
    if args.robust_from:
        parts += ["--robust-from", args.robust_from]
    if _floats(args.stage1_weights, 3, "--stage1-weights") != tuple(d.stage1_weights):
        parts += ["--stage1-weights", args.stage1_weights]
    if args.finite_differences:
        parts.append("--finite-differences")
    if args.json:
        parts += ["--json", args.json]
    if args.series:
        parts.append("--series")
    return shlex.join(parts)


def run(args) -> int:
    from ..optimization import optimize
    params = params_from_args(args)
    problem = problem_from_args(args, params.servo.rate)
    gradient = "finite_difference" if args.finite_differences else "exact"
    try:
        result = optimize(params, problem, args.model, gradient=gradient, window=args.window)
    except OptimizationError as exc:
        failed = getattr(exc, "result", None)
        if args.json:
            # no trajectory on failure: a failed design must not be mistaken for a usable one
            write_json(args.json, {"model": args.model, "success": False, "message": str(exc),
                                   "constraint_residuals": failed.constraint_residuals
                                   if failed else {},
                                   "iterations": failed.iterations if failed else 0,
                                   "solve_time_s": failed.solve_time_s if failed else 0.0})
        raise
    print(result.summary())
    if args.json:
        d = result.to_dict(series=args.series)
        d["params"] = params.source
        d["command"] = optimize_command_line(args)
        write_json(args.json, d)
    return 0

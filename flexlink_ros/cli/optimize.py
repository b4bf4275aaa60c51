"""flexlink optimize: design a vibration-free slew with the paper's formulations."""
from __future__ import annotations

import math
import shlex

from ..errors import OptimizationError
from ..optimization import MODELS, SlewProblem, optimize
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
    d = SlewProblem()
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
    p.add_argument("--robust-frequency", type=float, default=d.robust_frequency, metavar="R",
                   help="robust high-fidelity stage 2: also penalise the residual vibration of "
                   "the command on design models with the flexible frequency off by -R and +R "
                   "(e.g. 0.1; default %(default)g = off, the paper's design)")
    p.add_argument("--robust-weight", type=float, default=d.robust_weight, metavar="W",
                   help="weight of that penalty (default %(default)g)")
    p.add_argument("--window", type=float, default=WINDOW_S,
                   help="residual-vibration window after tf, s (default %(default)g)")


def problem_from_args(args, rate: float = 50.0) -> SlewProblem:
    """The problem the options describe; the options are checked here, in their own units."""
    from . import _checks
    _checks.target_deg(args.target_deg, nonzero=True)
    _checks.servo_periods("--tf", args.tf, rate)
    _checks.whole("--intervals", args.intervals, 1, round(args.tf * rate))
    if not (math.isfinite(args.window) and args.window > 0):
        raise OptimizationError(f"--window {args.window!r}: must be > 0 s")
    r, w = args.robust_frequency, args.robust_weight
    if not (math.isfinite(r) and 0.0 <= r < 1.0):
        raise OptimizationError(f"--robust-frequency {r!r}: the relative flexible-frequency "
                                "error must be >= 0 and < 1 (0 = off; e.g. 0.1 for -+10 %)")
    if not (math.isfinite(w) and w >= 0.0):
        raise OptimizationError(f"--robust-weight {w!r}: must be a number >= 0")
    if r == 0.0 and w != SlewProblem().robust_weight:
        raise OptimizationError(f"--robust-weight {w!r}: has no effect without "
                                "--robust-frequency R > 0")
    return SlewProblem(target=math.radians(args.target_deg), tf=args.tf, intervals=args.intervals,
                       terminal_weight=args.terminal_weight,
                       stage1_weights=_floats(args.stage1_weights, 3, "--stage1-weights"),
                       effort_weight=args.effort_weight,
                       stage2_terminal_weight=args.stage2_terminal_weight,
                       torque_limit=args.torque_limit,
                       friction_smoothing=args.friction_smoothing, substeps=args.substeps,
                       max_iterations=args.max_iterations, robust_frequency=r, robust_weight=w)


def register(sub) -> None:
    p = sub.add_parser(
        "optimize", help="design an optimized slew (second-order or high-fidelity)",
        description="Design a rest-to-rest slew u = d(theta_c)/dt, piecewise constant on N "
        "intervals, with SLSQP and exact gradients: the paper's second-order formulation or "
        "its two-stage high-fidelity formulation (sampled PD servo, flexible link, smooth "
        "Coulomb friction). The answer is played on the stick-slip plant of --params; "
        "--json writes the 50 Hz command the player sends and every figure.")
    add_params_argument(p)
    p.add_argument("--model", choices=MODELS, default="high_fidelity",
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
            ("--robust-frequency", args.robust_frequency, d.robust_frequency),
            ("--robust-weight", args.robust_weight, d.robust_weight),
            ("--window", args.window, WINDOW_S)):
        if value is not None and value != default:
            parts += [flag, str(value) if isinstance(value, int) else _number(value)]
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

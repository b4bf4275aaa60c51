"""flexlink shape: baseline commands (step, minimum-jerk, ZV / ZVD / EI) and the comparison."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from ..errors import FlexlinkError, OptimizationError
from ._choices import SHAPE_BASELINES, SHAPE_BASES, SHAPE_MODE_CHOICES
from ._common import add_params_argument, params_from_args, write_json
from .optimize import add_problem_arguments, problem_from_args

if TYPE_CHECKING:  # numpy is imported inside the functions (--help must stay light)
    import numpy as np


def _errors(text: str) -> np.ndarray:
    """'-0.3:0.3:0.05' (start:stop:step, inclusive) or '0.1,0.2' -> array."""
    import numpy as np
    try:
        if ":" in text:
            a, b, s = (float(v) for v in text.split(":"))
            if not s > 0 or b < a:
                raise ValueError
            return np.round(np.arange(a, b + 0.5 * s, s), 12)
        return np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise OptimizationError(f"--errors {text!r}: expected START:STOP:STEP or a comma list of "
                                "relative frequency errors") from None


def register(sub) -> None:
    p = sub.add_parser(
        "shape", help="baseline commands: step, min_jerk, ZV / ZVD / EI shapers; --compare",
        description="Design a baseline command and play it on the stick-slip plant: a step, a "
        "minimum-jerk move of duration --tf, or a ZV, ZVD or EI shaped step (or shaped "
        "minimum-jerk move, --base min_jerk) with impulses on the servo's 50 Hz grid, "
        "designed on the modes of the linearised sampled loop or on --frequency/--damping. "
        "--compare plays every baseline and both optimized designs, with insensitivity "
        "curves (flexible frequency off by --errors), and writes the table (--json) and a "
        "figure (--png).")
    add_params_argument(p)
    p.add_argument("--shaper", choices=SHAPE_BASELINES, default="zvd",
                   help="baseline to design (default %(default)s)")
    p.add_argument("--modes", choices=SHAPE_MODE_CHOICES, default="both",
                   help="loop modes a shaper cancels (default %(default)s)")
    p.add_argument("--frequency", type=float, metavar="RAD_S",
                   help="shape for this natural frequency instead, rad/s")
    p.add_argument("--damping", type=float, default=0.0, help="its damping ratio (default 0)")
    p.add_argument("--base", choices=SHAPE_BASES, default="step",
                   help="command the shaper is applied to (default %(default)s)")
    p.add_argument("--tolerance", type=float, default=0.05,
                   help="EI vibration tolerance at the design frequency (default %(default)g)")
    add_problem_arguments(p)
    p.add_argument("--insensitivity", action="store_true",
                   help="also play the command with the flexible frequency off by --errors")
    p.add_argument("--errors", default="-0.3:0.3:0.05",
                   help="relative flexible-frequency errors (default %(default)s)")
    p.add_argument("--compare", action="store_true",
                   help="all baselines and both optimized designs on the same plant")
    p.add_argument("--png", metavar="FILE", help="with --compare: write the figure")
    p.add_argument("--json", metavar="FILE", help="write the result (or the table) as JSON")
    p.add_argument("--series", action="store_true",
                   help="include the played time series in --json")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..optimization.baselines import baseline, shaper_modes
    from ..optimization.insensitivity import insensitivity_curve
    params = params_from_args(args)
    problem = problem_from_args(args, params.servo.rate)
    errors = _errors(args.errors)
    modes = (shaper_modes(params, frequency=args.frequency, damping=args.damping)
             if args.frequency is not None else args.modes)
    if args.compare:
        return _run_compare(args, params, problem, errors, modes)
    if args.png:
        raise OptimizationError("--png needs --compare")
    result = baseline(params, args.shaper, problem.target, problem.tf, modes=modes,
                      base=args.base, tolerance=args.tolerance, window=args.window)
    print(result.summary())
    shaper = result.info.get("shaper")
    if shaper:
        for m in shaper["modes"]:
            print(f"  cancels {m['name']} mode: wn {m['wn_rad_s']:.4f} rad/s, zeta {m['zeta']:.4f}")
        times = ", ".join(f"{t:.2f}" for t in shaper["times_s"])
        amps = ", ".join(f"{a:.4f}" for a in shaper["amplitudes"])
        print(f"  impulses at [{times}] s, amplitudes [{amps}]")
    d = result.to_dict(series=args.series)
    d["params"] = params.source
    if args.insensitivity:
        curve = insensitivity_curve(params, result.theta_c, result.target, result.tf, errors,
                                    args.window)
        d["insensitivity"] = curve.to_dict()
        for e, r in zip(curve.errors, curve.residual_tip_max_m):
            tip = "out of range" if not math.isfinite(r) else f"{r * 1000:.2f} mm"
            print(f"  frequency {round(100 * e):+d} %: residual tip {tip}")
    if args.json:
        write_json(args.json, d)
    return 0


def _run_compare(args, params, problem, errors, modes) -> int:
    import sys

    from ..optimization.compare import DEFAULT_ROWS, compare
    comp = compare(params, problem, DEFAULT_ROWS, modes=modes, base=args.base, errors=errors,
                   window=args.window,
                   progress=lambda line: print(line, file=sys.stderr, flush=True))
    print(f"{params.source}: {math.degrees(problem.target):g} deg, tf {problem.tf:g} s, "
          f"{problem.intervals} intervals; played on the stick-slip plant; residuals over "
          f"[tf, tf + {args.window:g} s]; worst residual tip over flexible-frequency errors "
          f"{round(100 * errors[0]):+d} %..{round(100 * errors[-1]):+d} %")
    print(comp.markdown())
    if args.json:
        d = comp.to_dict()
        if not args.series:
            for design in d["designs"]:
                design.pop("playback_series", None)
        write_json(args.json, d)
    if args.png:
        plot_comparison(comp, args.png, params)
        print(f"figure: {args.png}")
    return 0


def plot_comparison(comp, path: str, params=None) -> None:
    """Four panels: hub angle, hub error near the target (stiction band), tip, insensitivity.

    Every design is drawn over the same time span: a design whose playback ended earlier
    (a shorter move time, so a shorter residual window) is played on ``params`` (the plant of
    the comparison) up to the longest one. One legend above the panels, one colour per design.
    """
    import numpy as np
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise FlexlinkError(f"--png needs matplotlib: {exc}") from None
    from pathlib import Path

    from ..optimization.results import plant_params
    from ..simulation import simulate

    # the step's 190 mm tip swamps the other traces
    designs = [d for d in comp.designs if d.playback_series is not None and d.model != "step"]
    t_end = max((d.playback_series.t[-1] for d in designs), default=0.0)
    colours = {d.model: f"C{k}" for k, d in enumerate(designs)}
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 13.5))
    ax_th, ax_err, ax_tip, ax_ins = axes
    target = math.degrees(comp.problem.target)
    for d in designs:
        r = d.playback_series
        if params is not None and r.t[-1] < t_end - 1e-9:
            r = simulate(plant_params(params), d.theta_c, t_end)
        c = colours[d.model]
        ax_th.plot(r.t, np.degrees(r.theta), color=c, label=d.model)
        ax_err.plot(r.t, target - np.degrees(r.theta), color=c)
        ax_tip.plot(r.t, 1000 * r.tip, color=c)
    ax_th.axhline(target, color="k", lw=0.5)
    ax_th.set_ylabel("hub angle theta, deg")
    ax_th.set_xlabel("t, s")
    source = Path(comp.params_source).name if comp.params_source else "parameters"
    ax_th.set_title(f"{target:g} deg slews in {comp.problem.tf:g} s on the stick-slip plant "
                    f"({source})", fontsize=10)
    if comp.stiction_band_rad:
        b = math.degrees(comp.stiction_band_rad)
        ax_err.axhspan(-b, b, color="0.9")
        ax_err.text(0.99, 0.97, f"grey: stiction band +-{b:.2f} deg", ha="right", va="top",
                    fontsize=8, transform=ax_err.transAxes)
    ax_err.set_xlim(comp.problem.tf - 0.5, t_end)
    ax_err.set_ylim(-1.5, 1.5)
    ax_err.axhline(0.0, color="k", lw=0.5)
    ax_err.set_ylabel("target - theta, deg")
    ax_err.set_xlabel("t, s")
    ax_tip.set_ylabel("tip deflection, mm")
    ax_tip.set_xlabel("t, s")
    for name, curve in comp.curves.items():
        if name not in colours:
            continue
        ax_ins.semilogy(100 * curve.errors, 1000 * np.maximum(curve.residual_tip_max_m, 1e-4),
                        "o-", ms=3, color=colours[name])
    ax_ins.set_xlabel("flexible-frequency error of the plant, %")
    ax_ins.set_ylabel("residual tip after tf, mm")
    ax_ins.grid(True, which="both", lw=0.3)
    for ax in axes:
        ax.tick_params(labelsize=9)
    handles, labels = ax_th.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=min(4, len(labels)), fontsize=9,
               frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(path, dpi=110)
    plt.close(fig)

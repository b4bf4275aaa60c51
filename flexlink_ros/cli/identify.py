"""flexlink identify / flexlink iterate: models from recorded bags, and the paper's design loop."""
from __future__ import annotations

import math
import shlex

from ..errors import FlexlinkError, IdentificationError
from ..params import default_params_path, dump_params, field_names, load_params
from ._choices import GREY_BOX_DEFAULT_FREE
from ._common import add_params_argument, params_from_args, write_json


def _names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    return [n.strip() for n in text.replace(" ", ",").split(",") if n.strip()]


def _bounds(items: list[str] | None) -> dict:
    out = {}
    for item in items or []:
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not (sep and sep2):
                raise ValueError
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise IdentificationError(f"--bound {item!r}: expected NAME=LOWER:UPPER, e.g. "
                                      "actuator.coulomb=0:0.1") from None
    return out


def _command_line(args) -> str:
    """The identify command as a user would type it (recorded in the output's meta)."""
    parts = ["flexlink", "identify", *args.bags, "--model", args.model]
    for opt in ("free", "params", "signals", "max_nfev"):
        value = getattr(args, opt)
        if value is not None:
            parts += [f"--{opt.replace('_', '-')}", str(value)]
    if args.t_window:
        parts += ["--t-window", *(f"{v:g}" for v in args.t_window)]
    for b in args.bound or []:
        parts += ["--bound", b]
    return " ".join(shlex.quote(x) for x in parts)


def check_free(params, free: list[str], bounds: dict) -> None:
    """--free and --bound checked against the starting parameters before any bag is read (the
    fitting layer's own rules, :func:`~flexlink_ros.identification.grey_box.free_parameters`):
    IdentificationError naming the option and the value."""
    from ..identification.grey_box import free_parameters
    try:
        free_parameters(params, free)
    except FlexlinkError as exc:
        raise IdentificationError(f"--free {','.join(free)}: {exc}") from None
    if bounds:
        try:
            free_parameters(params, free, bounds)
        except FlexlinkError as exc:
            raise IdentificationError(f"--bound: {exc}") from None


def _read_bags(paths: list[str]):
    from ..bags import read_recording
    return [read_recording(p) for p in paths]


def register(sub) -> None:
    p = sub.add_parser(
        "identify", help="identify a model from recorded bags",
        description="Fit the second-order closed loop (wn, zeta) or the high-fidelity model's "
        "physical parameters (simulating each recorded theta_c through the 50 Hz PD servo and "
        "the stick-slip plant) to one or more bags. Prints estimates with standard errors, "
        "correlations, identifiability warnings, RMSE/NRMSE per bag and signal "
        "(NRMSE = 100 ||y - y_hat|| / ||y - mean(y)||) and a residual analysis; writes the "
        "identified parameter file, a JSON summary and PNG plots.")
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directories (or .mcap files)")
    p.add_argument("--model", choices=("second_order", "high_fidelity"), default="high_fidelity")
    p.add_argument("--free", metavar="NAMES",
                   help="comma-separated dotted parameters to estimate (high_fidelity; default "
                   f"{','.join(GREY_BOX_DEFAULT_FREE)}); e.g. effects.stiction.breakaway")
    add_params_argument(p)
    p.add_argument("--out", metavar="YAML", help="write the identified parameter file")
    p.add_argument("--json", metavar="FILE", help="write the JSON summary")
    p.add_argument("--plots", metavar="DIR", help="write measured-vs-simulated and residual PNGs")
    p.add_argument("--signals", default="theta,tip",
                   help="signals to match (high_fidelity): theta, tip, theta_dot (default theta,tip)")
    p.add_argument("--t-window", nargs=2, type=float, metavar=("T0", "T1"),
                   help="fit only t0 <= t <= t1 (s from each recording's start)")
    p.add_argument("--bound", action="append", metavar="NAME=LO:HI",
                   help="bounds of a free parameter (repeatable)")
    p.add_argument("--max-nfev", type=int, default=40, help="residual evaluations per stage")
    p.add_argument("--bootstrap", type=int, default=0, metavar="N",
                   help="also estimate standard errors from N simulated repetitions")
    p.add_argument("--list-fields", action="store_true", help="list the dotted parameter names")
    p.add_argument("--quiet", action="store_true", help="print only the estimates")
    p.set_defaults(func=run)

    q = sub.add_parser(
        "iterate", help="identify -> design -> play -> identify, round by round",
        description="The paper's iteration on the offline testbed: play an identification step, "
        "identify the free parameters, design the optimized slew with the identified model, "
        "play it, identify again from all recordings, until the parameters change by less than "
        "--tol-param and the residual vibration improves by less than --tol-vibration, or "
        "--rounds rounds. Round 0 designs with the starting model.")
    add_params_argument(q)
    q.add_argument("--perturb", action="append", metavar="NAME=FACTOR",
                   help="start from --params with NAME multiplied by FACTOR (repeatable)")
    q.add_argument("--truth", metavar="YAML",
                   help="parameters of the simulated testbed that plays (default: the shipped testbed)")
    q.add_argument("--noise-theta", type=float, default=2e-4, help="encoder noise, rad (1 sigma), "
                   "used when the truth file has none")
    q.add_argument("--noise-tip", type=float, default=2e-4, help="tip sensor noise, m (1 "
                   "sigma; default %(default)g), used when the truth file has none")
    q.add_argument("--seed", type=int, default=0, help="sensor noise seed of the first run")
    q.add_argument("--step-bag", action="append", metavar="BAG",
                   help="use this recorded identification experiment instead of playing a step")
    q.add_argument("--free", metavar="NAMES", help="comma-separated dotted parameters "
                   "identified each round (default: the grey-box defaults; see "
                   "`flexlink identify --list-fields`)")
    q.add_argument("--target-deg", type=float, default=90.0,
                   help="slew angle of the designs, deg (default %(default)g)")
    q.add_argument("--tf", type=float, default=2.0,
                   help="move time of the designs, s (default %(default)g)")
    q.add_argument("--intervals", type=int, default=20,
                   help="piecewise-constant rate intervals N of the designs (default "
                   "%(default)d)")
    q.add_argument("--rounds", type=int, default=4,
                   help="most identify-design-play rounds after round 0 (default %(default)d)")
    q.add_argument("--window", type=float, default=4.0,
                   help="residual-vibration window after tf, s (default %(default)g)")
    q.add_argument("--tol-param", type=float, default=0.01,
                   help="stop when every identified parameter changes by less than this "
                   "fraction between rounds (default %(default)g = 1 %%)")
    q.add_argument("--tol-vibration", type=float, default=0.1,
                   help="... and the residual tip vibration improves by less than this "
                   "fraction (default %(default)g = 10 %%)")
    q.add_argument("--json", metavar="FILE", help="write every round's figures as JSON")
    q.add_argument("--out", metavar="YAML", help="write the final identified parameter file")
    q.add_argument("--plot", metavar="PNG", help="plot vibration and model error per round")
    q.set_defaults(func=run_iterate)


def run(args) -> int:
    from ..identification import DEFAULT_FREE, fit_grey_box, fit_second_order
    from ..identification import report
    if args.list_fields:
        print("\n".join(field_names()))
        return 0
    params = params_from_args(args)
    if args.model == "second_order":
        if args.free or args.bound:
            raise IdentificationError("--free and --bound apply to --model high_fidelity; the "
                                      "second-order model always estimates wn and zeta")
    else:   # bad names fail now, not after every bag is read
        free = _names(args.free) or list(DEFAULT_FREE)
        bounds = _bounds(args.bound)
        check_free(params, free, bounds)
    recordings = _read_bags(args.bags)
    t_window = tuple(args.t_window) if args.t_window else None
    command = _command_line(args)
    boot = None
    if args.model == "second_order":
        fit = fit_second_order(recordings, t_window, params=params)
        if args.quiet:
            print(f"wn {fit.wn:.6g} +- {fit.stderr['wn']:.3g} rad/s, zeta {fit.zeta:.6g} +- "
                  f"{fit.stderr['zeta']:.3g}")
    else:
        fit = fit_grey_box(params, recordings, free, signals=tuple(_names(args.signals)),
                           bounds=bounds, max_nfev=args.max_nfev, t_window=t_window)
        if args.bootstrap:
            from ..identification.grey_box import bootstrap
            boot = bootstrap(fit, n=args.bootstrap)
        if args.quiet:
            for n in fit.names:
                flag = "" if fit.identifiable[n] else "  (not identifiable)"
                print(f"{n} {fit.values[n]:.6g} +- {fit.stderr[n]:.3g}{flag}")
    if not args.quiet:
        print(report.summary(fit))
        if boot is not None:
            print(f"\nbootstrap ({boot.samples.shape[0]} replicates, {boot.wall_time_s:.1f} s): "
                  + ", ".join(f"{n} +- {boot.stderr[n]:.3g}" for n in boot.names))
    if args.out:
        report.write_params(fit, args.out, command=command)
        print(f"wrote {args.out}")
    if args.json:
        write_json(args.json, report.to_json(fit, bootstrap=boot))
        print(f"wrote {args.json}")
    if args.plots:
        from ..identification.plots import plot_fit
        files = plot_fit(fit, args.plots)
        print(f"wrote {len(files)} plots to {args.plots}")
    return 0


def _perturbed(params, items):
    updates = {}
    for item in items or []:
        name, sep, factor = item.partition("=")
        try:
            if not sep:
                raise ValueError
            f = float(factor)
        except ValueError:
            raise IdentificationError(f"--perturb {item!r}: expected NAME=FACTOR, e.g. "
                                      "link.tip_mass=1.3") from None
        updates[name.strip()] = float(params.get(name.strip())) * f
    return params.replace(updates) if updates else params


def run_iterate(args) -> int:
    from ..identification import DEFAULT_FREE
    from ..identification.iteration import SimulatedTestbed, iterate
    start = _perturbed(params_from_args(args), args.perturb)
    truth = load_params(args.truth if args.truth else default_params_path())
    updates = {"sensor.seed": args.seed}
    if truth.sensor.noise_theta == 0:
        updates["sensor.noise_theta"] = args.noise_theta
    if truth.sensor.noise_tip == 0:
        updates["sensor.noise_tip"] = args.noise_tip
    truth = truth.replace(updates)
    free = _names(args.free) or list(DEFAULT_FREE)
    check_free(start, free, {})
    ident = _read_bags(args.step_bag) if args.step_bag else None
    result = iterate(start, SimulatedTestbed(truth), free=free,
                     target=math.radians(args.target_deg), tf=args.tf, intervals=args.intervals,
                     rounds=args.rounds, window=args.window, tol_param=args.tol_param,
                     tol_vibration=args.tol_vibration, identification_recordings=ident,
                     truth=truth)
    print(result.table())
    print(f"total {result.wall_time_s:.1f} s")
    if args.out:
        dump_params(result.params, args.out, header="final model of flexlink iterate")
        print(f"wrote {args.out}")
    if args.json:
        write_json(args.json, result.as_dict())
        print(f"wrote {args.json}")
    if args.plot:
        from ..identification.plots import plot_iteration
        plot_iteration(result, args.plot)
        print(f"wrote {args.plot}")
    return 0

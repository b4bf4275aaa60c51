"""`flexlink experiment`: design the next recording that tells the competing hypotheses apart."""
from __future__ import annotations

import math
import shlex
import sys
from pathlib import Path

from ..params import default_params_path, load_params
from ._choices import EXPERIMENT_INTERVALS, EXPERIMENT_MAX_ITERATIONS
from ._common import write_json

SLEW = Path("bags") / "designs" / "high_fidelity_90deg_2s.json"   # = sources.STANDARD_SLEW


def register(sub) -> None:
    p = sub.add_parser(
        "experiment", help="design the experiment that tells competing hypotheses apart",
        description="From a diagnosis report (its undecided candidate effects) or the model "
        "alone (the candidate library at small magnitudes), design the command theta_c that "
        "maximises the soft minimum over hypothesis pairs of the noise-weighted output "
        "distance after the nuisance refit, within the torque, tip and travel limits. "
        "Prints the criterion of the design, the standard manoeuvres, a PRBS and a chirp; "
        "--json writes the design in the format of `flexlink optimize --json` (playable "
        "by the player and `flexlink bag simulate --trajectory-file`).")
    p.add_argument("--model", metavar="YAML", default=None,
                   help="parameter file of the model (default: the shipped config/testbed.yaml)")
    p.add_argument("--report", metavar="JSON", default=None,
                   help="diagnosis report.json: its improved model and undecided candidates")
    p.add_argument("--duration", type=float, default=6.0, help="recording length, s (default 6)")
    p.add_argument("--torque-limit", type=float, default=None, metavar="NM",
                   help="|tau| bound, N m (default: the 90 deg step's peak on the model)")
    p.add_argument("--tip-limit", type=float, default=None, metavar="M",
                   help="|tip| bound, m (default 0.1 L)")
    p.add_argument("--travel-deg", type=float, default=90.0,
                   help="|theta_c| bound, degrees (default %(default)g)")
    p.add_argument("--intervals", type=int, default=EXPERIMENT_INTERVALS,
                   help="piecewise-constant rate intervals of the correction (default %(default)d)")
    p.add_argument("--max-iterations", type=int, default=EXPERIMENT_MAX_ITERATIONS,
                   help="descent iterations (default %(default)d)")
    p.add_argument("--effects", default=None, metavar="A,B",
                   help="without --report: library effects to tell apart (default: all with "
                   "a default magnitude)")
    p.add_argument("--criterion", default="discrimination",
                   choices=("discrimination", "detection", "d-optimal"),
                   help="discrimination: tell the hypotheses apart (default); detection: "
                   "maximise the expected share of the effects the finder would name against "
                   "the base model, each effect over a magnitude prior (0.6 to 1.2 x its "
                   "magnitude); d-optimal: "
                   "maximise log det of the Fisher information of --parameters (or the weakly "
                   "identified ones of --identification) under the sensor noise")
    p.add_argument("--parameters", default=None, metavar="A,B",
                   help="with --criterion d-optimal: dotted parameter names to pin down, e.g. "
                   "actuator.viscous,link.structural_damping")
    p.add_argument("--identification", metavar="JSON", default=None,
                   help="with --criterion d-optimal: a grey-box result (`flexlink identify "
                   "--json`); its not identifiable parameters and those with a relative "
                   "standard error above 10 %% are pinned down")
    p.add_argument("--standard-slew", metavar="JSON", default=None,
                   help="the 2 s optimized slew scored among the standard manoeuvres (default "
                   f"{SLEW} of the working directory or the source tree; skipped if absent)")
    p.add_argument("--after-standard", action="store_true",
                   help="the standard three recordings (90 deg step, the 2 s slew, 45 deg "
                   "move; --duration each) are already made: score every command jointly "
                   "with them and, without --report, put each library effect at the largest "
                   "magnitude they leave undecided")
    p.add_argument("--prior-bags", default=None, metavar="BAG,BAG",
                   help="recordings already made (bags, comma-separated): their commands are "
                   "scored jointly with every command as --after-standard does (each from "
                   "rest at its first command, held or cut to --duration); both may be given")
    p.add_argument("--json", metavar="FILE", required=True, help="write the design here")
    p.set_defaults(func=run)


def _problem(args):
    from ..experiment import ExperimentError, ExperimentProblem
    for flag, v in (("--duration", args.duration), ("--travel-deg", args.travel_deg)):
        if not (math.isfinite(v) and v > 0):
            raise ExperimentError(f"{flag} {v!r}: must be a number > 0")
    from ..experiment import parse_effects, read_json, weak_parameters
    parameters = tuple(parse_effects(args.parameters) or ())
    if args.criterion != "d-optimal" and (parameters or args.identification):
        raise ExperimentError("--parameters and --identification: only with --criterion "
                              "d-optimal")
    if args.identification:
        if parameters:
            raise ExperimentError("--parameters or --identification, not both")
        parameters = tuple(weak_parameters(read_json(args.identification, "--identification"),
                                           f"--identification {args.identification}"))
        if not parameters:
            raise ExperimentError(f"--identification {args.identification}: every parameter is "
                                  "identified to 10 % or better; name --parameters to pin down")
    if args.criterion == "d-optimal" and (getattr(args, "after_standard", False)
                                          or getattr(args, "prior_bags", None)):
        raise ExperimentError("--after-standard and --prior-bags: only with --criterion "
                              "discrimination or detection")
    if args.criterion == "d-optimal" and not parameters:
        raise ExperimentError("--criterion d-optimal needs --parameters or --identification")
    prob = ExperimentProblem(duration=args.duration, intervals=args.intervals,
                             torque_limit=args.torque_limit, tip_limit=args.tip_limit,
                             travel=math.radians(args.travel_deg),
                             max_iterations=args.max_iterations, criterion=args.criterion,
                             parameters=parameters)
    try:
        prob.check()
    except ExperimentError as exc:
        flag = str(exc).split(" ", 1)
        raise ExperimentError(f"--{flag[0].replace('_', '-')} {flag[1]}") from None
    return prob


def run(args) -> int:
    from ..experiment import (ExperimentError, design_experiment, load_hypotheses, load_slew,
                              parse_effects, parse_paths, prepare_hypotheses, prior_commands)
    from ..experiment.sources import STANDARD_SLEW_FILES
    problem = _problem(args)
    out = Path(args.json)
    if not out.parent.exists():
        raise ExperimentError(f"--json {args.json}: directory {out.parent} does not exist")
    if args.report and args.effects:
        raise ExperimentError("--effects: only without --report (the report names the effects)")
    params = load_params(args.model or default_params_path())
    hyps, noise = load_hypotheses(params, args.report, parse_effects(args.effects))
    slew = load_slew(args.standard_slew, STANDARD_SLEW_FILES)
    bags = parse_paths(args.prior_bags)
    for b in bags:
        if not Path(b).exists():
            raise ExperimentError(f"--prior-bags {b}: no such bag")
    prior = []
    if args.after_standard:
        from ..experiment import standard_commands
        prior = list(standard_commands(problem.duration, params.servo.rate, slew).values())
    prior += prior_commands(bags, params.servo.rate, hypotheses=hyps,
                            warn=lambda line: print(f"warning: {line}", file=sys.stderr))
    hyps, undecided = prepare_hypotheses(hyps, noise, problem, prior, bool(args.report))
    prior = prior or None
    result = design_experiment(hyps, noise, problem, slew=slew, prior=prior)
    print(result.summary())
    if undecided:
        print(f"  undecided magnitudes after the standard recordings (D = "
              f"{undecided['level']:.3g}): " + ", ".join(
                  f"{k} x{v['scale']:.3g}" for k, v in undecided["hypotheses"].items()))
    d = result.as_dict()
    d["params"] = params.source
    if undecided:
        d["undecided_magnitudes"] = undecided
    d["command"] = shlex.join(["flexlink", "experiment"] + [
        x for flag, v in (("--model", args.model), ("--report", args.report),
                          ("--duration", args.duration), ("--torque-limit", args.torque_limit),
                          ("--tip-limit", args.tip_limit), ("--travel-deg", args.travel_deg),
                          ("--intervals", args.intervals),
                          ("--max-iterations", args.max_iterations),
                          ("--effects", args.effects), ("--prior-bags", args.prior_bags),
                          ("--json", args.json))
        + (("--criterion", args.criterion),) * (args.criterion != "discrimination")
        + (("--parameters", ",".join(problem.parameters)),) * (args.criterion == "d-optimal")
        if v is not None for x in (flag, f"{v:g}" if isinstance(v, float) else str(v))]
        + ["--after-standard"] * bool(args.after_standard))
    write_json(args.json, d)
    return 0

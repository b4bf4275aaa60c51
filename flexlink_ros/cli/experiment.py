"""`flexlink experiment`: design the next recording that tells the competing hypotheses apart."""
from __future__ import annotations

import json
import math
import shlex
from pathlib import Path

from ..params import default_params_path, load_params
from ._choices import EXPERIMENT_INTERVALS, EXPERIMENT_MAX_ITERATIONS
from ._common import write_json

SLEW = Path("bags") / "designs" / "high_fidelity_90deg_2s.json"
#: Where the standard 2 s optimized slew is looked for: the working directory, the source tree.
SLEW_FILES = (SLEW, Path(__file__).resolve().parents[2] / SLEW)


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
    p.add_argument("--standard-slew", metavar="JSON", default=None,
                   help="the 2 s optimized slew scored among the standard manoeuvres (default "
                   f"{SLEW} of the working directory or the source tree; skipped if absent)")
    p.add_argument("--json", metavar="FILE", required=True, help="write the design here")
    p.set_defaults(func=run)


def _problem(args):
    from ..experiment import ExperimentError, ExperimentProblem
    for flag, v in (("--duration", args.duration), ("--travel-deg", args.travel_deg)):
        if not (math.isfinite(v) and v > 0):
            raise ExperimentError(f"{flag} {v!r}: must be a number > 0")
    prob = ExperimentProblem(duration=args.duration, intervals=args.intervals,
                             torque_limit=args.torque_limit, tip_limit=args.tip_limit,
                             travel=math.radians(args.travel_deg),
                             max_iterations=args.max_iterations)
    try:
        prob.check()
    except ExperimentError as exc:
        flag = str(exc).split(" ", 1)
        raise ExperimentError(f"--{flag[0].replace('_', '-')} {flag[1]}") from None
    return prob


def run(args) -> int:
    import numpy as np

    from ..experiment import (ExperimentError, default_hypotheses, design_experiment,
                              hypotheses_from_report)
    problem = _problem(args)
    out = Path(args.json)
    if not out.parent.exists():
        raise ExperimentError(f"--json {args.json}: directory {out.parent} does not exist")
    if args.report and args.effects:
        raise ExperimentError("--effects: only without --report (the report names the effects)")
    params = load_params(args.model or default_params_path())
    noise = {}
    if args.report:
        try:
            report = json.loads(Path(args.report).read_text())
        except FileNotFoundError:
            raise ExperimentError(f"--report {args.report}: file not found") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise ExperimentError(f"--report {args.report}: not readable JSON ({exc})") from None
        hyps = hypotheses_from_report(report, params)
        noise = {k: v for k, v in (report.get("noise") or {}).items() if isinstance(v, float)}
    else:
        effects = [e.strip() for e in args.effects.split(",") if e.strip()] if args.effects \
            else None
        hyps = default_hypotheses(params, effects)
        s = params.sensor
        noise = {k: v for k, v in (("theta", s.noise_theta), ("tip", s.noise_tip)) if v > 0}
    slew = None
    if args.standard_slew and not Path(args.standard_slew).exists():
        raise ExperimentError(f"--standard-slew {args.standard_slew}: file not found")
    for f in ([Path(args.standard_slew)] if args.standard_slew else SLEW_FILES):
        if f.exists():
            try:
                slew = np.asarray(json.loads(f.read_text())["theta_c"], dtype=float)
            except (OSError, ValueError, KeyError, TypeError):
                raise ExperimentError(f"--standard-slew {f}: no 'theta_c' list") from None
            break
    result = design_experiment(hyps, noise, problem, slew=slew)
    print(result.summary())
    d = result.as_dict()
    d["params"] = params.source
    d["command"] = shlex.join(["flexlink", "experiment"] + [
        x for flag, v in (("--model", args.model), ("--report", args.report),
                          ("--duration", args.duration), ("--torque-limit", args.torque_limit),
                          ("--tip-limit", args.tip_limit), ("--travel-deg", args.travel_deg),
                          ("--intervals", args.intervals),
                          ("--max-iterations", args.max_iterations),
                          ("--effects", args.effects), ("--json", args.json))
        if v is not None for x in (flag, f"{v:g}" if isinstance(v, float) else str(v))])
    write_json(args.json, d)
    return 0

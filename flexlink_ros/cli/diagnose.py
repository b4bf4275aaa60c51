"""flexlink diagnose: which physics does the model leave out of these recordings?

    flexlink diagnose --model NOMINAL.yaml BAG [BAG ...] --json report.json --html report.html
    flexlink diagnose --model NOMINAL.yaml --sim SIM_BAG BAG       # two recordings directly

Progress (which candidate, how many done, elapsed) goes to stderr; a short summary (verdict,
where, what, before/after fit) to stdout. Exit status 0 whatever the verdict (it is data, not
an error); 2 on bad input.

The files of a diagnosis (report.json, the HTML page, the improved model's YAML) are written
here, by :func:`write_outputs`; the library (flexlink_ros.diagnosis) writes none.
"""
from __future__ import annotations

import sys

from ..effects import LIBRARY_ORDER
from ..errors import FlexlinkError
from ..params import field_names, load_params
from ._common import write_json


def register(sub) -> None:
    p = sub.add_parser(
        "diagnose", help="find the physics a model leaves out of recordings",
        description="Refit the nominal model's physical parameters on the bags, locate where the "
        "residual is significant, rank a library of candidate effects ("
        f"{', '.join(LIBRARY_ORDER)}) by BIC and held-out "
        "validation with forward selection, and report the verdict (no_mismatch, "
        "missing_physics, unexplained), an improved parameter file, report.json and an HTML page.")
    p.add_argument("bags", nargs="*", metavar="BAG", help="rosbag2 bag directories (or .mcap files)")
    p.add_argument("--model", required=True, metavar="YAML",
                   help="the nominal model (project parameter schema)")
    p.add_argument("--sim", metavar="SIM_BAG",
                   help="a recording of the simulated testbed (e.g. from the ROS graph): the "
                   "parameter file stored in it becomes the nominal model (else --model), each "
                   "bag with the same command is compared with it tick by tick, and the bags "
                   "are diagnosed against that model")
    p.add_argument("--json", metavar="FILE", help="write report.json here")
    p.add_argument("--html", metavar="FILE", help="write a self-contained HTML report here")
    p.add_argument("--params-out", metavar="YAML",
                   help="write the improved model here (default: next to --json as "
                   "improved.yaml, else not written)")
    p.add_argument("--free", metavar="NAMES",
                   help="comma-separated parameters refitted first (default: inertia, viscous, "
                   "coulomb if non-zero, stiffness scale, structural damping, tip mass)")
    p.add_argument("--candidates", metavar="NAMES", help="comma-separated subset of the library")
    p.add_argument("--heldout-bag", action="append", default=[], metavar="BAG",
                   help="hold this bag out for validation (repeatable); default: alternate "
                   "1 s blocks of every bag")
    p.add_argument("--block", type=float, default=1.0, metavar="S",
                   help="length of the held-out blocks, s (default 1)")
    p.add_argument("--max-effects", type=int, default=3, help="most effects to add (default 3)")
    p.add_argument("--bic-threshold", type=float, default=None,
                   help="BIC decrease a candidate must achieve (default 10)")
    p.add_argument("--null-replicas", type=int, default=None, metavar="N",
                   help="replicas of the null (the fitted model with noise in the loop) that "
                   "calibrate every round's threshold and the verdict (default 24; 0: fixed "
                   "thresholds alone)")
    p.add_argument("--local-noise", action="store_true",
                   help="noise levels as the median over 1 s windows, not whole recordings "
                   "(a lightly damped mode ringing after a step does not pass for noise)")
    p.add_argument("--rest-offsets", action="store_true",
                   help="a free offset per rest run of the hub in every likelihood (where a "
                   "hub that friction holds stops is decided by the loop's noise too)")
    p.add_argument("--whiten", action="store_true",
                   help="whiten every likelihood by the colour the refitted nominal's noise "
                   "in the loop gives its tip residual (docs/diagnosis.md, 'The likelihood')")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def _read(path: str):
    from ..bags import read_recording
    rec = read_recording(path)
    rec.name = str(path)
    return rec


def run(args) -> int:
    from ..diagnosis import Diagnosis
    from ..diagnosis.data import DiagnosisError
    from pathlib import Path

    if not args.bags:
        raise DiagnosisError("no bags given: name at least one recording (BAG ...)")
    settings = settings_from_args(args)   # a bad option fails here, before any reading
    nominal = load_params(args.model)
    check_free(nominal, settings.free)
    recordings = [_read(b) for b in args.bags]
    direct = []
    if args.sim:
        sim_rec = _read(args.sim)
        nominal = _nominal_from_sim(nominal, sim_rec, args)
        direct = _direct_comparison(sim_rec, recordings)
        for row in direct:
            sig = ", ".join(f"{k} {v:.3g}" for k, v in row["rmse"].items())
            print(f"{row['bag']} vs {row['sim']}: RMSE {sig} over {row['n']} ticks")
    params_out = args.params_out
    if params_out is None and args.json:
        params_out = str(Path(args.json).with_name("improved.yaml"))
    # the output folders exist before minutes of fitting, so nothing is lost at the end
    for out in (args.json, args.html, params_out):
        if out:
            try:
                Path(out).resolve().parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise DiagnosisError(f"cannot create the folder of {out}: {exc.strerror}") from None
    progress = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    report = Diagnosis(nominal, recordings, settings, progress=progress).run()
    if direct:
        report.extra["direct_comparison"] = direct
    write_outputs(report, params_path=params_out)   # the summary names the improved model
    print(report.summary())
    for label, path in write_outputs(report, json_path=args.json, html_path=args.html):
        print(f"{label}: {path}")
    return 0


def settings_from_args(args):
    """The DiagnosisSettings of the command line's options (DiagnosisError on a bad value)."""
    from ..diagnosis import DiagnosisSettings

    def names(text):
        return [s.strip() for s in text.split(",") if s.strip()] if text else None

    options = {"free": names(args.free), "candidates": names(args.candidates),
               "heldout_bags": [str(b) for b in args.heldout_bag], "block_s": args.block,
               "max_effects": args.max_effects, "local_noise": args.local_noise,
               "rest_offsets": args.rest_offsets, "whiten": args.whiten}
    if args.bic_threshold is not None:
        options["bic_threshold"] = args.bic_threshold
    if args.null_replicas is not None:
        options["n_null"] = args.null_replicas
    return DiagnosisSettings(**options)


def check_free(nominal, names) -> None:
    """--free checked against the nominal model before any bag is read: every name must be a
    numeric parameter the refit can set (a dotted field of the schema, an effect the nominal
    switches on, or a virtual ``effects.NAME.excess``: diagnosis.candidates.current_value),
    listed once. DiagnosisError naming the option and the value."""
    import math
    from ..diagnosis.candidates import current_value
    from ..identification.grey_box import _NOT_FREE as NOT_FREE
    from ..diagnosis.data import DiagnosisError

    if names is None:
        return
    if not names:
        raise DiagnosisError("--free: no parameter named (leave the option out for the default "
                             "list)")
    twice = sorted({n for n in names if list(names).count(n) > 1})
    if twice:
        raise DiagnosisError(f"--free {','.join(names)}: {', '.join(twice)} listed twice")
    numeric = set(field_names())
    for name in names:
        if name in numeric and name.startswith(NOT_FREE):   # the fitting layer's rule, as identify applies it
            raise DiagnosisError(f"--free {name}: cannot be estimated (sensor, model and "
                                 "servo-rate settings are fixed properties of the experiment)")
        ok = name in numeric or (name.startswith("effects.") and name.endswith(".excess"))
        try:
            ok = ok and math.isfinite(current_value(nominal, name))
        except (FlexlinkError, KeyError, TypeError, ValueError):
            ok = False
        effect = name.split(".")[1] if name.startswith("effects.") and "." in name[8:] else None
        if not ok and effect in LIBRARY_ORDER and effect not in nominal.effects:
            raise DiagnosisError(f"--free {name}: the effect {effect} is not switched on in "
                                 f"{nominal.source or 'the nominal model'} (add it under "
                                 f"effects: with a starting value, or leave it to the "
                                 f"candidate {effect})")
        if not ok:
            raise DiagnosisError(
                f"--free {name}: not a numeric parameter of {nominal.source or 'the model'} "
                "(a dotted field such as actuator.coulomb, or effects.NAME.FIELD of an effect "
                "it switches on; `flexlink identify --list-fields` lists them)")


# -- the files of a diagnosis ------------------------------------------------------------------

def write_improved_params(report, path) -> None:
    """The improved model as a parameter file (the project's YAML schema); notes it in the report.

    The header names the verdict and the findings; ``report.params_file`` becomes ``path``
    (report.json ``improved.params_file``).
    """
    from ..params import dump_params
    findings = ", ".join(f["effect"] for f in report.findings) or "none"
    dump_params(report.improved_params, path,
                header=f"improved model written by flexlink diagnose\nverdict: {report.verdict}"
                f"\nfindings: {findings}")
    report.params_file = str(path)


def write_report_json(report, path) -> None:
    """report.json: ``report.to_dict()`` as indented JSON (NaN and inf as null)."""
    write_json(path, report.to_dict())


def write_report_html(report, path) -> None:
    """The self-contained HTML page of the report (flexlink_ros.diagnosis.html)."""
    from pathlib import Path
    from ..diagnosis.html import render_html
    Path(path).write_text(render_html(report))


def write_outputs(report, *, json_path=None, html_path=None, params_path=None) -> list:
    """Write the files of a diagnosis that are given a path; returns (what, path) pairs.

    The improved model first (report.json names its file), then report.json, then the page.
    """
    written = []
    if params_path:
        write_improved_params(report, params_path)
        written.append(("improved model", str(params_path)))
    if json_path:
        write_report_json(report, json_path)
        written.append(("report", str(json_path)))
    if html_path:
        write_report_html(report, html_path)
        written.append(("html", str(html_path)))
    return written


def _nominal_from_sim(nominal, sim_rec, args):
    """With --sim, the nominal model is the one the simulated recording was made with.

    That is the parameter file stored in the simulated bag (with its effects and sensor noise
    removed: what the simulation stands for), else --model.
    """
    from ..diagnosis.data import DiagnosisError
    from ..params import params_from_dict
    import yaml

    if sim_rec.params_yaml:
        try:
            nominal = params_from_dict(yaml.safe_load(sim_rec.params_yaml),
                                       source=f"{args.sim}:params.yaml").nominal()
        except FlexlinkError as exc:
            raise DiagnosisError(f"{args.sim}: its stored parameter file is not valid: {exc}") from None
    return nominal


def _direct_comparison(sim_rec, recordings) -> list[dict]:
    """Tick-by-tick RMSE between the simulated recording and each bag (same command only)."""
    import numpy as np
    from ..bags import compare_recordings

    rows = []
    for rec in recordings:
        n = min(len(rec), len(sim_rec))
        same_cmd = n > 0 and np.allclose(rec.theta_c[:n], sim_rec.theta_c[:n], atol=1e-9)
        if not same_cmd:
            rows.append({"bag": rec.name, "sim": sim_rec.name, "n": 0, "rmse": {},
                         "note": "different commands: not compared tick by tick"})
            continue
        cmp = compare_recordings(rec, sim_rec)
        rows.append({"bag": rec.name, "sim": sim_rec.name, "n": cmp.n,
                     "rmse": {s.signal: s.rmse for s in cmp.signals},
                     "max_abs": {s.signal: s.max_abs for s in cmp.signals}})
    return rows

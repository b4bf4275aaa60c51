"""flexlink demo: the main job (the paper's workflow through the ROS 2 graph, with a report)."""
from __future__ import annotations

import math
import sys
from pathlib import Path


DESCRIPTION = """The paper's whole workflow on the simulated testbed, through the real ROS 2 graph
(lockstep simulation time, loopback-only DDS discovery, every run recorded to a bag):
  1. bring up plant (testbed, Coulomb friction and sensor noise on), servo, player, recorder
     and the optimizer node;
  2. 90 deg step -> bag -> second-order fit (wn, zeta beside the paper's 4.147 rad/s, 0.145);
  3. second-order optimized slew requested through the optimizer service, played, recorded;
  4. the recordings diagnosed against the friction-free model -> the missing physics, named;
  5. high-fidelity identification, high-fidelity slew requested, played, recorded;
  5c. when the diagnosis is ambiguous (competing candidates) or a parameter is weakly
     identified: the experiment that settles it, designed through the optimizer service
     (~/design_experiment), played, recorded, and every bag diagnosed again (--experiment);
  6. OUT/report.html (+ PNG plots), OUT/summary.json, bags in OUT/bags/.
Exit code 0 when every step ran, 1 when a step failed (it is named), 2 for bad options."""


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job: the paper's workflow through the graph",
                       description=DESCRIPTION, formatter_class=_Raw)
    p.add_argument("--out", default="out/demo", help="output folder (bags, models, report): "
                   "empty, new, or the output of an earlier run, which moves to "
                   "<OUT>.previous (default out/demo in the current directory)")
    p.add_argument("--params", metavar="YAML", help="testbed parameter file (default: the "
                   "shipped config/testbed.yaml)")
    p.add_argument("--target-deg", type=float, default=90.0, help="slew angle, deg (90)")
    p.add_argument("--tf", type=float, default=2.0, help="slew time, s (2.0)")
    p.add_argument("--intervals", type=int, default=20, help="piecewise-constant rate "
                   "intervals N of the optimized command (20)")
    p.add_argument("--noise-theta", type=float, default=2e-4, help="hub angle noise, rad (2e-4)")
    p.add_argument("--noise-tip", type=float, default=2e-4, help="tip sensor noise, m (2e-4)")
    p.add_argument("--seed", type=int, default=1, help="sensor noise seed (1)")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the graph (default: the "
                   "environment's, else one derived from the process id)")
    p.add_argument("--quick", action="store_true", help="short mode for CI: a smaller "
                   "candidate library in the diagnosis")
    p.add_argument("--robust", action="store_true", help="also design, play and record a "
                   "robust slew over 3 standard errors of the identified model (its row in "
                   "the report)")
    p.add_argument("--robust-frequency", type=float, default=0.0, metavar="R",
                   help="with --robust: a flexible-frequency range of at least -+R (e.g. 0.2)")
    p.add_argument("--experiment", choices=("auto", "always", "never"), default="auto",
                   help="the experiment-design step: auto = only when the diagnosis is "
                   "ambiguous or a parameter is not identifiable (default), always, never")
    p.add_argument("--experiment-criterion", default="auto",
                   choices=("auto", "discrimination", "detection", "d-optimal"),
                   help="the experiment step's criterion: auto = discrimination when the "
                   "diagnosis is ambiguous, d-optimal when a parameter is weakly identified "
                   "(default); or one of the design criteria of `flexlink experiment`")
    p.add_argument("--no-animation", action="store_true", help="skip the animated GIF of the "
                   "two slews in the report (saves a few seconds)")
    p.set_defaults(func=run)


class _Raw(__import__("argparse").RawDescriptionHelpFormatter):
    pass


def run(args) -> int:
    from ..workflow.main_job import JobOptions, StepFailed, run_main_job
    opts = JobOptions(out=Path(args.out), target_deg=args.target_deg, tf=args.tf,
                      intervals=args.intervals, params=Path(args.params) if args.params else None,
                      noise_theta=args.noise_theta, noise_tip=args.noise_tip, seed=args.seed,
                      domain_id=args.domain_id, quick=args.quick, robust=args.robust,
                      robust_frequency=args.robust_frequency,
                      animation=not args.no_animation, experiment=args.experiment,
                      experiment_criterion=args.experiment_criterion)
    opts.check()  # every option before any work: a bad one is exit 2 at once
    print(f"flexlink demo: output in {opts.out.resolve()}", flush=True)
    try:
        summary = run_main_job(opts, log=lambda line: print(line, flush=True))
    except StepFailed as exc:
        print(f"flexlink demo: {exc}", file=sys.stderr)
        print(f"flexlink demo: partial summary in {opts.out.resolve() / 'summary.json'}",
              file=sys.stderr)
        return 1
    _print_table(summary)
    return 0


def _print_table(s: dict) -> None:
    from ..workflow.main_job import PAPER
    sf, so, hf, dg = s["step_fit"], s["second_order_design"], s["high_fidelity_design"], s["diagnosis"]
    deg = math.degrees
    print()
    print("| step | figure | this run | paper |")
    print("|---|---|---|---|")
    print(f"| 2 step fit | wn | {sf['wn']:.4f} rad/s | {PAPER['wn']} rad/s |")
    print(f"| 2 step fit | zeta | {sf['zeta']:.4f} | {PAPER['zeta']} |")
    print(f"| 3 second-order design | final error | {deg(so['final_error_rad']):+.3f} deg | stops short |")
    print(f"| 3 second-order design | residual tip (measured / true) | {so['residual_tip_max_m'] * 1000:.2f} / "
          f"{so.get('residual_tip_true_m', float('nan')) * 1000:.2f} mm | rings |")
    print(f"| 4 diagnosis | verdict, effects | {dg['verdict']}: {', '.join(dg['effects']) or '-'} | Coulomb friction |")
    print(f"| 5 high-fidelity design | final error | {deg(hf['final_error_rad']):+.3f} deg "
          f"(band +-{deg(hf['stiction_band_rad']):.2f}) | inside the band |")
    print(f"| 5 high-fidelity design | residual tip (measured / true) | {hf['residual_tip_max_m'] * 1000:.2f} / "
          f"{hf.get('residual_tip_true_m', float('nan')) * 1000:.2f} mm | small |")
    rb = s.get("robust_design")
    if rb:
        print(f"| 6 robust design | final error, residual tip (measured / true) | "
              f"{deg(rb['final_error_rad']):+.3f} deg, {rb['residual_tip_max_m'] * 1000:.2f} / "
              f"{rb.get('residual_tip_true_m', float('nan')) * 1000:.2f} mm | - |")
    ex = s.get("experiment") or {}
    if ex.get("ran"):
        b, a = ex["before"], ex["after"]
        print(f"| experiment ({ex['criterion']}) | verdict, effects before -> after | "
              f"{b['verdict']}: {', '.join(b['effects']) or '-'} -> {a['verdict']}: "
              f"{', '.join(a['effects']) or '-'} | - |")
    elif ex:
        print(f"| experiment | not run | {ex.get('reason', '')} | - |")
    print()
    for st in s["steps"]:
        print(f"  step {st['number']}: {st['name']:<62} {st['seconds']:6.1f} s")
    print(f"  total {s['wall_time_s']:.1f} s")
    print(f"summary: {Path(s['output']) / 'summary.json'}")
    print(f"report:  {s['report']['html']}")
    print(f"open it: xdg-open {s['report']['html']}   (or file://{s['report']['html']} in a "
          "browser)")

"""A global bound for the robust 90 deg slew over the grid of plants (docs/optimization.md).

    .venv/bin/python scripts/tables/robust_certificate.py [--json FILE] [--quick]

Every 50 Hz command over [0, tf] is tf * 50 numbers (then the target, held). On the linear
design model (eq. 3 with M(0), no centrifugal term; Coulomb friction a constant -cd while the
hub slides forward) every plant's states are affine in those numbers as long as its hub slides
forward, so the best a forward-sliding command can do is a linear programme with a global
optimum (flexlink_ros.optimization.certificate). For each move time and torque bound the
script prints, minimised over every start tick (the tick at which the command first exceeds
the widest stiction band):

* t* of |target - theta(tf)| / 0.1 deg on the Coulomb pair (cd -30 %, +30 %, nominal link)
  and on the 27-plant grid (frequency -20/0/+20 %, Coulomb -30/0/+30 %, tip mass -20/0/+20 %);
* t* of the clamped mode's amplitude at tf / 1.5 mm, and of both figures together, on the 27;
* t* of the residual-tip condition that holds whatever the hub does after tf, on the 27;
* the MILP bound on the final error when each plant's hub slides on to one stop within
  0.5 s after tf (the Coulomb pair; start ticks 0..--milp-starts);
* the joint LP's command played on the stick-slip plant (the testbed's, Lagrangian form,
  centrifugal term, event-located stick-slip) over the whole 153-plant grid.

t* > 1 means no command of the class meets that target on those plants; the text of
docs/optimization.md states the class. Torque bounds are multiples of the 2 s paper design's
peak torque on the nominal plant.
"""
from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from flexlink_ros.blas import single_blas_thread  # noqa: E402
from flexlink_ros.jsonsafe import write_json  # noqa: E402
from flexlink_ros.optimization import SlewProblem, optimize  # noqa: E402
from flexlink_ros.optimization.certificate import certificate_lp, stop_milp  # noqa: E402
from flexlink_ros.optimization.insensitivity import robustness_grid  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402
from flexlink_ros.simulation.batch import simulate_batch  # noqa: E402

TARGET = math.pi / 2
PAIR = {"coulomb_errors": (-0.3, 0.3)}
GRID27 = {"frequency_errors": (-0.2, 0.0, 0.2), "coulomb_errors": (-0.3, 0.0, 0.3),
          "tip_mass_errors": (-0.2, 0.0, 0.2)}


def best_over_starts(fn, starts) -> dict:
    """min over start ticks of fn(start).bound, with the minimiser's result."""
    best = None
    for k in starts:
        r = fn(k)
        if best is None or r.bound < best.bound:
            best = r
    return best


def run_case(params, tf: float, ratio: float, paper_peak: float, starts,
             milp_first: int | None, headline: bool, milp_time: float) -> dict:
    """One move time and torque bound: the bounds, each minimised over its start ticks."""
    bound = ratio * paper_peak
    n = int(round(tf * params.servo.rate))
    row = {"tf_s": tf, "torque_ratio": ratio, "torque_bound_nm": bound,
           "lp_starts": [min(starts), min(max(starts), n - 1)]}
    t0 = time.perf_counter()

    def lp(figures, grid):
        return lambda k: certificate_lp(params, tf, TARGET, bound, figures=figures, start=k,
                                        **grid)

    # certificates (t* > 1) need every start tick; a figure at or below 1 needs one start that
    # reaches it, so the relaxations that certify nothing are searched on every 10th start
    cases = [("hub_error_pair", ("hub_error",), PAIR, starts)]
    if headline:
        coarse = [k for k in starts if k % 10 == 0]
        cases += [("hub_error_27", ("hub_error",), GRID27, starts),
                  ("amplitude_27", ("amplitude",), GRID27, coarse),
                  ("joint_27", ("amplitude", "hub_error"), GRID27, coarse),
                  ("residual_any_27", ("residual",), GRID27, coarse)]
    best = {}
    for key, figures, grid, ks in cases:
        r = best_over_starts(lp(figures, grid), [k for k in ks if k < n])
        best[key] = r
        row[key] = r.bound
        row[key + "_start"] = r.start
        row[key + "_starts"] = "all" if ks is starts else "every 10th"
    if milp_first is not None:
        # start ticks 0..milp_first and the pair LP's best start; a MILP stopped by its time
        # limit reports HiGHS's dual bound, still a valid lower bound
        k = best["hub_error_pair"].start
        near = {k}
        ks = sorted(set(range(min(milp_first, n - 1) + 1)) | (near & set(range(n))))
        r = best_over_starts(lambda j: stop_milp(params, tf, TARGET, bound, start=j,
                                                 time_limit=milp_time, **PAIR), ks)
        row["milp_starts"] = ks
        row["stop_milp_pair"] = r.bound
        row["stop_milp_pair_start"] = r.start
        row["stop_milp_status"] = r.status
        row["stop_milp_stops_s"] = r.stop_times_s
    if headline and math.isfinite(best["joint_27"].bound):
        # the joint optimum played on the stick-slip plant's whole grid
        cmd = np.r_[best["joint_27"].theta_c, TARGET]
        g = robustness_grid(params, cmd, TARGET, tf)
        w = g.worst()
        peak = float(np.max(np.abs(simulate_batch(params, cmd, tf + 4.0).tau)))
        row["played"] = {"lp": "joint_27", "grid_tip_mm": 1000 * w["grid_tip_m"],
                         "grid_error_deg": math.degrees(w["grid_error_rad"]),
                         "peak_torque_ratio": peak / paper_peak, "theta_c": cmd.tolist()}
    row["wall_s"] = time.perf_counter() - t0
    print(f"  tf {tf:g} s, {ratio:g}x: " + ", ".join(
        f"{k} {row[k]:.3f}" for k in row if isinstance(row[k], float)
        and k not in ("tf_s", "torque_ratio", "wall_s", "torque_bound_nm"))
        + f" ({row['wall_s']:.0f} s)", file=sys.stderr)
    return row


def _ranges(ks) -> str:
    """'0-10, 20-30' for a sorted list of ticks."""
    out, a = [], None
    for i, k in enumerate(ks):
        if a is None:
            a = k
        if i == len(ks) - 1 or ks[i + 1] != k + 1:
            out.append(f"{a}-{k}" if k > a else f"{a}")
            a = None
    return "starts " + ", ".join(out)


def markdown(rows: list[dict]) -> str:
    out = ["| tf s | torque / paper's | hub error at tf, Coulomb pair | hub error at tf, 27 plants "
           "| amplitude at tf, 27 | both at tf, 27 | residual, any hub motion after tf, 27 | "
           "final error after one stop <= 0.5 s after tf, Coulomb pair (MILP) | "
           "joint LP's command on the stick-slip plant, 153 plants: tip mm / error deg / "
           "torque ratio |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        milp = (f"{r['stop_milp_pair']:.2f} ({_ranges(r['milp_starts'])})"
                if "stop_milp_pair" in r else "")
        opt = {k: f"{r[k]:.2f}" if k in r else "" for k in ("hub_error_27", "amplitude_27",
                                                             "joint_27", "residual_any_27")}
        pl = r.get("played")
        played = (f"{pl['grid_tip_mm']:.2f} / {pl['grid_error_deg']:.3f} / "
                  f"{pl['peak_torque_ratio']:.2f}" if pl else "")
        out.append(f"| {r['tf_s']:g} | {r['torque_ratio']:g} | {r['hub_error_pair']:.2f} | "
                   f"{opt['hub_error_27']} | {opt['amplitude_27']} | {opt['joint_27']} | "
                   f"{opt['residual_any_27']} | {milp} | {played} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write every number as JSON")
    ap.add_argument("--quick", action="store_true",
                    help="every 10th start tick, the 2 s / 1.3x case only (a check, not a proof)")
    ap.add_argument("--milp-starts", type=int, default=0, metavar="K",
                    help="MILP start ticks 0..K and the pair LP's best start for 2 s / 1.3x, "
                         "the best start alone elsewhere (default 0; -2: no MILP)")
    ap.add_argument("--milp-time", type=float, default=60.0, metavar="S",
                    help="time limit of each MILP, s (then its dual bound is reported)")
    ap.add_argument("--tf", type=float, nargs="*", default=[2.0, 2.25, 2.5, 3.0])
    ap.add_argument("--torque", type=float, nargs="*", default=[1.3, 2.0, 3.0],
                    help="torque bounds as multiples of the paper design's peak")
    args = ap.parse_args(argv)
    params = testbed_params()
    paper_peak = optimize(params, SlewProblem()).playback.peak_torque_nm
    cases = [(2.0, 1.3)] if args.quick else [(tf, r) for tf in args.tf for r in args.torque]
    starts = range(0, 150, 10) if args.quick else range(150)
    start = time.perf_counter()
    rows = []
    with single_blas_thread():
        for tf, r in cases:
            head = (tf, r) == (2.0, 1.3)
            milp = None if args.milp_starts < -1 else (args.milp_starts if head else -1)
            rows.append(run_case(params, tf, r, paper_peak, starts, milp, head,
                                 args.milp_time))
    wall = time.perf_counter() - start
    print(markdown(rows))
    print(f"\npaper design's peak torque {paper_peak:.4f} N m; {platform.machine()}, "
          f"{platform.python_version()}, {wall:.0f} s wall")
    if args.json:
        write_json(args.json, {"paper_peak_torque_nm": paper_peak, "rows": rows,
                               "wall_s": wall, "machine": platform.machine()})
    return 0


if __name__ == "__main__":
    sys.exit(main())

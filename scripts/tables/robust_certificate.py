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
  0.5 s after tf (the Coulomb pair; the start ticks of --milp-starts);
* the joint LP's and the MILPs' commands played on the stick-slip plant (the testbed's:
  Lagrangian form, centrifugal term, event-located stick-slip) over the 153-plant grid.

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


def play(params, theta_c, tf: float, paper_peak: float) -> dict:
    """A command on the stick-slip plant: the whole 153-plant grid and the Coulomb triple."""
    cmd = np.r_[theta_c, TARGET]
    g = robustness_grid(params, cmd, TARGET, tf)
    w = g.worst()
    peak = float(np.max(np.abs(simulate_batch(params, cmd, tf + 4.0).tau)))
    triple = robustness_grid(params, cmd, TARGET, tf, frequency_errors=(0.0,),
                             tip_mass_errors=(0.0,))
    return {"grid_tip_mm": 1000 * w["grid_tip_m"],
            "grid_error_deg": math.degrees(w["grid_error_rad"]),
            "coulomb_triple_error_deg": np.degrees(triple.final_error_rad).ravel().tolist(),
            "coulomb_triple_tip_mm": (1000 * triple.residual_tip_max_m).ravel().tolist(),
            "peak_torque_ratio": peak / paper_peak, "theta_c": cmd.tolist()}


def run_case(params, tf: float, ratio: float, paper_peak: float, starts,
             milp_starts: list, headline: bool, milp_time: float) -> dict:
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
    for k in milp_starts:
        # each start on its own: a MILP stopped by its time limit reports HiGHS's dual
        # bound, still a valid lower bound
        if k >= n:
            continue
        r = stop_milp(params, tf, TARGET, bound, start=k, time_limit=milp_time, **PAIR)
        row.setdefault("stop_milp_pair", []).append(
            {"start": k, "bound": r.bound, "status": r.status, "stops_s": r.stop_times_s,
             "played": (play(params, r.theta_c, tf, paper_peak)
                        if np.all(np.isfinite(r.theta_c)) else None)})
    if headline and math.isfinite(best["joint_27"].bound):
        # the joint optimum played on the stick-slip plant's whole grid
        row["played"] = play(params, best["joint_27"].theta_c, tf, paper_peak)
    row["wall_s"] = time.perf_counter() - t0
    print(f"  tf {tf:g} s, {ratio:g}x: " + ", ".join(
        f"{k} {row[k]:.3f}" for k in row if isinstance(row[k], float)
        and k not in ("tf_s", "torque_ratio", "wall_s", "torque_bound_nm"))
        + f" ({row['wall_s']:.0f} s)", file=sys.stderr)
    return row


def model_gap(params) -> dict:
    """The paper design on the stick-slip plant vs the linear design model at tf: the largest
    differences in hub angle (deg) and tip (mm) over cd -30/0/+30 % x frequency -20/0/+20 %."""
    from flexlink_ros.optimization.certificate import linear_design_params

    d = optimize(params, SlewProblem(), play=False)
    C, F = (a.ravel() for a in np.meshgrid([0.7, 1.0, 1.3], [0.8, 1.0, 1.2], indexing="ij"))
    values = {"actuator.coulomb": params.actuator.coulomb * C,
              "link.stiffness_scale": params.link.stiffness_scale * F ** 2}
    a = simulate_batch(params, d.theta_c, d.tf, values=values)
    b = simulate_batch(linear_design_params(params), d.theta_c, d.tf, values=values)
    return {"hub_deg": float(np.degrees(np.max(np.abs(a.theta[:, -1] - b.theta[:, -1])))),
            "tip_mm": float(1000 * np.max(np.abs(a.tip[:, -1] - b.tip[:, -1])))}


def markdown(rows: list[dict]) -> str:
    """The headline case's bounds, then the sweep over move time and torque."""
    out = ["| bound (2 s, 1.3x the paper design's torque) | plants | start ticks searched | t* "
           "| best start |", "|---|---|---|---:|---:|"]
    head = next((r for r in rows if (r["tf_s"], r["torque_ratio"]) == (2.0, 1.3)), None)
    labels = (("hub_error_pair", "hub error at tf", "Coulomb pair"),
              ("hub_error_27", "hub error at tf", "27"),
              ("amplitude_27", "clamped amplitude at tf", "27"),
              ("joint_27", "both at tf", "27"),
              ("residual_any_27", "residual, any hub motion after tf", "27"))
    if head:
        for key, label, plants in labels:
            if key not in head:
                continue
            searched = head.get(key + "_starts", "")
            out.append(f"| {label} | {plants} | {searched} | {head[key]:.3f} | "
                       f"{head[key + '_start']} |")
        for m in head.get("stop_milp_pair", []):
            out.append(f"| final error after one stop <= 0.5 s after tf (MILP) | Coulomb pair "
                       f"| {m['start']} | {m['bound']:.3f} | {m['start']} |")
        out.append("")
        out.append("| command played on the stick-slip plant | worst residual tip mm, 153 plants "
                   "| worst final error deg, 153 | final error deg, cd -30/0/+30 % | residual "
                   "tip mm, same | peak torque / paper's |")
        out.append("|---|---:|---:|---|---|---:|")
        played = [("joint LP (both at tf)", head.get("played"))] + [
            (f"stop MILP, start {m['start']}", m["played"]) for m in head.get("stop_milp_pair", [])]
        for label, pl in played:
            if pl:
                out.append(f"| {label} | {pl['grid_tip_mm']:.2f} | {pl['grid_error_deg']:.3f} | "
                           + ", ".join(f"{e:+.3f}" for e in pl["coulomb_triple_error_deg"])
                           + " | " + ", ".join(f"{e:.2f}" for e in pl["coulomb_triple_tip_mm"])
                           + f" | {pl['peak_torque_ratio']:.2f} |")
        out.append("")
    out.append("| tf s | torque / paper's | t*, hub error at tf, Coulomb pair (every start) "
               "| best start tick |")
    out.append("|---:|---:|---:|---:|")
    for r in rows:
        out.append(f"| {r['tf_s']:g} | {r['torque_ratio']:g} | {r['hub_error_pair']:.3f} | "
                   f"{r['hub_error_pair_start']} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write every number as JSON")
    ap.add_argument("--quick", action="store_true",
                    help="every 10th start tick, the 2 s / 1.3x case only (a check, not a proof)")
    ap.add_argument("--milp-starts", type=int, nargs="*", default=[0, 25], metavar="K",
                    help="start ticks of the stop MILP, 2 s / 1.3x case (default 0 25)")
    ap.add_argument("--milp-time", type=float, default=60.0, metavar="S",
                    help="time limit of each MILP, s (then its dual bound is reported)")
    ap.add_argument("--tf", type=float, nargs="*", default=[2.0, 2.24, 2.5, 3.0],
                    help="move times, s (whole servo periods: 2.24, not 2.25)")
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
            milp = args.milp_starts if head else []
            rows.append(run_case(params, tf, r, paper_peak, starts, milp, head,
                                 args.milp_time))
    wall = time.perf_counter() - start
    gap = model_gap(params)
    print(markdown(rows))
    print(f"\nstick-slip plant vs linear design model, paper design at tf: hub "
          f"{gap['hub_deg']:.4f} deg, tip {gap['tip_mm']:.3f} mm at most")
    print(f"\npaper design's peak torque {paper_peak:.4f} N m; {platform.machine()}, "
          f"{platform.python_version()}, {wall:.0f} s wall")
    if args.json:
        write_json(args.json, {"paper_peak_torque_nm": paper_peak, "rows": rows,
                               "model_gap_paper_design": gap,
                               "wall_s": wall, "machine": platform.machine()})
    return 0


if __name__ == "__main__":
    sys.exit(main())

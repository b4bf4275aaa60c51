"""The 90 deg / 2 s slew refined on the exact stick-slip plant over the whole grid (issue 16).

    .venv/bin/python scripts/tables/robust_plant_search.py [--json FILE] [--iterations N]
        [--quick]

Every 50 Hz command sample over [0, tf) is a variable (the target is held from tf on), and
flexlink_ros.optimization.plant_search.PlantMinimax minimises, over all 153 plants of the
comparison grid (frequency -20..+20 % in 2.5 % steps x Coulomb -30/0/+30 % x tip mass
-20/0/+20 %) on the testbed's stick-slip plant (simulate_batch),

    max(residual tip / tip scale, |final error| / error scale)

over [tf, tf + 4 s], with |tau| <= 1.3x the 2 s paper design's peak on the nominal plant. Rows:

* each target alone (the other scale infinite), from the `--robust-frequency 0.2
  --robust-coulomb 0.3 --robust-tip-mass 0.2` design;
* both targets, from that design;
* two continuations that trace what the local search trades: from the residual-only answer,
  the final-error scale tightened 0.8 -> 0.1 deg; from the final-error-only answer, the tip
  scale tightened 15 -> 1.5 mm (each stage starts from the previous one's answer).

Every answer is then played on the grid by robustness_grid (the comparison table's own
measurement) and on a finer off-grid set (Coulomb -30..+30 % in 10 % steps x tip mass
-20..+20 % in 10 % steps x frequency -20..+20 % in 1.25 % steps, 1155 plants), which shows
whether a figure met on the 153 grid points holds between them. Prints the markdown table of
docs/optimization.md ("Refined on the plant itself").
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

from flexlink_ros.jsonsafe import write_json  # noqa: E402
from flexlink_ros.optimization import SlewProblem, optimize  # noqa: E402
from flexlink_ros.optimization.insensitivity import (GRID_COULOMB, GRID_FREQUENCY,  # noqa: E402
                                                     GRID_TIP_MASS, robustness_grid)
from flexlink_ros.optimization.plant_search import PlantMinimax, grid_plants  # noqa: E402
from flexlink_ros.optimization.results import plant_params  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402
from flexlink_ros.simulation.batch import simulate_batch  # noqa: E402

TARGET = math.pi / 2
TF = 2.0
TIP = 1.5e-3
ERR = math.radians(0.1)
FULL = {"robust_frequency": 0.2, "robust_coulomb": 0.3, "robust_tip_mass": 0.2}
FINE = {"frequency_errors": np.round(np.arange(-0.2, 0.2 + 1e-9, 0.0125), 10),
        "coulomb_errors": np.round(np.arange(-0.3, 0.3 + 1e-9, 0.1), 10),
        "tip_mass_errors": np.round(np.arange(-0.2, 0.2 + 1e-9, 0.1), 10)}


def judge(params, theta_c, paper_peak: float, tf: float = TF) -> dict:
    """The command on the 153-plant grid and on the finer off-grid set (stick-slip plant)."""
    g = robustness_grid(params, theta_c, TARGET, tf).worst()
    f = robustness_grid(params, theta_c, TARGET, tf, **FINE).worst()
    peak = float(np.max(np.abs(simulate_batch(plant_params(params), theta_c, tf + 4.0).tau)))
    return {"grid_tip_mm": 1000 * g["grid_tip_m"],
            "grid_error_deg": math.degrees(g["grid_error_rad"]),
            "line_tip_mm": 1000 * g["frequency_line_tip_m"],
            "line_error_deg": math.degrees(g["frequency_line_error_rad"]),
            "fine_tip_mm": 1000 * f["grid_tip_m"],
            "fine_error_deg": math.degrees(f["grid_error_rad"]),
            "torque_ratio": peak / paper_peak}


def stop_deflection(params) -> dict:
    """The link deflection a hub stopping under friction alone freezes in, over the grid.

    Within 0.1 deg of the target the servo's Kp e is at most 0.0022 N m against cd = 0.014 ..
    0.026 N m, so a sliding hub comes to rest under a net torque of about -cd. Followed
    quasi-statically (q'' ~ 0, so theta'' = -cd / J), eq. 3's link row bends the link by
    q_s = Mtq cd / (J Kqq): tip phi(L) q_s, the ring amplitude the stop freezes in unless the
    link's own swing cancels it at that instant. Returns its range (mm) over the 153 plants.
    """
    from flexlink_ros.model.flexible import FlexibleLinkModel

    values = []
    for c in GRID_COULOMB:
        for mt in GRID_TIP_MASS:
            for fe in GRID_FREQUENCY:
                m = FlexibleLinkModel.from_params(params.replace({
                    "actuator.coulomb": params.actuator.coulomb * (1 + c),
                    "link.tip_mass": params.link.tip_mass * (1 + mt),
                    "link.stiffness_scale": params.link.stiffness_scale * (1 + fe) ** 2}))
                values.append(1000 * m.integrals.phi_L * m.Mtq * m.cd / (m.J * m.Kqq))
    nominal = FlexibleLinkModel.from_params(params)
    return {"min_mm": min(values), "max_mm": max(values),
            "nominal_mm": 1000 * nominal.integrals.phi_L * nominal.Mtq * nominal.cd
            / (nominal.J * nominal.Kqq)}


def final_error_over_band(params, theta_c, tf: float = TF) -> list[list[float]]:
    """[min, max] over the frequency line of final error / stiction band cd / Kp, for Coulomb
    -30, 0, +30 % (nominal tip mass): where in its band each hub came to rest."""
    g = robustness_grid(params, theta_c, TARGET, tf, tip_mass_errors=(0.0,))
    out = []
    for i, c in enumerate(GRID_COULOMB):
        band = params.actuator.coulomb * (1 + c) / params.servo.kp
        r = g.final_error_rad[i, 0] / band
        out.append([float(r.min()), float(r.max())])
    return out


def hub_motion(params, theta_c, tf: float = TF) -> dict:
    """On the nominal link, cd -30/0/+30 %: the hub rate at tf (deg/s), the last tick at which
    the hub moves (s) and the number of hub reversals before tf (the mechanisms the forward-
    sliding certificate leaves out)."""
    res = simulate_batch(params, theta_c, tf + 4.0, values={
        "actuator.coulomb": params.actuator.coulomb * (1 + np.array(GRID_COULOMB))})
    n = int(round(tf * params.servo.rate))
    out = {"rate_at_tf_deg_s": np.degrees(res.theta_dot[:, n]).tolist(), "last_moving_s": [],
           "reversals_before_tf": []}
    for w in res.theta_dot:
        moving = np.flatnonzero(np.abs(w) > 1e-9)
        out["last_moving_s"].append(float(res.t[moving[-1]]) if moving.size else 0.0)
        sg = np.sign(w[:n][np.abs(w[:n]) > 1e-9])
        out["reversals_before_tf"].append(int(np.sum(sg[1:] != sg[:-1])))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write every number and command as JSON")
    ap.add_argument("--iterations", type=int, default=40,
                    help="trust-region steps per search (default 40; 20 per continuation "
                         "stage)")
    ap.add_argument("--tf", type=float, default=TF,
                    help="move time, s (default 2; the torque bound stays 1.3x the 2 s paper "
                         "design's peak)")
    ap.add_argument("--only-both", action="store_true",
                    help="only the robust design and the 'both' search (no single targets, "
                         "no continuations)")
    ap.add_argument("--quick", action="store_true",
                    help="3 steps per search and 2 continuation stages (a check of the script)")
    args = ap.parse_args(argv)
    params = testbed_params()
    plant = plant_params(params)
    t0 = time.perf_counter()
    optimize(params, SlewProblem(), play=False)
    paper_s = time.perf_counter() - t0    # the baseline of the time ratios, same run
    paper_peak = optimize(params, SlewProblem()).playback.peak_torque_nm
    bound = 1.3 * paper_peak
    plants, nominal = grid_plants(plant, GRID_FREQUENCY, GRID_COULOMB, GRID_TIP_MASS)
    iters = 3 if args.quick else args.iterations
    stage_iters = 3 if args.quick else max(1, args.iterations // 2)
    t_start = time.perf_counter()
    tf = args.tf
    design = optimize(params, SlewProblem(tf=tf, **FULL), play=False)
    rows = [{"label": "robust design (start)", "search": "none", "start": "",
             "theta_c": design.theta_c, "score_history": [], "iterations": 0,
             "wall_s": 0.0}]

    def search(label, start_label, theta_c0, tip_scale, error_scale, n_iter):
        mm = PlantMinimax(plant, plants, nominal, tf, TARGET, bound, tip_scale=tip_scale,
                          error_scale=error_scale)
        t0 = time.perf_counter()
        r = mm.solve(theta_c0, iterations=n_iter)
        row = {"label": label, "start": start_label,
               "tip_scale_mm": 1000 * tip_scale, "error_scale_deg": math.degrees(error_scale),
               "theta_c": r.theta_c, "score_history": r.score_history,
               "iterations": r.iterations, "message": r.message,
               "wall_s": time.perf_counter() - t0}
        row["time_over_paper_design"] = row["wall_s"] / paper_s
        rows.append(row)
        print(f"  {label}: {r.score_history[0]:.3f} -> {r.score:.3f} ({r.iterations} steps, "
              f"{row['wall_s']:.0f} s, {row['time_over_paper_design']:.0f}x the paper design)",
              file=sys.stderr, flush=True)
        return r.theta_c

    if args.only_both:
        search("both", "robust design", design.theta_c, TIP, ERR, iters)
    else:
        tip_only = search("residual only", "robust design", design.theta_c, TIP, math.inf,
                          iters)
        err_only = search("final error only", "robust design", design.theta_c, math.inf, ERR,
                          iters)
        search("both", "robust design", design.theta_c, TIP, ERR, iters)
        x = tip_only
        for e in ((0.8, 0.1) if args.quick else (0.8, 0.5, 0.3, 0.2, 0.15, 0.1)):
            x = search(f"both, error scale {e:g} deg", "previous (from residual only)", x, TIP,
                       math.radians(e), stage_iters)
        x = err_only
        for t in ((15.0, 1.5) if args.quick else (15.0, 10.0, 6.0, 4.0, 3.0, 2.0, 1.5)):
            x = search(f"both, tip scale {t:g} mm", "previous (from final error only)", x,
                       t * 1e-3, ERR, stage_iters)
    for row in rows:
        row.update(judge(params, row["theta_c"], paper_peak, tf))
        row["final_error_over_band"] = final_error_over_band(params, row["theta_c"], tf)
        row["hub_motion"] = hub_motion(params, row["theta_c"], tf)
    wall = time.perf_counter() - t_start
    deflection = stop_deflection(params)

    print("| search | start | steps | worst residual tip mm, 153 plants | worst final error "
          "deg, 153 | off-grid, 1155 plants: tip mm / error deg | peak torque / paper's |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['label']} | {r['start']} | {r['iterations']} | {r['grid_tip_mm']:.2f} | "
              f"{r['grid_error_deg']:.3f} | {r['fine_tip_mm']:.2f} / {r['fine_error_deg']:.3f} "
              f"| {r['torque_ratio']:.3f} |")
    print("\nfinal error / stiction band, [min, max] over the frequency line, cd -30/0/+30 %:")
    for r in rows:
        print(f"  {r['label']}: " + ", ".join(f"[{a:+.2f}, {b:+.2f}]"
                                              for a, b in r["final_error_over_band"]))
    print("\nhub on the nominal link, cd -30/0/+30 %: rate at tf deg/s; last moving s; "
          "reversals before tf:")
    for r in rows:
        m = r["hub_motion"]
        print(f"  {r['label']}: " + ", ".join(f"{v:+.2f}" for v in m["rate_at_tf_deg_s"])
              + "; " + ", ".join(f"{v:.2f}" for v in m["last_moving_s"]) + "; "
              + ", ".join(str(v) for v in m["reversals_before_tf"]))
    print(f"\nlink deflection frozen in by a stop under friction alone, phi(L) Mtq cd / (J Kqq): "
          f"{deflection['min_mm']:.2f} .. {deflection['max_mm']:.2f} mm over the 153 plants "
          f"(nominal {deflection['nominal_mm']:.2f} mm)")
    print(f"\nsearch time / the 2 s paper design's ({paper_s:.3f} s in this run): "
          + ", ".join(f"{r['time_over_paper_design']:.0f}" for r in rows[1:]))
    print(f"\nmove time {tf:g} s; paper design's (2 s) peak torque {paper_peak:.4f} N m; "
          f"{platform.machine()}, "
          f"{platform.python_version()}, {wall:.0f} s wall")
    if args.json:
        write_json(args.json, {"paper_peak_torque_nm": paper_peak, "rows": rows,
                               "paper_design_s": paper_s, "stop_deflection_mm": deflection,
                               "wall_s": wall,
                               "machine": platform.machine()})
    return 0


if __name__ == "__main__":
    sys.exit(main())

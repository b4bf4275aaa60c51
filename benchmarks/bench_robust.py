"""Robust optimized slews (issue 16) on the stick-slip plant: prints one JSON document.

    python benchmarks/bench_robust.py [--smoke] [--repeats 3]

Designs 90 deg in 2 s on config/testbed.yaml three ways: the paper's high-fidelity design
(the baseline, also timed), ``--robust-frequency 0.2`` and ``--robust-frequency 0.2
--robust-coulomb 0.3 --robust-tip-mass 0.2``, and plays each on the grid of plants of
docs/optimization.md (flexible frequency -20..+20 % in 2.5 % steps x Coulomb -30, 0, +30 % x tip
mass -20, 0, +20 %; flexlink_ros.simulation.simulate_batch, the exact stick-slip plant).

Targets: residual tip <= 1 mm over the frequency band (nominal friction and tip mass) with
--robust-frequency 0.2; <= 1.5 mm over the whole grid with the friction and tip-mass options;
|final error| <= 0.1 deg on the grid the design covers (ZVD's shown for comparison); peak
torque on the nominal plant <= 1.3 x the paper design's; design time <= 2 s on a quiet 2-core
machine. The machine is rarely quiet, so the design time is also reported as a ratio to the
paper's design timed in the same run; the time target is judged as ratio x (the paper design's
time on a quiet machine, ``--quiet-baseline-s``: 0.044 s, the upper end of the 34-44 ms that
benchmarks/bench_optimize.py measured for it on this 2-core machine when it was quiet).
--smoke: a 5-point frequency grid, one repeat, the frequency design only (a few seconds).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from flexlink_ros.jsonsafe import plain  # noqa: E402
from flexlink_ros.optimization import SlewProblem, optimize  # noqa: E402
from flexlink_ros.optimization.baselines import baseline  # noqa: E402
from flexlink_ros.optimization.results import playback  # noqa: E402
from flexlink_ros.optimization.insensitivity import (GRID_COULOMB, GRID_FREQUENCY,  # noqa: E402
                                                     GRID_TIP_MASS, robustness_grid)
from flexlink_ros.params import testbed_params  # noqa: E402

FREQUENCY_ONLY = {"robust_frequency": 0.2}
FULL = {"robust_frequency": 0.2, "robust_coulomb": 0.3, "robust_tip_mass": 0.2}


def timed(params, problem, repeats):
    """The design (without playback) timed ``repeats`` times, then played once."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = optimize(params, problem, play=False)
        times.append(time.perf_counter() - start)
    result.playback, result.playback_series = playback(params, result.theta_c, result.target,
                                                       result.tf)
    return result, statistics.median(times), times


def figures(result, grid):
    w = grid.worst()
    return {"residual_tip_mm_frequency_line": 1000 * w["frequency_line_tip_m"],
            "final_error_deg_frequency_line": math.degrees(w["frequency_line_error_rad"]),
            "residual_tip_mm_grid": 1000 * w["grid_tip_m"],
            "final_error_deg_grid": math.degrees(w["grid_error_rad"]),
            "nominal_plant_peak_torque_nm": result.playback.peak_torque_nm,
            "nominal_plant_residual_tip_mm": 1000 * result.playback.residual_tip_max_m,
            "nominal_plant_final_error_deg": math.degrees(result.playback.final_error_rad),
            "frequency_line_tip_mm": (1000 * grid.frequency_line_tip_m).tolist()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="a few seconds: coarse grid, 1 repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quiet-baseline-s", type=float, default=0.044,
                    help="the paper design's time on a quiet 2-core machine, s")
    args = ap.parse_args(argv)
    repeats = 1 if args.smoke else max(1, args.repeats)
    freq = np.linspace(-0.2, 0.2, 5) if args.smoke else GRID_FREQUENCY
    coul, mass = ((0.0,), (0.0,)) if args.smoke else (GRID_COULOMB, GRID_TIP_MASS)
    params = testbed_params()
    start = time.perf_counter()
    optimize(params, SlewProblem(), play=False)  # warm-up (imports, caches)
    nominal, t_nominal, _ = timed(params, SlewProblem(), repeats)
    g_nominal = robustness_grid(params, nominal.theta_c, nominal.target, nominal.tf, freq,
                                coul, mass)
    zvd = baseline(params, "zvd")
    g_zvd = robustness_grid(params, zvd.theta_c, zvd.target, zvd.tf, freq, coul, mass)
    cases = {"frequency": FREQUENCY_ONLY} if args.smoke else {"frequency": FREQUENCY_ONLY,
                                                              "frequency_coulomb_tip_mass": FULL}
    out_cases = {}
    for name, kw in cases.items():
        res, t, times = timed(params, SlewProblem(**kw), repeats)
        g = robustness_grid(params, res.theta_c, res.target, res.tf, freq, coul, mass)
        f = figures(res, g)
        f.update({"design_time_s_median": t, "design_times_s": times,
                  "design_time_ratio_to_nominal": t / t_nominal,
                  "design_time_s_quiet_estimate": t / t_nominal * args.quiet_baseline_s,
                  "torque_ratio_to_nominal": f["nominal_plant_peak_torque_nm"]
                  / nominal.playback.peak_torque_nm,
                  "success": res.success,
                  "robust_stage_iterations": res.stages[-1].iterations,
                  "problem": kw})
        out_cases[name] = f
    fq = out_cases["frequency"]
    targets = {"frequency_line_tip_mm": 1.0, "grid_tip_mm": 1.5, "final_error_deg": 0.1,
               "torque_ratio": 1.3, "design_time_quiet_s": 2.0}
    met = {"frequency_line_tip": fq["residual_tip_mm_frequency_line"] <= 1.0,
           "frequency_line_final_error": fq["final_error_deg_frequency_line"] <= 0.1,
           "frequency_torque_ratio": fq["torque_ratio_to_nominal"] <= 1.3,
           "frequency_design_time_quiet": fq["design_time_s_quiet_estimate"] <= 2.0}
    full = out_cases.get("frequency_coulomb_tip_mass")
    if full is not None:
        met.update({"grid_tip": full["residual_tip_mm_grid"] <= 1.5,
                    "grid_final_error": full["final_error_deg_grid"] <= 0.1,
                    "grid_torque_ratio": full["torque_ratio_to_nominal"] <= 1.3,
                    "grid_design_time_quiet": full["design_time_s_quiet_estimate"] <= 2.0})
    report = {
        "benchmark": "bench_robust", "smoke": args.smoke,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "load_average": os.getloadavg()},
        "grid": {"frequency": freq, "coulomb": coul, "tip_mass": mass},
        "baseline": {"design_time_s_median": t_nominal, **figures(nominal, g_nominal)},
        "zvd": figures(zvd, g_zvd),
        "robust": out_cases, "targets": targets, "met": met,
        "wall_s": time.perf_counter() - start,
    }
    print(json.dumps(plain(report), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

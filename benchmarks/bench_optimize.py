"""Speed of the optimized designs (issue 4): prints one JSON document.

    python benchmarks/bench_optimize.py [--repeats 5] [--skip-plain] [--smoke]

--smoke: one run of each exact-gradient design, no comparison rows (checks that it runs).

Targets: the high-fidelity two-stage design (20 intervals, tf 2 s) in at most 1 s wall on this
machine, the second-order design in milliseconds; both against plain SLSQP with
finite-difference gradients on the same problem, in the same run. Times are wall-clock medians
of ``--repeats`` runs (design only, no playback), after one warm-up run.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from flexlink_ros.optimization import (HighFidelityDesignModel, SlewProblem,  # noqa: E402
                                       optimize)
from flexlink_ros.blas import single_blas_thread  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402


def run(params, model, repeats, **kw):
    optimize(params, SlewProblem(), model, play=False, **kw)  # warm-up (imports, caches)
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = optimize(params, SlewProblem(), model, play=False, **kw)
        times.append(time.perf_counter() - start)
    return summary(result, times)


def summary(result, times):
    return {
        "wall_s_median": statistics.median(times), "wall_s_min": min(times),
        "wall_s_max": max(times), "runs": len(times), "success": result.success,
        "iterations": result.iterations,
        "stage_iterations": [s.iterations for s in result.stages],
        "model_runs_plain": sum(s.evaluations for s in result.stages),
        "model_runs_with_sensitivities": sum(s.gradient_evaluations for s in result.stages),
        "cost": result.cost,
        "max_constraint_residual": max(abs(v) for v in result.constraint_residuals.values()),
        "u": result.u,
    }


def model_run_times(params, repeats=20):
    dm = HighFidelityDesignModel(params, SlewProblem())
    u = SlewProblem().ramp()
    out = {}
    with single_blas_thread():
        for sens in (False, True):
            dm.simulate(u, sens)
            t = []
            for _ in range(repeats):
                start = time.perf_counter()
                dm.simulate(u, sens)
                t.append(time.perf_counter() - start)
            out["with_sensitivities_ms" if sens else "plain_ms"] = 1000 * statistics.median(t)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--smoke", action="store_true", help="a few seconds: exact gradients only")
    ap.add_argument("--skip-plain", action="store_true",
                    help="skip plain SLSQP + finite differences without preconditioning (slow)")
    args = ap.parse_args()
    params = testbed_params()
    report = {"benchmark": "bench_optimize", "python": platform.python_version(),
              "cpus": os.cpu_count(), "load_average": os.getloadavg(),
              "problem": {"target_deg": 90.0, "tf_s": 2.0, "intervals": 20}}
    report["smoke"] = args.smoke
    report["design_model_run"] = model_run_times(params, repeats=3 if args.smoke else 20)
    rows = {}
    for model in ("high_fidelity", "second_order"):
        reps = args.repeats if model == "high_fidelity" else 4 * args.repeats
        if args.smoke:
            rows[model] = {"exact_gradients": run(params, model, 1)}
            rows[model]["exact_gradients"].pop("u")
            continue
        rows[model] = {"exact_gradients": run(params, model, reps)}
        rows[model]["exact_gradients_unpreconditioned"] = run(
            params, model, max(1, args.repeats // 2), precondition=False)
        rows[model]["finite_differences_preconditioned"] = run(
            params, model, max(1, args.repeats // 2), gradient="finite_difference")
        if not args.skip_plain or model == "second_order":
            rows[model]["plain_slsqp_finite_differences"] = run(
                params, model, 1 if model == "high_fidelity" else reps,
                gradient="finite_difference", precondition=False)
        exact = rows[model]["exact_gradients"]
        for key, row in rows[model].items():
            row["speedup_of_exact"] = row["wall_s_median"] / exact["wall_s_median"]
            row["max_abs_u_difference_from_exact"] = float(np.max(np.abs(
                np.asarray(row["u"]) - np.asarray(exact["u"]))))
        for row in rows[model].values():
            row.pop("u")
    report["designs"] = rows
    hf = rows["high_fidelity"]["exact_gradients"]["wall_s_median"]
    so = rows["second_order"]["exact_gradients"]["wall_s_median"]
    report["high_fidelity_s"], report["second_order_ms"] = hf, 1000 * so
    report["targets"] = {"high_fidelity_s_max": 1.0, "second_order_s_max": 0.05}
    report["met"] = {"high_fidelity_s": hf <= 1.0, "second_order_s": so < 0.05}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

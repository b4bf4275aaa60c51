"""Benchmark of identification: prints one JSON object.

Target (issue 6): a high-fidelity fit of 6 free parameters on three 6 s recordings in at most
10 s. The recordings are made with the calibrated testbed (sensor noise 2e-4 rad / 2e-4 m);
the fit starts 20-30 % away from the truth. Also timed: the same fit with one simulate() call
per run instead of the batch simulator, the second-order fit of the 90 deg step, and the
identify -> design -> play iteration.

    PYTHONPATH=. python benchmarks/bench_identify.py [--repeat N] [--no-extras]
        [--calibration SEEDS [--replicates R]]

--calibration repeats the 6-parameter fit (from the truth) on SEEDS independent noise
realisations and reports the RMS of (estimate - truth) / stderr per parameter for the
Jacobian standard errors and for the bootstrap ones (R replicates each): 1 means calibrated.
It takes about SEEDS * (R + 1) fits.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from flexlink_ros.identification import DEFAULT_FREE, bootstrap, fit_grey_box, fit_second_order  # noqa: E402
from flexlink_ros.identification.iteration import SimulatedTestbed, iterate  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402
from flexlink_ros.recording import Recording  # noqa: E402
from flexlink_ros.simulation import min_jerk, simulate, step  # noqa: E402

TARGET_S = 10.0
START = {"actuator.inertia": 0.065, "actuator.viscous": 0.0035, "actuator.coulomb": 0.026,
         "link.tip_mass": 0.04, "link.stiffness_scale": 1.2, "link.structural_damping": 0.015}


def recordings(p, seed0=7):
    truth = p.replace({"sensor.noise_theta": 2e-4, "sensor.noise_tip": 2e-4})
    cmds = [step(math.pi / 2, 6.0), min_jerk(0.6, 2.0, 6.0), min_jerk(-0.4, 1.5, 6.0)]
    return [Recording.from_sim(simulate(truth.replace({"sensor.seed": seed0 + i}), c), f"rec{i}")
            for i, c in enumerate(cmds)]


def calibration(p, seeds: int, replicates: int) -> dict:
    z_jac, z_boot = [], []
    t0 = time.perf_counter()
    for seed in range(seeds):
        fit = fit_grey_box(p, recordings(p, 1000 + 10 * seed), DEFAULT_FREE)
        b = bootstrap(fit, n=replicates, seed=5000 + 100 * seed)
        err = np.array([fit.values[n] - p.get(n) for n in fit.names])
        z_jac.append(err / np.array([fit.stderr[n] for n in fit.names]))
        z_boot.append(err / np.array([b.stderr[n] for n in fit.names]))
    rms = lambda z: dict(zip(DEFAULT_FREE, np.sqrt(np.mean(np.square(z), axis=0)).tolist()))  # noqa: E731
    return {"seeds": seeds, "replicates": replicates, "wall_s": time.perf_counter() - t0,
            "rms_z_jacobian_stderr": rms(z_jac), "rms_z_bootstrap_stderr": rms(z_boot)}


def timed_fit(p, recs, **kw):
    start = p.replace(START)
    c0, t0 = time.process_time(), time.perf_counter()
    fit = fit_grey_box(start, recs, DEFAULT_FREE, **kw)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    err = {n: fit.values[n] / p.get(n) - 1.0 for n in fit.names}
    z = {n: (fit.values[n] - p.get(n)) / fit.stderr[n] for n in fit.names}
    return {"wall_s": wall, "cpu_s": cpu, "nfev": fit.nfev, "njev": fit.njev,
            "simulations": fit.n_simulations, "stages": fit.stages,
            "max_relative_error": max(abs(v) for v in err.values()),
            "relative_error": err, "error_in_stderr": z, "success": fit.success}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-extras", action="store_true")
    ap.add_argument("--calibration", type=int, default=0, metavar="SEEDS")
    ap.add_argument("--replicates", type=int, default=10)
    ap.add_argument("--smoke", action="store_true",
                    help="one 2-parameter fit on 2 s recordings, no extras (checks that it runs)")
    args = ap.parse_args()
    if args.smoke:
        return smoke()
    p = testbed_params()
    recs = recordings(p)
    runs = [timed_fit(p, recs) for _ in range(args.repeat)]
    best = min(runs, key=lambda r: r["wall_s"])
    out = {
        "benchmark": "identification",
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "load_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None},
        "high_fidelity_6_params_3x6s": {
            "target_s": TARGET_S, "wall_s_best": best["wall_s"],
            "wall_s_all": [r["wall_s"] for r in runs], "cpu_s_best": min(r["cpu_s"] for r in runs),
            "meets_target": best["wall_s"] <= TARGET_S, **{k: v for k, v in best.items()
                                                           if k not in ("wall_s", "cpu_s")}},
    }
    if not args.no_extras:
        out["high_fidelity_loop_simulator"] = timed_fit(p, recs, sim_mode="loop")
        step_rec = Recording.from_sim(simulate(p, step(math.pi / 2, 6.0)), "step")
        t0 = time.perf_counter()
        so = fit_second_order([step_rec], (0.0, 6.0))
        out["second_order_90deg_step"] = {"wall_s": time.perf_counter() - t0, "wn": so.wn,
                                          "zeta": so.zeta, "wn_target": 4.147,
                                          "zeta_target": 0.145}
        truth = p.replace({"sensor.noise_theta": 2e-4, "sensor.noise_tip": 2e-4, "sensor.seed": 11})
        start = p.replace({"actuator.inertia": 0.04, "link.tip_mass": 0.065,
                           "actuator.coulomb": 0.03, "link.stiffness_scale": 0.9,
                           "actuator.viscous": 0.008, "link.structural_damping": 0.02})
        t0 = time.perf_counter()
        it = iterate(start, SimulatedTestbed(truth), truth=truth, rounds=4)
        out["iteration"] = {
            "wall_s": time.perf_counter() - t0, "rounds": len(it.rounds) - 1,
            "stopped_because": it.stopped_because,
            "residual_tip_mm_by_round": [r.vibration("true") * 1000 for r in it.rounds],
            "max_model_error_by_round": [max(abs(r.values[n] / truth.get(n) - 1) for n in r.values)
                                         for r in it.rounds]}
    if args.calibration:
        out["stderr_calibration"] = calibration(p, args.calibration, args.replicates)
    out["targets"] = {"high_fidelity_6_params_3x6s_wall_s_max": TARGET_S}
    out["met"] = {"high_fidelity_6_params_3x6s": out["high_fidelity_6_params_3x6s"]["meets_target"]}
    print(json.dumps(out, indent=2))
    return 0


def smoke() -> int:
    """A few seconds: the same path on a small problem; the target is not judged."""
    p = testbed_params()
    truth = p.replace({"sensor.noise_theta": 2e-4, "sensor.seed": 3})
    rec = Recording.from_sim(simulate(truth, step(math.pi / 2, 2.0)), "step")
    start = p.replace({"actuator.inertia": 0.045, "actuator.coulomb": 0.025})
    t0 = time.perf_counter()
    fit = fit_grey_box(start, [rec], free=["actuator.inertia", "actuator.coulomb"])
    print(json.dumps({"benchmark": "identification", "smoke": True,
                      "machine": {"cpus": os.cpu_count(), "load_1min": os.getloadavg()[0]},
                      "smoke_fit_2_params_1x2s_wall_s": time.perf_counter() - t0,
                      "success": bool(fit.success), "targets": {}, "met": {}}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

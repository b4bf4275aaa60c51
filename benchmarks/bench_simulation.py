"""Speed of the offline simulator: the compiled kernel against the reference, in one run. JSON.

Measured side by side in the same process (the baseline is the reference Python code the
kernel is tested against, `simulate_reference` / `simulate_batch_reference`):

* one 2 s 90 deg min-jerk slew (exact stick-slip, 2 RK4 steps per servo period) through
  `simulate()` (kernel) and `simulate_reference()`: speed-up target >= 30x;
* 1000 parameter sets of the same slew through `simulate_batch()` and
  `simulate_batch_reference()`: speed-up target >= 10x (and, for the record, the batch
  kernel stepping members one after the other instead of in pairs);
* the slew with each effect that runs on the extended hybrid integrator or changes the
  friction law (backlash, second mode, Stribeck) and with a differenced-encoder rate:
  kernel against reference;
* agreement of kernel and reference (max |theta difference|, rad): target <= 1e-12;
* the first simulate() and simulate_batch() call in a fresh process: with an empty numba
  cache (they compile) and with the cache that run wrote (they load it).

Times are the best of several repeats of CPU time (process_time) and of wall time; the
speed-ups use CPU time, which other processes on a shared machine do not inflate.
Run: make bench, or .venv/bin/python benchmarks/bench_simulation.py [--smoke]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import kernel, min_jerk
from flexlink_ros.simulation.batch import simulate_batch, simulate_batch_reference
from flexlink_ros.simulation.closed_loop import simulate, simulate_reference

FIRST_CALL_PROBE = """
import math, time
t = time.perf_counter()
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import min_jerk, simulate
from flexlink_ros.simulation.batch import simulate_batch
p, cmd = testbed_params(), min_jerk(math.pi / 2, 2.0, 2.0)
t0 = time.perf_counter()
simulate(p, cmd)
t1 = time.perf_counter()
simulate_batch(p, cmd, values={"actuator.coulomb": [0.01, 0.02]})
t2 = time.perf_counter()
c = time.process_time()
print(t0 - t, t1 - t0, t2 - t1, c)
"""


EFFECT_CASES = {
    "backlash 0.1 deg": {"effects.backlash": {"width": math.radians(0.1)}},
    "second mode 60 rad/s": {"effects.second_mode": {"frequency": 60.0, "coupling": 0.3}},
    "stribeck": {"effects.stribeck": {"static": 0.035, "velocity": 0.05}},
    "sensor.velocity: difference": {"sensor.velocity": "difference",
                                    "sensor.encoder_counts": 4096},
}


def best_of(fn, repeat: int) -> dict:
    """Best CPU and wall time of ``repeat`` calls, s."""
    cpu = wall = math.inf
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
    return {"cpu_s": cpu, "wall_s": wall}


def first_calls(cache_dir: str) -> dict:
    """First simulate() and first simulate_batch() call in a fresh interpreter, numba's cache
    in ``cache_dir`` (empty: they compile; filled: they load it), wall s."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", FIRST_CALL_PROBE], env=env,
                         capture_output=True, text=True, check=True)
    imports, single, batch, cpu = map(float, out.stdout.strip().splitlines()[-1].split())
    return {"imports_wall_s": imports, "first_simulate_wall_s": single,
            "first_simulate_batch_wall_s": batch, "process_cpu_s": cpu}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--smoke", action="store_true",
                    help="a few seconds: 50 members, fewer repeats, no compile-time probe")
    args = ap.parse_args()
    p = testbed_params()
    move = min_jerk(math.pi / 2, 2.0, 2.0)
    first = best_of(lambda: simulate(p, move), 1)  # includes this process's kernel load
    kernel_ok = kernel.covers(p)
    reps = 5 if args.smoke else 30
    single = best_of(lambda: simulate(p, move), reps)
    single_ref = best_of(lambda: simulate_reference(p, move), max(3, reps // 3))
    # a fresh parameter set per call (no coefficient reuse), as a fitting loop does
    fresh = [p.replace({"actuator.coulomb": 0.02 + 1e-6 * i}) for i in range(reps + 1)]
    it = iter(fresh)
    single_fresh = best_of(lambda: simulate(next(it), move), reps)
    a, b = simulate(p, move), simulate_reference(p, move)
    single_err = float(np.max(np.abs(a.theta - b.theta)))

    B = 50 if args.smoke else 1000
    rng = np.random.default_rng(0)
    values = {"actuator.coulomb": rng.uniform(0.0, 0.04, B),
              "actuator.inertia": rng.uniform(0.04, 0.06, B),
              "link.tip_mass": rng.uniform(0.03, 0.07, B)}
    brep = 2 if args.smoke else 3
    batch = best_of(lambda: simulate_batch(p, move, values=values), brep)
    batch_ref = best_of(lambda: simulate_batch_reference(p, move, values=values), brep)
    ba = simulate_batch(p, move, values=values)
    bb = simulate_batch_reference(p, move, values=values)
    batch_err = float(np.max(np.abs(ba.theta - bb.theta)))
    kernel.BATCH_PAIRS = False
    batch_serial = best_of(lambda: simulate_batch(p, move, values=values), brep)
    kernel.BATCH_PAIRS = True

    effects = {}
    for name, upd in EFFECT_CASES.items():
        pe = p.replace(upd)
        ke = best_of(lambda: simulate(pe, move), max(3, reps // 3))
        re = best_of(lambda: simulate_reference(pe, move), 3)
        err = float(np.max(np.abs(simulate(pe, move).theta - simulate_reference(pe, move).theta)))
        effects[name] = {"kernel": ke, "reference": re, "speedup_cpu": re["cpu_s"] / ke["cpu_s"],
                         "kernel_used": kernel.covers(pe), "max_abs_theta_diff_rad": err}

    compile_s = cached_s = None
    if not args.smoke and kernel_ok:
        with tempfile.TemporaryDirectory() as d:
            compile_s = first_calls(d)      # empty cache: numba compiles
            cached_s = first_calls(d)       # the cache just written
    speedup = single_ref["cpu_s"] / single["cpu_s"]
    speedup_fresh = single_ref["cpu_s"] / single_fresh["cpu_s"]
    batch_speedup = batch_ref["cpu_s"] / batch["cpu_s"]
    agreement = max([single_err, batch_err] + [e["max_abs_theta_diff_rad"]
                                               for e in effects.values()])
    targets = {"single_speedup_min": 30.0, "batch_speedup_min": 10.0,
               "agreement_rad_max": 1e-12}
    met = {"single_speedup": speedup >= 30.0, "batch_speedup": batch_speedup >= 10.0,
           "agreement": agreement <= 1e-12, "kernel_used": kernel_ok}
    print(json.dumps({
        "benchmark": "simulation",
        "smoke": args.smoke,
        "machine": f"{platform.machine()} {os.cpu_count()} cores, "
                   f"load average {os.getloadavg()[0]:.1f}",
        "baseline": "simulate_reference / simulate_batch_reference (the Python reference), "
                    "same process",
        "kernel_used": kernel_ok,
        "kernel_effects": sorted(kernel.KERNEL_EFFECTS),
        "substeps_per_servo_period": p.model.substeps,
        "single_2s_min_jerk": {"kernel": single, "kernel_fresh_params": single_fresh,
                               "reference": single_ref, "speedup_cpu": speedup,
                               "speedup_cpu_fresh_params": speedup_fresh,
                               "realtime_factor_wall": 2.0 / single["wall_s"],
                               "stick_slip_events": a.events,
                               "first_call_in_process_wall_s": first["wall_s"],
                               "max_abs_theta_diff_rad": single_err},
        f"batch_{B}x2s": {"members": B, "kernel": batch, "reference": batch_ref,
                          "speedup_cpu": batch_speedup,
                          "kernel_member_by_member": batch_serial,
                          "pairs_over_member_by_member_cpu":
                              batch_serial["cpu_s"] / batch["cpu_s"],
                          "mean_stick_slip_events": float(ba.events.mean()),
                          "max_abs_theta_diff_rad": batch_err},
        "effects_2s_min_jerk": effects,
        "agreement_rad": agreement,
        "kernel_compile": compile_s,
        "kernel_cached_load": cached_s,
        "targets": targets,
        "met": met,
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

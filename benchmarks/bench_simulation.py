"""Speed of the offline simulator (issue: foundation). Prints JSON.

Targets: a 2 s maneuver with exact stick-slip >= 1000x faster than real time on one core;
1000 parameter sets of a 2 s maneuver in <= 0.2 s with the batch API.
Run: make bench, or .venv/bin/python benchmarks/bench_simulation.py
"""
from __future__ import annotations

import json
import math
import platform
import time

import numpy as np

from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import min_jerk, simulate, step
from flexlink_ros.simulation.batch import simulate_batch


def best_of(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    p = testbed_params()
    move = min_jerk(math.pi / 2, 2.0, 2.0)
    single = best_of(lambda: simulate(p, move), 30)
    events = simulate(p, move).events
    step_cmd = step(math.pi / 2, 2.0)
    single_step = best_of(lambda: simulate(p, step_cmd), 30)
    rng = np.random.default_rng(0)
    B = 1000
    values = {"actuator.coulomb": rng.uniform(0.0, 0.04, B),
              "actuator.inertia": rng.uniform(0.04, 0.06, B),
              "link.tip_mass": rng.uniform(0.03, 0.07, B)}
    batch = best_of(lambda: simulate_batch(p, move, values=values), 3)
    batch_events = float(simulate_batch(p, move, values=values).events.mean())
    print(json.dumps({
        "benchmark": "simulation",
        "machine": platform.processor() or platform.machine(),
        "substeps_per_servo_period": p.model.substeps,
        "single_2s_min_jerk_wall_s": single,
        "single_2s_min_jerk_realtime_factor": 2.0 / single,
        "single_2s_min_jerk_stick_slip_events": events,
        "single_2s_step_wall_s": single_step,
        "single_2s_step_realtime_factor": 2.0 / single_step,
        "batch_1000x2s_wall_s": batch,
        "batch_mean_stick_slip_events": batch_events,
        "targets": {"realtime_factor_min": 1000, "batch_1000_wall_s_max": 0.2},
        "pass": bool(2.0 / single >= 1000 and batch <= 0.2),
    }, indent=2))


if __name__ == "__main__":
    main()

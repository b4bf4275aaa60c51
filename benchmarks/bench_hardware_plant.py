"""Speed of the hardware-grade plant (issue 12) against today's plant, measured in the same run.

A 6 s recording (90 deg step, and the 2 s high-fidelity design of bags/designs held to 6 s)
through the 50 Hz PD loop (flexlink_ros.simulation.simulate) with:
  * today's plant, nominal (config/testbed.yaml),
  * today's plant with its own effects on (stiction, saturation, 1 ms delay, tilt, cogging,
    backlash, second mode): the same physics scope as the hardware run,
  * the hardware plant with two modes and every effect on (mesh + backlash, Stribeck,
    current lag, DAC, saturation, 1 ms delay, tilt, cogging, ripple, encoder, noisy
    tachometer, tip noise), with each of its integrators.
"Today's plant" is the Python plant the issue measured against (`simulate_reference`, the
readable reference the compiled kernel is tested against); the same runs through the kernel
(`simulate`) are reported beside it, without a target. Best of N wall times, runs interleaved. Also the hardware run's accuracy at its default step
against the same run at 1/8 of it. Target (issue): hardware <= 5x today's plant.
Prints one JSON object. Run: .venv/bin/python benchmarks/bench_hardware_plant.py [--smoke]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from flexlink_ros.params import load_params, testbed_params
from flexlink_ros.simulation import simulate
from flexlink_ros.simulation.closed_loop import simulate_reference

REPO = Path(__file__).resolve().parent.parent
TODAY_EFFECTS = {"stiction": {"breakaway": 0.026}, "torque_saturation": {"limit": 3.0},
                 "input_delay": {"delay": 0.001}, "gravity": {"tilt": 0.05},
                 "cogging": {"amplitude": 0.001, "cycles_per_rev": 36},
                 "backlash": {"width": 0.0035, "motor_fraction": 0.8},
                 "second_mode": {"frequency": 94.3, "damping": 0.005, "coupling": 0.3}}
HW_ALL_ON = {"hardware.delay": 0.001, "hardware.tilt": 0.05, "hardware.ripple_amplitude": 0.01}


def commands(rate: float, smoke: bool) -> dict:
    out = {"step_90deg": np.full(int(6 * rate) + 1, math.pi / 2)}
    if not smoke:
        d = json.loads((REPO / "bags" / "designs" / "high_fidelity_90deg_2s.json").read_text())
        out["high_fidelity_2s"] = np.asarray(d["theta_c"], dtype=float)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="one repeat, the step only (seconds)")
    args = ap.parse_args()
    repeat = 1 if args.smoke else 5
    nominal = testbed_params()
    hw = load_params(REPO / "config" / "testbed_hardware.yaml").replace(HW_ALL_ON)
    plants = {"today_nominal": nominal,
              "today_with_effects": nominal.replace(effects=TODAY_EFFECTS),
              "hardware_rk4": hw,
              "hardware_exponential": hw.replace({"hardware.integrator": "exponential",
                                                  "hardware.max_step": 0.01})}
    kernel_rows = {"kernel_nominal": plants["today_nominal"],
                   "kernel_with_effects": plants["today_with_effects"]}
    runs = {}
    for cname, cmd in commands(nominal.servo.rate, args.smoke).items():
        best = {k: math.inf for k in (*plants, *kernel_rows)}
        for _ in range(repeat):
            for k, p in (*plants.items(), *kernel_rows.items()):
                run = simulate_reference if k.startswith("today_") else simulate
                t0 = time.perf_counter()
                run(p, cmd, 6.0)
                best[k] = min(best[k], time.perf_counter() - t0)
        ref = simulate(hw.replace({"hardware.max_step": hw.hardware["max_step"] / 8}), cmd, 6.0)
        err = {k: float(np.max(np.abs(simulate(plants[k], cmd, 6.0).theta - ref.theta)))
               for k in ("hardware_rk4", "hardware_exponential")}
        runs[cname] = {
            "wall_s": best,
            "ratio_hardware_rk4_vs_today_nominal": best["hardware_rk4"] / best["today_nominal"],
            "ratio_hardware_rk4_vs_today_with_effects":
                best["hardware_rk4"] / best["today_with_effects"],
            "ratio_hardware_exponential_vs_today_nominal":
                best["hardware_exponential"] / best["today_nominal"],
            "hub_error_vs_step_over_8_rad": err,
        }
    worst_nom = max(r["ratio_hardware_rk4_vs_today_nominal"] for r in runs.values())
    worst_eff = max(r["ratio_hardware_rk4_vs_today_with_effects"] for r in runs.values())
    target = 5.0
    print(json.dumps({
        "benchmark": "hardware_plant",
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "smoke": args.smoke,
        "repeat": repeat,
        "hardware_max_step_s": hw.hardware["max_step"],
        "runs": runs,
        "targets": {"ratio_vs_today_nominal_max": target,
                    "ratio_vs_today_with_effects_max": target},
        "met": {"ratio_vs_today_nominal": bool(worst_nom <= target),
                "ratio_vs_today_with_effects": bool(worst_eff <= target)},
    }, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

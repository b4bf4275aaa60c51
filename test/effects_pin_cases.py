"""The simulations whose figures test_effects_registry.py pins (shared with the script that
recorded them).

Run as a script (``.venv/bin/python -P test/effects_pin_cases.py``) it prints the figures of
every case as JSON; test_effects_registry.py holds the values this printed on the code from
before the effects moved into flexlink_ros/effects/ (each was then spread over params.py,
simulation/plant.py, batch.py, kernel.py and diagnosis/candidates.py). One case per effect of
the schema plus two combinations: simulate (compiled kernel where it covers the effect),
simulate_reference (the readable plant) and simulate_batch (three members, vectorised where the
effect is) of a 0.5 rad minimum-jerk move in 1.5 s, run for 2.5 s.
"""
from __future__ import annotations

import json
import math
import sys

import numpy as np

DEG = math.pi / 180.0

CASES = {
    "nominal": {},
    "stiction": {"effects.stiction.breakaway": 0.03},
    "stribeck": {"effects.stribeck.static": 0.03, "effects.stribeck.velocity": 0.05},
    "torque_saturation": {"effects.torque_saturation.limit": 0.5},
    "input_delay": {"effects.input_delay.delay": 0.004},
    "gravity": {"effects.gravity.tilt": 0.02},
    "cogging": {"effects.cogging.amplitude": 0.002, "effects.cogging.cycles_per_rev": 9},
    "backlash": {"effects.backlash.width": 0.2 * DEG},
    "backlash_mesh": {"effects.backlash.width": 0.1 * DEG,
                      "effects.backlash.mesh_frequency": 300.0},
    "second_mode": {"effects.second_mode.frequency": 80.0, "effects.second_mode.coupling": 0.1},
    "gravity_cogging_stiction": {"effects.gravity.tilt": 0.01,
                                 "effects.cogging.amplitude": 0.001,
                                 "effects.cogging.cycles_per_rev": 36,
                                 "effects.stiction.breakaway": 0.025},
    "saturation_encoder": {"effects.torque_saturation.limit": 0.6,
                           "sensor.encoder_counts": 4096},
}

#: Ticks whose hub angle and torque are pinned (of 126).
TICKS = (10, 30, 60, 90, 125)


def _figures(r, batch=False):
    th, tip, tau = (np.atleast_2d(getattr(r, a)) for a in ("theta", "tip", "tau"))
    return {"theta": th[:, list(TICKS)].ravel().tolist(), "tau": tau[:, list(TICKS)].ravel().tolist(),
            "peak_tip": np.max(np.abs(tip), axis=1).tolist()}


def run(name: str) -> dict:
    from flexlink_ros.params import testbed_params
    from flexlink_ros.simulation import min_jerk, simulate
    from flexlink_ros.simulation.batch import simulate_batch
    from flexlink_ros.simulation.closed_loop import simulate_reference

    p = testbed_params().replace(CASES[name])
    cmd = min_jerk(0.5, 1.5, 2.5)
    values = {"actuator.coulomb": np.array([0.015, 0.02, 0.025])}
    b = simulate_batch(p, cmd, values=values)
    return {"simulate": _figures(simulate(p, cmd)),
            "reference": _figures(simulate_reference(p, cmd)),
            "batch": _figures(b), "batch_vectorized": bool(b.vectorized)}


if __name__ == "__main__":
    names = sys.argv[1:] or list(CASES)
    print(json.dumps({n: run(n) for n in names}, indent=1))

"""The fits whose estimates test_fitting_layer.py pins (shared with the script that recorded them).

Run as a script (``.venv/bin/python -P test/fitting_pin_cases.py``) it prints the figures of
every case as JSON; test_fitting_layer.py holds the values this printed on the code from before
the shared output-error layer (flexlink_ros.identification.output_error) existed.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / "bags"


def _rec(path):
    from flexlink_ros.bags import read_recording
    return read_recording(BAGS / path)


def grey_box_hardware():
    """Six-parameter grey-box fit of the calibrated flexible model on two hardware-plant bags
    (batched Jacobians, a real model-form mismatch: tilt, encoder, gear, noise)."""
    from flexlink_ros.identification import DEFAULT_FREE, fit_grey_box
    from flexlink_ros.params import testbed_params
    recs = [_rec("hardware/nominal_tilt_0.5deg_min_jerk_90deg_2s"),
            _rec("hardware/nominal_tilt_0.5deg_high_fidelity_90deg_2s")]
    fit = fit_grey_box(testbed_params(), recs, DEFAULT_FREE, max_nfev=12)
    return {"values": fit.values, "stderr": fit.stderr, "cost": fit.cost,
            "initial_angles": fit.initial_angles}


def grey_box_loop():
    """Friction fit on two shipped testbed bags from a start 30 % off, one simulate() per run."""
    from flexlink_ros.identification import fit_grey_box
    from flexlink_ros.params import testbed_params
    recs = [_rec("step_90deg_6s"), _rec("min_jerk_90deg_2s")]
    start = testbed_params().replace({"actuator.coulomb": 0.026, "actuator.viscous": 0.0035})
    fit = fit_grey_box(start, recs, ["actuator.coulomb", "actuator.viscous"], sim_mode="loop",
                       noise={"theta": 1e-4, "tip": 1e-4}, max_nfev=10)
    return {"values": fit.values, "stderr": fit.stderr, "cost": fit.cost,
            "initial_angles": fit.initial_angles}


def second_order():
    """The paper's second-order fit of the shipped 90 deg step."""
    from flexlink_ros.identification import fit_second_order
    fit = fit_second_order([_rec("step_90deg_6s")])
    return {"values": {"wn": fit.wn, "zeta": fit.zeta}, "stderr": fit.stderr, "cost": fit.cost}


def _diagnosis_problem(bags):
    from flexlink_ros.diagnosis.fitting import Problem
    recs = [_rec(b) for b in bags]
    sigma = {"theta": 2e-4, "tip": 3e-4}
    train, held = [], []
    for r in recs:
        k = np.arange(len(r))
        m = (k // int(r.rate)) % 3 != 2     # 1 s blocks: two trained, one held out
        m[0] = False
        train.append(m)
        held.append(~m & (k > 0))
    return Problem(recs, ("theta", "tip"), sigma, train, held)


def _fit_figures(fit):
    return {"values": dict(zip(fit.names, map(float, fit.values))),
            "stderr": dict(zip(fit.names, map(float, fit.stderr))),
            "cost": float(fit.cost), "theta0": [float(t) for t in fit.theta0],
            "iterations": int(fit.iterations)}


def diagnosis_fits():
    """The finder's refits on the tilted hardware bag: the nominal parameters (4 Jacobians),
    then the gravity tilt on top with the base columns reused (Broyden updates)."""
    from flexlink_ros.diagnosis.fitting import FreeParam, jacobian_columns
    from flexlink_ros.params import testbed_params
    prob = _diagnosis_problem(["hardware/tilt_5deg_step_90deg_6s"])
    nominal = testbed_params()
    free = [FreeParam("actuator.inertia", 0.05, 0.01, 0.25),
            FreeParam("actuator.viscous", 0.005, 0.0, 0.15),
            FreeParam("actuator.coulomb", 0.02, 0.0, 0.2),
            FreeParam("link.stiffness_scale", 1.0, 0.25, 4.0)]
    fit0 = prob.fit(nominal, free, max_iter=4, final_jacobian=True, label="nominal")
    known = jacobian_columns(fit0, free, len(prob.recordings))
    p1 = fit0.params.replace({"effects.gravity": {"tilt": 0.0}})
    free1 = free + [FreeParam("effects.gravity.tilt", 0.05, -math.pi / 2, math.pi / 2)]
    x0 = {f.name: float(p1.get(f.name)) for f in free}
    x0["effects.gravity.tilt"] = 0.02
    fit1 = prob.fit(p1, free1, x0=x0, max_iter=3, final_jacobian=True, label="gravity",
                    theta0=fit0.theta0, known_columns=known)
    return {"nominal": _fit_figures(fit0), "gravity": _fit_figures(fit1)}


def diagnosis_no_theta0():
    """A refit without the initial angles, two bags (the bootstrap's kind of refit)."""
    from flexlink_ros.diagnosis.fitting import FreeParam
    from flexlink_ros.params import testbed_params
    prob = _diagnosis_problem(["hardware/nominal_tilt_0.5deg_min_jerk_90deg_2s",
                               "hardware/nominal_tilt_0.5deg_high_fidelity_90deg_2s"])
    free = [FreeParam("actuator.coulomb", 0.02, 0.0, 0.2),
            FreeParam("link.structural_damping", 0.01, 0.0, 0.3)]
    fit = prob.fit(testbed_params(), free, max_iter=3, final_jacobian=True, fit_theta0=False)
    return _fit_figures(fit)


CASES = {"grey_box_hardware": grey_box_hardware, "grey_box_loop": grey_box_loop,
         "second_order": second_order, "diagnosis_fits": diagnosis_fits,
         "diagnosis_no_theta0": diagnosis_no_theta0}


if __name__ == "__main__":
    names = sys.argv[1:] or list(CASES)
    print(json.dumps({n: CASES[n]() for n in names}, indent=1))

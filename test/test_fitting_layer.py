"""The shared output-error layer changes no estimate: pinned fits on shipped bags.

The values below were recorded on main before grey_box.py and diagnosis/fitting.py were moved
onto flexlink_ros.identification.output_error (each then had its own free parameters,
residuals, Jacobian and least-squares loop), by ``.venv/bin/python -P test/fitting_pin_cases.py``
on that code. The refactored code must reproduce them to numerical noise (relative 1e-6 on
estimates and cost, 1e-4 on standard errors). The cases are in test/fitting_pin_cases.py: a
six-parameter grey-box fit on two hardware-plant bags (batched Jacobians), a friction fit on two
testbed bags (loop simulation), the second-order fit of the shipped step, and the finder's
refits (nominal parameters, then the gravity tilt with reused Jacobian columns; a refit without
initial angles).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import fitting_pin_cases as cases

PINNED = {
 "grey_box_hardware": {
  "values": {
   "actuator.inertia": 0.05033586775426024,
   "actuator.viscous": 0.005364433285908645,
   "actuator.coulomb": 0.02033487571625796,
   "link.tip_mass": 0.04737977698787221,
   "link.stiffness_scale": 0.9760221138805264,
   "link.structural_damping": 0.013660146674680254
  },
  "stderr": {
   "actuator.inertia": 0.00022594984655027723,
   "actuator.viscous": 0.0001585651523264204,
   "actuator.coulomb": 0.00012129928873782573,
   "link.tip_mass": 0.000743161754486143,
   "link.stiffness_scale": 0.008052012111499383,
   "link.structural_damping": 0.0007267053892427389
  },
  "cost": 600.0,
  "initial_angles": [
   0.0007787609083308836,
   -9.299301803500374e-05
  ]
 },
 "grey_box_loop": {
  "values": {
   "actuator.coulomb": 0.019999999999998172,
   "actuator.viscous": 0.005000000000001401
  },
  "stderr": {
   "actuator.coulomb": 4.443492265089749e-16,
   "actuator.viscous": 3.397535700932203e-16
  },
  "cost": 0.06526487564077453,
  "initial_angles": [
   3.562415376925258e-15,
   9.357375775943854e-18
  ]
 },
 "second_order": {
  "values": {
   "wn": 4.147009311820391,
   "zeta": 0.1449996361612652
  },
  "stderr": {
   "wn": 0.0038283454979208213,
   "zeta": 0.0008983922103102527
  },
  "cost": 150.00000000000003
 },
 "diagnosis_fits": {
  "nominal": {
   "values": {
    "actuator.inertia": 0.050053022227244,
    "actuator.viscous": 0.005125098008848413,
    "actuator.coulomb": 0.015231258428935846,
    "link.stiffness_scale": 0.9948208645045804
   },
   "stderr": {
    "actuator.inertia": 0.0005792021956888432,
    "actuator.viscous": 0.004662423303920061,
    "actuator.coulomb": 0.009607873554036082,
    "link.stiffness_scale": 0.006461552124489859
   },
   "cost": 1877787.1986331632,
   "theta0": [
    0.01
   ],
   "iterations": 4
  },
  "gravity": {
   "values": {
    "actuator.inertia": 0.049918408456325516,
    "actuator.viscous": 0.0048192252937837065,
    "actuator.coulomb": 0.019123498924281546,
    "link.stiffness_scale": 0.9922676153995962,
    "effects.gravity.tilt": 0.08610069965458962
   },
   "stderr": {
    "actuator.inertia": 4.003906709463088e-05,
    "actuator.viscous": 0.000660812026699479,
    "actuator.coulomb": 0.0008112178438820523,
    "link.stiffness_scale": 0.0009195625112536356,
    "effects.gravity.tilt": 0.002283649896507095
   },
   "cost": 30896.061224996192,
   "theta0": [
    0.0
   ],
   "iterations": 3
  }
 },
 "diagnosis_no_theta0": {
  "values": {
   "actuator.coulomb": 0.020922382871009004,
   "link.structural_damping": 0.026206637764870245
  },
  "stderr": {
   "actuator.coulomb": 0.000682402082890407,
   "link.structural_damping": 0.006968618041034054
  },
  "cost": 36459.731280179476,
  "theta0": [
   -9.42685053055634e-05,
   5.8529270897475684e-05
  ],
  "iterations": 3
 }
}


def _close(new, old, rel, path=""):
    if isinstance(old, dict):
        assert set(new) == set(old), path
        for k in old:
            _close(new[k], old[k], rel, f"{path}/{k}")
    elif isinstance(old, list):
        assert len(new) == len(old), path
        for k, (a, b) in enumerate(zip(new, old)):
            _close(a, b, rel, f"{path}[{k}]")
    else:
        assert math.isclose(new, old, rel_tol=rel, abs_tol=1e-300), f"{path}: {new!r} != {old!r}"


def _check(figures, old, name):
    if isinstance(figures.get("initial_angles"), dict):
        figures = dict(figures, initial_angles=list(figures["initial_angles"].values()))
    for key, value in figures.items():
        if key == "iterations":
            assert value == old[key], f"{name}: {value} Jacobians, pinned {old[key]}"
        else:
            _close(value, old[key], 1e-4 if key == "stderr" else 1e-6, f"{name}/{key}")


@pytest.mark.parametrize("name", ["grey_box_hardware", "grey_box_loop", "second_order",
                                  "diagnosis_no_theta0"])
def test_a_fit_gives_the_estimates_it_gave_before_the_shared_layer(name):
    _check(cases.CASES[name](), PINNED[name], name)


def test_the_finders_refits_give_the_estimates_they_gave_before_the_shared_layer():
    figures = cases.diagnosis_fits()
    for stage in ("nominal", "gravity"):
        _check(figures[stage], PINNED["diagnosis_fits"][stage], stage)


# -- the layer itself ---------------------------------------------------------------------------
def _short_problem(free, sim_mode="auto", apply=None):
    from flexlink_ros.identification.output_error import OutputErrorProblem
    from flexlink_ros.params import testbed_params
    from flexlink_ros.recording import Recording
    from flexlink_ros.simulation import min_jerk, simulate, step
    p = testbed_params()
    recs = [Recording.from_sim(simulate(p, step(0.5, 1.5)), "step"),
            Recording.from_sim(simulate(p, min_jerk(-0.3, 1.0, 1.5)), "move")]
    masks = [np.arange(len(r)) > 0 for r in recs]
    return OutputErrorProblem(p, recs, free, signals=[("theta", "tip")] * 2, masks=masks,
                              sigma={"theta": 1e-4, "tip": 1e-4}, sim_mode=sim_mode, apply=apply)


def test_free_parameter_coordinates_round_trip_and_initial_angles_name_no_field():
    from flexlink_ros.identification.output_error import FreeParameter, initial_angle_parameter
    lin = FreeParameter("actuator.coulomb", 0.02, 0.0, 0.2, start=0.03)
    log = FreeParameter("actuator.inertia", 0.05, 0.01, 0.5, start=0.05, transform="log")
    for f, v in ((lin, 0.037), (log, 0.071)):
        assert float(f.from_u(f.to_u(v))) == pytest.approx(v, rel=1e-14)
    assert lin.dvalue_du(0.03) == 0.02 and log.dvalue_du(0.07) == 0.07
    assert lin.path == "actuator.coulomb"
    a = initial_angle_parameter(1, "initial angle of b", 0.3, 1e-3, 0.05)
    assert a.path is None and a.recording == 1 and float(a.to_u(0.3)) == 0.0
    assert (a.lower, a.upper) == pytest.approx((0.25, 0.35))
    with pytest.raises(ValueError, match="log coordinate"):
        FreeParameter("actuator.viscous", 0.005, 0.0, 0.1, transform="log")


def test_the_batched_jacobian_equals_the_looped_one_and_an_angle_moves_its_recording_only():
    from flexlink_ros.identification.output_error import FreeParameter, initial_angle_parameter
    free = [FreeParameter("actuator.inertia", 0.05, 0.01, 0.5, start=0.055, transform="log"),
            FreeParameter("actuator.coulomb", 0.02, 0.0, 0.2, start=0.025),
            initial_angle_parameter(1, "theta0 move", 0.0, 1e-3, 0.05)]
    jac = {}
    for mode in ("batch", "loop"):
        prob = _short_problem(free, sim_mode=mode)
        steps = np.array([1e-3, 1e-3, 0.2])
        jac[mode] = prob.jacobian(prob.u0, steps, central=True)
    assert np.allclose(jac["batch"], jac["loop"], rtol=1e-6, atol=1e-6 * np.abs(jac["loop"]).max())
    first = slice(0, prob.offsets[1])
    assert not np.any(jac["loop"][first, 2]) and np.any(jac["loop"][prob.offsets[1]:, 2])


def test_lm_with_known_columns_simulates_only_the_new_parameter():
    from flexlink_ros.identification.output_error import FreeParameter, solve
    base = [FreeParameter("actuator.inertia", 0.05, 0.01, 0.5, start=0.052),
            FreeParameter("actuator.viscous", 0.005, 0.0, 0.1, start=0.0045)]
    fit0 = solve(_short_problem(base), method="lm", max_iter=2, final_jacobian=True)
    known = {f.name: fit0.jacobian[:, j] for j, f in enumerate(base)}
    free = [f.with_start(v) for f, v in zip(base, fit0.values)]
    free.append(FreeParameter("actuator.coulomb", 0.02, 0.0, 0.2, start=0.022))
    fresh = solve(_short_problem(free), method="lm", max_iter=2)
    reused = solve(_short_problem(free), method="lm", max_iter=2, known_columns=known)
    assert reused.n_simulations < fresh.n_simulations
    assert reused.cost <= 1.05 * fresh.cost
    assert reused.status in ("converged", "budget") and reused.message
    assert reused.value("actuator.coulomb") == pytest.approx(0.02, rel=0.05)

"""The compiled simulation kernel against the readable reference (Plant + simulate_reference).

Agreement to 1e-12 rad on every event kind (stick, slip, reversal) and on every effect the
kernel covers; effects it does not cover take the reference path, visibly.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.errors import SimulationError
from flexlink_ros.params import EFFECT_SCHEMA, testbed_params
from flexlink_ros.simulation import closed_loop, kernel, min_jerk, simulate, step
from flexlink_ros.simulation.batch import simulate_batch, simulate_batch_reference
from flexlink_ros.simulation.closed_loop import simulate_reference

P = testbed_params()
TOL = 1e-12  # rad (and the same number in every other unit compared)
SIGNALS = ("theta", "theta_dot", "q", "q_dot", "tip", "tip_rate", "tau", "theta_meas",
           "theta_dot_meas", "tip_meas")

#: What the kernel covers and what takes the reference path. A new effect added to the
#: schema lands in neither list and fails test_every_effect_is_classified: decide, then list it.
COVERED = {"stiction", "torque_saturation", "gravity", "cogging", "input_delay", "stribeck",
           "backlash", "second_mode"}
REFERENCE_ONLY: set[str] = set()

pytestmark = pytest.mark.skipif(not kernel.available(), reason="numba is not installed")


def test_every_effect_is_classified():
    assert kernel.KERNEL_EFFECTS == COVERED
    assert COVERED | REFERENCE_ONLY == set(EFFECT_SCHEMA), (
        "unclassified effects (they run on the reference path): "
        f"{sorted(set(EFFECT_SCHEMA) - COVERED - REFERENCE_ONLY)}")
    assert not COVERED & REFERENCE_ONLY


def _assert_same(a, b, what):
    for f in SIGNALS:
        err = float(np.max(np.abs(getattr(a, f) - getattr(b, f))))
        assert err <= TOL, (what, f, err)
    assert np.array_equal(a.stuck, b.stuck), what
    assert (a.stick_events, a.slip_events, a.reversals) == (
        b.stick_events, b.slip_events, b.reversals), what


SLEW = min_jerk(math.pi / 2, 2.0, 4.0)
BACKLASH = {"effects.backlash": {"width": 0.1 * math.pi / 180}}
STEP = step(math.pi / 2, 6.0)
CASES = {
    "step (stick, slip, reversals)": ({}, STEP, {}),
    "slew": ({}, SLEW, {}),
    "stiction": ({"effects.stiction": {"breakaway": 0.035}}, STEP, {}),
    "torque_saturation": ({"effects.torque_saturation": {"limit": 0.25}}, STEP, {}),
    "gravity": ({"effects.gravity": {"tilt": 0.05}}, SLEW, {}),
    "cogging": ({"effects.cogging": {"amplitude": 0.01, "cycles_per_rev": 12, "phase": 0.3}},
                SLEW, {}),
    "input_delay": ({"effects.input_delay": {"delay": 0.013}}, STEP, {}),
    "input_delay over substeps": ({"effects.input_delay": {"delay": 0.007}}, SLEW,
                                  {"torque_disturbance": lambda t: 0.003 * math.sin(9 * t)}),
    "every covered effect": ({"effects.stiction": {"breakaway": 0.03},
                              "effects.torque_saturation": {"limit": 0.4},
                              "effects.gravity": {"tilt": -0.04},
                              "effects.cogging": {"amplitude": 0.005, "cycles_per_rev": 8},
                              "effects.input_delay": {"delay": 0.004}}, STEP, {}),
    "sensor noise and encoder": ({"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 1e-3,
                                  "sensor.noise_tip": 2e-4, "sensor.encoder_counts": 4096,
                                  "sensor.seed": 7}, STEP, {}),
    "torque disturbance": ({}, SLEW, {"torque_disturbance": lambda t: 0.01 * math.sin(5 * t),
                                      "disturbance_substeps": 3}),
    "paper form, no stiffening, 3 substeps, theta0": (
        {"model.form": "paper", "model.centrifugal_stiffening": False, "model.substeps": 3},
        SLEW, {"theta0": 0.2}),
    "frictionless": ({"actuator.coulomb": 0.0}, SLEW, {}),
    "stribeck": ({"effects.stribeck": {"static": 0.035, "velocity": 0.05}}, STEP, {}),
    "stribeck, encoder, noise": ({"effects.stribeck": {"static": 0.03, "velocity": 0.1},
                                  "sensor.encoder_counts": 4096, "sensor.noise_theta": 1e-4,
                                  "sensor.seed": 3}, SLEW, {}),
    "sensor.velocity: difference": ({"sensor.velocity": "difference",
                                     "sensor.encoder_counts": 4096}, STEP, {}),
    "difference with noise": ({"sensor.velocity": "difference", "sensor.noise_theta": 2e-4,
                               "sensor.noise_theta_dot": 1e-3, "sensor.seed": 5}, SLEW, {}),
    "backlash (impacts, separations)": (BACKLASH, STEP, {}),
    "backlash on the slew": ({"effects.backlash": {"width": 0.5 * math.pi / 180,
                                                   "motor_fraction": 0.3}}, SLEW, {}),
    "backlash, gravity, cogging, paper form": (
        {**BACKLASH, "effects.gravity": {"tilt": 0.05}, "model.form": "paper",
         "effects.cogging": {"amplitude": 0.005, "cycles_per_rev": 8}}, STEP, {}),
    "second_mode": ({"effects.second_mode": {"frequency": 60.0, "coupling": 0.3}}, STEP, {}),
    "second_mode and backlash, delay, stiction, disturbance": (
        {**BACKLASH, "effects.second_mode": {"frequency": 45.0, "damping": 0.02, "coupling": 0.2},
         "effects.input_delay": {"delay": 0.007}, "effects.stiction": {"breakaway": 0.03}},
        STEP, {"torque_disturbance": lambda t: 0.004 * math.sin(7 * t)}),
    "second_mode, saturation, difference": (
        {"effects.second_mode": {"frequency": 80.0, "coupling": 0.15},
         "effects.torque_saturation": {"limit": 0.3}, "sensor.velocity": "difference"},
        STEP, {"theta0": 0.1}),
    "second_mode 150 rad/s, 0.1 %, tip gain -0.6": (
        {"effects.second_mode": {"frequency": 150.0, "damping": 0.001, "coupling": 0.1,
                                 "tip_gain": -0.6}}, SLEW, {}),
}


@pytest.mark.parametrize("name", list(CASES))
def test_kernel_agrees_with_reference(name):
    upd, cmd, kw = CASES[name]
    p = P.replace(upd)
    assert kernel.covers(p)
    _assert_same(simulate(p, cmd, **kw), simulate_reference(p, cmd, **kw), name)


def test_cases_cover_every_event_kind_and_effect():
    """The agreement cases above include stops, breakaways, reversals and each effect."""
    r = simulate(P, STEP)
    assert r.stick_events > 0 and r.slip_events > 0 and r.reversals > 0
    switched_on = {k.split(".")[1] for upd, _, _ in CASES.values() for k in upd
                   if k.startswith("effects.")}
    assert switched_on == COVERED


def test_kernel_result_is_bitwise_identical_on_the_testbed_slew():
    # not required (1e-12 is), but the kernel repeats the reference's operations in order
    a, b = simulate(P, SLEW), simulate_reference(P, SLEW)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.q, b.q)


@pytest.mark.parametrize("upd", [{}, BACKLASH], ids=["one-mode plant", "backlash"])
def test_errors_are_the_references(upd):
    p = P.replace({"model.max_tip_fraction": 0.1, **upd})
    with pytest.raises(SimulationError) as ref:
        simulate_reference(p, STEP)
    with pytest.raises(SimulationError) as ker:
        simulate(p, STEP)
    assert str(ker.value) == str(ref.value) and ker.value.state == ref.value.state
    with pytest.raises(SimulationError, match="bad torque"):
        simulate(P, SLEW, torque_disturbance=lambda t: float("nan"))


def test_backlash_cases_have_contact_events(monkeypatch):
    """The backlash cases close and open the gap (impacts, separations), the same number of
    times in the kernel as in the reference plant."""
    from flexlink_ros import hardware
    plants = []
    real = hardware.make_plant
    monkeypatch.setattr(hardware, "make_plant", lambda *a, **k: plants.append(real(*a, **k))
                        or plants[-1])
    p = P.replace(BACKLASH)
    simulate_reference(p, STEP)
    C = kernel.coefficients_for(p, closed_loop.Plant, 0.0)
    status, _, counts, _ = kernel.run_single(
        C, closed_loop.command_samples(STEP, STEP.size - 1), np.zeros((0, 3)), np.zeros((0, 1)),
        0.0, p.servo.period)
    assert status == kernel.OK
    assert counts[3] == plants[0].contact_events > 2


def test_uncovered_effects_take_the_reference_path(monkeypatch):
    """An effect taken out of KERNEL_EFFECTS runs on the reference path."""
    monkeypatch.setattr(kernel, "KERNEL_EFFECTS", kernel.KERNEL_EFFECTS - {"backlash"})
    p = P.replace(BACKLASH)
    assert not kernel.covers(p)
    calls = []
    real = closed_loop.simulate_reference
    monkeypatch.setattr(closed_loop, "simulate_reference",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    closed_loop.simulate(p, SLEW)
    assert calls == [1]


def test_an_unknown_effect_never_runs_in_the_kernel():
    p = P.replace({"effects.stiction": {"breakaway": 0.03}})
    object.__setattr__(p, "effects", {**p.effects, "stribeck_from_the_future": {"v": 1.0}})
    assert not kernel.covers(p)


def test_switched_off_kernel_takes_the_reference(monkeypatch):
    monkeypatch.setenv("FLEXLINK_KERNEL", "0")
    assert not kernel.covers(P)


BATCH_CASES = {
    "friction, inertia, tip mass": ({}, {"actuator.coulomb": [0.0, 0.01, 0.02, 0.03],
                                         "actuator.inertia": [0.05, 0.04, 0.06, 0.05],
                                         "link.tip_mass": [0.05, 0.03, 0.07, 0.05]}),
    "stiction, gravity, cogging, saturation, encoder": (
        {"effects.stiction": {"breakaway": 0.03}, "effects.gravity": {"tilt": 0.03},
         "effects.cogging": {"amplitude": 0.004, "cycles_per_rev": 6},
         "effects.torque_saturation": {"limit": 0.5}, "sensor.encoder_counts": 2000},
        {"effects.stiction.breakaway": [0.02, 0.03, 0.05], "effects.gravity.tilt": [0.0, 0.03, -0.05],
         "servo.kp": [1.0, 1.2579, 1.5]}),
}


@pytest.mark.parametrize("name", list(BATCH_CASES))
def test_batch_kernel_agrees_with_reference_batch(name):
    upd, values = BATCH_CASES[name]
    p = P.replace(upd)
    a = simulate_batch(p, STEP, values=values)
    b = simulate_batch_reference(p, STEP, values=values)
    assert a.vectorized and b.vectorized
    for f in ("theta", "theta_dot", "q", "q_dot", "tip", "tau"):
        assert float(np.max(np.abs(getattr(a, f) - getattr(b, f)))) <= TOL, (name, f)
    assert np.array_equal(a.events, b.events) and a.events.min() > 0


def test_batch_errors_are_the_references():
    p = P.replace({"model.max_tip_fraction": 0.1})
    values = {"actuator.coulomb": [0.02, 0.0]}
    with pytest.raises(SimulationError) as ref:
        simulate_batch_reference(p, STEP, values=values)
    with pytest.raises(SimulationError) as ker:
        simulate_batch(p, STEP, values=values)
    assert str(ker.value) == str(ref.value)


def test_load_time_is_reported():
    simulate(P, SLEW)
    assert kernel.load_seconds() is not None and kernel.load_seconds() > 0


@pytest.mark.parametrize("members", [1, 2, 5])
def test_batch_in_pairs_is_bitwise_the_member_loop(members):
    """The paired batch kernel (two members stepped side by side) gives exactly the results of
    the member-by-member kernel, also for an odd last member."""
    p = P.replace({"effects.stiction": {"breakaway": 0.03}, "effects.gravity": {"tilt": 0.03}})
    rng = np.random.default_rng(members)
    values = {"actuator.coulomb": rng.uniform(0.0, 0.04, members),
              "effects.gravity.tilt": rng.uniform(-0.05, 0.05, members)}
    captured = {}
    run = kernel.run_batch

    def spy(Cb, cmd, dt, pairs=True):
        captured["args"] = (Cb, cmd, dt)
        return run(Cb, cmd, dt, pairs)
    try:
        kernel.run_batch = spy
        simulate_batch(p, STEP, values=values)
    finally:
        kernel.run_batch = run
    paired = kernel.run_batch(*captured["args"], pairs=True)
    single = kernel.run_batch(*captured["args"], pairs=False)
    for a, b in zip(paired, single):
        assert np.array_equal(a, b)
    assert paired[1].min() > 0  # stick-slip events happened


def test_a_compliant_mesh_takes_the_reference():
    """Backlash inside a compliant mesh (effects.backlash.mesh_frequency > 0) is the reference
    plant's two-body contact, which the kernel does not have: simulate() sends it there."""
    p = P.replace({"effects.backlash": {"width": 0.002, "mesh_frequency": 400.0}})
    assert not kernel.covers(p)
    assert kernel.covers(P.replace(BACKLASH))
    a, b = simulate(p, STEP), simulate_reference(p, STEP)
    assert np.array_equal(a.theta, b.theta)


#: model.mode_shape: clamped_free changes only the coefficients the kernel is packed with
CLAMPED_FREE = {
    "clamped_free step": ({"model.mode_shape": "clamped_free"}, STEP),
    "clamped_free, second_mode, backlash, stiction": (
        {"model.mode_shape": "clamped_free", **BACKLASH,
         "effects.second_mode": {"frequency": 95.0, "damping": 0.003, "coupling": 0.2,
                                 "tip_gain": -0.7},
         "effects.stiction": {"breakaway": 0.03}}, STEP),
    "clamped_free, paper form, gravity, noise": (
        {"model.mode_shape": "clamped_free", "model.form": "paper",
         "effects.gravity": {"tilt": 0.05}, "sensor.noise_tip": 2e-4, "sensor.seed": 4}, SLEW),
}


@pytest.mark.parametrize("name", list(CLAMPED_FREE))
def test_kernel_agrees_with_reference_on_the_clamped_free_mode(name):
    upd, cmd = CLAMPED_FREE[name]
    p = P.replace(upd)
    assert kernel.covers(p)
    a = simulate(p, cmd)
    _assert_same(a, simulate_reference(p, cmd), name)
    # and it is the clamped-free model, not eq. 3's
    assert np.max(np.abs(a.tip - simulate(P.replace({k: v for k, v in upd.items()
                                                      if k != "model.mode_shape"}), cmd).tip)) > 1e-6


def test_batch_kernel_agrees_with_reference_batch_on_the_clamped_free_mode():
    p = P.replace({"model.mode_shape": "clamped_free", "effects.stiction": {"breakaway": 0.03}})
    values = {"link.tip_mass": np.array([0.03, 0.05, 0.08]),
              "link.stiffness_scale": np.array([0.9, 1.0, 1.1])}
    a = simulate_batch(p, STEP, values=values)
    b = simulate_batch_reference(p, STEP, values=values)
    for f in ("theta", "theta_dot", "q", "tip", "tau"):
        assert float(np.max(np.abs(getattr(a, f) - getattr(b, f)))) <= TOL, f
    one = simulate(p.replace({"link.tip_mass": 0.08, "link.stiffness_scale": 1.1}), STEP)
    assert float(np.max(np.abs(a.tip[2] - one.tip))) < 1e-9

"""The stick-slip plant and the sampled loop: tests that can fail."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from flexlink_ros.errors import ParameterError, SimulationError
from flexlink_ros.model import FlexibleLinkModel
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import (Plant, min_jerk, playback_metrics, simulate, step)
from flexlink_ros.simulation.batch import simulate_batch

P = testbed_params()
CONSERVATIVE = {"link.structural_damping": 0.0, "actuator.viscous": 0.0, "actuator.coulomb": 0.0}


def _free_energy_drift(form: str, substeps: int) -> float:
    p = P.replace({**CONSERVATIVE, "model.form": form, "model.substeps": substeps})
    plant = Plant(p, theta_dot=2.0, q=0.05)
    m = plant.model
    e0 = m.energy(plant.theta_dot, plant.q, plant.q_dot)
    drift = 0.0
    for _ in range(500):  # 10 s
        plant.advance(0.0, 0.02)
        drift = max(drift, abs(m.energy(plant.theta_dot, plant.q, plant.q_dot) - e0) / e0)
    return drift


def test_energy_conserved_to_1e8_over_10s():
    assert _free_energy_drift("lagrangian", 8) < 1e-8


def test_paper_form_drifts_in_energy():
    # eq. 3 with constant M drops O(q^2) terms: not energy-consistent (physics.md: ~3e-5)
    assert _free_energy_drift("paper", 8) > 1e-6


def test_fourth_order_convergence_with_friction_events():
    cmd = step(math.pi / 2, 3.0)
    ref = simulate(P.replace({"model.substeps": 64}), cmd)
    errs = []
    for s in (1, 2, 4, 8):
        r = simulate(P.replace({"model.substeps": s}), cmd)
        assert r.events == ref.events > 3
        errs.append(np.max(np.abs(r.theta - ref.theta)))
    ratios = [errs[i] / errs[i + 1] for i in range(3)]
    assert all(12 < k < 20 for k in ratios), (errs, ratios)


def test_sub_breakaway_torque_does_not_move_hub_at_all():
    plant = Plant(P, theta=0.3)
    for _ in range(250):
        plant.advance(0.95 * P.actuator.coulomb, 0.02)
        assert plant.theta == 0.3 and plant.theta_dot == 0.0
    assert plant.events == 0


def test_link_reaction_counts_in_stick_test():
    m = FlexibleLinkModel.from_params(P)
    # a bent link pulls on a stuck hub with Mtq Kqq q / Mqq; bend it past the breakaway level
    q_loose = 2.0 * P.actuator.coulomb * m.Mqq / (m.Mtq * m.Kqq)
    plant = Plant(P, q=q_loose)
    plant.advance(0.0, 0.02)
    assert plant.slip_events >= 1 and plant.theta != 0.0
    q_held = 0.5 * q_loose
    plant = Plant(P, q=q_held)
    for _ in range(50):
        plant.advance(0.0, 0.02)
    assert plant.theta == 0.0 and plant.events == 0 and abs(plant.q) < abs(q_held)


def test_breakaway_needs_stiction_level():
    p = P.replace({"effects.stiction": {"breakaway": 0.05}})
    plant = Plant(p)
    plant.advance(0.04, 0.5)
    assert plant.theta == 0.0
    plant.advance(0.06, 0.1)
    assert plant.theta > 0.0


def test_closed_loop_matches_exact_zoh_discretisation():
    """With friction and the nonlinear terms off the loop is linear: compare with expm."""
    p = P.replace({"actuator.coulomb": 0.0, "model.form": "paper",
                   "model.centrifugal_stiffening": False, "model.substeps": 8})
    m = FlexibleLinkModel.from_params(p)
    A, Bm = m.linearized()
    dt = p.servo.period
    E = expm(np.block([[A, Bm[:, None]], [np.zeros((1, 5))]]) * dt)
    Phi, Gam = E[:4, :4], E[:4, 4]
    K = np.array([p.servo.kp, 0, p.servo.kd, 0])
    Acl = Phi - np.outer(Gam, K)
    res = simulate(p, step(1.0, 4.0))
    x = np.zeros(4)
    for k in range(res.t.size):
        assert abs(res.theta[k] - x[0]) < 1e-8 and abs(res.q[k] - x[1]) < 1e-6
        x = Acl @ x + Gam * p.servo.kp * 1.0
    poles = np.log(np.linalg.eigvals(Acl).astype(complex)) / dt
    # the sampled loop is stable and has the servo pair near 4.1 rad/s
    assert np.all(poles.real < 0)
    assert np.min(np.abs(np.abs(poles) - 4.15)) < 0.3


def test_zoh_torque_is_constant_between_ticks():
    res = simulate(P, min_jerk(1.0, 1.0, 1.0))
    # tau was computed from the sampled state only
    tau = P.servo.kp * (res.theta_c - res.theta_meas) - P.servo.kd * res.theta_dot_meas
    assert np.allclose(res.tau, tau, atol=1e-15)


def test_deterministic_and_noise_seeded():
    noisy = P.replace({"sensor.noise_theta": 1e-3, "sensor.seed": 7})
    a = simulate(noisy, step(1.0, 2.0))
    b = simulate(noisy, step(1.0, 2.0))
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.theta_meas, b.theta_meas)
    c = simulate(noisy.replace({"sensor.seed": 8}), step(1.0, 2.0))
    assert not np.array_equal(a.theta_meas, c.theta_meas)
    assert np.std(a.theta_meas - a.theta) == pytest.approx(1e-3, rel=0.3)


def test_encoder_quantisation():
    p = P.replace({"sensor.encoder_counts": 4096})
    r = simulate(p, step(1.0, 2.0))
    res = 2 * math.pi / 4096
    assert np.allclose(r.theta_meas / res, np.round(r.theta_meas / res), atol=1e-9)
    assert np.max(np.abs(r.theta_meas - r.theta)) <= res / 2 + 1e-12


def test_step_settles_inside_stiction_band():
    r = simulate(P, step(math.pi / 2, 6.0))
    band = P.actuator.coulomb / P.servo.kp
    assert abs(math.pi / 2 - r.theta[-1]) <= band
    # the lightly damped link shakes the stuck hub loose a few times before it stays put
    assert r.stuck[r.t > 5.0].any() and r.events >= 3


def test_effects_change_the_response():
    base = simulate(P, min_jerk(math.pi / 2, 2.0, 4.0))
    for eff in ({"effects.torque_saturation": {"limit": 0.2}},
                {"effects.input_delay": {"delay": 0.013}},
                {"effects.gravity": {"tilt": 0.05}},
                {"effects.cogging": {"amplitude": 0.01, "cycles_per_rev": 12}}):
        r = simulate(P.replace(eff), min_jerk(math.pi / 2, 2.0, 4.0))
        assert np.max(np.abs(r.theta - base.theta)) > 1e-4, eff


def test_input_delay_shifts_torque_application():
    p = P.replace({"effects.input_delay": {"delay": 0.04}, "actuator.coulomb": 0.0})
    plant = Plant(p)
    plant.advance(0.5, 0.02)
    plant.advance(0.5, 0.02)
    assert plant.theta == 0.0  # nothing applied yet after 40 ms
    plant.advance(0.5, 0.02)
    assert plant.theta > 0.0


def test_validity_bound_stops_with_a_clear_error():
    p = P.replace({"model.max_tip_fraction": 0.1})
    with pytest.raises(SimulationError, match=r"t = .*tip deflection .* exceeds"):
        simulate(p, step(math.pi / 2, 2.0))


def test_bad_inputs():
    with pytest.raises(ParameterError, match="non-finite"):
        simulate(P, [0.0, float("nan")], 1.0)
    with pytest.raises(SimulationError, match="bad torque"):
        Plant(P).advance(float("inf"), 0.02)
    with pytest.raises(ParameterError, match="flexible"):
        Plant(P.replace({"model.type": "second_order"}))


def test_metrics_of_a_move():
    r = simulate(P, min_jerk(math.pi / 2, 2.0, 6.0))
    m = playback_metrics(r, math.pi / 2, 2.0)
    assert m.final_error_rad == pytest.approx(math.pi / 2 - r.theta[-1])
    assert 0 < m.residual_tip_max_m < m.peak_tip_m + 1e-12
    assert m.peak_torque_nm == pytest.approx(np.max(np.abs(r.tau)))


@pytest.mark.parametrize("effects", [{}, {"effects.stiction": {"breakaway": 0.03},
                                          "effects.gravity": {"tilt": 0.03}}])
def test_batch_agrees_with_scalar(effects):
    p = P.replace(effects)
    cmd = step(math.pi / 2, 4.0)
    cds = np.array([0.0, 0.01, 0.02, 0.025])
    jms = np.array([0.05, 0.04, 0.06, 0.05])
    b = simulate_batch(p, cmd, values={"actuator.coulomb": cds, "actuator.inertia": jms})
    assert b.vectorized
    for i in range(cds.size):
        r = simulate(p.replace({"actuator.coulomb": float(cds[i]), "actuator.inertia": float(jms[i])}), cmd)
        assert np.max(np.abs(r.theta - b.theta[i])) < 1e-9
        assert np.max(np.abs(r.tip - b.tip[i])) < 1e-9
        assert r.events == b.events[i]


def test_batch_fallback_and_second_order():
    p = P.replace({"effects.input_delay": {"delay": 0.01}})
    b = simulate_batch(p, step(1.0, 1.0), values={"actuator.coulomb": [0.01, 0.02]})
    assert not b.vectorized and b.theta.shape == (2, 51)
    so = P.replace({"model.type": "second_order"})
    b = simulate_batch(so, step(1.0, 2.0), values={"second_order.wn": [4.0, 5.0]})
    r = simulate(so.replace({"second_order.wn": 5.0}), step(1.0, 2.0))
    assert np.allclose(b.theta[1], r.theta, atol=1e-12)


def test_torque_disturbance_is_added_over_substeps_and_refused_for_second_order():
    """simulate(torque_disturbance=...) adds d(t) to the motor torque: a zero disturbance is
    the loop with quarter-period plant steps, a constant push moves the hub; bad uses are
    refused by name."""
    p = testbed_params()
    cmd = step(math.pi / 2, 2.0)
    plain = simulate(p, cmd)
    # the disturbance is held over quarter periods: the plant then steps by dt/4, as it does
    # with model.substeps 4
    zero = simulate(p, cmd, torque_disturbance=lambda t: 0.0)
    fine = simulate(p.replace({"model.substeps": 4}), cmd)
    assert np.allclose(zero.theta, fine.theta, rtol=0, atol=1e-12)
    assert np.allclose(zero.tau, fine.tau, rtol=0, atol=1e-12)
    pushed = simulate(p, cmd, torque_disturbance=lambda t: 0.05)
    assert np.max(np.abs(pushed.theta - plain.theta)) > 1e-3
    with pytest.raises(ParameterError, match="disturbance_substeps"):
        simulate(p, cmd, torque_disturbance=lambda t: 0.0, disturbance_substeps=0)
    so = p.replace({"model.type": "second_order"})
    with pytest.raises(ParameterError, match="flexible model"):
        simulate(so, cmd, torque_disturbance=lambda t: 0.0)

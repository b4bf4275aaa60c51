"""Backlash and a second flexible mode in the plant: physics checks that can fail."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.errors import ParameterError
from flexlink_ros.model import FlexibleLinkModel
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import Plant, min_jerk, simulate, step

P = testbed_params()
LOSSLESS = {"link.structural_damping": 0.0, "actuator.viscous": 0.0, "actuator.coulomb": 0.0}


@pytest.mark.parametrize("effects", [{"backlash": {"width": 0.0}},
                                     {"second_mode": {"frequency": 60.0, "coupling": 0.0}},
                                     {"backlash": {"width": 0.0},
                                      "second_mode": {"frequency": 60.0, "coupling": 0.0}}])
def test_neutral_effects_reproduce_the_fast_path(effects):
    # zero gap / zero coupling: the extended integrator must give the plain plant's result
    for cmd in (step(math.pi / 2, 4.0), min_jerk(math.pi / 2, 2.0, 4.0)):
        ref = simulate(P, cmd)
        r = simulate(P.replace(effects=effects), cmd)
        assert r.events == ref.events > 3
        assert np.max(np.abs(r.theta - ref.theta)) < 1e-12
        assert np.max(np.abs(r.tip - ref.tip)) < 1e-12


def test_motor_crosses_the_dead_band_before_the_hub_moves():
    width, frac, tau = 0.01, 0.4, 0.06
    p = P.replace({"actuator.viscous": 0.0,
                   "effects.backlash": {"width": width, "motor_fraction": frac}})
    plant = Plant(p)
    jr = frac * P.actuator.inertia
    # the motor starts in the middle of the gap: it travels width / 2 under tau - cd
    t_contact = math.sqrt(width * jr / (tau - P.actuator.coulomb))
    dt = 1e-3
    first_move = None
    for k in range(400):
        plant.advance(tau, dt)
        if plant.theta != 0.0 and first_move is None:
            first_move = plant.t
        if plant.t < t_contact - dt:
            assert plant.theta == 0.0 and plant.theta_dot == 0.0  # the hub has not been touched
            assert plant.theta_motor > 0.0
    assert first_move == pytest.approx(t_contact, abs=1.5 * dt)
    assert plant.contact == 1 and plant.contact_events == 1
    assert plant.theta_motor - plant.theta == pytest.approx(width / 2, abs=1e-12)


def _momentum(plant: Plant) -> float:
    ext = plant._ext
    m = plant.model
    jh = ext.Jh - m.Kc * plant.q ** 2
    return (ext.Jr * plant.theta_motor_dot + jh * plant.theta_dot + m.Mtq * plant.q_dot
            + ext.Mtq2 * plant.q2_dot)


def _energy(plant: Plant) -> float:
    ext = plant._ext
    m = plant.model
    w, v, v2 = plant.theta_dot, plant.q_dot, plant.q2_dot
    kin = (0.5 * ext.Jr * plant.theta_motor_dot ** 2 + 0.5 * (ext.Jh - m.Kc * plant.q ** 2) * w * w
           + m.Mtq * w * v + ext.Mtq2 * w * v2 + 0.5 * m.Mqq * v * v + 0.5 * ext.M2 * v2 * v2)
    return kin + 0.5 * m.Kqq * plant.q ** 2 + 0.5 * ext.K2 * plant.q2 ** 2


def test_impacts_conserve_momentum_and_lose_energy():
    p = P.replace({**LOSSLESS, "effects.backlash": {"width": 0.02},
                   "effects.second_mode": {"frequency": 50.0, "coupling": 0.3, "damping": 0.0}})
    plant = Plant(p)
    plant.advance(0.2, 0.02)           # a torque pulse spins the motor up inside the gap
    assert plant.theta == 0.0 and plant.contact == 0
    p0, e0 = _momentum(plant), _energy(plant)
    assert p0 > 0
    energies = []
    for _ in range(150):               # free: no torque, no friction, no damping
        plant.advance(0.0, 0.02)
        assert _momentum(plant) == pytest.approx(p0, rel=1e-7)
        energies.append(_energy(plant))
    assert plant.contact_events >= 2   # it hit the hub (and rattled)
    assert max(energies) <= e0 * (1 + 1e-7)
    assert energies[-1] < 0.99 * e0    # inelastic impacts dissipate


def test_second_mode_conserves_energy_and_rings_at_its_frequency():
    # RK4's energy error falls as h^5 here (3e-5, 9e-7, 3e-8 at 8, 16, 32 substeps)
    p = P.replace({**LOSSLESS, "model.substeps": 32,
                   "effects.second_mode": {"frequency": 50.0, "coupling": 0.4, "damping": 0.0}})
    plant = Plant(p)
    plant.advance(0.3, 0.02)
    e0 = _energy(plant)
    tips = []
    dt = 0.005
    for _ in range(3000):              # 15 s of free vibration
        plant.advance(0.0, dt)
        tips.append(plant.state.tip)
    assert abs(_energy(plant) - e0) / e0 < 1e-7
    # the undamped frequencies of the 3-DOF pencil (free hub), computed independently
    m = FlexibleLinkModel.from_params(p)
    c2 = 0.4 * m.Mtq
    M = np.array([[m.J, m.Mtq, c2], [m.Mtq, m.Mqq, 0.0], [c2, 0.0, m.Mqq]])
    K = np.diag([0.0, m.Kqq, m.Mqq * 50.0 ** 2])
    w = np.sort(np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(M, K)).real)))[1:]
    x = np.asarray(tips) - np.mean(tips)
    spec = np.abs(np.fft.rfft(x * np.hanning(x.size), 8 * x.size))
    f = 2 * math.pi * np.fft.rfftfreq(8 * x.size, dt)
    for wk in w:
        band = (f > 0.8 * wk) & (f < 1.2 * wk)
        assert f[band][np.argmax(spec[band])] == pytest.approx(wk, rel=0.01)


def test_second_mode_shows_in_hub_and_tip():
    cmd = step(math.pi / 2, 3.0)
    ref = simulate(P, cmd)
    r = simulate(P.replace({"effects.second_mode": {"frequency": 60.0, "coupling": 0.3}}), cmd)
    assert np.max(np.abs(r.tip - ref.tip)) > 1e-3
    assert np.max(np.abs(r.theta - ref.theta)) > 1e-5


def test_too_strong_coupling_is_rejected_by_name():
    with pytest.raises(ParameterError, match="effects.second_mode.coupling"):
        Plant(P.replace({"effects.second_mode": {"frequency": 60.0, "coupling": 5.0}}))


def test_motor_fraction_must_be_a_fraction():
    with pytest.raises(ParameterError, match="effects.backlash.motor_fraction"):
        Plant(P.replace({"effects.backlash": {"width": 0.01, "motor_fraction": 1.0}}))


def test_input_delay_between_ticks_does_not_hang():
    # a delay that is not a multiple of the servo period (regression: advance() looped forever)
    p = P.replace({"effects.input_delay": {"delay": 0.013}, "actuator.coulomb": 0.0})
    plant = Plant(p)
    plant.advance(0.5, 0.01)
    assert plant.theta == 0.0
    plant.advance(0.5, 0.01)
    assert plant.theta > 0.0 and plant.tau_applied == 0.5

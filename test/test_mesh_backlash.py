"""A compliant gear mesh with backlash and a stiff, lightly damped second mode in the reference
plant: physics checks that can fail (limits, balances, convergence), computed independently
of the plant's integrator."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import Plant, simulate, step

P = testbed_params()
LOSSLESS = {"link.structural_damping": 0.0, "actuator.viscous": 0.0, "actuator.coulomb": 0.0}
WIDTH, FRAC = 0.002, 0.8


def _mesh(freq, zeta, width=WIDTH, **extra):
    return P.replace({**extra, "effects.backlash": {"width": width, "motor_fraction": FRAC,
                                                     "mesh_frequency": freq,
                                                     "mesh_damping": zeta}})


def _momentum(plant: Plant) -> float:
    ext, m = plant._ext, plant.model
    return (ext.Jr * plant.theta_motor_dot + (ext.Jh - m.Kc * plant.q ** 2) * plant.theta_dot
            + m.Mtq * plant.q_dot + ext.Mtq2 * plant.q2_dot)


def _energy(plant: Plant) -> float:
    """T + V: kinetic energy of motor, hub, link; link strain; mesh spring 1/2 k (|delta|-b)^2."""
    ext, m = plant._ext, plant.model
    w, v = plant.theta_dot, plant.q_dot
    kin = (0.5 * ext.Jr * plant.theta_motor_dot ** 2 + 0.5 * (ext.Jh - m.Kc * plant.q ** 2) * w * w
           + m.Mtq * w * v + 0.5 * m.Mqq * v * v)
    k = ext.Jr * plant.params.effects["backlash"]["mesh_frequency"] ** 2
    half = 0.5 * plant.params.effects["backlash"]["width"]
    pen = max(abs(plant.theta_motor - plant.theta) - half, 0.0)
    return kin + 0.5 * m.Kqq * plant.q ** 2 + 0.5 * k * pen ** 2


def test_default_mesh_is_rigid():
    p = P.replace({"effects.backlash": {"width": WIDTH}})
    assert p.effects["backlash"]["mesh_frequency"] == 0.0
    assert not Plant(p)._ext.compliant


def test_stiff_critically_damped_mesh_recovers_the_rigid_dead_band():
    # k -> infinity at zeta = 1: no rebound, the contact closes inelastically as in the rigid
    # dead band (at zeta < 1 the stiff limit is an impact with restitution e(zeta) instead)
    cmd = step(math.pi / 2, 1.5)
    rigid = simulate(P.replace({"effects.backlash": {"width": WIDTH, "motor_fraction": FRAC}}),
                     cmd)
    errs = []
    for freq in (1000.0, 4000.0):
        r = simulate(_mesh(freq, 1.0), cmd)
        errs.append(float(np.max(np.abs(r.theta - rigid.theta))))
    soft = float(np.max(np.abs(simulate(_mesh(300.0, 1.0), cmd).theta - rigid.theta)))
    assert errs[1] < errs[0] < soft
    assert errs[1] < 0.03 * WIDTH


def test_contact_conserves_momentum_and_energy_without_losses():
    drifts = []
    for substeps in (80, 160):  # steps below the plant's own bound (0.69 ms here)
        plant = Plant(_mesh(400.0, 0.0, **LOSSLESS, **{"model.substeps": substeps}))
        plant.advance(0.2, 0.02)            # a torque pulse spins the motor up inside the gap
        p0, e0 = _momentum(plant), _energy(plant)
        assert p0 > 0 and plant.theta == 0.0
        drift = 0.0
        for _ in range(50):                 # free: the mesh torque is internal
            plant.advance(0.0, 0.02)
            assert _momentum(plant) == pytest.approx(p0, rel=1e-9)
            drift = max(drift, abs(_energy(plant) - e0) / e0)
        assert plant.contact_events >= 4    # it hit the hub, bounced, and hit again
        drifts.append(drift)
    # what is left is RK4's error on the mesh oscillation: it falls as h^5
    assert drifts[1] < 2e-5 and drifts[0] / drifts[1] > 10


def test_one_impact_rebounds_with_the_kelvin_voigt_restitution():
    # motor in free flight hits the resting hub; the contact lasts ~pi / w_rel << the link's
    # period, so motor and hub (effective inertia Je: the link modes take no part) form a
    # two-body Kelvin-Voigt impact: e = exp(-pi z / sqrt(1 - z^2)), z = c / (2 sqrt(k mu))
    zeta, freq = 0.1, 400.0
    p = _mesh(freq, zeta, width=0.02, **LOSSLESS)
    plant = Plant(p)
    ext = plant._ext
    plant.advance(0.2, 0.02)
    dt = 2e-5
    before = None
    while plant.contact_events < 2:
        if plant.contact == 0 and plant.contact_events == 0:
            before = plant.theta_motor_dot - plant.theta_dot
        plant.advance(0.0, dt)
    after = plant.theta_motor_dot - plant.theta_dot
    mu = ext.Jr * ext.Je / (ext.Jr + ext.Je)
    z = ext.c_mesh / (2 * math.sqrt(ext.k_mesh * mu))
    e = math.exp(-math.pi * z / math.sqrt(1 - z * z))
    assert -after / before == pytest.approx(e, rel=0.02)


def test_step_halving_converges_at_fourth_order():
    cmd = step(math.pi / 2, 1.0)
    runs = [simulate(_mesh(380.0, 0.1, **{"model.substeps": n}), cmd).theta
            for n in (40, 80, 160)]
    d1 = float(np.max(np.abs(runs[0] - runs[2])))
    d2 = float(np.max(np.abs(runs[1] - runs[2])))
    assert d1 < 1e-6
    assert d1 / d2 > 8.0   # 4th order: 16 (event location adds a little)


def test_gapless_mesh_is_a_spring_between_motor_and_hub():
    plant = Plant(_mesh(400.0, 0.1, width=0.0))
    for _ in range(50):
        plant.advance(0.1, 0.02)
    assert plant.contact_events == 0
    # quasi-static: the mesh carries the hub's share of the accelerating torque
    assert plant.theta_motor > plant.theta > 0.0


def test_a_stiff_lightly_damped_second_mode_is_integrated_at_its_own_step():
    # the servo's 10 ms RK4 step would damp a 150 rad/s mode artificially; the plant bounds
    # its step by the mode, so 2 and 64 substeps per servo period agree
    sm = {"frequency": 150.0, "coupling": 0.2, "damping": 0.001, "tip_gain": -0.4}
    cmd = step(math.pi / 2, 3.0)
    coarse = simulate(P.replace({"effects.second_mode": sm}), cmd)
    fine = simulate(P.replace({"effects.second_mode": sm, "model.substeps": 64}), cmd)
    none = simulate(P, cmd)
    mode2 = float(np.max(np.abs(fine.tip - none.tip)))
    assert mode2 > 1e-4
    assert float(np.max(np.abs(coarse.tip - fine.tip))) < 0.01 * mode2


def test_tip_gain_scales_only_the_tip():
    cmd = step(math.pi / 2, 2.0)
    sm = {"frequency": 90.0, "coupling": 0.2, "damping": 0.005}
    a = simulate(P.replace({"effects.second_mode": {**sm, "tip_gain": 1.0}}), cmd)
    b = simulate(P.replace({"effects.second_mode": {**sm, "tip_gain": -0.4}}), cmd)
    assert np.array_equal(a.theta, b.theta)
    first = simulate(P, cmd)  # the first mode alone (q is not changed by the tip gain)
    q_tip = P.link.length ** 3 * 2 * a.q
    assert np.allclose(b.tip - q_tip, -0.4 * (a.tip - q_tip), atol=1e-12)
    assert np.max(np.abs(a.tip - first.tip)) > 1e-4

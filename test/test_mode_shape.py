"""model.mode_shape: clamped_free, the Rayleigh-Ritz first mode, against independent data.

The validation data come from other code: the exact clamped-free eigenfunction with the tip
mass (flexlink_ros.hardware.modes: roots of the frequency equation, Gauss-Legendre quadrature
of the eigenfunctions) and the finite-element beam (flexlink_ros.hardware.fem); the reference
plant with the Ritz mode is checked against the hardware-grade plant with the exact mode.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexlink_ros.errors import ParameterError
from flexlink_ros.hardware import fem
from flexlink_ros.hardware.modes import modal_beam
from flexlink_ros.model import FlexibleLinkModel, link_integrals
from flexlink_ros.model.flexible import clamped_free_mode
from flexlink_ros.model.shape import link_shape
from flexlink_ros.params import params_from_dict, testbed_params
from flexlink_ros.simulation import min_jerk, simulate

P = testbed_params()
CF = {"model.mode_shape": "clamped_free"}


def _exact(link) -> dict:
    """The LinkIntegrals fields from the exact eigenfunction (hardware/modes.py)."""
    b = modal_beam(link, 1, "clamped_free")
    return {"J_beam": b.J_beam, "Mtq": b.m[0], "Mqq": b.M[0, 0], "Kqq": b.K[0, 0],
            "Kc": b.Kc[0, 0], "S0": b.S0, "Sphi": b.s[0], "phi_L": b.phi_L}


@pytest.mark.parametrize("r,Mt,scale", [(0.0508, 0.05, 1.0), (0.0, 0.0, 1.0), (0.1, 0.5, 0.6)])
def test_ritz_integrals_equal_the_exact_eigenfunction_integrals(r, Mt, scale):
    link = P.replace({"link.hub_radius": r, "link.tip_mass": Mt,
                      "link.stiffness_scale": scale}).link
    ritz = dataclasses.asdict(link_integrals(link, "clamped_free"))
    for name, want in _exact(link).items():
        assert ritz[name] == pytest.approx(want, rel=1e-10), name


@pytest.mark.parametrize("Mt", [0.0, 0.05, 0.5])
def test_ritz_frequencies_agree_with_the_finite_element_beam(Mt):
    p = P.replace({"link.tip_mass": Mt, **CF})
    m = FlexibleLinkModel.from_params(p)
    w_fe = fem.clamped_frequencies(p.link, n_elements=30, n=1)[0]
    assert m.clamped_frequency == pytest.approx(w_fe, rel=2e-6)
    assert clamped_free_mode(p.link.length, p.link.rho, Mt, p.link.EI).frequency == \
        pytest.approx(m.clamped_frequency, rel=1e-12)
    # 30 elements: converged to 1e-7 and not yet losing digits to conditioning (fem.py)
    # with the hub free the one-mode model is a Ritz bound from above on the FEM's first mode
    w_hub = fem.hub_free_frequencies(p.link, p.actuator.inertia, n_elements=30, n=1)[0]
    assert w_hub <= m.hub_free_frequency < 1.001 * w_hub


def test_eq3_polynomial_is_the_default_and_stiffer():
    poly = FlexibleLinkModel.from_params(P)
    assert P.model.mode_shape == "polynomial" and poly.mode_shape == "polynomial"
    assert dataclasses.asdict(poly.integrals) == dataclasses.asdict(link_integrals(P.link))
    cf = FlexibleLinkModel.from_params(P.replace(CF))
    assert cf.clamped_frequency < poly.clamped_frequency   # Rayleigh: eq. 3 is an upper bound
    assert cf.integrals.phi_L == poly.integrals.phi_L == 2 * P.link.length ** 3
    # the differences the option exists for (docs/model.md)
    assert 0.02 < 1 - cf.Kc / poly.Kc < 0.04
    assert 0.001 < abs(cf.Mtq / poly.Mtq - 1) < 0.005


def test_ritz_mode_satisfies_the_clamp_and_its_foreshortening():
    L = P.link.length
    mode = clamped_free_mode(L, P.link.rho, P.link.tip_mass, P.link.EI)
    assert mode.shape(0.0) == pytest.approx(0.0, abs=1e-15)
    assert mode.phi.deriv()(0.0) == pytest.approx(0.0, abs=1e-12)
    assert mode.shape(L) == pytest.approx(2 * L ** 3, rel=1e-14)
    x = np.linspace(0, L, 4001)
    from scipy.integrate import cumulative_trapezoid
    slope = np.gradient(mode.shape(x), x, edge_order=2)
    g = -0.5 * cumulative_trapezoid(slope ** 2, x, initial=0.0)
    assert np.allclose(mode.foreshortening(x), g, atol=1e-5 * np.abs(g).max())
    xs, ys = link_shape(P.link, 0.05, points=5, mode_shape="clamped_free")
    assert ys[-1] == pytest.approx(0.05 * 2 * L ** 3)
    assert xs[-1] == pytest.approx(P.link.hub_radius + L + mode.foreshortening(L) * 0.05 ** 2)


def test_batch_members_get_their_own_mode():
    p = P.replace(CF)
    link = dataclasses.replace(p.link, tip_mass=np.array([0.0, 0.05, 0.3]))
    I = link_integrals(link, "clamped_free")
    for i, Mt in enumerate((0.0, 0.05, 0.3)):
        one = link_integrals(dataclasses.replace(p.link, tip_mass=Mt), "clamped_free")
        assert I.Kc[i] == pytest.approx(one.Kc, rel=1e-14)
        assert I.Mtq[i] == pytest.approx(one.Mtq, rel=1e-14)


@pytest.mark.parametrize("command", ["step", "min_jerk"])
def test_reference_plant_with_the_ritz_mode_reproduces_the_hardware_plant(command):
    """The hardware-grade plant with one exact clamped-free mode and every extra effect off
    (its own integrator) against the reference plant with model.mode_shape: clamped_free."""
    rate = P.servo.rate
    cmd = (np.full(301, math.pi / 2) if command == "step"
           else min_jerk(math.pi / 2, 2.0, 6.0, rate))
    ref = simulate(P.replace(CF), cmd, 6.0)
    hw = {"modes": 1, "mode_shape": "clamped_free", "mesh_frequency": 0.0, "breakaway": 0.0,
          "current_lag": 0.0, "torque_limit": 0.0, "dac_bits": 0, "cogging_amplitude": 0.0,
          "ripple_amplitude": 0.0, "tilt": 0.0, "delay": 0.0,
          "max_step": P.servo.period / P.model.substeps}
    ours = simulate(P.replace({"model.type": "hardware",
                               **{f"hardware.{k}": v for k, v in hw.items()}}), cmd, 6.0)
    assert np.max(np.abs(ours.theta - ref.theta)) < 1e-9
    assert np.max(np.abs(ours.tip - ref.tip)) < 1e-9 * P.link.length
    poly = simulate(P, cmd, 6.0)   # the shapes differ visibly on the same command
    assert np.max(np.abs(poly.tip - ref.tip)) > 1e-5


def test_bad_mode_shape_is_a_one_line_parameter_error():
    raw = P.to_dict()
    raw["model"]["mode_shape"] = "pinned"
    with pytest.raises(ParameterError, match="mode_shape"):
        params_from_dict(raw)

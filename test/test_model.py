"""Matrices of eq. 3: every integral against quadrature, derived figures, both forms."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexlink_ros.model import (FlexibleLinkModel, SecondOrderModel, foreshortening,
                                link_integrals, link_integrals_quadrature, phi)
from flexlink_ros.params import testbed_params


@pytest.mark.parametrize("r,Mt", [(0.0508, 0.05), (0.0, 0.0), (0.1, 0.3)])
def test_closed_forms_equal_quadrature(r, Mt):
    p = testbed_params().replace({"link.hub_radius": r, "link.tip_mass": Mt})
    closed = dataclasses.asdict(link_integrals(p.link))
    quad = dataclasses.asdict(link_integrals_quadrature(p.link))
    for name in closed:
        assert closed[name] == pytest.approx(quad[name], rel=1e-12, abs=1e-18), name


def test_foreshortening_is_minus_half_integral_of_slope_squared():
    L = 0.4572
    x = np.linspace(0, L, 2001)
    slope = 6 * L * x - 3 * x ** 2
    from scipy.integrate import cumulative_trapezoid
    g_num = -0.5 * cumulative_trapezoid(slope ** 2, x, initial=0.0)
    assert np.allclose(foreshortening(x, L), g_num, atol=1e-6 * abs(g_num).max())
    assert foreshortening(L, L) == pytest.approx(-12 / 5 * L ** 5)
    assert phi(L, L) == pytest.approx(2 * L ** 3)


def test_coupling_includes_hub_radius_in_both_rows():
    p = testbed_params()
    I = link_integrals(p.link)
    no_r = link_integrals(p.replace({"link.hub_radius": 0.0}).link)
    m = FlexibleLinkModel.from_params(p)
    M = m.mass_matrix()
    assert M[0, 1] == M[1, 0] == I.Mtq
    share = 1 - no_r.Mtq / I.Mtq  # the r term the paper's int x phi would drop
    assert 0.10 < share < 0.12


def test_derived_frequencies_and_pencil_eigenvalues():
    m = FlexibleLinkModel.from_params(testbed_params())
    assert m.clamped_frequency == pytest.approx(10.42, abs=0.01)
    assert m.hub_free_frequency == pytest.approx(12.27, abs=0.01)
    from scipy.linalg import eigh
    w2 = eigh(m.stiffness_matrix(), m.mass_matrix(0.0), eigvals_only=True)
    assert np.sqrt(np.abs(w2)) == pytest.approx(m.modal_frequencies(), abs=1e-9)
    assert m.modal_frequencies()[1] == pytest.approx(m.hub_free_frequency, rel=1e-12)
    assert m.Kc > 0  # net centrifugal stiffening


def test_paper_form_has_constant_mass_and_switches():
    p = testbed_params()
    lag = FlexibleLinkModel.from_params(p)
    pap = FlexibleLinkModel.from_params(p.replace({"model.form": "paper"}))
    assert pap.mass_matrix(0.1)[0, 0] == pap.mass_matrix(0.0)[0, 0]
    assert lag.mass_matrix(0.1)[0, 0] == pytest.approx(lag.J - lag.Kc * 0.01)
    off = FlexibleLinkModel.from_params(p.replace({"model.centrifugal_stiffening": False}))
    assert off.Kc == 0.0


def test_second_order_discretisation_is_exact():
    m = SecondOrderModel(4.147, 0.145)
    Phi, Gam = m.discretize(0.02)
    from scipy.signal import cont2discrete
    A, B = m.matrices()
    Ad, Bd, *_ = cont2discrete((A, B[:, None], np.eye(2), np.zeros((2, 1))), 0.02, method="zoh")
    assert np.allclose(Phi, Ad, atol=1e-14) and np.allclose(Gam, Bd[:, 0], atol=1e-14)
    assert abs(m.poles[0]) == pytest.approx(4.147)

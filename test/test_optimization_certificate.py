"""The LP certificate's machinery (flexlink_ros/optimization/certificate.py).

The affine forward-sliding loop is checked against the plant simulator (an independent code
path: event-located stick-slip, its own RK4), the LP against a command whose figures are known,
and the MILP against a command that lies in its class.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.optimization import SlewProblem, optimize
from flexlink_ros.optimization.certificate import (ERROR_TARGET_RAD, ForwardSlidingLoop,
                                                   certificate_lp, effective_command,
                                                   grid_params, linear_design_params, rk4_maps,
                                                   stop_milp)
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import simulate

TARGET = math.pi / 2


@pytest.fixture(scope="module")
def paper():
    """The 2 s paper design (its hub slides forward from break-away to tf)."""
    return optimize(testbed_params(), SlewProblem(), play=False)


def test_rk4_maps_are_one_rk4_step():
    rng = np.random.default_rng(3)
    A, b, x, f, h = rng.normal(size=(4, 4)), rng.normal(size=4), rng.normal(size=4), 0.7, 0.01
    k1 = A @ x + b * f
    k2 = A @ (x + h / 2 * k1) + b * f
    k3 = A @ (x + h / 2 * k2) + b * f
    k4 = A @ (x + h * k3) + b * f
    R, g = rk4_maps(A, b, h)
    np.testing.assert_allclose(R @ x + g * f, x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
                               rtol=0, atol=1e-14)


@pytest.mark.parametrize("errors", [(0.0, 0.0, 0.0), (-0.2, 0.3, 0.2), (0.2, -0.3, -0.2)])
def test_affine_loop_reproduces_the_plant_while_the_hub_slides_forward(paper, errors):
    fe, ce, me = errors
    (p,), _ = grid_params(testbed_params(), [fe], [ce], [me])
    loop = ForwardSlidingLoop([p], 2.0, TARGET, post=0.02)
    band = p.actuator.coulomb / p.servo.kp
    c = effective_command(paper.theta_c[:loop.n], band)
    X = loop.states(c)[0]
    k0 = int(np.flatnonzero(paper.theta_c > band)[0])
    # the class: at rest until the command leaves the band, then sliding forward to tf
    assert np.all(X[k0 * loop.ns + 1: loop.n * loop.ns + 1, 2] > 0)
    res = simulate(p, paper.theta_c, 2.0)
    ticks = np.arange(loop.n + 1) * loop.ns
    for col, sim in ((0, res.theta), (1, res.q), (2, res.theta_dot), (3, res.q_dot)):
        np.testing.assert_allclose(X[ticks, col], sim, rtol=0, atol=1e-9)
    assert res.stick_events == 0 and res.reversals == 0


def test_lp_reproduces_the_command_independent_friction_offset():
    """A hub sliding forward from t = 0 feels -cd as a constant torque whatever the command,
    so on the Coulomb pair theta(tf) differs by a fixed amount: the LP's optimum is half of it."""
    p = testbed_params()
    lin = linear_design_params(p)
    cmd = np.r_[np.linspace(0.03, TARGET, 100), TARGET]   # above both bands from tick 0
    ends = []
    for scale in (0.7, 1.3):
        q = lin.replace({"actuator.coulomb": lin.actuator.coulomb * scale})
        r = simulate(q, cmd, 2.0)
        assert np.all(r.theta_dot[1:] > 0)
        ends.append(r.theta[-1])
    half_spread = abs(ends[0] - ends[1]) / 2
    lp = certificate_lp(p, 2.0, TARGET, 1.0, figures=("hub_error",), start=0,
                        coulomb_errors=(-0.3, 0.3))
    assert lp.bound == pytest.approx(half_spread / ERROR_TARGET_RAD, rel=1e-6)


def test_lp_bound_is_at_most_a_feasible_commands_figure(paper):
    """The paper design lies in the class (start tick = its first sample above the widest
    band): the LP's optimum cannot exceed the paper design's own worst figure."""
    p = testbed_params()
    # six plants on which the paper design's hub slides forward from break-away to tf
    grid = {"frequency_errors": (0.2,), "coulomb_errors": (-0.3, 0.0, 0.3),
            "tip_mass_errors": (-0.2, 0.0)}
    plist, _ = grid_params(p, *grid.values())
    loop = ForwardSlidingLoop(plist, 2.0, TARGET, post=0.02)
    d_max = max(q.actuator.coulomb for q in plist) / p.servo.kp
    start = int(np.flatnonzero(paper.theta_c > d_max)[0])
    errors = []
    for i, q in enumerate(plist):
        band = q.actuator.coulomb / q.servo.kp
        X = loop.states(effective_command(paper.theta_c[:loop.n], band))
        k0 = int(np.flatnonzero(paper.theta_c > band)[0])
        assert np.all(X[i, k0 * loop.ns + 1: loop.n * loop.ns + 1, 2] >= 0)
        errors.append(abs(TARGET - X[i, loop.n * loop.ns, 0]))
    value = max(errors) / ERROR_TARGET_RAD
    peak = float(np.max(np.abs(simulate(linear_design_params(p), paper.theta_c, 2.0).tau[:-1])))
    lp = certificate_lp(p, 2.0, TARGET, peak * (1 + 1e-9), figures=("hub_error",), start=start,
                        **grid)
    assert lp.bound <= value + 1e-7
    assert lp.bound > 0.5   # the pair alone already forces it well above zero


def test_milp_bound_is_at_most_a_feasible_commands_final_error(paper):
    """On the linear plant the paper design slides on to one stop just after tf and stays:
    it is in the MILP's class, so the MILP's optimum is at most its worst final error."""
    p = testbed_params()
    lin = linear_design_params(p)
    finals = []
    for scale in (0.7, 1.3):
        q = lin.replace({"actuator.coulomb": lin.actuator.coulomb * scale})
        r = simulate(q, paper.theta_c, 6.0)
        after = r.t > 2.0 + 1e-9
        assert np.all(r.theta_dot[after] >= 0) and r.stick_events == 1 and r.slip_events == 1
        assert r.t[np.flatnonzero(r.stuck & after)[0]] <= 2.06
        finals.append(abs(TARGET - r.theta[-1]))
    d_max = 1.3 * p.actuator.coulomb / p.servo.kp
    start = int(np.flatnonzero(paper.theta_c > d_max)[0])
    peak = float(np.max(np.abs(simulate(lin, paper.theta_c, 2.0).tau[:-1])))
    m = stop_milp(p, 2.0, TARGET, peak * (1 + 1e-9), start=start, coulomb_errors=(-0.3, 0.3),
                  stop_window=0.06, time_limit=60.0)
    assert m.status.startswith("Optimization terminated successfully")
    assert m.bound <= max(finals) / ERROR_TARGET_RAD + 1e-6

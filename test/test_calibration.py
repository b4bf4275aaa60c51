"""The calibrated testbed reproduces the paper's identified second-order model."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import simulate, step
from flexlink_ros.simulation.batch import simulate_batch


def test_second_order_fit_of_the_90deg_step_gives_the_papers_wn_and_zeta():
    p = testbed_params()
    cmd = step(math.pi / 2, 6.0)
    measured = simulate(p, cmd).theta
    so = p.replace({"model.type": "second_order"})

    def residual(x):
        b = simulate_batch(so, cmd, values={"second_order.wn": [x[0]], "second_order.zeta": [x[1]]})
        return b.theta[0] - measured

    fit = least_squares(residual, [3.0, 0.3])
    wn, zeta = fit.x
    assert wn == pytest.approx(4.147, rel=0.01)
    assert zeta == pytest.approx(0.145, rel=0.03)
    assert np.sqrt(np.mean(fit.fun ** 2)) < 0.05  # rad: the simple model is close, not exact

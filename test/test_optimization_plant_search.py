"""The plant-in-the-loop minimax (flexlink_ros/optimization/plant_search.py).

Its figures are checked against robustness_grid (the comparison table's own measurement, a
separate call path), its steps against the plant they are played on, and its inputs.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.errors import OptimizationError
from flexlink_ros.optimization import SlewProblem, optimize
from flexlink_ros.optimization.insensitivity import robustness_grid
from flexlink_ros.optimization.plant_search import PlantMinimax, grid_plants
from flexlink_ros.optimization.results import plant_params
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation.batch import simulate_batch

TARGET = math.pi / 2


@pytest.fixture(scope="module")
def setup():
    params = plant_params(testbed_params())
    design = optimize(testbed_params(), SlewProblem(), play=False)
    plants, nominal = grid_plants(params, (-0.1, 0.0, 0.1), (-0.3, 0.3), (0.0,))
    return params, design.theta_c, plants, nominal


def test_grid_plants_order_matches_robustness_grid(setup):
    params, theta_c, plants, nominal = setup
    assert len(plants["actuator.coulomb"]) == 6 and nominal == -1
    _, nom = grid_plants(params, (-0.1, 0.0, 0.1), (-0.3, 0.0, 0.3), (0.0,))
    assert nom == 4
    mm = PlantMinimax(params, plants, 1, 2.0, TARGET, 1.0, window=4.0)
    y, _ = mm.run(np.asarray(theta_c)[None, :100])
    g = robustness_grid(testbed_params(), theta_c, TARGET, 2.0,
                        frequency_errors=(-0.1, 0.0, 0.1), coulomb_errors=(-0.3, 0.3),
                        tip_mass_errors=(0.0,))
    P = 6
    tip = np.abs(y[0, :-P]).reshape(P, -1).max(axis=1) * 1.5e-3
    err = y[0, -P:] * math.radians(0.1)
    np.testing.assert_allclose(tip, g.residual_tip_max_m.ravel(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(err, g.final_error_rad.ravel(), rtol=1e-9, atol=1e-12)


def test_steps_lower_the_played_figure_within_the_torque_bound(setup):
    params, theta_c, plants, _ = setup
    peak = float(np.max(np.abs(simulate_batch(params, theta_c, 6.0).tau)))
    bound = 1.3 * peak
    mm = PlantMinimax(params, plants, 1, 2.0, TARGET, bound, window=2.0)
    res = mm.solve(theta_c, iterations=3)
    h = res.score_history
    assert len(h) >= 2 and all(b < a for a, b in zip(h, h[1:]))
    assert res.theta_c.shape == (101,) and res.theta_c[-1] == TARGET
    assert res.peak_torque_nm <= bound * (1 + 1e-4)
    # the reported score is the command's played figure
    y, tau = mm.run(res.theta_c[None, :100])
    assert float(np.max(np.abs(y))) == pytest.approx(res.score, rel=1e-12)
    assert float(np.max(np.abs(tau))) == pytest.approx(res.peak_torque_nm, rel=1e-12)


def test_bad_inputs_are_named(setup):
    params, theta_c, plants, _ = setup
    with pytest.raises(OptimizationError, match="whole number of servo periods"):
        PlantMinimax(params, plants, 0, 2.005, TARGET, 1.0)
    with pytest.raises(OptimizationError, match="nominal = 9"):
        PlantMinimax(params, plants, 9, 2.0, TARGET, 1.0)
    with pytest.raises(OptimizationError, match="same number of values"):
        PlantMinimax(params, {"actuator.coulomb": [0.01, 0.02], "link.tip_mass": [0.05]}, 0,
                     2.0, TARGET, 1.0)
    with pytest.raises(OptimizationError, match="torque_bound"):
        PlantMinimax(params, plants, 0, 2.0, TARGET, -1.0)
    with pytest.raises(OptimizationError, match="at least one finite"):
        PlantMinimax(params, plants, 0, 2.0, TARGET, 1.0, tip_scale=math.inf,
                     error_scale=math.inf)
    mm = PlantMinimax(params, plants, 0, 2.0, TARGET, 1.0)
    with pytest.raises(OptimizationError, match="need 100"):
        mm.solve(theta_c[:50])

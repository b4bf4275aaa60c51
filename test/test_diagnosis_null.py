"""The diagnosis null: what the fitted model with noise in the loop leaves (tests that can fail)."""
from __future__ import annotations

import math

import numpy as np

from flexlink_ros.diagnosis.fitting import Problem
from flexlink_ros.diagnosis.null import (ProbeEffect, loop_noise, prediction_p, replicate,
                                         screening_null, series_statistics, structure_test)
from flexlink_ros.params import testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

P = testbed_params()
NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}


def _problem(truth=P, seed=2, offset=0.0):
    recs = []
    for i, cmd in enumerate((step(math.pi / 2, 4.0), min_jerk(math.pi / 2, 2.0, 4.0))):
        res = simulate(truth.replace({**NOISE, "sensor.seed": 50 * seed + i}), cmd)
        rec = Recording.from_sim(res, name=f"r{i}")
        rec.tip = rec.tip + offset * np.sin(2 * math.pi * 1.3 * rec.t)
        recs.append(rec)
    sigma = {"theta": NOISE["sensor.noise_theta"], "tip": NOISE["sensor.noise_tip"]}
    masks = [np.ones(len(r), bool) for r in recs]
    prob = Problem(recs, ("theta", "tip"), sigma, masks, [np.zeros(len(r), bool) for r in recs])
    prob.theta0 = [0.0] * len(recs)
    return prob, prob.outputs(P, prob.theta0)


def test_loop_noise_covers_every_sensor():
    prob, _ = _problem()
    n = loop_noise(prob, P)
    assert abs(n.theta - 2e-4) < 1e-12 and abs(n.tip - 3e-4) < 1e-12
    assert 0.7 * 2e-3 < n.theta_dot < 1.3 * 2e-3   # estimated from the recorded rate


def test_true_model_is_within_its_null_and_an_added_oscillation_is_not():
    prob, out = _problem()
    null = replicate(prob, P, prob.theta0, out, loop_noise(prob, P), n=12)
    assert len(null) == 12 and null.simulations == 24
    # noise in the loop: the replicas' hub residual is more than the angle noise alone
    ms = [series_statistics(r[0]["theta"] / 2e-4, 50.0)["mean_square"] for r in null.residuals]
    assert np.median(ms) > 1.02
    ok = structure_test(prob, prob.residuals(out), null)
    assert not ok.structured, ok.rows
    bad_prob, bad_out = _problem(offset=1.5e-3)
    bad = structure_test(bad_prob, bad_prob.residuals(bad_out), null)
    assert bad.structured and {r["signal"] for r in bad.structured_series()} == {"tip"}


def test_prediction_p_is_calibrated_on_lognormal_draws():
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(400):
        x = np.exp(rng.normal(size=25))
        hits += prediction_p(float(np.exp(rng.normal())), x) < 0.05
    assert 0.02 < hits / 400 < 0.09


def test_screening_null_pays_for_the_search():
    """More probes searched -> a stricter threshold (the look-elsewhere cost)."""
    rng = np.random.default_rng(3)
    n = 400

    def ll(e):
        return -0.5 * e.size * math.log(float(e @ e) / e.size)
    null = [rng.standard_normal(n) for _ in range(30)]
    few = {"a": (6.0, [ProbeEffect("scale", rng.standard_normal(n)) for _ in range(2)])}
    many = {"a": (6.0, [ProbeEffect("scale", rng.standard_normal(n)) for _ in range(40)])}
    t_few = screening_null(ll, null, few)["threshold"]
    t_many = screening_null(ll, null, many)["threshold"]
    assert t_many < t_few < 6.0

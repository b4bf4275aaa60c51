"""What the likelihood of the finder assumes about the noise: its level, the hub's rest offsets,
the colour of what the loop noise leaves (data.local_difference_noise, data.rest_groups,
null.whitening_filters)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.diagnosis.data import (difference_noise, local_difference_noise, rest_groups,
                                         rest_runs, without_rest_offsets)
from flexlink_ros.diagnosis.fitting import Problem
from flexlink_ros.diagnosis.null import LoopNoise, NullSample, whitening_filters

RATE = 50.0


def test_a_fast_lightly_damped_mode_does_not_pass_for_sensor_noise():
    # a 15 Hz mode at 0.3 % damping rings for seconds after a step; the third difference
    # amplifies it as much as the noise, so a whole-recording estimate counts it as noise
    rng = np.random.default_rng(3)
    sd, n = 3e-5, 301
    t = np.arange(n) / RATE
    w = 2 * math.pi * 15.0
    ringing = 4e-4 * np.exp(-0.003 * w * t) * np.sin(w * t)
    step = ringing + sd * rng.standard_normal(n)
    slews = [sd * rng.standard_normal(n) for _ in range(2)]
    whole = math.sqrt(np.mean([difference_noise(y) ** 2 for y in [step] + slews]))
    local = local_difference_noise([step] + slews, RATE)
    assert whole > 1.5 * sd   # the whole-recording estimate, pooled
    # the median over 1 s windows: a third of the windows ring, which moves it a little
    assert local == pytest.approx(sd, rel=0.2)
    assert local - sd < 0.5 * (whole - sd)


def test_the_local_estimate_of_white_noise_is_unbiased():
    rng = np.random.default_rng(4)
    est = [local_difference_noise([2e-4 * rng.standard_normal(301) for _ in range(3)], RATE)
           for _ in range(40)]
    assert np.mean(est) == pytest.approx(2e-4, rel=0.05)


def test_rest_runs_and_their_offsets_per_fold():
    rng = np.random.default_rng(5)
    sd = 3e-4
    t = np.arange(301) / RATE
    theta = np.where(t < 1.0, t, 1.0) + sd * rng.standard_normal(t.size)   # moves 1 s, rests
    lab = rest_runs(theta, sd, RATE)
    assert np.all(lab[t < 0.9] == -1)
    assert np.all(lab[t > 1.2] == 0)

    class Rec:   # the fields rest_groups reads
        def __init__(self, th):
            self.theta, self.rate = th, RATE
    train = (np.floor(t) % 2 == 0)
    held = ~train
    groups = rest_groups([Rec(theta)], sd, ([train], [held]))[0]
    assert len(groups) == 2
    assert all(np.all(train[g]) for g in groups[:1]) and all(np.all(held[g]) for g in groups[1:])
    r = np.zeros_like(theta)
    r[t >= 1.0] = 5 * sd     # a stop offset: removed separately on each fold's samples
    r[t < 1.0] = 2 * sd      # the move keeps its residual
    out = without_rest_offsets(r, groups)
    assert np.allclose(out[lab >= 0], 0.0)
    assert np.allclose(out[t < 0.9], 2 * sd)


def test_whitening_filters_turn_the_nulls_coloured_residual_into_unit_innovations():
    # an AR(2) resonance (what the rate noise through Kd leaves in the tip) on top of white noise
    rng = np.random.default_rng(6)
    n, sd = 301, 1e-4
    r, th = 0.97, 2 * math.pi * 2.0 / RATE

    def coloured():
        e = rng.standard_normal(n + 200)
        y = np.zeros_like(e)
        for k in range(2, e.size):
            y[k] = 2 * r * math.cos(th) * y[k - 1] - r * r * y[k - 2] + e[k]
        return sd * (y[200:] + rng.standard_normal(n))

    class Rec:
        def __init__(self):
            self.theta, self.rate, self.tip = np.zeros(n), RATE, np.zeros(n)
            self.name = "rec"
    mask = np.ones(n, bool)
    mask[0] = False
    problem = Problem([Rec()], ("tip",), {"tip": sd}, [mask], [np.zeros(n, bool)])
    null = NullSample([[{"tip": coloured()}] for _ in range(24)], LoopNoise(0.0, 0.0, sd))
    filters = whitening_filters(problem, null)
    assert set(filters) == {(0, "tip")}
    problem.whiten = filters
    z = problem.normalised(0, "tip", coloured())[10:]
    assert np.mean(z * z) == pytest.approx(1.0, rel=0.25)
    rho1 = float(z[1:] @ z[:-1]) / float(z @ z)
    assert abs(rho1) < 0.15
    raw = coloured()[10:] / sd
    assert float(raw[1:] @ raw[:-1]) / float(raw @ raw) > 0.5


def test_the_likelihood_options_run_the_whole_diagnosis_and_still_name_coulomb_friction():
    from flexlink_ros.diagnosis import diagnose
    from flexlink_ros.params import testbed_params
    from flexlink_ros.recording import Recording
    from flexlink_ros.simulation import min_jerk, simulate, step
    P = testbed_params()
    noise = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}
    recs = []
    for i, (name, cmd) in enumerate([("step90", step(math.pi / 2, 5.0)),
                                     ("minjerk90", min_jerk(math.pi / 2, 2.0, 5.0))]):
        res = simulate(P.replace({**noise, "sensor.seed": 500 + i}), cmd)
        recs.append(Recording.from_sim(res, name=name))
    rep = diagnose(P.replace({"actuator.coulomb": 0.0}), recs, candidates=["coulomb_friction"],
                   n_null=6, n_bootstrap=0, local_noise=True, rest_offsets=True, whiten=True)
    assert [f["effect"] for f in rep.findings] == ["coulomb_friction"]
    cd = rep.findings[0]["parameters"]["actuator.coulomb"]
    assert cd == pytest.approx(P.actuator.coulomb, rel=0.1)

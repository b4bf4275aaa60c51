"""The explained-share rule and its null check (core.heldout_against_null).

The share divides what a candidate removes from the held-out mean square by the excess over
the noise level; when the data are quieter than the current model's own null (the noise levels
too large for them), that excess is not measured and the rule does not apply.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.diagnosis import Diagnosis, DiagnosisSettings
from flexlink_ros.diagnosis import core
from flexlink_ros.diagnosis.data import difference_noise
from flexlink_ros.diagnosis.fitting import Problem
from flexlink_ros.diagnosis.null import ALPHA, LoopNoise, NullSample, prediction_p
from flexlink_ros.params import testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

RATE = 50.0
N = 301


class _Rec:
    def __init__(self, name):
        self.theta, self.rate, self.tip = np.zeros(N), RATE, np.zeros(N)
        self.name = name


def _problem(sigma_tip: float, n_rec: int = 3) -> Problem:
    t = np.arange(N) / RATE
    held = (np.floor(t).astype(int) % 2) == 1
    train = ~held
    train[0] = held[0] = False
    return Problem([_Rec(f"r{i}") for i in range(n_rec)], ("tip",), {"tip": sigma_tip},
                   [train] * n_rec, [held] * n_rec)


def _null(rng, sd: float, n_rec: int = 3, n: int = 24) -> NullSample:
    return NullSample([[{"tip": sd * rng.standard_normal(N)} for _ in range(n_rec)]
                       for _ in range(n)], LoopNoise(0.0, 0.0, sd))


def test_the_lower_tail_is_calibrated_and_complements_the_upper():
    rng = np.random.default_rng(11)
    hits, trials = 0, 2000
    for _ in range(trials):
        x = np.exp(rng.normal(size=24))
        v = float(np.exp(rng.normal()))
        lo, up = prediction_p(v, x, tail="lower"), prediction_p(v, x)
        assert lo + up == pytest.approx(1.0, abs=1e-12)
        hits += lo < 0.05
    assert hits / trials == pytest.approx(0.05, abs=0.015)
    with pytest.raises(ValueError, match="tail must be 'upper' or 'lower'"):
        prediction_p(1.0, [1.0, 2.0, 3.0], tail="both")


def test_the_share_applies_when_the_data_are_as_loud_as_the_null_or_louder():
    rng = np.random.default_rng(12)
    sd = 1e-4
    pb = _problem(sd)
    for data_sd in (sd, 1.5 * sd):
        res = [{"tip": data_sd * rng.standard_normal(N)} for _ in range(3)]
        out = core.heldout_against_null(pb, res, _null(rng, sd), ALPHA)
        assert out["share_applies"], data_sd
        assert out["heldout_mean_square"]["all"] == pytest.approx((data_sd / sd) ** 2, rel=0.2)
        assert out["null_heldout_mean_square_median"]["tip"] == pytest.approx(1.0, rel=0.1)


def test_a_fast_ringing_taken_for_noise_makes_the_data_quieter_than_the_null():
    # the mechanism of the hardware suite's s2 second_mode: a 15 Hz mode at 0.3 % damping rings
    # after the step, the third difference counts it as noise (the estimate pooled over the
    # recordings is inflated), and the null puts that inflated level into the loop; the model
    # lacking the mode leaves the data's white part plus the ringing, below what the null leaves
    rng = np.random.default_rng(13)
    sd = 3e-5
    t = np.arange(N) / RATE
    w = 2 * math.pi * 15.0
    ringing = 1.2e-3 * np.exp(-0.003 * w * t) * np.sin(w * t)
    data = [ringing + sd * rng.standard_normal(N)] + [sd * rng.standard_normal(N)
                                                       for _ in range(2)]
    sigma = math.sqrt(np.mean([difference_noise(y) ** 2 for y in data]))
    assert sigma > 1.5 * sd
    pb = _problem(sigma)
    out = core.heldout_against_null(pb, [{"tip": y} for y in data], _null(rng, sigma), ALPHA)
    assert out["heldout_mean_square"]["all"] < 1.0
    assert out["heldout_below_null_p"] < ALPHA
    assert not out["share_applies"]
    # without the ringing the same recordings are as loud as their null
    quiet = [sd * rng.standard_normal(N) for _ in range(3)]
    sigma_q = math.sqrt(np.mean([difference_noise(y) ** 2 for y in quiet]))
    out_q = core.heldout_against_null(_problem(sigma_q), [{"tip": y} for y in quiet],
                                      _null(rng, sigma_q), ALPHA)
    assert out_q["share_applies"]


def test_without_replicas_the_share_always_applies():
    pb = _problem(1e-4)
    out = core.heldout_against_null(pb, [{"tip": np.zeros(N)} for _ in range(3)],
                                    NullSample([], LoopNoise(0.0, 0.0, 1e-4)), ALPHA)
    assert out["share_applies"] and out["heldout_below_null_p"] is None


# -- the rule inside a round of the selection ------------------------------------------------

P = testbed_params()
NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}
QUICK = {"candidates": ["coulomb_friction"], "n_null": 6, "n_bootstrap": 0, "max_effects": 1}


@pytest.fixture(scope="module")
def coulomb_case():
    out = []
    for i, (name, cmd) in enumerate([("step90", step(math.pi / 2, 4.0)),
                                     ("minjerk90", min_jerk(math.pi / 2, 2.0, 4.0))]):
        res = simulate(P.replace({**NOISE, "sensor.seed": 300 + i}), cmd)
        out.append(Recording.from_sim(res, name=name))
    return P.replace({"actuator.coulomb": 0.0}), out


@pytest.mark.parametrize("applies", [True, False])
def test_a_small_share_stops_a_candidate_only_where_the_share_applies(coulomb_case, monkeypatch,
                                                                      applies):
    """The hidden Coulomb friction pays for itself on BIC and held-out; told that it explains
    only 10 % of the excess it is refused where the share applies and accepted where the
    round's null says the data show no excess to take a share of."""
    nominal, recs = coulomb_case
    real = core.heldout_against_null

    def forced(*args, **kw):
        out = real(*args, **kw)
        out["share_applies"] = applies
        return out

    monkeypatch.setattr(core, "heldout_against_null", forced)
    monkeypatch.setattr(core, "_explained_share", lambda problem, new, old: 0.1)
    d = Diagnosis(nominal, recs, DiagnosisSettings(**QUICK))
    rnd = d.select_round()
    row = next(r for r in rnd.refitted if r.name == "coulomb_friction")
    assert row.delta_bic < rnd.threshold and row.heldout_improvement > 0.002
    assert row.explained_share == 0.1
    assert rnd.null["share_applies"] is applies
    assert rnd.accepted == (None if applies else "coulomb_friction")


def test_the_round_reports_its_held_out_check(coulomb_case):
    nominal, recs = coulomb_case
    d = Diagnosis(nominal, recs, DiagnosisSettings(**QUICK))
    rnd = d.select_round()
    null = rnd.null
    for key in ("heldout_mean_square", "null_heldout_mean_square_median",
                "heldout_below_null_p", "share_applies"):
        assert key in null, key
    assert set(null["heldout_mean_square"]) == {"all", "theta", "tip"}
    # the nominal without its friction is far beyond its null on the held-out samples
    assert null["heldout_mean_square"]["all"] > null["null_heldout_mean_square_median"]["all"]
    assert null["share_applies"] and rnd.accepted == "coulomb_friction"

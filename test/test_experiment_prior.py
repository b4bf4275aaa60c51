"""Experiment design after recordings already made: the joint criterion and the magnitudes
those recordings leave undecided."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.experiment import (ExperimentError, ExperimentProblem, Hypothesis, chirp,
                                     default_hypotheses, design_experiment,
                                     scaled_effect_values, standard_commands,
                                     undetected_hypotheses, undetected_level)
from flexlink_ros.experiment.design import ExperimentDesign
from flexlink_ros.params import testbed_params

DURATION = 2.0
NOISE = {"theta": 3e-4, "tip": 2e-4}


def _prior():
    return list(standard_commands(DURATION, 50.0).values())


def test_scaled_effect_values_scale_the_magnitude_only():
    P = testbed_params()
    cd = P.actuator.coulomb
    v = scaled_effect_values(P, "stiction", {"effects.stiction.breakaway": 1.2 * cd}, 0.5)
    assert v["effects.stiction.breakaway"] == pytest.approx(1.1 * cd)   # the excess halves
    v = scaled_effect_values(P, "second_mode", {"effects.second_mode.frequency": 75.0,
                                                "effects.second_mode.coupling": 0.08}, 0.25)
    assert v == {"effects.second_mode.frequency": 75.0, "effects.second_mode.coupling": 0.02}
    assert scaled_effect_values(P, "flexible_mode", {"model.type": "flexible"}, 2.0) is None


def test_prior_recordings_only_add_discrimination():
    # the nuisance refit over all recordings can absorb less than over any one of them
    hyps = default_hypotheses(testbed_params(), ["gravity", "input_delay"])
    prob = ExperimentProblem(duration=DURATION)
    cmd = chirp(0.3, DURATION, 50.0)
    alone = ExperimentDesign(hyps, NOISE, prob).score("chirp", cmd).distances
    joint_des = ExperimentDesign(hyps, NOISE, prob, prior=_prior())
    before = dict(zip(alone, joint_des.prior_distances()))
    joint = joint_des.score("chirp", cmd).distances
    for pair, d in joint.items():
        assert d >= alone[pair] * (1 - 1e-9) and d >= before[pair] * (1 - 1e-9)
        assert d > 0


def test_undetected_hypotheses_sit_at_the_finders_detection_level():
    hyps = default_hypotheses(testbed_params(), ["gravity", "input_delay"])
    prob = ExperimentProblem(duration=DURATION)
    prior = _prior()
    out, info = undetected_hypotheses(hyps, NOISE, prob, prior)
    level = undetected_level(len(prior) * (int(DURATION * 50) + 1) * 2)
    assert info["level"] == pytest.approx(level)
    assert [h.name for h in out] == [h.name for h in hyps]
    for h in out[1:]:
        row = info["hypotheses"][h.name]
        assert abs(math.log(row["prior_distance"] / level)) < 0.3
        # the prior recordings' D of the rescaled hypothesis is what was reported
        d = ExperimentDesign([out[0], h], NOISE, prob, prior=prior).prior_distances()[0]
        assert d == pytest.approx(row["prior_distance"], rel=1e-6)
    with pytest.raises(ExperimentError, match="prior"):
        undetected_hypotheses(hyps, NOISE, prob, [])


def test_design_after_prior_beats_the_comparisons_given_the_same_prior():
    hyps = default_hypotheses(testbed_params(), ["stiction", "gravity"])
    prob = ExperimentProblem(duration=DURATION, intervals=4, max_iterations=2)
    r = design_experiment(hyps, NOISE, prob, prior=_prior())
    assert r.extra["prior_recordings"] == len(_prior()) == 2   # step and 45 deg move
    best = max(c.criterion for c in r.comparisons if c.feasible)
    assert r.score.criterion >= best and r.score.feasible
    assert np.max(np.abs(r.theta_c)) <= r.travel + 1e-12


def test_a_family_scores_the_mean_distance_of_its_shapes():
    P = testbed_params()
    fam = default_hypotheses(P, ["cogging"], families=True)
    assert len(fam[1].alternatives) == 7
    prob = ExperimentProblem(duration=DURATION)
    cmd = chirp(0.3, DURATION, 50.0)
    d_fam = ExperimentDesign(fam, NOISE, prob).score("c", cmd).min_distance
    members = [Hypothesis(fam[1].name, fam[1].params, "cogging", fam[1].values)] \
        + fam[1].alternatives   # the first member alone, without its family
    d_each = [ExperimentDesign([fam[0], m], NOISE, prob).score("c", cmd).min_distance
              for m in members]
    assert d_fam == pytest.approx(float(np.mean(d_each)), rel=1e-9)
    assert fam[1].as_dict()["alternatives"][0]["effects.cogging.cycles_per_rev"] == 6


def test_cli_after_standard_designs_past_the_standard_recordings(tmp_path, capsys):
    from flexlink_ros.cli.main import main
    out = tmp_path / "design.json"
    rc = main(["experiment", "--effects", "gravity", "--duration", "2", "--intervals", "4",
               "--max-iterations", "1", "--after-standard", "--json", str(out)])
    assert rc == 0
    import json
    d = json.loads(out.read_text())
    assert d["prior_recordings"] >= 2 and "nominal|gravity" in d["prior_distances"]
    assert d["criterion"]["distances"]["nominal|gravity"] >= \
        d["prior_distances"]["nominal|gravity"] * (1 - 1e-9)
    level = d["undecided_magnitudes"]["level"]
    assert abs(math.log(d["undecided_magnitudes"]["hypotheses"]["gravity"]["prior_distance"]
                        / level)) < 0.3
    assert "--after-standard" in d["command"] and "undecided" in capsys.readouterr().out
    rc = main(["experiment", "--criterion", "d-optimal", "--parameters", "actuator.viscous",
               "--after-standard", "--json", str(tmp_path / "e.json")])
    assert rc == 2 and "--after-standard" in capsys.readouterr().err
    assert not (tmp_path / "e.json").exists()

"""Detection against a reference model: the mode shape once a second mode is in the model
(conditional_hypotheses; the reference's refitted fields projected out with the nuisance)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.experiment import (CONDITIONAL, ExperimentError, ExperimentProblem, Hypothesis,
                                     conditional_hypotheses, default_hypotheses,
                                     magnitude_prior)
from flexlink_ros.experiment.design import ExperimentDesign
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import min_jerk

DURATION = 2.0
NOISE = {"theta": 3e-4, "tip": 2e-4}
#: a low acceptance level: one short command without prior recordings is then near it, so the
#: detection probabilities are neither 0 nor 1
PROBLEM = ExperimentProblem(duration=DURATION, intervals=4, max_iterations=1,
                            criterion="detection", detection_factor=0.02)


def _command():
    return min_jerk(math.pi / 4, 0.6, DURATION, 50.0)


def test_the_second_mode_brings_the_mode_shape_against_it():
    hyps = default_hypotheses(testbed_params(), ["second_mode", "input_delay"], families=True)
    out = conditional_hypotheses(hyps)
    assert [h.name for h in out] == ["nominal", "second_mode", "input_delay",
                                     "mode_shape|second_mode"]
    cond = out[-1]
    assert cond.effect == "mode_shape"
    assert cond.params.model.mode_shape == "clamped_free"
    assert cond.params.effects["second_mode"] == hyps[1].params.effects["second_mode"]
    assert cond.reference.name == "second_mode" and not cond.reference.alternatives
    assert cond.reference.params.model.mode_shape != "clamped_free"
    assert cond.refit == CONDITIONAL["second_mode"][2]
    assert cond.as_dict()["reference"] == "second_mode"
    # once only, and not when the base has the shape already or there is no second mode
    assert len(conditional_hypotheses(out)) == len(out)
    shaped = testbed_params().replace({"model.type": "flexible",
                                       "model.mode_shape": "clamped_free"})
    assert len(conditional_hypotheses(default_hypotheses(shaped, ["second_mode"]))) == 2
    assert len(conditional_hypotheses(default_hypotheses(testbed_params(),
                                                         ["input_delay"]))) == 2
    # no magnitude of its own: the magnitude prior keeps it as given
    assert magnitude_prior(out)[-1] is cond


def test_detection_against_the_reference_changes_the_criterion():
    hyps = default_hypotheses(testbed_params(), ["second_mode"])
    plain = ExperimentDesign(hyps, NOISE, PROBLEM)
    both = ExperimentDesign(conditional_hypotheses(hyps), NOISE, PROBLEM)
    assert both.pairs == [(0, 1), (1, 2)]
    a, b = plain.score("c", _command()), both.score("c", _command())
    assert set(b.detection) == {"second_mode", "mode_shape|second_mode"}
    assert b.detection["second_mode"] == pytest.approx(a.detection["second_mode"])
    # the criterion is the mean over the two families now
    assert b.criterion == pytest.approx(np.mean(list(b.detection.values())))
    assert 0.01 < b.detection["mode_shape|second_mode"] < 0.99
    assert b.criterion != pytest.approx(a.criterion, rel=1e-3)
    # the conditional D is against the second mode (not the base), refitted: no more than
    # the mode shape's distance to the second-mode model without the refit
    no_refit = ExperimentDesign(
        [hyps[0], hyps[1], Hypothesis("ms", conditional_hypotheses(hyps)[-1].params,
                                      "mode_shape", reference=hyps[1])], NOISE, PROBLEM)
    d_refit = b.distances["second_mode|mode_shape|second_mode"]
    d_plain = no_refit.score("c", _command()).distances["second_mode|ms"]
    assert 0 < d_refit <= d_plain * (1 + 1e-9)


def test_a_difference_along_a_refitted_field_is_projected_out():
    hyps = default_hypotheses(testbed_params(), ["second_mode"])
    ref = hyps[1]
    c = ref.params.effects["second_mode"]["coupling"]
    moved = ref.params.replace({"effects.second_mode.coupling": c * 1.002})
    free = ExperimentDesign([hyps[0], ref, Hypothesis("moved", moved, "second_mode",
                                                      reference=ref)], NOISE, PROBLEM)
    held = ExperimentDesign([hyps[0], ref, Hypothesis(
        "moved", moved, "second_mode", reference=ref,
        refit=("effects.second_mode.coupling",))], NOISE, PROBLEM)
    d_free = free.score("c", _command()).distances["second_mode|moved"]
    d_held = held.score("c", _command()).distances["second_mode|moved"]
    assert d_free > 0
    assert d_held < 1e-3 * d_free


def test_a_reference_needs_the_detection_criterion():
    hyps = conditional_hypotheses(default_hypotheses(testbed_params(), ["second_mode"]))
    with pytest.raises(ExperimentError, match="detection criterion"):
        ExperimentDesign(hyps, NOISE, ExperimentProblem(duration=DURATION, intervals=4))


def test_a_higher_level_of_its_own_lowers_its_detection_only():
    hyps = default_hypotheses(testbed_params(), ["second_mode"])
    at1 = ExperimentDesign(conditional_hypotheses(hyps), NOISE, PROBLEM).score("c", _command())
    at4 = ExperimentDesign(conditional_hypotheses(hyps, level_factor=4.0), NOISE,
                           PROBLEM).score("c", _command())
    assert at4.detection["second_mode"] == pytest.approx(at1.detection["second_mode"])
    assert at4.detection["mode_shape|second_mode"] < at1.detection["mode_shape|second_mode"]
    assert at4.distances == pytest.approx(at1.distances)

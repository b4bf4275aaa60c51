"""Experiment design by expected detection: structured starts, the magnitude prior and the
detection criterion (the expected share of effects the finder would name)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.special import ndtr

from flexlink_ros.experiment import (ExperimentError, ExperimentProblem, Hypothesis, chirp,
                                     default_hypotheses, design_experiment, magnitude_prior,
                                     primitive_commands, scaled_effect_values,
                                     standard_commands, undetected_level)
from flexlink_ros.experiment.design import PRIMITIVES, PRIOR_SCALES, ExperimentDesign
from flexlink_ros.params import testbed_params

DURATION = 2.0
NOISE = {"theta": 3e-4, "tip": 2e-4}


def test_primitives_start_at_rest_within_the_travel():
    travel = 0.5
    cmds = primitive_commands(DURATION, 50.0, travel)
    assert len(cmds) == len(PRIMITIVES)
    for name, c in cmds.items():
        assert c.shape == (int(DURATION * 50) + 1,), name
        assert c[0] == pytest.approx(0.0, abs=1e-12), name
        assert np.max(np.abs(c)) <= travel * (1 + 1e-12), name
        # continuous where two halves meet: no jump larger than a 25 Hz sine's step
        assert np.max(np.abs(np.diff(c))) < 2 * math.pi * 25 / 50 * travel, name
    assert np.min(cmds["reverse_move"]) == pytest.approx(-travel)


def test_magnitude_prior_repeats_every_shape_at_every_factor():
    P = testbed_params()
    hyps = default_hypotheses(P, ["cogging", "input_delay"], families=True)
    fam = magnitude_prior(hyps)
    assert fam[0] is hyps[0]
    cog = fam[1]
    n_shapes = 1 + len(hyps[1].alternatives)
    members = [cog] + cog.alternatives
    assert len(members) == n_shapes * len(PRIOR_SCALES)
    amps = sorted({m.values["effects.cogging.amplitude"] for m in members})
    base_amp = hyps[1].values["effects.cogging.amplitude"]
    assert amps == pytest.approx([s * base_amp for s in sorted(PRIOR_SCALES)])
    delays = [m.values["effects.input_delay.delay"] for m in [fam[2]] + fam[2].alternatives]
    assert delays == pytest.approx([s * 1e-3 for s in PRIOR_SCALES])
    # a structural effect has no magnitude: kept as it is
    assert scaled_effect_values(P, "flexible_mode", {"model.type": "flexible"}, 2.0) is None


def test_detection_probability_is_the_mean_over_members_of_the_normal_tail():
    # tilts of 8 and 12 mrad: D about the detection level, so P is neither 0 nor 1
    hyps = magnitude_prior(default_hypotheses(testbed_params(), ["gravity"]), (8.0, 12.0))
    prob = ExperimentProblem(duration=DURATION, criterion="detection")
    cmd = chirp(0.3, DURATION, 50.0)
    des = ExperimentDesign(hyps, NOISE, prob)
    assert des.pairs == [(0, 1)]
    level = prob.detection_factor * undetected_level((DURATION * 50 + 1) * 2)
    assert des.detection_level == pytest.approx(level)
    score = des.score("chirp", cmd)
    # the same from D of each member alone (discrimination criterion, points)
    d_each = []
    for m in [hyps[1]] + hyps[1].alternatives:
        point = Hypothesis(m.name, m.params, m.effect, m.values)   # no alternatives
        one = ExperimentDesign([hyps[0], point], NOISE, ExperimentProblem(duration=DURATION))
        d_each.append(one.score("chirp", cmd).min_distance)
    p = np.mean([ndtr((d - level) / (2 * math.sqrt(d))) for d in d_each])
    assert score.criterion == pytest.approx(p, rel=1e-6)
    assert score.detection["gravity"] == pytest.approx(p, rel=1e-6)
    assert score.distances["nominal|gravity"] == pytest.approx(np.mean(d_each), rel=1e-6)
    assert 0.01 < score.criterion < 0.99


def test_detection_grows_with_the_effect():
    P = testbed_params()
    cmd = chirp(0.3, DURATION, 50.0)
    prob = ExperimentProblem(duration=DURATION, criterion="detection")
    small, big = (magnitude_prior(default_hypotheses(P, ["input_delay"]), (s,))
                  for s in (0.3, 3.0))
    p_small = ExperimentDesign(small, NOISE, prob).score("c", cmd).criterion
    p_big = ExperimentDesign(big, NOISE, prob).score("c", cmd).criterion
    assert p_big > p_small


def test_detection_design_after_prior_within_limits_and_not_worse_than_its_starts():
    P = testbed_params()
    prior = list(standard_commands(DURATION, 50.0).values())
    hyps = magnitude_prior(default_hypotheses(P, ["second_mode", "gravity"]))
    prob = ExperimentProblem(duration=DURATION, intervals=4, max_iterations=1,
                             criterion="detection")
    res = design_experiment(hyps, NOISE, prob, prior=prior)
    assert res.score.feasible
    assert res.score.peak_torque <= res.torque_limit * (1 + 1e-9)
    assert res.score.peak_tip <= res.tip_limit * (1 + 1e-9)
    starts = [c.criterion for c in res.comparisons if c.feasible] + \
        list(res.extra["primitives"].values())
    assert res.score.criterion >= max(starts) - 1e-9
    assert set(res.score.detection) == {"second_mode", "gravity"}
    d = res.as_dict()
    assert d["criterion"]["detection_probability"] == res.score.detection
    assert d["detection_level"] == pytest.approx(res.extra["detection_level"])


def test_detection_factor_must_be_positive():
    with pytest.raises(ExperimentError, match="detection_factor"):
        ExperimentProblem(detection_factor=0.0).check()


def test_cli_detection_after_standard(tmp_path, capsys):
    from flexlink_ros.cli.main import main
    out = tmp_path / "design.json"
    rc = main(["experiment", "--criterion", "detection", "--effects", "gravity,second_mode",
               "--duration", "2", "--intervals", "4", "--max-iterations", "1",
               "--after-standard", "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["criterion_name"] == "detection"
    assert set(d["criterion"]["detection_probability"]) == {"gravity", "second_mode"}
    # every effect a family over the magnitude prior
    hyp = {h["name"]: h for h in d["hypotheses"]}
    assert len(hyp["gravity"]["alternatives"]) == len(PRIOR_SCALES) - 1
    assert "--criterion detection" in d["command"] and "--parameters" not in d["command"]
    assert "expected detection" in capsys.readouterr().out


def test_loop_noise_is_the_mean_over_noisy_commands():
    from flexlink_ros.simulation.batch import simulate_batch
    hyps = default_hypotheses(testbed_params(), ["stiction"])
    cmd = chirp(0.2, DURATION, 50.0)
    prob = ExperimentProblem(duration=DURATION, loop_noise_draws=3, nuisance=False)
    des = ExperimentDesign(hyps, {**NOISE, "theta_dot": 3e-3}, prob)
    Y, S, tau, _ = des._simulate(cmd[None])
    e = des._loop_noise
    assert e.shape == (3, cmd.size) and np.all(e[:, 0] == 0.0)
    # the PD law's noise as a command perturbation: sigma^2 = s_theta^2 + (Kd/Kp s_rate)^2
    kp, kd = hyps[0].params.servo.kp, hyps[0].params.servo.kd
    sd = math.hypot(NOISE["theta"], kd / kp * 3e-3)
    assert np.std(e[:, 1:]) == pytest.approx(sd, rel=0.1)
    r = simulate_batch(hyps[1].params, cmd[None] + e, DURATION)
    want = np.mean(r.theta, axis=0) / NOISE["theta"]
    assert Y[1, 0, :cmd.size] == pytest.approx(want, rel=1e-9, abs=1e-9)
    # the peaks: over every hypothesis and draw
    assert tau[0] >= float(np.max(np.abs(r.tau))) * (1 - 1e-12)
    with pytest.raises(ExperimentError, match="loop_noise_draws"):
        ExperimentProblem(loop_noise_draws=-1).check()

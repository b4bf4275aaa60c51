"""Recordings already made, from bags: `flexlink experiment --prior-bags`, the shared
prepare_hypotheses, and the main job's choice of criterion (--experiment-criterion)."""
from __future__ import annotations

import json
import math

import numpy as np

import pytest

from flexlink_ros.experiment import (ExperimentError, ExperimentProblem, default_hypotheses,
                                     prepare_hypotheses, prior_commands)
from flexlink_ros.params import testbed_params


def _bag(path, theta0: float = 0.2, duration: float = 2.0):
    from flexlink_ros.bags import write_bag_from_sim
    from flexlink_ros.simulation import min_jerk, simulate
    P = testbed_params()
    cmd = theta0 + min_jerk(math.pi / 4, 1.5, duration, P.servo.rate)
    return write_bag_from_sim(simulate(P, cmd, duration), path, P), cmd


def test_prior_commands_of_bags_start_at_zero_and_check_the_rate(tmp_path):
    bag, cmd = _bag(tmp_path / "b")
    (c,) = prior_commands([str(bag)], 50.0)
    assert c == pytest.approx(cmd - cmd[0], abs=1e-9)
    with pytest.raises(ExperimentError, match="recorded at 50 Hz"):
        prior_commands([str(bag)], 100.0)
    with pytest.raises(ExperimentError, match="--prior-bags .*nope"):
        prior_commands([str(tmp_path / "nope")], 50.0)


def test_prepare_hypotheses_undecided_magnitudes_and_the_prior_family(tmp_path):
    P = testbed_params()
    bag, _ = _bag(tmp_path / "b")
    prior = prior_commands([str(bag)], P.servo.rate)
    hyps = default_hypotheses(P, ["gravity"])
    noise = {"theta": 3e-4, "tip": 2e-4}
    prob = ExperimentProblem(duration=2.0, intervals=4, max_iterations=1,
                             criterion="detection")
    out, undecided = prepare_hypotheses(hyps, noise, prob, prior, from_report=False)
    assert undecided is not None and "gravity" in undecided["hypotheses"]
    assert len(out[1].alternatives) == 2                  # the 3 factors of the prior
    # a report's candidates keep their own magnitudes; d-optimal takes no prior
    out, undecided = prepare_hypotheses(hyps, noise, prob, prior, from_report=True)
    tilts = [m.values["effects.gravity.tilt"] for m in [out[1], *out[1].alternatives]]
    assert undecided is None and tilts == pytest.approx(
        [f * hyps[1].values["effects.gravity.tilt"] for f in (0.6, 0.85, 1.2)])
    with pytest.raises(ExperimentError, match="discrimination or detection"):
        prepare_hypotheses(hyps, noise, ExperimentProblem(criterion="d-optimal",
                                                          parameters=("actuator.viscous",)),
                           prior, False)


def test_cli_prior_bags(tmp_path, capsys):
    from flexlink_ros.cli.main import main
    bag, _ = _bag(tmp_path / "b")
    out = tmp_path / "design.json"
    rc = main(["experiment", "--effects", "gravity", "--duration", "2", "--intervals", "4",
               "--max-iterations", "1", "--criterion", "detection", "--prior-bags", str(bag),
               "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["prior_recordings"] == 1 and "nominal|gravity" in d["prior_distances"]
    assert "gravity" in d["undecided_magnitudes"]["hypotheses"]
    assert "gravity" in d["criterion"]["detection_probability"]
    assert "--prior-bags" in d["command"]
    capsys.readouterr()
    for extra, what in ((["--prior-bags", str(tmp_path / "nope")], "nope"),
                        (["--criterion", "d-optimal", "--parameters", "actuator.viscous",
                          "--prior-bags", str(bag)], "--prior-bags")):
        rc = main(["experiment", "--effects", "gravity", "--duration", "2", *extra,
                   "--json", str(tmp_path / "e.json")])
        err = capsys.readouterr().err
        assert rc == 2 and what in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "e.json").exists()


def _report(verdict="missing_physics", last=()):
    rows = [{"effect": e, "applicable": True, "round": 1, "accepted": False,
             "screened_delta_bic": dbic, "delta_bic": None} for e, dbic in last]
    return {"verdict": verdict, "candidates": rows, "findings": []}


def test_main_job_experiment_criterion():
    from flexlink_ros.workflow.main_job import JobOptions, experiment_plan
    from flexlink_ros.errors import ParameterError
    clear = {"identifiable": {"a": True}, "relative_stderr": {"a": 0.01}}
    weak = {"identifiable": {"a": False}, "relative_stderr": {"a": 0.5}}
    ambiguous = _report(last=[("stiction", -4.0)])
    assert experiment_plan("auto", ambiguous, clear, "detection")[0] == "detection"
    assert experiment_plan("auto", _report(), clear, "detection") is None   # nothing open
    assert experiment_plan("always", _report(), clear, "detection")[0] == "detection"
    assert experiment_plan("never", ambiguous, weak, "detection") is None
    crit, why = experiment_plan("auto", ambiguous, clear, "d-optimal")
    assert crit is None and "d-optimal" in why
    assert experiment_plan("auto", ambiguous, weak, "d-optimal")[0] == "d-optimal"
    assert experiment_plan("auto", ambiguous, weak)[0] == "discrimination"
    with pytest.raises(ParameterError, match="--experiment-criterion"):
        JobOptions(out=None, experiment_criterion="bogus").check()


def test_magnitude_prior_of_a_report_candidate_named_by_its_excess():
    """A report's stiction candidate names the excess over the sliding level (the finder's
    parameter): the magnitude prior scales that excess."""
    from flexlink_ros.experiment import Hypothesis, magnitude_prior, scaled_effect_values
    from flexlink_ros.diagnosis.candidates import apply_values
    P = testbed_params()
    v = {"effects.stiction.excess": 0.004}
    assert scaled_effect_values(P, "stiction", v, 0.5) == {"effects.stiction.excess": 0.002}
    assert scaled_effect_values(P, "stiction", {"effects.stiction.other": 1.0}, 0.5) is None
    fam = magnitude_prior([Hypothesis("nominal", P),
                           Hypothesis("stiction", apply_values(P, v), "stiction", v)])
    levels = [m.params.effects["stiction"]["breakaway"] - m.params.actuator.coulomb
              for m in [fam[1], *fam[1].alternatives]]
    assert levels == pytest.approx([0.6 * 0.004, 0.85 * 0.004, 1.2 * 0.004])


def test_a_detection_design_stays_within_the_players_command_rate():
    """The 5 to 25 Hz structured starts at full travel exceed the player's rate bound
    (2 pi 25 Hz x 1.57 rad = 247 rad/s): the design and every feasible start keep within
    it, so the player node accepts what the service publishes."""
    from flexlink_ros.contract import MAX_COMMAND_RATE
    from flexlink_ros.experiment import design_experiment, primitive_commands
    from flexlink_ros.loop.cores import check_trajectory, trajectory_from_samples
    P = testbed_params()
    prob = ExperimentProblem(duration=2.0, intervals=4, max_iterations=1,
                             criterion="detection", tip_limit=0.5, torque_limit=5.0)
    fast = primitive_commands(2.0, P.servo.rate, prob.travel)["hf_chirp"]
    assert np.max(np.abs(np.diff(fast))) * P.servo.rate > MAX_COMMAND_RATE   # the premise
    res = design_experiment(default_hypotheses(P, ["second_mode"]), {"theta": 3e-4,
                                                                     "tip": 2e-4}, prob)
    d = res.as_dict()
    assert res.score.feasible
    assert "hf" in res.extra["start"]       # a fast start, scaled into the rate bound
    traj = trajectory_from_samples(d["t"], d["theta_c"], P.servo.rate, d["theta_c_dot"])
    assert check_trajectory(traj) == ""
    with pytest.raises(ExperimentError, match="command_rate_limit"):
        ExperimentProblem(command_rate_limit=0.0).check()

"""Experiment design: constraints, the criterion against the standard commands, the CLI."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexlink_ros.cli.main import main
from flexlink_ros.experiment import (ExperimentError, ExperimentProblem, chirp,
                                     default_hypotheses, design_experiment,
                                     hypotheses_from_report, prbs)
from flexlink_ros.experiment.design import ExperimentDesign
from flexlink_ros.loop.cores import load_trajectory_file
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import simulate

SMALL = dict(duration=3.0, intervals=6, max_iterations=3)


@pytest.fixture(scope="module")
def stiction_design():
    # stiction vs plain Coulomb: moves that never stop the hub cannot tell them apart
    hyps = default_hypotheses(testbed_params(), ["stiction", "gravity"])
    return hyps, design_experiment(hyps, problem=ExperimentProblem(**SMALL))


def test_design_respects_every_constraint_on_every_hypothesis(stiction_design):
    hyps, r = stiction_design
    assert r.theta_c.shape == (int(3.0 * 50) + 1,) and r.t[-1] == pytest.approx(3.0)
    assert np.max(np.abs(r.theta_c)) <= r.travel + 1e-12
    for h in hyps:
        run = simulate(h.params, r.theta_c, 3.0)
        assert np.max(np.abs(run.tau)) <= r.torque_limit * (1 + 1e-9)
        assert np.max(np.abs(run.tip)) <= r.tip_limit * (1 + 1e-9)
    assert r.score.feasible


def test_design_beats_standard_manoeuvres_prbs_and_chirp(stiction_design):
    _, r = stiction_design
    names = {c.name for c in r.comparisons}
    assert {"step90", "minjerk45", "prbs", "chirp"} <= names
    best = max(c.criterion for c in r.comparisons if c.feasible)
    assert r.score.criterion > best
    # the chirp never lets the hub stick: it cannot see the breakaway at all
    ch = next(c for c in r.comparisons if c.name == "chirp")
    assert ch.distances["nominal|stiction"] < 1e-6 < r.score.distances["nominal|stiction"]


def test_criterion_is_twice_kl_of_gaussian_outputs():
    hyps = default_hypotheses(testbed_params(), ["gravity"])
    des = ExperimentDesign(hyps, {"theta": 1e-3, "tip": 1e-3},
                           ExperimentProblem(duration=2.0, nuisance=False))
    cmd = chirp(0.3, 2.0, 50.0)
    s = des.score("chirp", cmd)
    a, b = (simulate(h.params, cmd, 2.0) for h in hyps)
    d = np.sum(((a.theta - b.theta) / 1e-3) ** 2) + np.sum(((a.tip - b.tip) / 1e-3) ** 2)
    assert s.min_distance == pytest.approx(d, rel=1e-6)


def test_prbs_and_chirp_start_and_end_at_rest():
    for c in (prbs(0.2, 4.0, 50.0, seed=3), chirp(0.2, 4.0, 50.0)):
        assert c.shape == (201,) and c[0] == 0.0 and abs(c[-1]) < 1e-12
        assert np.max(np.abs(c)) <= 0.2 + 1e-12


def test_hypotheses_from_a_report_take_its_undecided_candidates():
    P = testbed_params()
    report = {"improved": {"params": P.to_dict()}, "noise": {"theta": 3e-4, "tip": 2e-4},
              "candidates": [
                  {"effect": "stiction", "round": 1, "applicable": True, "refit": False,
                   "screened_delta_bic": -3.0, "delta_bic": None, "accepted": False,
                   "screen_probe": {"effects.stiction.excess": 0.004}, "parameters": {}},
                  {"effect": "input_delay", "round": 1, "applicable": True, "refit": True,
                   "screened_delta_bic": -1.0, "delta_bic": -2.0, "accepted": False,
                   "screen_probe": {}, "parameters": {"effects.input_delay.delay": 0.002}},
                  {"effect": "backlash", "round": 0, "applicable": True, "accepted": False}]}
    hyps = hypotheses_from_report(report)
    # best (most negative) delta BIC first: refitted value when refit, else the screening's
    assert [h.name for h in hyps] == ["nominal", "stiction", "input_delay"]
    assert hyps[2].params.effects["input_delay"]["delay"] == pytest.approx(0.002)
    assert hyps[1].params.effects["stiction"]["breakaway"] == pytest.approx(
        P.actuator.coulomb + 0.004)
    with pytest.raises(ExperimentError):
        hypotheses_from_report({"verdict": "x"})


def test_cli_round_trip_is_playable(tmp_path, capsys):
    out = tmp_path / "design.json"
    rc = main(["experiment", "--effects", "stiction", "--duration", "2", "--intervals", "4",
               "--max-iterations", "1", "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["model"] == "experiment" and len(d["t"]) == len(d["theta_c"]) == 101
    assert {"criterion", "comparisons", "hypotheses", "torque_limit_nm"} <= set(d)
    assert "criterion" in capsys.readouterr().out
    traj = load_trajectory_file(out, 50.0)
    assert np.allclose(traj.theta_c, d["theta_c"])
    bag = tmp_path / "bag"
    assert main(["bag", "simulate", "--trajectory-file", str(out), "--duration", "2",
                 "--output", str(bag)]) == 0
    assert bag.exists()


@pytest.mark.parametrize("argv, word", [
    (["--duration", "-1"], "--duration"),
    (["--intervals", "1"], "--intervals"),
    (["--torque-limit", "0"], "--torque-limit"),
    (["--effects", "flux_capacitor"], "flux_capacitor"),
    (["--report", "missing.json"], "--report"),
    (["--standard-slew", "missing.json"], "--standard-slew"),
])
def test_cli_bad_options_give_one_line_and_exit_2(tmp_path, capsys, argv, word):
    rc = main(["experiment", *argv, "--json", str(tmp_path / "d.json")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and word in err
    assert not (tmp_path / "d.json").exists()

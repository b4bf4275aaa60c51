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


# -- the d-optimal criterion ----------------------------------------------------------------

def test_d_optimal_information_is_the_noise_weighted_sensitivity_gram():
    """One parameter, no nuisance: F = sum_k (d y_k / d log p)^2 / sigma^2, computed here with
    the scalar simulator (not the batch the design uses); 2x the noise is 1/4 the information."""
    P = testbed_params()
    hyps = default_hypotheses(P, [])
    noise = {"theta": 3e-4, "tip": 2e-4}
    prob = ExperimentProblem(duration=2.0, nuisance=False, criterion="d-optimal",
                             parameters=("actuator.viscous",))
    cmd = chirp(0.4, 2.0, 50.0)
    s = ExperimentDesign(hyps, noise, prob).score("chirp", cmd)
    base = hyps[0].params
    a = simulate(base, cmd, 2.0)
    b = simulate(base.replace({"actuator.viscous": 1.01 * base.actuator.viscous}), cmd, 2.0)
    F = (np.sum(((b.theta - a.theta) / 0.01 / noise["theta"]) ** 2)
         + np.sum(((b.tip - a.tip) / 0.01 / noise["tip"]) ** 2))
    assert s.criterion == pytest.approx(math.log(F), abs=1e-6)
    assert s.stderr["actuator.viscous"] == pytest.approx(F ** -0.5, rel=1e-6)
    loud = ExperimentDesign(hyps, {k: 2 * v for k, v in noise.items()}, prob).score("c", cmd)
    assert loud.criterion == pytest.approx(s.criterion - math.log(4.0), abs=1e-9)


def test_d_optimal_design_beats_the_comparisons_within_the_limits():
    hyps = default_hypotheses(testbed_params(), [])
    prob = ExperimentProblem(duration=3.0, intervals=6, max_iterations=2, criterion="d-optimal",
                             parameters=("actuator.viscous", "link.structural_damping"))
    r = design_experiment(hyps, problem=prob)
    assert r.score.feasible and [h.name for h in r.hypotheses] == ["nominal"]
    best = max(c.criterion for c in r.comparisons if c.feasible)
    assert r.score.criterion >= best
    assert set(r.score.stderr) == {"actuator.viscous", "link.structural_damping"}
    assert r.as_dict()["criterion_name"] == "d-optimal"
    for h in hyps:
        run = simulate(h.params, r.theta_c, 3.0)
        assert np.max(np.abs(run.tau)) <= r.torque_limit * (1 + 1e-9)
        assert np.max(np.abs(run.tip)) <= r.tip_limit * (1 + 1e-9)
    with pytest.raises(ExperimentError, match="no.such"):
        ExperimentDesign(hyps, {}, ExperimentProblem(criterion="d-optimal",
                                                     parameters=("no.such",)))


def test_cli_d_optimal_from_an_identification_result(tmp_path, capsys):
    ident = tmp_path / "fit.json"
    ident.write_text(json.dumps({
        "identifiable": {"actuator.inertia": True, "actuator.viscous": False},
        "relative_stderr": {"actuator.inertia": 0.01, "link.structural_damping": 0.3,
                            "link.tip_mass": None}}))
    out = tmp_path / "d.json"
    rc = main(["experiment", "--criterion", "d-optimal", "--identification", str(ident),
               "--duration", "2", "--intervals", "4", "--max-iterations", "1",
               "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["parameters"] == ["actuator.viscous", "link.structural_damping", "link.tip_mass"]
    assert set(d["criterion"]["predicted_relative_stderr"]) == set(d["parameters"])
    assert "predicted relative stderr" in capsys.readouterr().out


@pytest.mark.parametrize("argv, word", [
    (["--parameters", "actuator.viscous"], "d-optimal"),
    (["--criterion", "d-optimal"], "--parameters"),
    (["--criterion", "d-optimal", "--identification", "missing.json"], "--identification"),
])
def test_cli_d_optimal_bad_options(tmp_path, capsys, argv, word):
    rc = main(["experiment", *argv, "--json", str(tmp_path / "d.json")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and word in err


def test_a_saturation_the_torque_budget_cannot_reach_is_set_aside():
    P = testbed_params()
    hyps = default_hypotheses(P, ["gravity"])
    from flexlink_ros.diagnosis.candidates import apply_values
    from flexlink_ros.experiment import Hypothesis
    sat = apply_values(hyps[0].params, {"effects.torque_saturation.limit": 5.0})
    hyps.append(Hypothesis("torque_saturation", sat, "torque_saturation"))
    des = ExperimentDesign(hyps, {}, ExperimentProblem(duration=2.0, torque_limit=1.0))
    assert [h.name for h in des.hyps] == ["nominal", "gravity"]
    assert "torque_saturation" in des.untestable
    with pytest.raises(ExperimentError, match="nothing to tell apart"):
        ExperimentDesign([hyps[0], hyps[2]], {}, ExperimentProblem(duration=2.0,
                                                                    torque_limit=1.0))


# -- when the main job designs an experiment --------------------------------------------------

def _report(verdict="missing_physics", last=()):
    rows = [{"effect": "coulomb_friction", "round": 1, "applicable": True, "accepted": True,
             "screened_delta_bic": -500.0, "delta_bic": -900.0}]
    rows += [{"effect": e, "round": 2, "applicable": True, "accepted": False,
              "screened_delta_bic": b, "delta_bic": None} for e, b in last]
    return {"verdict": verdict, "candidates": rows}


def test_experiment_plan_of_the_main_job():
    from flexlink_ros.workflow.main_job import experiment_plan
    clear = {"identifiable": {"actuator.inertia": True}, "relative_stderr":
             {"actuator.inertia": 1e-3}}
    weak = {"identifiable": {"actuator.inertia": True, "link.tip_mass": False},
            "relative_stderr": {"actuator.inertia": 1e-3}}
    assert experiment_plan("auto", _report(last=[("stiction", 12.0)]), clear) is None
    crit, why = experiment_plan("auto", _report(last=[("stiction", -4.0), ("gravity", 3.0)]),
                                clear)
    assert crit == "discrimination" and "stiction" in why and "gravity" not in why
    assert experiment_plan("auto", _report("unexplained"), clear)[0] == "discrimination"
    crit, why = experiment_plan("auto", _report(last=[("stiction", 12.0)]), weak)
    assert crit == "d-optimal" and "link.tip_mass" in why
    assert experiment_plan("always", _report(), clear)[0] == "discrimination"
    assert experiment_plan("never", _report("unexplained"), weak) is None

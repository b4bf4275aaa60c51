"""The robust (multi-model) high-fidelity stage 2: exact gradients, validation, what it buys."""
from __future__ import annotations

import json
import math
import shlex

import numpy as np
import pytest

from flexlink_ros.cli.main import build_parser
from flexlink_ros.cli.main import main as flexlink
from flexlink_ros.cli.optimize import optimize_command_line
from flexlink_ros.errors import OptimizationError
from flexlink_ros.optimization import HighFidelityDesignModel, SlewProblem, optimize
from flexlink_ros.optimization.compare import ROBUST_ROW, compare
from flexlink_ros.optimization.formulations import RobustStage2Formulation, Stage2Formulation
from flexlink_ros.optimization.solver import robust_models
from flexlink_ros.params import testbed_params

from test_optimization import _central

TARGET = math.pi / 2
STICTION_BAND = 0.020 / 1.2579  # cd / Kp, rad (0.91 deg)


@pytest.fixture(scope="module")
def params():
    return testbed_params()


def test_robust_models_scale_the_flexible_frequency_by_one_minus_and_plus_r(params):
    pr = SlewProblem(intervals=8, robust_frequency=0.15)
    nominal = HighFidelityDesignModel(params, pr).link.clamped_frequency
    models = robust_models(params, pr)
    assert [f for f, _ in models] == [0.85, 1.15]
    for f, m in models:
        assert m.link.clamped_frequency == pytest.approx(f * nominal, rel=1e-12)


def test_robust_stage2_gradient_matches_central_differences(params):
    pr = SlewProblem(intervals=8, torque_limit=0.5, robust_frequency=0.1, robust_weight=10.0)
    u = pr.ramp() * (1.0 + 0.4 * np.random.default_rng(3).standard_normal(pr.intervals))
    form = RobustStage2Formulation(HighFidelityDesignModel(params, pr), pr, pr.torque_limit,
                                   robust_models(params, pr))
    ev = form.evaluate(u, gradients=True)
    assert ev.extra["robust_penalty"] > 0
    fresh = lambda x: form._evaluate(x, False)  # noqa: E731 - bypass the cache
    for exact, fd in ((ev.cost_grad, _central(lambda x: fresh(x).cost, u)),
                      (ev.eq_jac, _central(lambda x: fresh(x).eq, u)),
                      (ev.ineq_jac, _central(lambda x: fresh(x).ineq, u))):
        scale = np.max(np.abs(fd)) + 1e-12
        assert np.max(np.abs(exact - fd)) / scale < 1e-6
    # the nominal part is the plain stage 2, unchanged
    plain = Stage2Formulation(HighFidelityDesignModel(params, pr), pr, pr.torque_limit)
    ev0 = plain.evaluate(u, gradients=True)
    np.testing.assert_array_equal(ev.eq, ev0.eq)
    assert ev.cost == pytest.approx(ev0.cost + ev.extra["robust_penalty"], rel=1e-14)
    H = form.curvature(ev)
    assert np.allclose(H, H.T) and np.min(np.linalg.eigvalsh(H)) > 0


def test_robustness_is_off_by_default(params):
    d = SlewProblem()
    assert d.robust_frequency == 0.0
    r = optimize(params, d, play=False)
    assert [s.name for s in r.stages] == ["high_fidelity_stage1", "high_fidelity_stage2"]
    assert "robust" not in r.info


@pytest.mark.parametrize("changes,model,words", [
    ({"robust_frequency": -0.1}, "high_fidelity", r"robust_frequency = -0\.1: .*\[0, 1\)"),
    ({"robust_frequency": 1.0}, "high_fidelity", r"robust_frequency = 1\.0: .*\[0, 1\)"),
    ({"robust_frequency": float("nan")}, "high_fidelity", "robust_frequency = nan"),
    ({"robust_frequency": 0.1, "robust_weight": -1.0}, "high_fidelity",
     r"robust_weight = -1\.0: weights must be >= 0"),
    ({"robust_frequency": 0.1}, "second_order", r"robust_frequency = 0\.1: .*second-order"),
])
def test_bad_robust_parameters_are_named_with_their_value(params, changes, model, words):
    with pytest.raises(OptimizationError, match=words):
        optimize(params, SlewProblem().with_(**changes), model)


@pytest.mark.parametrize("argv,words", [
    (["--robust-frequency", "-0.1"], "--robust-frequency -0.1: "),
    (["--robust-frequency", "1"], "--robust-frequency 1.0: "),
    (["--robust-frequency", "0.1", "--robust-weight", "-2"], "--robust-weight -2.0: "),
    (["--robust-weight", "5"], "--robust-weight 5.0: has no effect without --robust-frequency"),
])
def test_cli_rejects_bad_robust_options_in_one_line(capsys, argv, words):
    assert flexlink(["optimize", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err


def test_robust_json_stores_the_command_that_reproduces_it(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["optimize", "--robust-frequency", "0.1", "--robust-weight", "3", "--json", "a.json"]
    assert flexlink(argv) == 0
    assert "robust stage 2 (weight 3)" in capsys.readouterr().out
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["command"] == ("flexlink optimize --model high_fidelity --target-deg 90 --tf 2 "
                            "--intervals 20 --robust-frequency 0.1 --robust-weight 3 "
                            "--json a.json")
    rob = a["info"]["robust"]
    assert rob["frequency"] == 0.1 and rob["weight"] == 3.0
    assert rob["frequency_factors"] == [0.9, 1.1] and len(rob["design_residual_tip_m"]) == 2
    assert a["stages"][1]["name"] == "high_fidelity_stage2_robust"
    again = shlex.split(a["command"])[1:]
    again[again.index("--json") + 1] = "b.json"
    assert flexlink(again) == 0
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["theta_c"] == a["theta_c"] and b["info"]["robust"] == rob
    # the canonical command line round-trips the robust options
    args = build_parser().parse_args(again)
    assert build_parser().parse_args(shlex.split(optimize_command_line(args))[1:]) == args


def test_robust_design_tolerates_ten_percent_frequency_error_on_the_plant(params):
    """What the README reports: residual tip after tf on the stick-slip plant vs frequency error.

    Measured (testbed, 90 deg in 2 s, r = 0.1, weight 10), residual tip mm at -20/-10/0/+10/+20 %:
    standard 11.45 / 8.13 / 0.24 / 3.84 / 1.48; robust 4.48 / 0.91 / 0.44 / 0.79 / 2.20;
    ZVD 6.08 / 1.71 / 1.47 / 1.03 / 3.33.
    """
    errors = [-0.2, -0.1, 0.0, 0.1, 0.2]
    comp = compare(params, SlewProblem(robust_frequency=0.1), rows=("zvd", "high_fidelity"),
                   errors=errors)
    by = {d.model: d for d in comp.designs}
    assert list(by) == ["zvd", "high_fidelity", ROBUST_ROW]
    res = {k: 1000 * comp.curves[k].residual_tip_max_m for k in by}  # mm
    text = "; ".join(f"{k}: " + " / ".join(f"{x:.2f}" for x in v) + " mm" for k, v in res.items())
    std, rob, zvd = res["high_fidelity"], res[ROBUST_ROW], res["zvd"]
    # at -10 % and +10 %: well below the standard design and below ZVD
    for i in (1, 3):
        assert rob[i] < 0.5 * std[i] and rob[i] < zvd[i], text
    assert max(rob[1:4]) < 1.2, text          # under ~1 mm over the whole +-10 % band
    # what it costs: more nominal residual than the standard design, still far below ZVD's
    assert std[2] < rob[2] < 0.5 * zvd[2], text
    robust = by[ROBUST_ROW]
    assert abs(robust.playback.final_error_rad) < STICTION_BAND / 10, text
    # the nominal constraints hold on the design model (independent re-run of the answer)
    assert max(abs(v) for v in robust.constraint_residuals.values()) < 1e-8
    dm = HighFidelityDesignModel(params, SlewProblem())
    end = dm.simulate(robust.u).state[-1]
    assert abs(end[0] - TARGET) < 1e-8
    assert abs(dm.tip(end[1])) < 1e-8 and abs(dm.tip(end[3])) < 1e-8
    assert abs(robust.theta_c[-1] - TARGET) < 1e-12
    assert "| high_fidelity_robust |" in comp.markdown()
    with pytest.raises(OptimizationError, match=ROBUST_ROW):
        compare(params, SlewProblem(), rows=(ROBUST_ROW,), insensitivity=False)

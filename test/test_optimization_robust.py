"""The robust high-fidelity design over an uncertainty set: samples, batched model, exact
gradients, options, and what it does on the stick-slip plant."""
from __future__ import annotations

import json
import math
import shlex

import numpy as np
import pytest

from flexlink_ros.cli.main import build_parser
from flexlink_ros.cli.main import main as flexlink
from flexlink_ros.cli.optimize import optimize_command_line, problem_from_args
from flexlink_ros.errors import OptimizationError
from flexlink_ros.optimization import HighFidelityDesignModel, SlewProblem, optimize
from flexlink_ros.optimization.compare import ROBUST_ROW, compare
from flexlink_ros.optimization.insensitivity import robustness_grid
from flexlink_ros.optimization.robust import (BatchedDesignModel, RobustSlewFormulation,
                                              Uncertainty, robust_formulation)
from flexlink_ros.params import testbed_params

from test_optimization import _central

TARGET = math.pi / 2


@pytest.fixture(scope="module")
def params():
    return testbed_params()


def test_uncertainty_samples_span_the_set_and_scale_the_right_fields(params):
    unc = Uncertainty(frequency=0.2, coulomb=0.3, tip_mass=0.1)
    samples = unc.samples()
    freq_line = [s["frequency"] for s in samples if set(s) == {"frequency"}]
    assert min(freq_line) == pytest.approx(-0.2) and max(freq_line) == pytest.approx(0.2)
    assert 0.0 not in freq_line                      # the nominal model is the constrained one
    corners = [s for s in samples if "coulomb" in s]
    assert len(corners) == 4 * 3                    # 2 x 2 signs x frequency -r, 0, +r
    assert {s["coulomb"] for s in corners} == {-0.3, 0.3}
    p = Uncertainty.apply(params, {"frequency": 0.1, "coulomb": -0.3, "tip_mass": 0.1,
                                   "inertia": 0.05})
    assert p.link.stiffness_scale == pytest.approx(params.link.stiffness_scale * 1.21)
    assert p.actuator.coulomb == pytest.approx(0.7 * params.actuator.coulomb)
    assert p.link.tip_mass == pytest.approx(1.1 * params.link.tip_mass)
    assert p.actuator.inertia == pytest.approx(1.05 * params.actuator.inertia)
    nominal = HighFidelityDesignModel(params, SlewProblem()).link.clamped_frequency
    soft = HighFidelityDesignModel(Uncertainty.apply(params, {"frequency": -0.2}), SlewProblem())
    assert soft.link.clamped_frequency == pytest.approx(0.8 * nominal, rel=1e-12)
    assert Uncertainty().samples() == [] and not Uncertainty().active


def test_ranges_from_an_identification_are_standard_errors_times_the_coverage():
    fit = {"relative_stderr": {"link.stiffness_scale": 0.04, "actuator.coulomb": 0.05,
                               "link.tip_mass": 0.02, "actuator.viscous": 0.5}}
    unc = Uncertainty.from_identification(fit, coverage=3.0)
    # f ~ sqrt(EI): half the relative error of the stiffness scale
    assert unc.as_dict() == pytest.approx({"frequency": 0.06, "coulomb": 0.15,
                                           "tip_mass": 0.06, "inertia": 0.0})
    with pytest.raises(OptimizationError, match="fit.json: the fit has no standard error"):
        Uncertainty.from_identification({"relative_stderr": {"second_order.wn": 0.01}},
                                        source="fit.json")
    with pytest.raises(OptimizationError, match="no 'relative_stderr'"):
        Uncertainty.from_identification({"params": {}}, source="fit.json")
    with pytest.raises(OptimizationError, match=r"relative_stderr\['actuator.coulomb'\]"):
        Uncertainty.from_identification({"relative_stderr": {"actuator.coulomb": "x"}})


def test_batched_model_is_the_scalar_design_model_member_by_member(params):
    pr = SlewProblem(intervals=8)
    errs = [{"frequency": -0.2}, {"coulomb": 0.3, "tip_mass": -0.2}, {"inertia": 0.1}]
    plist = [Uncertainty.apply(params, e) for e in errs]
    batch = BatchedDesignModel(plist, pr)
    u = pr.ramp() * (1.0 + 0.3 * np.random.default_rng(1).standard_normal(pr.intervals))
    tr = batch.simulate(u, sensitivities=True)
    for i, p in enumerate(plist):
        one = HighFidelityDesignModel(p, pr).simulate(u, sensitivities=True)
        np.testing.assert_allclose(tr.state[i, :, :4], one.state[:, :4], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr.tau[i], one.tau, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr.dstate[i, :, :4], one.dstate[:, :4], rtol=0, atol=1e-10)
        np.testing.assert_allclose(tr.dtau[i], one.dtau, rtol=0, atol=1e-10)


def test_robust_gradients_match_central_differences(params):
    pr = SlewProblem(intervals=8, robust_frequency=0.2, robust_coulomb=0.3,
                     robust_tip_mass=0.2, robust_inertia=0.1)
    u = pr.ramp() * (1.0 + 0.4 * np.random.default_rng(3).standard_normal(pr.intervals))
    form = robust_formulation(params, pr, HighFidelityDesignModel(params, pr), 0.5)
    assert isinstance(form, RobustSlewFormulation) and form.samples.B == 12 + 8 * 3
    ev = form.evaluate(u, gradients=True)
    assert ev.extra["robust_penalty"] > 0
    fresh = lambda x: form._evaluate(x, False)  # noqa: E731 - bypass the cache
    for exact, fd in ((ev.cost_grad, _central(lambda x: fresh(x).cost, u)),
                      (ev.eq_jac, _central(lambda x: fresh(x).eq, u)),
                      (ev.ineq_jac, _central(lambda x: fresh(x).ineq, u))):
        scale = np.max(np.abs(fd)) + 1e-12
        assert np.max(np.abs(exact - fd)) / scale < 1e-6
    assert form.eq_names[3] == "theta_dot_tf_rad_s"   # the clean stop
    H = form.curvature(ev)
    assert np.allclose(H, H.T) and np.min(np.linalg.eigvalsh(H)) > 0


def test_robustness_is_off_by_default(params):
    d = SlewProblem()
    assert not d.robust and d.uncertainty() == Uncertainty()
    r = optimize(params, d, play=False)
    assert [s.name for s in r.stages] == ["high_fidelity_stage1", "high_fidelity_stage2"]
    assert "robust" not in r.info


@pytest.mark.parametrize("changes,model,words", [
    ({"robust_frequency": -0.1}, "high_fidelity", r"robust_frequency = -0\.1: .*\[0, 1\)"),
    ({"robust_frequency": 1.0}, "high_fidelity", r"robust_frequency = 1\.0: .*\[0, 1\)"),
    ({"robust_frequency": float("nan")}, "high_fidelity", "robust_frequency = nan"),
    ({"robust_coulomb": 1.5}, "high_fidelity", r"robust_coulomb = 1\.5: .*\[0, 1\)"),
    ({"robust_tip_mass": -0.2}, "high_fidelity", r"robust_tip_mass = -0\.2"),
    ({"robust_frequency": 0.1, "robust_weight": -1.0}, "high_fidelity",
     r"robust_weight = -1\.0: weights must be >= 0"),
    ({"robust_frequency": 0.1, "robust_torque_ratio": 0.0}, "high_fidelity",
     r"robust_torque_ratio = 0\.0: must be > 0"),
    ({"robust_frequency": 0.1}, "second_order", r"robust_frequency = 0\.1: .*second-order"),
    ({"robust_coulomb": 0.1}, "second_order", r"robust_coulomb = 0\.1: .*second-order"),
])
def test_bad_robust_parameters_are_named_with_their_value(params, changes, model, words):
    with pytest.raises(OptimizationError, match=words):
        optimize(params, SlewProblem().with_(**changes), model)


@pytest.mark.parametrize("argv,words", [
    (["--robust-frequency", "-0.1"], "--robust-frequency -0.1: "),
    (["--robust-frequency", "1"], "--robust-frequency 1.0: "),
    (["--robust-coulomb", "nan"], "--robust-coulomb nan: "),
    (["--robust-tip-mass", "2"], "--robust-tip-mass 2.0: "),
    (["--robust-frequency", "0.1", "--robust-weight", "-2"], "--robust-weight -2.0: "),
    (["--robust-frequency", "0.1", "--robust-torque-ratio", "0"], "--robust-torque-ratio 0.0: "),
    (["--robust-weight", "5"], "--robust-weight 5.0: has no effect without a robust range"),
    (["--robust-from", "missing.json"], "--robust-from missing.json: cannot read"),
])
def test_cli_rejects_bad_robust_options_in_one_line(capsys, argv, words):
    assert flexlink(["optimize", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err


def test_robust_from_an_identification_file_with_an_override(tmp_path):
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"relative_stderr": {"link.stiffness_scale": 0.05,
                                                   "actuator.coulomb": 0.04}}))
    args = build_parser().parse_args(["optimize", "--robust-from", str(fit),
                                      "--robust-coulomb", "0.3"])
    pr = problem_from_args(args)
    assert pr.robust_frequency == pytest.approx(0.075)   # 3 sigma, half of the stiffness's
    assert pr.robust_coulomb == 0.3 and pr.robust_tip_mass == 0.0   # the option wins
    assert "--robust-from" in optimize_command_line(args)


def test_robust_json_stores_the_command_that_reproduces_it(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["optimize", "--intervals", "10", "--robust-frequency", "0.1", "--robust-coulomb",
            "0.2", "--robust-tip-mass", "0.1", "--robust-weight", "20", "--json", "a.json"]
    assert flexlink(argv) == 0
    assert "robust design (weight 20, frequency +-0.1, coulomb +-0.2, tip_mass +-0.1" \
        in capsys.readouterr().out
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["command"] == ("flexlink optimize --model high_fidelity --target-deg 90 --tf 2 "
                            "--intervals 10 --robust-frequency 0.1 --robust-coulomb 0.2 "
                            "--robust-tip-mass 0.1 --robust-weight 20 --json a.json")
    rob = a["info"]["robust"]
    assert rob["uncertainty"] == {"frequency": 0.1, "coulomb": 0.2, "tip_mass": 0.1,
                                  "inertia": 0.0}
    assert rob["weight"] == 20.0 and len(rob["design_residual_tip_m"]) == len(rob["samples"])
    assert [s["name"] for s in a["stages"]] == ["high_fidelity_stage1", "high_fidelity_stage2",
                                                "high_fidelity_robust"]
    again = shlex.split(a["command"])[1:]
    again[again.index("--json") + 1] = "b.json"
    assert flexlink(again) == 0
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["theta_c"] == a["theta_c"] and b["info"]["robust"] == rob
    args = build_parser().parse_args(again)
    assert build_parser().parse_args(shlex.split(optimize_command_line(args))[1:]) == args


def test_robust_design_keeps_the_plant_quiet_and_on_target_over_the_frequency_band(params):
    """--robust-frequency 0.2 on the stick-slip plant, coarse grid -20..+20 % in 10 % steps.

    Measured (testbed, 90 deg in 2 s): residual tip <= ~0.9 mm and |final error| <= ~0.09 deg
    over the band; the paper's design: 11.4 / 8.1 / 0.24 / 3.8 / 1.5 mm.
    """
    nominal = optimize(params, SlewProblem())
    robust = optimize(params, SlewProblem(robust_frequency=0.2))
    freq = [-0.2, -0.1, 0.0, 0.1, 0.2]
    g = robustness_grid(params, robust.theta_c, TARGET, robust.tf, freq, (0.0,), (0.0,))
    g0 = robustness_grid(params, nominal.theta_c, TARGET, nominal.tf, freq, (0.0,), (0.0,))
    tip, tip0 = 1000 * g.frequency_line_tip_m, 1000 * g0.frequency_line_tip_m
    err = np.degrees(np.abs(g.frequency_line_error_rad))
    text = f"robust {np.round(tip, 3)} mm, {np.round(err, 3)} deg; paper {np.round(tip0, 2)} mm"
    assert np.max(tip) <= 1.0 and np.max(err) <= 0.1, text
    assert tip[0] < 0.2 * tip0[0] and tip[1] < 0.2 * tip0[1], text
    # the clean stop: on the nominal plant the hub sticks on target and the link is still
    assert abs(math.degrees(robust.playback.final_error_rad)) < 0.02, text
    assert robust.playback.residual_tip_max_m < 0.1e-3, text
    # robustness paid in torque, within the bound the design was given
    assert robust.playback.peak_torque_nm <= 1.3 * nominal.playback.peak_torque_nm * 1.01
    assert max(abs(v) for v in robust.constraint_residuals.values()) < 1e-8
    dm = HighFidelityDesignModel(params, SlewProblem())
    end = dm.simulate(robust.u).state[-1]
    assert abs(end[0] - TARGET) < 1e-8 and abs(end[2]) < 1e-8
    assert abs(dm.tip(end[1])) < 1e-8 and abs(dm.tip(end[3])) < 1e-8


def test_robust_coulomb_alone_makes_the_stop_insensitive_to_friction(params):
    """--robust-coulomb 0.3 on the stick-slip plant with the link and tip mass nominal.

    While the hub slides one way a Coulomb change dcd moves it by -dcd g(t) (g the loop's
    torque step response, 1.06 / Kp at 2 s: 0.29 deg for 30 %). A hub that first slides back
    for t0 and then forward sees -dcd (g(tf) - 2 g(tf - t0)), zero where g(tf - t0) =
    g(tf) / 2: near g's first minimum, t0 ~ 0.5 s. The robust design finds that backward
    start. Measured: |final error| <= 0.016 deg over cd -30 .. +30 % (paper design 0.3 deg).
    """
    nominal = optimize(params, SlewProblem())
    robust = optimize(params, SlewProblem(robust_coulomb=0.3))
    coulomb = (-0.3, -0.15, 0.0, 0.15, 0.3)
    g = robustness_grid(params, robust.theta_c, TARGET, robust.tf, (0.0,), coulomb, (0.0,))
    g0 = robustness_grid(params, nominal.theta_c, TARGET, nominal.tf, (0.0,), coulomb, (0.0,))
    err = np.degrees(np.abs(g.final_error_rad.ravel()))
    err0 = np.degrees(np.abs(g0.final_error_rad.ravel()))
    text = f"robust {np.round(err, 3)} deg, paper {np.round(err0, 3)} deg"
    assert np.max(err) <= 0.05 and np.max(err0) >= 0.2, text
    assert np.max(g.residual_tip_max_m) <= 1e-3, text
    # the mechanism: the hub first moves backward (theta < 0), then forward to the target
    hub = robust.playback_series.theta
    t = robust.playback_series.t
    early = t < 0.8
    assert np.min(hub[early]) < -math.radians(0.5), text
    assert robust.playback.peak_torque_nm <= 1.3 * nominal.playback.peak_torque_nm * 1.01


def test_comparison_adds_the_robust_row_and_the_grid_table(params):
    comp = compare(params, SlewProblem(intervals=10, robust_frequency=0.1),
                   rows=("zvd", "high_fidelity"), insensitivity=False, grid=True,
                   grid_frequency=(-0.1, 0.0, 0.1), grid_coulomb=(0.0, 0.3),
                   grid_tip_mass=(0.0,))
    assert [d.model for d in comp.designs] == ["zvd", "high_fidelity", ROBUST_ROW]
    g = comp.grids[ROBUST_ROW]
    assert g.residual_tip_max_m.shape == (2, 1, 3)
    md = comp.grid_markdown()
    assert f"| {ROBUST_ROW} |" in md and "| zvd |" in md
    # ZVD stops short of the target (the hub sticks): the grid shows it
    assert comp.table()[0]["worst_final_error_deg_grid"] > 0.3
    with pytest.raises(OptimizationError, match=ROBUST_ROW):
        compare(params, SlewProblem(), rows=(ROBUST_ROW,), insensitivity=False)


def test_demo_rejects_a_bad_robust_frequency_before_starting_anything(tmp_path, capsys):
    out = tmp_path / "demo"
    assert flexlink(["demo", "--robust", "--robust-frequency", "1.5", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--robust-frequency" in err and "1.5" in err, err
    assert not out.exists()

"""System identification: second-order fit, grey-box fit, statistics, residual analysis, outputs.

Recordings are made with the plant at known parameters (sensor noise on, seeded) and the fits
must find those parameters again within their reported uncertainty. No ROS is needed.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexlink_ros.errors import IdentificationError, ParameterError
from flexlink_ros.identification import (DEFAULT_FREE, check_recordings, fit_grey_box,
                                         fit_second_order, free_parameters, nrmse,
                                         residual_analysis, rmse, simulate_recording)
from flexlink_ros.identification import report
from flexlink_ros.identification import statistics as st
from flexlink_ros.identification.grey_box import bootstrap
from flexlink_ros.params import load_params, testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_tip": 2e-4}


@pytest.fixture(scope="module")
def testbed():
    return testbed_params()


def _record(params, commands, seed0=0, name="rec"):
    return [Recording.from_sim(simulate(params.replace({"sensor.seed": seed0 + i}), c),
                               f"{name}{i}") for i, c in enumerate(commands)]


def _additive(params, commands, seed):
    """Noise-free runs with white noise added afterwards (the noise does not enter the loop)."""
    rng = np.random.default_rng(seed)
    out = []
    for i, c in enumerate(commands):
        r = simulate(params, c)
        out.append(Recording(f"add{i}", r.t, r.theta_c, r.theta + 2e-4 * rng.standard_normal(r.t.size),
                             r.theta_dot, r.tau, r.tip + 2e-4 * rng.standard_normal(r.t.size)))
    return out


COMMANDS = (step(math.pi / 2, 6.0), min_jerk(0.6, 2.0, 6.0), min_jerk(-0.4, 1.5, 6.0))


@pytest.fixture(scope="module")
def noisy_recordings(testbed):
    return _record(testbed.replace(NOISE), COMMANDS, seed0=7)


@pytest.fixture(scope="module")
def perturbed_fit(testbed, noisy_recordings):
    start = testbed.replace({"actuator.inertia": 0.065, "actuator.viscous": 0.0035,
                             "actuator.coulomb": 0.026, "link.tip_mass": 0.04,
                             "link.stiffness_scale": 1.2, "link.structural_damping": 0.015})
    return fit_grey_box(start, noisy_recordings, DEFAULT_FREE)


# -- second-order model ---------------------------------------------------------------------
def test_second_order_fit_of_testbed_step_gives_calibrated_values(testbed):
    rec = Recording.from_sim(simulate(testbed, step(math.pi / 2, 6.0)), "step")
    fit = fit_second_order([rec], (0.0, 6.0))
    assert fit.wn == pytest.approx(4.147, rel=0.01)
    assert fit.zeta == pytest.approx(0.145, rel=0.03)
    assert fit.params.model.type == "second_order"
    assert fit.params.second_order.wn == fit.wn
    assert set(fit.stderr) == {"wn", "zeta"} and all(v > 0 for v in fit.stderr.values())
    # the one-mode closed loop is not second order: the residual analysis must say so
    assert not fit.residual_analysis()[0].white


def test_second_order_fit_with_sensor_noise(testbed):
    rec = Recording.from_sim(simulate(testbed.replace(NOISE), step(math.pi / 2, 6.0)), "step")
    fit = fit_second_order([rec], (0.0, 6.0))
    assert fit.wn == pytest.approx(4.147, rel=0.01)
    assert fit.zeta == pytest.approx(0.145, rel=0.03)


def test_second_order_recovers_a_true_second_order_system_within_stderr(testbed):
    true = testbed.replace({"model.type": "second_order", "second_order.wn": 3.3,
                            "second_order.zeta": 0.22})
    rng = np.random.default_rng(5)
    recs = []
    for i, c in enumerate((step(0.8, 5.0), min_jerk(-0.5, 1.0, 5.0))):
        r = simulate(true, c)
        recs.append(Recording(f"so{i}", r.t, r.theta_c, r.theta + 1e-3 * rng.standard_normal(r.t.size),
                              r.theta_dot, r.tau))
    fit = fit_second_order(recs, params=testbed)
    for name, value in (("wn", 3.3), ("zeta", 0.22)):
        assert abs(fit.values[name] - value) < 3 * fit.stderr[name], (name, fit.values, fit.stderr)
    assert fit.residual_analysis()[0].white


# -- grey-box fit ---------------------------------------------------------------------------
def test_grey_box_recovers_parameters_within_reported_uncertainty(testbed, perturbed_fit):
    fit = perturbed_fit
    assert fit.success
    assert fit.names == list(DEFAULT_FREE)
    for name in fit.names:
        true = testbed.get(name)
        # 3 standard errors plus 0.25 %: the sensor noise also enters the servo and moves the
        # real hub (friction turns that into changed stick positions), which white-residual
        # standard errors do not account for (see bootstrap)
        assert abs(fit.values[name] - true) < 3 * fit.stderr[name] + 2.5e-3 * abs(true), \
            (name, fit.values[name], true, fit.stderr[name])
        assert fit.identifiable[name]
    assert fit.params.get("link.tip_mass") == fit.values["link.tip_mass"]
    # noise levels come out at the sensor's 2e-4 (within the loop-noise excess)
    assert fit.sigma["theta"] == pytest.approx(2e-4, rel=0.15)
    assert fit.sigma["tip"] == pytest.approx(2e-4, rel=0.15)


def test_grey_box_standard_errors_hold_for_white_noise(testbed):
    # with purely additive white noise the model is exactly right: 3 sigma, no allowance
    recs = _additive(testbed, COMMANDS, seed=0)
    fit = fit_grey_box(testbed, recs, DEFAULT_FREE, tol=1e-10)
    z = {n: (fit.values[n] - testbed.get(n)) / fit.stderr[n] for n in fit.names}
    assert all(abs(v) < 3.0 for v in z.values()), z
    for a in fit.residual_analysis():
        assert a.white and a.independent, (a.bag, a.signal, a.ljung_box_p, a.cross_outside)


def test_grey_box_result_api(testbed, perturbed_fit, noisy_recordings):
    fit = perturbed_fit
    p = len(fit.names)
    assert fit.correlation.shape == (p, p)
    assert np.allclose(np.diag(fit.correlation), 1.0)
    assert np.allclose(fit.correlation, fit.correlation.T)
    assert len(fit.fit) == 6 and {q.signal for q in fit.fit} == {"theta", "tip"}
    assert fit.n_data == sum(q.n for q in fit.fit) == 6 * 300
    for rec, res, sim in zip(noisy_recordings, fit.residuals, fit.simulated):
        assert res["theta"].shape == rec.theta.shape == sim.theta.shape
        assert np.allclose(res["theta"], rec.theta - sim.theta)
    q = fit.fit[0]
    mask = fit.masks[0]
    assert q.rmse == pytest.approx(rmse(noisy_recordings[0].theta[mask], fit.simulated[0].theta[mask]))
    assert q.nrmse == pytest.approx(nrmse(noisy_recordings[0].theta[mask], fit.simulated[0].theta[mask]))
    assert math.isfinite(fit.aic) and math.isfinite(fit.bic) and fit.bic > fit.aic
    assert fit.cost == pytest.approx(0.5 * fit.n_data, rel=0.05)  # weights = fitted noise levels
    assert fit.nfev > 0 and fit.wall_time_s > 0
    assert set(fit.initial_angles) == {r.name for r in noisy_recordings}


def test_simulate_recording_plays_the_command_on_the_grid(testbed, noisy_recordings):
    rec = noisy_recordings[1]
    sim = simulate_recording(testbed, rec)
    assert sim.t.shape == rec.t.shape
    direct = simulate(testbed, rec.theta_c, rec.duration, theta0=rec.theta[0])
    assert np.array_equal(sim.theta, direct.theta)
    # sensor noise of the parameters is ignored: the simulation is the model's prediction
    assert np.array_equal(simulate_recording(testbed.replace(NOISE), rec).theta_meas, sim.theta_meas)


def test_batched_and_looped_simulations_give_the_same_fit(testbed, noisy_recordings):
    recs = noisy_recordings[1:]
    a = fit_grey_box(testbed, recs, ["actuator.coulomb", "actuator.viscous"], sim_mode="batch")
    b = fit_grey_box(testbed, recs, ["actuator.coulomb", "actuator.viscous"], sim_mode="loop")
    for n in a.names:  # the same optimum up to the optimiser's tolerance (far inside 1 stderr)
        assert abs(a.values[n] - b.values[n]) < 0.05 * a.stderr[n]
        assert a.stderr[n] == pytest.approx(b.stderr[n], rel=1e-2)


def test_missing_effect_shows_in_residuals_and_information_criteria(testbed):
    truth = testbed.replace(dict(NOISE, **{"effects.stiction": {"breakaway": 0.03}}))
    recs = _record(truth, (step(math.pi / 6, 4.0), min_jerk(0.6, 2.0, 5.0)), seed0=3)
    without = fit_grey_box(testbed, recs, ["actuator.coulomb", "actuator.viscous"])
    with_ = fit_grey_box(testbed.replace({"effects.stiction": {"breakaway": 0.025}}), recs,
                         ["actuator.coulomb", "actuator.viscous", "effects.stiction.breakaway"])
    assert with_.bic < without.bic - 100
    assert with_.aic < without.aic - 100
    assert with_.values["effects.stiction.breakaway"] == pytest.approx(0.03, rel=0.03)
    assert without.sigma["theta"] > 1.5 * with_.sigma["theta"]
    assert any(not a.white for a in without.residual_analysis())


# -- identifiability --------------------------------------------------------------------------
def test_parameter_without_effect_is_not_identifiable(testbed, noisy_recordings):
    start = testbed.replace({"effects.torque_saturation": {"limit": 100.0}})
    fit = fit_grey_box(start, noisy_recordings[1:2],
                       ["actuator.coulomb", "effects.torque_saturation.limit"])
    assert fit.identifiable["actuator.coulomb"]
    assert not fit.identifiable["effects.torque_saturation.limit"]
    assert any("effects.torque_saturation.limit" in w and "no effect" in w for w in fit.warnings)
    text = report.parameter_table(fit)
    line = next(l for l in text.splitlines() if l.startswith("effects.torque_saturation.limit"))
    assert "NOT IDENTIFIABLE" in line


def test_exchangeable_parameters_are_reported_not_identifiable(testbed, noisy_recordings):
    # width scales rho and EI; density and E scale them separately: one direction is free
    fit = fit_grey_box(testbed, noisy_recordings[1:2],
                       ["link.density", "link.youngs_modulus", "link.width"])
    assert not any(fit.identifiable.values())
    assert fit.condition_number > st.CONDITION_LIMIT
    assert any("near-singular" in w for w in fit.warnings)
    assert any("correlated" in w for w in fit.warnings)


def test_identifiability_rules_on_synthetic_jacobians():
    rng = np.random.default_rng(0)
    J = rng.standard_normal((200, 3))
    J[:, 2] = J[:, 0] + 1e-3 * rng.standard_normal(200)   # nearly the same column
    r = rng.standard_normal(200)
    cov = st.covariance(J, r)
    sd = np.sqrt(np.diag(cov.cov))
    corr = st.correlation_matrix(cov.cov)
    ok, warnings = st.identifiability(["a", "b", "c"], np.array([0.1, 5.0, 0.1]), sd, corr, cov)
    assert ok == {"a": False, "b": True, "c": False}
    assert abs(corr[0, 2]) > 0.95
    J0 = np.column_stack([J[:, :2], np.zeros(200)])
    cov0 = st.covariance(J0, r)
    assert np.isinf(cov0.cov[2, 2]) and np.isfinite(cov0.cov[0, 0])


# -- bootstrap ------------------------------------------------------------------------------
def test_bootstrap_widens_friction_uncertainty(testbed, noisy_recordings):
    fit = fit_grey_box(testbed, noisy_recordings[1:], ["actuator.coulomb", "actuator.viscous"])
    b = bootstrap(fit, n=6, seed=100)
    assert b.samples.shape == (6, 2) and b.n_failed == 0
    # noise through the servo moves the stick positions: the spread exceeds the white-noise stderr
    assert b.stderr["actuator.coulomb"] > 1.2 * fit.stderr["actuator.coulomb"]
    for n in fit.names:
        assert abs(fit.values[n] - testbed.get(n)) < 4 * b.stderr[n] + 4 * fit.stderr[n]


# -- residual analysis ----------------------------------------------------------------------
def test_residual_analysis_detects_colour_and_input_correlation():
    rng = np.random.default_rng(1)
    n = 600
    u = np.cumsum(rng.standard_normal(n))  # a slowly varying input
    white = rng.standard_normal(n)
    a = residual_analysis(None, white, u)
    assert a.white and a.independent and a.passed
    assert a.autocorrelation[0] == pytest.approx(1.0)
    assert a.autocorr_band == pytest.approx(2.5758 / math.sqrt(n), rel=1e-3)
    ar = np.zeros(n)
    for k in range(1, n):
        ar[k] = 0.8 * ar[k - 1] + white[k]
    assert not residual_analysis(None, ar, u).white
    leak = white + 0.5 * np.concatenate([np.zeros(3), np.diff(u)[:n - 3]]) * 3
    b = residual_analysis(None, leak, np.concatenate([[0.0], np.diff(u)]))
    assert not b.independent and b.cross_outside > 0


def test_residual_analysis_uses_torque_when_command_is_constant(testbed):
    rec = Recording.from_sim(simulate(testbed, step(0.5, 3.0)), "s")
    a = residual_analysis(rec, np.random.default_rng(2).standard_normal(len(rec)))
    assert a.input_name == "tau" and a.cross_test_from == 1
    with pytest.raises(IdentificationError, match="few"):
        residual_analysis(None, np.zeros(6), np.arange(6.0))


# -- bad input ------------------------------------------------------------------------------
def _short(testbed, seconds):
    return Recording.from_sim(simulate(testbed, step(0.5, seconds)), "short")


def test_nan_recording_fails_clearly(testbed):
    rec = Recording.from_sim(simulate(testbed, step(0.5, 3.0)), "bad.bag")
    rec.theta[40:43] = np.nan
    for fn in (lambda: fit_second_order([rec]),
               lambda: fit_grey_box(testbed, [rec], ["actuator.coulomb"])):
        with pytest.raises(IdentificationError) as e:
            fn()
        msg = str(e.value)
        assert "bad.bag" in msg and "theta" in msg and "NaN" in msg and "sample 40" in msg


def test_too_short_recording_fails_clearly(testbed):
    for fn in (lambda: fit_second_order([_short(testbed, 0.4)]),
               lambda: fit_grey_box(testbed, [_short(testbed, 0.4)], ["actuator.coulomb"])):
        with pytest.raises(IdentificationError, match=r"'short'.*too short"):
            fn()


def test_other_bad_inputs(testbed):
    rec = _short(testbed, 3.0)
    with pytest.raises(IdentificationError, match="no recordings"):
        fit_grey_box(testbed, [], ["actuator.coulomb"])
    with pytest.raises(IdentificationError, match="50 Hz"):
        fit_grey_box(testbed.replace({"servo.rate": 100.0}), [rec], ["actuator.coulomb"])
    with pytest.raises(ParameterError, match="actuator.friction"):
        fit_grey_box(testbed, [rec], ["actuator.friction"])
    with pytest.raises(ParameterError, match="stiction.*not switched on"):
        fit_grey_box(testbed, [rec], ["effects.stiction.breakaway"])
    with pytest.raises(ParameterError, match="sensor.noise_theta"):
        fit_grey_box(testbed, [rec], ["sensor.noise_theta"])
    with pytest.raises(IdentificationError, match="outside its bounds"):
        fit_grey_box(testbed, [rec], ["actuator.coulomb"], bounds={"actuator.coulomb": (0.03, 0.1)})
    with pytest.raises(IdentificationError, match="must stay > 0"):
        free_parameters(testbed, ["actuator.inertia"], {"actuator.inertia": (0.0, 1.0)})
    with pytest.raises(IdentificationError, match="listed twice"):
        free_parameters(testbed, ["actuator.inertia", "actuator.inertia"])
    idle = Recording("idle", rec.t, np.zeros(len(rec)), np.zeros(len(rec)), np.zeros(len(rec)),
                     np.zeros(len(rec)))
    with pytest.raises(IdentificationError, match="no excitation"):
        check_recordings([idle])
    jittered = Recording("jit", rec.t * 1.2, rec.theta_c, rec.theta, rec.theta_dot, rec.tau)
    with pytest.raises(IdentificationError, match="grid"):
        check_recordings([jittered])


def test_bounds_keep_parameters_physical(testbed, noisy_recordings):
    fit = fit_grey_box(testbed.replace({"actuator.coulomb": 0.01}), noisy_recordings[1:2],
                       ["actuator.coulomb"], bounds={"actuator.coulomb": (0.005, 0.015)})
    assert fit.values["actuator.coulomb"] == pytest.approx(0.015, rel=1e-6)
    assert not fit.identifiable["actuator.coulomb"]
    assert any("upper bound" in w for w in fit.warnings)
    fp = {f.name: f for f in free_parameters(testbed.replace({"actuator.coulomb": 0.0}),
                                             ["actuator.coulomb", "link.structural_damping"])}
    assert not fp["actuator.coulomb"].log and fp["actuator.coulomb"].lower == 0.0
    assert fp["link.structural_damping"].log and fp["link.structural_damping"].upper <= 1.0


# -- outputs --------------------------------------------------------------------------------
def test_parameter_file_and_json(tmp_path, perturbed_fit, testbed):
    path = tmp_path / "identified.yaml"
    report.write_params(perturbed_fit, path, command="flexlink identify a b c")
    back = load_params(path)
    for n, v in perturbed_fit.values.items():
        assert back.get(n) == pytest.approx(v, rel=1e-12)
    ident = back.meta["identification"]
    assert ident["command"] == "flexlink identify a b c"
    assert ident["free"] == list(DEFAULT_FREE)
    assert set(ident["stderr"]) == set(DEFAULT_FREE)
    assert ident["recordings"] == ["rec0", "rec1", "rec2"]
    d = json.loads(json.dumps(report.to_json(perturbed_fit), default=float))
    assert d["model"] == "high_fidelity"
    assert set(d["params"]) == set(d["stderr"]) == set(DEFAULT_FREE)
    assert {"bag", "signal", "rmse", "nrmse"} <= set(d["fit"][0])
    assert len(d["residual_analysis"]) == 6


def test_second_order_json_and_yaml(tmp_path, testbed):
    rec = Recording.from_sim(simulate(testbed, step(math.pi / 2, 6.0)), "step")
    fit = fit_second_order([rec], (0.0, 6.0))
    d = report.to_json(fit)
    assert d["model"] == "second_order"
    assert d["params"]["wn"] == fit.wn and d["params"]["zeta"] == fit.zeta
    assert set(d["stderr"]) == {"wn", "zeta"}
    report.write_params(fit, tmp_path / "so.yaml")
    back = load_params(tmp_path / "so.yaml")
    assert back.model.type == "second_order"
    assert back.second_order.wn == pytest.approx(fit.wn)
    assert "wn (rad/s)" in report.summary(fit)


def test_plots_are_png(tmp_path, perturbed_fit):
    from flexlink_ros.identification.plots import plot_fit
    files = plot_fit(perturbed_fit, tmp_path / "plots")
    assert len(files) == 6
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 10_000


def test_summary_mentions_everything(perturbed_fit):
    text = report.summary(perturbed_fit)
    for word in ("actuator.inertia", "stderr", "NRMSE", "Ljung-Box", "correlated", "AIC"):
        assert word in text

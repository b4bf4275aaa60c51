"""Optimized slews: design models, exact gradients, the paper's formulations, failures."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.errors import OptimizationError
from flexlink_ros.optimization import (HighFidelityDesignModel, SecondOrderDesignModel,
                                       SlewProblem, closed_loop_modes, optimize,
                                       rate_at_ticks, rate_to_samples, solve_stage)
from flexlink_ros.optimization.formulations import (SecondOrderFormulation, Stage1Formulation,
                                                    Stage2Formulation)
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import from_rates, simulate

TARGET = math.pi / 2
STICTION_BAND = 0.020 / 1.2579  # cd / Kp, rad (0.91 deg)


@pytest.fixture(scope="module")
def params():
    return testbed_params()


@pytest.fixture(scope="module")
def designs(params):
    """The paper's two designs of 90 deg in 2 s with 20 intervals, played on the plant."""
    return {m: optimize(params, SlewProblem(), m) for m in ("second_order", "high_fidelity")}


def _wiggly(problem, seed=0):
    rng = np.random.default_rng(seed)
    return problem.ramp() * (1.0 + 0.4 * rng.standard_normal(problem.intervals))


def _central(f, u, d=1e-6):
    cols = []
    for j in range(u.size):
        e = np.zeros_like(u)
        e[j] = d
        cols.append((np.asarray(f(u + e)) - np.asarray(f(u - e))) / (2 * d))
    return np.stack(cols, axis=-1)


# -- the command the controls make -------------------------------------------------------------

@pytest.mark.parametrize("tf,intervals", [(2.0, 20), (2.0, 7), (1.0, 50), (0.5, 3)])
def test_rate_to_samples_matches_from_rates(tf, intervals):
    u = np.random.default_rng(intervals).standard_normal(intervals)
    S = rate_to_samples(tf, intervals, 50.0)
    np.testing.assert_allclose(S @ u, from_rates(u, tf, rate=50.0), atol=1e-13)


def test_rate_at_ticks_is_the_interval_rate_and_zero_at_tf():
    u = np.arange(1.0, 5.0)
    w = rate_at_ticks(u, 0.4, 50.0)  # 4 intervals of 0.1 s = 5 ticks each
    assert w.size == 21
    np.testing.assert_array_equal(w[:5], 1.0)
    np.testing.assert_array_equal(w[15:20], 4.0)
    assert w[-1] == 0.0


# -- design models ---------------------------------------------------------------------------

def test_second_order_design_model_is_what_simulate_runs(params):
    pr = SlewProblem()
    dm = SecondOrderDesignModel(params, pr)
    u = _wiggly(pr)
    res = simulate(params.replace({"model.type": "second_order"}), from_rates(u, pr.tf), pr.tf)
    np.testing.assert_allclose(dm.final_state(u), [res.theta[-1], res.theta_dot[-1]], atol=1e-12)
    np.testing.assert_allclose(dm.trajectory(u)[:, 0], res.theta, atol=1e-12)


@pytest.mark.parametrize("form,centrifugal,shape", [
    ("lagrangian", True, "polynomial"), ("paper", True, "polynomial"),
    ("lagrangian", False, "polynomial"), ("lagrangian", True, "clamped_free")])
def test_high_fidelity_design_model_equals_the_plant_without_coulomb(params, form, centrifugal,
                                                                     shape):
    """With cd = 0 the design model and the plant are the same equations and the same RK4
    (model.mode_shape included)."""
    p = params.replace({"actuator.coulomb": 0.0, "model.form": form,
                        "model.centrifugal_stiffening": centrifugal, "model.mode_shape": shape})
    pr = SlewProblem()
    dm = HighFidelityDesignModel(p, pr)
    u = _wiggly(pr, 3)
    tr = dm.simulate(u)
    res = simulate(p, from_rates(u, pr.tf), pr.tf)
    np.testing.assert_allclose(tr.state[:, 0], res.theta, atol=1e-10)
    np.testing.assert_allclose(dm.tip(tr.state[:, 1]), res.tip, atol=1e-11)
    np.testing.assert_allclose(tr.tau, res.tau[:-1], atol=1e-9)
    if shape != "polynomial":   # and the shape matters
        poly = simulate(p.replace({"model.mode_shape": "polynomial"}), from_rates(u, pr.tf), pr.tf)
        assert np.max(np.abs(poly.tip - res.tip)) > 1e-7


def test_high_fidelity_design_model_tracks_the_stick_slip_plant(params):
    """Smooth friction stands in for stick-slip: close on a slew, not identical."""
    pr = SlewProblem()
    dm = HighFidelityDesignModel(params, pr)
    u = pr.ramp()
    tr = dm.simulate(u)
    res = simulate(params, from_rates(u, pr.tf), pr.tf)
    assert np.max(np.abs(tr.state[:, 0] - res.theta)) < math.radians(0.3)
    assert np.max(np.abs(dm.tip(tr.state[:, 1]) - res.tip)) < 1e-3


@pytest.mark.parametrize("form", ["lagrangian", "paper"])
def test_sensitivities_match_central_differences(params, form):
    pr = SlewProblem(intervals=10, torque_limit=1.0)
    dm = HighFidelityDesignModel(params.replace({"model.form": form}), pr)
    u = _wiggly(pr, 1)
    tr = dm.simulate(u, sensitivities=True)
    plain = dm.simulate(u)
    np.testing.assert_array_equal(tr.state, plain.state)
    fd_end = _central(lambda x: dm.simulate(x).state[-1], u)
    fd_mid = _central(lambda x: dm.simulate(x).state[50], u)
    fd_tau = _central(lambda x: dm.simulate(x).tau, u)
    for exact, fd in ((tr.dstate[-1], fd_end), (tr.dstate[50], fd_mid), (tr.dtau, fd_tau)):
        scale = np.max(np.abs(fd), axis=-1, keepdims=True) + 1e-12
        assert np.max(np.abs(exact - fd) / scale) < 1e-6


@pytest.mark.parametrize("kind", ["second_order", "stage1", "stage2"])
def test_formulation_gradients_match_central_differences(params, kind):
    pr = SlewProblem(intervals=8, torque_limit=0.5)
    u = _wiggly(pr, 2)
    if kind == "second_order":
        form = SecondOrderFormulation(SecondOrderDesignModel(params, pr), pr)
    else:
        cls = Stage1Formulation if kind == "stage1" else Stage2Formulation
        form = cls(HighFidelityDesignModel(params, pr), pr, pr.torque_limit)
    ev = form.evaluate(u, gradients=True)
    fresh = lambda x: form._evaluate(x, False)  # noqa: E731 - bypass the cache
    checks = [(ev.cost_grad, _central(lambda x: fresh(x).cost, u)),
              (ev.eq_jac, _central(lambda x: fresh(x).eq, u))]
    if ev.ineq.size:
        checks.append((ev.ineq_jac, _central(lambda x: fresh(x).ineq, u)))
    for exact, fd in checks:
        scale = np.max(np.abs(fd)) + 1e-12
        assert np.max(np.abs(exact - fd)) / scale < 1e-6


# -- the paper's formulations --------------------------------------------------------------

def test_second_order_design_meets_its_constraints_on_the_design_model(params, designs):
    r = designs["second_order"]
    assert r.success and r.iterations >= 1
    assert max(abs(v) for v in r.constraint_residuals.values()) < 1e-8
    # independent check: the sampled command on the second-order loop
    res = simulate(params.replace({"model.type": "second_order"}), r.theta_c, r.tf)
    assert abs(res.theta[-1] - TARGET) < 1e-8
    assert abs(res.theta_dot[-1]) < 1e-8          # the cost 5 theta_dot(tf)^2 reached 0
    assert abs(r.theta_c[-1] - TARGET) < 1e-12
    assert r.theta_c[0] == 0.0 and r.t.size == 101


def test_high_fidelity_design_meets_its_constraints_on_the_design_model(params, designs):
    r = designs["high_fidelity"]
    assert r.success and [s.name for s in r.stages] == ["high_fidelity_stage1",
                                                        "high_fidelity_stage2"]
    assert set(r.constraint_residuals) == {"theta_tf_rad", "tip_tf_m", "tip_rate_tf_m_s",
                                           "theta_c_tf_rad"}
    assert max(abs(v) for v in r.constraint_residuals.values()) < 1e-8
    # re-run the design model on the answer, independently of the solver's bookkeeping
    dm = HighFidelityDesignModel(params, SlewProblem())
    end = dm.simulate(r.u).state[-1]
    assert abs(end[0] - TARGET) < 1e-8
    assert abs(dm.tip(end[1])) < 1e-8 and abs(dm.tip(end[3])) < 1e-8
    assert r.stages[1].cost < r.stages[0].cost  # stage 2 starts where stage 1 stopped


def test_the_paper_story_second_order_stops_short_high_fidelity_does_not(designs):
    so, hf = designs["second_order"].playback, designs["high_fidelity"].playback
    assert abs(hf.final_error_rad) < STICTION_BAND
    assert abs(hf.final_error_rad) < 0.2 * abs(so.final_error_rad)
    assert so.final_error_rad > math.radians(0.2)  # friction stops it short of the target
    assert hf.residual_tip_max_m < 1e-3
    assert hf.residual_tip_max_m < 0.2 * so.residual_tip_max_m
    assert hf.overshoot_rad < math.radians(0.1)


def test_starting_guess_is_the_ramp_and_picks_the_second_order_optimum(params):
    """The second-order problem has a family of exact optima; the ramp start is documented."""
    pr = SlewProblem()
    form = SecondOrderFormulation(SecondOrderDesignModel(params, pr), pr)
    a = solve_stage(form, pr.ramp())
    other = pr.ramp() * (1 + 0.5 * np.sin(np.arange(pr.intervals)))
    b = solve_stage(SecondOrderFormulation(SecondOrderDesignModel(params, pr), pr), other)
    assert a.success and b.success and a.cost < 1e-12 and b.cost < 1e-12
    assert np.max(np.abs(a.u - b.u)) > 1e-3  # a different, equally optimal answer
    np.testing.assert_allclose(optimize(params, pr, "second_order", play=False).u, a.u)


def test_preconditioning_changes_speed_not_the_answer(params):
    pr = SlewProblem(intervals=10)
    dm = HighFidelityDesignModel(params, pr)
    a = solve_stage(Stage1Formulation(dm, pr, None), pr.ramp(), precondition=True)
    b = solve_stage(Stage1Formulation(dm, pr, None), pr.ramp(), precondition=False)
    assert a.success and b.success
    assert a.iterations < b.iterations
    np.testing.assert_allclose(a.u, b.u, rtol=1e-4, atol=1e-4 * np.max(np.abs(a.u)))


def test_finite_difference_gradients_reach_the_same_second_order_answer(params):
    a = optimize(params, SlewProblem(), "second_order", play=False)
    b = optimize(params, SlewProblem(), "second_order", gradient="finite_difference",
                 play=False)
    assert b.success
    np.testing.assert_allclose(a.u, b.u, atol=1e-5)
    assert b.stages[0].gradient_evaluations == 0 and b.stages[0].evaluations > a.iterations


def test_torque_limit_is_respected_on_the_design_model_and_the_plant(params):
    r = optimize(params, SlewProblem(torque_limit=0.15))
    assert r.success
    assert r.info["design_peak_torque_nm"] <= 0.15 + 1e-8
    assert r.playback.peak_torque_nm < 0.15 * 1.05
    assert abs(r.playback.final_error_rad) < STICTION_BAND


def test_torque_saturation_effect_becomes_the_design_bound(params):
    p = params.replace({"effects.torque_saturation": {"limit": 0.16}})
    assert SlewProblem().design_torque_limit(p) == 0.16
    r = optimize(p, SlewProblem())
    assert r.info["design_peak_torque_nm"] <= 0.16 + 1e-8


def test_closed_loop_modes_are_the_servo_mode_and_the_flexible_mode(params):
    modes = {m.name: m for m in closed_loop_modes(params)}
    assert set(modes) == {"servo", "flexible"}
    # physics.md: second-order fit of the step wn ~ 4.147 rad/s; flexible mode between the
    # clamped (10.42) and a little above the hub-free (12.27) frequency
    assert abs(modes["servo"].wn - 4.147) < 0.1
    assert 10.4 < modes["flexible"].wn < 13.5
    assert 0.0 < modes["flexible"].zeta < 0.1


# -- failures are errors with a reason, never a silent bad trajectory ------------------------

@pytest.mark.parametrize("changes,model,words", [
    ({"target": 10.0}, "high_fidelity", "target"),
    ({"target": 0.0}, "high_fidelity", "target"),
    ({"target": float("nan")}, "second_order", "target"),
    ({"tf": 0.0}, "high_fidelity", "tf"),
    ({"tf": -1.0}, "second_order", "tf"),
    ({"tf": 2.01}, "high_fidelity", "servo periods"),
    ({"intervals": 0}, "high_fidelity", "intervals"),
    ({"intervals": 101}, "second_order", "intervals"),
    ({"effort_weight": -0.5}, "high_fidelity", "weights must be >= 0"),
    ({"stage1_weights": (1.0, -1.0, 1.0)}, "high_fidelity", "stage1_weights"),
    ({"terminal_weight": -5.0}, "second_order", "terminal_weight"),
    ({"torque_limit": 0.0}, "high_fidelity", "torque_limit"),
    ({"torque_limit": 0.2}, "second_order", "no torque"),
    ({"friction_smoothing": 1e-5}, "high_fidelity", "RK4"),
])
def test_bad_problems_raise_a_clear_optimization_error(params, changes, model, words):
    with pytest.raises(OptimizationError, match=words):
        optimize(params, SlewProblem().with_(**changes), model)


def test_unknown_model_and_problem_field_are_rejected(params):
    with pytest.raises(OptimizationError, match="model"):
        optimize(params, SlewProblem(), "third_order")
    with pytest.raises(OptimizationError, match="unknown problem field"):
        SlewProblem().with_(targte=1.0)


def test_infeasible_torque_limit_fails_with_the_reason_and_no_trajectory_is_returned(params):
    with pytest.raises(OptimizationError, match=r"torque|too fast") as info:
        optimize(params, SlewProblem(tf=0.5, torque_limit=0.3))
    failed = info.value.result
    assert failed.success is False and failed.playback is None
    assert "stage1" in failed.message or "stage2" in failed.message
    r = optimize(params, SlewProblem(tf=0.5, torque_limit=0.3), raise_on_failure=False)
    assert r.success is False


def test_second_order_without_its_section_is_rejected(params):
    p = params.replace(second_order=None)
    with pytest.raises(OptimizationError, match="second_order"):
        optimize(p, SlewProblem(), "second_order")


def test_a_design_beyond_the_one_mode_range_is_refused(params):
    with pytest.raises(OptimizationError, match="tip"):
        optimize(params, SlewProblem(tf=0.2, intervals=10))


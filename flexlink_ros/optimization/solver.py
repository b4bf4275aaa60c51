"""SLSQP on the formulations, the two-stage high-fidelity design, and the checks on the answer.

SLSQP (Kraft's sequential least-squares QP, a Han-Powell quasi-Newton SQP method like the
paper's VF02AD) gets exact gradients from the design models. ``gradient='finite_difference'``
runs plain SLSQP with scipy's forward differences instead (for the benchmark). Every answer is
re-evaluated on the design model and accepted only if SLSQP converged, the equality residuals
are within ``problem.constraint_tolerance`` and the torque bound holds; otherwise
:class:`OptimizationError` says why (the error's ``result`` attribute holds the failed result).
"""
from __future__ import annotations

import math
import time

import numpy as np
from scipy.optimize import minimize

from ..errors import OptimizationError, SimulationError
from ..params import Params
from ..blas import single_blas_thread
from .design_models import HighFidelityDesignModel, SecondOrderDesignModel
from .formulations import (Formulation, SecondOrderFormulation, Stage1Formulation,
                           Stage2Formulation)
from .problem import MODELS, SlewProblem, rate_at_ticks, rate_to_samples
from .robust import robust_formulation
from .results import DesignResult, StageReport, playback

GRADIENTS = ("exact", "finite_difference")
# Beyond about a tenth of L the single assumed mode and the small-deflection terms of eq. 3 lose
# accuracy (a 90 deg step bends the tip ~0.4 L): designs beyond it get a warning.
ACCURATE_TIP_FRACTION = 0.1


def solve_stage(form: Formulation, u0: np.ndarray, *, gradient: str = "exact",
                precondition: bool = True) -> StageReport:
    """Minimise one formulation with SLSQP from u0; never raises on non-convergence.

    With ``precondition`` (and a formulation that offers ``curvature``), SLSQP works on
    x with u = u0 + P x, where P P^T is the inverse of the formulation's Gauss-Newton curvature
    at u0: SLSQP's quasi-Newton matrix then starts out close to the true Hessian instead of the
    identity, which takes the testbed's stage 1 from ~120 to ~6 iterations. The problem is
    the same; the gradients are mapped exactly (d/dx = P^T d/du). The curvature comes from one
    design-model run with sensitivities, also when ``gradient='finite_difference'``.

    Returns
    -------
    StageReport
        With ``success`` True only if SLSQP converged and the design model meets the
        constraints to ``problem.constraint_tolerance`` (and the torque bound, if any).
    """
    if gradient not in GRADIENTS:
        raise OptimizationError(f"gradient = {gradient!r}: must be one of {', '.join(GRADIENTS)}")
    with single_blas_thread():
        return _solve_stage(form, u0, gradient, precondition)


def _solve_stage(form: Formulation, u0, gradient: str, precondition: bool) -> StageReport:
    pr = form.problem
    exact = gradient == "exact"
    u0 = np.asarray(u0, dtype=float)
    start = time.perf_counter()
    P = None
    if precondition and hasattr(form, "curvature"):
        P = _preconditioner(form.curvature(form.evaluate(u0, True)))
    to_u = (lambda x: u0 + P @ x) if P is not None else (lambda x: x)
    pull = (lambda g: P.T @ g) if P is not None else (lambda g: g)
    pull_jac = (lambda jac: jac @ P) if P is not None else (lambda jac: jac)

    def cost(x):
        return form.evaluate(to_u(x), exact).cost

    def cost_grad(x):
        return pull(form.evaluate(to_u(x), True).cost_grad)

    def eq(x):
        return form.evaluate(to_u(x), exact).eq

    def eq_jac(x):
        return pull_jac(form.evaluate(to_u(x), True).eq_jac)

    def ineq(x):
        return form.evaluate(to_u(x), exact).ineq

    def ineq_jac(x):
        return pull_jac(form.evaluate(to_u(x), True).ineq_jac)

    x0 = np.zeros_like(u0) if P is not None else u0
    cons = [{"type": "eq", "fun": eq, **({"jac": eq_jac} if exact else {})}]
    if form.evaluate(u0).ineq.size:
        cons.append({"type": "ineq", "fun": ineq, **({"jac": ineq_jac} if exact else {})})
    with np.errstate(all="ignore"):
        try:
            res = minimize(cost, x0, jac=cost_grad if exact else None,
                           constraints=cons, method="SLSQP",
                           options={"maxiter": int(pr.max_iterations), "ftol": float(pr.ftol)})
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            raise OptimizationError(f"{form.name}: SLSQP stopped: {exc}") from None
    wall = time.perf_counter() - start
    u = to_u(np.asarray(res.x, dtype=float))
    ev = form.evaluate(u)
    residuals = form.residuals_si(ev)
    scaled = float(np.max(np.abs(ev.eq))) if ev.eq.size else 0.0
    worst_si = max((abs(v) for v in residuals.values()), default=0.0)
    torque_violation = float(max(0.0, -np.min(ev.ineq))) if ev.ineq.size else 0.0
    finite = bool(np.all(np.isfinite(u)) and math.isfinite(ev.cost))
    ok = bool(res.success) and finite
    reasons = []
    if not res.success:
        reasons.append(f"SLSQP did not converge: {res.message}")
    if not finite:
        reasons.append("the design model produced non-finite values")
    tol = pr.constraint_tolerance
    if finite and max(scaled, worst_si) > tol:
        worst = max(residuals, key=lambda k: abs(residuals[k]))
        reasons.append(f"constraint {worst} = {residuals[worst]:.3g} exceeds the tolerance "
                       f"{tol:g}")
        ok = False
    if torque_violation > tol:
        reasons.append(f"the torque bound is exceeded by {torque_violation:.3g} N m")
        ok = False
    message = str(res.message) if ok else "; ".join(reasons)
    return StageReport(name=form.name, u=u, cost=float(ev.cost), constraint_residuals=residuals,
                       torque_violation_nm=torque_violation, iterations=int(res.nit),
                       evaluations=form.evaluations, gradient_evaluations=form.gradient_evaluations,
                       solve_time_s=wall, success=ok, message=message,
                       evaluation=ev)


def optimize(params: Params, problem: SlewProblem | None = None, model: str = "high_fidelity",
             *, gradient: str = "exact", play: bool = True, window: float = 4.0,
             raise_on_failure: bool = True, precondition: bool = True) -> DesignResult:
    """Design a rest-to-rest slew with the paper's formulation for ``model``.

    Parameters
    ----------
    params : Params
        The testbed parameter file: the design model is built from it, and the answer is
        played on its stick-slip plant (with its effects) for the reported figures.
    problem : SlewProblem, optional
        Target, tf, N and weights; defaults to the paper's 90 deg in 2 s with 20 intervals.
    model : {'second_order', 'high_fidelity'}
        'second_order': one SLSQP solve on the second-order closed loop from the constant-rate
        ramp. 'high_fidelity': stage 1 from the ramp, stage 2 from stage 1's answer, on the
        sampled-PD flexible design model with smooth Coulomb friction; with a robust range
        in ``problem`` (robust_frequency, ...), a third stage from stage 2's answer: the
        robust design of :mod:`~flexlink_ros.optimization.robust`.
    gradient : {'exact', 'finite_difference'}
        Exact forward-sensitivity gradients, or scipy's finite differences (plain SLSQP).
    precondition : bool
        Let SLSQP work in variables scaled by the Gauss-Newton curvature at the start (see
        :func:`solve_stage`); False runs SLSQP on u itself.
    play : bool
        Play the answer on the plant (duration tf + window) and fill ``result.playback``.
    raise_on_failure : bool
        Raise OptimizationError (with ``.result``) when a stage fails; else return the failed
        result with ``success`` False.

    Returns
    -------
    DesignResult
        t, theta_c (the servo-rate samples the player sends over [0, tf]), u, cost, residuals,
        iterations, wall time, stage reports and playback metrics.

    Raises
    ------
    OptimizationError
        Bad problem (target out of range, tf <= 0, N = 0, negative weights, ...) or a failed
        or infeasible solve; the message says which and why.
    """
    with single_blas_thread():
        return _optimize(params, problem, model, gradient, play, window, raise_on_failure,
                         precondition)


def _optimize(params, problem, model, gradient, play, window, raise_on_failure, precondition):
    problem = problem or SlewProblem()
    if model not in MODELS:
        raise OptimizationError(f"model = {model!r}: must be one of {', '.join(MODELS)}")
    problem.validate(params, model)
    if model == "second_order" and params.second_order is None:
        raise OptimizationError(f"{params.source}: the second_order model needs the "
                                "'second_order' section (wn, zeta) in the parameter file")
    if model == "second_order" and problem.torque_limit is not None:
        raise OptimizationError("torque_limit: the second-order model has no torque to bound; "
                                "use the high_fidelity model for a torque-limited design")
    u0 = problem.ramp()
    stages: list[StageReport] = []
    start = time.perf_counter()
    if model == "second_order":
        form = SecondOrderFormulation(SecondOrderDesignModel(params, problem), problem)
        stages.append(solve_stage(form, u0, gradient=gradient, precondition=precondition))
    else:
        dm = HighFidelityDesignModel(params, problem)
        limit = problem.design_torque_limit(params)
        s1 = solve_stage(Stage1Formulation(dm, problem, limit), u0, gradient=gradient,
                         precondition=precondition)
        stages.append(s1)
        if s1.success:
            s2 = solve_stage(Stage2Formulation(dm, problem, limit), s1.u, gradient=gradient,
                             precondition=precondition)
            stages.append(s2)
            if s2.success and problem.robust:
                # the robust design starts from the paper's answer and may use at most
                # robust_torque_ratio times its peak torque
                peak = float(np.max(np.abs(s2.evaluation.extra["trajectory"].tau)))
                bound = problem.robust_torque_ratio * peak
                robust_limit = bound if limit is None else min(limit, bound)
                form3 = robust_formulation(params, problem, dm, robust_limit)
                stages.append(solve_stage(form3, s2.u, gradient=gradient,
                                          precondition=precondition))
    total = time.perf_counter() - start
    last = stages[-1]
    info = {}
    if model == "high_fidelity" and last.success:
        # the one-mode design model is only trusted while the tip stays within the bound the
        # plant enforces (model.max_tip_fraction of L)
        tr = last.evaluation.extra["trajectory"]
        peak_tip = float(np.max(np.abs(dm.tip(tr.state[:, dm.Q]))))
        info = {"design_peak_tip_m": peak_tip,
                "design_peak_torque_nm": float(np.max(np.abs(tr.tau)))}
        if problem.robust:
            extra = last.evaluation.extra
            info["robust"] = {
                "uncertainty": problem.uncertainty().as_dict(),
                "weight": float(problem.robust_weight),
                "torque_ratio": float(problem.robust_torque_ratio),
                "torque_limit_nm": last_form_limit(stages),
                "samples": problem.uncertainty().samples(),
                "penalty": extra["robust_penalty"],
                "design_residual_tip_m": extra["sample_residual_tip_m"],
                "design_hub_error_rad": extra["sample_hub_error_rad"]}
        bound = params.model.max_tip_fraction * params.link.length
        if peak_tip > ACCURATE_TIP_FRACTION * params.link.length and peak_tip <= bound:
            info["warning"] = (f"the design bends the tip {peak_tip * 1000:.0f} mm (> "
                               f"{ACCURATE_TIP_FRACTION:g} L): the one-mode design model is "
                               "inaccurate there; expect the plant to differ (longer tf helps)")
        if peak_tip > bound:
            last.success = False
            last.message = (f"the design bends the tip {peak_tip * 1000:.1f} mm, beyond the "
                            f"one-mode model's validity bound {bound * 1000:.1f} mm "
                            f"(model.max_tip_fraction of L): use a longer tf")
    expected = 1 if model == "second_order" else (3 if problem.robust else 2)
    success = all(s.success for s in stages) and len(stages) == expected
    rate = params.servo.rate
    n = problem.ticks(rate)
    t = np.arange(n + 1) / rate
    theta_c = rate_to_samples(problem.tf, problem.intervals, rate) @ last.u
    message = last.message if success else f"{last.name}: {last.message}"
    result = DesignResult(
        model=model, target=problem.target, tf=problem.tf, t=t, theta_c=theta_c,
        theta_c_dot=rate_at_ticks(last.u, problem.tf, rate), u=last.u.copy(), cost=last.cost,
        constraint_residuals=dict(last.constraint_residuals),
        iterations=sum(s.iterations for s in stages), solve_time_s=total, success=success,
        message=message, stages=stages, gradient=gradient, rate=rate, info=info)
    if not success:
        if raise_on_failure:
            err = OptimizationError(_failure_text(model, problem, params, last))
            err.result = result
            raise err
        return result
    if play:
        try:
            result.playback, result.playback_series = playback(
                params, result.theta_c, problem.target, problem.tf, window)
        except SimulationError as exc:
            err = OptimizationError(f"{model} design meets its constraints on the design model, "
                                    f"but the plant cannot play it: {exc}")
            result.success = False
            result.message = str(err)
            if not raise_on_failure:
                return result
            err.result = result
            raise err from None
    return result


def last_form_limit(stages: list[StageReport]) -> float | None:
    """The torque bound the last stage was solved with (N m), or None."""
    ev = stages[-1].evaluation
    return None if ev is None else ev.extra.get("torque_limit_nm")


def _failure_text(model: str, problem: SlewProblem, params: Params, stage: StageReport) -> str:
    text = (f"{model} design of {math.degrees(problem.target):.4g} deg in {problem.tf:g} s "
            f"({problem.intervals} intervals) failed in {stage.name} after {stage.iterations} "
            f"iterations: {stage.message}")
    limit = problem.design_torque_limit(params)
    if limit is not None:
        text += f" (with |tau| <= {limit:g} N m the move may be too fast: try a longer tf)"
    return text


def _preconditioner(H: np.ndarray) -> np.ndarray | None:
    """P with P P^T = H^-1 (H symmetric positive definite after a small ridge), or None."""
    H = 0.5 * (H + H.T)
    scale = float(np.trace(H)) / H.shape[0]
    if not (math.isfinite(scale) and scale > 0):
        return None
    try:
        L = np.linalg.cholesky(H + 1e-6 * scale * np.eye(H.shape[0]))
    except np.linalg.LinAlgError:
        return None
    return np.linalg.inv(L).T

"""The paper's optimization problems on the design models, with exact gradients.

Each formulation turns the rate vector u into (cost, equality residuals, inequality margins)
and their Jacobians from one design-model run. Residuals are scaled for SLSQP so that they are
all angles (rad) or angular rates (rad/s): the tip deflection enters as the angle tip / L. The
names and the scale back to SI units are in ``eq_names`` / ``eq_units_per_scaled``.

* :class:`SecondOrderFormulation`: min w theta_dot(tf)^2 s.t. theta(tf) = target,
  theta_c(tf) = target (paper: w = 5).
* :class:`Stage1Formulation`: min int_0^tf w1 theta_dot^2 + w2 (tip/L)^2 + w3 (tip_rate/L)^2 dt
  s.t. theta(tf) = theta_c(tf) = target.
* :class:`Stage2Formulation`: min we int u^2 dt + wt theta_dot(tf)^2 s.t. theta(tf) = target,
  q(tf) = 0, q_dot(tf) = 0, theta_c(tf) = target (paper: we = 0.5, wt = 20).
* The robust variant (opt-in, any ``robust_*`` range > 0) is
  :class:`~flexlink_ros.optimization.robust.RobustSlewFormulation`.

With a torque bound, the high-fidelity stages add |tau_k| <= limit at every servo tick of [0, tf).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .design_models import HighFidelityDesignModel, SecondOrderDesignModel
from .problem import SlewProblem


@dataclass
class Evaluation:
    """Cost, equality residuals (== 0) and inequality margins (>= 0) at one u, with Jacobians."""

    cost: float
    eq: np.ndarray
    ineq: np.ndarray
    cost_grad: np.ndarray | None = None
    eq_jac: np.ndarray | None = None
    ineq_jac: np.ndarray | None = None
    extra: dict | None = None


class Formulation:
    """Base: subclasses define ``name``, ``eq_names``, ``eq_units_per_scaled`` and ``_evaluate``."""

    name = ""
    eq_names: tuple[str, ...] = ()
    eq_units_per_scaled: tuple[float, ...] = ()
    model_kind = ""

    def __init__(self, problem: SlewProblem):
        self.problem = problem
        self.N = problem.intervals
        self.h = problem.interval_length()
        self.evaluations = 0            # design-model runs without gradients
        self.gradient_evaluations = 0   # design-model runs with sensitivities
        self._cache: dict[bytes, Evaluation] = {}

    def evaluate(self, u: np.ndarray, gradients: bool = False) -> Evaluation:
        """Evaluation at u (cached per u, so SLSQP's separate callbacks share one model run)."""
        u = np.ascontiguousarray(u, dtype=float)
        key = u.tobytes()
        hit = self._cache.get(key)
        if hit is not None and (hit.cost_grad is not None or not gradients):
            return hit
        if len(self._cache) > 64:
            self._cache.clear()
        ev = self._evaluate(u, gradients)
        if gradients:
            self.gradient_evaluations += 1
        else:
            self.evaluations += 1
        self._cache[key] = ev
        return ev

    def residuals_si(self, ev: Evaluation) -> dict[str, float]:
        """Equality residuals in SI units, by name."""
        return {name: float(r * s) for name, r, s in zip(self.eq_names, ev.eq,
                                                           self.eq_units_per_scaled)}

    def _evaluate(self, u, gradients):  # pragma: no cover - abstract
        raise NotImplementedError

    # theta_c(tf) = h sum(u): the same linear constraint in every formulation
    def _theta_c_final(self, u):
        return self.h * float(np.sum(u)) - self.problem.target, np.full(self.N, self.h)


class SecondOrderFormulation(Formulation):
    """The paper's second-order problem; linear constraints, quadratic cost (exact gradients)."""

    name = "second_order"
    model_kind = "second_order"
    eq_names = ("theta_tf_rad", "theta_c_tf_rad")
    eq_units_per_scaled = (1.0, 1.0)

    def __init__(self, model: SecondOrderDesignModel, problem: SlewProblem):
        super().__init__(problem)
        self.model = model

    def _evaluate(self, u, gradients):
        G = self.model.final_map
        theta_f, w_f = G @ u
        wt = self.problem.terminal_weight
        rc, grad_c = self._theta_c_final(u)
        ev = Evaluation(cost=float(wt * w_f * w_f),
                        eq=np.array([theta_f - self.problem.target, rc]), ineq=np.zeros(0),
                        extra={"theta_dot_tf": float(w_f)})
        if gradients:
            ev.cost_grad = 2.0 * wt * w_f * G[1]
            ev.eq_jac = np.vstack([G[0], grad_c])
            ev.ineq_jac = np.zeros((0, self.N))
        return ev


class _HighFidelityFormulation(Formulation):
    model_kind = "high_fidelity"

    def __init__(self, model: HighFidelityDesignModel, problem: SlewProblem,
                 torque_limit: float | None):
        super().__init__(problem)
        self.model = model
        self.torque_limit = torque_limit

    def _torque(self, tr, gradients):
        if self.torque_limit is None:
            return np.zeros(0), (np.zeros((0, self.N)) if gradients else None)
        lim = self.torque_limit
        ineq = np.concatenate([lim - tr.tau, lim + tr.tau])
        jac = np.vstack([-tr.dtau, tr.dtau]) if gradients else None
        return ineq, jac


class Stage1Formulation(_HighFidelityFormulation):
    """Stage 1 of the paper's high-fidelity design (a good start for stage 2)."""

    name = "high_fidelity_stage1"
    eq_names = ("theta_tf_rad", "theta_c_tf_rad")
    eq_units_per_scaled = (1.0, 1.0)

    def _evaluate(self, u, gradients):
        m = self.model
        tr = m.simulate(u, sensitivities=gradients)
        end = tr.state[-1]
        rc, grad_c = self._theta_c_final(u)
        ineq, ineq_jac = self._torque(tr, gradients)
        ev = Evaluation(cost=float(end[m.C]), eq=np.array([end[m.THETA] - self.problem.target, rc]),
                        ineq=ineq, extra={"trajectory": tr})
        if gradients:
            dend = tr.dstate[-1]
            ev.cost_grad = dend[m.C].copy()
            ev.eq_jac = np.vstack([dend[m.THETA], grad_c])
            ev.ineq_jac = ineq_jac
        return ev

    def curvature(self, ev: Evaluation) -> np.ndarray:
        """Gauss-Newton Hessian of the cost at ev, from the sensitivities at the ticks.

        The integrand is a weighted sum of squares of state components, so
        H ~ 2 dt sum_k (w1 dW_k^T dW_k + w2 kappa^2 dQ_k^T dQ_k + w3 kappa^2 dV_k^T dV_k).
        """
        m = self.model
        d = ev.extra["trajectory"].dstate
        w1, w2, w3 = m.weights
        k2 = m.kappa ** 2
        H = (w1 * np.einsum("ki,kj->ij", d[:, m.W], d[:, m.W])
             + w2 * k2 * np.einsum("ki,kj->ij", d[:, m.Q], d[:, m.Q])
             + w3 * k2 * np.einsum("ki,kj->ij", d[:, m.V], d[:, m.V]))
        return 2.0 * m.dt * H


class Stage2Formulation(_HighFidelityFormulation):
    """Stage 2: least effort with the link at rest at tf (tip deflection and rate zero)."""

    name = "high_fidelity_stage2"
    eq_names = ("theta_tf_rad", "tip_tf_m", "tip_rate_tf_m_s", "theta_c_tf_rad")

    def __init__(self, model, problem, torque_limit):
        super().__init__(model, problem, torque_limit)
        L = model.length
        self.eq_units_per_scaled = (1.0, L, L, 1.0)  # tip / L (rad) -> tip (m)

    def _evaluate(self, u, gradients):
        m, pr = self.model, self.problem
        tr = m.simulate(u, sensitivities=gradients)
        end = tr.state[-1]
        kap = m.kappa
        w_f = end[m.W]
        rc, grad_c = self._theta_c_final(u)
        ineq, ineq_jac = self._torque(tr, gradients)
        cost = pr.effort_weight * self.h * float(u @ u) + pr.stage2_terminal_weight * w_f * w_f
        eq = np.array([end[m.THETA] - pr.target, kap * end[m.Q], kap * end[m.V], rc])
        ev = Evaluation(cost=float(cost), eq=eq, ineq=ineq, extra={"trajectory": tr})
        if gradients:
            dend = tr.dstate[-1]
            ev.cost_grad = (2.0 * pr.effort_weight * self.h * u
                            + 2.0 * pr.stage2_terminal_weight * w_f * dend[m.W])
            ev.eq_jac = np.vstack([dend[m.THETA], kap * dend[m.Q], kap * dend[m.V], grad_c])
            ev.ineq_jac = ineq_jac
        return ev

    def curvature(self, ev: Evaluation) -> np.ndarray:
        """Gauss-Newton Hessian: 2 we h I + 2 wt dW_f^T dW_f."""
        m, pr = self.model, self.problem
        dw = ev.extra["trajectory"].dstate[-1, m.W]
        return (2.0 * pr.effort_weight * self.h * np.eye(self.N)
                + 2.0 * pr.stage2_terminal_weight * np.outer(dw, dw))

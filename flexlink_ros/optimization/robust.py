"""Robust high-fidelity slews: one command that stays quiet and on target over a set of plants.

The identified model is uncertain: the flexible frequency (link stiffness), the Coulomb level,
the tip mass and the hub inertia each lie in a range around their nominal values. The robust
design (:class:`RobustSlewFormulation`) keeps every constraint of the paper's stage 2 on the
nominal design model, adds a clean stop (hub rate zero at tf, so that with the hub on target
and the link at rest the holding torque is zero and the stick-slip hub sticks exactly there),
and penalises what the same command leaves behind at tf on sampled design models spread over
the uncertainty set (:meth:`Uncertainty.samples`): residual vibration amplitude, hub rate and
hub error. All sampled models run at once in :class:`BatchedDesignModel`, which is the RK4
scheme of :class:`~flexlink_ros.optimization.design_models.HighFidelityDesignModel`
vectorised over parameter sets, with the same exact forward sensitivities.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..errors import OptimizationError
from ..model.flexible import FlexibleLinkModel
from ..params import Params
from .design_models import DesignTrajectory, HighFidelityDesignModel, acceleration_partials
from .formulations import Stage2Formulation
from .problem import SlewProblem

# uncertain quantity -> the parameter-file field it scales
FIELDS = {"frequency": "link.stiffness_scale", "coulomb": "actuator.coulomb",
          "tip_mass": "link.tip_mass", "inertia": "actuator.inertia"}
# a residual tip of this size (m) costs the penalty weight (the robust cost's unit)
REFERENCE_TIP_M = 1e-3
# the frequency line of the samples: this many points besides the nominal one (even)
FREQUENCY_LEVELS = 12
# weight of the sampled hub error (rad) against the residual tip angle (rad)
HUB_ERROR_WEIGHT = 1.0
# weight of the sampled hub rate (as the hub's motion over a vibration period), chosen on the
# testbed: with 1.0 the worst residual tip over +-20 % was 1.03 mm, with 0.3 0.98 mm, the final
# error below 0.1 deg with both
HUB_RATE_WEIGHT = 0.3
# ranges from an identification: this many standard errors either side
DEFAULT_COVERAGE = 3.0


@dataclass(frozen=True)
class Uncertainty:
    """Relative half-widths of the uncertainty set (0 = known exactly).

    Parameters
    ----------
    frequency : float
        Flexible frequency in [1 - r, 1 + r] times nominal (link.stiffness_scale by
        (1 -+ r)^2: the clamped frequency is sqrt(Kqq / Mqq), Kqq ~ EI).
    coulomb : float
        actuator.coulomb in [1 - c, 1 + c] times nominal.
    tip_mass : float
        link.tip_mass in [1 - m, 1 + m] times nominal (moves the flexible frequency too).
    inertia : float
        actuator.inertia (motor and hub) in [1 - j, 1 + j] times nominal.
    """

    frequency: float = 0.0
    coulomb: float = 0.0
    tip_mass: float = 0.0
    inertia: float = 0.0

    @property
    def active(self) -> bool:
        return any(getattr(self, k) > 0 for k in FIELDS)

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in FIELDS}

    def validate(self) -> None:
        for k in FIELDS:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not 0.0 <= v < 1.0:
                raise OptimizationError(f"robust_{k} = {v!r}: the relative uncertainty must be in "
                                        "[0, 1) (0 = known exactly)")

    def samples(self) -> list[dict[str, float]]:
        """Relative errors {quantity: e} of the sampled design models (nominal excluded).

        The flexible frequency on a line of FREQUENCY_LEVELS points from -r to +r, evenly
        spaced without the nominal one (the residual
        vibration of a fixed command oscillates with frequency error, so its ends alone do
        not bound it); every other uncertain quantity at -+ its half-width, each combined
        with the frequency at -r, 0 and +r and with the other quantities' extremes (corners:
        a heavier tip lowers the frequency further, a softer link and a lighter tip cancel).
        """
        r = self.frequency
        out: list[dict[str, float]] = []
        if r > 0:
            for x in np.linspace(-1.0, 1.0, FREQUENCY_LEVELS + 1):
                if abs(x) > 1e-12:
                    out.append({"frequency": float(x) * r})
        others = [k for k in ("coulomb", "tip_mass", "inertia") if getattr(self, k) > 0]
        if not others:
            return out
        freqs = (-r, 0.0, r) if r > 0 else (0.0,)
        for signs in itertools.product((-1.0, 1.0), repeat=len(others)):
            for f in freqs:
                s = {k: sg * getattr(self, k) for k, sg in zip(others, signs)}
                if f:
                    s["frequency"] = f
                out.append(s)
        return out

    @staticmethod
    def apply(params: Params, errors: dict[str, float]) -> Params:
        """The parameter set with each quantity off by its relative error."""
        changes = {}
        for k, e in errors.items():
            name = FIELDS[k]
            section, field = name.split(".")
            base = getattr(getattr(params, section), field)
            changes[name] = base * ((1.0 + e) ** 2 if k == "frequency" else (1.0 + e))
        return params.replace(changes) if changes else params

    @classmethod
    def from_identification(cls, result: dict, coverage: float = DEFAULT_COVERAGE,
                            source: str = "identification result") -> "Uncertainty":
        """Ranges of coverage standard errors from an identification's JSON summary.

        ``result['relative_stderr']`` (as `flexlink identify --json` writes it) gives s for
        each fitted field; the range is coverage * s, and for the flexible frequency half of
        that of link.stiffness_scale (f ~ sqrt(EI)). Fields the fit did not free stay exact.
        """
        rel = result.get("relative_stderr") if isinstance(result, dict) else None
        if not isinstance(rel, dict):
            raise OptimizationError(f"{source}: no 'relative_stderr' table (write it with "
                                    "`flexlink identify ... --json FILE`)")
        out = {}
        for k, name in FIELDS.items():
            s = rel.get(name)
            if s is None:
                continue
            if not (isinstance(s, (int, float)) and math.isfinite(s) and s >= 0):
                raise OptimizationError(f"{source}: relative_stderr[{name!r}] = {s!r} is not a "
                                        "finite number >= 0")
            width = coverage * float(s) * (0.5 if k == "frequency" else 1.0)
            out[k] = min(width, 0.9)
        if not out:
            raise OptimizationError(f"{source}: the fit has no standard error for any of "
                                    f"{', '.join(FIELDS.values())} (a high-fidelity grey-box "
                                    "fit has them)")
        return cls(**out)


class BatchedDesignModel:
    """The high-fidelity design model of B parameter sets, all driven by the same command.

    Exactly the scheme of :class:`HighFidelityDesignModel` (RK4 with tau held over the servo
    period, tanh-smoothed Coulomb friction, the plant's form of eq. 3), vectorised over the
    batch; :meth:`simulate` returns states (B, n + 1, 5) and, with sensitivities, their
    derivatives (B, n + 1, 5, N) with respect to the rates u.
    """

    THETA, Q, W, V = 0, 1, 2, 3

    def __init__(self, params_list: list[Params], problem: SlewProblem):
        if not params_list:
            raise OptimizationError("a batched design model needs at least one parameter set")
        ref = HighFidelityDesignModel(params_list[0], problem)
        self.rate, self.dt, self.n, self.N = ref.rate, ref.dt, ref.n, ref.N
        self.S, self.kp, self.kd = ref.S, ref.kp, ref.kd
        self.substeps, self.eps = ref.substeps, ref.eps
        self.length = ref.length
        links = [FlexibleLinkModel.from_params(p) for p in params_list]
        col = lambda name: np.array([getattr(m, name) for m in links])  # noqa: E731
        self.J, self.Mtq, self.Mqq, self.Kqq = col("J"), col("Mtq"), col("Mqq"), col("Kqq")
        self.Kc, self.cq, self.bv, self.cd = col("Kc"), col("cq"), col("bv"), col("cd")
        self.lag = np.array([1.0 if m.form == "lagrangian" else 0.0 for m in links])
        self.phi_L = np.array([m.integrals.phi_L for m in links])
        self.kappa = self.phi_L / self.length
        self.clamped_frequency = np.sqrt(self.Kqq / self.Mqq)
        self.B = len(links)

    def _make_acc(self):
        """theta''(q, w, v, tau) and q'' of eq. 3 with smooth friction, on (B,) arrays."""
        J, Mtq, Mqq, Kqq, Kc = self.J, self.Mtq, self.Mqq, self.Kqq, self.Kc
        cq, bv, cd, lagKc = self.cq, self.bv, self.cd, self.lag * self.Kc
        lag2Kc = 2.0 * lagKc
        Mtq2 = Mtq * Mtq
        inv_eps = 1.0 / self.eps
        tanh = np.tanh

        def acc(q, w, v, tau):
            m11 = J - lagKc * q * q
            r1 = tau - bv * w - cd * tanh(w * inv_eps) + lag2Kc * q * v * w
            r2 = -(cq * v + (Kqq + Kc * w * w) * q)
            inv_det = 1.0 / (m11 * Mqq - Mtq2)
            return (Mqq * r1 - Mtq * r2) * inv_det, (m11 * r2 - Mtq * r1) * inv_det
        return acc

    def simulate(self, u: np.ndarray, sensitivities: bool = False) -> DesignTrajectory:
        """States (B, n + 1, 5) [theta, q, theta_dot, q_dot, 0] at the ticks, torques (B, n)."""
        theta_c = self.S @ np.asarray(u, dtype=float)
        B, n, ns = self.B, self.n, self.substeps
        h = self.dt / ns
        hh, h6 = 0.5 * h, h / 6.0
        th, q, w, v = (np.zeros(B) for _ in range(4))
        state = np.zeros((B, n + 1, 5))
        tau_out = np.empty((B, n))
        pts = np.empty((n * ns, 4, 3, B)) if sensitivities else None
        acc = self._make_acc()
        i = 0
        for k in range(n):
            tau = self.kp * (theta_c[k] - th) - self.kd * w
            tau_out[:, k] = tau
            for _ in range(ns):
                a1, b1 = acc(q, w, v, tau)
                q2, w2, v2 = q + hh * v, w + hh * a1, v + hh * b1
                a2, b2 = acc(q2, w2, v2, tau)
                q3, w3, v3 = q + hh * (v + hh * b1), w + hh * a2, v + hh * b2
                a3, b3 = acc(q3, w3, v3, tau)
                q4, w4, v4 = q + h * (v + hh * b2), w + h * a3, v + h * b3
                a4, b4 = acc(q4, w4, v4, tau)
                if sensitivities:
                    pts[i] = ((q, w, v), (q2, w2, v2), (q3, w3, v3), (q4, w4, v4))
                    i += 1
                th = th + h * (w + h6 * (a1 + a2 + a3))
                q = q + h * (v + h6 * (b1 + b2 + b3))
                w, v = w + h6 * (a1 + 2.0 * (a2 + a3) + a4), v + h6 * (b1 + 2.0 * (b2 + b3) + b4)
            state[:, k + 1, 0], state[:, k + 1, 1] = th, q
            state[:, k + 1, 2], state[:, k + 1, 3] = w, v
        tr = DesignTrajectory(state=state, tau=tau_out, theta_c=theta_c)
        if sensitivities:
            tr.dstate, tr.dtau = self._sensitivities(pts, tau_out)
        return tr

    def _jacobians(self, q, w, v, tau):
        """df/dy (B, P, 5, 5) for y = [theta, q, w, v, tau], f = [w, v, theta'', q'', 0]."""
        col = lambda x: x[:, None]  # noqa: E731 - coefficients against the (B, P) points
        J, Mtq, Mqq, Kqq, Kc = col(self.J), col(self.Mtq), col(self.Mqq), col(self.Kqq), \
            col(self.Kc)
        cq, bv, cd, lag = col(self.cq), col(self.bv), col(self.cd), col(self.lag)
        out = np.zeros(q.shape + (5, 5))
        out[..., 0, 2] = 1.0
        out[..., 1, 3] = 1.0
        rows = acceleration_partials(J, Mtq, Mqq, Kqq, Kc, cq, bv, cd, lag, 1.0 / self.eps,
                                     q, w, v, tau)
        for i, row in zip((2, 3), rows):
            out[..., i, 1], out[..., i, 2], out[..., i, 3], out[..., i, 4] = row
        return out

    def _sensitivities(self, pts, tau_out):
        """The tangent of the RK4 scheme (as in HighFidelityDesignModel._simulate_sens), batched."""
        B, n, ns, N = self.B, self.n, self.substeps, self.N
        h = self.dt / ns
        hh, h6 = 0.5 * h, h / 6.0
        P = n * ns
        # points (P, 4 stages, 3, B) -> (B, P * 4) per variable
        q = pts[:, :, 0, :].reshape(P * 4, B).T
        w = pts[:, :, 1, :].reshape(P * 4, B).T
        v = pts[:, :, 2, :].reshape(P * 4, B).T
        tau = np.repeat(np.repeat(tau_out, ns, axis=1), 4, axis=1)
        Jac = self._jacobians(q, w, v, tau).reshape(B, P, 4, 5, 5)
        J1, J2, J3, J4 = Jac[:, :, 0], Jac[:, :, 1], Jac[:, :, 2], Jac[:, :, 3]
        P1 = J1
        P2 = J2 + hh * (J2 @ P1)
        P3 = J3 + hh * (J3 @ P2)
        P4 = J4 + h * (J4 @ P3)
        M = np.eye(5) + h6 * (P1 + 2.0 * (P2 + P3) + P4)
        M = M.reshape(B, n, ns, 5, 5)
        Phi = M[:, :, 0]
        for s in range(1, ns):
            Phi = M[:, :, s] @ Phi
        fb = np.zeros(4)
        fb[0], fb[2] = -self.kp, -self.kd
        A = Phi[..., :4, :4] + Phi[..., :4, 4, None] * fb[None, None, None, :]   # (B, n, 4, 4)
        Bk = Phi[..., :4, 4] * self.kp                                            # (B, n, 4)
        S = self.S
        dstate = np.zeros((B, n + 1, 5, N))
        Z = np.zeros((B, 4, N))
        for k in range(n):
            Z = A[:, k] @ Z + Bk[:, k, :, None] * S[k][None, None, :]
            dstate[:, k + 1, :4] = Z
        dtau = self.kp * (S[None, :n] - dstate[:, :n, 0]) - self.kd * dstate[:, :n, 2]
        return dstate, dtau


class RobustSlewFormulation(Stage2Formulation):
    """Stage 2 with a clean stop, robust over sampled plants of an :class:`Uncertainty` set.

    Nominal design model: theta(tf) = target, tip(tf) = tip_rate(tf) = 0, theta_c(tf) =
    target as in the paper's stage 2, plus theta_dot(tf) = 0. With all of them the servo's
    torque Kp (theta_c - theta) - Kd theta_dot and the link's reaction vanish at tf, so the
    holding torque is zero: inside any stiction band, and the stick-slip hub stops exactly on
    target instead of wherever its smooth-friction model would let it creep to.

    Cost: the stage-2 effort we int u^2 dt plus

        R = W / (B a_ref^2) sum_j [ kappa_j^2 (q_j^2 + q_dot_j^2 / omega_j^2)
                                  + (c_w theta_dot_j / omega_j)^2
                                  + (c_e (theta_j - target))^2 ]  at tf

    over the B sampled models j (all angles in rad: tip / L, the hub's displacement over a
    vibration period, the hub error; c_w = HUB_RATE_WEIGHT, c_e = HUB_ERROR_WEIGHT). The first
    term is the squared amplitude of the free vibration holding the mode's energy at tf, the
    residual tip once the hub has stuck; the other two make the hub stop cleanly on target on
    the sampled plants too. a_ref is the tip
    angle of a 1 mm residual, so W is the cost of a 1 mm residual on every sample. Exact
    gradient from the batched forward sensitivities; Gauss-Newton curvature for the
    preconditioner.
    """

    name = "high_fidelity_robust"
    eq_names = ("theta_tf_rad", "tip_tf_m", "tip_rate_tf_m_s", "theta_dot_tf_rad_s",
                "theta_c_tf_rad")

    def __init__(self, model: HighFidelityDesignModel, problem: SlewProblem,
                 torque_limit: float | None, samples: BatchedDesignModel,
                 sample_errors: list[dict[str, float]]):
        super().__init__(model, problem, torque_limit)
        L = model.length
        self.eq_units_per_scaled = (1.0, L, L, 1.0, 1.0)
        self.samples = samples
        self.sample_errors = list(sample_errors)
        a_ref = REFERENCE_TIP_M / L
        self.penalty_scale = float(problem.robust_weight) / (samples.B * a_ref * a_ref)

    def _residual_vectors(self, tr):
        """Per-sample residuals at tf (B, 4) and, with sensitivities, their Jacobian (B, 4, N)."""
        s = self.samples
        end = tr.state[:, -1]
        om = s.clamped_frequency
        kap = s.kappa
        r = np.stack([kap * end[:, s.Q], kap * end[:, s.V] / om, HUB_RATE_WEIGHT * end[:, s.W] / om,
                      HUB_ERROR_WEIGHT * (end[:, s.THETA] - self.problem.target)], axis=1)
        if tr.dstate is None:
            return r, None
        d = tr.dstate[:, -1]
        dr = np.stack([kap[:, None] * d[:, s.Q], (kap / om)[:, None] * d[:, s.V],
                       HUB_RATE_WEIGHT * d[:, s.W] / om[:, None], HUB_ERROR_WEIGHT * d[:, s.THETA]],
                      axis=1)
        return r, dr

    def _evaluate(self, u, gradients):
        ev = super()._evaluate(u, gradients)
        m, pr = self.model, self.problem
        tr0 = ev.extra["trajectory"]
        w_f = tr0.state[-1, m.W]
        # theta_dot(tf) moves from the cost into the constraints
        ev.cost = float(pr.effort_weight * self.h * float(u @ u))
        ev.eq = np.concatenate([ev.eq[:3], [w_f], ev.eq[3:]])
        tr = self.samples.simulate(u, sensitivities=gradients)
        r, dr = self._residual_vectors(tr)
        c = self.penalty_scale
        penalty = c * float(np.sum(r * r))
        ev.cost += penalty
        s = self.samples
        amp = s.phi_L * np.sqrt(tr.state[:, -1, s.Q] ** 2
                                + (tr.state[:, -1, s.V] / s.clamped_frequency) ** 2)
        ev.extra.update({"robust_penalty": penalty, "torque_limit_nm": self.torque_limit,
                         "sample_trajectory": tr,
                         "sample_residual_tip_m": amp.tolist(),
                         "sample_hub_error_rad": (pr.target - tr.state[:, -1, s.THETA]).tolist(),
                         "sample_jacobian": dr, "sample_residual": r})
        if gradients:
            dend = tr0.dstate[-1]
            ev.cost_grad = 2.0 * pr.effort_weight * self.h * u \
                + 2.0 * c * np.einsum("bi,bin->n", r, dr)
            ev.eq_jac = np.vstack([ev.eq_jac[:3], dend[m.W], ev.eq_jac[3:]])
        return ev

    def curvature(self, ev) -> np.ndarray:
        """Gauss-Newton Hessian: 2 we h I + 2 c sum_j dr_j^T dr_j."""
        dr = ev.extra["sample_jacobian"]
        return (2.0 * self.problem.effort_weight * self.h * np.eye(self.N)
                + 2.0 * self.penalty_scale * np.einsum("bin,bim->nm", dr, dr))


def robust_formulation(params: Params, problem: SlewProblem, model: HighFidelityDesignModel,
                       torque_limit: float | None) -> RobustSlewFormulation:
    """The robust formulation of ``problem.uncertainty()`` around ``params``."""
    unc = problem.uncertainty()
    errors = unc.samples()
    batch = BatchedDesignModel([Uncertainty.apply(params, e) for e in errors], problem)
    return RobustSlewFormulation(model, problem, torque_limit, batch, errors)


__all__ = ["BatchedDesignModel", "FIELDS", "RobustSlewFormulation", "Uncertainty",
           "robust_formulation"]

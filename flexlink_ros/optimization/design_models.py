"""Design models: what the optimizer believes the testbed does, with exact gradients.

Both map the rate vector u (N,) to the state at the servo ticks. The servo samples theta_c at
t_k = k / rate, so the controls enter only through theta_c_k = (S u)_k
(:func:`~flexlink_ros.optimization.problem.rate_to_samples`).

* :class:`SecondOrderDesignModel`: the paper's second-order closed loop
  theta'' + 2 zeta wn theta' + wn^2 theta = wn^2 theta_c with theta_c held between ticks, as
  :func:`flexlink_ros.simulation.simulate` runs it for ``model.type: second_order``. Linear, so
  the final state is a fixed matrix times u.
* :class:`HighFidelityDesignModel`: the flexible link of eq. 3 (the plant's form, Lagrangian or
  paper, with centrifugal stiffening if switched on), the PD law sampled with zero-order hold at
  the servo rate, viscous friction and Coulomb friction smoothed to cd tanh(theta_dot / eps).
  Integrated by classical RK4 with a fixed number of steps per servo period. Gradients are the
  forward sensitivities of that discrete scheme (the RK4 stages differentiated exactly), batched
  over the N controls, so they are the exact derivatives of the computed numbers, not an
  approximation of them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..model.flexible import FlexibleLinkModel
from ..model.second_order import SecondOrderModel
from ..params import Params
from .problem import SlewProblem, rate_to_samples


class SecondOrderDesignModel:
    """The second-order closed loop driven by the sampled command; state [theta, theta_dot]."""

    def __init__(self, params: Params, problem: SlewProblem):
        self.model = SecondOrderModel.from_params(params)
        self.rate = params.servo.rate
        self.dt = 1.0 / self.rate
        self.n = problem.ticks(self.rate)
        self.S = rate_to_samples(problem.tf, problem.intervals, self.rate)
        Phi, Gam = self.model.discretize(self.dt)
        # x_n = sum_{k<n} Phi^(n-1-k) Gam theta_c_k = G S[:n] u: the final state is linear in u
        G = np.zeros((2, self.n))
        col = Gam.copy()
        for k in range(self.n - 1, -1, -1):
            G[:, k] = col
            col = Phi @ col
        self.final_map = G @ self.S[:self.n]   # (2, N): [theta(tf), theta_dot(tf)] = final_map @ u
        self.Phi, self.Gam = Phi, Gam

    def final_state(self, u: np.ndarray) -> np.ndarray:
        """[theta(tf), theta_dot(tf)] for the rates u."""
        return self.final_map @ u

    def trajectory(self, u: np.ndarray) -> np.ndarray:
        """States (n+1, 2) at the ticks."""
        theta_c = self.S @ u
        x = np.zeros((self.n + 1, 2))
        for k in range(self.n):
            x[k + 1] = self.Phi @ x[k] + self.Gam * theta_c[k]
        return x


@dataclass
class DesignTrajectory:
    """High-fidelity design model states at the servo ticks k = 0..n.

    ``state`` columns: theta (rad), q (1/m^2), theta_dot, q_dot, and c, the running integral of
    the stage-1 integrand. ``tau[k]`` is the servo torque held on [t_k, t_k+1). With
    sensitivities, ``dstate[k]`` (5, N) = d state_k / du and ``dtau[k]`` (N,) = d tau_k / du.
    """

    state: np.ndarray
    tau: np.ndarray
    theta_c: np.ndarray
    dstate: np.ndarray | None = None
    dtau: np.ndarray | None = None


class HighFidelityDesignModel:
    """Sampled PD servo + flexible link + smooth Coulomb friction, with forward sensitivities.

    Parameters
    ----------
    params : Params
        The parameter file. Its hardware effects are not part of the design model (the plant
        that plays the result has them); effects.torque_saturation becomes the design's torque
        bound through :meth:`SlewProblem.design_torque_limit`.
    problem : SlewProblem
        Supplies tf, N, the RK4 substeps, eps and the stage-1 weights.
    """

    THETA, Q, W, V, C = range(5)

    def __init__(self, params: Params, problem: SlewProblem):
        self.params = params
        self.link = m = FlexibleLinkModel.from_params(params)
        self.rate = params.servo.rate
        self.dt = 1.0 / self.rate
        self.n = problem.ticks(self.rate)
        self.N = problem.intervals
        self.S = rate_to_samples(problem.tf, problem.intervals, self.rate)
        self.kp, self.kd = params.servo.kp, params.servo.kd
        self.substeps = int(problem.substeps)
        self.eps = float(problem.friction_smoothing)
        self.phi_L = m.integrals.phi_L
        self.length = params.link.length
        self.kappa = self.phi_L / self.length  # q -> tip deflection angle tip / L (rad)
        self.weights = tuple(float(w) for w in problem.stage1_weights)
        self._rhs = _make_rhs(m, self.eps, self.kappa, self.weights)

    # -- public ----------------------------------------------------------------------------
    def tip(self, q):
        """Tip deflection phi(L) q, m."""
        return self.phi_L * q

    def simulate(self, u: np.ndarray, sensitivities: bool = False) -> DesignTrajectory:
        """Run the design model over [0, tf] for the rates u (rad/s, shape (N,))."""
        u = np.asarray(u, dtype=float)
        theta_c = self.S @ u
        if sensitivities:
            return self._simulate_sens(theta_c)
        return self._simulate_plain(theta_c)

    # -- integration -------------------------------------------------------------------------
    def _forward(self, theta_c: np.ndarray, record: bool):
        """RK4 over the ticks with tau held; optionally records every stage's (q, w, v)."""
        rhs = self._rhs
        n, ns = self.n, self.substeps
        h = self.dt / ns
        hh, h6 = 0.5 * h, h / 6.0
        kp, kd = self.kp, self.kd
        state = np.empty((n + 1, 5))
        tau_out = np.empty(n)
        points = [] if record else None
        th = q = w = v = c = 0.0
        state[0] = (th, q, w, v, c)
        for k in range(n):
            tau = kp * (theta_c[k] - th) - kd * w
            tau_out[k] = tau
            for _ in range(ns):
                a1, b1, c1 = rhs(q, w, v, tau)
                q2, w2, v2 = q + hh * v, w + hh * a1, v + hh * b1
                a2, b2, c2 = rhs(q2, w2, v2, tau)
                q3, w3, v3 = q + hh * (v + hh * b1), w + hh * a2, v + hh * b2
                a3, b3, c3 = rhs(q3, w3, v3, tau)
                q4, w4, v4 = q + h * (v + hh * b2), w + h * a3, v + h * b3
                a4, b4, c4 = rhs(q4, w4, v4, tau)
                if record:
                    points.append((q, w, v, q2, w2, v2, q3, w3, v3, q4, w4, v4))
                # the plant's RK4 (same nesting, so with cd = 0 both agree to rounding)
                th += h * (w + h6 * (a1 + a2 + a3))
                q += h * (v + h6 * (b1 + b2 + b3))
                w += h6 * (a1 + 2.0 * (a2 + a3) + a4)
                v += h6 * (b1 + 2.0 * (b2 + b3) + b4)
                c += h6 * (c1 + 2.0 * (c2 + c3) + c4)
            state[k + 1] = (th, q, w, v, c)
        return state, tau_out, points

    def _simulate_plain(self, theta_c: np.ndarray) -> DesignTrajectory:
        state, tau, _ = self._forward(theta_c, False)
        return DesignTrajectory(state=state, tau=tau, theta_c=theta_c)

    def _simulate_sens(self, theta_c: np.ndarray) -> DesignTrajectory:
        """Forward pass plus the exact tangent of the RK4 scheme, chained over the N controls.

        With y = [theta, q, w, v, c, tau] (tau held, y' = f(y) with tau' = 0), one RK4 step maps
        a tangent T to M T with, for the stage Jacobians J1..J4 (J_i = df/dy at stage i),
        P1 = J1, P2 = J2 (I + h/2 P1), P3 = J3 (I + h/2 P2), P4 = J4 (I + h P3) and
        M = I + h/6 (P1 + 2 P2 + 2 P3 + P4): the RK4 stages differentiated exactly. The stage
        points come from the scalar forward pass; all Jacobians and step maps are then formed
        at once (batched), and only the chain over the ticks,
        d y_k+1 / du = Phi_k d y_k / du with d tau_k / du = Kp (S_k - d theta_k / du)
        - Kd d theta_dot_k / du, is sequential.
        """
        rhs = self._rhs
        n, ns, N = self.n, self.substeps, self.N
        h = self.dt / ns
        hh, h6 = 0.5 * h, h / 6.0
        kp, kd = self.kp, self.kd
        state, tau_out, points = self._forward(theta_c, True)
        pts = np.asarray(points).reshape(n * ns, 4, 3)
        taus = np.repeat(tau_out, ns)[:, None] * np.ones((1, 4))
        J = rhs.jac_batch(pts[..., 0], pts[..., 1], pts[..., 2], taus)  # (n ns, 4, 6, 6)
        J1, J2, J3, J4 = J[:, 0], J[:, 1], J[:, 2], J[:, 3]
        eye = np.eye(6)
        P1 = J1
        P2 = J2 + hh * (J2 @ P1)
        P3 = J3 + hh * (J3 @ P2)
        P4 = J4 + h * (J4 @ P3)
        M = eye + h6 * (P1 + 2.0 * (P2 + P3) + P4)  # (n ns, 6, 6), one per RK4 step
        M = M.reshape(n, ns, 6, 6)
        Phi = M[:, 0]
        for s in range(1, ns):
            Phi = M[:, s] @ Phi
        # tau_k = Kp (theta_c_k - theta_k) - Kd w_k closes the loop around each tick's map
        fb = np.zeros(6)
        fb[0], fb[2] = -kp, -kd
        A = Phi[:, :5, :5] + Phi[:, :5, 5, None] * fb[None, None, :5]   # (n, 5, 5)
        B = Phi[:, :5, 5] * kp                                              # (n, 5)
        S = self.S
        dstate = np.zeros((n + 1, 5, N))
        Z = np.zeros((5, N))
        for k in range(n):
            Z = A[k] @ Z + np.outer(B[k], S[k])
            dstate[k + 1] = Z
        dtau = kp * (S[:n] - dstate[:n, 0]) - kd * dstate[:n, 2]
        return DesignTrajectory(state=state, tau=tau_out, theta_c=theta_c, dstate=dstate,
                                dtau=dtau)


def _make_rhs(m: FlexibleLinkModel, eps: float, kappa: float, weights):
    """Accelerations of eq. 3 with smooth friction, and their Jacobian.

    rhs(q, w, v, tau) -> (theta'', q'', c') on floats, with the stage-1 integrand
    c' = w1 w^2 + w2 (kappa q)^2 + w3 (kappa v)^2.
    rhs.jac_batch(q, w, v, tau) on arrays of any shape -> df/dy of shape (..., 6, 6) for
    y = [theta, q, w, v, c, tau], f = [w, v, theta'', q'', c', 0].
    """
    J, Mtq, Mqq, Kqq, Kc, cq, bv, cd = m.J, m.Mtq, m.Mqq, m.Kqq, m.Kc, m.cq, m.bv, m.cd
    lag = 1.0 if m.form == "lagrangian" else 0.0
    w1, w2, w3 = weights
    k2 = kappa * kappa
    w2k, w3k = w2 * k2, w3 * k2
    tanh = math.tanh
    inv_eps = 1.0 / eps

    def rhs(q, w, v, tau):
        m11 = J - lag * Kc * q * q
        r1 = tau - bv * w - cd * tanh(w * inv_eps) + lag * 2.0 * Kc * q * v * w
        r2 = -(cq * v + (Kqq + Kc * w * w) * q)
        det = m11 * Mqq - Mtq * Mtq
        return ((Mqq * r1 - Mtq * r2) / det, (m11 * r2 - Mtq * r1) / det,
                w1 * w * w + w2k * q * q + w3k * v * v)

    def jac_batch(q, w, v, tau):
        out = np.zeros(q.shape + (6, 6))
        out[..., 0, 2] = 1.0
        out[..., 1, 3] = 1.0
        rows = acceleration_partials(J, Mtq, Mqq, Kqq, Kc, cq, bv, cd, lag, inv_eps, q, w, v, tau)
        for i, row in zip((2, 3), rows):
            out[..., i, 1], out[..., i, 2], out[..., i, 3], out[..., i, 5] = row
        out[..., 4, 1] = 2.0 * w2k * q
        out[..., 4, 2] = 2.0 * w1 * w
        out[..., 4, 3] = 2.0 * w3k * v
        return out

    rhs.jac_batch = jac_batch
    return rhs


def acceleration_partials(J, Mtq, Mqq, Kqq, Kc, cq, bv, cd, lag, inv_eps, q, w, v, tau):
    """Partials of the design model's accelerations (theta'', q'') by (q, w, v, tau).

    The smooth-friction form of eq. 3 (tanh(w / eps) Coulomb term; ``lag`` 1 for the
    Lagrangian theta row, 0 for the paper's constant mass matrix). Coefficients and states are
    arrays that broadcast together. Returns ((dtheta''/dq, /dw, /dv, /dtau), (dq''/dq, ...)).
    """
    m11 = J - lag * Kc * q * q
    th_ = np.tanh(w * inv_eps)
    r1 = tau - bv * w - cd * th_ + lag * 2.0 * Kc * q * v * w
    r2 = -(cq * v + (Kqq + Kc * w * w) * q)
    inv_det = 1.0 / (m11 * Mqq - Mtq * Mtq)
    a = (Mqq * r1 - Mtq * r2) * inv_det
    b = (m11 * r2 - Mtq * r1) * inv_det
    # partials of r1, r2 and m11 with respect to q, w, v (tau enters r1 with slope 1)
    r1_q = lag * 2.0 * Kc * v * w
    r1_w = -bv - cd * inv_eps * (1.0 - th_ * th_) + lag * 2.0 * Kc * q * v
    r1_v = lag * 2.0 * Kc * q * w
    r2_q = -(Kqq + Kc * w * w)
    r2_w = -2.0 * Kc * w * q
    r2_v = -cq
    m11_q = -lag * 2.0 * Kc * q
    det_q = Mqq * m11_q
    theta_row = ((Mqq * r1_q - Mtq * r2_q - a * det_q) * inv_det,
                 (Mqq * r1_w - Mtq * r2_w) * inv_det,
                 (Mqq * r1_v - Mtq * r2_v) * inv_det,
                 Mqq * inv_det)
    q_row = ((m11_q * r2 + m11 * r2_q - Mtq * r1_q - b * det_q) * inv_det,
             (m11 * r2_w - Mtq * r1_w) * inv_det,
             (m11 * r2_v - Mtq * r1_v) * inv_det,
             -Mtq * inv_det)
    return theta_row, q_row


def sampled_loop_matrices(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """(Acl, Bcl) of the linearised plant under the ZOH PD servo, one servo period per step.

    State [theta, q, theta_dot, q_dot] at the ticks, input theta_c_k. Coulomb friction is left
    out: it is not linearisable at rest, and while sliding it is a constant torque that does
    not change the loop's modes.
    """
    m = FlexibleLinkModel.from_params(params)
    A, B = m.linearized(0.0, 0.0)  # open loop, B maps torque
    dt = params.servo.period
    E = expm(np.block([[A, B[:, None]], [np.zeros((1, 5))]]) * dt)
    Ad, Bd = E[:4, :4], E[:4, 4]
    K = np.array([params.servo.kp, 0.0, params.servo.kd, 0.0])
    return Ad - np.outer(Bd, K), Bd * params.servo.kp


@dataclass(frozen=True)
class Mode:
    """A lightly damped mode: natural frequency (rad/s) and damping ratio."""

    name: str
    wn: float
    zeta: float

    @property
    def wd(self) -> float:
        """Damped frequency wn sqrt(1 - zeta^2), rad/s."""
        return self.wn * math.sqrt(max(0.0, 1.0 - self.zeta ** 2))


def closed_loop_modes(params: Params) -> list[Mode]:
    """The oscillatory modes of the linearised sampled loop, slowest first.

    Poles z of the discrete loop map to s = ln(z) / dt. The pair whose eigenvector moves the
    tip most relative to the hub (tip / L against theta) is named 'flexible' (the link's mode
    as the loop sees it); the other is 'servo' (what the paper's second-order model fits).
    """
    Acl, _ = sampled_loop_matrices(params)
    dt = params.servo.period
    kappa = FlexibleLinkModel.from_params(params).integrals.phi_L / params.link.length
    z, vecs = np.linalg.eig(Acl)
    found = []
    for zi, vi in zip(z, vecs.T):
        si = np.log(complex(zi)) / dt
        if si.imag > 1e-9:
            wn = abs(si)
            share = abs(kappa * vi[1]) / (abs(vi[0]) + abs(kappa * vi[1]))
            found.append((wn, -si.real / wn, share))
    found.sort()
    names = ["servo"] * len(found)
    if found:
        flex = max(range(len(found)), key=lambda i: found[i][2])
        names[flex] = "flexible"
        others = [i for i in range(len(found)) if i != flex]
        for j, i in enumerate(others):
            names[i] = "servo" if j == 0 else f"mode{j}"
    return [Mode(names[i], float(wn), float(zeta)) for i, (wn, zeta, _) in enumerate(found)]

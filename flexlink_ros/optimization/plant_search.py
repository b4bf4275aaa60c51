"""A command refined on the exact stick-slip plant over a set of plants (a local minimax).

The robust design (:mod:`.robust`) works on the smooth-friction design model. This module takes
the design model out of the way: every 50 Hz command sample over [0, tf) is a variable (the
target is held from tf on), and the figure minimised is

    s(c) = max over plants p and ticks i of
           max(|tip_p(t_i)| / tip_scale  for t_i in [tf, tf + window],
               |target - theta_p(tf + window)| / error_scale),

each plant played by :func:`~flexlink_ros.simulation.batch.simulate_batch` (the testbed's
event-located stick-slip plant, whatever it does: reversals, stops after tf, sticking and
breaking away again), with |tau| on the nominal plant within ``torque_bound`` over the whole
run. s <= 1 meets both targets on those plants.

Each step is a trust-region linear programme of the plant's linearisation (forward differences,
one batched simulation of n + 1 commands per step), accepted only when the played figure
drops and the played torque stays within the bound (or does not grow where the start already
exceeds it). It is a local method on a non-smooth function: it stops where the linearisation
predicts no decrease that the plant confirms, which is no proof that no better command exists.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import OptimizationError
from ..params import Params


@dataclass
class PlantSearchResult:
    """The refined command and its history.

    Attributes
    ----------
    theta_c : (n + 1,) array
        Servo-rate samples over [0, tf], the last one the target (held afterwards), rad.
    score_history : list of float
        s(c) at the start and after each accepted step (1 = both targets met on the plants).
    peak_torque_nm : float
        max |tau| on the nominal plant over [0, tf + window], N m.
    iterations : int
    message : str
        Why the search stopped.
    """

    theta_c: np.ndarray
    score_history: list = field(default_factory=list)
    peak_torque_nm: float = math.nan
    iterations: int = 0
    message: str = ""

    @property
    def score(self) -> float:
        return self.score_history[-1]


class PlantMinimax:
    """The minimax of residual tip and final error over plants of the stick-slip plant.

    Parameters
    ----------
    params : Params
        The plant (``simulate_batch`` plays it; use the plant's parameter set, not a design
        model's).
    plants : dict of dotted field -> (P,) array
        The plants, as ``simulate_batch``'s ``values`` (e.g. link.stiffness_scale,
        actuator.coulomb, link.tip_mass).
    nominal : int
        Index of the plant whose torque is bounded.
    tf, target : float
        Move time (s, whole servo periods) and target angle (rad).
    torque_bound : float
        |tau| bound on the nominal plant, N m.
    tip_scale, error_scale : float
        Targets of the residual tip (m) and the final error (rad); ``math.inf`` drops one.
    window : float
        Residual and final error are judged over [tf, tf + window], s.
    """

    def __init__(self, params: Params, plants: dict, nominal: int, tf: float, target: float,
                 torque_bound: float, tip_scale: float = 1.5e-3,
                 error_scale: float = math.radians(0.1), window: float = 4.0):
        rate = params.servo.rate
        self.n = int(round(tf * rate))
        if self.n < 1 or abs(self.n / rate - tf) > 1e-9:
            raise OptimizationError(f"tf = {tf!r} s is not a whole number of servo periods")
        self.plants = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in plants.items()}
        sizes = {v.size for v in self.plants.values()}
        if len(sizes) != 1:
            raise OptimizationError(f"plants: every field needs the same number of values, "
                                    f"got sizes {sorted(sizes)}")
        self.P = sizes.pop()
        if not 0 <= nominal < self.P:
            raise OptimizationError(f"nominal = {nominal}: not a plant index in [0, {self.P})")
        if not (torque_bound > 0 and math.isfinite(torque_bound)):
            raise OptimizationError(f"torque_bound = {torque_bound!r}: must be > 0 N m")
        if not (tip_scale > 0 and error_scale > 0) or (math.isinf(tip_scale)
                                                        and math.isinf(error_scale)):
            raise OptimizationError("tip_scale and error_scale must be > 0, at least one finite")
        self.params, self.nominal, self.tf, self.target = params, nominal, tf, target
        self.bound, self.window = torque_bound, window
        self.tip_scale, self.error_scale = tip_scale, error_scale

    def run(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scaled figures (K, P m + P) and nominal-plant torques (K, ticks) of K commands X
        (K, n) (samples 0 .. n - 1; the target follows)."""
        from ..blas import single_blas_thread
        from ..simulation.batch import simulate_batch

        K = X.shape[0]
        cmd = np.repeat(np.hstack([X, np.full((K, 1), self.target)]), self.P, axis=0)
        values = {k: np.tile(v, K) for k, v in self.plants.items()}
        with single_blas_thread():
            r = simulate_batch(self.params, cmd, self.tf + self.window, values=values)
        tip = r.tip[:, self.n:].reshape(K, -1) / self.tip_scale
        err = (self.target - r.theta[:, -1]).reshape(K, self.P) / self.error_scale
        tau = r.tau.reshape(K, self.P, -1)[:, self.nominal, :]
        return np.concatenate([tip, err], axis=1), tau

    def solve(self, theta_c0: np.ndarray, iterations: int = 40, step: float = 1e-5,
              radius: float = 0.02, active: float = 0.5, callback=None) -> PlantSearchResult:
        """Trust-region steps from ``theta_c0`` (n or n + 1 samples; the target is held).

        ``step`` is the forward-difference step (rad); ``radius`` the first box on each
        sample's change (rad); rows of the linear programme are the figures at or above
        ``active`` times the current score (the others are checked by playing the step).
        """
        from scipy.optimize import linprog

        x = np.array(theta_c0, dtype=float)[:self.n].copy()
        if x.size != self.n:
            raise OptimizationError(f"theta_c0 has {x.size} samples before tf, need {self.n}")
        history, message, it = [], "iteration limit", 0
        y, tau = self.run(x[None])
        history.append(float(np.max(np.abs(y))))
        for it in range(1, iterations + 1):
            X = np.vstack([x, x + step * np.eye(self.n)])
            y, tau = self.run(X)
            J = (y[1:] - y[0]).T / step
            Jt = (tau[1:] - tau[0]).T / step
            s0 = float(np.max(np.abs(y[0])))
            t_max = max(self.bound, float(np.max(np.abs(tau[0]))))
            accepted = False
            while radius > 1e-6:
                dx, predicted = self._step(y[0], tau[0], J, Jt, radius, active * s0, linprog)
                if dx is None:
                    radius /= 3.0
                    continue
                yn, tn = self.run((x + dx)[None])
                sn = float(np.max(np.abs(yn)))
                if sn < s0 and float(np.max(np.abs(tn))) <= t_max * (1 + 1e-4):
                    gain = (s0 - sn) / max(s0 - predicted, 1e-12)
                    x = x + dx
                    radius = min(2.0 * radius, 0.2) if gain > 0.5 else radius
                    history.append(sn)
                    accepted = True
                    break
                radius /= 3.0
            if callback is not None:
                callback(it, history[-1], radius)
            if not accepted:
                message = "no step the plant confirms (trust region below 1e-6 rad)"
                break
        _, tau = self.run(x[None])
        return PlantSearchResult(theta_c=np.r_[x, self.target], score_history=history,
                                 peak_torque_nm=float(np.max(np.abs(tau))), iterations=it,
                                 message=message)

    def _step(self, y0, tau0, J, Jt, radius, floor, linprog):
        """min t s.t. |y0 + J dx| <= t (active rows), |tau0 + Jt dx| <= bound, |dx| <= radius."""
        rows = np.flatnonzero(np.abs(y0) >= floor)
        Jy, yy = J[rows], y0[rows]
        n, m, nt = J.shape[1], rows.size, tau0.size
        A = np.vstack([np.hstack([Jy, -np.ones((m, 1))]), np.hstack([-Jy, -np.ones((m, 1))]),
                       np.hstack([Jt, np.zeros((nt, 1))]), np.hstack([-Jt, np.zeros((nt, 1))])])
        # a start above the torque bound may keep its excess but not grow it
        tb = np.maximum(self.bound, np.abs(tau0)).max()
        b = np.concatenate([-yy, yy, tb - tau0, tb + tau0])
        res = linprog(np.r_[np.zeros(n), 1.0], A_ub=A, b_ub=b,
                      bounds=[(-radius, radius)] * n + [(0, None)], method="highs")
        return (res.x[:-1], float(res.x[-1])) if res.status == 0 else (None, None)


def grid_plants(params: Params, frequency_errors, coulomb_errors, tip_mass_errors
                ) -> tuple[dict, int]:
    """(plants, nominal index) of the product grid, as ``simulate_batch`` values.

    The frequency error e scales link.stiffness_scale by (1 + e)^2; Coulomb and tip-mass
    errors scale actuator.coulomb and link.tip_mass by (1 + e), as in
    :func:`~flexlink_ros.optimization.insensitivity.robustness_grid` (same plant order:
    Coulomb, tip mass, frequency). The nominal index is the all-zero plant (or -1 if absent).
    """
    C, M, F = (a.ravel() for a in np.meshgrid(np.asarray(coulomb_errors, float),
                                              np.asarray(tip_mass_errors, float),
                                              np.asarray(frequency_errors, float),
                                              indexing="ij"))
    plants = {"link.stiffness_scale": params.link.stiffness_scale * (1.0 + F) ** 2,
              "actuator.coulomb": params.actuator.coulomb * (1.0 + C),
              "link.tip_mass": params.link.tip_mass * (1.0 + M)}
    zero = np.flatnonzero((C == 0) & (M == 0) & (F == 0))
    return plants, int(zero[0]) if zero.size else -1

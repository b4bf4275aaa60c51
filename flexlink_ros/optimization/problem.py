"""The rest-to-rest slew problem of the paper: what is asked, checked before anything is solved.

The control is the command rate u = d(theta_c)/dt, piecewise constant on ``intervals`` equal
intervals of [0, tf]; theta_c(0) = theta(0) = 0 and theta_c is held at the target after tf. The
servo samples theta_c at its ticks t_k = k / rate, so the plant only ever sees
theta_c_k = (S u)_k with the matrix S of :func:`rate_to_samples`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from ..errors import OptimizationError
from ..model.flexible import FlexibleLinkModel
from ..params import Params

MODELS = ("second_order", "high_fidelity")


@dataclass(frozen=True)
class SlewProblem:
    """A slew to design, with the weights of the paper's formulations.

    Parameters
    ----------
    target : float
        Final hub angle, rad (default 90 deg). Must be within +-max_target.
    tf : float
        Move time, s; a whole number of servo periods.
    intervals : int
        Number N of piecewise-constant rate intervals (at most one per servo tick).
    terminal_weight : float
        Second-order formulation: weight on theta_dot(tf)^2 (paper: 5).
    stage1_weights : tuple of 3 floats
        High-fidelity stage 1: weights of theta_dot^2, (tip/L)^2 and (tip_rate/L)^2 in the
        integral over [0, tf]. The mode amplitude q (1/m^2) is weighted through the tip
        deflection angle phi(L) q / L (rad), so all three terms are in rad^2 or rad^2/s^2 and
        independent of how phi is normalised (paper: 1, 1, 1).
    effort_weight : float
        High-fidelity stage 2: weight on int u^2 dt (paper: 0.5).
    stage2_terminal_weight : float
        High-fidelity stage 2: weight on theta_dot(tf)^2 (paper: 20).
    torque_limit : float or None
        |tau_k| bound of the design, N m. None: the parameter file's
        effects.torque_saturation.limit if present, else unbounded.
    friction_smoothing : float
        eps of the design model's smooth Coulomb friction cd tanh(theta_dot / eps), rad/s.
        Smaller is closer to the plant's stick-slip (0.01 -> 0.003 rad/s halves the residual
        tip vibration on the testbed) but stiffer; checked against the RK4 step.
    substeps : int
        RK4 steps per servo period in the high-fidelity design model.
    max_iterations : int
        SLSQP iteration limit per stage.
    ftol : float
        SLSQP's convergence tolerance (change of the cost and constraint violation).
    constraint_tolerance : float
        Largest admissible equality-constraint residual on the design model (rad, m, m/s).
    max_target : float
        Largest |target| accepted, rad (the testbed sweeps at most half a turn).
    robust_frequency : float
        Robust high-fidelity design (0 = off, the paper's design): the relative half-width r
        of the flexible frequency's uncertainty (link stiffness EI by (1 -+ r)^2). With any
        robust_* range > 0, a third stage
        (:class:`~flexlink_ros.optimization.robust.RobustSlewFormulation`) starts from the
        paper's stage-2 answer, adds a clean stop (theta_dot(tf) = 0) and penalises the
        residual vibration, hub rate and hub error at tf on design models sampled over the
        uncertainty set. 0 <= r < 1.
    robust_weight : float
        Weight W of that penalty (>= 0): the cost of a 1 mm residual tip on every sample.
    robust_coulomb, robust_tip_mass, robust_inertia : float
        Relative half-widths of the uncertainty of actuator.coulomb, link.tip_mass and
        actuator.inertia (0 = known exactly), each in [0, 1).
    robust_torque_ratio : float
        The robust design's torque bound as a multiple of the paper's stage-2 peak torque
        (> 0; also capped by torque_limit). Robustness in a fixed tf is bought with torque.
    """

    target: float = math.pi / 2
    tf: float = 2.0
    intervals: int = 20
    terminal_weight: float = 5.0
    stage1_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    effort_weight: float = 0.5
    stage2_terminal_weight: float = 20.0
    torque_limit: float | None = None
    friction_smoothing: float = 0.003
    substeps: int = 2
    max_iterations: int = 200
    ftol: float = 1e-12
    constraint_tolerance: float = 1e-8
    max_target: float = math.pi
    robust_frequency: float = 0.0
    robust_weight: float = 30.0
    robust_coulomb: float = 0.0
    robust_tip_mass: float = 0.0
    robust_inertia: float = 0.0
    robust_torque_ratio: float = 1.3

    @property
    def robust(self) -> bool:
        """True when any robust_* range is > 0 (the robust design runs as a third stage)."""
        return self.uncertainty().active

    def uncertainty(self):
        """The :class:`~flexlink_ros.optimization.robust.Uncertainty` of the robust_* fields."""
        from .robust import Uncertainty
        return Uncertainty(frequency=self.robust_frequency, coulomb=self.robust_coulomb,
                           tip_mass=self.robust_tip_mass, inertia=self.robust_inertia)

    def with_(self, **changes) -> "SlewProblem":
        """A copy with some fields changed (unknown names raise OptimizationError)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise OptimizationError(f"unknown problem field(s) {', '.join(unknown)}; "
                                    f"known: {', '.join(sorted(known))}")
        return replace(self, **changes)

    # -- derived -------------------------------------------------------------------------
    def ticks(self, rate: float) -> int:
        """Number n of servo periods in [0, tf]."""
        return int(round(self.tf * rate))

    def interval_length(self) -> float:
        return self.tf / self.intervals

    def ramp(self) -> np.ndarray:
        """The constant-rate ramp u = target / tf: the documented starting guess."""
        return np.full(self.intervals, self.target / self.tf)

    def validate(self, params: Params, model: str = "high_fidelity") -> None:
        """Raise OptimizationError naming the first thing wrong with this problem for ``model``."""
        def bad(name, value, why):
            raise OptimizationError(f"{name} = {value!r}: {why}")

        def finite(name, value):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                bad(name, value, "must be a finite number")

        finite("target", self.target)
        finite("tf", self.tf)
        finite("max_target", self.max_target)
        if abs(self.target) > self.max_target:
            bad("target", self.target, f"outside the testbed's range +-{self.max_target:.4g} rad "
                f"(+-{math.degrees(self.max_target):.0f} deg)")
        if self.target == 0.0:
            bad("target", self.target, "a slew needs a non-zero target")
        if not self.tf > 0:
            bad("tf", self.tf, "the move time must be > 0 s")
        rate = params.servo.rate
        n = self.tf * rate
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            bad("tf", self.tf, f"must be a whole number of servo periods "
                f"({1.0 / rate:g} s at {rate:g} Hz)")
        if isinstance(self.intervals, bool) or not isinstance(self.intervals, (int, np.integer)):
            bad("intervals", self.intervals, "must be a whole number")
        if self.intervals < 1:
            bad("intervals", self.intervals, "needs at least one rate interval")
        if self.intervals > round(n):
            bad("intervals", self.intervals, f"more intervals than servo ticks in tf "
                f"({round(n)}): the servo could not see the extra ones")
        for name in ("terminal_weight", "effort_weight", "stage2_terminal_weight"):
            value = getattr(self, name)
            finite(name, value)
            if value < 0:
                bad(name, value, "weights must be >= 0")
        if len(tuple(self.stage1_weights)) != 3:
            bad("stage1_weights", self.stage1_weights,
                "needs three weights (theta_dot^2, (tip/L)^2, (tip_rate/L)^2)")
        for w in self.stage1_weights:
            finite("stage1_weights", w)
            if w < 0:
                bad("stage1_weights", self.stage1_weights, "weights must be >= 0")
        if not any(w > 0 for w in self.stage1_weights):
            bad("stage1_weights", self.stage1_weights, "at least one weight must be > 0")
        if self.torque_limit is not None:
            finite("torque_limit", self.torque_limit)
            if not self.torque_limit > 0:
                bad("torque_limit", self.torque_limit, "must be > 0 N m (or None for no limit)")
        finite("friction_smoothing", self.friction_smoothing)
        if not self.friction_smoothing > 0:
            bad("friction_smoothing", self.friction_smoothing, "must be > 0 rad/s")
        for name in ("substeps", "max_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                bad(name, value, "must be a whole number >= 1")
        # RK4 on the smooth friction: the slope cd / eps over the hub-free inertia is the
        # stiffest eigenvalue; h * lambda must stay inside RK4's stability region (~2.78)
        m = FlexibleLinkModel.from_params(params)
        lam = 0.0 if model != "high_fidelity" else \
            m.cd / self.friction_smoothing / (m.J - m.Mtq ** 2 / m.Mqq)
        h = 1.0 / rate / self.substeps
        if h * lam > 2.5:
            bad("friction_smoothing", self.friction_smoothing,
                f"too sharp for {self.substeps} RK4 step(s) per servo period (h lambda = "
                f"{h * lam:.2f} > 2.5 makes the design model unstable): raise it or use "
                f"substeps >= {math.ceil(self.substeps * h * lam / 2.5)}")
        for name in ("ftol", "constraint_tolerance"):
            value = getattr(self, name)
            finite(name, value)
            if not value > 0:
                bad(name, value, "must be > 0")
        for name in ("robust_frequency", "robust_coulomb", "robust_tip_mass", "robust_inertia"):
            value = getattr(self, name)
            finite(name, value)
            if not 0.0 <= value < 1.0:
                bad(name, value, "the relative uncertainty of the robust design must be in "
                    "[0, 1) (0 = known exactly; the sampled models have 1 - r and 1 + r times "
                    "nominal)")
        finite("robust_weight", self.robust_weight)
        if self.robust_weight < 0:
            bad("robust_weight", self.robust_weight, "weights must be >= 0")
        finite("robust_torque_ratio", self.robust_torque_ratio)
        if not self.robust_torque_ratio > 0:
            bad("robust_torque_ratio", self.robust_torque_ratio,
                "must be > 0 (the robust torque bound in units of the paper design's peak)")
        if self.robust and model != "high_fidelity":
            active = next(f"robust_{k}" for k, v in self.uncertainty().as_dict().items() if v > 0)
            bad(active, getattr(self, active),
                "the robust design is a high_fidelity design; the second-order model has no "
                "flexible mode, friction or tip mass to be robust for")

    def design_torque_limit(self, params: Params) -> float | None:
        """The torque bound the design respects (N m), or None."""
        if self.torque_limit is not None:
            return float(self.torque_limit)
        sat = params.effects.get("torque_saturation")
        return float(sat["limit"]) if sat else None


def rate_to_samples(tf: float, intervals: int, rate: float) -> np.ndarray:
    """Matrix S (n+1, N) with theta_c(t_k) = S[k] @ u for the piecewise-constant rate u.

    theta_c(t) = sum_j u_j clip(t - j h, 0, h) with h = tf / N; rows are the servo ticks
    t_k = k / rate, k = 0..n, n = tf * rate. Identical to
    flexlink_ros.simulation.from_rates(u, tf, rate=rate) for every u.
    """
    n = int(round(tf * rate))
    h = tf / intervals
    t = np.arange(n + 1) / rate
    starts = np.arange(intervals) * h
    return np.clip(t[:, None] - starts[None, :], 0.0, h)


def rate_at_ticks(u: np.ndarray, tf: float, rate: float) -> np.ndarray:
    """theta_c_dot at each tick 0..n: the rate of the interval that starts at or contains t_k.

    Zero at tf (the command is held from then on).
    """
    u = np.asarray(u, dtype=float)
    n = int(round(tf * rate))
    h = tf / u.size
    k = np.arange(n + 1)
    j = np.floor(k / rate / h + 1e-9).astype(int)
    out = np.where(j < u.size, u[np.minimum(j, u.size - 1)], 0.0)
    return out

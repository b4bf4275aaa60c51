"""Results of a design (optimized or a baseline) and its playback on the stick-slip plant."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..params import Params
from ..simulation import PlaybackMetrics, SimResult, playback_metrics, simulate


@dataclass
class StageReport:
    """One SLSQP solve: its answer, figures and why it stopped."""

    name: str
    u: np.ndarray
    cost: float
    constraint_residuals: dict[str, float]
    torque_violation_nm: float
    iterations: int
    evaluations: int            # design-model runs without gradients
    gradient_evaluations: int   # design-model runs with sensitivities
    solve_time_s: float
    success: bool
    message: str
    evaluation: Any = None      # the formulation's Evaluation at u (not serialised)

    def to_dict(self) -> dict:
        return {"name": self.name, "cost": self.cost,
                "constraint_residuals": dict(self.constraint_residuals),
                "torque_violation_nm": self.torque_violation_nm, "iterations": self.iterations,
                "evaluations": self.evaluations,
                "gradient_evaluations": self.gradient_evaluations,
                "solve_time_s": self.solve_time_s, "success": self.success,
                "message": self.message, "u": self.u}


@dataclass
class DesignResult:
    """A command for the player and what it does on the plant.

    ``t`` and ``theta_c`` are the servo-rate samples over [0, tf] that the player sends (the
    last one is held afterwards); ``theta_c_dot`` the command rate at those ticks. ``u`` is
    the piecewise-constant rate of an optimized design (None for a baseline). ``cost`` and
    ``constraint_residuals`` are on the design model; ``playback`` is the command played on
    the stick-slip plant of the parameter file over [0, tf + window].
    """

    model: str
    target: float
    tf: float
    t: np.ndarray
    theta_c: np.ndarray
    theta_c_dot: np.ndarray
    u: np.ndarray | None
    cost: float | None
    constraint_residuals: dict[str, float]
    iterations: int
    solve_time_s: float
    success: bool
    message: str
    stages: list[StageReport] = field(default_factory=list)
    gradient: str = "exact"
    rate: float = 50.0
    playback: PlaybackMetrics | None = None
    playback_series: SimResult | None = None
    info: dict = field(default_factory=dict)

    def to_dict(self, series: bool = False) -> dict:
        """The JSON form (`flexlink optimize --json`, the optimizer node's result file)."""
        d = {
            "model": self.model, "success": self.success, "message": self.message,
            "target_rad": self.target, "tf_s": self.tf, "rate_hz": self.rate,
            "intervals": None if self.u is None else int(len(self.u)),
            "t": self.t, "theta_c": self.theta_c, "theta_c_dot": self.theta_c_dot,
            "u": self.u, "cost": self.cost,
            "constraint_residuals": dict(self.constraint_residuals),
            "iterations": self.iterations, "solve_time_s": self.solve_time_s,
            "gradient": self.gradient,
            "stages": [s.to_dict() for s in self.stages],
            "playback": self.playback.as_dict() if self.playback else None,
        }
        if self.info:
            d["info"] = dict(self.info)
        if series and self.playback_series is not None:
            r = self.playback_series
            d["playback_series"] = {"t": r.t, "theta_c": r.theta_c, "theta": r.theta,
                                    "theta_dot": r.theta_dot, "tip": r.tip, "tau": r.tau}
        return d

    def summary(self) -> str:
        """A few lines for a human."""
        lines = [f"{self.model}: {math.degrees(self.target):.4g} deg in {self.tf:g} s "
                 f"({'ok' if self.success else 'FAILED'}: {self.message})"]
        if self.cost is not None:
            res = ", ".join(f"{k} {v:.2e}" for k, v in self.constraint_residuals.items())
            lines.append(f"  cost {self.cost:.6g}; residuals {res}")
            lines.append(f"  {self.iterations} SLSQP iterations, {self.solve_time_s * 1000:.1f} ms"
                         f" ({self.gradient} gradients)")
        rob = self.info.get("robust")
        if rob:
            ranges = ", ".join(f"{k} +-{v:.3g}" for k, v in rob["uncertainty"].items() if v > 0)
            worst_tip = 1000 * max(rob["design_residual_tip_m"])
            worst_hub = math.degrees(max(abs(x) for x in rob["design_hub_error_rad"]))
            lines.append(f"  robust design (weight {rob['weight']:g}, {ranges}; |tau| <= "
                         f"{rob['torque_limit_nm']:.3f} N m): on {len(rob['samples'])} sampled "
                         f"design models residual tip <= {worst_tip:.3f} mm, hub error <= "
                         f"{worst_hub:.3f} deg at tf")
        if self.info.get("warning"):
            lines.append(f"  warning: {self.info['warning']}")
        m = self.playback
        if m is not None:
            lines.append(f"  on the plant: final error {math.degrees(m.final_error_rad):+.3f} deg, "
                         f"overshoot {math.degrees(m.overshoot_rad):.3f} deg, peak torque "
                         f"{m.peak_torque_nm:.3f} N m")
            # no "settle time": the hub's 2 % band says nothing of a link that still rings
            lines.append(f"  residual after tf: tip {m.residual_tip_max_m * 1000:.3f} mm, hub "
                         f"{math.degrees(m.residual_hub_max_rad):.3f} deg; peak tip "
                         f"{m.peak_tip_m * 1000:.2f} mm; {m.stick_slip_events} stick-slip "
                         "events")
        return "\n".join(lines)


def plant_params(params: Params) -> Params:
    """The parameter set played as the stick-slip plant (model.type forced to flexible)."""
    if params.model.type != "flexible":
        return params.replace({"model.type": "flexible"})
    return params


def playback(params: Params, theta_c: np.ndarray, target: float, tf: float,
             window: float = 4.0) -> tuple[PlaybackMetrics, SimResult]:
    """Play servo-rate samples theta_c (held after the last) on the plant for tf + window.

    Returns the metrics of :func:`flexlink_ros.simulation.playback_metrics` (residual window
    [tf, tf + window]) and the simulated run.
    """
    p = plant_params(params)
    duration = tf + window
    res = simulate(p, np.asarray(theta_c, dtype=float), duration)
    return playback_metrics(res, target, tf, window=window), res

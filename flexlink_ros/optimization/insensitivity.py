"""Insensitivity on the plant: residual vibration of one command vs flexible-frequency error.

The command is designed once; the plant it is played on has its link stiffness changed by
link.stiffness_scale = s0 (1 + e)^2, which scales the flexible frequency by (1 + e) (the
clamped frequency is sqrt(Kqq / Mqq), Kqq ~ EI). Everything else (friction, servo) is as in
the parameter file.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import OptimizationError, SimulationError
from ..model.flexible import FlexibleLinkModel
from ..params import Params
from ..blas import single_blas_thread
from .design_models import closed_loop_modes
from .results import playback


@dataclass
class InsensitivityCurve:
    """Figures of one command played on plants with flexible-frequency error ``errors``."""

    errors: np.ndarray                  # relative error e of the flexible frequency
    clamped_frequency: np.ndarray       # rad/s of each plant
    loop_flexible_frequency: np.ndarray  # rad/s, flexible mode of each linearised loop
    residual_tip_max_m: np.ndarray
    residual_hub_max_rad: np.ndarray
    final_error_rad: np.ndarray
    invalid: list[str] = field(default_factory=list)  # points the plant could not play (nan)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("errors", "clamped_frequency",
                                              "loop_flexible_frequency", "residual_tip_max_m",
                                              "residual_hub_max_rad", "final_error_rad",
                                              "invalid")}

    def band(self, limit_m: float) -> tuple[float, float]:
        """Errors (lo, hi) around 0 with residual tip <= limit_m throughout (nan if not at 0)."""
        e, r = self.errors, self.residual_tip_max_m
        i0 = int(np.argmin(np.abs(e)))
        if not r[i0] <= limit_m:
            return float("nan"), float("nan")
        lo = hi = i0
        while lo > 0 and r[lo - 1] <= limit_m:  # nan compares False: ends the band
            lo -= 1
        while hi < e.size - 1 and r[hi + 1] <= limit_m:
            hi += 1
        return float(e[lo]), float(e[hi])


def insensitivity_curve(params: Params, theta_c: np.ndarray, target: float, tf: float,
                        errors=None, window: float = 4.0) -> InsensitivityCurve:
    """Play ``theta_c`` (servo-rate samples) on plants whose flexible frequency is off by e.

    Parameters
    ----------
    errors : array-like, optional
        Relative frequency errors; default -0.3..+0.3 in steps of 0.05. Each must be > -1.
    """
    e = np.linspace(-0.3, 0.3, 13) if errors is None else np.asarray(errors, dtype=float)
    if e.ndim != 1 or e.size == 0 or not np.all(np.isfinite(e)) or np.any(e <= -1.0):
        raise OptimizationError(f"frequency errors {e!r}: need finite values > -1")
    s0 = params.link.stiffness_scale
    rows = []
    invalid: list[str] = []
    nan = float("nan")
    with single_blas_thread():
        for x in e:
            p = params.replace({"link.stiffness_scale": s0 * (1.0 + x) ** 2})
            flex = [md.wn for md in closed_loop_modes(p) if md.name == "flexible"]
            wc = FlexibleLinkModel.from_params(p).clamped_frequency
            wf = flex[0] if flex else float("nan")
            try:
                m, _ = playback(p, theta_c, target, tf, window)
            except SimulationError as exc:  # e.g. a step bends a softer link past the bound
                invalid.append(f"e = {x:+.3f}: {exc}")
                rows.append((wc, wf, nan, nan, nan))
                continue
            rows.append((wc, wf, m.residual_tip_max_m, m.residual_hub_max_rad,
                         m.final_error_rad))
    cols = np.array(rows).T
    return InsensitivityCurve(errors=e, clamped_frequency=cols[0], loop_flexible_frequency=cols[1],
                              residual_tip_max_m=cols[2], residual_hub_max_rad=cols[3],
                              final_error_rad=cols[4], invalid=invalid)

"""The paper's second-order fit: theta'' + 2 zeta wn theta' + wn^2 theta = wn^2 theta_c.

The closed loop (servo + plant) from command to hub angle is fitted as one second-order system,
with the command held over each servo period (exact ZOH propagation, as the servo applies it),
by least squares on the measured hub angle. physics.md: over 0-6 s of the 90 deg step the
calibrated testbed gives wn = 4.147 rad/s and zeta = 0.145, the paper's hardware values.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import IdentificationError
from ..params import Params, testbed_params
from ..recording import Recording
from ..simulation import SimResult
from . import statistics as st
from .data import check_recordings
from .grey_box import GreyBoxFit, fit_grey_box
from .residuals import ResidualAnalysis

NAMES = ("second_order.wn", "second_order.zeta")


@dataclass
class SecondOrderFit:
    """Result of :func:`fit_second_order`: wn (rad/s), zeta and the fit statistics."""

    wn: float
    zeta: float
    stderr: dict[str, float]          # {'wn': ..., 'zeta': ...}
    correlation: np.ndarray           # 2 x 2, order (wn, zeta)
    params: Params                    # model.type second_order with the fitted section
    fit: list[st.FitQuality]
    residuals: list[dict[str, np.ndarray]]
    simulated: list[SimResult]
    cost: float
    n_data: int
    warnings: list[str]
    nfev: int
    wall_time_s: float
    t_window: tuple[float, float] | None = None
    identifiable: dict[str, bool] = field(default_factory=dict)
    grey_box: GreyBoxFit | None = None  # the underlying fit (same engine as the high-fidelity one)

    names = ("wn", "zeta")

    @property
    def values(self) -> dict[str, float]:
        return {"wn": self.wn, "zeta": self.zeta}

    @property
    def aic(self) -> float:
        return self.grey_box.aic

    @property
    def bic(self) -> float:
        return self.grey_box.bic

    @property
    def log_likelihood(self) -> float:
        return self.grey_box.log_likelihood

    def residual_analysis(self, max_lag: int = 25, confidence: float = 0.99,
                          input=None) -> list[ResidualAnalysis]:
        return self.grey_box.residual_analysis(max_lag, confidence, input)

    def as_dict(self, residual_analysis: bool = True) -> dict:
        d = self.grey_box.as_dict(residual_analysis)
        rename = {"second_order.wn": "wn", "second_order.zeta": "zeta"}
        for key in ("params", "stderr", "relative_stderr", "identifiable", "start", "bounds"):
            d[key] = {rename.get(k, k): v for k, v in d[key].items()}
        d["names"] = ["wn", "zeta"]
        d["model"] = "second_order"
        d["t_window"] = list(self.t_window) if self.t_window else None
        return d


def step_guess(recording: Recording) -> tuple[float, float]:
    """wn, zeta from the overshoot and peak time of a step-like recording (classical formulas).

    Falls back to (4, 0.2) when the recording is not a clear underdamped step.
    """
    th = recording.theta - recording.theta[0]
    target = recording.theta_c[-1] - recording.theta[0]
    if abs(target) < 1e-6:
        return 4.0, 0.2
    y = th / target
    k = int(np.argmax(y))
    overshoot = float(y[k] - 1.0)
    tp = (recording.t[k] - recording.t[0])
    if not (0.005 < overshoot < 1.0 and tp > 0):
        return 4.0, 0.2
    lg = math.log(overshoot)
    zeta = -lg / math.sqrt(math.pi ** 2 + lg ** 2)
    wn = math.pi / (tp * math.sqrt(1.0 - zeta ** 2))
    return float(np.clip(wn, 0.2, 50.0)), float(np.clip(zeta, 0.01, 2.0))


def fit_second_order(recordings: Sequence[Recording], t_window: tuple[float, float] | None = None,
                     *, params: Params | None = None, start: tuple[float, float] | None = None,
                     max_nfev: int = 100) -> SecondOrderFit:
    """Fit wn and zeta of the second-order closed loop to the measured hub angle.

    Parameters
    ----------
    recordings : sequence of Recording
        Typically one 90 deg step; several recordings are fitted jointly.
    t_window : (t0, t1), optional
        Seconds from each recording's start to fit (physics.md: (0, 6) for the step).
    params : Params, optional
        Base of the returned parameter set (servo rate, link, ...); default the testbed.
    start : (wn, zeta), optional
        Initial guess; default from the overshoot and peak time of the first recording.
    max_nfev : int
        Most residual evaluations.

    Returns
    -------
    SecondOrderFit
        ``params`` has model.type second_order and the fitted second_order section.
    """
    recordings = check_recordings(recordings, params=None, t_window=t_window, n_free=2)
    base = params if params is not None else testbed_params()
    rate = recordings[0].rate
    if any(abs(r.rate - rate) > 1e-9 * rate for r in recordings):
        raise IdentificationError("recordings have different rates: "
                                  + ", ".join(f"{r.name} {r.rate:g} Hz" for r in recordings))
    wn0, zeta0 = start if start is not None else step_guess(recordings[0])
    if not (wn0 > 0 and zeta0 > 0):
        raise IdentificationError(f"start must be wn > 0 and zeta > 0 (got {start!r})")
    p0 = base.replace({"model.type": "second_order", "servo.rate": rate,
                       "second_order": {"wn": float(wn0), "zeta": float(zeta0)}}, effects={})
    g = fit_grey_box(p0, recordings, NAMES, signals=("theta",), max_nfev=max_nfev,
                     t_window=t_window, bounds={"second_order.wn": (0.05, 200.0),
                                                "second_order.zeta": (1e-4, 5.0)},
                     reweight=0, jac_step=1e-4, tol=1e-10, estimate_theta0=False,
                     model_name="second_order")
    rename = {"second_order.wn": "wn", "second_order.zeta": "zeta"}
    # the written file keeps the base's effects (they matter when model.type is switched back)
    fitted = base.replace({"model.type": "second_order", "servo.rate": rate,
                           "second_order": {"wn": g.values["second_order.wn"],
                                            "zeta": g.values["second_order.zeta"]}},
                          meta=dict(g.params.meta))
    warnings = [w.replace("second_order.wn", "wn").replace("second_order.zeta", "zeta")
                for w in g.warnings]
    return SecondOrderFit(
        wn=g.values["second_order.wn"], zeta=g.values["second_order.zeta"],
        stderr={rename[k]: v for k, v in g.stderr.items()}, correlation=g.correlation,
        params=fitted, fit=g.fit, residuals=g.residuals, simulated=g.simulated, cost=g.cost,
        n_data=g.n_data, warnings=warnings, nfev=g.nfev, wall_time_s=g.wall_time_s,
        t_window=t_window, identifiable={rename[k]: v for k, v in g.identifiable.items()},
        grey_box=g)

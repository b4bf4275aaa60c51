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


# the grid of plants of the robust comparison (docs/optimization.md)
GRID_FREQUENCY = np.round(np.arange(-0.2, 0.2 + 1e-9, 0.025), 10)
GRID_COULOMB = (-0.3, 0.0, 0.3)
GRID_TIP_MASS = (-0.2, 0.0, 0.2)


@dataclass
class RobustnessGrid:
    """One command played on a product grid of plants: frequency x Coulomb x tip-mass errors.

    ``residual_tip_max_m`` and ``final_error_rad`` have shape (coulomb, tip_mass, frequency);
    the plant with all errors zero is the parameter file's.
    """

    frequency_errors: np.ndarray
    coulomb_errors: np.ndarray
    tip_mass_errors: np.ndarray
    residual_tip_max_m: np.ndarray
    final_error_rad: np.ndarray
    peak_torque_nm: np.ndarray

    def _nominal(self, a: np.ndarray) -> np.ndarray:
        ic = int(np.argmin(np.abs(self.coulomb_errors)))
        im = int(np.argmin(np.abs(self.tip_mass_errors)))
        return a[ic, im]

    @property
    def frequency_line_tip_m(self) -> np.ndarray:
        """Residual tip on the frequency errors alone (nominal friction and tip mass)."""
        return self._nominal(self.residual_tip_max_m)

    @property
    def frequency_line_error_rad(self) -> np.ndarray:
        return self._nominal(self.final_error_rad)

    def worst(self) -> dict:
        """Worst residual tip (m) and |final error| (rad), on the frequency line and the grid."""
        return {"frequency_line_tip_m": float(np.nanmax(self.frequency_line_tip_m)),
                "frequency_line_error_rad": float(np.nanmax(np.abs(
                    self.frequency_line_error_rad))),
                "grid_tip_m": float(np.nanmax(self.residual_tip_max_m)),
                "grid_error_rad": float(np.nanmax(np.abs(self.final_error_rad)))}

    def to_dict(self) -> dict:
        return {"frequency_errors": self.frequency_errors, "coulomb_errors": self.coulomb_errors,
                "tip_mass_errors": self.tip_mass_errors,
                "residual_tip_max_m": self.residual_tip_max_m,
                "final_error_rad": self.final_error_rad, "peak_torque_nm": self.peak_torque_nm,
                "worst": self.worst()}


def robustness_grid(params: Params, theta_c: np.ndarray, target: float, tf: float,
                    frequency_errors=GRID_FREQUENCY, coulomb_errors=GRID_COULOMB,
                    tip_mass_errors=GRID_TIP_MASS, window: float = 4.0) -> RobustnessGrid:
    """Play ``theta_c`` on every plant of the product grid (one :func:`simulate_batch` call).

    Frequency error e scales link.stiffness_scale by (1 + e)^2; Coulomb and tip-mass errors
    scale actuator.coulomb and link.tip_mass by (1 + e). Residual tip: max |tip| over
    [tf, tf + window]; final error: target - theta at tf + window (the stick-slip plant).
    """
    from ..simulation.batch import simulate_batch
    from .results import plant_params

    fe = np.asarray(frequency_errors, dtype=float)
    ce = np.asarray(coulomb_errors, dtype=float)
    me = np.asarray(tip_mass_errors, dtype=float)
    for name, e in (("frequency", fe), ("coulomb", ce), ("tip mass", me)):
        if e.ndim != 1 or e.size == 0 or not np.all(np.isfinite(e)) or np.any(e <= -1.0):
            raise OptimizationError(f"{name} errors {e!r}: need finite values > -1")
    p = plant_params(params)
    C, M, F = np.meshgrid(ce, me, fe, indexing="ij")
    values = {"link.stiffness_scale": p.link.stiffness_scale * (1.0 + F.ravel()) ** 2,
              "actuator.coulomb": p.actuator.coulomb * (1.0 + C.ravel()),
              "link.tip_mass": p.link.tip_mass * (1.0 + M.ravel())}
    shape = C.shape
    theta_c = np.asarray(theta_c, dtype=float)
    with single_blas_thread():
        try:
            res = simulate_batch(p, theta_c, tf + window, values=values)
        except SimulationError:
            # a plant the command drives out of the model's range (a step on a soft link):
            # play one by one and leave those points nan
            return _grid_one_by_one(p, theta_c, target, tf, window, values, fe, ce, me, shape)
    after = (res.t >= tf - 1e-9) & (res.t <= tf + window + 1e-9)
    tip = np.max(np.abs(res.tip[:, after]), axis=1).reshape(shape)
    err = (target - res.theta[:, -1]).reshape(shape)
    torque = np.max(np.abs(res.tau), axis=1).reshape(shape)
    return RobustnessGrid(frequency_errors=fe, coulomb_errors=ce, tip_mass_errors=me,
                          residual_tip_max_m=tip, final_error_rad=err, peak_torque_nm=torque)


def _grid_one_by_one(p, theta_c, target, tf, window, values, fe, ce, me, shape):
    names = list(values)
    out = np.full((3, int(np.prod(shape))), np.nan)
    for i in range(out.shape[1]):
        pi = p.replace({k: float(values[k][i]) for k in names})
        try:
            m, _ = playback(pi, theta_c, target, tf, window)
        except SimulationError:
            continue
        out[:, i] = (m.residual_tip_max_m, m.final_error_rad, m.peak_torque_nm)
    tip, err, torque = (x.reshape(shape) for x in out)
    return RobustnessGrid(frequency_errors=fe, coulomb_errors=ce, tip_mass_errors=me,
                          residual_tip_max_m=tip, final_error_rad=err, peak_torque_nm=torque)

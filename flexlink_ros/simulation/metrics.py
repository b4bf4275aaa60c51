"""Figures of merit of a played command: what a user asks of a slew."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .closed_loop import SimResult


@dataclass(frozen=True)
class PlaybackMetrics:
    final_error_rad: float      # target - theta at the end of the run
    overshoot_rad: float        # max excursion past the target in the direction of the move (>= 0)
    peak_torque_nm: float
    peak_tip_m: float           # max |tip deflection| over the run
    residual_tip_max_m: float   # max |tip| from tf to tf + window
    residual_hub_max_rad: float  # max |theta - theta(end)| from tf to tf + window
    settle_time_s: float        # last time |target - theta| > tolerance (nan if never settled)
    stick_slip_events: int

    def as_dict(self) -> dict:
        return asdict(self)


def playback_metrics(res: SimResult, target: float, tf: float, window: float = 4.0,
                     settle_tol: float | None = None) -> PlaybackMetrics:
    """Metrics of ``res`` for a rest-to-rest move to ``target`` that should be done at ``tf``.

    settle_tol defaults to 2 % of the move (at least 1e-3 rad).
    """
    t, th = res.t, res.theta
    sgn = 1.0 if target >= 0 else -1.0
    after = (t >= tf - 1e-9) & (t <= tf + window + 1e-9)
    if not after.any():
        after = t >= t[-1]
    tol = settle_tol if settle_tol is not None else max(1e-3, 0.02 * abs(target))
    out = np.nonzero(np.abs(target - th) > tol)[0]
    if out.size == 0:
        settle = 0.0
    elif out[-1] == t.size - 1:
        settle = float("nan")
    else:
        settle = float(t[out[-1] + 1])
    th_after = th[after]
    return PlaybackMetrics(
        final_error_rad=float(target - th[-1]),
        overshoot_rad=float(max(0.0, np.max(sgn * (th - target)))),
        peak_torque_nm=float(np.max(np.abs(res.tau))),
        peak_tip_m=float(np.max(np.abs(res.tip))),
        residual_tip_max_m=float(np.max(np.abs(res.tip[after]))),
        residual_hub_max_rad=float(np.max(np.abs(th_after - th_after[-1]))),
        settle_time_s=settle,
        stick_slip_events=int(res.events),
    )

"""Replay: play a recording's theta_c through the offline simulator and compare sample by sample."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import BagError
from ..params import Params
from ..recording import Recording

_SIGNALS = (("theta", "rad"), ("theta_dot", "rad/s"), ("tip", "m"), ("tau", "N m"))


@dataclass
class SignalComparison:
    signal: str
    unit: str
    rmse: float
    max_abs: float
    n: int


@dataclass
class ReplayComparison:
    """Sample-by-sample differences (replay - recording) on the common ticks."""

    recorded: str
    replayed: str
    n: int
    signals: list[SignalComparison] = field(default_factory=list)
    lag: int = 0   # replay tick k is compared with recording tick k - lag

    def get(self, signal: str) -> SignalComparison | None:
        return next((s for s in self.signals if s.signal == signal), None)

    def as_dict(self) -> dict:
        return {"recorded": self.recorded, "replayed": self.replayed, "n": self.n,
                "lag_ticks": self.lag,
                "signals": {s.signal: {"unit": s.unit, "rmse": s.rmse, "max_abs": s.max_abs,
                                       "n": s.n} for s in self.signals}}

    def format(self) -> str:
        lines = [f"recording  {self.recorded}", f"replay     {self.replayed}",
                 f"ticks      {self.n}" + (f" (replay shifted by {self.lag} ticks to match "
                                           "theta_c)" if self.lag else ""),
                 "signal      RMSE            max |diff|"]
        for s in self.signals:
            extra = ""
            if s.signal == "theta":
                extra = f"   ({math.degrees(s.rmse):.3g} deg RMSE)"
            elif s.signal == "tip":
                extra = f"   ({s.rmse * 1000:.3g} mm RMSE)"
            lines.append(f"{s.signal:<10}  {s.rmse:<14.6g}  {s.max_abs:<14.6g} {s.unit}{extra}")
        return "\n".join(lines)


def command_lag(a: np.ndarray, b: np.ndarray, max_lag: int) -> int:
    """The shift L (|L| <= max_lag) with b[k + L] closest to a[k] (least squares over the
    overlap, ties to the smallest |L|): real-time playback starts at an arbitrary tick."""
    best, best_cost = 0, np.inf
    for lag in sorted(range(-max_lag, max_lag + 1), key=abs):
        lo, hi = max(0, -lag), min(len(a), len(b) - lag)
        if hi - lo < max(2, min(len(a), len(b)) // 2):
            continue
        d = a[lo:hi] - b[lo + lag:hi + lag]
        cost = float(np.mean(d * d))
        if cost < best_cost - 1e-15 * max(1.0, best_cost):
            best, best_cost = lag, cost
    return best


def compare_recordings(recorded: Recording, replayed: Recording, *,
                       max_lag: int = 0) -> ReplayComparison:
    """RMSE and max |difference| of theta, theta_dot, tip (when both have it) and tau.

    The recordings are compared tick by tick from their first samples, the replay shifted by
    the lag (at most ``max_lag`` ticks) that best lines up the two theta_c; the overlap sets
    the length. Both must be at the same rate.
    """
    if abs(recorded.rate - replayed.rate) > 1e-9 * recorded.rate:
        raise BagError(f"{recorded.name} is at {recorded.rate:g} Hz, {replayed.name} at "
                       f"{replayed.rate:g} Hz: cannot compare tick by tick")
    lag = command_lag(np.asarray(recorded.theta_c, float), np.asarray(replayed.theta_c, float),
                      max_lag) if max_lag else 0
    lo, hi = max(0, -lag), min(len(recorded), len(replayed) - lag)
    n = max(0, hi - lo)
    out = ReplayComparison(recorded.name, replayed.name, n, lag=lag)
    for name, unit in _SIGNALS:
        a, b = getattr(recorded, name), getattr(replayed, name)
        if a is None or b is None or n == 0:
            continue
        d = np.asarray(b[lo + lag:hi + lag], float) - np.asarray(a[lo:hi], float)
        d = d[np.isfinite(d)]
        if d.size == 0:
            continue
        out.signals.append(SignalComparison(name, unit, float(np.sqrt(np.mean(d * d))),
                                            float(np.max(np.abs(d))), int(d.size)))
    return out


def replay_offline(recording: Recording, params: Params, *, theta0: float | None = None):
    """Simulate the recorded theta_c with ``params`` and compare with the recording.

    ``theta0`` (the hub angle at the first tick) defaults to the recorded true angle when the
    bag has the plant state, else the measured one.

    Returns
    -------
    (SimResult, ReplayComparison)
    """
    from ..simulation import simulate
    if len(recording) < 2:
        raise BagError(f"{recording.name}: too short to replay ({len(recording)} ticks)")
    if abs(recording.rate - params.servo.rate) > 1e-9 * params.servo.rate:
        raise BagError(f"{recording.name}: recorded at {recording.rate:g} Hz, but the parameter "
                       f"file's servo runs at {params.servo.rate:g} Hz ({params.source})")
    if not np.all(np.isfinite(recording.theta_c)):
        raise BagError(f"{recording.name}: theta_c has non-finite samples")
    if theta0 is None:
        true = recording.meta.get("true_state", {}).get("theta")
        theta0 = float(true[0]) if true is not None and np.isfinite(true[0]) \
            else float(recording.theta[0])
    duration = (len(recording) - 1) / recording.rate
    res = simulate(params, recording.theta_c, duration, theta0=theta0)
    res.t = res.t + recording.t[0]
    replayed = Recording.from_sim(res, name="replay", rate=recording.rate)
    return res, compare_recordings(recording, replayed)

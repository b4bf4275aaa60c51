"""Commands theta_c(t) sampled at the servo rate: steps, smooth moves, piecewise-constant rates."""
from __future__ import annotations

import numpy as np

from ..errors import ParameterError


def _ticks(duration: float, rate: float) -> np.ndarray:
    if not (duration > 0 and rate > 0):
        raise ParameterError("duration and rate must be > 0", field="duration", value=duration)
    n = int(round(duration * rate))
    return np.arange(n + 1) / rate


def step(target: float, duration: float, rate: float = 50.0) -> np.ndarray:
    """theta_c = target from t = 0 on (the paper's identification experiment)."""
    t = _ticks(duration, rate)
    return np.full(t.size, float(target))


def min_jerk(target: float, tf: float, duration: float, rate: float = 50.0) -> np.ndarray:
    """Quintic minimum-jerk rest-to-rest move reaching target at tf, then held."""
    t = _ticks(duration, rate)
    s = np.clip(t / tf, 0.0, 1.0)
    return target * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)


def from_rates(u, tf: float, duration: float | None = None, rate: float = 50.0,
               theta_c0: float = 0.0) -> np.ndarray:
    """theta_c from a piecewise-constant rate u = d(theta_c)/dt on len(u) equal intervals of [0, tf].

    theta_c(t) is piecewise linear; it is sampled at the servo ticks and held after tf.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim != 1 or u.size == 0:
        raise ParameterError("u must be a non-empty 1-D array", field="u")
    if not tf > 0:
        raise ParameterError("tf must be > 0", field="tf", value=tf)
    t = _ticks(duration if duration is not None else tf, rate)
    edges = np.linspace(0.0, tf, u.size + 1)
    knots = theta_c0 + np.concatenate([[0.0], np.cumsum(u * np.diff(edges))])
    return np.interp(t, edges, knots)


def named_command(kind: str, target: float, tf: float, duration: float,
                  rate: float = 50.0) -> tuple[np.ndarray, float]:
    """(theta_c samples, move time) of the CLI's named commands: 'step' (move time 0) or
    'min_jerk' (reaching target at tf)."""
    if kind == "step":
        return step(target, duration, rate), 0.0
    if kind == "min_jerk":
        return min_jerk(target, tf, duration, rate), tf
    raise ParameterError("must be step or min_jerk", field="command", value=kind)

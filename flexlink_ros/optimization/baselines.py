"""Baseline commands played on the same plant: step, minimum-jerk and ZV / ZVD / EI shaped steps.

The shapers are designed on the oscillatory modes of the linearised sampled loop
(:func:`~flexlink_ros.optimization.design_models.closed_loop_modes`: the servo mode and the
flexible mode as the 50 Hz PD loop sees them) or on a given frequency and damping. By default
they shape a step (``base='step'``, the classic use); ``base='min_jerk'`` shapes the
minimum-jerk move of duration tf instead.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..errors import OptimizationError
from ..params import Params
from ..simulation import min_jerk
from ..blas import single_blas_thread
from .design_models import Mode, closed_loop_modes
from .problem import SlewProblem
from .results import DesignResult, playback
from .shapers import SHAPERS, Shaper, design_shaper

BASELINES = ("step", "min_jerk") + SHAPERS
MODE_CHOICES = ("both", "flexible", "servo")
BASES = ("step", "min_jerk")


def shaper_modes(params: Params, which: str = "both", frequency: float | None = None,
                 damping: float = 0.0) -> list[Mode]:
    """The mode(s) a shaper cancels.

    ``frequency`` (rad/s) with ``damping`` gives one explicit mode; otherwise ``which`` picks
    from the linearised sampled loop: 'servo', 'flexible' or 'both'.
    """
    if frequency is not None:
        if not (isinstance(frequency, (int, float)) and math.isfinite(frequency) and frequency > 0):
            raise OptimizationError(f"mode frequency {frequency!r}: must be > 0 rad/s")
        if not (isinstance(damping, (int, float)) and 0.0 <= damping < 1.0):
            raise OptimizationError(f"mode damping {damping!r}: must be in [0, 1)")
        return [Mode("given", float(frequency), float(damping))]
    if which not in MODE_CHOICES:
        raise OptimizationError(f"modes {which!r}: must be one of {', '.join(MODE_CHOICES)}")
    modes = {m.name: m for m in closed_loop_modes(params)}
    names = ("servo", "flexible") if which == "both" else (which,)
    missing = [n for n in names if n not in modes]
    if missing:
        raise OptimizationError(f"the linearised loop of {params.source} has no oscillatory "
                                f"{' or '.join(missing)} mode to shape for")
    return [modes[n] for n in names]


def baseline(params: Params, kind: str, target: float = math.pi / 2, tf: float = 2.0, *,
             modes: str | list[Mode] = "both", base: str = "step", tolerance: float = 0.05,
             play: bool = True, window: float = 4.0) -> DesignResult:
    """A baseline command as a :class:`DesignResult` (same form as an optimized design).

    Parameters
    ----------
    kind : {'step', 'min_jerk', 'zv', 'zvd', 'ei'}
    target : float
        rad.
    tf : float
        Duration of the minimum-jerk move (for 'min_jerk', and for shapers with
        base='min_jerk'), s.
    modes : 'both' | 'flexible' | 'servo' | list of Mode
        What a shaper cancels.
    base : {'step', 'min_jerk'}
        The command a shaper is applied to.
    tolerance : float
        EI's vibration tolerance at the design frequency.

    Returns
    -------
    DesignResult
        ``tf`` is when the command reaches the target (0 for the step, the last impulse for a
        shaped step); the residual vibration is measured from then on.
    """
    with single_blas_thread():
        return _baseline(params, kind, target, tf, modes, base, tolerance, play, window)


def _baseline(params, kind, target, tf, modes, base, tolerance, play, window):
    if kind not in BASELINES:
        raise OptimizationError(f"baseline {kind!r}: must be one of {', '.join(BASELINES)}")
    if base not in BASES:
        raise OptimizationError(f"base {base!r}: must be one of {', '.join(BASES)}")
    SlewProblem(target=target, tf=tf, intervals=1).validate(params, kind)
    rate = params.servo.rate
    start = time.perf_counter()
    shaper: Shaper | None = None
    if kind == "step" or (kind in SHAPERS and base == "step"):
        cmd = np.array([float(target)])
    else:
        cmd = min_jerk(target, tf, tf, rate)
    if kind in SHAPERS:
        mode_list = shaper_modes(params, modes) if isinstance(modes, str) else list(modes)
        shaper = design_shaper(kind, mode_list, rate, tolerance)
        cmd = shaper.apply(cmd, rate)
    design_time = time.perf_counter() - start
    n = cmd.size - 1
    t = np.arange(n + 1) / rate
    done = n / rate
    theta_c_dot = np.zeros(n + 1)
    theta_c_dot[:-1] = np.diff(cmd) * rate
    info = {"base": base if kind in SHAPERS else kind}
    if shaper is not None:
        info["shaper"] = shaper.to_dict()
    result = DesignResult(
        model=kind, target=float(target), tf=done, t=t, theta_c=cmd, theta_c_dot=theta_c_dot,
        u=None, cost=None, constraint_residuals={"theta_c_tf_rad": float(cmd[-1] - target)},
        iterations=0, solve_time_s=design_time, success=True,
        message=f"{kind} baseline" + (f" on {base}" if shaper is not None else ""),
        rate=rate, info=info)
    if play:
        result.playback, result.playback_series = playback(params, cmd, target, done, window)
    return result

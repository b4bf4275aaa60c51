"""Checks and views of the recordings identification consumes.

Every fit starts by calling :func:`check_recordings`: a recording with NaNs, too few samples, a
time grid that is not the servo's, or no excitation at all cannot give meaningful parameters,
and the user must learn which recording and which signal is at fault before any optimiser runs.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..errors import IdentificationError
from ..params import Params
from ..recording import Recording

#: A recording shorter than this cannot show a closed-loop response of the testbed (the slow
#: second-order pole has a period of about 1.5 s).
MIN_DURATION_S = 1.0
#: Relative tolerance on the spacing of the time stamps (bags carry tick times, which jitter a bit).
GRID_TOLERANCE = 0.05

SIGNALS = ("theta", "tip", "theta_dot")


def measured(recording: Recording, signal: str) -> np.ndarray | None:
    """The measured array of ``signal`` ('theta', 'tip' or 'theta_dot'), None when not recorded."""
    if signal not in SIGNALS:
        raise IdentificationError(f"unknown signal {signal!r}; known: {', '.join(SIGNALS)}")
    return getattr(recording, signal)


def window_mask(recording: Recording, t_window: tuple[float, float] | None) -> np.ndarray:
    """Samples that enter the fit: inside ``t_window`` (s from the recording's start), never sample 0.

    Sample 0 is the initial condition every simulation starts from, so its residual is zero by
    construction and would only inflate the number of data.
    """
    t = recording.t - recording.t[0]
    mask = np.ones(t.size, dtype=bool)
    mask[0] = False
    if t_window is not None:
        t0, t1 = t_window
        mask &= (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    return mask


def check_recordings(recordings: Sequence[Recording], *, params: Params | None = None,
                     signals: Sequence[str] = ("theta",), t_window=None, n_free: int = 0,
                     min_duration: float = MIN_DURATION_S) -> list[Recording]:
    """Validate recordings for identification; raise :class:`IdentificationError` naming the problem.

    Parameters
    ----------
    recordings : sequence of Recording
        The data. An empty sequence is an error.
    params : Params, optional
        When given, every recording's rate must equal ``servo.rate`` (the simulation runs on the
        servo grid and plays one command sample per tick).
    signals : sequence of str
        Signals that will be matched; 'theta' must be present and finite. Optional signals
        ('tip') may be absent (None) but, when present, must be finite.
    t_window : (float, float), optional
        Fit window, s from each recording's start; it must hold enough samples.
    n_free : int
        Number of parameters to estimate: the data must outnumber them.
    min_duration : float
        Shortest acceptable recording, s.

    Returns
    -------
    list of Recording
        The same recordings, as a list.
    """
    recordings = list(recordings)
    if not recordings:
        raise IdentificationError("no recordings given: identification needs at least one")
    if t_window is not None:
        t0, t1 = t_window
        if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0 >= 0):
            raise IdentificationError(f"t_window must be (t0, t1) with 0 <= t0 < t1 (got {t_window!r})")
    for rec in recordings:
        if not isinstance(rec, Recording):
            raise IdentificationError(f"expected a Recording, got {type(rec).__name__}")
        name = rec.name
        n = len(rec)
        if n < 2:
            raise IdentificationError(f"recording '{name}': has {n} sample(s); too short for "
                                      "identification")
        for sig in ("t", "theta_c", "theta") + tuple(s for s in signals if s != "theta"):
            a = getattr(rec, sig)
            if a is None:
                if sig in ("t", "theta_c", "theta"):
                    raise IdentificationError(f"recording '{name}': signal {sig} is missing")
                continue
            bad = ~np.isfinite(a)
            if bad.any():
                k = int(np.argmax(bad))
                raise IdentificationError(
                    f"recording '{name}': signal {sig} has {int(bad.sum())} non-finite (NaN/inf) "
                    f"sample(s), the first at sample {k} (t = {rec.t[k] - rec.t[0]:.3f} s if the "
                    "time stamps are valid); trim or repair the recording")
        if not (rec.rate > 0 and math.isfinite(rec.rate)):
            raise IdentificationError(f"recording '{name}': rate must be > 0 (got {rec.rate!r})")
        dt = 1.0 / rec.rate
        steps = np.diff(rec.t)
        off = np.abs(steps - dt) > GRID_TOLERANCE * dt
        if off.any():
            k = int(np.argmax(off))
            raise IdentificationError(
                f"recording '{name}': time stamps are not on the {rec.rate:g} Hz servo grid "
                f"(step {steps[k]:.5f} s after sample {k}, expected {dt:.5f} s); the fit plays "
                "one command sample per servo tick")
        if params is not None and abs(rec.rate - params.servo.rate) > 1e-9 * params.servo.rate:
            raise IdentificationError(
                f"recording '{name}': recorded at {rec.rate:g} Hz but servo.rate of "
                f"{params.source} is {params.servo.rate:g} Hz")
        duration = (n - 1) * dt
        if duration < min_duration - 1e-9:
            raise IdentificationError(
                f"recording '{name}': {duration:.2f} s ({n} samples) is too short for "
                f"identification; need at least {min_duration:g} s")
        used = int(window_mask(rec, t_window).sum())
        if used < 10:
            raise IdentificationError(
                f"recording '{name}': only {used} sample(s) inside t_window {t_window!r}")
        if np.ptp(rec.theta_c) == 0.0 and abs(rec.theta_c[0] - rec.theta[0]) < 1e-9 \
                and np.ptp(rec.theta) < 1e-9:
            raise IdentificationError(
                f"recording '{name}': no excitation (theta_c is constant at the initial hub angle "
                "and the hub does not move); nothing to identify")
    n_data = sum(int(window_mask(r, t_window).sum()) for r in recordings)
    if n_free and n_data <= n_free:
        raise IdentificationError(f"{n_data} samples cannot determine {n_free} free parameters")
    return recordings


#: A recording whose used signals are more than this fraction interpolated (ticks without a
#: measurement in the bag) is refused: the fit would match made-up samples.
MAX_FILLED_FRACTION = 0.1


def reader_warnings(recordings: Sequence[Recording], signals: Sequence[str] = ("theta",)) -> list[str]:
    """Warnings about samples the bag reader had to interpolate (``meta['filled']``).

    Raises IdentificationError when more than MAX_FILLED_FRACTION of a used signal is filled.
    """
    out = []
    for rec in recordings:
        filled = rec.meta.get("filled") if isinstance(rec.meta, dict) else None
        if not isinstance(filled, dict):
            continue
        for sig in ("theta_c", "tau") + tuple(signals):
            k = int(filled.get(sig, 0) or 0)
            if k == 0:
                continue
            frac = k / max(len(rec), 1)
            if frac > MAX_FILLED_FRACTION:
                raise IdentificationError(
                    f"recording '{rec.name}': {k} of {len(rec)} samples of {sig} are missing or "
                    f"non-finite in the bag ({100 * frac:.0f} %, more than "
                    f"{100 * MAX_FILLED_FRACTION:.0f} %); repair or trim the bag")
            out.append(f"recording '{rec.name}': {k} sample(s) of {sig} were missing or non-finite "
                       "in the bag and are interpolated by the reader")
    return out

"""What the diagnosis needs to know about the data before any model is run.

* which signals every recording carries (the hub angle always; the tip when recorded),
* how large the measurement noise is, estimated from the data alone (no model), so that
  "the model explains the data to the noise level" has a meaning,
* whether the hub angle sits on an encoder lattice (a quantised encoder),
* which samples are used for fitting and which are held out for validation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import IdentificationError
from ..params import Params
from ..recording import Recording

try:  # the identification engine's checks, when present (same messages everywhere)
    from ..identification.data import check_recordings as _check_recordings
except ImportError:  # pragma: no cover - identification is part of the package
    _check_recordings = None


class DiagnosisError(IdentificationError):
    """The diagnosis cannot run on these inputs (no data, bad data, bad options)."""


#: Signals the diagnosis compares, in this order; 'tip' only when every recording has it.
SIGNALS = ("theta", "tip")


def check_inputs(nominal: Params, recordings: Sequence[Recording]) -> list[Recording]:
    """Validate the nominal model and the recordings; raise DiagnosisError naming the problem.

    Parameters
    ----------
    nominal : Params
        The model to diagnose.
    recordings : sequence of Recording
        At least one; each with finite theta_c, theta (and tip when present) on the servo grid.

    Returns
    -------
    list of Recording
    """
    if not isinstance(nominal, Params):
        raise DiagnosisError(f"the nominal model must be a Params, got {type(nominal).__name__}")
    recordings = list(recordings) if recordings is not None else []
    if not recordings:
        raise DiagnosisError("no recordings given: the diagnosis needs at least one bag")
    names = [getattr(r, "name", None) for r in recordings]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise DiagnosisError(f"recordings must have distinct names; repeated: {', '.join(map(str, dup))}")
    for rec in recordings:
        if not isinstance(rec, Recording):
            raise DiagnosisError(f"expected a Recording, got {type(rec).__name__}")
        for sig in ("theta_dot", "tau"):
            a = getattr(rec, sig)
            if a is not None and not np.all(np.isfinite(a)):
                k = int(np.argmax(~np.isfinite(a)))
                raise DiagnosisError(f"recording '{rec.name}': signal {sig} has "
                                     f"{int((~np.isfinite(a)).sum())} non-finite (NaN/inf) "
                                     f"sample(s), the first at sample {k}")
    sigs = ("theta", "tip") if all(r.tip is not None for r in recordings) else ("theta",)
    try:
        if _check_recordings is not None:
            _check_recordings(recordings, params=nominal, signals=sigs)
        else:
            _own_checks(recordings, nominal)
    except IdentificationError as exc:
        raise DiagnosisError(str(exc)) from None
    return recordings


def _own_checks(recordings, nominal):  # pragma: no cover - used only without identification
    for rec in recordings:
        for sig in ("theta_c", "theta", "tip"):
            a = getattr(rec, sig)
            if a is not None and not np.all(np.isfinite(a)):
                raise DiagnosisError(f"recording '{rec.name}': signal {sig} has non-finite samples")
        if len(rec) < 50:
            raise DiagnosisError(f"recording '{rec.name}': {len(rec)} samples are too few")
        if abs(rec.rate - nominal.servo.rate) > 1e-9:
            raise DiagnosisError(f"recording '{rec.name}': rate {rec.rate} Hz differs from "
                                 f"servo.rate {nominal.servo.rate} Hz")


def signals_of(recordings: Sequence[Recording]) -> tuple[str, ...]:
    """The signals compared: theta, plus tip when every recording has it."""
    return SIGNALS if all(r.tip is not None for r in recordings) else ("theta",)


def measured(rec: Recording, signal: str) -> np.ndarray:
    return getattr(rec, signal)


# -- noise ----------------------------------------------------------------------------------

def difference_noise(y: np.ndarray, order: int = 3) -> float:
    """Standard deviation of white measurement noise in y, from its order-th differences.

    For white noise e the k-th difference has variance C(2k, k) sigma^2, while a signal that is
    smooth on the sample grid is suppressed by (omega dt)^k. The median absolute deviation makes
    the estimate robust to the samples where the motion is fast (a minority in a slew).

    Parameters
    ----------
    y : ndarray
        Samples on a uniform grid.
    order : int
        Difference order k (3 suppresses the testbed's 2 Hz mode by ~70x at 50 Hz).

    Returns
    -------
    float
        sigma estimate, in the unit of y (0 for noise-free data at rest).
    """
    y = np.asarray(y, float)
    if y.size <= order + 2:
        return 0.0
    d = np.diff(y, n=order)
    mad = float(np.median(np.abs(d - np.median(d))))
    return 1.4826 * mad / math.sqrt(math.comb(2 * order, order))


@dataclass(frozen=True)
class Lattice:
    """An encoder lattice found in the hub angle."""

    counts: int          # counts per revolution
    resolution: float    # rad, 2 pi / counts
    fraction_on: float   # share of samples within 1e-9 rad of the lattice


def encoder_lattice(thetas: Sequence[np.ndarray], max_counts: int = 2 ** 20) -> Lattice | None:
    """Detect a quantised encoder: every hub-angle sample a multiple of 2 pi / N.

    The smallest non-zero step between distinct sample values estimates the resolution; N is
    the integer nearest 2 pi / resolution, and the lattice is accepted when 99 % of the samples
    of every recording lie on it (to 1e-9 rad). Returns None otherwise.
    """
    vals = np.concatenate([np.asarray(t, float) for t in thetas])
    u = np.unique(vals)
    if u.size < 3:
        return None
    steps = np.diff(u)
    steps = steps[steps > 1e-12]
    if steps.size == 0:
        return None
    res0 = float(np.min(steps))
    counts = int(round(2.0 * math.pi / res0))
    if counts <= 0 or counts > max_counts:
        return None
    best = None
    for n in {counts, counts - 1, counts + 1}:
        if n <= 0:
            continue
        res = 2.0 * math.pi / n
        k = vals / res
        on = float(np.mean(np.abs(k - np.round(k)) * res < 1e-9))
        if best is None or on > best.fraction_on:
            best = Lattice(n, res, on)
    return best if best is not None and best.fraction_on >= 0.99 else None


#: Window of the local noise estimate, s (50 samples at the testbed's 50 Hz).
NOISE_WINDOW_S = 1.0


def local_difference_noise(series: Sequence[np.ndarray], rate: float,
                           window_s: float = NOISE_WINDOW_S) -> float:
    """Noise standard deviation of one sensor: the median of difference_noise over windows.

    Every recording is cut into windows of ``window_s``; each window's difference estimate is
    the sensor noise plus whatever fast signal the window holds. A lightly damped mode near
    the Nyquist rate is not suppressed by the differences (a 15 Hz mode at 50 Hz is amplified
    about 4 x by the third difference, as much as the noise) and rings for seconds after a
    step, so it inflates every estimate taken over a whole recording that holds it; the median
    over windows takes the level most of the data show, the sensor's. Series shorter than two
    windows give their whole-series estimate.
    """
    w = max(8, int(round(window_s * rate)))
    est = []
    for y in series:
        y = np.asarray(y, float)
        if y.size < 2 * w:
            est.append(difference_noise(y))
            continue
        est += [difference_noise(y[a:a + w]) for a in range(0, y.size - w + 1, w)]
    return float(np.median(est)) if est else 0.0


def noise_levels(recordings: Sequence[Recording], signals: Sequence[str],
                 lattice: Lattice | None = None, declared: Params | None = None,
                 local: bool = False) -> dict[str, float]:
    """One noise standard deviation per signal, pooled over the recordings.

    The model-free difference estimate (the RMS over the recordings of each one's
    difference_noise; ``local``: local_difference_noise, the median over 1 s windows), floored
    by the quantisation noise resolution/sqrt(12) when the angle sits on a lattice (at rest a
    quantised angle is constant and its differences vanish) and by a tiny absolute floor so
    that noise-free data stay usable.
    """
    out = {}
    for sig in signals:
        if local:
            sigma = local_difference_noise([getattr(r, sig) for r in recordings],
                                           recordings[0].rate)
        else:
            est = [difference_noise(getattr(r, sig)) for r in recordings]
            sigma = float(np.sqrt(np.mean(np.square(est))))
        floor = 1e-9
        if sig == "theta":
            res = 0.0
            if lattice is not None:
                res = lattice.resolution
            elif declared is not None and declared.sensor.encoder_counts > 0:
                res = 2 * math.pi / declared.sensor.encoder_counts
            if res > 0:
                # quantisation adds res^2 / 12 that the differences of a staircase miss
                sigma = math.sqrt(sigma ** 2 + res ** 2 / 12.0)
        out[sig] = max(sigma, floor)
    return out


# -- which samples fit, which validate ------------------------------------------------------

def fold_masks(recordings: Sequence[Recording], block_s: float = 1.0,
               heldout_bags: Sequence[str] = ()) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Training and held-out sample masks per recording.

    With ``heldout_bags`` those recordings are held out whole and the others fit. Otherwise
    every recording is cut into blocks of ``block_s`` seconds, alternately fitted and held out,
    so that both sets see the move and the rest after it. Sample 0 (the initial condition the
    simulation starts from) is in neither.
    """
    names = [r.name for r in recordings]
    unknown = [b for b in heldout_bags if b not in names]
    if unknown:
        raise DiagnosisError(f"held-out bag(s) {', '.join(unknown)} are not among the recordings "
                             f"({', '.join(names)})")
    if heldout_bags and len(set(heldout_bags)) >= len(recordings):
        raise DiagnosisError("every recording is held out: keep at least one for fitting")
    if not block_s > 0:
        raise DiagnosisError(f"held-out block length must be > 0 s (got {block_s!r})")
    train, held = [], []
    for rec in recordings:
        n = len(rec)
        if heldout_bags:
            ho = np.full(n, rec.name in heldout_bags)
        else:
            t = np.arange(n) / rec.rate
            ho = (np.floor(t / block_s).astype(int) % 2) == 1
        ho[0] = False
        tr = ~ho
        tr[0] = False
        train.append(tr)
        held.append(ho)
    return train, held


def rate_is_difference(recordings: Sequence[Recording], rel_tol: float = 1e-9) -> bool:
    """Is every rate reading (after the first) the backward difference of the angle readings?

    A tachometer's continuous noise matches (theta_k - theta_k-1) rate to within a relative
    round-off tolerance with vanishing probability; a differenced encoder always does.
    """
    any_motion = False
    for rec in recordings:
        w = np.asarray(rec.theta_dot, float) if rec.theta_dot is not None else None
        if w is None or w.size < 3:
            return False
        d = np.diff(np.asarray(rec.theta, float)) * rec.rate
        scale = max(float(np.max(np.abs(d))), 1e-12)
        if np.max(np.abs(w[1:] - d)) > rel_tol * scale:
            return False
        any_motion |= bool(np.any(d != 0))
    return any_motion


# -- where the hub rests ----------------------------------------------------------------------

#: A rest run: the measured angle changes by less than 3 sigma sqrt 2 between REST_HALF_S
#: before and after each sample, for at least REST_MIN_S.
REST_HALF_S = 0.1
REST_MIN_S = 0.3


def rest_runs(theta: np.ndarray, sigma_theta: float, rate: float) -> np.ndarray:
    """Label each sample with its rest run of the hub (-1 while it moves).

    A sample is still when the measured angle changes by less than 3 sigma sqrt 2 between
    REST_HALF_S before and after it; a run of still samples at least REST_MIN_S long is a rest.
    """
    th = np.asarray(theta, float)
    n, h = th.size, max(1, int(round(REST_HALF_S * rate)))
    still = np.zeros(n, bool)
    if n > 2 * h:
        still[h:n - h] = np.abs(th[2 * h:] - th[:-2 * h]) < 3.0 * math.sqrt(2.0) * sigma_theta
        still[:h], still[n - h:] = still[h], still[n - h - 1]
    labels, k, run, min_n = np.full(n, -1, int), 0, 0, max(2, int(round(REST_MIN_S * rate)))
    while k < n:
        if not still[k]:
            k += 1
            continue
        j = k
        while j < n and still[j]:
            j += 1
        if j - k >= min_n:
            labels[k:j] = run
            run += 1
        k = j
    return labels


def rest_groups(recordings: Sequence[Recording], sigma_theta: float,
                masks: Sequence[Sequence[np.ndarray]]) -> list[list[np.ndarray]]:
    """Per recording, the sample indices of each rest run within each mask (train, held).

    Where a hub that friction holds comes to rest is decided by the sensor noise in the loop
    as much as by the physics (the servo acts on noisy readings while it stops); no noise-free
    model predicts it. Each rest run therefore gets one free offset per mask: the likelihood
    of every model (and of the null's replicas) is that of the hub residual with each run's
    mean removed, on the training and on the held-out samples separately (no leak between
    them). Sample 0 (the initial angle) is in no group.
    """
    out = []
    for i, rec in enumerate(recordings):
        lab = rest_runs(rec.theta, sigma_theta, rec.rate)
        groups = []
        for ms in masks:
            m = np.asarray(ms[i], bool).copy()
            m[0] = False
            for r in np.unique(lab[lab >= 0]):
                g = np.flatnonzero((lab == r) & m)
                if g.size >= 2:
                    groups.append(g)
        out.append(groups)
    return out


def without_rest_offsets(residual: np.ndarray, groups: Sequence[np.ndarray]) -> np.ndarray:
    """The hub residual with each rest group's mean removed (rest_groups)."""
    r = np.array(residual, float, copy=True)
    for g in groups:
        r[g] -= r[g].mean()
    return r

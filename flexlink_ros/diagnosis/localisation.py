"""Where and in which operating regime the model and the data disagree.

The residual of a signal, divided by its noise level, is white with unit variance where the
model is right. A window of W samples whose mean square exceeds the 99.9 % point of
chi^2(W)/W is significant; neighbouring significant windows are merged into intervals. Each
interval is described by the regime the testbed was in (at rest, moving fast, at a velocity
reversal, after the move, at high torque, with the residual oscillating at some frequency), and
the whole residual by its statistics: whiteness (Ljung-Box), spectrum peaks, and correlation
with physically meaningful regressors (sign(theta_dot), theta_dot^2, position, delayed torque).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import signal as sps
from scipy import stats

from ..recording import Recording

try:
    from ..identification.residuals import residual_analysis as _residual_analysis
except ImportError:  # pragma: no cover
    _residual_analysis = None


@dataclass
class Window:
    """A time interval of one recording where a residual is significant."""

    bag: str
    signal: str
    t_start: float      # s from the recording's start
    t_end: float
    peak_z: float       # largest |residual| / noise inside
    rms_z: float        # RMS of residual / noise inside
    regime: str
    labels: tuple[str, ...]
    frequency_hz: float | None = None

    def as_dict(self) -> dict:
        return {"bag": self.bag, "signal": self.signal, "t_start": self.t_start,
                "t_end": self.t_end, "regime": self.regime, "peak_z": self.peak_z,
                "rms_z": self.rms_z, "labels": list(self.labels),
                "frequency_hz": self.frequency_hz}


def moving_mean(x: np.ndarray, w: int) -> np.ndarray:
    """Centred moving average of x over w samples (shorter at the ends)."""
    w = max(1, int(w))
    c = np.concatenate([[0.0], np.cumsum(x)])
    n = x.size
    lo = np.clip(np.arange(n) - w // 2, 0, n)
    hi = np.clip(lo + w, 0, n)
    lo = np.clip(hi - w, 0, n)
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def significant_intervals(z: np.ndarray, rate: float, window_s: float = 0.3,
                          level: float = 0.999, min_gap_s: float = 0.2,
                          threshold: float | None = None, relative: float = 0.0
                          ) -> list[tuple[int, int]]:
    """Sample intervals [i0, i1) where the local mean square of z is significantly above 1.

    Parameters
    ----------
    z : ndarray
        Residual divided by the noise level.
    rate : float
        Sample rate, Hz.
    window_s : float
        Width of the local window, s.
    level : float
        Confidence of the chi^2 test of each window.
    min_gap_s : float
        Intervals closer than this are merged.
    threshold : float, optional
        Mean-square threshold instead of the chi^2 quantile.
    relative : float
        Also require the local mean square to reach this fraction of its maximum (so that a
        residual significant everywhere is located where it is largest).
    """
    w = max(3, int(round(window_s * rate)))
    ms = moving_mean(z * z, w)
    thr = threshold if threshold is not None else stats.chi2.ppf(level, w) / w
    if relative > 0 and ms.size:
        thr = max(thr, relative * float(np.max(ms[1:] if ms.size > 1 else ms)))
    hot = ms > thr
    hot[0] = False
    out: list[tuple[int, int]] = []
    idx = np.nonzero(hot)[0]
    if idx.size == 0:
        return out
    start = prev = idx[0]
    gap = int(round(min_gap_s * rate))
    for i in idx[1:]:
        if i - prev > gap + 1:
            out.append((start, prev + 1))
            start = i
        prev = i
    out.append((start, prev + 1))
    # widen by half a window on each side: the moving mean smears by that much
    half = w // 2
    return [(max(1, a - half // 2), min(z.size, b + half // 2)) for a, b in out]


def dominant_frequency(x: np.ndarray, rate: float, min_cycles: float = 2.0) -> tuple[float | None, float]:
    """(frequency Hz of the strongest spectral peak, share of power within +-20 % of it).

    None when the segment is too short to hold min_cycles of that frequency.
    """
    x = np.asarray(x, float) - np.mean(x)
    n = x.size
    if n < 8 or not np.any(x):
        return None, 0.0
    nfft = max(256, 1 << int(math.ceil(math.log2(n))) + 1)
    X = np.abs(np.fft.rfft(x * np.hanning(n), nfft)) ** 2
    f = np.fft.rfftfreq(nfft, 1.0 / rate)
    X[0] = 0.0
    k = int(np.argmax(X))
    fk = float(f[k])
    if fk <= 0 or fk * n / rate < min_cycles:
        return None, 0.0
    band = (f > 0.8 * fk) & (f < 1.2 * fk)
    share = float(X[band].sum() / max(X.sum(), 1e-300))
    return fk, share


def spectral_peaks(residuals: Sequence[np.ndarray], rate: float, n_peaks: int = 3) -> list[float]:
    """Frequencies (rad/s) of the strongest peaks of the averaged residual spectrum."""
    specs = []
    nper = 128
    for r in residuals:
        r = np.asarray(r, float)
        if r.size < 32:
            continue
        f, P = sps.welch(r - r.mean(), fs=rate, nperseg=min(nper, r.size))
        specs.append(P / max(np.median(P), 1e-300))
    if not specs:
        return []
    m = min(s.size for s in specs)
    P = np.mean([s[:m] for s in specs], axis=0)
    f = f[:m]
    pk, props = sps.find_peaks(P, prominence=0.0)
    if pk.size == 0:
        return []
    order = pk[np.argsort(-P[pk])]
    return [float(2 * math.pi * f[i]) for i in order[:n_peaks] if f[i] > 0]


# -- regimes --------------------------------------------------------------------------------

@dataclass
class RegimeFeatures:
    """Per-sample descriptors of the operating state of one recording."""

    at_rest: np.ndarray
    fast: np.ndarray
    reversal: np.ndarray
    after_move: np.ndarray
    during_move: np.ndarray
    high_torque: np.ndarray
    start_of_move: np.ndarray
    speed_scale: float


def regime_features(rec: Recording, sigma_rate: float | None = None) -> RegimeFeatures:
    """Classify every sample of a recording into operating regimes (from the measured data)."""
    n = len(rec)
    w = np.asarray(rec.theta_dot, float)
    rate = rec.rate
    # a smoothed rate: the measured one is noisy
    ws = moving_mean(w, 5)
    wmax = float(np.max(np.abs(ws))) if n else 0.0
    noise_w = sigma_rate if sigma_rate is not None else 1.4826 * float(
        np.median(np.abs(np.diff(w) - np.median(np.diff(w))))) / math.sqrt(2)
    rest_thr = max(3.0 * noise_w, 0.02 * wmax, 1e-4)
    at_rest = np.abs(ws) < rest_thr
    fast = np.abs(ws) > 0.5 * wmax if wmax > 0 else np.zeros(n, bool)
    sgn = np.sign(np.where(np.abs(ws) > rest_thr, ws, 0.0))
    reversal = np.zeros(n, bool)
    last, last_i = 0.0, -1
    for i in range(n):  # a sign change of the motion with at most 0.5 s of rest in between
        if sgn[i] != 0:
            if last != 0 and sgn[i] != last and i - last_i < 0.5 * rate:
                a, b = max(0, last_i - int(0.1 * rate)), min(n, i + int(0.1 * rate))
                reversal[a:b] = True
            last, last_i = sgn[i], i
    # the move ends when the command has stopped changing AND the hub has (nearly) stopped: a
    # step command never moves, yet its response lasts seconds
    dc = np.abs(np.diff(rec.theta_c, prepend=rec.theta_c[0]))
    moving_cmd = dc > 1e-9
    last_change = int(np.nonzero(moving_cmd)[0][-1]) if moving_cmd.any() else 0
    busy = np.abs(ws) > 0.1 * wmax if wmax > 0 else np.zeros(n, bool)
    last_busy = int(np.nonzero(busy)[0][-1]) if busy.any() else 0
    t = np.arange(n)
    after = t > max(last_change, last_busy) + int(0.1 * rate)
    during = ~after
    tau = np.asarray(rec.tau, float)
    tmax = float(np.max(np.abs(tau))) if n else 0.0
    high = np.abs(tau) > 0.7 * tmax if tmax > 0 else np.zeros(n, bool)
    start = np.zeros(n, bool)
    moving = ~at_rest
    for i in range(1, n):
        if moving[i] and not moving[i - 1]:
            start[max(0, i - int(0.05 * rate)): i + int(0.2 * rate)] = True
    return RegimeFeatures(at_rest, fast, reversal, after, during, high, start, wmax)


_LABEL_TEXT = {
    "reversal": "at velocity reversals",
    "at_rest": "at rest",
    "fast": "during fast motion",
    "start": "as the hub starts to move",
    "high_torque": "at high torque",
    "after": "after the move",
    "during": "during the move",
}


def describe_interval(feat: RegimeFeatures, a: int, b: int, residual: np.ndarray,
                      rate: float) -> tuple[str, tuple[str, ...], float | None]:
    """(regime text, labels, oscillation frequency Hz or None) of samples [a, b)."""
    sl = slice(a, b)
    share = {
        "reversal": float(np.mean(feat.reversal[sl])),
        "at_rest": float(np.mean(feat.at_rest[sl])),
        "fast": float(np.mean(feat.fast[sl])),
        "start": float(np.mean(feat.start_of_move[sl])),
        "high_torque": float(np.mean(feat.high_torque[sl])),
        "after": float(np.mean(feat.after_move[sl])),
    }
    labels = [k for k in ("reversal", "start", "fast", "high_torque", "at_rest")
              if share[k] >= (0.2 if k in ("reversal", "start") else 0.5)]
    phase = "after" if share["after"] >= 0.5 else "during"
    labels.insert(0, phase)
    freq, pshare = dominant_frequency(residual[sl], rate)
    text = ", ".join(_LABEL_TEXT[k] for k in labels)
    if freq is not None and pshare > 0.5:
        text += f", oscillating at {freq:.1f} Hz ({2 * math.pi * freq:.0f} rad/s)"
    else:
        freq = None
    return text, tuple(labels), freq


def locate(recordings: Sequence[Recording], residuals: Sequence[dict], sigma: dict,
           signals: Sequence[str], *, window_s: float = 0.3, level: float = 0.999,
           threshold: float | None = None, relative: float = 0.1) -> list[Window]:
    """Significant windows of every recording and signal, with their regimes."""
    out = []
    for rec, res in zip(recordings, residuals):
        feat = regime_features(rec)
        for s in signals:
            z = res[s] / sigma[s]
            for a, b in significant_intervals(z, rec.rate, window_s, level, threshold=threshold,
                                              relative=relative):
                text, labels, freq = describe_interval(feat, a, b, res[s], rec.rate)
                seg = z[a:b]
                out.append(Window(rec.name, s, float(a / rec.rate), float((b - 1) / rec.rate),
                                  float(np.max(np.abs(seg))), float(np.sqrt(np.mean(seg ** 2))),
                                  text, labels, freq))
    return out


def shared_regime(windows: Sequence[Window]) -> str:
    """The regime most windows share, in words ('' when there are none)."""
    if not windows:
        return ""
    weights: dict[str, float] = {}
    total = 0.0
    for w in windows:
        d = max(w.t_end - w.t_start, 0.02)
        total += d
        for lab in w.labels:
            weights[lab] = weights.get(lab, 0.0) + d
    common = [k for k in ("reversal", "start", "fast", "high_torque", "at_rest", "after", "during")
              if weights.get(k, 0.0) >= 0.4 * total]
    if "after" in common and "during" in common:
        common.remove("during")
    freqs = [w.frequency_hz for w in windows if w.frequency_hz]
    text = " and ".join(_LABEL_TEXT[k] for k in common) if common else "in varying regimes"
    if freqs and len(freqs) >= 0.5 * len(windows):
        text += f", oscillating at about {float(np.median(freqs)):.1f} Hz"
    return text


# -- residual statistics ----------------------------------------------------------------------

def whiteness(rec: Recording, residual: np.ndarray, signal: str, mask: np.ndarray | None = None,
              max_lag: int = 20) -> dict:
    """Ljung-Box whiteness of a residual: {'q', 'p', 'white', 'lag1'} (identification's test)."""
    if _residual_analysis is not None:
        try:
            ra = _residual_analysis(rec, residual, None, max_lag=max_lag, signal=signal, mask=mask)
            return {"ljung_box_q": ra.ljung_box_q, "ljung_box_p": ra.ljung_box_p,
                    "white": bool(ra.white), "lag1": float(ra.autocorrelation[1]),
                    "independent_of_input": bool(ra.independent)}
        except Exception:  # noqa: BLE001 - a degenerate residual (e.g. all zero): report as white
            pass
    e = np.asarray(residual, float)[mask] if mask is not None else np.asarray(residual, float)
    e = e - e.mean()
    n = e.size
    c0 = float(e @ e)
    if c0 == 0 or n < 4 * max_lag:
        return {"ljung_box_q": 0.0, "ljung_box_p": 1.0, "white": True, "lag1": 0.0,
                "independent_of_input": True}
    rho = np.array([float(e[k:] @ e[:-k]) / c0 for k in range(1, max_lag + 1)])
    q = float(n * (n + 2) * np.sum(rho ** 2 / (n - np.arange(1, max_lag + 1))))
    p = float(stats.chi2.sf(q, max_lag))
    return {"ljung_box_q": q, "ljung_box_p": p, "white": p >= 0.01, "lag1": float(rho[0]),
            "independent_of_input": True}


def regressors(rec: Recording, delay_ticks: int = 1) -> dict[str, np.ndarray]:
    """Physically meaningful regressors along the measured trajectory."""
    w = moving_mean(np.asarray(rec.theta_dot, float), 3)
    th = np.asarray(rec.theta, float)
    tau = np.asarray(rec.tau, float)
    dtau = np.diff(tau, prepend=tau[0]) * rec.rate
    return {
        "sign(theta_dot)": np.sign(w) * (np.abs(w) > 0.02 * max(np.max(np.abs(w)), 1e-12)),
        "theta_dot": w,
        "theta_dot^2": w * np.abs(w),
        "theta": th - th.mean(),
        "sin(theta)": np.sin(th),
        "tau": tau,
        "d tau/dt (delay)": dtau,
        "time": np.arange(th.size) / rec.rate,
    }


def regressor_correlations(recordings: Sequence[Recording], residuals: Sequence[dict],
                           masks: Sequence[np.ndarray], signal: str = "theta") -> dict[str, float]:
    """Pooled correlation of the residual with each regressor (sign included)."""
    acc: dict[str, list] = {}
    for rec, res, m in zip(recordings, residuals, masks):
        r = res[signal][m]
        for name, x in regressors(rec).items():
            acc.setdefault(name, []).append((r, x[m]))
    out = {}
    for name, pairs in acc.items():
        r = np.concatenate([p[0] for p in pairs])
        x = np.concatenate([p[1] for p in pairs])
        r0, x0 = r - r.mean(), x - x.mean()
        den = math.sqrt(float(r0 @ r0) * float(x0 @ x0))
        out[name] = float(r0 @ x0) / den if den > 0 else 0.0
    return out


#: cycles per revolution the cogging order screen tries (1 .. COGGING_MAX_ORDER)
COGGING_MAX_ORDER = 72
#: likelihood-ratio confidence level of the order set handed on (chi^2 with 2 degrees of freedom)
COGGING_ORDER_CONFIDENCE = 0.95


def cogging_orders(residual: tuple[np.ndarray, np.ndarray],
                   pair_effect: Callable[[int], tuple[np.ndarray, np.ndarray] | None],
                   rest_groups: tuple[Sequence[np.ndarray], Sequence[np.ndarray]],
                   probe_amplitude: float, max_order: int = COGGING_MAX_ORDER, top: int = 6,
                   alpha: float = 1e-3, level: float = COGGING_ORDER_CONFIDENCE
                   ) -> list[tuple[int, float, float]]:
    """Screen position-periodic motor torques: which cycles_per_rev the data resolve.

    For each order n the first-order effect of the torque pair -a sin(n theta_m) and
    -a cos(n theta_m) (a = probe_amplitude, N m) on the stacked training residual (hub and
    tip, in noise units, base parameters projected out) is regressed out: chi^2_n is what the
    pair removes. The hub's rest runs carry no order information: a cogging torque far below
    the breakaway level cannot move a hub that friction holds, and where the hub stopped is
    decided by the sensor noise in the loop as much as by the torque (a few rest runs at 0,
    pi/4 and pi/2 are matched by some order among many, whatever the truth). So each rest
    run's mean is removed from the residual and from both effects alike (one free offset per
    run): the order is read from the hub while it moves and from the tip.

    A cogging torque is the same in every sample: the amplitude and phase fitted on the
    training samples must also explain the held-out ones. An order whose training fit makes
    the held-out residual (rest offsets removed alike) worse is structure of the training
    samples alone and is not handed on.

    Parameters
    ----------
    residual : (r_train, r_held)
        Stacked normalised training residual of the current model (base parameters projected
        out) and its held-out counterpart.
    pair_effect : callable(n) -> ((N, 2) array, (N_held, 2) array) or None
        The residual change of the phase-0 and phase-pi/2 probes of order n on the training
        and held-out samples (exact simulation of the model with the probe, same stacking);
        None: not simulable.
    rest_groups : (train groups, held groups)
        Index arrays into r_train and r_held: the hub samples of each rest run.
    probe_amplitude : float
        a, N m.

    Returns
    -------
    list of (n, amplitude N m, phase rad)
        Empty unless the best order is significant (F(2, N - 2) test at alpha, Bonferroni
        over the orders tried). Otherwise the likelihood-ratio confidence set of the order at
        ``level``: every order whose chi^2 is within the chi^2_2 quantile (5.99 at 95 %) of
        the best one's (the orders these recordings cannot tell apart) and whose training fit
        improves the held-out residual, best first, at most ``top``. The torque is
        -A sin(n theta_m + phase).
    """
    def without_rest(x, groups):
        x = np.array(x, float, copy=True)
        for g in groups:
            if len(g) >= 2:
                x[g] -= x[g].mean(axis=0)
        return x

    r = without_rest(residual[0], rest_groups[0])
    rh = without_rest(residual[1], rest_groups[1])
    n_tot = r.size
    if n_tot < 50:
        return []
    rss0, rssh0 = float(r @ r), float(rh @ rh)
    scored = []
    for n in range(1, max_order + 1):
        pair = pair_effect(n)
        if pair is None:
            continue
        D, Dh = without_rest(pair[0], rest_groups[0]), without_rest(pair[1], rest_groups[1])
        if not (np.all(np.isfinite(D)) and np.all(np.isfinite(Dh))) or np.linalg.norm(D) == 0:
            continue
        coef, *_ = np.linalg.lstsq(D, r, rcond=None)
        e, eh = r - D @ coef, rh - Dh @ coef
        A = probe_amplitude * float(math.hypot(*coef))
        # -A sin(n th + ph) = A cos(ph) (-sin n th) + A sin(ph) (-cos n th)
        ph = float(math.atan2(coef[1], coef[0]))
        scored.append((rss0 - float(e @ e), float(e @ e), rssh0 - float(eh @ eh), n, A, ph))
    if not scored:
        return []
    scored.sort(key=lambda x: -x[0])
    gain, rss = scored[0][:2]
    scale = max(rss / (n_tot - 2), 1e-300)
    if float(stats.f.sf((gain / 2) / scale, 2, n_tot - 2)) >= alpha / len(scored):
        return []
    # the residual is in noise units; the set's width uses the fitted noise variance
    width = float(stats.chi2.ppf(level, 2)) * scale
    return [(n, A, ph) for g, _, held, n, A, ph in scored
            if g >= gain - width and (held > 0.0 or rh.size == 0)][:top]


#: damping ratios the resonator screening tries (a light mode's basin in frequency is narrow)
RESONATOR_DAMPING = (0.002, 0.005, 0.01, 0.02, 0.05)


def _resonator(w: float, zeta: float, rate: float):
    """ZOH discretisation (b, a) of 1 / (s^2 + 2 zeta w s + w^2), 0 <= zeta < 1.

    Closed form of (1 - 1/z) Z{G(s) / s} (what scipy.signal.cont2discrete(method="zoh")
    gives, 100x faster): with e = exp(-zeta w T), wd = w sqrt(1 - zeta^2), C = cos wd T,
    S = sin wd T: a = [1, -2 e C, e^2], b = [0, 1 - e (C + zeta w S / wd),
    e^2 - e (C - zeta w S / wd)] / w^2.
    """
    T = 1.0 / rate
    wd = w * math.sqrt(1.0 - zeta * zeta)
    e = math.exp(-zeta * w * T)
    C, S = math.cos(wd * T), math.sin(wd * T)
    k = zeta * w / wd * S
    return (np.array([0.0, 1.0 - e * (C + k), e * e - e * (C - k)]) / (w * w),
            np.array([1.0, -2.0 * e * C, e * e]))


def zero_phase_filter(sos: np.ndarray):
    """``x -> scipy.signal.sosfiltfilt(sos, x, axis=-1)`` for 1-D x (or each row of a 2-D x),
    bitwise the same, with the filter's
    steady-state initial conditions (``sosfilt_zi``) computed once instead of at every call (the
    second-mode screening filters thousands of regressors with one filter).

    The same steps as sosfiltfilt's default: odd extension by 3 x (number of taps) samples at each
    end, forward pass from the steady state of the first sample, backward pass from that of the
    last output, extension cut off.
    """
    sos = np.asarray(sos, float)
    zi = sps.sosfilt_zi(sos)
    ntaps = 2 * sos.shape[0] + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    edge = 3 * ntaps

    def run(x: np.ndarray) -> np.ndarray:
        if x.ndim not in (1, 2) or x.shape[-1] <= edge:
            raise ValueError(f"zero_phase_filter: expected series longer than {edge} "
                             f"samples, got shape {x.shape}")
        ext = np.concatenate((2 * x[..., :1] - x[..., edge:0:-1], x,
                              2 * x[..., -1:] - x[..., -2:-(edge + 2):-1]), axis=-1)
        z = zi if x.ndim == 1 else zi[:, None, :]
        y, _ = sps.sosfilt(sos, ext, zi=z * ext[..., :1], axis=-1)
        y, _ = sps.sosfilt(sos, y[..., ::-1], zi=z * y[..., -1:], axis=-1)
        return y[..., ::-1][..., edge:-edge]
    return run


def mode_resonances(recordings: Sequence[Recording], outputs: Sequence[dict],
                    residuals: Sequence[dict], masks: Sequence[np.ndarray], sigma: dict,
                    signals: Sequence[str], model, lo: float, top: int = 2,
                    family_alpha: float = 1e-3, scored: list | None = None
                    ) -> list[tuple[float, float, float]]:
    """Screen a second flexible mode: at which frequency does a resonator explain the tip residual?

    A mode q2 excited by the hub obeys q2'' + 2 zeta w q2' + w^2 q2 = -(c Mtq / Mqq) theta''
    to first order in its coupling c, and adds g phi(L) q2 to the tip (g: its tip gain, of
    either sign). The hub acceleration (to first order tau / J, piecewise constant, so the ZOH
    resonator is exact for it) is passed through that resonator and the tip residual regressed
    on the response: first on a coarse grid of w (96 points from lo to 0.95 Nyquist) for every
    damping of RESONATOR_DAMPING, then on fine grids (0.5 %, then 0.1 % steps, up to the
    Nyquist rate) around the best few coarse points. Returns (w rad/s, regression coefficient
    c g, damping ratio) of the significant ones (F-test at 99.9 %, Bonferroni over the coarse
    grid and the dampings), best first, at least 5 % apart; [] without a tip
    signal. ``scored`` (a list), when given, receives (p-value, w, c g, damping, alpha) of
    every refined frequency, significant or not (how far below the threshold a mode is).
    """
    if "tip" not in signals:
        return []
    rate = recordings[0].rate
    hi = 0.95 * math.pi * rate
    top_w = 0.995 * math.pi * rate   # the fine grid may go up to the Nyquist rate
    if not lo > 0 or lo >= hi:
        return []
    # residual and regressors go through the same zero-phase high-pass (4th order Butterworth
    # at 0.6 lo): the first mode's own misfit (its shape, large deflections), which is far
    # stronger than a second mode and sits at low frequency, would otherwise decide the fit;
    # in the pass band white noise stays white, and the F test counts the pass band's share
    # of the samples as its degrees of freedom
    w_cut = 0.6 * lo
    sos = sps.butter(4, w_cut / (math.pi * rate), btype="highpass", output="sos")

    zero_phase = zero_phase_filter(sos)

    def hp(x):
        x = np.asarray(x, float)
        return zero_phase(x) if x.size > 30 else x - x.mean()
    r_all = np.concatenate([hp(res["tip"])[m] for res, m in zip(residuals, masks)]) / sigma["tip"]
    n_tot = r_all.size
    if n_tot < 50:
        return []
    dof = max(int(n_tot * (1.0 - w_cut / (math.pi * rate))) - 1, 10)
    rss0 = float(r_all @ r_all)
    acc = [np.asarray(rec.tau, float) / model.J for rec in recordings]
    gain = model.integrals.phi_L * model.Mtq / model.Mqq

    def scores(points):
        # every (w, zeta) of the grid at once: one high-pass call per recording for all of
        # them (the same arithmetic per row as one call per point)
        if not points:
            return []
        coef = [_resonator(w, zeta, rate) for w, zeta in points]
        parts = []
        for th_dd, m in zip(acc, masks):
            X = np.array([sps.lfilter(-gain * b, a, th_dd) for b, a in coef])
            parts.append((zero_phase(X) if X.shape[1] > 30
                          else X - X.mean(axis=1, keepdims=True))[:, m])
        out = []
        for i, (w, zeta) in enumerate(points):
            x = np.concatenate([part[i] for part in parts]) / sigma["tip"]
            xx = float(x @ x)
            if not xx > 0:
                continue
            c = float(x @ r_all) / xx
            rss = rss0 - c * c * xx
            F = (rss0 - rss) / max(rss / dof, 1e-300)
            out.append((float(stats.f.sf(F, 1, dof)), float(w), c, zeta, rss))
        return out

    coarse = scores([(float(w), z) for w in lo * (hi / lo) ** np.linspace(0.0, 1.0, 96)
                     for z in RESONATOR_DAMPING])
    if not coarse:
        return []
    # a light mode's resonator matches only near its frequency: refine the best few coarse
    # points (at least 5 % apart), then test; the Bonferroni count covers the refinement
    alpha = family_alpha / len(coarse)
    coarse.sort(key=lambda s: s[4])
    seeds: list[tuple] = []
    for s in coarse:
        if len(seeds) >= top + 2:
            break
        if all(abs(math.log(s[1] / p[1])) >= 0.05 for p in seeds):
            seeds.append(s)
    picked: list[tuple] = []
    for best in seeds:
        # 0.5 % steps over +-5 %, then 0.1 % steps over +-0.5 %, up to the Nyquist rate
        for span, n in ((0.05, 21), (0.005, 11)):
            fine = scores([(float(w), z) for w in best[1] * np.exp(np.linspace(-span, span, n))
                           for z in RESONATOR_DAMPING if w < top_w])
            best = min(fine + [best], key=lambda f: f[4])
        if scored is not None:
            scored.append((best[0], best[1], best[2], best[3], alpha))
        if best[0] < alpha and all(abs(math.log(best[1] / p[1])) >= 0.05 for p in picked):
            picked.append(best)
    picked.sort(key=lambda f: f[4])
    picked = picked[:top]
    return [(w, c, z) for _, w, c, z, _ in picked]

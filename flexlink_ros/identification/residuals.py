"""Residual analysis in the manner of MATLAB's ``resid``: is what the model left over just noise?

Two questions, each with a 99 % (by default) confidence band:

* whiteness: the normalised autocorrelation of the residual at lags 1..M against the band
  +-z/sqrt(N), summarised by the Ljung-Box portmanteau statistic
  Q = N (N + 2) sum_k rho_k^2 / (N - k), chi^2 with M degrees of freedom for white residuals;
* independence from the input: the normalised cross-correlation
  rho_eu(k) = corr(e(t + k), u(t)), k = -M..M (k > 0: the input leads the residual), against
  Bartlett's band z sqrt(sum_m rho_ee(m) rho_uu(m) / N), which allows for the autocorrelation
  of both signals (for a white residual it is +-z/sqrt(N)).

A residual that is white and uncorrelated with past inputs says the model explains the
deterministic part of the data; structure in either plot points at missing dynamics.
The input is the command theta_c (the external excitation of the closed loop); when theta_c is
constant over the recording (a step that starts at t = 0) the motor torque tau is used instead.
With the torque as input the test lags start at 1: the servo computes tau from the measured
angle, so tau(t) and e(t) are related through the feedback itself.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..errors import IdentificationError
from ..recording import Recording


@dataclass
class ResidualAnalysis:
    """Whiteness and input-independence of one residual signal."""

    bag: str
    signal: str
    input_name: str                 # 'theta_c' or 'tau'
    n: int                          # samples
    confidence: float               # e.g. 0.99
    lags: np.ndarray                # 0..M
    autocorrelation: np.ndarray     # rho_ee(k), rho_ee(0) = 1
    autocorr_band: float            # +-z / sqrt(N)
    cross_lags: np.ndarray          # -M..M
    cross_correlation: np.ndarray   # rho_eu(k)
    cross_band: float               # Bartlett band
    ljung_box_q: float
    ljung_box_p: float
    autocorr_outside: int           # lags 1..M outside the band
    cross_outside: int              # test lags outside the band
    cross_test_from: int            # first lag of the cross-correlation test (0 or 1)
    white: bool
    independent: bool

    @property
    def passed(self) -> bool:
        """True when the residual is white and independent of the input."""
        return self.white and self.independent

    def as_dict(self) -> dict:
        return {"bag": self.bag, "signal": self.signal, "input": self.input_name, "n": self.n,
                "confidence": self.confidence, "lags": self.lags,
                "autocorrelation": self.autocorrelation, "autocorr_band": self.autocorr_band,
                "cross_lags": self.cross_lags, "cross_correlation": self.cross_correlation,
                "cross_band": self.cross_band, "ljung_box_q": self.ljung_box_q,
                "ljung_box_p": self.ljung_box_p, "autocorr_outside": self.autocorr_outside,
                "cross_outside": self.cross_outside, "cross_test_from": self.cross_test_from,
                "white": self.white, "independent": self.independent, "passed": self.passed}


def _xcorr(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """Biased sample cross-covariance c_ab(k) = 1/N sum_t a(t + k) b(t), k = -max_lag..max_lag."""
    n = a.size
    out = np.empty(2 * max_lag + 1)
    for i, k in enumerate(range(-max_lag, max_lag + 1)):
        if k >= 0:
            out[i] = a[k:] @ b[:n - k] / n
        else:
            out[i] = a[:n + k] @ b[-k:] / n
    return out


def residual_analysis(recording: Recording | None, residual: np.ndarray, input=None, *,
                      max_lag: int = 25, confidence: float = 0.99, signal: str = "theta",
                      mask: np.ndarray | None = None) -> ResidualAnalysis:
    """Autocorrelation of ``residual`` and its cross-correlation with the input, with bands.

    Parameters
    ----------
    recording : Recording or None
        Source of the input signal and of the name; may be None when ``input`` is an array.
    residual : ndarray, shape (n,)
        Measured minus simulated signal on the recording's grid (or already windowed when
        ``mask`` is None and the lengths differ).
    input : None, 'theta_c', 'tau' or ndarray
        The input to correlate with. None: theta_c, or tau when theta_c is constant.
    max_lag : int
        Largest lag M, samples.
    confidence : float
        Confidence level of the bands and of the pass/fail decisions.
    signal : str
        Name of the residual's signal (for reports).
    mask : ndarray of bool, optional
        Samples of the recording the residual covers (the fit window).

    Returns
    -------
    ResidualAnalysis
    """
    e = np.asarray(residual, float)
    name = recording.name if recording is not None else "residual"
    input_name = "input"
    if isinstance(input, str) or input is None:
        if recording is None:
            raise IdentificationError("residual_analysis needs a recording to take the input from")
        if input is None:
            u_full = recording.theta_c
            input_name = "theta_c"
            u_win = u_full[mask] if mask is not None else u_full
            if np.ptp(u_win) == 0.0:
                u_full, input_name = recording.tau, "tau"
        elif input in ("theta_c", "tau"):
            u_full, input_name = getattr(recording, input), input
        else:
            raise IdentificationError(f"unknown input {input!r}; use 'theta_c' or 'tau'")
        u = np.asarray(u_full, float)
    else:
        u = np.asarray(input, float)
    if mask is not None:
        if e.size == mask.size:
            e = e[mask]
        if u.size == mask.size:
            u = u[mask]
    if u.size != e.size:
        raise IdentificationError(f"{name}: input has {u.size} samples, residual {e.size}")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(u))):
        raise IdentificationError(f"{name}: residual or input has non-finite samples")
    n = e.size
    max_lag = int(min(max_lag, n // 4))
    if max_lag < 2:
        raise IdentificationError(f"{name}: {n} samples are too few for a residual analysis")
    z = float(stats.norm.ppf(0.5 + confidence / 2.0))
    e0 = e - e.mean()
    u0 = u - u.mean()
    c_ee = _xcorr(e0, e0, max_lag)[max_lag:]
    ree = c_ee / c_ee[0] if c_ee[0] > 0 else np.zeros_like(c_ee)
    band_a = z / np.sqrt(n)
    k = np.arange(1, max_lag + 1)
    q = float(n * (n + 2) * np.sum(ree[1:] ** 2 / (n - k)))
    p = float(stats.chi2.sf(q, max_lag))
    outside_a = int(np.sum(np.abs(ree[1:]) > band_a))
    lags = np.arange(-max_lag, max_lag + 1)
    var_u = float(u0 @ u0) / n
    test_from = 1 if input_name == "tau" else 0
    if var_u > 0 and c_ee[0] > 0:
        reu = _xcorr(e0, u0, max_lag) / np.sqrt(c_ee[0] * var_u)
        # Bartlett: var(rho_eu(k)) ~ 1/N sum_m rho_ee(m) rho_uu(m), over a few times M lags
        m_b = min(n - 1, 4 * max_lag)
        ree_b = _xcorr(e0, e0, m_b) / c_ee[0]
        ruu_b = _xcorr(u0, u0, m_b) / var_u
        band_c = z * np.sqrt(max(float(np.sum(ree_b * ruu_b)), 1.0) / n)
        test = lags >= test_from
        outside_c = int(np.sum(np.abs(reu[test]) > band_c))
    else:
        reu = np.full(lags.size, np.nan)
        band_c = float("nan")
        outside_c = 0
    alpha = 1.0 - confidence
    return ResidualAnalysis(bag=name, signal=signal, input_name=input_name, n=n,
                            confidence=confidence, lags=np.arange(max_lag + 1),
                            autocorrelation=ree, autocorr_band=band_a, cross_lags=lags,
                            cross_correlation=reu, cross_band=float(band_c), ljung_box_q=q,
                            ljung_box_p=p, autocorr_outside=outside_a, cross_outside=outside_c,
                            cross_test_from=test_from, white=p >= alpha,
                            independent=outside_c == 0)

"""Fit statistics shared by every model: fit quality, covariance, identifiability, AIC/BIC.

Definitions (documented once, used everywhere):

* RMSE of a signal: sqrt(mean((y - y_hat)^2)) over the fitted samples, in the signal's unit.
* NRMSE (%): ``100 * ||y - y_hat|| / ||y - mean(y)||``, the complement of MATLAB's ``compare``
  fit figure (fit % = 100 - NRMSE). 0 is a perfect match; 100 is no better than the mean.
* Covariance of the estimate: ``s^2 (J^T J)^-1`` with J the Jacobian of the weighted residuals
  at the optimum and ``s^2 = sum(r^2) / (N - p)`` the residual variance (Gauss-Newton /
  asymptotic least-squares covariance). It assumes white residuals; the residual analysis says
  whether that holds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: A parameter whose standard error exceeds this fraction of its value is reported as not
#: identifiable from the data (its 2-sigma interval spans zero).
REL_STDERR_LIMIT = 0.5
#: |correlation| above this marks a pair whose estimates trade off against each other.
CORRELATION_LIMIT = 0.95
#: Members of such a pair count as not identifiable when their relative standard error also
#: exceeds this (a tightly determined pair is fine, as long as the model is right).
CORRELATED_REL_LIMIT = 0.05
#: Condition number of the column-normalised Jacobian above which it is called near-singular.
CONDITION_LIMIT = 1.0e3


@dataclass(frozen=True)
class FitQuality:
    """How well one signal of one recording is reproduced."""

    bag: str       # recording name (the bag path for bags)
    signal: str    # 'theta', 'tip', ...
    rmse: float    # in the signal's unit (rad, m)
    nrmse: float   # %, 100 ||y - y_hat|| / ||y - mean(y)||
    n: int = 0     # samples compared

    def as_dict(self) -> dict:
        return {"bag": self.bag, "signal": self.signal, "rmse": self.rmse, "nrmse": self.nrmse,
                "n": self.n}


def rmse(y: np.ndarray, y_hat: np.ndarray) -> float:
    """Root mean square of y - y_hat."""
    e = np.asarray(y, float) - np.asarray(y_hat, float)
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def nrmse(y: np.ndarray, y_hat: np.ndarray) -> float:
    """NRMSE in %: 100 ||y - y_hat|| / ||y - mean(y)|| (nan when y is constant)."""
    y = np.asarray(y, float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        return float("nan")
    return 100.0 * float(np.linalg.norm(y - np.asarray(y_hat, float))) / den


@dataclass
class Covariance:
    """Asymptotic covariance of a least-squares estimate in the optimiser's coordinates."""

    cov: np.ndarray             # (p, p), s^2 (J^T J)^-1 in optimiser coordinates
    s2: float                   # residual variance of the weighted residuals
    condition_number: float     # of the column-normalised Jacobian
    singular_values: np.ndarray  # of the column-normalised Jacobian, descending
    weakest_direction: np.ndarray  # right singular vector of the smallest singular value
    column_norms: np.ndarray    # ||J[:, j]||: zero means the parameter has no effect


def covariance(J: np.ndarray, residuals: np.ndarray, dof: int | None = None) -> Covariance:
    """Covariance ``s^2 (J^T J)^-1`` from the Jacobian of the (weighted) residuals.

    Parameters
    ----------
    J : ndarray, shape (N, p)
        d residual / d parameter at the optimum.
    residuals : ndarray, shape (N,)
        Weighted residuals at the optimum.
    dof : int, optional
        Degrees of freedom, default N - p.

    Returns
    -------
    Covariance
        Computed through the SVD of the column-normalised Jacobian, so parameters in very
        different units do not spoil the conditioning; a column of zeros (a parameter without
        effect) gives an infinite variance for that parameter instead of a crash.
    """
    J = np.asarray(J, float)
    r = np.asarray(residuals, float)
    N, p = J.shape
    dof = N - p if dof is None else dof
    s2 = float(r @ r) / max(dof, 1)
    norms = np.linalg.norm(J, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    Jn = J / safe
    U, sv, Vt = np.linalg.svd(Jn, full_matrices=False)
    tiny = sv.max() * 1e-12 if sv.size and sv.max() > 0 else 1.0
    inv_sv2 = np.where(sv > tiny, 1.0 / np.maximum(sv, tiny) ** 2, np.inf)
    with np.errstate(invalid="ignore"):
        cov_n = (Vt.T * inv_sv2) @ Vt
        # a direction with zero singular value makes every parameter it touches unbounded
        bad = ~np.isfinite(inv_sv2)
        if bad.any():
            cov_n = (Vt.T[:, ~bad] * inv_sv2[~bad]) @ Vt[~bad]
            touched = np.any(np.abs(Vt[bad]) > 1e-6, axis=0)
            cov_n[touched, :] = np.inf
            cov_n[:, touched] = np.inf
    cov = s2 * cov_n / np.outer(safe, safe)
    zero = norms == 0
    cov[zero, :] = np.inf
    cov[:, zero] = np.inf
    cond = float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else float("inf")
    return Covariance(cov=cov, s2=s2, condition_number=cond, singular_values=sv,
                      weakest_direction=Vt[-1] if sv.size else np.zeros(0), column_norms=norms)


def correlation_matrix(cov: np.ndarray) -> np.ndarray:
    """Correlation from a covariance; rows of unbounded parameters are nan (off-diagonal)."""
    sd = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr = np.where(np.isfinite(corr), corr, np.nan)
    np.fill_diagonal(corr, 1.0)
    return np.clip(corr, -1.0, 1.0)


def identifiability(names: list[str], values: np.ndarray, stderr: np.ndarray, corr: np.ndarray,
                    cov: Covariance, *, scale: np.ndarray | None = None,
                    rel_limit: float = REL_STDERR_LIMIT, corr_limit: float = CORRELATION_LIMIT,
                    cond_limit: float = CONDITION_LIMIT) -> tuple[dict[str, bool], list[str]]:
    """Which parameters the data determine, and warnings in words for those they do not.

    A parameter is flagged when its Jacobian column is zero (no effect on the fitted signals),
    its relative standard error exceeds ``rel_limit`` (relative to ``max(|value|, scale)``, so a
    value near zero is judged against its typical size), it belongs to the weakest direction
    of a near-singular Jacobian, or it belongs to a pair with ``|r| > corr_limit`` and its
    relative standard error exceeds CORRELATED_REL_LIMIT. Every correlated pair is warned
    about: its members absorb each other's model errors.

    Returns
    -------
    identifiable : dict name -> bool
    warnings : list of str
    """
    values = np.asarray(values, float)
    stderr = np.asarray(stderr, float)
    scale = np.zeros_like(values) if scale is None else np.asarray(scale, float)
    ok = {n: True for n in names}
    warnings: list[str] = []
    for j, name in enumerate(names):
        if cov.column_norms[j] == 0.0:
            ok[name] = False
            warnings.append(f"{name}: has no effect on the fitted signals (zero sensitivity); "
                            "not identifiable from these data")
            continue
        ref = max(abs(values[j]), scale[j])
        rel = stderr[j] / ref if ref > 0 else float("inf")
        if not np.isfinite(rel) or rel > rel_limit:
            ok[name] = False
            rel_txt = f"{100 * rel:.0f} %" if np.isfinite(rel) else "unbounded"
            warnings.append(f"{name}: relative standard error {rel_txt} (> {100 * rel_limit:.0f} %); "
                            "not identifiable from these data, the value is meaningless")
    p = len(names)
    refs = np.maximum(np.abs(values), scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel_all = np.where(refs > 0, stderr / refs, np.inf)
    for i in range(p):
        for j in range(i + 1, p):
            r = corr[i, j]
            if np.isfinite(r) and abs(r) > corr_limit:
                loose = [names[k] for k in (i, j) if not rel_all[k] <= CORRELATED_REL_LIMIT]
                for n in loose:
                    ok[n] = False
                if loose:
                    tail = ("the data determine only a combination of them; "
                            f"{' and '.join(loose)} not identifiable separately")
                else:
                    tail = ("both are still well determined, but a model error in one "
                            "shifts the other")
                warnings.append(f"{names[i]} and {names[j]} are correlated (r = {r:+.3f}, "
                                f"|r| > {corr_limit}): {tail}")
    if cov.condition_number > cond_limit:
        v = cov.weakest_direction
        order = np.argsort(-np.abs(v))
        parts = [f"{v[k]:+.2f} {names[k]}" for k in order if abs(v[k]) > 0.2]
        for k in order:
            if abs(v[k]) > 0.2:
                ok[names[k]] = False
        cond = cov.condition_number
        cond_txt = f"{cond:.2g}" if math.isfinite(cond) else "infinite"
        warnings.append(f"Jacobian is near-singular (condition number {cond_txt} > {cond_limit:g}); "
                        f"weakest direction (scaled): {' '.join(parts)}")
    return ok, warnings


def gaussian_log_likelihood(rss_by_signal: dict[str, float], n_by_signal: dict[str, int]) -> float:
    """Concentrated Gaussian log-likelihood with one noise variance per signal.

    ``log L = -1/2 sum_s N_s (log(2 pi RSS_s / N_s) + 1)``: the maximum over the per-signal noise
    variances sigma_s^2 = RSS_s / N_s, so signals in different units combine correctly.
    """
    total = 0.0
    for s, rss in rss_by_signal.items():
        n = n_by_signal[s]
        if n == 0:
            continue
        var = max(rss / n, 1e-300)
        total += -0.5 * n * (math.log(2.0 * math.pi * var) + 1.0)
    return total


def aic(log_likelihood: float, k: int) -> float:
    """Akaike information criterion 2k - 2 log L."""
    return 2.0 * k - 2.0 * log_likelihood


def bic(log_likelihood: float, k: int, n: int) -> float:
    """Bayesian information criterion k ln N - 2 log L."""
    return k * math.log(max(n, 1)) - 2.0 * log_likelihood


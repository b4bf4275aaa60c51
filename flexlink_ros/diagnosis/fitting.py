"""Output-error refits for the diagnosis: few parameters, masked samples, a bounded budget.

The diagnosis refits the same recordings many times (the nominal model, then every candidate
effect, then combinations), each time on the training samples only, warm-started, with a fixed
number of Jacobians. That is a narrower job than the general grey-box fit of
flexlink_ros.identification, so it has its own small Levenberg-Marquardt loop here; it uses the
identification package's statistics (RMSE, NRMSE, covariance) so that the figures mean the same
in both reports.

Residuals are measured minus simulated, divided by the signal's noise level, so theta (rad) and
tip (m) combine; the simulation plays the recorded command through the closed loop from the
recorded initial hub angle, with sensor noise off (the prediction is the noise-free output).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..errors import ParameterError, SimulationError
from ..params import Params
from ..recording import Recording
from ..simulation import simulate

try:
    from ..identification.statistics import covariance as _covariance
    from ..identification.statistics import nrmse, rmse
except ImportError:  # pragma: no cover
    _covariance = None

    def rmse(y, y_hat):
        e = np.asarray(y, float) - np.asarray(y_hat, float)
        return float(np.sqrt(np.mean(e * e)))

    def nrmse(y, y_hat):
        y = np.asarray(y, float)
        den = float(np.linalg.norm(y - y.mean()))
        return float("nan") if den == 0 else 100.0 * float(np.linalg.norm(y - y_hat)) / den


@dataclass(frozen=True)
class FreeParam:
    """A parameter the fit may change: dotted name, typical size and bounds (SI units)."""

    name: str
    scale: float
    lower: float
    upper: float
    integer: bool = False

    def clip(self, value: float) -> float:
        return min(max(value, self.lower), self.upper)


Apply = Callable[[Params, dict], Params]


def default_apply(params: Params, values: dict) -> Params:
    """params with the dotted fields in ``values`` replaced (integers rounded)."""
    upd = {}
    for k, v in values.items():
        upd[k] = int(round(v)) if k in ("sensor.encoder_counts", "effects.cogging.cycles_per_rev") else float(v)
    return params.replace(upd)


def quiet(params: Params) -> Params:
    """The parameters without sensor noise (the model's prediction is the noise-free output)."""
    s = params.sensor
    if s.noise_theta == 0 and s.noise_theta_dot == 0 and s.noise_tip == 0:
        return params
    return params.replace({"sensor.noise_theta": 0.0, "sensor.noise_theta_dot": 0.0,
                           "sensor.noise_tip": 0.0})


class Budget:
    """Counts simulations and wall time; reports progress through a callback."""

    def __init__(self, progress: Callable[[str], None] | None = None):
        self.sims = 0
        self.start = time.perf_counter()
        self.progress = progress

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def say(self, msg: str) -> None:
        if self.progress is not None:
            self.progress(f"[{self.elapsed:6.1f} s] {msg}")


def initial_angle(rec: Recording, sigma_theta: float) -> float:
    """Best guess of the hub angle at the first tick: the mean of the readings before it moves.

    The first reading alone carries the full sensor noise, and a simulation started from it is
    off by that much for as long as friction holds the hub; the samples before the hub starts
    to move (within 4 sigma of the first) average it out.
    """
    th = np.asarray(rec.theta, float)
    k = 1
    band = 4.0 * max(sigma_theta, 1e-12)
    while k < min(th.size, 25) and abs(th[k] - th[0]) < band:
        k += 1
    return float(np.mean(th[:k]))


def simulate_outputs(params: Params, rec: Recording, signals: Sequence[str],
                     theta0: float | None = None) -> dict[str, np.ndarray]:
    """The model's noise-free prediction of ``signals`` for one recording (its grid, its command).

    theta is the true hub angle of the simulation (a quantising encoder changes the loop, but
    the prediction of a quantised reading is the angle itself); tip likewise. ``theta0`` is the
    initial hub angle (default: the first reading).
    """
    n = len(rec)
    th0 = float(rec.theta[0]) if theta0 is None else float(theta0)
    res = simulate(quiet(params), rec.theta_c, (n - 1) / rec.rate, theta0=th0)
    out = {}
    for sig in signals:
        a = getattr(res, sig)
        out[sig] = a[:n] if a.size >= n else np.concatenate([a, np.full(n - a.size, a[-1])])
    return out


@dataclass
class FitResult:
    """A refit on the training samples (and the model's outputs on every sample)."""

    params: Params
    names: list[str]
    values: np.ndarray
    x: np.ndarray                 # optimiser coordinates (value / scale)
    outputs: list[dict]           # per recording: signal -> simulated array (all samples)
    residuals: list[dict]         # per recording: signal -> measured - simulated (all samples)
    cost: float                   # 1/2 sum of squared normalised training residuals
    iterations: int
    sims: int
    jacobian: np.ndarray | None = None   # d(normalised training residual)/dx at the optimum
    stderr: np.ndarray | None = None
    correlation: np.ndarray | None = None
    failed: bool = False
    message: str = ""
    theta0: list[float] = field(default_factory=list)   # fitted initial hub angles, rad
    extra: dict = field(default_factory=dict)

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])


class Problem:
    """The recordings, their masks and noise levels: what every refit of a diagnosis shares."""

    def __init__(self, recordings: Sequence[Recording], signals: Sequence[str],
                 sigma: dict[str, float], train: Sequence[np.ndarray], held: Sequence[np.ndarray],
                 budget: Budget | None = None):
        self.recordings = list(recordings)
        self.signals = tuple(signals)
        self.sigma = dict(sigma)
        self.train = list(train)
        self.held = list(held)
        self.budget = budget or Budget()
        self.series = [(i, s) for i in range(len(self.recordings)) for s in self.signals]
        # initial hub angles: nuisance parameters, refitted with every model
        self.theta0 = [initial_angle(r, self.sigma.get("theta", 0.0)) for r in self.recordings]
        # per recording, the hub's rest runs whose offsets are free (data.rest_groups); None:
        # the hub residual as it is
        self.rest: list[list[np.ndarray]] | None = None
        # per series (recording, signal), the FIR that whitens the residual the fitted model's
        # own noise in the loop leaves (null.whitening_filters); None: the residual is white
        self.whiten: dict[tuple, np.ndarray] | None = None

    # -- outputs and residuals ------------------------------------------------------------
    def outputs(self, params: Params, theta0: Sequence[float] | None = None) -> list[dict]:
        th0 = self.theta0 if theta0 is None else theta0
        outs = []
        for rec, t0 in zip(self.recordings, th0):
            outs.append(simulate_outputs(params, rec, self.signals, t0))
            self.budget.sims += 1
        return outs

    def residuals(self, outputs: list[dict]) -> list[dict]:
        return [self.without_rest_offsets(i, {s: getattr(rec, s) - out[s] for s in self.signals})
                for i, (rec, out) in enumerate(zip(self.recordings, outputs))]

    def without_rest_offsets(self, i: int, residual: dict) -> dict:
        """Recording i's residual with the hub's rest offsets removed (when self.rest is set)."""
        if self.rest is None or "theta" not in residual or not self.rest[i]:
            return residual
        from .data import without_rest_offsets
        return {**residual, "theta": without_rest_offsets(residual["theta"], self.rest[i])}

    def stacked(self, residuals: list[dict], which: str = "train") -> np.ndarray:
        """Normalised residuals of the masked samples, one vector (series after series)."""
        masks = self.train if which == "train" else self.held if which == "held" else None
        parts = []
        for i, s in self.series:
            r = self.normalised(i, s, residuals[i][s])
            m = masks[i] if masks is not None else _all_but_first(r.size)
            parts.append(r[m])
        return np.concatenate(parts) if parts else np.zeros(0)

    def normalised(self, i: int, s: str, r: np.ndarray) -> np.ndarray:
        """A whole residual series in noise units, whitened when self.whiten has its filter."""
        z = np.asarray(r, float) / self.sigma[s]
        if self.whiten is not None and (i, s) in self.whiten:
            z = np.convolve(z, self.whiten[(i, s)])[:z.size]
        return z

    def rss(self, residuals: list[dict], which: str = "train") -> dict[tuple, tuple[float, int]]:
        """(RSS of the normalised residual, number of samples) per series (recording, signal)."""
        masks = self.train if which == "train" else self.held if which == "held" else None
        out = {}
        for i, s in self.series:
            r = self.normalised(i, s, residuals[i][s])
            m = masks[i] if masks is not None else _all_but_first(r.size)
            z = r[m]
            out[(i, s)] = (float(z @ z), int(m.sum()))
        return out

    def n_train(self) -> int:
        return int(sum(m.sum() for m in self.train)) * len(self.signals)

    def log_likelihood(self, residuals: list[dict], which: str = "train") -> float:
        """Concentrated Gaussian log-likelihood, one noise variance per series."""
        total = 0.0
        for (rss, n) in self.rss(residuals, which).values():
            if n:
                total += -0.5 * n * (math.log(2 * math.pi * max(rss / n, 1e-300)) + 1.0)
        return total

    def bic(self, residuals: list[dict], k: int) -> float:
        """BIC = k ln N - 2 log L on the training samples."""
        return k * math.log(max(self.n_train(), 1)) - 2.0 * self.log_likelihood(residuals)

    # -- fitting --------------------------------------------------------------------------
    def fit(self, params: Params, free: Sequence[FreeParam], *, apply: Apply = default_apply,
            x0: dict | None = None, max_iter: int = 8, jac_step: float = 3e-3,
            final_jacobian: bool = False, label: str = "", fit_theta0: bool = True,
            theta0: Sequence[float] | None = None,
            known_columns: dict[str, np.ndarray] | None = None) -> FitResult:
        """Levenberg-Marquardt on the normalised training residuals over ``free``.

        Parameters
        ----------
        params : Params
            Starting model; the free fields are overwritten from ``x0`` (or taken from it).
        free : sequence of FreeParam
            The parameters to fit (scaled by their ``scale``, clipped to their bounds).
        apply : callable (params, {name: value}) -> Params
            How values enter the model (default: dotted-field replacement).
        x0 : dict, optional
            Start values by name (default: the values in ``params``).
        max_iter : int
            Jacobians at most; each costs len(free) simulations of every recording.
        jac_step : float
            Forward-difference step, relative to the scale (large enough to step over
            the tiny discontinuities that friction events make in the output).
        final_jacobian : bool
            Also compute the Jacobian at the optimum (for standard errors and screening).
        fit_theta0 : bool
            Also fit every recording's initial hub angle (a nuisance parameter each; its
            Jacobian column costs one simulation of that recording only).
        theta0 : sequence of float, optional
            Start values of the initial angles (default: the problem's current ones).
        known_columns : dict name -> ndarray, optional
            Jacobian columns (optimiser coordinates) already known from a previous fit, e.g.
            the base parameters when a candidate effect is added: they are not recomputed but
            corrected by Broyden updates after each step, so an iteration costs simulations
            for the new parameters only.

        Returns
        -------
        FitResult
        """
        free = list(free)
        k_model = len(free)
        th_start = list(self.theta0 if theta0 is None else theta0)
        if fit_theta0:
            sd = max(self.sigma.get("theta", 1e-6), 1e-6)
            free = free + [FreeParam(f"theta0[{i}]", sd, t - 50 * sd, t + 50 * sd)
                           for i, t in enumerate(th_start)]
        names = [f.name for f in free]
        scale = np.array([f.scale for f in free], float)
        lo = np.array([f.lower for f in free], float) / scale
        hi = np.array([f.upper for f in free], float) / scale
        start = {}
        for i, t in enumerate(th_start):
            start[f"theta0[{i}]"] = t
        for f in free[:k_model]:
            if x0 is not None and f.name in x0:
                start[f.name] = float(x0[f.name])
            else:
                try:
                    start[f.name] = float(params.get(f.name))
                except ParameterError:
                    start[f.name] = f.clip(f.scale)
        x = np.clip(np.array([start[n] for n in names]) / scale, lo, hi)
        sims0 = self.budget.sims
        cache: dict[tuple, tuple] = {}
        rec_cache: dict[tuple, dict] = {}  # (model key, recording, theta0) -> outputs

        def split(xv):
            th0 = list(th_start)
            if fit_theta0:
                th0 = [float(v * s) for v, s in zip(xv[k_model:], scale[k_model:])]
            return th0

        def model(xv):
            vals = {n: float(v * s) for n, v, s in zip(names[:k_model], xv[:k_model],
                                                       scale[:k_model])}
            return apply(params, vals)

        def evaluate(xv):
            key = tuple(np.round(xv, 15))
            if key in cache:
                return cache[key]
            try:
                p = model(xv)
                mkey = key[:k_model]
                th0 = split(xv)
                outs = []
                for i, (rec, t0) in enumerate(zip(self.recordings, th0)):
                    rk = (mkey, i, round(t0, 15))
                    if rk not in rec_cache:
                        if len(rec_cache) > 256:
                            rec_cache.clear()
                        rec_cache[rk] = simulate_outputs(p, rec, self.signals, t0)
                        self.budget.sims += 1
                    outs.append(rec_cache[rk])
                res = self.residuals(outs)
                r = self.stacked(res)
                ok = bool(np.all(np.isfinite(r)))
            except (SimulationError, ParameterError, FloatingPointError, ZeroDivisionError,
                    OverflowError):
                p, outs, res, r, ok = None, None, None, None, False
            if len(cache) > 64:
                cache.clear()
            cache[key] = (p, outs, res, r, ok)
            return cache[key]

        p, outs, res, r, ok = evaluate(x)
        if not ok:
            return FitResult(params, names[:k_model], (x * scale)[:k_model], x[:k_model], [], [],
                             math.inf, 0, self.budget.sims - sims0, failed=True,
                             message=f"{label}: the model cannot be simulated at the start values")
        cost = 0.5 * float(r @ r)
        lam = 1e-2
        it = 0
        J = None
        known = np.array([known_columns is not None and n in known_columns for n in names])
        Jk = None
        if known.any():
            Jk = np.column_stack([known_columns[n] if k else np.zeros(r.size)
                                  for n, k in zip(names, known)])

        def jacobian(xv, rv):
            if Jk is None:
                return self._jacobian(evaluate, xv, rv, lo, hi, jac_step)
            Jn = Jk.copy()
            fresh = self._jacobian(evaluate, xv, rv, lo, hi, jac_step, only=~known)
            Jn[:, ~known] = fresh[:, ~known]
            return Jn

        if free:
            for it in range(1, max_iter + 1):
                J = jacobian(x, r)
                g = J.T @ r
                A = J.T @ J
                d = np.diag(A).copy()
                d[d <= 0] = 1.0
                improved = False
                for _ in range(6):
                    try:
                        step = -np.linalg.solve(A + lam * np.diag(d), g)
                    except np.linalg.LinAlgError:
                        lam *= 10.0
                        continue
                    xn = np.clip(x + step, lo, hi)
                    pn, on, rn_, rn, okn = evaluate(xn)
                    if okn and 0.5 * float(rn @ rn) < cost:
                        rel = (cost - 0.5 * float(rn @ rn)) / max(cost, 1e-300)
                        if Jk is not None:  # Broyden update of the reused columns
                            dx = xn - x
                            dd = float(dx @ dx)
                            if dd > 0:
                                Jk[:, known] += np.outer(rn - r - J @ dx, dx[known]) / dd
                        x, p, outs, res, r = xn, pn, on, rn_, rn
                        cost = 0.5 * float(r @ r)
                        lam = max(lam / 3.0, 1e-7)
                        improved = True
                        break
                    lam *= 4.0
                if not improved or rel < 1e-5:
                    J = None if improved else J  # J still belongs to x when nothing moved
                    break
                J = None
            if final_jacobian and J is None:
                J = jacobian(x, r)
        stderr = corr = None
        if J is not None and J.size and _covariance is not None:
            cov = _covariance(J, r)
            sd = np.sqrt(np.clip(np.diag(cov.cov), 0, None)) * scale
            # residuals of a closed loop with friction are not white (the sensor noise moves
            # the real hub through the servo): take the autocorrelation-robust error if larger
            hac = self._hac_stderr(J, r) * scale
            sd = np.where(np.isfinite(hac) & (hac > sd), hac, sd)
            stderr = np.where(np.isfinite(sd), sd, np.inf)[:k_model]
            with np.errstate(invalid="ignore", divide="ignore"):
                c = cov.cov / np.outer(np.sqrt(np.diag(cov.cov)), np.sqrt(np.diag(cov.cov)))
            corr = np.where(np.isfinite(c), c, np.nan)[:k_model, :k_model]
        return FitResult(p, names[:k_model], (x * scale)[:k_model], x[:k_model], outs, res, cost,
                         it, self.budget.sims - sims0, jacobian=J, stderr=stderr,
                         correlation=corr, theta0=split(x))

    def _hac_stderr(self, J: np.ndarray, r: np.ndarray, lags: int = 25) -> np.ndarray:
        """Newey-West (Bartlett) standard errors of the least-squares estimate, per series.

        cov = B M B with B = (J^T J)^-1 and M = sum over series and lags |l| <= L of
        (1 - |l| / (L + 1)) sum_t g_t g_(t-l)^T, g_t = J_t r_t: the sandwich estimate that stays
        valid when the residual is autocorrelated (in optimiser coordinates).
        """
        p = J.shape[1]
        norms = np.linalg.norm(J, axis=0)
        safe = np.where(norms > 0, norms, 1.0)
        Jn = J / safe
        try:
            B = np.linalg.pinv(Jn.T @ Jn, rcond=1e-12)
        except np.linalg.LinAlgError:
            return np.full(p, np.nan)
        M = np.zeros((p, p))
        k = 0
        for i, s in self.series:
            n = int(self.train[i].sum())
            G = Jn[k:k + n] * r[k:k + n, None]
            k += n
            M += G.T @ G
            for lag in range(1, min(lags, n - 1) + 1):
                w = 1.0 - lag / (lags + 1.0)
                C = G[lag:].T @ G[:-lag]
                M += w * (C + C.T)
        cov = B @ M @ B
        dof = max(r.size - p, 1)
        cov *= r.size / dof
        with np.errstate(invalid="ignore"):
            return np.sqrt(np.clip(np.diag(cov), 0, None)) / safe

    @staticmethod
    def _jacobian(evaluate, x, r, lo, hi, h_rel, only=None):
        J = np.zeros((r.size, x.size))
        for j in range(x.size):
            if only is not None and not only[j]:
                continue
            h = h_rel * max(abs(x[j]), 1.0)
            xj = x.copy()
            if x[j] + h <= hi[j]:
                xj[j] = x[j] + h
            else:
                xj[j] = x[j] - h
                h = -h
            _, _, _, rj, ok = evaluate(xj)
            J[:, j] = (rj - r) / h if ok else 0.0
        return J

    def evaluate(self, params: Params, label: str = "",
                 theta0: Sequence[float] | None = None) -> FitResult:
        """A model's outputs and residuals without fitting anything."""
        sims0 = self.budget.sims
        th0 = list(self.theta0 if theta0 is None else theta0)
        outs = self.outputs(params, th0)
        res = self.residuals(outs)
        r = self.stacked(res)
        return FitResult(params, [], np.zeros(0), np.zeros(0), outs, res, 0.5 * float(r @ r), 0,
                         self.budget.sims - sims0, theta0=th0)


def jacobian_columns(fit: FitResult, free: Sequence[FreeParam], n_recordings: int) -> dict:
    """The columns of a fit's Jacobian by parameter name (model parameters, then theta0[i])."""
    if fit.jacobian is None:
        return {}
    names = [f.name for f in free] + [f"theta0[{i}]" for i in range(n_recordings)]
    if fit.jacobian.shape[1] != len(names):
        return {}
    return {n: fit.jacobian[:, j].copy() for j, n in enumerate(names)}


def _all_but_first(n: int) -> np.ndarray:
    m = np.ones(n, bool)
    m[0] = False
    return m


def fit_quality(recordings: Sequence[Recording], outputs: list[dict], signals: Sequence[str],
                masks: Sequence[np.ndarray] | None = None) -> list[dict]:
    """[{bag, signal, rmse, nrmse (%), n}] per recording and signal (identification's definitions)."""
    rows = []
    for i, (rec, out) in enumerate(zip(recordings, outputs)):
        m = masks[i] if masks is not None else _all_but_first(len(rec))
        for s in signals:
            y, yh = getattr(rec, s)[m], out[s][m]
            rows.append({"bag": rec.name, "signal": s, "rmse": rmse(y, yh),
                         "nrmse": nrmse(y, yh), "n": int(m.sum())})
    return rows


__all__ = ["Budget", "FitResult", "FreeParam", "Problem", "default_apply", "fit_quality",
           "initial_angle", "jacobian_columns", "quiet", "simulate_outputs"]

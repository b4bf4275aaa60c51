"""Output-error refits for the diagnosis: few parameters, masked samples, a bounded budget.

The diagnosis refits the same recordings many times (the nominal model, then every candidate
effect, then combinations), each time on the training samples only, warm-started, with a fixed
number of Jacobians. :class:`Problem` holds what those refits share (recordings, signals,
noise levels, training and held-out masks, the initial hub angles) and runs each refit through
the output-error layer that identification uses too (flexlink_ros.identification.output_error):
its budgeted Levenberg-Marquardt method, with the base parameters' Jacobian columns reused by
Broyden updates when a candidate effect is added, and the autocorrelation-robust standard
errors. The figures (RMSE, NRMSE, covariance) are identification's, so they mean the same in
both reports.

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

from ..errors import ParameterError
from ..identification.output_error import (Apply, FreeParameter, OutputErrorProblem,
                                           play_outputs, quiet, solve)
from ..identification.statistics import nrmse, rmse
from ..params import Params
from ..recording import Recording

#: The free-parameter type of the finder's refits (the shared one: name, scale, lower, upper).
FreeParam = FreeParameter


def default_apply(params: Params, values: dict) -> Params:
    """params with the dotted fields in ``values`` replaced (integers rounded)."""
    upd = {}
    for k, v in values.items():
        upd[k] = int(round(v)) if k in ("sensor.encoder_counts", "effects.cogging.cycles_per_rev") else float(v)
    return params.replace(upd)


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
    return play_outputs(params, rec, theta0, signals)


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

        The budgeted method of the output-error layer (``solve(method='lm')``) with the
        autocorrelation-robust standard errors.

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
        R = len(self.recordings)
        th_start = list(self.theta0 if theta0 is None else theta0)
        starts = []
        for f in free:
            if x0 is not None and f.name in x0:
                v = float(x0[f.name])
            else:
                try:
                    v = float(params.get(f.name))
                except ParameterError:
                    v = f.clip(f.scale)
            starts.append(f.with_start(v))
        if fit_theta0:
            # coordinate theta0 / sigma_theta (no offset): the finder's refits were tuned on it
            sd = max(self.sigma.get("theta", 1e-6), 1e-6)
            starts += [FreeParameter(f"theta0[{i}]", sd, t - 50 * sd, t + 50 * sd, start=t,
                                     unit="rad", recording=i) for i, t in enumerate(th_start)]
        names = [f.name for f in starts]
        # the objective is this problem's own training residual (stacked), whatever it filters
        problem = OutputErrorProblem(params, self.recordings, starts, signals=[self.signals] * R,
                                     masks=self.train, sigma=self.sigma, theta0=th_start,
                                     apply=apply, sim_mode="loop",
                                     residual_of=lambda sims, _sigma: self.stacked(
                                         self.residuals([{s: o[s] for s in self.signals}
                                                         for o in sims])))
        res = solve(problem, method="lm", jac_step=jac_step, max_iter=max_iter,
                    known_columns=known_columns, final_jacobian=final_jacobian, robust=True)
        self.budget.sims += res.n_simulations
        if res.status == "start_failed":
            return FitResult(params, names[:k_model], res.values[:k_model], res.u[:k_model], [], [],
                             math.inf, 0, res.n_simulations, failed=True,
                             message=f"{label}: {res.message}")
        outs = [{s: sim[s] for s in self.signals} for sim in problem.simulate(res.u)]
        stderr = corr = None
        if res.uncertainty is not None:
            sd = res.uncertainty.stderr
            stderr = np.where(np.isfinite(sd), sd, np.inf)[:k_model]
            corr = res.uncertainty.correlation[:k_model, :k_model]
        return FitResult(problem.model(res.u), names[:k_model], res.values[:k_model],
                         res.u[:k_model], outs, self.residuals(outs), res.cost, res.iterations,
                         res.n_simulations, jacobian=res.jacobian, stderr=stderr,
                         correlation=corr, theta0=[float(t) for t in problem.split(res.u)[1]])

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

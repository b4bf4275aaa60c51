"""The output-error problem: recordings replayed through the model, weighted residuals, Jacobian.

Each recording's command theta_c is played through the closed loop (the sampled PD servo and
the plant) from an initial hub angle, with sensor noise off: the model's prediction is its
noise-free output. The residual of recording i and signal s is measured minus simulated on the
recording's fitted samples (mask_i), divided by the signal's noise level sigma_s, so that hub
angle (rad) and tip deflection (m) add up in proportion to their noise::

    r = [ (y_is - y_hat_is(u))[mask_i] / sigma_s  for i in recordings for s in signals_i ]

The Jacobian d r / d u is taken by finite differences of the full simulation (the stick-slip
friction makes the output non-smooth, so analytic sensitivities would miss the effect of a
stick event moving), every perturbed simulation of one Jacobian in one call of the batch
simulator (flexlink_ros.simulation.batch) when the model allows it. A parameter of the model
moves every recording; an initial hub angle moves its own recording only.
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from ... import effects as _effects
from ...errors import IdentificationError, ParameterError, SimulationError
from ...params import Params
from ...recording import Recording
from ...simulation import SimResult, simulate
from ...simulation.batch import BATCH_EFFECTS, VECTOR_FIELDS, simulate_batch
from .parameters import FreeParameter, coordinates

#: (params, {dotted name: value}) -> Params: how free values enter the model.
Apply = Callable[[Params, dict], Params]

#: (outputs of every recording, sigma) -> weighted residual vector in the layout of
#: :class:`OutputErrorProblem` (recording after recording, signal after signal, fitted samples).
ResidualOf = Callable[[list, Mapping[str, float]], np.ndarray]

#: Below this many simulations per call a Python loop over simulate() is faster than the batch.
BATCH_MIN_ROWS = 24
#: Simulations kept (by model values, recording and initial angle) so a point is never re-run.
CACHE_ROWS = 512
#: Models kept by their free values (Params.replace validates the whole file: not once per row).
MODELS_KEPT = 32
OUTPUTS = ("theta", "tip", "theta_dot")
_QUIET = {"sensor.noise_theta": 0.0, "sensor.noise_theta_dot": 0.0, "sensor.noise_tip": 0.0}
_FAILURES = (SimulationError, ParameterError, FloatingPointError, ZeroDivisionError, OverflowError)


def quiet(params: Params) -> Params:
    """The model's deterministic view: sensor noise off (encoder quantisation stays: it is in the loop)."""
    s = params.sensor
    if s.noise_theta == 0 and s.noise_theta_dot == 0 and s.noise_tip == 0:
        return params
    return params.replace(_QUIET)


def replace_values(params: Params, values: dict) -> Params:
    """The default :data:`Apply`: the dotted fields replaced."""
    return params.replace(values)


def play(params: Params, recording: Recording, theta0: float | None = None) -> SimResult:
    """The model's noise-free response to the recording's command, on the recording's tick grid.

    Parameters
    ----------
    params : Params
        The model; sensor noise is switched off.
    recording : Recording
        Supplies theta_c (one sample per servo tick) and the length.
    theta0 : float, optional
        Initial hub angle, rad (default: the first reading).
    """
    th0 = float(recording.theta[0]) if theta0 is None else float(theta0)
    return simulate(quiet(params), recording.theta_c, (len(recording) - 1) / recording.rate,
                    theta0=th0)


def play_outputs(params: Params, recording: Recording, theta0: float | None = None,
                 signals: Sequence[str] = OUTPUTS) -> dict[str, np.ndarray]:
    """:func:`play`'s ``signals`` (theta, tip, theta_dot), each with one sample per recorded one.

    theta is the simulation's true hub angle (a quantising encoder changes the loop, but the
    prediction of a quantised reading is the angle itself); tip likewise.
    """
    res = play(params, recording, theta0)
    n = len(recording)
    out = {}
    for s in signals:
        a = getattr(res, s)
        out[s] = a[:n] if a.size >= n else np.concatenate([a, np.full(n - a.size, a[-1])])
    return out


class Player:
    """Plays recordings for many (model values, recording, initial angle) rows.

    Rows run in one batched simulation (simulation.batch) when there are at least
    ``BATCH_MIN_ROWS`` of them and the model allows it, otherwise one simulate() each; every
    result is cached by its row. A row whose simulation fails (the model leaves its valid
    range) gives None.

    Parameters
    ----------
    params : Params
        The model; sensor noise is switched off.
    recordings : list of Recording
    names : list of str
        Dotted names of the free model values, in the order of a row's values.
    apply : Apply, optional
        How the values enter the model (default: field replacement). A custom one rules out the
        batch simulator, which takes the fields themselves.
    sim_mode : {'auto', 'batch', 'loop'}
    """

    def __init__(self, params: Params, recordings: Sequence[Recording], names: Sequence[str],
                 apply: Apply | None = None, sim_mode: str = "auto", *, batch_apply: bool = False):
        if sim_mode not in ("auto", "batch", "loop"):
            raise IdentificationError(f"sim_mode must be auto, batch or loop (got {sim_mode!r})")
        self.params = quiet(params)
        self.recordings = list(recordings)
        self.names = list(names)
        self.apply = apply or replace_values
        self.n_simulations = 0
        self._cache: dict[tuple, dict | None] = {}
        self._models: dict[bytes, Params] = {}
        p = self.params
        # the batch simulator starts at theta = 0: a recording starting elsewhere is played shifted,
        # which is exact only while nothing in the model depends on the absolute angle
        self.batch_ok = (sim_mode != "loop" and (apply is None or batch_apply)
                         and all(n in VECTOR_FIELDS for n in self.names)
                         and all(e in BATCH_EFFECTS for e in p.effects)
                         and not any(_effects.EFFECTS[e].absolute_angle for e in p.effects)
                         and p.sensor.encoder_counts == 0)
        if sim_mode == "batch" and not self.batch_ok:
            raise IdentificationError("sim_mode='batch' is not possible for these parameters "
                                      "(an effect or a free field the batch simulator does not "
                                      "vectorise, or a model that depends on the absolute angle)")
        self.min_rows = 1 if sim_mode == "batch" else BATCH_MIN_ROWS

    def model(self, values: Sequence[float]) -> Params:
        """The (quiet) model at these free values (made once for all recordings of a point)."""
        key = np.asarray(values, float).tobytes()
        p = self._models.get(key)
        if p is None:
            if len(self._models) >= MODELS_KEPT:
                self._models.clear()
            p = self._models[key] = self.apply(self.params, {n: float(x) for n, x in
                                                             zip(self.names, values)})
        return p

    def run(self, rows: Sequence[tuple[np.ndarray, int, float]]) -> list[dict | None]:
        """Simulated outputs (theta, tip, theta_dot on the recording's grid) of each row
        (values, recording index, initial angle); None where the simulation failed."""
        keys = [(np.asarray(v, float).tobytes(), int(i), float(th0)) for v, i, th0 in rows]
        found = {key: self._cache[key] for key in keys if key in self._cache}
        todo = {}
        for k, key in enumerate(keys):
            if key not in found and key not in todo:
                todo[key] = k
        if todo:
            todo_rows = [rows[k] for k in todo.values()]
            fresh = None
            if self.batch_ok and len(todo_rows) >= self.min_rows:
                fresh = self._run_batch(todo_rows)
            if fresh is None:
                fresh = [self._one(*row) for row in todo_rows]
            found.update(zip(todo, fresh))
            if len(self._cache) + len(todo) > CACHE_ROWS:
                self._cache.clear()
            self._cache.update(zip(todo, fresh))
        return [found[key] for key in keys]

    def _one(self, values, i: int, theta0: float) -> dict | None:
        self.n_simulations += 1
        try:
            out = play_outputs(self.model(values), self.recordings[i], theta0)
        except _FAILURES:
            return None
        return out if all(np.all(np.isfinite(a)) for a in out.values()) else None

    def _run_batch(self, rows) -> list[dict] | None:
        recs = [self.recordings[i] for _, i, _ in rows]
        n_max = max(len(r) for r in recs)
        # shorter commands are held at their last sample; the extra samples are dropped
        cmd = np.stack([np.concatenate([r.theta_c, np.full(n_max - len(r), r.theta_c[-1])]) - th0
                        for r, (_, _, th0) in zip(recs, rows)])
        V = np.array([v for v, _, _ in rows], float).reshape(len(rows), len(self.names))
        values = {n: V[:, j] for j, n in enumerate(self.names)}
        try:
            res = simulate_batch(self.params, cmd, (n_max - 1) / recs[0].rate, values=values)
        except (SimulationError, ParameterError):
            return None  # a member left the valid range: redo one by one to isolate it
        self.n_simulations += len(rows)
        out = []
        for k, (r, (_, _, th0)) in enumerate(zip(recs, rows)):
            n = len(r)
            out.append({"theta": res.theta[k, :n] + th0, "tip": res.tip[k, :n],
                        "theta_dot": res.theta_dot[k, :n]})
        return out


class OutputErrorProblem:
    """Recordings, fitted samples, noise levels and free parameters of one output-error fit.

    Parameters
    ----------
    params : Params
        The model; its fields named by the free model parameters are overwritten.
    recordings : sequence of Recording
    free : sequence of FreeParameter
        Model parameters (``recording`` None) and initial hub angles (``recording`` set), in
        the order of the optimiser's coordinates u; every one has a start.
    signals : sequence of sequence of str
        Per recording, the signals fitted ('theta', 'tip', 'theta_dot').
    masks : sequence of bool ndarray
        Per recording, the samples fitted.
    sigma : dict signal -> float, optional
        Noise level per signal (rad, m, rad/s); the default weights of :meth:`residual`.
    theta0 : sequence of float, optional
        Initial hub angle of each recording without a free one (default: the first reading).
    apply : Apply, optional
        How the model values enter the model (default: field replacement).
    sim_mode : {'auto', 'batch', 'loop'}
        See :class:`Player`.
    batch_apply : bool
        Allow the batch simulator although ``apply`` is custom (it then takes the fields as
        they are).
    residual_of : ResidualOf, optional
        The caller's own residual (e.g. the diagnosis' filtered one), in the same layout;
        default: (measured - simulated)[mask] / sigma. A recording that fails to simulate then
        makes the residual NaN and not ok (for the 'lm' method, which rejects such a step).
    """

    def __init__(self, params: Params, recordings: Sequence[Recording],
                 free: Sequence[FreeParameter], *, signals: Sequence[Sequence[str]],
                 masks: Sequence[np.ndarray], sigma: Mapping[str, float] | None = None,
                 theta0: Sequence[float] | None = None, apply: Apply | None = None,
                 sim_mode: str = "auto", batch_apply: bool = False,
                 residual_of: ResidualOf | None = None):
        self.params = params
        self.residual_of = residual_of
        self.recordings = list(recordings)
        self.free = list(free)
        self.signals = [tuple(s) for s in signals]
        self.masks = [np.asarray(m, bool) for m in masks]
        self.sigma = dict(sigma or {})
        R = len(self.recordings)
        self.model_index = [j for j, f in enumerate(self.free) if f.recording is None]
        self.angle_index = {f.recording: j for j, f in enumerate(self.free) if f.recording is not None}
        self.names = [self.free[j].name for j in self.model_index]
        self.theta0_fixed = np.array([float(r.theta[0]) for r in self.recordings] if theta0 is None
                                     else [float(t) for t in theta0])
        self.u0, self.lower, self.upper = coordinates(self.free)
        self.player = Player(params, self.recordings, self.names, apply, sim_mode,
                             batch_apply=batch_apply)
        self.apply = self.player.apply
        self.ys = [{s: np.asarray(getattr(r, s), float)[m] for s in sg}
                   for r, sg, m in zip(self.recordings, self.signals, self.masks)]
        sizes = [int(m.sum()) * len(sg) for m, sg in zip(self.masks, self.signals)]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.n_data = int(self.offsets[-1])
        #: rows of each (recording, signal) series in r, in order (for autocorrelation-robust errors)
        self.row_blocks = [int(m.sum()) for m, sg in zip(self.masks, self.signals) for _ in sg]
        all_signals = list(dict.fromkeys(s for sg in self.signals for s in sg))
        # the residual of a recording whose simulation failed: large, constant, finite
        self.penalty = {s: 10.0 * max(_span(np.concatenate([y[s] for y in self.ys if s in y])),
                                      1e-12) for s in all_signals}
        self.all_signals = all_signals
        self.nfev = 0
        self.njev = 0
        if len(self.signals) != R or len(self.masks) != R or len(self.theta0_fixed) != R:
            raise ValueError("signals, masks and theta0 need one entry per recording")

    # -- coordinates ----------------------------------------------------------------------
    def split(self, u) -> tuple[np.ndarray, np.ndarray]:
        """(model values in the order of :attr:`names`, initial angle of every recording)."""
        u = np.asarray(u, float)
        v = np.array([float(self.free[j].from_u(u[j])) for j in self.model_index])
        th0 = self.theta0_fixed.copy()
        for i, j in self.angle_index.items():
            th0[i] = float(self.free[j].from_u(u[j]))
        return v, th0

    def values(self, u) -> np.ndarray:
        """Every free parameter's value (model and initial angles), in the order of u."""
        return np.array([float(f.from_u(x)) for f, x in zip(self.free, np.asarray(u, float))])

    def model(self, u) -> Params:
        """The model (with its sensor settings as given) at u."""
        v, _ = self.split(u)
        return self.apply(self.params, {n: float(x) for n, x in zip(self.names, v)})

    # -- simulations and residuals --------------------------------------------------------
    def simulate(self, u) -> list[dict | None]:
        """Outputs of every recording at u (None where the simulation failed)."""
        v, th0 = self.split(u)
        return self.player.run([(v, i, th0[i]) for i in range(len(self.recordings))])

    def block(self, i: int, sim: dict | None, sigma: Mapping[str, float]) -> np.ndarray:
        """Weighted residuals of recording i (the penalty when its simulation failed)."""
        parts = []
        for s in self.signals[i]:
            y = self.ys[i][s]
            if sim is None:
                parts.append(np.full(y.size, self.penalty[s] / sigma[s]))
            else:
                parts.append((y - sim[s][self.masks[i]]) / sigma[s])
        return np.concatenate(parts) if parts else np.zeros(0)

    def residual(self, u, sigma: Mapping[str, float] | None = None) -> tuple[np.ndarray, bool]:
        """(weighted residual vector r at u, whether every recording simulated)."""
        self.nfev += 1
        sg = self.sigma if sigma is None else sigma
        sims = self.simulate(u)
        ok = all(s is not None for s in sims)
        if self.residual_of is not None:
            return (self.residual_of(sims, sg) if ok else np.full(self.n_data, np.nan)), ok
        r = np.concatenate([self.block(i, s, sg) for i, s in enumerate(sims)]) if sims else np.zeros(0)
        return r, ok

    def rms_by_signal(self, sims: list[dict]) -> dict[str, float]:
        """Unweighted residual RMS per signal over the fitted samples (floor 1e-12)."""
        out = {}
        for s in self.all_signals:
            e = np.concatenate([self.ys[i][s] - sims[i][s][self.masks[i]]
                                for i in range(len(self.recordings)) if s in self.signals[i]])
            out[s] = max(float(np.sqrt(np.mean(e * e))), 1e-12)
        return out

    # -- Jacobian -------------------------------------------------------------------------
    def jacobian(self, u, steps, *, central: bool, sigma: Mapping[str, float] | None = None,
                 columns: np.ndarray | None = None) -> np.ndarray:
        """d r / d u by finite differences of the full simulation, all rows in one batch.

        Parameters
        ----------
        u : ndarray
            Where.
        steps : ndarray
            Step of each coordinate (a step that fits on neither side of a narrow bound is
            halved to the bound interval).
        central : bool
            Central differences where both sides lie inside the bounds (else one-sided);
            forward differences (backward at the upper bound) otherwise.
        sigma : dict, optional
            Weights (default: the problem's).
        columns : bool ndarray, optional
            Only these columns are computed; the others are zero.

        Returns
        -------
        ndarray, shape (n_data, len(u))
            A column stays zero where no perturbed simulation succeeds.
        """
        self.njev += 1
        sg = self.sigma if sigma is None else sigma
        u = np.asarray(u, float)
        lb, ub = self.lower, self.upper
        h = np.array(steps, float).copy()
        R = len(self.recordings)
        rows, plan = [], []
        for j in range(u.size):
            if columns is not None and not columns[j]:
                plan.append(None)
                continue
            if not (u[j] + h[j] <= ub[j] or u[j] - h[j] >= lb[j]):
                h[j] = 0.5 * (ub[j] - lb[j])  # a very narrow bound: step inside it
            can_up = u[j] + h[j] <= ub[j]
            can_dn = u[j] - h[j] >= lb[j] and (central or not can_up)
            rec = self.free[j].recording
            recs_j = range(R) if rec is None else [rec]  # an initial angle moves one recording
            sides = {}
            for ok, sign in ((can_up, 1.0), (can_dn, -1.0)):
                if ok:
                    c = u.copy()
                    c[j] += sign * h[j]
                    v, th0 = self.split(c)
                    sides[sign] = {i: len(rows) + k for k, i in enumerate(recs_j)}
                    rows.extend((v, i, th0[i]) for i in recs_j)
            plan.append((recs_j, sides))
        sims = self.player.run(rows)
        base = None
        J = np.zeros((self.n_data, u.size))
        for j, item in enumerate(plan):
            if item is None:
                continue
            recs_j, sides = item
            plus, minus, div = {}, {}, {}   # per recording: the two outputs differenced, divisor
            for i in recs_j:
                up = sims[sides[1.0][i]] if 1.0 in sides else None
                dn = sims[sides[-1.0][i]] if -1.0 in sides else None
                if up is not None and dn is not None:
                    plus[i], minus[i], div[i] = up, dn, 2.0 * h[j]
                    continue
                if base is None:
                    base = self.simulate(u)
                if base[i] is None:
                    continue
                if up is not None:
                    plus[i], minus[i], div[i] = up, base[i], h[j]
                elif dn is not None:
                    plus[i], minus[i], div[i] = base[i], dn, h[j]
                # neither side simulates: the column stays zero
            if not plus:
                continue
            if self.residual_of is None:
                for i in plus:
                    sl = slice(self.offsets[i], self.offsets[i + 1])
                    J[sl, j] = (self.block(i, plus[i], sg) - self.block(i, minus[i], sg)) / div[i]
                continue
            if base is None:
                base = self.simulate(u)
            a = [plus.get(i, b) for i, b in enumerate(base)]
            b = [minus.get(i, b) for i, b in enumerate(base)]
            if any(x is None for x in a + b):
                continue
            d = self.residual_of(a, sg) - self.residual_of(b, sg)
            for i in plus:
                sl = slice(self.offsets[i], self.offsets[i + 1])
                J[sl, j] = d[sl] / div[i]
        return J

    def relative_steps(self, u, step: float) -> np.ndarray:
        """Steps ``step * max(|u|, 1)`` (a step relative to the coordinate's size)."""
        return step * np.maximum(np.abs(np.asarray(u, float)), 1.0)


def _span(y: np.ndarray) -> float:
    return float(np.ptp(y)) if y.size else 0.0


__all__ = ["Apply", "BATCH_MIN_ROWS", "OutputErrorProblem", "Player", "ResidualOf", "play",
           "play_outputs", "quiet", "replace_values"]

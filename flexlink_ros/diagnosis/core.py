"""The diagnosis procedure: which physics did the nominal model leave out?

:class:`Diagnosis` holds one diagnosis; its methods are the steps (docs/diagnosis.md "The
method"), each storing its stage:

    1. :meth:`~Diagnosis.refit_nominal`: the nominal model's free physical parameters refitted
       on the training samples (a mistuned parameter is a parameter change, not missing physics);
    2. :meth:`~Diagnosis.locate`: the significant residual windows and their regime;
    3. :meth:`~Diagnosis.decide_measurements`, then :meth:`~Diagnosis.select_round` /
       :meth:`~Diagnosis.select`: forward selection over the candidate library (screen every
       applicable candidate cheaply, calibrate the round's threshold on the null, refit the
       most promising ones, accept the best one that pays for itself on BIC, held-out
       likelihood and explained share; repeat on top of it);
    4. :meth:`~Diagnosis.final_model`: the selected model refitted on all samples;
    5. :meth:`~Diagnosis.verdict`: no_mismatch / missing_physics / unexplained against what the
       selected model itself leaves with noise in the loop; the :class:`DiagnosisReport`.

:func:`diagnose` is the one-call front (``Diagnosis(...).run()``); the options are the fields
of :class:`~flexlink_ros.diagnosis.settings.DiagnosisSettings`. No file is written here (the
command line's writers, flexlink_ros/cli/diagnose.py, do that).

The measurement candidates (encoder quantisation, a differenced rate) are decided before the
dynamic ones, by the readings themselves: when every hub reading is a multiple of 2 pi / N, a
continuous sensor model gives that event a probability (2 tol / resolution)^n, the quantising
one 1; the log of that ratio is its evidence. The quantiser then enters the loop.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .. import effects as _effects
from ..effects import cogging as _cogging
from ..model.flexible import FlexibleLinkModel
from ..params import Params
from ..recording import Recording
from ..simulation import simulate
from . import candidates as C
from .data import (DiagnosisError, check_inputs, encoder_lattice, fold_masks, noise_levels,
                   rate_is_difference, rest_groups, rest_runs, signals_of)
from .fitting import Budget, FitResult, FreeParam, Problem, fit_quality, jacobian_columns
from .localisation import (Window, cogging_orders, locate, mode_resonances,
                           regressor_correlations, shared_regime, spectral_peaks, whiteness)
from .null import (ProbeEffect, loop_noise, replicate, screening_null,
                   structure_test, whitening_filters)
from .report import CandidateResult, DiagnosisReport
from .settings import BIC_THRESHOLD, MIN_HELDOUT, MIN_SHARE, DiagnosisSettings

# the thresholds' home is settings.py; they stay importable from here
__all__ = ["BIC_THRESHOLD", "MIN_HELDOUT", "MIN_SHARE", "Diagnosis", "DiagnosisSettings",
           "Localisation", "SelectionRound", "Stage", "diagnose"]

#: A remaining window is unexplained structure when its RMS reaches this many noise levels
#: (or its peak UNEXPLAINED_PEAK) in a residual series that is not white.
UNEXPLAINED_RMS = 2.5
UNEXPLAINED_PEAK = 5.0


@dataclass
class Stage:
    """A fitted model of the forward selection."""

    params: Params
    free: list[FreeParam]
    fit: FitResult
    effects: list[str]
    loglik: float = 0.0
    bic: float = 0.0
    loglik_held: float = 0.0


# -- likelihoods ---------------------------------------------------------------------------

def _loglik(problem: Problem, residuals: list[dict], which: str) -> float:
    """Concentrated Gaussian log-likelihood of the samples ``which`` ('train', 'held'), SI units.

    Of the residual as the problem normalises it (whitened by the null's filters when set: the
    likelihood of the coloured residual the loop noise leaves), scaled back by the noise level.
    """
    total = 0.0
    for (i, s), (rss, n) in problem.rss(residuals, which).items():
        if n:
            ms = rss / n * problem.sigma[s] ** 2
            total += -0.5 * n * (math.log(2 * math.pi * max(ms, 1e-300)) + 1.0)
    return total


def _n(problem: Problem, which: str) -> int:
    masks = problem.train if which == "train" else problem.held
    return int(sum(m.sum() for m in masks)) * len(problem.signals)


def _score(problem: Problem, stage: Stage) -> Stage:
    fit = stage.fit
    stage.loglik = _loglik(problem, fit.residuals, "train")
    stage.bic = len(stage.free) * math.log(max(_n(problem, "train"), 1)) - 2.0 * stage.loglik
    stage.loglik_held = _loglik(problem, fit.residuals, "held") if _n(problem, "held") else 0.0
    return stage


def _explained_share(problem: Problem, new: Stage, old: Stage) -> float:
    """Share of the held-out excess over the noise that the new model removes.

    With the noise levels estimated from the data, a right model leaves (r / sigma)^2 = 1 on
    average: the excess ms - 1 is what is left to explain. A candidate that only nibbles at it
    (a wrong effect fitting a little of a structured error) is not the missing physics.
    """
    n = _n(problem, "held")
    if n == 0:
        return float("nan")
    ms_old = sum(r for r, _ in problem.rss(old.fit.residuals, "held").values()) / n
    ratio = math.exp(-2.0 * (new.loglik_held - old.loglik_held) / n)
    return ms_old * (1.0 - ratio) / max(ms_old - 1.0, 0.05)


def _heldout_improvement(problem: Problem, new: Stage, old: Stage) -> float:
    """1 - exp(-(log L_new - log L_old) / n_held): the relative RMSE reduction for Gaussians."""
    n = _n(problem, "held")
    if n == 0:
        return float("nan")
    return 1.0 - math.exp(-(new.loglik_held - old.loglik_held) / n)


# -- context for the candidates ---------------------------------------------------------------

def _context(problem: Problem, stage: Stage, lattice, light: bool = False) -> C.Context:
    recs = problem.recordings
    p = stage.params
    peak_tau = max(float(np.max(np.abs(r.tau))) for r in recs)
    span = max(float(np.ptp(r.theta)) for r in recs)
    first = 0.0
    if p.model.type == "flexible":
        first = FlexibleLinkModel.from_params(p).clamped_frequency
    res = stage.fit.residuals
    peaks, orders, resonances = [], [], []
    if light:
        return C.Context(peak_tau=max(peak_tau, 1e-6), kp=p.servo.kp, theta_span=span,
                         first_mode=first, residual_peaks=peaks, lattice=lattice)
    if p.model.type == "flexible" and "second_mode" not in p.effects:
        m = FlexibleLinkModel.from_params(p)
        resonances = mode_resonances(recs, stage.fit.outputs, res, problem.train,
                                     problem.sigma, problem.signals, m,
                                     lo=C.SECOND_MODE_MIN_RATIO * first)
        peaks = [w for w, _, _ in resonances]
    if not peaks:
        for s in problem.signals:
            peaks += spectral_peaks([res[i][s][problem.train[i]] for i in range(len(recs))],
                                    recs[0].rate)
    if p.model.type == "flexible" and "cogging" not in p.effects:
        orders = _cogging_screen(problem, stage)
    return C.Context(peak_tau=max(peak_tau, 1e-6), kp=p.servo.kp, theta_span=span,
                     first_mode=first, residual_peaks=peaks, lattice=lattice,
                     cogging_orders=orders, mode_resonances=resonances)


def _cogging_screen(problem: Problem, stage: Stage) -> list[tuple[int, float, float]]:
    """The cogging order screen (localisation.cogging_orders) on exact probe pairs.

    Every order's pair is simulated through the reference plant like any probe (base
    parameters projected out). A compliant mesh runs in the Python plant at 7-20 x the cost,
    so its pairs are simulated with the same dead band rigid (the compiled kernel): the
    cogging torque's first-order effect on the hub and tip is that of the closed loop, which a
    300-500 rad/s mesh changes only at the contact events; the orders handed on are then
    screened and refitted on the model itself.
    """
    p = stage.params
    bl = p.effects.get("backlash")
    model = p
    if bl and float(bl.get("mesh_frequency", 0.0)) > 0.0:
        model = C.apply_values(p, {"effects.backlash.mesh_frequency": 0.0})
    proj = _Projector(stage.fit.jacobian)
    r_cur = proj(problem.stacked(stage.fit.residuals))
    h_cur = problem.stacked(stage.fit.residuals, "held")
    theta0 = stage.fit.theta0
    try:
        ev0 = None if model is p else problem.evaluate(model, theta0=theta0)
    except Exception:  # noqa: BLE001 - a model the kernel cannot run
        return []
    r_model = r_cur if ev0 is None else proj(problem.stacked(ev0.residuals))
    h_model = h_cur if ev0 is None else problem.stacked(ev0.residuals, "held")
    a = _cogging.PROBE_AMPLITUDE

    def pair_effect(n):
        cols, held = [], []
        for ph in (0.0, 0.5 * math.pi):
            try:
                ev = problem.evaluate(C.apply_values(model, {
                    "effects.cogging.cycles_per_rev": n, "effects.cogging.amplitude": a,
                    "effects.cogging.phase": ph}), theta0=theta0)
            except Exception:  # noqa: BLE001
                return None
            cols.append(r_model - proj(problem.stacked(ev.residuals)))
            held.append(h_model - problem.stacked(ev.residuals, "held"))
        return np.column_stack(cols), np.column_stack(held)

    return cogging_orders((r_cur, h_cur), pair_effect,
                          (_stacked_rest_groups(problem, "train"),
                           _stacked_rest_groups(problem, "held")), a)


def _stacked_rest_groups(problem: Problem, which: str = "train") -> list[np.ndarray]:
    """The hub's rest runs (data.rest_runs) as index arrays into problem.stacked(.., which)."""
    out, offset = [], 0
    for i, s in problem.series:
        m = problem.train[i] if which == "train" else problem.held[i]
        if s == "theta":
            rec = problem.recordings[i]
            lab = rest_runs(rec.theta, problem.sigma["theta"], rec.rate)[m]
            out += [offset + np.flatnonzero(lab == r) for r in np.unique(lab[lab >= 0])]
        offset += int(np.count_nonzero(m))
    return out


# -- screening ---------------------------------------------------------------------------

class _Projector:
    """Removes from a residual vector what a first-order change of the base parameters explains."""

    def __init__(self, J: np.ndarray | None):
        self.Q = None
        if J is not None and J.size:
            norms = np.linalg.norm(J, axis=0)
            keep = norms > 0
            if keep.any():
                Q, R = np.linalg.qr(J[:, keep] / norms[keep])
                ok = np.abs(np.diag(R)) > 1e-8 * np.max(np.abs(np.diag(R)))
                self.Q = Q[:, ok]

    def __call__(self, r: np.ndarray) -> np.ndarray:
        if self.Q is None:
            return r
        return r - self.Q @ (self.Q.T @ r)


def _segments(problem: Problem) -> list[tuple[tuple, slice]]:
    out, k = [], 0
    for i, s in problem.series:
        n = int(problem.train[i].sum())
        out.append(((i, s), slice(k, k + n)))
        k += n
    return out


def _screen_loglik(problem: Problem, e: np.ndarray) -> float:
    """Gaussian log-likelihood of a stacked normalised training residual (SI units)."""
    total = 0.0
    for (i, s), sl in _segments(problem):
        seg = e[sl] * problem.sigma[s]
        n = seg.size
        if n:
            total += -0.5 * n * (math.log(2 * math.pi * max(float(seg @ seg) / n, 1e-300)) + 1.0)
    return total


def _screen_candidate(problem, current, cand, ctx, proj, r_cur, ll_cur, log_n, effects=None):
    """(screened delta BIC, best trial values, its starting model) of one candidate, or None.

    Each trial value is simulated exactly; the base parameters are re-adjusted to first order
    (the projection), and a trial's effect is also rescaled linearly along its magnitude.
    ``effects`` (a list), when given, receives every probe's first-order effect on the
    residual (null.ProbeEffect), from which the screening is replayed on null replicas.
    Each probe pays for the free parameters of its own form (a rigid backlash probe 1, a
    compliant one 3), in the data's screening and in the null's.
    """
    penalty = len(cand.free(current.params, ctx)) * log_n
    probes = cand.probes(current.params, ctx)
    best = None
    if cand.quadrature:
        best = _screen_quadrature(problem, current, cand, ctx, probes, proj, r_cur, ll_cur,
                                  penalty, effects)
        probes = []
    for probe in probes:
        try:
            p_probe = _candidate_start(current, cand, ctx, probe)
            ev = problem.evaluate(p_probe, theta0=current.fit.theta0)
        except Exception:  # noqa: BLE001 - a trial value the model cannot run
            continue
        e = proj(problem.stacked(ev.residuals))
        pen = len(cand.free(p_probe, ctx)) * log_n
        dbic = -2.0 * (_screen_loglik(problem, e) - ll_cur) + pen
        if effects is not None:
            scalable = bool(cand.magnitude and cand.magnitude in probe)
            effects.append(ProbeEffect("scale" if scalable else "fixed", r_cur - e,
                                       bool(cand.signed), pen))
        if best is None or dbic < best[0]:
            best = (dbic, probe, p_probe)
        if cand.magnitude and cand.magnitude in probe:
            # the same shape with another amplitude: first-order rescaling of the probe
            delta = r_cur - e
            dd = float(delta @ delta)
            if dd > 0:
                alpha = float(delta @ r_cur) / dd
                alpha = alpha if cand.signed else min(max(alpha, 0.0), 1.5)
                if 0.02 < abs(alpha) and abs(alpha - 1.0) > 0.05:
                    es = r_cur - alpha * delta
                    db = -2.0 * (_screen_loglik(problem, es) - ll_cur) + pen
                    if db < best[0]:
                        scaled = dict(probe)
                        scaled[cand.magnitude] = probe[cand.magnitude] * alpha
                        best = (db, scaled, None)
    if best is not None and best[2] is None:  # a rescaled probe: build its starting model
        try:
            best = (best[0], best[1], _candidate_start(current, cand, ctx, best[1]))
        except Exception:  # noqa: BLE001
            return None
    return best


def _screen_quadrature(problem, current, cand, ctx, probes, proj, r_cur, ll_cur, penalty,
                       effects=None):
    """Screen a periodic effect from probe pairs in quadrature (phase 0 and pi/2).

    To first order the effect of an amplitude A at phase phi is A cos(phi) times the first
    probe's plus A sin(phi) times the second's (per unit amplitude): one linear least-squares
    fit per pair gives amplitude and phase, and the pair that explains most gives the order.
    """
    mag, quad = cand.magnitude, cand.quadrature
    best = None
    for a, b in zip(probes[::2], probes[1::2]):
        deltas = []
        for probe in (a, b):
            try:
                ev = problem.evaluate(_candidate_start(current, cand, ctx, probe),
                                      theta0=current.fit.theta0)
            except Exception:  # noqa: BLE001
                break
            deltas.append(r_cur - proj(problem.stacked(ev.residuals)))
        if len(deltas) != 2:
            continue
        D = np.column_stack(deltas)
        if effects is not None:
            effects.append(ProbeEffect("pair", D))
        beta, *_ = np.linalg.lstsq(D, r_cur, rcond=None)
        es = r_cur - D @ beta
        dbic = -2.0 * (_screen_loglik(problem, es) - ll_cur) + penalty
        if best is None or dbic < best[0]:
            probe = dict(a)
            probe[mag] = float(a[mag] * math.hypot(beta[0], beta[1]))
            probe[quad] = float(a[quad] + math.atan2(beta[1], beta[0]))
            best = (dbic, probe, None)
    return best


def _candidate_start(stage: Stage, cand: C.Candidate, ctx: C.Context, probe: dict) -> Params:
    values = dict(cand.fixed(stage.params, ctx))
    values.update(probe)
    return C.apply_values(stage.params, values)


# -- the procedure -------------------------------------------------------------------------------

@dataclass
class Localisation:
    """Where a model's residual is significant and what it looks like (step 2)."""

    windows: list[Window]        # 0.3 s windows beyond the chi^2 quantile (Bonferroni)
    regime: str                  # the regime most windows share
    whiteness: list[dict]        # per series: mean square, Ljung-Box, "structured"
    correlations: dict[str, float]   # residual vs sign(theta_dot), theta_dot^2, tau, ...
    cogging_orders: list = field(default_factory=list)    # the order screen's set, best first
    mode_resonances: list = field(default_factory=list)   # the tip resonator screening's best


@dataclass
class SelectionRound:
    """One round of the forward selection (step 3)."""

    round: int
    effects: list[str]                  # accepted before this round
    screened: list[CandidateResult]     # every applicable candidate, best screened first
    threshold: float                    # the delta BIC a refit had to beat
    null: dict | None                   # the round's null calibration (report.json null.rounds)
    refitted: list[CandidateResult]     # the refits, with delta BIC, held-out, share
    accepted: str | None                # the candidate accepted (None: the selection stops)
    stage: Stage                        # the model after the round


class Diagnosis:
    """A diagnosis whose steps are methods (docs/diagnosis.md "The method").

    Each step runs the steps before it that have not run yet and stores its stage, so a user
    can stop after any step and look at it::

        d = Diagnosis(nominal, recordings, DiagnosisSettings(max_effects=2), progress=print)
        base = d.refit_nominal()     # 1. Stage: the nominal model refitted
        where = d.locate()           # 2. Localisation of the refitted nominal's residual
        d.decide_measurements()      # encoder quantisation, differenced rate: by the readings
        rnd = d.select_round()       # 3. one SelectionRound (None when the selection is over)
        d.select()                   #    the remaining rounds
        final = d.final_model()      # 4. FitResult of the selected model on all samples
        report = d.verdict()         # 5. DiagnosisReport

    Parameters
    ----------
    nominal : Params
        The model (flexible or second_order) as the user believes it.
    recordings : sequence of Recording
        Bags read with flexlink_ros.bags.read_recording, or Recording.from_sim. The hub angle
        is required, the tip deflection is used when every recording has it.
    settings : DiagnosisSettings, optional
        The options (default: DiagnosisSettings()).
    progress : callable(str), optional
        Receives progress lines (which candidate, how many done, elapsed).
    """

    def __init__(self, nominal: Params, recordings: Sequence[Recording],
                 settings: DiagnosisSettings | None = None, *,
                 progress: Callable[[str], None] | None = None):
        self.t_start = time.perf_counter()
        self.recordings = check_inputs(nominal, recordings)
        if settings is None:
            settings = DiagnosisSettings()
        elif not isinstance(settings, DiagnosisSettings):
            raise DiagnosisError(f"settings must be a DiagnosisSettings (got "
                                 f"{type(settings).__name__})")
        self.settings = s = settings
        self.nominal = nominal
        names = list(s.candidates) if s.candidates is not None else list(C.CANDIDATE_NAMES)
        self.library = [c for c in C.library() if c.name in names]
        self.budget = Budget(progress)
        recs = self.recordings
        self.signals = signals_of(recs)
        self.lattice = encoder_lattice([r.theta for r in recs])
        self.sigma = noise_levels(recs, self.signals, self.lattice, nominal,
                                  local=s.local_noise)
        self.train, self.held = fold_masks(recs, s.block_s, list(s.heldout_bags))
        self.problem = Problem(recs, self.signals, self.sigma, self.train, self.held,
                               self.budget)
        if s.rest_offsets and "theta" in self.signals:
            self.problem.rest = rest_groups(recs, self.sigma["theta"], (self.train, self.held))
        # the stages, filled in by the steps
        self.as_given: FitResult | None = None      # the nominal model as given (step 0)
        self.base: Stage | None = None              # the refitted nominal (step 1)
        self.current: Stage | None = None           # the model the selection has reached
        self.stages: list[Stage] = []
        self.results: list[CandidateResult] = []
        self.rounds: list[SelectionRound] = []
        self.null_rounds: list[dict] = []
        self.measurements_decided = False
        self.selection_done = False
        self.full: Problem | None = None
        self.final_fit: FitResult | None = None
        self.nominal_full: FitResult | None = None
        self.report: DiagnosisReport | None = None
        # the last stage's candidate context (its order screen simulates 144 probe pairs):
        # locate() and the round that follows it share one
        self._context: tuple[Stage, C.Context] | None = None

    # 1. ------------------------------------------------------------------------------------
    def refit_nominal(self) -> Stage:
        """Step 1: the nominal model's free physical parameters refitted on the training samples.

        With ``whiten`` the refitted nominal is played n_null times with noise in the loop
        first, and refitted again under the whitening filters of its null.
        """
        if self.base is not None:
            return self.base
        s, problem, budget = self.settings, self.problem, self.budget
        nominal = self.nominal
        budget.say(f"nominal model on {len(self.recordings)} recording(s), signals "
                   f"{', '.join(self.signals)}")
        try:
            as_given = problem.evaluate(nominal)
        except Exception as exc:  # noqa: BLE001
            raise DiagnosisError(f"the nominal model cannot be simulated on these recordings: "
                                 f"{exc}") from None
        self.as_given = as_given
        ctx0 = _context(problem, Stage(nominal, [], as_given, []), self.lattice, light=True)
        try:
            free0 = C.base_free(nominal, ctx0, list(s.free) if s.free is not None else None)
        except Exception as exc:  # noqa: BLE001 - a bad --free name
            raise DiagnosisError(f"bad free parameter list: {exc}") from None
        budget.say(f"refitting the nominal parameters {', '.join(f.name for f in free0)}")
        fit0 = problem.fit(nominal, free0, apply=C.apply_values, max_iter=s.max_iter,
                           final_jacobian=True, label="nominal")
        if fit0.failed:
            raise DiagnosisError(fit0.message)
        problem.theta0 = list(fit0.theta0)
        if s.whiten and s.n_null >= 3:
            # the likelihood of every later model: that of the residual coloured the way the
            # refitted nominal's own noise in the loop colours it (null.whitening_filters)
            budget.say(f"colour of the null ({s.n_null} replicas of the refitted nominal)")
            ns0 = replicate(problem, fit0.params, fit0.theta0, fit0.outputs,
                            loop_noise(problem, fit0.params), s.n_null, seed=s.null_seed - 1)
            problem.whiten = whitening_filters(problem, ns0) or None
            if problem.whiten is not None:
                refit0 = problem.fit(fit0.params, free0, apply=C.apply_values,
                                     max_iter=max(2, s.max_iter // 2), final_jacobian=True,
                                     label="nominal (whitened)", theta0=fit0.theta0)
                if not refit0.failed:
                    fit0 = refit0
                    problem.theta0 = list(fit0.theta0)
                else:
                    fit0 = problem.evaluate(fit0.params, theta0=fit0.theta0)
                    problem.whiten = None
        self.base = _score(problem, Stage(fit0.params, free0, fit0, []))
        self.stages = [self.base]
        self.current = self.base
        return self.base

    # 2. ------------------------------------------------------------------------------------
    def locate(self, fit: FitResult | None = None) -> Localisation:
        """Step 2: where the residual of ``fit`` (default: the model reached so far) is significant.

        Windows over all samples (0.3 s, chi^2 quantile with Bonferroni over every window
        position), their shared regime, per-series whiteness on all samples, the residual's
        correlations with the regressors, and, for the model reached so far, the cogging order
        screen and the tip resonator screening the next round starts from. No simulation but the
        order screen's probe pairs; the report's ``mismatch`` is this localisation of the nominal
        refitted on all samples (step 4).
        """
        stage = None
        if fit is None:
            stage = self.current if self.current is not None else self.refit_nominal()
            fit = stage.fit
        recs, sigma, signals = self.recordings, self.sigma, self.signals
        everything = [m | h for m, h in zip(self.train, self.held)]
        n_tests = sum(len(r) for r in recs) * len(signals)
        windows = locate(recs, fit.residuals, sigma, signals,
                         level=1.0 - 0.01 / max(n_tests, 1))
        _, white = _structured(recs, fit.residuals, sigma, signals, everything)
        loc = Localisation(windows=windows, regime=shared_regime(windows), whiteness=white,
                           correlations=regressor_correlations(recs, fit.residuals, everything))
        if stage is not None:
            ctx = self._context_of(stage)
            loc.cogging_orders, loc.mode_resonances = ctx.cogging_orders, ctx.mode_resonances
        return loc

    def _context_of(self, stage: Stage) -> C.Context:
        """The candidates' context of a stage, computed once per stage."""
        if self._context is None or self._context[0] is not stage:
            self._context = (stage, _context(self.problem, stage, self.lattice))
        return self._context[1]

    # 3. ------------------------------------------------------------------------------------
    def decide_measurements(self) -> Stage:
        """The measurement candidates, decided by the readings before the dynamic ones.

        encoder_quantization when every hub reading lies on a lattice (the quantiser then
        enters the loop), differenced_velocity when every rate reading is the angle's backward
        difference. Returns the model reached.
        """
        self.refit_nominal()
        if self.measurements_decided:
            return self.current
        self.measurements_decided = True
        problem, lattice, results = self.problem, self.lattice, self.results
        enc = next((c for c in self.library if c.name == "encoder_quantization"), None)
        if enc is not None:
            why = enc.applicable(self.current.params,
                                 _context(problem, self.current, lattice, light=True))
            if why:
                results.append(CandidateResult(enc.name, 0, applicable=False, reason=why))
            else:
                self.current = _encoder_stage(problem, self.current, lattice, results,
                                              self.budget)
                self.stages.append(self.current)
        vel = next((c for c in self.library if c.name == "differenced_velocity"), None)
        if vel is not None:
            vctx = _context(problem, self.current, lattice, light=True)
            vctx.rate_is_difference = rate_is_difference(self.recordings)
            why = vel.applicable(self.current.params, vctx)
            if why:
                results.append(CandidateResult(vel.name, 0, applicable=False, reason=why))
            else:
                self.current = _velocity_stage(problem, self.current, results, self.budget)
                self.stages.append(self.current)
        return self.current

    def select_round(self) -> SelectionRound | None:
        """One round of the forward selection: screen, calibrate on the null, refit, accept.

        Every applicable candidate is screened (trial values simulated exactly, the base
        parameters re-adjusted to first order); the round's threshold is the weaker-bounded
        minimum of -bic_threshold and the null's (the best screened delta BIC of n_null
        replicas of the current model, a Gumbel law); the best screened below half of it are
        refitted, and the best refit that beats the threshold, improves the held-out
        likelihood by min_heldout and explains min_share of the held-out excess is accepted.
        Returns None when the selection is over (max_effects rounds, or a round accepted
        nothing).
        """
        self.decide_measurements()
        if self.selection_done:
            return None
        s, problem, budget, results = self.settings, self.problem, self.budget, self.results
        rnd = len(self.rounds) + 1
        if rnd > s.max_effects:
            self.selection_done = True
            return None
        current = self.current
        ctx = self._context_of(current)
        proj = _Projector(current.fit.jacobian)
        r_cur = proj(problem.stacked(current.fit.residuals))
        ll_cur = _screen_loglik(problem, r_cur)
        N = max(_n(problem, "train"), 1)
        todo = []
        null_effects: dict[str, tuple[float, list]] = {}
        applicable = [c for c in self.library
                      if c.name not in current.effects and c.kind != "measurement"]
        for k, cand in enumerate(applicable, 1):
            why = cand.applicable(current.params, ctx)
            if why:
                results.append(CandidateResult(cand.name, rnd, applicable=False, reason=why))
                continue
            budget.say(f"round {rnd}: screening {k}/{len(applicable)} {cand.name}")
            effs: list = []
            best = _screen_candidate(problem, current, cand, ctx, proj, r_cur, ll_cur,
                                     math.log(N), effects=effs)
            null_effects[cand.name] = (len(cand.free(current.params, ctx)) * math.log(N), effs)
            if best is None:
                results.append(CandidateResult(cand.name, rnd, applicable=False,
                                               reason="the model cannot be simulated with it"))
                continue
            todo.append((best[0], cand, best[1], best[2]))
        todo.sort(key=lambda x: x[0])
        screened = []
        for dbic, cand, probe, _ in todo:
            screened.append(CandidateResult(cand.name, rnd, screened_delta_bic=dbic,
                                            best_probe=probe))
        results.extend(screened)
        # the look-elsewhere cost: the best screened delta BIC the fitted model's own noise
        # would reach over every candidate and probe (replicas of the current model)
        threshold = -s.bic_threshold
        null_row = None
        if s.n_null >= 3 and todo:
            budget.say(f"round {rnd}: null of the screening ({s.n_null} replicas)")
            noise = loop_noise(problem, current.params)
            ns = replicate(problem, current.params, current.fit.theta0, current.fit.outputs,
                           noise, s.n_null, seed=s.null_seed + 1000 * rnd)
            vecs = [proj(problem.stacked(r)) for r in ns.residuals]
            sel = screening_null(lambda e: _screen_loglik(problem, e), vecs, null_effects,
                                 s.alpha)
            threshold = min(threshold, sel["threshold"])
            null_row = {"round": rnd, "effects": list(current.effects),
                        "null_threshold": sel["threshold"], "threshold": threshold,
                        "replicas": sel["replicas"],
                        "null_best_delta_bic_median": float(np.median(
                            sel["best_delta_bic"])) if sel["best_delta_bic"] else None,
                        "null_best_by": {w: sel["which"].count(w)
                                         for w in sorted(set(sel["which"]))},
                        "data_best_screened_delta_bic": todo[0][0] if todo else None}
            self.null_rounds.append(null_row)
        # a refit rarely turns a screened gain below half the threshold into a real one
        refit = [t for t in todo if t[0] < 0.5 * threshold][:s.screen_top if rnd == 1
                                                             else max(1, s.screen_top - 1)]
        scored = []
        for j, (dbic, cand, probe, p_start) in enumerate(refit, 1):
            budget.say(f"round {rnd}: refitting {j}/{len(refit)} {cand.name} "
                       f"(screened delta BIC {dbic:+.0f})")
            st = _refit_candidate(problem, current, cand, ctx, probe, p_start,
                                  s.candidate_iter, screened=dbic)
            if st is None:
                continue
            d = st.bic - current.bic
            ho = _heldout_improvement(problem, st, current)
            share = _explained_share(problem, st, current)
            row = _find(results, cand.name, rnd)
            row.refit = True
            row.delta_bic = d
            row.heldout_improvement = ho
            row.explained_share = share
            row.parameters = cand.report(st.params)
            scored.append((d, ho, cand, st, row, share))
        ok = [x for x in scored if x[0] < threshold and
              (not math.isfinite(x[1]) or (x[1] > s.min_heldout and x[5] >= s.min_share))]
        out = SelectionRound(round=rnd, effects=list(current.effects), screened=screened,
                             threshold=threshold, null=null_row,
                             refitted=[x[4] for x in scored], accepted=None, stage=current)
        self.rounds.append(out)
        if not ok:
            budget.say(f"round {rnd}: no candidate pays for itself; selection stops")
            self.selection_done = True
            return out
        d, ho, cand, st, row, share = min(ok, key=lambda x: x[0])
        row.accepted = True
        budget.say(f"round {rnd}: accepted {cand.name} (delta BIC {d:+.0f}, held-out "
                   f"{100 * ho:+.1f} %)")
        self.current = out.stage = st
        out.accepted = cand.name
        self.stages.append(st)
        return out

    def select(self) -> Stage:
        """Step 3: the remaining rounds of the forward selection; returns the selected model."""
        while self.select_round() is not None:
            pass
        return self.current

    # 4. ------------------------------------------------------------------------------------
    def final_model(self) -> FitResult:
        """Step 4: the selected model (and the refitted nominal) refitted on all samples."""
        if self.final_fit is not None:
            return self.final_fit
        self.select()
        s, budget, current, base = self.settings, self.budget, self.current, self.base
        recs, held = self.recordings, self.held
        everything = [m | h for m, h in zip(self.train, held)]
        full = Problem(recs, self.signals, self.sigma, everything,
                       [np.zeros_like(m) for m in held], budget)
        if self.problem.rest is not None:
            full.rest = rest_groups(recs, self.sigma["theta"], (everything,))
        full.whiten = self.problem.whiten
        budget.say("final fit of the selected model on all samples")
        final_fit = full.fit(current.params, current.free, apply=C.apply_values,
                             max_iter=max(2, s.max_iter // 2), final_jacobian=True,
                             label="final", theta0=current.fit.theta0)
        if final_fit.failed:
            final_fit = current.fit
        if current is base:
            nominal_full = final_fit
        else:
            budget.say("refit of the nominal model on all samples (for the comparison)")
            nominal_full = full.fit(base.params, base.free, apply=C.apply_values, max_iter=2,
                                    final_jacobian=True, label="nominal-all",
                                    theta0=base.fit.theta0)
            if nominal_full.failed:
                nominal_full = base.fit
        self.full, self.final_fit, self.nominal_full = full, final_fit, nominal_full
        return final_fit

    # 5. ------------------------------------------------------------------------------------
    def verdict(self) -> DiagnosisReport:
        """Step 5: the verdict against what the selected model itself leaves; the report.

        Runs every step not yet run. The found effects' standard errors are raised to the
        parametric bootstrap's RMS error where that is larger (n_bootstrap >= 2).
        """
        if self.report is not None:
            return self.report
        self.final_model()
        s, budget, full, final_fit = self.settings, self.budget, self.full, self.final_fit
        current, base = self.current, self.base
        structure = None
        noise = loop_noise(full, final_fit.params)
        if s.n_null >= 3:
            budget.say(f"null of the selected model ({s.n_null} replicas, noise in the loop)")
            nf = replicate(full, final_fit.params, final_fit.theta0, final_fit.outputs, noise,
                           s.n_null, seed=s.null_seed)
            structure = structure_test(full, final_fit.residuals, nf, alpha=s.alpha)
        heldout_bags = list(s.heldout_bags)
        report = _build_report(self.nominal, self.recordings, self.signals, self.sigma,
                               self.lattice, self.problem, full, self.as_given, base,
                               self.nominal_full, current, final_fit, self.stages,
                               self.results, budget, self.t_start, heldout_bags, s.block_s,
                               structure)
        report.loop_noise = noise.as_dict()
        report.null = {"replicas": s.n_null, "alpha": s.alpha, "rounds": self.null_rounds,
                       "structure": structure.rows if structure is not None else []}
        # honest uncertainties of what was found (not of partial fits of an unexplained residual)
        effect_names = [f.name for f in current.free if f.name not in {b.name for b in base.free}]
        if (s.n_bootstrap >= 2 and effect_names and report.verdict == "missing_physics"
                and not final_fit.failed):
            boot = _bootstrap(full, current, final_fit, effect_names, s.n_bootstrap, budget)
            _apply_bootstrap(report, boot)
            report.wall_time_s = time.perf_counter() - self.t_start
            report.simulations = budget.sims
        self.report = report
        return report

    def run(self) -> DiagnosisReport:
        """Every step; the report (the same as :meth:`verdict`)."""
        return self.verdict()


def diagnose(nominal: Params, recordings: Sequence[Recording], *,
             output_params: str | None = None,
             progress: Callable[[str], None] | None = None, **options) -> DiagnosisReport:
    """Find the physics the nominal model leaves out of the recordings.

    ``Diagnosis(nominal, recordings, DiagnosisSettings(**options), progress=progress).run()``.

    Parameters
    ----------
    nominal : Params
        The model (flexible or second_order) as the user believes it.
    recordings : sequence of Recording
        Bags read with flexlink_ros.bags.read_recording, or Recording.from_sim.
    output_params : str, optional
        Kept for compatibility: writes the improved model there through the command line's
        writer (``flexlink_ros.cli.diagnose.write_improved_params``), which new code calls
        itself (or ``write_outputs`` for report.json and the HTML page too).
    progress : callable(str), optional
        Receives progress lines (which candidate, how many done, elapsed).
    **options
        The fields of :class:`DiagnosisSettings` (``DiagnosisSettings.describe()``): free,
        candidates, heldout_bags, block_s, max_effects, bic_threshold, min_heldout, min_share,
        screen_top, max_iter, candidate_iter, n_bootstrap, n_null, alpha, null_seed,
        local_noise, rest_offsets, whiten.

    Returns
    -------
    DiagnosisReport
    """
    report = Diagnosis(nominal, recordings, DiagnosisSettings(**options),
                       progress=progress).run()
    if output_params:   # kept for compatibility: the command line's writer
        from ..cli.diagnose import write_improved_params
        write_improved_params(report, output_params)
    return report


def _signature():
    """diagnose's signature with every option of DiagnosisSettings spelled out (for help())."""
    import inspect
    from dataclasses import fields as _fields
    P = inspect.Parameter
    params = [P("nominal", P.POSITIONAL_OR_KEYWORD, annotation="Params"),
              P("recordings", P.POSITIONAL_OR_KEYWORD, annotation="Sequence[Recording]")]
    params += [P(f.name, P.KEYWORD_ONLY, default=f.default) for f in _fields(DiagnosisSettings)]
    params += [P("output_params", P.KEYWORD_ONLY, default=None),
               P("progress", P.KEYWORD_ONLY, default=None)]
    return inspect.Signature(params, return_annotation="DiagnosisReport")


diagnose.__signature__ = _signature()


def _find(results, name, rnd) -> CandidateResult:
    for r in results:
        if r.name == name and r.round == rnd and r.applicable:
            return r
    raise KeyError(name)


def _encoder_stage(problem: Problem, current: Stage, lattice, results, budget):
    """Accept encoder quantisation from the lattice test; put the quantiser into the loop."""
    tol = 1e-9  # rad: how close a reading must be to the lattice (encoder_lattice's test)
    n_tr, n_ho = (int(sum(m.sum() for m in ms)) for ms in (problem.train, problem.held))
    llr = n_tr * math.log(lattice.resolution / (2 * tol))
    N = max(_n(problem, "train"), 1)
    dbic = -2.0 * llr + math.log(N)
    on_held = []
    for rec, m in zip(problem.recordings, problem.held):
        k = rec.theta[m] / lattice.resolution
        on_held.append(np.abs(k - np.round(k)) * lattice.resolution < tol)
    share = float(np.mean(np.concatenate(on_held))) if n_ho else float("nan")
    budget.say(f"encoder_quantization: every reading on a lattice of {lattice.counts} counts/rev")
    p = C.apply_values(current.params, {"sensor.encoder_counts": lattice.counts})
    ev = problem.evaluate(p, theta0=current.fit.theta0)
    ev.names, ev.values, ev.x = list(current.fit.names), current.fit.values, current.fit.x
    ev.jacobian = current.fit.jacobian
    st = _score(problem, Stage(p, list(current.free), ev, current.effects + ["encoder_quantization"]))
    row = CandidateResult("encoder_quantization", 0, screened_delta_bic=dbic, refit=True,
                          delta_bic=dbic, heldout_improvement=share, explained_share=share,
                          parameters={"sensor.encoder_counts": float(lattice.counts),
                                      "resolution_rad": lattice.resolution}, accepted=True)
    results.append(row)
    return st


def _refit_candidate(problem: Problem, current: Stage, cand: C.Candidate, ctx: C.Context,
                     probe: dict, p_start: Params, iters: int,
                     screened: float | None = None) -> Stage | None:
    """Full refit of one candidate on top of the current model (effect + base parameters).

    The base parameters' Jacobian columns are reused from the current fit (a linearisation of
    the model without the effect). When the refit ends short of the screening's first-order
    prediction ``screened`` (delta BIC) by more than one parameter's BIC price, log n, those
    columns were stale (a compliant mesh's contact events make them so) and the refit goes on
    from where it ended with every column fresh, as a trust-region method refreshes its model
    when the actual reduction falls short of the predicted one.
    """
    if cand.name == "flexible_mode":
        free = C.base_free(p_start, ctx)
    else:
        free = list(current.free)
        have = {f.name for f in free}
        free += [f for f in cand.free(p_start, ctx) if f.name not in have]
    x0 = {f.name: C.current_value(p_start, f.name) for f in free}
    x0.update({k: v for k, v in probe.items() if k in x0})
    # the base parameters' sensitivities are known from the current fit: only the effect's
    # columns are simulated each iteration (a flexible_mode switch changes the model: all fresh)
    known = None if cand.name == "flexible_mode" else jacobian_columns(
        current.fit, current.free, len(problem.recordings))
    fit = problem.fit(p_start, free, apply=C.apply_values, x0=x0, max_iter=iters,
                      final_jacobian=True, label=cand.name, theta0=current.fit.theta0,
                      known_columns=known)
    if fit.failed:
        return None
    st = _score(problem, Stage(fit.params, free, fit, current.effects + [cand.name]))
    shortfall = math.log(max(_n(problem, "train"), 1))
    if known is not None and screened is not None and st.bic - current.bic > screened + shortfall:
        x1 = {f.name: C.current_value(st.params, f.name) for f in free}
        fresh = problem.fit(st.params, free, apply=C.apply_values, x0=x1, max_iter=iters,
                            final_jacobian=True, label=f"{cand.name} (fresh Jacobian)",
                            theta0=fit.theta0)
        if not fresh.failed:
            st2 = _score(problem, Stage(fresh.params, free, fresh, current.effects + [cand.name]))
            if st2.bic < st.bic:
                st = st2
    return st


# -- the report -----------------------------------------------------------------------------------

def _stderr_map(fit: FitResult) -> dict[str, float]:
    if fit.stderr is None:
        return {n: float("nan") for n in fit.names}
    return {n: float(s) for n, s in zip(fit.names, fit.stderr)}


def _structured(recordings, residuals, sigma, signals, masks) -> tuple[bool, list[dict]]:
    """Is a residual more than noise? Per series: excess energy and whiteness."""
    rows = []
    structured = False
    for i, (rec, res) in enumerate(zip(recordings, residuals)):
        for s in signals:
            m = masks[i]
            z = res[s][m] / sigma[s]
            ms = float(np.mean(z * z))
            w = whiteness(rec, res[s], s, mask=m)
            # structure: clearly more than the noise AND not white
            bad = ms > 1.5 and w["ljung_box_p"] < 1e-4
            structured |= bad
            rows.append({"bag": rec.name, "signal": s, "mean_square_z": ms, **w,
                         "structured": bad})
    return structured, rows


def _bootstrap(full: Problem, current: Stage, final_fit: FitResult, names: list[str], n: int,
               budget: Budget, seed: int = 12345) -> dict[str, dict]:
    """Parametric bootstrap of the effect parameters: the error the sensor noise really causes.

    The fitted model plays every recorded command n times with sensor noise at the estimated
    levels, in the loop as on the testbed (the servo sees the noisy readings, which moves the
    hub and, through friction, where it stops); each replicate is refitted from the estimate
    (effect parameters and the base parameters correlated with them). Returns per parameter
    the replicates' standard deviation, bias and RMS error about the estimate.
    """
    from .data import difference_noise
    from .fitting import quiet
    recs = full.recordings
    params = final_fit.params
    idx = {nm: i for i, nm in enumerate(final_fit.names)}
    chosen = set(names)
    if final_fit.correlation is not None:
        for nm in names:
            if nm in idx:
                row = final_fit.correlation[idx[nm]]
                chosen |= {final_fit.names[j] for j in range(len(row))
                           if np.isfinite(row[j]) and abs(row[j]) > 0.3}
    free = [f for f in current.free if f.name in chosen]
    x0 = {nm: final_fit.value(nm) for nm in chosen if nm in idx}
    res_q = 2 * math.pi / params.sensor.encoder_counts if params.sensor.encoder_counts else 0.0
    noise = {"sensor.noise_theta": math.sqrt(max(full.sigma["theta"] ** 2 - res_q ** 2 / 12, 0.0)),
             "sensor.noise_theta_dot": float(np.sqrt(np.mean(
                 [difference_noise(r.theta_dot) ** 2 for r in recs]))),
             "sensor.noise_tip": full.sigma.get("tip", 0.0)}
    samples = []
    budget.say(f"bootstrap of {', '.join(names)} ({n} replicates)")
    for k in range(n):
        reps = []
        for i, rec in enumerate(recs):
            pk = quiet(params).replace({**noise, "sensor.seed": seed + 97 * k + i})
            res = simulate(pk, rec.theta_c, (len(rec) - 1) / rec.rate, theta0=final_fit.theta0[i])
            budget.sims += 1
            r = Recording.from_sim(res, name=rec.name, rate=rec.rate)
            if rec.tip is None:
                r.tip = None
            reps.append(r)
        prob = Problem(reps, full.signals, full.sigma, full.train, full.held, budget)
        prob.rest, prob.whiten = full.rest, full.whiten
        prob.theta0 = list(final_fit.theta0)
        f = prob.fit(params, free, apply=C.apply_values, x0=x0, max_iter=2, fit_theta0=False,
                     label="bootstrap")
        if not f.failed:
            samples.append([f.value(nm) for nm in names])
    if len(samples) < 2:
        return {}
    S = np.array(samples)
    est = np.array([final_fit.value(nm) for nm in names])
    sd = S.std(axis=0, ddof=1)
    bias = S.mean(axis=0) - est
    return {nm: {"sd": float(sd[j]), "bias": float(bias[j]),
                 "rmse": float(math.sqrt(sd[j] ** 2 + bias[j] ** 2)), "n": int(S.shape[0])}
            for j, nm in enumerate(names)}


#: A reported static friction level and the free parameter it is fitted as (its excess over cd).
_EXCESS_OF = {f"effects.{name}.{e.excess_of}": f"effects.{name}.excess"
              for name, e in _effects.ALL.items() if e.excess_of}


def _apply_bootstrap(report: DiagnosisReport, boot: dict) -> None:
    """Raise each finding's standard error to the bootstrap's RMS error where that is larger."""
    for f in report.findings:
        for k in f["parameters"]:
            b = boot.get(_EXCESS_OF.get(k, k))
            if not b:
                continue
            f.setdefault("bootstrap", {})[k] = b
            se = f["stderr"].get(k)
            if se is None or not math.isfinite(se) or se < b["rmse"]:
                f["stderr"][k] = b["rmse"]


def _build_report(nominal, recordings, signals, sigma, lattice, problem, full, as_given, base,
                  nominal_full, current, final_fit, stages, results, budget, t_start,
                  heldout_bags, block_s, structure=None) -> DiagnosisReport:
    everything = full.train
    # fits
    fit_nominal = fit_quality(recordings, as_given.outputs, signals, everything)
    fit_refitted = fit_quality(recordings, nominal_full.outputs, signals, everything)
    fit_improved = fit_quality(recordings, final_fit.outputs, signals, everything)
    held_rows = []
    if _n(problem, "held"):
        before = fit_quality(recordings, base.fit.outputs, signals, problem.held)
        after = fit_quality(recordings, current.fit.outputs, signals, problem.held)
        for b, a in zip(before, after):
            if b["n"] == 0:
                continue
            held_rows.append({"bag": b["bag"], "signal": b["signal"], "n": b["n"],
                              "rmse_before": b["rmse"], "rmse_after": a["rmse"],
                              "nrmse_before": b["nrmse"], "nrmse_after": a["nrmse"]})
    # whiteness and structure before/after
    structured_before, white_before = _structured(recordings, nominal_full.residuals, sigma,
                                                  signals, everything)
    structured_after, white_after = _structured(recordings, final_fit.residuals, sigma, signals,
                                                everything)
    # windows: Bonferroni over every window position of every series
    n_tests = sum(len(r) for r in recordings) * len(signals)
    level = 1.0 - 0.01 / max(n_tests, 1)
    before_windows = locate(recordings, nominal_full.residuals, sigma, signals, level=level)
    after_windows = locate(recordings, final_fit.residuals, sigma, signals, level=level)
    # what remains counts as structure only where the series as a whole is not white either
    # (a lone window of a white residual is the tail of the noise, not missing physics), and
    # only when it is material: the sensor noise also drives the real hub through the servo,
    # which leaves stick positions a fraction of a count apart from any noise-free model
    nonwhite = {(w["bag"], w["signal"]) for w in white_after if w["ljung_box_p"] < 1e-3}
    after_windows = [w for w in after_windows
                     if ((w.bag, w.signal) in nonwhite and (w.rms_z >= UNEXPLAINED_RMS
                                                           or w.peak_z >= UNEXPLAINED_PEAK))
                     or w.peak_z > 2 * UNEXPLAINED_PEAK]
    accepted = [r for r in results if r.accepted]
    # the effects' signature where the residual alone is not locally significant
    mismatch = list(before_windows)
    signature = []
    if accepted:
        diff = [{s: final_fit.outputs[i][s] - nominal_full.outputs[i][s] for s in signals}
                for i in range(len(recordings))]
        peak = max(float(np.max(np.abs(d[s][1:]))) / sigma[s] for d in diff for s in signals)
        if peak > 0:
            thr = max(0.25 * peak, 0.3) ** 2
            signature = locate(recordings, diff, sigma, signals, threshold=thr, window_s=0.3)
            if not mismatch:
                mismatch = signature
    regime_all = shared_regime(mismatch)
    corr_before = regressor_correlations(recordings, nominal_full.residuals, everything)
    # findings with uncertainties from the final fit
    se = _stderr_map(final_fit)
    findings = []
    for row in accepted:
        params = row.parameters = _final_effect_parameters(row.name, final_fit.params)
        stderr = {k: se.get(k, se.get(_EXCESS_OF[k]) if k in _EXCESS_OF else float("nan"))
                  for k in params}
        findings.append({
            "effect": row.name, "parameters": params, "stderr": stderr, "bootstrap": {},
            "evidence": _evidence(row, regime_all, corr_before, lattice),
            "delta_bic": row.delta_bic, "heldout_improvement": row.heldout_improvement,
            "explained_share": row.explained_share, "round": row.round})
    # parameter changes (the base physical parameters of the selected model vs the nominal)
    changes = []
    for f in base.free:
        try:
            nom = C.current_value(nominal, f.name)
        except Exception:  # noqa: BLE001
            continue
        if f.name not in final_fit.names:
            continue
        val = final_fit.value(f.name)
        sd = se.get(f.name, float("nan"))
        rel = (val - nom) / abs(nom) if nom != 0 else float("inf") if val != 0 else 0.0
        significant = bool(math.isfinite(sd) and abs(val - nom) > 3 * sd and abs(rel) > 0.02)
        changes.append({"name": f.name, "nominal": nom, "fitted": val, "stderr": sd,
                        "relative_change": rel, "significant": significant,
                        "fitted_without_effects": nominal_full.value(f.name)
                        if f.name in nominal_full.names else val})
    # unexplained structure
    unexplained = []
    notes = []
    if structure is not None:
        # calibrated: a series is structured when it is beyond the null of the selected model;
        # what the fixed tests flag inside the null is a note, not a verdict
        flagged = {(r["bag"], r["signal"]) for r in structure.material_series()}
        immaterial = {(r["bag"], r["signal"]) for r in structure.immaterial_series()}
        notes += _immaterial_notes(structure)  # beyond the null, immaterial: its own note
        for w in after_windows:
            if (w.bag, w.signal) not in flagged | immaterial:
                notes.append(f"{w.bag} {w.signal} {w.t_start:.2f}-{w.t_end:.2f} s: residual "
                             f"{w.rms_z:.1f} x noise RMS (peak {w.peak_z:.1f}), within what the "
                             "fitted model with noise in the loop leaves")
        for row in white_after:
            if row["structured"] and (row["bag"], row["signal"]) not in flagged | immaterial:
                notes.append(f"{row['bag']} {row['signal']}: not white (Ljung-Box p = "
                             f"{row['ljung_box_p']:.1e}), within the null of the fitted model")
        after_windows = [w for w in locate(recordings, final_fit.residuals, sigma, signals,
                                           level=level) if (w.bag, w.signal) in flagged]
        structured_after = bool(flagged)
        white_after = [{**w, "structured": (w["bag"], w["signal"]) in flagged}
                       for w in white_after]
    if structured_after or after_windows:
        corr_after = regressor_correlations(recordings, final_fit.residuals, everything)
        for w in after_windows:
            unexplained.append({"bag": w.bag, "t_start": w.t_start, "t_end": w.t_end,
                                "signal": w.signal,
                                "description": _describe_unexplained(w, final_fit, recordings,
                                                                     sigma, corr_after)})
        covered = {(w.bag, w.signal) for w in after_windows}
        if True:
            for row in white_after:
                if row["structured"] and (row["bag"], row["signal"]) not in covered:
                    rec = next(r for r in recordings if r.name == row["bag"])
                    unexplained.append({
                        "bag": row["bag"], "t_start": 0.0, "t_end": rec.duration,
                        "signal": row["signal"],
                        "description": (f"the whole {row['signal']} residual is structured "
                                        f"(mean square {row['mean_square_z']:.2f} x noise^2, "
                                        f"Ljung-Box p = {row['ljung_box_p']:.1e}) but no window "
                                        "stands out; " + _corr_text(corr_after))})
    if unexplained:
        verdict = "unexplained"
    elif findings:
        verdict = "missing_physics"
    else:
        verdict = "no_mismatch"
    improved = final_fit.params.replace(meta={**dict(final_fit.params.meta), "diagnosis": {
        "verdict": verdict, "findings": [f["effect"] for f in findings],
        "recordings": [r.name for r in recordings]}})
    return DiagnosisReport(
        verdict=verdict, nominal_params=nominal, refitted_params=nominal_full.params,
        improved_params=improved, signals=list(signals), noise=sigma,
        lattice=None if lattice is None else {"counts": lattice.counts,
                                               "resolution": lattice.resolution},
        fit_nominal=fit_nominal, fit_refitted=fit_refitted, fit_improved=fit_improved,
        heldout=held_rows, parameter_changes=changes,
        mismatch=[{**w.as_dict(), "significance": "local" if before_windows else "signature"}
                  for w in mismatch],
        mismatch_regime=regime_all, findings=findings, unexplained=unexplained,
        candidates=results, whiteness_before=white_before, whiteness_after=white_after,
        correlations_before=corr_before, recordings=recordings,
        outputs_nominal=as_given.outputs, outputs_refitted=nominal_full.outputs,
        outputs_improved=final_fit.outputs, residuals_refitted=nominal_full.residuals,
        residuals_improved=final_fit.residuals, after_windows=[w.as_dict() for w in after_windows],
        selection=[{"effects": list(s.effects), "bic": s.bic, "loglik": s.loglik,
                    "loglik_held": s.loglik_held, "k": len(s.free)} for s in stages],
        heldout_scheme={"bags": list(heldout_bags)} if heldout_bags else {"block_s": block_s},
        wall_time_s=time.perf_counter() - t_start, simulations=budget.sims, notes=notes)


def _immaterial_notes(structure) -> list[str]:
    """Notes for series beyond the null statistically but not materially (null.material)."""
    out = []
    for r in structure.immaterial_series():
        tests = [name for name in ("mean_square", "ljung_box", "window_mean_square")
                 if r.get(f"{name}_p", 1.0) < structure.alpha / max(3 * len(structure.rows), 1)]
        out.append(f"{r['bag']} {r['signal']}: beyond the null ({', '.join(tests) or 'test'}; "
                   f"Ljung-Box {r['ljung_box']:.0f} against the null's median "
                   f"{r['ljung_box_null_median']:.0f}) but immaterial: mean square "
                   f"{r['mean_square']:.2f} x noise^2 against the null's "
                   f"{r['mean_square_null_median']:.2f}, "
                   f"largest 0.3 s window {r['window_mean_square']:.2f} against "
                   f"{r['window_mean_square_null_median']:.2f}")
    return out


def _final_effect_parameters(name: str, params: Params) -> dict:
    cand = next(c for c in C.library() if c.name == name)
    return {k: float(v) for k, v in cand.report(params).items()}


def _corr_text(corr: dict) -> str:
    top = sorted(corr.items(), key=lambda kv: -abs(kv[1]))[:2]
    return "strongest correlations with " + ", ".join(f"{k} ({v:+.2f})" for k, v in top)


def _evidence(row: CandidateResult, regime: str, corr: dict, lattice) -> str:
    cand = next(c for c in C.library() if c.name == row.name)
    parts = [f"{cand.summary}: BIC {row.delta_bic:+.1f} on the fitted samples"]
    if row.heldout_improvement is not None and math.isfinite(row.heldout_improvement):
        parts.append(f"held-out residual {100 * row.heldout_improvement:.1f} % smaller")
    if regime:
        parts.append(f"the nominal residual is largest {regime}")
    parts.append(f"expected signature: {cand.signature}")
    if row.name == "encoder_quantization" and lattice is not None:
        parts.append(f"every hub reading is a multiple of 2 pi / {lattice.counts} rad")
    parts.append(_corr_text(corr))
    return "; ".join(parts)


def _describe_unexplained(w: Window, fit: FitResult, recordings, sigma, corr) -> str:
    rec_i = next(i for i, r in enumerate(recordings) if r.name == w.bag)
    rec = recordings[rec_i]
    r = fit.residuals[rec_i][w.signal]
    a, b = int(round(w.t_start * rec.rate)), int(round(w.t_end * rec.rate)) + 1
    seg = r[a:b]
    unit = "rad" if w.signal == "theta" else "m"
    mean = float(np.mean(seg))
    rms = float(np.sqrt(np.mean(seg ** 2)))
    shape = []
    if w.frequency_hz:
        shape.append(f"an oscillation at {w.frequency_hz:.1f} Hz")
    elif abs(mean) > 0.8 * rms:
        shape.append("an offset" if np.ptp(seg) < 2 * abs(mean) else "a drift")
    else:
        shape.append("an irregular error")
    return (f"{shape[0]} of {rms:.3g} {unit} RMS ({w.rms_z:.1f} x noise, peak {w.peak_z:.1f}) "
            f"{w.regime}, which no candidate effect explains; " + _corr_text(corr))


def _velocity_stage(problem: Problem, current: Stage, results, budget):
    """Accept the differenced rate from the readings; put the differencing into the loop.

    Evidence: a tachometer with noise sigma_w matches the difference of the angle readings to
    within a tolerance tol with probability about 2 tol / (sqrt(2 pi) sigma_w) per sample.
    """
    n_tr = int(sum(m.sum() for m in problem.train))
    tol = 1e-9
    sigma_w = max(problem.sigma["theta"] * math.sqrt(2) * problem.recordings[0].rate, 1e-6)
    llr = n_tr * math.log(math.sqrt(2 * math.pi) * sigma_w / (2 * tol))
    dbic = -2.0 * llr
    budget.say("differenced_velocity: every rate reading is the angle's backward difference")
    p = C.apply_values(current.params, {"sensor.velocity": "difference"})
    # the base parameters compensated for the missing half-period lag of the Kd term: refit
    ev = problem.fit(p, list(current.free), apply=C.apply_values, max_iter=4,
                     final_jacobian=True, label="differenced_velocity",
                     theta0=current.fit.theta0)
    if ev.failed:
        ev = problem.evaluate(p, theta0=current.fit.theta0)
        ev.names, ev.values, ev.x = list(current.fit.names), current.fit.values, current.fit.x
        ev.jacobian = current.fit.jacobian
    else:
        p = ev.params
        problem.theta0 = list(ev.theta0)
    st = _score(problem, Stage(p, list(current.free), ev, current.effects + ["differenced_velocity"]))
    results.append(CandidateResult("differenced_velocity", 0, screened_delta_bic=dbic, refit=True,
                                   delta_bic=dbic, heldout_improvement=float("nan"),
                                   explained_share=float("nan"),
                                   parameters={"period_s": p.servo.period}, accepted=True))
    return st

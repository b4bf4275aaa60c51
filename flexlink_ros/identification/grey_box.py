"""High-fidelity (grey-box) identification: physical parameters through the full simulator.

The model is the testbed simulator itself (flexlink_ros.simulation): each recording's command
theta_c is played through the sampled 50 Hz PD servo, the stick-slip plant and every effect
switched on in the parameters, and the simulated hub angle (and tip deflection, when recorded)
is matched to the measured one by nonlinear least squares over several recordings at once::

    min_u  1/2 sum_recordings sum_signals sum_k ((y_k - y_hat_k(u)) / sigma_signal)^2

* u are the optimiser's coordinates: log(value) for positive parameters (so they stay
  positive and steps are relative), value / scale for parameters that may be zero or signed.
  Bounds keep every parameter physical.
* The residuals, their Jacobian and the least-squares driver are the output-error layer
  (flexlink_ros.identification.output_error, which the diagnosis uses too), here with its
  trust-region reflective method (scipy.optimize.least_squares) and bounds. Coulomb friction
  makes the
  cost non-smooth (a parameter change can add or remove a stick event), so the Jacobian is
  taken by central differences of the full stick-slip simulation with steps of 0.1 % (not the
  1e-8 of a smooth problem), all perturbed simulations in one batched call
  (flexlink_ros.simulation.batch) where the parameters allow it. 1 % steps were tried and are
  too coarse: 6 s of tip vibration shift in phase by ~0.7 rad per 1 % of frequency, the
  difference quotient then misses the local slope, and the optimiser stalls short of the
  optimum (by ~0.6 standard errors in the correlated inertia / tip-mass / stiffness valley).
* The initial hub angle of every recording is a nuisance parameter: the first sample is as
  noisy as the others, and starting the simulation exactly there biased the estimates by
  2-5 standard errors.
* sigma_signal is one noise level per signal, pooled over the recordings: first the residual
  RMS at the starting point (or the given noise levels), then re-estimated at the optimum and
  the fit repeated once, so theta (rad) and tip (m) enter in proportion to their noise.
* Standard errors: s^2 (J^T J)^-1 at the optimum (statistics.covariance), mapped from the
  optimiser's coordinates to the parameters' units. They assume white residuals; the sensor
  noise also enters the servo, which makes friction estimates scatter ~2x more than that
  (see :func:`bootstrap`, which measures the real spread).
"""
from __future__ import annotations

import datetime
import math
import time
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ..errors import IdentificationError, ParameterError, SimulationError
from .output_error import (FreeParameter, OutputErrorProblem, initial_angle_parameter, play,
                           solve, uncertainty)
from ..params import EFFECT_SCHEMA, SCHEMA, Params, Spec
from ..recording import Recording
from ..simulation import SimResult, simulate
from . import statistics as st
from .data import check_recordings, measured, reader_warnings, window_mask
from .residuals import ResidualAnalysis, residual_analysis

from ..blas import single_blas_thread  # small dense algebra: one BLAS thread is faster

#: The six physical parameters a step and a smooth move determine on this testbed.
DEFAULT_FREE = ("actuator.inertia", "actuator.viscous", "actuator.coulomb", "link.tip_mass",
                "link.stiffness_scale", "link.structural_damping")

#: Typical sizes on this testbed: the unit of the optimiser coordinate of a parameter that may be
#: zero, and the reference against which a near-zero estimate's standard error is judged.
TYPICAL_SCALE = {
    "actuator.inertia": 0.05, "actuator.viscous": 0.005, "actuator.coulomb": 0.02,
    "link.tip_mass": 0.05, "link.structural_damping": 0.01, "link.stiffness_scale": 1.0,
    "effects.stiction.breakaway": 0.02, "effects.torque_saturation.limit": 1.0,
    "effects.input_delay.delay": 0.01, "effects.gravity.tilt": 0.05,
    "effects.cogging.amplitude": 0.005, "effects.cogging.phase": 1.0,
    "second_order.wn": 4.0, "second_order.zeta": 0.15,
}
#: Upper bounds that physics imposes regardless of the starting value.
PHYSICAL_UPPER = {"link.structural_damping": 1.0, "second_order.zeta": 5.0,
                  "effects.gravity.tilt": math.pi / 2, "effects.input_delay.delay": 0.2}
PHYSICAL_LOWER = {"effects.gravity.tilt": -math.pi / 2}
#: Default range of a positive parameter: start / RANGE .. start * RANGE.
RANGE = 20.0
#: Initial hub angles (nuisance parameters): optimiser unit, allowed distance from the first
#: sample and finite-difference step, rad.
THETA0_SCALE = 1e-3
THETA0_RANGE = 0.05
THETA0_STEP = 2e-4
_NOT_FREE = ("sensor.", "model.", "servo.rate", "meta.")


# --------------------------------------------------------------------------------------------
# Free parameters and their coordinates
# --------------------------------------------------------------------------------------------
def _spec(name: str, params: Params) -> Spec:
    parts = name.split(".")
    if parts[0] == "effects":
        if len(parts) != 3 or parts[1] not in EFFECT_SCHEMA or parts[2] not in EFFECT_SCHEMA[parts[1]]:
            raise ParameterError("not a parameter of the schema (effects.NAME.FIELD)",
                                 file=params.source, field=name)
        if parts[1] not in params.effects:
            first = next(iter(EFFECT_SCHEMA[parts[1]]))
            raise ParameterError(f"effect '{parts[1]}' is not switched on in the starting parameters; "
                                 f"add it under effects: with a starting value (e.g. effects: "
                                 f"{{{parts[1]}: {{{first}: ...}}}})", file=params.source, field=name)
        return EFFECT_SCHEMA[parts[1]][parts[2]]
    if len(parts) != 2 or parts[0] not in SCHEMA or parts[1] not in SCHEMA[parts[0]]:
        raise ParameterError("not a parameter of the schema (SECTION.FIELD)", file=params.source,
                             field=name)
    if parts[0] == "second_order" and params.second_order is None:
        raise ParameterError("the starting parameters have no second_order section",
                             file=params.source, field=name)
    return SCHEMA[parts[0]][parts[1]]


def free_parameters(params: Params, free: Sequence[str],
                    bounds: Mapping[str, tuple[float, float]] | None = None) -> list[FreeParameter]:
    """Validate the names of the free parameters and choose coordinates and bounds.

    Parameters
    ----------
    params : Params
        The starting parameters (the start value of each free parameter is taken from here).
    free : sequence of str
        Dotted names, e.g. ``['actuator.coulomb', 'effects.stiction.breakaway']``.
    bounds : dict name -> (lower, upper), optional
        Overrides the default bounds (start / 20 .. start * 20 for positive parameters; 0 ..
        start + 50 typical sizes for parameters that may be zero; physical caps such as a damping
        ratio <= 1).

    Returns
    -------
    list of FreeParameter
    """
    free = list(free)
    if not free:
        raise IdentificationError("no free parameters given")
    dup = sorted({n for n in free if free.count(n) > 1})
    if dup:
        raise IdentificationError(f"free parameter(s) listed twice: {', '.join(dup)}")
    bounds = dict(bounds or {})
    unknown = sorted(set(bounds) - set(free))
    if unknown:
        raise IdentificationError(f"bounds given for parameter(s) that are not free: {', '.join(unknown)}")
    out = []
    for name in free:
        if name.startswith(_NOT_FREE):
            raise ParameterError("cannot be estimated (sensor, model and servo-rate settings are "
                                 "fixed properties of the experiment)", file=params.source, field=name)
        spec = _spec(name, params)
        if spec.kind != "float":
            raise ParameterError("is not a continuous parameter and cannot be estimated",
                                 file=params.source, field=name)
        if params.model.type == "second_order" and not name.startswith("second_order."):
            raise ParameterError("the second-order model only has second_order.wn and "
                                 "second_order.zeta", file=params.source, field=name)
        start = float(params.get(name))
        scale = TYPICAL_SCALE.get(name, abs(start) if start != 0 else 1.0)
        positive = spec.check == "positive" or (spec.check == "nonneg" and start > 0)
        if positive:
            lo, hi = start / RANGE, start * RANGE
        elif spec.check == "nonneg":
            lo, hi = 0.0, start + 50.0 * scale
        else:
            lo, hi = start - 50.0 * scale, start + 50.0 * scale
        lo = max(lo, PHYSICAL_LOWER.get(name, -math.inf))
        hi = min(hi, PHYSICAL_UPPER.get(name, math.inf))
        if name in bounds:
            try:
                lo, hi = (float(b) for b in bounds[name])
            except (TypeError, ValueError):
                raise IdentificationError(f"bounds for {name} must be (lower, upper), got "
                                          f"{bounds[name]!r}") from None
            if not (lo < hi):
                raise IdentificationError(f"bounds for {name}: lower {lo:g} must be < upper {hi:g}")
            if spec.check == "positive" and lo <= 0:
                raise IdentificationError(f"bounds for {name}: the parameter must stay > 0, "
                                          f"lower bound {lo:g} is not")
            if spec.check == "nonneg" and lo < 0:
                raise IdentificationError(f"bounds for {name}: the parameter must stay >= 0, "
                                          f"lower bound {lo:g} is not")
            positive = positive and lo > 0
        if not lo <= start <= hi:
            raise IdentificationError(f"start value of {name} ({start:g}) lies outside its bounds "
                                      f"[{lo:g}, {hi:g}]")
        out.append(FreeParameter(name, scale, lo, hi, start=start,
                                 transform="log" if positive else "linear", unit=spec.unit))
    return out


# --------------------------------------------------------------------------------------------
# Simulating recordings
# --------------------------------------------------------------------------------------------
def _physical_updates(params: Params, updates: dict[str, float]) -> dict[str, float]:
    """Keep the breakaway (stiction or Stribeck static) torque >= the sliding friction."""
    from .. import effects as _effects
    for effect, level_field in ((n, e.excess_of) for n, e in _effects.ALL.items() if e.excess_of):
        name = f"effects.{effect}.{level_field}"
        if effect in params.effects and (name in updates or "actuator.coulomb" in updates):
            level = updates.get(name, params.effects[effect][level_field])
            cd = updates.get("actuator.coulomb", params.actuator.coulomb)
            if level < cd:
                updates = dict(updates, **{name: cd})
    return updates


def simulate_recording(params: Params, recording: Recording, *,
                       theta0: float | None = None) -> SimResult:
    """Play the recording's command through the model on the recording's tick grid.

    Parameters
    ----------
    params : Params
        The model (flexible or second_order). Sensor noise is switched off (the simulation is
        the model's noise-free prediction); encoder quantisation stays because the servo sees it.
    recording : Recording
        Supplies theta_c (one sample per servo tick), the length and the initial hub angle
        (theta[0]); its rate must equal servo.rate.
    theta0 : float, optional
        Initial hub angle, rad (default: the first measured sample).

    Returns
    -------
    SimResult
        Sampled at t = 0, dt, ... (relative to the recording's first sample), same length as
        the recording.
    """
    check_recordings([recording], params=params, min_duration=0.0)
    return play(params, recording, theta0)


def _apply_physical(params: Params, values: dict[str, float]) -> Params:
    """How estimates enter the model: the fields replaced, breakaway kept >= sliding friction."""
    return params.replace(_physical_updates(params, values))


# --------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------
@dataclass
class GreyBoxFit:
    """Result of :func:`fit_grey_box`.

    ``residuals[i][signal]`` is measured minus simulated on recording i's full grid;
    ``masks[i]`` marks the samples that entered the fit. ``cost`` is 1/2 the sum of squared
    weighted residuals (scipy's convention) with the final noise levels ``sigma``.
    """

    params: Params
    values: dict[str, float]
    stderr: dict[str, float]
    correlation: np.ndarray
    names: list[str]
    fit: list[st.FitQuality]
    residuals: list[dict[str, np.ndarray]]
    simulated: list[SimResult]
    cost: float
    n_data: int
    warnings: list[str]
    nfev: int
    wall_time_s: float
    identifiable: dict[str, bool] = field(default_factory=dict)
    start: dict[str, float] = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    sigma: dict[str, float] = field(default_factory=dict)
    rss: dict[str, float] = field(default_factory=dict)          # unweighted, per signal
    n_by_signal: dict[str, int] = field(default_factory=dict)
    condition_number: float = float("nan")
    covariance: np.ndarray | None = None
    initial_angles: dict[str, float] = field(default_factory=dict)         # rad, per recording
    jacobian: np.ndarray | None = None       # d(weighted residual)/du at the optimum, (N, p + R)
    weighted_residuals: np.ndarray | None = None
    coordinate_scale: np.ndarray | None = None  # d value / d u of each column of the Jacobian
    row_blocks: list = field(default_factory=list)  # per recording: [(start, stop)] per signal
    initial_angles_stderr: dict[str, float] = field(default_factory=dict)
    recordings: list[Recording] = field(default_factory=list)
    masks: list[np.ndarray] = field(default_factory=list)
    signals: list[list[str]] = field(default_factory=list)      # per recording
    success: bool = True
    message: str = ""
    njev: int = 0
    n_simulations: int = 0
    stages: int = 1
    model: str = "high_fidelity"
    t_window: tuple[float, float] | None = None
    free_parameters: list[FreeParameter] = field(default_factory=list)

    @property
    def n_free(self) -> int:
        return len(self.names)

    @property
    def relative_stderr(self) -> dict[str, float]:
        """stderr / |value| (inf for a zero value)."""
        return {n: (self.stderr[n] / abs(v) if v != 0 else math.inf) for n, v in self.values.items()}

    @property
    def log_likelihood(self) -> float:
        """Gaussian log-likelihood with one noise variance per signal (statistics.gaussian_log_likelihood)."""
        return st.gaussian_log_likelihood(self.rss, self.n_by_signal)

    @property
    def aic(self) -> float:
        """2 k - 2 log L with k the number of free parameters."""
        return st.aic(self.log_likelihood, self.n_free)

    @property
    def bic(self) -> float:
        """k ln N - 2 log L with N the number of fitted samples."""
        return st.bic(self.log_likelihood, self.n_free, self.n_data)

    def residual_analysis(self, max_lag: int = 25, confidence: float = 0.99,
                          input=None) -> list[ResidualAnalysis]:
        """Whiteness and input-independence of every fitted residual (one entry per recording and signal)."""
        out = []
        for rec, res, mask, sigs in zip(self.recordings, self.residuals, self.masks, self.signals):
            for sig in sigs:
                out.append(residual_analysis(rec, res[sig], input, max_lag=max_lag,
                                             confidence=confidence, signal=sig, mask=mask))
        return out

    def as_dict(self, residual_analysis: bool = True) -> dict:
        """JSON-ready summary (no time series)."""
        d = {
            "model": self.model,
            "params": dict(self.values),
            "stderr": dict(self.stderr),
            "relative_stderr": self.relative_stderr,
            "identifiable": dict(self.identifiable),
            "names": list(self.names),
            "correlation": self.correlation,
            "start": dict(self.start),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "fit": [q.as_dict() for q in self.fit],
            "sigma": dict(self.sigma),
            "cost": self.cost, "n_data": self.n_data, "log_likelihood": self.log_likelihood,
            "aic": self.aic, "bic": self.bic, "condition_number": self.condition_number,
            "warnings": list(self.warnings), "success": self.success, "message": self.message,
            "nfev": self.nfev, "njev": self.njev, "n_simulations": self.n_simulations,
            "stages": self.stages, "wall_time_s": self.wall_time_s,
        }
        if residual_analysis:
            d["residual_analysis"] = [a.as_dict() for a in self.residual_analysis()]
        return d


# --------------------------------------------------------------------------------------------
# The fit
# --------------------------------------------------------------------------------------------
def _signals_of(rec: Recording, signals: Sequence[str], params: Params) -> list[str]:
    out = []
    for s in signals:
        y = measured(rec, s)
        if y is None:
            continue
        if s == "tip" and (params.model.type == "second_order" or not np.any(y)):
            continue  # the second-order model has no tip; an all-zero tip was not measured
        out.append(s)
    if "theta" not in out and "theta" in signals:
        raise IdentificationError(f"recording '{rec.name}': no hub angle to fit")
    if not out:
        raise IdentificationError(f"recording '{rec.name}': none of the signals "
                                  f"{', '.join(signals)} is recorded")
    return out


def fit_grey_box(params: Params, recordings: Sequence[Recording], free: Sequence[str] = DEFAULT_FREE,
                 *, signals: Sequence[str] = ("theta", "tip"),
                 bounds: Mapping[str, tuple[float, float]] | None = None, max_nfev: int = 40,
                 t_window: tuple[float, float] | None = None,
                 noise: Mapping[str, float] | None = None, reweight: int = 1,
                 estimate_theta0: bool = True, jac_step: float = 1e-3, jac_scheme: str = "auto",
                 loss: str = "linear", sim_mode: str = "auto",
                 tol: float = 1e-6, verbose: int = 0,
                 model_name: str = "high_fidelity") -> GreyBoxFit:
    """Estimate the free physical parameters from recordings through the full simulator.

    Parameters
    ----------
    params : Params
        Starting parameters: the free ones start here, all others stay fixed, and every effect
        switched on is part of the model.
    recordings : sequence of Recording
        On the servo grid of ``params`` (same rate); several are fitted jointly.
    free : sequence of str
        Dotted names of the schema, e.g. 'actuator.inertia', 'link.stiffness_scale',
        'effects.stiction.breakaway' (the effect must be switched on in ``params``).
    signals : sequence of str
        Signals to match: 'theta' (hub angle), 'tip' (tip deflection, used when recorded),
        'theta_dot'.
    bounds : dict name -> (lower, upper), optional
        See :func:`free_parameters` for the defaults.
    max_nfev : int
        Most residual evaluations per stage (each Jacobian costs 2 p more simulations per
        recording).
    t_window : (t0, t1), optional
        Fit only samples with t0 <= t - t_start <= t1 (the simulation still starts at t_start).
    noise : dict signal -> float, optional
        Known noise levels (rad, m) for the first stage; default: residual RMS at the start.
    reweight : int
        Number of refits after re-estimating the per-signal noise levels at the optimum
        (a refit is skipped when their ratios changed by less than 25 %).
    estimate_theta0 : bool
        Also estimate each recording's initial hub angle (a nuisance parameter, reported in
        ``initial_angles``). The first sample is noisy like every other one; starting the
        simulation exactly there biases every parameter that the start of the response sets.
    jac_step : float
        Finite-difference step in the optimiser's coordinates (1e-3: 0.1 % for log parameters).
    jac_scheme : {'auto', 'central', 'forward'}
        'auto': central differences when batched (they cost little more) or in the final
        stage, forward ones otherwise. The covariance always uses a central Jacobian.
    loss : str
        least_squares loss; 'linear' (default) keeps the covariance meaningful, 'soft_l1' or
        'huber' damp outliers.
    sim_mode : {'auto', 'batch', 'loop'}
        How the simulations are run (the results agree to round-off).
    tol : float
        ftol and xtol of least_squares in the final stage.
    verbose : int
        least_squares' verbosity (2 prints every iteration).
    model_name : str
        Label of the model in the result and the provenance ('high_fidelity').

    Returns
    -------
    GreyBoxFit

    Raises
    ------
    IdentificationError
        Bad recordings (NaN, too short, wrong rate), no usable signal, or a start at which the
        model cannot be simulated.
    ParameterError
        A free parameter that is not in the schema or not switched on.

    Notes
    -----
    Runs with OpenBLAS on one thread: the matrices are small, and threads only cost time on
    a shared machine.
    """
    with single_blas_thread():
        return _fit(params, recordings, free, signals, bounds, max_nfev, t_window, noise,
                    reweight, estimate_theta0, jac_step, jac_scheme, loss, sim_mode, tol,
                    verbose, model_name)


def _fit(params, recordings, free, signals, bounds, max_nfev, t_window, noise, reweight,
         estimate_theta0, jac_step, jac_scheme, loss, sim_mode, tol, verbose,
         model_name) -> GreyBoxFit:
    start_time = time.perf_counter()
    free_p = free_parameters(params, free, bounds)
    recordings = check_recordings(recordings, params=params, signals=("theta",) + tuple(signals),
                                  t_window=t_window,
                                  n_free=len(free_p) + (len(recordings) if estimate_theta0 else 0))
    if jac_scheme not in ("auto", "central", "forward"):
        raise IdentificationError(f"jac_scheme must be auto, central or forward (got {jac_scheme!r})")
    data_warnings = reader_warnings(recordings, signals)
    names = [f.name for f in free_p]
    p, R = len(free_p), len(recordings)
    sigs = [_signals_of(r, signals, params) for r in recordings]
    masks = [window_mask(r, t_window) for r in recordings]
    all_signals = [s for s in signals if any(s in sg for sg in sigs)]
    n_by_signal = {s: int(sum(m.sum() for m, sg in zip(masks, sigs) if s in sg)) for s in all_signals}
    n_t0 = R if estimate_theta0 else 0
    angles = [initial_angle_parameter(i, f"initial angle of {r.name}", float(r.theta[0]),
                                      THETA0_SCALE, THETA0_RANGE)
              for i, r in enumerate(recordings)][:n_t0]
    problem = OutputErrorProblem(params, recordings, free_p + angles, signals=sigs, masks=masks,
                                 apply=_apply_physical, sim_mode=sim_mode, batch_apply=True)
    n_data = problem.n_data
    steps = np.concatenate([np.full(p, jac_step), np.full(n_t0, THETA0_STEP / THETA0_SCALE)])

    sims0 = problem.simulate(problem.u0)
    if any(x is None for x in sims0):
        i = next(i for i, x in enumerate(sims0) if x is None)
        try:
            simulate_recording(params, recordings[i])
            why = "simulation error"
        except (SimulationError, ParameterError) as exc:
            why = str(exc)
        raise IdentificationError(
            f"the model cannot be simulated at the starting parameters for recording "
            f"'{recordings[i].name}': {why}. Start closer to the data (a 90 deg step bends the "
            "tip to ~0.4 L, so a start 10-20 % too soft leaves the one-mode model's range), use "
            "a smaller step, or raise model.max_tip_fraction")
    sigma = problem.rms_by_signal(sims0)
    for s in all_signals:
        if noise and noise.get(s, 0) > 0:
            sigma[s] = float(noise[s])

    x = problem.u0
    stages, res, J_final = 0, None, None
    for stage in range(reweight + 1):
        stages += 1
        last = stage == reweight
        # batched central differences cost little more than forward ones
        central = jac_scheme == "central" or (jac_scheme == "auto"
                                                and (last or problem.player.batch_ok))
        # the early stages only set the weights: a loose tolerance is enough
        tol_stage = tol if last else max(tol, 1e-3)
        res = solve(problem, x, method="trf", sigma=sigma, jac_step=steps, central=central,
                    max_nfev=max_nfev, ftol=tol_stage, xtol=tol_stage, loss=loss, verbose=verbose,
                    covariance=False)  # taken below, on the Jacobian at the final weights
        x = res.u
        sims_x = problem.simulate(x)
        new_sigma = problem.rms_by_signal(sims_x) if all(s is not None for s in sims_x) else sigma
        ref = all_signals[0]
        ratio_change = max(abs(math.log((new_sigma[s] / new_sigma[ref]) / (sigma[s] / sigma[ref])))
                           for s in all_signals)
        row_scale = np.concatenate([np.full(int(m.sum()), sigma[s] / new_sigma[s])
                                    for m, sg in zip(masks, sigs) for s in sg])
        J_final = res.jacobian * row_scale[:, None] if central else None
        sigma = new_sigma
        # only the relative weights matter for the estimate; stop when they are consistent
        if last or ratio_change < math.log(1.25):
            break
    if J_final is None:  # the last Jacobian was one-sided: take a central one at the optimum
        J_final = problem.jacobian(x, steps, central=True, sigma=sigma)

    # -- statistics --------------------------------------------------------------------------
    values_v, th0_v = problem.split(x)
    r_final, _ = problem.residual(x, sigma)
    unc = uncertainty(J_final, r_final, problem.free, problem.values(x))
    cov, cov_full, sd_full, corr_full = unc.coordinates, unc.covariance, unc.stderr, unc.correlation
    seg_blocks = [[(problem.offsets[i] + k * int(masks[i].sum()),
                    problem.offsets[i] + (k + 1) * int(masks[i].sum()))
                   for k in range(len(sigs[i]))] for i in range(R)]
    t0_names = [f.name for f in angles]
    all_names = names + t0_names
    all_values = np.concatenate([values_v, th0_v[:n_t0]])
    scale = np.array([0.0 if f.log else f.scale for f in free_p] + [1.0] * n_t0)
    identifiable, warnings = st.identifiability(all_names, all_values, sd_full, corr_full, cov,
                                                scale=scale)
    for n in t0_names:
        identifiable.pop(n, None)
    warnings = data_warnings + warnings
    if not res.success:
        warnings.append(f"least_squares did not converge: {res.message}")
    lb, ub = problem.lower, problem.upper
    for f, u, lo, hi in zip(free_p, x, lb, ub):
        tol_b = 1e-6 * max(1.0, abs(lo), abs(hi))
        if f.lower == 0.0 and u - lo <= tol_b:
            warnings.append(f"{f.name}: estimate is at its physical limit 0 (the data favour "
                            "none of it); the standard error is not meaningful")
        elif u - lo <= tol_b or hi - u <= tol_b:
            which = "lower" if u - lo <= tol_b else "upper"
            warnings.append(f"{f.name}: estimate sits on its {which} bound "
                            f"{f.lower if which == 'lower' else f.upper:g}: the bound, not the "
                            "data, sets the value; widen the bound or fix the parameter")
        else:
            continue
        identifiable[f.name] = False
    for k, rec in enumerate(recordings[:n_t0]):
        if abs(x[p + k]) >= 0.999 * THETA0_RANGE / THETA0_SCALE:
            warnings.append(f"initial angle of {rec.name}: at its limit, {THETA0_RANGE} rad from the "
                            "first sample; the recording may not start at rest")

    # -- outputs -----------------------------------------------------------------------------
    updates = _physical_updates(params, {n: float(v) for n, v in zip(names, values_v)})
    fitted = params.replace(updates)
    simulated = [simulate_recording(fitted, r, theta0=float(th0_v[i]))
                 for i, r in enumerate(recordings)]
    residuals, quality, rss = [], [], {s: 0.0 for s in all_signals}
    for rec, sim, mask, sg in zip(recordings, simulated, masks, sigs):
        d = {}
        for s in sg:
            y = measured(rec, s)
            y_hat = getattr(sim, s)
            d[s] = y - y_hat
            quality.append(st.FitQuality(rec.name, s, st.rmse(y[mask], y_hat[mask]),
                                         st.nrmse(y[mask], y_hat[mask]), int(mask.sum())))
            rss[s] += float(np.sum(d[s][mask] ** 2))
        residuals.append(d)
    values = {n: float(v) for n, v in zip(names, values_v)}
    stderr = {n: float(s) for n, s in zip(names, sd_full[:p])}
    meta = dict(fitted.meta)
    meta["identification"] = {
        "method": f"flexlink_ros.identification.fit_grey_box ({model_name})",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "start": params.source, "recordings": [r.name for r in recordings],
        "signals": all_signals, "free": names, "values": values,
        "stderr": {n: (s if math.isfinite(s) else None) for n, s in stderr.items()},
        "identifiable": dict(identifiable),
        "nrmse_percent": {f"{q.bag}:{q.signal}": round(q.nrmse, 4) for q in quality},
        "warnings": list(warnings),
    }
    fitted = fitted.replace(meta=meta)
    return GreyBoxFit(
        params=fitted, values=values, stderr=stderr, correlation=corr_full[:p, :p], names=names,
        fit=quality, residuals=residuals, simulated=simulated,
        cost=0.5 * float(r_final @ r_final), n_data=n_data, warnings=warnings,
        nfev=problem.nfev, wall_time_s=time.perf_counter() - start_time,
        identifiable=identifiable, start={f.name: f.start for f in free_p},
        bounds={f.name: (f.lower, f.upper) for f in free_p}, sigma=sigma, rss=rss,
        n_by_signal=n_by_signal, condition_number=cov.condition_number,
        covariance=cov_full[:p, :p],
        initial_angles={r.name: float(th0_v[i]) for i, r in enumerate(recordings)},
        initial_angles_stderr={r.name: float(sd_full[p + i]) if n_t0 else 0.0
                               for i, r in enumerate(recordings)},
        jacobian=J_final, weighted_residuals=r_final, coordinate_scale=unc.scale,
        row_blocks=seg_blocks,
        recordings=recordings, masks=masks, signals=sigs, success=bool(res.success),
        message=str(res.message), njev=problem.njev, n_simulations=problem.player.n_simulations,
        stages=stages, model=model_name, t_window=t_window, free_parameters=free_p)


@dataclass
class Bootstrap:
    """Spread of the estimates over simulated repetitions of the experiments."""

    names: list[str]
    samples: np.ndarray            # (n_ok, p) estimates of the replicates
    stderr: dict[str, float]       # standard deviation of the replicates
    bias: dict[str, float]         # mean of the replicates minus the estimate
    n_failed: int
    wall_time_s: float

    def as_dict(self) -> dict:
        return {"names": self.names, "stderr": self.stderr, "bias": self.bias,
                "n": int(self.samples.shape[0]), "n_failed": self.n_failed,
                "wall_time_s": self.wall_time_s}


def bootstrap(fit: GreyBoxFit, n: int = 20, seed: int = 0, *, max_nfev: int = 20) -> Bootstrap:
    """Parametric bootstrap of a grey-box fit: the uncertainty the sensor noise really causes.

    The standard errors of :class:`GreyBoxFit` assume white residuals. On this testbed the sensor
    noise also enters the servo (tau is computed from the measured angle and rate), which moves
    the real hub, and friction turns that into changes of the stick positions that look like
    parameter changes: for friction parameters the Jacobian standard errors are then optimistic
    by a factor of about 2. This function repeats every recorded experiment ``n`` times on the
    fitted model with sensor noise at the fitted residual levels (theta, tip; theta_dot from the
    recorded rate), refits each repetition from the estimate and reports the spread.

    Parameters
    ----------
    fit : GreyBoxFit
    n : int
        Number of replicates (each costs one fit, about a few tenths of the original one).
    seed : int
        Seed of the first replicate's sensor noise.
    max_nfev : int
        Residual evaluations per refit.

    Returns
    -------
    Bootstrap
    """
    if n < 2:
        raise IdentificationError("the bootstrap needs at least 2 replicates")
    t_start = time.perf_counter()
    e_rate = np.concatenate([rec.theta_dot[m] - sim.theta_dot[m]
                             for rec, sim, m in zip(fit.recordings, fit.simulated, fit.masks)])
    noise = {"sensor.noise_theta": fit.sigma.get("theta", 0.0),
             "sensor.noise_tip": fit.sigma.get("tip", 0.0),
             "sensor.noise_theta_dot": float(np.sqrt(np.mean(e_rate ** 2)))}
    signals = [s for s in ("theta", "tip", "theta_dot") if s in fit.sigma]
    samples, failed = [], 0
    for k in range(n):
        recs = []
        for i, (rec, sim) in enumerate(zip(fit.recordings, fit.simulated)):
            pk = fit.params.replace(dict(noise, **{"sensor.seed": seed + k * len(fit.recordings) + i}))
            res = simulate(pk, rec.theta_c, (len(rec) - 1) / rec.rate,
                           theta0=fit.initial_angles.get(rec.name, float(rec.theta[0])))
            r = Recording.from_sim(res, name=f"{rec.name} (replicate {k})", rate=rec.rate)
            if "tip" not in fit.sigma:
                r.tip = None
            recs.append(r)
        try:
            f = fit_grey_box(fit.params, recs, fit.names, signals=signals, bounds=fit.bounds,
                             max_nfev=max_nfev, t_window=fit.t_window, noise=fit.sigma,
                             reweight=0, model_name=fit.model)
        except (IdentificationError, SimulationError):
            failed += 1
            continue
        samples.append([f.values[nm] for nm in fit.names])
    S = np.array(samples, float).reshape(-1, len(fit.names))
    if S.shape[0] < 2:
        raise IdentificationError(f"bootstrap: {failed} of {n} refits failed")
    sd = S.std(axis=0, ddof=1)
    mean = S.mean(axis=0)
    return Bootstrap(names=list(fit.names), samples=S,
                     stderr={nm: float(v) for nm, v in zip(fit.names, sd)},
                     bias={nm: float(m - fit.values[nm]) for nm, m in zip(fit.names, mean)},
                     n_failed=failed, wall_time_s=time.perf_counter() - t_start)

"""What the fitted model itself would leave: the parametric-bootstrap null of the diagnosis.

On the testbed the sensor noise is inside the loop: the servo acts on noisy angle and rate
readings, so the noise decides where the hub sticks and when it breaks away, and the rate
noise enters the torque through Kd every period and rings the flexible mode. A noise-free
simulation of even the true model therefore leaves a residual that is neither white nor at
the noise level, and fixed thresholds on whiteness or on delta BIC mistake it for structure.

The null replays every recorded command through the fitted model with sensor noise at the
levels estimated from the data (angle, rate and tip: every sensor of the loop), ``n`` times
with independent seeds, and takes each replica's residual against the same noise-free
prediction the data's residual is taken against. Two decisions are calibrated on it:

* structure: per series (recording, signal) the mean square, the Ljung-Box statistic and the
  largest 0.3 s window mean square of the normalised residual; the data's value is compared
  with the replicas' by a Student-t prediction bound on its logarithm, Bonferroni-corrected
  over every test;
* selection: the screening's best delta BIC over every candidate and every probe (orders,
  frequencies, trial values) is recomputed on each replica from the same first-order probe
  effects (no new simulation); a Gumbel law fitted to these maxima gives the threshold a
  candidate must beat, which pays the look-elsewhere cost of the search.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import stats

from ..params import Params
from ..simulation import simulate
from .fitting import Problem, quiet
from .localisation import moving_mean

#: Replicas of the null (each plays every recording once).
N_NULL = 24
#: Family-wise false-alarm rate of the structure tests and of one selection round.
ALPHA = 0.01
#: Lags of the Ljung-Box statistic.
LB_LAGS = 20
#: Window of the local mean square, s.
WINDOW_S = 0.3
_EULER = 0.5772156649015329


@dataclass
class LoopNoise:
    """Standard deviations of every sensor in the loop (rad, rad/s, m)."""

    theta: float
    theta_dot: float
    tip: float

    def as_dict(self) -> dict:
        return {"theta": self.theta, "theta_dot": self.theta_dot, "tip": self.tip}


def loop_noise(problem: Problem, params: Params) -> LoopNoise:
    """The sensor noise to put into the loop, estimated from the recordings alone.

    The angle's level as the diagnosis estimated it, less the quantisation part res^2/12 when
    the model quantises (the simulated encoder adds that itself); the rate's from the
    third differences of the recorded rate; the tip's as estimated (0 without a tip).
    """
    from .data import difference_noise
    res_q = 2 * math.pi / params.sensor.encoder_counts if params.sensor.encoder_counts else 0.0
    th = math.sqrt(max(problem.sigma["theta"] ** 2 - res_q ** 2 / 12.0, 0.0))
    rates = [difference_noise(np.asarray(r.theta_dot, float)) for r in problem.recordings
             if r.theta_dot is not None]
    w = float(np.sqrt(np.mean(np.square(rates)))) if rates else 0.0
    if getattr(params.sensor, "velocity", "tachometer") == "difference":
        w = 0.0   # the rate is derived from the noisy angle in the loop itself
    return LoopNoise(th, w, float(problem.sigma.get("tip", 0.0)))


@dataclass
class NullSample:
    """Replica residuals of one model: per replica, per recording, signal -> array."""

    residuals: list[list[dict]]
    noise: LoopNoise
    simulations: int = 0
    failed: int = 0

    def __len__(self) -> int:
        return len(self.residuals)


def replicate(problem: Problem, params: Params, theta0: Sequence[float],
              outputs: Sequence[dict], noise: LoopNoise, n: int = N_NULL,
              seed: int = 20261218) -> NullSample:
    """Play every recording's command through ``params`` with noise in the loop, ``n`` times.

    Parameters
    ----------
    problem : Problem
        The recordings and signals.
    params : Params
        The fitted model (its own sensor noise settings are replaced by ``noise``).
    theta0 : sequence of float
        Fitted initial hub angles, rad.
    outputs : sequence of dict
        The noise-free predictions (signal -> array) the data's residuals are taken against.
    noise : LoopNoise
        Sensor noise levels.
    n : int
        Replicas.

    Returns
    -------
    NullSample
    """
    base = quiet(params).replace({"sensor.noise_theta": noise.theta,
                                  "sensor.noise_theta_dot": noise.theta_dot,
                                  "sensor.noise_tip": noise.tip})
    out, sims, failed = [], 0, 0
    for k in range(n):
        rep = []
        for i, rec in enumerate(problem.recordings):
            p = base.replace({"sensor.seed": seed + 7919 * k + 104729 * i})
            try:
                res = simulate(p, rec.theta_c, (len(rec) - 1) / rec.rate, theta0=float(theta0[i]))
            except Exception:  # noqa: BLE001 - a replica the model cannot run: drop it
                rep = None
                failed += 1
                break
            sims += 1
            meas = {"theta": res.theta_meas, "tip": res.tip_meas}
            if params.model.type == "second_order":  # a closed-loop model: noise on the output
                rng = np.random.default_rng(seed + 7919 * k + 104729 * i)
                meas = {"theta": res.theta_meas + noise.theta * rng.standard_normal(len(res.t)),
                        "tip": res.tip_meas + noise.tip * rng.standard_normal(len(res.t))}
            rep.append(problem.without_rest_offsets(
                i, {s: meas[s][:len(rec)] - outputs[i][s] for s in problem.signals}))
        if rep is not None:
            out.append(rep)
    problem.budget.sims += sims
    return NullSample(out, noise, sims, failed)


# -- the null's colour: whitening filters ----------------------------------------------------

#: Order of the autoregression fitted to the null's residual (per series): at 50 Hz, room for
#: the flexible mode the loop noise rings and for the slow drift of a stopping hub.
WHITEN_ORDER = 8
#: Signals whose likelihood is whitened (both: the configuration measured on the hardware suite).
WHITENED_SIGNALS = ("theta", "tip")


def whitening_filters(problem: Problem, null: NullSample, order: int = WHITEN_ORDER,
                      signals: Sequence[str] = WHITENED_SIGNALS) -> dict[tuple, np.ndarray]:
    """Per series, the FIR a(q) that whitens what the fitted model's noise in the loop leaves.

    The rate noise enters the torque through Kd every period and rings the flexible mode; with
    a precise tip sensor that response, not the sensor noise, fills the tip residual of even
    the true model, and a white-noise likelihood lets any candidate whose effect has power near
    the first mode fit it (the null's best screened gains then grow with it). Here the
    replicas' residuals (noise units, sample 0 dropped) give pooled Yule-Walker AR(order)
    coefficients; a(q) = (1 - sum a_k q^-k) / sqrt(innovation variance) turns a residual into
    the null's innovations at unit variance, so that the Gaussian likelihood of the whitened
    residual is the (conditional) likelihood of the coloured null, and the "noise level" of
    every effect-size rule is the null's. Series without replicas keep no filter.
    """
    from scipy.linalg import solve_toeplitz
    out = {}
    if len(null) < 3:
        return out
    for i, s in problem.series:
        if s not in signals:
            continue
        acov = np.zeros(order + 1)
        count = 0
        for rep in null.residuals:
            z = np.asarray(rep[i][s], float)[1:] / problem.sigma[s]
            z = z - z.mean()
            n = z.size
            if n <= 4 * order:
                continue
            acov += np.array([float(z[k:] @ z[:n - k]) / n for k in range(order + 1)])
            count += 1
        if count < 3 or not acov[0] > 0:
            continue
        acov /= count
        try:
            a = solve_toeplitz(acov[:-1], acov[1:])
        except (np.linalg.LinAlgError, ValueError):
            continue
        var = float(acov[0] - a @ acov[1:])
        if not (np.all(np.isfinite(a)) and var > 0):
            continue
        out[(i, s)] = np.concatenate(([1.0], -a)) / math.sqrt(var)
    return out


# -- structure statistics --------------------------------------------------------------------

def series_statistics(z: np.ndarray, rate: float) -> dict[str, float]:
    """Mean square, Ljung-Box Q and largest window mean square of a normalised residual z."""
    z = np.asarray(z, float)
    n = z.size
    ms = float(np.mean(z * z)) if n else 0.0
    e = z - z.mean() if n else z
    c0 = float(e @ e)
    lags = min(LB_LAGS, max(n // 4, 1))
    if c0 > 0 and n > 2 * lags:
        rho = np.array([float(e[k:] @ e[:-k]) / c0 for k in range(1, lags + 1)])
        q = float(n * (n + 2) * np.sum(rho ** 2 / (n - np.arange(1, lags + 1))))
    else:
        q = 0.0
    w = max(3, int(round(WINDOW_S * rate)))
    win = float(np.max(moving_mean(z * z, w)[1:])) if n > 1 else ms
    return {"mean_square": ms, "ljung_box": q, "window_mean_square": win}


def _series(problem: Problem, residuals: Sequence[dict], masks) -> dict[tuple, dict]:
    out = {}
    for i, s in problem.series:
        r = residuals[i][s][masks[i]] / problem.sigma[s]
        out[(i, s)] = series_statistics(r, problem.recordings[i].rate)
    return out


def prediction_p(value: float, sample: Sequence[float]) -> float:
    """One-sided p-value of ``value`` against a sample, by a Student-t prediction bound on logs.

    log(stat) of the replicas is treated as normal with unknown mean and variance; the next
    draw then follows mean + sd sqrt(1 + 1/n) t(n - 1).
    """
    x = np.log(np.maximum(np.asarray(sample, float), 1e-300))
    n = x.size
    if n < 3:
        return 1.0
    sd = float(np.std(x, ddof=1))
    t = (math.log(max(value, 1e-300)) - float(np.mean(x))) / max(sd * math.sqrt(1 + 1 / n), 1e-12)
    return float(stats.t.sf(t, n - 1))


@dataclass
class StructureTest:
    """Data's residual statistics against the null, per series."""

    rows: list[dict] = field(default_factory=list)
    alpha: float = ALPHA

    @property
    def structured(self) -> bool:
        return any(r["structured"] for r in self.rows)

    def structured_series(self) -> list[dict]:
        return [r for r in self.rows if r["structured"]]

    def material_series(self) -> list[dict]:
        """Series beyond the null whose structure is also material (see :func:`material`)."""
        return [r for r in self.rows if r["structured"] and r.get("material", True)]

    def immaterial_series(self) -> list[dict]:
        """Series beyond the null statistically but not materially: reported as notes."""
        return [r for r in self.rows if r["structured"] and not r.get("material", True)]


def structure_test(problem: Problem, residuals: Sequence[dict], null: NullSample,
                   masks=None, alpha: float = ALPHA) -> StructureTest:
    """Is the data's residual beyond what the fitted model with noise in the loop leaves?"""
    masks = masks if masks is not None else [np.ones(len(r), bool) for r in problem.recordings]
    for m in masks:
        m[0] = False  # the first sample is the initial angle itself
    data = _series(problem, residuals, masks)
    reps = [_series(problem, r, masks) for r in null.residuals]
    n_tests = 3 * len(data)
    level = alpha / max(n_tests, 1)
    out = StructureTest(alpha=alpha)
    for key, st in data.items():
        i, s = key
        row = {"bag": problem.recordings[i].name, "signal": s, "replicas": len(reps)}
        bad = False
        for name, v in st.items():
            sample = [r[key][name] for r in reps]
            p = prediction_p(v, sample) if sample else 1.0
            row[name] = v
            row[f"{name}_null_median"] = float(np.median(sample)) if sample else float("nan")
            row[f"{name}_p"] = p
            bad |= p < level
        row["structured"] = bool(bad)
        row.update(material(row, level=level))
        out.rows.append(row)
    return out


# -- effect size -------------------------------------------------------------------------------

#: A structured series is material when the energy it carries beyond what the fitted model with
#: noise in the loop leaves is at least this, in noise^2 (a component of at least 0.2 noise RMS)
#: over the whole series ...
MATERIAL_MEAN_SQUARE = 0.04
#: ... or, when the largest 0.3 s window is itself beyond the null, at least this there (a
#: local component of 0.5 noise RMS).
MATERIAL_WINDOW = 0.25


def material(row: dict, mean_square: float = MATERIAL_MEAN_SQUARE,
             window: float = MATERIAL_WINDOW, level: float = 1.0) -> dict:
    """Effect size of a series' structure: its excess over the null, in noise^2.

    The structure test says whether a series is beyond the null; with a few hundred samples a
    Ljung-Box rejection can come from a re-coloured residual that carries no more energy than
    the null's (e.g. stick events a sample apart). Here the excess of the normalised mean square
    over the replicas' median, ms - median(ms_null), is the energy per sample of what the model
    misses, in units of the noise variance; below ``mean_square`` the missing component's RMS is
    under 0.2 noise RMS, smaller than any prediction the model is used for can resolve. A local
    structure counts through its window only when the window statistic itself is beyond the
    null (p below ``level``; a re-coloured residual has larger window maxima without being
    local) and its excess reaches ``window`` (0.5 noise RMS over the window).

    Returns
    -------
    dict with 'excess_mean_square', 'excess_window_mean_square' (noise^2) and 'material'.
    """
    ex = float(row["mean_square"] - row["mean_square_null_median"])
    ew = float(row["window_mean_square"] - row["window_mean_square_null_median"])
    local = row.get("window_mean_square_p", 0.0) < level
    ok = ((math.isfinite(ex) and ex >= mean_square)
          or (local and math.isfinite(ew) and ew >= window))
    if not (math.isfinite(ex) or math.isfinite(ew)):
        ok = True   # no replicas to compare with: keep the statistical decision
    return {"excess_mean_square": ex, "excess_window_mean_square": ew, "material": bool(ok)}


# -- the screening's look-elsewhere null -----------------------------------------------------

@dataclass
class ProbeEffect:
    """A screened probe's first-order effect on the stacked normalised training residual.

    kind 'fixed': the probe as simulated; 'scale': any amplitude along it (alpha in [0, 1.5]
    unless signed); 'pair': two columns in quadrature (amplitude and phase free). ``penalty``:
    the probe's own BIC penalty (its form's free parameters x log n) when the candidate's forms
    differ in size (backlash: rigid 1, compliant 3); None: the candidate's.
    """

    kind: str
    columns: np.ndarray
    signed: bool = False
    penalty: float | None = None


def _gain(ll, r: np.ndarray, eff: ProbeEffect) -> float:
    """Best log-likelihood gain of removing the probe's effect from residual r."""
    base = ll(r)
    if eff.kind == "pair":
        D = eff.columns
        beta, *_ = np.linalg.lstsq(D, r, rcond=None)
        return ll(r - D @ beta) - base
    d = eff.columns
    g = ll(r - d) - base
    if eff.kind == "scale":
        dd = float(d @ d)
        if dd > 0:
            a = float(d @ r) / dd
            a = a if eff.signed else min(max(a, 0.0), 1.5)
            g = max(g, ll(r - a * d) - base)
    return g


def screening_null(ll, null_residuals: Sequence[np.ndarray],
                   effects: dict[str, tuple[float, list[ProbeEffect]]],
                   alpha: float = ALPHA) -> dict:
    """The best screened delta BIC on each null replica and the threshold it implies.

    Parameters
    ----------
    ll : callable(residual vector) -> float
        The screening's log-likelihood (per-series concentrated Gaussian).
    null_residuals : sequence of ndarray
        Replica residuals, stacked, normalised and projected like the data's.
    effects : dict name -> (BIC penalty, probe effects)
        Every screened candidate (a probe's own penalty, when it has one, replaces the
        candidate's).

    Returns
    -------
    dict with 'best_delta_bic' (per replica), 'threshold' (the delta BIC a candidate must
    beat: the 1 - alpha quantile of a Gumbel law fitted to the replicas' best gains), and
    'which' (the candidate that gave each replica's best).
    """
    best, which = [], []
    for r in null_residuals:
        b, w = math.inf, ""
        for name, (penalty, effs) in effects.items():
            if not effs:
                continue
            d = min((penalty if e.penalty is None else e.penalty) - 2.0 * _gain(ll, r, e)
                    for e in effs)
            if d < b:
                b, w = d, name
        if math.isfinite(b):
            best.append(b)
            which.append(w)
    if len(best) < 3:
        return {"best_delta_bic": best, "which": which, "threshold": -math.inf, "replicas": len(best)}
    x = -np.asarray(best)
    beta = max(float(np.std(x, ddof=1)) * math.sqrt(6) / math.pi, 1e-9)
    loc = float(np.mean(x)) - _EULER * beta
    x_star = loc - beta * math.log(-math.log(1.0 - alpha))
    return {"best_delta_bic": [float(v) for v in best], "which": which,
            "threshold": float(-x_star), "replicas": len(best)}

"""What a fit tells the user: a text report, the JSON summary and the parameter file.

A parameter that the data do not determine is printed as "not identifiable" with the reason,
never as a bare number (its value is in the JSON with ``identifiable: false``).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..jsonsafe import plain as _plain
from ..params import Params, dump_params
from .grey_box import GreyBoxFit
from .second_order import SecondOrderFit

UNITS = {"theta": "rad", "tip": "m", "theta_dot": "rad/s"}


def _num(x: float, digits: int = 6) -> str:
    if x is None or not math.isfinite(x):
        return "inf" if x is not None and math.isinf(x) else "nan"
    return f"{x:.{digits}g}"


def _grey(fit) -> GreyBoxFit:
    return fit.grey_box if isinstance(fit, SecondOrderFit) else fit


def _display_names(fit) -> dict[str, str]:
    if isinstance(fit, SecondOrderFit):
        return {"second_order.wn": "wn (rad/s)", "second_order.zeta": "zeta"}
    return {n: n for n in fit.names}


def parameter_table(fit: GreyBoxFit | SecondOrderFit) -> str:
    """Start, estimate, standard error and identifiability of every free parameter."""
    g = _grey(fit)
    shown = _display_names(fit)
    width = max(len(v) for v in shown.values()) + 2
    lines = [f"{'parameter':<{width}}{'start':>12}{'estimate':>14}{'stderr':>12}{'rel.':>9}  note"]
    rel = g.relative_stderr
    for n in g.names:
        est, sd = g.values[n], g.stderr[n]
        r = rel[n]
        r_txt = f"{100 * r:.2g} %" if math.isfinite(r) else "inf"
        if g.identifiable.get(n, True):
            lines.append(f"{shown[n]:<{width}}{_num(g.start[n], 5):>12}{_num(est, 7):>14}"
                         f"{_num(sd, 3):>12}{r_txt:>9}")
        else:
            lines.append(f"{shown[n]:<{width}}{_num(g.start[n], 5):>12}{'-':>14}{'-':>12}"
                         f"{r_txt:>9}  NOT IDENTIFIABLE (value {_num(est, 4)}; see warnings)")
    return "\n".join(lines)


def fit_table(fit: GreyBoxFit | SecondOrderFit) -> str:
    """RMSE and NRMSE of every fitted signal of every recording."""
    g = _grey(fit)
    width = max([len(q.bag) for q in g.fit] + [9]) + 2
    lines = [f"{'recording':<{width}}{'signal':<8}{'RMSE':>12}  {'unit':<6}{'NRMSE %':>9}"
             f"{'fit %':>8}"]
    for q in g.fit:
        fit_pct = 100.0 - q.nrmse if math.isfinite(q.nrmse) else float("nan")
        lines.append(f"{q.bag:<{width}}{q.signal:<8}{q.rmse:>12.4g}  {UNITS.get(q.signal, ''):<6}"
                     f"{q.nrmse:>9.3f}{fit_pct:>8.2f}")
    return "\n".join(lines)


def residual_table(fit: GreyBoxFit | SecondOrderFit, max_lag: int = 25,
                   confidence: float = 0.99) -> str:
    """Residual whiteness and input independence (the MATLAB ``resid`` questions)."""
    g = _grey(fit)
    ra = g.residual_analysis(max_lag=max_lag, confidence=confidence)
    width = max([len(a.bag) for a in ra] + [9]) + 2
    lines = [f"residual analysis, lags 1..{max_lag}, {100 * confidence:g} % bands",
             f"{'recording':<{width}}{'signal':<8}{'input':<9}{'Ljung-Box p':>12}"
             f"{'acf out':>9}{'xcf out':>9}  verdict"]
    for a in ra:
        verdict = "white, independent" if a.passed else ", ".join(
            x for x in ("not white" if not a.white else "", "correlated with input"
                        if not a.independent else "") if x)
        lines.append(f"{a.bag:<{width}}{a.signal:<8}{a.input_name:<9}{a.ljung_box_p:>12.3g}"
                     f"{a.autocorr_outside:>9d}{a.cross_outside:>9d}  {verdict}")
    return "\n".join(lines)


def correlation_text(fit: GreyBoxFit | SecondOrderFit, limit: float = 0.8) -> str:
    """Pairs with |r| above ``limit``."""
    g = _grey(fit)
    shown = _display_names(fit)
    out = []
    for i, a in enumerate(g.names):
        for j in range(i + 1, len(g.names)):
            r = g.correlation[i, j]
            if np.isfinite(r) and abs(r) > limit:
                out.append(f"  r({shown[a]}, {shown[g.names[j]]}) = {r:+.3f}")
    return "\n".join(out) if out else f"  no pair with |r| > {limit}"


def summary(fit: GreyBoxFit | SecondOrderFit, residuals: bool = True) -> str:
    """The whole report a user reads after ``flexlink identify``."""
    g = _grey(fit)
    model = "second-order" if isinstance(fit, SecondOrderFit) else "high-fidelity (grey-box)"
    head = (f"{model} fit of {len(g.recordings)} recording(s): {g.n_data} samples, "
            f"{len(g.names)} free parameter(s), {g.nfev} evaluations, {g.n_simulations} "
            f"simulations, {g.wall_time_s:.2f} s ({g.message})")
    parts = [head, "", parameter_table(fit), "", "correlations:", correlation_text(fit), "",
             fit_table(fit)]
    if g.initial_angles and g.initial_angles_stderr and any(v > 0 for v in g.initial_angles_stderr.values()):
        parts += ["", "initial hub angles (nuisance): " + ", ".join(
            f"{k} {v:+.2e} rad" for k, v in g.initial_angles.items())]
    noise = ", ".join(f"{s} {v:.3g} {UNITS.get(s, '')}" for s, v in g.sigma.items())
    parts += ["", f"residual RMS per signal: {noise}; condition number "
              f"{_num(g.condition_number, 3)}; AIC {g.aic:.1f}, BIC {g.bic:.1f}"]
    if residuals:
        parts += ["", residual_table(fit)]
    if g.warnings:
        parts += ["", "warnings:"] + [f"  - {w}" for w in g.warnings]
    return "\n".join(parts)


def to_json(fit: GreyBoxFit | SecondOrderFit, *, residual_analysis: bool = True,
            bootstrap=None) -> dict:
    """The JSON summary: model, params, stderr, fit [{bag, signal, rmse, nrmse}], and the rest.

    Plain Python types only (arrays as lists, non-finite numbers as None).
    """
    d = fit.as_dict(residual_analysis=residual_analysis)
    d["nrmse_definition"] = "100 * ||y - y_hat|| / ||y - mean(y)|| (fit % = 100 - NRMSE)"
    d["initial_angles"] = dict(_grey(fit).initial_angles)
    if bootstrap is not None:
        d["bootstrap"] = bootstrap.as_dict()
    return _plain(d)


def write_params(fit: GreyBoxFit | SecondOrderFit, path: str | os.PathLike,
                 command: str | None = None) -> Params:
    """Write the identified parameter set (schema of config/testbed.yaml) with provenance in meta.

    Returns the Params written. Non-finite standard errors are stored as null.
    """
    params = fit.params
    if command:
        meta = dict(params.meta)
        ident = dict(meta.get("identification", {}))
        ident["command"] = command
        meta["identification"] = ident
        params = params.replace(meta=_plain(meta))
    else:
        params = params.replace(meta=_plain(dict(params.meta)))
    g = _grey(fit)
    header = (f"identified by flexlink_ros ({'second-order' if isinstance(fit, SecondOrderFit) else 'high-fidelity'} "
              f"fit) from {', '.join(r.name for r in g.recordings)}\n"
              f"free: {', '.join(g.names)}; see meta.identification for standard errors")
    dump_params(params, Path(path), header=header)
    return params

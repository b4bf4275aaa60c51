"""A self-contained HTML page of a diagnosis (plots embedded as base64 PNG).

Units on the page: hub angle in deg, tip deflection in mm, relative figures in percent
(report.json stays SI). Bags are named by their folder name.
"""
from __future__ import annotations

import base64
import html
import io
import math

from pathlib import Path

import numpy as np

#: per signal: (factor from SI, unit shown, name shown)
UNITS = {"theta": (180.0 / math.pi, "deg", "hub angle"), "tip": (1000.0, "mm", "tip")}


def _unit(signal: str) -> tuple[float, str, str]:
    return UNITS.get(signal, (1.0, "SI", signal))


def bag_name(name) -> str:
    """A bag's folder (or file) name, whole: never cut."""
    text = str(name).rstrip("/")
    return Path(text).name or text


def _pct(x) -> str | None:
    """A fraction as a percentage ('+95.8 %'), None stays None."""
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(f):
        return None
    return f"{100 * f:+.1f} %" if round(100 * f, 1) else "0.0 %"  # never "-0.0 %"


def _in_units(rows: list[dict], keys: tuple[str, ...]) -> list[dict]:
    """Rows with a 'signal' field: ``keys`` converted from SI to deg / mm, 'unit' added."""
    out = []
    for r in rows:
        scale, unit, name = _unit(r.get("signal", ""))
        r2 = dict(r)
        for k in keys:
            if isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool):
                r2[k] = scale * r[k]
        r2["unit"] = unit
        r2["signal"] = name
        if "bag" in r2:
            r2["bag"] = bag_name(r2["bag"])
        out.append(r2)
    return out


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=96)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _fmt(v, digits=4) -> str:
    if v is None:
        return "&ndash;"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        return html.escape(str(v))
    if not math.isfinite(f):
        return "&ndash;"
    return f"{f:.{digits}g}"


def _table(rows: list[dict], cols: list[tuple[str, str]]) -> str:
    if not rows:
        return "<p><i>none</i></p>"
    head = "".join(f"<th>{html.escape(t)}</th>" for _, t in cols)
    body = []
    for r in rows:
        cells = []
        for k, _ in cols:
            v = r.get(k)
            if isinstance(v, dict):
                v = ", ".join(f"{a} = {_fmt(b)}" for a, b in v.items())
                cells.append(f"<td>{html.escape(v)}</td>")
            elif isinstance(v, str):
                cells.append(f"<td>{html.escape(v)}</td>")
            else:
                cells.append(f"<td>{_fmt(v)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _plots(report) -> list[tuple[str, str]]:
    """Per bag and signal: measured with the three models, then the three residuals."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    # measured light and thick; each model its own colour and dash, so none hides another
    styles = (("nominal", report.outputs_nominal, dict(color="tab:orange", ls="--", lw=1.8)),
              ("nominal refitted", report.outputs_refitted, dict(color="tab:green", ls="-.",
                                                                 lw=1.8)),
              ("improved", report.outputs_improved, dict(color="tab:blue", ls="-", lw=1.3)))
    out = []
    for i, rec in enumerate(report.recordings):
        t = np.arange(len(rec)) / rec.rate
        sigs = report.signals
        fig, axes = plt.subplots(2 * len(sigs), 1, figsize=(10, 2.9 * 2 * len(sigs)),
                                 sharex=True)
        axes = np.atleast_1d(axes)
        for j, s in enumerate(sigs):
            scale, unit, name = _unit(s)
            y = np.asarray(getattr(rec, s), dtype=float)
            ax = axes[2 * j]
            ax.plot(t, scale * y, color="0.6", lw=2.6, label="measured")
            for label, outputs, style in styles:
                ax.plot(t, scale * np.asarray(outputs[i][s]), label=label, **style)
            ax.set_ylabel(f"{name}, {unit}")
            ax.legend(loc="best", fontsize=9)
            ax = axes[2 * j + 1]
            sd = scale * report.noise[s]
            ax.axhspan(-2 * sd, 2 * sd, color="0.85", zorder=0, label="+-2 sigma noise")
            for label, outputs, style in styles:
                ax.plot(t, scale * (y - np.asarray(outputs[i][s])), label=f"residual, {label}",
                        **{**style, "lw": style["lw"] * 0.8})
            for w in report.mismatch:
                if w["bag"] == rec.name and w["signal"] == s:
                    ax.axvspan(w["t_start"], w["t_end"], color="orange", alpha=0.2, lw=0)
            for w in report.unexplained:
                if w["bag"] == rec.name and w.get("signal", s) == s:
                    ax.axvspan(w["t_start"], w["t_end"], color="purple", alpha=0.2, lw=0)
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{name} residual\n(measured minus model), {unit}")
            ax.legend(loc="best", fontsize=9)
        for ax in axes:
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time, s")
        fig.suptitle(bag_name(rec.name), fontsize=12)
        fig.tight_layout()
        out.append((bag_name(rec.name), _png(fig)))
    return out


_CSS = """body{font-family:sans-serif;max-width:1000px;margin:auto;padding:1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}
td,th{border:1px solid #bbb;padding:2px 6px;text-align:left}th{background:#eee}
.verdict{font-size:1.4em;padding:0.3em 0.6em;display:inline-block;border-radius:4px}
.no_mismatch{background:#d4f4d4}.missing_physics{background:#fde2b8}.unexplained{background:#f4c6c6}
pre{background:#f6f6f6;padding:0.5em;font-size:0.85em;overflow-x:auto}"""


def render_html(report) -> str:
    """The whole report as one HTML string."""
    d = report.to_dict()
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>flexlink diagnosis</title>"
             f"<style>{_CSS}</style></head><body>",
             "<h1>Missing-physics diagnosis</h1>",
             f"<p>Nominal model: <code>{html.escape(str(report.nominal_params.source))}</code>; "
             f"{len(report.recordings)} recording(s): "
             f"{', '.join(html.escape(bag_name(r.name)) for r in report.recordings)}; "
             f"signals {', '.join(_unit(s)[2] for s in report.signals)}; noise (1 sigma) "
             f"{', '.join(f'{_unit(k)[2]} {_unit(k)[0] * v:.3g} {_unit(k)[1]}' for k, v in report.noise.items())}. "
             "Units: deg, mm, percent.</p>",
             f"<p class='verdict {report.verdict}'>verdict: <b>{report.verdict}</b></p>",
             f"<pre>{html.escape(report.summary())}</pre>",
             "<h2>Findings</h2>",
             _table([{**f, "heldout_improvement": _pct(f.get("heldout_improvement"))}
                     for f in d["findings"]],
                    [("effect", "effect"), ("parameters", "parameters (SI)"),
                     ("stderr", "standard errors"), ("delta_bic", "delta BIC"),
                     ("heldout_improvement", "held-out improvement"), ("evidence", "evidence")]),
             "<h2>Parameter changes</h2>",
             _table([{**c, "relative_change": _pct(c.get("relative_change"))}
                     for c in d["parameter_changes"]],
                    [("name", "parameter"), ("nominal", "nominal (SI)"),
                     ("fitted", "fitted (SI)"), ("stderr", "stderr"),
                     ("relative_change", "relative change"), ("significant", "significant")]),
             "<h2>Where the nominal model disagrees</h2>",
             f"<p>{html.escape(report.mismatch_regime or 'nowhere significant')}</p>",
             _table(_in_units(d["mismatch"], ()), [("bag", "bag"), ("signal", "signal"),
                                                   ("t_start", "from s"),
                                    ("t_end", "to s"), ("rms_z", "RMS / noise"),
                                    ("regime", "regime"), ("significance", "test")]),
             "<h2>Unexplained</h2>",
             _table([{**u, "bag": bag_name(u.get("bag", ""))} for u in d["unexplained"]],
                    [("bag", "bag"), ("t_start", "from s"), ("t_end", "to s"),
                                       ("description", "description")]),
             "<h2>Fit per bag and signal</h2>"]
    fits = []
    for a, b, c in zip(d["nominal"]["fit"], d["refitted"]["fit"], d["improved"]["fit"]):
        fits.append({"bag": a["bag"], "signal": a["signal"], "rmse_nominal": a["rmse"],
                     "nrmse_nominal": a["nrmse"], "rmse_refitted": b["rmse"],
                     "nrmse_refitted": b["nrmse"], "rmse_improved": c["rmse"],
                     "nrmse_improved": c["nrmse"]})
    fits = _in_units(fits, ("rmse_nominal", "rmse_refitted", "rmse_improved"))
    parts.append(_table(fits, [("bag", "bag"), ("signal", "signal"), ("unit", "RMSE unit"),
                               ("rmse_nominal", "RMSE nominal"), ("nrmse_nominal", "NRMSE % nominal"),
                               ("rmse_refitted", "RMSE refitted"),
                               ("nrmse_refitted", "NRMSE % refitted"),
                               ("rmse_improved", "RMSE improved"),
                               ("nrmse_improved", "NRMSE % improved")]))
    parts.append("<h3>Held-out samples</h3>")
    parts.append(_table(_in_units(d["heldout"], ("rmse_before", "rmse_after")),
                        [("bag", "bag"), ("signal", "signal"), ("unit", "RMSE unit"),
                         ("n", "samples"),
                                       ("rmse_before", "RMSE before"), ("rmse_after", "RMSE after"),
                                       ("nrmse_before", "NRMSE % before"),
                                       ("nrmse_after", "NRMSE % after")]))
    parts.append("<h3>Residual whiteness (Ljung-Box, 20 lags)</h3>")
    wrows = []
    for a, b in zip(d["whiteness"]["before"], d["whiteness"]["after"]):
        wrows.append({"bag": bag_name(a["bag"]), "signal": _unit(a["signal"])[2],
                      "ms_before": a["mean_square_z"],
                      "p_before": a["ljung_box_p"], "ms_after": b["mean_square_z"],
                      "p_after": b["ljung_box_p"]})
    parts.append(_table(wrows, [("bag", "bag"), ("signal", "signal"),
                                ("ms_before", "mean (r/sigma)^2 before"), ("p_before", "p before"),
                                ("ms_after", "mean (r/sigma)^2 after"), ("p_after", "p after")]))
    parts.append("<h2>Plots</h2><p>Per bag: each signal measured (grey) with the nominal, "
                 "the refitted nominal and the improved model, then the three residuals "
                 "(measured minus model). Shaded orange: windows where the refitted nominal "
                 "model disagrees; purple: what remains unexplained; grey band: +-2 sigma of "
                 "the noise.</p>")
    try:
        for name, png in _plots(report):
            parts.append(f"<h3>{html.escape(name)}</h3><img alt='{html.escape(name)}' "
                         f"style='max-width:100%' src='data:image/png;base64,{png}'/>")
    except ImportError:  # pragma: no cover - matplotlib missing
        parts.append("<p><i>matplotlib is not installed: no plots</i></p>")
    parts.append("<h2>Candidates</h2>")
    parts.append(_table([{**c, "heldout_improvement": _pct(c.get("heldout_improvement"))}
                         for c in d["candidates"]], [("round", "round"), ("effect", "effect"),
                                          ("applicable", "applicable"), ("reason", "why not"),
                                          ("screened_delta_bic", "screened delta BIC"),
                                          ("delta_bic", "refit delta BIC"),
                                          ("heldout_improvement", "held-out"),
                                          ("accepted", "accepted")]))
    parts.append("</body></html>")
    return "\n".join(parts)

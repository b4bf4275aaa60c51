"""PNG figures of a fit: measured vs simulated with residuals, and the residual analysis.

matplotlib is imported lazily with the Agg backend (no display needed, nothing imported when
no plot is asked for).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .grey_box import GreyBoxFit
from .second_order import SecondOrderFit

LABELS = {"theta": ("hub angle", "rad"), "tip": ("tip deflection", "m"),
          "theta_dot": ("hub rate", "rad/s")}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _slug(name: str) -> str:
    base = Path(str(name).rstrip("/")).name or "recording"
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", base)[:60]


def plot_fit(fit: GreyBoxFit | SecondOrderFit, out_dir: str | Path, prefix: str = "identify",
             max_lag: int = 25, confidence: float = 0.99) -> list[Path]:
    """Write, per recording, ``<prefix>_<k>_<name>_fit.png`` and ``..._resid.png``.

    The fit figure shows each fitted signal measured (dots) and simulated (line) over the
    command, with the residual below; the residual figure shows its autocorrelation and its
    cross-correlation with the input, with the confidence bands.

    Returns
    -------
    list of Path
        The files written.
    """
    g = fit.grey_box if isinstance(fit, SecondOrderFit) else fit
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    analyses = g.residual_analysis(max_lag=max_lag, confidence=confidence)
    k_ra = 0
    for k, (rec, sim, res, mask, sigs) in enumerate(zip(g.recordings, g.simulated, g.residuals,
                                                        g.masks, g.signals)):
        t = rec.t - rec.t[0]
        fig, axes = plt.subplots(2 * len(sigs), 1, figsize=(8, 2.6 * 2 * len(sigs)), sharex=True,
                                 gridspec_kw={"height_ratios": [2, 1] * len(sigs)})
        axes = np.atleast_1d(axes)
        for j, s in enumerate(sigs):
            label, unit = LABELS.get(s, (s, ""))
            y = getattr(rec, s)
            y_hat = getattr(sim, s)
            ax = axes[2 * j]
            ax.plot(t, y, ".", ms=2.5, color="0.35", label="measured")
            ax.plot(t, y_hat, "-", lw=1.2, color="C0", label="simulated")
            if s == "theta":
                ax.plot(t, rec.theta_c, "--", lw=0.8, color="C2", label="command theta_c")
            q = next(q for q in g.fit if q.bag == rec.name and q.signal == s)
            ax.set_ylabel(f"{label} ({unit})")
            ax.set_title(f"{_slug(rec.name)}: {label}, RMSE {q.rmse:.3g} {unit}, "
                         f"NRMSE {q.nrmse:.2f} %", fontsize=9)
            ax.legend(fontsize=7, loc="best")
            ax.grid(alpha=0.3)
            ax = axes[2 * j + 1]
            ax.plot(t, np.where(mask, res[s], np.nan), "-", lw=0.8, color="C3")
            ax.axhline(0.0, color="0.5", lw=0.6)
            ax.set_ylabel(f"residual ({unit})")
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("t (s)")
        fig.tight_layout()
        path = out_dir / f"{prefix}_{k}_{_slug(rec.name)}_fit.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

        fig, axes = plt.subplots(len(sigs), 2, figsize=(10, 2.8 * len(sigs)), squeeze=False)
        for j, s in enumerate(sigs):
            a = analyses[k_ra]
            k_ra += 1
            ax = axes[j, 0]
            ax.stem(a.lags, a.autocorrelation, basefmt=" ")
            ax.axhspan(-a.autocorr_band, a.autocorr_band, color="C0", alpha=0.15)
            ax.set_title(f"{s}: autocorrelation (Ljung-Box p = {a.ljung_box_p:.3g}, "
                         f"{'white' if a.white else 'not white'})", fontsize=9)
            ax.set_xlabel("lag (samples)")
            ax = axes[j, 1]
            if np.all(np.isfinite(a.cross_correlation)):
                ax.stem(a.cross_lags, a.cross_correlation, basefmt=" ")
                ax.axhspan(-a.cross_band, a.cross_band, color="C0", alpha=0.15)
            ax.set_title(f"{s}: cross-correlation with {a.input_name} "
                         f"({'independent' if a.independent else 'correlated'})", fontsize=9)
            ax.set_xlabel("lag (samples, > 0: input leads)")
        fig.suptitle(f"{_slug(rec.name)}: residual analysis, {100 * confidence:g} % bands",
                     fontsize=10)
        fig.tight_layout()
        path = out_dir / f"{prefix}_{k}_{_slug(rec.name)}_resid.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def plot_iteration(result, path: str | Path) -> Path:
    """Residual vibration and parameter change per round of :func:`iterate` (one PNG)."""
    plt = _pyplot()
    rounds = [r.round for r in result.rounds]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    tip = [r.vibration(result.metric_source) * 1000 for r in result.rounds]
    rms = [r.measured.get("residual_tip_rms_m", np.nan) * 1000 for r in result.rounds]
    pred = [r.predicted["residual_tip_max_m"] * 1000 for r in result.rounds]
    axes[0].semilogy(rounds, tip, "o-", label=f"played: max |tip| ({result.metric_source} state)")
    axes[0].semilogy(rounds, pred, "s--", label="predicted by the design's model")
    axes[0].semilogy(rounds, rms, "^:", label="played: RMS of the measured tip")
    axes[0].set_xlabel("round")
    axes[0].set_ylabel("residual tip vibration (mm)")
    axes[0].legend(fontsize=8)
    axes[0].grid(alpha=0.3, which="both")
    exact = False
    if result.truth:
        # a log axis has no zero: an exactly right value (e.g. a free parameter that started at
        # the truth) is drawn as a triangle on the bottom edge, not as a tiny error
        bottom = axes[1].get_xaxis_transform()
        for name in result.rounds[0].values:
            err = np.array([abs(r.values[name] / result.truth[name] - 1) * 100
                            for r in result.rounds])
            line, = axes[1].semilogy(rounds, np.where(err > 0, err, np.nan), "o-", label=name)
            zero = [k for k, e in zip(rounds, err) if e == 0]
            if zero:
                exact = True
                axes[1].plot(zero, [0.0] * len(zero), "v", color=line.get_color(), ms=7,
                             transform=bottom, clip_on=False)
        axes[1].set_ylabel("model error vs the plant (%)")
        axes[1].legend(fontsize=7)
        if exact:
            axes[1].set_title("triangles on the axis: exactly the plant's value (0 %)", fontsize=8)
    else:
        axes[1].text(0.5, 0.5, "no true parameters known:\nmodel error not shown",
                     ha="center", va="center", transform=axes[1].transAxes)
    axes[1].set_xlabel("round")
    axes[1].grid(alpha=0.3, which="both")
    for ax in axes:
        ax.set_xticks(rounds)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

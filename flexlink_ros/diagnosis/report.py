"""The diagnosis report: report.json (fields users and tests rely on), a short text summary.

report.json::

    {"verdict": "missing_physics" | "no_mismatch" | "unexplained",
     "nominal": {"params": {...}, "fit": [{"bag", "signal", "rmse", "nrmse"}]},
     "refitted": {"params": {...}, "fit": [...]},            # nominal structure, refitted
     "parameter_changes": [{"name", "nominal", "fitted", "stderr", "significant", ...}],
     "mismatch": [{"bag", "t_start", "t_end", "signal", "regime", ...}],
     "findings": [{"effect", "parameters", "stderr", "evidence", "delta_bic",
                   "heldout_improvement"}],
     "improved": {"params_file", "params", "fit": [...]},
     "heldout": [{"bag", "signal", "rmse_before", "rmse_after", ...}],
     "whiteness": {"before": [...], "after": [...]},
     "unexplained": [{"bag", "t_start", "t_end", "description"}],
     "notes": ["structure within what the fitted model with noise in the loop leaves"],
     "loop_noise": {"theta", "theta_dot", "tip"},     # sensor noise of the null, SI
     "null": {"replicas", "alpha", "rounds": [{"round", "threshold", ...}],
              "structure": [{"bag", "signal", "mean_square", "mean_square_p", ...}]},
     "candidates": [{"effect", "round", "applicable", "screened_delta_bic", "delta_bic",
                     "heldout_improvement", "accepted", ...}],
     ...}

NRMSE is in percent, 100 ||y - y_hat|| / ||y - mean(y)|| (identification's definition).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path


from ..jsonsafe import plain as _plain
from ..params import Params
from ..recording import Recording


@dataclass
class CandidateResult:
    """One candidate in one round of the forward selection."""

    name: str
    round: int
    applicable: bool = True
    reason: str = ""
    screened_delta_bic: float | None = None
    best_probe: dict | None = None
    refit: bool = False
    delta_bic: float | None = None
    heldout_improvement: float | None = None
    parameters: dict = field(default_factory=dict)
    accepted: bool = False
    explained_share: float | None = None

    def as_dict(self) -> dict:
        return {"effect": self.name, "round": self.round, "applicable": self.applicable,
                "reason": self.reason, "screened_delta_bic": self.screened_delta_bic,
                "screen_probe": self.best_probe, "refit": self.refit,
                "delta_bic": self.delta_bic, "heldout_improvement": self.heldout_improvement,
                "explained_share": self.explained_share, "parameters": self.parameters,
                "accepted": self.accepted}


@dataclass
class DiagnosisReport:
    """Everything the diagnosis found (see the module docstring for report.json)."""

    verdict: str
    nominal_params: Params
    refitted_params: Params
    improved_params: Params
    signals: list[str]
    noise: dict[str, float]
    lattice: dict | None
    fit_nominal: list[dict]
    fit_refitted: list[dict]
    fit_improved: list[dict]
    heldout: list[dict]
    parameter_changes: list[dict]
    mismatch: list[dict]
    mismatch_regime: str
    findings: list[dict]
    unexplained: list[dict]
    candidates: list[CandidateResult]
    whiteness_before: list[dict]
    whiteness_after: list[dict]
    correlations_before: dict[str, float]
    recordings: list[Recording]
    outputs_nominal: list[dict]
    outputs_refitted: list[dict]
    outputs_improved: list[dict]
    residuals_refitted: list[dict]
    residuals_improved: list[dict]
    after_windows: list[dict]
    selection: list[dict]
    heldout_scheme: dict
    wall_time_s: float
    simulations: int
    params_file: str | None = None
    extra: dict = field(default_factory=dict)   # more top-level report.json entries
    notes: list[str] = field(default_factory=list)   # structure within the null (not a verdict)
    loop_noise: dict = field(default_factory=dict)   # sensor noise put into the null's loop
    null: dict = field(default_factory=dict)         # the calibration: thresholds, p-values

    # -- JSON ----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The report.json content (plain types; NaN and inf become null)."""
        return _plain({
            "verdict": self.verdict,
            "nominal": {"params": self.nominal_params.to_dict(), "source": self.nominal_params.source,
                        "fit": self.fit_nominal},
            "refitted": {"params": self.refitted_params.to_dict(), "fit": self.fit_refitted},
            "parameter_changes": self.parameter_changes,
            "mismatch": self.mismatch,
            "mismatch_regime": self.mismatch_regime,
            "findings": self.findings,
            "improved": {"params_file": self.params_file or "", "params":
                         self.improved_params.to_dict(), "fit": self.fit_improved},
            "heldout": self.heldout,
            "heldout_scheme": self.heldout_scheme,
            "whiteness": {"before": self.whiteness_before, "after": self.whiteness_after},
            "unexplained": self.unexplained,
            "candidates": [c.as_dict() for c in self.candidates],
            "selection": self.selection,
            "noise": self.noise,
            "encoder_lattice": self.lattice,
            "signals": self.signals,
            "regressor_correlations": self.correlations_before,
            "recordings": [{"bag": r.name, "samples": len(r), "duration_s": r.duration,
                            "tip": r.tip is not None} for r in self.recordings],
            "wall_time_s": self.wall_time_s,
            "simulations": self.simulations,
            "notes": self.notes,
            "loop_noise": self.loop_noise,
            "null": self.null,
            **self.extra,
        })

    def write_json(self, path: str | Path) -> None:
        """Kept for compatibility: the command line's writer (cli.diagnose.write_report_json)."""
        from ..cli.diagnose import write_report_json
        write_report_json(self, path)

    def write_html(self, path: str | Path) -> None:
        """Kept for compatibility: the command line's writer (cli.diagnose.write_report_html)."""
        from ..cli.diagnose import write_report_html
        write_report_html(self, path)

    # -- text ----------------------------------------------------------------------------
    def summary(self) -> str:
        """A short human summary: verdict, where, what, before/after fit."""
        lines = [f"verdict: {self.verdict}"]
        sig = [c for c in self.parameter_changes if c.get("significant")]
        if sig:
            lines.append("parameter changes (refit, not missing physics):")
            for c in sig:
                lines.append(f"  {c['name']}: {c['nominal']:.5g} -> {c['fitted']:.5g} "
                             f"+- {c['stderr']:.2g} ({100 * c['relative_change']:+.1f} %)")
        if self.mismatch:
            lines.append(f"where: {len(self.mismatch)} window(s), mostly {self.mismatch_regime}")
            for w in self.mismatch[:6]:
                lines.append(f"  {Path(str(w['bag'])).name} {w['signal']} "
                             f"{w['t_start']:.2f}-{w['t_end']:.2f} s: {w['regime']}")
            if len(self.mismatch) > 6:
                lines.append(f"  ... {len(self.mismatch) - 6} more")
        for f in self.findings:
            ps = ", ".join(f"{k} = {v:.4g}" + (f" +- {f['stderr'][k]:.2g}"
                                              if f["stderr"].get(k) is not None and
                                              math.isfinite(f["stderr"][k]) else "")
                           for k, v in f["parameters"].items())
            ho = f["heldout_improvement"]
            lines.append(f"found: {f['effect']} ({ps}); delta BIC {f['delta_bic']:+.0f}, held-out "
                         f"{'n/a' if ho is None or not math.isfinite(ho) else f'{100 * ho:+.1f} %'}")
        for u in self.unexplained[:6]:
            lines.append(f"unexplained: {Path(str(u['bag'])).name} "
                         f"{u['t_start']:.2f}-{u['t_end']:.2f} s: "
                         f"{u['description']}")
        for n in self.notes[:4]:
            lines.append(f"note: {n}")
        from .html import UNITS, bag_name  # deg and mm, whole bag names, as on the page
        rows = list(zip(self.fit_nominal, self.fit_refitted, self.fit_improved))
        width = max([len(bag_name(a["bag"])) for a, _, _ in rows] + [4])

        def cell(fit: dict) -> str:
            scale, unit, _ = UNITS.get(fit["signal"], (1.0, "", ""))
            return f"{scale * fit['rmse']:8.3f} {unit:<3} {fit['nrmse']:6.2f} %"

        lines.append(f"  {'fit: RMSE, NRMSE':<{width + 6}}{'nominal':>21}  {'refitted':>21}  "
                     f"{'improved':>21}")
        for a, b, c in rows:
            lines.append(f"  {bag_name(a['bag']):<{width}} {a['signal']:<5} {cell(a)}  "
                         f"{cell(b)}  {cell(c)}")
        if self.heldout:
            lines.append("held-out RMSE   before -> after")
            for h in self.heldout:
                scale, unit, _ = UNITS.get(h["signal"], (1.0, "", ""))
                lines.append(f"  {bag_name(h['bag']):<{width}} {h['signal']:<5} "
                             f"{scale * h['rmse_before']:8.3f} -> {scale * h['rmse_after']:8.3f} "
                             f"{unit}")
        if self.params_file:
            lines.append(f"improved model: {self.params_file}")
        lines.append(f"({self.simulations} simulations, {self.wall_time_s:.1f} s)")
        return "\n".join(lines)

"""report.html and its PNG plots for the main job."""
from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from ..params import Params


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _t(rec) -> np.ndarray:
    return rec.t - rec.t[0]


def plot_step(path: Path, rec, so) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    t = _t(rec)
    sim = so.simulated[0]
    ax[0].plot(t, np.degrees(rec.theta_c), "k--", lw=1, label="theta_c")
    ax[0].plot(t, np.degrees(rec.theta), label="measured theta (bag)")
    ax[0].plot(sim.t, np.degrees(sim.theta), label=f"second-order fit (wn {so.wn:.3f}, "
               f"zeta {so.zeta:.3f})")
    ax[0].set_ylabel("hub angle, deg")
    ax[0].legend(fontsize=8)
    ax[0].set_title("2. 90 deg step and its second-order fit")
    if rec.tip is not None:
        ax[1].plot(t, rec.tip * 1000, label="measured tip deflection")
    ax[1].set_ylabel("tip, mm")
    ax[1].set_xlabel("t, s")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_designs(path: Path, runs: list[tuple[str, object]], target: float, band: float) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for name, rec in runs:
        t = _t(rec)
        line, = ax[0].plot(t, np.degrees(rec.theta), label=f"{name}: measured theta")
        ax[0].plot(t, np.degrees(rec.theta_c), "--", color=line.get_color(), lw=1,
                   label=f"{name}: theta_c")
        ax[1].plot(t, np.degrees(target - rec.theta), color=line.get_color(), label=name)
        if rec.tip is not None:
            ax[2].plot(t, rec.tip * 1000, color=line.get_color(), label=name)
    ax[0].set_ylabel("hub angle, deg")
    ax[0].legend(fontsize=8)
    ax[0].set_title("3./5. optimized slews played through the ROS graph (recorded)")
    ax[1].axhspan(-math.degrees(band), math.degrees(band), color="0.9",
                  label=f"stiction band +-{math.degrees(band):.2f} deg")
    ax[1].set_ylim(-3 * math.degrees(band), 3 * math.degrees(band))
    ax[1].set_ylabel("target - theta, deg")
    ax[1].legend(fontsize=8)
    ax[2].set_ylabel("tip deflection, mm")
    ax[2].set_xlabel("t, s")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_predicted(path: Path, rec, predicted) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    t = _t(rec)
    ax[0].plot(t, np.degrees(rec.theta), label="measured (bag)")
    ax[0].plot(predicted.t, np.degrees(predicted.theta), "--", label="predicted (identified model)")
    ax[0].set_ylabel("hub angle, deg")
    ax[0].legend(fontsize=8)
    ax[0].set_title("5. high-fidelity run: measured vs predicted")
    if rec.tip is not None:
        ax[1].plot(t, rec.tip * 1000, label="measured (bag)")
    ax[1].plot(predicted.t, predicted.tip * 1000, "--", label="predicted")
    ax[1].set_ylabel("tip deflection, mm")
    ax[1].set_xlabel("t, s")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _row(*cells) -> str:
    return "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>"


def _tip(d: dict) -> str:
    if not d:
        return "-"
    true = d.get("residual_tip_true_m")
    return (f"{d['residual_tip_max_m'] * 1000:.2f} mm / "
            + (f"{true * 1000:.2f} mm" if true is not None else "-"))


def paper_table(summary: dict) -> list[tuple[str, str, str]]:
    """(figure, paper, this run) rows."""
    sf = summary.get("step_fit", {})
    so = summary.get("second_order_design", {})
    hf = summary.get("high_fidelity_design", {})
    dg = summary.get("diagnosis", {})
    deg = lambda r: f"{math.degrees(r):+.3f} deg"  # noqa: E731
    rows = [
        ("second-order fit of the 90 deg step: wn", "4.147 rad/s", f"{sf.get('wn', float('nan')):.4f} rad/s"),
        ("second-order fit of the 90 deg step: zeta", "0.145", f"{sf.get('zeta', float('nan')):.4f}"),
        ("second-order design: final error", "stops short (friction)",
         deg(so["final_error_rad"]) if so else "-"),
        ("second-order design: residual tip vibration (measured / true)", "rings", _tip(so)),
        ("missing physics", "Coulomb friction", ", ".join(dg.get("effects", [])) or dg.get("verdict", "-")),
        ("high-fidelity design: final error", "inside the stiction band",
         f"{deg(hf['final_error_rad'])} (band +-{math.degrees(hf['stiction_band_rad']):.2f} deg)" if hf else "-"),
        ("high-fidelity design: residual tip vibration (measured / true)", "small", _tip(hf)),
    ]
    rb = summary.get("robust_design")
    if rb:  # `flexlink demo --robust`
        rows += [("robust design: final error", "-", deg(rb["final_error_rad"])),
                 ("robust design: residual tip vibration (measured / true)", "-", _tip(rb))]
    return rows


def write_report(out: Path, summary: dict, state: dict, base: Params, plant: Params) -> dict:
    """Write the PNGs and report.html; returns their paths."""
    band = plant.actuator.coulomb / plant.servo.kp
    paths = {"step_png": out / "step.png", "designs_png": out / "designs.png",
             "predicted_png": out / "predicted.png", "html": out / "report.html"}
    plot_step(paths["step_png"], state["rec_step"], state["so"])
    plot_designs(paths["designs_png"], [("second-order design", state["rec_so"]),
                                        ("high-fidelity design", state["rec_hf"])],
                 summary["target_rad"], band)
    plot_predicted(paths["predicted_png"], state["rec_hf"], state["predicted_hf"])
    diag = state["diagnosis"]
    steps = "".join(_row(s["number"], s["name"], "ok" if s["ok"] else "FAILED", f"{s['seconds']:.1f} s")
                    for s in summary.get("steps", []))
    paper = "".join(_row(*r) for r in paper_table(summary))
    findings = "".join(_row(f["effect"], ", ".join(f"{k} = {v:.4g} +- {f['stderr'].get(k, float('nan')):.2g}"
                                                   for k, v in f["parameters"].items()),
                            f.get("evidence", ""))
                       for f in diag.findings) or _row("none", "", "")
    hf = state["hf"]
    ident = "".join(_row(n, f"{hf.values[n]:.6g}", f"{hf.stderr.get(n, float('nan')):.2g}",
                         f"{plant.get(n):.6g}") for n in hf.names)
    bags = "".join(f"<li><code>{html.escape(b)}</code></li>" for b in summary["bags"])
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>flexlink_ros main job</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:2px 8px}}</style></head><body>
<h1>flexlink_ros: the paper's workflow on the simulated testbed</h1>
<p>Output folder <code>{html.escape(summary['output'])}</code>. Every run went through the ROS 2
graph in lockstep (plant, servo, player, recorder; loopback-only discovery) and was recorded to a bag.</p>
<h2>Steps</h2><table><tr><th>#</th><th>step</th><th>status</th><th>time</th></tr>{steps}</table>
<h2>The paper's figures vs this run</h2><table><tr><th>figure</th><th>paper</th><th>this run</th></tr>{paper}</table>
<h2>2. Step and second-order fit</h2><img src="step.png" alt="step">
<h2>3. and 5. Optimized slews (commands, measured responses, tip deflection)</h2><img src="designs.png" alt="designs">
<h2>4. Diagnosis against the friction-free model: verdict <b>{html.escape(diag.verdict)}</b></h2>
<table><tr><th>effect</th><th>fitted parameters</th><th>evidence</th></tr>{findings}</table>
<p>Full diagnosis report: <a href="diagnosis/report.html">diagnosis/report.html</a> (report.json beside it).</p>
<h2>5. High-fidelity identification (free parameters vs the plant's true values)</h2>
<table><tr><th>parameter</th><th>estimate</th><th>stderr</th><th>plant (true)</th></tr>{ident}</table>
<img src="predicted.png" alt="predicted">
<h2>Bags</h2><ul>{bags}</ul>
</body></html>
"""
    paths["html"].write_text(page)
    return paths

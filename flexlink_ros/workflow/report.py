"""report.html and its plots for the main job: the workflow's story in the order it ran.

Units on the page: hub angles in deg, tip deflection in mm, torque in N m, relative figures in
percent (the bags and summary.json stay SI: rad, m). Every plot is drawn 10 in wide at 96 dpi,
the width of the page, so its text is read at the size it was drawn.
"""
from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from ..params import Params

DPI = 96
WIDTH_IN = 10.0
ANIMATION_SCALE = 10.0   # the link's deflection is drawn this many times larger
ANIMATION_FPS = 12.5     # every 4th servo tick at 50 Hz
ANIMATION_DPI = 72       # 720 px wide
# measured: light and thick, so a model drawn over it in a dark dashed line stays visible
MEASURED = dict(color="0.55", lw=2.4, label="measured (bag)")
COLORS = {"second_order": "tab:orange", "high_fidelity": "tab:blue"}
LABELS = {"second_order": "second-order design", "high_fidelity": "high-fidelity design"}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    plt.rcParams.update({"font.size": 10, "legend.fontsize": 9, "axes.titlesize": 11})
    return plt


def _t(rec) -> np.ndarray:
    return rec.t - rec.t[0]


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=DPI)
    import matplotlib.pyplot as plt
    plt.close(fig)


def _true_tip(rec, phi_L: float) -> np.ndarray | None:
    """Tip deflection from the plant's true state (plant/state topic), m; None if not recorded."""
    true = rec.meta.get("true_state") or {}
    if "q" not in true or len(true["q"]) != len(rec):
        return None
    return phi_L * np.asarray(true["q"], dtype=float)


def _on_grid(sim, t: np.ndarray, name: str) -> np.ndarray | None:
    """A simulated signal at the recording's ticks (the simulation starts at t = 0)."""
    y = getattr(sim, name, None)
    if y is None:
        return None
    y = np.asarray(y, dtype=float)
    if y.shape != np.shape(sim.t):
        return None
    return np.interp(t, np.asarray(sim.t) - sim.t[0], y)


def tip_spectrum(t: np.ndarray, tip: np.ndarray, t_from: float) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum of the tip deflection after ``t_from``: (Hz, same unit as ``tip``).

    Mean removed, Hann window (amplitude corrected by its mean 1/2), zero-padded 8x for a
    smooth curve; a sinusoid of amplitude A shows a peak of height ~A.
    """
    y = np.asarray(tip[t >= t_from - 1e-9], dtype=float)
    if y.size < 8:
        return np.zeros(1), np.zeros(1)
    y = y - y.mean()
    w = np.hanning(y.size)
    n = 8 * y.size
    dt = float(np.median(np.diff(t)))
    amp = 2.0 * np.abs(np.fft.rfft(y * w, n)) / w.sum()
    return np.fft.rfftfreq(n, dt), amp


# -- figures ------------------------------------------------------------------------------
def plot_step(path: Path, rec, so) -> None:
    """Step 2: the recorded step, its second-order fit and the fit's residual."""
    plt = _pyplot()
    fig, ax = plt.subplots(3, 1, figsize=(WIDTH_IN, 7.5), sharex=True)
    t = _t(rec)
    fit = _on_grid(so.simulated[0], t, "theta")
    ax[0].plot(t, np.degrees(rec.theta), **MEASURED)
    ax[0].plot(t, np.degrees(rec.theta_c), "k:", lw=1.2, label="command theta_c")
    ax[0].plot(t, np.degrees(fit), color="tab:red", ls="--", lw=1.6,
               label=f"second-order fit (wn {so.wn:.3f} rad/s, zeta {so.zeta:.3f})")
    ax[0].set_ylabel("hub angle, deg")
    ax[0].legend(loc="lower right")
    ax[0].set_title("Step 2: the 90 deg step (recorded through the graph) and its second-order fit")
    ax[1].plot(t, np.degrees(rec.theta - fit), color="tab:red", lw=1.2)
    ax[1].axhline(0.0, color="k", lw=0.6)
    ax[1].set_ylabel("residual (measured\nminus fit), deg")
    if rec.tip is not None:
        ax[2].plot(t, rec.tip * 1000, color="tab:blue", lw=1.2,
                   label="measured tip deflection (the fit has no link)")
        ax[2].legend(loc="upper right")
    ax[2].set_ylabel("tip, mm")
    ax[2].set_xlabel("time, s")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def plot_design(path: Path, key: str, rec, model, model_name: str, tf: float, phi_L: float,
                modes_hz: dict[str, float]) -> dict:
    """Steps 3 and 5: one design's command, response, torque, tip, residual and tip spectrum.

    ``model`` is the simulation of the recorded command with the design's own model; the
    residual is measured minus that model. Returns the RMS residuals (deg, mm) and the peak of
    the tip spectrum (Hz, mm).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(3, 2, figsize=(WIDTH_IN, 8.4))
    t = _t(rec)
    color = COLORS[key]
    th_model = _on_grid(model, t, "theta")
    tau_model = _on_grid(model, t, "tau")
    tip_model = _on_grid(model, t, "tip")
    has_link = tip_model is not None and np.any(tip_model != 0.0)
    true_tip = _true_tip(rec, phi_L)

    a = ax[0, 0]
    a.plot(t, np.degrees(rec.theta), **MEASURED)
    a.plot(t, np.degrees(rec.theta_c), "k:", lw=1.2, label="command theta_c")
    a.plot(t, np.degrees(th_model), color=color, ls="--", lw=1.6, label=model_name)
    a.set_ylabel("hub angle, deg")
    a.set_title("command and response")
    a.legend(loc="lower right")

    a = ax[0, 1]
    a.plot(t, rec.tau, **MEASURED)
    has_torque = tau_model is not None and np.any(tau_model != 0.0)
    if has_torque:
        a.plot(t, tau_model, color=color, ls="--", lw=1.6, label=model_name)
    a.set_ylabel("torque, N m")
    a.set_title("servo torque" + ("" if has_torque else f" (the {model_name} has none)"))
    a.legend(loc="upper right")

    a = ax[1, 0]
    if rec.tip is not None:
        a.plot(t, rec.tip * 1000, **MEASURED)
    if true_tip is not None:
        a.plot(t, true_tip * 1000, color="k", lw=0.9, label="true (plant state)")
    if has_link:
        a.plot(t, tip_model * 1000, color=color, ls="--", lw=1.6, label=model_name)
    a.axvline(tf, color="k", lw=0.6, ls="-.")
    a.set_ylabel("tip deflection, mm")
    a.set_title("tip deflection (dash-dot: end of the slew)")
    a.legend(loc="upper right")

    a = ax[1, 1]
    r_hub = rec.theta - th_model
    a.plot(t, np.degrees(r_hub), color=color, lw=1.2)
    a.axhline(0.0, color="k", lw=0.6)
    a.set_ylabel("hub residual, deg")
    a.set_title(f"residual: measured minus {model_name}")

    a = ax[2, 0]
    tip_meas = rec.tip if rec.tip is not None else np.zeros_like(t)
    r_tip = tip_meas - (tip_model if has_link else 0.0)
    a.plot(t, r_tip * 1000, color=color, lw=1.2)
    a.axhline(0.0, color="k", lw=0.6)
    a.set_ylabel("tip residual, mm")
    a.set_xlabel("time, s")
    a.set_title("tip residual" + ("" if has_link else " (the model has no link: = measured)"))

    a = ax[2, 1]
    f, amp = tip_spectrum(t, tip_meas, tf)
    a.plot(f, amp * 1000, color=color, lw=1.4, label="measured tip after the slew")
    if true_tip is not None:
        f2, amp2 = tip_spectrum(t, true_tip, tf)
        a.plot(f2, amp2 * 1000, color="k", lw=0.9, label="true tip after the slew")
    for (label, hz), ls in zip(modes_hz.items(), (":", "--")):
        a.axvline(hz, color="k", ls=ls, lw=1.0, label=f"{label} {hz:.2f} Hz")
    a.set_xlim(0, 6)
    a.set_xlabel("frequency, Hz")
    a.set_ylabel("amplitude, mm")
    a.set_title("tip spectrum after the slew")
    a.legend(loc="upper right", fontsize=8)
    for a in ax.flat:
        a.grid(alpha=0.3)
    for a in ax[:2, 0]:
        a.set_xlabel("time, s")
    ax[0, 1].set_xlabel("time, s")
    ax[1, 1].set_xlabel("time, s")
    fig.suptitle(f"{LABELS[key]}: played through the ROS graph and recorded", fontsize=12)
    fig.tight_layout()
    _save(fig, path)
    band = (f >= 0.5) & (f <= 6.0)
    k = int(np.argmax(amp * band)) if np.any(band) else 0
    return {"rms_residual_hub_deg": float(np.degrees(np.sqrt(np.mean(r_hub ** 2)))),
            "rms_residual_tip_mm": float(1000 * np.sqrt(np.mean(r_tip ** 2))),
            "tip_spectrum_peak_hz": float(f[k]), "tip_spectrum_peak_mm": float(1000 * amp[k])}


def plot_robustness(path: Path, curves: dict) -> None:
    """Residual tip vibration of each design's command vs the error of the flexible frequency."""
    plt = _pyplot()
    fig, ax = plt.subplots(1, 1, figsize=(WIDTH_IN, 4.2))
    for key, c in curves.items():
        ax.plot(100 * c.errors, 1000 * c.residual_tip_max_m, "o-", color=COLORS[key], lw=1.6,
                label=LABELS[key])
    ax.axvline(0.0, color="k", lw=0.6)
    ax.set_yscale("log")
    ax.set_xlabel("error of the plant's flexible frequency (the design assumed 0), percent")
    ax.set_ylabel("residual tip vibration\n(max after the slew), mm")
    ax.set_title("Robustness: each design's command played on plants with a stiffer or softer "
                 "link (noise-free)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper center")
    fig.tight_layout()
    _save(fig, path)


def plot_diagnosis(path: Path, report) -> list[dict]:
    """Step 4: residuals before (the friction-free nominal) and after (the improved model).

    Returns the RMS residual per bag and signal, before and after (deg, mm).
    """
    plt = _pyplot()
    sigs = list(report.signals)
    recs = list(report.recordings)
    fig, ax = plt.subplots(len(recs), len(sigs), figsize=(WIDTH_IN, 3.0 * len(recs) + 0.6),
                           squeeze=False)
    rows = []
    for i, rec in enumerate(recs):
        t = np.arange(len(rec)) / rec.rate
        for j, s in enumerate(sigs):
            scale, unit = (180.0 / math.pi, "deg") if s == "theta" else (1000.0, "mm")
            y = np.asarray(getattr(rec, s), dtype=float)
            before = y - np.asarray(report.outputs_nominal[i][s], dtype=float)
            after = np.asarray(report.residuals_improved[i][s], dtype=float)
            a = ax[i, j]
            a.plot(t, before * scale, color="tab:orange", lw=2.0,
                   label="before: friction-free nominal model")
            a.plot(t, after * scale, color="tab:blue", lw=1.0, label="after: improved model")
            a.axhline(0.0, color="k", lw=0.6)
            a.set_ylabel(f"{'hub' if s == 'theta' else 'tip'} residual, {unit}")
            a.set_title(_short(rec.name), fontsize=10)
            a.grid(alpha=0.3)
            if i == len(recs) - 1:
                a.set_xlabel("time, s")
            rows.append({"bag": _short(rec.name), "signal": "hub angle" if s == "theta" else "tip",
                         "unit": unit, "before": float(scale * np.sqrt(np.mean(before ** 2))),
                         "after": float(scale * np.sqrt(np.mean(after ** 2)))})
    ax[0, 0].legend(loc="best")
    fig.suptitle("Step 4: residual (measured minus model) before and after the diagnosis",
                 fontsize=12)
    fig.tight_layout()
    _save(fig, path)
    return rows


def plot_predicted(path: Path, rec, predicted) -> dict:
    """Step 5: the held-out prediction of the high-fidelity run and its residual."""
    plt = _pyplot()
    fig, ax = plt.subplots(2, 2, figsize=(WIDTH_IN, 6.0), sharex=True)
    t = _t(rec)
    th = _on_grid(predicted, t, "theta")
    tip = _on_grid(predicted, t, "tip")
    label = "prediction (model fitted without this run)"
    ax[0, 0].plot(t, np.degrees(rec.theta), **MEASURED)
    ax[0, 0].plot(t, np.degrees(th), color="tab:blue", ls="--", lw=1.6, label=label)
    ax[0, 0].set_ylabel("hub angle, deg")
    ax[0, 0].legend(loc="lower right")
    ax[0, 1].plot(t, np.degrees(rec.theta - th), color="tab:blue", lw=1.2)
    ax[0, 1].set_ylabel("hub residual, deg")
    ax[0, 1].set_title("residual: measured minus prediction")
    r_tip = np.zeros_like(t)
    if rec.tip is not None:
        ax[1, 0].plot(t, rec.tip * 1000, **MEASURED)
        r_tip = rec.tip - tip
    ax[1, 0].plot(t, tip * 1000, color="tab:blue", ls="--", lw=1.6, label=label)
    ax[1, 0].set_ylabel("tip deflection, mm")
    ax[1, 0].legend(loc="lower right")  # the slew's peak is at the top
    ax[1, 1].plot(t, r_tip * 1000, color="tab:blue", lw=1.2)
    ax[1, 1].set_ylabel("tip residual, mm")
    for a in ax.flat:
        a.axhline(0.0, color="k", lw=0.4)
        a.grid(alpha=0.3)
    for a in ax[1]:
        a.set_xlabel("time, s")
    fig.suptitle("Held-out prediction: the high-fidelity run, predicted by the model identified "
                 "from the step and the second-order run only", fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    return {"rms_residual_hub_deg": float(np.degrees(np.sqrt(np.mean((rec.theta - th) ** 2)))),
            "rms_residual_tip_mm": float(1000 * np.sqrt(np.mean(r_tip ** 2)))}


def plot_experiment(path: Path, rec, design: dict) -> dict:
    """The experiment step: the designed command as recorded, the hub angle and the tip."""
    plt = _pyplot()
    fig, ax = plt.subplots(3, 1, figsize=(WIDTH_IN, 7.0), sharex=True)
    t = _t(rec)
    ax[0].plot(t, np.degrees(rec.theta_c), color="tab:orange", lw=1.4,
               label="command theta_c (bag)")
    ax[0].set_ylabel("command, deg")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, np.degrees(rec.theta), **MEASURED)
    ax[1].set_ylabel("hub angle, deg")
    ax[1].legend(loc="upper right")
    tip = rec.tip if rec.tip is not None else np.zeros_like(t)
    ax[2].plot(t, tip * 1000, **MEASURED)
    ax[2].set_ylabel("tip deflection, mm")
    ax[2].set_xlabel("time, s")
    for a in ax:
        a.axhline(0.0, color="k", lw=0.4)
        a.grid(alpha=0.3)
    crit = design.get("criterion", {})
    fig.suptitle(f"The designed experiment ({design.get('criterion_name', '')}, criterion "
                 f"{crit.get('criterion', float('nan')):.3f}), played and recorded", fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    return {"peak_command_deg": float(np.degrees(np.max(np.abs(rec.theta_c)))),
            "peak_torque_nm": float(np.max(np.abs(rec.tau))),
            "peak_tip_mm": float(1000 * np.max(np.abs(tip)))}


def experiment_html(summary: dict, paths: dict) -> str:
    """The experiment step's section (empty when the step did not run: one line why)."""
    ex = summary.get("experiment")
    if not ex:
        return ""
    if not ex.get("ran"):
        return (f"<h2>Experiment design: not run</h2><p>{html.escape(ex.get('reason', ''))}."
                "</p>")
    design = ex["design"]
    comp = [_row("designed", f"{design['criterion']:.3f}", "yes" if design["feasible"] else "no")]
    comp += [_row(n, f"{c['criterion']:.3f}", "yes" if c["feasible"] else "no (beyond a limit)")
             for n, c in sorted(ex["comparisons"].items(), key=lambda kv: -kv[1]["criterion"])]
    b, a = ex["before"], ex["after"]

    def und(state):
        return ", ".join(f"{u['effect']} ({u['screened_delta_bic']:.3g})"
                         if u.get("screened_delta_bic") is not None else u["effect"]
                         for u in state["undecided"]) or "none"
    ba = [_row("verdict", b["verdict"], a["verdict"]),
          _row("effects named", ", ".join(b["effects"]) or "none",
               ", ".join(a["effects"]) or "none"),
          _row("undecided candidates (screened delta BIC)", und(b), und(a)),
          _row("bags", ", ".join(_short(x) for x in b["bags"]),
               ", ".join(_short(x) for x in a["bags"]))]
    def rel(x):
        return "-" if x is None or not math.isfinite(x) else f"{100 * x:.3g} %"
    for n, r in (ex.get("relative_stderr") or {}).items():
        ba.append(_row(f"relative stderr of {n} (the experiment alone, predicted: "
                       f"{rel(r.get('predicted'))})",
                       rel(r.get("before")), rel(r.get("after"))))
    what = ("the command that best tells the diagnosis' remaining hypotheses apart (soft "
            "minimum over hypothesis pairs of log D, D = twice the Kullback-Leibler distance of "
            "their predicted outputs under the estimated sensor noise, after the nominal refit)"
            if ex["criterion"] == "discrimination" else
            "the command that best pins down the weakly identified parameters (log det of "
            "their Fisher information under the sensor noise, the other free parameters "
            "projected out)")
    hyps = ", ".join(ex.get("hypotheses", [])) or "-"
    aside = "".join(f" Set aside: {name} ({why})." for name, why in
                    (ex.get("set_aside") or {}).items())
    return f"""<h2>Experiment design: {html.escape(ex['criterion'])}</h2>
<p>Why: {html.escape(ex['reason'])}. The optimizer node's <code>~/design_experiment</code>
service designed {html.escape(what)}, {ex['duration_s']:g} s, within the torque, tip and
travel limits; hypotheses: {html.escape(hyps)}.{html.escape(aside)} The player played it, the recorder recorded
it (<code>{html.escape(_short(ex['bag']))}</code>), and every bag was diagnosed again.</p>
<h3>Criterion of the design and of the comparison commands (larger is better)</h3>
{_table(("command", "criterion", "within the limits"), comp)}
{_img(paths, "experiment_png", "the designed experiment, recorded")}
<h3>Before and after the experiment</h3>
{_table(("", "before", "after"), ba)}
<p>Diagnosis with the experiment: <a href="diagnosis_after_experiment/report.html">
diagnosis_after_experiment/report.html</a>.</p>
"""


def write_animation(path: Path, runs: list[tuple[str, object]], length: float, phi_L: float,
                    target: float) -> Path | None:
    """An animated GIF of the optimized slews: each link bending (top view) beside the hub angle.

    The link is drawn as the one-mode shape y(x) = tip phi(x) / phi(L), phi = 3 L x^2 - x^3,
    rotated by the hub angle; the deflection is exaggerated ANIMATION_SCALE times. The static
    parts are drawn once and only the moving artists per frame (blitting), then Pillow writes
    the GIF. Returns None without Pillow.
    """
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return None
    plt = _pyplot()
    fig = plt.figure(figsize=(WIDTH_IN, 3.9), dpi=ANIMATION_DPI)
    grid = fig.add_gridspec(1, len(runs) + 2)
    x = np.linspace(0.0, length, 30)
    shape = (3 * length * x ** 2 - x ** 3) / (2 * length ** 3)
    moving, links, marks, series = [], [], [], []
    stride = max(1, int(round(runs[0][1].rate / ANIMATION_FPS)))
    for k, (key, rec) in enumerate(runs):
        a = fig.add_subplot(grid[0, k])
        a.set_aspect("equal")
        lim = 1.1 * length
        a.set_xlim(-0.25 * length, lim)
        a.set_ylim(-0.25 * length, lim)
        a.set_xticks([])
        a.set_yticks([])
        a.set_title(LABELS[key], color=COLORS[key], fontsize=10)
        for ang in (0.0, target):
            a.plot([0, lim * math.cos(ang)], [0, lim * math.sin(ang)], color="0.8", lw=0.8)
        a.add_patch(plt.Circle((0, 0), 0.05 * length, color="0.3"))
        line, = a.plot([], [], color=COLORS[key], lw=3, animated=True)
        tipdot, = a.plot([], [], "o", color="k", ms=5, animated=True)
        links.append((line, tipdot))
        moving += [(a, line), (a, tipdot)]
        tip = _true_tip(rec, phi_L)
        if tip is None:
            tip = rec.tip if rec.tip is not None else np.zeros(len(rec))
        true = rec.meta.get("true_state") or {}
        theta = np.asarray(true["theta"], dtype=float) if len(true.get("theta", ())) == len(rec) \
            else rec.theta
        series.append((_t(rec), theta, tip))
    fig.text(0.01, 0.03, f"deflection drawn x{ANIMATION_SCALE:g}", fontsize=9)
    a = fig.add_subplot(grid[0, len(runs):])
    for (key, _), (t, theta, _) in zip(runs, series):
        a.plot(t, np.degrees(theta), color=COLORS[key], lw=1.5, label=LABELS[key])
        mark, = a.plot([], [], "o", color=COLORS[key], ms=7, animated=True)
        marks.append(mark)
        moving.append((a, mark))
    a.set_xlabel("time, s")
    a.set_ylabel("hub angle, deg")
    a.grid(alpha=0.3)
    a.legend(loc="lower right")
    fig.tight_layout(rect=(0, 0.0, 1, 0.92))
    clock = fig.text(0.5, 0.95, "", ha="center", fontsize=11, animated=True)
    moving.append((None, clock))
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    n = min(len(s[0]) for s in series)
    frames, palette = [], None
    for i in range(0, n, stride):
        fig.canvas.restore_region(background)
        for (line, tipdot), mark, (t, theta, tip) in zip(links, marks, series):
            th = theta[i]
            y = ANIMATION_SCALE * tip[i] * shape
            xs = x * math.cos(th) - y * math.sin(th)
            ys = x * math.sin(th) + y * math.cos(th)
            line.set_data(xs, ys)
            tipdot.set_data([xs[-1]], [ys[-1]])
            mark.set_data([t[i]], [math.degrees(th)])
        clock.set_text(f"t = {series[0][0][i]:.2f} s")
        for ax, artist in moving:
            (ax or fig).draw_artist(artist)
        frame = Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        if palette is None:  # one palette for every frame: the colours do not change
            palette = frame.quantize(colors=64, method=Image.Quantize.MEDIANCUT)
        frames.append(frame.quantize(palette=palette, dither=Image.Dither.NONE))
    plt.close(fig)
    frames[0].save(path, save_all=True, append_images=frames[1:],
                   duration=int(round(1000 / ANIMATION_FPS)), loop=0)
    return path


# -- page ----------------------------------------------------------------------------------
def _short(name: str) -> str:
    """A bag's folder name (the last path component, never cut)."""
    return Path(str(name).rstrip("/")).name or str(name)


def _row(*cells) -> str:
    return "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>"


def _mm(m) -> str:
    return "-" if m is None else f"{m * 1000:.2f} mm"


def _deg(r) -> str:
    return "-" if r is None else f"{math.degrees(r):+.3f} deg"


def _pct(x) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{100 * x:+.1f} %" if round(100 * x, 1) else "0.0 %"  # never "-0.0 %"


#: Units of the parameters the identification frees (the parameter file is SI).
UNITS = {"actuator.inertia": "kg m^2", "actuator.viscous": "N m s/rad",
         "actuator.coulomb": "N m", "link.tip_mass": "kg", "link.stiffness_scale": "1",
         "link.structural_damping": "1 (of critical)", "coulomb": "N m", "cd": "N m",
         "delay": "s", "limit": "N m"}


def paper_table(summary: dict) -> list[tuple[str, str, str]]:
    """(figure, paper, this run) rows."""
    sf = summary.get("step_fit", {})
    so = summary.get("second_order_design", {})
    hf = summary.get("high_fidelity_design", {})
    dg = summary.get("diagnosis", {})
    band = hf.get("stiction_band_rad")
    rows = [
        ("second-order fit of the 90 deg step: wn", "4.147 rad/s",
         f"{sf.get('wn', float('nan')):.4f} rad/s"),
        ("second-order fit of the 90 deg step: zeta", "0.145", f"{sf.get('zeta', float('nan')):.4f}"),
        ("second-order design: final error (target minus hub)", "stops short (friction)",
         _deg(so.get("final_error_rad"))),
        ("second-order design: residual tip vibration, measured / true", "rings",
         f"{_mm(so.get('residual_tip_max_m'))} / {_mm(so.get('residual_tip_true_m'))}"),
        ("missing physics", "Coulomb friction",
         ", ".join(dg.get("effects", [])) or dg.get("verdict", "-")),
        ("high-fidelity design: final error", "inside the stiction band",
         f"{_deg(hf.get('final_error_rad'))} (band +-{math.degrees(band):.2f} deg)"
         if band is not None else "-"),
        ("high-fidelity design: residual tip vibration, measured / true", "small",
         f"{_mm(hf.get('residual_tip_max_m'))} / {_mm(hf.get('residual_tip_true_m'))}"),
    ]
    rb = summary.get("robust_design")
    if rb:  # `flexlink demo --robust`
        rows += [("robust design: final error", "-", _deg(rb.get("final_error_rad"))),
                 ("robust design: residual tip vibration, measured / true", "-",
                  f"{_mm(rb.get('residual_tip_max_m'))} / {_mm(rb.get('residual_tip_true_m'))}")]
    return rows


def design_story(summary: dict) -> str:
    """What differs between the two designs, from this run's figures (one paragraph)."""
    so = summary.get("second_order_design", {})
    hf = summary.get("high_fidelity_design", {})
    if not so or not hf:
        return ""
    band = hf["stiction_band_rad"]
    deg = math.degrees
    tip_so = so.get("residual_tip_true_m", so["residual_tip_max_m"])
    tip_hf = hf.get("residual_tip_true_m", hf["residual_tip_max_m"])

    def where(err):
        return "inside" if abs(err) <= band else "outside"

    text = (f"The second-order design ends {abs(deg(so['final_error_rad'])):.2f} deg "
            f"{'short of' if so['final_error_rad'] > 0 else 'past'} the target, "
            f"{where(so['final_error_rad'])} the stiction band of +-{deg(band):.2f} deg; the "
            f"high-fidelity design ends {abs(deg(hf['final_error_rad'])):.2f} deg from it, "
            f"{where(hf['final_error_rad'])} the band. ")
    if where(so["final_error_rad"]) == where(hf["final_error_rad"]) == "inside":
        text += ("So the final angle is not what separates them (friction can hold the hub "
                 "anywhere in the band). ")
    text += (f"What differs is the link: after the slew the second-order design leaves the tip "
             f"ringing by up to {tip_so * 1000:.1f} mm (its model has no link), the "
             f"high-fidelity design by {tip_hf * 1000:.1f} mm (true tip, from the plant state)")
    if tip_hf > 0:
        text += f", {tip_so / tip_hf:.0f} times less"
    return text + "."


def write_plots(out: Path, summary: dict, state: dict, plant: Params, *,
                animation: bool = True) -> dict:
    """Every figure of the report (PNG, and the GIF animation); returns their paths.

    Figures computed here (RMS residuals, spectrum peaks, robustness curves) are added to
    ``summary['report_figures']``.
    """
    from ..model.flexible import FlexibleLinkModel
    from ..optimization.design_models import closed_loop_modes
    from ..optimization.insensitivity import insensitivity_curve

    phi_L = 2.0 * plant.link.length ** 3
    target, tf = summary["target_rad"], summary["tf_s"]
    flex = [m.wn / (2 * math.pi) for m in closed_loop_modes(plant) if m.name == "flexible"]
    flexible_hz = flex[0] if flex else None
    # a hub held by friction leaves the link ringing at its clamped frequency, a moving hub
    # at the servo loop's flexible mode
    clamped_hz = FlexibleLinkModel.from_params(plant).clamped_frequency / (2 * math.pi)
    modes_hz = {"link clamped (hub stuck)": clamped_hz}
    if flexible_hz:
        modes_hz["loop flexible mode (hub free)"] = flexible_hz
    paths = {"step_png": out / "step.png",
             "design_second_order_png": out / "design_second_order.png",
             "design_high_fidelity_png": out / "design_high_fidelity.png",
             "diagnosis_png": out / "diagnosis.png", "robustness_png": out / "robustness.png",
             "predicted_png": out / "predicted.png"}
    figures: dict = {}
    plot_step(paths["step_png"], state["rec_step"], state["so"])
    figures["second_order"] = plot_design(
        paths["design_second_order_png"], "second_order", state["rec_so"], state["model_so"],
        "second-order model", tf, phi_L, modes_hz)
    figures["high_fidelity"] = plot_design(
        paths["design_high_fidelity_png"], "high_fidelity", state["rec_hf"],
        state["predicted_hf"], "high-fidelity model", tf, phi_L, modes_hz)
    figures["diagnosis_rms"] = plot_diagnosis(paths["diagnosis_png"], state["diagnosis"])
    figures["heldout"] = plot_predicted(paths["predicted_png"], state["rec_hf"],
                                        state["predicted_hf"])
    quiet = plant.replace({"sensor.noise_theta": 0.0, "sensor.noise_tip": 0.0})
    errors = np.linspace(-0.3, 0.3, 13)
    curves = {key: insensitivity_curve(quiet, state[rec].theta_c, target, tf, errors,
                                       window=float(_t(state[rec])[-1]) - tf)
              for key, rec in (("second_order", "rec_so"), ("high_fidelity", "rec_hf"))}
    plot_robustness(paths["robustness_png"], curves)
    figures["robustness"] = {k: {"errors": c.errors, "residual_tip_max_m": c.residual_tip_max_m}
                             for k, c in curves.items()}
    figures["flexible_mode_hz"] = flexible_hz
    figures["clamped_link_hz"] = clamped_hz
    if "rec_experiment" in state:
        paths["experiment_png"] = out / "experiment.png"
        figures["experiment"] = plot_experiment(paths["experiment_png"], state["rec_experiment"],
                                                state["design_experiment"])
    if animation:
        gif = write_animation(out / "slews.gif", [("second_order", state["rec_so"]),
                                                  ("high_fidelity", state["rec_hf"])],
                              plant.link.length, phi_L, target)
        if gif is not None:
            paths["animation_gif"] = gif
    summary["report_figures"] = figures
    return paths


def _img(paths: dict, key: str, alt: str) -> str:
    p = paths.get(key)
    if p is None:
        return ""
    return f'<figure><img src="{html.escape(Path(p).name)}" alt="{html.escape(alt)}"></figure>'


def _table(head: tuple[str, ...], rows: list[str]) -> str:
    if not rows:
        rows = [_row(*(["none"] + [""] * (len(head) - 1)))]
    return ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"
            + "".join(rows) + "</table>")


def _rmse_rows(report) -> list[str]:
    """Diagnosis fit per bag and signal, nominal / refitted / improved, in deg and mm."""
    rows = []
    for a, b, c in zip(report.fit_nominal, report.fit_refitted, report.fit_improved):
        scale, unit = (180.0 / math.pi, "deg") if a["signal"] == "theta" else (1000.0, "mm")
        rows.append(_row(_short(a["bag"]), "hub angle" if a["signal"] == "theta" else "tip",
                         *(f"{scale * r['rmse']:.3f} {unit}" for r in (a, b, c))))
    return rows


def _ringing(figs: dict) -> str:
    """Which mode the second-order design's ringing is (the nearer of the two)."""
    peak = figs.get("second_order", {}).get("tip_spectrum_peak_hz")
    clamped, loop = figs.get("clamped_link_hz"), figs.get("flexible_mode_hz")
    if peak is None or clamped is None:
        return "the link's vibration"
    if loop is None or abs(peak - clamped) <= abs(peak - loop):
        return (f"the clamped link's frequency ({clamped:.2f} Hz): friction holds the hub, so "
                "the link swings about a fixed root")
    return f"the servo loop's flexible mode ({loop:.2f} Hz): the hub moves with the link"


def write_html(path: Path, summary: dict, state: dict, plant: Params, paths: dict) -> None:
    """report.html: the steps in order, each with its figures (see the module docstring)."""
    diag = state["diagnosis"]
    figs = summary.get("report_figures", {})
    deg = math.degrees
    steps = [_row(s["number"], s["name"], "ok" if s["ok"] else f"FAILED: {s['error']}",
                  f"{s['seconds']:.1f} s") for s in summary.get("steps", [])]
    paper = [_row(*r) for r in paper_table(summary)]
    findings = [_row(f["effect"],
                     ", ".join(f"{k} = {v:.4g} +- {f['stderr'].get(k) or float('nan'):.2g} "
                               f"{UNITS.get(k, '')}".rstrip() for k, v in f["parameters"].items()),
                     _pct(f.get("heldout_improvement")), f.get("evidence", ""))
                for f in diag.findings]
    rms = [_row(r["bag"], r["signal"], f"{r['before']:.3f} {r['unit']}",
                f"{r['after']:.3f} {r['unit']}") for r in figs.get("diagnosis_rms", [])]
    hf = state["hf"]
    ident = [_row(n, UNITS.get(n, ""), f"{hf.values[n]:.5g}",
                  f"{hf.stderr.get(n, float('nan')):.2g}", f"{plant.get(n):.5g}",
                  _pct(hf.values[n] / plant.get(n) - 1.0) if plant.get(n) else "-")
             for n in hf.names]
    so, hfd, sf = (summary.get("second_order_design", {}), summary.get("high_fidelity_design", {}),
                   summary.get("step_fit", {}))
    band = hfd.get("stiction_band_rad", plant.actuator.coulomb / plant.servo.kp)
    d_so, d_hf, ho = figs.get("second_order", {}), figs.get("high_fidelity", {}), \
        figs.get("heldout", {})
    bags = "".join(f"<li><code>{html.escape(_short(b))}</code></li>" for b in summary["bags"])
    anim = ""
    if "animation_gif" in paths:
        anim = ("<h3>Animation of the two slews</h3><p>Top view of each link (hub at the grey "
                f"disc, lines at 0 and {deg(summary['target_rad']):.0f} deg), its deflection "
                f"drawn {ANIMATION_SCALE:g} times larger, beside the hub angle; true state of "
                "the plant from the bags.</p>" + _img(paths, "animation_gif", "animation of "
                                                     "the two optimized slews"))
    page = f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>flexlink_ros main job</title>
<style>body{{font-family:sans-serif;max-width:62em;margin:auto;padding:0 1em;color:#222}}
table{{border-collapse:collapse;margin:0.5em 0}}td,th{{border:1px solid #bbb;padding:2px 8px;
text-align:left}}th{{background:#eee}}figure{{margin:0.5em 0}}img{{max-width:100%}}
.note{{color:#555}}</style></head><body>
<h1>flexlink_ros: the paper's workflow on the simulated testbed</h1>
<p>Every run went through the ROS 2 graph in lockstep simulation time (plant, servo, player,
recorder; discovery on loopback only) and was recorded to a bag; every figure below is drawn
from those bags. Units: hub angle in deg, tip deflection in mm, torque in N m, relative figures
in percent. The plant has Coulomb friction (stiction band +-{deg(band):.2f} deg) and sensor
noise.</p>
<h2>Steps</h2>{_table(("#", "step", "status", "time"), steps)}
<p class="note">Total {summary.get('wall_time_s', float('nan')):.1f} s wall time.</p>
<h2>The paper's figures vs this run</h2>{_table(("figure", "paper", "this run"), paper)}

<h2>Step 2. The 90 deg step and its second-order fit</h2>
<p>The paper's first model: a second-order fit of the recorded step gives
wn = {sf.get('wn', float('nan')):.4f} rad/s and zeta = {sf.get('zeta', float('nan')):.4f}
(paper: 4.147 rad/s, 0.145). The fit has no link and no friction: its residual shows what it
leaves out.</p>
{_img(paths, "step_png", "step response and second-order fit")}

<h2>Step 3. Second-order design, played and recorded</h2>
<p>The optimizer node designed the slew on the second-order model (SLSQP,
{so.get('iterations', '-')} iterations); the player played it. Final error
{_deg(so.get('final_error_rad'))}, residual tip vibration up to {_mm(so.get('residual_tip_max_m'))}
measured ({_mm(so.get('residual_tip_true_m'))} true). Residual against the second-order model:
RMS {d_so.get('rms_residual_hub_deg', float('nan')):.3f} deg at the hub. After the slew the tip
rings at {d_so.get('tip_spectrum_peak_hz', float('nan')):.2f} Hz (spectrum peak
{d_so.get('tip_spectrum_peak_mm', float('nan')):.2f} mm): {_ringing(figs)}.</p>
{_img(paths, "design_second_order_png", "second-order design")}

<h2>Step 4. Diagnosis against the friction-free model: verdict <b>{html.escape(diag.verdict)}</b></h2>
<p>The recordings of steps 2 and 3 against the model the paper started from (the testbed
without Coulomb friction, <code>models/nominal_friction_free.yaml</code>).</p>
{_table(("effect", "fitted parameters", "held-out improvement", "evidence"), findings)}
<h3>Residual before and after (RMS over each bag)</h3>
{_table(("bag", "signal", "before: nominal", "after: improved"), rms)}
{_img(paths, "diagnosis_png", "residuals before and after the diagnosis")}
<h3>Fit per bag (RMSE)</h3>
{_table(("bag", "signal", "nominal", "nominal refitted", "improved"), _rmse_rows(diag))}
<p>Full diagnosis report: <a href="diagnosis/report.html">diagnosis/report.html</a>
(report.json and improved.yaml beside it).</p>

<h2>Step 5. High-fidelity identification and design, played and recorded</h2>
<p>Grey-box identification of the improved model on the step and the second-order run
(free parameters beside the plant's true values):</p>
{_table(("parameter", "unit", "estimate", "stderr", "plant (true)", "error"), ident)}
<p>The high-fidelity design (two-stage SLSQP, {hfd.get('iterations', '-')} iterations) on that
model: final error {_deg(hfd.get('final_error_rad'))} (stiction band +-{deg(band):.2f} deg),
residual tip vibration up to {_mm(hfd.get('residual_tip_max_m'))} measured
({_mm(hfd.get('residual_tip_true_m'))} true). Residual against the high-fidelity model: RMS
{d_hf.get('rms_residual_hub_deg', float('nan')):.3f} deg at the hub,
{d_hf.get('rms_residual_tip_mm', float('nan')):.2f} mm at the tip.</p>
{_img(paths, "design_high_fidelity_png", "high-fidelity design")}
<h3>Held-out prediction</h3>
<p>The high-fidelity run was not used to fit the model: the model's prediction of it is a
held-out test. RMS residual {ho.get('rms_residual_hub_deg', float('nan')):.3f} deg at the hub,
{ho.get('rms_residual_tip_mm', float('nan')):.2f} mm at the tip (sensor noise alone:
{deg(plant.sensor.noise_theta):.3f} deg, {plant.sensor.noise_tip * 1000:.2f} mm).</p>
{_img(paths, "predicted_png", "held-out prediction of the high-fidelity run")}

{experiment_html(summary, paths)}
<h2>The two designs compared</h2>
<p>{html.escape(design_story(summary))}</p>
<h3>Robustness to the link's frequency</h3>
<p>Each design's recorded command played again on the plant (noise off) with the link's
flexible frequency off by -30 to +30 percent: the residual tip vibration after the slew.</p>
{_img(paths, "robustness_png", "robustness of the designs")}
{anim}
<h2>Bags and files</h2><p>In <code>bags/</code> (rosbag2, MCAP):</p><ul>{bags}</ul>
<p>Models and designs in <code>models/</code>; every figure on this page in
<code>summary.json</code> (SI units).</p>
</body></html>
"""
    Path(path).write_text(page)

"""The paper's loop: identify from a step -> design with the model -> play -> record -> identify again.

Round 0 designs with the starting model (no identification yet), so the table shows what
identification buys. Round 1 fits the free parameters to the identification step; each later
round fits them to the step plus every slew designed and played since round 1, starting from
the previous model, designs a new slew with the identified model, plays it on the testbed and measures the
residual vibration. It stops when the model stopped changing (largest relative parameter
change below ``tol_param``) and the residual vibration stopped improving (relative improvement
below ``tol_vibration``), or after ``rounds`` rounds.

The "testbed" is any object with ``play(theta_c, duration, name) -> Recording``:
:class:`SimulatedTestbed` plays through the offline stick-slip plant with sensor noise (and
keeps the true state, so the table can show true figures next to measured ones).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..errors import IdentificationError
from ..params import Params
from ..recording import Recording
from ..simulation import playback_metrics, simulate, step
from .output_error import quiet
from .grey_box import DEFAULT_FREE, fit_grey_box
from .statistics import FitQuality


#: Default identification experiment: a 30 deg step. The paper's 90 deg step bends the tip to
#: about 0.4 L, so a model that starts 10-20 % too soft leaves the one-mode model's validity
#: bound (model.max_tip_fraction) and cannot even be simulated; 30 deg keeps the tip near 0.13 L.
IDENTIFICATION_STEP = math.pi / 6


class SimulatedTestbed:
    """The offline plant standing in for the hardware: seeded sensor noise, a new seed per run."""

    def __init__(self, params: Params):
        if params.model.type != "flexible":
            params = params.replace({"model.type": "flexible"})
        self.params = params
        self.runs = 0

    def play(self, theta_c: np.ndarray, duration: float, name: str) -> Recording:
        """Play ``theta_c`` (servo-rate samples, last held) for ``duration`` s and record it."""
        p = self.params.replace({"sensor.seed": self.params.sensor.seed + self.runs})
        self.runs += 1
        res = simulate(p, theta_c, duration)
        rec = Recording.from_sim(res, name=name, rate=p.servo.rate)
        rec.meta["simulation"] = res  # the true state, for true figures next to measured ones
        return rec


def recording_metrics(rec: Recording, target: float, tf: float, window: float = 4.0) -> dict:
    """Figures of a played slew from the measured signals (as a user with hardware sees them).

    residual_tip_max_m / residual_tip_rms_m: max |tip| and RMS of tip over [tf, tf + window]
    (the RMS has the sensor noise as its floor); residual_hub_max_rad: max |theta - theta(end)|
    over the same window; final_error_rad: target - theta at the end.
    """
    t = rec.t - rec.t[0]
    after = (t >= tf - 1e-9) & (t <= tf + window + 1e-9)
    if not after.any():
        raise IdentificationError(f"recording '{rec.name}' ends before tf = {tf:g} s")
    out = {"final_error_rad": float(target - rec.theta[-1]),
           "residual_hub_max_rad": float(np.max(np.abs(rec.theta[after] - rec.theta[after][-1]))),
           "peak_torque_nm": float(np.max(np.abs(rec.tau)))}
    if rec.tip is not None:
        out["residual_tip_max_m"] = float(np.max(np.abs(rec.tip[after])))
        out["residual_tip_rms_m"] = float(np.sqrt(np.mean(rec.tip[after] ** 2)))
        out["peak_tip_m"] = float(np.max(np.abs(rec.tip)))
    return out


def design_slew(params: Params, target: float, tf: float, intervals: int = 20,
                model: str = "high_fidelity") -> np.ndarray:
    """theta_c samples of the paper's optimized slew designed on ``params`` (flexlink_ros.optimization)."""
    from ..optimization import SlewProblem, optimize
    res = optimize(params, SlewProblem(target=target, tf=tf, intervals=intervals), model=model,
                   play=False)
    return np.asarray(res.theta_c, float)


@dataclass
class Round:
    """One round of the iteration."""

    round: int
    values: dict[str, float]          # the model the slew was designed with
    stderr: dict[str, float]          # of those values (empty in round 0)
    param_change: float               # largest |relative change| vs the previous round's model
    fit: list[FitQuality]             # identification fit quality (empty in round 0)
    n_recordings: int                 # recordings the identification used
    predicted: dict                   # the design played on its own model (noise-free)
    measured: dict                    # the design played on the testbed, from the recording
    true: dict | None                 # the same from the testbed's true state, when known
    warnings: list[str] = field(default_factory=list)
    identify_time_s: float = 0.0
    design_time_s: float = 0.0
    theta_c: np.ndarray | None = None

    def vibration(self, source: str) -> float:
        """Residual tip vibration (max |tip| after tf) from 'true' or 'measured' figures."""
        d = self.true if source == "true" and self.true else self.measured
        return float(d.get("residual_tip_max_m", float("nan")))

    def as_dict(self) -> dict:
        return {"round": self.round, "values": self.values, "stderr": self.stderr,
                "param_change": self.param_change, "fit": [q.as_dict() for q in self.fit],
                "n_recordings": self.n_recordings, "predicted": self.predicted,
                "measured": self.measured, "true": self.true, "warnings": self.warnings,
                "identify_time_s": self.identify_time_s, "design_time_s": self.design_time_s,
                "theta_c": self.theta_c}


@dataclass
class IterationResult:
    """Every round, why the loop stopped, and the final model."""

    rounds: list[Round]
    stopped_because: str
    params: Params
    metric_source: str                 # 'true' or 'measured': what the stopping rule used
    truth: dict[str, float] | None = None
    target: float = math.pi / 2
    tf: float = 2.0
    wall_time_s: float = 0.0

    def as_dict(self) -> dict:
        return {"rounds": [r.as_dict() for r in self.rounds],
                "stopped_because": self.stopped_because, "metric_source": self.metric_source,
                "truth": self.truth, "target_rad": self.target, "tf_s": self.tf,
                "final_params": dict(self.rounds[-1].values), "wall_time_s": self.wall_time_s}

    def table(self) -> str:
        """Round-by-round table: model change, fit, predicted and played residual vibration."""
        names = list(self.rounds[0].values)
        head = (f"{'round':>5} {'recs':>4} {'max dparam':>10} {'step NRMSE th/tip %':>20} "
                f"{'predicted tip mm':>16} {'played tip mm':>13} {'played rms mm':>13}")
        if self.truth:
            head += f" {'max model err %':>15}"
        lines = [head]
        for r in self.rounds:
            nr = {q.signal: q.nrmse for q in r.fit[:2]} if r.fit else {}
            nr_txt = (f"{nr.get('theta', float('nan')):.3f}/{nr.get('tip', float('nan')):.2f}"
                      if nr else "-")
            dp = f"{100 * r.param_change:.2f} %" if math.isfinite(r.param_change) else "-"
            played = r.vibration(self.metric_source) * 1000
            rms = r.measured.get("residual_tip_rms_m", float("nan")) * 1000
            line = (f"{r.round:>5} {r.n_recordings:>4} {dp:>10} {nr_txt:>20} "
                    f"{r.predicted['residual_tip_max_m'] * 1000:>16.3f} {played:>13.3f} "
                    f"{rms:>13.3f}")
            if self.truth:
                err = max(abs(r.values[n] / self.truth[n] - 1.0) for n in names) * 100
                line += f" {err:>15.2f}"
            lines.append(line)
        lines.append(f"stopped: {self.stopped_because} (played tip = max |tip| over [tf, tf + "
                     f"window] from the {self.metric_source} state; rms from the measured tip)")
        return "\n".join(lines)


def iterate(start: Params, testbed, *, free: Sequence[str] = DEFAULT_FREE,
            target: float = math.pi / 2, tf: float = 2.0, intervals: int = 20,
            rounds: int = 4, window: float = 4.0, tol_param: float = 0.01,
            tol_vibration: float = 0.1, identification_recordings: Sequence[Recording] | None = None,
            identification_command: np.ndarray | None = None, step_duration: float = 6.0,
            design: Callable[[Params, float, float], np.ndarray] | None = None,
            truth: Params | None = None, fit_options: dict | None = None) -> IterationResult:
    """Run the identify -> design -> play -> identify loop on ``testbed``.

    Parameters
    ----------
    start : Params
        The model before any identification (flexible model).
    testbed : object with ``play(theta_c, duration, name) -> Recording``
        Where designs are played and recorded (e.g. :class:`SimulatedTestbed`).
    free : sequence of str
        Parameters identified in every round.
    target, tf, intervals : float, float, int
        The slew designed in every round (rad, s, number of rate intervals).
    rounds : int
        Most rounds after round 0.
    window : float
        Residual-vibration window after tf, s (the recording lasts tf + window).
    tol_param, tol_vibration : float
        Stopping rule: stop when the largest relative parameter change is below tol_param AND
        the residual vibration improved by less than tol_vibration (relative).
    identification_recordings : sequence of Recording, optional
        The identification experiment already recorded (e.g. a step bag); default: play
        ``identification_command`` (a 30 deg step for ``step_duration`` s) on the testbed.
    design : callable (params, target, tf) -> theta_c, optional
        Default :func:`design_slew` (the paper's two-stage high-fidelity optimization).
    truth : Params, optional
        The testbed's true parameters when known (simulated testbed): the table then shows
        the model error per round.
    fit_options : dict, optional
        Extra keyword arguments of :func:`fit_grey_box`.

    Returns
    -------
    IterationResult
    """
    if rounds < 1:
        raise IdentificationError(f"rounds must be >= 1 (got {rounds})")
    t_start = time.perf_counter()
    design = design or (lambda p, tgt, t_f: design_slew(p, tgt, t_f, intervals))
    fit_options = dict(fit_options or {})
    rate = start.servo.rate
    duration = tf + window
    if identification_recordings:
        ident = list(identification_recordings)
    else:
        cmd = identification_command if identification_command is not None else \
            step(IDENTIFICATION_STEP, step_duration, rate)
        ident = [testbed.play(cmd, (len(cmd) - 1) / rate, "identification step")]
    names = list(free)
    truth_values = {n: float(truth.get(n)) for n in names} if truth is not None else None

    def play_design(model: Params, k: int):
        t0 = time.perf_counter()
        theta_c = design(model, target, tf)
        t_design = time.perf_counter() - t0
        model_q = quiet(model)
        pred = playback_metrics(simulate(model_q, theta_c, duration), target, tf, window).as_dict()
        rec = testbed.play(theta_c, duration, f"round {k} slew")
        measured = recording_metrics(rec, target, tf, window)
        sim = rec.meta.get("simulation")
        true = playback_metrics(sim, target, tf, window).as_dict() if sim is not None else None
        return theta_c, pred, rec, measured, true, t_design

    model = start
    theta_c, pred, rec, measured, true, t_design = play_design(model, 0)
    source = "true" if true is not None else "measured"
    history = [Round(0, {n: float(model.get(n)) for n in names}, {}, float("nan"), [], 0, pred,
                     measured, true, design_time_s=t_design, theta_c=theta_c)]
    played: list[Recording] = []  # round 0's slew is the reference, not identification data
    stopped = f"round limit ({rounds})"
    for k in range(1, rounds + 1):
        recs = ident + played
        t0 = time.perf_counter()
        fit = fit_grey_box(model, recs, names, **fit_options)
        t_ident = time.perf_counter() - t0
        new_model = fit.params
        prev = history[-1].values
        change = max(abs(fit.values[n] / prev[n] - 1.0) if prev[n] != 0 else abs(fit.values[n])
                     for n in names)
        theta_c, pred, rec, measured, true, t_design = play_design(new_model, k)
        played.append(rec)
        history.append(Round(k, dict(fit.values), dict(fit.stderr), change, fit.fit, len(recs),
                             pred, measured, true, warnings=list(fit.warnings),
                             identify_time_s=t_ident, design_time_s=t_design, theta_c=theta_c))
        model = new_model
        v_prev, v_now = history[-2].vibration(source), history[-1].vibration(source)
        improvement = (v_prev - v_now) / v_prev if v_prev > 0 else 0.0
        if k >= 2 and change < tol_param and improvement < tol_vibration:
            stopped = (f"converged in round {k}: parameters changed by {100 * change:.2g} % "
                       f"(< {100 * tol_param:g} %) and the residual vibration improved by "
                       f"{100 * improvement:.2g} % (< {100 * tol_vibration:g} %)")
            break
    return IterationResult(rounds=history, stopped_because=stopped, params=model,
                           metric_source=source, truth=truth_values, target=target, tf=tf,
                           wall_time_s=time.perf_counter() - t_start)

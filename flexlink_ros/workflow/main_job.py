"""The main job: the paper's whole workflow on the simulated testbed, through the ROS 2 graph.

1. bring up the testbed (plant with Coulomb friction and sensor noise, servo, player, recorder)
   and the optimizer node;
2. 90 deg step -> bag -> second-order fit (wn, zeta beside the paper's 4.147 rad/s, 0.145);
3. second-order optimized slew requested through the optimizer service, played, recorded;
4. the recordings diagnosed against the friction-free model -> the missing physics, named;
5. high-fidelity grey-box identification, high-fidelity slew requested, played, recorded:
   final error inside the stiction band, small residual vibration;
5c. when the diagnosis is ambiguous or a parameter is weakly identified (``experiment``
   "auto"; "always", "never"): the experiment that settles it, designed through the
   optimizer's ~/design_experiment, played, recorded, every bag diagnosed again;
6. report.html with PNG plots and summary.json in the output folder.
"""
from __future__ import annotations

import math
import os
import shutil
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import FlexlinkError, ParameterError
from ..jsonsafe import write_json
from ..params import Params, dump_params, load_params, default_params_path
from ..recording import Recording

PAPER = {"wn": 4.147, "zeta": 0.145}
# Written first into every output folder of the main job: a folder holding it is the job's own
# output and a new run may replace it; any other non-empty folder is refused.
OUTPUT_MARKER = ".flexlink-main-job"
EXPERIMENT_MODES = ("auto", "always", "never")
#: --experiment-criterion: auto = discrimination when the diagnosis is ambiguous, d-optimal
#: when a parameter is weakly identified (experiment_plan); or one of the design criteria.
EXPERIMENT_CRITERIA = ("auto", "discrimination", "detection", "d-optimal")
#: The experiment step's design settings (s, rate intervals, descent iterations): quick (CI) / full.
EXPERIMENT_SETTINGS = {True: (4.0, 8, 2), False: (6.0, 12, 3)}


@dataclass
class JobOptions:
    out: Path
    target_deg: float = 90.0
    tf: float = 2.0
    intervals: int = 20
    params: Path | None = None
    noise_theta: float = 2e-4      # rad, encoder-like noise of the recorded hub angle
    noise_tip: float = 2e-4        # m, tip sensor noise
    seed: int = 1
    domain_id: int | None = None
    step_duration: float = 6.0
    settle_window: float = 4.0     # s recorded after tf
    quick: bool = False            # CI: a smaller candidate library and fewer refits
    robust: bool = False           # also a robust design over the identification's uncertainty
    robust_frequency: float = 0.0  # with robust: at least this flexible-frequency range
    animation: bool = True         # the animated GIF of the two optimized slews
    experiment: str = "auto"       # auto: design, record and re-diagnose when the diagnosis is
    #                                ambiguous or a parameter is weakly identified | always | never
    experiment_criterion: str = "auto"   # of EXPERIMENT_CRITERIA

    def check(self) -> None:
        """Raise ParameterError naming the first bad option (before any work starts)."""
        def bad(option: str, value, why: str):
            shown = f"{value:g}" if isinstance(value, float) else str(value)
            raise ParameterError(f"{option} {shown}: {why}")

        for option, value in (("--target-deg", self.target_deg), ("--tf", self.tf),
                              ("--noise-theta", self.noise_theta),
                              ("--noise-tip", self.noise_tip)):
            if not math.isfinite(value):
                bad(option, value, "must be a finite number")
        if not 0.0 < abs(self.target_deg) <= 180.0:
            bad("--target-deg", self.target_deg, "the slew must be non-zero and within "
                "+-180 deg (the testbed's range)")
        rate = load_params(self.params or default_params_path()).servo.rate  # a bad file: here
        ticks = self.tf * rate
        if not self.tf > 0.0 or abs(ticks - round(ticks)) > 1e-6:
            bad("--tf", self.tf, f"the slew time must be > 0 s and a whole number of servo "
                f"periods ({1.0 / rate:g} s)")
        if isinstance(self.intervals, bool) or not isinstance(self.intervals, int) \
                or not 1 <= self.intervals <= round(ticks):
            bad("--intervals", self.intervals, f"needs 1 to {round(ticks)} rate intervals "
                f"(the servo ticks in --tf {self.tf:g} s)")
        for option, value in (("--noise-theta", self.noise_theta),
                              ("--noise-tip", self.noise_tip)):
            if value < 0.0:
                bad(option, value, "noise must be >= 0")
        if not (math.isfinite(self.robust_frequency) and 0.0 <= self.robust_frequency < 1.0):
            bad("--robust-frequency", self.robust_frequency, "must be >= 0 and < 1")
        if self.experiment not in EXPERIMENT_MODES:
            bad("--experiment", self.experiment, f"must be one of {', '.join(EXPERIMENT_MODES)}")
        if self.experiment_criterion not in EXPERIMENT_CRITERIA:
            bad("--experiment-criterion", self.experiment_criterion,
                f"must be one of {', '.join(EXPERIMENT_CRITERIA)}")
        if self.domain_id is not None and not 0 < self.domain_id <= MAX_DOMAIN_ID:
            bad("--domain-id", self.domain_id, f"must be in 1..{MAX_DOMAIN_ID}")


@dataclass
class Step:
    number: int
    name: str
    seconds: float = 0.0
    ok: bool = False
    figures: dict = field(default_factory=dict)
    error: str = ""
    t0: float = 0.0


class StepFailed(FlexlinkError):
    def __init__(self, step: Step, message: str):
        self.step = step
        super().__init__(f"step {step.number} ({step.name}) failed: {message}")


#: The highest ROS_DOMAIN_ID ROS 2 accepts (its RTPS ports stay below 65536); an id the job
#: picks itself is in 1..101, whose ports lie below Linux's ephemeral range.
MAX_DOMAIN_ID = 232


def _domain_id(requested: int | None) -> int:
    if requested is not None:
        return requested
    env = os.environ.get("ROS_DOMAIN_ID")
    if env and env.isdigit() and 0 < int(env) <= MAX_DOMAIN_ID:
        return int(env)
    return 1 + os.getpid() % 101


def _tail_mean(x: np.ndarray, n: int = 10) -> float:
    return float(np.mean(x[-n:]))


def prepare_output(out: Path) -> Path | None:
    """Make ``out`` ready for a run; returns where the previous run was moved, if any.

    An empty or missing folder is used as is. A folder holding OUTPUT_MARKER is a previous run
    of the main job: it moves to ``<out>.previous`` (replacing an older previous run, never
    anything else), so a second run in the same place works and the last one is kept. Any
    other non-empty folder is refused: it is not ours to replace.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ParameterError("exists and is not a folder", field="--out", value=str(out))
    previous = None
    if out.is_dir() and any(out.iterdir()):
        if not (out / OUTPUT_MARKER).is_file():
            raise ParameterError(f"{out} is not empty and not the output of an earlier main "
                                 "job; give another --out (or an empty folder)", field="--out")
        previous = out.with_name(out.name + ".previous")
        if previous.exists():
            if not (previous / OUTPUT_MARKER).is_file():
                raise ParameterError(f"{previous} exists and is not an earlier main job's "
                                     "output: move it away, or give another --out",
                                     field="--out")
            shutil.rmtree(previous)
        os.replace(out, previous)
    out.mkdir(parents=True, exist_ok=True)
    (out / OUTPUT_MARKER).write_text("output folder of `flexlink demo` (the main job); a new "
                                     "run moves it to <folder>.previous\n")
    return previous


def run_main_job(opts: JobOptions, log: Callable[[str], None] = print) -> dict:
    """Run the whole workflow; returns the summary (also written to summary.json).

    Raises StepFailed naming the step on any failure (summary.json is still written).
    """
    from ..bags import read_recording
    from ..identification import fit_grey_box, fit_second_order, DEFAULT_FREE
    from ..diagnosis import diagnose
    from ..simulation import simulate
    from .graph import Graph
    from .report import write_html, write_plots

    opts.check()
    out = Path(opts.out).resolve()
    previous = prepare_output(out)
    if previous is not None:
        log(f"previous run moved to {previous}")
    (out / "bags").mkdir()
    models = out / "models"
    models.mkdir()
    target = math.radians(opts.target_deg)
    steps: list[Step] = []
    summary: dict = {"output": str(out), "target_rad": target, "tf_s": opts.tf,
                     "intervals": opts.intervals, "bags": [], "paper": PAPER, "steps": []}
    state: dict = {}
    graph: Graph | None = None
    t_job = time.perf_counter()

    planned = [6 + opts.robust + (opts.experiment == "always")]

    def begin(name: str) -> Step:
        step = Step(len(steps) + 1, name)
        steps.append(step)
        log(f"[{step.number}/{planned[0]}] {name} ...")
        step.t0 = time.perf_counter()
        return step

    def end(step: Step, line: str) -> None:
        step.seconds = time.perf_counter() - step.t0
        step.ok = True
        log(f"      {line}  ({step.seconds:.1f} s)")

    def record(name: str, end_rad: float | None = None, **run) -> Recording:
        bag = graph.run(name, bag=out / "bags" / name, **run)
        summary["bags"].append(str(bag))
        rec = read_recording(bag)
        if run.get("trajectory_file") is not None:
            # the story is only true if the player played the whole design: check the bag
            last, goal = float(rec.theta_c[-1]), target if end_rad is None else end_rad
            if abs(last - goal) > 1e-6:
                raise FlexlinkError(f"{bag}: the recorded command ends at "
                                    f"{math.degrees(last):.2f} deg, the design at "
                                    f"{math.degrees(goal):.2f} deg: the player did not play "
                                    "the whole trajectory")
        return rec

    try:
        # 1 -----------------------------------------------------------------------------------
        step = begin("bring up the testbed graph and the optimizer")
        base = load_params(opts.params or default_params_path())
        plant = base.replace({"sensor.noise_theta": opts.noise_theta,
                              "sensor.noise_tip": opts.noise_tip, "sensor.seed": opts.seed})
        plant_file = models / "testbed_plant.yaml"
        dump_params(plant, plant_file, header="the plant of this run: testbed, Coulomb friction "
                    "and sensor noise on")
        if plant.actuator.coulomb <= 0:
            raise FlexlinkError(f"{plant.source}: the main job needs Coulomb friction on "
                                "(actuator.coulomb > 0)")
        phi_L = 2.0 * plant.link.length ** 3  # tip deflection per unit modal amplitude
        domain = _domain_id(opts.domain_id)
        graph = Graph(out, domain)
        graph.start_optimizer()
        step.figures = {"ros_domain_id": domain, "plant_params": str(plant_file),
                        "discovery": "LOCALHOST"}
        end(step, f"ROS_DOMAIN_ID {domain}, loopback-only discovery; plant {plant_file.name}")

        # 2 -----------------------------------------------------------------------------------
        step = begin("90 deg step -> bag -> second-order fit")
        rec_step = record("01_step", params_file=plant_file, command="step",
                          target_deg=opts.target_deg, duration=opts.step_duration)
        so = fit_second_order([rec_step], t_window=(0.0, opts.step_duration), params=base)
        so_file = models / "second_order.yaml"
        dump_params(so.params, so_file, header="second-order model identified from the 90 deg step")
        state.update(rec_step=rec_step, so=so)
        step.figures = {"wn": so.wn, "zeta": so.zeta, "wn_stderr": so.stderr["wn"],
                        "zeta_stderr": so.stderr["zeta"], "params_file": str(so_file)}
        summary["step_fit"] = dict(step.figures)
        end(step, f"wn = {so.wn:.4f} rad/s (paper 4.147), zeta = {so.zeta:.4f} (paper 0.145)")

        # 3 -----------------------------------------------------------------------------------
        step = begin("second-order design via the optimizer service, played and recorded")
        design_so = graph.optimize(model="second_order", params_file=so_file, target=target,
                                   tf=opts.tf, intervals=opts.intervals,
                                   result_file=models / "design_second_order.json")
        rec_so = record("02_second_order_design", params_file=plant_file,
                        trajectory_file=models / "design_second_order.json",
                        duration=opts.tf + opts.settle_window)
        m_so = _measured_metrics(rec_so, target, opts.tf, phi_L)
        # what the design model says of the same command: the residual panels of the report
        model_so = simulate(so.params, rec_so.theta_c, rec_so.duration)
        state.update(rec_so=rec_so, design_so=design_so, model_so=model_so)
        step.figures = {**m_so, "solve_time_s": design_so["solve_time_s"],
                        "iterations": design_so["iterations"],
                        "constraint_residuals": design_so["constraint_residuals"]}
        summary["second_order_design"] = dict(step.figures)
        end(step, f"final error {math.degrees(m_so['final_error_rad']):+.3f} deg, residual tip "
                  f"{m_so['residual_tip_max_m'] * 1000:.2f} mm (SLSQP {design_so['iterations']} it, "
                  f"{design_so['solve_time_s'] * 1000:.0f} ms)")

        # 4 -----------------------------------------------------------------------------------
        step = begin("diagnose the recordings against the friction-free model")
        nominal = base.replace({"actuator.coulomb": 0.0})
        nominal_file = models / "nominal_friction_free.yaml"
        dump_params(nominal, nominal_file, header="the model the paper started from: no Coulomb "
                    "friction")
        nominal = load_params(nominal_file)  # its source now names the file the report cites
        diag_dir = out / "diagnosis"
        diag_dir.mkdir(exist_ok=True)
        kwargs = {"candidates": ("coulomb_friction", "stiction", "input_delay", "gravity",
                                 "torque_saturation")} if opts.quick else {}
        report = diagnose(nominal, [rec_step, rec_so], output_params=str(diag_dir / "improved.yaml"),
                          progress=lambda msg: log(f"      {msg}"), **kwargs)
        report.write_json(diag_dir / "report.json")
        report.write_html(diag_dir / "report.html")
        effects = [f["effect"] for f in report.findings]
        state.update(diagnosis=report)
        step.figures = {"verdict": report.verdict, "effects": effects,
                        "findings": [{"effect": f["effect"], "parameters": f["parameters"],
                                      "stderr": f["stderr"]} for f in report.findings],
                        "report_html": str(diag_dir / "report.html"),
                        "improved_params": str(diag_dir / "improved.yaml")}
        summary["diagnosis"] = dict(step.figures)
        found = ", ".join(f"{f['effect']} ({', '.join(f'{k} = {v:.4g}' for k, v in f['parameters'].items())})"
                          for f in report.findings) or "nothing"
        end(step, f"verdict {report.verdict}: {found}")

        # 5 -----------------------------------------------------------------------------------
        step = begin("high-fidelity identification and design, played and recorded")
        improved = load_params(diag_dir / "improved.yaml")
        free = [n for n in DEFAULT_FREE if _has_field(improved, n)]
        hf = fit_grey_box(improved, [rec_step, rec_so], free=free)
        hf_file = models / "high_fidelity.yaml"
        dump_params(hf.params, hf_file, header="high-fidelity model identified from the step and "
                    "the second-order run")
        design_hf = graph.optimize(model="high_fidelity", params_file=hf_file, target=target,
                                   tf=opts.tf, intervals=opts.intervals,
                                   result_file=models / "design_high_fidelity.json")
        rec_hf = record("03_high_fidelity_design", params_file=plant_file,
                        trajectory_file=models / "design_high_fidelity.json",
                        duration=opts.tf + opts.settle_window)
        m_hf = _measured_metrics(rec_hf, target, opts.tf, phi_L)
        band = hf.params.actuator.coulomb / hf.params.servo.kp
        true_band = plant.actuator.coulomb / plant.servo.kp
        predicted = simulate(hf.params.replace({"sensor.noise_theta": 0.0, "sensor.noise_tip": 0.0}),
                             rec_hf.theta_c, rec_hf.duration)
        state.update(rec_hf=rec_hf, design_hf=design_hf, hf=hf, predicted_hf=predicted)
        step.figures = {**m_hf, "stiction_band_rad": true_band,
                        "identified_stiction_band_rad": band,
                        "inside_stiction_band": abs(m_hf["final_error_rad"]) <= true_band,
                        "identified": hf.values, "stderr": hf.stderr,
                        "solve_time_s": design_hf["solve_time_s"],
                        "iterations": design_hf["iterations"],
                        "constraint_residuals": design_hf["constraint_residuals"],
                        "params_file": str(hf_file)}
        summary["high_fidelity_design"] = dict(step.figures)
        end(step, f"final error {math.degrees(m_hf['final_error_rad']):+.3f} deg (band "
                  f"+-{math.degrees(true_band):.2f} deg), residual tip "
                  f"{m_hf['residual_tip_max_m'] * 1000:.2f} mm")

        if opts.robust:
            summary["robust_design"] = _robust_design(begin, end, record, graph, hf, hf_file,
                                                      models, plant_file, target, opts, phi_L,
                                                      true_band, state)

        # 5c (auto: only when the diagnosis or the identification leaves a question) -------------
        plan = experiment_plan(opts.experiment, report.to_dict(), hf.as_dict(False),
                               opts.experiment_criterion)
        if plan is None or plan[0] is None:
            why = ("--experiment never" if opts.experiment == "never" else plan[1] if plan else
                   "the diagnosis names one effect set (no competing candidate) and every "
                   "parameter is identified to 10 % or better")
            summary["experiment"] = {"ran": False, "reason": why}
            log(f"      no experiment design: {why}")
        else:
            if opts.experiment == "auto":
                planned[0] += 1
            summary["experiment"] = _experiment_step(
                begin, end, record, graph, opts, plan, log=log, out=out, models=models,
                plant_file=plant_file, nominal=nominal, improved=improved,
                improved_file=diag_dir / "improved.yaml", hf=hf, hf_file=hf_file, free=free,
                state=state, diagnose_kwargs=kwargs)

        # 6 -----------------------------------------------------------------------------------
        step = begin("write the report")
        paths = write_plots(out, summary, state, plant, animation=opts.animation)
        paths["html"] = out / "report.html"
        step.figures = {k: str(v) for k, v in paths.items()}
        summary["report"] = step.figures
        end(step, f"report: {paths['html']}")
        summary["steps"] = _steps_table(steps)
        summary["wall_time_s"] = time.perf_counter() - t_job
        write_html(paths["html"], summary, state, plant, paths)
    except FlexlinkError as exc:
        failing = steps[-1] if steps else Step(0, "set-up")
        failing.error = str(exc)
        raise StepFailed(failing, str(exc)) from exc
    except Exception as exc:  # a bug: keep the traceback in the summary for the report
        failing = steps[-1] if steps else Step(0, "set-up")
        failing.error = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        raise StepFailed(failing, failing.error) from exc
    finally:
        if graph is not None:
            graph.close()
        summary["steps"] = _steps_table(steps)
        summary["wall_time_s"] = time.perf_counter() - t_job
        write_json(out / "summary.json", summary)
    return summary


def _robust_design(begin, end, record, graph, hf, hf_file, models, plant_file, target, opts,
                   phi_L, band, state) -> dict:
    """Step 5b: the robust design over 3 standard errors of the identification, played."""
    from ..optimization.robust import Uncertainty

    step = begin("robust high-fidelity design over the identified uncertainty, played and "
                 "recorded")
    rel = {k: v for k, v in hf.relative_stderr.items() if math.isfinite(v)}
    ranges = Uncertainty.from_identification({"relative_stderr": rel}).as_dict()
    ranges["frequency"] = max(ranges["frequency"], float(opts.robust_frequency))
    design = graph.optimize(model="high_fidelity", params_file=hf_file, target=target,
                            tf=opts.tf, intervals=opts.intervals,
                            result_file=models / "design_robust.json", timeout=180.0,
                            extra={f"robust_{k}": float(v) for k, v in ranges.items()})
    rec = record("04_robust_design", params_file=plant_file,
                 trajectory_file=models / "design_robust.json",
                 duration=opts.tf + opts.settle_window)
    m = _measured_metrics(rec, target, opts.tf, phi_L)
    state.update(rec_robust=rec, design_robust=design)
    step.figures = {**m, "stiction_band_rad": band, "ranges": ranges,
                    "solve_time_s": design["solve_time_s"], "iterations": design["iterations"],
                    "design_peak_torque_nm": design["info"]["design_peak_torque_nm"]}
    end(step, f"ranges {', '.join(f'{k} +-{v:.3g}' for k, v in ranges.items() if v)}: final "
              f"error {math.degrees(m['final_error_rad']):+.3f} deg, residual tip "
              f"{m['residual_tip_max_m'] * 1000:.2f} mm")
    return dict(step.figures)
def _undecided(report: dict) -> list[dict]:
    """Candidates of the last selection round the data lean to but that were not accepted:
    applicable, not accepted, a negative screened or refitted delta BIC."""
    rows = [r for r in report.get("candidates", []) if r.get("applicable")]
    if not rows:
        return []
    last = max(int(r.get("round", 0)) for r in rows)

    def leans(r):
        return any(r.get(k) is not None and r[k] < 0 for k in ("screened_delta_bic", "delta_bic"))
    return [{"effect": r["effect"], "screened_delta_bic": r.get("screened_delta_bic"),
             "delta_bic": r.get("delta_bic")}
            for r in rows if int(r.get("round", 0)) == last and not r.get("accepted") and leans(r)]


def experiment_plan(mode: str, report: dict, identification: dict, criterion: str = "auto"
                    ) -> tuple[str | None, str] | None:
    """(criterion, why) of the experiment step, or None when it does not run.

    auto: discrimination when the diagnosis is ambiguous (verdict unexplained, or undecided
    candidates: :func:`_undecided`), else d-optimal when the grey-box fit leaves a parameter
    weakly identified (not identifiable, or relative stderr above 10 %), else none. always:
    the same choice, discrimination among the report's remaining candidates when nothing is
    open. never: none. ``criterion`` other than "auto" (--experiment-criterion) replaces the
    choice when the step runs; d-optimal with no weakly identified parameter is (None, why).
    """
    if mode == "never":
        return None
    plan = _auto_plan(mode, report, identification)
    if plan is None or criterion == "auto":
        return plan
    from ..experiment import weak_parameters
    if criterion == "d-optimal" and not weak_parameters(identification, "the grey-box fit"):
        return None, ("--experiment-criterion d-optimal: every parameter of the grey-box fit "
                      "is identified to 10 % or better")
    return criterion, f"{plan[1]}; --experiment-criterion {criterion}"


def _auto_plan(mode: str, report: dict, identification: dict) -> tuple[str, str] | None:
    from ..experiment import weak_parameters
    open_ = _undecided(report)
    if report.get("verdict") == "unexplained" or open_:
        what = ", ".join(r["effect"] for r in open_) or "none named"
        return "discrimination", (f"the diagnosis is ambiguous (verdict {report.get('verdict')}; "
                                  f"undecided candidates: {what})")
    weak = weak_parameters(identification, "the grey-box fit")
    if weak:
        return "d-optimal", f"weakly identified: {', '.join(weak)}"
    if mode == "always":
        return "discrimination", ("requested (--experiment always): the report's remaining "
                                  "candidates against the improved model")
    return None


def _diagnosis_state(report: dict) -> dict:
    return {"verdict": report.get("verdict"),
            "effects": [f["effect"] for f in report.get("findings", [])],
            "undecided": _undecided(report),
            "bags": [Path(str(r["bag"]).rstrip("/")).name
                     for r in report.get("recordings", [])]}


def _experiment_step(begin, end, record, graph, opts, plan, *, log, out, models, plant_file,
                     nominal, improved, improved_file, hf, hf_file, free, state,
                     diagnose_kwargs) -> dict:
    """Design the experiment through ~/design_experiment, play and record it, diagnose every
    bag again (and, d-optimal, refit the grey-box model); before and after in the summary."""
    from ..diagnosis import diagnose
    from ..identification import fit_grey_box
    from ..jsonsafe import write_json as _write

    criterion, why = plan
    step = begin(f"experiment design ({criterion}) via the optimizer service, played and "
                 "recorded, every bag diagnosed again")
    log(f"      why: {why}")
    duration, intervals, iterations = EXPERIMENT_SETTINGS[opts.quick]
    diag_dir = out / "diagnosis"
    before_report = state["diagnosis"].to_dict()
    settings = {"experiment_criterion": criterion, "experiment_duration": duration,
                "experiment_intervals": intervals, "experiment_max_iterations": iterations,
                "experiment_hypotheses": "", "experiment_parameters": "",
                "experiment_report": "", "experiment_identification": "",
                "experiment_after_standard": False, "experiment_prior_bags": ""}
    recs = [state[k] for k in ("rec_step", "rec_so", "rec_hf", "rec_robust") if k in state]
    if criterion != "d-optimal":
        # the re-diagnosis sees these bags with the experiment: score every command jointly
        # with them, so the design aims at what they leave undecided
        settings["experiment_report"] = str(diag_dir / "report.json")
        settings["experiment_prior_bags"] = ",".join(r.name for r in recs)
        model_file = improved_file
    else:
        fit_file = models / "high_fidelity_fit.json"
        _write(fit_file, hf.as_dict(False))
        settings["experiment_identification"] = str(fit_file)
        model_file = hf_file
    design_file = models / "design_experiment.json"
    design = graph.design_experiment(params_file=model_file, result_file=design_file,
                                     settings=settings, timeout=300.0)
    name = f"{sum(1 for k in state if k.startswith('rec_')) + 1:02d}_experiment"
    rec = record(name, end_rad=float(design["theta_c"][-1]), params_file=plant_file,
                 trajectory_file=design_file, duration=duration + 1.0)
    after_dir = out / "diagnosis_after_experiment"
    after_dir.mkdir(exist_ok=True)
    report = diagnose(nominal, [*recs, rec], output_params=str(after_dir / "improved.yaml"),
                      progress=lambda msg: log(f"      {msg}"), **diagnose_kwargs)
    report.write_json(after_dir / "report.json")
    report.write_html(after_dir / "report.html")
    after_report = report.to_dict()
    info = design["service_response"]
    result = {"ran": True, "criterion": criterion, "reason": why, "design_file": str(design_file),
              "bag": str(out / "bags" / name), "duration_s": duration,
              "hypotheses": [h["name"] for h in design.get("hypotheses", [])],
              "prior_bags": [Path(r.name).name for r in recs] if criterion != "d-optimal"
              else [],
              "parameters": design.get("parameters", []),
              "design": design["criterion"],
              "comparisons": {c["name"]: {"criterion": c["criterion"], "feasible": c["feasible"]}
                              for c in design["comparisons"]},
              "set_aside": dict(design.get("untestable") or {}),
              "design_time_s": design["solve_time_s"], "start": design.get("start"),
              "service_response": info,
              "before": _diagnosis_state(before_report),
              "after": _diagnosis_state(after_report),
              "report_html": str(after_dir / "report.html")}
    state.update(rec_experiment=rec, design_experiment=design, diagnosis_after=report)
    if criterion == "d-optimal":
        fit = fit_grey_box(improved, [state["rec_step"], state["rec_so"], rec], free=free)
        result["relative_stderr"] = {
            n: {"before": hf.relative_stderr.get(n), "after": fit.relative_stderr.get(n),
                "predicted": (design["criterion"].get("predicted_relative_stderr") or {}).get(n)}
            for n in design.get("parameters", [])}
    step.figures = dict(result)
    b, a = result["before"], result["after"]
    end(step, f"{criterion}: criterion {design['criterion']['criterion']:.3f} (best comparison "
              f"{info.get('best_comparison')} {info.get('best_comparison_criterion') or 0:.3f}); "
              f"verdict {b['verdict']} -> {a['verdict']}, effects "
              f"{', '.join(b['effects']) or '-'} -> {', '.join(a['effects']) or '-'}")
    return result


def _steps_table(steps: list[Step]) -> list[dict]:
    return [{"number": s.number, "name": s.name, "ok": s.ok, "seconds": round(s.seconds, 3),
             "error": s.error} for s in steps]


def _has_field(p: Params, name: str) -> bool:
    try:
        p.get(name)
        return True
    except FlexlinkError:
        return False


def _measured_metrics(rec, target: float, tf: float, phi_L: float) -> dict:
    """What the recording shows of a slew: final error, overshoot, residual vibration.

    From the measured (noisy) signals, and from the plant's true state (plant/state topic)
    when the bag has it: the noise floor of the tip sensor is not vibration.
    """
    after = rec.t - rec.t[0] >= tf - 1e-9
    theta_end = _tail_mean(rec.theta)
    tip = rec.tip if rec.tip is not None else np.zeros_like(rec.theta)
    sgn = 1.0 if target >= 0 else -1.0
    out = {"final_error_rad": target - theta_end,
            "overshoot_rad": float(max(0.0, np.max(sgn * (rec.theta - target)))),
            "peak_torque_nm": float(np.max(np.abs(rec.tau))),
            "peak_tip_m": float(np.max(np.abs(tip))),
            "residual_tip_max_m": float(np.max(np.abs(tip[after]))),
            "residual_hub_max_rad": float(np.max(np.abs(rec.theta[after] - theta_end)))}
    true = rec.meta.get("true_state") or {}
    if "theta" in true and "q" in true:
        out["final_error_true_rad"] = float(target - true["theta"][-1])
        out["residual_tip_true_m"] = float(np.max(np.abs(phi_L * np.asarray(true["q"])[after])))
    return out

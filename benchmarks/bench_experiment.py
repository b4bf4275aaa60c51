#!/usr/bin/env python3
"""Does the designed experiment let the finder name effects the standard recordings miss?

Cases: effects the standard three recordings (90 deg step, the 2 s optimized slew, 45 deg
minimum-jerk; 6 s each) leave undetected. Their magnitudes are defined by the standard arm
alone: ``--calibrate`` runs only the standard arm on the bands of CALIBRATION_BANDS, largest
first, and a kind's case band (CASE_BANDS) is the largest at which it is right in at most
20 % of the seeds; no other arm is run on that grid, so the bands do not favour any arm.
Kinds: a breakaway a few % above the sliding level, a delay of a tenth of a millisecond, a
small axis tilt, a small cogging ripple, a backlash (band not calibrated: its diagnoses take
minutes), the plant's clamped-free second mode. Recordings come from the hardware-grade plant
(flexlink_ros.hardware.record, an implementation independent of the candidate effects' code),
with sensor noise in the loop. At equal total recording time (4 x 6 s) and torque budget (the
step's peak torque; tip: ``--budget``), the arms add a fourth recording to the standard three:

* ``standard``: one more standard manoeuvre (a 90 deg minimum-jerk move in 2 s),
* ``prbs`` and ``chirp``: of the design's duration, amplitudes the largest within the same
  torque, tip and travel limits,
* ``designed``: `flexlink_ros.experiment.design_experiment` from the nominal model after the
  standard three (``prior``: their commands), the library effects at the magnitudes those
  leave undecided (`undetected_hypotheses`), each a family over its shapes and a magnitude
  prior around that (`magnitude_prior`), and the mode shape detected against the second mode
  (`conditional_hypotheses`, its level ``--conditional-level`` x the design's), the
  criterion the expected share of the effects the finder names (``detection``); nothing of
  a case is seen,
* ``designed_softmin``: the same hypotheses as points (one shape, one magnitude), the
  soft-min discrimination criterion, the same structured starts,
* ``designed_fixed``: the same from the library's fixed default magnitudes, scored alone,
* ``oracle`` (knows the truth: not a method, a bound on what the budget allows): per case
  kind, commands chosen with the knowledge of the effect (ORACLE_COMMANDS: slow staircase
  dwells and a slow sweep across the travel for a tilt, a servo-rate dither and fast small
  steps for a delay, slow ramps with reversals and dwells for a breakaway, ...), each scaled
  into the same torque, tip, travel and command-rate limits as the designed arm, each the
  fourth recording of its own diagnosis, judged as every arm; the design model's D of the
  case's effect at its true magnitude is reported beside each,
* ``sequential``: the loop of the main job: the standard three diagnosed, the experiment
  designed from that diagnosis' report (its improved model and undecided candidates, its
  noise), recorded, and the four diagnosed (one design per case).

Measure: `flexlink_ros.diagnosis.diagnose` names exactly the right effect set (for the
breakaway cases `stribeck` as well as `stiction`: the hardware's breakaway is a Stribeck curve,
the concealed hardware suite's equivalence). Design time is
reported with a baseline measured in the same run (one 6 s simulation of the nominal model).

    PYTHONPATH=. python benchmarks/bench_experiment.py [--seeds 1,2,3] [--kinds ...] [--workers N]
    PYTHONPATH=. python benchmarks/bench_experiment.py --calibrate [--kinds ...]
    PYTHONPATH=. python benchmarks/bench_experiment.py --smoke
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from concealed_hardware_suite import (CLEAN_HARDWARE, CONCEALS, EQUIVALENT, NOISE,  # noqa: E402
                                      manoeuvres)

from flexlink_ros.params import testbed_params  # noqa: E402

DEG = math.pi / 180
RATE = 50.0
KINDS = ("stiction", "backlash", "input_delay", "gravity", "cogging", "second_mode")
ARMS = ("standard", "prbs", "chirp", "designed", "designed_softmin", "designed_fixed",
        "sequential", "oracle")
#: The arms of a plain run (sequential designs once per case: opt in with --arms)
DEFAULT_ARMS = ("standard", "prbs", "chirp", "designed")
TARGETS = {"designed_right_where_standard_weak_min": 0.80, "standard_weak_max": 0.20,
           "design_time_s_max": 30.0}


#: Magnitude bands the cases are drawn from (log-uniform): per kind, the largest band of
#: CALIBRATION_BANDS at which the *standard* arm names the effect in at most 20 % of the seeds
#: (``--calibrate``, the standard arm alone; docs/experiment.md). This defines the cases
#: ("effects the standard three recordings leave undetected or confused"); it is not tuned
#: for any other arm. Units: stiction, fraction of the breakaway above the Coulomb level;
#: backlash, deg; input delay, s; gravity, rad of tilt (random sign); cogging, N m of ripple
#: amplitude (8 to 36 cycles per revolution, random phase).
CASE_BANDS = {"stiction": (0.02, 0.04), "backlash": (0.01, 0.03), "input_delay": (5e-5, 1e-4),
              "gravity": (1e-4, 2e-4), "cogging": (1e-4, 2e-4)}
#: The grid ``--calibrate`` runs the standard arm on (smallest first).
CALIBRATION_BANDS = {"stiction": ((0.02, 0.04), (0.04, 0.07), (0.07, 0.10)),
                     "backlash": ((0.002, 0.004), (0.004, 0.007), (0.007, 0.01)),
                     "input_delay": ((5e-5, 1e-4), (1e-4, 1.5e-4), (1.5e-4, 2e-4),
                                     (2e-4, 3e-4)),
                     "gravity": ((5e-5, 1e-4), (1e-4, 2e-4), (2e-4, 3e-4), (3e-4, 5e-4),
                                 (5e-4, 1e-3)),
                     "cogging": ((5e-5, 1e-4), (1e-4, 2e-4), (2e-4, 3e-4))}


#: The oracle arm's commands per case kind (names of oracle_command), tried one at a time.
#: sine_5hz and sine_12hz: the best of a scan of faded sines (0.1 to 18 Hz, each scaled into
#: the limits) by the design model's D of the seed-1 case at its true magnitude.
ORACLE_COMMANDS = {"gravity": ("tilt_staircase", "slow_sweep"),
                   "input_delay": ("sine_5hz", "servo_rate_dither"),
                   "stiction": ("ramps_reversals_dwell", "small_stairs"),
                   "cogging": ("slow_sweep", "sine_12hz"),
                   "second_mode": ("mode_sine", "hf_chirp"),
                   "backlash": ("ramps_reversals_dwell", "servo_rate_dither")}


def _mj(s):
    s = np.clip(s, 0.0, 1.0)
    return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5


def _moves(t, plan):
    """theta_c from rest at 0 through (start s, length s, target rad) minimum-jerk moves."""
    out, pos = np.zeros_like(t), 0.0
    for t0, length, target in plan:
        out += (target - pos) * _mj((t - t0) / length)
        pos = target
    return out


def oracle_command(name: str, duration: float, rate: float, travel: float) -> np.ndarray:
    """One oracle command at full scale, from rest at 0 (rad at ``rate``; scaled into the
    limits afterwards). Chosen from the physics of the effect it is meant to show:

    tilt_staircase: dwells at +travel, 0, -travel (gravity torque g_p S0 sin theta, theta = 0
    hanging down, is largest at +-90 deg); slow_sweep: one slow pass -travel -> +travel
    (the hub slides the whole time: a position-dependent torque moves its lag); the moves
    are slow enough (90 deg in 1.6 s, 180 deg in 4 s) for the tip bound of 0.1 L;
    servo_rate_dither: +-A alternating every servo tick (the largest torque change per tick,
    which a delay shifts in time); fast_small_steps: steps of A every 0.1 s;
    ramps_reversals_dwell: slow small ramps, a dwell at every reversal (a breakaway at every
    restart); small_stairs: rest-to-rest moves of travel/8 with dwells; mode_sine: a sine at
    the plant's clamped-free second mode (about 11 Hz); hf_chirp: 5 to 25 Hz; sine_<f>hz: a
    sine of f Hz (faded in and out over 0.3 s).
    """
    t = np.arange(int(round(duration * rate)) + 1) / rate
    fade = np.clip(np.minimum(t, duration - t) / 0.3, 0.0, 1.0)
    if name == "tilt_staircase":
        return _moves(t, [(0.0, 1.6, travel), (2.0, 1.6, 0.0), (4.0, 1.6, -travel)])
    if name == "slow_sweep":
        return _moves(t, [(0.0, 1.6, -travel), (1.8, 4.0, travel)])
    if name.startswith("sine_") and name.endswith("hz"):
        return travel * fade * np.sin(2 * math.pi * float(name[5:-2]) * t)
    if name == "servo_rate_dither":
        return travel * fade * np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    if name == "fast_small_steps":
        k = np.floor(t / 0.1).astype(int)
        return travel * fade * np.where(k % 2 == 0, 1.0, -1.0)
    if name == "ramps_reversals_dwell":
        a, plan, t0, sign = travel / 6, [], 0.1, 1
        while t0 + 0.8 < duration - 0.2:
            plan.append((t0, 0.5, sign * a))
            t0, sign = t0 + 0.5 + 0.3, -sign
        plan.append((t0, 0.3, 0.0))
        return _moves(t, plan)
    if name == "small_stairs":
        a, plan, t0, pos = travel / 8, [], 0.1, 0.0
        while t0 + 0.6 < duration - 0.2:
            pos = pos + a if pos + a <= travel / 2 else 0.0
            plan.append((t0, 0.3, pos))
            t0 += 0.6
        plan.append((t0, 0.3, 0.0))
        return _moves(t, plan)
    if name == "mode_sine":
        return travel * fade * np.sin(2 * math.pi * 11.0 * t)
    if name == "hf_chirp":
        return travel * fade * np.sin(2 * math.pi * (5.0 * t + 0.5 * 20.0 / duration * t ** 2))
    raise ValueError(name)


def truth_hypothesis(P, kind: str, hardware: dict):
    """The library effect (design model) at the case's true magnitude, or None."""
    from flexlink_ros.experiment.hypotheses import _variant
    h = {k.split(".", 1)[1]: v for k, v in hardware.items()}
    values = {"gravity": {"effects.gravity.tilt": h.get("tilt")},
              "input_delay": {"effects.input_delay.delay": h.get("delay")},
              "stiction": {"effects.stiction.breakaway": h.get("breakaway")},
              "cogging": {"effects.cogging.amplitude": h.get("cogging_amplitude"),
                          "effects.cogging.cycles_per_rev": h.get("cogging_cycles"),
                          "effects.cogging.phase": h.get("cogging_phase")}}.get(kind)
    if not values or any(v is None for v in values.values()):
        return None
    return _variant(P, kind, values)


def oracle_commands(P, kind: str, noise: dict, problem) -> dict[str, np.ndarray]:
    """ORACLE_COMMANDS[kind], each scaled into the limits of ``problem`` (the largest factor
    with which the design model, and the model with that kind's library effect, meet the
    torque, tip, travel and command-rate bounds: as the PRBS and the chirp are scaled)."""
    from flexlink_ros.experiment import default_hypotheses
    from flexlink_ros.experiment.design import ExperimentDesign
    hyps = default_hypotheses(P, [kind])
    des = ExperimentDesign(hyps, noise, problem)
    out = {}
    for name in ORACLE_COMMANDS.get(kind, ()):
        c = oracle_command(name, problem.duration, RATE, problem.travel)
        out[name] = des.feasible_scale(lambda x, c=c: x * c) * c
    return out


def model_distances(P, kind: str, hardware: dict, commands: dict, noise: dict, problem,
                    prior) -> dict[str, dict]:
    """The design model's D (joint with the standard three, nuisance refitted) of the case's
    effect at its true magnitude against the base, per command, and the detection level."""
    from flexlink_ros.experiment import Hypothesis
    from flexlink_ros.experiment.design import ExperimentDesign
    h = truth_hypothesis(P, kind, hardware)
    if h is None:
        return {}
    des = ExperimentDesign([Hypothesis("nominal", P), h], noise, problem, prior=prior)
    return {name: {"model_D": des.score(name, c).min_distance,
                   "model_level": des.detection_level} for name, c in commands.items()}


def hardware_effect(kind: str, rng, band: tuple[float, float] | None = None) -> dict:
    """Hardware-plant settings of one seeded case, its magnitude drawn log-uniform in
    ``band`` (default CASE_BANDS[kind]; units there)."""
    P = testbed_params()

    def lu(lo, hi):
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    lo, hi = band or CASE_BANDS.get(kind, (0.0, 0.0))
    if kind == "stiction":
        return {"hardware.breakaway": P.actuator.coulomb * (1 + lu(lo, hi))}
    if kind == "backlash":
        return {"hardware.backlash": lu(lo, hi) * DEG, "hardware.mesh_frequency": lu(50., 80.)}
    if kind == "input_delay":
        return {"hardware.delay": lu(lo, hi)}
    if kind == "gravity":
        return {"hardware.tilt": lu(lo, hi) * (1 if rng.uniform() < 0.5 else -1)}
    if kind == "cogging":
        return {"hardware.cogging_amplitude": lu(lo, hi),
                "hardware.cogging_cycles": int(rng.integers(8, 37)),
                "hardware.cogging_phase": float(rng.uniform(0, 2 * math.pi))}
    if kind == "second_mode":
        return {"hardware.modes": 2, "hardware.mode_shape": "clamped_free",
                "hardware.higher_mode_damping": lu(0.002, 0.005)}
    raise ValueError(kind)


def run_case(case: dict) -> dict:
    """Record the case's four recordings per arm on the hardware plant and diagnose each arm."""
    from flexlink_ros.diagnosis import diagnose
    from flexlink_ros.hardware import record
    from flexlink_ros.simulation import min_jerk
    P = testbed_params()
    duration = case["duration"]
    truth = P.replace({**NOISE, "model.type": "hardware", **CLEAN_HARDWARE, **case["hardware"]})
    std = manoeuvres(duration)
    extra = {"standard": min_jerk(math.pi / 2, 2.0, duration, RATE), **case["commands"]}
    out = {"label": case["label"], "kind": case["kind"], "arms": {}}
    arms = list(case["arms"])
    if "oracle" in arms:   # one diagnosis per oracle command of the case's kind
        i = arms.index("oracle")
        names = [f"oracle:{n}" for n in case["oracle"]]
        arms[i:i + 1] = names
        extra.update({f"oracle:{n}": c for n, c in case["oracle"].items()})

    def seed_of(i):
        return case["seed"] * 1000 + KINDS.index(case["kind"]) * 10 + i
    for arm in arms:
        t0 = time.perf_counter()
        if arm == "sequential":
            extra[arm], info = _sequential_design(P, [
                record(truth, cmd, duration, seed=seed_of(i), name=name)
                for i, (name, cmd) in enumerate(std)], case)
            out["sequential_design"] = info
        recs = []
        for i, (name, cmd) in enumerate(std + [(arm, np.asarray(extra[arm]))]):
            recs.append(record(truth, cmd, duration, seed=seed_of(i), name=name))
        if arm != "sequential":
            t0 = time.perf_counter()
        rep = diagnose(P, recs, n_null=case["n_null"])
        named = sorted(f["effect"] for f in rep.findings)
        # the hardware's breakaway is a Stribeck curve: `stribeck` names it as well as
        # `stiction` does (the concealed hardware suite's equivalence)
        # the second mode comes with the clamped-free first mode (the suite's CONCEALS)
        kinds = [case["kind"]] + list(CONCEALS.get(case["kind"], ()))
        right = [sorted(kinds)] + [sorted([e] + kinds[1:])
                                   for e in EQUIVALENT.get(case["kind"], ())]
        out["arms"][arm] = {"named": named, "verdict": rep.verdict,
                            "right": rep.verdict == "missing_physics" and named in right,
                            "diagnose_s": time.perf_counter() - t0,
                            "missed": _missed_rows(rep, kinds, named)}
        if arm.startswith("oracle:"):
            out["arms"][arm].update(case["oracle_model"].get(arm.split(":", 1)[1], {}))
        print(f"{case['label']} {arm}: {rep.verdict} {named} "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    return out


def _missed_rows(rep, kinds, named) -> dict:
    """For each effect of the case's set the finder did not name: its candidate row of the
    last round it was scored in (why it was not accepted: delta BIC, held-out, share)."""
    d = rep.to_dict()
    rows = [r for r in d.get("candidates", []) if isinstance(r, dict)]
    thresholds = {n.get("round"): n.get("threshold")
                  for n in ((d.get("null") or {}).get("rounds") or []) if isinstance(n, dict)}
    out = {}
    for e in kinds:
        if e in named:
            continue
        mine = [r for r in rows if r.get("effect") == e]
        if mine:
            r = max(mine, key=lambda r: int(r.get("round", 0)))
            out[e] = {k: r.get(k) for k in ("round", "applicable", "screened_delta_bic",
                                            "delta_bic", "heldout_improvement",
                                            "explained_share", "accepted")}
            # the round's acceptance threshold on delta BIC (BIC and the screening's null)
            out[e]["threshold"] = thresholds.get(r.get("round"))
    return out


def _sequential_design(P, recs, case):
    """Diagnose the standard three, design the experiment from that report."""
    from flexlink_ros.diagnosis import diagnose
    from flexlink_ros.experiment import design_experiment, hypotheses_from_report
    first = diagnose(P, recs, n_null=case["n_null"]).to_dict()
    hyps = hypotheses_from_report(first, P)
    noise = {k: v for k, v in (first.get("noise") or {}).items()
             if isinstance(v, float) and v > 0}
    d = design_experiment(hyps, noise, case["problem"], slew=case["slew"])
    return d.theta_c, {"first_verdict": first["verdict"],
                       "first_named": sorted(f["effect"] for f in first["findings"]),
                       "hypotheses": [h.name for h in d.hypotheses],
                       "criterion": d.score.criterion, "design_time_s": d.design_time_s,
                       "set_aside": d.extra.get("untestable", {})}


def case_rng(seed: int, kind: str):
    """The magnitude draw of one case: its own stream per (seed, kind), so a case is the same
    in ``--calibrate`` and in any run of a subset of kinds."""
    return np.random.default_rng([7000 + seed, KINDS.index(kind)])


def _run_all(cases, workers):
    workers = min(workers, len(cases))
    if workers == 1:
        return [run_case(c) for c in cases]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(run_case, cases))


def calibrate(seeds, kinds, args) -> int:
    """The standard arm alone on the bands of CALIBRATION_BANDS, largest first; per kind the
    chosen band: the first (largest) at which it is right in at most
    TARGETS['standard_weak_max'] of the seeds (the smaller ones are then not run)."""
    n_null = args.n_null if args.n_null is not None else 20
    t0, load_start = time.perf_counter(), os.getloadavg()
    bands, chosen = {}, {}
    for k in kinds:
        bands[k] = []
        for band in reversed(CALIBRATION_BANDS[k]):
            cases = [{"label": f"s{s} {k} {band}", "seed": s, "kind": k, "duration": 6.0,
                      "hardware": hardware_effect(k, case_rng(s, k), band), "commands": {},
                      "arms": ["standard"], "n_null": n_null} for s in seeds]
            rows = _run_all(cases, args.workers)
            right = float(np.mean([r["arms"]["standard"]["right"] for r in rows]))
            bands[k].append({"band": list(band), "standard_right": right,
                             "cases": [{"seed": c["seed"], "hardware": c["hardware"],
                                        **r["arms"]["standard"]} for c, r in zip(cases, rows)]})
            print(f"calibrate {k} {band}: standard right {right:.2f} "
                  f"{[r['arms']['standard']['named'] for r in rows]} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
            if right <= TARGETS["standard_weak_max"]:
                chosen[k] = list(band)
                break
    out = {"benchmark": "bench_experiment", "mode": "calibrate", "seeds": seeds,
           "kinds": kinds, "n_null": n_null, "bands": bands, "chosen_bands": chosen,
           "wall_s": time.perf_counter() - t0,
           "load_average_1_5_15_min": {"start": list(load_start), "end": list(os.getloadavg())}}
    text = json.dumps(out, default=float)
    print(text)
    if args.json:
        Path(args.json).write_text(text)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--arms", default=",".join(DEFAULT_ARMS),
                    help=f"of {','.join(ARMS)} (default %(default)s)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--n-null", type=int, default=None, help="null replicas of the diagnosis")
    ap.add_argument("--smoke", action="store_true",
                    help="one 2 s case, the designed arm only, two hypotheses, a tiny null")
    ap.add_argument("--budget", choices=("step", "model"), default="model",
                    help="limits of the added recordings: the 90 deg step's peak torque and "
                    "the design model's tip range 0.1 L (model, default) or the step's peak "
                    "torque and peak tip (step: as far as the standard recordings go)")
    ap.add_argument("--shapes", choices=("points", "families"), default="families",
                    help="the designed arm's hypotheses: one shape per effect (points) or the "
                    "Stribeck widths, second-mode frequencies and cogging periods as families "
                    "(default %(default)s)")
    ap.add_argument("--criterion", choices=("detection", "discrimination"),
                    default="detection", help="the designed arm's criterion (default "
                    "%(default)s; designed_softmin is always discrimination on points)")
    ap.add_argument("--loop-noise", type=int, default=0, metavar="K",
                    help="the designed arm's sensor-noise draws through the loop per command "
                    "(ExperimentProblem.loop_noise_draws; default %(default)s: noise-free)")
    ap.add_argument("--magnitudes", choices=("prior", "point"), default="prior",
                    help="the designed arm's magnitudes: a prior around the undecided ones "
                    "(magnitude_prior) or those alone (default %(default)s)")
    ap.add_argument("--conditional-level", type=float, default=1.0, metavar="F",
                    help="the designed arm's level for the mode shape against the second "
                    "mode, in units of the design's detection level (default %(default)s; "
                    "the finder's second-round null threshold is about 4 x it)")
    ap.add_argument("--calibrate", action="store_true",
                    help="the standard arm alone on every band of CALIBRATION_BANDS: which "
                    "magnitudes it misses (how CASE_BANDS are chosen)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        print(f"error: --seeds {args.seeds!r}: comma-separated integers", file=sys.stderr)
        return 2
    kinds = [k for k in args.kinds.split(",") if k]
    arms = [a for a in args.arms.split(",") if a]
    bad = [k for k in kinds if k not in KINDS] + [a for a in arms if a not in ARMS]
    if bad or args.workers < 1:
        print(f"error: unknown kinds/arms {bad} or --workers < 1", file=sys.stderr)
        return 2
    if not (math.isfinite(args.conditional_level) and args.conditional_level > 0):
        print(f"error: --conditional-level {args.conditional_level}: must be > 0",
              file=sys.stderr)
        return 2
    if args.calibrate:
        return calibrate(seeds, [k for k in kinds if k in CALIBRATION_BANDS], args)
    from flexlink_ros.experiment import (ExperimentProblem, conditional_hypotheses,
                                         default_hypotheses, design_experiment,
                                         magnitude_prior, undetected_hypotheses)
    from flexlink_ros.simulation import min_jerk, simulate, step
    duration, n_null = 6.0, args.n_null
    problem = ExperimentProblem()
    if args.smoke:
        seeds, kinds, arms = seeds[:1], ["stiction"], ["designed"]
        duration, n_null = 2.0, 2 if n_null is None else n_null
        problem = ExperimentProblem(duration=2.0, intervals=4, max_iterations=1)
    P = testbed_params()
    base = default_hypotheses(P, [])[0].params   # the design model: noise-free reference plant
    t0 = time.perf_counter()
    ref = simulate(base, step(math.pi / 2, duration, RATE), duration)
    baseline_s = time.perf_counter() - t0
    # the budget of every added recording: the standard 90 deg step's peak torque, and the
    # design model's tip range or (--budget step) the step's peak tip deflection
    from dataclasses import replace
    problem = replace(problem, torque_limit=float(np.max(np.abs(ref.tau))),
                      tip_limit=float(np.max(np.abs(ref.tip))) if args.budget == "step" else None)
    slew = np.asarray(json.loads((ROOT / "bags" / "designs" / "high_fidelity_90deg_2s.json")
                                 .read_text())["theta_c"])
    noise = {"theta": NOISE["sensor.noise_theta"], "tip": NOISE["sensor.noise_tip"]}
    hyps = default_hypotheses(P, ["stiction"] if args.smoke else None,
                              families=args.shapes == "families")
    prior = [cmd for _, cmd in manoeuvres(duration)]
    # the designed arm: after the standard three (their commands are known before any
    # recording), the library effects at the largest magnitudes those leave undecided, as
    # families over their shapes and a magnitude prior around those (a Bayesian design)
    t0 = time.perf_counter()
    hyps_u, undetected = undetected_hypotheses(hyps, noise, problem, prior)
    if args.criterion == "detection":   # the mode shape once a second mode is accepted
        hyps_u = conditional_hypotheses(hyps_u, args.conditional_level)
    if args.magnitudes == "prior":
        hyps_u = magnitude_prior(hyps_u)
    design = design_experiment(hyps_u, {**noise, "theta_dot": NOISE["sensor.noise_theta_dot"]},
                               replace(problem, criterion=args.criterion,
                                       loop_noise_draws=args.loop_noise),
                               slew=slew, prior=prior)
    design_time_s = time.perf_counter() - t0
    from flexlink_ros.experiment import chirp, prbs
    commands = {"designed": design.theta_c,
                "prbs": prbs(design.extra["prbs_amplitude_rad"], duration, RATE, problem.seed),
                "chirp": chirp(design.extra["chirp_amplitude_rad"], duration, RATE)}
    softmin = None
    if "designed_softmin" in arms:   # the earlier design: points, soft-min discrimination
        pts = default_hypotheses(P, None)
        pts_u, _ = undetected_hypotheses(pts, noise, problem, prior)
        softmin = design_experiment(pts_u, noise, replace(problem, primitives=True),
                                    slew=slew, prior=prior)
        commands["designed_softmin"] = softmin.theta_c
    fixed = None
    if "designed_fixed" in arms:   # the library-default magnitudes, the command scored alone
        fixed = design_experiment(hyps, noise, problem, slew=slew)
        commands["designed_fixed"] = fixed.theta_c
    oracle = {k: oracle_commands(base, k, noise, problem) for k in kinds} \
        if "oracle" in arms else {}
    cases = []
    for s in seeds:
        for k in kinds:
            hw = hardware_effect(k, case_rng(s, k))
            model = model_distances(base, k, hw, {
                **oracle.get(k, {}), **commands,
                "standard": min_jerk(math.pi / 2, 2.0, duration, RATE)}, noise, problem,
                prior) if "oracle" in arms else {}
            cases.append({"label": f"s{s} {k}", "seed": s, "kind": k, "duration": duration,
                          "hardware": hw, "commands": commands,
                          "oracle": oracle.get(k, {}), "oracle_model": model,
                          "arms": arms, "n_null": n_null if n_null is not None else 20,
                          "problem": problem, "slew": slew})
    t1 = time.perf_counter()
    load_start = os.getloadavg()
    workers = min(args.workers, len(cases))
    rows = _run_all(cases, workers)
    if "oracle" in arms:   # right if any oracle command of the case is (best of its kind's)
        for r in rows:
            tried = {a: v for a, v in r["arms"].items() if a.startswith("oracle:")}
            r["arms"]["oracle"] = {"right": any(v["right"] for v in tried.values()),
                                   "tried": sorted(tried)}
    frac = {a: float(np.mean([r["arms"][a]["right"] for r in rows])) for a in arms}
    by_kind = {k: {a: float(np.mean([r["arms"][a]["right"] for r in rows if r["kind"] == k]))
                   for a in arms} for k in kinds}
    oracle_rows = {r["label"]: {a.split(":", 1)[1]: {
        "right": v["right"], "named": v["named"], "verdict": v["verdict"],
        **({"model_D": v["model_D"], "model_level": v["model_level"]} if "model_D" in v else {})}
        for a, v in r["arms"].items() if a.startswith("oracle:")} for r in rows}
    model_D_of_arms = {c["label"]: {a: m["model_D"] for a, m in c["oracle_model"].items()
                                    if a in commands} for c in cases if c["oracle_model"]}
    weak = [k for k in kinds if by_kind[k].get("standard", 1.0) <= TARGETS["standard_weak_max"]]
    weak_rows = [r for r in rows if r["kind"] in weak]
    designed_weak = (float(np.mean([r["arms"]["designed"]["right"] for r in weak_rows]))
                     if weak_rows and "designed" in arms else None)
    figures = {"cases": len(rows), "right_fraction": frac, "right_by_kind": by_kind,
               "oracle": oracle_rows if "oracle" in arms else None,
               "model_D_of_the_arms_commands": model_D_of_arms or None,
               "oracle_peaks": {k: {n: {"theta_c_max_rad": float(np.max(np.abs(c))),
                                        "rate_max_rad_s": float(np.max(np.abs(np.diff(c))) * RATE)}
                                    for n, c in v.items()} for k, v in oracle.items()} or None,
               "standard_weak_kinds": weak, "designed_right_where_standard_weak": designed_weak,
               "design": {"criterion_name": args.criterion, "magnitudes": args.magnitudes,
                          "conditional_level": args.conditional_level,
                          "loop_noise_draws": args.loop_noise,
                          "criterion": design.score.criterion,
                          "detection_probability": design.score.detection,
                          "primitives": design.extra.get("primitives"),
                          "detection_level": design.extra.get("detection_level"),
                          "min_distance": design.score.min_distance,
                          "worst_pair": list(design.score.worst_pair),
                          "distances": design.score.distances,
                          "comparisons": {c.name: {"criterion": c.criterion,
                                                   "min_distance": c.min_distance,
                                                   "worst_pair": list(c.worst_pair),
                                                   "distances": c.distances}
                                          for c in design.comparisons},
                          "undetected": undetected,
                          "time_s": design_time_s, "baseline_simulation_s": baseline_s,
                          "time_in_baseline_simulations": design_time_s / baseline_s,
                          "simulations": design.evaluations + undetected["simulations"],
                          "start": design.extra["start"],
                          "shapes": args.shapes,
                          "prbs_amplitude_rad": design.extra["prbs_amplitude_rad"],
                          "chirp_amplitude_rad": design.extra["chirp_amplitude_rad"]},
               "diagnose_wall_s": time.perf_counter() - t1,
               "load_average_1_5_15_min": {"start": list(load_start),
                                           "end": list(os.getloadavg())}}
    if softmin is not None:
        figures["design_softmin"] = {"criterion": softmin.score.criterion,
                                     "worst_pair": list(softmin.score.worst_pair),
                                     "start": softmin.extra["start"],
                                     "time_s": softmin.design_time_s}
    if fixed is not None:
        figures["design_fixed"] = {"criterion": fixed.score.criterion,
                                   "min_distance": fixed.score.min_distance,
                                   "worst_pair": list(fixed.score.worst_pair),
                                   "time_s": fixed.design_time_s}
    if "sequential" in arms and weak_rows:
        figures["sequential_right_where_standard_weak"] = float(
            np.mean([r["arms"]["sequential"]["right"] for r in weak_rows]))
    met = {"designed_right_where_standard_weak": designed_weak is not None and
           designed_weak >= TARGETS["designed_right_where_standard_weak_min"],
           "designed_beats_prbs": "prbs" in frac and "designed" in frac and
           frac["designed"] > frac["prbs"],
           "designed_beats_chirp": "chirp" in frac and "designed" in frac and
           frac["designed"] > frac["chirp"],
           "design_time_s": design_time_s <= TARGETS["design_time_s_max"]}
    out = {"benchmark": "bench_experiment", "plant": "flexlink_ros.hardware", "smoke": args.smoke,
           "budget": {"name": args.budget, "torque_limit_nm": design.torque_limit,
                      "tip_limit_m": design.tip_limit},
           "seeds": seeds, "kinds": kinds, "arms": arms, "workers": workers,
           "machine_note": "design_time_s measured on this machine in this run; target is for a "
           "quiet 2-core machine: compare time_in_baseline_simulations",
           "figures": figures, "targets": TARGETS, "met": met, "rows": rows}
    text = json.dumps(out, default=float)
    print(text)
    if args.json:
        Path(args.json).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

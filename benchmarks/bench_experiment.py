#!/usr/bin/env python3
"""Does the designed experiment let the finder name effects the standard recordings miss?

Cases: effects the standard three recordings (90 deg step, the 2 s optimized slew, 45 deg
minimum-jerk; 6 s each) leave undetected or confused, at small seeded magnitudes: a breakaway
10-25 % above the sliding level, a backlash of 0.01-0.03 deg, a delay of 0.3-1 ms, an axis tilt
of 0.2-0.6 mrad, a second link mode (the plant's clamped-free second mode). Recordings come
from the hardware-grade plant (flexlink_ros.hardware.record, an implementation independent of
the candidate effects' code), with sensor noise in the loop. At equal total recording time
(4 x 6 s) and torque budget, four arms add a fourth recording to the standard three:

* ``standard``: one more standard manoeuvre (a 90 deg minimum-jerk move in 2 s),
* ``prbs`` and ``chirp``: of the design's duration, amplitudes the largest within the same
  torque, tip and travel limits,
* ``designed``: `flexlink_ros.experiment.design_experiment` from the nominal model alone (the
  library's default hypotheses),
* ``sequential``: the loop of the main job: the standard three diagnosed, the experiment
  designed from that diagnosis' report (its improved model and undecided candidates, its
  noise), recorded, and the four diagnosed (one design per case).

Measure: `flexlink_ros.diagnosis.diagnose` names exactly the right effect set (for the
breakaway cases `stribeck` as well as `stiction`: the hardware's breakaway is a Stribeck curve,
the concealed hardware suite's equivalence). Design time is
reported with a baseline measured in the same run (one 6 s simulation of the nominal model).

    PYTHONPATH=. python benchmarks/bench_experiment.py [--seeds 1,2,3] [--kinds ...] [--workers N]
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

from concealed_hardware_suite import (CLEAN_HARDWARE, EQUIVALENT, NOISE,  # noqa: E402
                                      manoeuvres)

from flexlink_ros.params import testbed_params  # noqa: E402

DEG = math.pi / 180
RATE = 50.0
KINDS = ("stiction", "backlash", "input_delay", "gravity", "second_mode")
ARMS = ("standard", "prbs", "chirp", "designed", "sequential")
#: The arms of a plain run (sequential designs once per case: opt in with --arms)
DEFAULT_ARMS = ("standard", "prbs", "chirp", "designed")
TARGETS = {"designed_right_where_standard_weak_min": 0.80, "standard_weak_max": 0.20,
           "design_time_s_max": 30.0}


def hardware_effect(kind: str, rng) -> dict:
    """Hardware-plant settings of one seeded case (magnitudes small against the noise)."""
    P = testbed_params()

    def lu(lo, hi):
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    if kind == "stiction":
        return {"hardware.breakaway": P.actuator.coulomb * (1 + lu(0.10, 0.25))}
    if kind == "backlash":
        return {"hardware.backlash": lu(0.01, 0.03) * DEG, "hardware.mesh_frequency": lu(50., 80.)}
    if kind == "input_delay":
        return {"hardware.delay": lu(3e-4, 1e-3)}
    if kind == "gravity":
        return {"hardware.tilt": lu(2e-4, 6e-4) * (1 if rng.uniform() < 0.5 else -1)}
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

    def seed_of(i):
        return case["seed"] * 1000 + KINDS.index(case["kind"]) * 10 + i
    for arm in case["arms"]:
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
        right = [[case["kind"]]] + [[e] for e in EQUIVALENT.get(case["kind"], ())]
        out["arms"][arm] = {"named": named, "verdict": rep.verdict,
                            "right": rep.verdict == "missing_physics" and named in right,
                            "diagnose_s": time.perf_counter() - t0}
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
    from flexlink_ros.experiment import ExperimentProblem, default_hypotheses, design_experiment
    from flexlink_ros.simulation import simulate, step
    duration, n_null = 6.0, args.n_null
    problem = ExperimentProblem()
    if args.smoke:
        seeds, kinds, arms = seeds[:1], ["stiction"], ["designed"]
        duration, n_null = 2.0, 2 if n_null is None else n_null
        problem = ExperimentProblem(duration=2.0, intervals=4, max_iterations=1)
    P = testbed_params()
    t0 = time.perf_counter()
    simulate(P, step(math.pi / 2, duration, RATE), duration)
    baseline_s = time.perf_counter() - t0
    slew = np.asarray(json.loads((ROOT / "bags" / "designs" / "high_fidelity_90deg_2s.json")
                                 .read_text())["theta_c"])
    hyps = default_hypotheses(P, ["stiction"] if args.smoke else None)
    design = design_experiment(hyps, {"theta": NOISE["sensor.noise_theta"],
                                                       "tip": NOISE["sensor.noise_tip"]},
                               problem, slew=slew)
    from flexlink_ros.experiment import chirp, prbs
    commands = {"designed": design.theta_c,
                "prbs": prbs(design.extra["prbs_amplitude_rad"], duration, RATE, problem.seed),
                "chirp": chirp(design.extra["chirp_amplitude_rad"], duration, RATE)}
    cases = []
    for s in seeds:
        rng = np.random.default_rng(7000 + s)
        for k in kinds:
            cases.append({"label": f"s{s} {k}", "seed": s, "kind": k, "duration": duration,
                          "hardware": hardware_effect(k, rng), "commands": commands,
                          "arms": arms, "n_null": n_null if n_null is not None else 20,
                          "problem": problem, "slew": slew})
    t1 = time.perf_counter()
    load_start = os.getloadavg()
    workers = min(args.workers, len(cases))
    if workers == 1:
        rows = [run_case(c) for c in cases]
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            rows = list(pool.map(run_case, cases))
    frac = {a: float(np.mean([r["arms"][a]["right"] for r in rows])) for a in arms}
    by_kind = {k: {a: float(np.mean([r["arms"][a]["right"] for r in rows if r["kind"] == k]))
                   for a in arms} for k in kinds}
    weak = [k for k in kinds if by_kind[k].get("standard", 1.0) <= TARGETS["standard_weak_max"]]
    weak_rows = [r for r in rows if r["kind"] in weak]
    designed_weak = (float(np.mean([r["arms"]["designed"]["right"] for r in weak_rows]))
                     if weak_rows and "designed" in arms else None)
    figures = {"cases": len(rows), "right_fraction": frac, "right_by_kind": by_kind,
               "standard_weak_kinds": weak, "designed_right_where_standard_weak": designed_weak,
               "design": {"criterion": design.score.criterion,
                          "comparisons": {c.name: c.criterion for c in design.comparisons},
                          "time_s": design.design_time_s, "baseline_simulation_s": baseline_s,
                          "time_in_baseline_simulations": design.design_time_s / baseline_s,
                          "simulations": design.evaluations, "start": design.extra["start"]},
               "diagnose_wall_s": time.perf_counter() - t1,
               "load_average_1_5_15_min": {"start": list(load_start),
                                           "end": list(os.getloadavg())}}
    if "sequential" in arms and weak_rows:
        figures["sequential_right_where_standard_weak"] = float(
            np.mean([r["arms"]["sequential"]["right"] for r in weak_rows]))
    met = {"designed_right_where_standard_weak": designed_weak is not None and
           designed_weak >= TARGETS["designed_right_where_standard_weak_min"],
           "designed_beats_prbs": "prbs" in frac and "designed" in frac and
           frac["designed"] > frac["prbs"],
           "designed_beats_chirp": "chirp" in frac and "designed" in frac and
           frac["designed"] > frac["chirp"],
           "design_time_s": design.design_time_s <= TARGETS["design_time_s_max"]}
    out = {"benchmark": "bench_experiment", "plant": "flexlink_ros.hardware", "smoke": args.smoke,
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

#!/usr/bin/env python3
"""The finder on recordings it was not built from: a concealed suite on the hardware-grade plant.

The recordings come from flexlink_ros.hardware (an independent implementation of the testbed:
clamped-free modes, compliant gear mesh, Stribeck friction, amplifier, sensors), not from the
reference plant whose terms the candidate effects are written in. The nominal model the finder
gets is the reference testbed (config/testbed.yaml), partly mistuned. Per case three recordings
(a 90 deg step, the optimized 2 s slew of bags/designs/high_fidelity_90deg_2s.json, a 45 deg
minimum-jerk move; 6 s each, 50 Hz) with sensor noise in the loop.

Cases per seed (15; 45 over the default 3 seeds): 4 clean (the hardware plant with only the
physics the nominal model has), 7 library effects (rotating so that every one appears), 1 pair,
3 effects outside the library (rotating over 6). The clean hardware's one mode has eq. 3's
polynomial shape; the second_mode case switches the hardware to its clamped-free modes, so it
conceals two effects, the second mode and the first mode's clamped-free shape (truth
{second_mode, mode_shape}; `mode_shape` rides with it and is not rotated on its own, which
keeps every other case and the seeds' draws). Magnitudes are drawn (seeded), small against
the noise. A case is fully right when the verdict and the named effect set are right; an
out-of-library case is right when it is 'unexplained' with no library effect named.

Runs on all cores (concurrent.futures.ProcessPoolExecutor) or, with --scheduler ADDRESS, on a
Dask distributed cluster. Prints one JSON object: per case the truth and the finding, the
summary figures, the targets and their met flags.

    PYTHONPATH=. python benchmarks/concealed_hardware_suite.py [--seeds 1,2,3] [--workers N]
    PYTHONPATH=. python benchmarks/concealed_hardware_suite.py --smoke
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from flexlink_ros.params import HARDWARE_SCHEMA, testbed_params  # noqa: E402

DEG = math.pi / 180
RATE = 50.0
DURATION = 6.0
NOISE = {"sensor.noise_theta": 3e-4, "sensor.noise_theta_dot": 3e-3, "sensor.noise_tip": 2e-4}
#: Tip sensor of the second_mode case, m (1 sigma): a precise one, no draw (the seeds' draws stay)
PRECISE_TIP_NOISE = 3e-5
#: The hardware plant with only the physics the nominal model has (one mode, rigid mesh, no
#: backlash, plain Coulomb friction, ideal amplifier, no cogging): the "clean" testbed.
CLEAN_HARDWARE = {"hardware.modes": 1, "hardware.mode_shape": "polynomial", "hardware.mesh_frequency": 0.0, "hardware.backlash": 0.0,
                  "hardware.breakaway": 0.0, "hardware.current_lag": 0.0,
                  "hardware.torque_limit": 0.0, "hardware.dac_bits": 0,
                  "hardware.cogging_amplitude": 0.0, "hardware.ripple_amplitude": 0.0,
                  "hardware.delay": 0.0, "hardware.tilt": 0.0,
                  "hardware.velocity": "tachometer"}
LIBRARY = ("coulomb_friction", "stiction", "backlash", "torque_saturation", "input_delay",
           "second_mode", "gravity", "cogging", "encoder_quantization", "flexible_mode",
           "centrifugal_stiffening", "differenced_velocity", "mode_shape")
#: The effects a case may switch on alone, rotated over the seeds (LIBRARY without mode_shape).
ROTATED = tuple(e for e in LIBRARY if e != "mode_shape")
#: Effects a case's hardware change brings with it: the second mode exists only among the
#: hardware's clamped-free modes, so the first mode's shape changes with it.
CONCEALS = {"second_mode": ("mode_shape",)}
OUT_OF_LIBRARY = ("tip_drift", "tip_gain_error", "ripple_in_time", "dac_quantization",
                  "position_ripple", "tip_sensor_lag")
#: Library names that are equally right for a case's effect: the hardware breaks away on a
#: Stribeck curve, which `stiction` (its vs -> 0 limit) and `stribeck` both describe.
EQUIVALENT = {"stiction": ("stribeck",)}
PAIRS = (("coulomb_friction", "input_delay"), ("stiction", "gravity"), ("backlash", "cogging"))
TARGETS = {"library_fully_right_min": 0.95, "clean_false_alarms_max": 0,
           "out_of_library_unexplained_min": 0.90, "parameter_error_median_max": 0.10}


def manoeuvres(duration: float = DURATION) -> list[tuple[str, np.ndarray]]:
    """(name, command) of the three recordings of a case."""
    from flexlink_ros.simulation import min_jerk, step
    n = int(round(duration * RATE)) + 1
    design = json.loads((ROOT / "bags" / "designs" / "high_fidelity_90deg_2s.json").read_text())
    slew = np.full(n, design["theta_c"][-1])
    m = min(n, len(design["theta_c"]))
    slew[:m] = design["theta_c"][:m]
    return [("step90", step(math.pi / 2, duration, RATE)), ("slew90_2s", slew),
            ("minjerk45", min_jerk(math.pi / 4, 2.0, duration, RATE))]


# -- the cases -----------------------------------------------------------------------------------

def _effect(name: str, rng, P) -> tuple[dict, dict, dict, dict]:
    """(hardware updates, nominal updates, true values of the finding, extra perturbations)."""
    def lu(lo, hi):
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    cd = P.actuator.coulomb
    if name == "coulomb_friction":
        return {}, {"actuator.coulomb": 0.0}, {"actuator.coulomb": cd}, {}
    if name == "stiction":   # the hardware's friction is a Stribeck curve (exponent 2)
        bk = cd * (1 + lu(0.2, 0.5))
        vs = HARDWARE_SCHEMA["stribeck_velocity"].default
        return {"hardware.breakaway": bk}, {}, {"effects.stiction.breakaway": bk,
                                                "effects.stribeck.static": bk,
                                                "effects.stribeck.velocity": vs}, {}
    if name == "backlash":
        w = lu(0.02, 0.05) * DEG
        return ({"hardware.backlash": w, "hardware.mesh_frequency": lu(50.0, 80.0)}, {},
                {"effects.backlash.width": w}, {})
    if name == "torque_saturation":
        lim = lu(1.90, 1.95)  # the 90 deg step asks for about 1.98 N m
        return {"hardware.torque_limit": lim}, {}, {"effects.torque_saturation.limit": lim}, {}
    if name == "input_delay":
        d = lu(1.5e-3, 4e-3)
        return {"hardware.delay": d}, {}, {"effects.input_delay.delay": d}, {}
    if name == "second_mode":
        # seen by a precise tip sensor (issue 18's case: 0.02-0.04 mm); at the suite's 0.2 mm
        # the second mode's ringing is below what its four parameters cost (docs/diagnosis.md)
        return {"hardware.modes": 2, "hardware.mode_shape": "clamped_free",
                "hardware.higher_mode_damping": lu(0.002, 0.005),
                "sensor.noise_tip": PRECISE_TIP_NOISE}, {}, {}, {}
    if name == "gravity":
        tilt = lu(5e-4, 1.5e-3) * (1 if rng.uniform() < 0.5 else -1)
        return {"hardware.tilt": tilt}, {}, {"effects.gravity.tilt": tilt}, {}
    if name == "cogging":
        a, n = lu(3e-4, 8e-4), int(rng.integers(8, 37))
        return ({"hardware.cogging_amplitude": a, "hardware.cogging_cycles": n,
                 "hardware.cogging_phase": float(rng.uniform(0, 2 * math.pi))}, {},
                {"effects.cogging.amplitude": a, "effects.cogging.cycles_per_rev": float(n)}, {})
    if name == "encoder_quantization":
        return {"sensor.encoder_counts": int(rng.choice([8192, 16384]))}, {}, {}, {}
    if name == "flexible_mode":
        return {}, {"model.type": "second_order"}, {}, {}
    if name == "centrifugal_stiffening":
        return {}, {"model.centrifugal_stiffening": False}, {}, {}
    # outside the library: perturbations through the hardware plant's own options and hooks
    if name == "tip_drift":
        return {}, {}, {}, {"tip_drift": lu(5e-5, 1.5e-4)}        # m/s, tip sensor offset
    if name == "tip_gain_error":
        return {}, {}, {}, {"tip_gain": 1 + lu(0.03, 0.08) * (1 if rng.uniform() < .5 else -1)}
    if name == "ripple_in_time":
        return {}, {}, {}, {"ripple": (lu(0.005, 0.012), float(rng.uniform(3.0, 7.0)),
                                       float(rng.uniform(0, 2 * math.pi)))}
    if name == "dac_quantization":
        return {"hardware.torque_limit": 3.0, "hardware.dac_bits": int(rng.choice([8, 9]))}, {}, {}, {}
    if name == "position_ripple":
        return {"hardware.ripple_amplitude": lu(0.01, 0.03),
                "hardware.ripple_cycles": int(rng.integers(3, 9))}, {}, {}, {}
    if name == "differenced_velocity":
        return {"hardware.velocity": "difference"}, {}, {}, {}
    if name == "tip_sensor_lag":   # a first-order low-pass in the tip sensor's electronics
        return {}, {}, {}, {"tip_lag": lu(0.004, 0.012)}
    raise ValueError(name)


def build_cases(seed: int) -> list[dict]:
    """15 cases of one seed (see the module docstring); library effects rotate with the seed."""
    rng = np.random.default_rng(1000 + seed)
    P = testbed_params()
    cases = []

    def mistune(i):
        if i % 2 == 0:
            return {}
        return {"actuator.viscous": P.actuator.viscous * (1 + rng.uniform(-0.3, 0.3)),
                "link.tip_mass": P.link.tip_mass * (1 + rng.uniform(-0.08, 0.08))}

    def add(label, effects, kind):
        hw, nom, true, extra = dict(CLEAN_HARDWARE), {}, {}, {}
        for e in effects:
            h, n, t, x = _effect(e, rng, P)
            hw.update(h)
            nom.update(n)
            true.update(t)
            extra.update(x)
        mis = mistune(len(cases))
        concealed = list(effects) + [c for e in effects for c in CONCEALS.get(e, ())]
        expected = sorted(set(concealed)) if kind == "library" else []
        accepted = [expected] + [sorted(alt if e == name else e for e in expected)
                                 for name in expected for alt in EQUIVALENT.get(name, ())]
        cases.append({"label": f"s{seed} {label}", "seed": seed, "kind": kind,
                      "hardware": hw, "nominal": {**mis, **nom}, "mistuned": sorted(mis),
                      "expected": expected, "accepted": accepted, "true_values": true,
                      "extra": extra})

    for k in range(4):
        add(f"clean-{k}", [], "clean")
    r = seed % 3
    lib = [ROTATED[(r * 7 + j) % len(ROTATED)] for j in range(7)]
    for e in lib:
        add(e, [e], "library")
    a, b = PAIRS[r]
    add(f"{a} + {b}", [a, b], "library")
    for j in range(3):
        e = OUT_OF_LIBRARY[(3 * r + j) % len(OUT_OF_LIBRARY)]
        add(f"out_of_library: {e}", [e], "out_of_library")
    return cases


# -- one case --------------------------------------------------------------------------------

def _params(base, updates):
    return base.replace(updates) if updates else base


def make_recordings(case: dict, duration: float = DURATION):
    """The case's recordings from the hardware plant (and its out-of-library perturbations)."""
    from flexlink_ros.hardware import record
    from flexlink_ros.params import dump_params
    from flexlink_ros.recording import Recording
    from flexlink_ros.simulation import simulate
    P = testbed_params()
    truth = _params(P, {**NOISE, "model.type": "hardware", **case["hardware"]})
    x = case["extra"]
    out = []
    for i, (name, cmd) in enumerate(manoeuvres(duration)):
        seed = case["seed"] * 100000 + (case.get("label_seed", 0) % 1000) * 10 + i
        if "ripple" in x:   # a torque ripple in time: the loop's disturbance hook
            a, f, ph = x["ripple"]
            res = simulate(truth.replace({"sensor.seed": seed}), cmd, duration,
                           torque_disturbance=lambda t: a * math.sin(2 * math.pi * f * t + ph))
            rec = Recording.from_sim(res, name=name, params_yaml=dump_params(truth), rate=RATE)
        else:
            rec = record(truth, cmd, duration, seed=seed, name=name)
        if "tip_drift" in x:
            rec.tip = rec.tip + x["tip_drift"] * rec.t
        if "tip_gain" in x:
            rec.tip = rec.tip * x["tip_gain"]
        if "tip_lag" in x:   # exact discretisation of dy/dt = (u - y) / T on the tick grid
            a = math.exp(-1.0 / (RATE * x["tip_lag"]))
            y = np.empty_like(rec.tip)
            y[0] = rec.tip[0]
            for k in range(1, y.size):
                y[k] = a * y[k - 1] + (1 - a) * rec.tip[k]
            rec.tip = y
        rec.name = name
        out.append(rec)
    return out


def run_case(case: dict, duration: float = DURATION, n_null: int | None = None,
             candidates: tuple | None = None, options: dict | None = None) -> dict:
    """Diagnose one case; returns the truth, the finding and the parameter errors."""
    import hashlib
    from flexlink_ros.diagnosis import diagnose
    case = dict(case)
    # a stable per-case seed (hash() of a str differs between processes)
    case["label_seed"] = int(hashlib.sha1(case["label"].encode()).hexdigest()[:6], 16)
    t0 = time.perf_counter()
    recs = make_recordings(case, duration)
    nominal = _params(testbed_params(), case["nominal"])
    kw = {} if n_null is None else {"n_null": n_null}
    kw.update(options or {})
    if candidates is not None:
        kw["candidates"] = list(candidates)
    rep = diagnose(nominal, recs, **kw)
    named = sorted(f["effect"] for f in rep.findings)
    errors = {}
    for f in rep.findings:
        for k, v in f["parameters"].items():
            tv = case["true_values"].get(k)
            if tv:
                errors[k] = {"true": tv, "fitted": v, "relative_error": (v - tv) / abs(tv)}
    kind = case["kind"]
    if kind == "out_of_library":
        right = rep.verdict == "unexplained" and not named
    elif kind == "clean":
        right = rep.verdict == "no_mismatch"
    else:
        right = rep.verdict == "missing_physics" and named in case.get(
            "accepted", [case["expected"]])
    return {"label": case["label"], "kind": kind, "expected": case["expected"],
            "mistuned": case["mistuned"], "verdict": rep.verdict, "named": named, "right": right,
            "parameter_errors": errors, "unexplained": [u["description"] for u in
                                                        rep.unexplained[:2]],
            "findings": [{"effect": f["effect"], "parameters": f["parameters"],
                          "delta_bic": f["delta_bic"]} for f in rep.findings],
            "thresholds": [r["threshold"] for r in rep.null.get("rounds", [])],
            "structured": [f"{r['bag']} {r['signal']}" for r in rep.null.get("structure", [])
                           if r["structured"]],
            "notes": rep.notes[:2], "wall_time_s": time.perf_counter() - t0}


def summarise(rows: list[dict]) -> dict:
    lib = [r for r in rows if r["kind"] == "library"]
    clean = [r for r in rows if r["kind"] == "clean"]
    ool = [r for r in rows if r["kind"] == "out_of_library"]
    rel = [abs(e["relative_error"]) for r in rows for e in r["parameter_errors"].values()]
    frac = lambda xs: (sum(r["right"] for r in xs) / len(xs)) if xs else None  # noqa: E731
    figures = {
        "cases": len(rows), "library_cases": len(lib), "clean_cases": len(clean),
        "out_of_library_cases": len(ool),
        "library_fully_right": frac(lib),
        "clean_false_alarms": sum(not r["right"] for r in clean),
        "out_of_library_unexplained": frac(ool),
        "parameter_error_median": float(np.median(rel)) if rel else None,
        "parameter_error_max": float(np.max(rel)) if rel else None,
        "wall_time_s_per_case_median": float(np.median([r["wall_time_s"] for r in rows]))
        if rows else None,
        "wrong": [{"label": r["label"], "verdict": r["verdict"], "named": r["named"]}
                  for r in rows if not r["right"]],
    }
    met = {
        "library_fully_right": figures["library_fully_right"] is not None and
        figures["library_fully_right"] >= TARGETS["library_fully_right_min"],
        "clean_false_alarms": figures["clean_false_alarms"] <= TARGETS["clean_false_alarms_max"],
        "out_of_library_unexplained": figures["out_of_library_unexplained"] is not None and
        figures["out_of_library_unexplained"] >= TARGETS["out_of_library_unexplained_min"],
        "parameter_error_median": figures["parameter_error_median"] is not None and
        figures["parameter_error_median"] <= TARGETS["parameter_error_median_max"],
    }
    return {"figures": figures, "targets": TARGETS, "met": met}


def _run_all(cases, workers, scheduler, duration, n_null, candidates=None,
             progress_file=None, options=None):
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            print("error: --scheduler needs dask distributed (pip install 'dask[distributed]')",
                  file=sys.stderr)
            raise SystemExit(2)
        client = Client(scheduler)
        futures = client.map(run_case, cases, duration=duration, n_null=n_null,
                             candidates=candidates, options=options, pure=False)
        return client.gather(futures)
    def finished(done, r):
        print(f"[{done}/{len(cases)}] {r['label']}: {r['verdict']} {r['named']} "
              f"({'right' if r['right'] else 'WRONG'}, {r['wall_time_s']:.0f} s)",
              file=sys.stderr, flush=True)
        if progress_file:
            with open(progress_file, "a") as fh:
                fh.write(json.dumps(r, default=float) + "\n")

    rows = [None] * len(cases)
    if workers == 1:
        for i, c in enumerate(cases):
            rows[i] = run_case(c, duration, n_null, candidates, options)
            finished(i + 1, rows[i])
        return rows
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_case, c, duration, n_null, candidates, options): i
                   for i, c in enumerate(cases)}
        for done, fut in enumerate(as_completed(futures), 1):
            i = futures[fut]
            rows[i] = fut.result()
            finished(done, rows[i])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="1,2,3", help="comma-separated seeds (15 cases each)")
    ap.add_argument("--only", default="", help="run only cases whose label contains this")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="processes (default: all cores)")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on a Dask distributed cluster (e.g. tcp://host:8786)")
    ap.add_argument("--smoke", action="store_true",
                    help="two short cases (a clean one and Coulomb friction), two candidates, "
                    "a small null: checks the pipeline, not the finder")
    ap.add_argument("--json", metavar="FILE", help="also write the JSON here")
    ap.add_argument("--rows", metavar="FILE",
                    help="append each finished case's row here (JSON lines) as it completes")
    ap.add_argument("--from-rows", metavar="FILE",
                    help="print the summary JSON of rows saved with --rows, run nothing")
    ap.add_argument("--option", action="append", default=[], metavar="NAME=0|1",
                    help="a boolean option of diagnose() (local_noise, rest_offsets, whiten); "
                    "may be repeated")
    args = ap.parse_args(argv)
    options = {}
    for item in args.option:
        name, _, value = item.partition("=")
        if name not in ("local_noise", "rest_offsets", "whiten") or value not in ("0", "1"):
            print(f"error: --option {item!r}: expected local_noise, rest_offsets or whiten "
                  "=0 or =1", file=sys.stderr)
            return 2
        options[name] = value == "1"
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        print(f"error: --seeds must be comma-separated integers, got {args.seeds!r}",
              file=sys.stderr)
        return 2
    if args.workers < 1:
        print(f"error: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.from_rows:   # the summary of rows saved by --rows (e.g. of an interrupted run)
        try:
            rows = [json.loads(line) for line in Path(args.from_rows).read_text().splitlines()
                    if line.strip()]
        except (OSError, ValueError) as exc:
            print(f"error: --from-rows {args.from_rows}: {exc}", file=sys.stderr)
            return 2
        print(json.dumps({"benchmark": "concealed_hardware_suite", "from_rows": args.from_rows,
                          **summarise(rows), "rows": rows}, default=float))
        return 0
    duration, n_null, candidates = DURATION, None, None
    cases = [c for s in seeds for c in build_cases(s)]
    if args.smoke:
        all_cases = [c for s in (1, 2, 3) for c in build_cases(s)]
        cases = [next(c for c in all_cases if c["kind"] == "clean"),
                 next(c for c in all_cases if c["expected"] == ["coulomb_friction"])]
        duration, n_null, candidates = 3.0, 6, ("coulomb_friction", "stiction")
    if args.only:
        cases = [c for c in cases if args.only in c["label"]]
    t0 = time.perf_counter()
    rows = _run_all(cases, min(args.workers, max(len(cases), 1)), args.scheduler, duration,
                    n_null, candidates, args.rows, options)
    out = {"benchmark": "concealed_hardware_suite", "plant": "flexlink_ros.hardware",
           "nominal": "reference testbed (config/testbed.yaml), partly mistuned",
           "seeds": seeds, "smoke": args.smoke, "workers": args.workers, "options": options,
           "scheduler": args.scheduler, **summarise(rows),
           "wall_time_s": time.perf_counter() - t0, "rows": rows}
    text = json.dumps(out, default=float)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

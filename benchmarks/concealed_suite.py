#!/usr/bin/env python3
"""The proof on concealed data: does the missing-physics finder name what was hidden?

Every case records three ordinary manoeuvres (a 90 deg step, a 90 deg and a -60 deg minimum-jerk
slew of 2 s; 6 s each, 50 Hz, sensor noise 0.2 mrad on the hub, 2 mrad/s on its rate, 0.3 mm
on the tip) from a "hardware" parameter set in which one or two effects are switched on with
magnitudes drawn at random (seeded), small against the sensor noise and partly absorbed when
the nominal parameters are refitted. The recordings go through rosbag2 bags (the project's bag
writer and reader) unless --no-bags. The nominal model the finder gets is the testbed without
the effect. Also: clean runs (no effect: any finding is a false alarm) and effects outside the
library (a torque ripple in time, a drifting tip sensor) whose honest verdict is 'unexplained'.

Prints one JSON object: per case the truth, the verdict, the named effects, the fitted
parameters with their errors, the held-out improvement, and the summary figures (confusion
matrix, false-alarm rate, honesty of 'unexplained', parameter errors, held-out improvement).

``--paper-case`` instead works the paper's own case through: a model without Coulomb friction
(actuator.coulomb: 0) against testbed recordings with it; the finder names coulomb_friction and
estimates cd; the 90 deg / 2 s slew designed (flexlink_ros.optimization, high-fidelity) with the
nominal and with the improved model is played on the testbed and compared with the stiction
band cd / Kp.

    PYTHONPATH=. python benchmarks/concealed_suite.py [--seed 7[,11,...]] [--quick] [--no-bags]
    PYTHONPATH=. python benchmarks/concealed_suite.py --paper-case
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flexlink_ros.diagnosis import CANDIDATE_NAMES, diagnose  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402
from flexlink_ros.recording import Recording  # noqa: E402
from flexlink_ros.simulation import min_jerk, simulate, step  # noqa: E402
from flexlink_ros.simulation.closed_loop import SimResult  # noqa: E402

NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}
DURATION = 6.0
DEG = math.pi / 180


def manoeuvres(rate: float = 50.0) -> list[tuple[str, np.ndarray]]:
    return [("step90", step(math.pi / 2, DURATION, rate)),
            ("minjerk90", min_jerk(math.pi / 2, 2.0, DURATION, rate)),
            ("minjerk-60", min_jerk(-math.pi / 3, 2.0, DURATION, rate))]


# -- effects outside the library (the plant cannot hide them: the suite adds them) ------------

def simulate_with_ripple(params, theta_c, amplitude: float, freq_hz: float,
                         phase: float) -> SimResult:
    """The closed loop with a torque ripple a sin(2 pi f t + phase) added to the motor torque:
    a drive ripple in time (not in position), outside the candidate library."""
    return simulate(params, theta_c, torque_disturbance=lambda t: amplitude * math.sin(
        2 * math.pi * freq_hz * t + phase))


# -- the cases ----------------------------------------------------------------------------------

def build_cases(seed: int, quick: bool = False) -> list[dict]:
    """The suite: effects with random magnitudes (seeded), clean runs, out-of-library effects."""
    rng = np.random.default_rng(seed)
    P = testbed_params()

    def lu(lo, hi):  # log-uniform
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))

    cases = []

    def add(label, truth, nominal, expected, true_values=None, extra=None):
        cases.append({"label": label, "truth": truth, "nominal": nominal,
                      "expected": sorted(expected), "true_values": true_values or {},
                      "extra": extra or {}})

    for k in range(2 if quick else 4):
        add(f"clean-{k}", {}, {}, [])
    # magnitudes: the effect's RMS on the refitted nominal residual is about 0.4 to 1.7 sensor
    # noise levels (calibrated once: mean square of residual / noise ~1.2 to 4 at the ends)
    cd = lu(1e-4, 3e-4)
    add("coulomb_friction", {"actuator.coulomb": cd}, {"actuator.coulomb": 0.0},
        ["coulomb_friction"], {"actuator.coulomb": cd})
    add("coulomb_friction (paper, testbed cd)", {}, {"actuator.coulomb": 0.0},
        ["coulomb_friction"], {"actuator.coulomb": P.actuator.coulomb})
    bk = P.actuator.coulomb * (1 + lu(0.15, 0.4))
    add("stiction", {"effects.stiction": {"breakaway": bk}}, {}, ["stiction"],
        {"effects.stiction.breakaway": bk})
    wd = lu(0.01, 0.035) * DEG
    add("backlash", {"effects.backlash": {"width": wd}}, {}, ["backlash"],
        {"effects.backlash.width": wd})
    lim = lu(1.93, 1.96)  # the 90 deg step asks for 1.98 N m
    add("torque_saturation", {"effects.torque_saturation": {"limit": lim}}, {},
        ["torque_saturation"], {"effects.torque_saturation.limit": lim})
    dl = lu(1e-4, 3e-4)
    add("input_delay", {"effects.input_delay": {"delay": dl}}, {}, ["input_delay"],
        {"effects.input_delay.delay": dl})
    fr, cp = lu(40.0, 65.0), lu(0.1, 0.22)
    add("second_mode", {"effects.second_mode": {"frequency": fr, "coupling": cp,
                                                 "damping": 0.01}}, {}, ["second_mode"],
        {"effects.second_mode.frequency": fr, "effects.second_mode.coupling": cp})
    tilt = lu(5e-4, 1.5e-3) * (1 if rng.uniform() < 0.5 else -1)
    add("gravity", {"effects.gravity": {"tilt": tilt}}, {}, ["gravity"],
        {"effects.gravity.tilt": tilt})
    amp, ncog, ph = lu(3e-4, 8e-4), int(rng.integers(8, 37)), float(rng.uniform(0, 2 * math.pi))
    add("cogging", {"effects.cogging": {"amplitude": amp, "cycles_per_rev": ncog, "phase": ph}},
        {}, ["cogging"], {"effects.cogging.amplitude": amp,
                          "effects.cogging.cycles_per_rev": float(ncog)})
    counts = int(rng.choice([8192, 16384]))
    add("encoder_quantization", {"sensor.encoder_counts": counts}, {}, ["encoder_quantization"],
        {"sensor.encoder_counts": float(counts)})
    add("centrifugal_stiffening", {}, {"model.centrifugal_stiffening": False},
        ["centrifugal_stiffening"])
    add("flexible_mode", {}, {"model.type": "second_order"}, ["flexible_mode"])
    if not quick:
        cd2, dl2 = lu(1.5e-4, 4e-4), lu(1.5e-4, 4e-4)
        add("coulomb_friction + input_delay",
            {"actuator.coulomb": cd2, "effects.input_delay": {"delay": dl2}},
            {"actuator.coulomb": 0.0}, ["coulomb_friction", "input_delay"],
            {"actuator.coulomb": cd2, "effects.input_delay.delay": dl2})
        bk2, tilt2 = P.actuator.coulomb * (1 + lu(0.2, 0.4)), lu(7e-4, 1.5e-3)
        add("stiction + gravity", {"effects.stiction": {"breakaway": bk2},
                                   "effects.gravity": {"tilt": tilt2}}, {},
            ["gravity", "stiction"], {"effects.stiction.breakaway": bk2,
                                      "effects.gravity.tilt": tilt2})
    a, f, ph = lu(0.005, 0.012), float(rng.uniform(3.0, 7.0)), float(rng.uniform(0, 2 * math.pi))
    add("out_of_library: torque ripple in time", {}, {}, ["<unexplained>"],
        extra={"ripple": (a, f, ph)})
    drift = lu(5e-5, 1.5e-4)  # m/s: 0.3 to 0.9 mm by the end of a 6 s run
    add("out_of_library: tip sensor drift", {}, {}, ["<unexplained>"],
        extra={"tip_drift": drift})
    return cases


def _params(base, updates):
    eff = {k: v for k, v in updates.items() if k.startswith("effects.") and isinstance(v, dict)}
    rest = {k: v for k, v in updates.items() if k not in eff}
    p = base.replace(rest) if rest else base
    if eff:
        p = p.replace(effects={**{k: dict(v) for k, v in p.effects.items()},
                               **{k.split(".", 1)[1]: v for k, v in eff.items()}})
    return p


def make_recordings(case: dict, seed: int, tmp: Path | None) -> list[Recording]:
    P = testbed_params()
    truth = _params(P, case["truth"])
    out = []
    for i, (name, cmd) in enumerate(manoeuvres()):
        p = truth.replace({**NOISE, "sensor.seed": seed * 1000 + i})
        if "ripple" in case["extra"]:
            res = simulate_with_ripple(p, cmd, *case["extra"]["ripple"])
        else:
            res = simulate(p, cmd)
        if "tip_drift" in case["extra"]:
            res.tip_meas = res.tip_meas + case["extra"]["tip_drift"] * res.t
        if tmp is not None:
            from flexlink_ros.bags import read_recording, write_bag_from_sim
            bag = tmp / f"{case['label'].replace(' ', '_').replace(':', '')}-{name}"
            write_bag_from_sim(res, bag, p)
            rec = read_recording(bag)
            rec.name = name
        else:
            rec = Recording.from_sim(res, name=name)
        out.append(rec)
    return out


def run_case(case: dict, seed: int, tmp: Path | None, verbose: bool) -> dict:
    recs = make_recordings(case, seed, tmp)
    nominal = _params(testbed_params(), case["nominal"])
    if case["nominal"].get("model.type") == "second_order":
        nominal = nominal.replace({"model.type": "second_order"})
    t0 = time.perf_counter()
    progress = (lambda m: print(f"  {m}", file=sys.stderr)) if verbose else None
    rep = diagnose(nominal, recs, progress=progress)
    wall = time.perf_counter() - t0
    named = sorted(f["effect"] for f in rep.findings)
    errors = {}
    for f in rep.findings:
        for k, v in f["parameters"].items():
            if k in case["true_values"]:
                tv = case["true_values"][k]
                se = f["stderr"].get(k)
                errors[k] = {"true": tv, "fitted": v, "stderr": se,
                             "relative_error": (v - tv) / abs(tv) if tv else None,
                             "z": (v - tv) / se if se and math.isfinite(se) and se > 0 else None}
    ho = [f["heldout_improvement"] for f in rep.findings]
    refit_nrmse = max(r["nrmse"] for r in rep.fit_refitted if r["signal"] == "theta")
    excess = max(w["mean_square_z"] for w in rep.whiteness_before)
    return {"label": case["label"], "expected": case["expected"], "verdict": rep.verdict,
            "named": named, "true_values": case["true_values"], "parameter_errors": errors,
            "heldout_improvement": ho, "delta_bic": [f["delta_bic"] for f in rep.findings],
            "explained_share": [f.get("explained_share") for f in rep.findings],
            "refitted_nominal_max_theta_nrmse_percent": refit_nrmse,
            "refitted_nominal_max_mean_square_over_noise": excess,
            "unexplained": rep.unexplained[:3], "wall_time_s": wall,
            "mismatch_regime": rep.mismatch_regime}


def summarise(rows: list[dict]) -> dict:
    labels = list(CANDIDATE_NAMES) + ["<none>", "<unexplained>"]
    truths = list(CANDIDATE_NAMES) + ["<clean>", "<out_of_library>"]
    confusion = {t: {p: 0 for p in labels} for t in truths}
    for r in rows:
        if r["expected"] == []:
            t_list = ["<clean>"]
        elif r["expected"] == ["<unexplained>"]:
            t_list = ["<out_of_library>"]
        else:
            t_list = r["expected"]
        preds = list(r["named"]) or ["<none>"]
        if r["verdict"] == "unexplained":
            preds.append("<unexplained>")
        for t in t_list:
            for p in preds:
                confusion[t][p] += 1
    clean = [r for r in rows if r["expected"] == []]
    ool = [r for r in rows if r["expected"] == ["<unexplained>"]]
    lib = [r for r in rows if r["expected"] and r["expected"] != ["<unexplained>"]]
    exact = [r for r in lib if r["named"] == r["expected"]]
    contains = [r for r in lib if set(r["expected"]) <= set(r["named"])]
    rel = [abs(e["relative_error"]) for r in rows for e in r["parameter_errors"].values()
           if e["relative_error"] is not None]
    zs = [abs(e["z"]) for r in rows for e in r["parameter_errors"].values() if e["z"] is not None]
    ho = [h for r in lib for h in r["heldout_improvement"] if h is not None]
    return {
        "cases": len(rows),
        "confusion_matrix": {t: {p: n for p, n in row.items() if n} for t, row in confusion.items()
                             if any(row.values())},
        "named_exactly": f"{len(exact)}/{len(lib)}",
        "named_including_expected": f"{len(contains)}/{len(lib)}",
        "false_alarm_rate_clean": (sum(r["verdict"] != "no_mismatch" for r in clean) / len(clean))
        if clean else None,
        "unexplained_when_out_of_library": f"{sum(r['verdict'] == 'unexplained' for r in ool)}/{len(ool)}",
        "unexplained_when_in_library": f"{sum(r['verdict'] == 'unexplained' for r in lib)}/{len(lib)}",
        "wrong_effect_named_out_of_library": f"{sum(bool(r['named']) for r in ool)}/{len(ool)}",
        "parameter_relative_error_median": float(np.median(rel)) if rel else None,
        "parameter_relative_error_max": float(np.max(rel)) if rel else None,
        "parameter_abs_z_median": float(np.median(zs)) if zs else None,
        "heldout_improvement_median": float(np.median(ho)) if ho else None,
        "heldout_improvement_min": float(np.min(ho)) if ho else None,
        "wall_time_s_median": float(np.median([r["wall_time_s"] for r in rows])),
    }


def paper_case(seed: int, tmp: Path | None, verbose: bool) -> dict:
    """The paper's case worked through: diagnose, then redesign with the improved model."""
    from flexlink_ros.optimization import optimize, playback
    P = testbed_params()
    case = {"label": "paper", "truth": {}, "nominal": {"actuator.coulomb": 0.0},
            "expected": ["coulomb_friction"], "true_values": {}, "extra": {}}
    recs = make_recordings(case, seed, tmp)
    nominal = P.replace({"actuator.coulomb": 0.0})
    progress = (lambda m: print(f"  {m}", file=sys.stderr)) if verbose else None
    t0 = time.perf_counter()
    rep = diagnose(nominal, recs, progress=progress)
    wall = time.perf_counter() - t0
    band = P.actuator.coulomb / P.servo.kp
    designs = {}
    for label, model in (("nominal (no Coulomb friction)", nominal),
                         ("improved (diagnosed)", rep.improved_params.nominal())):
        d = optimize(model, model="high_fidelity")
        m, _ = playback(P, d.theta_c, d.target, d.tf)   # played on the testbed itself
        designs[label] = {"final_error_deg": math.degrees(m.final_error_rad),
                          "final_error_in_band_fraction": abs(m.final_error_rad) / band,
                          "residual_tip_max_mm": 1000 * m.residual_tip_max_m,
                          "residual_hub_max_deg": math.degrees(m.residual_hub_max_rad),
                          "settle_time_s": m.settle_time_s, "peak_tip_mm": 1000 * m.peak_tip_m,
                          "stick_slip_events": m.stick_slip_events}
    f = rep.findings[0] if rep.findings else {}
    return {"verdict": rep.verdict, "findings": [x["effect"] for x in rep.findings],
            "cd_true": P.actuator.coulomb,
            "cd_estimated": f.get("parameters", {}).get("actuator.coulomb"),
            "cd_stderr": f.get("stderr", {}).get("actuator.coulomb"),
            "delta_bic": f.get("delta_bic"), "heldout_improvement": f.get("heldout_improvement"),
            "mismatch_regime": rep.mismatch_regime,
            "fit": {"nominal": rep.fit_nominal, "refitted": rep.fit_refitted,
                    "improved": rep.fit_improved},
            "parameter_changes": rep.parameter_changes,
            "stiction_band_deg": math.degrees(band), "designs_played_on_testbed": designs,
            "diagnosis_wall_time_s": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", default="7",
                    help="seed of the magnitudes and the noise; a comma list runs the suite once "
                    "per seed and summarises all of them")
    ap.add_argument("--quick", action="store_true", help="fewer clean runs, no effect pairs")
    ap.add_argument("--smoke", action="store_true",
                    help="the first quick case only, no bags (checks that the suite runs)")
    ap.add_argument("--no-bags", action="store_true", help="skip the bag round trip")
    ap.add_argument("--only", default="", help="run only cases whose label contains this")
    ap.add_argument("--json", metavar="FILE", help="also write the JSON here")
    ap.add_argument("-v", "--verbose", action="store_true", help="diagnosis progress to stderr")
    ap.add_argument("--paper-case", action="store_true",
                    help="work the paper's case through (diagnose, redesign, play) instead")
    args = ap.parse_args(argv)
    if args.smoke:
        args.quick, args.no_bags = True, True
    seeds = [int(x) for x in str(args.seed).split(",") if x.strip()]
    if args.paper_case:
        with tempfile.TemporaryDirectory(prefix="flexlink-paper-") as tmpdir:
            out = {"benchmark": "concealed_suite --paper-case", "seed": seeds[0],
                   "bags": not args.no_bags,
                   **paper_case(seeds[0], None if args.no_bags else Path(tmpdir), args.verbose)}
        text = json.dumps(out, indent=2, default=lambda o: None)
        print(text)
        if args.json:
            Path(args.json).write_text(text + "\n")
        return 0
    cases = [(seed, i, c) for seed in seeds
             for i, c in enumerate(build_cases(seed, args.quick), 1) if args.only in c["label"]]
    if args.smoke:
        cases = cases[:1]
    rows = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="flexlink-concealed-") as tmpdir:
        tmp = None if args.no_bags else Path(tmpdir)
        for k, (seed, i, case) in enumerate(cases, 1):
            print(f"[{k}/{len(cases)}] seed {seed}: {case['label']} ...", file=sys.stderr,
                  flush=True)
            if tmp is not None:
                (tmp / str(seed)).mkdir(exist_ok=True)
            row = run_case(case, seed + i, None if tmp is None else tmp / str(seed), args.verbose)
            row["seed"] = seed
            print(f"    verdict {row['verdict']}, named {row['named'] or '-'} "
                  f"({row['wall_time_s']:.1f} s)", file=sys.stderr, flush=True)
            rows.append(row)
    out = {"benchmark": "concealed_suite", "seeds": seeds, "bags": not args.no_bags,
           "noise": NOISE, "summary": summarise(rows), "cases": rows,
           "wall_time_s": time.perf_counter() - t0, "smoke": args.smoke}
    s = out["summary"]
    out["targets"] = {"named_exactly": "all library cases", "false_alarm_rate_clean_max": 0.0}
    num, den = s["named_exactly"].split("/")
    out["met"] = {"named_exactly": num == den,
                  "no_false_alarm": s["false_alarm_rate_clean"] in (None, 0.0)}
    text = json.dumps(out, indent=2, default=lambda o: None)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

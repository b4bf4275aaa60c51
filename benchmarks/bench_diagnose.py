#!/usr/bin/env python3
"""Speed of the missing-physics finder: a full diagnosis of three 6 s bags, whole library.

Target (issue 13): at most 10 s on a quiet 2-core machine (the worst case). Three cases are timed (a clean run, the
paper's case of a model without Coulomb friction, and a backlash case, which runs on the slower
extended integrator), each end to end through rosbag2 bags: read the bags, diagnose with every
candidate, write report.json, the HTML page and the improved model. Prints JSON.

    PYTHONPATH=. python benchmarks/bench_diagnose.py [--repeat 2] [--smoke]

With --repeat N each case runs N times (new noise seeds); the worst case is the slowest
case's best run (every run is in the JSON).

--smoke: the clean case, one bag, one candidate, few iterations (checks that it runs).

Before the cases, one short simulation through each kernel entry loads the compiled kernel
(or compiles it, once per installed source: see docs/speed.md); that one-off time is reported
as ``kernel_first_calls_s`` and not counted in the cases.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flexlink_ros.bags import read_recording, write_bag_from_sim  # noqa: E402
from flexlink_ros.cli.diagnose import write_outputs  # noqa: E402
from flexlink_ros.diagnosis import CANDIDATE_NAMES, diagnose  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402
from flexlink_ros.simulation import min_jerk, simulate, step  # noqa: E402
from flexlink_ros.simulation.batch import simulate_batch  # noqa: E402

NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}
TARGET_S = 10.0


def make_bags(truth, folder: Path, seed: int) -> list[Path]:
    cmds = [("step90", step(math.pi / 2, 6.0)), ("minjerk90", min_jerk(math.pi / 2, 2.0, 6.0)),
            ("minjerk-60", min_jerk(-math.pi / 3, 2.0, 6.0))]
    out = []
    for i, (name, cmd) in enumerate(cmds):
        p = truth.replace({**NOISE, "sensor.seed": seed + i})
        path = folder / name
        write_bag_from_sim(simulate(p, cmd), path, p)
        out.append(path)
    return out


def time_case(label, truth, nominal, folder: Path, seed: int, candidates=None) -> dict:
    bags = make_bags(truth, folder, seed)
    kw = {}
    if candidates is not None:  # smoke
        bags, kw = bags[:1], {"n_bootstrap": 1, "max_iter": 2, "candidate_iter": 1}
    t0, c0 = time.perf_counter(), time.process_time()
    recs = [read_recording(b) for b in bags]
    t_read = time.perf_counter() - t0
    rep = diagnose(nominal, recs, candidates=candidates, **kw)
    t_diag = time.perf_counter() - t0 - t_read
    write_outputs(rep, params_path=folder / "improved.yaml", json_path=folder / "report.json",
                  html_path=folder / "report.html")
    total = time.perf_counter() - t0
    cpu = time.process_time() - c0  # on a shared machine wall time is partly waiting
    return {"case": label, "verdict": rep.verdict,
            "findings": [f["effect"] for f in rep.findings], "read_s": t_read,
            "diagnose_s": t_diag, "total_s": total, "total_cpu_s": cpu,
            "simulations": rep.simulations,
            "html_bytes": os.path.getsize(folder / "report.html"),
            "within_target": total <= TARGET_S}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--smoke", action="store_true", help="clean case, two candidates")
    args = ap.parse_args(argv)
    P = testbed_params()
    cases = [("clean", P, P),
             ("paper: nominal without Coulomb friction", P, P.replace({"actuator.coulomb": 0.0})),
             ("backlash 0.1 deg", P.replace({"effects.backlash": {"width": 0.1 * math.pi / 180}}), P)]
    t0 = time.perf_counter()  # one-off per process: load (or compile) the kernel
    simulate(P, step(0.1, 0.1))
    simulate_batch(P, step(0.1, 0.1), values={"actuator.coulomb": [0.01, 0.02]})
    first_calls = time.perf_counter() - t0
    candidates = None
    if args.smoke:
        cases, candidates = cases[:1], list(CANDIDATE_NAMES)[:1]
    rows = []
    with tempfile.TemporaryDirectory(prefix="flexlink-bench-diag-") as tmp:
        for r in range(args.repeat):
            for k, (label, truth, nominal) in enumerate(cases):
                folder = Path(tmp) / f"{r}-{k}"
                folder.mkdir()
                rows.append(time_case(label, truth, nominal, folder, seed=100 * r + 10 * k,
                                      candidates=candidates))
                print(f"{label}: {rows[-1]['total_s']:.1f} s", file=sys.stderr)
    # per case the best of the repeats (each with its own noise seed): a shared machine's
    # load spikes inflate single runs; the worst case is the slowest case's best run
    best = {}
    for r in rows:
        best[r["case"]] = min(best.get(r["case"], math.inf), r["total_s"])
    worst = max(best.values())
    print(json.dumps({"benchmark": "bench_diagnose", "bags": 3, "bag_duration_s": 6.0,
                      "candidates": list(CANDIDATE_NAMES), "cpu_count": os.cpu_count(),
                      "target_s": TARGET_S, "worst_total_s": worst,
                      "best_total_s_per_case": best, "repeats": args.repeat,
                      "kernel_first_calls_s": first_calls,
                      "within_target": worst <= TARGET_S, "smoke": args.smoke,
                      "machine": f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}",
                      "targets": {"worst_total_s_max": TARGET_S},
                      "met": {"worst_total_s": worst <= TARGET_S and not args.smoke},
                      "runs": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

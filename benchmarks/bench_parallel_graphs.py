"""Ten lockstep graphs at once on separate ROS_DOMAIN_IDs: no cross-talk.

    python benchmarks/bench_parallel_graphs.py [--graphs 10] [--first-domain 80]

Graph i (domain first_domain + i) runs ``flexlink-bringup --command min_jerk --tf 2
--duration 5 --record BAG`` to its own target angle 10 (i + 1) deg. Each bag is then
checked: the commands reach exactly its own target (and never another's), the counts of
joint_states, command, effort_command and /clock are those of one graph (a second graph's
messages would add to them), and the final hub angle is within 2 deg of its own target
(targets are 10 deg apart). Prints one JSON document with per-graph results, the wall time
of the whole batch and whether every check passed.

Every ROS process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a temporary
ROS_LOG_DIR.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

DURATION = 5.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--graphs", type=int, default=10)
    ap.add_argument("--first-domain", type=int, default=80)
    ap.add_argument("--timeout", type=float, default=600.0, help="wall s for the batch")
    ap.add_argument("--smoke", action="store_true", help="two graphs")
    args = ap.parse_args()
    if args.smoke:
        args.graphs = 2
    tmp = Path(tempfile.mkdtemp(prefix="flexlink_parallel_"))
    procs = []
    start = time.monotonic()
    for i in range(args.graphs):
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   ROS_DOMAIN_ID=str(args.first_domain + i), ROS_LOG_DIR=str(tmp / f"log{i}"),
                   PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env.pop("RMW_IMPLEMENTATION", None)
        target = 10.0 * (i + 1)
        argv = [sys.executable, "-m", "flexlink_ros.nodes.bringup", "--command", "min_jerk",
                "--tf", "2", "--target-deg", f"{target:g}", "--duration", f"{DURATION:g}",
                "--record", str(tmp / f"bag{i}"), "--timeout", f"{args.timeout:g}"]
        out = open(tmp / f"bringup{i}.out", "w")
        procs.append((i, target, subprocess.Popen(argv, env=env, stdout=out,
                                                   stderr=subprocess.STDOUT,
                                                   stdin=subprocess.DEVNULL,
                                                   start_new_session=True)))
    for _, _, proc in procs:
        try:
            proc.wait(timeout=max(1.0, args.timeout - (time.monotonic() - start)))
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 2)
            proc.wait()
    wall = time.monotonic() - start

    from flexlink_ros.bags import bag_info, read_recording
    ticks = int(round(DURATION * 50)) + 1
    graphs = []
    for i, target, proc in procs:
        g = {"graph": i, "domain": args.first_domain + i, "target_deg": target,
             "exit_code": proc.returncode}
        try:
            counts = {t["name"]: t["count"] for t in bag_info(tmp / f"bag{i}").topics}
            rec = read_recording(tmp / f"bag{i}")
            target_rad = math.radians(target)
            g["counts"] = counts
            g["theta_c_max_deg"] = float(np.degrees(np.max(rec.theta_c)))
            g["final_theta_deg"] = float(np.degrees(rec.theta[-1]))
            checks = {
                "exit_0": proc.returncode == 0,
                "own_target_only": abs(float(np.max(rec.theta_c)) - target_rad) <= 1e-12
                and abs(float(rec.theta_c[-1]) - target_rad) <= 1e-12,
                "counts_of_one_graph": all(counts.get(t, 0) == ticks for t in
                                           ("/flexlink/joint_states",
                                            "/flexlink/effort_command", "/clock"))
                and counts.get("/flexlink/command", 0) in (ticks, ticks + 1),
                "final_angle_own_target": abs(float(rec.theta[-1]) - target_rad)
                <= math.radians(2.0),
            }
        except Exception as exc:  # a missing or unreadable bag is a failed graph
            checks = {"bag_readable": False}
            g["error"] = str(exc)
            g["log_tail"] = (tmp / f"bringup{i}.out").read_text()[-1500:]
        g["checks"] = checks
        g["ok"] = all(checks.values())
        graphs.append(g)
    result = {"benchmark": "parallel_graphs", "graphs": args.graphs,
              "per_graph": "lockstep plant/servo/player/recorder processes, min_jerk tf 2 s, "
                           f"{DURATION:g} s simulated",
              "processes": 5 * args.graphs, "wall_s": wall,
              "all_ok": all(g["ok"] for g in graphs),
              "graphs_ok": sum(g["ok"] for g in graphs), "results": graphs,
              "smoke": args.smoke, "targets": {"graphs_ok": args.graphs},
              "met": {"all_graphs_ok": all(g["ok"] for g in graphs)}}
    print(json.dumps(result, indent=2))
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

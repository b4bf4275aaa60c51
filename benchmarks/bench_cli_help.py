"""How long `flexlink --help` and `flexlink <cmd> --help` take to print. Prints one JSON.

Target (issue 13): every one within 0.5 s (wall, best of --repeat runs, a fresh process each).
Measured in the same run as baselines: the bare interpreter start (`python -c pass`, which
includes the ROS wheels' start-up re-exec) and a process that imports the modules the command
line imported eagerly before it was made lazy (identification, optimization, diagnosis,
bags, the main job): what --help cost then.

    .venv/bin/python benchmarks/bench_cli_help.py [--repeat 5] [--smoke]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

TARGET_S = 0.5
EAGER = ("import flexlink_ros.identification, flexlink_ros.optimization.solver, "
         "flexlink_ros.diagnosis, flexlink_ros.bags, flexlink_ros.workflow.main_job")


def best_wall(argv: list[str], repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def subcommands() -> list[str]:
    from flexlink_ros.cli.main import build_parser
    action = next(a for a in build_parser()._actions if a.dest == "subcommand")
    return sorted(action.choices)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--smoke", action="store_true", help="one run of three commands")
    args = ap.parse_args()
    exe = Path(sys.executable).parent / "flexlink"
    flexlink = [str(exe)] if exe.exists() else [sys.executable, "-m", "flexlink_ros.cli.main"]
    cmds = subcommands()
    repeat = args.repeat
    if args.smoke:
        cmds, repeat = cmds[:2], 1
    times = {"flexlink --help": best_wall(flexlink + ["--help"], repeat)}
    for c in cmds:
        times[f"flexlink {c} --help"] = best_wall(flexlink + [c, "--help"], repeat)
    interpreter = best_wall([sys.executable, "-c", "pass"], repeat)
    eager = best_wall([sys.executable, "-c", EAGER], repeat)
    worst = max(times.values())
    print(json.dumps({
        "benchmark": "cli_help", "smoke": args.smoke,
        "machine": f"{platform.machine()} {os.cpu_count()} cores, "
                   f"load average {os.getloadavg()[0]:.1f}",
        "baseline": "interpreter start and the former eager imports, same run",
        "help_wall_s": times, "worst_help_wall_s": worst,
        "interpreter_start_wall_s": interpreter, "former_eager_imports_wall_s": eager,
        "targets": {"worst_help_wall_s_max": TARGET_S},
        "met": {"worst_help_wall_s": worst <= TARGET_S},
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

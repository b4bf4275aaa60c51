"""How long `flexlink --help` and `flexlink <cmd> --help` take to print. Prints one JSON.

Target (issue 13): every one within 0.5 s (wall, best of --repeat runs, a fresh process each).
The CPU time of each process is reported too: on a loaded machine wall time is mostly waiting.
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
import resource
import subprocess
import sys
import time
from pathlib import Path

TARGET_S = 0.5
EAGER = ("import flexlink_ros.identification, flexlink_ros.optimization.solver, "
         "flexlink_ros.diagnosis, flexlink_ros.bags, flexlink_ros.workflow.main_job")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def best_of(argv: list[str], repeat: int) -> tuple[float, float]:
    """(best wall time, best CPU time) of ``repeat`` fresh processes running ``argv``, s."""
    wall = cpu = math.inf
    for _ in range(repeat):
        c0, t0 = _children_cpu(), time.perf_counter()
        subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, _children_cpu() - c0)
    return wall, cpu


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
    runs = {"flexlink --help": best_of(flexlink + ["--help"], repeat)}
    for c in cmds:
        runs[f"flexlink {c} --help"] = best_of(flexlink + [c, "--help"], repeat)
    interpreter = best_of([sys.executable, "-c", "pass"], repeat)
    eager = best_of([sys.executable, "-c", EAGER], repeat)
    times = {k: w for k, (w, _) in runs.items()}
    cpu = {k: c for k, (_, c) in runs.items()}
    worst = max(times.values())
    print(json.dumps({
        "benchmark": "cli_help", "smoke": args.smoke,
        "machine": f"{platform.machine()} {os.cpu_count()} cores, "
                   f"load average {os.getloadavg()[0]:.1f}",
        "baseline": "interpreter start and the former eager imports, same run",
        "help_wall_s": times, "worst_help_wall_s": worst,
        "help_cpu_s": cpu, "worst_help_cpu_s": max(cpu.values()),
        "interpreter_start_wall_s": interpreter[0], "interpreter_start_cpu_s": interpreter[1],
        "former_eager_imports_wall_s": eager[0], "former_eager_imports_cpu_s": eager[1],
        "targets": {"worst_help_wall_s_max": TARGET_S},
        "met": {"worst_help_wall_s": worst <= TARGET_S},
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

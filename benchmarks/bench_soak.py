"""Soak: one hour of simulated time in lockstep through the plant, servo, player and recorder
processes, with memory and message-loss accounting.

    python benchmarks/bench_soak.py [--sim-seconds 3600] [--domain-id 98] [--period 5]

The player repeats a 30 deg minimum-jerk move out and back every 10 s for the whole run
(``flexlink-bringup --trajectory-file ... --record BAG``). Every ``--period`` wall seconds the
VmRSS of each node process (from /proc/PID/status) is sampled. Prints one JSON document:

* ``wall_s``: wall time of the whole run; ``speedup``: simulated / loop wall time.
* ``rss_kib``: per process, the first sample 5 s after start (imports and DDS set-up
  done), the last, the maximum and the
  growth over the second half of the run (memory is flat when that growth is small).
* ``messages``: per topic, the plant's (or servo's / player's) published count implied by the
  ticks (``expected``) and what the recorder wrote (``recorded``), ``lost`` = the difference;
  ``read_recording`` filled / dropped counts of the bag.

Every ROS process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST on ROS_DOMAIN_ID
``--domain-id`` and a temporary ROS_LOG_DIR.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

DONE = re.compile(r"reached t = ([0-9.]+) s: done in ([0-9.]+) s of wall time")


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def children(pid: int) -> dict[int, str]:
    """Direct children of ``pid``: pid -> node name (from the command line)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid != pid:
                continue
            cmd = (entry / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue
        text = " ".join(c.decode(errors="replace") for c in cmd)
        m = re.search(r"flexlink[-_.](?:ros\.nodes\.)?(plant|servo|player|recorder|optimizer)",
                      text)
        out[int(entry.name)] = m.group(1) if m else text[:60]
    return out


def trajectory(path: Path, sim_seconds: float) -> None:
    from flexlink_ros.simulation import min_jerk
    out = min_jerk(math.radians(30), 3.0, 5.0)
    back = out[-1] - min_jerk(math.radians(30), 3.0, 5.0)
    cycle = np.concatenate([out[:-1], back[:-1]])  # 10 s: out, hold, back, hold
    n = int(round(sim_seconds * 50)) + 1
    theta = np.resize(cycle, n)
    path.write_text(json.dumps({"t": (np.arange(n) * 0.02).round(6).tolist(),
                                "theta_c": theta.tolist()}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-seconds", type=float, default=3600.0)
    ap.add_argument("--domain-id", type=int, default=98)
    ap.add_argument("--period", type=float, default=5.0, help="wall s between RSS samples")
    ap.add_argument("--keep", action="store_true", help="keep the bag and logs")
    ap.add_argument("--smoke", action="store_true", help="20 s of simulated time")
    args = ap.parse_args()
    if args.smoke:
        args.sim_seconds, args.period = 20.0, 1.0

    tmp = Path(tempfile.mkdtemp(prefix="flexlink_soak_"))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(args.domain_id), ROS_LOG_DIR=str(tmp / "log"),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("RMW_IMPLEMENTATION", None)
    traj = tmp / "traj.json"
    trajectory(traj, args.sim_seconds)
    bag = tmp / "bag"
    argv = [sys.executable, "-m", "flexlink_ros.nodes.bringup", "--trajectory-file", str(traj),
            "--duration", f"{args.sim_seconds:g}", "--record", str(bag), "--no-state"]
    start = time.monotonic()
    proc = subprocess.Popen(argv, env=env, stdout=open(tmp / "bringup.out", "w"),
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    samples: dict[str, list[tuple[float, int]]] = {}
    names: dict[int, str] = {}
    while proc.poll() is None:
        names.update(children(proc.pid))
        now = time.monotonic() - start
        for pid, name in names.items():
            kib = rss_kib(pid)
            if kib is not None:
                samples.setdefault(name, []).append((now, kib))
        time.sleep(args.period)
    wall = time.monotonic() - start
    log = (tmp / "bringup.out").read_text()
    result: dict = {"benchmark": "soak", "sim_seconds": args.sim_seconds,
                    "mode": "lockstep, plant/servo/player/recorder processes",
                    "exit_code": proc.returncode, "wall_s": wall}
    m = DONE.search(log)
    if m:
        result["loop_wall_s"] = float(m.group(2))
        result["speedup"] = float(m.group(1)) / float(m.group(2))
    rss = {}
    for name, series in samples.items():
        t = np.array([s[0] for s in series])
        kib = np.array([s[1] for s in series])
        settled = t >= min(5.0, t[-1])  # start-up (imports, DDS participant) excluded
        t, kib = t[settled], kib[settled]
        half = kib[t >= t[-1] / 2] if t[-1] > 0 else kib
        rss[name] = {"samples": int(kib.size), "start": int(kib[0]), "end": int(kib[-1]),
                     "max": int(kib.max()),
                     "growth_second_half": int(half[-1] - half[0]) if half.size else 0}
    result["rss_kib"] = rss
    if proc.returncode == 0:
        from flexlink_ros.bags import bag_info, read_recording
        info = bag_info(bag)
        counts = {t["name"]: t["count"] for t in info.topics}
        ticks = int(round(args.sim_seconds * 50)) + 1
        expected = {"/flexlink/joint_states": ticks, "/flexlink/effort_command": ticks,
                    "/clock": ticks, "/flexlink/command": ticks}
        result["messages"] = {
            topic: {"expected": n, "recorded": counts.get(topic, 0),
                    "lost": max(0, n - counts.get(topic, 0))}
            for topic, n in expected.items()}
        result["bag_complete"] = info.complete
        result["bag_size_mb"] = info.size_bytes / 1e6
        rec = read_recording(bag)
        result["recording"] = {"ticks": len(rec), "filled": rec.meta.get("filled"),
                               "dropped": rec.meta.get("dropped")}
    else:
        result["log_tail"] = log[-3000:]
    result["smoke"] = args.smoke
    result["targets"] = {"exit_code": 0, "messages_lost": 0}
    result["met"] = {"exit_0": proc.returncode == 0,
                     "no_message_lost": proc.returncode == 0 and all(
                         m["lost"] == 0 for m in result.get("messages", {}).values())}
    print(json.dumps(result, indent=2))
    if args.keep:
        print(f"kept {tmp}", file=sys.stderr)
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Speed of the graph split across two machines: lockstep and real time across a veth link.

    python benchmarks/bench_multihost.py [--repeat 3] [--realtime-duration 8] [--smoke]

Two network namespaces joined by a veth pair stand in for two machines
(test/netns_pair.py: 10.231.0.1/30 and 10.231.0.2/30, addresses that exist only inside
them); machine A runs ``flexlink bringup --only plant[,recorder]``, machine B ``--only
servo,player``, the commands of docs/multihost.md. The baseline is the same graph in one
namespace on loopback (``flexlink bringup``), run in the same session, interleaved with the
split runs so both see the same machine load. Prints one JSON document:

* ``lockstep``: per discovery mode (static peers, SUBNET) and for the single host, the
  plant's loop time for a 6 s minimum-jerk 90 deg move (300 ticks: each waits for the
  servo's answer across the link) as the plant reports it, the speed-up over real time,
  the wall time per tick and the ratio to the single host. Target: faster than real time
  across the link.
* ``realtime``: ``--realtime`` with the recorder on machine A for --realtime-duration s
  (from 1 s after both sides send): the rate at which the servo's torques arrive at machine A, the
  jitter of their arrival periods |period - 20 ms|, the one-way latency (arrival at A minus
  the servo's stamp; both machines share one clock here), and the same for the single host;
  also how long after the plant's first sample the first torque arrived (discovery).
  Target: 50 Hz within 5 %. (--smoke: one lockstep run of each, no real time.)

Needs root and iproute2 to make namespaces; without them it prints {"skipped": why} and
exits 0. Every ROS process runs with the discovery variables of its side (the host's own
namespace only ever gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); all are stopped with
SIGINT to their process groups and reaped, and the namespaces are deleted at the end.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))

from netns_pair import (ADDRESS_A, ADDRESS_B, Link, discovery_env, in_namespace,  # noqa: E402
                        remove_stale_namespaces, why_no_namespaces)

DONE = re.compile(r"reached t = ([0-9.]+) s: done in ([0-9.]+) s of wall time")
MOVE = ["--command", "min_jerk", "--tf", "2"]
SIM_S = 6.0
FLEXLINK = str(Path(sys.executable).parent / "flexlink")


def base_env(domain_id: int, log_dir: str) -> dict:
    env = dict(os.environ)
    for var in ("RMW_IMPLEMENTATION", "ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER"):
        env.pop(var, None)
    env.update({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain_id),
                "ROS_LOG_DIR": log_dir, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1"})
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return env


class Procs:
    """Started processes (own sessions, output to files); stop() ends and reaps them all."""

    def __init__(self, out_dir: Path):
        self.out_dir = out_dir
        self.procs: list[subprocess.Popen] = []

    def start(self, argv: list[str], env: dict) -> subprocess.Popen:
        log = open(self.out_dir / f"{len(self.procs):02d}.log", "w")
        proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        proc.log_path = log.name
        log.close()
        self.procs.append(proc)
        return proc

    @staticmethod
    def output(proc) -> str:
        return Path(proc.log_path).read_text(errors="replace")

    def stop(self, proc: subprocess.Popen) -> int:
        for sig, wait in ((signal.SIGINT, 8.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 10.0)):
            if proc.poll() is not None:
                break
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        return proc.wait()

    def stop_all(self) -> None:
        for proc in self.procs:
            self.stop(proc)


def wait_done(procs: Procs, proc, timeout: float = 180.0) -> str:
    try:
        rc = proc.wait(timeout)
    except subprocess.TimeoutExpired:
        rc = procs.stop(proc)
    out = procs.output(proc)
    if rc != 0:
        raise RuntimeError(f"{' '.join(map(str, proc.args))} exited with {rc}:\n{out[-3000:]}")
    return out


def loop_time(output: str) -> float:
    m = DONE.search(output)
    if m is None:
        raise RuntimeError(f"no 'done in' line from the plant:\n{output[-3000:]}")
    return float(m.group(2))


def side_envs(env: dict, mode: str) -> tuple[dict, dict]:
    a = {**env, **discovery_env(mode, ADDRESS_B)}
    b = {**env, **discovery_env(mode, ADDRESS_A)}
    for side in (a, b):
        if mode == "subnet":
            side.pop("ROS_STATIC_PEERS", None)
    return a, b


def shown(env: dict) -> dict:
    return {k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                "ROS_STATIC_PEERS") if k in env}


def split_run(procs: Procs, link: Link, env: dict, mode: str, a_args: list[str],
              b_args: list[str]) -> tuple[str, subprocess.Popen]:
    """Machine B's bringup, then machine A's to its end; B is stopped after A."""
    env_a, env_b = side_envs(env, mode)
    b = procs.start(in_namespace(link.b, shown(env_b), FLEXLINK, "bringup", *b_args), env_b)
    a = procs.start(in_namespace(link.a, shown(env_a), FLEXLINK, "bringup", *a_args), env_a)
    try:
        out = wait_done(procs, a)
    finally:
        procs.stop(b)
    return out, a


def lockstep(procs: Procs, link: Link, env: dict, modes: list[str], repeat: int) -> dict:
    loops: dict[str, list[float]] = {"single_host": [], **{m: [] for m in modes}}
    for _ in range(repeat):
        single = procs.start([FLEXLINK, "bringup", *MOVE, "--duration", str(SIM_S)], env)
        loops["single_host"].append(loop_time(wait_done(procs, single)))
        for mode in modes:
            out, _ = split_run(procs, link, env, mode,
                               ["--only", "plant", "--duration", str(SIM_S)],
                               ["--only", "servo,player", *MOVE, "--duration", str(SIM_S)])
            loops[mode].append(loop_time(out))
    ticks = int(round(SIM_S / 0.02))
    base = statistics.median(loops["single_host"])
    result = {}
    for name, values in loops.items():
        med = statistics.median(values)
        result[name] = {"loop_wall_s": values, "loop_wall_s_median": med,
                        "speedup_median": SIM_S / med, "ms_per_tick_median": med / ticks * 1e3,
                        "ratio_to_single_host": med / base}
    return result


def arrival_stats(bag: Path, skip_s: float = 1.0) -> dict:
    from flexlink_ros.bags import read_topics
    topics = read_topics(bag)
    plant_log = topics["/flexlink/joint_states"].log_time.astype(np.int64)
    servo_log = topics["/flexlink/effort_command"].log_time.astype(np.int64)
    # while both ran (the servo starts once it has discovered the plant; a real-time servo
    # sends on with its last sample for a while after the plant stopped)
    window = (max(plant_log[0], servo_log[0]) + int(skip_s * 1e9), plant_log[-1])
    out = {"first_torque_after_plant_start_s": float((servo_log[0] - plant_log[0]) * 1e-9)}
    for topic, label in (("/flexlink/effort_command", "servo_torques_at_plant"),
                         ("/flexlink/joint_states", "plant_samples")):
        data = topics[topic]
        log = data.log_time.astype(np.int64)
        keep = (log >= window[0]) & (log <= window[1])
        log, stamps = log[keep], np.asarray(data.fields["header.stamp"], dtype=float)[keep]
        periods = np.diff(log) * 1e-9
        dev = np.abs(periods - 0.02) * 1e3
        latency = (log * 1e-9 - stamps) * 1e3
        out[label] = {"samples": int(log.size),
                      "rate_hz": float((log.size - 1) / ((log[-1] - log[0]) * 1e-9)),
                      "jitter_p50_ms": float(np.median(dev)),
                      "jitter_p99_ms": float(np.percentile(dev, 99)),
                      "jitter_max_ms": float(dev.max()),
                      "latency_p50_ms": float(np.median(latency)),
                      "latency_p99_ms": float(np.percentile(latency, 99))}
    return out


def realtime(procs: Procs, link: Link, env: dict, out_dir: Path, duration: float) -> dict:
    single_bag, split_bag = out_dir / "rt_single", out_dir / "rt_split"
    single = procs.start([FLEXLINK, "bringup", "--realtime", *MOVE, "--duration", str(duration),
                          "--record", str(single_bag)], env)
    wait_done(procs, single)
    split_run(procs, link, env, "static_peers",
              ["--only", "plant,recorder", "--realtime", "--duration", str(duration),
               "--record", str(split_bag)],
              ["--only", "servo,player", "--realtime", *MOVE, "--duration", str(duration)])
    return {"single_host": arrival_stats(single_bag),
            "static_peers": arrival_stats(split_bag),
            "note": "arrival times at machine A's recorder (wall clock); latency = arrival - "
                    "the publisher's stamp; from 1 s after both plant and servo were sending "
                    "to the plant's last sample"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--realtime-duration", type=float, default=8.0)
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--smoke", action="store_true",
                    help="one lockstep run each (single host, static peers), no real time")
    args = ap.parse_args()
    why = why_no_namespaces()
    if why:
        print(json.dumps({"skipped": why}))
        return 0
    repeat = 1 if args.smoke else args.repeat
    modes = ["static_peers"] if args.smoke else ["static_peers", "subnet"]
    domain = args.domain_id if args.domain_id is not None else 1 + os.getpid() % 101
    remove_stale_namespaces()
    link = Link()
    with tempfile.TemporaryDirectory(prefix="bench-multihost-") as tmp:
        out_dir = Path(tmp)
        env = base_env(domain, str(out_dir / "ros_log"))
        procs = Procs(out_dir)
        started = time.monotonic()
        try:
            link.create()
            lock = lockstep(procs, link, env, modes, repeat)
            rt = None if args.smoke else realtime(procs, link, env, out_dir,
                                                  args.realtime_duration)
        finally:
            procs.stop_all()
            link.remove()
    split_speed = min(lock[m]["speedup_median"] for m in modes)
    rate = rt["static_peers"]["servo_torques_at_plant"]["rate_hz"] if rt else None
    print(json.dumps({
        "benchmark": "bench_multihost", "smoke": args.smoke, "repeat": repeat,
        "load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count(),
        "maneuver": "min_jerk 90 deg, tf 2 s, 6 s simulated (300 ticks)",
        "lockstep": lock, "realtime": rt,
        "targets": {"lockstep_split_speedup_min": 1.0, "realtime_rate_hz": [47.5, 52.5]},
        "met": {"lockstep_faster_than_real_time": split_speed >= 1.0,
                "realtime_50hz": None if rate is None else 47.5 <= rate <= 52.5},
        "wall_s": time.monotonic() - started}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

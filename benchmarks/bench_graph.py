"""Speed of the ROS 2 graph: lockstep through three processes and in one, and real-time jitter.

    python benchmarks/bench_graph.py [--repeat 3] [--realtime-duration 10] [--domain-id N] [--smoke]

--smoke: one multi-process and one single-process lockstep run, no 1 kHz or real-time run.

Prints one JSON document:

* ``lockstep_multi_process``: ``flexlink-bringup`` (plant, servo and player processes over DDS)
  playing a 6 s minimum-jerk 90 deg maneuver; the loop time is what the plant reports from
  t = 0 to the end (process start-up and shutdown are given separately as ``total_wall_s``,
  and the CPU time of all processes of the run, start-up included, as ``cpu_s_all_processes``;
  on a shared machine the load average tells how much of the 2 cores the run had).
  Target: at least 20x faster than real time.
* ``lockstep_single_process``: the same with ``--single-process``. Target: at least 100x.
* ``lockstep_multi_process_1khz_sensor``: the multi-process run with joint_states at 1 kHz.
* ``realtime``: ``--realtime`` for ``--realtime-duration`` s; the servo's period jitter
  |period - 20 ms| from the stamps of effort_command (the servo's clock when its timer ran),
  and the same for the plant's joint_states, p50 / p99 / max in microseconds.

Every ROS process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (unless the environment
sets a range) on ROS_DOMAIN_ID (--domain-id, else the environment's, else one derived from
the process id).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time

DONE = re.compile(r"reached t = ([0-9.]+) s: done in ([0-9.]+) s of wall time")


def bringup(args: list[str], env: dict, timeout: float = 120.0) -> dict:
    """Run flexlink-bringup; the plant's loop time and the whole run's wall time."""
    start = time.monotonic()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, "-m", "flexlink_ros.nodes.bringup", *args], env=env,
                          capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)
    total = time.monotonic() - start
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(f"bringup {' '.join(args)} failed ({proc.returncode}):\n"
                           f"{proc.stderr[-3000:]}")
    m = DONE.search(proc.stderr + proc.stdout)
    if m is None:
        raise RuntimeError(f"no 'done in' line from the plant:\n{proc.stderr[-3000:]}")
    sim, loop = float(m.group(1)), float(m.group(2))
    return {"sim_time_s": sim, "loop_wall_s": loop, "speedup": sim / loop, "total_wall_s": total,
            "cpu_s_all_processes": cpu}


def lockstep(label: str, extra: list[str], env: dict, repeat: int) -> dict:
    runs = [bringup(["--command", "min_jerk", "--tf", "2", "--duration", "6", *extra], env)
            for _ in range(repeat)]
    loops = [r["loop_wall_s"] for r in runs]
    return {"what": label, "maneuver": "min_jerk 90 deg, tf 2 s, 6 s simulated",
            "runs": runs, "loop_wall_s_median": statistics.median(loops),
            "loop_wall_s_best": min(loops),
            "speedup_median": 6.0 / statistics.median(loops), "speedup_best": 6.0 / min(loops),
            "total_wall_s_median": statistics.median(r["total_wall_s"] for r in runs)}


def jitter(stamps_ns: list[int], nominal_s: float) -> dict:
    import numpy as np
    t = np.sort(np.asarray(stamps_ns, dtype=np.int64)) / 1e9
    periods = np.diff(t)
    j = np.abs(periods - nominal_s) * 1e6
    return {"samples": int(periods.size),
            "period_p50_ms": float(np.percentile(periods, 50) * 1e3),
            "jitter_p50_us": float(np.percentile(j, 50)),
            "jitter_p99_us": float(np.percentile(j, 99)),
            "jitter_max_us": float(j.max())}


def realtime(env: dict, duration: float) -> dict:
    """Real-time graph for ``duration`` s, observed from this process."""
    os.environ.update(env)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from flexlink_ros.nodes.common import DATA_QOS

    rclpy.init()
    node = Node("bench_observer", namespace="/flexlink")
    stamps: dict[str, list[int]] = {"effort_command": [], "joint_states": []}

    def keep(topic):
        def callback(msg):
            stamps[topic].append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        return callback
    for topic in stamps:
        node.create_subscription(JointState, topic, keep(topic), DATA_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    proc = subprocess.Popen([sys.executable, "-m", "flexlink_ros.nodes.bringup", "--realtime",
                             "--command", "min_jerk", "--tf", "2",
                             "--duration", str(duration + 2.0)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        err = proc.communicate(timeout=30)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
        rclpy.try_shutdown()
    if proc.returncode != 0:
        raise RuntimeError(f"real-time bringup failed ({proc.returncode}):\n{err[-3000:]}")
    # skip the first second (start-up: the servo waits for its first measurement)
    out = {}
    for topic, label in (("effort_command", "servo"), ("joint_states", "plant")):
        s = sorted(stamps[topic])
        s = [x for x in s if x >= s[0] + 10**9] if s else s
        out[label] = jitter(s, 0.02) if len(s) > 10 else {"samples": len(s)}
    return {"what": "flexlink-bringup --realtime (three processes, wall-clock timers)",
            "observed_s": duration, "servo_period": out["servo"], "plant_sample_period":
            out["plant"], "note": "jitter = |period - 20 ms| between consecutive stamps"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--realtime-duration", type=float, default=10.0)
    ap.add_argument("--domain-id", type=int)
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--smoke", action="store_true", help="one lockstep run of each kind")
    args = ap.parse_args()
    if args.smoke:
        args.repeat = 1
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.pop("RMW_IMPLEMENTATION", None)
    if not env.get("ROS_LOG_DIR"):
        env["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="bench-graph-log-")
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    elif not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 101)
    load_before = os.getloadavg()
    result = {
        "benchmark": "bench_graph",
        "machine": {"cpus": os.cpu_count(), "load_avg_1_5_15_before": load_before,
                    "ros_domain_id": int(env["ROS_DOMAIN_ID"])},
        "lockstep_multi_process": lockstep("three node processes over DDS", [], env,
                                           args.repeat),
        "lockstep_single_process": lockstep("--single-process (one executor)",
                                            ["--single-process"], env, args.repeat),
    }
    if args.smoke:
        args.skip_realtime = True
    else:
        result["lockstep_multi_process_1khz_sensor"] = lockstep(
            "three node processes, joint_states at 1 kHz", ["--sensor-rate", "1000"], env,
            max(1, args.repeat - 1))
    result["smoke"] = args.smoke
    if not args.skip_realtime:
        result["realtime"] = realtime(env, args.realtime_duration)
    result["targets"] = {
        "multi_process_speedup_min": 20.0, "single_process_speedup_min": 100.0,
        "multi_process_met": result["lockstep_multi_process"]["speedup_median"] >= 20.0,
        "single_process_met": result["lockstep_single_process"]["speedup_median"] >= 100.0}
    result["met"] = {"multi_process_speedup": result["targets"]["multi_process_met"],
                     "single_process_speedup": result["targets"]["single_process_met"]}
    result["machine"]["load_avg_1_5_15_after"] = os.getloadavg()
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

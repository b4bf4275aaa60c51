"""How long a new ROS process takes to be discovered, with and without the flexlink profile.

    python benchmarks/bench_discovery.py [--trials 8] [--first-domain 40] [--smoke]

--smoke: one trial per variant. Target: no trial of the flexlink profile over 1 s.

Per trial: a listener process (one subscription) starts, waits 1 s, then starts a talker
process (one publisher) and measures the wall time from the talker's start until its
subscription counts the talker's publisher. That includes the talker's own start-up (Python,
rclpy, the DDS participant: ~0.3 s here). Half the trials run with Fast DDS defaults, half
with the profile every flexlink node loads (flexlink_ros.nodes.dds: more initial participant
announcements). Prints one JSON document: each trial's latency and per variant the median,
the maximum and how many trials took over 1 s (a missed announcement waits for the next
periodic one, up to 3 s later).

Every ROS process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, its own ROS_DOMAIN_ID
and a temporary ROS_LOG_DIR.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def talker() -> int:
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("talker")
    pub = node.create_publisher(String, "chatter", 10)
    end = time.monotonic() + 10.0
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    time.sleep(0.2)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def listener() -> int:
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("listener")
    sub = node.create_subscription(String, "chatter", lambda _: None, 10)
    time.sleep(1.0)   # an established participant, as a running graph is
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, __file__, "--role", "talker"])
    latency = None
    while time.monotonic() - t0 < 10.0:
        if sub.get_publisher_count() > 0:
            latency = time.monotonic() - t0
            break
        rclpy.spin_once(node, timeout_sec=0.005)
    proc.wait(timeout=30)
    print(json.dumps({"latency_s": latency}))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def trial(domain: int, profile: bool, log_dir: str) -> float | None:
    from flexlink_ros.nodes.dds import dds_profile_env
    env = {k: v for k, v in os.environ.items() if k not in PROFILE_VARS}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               ROS_LOG_DIR=log_dir)
    env.pop("RMW_IMPLEMENTATION", None)
    if profile:
        env.update(dds_profile_env(env))
    out = subprocess.run([sys.executable, __file__, "--role", "listener"], env=env,
                         capture_output=True, text=True, timeout=60)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1])["latency_s"] if lines else None


def summary(values: list) -> dict:
    found = sorted(v for v in values if v is not None)
    return {"trials": len(values), "not_found": len(values) - len(found),
            "median_s": round(found[len(found) // 2], 3) if found else None,
            "max_s": round(found[-1], 3) if found else None,
            "over_1s": sum(v is None or v > 1.0 for v in values)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=8, help="trials per variant")
    ap.add_argument("--first-domain", type=int, default=40)
    ap.add_argument("--smoke", action="store_true", help="one trial per variant")
    ap.add_argument("--role", choices=("bench", "listener", "talker"), default="bench",
                    help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.smoke:
        args.trials = 1
    if args.role == "talker":
        return talker()
    if args.role == "listener":
        return listener()
    results = {"defaults": [], "flexlink_profile": []}
    with tempfile.TemporaryDirectory(prefix="flexlink-bench-discovery-") as log_dir:
        domain = args.first_domain
        for _ in range(args.trials):   # interleaved: both variants see the same machine load
            for variant in results:
                results[variant].append(trial(domain, variant == "flexlink_profile", log_dir))
                domain += 1
    print(json.dumps({"benchmark": "discovery",
                      "latency_s": {k: [None if v is None else round(v, 3) for v in vals]
                                    for k, vals in results.items()},
                      "summary": {k: summary(v) for k, v in results.items()},
                      "smoke": args.smoke,
                      "machine": f"{os.cpu_count()} cores, load average "
                                 f"{os.getloadavg()[0]:.1f}",
                      "baseline": "Fast DDS defaults (the 'defaults' variant), same run",
                      "targets": {"flexlink_profile_trials_over_1s_max": 0},
                      "met": {"flexlink_profile_over_1s":
                              summary(results["flexlink_profile"])["over_1s"] == 0}},
                     indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

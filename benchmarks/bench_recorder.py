"""Does the recorder keep up with a 1 kHz sensor? Prints one JSON document.

    python benchmarks/bench_recorder.py [--sim-seconds 60] [--speeds 1 5 20 0] [--no-graph]
                                        [--domain 39]

Graph run (default on): the real lockstep graph (plant with sensor_rate 1000 Hz, servo, player
playing a 90 deg minimum-jerk move, as separate processes) recorded for ``--sim-seconds``;
the plant publishes /clock, joint_states and plant/state at 1 kHz, so every sample stamp from
0 to the end must be in the bag exactly once.

For each speed a fresh ``flexlink-recorder`` process (use_sim_time, the default topic set)
records a test publisher that emulates the lockstep plant with a 1 kHz sensor: per 1 ms of
simulation time one /clock and one /flexlink/joint_states (['hub','tip'], stamped), reliable,
depth 1000, transient local (the plant's QoS), for ``--sim-seconds`` of simulation time.
``speed`` is the multiple of real time the publisher is paced at (1 = a real 1 kHz sensor;
0 = as fast as it can publish). Reported per run: messages published and recorded per
topic, dropped, publish rate, wall time, the recorder's CPU time and the bag size. The
recorder is stopped with SIGINT (finalized bag) and the bag is read back with flexlink's
checking reader. The machine's load average is reported too: on 2 shared cores a busy
machine starves the DDS threads and costs samples (see the README).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def recorder_cmd(bag: Path) -> list[str]:
    exe = Path(sys.executable).parent / "flexlink-recorder"
    head = [str(exe)] if exe.exists() else [sys.executable, "-m", "flexlink_ros.nodes.recorder"]
    return head + ["--output", str(bag), "--ros-args", "-p", "use_sim_time:=true"]


def run_once(node, qos, workdir: Path, env: dict, sim_seconds: float, speed: float) -> dict:
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from flexlink_ros.bags import bag_info, read_topics

    # fresh publishers per run: a transient-local history must not leak into the next bag
    clock_pub = node.create_publisher(Clock, "/clock", qos)
    js_pub = node.create_publisher(JointState, "/flexlink/joint_states", qos)
    # a servo's and a player's publishers: with /clock this is a lockstep graph, and the
    # recorder records joint_states once it has matched them
    others = [node.create_publisher(JointState, f"/flexlink/{name}", qos)
              for name in ("effort_command", "command")]
    label = f"speed_{speed:g}"
    bag = workdir / label
    proc = subprocess.Popen(recorder_cmd(bag), env=env, start_new_session=True,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=open(workdir / f"{label}.log", "wb"))
    try:
        deadline = time.monotonic() + 30
        while (js_pub.get_subscription_count() == 0 or clock_pub.get_subscription_count() < 1):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f"the recorder did not subscribe; see {workdir / label}.log")
            time.sleep(0.05)
        time.sleep(0.3)
        foreign = {t: node.count_publishers(t) - 1 for t in ("/clock", "/flexlink/joint_states")}
        if any(foreign.values()):
            raise RuntimeError(f"another graph publishes on ROS_DOMAIN_ID "
                               f"{os.environ['ROS_DOMAIN_ID']} ({foreign}); pick another "
                               "--domain")
        n = int(round(sim_seconds * 1000)) + 1
        clock, js = Clock(), JointState()
        js.name = ["hub", "tip"]
        js.position, js.velocity, js.effort = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        period = 1e-3 / speed if speed > 0 else 0.0
        start = time.perf_counter()
        for k in range(n):
            if period:
                target = start + k * period
                while True:
                    now = time.perf_counter()
                    if now >= target:
                        break
                    if target - now > 2e-4:
                        time.sleep(target - now - 1e-4)
            sec, nsec = divmod(k * 1_000_000, 1_000_000_000)
            clock.clock.sec = js.header.stamp.sec = sec
            clock.clock.nanosec = js.header.stamp.nanosec = nsec
            js.position[0] = k * 1e-3
            clock_pub.publish(clock)
            js_pub.publish(js)
        wall = time.perf_counter() - start
        time.sleep(1.0)  # let the last messages arrive before stopping
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        _, status, usage = os.wait4(proc.pid, 0)
        for pub in (clock_pub, js_pub, *others):
            node.destroy_publisher(pub)
    topics = read_topics(bag, ["/clock", "/flexlink/joint_states"])
    recorded = {t: topics[t].count for t in topics}
    info = bag_info(bag)
    js_rec = topics["/flexlink/joint_states"]
    # which samples were lost (positions carry the tick index)
    got = set((js_rec["position"][:, 0] * 1000).round().astype(int).tolist())
    return {
        "speed_x_realtime": speed if speed > 0 else "max",
        "load_avg_1min_after": os.getloadavg()[0],
        "sim_seconds": sim_seconds,
        "published": {"/clock": n, "/flexlink/joint_states": n},
        "recorded": recorded,
        "dropped": {t: n - c for t, c in recorded.items()},
        "first_missing_tick": min(set(range(n)) - got) if len(got) < n else None,
        "publish_rate_msgs_per_s": 2 * n / wall,
        "wall_s": wall,
        "recorder_exit": os.waitstatus_to_exitcode(status),
        "recorder_cpu_s": usage.ru_utime + usage.ru_stime,
        "bag_bytes": info.size_bytes,
        "bag_complete": info.complete,
    }


def node_cmd(node: str, *args) -> list[str]:
    exe = Path(sys.executable).parent / f"flexlink-{node}"
    head = [str(exe)] if exe.exists() else [sys.executable, "-m", f"flexlink_ros.nodes.{node}"]
    return head + [str(a) for a in args]


def stop(proc: subprocess.Popen) -> None:
    """SIGINT to the process group, SIGKILL after 10 s; always reaped."""
    for sig in (signal.SIGINT, signal.SIGKILL):
        if proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=10)
            return
        except subprocess.TimeoutExpired:
            continue


def run_graph(workdir: Path, env: dict, sim_seconds: float) -> dict:
    """The lockstep graph with a 1 kHz sensor, recorded; counts per topic against the plant."""
    import math

    import numpy as np

    from flexlink_ros.bags import bag_info, read_topics
    from flexlink_ros.bags.reader import _gaps
    from flexlink_ros.params import default_params_path
    from flexlink_ros.simulation import min_jerk

    theta_c = min_jerk(math.radians(90), 2.0, sim_seconds)
    traj = workdir / "traj.json"
    traj.write_text(json.dumps({"t": (np.arange(theta_c.size) * 0.02).tolist(),
                                "theta_c": theta_c.tolist()}))
    bag = workdir / "graph_1khz"
    sim = ["--ros-args", "-p", "use_sim_time:=true"]
    procs = {}

    def start(name, argv):
        procs[name] = subprocess.Popen(argv, env=env, start_new_session=True,
                                       stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                       stderr=open(workdir / f"graph_{name}.log", "wb"))

    start("recorder", node_cmd("recorder", "--output", bag, "--params-file",
                               default_params_path(), "--ros-args", "-r", "__ns:=/flexlink",
                               "-p", "use_sim_time:=true"))
    start("servo", node_cmd("servo", *sim))
    start("player", node_cmd("player", *sim, "-p", f"trajectory_file:={traj}",
                             "-p", "autostart:=true"))
    wall0 = time.perf_counter()
    start("plant", node_cmd("plant", *sim, "-p", f"duration:={sim_seconds:.6f}",
                            "-p", "sensor_rate:=1000.0", "-p", "wait_for_observers:=1"))
    try:
        plant_exit = procs["plant"].wait(timeout=30 + 5 * sim_seconds)
    except subprocess.TimeoutExpired:
        plant_exit = None  # the graph hung: reported, not raised
    finally:
        wall = time.perf_counter() - wall0
        for name in ("servo", "player", "plant"):
            stop(procs[name])
        time.sleep(0.5)
        os.killpg(procs["recorder"].pid, signal.SIGINT)
        _, status, usage = os.wait4(procs["recorder"].pid, 0)
    topics = read_topics(bag)
    n = int(round(sim_seconds * 1000)) + 1
    per_topic = {}
    for name, data in topics.items():
        stamps = np.round(data.stamps() * 1000).astype(np.int64)
        per_topic[name] = {"recorded": data.count, "distinct_stamps": int(np.unique(stamps).size),
                           "missing_in_stream": _gaps(data.stamps())}
    sensor_topics = ["/clock", "/flexlink/joint_states", "/flexlink/plant/state"]
    sent = topics["/flexlink/joint_states"].publish_time  # the plant's send times (wall)
    lockstep_wall = float(sent.max() - sent.min()) * 1e-9 if len(sent) > 1 else float("nan")
    missing = {t: n - per_topic.get(t, {"distinct_stamps": 0})["distinct_stamps"]
               for t in sensor_topics}
    return {
        "run": "lockstep graph, sensor 1 kHz, servo 50 Hz (plant, servo, player processes)",
        "sim_seconds": sim_seconds,
        "load_avg_1min_after": os.getloadavg()[0],
        "expected_samples_per_sensor_topic": n,
        "topics": per_topic,
        "missing_sensor_samples": missing,
        "plant_exit": plant_exit,
        "graph_wall_s_with_startup": wall,
        "lockstep_wall_s": lockstep_wall,
        "sim_x_realtime": sim_seconds / lockstep_wall,
        "sensor_msgs_per_s_wall": 3 * n / lockstep_wall,
        "recorder_exit": os.waitstatus_to_exitcode(status),
        "recorder_cpu_s": usage.ru_utime + usage.ru_stime,
        "bag_bytes": bag_info(bag).size_bytes,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-seconds", type=float, default=60.0)
    ap.add_argument("--speeds", type=float, nargs="*", default=[1.0, 5.0, 20.0, 0.0],
                    help="multiples of real time (0 = unpaced; 1 takes --sim-seconds of wall "
                    "time)")
    ap.add_argument("--no-graph", action="store_true", help="skip the real-graph run")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", 39)))
    ap.add_argument("--smoke", action="store_true",
                    help="2 s of simulation time, the real-time speed only, no graph run")
    args = ap.parse_args()
    if args.smoke:
        args.sim_seconds, args.speeds, args.no_graph = 2.0, [1.0], True
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("RMW_IMPLEMENTATION", None)
    workdir = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    os.environ.setdefault("ROS_LOG_DIR", str(workdir / "ros_log"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)

    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    # the real graph first, on a quiet DDS domain
    graph = None if args.no_graph else run_graph(workdir, env, args.sim_seconds)
    rclpy.init()
    node = Node("bench_sensor_1khz")
    # the plant's QoS (flexlink_ros.nodes.common.DATA_QOS)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    runs = []
    try:
        for speed in args.speeds:
            runs.append(run_once(node, qos, workdir, env, args.sim_seconds, speed))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    ok = [r for r in runs if all(v == 0 for v in r["dropped"].values())]
    out = {
        "benchmark": "recorder keeps up with a 1 kHz sensor (lockstep emulation)",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "load_avg_1min": os.getloadavg()[0]},
        "graph": graph,
        "runs": runs,
        "no_drops_up_to_msgs_per_s": max((r["publish_rate_msgs_per_s"] for r in ok),
                                         default=0.0),
        "target": "0 dropped at 1 kHz sensor rate (2000 msgs/s with /clock)",
        "smoke": args.smoke,
        "targets": {"dropped_at_1khz_max": 0},
        "met": {"no_drops_at_1khz": any(r in ok for r in runs
                                        if r["speed_x_realtime"] == 1.0)},
        "workdir": str(workdir),
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

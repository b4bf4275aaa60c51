"""Start-up races: recorder, plant, servo, player and optimizer started in different orders and
all at once (as ``ros2 launch`` does); every bag must hold the whole lockstep run.

Each order is one test case; FLEXLINK_START_ORDER_REPEAT (default 1) runs every case that
many times (``FLEXLINK_START_ORDER_REPEAT=4`` gives 24 runs).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ros
pytest.importorskip("rclpy")

NODES = ("recorder", "plant", "servo", "player", "optimizer")
#: every node first once (rotations of the launch file's order), and all at once
ORDERS = [NODES[k:] + NODES[:k] for k in range(len(NODES))] + [None]
REPEAT = max(1, int(os.environ.get("FLEXLINK_START_ORDER_REPEAT", "1")))
DURATION_S = 1.0
STAGGER_S = 0.2   # wall time between two starts in an order
TICKS = int(DURATION_S * 50)


def argv(name: str, bag) -> list[str]:
    base = [sys.executable, "-m", f"flexlink_ros.nodes.{name}"]
    if name == "recorder":
        return base + ["--output", str(bag)]
    ros = {"plant": ["-p", "wait_for_observers:=1", "-p", f"duration:={DURATION_S}"],
           "optimizer": ["-p", "model:=second_order"]}.get(name, [])
    return base + ["--ros-args", *ros]


@pytest.mark.parametrize("repeat", range(REPEAT))
@pytest.mark.parametrize("order", ORDERS, ids=lambda o: "-".join(o) if o else "all_at_once")
def test_every_start_order_records_the_whole_run(order, repeat, spawn, ros_domain_id, tmp_path):
    from flexlink_ros.bags import read_topics
    bag = tmp_path / "bag"
    procs = {}
    for name in order or NODES:
        procs[name] = spawn(argv(name, bag))
        if order:
            time.sleep(STAGGER_S)
    plant = procs["plant"]
    try:
        assert plant.wait(90) == 0, spawn.output(plant)
    finally:   # SIGINT to the rest at once, the recorder last (it finalizes the bag)
        rest = [procs[n] for n in ("player", "servo", "optimizer")]
        for proc in rest:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc in rest:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                spawn.stop(proc)
        spawn.stop(procs["recorder"])
    assert procs["recorder"].returncode == 0, spawn.output(procs["recorder"])
    topics = read_topics(bag)
    want = [k * 20_000_000 for k in range(TICKS + 1)]
    for topic in ("/flexlink/joint_states", "/flexlink/effort_command", "/clock"):
        assert topic in topics, (topic, sorted(topics), spawn.output(procs["recorder"]))
        got = [int(round(t * 1e9)) for t in topics[topic].stamps()]
        assert got == want, (topic, len(got), spawn.output(procs["recorder"]))
    # the player sends each command one tick ahead
    assert topics["/flexlink/command"].count >= TICKS + 1
    # the deflected-shape marker is recorded too (for RViz / Foxglove from the bag)
    assert topics["/flexlink/plant/link_shape"].count > 0

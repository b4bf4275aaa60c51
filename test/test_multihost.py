"""Plant and servo on two hosts: the graph split across two network namespaces.

Two Linux network namespaces joined by a veth pair behave as two machines on one private
link. Namespace A ("machine A") runs the plant and the recorder, namespace B ("machine B")
the servo, the player and the optimizer, each side started by ``flexlink bringup --only``
exactly as docs/multihost.md tells users to. Each namespace has only its loopback and its
end of the veth, with 10.231.0.1/30 (A) and 10.231.0.2/30 (B): addresses that exist only
inside the two namespaces. Nothing can leave them:

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` + ``ROS_STATIC_PEERS=<peer address>``: Fast DDS
  sends discovery to loopback and, by unicast, to the one peer address across the veth;
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``: Fast DDS multicasts discovery on every interface
  of its namespace, and inside these namespaces those are loopback and the veth, whose /30
  holds nothing but the peer. It is the mode that must never run in the host's own
  namespace here (it would multicast on the machine's real network), and it does not: only
  ``ip netns exec`` children get it.

The test process itself stays on loopback (its single-host baseline run is in the host's
namespace with LOCALHOST discovery, as every other test). Needs root and ``ip`` (iproute2)
to create namespaces; skipped, saying why, where it cannot. Every namespace is named
``flexlink-t<pid>-<n><side>`` and deleted by the fixture's finalizer whatever the test's
outcome; namespaces left by a killed session (their pid gone) are deleted before new ones
are made. Node processes are stopped by the ``spawn`` fixture (SIGINT to each process group,
then SIGTERM, SIGKILL) and reaped.

Checked: in lockstep the streams recorded on machine A equal those of the single-host run
byte for byte and ``reference_run``/``simulate()`` exactly, with the optimizer's
``~/optimize`` and the player's ``~/start`` called from machine A; in real time the loop's
torques reach the plant at 50 Hz (rate, period jitter and one-way latency printed); a cut of
the link mid-run (``ip link set ... down``) makes the plant run on in real time, its
watchdog zero the torque exactly ``watchdog_timeout`` of plant time after the last command,
and every node log the loss; the link back up, the lockstep resumes and servo and player
follow.
"""
from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexlink_ros.loop.cores import reference_run
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import min_jerk, pd_torque, simulate

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message  # noqa: E402

from conftest import SCRIPTS_DIR  # noqa: E402
from netns_pair import (ADDRESS_A, ADDRESS_B, DISCOVERY_MODES, NS_PREFIX, Link,  # noqa: E402
                        discovery_env, in_namespace, ip, new_pair_name,
                        remove_stale_namespaces, why_no_namespaces)
from test_nodes_graph import TICK_NS, TOPICS, assert_matches_simulator, stamp  # noqa: E402

LOOP_TOPICS = ("joint_states", "effort_command", "command", "plant/state", "/clock")
TARGET_DEG, TF, DURATION = 90.0, 2.0, 5.0
CUT_S = 6.0   # wall seconds the link is down: more than 250 samples of real time

#: One rclpy process on machine A calling std_srvs/Trigger services in turn (as
#: ``ros2 service call NAME std_srvs/srv/Trigger`` would); prints one JSON line per answer.
#: An argument ``@PATH`` waits until that file exists, ``+S`` waits S seconds.
CALLER = r"""
import json, os, sys, time
import rclpy
from std_srvs.srv import Trigger
rclpy.init()
node = rclpy.create_node("multihost_caller")
for name in sys.argv[1:]:
    if name[0] in "@+":
        end = time.monotonic() + (float(name[1:]) if name[0] == "+" else 300.0)
        while time.monotonic() < end and not (name[0] == "@" and os.path.exists(name[1:])):
            rclpy.spin_once(node, timeout_sec=0.05)
        continue
    client = node.create_client(Trigger, name)
    end = time.monotonic() + 60.0
    while not client.service_is_ready() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    if not client.service_is_ready():
        print(json.dumps({"service": name, "success": None, "message": "not found"}), flush=True)
        sys.exit(1)
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=60.0)
    r = future.result()
    print(json.dumps({"service": name, "success": r.success if r else None,
                      "message": r.message if r else "no answer",
                      "t": time.time()}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""

_BASELINE: dict = {}   # the single-host run, made once per session
LINK_SETTLE_S = 3.0    # a new link rests this long before a test starts nodes on it


# --------------------------------------------------------------------------------------------
# namespaces
# --------------------------------------------------------------------------------------------

@pytest.fixture
def link():
    """A fresh pair of namespaces for one test, deleted however the test ends."""
    why = why_no_namespaces()
    if why:
        pytest.skip(why)
    remove_stale_namespaces()
    pair = Link()
    try:
        pair.create()
    except (subprocess.CalledProcessError, OSError) as exc:
        pair.remove()
        err = getattr(exc, "stderr", "") or str(exc)
        pytest.skip(f"cannot create network namespaces here: {err.strip()}")
    # Nodes started within a second or two of the namespaces' creation lost the discovery
    # across the link in most runs of the link-cut test (machine A never saw machine B; the
    # neighbour tables were already resolved, so it is not ARP; the cause is not understood).
    # Two hosts whose cable has been in for a while are never in that state.
    time.sleep(LINK_SETTLE_S)
    try:
        yield pair
    finally:
        pair.remove()


# --------------------------------------------------------------------------------------------
# the two sides
# --------------------------------------------------------------------------------------------

def side_env(ros_env: dict[str, str], mode: str, peer: str) -> dict[str, str]:
    env = {k: v for k, v in ros_env.items() if k != "ROS_STATIC_PEERS"}
    env.update(discovery_env(mode, peer))
    return env


class Split:
    """Starts machine A's and machine B's shares of the graph in the two namespaces."""

    def __init__(self, link: Link, spawn, ros_env: dict[str, str], mode: str):
        self.link, self.spawn = link, spawn
        self.env_a = side_env(ros_env, mode, ADDRESS_B)
        self.env_b = side_env(ros_env, mode, ADDRESS_A)
        self.shown = {k: v for k, v in self.env_a.items()
                      if k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                               "ROS_STATIC_PEERS")}
        self.shown_b = {k: self.env_b[k] for k in self.shown}

    def machine_a(self, *args):
        argv = in_namespace(self.link.a, self.shown, SCRIPTS_DIR / "flexlink", "bringup", *args)
        print("machine A:", " ".join(argv[4:]))
        return self.spawn(argv, env=self.env_a)

    def machine_b(self, *args):
        argv = in_namespace(self.link.b, self.shown_b, SCRIPTS_DIR / "flexlink", "bringup",
                            *args)
        print("machine B:", " ".join(argv[4:]))
        return self.spawn(argv, env=self.env_b)

    def call_from_a(self, *services: str):
        """Trigger services in turn from machine A (a process in namespace A)."""
        return self.spawn(in_namespace(self.link.a, self.shown, sys.executable, "-c", CALLER,
                                       *services), env=self.env_a)


def answers(spawn, proc, timeout: float = 120.0) -> list[dict]:
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        spawn.stop(proc)
    out = Path(proc.stdout_path).read_text()
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def wait_for_text(procs, patterns: list[str], timeout: float) -> bool:
    """Until every pattern is in the output (stdout + stderr) of one of ``procs``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        text = "".join(Path(p.stderr_path).read_text(errors="replace") +
                       Path(p.stdout_path).read_text(errors="replace") for p in procs)
        if all(pat in text for pat in patterns):
            return True
        if any(p.poll() is not None for p in procs):
            return False
        time.sleep(0.05)
    return False


def finish(spawn, proc, timeout: float) -> int:
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        return spawn.stop(proc)


# --------------------------------------------------------------------------------------------
# bags
# --------------------------------------------------------------------------------------------

class BagStreams:
    """The loop's topics of a bag as raw CDR (``raw``) and messages (``messages()``), the
    interface of test_nodes_graph.Collector, plus each message's log time."""

    def __init__(self, bag: Path, namespace: str = "/flexlink"):
        from flexlink_ros.bags.reader import open_bag
        opened = open_bag(bag)
        names = {cid: ch.topic for cid, ch in opened.scan.channels.items()}
        self.raw: dict[str, list[bytes]] = {t: [] for t in LOOP_TOPICS}
        self.log_ns: dict[str, list[int]] = {t: [] for t in LOOP_TOPICS}
        for m in opened.scan.messages:
            full = names[m.channel_id]
            topic = full if full == "/clock" else full.removeprefix(namespace + "/")
            if topic in self.raw:
                self.raw[topic].append(bytes(m.data))
                self.log_ns[topic].append(int(m.log_time))

    def messages(self, topic: str) -> list:
        return [deserialize_message(b, TOPICS[topic]) for b in self.raw[topic]]


def single_host_run(spawn, tmp_path: Path) -> BagStreams:
    """The same graph in one namespace on loopback (made once, compared with every split)."""
    if "streams" not in _BASELINE:
        bag = tmp_path / "single_host"
        proc = spawn([SCRIPTS_DIR / "flexlink", "bringup", "--with-optimizer", "--tf", str(TF),
                      "--target-deg", str(TARGET_DEG), "--duration", str(DURATION),
                      "--record", bag])
        assert finish(spawn, proc, 180) == 0, spawn.output(proc)
        _BASELINE["streams"] = BagStreams(bag)
        _BASELINE["wall_s"] = _loop_wall_s(spawn.output(proc))
    return _BASELINE["streams"]


def _loop_wall_s(output: str) -> float | None:
    m = re.search(r"reached t = [\d.]+ s: done in ([\d.]+) s of wall time", output)
    return float(m.group(1)) if m else None


# --------------------------------------------------------------------------------------------
# tests
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv,match", [
    (["--only", "plant,motor"], "'--only': unknown node(s) motor; choose from plant, servo"),
    (["--only", ","], "'--only': no node named"),
    (["--only", "plant,recorder"], "give both 'recorder' in --only and --record"),
    (["--only", "plant", "--record", "bag"], "give both 'recorder' in --only and --record"),
    (["--only", "servo,player,optimizer", "--trajectory-file", __file__], "drop --trajectory-file"),
    (["--only", "plant", "--single-process"], "--single-process runs the whole graph"),
])
def test_bringup_only_bad_input_is_one_line_and_exit_2(argv, match, capsys):
    from flexlink_ros.cli.main import main as flexlink
    assert flexlink(["bringup", *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1, err


def test_bringup_only_plans_one_machines_share(tmp_path):
    from flexlink_ros.nodes.bringup import build_parser, make_plan

    def plan(*argv):
        made = make_plan(build_parser().parse_args(list(argv)), environ={})
        shutil.rmtree(made.run_dir, ignore_errors=True)
        return made
    a = plan("--only", "plant,recorder", "--record", str(tmp_path / "bag"), "--duration", "5")
    assert a.nodes == ("plant", "recorder") and set(a.extra) == {"recorder"}
    assert a.parameters["plant"]["wait_for_observers"] == 1 and a.duration == 5.0
    b = plan("--only", "servo,player,optimizer", "--tf", "2", "--target-deg", "90")
    assert b.nodes == ("servo", "player", "optimizer") and set(b.extra) == {"optimizer"}
    assert b.parameters["player"]["wait_for_trajectory"] is True
    assert "trajectory_file" not in b.parameters["player"]
    assert "tf:=2.0" in b.extra["optimizer"] and "--ros-args" in b.extra["optimizer"]
    c = plan("--only", "servo,player", "--command", "min_jerk", "--tf", "2")
    assert c.nodes == ("servo", "player") and not c.extra
    assert c.parameters["player"]["trajectory_file"].endswith("min_jerk.json")
    whole = plan("--with-optimizer", "--record", str(tmp_path / "bag"))
    assert whole.nodes == ("plant", "servo", "player", "recorder", "optimizer")


def test_stale_namespaces_of_dead_sessions_are_removed():
    why = why_no_namespaces()
    if why:
        pytest.skip(why)
    dead = 2 ** 22 + 1    # above pid_max's usual ceiling: no such process
    while Path(f"/proc/{dead}").exists():
        dead += 1
    name = f"{NS_PREFIX}{dead}-0a"
    try:
        ip("netns", "add", name)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"cannot create network namespaces here: {exc.stderr.strip()}")
    mine = f"{new_pair_name()}a"
    ip("netns", "add", mine)
    try:
        assert name in remove_stale_namespaces()
        listing = ip("netns", "list").stdout
        assert name not in listing and mine in listing   # a live session's are kept
    finally:
        ip("netns", "delete", name, check=False)
        ip("netns", "delete", mine, check=False)


@pytest.mark.parametrize("mode", DISCOVERY_MODES)
def test_lockstep_across_the_link_equals_the_single_host_run(link, spawn, ros_env, tmp_path,
                                                             mode):
    params = testbed_params()
    single = single_host_run(spawn, tmp_path)
    split = Split(link, spawn, ros_env, mode)
    bag = tmp_path / "machine_a"
    started = time.monotonic()
    b = split.machine_b("--only", "servo,player,optimizer", "--tf", str(TF),
                        "--target-deg", str(TARGET_DEG))
    a = split.machine_a("--only", "plant,recorder", "--record", bag, "--duration", str(DURATION))
    # machine A asks machine B's optimizer for the move; the player plays it from t = 0
    # then, once the run is over, the player's ~/start: it holds the end, and a replay would
    # jump back to 0 rad, so it is refused with the reason
    over = tmp_path / "run_over"
    caller = split.call_from_a("/flexlink/optimizer/optimize", f"@{over}",
                               "/flexlink/player/start")
    assert finish(spawn, a, 120) == 0, spawn.output(a) + spawn.output(b) + spawn.output(caller)
    wall = time.monotonic() - started
    over.touch()
    got = answers(spawn, caller)
    assert len(got) == 2 and got[0]["success"], (got, spawn.output(caller), spawn.output(b))
    assert got[1]["success"] is False and "would jump" in got[1]["message"], got
    assert spawn.stop(b) == 130, spawn.output(b)

    streams = BagStreams(bag)
    for topic in LOOP_TOPICS:   # byte for byte the single-host run
        assert streams.raw[topic] == single.raw[topic], topic
    cmd = streams.messages("command")
    theta_c = np.array([m.position[0] for m in cmd])
    n = int(round(DURATION / params.servo.period))
    assert theta_c[-1] == pytest.approx(math.radians(TARGET_DEG), abs=1e-9)
    assert_matches_simulator(streams, simulate(params, theta_c[:n + 1], DURATION), n)
    ref = reference_run(params, theta_c[:n + 1], DURATION)
    js = streams.messages("joint_states")
    assert [stamp(m) for m in js] == list(ref.sample_ns)
    assert np.array_equal([m.position[0] for m in js], ref.position[:, 0])
    assert np.array_equal([m.position[1] for m in js], ref.position[:, 1])
    assert np.array_equal([m.effort[0] for m in js], ref.effort)
    assert np.array_equal([m.effort[0] for m in streams.messages("effort_command")], ref.tau)
    loop = _loop_wall_s(spawn.output(a))
    base = _BASELINE.get("wall_s")
    print(f"\nlockstep across the veth ({mode}): {DURATION:g} s simulated, loop "
          f"{loop:.3f} s wall ({DURATION / loop:.1f}x real time); single host (same session): "
          f"{base:.3f} s ({DURATION / base:.1f}x); both sides up to the end {wall:.1f} s")


def _period_stats(log_ns: list[int]) -> dict:
    t = np.array(log_ns, dtype=np.int64)
    periods = np.diff(t) * 1e-9
    dev = np.abs(periods - 0.02)
    return {"rate_hz": (len(t) - 1) / ((t[-1] - t[0]) * 1e-9), "period_p50_ms":
            float(np.median(periods) * 1e3), "jitter_p50_ms": float(np.median(dev) * 1e3),
            "jitter_p99_ms": float(np.percentile(dev, 99) * 1e3),
            "jitter_max_ms": float(dev.max() * 1e3), "n": len(t)}


def test_realtime_loop_holds_50hz_across_the_link(link, spawn, ros_env, tmp_path):
    params = testbed_params()
    split = Split(link, spawn, ros_env, "static_peers")
    bag = tmp_path / "machine_a"
    b = split.machine_b("--only", "servo,player,optimizer", "--realtime", "--no-autostart",
                        "--tf", str(TF), "--target-deg", str(TARGET_DEG))
    a = split.machine_a("--only", "plant,recorder", "--realtime", "--record", bag,
                        "--duration", "60")
    # the player holds the trajectory's first value for 1 s, until started
    got = answers(spawn, split.call_from_a("/flexlink/optimizer/optimize", "+1",
                                           "/flexlink/player/start"))
    assert [g["success"] for g in got] == [True, True], (got, spawn.output(b))
    t_start = got[1]["t"]
    time.sleep(TF + 3.0)    # the move and its settling, in real time
    assert a.poll() is None and b.poll() is None, spawn.output(a) + spawn.output(b)
    assert spawn.stop(a) == 130, spawn.output(a)
    spawn.stop(b)

    streams = BagStreams(bag)
    eff = streams.messages("effort_command")
    js = streams.messages("joint_states")
    cmd = streams.messages("command")
    # the loop: the servo's torques as they reach the plant's machine, over the last 4 s
    log = np.array(streams.log_ns["effort_command"], dtype=np.int64)
    recent = log[log >= log[-1] - 4_000_000_000]
    stats = _period_stats(list(recent))
    latency = (log - np.array([stamp(m) for m in eff])) * 1e-6
    stats["latency_p50_ms"] = float(np.median(latency))
    stats["latency_p99_ms"] = float(np.percentile(latency, 99))
    plant = _period_stats(streams.log_ns["joint_states"][-200:])
    print(f"\nreal time across the veth: servo torques at the plant {stats}; "
          f"plant samples {plant}")
    assert 45.0 <= stats["rate_hz"] <= 55.0, stats
    assert stats["jitter_p50_ms"] <= 5.0, stats
    # player/start from machine A: theta_c held before it, then the move to the target
    t_cmd = np.array([stamp(m) for m in cmd]) * 1e-9
    theta_c = np.array([m.position[0] for m in cmd])
    before = theta_c[t_cmd < t_start - 0.1]
    assert before.size > 10 and np.all(before == before[0]), before
    target = math.radians(TARGET_DEG)
    assert theta_c[-1] == pytest.approx(target, abs=1e-9)
    band = params.actuator.coulomb / params.servo.kp
    assert abs(js[-1].position[0] - target) <= band + math.radians(1.0), js[-1].position[0]


def test_link_cut_trips_the_watchdog_and_the_lockstep_resumes(link, spawn, ros_env, tmp_path):
    params = testbed_params()
    duration = 20.0
    theta = min_jerk(math.pi / 2, duration, duration)   # always moving: torque never 0
    traj = tmp_path / "slow.json"
    traj.write_text(json.dumps({"t": [k / 50 for k in range(theta.size)],
                                "theta_c": theta.tolist()}))
    split = Split(link, spawn, ros_env, "static_peers")
    bag = tmp_path / "machine_a"
    b = split.machine_b("--only", "servo,player", "--trajectory-file", traj)
    a = split.machine_a("--only", "plant,recorder", "--record", bag, "--duration", str(duration))
    assert wait_for_text([a], ["lockstep started"], 60), spawn.output(a) + spawn.output(b)
    time.sleep(0.3)
    link.set_a("down")
    cut_at = time.monotonic()
    lost = ["running on in real time with the held torque", "watchdog, torque set to zero"]
    assert wait_for_text([a], lost, 20), spawn.output(a)
    assert wait_for_text([b], ["input lost: no message on /flexlink/joint_states",
                               "input lost: no message on /clock"], 20), spawn.output(b)
    # long enough for the plant to pass a point where a lockstep plant lets its recorder
    # acknowledge (every 250 samples): cut off, the servo and the player could not
    time.sleep(max(0.0, CUT_S - (time.monotonic() - cut_at)))
    link.set_a("up")
    cut_s = time.monotonic() - cut_at
    assert wait_for_text([a], ["lockstep resumed"], 30), spawn.output(a) + spawn.output(b)
    assert wait_for_text([b], ["input /flexlink/joint_states is back", "input /clock is back"],
                         30), spawn.output(b)
    assert finish(spawn, a, 120) == 0, spawn.output(a) + spawn.output(b)
    spawn.stop(b)
    # while cut off the plant ran on in real time: plant time kept up with the wall clock
    out_a = spawn.output(a)
    (wall0, t0), = re.findall(r"\[(\d+\.\d+)\] \[flexlink\.plant\]: no effort command for "
                              r"tick t = ([\d.]+) s within", out_a)
    (wall1, t1), = re.findall(r"\[(\d+\.\d+)\] \[flexlink\.plant\]: servo answered tick "
                              r"t = ([\d.]+) s: lockstep resumed", out_a)
    free_run = (float(t1) - float(t0)) / (float(wall1) - float(wall0))
    assert free_run >= 0.85, (free_run, out_a)

    streams = BagStreams(bag)
    js = [(stamp(m), m.position[0], m.velocity[0], m.effort[0])
          for m in streams.messages("joint_states")]
    n = int(round(duration / params.servo.period))
    # plant time went on tick by tick through the cut (in real time while it lasted)
    assert [s for s, *_ in js] == [k * TICK_NS for k in range(n + 1)]
    applied = np.array([e for *_, e in js])
    first = int(np.nonzero(applied)[0][0])   # t = 0 starts at rest: tau = 0 exactly
    zero = np.nonzero(applied[first:] == 0.0)[0] + first
    assert zero.size, "the watchdog never zeroed the torque"
    k_zero = k_back = int(zero[0])
    while k_back <= n and applied[k_back] == 0.0:
        k_back += 1
    assert k_back < n, "the torque never came back"
    # before the zeros the amplifier held the last command (ZOH), then exactly zero from
    # watchdog_timeout (0.1 s of plant time) after that command's tick
    held = applied[k_zero - 1]
    k_held = k_zero - 1
    while applied[k_held - 1] == held:
        k_held -= 1
    command_time = js[k_held][0] - TICK_NS
    zero_from = js[k_zero][0] - TICK_NS
    assert zero_from - command_time == 100_000_000, (command_time, zero_from, held)
    # the servo: every tick from the resumption on answered with the PD law of that tick's
    # sample and command; the player: every command is the trajectory's sample of its tick
    eff = {stamp(m): m.effort[0] for m in streams.messages("effort_command")}
    cmd = {stamp(m): m.position[0] for m in streams.messages("command")}
    assert all(cmd[s] == theta[min(s // TICK_NS, theta.size - 1)] for s in cmd)
    sample = {s: (theta_k, theta_dot_k) for s, theta_k, theta_dot_k, _ in js}
    kp, kd = params.servo.kp, params.servo.kd
    assert all(eff[s] == pd_torque(kp, kd, cmd[s], *sample[s]) for s in eff)
    m = re.search(r"servo answered tick t = ([\d.]+) s: lockstep resumed", spawn.output(a))
    resumed = int(round(float(m.group(1)) / params.servo.period))
    # (between the link's return and the resumption the plant applies the servo's late
    # answers, and the watchdog may trip again: an amplifier's behaviour)
    assert k_zero < resumed < n, (k_zero, resumed, k_back)
    # from the resumption on every tick is answered and applied over the next period
    assert all(k * TICK_NS in eff for k in range(resumed, n + 1))
    assert all(applied[k + 1] == eff[k * TICK_NS] for k in range(resumed, n))
    print(f"\nlink cut for {cut_s:.1f} s wall: free run at {free_run:.2f}x real time; "
          f"last command at t = {command_time / 1e9:.2f} s, "
          f"torque zero from t = {zero_from / 1e9:.2f} s to {js[k_back][0] / 1e9:.2f} s, "
          f"lockstep answered again from t = {resumed * 0.02:.2f} s")

"""flexlink-bringup: the simulated testbed graph in one command.

    flexlink-bringup --command step --target-deg 90 --duration 6
    flexlink-bringup --command min_jerk --tf 2 --record runs/mj90
    flexlink-bringup --trajectory-file design.json --single-process
    flexlink-bringup --with-optimizer --tf 2 --target-deg 90 --record runs/opt
    flexlink-bringup --only plant,recorder --record runs/split --duration 6   # machine A
    flexlink-bringup --only servo,player,optimizer                            # machine B

Starts plant, servo and player (and the recorder with --record, the optimizer with
--with-optimizer) as separate node processes, each in its own process group, and stops them
after --duration seconds of simulation time: SIGINT to each group (the recorder last, so the
bag is finalized), then reaps them. Ctrl-C does the same. With --only it starts just those
nodes (one machine's share of a graph split across machines, docs/multihost.md); without the
plant it runs until Ctrl-C or --timeout. The exit code is 0 when the run
reached --duration, 1 when a node died or stopped with an error (its name and exit code are
printed; e.g. the plant stops when the tip deflection leaves the one-mode model's validity
range) or the optional --timeout passed, 2 for bad options or files, 130 when interrupted.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..contract import NAMESPACE
from ..errors import FlexlinkError, ParameterError
from ..params import default_params_path, load_params
from .dds import dds_profile_env

STOP_ORDER = ("optimizer", "player", "servo", "plant", "recorder")
NODE_NAMES = ("plant", "servo", "player", "recorder", "optimizer")
SIGINT_WAIT_S = 5.0
SIGTERM_WAIT_S = 3.0

ENV_HELP = """environment: the nodes get ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (DDS discovery
stays on this machine) unless your environment already sets ROS_AUTOMATIC_DISCOVERY_RANGE,
ROS_LOG_DIR=<a temporary folder> unless ROS_LOG_DIR is set, and a Fast DDS profile with a
20 ms reliability heartbeat (FASTRTPS_DEFAULT_PROFILES_FILE) unless you name your own.
ROS_DOMAIN_ID and everything else is passed through."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of flexlink-bringup (also used by ``flexlink bringup``)."""
    p.add_argument("--params", metavar="YAML",
                   help="parameter file for every node (default: the shipped config/testbed.yaml)")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--command", choices=("step", "min_jerk", "hold"), default="step",
                      help="command to play (default step): step to --target-deg at t = 0, a "
                      "minimum-jerk move reaching it at --tf, or hold 0")
    what.add_argument("--trajectory-file", metavar="FILE",
                      help="play this trajectory (JSON with t, theta_c lists or CSV t,theta_c)")
    what.add_argument("--with-optimizer", action="store_true",
                      help="also start flexlink-optimizer, ask it for a --tf move to "
                      "--target-deg and play its trajectory")
    p.add_argument("--target-deg", type=float, default=90.0, help="target angle, deg (90)")
    p.add_argument("--tf", type=float, default=2.0, help="move time of min_jerk / the optimizer, s")
    p.add_argument("--duration", type=float, default=None,
                   help="simulation seconds to run (default 6, or the trajectory + 2 s)")
    p.add_argument("--realtime", action="store_true",
                   help="real-time mode: wall-clock timers like hardware, no /clock "
                   "(default: lockstep, deterministic)")
    p.add_argument("--single-process", action="store_true",
                   help="plant, servo and player in this process on one executor (fastest)")
    p.add_argument("--record", metavar="BAG_DIR",
                   help="also run flexlink-recorder writing this bag; it starts first and "
                   "stops last")
    p.add_argument("--namespace", default=NAMESPACE, help="namespace of the nodes (/flexlink)")
    p.add_argument("--sensor-rate", type=float, metavar="HZ",
                   help="joint_states rate (default: the params file's sensor.rate)")
    p.add_argument("--no-state", action="store_true",
                   help="do not publish the true state on plant/state")
    p.add_argument("--no-autostart", action="store_true",
                   help="load the trajectory but wait for the player's ~/start service")
    p.add_argument("--wait-for-observers", type=int, default=0, metavar="N",
                   help="lockstep: N recorders besides a --record one: the plant waits for "
                   "them before t = 0, the servo and the player before their first messages")
    p.add_argument("--only", metavar="NODES",
                   help="start only these nodes (comma-separated: plant, servo, player, recorder, "
                   "optimizer), one machine's share of a split graph; 'optimizer' makes the "
                   "player wait for its trajectory (call optimizer/optimize yourself, or add "
                   "--with-optimizer); without the plant bringup runs until Ctrl-C or --timeout")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S",
                   help="stop with exit code 1 after S wall seconds (default: no limit)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                   help="ROS arguments passed to every node (e.g. --log-level warn)")


def build_parser(prog: str = "flexlink-bringup") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0] + " " +
                                __doc__.split("\n\n")[2].replace("\n", " "),
                                epilog=ENV_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return p


# --------------------------------------------------------------------------------------------
# the plan: which processes with which arguments
# --------------------------------------------------------------------------------------------

@dataclass
class Plan:
    """What to start: argv per node name, the ROS parameters per node, the environment."""

    mode: str
    namespace: str
    duration: float
    params_path: str
    parameters: dict = field(default_factory=dict)   # node name -> {param: value}
    extra: dict = field(default_factory=dict)        # node name -> argv (recorder, optimizer)
    env: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    run_dir: str = ""
    nodes: tuple = ()                                # the nodes this bringup starts


def child_environment(environ: dict, run_dir: str) -> tuple[dict, list[str]]:
    """The environment of the nodes and what bringup set in it."""
    env = dict(environ)
    notes = []
    if not env.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        notes.append("ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST")
    if not env.get("ROS_LOG_DIR"):
        env["ROS_LOG_DIR"] = str(Path(run_dir) / "log")
        notes.append(f"ROS_LOG_DIR={env['ROS_LOG_DIR']}")
    env.setdefault("PYTHONUNBUFFERED", "1")
    dds = dds_profile_env(env)
    env.update(dds)
    notes += [f"{k}={v}" for k, v in dds.items()]
    return env, notes


def make_plan(args, environ: dict | None = None) -> Plan:
    """Check the options and files; build the plan (raises FlexlinkError on bad input)."""
    from ..loop.cores import PlantCore, load_trajectory_file  # no ROS import

    params_path = str(Path(args.params).resolve()) if args.params else str(default_params_path())
    params = load_params(params_path)
    if params.model.type not in ("flexible", "hardware"):
        raise ParameterError("the plant node needs model.type: flexible or hardware", file=params_path,
                             field="model.type", value=params.model.type)
    rate = params.servo.rate
    PlantCore(params, args.sensor_rate)  # checks the sensor rate against the servo rate
    for name, value in (("--target-deg", args.target_deg), ("--tf", args.tf),
                        ("--duration", args.duration if args.duration is not None else 1.0)):
        if not math.isfinite(value):
            raise ParameterError("must be finite", field=name, value=value)
    if not args.tf > 0:
        raise ParameterError("must be > 0 s", field="--tf", value=args.tf)
    if args.duration is not None and not args.duration > 0:
        raise ParameterError("must be > 0 s", field="--duration", value=args.duration)
    if args.wait_for_observers < 0:
        raise ParameterError("must be >= 0", field="--wait-for-observers",
                             value=args.wait_for_observers)
    only = _only_nodes(args)
    optimizing = args.with_optimizer or "optimizer" in only
    target = math.radians(args.target_deg)
    traj = load_trajectory_file(args.trajectory_file, rate) if args.trajectory_file else None
    if traj is not None:
        default_duration = traj.duration + 2.0
    elif optimizing:
        default_duration = max(6.0, args.tf + 4.0)
    else:
        default_duration = 6.0
    duration = args.duration if args.duration is not None else default_duration

    run_dir = tempfile.mkdtemp(prefix="flexlink-bringup-")
    trajectory_file = str(Path(args.trajectory_file).resolve()) if traj is not None else ""
    if traj is None and not optimizing:
        from ..simulation import min_jerk, step
        span = int(round(max(duration, args.tf) * rate)) / rate
        if args.command == "step":
            theta_c = step(target, span, rate)
        elif args.command == "min_jerk":
            theta_c = min_jerk(target, args.tf, span, rate)
        else:
            theta_c = step(0.0, span, rate)
        trajectory_file = str(Path(run_dir) / f"{args.command}.json")
        Path(trajectory_file).write_text(json.dumps(
            {"t": [k / rate for k in range(theta_c.size)], "theta_c": theta_c.tolist()}))
    namespace = args.namespace if args.namespace.startswith("/") else "/" + args.namespace
    mode = "realtime" if args.realtime else "lockstep"
    common = {"params_file": params_path, "mode": mode, "use_sim_time": mode == "lockstep"}
    observers = int(args.wait_for_observers + (1 if args.record else 0))
    plant = {**common, "duration": float(duration), "publish_state": not args.no_state,
             "wait_for_observers": observers}
    if args.sensor_rate:
        plant["sensor_rate"] = float(args.sensor_rate)
    player = {**common, "autostart": not args.no_autostart, "wait_for_observers": observers}
    if mode == "realtime":
        player["join_wait"] = 0.0   # a fresh graph: no running loop to join
    if trajectory_file:
        player["trajectory_file"] = trajectory_file
    if optimizing:
        player["wait_for_trajectory"] = True
    plan = Plan(mode=mode, namespace=namespace, duration=float(duration), params_path=params_path,
                parameters={"plant": plant, "servo": {**common, "wait_for_observers": observers},
                            "player": player},
                run_dir=run_dir, nodes=only)
    ros_tail = ["--ros-args", "-r", f"__ns:={namespace}",
                "-p", f"use_sim_time:={str(mode == 'lockstep').lower()}", *_user_ros_args(args)]
    if args.record:
        plan.extra["recorder"] = [*node_command("recorder"), "--output", args.record,
                                  "--params-file", params_path, *ros_tail]
    if "optimizer" in only:
        plan.extra["optimizer"] = [*node_command("optimizer"), *ros_tail,
                                   "-p", f"params_file:={params_path}",
                                   "-p", f"target:={float(target)!r}",
                                   "-p", f"tf:={float(args.tf)!r}"]
    plan.env, plan.notes = child_environment(dict(os.environ if environ is None else environ),
                                             run_dir)
    return plan


def _only_nodes(args) -> tuple[str, ...]:
    """The nodes to start: --only's list checked, else the whole graph of the options."""
    if args.only is None:
        return tuple(n for n in NODE_NAMES if n in ("plant", "servo", "player")
                     or (n == "recorder" and args.record) or (n == "optimizer" and
                                                              args.with_optimizer))
    names = tuple(n.strip() for n in args.only.split(",") if n.strip())
    unknown = [n for n in names if n not in NODE_NAMES]
    if unknown or not names:
        what = f"unknown node(s) {', '.join(unknown)}" if unknown else "no node named"
        raise ParameterError(f"{what}; choose from {', '.join(NODE_NAMES)}", field="--only",
                             value=args.only)
    if args.single_process:
        raise ParameterError("--single-process runs the whole graph; it cannot be split",
                             field="--only", value=args.only)
    if ("recorder" in names) != bool(args.record):
        raise ParameterError("the recorder runs where the bag is written: give both "
                             "'recorder' in --only and --record, or neither", field="--only",
                             value=args.only)
    if "optimizer" in names and args.trajectory_file:
        raise ParameterError("with the optimizer the player plays its trajectory; drop "
                             "--trajectory-file", field="--only", value=args.only)
    return tuple(n for n in NODE_NAMES if n in names)


def _user_ros_args(args) -> list[str]:
    extra = list(args.ros_args or [])
    return extra[1:] if extra[:1] == ["--ros-args"] else extra


def _ros_value(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value if value else "''"
    return str(value)


def node_command(name: str) -> list[str]:
    """How to start node ``name``: its console script next to this Python, else via -c."""
    script = Path(sys.executable).parent / f"flexlink-{name}"
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-c",
            f"import sys; from flexlink_ros.nodes.{name} import main; sys.exit(main())"]


def node_argv(plan: Plan, name: str, user_ros_args: list[str]) -> list[str]:
    argv = [*node_command(name), "--ros-args", "-r", f"__ns:={plan.namespace}"]
    for key, value in plan.parameters[name].items():
        argv += ["-p", f"{key}:={_ros_value(value)}"]
    return argv + user_ros_args


# --------------------------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------------------------

class OptimizerTrigger:
    """Calls the optimizer's ~/optimize service once (needs rclpy initialised)."""

    def __init__(self, namespace: str):
        from rclpy.node import Node
        from std_srvs.srv import Trigger

        self.node = Node("bringup", namespace=namespace)
        self.client = self.node.create_client(Trigger, "optimizer/optimize")
        self.request = Trigger.Request()
        self.future = None
        self.result: str = ""       # '' pending, 'ok', or the error
        self.asked_at = 0.0

    def step(self) -> str:
        """'' while pending; 'ok' or an error message once answered."""
        if self.result:
            return self.result
        if self.future is None:
            if self.client.service_is_ready():
                name = self.node.resolve_service_name(self.client.srv_name)
                print(f"flexlink-bringup: asking {name} for a trajectory", file=sys.stderr)
                self.future = self.client.call_async(self.request)
                self.asked_at = time.monotonic()
            return ""
        if self.future.done():
            response = self.future.result()
            if response is None or not response.success:
                why = response.message if response is not None else "no response"
                self.result = f"the optimizer failed: {why}"
            else:
                print(f"flexlink-bringup: optimizer: {response.message}", file=sys.stderr)
                self.result = "ok"
        return self.result


class Supervisor:
    """Starts the node processes, watches them, stops them in order."""

    def __init__(self, plan: Plan):
        self.plan = plan
        self.procs: dict[str, subprocess.Popen] = {}
        self.signalled: set[str] = set()
        self.ended_before_stop: set[str] = set()

    def start(self, name: str, argv: list[str]) -> None:
        print(f"flexlink-bringup: starting {name}: {shlex.join(argv)}", file=sys.stderr)
        self.procs[name] = subprocess.Popen(argv, env=self.plan.env, start_new_session=True,
                                            stdin=subprocess.DEVNULL,
                                            preexec_fn=_die_with_parent)

    def dead(self) -> tuple[str, int] | None:
        """(name, exit code) of a node that ended by itself, if any (the plant's 0 is done)."""
        for name, proc in self.procs.items():
            rc = proc.poll()
            if rc is not None and name not in self.signalled:
                return name, rc
        return None

    def stop(self) -> dict[str, int]:
        """SIGINT to every process group, the recorder last (so the bag gets everything and
        is finalized); SIGTERM, then SIGKILL, to what does not stop in time. Reaps them all."""
        codes: dict[str, int] = {}
        self.ended_before_stop = {n for n, p in self.procs.items() if p.poll() is not None}
        first = [n for n in STOP_ORDER if n in self.procs and n != "recorder"]
        for group in (first, ["recorder"] if "recorder" in self.procs else []):
            self.signalled.update(group)
            pending = [n for n in group if self.procs[n].poll() is None]
            for sig, wait in ((signal.SIGINT, SIGINT_WAIT_S), (signal.SIGTERM, SIGTERM_WAIT_S),
                              (signal.SIGKILL, 30.0)):
                if not pending:
                    break
                if sig != signal.SIGINT:
                    print(f"flexlink-bringup: {', '.join(pending)} did not stop: sending "
                          f"{signal.Signals(sig).name}", file=sys.stderr)
                for name in pending:
                    try:
                        os.killpg(self.procs[name].pid, sig)
                    except ProcessLookupError:
                        pass
                deadline = time.monotonic() + wait
                while pending and time.monotonic() < deadline:
                    pending = [n for n in pending if self.procs[n].poll() is None]
                    if pending:
                        time.sleep(0.02)
            for name in group:
                codes[name] = self.procs[name].wait()
                try:  # the leader is reaped; nothing it started may linger
                    os.killpg(self.procs[name].pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
        return codes


def _die_with_parent() -> None:
    """In the child: SIGTERM when bringup dies, even by SIGKILL (Linux), so no node lingers."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def describe_exit(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


def run(args) -> int:
    """Run the graph of ``args`` (parsed by :func:`build_parser`); returns the exit code."""
    plan = make_plan(args)
    if plan.notes:
        print(f"flexlink-bringup: set {', '.join(plan.notes)}", file=sys.stderr)
    print(f"flexlink-bringup: {plan.mode}, {plan.duration:g} s of simulation time, "
          f"{plan.params_path}", file=sys.stderr)
    interrupted = {"signal": 0}

    def on_signal(signum, _frame):
        interrupted["signal"] = signum
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    sup = Supervisor(plan)
    try:
        if "recorder" in plan.extra:
            sup.start("recorder", plan.extra["recorder"])
        if args.single_process:
            return _run_single(args, plan, sup, interrupted)
        return _run_processes(args, plan, sup, interrupted)
    finally:
        codes = sup.stop()
        for s, handler in old.items():
            signal.signal(s, handler)
        bad = {n: rc for n, rc in codes.items() if rc != 0 and n not in sup.ended_before_stop}
        if bad:
            print("flexlink-bringup: on shutdown " + ", ".join(
                f"{n} {describe_exit(rc)}" for n, rc in bad.items()), file=sys.stderr)
        logs = Path(plan.run_dir) / "log"
        if logs.is_dir():
            print(f"flexlink-bringup: node logs in {logs}", file=sys.stderr)
        else:
            shutil.rmtree(plan.run_dir, ignore_errors=True)


def _finish(reason: str, code: int) -> int:
    print(f"flexlink-bringup: {reason}", file=sys.stderr)
    return code


def _run_processes(args, plan: Plan, sup: Supervisor, interrupted: dict) -> int:
    user = _user_ros_args(args)
    for name in ("plant", "servo", "player"):
        if name in plan.nodes:
            sup.start(name, node_argv(plan, name, user))
    if "plant" not in plan.nodes:
        print("flexlink-bringup: no plant here: running until Ctrl-C (or --timeout)",
              file=sys.stderr)
    trigger = None
    executor = None
    if "optimizer" in plan.extra:
        sup.start("optimizer", plan.extra["optimizer"])
    if args.with_optimizer:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        os.environ.update(plan.env)
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        trigger = OptimizerTrigger(plan.namespace)
        executor = SingleThreadedExecutor()
        executor.add_node(trigger.node)
    started = time.monotonic()
    try:
        while True:
            if interrupted["signal"]:
                return _finish("interrupted: stopping the graph", 130)
            dead = sup.dead()
            if dead is not None:
                name, rc = dead
                if name == "plant" and rc == 0:
                    return _finish(f"done: reached t = {plan.duration:g} s "
                                   f"({time.monotonic() - started:.2f} s wall)", 0)
                if rc == 3:
                    return _finish(f"node '{name}' stopped with an error (exit code 3, see its "
                                   "log): stopping the graph", 1)
                return _finish(f"node '{name}' died ({describe_exit(rc)}): stopping the graph",
                               1)
            if trigger is not None:
                executor.spin_once(timeout_sec=0.05)
                state = trigger.step()
                if state and state != "ok":
                    return _finish(state, 1)
                if state == "ok":
                    _close_trigger(trigger)
                    trigger = None
            else:
                time.sleep(0.05)
            if args.timeout and time.monotonic() - started > args.timeout:
                return _finish(f"timed out after {args.timeout:g} s of wall time", 1)
    finally:
        if trigger is not None:
            _close_trigger(trigger)


def _close_trigger(trigger: OptimizerTrigger) -> None:
    from .common import shutdown_rclpy
    shutdown_rclpy([trigger.node])


def _run_single(args, plan: Plan, sup: Supervisor, interrupted: dict) -> int:
    os.environ.update(plan.env)
    from .single_process import run_graph

    if "optimizer" in plan.extra:
        sup.start("optimizer", plan.extra["optimizer"])
    started = time.monotonic()
    triggers: list[OptimizerTrigger] = []

    def setup() -> list:
        if "optimizer" not in plan.extra:
            return []
        triggers.append(OptimizerTrigger(plan.namespace))
        return [triggers[0].node]

    def poll() -> str:
        if interrupted["signal"]:
            return "interrupted"
        dead = sup.dead()
        if dead is not None:
            return f"node '{dead[0]}' died ({describe_exit(dead[1])})"
        if triggers:
            result = triggers[0].step()
            if result and result != "ok":
                return result
        if args.timeout and time.monotonic() - started > args.timeout:
            return f"timed out after {args.timeout:g} s of wall time"
        return ""

    p = plan.parameters
    out = run_graph(plan.namespace, p["plant"], p["servo"], p["player"], poll, setup,
                    _user_ros_args(args))
    if out["finished"]:
        rate = f", lockstep loop {out['loop_wall_s']:.3f} s" if out["loop_wall_s"] else ""
        return _finish(f"done: reached t = {plan.duration:g} s ({out['wall_s']:.2f} s wall"
                       f"{rate})", 0)
    if out["failure"]:
        return _finish(out["failure"], 1)
    if out["reason"] == "interrupted":
        return _finish("interrupted: stopped the graph", 130)
    return _finish(out["reason"], 1)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = run(args)
    except FlexlinkError as exc:
        print(f"flexlink-bringup: error: {exc}", file=sys.stderr)
        return 2
    exit_if_dds_hung(code)
    return code


def exit_if_dds_hung(code: int) -> None:
    """If rclpy's shutdown in this process hung in Fast DDS (common.shutdown_rclpy), leave
    with ``code`` without it (the node processes are stopped by then)."""
    common = sys.modules.get("flexlink_ros.nodes.common")
    if common is not None and common.SHUTDOWN_HUNG:
        print("flexlink-bringup: DDS shutdown hung (a Fast DDS participant-deletion race); "
              "exiting without it", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


if __name__ == "__main__":
    sys.exit(main())

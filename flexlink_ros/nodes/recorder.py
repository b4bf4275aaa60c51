"""The ``recorder`` node: writes the graph's topics to a crash-safe rosbag2 MCAP bag.

    flexlink-recorder --output BAG_DIR [--topics PATTERN ...] [--params-file YAML]
                      [--ros-args -p use_sim_time:=true]
    ros2 run flexlink_ros recorder --output 'runs/flexlink_{stamp}'

Raw subscriptions deliver the exact wire CDR, which is written as is (never re-serialized).
Log times are on this node's clock: simulation time when use_sim_time is true (the lockstep
graph; the latest /clock, read from the raw /clock messages), wall time otherwise.

Topics matching the patterns (default: everything under the node's namespace, ``/flexlink/*``
at the root, and ``/clock``) are recorded. The graph's own topics (joint_states, plant/state,
command, effort_command, trajectory, /clock) are subscribed at start-up with the QoS their
publishers offer (joint_states last, once the servo, player and plant are matched: the
lockstep plant waits for it); other topics are found by polling the graph twice a second, so
topics that appear later are recorded too. Each subscription matches its publishers' QoS
(reliable / transient local only when every publisher offers it); a topic enters the bag with
its first publisher or message.

Bag writing is :class:`flexlink_ros.bags.BagWriter`: chunks reach the disk at least every
``flush_period`` (0.5 s) of wall time, SIGINT and SIGTERM finalize the bag, a SIGKILLed bag is
mended by ``flexlink bag repair``.
"""
from __future__ import annotations

import argparse
import fnmatch
import importlib
import os
import shlex
import signal
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..contract import NAMESPACE
from ..bags import BagWriter
from ..bags import types as T
from ..errors import FlexlinkError
from .dds import dds_profile_env

DEFAULT_OUTPUT = "flexlink_{stamp}"
READY_TIMEOUT_S = 30.0  # wall seconds a discovered lockstep graph may take to be matched
IDLE_TIMEOUT_S = 2.0    # no lockstep graph in sight: record joint_states after this
READY_NEEDS = (T.EFFORT_COMMAND, T.COMMAND, T.CLOCK_TOPIC)
DRAIN_BATCH = 200   # messages taken from one topic before the next topic's turn
DRAIN_LIMIT = 5000  # messages per callback at most (timers and services must run too)
COALESCE_S = 0.002  # wall seconds the main loop lets messages queue up after a batch
QUEUE_DEPTH = 0  # 0: KEEP_ALL, the recorder's queue never drops (bursts, flushes)


def _seconds(duration) -> dict:
    ns = int(duration.nanoseconds)
    if ns <= 0 or ns >= 2 ** 63 - 1:
        return dict(T.INFINITE) if ns != 0 else {"sec": 0, "nsec": 0}
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def offered_qos(profile: QoSProfile) -> dict:
    """A publisher's QoS in rosbag2's metadata (version 9) form."""
    return {
        "history": profile.history.name.lower(),
        "depth": int(profile.depth),
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "deadline": _seconds(profile.deadline),
        "lifespan": _seconds(profile.lifespan),
        "liveliness": profile.liveliness.name.lower(),
        "liveliness_lease_duration": _seconds(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def subscription_qos(offered: list[QoSProfile], depth: int = QUEUE_DEPTH) -> QoSProfile:
    """The QoS that matches every publisher (rosbag2's rule): reliable / transient local
    only if all publishers offer it, else best effort / volatile."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL if depth <= 0 else HistoryPolicy.KEEP_LAST,
                      depth=max([depth] + [int(p.depth) for p in offered]),
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def spec_qos(spec: T.TopicSpec) -> QoSProfile:
    """The subscription QoS for a graph topic whose publisher QoS is known by design."""
    return QoSProfile(history=HistoryPolicy.KEEP_ALL if QUEUE_DEPTH <= 0
                      else HistoryPolicy.KEEP_LAST, depth=max(QUEUE_DEPTH, 1),
                      reliability=ReliabilityPolicy.RELIABLE
                      if spec.qos["reliability"] == "reliable" else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL
                      if spec.qos["durability"] == "transient_local"
                      else DurabilityPolicy.VOLATILE)


@dataclass
class _Recorded:
    """One recorded topic: its subscription and, once known, its channel in the bag."""

    topic: str
    msgtype: str
    cls: type
    default_offered: list = field(default_factory=list)
    sub: object = None
    qos: QoSProfile | None = None
    cid: int | None = None
    is_clock: bool = False


def clock_ns(data: bytes) -> int | None:
    """Nanoseconds of a CDR-serialized rosgraph_msgs/Clock (None if too short)."""
    if len(data) < 12:
        return None
    endian = "<" if data[1] & 1 else ">"  # encapsulation 0x0001: CDR little endian
    sec, nanosec = struct.unpack_from(endian + "iI", data, 4)
    return sec * 1_000_000_000 + nanosec


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name'."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise FlexlinkError(f"message type {msgtype} is not installed") from None


class Recorder(Node):
    """Subscribes (raw) to the matching topics and hands the bytes to a BagWriter."""

    def __init__(self, output: str | None = None, topics: list[str] | None = None,
                 params_file: str | None = None, *, flush_period: float | None = None,
                 discovery_period: float | None = None, description: str = "",
                 command: str | None = None):
        super().__init__("recorder")
        # ROS parameters give the launch-file route; command-line options win over them.
        output = output or self.declare_parameter("output", DEFAULT_OUTPUT).value
        topics = topics or list(self.declare_parameter("topics", [""]).value or [])
        topics = [t for t in topics if t]
        params_file = params_file or self.declare_parameter("params_file", "").value or None
        flush_period = flush_period or self.declare_parameter("flush_period", 0.5).value
        discovery_period = discovery_period or \
            self.declare_parameter("discovery_period", 0.5).value
        for name, value in (("flush_period", flush_period),
                            ("discovery_period", discovery_period)):
            if not (isinstance(value, (int, float)) and 0 < value < 3600):
                raise FlexlinkError(f"{name} must be in (0, 3600) s (got {value!r})")
        ns = self.get_namespace()
        if not topics:
            topics = [f"{ns.rstrip('/')}/*" if ns != "/" else "/flexlink/*", "/clock"]
        self.patterns = [p if p.startswith("/") else f"{ns.rstrip('/')}/{p}" for p in topics]
        params_yaml = None
        if params_file:
            from ..params import load_params
            load_params(params_file)  # a bad file fails here, before any bag is created
            params_yaml = Path(params_file).read_text()
        use_sim_time = bool(self.get_parameter("use_sim_time").value)
        self._use_sim_time = use_sim_time
        # Simulation time is read straight from the raw /clock messages (the latest one, as
        # rclpy's time source does), not through rclpy's time source: its deserializing /clock
        # callback and Time objects would more than double the recorder's CPU per message.
        self._sim_ns = 0
        self._clock_seen = False
        if use_sim_time:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self.bag = BagWriter(output, params_yaml=params_yaml, params_file=params_file,
                             command=command, description=description,
                             flush_period=flush_period,
                             run_extra={"node": self.get_fully_qualified_name(),
                                        "use_sim_time": str(use_sim_time).lower(),
                                        "topics": " ".join(self.patterns),
                                        "source": "flexlink-recorder"}).open()
        self._topics: dict[str, _Recorded] = {}
        self._drain_order: list[_Recorded] = []
        self.drained = 0  # messages taken since the main loop last looked
        self._skipped: set[str] = set()
        # The graph's own topics are subscribed at once, with the QoS its publishers offer, so
        # nothing published before the first graph poll is lost (real-time mode does not wait
        # for recorders); anything else matching is found by polling the graph.
        # Load the typestore and the graph's schemas now: done at the first message instead,
        # it stalls the executor for ~0.5 s just as the lockstep run starts.
        for spec in T.TOPICS:
            T.message_definition(spec.msgtype)
            T.type_hash(spec.msgtype)
        graph_ns = ns if ns != "/" else NAMESPACE
        self._pending = None  # joint_states: subscribed last, see _check_ready
        self._js_name = None
        self._withdrawn = False
        for spec in T.TOPICS:
            name = spec.full_name(graph_ns)
            if not self.matches(name):
                continue
            if spec is T.JOINT_STATES:
                self._pending = (name, spec)
                self._js_name = name
            else:
                self._subscribe(name, spec.msgtype, spec_qos(spec), default_offered=[spec.qos])
        self._ready_needs = [spec.full_name(graph_ns) for spec in READY_NEEDS
                             if spec.full_name(graph_ns) in self._topics]
        if use_sim_time and T.CLOCK_TOPIC.name not in self._topics:
            # /clock is not recorded but gives the time: follow it without writing it
            self._clock_tracker = self.create_subscription(
                message_class(T.CLOCK), T.CLOCK_TOPIC.name, self._track_clock,
                QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._started = steady.now()
        # wall-clock timers: with use_sim_time a paused simulation must not stop them
        self._ready_timer = self.create_timer(0.02, self._check_ready, clock=steady)
        self._steady = steady
        self.create_timer(float(discovery_period), self.discover, clock=steady)
        self.create_timer(min(0.25, float(flush_period) / 2), self.bag.maybe_flush, clock=steady)
        self.get_logger().info(f"recording {' '.join(self.patterns)} to {self.bag.path} "
                               f"(use_sim_time {str(use_sim_time).lower()})")
        self.discover()

    def matches(self, topic: str) -> bool:
        return any(fnmatch.fnmatchcase(topic, p) for p in self.patterns)

    def _graph_state(self) -> tuple[list[str], list[str], bool]:
        """(topics with a discovered publisher not matched yet, topics with no matched
        publisher, whether a lockstep loop is forming: a /clock publisher)."""
        unmatched, absent = [], []
        for t in self._ready_needs:
            matched = self._topics[t].sub.get_publisher_count()
            if self.count_publishers(t) > matched:
                unmatched.append(t)
            if matched == 0:
                absent.append(t)
        # a lockstep loop: only a lockstep plant publishes /clock; it cannot run without a
        # servo and a player, so with a /clock publisher in sight those are waited for
        clock = T.CLOCK_TOPIC.name
        lockstep = clock in self._ready_needs and self.count_publishers(clock) > 0
        return unmatched, absent, lockstep

    def _check_ready(self) -> None:
        """Subscribe to joint_states once the servo, player and plant publishers are matched.

        The lockstep plant starts t = 0 when joint_states has its observers, so subscribing
        to it last means the run cannot start before every other topic is being recorded.
        A discovered publisher that is not matched yet, or a lockstep loop (a /clock
        publisher) still missing its servo or player, is waited for up to
        READY_TIMEOUT_S (under CPU load discovery and matching take seconds); with no lockstep
        loop in sight (real time, or recording something else) it subscribes after
        IDLE_TIMEOUT_S. If a lockstep loop appears after that, before the first joint_states
        sample, and joint_states is transient local (nothing is lost by subscribing again),
        the subscription is withdrawn once and the wait starts again.
        """
        if self._pending is None:
            self._maybe_withdraw()
            return
        unmatched, absent, lockstep = self._graph_state()
        waiting = unmatched or (absent if lockstep or
                                self.count_publishers(self._pending[0]) == 0 else [])
        limit = READY_TIMEOUT_S if (lockstep or unmatched) else IDLE_TIMEOUT_S
        waited = (self._steady.now() - self._started).nanoseconds * 1e-9
        if waiting and waited < limit:
            return
        name, spec = self._pending
        self._pending = None
        if waiting:
            self.get_logger().warning(
                f"{', '.join(waiting)}: no matched publisher after {waited:.1f} s; recording "
                f"{name} anyway (the run may start before those are recorded)")
        rec = self._topics.get(name)
        if rec is None:
            self._subscribe(name, spec.msgtype, spec_qos(spec), default_offered=[spec.qos])
        else:  # re-subscribe after a withdrawal: same topic record, same bag channel
            rec.sub = self.create_subscription(rec.cls, name, self._callback(rec), rec.qos,
                                               raw=True)

    def _maybe_withdraw(self) -> None:
        """joint_states was subscribed with no lockstep graph in sight: if one appears
        before its first sample and is not matched yet, unsubscribe (once) so its plant
        waits for this recorder (the plant starts only with joint_states observed)."""
        name = self._js_name
        rec = self._topics.get(name)
        if self._withdrawn or rec is None or self.bag.counts.get(name, 0) > 0:
            self.destroy_timer(self._ready_timer)
            return
        unmatched, absent, lockstep = self._graph_state()
        if not (lockstep and (unmatched or absent)):
            return
        infos = self.get_publishers_info_by_topic(name)
        if not infos or any(i.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL
                            for i in infos):
            return   # only a transient-local publisher gives its samples again later
        self._withdrawn = True
        self.destroy_subscription(rec.sub)
        rec.sub = None
        self._pending = (name, T.JOINT_STATES)
        self._started = self._steady.now()
        self.get_logger().info(f"a lockstep graph appeared: waiting for "
                               f"{', '.join(unmatched or absent)} before recording {name}")

    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile,
                   default_offered: list[dict] | None = None) -> "_Recorded | None":
        try:
            cls = message_class(msgtype)
        except FlexlinkError as exc:
            self.get_logger().error(f"not recording {topic}: {exc}")
            self._skipped.add(topic)
            return None
        rec = _Recorded(topic, msgtype, cls, default_offered=default_offered or [],
                        is_clock=topic == T.CLOCK_TOPIC.name and msgtype == T.CLOCK)
        rec.sub = self.create_subscription(cls, topic, self._callback(rec), qos, raw=True)
        rec.qos = qos
        self._topics[topic] = rec
        self._drain_order = sorted(self._topics.values(), key=lambda r: not r.is_clock)
        return rec

    def _register(self, rec: "_Recorded", infos=None) -> None:
        """Add the topic to the bag, with the QoS its publishers offer (known or assumed)."""
        if rec.cid is not None:
            return
        if infos is None:
            infos = self.get_publishers_info_by_topic(rec.topic)
        digest = T.type_hash(rec.msgtype)
        reported = {str(i.topic_type_hash) for i in infos} - {"INVALID"}
        if reported and reported != {digest}:
            self.get_logger().warning(f"{rec.topic}: publishers report type hash "
                                      f"{sorted(reported)}, the schema written has {digest}")
        offered = [offered_qos(i.qos_profile) for i in infos] or rec.default_offered
        rec.cid = self.bag.add_topic(rec.topic, rec.msgtype, offered, digest)
        self.get_logger().info(f"recording {rec.topic} [{rec.msgtype}]")

    def discover(self) -> None:
        """Subscribe to every new matching topic that has a publisher (graph poll)."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._skipped or not self.matches(topic):
                continue
            if self._pending is not None and topic == self._pending[0]:
                continue  # subscribed by _check_ready
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            rec = self._topics.get(topic)
            profiles = [i.qos_profile for i in infos]
            if rec is None:
                msgtype = types[0]
                if len(types) > 1:
                    self.get_logger().warning(f"{topic} has several types {types}; recording "
                                              f"{msgtype}")
                rec = self._subscribe(topic, msgtype, subscription_qos(profiles))
                if rec is not None:
                    self._register(rec, infos)
                continue
            if rec.msgtype not in types:
                if topic not in self._skipped:
                    self.get_logger().error(f"{topic} is published as {types}, not "
                                            f"{rec.msgtype}: not recording it")
                    self._skipped.add(topic)
                continue
            self._register(rec, infos)
            needed = subscription_qos(profiles)
            if (needed.reliability, needed.durability) != (rec.qos.reliability,
                                                           rec.qos.durability) \
                    and rec.sub.get_publisher_count() < len(infos):
                # a publisher our assumed QoS cannot match: subscribe again with its QoS
                self.get_logger().warning(f"{topic}: matching the publishers' QoS "
                                          f"({needed.reliability.name.lower()}, "
                                          f"{needed.durability.name.lower()})")
                self.destroy_subscription(rec.sub)
                rec.sub = self.create_subscription(rec.cls, topic, self._callback(rec), needed,
                                                   raw=True)
                rec.qos = needed

    def _track_clock(self, data: bytes) -> None:
        ns = clock_ns(data)
        if ns is not None:
            self._sim_ns = ns
            self._clock_seen = True

    def _write_one(self, rec: "_Recorded", data: bytes, info: dict) -> None:
        if rec.cid is None:
            self._register(rec)
        # Log time on this node's clock at reception: simulation time (the latest /clock; a
        # /clock message is logged at its own time), else DDS's reception time (wall clock).
        if self._use_sim_time and not self._clock_seen and not rec.is_clock and \
                rec.msgtype != T.JOINT_TRAJECTORY and self.count_publishers(T.CLOCK_TOPIC.name) == 0:
            # a real-time graph: nothing publishes /clock, simulation time would stay 0
            self._use_sim_time = False
            self.get_logger().warning(f"{rec.topic} arrived and nothing publishes /clock "
                                      "(a real-time graph): logging on the wall clock, "
                                      "use_sim_time:=true overridden")
        if not self._use_sim_time:
            log = info.get("received_timestamp") or 0
        else:
            if rec.is_clock:
                ns = clock_ns(data)
                if ns is not None:
                    self._sim_ns = ns
                    self._clock_seen = True
            log = self._sim_ns
        self.bag.write(rec.cid, log, data, info.get("source_timestamp"),
                       info.get("publication_sequence_number") or 0)

    def _drain_all(self) -> None:
        """Take what is queued on every recorded topic (/clock first in each round).

        One executor callback then serves a whole lockstep tick (tens of samples on several
        topics): the executor's per-callback overhead (~0.3 ms) would otherwise dominate.
        """
        total = 0
        while total < DRAIN_LIMIT:
            taken = 0
            for rec in self._drain_order:
                sub = rec.sub
                if sub is None:   # joint_states withdrawn until the lockstep graph is matched
                    continue
                with sub.handle:
                    take = sub.handle.take_message
                    for _ in range(DRAIN_BATCH):
                        got = take(rec.cls, True)
                        if got is None:
                            break
                        self._write_one(rec, got[0], got[1])
                        taken += 1
            total += taken
            if not taken:
                break
        self.drained += total

    def _callback(self, rec: "_Recorded"):
        def on_message(data: bytes, info: dict) -> None:
            self._write_one(rec, data, info)
            self.drained += 1
            self._drain_all()

        return on_message

    def close(self) -> Path:
        path = self.bag.close()
        counts = ", ".join(f"{t} {n}" for t, n in self.bag.counts.items())
        self.get_logger().info(f"wrote {path}: {self.bag.message_count} messages ({counts})")
        return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flexlink-recorder", description=__doc__.split("\n\n")[0])
    p.add_argument("--output", "-o", metavar="BAG_DIR",
                   help=f"bag directory to create; never overwritten; '{{stamp}}' picks a new "
                   f"name each run (default: ROS parameter 'output', else {DEFAULT_OUTPUT})")
    p.add_argument("--topics", nargs="+", metavar="PATTERN",
                   help="topics or fnmatch patterns to record (default: <namespace>/* and "
                   "/clock); relative names are under the node namespace")
    p.add_argument("--params-file", metavar="YAML",
                   help="parameter file of the run: stored in the bag (run metadata)")
    p.add_argument("--description", default="", help="free text stored in the run metadata")
    p.add_argument("--flush-period", type=float, metavar="S",
                   help="wall seconds between chunk flushes (default 0.5)")
    p.add_argument("--discovery-period", type=float, metavar="S",
                   help="wall seconds between graph polls for new topics (default 0.5)")
    return p


def _program(argv0: str) -> str:
    """The name to record in the run metadata (python -c / -m give no useful argv[0])."""
    name = Path(argv0).name
    return "flexlink-recorder" if name in ("-c", "recorder.py", "__main__.py", "") else name


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    # Own signal handling: SIGINT/SIGTERM only set a flag and wake the executor, so a signal
    # never lands in the middle of writing a record; the bag is then finalized.
    os.environ.update(dds_profile_env(os.environ))
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop: dict = {"signal": None}
    node = None
    code = 0
    wake: list = []

    def on_signal(signum, _frame):
        stop["signal"] = signum
        for guard in wake:
            guard.trigger()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        node = Recorder(args.output, args.topics, args.params_file,
                        flush_period=args.flush_period, discovery_period=args.discovery_period,
                        description=args.description,
                        command=shlex.join([_program(argv[0])] + argv[1:]))
        wake.append(node.create_guard_condition(lambda: None))
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while stop["signal"] is None and rclpy.ok():
            executor.spin_once(timeout_sec=0.25)
            if node.drained and COALESCE_S > 0:
                # Messages were just taken: let the next ones queue up for a moment, so one
                # wake-up takes a batch (DDS holds them; the queue is KEEP_ALL)
                node.drained = 0
                time.sleep(COALESCE_S)
        code = 1 if stop["signal"] == signal.SIGTERM else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 1
    except FlexlinkError as exc:
        print(f"flexlink-recorder: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            try:
                node.close()
            finally:
                node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())

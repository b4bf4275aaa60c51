"""What the flexlink nodes share: topic names, QoS, parameter declaration, message helpers, main().

Topic names are relative (``joint_states``) and the nodes live in the namespace ``/flexlink``
by default, so ``--ros-args -r __ns:=/other`` moves a whole graph. Only ``/clock`` is absolute.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from sensor_msgs.msg import JointState

from ..errors import FlexlinkError, ParameterError
from ..params import Params, default_params_path, load_params
from ..loop.cores import NS_PER_S, stamp_ns
from .dds import dds_profile_env

from .. import contract as C

NAMESPACE = C.NAMESPACE
JOINT_STATES = C.JOINT_STATES.name     # plant -> servo: measured hub and tip
EFFORT_COMMAND = C.EFFORT_COMMAND.name  # servo -> plant: motor torque
COMMAND = C.COMMAND.name               # player -> servo: theta_c
TRAJECTORY = C.TRAJECTORY.name         # optimizer -> player: JointTrajectory
PLANT_STATE = C.PLANT_STATE.name       # plant: true state [theta, q1]
LINK_SHAPE = C.LINK_SHAPE.name         # plant: deflected shape (visualization_msgs/Marker)
LAST_SETPOINT = C.LAST_SETPOINT        # servo service: the theta_c of its last torque
CLOCK = C.CLOCK.name                   # plant: simulation time (lockstep)

HUB = C.HUB
MODES = ("lockstep", "realtime")


def qos_profile(q: C.Qos) -> QoSProfile:
    """The rclpy QoSProfile of a contract :class:`flexlink_ros.contract.Qos` (keep-last)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=q.depth,
                      reliability=ReliabilityPolicy.RELIABLE if q.reliability == "reliable"
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL
                      if q.durability == "transient_local" else DurabilityPolicy.VOLATILE)


#: Writers (reliable, transient-local, WRITER_DEPTH) and input subscriptions (reliable,
#: volatile: a default ``ros2 topic pub`` or ``create_publisher(Msg, topic, 10)`` matches, and
#: so do the transient-local writers); see flexlink_ros.contract and docs/ros_graph.md. The
#: nodes act only on samples published after they started (:meth:`FlexlinkNode.is_history`).
WRITER_DEPTH = C.WRITER_DEPTH
DATA_QOS = qos_profile(C.WRITER_QOS)
CLOCK_QOS = DATA_QOS
INPUT_QOS = qos_profile(C.INPUT_QOS)
#: The optimizer's trajectory: latched. The player subscribes it twice, transient-local (the
#: latched design reaches a player started later) and volatile (a default publisher's design
#: is played too); a design both deliver is taken once.
TRAJECTORY_QOS = qos_profile(C.TRAJECTORY_QOS)
TRAJECTORY_INPUT_QOS = qos_profile(C.TRAJECTORY_INPUT_QOS)
MARKER_QOS = qos_profile(C.MARKER_QOS)


def steady_clock() -> Clock:
    """A wall clock for timers that must run whatever /clock does."""
    return Clock(clock_type=ClockType.STEADY_TIME)


# --------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RosParam:
    """One ROS parameter of a node: its default, range and meaning (also the README table).

    ``default`` may be a callable of the loaded :class:`Params` (defaults from the file).
    """

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    read_only: bool = False
    choices: tuple = ()
    default_text: str = ""

    def descriptor(self, value: Any) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.choices:
            d.additional_constraints = "one of " + ", ".join(self.choices)
        if self.lo is not None and isinstance(value, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(self.lo),
                                                         to_value=float(self.hi), step=0.0)]
        elif self.lo is not None and isinstance(value, int) and not isinstance(value, bool):
            d.integer_range = [IntegerRange(from_value=int(self.lo), to_value=int(self.hi),
                                            step=1)]
        return d

    def check(self, value: Any) -> str:
        """'' if ``value`` is admissible, else the reason."""
        if self.choices and value not in self.choices:
            return f"{self.name} must be one of {', '.join(self.choices)} (got {value!r})"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} must be finite (got {value!r})"
        if isinstance(value, (int, float)) and not isinstance(value, bool) and \
                self.lo is not None and not self.lo <= value <= self.hi:
            return f"{self.name} must be in [{self.lo:g}, {self.hi:g}] (got {value!r})"
        return ""


def declare_parameters(node: Node, specs: Sequence[RosParam], params: Params | None) -> dict:
    """Declare ``specs`` on ``node`` and return name -> value.

    Raises
    ------
    ParameterError
        An override (``-p``, a params file) of the wrong type or out of range, naming the
        node and the parameter.
    """
    values = {}
    for spec in specs:
        default = spec.default(params) if callable(spec.default) else spec.default
        try:
            value = node.declare_parameter(spec.name, default, spec.descriptor(default)).value
        except Exception as exc:  # rclpy raises several types for bad overrides
            raise ParameterError(f"{exc}",
                                 field=f"{node.get_fully_qualified_name()}:{spec.name}") from None
        reason = spec.check(value)
        if reason:
            raise ParameterError(reason, field=f"{node.get_fully_qualified_name()}:{spec.name}")
        values[spec.name] = value
    return values


def check_parameter_update(specs: Sequence[RosParam], parameters: Sequence[Parameter],
                           extra: Callable[[Parameter], str] | None = None) -> SetParametersResult:
    """The on-set-parameters callback body: reject with a reason, accept otherwise."""
    by_name = {s.name: s for s in specs}
    for p in parameters:
        spec = by_name.get(p.name)
        if spec is not None:
            reason = spec.check(p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        if extra is not None:
            reason = extra(p)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


PARAMS_FILE = RosParam("params_file", "", "parameter YAML (physics, servo, sensor, effects); "
                       "empty: the shipped config/testbed.yaml", read_only=True,
                       default_text="'' (config/testbed.yaml)")
MODE = RosParam("mode", "lockstep", "lockstep: the plant owns /clock and waits for the servo "
                "each tick (deterministic); realtime: wall-clock timers like hardware",
                read_only=True, choices=MODES)


def load_node_params(node: Node) -> tuple[Params, str]:
    """Declare params_file and mode; load the parameter file (ParameterError if bad)."""
    path = node.declare_parameter("params_file", "", PARAMS_FILE.descriptor("")).value
    mode = node.declare_parameter("mode", "lockstep", MODE.descriptor("lockstep")).value
    reason = MODE.check(mode)
    if reason:
        raise ParameterError(reason, field=f"{node.get_fully_qualified_name()}:mode")
    params = load_params(path if path else default_params_path())
    return params, mode


def apply_time_rules(node: Node, mode: str) -> None:
    """The clock a loop node stamps with follows from its mode, whatever use_sim_time says.

    lockstep: simulation time (/clock from the plant), so use_sim_time is forced true (and
    logged: the plant's /clock is the only time of a lockstep run).
    realtime: the wall clock. Nothing publishes /clock in real time, so with
    use_sim_time:=true every stamp would be 0; it is set false with a warning.
    """
    requested = bool(node.get_parameter("use_sim_time").value)
    wanted = mode == "lockstep"
    if requested == wanted:
        return
    node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, wanted)])
    if wanted:
        node.get_logger().info("lockstep runs on the plant's /clock: use_sim_time forced to "
                               "true")
    else:
        node.get_logger().warning("real-time mode stamps with the wall clock and nothing "
                                  "publishes /clock: use_sim_time:=true overridden (set false)")


# --------------------------------------------------------------------------------------------
# messages
# --------------------------------------------------------------------------------------------

def msg_stamp_ns(header) -> int:
    return stamp_ns(header.stamp.sec, header.stamp.nanosec)


def joint_state(ns: int, names: list[str], position, velocity, effort) -> JointState:
    msg = JointState()
    msg.header.stamp.sec = ns // NS_PER_S
    msg.header.stamp.nanosec = ns % NS_PER_S
    msg.name = names
    msg.position = position
    msg.velocity = velocity
    msg.effort = effort
    return msg


class DropCounter:
    """Counts dropped messages per topic and warns at most once per second (wall time)."""

    def __init__(self, logger, period_s: float = 1.0):
        self.logger = logger
        self.period = period_s
        self.counts: dict[str, int] = {}
        self._last_warn: dict[str, float] = {}
        self._unreported: dict[str, int] = {}

    def drop(self, topic: str, reason: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._unreported[topic] = self._unreported.get(topic, 0) + 1
        now = time.monotonic()
        if now - self._last_warn.get(topic, -math.inf) >= self.period:
            self._last_warn[topic] = now
            n = self._unreported.pop(topic)
            self.logger.warning(f"dropped {n} bad message(s) on {topic} "
                                f"({self.counts[topic]} in total): {reason}")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class Throttle:
    """True at most once per ``period_s`` of wall time (for repeated warnings)."""

    def __init__(self, period_s: float = 1.0):
        self.period = period_s
        self._last = -math.inf

    def __call__(self) -> bool:
        now = time.monotonic()
        if now - self._last >= self.period:
            self._last = now
            return True
        return False


INPUT_LOSS_S = 1.0  # wall seconds of silence after which an input counts as lost


class InputMonitor:
    """Warns once when an input that was arriving stops for ``timeout_s`` of wall time (its
    publisher died or stalled), naming the topic, and says when it is back.

    The node keeps running; :meth:`seen` is called for every accepted message.
    """

    def __init__(self, node: Node, consequence: str, timeout_s: float = INPUT_LOSS_S):
        self.node = node
        self.consequence = consequence
        self.timeout = timeout_s
        self.last: dict[str, float] = {}
        self.lost: set[str] = set()
        self.losses = 0
        node.create_timer(timeout_s / 4, self.check, clock=steady_clock())

    def seen(self, topic: str) -> None:
        self.last[topic] = time.monotonic()
        if topic in self.lost:
            self.lost.discard(topic)
            self.node.get_logger().info(f"input {topic} is back")

    def check(self) -> None:
        now = time.monotonic()
        for topic, last in self.last.items():
            if topic not in self.lost and now - last >= self.timeout:
                self.lost.add(topic)
                self.losses += 1
                self.node.get_logger().warning(
                    f"input lost: no message on {topic} for {now - last:.1f} s (its publisher "
                    f"stopped or died); {self.consequence}")


#: How long a lockstep writer waits for the subscriptions the graph lists to be matched: the
#: graph lists an endpoint when discovery announces it, the writer matches it later (under
#: load by more than a second), and a volatile reader misses what went out before. Across a
#: link some listed endpoints never match, so each start may cost this much.
MATCH_PATIENCE_S = 2.0


def unmatched_subscribers(node: Node, publisher) -> int:
    """Subscriptions the graph lists on the publisher's topic that it has not matched yet."""
    return max(0, node.count_subscribers(publisher.topic_name)
               - publisher.get_subscription_count())


class MatchGate:
    """Holds a lockstep writer's first messages (in order) until it has matched every
    subscription the graph lists, and at least ``expected`` in all, or ``patience_s`` passed;
    then it stays open.

    Without it a recorder that subscribed a moment before t = 0 loses the start of the run
    (its reader is listed but the servo's writer does not send to it yet). ``expected`` covers
    a recorder this node has not even discovered yet: the plant starts t = 0 when *its* view
    of the graph holds the recorder, and another node's view may lag behind it. It counts
    every matched reader (a ``ros2 topic echo`` counts too), and only for a run's start: a
    node joining a running loop (first stamp after t = 0) waits for listed readers alone, so
    that its first answer comes within the plant's lockstep_timeout.
    """

    def __init__(self, node: Node, publisher, patience_s: float = MATCH_PATIENCE_S,
                 poll_s: float = 0.005, expected: int = 0):
        self.node = node
        self.publisher = publisher
        self.expected = expected
        self.patience_s = patience_s
        self.poll_s = poll_s
        self.open = False
        self._held: list = []
        self._since: float | None = None
        self._timer = None

    def publish(self, msg) -> None:
        if self.open:
            self.publisher.publish(msg)
            return
        self._held.append(msg)
        if self._since is None:
            self._since = time.monotonic()
            stamp = msg.header.stamp
            if stamp.sec or stamp.nanosec:   # joining a running loop, not starting one
                self.expected = 0
        self._check()

    def _check(self) -> None:
        missing = max(unmatched_subscribers(self.node, self.publisher),
                      self.expected - self.publisher.get_subscription_count())
        waited = time.monotonic() - self._since
        if missing and waited < self.patience_s:
            if self._timer is None:
                self._timer = self.node.create_timer(self.poll_s, self._check,
                                                     clock=steady_clock())
            return
        if missing:
            listed = unmatched_subscribers(self.node, self.publisher)
            why = (f"{listed} listed subscription(s) not matched after {waited:.1f} s (an "
                   "incompatible QoS, or across a link)" if listed else
                   f"{missing} of the {self.expected} expected subscription(s) (servo or plant, "
                   f"and wait_for_observers recorders) not found after {waited:.1f} s")
            self.node.get_logger().warning(
                f"{self.publisher.topic_name}: {why}; publishing anyway: they may miss the start")
        self.open = True
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
        held, self._held = self._held, []
        for msg in held:
            self.publisher.publish(msg)


def observers_parameter(topic: str) -> RosParam:
    """The servo's and the player's ``wait_for_observers`` (flexlink-bringup passes the plant's)."""
    return RosParam("wait_for_observers", 0, f"lockstep: nodes besides the loop's own (recorders) "
                    f"whose subscription of {topic} the first messages wait for (at most "
                    f"{MATCH_PATIENCE_S:g} s)", 0, 100, read_only=True)


#: How long a lockstep plant waits, per publisher, for observers to acknowledge its samples.
ACK_WAIT = Duration(seconds=1)


def await_acks(publishers, timeout: Duration = ACK_WAIT) -> list[str]:
    """Wait until every subscriber of each publisher (None skipped) acknowledged all of its
    samples; the topics still not acknowledged after ``timeout`` each."""
    return [pub.topic_name for pub in publishers
            if pub is not None and pub.get_subscription_count()
            and not pub.wait_for_all_acked(timeout)]


def flush(node: Node, timeout_s: float = 2.0) -> None:
    """Wait (at most ``timeout_s`` in all) until the subscribers acknowledged every sample.

    A sample a slow subscriber missed is sent again only while its writer exists, so a node
    waits for this before it goes away (with the 20 ms heartbeat of
    :mod:`flexlink_ros.nodes.dds` it takes a few tens of milliseconds).
    """
    deadline = time.monotonic() + timeout_s
    for pub in list(node.publishers):
        left = deadline - time.monotonic()
        if left <= 0:
            break
        try:
            if pub.topic_name in ("/parameter_events", "/rosout") or \
                    pub.get_subscription_count() == 0:
                continue
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * NS_PER_S)))
        except Exception:  # the context may already be shut down
            return


# --------------------------------------------------------------------------------------------
# node base and main()
# --------------------------------------------------------------------------------------------

class FlexlinkNode(Node):
    """A Node in the /flexlink namespace with a drop counter and a ``finished`` future.

    A slow steady timer keeps the executor waking up, so Ctrl-C (a Python KeyboardInterrupt)
    is handled within 0.1 s even when no message arrives. The lockstep loop's subscriptions
    are made with :meth:`create_loop_subscription`.
    """

    def __init__(self, name: str, namespace: str = NAMESPACE, **kwargs):
        super().__init__(name, namespace=namespace, **kwargs)
        self.finished = Future()
        self.drops = DropCounter(self.get_logger())
        self.failure = ""   # set when the node had to stop (main exits with code 3)
        self.start_wall_ns = time.time_ns()
        self.history_skipped = 0
        self._wake_timer = self.create_timer(0.1, _noop, clock=steady_clock())
        self.loop_node: Node | None = None
        self.loop_calls = 0   # loop callbacks run so far (spin() serves the node when idle)

    def create_loop_subscription(self, msg_type, topic: str, callback, qos: QoSProfile):
        """A subscription of the lockstep loop, on the companion node ``<name>_loop``.

        rclpy's executor rebuilds its wait set over every entity of its nodes for each wait,
        so with the node's parameter services, timers and time source a lockstep tick would
        pay for all of them. The companion (same namespace and context, no services, no
        rosout, no global arguments: the topic is resolved by this node, remaps included)
        holds only the loop's subscriptions and gets its own executor in :func:`spin`.
        """
        if self.loop_node is None:
            self.loop_node = Node(
                self.get_name() + C.LOOP_NODE_SUFFIX, namespace=self.get_namespace(),
                context=self.context, use_global_arguments=False, enable_rosout=False, start_parameter_services=False,
                parameter_overrides=[Parameter("start_type_description_service", value=False)])

        def counted(msg, info):
            self.loop_calls += 1
            callback(msg, info)
        return self.loop_node.create_subscription(msg_type, self.resolve_topic_name(topic),
                                                  counted, qos)

    def is_history(self, info) -> bool:
        """True for a sample published before this node started (transient-local history of
        an earlier run or of a node that was restarted): the loop must not act on it."""
        if info is not None and info.get("source_timestamp", 0) < self.start_wall_ns:
            self.history_skipped += 1
            return True
        return False

    def destroy_node(self) -> None:
        if self.loop_node is not None:
            self.loop_node.destroy_node()
            self.loop_node = None
        super().destroy_node()


def _noop() -> None:
    pass


LOOP_WAIT_S = 0.002        # the loop executor's wait returns at least this often (s)
FULL_SPIN_PERIOD_S = 0.01   # the node's own executor serves it at least this often (s)


def spin(node: FlexlinkNode, executor) -> None:
    """Spin ``node`` until ``node.finished``; its loop node (if any) on an executor of its own.

    The loop node's executor waits on the loop's subscriptions only; the node's executor
    (timers, parameter services, the time source's /clock) is served whenever a loop wait
    ran no callback, and at least every FULL_SPIN_PERIOD_S while the loop is busy.
    """
    loop = node.loop_node
    if loop is None:
        executor.spin_until_future_complete(node.finished)
        return
    loop_executor = SingleThreadedExecutor(context=node.context)
    loop_executor.add_node(loop)
    context = node.context
    last_full = 0.0
    finished = node.finished.done
    monotonic = time.monotonic
    try:
        while not finished():
            calls = node.loop_calls
            loop_executor.spin_once(timeout_sec=LOOP_WAIT_S)
            now = monotonic()
            if node.loop_calls == calls or now - last_full >= FULL_SPIN_PERIOD_S:
                last_full = now
                executor.spin_once(timeout_sec=0)
            if not context.ok():
                raise ExternalShutdownException()
    finally:
        loop_executor.remove_node(loop)
        loop_executor.shutdown(timeout_sec=0)


# --------------------------------------------------------------------------------------------
# main()
# --------------------------------------------------------------------------------------------

HELP = """usage: {prog} [--ros-args -p NAME:=VALUE ... -r __ns:=/NAMESPACE]

{doc}
ROS parameters (set with -p NAME:=VALUE or --params-file config/ros_params.yaml):
{table}
"""


def parameter_help(specs: Sequence[RosParam]) -> str:
    rows = []
    for s in specs:
        default = s.default_text or repr(s.default)
        rng = f" [{s.lo:g}, {s.hi:g}]" if s.lo is not None else ""
        ro = " (read-only)" if s.read_only else ""
        rows.append(f"  {s.name:<20} default {default}{rng}{ro}\n      {s.description}")
    return "\n".join(rows)


def node_main(factory: Callable[[], Node], prog: str, doc: str, specs: Sequence[RosParam],
              args: list[str] | None = None, help_table: str | None = None,
              executor_factory: Callable[[], Any] = SingleThreadedExecutor) -> int:
    """Run one node: rclpy.init, spin, Ctrl-C / SIGTERM handling, clean shutdown.

    The one start-up path of every flexlink executable (``help_table`` replaces the table
    made from ``specs`` in ``--help``).

    Returns 0 on Ctrl-C (SIGINT) or when the node finishes, 1 on external shutdown (SIGTERM),
    2 when the node cannot start (bad parameter file or parameter value: one line on stderr),
    3 when it had to stop (``node.failure``, e.g. the simulation left its validity range).
    """
    argv = list(sys.argv[1:] if args is None else args)
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in own or "--help" in own:
        print(HELP.format(prog=prog, doc=doc.strip(),
                          table=parameter_help(specs) if help_table is None else help_table))
        return 0
    # SIGINT stays Python's KeyboardInterrupt so the node can flush its last messages (set
    # explicitly: a shell starts background jobs with SIGINT ignored); SIGTERM becomes rclpy's
    # ExternalShutdownException.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    os.environ.update(dds_profile_env(os.environ))
    rclpy.init(args=[prog, *argv], signal_handler_options=SignalHandlerOptions.SIGTERM)
    node = None
    code = 0
    try:
        node = factory()
        executor = executor_factory()
        executor.add_node(node)
        spin(node, executor)
        flush(node)
        if node.failure:
            print(f"{prog}: error: {node.failure}", file=sys.stderr)
            code = 3
    except KeyboardInterrupt:
        if node is not None:
            try:
                flush(node)
            except KeyboardInterrupt:
                pass
    except ExternalShutdownException:
        code = 1
    except FlexlinkError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        code = 2
    except ParameterException as exc:  # e.g. -p target:=1 (an int for a double parameter)
        print(f"{prog}: error: bad parameter override: {exc}", file=sys.stderr)
        code = 2
    except Exception:
        if rclpy.ok():
            raise
        code = 1  # SIGTERM shut the context down while the executor was between waits
    finally:
        if not shutdown_rclpy([node] if node is not None else []):
            print(f"{prog}: DDS shutdown hung (a Fast DDS participant-deletion race); exiting "
                  "without it", file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    return code


SHUTDOWN_TIMEOUT_S = 3.0
SHUTDOWN_HUNG: list = []  # one entry per shutdown_rclpy() that timed out


def shutdown_rclpy(nodes: Sequence[Node], timeout_s: float = SHUTDOWN_TIMEOUT_S) -> bool:
    """Destroy ``nodes`` and shut rclpy down; False if that did not finish in ``timeout_s``.

    Fast DDS 2.14 can deadlock (spinning) while it deletes a participant if a discovery
    callback for another process that is exiting at the same moment is in flight. The
    deletion runs in a helper thread so the caller can exit anyway instead of hanging.
    """
    def work() -> None:
        for node in nodes:
            try:
                node.destroy_node()
            except Exception:
                pass
        rclpy.try_shutdown()
    worker = threading.Thread(target=work, name="rclpy-shutdown", daemon=True)
    worker.start()
    worker.join(timeout_s)
    if worker.is_alive():
        SHUTDOWN_HUNG.append(time.monotonic())
        return False
    return True

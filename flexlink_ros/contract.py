"""The topic contract of the flexlink graph, without ROS: names, types, joints, QoS, limits.

Nodes (:mod:`flexlink_ros.nodes`), bags (:mod:`flexlink_ros.bags.types`) and tests import
these; nothing else spells a topic name, a joint name or a QoS. Topic names are relative to
the graph's namespace (default :data:`NAMESPACE`), so ``--ros-args -r __ns:=/other`` moves a
whole graph; only ``/clock`` is absolute. docs/ros_graph.md explains the choices.
"""
from __future__ import annotations

from dataclasses import dataclass

NAMESPACE = "/flexlink"

JOINT_STATE = "sensor_msgs/msg/JointState"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
MARKER = "visualization_msgs/msg/Marker"
TRIGGER = "std_srvs/srv/Trigger"
SET_BOOL = "std_srvs/srv/SetBool"

HUB = "hub"                          # the motor/hub joint: the one joint every command names
TIP = "tip"                          # tip deflection, m (joint_states)
MODE_1 = "mode_1"                    # first modal coordinate (plant/state)
HUB_FRAME = "hub"                    # frame of the deflected-shape marker (turns with the hub)


@dataclass(frozen=True)
class Qos:
    """A QoS profile in plain words: reliability, durability, keep-last depth."""

    reliability: str   # "reliable" | "best_effort"
    durability: str    # "transient_local" | "volatile"
    depth: int


#: History the loop's writers keep: a lockstep plant with observers lets them acknowledge
#: every WRITER_DEPTH // 4 samples, so none leaves the history before they have it.
WRITER_DEPTH = 100
#: What the graph's writers offer: reliable, transient-local (a late recorder still gets the
#: recent samples).
WRITER_QOS = Qos("reliable", "transient_local", WRITER_DEPTH)
#: What the nodes subscribe their inputs with: reliable + volatile matches a default publisher
#: (``ros2 topic pub``, ``create_publisher(Msg, topic, 10)``) and the transient-local writers.
INPUT_QOS = Qos("reliable", "volatile", WRITER_DEPTH)
#: The optimizer's design: latched (depth 1), so a player started later still gets it.
TRAJECTORY_QOS = Qos("reliable", "transient_local", 1)
TRAJECTORY_INPUT_QOS = Qos("reliable", "volatile", 1)
#: The deflected-shape marker: latest only, volatile (RViz and Foxglove default to it).
MARKER_QOS = Qos("reliable", "volatile", 1)


@dataclass(frozen=True)
class Topic:
    """One topic of the graph: relative name, type, joint names, QoS offered and read."""

    name: str
    msgtype: str
    joints: tuple[str, ...]
    writer: Qos
    reader: Qos
    doc: str = ""

    def full_name(self, namespace: str = NAMESPACE) -> str:
        if self.name.startswith("/"):
            return self.name
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        return f"{ns}/{self.name}"


CLOCK = Topic("/clock", CLOCK_TYPE, (), WRITER_QOS, INPUT_QOS,
              "simulation time, one per sensor sample (lockstep plant only)")
JOINT_STATES = Topic("joint_states", JOINT_STATE, (HUB, TIP), WRITER_QOS, INPUT_QOS,
                     "plant -> servo: position [theta rad, tip m], velocity [theta_dot rad/s, "
                     "tip rate m/s], effort [applied torque N m, 0]")
PLANT_STATE = Topic("plant/state", JOINT_STATE, (HUB, MODE_1), WRITER_QOS, INPUT_QOS,
                    "plant: true [theta, q1], [theta_dot, q1_dot]")
COMMAND = Topic("command", JOINT_STATE, (HUB,), WRITER_QOS, INPUT_QOS,
                "player -> servo: position [theta_c rad], velocity [theta_c_dot rad/s]")
EFFORT_COMMAND = Topic("effort_command", JOINT_STATE, (HUB,), WRITER_QOS, INPUT_QOS,
                       "servo -> plant: effort [tau N m] for the tick of its stamp")
TRAJECTORY = Topic("trajectory", JOINT_TRAJECTORY, (HUB,), TRAJECTORY_QOS,
                   TRAJECTORY_INPUT_QOS, "optimizer -> player: one point per servo tick")
LINK_SHAPE = Topic("plant/link_shape", MARKER, (), MARKER_QOS, MARKER_QOS,
                   "plant: the link's deflected shape, LINE_STRIP in the hub frame, m")
#: In the order a lockstep tick publishes them.
TOPICS = (CLOCK, JOINT_STATES, PLANT_STATE, COMMAND, EFFORT_COMMAND, TRAJECTORY, LINK_SHAPE)

#: A lockstep node's loop subscriptions live on a companion node named ``<node>_loop`` (same
#: namespace and process), spun by its own executor so a tick does not wait for the node's
#: services and timers; graph code counts ``servo_loop`` as ``servo``.
LOOP_NODE_SUFFIX = "_loop"


def owner_node(node_name: str) -> str:
    """The flexlink node a graph endpoint belongs to (``servo_loop`` -> ``servo``)."""
    return node_name.removesuffix(LOOP_NODE_SUFFIX)


# services (relative to the namespace)
LAST_SETPOINT = "servo/last_setpoint"   # Trigger: JSON {"theta_c": rad, "stamp_ns": int}
OPTIMIZE = "optimizer/optimize"         # Trigger
DESIGN_EXPERIMENT = "optimizer/design_experiment"   # Trigger: the experiment_* parameters
PLAYER_START = "player/start"           # Trigger
PLAYER_STOP = "player/stop"             # Trigger
PLAYER_PLAY = "player/play"             # SetBool

#: Sanity bounds on commanded hub angles and rates (trajectory points, ``command``): a value
#: beyond them is a broken input, not a move (they bound the input, they are not physics).
MAX_COMMAND_ANGLE = 100.0   # rad (the nodes' angle parameters have the same range)
MAX_COMMAND_RATE = 100.0    # rad/s


def check_command(theta_c: float, theta_c_dot: float = 0.0) -> str:
    """'' if a commanded (theta_c, theta_c_dot) is within the bounds, else the reason."""
    if not abs(theta_c) <= MAX_COMMAND_ANGLE:
        return f"theta_c {theta_c:.6g} rad is beyond +-{MAX_COMMAND_ANGLE:g} rad"
    if not abs(theta_c_dot) <= MAX_COMMAND_RATE:
        return f"theta_c_dot {theta_c_dot:.6g} rad/s is beyond +-{MAX_COMMAND_RATE:g} rad/s"
    return ""

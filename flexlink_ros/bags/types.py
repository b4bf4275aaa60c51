"""Message types, schemas, type hashes and QoS of the flexlink topics, without ROS.

Message definitions and RIHS01 type hashes come from rosbags' Jazzy typestore; they are the
same hashes rclpy reports for the installed interfaces (checked in test_bags_live.py). The
topic layout mirrors the ROS graph (flexlink_ros.nodes): relative names under a namespace,
default ``/flexlink``.
"""
from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from .. import contract as C
from ..errors import BagError

ROS_DISTRO = "jazzy"
SERIALIZATION = "cdr"

JOINT_STATE = C.JOINT_STATE
CLOCK = C.CLOCK_TYPE
JOINT_TRAJECTORY = C.JOINT_TRAJECTORY
MARKER = C.MARKER

# rmw's RMW_DURATION_INFINITE as rosbag2 writes it into metadata.yaml
INFINITE = {"sec": 9223372036, "nsec": 854775807}


def qos_profile(*, reliability: str = "reliable", durability: str = "volatile",
                history: str = "keep_last", depth: int = 10) -> dict:
    """One offered QoS profile in rosbag2's metadata v9 form (lower-case enum names)."""
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(INFINITE),
        "lifespan": dict(INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def yaml_load(text: str):
    """yaml.safe_load with libyaml's parser when available (10x faster)."""
    return yaml.load(text, Loader=_Loader)


@functools.lru_cache(maxsize=256)
def _qos_cached(text: str) -> tuple:
    try:
        loaded = yaml_load(text) if text else []
    except yaml.YAMLError:
        return ()
    return tuple(loaded) if isinstance(loaded, list) else ()


def parse_qos_yaml(text: str) -> list[dict]:
    """The offered QoS profiles of a channel's metadata string ([] if absent or unreadable)."""
    import copy
    return copy.deepcopy(list(_qos_cached(text or "")))


def yaml_text(obj) -> str:
    """Block-style YAML of plain data (libyaml's emitter when available: 10x faster)."""
    return yaml.dump(obj, Dumper=_Dumper, sort_keys=False, default_flow_style=False)


def qos_yaml(profiles: list[dict]) -> str:
    """The offered_qos_profiles string rosbag2 stores in each MCAP channel's metadata."""
    if not profiles:
        return ""
    return yaml_text(list(profiles)).strip()


@dataclass(frozen=True)
class TopicSpec:
    """A topic of the flexlink graph: relative name, message type, the QoS its publisher offers."""

    name: str          # relative to the namespace, or absolute ('/clock')
    msgtype: str
    qos: dict
    doc: str = ""

    def full_name(self, namespace: str = C.NAMESPACE) -> str:
        if self.name.startswith("/"):
            return self.name
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        return f"{ns}/{self.name}"


# The topics of the graph (flexlink_ros.contract), in the order a lockstep tick publishes
# them, with the QoS their publishers offer in the form the live recorder finds it in the
# graph: Fast DDS does not report history and depth ("unknown", 0), exactly as
# ``ros2 bag record`` writes them.
DISCOVERED = {"history": "unknown", "depth": 0}


def _spec(topic: C.Topic) -> TopicSpec:
    return TopicSpec(topic.name, topic.msgtype,
                     qos_profile(reliability=topic.writer.reliability,
                                 durability=topic.writer.durability, **DISCOVERED), topic.doc)


CLOCK_TOPIC = _spec(C.CLOCK)
JOINT_STATES = _spec(C.JOINT_STATES)
PLANT_STATE = _spec(C.PLANT_STATE)
COMMAND = _spec(C.COMMAND)
EFFORT_COMMAND = _spec(C.EFFORT_COMMAND)
TRAJECTORY = _spec(C.TRAJECTORY)
LINK_SHAPE = _spec(C.LINK_SHAPE)
TOPICS = (CLOCK_TOPIC, JOINT_STATES, PLANT_STATE, COMMAND, EFFORT_COMMAND, TRAJECTORY,
          LINK_SHAPE)


@functools.lru_cache(maxsize=1)
def typestore():
    """rosbags' ROS 2 Jazzy typestore (loaded once; types found in bags are added to it)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _interface_file(msgtype: str) -> Path | None:
    """The installed .msg file of a type (share/<pkg>/msg/<Name>.msg under AMENT_PREFIX_PATH)."""
    pkg, _, name = msgtype.split("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        path = Path(prefix) / "share" / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            return path
    return None


def ensure_type(msgtype: str, definition: str | None = None) -> None:
    """Make ``msgtype`` known to the typestore: from a bag's ros2msg schema, else the ament index.

    Raises
    ------
    BagError
        If the type is unknown and no definition can be found.
    """
    ts = typestore()
    if msgtype in ts.types:
        return
    from rosbags.typesys import get_types_from_msg
    parts = msgtype.split("/")
    if len(parts) != 3:
        raise BagError(f"message type {msgtype!r} is not of the form pkg/msg/Name")
    if definition is None:
        path = _interface_file(msgtype)
        if path is None:
            raise BagError(f"message type {msgtype} is not in the Jazzy typestore and no .msg "
                           f"file was found under AMENT_PREFIX_PATH")
        definition = path.read_text()
    try:
        types = get_types_from_msg(definition, msgtype)
        ts.register(types)
    except Exception as exc:  # rosbags raises several parser errors
        raise BagError(f"cannot parse the definition of {msgtype}: {exc}") from None


@functools.lru_cache(maxsize=None)
def message_definition(msgtype: str) -> str:
    """The concatenated ros2msg definition rosbag2 stores as the MCAP schema."""
    ensure_type(msgtype)
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text


@functools.lru_cache(maxsize=None)
def type_hash(msgtype: str) -> str:
    """RIHS01 type description hash of ``msgtype`` (as rclpy reports it)."""
    ensure_type(msgtype)
    return typestore().hash_rihs01(msgtype)


def serialize(msg, msgtype: str) -> bytes:
    """CDR bytes of a typestore message object, identical to what rclpy puts on the wire."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


def deserialize(data: bytes, msgtype: str):
    """A typestore message object from CDR bytes."""
    return typestore().deserialize_cdr(data, msgtype)

"""Writing rosbag2 bags: one unsplit MCAP file plus metadata.yaml, crash-safe by construction.

Layout (what ``ros2 bag record -s mcap`` of Jazzy writes, so rosbags, mcap_ros2, ros2 bag,
PlotJuggler and Foxglove read it):

- ``BAG/BAG_0.mcap``: profile ``ros2``; ros2msg schemas (concatenated definitions); one
  channel per topic, encoding ``cdr``, channel metadata ``offered_qos_profiles`` (YAML) and
  ``topic_type_hash`` (RIHS01); zstd-compressed chunks with CRCs, a data-section CRC; the
  ``rosbag2`` metadata record (``serialized_metadata``, ``ROS_DISTRO``) written on close.
  (Written by :class:`flexlink_ros.bags.mcapwriter.McapWriter`, read back in the tests by the
  mcap library, mcap_ros2 and rosbags.)
- ``BAG/metadata.yaml``: rosbag2 version 9 metadata, written on close (atomically).
- Run metadata so a bag explains itself, written right after the header (it survives a
  crash): a ``flexlink_run`` metadata record (git revision, command, parameter file name, ...)
  and the parameter file's contents as the attachment ``params.yaml``.

Crash safety: messages are gathered in a chunk that is written and flushed at least every
``flush_period`` seconds of wall time (and whenever it reaches ``chunk_size``). A writer
killed with SIGKILL therefore leaves a file whose complete chunks hold everything except at
most the last ``flush_period`` seconds; :func:`flexlink_ros.bags.repair_bag` rebuilds the
summary and metadata.yaml from them.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..contract import NAMESPACE
from .. import __version__
from ..errors import BagError
from . import types as T
from .mcapwriter import McapWriter

RUN_METADATA = "flexlink_run"     # name of the MCAP metadata record with the run description
PARAMS_ATTACHMENT = "params.yaml"


# --------------------------------------------------------------------------------------------
# paths and run metadata
# --------------------------------------------------------------------------------------------
def resolve_bag_path(pattern: str | os.PathLike) -> Path:
    """The bag directory to create: ``pattern`` itself, or with ``{stamp}`` filled in.

    ``{stamp}`` becomes the local time as YYYYmmdd_HHMMSS (plus ``_2``, ``_3``, ... if that name
    is taken), so repeated runs never collide.

    Raises
    ------
    BagError
        If the path (without ``{stamp}``) exists already: bags are never overwritten.
    """
    text = os.fspath(pattern)
    if "{stamp}" in text:
        stamp = time.strftime("%Y%m%d_%H%M%S")
        candidate = Path(text.replace("{stamp}", stamp))
        k = 2
        while candidate.exists() or candidate.is_symlink():
            candidate = Path(text.replace("{stamp}", f"{stamp}_{k}"))
            k += 1
        return candidate
    path = Path(text)
    if path.exists() or path.is_symlink():
        raise BagError(f"{path}: exists already; refusing to overwrite a bag (choose another "
                       f"output, or put '{{stamp}}' in the name to get a new one each run)")
    return path


def git_revision() -> str:
    """Git revision of the flexlink_ros source tree (``+dirty`` if modified), else "unknown"."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=False)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=5, check=False)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def run_metadata(*, command: str | None = None, params_file: str | None = None,
                 description: str | None = None, extra: dict | None = None) -> dict[str, str]:
    """The ``flexlink_run`` record: what made this bag (all values are strings)."""
    meta = {
        "flexlink_version": __version__,
        "git_revision": git_revision(),
        "command": command if command is not None else " ".join(sys.argv),
        "params_file": str(params_file) if params_file else "unknown",
        "description": description or "",
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "ros_distro": T.ROS_DISTRO,
    }
    for key, value in (extra or {}).items():
        meta[str(key)] = str(value)
    return meta


# --------------------------------------------------------------------------------------------
# metadata.yaml
# --------------------------------------------------------------------------------------------
def bag_metadata(file_name: str, topics: list[dict], counts: dict[str, int], start_ns: int,
                 end_ns: int, custom_data: dict[str, str] | None = None) -> dict:
    """The ``rosbag2_bagfile_information`` mapping (rosbag2 metadata version 9).

    ``topics``: dicts with name, type, offered_qos_profiles (list), type_description_hash.
    """
    total = int(sum(counts.values()))
    if total == 0:
        start_ns, end_ns = 0, 0
    duration = max(0, int(end_ns) - int(start_ns))
    return {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t["name"], "type": t["type"],
                                "serialization_format": T.SERIALIZATION,
                                "offered_qos_profiles": list(t["offered_qos_profiles"]),
                                "type_description_hash": t["type_description_hash"]},
             "message_count": int(counts.get(t["name"], 0))}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
                   "duration": {"nanoseconds": duration}, "message_count": total}],
        "custom_data": dict(custom_data or {}),
        "ros_distro": T.ROS_DISTRO,
    }


def dump_metadata(info: dict) -> str:
    return T.yaml_text({"rosbag2_bagfile_information": info})


def write_metadata_yaml(bag_dir: Path, info: dict) -> Path:
    """Write BAG/metadata.yaml atomically (temporary file + rename)."""
    path = Path(bag_dir) / "metadata.yaml"
    tmp = path.with_name("metadata.yaml.tmp")
    tmp.write_text(dump_metadata(info))
    os.replace(tmp, path)
    return path


def custom_data_from_run(run: dict[str, str]) -> dict[str, str]:
    keys = ("git_revision", "command", "params_file", "description", "flexlink_version")
    return {f"flexlink.{k}": run[k] for k in keys if run.get(k)}


# --------------------------------------------------------------------------------------------
# the writer
# --------------------------------------------------------------------------------------------
class BagWriter:
    """Write a rosbag2 (version 9) MCAP bag; see the module docstring for the layout.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; ``{stamp}`` in it picks a fresh name. Never overwritten.
    params_yaml : str, optional
        Contents of the parameter file of the run (stored as the ``params.yaml`` attachment).
    params_file : str, optional
        Where that file came from (recorded in the run metadata).
    command, description : str, optional
        How the bag was produced (default: this process's command line).
    flush_period : float or None
        Wall-clock seconds after which the open chunk is written and flushed (crash safety);
        None flushes only when a chunk is full.
    chunk_size : int
        Bytes of uncompressed messages per chunk before it is written.
    compression : {'zstd', 'lz4', 'none'}
    fsync : bool
        Also fsync at each flush (survives power loss, not only a killed process).

    Examples
    --------
    >>> with BagWriter("run1") as bag:                                    # doctest: +SKIP
    ...     ch = bag.add_topic("/flexlink/joint_states", "sensor_msgs/msg/JointState")
    ...     bag.write(ch, log_time_ns, cdr_bytes)
    """

    def __init__(self, path: str | os.PathLike, *, params_yaml: str | None = None,
                 params_file: str | None = None, command: str | None = None,
                 description: str | None = None, flush_period: float | None = 1.0,
                 chunk_size: int = 1 << 20, compression: str = "zstd", fsync: bool = False,
                 run_extra: dict | None = None):
        self.path = resolve_bag_path(path)
        self.file_name = f"{self.path.name}_0.mcap"
        self.mcap_path = self.path / self.file_name
        self.params_yaml = params_yaml
        self.run = run_metadata(command=command, params_file=params_file,
                                description=description, extra=run_extra)
        if flush_period is not None and not (flush_period > 0 and math.isfinite(flush_period)):
            raise BagError(f"flush_period must be > 0 s (got {flush_period!r})")
        self.flush_period = flush_period
        self.chunk_size = int(chunk_size)
        if compression not in ("zstd", "lz4", "none"):
            raise BagError(f"unknown compression {compression!r}: use zstd, lz4 or none")
        self.compression = compression
        self.fsync = fsync
        self._writer: McapWriter | None = None
        self._file = None
        self._schemas: dict[str, int] = {}
        self._topics: list[dict] = []
        self._channel_topic: dict[int, str] = {}
        self._by_topic: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self.closed = False

    # -- lifecycle ----------------------------------------------------------------------------
    def open(self) -> "BagWriter":
        """Create the bag directory and the MCAP file; write header and run metadata."""
        if self._writer is not None:
            return self
        try:
            self.path.mkdir(parents=True, exist_ok=False)
        except FileExistsError:
            raise BagError(f"{self.path}: exists already; refusing to overwrite a bag") from None
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create the bag directory: {exc.strerror}") \
                from None
        self._file = open(self.mcap_path, "xb")
        self._writer = McapWriter(self._file, chunk_size=self.chunk_size,
                                  compression="" if self.compression == "none"
                                  else self.compression)
        self._writer.start(profile="ros2", library=f"flexlink_ros {__version__}")
        now = time.time_ns()
        self._writer.add_metadata(RUN_METADATA, dict(self.run))
        if self.params_yaml is not None:
            self._writer.add_attachment(PARAMS_ATTACHMENT, "application/yaml",
                                        self.params_yaml.encode(), log_time=now,
                                        create_time=now)
        self.flush()
        return self

    def __enter__(self) -> "BagWriter":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    # -- topics and messages -----------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, offered_qos: list[dict] | None = None,
                  type_hash: str | None = None) -> int:
        """Register a topic; returns its channel id (the same id if it is registered again).

        ``offered_qos`` is the list of QoS profiles the topic's publishers offer, in
        :func:`flexlink_ros.bags.types.qos_profile` form.
        """
        self._require_open()
        if topic in self._by_topic:
            cid = self._by_topic[topic]
            known = self._topics[cid - 1]["type"]
            if known != msgtype:
                raise BagError(f"{self.path}: topic {topic} is already recorded as {known}, "
                               f"not {msgtype}")
            return cid
        definition = T.message_definition(msgtype).encode()
        if msgtype not in self._schemas:
            sid = len(self._schemas) + 1
            self._writer.register_schema(sid, msgtype, "ros2msg", definition)
            self._schemas[msgtype] = sid
        digest = type_hash or T.type_hash(msgtype)
        qos = list(offered_qos or [])
        cid = len(self._topics) + 1
        self._writer.register_channel(cid, self._schemas[msgtype], topic, T.SERIALIZATION,
                                      {"offered_qos_profiles": T.qos_yaml(qos),
                                       "topic_type_hash": digest})
        self._topics.append({"name": topic, "type": msgtype, "offered_qos_profiles": qos,
                             "type_description_hash": digest})
        self._by_topic[topic] = cid
        self._channel_topic[cid] = topic
        return cid

    def write(self, channel_id: int, log_time: int, data: bytes,
              publish_time: int | None = None, sequence: int = 0) -> None:
        """Append one serialized (CDR) message; ``log_time`` in ns on the recording clock.

        This is the recorder's hot path (~2 us): counts and times are kept by the MCAP writer.
        """
        writer = self._writer
        if writer is None or self.closed:
            self._require_open()
        if channel_id not in self._channel_topic:
            raise BagError(f"{self.path}: unknown channel id {channel_id}")
        writer.add_message(channel_id, log_time, data,
                           log_time if publish_time is None else publish_time,
                           sequence & 0xFFFFFFFF)
        if self.flush_period is not None and \
                time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def write_message(self, channel_id: int, log_time: int, msg, msgtype: str,
                      publish_time: int | None = None) -> None:
        """Serialize a typestore message object (rosbags serialize_cdr) and append it."""
        self.write(channel_id, int(log_time), T.serialize(msg, msgtype),
                   None if publish_time is None else int(publish_time))

    def maybe_flush(self) -> bool:
        """Flush if more than ``flush_period`` wall seconds passed since the last flush."""
        if self.flush_period is None or self._writer is None or self.closed:
            return False
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Write the open chunk (if it has messages) and flush the file to the OS."""
        if self._writer is None or self.closed:
            return
        self._writer.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        if self._writer is None:
            return {}
        per_channel = self._writer.counts()
        return {topic: per_channel.get(cid, 0) for cid, topic in self._channel_topic.items()}

    @property
    def start_ns(self) -> int | None:
        return self._writer.time_range()[0] if self._writer is not None else None

    @property
    def end_ns(self) -> int | None:
        return self._writer.time_range()[1] if self._writer is not None else None

    def info(self) -> dict:
        """The rosbag2 metadata of what has been written so far."""
        custom = custom_data_from_run(self.run)
        lo, hi = self._writer.time_range() if self._writer is not None else (None, None)
        return bag_metadata(self.file_name, self._topics, self.counts, lo or 0, hi or 0, custom)

    def close(self) -> Path:
        """Finish the MCAP file (summary, indexes, footer) and write metadata.yaml."""
        if self.closed:
            return self.path
        if self._writer is None:
            self.open()
        info = self.info()
        inner = T.yaml_text(info)
        self._writer.add_metadata("rosbag2", {"serialized_metadata": inner,
                                              "ROS_DISTRO": T.ROS_DISTRO})
        self._writer.finish()
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._file.close()
        write_metadata_yaml(self.path, info)
        self.closed = True
        return self.path

    @property
    def message_count(self) -> int:
        return int(sum(self.counts.values()))

    @property
    def topics(self) -> list[dict]:
        return [dict(t) for t in self._topics]

    def _require_open(self) -> None:
        if self._writer is None:
            raise BagError(f"{self.path}: the bag is not open (call open() or use `with`)")
        if self.closed:
            raise BagError(f"{self.path}: the bag is closed")


# --------------------------------------------------------------------------------------------
# bags from offline simulations
# --------------------------------------------------------------------------------------------
def _stamp(ts, t: float):
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return ts.types["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=nsec)


def make_joint_state(t: float, names, position=(), velocity=(), effort=()):
    """A sensor_msgs/JointState (typestore object) stamped ``t`` seconds."""
    return _joint_state(T.typestore(), t, names, position, velocity, effort)


def _joint_state(ts, t: float, names, position=(), velocity=(), effort=()):
    js = ts.types[T.JOINT_STATE]
    header = ts.types["std_msgs/msg/Header"](stamp=_stamp(ts, t), frame_id="")
    return js(header=header, name=list(names), position=np.asarray(position, dtype=float),
              velocity=np.asarray(velocity, dtype=float), effort=np.asarray(effort, dtype=float))


def command_rate(theta_c: np.ndarray, dt: float) -> np.ndarray:
    """theta_c_dot published with each command sample, as the player node computes it for
    samples without rates: ``numpy.gradient`` (central differences, one-sided at the ends)."""
    theta_c = np.asarray(theta_c, dtype=float)
    return np.gradient(theta_c, dt) if theta_c.size > 1 else np.zeros(theta_c.size)


def joint_trajectory(theta_c: np.ndarray, dt: float, t: float = 0.0):
    """A trajectory_msgs/JointTrajectory of the command samples (joint 'hub')."""
    ts = T.typestore()
    point = ts.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    dur = ts.types["builtin_interfaces/msg/Duration"]
    rate = command_rate(theta_c, dt)
    pts = []
    for k, (p, v) in enumerate(zip(theta_c, rate)):
        tk = k * dt
        sec = math.floor(tk)
        pts.append(point(positions=np.array([p]), velocities=np.array([v]),
                         accelerations=np.array([], dtype=float),
                         effort=np.array([], dtype=float),
                         time_from_start=dur(sec=int(sec), nanosec=int(round((tk - sec) * 1e9)))))
    header = ts.types["std_msgs/msg/Header"](stamp=_stamp(ts, t), frame_id="")
    return ts.types[T.JOINT_TRAJECTORY](header=header, joint_names=["hub"], points=pts)


def write_bag_from_sim(res, path: str | os.PathLike, params=None, *,
                       namespace: str = NAMESPACE, command: str | None = None,
                       description: str | None = None, plant_state: bool = True,
                       trajectory: bool = False, t0: float = 0.0,
                       params_file: str | None = None, chunk_size: int = 1 << 20,
                       compression: str = "zstd") -> Path:
    """Write the bag the live recorder would record of this run, at the servo rate.

    Per servo tick t_k (ns on the simulation clock, ``t0 + k / rate``), in the order a lockstep
    tick of the graph publishes them (flexlink_ros.nodes): /clock; ``joint_states``
    (['hub','tip']: measured theta, tip; measured theta_dot, tip rate; effort [torque applied
    over the period ending at t_k, i.e. tau_k-1 (0 at k = 0), 0]); ``plant/state``
    (['hub','mode_1']: true theta, q1; theta_dot, q1_dot), when ``plant_state``; ``command``
    (['hub']: theta_c, theta_c_dot as the player computes it); ``effort_command`` (['hub']:
    tau_k). With ``trajectory`` the command is also published once, first, as a latched
    JointTrajectory. (With an ``input_delay`` effect the plant applies tau late; this writer
    still reports tau_k-1 as the applied torque.)

    Parameters
    ----------
    res : flexlink_ros.simulation.SimResult
    path : str or Path
        Bag directory (must not exist; ``{stamp}`` allowed).
    params : flexlink_ros.params.Params, optional
        Parameters of the run: stored as the ``params.yaml`` attachment.
    namespace : str
        Namespace of the graph topics.
    chunk_size, compression
        As for :class:`BagWriter`.

    Returns
    -------
    Path
        The bag directory.
    """
    from ..params import dump_params
    ts = T.typestore()
    n = len(res.t)
    if n == 0:
        raise BagError(f"{path}: the simulation result has no samples")
    dt = float(res.t[1] - res.t[0]) if n > 1 else (params.servo.period if params else 0.02)
    params_yaml = dump_params(params) if params is not None else None
    src = params_file or (params.source if params is not None else None)
    js, cmd, eff, st = (T.JOINT_STATES.full_name(namespace), T.COMMAND.full_name(namespace),
                        T.EFFORT_COMMAND.full_name(namespace), T.PLANT_STATE.full_name(namespace))
    with BagWriter(path, params_yaml=params_yaml, params_file=src, command=command,
                   description=description, flush_period=None, chunk_size=chunk_size,
                   compression=compression,
                   run_extra={"source": "offline simulation (write_bag_from_sim)",
                              "model": getattr(res, "model", "")}) as bag:
        c_clock = bag.add_topic(T.CLOCK_TOPIC.name, T.CLOCK, [T.CLOCK_TOPIC.qos])
        c_js = bag.add_topic(js, T.JOINT_STATE, [T.JOINT_STATES.qos])
        c_st = bag.add_topic(st, T.JOINT_STATE, [T.PLANT_STATE.qos]) if plant_state else None
        c_cmd = bag.add_topic(cmd, T.JOINT_STATE, [T.COMMAND.qos])
        c_eff = bag.add_topic(eff, T.JOINT_STATE, [T.EFFORT_COMMAND.qos])
        if trajectory:
            c_tr = bag.add_topic(T.TRAJECTORY.full_name(namespace), T.JOINT_TRAJECTORY,
                                 [T.TRAJECTORY.qos])
            bag.write_message(c_tr, int(round(t0 * 1e9)), joint_trajectory(res.theta_c, dt, t0),
                              T.JOINT_TRAJECTORY)
        clock_cls = ts.types[T.CLOCK]
        theta_c_dot = command_rate(np.asarray(res.theta_c, dtype=float), dt)
        tau_before = np.concatenate([[0.0], res.tau[:-1]])
        for k in range(n):
            tk = t0 + float(res.t[k])
            ns = int(round(tk * 1e9))
            bag.write_message(c_clock, ns, clock_cls(clock=_stamp(ts, tk)), T.CLOCK)
            bag.write_message(c_js, ns, _joint_state(
                ts, tk, ("hub", "tip"), (res.theta_meas[k], res.tip_meas[k]),
                (res.theta_dot_meas[k], res.tip_rate[k]), (tau_before[k], 0.0)), T.JOINT_STATE)
            if c_st is not None:
                bag.write_message(c_st, ns, _joint_state(
                    ts, tk, ("hub", "mode_1"), (res.theta[k], res.q[k]),
                    (res.theta_dot[k], res.q_dot[k])), T.JOINT_STATE)
            bag.write_message(c_cmd, ns, _joint_state(
                ts, tk, ("hub",), (res.theta_c[k],), (theta_c_dot[k],)), T.JOINT_STATE)
            bag.write_message(c_eff, ns, _joint_state(ts, tk, ("hub",), effort=(res.tau[k],)),
                              T.JOINT_STATE)
    return bag.path

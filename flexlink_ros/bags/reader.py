"""Reading bags: raw topics as arrays, and a :class:`~flexlink_ros.recording.Recording` on the
servo tick grid for identification and diagnosis.

Every problem is a :class:`BagError` that names the file and says what is wrong: no bag, an
empty directory, an empty / truncated / corrupted .mcap (with the byte offset), a missing
topic, a topic of the wrong type, a missing joint, time going backwards.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..contract import NAMESPACE
from ..errors import BagError
from ..recording import Recording
from . import types as T
from .mcapio import ScanResult, scan_mcap
from .writer import PARAMS_ATTACHMENT, RUN_METADATA

_TIME_TYPES = ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")


# --------------------------------------------------------------------------------------------
# locating and opening
# --------------------------------------------------------------------------------------------
@dataclass
class Bag:
    """An opened bag: where it is, its metadata.yaml (if any) and everything in its .mcap."""

    path: Path                   # the bag directory
    mcap: Path                   # its .mcap file
    metadata: dict | None        # rosbag2_bagfile_information, None if metadata.yaml is absent
    scan: ScanResult

    @property
    def run(self) -> dict:
        """The ``flexlink_run`` metadata record (empty for bags from other tools)."""
        return dict(self.scan.metadata_dict(RUN_METADATA) or {})

    @property
    def params_yaml(self) -> str | None:
        att = self.scan.attachment(PARAMS_ATTACHMENT)
        if att is None:
            return None
        try:
            return att.data.decode()
        except UnicodeDecodeError:
            raise BagError(f"{self.mcap}: the {PARAMS_ATTACHMENT} attachment is not UTF-8 "
                           "text") from None

    def topics(self) -> list[dict]:
        """name, type, count, offered QoS and type hash of every channel, in channel order."""
        counts: dict[int, int] = {}
        for m in self.scan.messages:
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
        out = []
        for cid, ch in sorted(self.scan.channels.items()):
            schema = self.scan.schemas.get(ch.schema_id)
            qos = T.parse_qos_yaml(ch.metadata.get("offered_qos_profiles", ""))
            out.append({"id": cid, "name": ch.topic, "type": schema.name if schema else "",
                        "count": counts.get(cid, 0), "offered_qos_profiles": qos or [],
                        "type_description_hash": ch.metadata.get("topic_type_hash", ""),
                        "serialization_format": ch.message_encoding})
        return out


def _load_metadata(path: Path) -> dict:
    try:
        raw = T.yaml_load(path.read_text())
    except yaml.YAMLError as exc:
        raise BagError(f"{path}: not valid YAML: {exc}") from None
    except OSError as exc:
        raise BagError(f"{path}: cannot read: {exc.strerror}") from None
    info = raw.get("rosbag2_bagfile_information") if isinstance(raw, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{path}: not rosbag2 metadata (no rosbag2_bagfile_information)")
    return info


def locate_bag(path: str | Path) -> tuple[Path, Path, dict | None]:
    """(bag directory, .mcap file, metadata.yaml contents or None) of a bag dir or .mcap file."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag (neither a directory nor an .mcap file)")
    if path.is_file():
        if path.name == "metadata.yaml":
            path = path.parent
        else:
            meta_path = path.parent / "metadata.yaml"
            meta = _load_metadata(meta_path) if meta_path.is_file() else None
            if meta is not None and path.name not in [Path(p).name for p in
                                                      meta.get("relative_file_paths") or []]:
                meta = None  # metadata.yaml of another bag
            return path.parent, path, meta
    meta_path = path / "metadata.yaml"
    if meta_path.is_file():
        meta = _load_metadata(meta_path)
        storage = meta.get("storage_identifier")
        if storage != "mcap":
            raise BagError(f"{meta_path}: storage {storage!r} is not supported; flexlink reads "
                           "mcap bags (ros2 bag convert can convert sqlite3 bags)")
        files = meta.get("relative_file_paths") or []
        if len(files) != 1:
            raise BagError(f"{meta_path}: the bag is split into {len(files)} files; flexlink "
                           "reads unsplit bags (one .mcap)")
        mcap = path / Path(files[0]).name
        if not mcap.is_file():
            raise BagError(f"{meta_path}: lists {files[0]}, which is missing from {path}")
        return path, mcap, meta
    mcaps = sorted(p for p in path.glob("*.mcap") if p.is_file())
    if not mcaps:
        raise BagError(f"{path}: not a bag: no metadata.yaml and no .mcap file in it")
    if len(mcaps) > 1:
        raise BagError(f"{path}: no metadata.yaml and {len(mcaps)} .mcap files; name one of "
                       "them, or run `flexlink bag repair` on the right bag")
    return path, mcaps[0], None


def open_bag(path: str | Path, *, strict: bool = True) -> Bag:
    """Open a bag directory (or a single .mcap file) and scan its file, checking every record.

    With ``strict`` (default) a damaged file, or a metadata.yaml that disagrees with the file,
    raises :class:`BagError`; otherwise the readable part is returned and
    ``bag.scan.problem`` describes the damage.
    """
    bag_dir, mcap, meta = locate_bag(path)
    scan = scan_mcap(mcap, strict=strict)
    if strict and scan.profile != "ros2":
        raise BagError(f"{mcap}: MCAP profile is {scan.profile!r}, not 'ros2' (not a rosbag2 "
                       "bag)")
    bag = Bag(bag_dir, mcap, meta, scan)
    if strict and meta is not None:
        claimed = meta.get("message_count")
        if isinstance(claimed, int) and claimed != len(scan.messages):
            raise BagError(f"{bag_dir / 'metadata.yaml'}: says {claimed} messages, {mcap.name} "
                           f"holds {len(scan.messages)}; `flexlink bag repair {bag_dir}` "
                           "rewrites it")
    return bag


# --------------------------------------------------------------------------------------------
# topics as arrays
# --------------------------------------------------------------------------------------------
@dataclass
class TopicData:
    """All messages of one topic, as columns.

    ``fields`` maps flattened field names to columns: numbers -> 1-D arrays, numeric sequences
    -> 2-D arrays (n, max length; NaN-padded), builtin Time/Duration -> seconds (float),
    strings and string sequences -> lists, sequences of messages -> lists of lists of dicts.
    E.g. JointState gives 'header.stamp', 'header.frame_id', 'name', 'position', 'velocity',
    'effort'; Clock gives 'clock'.
    """

    topic: str
    msgtype: str
    log_time: np.ndarray          # int64 ns on the recording clock, file order
    publish_time: np.ndarray      # int64 ns
    sequence: np.ndarray          # uint32 publisher sequence numbers (0 if unknown)
    fields: dict = field(default_factory=dict)
    offered_qos_profiles: list = field(default_factory=list)
    type_description_hash: str = ""

    def __len__(self) -> int:
        return len(self.log_time)

    @property
    def count(self) -> int:
        return len(self.log_time)

    def stamps(self) -> np.ndarray:
        """Seconds: header.stamp (or Clock.clock) when set, else the log time."""
        for key in ("header.stamp", "clock"):
            s = self.fields.get(key)
            if s is not None and len(s) and np.any(np.asarray(s) != 0):
                return np.asarray(s, dtype=float)
        return self.log_time.astype(float) * 1e-9

    def __getitem__(self, key: str):
        return self.fields[key]


class _Flattener:
    """Turns typestore message objects into flat dicts; field lists cached per type."""

    def __init__(self):
        self._fields: dict[type, tuple[str, ...]] = {}

    def names(self, cls) -> tuple[str, ...]:
        names = self._fields.get(cls)
        if names is None:
            names = tuple(f.name for f in dataclasses.fields(cls) if not f.name.startswith("__"))
            self._fields[cls] = names
        return names

    def flat(self, msg, prefix: str = "", out: dict | None = None) -> dict:
        out = {} if out is None else out
        for name in self.names(type(msg)):
            value = getattr(msg, name)
            key = prefix + name
            mtype = getattr(value, "__msgtype__", None)
            if mtype in _TIME_TYPES:
                out[key] = value.sec + value.nanosec * 1e-9
            elif mtype is not None:
                self.flat(value, key + ".", out)
            elif isinstance(value, np.ndarray):
                out[key] = value
            elif isinstance(value, list):
                if value and getattr(value[0], "__msgtype__", None) is not None:
                    out[key] = [self.flat(v) for v in value]
                else:
                    out[key] = tuple(value)
            else:
                out[key] = value
        return out


def _columns(rows: list[dict]) -> dict:
    cols: dict = {}
    if not rows:
        return cols
    for key in rows[0]:
        values = [r.get(key) for r in rows]
        first = values[0]
        if isinstance(first, np.ndarray) and first.dtype.kind in "fiub":
            width = max(len(v) for v in values)
            arr = np.full((len(values), width), np.nan)
            for i, v in enumerate(values):
                arr[i, :len(v)] = v
            cols[key] = arr
        elif isinstance(first, (bool, int, float, np.number)) and not isinstance(first, str):
            cols[key] = np.asarray(values)
        else:
            cols[key] = values
    return cols


def _check_time(file: Path, topic: str, what: str, t: np.ndarray, max_reorder: float) -> int:
    """Count small reorderings; raise on a jump back larger than ``max_reorder`` seconds."""
    if len(t) < 2:
        return 0
    running = np.maximum.accumulate(t)
    back = running[:-1] - t[1:]
    worst = int(np.argmax(back))
    if back[worst] > max_reorder:
        i = worst + 1
        raise BagError(f"{file}: time goes backwards on {topic}: message {i} has {what} "
                       f"{t[i]:.6f} s after {running[worst]:.6f} s (a jump back of "
                       f"{back[worst]:.3f} s: the clock was reset or two runs were recorded "
                       "into one bag)")
    return int(np.count_nonzero(back > 0))


def read_topics(bag: str | Path | Bag, topics: list[str] | None = None, *,
                max_reorder: float = 0.5) -> dict[str, TopicData]:
    """Every message of the bag (or of ``topics``) decoded into per-topic column arrays.

    Parameters
    ----------
    bag : str, Path or Bag
        Bag directory, .mcap file, or an opened :class:`Bag`.
    topics : list of str, optional
        Only these topics (each must exist).
    max_reorder : float
        Seconds a message may arrive behind a later one (reordering is tolerated); a larger
        jump back of the log time, header stamp or /clock is "time going backwards".

    Returns
    -------
    dict
        topic -> :class:`TopicData`, in channel order.
    """
    if not isinstance(bag, Bag):
        bag = open_bag(bag)
    by_topic = {c.topic: c for c in bag.scan.channels.values()}
    if topics is not None:
        missing = [t for t in topics if t not in by_topic]
        if missing:
            raise BagError(f"{bag.mcap}: topic(s) {', '.join(missing)} not in the bag; it has: "
                           f"{', '.join(sorted(by_topic)) or 'no topics'}")
    wanted = {c.id for c in bag.scan.channels.values() if topics is None or c.topic in topics}
    per_channel: dict[int, list] = {cid: [] for cid in wanted}
    for m in bag.scan.messages:
        if m.channel_id in per_channel:
            per_channel[m.channel_id].append(m)
    flattener = _Flattener()
    out: dict[str, TopicData] = {}
    for cid in sorted(per_channel):
        ch = bag.scan.channels[cid]
        schema = bag.scan.schemas.get(ch.schema_id)
        if schema is None:
            raise BagError(f"{bag.mcap}: topic {ch.topic} has no schema")
        if ch.message_encoding != T.SERIALIZATION:
            raise BagError(f"{bag.mcap}: topic {ch.topic} is encoded as "
                           f"{ch.message_encoding!r}, not cdr")
        try:
            T.ensure_type(schema.name, schema.data.decode())
        except UnicodeDecodeError:
            raise BagError(f"{bag.mcap}: the schema of {schema.name} is not text") from None
        msgs = per_channel[cid]
        rows = []
        for i, m in enumerate(msgs):
            try:
                rows.append(flattener.flat(T.deserialize(m.data, schema.name)))
            except Exception as exc:  # rosbags raises assorted errors on bad CDR
                raise BagError(f"{bag.mcap}: message {i} on {ch.topic} does not decode as "
                               f"{schema.name}: {exc}") from None
        qos = T.parse_qos_yaml(ch.metadata.get("offered_qos_profiles", ""))
        data = TopicData(
            topic=ch.topic, msgtype=schema.name,
            log_time=np.array([m.log_time for m in msgs], dtype=np.int64),
            publish_time=np.array([m.publish_time for m in msgs], dtype=np.int64),
            sequence=np.array([m.sequence for m in msgs], dtype=np.uint32),
            fields=_columns(rows), offered_qos_profiles=qos or [],
            type_description_hash=ch.metadata.get("topic_type_hash", ""))
        _check_time(bag.mcap, ch.topic, "log time", data.log_time * 1e-9, max_reorder)
        for key in ("header.stamp", "clock"):
            if key in data.fields and isinstance(data.fields[key], np.ndarray):
                _check_time(bag.mcap, ch.topic, key, data.fields[key].astype(float), max_reorder)
        out[ch.topic] = data
    return out


# --------------------------------------------------------------------------------------------
# a Recording on the servo tick grid
# --------------------------------------------------------------------------------------------
def _require(topics: dict, name: str, file: Path, msgtype: str = T.JOINT_STATE) -> TopicData:
    data = topics.get(name)
    if data is None:
        raise BagError(f"{file}: topic {name} is missing; the bag has: "
                       f"{', '.join(sorted(topics)) or 'no topics'}")
    if data.msgtype != msgtype:
        raise BagError(f"{file}: topic {name} has type {data.msgtype}, expected {msgtype}")
    if data.count == 0:
        raise BagError(f"{file}: topic {name} has no messages")
    return data


def _joint_column(data: TopicData, column: str, joint: str, file: Path,
                  required: bool = True) -> np.ndarray | None:
    """Per message, the value of ``joint`` in ``column`` (matched by name, not by position)."""
    names = data.fields.get("name") or [()] * data.count
    values = data.fields.get(column)
    out = np.full(data.count, np.nan)
    found = False
    index_of: dict[tuple, int] = {}
    for i, nm in enumerate(names):
        idx = index_of.get(nm)
        if idx is None:
            idx = nm.index(joint) if joint in nm else -1
            index_of[nm] = idx
        if idx >= 0 and values is not None and idx < values.shape[1]:
            out[i] = values[i, idx]
            found = True
    if not found:
        if not required:
            return None
        seen = sorted({n for nm in index_of for n in nm})
        raise BagError(f"{file}: joint '{joint}' has no {column} in {data.topic} (joint names: "
                       f"{', '.join(seen) or 'none'})")
    return out


@dataclass
class _Aligned:
    values: np.ndarray
    filled: int
    duplicates: int
    nonfinite: int


def _align(t_grid: np.ndarray, stamps: np.ndarray, values: np.ndarray, tol: float,
           file: Path, topic: str) -> _Aligned:
    """Values at the grid ticks: the sample stamped at the tick, else interpolated (held at
    the ends). Samples are sorted by stamp, so reordering does not matter."""
    ok = np.isfinite(stamps)
    nonfinite = int(np.count_nonzero(~np.isfinite(values[ok])))
    s, v = stamps[ok], values[ok]
    keep = np.isfinite(v)
    s, v = s[keep], v[keep]
    order = np.argsort(s, kind="stable")
    s, v = s[order], v[order]
    duplicates = 0
    if len(s) > 1:
        same = np.diff(s) == 0
        if np.any(same):
            # the same stamp twice: harmless if the value agrees, else two runs in one bag
            clash = same & (np.diff(v) != 0)
            if np.any(clash):
                i = int(np.argmax(clash))
                raise BagError(f"{file}: time goes backwards on {topic}: two different "
                               f"messages are stamped {s[i]:.6f} s (the clock was reset or two "
                               "publishers share the topic)")
            duplicates = int(np.count_nonzero(same))
            first = np.concatenate([[True], ~same])
            s, v = s[first], v[first]
    if len(s) == 0:
        return _Aligned(np.full(len(t_grid), np.nan), len(t_grid), duplicates, nonfinite)
    idx = np.clip(np.searchsorted(s, t_grid), 1, max(len(s) - 1, 1))
    left = np.clip(idx - 1, 0, len(s) - 1)
    right = np.clip(idx, 0, len(s) - 1)
    near = np.where(np.abs(s[left] - t_grid) <= np.abs(s[right] - t_grid), left, right)
    matched = np.abs(s[near] - t_grid) <= tol
    out = np.interp(t_grid, s, v)
    out[matched] = v[near[matched]]
    return _Aligned(out, int(np.count_nonzero(~matched)), duplicates, nonfinite)


def _gaps(stamps: np.ndarray) -> int:
    """Messages missing from a periodic stream: gaps of k median periods hide k - 1."""
    u = np.unique(stamps[np.isfinite(stamps)])
    if len(u) < 3:
        return 0
    d = np.diff(u)
    med = float(np.median(d))
    if med <= 0:
        return 0
    missing = np.round(d / med) - 1
    return int(np.sum(missing[d > 1.5 * med]))


def read_recording(bag: str | Path | Bag, *, namespace: str = NAMESPACE,
                   rate: float | None = None, max_reorder: float = 0.5) -> Recording:
    """The run in a bag as a :class:`Recording` on the servo tick grid.

    The grid is t_k = t0 + k / rate over the ``command`` stamps (header stamps, the tick the
    sample belongs to; the log time if unstamped), where ``joint_states`` overlaps them.
    ``rate`` is the servo rate of the stored parameter file, else the command rate. Each
    signal is taken from the message stamped at the tick; a tick with no such message
    (dropped, or lost in a crash) is linearly interpolated between its neighbours (held at
    the ends), and counted in ``meta['filled']`` (per signal);
    ``meta['dropped']`` counts the messages missing from each topic's own periodic stream.

    Signals: theta_c = ``command`` position[hub]; theta, theta_dot, tip = ``joint_states``
    position[hub], velocity[hub], position[tip] (tip None if not recorded); tau =
    ``effort_command`` effort[hub] (the torque applied on [t_k, t_k+1)), or, if the servo
    output was not recorded, ``joint_states`` effort[hub] one tick later. ``meta`` also holds
    the run metadata, per-topic counts, duplicates, reorderings, and the true plant state
    (``meta['true_state']``) when ``plant/state`` was recorded.

    Raises
    ------
    BagError
        Missing topic / joint, wrong type, empty or damaged file, time going backwards.
    """
    if not isinstance(bag, Bag):
        bag = open_bag(bag)
    file = bag.mcap
    names = {spec.name: spec.full_name(namespace) for spec in T.TOPICS}
    topics = read_topics(bag, max_reorder=max_reorder)
    cmd = _require(topics, names[T.COMMAND.name], file)
    js = _require(topics, names[T.JOINT_STATES.name], file)
    params_yaml = bag.params_yaml
    rate_source = "argument"
    if rate is None and params_yaml:
        try:
            from ..params import params_from_dict
            rate = params_from_dict(T.yaml_load(params_yaml),
                                    source=f"{file}:{PARAMS_ATTACHMENT}").servo.rate
            rate_source = "params.yaml"
        except Exception:
            rate = None
    cmd_t = cmd.stamps()
    stamps_kind = "header" if np.any(cmd.fields.get("header.stamp", np.zeros(1)) != 0) \
        else "log_time"
    if rate is None:
        u = np.unique(cmd_t)
        if len(u) < 2:
            raise BagError(f"{file}: {cmd.topic} has a single tick; cannot tell the servo rate "
                           "(pass rate=)")
        rate = 1.0 / float(np.median(np.diff(u)))
        rate_source = "command stamps"
    if not (rate > 0 and np.isfinite(rate)):
        raise BagError(f"{file}: servo rate {rate!r} is not a positive number")
    period = 1.0 / rate
    t0, t_last = float(np.nanmin(cmd_t)), float(np.nanmax(cmd_t))
    on_grid = np.abs((cmd_t - t0) * rate - np.round((cmd_t - t0) * rate)) * period
    tol = 0.25 * period
    # only ticks with a measurement around them: the player may publish one command after the
    # plant stopped, a killed recorder may lose the last samples of one topic only
    js_t = js.stamps()
    k_first = max(0, int(np.ceil((float(np.nanmin(js_t)) - t0 - tol) * rate)))
    k_last = int(np.floor((min(t_last, float(np.nanmax(js_t))) - t0 + tol) * rate))
    if k_last < k_first:
        raise BagError(f"{file}: {cmd.topic} ({t0:.3f} .. {t_last:.3f} s) and {js.topic} "
                       f"({np.nanmin(js_t):.3f} .. {np.nanmax(js_t):.3f} s) do not overlap")
    t = t0 + np.arange(k_first, k_last + 1) * period
    if np.count_nonzero(on_grid <= tol) < 0.5 * len(cmd_t):
        raise BagError(f"{file}: the {cmd.topic} stamps are not on a {rate:g} Hz grid (servo "
                       "rate wrong? pass rate=)")
    meta: dict = {"bag": str(bag.path), "file": str(file), "namespace": namespace,
                  "rate_source": rate_source, "stamps": stamps_kind,
                  "topics": {k: v.count for k, v in topics.items()},
                  "filled": {}, "duplicates": {}, "nonfinite": {}, "reordered": {},
                  "run": bag.run}

    def signal(data: TopicData, column: str, joint: str, label: str, required=True,
               shift: float = 0.0):
        col = _joint_column(data, column, joint, file, required)
        if col is None:
            return None
        st = data.stamps()
        # a sensor faster than the servo: match to within half its own period
        med = float(np.median(np.diff(np.unique(st)))) if len(np.unique(st)) > 1 else period
        al = _align(t + shift, st, col, min(tol, 0.5 * med), file, data.topic)
        meta["filled"][label] = al.filled
        meta["duplicates"][label] = al.duplicates
        meta["nonfinite"][label] = al.nonfinite
        return al.values

    meta["dropped"] = {}
    for name, data in topics.items():
        st = data.stamps()
        meta["reordered"][name] = int(np.count_nonzero(np.diff(st) < 0)) if len(st) > 1 else 0
        meta["dropped"][name] = _gaps(st)
    theta_c = signal(cmd, "position", "hub", "theta_c")
    theta = signal(js, "position", "hub", "theta")
    theta_dot = signal(js, "velocity", "hub", "theta_dot")
    tip = signal(js, "position", "tip", "tip", required=False)
    eff = topics.get(names[T.EFFORT_COMMAND.name])
    if eff is not None and eff.count and eff.msgtype == T.JOINT_STATE:
        tau = signal(eff, "effort", "hub", "tau")
        meta["tau_source"] = eff.topic
    else:
        tau = signal(js, "effort", "hub", "tau", shift=period)
        meta["tau_source"] = f"{js.topic} effort, one tick later"
    st_topic = topics.get(names[T.PLANT_STATE.name])
    if st_topic is not None and st_topic.count and st_topic.msgtype == T.JOINT_STATE:
        true = {}
        for label, column, joint in (("theta", "position", "hub"), ("q", "position", "mode_1"),
                                     ("theta_dot", "velocity", "hub"),
                                     ("q_dot", "velocity", "mode_1")):
            col = _joint_column(st_topic, column, joint, file, required=False)
            if col is not None:
                true[label] = _align(t, st_topic.stamps(), col, tol, file,
                                     st_topic.topic).values
        meta["true_state"] = true
    return Recording(name=str(bag.path), t=t, theta_c=theta_c, theta=theta, theta_dot=theta_dot,
                     tau=tau, tip=tip, rate=float(rate), params_yaml=params_yaml, meta=meta)

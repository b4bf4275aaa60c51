"""Repairing a bag whose writer was killed: rebuild the MCAP summary and metadata.yaml.

A recorder killed with SIGKILL leaves complete chunks (one at least every second of wall time)
followed by at most one partial chunk, and no summary, footer or metadata.yaml. Repair keeps
every complete, CRC-checked record, also the chunks after a damaged stretch (MCAP chunks are
independent: only messages whose Channel record was lost with the damage are dropped),
rewrites the file with a fresh summary (so every reader can seek in it again), keeps the
damaged original next to it as ``<file>.damaged`` and a replaced metadata.yaml as
``metadata.yaml.orig`` (unless told not to) and writes metadata.yaml. When not one message
can be recovered it changes nothing and raises BagError.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path


from ..errors import BagError
from .mcapio import ScanResult, scan_mcap
from .mcapwriter import McapWriter
from .types import parse_qos_yaml, yaml_load, yaml_text
from .writer import RUN_METADATA, bag_metadata, custom_data_from_run, write_metadata_yaml


@dataclass
class RepairReport:
    """What :func:`repair_bag` found and did."""

    bag: Path
    mcap: Path
    action: str                     # 'none', 'metadata' (only metadata.yaml rewritten), 'rebuilt'
    problem: str | None             # the damage found, None if the file was sound
    messages: int                   # messages in the repaired bag
    topics: dict[str, int] = field(default_factory=dict)
    start_s: float | None = None    # first / last log time kept, s
    end_s: float | None = None
    bytes_discarded: int = 0
    backup: Path | None = None
    metadata_backup: Path | None = None
    chunks_after_damage: int = 0    # sound chunks kept beyond the first damaged byte
    dropped_messages: int = 0       # in kept chunks, but on a channel lost with the damage

    def summary(self) -> str:
        if self.action == "none":
            return f"{self.bag}: sound ({self.messages} messages); nothing to repair"
        span = (f", {self.start_s:.3f} s .. {self.end_s:.3f} s"
                if self.start_s is not None else "")
        what = "rebuilt" if self.action == "rebuilt" else "metadata.yaml rewritten"
        lines = [f"{self.bag}: {what}: {self.messages} messages kept{span}"]
        if self.problem:
            lines.append(f"  damage: {self.problem}")
        if self.bytes_discarded:
            lines.append(f"  discarded {self.bytes_discarded} damaged or incomplete bytes")
        if self.chunks_after_damage:
            lines.append(f"  kept {self.chunks_after_damage} sound chunk(s) after the damage")
        if self.dropped_messages:
            lines.append(f"  dropped {self.dropped_messages} message(s) whose channel "
                         "definition was in the damaged bytes")
        for topic, count in self.topics.items():
            lines.append(f"  {topic}: {count}")
        if self.backup:
            lines.append(f"  original kept as {self.backup}")
        if self.metadata_backup:
            lines.append(f"  previous metadata.yaml kept as {self.metadata_backup}")
        return "\n".join(lines)


def _find_mcap(bag_dir: Path) -> tuple[Path, bool]:
    """(the .mcap file, whether metadata.yaml is usable) without trusting metadata.yaml."""
    meta_path = bag_dir / "metadata.yaml"
    if meta_path.is_file():
        try:
            info = yaml_load(meta_path.read_text())["rosbag2_bagfile_information"]
            files = info["relative_file_paths"]
            if len(files) == 1 and (bag_dir / Path(files[0]).name).is_file():
                return bag_dir / Path(files[0]).name, True
        except Exception:
            pass  # unreadable metadata.yaml: rebuilt below
    mcaps = sorted(p for p in bag_dir.glob("*.mcap") if p.is_file())
    if not mcaps:
        raise BagError(f"{bag_dir}: nothing to repair: no .mcap file in it")
    if len(mcaps) > 1:
        raise BagError(f"{bag_dir}: {len(mcaps)} .mcap files and no usable metadata.yaml; "
                       "move the extra files out first")
    return mcaps[0], False


def _backup_path(path: Path, suffix: str) -> Path:
    """``path`` + suffix, numbered (suffix2, suffix3, ...) if taken: a backup never replaces one."""
    dest = path.with_name(path.name + suffix)
    k = 2
    while dest.exists():
        dest = path.with_name(f"{path.name}{suffix}{k}")
        k += 1
    return dest


def _write_metadata(bag_dir: Path, info: dict, backup: bool) -> Path | None:
    """Write metadata.yaml; an existing one moves to metadata.yaml.orig first (if backup)."""
    meta = bag_dir / "metadata.yaml"
    kept = None
    if backup and meta.exists():
        kept = _backup_path(meta, ".orig")
        os.replace(meta, kept)
    write_metadata_yaml(bag_dir, info)
    return kept


def _topics_and_counts(scan: ScanResult):
    counts: dict[int, int] = {}
    for m in scan.messages:
        counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
    topics, by_name = [], {}
    for cid, ch in sorted(scan.channels.items()):
        schema = scan.schemas.get(ch.schema_id)
        qos = parse_qos_yaml(ch.metadata.get("offered_qos_profiles", ""))
        topics.append({"name": ch.topic, "type": schema.name if schema else "",
                       "offered_qos_profiles": qos or [],
                       "type_description_hash": ch.metadata.get("topic_type_hash", "")})
        by_name[ch.topic] = counts.get(cid, 0)
    return topics, by_name


def _metadata_for(scan: ScanResult, file_name: str, repaired: str | None) -> dict:
    topics, counts = _topics_and_counts(scan)
    times = [m.log_time for m in scan.messages]
    run = scan.metadata_dict(RUN_METADATA) or {}
    custom = custom_data_from_run(run) if run else {}
    if repaired:
        custom["flexlink.repaired"] = repaired
    return bag_metadata(file_name, topics, counts, min(times) if times else 0,
                        max(times) if times else 0, custom)


def _rewrite(scan: ScanResult, target: Path, info: dict, note: dict, fsync: bool) -> None:
    """Write the recovered records into a fresh, fully indexed MCAP file (same ids)."""
    with open(target, "xb") as f:
        w = McapWriter(f, compression="zstd")
        w.start(scan.profile or "ros2", scan.library or "flexlink_ros repair")
        for name, values in scan.metadata:
            if name != "rosbag2":
                w.add_metadata(name, dict(values))
        w.add_metadata("flexlink_repair", note)
        for att in scan.attachments:
            w.add_attachment(att.name, att.media_type, att.data, log_time=att.log_time,
                             create_time=att.create_time)
        for sid, sch in sorted(scan.schemas.items()):
            w.register_schema(sid, sch.name, sch.encoding, sch.data)
        for cid, ch in sorted(scan.channels.items()):
            w.register_channel(cid, ch.schema_id, ch.topic, ch.message_encoding,
                               dict(ch.metadata))
        for m in scan.messages:
            w.add_message(m.channel_id, m.log_time, m.data, m.publish_time, m.sequence)
        w.add_metadata("rosbag2", {"serialized_metadata": yaml_text(info),
                                   "ROS_DISTRO": "jazzy"})
        w.finish()
        f.flush()
        if fsync:
            os.fsync(f.fileno())


def repair_bag(path: str | Path, *, backup: bool = True, force: bool = False,
               fsync: bool = True) -> RepairReport:
    """Make a damaged or unfinished bag readable again.

    Parameters
    ----------
    path : str or Path
        The bag directory.
    backup : bool
        Keep the damaged original as ``<file>.damaged`` and a replaced metadata.yaml as
        ``metadata.yaml.orig`` (default); else delete them.
    force : bool
        Rewrite the file even if it is sound.
    fsync : bool
        Make the rebuilt file durable before it replaces the original (default).

    Returns
    -------
    RepairReport

    Raises
    ------
    BagError
        No bag, no .mcap file, or not one message recoverable from it (nothing is changed).
    """
    bag_dir = Path(path)
    if bag_dir.is_file():
        bag_dir = bag_dir.parent
    if not bag_dir.is_dir():
        raise BagError(f"{bag_dir}: no such bag directory")
    mcap, meta_ok = _find_mcap(bag_dir)
    scan = scan_mcap(mcap, strict=False, salvage=True)
    if scan.valid_end == 0 or scan.profile == "" and not scan.messages:
        raise BagError(f"{mcap}: nothing recoverable: {scan.problem or 'no MCAP header'}")
    if not scan.complete and not scan.messages:
        raise BagError(f"{mcap}: nothing recoverable: not one complete chunk of messages "
                       f"({scan.problem_kind}: {scan.problem}); the bag is left as it was")
    _, counts = _topics_and_counts(scan)
    times = [m.log_time for m in scan.messages]
    report = RepairReport(bag=bag_dir, mcap=mcap, action="none", problem=scan.problem,
                          messages=len(scan.messages), topics=counts,
                          start_s=min(times) * 1e-9 if times else None,
                          end_s=max(times) * 1e-9 if times else None)
    if scan.complete and not force:
        info = _metadata_for(scan, mcap.name, None)
        consistent = False
        if meta_ok:
            try:
                old = yaml_load((bag_dir / "metadata.yaml").read_text())
                old = old["rosbag2_bagfile_information"]
                consistent = (old.get("message_count") == info["message_count"] and
                              [t["topic_metadata"]["name"] for t in
                               old["topics_with_message_count"]] ==
                              [t["topic_metadata"]["name"] for t in
                               info["topics_with_message_count"]])
            except Exception:
                consistent = False
        if not consistent:
            old_custom = scan.metadata_dict("rosbag2")
            if old_custom:
                try:
                    prev = yaml_load(old_custom.get("serialized_metadata", ""))
                    info["custom_data"] = {**(prev.get("custom_data") or {}),
                                           **info["custom_data"]}
                except Exception:
                    pass
            report.metadata_backup = _write_metadata(bag_dir, info, backup)
            report.action = "metadata"
        return report
    problem = f"{scan.problem_kind}: {scan.problem}" if scan.problem else "rewritten on request"
    info = _metadata_for(scan, mcap.name, problem)
    discarded = sum(b - a for a, b in scan.skipped) if scan.skipped else \
        scan.size - scan.valid_end
    note = {"repaired_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "problem": problem, "original_size": str(scan.size),
            "bytes_discarded": str(discarded),
            "chunks_after_damage": str(scan.salvaged_chunks)}
    tmp = mcap.with_name(f".{mcap.name}.repairing.{os.getpid()}.{int(time.time())}")
    try:
        _rewrite(scan, tmp, info, note, fsync)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if backup:
        dest = _backup_path(mcap, ".damaged")
        os.replace(mcap, dest)
        report.backup = dest
    os.replace(tmp, mcap)
    report.metadata_backup = _write_metadata(bag_dir, info, backup)
    report.action = "rebuilt"
    if not scan.complete:
        report.bytes_discarded = sum(b - a for a, b in scan.skipped) if scan.skipped \
            else scan.size - scan.valid_end
    report.chunks_after_damage = scan.salvaged_chunks
    report.dropped_messages = scan.dropped_messages
    return report

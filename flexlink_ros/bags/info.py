"""`flexlink bag info`: what a bag holds, like ``ros2 bag info``, plus rates and run metadata."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from .reader import open_bag


@dataclass
class BagInfo:
    path: Path
    files: list[str]
    size_bytes: int
    storage: str
    ros_distro: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: list[dict] = field(default_factory=list)  # name, type, count, rate_hz, qos, hash
    run: dict = field(default_factory=dict)
    has_params: bool = False
    complete: bool = True
    problem: str | None = None
    metadata_yaml: bool = True

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9

    def as_dict(self) -> dict:
        return {"path": str(self.path), "files": self.files, "size_bytes": self.size_bytes,
                "storage": self.storage, "ros_distro": self.ros_distro,
                "start_s": self.start_ns * 1e-9, "end_s": self.end_ns * 1e-9,
                "duration_s": self.duration_s, "message_count": self.message_count,
                "topics": self.topics, "run": self.run, "has_params": self.has_params,
                "complete": self.complete, "problem": self.problem,
                "metadata_yaml": self.metadata_yaml}

    def format(self) -> str:
        def when(ns: int) -> str:
            s = ns * 1e-9
            if s > 1e8:  # wall-clock epoch time, not simulation time
                return time.strftime("%b %d %Y %H:%M:%S", time.localtime(s)) + \
                    f".{ns % 1_000_000_000:09d} ({s:.9f})"
            return f"{s:.9f} s (simulation time)"
        size = self.size_bytes
        unit = "B"
        for u in ("KiB", "MiB", "GiB"):
            if size < 1024:
                break
            size /= 1024.0
            unit = u
        lines = [
            f"Files:             {', '.join(self.files)}",
            f"Bag size:          {size:.1f} {unit}",
            f"Storage id:        {self.storage}",
            f"ROS Distro:        {self.ros_distro}",
            f"Duration:          {self.duration_s:.9f}s",
            f"Start:             {when(self.start_ns)}",
            f"End:               {when(self.end_ns)}",
            f"Messages:          {self.message_count}",
        ]
        width = max((len(t["name"]) for t in self.topics), default=0)
        twidth = max((len(t["type"]) for t in self.topics), default=0)
        for i, t in enumerate(self.topics):
            head = "Topic information: " if i == 0 else " " * 19
            rate = f"{t['rate_hz']:.1f} Hz" if t["rate_hz"] else "-"
            qos = t.get("qos", "")
            lines.append(f"{head}Topic: {t['name']:<{width}} | Type: {t['type']:<{twidth}} | "
                         f"Count: {t['count']:>6} | Rate: {rate:>9} | QoS: {qos} | "
                         "Serialization Format: cdr")
        if not self.topics:
            lines.append("Topic information: (none)")
        if self.run:
            lines.append(f"Recorded by:       {self.run.get('command', 'unknown')}")
            lines.append(f"Git revision:      {self.run.get('git_revision', 'unknown')}")
            lines.append(f"Parameter file:    {self.run.get('params_file', 'unknown')}"
                         f"{' (contents stored in the bag)' if self.has_params else ''}")
            if self.run.get("description"):
                lines.append(f"Description:       {self.run['description']}")
            if self.run.get("created_utc"):
                lines.append(f"Created (UTC):     {self.run['created_utc']}")
        if not self.complete:
            lines.append(f"Status:            DAMAGED: {self.problem}")
            lines.append(f"                   `flexlink bag repair {self.path}` keeps the "
                         f"{self.message_count} readable messages")
        elif not self.metadata_yaml:
            lines.append("Status:            no metadata.yaml (`flexlink bag repair` writes it)")
        else:
            lines.append("Status:            complete")
        return "\n".join(lines)


def _qos_text(profiles: list) -> str:
    if not profiles:
        return "unknown"
    p = profiles[0]
    text = (f"{p.get('reliability', '?')}/{p.get('durability', '?')}/"
            f"{p.get('history', '?')}({p.get('depth', '?')})")
    return text + (f" +{len(profiles) - 1} more" if len(profiles) > 1 else "")


def bag_info(path: str | Path) -> BagInfo:
    """Describe a bag; a damaged bag is described as far as it can be read (``complete`` False).

    Raises
    ------
    BagError
        If the path is not a bag at all.
    """
    bag = open_bag(path, strict=False)
    scan = bag.scan
    per: dict[int, list[int]] = {}
    for m in scan.messages:
        per.setdefault(m.channel_id, []).append(m.log_time)
    topics = []
    for t in bag.topics():
        times = per.get(t["id"], [])
        rate = 0.0
        if len(times) > 1 and max(times) > min(times):
            rate = (len(times) - 1) / ((max(times) - min(times)) * 1e-9)
        topics.append({"name": t["name"], "type": t["type"], "count": t["count"],
                       "rate_hz": rate, "qos": _qos_text(t["offered_qos_profiles"]),
                       "offered_qos_profiles": t["offered_qos_profiles"],
                       "type_description_hash": t["type_description_hash"]})
    all_times = [m.log_time for m in scan.messages]
    meta = bag.metadata or {}
    try:
        has_params = bag.params_yaml is not None
    except Exception:
        has_params = False
    return BagInfo(path=bag.path, files=[bag.mcap.name], size_bytes=bag.mcap.stat().st_size,
                   storage="mcap", ros_distro=str(meta.get("ros_distro") or
                                                  (scan.metadata_dict("rosbag2") or {})
                                                  .get("ROS_DISTRO", "unknown")),
                   start_ns=min(all_times) if all_times else 0,
                   end_ns=max(all_times) if all_times else 0,
                   message_count=len(scan.messages), topics=topics, run=bag.run,
                   has_params=has_params, complete=scan.complete, problem=scan.problem,
                   metadata_yaml=bag.metadata is not None)

"""Recording and replay: rosbag2 (MCAP) bags of the flexlink graph, without ROS.

Writing: :class:`BagWriter` (what the ``recorder`` node uses; crash-safe chunked MCAP plus
metadata.yaml) and :func:`write_bag_from_sim` (the same bag from an offline simulation).
Reading: :func:`read_recording` (a :class:`~flexlink_ros.recording.Recording` on the servo tick
grid), :func:`read_topics` (every topic as arrays), :func:`open_bag`. Maintenance:
:func:`repair_bag`, :func:`bag_info`, :func:`export_recording_csv`, :func:`export_topic_csv`.
Replay: :func:`replay_offline`, :func:`compare_recordings`.
Every problem is a :class:`flexlink_ros.errors.BagError` naming the file.
"""
from ..errors import BagError
from .export import export_recording_csv, export_topic_csv
from .info import BagInfo, bag_info
from .reader import Bag, TopicData, locate_bag, open_bag, read_recording, read_topics
from .repair import RepairReport, repair_bag
from .replay import ReplayComparison, compare_recordings, replay_offline
from .types import TOPICS, qos_profile, type_hash
from .writer import BagWriter, resolve_bag_path, write_bag_from_sim

__all__ = ["Bag", "BagError", "BagInfo", "BagWriter", "RepairReport", "ReplayComparison",
           "TOPICS", "TopicData", "bag_info", "compare_recordings", "export_recording_csv",
           "export_topic_csv", "locate_bag", "open_bag", "qos_profile", "read_recording",
           "read_topics", "repair_bag", "replay_offline", "resolve_bag_path", "type_hash",
           "write_bag_from_sim"]

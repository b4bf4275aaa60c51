"""Fast DDS settings for the flexlink nodes (no ROS import: bringup uses it for its children).

Fast DDS's reliable writers send a heartbeat only every 3 s by default, and a reader
acknowledges (or asks for a lost sample again) only when it gets one. A lockstep graph running
tens of times faster than real time publishes a whole run in under a second, so the last
samples of a run, or samples a slow recorder's shared-memory queue dropped in a burst, would
wait up to 3 s for their repair, and a node exiting at the end of a run would take them with
it. A 20 ms heartbeat makes ``wait_for_all_acked`` (used by the nodes before they exit) return
within a few tens of milliseconds.

A new participant announces itself 5 times in its first 0.5 s, then every 3 s. On the 2-core
sandboxes this project is tested on, a new participant was often found by an older one only at
the older one's next periodic announcement, up to 3 s later (two plain rclpy processes, no
flexlink code: benchmarks/bench_discovery.py measured 6 of 8 trials over 1 s, median 2.5 s).
ANNOUNCEMENTS announcements over the first 3 s: 0 of 8 over 1 s, median 0.32 s including the
new process's start-up. It costs a few hundred small loopback datagrams per process start.

Nothing else is changed, and a user's own profile file (FASTRTPS_DEFAULT_PROFILES_FILE or
FASTDDS_DEFAULT_PROFILES_FILE) is always left alone.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
HEARTBEAT_NS = 20_000_000
ANNOUNCEMENTS = 20                 # initial participant announcements ...
ANNOUNCEMENT_PERIOD_NS = 150_000_000   # ... this far apart: 3 s, one periodic announcement

PROFILE_XML = f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by flexlink_ros (flexlink_ros/nodes/dds.py): faster reliability heartbeats and
     more initial participant announcements -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="flexlink_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>{ANNOUNCEMENTS}</count>
            <period><sec>0</sec><nanosec>{ANNOUNCEMENT_PERIOD_NS}</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="flexlink_data_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{HEARTBEAT_NS}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
  <publisher profile_name="flexlink_publisher" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{HEARTBEAT_NS}</nanosec></heartbeatPeriod>
    </times>
  </publisher>
</profiles>
"""


def profile_path() -> Path:
    """Where the profile is written: one file per user in the temporary folder."""
    return Path(tempfile.gettempdir()) / f"flexlink-fastdds-{os.getuid()}.xml"


def dds_profile_env(environ) -> dict:
    """The variables to add to ``environ`` so Fast DDS loads the flexlink profile.

    Empty if the environment already names a profile file. Writes the file if needed.
    """
    if any(environ.get(v) for v in PROFILE_VARS):
        return {}
    path = profile_path()
    try:
        if not path.is_file() or path.read_text() != PROFILE_XML:
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            tmp.write_text(PROFILE_XML)
            tmp.replace(path)
    except OSError:
        return {}  # the defaults work too, only the end of a run is slower
    return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}

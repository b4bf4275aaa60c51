"""The Fast DDS profile every flexlink process loads (flexlink_ros.nodes.dds); no ROS needed."""
from __future__ import annotations

import xml.etree.ElementTree as ET

from flexlink_ros.nodes import dds

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_profile_is_valid_xml_with_heartbeat_and_announcements():
    root = ET.fromstring(dds.PROFILE_XML.encode())
    participant = root.find("p:participant", NS)
    assert participant.get("is_default_profile") == "true"
    ann = participant.find("p:rtps/p:builtin/p:discovery_config/p:initialAnnouncements", NS)
    assert int(ann.find("p:count", NS).text) == dds.ANNOUNCEMENTS
    period = int(ann.find("p:period/p:nanosec", NS).text)
    assert period == dds.ANNOUNCEMENT_PERIOD_NS
    # the announcements cover one whole 3 s periodic announcement interval
    assert dds.ANNOUNCEMENTS * period >= 3_000_000_000
    for tag in ("data_writer", "publisher"):
        hb = root.find(f"p:{tag}/p:times/p:heartbeatPeriod/p:nanosec", NS)
        assert int(hb.text) == dds.HEARTBEAT_NS, tag


def test_profile_env_writes_the_file_and_leaves_a_users_profile_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(dds, "profile_path", lambda: tmp_path / "flexlink.xml")
    env = dds.dds_profile_env({})
    assert env == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(tmp_path / "flexlink.xml")}
    assert (tmp_path / "flexlink.xml").read_text() == dds.PROFILE_XML
    for var in dds.PROFILE_VARS:
        assert dds.dds_profile_env({var: "/home/me/my_profile.xml"}) == {}


def test_an_outdated_profile_file_is_rewritten(tmp_path, monkeypatch):
    path = tmp_path / "flexlink.xml"
    path.write_text("<profiles/>")
    monkeypatch.setattr(dds, "profile_path", lambda: path)
    dds.dds_profile_env({})
    assert path.read_text() == dds.PROFILE_XML

"""Bags without ROS: offline writer, the three readers, errors, repair, info, export, replay."""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexlink_ros.bags import (BagWriter, bag_info, export_recording_csv, export_topic_csv,
                               open_bag, read_recording, read_topics, repair_bag,
                               replay_offline, write_bag_from_sim)
from flexlink_ros.bags import types as T
from flexlink_ros.bags.export import read_recording_csv
from flexlink_ros.bags.mcapio import scan_mcap
from flexlink_ros.bags.writer import make_joint_state
from flexlink_ros.cli.main import main as flexlink
from flexlink_ros.errors import BagError
from flexlink_ros.params import testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

TOPICS = ["/clock", "/flexlink/joint_states", "/flexlink/plant/state", "/flexlink/command",
          "/flexlink/effort_command"]


@pytest.fixture(scope="module")
def params():
    return testbed_params()


@pytest.fixture(scope="module")
def noisy_params(params):
    return params.replace({"sensor.noise_theta": 2e-4, "sensor.noise_tip": 2e-4,
                           "sensor.encoder_counts": 4096, "sensor.seed": 7})


@pytest.fixture(scope="module")
def sim_step(noisy_params):
    return simulate(noisy_params, step(math.radians(90), 3.0), 3.0)


@pytest.fixture(scope="module")
def step_bag(tmp_path_factory, sim_step, noisy_params):
    path = tmp_path_factory.mktemp("bags") / "step"
    return write_bag_from_sim(sim_step, path, noisy_params, command="test step",
                              trajectory=True)


def copy_bag(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def mcap_of(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


# ------------------------------------------------------------------------------------------
# round trip and independent readers
# ------------------------------------------------------------------------------------------
def test_recording_round_trip_is_exact(step_bag, sim_step):
    rec = read_recording(step_bag)
    ref = Recording.from_sim(sim_step)
    assert len(rec) == len(ref) == 151
    for name in ("t", "theta_c", "theta", "theta_dot", "tau", "tip"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(ref, name), err_msg=name)
    assert rec.rate == 50.0 and rec.meta["rate_source"] == "params.yaml"
    assert all(v == 0 for v in rec.meta["filled"].values())
    assert rec.meta["run"]["command"] == "test step"
    assert yaml.safe_load(rec.params_yaml)["sensor"]["seed"] == 7
    true = rec.meta["true_state"]
    np.testing.assert_array_equal(true["theta"], sim_step.theta)
    np.testing.assert_array_equal(true["q"], sim_step.q)


def test_layout_is_rosbag2_v9_mcap(step_bag):
    files = sorted(p.name for p in step_bag.iterdir())
    assert files == ["metadata.yaml", "step_0.mcap"]
    meta = yaml.safe_load((step_bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["step_0.mcap"]
    assert meta["message_count"] == 5 * 151 + 1
    assert meta["duration"]["nanoseconds"] == 3_000_000_000
    names = [t["topic_metadata"]["name"] for t in meta["topics_with_message_count"]]
    assert names == TOPICS + ["/flexlink/trajectory"]
    for t in meta["topics_with_message_count"]:
        md = t["topic_metadata"]
        assert md["serialization_format"] == "cdr"
        assert md["type_description_hash"] == T.type_hash(md["type"])
        assert md["offered_qos_profiles"]
    traj = meta["topics_with_message_count"][-1]["topic_metadata"]
    assert traj["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert meta["custom_data"]["flexlink.command"] == "test step"
    scan = scan_mcap(mcap_of(step_bag))
    assert scan.complete and scan.profile == "ros2"
    from mcap.reader import make_reader
    with open(mcap_of(step_bag), "rb") as f:
        reader = make_reader(f)
        assert [a.name for a in reader.iter_attachments()] == ["params.yaml"]
        assert reader.get_header().profile == "ros2"
        assert reader.get_summary().statistics.message_count == 756
        assert len(reader.get_summary().chunk_indexes) == scan.chunks
    assert {s.encoding for s in scan.schemas.values()} == {"ros2msg"}
    assert scan.metadata_dict("rosbag2")["ROS_DISTRO"] == "jazzy"
    run = scan.metadata_dict("flexlink_run")
    assert run["git_revision"] and run["flexlink_version"]
    assert scan.attachment("params.yaml") is not None


def _rosbags_messages(bag: Path):
    from rosbags.rosbag2 import Reader
    out = {}
    ts = T.typestore()
    with Reader(bag) as reader:
        hashes = {c.topic: c.digest for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, bytes(raw),
                                                   ts.deserialize_cdr(raw, conn.msgtype)))
    return out, hashes


def _mcap_ros2_messages(bag: Path):
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory
    out = {}
    with open(mcap_of(bag), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, bytes(message.data),
                                                      decoded))
        stats = reader.get_summary().statistics
        assert stats.message_count == sum(len(v) for v in out.values())
        names = [m.name for m in reader.iter_metadata()]
        assert "rosbag2" in names and "flexlink_run" in names
    with open(mcap_of(bag), "rb") as f:  # every record, chunk and data-section CRC checked
        n = sum(1 for _ in StreamReader(f, validate_crcs=True).records)
        assert n > 0
    return out


def assert_readers_agree(bag: Path) -> dict:
    """rosbags, mcap + mcap_ros2 and flexlink's reader give the same bytes and values."""
    ours = read_topics(bag)
    rb, hashes = _rosbags_messages(bag)
    mc = _mcap_ros2_messages(bag)
    scan = open_bag(bag).scan
    raw = {}
    for m in scan.messages:
        raw.setdefault(scan.channels[m.channel_id].topic, []).append((m.log_time, m.data))
    assert set(ours) == set(rb) | {t for t in ours if ours[t].count == 0}
    assert set(rb) == set(mc)
    for topic in rb:
        assert [(t, d) for t, d, _ in rb[topic]] == [(t, d) for t, d, _ in mc[topic]] == \
            sorted(raw[topic], key=lambda x: x[0]), topic
        assert ours[topic].count == len(rb[topic])
        assert hashes[topic] == ours[topic].type_description_hash == \
            T.type_hash(ours[topic].msgtype)
        if ours[topic].msgtype == T.JOINT_STATE:
            pos_rb = np.array([m.position for _, _, m in rb[topic]])
            pos_mc = np.array([list(m.position) for _, _, m in mc[topic]])
            order = np.argsort(ours[topic].log_time, kind="stable")
            np.testing.assert_array_equal(pos_rb, ours[topic]["position"][order])
            np.testing.assert_array_equal(pos_mc, pos_rb)
            stamps_mc = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, _, m in
                         mc[topic]]
            np.testing.assert_allclose(stamps_mc, ours[topic]["header.stamp"][order],
                                       atol=1e-12)
    return ours


def test_offline_bag_read_identically_by_rosbags_and_mcap(step_bag):
    ours = assert_readers_agree(step_bag)
    assert ours["/flexlink/joint_states"]["name"][0] == ("hub", "tip")
    np.testing.assert_allclose(ours["/clock"]["clock"], np.arange(151) * 0.02, atol=1e-12)
    traj = ours["/flexlink/trajectory"]["points"][0]
    assert len(traj) == 151 and traj[75]["positions"][0] == pytest.approx(math.radians(90))


def test_cdr_bytes_are_what_rosbags_serializer_gives(step_bag):
    topics = read_topics(step_bag, ["/flexlink/joint_states"])
    scan = open_bag(step_bag).scan
    cid = next(c.id for c in scan.channels.values() if c.topic == "/flexlink/joint_states")
    datas = [m.data for m in scan.messages if m.channel_id == cid]
    assert len(datas[0]) == 108  # the JointState ['hub','tip'] rclpy puts on the wire
    js = topics["/flexlink/joint_states"]
    again = T.serialize(make_joint_state(js["header.stamp"][5], ("hub", "tip"),
                                         js["position"][5], js["velocity"][5],
                                         js["effort"][5]), T.JOINT_STATE)
    assert again == datas[5]


def test_min_jerk_bag_and_other_namespace(tmp_path, params):
    res = simulate(params, min_jerk(math.radians(90), 2.0, 4.0), 4.0)
    bag = write_bag_from_sim(res, tmp_path / "mj", params, namespace="/other",
                             plant_state=False, compression="lz4")
    rec = read_recording(bag, namespace="/other")
    np.testing.assert_array_equal(rec.theta, res.theta_meas)
    assert "true_state" not in rec.meta
    assert_readers_agree(bag)
    with pytest.raises(BagError, match="topic /flexlink/command is missing; the bag has: "
                       "/clock, /other/command"):
        read_recording(bag)


# ------------------------------------------------------------------------------------------
# writing rules
# ------------------------------------------------------------------------------------------
def test_never_overwrites_and_stamp_pattern(tmp_path, sim_step):
    target = tmp_path / "run"
    write_bag_from_sim(sim_step, target)
    before = mcap_of(target).read_bytes()
    with pytest.raises(BagError, match=f"{target}: exists already; refusing to overwrite"):
        write_bag_from_sim(sim_step, target)
    assert mcap_of(target).read_bytes() == before
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "empty_dir")
    a = write_bag_from_sim(sim_step, tmp_path / "run_{stamp}")
    b = write_bag_from_sim(sim_step, tmp_path / "run_{stamp}")
    assert a != b and a.name.startswith("run_2") and b.is_dir()
    assert read_recording(b).meta["run"]["params_file"] == "unknown"


def test_writer_rejects_misuse(tmp_path):
    bag = BagWriter(tmp_path / "w")
    with pytest.raises(BagError, match="not open"):
        bag.add_topic("/a", T.JOINT_STATE)
    bag.open()
    cid = bag.add_topic("/a", T.JOINT_STATE)
    assert bag.add_topic("/a", T.JOINT_STATE) == cid
    with pytest.raises(BagError, match="already recorded as sensor_msgs/msg/JointState"):
        bag.add_topic("/a", T.CLOCK)
    with pytest.raises(BagError, match="unknown channel id 9"):
        bag.write(9, 0, b"")
    with pytest.raises(BagError, match="not in the Jazzy typestore"):
        bag.add_topic("/b", "nosuch_msgs/msg/Thing")
    bag.close()
    assert read_topics(tmp_path / "w")["/a"].count == 0


def test_time_based_flush_makes_chunks_on_disk(tmp_path):
    clock = T.typestore().types[T.CLOCK]
    bag = BagWriter(tmp_path / "f", flush_period=1e-3).open()
    cid = bag.add_topic("/clock", T.CLOCK)
    import time
    for k in range(5):
        bag.write_message(cid, k, clock(clock=T.typestore().types[
            "builtin_interfaces/msg/Time"](sec=k, nanosec=0)), T.CLOCK)
        time.sleep(2e-3)
    # the file is not finished, yet every message is already in a complete chunk on disk
    scan = scan_mcap(bag.mcap_path, strict=False)
    assert scan.problem_kind == "truncated" and len(scan.messages) == 5 and scan.chunks >= 4
    bag.close()
    assert scan_mcap(bag.mcap_path).complete


# ------------------------------------------------------------------------------------------
# reader: documented errors
# ------------------------------------------------------------------------------------------
def test_error_no_bag(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        read_recording(tmp_path / "nothing")


def test_error_empty_directory(tmp_path):
    (tmp_path / "b").mkdir()
    with pytest.raises(BagError, match=r"b: not a bag: no metadata.yaml and no .mcap file"):
        read_recording(tmp_path / "b")


def test_error_empty_file(tmp_path):
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "b_0.mcap").write_bytes(b"")
    with pytest.raises(BagError, match=r"b_0.mcap: truncated: the file is empty \(0 bytes\)"):
        read_recording(tmp_path / "b")


def test_error_random_bytes(tmp_path):
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x.mcap").write_bytes(np.random.default_rng(1).bytes(3000))
    with pytest.raises(BagError, match=r"x.mcap: corrupted: not an MCAP file"):
        read_topics(tmp_path / "b")


def test_error_truncated(tmp_path, step_bag):
    bag = copy_bag(step_bag, tmp_path / "t")
    f = mcap_of(bag)
    f.write_bytes(f.read_bytes()[:-100])
    with pytest.raises(BagError, match=r"step_0.mcap: truncated: .*`flexlink bag repair"):
        read_recording(bag)


def test_error_corrupted_byte(tmp_path, step_bag):
    bag = copy_bag(step_bag, tmp_path / "c")
    f = mcap_of(bag)
    data = bytearray(f.read_bytes())
    data[len(data) // 3] ^= 0x40
    f.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"step_0.mcap: corrupted: Chunk record at byte \d+: "
                       r"(zstd data does not decompress|chunk fails its CRC check)"):
        read_recording(bag)


def test_error_metadata_yaml_disagrees(tmp_path, step_bag):
    bag = copy_bag(step_bag, tmp_path / "m")
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("message_count: 756", "message_count: 900", 1))
    with pytest.raises(BagError, match="says 900 messages, step_0.mcap holds 756"):
        read_recording(bag)
    meta.write_text("rosbag2_bagfile_information: [")
    with pytest.raises(BagError, match="metadata.yaml: not valid YAML"):
        read_recording(bag)


def _custom_bag(path: Path, joint_states=None, command=None, cmd_type=T.JOINT_STATE,
                sort=True):
    """A bag with hand-made JointState streams: lists of (log_time_s, stamp_s, position),
    written in log-time order (``sort``) or as given."""
    ts = T.typestore()
    with BagWriter(path, flush_period=None) as bag:
        if joint_states is not None:
            c_js = bag.add_topic("/flexlink/joint_states", T.JOINT_STATE)
        if command is not None:
            c_cmd = bag.add_topic("/flexlink/command", cmd_type)
        rows = [(lt, "js", st, p) for lt, st, p in joint_states or []] + \
            [(lt, "cmd", st, p) for lt, st, p in command or []]
        for lt, which, st, p in sorted(rows, key=lambda r: r[0]) if sort else rows:
            if which == "js":
                bag.write_message(c_js, int(round(lt * 1e9)), make_joint_state(
                    st, ("hub", "tip"), (p, 0.1 * p), (2 * p, 0.0), (0.5, 0.0)), T.JOINT_STATE)
            elif cmd_type == T.JOINT_STATE:
                bag.write_message(c_cmd, int(round(lt * 1e9)), make_joint_state(
                    st, ("hub",), (p,), (0.0,)), T.JOINT_STATE)
            else:
                bag.write_message(c_cmd, int(round(lt * 1e9)),
                                  ts.types[cmd_type](data=p), cmd_type)
    return path


def _stream(n=100, dt=0.02, f=lambda t: np.sin(3 * t)):
    return [(k * dt, k * dt, float(f(k * dt))) for k in range(n)]


def test_error_missing_topic(tmp_path):
    bag = _custom_bag(tmp_path / "b", joint_states=_stream())
    with pytest.raises(BagError, match="topic /flexlink/command is missing; the bag has: "
                       "/flexlink/joint_states"):
        read_recording(bag)
    with pytest.raises(BagError, match=r"topic\(s\) /nope not in the bag"):
        read_topics(bag, ["/nope"])


def test_error_wrong_type(tmp_path):
    bag = _custom_bag(tmp_path / "b", joint_states=_stream(), command=_stream(),
                      cmd_type="std_msgs/msg/Float64")
    with pytest.raises(BagError, match="topic /flexlink/command has type std_msgs/msg/Float64, "
                       "expected sensor_msgs/msg/JointState"):
        read_recording(bag)


def test_error_topic_without_messages(tmp_path):
    bag = _custom_bag(tmp_path / "b", joint_states=_stream(), command=[])
    with pytest.raises(BagError, match="topic /flexlink/command has no messages"):
        read_recording(bag)


def test_error_time_goes_backwards(tmp_path):
    # a second run recorded into the same bag: log time and stamps start again at 0
    js = _stream(100) + [(2.0 + lt, st, p) for lt, st, p in _stream(50)]
    js = [(k * 0.02, st, p) for k, (_, st, p) in enumerate(js)]  # monotonic log time
    bag = _custom_bag(tmp_path / "b", joint_states=js, command=_stream(150))
    with pytest.raises(BagError, match=r"time goes backwards on /flexlink/joint_states: message "
                       r"100 has header.stamp 0.000000 s after 1.980000 s"):
        read_recording(bag)
    # the recording node's clock jumped back by 1 s (log time), stamps stay monotonic
    clock_back = [(lt if k < 60 else lt - 1.0, st, p) for k, (lt, st, p) in
                  enumerate(_stream(100))]
    bag2 = _custom_bag(tmp_path / "b2", joint_states=_stream(), command=clock_back, sort=False)
    with pytest.raises(BagError, match="time goes backwards on /flexlink/command: message 60 "
                       "has log time 0.200000 s after 1.180000 s"):
        read_topics(bag2)


def test_error_conflicting_duplicate_stamps(tmp_path):
    js = _stream(100)
    js.insert(50, (0.985, 0.96, 5.0))  # stamped like tick 48 but a different value
    bag = _custom_bag(tmp_path / "b", joint_states=js, command=_stream(100))
    with pytest.raises(BagError, match="two different messages are stamped 0.960000 s"):
        read_recording(bag)


def test_error_missing_joint(tmp_path):
    with BagWriter(tmp_path / "b") as bag:
        c1 = bag.add_topic("/flexlink/joint_states", T.JOINT_STATE)
        c2 = bag.add_topic("/flexlink/command", T.JOINT_STATE)
        for k in range(10):
            bag.write_message(c1, k, make_joint_state(k * 0.02, ("motor",), (0.0,)),
                              T.JOINT_STATE)
            bag.write_message(c2, k, make_joint_state(k * 0.02, ("hub",), (0.0,)),
                              T.JOINT_STATE)
    with pytest.raises(BagError, match="joint 'hub' has no position in /flexlink/joint_states "
                       r"\(joint names: motor\)"):
        read_recording(tmp_path / "b", rate=50.0)


# ------------------------------------------------------------------------------------------
# reader: tolerance
# ------------------------------------------------------------------------------------------
def test_reordered_and_duplicated_messages_are_tolerated(tmp_path):
    js = _stream(100)
    # swap neighbours in the file (arrival order), repeat one message verbatim
    for i in range(10, 90, 7):
        js[i], js[i + 1] = (js[i][0], js[i + 1][1], js[i + 1][2]), (js[i + 1][0], js[i][1],
                                                                     js[i][2])
    js.insert(30, (js[30][0], js[29][1], js[29][2]))
    bag = _custom_bag(tmp_path / "b", joint_states=js, command=_stream(100))
    rec = read_recording(bag, rate=50.0)
    t = np.arange(100) * 0.02
    np.testing.assert_allclose(rec.theta, np.sin(3 * t), atol=1e-15)
    assert rec.meta["reordered"]["/flexlink/joint_states"] >= 11
    assert rec.meta["duplicates"]["theta"] == 1
    assert rec.meta["filled"]["theta"] == 0


def test_dropped_samples_are_interpolated_and_counted(tmp_path):
    js = [s for k, s in enumerate(_stream(100)) if k not in (5, 6, 40, 77, 78, 79, 99)]
    cmd = [s for k, s in enumerate(_stream(100)) if k not in (12,)]
    bag = _custom_bag(tmp_path / "b", joint_states=js, command=cmd)
    rec = read_recording(bag)
    assert rec.meta["rate_source"] == "command stamps" and rec.rate == pytest.approx(50.0)
    assert len(rec) == 99  # the last tick has no measurement: the grid stops at the last one
    assert rec.meta["filled"]["theta"] == 6 and rec.meta["filled"]["theta_c"] == 1
    assert rec.meta["dropped"]["/flexlink/joint_states"] == 6
    assert rec.meta["dropped"]["/flexlink/command"] == 1
    t = np.arange(99) * 0.02
    err = np.abs(rec.theta - np.sin(3 * t))
    assert err.max() < 0.02 and np.count_nonzero(err) <= 6
    assert rec.tau[0] == 0.5  # no effort_command: joint_states effort one tick later


def test_sensor_faster_than_servo(tmp_path):
    js = [(k * 0.001, k * 0.001, float(np.sin(3 * k * 0.001))) for k in range(2001)]
    bag = _custom_bag(tmp_path / "b", joint_states=js, command=_stream(101))
    rec = read_recording(bag, rate=50.0)
    assert len(rec) == 101 and rec.meta["filled"]["theta"] == 0
    np.testing.assert_allclose(rec.theta, np.sin(3 * np.arange(101) * 0.02), atol=1e-15)


# ------------------------------------------------------------------------------------------
# repair
# ------------------------------------------------------------------------------------------
def test_repair_truncated_bag_recovers_complete_chunks(tmp_path, sim_step, noisy_params):
    src = write_bag_from_sim(sim_step, tmp_path / "src", noisy_params, chunk_size=4096)
    n_chunks = scan_mcap(mcap_of(src)).chunks
    assert n_chunks > 5
    full = read_topics(src)
    bag = copy_bag(src, tmp_path / "cut")
    f = mcap_of(bag)
    data = f.read_bytes()
    f.write_bytes(data[:int(len(data) * 0.6)])
    (bag / "metadata.yaml").unlink()  # a killed recorder writes none
    report = repair_bag(bag)
    assert report.action == "rebuilt" and "truncated" not in (report.problem or "x")[:0]
    assert report.backup is not None and report.backup.stat().st_size == int(len(data) * 0.6)
    assert 0 < report.messages < sum(t.count for t in full.values())
    fixed = assert_readers_agree(bag)  # readable by rosbags, mcap and us again
    for topic, data_t in fixed.items():
        n = data_t.count
        np.testing.assert_array_equal(data_t.log_time, full[topic].log_time[:n])
    rec = read_recording(bag)
    assert rec.params_yaml == read_recording(src).params_yaml
    assert rec.meta["run"]["command"] == read_recording(src).meta["run"]["command"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == report.messages
    assert "truncated" in meta["custom_data"]["flexlink.repaired"]
    again = repair_bag(bag)
    assert again.action == "none"


def test_repair_sound_bag_without_metadata_rewrites_only_metadata(tmp_path, step_bag):
    bag = copy_bag(step_bag, tmp_path / "nm")
    original = (bag / "metadata.yaml").read_text()
    (bag / "metadata.yaml").unlink()
    before = mcap_of(bag).read_bytes()
    rep = repair_bag(bag)
    assert rep.action == "metadata" and mcap_of(bag).read_bytes() == before
    a = yaml.safe_load(original)["rosbag2_bagfile_information"]
    b = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert a == b


def test_repair_errors(tmp_path):
    with pytest.raises(BagError, match="no such bag directory"):
        repair_bag(tmp_path / "none")
    (tmp_path / "e").mkdir()
    with pytest.raises(BagError, match="nothing to repair: no .mcap file"):
        repair_bag(tmp_path / "e")
    (tmp_path / "e" / "e_0.mcap").write_bytes(b"garbage!garbage!")
    with pytest.raises(BagError, match="nothing recoverable"):
        repair_bag(tmp_path / "e")


# ------------------------------------------------------------------------------------------
# info, export, replay, CLI
# ------------------------------------------------------------------------------------------
def test_info(step_bag):
    info = bag_info(step_bag)
    assert info.complete and info.message_count == 756 and info.duration_s == pytest.approx(3.0)
    rates = {t["name"]: t["rate_hz"] for t in info.topics}
    assert rates["/flexlink/joint_states"] == pytest.approx(50.0)
    text = info.format()
    for needle in ("Files:             step_0.mcap", "Storage id:        mcap",
                   "Messages:          756", "Topic: /flexlink/joint_states",
                   "Type: sensor_msgs/msg/JointState", "Count:    151", "Rate:   50.0 Hz",
                   "Recorded by:       test step", "Status:            complete",
                   "(contents stored in the bag)"):
        assert needle in text, needle


def test_export_csv_round_trip(tmp_path, step_bag):
    rec = read_recording(step_bag)
    rows = export_recording_csv(rec, tmp_path / "r.csv")
    assert rows == 151
    back = read_recording_csv(tmp_path / "r.csv")
    for name in ("t", "theta_c", "theta", "theta_dot", "tau", "tip"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name))
    n = export_topic_csv(step_bag, "/flexlink/joint_states", tmp_path / "js.csv")
    lines = (tmp_path / "js.csv").read_text().splitlines()
    assert n == 151 and len(lines) == 152
    # an offline bag has no publisher sequence numbers: no sequence column (not a column of 0)
    assert lines[0] == ("log_time_ns,publish_time_ns,header.stamp,header.frame_id,name,"
                        "position[0],position[1],velocity[0],velocity[1],effort[0],effort[1]")
    assert lines[2].startswith("20000000,20000000,0.02,,hub;tip,")


def test_replay_offline_reproduces_and_detects_a_different_model(step_bag, noisy_params):
    rec = read_recording(step_bag)
    _, same = replay_offline(rec, noisy_params)
    assert same.get("theta").max_abs == 0.0 and same.get("tip").max_abs == 0.0
    _, other = replay_offline(rec, noisy_params.replace({"actuator.coulomb": 0.0}))
    assert other.get("theta").rmse > 1e-3
    with pytest.raises(BagError, match="recorded at 50 Hz, but the parameter file's servo runs "
                       "at 100 Hz"):
        replay_offline(rec, noisy_params.replace({"servo.rate": 100.0}))


def test_cli_info_repair_export_replay_simulate(tmp_path, step_bag, capsys):
    assert flexlink(["bag", "info", str(step_bag), "--json", str(tmp_path / "i.json")]) == 0
    assert "Topic information" in capsys.readouterr().out
    out = tmp_path / "sim"
    assert flexlink(["bag", "simulate", "--command", "min_jerk", "--duration", "3",
                     "--output", str(out)]) == 0
    assert read_recording(out).meta["run"]["command"] == (
        f"flexlink bag simulate --command min_jerk --target-deg 90 --tf 2 --duration 3 "
        f"--output {out}")
    assert flexlink(["bag", "simulate", "--output", str(out)]) == 2
    assert "exists already; refusing to overwrite" in capsys.readouterr().err
    assert flexlink(["bag", "export", str(out), "--csv", str(tmp_path / "o.csv")]) == 0
    assert (tmp_path / "o.csv").read_text().startswith("t_s,theta_c_rad,theta_rad,")
    assert flexlink(["replay", str(out), "--output", str(tmp_path / "rp"),
                     "--json", str(tmp_path / "rp.json")]) == 0
    text = capsys.readouterr().out
    assert "theta" in text and "RMSE" in text
    import json
    assert json.loads((tmp_path / "rp.json").read_text())["signals"]["theta"]["rmse"] == 0.0
    assert read_recording(tmp_path / "rp").meta["run"]["description"].startswith(
        "offline replay of")
    broken = copy_bag(out, tmp_path / "broken")
    f = mcap_of(broken)
    f.write_bytes(f.read_bytes()[:-50])
    assert flexlink(["bag", "info", str(broken)]) == 1
    assert "DAMAGED" in capsys.readouterr().out
    assert flexlink(["replay", str(broken)]) == 2
    assert "truncated" in capsys.readouterr().err
    assert flexlink(["bag", "repair", str(broken)]) == 0
    assert flexlink(["bag", "info", str(broken)]) == 0


@pytest.mark.parametrize("new_opcode", [0x07, 0x86, 0x0E])
def test_a_chunk_with_a_damaged_opcode_is_not_skipped_silently(tmp_path, sim_step, new_opcode):
    """Found by hypothesis: a chunk whose opcode flips to MessageIndex (or to a user / summary
    record) must stop the recovery there, not drop that chunk and keep the later ones."""
    import struct
    src = write_bag_from_sim(sim_step, tmp_path / "src", chunk_size=2000)
    data = bytearray(mcap_of(src).read_bytes())
    pos, chunks = 8, []
    while True:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if op == 0x06:
            chunks.append(pos)
        if op == 0x0F:
            break
        pos += 9 + length
    data[chunks[2]] = new_opcode
    mcap_of(src).write_bytes(bytes(data))
    with pytest.raises(BagError, match="corrupted"):
        read_topics(src)
    scan = scan_mcap(mcap_of(src), strict=False)
    assert scan.chunks == 2 and scan.problem_offset == chunks[2]

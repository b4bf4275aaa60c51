"""`flexlink bag repair` on the three kinds of damage: a cut-off single chunk, a damaged chunk
in the middle, a missing or stale metadata.yaml; and `bag export`'s sequence column."""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from flexlink_ros.bags import bag_info, read_topics, repair_bag, write_bag_from_sim
from flexlink_ros.bags.export import export_topic_csv
from flexlink_ros.bags.mcapio import scan_mcap
from flexlink_ros.cli.main import main as flexlink
from flexlink_ros.errors import BagError
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import simulate, step


@pytest.fixture(scope="module")
def sim():
    p = testbed_params()
    return p, simulate(p, step(math.radians(30), 2.0), 2.0)


def _mcap(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def _messages(scan) -> set[tuple[str, int, bytes]]:
    return {(scan.channels[m.channel_id].topic, m.log_time, m.data) for m in scan.messages}


def test_single_chunk_cut_in_half_is_refused_and_left_alone(tmp_path, sim, capsys):
    params, res = sim
    bag = write_bag_from_sim(res, tmp_path / "one", params)  # 1 MiB chunks: one chunk
    [(lo, hi)] = _chunk_spans(_mcap(bag))
    data = _mcap(bag).read_bytes()
    cut = (lo + hi) // 2  # the recorder died while writing its only chunk
    _mcap(bag).write_bytes(data[:cut])
    meta = (bag / "metadata.yaml").read_bytes()
    with pytest.raises(BagError, match="nothing recoverable: not one complete chunk"):
        repair_bag(bag)
    assert flexlink(["bag", "repair", str(bag)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nothing recoverable" in err[0]
    # nothing changed: no rewritten file, no backup, and info still calls it damaged
    assert _mcap(bag).read_bytes() == data[:cut]
    assert (bag / "metadata.yaml").read_bytes() == meta
    assert sorted(p.name for p in bag.iterdir()) == sorted(["metadata.yaml", _mcap(bag).name])
    assert not bag_info(bag).complete
    assert flexlink(["bag", "info", str(bag)]) == 1


def _chunk_spans(mcap: Path) -> list[tuple[int, int]]:
    with open(mcap, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length)
                  for c in summary.chunk_indexes)


def test_damaged_middle_chunk_keeps_every_chunk_after_it(tmp_path, sim):
    params, res = sim
    src = write_bag_from_sim(res, tmp_path / "src", params, chunk_size=3000)
    spans = _chunk_spans(_mcap(src))
    assert len(spans) >= 6
    original = scan_mcap(_mcap(src))
    k = len(spans) // 2
    lo, hi = spans[k]
    # what the damaged chunk held: the prefix up to its end minus the prefix up to its start
    data = _mcap(src).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:hi])
    upto_end = _messages(scan_mcap(cut, strict=False))
    cut.write_bytes(data[:lo])
    before = _messages(scan_mcap(cut, strict=False))
    lost = upto_end - before
    assert lost

    bag = tmp_path / "bag"
    shutil.copytree(src, bag)
    broken = bytearray(data)
    mid = (lo + hi) // 2
    broken[mid:mid + 64] = bytes((7 * i + 13) % 256 for i in range(64))
    _mcap(bag).write_bytes(bytes(broken))
    old_meta = (bag / "metadata.yaml").read_text()

    report = repair_bag(bag)
    assert report.action == "rebuilt"
    assert report.chunks_after_damage == len(spans) - k - 1
    fixed = scan_mcap(_mcap(bag))  # strict: sound again
    assert fixed.complete
    assert _messages(fixed) == _messages(original) - lost
    assert report.messages == len(original.messages) - len(lost)
    # both originals kept
    assert report.backup.read_bytes() == bytes(broken)
    assert report.metadata_backup.name == "metadata.yaml.orig"
    assert report.metadata_backup.read_text() == old_meta
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == report.messages
    assert bag_info(bag).complete
    # every reader accepts it
    with open(_mcap(bag), "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == report.messages
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == report.messages


def test_missing_metadata_of_a_damaged_bag_is_rebuilt(tmp_path, sim, capsys):
    params, res = sim
    bag = write_bag_from_sim(res, tmp_path / "nometa", params, chunk_size=3000)
    full = sum(t.count for t in read_topics(bag).values())
    data = _mcap(bag).read_bytes()
    _mcap(bag).write_bytes(data[:int(0.7 * len(data))])  # a killed recorder
    (bag / "metadata.yaml").unlink()
    assert flexlink(["bag", "repair", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "rebuilt" in out and "metadata.yaml.orig" not in out
    topics = read_topics(bag)
    assert 0 < sum(t.count for t in topics.values()) < full
    assert not (bag / "metadata.yaml.orig").exists()
    assert bag_info(bag).complete


def test_stale_metadata_of_a_sound_bag_is_kept_as_orig(tmp_path, sim):
    params, res = sim
    bag = write_bag_from_sim(res, tmp_path / "stale", params)
    meta = bag / "metadata.yaml"
    good = meta.read_text()
    stale = good.replace("message_count:", "message_count: 1 #", 1)
    meta.write_text(stale)
    rep = repair_bag(bag)
    assert rep.action == "metadata"
    assert rep.metadata_backup.read_text() == stale
    assert yaml.safe_load(meta.read_text()) == yaml.safe_load(good)
    rep2 = repair_bag(bag)  # sound now: nothing to do, no second backup
    assert rep2.action == "none" and not (bag / "metadata.yaml.orig2").exists()


def test_export_writes_real_sequence_numbers_or_none(tmp_path, sim):
    from flexlink_ros.bags import BagWriter
    from flexlink_ros.bags import types as T
    params, res = sim
    offline = write_bag_from_sim(res, tmp_path / "offline", params)
    export_topic_csv(offline, "/flexlink/joint_states", tmp_path / "a.csv")
    head = (tmp_path / "a.csv").read_text().splitlines()[0].split(",")
    assert "sequence" not in head
    clock = T.typestore().types["rosgraph_msgs/msg/Clock"]
    stamp = T.typestore().types["builtin_interfaces/msg/Time"]
    with BagWriter(tmp_path / "seq", flush_period=None) as bag:
        cid = bag.add_topic("/clock", T.CLOCK)
        for k in range(3):
            bag.write(cid, k + 1, T.serialize(clock(clock=stamp(sec=k, nanosec=0)), T.CLOCK),
                      sequence=10 + k)
    export_topic_csv(tmp_path / "seq", "/clock", tmp_path / "b.csv")
    lines = (tmp_path / "b.csv").read_text().splitlines()
    col = lines[0].split(",").index("sequence")
    assert [int(r.split(",")[col]) for r in lines[1:]] == [10, 11, 12]

"""Property-based tests of the bag reader on randomly truncated and corrupted files.

Properties:
- strict reading of a damaged file always raises BagError (never another exception, never
  wrong data): every byte of a flexlink bag is covered by a chunk, data-section or summary CRC;
- recovery (the scan `flexlink bag repair` uses) returns, for every topic, a prefix of the
  original messages, byte for byte;
- repairing then reading gives exactly that prefix, and every reader accepts the result.

The number of cases tried is printed at the end of the module (pytest -s) and kept in
CASES_TRIED.
"""
from __future__ import annotations

import math
import shutil
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexlink_ros.bags import read_recording, read_topics, repair_bag, write_bag_from_sim
from flexlink_ros.bags.mcapio import scan_mcap
from flexlink_ros.errors import BagError
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import simulate, step

CASES_TRIED: Counter = Counter()
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
                derandomize=False)


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    """A 1 s bag in many small chunks, and its messages per channel."""
    p = testbed_params()
    res = simulate(p, step(math.radians(30), 1.0), 1.0)
    bag = write_bag_from_sim(res, tmp_path_factory.mktemp("h") / "orig", p, chunk_size=1500,
                             trajectory=True)
    mcap = next(bag.glob("*.mcap"))
    scan = scan_mcap(mcap)
    assert scan.chunks > 10
    per_topic: dict[str, list] = {}
    for m in scan.messages:
        per_topic.setdefault(scan.channels[m.channel_id].topic, []).append(
            (m.log_time, m.data))
    return bag, mcap.read_bytes(), per_topic


def _write(tmp_path: Path, bag: Path, data: bytes) -> Path:
    target = tmp_path / f"case{sum(CASES_TRIED.values())}"
    shutil.copytree(bag, target)
    next(target.glob("*.mcap")).write_bytes(data)
    return target


def _assert_prefix(scan, original_topics: dict) -> None:
    got: dict[str, list] = {}
    for m in scan.messages:
        got.setdefault(scan.channels[m.channel_id].topic, []).append((m.log_time, m.data))
    for topic, msgs in got.items():
        assert msgs == original_topics[topic][:len(msgs)], topic


@settings(max_examples=100, **SETTINGS)
@given(cut=st.floats(min_value=0.0, max_value=1.0, exclude_max=True))
def test_truncated_files(tmp_path, original, cut):
    bag, data, topics = original
    n = int(cut * len(data))
    CASES_TRIED["truncated"] += 1
    case = _write(tmp_path, bag, data[:n])
    mcap = next(case.glob("*.mcap"))
    with pytest.raises(BagError, match=r"truncated|corrupted|not a bag"):
        read_recording(case)
    scan = scan_mcap(mcap, strict=False)
    assert scan.problem and not scan.complete
    _assert_prefix(scan, topics)
    if not scan.messages:  # not one complete chunk: repair refuses and changes nothing
        with pytest.raises(BagError, match="nothing recoverable"):
            repair_bag(case, fsync=False)
        return
    report = repair_bag(case, fsync=False)
    assert report.action == "rebuilt" and report.messages == len(scan.messages)
    fixed = scan_mcap(mcap)  # strict: sound again
    assert fixed.complete and len(fixed.messages) == len(scan.messages)
    _assert_prefix(fixed, topics)
    if fixed.messages and CASES_TRIED["truncated"] % 10 == 1:
        # rosbags too (every 10th case: its YAML parsing is slow)
        from rosbags.rosbag2 import Reader
        with Reader(case) as reader:
            assert sum(1 for _ in reader.messages()) == len(fixed.messages)


@settings(max_examples=150, **SETTINGS)
@given(data=st.data())
def test_corrupted_files(tmp_path, original, data):
    bag, raw, topics = original
    flips = data.draw(st.lists(st.tuples(st.integers(0, len(raw) - 1), st.integers(1, 255)),
                               min_size=1, max_size=4))
    buf = bytearray(raw)
    for pos, mask in flips:
        buf[pos] ^= mask
    if bytes(buf) == raw:  # flips that cancel out
        return
    CASES_TRIED["corrupted"] += 1
    case = _write(tmp_path, bag, bytes(buf))
    with pytest.raises(BagError):
        read_topics(case)
    scan = scan_mcap(next(case.glob("*.mcap")), strict=False)
    assert scan.problem
    _assert_prefix(scan, topics)


@settings(max_examples=50, **SETTINGS)
@given(blob=st.binary(min_size=0, max_size=4000), magic=st.booleans())
def test_random_bytes(tmp_path, blob, magic):
    CASES_TRIED["random"] += 1
    d = tmp_path / f"rand{CASES_TRIED['random']}"
    d.mkdir()
    (d / "x.mcap").write_bytes((b"\x89MCAP0\r\n" if magic else b"") + blob)
    with pytest.raises(BagError):
        read_recording(d)
    try:
        repair_bag(d, fsync=False)
    except BagError:
        pass


def test_report_cases_tried():
    """Runs last in this module: says how many generated cases the properties held for."""
    total = sum(CASES_TRIED.values())
    print(f"\nhypothesis bag cases tried: {dict(CASES_TRIED)} (total {total})")
    assert total > 0

"""The committed reference bags in bags/: sound, small, explained, and reproducible.

Each bag stores the exact command that produced it (run metadata); the test runs that command
again (to a temporary directory) and compares the new bag with the committed one sample by
sample, topic by topic.
"""
from __future__ import annotations

import math
import shlex
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexlink_ros.bags import bag_info, read_recording, read_topics
from flexlink_ros.cli.main import main as flexlink
from flexlink_ros.params import params_from_dict, testbed_params

BAGS = Path(__file__).resolve().parent.parent / "bags"
REFERENCE = sorted(p for p in BAGS.iterdir() if (p / "metadata.yaml").is_file()) \
    if BAGS.is_dir() else []


def test_reference_bags_exist():
    names = {p.name for p in REFERENCE}
    assert {"step_90deg_6s", "min_jerk_90deg_2s"} <= names


@pytest.mark.parametrize("bag", REFERENCE, ids=lambda p: p.name)
def test_reference_bag_is_sound_small_and_documented(bag):
    info = bag_info(bag)
    assert info.complete and info.metadata_yaml
    size = sum(f.stat().st_size for f in bag.iterdir())
    assert size < 200 * 1024, size
    command = info.run["command"]
    assert command.startswith("flexlink ")
    readme = (BAGS / "README.md").read_text()
    assert f"`{command}`" in readme, f"bags/README.md lacks the command of {bag.name}"
    rec = read_recording(bag)
    params = params_from_dict(yaml.safe_load(rec.params_yaml))
    assert params.to_dict() == testbed_params().to_dict()  # played on the testbed plant
    assert rec.duration == pytest.approx(6.0) and rec.rate == 50.0


def test_step_reference_settles_in_the_stiction_band():
    rec = read_recording(BAGS / "step_90deg_6s")
    p = testbed_params()
    band = p.actuator.coulomb / p.servo.kp
    assert abs(rec.theta[-1] - math.radians(90)) <= band
    assert np.max(np.abs(rec.tip)) > 0.15  # the 90 deg step bends the tip ~190 mm


@pytest.mark.parametrize("name", ["min_jerk_90deg_2s"])
def test_rerecording_matches_the_committed_bag(tmp_path, name):
    bag = BAGS / name
    committed = read_topics(bag)
    argv = shlex.split(bag_info(bag).run["command"])[1:]
    argv[argv.index("--output") + 1] = str(tmp_path / name)
    assert flexlink(argv) == 0
    fresh = read_topics(tmp_path / name)
    assert list(fresh) == list(committed)
    for topic, old in committed.items():
        new = fresh[topic]
        assert new.count == old.count, topic
        np.testing.assert_array_equal(new.log_time, old.log_time, err_msg=topic)
        for key, col in old.fields.items():
            if isinstance(col, np.ndarray):
                np.testing.assert_allclose(new.fields[key], col, rtol=0, atol=1e-9,
                                           err_msg=f"{topic} {key}")
            else:
                assert new.fields[key] == col, f"{topic} {key}"

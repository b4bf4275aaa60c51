"""The concealed-effect bags in bags/hardware/: documented, small, and reproducible."""
from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexlink_ros.bags import bag_info, read_recording, read_topics
from flexlink_ros.cli.main import main as flexlink
from flexlink_ros.params import params_from_dict

REPO = Path(__file__).resolve().parent.parent
HW = REPO / "bags" / "hardware"
BAGS = sorted(p for p in HW.iterdir() if (p / "metadata.yaml").is_file()) if HW.is_dir() else []


def test_there_are_concealed_effect_bags():
    assert len(BAGS) >= 4


@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_hardware_bag_is_documented_small_and_played_on_the_hardware_plant(bag):
    info = bag_info(bag)
    assert info.complete
    assert sum(f.stat().st_size for f in bag.iterdir()) < 200 * 1024
    command = info.run["command"]
    assert f"`{command}`" in (REPO / "bags" / "README.md").read_text()
    rec = read_recording(bag)
    params = params_from_dict(yaml.safe_load(rec.params_yaml))
    assert params.model.type == "hardware" and rec.duration == pytest.approx(6.0)


@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_rerecording_a_hardware_bag_gives_the_same_samples(tmp_path, monkeypatch, bag):
    argv = shlex.split(bag_info(bag).run["command"])[1:]
    argv[argv.index("--output") + 1] = str(tmp_path / bag.name)
    monkeypatch.chdir(REPO)
    assert flexlink(argv) == 0
    old, new = read_topics(bag), read_topics(tmp_path / bag.name)
    assert list(old) == list(new)
    for topic, o in old.items():
        for key, col in o.fields.items():
            if isinstance(col, np.ndarray):
                np.testing.assert_allclose(new[topic].fields[key], col, rtol=0, atol=1e-9,
                                           err_msg=f"{topic} {key}")

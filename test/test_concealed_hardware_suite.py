"""The concealed hardware suite's design (cheap checks; the suite itself is a benchmark)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from conftest import load_benchmark

ROOT = Path(__file__).resolve().parent.parent


def _suite():
    return load_benchmark("concealed_hardware_suite")


def test_cases_cover_the_brief():
    s = _suite()
    from flexlink_ros.diagnosis import CANDIDATE_NAMES
    cases = [c for seed in (1, 2, 3) for c in s.build_cases(seed)]
    kinds = [c["kind"] for c in cases]
    assert len(cases) >= 45 and kinds.count("clean") >= 10
    named = {e for c in cases for alt in c["accepted"] for e in alt}
    assert named == set(CANDIDATE_NAMES)          # every library effect appears
    assert all(c["accepted"][0] == c["expected"] for c in cases)
    assert any(len(c["expected"]) == 2 for c in cases)
    ool = {c["label"].split(": ")[1] for c in cases if c["kind"] == "out_of_library"}
    assert len(ool) >= 6
    assert any(c["mistuned"] for c in cases) and any(not c["mistuned"] for c in cases)
    assert len({c["label"] for c in cases}) == len(cases)


def test_recordings_come_from_the_hardware_plant():
    s = _suite()
    case = next(c for c in s.build_cases(1) if c["kind"] == "clean")
    case["label_seed"] = 1
    recs = s.make_recordings(case, duration=1.0)
    assert [r.name for r in recs] == ["step90", "slew90_2s", "minjerk45"]
    assert all(r.meta.get("plant") == "hardware" and len(r) == 51 for r in recs)


def test_bad_options_are_one_line_errors(capsys):
    s = _suite()
    assert s.main(["--seeds", "x"]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert s.main(["--workers", "0"]) == 2
    if importlib.util.find_spec("dask") is None or importlib.util.find_spec("dask.distributed") is None:
        with pytest.raises(SystemExit) as exc:
            s.main(["--only", "clean-0", "--seeds", "1", "--scheduler", "tcp://127.0.0.1:1"])
        assert exc.value.code == 2
        assert "dask" in capsys.readouterr().err


def test_the_second_mode_case_conceals_the_first_modes_shape_too():
    """Its hardware has clamped-free modes (the clean one eq. 3's polynomial): both are truth."""
    s = _suite()
    cases = [c for seed in (1, 2, 3) for c in s.build_cases(seed)]
    sm = [c for c in cases if c["label"].endswith(" second_mode")]
    assert sm and all(c["expected"] == ["mode_shape", "second_mode"] for c in sm)
    assert all(c["hardware"]["hardware.mode_shape"] == "clamped_free" for c in sm)
    others = [c for c in cases if c not in sm]
    assert all(c["hardware"]["hardware.mode_shape"] == "polynomial" for c in others)
    assert not any("mode_shape" in c["expected"] for c in others)
    assert s.ROTATED == tuple(e for e in s.LIBRARY if e != "mode_shape") and len(s.ROTATED) == 12

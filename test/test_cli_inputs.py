"""Bad command-line input: one line naming the option or file, exit code 2, before any work.

Also the help texts users read (defaults shown, every option explained) and where commands
write by default (never into the repository or beside the recording).
"""
from __future__ import annotations

import math
import os

import pytest

from flexlink_ros.cli.main import build_parser
from flexlink_ros.cli.main import main as flexlink


@pytest.fixture
def random_bytes_file(tmp_path):
    path = tmp_path / "random.yaml"
    path.write_bytes(bytes((37 * i * i + 11 * i + 0x80) % 256 for i in range(400)))
    return path


def _one_line_error(capsys, *needles: str) -> str:
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err and "Warning" not in captured.err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


CASES = [
    (["simulate", "--command", "min_jerk", "--tf", "-1"], ("--tf -1", "> 0")),
    (["simulate", "--command", "min_jerk", "--tf", "0"], ("--tf 0", "> 0")),
    (["simulate", "--command", "min_jerk", "--tf", "9", "--duration", "6"], ("--tf 9",)),
    (["simulate", "--target-deg", "1000"], ("--target-deg 1000", "+-180 deg")),
    (["simulate", "--duration", "nan"], ("--duration nan",)),
    (["optimize", "--target-deg", "1000"], ("--target-deg 1000", "+-180 deg")),
    (["optimize", "--model", "second_order", "--target-deg", "0"], ("--target-deg 0",)),
    (["optimize", "--tf", "0"], ("--tf 0",)),
    (["optimize", "--tf", "1.01"], ("--tf 1.01", "servo periods")),
    (["optimize", "--intervals", "0"], ("--intervals 0",)),
    (["shape", "--target-deg", "1000"], ("--target-deg 1000",)),
]


@pytest.mark.parametrize("argv,needles", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_option_is_one_line_and_exit_2(argv, needles, capsys):
    assert flexlink(argv) == 2
    _one_line_error(capsys, *needles)
    assert capsys.readouterr().out == ""  # nothing ran


@pytest.mark.parametrize("command", [["simulate"], ["optimize"], ["bag", "simulate", "--output",
                                                                  "never_written"]])
def test_params_file_of_random_bytes(command, random_bytes_file, capsys, tmp_path,
                                     monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert flexlink(command + ["--params", str(random_bytes_file)]) == 2
    _one_line_error(capsys, str(random_bytes_file), "not a text file")
    assert not (tmp_path / "never_written").exists()


@pytest.mark.parametrize("argv,needles", [
    (["--tf", "0"], ("--tf 0",)),
    (["--tf", "-1"], ("--tf -1",)),
    (["--intervals", "0"], ("--intervals 0",)),
    (["--intervals", "500"], ("--intervals 500",)),
    (["--target-deg", "1000"], ("--target-deg 1000",)),
    (["--noise-tip", "-1"], ("--noise-tip -1",)),
    (["--domain-id", "0"], ("--domain-id 0",)),
    (["--params", "RANDOM"], ("not a text file",)),
])
def test_demo_checks_its_options_before_any_work(argv, needles, tmp_path, capsys,
                                                 random_bytes_file):
    out = tmp_path / "demo"
    argv = [str(random_bytes_file) if a == "RANDOM" else a for a in argv]
    assert flexlink(["demo", "--out", str(out)] + argv) == 2
    _one_line_error(capsys, *needles)
    assert not out.exists()  # not even the output folder: nothing started


def test_demo_refuses_a_folder_that_is_not_its_own(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert flexlink(["demo", "--out", str(out)]) == 2
    _one_line_error(capsys, "--out", "not the output of an earlier main job")
    assert (out / "thesis.tex").read_text() == "precious"
    assert sorted(os.listdir(tmp_path)) == ["mine"]


def test_prepare_output_replaces_only_its_own_previous_run(tmp_path):
    from flexlink_ros.errors import ParameterError
    from flexlink_ros.workflow.main_job import OUTPUT_MARKER, prepare_output
    out = tmp_path / "demo"
    assert prepare_output(out) is None and (out / OUTPUT_MARKER).is_file()
    (out / "report.html").write_text("run 1")
    prev = prepare_output(out)  # second run: the first moves aside
    assert prev == tmp_path / "demo.previous"
    assert (prev / "report.html").read_text() == "run 1"
    assert sorted(os.listdir(out)) == [OUTPUT_MARKER]
    (out / "report.html").write_text("run 2")
    prepare_output(out)  # third run: run 1 goes, run 2 is the previous one
    assert (prev / "report.html").read_text() == "run 2"
    # a "previous" folder that is not ours is never removed
    shutil_prev = tmp_path / "demo.previous"
    (shutil_prev / OUTPUT_MARKER).unlink()
    with pytest.raises(ParameterError, match="not an earlier main job's output"):
        prepare_output(out)
    assert (shutil_prev / "report.html").read_text() == "run 2"


def _subparser(*names):
    parser = build_parser()
    for name in names:
        action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        parser = action.choices[name]
    return parser


def test_simulate_help_shows_defaults():
    text = " ".join(_subparser("simulate").format_help().split())
    for default in ("(default step)", "(default 90)", "(default 2)", "(default 6)"):
        assert default in text, text


def test_every_iterate_and_simulate_option_has_help():
    for names in (("iterate",), ("simulate",), ("optimize",), ("demo",)):
        parser = _subparser(*names)
        for action in parser._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"{' '.join(names)} {action.option_strings[0]} has no help"


def test_optimize_reports_the_residual_tip_not_a_hub_settle_time(capsys):
    assert flexlink(["optimize", "--model", "second_order"]) == 0
    out = capsys.readouterr().out
    assert "settle" not in out
    assert "residual after tf: tip" in out


def test_shape_compare_shows_progress_and_no_nan(capsys):
    assert flexlink(["shape", "--compare", "--errors=-0.1,0,0.1"]) == 0
    captured = capsys.readouterr()
    assert "design 1/" in captured.err and "insensitivity" in captured.err
    assert "nan" not in captured.out and "-0 %" not in captured.out
    assert "| 0 % |" in captured.out


def test_replay_writes_under_the_current_directory_by_default(tmp_path, monkeypatch, capsys):
    from flexlink_ros.bags import write_bag_from_sim
    from flexlink_ros.params import testbed_params
    from flexlink_ros.simulation import simulate, step
    p = testbed_params()
    recorded = tmp_path / "lab" / "bags" / "run1"
    write_bag_from_sim(simulate(p, step(math.radians(20), 1.0), 1.0), recorded, p)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert flexlink(["replay", str(recorded)]) == 0
    made = list((work / "out" / "replay").iterdir())
    assert len(made) == 1 and made[0].name.startswith("run1_replay_")
    assert sorted(os.listdir(recorded.parent)) == ["run1"]  # nothing beside the recording

"""The committed reference bags in bags/: sound, small, explained, and reproducible.

Each bag stores the exact command that produced it (run metadata); the test runs that command
again (to a temporary directory, from the repository root: its paths are relative to it) and
compares the new bag with the committed one sample by sample, topic by topic. The optimized
designs the bags play (bags/designs/*.json) store their `flexlink optimize` command the same
way and are re-optimized and compared too.
"""
from __future__ import annotations

import json
import math
import shlex
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexlink_ros.bags import bag_info, read_recording, read_topics
from flexlink_ros.cli.main import build_parser
from flexlink_ros.cli.main import main as flexlink
from flexlink_ros.cli.optimize import optimize_command_line
from flexlink_ros.params import params_from_dict, testbed_params

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / "bags"
REFERENCE = sorted(p for p in BAGS.iterdir() if (p / "metadata.yaml").is_file()) \
    if BAGS.is_dir() else []
DESIGNS = sorted((BAGS / "designs").glob("*.json")) if BAGS.is_dir() else []
NAMES = ("step_90deg_6s", "min_jerk_90deg_2s", "second_order_90deg_2s",
         "high_fidelity_90deg_2s")
TF = 2.0  # s: move time of the three slews (min-jerk and both designs)


def test_reference_bags_exist():
    assert {p.name for p in REFERENCE} >= set(NAMES)
    assert {p.stem for p in DESIGNS} >= {"second_order_90deg_2s", "high_fidelity_90deg_2s"}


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


def _with_output(command: str, option: str, path: Path) -> list[str]:
    """argv of a stored `flexlink ...` command with its output option sent to path."""
    argv = shlex.split(command)[1:]
    argv[argv.index(option) + 1] = str(path)
    return argv


@pytest.mark.parametrize("bag", REFERENCE, ids=lambda p: p.name)
def test_rerecording_matches_the_committed_bag(tmp_path, monkeypatch, bag):
    committed = read_topics(bag)
    argv = _with_output(bag_info(bag).run["command"], "--output", tmp_path / bag.name)
    monkeypatch.chdir(REPO)  # the stored command's paths (--trajectory-file ...) are relative
    assert flexlink(argv) == 0
    fresh = read_topics(tmp_path / bag.name)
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


@pytest.mark.parametrize("design", DESIGNS, ids=lambda p: p.stem)
def test_design_file_is_what_its_optimize_command_gives(tmp_path, monkeypatch, capsys, design):
    committed = json.loads(design.read_text())
    command = committed["command"]
    assert f"`{command}`" in (BAGS / "README.md").read_text(), \
        f"bags/README.md lacks the command of {design.name}"
    assert f"--json bags/designs/{design.name}" in command
    assert "--params" not in command  # designed on the testbed parameters, like the bags
    monkeypatch.chdir(REPO)
    assert flexlink(_with_output(command, "--json", tmp_path / design.name)) == 0
    fresh = json.loads((tmp_path / design.name).read_text())
    assert fresh["success"] and fresh["model"] == committed["model"]
    assert fresh["t"] == committed["t"]
    # On one machine the solve repeats bit for bit. Elsewhere BLAS rounding may differ:
    # perturbing the inputs by 1e-14 moves theta_c by ~1e-15 rad, and SLSQP stopping one or
    # two iterations early (ftol 1e-10 instead of 1e-12) moves it by 2e-9 rad; 1e-7 rad
    # allows for that and still catches any real change of the design.
    np.testing.assert_allclose(fresh["theta_c"], committed["theta_c"], rtol=0, atol=1e-7,
                               err_msg=design.name)
    assert "on the plant" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["second_order_90deg_2s", "high_fidelity_90deg_2s"])
def test_design_bags_play_their_design_file(name):
    design = json.loads((BAGS / "designs" / f"{name}.json").read_text())
    rec = read_recording(BAGS / name)
    assert design["tf_s"] == TF and design["target_rad"] == pytest.approx(math.radians(90))
    n = len(design["theta_c"])
    np.testing.assert_array_equal(rec.theta_c[:n], design["theta_c"])
    assert np.all(rec.theta_c[n:] == design["theta_c"][-1])  # held after tf


def _figures(name: str) -> dict:
    """What a bag shows: final hub error (rad), peak tip (m), residual tip after TF (m)."""
    rec = read_recording(BAGS / name)
    after = rec.t >= TF - 1e-9
    return {"final_error": float(math.radians(90) - rec.theta[-1]),
            "peak_tip": float(np.max(np.abs(rec.tip))),
            "residual_tip": float(np.max(np.abs(rec.tip[after])))}


def test_the_high_fidelity_design_leaves_the_least_vibration():
    """The paper's point, measured on the bags (max |tip| over [2 s, 6 s], ideal sensors)."""
    f = {name: _figures(name) for name in NAMES}
    text = ", ".join(f"{n}: residual tip {v['residual_tip'] * 1e3:.3f} mm, final error "
                     f"{math.degrees(v['final_error']):+.3f} deg" for n, v in f.items())
    res = [f[n]["residual_tip"] for n in NAMES]
    # each command in the order of the README leaves less ringing than the one before
    assert res == sorted(res, reverse=True), text
    so, hf = f["second_order_90deg_2s"], f["high_fidelity_90deg_2s"]
    assert hf["residual_tip"] < so["residual_tip"] / 10, text
    # the second-order model knows no friction: its design stops short of the target; the
    # high-fidelity design lands closer, inside the stiction band
    p = testbed_params()
    band = p.actuator.coulomb / p.servo.kp
    assert so["final_error"] > 0 and abs(hf["final_error"]) < abs(so["final_error"]), text
    assert abs(hf["final_error"]) < band / 10, text


def test_simulate_plays_a_csv_trajectory_file_and_records_its_path(tmp_path, monkeypatch,
                                                                   capsys):
    # 1 s ramp to 0.3 rad, 20 samples (not on the 50 Hz grid: resampled), then held
    t = np.linspace(0.0, 1.0, 20)
    (tmp_path / "ramp.csv").write_text("t,theta_c\n" + "".join(
        f"{float(a)!r},{0.3 * float(a)!r}\n" for a in t))
    monkeypatch.chdir(tmp_path)
    assert flexlink(["bag", "simulate", "--trajectory-file", "ramp.csv", "--duration", "2",
                     "--output", "out"]) == 0
    rec = read_recording(tmp_path / "out")
    assert rec.meta["run"]["command"] == (
        "flexlink bag simulate --trajectory-file ramp.csv --duration 2 --output out")
    np.testing.assert_allclose(rec.theta_c[:51], 0.3 * rec.t[:51], rtol=0, atol=1e-12)
    assert np.all(rec.theta_c[51:] == 0.3) and rec.duration == pytest.approx(2.0)
    out = capsys.readouterr().out
    err_deg = float(out.split("final error ")[1].split()[0])  # against the file's 0.3 rad
    assert err_deg == pytest.approx(math.degrees(0.3 - rec.theta[-1]), abs=1e-3)


@pytest.mark.parametrize("argv, message", [
    (["--trajectory-file", "{dir}/missing.json"], "{dir}/missing.json: trajectory file not found"),
    (["--trajectory-file", "{dir}/bad.json"], "{dir}/bad.json: not valid JSON"),
    (["--trajectory-file", "{dir}/ramp.json", "--command", "step"],
     "{dir}/ramp.json: --command cannot be combined with --trajectory-file"),
    (["--trajectory-file", "{dir}/ramp.json", "--target-deg", "45"],
     "--target-deg cannot be combined with --trajectory-file"),
    (["--trajectory-file", "{dir}/ramp.json", "--duration", "0.5"],
     "{dir}/ramp.json: the trajectory lasts 1 s, longer than --duration 0.5 s"),
])
def test_simulate_trajectory_file_errors_are_one_line_naming_the_file(tmp_path, capsys, argv,
                                                                      message):
    (tmp_path / "bad.json").write_text('{"t": [0, 1], ')
    (tmp_path / "ramp.json").write_text(json.dumps({"t": [0.0, 1.0], "theta_c": [0.0, 0.3]}))
    argv = [a.format(dir=tmp_path) for a in argv]
    assert flexlink(["bag", "simulate", *argv, "--output", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message.format(dir=tmp_path) in err, err
    assert not (tmp_path / "out").exists()


def _parse(argv: list[str]) -> dict:
    d = vars(build_parser().parse_args(argv))
    d.pop("func")
    return d


def test_optimize_command_line_reproduces_every_option():
    defaults = _parse(["optimize"])
    assert optimize_command_line(build_parser().parse_args(["optimize", "--json", "o.json"])) \
        == "flexlink optimize --model high_fidelity --target-deg 90 --tf 2 --intervals 20 " \
        "--json o.json"
    argv = ["optimize", "--params", "my params.yaml", "--model", "second_order",
            "--target-deg", "-45.5", "--tf", "1.23456789", "--intervals", "7",
            "--terminal-weight", "6", "--stage1-weights", "1,2,3", "--effort-weight", "0.25",
            "--stage2-terminal-weight", "11", "--torque-limit", "0.3",
            "--friction-smoothing", "0.004", "--substeps", "3", "--max-iterations", "77",
            "--window", "3.5", "--robust-frequency", "0.1", "--robust-weight", "3",
            "--robust-coulomb", "0.2", "--robust-tip-mass", "0.1", "--robust-inertia", "0.05",
            "--robust-from", "fit.json", "--robust-torque-ratio", "1.5",
            "--finite-differences", "--json", "o.json", "--series"]
    given = _parse(argv)
    # the argv above sets every option away from its default (a new option must be added)
    assert [k for k in given if given[k] == defaults[k]] == ["subcommand"]
    command = optimize_command_line(build_parser().parse_args(argv))
    assert _parse(shlex.split(command)[1:]) == given, command

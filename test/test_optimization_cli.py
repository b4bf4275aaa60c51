"""`flexlink optimize` and `flexlink shape`: JSON form, human summary, one-line errors."""
from __future__ import annotations

import json
import math

import pytest

from flexlink_ros.cli.main import main
from flexlink_ros.params import default_params_path

REQUIRED = {"model", "t", "theta_c", "u", "cost", "constraint_residuals", "iterations",
            "solve_time_s", "playback"}
PLAYBACK = {"final_error_rad", "overshoot_rad", "peak_torque_nm", "residual_tip_max_m",
            "residual_hub_max_rad"}


@pytest.mark.parametrize("model", ["second_order", "high_fidelity"])
def test_optimize_writes_the_player_command_and_the_figures(tmp_path, capsys, model):
    out = tmp_path / "out.json"
    rc = main(["optimize", "--model", model, "--params", str(default_params_path()),
               "--target-deg", "90", "--tf", "2.0", "--intervals", "20", "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert REQUIRED <= set(d) and PLAYBACK <= set(d["playback"])
    assert d["model"] == model and d["success"] is True
    assert len(d["t"]) == len(d["theta_c"]) == len(d["theta_c_dot"]) == 101
    assert d["t"][1] == pytest.approx(0.02) and d["t"][-1] == pytest.approx(2.0)
    assert d["theta_c"][-1] == pytest.approx(math.pi / 2, abs=1e-12)
    assert len(d["u"]) == 20
    assert max(abs(v) for v in d["constraint_residuals"].values()) < 1e-8
    text = capsys.readouterr().out
    assert "final error" in text and "residual" in text and "SLSQP iterations" in text


def test_optimize_reports_bad_input_in_one_line_with_exit_code_2(tmp_path, capsys):
    assert main(["optimize", "--target-deg", "573"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "target" in err
    assert main(["optimize", "--stage1-weights", "1,2"]) == 2
    assert "--stage1-weights" in capsys.readouterr().err
    assert main(["optimize", "--params", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in capsys.readouterr().err


def test_infeasible_optimize_writes_no_trajectory(tmp_path, capsys):
    out = tmp_path / "fail.json"
    rc = main(["optimize", "--tf", "0.5", "--torque-limit", "0.3", "--json", str(out)])
    assert rc == 2
    assert "torque" in capsys.readouterr().err
    d = json.loads(out.read_text())
    assert d["success"] is False and "theta_c" not in d and "t" not in d
    assert "torque" in d["message"]


@pytest.mark.parametrize("shaper", ["step", "min_jerk", "zv", "zvd", "ei"])
def test_shape_gives_baselines_in_the_same_form(tmp_path, capsys, shaper):
    out = tmp_path / "b.json"
    assert main(["shape", "--shaper", shaper, "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert REQUIRED <= set(d) and PLAYBACK <= set(d["playback"])
    assert d["model"] == shaper and len(d["t"]) == len(d["theta_c"])
    assert d["theta_c"][-1] == pytest.approx(math.pi / 2)
    if shaper in ("zv", "zvd", "ei"):
        assert "impulses at" in capsys.readouterr().out


def test_shape_insensitivity_and_given_mode(tmp_path):
    out = tmp_path / "zv.json"
    assert main(["shape", "--shaper", "zv", "--frequency", "12.5", "--damping", "0.03",
                 "--insensitivity", "--errors=-0.1:0.1:0.1", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["insensitivity"]["errors"] == pytest.approx([-0.1, 0.0, 0.1])
    assert len(d["insensitivity"]["residual_tip_max_m"]) == 3
    assert main(["shape", "--errors", "abc"]) == 2
    assert main(["shape", "--png", str(tmp_path / "x.png")]) == 2


def test_shape_compare_writes_the_table_and_the_figure(tmp_path, capsys):
    table, png = tmp_path / "table.json", tmp_path / "cmp.png"
    assert main(["shape", "--compare", "--errors=-0.2:0.2:0.2", "--json", str(table),
                 "--png", str(png)]) == 0
    d = json.loads(table.read_text())
    names = [r["design"] for r in d["table"]]
    assert names == ["step", "min_jerk", "zv", "zvd", "ei", "ei2", "si", "second_order",
                     "high_fidelity"]
    rows = {r["design"]: r for r in d["table"]}
    assert abs(rows["high_fidelity"]["final_error_deg"]) < 0.91
    assert rows["high_fidelity"]["residual_tip_mm"] < rows["second_order"]["residual_tip_mm"]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert "| high_fidelity |" in capsys.readouterr().out

"""The main job (flexlink demo) end to end through the ROS graph, in its short mode."""
from __future__ import annotations

import json
import math
import sys

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_main_job_runs_every_step_and_reports_it(tmp_path, spawn, ros_env, ros_domain_id):
    out = tmp_path / "demo"
    proc = spawn([sys.executable, "-m", "flexlink_ros.cli.main", "demo", "--quick", "--out",
                  str(out), "--domain-id", str(ros_domain_id)])
    rc = proc.wait(timeout=240)
    assert rc == 0, spawn.output(proc)
    summary = json.loads((out / "summary.json").read_text())
    assert [s["ok"] for s in summary["steps"]] == [True] * 6
    # the paper's figures, recovered through the graph and the bags
    assert summary["step_fit"]["wn"] == pytest.approx(4.147, rel=0.02)
    assert summary["step_fit"]["zeta"] == pytest.approx(0.145, rel=0.05)
    assert summary["diagnosis"]["verdict"] == "missing_physics"
    assert "coulomb_friction" in summary["diagnosis"]["effects"]
    hf, so = summary["high_fidelity_design"], summary["second_order_design"]
    assert abs(hf["final_error_rad"]) <= hf["stiction_band_rad"]
    assert abs(hf["final_error_rad"]) < abs(so["final_error_rad"])
    assert hf["residual_tip_true_m"] < so["residual_tip_true_m"]
    assert len(summary["bags"]) == 3 and all((out / "bags").iterdir())
    html = (out / "report.html").read_text()
    for heading in ("Steps", "The paper's figures vs this run", "2. Step", "3. and 5.",
                    "4. Diagnosis", "5. High-fidelity identification", "Bags"):
        assert heading in html
    for png in ("step.png", "designs.png", "predicted.png"):
        assert (out / png).stat().st_size > 10_000
    assert (out / "diagnosis" / "report.json").is_file()
    assert math.isfinite(summary["wall_time_s"])


def test_main_job_refuses_a_used_output_folder(tmp_path, spawn, ros_domain_id):
    out = tmp_path / "demo"
    (out / "bags" / "old_bag").mkdir(parents=True)
    proc = spawn([sys.executable, "-m", "flexlink_ros.cli.main", "demo", "--out", str(out),
                  "--domain-id", str(ros_domain_id)])
    assert proc.wait(timeout=60) == 2
    assert "not empty" in spawn.output(proc)

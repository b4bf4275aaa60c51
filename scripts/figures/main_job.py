"""Figures of docs/main_job.md: one short main job (`flexlink demo --quick`) and its report.

Runs the main job through the ROS graph into a temporary folder and copies its report figures
to docs/figures/main_job_*.png (and the animation, main_job_slews.gif). Run with the venv
python from the repository root: .venv/bin/python scripts/figures/main_job.py
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FIGURES = ROOT / "docs" / "figures"
COPIES = {"step.png": "main_job_step.png",
          "design_second_order.png": "main_job_second_order.png",
          "design_high_fidelity.png": "main_job_high_fidelity.png",
          "diagnosis.png": "main_job_diagnosis.png",
          "robustness.png": "main_job_robustness.png",
          "predicted.png": "main_job_predicted.png",
          "slews.gif": "main_job_slews.gif"}


def main() -> int:
    env = dict(os.environ)
    env.pop("RMW_IMPLEMENTATION", None)  # the wheels have one RMW; any other value exits 102
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    flexlink = Path(sys.executable).with_name("flexlink")
    with tempfile.TemporaryDirectory(prefix="flexlink-figures-") as tmp:
        env.setdefault("ROS_LOG_DIR", str(Path(tmp) / "ros_log"))
        env.setdefault("AMENT_PREFIX_PATH", str(Path(sys.executable).parents[1]))
        out = Path(tmp) / "demo"
        argv = [str(flexlink) if flexlink.is_file() else sys.executable, *(
            [] if flexlink.is_file() else ["-m", "flexlink_ros.cli.main"]),
            "demo", "--quick", "--out", str(out)]
        done = subprocess.run(argv, env=env, stdin=subprocess.DEVNULL)
        if done.returncode != 0:
            return done.returncode
        FIGURES.mkdir(parents=True, exist_ok=True)
        for src, dst in COPIES.items():
            shutil.copyfile(out / src, FIGURES / dst)
            print(f"wrote docs/figures/{dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

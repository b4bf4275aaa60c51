"""docs/figures/tour.png: the README's figure, the paper's point in one picture.

    .venv/bin/python scripts/figures/tour.py [--out DIR]

A 90 deg slew in 2 s on the calibrated testbed (config/testbed.yaml: stick-slip Coulomb friction,
50 Hz ZOH PD servo), three ways: a minimum-jerk move, the paper's second-order optimized design
and its two-stage high-fidelity design (flexlink_ros.optimization.optimize), each played on the
stick-slip plant for 6 s. Top: how far the hub is from the target, with the stiction band.
Bottom: the tip deflection. Prints the final error and the residual vibration of each.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from flexlink_ros.optimization import SlewProblem, optimize
from flexlink_ros.optimization.results import plant_params
from flexlink_ros.params import load_params
from flexlink_ros.simulation import min_jerk, playback_metrics, simulate

ROOT = Path(__file__).resolve().parents[2]
TARGET, TF, DURATION = math.pi / 2, 2.0, 6.0


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures",
                    help="folder for the PNG")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = load_params(ROOT / "config" / "testbed.yaml")
    plant = plant_params(params)
    problem = SlewProblem(target=TARGET, tf=TF, intervals=20)
    rate = params.servo.rate
    commands = {"minimum-jerk move": min_jerk(TARGET, TF, TF, rate)}
    for model, label in (("second_order", "second-order design"),
                         ("high_fidelity", "high-fidelity design")):
        commands[label] = optimize(params, problem, model, play=False).theta_c
    band = math.degrees(params.actuator.coulomb / params.servo.kp)

    fig, (ax_err, ax_tip) = plt.subplots(2, 1, figsize=(8.0, 6.8), sharex=True)
    for k, (label, theta_c) in enumerate(commands.items()):
        run = simulate(plant, theta_c, DURATION)
        m = playback_metrics(run, TARGET, TF, window=DURATION - TF)
        err = math.degrees(m.final_error_rad)
        tip = 1000 * m.residual_tip_max_m
        print(f"{label}: final error {err:+.3f} deg, residual tip after tf {tip:.2f} mm")
        text = f"{label}: ends {err:+.2f} deg off, tip rings {tip:.1f} mm after tf"
        ax_err.plot(run.t, math.degrees(TARGET) - np.degrees(run.theta), color=f"C{k}",
                    label=text)
        ax_tip.plot(run.t, 1000 * run.tip, color=f"C{k}")
    ax_err.axhspan(-band, band, color="0.9", zorder=0)
    ax_err.text(DURATION - 0.05, -band + 0.05, f"stiction band +-{band:.2f} deg", ha="right",
                va="bottom", fontsize=8)
    ax_err.axhline(0.0, color="k", lw=0.5)
    ax_err.axvline(TF, color="0.5", lw=0.8, ls=":")
    ax_err.set_ylim(-1.5, 3.0)
    ax_err.set_ylabel("target - hub angle, deg")
    ax_err.set_title("90 deg in 2 s on the stick-slip testbed plant", fontsize=10)
    ax_tip.axvline(TF, color="0.5", lw=0.8, ls=":")
    ax_tip.axhline(0.0, color="k", lw=0.5)
    ax_tip.set_ylabel("tip deflection, mm")
    ax_tip.set_xlabel("t, s (dotted: end of the move, tf)")
    fig.legend(*ax_err.get_legend_handles_labels(), loc="upper center", fontsize=8.5,
               frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.89))
    path = args.out / "tour.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

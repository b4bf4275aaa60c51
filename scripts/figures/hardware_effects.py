"""Figures of docs/hardware_plant.md: each physical effect of the hardware plant against the nominal
model (today's plant, config/testbed.yaml), on the 90 deg step and on the 2 s optimized slew
(bags/designs/high_fidelity_90deg_2s.json).

For each effect the hardware plant runs with that effect alone on top of eq. 3's setting (one
polynomial mode, rigid drive, Coulomb friction, ideal amplifier and sensors; this setting alone
reproduces the nominal model to 1e-9 rad), and once with every effect on
(config/testbed_hardware.yaml). Writes docs/figures/hardware_effects_<effect>.png and prints the
table of the docs page. Run: .venv/bin/python scripts/figures/hardware_effects.py
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flexlink_ros.params import load_params, testbed_params  # noqa: E402
from flexlink_ros.simulation import simulate  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "docs" / "figures"
EQ3 = {"modes": 1, "mode_shape": "polynomial", "mesh_frequency": 0.0, "breakaway": 0.0,
       "current_lag": 0.0, "torque_limit": 0.0, "dac_bits": 0, "cogging_amplitude": 0.0,
       "ripple_amplitude": 0.0, "tilt": 0.0, "delay": 0.0}
EFFECTS = {  # name: (title, hardware overrides, sensor overrides)
    "modes": ("two clamped-free modes instead of eq. 3's polynomial mode",
              {"modes": 2, "mode_shape": "clamped_free"}, {}),
    "mesh": ("compliant mesh, 60 Hz locked, zeta 0.1, 0.2 deg backlash",
             {"mesh_frequency": 60.0, "backlash": 0.0035}, {}),
    "stribeck": ("Stribeck friction, breakaway 0.026 N m (Coulomb 0.020), vs 0.05 rad/s",
                 {"breakaway": 0.026}, {}),
    "amplifier": ("amplifier: 0.8 ms current lag, 12-bit DAC, saturation at 1.5 N m",
                  {"current_lag": 0.0008, "dac_bits": 12, "torque_limit": 1.5}, {}),
    "delay": ("10 ms transport delay of the torque command", {"delay": 0.01}, {}),
    "sensors": ("4096-count encoder, tachometer noise 0.005 rad/s, tip noise 0.2 mm",
                {}, {"encoder_counts": 4096, "noise_theta_dot": 0.005, "noise_tip": 0.0002}),
    "velocity": ("servo rate from the backward difference of the 4096-count angle",
                 {"velocity": "difference"}, {"encoder_counts": 4096}),
    "gravity": ("axis tilted 5 deg: gravity on the hub and the link's modes",
                {"tilt": math.radians(5.0)}, {}),
    "cogging": ("cogging 3 mN m at 36/rev and 2 % torque ripple at 6/rev",
                {"cogging_amplitude": 0.003, "ripple_amplitude": 0.02}, {}),
}


def params_for(nominal, name):
    if name == "all":
        return load_params(REPO / "config" / "testbed_hardware.yaml")
    _, hw, sensor = EFFECTS[name]
    over = {"model.type": "hardware", **{f"hardware.{k}": v for k, v in {**EQ3, **hw}.items()},
            **{f"sensor.{k}": v for k, v in sensor.items()}}
    return nominal.replace(over)


def figures() -> list[str]:
    nominal = testbed_params()
    rate = nominal.servo.rate
    design = json.loads((REPO / "bags" / "designs" / "high_fidelity_90deg_2s.json").read_text())
    runs = {"90 deg step": np.full(int(6 * rate) + 1, math.pi / 2),
            "2 s optimized slew": np.asarray(design["theta_c"], dtype=float)}
    ref = {k: simulate(nominal, c, 6.0) for k, c in runs.items()}
    rows = []
    OUT.mkdir(parents=True, exist_ok=True)
    names = list(EFFECTS) + ["all"]
    for name in names:
        p = params_for(nominal, name)
        title = EFFECTS[name][0] if name != "all" else "every effect on (config/testbed_hardware.yaml)"
        fig, ax = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
        row = [name]
        for j, (run, cmd) in enumerate(runs.items()):
            nom = ref[run]
            hw = simulate(p, cmd, 6.0)
            t = hw.t
            d_hub = np.degrees(hw.theta_meas - nom.theta)
            ax[0, j].plot(t, d_hub, lw=1)
            ax[0, j].axhline(0.0, color="k", lw=0.5)
            ax[0, j].set_title(run)
            ax[0, j].set_ylabel("measured - nominal hub, deg")
            ax[1, j].plot(t, 1000 * nom.tip, label="nominal (today's plant)", lw=1)
            ax[1, j].plot(t, 1000 * hw.tip_meas, label="hardware plant (measured)", lw=1)
            ax[1, j].set_ylabel("tip deflection, mm")
            ax[1, j].set_xlabel("t, s")
            late = t >= 2.0
            row += [float(np.sqrt(np.mean(d_hub ** 2))),
                    math.degrees(hw.theta_c[-1] - hw.theta_meas[-1]),
                    1000 * float(np.max(np.abs(hw.tip_meas[late])))]
        ax[1, 0].legend(fontsize=8)
        fig.suptitle(f"hardware plant: {title}", fontsize=10)
        fig.tight_layout()
        path = OUT / f"hardware_effects_{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        rows.append(row)
    late_nom = [1000 * float(np.max(np.abs(r.tip[r.t >= 2.0]))) for r in ref.values()]
    fin_nom = [math.degrees(r.theta_c[-1] - r.theta[-1]) for r in ref.values()]
    lines = ["| effect | step: RMS hub diff deg | step: final error deg | step: tip 2-6 s mm | "
             "slew: RMS hub diff deg | slew: final error deg | slew: tip 2-6 s mm |",
             "|---|---:|---:|---:|---:|---:|---:|",
             f"| nominal (today's plant) | 0 | {fin_nom[0]:+.3f} | {late_nom[0]:.2f} | 0 | "
             f"{fin_nom[1]:+.3f} | {late_nom[1]:.2f} |"]
    for r in rows:
        lines.append(f"| {r[0]} | {r[1]:.3f} | {r[2]:+.3f} | {r[3]:.2f} | {r[4]:.3f} | "
                     f"{r[5]:+.3f} | {r[6]:.2f} |")
    return lines


if __name__ == "__main__":
    print("\n".join(figures()))

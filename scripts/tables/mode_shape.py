"""Print the first mode's two shapes side by side (the table of docs/model.md, "mode shape").

    .venv/bin/python scripts/tables/mode_shape.py [config/testbed.yaml]

Columns: eq. 3's polynomial (closed forms, flexlink_ros.model.flexible), the clamped-free mode
by Rayleigh-Ritz (model.mode_shape: clamped_free, the same module), the exact clamped-free
eigenfunction with the tip mass (flexlink_ros.hardware.modes, roots of the frequency equation)
and, for the frequencies, the finite-element beam (flexlink_ros.hardware.fem, 30 elements).
Then the tip of the reference plant with each shape on the 90 deg step and the 2 s slew.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from flexlink_ros.hardware import fem
from flexlink_ros.hardware.modes import modal_beam
from flexlink_ros.model.flexible import FlexibleLinkModel
from flexlink_ros.params import load_params, testbed_params
from flexlink_ros.simulation import simulate, step

ROOT = Path(__file__).resolve().parent.parent.parent


def main(argv: list[str]) -> int:
    p = load_params(argv[0]) if argv else testbed_params()
    poly = FlexibleLinkModel.from_params(p.replace({"model.mode_shape": "polynomial"}))
    ritz = FlexibleLinkModel.from_params(p.replace({"model.mode_shape": "clamped_free"}))
    b = modal_beam(p.link, 1, "clamped_free")
    exact = {"Mtq": b.m[0], "Mqq": b.M[0, 0], "Kqq": b.K[0, 0], "Kc": b.Kc[0, 0], "Sphi": b.s[0]}
    units = {"Mtq": "kg m^4", "Mqq": "kg m^6", "Kqq": "N m^5", "Kc": "kg m^6", "Sphi": "kg m^3"}
    print("| coefficient | polynomial (eq. 3) | clamped_free (Ritz) | exact eigenfunction | "
          "Ritz vs exact | clamped_free vs polynomial |")
    print("|---|---|---|---|---|---|")
    for k, u in units.items():
        a, r, e = getattr(poly.integrals, k), getattr(ritz.integrals, k), exact[k]
        print(f"| {k} ({u}) | {a:.6g} | {r:.6g} | {e:.6g} | {r / e - 1:+.1e} | "
              f"{r / a - 1:+.2%} |")
    Jhub = p.actuator.inertia
    w_fe_c = fem.clamped_frequencies(p.link, n_elements=30, n=1)[0]
    w_fe_h = fem.hub_free_frequencies(p.link, Jhub, n_elements=30, n=1)[0]
    print(f"| clamped frequency (rad/s) | {poly.clamped_frequency:.6f} | "
          f"{ritz.clamped_frequency:.6f} | {b.clamped_frequencies[0]:.6f} (FEM {w_fe_c:.6f}) | "
          f"{ritz.clamped_frequency / b.clamped_frequencies[0] - 1:+.1e} | "
          f"{ritz.clamped_frequency / poly.clamped_frequency - 1:+.2%} |")
    print(f"| hub-free frequency (rad/s) | {poly.hub_free_frequency:.6f} | "
          f"{ritz.hub_free_frequency:.6f} | {b.hub_free_frequencies(Jhub)[0]:.6f} "
          f"(FEM {w_fe_h:.6f}) | "
          f"{ritz.hub_free_frequency / b.hub_free_frequencies(Jhub)[0] - 1:+.1e} | "
          f"{ritz.hub_free_frequency / poly.hub_free_frequency - 1:+.2%} |")
    design = json.loads((ROOT / "bags" / "designs" / "high_fidelity_90deg_2s.json").read_text())
    rate = p.servo.rate
    slew = np.full(int(6 * rate) + 1, design["theta_c"][-1])
    n = min(slew.size, len(design["theta_c"]))
    slew[:n] = design["theta_c"][:n]
    print()
    print("| command (6 s) | peak tip, polynomial | largest tip difference, clamped_free - "
          "polynomial |")
    print("|---|---|---|")
    for name, cmd in (("90 deg step", step(math.pi / 2, 6.0, rate)), ("optimized 2 s slew", slew)):
        a = simulate(p.replace({"model.mode_shape": "polynomial"}), cmd, 6.0)
        c = simulate(p.replace({"model.mode_shape": "clamped_free"}), cmd, 6.0)
        print(f"| {name} | {np.max(np.abs(a.tip)) * 1e3:.1f} mm | "
              f"{np.max(np.abs(c.tip - a.tip)) * 1e3:.3f} mm |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

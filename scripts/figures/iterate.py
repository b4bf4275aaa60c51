"""docs/figures/iterate.png: the identify -> design -> play loop, round by round.

    .venv/bin/python scripts/figures/iterate.py [--out DIR]

Runs `flexlink iterate` on the offline testbed (config/testbed.yaml with 2e-4 rad / 2e-4 m
sensor noise, noise seed 11) from a start model 20-100 % off: inertia x0.8, viscous x1.6,
Coulomb x1.5, tip mass x1.3, stiffness x0.9, structural damping x2. Prints the round table.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flexlink_ros.cli.main import main as flexlink

DOCS_FIGURES = Path(__file__).resolve().parents[2] / "docs" / "figures"
START = {"actuator.inertia": 0.8, "actuator.viscous": 1.6, "actuator.coulomb": 1.5,
         "link.tip_mass": 1.3, "link.stiffness_scale": 0.9, "link.structural_damping": 2.0}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DOCS_FIGURES, help="folder for the PNG")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    params = Path(__file__).resolve().parents[2] / "config" / "testbed.yaml"
    cmd = ["iterate", "--params", str(params), "--seed", "11", "--rounds", "3",
           "--plot", str(args.out / "iterate.png")]
    for name, factor in START.items():
        cmd += ["--perturb", f"{name}={factor:g}"]
    return flexlink(cmd)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

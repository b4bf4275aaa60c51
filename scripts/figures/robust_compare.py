"""Every shaper and design on the same grid of plants: docs/figures/robust_compare.png.

Run with the venv python from the repository root:

    .venv/bin/python scripts/figures/robust_compare.py [--json FILE]

Designs 90 deg in 2 s on config/testbed.yaml: the step, minimum-jerk, ZV, ZVD, EI, two-hump EI
and SI (+-20 %) shaped steps (servo and flexible modes of the linearised loop), the paper's
second-order and high-fidelity designs, the robust design with --robust-frequency 0.2 and the
robust design with --robust-frequency 0.2 --robust-coulomb 0.3 --robust-tip-mass 0.2. Each is
played on the stick-slip plant (flexlink_ros.simulation) with the flexible frequency off by
-20..+20 % in 2.5 % steps, the Coulomb level off by -30, 0, +30 % and the tip mass off by
-20, 0, +20 %. Prints the markdown table of docs/optimization.md.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from flexlink_ros.jsonsafe import write_json  # noqa: E402
from flexlink_ros.optimization import SlewProblem, optimize  # noqa: E402
from flexlink_ros.optimization.compare import DEFAULT_ROWS, compare  # noqa: E402
from flexlink_ros.optimization.insensitivity import (GRID_FREQUENCY,  # noqa: E402
                                                     robustness_grid)
from flexlink_ros.params import testbed_params  # noqa: E402

FULL_ROW = "high_fidelity_robust_cd_mt"


def build():
    params = testbed_params()
    comp = compare(params, SlewProblem(robust_frequency=0.2), DEFAULT_ROWS,
                   errors=GRID_FREQUENCY, grid=True)
    full = optimize(params, SlewProblem(robust_frequency=0.2, robust_coulomb=0.3,
                                        robust_tip_mass=0.2))
    full = dataclasses.replace(full, model=FULL_ROW)
    comp.designs.append(full)
    comp.grids[FULL_ROW] = robustness_grid(params, full.theta_c, full.target, full.tf)
    return comp


def plot(comp, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11.0, 8.0), sharex=True)
    (a_tip, a_tipw), (a_err, a_errw) = axes
    for d in comp.designs:
        g = comp.grids.get(d.model)
        if g is None or d.model == "step":
            continue
        fe = 100 * g.frequency_errors
        robust = d.model.startswith("high_fidelity_robust")
        kw = {"marker": "o", "ms": 3, "lw": 2.2 if robust else 1.0,
              "ls": "-" if robust else "--", "label": d.model}
        floor = 1e-5  # 0.01 mm, so that the log axis shows the nominal points
        a_tip.semilogy(fe, 1000 * np.maximum(g.frequency_line_tip_m, floor), **kw)
        a_tipw.semilogy(fe, 1000 * np.maximum(g.residual_tip_max_m.max(axis=(0, 1)), floor),
                        **kw)
        a_err.plot(fe, np.degrees(np.abs(g.frequency_line_error_rad)), **kw)
        a_errw.plot(fe, np.degrees(np.abs(g.final_error_rad).max(axis=(0, 1))), **kw)
    g0 = next(iter(comp.grids.values()))
    ce = ", ".join(f"{100 * c:+.0f}" for c in g0.coulomb_errors)
    me = ", ".join(f"{100 * m:+.0f}" for m in g0.tip_mass_errors)
    a_tip.set_title("nominal friction and tip mass", fontsize=9)
    a_tipw.set_title(f"worst over Coulomb {ce} % x tip mass {me} %", fontsize=9)
    for ax, bound in ((a_tip, 1.0), (a_tipw, 1.5)):
        ax.axhline(bound, color="k", lw=0.6)
        ax.set_ylabel("residual tip after tf, mm")
        ax.grid(True, which="both", lw=0.3)
    for ax in (a_err, a_errw):
        ax.axhline(0.1, color="k", lw=0.6)
        ax.set_ylabel("|final hub error|, deg")
        ax.set_xlabel("flexible-frequency error of the plant, %")
        ax.grid(True, lw=0.3)
    a_tip.legend(fontsize=7, ncol=2)
    fig.suptitle("90 deg in 2 s on the stick-slip plant (config/testbed.yaml)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write the comparison as JSON")
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "robust_compare.png"))
    args = ap.parse_args(argv)
    comp = build()
    print(comp.grid_markdown())
    plot(comp, Path(args.out))
    print(f"figure: {args.out}")
    if args.json:
        d = comp.to_dict()
        for design in d["designs"]:
            design.pop("playback_series", None)
        write_json(args.json, d)
    return 0


if __name__ == "__main__":
    sys.exit(main())

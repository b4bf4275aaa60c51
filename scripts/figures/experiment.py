#!/usr/bin/env python3
"""docs/figures/experiment.png: the hypotheses' predicted responses to a standard and to the
designed command (the worked example of docs/experiment.md).

    .venv/bin/python scripts/figures/experiment.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from flexlink_ros.experiment import (ExperimentProblem, default_hypotheses,  # noqa: E402
                                     design_experiment, standard_commands)
from flexlink_ros.params import testbed_params  # noqa: E402
from flexlink_ros.simulation import simulate  # noqa: E402


def main() -> int:
    P = testbed_params()
    hyps = default_hypotheses(P)
    slew = np.asarray(json.loads((ROOT / "bags/designs/high_fidelity_90deg_2s.json")
                                 .read_text())["theta_c"])
    res = design_experiment(hyps, {"theta": 3e-4, "tip": 2e-4}, ExperimentProblem(), slew=slew)
    print(res.summary())
    std = standard_commands(res.duration, res.rate, slew)["slew90_2s"]
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for col, (title, cmd) in enumerate((("standard: optimized 2 s slew", std),
                                        ("designed experiment", res.theta_c))):
        runs = [simulate(h.params, cmd, res.duration) for h in hyps]
        ax[0, col].plot(res.t, np.degrees(cmd), "k")
        ax[0, col].set_title(title)
        ax[0, col].set_ylabel("theta_c, deg")
        for h, r in zip(hyps[1:], runs[1:]):
            ax[1, col].plot(r.t, (r.theta - runs[0].theta) / res.noise["theta"], label=h.name)
            ax[2, col].plot(r.t, (r.tip - runs[0].tip) / res.noise["tip"], label=h.name)
        ax[1, col].set_ylabel("hub angle - nominal, sigma")
        ax[2, col].set_ylabel("tip - nominal, sigma")
        ax[2, col].set_xlabel("t, s")
    ax[1, 1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    out = ROOT / "docs" / "figures" / "experiment.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out.relative_to(ROOT))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Print the grey-box identification table of docs/identification.md.

    .venv/bin/python scripts/tables/grey_box.py

Three 6 s runs on the testbed (config/testbed.yaml): a 90 deg step, a 0.6 rad minimum-jerk
move in 2 s and a -0.4 rad one in 1.5 s, with 2e-4 rad hub and 2e-4 m tip sensor noise (seeds
7, 8, 9). The six default free parameters start 20-50 % off and are fitted to the measured hub
angle and tip together (flexlink_ros.identification.fit_grey_box).
"""
from __future__ import annotations

import math
import sys

from flexlink_ros.identification.grey_box import DEFAULT_FREE, fit_grey_box
from flexlink_ros.params import testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

START = {"actuator.inertia": 0.065, "actuator.viscous": 0.0035, "actuator.coulomb": 0.026,
         "link.tip_mass": 0.04, "link.stiffness_scale": 1.2, "link.structural_damping": 0.015}
COMMANDS = (("step 90 deg", step(math.pi / 2, 6.0)), ("min-jerk 0.6 rad", min_jerk(0.6, 2.0, 6.0)),
            ("min-jerk -0.4 rad", min_jerk(-0.4, 1.5, 6.0)))


def main() -> int:
    truth = testbed_params()
    recordings = []
    for k, (name, cmd) in enumerate(COMMANDS):
        p = truth.replace({"sensor.noise_theta": 2e-4, "sensor.noise_tip": 2e-4,
                           "sensor.seed": 7 + k})
        recordings.append(Recording.from_sim(simulate(p, cmd), name=name))
    fit = fit_grey_box(truth.replace(START), recordings, DEFAULT_FREE)
    print("| parameter | start | estimate | stderr | true |\n|---|---|---|---|---|")
    for n in DEFAULT_FREE:
        flag = "" if fit.identifiable[n] else " (NOT IDENTIFIABLE)"
        print(f"| {n} | {START[n]:g} | {fit.values[n]:.6g}{flag} | {fit.stderr[n]:.2g} | "
              f"{truth.get(n):g} |")
    print()
    print("| recording | signal | RMSE | NRMSE % |\n|---|---|---|---|")
    for q in fit.fit:
        unit = "mrad" if q.signal == "theta" else "mm"
        print(f"| {q.bag} | {q.signal} | {1000 * q.rmse:.3f} {unit} | {q.nrmse:.3f} |")
    white = sum(a.white for a in fit.residual_analysis())
    print(f"\nresiduals white at 99 %: {white} of {len(fit.residual_analysis())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

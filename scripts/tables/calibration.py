"""Print the derived figures of a parameter file (the table of docs/model.md).

    .venv/bin/python scripts/tables/calibration.py [config/testbed.yaml]

Every number is computed here from the parameter file: the beam integrals (closed forms of
flexlink_ros.model), the flexible mode with the hub clamped and free, the poles of the
linearised loop under the sampled 50 Hz PD (exact ZOH) and under a continuous PD, the
stiction band, and the least-squares second-order fit of the simulated 90 deg step (0-6 s).
"""
from __future__ import annotations

import math
import sys

import numpy as np
from scipy.optimize import least_squares

from flexlink_ros.model.flexible import FlexibleLinkModel
from flexlink_ros.optimization.design_models import closed_loop_modes
from flexlink_ros.params import load_params, testbed_params
from flexlink_ros.simulation import simulate, step
from flexlink_ros.simulation.batch import simulate_batch


def continuous_pd_modes(p) -> list[tuple[float, float]]:
    """(wn rad/s, zeta) of M x'' + C x' + K x = [tau, 0], tau = -Kp theta - Kd theta'."""
    m = FlexibleLinkModel.from_params(p)
    M, C, K = m.mass_matrix(), m.damping_matrix(), m.stiffness_matrix()
    C = C + np.diag([p.servo.kd, 0.0])
    K = K + np.diag([p.servo.kp, 0.0])
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ K, -Minv @ C]])
    s = np.linalg.eigvals(A)
    return sorted((abs(x), -x.real / abs(x)) for x in s if x.imag > 1e-9)


def second_order_fit(p) -> tuple[float, float]:
    """wn, zeta of theta'' + 2 zeta wn theta' + wn^2 theta = wn^2 theta_c fitted to the step."""
    cmd = step(math.pi / 2, 6.0, rate=p.servo.rate)
    measured = simulate(p, cmd).theta
    so = p.replace({"model.type": "second_order"})

    def residual(x):
        b = simulate_batch(so, cmd, values={"second_order.wn": [x[0]],
                                            "second_order.zeta": [x[1]]})
        return b.theta[0] - measured

    wn, zeta = least_squares(residual, [3.0, 0.3]).x
    return float(wn), float(zeta)


def main(argv: list[str]) -> int:
    p = load_params(argv[0]) if argv else testbed_params()
    m = FlexibleLinkModel.from_params(p)
    I = m.integrals
    clamped = math.sqrt(I.Kqq / I.Mqq)
    # hub free: det(K - w^2 M) = 0 with K = diag(0, Kqq)
    free = math.sqrt(I.Kqq * m.J / (m.J * I.Mqq - I.Mtq ** 2))
    sampled = {mode.name: mode for mode in closed_loop_modes(p)}
    cont = continuous_pd_modes(p)
    band = p.actuator.coulomb / p.servo.kp
    wn, zeta = second_order_fit(p)
    rows = [
        ("rho, EI", f"{p.link.rho:.5f} kg/m, {p.link.EI:.5f} N m^2"),
        ("J = Jm + J_beam", f"{m.J:.5f} kg m^2"),
        ("Mtq, Mqq, Kqq, Kc", f"{I.Mtq:.4g} kg m^4, {I.Mqq:.4g} kg m^6, {I.Kqq:.4g} N m^5, "
                              f"{I.Kc:.4g} kg m^6"),
        ("flexible mode, hub clamped", f"{clamped:.2f} rad/s ({clamped / (2 * math.pi):.2f} Hz)"),
        ("flexible mode, hub free", f"{free:.2f} rad/s ({free / (2 * math.pi):.2f} Hz)"),
        ("closed-loop poles, sampled PD (exact ZOH, no friction)",
         f"servo {sampled['servo'].wn:.3f} rad/s, zeta {sampled['servo'].zeta:.3f}; "
         f"flexible {sampled['flexible'].wn:.2f} rad/s, zeta {sampled['flexible'].zeta:.3f}"),
        ("the same with a continuous PD",
         f"servo {cont[0][0]:.3f} rad/s, zeta {cont[0][1]:.3f}; "
         f"flexible {cont[1][0]:.2f} rad/s, zeta {cont[1][1]:.3f}"),
        ("stiction band cd / Kp", f"+-{band:.4f} rad = +-{math.degrees(band):.2f} deg"),
        ("second-order fit of the 90 deg step (0-6 s)", f"wn {wn:.4f} rad/s, zeta {zeta:.4f}"),
    ]
    print(f"derived figures of {p.source}\n")
    print("| figure | value |\n|---|---|")
    for name, value in rows:
        print(f"| {name} | {value} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

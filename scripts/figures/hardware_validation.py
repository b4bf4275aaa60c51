"""Validation tables and the mode-shape figure of docs/hardware_plant.md.

Prints: clamped and hub-free frequencies of the modal model (flexlink_ros.hardware.modes)
against the beam finite-element model (flexlink_ros.hardware.fem) and eq. 3's single mode; the
order of convergence of both integrators under step halving on an event-free run; the energy
drift without losses. Writes docs/figures/hardware_modes.png.
Run: .venv/bin/python scripts/figures/hardware_validation.py
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flexlink_ros.hardware import HardwarePlant, fem, modal_beam  # noqa: E402
from flexlink_ros.hardware.modes import _clamped_free_shape  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def frequency_table(p) -> list[str]:
    Jm = p.actuator.inertia
    b4 = modal_beam(p.link, 4)
    fe_c = fem.clamped_frequencies(p.link, 60)
    fe_f = fem.hub_free_frequencies(p.link, Jm, 60)
    eq3 = modal_beam(p.link, 1, "polynomial")
    hf = {n: modal_beam(p.link, n).hub_free_frequencies(Jm) for n in (1, 2, 4)}
    lines = ["| mode | beta L | clamped, modal rad/s | clamped, FE rad/s | rel. diff | "
             "hub free, FE rad/s | hub free N=1 | N=2 | N=4 | eq. 3 phi |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for i in range(4):
        def g(n):
            return f"{hf[n][i]:.4f}" if i < n else "-"
        e3c = f"{eq3.hub_free_frequencies(Jm)[0]:.4f}" if i == 0 else "-"
        lines.append(f"| {i + 1} | {b4.roots[i]:.6f} | {b4.clamped_frequencies[i]:.5f} | "
                     f"{fe_c[i]:.5f} | {abs(b4.clamped_frequencies[i] / fe_c[i] - 1):.1e} | "
                     f"{fe_f[i]:.4f} | {g(1)} | {g(2)} | {g(4)} | {e3c} |")
    lines.append(f"\neq. 3's polynomial mode, clamped: {eq3.clamped_frequencies[0]:.4f} rad/s")
    return lines


def smooth_run(p, integrator, h):
    q = p.replace({"model.type": "hardware", "hardware.backlash": 0.0, "hardware.tilt": 0.2,
                   "hardware.ripple_amplitude": 0.02, "hardware.integrator": integrator,
                   "hardware.max_step": h})
    plant = HardwarePlant(q, theta=0.0, theta_dot=1.0)
    for _ in range(20):
        plant.advance(0.8, 0.02)
    return np.array(plant.x)


def convergence_table(p) -> list[str]:
    lines = ["| integrator | h, ms | max state difference to h/2 | observed order |",
             "|---|---:|---:|---:|"]
    for integ, h0 in (("rk4", 2e-3), ("exponential", 5e-3)):
        xs = [smooth_run(p, integ, h0 / 2 ** k) for k in range(5)]
        e = [float(np.max(np.abs(xs[k] - xs[k + 1]))) for k in range(4)]
        for k in range(4):
            order = f"{math.log2(e[k - 1] / e[k]):.2f}" if k else "-"
            lines.append(f"| {integ} | {1000 * h0 / 2 ** k:g} | {e[k]:.2e} | {order} |")
    return lines


def mode_figure(p) -> None:
    L = p.link.length
    b = modal_beam(p.link, 4)
    x = np.linspace(0.0, L, 200)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, z in enumerate(b.roots):
        f = _clamped_free_shape(float(z), L)[0]
        ax.plot(x, f(x) / f(np.array(L)), label=f"mode {i + 1} (beta L = {z:.3f})")
    ax.plot(x, (3 * L * x ** 2 - x ** 3) / (2 * L ** 3), "k--", label="eq. 3: 3 L x^2 - x^3")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("x, m")
    ax.set_ylabel("phi(x) / phi(L)")
    ax.set_title("clamped-free modes with the 50 g tip mass")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(REPO / "docs" / "figures" / "hardware_modes.png", dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    p = testbed_params()
    mode_figure(p)
    print("\n".join(frequency_table(p)))
    print()
    print("\n".join(convergence_table(p)))

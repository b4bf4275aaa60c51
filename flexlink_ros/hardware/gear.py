"""A compliant gear mesh with backlash between the motor rotor and the hub (ratio 1).

delta = theta_motor - theta_hub. The teeth touch when |delta| > b (b = half the total dead band
hardware.backlash). In contact c = sign(delta) the mesh is a spring-damper on the penetration::

    tau_mesh = k (delta - c b) + c_m delta'          (c = +1 or -1; 0 in the gap)

k comes from the locked-mesh frequency f_lock (the motor side ringing on the mesh with the hub
held): k = J_motor (2 pi f_lock)^2, and c_m = 2 zeta_m sqrt(k J_motor). Contact onset
(|delta| reaches b) and loss (c delta falls back to b) are events located by the integrator.
With b = 0 the mesh is a plain spring-damper (always in contact, no events).
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class GearMesh:
    stiffness: float      # k, N m/rad
    damping: float        # c_m, N m s/rad
    half_gap: float       # b, rad

    @classmethod
    def from_locked_frequency(cls, J_motor: float, frequency_hz: float, damping_ratio: float,
                              backlash: float) -> "GearMesh":
        k = J_motor * (2.0 * math.pi * frequency_hz) ** 2
        return cls(k, 2.0 * damping_ratio * math.sqrt(k * J_motor), 0.5 * backlash)

    def torque(self, delta: float, delta_rate: float, c: int) -> float:
        """Mesh torque on the hub (the motor feels its negative), N m."""
        if c == 0:
            return 0.0
        return self.stiffness * (delta - c * self.half_gap) + self.damping * delta_rate

    def energy(self, delta: float) -> float:
        """Strain energy of the teeth, J."""
        pen = abs(delta) - self.half_gap
        return 0.5 * self.stiffness * pen * pen if pen > 0.0 else 0.0

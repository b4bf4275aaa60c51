"""The power amplifier: DAC quantisation, saturation, transport delay and the current-loop lag.

The servo's torque command u_k goes through a DAC of ``dac_bits`` over +-torque_limit (rounded to
the nearest level), is clipped to +-torque_limit, arrives ``delay`` seconds late, and the motor
torque i follows it through the closed current loop as a first-order lag with time constant Ta::

    i' = (u - i) / Ta   ->   i(t0 + s) = u + (i(t0) - u) exp(-s / Ta)   (u constant on a segment)

The lag is integrated in closed form, so it adds no stiffness to the mechanical integrator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Amplifier:
    torque_limit: float   # N m, 0 = unlimited
    dac_bits: int         # 0 = ideal
    delay: float          # s
    lag: float            # Ta, s; 0 = none

    @property
    def lsb(self) -> float:
        """One DAC step, N m (0 without a DAC)."""
        if self.dac_bits <= 0 or self.torque_limit <= 0.0:
            return 0.0
        return 2.0 * self.torque_limit / 2 ** self.dac_bits

    def reference(self, command: float) -> float:
        """The torque the current loop is asked for: quantised and saturated command, N m."""
        u = command
        lsb = self.lsb
        if lsb:
            u = math.floor(u / lsb + 0.5) * lsb
        if self.torque_limit > 0.0:
            u = min(max(u, -self.torque_limit), self.torque_limit)
        return u

    def torque_at(self, i0: float, u: float, s: float) -> float:
        """Motor torque s seconds into a segment that starts at i0 with reference u, N m."""
        if self.lag <= 0.0:
            return u
        return u + (i0 - u) * math.exp(-s / self.lag)

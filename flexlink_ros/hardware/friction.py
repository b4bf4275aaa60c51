"""Motor friction: viscous plus a Stribeck curve with a breakaway level, for exact stick-slip.

Sliding at rate w in direction d = sign(w) (N m)::

    f(w) = bv w + d (Fc + (Fs - Fc) exp(-(|w| / vs)^delta))

with the Coulomb level Fc (actuator.coulomb), the breakaway (static) level Fs
(hardware.breakaway, at least Fc), the Stribeck velocity vs and exponent delta. A stuck body
stays stuck while the torque friction must supply to hold it is within +-Fs. Fs = Fc is plain
Coulomb friction (today's plant).
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class StribeckFriction:
    viscous: float        # bv, N m s/rad
    coulomb: float        # Fc, N m
    breakaway: float      # Fs >= Fc, N m
    velocity: float       # vs, rad/s
    exponent: float       # delta

    @property
    def stribeck(self) -> bool:
        return self.breakaway > self.coulomb

    @property
    def frictionless(self) -> bool:
        """No dry friction at all: the body never sticks (no stop events needed)."""
        return self.breakaway == 0.0 and self.coulomb == 0.0

    def sliding(self, w: float, d: int) -> float:
        """Friction torque while sliding in direction d (+1/-1) at rate w, N m."""
        if self.breakaway > self.coulomb:
            return self.viscous * w + d * (self.coulomb + (self.breakaway - self.coulomb)
                                           * math.exp(-(abs(w) / self.velocity) ** self.exponent))
        return self.viscous * w + d * self.coulomb

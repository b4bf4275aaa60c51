"""Gravity: the rotation plane is tilted, so gravity pulls the hub and the mode.

``effects.gravity``: tilt (rad, from vertical), g (m/s^2). With the in-plane gravity
gp = g sin(tilt), the generalised forces on the hub angle and the mode are

    Q_theta = -gp (S0 sin(theta) + Sphi q cos(theta)),   Q_q = -gp Sphi sin(theta)   [N m]

with the first moments S0 = int rho_bar (r + x) dx (kg m) and Sphi = int rho_bar phi dx
(kg m^3). They enter the sliding hub's equations, the torque that holds a stuck hub and, in
the extended plant, act on the hub side of a backlash.
"""
from __future__ import annotations

from ..schema import Spec
from ._base import Effect

SCHEMA = {"tilt": Spec("float", unit="rad", doc="axis tilt from vertical"),
          "g": Spec("float", 9.81, check="positive", unit="m/s^2")}


def coefficients(body, cd, sin) -> dict:
    return {"gp": body["g"] * sin(body["tilt"])}


def candidate():
    """Free: the tilt, either sign, +-pi/2; probes at 0.01 and 0.05 rad."""
    import math

    from ..diagnosis.candidates import Candidate, absent
    from ..diagnosis.fitting import FreeParam

    def free(p, ctx):
        return [FreeParam("effects.gravity.tilt", 0.05, -math.pi / 2, math.pi / 2)]

    def probes(p, ctx):
        return [{"effects.gravity.tilt": t} for t in (0.01, 0.05)]

    return Candidate("gravity", "the axis is tilted: gravity pulls the link", "dynamics",
                     absent("gravity"), lambda p, c: {"effects.gravity.tilt": 0.0}, free,
                     probes, lambda p: {"effects.gravity.tilt": p.effects["gravity"]["tilt"]},
                     "a position-dependent offset, largest where sin(theta) is",
                     magnitude="effects.gravity.tilt", signed=True)


def hypothesis(p) -> dict | None:
    """A tilt of 1 mrad."""
    return None if "gravity" in p.effects else {"effects.gravity.tilt": 1e-3}


EFFECT = Effect(
    name="gravity", doc=__doc__, setting="effects.gravity", schema=SCHEMA,
    coefficients=coefficients, absolute_angle=True, plant_terms=("make_dynamics", "_ExtendedPlant._external"),
    kernel_terms=("_forces", "acc_slide_g", "acc_stuck", "ext_external"), kernel_slots=("GP",),
    batch_fields=("effects.gravity.tilt", "effects.gravity.g"), candidate=candidate,
    example={"effects.gravity.tilt": 0.05},
    hypothesis=hypothesis, hypothesis_magnitude="effects.gravity.tilt")

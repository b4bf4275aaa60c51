"""Stiction: the stuck hub breaks loose only above a breakaway torque fs >= cd.

``effects.stiction.breakaway`` fs (N m). While the hub is stuck it stays exactly still as long
as the torque friction must supply to hold it (motor torque, gravity and cogging, and the
link's reaction through Mtq) satisfies |f_req| <= fs; the instant it leaves that band is
located by Illinois iteration, and the hub then slides with Coulomb friction cd sign(w). With
fs = cd it is the Coulomb plant.
"""
from __future__ import annotations

from ..errors import ParameterError
from ..schema import Spec
from ._base import Effect

SCHEMA = {"breakaway": Spec("float", check="nonneg", unit="N m",
                            doc="static friction level, >= actuator.coulomb")}


def validate(body, effects, sections, file) -> None:
    """The breakaway level is at least the sliding level cd."""
    if body["breakaway"] < sections["actuator"]["coulomb"]:
        raise ParameterError("breakaway torque must be >= actuator.coulomb", file=file,
                             field="effects.stiction.breakaway", value=body["breakaway"])


def coefficients(body, cd, sin) -> dict:
    return {"breakaway": body["breakaway"]}


def candidate():
    """Breakaway as an excess over cd (free ``effects.stiction.excess``, kept when cd is
    refitted); needs a model with Coulomb friction to add it to."""
    from ..diagnosis.candidates import DEG, Candidate, on_a_sliding_level
    from ..diagnosis.fitting import FreeParam

    def scale(p, ctx):
        return max(p.actuator.coulomb, ctx.kp * 0.3 * DEG)

    def fixed(p, ctx):
        return {"effects.stiction.breakaway": p.actuator.coulomb}

    def free(p, ctx):
        s = scale(p, ctx)
        return [FreeParam("effects.stiction.excess", s, 0.0, 10 * s)]

    def probes(p, ctx):
        s = scale(p, ctx)
        return [{"effects.stiction.excess": s * a} for a in (0.3, 1.0, 2.5)]

    return Candidate("stiction", "static friction (breakaway) above the sliding level",
                     "dynamics", on_a_sliding_level("stiction", "stribeck"), fixed, free,
                     probes,
                     lambda p: {"effects.stiction.breakaway": p.effects["stiction"]["breakaway"]},
                     "the hub stays stuck longer before it moves, at breakaway",
                     magnitude="effects.stiction.excess")


def hypothesis(p) -> dict | None:
    """A breakaway 10 % above the sliding level (none without Coulomb friction, or with a
    static level in the model already)."""
    cd = p.actuator.coulomb
    if cd == 0.0 or "stiction" in p.effects or "stribeck" in p.effects:
        return None
    return {"effects.stiction.breakaway": 1.1 * cd}


EFFECT = Effect(
    name="stiction", doc=__doc__, setting="effects.stiction", schema=SCHEMA, validate=validate,
    excess_of="breakaway", coefficients=coefficients,
    plant_terms=("Plant._step", "Plant._locate_breakaway", "_ExtendedPlant.guards",
                 "_ExtendedPlant._transition"),
    kernel_terms=("hybrid_step", "locate_breakaway", "ext_guards", "ext_transition"),
    kernel_slots=("BRK",), batch_fields=("effects.stiction.breakaway",), candidate=candidate,
    example={"effects.stiction.breakaway": 0.04},
    hypothesis=hypothesis)


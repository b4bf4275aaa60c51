"""Coulomb friction on the hub: a sliding level cd, stick-slip when the hub stops.

``actuator.coulomb`` cd (N m), part of the base model (its plant term is the hybrid
stick-slip integration of ``simulation/plant.py``: -cd sign(theta_dot) while sliding, the hub
held while |f_req| <= max(cd, breakaway)). As a library entry it is the structural choice of a
nominal model with cd = 0.
"""
from __future__ import annotations

import math

from ._base import Effect


def candidate():
    """Applies when the nominal model has cd = 0; free cd, probed at 0.15, 0.6 and 2 deg of
    the servo's stiffness (the stiction band cd / Kp)."""
    from ..diagnosis.candidates import DEG, Candidate
    from ..diagnosis.fitting import FreeParam

    def applies(p, ctx):
        if p.model.type != "flexible":
            return "needs the flexible model"
        return None if p.actuator.coulomb == 0.0 else "the model already has Coulomb friction"

    def free(p, ctx):
        s = max(ctx.kp * 0.5 * DEG, 1e-4)
        return [FreeParam("actuator.coulomb", s, 0.0, max(0.5 * ctx.peak_tau, 10 * s))]

    def probes(p, ctx):
        return [{"actuator.coulomb": ctx.kp * a * DEG} for a in (0.15, 0.6, 2.0)]

    return Candidate("coulomb_friction", "Coulomb (sliding) friction on the hub", "dynamics",
                     applies, lambda p, c: {}, free, probes,
                     lambda p: {"actuator.coulomb": p.actuator.coulomb},
                     "the hub stops short of the command (stiction band) and at reversals",
                     magnitude="actuator.coulomb")


def hypothesis(p) -> dict | None:
    """A Coulomb level of 0.3 deg of servo stiffness, for a model without friction."""
    if p.actuator.coulomb != 0.0:
        return None
    return {"actuator.coulomb": p.servo.kp * 0.3 * (math.pi / 180.0)}


EFFECT = Effect(name="coulomb_friction", doc=__doc__, setting="actuator.coulomb",
                plant_terms=("make_dynamics", "Plant._step"), candidate=candidate,
    hypothesis=hypothesis, hypothesis_magnitude="actuator.coulomb")

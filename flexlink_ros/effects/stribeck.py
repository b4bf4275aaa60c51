"""Stribeck friction: a static level fs >= cd that fades to the sliding level with speed.

``effects.stribeck``: static fs (N m), velocity vs (rad/s). While sliding the friction torque
falls from fs at rest to cd with speed (the exponential Stribeck curve, exponent 2),

    f(theta_dot) = sign(theta_dot) (cd + (fs - cd) exp(-(theta_dot / vs)^2))     [N m]

and the stuck hub breaks away above fs, exactly as with ``stiction``. With fs = cd it is the
Coulomb plant. The compiled kernel has it (``acc_slide_g``); the batch simulator runs it member
by member; the reference plant does not run it together with backlash or a second mode.
"""
from __future__ import annotations

from ..errors import ParameterError
from ..schema import Spec
from ._base import Effect

SCHEMA = {"static": Spec("float", check="nonneg", unit="N m",
                         doc="static (breakaway) level fs, >= actuator.coulomb"),
          "velocity": Spec("float", check="positive", unit="rad/s",
                           doc="Stribeck velocity vs: sliding friction "
                           "cd + (fs - cd) exp(-(w/vs)^2)")}


def validate(body, effects, sections, file) -> None:
    """fs >= cd, and not together with stiction (both set a breakaway level)."""
    if body["static"] < sections["actuator"]["coulomb"]:
        raise ParameterError("static friction must be >= actuator.coulomb", file=file,
                             field="effects.stribeck.static", value=body["static"])
    if "stiction" in effects:
        raise ParameterError("give either effects.stiction or effects.stribeck (both set a "
                             "breakaway level)", file=file, field="effects.stribeck")


def coefficients(body, cd, sin) -> dict:
    return {"breakaway": body["static"], "st_excess": max(body["static"] - cd, 0.0),
            "st_velocity": body["velocity"]}


def candidate():
    """Free: the excess fs - cd (like stiction's, so that a refit of cd keeps it) and vs."""
    from ..diagnosis.candidates import DEG, Candidate, on_a_sliding_level
    from ..diagnosis.fitting import FreeParam

    def scale(p, ctx):
        return max(p.actuator.coulomb, ctx.kp * 0.3 * DEG)

    def fixed(p, ctx):
        return {"effects.stribeck.static": p.actuator.coulomb, "effects.stribeck.velocity": 0.05}

    def free(p, ctx):
        s = scale(p, ctx)
        return [FreeParam("effects.stribeck.excess", s, 0.0, 10 * s),
                FreeParam("effects.stribeck.velocity", 0.05, 0.002, 2.0)]

    def probes(p, ctx):
        s = scale(p, ctx)
        # the excess is rescaled by the screening; vs, the curve's width, is probed
        return [{"effects.stribeck.excess": s * a, "effects.stribeck.velocity": vs}
                for a, vs in ((0.3, 0.05), (1.0, 0.05), (2.5, 0.05), (1.0, 0.01), (1.0, 0.25))]

    return Candidate("stribeck", "Stribeck friction: a static level that fades to the sliding "
                     "level with speed", "dynamics",
                     on_a_sliding_level("stribeck", "stiction", "backlash", "second_mode"),
                     fixed, free, probes,
                     lambda p: {"effects.stribeck.static": p.effects["stribeck"]["static"],
                                "effects.stribeck.velocity": p.effects["stribeck"]["velocity"]},
                     "the hub stays stuck longer before it moves, and friction is higher at low "
                     "speed (slow approaches, reversals)",
                     magnitude="effects.stribeck.excess")


def hypothesis(p) -> dict | None:
    """Stiction's breakaway, 10 % above cd, fading to cd over the candidate's 0.05 rad/s."""
    cd = p.actuator.coulomb
    if cd == 0.0 or "stiction" in p.effects or "stribeck" in p.effects:
        return None
    return {"effects.stribeck.static": 1.1 * cd, "effects.stribeck.velocity": 0.05}


EFFECT = Effect(
    name="stribeck", doc=__doc__, setting="effects.stribeck", schema=SCHEMA, validate=validate,
    excess_of="static", coefficients=coefficients, incompatible=("backlash", "second_mode"),
    plant_terms=("make_dynamics", "Plant._step"),
    kernel_terms=("acc_slide_g", "hybrid_step"), kernel_slots=("ST_EX", "ST_V", "BRK"),
    batch_reason="the friction law is not in the vectorised batch step (batch._BatchState); "
    "simulate_batch runs one simulate per member (the compiled kernel when it is there)",
    candidate=candidate,
    example={"effects.stribeck.static": 0.04, "effects.stribeck.velocity": 0.05},
    hypothesis=hypothesis,
    hypothesis_shapes=tuple({"effects.stribeck.velocity": v} for v in (0.01, 0.25)))

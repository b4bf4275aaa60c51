"""Torque saturation: the amplifier clips the torque command to +-limit.

``effects.torque_saturation.limit`` (N m): tau_applied = min(max(tau, -limit), limit), applied
to every command before any delay (``actuator.torque_limit`` is the plant node's always-on
clamp; ``simulate`` applies a limit only through this effect).
"""
from __future__ import annotations

from ..schema import Spec
from ._base import Effect

SCHEMA = {"limit": Spec("float", check="positive", unit="N m")}

#: Trial limits as fractions of the largest recorded torque command. A clip shows only on the
#: few periods where the command exceeds it, so its effect grows steeply below the peak and a
#: coarse grid steps over a limit a few per cent under it; the grid is dense near 1.
SATURATION_FRACTIONS = (0.99, 0.975, 0.96, 0.94, 0.91, 0.87, 0.8, 0.7, 0.6)


def coefficients(body, cd, sin) -> dict:
    return {"torque_limit": body["limit"]}


def candidate():
    """Free: the limit, from the largest recorded torque; probes on SATURATION_FRACTIONS."""
    from ..diagnosis.candidates import Candidate, absent
    from ..diagnosis.fitting import FreeParam

    def free(p, ctx):
        return [FreeParam("effects.torque_saturation.limit", ctx.peak_tau, 0.1 * ctx.peak_tau,
                          2.0 * ctx.peak_tau)]

    def probes(p, ctx):
        return [{"effects.torque_saturation.limit": ctx.peak_tau * a}
                for a in SATURATION_FRACTIONS]

    return Candidate("torque_saturation", "the amplifier limits the motor torque", "dynamics",
                     absent("torque_saturation"),
                     lambda p, c: {"effects.torque_saturation.limit": c.peak_tau * 10}, free,
                     probes,
                     lambda p: {"effects.torque_saturation.limit":
                                p.effects["torque_saturation"]["limit"]},
                     "at the start of fast moves, where the servo asks for the most torque")





EFFECT = Effect(
    name="torque_saturation", doc=__doc__, setting="effects.torque_saturation", schema=SCHEMA,
    coefficients=coefficients, plant_terms=("Plant.advance",), kernel_terms=("advance",),
    kernel_slots=("LIMIT",), batch_fields=("effects.torque_saturation.limit",),
    candidate=candidate, example={"effects.torque_saturation.limit": 0.1},
    hypothesis_reason="a limit has no small magnitude: it acts only on commands above it")

"""Input delay: the torque command takes effect a transport delay later.

``effects.input_delay.delay`` (s): the amplifier applies at time t the (clipped) command given
at t - delay; the plant integrates piecewise between the instants the queued commands take
effect (0 before the first one).
"""
from __future__ import annotations

from ..schema import Spec
from ._base import Effect

SCHEMA = {"delay": Spec("float", check="nonneg", unit="s",
                        doc="transport delay of the torque command")}


def coefficients(body, cd, sin) -> dict:
    return {"delay": body["delay"]}


def candidate():
    """Free: the delay, 0-0.1 s; probes at 1, 5 and 20 ms."""
    from ..diagnosis.candidates import Candidate, absent
    from ..diagnosis.fitting import FreeParam

    def free(p, ctx):
        return [FreeParam("effects.input_delay.delay", 0.01, 0.0, 0.1)]

    def probes(p, ctx):
        return [{"effects.input_delay.delay": d} for d in (0.001, 0.005, 0.02)]

    return Candidate("input_delay", "a transport delay of the torque command", "dynamics",
                     absent("input_delay"), lambda p, c: {"effects.input_delay.delay": 0.0},
                     free, probes,
                     lambda p: {"effects.input_delay.delay": p.effects["input_delay"]["delay"]},
                     "during fast motion (a phase lag growing with frequency)",
                     magnitude="effects.input_delay.delay")


def hypothesis(p) -> dict | None:
    """A 1 ms delay."""
    return None if "input_delay" in p.effects else {"effects.input_delay.delay": 1e-3}


EFFECT = Effect(
    name="input_delay", doc=__doc__, setting="effects.input_delay", schema=SCHEMA,
    coefficients=coefficients, plant_terms=("Plant.advance",), kernel_terms=("advance",),
    kernel_slots=("DELAY",),
    batch_reason="the command queue is not in the vectorised batch step; simulate_batch runs "
    "one simulate per member (the compiled kernel when it is there)",
    candidate=candidate, example={"effects.input_delay.delay": 0.01},
    hypothesis=hypothesis, hypothesis_magnitude="effects.input_delay.delay")

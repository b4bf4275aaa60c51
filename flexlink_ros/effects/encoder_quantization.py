"""Encoder quantisation: the hub angle is read on a lattice of 2 pi / counts rad.

``sensor.encoder_counts`` (counts/rev, 0 = ideal): the measured angle is
round(theta / res) res with res = 2 pi / counts (``simulation.closed_loop.Sensor``; the servo
reads it, so it is part of the loop, the batch simulator and the kernel alike).
"""
from __future__ import annotations

from ._base import Effect


def candidate():
    """A measurement effect: applies when the recorded angle sits on an encoder lattice
    (ctx.lattice) that the model does not quantise to; no free parameter."""
    import math

    from ..diagnosis.candidates import Candidate

    def applies(p, ctx):
        if ctx.lattice is None:
            return "the hub angle is not on an encoder lattice"
        if p.sensor.encoder_counts == ctx.lattice.counts:
            return "the model already quantises the encoder"
        return None

    return Candidate("encoder_quantization", "the encoder quantises the hub angle", "measurement",
                     applies, lambda p, c: {"sensor.encoder_counts": c.lattice.counts},
                     lambda p, c: [], lambda p, c: [{}],
                     lambda p: {"sensor.encoder_counts": float(p.sensor.encoder_counts),
                                "resolution_rad": 2 * math.pi / p.sensor.encoder_counts},
                     "a staircase / uniform noise of one count")


EFFECT = Effect(name="encoder_quantization", doc=__doc__, setting="sensor.encoder_counts",
                candidate=candidate)

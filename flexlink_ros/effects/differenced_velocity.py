"""Differenced velocity: the servo's hub rate is the backward difference of the measured angle.

``sensor.velocity: difference``: theta_dot_k = (theta_m,k - theta_m,k-1) / T over one servo
period T (s) instead of a tachometer reading; a half-period lag of the Kd term
(``simulation.closed_loop``; the kernel's DIFF slot; the batch runs member by member).
"""
from __future__ import annotations

from ._base import Effect


def candidate():
    """A measurement effect: applies when every rate reading is the angle's backward difference
    (ctx.rate_is_difference); no free parameter."""
    from ..diagnosis.candidates import Candidate

    def applies(p, ctx):
        if not ctx.rate_is_difference:
            return "the rate readings are not the backward difference of the angle readings"
        if p.sensor.velocity == "difference":
            return "the model already differences the angle"
        if p.model.type != "flexible":
            return "needs the flexible model (the servo loop)"
        return None

    return Candidate("differenced_velocity", "the hub rate is the encoder angle differenced "
                     "over one servo period (no tachometer)", "measurement", applies,
                     lambda p, c: {"sensor.velocity": "difference"}, lambda p, c: [],
                     lambda p, c: [{}], lambda p: {"period_s": p.servo.period},
                     "rate readings equal to (theta_k - theta_k-1) / T; a half-period lag "
                     "of the Kd term that otherwise looks like an input delay")


EFFECT = Effect(name="differenced_velocity", doc=__doc__, setting="sensor.velocity",
                candidate=candidate)

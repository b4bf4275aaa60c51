"""The first mode's shape: ``model.mode_shape: clamped_free`` instead of eq. 3's polynomial.

The first eigenmode of the clamped beam with the tip mass (Rayleigh-Ritz,
``flexlink_ros/model/flexible.py``, docs/model.md "The first mode's shape") in place of
phi = 3 L x^2 - x^3; every coefficient of the model follows from it.
"""
from __future__ import annotations

from ._base import Effect


def candidate():
    """No free parameter of its own: the shape follows from the link's mass, tip mass and
    stiffness, which the base refit frees. It changes the tip per unit q at large deflection
    (centrifugal coefficient Kc 2.8 % lower, hub coupling Mtq 0.3 % higher on the testbed), so
    it shows on fast, large moves."""
    from ..diagnosis.candidates import Candidate
    from ..model.flexible import FlexibleLinkModel

    def applies(p, ctx):
        if p.model.type != "flexible":
            return "needs the flexible model"
        return None if p.model.mode_shape != "clamped_free" else "already in the model"

    def report(p):
        m = FlexibleLinkModel.from_params(p)
        return {"clamped_frequency_rad_s": m.clamped_frequency,
                "centrifugal_coefficient_kg_m6": m.Kc}

    return Candidate("mode_shape", "the first mode's shape is the clamped-free eigenmode with "
                     "the tip mass (eq. 3 assumes phi = 3 L x^2 - x^3)", "structure", applies,
                     lambda p, c: {"model.mode_shape": "clamped_free"},
                     lambda p, c: [], lambda p, c: [{}], report,
                     "the tip during large, fast deflections (the 90 deg step), at the first "
                     "mode's frequency")


EFFECT = Effect(name="mode_shape", doc=__doc__, setting="model.mode_shape", candidate=candidate)

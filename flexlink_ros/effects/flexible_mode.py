"""The link's flexible mode: ``model.type: flexible`` instead of the rigid second-order model.

The two-coordinate model of eq. 3 (``flexlink_ros/model/flexible.py``, docs/model.md's
equations of motion); as a library entry it is the change from a nominal
``model.type: second_order`` (wn, zeta) to it, with the link's and actuator's parameters refit.
"""
from __future__ import annotations

from ._base import Effect


def candidate():
    """Applies to a second-order nominal model; no free parameter of its own."""
    from ..diagnosis.candidates import Candidate
    from ..model.flexible import FlexibleLinkModel

    def applies(p, ctx):
        return None if p.model.type == "second_order" else "the model already has the flexible mode"

    def report(p):
        m = FlexibleLinkModel.from_params(p)
        return {"clamped_frequency_rad_s": m.clamped_frequency,
                "hub_free_frequency_rad_s": m.hub_free_frequency,
                "link.stiffness_scale": p.link.stiffness_scale}

    return Candidate("flexible_mode", "the link's flexible mode (the model is rigid second-order)",
                     "structure", applies, lambda p, c: {"model.type": "flexible"},
                     lambda p, c: [], lambda p, c: [{}], report,
                     "a vibration near the link's mode after every move")


EFFECT = Effect(name="flexible_mode", doc=__doc__, setting="model.type", candidate=candidate)

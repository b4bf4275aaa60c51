"""Centrifugal stiffening: the spinning link stiffens with theta_dot^2.

``model.centrifugal_stiffening`` (bool): the term Kc theta_dot^2 q of the q row (and, in the
Lagrangian form, the O(q^2) theta-row terms), Kc = -(int rho_bar phi^2 + 2 int rho_bar (r + x)
g) (kg m^6), part of the base model's equations (docs/model.md).
"""
from __future__ import annotations

from ._base import Effect


def candidate():
    """Applies when the nominal model switches it off; no free parameter."""
    from ..diagnosis.candidates import Candidate

    def applies(p, ctx):
        if p.model.type != "flexible":
            return "needs the flexible model"
        return None if not p.model.centrifugal_stiffening else "already in the model"

    return Candidate("centrifugal_stiffening", "centrifugal stiffening of the spinning link",
                     "structure", applies, lambda p, c: {"model.centrifugal_stiffening": True},
                     lambda p, c: [], lambda p, c: [{}], lambda p: {},
                     "in fast motion (the link stiffens with theta_dot^2)")


EFFECT = Effect(name="centrifugal_stiffening", doc=__doc__,
                setting="model.centrifugal_stiffening", candidate=candidate)

"""Cogging: a motor torque periodic in the motor angle.

``effects.cogging``: amplitude a (N m), cycles_per_rev n, phase ph (rad). The motor feels

    tau_cog = -a sin(n theta_motor + ph)                                          [N m]

(theta_motor = theta without backlash; with backlash it acts on the motor side). It enters the
sliding hub's equation and the torque that holds a stuck hub.
"""
from __future__ import annotations

import math

from ..schema import Spec
from ._base import Effect

#: N m, amplitude of the order screen's probe pairs (diagnosis.core._cogging_screen): through
#: Kp about 0.4 mrad, the hub noise's order, small against the 20 mN m Coulomb level
PROBE_AMPLITUDE = 5e-4

SCHEMA = {"amplitude": Spec("float", check="nonneg", unit="N m"),
          "cycles_per_rev": Spec("int", check="positive"),
          "phase": Spec("float", 0.0, unit="rad")}


def coefficients(body, cd, sin) -> dict:
    # + 0.0: a float, for an int count and for a batch's array alike
    return {"cog_a": body["amplitude"], "cog_n": body["cycles_per_rev"] + 0.0,
            "cog_ph": body["phase"]}


def candidate():
    """Applies only when the order screen (ctx.cogging_orders: localisation.cogging_orders
    on exact probe pairs, the hub's rest offsets free) found a significant order; the probes
    are pairs in quadrature (phase 0 and pi/2) for each order of its confidence set (up to
    six), screened on the full likelihood, whose search the null replays; the order is fixed
    from the best, amplitude and phase are free."""
    from ..diagnosis.candidates import Candidate, absent
    from ..diagnosis.fitting import FreeParam

    def applies(p, ctx):
        r = absent("cogging")(p, ctx)
        if r:
            return r
        if not ctx.cogging_orders:
            return "no position-periodic pattern in the residual"
        return None

    def fixed(p, ctx):
        n, a, ph = ctx.cogging_orders[0]
        return {"effects.cogging.cycles_per_rev": n, "effects.cogging.amplitude": 0.0,
                "effects.cogging.phase": ph}

    def free(p, ctx):
        s = max(1e-3, 0.01 * ctx.peak_tau)
        return [FreeParam("effects.cogging.amplitude", s, 0.0, 0.5 * ctx.peak_tau),
                FreeParam("effects.cogging.phase", 1.0, -4 * math.pi, 4 * math.pi)]

    def probes(p, ctx):
        out = []
        for n, a, ph in ctx.cogging_orders[:6]:  # pairs in quadrature, per order
            for phase in (0.0, 0.5 * math.pi):
                out.append({"effects.cogging.cycles_per_rev": n, "effects.cogging.amplitude": a,
                            "effects.cogging.phase": phase})
        return out

    return Candidate("cogging", "a position-periodic motor torque (cogging)", "dynamics",
                     applies, fixed, free, probes,
                     lambda p: {k: float(v) for k, v in (("effects.cogging.amplitude",
                                p.effects["cogging"]["amplitude"]),
                                ("effects.cogging.phase", p.effects["cogging"]["phase"]),
                                ("effects.cogging.cycles_per_rev",
                                 p.effects["cogging"]["cycles_per_rev"]))},
                     "a ripple periodic in the hub angle while it moves",
                     magnitude="effects.cogging.amplitude", quadrature="effects.cogging.phase")


def hypothesis(p) -> dict | None:
    """A ripple of 0.5 mN m at 36 cycles per revolution."""
    if "cogging" in p.effects:
        return None
    return {"effects.cogging.amplitude": 5e-4, "effects.cogging.cycles_per_rev": 36,
            "effects.cogging.phase": 0.0}


EFFECT = Effect(
    name="cogging", doc=__doc__, setting="effects.cogging", schema=SCHEMA,
    coefficients=coefficients, absolute_angle=True, plant_terms=("make_dynamics", "_ExtendedPlant._external"),
    kernel_terms=("_forces", "acc_slide_g", "acc_stuck", "ext_external"),
    kernel_slots=("COG_A", "COG_N", "COG_PH"),
    batch_fields=("effects.cogging.amplitude", "effects.cogging.phase"), candidate=candidate,
    example={"effects.cogging.amplitude": 0.005, "effects.cogging.cycles_per_rev": 12},
    hypothesis=hypothesis, hypothesis_magnitude="effects.cogging.amplitude",
    hypothesis_shapes=tuple({"effects.cogging.cycles_per_rev": n, "effects.cogging.phase": ph}
                            for n in (6, 12, 24, 36) for ph in (0.0, 0.5 * math.pi)
                            if (n, ph) != (36, 0.0)))

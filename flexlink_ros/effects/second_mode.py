"""A second flexible mode: one more modal coordinate q2 coupled to the hub.

``effects.second_mode``: frequency w2 (rad/s, clamped), damping zeta2, coupling c (share of
the first mode's hub coupling Mtq), tip_gain g (its tip per unit q2 over phi(L), either sign).
Modal mass Mqq, stiffness K2 = Mqq w2^2, damping c2 = 2 zeta2 sqrt(K2 Mqq), hub coupling
Mtq2 = c Mtq (units of the first mode's q):

    theta: (J - Kc q^2) theta'' + Mtq q'' + Mtq2 q2'' - 2 Kc q q' theta' = tau - ...
    q2:    Mtq2 theta'' + Mqq q2'' + c2 q2' + K2 q2 = 0,   tip = phi(L) (q + g q2)   [m]

It is linear (no centrifugal or gravity terms: its amplitude is small) and is integrated by the
extended hybrid plant (``plant._ExtendedPlant``), whose RK4 step is bounded so that h w <= 0.3
on the mode's hub-free frequency. For the clamped-free second mode of the testbed link,
normalised to modal mass Mqq, c = 0.16 and g = -0.40.
"""
from __future__ import annotations

from ..schema import Spec
from ._base import Effect

SCHEMA = {"frequency": Spec("float", check="positive", unit="rad/s",
                            doc="clamped frequency of the extra mode"),
          "damping": Spec("float", 0.01, check="nonneg", unit="1"),
          "coupling": Spec("float", check="nonneg", unit="1",
                           doc="its share of the first mode's hub coupling"),
          "tip_gain": Spec("float", 1.0, unit="1",
                           doc="its tip deflection per unit q2 over phi(L) (either "
                           "sign: a higher mode's tip can move against its hub "
                           "coupling)")}

#: A second mode is searched above this multiple of the first mode's clamped frequency: a
#: uniform cantilever's second mode is at >= 6.27 x its first (more with a tip mass), and the
#: first mode's own misfit (its shape, its large-deflection terms) fills the band just above it.
SECOND_MODE_MIN_RATIO = 2.5


def candidate():
    """Frequency, coupling, damping and tip gain free.

    Starts from the resonator screening of the tip residual (ctx.mode_resonances): its
    frequency (the hub-free one the servo leaves ringing, converted to the clamped frequency
    the schema takes), its damping and the sign and size of its tip response c g.
    The tip gain is the screening's magnitude (the tip is linear in it, so the screening's
    rescaling is exact for the tip), with either sign. The frequency reaches 0.95 of the
    recording's Nyquist rate and beyond (40 x the first mode), the damping down to 0.
    """
    import math

    import numpy as np

    from ..diagnosis.candidates import Candidate, absent_all
    from ..diagnosis.fitting import FreeParam
    from ..model.flexible import FlexibleLinkModel

    def cmax(p):
        m = FlexibleLinkModel.from_params(p)
        room = (p.actuator.inertia * 0.5 + m.J - p.actuator.inertia) * m.Mqq / m.Mtq ** 2 - 1.0
        return max(0.05, min(1.5, 0.9 * math.sqrt(max(room, 0.0))))

    def clamped_for(p, w_obs, c):
        """The clamped frequency whose hub-free second-mode frequency (the one a 50 Hz servo's
        hub leaves free to ring) is w_obs at coupling c: at 0.1 % damping a 0.5 % frequency
        error decoheres the ringing within the record."""
        m = FlexibleLinkModel.from_params(p)
        w = w_obs
        for _ in range(6):
            c2 = c * m.Mtq
            M = np.array([[m.J, m.Mtq, c2], [m.Mtq, m.Mqq, 0.0], [c2, 0.0, m.Mqq]])
            K = np.diag([0.0, m.Kqq, m.Mqq * w * w])
            ev = np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(M, K)).real))
            w_hf = float(ev[np.argmin(np.abs(ev - w_obs))])
            if not w_hf > 0:
                break
            w *= w_obs / w_hf
        return float(w)

    def fixed(p, ctx):
        f = ctx.first_mode or 10.0
        return {"effects.second_mode.frequency": 6.0 * f, "effects.second_mode.coupling": 0.0,
                "effects.second_mode.damping": 0.02, "effects.second_mode.tip_gain": 1.0}

    def free(p, ctx):
        f = ctx.first_mode or 10.0
        w0 = ctx.mode_resonances[0][0] if ctx.mode_resonances else 6.0 * f
        return [FreeParam("effects.second_mode.frequency", 0.02 * w0, 2.0 * f,
                          max(40.0 * f, 2.0 * w0)),
                FreeParam("effects.second_mode.coupling", 0.2, 0.0, cmax(p)),
                FreeParam("effects.second_mode.damping", 0.005, 0.0, 0.5),
                FreeParam("effects.second_mode.tip_gain", 0.5, -5.0, 5.0)]

    def probes(p, ctx):
        f = ctx.first_mode or 10.0
        c0 = min(0.2, cmax(p))
        res = [(w, cg, z) for w, cg, z in ctx.mode_resonances
               if w > SECOND_MODE_MIN_RATIO * f][:2]
        if res:
            return [{"effects.second_mode.frequency": clamped_for(p, w, c0),
                     "effects.second_mode.coupling": c0,
                     "effects.second_mode.damping": z,
                     "effects.second_mode.tip_gain": max(-5.0, min(5.0, cg / c0))}
                    for w, cg, z in res]
        freqs = [w for w in ctx.residual_peaks if w > SECOND_MODE_MIN_RATIO * f][:2] or [
            3.5 * f, 6.0 * f]
        return [{"effects.second_mode.frequency": w, "effects.second_mode.coupling": c0,
                 "effects.second_mode.damping": 0.02, "effects.second_mode.tip_gain": 1.0}
                for w in freqs]

    return Candidate("second_mode", "a second flexible mode of the link", "dynamics",
                     absent_all("second_mode", "stribeck"), fixed, free, probes,
                     lambda p: {f"effects.second_mode.{k}": float(v)
                                for k, v in p.effects["second_mode"].items()},
                     "a fast oscillation after each change of torque (the tip residual's "
                     "spectrum)",
                     magnitude="effects.second_mode.tip_gain", signed=True)


def hypothesis(p) -> dict | None:
    """A mode at 75 rad/s with coupling 0.08 and 1 % damping (not beside Stribeck friction)."""
    if "second_mode" in p.effects or "stribeck" in p.effects:
        return None
    return {"effects.second_mode.frequency": 75.0, "effects.second_mode.coupling": 0.08,
            "effects.second_mode.damping": 0.01}


EFFECT = Effect(
    name="second_mode", doc=__doc__, setting="effects.second_mode", schema=SCHEMA,
    extended=True,
    plant_terms=("_ExtendedPlant", "_ExtendedPlant._solve", "_ExtendedPlant._step_bound",
                 "Plant.state"),
    kernel_terms=("ext_solve", "ext_acc_one", "ext_rk4", "advance"),
    kernel_slots=("M2", "K2", "C2", "MTQ2", "TIP2"),
    batch_reason="it adds states (q2, q2') that the vectorised batch step does not have; "
    "simulate_batch runs one simulate per member (the compiled kernel when it is there)",
    candidate=candidate,
    example={"effects.second_mode.frequency": 80.0, "effects.second_mode.coupling": 0.15,
             "effects.second_mode.tip_gain": -0.4},
    hypothesis=hypothesis,
    hypothesis_magnitude="effects.second_mode.coupling",
    hypothesis_shapes=tuple({"effects.second_mode.frequency": f} for f in (55.0, 100.0)))

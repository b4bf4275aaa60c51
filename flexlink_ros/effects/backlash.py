"""Backlash: a dead band between motor and hub, rigid or inside a compliant gear mesh.

``effects.backlash``: width w (rad, total dead band), motor_fraction f (0 < f < 1),
mesh_frequency wm (rad/s, 0 = rigid), mesh_damping zeta_m. The actuator inertia Jm is split:
Jr = f Jm turns with the motor, the rest stays with the hub and link. Motor torque, viscous
and Coulomb friction (stiction) and cogging act on the motor; gravity and the link act on the
hub; the encoder reads the hub. It adds the states delta = theta_motor - theta in [-w/2, w/2]
and the motor rate, integrated by the extended hybrid plant (``plant._ExtendedPlant``):

* rigid (wm = 0): in contact motor and hub move as one body; the contact is left when the
  contact torque would have to pull; in the gap they move independently (the hub without
  friction); the gap closes with an inelastic impact that conserves angular momentum.
* compliant (wm > 0): Kelvin-Voigt contact, mesh torque k (delta - c w/2) + c_m delta' with
  k = Jr wm^2 (N m/rad) and c_m = 2 zeta_m sqrt(k Jr) (N m s/rad); contact onset and loss
  are located like stick-slip events. The compiled kernel has the rigid form only.
"""
from __future__ import annotations

import math

from ..schema import Spec
from ._base import Effect

SCHEMA = {"width": Spec("float", check="nonneg", unit="rad",
                        doc="total dead band between motor and hub"),
          "motor_fraction": Spec("float", 0.5, check="positive", unit="1",
                                 doc="share of actuator.inertia on the motor side of the "
                                 "gap, 0 < f < 1"),
          "mesh_frequency": Spec("float", 0.0, check="nonneg", unit="rad/s",
                                 doc="locked-mesh frequency sqrt(k / (motor_fraction Jm)) "
                                 "of a compliant mesh (motor ringing, hub held); 0 = rigid"),
          "mesh_damping": Spec("float", 0.1, check="nonneg", unit="1",
                               doc="damping ratio of the locked mesh, "
                               "c = 2 zeta sqrt(k motor_fraction Jm)")}

#: Compliant-mesh backlash: where the start of the locked-mesh frequency comes from when the
#: recording cannot resolve it, and the motor side's share of Jm (not fitted: see candidate).
MESH_FREQUENCY_START = 2 * math.pi * 60.0   # rad/s, a small spur stage on a lab DC servo
MESH_MOTOR_FRACTION = 0.8                   # rotor and pinion carry most of Jm
MESH_DAMPING_START = 0.1                    # a lubricated metal mesh


def kernel_skips(body) -> str | None:
    """The kernel has the rigid dead band only."""
    if float(body.get("mesh_frequency", 0.0) or 0.0) > 0.0:
        return "a compliant mesh: the reference's two-body contact, not in the kernel"
    return None


def mesh_start(ctx) -> float:
    """Starting locked-mesh frequency, rad/s: the strongest residual peak above 2 pi 30 Hz when
    the recording resolves one (below its Nyquist rate), else MESH_FREQUENCY_START."""
    peaks = [w for w in ctx.residual_peaks if w > 2 * math.pi * 30.0]
    return peaks[0] if peaks else MESH_FREQUENCY_START


def candidate():
    """Two forms, chosen by the screening: a rigid dead band (an inelastic impact closes the
    gap) and a dead band inside a compliant mesh (Kelvin-Voigt contact with locked-mesh
    frequency and damping ratio; the contact bounces with restitution
    exp(-pi zeta / sqrt(1 - zeta^2)), 0.73 at zeta = 0.1, which a rigid dead band can only
    imitate with a wrong width). Rigid: width free. Compliant: width, mesh frequency and mesh
    damping free, motor_fraction fixed at MESH_MOTOR_FRACTION (one more slow column, and at a
    50 Hz recording it trades off against the mesh frequency).
    """
    from ..diagnosis.candidates import DEG, Candidate, absent_all
    from ..diagnosis.fitting import FreeParam

    def compliant(p):
        bl = p.effects.get("backlash")
        return bl is None or bl.get("mesh_frequency", 0.0) > 0.0

    def free(p, ctx):
        out = [FreeParam("effects.backlash.width", 0.3 * DEG, 0.0, 5.0 * DEG)]
        if compliant(p):
            w0 = mesh_start(ctx)
            out += [FreeParam("effects.backlash.mesh_frequency", w0, 0.25 * w0, 4.0 * w0),
                    FreeParam("effects.backlash.mesh_damping", MESH_DAMPING_START, 0.01, 1.5)]
        return out

    def probes(p, ctx):
        rigid = [{"effects.backlash.width": a * DEG} for a in (0.02, 0.1, 0.5)]
        w0 = mesh_start(ctx)
        mesh = [{"effects.backlash.width": a * DEG, "effects.backlash.mesh_frequency": w0,
                 "effects.backlash.mesh_damping": MESH_DAMPING_START,
                 "effects.backlash.motor_fraction": MESH_MOTOR_FRACTION} for a in (0.03, 0.1)]
        return rigid + mesh

    def report(p):
        bl = p.effects["backlash"]
        out = {"effects.backlash.width": bl["width"]}
        if bl.get("mesh_frequency", 0.0) > 0.0:
            out.update({"effects.backlash.mesh_frequency": bl["mesh_frequency"],
                        "effects.backlash.mesh_damping": bl["mesh_damping"],
                        "effects.backlash.motor_fraction": bl["motor_fraction"]})
        return out

    return Candidate("backlash", "a dead band between motor and hub (rigid, or inside a "
                     "compliant gear mesh)", "dynamics",
                     absent_all("backlash", "stribeck"),
                     lambda p, c: {"effects.backlash.width": 0.0}, free, probes, report,
                     "at torque reversals and when the hub should hold still",
                     magnitude="effects.backlash.width")


def hypothesis(p) -> dict | None:
    """A rigid dead band of 0.03 deg (not beside Stribeck friction: the plant lacks that)."""
    if "backlash" in p.effects or "stribeck" in p.effects:
        return None
    return {"effects.backlash.width": 0.03 * (math.pi / 180.0)}


EFFECT = Effect(
    name="backlash", doc=__doc__, setting="effects.backlash", schema=SCHEMA, extended=True,
    plant_terms=("_ExtendedPlant", "_ExtendedPlant._transition", "_ExtendedPlant.guards",
                 "_ExtendedPlant.deriv_compliant", "_ExtendedPlant._make_compliant"),
    kernel_terms=("ext_deriv", "ext_acc_gap", "ext_rk4", "ext_guards", "ext_transition"),
    kernel_slots=("GAP", "JR", "JH", "JE"), kernel_skips=kernel_skips,
    batch_reason="it adds states (motor - hub angle, motor rate) that the vectorised batch "
    "step does not have; simulate_batch runs one simulate per member (the compiled kernel "
    "when it is there)",
    candidate=candidate, example={"effects.backlash.width": 0.01},
    hypothesis=hypothesis, hypothesis_magnitude="effects.backlash.width")

"""The library of candidate effects: physics the nominal model may have left out.

Each candidate is a model augmentation with parameters, written in the project's parameter
schema, so that a winning candidate is simply a change of the parameter file:

==========================  =============================================  ===================
identifier                  augmentation                                   parameters
==========================  =============================================  ===================
coulomb_friction            actuator.coulomb when the nominal has 0         cd, N m
stiction                    effects.stiction: breakaway above sliding       breakaway, N m
stribeck                    effects.stribeck: friction falling from a       static, N m;
                            static level to cd with speed                   velocity, rad/s
backlash                    effects.backlash: dead band motor/hub, rigid    width, rad;
                            or in a compliant mesh                          mesh frequency,
                                                                            damping
torque_saturation           effects.torque_saturation                       limit, N m
input_delay                 effects.input_delay                             delay, s
flexible_mode               model.type: flexible (nominal second-order)     link/actuator refit
second_mode                 effects.second_mode                             frequency, coupling,
                                                                            damping, tip gain
centrifugal_stiffening      model.centrifugal_stiffening: true              (none)
encoder_quantization        sensor.encoder_counts (measurement effect)      counts/rev
differenced_velocity        sensor.velocity: difference (measurement)       (none)
gravity                     effects.gravity: tilted axis                    tilt, rad
cogging                     effects.cogging: position-periodic torque       amplitude, phase,
                                                                            cycles_per_rev
==========================  =============================================  ===================

A candidate provides: when it applies (``applicable``), the fixed settings that switch it on
(``fixed``), the parameters a refit estimates (``free``), a handful of trial values for the
cheap screening stage (``probes``), and the figures it reports (``report``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..model.flexible import FlexibleLinkModel
from ..params import Params
from .data import Lattice
from .fitting import FreeParam

DEG = math.pi / 180.0


@dataclass
class Context:
    """What the candidates need to know about the data and the current model."""

    peak_tau: float                 # N m, largest recorded |tau|
    kp: float                       # N m/rad
    theta_span: float               # rad, range of the recorded hub angle
    first_mode: float               # rad/s, clamped frequency of the current model's mode (0: none)
    residual_peaks: list[float]     # rad/s, spectral peaks of the residual (strongest first)
    lattice: Lattice | None
    cogging_orders: list[tuple[int, float, float]] = field(default_factory=list)
    # (cycles_per_rev, amplitude N m, phase rad) from the regressor screening, best first
    rate_is_difference: bool = False  # every rate reading is the angle's backward difference
    mode_resonances: list[tuple[float, float, float]] = field(default_factory=list)
    # (frequency rad/s, tip response coefficient c g, damping ratio) of the resonator
    # screening of the tip residual (localisation.mode_resonances), best first


@dataclass
class Candidate:
    """One effect of the library (see the module docstring)."""

    name: str
    summary: str
    kind: str                                        # 'dynamics', 'structure', 'measurement'
    applies: Callable[[Params, Context], str | None]  # None: applicable; else the reason not
    fixed: Callable[[Params, Context], dict]          # settings that switch the effect on
    free: Callable[[Params, Context], list[FreeParam]]
    probes: Callable[[Params, Context], list[dict]]   # trial values of the free effect params
    report: Callable[[Params], dict]                  # the effect's figures in the fitted model
    signature: str = ""                               # where it shows, for the evidence text
    magnitude: str | None = None   # the parameter that scales the effect (screening rescales it)
    signed: bool = False           # the magnitude may change sign (gravity's tilt)
    quadrature: str | None = None  # phase parameter: probes come in pairs at phase 0 and pi/2

    def applicable(self, params: Params, ctx: Context) -> str | None:
        return self.applies(params, ctx)


def _flex(params: Params) -> str | None:
    return None if params.model.type == "flexible" else "needs the flexible model"


def _absent(effect: str):
    def f(params: Params, ctx: Context) -> str | None:
        if params.model.type != "flexible":
            return "needs the flexible model"
        if effect in params.effects:
            return f"effects.{effect} is already in the model"
        return None
    return f


def _absent_all(*effects: str):
    """Applicable when none of effects is in the model (they exclude each other)."""
    def f(params: Params, ctx: Context) -> str | None:
        if params.model.type != "flexible":
            return "needs the flexible model"
        for e in effects:
            if e in params.effects:
                return f"effects.{e} is already in the model"
        return None
    return f


def _first_field(effect, field_name):
    return lambda p: {field_name: float(p.effects[effect][field_name.split(".")[-1]])} \
        if effect in p.effects else {}


# -- the candidates -------------------------------------------------------------------------

def _coulomb() -> Candidate:
    def applies(p, ctx):
        if p.model.type != "flexible":
            return "needs the flexible model"
        return None if p.actuator.coulomb == 0.0 else "the model already has Coulomb friction"

    def free(p, ctx):
        s = max(ctx.kp * 0.5 * DEG, 1e-4)
        return [FreeParam("actuator.coulomb", s, 0.0, max(0.5 * ctx.peak_tau, 10 * s))]

    def probes(p, ctx):
        return [{"actuator.coulomb": ctx.kp * a * DEG} for a in (0.15, 0.6, 2.0)]

    return Candidate("coulomb_friction", "Coulomb (sliding) friction on the hub", "dynamics",
                     applies, lambda p, c: {}, free, probes,
                     lambda p: {"actuator.coulomb": p.actuator.coulomb},
                     "the hub stops short of the command (stiction band) and at reversals",
                     magnitude="actuator.coulomb")


def _on_a_sliding_level(*effects: str):
    """Absent ``effects`` and a model with Coulomb friction: a static level is an excess over
    the sliding level, so with cd = 0 Coulomb friction is named first (then this, on top)."""
    absent = _absent_all(*effects)

    def f(params: Params, ctx: Context) -> str | None:
        why = absent(params, ctx)
        if why:
            return why
        if params.actuator.coulomb <= 0.0:
            return "the model has no Coulomb friction to add a static level to"
        return None
    return f


def _stiction() -> Candidate:
    def scale(p, ctx):
        return max(p.actuator.coulomb, ctx.kp * 0.3 * DEG)

    def fixed(p, ctx):
        return {"effects.stiction.breakaway": p.actuator.coulomb}

    def free(p, ctx):
        s = scale(p, ctx)
        return [FreeParam("effects.stiction.excess", s, 0.0, 10 * s)]

    def probes(p, ctx):
        s = scale(p, ctx)
        return [{"effects.stiction.excess": s * a} for a in (0.3, 1.0, 2.5)]

    return Candidate("stiction", "static friction (breakaway) above the sliding level",
                     "dynamics", _on_a_sliding_level("stiction", "stribeck"), fixed, free,
                     probes,
                     lambda p: {"effects.stiction.breakaway": p.effects["stiction"]["breakaway"]},
                     "the hub stays stuck longer before it moves, at breakaway",
                     magnitude="effects.stiction.excess")


def _stribeck() -> Candidate:
    """effects.stribeck: d (cd + (fs - cd) exp(-(w/vs)^2)) while sliding, breakaway at fs.

    Free: the excess fs - cd (like stiction's, so that a refit of cd keeps it) and vs.
    """
    def scale(p, ctx):
        return max(p.actuator.coulomb, ctx.kp * 0.3 * DEG)

    def fixed(p, ctx):
        return {"effects.stribeck.static": p.actuator.coulomb, "effects.stribeck.velocity": 0.05}

    def free(p, ctx):
        s = scale(p, ctx)
        return [FreeParam("effects.stribeck.excess", s, 0.0, 10 * s),
                FreeParam("effects.stribeck.velocity", 0.05, 0.002, 2.0)]

    def probes(p, ctx):
        s = scale(p, ctx)
        # the excess is rescaled by the screening; vs, the curve's width, is probed
        return [{"effects.stribeck.excess": s * a, "effects.stribeck.velocity": vs}
                for a, vs in ((0.3, 0.05), (1.0, 0.05), (2.5, 0.05), (1.0, 0.01), (1.0, 0.25))]

    return Candidate("stribeck", "Stribeck friction: a static level that fades to the sliding "
                     "level with speed", "dynamics",
                     _on_a_sliding_level("stribeck", "stiction", "backlash", "second_mode"),
                     fixed, free, probes,
                     lambda p: {"effects.stribeck.static": p.effects["stribeck"]["static"],
                                "effects.stribeck.velocity": p.effects["stribeck"]["velocity"]},
                     "the hub stays stuck longer before it moves, and friction is higher at low "
                     "speed (slow approaches, reversals)",
                     magnitude="effects.stribeck.excess")


#: Compliant-mesh backlash: where the start of the locked-mesh frequency comes from when the
#: recording cannot resolve it, and the motor side's share of Jm (not fitted: see _backlash).
MESH_FREQUENCY_START = 2 * math.pi * 60.0   # rad/s, a small spur stage on a lab DC servo
MESH_MOTOR_FRACTION = 0.8                   # rotor and pinion carry most of Jm
MESH_DAMPING_START = 0.1                    # a lubricated metal mesh


def _mesh_start(ctx: Context) -> float:
    """Starting locked-mesh frequency, rad/s: the strongest residual peak above 2 pi 30 Hz when
    the recording resolves one (below its Nyquist rate), else MESH_FREQUENCY_START."""
    peaks = [w for w in ctx.residual_peaks if w > 2 * math.pi * 30.0]
    return peaks[0] if peaks else MESH_FREQUENCY_START


def _backlash() -> Candidate:
    """effects.backlash in two forms, chosen by the screening: a rigid dead band (an inelastic
    impact closes the gap) and a dead band inside a compliant mesh (Kelvin-Voigt contact with
    locked-mesh frequency and damping ratio; the contact bounces with restitution
    exp(-pi zeta / sqrt(1 - zeta^2)), 0.73 at zeta = 0.1, which a rigid dead band can only
    imitate with a wrong width). Rigid: width free. Compliant: width, mesh frequency and mesh
    damping free, motor_fraction fixed at MESH_MOTOR_FRACTION (one more slow column, and at a
    50 Hz recording it trades off against the mesh frequency).
    """
    def compliant(p):
        bl = p.effects.get("backlash")
        return bl is None or bl.get("mesh_frequency", 0.0) > 0.0

    def free(p, ctx):
        out = [FreeParam("effects.backlash.width", 0.3 * DEG, 0.0, 5.0 * DEG)]
        if compliant(p):
            w0 = _mesh_start(ctx)
            out += [FreeParam("effects.backlash.mesh_frequency", w0, 0.25 * w0, 4.0 * w0),
                    FreeParam("effects.backlash.mesh_damping", MESH_DAMPING_START, 0.01, 1.5)]
        return out

    def probes(p, ctx):
        rigid = [{"effects.backlash.width": a * DEG} for a in (0.02, 0.1, 0.5)]
        w0 = _mesh_start(ctx)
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
                     _absent_all("backlash", "stribeck"),
                     lambda p, c: {"effects.backlash.width": 0.0}, free, probes, report,
                     "at torque reversals and when the hub should hold still",
                     magnitude="effects.backlash.width")


#: Trial limits as fractions of the largest recorded torque command. A clip shows only on the
#: few periods where the command exceeds it, so its effect grows steeply below the peak and a
#: coarse grid steps over a limit a few per cent under it; the grid is dense near 1.
SATURATION_FRACTIONS = (0.99, 0.975, 0.96, 0.94, 0.91, 0.87, 0.8, 0.7, 0.6)


def _saturation() -> Candidate:
    def free(p, ctx):
        return [FreeParam("effects.torque_saturation.limit", ctx.peak_tau, 0.1 * ctx.peak_tau,
                          2.0 * ctx.peak_tau)]

    def probes(p, ctx):
        return [{"effects.torque_saturation.limit": ctx.peak_tau * a}
                for a in SATURATION_FRACTIONS]

    return Candidate("torque_saturation", "the amplifier limits the motor torque", "dynamics",
                     _absent("torque_saturation"),
                     lambda p, c: {"effects.torque_saturation.limit": c.peak_tau * 10}, free,
                     probes,
                     lambda p: {"effects.torque_saturation.limit":
                                p.effects["torque_saturation"]["limit"]},
                     "at the start of fast moves, where the servo asks for the most torque")


def _delay() -> Candidate:
    def free(p, ctx):
        return [FreeParam("effects.input_delay.delay", 0.01, 0.0, 0.1)]

    def probes(p, ctx):
        return [{"effects.input_delay.delay": d} for d in (0.001, 0.005, 0.02)]

    return Candidate("input_delay", "a transport delay of the torque command", "dynamics",
                     _absent("input_delay"), lambda p, c: {"effects.input_delay.delay": 0.0},
                     free, probes,
                     lambda p: {"effects.input_delay.delay": p.effects["input_delay"]["delay"]},
                     "during fast motion (a phase lag growing with frequency)",
                     magnitude="effects.input_delay.delay")


def _gravity() -> Candidate:
    def free(p, ctx):
        return [FreeParam("effects.gravity.tilt", 0.05, -math.pi / 2, math.pi / 2)]

    def probes(p, ctx):
        return [{"effects.gravity.tilt": t} for t in (0.01, 0.05)]

    return Candidate("gravity", "the axis is tilted: gravity pulls the link", "dynamics",
                     _absent("gravity"), lambda p, c: {"effects.gravity.tilt": 0.0}, free,
                     probes, lambda p: {"effects.gravity.tilt": p.effects["gravity"]["tilt"]},
                     "a position-dependent offset, largest where sin(theta) is",
                     magnitude="effects.gravity.tilt", signed=True)


def _cogging() -> Candidate:
    def applies(p, ctx):
        r = _absent("cogging")(p, ctx)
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


#: A second mode is searched above this multiple of the first mode's clamped frequency: a
#: uniform cantilever's second mode is at >= 6.27 x its first (more with a tip mass), and the
#: first mode's own misfit (its shape, its large-deflection terms) fills the band just above it.
SECOND_MODE_MIN_RATIO = 2.5


def _second_mode() -> Candidate:
    """effects.second_mode: frequency, coupling, damping and tip gain free.

    Starts from the resonator screening of the tip residual (ctx.mode_resonances): its
    frequency (the hub-free one the servo leaves ringing, converted to the clamped frequency
    the schema takes), its damping and the sign and size of its tip response c g.
    The tip gain is the screening's magnitude (the tip is linear in it, so the screening's
    rescaling is exact for the tip), with either sign. The frequency reaches 0.95 of the
    recording's Nyquist rate and beyond (40 x the first mode), the damping down to 0.
    """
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
                     _absent_all("second_mode", "stribeck"), fixed, free, probes,
                     lambda p: {f"effects.second_mode.{k}": float(v)
                                for k, v in p.effects["second_mode"].items()},
                     "a fast oscillation after each change of torque (the tip residual's "
                     "spectrum)",
                     magnitude="effects.second_mode.tip_gain", signed=True)


def _centrifugal() -> Candidate:
    def applies(p, ctx):
        if p.model.type != "flexible":
            return "needs the flexible model"
        return None if not p.model.centrifugal_stiffening else "already in the model"

    return Candidate("centrifugal_stiffening", "centrifugal stiffening of the spinning link",
                     "structure", applies, lambda p, c: {"model.centrifugal_stiffening": True},
                     lambda p, c: [], lambda p, c: [{}], lambda p: {},
                     "in fast motion (the link stiffens with theta_dot^2)")


def _flexible_mode() -> Candidate:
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


def _encoder() -> Candidate:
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


def _velocity() -> Candidate:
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


def library() -> list[Candidate]:
    """Every candidate effect, in a fixed order."""
    return [_coulomb(), _stiction(), _stribeck(), _backlash(), _saturation(), _delay(),
            _flexible_mode(), _second_mode(), _centrifugal(), _encoder(), _gravity(), _cogging(),
            _velocity()]


CANDIDATE_NAMES = tuple(c.name for c in library())


def apply_values(params: Params, values: dict) -> Params:
    """params with dotted values set; understands the stiction and Stribeck excess over sliding
    friction (static level = cd + excess, kept when cd changes)."""
    upd = {}
    excess = None
    st_excess = None
    for k, v in values.items():
        if k == "effects.stiction.excess":
            excess = float(v)
        elif k == "effects.stribeck.excess":
            st_excess = float(v)
        elif k in ("sensor.encoder_counts", "effects.cogging.cycles_per_rev"):
            upd[k] = int(round(v))
        elif k in ("model.type", "model.centrifugal_stiffening", "sensor.velocity"):
            upd[k] = v
        else:
            upd[k] = float(v)
    if excess is not None or ("stiction" in params.effects and "actuator.coulomb" in upd):
        cd = upd.get("actuator.coulomb", params.actuator.coulomb)
        if excess is None:
            excess = max(params.effects["stiction"]["breakaway"] - params.actuator.coulomb, 0.0)
        upd["effects.stiction.breakaway"] = cd + max(excess, 0.0)
    if st_excess is not None or ("stribeck" in params.effects and "actuator.coulomb" in upd):
        cd = upd.get("actuator.coulomb", params.actuator.coulomb)
        if st_excess is None:
            st_excess = max(params.effects["stribeck"]["static"] - params.actuator.coulomb, 0.0)
        upd["effects.stribeck.static"] = cd + max(st_excess, 0.0)
    return params.replace(upd)


def current_value(params: Params, name: str) -> float:
    """Value of a free parameter name in params (including the virtual stiction excess)."""
    if name == "effects.stiction.excess":
        return params.effects["stiction"]["breakaway"] - params.actuator.coulomb
    if name == "effects.stribeck.excess":
        return params.effects["stribeck"]["static"] - params.actuator.coulomb
    return float(params.get(name))


def base_free(params: Params, ctx: Context, names: Sequence[str] | None = None) -> list[FreeParam]:
    """The nominal model's physical parameters refitted before any effect is tried.

    Defaults: the second-order model's wn and zeta; for the flexible model the actuator's
    inertia and viscous friction, its Coulomb friction when the nominal has some (a zero is a
    structural choice: adding friction is the candidate coulomb_friction), and the link's
    stiffness scale, structural damping and tip mass.
    """
    if params.model.type == "second_order":
        default = ["second_order.wn", "second_order.zeta"]
    else:
        default = ["actuator.inertia", "actuator.viscous", "link.stiffness_scale",
                   "link.structural_damping", "link.tip_mass"]
        if params.actuator.coulomb > 0:
            default.insert(2, "actuator.coulomb")
    names = list(names) if names is not None else default
    return [free_param(params, n, ctx) for n in names]


def free_param(params: Params, name: str, ctx: Context) -> FreeParam:
    """Scale and bounds of one physical parameter around its value in params."""
    v = current_value(params, name)
    rules = {
        "actuator.inertia": (v, 0.2 * v, 5.0 * v),
        "actuator.viscous": (max(v, 1e-3), 0.0, 20 * max(v, 1e-3) + 0.05),
        "actuator.coulomb": (max(v, 1e-3), 0.0, max(10 * v, 0.5 * ctx.peak_tau)),
        "link.stiffness_scale": (v, 0.25 * v, 4.0 * v),
        "link.structural_damping": (max(v, 0.005), 0.0, 0.3),
        "link.tip_mass": (max(v, 0.01), 0.0, 10 * max(v, 0.01) + 0.2),
        "second_order.wn": (v, 0.2 * v, 5.0 * v),
        "second_order.zeta": (max(v, 0.05), 0.0, 3.0),
        "servo.kp": (v, 0.2 * v, 5 * v),
        "servo.kd": (max(v, 1e-3), 0.0, 20 * max(v, 1e-3)),
        "link.hub_radius": (max(v, 1e-3), 0.0, 5 * max(v, 0.01)),
    }
    if name in rules:
        s, lo, hi = rules[name]
    else:
        s = max(abs(v), 1e-3)
        lo, hi = (0.0 if v >= 0 else v - 20 * s), v + 20 * s
    return FreeParam(name, float(s), float(lo), float(hi))

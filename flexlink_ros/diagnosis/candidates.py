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
mode_shape                  model.mode_shape: clamped_free (the first       (none)
                            mode's shape, not eq. 3's polynomial)
encoder_quantization        sensor.encoder_counts (measurement effect)      counts/rev
differenced_velocity        sensor.velocity: difference (measurement)       (none)
gravity                     effects.gravity: tilted axis                    tilt, rad
cogging                     effects.cogging: position-periodic torque       amplitude, phase,
                                                                            cycles_per_rev
==========================  =============================================  ===================

A candidate provides: when it applies (``applicable``), the fixed settings that switch it on
(``fixed``), the parameters a refit estimates (``free``), a handful of trial values for the
cheap screening stage (``probes``), and the figures it reports (``report``).

Each candidate is defined in its effect's module, ``flexlink_ros/effects/<name>.py``, beside
the effect's schema, plant numbers and documentation; :func:`library` collects them from the
registry (``flexlink_ros.effects``). This module keeps what they share: :class:`Context`,
:class:`Candidate`, the applicability helpers and the free-parameter rules.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

from .. import effects as _effects
from ..effects import backlash as _backlash
from ..effects import second_mode as _second_mode
from ..effects import torque_saturation as _torque_saturation
from ..params import Params
from .data import Lattice
from .fitting import FreeParam

DEG = math.pi / 180.0

# Constants of single candidates, defined in their effect modules (names kept here).
MESH_FREQUENCY_START = _backlash.MESH_FREQUENCY_START
MESH_MOTOR_FRACTION = _backlash.MESH_MOTOR_FRACTION
MESH_DAMPING_START = _backlash.MESH_DAMPING_START
SATURATION_FRACTIONS = _torque_saturation.SATURATION_FRACTIONS
SECOND_MODE_MIN_RATIO = _second_mode.SECOND_MODE_MIN_RATIO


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
    # (cycles_per_rev, amplitude N m, phase rad): the order screen's set, best first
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


def absent(effect: str):
    """Applicable when ``effect`` is not in the (flexible) model."""
    def f(params: Params, ctx: Context) -> str | None:
        if params.model.type != "flexible":
            return "needs the flexible model"
        if effect in params.effects:
            return f"effects.{effect} is already in the model"
        return None
    return f


def absent_all(*effects: str):
    """Applicable when none of effects is in the model (they exclude each other)."""
    def f(params: Params, ctx: Context) -> str | None:
        if params.model.type != "flexible":
            return "needs the flexible model"
        for e in effects:
            if e in params.effects:
                return f"effects.{e} is already in the model"
        return None
    return f


def on_a_sliding_level(*effects: str):
    """Absent ``effects`` and a model with Coulomb friction: a static level is an excess over
    the sliding level, so with cd = 0 Coulomb friction is named first (then this, on top)."""
    absent_ = absent_all(*effects)

    def f(params: Params, ctx: Context) -> str | None:
        why = absent_(params, ctx)
        if why:
            return why
        if params.actuator.coulomb <= 0.0:
            return "the model has no Coulomb friction to add a static level to"
        return None
    return f


def library() -> list[Candidate]:
    """Every candidate effect, in a fixed order (``effects.LIBRARY_ORDER``)."""
    return _effects.candidates()


CANDIDATE_NAMES = tuple(c.name for c in library())

#: The virtual free parameters effects.<name>.excess: a static level given as its excess over
#: actuator.coulomb (``Effect.excess_of``: stiction's breakaway, Stribeck's static level).
_EXCESS = {f"effects.{name}.excess": (name, e.excess_of)
           for name, e in _effects.EFFECTS.items() if e.excess_of}
_INT_VALUES = ("sensor.encoder_counts",) + _effects.int_fields()


def apply_values(params: Params, values: dict) -> Params:
    """params with dotted values set; understands the stiction and Stribeck excess over sliding
    friction (static level = cd + excess, kept when cd changes)."""
    upd = {}
    excess = dict.fromkeys(_EXCESS)
    for k, v in values.items():
        if k in _EXCESS:
            excess[k] = float(v)
        elif k in _INT_VALUES:
            upd[k] = int(round(v))
        elif k in ("model.type", "model.centrifugal_stiffening", "sensor.velocity",
                   "model.mode_shape"):
            upd[k] = v
        else:
            upd[k] = float(v)
    for key, (name, level) in _EXCESS.items():
        ex = excess[key]
        if ex is not None or (name in params.effects and "actuator.coulomb" in upd):
            cd = upd.get("actuator.coulomb", params.actuator.coulomb)
            if ex is None:
                ex = max(params.effects[name][level] - params.actuator.coulomb, 0.0)
            upd[f"effects.{name}.{level}"] = cd + max(ex, 0.0)
    return params.replace(upd)


def current_value(params: Params, name: str) -> float:
    """Value of a free parameter name in params (including the virtual stiction excess)."""
    if name in _EXCESS:
        effect, level = _EXCESS[name]
        return params.effects[effect][level] - params.actuator.coulomb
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

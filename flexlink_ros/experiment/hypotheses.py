"""Competing hypotheses: the nominal model and the model plus one candidate effect.

A hypothesis is a full parameter set (the project's one schema), so its predicted output is a
simulation of it. Two sources:

* :func:`hypotheses_from_report`: a diagnosis report.json. The base is the report's improved
  model (its accepted findings); every candidate row of the last selection round that was
  applicable and screened or refitted becomes "base + that effect" at its fitted value (refit)
  or its best screening probe: these are the effects the data could not decide.
* :func:`default_hypotheses`: the model alone. The base is the model; the effects are the
  diagnosis candidate library's at magnitudes small against the sensor noise (the cases the
  standard manoeuvres leave undetected: a breakaway 10 % above the sliding level (sticking,
  and as a Stribeck curve fading over 0.05 rad/s), a backlash
  of 0.03 deg, a 1 ms delay, a second mode at 75 rad/s with coupling 0.08, a tilt of 1 mrad,
  a cogging ripple of 0.5 mN m).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .. import effects as _effects
from ..diagnosis.candidates import CANDIDATE_NAMES, apply_values
from ..errors import FlexlinkError, ParameterError
from ..params import Params, params_from_dict

DEG = math.pi / 180.0


class ExperimentError(FlexlinkError, ValueError):
    """The experiment cannot be designed (bad hypotheses, bad settings)."""


@dataclass
class Hypothesis:
    """One model of the testbed: ``params`` simulates it; ``effect`` None is the base model."""

    name: str
    params: Params
    effect: str | None = None
    values: dict = field(default_factory=dict)   # dotted field -> value that switches it on
    #: other Hypotheses of the same effect (shapes it may have: a family); the design
    #: scores the mean D over the members
    alternatives: list = field(default_factory=list)
    #: detection criterion: the model this one is detected against (None: the base), e.g.
    #: the mode shape once a second mode is in the model (:func:`conditional_hypotheses`)
    reference: "Hypothesis | None" = None
    #: dotted fields of ``reference`` refitted with the nuisance when detecting against it
    #: (the finder refits an accepted effect's parameters with every later candidate)
    refit: tuple = ()
    #: detection criterion: its acceptance level in units of the design's (the finder's
    #: threshold can be higher: its screening null's look-elsewhere cost grows with the
    #: command's high-frequency content)
    level_factor: float = 1.0

    def as_dict(self) -> dict:
        d = {"name": self.name, "effect": self.effect, "values": dict(self.values)}
        if self.alternatives:
            d["alternatives"] = [dict(a.values) for a in self.alternatives]
        if self.reference is not None:
            d["reference"] = self.reference.name
            d["refit"] = list(self.refit)
        return d


def _plain_base(params: Params) -> Params:
    """The design model of a parameter set: reference plant (flexible), no sensor noise."""
    upd = {"sensor.noise_theta": 0.0, "sensor.noise_theta_dot": 0.0, "sensor.noise_tip": 0.0}
    if params.model.type != "flexible":
        upd["model.type"] = "flexible"
    return params.replace(upd)


def default_effect_values(params: Params) -> dict[str, dict]:
    """Effect name -> dotted values of its default (small) magnitude, for effects params lacks
    (each effect's ``hypothesis`` in flexlink_ros/effects/)."""
    return _effects.default_hypotheses(params)


def scaled_effect_values(params: Params, effect: str, values: dict, scale: float) -> dict | None:
    """``values`` of ``effect`` with its magnitude times ``scale`` (a breakaway: its excess over
    the sliding level ``params.actuator.coulomb``; a second mode: its coupling); None when the
    effect has no one magnitude (structure changes, a saturation limit)."""
    out = dict(values)
    e = _effects.ALL.get(effect)
    if e is not None and e.excess_of:
        # the finder's candidates (a report's probes and refits) name the excess over the
        # sliding level directly; the library's defaults name the absolute level
        excess = f"effects.{effect}.excess"
        if excess in values:
            out[excess] = scale * values[excess]
            return out
        cd = params.actuator.coulomb
        key = f"effects.{effect}.{e.excess_of}"
        if key not in values:
            return None
        out[key] = cd + scale * (values[key] - cd)
        return out
    key = e.hypothesis_magnitude if e is not None else ""
    if not key or key not in values:
        return None
    out[key] = scale * values[key]
    return out


def _variant(base: Params, effect: str, values: dict) -> Hypothesis:
    try:
        p = apply_values(base, values)
    except ParameterError as exc:
        raise ExperimentError(f"hypothesis {effect}: {exc}") from None
    return Hypothesis(effect, p, effect, dict(values))


#: Shapes an effect may have besides its default (families=True; each effect's
#: ``hypothesis_shapes``): the Stribeck candidate's probed widths, a second mode below and above
#: the default 75 rad/s, cogging over a log-spaced range of periods per revolution in quadrature.
SHAPES = {name: [dict(s) for s in _effects.ALL[name].hypothesis_shapes]
          for name in _effects.LIBRARY_ORDER if _effects.ALL[name].hypothesis_shapes}


def default_hypotheses(params: Params, effects: list[str] | None = None,
                       families: bool = False) -> list[Hypothesis]:
    """The base model and one variant per library effect at the default small magnitude.

    Parameters
    ----------
    params : Params
        The model (flexible or second-order; designs run on the flexible reference plant).
    effects : list of str, optional
        Restrict to these library effects (default: every one with a default magnitude).
    families : bool
        Give the effects of :data:`SHAPES` their other shapes as alternatives (the design
        then scores the mean D over them: a shape the data has not fixed yet).
    """
    base = _plain_base(params)
    table = default_effect_values(base)
    names = list(table) if effects is None else list(effects)
    out = [Hypothesis("nominal", base)]
    for e in names:
        if e not in table:
            known = ", ".join(table)
            raise ExperimentError(f"effect {e!r} has no default hypothesis here (known: {known})")
        h = _variant(base, e, table[e])
        if families:
            h.alternatives = [_variant(base, e, {**table[e], **shape})
                              for shape in SHAPES.get(e, ())]
        out.append(h)
    return out


_STRUCTURE = {"centrifugal_stiffening": {"model.centrifugal_stiffening": True},
              "flexible_mode": {"model.type": "flexible"},
              "mode_shape": {"model.mode_shape": "clamped_free"}}


def hypotheses_from_report(report: dict, params: Params | None = None,
                           max_hypotheses: int = 6) -> list[Hypothesis]:
    """Hypotheses from a diagnosis report.json (a dict, as json.load gives it).

    The base is the report's improved model (else ``params``); the competitors are the
    applicable candidates of the last selection round, best screened delta BIC first, at their
    refitted parameters or best screening probe. Measurement effects (encoder quantisation)
    are left out: no command changes how they look.
    """
    if not isinstance(report, dict) or "candidates" not in report:
        raise ExperimentError("not a diagnosis report: no 'candidates' list")
    base = params
    improved = (report.get("improved") or {}).get("params")
    if improved:
        try:
            base = params_from_dict(improved, source="report.json improved")
        except ParameterError as exc:
            raise ExperimentError(f"report.json improved.params: {exc}") from None
    if base is None:
        raise ExperimentError("the report has no improved model and no --model was given")
    base = _plain_base(base)
    rows = [r for r in report["candidates"] if isinstance(r, dict) and r.get("applicable")]
    if not rows:
        return default_hypotheses(base)
    last = max(int(r.get("round", 0)) for r in rows)
    rows = [r for r in rows if int(r.get("round", 0)) == last and not r.get("accepted")]
    rows.sort(key=lambda r: r.get("delta_bic") if r.get("delta_bic") is not None else
              (r.get("screened_delta_bic") if r.get("screened_delta_bic") is not None else 1e300))
    out = [Hypothesis("nominal", base)]
    seen = set()
    for r in rows:
        e = r.get("effect")
        if e not in CANDIDATE_NAMES or e == "encoder_quantization" or e in seen:
            continue
        values = dict(r.get("parameters") or {}) if r.get("refit") else {}
        values = values or dict(r.get("screen_probe") or {}) or _STRUCTURE.get(e, {})
        values = {k: v for k, v in values.items() if k.startswith(
            ("actuator.", "effects.", "model.", "link."))}
        if not values:
            continue
        seen.add(e)
        out.append(_variant(base, e, values))
        if len(out) > max_hypotheses:
            break
    if len(out) < 2:
        return default_hypotheses(base)
    return out


#: Effects the finder names together, and may lose one of once the other is accepted: effect
#: -> (the effect detected against it, the values that switch that on, the fields of the
#: first refitted with it). A clamped-free link has both a second mode and the clamped-free
#: first mode shape; once ``second_mode`` is accepted its free frequency, coupling, damping and
#: tip gain are refitted with every later candidate, and can take up part of what the mode
#: shape changes.
CONDITIONAL = {"second_mode": ("mode_shape", {"model.mode_shape": "clamped_free"},
                               tuple(f"effects.second_mode.{k}" for k in
                                     ("frequency", "coupling", "damping", "tip_gain")))}


def conditional_hypotheses(hypotheses: list[Hypothesis], level_factor: float = 1.0
                           ) -> list[Hypothesis]:
    """``hypotheses`` plus, for each effect of :data:`CONDITIONAL` among them, the effect that
    is detected against it: "B|A" = base + A + B against base + A (A's default member, B at
    its values), A's fields refitted with the nuisance (detection criterion only). The design
    then values a command that keeps B detectable once A is in the model, not only each
    effect against the base. Effects the base already has are not added. ``level_factor``:
    the added hypotheses' acceptance level in units of the design's (Hypothesis.level_factor).
    """
    base = hypotheses[0]
    out = list(hypotheses)
    names = {h.name for h in hypotheses}
    for h in hypotheses[1:]:
        if h.effect not in CONDITIONAL or h.reference is not None:
            continue
        other, values, refit = CONDITIONAL[h.effect]
        name = f"{other}|{h.name}"
        if name in names or all(_has_value(base.params, k, v) for k, v in values.items()):
            continue
        ref = Hypothesis(h.name, h.params, h.effect, dict(h.values))
        try:
            p = apply_values(h.params, values)
        except ParameterError as exc:
            raise ExperimentError(f"hypothesis {name}: {exc}") from None
        out.append(Hypothesis(name, p, other, {**h.values, **values}, reference=ref,
                              refit=refit, level_factor=float(level_factor)))
    return out


def _has_value(params: Params, key: str, value) -> bool:
    try:
        return params.get(key) == value
    except (KeyError, AttributeError, ParameterError):
        return False

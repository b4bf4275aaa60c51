"""Every effect the nominal model may lack, one module each, and the registry of them.

An effect module (``stiction.py``, ``backlash.py``, ...) holds its schema, its cross-field
validation, the plant numbers it sets, where the reference plant and the compiled kernel
integrate its term, whether the batch simulator vectorises it, its candidate for the
missing-physics finder and its documentation (:class:`~._base.Effect`). The registry below is
the one list of them; from it are built:

* ``params.EFFECT_SCHEMA`` and the load-time validation (:func:`schema`, :func:`validate`),
* the plant's coefficients (:func:`plant_numbers`) in ``simulation/plant.py`` and
  ``simulation/batch.py``, ``batch.BATCH_EFFECTS`` / ``VECTOR_FIELDS`` and
  ``kernel.KERNEL_EFFECTS`` (:func:`batch_effects`, :func:`batch_fields`,
  :func:`kernel_effects`),
* ``diagnosis.candidates.library()`` (:func:`candidates`, in :data:`LIBRARY_ORDER`),
* experiment design's default hypotheses (:func:`default_hypotheses`, ``hypothesis_shapes``).

To add an effect: write its module (copy the nearest one), add it to :data:`EFFECTS` (and its
candidate's place to :data:`LIBRARY_ORDER`), add its row to docs/model.md's effect table;
``test/test_effects_registry.py`` says what is still missing. See docs/model.md, "Effects: one
module each".
"""
from __future__ import annotations

from typing import Mapping

from . import (backlash, centrifugal_stiffening, cogging, coulomb_friction,
               differenced_velocity, encoder_quantization, flexible_mode, gravity, input_delay,
               mode_shape, second_mode, stiction, stribeck, torque_saturation)
from ._base import PLANT_NUMBERS, Effect

#: The effects of the ``effects:`` section, in the order of the schema (and of validation).
EFFECTS: dict[str, Effect] = {m.EFFECT.name: m.EFFECT for m in (
    stiction, stribeck, torque_saturation, input_delay, gravity, cogging, backlash,
    second_mode)}

#: Library entries switched on by a field of another section (actuator, model, sensor).
MODEL_OPTIONS: dict[str, Effect] = {m.EFFECT.name: m.EFFECT for m in (
    coulomb_friction, flexible_mode, centrifugal_stiffening, mode_shape, encoder_quantization,
    differenced_velocity)}

#: Every effect with a candidate, in the order of ``candidates.library()`` (the finder screens
#: them in this order).
LIBRARY_ORDER = ("coulomb_friction", "stiction", "stribeck", "backlash", "torque_saturation",
                 "input_delay", "flexible_mode", "second_mode", "centrifugal_stiffening",
                 "encoder_quantization", "gravity", "cogging", "differenced_velocity",
                 "mode_shape")

ALL: dict[str, Effect] = {**EFFECTS, **MODEL_OPTIONS}

#: Effect knowledge still written outside the effect modules: (file, text it holds there, what).
#: test_effects_registry.py checks that each is still there (drop the line once it moves).
ELSEWHERE = (
    ("flexlink_ros/experiment/design.py", 'merged["effects.gravity.tilt"] = 0.0',
     "the values that switch stiction, gravity and cogging on at no size, for one merged "
     "design batch"),
    ("flexlink_ros/experiment/hypotheses.py", "_STRUCTURE = {",
     "the settings of the structural candidates as hypotheses (their Candidate.fixed)"),
)

__all__ = ["ALL", "ELSEWHERE", "EFFECTS", "Effect", "LIBRARY_ORDER", "MODEL_OPTIONS", "PLANT_NUMBERS",
           "batch_effects", "batch_fields", "candidates", "default_hypotheses", "int_fields",
           "kernel_effects", "plant_numbers", "schema", "validate"]


def schema() -> dict:
    """``params.EFFECT_SCHEMA``: effect name -> field -> Spec."""
    return {name: dict(e.schema) for name, e in EFFECTS.items()}


def validate(effects: Mapping[str, Mapping], sections: Mapping[str, Mapping], file) -> None:
    """Every present effect's cross-field checks (registry order), after its own fields."""
    for name, e in EFFECTS.items():
        if name in effects and e.validate is not None:
            e.validate(effects[name], effects, sections, file)


def plant_numbers(effects: Mapping[str, Mapping], cd, sin) -> dict:
    """The plant numbers (keys of PLANT_NUMBERS) the present effects set; absent keys keep
    their PLANT_NUMBERS default at the caller. Two effects setting one number combine by
    the larger (only the breakaway level: stiction and Stribeck exclude each other)."""
    out: dict = {}
    for name in effects:  # (a simulation builds a plant per parameter set: keep this short)
        coefficients = EFFECTS[name].coefficients
        if coefficients is not None:
            for k, v in coefficients(effects[name], cd, sin).items():
                out[k] = v if k not in out else max(out[k], v)
    return out


def batch_effects() -> tuple[str, ...]:
    """Effects the vectorised batch runs (``batch.BATCH_EFFECTS``)."""
    return tuple(name for name, e in EFFECTS.items() if e.vectorised)


def batch_fields() -> tuple[str, ...]:
    """Effect fields that may vary across a vectorised batch."""
    return tuple(f for e in EFFECTS.values() if e.vectorised for f in e.batch_fields)


def kernel_effects() -> frozenset:
    """Effects the compiled kernel implements (``kernel.KERNEL_EFFECTS``)."""
    return frozenset(name for name, e in EFFECTS.items() if e.in_kernel)


def int_fields() -> tuple[str, ...]:
    """Dotted integer fields of the effects (rounded where fitted values are written)."""
    return tuple(f"effects.{name}.{f}" for name, e in EFFECTS.items()
                 for f, spec in e.schema.items() if spec.kind == "int")


def candidates() -> list:
    """The candidates of every effect that has one, in LIBRARY_ORDER."""
    return [ALL[name].candidate() for name in LIBRARY_ORDER]


def default_hypotheses(params) -> dict[str, dict]:
    """Effect name -> dotted values of its default (small) magnitude, for every effect with a
    hypothesis that applies to params (LIBRARY_ORDER)."""
    out = {}
    for name in LIBRARY_ORDER:
        make = ALL[name].hypothesis
        values = make(params) if make is not None else None
        if values is not None:
            out[name] = values
    return out

"""What one effect module declares: :class:`Effect`.

An effect module (one per effect, in this package) holds everything about its effect: the
schema of its ``effects.<name>`` section, its cross-field validation, the numbers the
reference plant, the batch simulator and the compiled kernel take from it, where those
integrators carry its term, whether the batch is vectorised for it, its candidate for the
missing-physics finder and, as its module docstring, its documentation (equation, units).
:mod:`flexlink_ros.effects` collects the modules into the registry from which
``params.EFFECT_SCHEMA``, the plant's coefficients and ``candidates.library()`` are built;
``test/test_effects_registry.py`` checks that every effect is complete. Experiment design
takes its default hypothesis from here too.

Only :mod:`math`, :mod:`flexlink_ros.schema` and :mod:`flexlink_ros.errors` are imported here
and at the top of an effect module: :mod:`flexlink_ros.params` imports the registry, so the
candidate (which needs the diagnosis layer, which needs params) is built by a function on
demand, with its imports inside.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from ..schema import Spec

#: The plant numbers an effect may set (:func:`Effect.coefficients`), with the value that means
#: "absent". They are attributes of ``simulation.plant.Plant`` (torque_limit, delay,
#: breakaway) or fields of ``simulation.plant.Coefficients`` (the rest); the kernel's
#: coefficient vector has a slot for each (``simulation.kernel``).
PLANT_NUMBERS = {
    "torque_limit": float("inf"),  # amplifier clip, N m
    "delay": 0.0,                  # transport delay of the command, s
    "breakaway": 0.0,              # static friction level (max with cd), N m
    "gp": 0.0,                     # in-plane gravity g sin(tilt), m/s^2
    "cog_a": 0.0,                  # cogging amplitude, N m
    "cog_n": 1.0,                  # cogging cycles per revolution
    "cog_ph": 0.0,                 # cogging phase, rad
    "st_excess": 0.0,              # Stribeck fs - cd, N m
    "st_velocity": 1.0,            # Stribeck velocity vs, rad/s
}


@dataclass(frozen=True)
class Effect:
    """One physical effect the nominal model may lack, as its module declares it.

    Attributes
    ----------
    name : str
        Its key under ``effects:`` and the name of its candidate.
    doc : str
        Its documentation (the module docstring: the equation, with units).
    schema : mapping of field -> Spec, optional
        The fields of ``effects.<name>``. None for a library entry switched on by a field of
        another section (``setting``), e.g. ``sensor.encoder_counts``.
    setting : str
        Where it is switched on: ``effects.<name>`` or the dotted field of another section.
    validate : callable(body, effects, sections, file), optional
        Cross-field checks at load time (``params_from_dict``); raises ParameterError.
    excess_of : str
        A field given to the finder as its excess over ``actuator.coulomb`` (the virtual free
        parameter ``effects.<name>.excess``, kept when cd is refitted), or "".
    coefficients : callable(body, cd, sin) -> dict, optional
        The plant numbers it sets (keys of :data:`PLANT_NUMBERS`), from its section ``body``
        (floats for one plant, arrays for a batch, with ``sin`` the matching sine) and the
        sliding friction cd. None: it adds states (``extended``) or acts elsewhere.
    extended : bool
        It adds states: the reference plant integrates it on ``plant._ExtendedPlant``.
    incompatible : tuple of str
        Effects the reference plant does not run together with it.
    absolute_angle : bool
        Its term depends on the absolute hub angle (so a recording that starts away from
        theta = 0 cannot be played shifted from 0, as the batch fits do).
    plant_terms : tuple of str
        Where the reference plant integrates its term: qualified names in
        ``simulation/plant.py`` (the arithmetic stays fused in the hot RK4 closures there:
        a call per term and stage would cost the pure-Python plant its speed).
    kernel_terms : tuple of str
        Functions of ``simulation/_kernel_jit.py`` that carry its term; () when the compiled
        kernel does not implement it (then ``kernel_reason`` says why and every simulation
        with it takes the reference plant).
    kernel_slots : tuple of str
        Its slots in the kernel's coefficient vector (names in ``simulation/kernel.py``).
    kernel_skips : callable(body) -> str or None, optional
        A reason when the kernel does not cover this particular body (None: covered).
    batch_fields : tuple of str
        Fields (``effects.<name>.<field>``) that may vary across a vectorised batch.
    batch_reason : str
        Empty when ``simulate_batch`` vectorises it; else why it runs member by member
        (one ``simulate`` each, the reference path).
    candidate : callable() -> diagnosis.candidates.Candidate, optional
        Builds its candidate of the missing-physics finder.
    not_a_candidate : str
        Why it has no candidate (when ``candidate`` is None).
    hypothesis : callable(params) -> dict or None, optional
        Experiment design (``experiment.hypotheses.default_effect_values``): dotted values of
        its default magnitude, small against the sensor noise, for a model that lacks it;
        None when it does not apply to that model.
    hypothesis_magnitude : str
        The dotted field the design scales (a field in ``excess_of`` scales its excess over
        cd instead); "" when it has no one magnitude.
    hypothesis_shapes : tuple of dict
        Other shapes the design may give it besides the default (a family).
    hypothesis_reason : str
        Why it has no default hypothesis (when ``hypothesis`` is None).
    example : mapping
        Dotted values that switch it on at a visible size (the completeness test simulates
        them).
    """

    name: str
    doc: str
    setting: str
    schema: Mapping[str, Spec] | None = None
    validate: Callable[..., None] | None = None
    excess_of: str = ""
    coefficients: Callable[..., dict] | None = None
    extended: bool = False
    incompatible: tuple[str, ...] = ()
    absolute_angle: bool = False
    plant_terms: tuple[str, ...] = ()
    kernel_terms: tuple[str, ...] = ()
    kernel_slots: tuple[str, ...] = ()
    kernel_reason: str = ""
    kernel_skips: Callable[[Mapping], str | None] | None = None
    batch_fields: tuple[str, ...] = ()
    batch_reason: str = ""
    candidate: Callable[[], Any] | None = None
    not_a_candidate: str = ""
    hypothesis: Callable[[Any], dict | None] | None = None
    hypothesis_magnitude: str = ""
    hypothesis_shapes: tuple = ()
    hypothesis_reason: str = ""
    example: Mapping[str, Any] = field(default_factory=dict)

    @property
    def in_schema(self) -> bool:
        """It has a section under ``effects:``."""
        return self.schema is not None

    @property
    def in_kernel(self) -> bool:
        return bool(self.kernel_terms)

    @property
    def vectorised(self) -> bool:
        """simulate_batch runs it vectorised (not one simulate per member)."""
        return self.in_schema and not self.batch_reason

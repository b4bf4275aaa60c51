"""The parameter file: one YAML schema (SI units, radians) for the plant, the servo and every model.

A parameter file has the sections ``link``, ``actuator``, ``servo``, ``model``, ``sensor``,
``effects`` and optionally ``second_order`` and ``meta``. Every field is validated on load;
a missing, mistyped, negative or non-finite value raises :class:`ParameterError` naming the
file, the dotted field and the value. See config/testbed.yaml for the annotated reference.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from .errors import ParameterError
from . import effects as _effects
from .schema import REQUIRED, Spec


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads YAML 1.2 floats such as ``69e9`` (PyYAML would give a string)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


# Section -> field -> Spec. The single place where the schema lives.
SCHEMA: dict[str, dict[str, Spec]] = {
    "link": {
        "length": Spec("float", check="positive", unit="m", doc="free length L of the link"),
        "width": Spec("float", check="positive", unit="m"),
        "thickness": Spec("float", check="positive", unit="m"),
        "youngs_modulus": Spec("float", check="positive", unit="Pa"),
        "density": Spec("float", check="positive", unit="kg/m^3"),
        "hub_radius": Spec("float", check="nonneg", unit="m", doc="r: clamp offset from the axis"),
        "tip_mass": Spec("float", check="nonneg", unit="kg", doc="Mt, point mass at x = L"),
        "structural_damping": Spec("float", 0.01, check="nonneg", unit="1",
                                   doc="damping ratio of the clamped mode"),
        "stiffness_scale": Spec("float", 1.0, check="positive", unit="1",
                                doc="multiplies EI (identification knob)"),
    },
    "actuator": {
        "inertia": Spec("float", check="positive", unit="kg m^2", doc="Jm, motor + hub"),
        "viscous": Spec("float", check="nonneg", unit="N m s/rad", doc="bv"),
        "coulomb": Spec("float", check="nonneg", unit="N m", doc="cd, sliding friction level"),
        "torque_limit": Spec("float", 2.5, check="positive", unit="N m",
                             doc="amplifier peak torque: the plant node clamps every command "
                             "to +-torque_limit (always on; simulate() applies it only as the "
                             "torque_saturation effect)"),
    },
    "servo": {
        "kp": Spec("float", check="positive", unit="N m/rad"),
        "kd": Spec("float", check="nonneg", unit="N m s/rad"),
        "rate": Spec("float", 50.0, check="positive", unit="Hz", doc="PD update rate (ZOH)"),
    },
    "model": {
        "type": Spec("str", "flexible", choices=("flexible", "second_order", "hardware"),
                     doc="hardware: the independent hardware-grade plant (section hardware)"),
        "form": Spec("str", "lagrangian", choices=("lagrangian", "paper"),
                     doc="lagrangian: energy-consistent M(q); paper: constant M of eq. 3"),
        "centrifugal_stiffening": Spec("bool", True),
        "mode_shape": Spec("str", "polynomial", choices=("polynomial", "clamped_free"),
                           doc="the flexible mode's shape: polynomial: eq. 3's phi = 3 L x^2 - "
                           "x^3; clamped_free: the first eigenmode of the clamped beam with the "
                           "tip mass (Rayleigh-Ritz)"),
        "substeps": Spec("int", 2, check="positive", doc="RK4 steps per servo period"),
        "max_tip_fraction": Spec("float", 0.5, check="positive", unit="1",
                                 doc="stop with an error when |tip| exceeds this fraction of L"),
    },
    "second_order": {
        "wn": Spec("float", check="positive", unit="rad/s"),
        "zeta": Spec("float", check="nonneg", unit="1"),
    },
    "sensor": {
        "rate": Spec("float", 0.0, check="nonneg", unit="Hz", doc="0: same as the servo"),
        "encoder_counts": Spec("int", 0, check="nonneg", unit="counts/rev", doc="0: ideal"),
        "noise_theta": Spec("float", 0.0, check="nonneg", unit="rad"),
        "noise_theta_dot": Spec("float", 0.0, check="nonneg", unit="rad/s"),
        "noise_tip": Spec("float", 0.0, check="nonneg", unit="m"),
        "seed": Spec("int", 0, check="nonneg"),
        "velocity": Spec("str", "tachometer", choices=("tachometer", "difference"),
                         doc="hub rate the servo reads: a tachometer (noise_theta_dot) or the "
                         "backward difference of the measured angle over one servo period"),
    },
}

# The hardware-grade testbed plant (flexlink_ros.hardware), used with model.type: hardware.
# Published schema: fields are only ever added, never renamed.
HARDWARE_SCHEMA: dict[str, Spec] = {
    "modes": Spec("int", 2, check="positive", doc="flexible modes of the link, 1..4"),
    "mode_shape": Spec("str", "clamped_free", choices=("clamped_free", "polynomial"),
                       doc="clamped_free: eigenfunctions with the tip mass; polynomial: eq. 3's "
                       "phi = 3 L x^2 - x^3 (modes: 1 only)"),
    "higher_mode_damping": Spec("float", 0.005, check="nonneg", unit="1",
                                doc="damping ratio of modes 2..N (mode 1: link.structural_damping)"),
    "max_step": Spec("float", 0.002, check="positive", unit="s", doc="longest integration step"),
    "integrator": Spec("str", "rk4", choices=("rk4", "exponential"),
                       doc="exponential: Lawson RK4, exact on the linear part (mesh, modes, "
                       "current loop); rk4: classical RK4 (needs max_step ~1 ms with a mesh)"),
    "mesh_frequency": Spec("float", 60.0, check="nonneg", unit="Hz",
                           doc="locked-mesh frequency (motor side on the mesh, hub held); 0: rigid"),
    "mesh_damping": Spec("float", 0.1, check="nonneg", unit="1", doc="locked-mesh damping ratio"),
    "motor_fraction": Spec("float", 0.8, check="positive", unit="1",
                           doc="share of actuator.inertia on the motor side of the mesh, < 1"),
    "backlash": Spec("float", 0.0035, check="nonneg", unit="rad", doc="total dead band"),
    "breakaway": Spec("float", 0.026, check="nonneg", unit="N m",
                      doc="static friction (Stribeck peak); <= actuator.coulomb: plain Coulomb"),
    "stribeck_velocity": Spec("float", 0.05, check="positive", unit="rad/s"),
    "stribeck_exponent": Spec("float", 2.0, check="positive", unit="1"),
    "current_lag": Spec("float", 0.0008, check="nonneg", unit="s",
                        doc="current-loop time constant, 0: none"),
    "torque_limit": Spec("float", 3.0, check="nonneg", unit="N m",
                         doc="amplifier saturation, 0: none"),
    "dac_bits": Spec("int", 12, check="nonneg", doc="torque-command DAC over +-torque_limit, 0: ideal"),
    "delay": Spec("float", 0.0, check="nonneg", unit="s", doc="transport delay of the command"),
    "velocity": Spec("str", "tachometer", choices=("tachometer", "difference"),
                     doc="rate signal: tachometer (noise sensor.noise_theta_dot) or backward "
                     "difference of the quantised angle"),
    "velocity_filter": Spec("float", 0.0, check="nonneg", unit="s",
                            doc="first-order filter on the difference, 0: none"),
    "sensor_side": Spec("str", "hub", choices=("hub", "motor"),
                        doc="where encoder and tachometer sit relative to the mesh"),
    "tilt": Spec("float", 0.0, unit="rad", doc="axis tilt from vertical (gravity in the plane)"),
    "g": Spec("float", 9.81, check="positive", unit="m/s^2"),
    "cogging_amplitude": Spec("float", 0.001, check="nonneg", unit="N m"),
    "cogging_cycles": Spec("int", 36, check="positive", doc="cogging periods per motor turn"),
    "cogging_phase": Spec("float", 0.0, unit="rad"),
    "ripple_amplitude": Spec("float", 0.0, check="nonneg", unit="1",
                             doc="torque ripple, fraction of the motor torque"),
    "ripple_cycles": Spec("int", 6, check="positive", doc="ripple periods per motor turn"),
}

# Hardware effects the nominal model may lack. Present in `effects:` means switched on. Each
# effect's fields and cross-field checks live in its module of flexlink_ros/effects/.
EFFECT_SCHEMA: dict[str, dict[str, Spec]] = _effects.schema()

OPTIONAL_SECTIONS = ("second_order", "sensor", "effects", "meta", "model")


def _check_value(value: Any, spec: Spec, where: str, file: str | None) -> Any:
    def fail(msg: str):
        raise ParameterError(msg, file=file, field=where, value=value)

    if spec.kind == "bool":
        if not isinstance(value, bool):
            fail("must be true or false")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            fail("must be a string")
        if spec.choices and value not in spec.choices:
            fail(f"must be one of {', '.join(spec.choices)}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(f"must be a number{' in ' + spec.unit if spec.unit else ''}")
    if spec.kind == "int":
        if isinstance(value, float):
            if not value.is_integer():
                fail("must be a whole number")
            value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            fail("must be finite")
    if spec.check == "positive" and not value > 0:
        fail("must be > 0")
    if spec.check == "nonneg" and not value >= 0:
        fail("must be >= 0")
    return value


def _validate_section(raw: Any, schema: Mapping[str, Spec], prefix: str, file: str | None,
                      required: bool = True) -> dict:
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise ParameterError("must be a mapping of field: value", file=file, field=prefix,
                             value=raw)
    unknown = sorted(set(raw) - set(schema))
    if unknown:
        raise ParameterError(f"unknown field(s) {', '.join(map(str, unknown))}; known: "
                             f"{', '.join(schema)}", file=file, field=prefix)
    out = {}
    for name, spec in schema.items():
        where = f"{prefix}.{name}"
        if name in raw:
            out[name] = _check_value(raw[name], spec, where, file)
        elif spec.default is REQUIRED:
            raise ParameterError("is missing", file=file, field=where)
        else:
            out[name] = spec.default
    return out


@dataclass(frozen=True)
class LinkParams:
    length: float
    width: float
    thickness: float
    youngs_modulus: float
    density: float
    hub_radius: float
    tip_mass: float
    structural_damping: float = 0.01
    stiffness_scale: float = 1.0

    @property
    def rho(self) -> float:
        """Mass per unit length, kg/m."""
        return self.density * self.width * self.thickness

    @property
    def EI(self) -> float:
        """Flexural rigidity, N m^2 (times stiffness_scale)."""
        return self.stiffness_scale * self.youngs_modulus * self.width * self.thickness ** 3 / 12.0


@dataclass(frozen=True)
class ActuatorParams:
    inertia: float
    viscous: float
    coulomb: float
    torque_limit: float = 2.5


@dataclass(frozen=True)
class ServoParams:
    kp: float
    kd: float
    rate: float = 50.0

    @property
    def period(self) -> float:
        return 1.0 / self.rate


@dataclass(frozen=True)
class ModelParams:
    type: str = "flexible"
    form: str = "lagrangian"
    centrifugal_stiffening: bool = True
    mode_shape: str = "polynomial"
    substeps: int = 2
    max_tip_fraction: float = 0.5


@dataclass(frozen=True)
class SecondOrderParams:
    wn: float
    zeta: float


@dataclass(frozen=True)
class SensorParams:
    rate: float = 0.0
    encoder_counts: int = 0
    noise_theta: float = 0.0
    noise_theta_dot: float = 0.0
    noise_tip: float = 0.0
    seed: int = 0
    velocity: str = "tachometer"

    @property
    def noisy(self) -> bool:
        return (self.noise_theta > 0 or self.noise_theta_dot > 0 or self.noise_tip > 0
                or self.encoder_counts > 0)


@dataclass(frozen=True)
class Params:
    """A validated parameter set. Immutable: use :meth:`replace` to derive variants."""

    link: LinkParams
    actuator: ActuatorParams
    servo: ServoParams
    model: ModelParams = field(default_factory=ModelParams)
    second_order: SecondOrderParams | None = None
    sensor: SensorParams = field(default_factory=SensorParams)
    effects: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    meta: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<dict>"
    hardware: Mapping[str, Any] | None = None  # section hardware (model.type: hardware)

    # -- dotted access, used by identification and the CLI ------------------------------
    def get(self, name: str) -> Any:
        """Value of a dotted field, e.g. ``'actuator.coulomb'`` or ``'effects.stiction.breakaway'``."""
        d = self.to_dict()
        node: Any = d
        for part in name.split("."):
            if not isinstance(node, Mapping) or part not in node:
                raise ParameterError("no such field", file=self.source, field=name)
            node = node[part]
        return node

    def replace(self, updates: Mapping[str, Any] | None = None, **sections) -> "Params":
        """A new validated Params with dotted fields (or whole sections) replaced.

        ``p.replace({'actuator.coulomb': 0.0})``; ``p.replace(effects={})``.
        Setting ``'effects.NAME'`` to None removes that effect.
        """
        d = self.to_dict()
        for key, value in sections.items():
            d[key] = copy.deepcopy(value)
        for name, value in (updates or {}).items():
            parts = name.split(".")
            node = d
            for part in parts[:-1]:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise ParameterError("is not a section", file=self.source, field=name)
            if value is None:
                node.pop(parts[-1], None)
            else:
                node[parts[-1]] = value
        return params_from_dict(d, source=self.source)

    def to_dict(self) -> dict:
        d = {
            "link": dataclasses.asdict(self.link),
            "actuator": dataclasses.asdict(self.actuator),
            "servo": dataclasses.asdict(self.servo),
            "model": dataclasses.asdict(self.model),
            "sensor": dataclasses.asdict(self.sensor),
            "effects": copy.deepcopy({k: dict(v) for k, v in self.effects.items()}),
        }
        if self.second_order is not None:
            d["second_order"] = dataclasses.asdict(self.second_order)
        if self.hardware is not None:
            d["hardware"] = dict(self.hardware)
        if self.meta:
            d["meta"] = copy.deepcopy(dict(self.meta))
        return d

    # -- conveniences ------------------------------------------------------------------
    @property
    def sensor_rate(self) -> float:
        return self.sensor.rate if self.sensor.rate > 0 else self.servo.rate

    def has_effect(self, name: str) -> bool:
        return name in self.effects

    def nominal(self) -> "Params":
        """The same parameters with every hardware effect and sensor imperfection removed."""
        return self.replace(effects={}, sensor={"seed": self.sensor.seed})


def params_from_dict(raw: Any, source: str = "<dict>") -> Params:
    """Validate a nested mapping (as read from YAML) into :class:`Params`."""
    file = source
    if not isinstance(raw, Mapping):
        raise ParameterError("top level must be a mapping with sections link, actuator, servo, ...",
                             file=file, value=type(raw).__name__)
    known = set(SCHEMA) | {"effects", "meta", "hardware"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ParameterError(f"unknown section(s) {', '.join(map(str, unknown))}; known: "
                             f"{', '.join(sorted(known))}", file=file)
    sections = {}
    for name in ("link", "actuator", "servo"):
        if name not in raw:
            raise ParameterError("section is missing", file=file, field=name)
        sections[name] = _validate_section(raw[name], SCHEMA[name], name, file)
    sections["model"] = _validate_section(raw.get("model"), SCHEMA["model"], "model", file)
    sections["sensor"] = _validate_section(raw.get("sensor"), SCHEMA["sensor"], "sensor", file)
    second = None
    if raw.get("second_order") is not None:
        second = SecondOrderParams(**_validate_section(raw["second_order"], SCHEMA["second_order"],
                                                       "second_order", file))
    if sections["model"]["type"] == "second_order" and second is None:
        raise ParameterError("model.type is second_order but the section is missing", file=file,
                             field="second_order")
    effects_raw = raw.get("effects") or {}
    if not isinstance(effects_raw, Mapping):
        raise ParameterError("must be a mapping of effect: {parameters}", file=file,
                             field="effects", value=effects_raw)
    effects = {}
    for name, body in effects_raw.items():
        if name not in EFFECT_SCHEMA:
            raise ParameterError(f"unknown effect; known: {', '.join(EFFECT_SCHEMA)}", file=file,
                                 field=f"effects.{name}")
        effects[name] = _validate_section(body, EFFECT_SCHEMA[name], f"effects.{name}", file)
    _effects.validate(effects, sections, file)
    hardware = None
    if raw.get("hardware") is not None or sections["model"]["type"] == "hardware":
        hardware = _validate_section(raw.get("hardware"), HARDWARE_SCHEMA, "hardware", file)
    meta = raw.get("meta") or {}
    if not isinstance(meta, Mapping):
        raise ParameterError("must be a mapping", file=file, field="meta", value=meta)
    return Params(link=LinkParams(**sections["link"]), actuator=ActuatorParams(**sections["actuator"]),
                  servo=ServoParams(**sections["servo"]), model=ModelParams(**sections["model"]),
                  second_order=second, sensor=SensorParams(**sections["sensor"]),
                  effects=effects, meta=dict(meta), source=str(source), hardware=hardware)


def load_params(path: str | os.PathLike) -> Params:
    """Read and validate a parameter YAML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ParameterError("file not found", file=str(path)) from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"not a text file (byte {exc.start} is not UTF-8): expected a "
                             "YAML parameter file", file=str(path)) from None
    except OSError as exc:
        raise ParameterError(f"cannot read: {exc.strerror}", file=str(path)) from None
    try:
        raw = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ParameterError(f"not valid YAML{where}: {getattr(exc, 'problem', exc)}",
                             file=str(path)) from None
    if raw is None:
        raise ParameterError("file is empty", file=str(path))
    return params_from_dict(raw, source=str(path))


def dump_params(params: Params, path: str | os.PathLike | None = None, header: str = "") -> str:
    """Write params as YAML (same schema as config/testbed.yaml); returns the text."""
    text = ""
    if header:
        text += "".join(f"# {line}\n" for line in header.splitlines())
    text += "# flexlink_ros parameter file: SI units, radians\n"
    text += yaml.safe_dump(params.to_dict(), sort_keys=False, default_flow_style=False)
    if path is not None:
        Path(path).write_text(text)
    return text


def default_params_path() -> Path:
    """config/testbed.yaml of the source tree, else of the installed share directory."""
    here = Path(__file__).resolve().parent.parent / "config" / "testbed.yaml"
    candidates = [here, Path(sys.prefix) / "share" / "flexlink_ros" / "config" / "testbed.yaml"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "flexlink_ros" / "config" / "testbed.yaml")
    for c in candidates:
        if c.is_file():
            return c
    raise ParameterError("config/testbed.yaml not found in the source tree or the install prefix",
                         file=str(here))


def testbed_params() -> Params:
    """The calibrated testbed parameter set shipped as config/testbed.yaml."""
    return load_params(default_params_path())


testbed_params.__test__ = False  # its name starts with "test": keep pytest from collecting it


def field_names(with_effects: bool = True) -> list[str]:
    """Every dotted numeric field name of the schema (for --free NAMES help text)."""
    names = [f"{s}.{f}" for s, fields in SCHEMA.items() for f, spec in fields.items()
             if spec.kind in ("float", "int")]
    if with_effects:
        names += [f"effects.{e}.{f}" for e, fields in EFFECT_SCHEMA.items() for f in fields]
    return names



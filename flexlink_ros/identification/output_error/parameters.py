"""Free parameters of an output-error fit and the optimiser's coordinate of each.

The optimiser works in coordinates u, not in the parameters' units, so that every coordinate
has a size of order one and finite-difference steps mean the same for every parameter:

* ``transform='linear'``: u = (value - offset) / scale, for parameters that may be zero or
  signed (a friction torque that the data may drive to 0, a tilt angle, an initial hub angle
  around its first reading);
* ``transform='log'``: u = ln(value), for strictly positive parameters (they stay positive and
  a step is relative).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

TRANSFORMS = ("linear", "log")


@dataclass(frozen=True)
class FreeParameter:
    """One estimated quantity: name, bounds, start and optimiser coordinate.

    Attributes
    ----------
    name : str
        The dotted field of the parameter file it is written to (e.g. ``actuator.coulomb``;
        see :attr:`path`), or the label of a nuisance parameter (an initial hub angle).
    scale : float
        Typical size, in the parameter's unit: the unit of u for a linear coordinate.
    lower, upper : float
        Bounds, in the parameter's unit.
    start : float, optional
        Start value; None takes it from the model when the fit starts.
    transform : {'linear', 'log'}
        How u is made from the value (module docstring).
    offset : float
        Value at u = 0 of a linear coordinate (e.g. the first reading of an initial angle).
    unit : str
        SI unit, for reports.
    recording : int, optional
        Set for an initial hub angle: the index of the one recording whose simulation it moves
        (its Jacobian column costs that recording's simulation only).
    """

    name: str
    scale: float
    lower: float
    upper: float
    start: float | None = None
    transform: str = "linear"
    offset: float = 0.0
    unit: str = ""
    recording: int | None = None

    def __post_init__(self):
        if self.transform not in TRANSFORMS:
            raise ValueError(f"free parameter {self.name}: transform must be one of "
                             f"{', '.join(TRANSFORMS)} (got {self.transform!r})")
        if self.transform == "log" and not self.lower > 0:
            raise ValueError(f"free parameter {self.name}: a log coordinate needs a lower bound "
                             f"> 0 (got {self.lower:g})")

    @property
    def path(self) -> str | None:
        """The parameter-file field the value goes to; None for an initial hub angle."""
        return None if self.recording is not None else self.name

    @property
    def log(self) -> bool:
        return self.transform == "log"

    def to_u(self, value):
        """Optimiser coordinate of ``value`` (scalar or array)."""
        if self.log:
            return np.log(value)
        return (np.asarray(value) - self.offset) / self.scale

    def from_u(self, u):
        """Value of optimiser coordinate ``u`` (scalar or array)."""
        if self.log:
            return np.exp(u)
        return np.asarray(u) * self.scale + self.offset

    def dvalue_du(self, value: float) -> float:
        """d value / d u at ``value`` (maps covariances from coordinates to units)."""
        return value if self.log else self.scale

    def clip(self, value: float) -> float:
        return min(max(value, self.lower), self.upper)

    def with_start(self, value: float) -> "FreeParameter":
        return replace(self, start=float(value))


def initial_angle_parameter(recording: int, label: str, centre: float, scale: float,
                  half_range: float, start: float | None = None) -> FreeParameter:
    """The initial hub angle of one recording as a nuisance parameter, rad.

    Linear coordinate u = (theta0 - centre) / scale, bounds centre +- half_range.
    """
    return FreeParameter(label, float(scale), float(centre - half_range),
                         float(centre + half_range), start=float(centre if start is None else start),
                         offset=float(centre), unit="rad", recording=int(recording))


def coordinates(free) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u of the starts, u of the lower bounds, u of the upper bounds) of ``free``."""
    for f in free:
        if f.start is None or not math.isfinite(f.start):
            raise ValueError(f"free parameter {f.name} has no start value")
    u0 = np.array([float(f.to_u(f.start)) for f in free])
    lo = np.array([float(f.to_u(f.lower)) for f in free])
    hi = np.array([float(f.to_u(f.upper)) for f in free])
    return u0, lo, hi


__all__ = ["FreeParameter", "TRANSFORMS", "coordinates", "initial_angle_parameter"]

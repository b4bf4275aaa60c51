"""Checks of command-line options, run before any work: one line naming the option, exit 2.

Each raises ParameterError (a FlexlinkError: `flexlink` prints it on one line, exit code 2).
"""
from __future__ import annotations

import math

from ..errors import ParameterError

#: The testbed's range of hub angles, deg (SlewProblem.max_target is pi rad).
MAX_TARGET_DEG = 180.0


def bad(option: str, value, why: str) -> ParameterError:
    """The error for ``option`` given ``value``: '--tf -1: must be > 0 s'."""
    shown = f"{value:g}" if isinstance(value, float) else str(value)
    return ParameterError(f"{option} {shown}: {why}")


def finite(option: str, value: float) -> float:
    if not math.isfinite(value):
        raise bad(option, value, "must be a finite number")
    return value


def positive(option: str, value: float, unit: str = "s") -> float:
    finite(option, value)
    if not value > 0.0:
        raise bad(option, value, f"must be > 0 {unit}".rstrip())
    return value


def non_negative(option: str, value: float, unit: str = "") -> float:
    finite(option, value)
    if value < 0.0:
        raise bad(option, value, f"must be >= 0 {unit}".rstrip())
    return value


def target_deg(value: float, option: str = "--target-deg", nonzero: bool = False) -> float:
    """A hub angle in degrees inside the testbed's range."""
    finite(option, value)
    if abs(value) > MAX_TARGET_DEG:
        raise bad(option, value, f"outside the testbed's range +-{MAX_TARGET_DEG:g} deg")
    if nonzero and value == 0.0:
        raise bad(option, value, "a slew needs a non-zero target")
    return value


def servo_periods(option: str, value: float, rate: float) -> float:
    """A time > 0 that is a whole number of servo periods."""
    positive(option, value)
    n = value * rate
    if abs(n - round(n)) > 1e-6:
        raise bad(option, value, f"must be a whole number of servo periods ({1.0 / rate:g} s at "
                             f"{rate:g} Hz)")
    return value


def whole(option: str, value: int, low: int = 1, high: int | None = None) -> int:
    if value < low or (high is not None and value > high):
        span = f"{low}..{high}" if high is not None else f">= {low}"
        raise bad(option, value, f"must be {span}")
    return value

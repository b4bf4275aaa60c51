"""Errors of flexlink_ros: one class per concern, all catchable as FlexlinkError.

The command line turns any FlexlinkError into a one-line message and exit code 2.
"""
from __future__ import annotations


class FlexlinkError(Exception):
    """Base of every error this package raises on purpose."""


class ParameterError(FlexlinkError, ValueError):
    """A parameter file or value is missing, mistyped or out of range.

    Carries the file, the dotted field name and the offending value so that the message
    says exactly what to fix.
    """

    def __init__(self, message: str, *, file: str | None = None, field: str | None = None,
                 value: object = None):
        self.file = file
        self.field = field
        self.value = value
        where = []
        if file:
            where.append(str(file))
        if field:
            where.append(f"field '{field}'")
        prefix = ": ".join(where)
        text = f"{prefix}: {message}" if prefix else message
        if field is not None and value is not None:
            text += f" (got {value!r})"
        super().__init__(text)


class SimulationError(FlexlinkError, RuntimeError):
    """The simulation left its range of validity or diverged; says where and why."""

    def __init__(self, message: str, *, time: float | None = None, state: dict | None = None):
        self.time = time
        self.state = state or {}
        if time is not None:
            message = f"t = {time:.4f} s: {message}"
        super().__init__(message)


class OptimizationError(FlexlinkError, RuntimeError):
    """A trajectory optimization could not be set up or did not converge."""


class BagError(FlexlinkError, IOError):
    """A bag is missing, empty, truncated, corrupted or lacks a topic; names the file."""


class IdentificationError(FlexlinkError, RuntimeError):
    """Identification cannot proceed (too little data, bad bag, no excitation)."""

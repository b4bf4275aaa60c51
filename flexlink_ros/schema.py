"""How one field of the parameter file is checked: :class:`Spec` (kind, default, range, unit).

A leaf module (no imports from the package) so that :mod:`flexlink_ros.params` and the effect
modules of :mod:`flexlink_ros.effects`, whose schemas params collects, can both use it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

REQUIRED = object()


@dataclass(frozen=True)
class Spec:
    """How one field is checked: its kind, default and admissible range."""

    kind: str  # 'float', 'int', 'bool', 'str'
    default: Any = REQUIRED
    check: str = ""  # 'positive', 'nonneg', 'fraction', or '' for any finite value
    choices: tuple = ()
    unit: str = ""
    doc: str = ""

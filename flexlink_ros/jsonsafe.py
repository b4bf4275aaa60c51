"""JSON- and YAML-safe plain values: numpy scalars and arrays as Python types, NaN/inf as None.

One place for every report, CLI output and ROS message payload that leaves the package as text.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def plain(obj):
    """``obj`` with numpy types as Python types and non-finite floats as None (JSON has no NaN).

    Dict keys become strings; tuples become lists; anything else passes through unchanged.
    """
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def write_json(path: str | Path, obj) -> None:
    """Write ``obj`` as indented JSON (through :func:`plain`)."""
    Path(path).write_text(json.dumps(plain(obj), indent=2) + "\n")

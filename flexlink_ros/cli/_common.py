"""Pieces every subcommand shares: the --params option and JSON output."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..params import Params, default_params_path, load_params


def add_params_argument(parser, required: bool = False) -> None:
    parser.add_argument("--params", metavar="YAML", required=required,
                        help="parameter file (default: the shipped config/testbed.yaml)")


def params_from_args(args) -> Params:
    return load_params(args.params if getattr(args, "params", None) else default_params_path())


def plain(obj):
    """obj with numpy types as Python types and NaN/inf as None (JSON-safe)."""
    return _plain(obj)


def _plain(obj):
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None  # JSON has no NaN
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def write_json(path: str | Path, obj) -> None:
    """Write obj as JSON (numpy converted, NaN/inf as null)."""
    Path(path).write_text(json.dumps(_plain(obj), indent=2) + "\n")

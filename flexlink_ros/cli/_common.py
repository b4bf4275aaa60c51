"""Pieces every subcommand shares: the --params option and JSON output."""
from __future__ import annotations

from ..params import Params, default_params_path, load_params

__all__ = ["add_params_argument", "params_from_args", "plain", "write_json"]


def add_params_argument(parser, required: bool = False) -> None:
    parser.add_argument("--params", metavar="YAML", required=required,
                        help="parameter file (default: the shipped config/testbed.yaml)")


def params_from_args(args) -> Params:
    return load_params(args.params if getattr(args, "params", None) else default_params_path())


def plain(*args, **kwargs):
    """jsonsafe.plain, imported when used (it needs numpy; --help must not)."""
    from ..jsonsafe import plain as _plain
    return _plain(*args, **kwargs)


def write_json(*args, **kwargs):
    """jsonsafe.write_json, imported when used (it needs numpy; --help must not)."""
    from ..jsonsafe import write_json as _write_json
    return _write_json(*args, **kwargs)

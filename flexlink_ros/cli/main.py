"""The `flexlink` command: offline tools over the plain-Python cores.

Every module in flexlink_ros.cli that defines ``register(subparsers)`` adds a subcommand; its
parser sets ``func(args) -> int``. A FlexlinkError becomes one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from .. import __version__
from ..errors import FlexlinkError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flexlink", description="Simulated UNM single flexible link testbed: simulate, "
        "optimize, record, identify and diagnose.")
    parser.add_argument("--version", action="version", version=f"flexlink_ros {__version__}")
    sub = parser.add_subparsers(dest="subcommand", metavar="COMMAND")
    package = importlib.import_module(__package__)
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name == "main":
            continue
        module = importlib.import_module(f"{__package__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return int(args.func(args) or 0)
    except FlexlinkError as exc:
        print(f"flexlink {args.subcommand}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flexlink {args.subcommand}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into head & co.: not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())

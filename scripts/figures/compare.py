"""docs/figures/compare.png: every baseline and both optimized 90 deg slews on the testbed.

    .venv/bin/python scripts/figures/compare.py [--out DIR]

The same as `flexlink shape --compare --png docs/figures/compare.png` on config/testbed.yaml
(stick-slip plant with Coulomb friction; residual window tf + 4 s; insensitivity over flexible-
frequency errors of -30 %..+30 %). Prints the comparison table it plotted.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flexlink_ros.cli.main import main as flexlink

DOCS_FIGURES = Path(__file__).resolve().parents[2] / "docs" / "figures"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DOCS_FIGURES, help="folder for the PNG")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    params = Path(__file__).resolve().parents[2] / "config" / "testbed.yaml"
    return flexlink(["shape", "--params", str(params), "--compare",
                     "--png", str(args.out / "compare.png")])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

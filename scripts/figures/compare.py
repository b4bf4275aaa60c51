"""The standard comparison of docs/optimization.md: docs/figures/compare.png.

Run with the venv python from the repository root:

    .venv/bin/python scripts/figures/compare.py

Same as `flexlink shape --compare --png docs/figures/compare.png`: every baseline shaper and
both optimized designs, 90 deg in 2 s on config/testbed.yaml, played on the stick-slip plant
and replayed with the flexible frequency off by -30..+30 %. Prints the table.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from flexlink_ros.cli.main import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["shape", "--compare", "--png", str(ROOT / "docs" / "figures" / "compare.png")]))

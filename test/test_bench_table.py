"""make bench's summary table (scripts/bench_table.py): one line per benchmark, crashes fail."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "bench_table.py"


def _run(folder: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), str(folder)], capture_output=True,
                          text=True, timeout=60)


def test_table_lists_met_missed_and_crashed(tmp_path):
    (tmp_path / "bench_a.json").write_text("progress line\n" + json.dumps(
        {"benchmark": "a", "met": {"x": True, "y": False}}, indent=2))
    (tmp_path / "bench_a.rc").write_text("0\n")
    (tmp_path / "bench_b.json").write_text(json.dumps({"met": {"x": True}}))
    (tmp_path / "bench_b.rc").write_text("0\n")
    out = _run(tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 3
    assert "bench_a" in lines[1] and "1/2 met" in lines[1] and "missed: y" in lines[1]
    assert "bench_b" in lines[2] and "all met" in lines[2]
    (tmp_path / "bench_c.json").write_text("Traceback (most recent call last):\n")
    (tmp_path / "bench_c.rc").write_text("1\n")
    out = _run(tmp_path)
    assert out.returncode == 1 and "CRASHED" in out.stdout

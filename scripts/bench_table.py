#!/usr/bin/env python3
"""One line per benchmark from the JSON each printed (``make bench`` / ``make bench-smoke``).

    python scripts/bench_table.py DIR

DIR holds NAME.json (the benchmark's stdout) and NAME.rc (its exit code). A benchmark that
crashed (non-zero exit, or no JSON) is listed as such; otherwise its ``met`` flags are
counted. Exits 1 when any benchmark crashed, else 0 (a missed target is a figure, not a
failure of the run).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def last_json(text: str):
    """The last top-level JSON object in ``text`` (benchmarks may log lines before it)."""
    start = text.rfind("\n{")
    start = 0 if text.startswith("{") and start < 0 else start + 1
    while start >= 0:
        try:
            return json.loads(text[start:])
        except json.JSONDecodeError:
            start = text.rfind("\n{", 0, start - 1)
            start = -1 if start < 0 else start + 1
    return None


def rows(folder: Path) -> list[tuple[str, str, str]]:
    out = []
    for rc_file in sorted(folder.glob("*.rc")):
        name = rc_file.stem
        rc = int(rc_file.read_text().strip() or 1)
        js = folder / f"{name}.json"
        data = last_json(js.read_text()) if js.exists() else None
        if rc != 0 or not isinstance(data, dict):
            out.append((name, "CRASHED", f"exit {rc}" + ("" if data else ", no JSON")))
            continue
        met = data.get("met") or {}
        n_met = sum(bool(v) for v in met.values())
        status = "smoke ran" if data.get("smoke") else (
            "all met" if met and n_met == len(met) else f"{n_met}/{len(met)} met")
        missed = [k for k, v in met.items() if not v]
        out.append((name, status, "missed: " + ", ".join(missed) if missed else ""))
    return out


def main(argv: list[str]) -> int:
    folder = Path(argv[1] if len(argv) > 1 else "out/bench")
    table = rows(folder)
    width = max([len(r[0]) for r in table] + [9])
    print(f"{'benchmark':<{width}}  {'result':<10}  notes")
    for name, status, note in table:
        print(f"{name:<{width}}  {status:<10}  {note}")
    return 1 if any(s == "CRASHED" for _, s, _ in table) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

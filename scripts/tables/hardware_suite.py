#!/usr/bin/env python3
"""The results table of docs/diagnosis.md from a run of benchmarks/concealed_hardware_suite.py.

    PYTHONPATH=. python benchmarks/concealed_hardware_suite.py --workers 1 --json suite.json
    python scripts/tables/hardware_suite.py suite.json

Prints the Markdown table (one row per concealed truth: cases, fully right, verdicts, named
effect sets, the range of the fitted parameters' relative errors) and the figures table.
Reads the suite's JSON (or its --rows JSON lines); computes nothing else.
"""
from __future__ import annotations

import json
import re
import sys
from collections import Counter
from pathlib import Path

#: The docs' name of a truth where the suite's label says less.
DISPLAY = {
    "stiction": "stiction (a Stribeck curve)",
    "backlash": "backlash (compliant mesh)",
    "second_mode": "second_mode (and the clamped-free first mode: truth {mode_shape, "
                   "second_mode})",
}


def truth_of(label: str) -> str:
    """'s2 clean-3' -> 'clean', 's1 stiction + gravity' -> 'stiction + gravity'."""
    t = re.sub(r"^s\d+\s+", "", label)
    return re.sub(r"-\d+$", "", t)


def rows_of(path: str) -> list[dict]:
    text = Path(path).read_text()
    try:
        return json.loads(text)["rows"]
    except ValueError:
        return [json.loads(line) for line in text.splitlines() if line.strip()]


def _counts(items) -> str:
    c = Counter(items)
    return ", ".join(f"{k} {n}" for k, n in sorted(c.items(), key=lambda kv: (-kv[1], kv[0])))


def table(rows: list[dict]) -> str:
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(truth_of(r["label"]), []).append(r)
    order = sorted(groups, key=lambda t: (t != "clean", t.startswith("out_of_library"),
                                          min(rows.index(r) for r in groups[t])))
    out = ["| truth | cases | right | verdicts | named | parameter error |",
           "|---|---|---|---|---|---|"]
    for t in order:
        g = groups[t]
        named = Counter(", ".join(r["named"]) or "-" for r in g)
        named_s = "; ".join(f"{k} ({n})" for k, n in
                            sorted(named.items(), key=lambda kv: (-kv[1], kv[0])))
        errs = [abs(e["relative_error"]) for r in g for e in r["parameter_errors"].values()]
        if not errs:
            err = "-"
        elif len(errs) == 1:
            err = f"{100 * errs[0]:.1f} %"
        else:
            err = f"{100 * min(errs):.1f}-{100 * max(errs):.1f} %"
        right = sum(bool(r["right"]) for r in g)
        out.append(f"| {DISPLAY.get(t, t)} | {len(g)} | {right}/{len(g)} | "
                   f"{_counts(r['verdict'] for r in g)} | {named_s} | {err} |")
    return "\n".join(out)


def figures(rows: list[dict]) -> str:
    lib = [r for r in rows if r["kind"] == "library"]
    clean = [r for r in rows if r["kind"] == "clean"]
    ool = [r for r in rows if r["kind"] == "out_of_library"]
    errs = sorted((abs(e["relative_error"]), k, r["label"]) for r in lib
                  for k, e in r["parameter_errors"].items())
    right = sum(bool(r["right"]) for r in lib)
    false = sum(r["verdict"] != "no_mismatch" for r in clean)
    ok = sum(bool(r["right"]) for r in ool)
    med = errs[len(errs) // 2][0] if len(errs) % 2 else (
        0.5 * (errs[len(errs) // 2 - 1][0] + errs[len(errs) // 2][0]) if errs else float("nan"))
    top = errs[-1] if errs else None

    def yes(b):
        return "yes" if b else "no"

    lines = ["| figure | measured | target | met |", "|---|---|---|---|",
             f"| library cases fully right (verdict and effect set) | {right}/{len(lib)} = "
             f"{100 * right / max(len(lib), 1):.1f} % | >= 95 % | "
             f"{yes(right >= 0.95 * len(lib))} |",
             f"| false alarms on clean cases | {false}/{len(clean)} | 0 | {yes(false == 0)} |",
             f"| out-of-library cases `unexplained`, no library effect named | {ok}/{len(ool)} = "
             f"{100 * ok / max(len(ool), 1):.0f} % | >= 90 % | {yes(ok >= 0.9 * len(ool))} |"]
    if top is not None:
        lines.append(f"| median fitted-parameter error | {100 * med:.1f} % (max "
                     f"{100 * top[0]:.1f} %: {top[1]} of `{top[2]}`) | <= 10 % | "
                     f"{yes(med <= 0.1)} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: hardware_suite.py SUITE.json", file=sys.stderr)
        return 2
    try:
        rows = rows_of(argv[0])
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {argv[0]}: {exc}", file=sys.stderr)
        return 2
    print(table(rows))
    print()
    print(figures(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

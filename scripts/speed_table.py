#!/usr/bin/env python3
"""Regenerate the speed table of docs/speed.md from the benchmarks' JSON (``make bench``).

    python scripts/speed_table.py out/bench docs/speed.md

Reads bench_simulation.json, bench_cli_help.json and bench_diagnose.json from the folder
(written by ``make bench``) and replaces the text between the ``<!-- speed-table -->`` and
``<!-- /speed-table -->`` markers. Every figure is printed with its baseline from the same
run and the machine the run reported; a benchmark that is missing or ran in smoke mode is
left out (with a note) rather than shown with stale numbers.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

BEGIN, END = "<!-- speed-table -->", "<!-- /speed-table -->"


def load(folder: Path, name: str):
    path = folder / f"{name}.json"
    if not path.exists():
        return None
    text = path.read_text()
    data = json.loads(text[text.find("{"):]) if "{" in text else None
    return None if not data or data.get("smoke") else data


def ms(s: float) -> str:
    return f"{s * 1e3:.3g} ms"


def yes(flag) -> str:
    return "met" if flag else "**missed**"


def table(folder: Path) -> str:
    lines = ["| what | kernel / now | baseline (same run) | ratio | target | |",
             "|---|---|---|---|---|---|"]
    notes, machines = [], []
    sim = load(folder, "bench_simulation")
    if sim:
        machines.append(f"bench_simulation: {sim['machine']}")
        s = sim["single_2s_min_jerk"]
        batch_key = next(k for k in sim if k.startswith("batch_"))
        b = sim[batch_key]
        lines.append(f"| 2 s min-jerk slew, `simulate()` (CPU time) | {ms(s['kernel']['cpu_s'])} | "
                     f"{ms(s['reference']['cpu_s'])} (`simulate_reference`) | "
                     f"{s['speedup_cpu']:.1f}x | >= 30x | {yes(sim['met']['single_speedup'])} |")
        lines.append(f"| same, a new parameter set every call | {ms(s['kernel_fresh_params']['cpu_s'])} | "
                     f"{ms(s['reference']['cpu_s'])} | {s['speedup_cpu_fresh_params']:.1f}x | | |")
        lines.append(f"| batch of {b['members']} x 2 s slew, `simulate_batch()` (CPU time) | "
                     f"{ms(b['kernel']['cpu_s'])} | {ms(b['reference']['cpu_s'])} "
                     f"(`simulate_batch_reference`) | {b['speedup_cpu']:.1f}x | >= 10x | "
                     f"{yes(sim['met']['batch_speedup'])} |")
        if "kernel_member_by_member" in b:
            lines.append(f"| same batch, kernel member by member instead of in pairs | "
                         f"{ms(b['kernel_member_by_member']['cpu_s'])} | "
                         f"{ms(b['reference']['cpu_s'])} | "
                         f"{b['reference']['cpu_s'] / b['kernel_member_by_member']['cpu_s']:.1f}x"
                         f" | | |")
        for name, e in sim.get("effects_2s_min_jerk", {}).items():
            lines.append(f"| 2 s slew with {name}, `simulate()` (CPU time) | "
                         f"{ms(e['kernel']['cpu_s'])} | {ms(e['reference']['cpu_s'])} | "
                         f"{e['speedup_cpu']:.1f}x | | |")
        lines.append(f"| agreement kernel vs reference, max abs theta | {sim['agreement_rad']:.1g} rad "
                     f"| | | <= 1e-12 rad | {yes(sim['met']['agreement'])} |")
        if sim.get("kernel_compile") is not None:
            c, k = sim["kernel_compile"], sim["kernel_cached_load"]
            cpu = (f" ({c['process_cpu_s']:.1f} s CPU for the whole process)"
                   if "process_cpu_s" in c else "")
            lines.append(f"| first `simulate()` in a fresh process, empty numba cache (compiles) | "
                         f"{c['first_simulate_wall_s']:.1f} s{cpu} | | | reported | |")
            lines.append(f"| first `simulate_batch()` after that, empty cache (compiles) | "
                         f"{c['first_simulate_batch_wall_s']:.1f} s | | | reported | |")
            lines.append(f"| first `simulate()` / `simulate_batch()`, cache on disk | "
                         f"{k['first_simulate_wall_s']:.2f} s / "
                         f"{k['first_simulate_batch_wall_s']:.2f} s | | | reported | |")
    else:
        notes.append("bench_simulation: no full run in the folder")
    cli = load(folder, "bench_cli_help")
    if cli:
        machines.append(f"bench_cli_help: {cli['machine']}")
        lines.append(f"| slowest `flexlink [cmd] --help` (wall) | {cli['worst_help_wall_s']:.2f} s | "
                     f"{cli['former_eager_imports_wall_s']:.2f} s (former eager imports); "
                     f"{cli['interpreter_start_wall_s']:.2f} s (bare interpreter) | "
                     f"{cli['former_eager_imports_wall_s'] / cli['worst_help_wall_s']:.1f}x | "
                     f"<= 0.5 s | {yes(cli['met']['worst_help_wall_s'])} |")
        if "worst_help_cpu_s" in cli:
            lines.append(f"| same, CPU time of the process | {cli['worst_help_cpu_s']:.2f} s | "
                         f"{cli['former_eager_imports_cpu_s']:.2f} s (former eager imports); "
                         f"{cli['interpreter_start_cpu_s']:.2f} s (bare interpreter) | "
                         f"{cli['former_eager_imports_cpu_s'] / cli['worst_help_cpu_s']:.1f}x | "
                         f"| |")
    else:
        notes.append("bench_cli_help: no full run in the folder")
    dia = load(folder, "bench_diagnose")
    if dia:
        machines.append(f"bench_diagnose: {dia.get('machine', '?')}")
        best = dia.get("best_total_s_per_case") or {r["case"]: r["total_s"] for r in dia["runs"]}
        per = ", ".join(f"{case}: {t:.1f} s" for case, t in best.items())
        lines.append(f"| diagnosis, 3 bags x 6 s, whole library (worst case, wall, best of "
                     f"{dia.get('repeats', 1)}) | "
                     f"{dia['worst_total_s']:.1f} s | ({per}) | | <= 10 s | "
                     f"{yes(dia['met']['worst_total_s'])} |")
        if all("total_cpu_s" in r for r in dia["runs"]):
            cpu: dict = {}
            for r in dia["runs"]:
                cpu[r["case"]] = min(cpu.get(r["case"], float("inf")), r["total_cpu_s"])
            per = ", ".join(f"{case}: {t:.1f} s" for case, t in cpu.items())
            worst = max(cpu.values())
            lines.append(f"| same, CPU time (worst case) | {worst:.1f} s | ({per}) | | | |")
        if dia.get("kernel_first_calls_s") is not None:
            lines.append(f"| diagnosis benchmark's kernel load before its cases (wall) | "
                         f"{dia['kernel_first_calls_s']:.2f} s | | | reported | |")
    else:
        notes.append("bench_diagnose: no full run in the folder")
    out = "\n".join(lines) + "\n\nMachine and load during each run: " + "; ".join(machines) + "."
    if notes:
        out += "\n\nNot in this table: " + "; ".join(notes) + "."
    return out


def main(argv: list[str]) -> int:
    folder, doc = Path(argv[1]), Path(argv[2])
    text = doc.read_text()
    if BEGIN not in text or END not in text:
        print(f"{doc}: markers {BEGIN} ... {END} not found", file=sys.stderr)
        return 2
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    doc.write_text(f"{head}{BEGIN}\n{table(folder)}\n{END}{tail}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

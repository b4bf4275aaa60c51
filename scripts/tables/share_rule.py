#!/usr/bin/env python3
"""The explained-share rule and its null check on the hardware suite, per kind of case.

    PYTHONPATH=. python scripts/tables/share_rule.py --rows share.jsonl         # 45 cases
    PYTHONPATH=. python scripts/tables/share_rule.py --only second_mode --rows sm.jsonl
    python scripts/tables/share_rule.py --from-rows share.jsonl                 # the table only

Runs the cases of benchmarks/concealed_hardware_suite.py one after another in this process
through the suite's own ``run_case`` (so each case's row, and the suite's summary figures
printed last, are those of ``concealed_hardware_suite.py --workers 1``), keeps from each
diagnosis every selection round's held-out check (``null.rounds[]``: the data's held-out mean
square, its null's median, the lower-tail p-value, ``share_applies``) and its refitted
candidates (delta BIC, held-out improvement, share), and prints per kind of case (clean,
library, out-of-library): the rounds, those in which the share rule did not apply, the
refits it refused where it applied, and the refits accepted only because it did not apply
(beating the round's threshold and the held-out rule with a share under min_share).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import concealed_hardware_suite as S  # noqa: E402

import flexlink_ros.diagnosis as D  # noqa: E402
from flexlink_ros.diagnosis.settings import MIN_HELDOUT, MIN_SHARE  # noqa: E402

KINDS = ("clean", "library", "out_of_library")


def _rounds(report) -> list[dict]:
    out, cands = [], [c.as_dict() for c in report.candidates]
    for r in report.null.get("rounds", []):
        refits = [c for c in cands if c["round"] == r["round"] and c["refit"]]
        out.append({"round": r["round"], "threshold": r["threshold"],
                    "heldout_mean_square": r.get("heldout_mean_square", {}).get("all"),
                    "null_median": (r.get("null_heldout_mean_square_median") or {}).get("all"),
                    "p_below": r.get("heldout_below_null_p"),
                    "share_applies": r.get("share_applies", True),
                    "refits": [{"effect": c["effect"], "delta_bic": c["delta_bic"],
                                "heldout": c["heldout_improvement"],
                                "share": c["explained_share"], "accepted": c["accepted"]}
                               for c in refits]})
    return out


def run(cases, rows_file: str | None) -> list[dict]:
    real, last = D.diagnose, {}

    def keeping(*args, **kw):
        last["report"] = rep = real(*args, **kw)
        return rep

    D.diagnose = keeping          # run_case imports it from the package at call time
    rows = []
    try:
        for k, case in enumerate(cases, 1):
            row = S.run_case(case)
            row["rounds"] = _rounds(last.pop("report"))
            rows.append(row)
            print(f"[{k}/{len(cases)}] {row['label']}: {row['verdict']} {row['named']} "
                  f"({'right' if row['right'] else 'WRONG'})", file=sys.stderr, flush=True)
            if rows_file:
                with open(rows_file, "a") as fh:
                    fh.write(json.dumps(row, default=float) + "\n")
    finally:
        D.diagnose = real
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| cases | n | selection rounds | share not applied (data below the null) | "
             "refits refused by the share | accepted only because it did not apply |",
             "|---|---|---|---|---|---|"]
    for kind in KINDS:
        rs = [r for r in rows if r["kind"] == kind]
        if not rs:
            continue
        n_rounds = void = refused = 0
        let = []
        for r in rs:
            for rd in r.get("rounds", []):
                n_rounds += 1
                void += not rd["share_applies"]
                for c in rd["refits"]:
                    passes = (c["delta_bic"] is not None and c["delta_bic"] < rd["threshold"]
                              and c["heldout"] is not None and c["heldout"] > MIN_HELDOUT)
                    if passes and c["share"] is not None and c["share"] < MIN_SHARE:
                        if rd["share_applies"]:
                            refused += 1
                        elif c["accepted"]:
                            let.append(f"{r['label']} round {rd['round']}: {c['effect']} "
                                       f"(share {c['share']:.2f})")
        lines.append(f"| {kind} | {len(rs)} | {n_rounds} | {void} | {refused} | "
                     f"{'; '.join(let) if let else '-'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="1,2,3", help="comma-separated seeds (15 cases each)")
    ap.add_argument("--only", default="", help="run only cases whose label contains this")
    ap.add_argument("--rows", metavar="FILE", help="append each case's row here (JSON lines)")
    ap.add_argument("--from-rows", metavar="FILE", help="print the table of saved rows, run nothing")
    args = ap.parse_args(argv)
    if args.from_rows:
        try:
            rows = [json.loads(line) for line in Path(args.from_rows).read_text().splitlines()
                    if line.strip()]
        except (OSError, ValueError) as exc:
            print(f"error: --from-rows {args.from_rows}: {exc}", file=sys.stderr)
            return 2
    else:
        try:
            seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
        except ValueError:
            print(f"error: --seeds must be comma-separated integers, got {args.seeds!r}",
                  file=sys.stderr)
            return 2
        cases = [c for s in seeds for c in S.build_cases(s) if args.only in c["label"]]
        if not cases:
            print(f"error: no suite case matches --only {args.only!r}", file=sys.stderr)
            return 2
        rows = run(cases, args.rows)
    print(table(rows))
    print(json.dumps(S.summarise(rows)["figures"], default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())

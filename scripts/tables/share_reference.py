#!/usr/bin/env python3
"""The explained-share rule on one hardware-suite case, against three references for the excess.

    PYTHONPATH=. python scripts/tables/share_reference.py "s2 second_mode" second_mode

Builds the case's recordings as benchmarks/concealed_hardware_suite.py does (the hardware-grade
plant, flexlink_ros.hardware), runs the diagnosis step by step with the default settings up to
the round where CANDIDATE is refitted, and prints per series the held-out mean square of the
current model's residual (noise units) beside its null's (the median of 24 replicas of the
current model with noise in the loop), then the candidate's share of the pooled excess over
three references: 1 (the rule of diagnose()), the null's held-out mean square with the tip's
white sensor part at its window-median level (data.local_difference_noise), and that window
level alone (1 on the hub).
"""
from __future__ import annotations

import hashlib
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import concealed_hardware_suite as S  # noqa: E402

from flexlink_ros.diagnosis import Diagnosis, DiagnosisSettings  # noqa: E402
from flexlink_ros.diagnosis.core import _n  # noqa: E402
from flexlink_ros.diagnosis.data import local_difference_noise  # noqa: E402
from flexlink_ros.diagnosis.null import loop_noise, replicate  # noqa: E402


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: share_reference.py LABEL CANDIDATE", file=sys.stderr)
        return 2
    label, name = argv
    cases = [c for s in (1, 2, 3) for c in S.build_cases(s) if c["label"] == label]
    if not cases:
        print(f"error: no suite case labelled {label!r}", file=sys.stderr)
        return 2
    case = dict(cases[0])
    case["label_seed"] = int(hashlib.sha1(case["label"].encode()).hexdigest()[:6], 16)
    recs = S.make_recordings(case)
    nominal = S._params(S.testbed_params(), case["nominal"])
    d = Diagnosis(nominal, recs, DiagnosisSettings())
    d.decide_measurements()
    before = d.current
    rnd = None
    while True:
        before = d.current
        rnd = d.select_round()
        if rnd is None:
            print(f"error: {name} was never refitted", file=sys.stderr)
            return 1
        row = next((r for r in rnd.refitted if r.name == name), None)
        if row is not None:
            break
    pb = d.problem
    n = _n(pb, "held")
    data = pb.rss(before.fit.residuals, "held")
    ns = replicate(pb, before.params, before.fit.theta0, before.fit.outputs,
                   loop_noise(pb, before.params), 24, seed=1)
    per = [pb.rss(r, "held") for r in ns.residuals]
    tip_window = local_difference_noise([r.tip for r in recs], recs[0].rate) \
        if "tip" in pb.signals else None
    print(f"{label}: round {rnd.round} on top of {before.effects}, threshold "
          f"{rnd.threshold:.1f}; {name}: delta BIC {row.delta_bic:.1f}, held-out "
          f"{100 * row.heldout_improvement:.2f} %, share (rule) {row.explained_share:.3f}")
    print("noise (whole recordings): " + ", ".join(f"{k} {v:.4g}" for k, v in pb.sigma.items())
          + (f"; tip window median {tip_window:.4g}" if tip_window else ""))
    print("| recording | signal | held-out mean square | its null's (median of 24) |")
    print("|---|---|---|---|")
    ref_null = ref_window = ms_old = 0.0
    for key, (rss, cnt) in data.items():
        i, s = key
        m = float(np.median([p[key][0] / cnt for p in per]))
        print(f"| {recs[i].name} | {s} | {rss / cnt:.3f} | {m:.3f} |")
        w = (tip_window / pb.sigma[s]) ** 2 if s == "tip" and tip_window else 1.0
        ref_null += cnt * (m - 1.0 + w if s == "tip" else m)
        ref_window += cnt * w
        ms_old += rss
    ms_old, ref_null, ref_window = ms_old / n, ref_null / n, ref_window / n
    removed = row.explained_share * max(ms_old - 1.0, 0.05)   # ms_old (1 - ratio)
    print(f"pooled held-out mean square {ms_old:.3f}; the candidate removes {removed:.4f} "
          f"({100 * removed / ms_old:.2f} %)")
    for what, ref in (("1 (the rule)", 1.0), ("the null, tip sensor at its window level",
                                              ref_null),
                      ("the window level alone", ref_window)):
        print(f"reference {what}: {ref:.3f}, excess {ms_old - ref:+.3f}, share "
              f"{removed / max(ms_old - ref, 0.05):.3f}")
    return 0 if math.isfinite(removed) else 1


if __name__ == "__main__":
    sys.exit(main())

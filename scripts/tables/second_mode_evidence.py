"""How much of the hardware's second mode is in the concealed hardware suite's recordings.

    PYTHONPATH=. .venv/bin/python scripts/tables/second_mode_evidence.py ["s2 second_mode" ...]

For each case (default: the suite's two second_mode cases) the recordings are made as
benchmarks/concealed_hardware_suite.py makes them but with the other cases' 0.2 mm tip noise
(the suite records this case with a 0.03 mm tip sensor), and again with ``hardware.modes: 1`` (the
same clamped-free first mode, no second mode, the same noise seeds). Printed first: the
hardware's second mode (flexlink_ros.hardware.modes), normalised to the first mode's modal mass
as effects.second_mode is (coupling x Mtq to the hub, tip gain x phi(L) at the tip). Per case:

* the second mode's ringing in the tip: sum over the samples of ((hp(tip_2 - tip_1)) /
  noise_tip)^2, hp being the resonator screening's zero-phase high-pass
  (flexlink_ros.diagnosis.localisation.mode_resonances), on every sample of the 90 deg step and
  on its training blocks (diagnosis.data.fold_masks);
* ``diagnose`` on the case: verdict, effects named, the second_mode candidate's screened delta
  BIC in the last round (and, when it was refitted, its refit delta BIC and the share of the
  held-out excess it explains);
* the resonator screening of the improved model's tip residual on the training blocks: the best
  refined frequency, its damping, its tip response c g, its p-value and the threshold it must
  beat (99.9 % family-wise, Bonferroni over the grid);
* ``diagnose`` on variants of the case: modes 1 (the shape alone), the second mode's damping
  at 0.1 %, and the suite's own case (a tip sensor of 0.03 mm).
"""
from __future__ import annotations

import hashlib
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import scipy.signal as sps

ROOT = Path(__file__).resolve().parent.parent.parent
sys.path.insert(0, str(ROOT))

from flexlink_ros.diagnosis import candidates as C  # noqa: E402
from flexlink_ros.diagnosis import diagnose  # noqa: E402
from flexlink_ros.diagnosis.data import fold_masks  # noqa: E402
from flexlink_ros.diagnosis.localisation import mode_resonances, zero_phase_filter  # noqa: E402
from flexlink_ros.hardware.modes import modal_beam  # noqa: E402
from flexlink_ros.model.flexible import FlexibleLinkModel  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402


def _suite():
    spec = importlib.util.spec_from_file_location(
        "concealed_hardware_suite", ROOT / "benchmarks" / "concealed_hardware_suite.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _case(S, label):
    seed = int(label.split()[0][1:])
    case = dict(next(c for c in S.build_cases(seed) if c["label"] == label))
    case["label_seed"] = int(hashlib.sha1(case["label"].encode()).hexdigest()[:6], 16)
    return case


def _diagnose(S, case):
    nominal = testbed_params().replace(case["nominal"]) if case["nominal"] else testbed_params()
    recs = S.make_recordings(case)
    rep = diagnose(nominal, recs)
    rows = [c for c in rep.candidates if c.name == "second_mode" and c.applicable]
    last = max(rows, key=lambda c: c.round) if rows else None
    if last is None:
        return rep, recs, "-"
    text = f"{last.screened_delta_bic:+.1f}"
    if last.delta_bic is not None:   # refitted: its delta BIC and the share it explains
        text += f" (refit {last.delta_bic:+.1f}, share {last.explained_share:.2f})"
    return rep, recs, text


def _variant(case, **hardware):
    out = dict(case)
    out["hardware"] = {**case["hardware"], **hardware}
    return out


def main(argv: list[str]) -> int:
    S = _suite()
    labels = argv or ["s2 second_mode", "s3 second_mode"]
    noise_tip = S.NOISE["sensor.noise_tip"]
    beam = modal_beam(testbed_params().link, 2)   # the hardware's exact eigenfunctions
    gain = math.sqrt(beam.M[0, 0] / beam.M[1, 1])  # mode 2 normalised to mode 1's modal mass
    coupling = beam.m[1] / beam.m[0] * gain
    print(f"The hardware's second mode: {beam.clamped_frequencies[1]:.2f} rad/s clamped, "
          f"{beam.hub_free_frequencies(testbed_params().actuator.inertia)[1]:.2f} rad/s hub "
          f"free; coupling {coupling:+.3f}, tip gain {gain:.3f}, c g {coupling * gain:+.4f}")
    print()
    print("| case | ringing chi^2 on the step (all / training) | verdict, named | second_mode "
          "screened delta BIC | resonator: w rad/s, damping, c g, p (threshold) |")
    print("|---|---|---|---|---|")
    variants = []
    for label in labels:
        precise = _case(S, label)   # the suite's case: a precise tip sensor
        case = _variant(precise, **{"sensor.noise_tip": noise_tip})   # the other cases' 0.2 mm
        rep, recs, sm_dbic = _diagnose(S, case)
        recs1 = S.make_recordings(_variant(case, **{"hardware.modes": 1}))
        m = FlexibleLinkModel.from_params(rep.improved_params)
        lo = C.SECOND_MODE_MIN_RATIO * m.clamped_frequency
        sos = sps.butter(4, 0.6 * lo / (math.pi * recs[0].rate), btype="highpass", output="sos")
        hp = zero_phase_filter(sos)
        train, _ = fold_masks(recs)
        step = 0
        d = hp(np.asarray(recs[step].tip) - np.asarray(recs1[step].tip)) / noise_tip
        chi_all, chi_train = float(d @ d), float(np.sum(d[train[step]] ** 2))
        scored: list = []
        mode_resonances(rep.recordings, rep.outputs_improved, rep.residuals_improved, train,
                        rep.noise, rep.signals, m, lo=lo, scored=scored)
        res = "-"
        if scored:
            p, w, cg, z, alpha = min(scored)
            res = f"{w:.1f}, {z:.3f}, {cg:+.3f}, {p:.2g} (< {alpha:.2g})"
        named = ", ".join(f["effect"] for f in rep.findings) or "-"
        print(f"| {label} | {chi_all:.1f} / {chi_train:.1f} | {rep.verdict}, {named} | {sm_dbic} "
              f"| {res} |")
        variants.append((label, case, precise))
    print()
    print("| case, variant | verdict, named | second_mode screened delta BIC |")
    print("|---|---|---|")
    for label, case, precise in variants:
        for name, var in (("hardware.modes: 1", _variant(case, **{"hardware.modes": 1})),
                          ("second mode damping 0.1 %",
                           _variant(case, **{"hardware.higher_mode_damping": 0.001})),
                          ("tip sensor 0.03 mm (the suite's case)", precise)):
            rep, _, sm_dbic = _diagnose(S, var)
            named = ", ".join(f["effect"] for f in rep.findings) or "-"
            print(f"| {label}, {name} | {rep.verdict}, {named} | {sm_dbic} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

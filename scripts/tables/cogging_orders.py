"""Per-order cogging evidence on one case of the hardware suite (the tables of docs/diagnosis.md).

    PYTHONPATH=. .venv/bin/python scripts/tables/cogging_orders.py "s2 cogging" [--seed 2]
    PYTHONPATH=. .venv/bin/python scripts/tables/cogging_orders.py "s2 backlash + cogging" \
        --accept backlash --orders 9,10,11,18,31,32,33,39,64

Builds the case's three recordings exactly as benchmarks/concealed_hardware_suite.py does
(flexlink_ros.hardware, the suite's seeds), refits the nominal model as diagnose() does first,
and prints one JSON object:

* ``signature``: what the hardware's cogging itself leaves in the recordings: the same case
  recorded with the cogging amplitude set to 0 (same noise seeds), the difference in noise
  units, its chi^2 per recording and signal (all samples and the training samples);
* ``orders``: for every order 1-72 the exact screening of diagnose() (a pair of probes in
  quadrature simulated through the reference plant, base parameters re-adjusted to first
  order): delta BIC with the rest offsets charged to the effect (``plain``) and with one free
  offset per rest run of the hub (``rest_free``, :func:`rest_runs`), and the chi^2 the pair
  removes from the residual with the rest offsets removed (``moving_chi2``: the statistic of
  the order screen, localisation.cogging_orders, on the model itself) and what the pair's
  training fit (rest offsets charged) removes from the held-out residual (``heldout_chi2``);
* ``linear``: the orders the order screen hands on (its confidence set, best first);
* ``true_order_refit``: the full refit of the true order started at the true values.
Cases without cogging print the orders alone. ``--accept EFFECT`` first runs diagnose()'s selection
with that candidate alone (n_null 0) and screens on top of the model it accepts (the combined
case: the compliant backlash, whose Python plant makes each order's pair cost seconds, hence
``--orders``).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import concealed_hardware_suite as suite  # noqa: E402
from flexlink_ros.diagnosis import candidates as C  # noqa: E402
from flexlink_ros.diagnosis import core as K  # noqa: E402
from flexlink_ros.diagnosis.data import (check_inputs, encoder_lattice, fold_masks,  # noqa: E402
                                         noise_levels, signals_of)
from flexlink_ros.diagnosis.fitting import Budget, Problem  # noqa: E402
from flexlink_ros.model.flexible import FlexibleLinkModel  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402


def without_rest_offsets(X: np.ndarray, groups) -> np.ndarray:
    """X (samples along axis 0) with each rest run's mean removed: one free offset per run."""
    X = np.array(X, float, copy=True)
    for g in groups:
        X[g] -= X[g].mean(axis=0)
    return X


def _case(label: str, seed: int) -> dict:
    found = [c for c in suite.build_cases(seed) if c["label"] == label]
    if not found:
        raise SystemExit(f"error: no case {label!r} in seed {seed}")
    case = dict(found[0])
    case["label_seed"] = int(hashlib.sha1(case["label"].encode()).hexdigest()[:6], 16)
    return case


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("label")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--accept", metavar="EFFECT", help="accept this candidate first")
    ap.add_argument("--orders", default="", help="comma-separated orders (default 1-72)")
    args = ap.parse_args(argv)
    try:
        order_list = [int(x) for x in args.orders.split(",") if x.strip()] or list(range(1, 73))
    except ValueError:
        print(f"error: --orders must be comma-separated integers, got {args.orders!r}",
              file=sys.stderr)
        return 2
    case = _case(args.label, args.seed)
    hw = case["hardware"]
    recs = suite.make_recordings(case)
    has_cogging = bool(hw.get("hardware.cogging_amplitude"))
    quiet_cog = dict(case, hardware={**hw, "hardware.cogging_amplitude": 0.0})
    recs0 = suite.make_recordings(quiet_cog) if has_cogging else []
    nominal = suite._params(testbed_params(), case["nominal"])

    recs = check_inputs(nominal, recs)
    signals = signals_of(recs)
    lattice = encoder_lattice([r.theta for r in recs])
    sigma = noise_levels(recs, signals, lattice, nominal)
    train, held = fold_masks(recs, 1.0, ())
    problem = Problem(recs, signals, sigma, train, held, Budget(None))
    as_given = problem.evaluate(nominal)
    ctx0 = K._context(problem, K.Stage(nominal, [], as_given, []), lattice, light=True)
    free0 = C.base_free(nominal, ctx0, None)
    fit0 = problem.fit(nominal, free0, apply=C.apply_values, max_iter=8, final_jacobian=True)
    problem.theta0 = list(fit0.theta0)
    base = K._score(problem, K.Stage(fit0.params, free0, fit0, []))
    if args.accept:
        from flexlink_ros.diagnosis import Diagnosis, DiagnosisSettings
        d = Diagnosis(nominal, recs, DiagnosisSettings(candidates=[args.accept], n_null=0,
                                                       max_effects=1))
        d.select()
        if args.accept not in d.current.effects:
            raise SystemExit(f"error: {args.accept} was not accepted")
        problem, base = d.problem, d.current

    signature = []
    for i, (r1, r0) in enumerate(zip(recs, recs0) if has_cogging else ()):
        for s in signals:
            dz = (getattr(r1, s) - getattr(r0, s)) / sigma[s]
            m = train[i]
            signature.append({"recording": r1.name, "signal": s, "chi2": float(dz @ dz),
                              "chi2_train": float(dz[m] @ dz[m])})

    ctx = K._context(problem, base, lattice)
    linear = [{"order": n, "amplitude": a} for n, a, _ in ctx.cogging_orders]
    proj = K._Projector(base.fit.jacobian)
    r_cur = proj(problem.stacked(base.fit.residuals))
    h_cur = problem.stacked(base.fit.residuals, "held")
    ll_cur = K._screen_loglik(problem, r_cur)
    pen = 2 * math.log(max(K._n(problem, "train"), 1))
    groups = K._stacked_rest_groups(problem)  # the order screen's own rest runs
    cand = next(c for c in C.library() if c.name == "cogging")
    ctx.cogging_orders = [(1, 5e-4, 0.0)]
    rr = without_rest_offsets(r_cur, groups)
    orders = []
    for n in order_list:
        cols, held = [], []
        for ph in (0.0, 0.5 * math.pi):
            probe = {"effects.cogging.cycles_per_rev": n, "effects.cogging.amplitude": 5e-4,
                     "effects.cogging.phase": ph}
            ev = problem.evaluate(K._candidate_start(base, cand, ctx, probe),
                                  theta0=base.fit.theta0)
            cols.append(r_cur - proj(problem.stacked(ev.residuals)))
            held.append(h_cur - problem.stacked(ev.residuals, "held"))
        D, Dh = np.column_stack(cols), np.column_stack(held)
        row = {"order": n}
        for name, DD in (("plain", D), ("rest_free", without_rest_offsets(D, groups))):
            beta, *_ = np.linalg.lstsq(DD, r_cur, rcond=None)
            row[name] = -2 * (K._screen_loglik(problem, r_cur - DD @ beta) - ll_cur) + pen
            row[f"{name}_amplitude"] = 5e-4 * math.hypot(*beta)
        DD = without_rest_offsets(D, groups)
        beta, *_ = np.linalg.lstsq(DD, rr, rcond=None)
        e = rr - DD @ beta
        row["moving_chi2"] = float(rr @ rr - e @ e)
        beta, *_ = np.linalg.lstsq(D, r_cur, rcond=None)   # the training fit, on held-out
        eh = h_cur - Dh @ beta
        row["heldout_chi2"] = float(h_cur @ h_cur - eh @ eh)
        orders.append(row)

    if not has_cogging:
        print(json.dumps({"case": case["label"], "sigma": sigma, "linear": linear,
                          "best_rest_free": sorted(orders, key=lambda r: -r["moving_chi2"])[:5],
                          "orders": orders}, default=float))
        return 0
    n_true = int(hw["hardware.cogging_cycles"])
    truth = {"effects.cogging.cycles_per_rev": n_true,
             "effects.cogging.amplitude": hw["hardware.cogging_amplitude"],
             "effects.cogging.phase": hw["hardware.cogging_phase"]}
    ctx.cogging_orders = [(n_true, truth["effects.cogging.amplitude"],
                           truth["effects.cogging.phase"])]
    st = K._refit_candidate(problem, base, cand, ctx, truth,
                            K._candidate_start(base, cand, ctx, truth), 5)
    refit = None if st is None else {"delta_bic": st.bic - base.bic, **cand.report(st.params)}
    m = FlexibleLinkModel.from_params(base.params)
    print(json.dumps({
        "case": case["label"], "true": truth, "sigma": sigma, "J": m.J,
        "signature": signature,
        "signature_chi2_train": sum(r["chi2_train"] for r in signature),
        "linear": linear,
        "best_plain": sorted(orders, key=lambda r: r["plain"])[:5],
        "best_rest_free": sorted(orders, key=lambda r: r["rest_free"])[:5],
        "true_order": next((r for r in orders if r["order"] == n_true), None),
        "true_order_refit": refit, "orders": orders}, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Cogging order selection and per-probe screening penalties (constructed cases that can fail)."""
from __future__ import annotations

import math

import numpy as np
from scipy import signal as sps

from flexlink_ros.diagnosis import candidates as C
from flexlink_ros.diagnosis import localisation as L
from flexlink_ros.diagnosis.null import ProbeEffect, screening_null
from flexlink_ros.model.flexible import FlexibleLinkModel
from flexlink_ros.params import testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk

P = testbed_params()
M = FlexibleLinkModel.from_params(P)
SIGMA = 3e-4      # rad, hub angle noise
RATE = 50.0


def _cogging_case(n_true=10, alias=18, seed=4):
    """Three slews with rests at 0, pi/2, pi/4 and -pi/4: the residual is an order-n_true
    cogging response while the hub moves (through the rigid closed loop) and, where it rests,
    an offset equal to what an order-``alias`` torque would give there (n and n + 8 agree at
    multiples of pi / 4): the stop positions the noise in the loop decides."""
    rng = np.random.default_rng(seed)
    b, a = L.closed_loop_filter(M.J, P.servo.kp, P.servo.kd, P.actuator.viscous, RATE)
    recs, residuals = [], []
    for k, target in enumerate((math.pi / 2, math.pi / 4, -math.pi / 4)):
        theta = min_jerk(target, 2.5, 6.0, RATE)
        theta = np.concatenate([np.zeros(50), theta[:-50]])   # 1 s at rest before the move
        n = theta.size
        meas = theta + SIGMA * rng.standard_normal(n)
        t = np.arange(n) / RATE
        rec = Recording(f"slew{k}", t, theta, meas, np.gradient(theta, 1 / RATE),
                        np.zeros(n), rate=RATE)
        moving = L.rest_runs(meas, SIGMA, RATE) < 0
        cog = sps.lfilter(b, a, -4e-4 * np.sin(n_true * theta + 0.7))
        rest = sps.lfilter(b, a, -6e-4 * np.sin(alias * theta + 2.1))
        r = np.where(moving, cog, rest) + SIGMA * rng.standard_normal(n)
        recs.append(rec)
        residuals.append({"theta": r})
    return recs, residuals


def _orders(recs, residuals):
    masks = [np.ones(len(r), bool) for r in recs]
    return L.cogging_orders(recs, residuals, masks, SIGMA, M.J, P.servo.kp, P.servo.kd,
                            P.actuator.viscous, top=4)


def test_rest_runs_find_where_the_hub_holds_still():
    recs, _ = _cogging_case()
    lab = L.rest_runs(recs[0].theta, SIGMA, RATE)
    t = recs[0].t
    assert np.all(lab[t < 0.8] == 0)                  # before the move
    assert np.all(lab[(t > 1.3) & (t < 3.2)] == -1)   # moving
    assert np.all(lab[t > 4.0] == 1) and lab.max() == 1


def test_the_cogging_order_is_chosen_by_the_moving_hub_not_by_its_stop_positions():
    recs, residuals = _cogging_case()
    orders = _orders(recs, residuals)
    assert orders and orders[0][0] == 10
    # amplitude roughly (the construction cuts the response's tails where the rests begin)
    assert abs(orders[0][1] - 4e-4) < 0.3 * 4e-4


def test_without_free_rest_offsets_an_alias_of_the_rest_angles_would_win(monkeypatch):
    # the same case with the rest offsets charged to the torque (a frictionless hub): the
    # order whose values at the rest angles match the stop offsets wins (what the screening
    # did before); this makes the test above discriminate
    recs, residuals = _cogging_case()
    monkeypatch.setattr(L, "without_rest_offsets", lambda X, groups: np.array(X, float))
    orders = _orders(recs, residuals)
    assert orders and orders[0][0] in (18, 26, 34, 42, 50, 58, 66) and orders[0][0] != 10


def test_stop_offsets_alone_give_no_cogging_order():
    rng = np.random.default_rng(9)
    recs, residuals = _cogging_case()
    for rec, res in zip(recs, residuals):
        lab = L.rest_runs(rec.theta, SIGMA, RATE)
        r = SIGMA * rng.standard_normal(len(rec))
        for run in range(lab.max() + 1):
            r[lab == run] += SIGMA * rng.normal(0.0, 1.5)    # where the hub stopped
        res["theta"] = r
    assert _orders(recs, residuals) == []


def test_backlash_probes_pay_for_their_own_form():
    ctx = C.Context(peak_tau=2.0, kp=P.servo.kp, theta_span=math.pi / 2, first_mode=10.4,
                    residual_peaks=[], lattice=None)
    cand = next(c for c in C.library() if c.name == "backlash")
    counts = []
    for probe in cand.probes(P, ctx):
        p = C.apply_values(P, {**cand.fixed(P, ctx), **probe})
        counts.append((probe.get("effects.backlash.mesh_frequency", 0.0) > 0,
                       len(cand.free(p, ctx))))
    assert {c for rigid_or_mesh, c in counts if not rigid_or_mesh} == {1}
    assert {c for rigid_or_mesh, c in counts if rigid_or_mesh} == {3}


def test_screening_null_uses_each_probes_own_penalty():
    rng = np.random.default_rng(3)
    n, log_n = 400, math.log(400)
    d_rigid, d_mesh = rng.standard_normal(n), rng.standard_normal(n)
    reps = [rng.standard_normal(n) for _ in range(6)]

    def ll(e):
        return -0.5 * e.size * (math.log(2 * math.pi * float(e @ e) / e.size) + 1.0)

    effects = {"backlash": (3 * log_n, [ProbeEffect("scale", d_rigid, penalty=1 * log_n),
                                        ProbeEffect("scale", d_mesh, penalty=3 * log_n)])}
    got = screening_null(ll, reps, effects)["best_delta_bic"]

    def best(r, d, pen):
        a = min(max(float(d @ r) / float(d @ d), 0.0), 1.5)
        g = max(ll(r - d), ll(r - a * d)) - ll(r)
        return pen - 2.0 * g
    want = [min(best(r, d_rigid, log_n), best(r, d_mesh, 3 * log_n)) for r in reps]
    assert np.allclose(got, want)
    # the candidate's penalty applies to a probe without its own
    effects = {"backlash": (3 * log_n, [ProbeEffect("scale", d_rigid)])}
    got3 = screening_null(ll, reps, effects)["best_delta_bic"]
    assert np.allclose(got3, [best(r, d_rigid, 3 * log_n) for r in reps])

"""The cogging order screen: the order from the moving hub and the tip, the rest offsets free.

The screen's arithmetic is checked on synthetic columns (no plant); what it finds is checked on
recordings of the hardware-grade plant (flexlink_ros.hardware, independent of the reference
plant whose probes the screen simulates), the cases of benchmarks/concealed_hardware_suite.py.
"""
from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import load_benchmark

from flexlink_ros.diagnosis.localisation import cogging_orders

ROOT = Path(__file__).resolve().parent.parent


def _trajectory(n_samples: int = 1200):
    """A hub angle that moves and rests five times (rad), with the rest runs' indices."""
    stops = [0.0, 0.31, 0.93, 1.42, 0.71, 0.17]
    seg = n_samples // (2 * (len(stops) - 1))
    theta, rest = [], []
    for a, b in zip(stops[:-1], stops[1:]):
        theta.append(a + (b - a) * (1 - np.cos(np.linspace(0, math.pi, seg))) / 2)
        rest.append(np.arange(seg) + len(theta) * seg)
        theta.append(np.full(seg, b))
    return np.concatenate(theta), rest


def _columns(theta, rest, n):
    """Synthetic first-order effect of order n: periodic while moving, a constant at rest
    (the static displacement a frictionless loop would give a resting hub)."""
    D = np.column_stack([-np.sin(n * theta), -np.cos(n * theta)])
    return D


def _screen(r, rh, pair, rest, **kw):
    """cogging_orders with training and held-out samples on the same trajectory."""
    return cogging_orders((r, rh), lambda n: (lambda D: None if D is None else (D, D))(pair(n)),
                          (rest, rest), probe_amplitude=5e-4, **kw)


def test_rest_offsets_do_not_decide_the_order():
    """A residual whose moving part is order 10 and whose rest offsets match order 30: the
    screen names 10; with the rest offsets charged (no rest runs given) 30 wins."""
    rng = np.random.default_rng(3)
    theta, rest = _trajectory()
    moving = np.ones(theta.size, bool)
    for g in rest:
        moving[g] = False
    signal = 0.4 * _columns(theta, rest, 10) @ np.array([1.0, 0.5]) * moving
    offsets = 3.0 * _columns(theta, rest, 30) @ np.array([0.3, 1.0])
    for g in rest:
        signal[g] += offsets[g]
    r = signal + rng.standard_normal(theta.size)
    rh = signal + rng.standard_normal(theta.size)

    def pair(n):
        return _columns(theta, rest, n)

    with_rest = _screen(r, rh, pair, rest, max_order=40)
    assert with_rest and with_rest[0][0] == 10
    assert 30 not in [n for n, _, _ in with_rest]
    charged = _screen(r, rh, pair, [], max_order=40)
    assert charged and charged[0][0] == 30


def test_amplitude_and_phase_of_the_best_order():
    """-A sin(n th + ph) = A cos(ph) (-sin n th) + A sin(ph) (-cos n th), per unit probe."""
    theta, rest = _trajectory()
    a, A, ph = 5e-4, 3e-4, 1.1
    signal = (A / a) * _columns(theta, rest, 7) @ np.array([math.cos(ph), math.sin(ph)])
    rng = np.random.default_rng(1)
    out = _screen(signal + 1e-3 * rng.standard_normal(theta.size),
                  signal + 1e-3 * rng.standard_normal(theta.size),
                  lambda n: _columns(theta, rest, n), [], max_order=20)
    n, amp, phase = out[0]
    assert n == 7 and amp == pytest.approx(A, rel=1e-3)
    assert math.remainder(phase - ph, 2 * math.pi) == pytest.approx(0.0, abs=1e-3)


def test_noise_alone_gives_no_order():
    rng = np.random.default_rng(5)
    theta, rest = _trajectory()
    hits = 0
    for _ in range(20):
        hits += bool(_screen(rng.standard_normal(theta.size), rng.standard_normal(theta.size),
                             lambda n: _columns(theta, rest, n), rest))
    assert hits <= 1      # alpha 1e-3 Bonferroni over the 72 orders


def test_orders_the_data_cannot_tell_apart_are_all_handed_on():
    """Two orders with almost the same effect: both in the confidence set, a third far off
    is not."""
    rng = np.random.default_rng(2)
    theta, rest = _trajectory()
    base = _columns(theta, rest, 12)
    twin = base + 0.02 * rng.standard_normal(base.shape)
    far = _columns(theta, rest, 3)

    def pair(n):
        return {12: base, 13: twin, 3: far}.get(n)

    signal = 0.3 * base @ np.array([1.0, 0.0])
    out = [n for n, _, _ in _screen(signal + rng.standard_normal(theta.size),
                                    signal + rng.standard_normal(theta.size), pair, [],
                                    max_order=20)]
    assert set(out[:2]) == {12, 13} and 3 not in out


def test_an_order_that_the_heldout_samples_contradict_is_not_handed_on():
    """Structure of the training samples alone (the held-out ones carry the opposite): the
    training fit makes the held-out residual worse, so nothing is handed on; with held-out
    samples that carry it too, the order is."""
    rng = np.random.default_rng(4)
    theta, rest = _trajectory()
    signal = 0.4 * _columns(theta, rest, 9) @ np.array([1.0, 0.3])
    r = signal + rng.standard_normal(theta.size)
    pair = lambda n: _columns(theta, rest, n)   # noqa: E731
    assert _screen(r, -signal + rng.standard_normal(theta.size), pair, rest) == []
    assert _screen(r, signal + rng.standard_normal(theta.size), pair, rest)[0][0] == 9


# -- on the hardware-grade plant ----------------------------------------------------------------

def _suite():
    return load_benchmark("concealed_hardware_suite")


def _case(label: str, seed: int):
    s = _suite()
    case = dict(next(c for c in s.build_cases(seed) if c["label"] == label))
    case["label_seed"] = int(hashlib.sha1(case["label"].encode()).hexdigest()[:6], 16)
    from flexlink_ros.params import testbed_params
    return case, s.make_recordings(case), s._params(testbed_params(), case["nominal"])


def test_the_order_set_holds_the_hardwares_order_where_the_linear_screen_missed_it():
    """`s2 cogging` (order 10, 0.31 mN m, hardware plant): the rigid frictionless linear screen
    listed 53, 61, 52, 60, 69, ... (the stop offsets); the set now holds the true order."""
    from flexlink_ros.diagnosis import Diagnosis
    case, recs, nominal = _case("s2 cogging", 2)
    where = Diagnosis(nominal, recs).locate()
    orders = [n for n, _, _ in where.cogging_orders]
    assert int(case["hardware"]["hardware.cogging_cycles"]) in orders
    assert all(n < 30 for n in orders)


def test_hardware_cogging_is_named_with_its_order():
    """`s1 cogging` (order 20, 0.32 mN m): cogging alone, order 20, amplitude within 10 %."""
    from flexlink_ros.diagnosis import diagnose
    case, recs, nominal = _case("s1 cogging", 1)
    rep = diagnose(nominal, recs)
    assert rep.verdict == "missing_physics"
    assert [f["effect"] for f in rep.findings] == ["cogging"]
    par = rep.findings[0]["parameters"]
    assert par["effects.cogging.cycles_per_rev"] == case["hardware"]["hardware.cogging_cycles"]
    assert par["effects.cogging.amplitude"] == pytest.approx(
        case["hardware"]["hardware.cogging_amplitude"], rel=0.1)


def test_a_refit_that_stalls_short_of_its_screening_goes_on_with_fresh_columns():
    """A refit with the reused base columns that ends short of the screening's first-order
    prediction by more than log n is continued once with every column fresh (the better fit
    is kept); without a prediction, or when the refit reaches it, nothing more is run."""
    from flexlink_ros.diagnosis import Diagnosis, DiagnosisSettings
    from flexlink_ros.diagnosis import candidates as C
    from flexlink_ros.diagnosis import core as K
    case, recs, nominal = _case("s1 cogging", 1)
    d = Diagnosis(nominal, recs, DiagnosisSettings(n_null=0))
    d.decide_measurements()
    problem, current = d.problem, d.current
    ctx = K._context(problem, current, d.lattice)
    cand = next(c for c in C.library() if c.name == "cogging")
    proj = K._Projector(current.fit.jacobian)
    r_cur = proj(problem.stacked(current.fit.residuals))
    n = K._n(problem, "train")
    dbic, probe, p_start = K._screen_candidate(problem, current, cand, ctx, proj, r_cur,
                                               K._screen_loglik(problem, r_cur), math.log(n))
    real_fit, calls = problem.fit, []

    def stalling_fit(p, free, **kw):   # the reused-column refit gains nothing at all
        calls.append(kw.get("known_columns") is not None)
        if kw.get("known_columns") is not None:
            return problem.evaluate(C.apply_values(p, {"effects.cogging.amplitude": 0.0}),
                                    theta0=kw.get("theta0"))
        return real_fit(p, free, **kw)

    problem.fit = stalling_fit
    st = K._refit_candidate(problem, current, cand, ctx, probe, p_start, 3, screened=dbic)
    assert calls == [True, False]
    assert st.bic - current.bic < dbic + math.log(n)
    calls.clear()
    K._refit_candidate(problem, current, cand, ctx, probe, p_start, 3)
    assert calls == [True]
    problem.fit, calls[:] = real_fit, []
    st = K._refit_candidate(problem, current, cand, ctx, probe, p_start, 3, screened=dbic)
    assert st.bic - current.bic < dbic + math.log(n)   # reached: no second fit was needed


def test_structure_of_the_training_samples_alone_is_not_called_cogging():
    """`s1 flexible_mode` (hardware without cogging, nominal second-order): after the flexible
    mode is accepted, order 8 explains chi^2 43 of the training samples (mostly the step's hub),
    but its fit makes the held-out residual worse: no order is handed on."""
    from flexlink_ros.diagnosis import Diagnosis, DiagnosisSettings
    from flexlink_ros.diagnosis import core as K
    case, recs, nominal = _case("s1 flexible_mode", 1)
    d = Diagnosis(nominal, recs, DiagnosisSettings(candidates=["flexible_mode"], n_null=0,
                                                   max_effects=1))
    d.select()
    assert d.current.effects == ["flexible_mode"]
    assert K._cogging_screen(d.problem, d.current) == []

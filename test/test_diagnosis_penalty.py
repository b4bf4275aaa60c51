"""Screening penalties per probe form (backlash: rigid 1, compliant 3) in the data and the null."""
from __future__ import annotations

import math

import numpy as np

from flexlink_ros.diagnosis import candidates as C
from flexlink_ros.diagnosis.null import ProbeEffect, screening_null
from flexlink_ros.params import testbed_params

P = testbed_params()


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

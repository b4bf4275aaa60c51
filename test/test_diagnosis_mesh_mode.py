"""The compliant-mesh backlash and second-mode candidates on small synthetic recordings
(reference plant with the effect, seeded noise): the screening's starts and the refits."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.diagnosis import diagnose
from flexlink_ros.diagnosis.localisation import mode_resonances
from flexlink_ros.model import FlexibleLinkModel
from flexlink_ros.params import testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

P = testbed_params()
NOISE = {"sensor.noise_theta": 3e-4, "sensor.noise_theta_dot": 3e-3, "sensor.noise_tip": 1e-4}
# near the 50 Hz recording's Nyquist rate (157 rad/s), lightly damped, its tip against its hub
MODE = {"frequency": 145.0, "coupling": 0.2, "damping": 0.001, "tip_gain": -0.8}


def _recordings(truth, duration=4.0, seed=1):
    cmds = [("step90", step(math.pi / 2, duration)),
            ("minjerk45", min_jerk(math.pi / 4, 2.0, duration))]
    return [Recording.from_sim(simulate(truth.replace({**NOISE, "sensor.seed": 10 * seed + i}),
                                        cmd), name=name) for i, (name, cmd) in enumerate(cmds)]


def _hub_free_frequency(p) -> float:
    """Second-mode frequency of the 3-DOF pencil with the hub free (independent of the plant)."""
    m = FlexibleLinkModel.from_params(p)
    sm = p.effects["second_mode"]
    c2 = sm["coupling"] * m.Mtq
    M = np.array([[m.J, m.Mtq, c2], [m.Mtq, m.Mqq, 0.0], [c2, 0.0, m.Mqq]])
    K = np.diag([0.0, m.Kqq, m.Mqq * sm["frequency"] ** 2])
    return float(np.max(np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(M, K)).real))))


@pytest.fixture(scope="module")
def mode_case():
    truth = P.replace({"effects.second_mode": MODE})
    return truth, _recordings(truth)


def test_resonator_closed_form_is_the_zoh_discretisation():
    from scipy.signal import cont2discrete
    from flexlink_ros.diagnosis.localisation import _resonator
    for w, z in ((100.0, 0.01), (150.0, 0.001), (20.0, 0.3)):
        b, a, _ = cont2discrete(([1.0], [1.0, 2 * z * w, w * w]), 0.02, method="zoh")
        got_b, got_a = _resonator(w, z, 50.0)
        assert np.allclose(got_b, np.ravel(b), rtol=1e-9, atol=0)
        assert np.allclose(got_a, np.ravel(a), rtol=1e-12, atol=1e-15)


def test_resonator_screening_finds_a_light_fast_mode_and_its_sign(mode_case):
    truth, recs = mode_case
    pred = [simulate(P, r.theta_c, r.t[-1], theta0=float(r.theta[0])) for r in recs]
    res = [{"tip": r.tip - s.tip} for r, s in zip(recs, pred)]
    masks = [np.ones(r.t.size, bool) for r in recs]
    found = mode_resonances(recs, None, res, masks, {"tip": NOISE["sensor.noise_tip"]},
                            ["tip"], FlexibleLinkModel.from_params(P), lo=13.5)
    assert found, "no resonance found"
    w, cg, zeta = found[0]
    # the sampled (closed-loop, hub nearly free at 150 rad/s) frequency, to the fine grid
    assert w == pytest.approx(_hub_free_frequency(truth), rel=0.01)
    assert cg < 0            # the tip moves against the hub coupling (tip_gain < 0)
    assert zeta <= 0.005


def test_second_mode_candidate_recovers_frequency_and_damping(mode_case):
    truth, recs = mode_case
    rep = diagnose(P, recs, candidates=["second_mode"], n_null=8, n_bootstrap=0)
    assert [f["effect"] for f in rep.findings] == ["second_mode"], rep.summary()
    got = rep.findings[0]["parameters"]
    assert got["effects.second_mode.frequency"] == pytest.approx(MODE["frequency"], rel=0.01)
    assert got["effects.second_mode.damping"] == pytest.approx(0.001, abs=0.001)
    assert rep.verdict == "missing_physics", rep.summary()


def test_zero_phase_filter_is_bitwise_sosfiltfilt():
    """The second-mode screening's cached zero-phase filter gives exactly scipy's sosfiltfilt."""
    import numpy as np
    import scipy.signal as sps

    from flexlink_ros.diagnosis.localisation import zero_phase_filter
    rng = np.random.default_rng(1)
    for n in (31, 301, 1500):
        for cut in (0.05, 0.3):
            sos = sps.butter(4, cut, btype="highpass", output="sos")
            x = rng.standard_normal(n).cumsum()
            assert np.array_equal(zero_phase_filter(sos)(x), sps.sosfiltfilt(sos, x))
            X = rng.standard_normal((4, n)).cumsum(axis=1)
            rows = zero_phase_filter(sos)(X)
            assert all(np.array_equal(rows[i], sps.sosfiltfilt(sos, X[i])) for i in range(4))

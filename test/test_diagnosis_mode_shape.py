"""The mode_shape candidate: complete like the other library entries, and found on recordings of
the hardware-grade plant (flexlink_ros.hardware: the exact clamped-free eigenfunction, not the
Ritz mode the candidate switches on) whose only difference from the nominal is the first mode's
shape."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from flexlink_ros.diagnosis import BIC_THRESHOLD, CANDIDATE_NAMES, diagnose
from flexlink_ros.diagnosis import candidates as C
from flexlink_ros.hardware import record
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import min_jerk, step

P = testbed_params()
ROOT = Path(__file__).resolve().parent.parent
CTX = C.Context(peak_tau=2.0, kp=P.servo.kp, theta_span=1.6, first_mode=10.4,
                residual_peaks=[], lattice=None)
#: the hardware plant with only eq. 3's physics, but its one mode clamped-free
CLAMPED_FREE_HARDWARE = {"hardware.modes": 1, "hardware.mode_shape": "clamped_free",
                         "hardware.mesh_frequency": 0.0, "hardware.backlash": 0.0,
                         "hardware.breakaway": 0.0, "hardware.current_lag": 0.0,
                         "hardware.torque_limit": 0.0, "hardware.dac_bits": 0,
                         "hardware.cogging_amplitude": 0.0, "hardware.ripple_amplitude": 0.0,
                         "hardware.delay": 0.0, "hardware.tilt": 0.0}
NOISE = {"sensor.noise_theta": 3e-4, "sensor.noise_theta_dot": 3e-3, "sensor.noise_tip": 2e-4}


def _candidate():
    return next(c for c in C.library() if c.name == "mode_shape")


def test_mode_shape_is_a_complete_library_entry():
    assert "mode_shape" in CANDIDATE_NAMES
    cand = _candidate()
    assert cand.kind == "structure" and cand.summary and cand.signature
    assert cand.applicable(P, CTX) is None
    assert "already" in cand.applicable(P.replace({"model.mode_shape": "clamped_free"}), CTX)
    second = P.replace({"model.type": "second_order", "second_order": {"wn": 4.1, "zeta": 0.15}})
    assert "flexible" in cand.applicable(second, CTX)
    assert cand.free(P, CTX) == [] and cand.probes(P, CTX) == [{}]
    switched = C.apply_values(P, {**cand.fixed(P, CTX), **cand.probes(P, CTX)[0]})
    assert switched.model.mode_shape == "clamped_free"
    rep = cand.report(switched)
    assert rep["clamped_frequency_rad_s"] == pytest.approx(10.409, abs=1e-3)
    assert rep["centrifugal_coefficient_kg_m6"] > 0
    # documented where every candidate is: the module's table and docs/diagnosis.md's
    assert "mode_shape" in C.__doc__
    assert "| `mode_shape` |" in (ROOT / "docs" / "diagnosis.md").read_text()


def test_hypotheses_know_the_structural_change():
    from flexlink_ros.experiment.hypotheses import _STRUCTURE
    assert _STRUCTURE["mode_shape"] == {"model.mode_shape": "clamped_free"}


@pytest.fixture(scope="module")
def clamped_free_recordings():
    truth = P.replace({**NOISE, "model.type": "hardware", **CLAMPED_FREE_HARDWARE})
    cmds = [("step90", step(math.pi / 2, 6.0)), ("minjerk45", min_jerk(math.pi / 4, 2.0, 6.0))]
    return [record(truth, cmd, 6.0, seed=31 + i, name=name) for i, (name, cmd) in enumerate(cmds)]


def test_the_clamped_free_first_mode_is_named(clamped_free_recordings):
    """Eq. 3's shape against the hardware's clamped-free mode: named, nothing beside it."""
    rep = diagnose(P, clamped_free_recordings,
                   candidates=["mode_shape", "input_delay", "torque_saturation"], n_null=8,
                   n_bootstrap=0)
    assert rep.verdict == "missing_physics", rep.summary()
    assert [f["effect"] for f in rep.findings] == ["mode_shape"]
    assert rep.findings[0]["delta_bic"] < -BIC_THRESHOLD


def test_the_polynomial_hardware_is_not_called_clamped_free():
    """Recordings of the hardware with eq. 3's polynomial mode: mode_shape is not named."""
    hw = {**CLAMPED_FREE_HARDWARE, "hardware.mode_shape": "polynomial"}
    truth = P.replace({**NOISE, "model.type": "hardware", **hw})
    recs = [record(truth, step(math.pi / 2, 6.0), 6.0, seed=41, name="step90")]
    rep = diagnose(P, recs, candidates=["mode_shape"], n_null=8, n_bootstrap=0)
    assert rep.verdict == "no_mismatch", rep.summary()
    assert not rep.findings

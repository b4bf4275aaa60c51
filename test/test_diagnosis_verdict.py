"""The verdict's effect size, the saturation screening and the shipped nominal-physics bags."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal as sps

from flexlink_ros.diagnosis import diagnose
from flexlink_ros.diagnosis.core import _immaterial_notes
from flexlink_ros.diagnosis.null import (MATERIAL_MEAN_SQUARE, MATERIAL_WINDOW, StructureTest,
                                         loop_noise, material, replicate, structure_test)
from flexlink_ros.params import testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

from test_diagnosis_null import _problem

P = testbed_params()
REPO = Path(__file__).resolve().parent.parent


def _row(ms, ms0, win, win0):
    return {"mean_square": ms, "mean_square_null_median": ms0, "window_mean_square": win,
            "window_mean_square_null_median": win0}


def test_material_is_the_energy_beyond_the_null():
    assert not material(_row(1.03, 1.05, 1.94, 2.04))["material"]       # re-coloured only
    assert material(_row(1.05 + MATERIAL_MEAN_SQUARE, 1.05, 2.0, 2.04))["material"]
    local = {**_row(1.0, 1.05, 2.04 + MATERIAL_WINDOW, 2.04), "window_mean_square_p": 1e-6}
    assert material(local, level=1e-4)["material"]                        # a local structure
    assert not material({**local, "window_mean_square_p": 0.3}, level=1e-4)["material"]
    out = material(_row(1.10, 1.02, 2.1, 2.1))
    assert out["excess_mean_square"] == pytest.approx(0.08) and out["material"]
    assert material(_row(1.0, math.nan, 2.0, math.nan))["material"]     # no null: keep the test


def test_a_recoloured_residual_at_the_noise_level_is_structured_but_immaterial():
    prob, out = _problem()
    null = replicate(prob, P, prob.theta0, out, loop_noise(prob, P), n=12)
    res = prob.residuals(out)
    # the tip residual of the first recording low-passed and rescaled to its own energy:
    # Ljung-Box rejects it, but it carries no energy the null does not have
    e = res[0]["tip"]
    b, a = sps.butter(2, 0.25)
    c = sps.lfilter(b, a, e)
    res[0]["tip"] = c * math.sqrt(float(e @ e) / float(c @ c))
    st = structure_test(prob, res, null)
    row = next(r for r in st.rows if r["bag"] == "r0" and r["signal"] == "tip")
    assert row["structured"] and row["ljung_box_p"] < 1e-4 and row["mean_square_p"] > 0.01
    assert not row["material"] and row in st.immaterial_series(), row
    assert not st.material_series()
    note = _immaterial_notes(st)
    assert len(note) == 1 and note[0].startswith("r0 tip: beyond the null")
    assert "immaterial" in note[0]
    # an added 1.3 Hz oscillation of 5 noise RMS is material
    bad_prob, bad_out = _problem(offset=1.5e-3)
    bad = structure_test(bad_prob, bad_prob.residuals(bad_out), null)
    assert {r["signal"] for r in bad.material_series()} == {"tip"}


def test_immaterial_notes_name_the_series_and_the_figures():
    st = StructureTest(rows=[{"bag": "b", "signal": "tip", "structured": True, "material": False,
                              "mean_square": 1.03, "mean_square_null_median": 1.05,
                              "mean_square_p": 0.5, "ljung_box": 126.0,
                              "ljung_box_null_median": 26.0, "ljung_box_p": 1e-6,
                              "window_mean_square": 1.94, "window_mean_square_null_median": 2.04,
                              "window_mean_square_p": 0.6}])
    (note,) = _immaterial_notes(st)
    assert "b tip" in note and "ljung_box" in note and "1.03" in note and "1.05" in note


def test_a_clip_a_few_per_cent_below_the_peak_command_is_found():
    """The saturation screening's grid is dense just below the peak command (a 3.5 % clip)."""
    noise = {"sensor.noise_theta": 3e-4, "sensor.noise_theta_dot": 3e-3, "sensor.noise_tip": 2e-4}
    cmds = (step(math.pi / 2, 4.0), min_jerk(math.pi / 4, 2.0, 4.0))
    peak = max(float(np.max(np.abs(simulate(P, c).tau))) for c in cmds)
    limit = 0.965 * peak
    truth = P.replace({**noise, "effects.torque_saturation": {"limit": limit}})
    recs = [Recording.from_sim(simulate(truth.replace({"sensor.seed": 7 + i}), c), name=f"r{i}")
            for i, c in enumerate(cmds)]
    rep = diagnose(P, recs, candidates=["torque_saturation", "input_delay"], n_null=8,
                   n_bootstrap=0, max_effects=1)
    assert rep.verdict == "missing_physics", rep.summary()
    assert [f["effect"] for f in rep.findings] == ["torque_saturation"]
    assert rep.findings[0]["parameters"]["effects.torque_saturation.limit"] == pytest.approx(
        limit, rel=0.01)


def test_the_shipped_nominal_physics_tilt_bags_give_gravity_and_missing_physics():
    """The README's diagnose example: the hardware plant with only a hidden 0.5 deg tilt."""
    from flexlink_ros.bags import read_recording
    bags = [REPO / "bags" / "hardware" / f"nominal_tilt_0.5deg_{m}"
            for m in ("min_jerk_90deg_2s", "high_fidelity_90deg_2s")]
    rep = diagnose(P, [read_recording(b) for b in bags], n_bootstrap=0)
    assert rep.verdict == "missing_physics", rep.summary()
    assert [f["effect"] for f in rep.findings] == ["gravity"]
    assert rep.findings[0]["parameters"]["effects.gravity.tilt"] == pytest.approx(
        0.5 * math.pi / 180, rel=0.03)


def test_a_static_friction_level_needs_a_sliding_level_first():
    """With cd = 0 Coulomb friction is named first; stiction and Stribeck sit on top of it."""
    from flexlink_ros.diagnosis import candidates as C
    ctx = C.Context(peak_tau=2.0, kp=P.servo.kp, theta_span=1.6, first_mode=10.0,
                    residual_peaks=[], lattice=None)
    lib = {c.name: c for c in C.library()}
    bare = P.replace({"actuator.coulomb": 0.0})
    for name in ("stiction", "stribeck"):
        assert "no Coulomb friction" in (lib[name].applicable(bare, ctx) or "")
        assert lib[name].applicable(P, ctx) is None
    assert lib["coulomb_friction"].applicable(bare, ctx) is None

"""The missing-physics finder: behaviour on data with known truth (tests that can fail)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexlink_ros.diagnosis import DiagnosisError, diagnose, encoder_lattice
from flexlink_ros.diagnosis.data import difference_noise, fold_masks
from flexlink_ros.diagnosis.localisation import significant_intervals
from flexlink_ros.params import load_params, testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

P = testbed_params()
NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}
DURATION = 5.0


def _commands():
    return [("step90", step(math.pi / 2, DURATION)),
            ("minjerk90", min_jerk(math.pi / 2, 2.0, DURATION))]


def recordings(truth, seed=1, with_tip=True, sim=simulate):
    out = []
    for i, (name, cmd) in enumerate(_commands()):
        res = sim(truth.replace({**NOISE, "sensor.seed": 100 * seed + i}), cmd)
        rec = Recording.from_sim(res, name=name)
        if not with_tip:
            rec.tip = None
        out.append(rec)
    return out


def _ripple_sim(params, theta_c, amplitude=0.015, freq=4.3):
    """The closed loop with a torque ripple in time (outside the candidate library)."""
    return simulate(params, theta_c,
                    torque_disturbance=lambda t: amplitude * math.sin(2 * math.pi * freq * t))


@pytest.fixture(scope="module")
def paper_case():
    """The paper's case: a model without Coulomb friction against testbed data with it."""
    nominal = P.replace({"actuator.coulomb": 0.0})
    return diagnose(nominal, recordings(P, seed=3))


def test_paper_case_names_coulomb_friction_and_estimates_cd(paper_case):
    rep = paper_case
    assert rep.verdict == "missing_physics"
    assert [f["effect"] for f in rep.findings] == ["coulomb_friction"]
    f = rep.findings[0]
    cd, se = f["parameters"]["actuator.coulomb"], f["stderr"]["actuator.coulomb"]
    assert 0 < se < 0.05 * cd
    assert abs(cd - P.actuator.coulomb) <= 3 * se, (cd, se)
    assert f["delta_bic"] < -100 and f["heldout_improvement"] > 0.5
    # the fit improves to the noise level, on held-out samples too
    for h in rep.heldout:
        if h["signal"] == "theta":
            assert h["rmse_after"] < 0.1 * h["rmse_before"]
            assert h["rmse_after"] < 1.5 * NOISE["sensor.noise_theta"]
    # where: it is located, and the residual is largest with the hub at rest / reversing
    assert rep.mismatch and all(w["t_end"] > w["t_start"] for w in rep.mismatch)
    assert "at rest" in rep.mismatch_regime or "reversal" in rep.mismatch_regime
    # the improved model carries the finding
    assert rep.improved_params.actuator.coulomb == pytest.approx(cd)


def test_report_json_has_every_field(paper_case, tmp_path):
    d = paper_case.to_dict()
    assert d["verdict"] in ("missing_physics", "no_mismatch", "unexplained")
    assert set(d["nominal"]) >= {"params", "fit"}
    for key in ("nominal", "improved", "refitted"):
        rows = d[key]["fit"]
        assert {(r["bag"], r["signal"]) for r in rows} == {(b, s) for b in ("step90", "minjerk90")
                                                            for s in ("theta", "tip")}
        for r in rows:
            assert isinstance(r["rmse"], float) and isinstance(r["nrmse"], float)
    for c in d["parameter_changes"]:
        assert set(c) >= {"name", "nominal", "fitted", "stderr"}
    for m in d["mismatch"]:
        assert set(m) >= {"bag", "t_start", "t_end", "signal", "regime"}
    for f in d["findings"]:
        assert set(f) >= {"effect", "parameters", "stderr", "evidence", "delta_bic",
                          "heldout_improvement"}
        assert isinstance(f["evidence"], str) and f["evidence"]
    assert set(d["improved"]) >= {"params_file", "fit"}
    assert isinstance(d["unexplained"], list)
    assert d["whiteness"]["before"] and d["whiteness"]["after"]
    json.dumps(d, allow_nan=False)  # plain JSON, no NaN
    paper_case.write_json(tmp_path / "r.json")
    assert json.loads((tmp_path / "r.json").read_text())["verdict"] == "missing_physics"
    paper_case.write_html(tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    assert html.count("data:image/png;base64,") == 2 and "<script" not in html
    assert "coulomb_friction" in html


def test_clean_run_is_no_mismatch():
    rep = diagnose(P, recordings(P, seed=5))
    assert rep.verdict == "no_mismatch", rep.summary()
    assert rep.findings == [] and rep.unexplained == []
    assert not any(c["significant"] for c in rep.parameter_changes)


def test_mistuned_inertia_is_a_parameter_change_not_missing_physics():
    nominal = P.replace({"actuator.inertia": 1.2 * P.actuator.inertia})
    rep = diagnose(nominal, recordings(P, seed=7))
    assert rep.verdict == "no_mismatch", rep.summary()
    assert rep.findings == []
    jm = next(c for c in rep.parameter_changes if c["name"] == "actuator.inertia")
    assert jm["significant"]
    assert jm["fitted"] == pytest.approx(P.actuator.inertia, rel=0.01)
    assert jm["nominal"] == pytest.approx(1.2 * P.actuator.inertia)
    # before the refit the nominal model was visibly off
    before = {(r["bag"], r["signal"]): r["rmse"] for r in rep.fit_nominal}
    after = {(r["bag"], r["signal"]): r["rmse"] for r in rep.fit_improved}
    assert before[("step90", "theta")] > 20 * after[("step90", "theta")]


def test_out_of_library_effect_is_unexplained_with_a_location():
    recs = recordings(P, seed=9, sim=_ripple_sim)
    rep = diagnose(P, recs)
    assert rep.verdict == "unexplained", rep.summary()
    assert rep.unexplained
    for u in rep.unexplained:
        assert u["bag"] in ("step90", "minjerk90") and 0 <= u["t_start"] < u["t_end"] <= DURATION
        assert u["description"]


def test_second_order_nominal_lacks_the_flexible_mode():
    nominal = P.replace({"model.type": "second_order"})
    rep = diagnose(nominal, recordings(P, seed=11), candidates=["flexible_mode", "coulomb_friction"])
    assert rep.verdict == "missing_physics"
    assert rep.findings[0]["effect"] == "flexible_mode"
    assert rep.improved_params.model.type == "flexible"


def test_quantised_encoder_is_a_measurement_finding():
    truth = P.replace({"sensor.encoder_counts": 8192})
    rep = diagnose(P, recordings(truth, seed=13), max_effects=0)
    names = [f["effect"] for f in rep.findings]
    assert names == ["encoder_quantization"]
    assert rep.findings[0]["parameters"]["sensor.encoder_counts"] == 8192
    assert rep.improved_params.sensor.encoder_counts == 8192


def test_improved_model_file_is_written_and_loads(tmp_path):
    out = tmp_path / "improved.yaml"
    truth = P.replace({"effects.input_delay": {"delay": 0.004}})
    rep = diagnose(P, recordings(truth, seed=15), candidates=["input_delay", "stiction"],
                   output_params=str(out), n_bootstrap=0)
    assert rep.verdict == "missing_physics" and rep.findings[0]["effect"] == "input_delay"
    p = load_params(out)
    assert p.effects["input_delay"]["delay"] == pytest.approx(0.004, rel=0.05)
    assert rep.to_dict()["improved"]["params_file"] == str(out)


def test_hub_only_recordings_work():
    nominal = P.replace({"actuator.coulomb": 0.0})
    rep = diagnose(nominal, recordings(P, seed=17, with_tip=False),
                   candidates=["coulomb_friction", "gravity"], n_bootstrap=0)
    assert rep.signals == ["theta"]
    assert [f["effect"] for f in rep.findings] == ["coulomb_friction"]


# -- bad input ------------------------------------------------------------------------------

def test_bad_input_gives_clear_errors():
    with pytest.raises(DiagnosisError, match="no recordings"):
        diagnose(P, [])
    recs = recordings(P, seed=19)
    recs[1].theta[40] = np.nan
    with pytest.raises(DiagnosisError, match=r"minjerk90.*theta.*(NaN|non-finite)"):
        diagnose(P, recs)
    recs = recordings(P, seed=19)
    with pytest.raises(DiagnosisError, match="unknown candidate.*warp_drive"):
        diagnose(P, recs, candidates=["warp_drive"])
    with pytest.raises(DiagnosisError, match="held-out bag"):
        diagnose(P, recs, heldout_bags=["nope"])
    recs[0].name = recs[1].name
    with pytest.raises(DiagnosisError, match="distinct names"):
        diagnose(P, recs)
    with pytest.raises(DiagnosisError, match="Params"):
        diagnose({"link": {}}, recordings(P, seed=19))


# -- pieces ---------------------------------------------------------------------------------

def test_noise_estimate_ignores_the_motion():
    rng = np.random.default_rng(0)
    res = simulate(P, min_jerk(math.pi / 2, 2.0, 6.0))
    for sd in (1e-4, 5e-4):
        y = res.theta + sd * rng.standard_normal(res.theta.size)
        assert difference_noise(y) == pytest.approx(sd, rel=0.15)


def test_encoder_lattice_is_found_only_on_a_lattice():
    res = simulate(P.replace({"sensor.encoder_counts": 4096, "sensor.noise_theta": 1e-4}),
                   step(1.0, 3.0))
    lat = encoder_lattice([res.theta_meas])
    assert lat is not None and lat.counts == 4096
    assert encoder_lattice([res.theta_meas + 1e-5 * np.arange(res.theta.size) ** 0.5]) is None
    assert encoder_lattice([res.theta]) is None


def test_significant_windows_find_an_injected_bump():
    rng = np.random.default_rng(1)
    z = rng.standard_normal(300)
    z[120:150] += 4.0 * np.sin(np.linspace(0, 3 * math.pi, 30))
    wins = significant_intervals(z, 50.0, level=1 - 1e-5)
    assert len(wins) == 1
    a, b = wins[0]
    assert a <= 125 and b >= 145 and b - a < 60
    assert significant_intervals(rng.standard_normal(300), 50.0, level=1 - 1e-5) == []


def test_held_out_blocks_alternate_and_skip_the_first_sample():
    recs = recordings(P, seed=21)
    train, held = fold_masks(recs, block_s=1.0)
    for tr, ho in zip(train, held):
        assert not (tr & ho).any() and not tr[0] and not ho[0]
        assert tr[1:50].all() and ho[50:100].all()
    train, held = fold_masks(recs, heldout_bags=["minjerk90"])
    assert held[1][1:].all() and not held[0].any()

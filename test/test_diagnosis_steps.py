"""diagnose() as settings, a class whose methods are the steps, and a result; the CLI's writers."""
from __future__ import annotations

import inspect
import json
import math
from dataclasses import fields

import pytest

from flexlink_ros.cli.diagnose import write_outputs
from flexlink_ros.diagnosis import (Diagnosis, DiagnosisError, DiagnosisSettings, Localisation,
                                    SelectionRound, diagnose)
from flexlink_ros.jsonsafe import plain
from flexlink_ros.params import load_params, testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

P = testbed_params()
NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}
QUICK = {"candidates": ["coulomb_friction", "input_delay"], "n_null": 6, "n_bootstrap": 0,
         "max_effects": 2}


def _recordings(truth, seed=3, duration=4.0):
    out = []
    for i, (name, cmd) in enumerate([("step90", step(math.pi / 2, duration)),
                                     ("minjerk90", min_jerk(math.pi / 2, 2.0, duration))]):
        res = simulate(truth.replace({**NOISE, "sensor.seed": 100 * seed + i}), cmd)
        out.append(Recording.from_sim(res, name=name))
    return out


def _comparable(report) -> dict:
    d = plain(report.to_dict())
    d.pop("wall_time_s")
    return d


@pytest.fixture(scope="module")
def case():
    nominal = P.replace({"actuator.coulomb": 0.0})
    return nominal, _recordings(P)


def test_settings_defaults_are_diagnoses_and_every_option_is_documented():
    sig = inspect.signature(diagnose).parameters
    for f in fields(DiagnosisSettings):
        assert sig[f.name].default == f.default, f.name
        assert f.metadata["doc"], f.name
        assert f.name in DiagnosisSettings.describe()
    assert DiagnosisSettings(**DiagnosisSettings().as_dict()) == DiagnosisSettings()


@pytest.mark.parametrize("option, value, message", [
    ("max_effects", -1, r"max_effects must be an integer >= 0 \(got -1\)"),
    ("alpha", 1.5, r"alpha must be a finite number in \(0, 1\) \(got 1.5\)"),
    ("block_s", float("nan"), r"block_s must be a finite number > 0 \(got nan\)"),
    ("n_null", 2.5, r"n_null must be an integer >= 0 \(got 2.5\)"),
    ("whiten", "yes", r"whiten must be True or False \(got 'yes'\)"),
    ("candidates", ["warp_drive"], r"candidates: unknown candidate effect\(s\) warp_drive"),
    ("min_share", -5.0, r"min_share must be a finite number in \[0, 1\] \(got -5.0\)"),
    ("free", "inertia", r"free must be a sequence of names, not the string 'inertia'"),
])
def test_a_bad_setting_is_a_one_line_error_naming_option_and_value(option, value, message):
    with pytest.raises(DiagnosisError, match=message) as err:
        DiagnosisSettings(**{option: value})
    assert "\n" not in str(err.value)


def test_whitening_without_null_replicas_is_refused():
    """The whitening filters come from the null's replicas: without them it would be skipped
    silently and the report would look whitened."""
    with pytest.raises(DiagnosisError, match=r"whiten needs n_null >= 3 \(got n_null=0\)"):
        DiagnosisSettings(whiten=True, n_null=0)


def test_settings_are_frozen_and_sequences_become_tuples():
    s = DiagnosisSettings(candidates=["gravity"], heldout_bags=["b"])
    assert s.candidates == ("gravity",) and s.heldout_bags == ("b",)
    with pytest.raises(AttributeError):
        s.max_effects = 1   # type: ignore[misc]


def test_the_steps_one_by_one_give_diagnoses_report(case, tmp_path):
    nominal, recs = case
    whole = diagnose(nominal, recs, **QUICK)
    d = Diagnosis(nominal, recs, DiagnosisSettings(**QUICK))
    base = d.refit_nominal()
    assert base.effects == [] and d.current is base
    where = d.locate()
    assert isinstance(where, Localisation) and where.windows   # Coulomb friction left out
    d.decide_measurements()
    first = d.select_round()
    assert isinstance(first, SelectionRound) and first.accepted == "coulomb_friction"
    assert first.screened[0].screened_delta_bic <= first.screened[-1].screened_delta_bic
    assert first.refitted and first.threshold <= -DiagnosisSettings().bic_threshold
    assert d.current.effects == ["coulomb_friction"]
    d.select()
    assert d.selection_done and d.select_round() is None
    final = d.final_model()
    assert final.params.actuator.coulomb > 0
    report = d.verdict()
    assert report is d.run()
    assert _comparable(report) == _comparable(whole)
    # the command line writes the files; the report names the improved model's file
    written = write_outputs(report, json_path=tmp_path / "r.json", html_path=tmp_path / "r.html",
                            params_path=tmp_path / "improved.yaml")
    assert [w for w, _ in written] == ["improved model", "report", "html"]
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["improved"]["params_file"] == str(tmp_path / "improved.yaml")
    assert load_params(tmp_path / "improved.yaml").actuator.coulomb == pytest.approx(
        report.improved_params.actuator.coulomb)
    assert "<html" in (tmp_path / "r.html").read_text().lower()


def test_a_later_step_runs_the_steps_before_it(case):
    nominal, recs = case
    d = Diagnosis(nominal, recs, DiagnosisSettings(**{**QUICK, "max_effects": 0}))
    final = d.final_model()
    assert d.base is not None and d.rounds == [] and d.current is d.base
    assert d.verdict().refitted_params.to_dict() == final.params.to_dict()


def test_a_settings_object_of_the_wrong_type_is_refused(case):
    nominal, recs = case
    with pytest.raises(DiagnosisError, match="settings must be a DiagnosisSettings"):
        Diagnosis(nominal, recs, {"max_effects": 1})


def test_the_command_lines_options_become_settings():
    from flexlink_ros.cli.diagnose import settings_from_args
    from flexlink_ros.cli.main import build_parser
    args = build_parser().parse_args(
        ["diagnose", "--model", "m.yaml", "b1", "--candidates", "gravity, cogging",
         "--max-effects", "2", "--null-replicas", "8", "--whiten", "--rest-offsets",
         "--local-noise", "--bic-threshold", "12", "--heldout-bag", "b1"])
    s = settings_from_args(args)
    assert s == DiagnosisSettings(candidates=("gravity", "cogging"), max_effects=2, n_null=8,
                                  whiten=True, rest_offsets=True, local_noise=True,
                                  bic_threshold=12.0, heldout_bags=("b1",))
    defaults = settings_from_args(build_parser().parse_args(["diagnose", "--model", "m.yaml"]))
    assert defaults == DiagnosisSettings()


def test_a_bad_command_line_option_is_exit_2_naming_it(tmp_path, capsys):
    from flexlink_ros.cli.main import main
    from flexlink_ros.params import default_params_path
    code = main(["diagnose", "--model", str(default_params_path()), str(tmp_path / "no_bag"),
                 "--null-replicas", "-3"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "n_null must be an integer >= 0 (got -3)" in err

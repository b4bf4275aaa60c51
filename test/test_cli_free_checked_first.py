"""`--free NAME...` of `flexlink diagnose`, `identify` and `iterate` is checked before any bag is
read: a bad name is one line naming the option and the value, exit code 2.

The bags named here do not exist, so an error about the bag instead would mean the bags were
read first (and a slow read of real bags would have come before the message).
"""
from __future__ import annotations

import pytest

from flexlink_ros.cli.main import main
from flexlink_ros.params import default_params_path, dump_params, testbed_params

MODEL = str(default_params_path())


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("free, words", [
    ("actuator.nonsense", ["--free actuator.nonsense", "not a numeric parameter"]),
    ("model.type", ["--free model.type", "not a numeric parameter"]),
    ("actuator.inertia,actuator.inertia", ["--free", "actuator.inertia listed twice"]),
    ("effects.stiction.breakaway", ["--free effects.stiction.breakaway",
                                    "stiction is not switched on"]),
    ("effects.stiction.excess", ["--free effects.stiction.excess", "stiction"]),
])
def test_diagnose_refuses_a_bad_free_name_before_reading_bags(tmp_path, capsys, free, words):
    rc = main(["diagnose", "--model", MODEL, str(tmp_path / "no_such_bag"), "--free", free])
    err = _one_line_error(capsys)
    assert rc == 2
    assert all(w in err for w in words), err
    assert "no_such_bag" not in err


def test_diagnose_takes_good_free_names_and_then_reads_the_bags(tmp_path, capsys):
    # an effect parameter is fine once the nominal switches the effect on (and its excess)
    nominal = tmp_path / "with_stiction.yaml"
    p = testbed_params()
    dump_params(p.replace({"effects.stiction.breakaway": p.actuator.coulomb * 1.5}), nominal)
    for free in ("actuator.coulomb,link.tip_mass", "effects.stiction.breakaway",
                 "effects.stiction.excess"):
        rc = main(["diagnose", "--model", str(nominal), str(tmp_path / "no_such_bag"),
                   "--free", free])
        assert rc == 2 and "no_such_bag" in _one_line_error(capsys)


@pytest.mark.parametrize("command", ["identify", "iterate"])
def test_identify_and_iterate_refuse_a_bad_free_name_before_reading_bags(tmp_path, capsys,
                                                                          command):
    bag = str(tmp_path / "no_such_bag")
    argv = [command, bag] if command == "identify" else [command, "--step-bag", bag]
    assert main([*argv, "--free", "actuator.nonsense"]) == 2
    err = _one_line_error(capsys)
    assert "--free actuator.nonsense" in err and "not a parameter" in err, err
    assert main([*argv, "--free", "sensor.noise_tip"]) == 2
    err = _one_line_error(capsys)
    assert "--free sensor.noise_tip" in err and "cannot be estimated" in err, err
    assert main([*argv, "--free", "actuator.coulomb"]) == 2   # good: the bag is next
    assert "no_such_bag" in _one_line_error(capsys)


def test_identify_refuses_a_bound_on_a_fixed_parameter_before_reading_bags(tmp_path, capsys):
    assert main(["identify", str(tmp_path / "no_such_bag"), "--free", "actuator.coulomb",
                 "--bound", "actuator.inertia=0.01:0.1"]) == 2
    err = _one_line_error(capsys)
    assert "--bound" in err and "actuator.inertia" in err and "not free" in err, err


@pytest.mark.parametrize("name", ["servo.rate", "model.substeps", "sensor.noise_tip"])
def test_diagnose_free_refuses_settings_of_the_experiment_before_reading(tmp_path, capsys, name):
    rc = main(["diagnose", "--model", MODEL, str(tmp_path / "no_such_bag"), "--free", name])
    err = _one_line_error(capsys)
    assert rc == 2
    assert f"--free {name}: cannot be estimated" in err and "no_such_bag" not in err

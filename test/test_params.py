"""The parameter file: every field validated, errors name file, field and value."""
from __future__ import annotations

import math

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from flexlink_ros.errors import ParameterError
from flexlink_ros.params import (SCHEMA, dump_params, load_params, params_from_dict,
                                 testbed_params)


@pytest.fixture(scope="module")
def raw():
    return testbed_params().to_dict()


def test_testbed_loads_with_derived_figures():
    p = testbed_params()
    assert p.link.rho == pytest.approx(0.16723, rel=1e-4)
    assert p.link.EI == pytest.approx(0.23527, rel=1e-4)
    assert p.servo.period == pytest.approx(0.02)
    assert p.sensor_rate == 50.0


def test_round_trip_through_yaml(tmp_path):
    p = testbed_params()
    path = tmp_path / "p.yaml"
    dump_params(p, path, header="round trip")
    q = load_params(path)
    assert q.to_dict() == p.to_dict()


@pytest.mark.parametrize("field,value,phrase", [
    ("link.tip_mass", -0.1, "must be >= 0"),
    ("link.length", "long", "must be a number"),
    ("link.length", float("nan"), "must be finite"),
    ("actuator.inertia", float("inf"), "must be finite"),
    ("servo.kp", 0.0, "must be > 0"),
    ("model.form", "exact", "must be one of"),
    ("model.centrifugal_stiffening", 1, "must be true or false"),
    ("model.substeps", 2.5, "whole number"),
    ("servo.rate", True, "must be a number"),
])
def test_bad_value_names_file_field_and_value(tmp_path, raw, field, value, phrase):
    section, name = field.split(".")
    raw = yaml.safe_load(yaml.safe_dump(raw))
    raw[section][name] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ParameterError) as e:
        load_params(path)
    msg = str(e.value)
    assert str(path) in msg and f"'{field}'" in msg and phrase in msg
    assert e.value.field == field


def test_missing_field_and_section(tmp_path, raw):
    d = yaml.safe_load(yaml.safe_dump(raw))
    del d["actuator"]["coulomb"]
    with pytest.raises(ParameterError, match="actuator.coulomb.*is missing"):
        params_from_dict(d, source="x.yaml")
    d = yaml.safe_load(yaml.safe_dump(raw))
    del d["servo"]
    with pytest.raises(ParameterError, match="'servo'.*section is missing"):
        params_from_dict(d, source="x.yaml")


def test_unknown_fields_and_effects_are_rejected(raw):
    d = yaml.safe_load(yaml.safe_dump(raw))
    d["link"]["lenght"] = 0.5
    with pytest.raises(ParameterError, match="unknown field.*lenght"):
        params_from_dict(d)
    d = yaml.safe_load(yaml.safe_dump(raw))
    d["effects"] = {"magic": {}}
    with pytest.raises(ParameterError, match="effects.magic.*unknown effect"):
        params_from_dict(d)


def test_yaml_errors_and_missing_file(tmp_path):
    with pytest.raises(ParameterError, match="file not found"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("link: [1, 2\n")
    with pytest.raises(ParameterError, match="not valid YAML at line"):
        load_params(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ParameterError, match="empty"):
        load_params(empty)


def test_yaml12_exponent_floats(tmp_path, raw):
    text = yaml.safe_dump(raw).replace("69000000000.0", "69e9")
    path = tmp_path / "e.yaml"
    path.write_text(text)
    assert load_params(path).link.youngs_modulus == 69e9


def test_replace_and_nominal():
    p = testbed_params().replace({"effects.stiction": {"breakaway": 0.03},
                                  "sensor.noise_theta": 1e-4})
    assert p.has_effect("stiction") and p.get("effects.stiction.breakaway") == 0.03
    n = p.nominal()
    assert not n.effects and n.sensor.noise_theta == 0.0
    with pytest.raises(ParameterError, match="breakaway"):
        p.replace({"effects.stiction.breakaway": 0.001})


_numeric = [(s, f) for s, fields in SCHEMA.items() if s != "second_order"
            for f, spec in fields.items() if spec.kind == "float"]
_cases = {"n": 0}


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(_numeric),
       st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                 st.none(), st.booleans(), st.lists(st.integers(), max_size=2)))
def test_property_loader_accepts_exactly_the_valid_values(raw, field, value):
    """Any value either loads as a finite number in range or raises ParameterError naming it."""
    _cases["n"] += 1
    section, name = field
    d = yaml.safe_load(yaml.safe_dump(raw))
    d[section][name] = value
    try:
        p = params_from_dict(d, source="prop.yaml")
    except ParameterError as e:
        assert f"{section}.{name}" in str(e) or "breakaway" in str(e)
        return
    got = getattr(getattr(p, section), name)
    assert isinstance(got, float) and math.isfinite(got)
    assert not isinstance(value, bool) and isinstance(value, (int, float))
    spec = SCHEMA[section][name]
    if spec.check == "positive":
        assert got > 0
    if spec.check == "nonneg":
        assert got >= 0


def test_property_case_count_reported():
    # hypothesis ran the property above in this session (same module, earlier)
    print(f"parameter-loader property cases tried: {_cases['n']}")
    assert _cases["n"] >= 100

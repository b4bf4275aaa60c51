"""`flexlink identify` and `flexlink iterate` on bags written from the simulator; the iteration API."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexlink_ros.bags import read_recording, write_bag_from_sim
from flexlink_ros.cli.main import main
from flexlink_ros.errors import IdentificationError
from flexlink_ros.identification import fit_grey_box
from flexlink_ros.identification.iteration import (SimulatedTestbed, iterate,
                                                   recording_metrics)
from flexlink_ros.params import dump_params, load_params, testbed_params
from flexlink_ros.simulation import min_jerk, simulate, step

NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_tip": 2e-4}


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    p = testbed_params().replace(NOISE)
    paths = []
    for i, c in enumerate((step(math.pi / 2, 6.0), min_jerk(0.6, 2.0, 6.0))):
        res = simulate(p.replace({"sensor.seed": 20 + i}), c)
        paths.append(str(write_bag_from_sim(res, root / f"run{i}", p)))
    return paths


def test_identify_second_order_from_a_step_bag(bags, tmp_path, capsys):
    out_json, out_yaml = tmp_path / "so.json", tmp_path / "so.yaml"
    rc = main(["identify", bags[0], "--model", "second_order", "--t-window", "0", "6",
               "--json", str(out_json), "--out", str(out_yaml)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "wn (rad/s)" in text and "NRMSE" in text
    d = json.loads(out_json.read_text())
    assert d["model"] == "second_order"
    assert d["params"]["wn"] == pytest.approx(4.147, rel=0.01)
    assert d["params"]["zeta"] == pytest.approx(0.145, rel=0.03)
    assert d["stderr"]["wn"] > 0 and d["fit"][0]["bag"] == bags[0]
    p = load_params(out_yaml)
    assert p.model.type == "second_order"
    assert "flexlink identify" in p.meta["identification"]["command"]


def test_identify_high_fidelity_from_bags(bags, tmp_path, capsys):
    start = testbed_params().replace({"actuator.coulomb": 0.025, "actuator.viscous": 0.004})
    dump_params(start, tmp_path / "start.yaml")
    rc = main(["identify", *bags, "--free", "actuator.coulomb,actuator.viscous",
               "--params", str(tmp_path / "start.yaml"), "--out", str(tmp_path / "id.yaml"),
               "--json", str(tmp_path / "id.json"), "--plots", str(tmp_path / "plots")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "actuator.coulomb" in out and "residual analysis" in out
    d = json.loads((tmp_path / "id.json").read_text())
    assert set(d["params"]) == {"actuator.coulomb", "actuator.viscous"}
    assert d["params"]["actuator.coulomb"] == pytest.approx(0.02, rel=0.01)
    assert len(d["fit"]) == 4 and {f["signal"] for f in d["fit"]} == {"theta", "tip"}
    assert load_params(tmp_path / "id.yaml").actuator.coulomb == d["params"]["actuator.coulomb"]
    assert len(list((tmp_path / "plots").glob("*.png"))) == 4


def test_bag_and_recording_give_the_same_fit(bags):
    rec = read_recording(bags[1])
    p = testbed_params().replace(NOISE)
    direct = simulate(p.replace({"sensor.seed": 21}), min_jerk(0.6, 2.0, 6.0))
    assert np.allclose(rec.theta, direct.theta_meas, atol=1e-12)
    a = fit_grey_box(testbed_params(), [rec], ["actuator.coulomb"])
    assert a.values["actuator.coulomb"] == pytest.approx(0.02, rel=0.01)


def test_identify_errors_are_one_line(bags, tmp_path, capsys):
    assert main(["identify", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing" in err
    assert main(["identify", bags[0], "--free", "actuator.nonsense"]) == 2
    assert "actuator.nonsense" in capsys.readouterr().err
    assert main(["identify", bags[0], "--bound", "actuator.coulomb=0.1"]) == 2
    assert "NAME=LOWER:UPPER" in capsys.readouterr().err
    assert main(["identify", bags[0], "--model", "second_order", "--free", "x"]) == 2
    capsys.readouterr()


def test_short_bag_is_refused(tmp_path, capsys):
    p = testbed_params()
    path = write_bag_from_sim(simulate(p, step(0.5, 0.4)), tmp_path / "short", p)
    assert main(["identify", str(path), "--model", "second_order"]) == 2
    assert "too short" in capsys.readouterr().err


def test_mostly_missing_samples_are_refused(tmp_path):
    p = testbed_params()
    res = simulate(p, step(0.5, 3.0))
    res.theta_meas[20:60] = np.nan  # the reader interpolates them and counts them
    rec = read_recording(write_bag_from_sim(res, tmp_path / "holes", p))
    with pytest.raises(IdentificationError, match="missing or non-finite"):
        fit_grey_box(p, [rec], ["actuator.coulomb"])
    res.theta_meas[:] = simulate(p, step(0.5, 3.0)).theta_meas
    res.theta_meas[70] = np.nan
    rec = read_recording(write_bag_from_sim(res, tmp_path / "one_hole", p))
    fit = fit_grey_box(p, [rec], ["actuator.coulomb"])
    assert any("interpolated" in w for w in fit.warnings)


# -- the iteration ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def iteration():
    truth = testbed_params().replace(dict(NOISE, **{"sensor.seed": 11}))
    start = testbed_params().replace({"actuator.inertia": 0.04, "link.tip_mass": 0.065,
                                      "actuator.coulomb": 0.03, "link.stiffness_scale": 0.9,
                                      "actuator.viscous": 0.008,
                                      "link.structural_damping": 0.02})
    return iterate(start, SimulatedTestbed(truth), truth=truth, rounds=3), truth


def test_iteration_improves_model_and_vibration(iteration):
    result, truth = iteration
    r = result.rounds
    assert [x.round for x in r] == list(range(len(r))) and 2 <= len(r) <= 4
    assert r[0].fit == [] and r[1].n_recordings == 1 and r[-1].n_recordings == len(r) - 1
    err = [max(abs(x.values[n] / truth.get(n) - 1) for n in x.values) for x in r]
    assert err[0] > 0.3 and err[1] < 0.05 and err[-1] < 0.02
    # designing with the identified model cuts the residual vibration on the plant
    assert r[1].vibration("true") < 0.2 * r[0].vibration("true")
    # and the model now predicts what the plant does
    assert abs(r[-1].predicted["residual_tip_max_m"] - r[-1].vibration("true")) < 2e-4
    assert result.metric_source == "true"
    table = result.table()
    assert "played tip mm" in table and table.count("\n") == len(r) + 1


def test_iteration_stops_when_converged(iteration):
    result, _ = iteration
    last, prev = result.rounds[-1], result.rounds[-2]
    improvement = 1 - last.vibration("true") / prev.vibration("true")
    rule = last.round >= 2 and last.param_change < 0.01 and improvement < 0.1
    if "converged" in result.stopped_because:
        assert rule
    else:  # ran to the limit (3 rounds after round 0) without the rule holding earlier
        assert "round limit" in result.stopped_because and len(result.rounds) == 4
        assert all(not (r.round >= 2 and r.param_change < 0.01) or
                   1 - r.vibration("true") / q.vibration("true") >= 0.1
                   for q, r in zip(result.rounds[:-2], result.rounds[1:-1]))


def test_recording_metrics_from_measured_signals():
    p = testbed_params()
    rec = SimulatedTestbed(p).play(min_jerk(0.5, 2.0, 6.0), 6.0, "x")
    m = recording_metrics(rec, 0.5, 2.0)
    true = rec.meta["simulation"]
    assert m["residual_tip_max_m"] == pytest.approx(np.max(np.abs(true.tip[100:])), rel=1e-9)
    with pytest.raises(IdentificationError, match="ends before"):
        recording_metrics(rec, 0.5, 10.0)


def test_iterate_command(tmp_path, capsys):
    rc = main(["iterate", "--perturb", "link.tip_mass=1.25", "--free",
               "link.tip_mass,actuator.coulomb", "--rounds", "2", "--tf", "2",
               "--json", str(tmp_path / "it.json"), "--out", str(tmp_path / "final.yaml"),
               "--plot", str(tmp_path / "it.png")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "round" in out and "stopped" in out
    d = json.loads((tmp_path / "it.json").read_text())
    assert len(d["rounds"]) in (2, 3)
    assert d["rounds"][0]["values"]["link.tip_mass"] == pytest.approx(0.0625)
    assert d["rounds"][-1]["values"]["link.tip_mass"] == pytest.approx(0.05, rel=0.01)
    assert load_params(tmp_path / "final.yaml").link.tip_mass == pytest.approx(0.05, rel=0.01)
    assert (tmp_path / "it.png").read_bytes()[:4] == b"\x89PNG"

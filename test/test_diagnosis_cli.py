"""`flexlink diagnose` end to end through rosbag2 bags (no ROS process involved)."""
from __future__ import annotations

import json
import math

import pytest

from flexlink_ros.bags import write_bag_from_sim
from flexlink_ros.cli.main import main
from flexlink_ros.params import dump_params, load_params, testbed_params
from flexlink_ros.simulation import min_jerk, simulate, step

P = testbed_params()
NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bags")
    out = []
    for i, cmd in enumerate((step(math.pi / 2, 4.0), min_jerk(math.pi / 2, 2.0, 4.0))):
        p = P.replace({**NOISE, "sensor.seed": 40 + i})
        path = folder / f"run{i}"
        write_bag_from_sim(simulate(p, cmd), path, p)
        out.append(str(path))
    nominal = folder / "no_coulomb.yaml"
    dump_params(P.replace({"actuator.coulomb": 0.0}), nominal)
    return out, str(nominal)


def test_cli_diagnoses_bags_and_writes_json_html_yaml(bags, tmp_path, capsys):
    paths, nominal = bags
    rc = main(["diagnose", "--model", nominal, *paths, "--json", str(tmp_path / "report.json"),
               "--html", str(tmp_path / "report.html"),
               "--candidates", "coulomb_friction,stiction,input_delay"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "verdict: missing_physics" in out and "coulomb_friction" in out
    assert "screening" in err and "refitting" in err  # progress on stderr
    d = json.loads((tmp_path / "report.json").read_text())
    assert d["verdict"] == "missing_physics"
    assert [f["effect"] for f in d["findings"]] == ["coulomb_friction"]
    assert {r["bag"] for r in d["nominal"]["fit"]} == set(paths)
    improved = load_params(d["improved"]["params_file"])
    assert improved.actuator.coulomb == pytest.approx(P.actuator.coulomb, rel=0.05)
    assert "data:image/png;base64," in (tmp_path / "report.html").read_text()


def test_cli_sim_bag_supplies_the_nominal(bags, tmp_path, capsys):
    paths, nominal = bags
    sim = tmp_path / "sim"
    p = P.replace({"actuator.coulomb": 0.0})
    write_bag_from_sim(simulate(p, step(math.pi / 2, 4.0)), sim, p)
    rc = main(["diagnose", "--model", nominal, "--sim", str(sim), paths[0], "-q",
               "--candidates", "coulomb_friction", "--json", str(tmp_path / "r.json")])
    out, _ = capsys.readouterr()
    assert rc == 0
    d = json.loads((tmp_path / "r.json").read_text())
    assert d["direct_comparison"][0]["sim"] == str(sim)
    assert d["direct_comparison"][0]["rmse"]["theta"] > 1e-3  # the recordings disagree
    assert d["findings"][0]["effect"] == "coulomb_friction"


def test_cli_bad_input_is_one_line_and_exit_2(bags, tmp_path, capsys):
    paths, nominal = bags
    assert main(["diagnose", "--model", nominal]) == 2
    err = capsys.readouterr().err
    assert "no bags given" in err and len(err.strip().splitlines()) == 1
    assert main(["diagnose", "--model", nominal, str(tmp_path / "missing_bag")]) == 2
    assert "missing_bag" in capsys.readouterr().err
    assert main(["diagnose", "--model", str(tmp_path / "nope.yaml"), paths[0]]) == 2
    assert "nope.yaml" in capsys.readouterr().err
    assert main(["diagnose", "--model", nominal, paths[0], "--candidates", "magic"]) == 2
    assert "unknown candidate" in capsys.readouterr().err

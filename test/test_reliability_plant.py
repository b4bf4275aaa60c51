"""Numerical safety of the plant node, and bad parameter files given to every node.

The simulator raises SimulationError when the tip deflection leaves model.max_tip_fraction
of L (or the state is not finite). By default (on_model_limit: rest) the plant node puts the
link at rest and runs on (test_nodes_robust.py); with on_model_limit:=stop it must log where
and why, stop advancing, publish nothing more (no garbage), and exit with code 3 while the
servo and player stay up and report the lost input.
"""
from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np
import pytest

from flexlink_ros.params import dump_params, testbed_params

REPO = Path(__file__).resolve().parent.parent
TESTBED = (REPO / "config" / "testbed.yaml").read_text()


@pytest.mark.ros
def test_plant_stops_cleanly_when_the_tip_leaves_the_validity_range(spawn, ros_context,
                                                                    tmp_path):
    pytest.importorskip("rclpy")
    from test_nodes_graph import LOOP_WITH_STATE, Collector, node_cmd, stamp
    params = testbed_params().replace({"model.max_tip_fraction": 0.05})
    path = tmp_path / "tight.yaml"
    dump_params(params, path)
    col = Collector(expect=LOOP_WITH_STATE)
    pf = f"params_file:={path}"
    plant = spawn(node_cmd("plant", "-p", pf, "-p", "wait_for_observers:=1",
                           "-p", "duration:=6.0", "-p", "on_model_limit:=stop"))
    servo = spawn(node_cmd("servo", "-p", pf))
    player = spawn(node_cmd("player", "-p", pf, "-p", f"hold_position:={math.pi / 2}"))
    rc = col.spin_until_exit(plant, timeout=60, drain=1.5)
    js = col.messages("joint_states")
    col.close()
    err = Path(plant.stderr_path).read_text()
    assert rc == 3, spawn.output(plant)
    assert "simulation stopped" in err and "error:" in err, err
    # the reason says where (time) and why (the tip bound)
    assert "tip" in err.lower() and "t =" in err, err
    # no garbage: what was published is finite and inside the bound, and time stopped early
    L = params.link.length
    tip = np.array([m.position[1] for m in js])
    assert js and np.all(np.isfinite([v for m in js for v in (*m.position, *m.velocity)]))
    assert np.max(np.abs(tip)) <= 0.05 * L + 1e-12
    assert stamp(js[-1]) < 6_000_000_000
    # the rest of the graph survives and says the plant is gone
    assert servo.poll() is None and player.poll() is None
    assert "input lost" in Path(servo.stderr_path).read_text()


BAD_FILES = {
    "missing field": (TESTBED.replace("  length: 0.4572            # m, free length L\n", ""),
                      "link.length"),
    "string for a number": (TESTBED.replace("kp: 1.2579", "kp: fast"), "servo.kp"),
    "NaN": (TESTBED.replace("inertia: 0.050", "inertia: .nan"), "actuator.inertia"),
    "negative mass": (TESTBED.replace("tip_mass: 0.050", "tip_mass: -0.05"), "link.tip_mass"),
}


@pytest.mark.ros
@pytest.mark.parametrize("node", ["plant", "servo", "player", "recorder"])
def test_every_node_refuses_a_bad_params_file_naming_file_and_field(node, ros_domain_id,
                                                                    tmp_path, capsys):
    main = importlib.import_module(f"flexlink_ros.nodes.{node}").main
    for kind, (text, field) in BAD_FILES.items():
        assert text != TESTBED, kind
        bad = tmp_path / f"{kind.replace(' ', '_')}.yaml"
        bad.write_text(text)
        if node == "recorder":
            code = main(["flexlink-recorder", "--output", str(tmp_path / f"bag_{bad.stem}"),
                         "--params-file", str(bad)])
        else:
            code = main(["--ros-args", "-p", f"params_file:={bad}"])
        err = capsys.readouterr().err
        assert code == 2, (node, kind, err)
        assert bad.name in err and field in err, (node, kind, err)
        assert len([ln for ln in err.splitlines() if "error" in ln]) == 1, err
        if node == "recorder":
            assert not (tmp_path / f"bag_{bad.stem}").exists()  # no bag for a bad file

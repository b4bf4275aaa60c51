"""Prior bags that start away from theta = 0 are scored shifted to 0; with an absolute-angle
effect (gravity, cogging: ``Effect.absolute_angle``) among the hypotheses that changes what
the effect predicts, so `flexlink experiment --prior-bags` and the optimizer node's
experiment_prior_bags warn, in one line naming the bag and the effect."""
from __future__ import annotations

import math

import pytest

from flexlink_ros.experiment import default_hypotheses, prior_commands
from flexlink_ros.experiment.sources import absolute_angle_effects
from flexlink_ros.params import testbed_params

P = testbed_params()


def _bag(path, theta0: float, duration: float = 2.0):
    from flexlink_ros.bags import write_bag_from_sim
    from flexlink_ros.simulation import min_jerk, simulate
    cmd = theta0 + min_jerk(math.pi / 4, 1.5, duration, P.servo.rate)
    return str(write_bag_from_sim(simulate(P, cmd, duration), path, P))


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    folder = tmp_path_factory.mktemp("prior")
    return _bag(folder / "at_0p2", 0.2), _bag(folder / "at_0", 0.0)


def test_absolute_angle_effects_of_the_hypotheses():
    assert absolute_angle_effects(default_hypotheses(P, ["gravity", "stiction"])) == ["gravity"]
    assert absolute_angle_effects(default_hypotheses(P, ["cogging", "gravity"])) == \
        ["gravity", "cogging"]
    assert absolute_angle_effects(default_hypotheses(P, ["stiction", "input_delay"])) == []
    # an absolute-angle effect already in the base model counts too
    tilted = P.replace({"effects.gravity.tilt": 0.05})
    assert absolute_angle_effects(default_hypotheses(tilted, ["stiction"])) == ["gravity"]


def test_a_shifted_prior_bag_is_warned_about_with_its_name_and_the_effect(bags):
    moved, at_zero = bags
    lines: list[str] = []
    (c,) = prior_commands([moved], P.servo.rate,
                          hypotheses=default_hypotheses(P, ["gravity", "stiction"]),
                          warn=lines.append)
    assert c[0] == 0.0   # still scored shifted: the warning says what that means
    assert len(lines) == 1 and "\n" not in lines[0]
    assert moved in lines[0] and "gravity" in lines[0] and "stiction" not in lines[0]
    assert "11.5 deg" in lines[0] and "--prior-bags" in lines[0]
    lines.clear()
    prior_commands([at_zero], P.servo.rate, hypotheses=default_hypotheses(P, ["gravity"]),
                   warn=lines.append)
    prior_commands([moved], P.servo.rate, hypotheses=default_hypotheses(P, ["stiction"]),
                   warn=lines.append)
    assert lines == []   # from 0, or no absolute-angle effect: nothing to say


def test_cli_warns_in_one_line_and_designs_anyway(bags, tmp_path, capsys):
    from flexlink_ros.cli.main import main
    moved, _ = bags
    out = tmp_path / "design.json"
    rc = main(["experiment", "--effects", "gravity", "--duration", "2", "--intervals", "4",
               "--max-iterations", "0", "--prior-bags", moved, "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 0 and out.exists()
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and moved in warnings[0] and "gravity" in warnings[0], err


def test_optimizer_node_values_warn_through_its_logger(bags):
    pytest.importorskip("rclpy", reason="the ROS wheels are not installed")
    from flexlink_ros.nodes.optimizer import PARAMETERS, experiment_from_values
    moved, _ = bags
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    values.update(experiment_hypotheses="gravity", experiment_prior_bags=moved,
                  experiment_duration=2.0, experiment_intervals=4,
                  experiment_max_iterations=0)
    lines: list[str] = []
    *_, prior = experiment_from_values(values, warn=lines.append)
    assert len(prior) == 1 and len(lines) == 1
    assert "experiment_prior_bags" in lines[0] and moved in lines[0] and "gravity" in lines[0]

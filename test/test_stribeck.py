"""Stribeck friction in the reference plant (effects.stribeck): tests that can fail."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.errors import ParameterError
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import Plant, step
from flexlink_ros.simulation.closed_loop import simulate_reference

P = testbed_params()
CD = P.actuator.coulomb
FS = 1.5 * CD


def _stribeck(static=FS, velocity=0.05, base=P):
    return base.replace({"effects.stribeck": {"static": static, "velocity": velocity}})


def test_reduces_to_the_coulomb_plant_when_static_equals_coulomb():
    cmd = step(math.pi / 2, 4.0)
    a = simulate_reference(P, cmd)
    b = simulate_reference(_stribeck(static=CD), cmd)
    assert np.max(np.abs(a.theta - b.theta)) <= 1e-12
    assert np.max(np.abs(a.tip - b.tip)) <= 1e-12
    assert a.events == b.events


def _coast(params, w0=0.5):
    """Angle a free hub coasts from theta_dot = w0 with no torque, until it sticks."""
    plant = Plant(params, theta_dot=w0)
    for _ in range(500):
        plant.advance(0.0, 0.02)
        if plant.mode == 0:
            return plant.theta
    raise AssertionError("the hub did not stop")


def test_sliding_friction_falls_with_speed():
    rigid = {"link.structural_damping": 0.0}
    coulomb_cd = _coast(P.replace(rigid))
    coulomb_fs = _coast(P.replace({**rigid, "actuator.coulomb": FS}))
    slow = _coast(_stribeck(velocity=0.02, base=P.replace(rigid)))
    fast = _coast(_stribeck(velocity=0.2, base=P.replace(rigid)))
    # friction between cd (fast) and fs (at rest): the coast lies between the two Coulomb coasts,
    # and a larger Stribeck velocity keeps the higher level up to higher speeds
    assert coulomb_fs < fast < slow < coulomb_cd
    assert coulomb_cd - slow > 1e-4 and slow - fast > 1e-4


def test_breakaway_at_the_static_level():
    plant = Plant(_stribeck())
    plant.advance(0.98 * FS, 0.5)
    assert plant.theta == 0.0 and plant.events == 0
    plant.advance(1.02 * FS, 0.1)
    assert plant.theta > 0.0 and plant.slip_events >= 1


def test_differs_from_plain_stiction_with_the_same_breakaway():
    cmd = step(math.pi / 2, 6.0)
    sti = simulate_reference(P.replace({"effects.stiction": {"breakaway": FS}}), cmd)
    stb = simulate_reference(_stribeck(velocity=0.1), cmd)
    # the same breakaway, but a friction that fades with speed: another final error
    assert abs(stb.theta[-1] - sti.theta[-1]) > 1e-4
    assert abs(stb.theta[-1] - math.pi / 2) <= FS / P.servo.kp


def test_energy_is_not_created():
    p = _stribeck(base=P.replace({"link.structural_damping": 0.0, "actuator.viscous": 0.0}))
    plant = Plant(p, theta_dot=1.0, q=0.02)
    m = plant.model
    e_prev = m.energy(plant.theta_dot, plant.q, plant.q_dot)
    e0 = e_prev
    for _ in range(300):
        plant.advance(0.0, 0.01)
        e = m.energy(plant.theta_dot, plant.q, plant.q_dot)
        assert e <= e_prev + 1e-9 * e0
        e_prev = e
    assert e_prev < 0.9 * e0  # friction took energy out


@pytest.mark.parametrize("body, field", [
    ({"static": 0.5 * CD, "velocity": 0.05}, "effects.stribeck.static"),
    ({"static": FS, "velocity": 0.0}, "effects.stribeck.velocity"),
    ({"static": FS, "velocity": -1.0}, "effects.stribeck.velocity"),
    ({"static": FS}, "effects.stribeck.velocity"),
    ({"velocity": 0.05}, "effects.stribeck.static"),
    ({"static": "high", "velocity": 0.05}, "effects.stribeck.static"),
])
def test_bad_fields_name_the_field(body, field):
    with pytest.raises(ParameterError) as e:
        P.replace({"effects.stribeck": body})
    assert field in str(e.value) and "\n" not in str(e.value)


def test_not_with_stiction_or_the_extended_plant():
    with pytest.raises(ParameterError, match="effects.stribeck"):
        _stribeck(base=P.replace({"effects.stiction": {"breakaway": FS}}))
    with pytest.raises(ParameterError, match="effects.stribeck"):
        Plant(_stribeck(base=P.replace({"effects.backlash": {"width": 0.01}})))


# -- the finder's candidate ----------------------------------------------------------------------

def _recordings(truth, seed):
    from flexlink_ros.recording import Recording
    from flexlink_ros.simulation import min_jerk, simulate
    noise = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}
    cmds = [("step90", step(math.pi / 2, 5.0)), ("minjerk90", min_jerk(math.pi / 2, 2.0, 5.0))]
    return [Recording.from_sim(simulate(truth.replace({**noise, "sensor.seed": 100 * seed + i}),
                                        cmd), name=name) for i, (name, cmd) in enumerate(cmds)]


@pytest.mark.parametrize("truth_effect", ["stribeck", "stiction"])
def test_the_finder_tells_stribeck_from_stiction(truth_effect):
    from flexlink_ros.diagnosis import diagnose
    truth = (_stribeck(velocity=0.1) if truth_effect == "stribeck"
             else P.replace({"effects.stiction": {"breakaway": FS}}))
    rep = diagnose(P, _recordings(truth, seed=31), candidates=["stiction", "stribeck"],
                   n_bootstrap=0)
    assert rep.verdict == "missing_physics"
    assert [f["effect"] for f in rep.findings] == [truth_effect]
    par = rep.findings[0]["parameters"]
    if truth_effect == "stribeck":
        assert par["effects.stribeck.static"] == pytest.approx(FS, rel=0.1)
        assert par["effects.stribeck.velocity"] == pytest.approx(0.1, rel=0.3)
        assert rep.improved_params.effects["stribeck"]["static"] == pytest.approx(FS, rel=0.1)
    else:
        assert par["effects.stiction.breakaway"] == pytest.approx(FS, rel=0.1)


def test_experiment_hypotheses_on_a_stribeck_model_all_run():
    from flexlink_ros.experiment.hypotheses import default_hypotheses
    hyps = default_hypotheses(_stribeck())
    assert len(hyps) >= 3
    for h in hyps:
        Plant(h.params)  # every variant is a plant the reference can run


def test_identification_keeps_the_static_level_above_coulomb():
    from flexlink_ros.identification.grey_box import _physical_updates
    p = _stribeck()
    upd = _physical_updates(p, {"actuator.coulomb": 2 * FS})
    assert upd["effects.stribeck.static"] == 2 * FS
    p.replace(upd)  # valid
    assert _physical_updates(p, {"actuator.coulomb": 0.5 * CD}) == {"actuator.coulomb": 0.5 * CD}

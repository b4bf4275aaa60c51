"""The velocity measurement decided from the data: tachometer or differenced encoder."""
from __future__ import annotations

import math

import numpy as np

from flexlink_ros.diagnosis import diagnose
from flexlink_ros.diagnosis.data import rate_is_difference
from flexlink_ros.params import testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import min_jerk, simulate, step

P = testbed_params()
NOISE = {"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 2e-3, "sensor.noise_tip": 3e-4}


def _recs(params):
    return [Recording.from_sim(simulate(params.replace({"sensor.seed": 10 + i}), c), name=f"r{i}")
            for i, c in enumerate((step(math.pi / 2, 5.0), min_jerk(math.pi / 2, 2.0, 5.0)))]


def test_differenced_rate_is_the_backward_difference_of_the_measured_angle():
    res = simulate(P.replace({**NOISE, "sensor.velocity": "difference"}), step(math.pi / 2, 2.0))
    d = np.diff(res.theta_meas) / P.servo.period
    assert res.theta_dot_meas[0] == 0.0
    assert np.allclose(res.theta_dot_meas[1:], d, rtol=0, atol=1e-12)
    assert rate_is_difference(_recs(P.replace({**NOISE, "sensor.velocity": "difference"})))
    assert not rate_is_difference(_recs(P.replace(NOISE)))


def test_diagnose_names_the_differenced_encoder_not_an_input_delay():
    truth = P.replace({**NOISE, "sensor.noise_theta_dot": 0.0, "sensor.velocity": "difference"})
    rep = diagnose(P, _recs(truth))
    assert rep.verdict == "missing_physics"
    assert [f["effect"] for f in rep.findings] == ["differenced_velocity"]
    assert rep.improved_params.sensor.velocity == "difference"
    assert rep.loop_noise["theta_dot"] == 0.0

"""The logic of the plant, servo and player nodes, without ROS (flexlink_ros.loop.cores)."""
from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from flexlink_ros.errors import ParameterError
from flexlink_ros.loop.cores import (BadMessage, PeriodStats, PlantCore, PlayerCore, ServoCore,
                                      joint_values, load_trajectory_file, period_ns,
                                      reference_run, stamp_ns, trajectory_from_samples)
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import min_jerk, simulate, step

RATE = 50.0
TICK = 20_000_000


@pytest.fixture(scope="module")
def params():
    return testbed_params()


def test_cores_and_bringup_import_no_ros():
    code = ("import sys, flexlink_ros.loop.cores, flexlink_ros.nodes.bringup, "
            "flexlink_ros.cli.bringup; print('rclpy' in sys.modules)")
    import subprocess
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


# -- the loop offline ----------------------------------------------------------------------

@pytest.mark.parametrize("noisy", [False, True])
def test_reference_run_is_simulate_bit_for_bit(params, noisy):
    if noisy:
        params = params.replace({"sensor.noise_theta": 2e-4, "sensor.noise_theta_dot": 1e-3,
                                 "sensor.noise_tip": 1e-4, "sensor.encoder_counts": 4096,
                                 "sensor.seed": 7})
    cmd = min_jerk(math.pi / 2, 2.0, 6.0)
    res = simulate(params, cmd, 6.0)
    ref = reference_run(params, cmd, 6.0)
    assert np.array_equal(ref.sample_ns, np.arange(301) * TICK)
    assert np.array_equal(ref.position[:, 0], res.theta_meas)
    assert np.array_equal(ref.velocity[:, 0], res.theta_dot_meas)
    assert np.array_equal(ref.position[:, 1], res.tip_meas)
    assert np.array_equal(ref.tau, res.tau)
    assert np.array_equal(ref.theta_c, res.theta_c)
    # joint_states effort is the torque applied over the period that ends at the stamp
    assert ref.effort[0] == 0.0
    assert np.array_equal(ref.effort[1:], res.tau[:-1])


def test_reference_run_with_faster_sensor_substeps(params):
    cmd = step(math.pi / 2, 2.0)
    ref = reference_run(params, cmd, 2.0, sensor_rate=200.0)
    assert np.array_equal(ref.sample_ns, np.arange(401) * 5_000_000)
    assert np.array_equal(ref.tick_ns, np.arange(101) * TICK)
    # the plant sub-steps as N calls plant.advance(tau_k, period / N) per servo period
    from flexlink_ros.simulation import Plant
    plant = Plant(params)
    for k in range(100):
        for _ in range(4):
            plant.advance(ref.tau[k], params.servo.period / 4)
    assert plant.theta == ref.position[-1, 0] and plant.theta_dot == ref.velocity[-1, 0]
    # and the result is close to (not equal to) the servo-rate integration
    res = simulate(params, cmd, 2.0)
    assert np.max(np.abs(ref.position[::4, 0] - res.theta)) < 2e-3


def test_sensor_rate_must_be_a_multiple_of_the_servo_rate(params):
    with pytest.raises(ParameterError, match="whole multiple"):
        PlantCore(params, 75.0)
    assert PlantCore(params, 1000.0).substeps == 20


# -- plant: watchdog ------------------------------------------------------------------------

def test_watchdog_zeroes_torque_after_timeout_of_plant_time(params):
    core = PlantCore(params, watchdog_timeout=0.1)
    core.set_command(0.5)
    applied = []
    tripped = []
    for _ in range(10):
        tripped.append(core.step())
        applied.append(core.plant.tau_applied)
    # held over [0, 0.1): 5 servo periods, zero from 0.1 s on, one trip reported
    assert applied[:5] == [0.5] * 5 and applied[5:] == [0.0] * 5
    assert tripped.count(True) == 1 and tripped[5]
    core.set_command(0.3)
    core.step()
    assert core.plant.tau_applied == 0.3 and not core.watchdog_tripped


def test_no_command_yet_means_zero_torque_without_a_trip(params):
    core = PlantCore(params)
    for _ in range(20):
        assert core.step() is False
    assert core.plant.tau_applied == 0.0 and core.watchdog_trips == 0


def test_watchdog_in_real_time_uses_elapsed_intervals(params):
    core = PlantCore(params, watchdog_timeout=0.1)
    core.set_command(0.2)
    core.step_wall(60_000_000)
    assert core.plant.tau_applied == 0.2
    assert core.step_wall(50_000_000) is True   # would end 0.11 s after the command
    assert core.plant.tau_applied == 0.0


def test_watchdog_timeout_validated(params):
    with pytest.raises(ParameterError, match="watchdog_timeout"):
        PlantCore(params, watchdog_timeout=0.0)


# -- servo ---------------------------------------------------------------------------------

def test_servo_pairs_measurement_and_command_of_the_same_tick():
    servo = ServoCore(2.0, 0.5, TICK)
    assert servo.add_measurement(0, 0.1, 0.2) is None           # waits for the command
    assert servo.add_command(TICK, 1.0) is None                 # next tick, ahead of time
    assert servo.add_command(0, 1.0) == pytest.approx(2.0 * 0.9 - 0.5 * 0.2)
    assert servo.add_command(0, 5.0) is None                    # a tick is answered once
    assert servo.add_measurement(TICK // 2, 0.0, 0.0) is None   # sensor sub-step: ignored
    assert servo.add_measurement(TICK, 0.3, 0.0) == pytest.approx(2.0 * 0.7)
    assert servo.add_measurement(0, 0.3, 0.0) is None           # stale


def test_servo_ignores_late_samples_and_restarts_only_when_told():
    servo = ServoCore(1.0, 0.0, TICK)
    servo.add_measurement(100 * TICK, 0.0, 0.0)
    servo.add_command(100 * TICK, 1.0)
    servo.add_measurement(0, 0.5, 0.0)          # a late duplicate: never answered again
    assert servo.add_command(0, 1.0) is None and servo.resets == 0
    servo.reset()                               # the node saw a new plant start over
    servo.add_measurement(0, 0.5, 0.0)
    assert servo.add_command(0, 1.0) == pytest.approx(0.5)
    assert servo.resets == 1


def test_servo_pending_tables_are_bounded():
    servo = ServoCore(1.0, 0.0, TICK)
    for k in range(500):
        servo.add_command(k * TICK, 0.0)
    assert len(servo._cmd) <= ServoCore.window


def test_servo_latest_torque_real_time():
    servo = ServoCore(1.0, 0.1, TICK)
    assert servo.latest_torque() is None
    servo.latest_meas = (0, 0.2, 1.0)
    servo.latest_cmd = (0, 1.0)
    assert servo.latest_torque() == pytest.approx(0.8 - 0.1)


# -- message checks -------------------------------------------------------------------------

@pytest.mark.parametrize("names,fields,match", [
    (["tip"], {"position": [0.0], "velocity": [0.0]}, "do not include 'hub'"),
    (["hub", "hub"], {"position": [0.0, 0.0], "velocity": [0.0, 0.0]}, "duplicate"),
    (["hub", "tip"], {"position": [0.0], "velocity": [0.0, 0.0]}, "position has 1 values"),
    (["hub"], {"position": [math.nan], "velocity": [0.0]}, "is nan"),
    (["hub"], {"position": [0.0], "velocity": [math.inf]}, "is inf"),
])
def test_bad_joint_states_are_rejected(names, fields, match):
    with pytest.raises(BadMessage, match=match):
        joint_values(names, fields, "hub", ("position", "velocity"))


def test_joint_values_by_name_and_optional_fields():
    v = joint_values(["tip", "hub"], {"position": [0.1, 0.2], "velocity": []}, "hub",
                     ("position",), ("velocity",))
    assert v == {"position": 0.2, "velocity": 0.0}
    with pytest.raises(BadMessage, match="velocity has 1"):
        joint_values(["tip", "hub"], {"position": [0.1, 0.2], "velocity": [1.0]}, "hub",
                     ("position",), ("velocity",))


def test_stamps():
    assert stamp_ns(2, 5) == 2_000_000_005
    with pytest.raises(BadMessage):
        stamp_ns(-1, 0)
    assert period_ns(50.0) == TICK
    with pytest.raises(ParameterError):
        period_ns(0.0)


# -- trajectories ---------------------------------------------------------------------------

def test_trajectory_on_grid_is_taken_bit_for_bit():
    theta = min_jerk(1.0, 2.0, 3.0)
    t = [k / RATE for k in range(theta.size)]
    traj = trajectory_from_samples(t, theta, RATE)
    assert np.array_equal(traj.theta_c, theta)
    assert traj.theta_c_dot.shape == theta.shape
    assert traj.duration == pytest.approx(3.0)


def test_trajectory_off_grid_is_interpolated():
    traj = trajectory_from_samples([0.0, 0.05, 0.1], [0.0, 0.5, 1.0], RATE, [10.0, 10.0, 10.0])
    assert np.allclose(traj.theta_c, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    assert np.allclose(traj.theta_c_dot, 10.0)


@pytest.mark.parametrize("t,theta,match", [
    ([], [], "no samples"),
    ([0.0, 0.02], [0.0], "t has 2 samples"),
    ([0.0, 0.0], [0.0, 1.0], "times must increase"),
    ([0.0, 0.02], [0.0, math.nan], "not finite"),
])
def test_bad_trajectories(t, theta, match):
    with pytest.raises(ParameterError, match=match):
        trajectory_from_samples(t, theta, RATE)


def test_trajectory_files(tmp_path):
    theta = min_jerk(1.0, 1.0, 1.0)
    t = [k / RATE for k in range(theta.size)]
    top = tmp_path / "top.json"
    top.write_text(json.dumps({"t": t, "theta_c": theta.tolist(), "cost": 1.0}))
    nested = tmp_path / "nested.json"
    nested.write_text(json.dumps({"series": {"t": t, "theta_c": theta.tolist()}}))
    csv = tmp_path / "traj.csv"
    csv.write_text("t,theta_c\n" + "".join(f"{a!r},{float(b)!r}\n" for a, b in zip(t, theta)))
    for path in (top, nested, csv):
        assert np.array_equal(load_trajectory_file(path, RATE).theta_c, theta), path


def test_bad_trajectory_files_name_the_file(tmp_path):
    with pytest.raises(ParameterError, match="not found"):
        load_trajectory_file(tmp_path / "missing.json", RATE)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ParameterError, match=r"bad\.json.*not valid JSON"):
        load_trajectory_file(bad, RATE)
    nolist = tmp_path / "nolist.json"
    nolist.write_text('{"x": 1}')
    with pytest.raises(ParameterError, match='"theta_c"'):
        load_trajectory_file(nolist, RATE)
    badcsv = tmp_path / "bad.csv"
    badcsv.write_text("t,theta_c\n0,0\n0.02,abc\n")
    with pytest.raises(ParameterError, match="line 3"):
        load_trajectory_file(badcsv, RATE)


# -- player ---------------------------------------------------------------------------------

def _ramp(a, b, n=5):
    theta = np.linspace(a, b, n)
    return trajectory_from_samples(np.arange(n) / RATE, theta, RATE)


def test_player_holds_first_value_plays_then_holds_last():
    player = PlayerCore(hold_value=0.0)
    player.load(_ramp(0.0, 0.4))
    assert [player.next()[0] for _ in range(2)] == [0.0, 0.0]
    assert player.start()[0]
    out = [player.next()[0] for _ in range(7)]
    assert out == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.4, 0.4])
    assert player.state == "done"


def test_player_stop_holds_and_start_resumes_without_jump():
    player = PlayerCore()
    player.load(_ramp(0.0, 0.8, 9))
    player.start()
    out = [player.next()[0] for _ in range(3)]          # 0.0 0.1 0.2
    assert player.stop()[0]
    out += [player.next()[0] for _ in range(3)]         # held at 0.2
    assert player.start()[1].startswith("resumed")
    out += [player.next()[0] for _ in range(3)]         # 0.3 0.4 0.5
    assert out == pytest.approx([0.0, 0.1, 0.2, 0.2, 0.2, 0.2, 0.3, 0.4, 0.5])
    assert np.max(np.abs(np.diff(out))) <= 0.1 + 1e-12


def test_player_refuses_a_trajectory_that_would_jump():
    player = PlayerCore()
    player.load(_ramp(0.0, 0.4))
    player.start()
    for _ in range(10):
        player.next()
    ok, why = player.start()                # replay from 0 would jump from 0.4 to 0.0
    assert not ok and "jump" in why
    message = player.load(_ramp(1.0, 1.4))  # starts far from the held 0.4
    assert "jump" in message
    assert player.next()[0] == pytest.approx(0.4)
    ok, why = player.start()
    assert not ok and "jump" in why
    player.load(_ramp(0.4, 0.0))            # starts at the held value: fine
    assert player.start()[0]
    assert player.next()[0] == pytest.approx(0.4)


def test_player_without_trajectory_holds_hold_value():
    player = PlayerCore(hold_value=0.25)
    assert player.start() == (False, "no trajectory loaded")
    assert player.next() == (0.25, 0.0)


# -- timing statistics ------------------------------------------------------------------------

def test_period_stats():
    stats = PeriodStats(0.02)
    for k in range(101):
        stats.add(k * 0.02 + (0.001 if k == 50 else 0.0))
    s = stats.summary()
    assert s["count"] == 100
    assert s["jitter_p50_us"] == pytest.approx(0.0, abs=1e-6)
    assert s["jitter_max_us"] == pytest.approx(1000.0, rel=1e-6)

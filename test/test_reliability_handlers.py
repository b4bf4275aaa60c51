"""Property-based tests of the pure message handlers the nodes call on every received message.

Random JointState-like inputs (NaN, inf, huge, subnormal values; short, long, empty arrays;
missing, duplicate, odd joint names; bad stamps), random JointTrajectory-like samples and
random servo/player event sequences must either be accepted as finite valid values or
rejected with a reason (BadMessage / ParameterError), never raise anything else. The number
of cases tried is printed at the end (``pytest -s``) and asserted.
"""
from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from flexlink_ros.errors import ParameterError  # noqa: E402
from flexlink_ros.loop.cores import (BadMessage, PlayerCore, ServoCore, joint_values,  # noqa: E402
                                      stamp_ns, trajectory_from_samples)

CASES: Counter = Counter()
SETTINGS = settings(max_examples=400, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

# plain values most of the time, so that accepted and rejected cases are both common
floats = st.one_of(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0),
                   st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0.0]))
names = st.one_of(st.just(["hub", "tip"]), st.just(["hub"]), st.just(["tip", "hub"]),
                  st.lists(st.one_of(st.sampled_from(["hub", "tip", "Hub", "hub ", "",
                                                      "mode_1"]),
                                     st.text(max_size=8)), max_size=5))
arrays = st.one_of(st.lists(floats, min_size=2, max_size=2), st.lists(floats, max_size=6))
times = st.one_of(st.lists(st.integers(0, 500), max_size=8, unique=True).map(
    lambda k: [x * 0.02 for x in sorted(k)]), st.lists(floats, max_size=8))


@SETTINGS
@given(names=names, position=arrays, velocity=arrays, effort=arrays,
       required=st.sampled_from([("position", "velocity"), ("position",), ("effort",), ()]),
       optional=st.sampled_from([(), ("effort",), ("velocity",)]))
def test_joint_values_accepts_finite_or_rejects_with_a_reason(names, position, velocity, effort,
                                                              required, optional):
    CASES["joint_values"] += 1
    optional = tuple(o for o in optional if o not in required)
    fields = {"position": position, "velocity": velocity, "effort": effort}
    try:
        out = joint_values(names, fields, "hub", required, optional)
    except BadMessage as exc:
        assert str(exc)  # a reason, shown in the drop warning
        CASES["joint_values rejected"] += 1
        return
    # accepted: 'hub' once, each required field one finite value per name
    assert names.count("hub") == 1 and len(set(names)) == len(names)
    i = names.index("hub")
    assert set(out) == set(required) | set(optional)
    for name, value in out.items():
        assert isinstance(value, float) and math.isfinite(value)
        arr = fields[name]
        if name in required or arr:
            assert len(arr) == len(names) and value == arr[i]
        else:
            assert value == 0.0


@SETTINGS
@given(sec=st.integers(-2 ** 31, 2 ** 31 - 1), nanosec=st.integers(0, 2 ** 32 - 1))
def test_stamps_are_valid_or_rejected(sec, nanosec):
    CASES["stamp_ns"] += 1
    try:
        ns = stamp_ns(sec, nanosec)
    except BadMessage as exc:
        assert "invalid stamp" in str(exc)
        assert sec < 0 or nanosec >= 1_000_000_000
        return
    assert ns >= 0 and ns == sec * 1_000_000_000 + nanosec


@SETTINGS
@given(t=times, theta=st.lists(floats, max_size=8),
       with_rate=st.booleans(), rate=st.sampled_from([50.0, 1000.0, 1.0]))
def test_trajectory_samples_are_valid_or_rejected(t, theta, with_rate, rate):
    """What the player does with a received JointTrajectory's (t, theta_c) columns."""
    CASES["trajectory_from_samples"] += 1
    theta = (theta * 8)[:len(t)] if theta else theta   # same length most of the time
    rates = theta if with_rate else None
    try:
        traj = trajectory_from_samples(t, theta, rate, rates, source="/flexlink/trajectory")
    except ParameterError as exc:
        assert "/flexlink/trajectory" in str(exc)
        CASES["trajectory rejected"] += 1
        return
    assert len(traj) >= 1
    assert np.all(np.isfinite(traj.theta_c)) and np.all(np.isfinite(traj.theta_c_dot))


@SETTINGS
@given(events=st.lists(st.tuples(st.sampled_from(["meas", "cmd"]), st.integers(-3, 40),
                                 floats, floats), max_size=60))
def test_servo_core_answers_each_tick_at_most_once_with_finite_torque(events):
    """Measurements and commands in any order, duplicated, late: each tick is answered once
    (until a stamp far back resets the core: a restarted plant)."""
    CASES["servo event sequences"] += 1
    core = ServoCore(1.2579, 0.08551, 20_000_000)
    answered = Counter()
    for kind, k, a, b in events:
        if not (math.isfinite(a) and math.isfinite(b)):
            continue  # joint_values drops these before the core
        stamp = max(k, 0) * 20_000_000
        resets = core.resets
        tau = (core.add_measurement(stamp, a, b) if kind == "meas"
               else core.add_command(stamp, a))
        if core.resets != resets:   # the clock went back: a new plant, ticks count afresh
            answered.clear()
        if tau is not None:
            answered[stamp] += 1
            assert math.isfinite(tau) or max(abs(a), abs(b)) > 1e300
    assert all(n == 1 for n in answered.values()), answered


@SETTINGS
@given(ops=st.lists(st.sampled_from(["next", "start", "stop", "load", "rejoin"]), max_size=40),
       target=st.floats(-3.0, 3.0), hub=st.floats(-3.0, 3.0))
def test_player_core_never_jumps_more_than_one_step(ops, target, hub):
    CASES["player op sequences"] += 1
    ramp = np.linspace(0.0, target, 11)
    traj = trajectory_from_samples(np.arange(11) * 0.02, ramp, 50.0)
    step = max(traj.max_step, 1e-9)
    core = PlayerCore(0.0)
    prev = None
    for op in ops:
        if op == "load":
            core.load(traj)
        elif op == "start":
            ok, why = core.start()
            assert ok or why
        elif op == "stop":
            core.stop()
        elif op == "rejoin":
            core.rejoin(hub)   # a restart: the new hold value is the hub angle by design
            prev = None
        else:
            value, rate = core.next()
            assert math.isfinite(value) and math.isfinite(rate)
            if prev is not None:
                assert abs(value - prev) <= step + 1e-12, (op, ops)
            prev = value


def test_zz_print_cases_tried():
    total = sum(v for k, v in CASES.items() if "rejected" not in k)
    print(f"\nproperty-based handler cases tried: {total} ({dict(CASES)})")
    assert total >= 5 * 100

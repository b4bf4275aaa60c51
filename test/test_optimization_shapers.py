"""Input shapers, baselines and insensitivity: textbook figures and behaviour on the plant."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.errors import OptimizationError
from flexlink_ros.optimization import Mode, closed_loop_modes
from flexlink_ros.optimization.baselines import baseline, shaper_modes
from flexlink_ros.optimization.insensitivity import insensitivity_curve
from flexlink_ros.optimization.shapers import (convolve, design_shaper, ei, insensitivity_band,
                                               residual_vibration, zv, zvd)
from flexlink_ros.params import testbed_params
from flexlink_ros.simulation import playback_metrics, simulate

RATE = 50.0
TARGET = math.pi / 2


@pytest.fixture(scope="module")
def params():
    return testbed_params()


def oscillator_residual(command: np.ndarray, wn, rate: float = RATE) -> np.ndarray:
    """Residual amplitude of x'' + wn^2 x = wn^2 r, r the held samples, after the command ends.

    Step-by-step exact ZOH propagation over the servo ticks (vectorised over the frequencies
    wn), independent of the shaper's own formula. Undamped, so the amplitude
    sqrt((x - r_end)^2 + (x'/wn)^2) is constant once r stops changing.
    """
    w = np.atleast_1d(np.asarray(wn, dtype=float))
    c, s = np.cos(w / rate), np.sin(w / rate)
    x = np.zeros_like(w)
    v = np.zeros_like(w)
    for r in command:  # x_k+1 = r + (x_k - r) cos + v_k sin / w; v_k+1 = -(x_k - r) w sin + v_k cos
        dx = x - r
        x, v = r + dx * c + v * s / w, -dx * w * s + v * c
    return np.hypot(x - command[-1], v / w) / abs(command[-1])


def band_by_simulation(shaper, wn, tol=0.05, span=0.35, step=0.0005):
    cmd = shaper.apply(np.array([1.0]), RATE)
    e = np.arange(-span, span + step / 2, step)
    V = oscillator_residual(cmd, wn * (1 + e))
    ok = V <= tol * (1 + 1e-6)
    i0 = int(np.argmin(np.abs(e)))
    assert ok[i0]
    lo = hi = i0
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < e.size - 1 and ok[hi + 1]:
        hi += 1
    return e[lo], e[hi]


# an undamped mode whose half period (0.26 s) lies on the 50 Hz grid
GRID_MODE = Mode("grid", math.pi / 0.26, 0.0)


@pytest.mark.parametrize("kind,half_width", [("zv", 0.032), ("zvd", 0.144), ("ei", 0.200)])
def test_textbook_insensitivity_at_5_percent_undamped(kind, half_width):
    """ZV about +-3 %, ZVD about +-14 %, EI about +-20 % of frequency at 5 % residual."""
    shaper = design_shaper(kind, [GRID_MODE], RATE)
    lo, hi = insensitivity_band(shaper, GRID_MODE, 0.05)
    assert lo == pytest.approx(-half_width, abs=0.002)
    assert hi == pytest.approx(half_width, abs=0.002)
    slo, shi = band_by_simulation(shaper, GRID_MODE.wn)
    assert slo == pytest.approx(-half_width, abs=0.003)
    assert shi == pytest.approx(half_width, abs=0.003)


def test_unshaped_step_leaves_full_vibration():
    assert oscillator_residual(np.array([1.0]), GRID_MODE.wn)[0] == pytest.approx(1.0, abs=1e-9)
    assert residual_vibration([1.0], [0.0], 7.0, 0.1) == pytest.approx(1.0)


@pytest.mark.parametrize("zeta", [0.0, 0.03, 0.12, 0.3])
def test_damped_zv_and_zvd_cancel_their_mode_exactly_off_grid(zeta):
    m = Mode("m", 9.0, zeta)
    for shaper in (zv(m), zvd(m)):
        assert shaper.residual_vibration(m.wn, zeta) < 1e-12
        assert shaper.amplitudes.sum() == pytest.approx(1.0)
        assert np.all(shaper.amplitudes > 0)
    # ZVD also has zero slope at the design frequency
    s = zvd(m)
    d = s.residual_vibration(m.wn * 1.001, zeta) + s.residual_vibration(m.wn * 0.999, zeta)
    assert d < 1e-5


@pytest.mark.parametrize("zeta", [0.0, 0.03, 0.12])
def test_ei_has_a_hump_at_its_tolerance_and_the_widest_band(zeta):
    m = Mode("m", 9.0, zeta)
    s = ei(m, tolerance=0.05)
    e = np.linspace(-0.08, 0.08, 1601)
    V = np.array([s.residual_vibration(m.wn * (1 + x), zeta) for x in e])
    assert V.max() == pytest.approx(0.05, rel=1e-6)   # the hump peaks at the tolerance
    assert abs(e[np.argmax(V)]) < 0.03                 # ... at (undamped: exactly) wn
    if zeta == 0.0:
        assert s.residual_vibration(m.wn) == pytest.approx(0.05, rel=1e-9)
        np.testing.assert_allclose(s.amplitudes, [0.2625, 0.475, 0.2625])
    wide = np.linspace(-0.2, 0.2, 401)
    assert min(s.residual_vibration(m.wn * (1 + x), zeta) for x in wide) < 0.015  # near-zeros
    lo, hi = insensitivity_band(s, m)
    zlo, zhi = insensitivity_band(zvd(m), m)
    assert lo < zlo < 0 < zhi < hi


def test_grid_shapers_round_the_half_period_once():
    m = Mode("flex", 12.6, 0.033)  # half period 0.2495 s -> 12 ticks
    s = zvd(m, RATE)
    ticks = s.tick_offsets(RATE)
    assert list(ticks) == [0, 12, 24]  # multiples of ONE rounded half period
    assert s.duration == pytest.approx(0.48)
    with pytest.raises(OptimizationError, match="grid"):
        zvd(m).tick_offsets(RATE)


def test_two_mode_shaper_cancels_both_modes():
    a, b = Mode("servo", 4.2, 0.12), Mode("flex", 12.6, 0.03)
    s = convolve(zvd(a), zvd(b))
    assert s.amplitudes.sum() == pytest.approx(1.0)
    assert s.residual_vibration(a.wn, a.zeta) < 1e-12
    assert s.residual_vibration(b.wn, b.zeta) < 1e-12
    assert s.duration == pytest.approx(zvd(a).duration + zvd(b).duration)


def test_apply_makes_a_staircase_that_ends_at_the_target():
    s = zv(GRID_MODE, RATE)
    cmd = s.apply(np.array([2.0]), RATE)
    assert cmd.size == 14  # ticks 0..13
    np.testing.assert_allclose(cmd[:13], 1.0)
    assert cmd[-1] == pytest.approx(2.0)


def test_bad_modes_and_shapers_are_rejected(params):
    with pytest.raises(OptimizationError, match="damping"):
        zv(Mode("m", 5.0, 1.2))
    with pytest.raises(OptimizationError, match="frequency"):
        zvd(Mode("m", -1.0, 0.0))
    with pytest.raises(OptimizationError, match="shaper"):
        design_shaper("zvdd", [GRID_MODE])
    with pytest.raises(OptimizationError, match="modes"):
        shaper_modes(params, "bending")
    with pytest.raises(OptimizationError, match="baseline"):
        baseline(params, "bang_bang")
    with pytest.raises(OptimizationError, match="target"):
        baseline(params, "zv", target=10.0)


# -- baselines on the plant ------------------------------------------------------------------

def test_baselines_play_on_the_plant_in_the_design_result_form(params):
    step = baseline(params, "step")
    assert step.tf == 0.0 and step.theta_c.tolist() == [TARGET]
    mj = baseline(params, "min_jerk", tf=2.0)
    assert mj.tf == 2.0 and mj.t.size == 101 and mj.theta_c[-1] == pytest.approx(TARGET)
    modes = closed_loop_modes(params)
    z = baseline(params, "zvd")
    assert [m["name"] for m in z.info["shaper"]["modes"]] == ["servo", "flexible"]
    assert z.tf == pytest.approx(z.info["shaper"]["duration_s"])
    assert z.theta_c[-1] == pytest.approx(TARGET)
    assert abs(z.constraint_residuals["theta_c_tf_rad"]) < 1e-12
    # the playback figures are the plant's, over [tf, tf + 4 s]
    res = simulate(params, z.theta_c, z.tf + 4.0)
    assert playback_metrics(res, TARGET, z.tf) == z.playback
    # shaping removes most of the step's vibration
    assert z.playback.residual_tip_max_m < 0.02 * step.playback.residual_tip_max_m
    assert z.playback.overshoot_rad < 0.05 * step.playback.overshoot_rad
    assert len(modes) == 2


def test_shaper_on_a_given_mode_and_on_min_jerk(params):
    r = baseline(params, "zv", modes=shaper_modes(params, frequency=12.0, damping=0.03),
                 base="min_jerk", tf=1.0)
    assert r.info["base"] == "min_jerk"
    assert r.tf == pytest.approx(1.0 + r.info["shaper"]["duration_s"])
    assert r.info["shaper"]["modes"][0]["wn_rad_s"] == 12.0


def test_insensitivity_curve_varies_the_flexible_frequency(params):
    z = baseline(params, "zvd")
    curve = insensitivity_curve(params, z.theta_c, z.target, z.tf, errors=[-0.2, 0.0, 0.2])
    w0 = curve.clamped_frequency[1]
    np.testing.assert_allclose(curve.clamped_frequency, w0 * np.array([0.8, 1.0, 1.2]))
    assert curve.loop_flexible_frequency[0] < curve.loop_flexible_frequency[2]
    assert curve.residual_tip_max_m[1] == pytest.approx(z.playback.residual_tip_max_m)
    lo, hi = curve.band(1.0)
    assert (lo, hi) == (-0.2, 0.2)


def test_insensitivity_points_the_plant_cannot_play_are_nan_not_a_crash(params):
    step = baseline(params, "step")
    curve = insensitivity_curve(params, step.theta_c, TARGET, 0.0, errors=[-0.3, 0.0])
    assert math.isnan(curve.residual_tip_max_m[0]) and curve.invalid
    assert curve.residual_tip_max_m[1] > 0.1
    with pytest.raises(OptimizationError, match="errors"):
        insensitivity_curve(params, step.theta_c, TARGET, 0.0, errors=[-1.5])


def test_two_hump_ei_has_two_humps_at_the_tolerance_and_three_zeros():
    from flexlink_ros.optimization.shapers import _vibration, ei2
    m = Mode("x", 10.0, 0.0)
    s = ei2(m, tolerance=0.05)
    assert s.amplitudes.sum() == pytest.approx(1.0) and s.times.size == 4
    assert s.duration == pytest.approx(1.5 * 2 * math.pi / 10.0)
    e = np.linspace(-0.5, 0.5, 2001)
    V = _vibration(s.amplitudes, s.times, 10.0 * (1 + e), 0.0)
    assert V[1000] < 1e-12                               # zero at the design frequency
    inner = (np.abs(e) < 0.3)
    assert np.max(V[inner]) == pytest.approx(0.05, abs=1e-5)   # the two humps
    lo, hi = insensitivity_band(s, m, 0.05)
    assert lo == pytest.approx(-0.362, abs=2e-3) and hi == pytest.approx(0.362, abs=2e-3)


def test_si_shaper_holds_the_specified_band_on_the_servo_grid():
    from flexlink_ros.optimization.shapers import si
    m = Mode("flexible", 12.59, 0.033)
    s = si(m, rate=50.0, tolerance=0.05, insensitivity=0.2)
    assert s.amplitudes.min() >= 0 and s.amplitudes.sum() == pytest.approx(1.0)
    s.tick_offsets(50.0)                                 # every impulse on the 20 ms grid
    lo, hi = insensitivity_band(s, m, 0.05)
    assert lo <= -0.2 + 1e-6 and hi >= 0.2 - 1e-6
    # the shortest such train on the grid: one tick less cannot hold the band
    shorter = si(Mode("x", 10.0, 0.0), tolerance=0.05, insensitivity=0.2)
    assert shorter.duration == pytest.approx(1.025 * 2 * math.pi / 10.0, rel=0.03)
    with pytest.raises(OptimizationError, match="SI insensitivity"):
        si(m, insensitivity=1.5)

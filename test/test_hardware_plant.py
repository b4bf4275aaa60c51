"""The hardware-grade plant (flexlink_ros.hardware): validation against physics it must obey.

Reference data here come from outside the code under test: textbook roots of the clamped-free
frequency equation, the closed-form eq. 3 coefficients of flexlink_ros.model, a beam finite-
element model (flexlink_ros.hardware.fem, no shared code with modes.py), today's plant
(flexlink_ros.simulation), and conservation laws.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink_ros.errors import ParameterError
from flexlink_ros.hardware import HardwarePlant, fem, make_plant, make_sensor, modal_beam, record
from flexlink_ros.hardware.modes import clamped_free_roots
from flexlink_ros.model.flexible import link_integrals
from flexlink_ros.params import HARDWARE_SCHEMA, testbed_params
from flexlink_ros.recording import Recording
from flexlink_ros.simulation import Plant, simulate
from flexlink_ros.simulation.commands import min_jerk

#: every extra effect off: what is left is eq. 3 (one assumed mode, rigid drive, Coulomb)
EQ3 = {"modes": 1, "mode_shape": "polynomial", "mesh_frequency": 0.0, "breakaway": 0.0,
       "current_lag": 0.0, "torque_limit": 0.0, "dac_bits": 0, "cogging_amplitude": 0.0,
       "ripple_amplitude": 0.0, "tilt": 0.0, "delay": 0.0}

#: no losses at all (for energy conservation)
LOSSLESS = {"link.structural_damping": 0.0, "hardware.higher_mode_damping": 0.0,
            "hardware.mesh_damping": 0.0, "actuator.viscous": 0.0, "actuator.coulomb": 0.0,
            "hardware.breakaway": 0.0}


@pytest.fixture(scope="module")
def base():
    return testbed_params()


def hw(base, **over):
    return base.replace({"model.type": "hardware", **{f"hardware.{k}": v for k, v in over.items()}})


# -- the modal model -------------------------------------------------------------------------

def test_clamped_free_roots_without_tip_mass_are_the_textbook_values():
    z = clamped_free_roots(0.0, 4)
    assert z == pytest.approx([1.875104069, 4.694091133, 7.854757438, 10.995540735], abs=1e-8)


def test_polynomial_mode_gives_the_closed_form_coefficients_of_eq3(base):
    b = modal_beam(base.link, 1, "polynomial")
    I = link_integrals(base.link)
    for got, want in ((b.m[0], I.Mtq), (b.M[0, 0], I.Mqq), (b.K[0, 0], I.Kqq), (b.Kc[0, 0], I.Kc),
                      (b.s[0], I.Sphi), (b.J_beam, I.J_beam), (b.S0, I.S0), (b.phi_L, I.phi_L)):
        assert got == pytest.approx(want, rel=1e-12)


def test_eigenfunctions_are_mass_orthogonal_and_tip_scaled(base):
    b = modal_beam(base.link, 4)
    d = np.sqrt(np.outer(np.diag(b.M), np.diag(b.M)))
    assert np.max(np.abs(b.M / d - np.eye(4))) < 1e-10
    dk = np.sqrt(np.outer(np.diag(b.K), np.diag(b.K)))
    assert np.max(np.abs(b.K / dk - np.eye(4))) < 1e-10
    # K_ii / M_ii is the root of the frequency equation: beta^4 EI / rho
    L = base.link.length
    w = b.roots ** 2 / L ** 2 * math.sqrt(base.link.EI / base.link.rho)
    assert b.clamped_frequencies == pytest.approx(w, rel=1e-10)


@pytest.mark.parametrize("tip_mass", [0.0, 0.05, 0.5])
def test_clamped_frequencies_agree_with_the_finite_element_beam(base, tip_mass):
    link = base.replace({"link.tip_mass": tip_mass}).link
    w_modal = modal_beam(link, 4).clamped_frequencies
    w_fe = fem.clamped_frequencies(link, n_elements=60)
    assert w_modal == pytest.approx(w_fe, rel=2e-6)


def test_hub_free_frequencies_converge_to_the_finite_element_model(base):
    Jm = base.actuator.inertia
    w_fe = fem.hub_free_frequencies(base.link, Jm, n_elements=60)
    w4 = modal_beam(base.link, 4).hub_free_frequencies(Jm)
    w2 = modal_beam(base.link, 2).hub_free_frequencies(Jm)
    assert w4[:2] == pytest.approx(w_fe[:2], rel=2e-5)
    assert w2[0] == pytest.approx(w_fe[0], rel=1e-4)
    # eq. 3's single assumed mode is stiffer (Rayleigh-Ritz upper bound)
    w_eq3 = modal_beam(base.link, 1, "polynomial").hub_free_frequencies(Jm)[0]
    assert w_eq3 > w_fe[0]


# -- against today's plant ---------------------------------------------------------------------

@pytest.mark.parametrize("command", ["step", "min_jerk"])
def test_eq3_mode_with_every_effect_off_reproduces_todays_plant(base, command):
    rate = base.servo.rate
    cmd = (np.full(301, math.pi / 2) if command == "step"
           else min_jerk(math.pi / 2, 2.0, 6.0, rate))
    today = simulate(base, cmd, 6.0)
    p = hw(base, **EQ3, max_step=base.servo.period / base.model.substeps)
    ours = simulate(p, cmd, 6.0)
    assert np.max(np.abs(ours.theta - today.theta)) < 1e-9
    assert np.max(np.abs(ours.tip - today.tip)) < 1e-9 * base.link.length
    assert (ours.stick_events, ours.slip_events) == (today.stick_events, today.slip_events)


def test_eq3_reproduction_holds_when_both_are_converged(base):
    """Smaller steps in both: the solutions, not just the arithmetic, agree."""
    cmd = np.full(151, math.pi / 4)
    today = simulate(base.replace({"model.substeps": 50}), cmd, 3.0)     # 0.4 ms steps
    ours = simulate(hw(base, **EQ3, max_step=0.00025), cmd, 3.0)       # 0.25 ms steps
    assert np.max(np.abs(ours.theta - today.theta)) < 1e-9


# -- conservation and convergence ----------------------------------------------------------------

def _released(p, integrator="rk4", h=5e-4):
    """A plant released with the hub turning and the link bent (no torque)."""
    p = p.replace({"hardware.integrator": integrator, "hardware.max_step": h})
    plant = HardwarePlant(p, theta=0.3, theta_dot=1.5)
    x = list(plant.x)
    x[2] = 2e-3 / plant.beam.phi_L          # 2 mm on mode 1
    if plant.n > 1:
        x[3] = -0.5e-3 / plant.beam.phi_L
    plant.x = tuple(x)
    return plant


@pytest.mark.parametrize("integrator,h", [("rk4", 5e-4), ("exponential", 2e-3)])
def test_energy_is_conserved_without_damping_and_friction(base, integrator, h):
    """Gravity, cogging, mesh and rattling backlash on: the drift is integration error only
    (it shrinks at least 12x per step halving) and small."""
    p = hw(base, tilt=0.3, cogging_amplitude=0.003).replace(LOSSLESS)
    drift = []
    for hk in (h, h / 2):  # (the exponential integrator's drift is at the events' tolerance)
        plant = _released(p, integrator, hk)
        e0 = plant.energy()
        for _ in range(50):
            plant.advance(0.0, 0.02)
        assert plant.contact_events > 10  # the teeth rattle through the backlash
        drift.append(abs(plant.energy() - e0) / abs(e0))
    assert drift[1] < 1e-5, drift
    if integrator == "rk4":
        assert drift[0] / drift[1] > 12.0, drift
    else:
        assert max(drift) < 1e-6, drift


def test_energy_is_conserved_to_1e9_without_backlash(base):
    p = hw(base, tilt=0.3, cogging_amplitude=0.003, mesh_frequency=0.0).replace(LOSSLESS)
    plant = _released(p, "rk4", 5e-4)
    e0 = plant.energy()
    for _ in range(100):
        plant.advance(0.0, 0.02)
    assert abs(plant.energy() - e0) < 1e-8 * abs(e0)


def test_energy_decays_with_damping(base):
    plant = _released(hw(base).replace({"actuator.coulomb": 0.0, "hardware.breakaway": 0.0}))
    e0 = plant.energy()
    for _ in range(50):
        plant.advance(0.0, 0.02)
    assert plant.energy() < e0


def _smooth_run(base, integrator, h):
    """Mesh without backlash, always sliding forward: no event anywhere in the run."""
    p = hw(base, backlash=0.0, tilt=0.2, ripple_amplitude=0.02, integrator=integrator,
           max_step=h)
    plant = HardwarePlant(p, theta=0.0, theta_dot=1.0)
    for _ in range(20):
        plant.advance(0.8, 0.02)
    assert plant.events == 0
    return np.array(plant.x)


@pytest.mark.parametrize("integrator,h", [("rk4", 2e-3), ("exponential", 5e-3)])
def test_fourth_order_convergence_away_from_events(base, integrator, h):
    x = [_smooth_run(base, integrator, h / 2 ** k) for k in range(4)]
    e = [np.max(np.abs(x[k] - x[k + 1])) for k in range(3)]
    order = [math.log2(e[k] / e[k + 1]) for k in range(2)]
    assert min(order) > 3.6, (e, order)


def test_both_integrators_converge_to_the_same_solution(base):
    a = _smooth_run(base, "rk4", 2.5e-4)
    b = _smooth_run(base, "exponential", 3.125e-4)
    assert np.max(np.abs(a - b)) < 2e-7


# -- the effects -------------------------------------------------------------------------------

def test_stuck_hub_holds_until_the_breakaway_level(base):
    p = hw(base, mesh_frequency=0.0, current_lag=0.0, dac_bits=0, cogging_amplitude=0.0,
           breakaway=0.03)
    plant = HardwarePlant(p)
    plant.advance(0.029, 0.5)
    assert plant.theta == 0.0 and plant.mode == 0
    plant.advance(0.031, 0.1)
    assert plant.theta > 0.0 and plant.slip_events == 1


def test_link_vibration_shakes_a_stuck_hub_loose(base):
    """The stick test includes the link's reaction m^T q'' (not the motor torque alone)."""
    p = hw(base, mesh_frequency=0.0, current_lag=0.0, dac_bits=0, cogging_amplitude=0.0,
           **{"modes": 1})
    plant = HardwarePlant(p)
    x = list(plant.x)
    x[2] = 20e-3 / plant.beam.phi_L  # a 20 mm tip deflection pulls on the hub
    plant.x = tuple(x)
    plant.advance(0.0, 0.2)
    assert plant.slip_events >= 1


def test_gravity_torque_on_the_hub_is_g_times_the_first_moment(base):
    p = hw(base, mesh_frequency=0.0, tilt=math.pi / 2, current_lag=0.0, dac_bits=0,
           cogging_amplitude=0.0)
    plant = HardwarePlant(p, theta=math.pi / 2)
    b = plant.beam
    # the link sagging at its static deflection K q = -g s takes no part of the torque
    q = -9.81 * b.s / np.diag(b.K)
    x = list(plant.x)
    x[2:2 + b.n] = q
    hold = plant._holding(tuple(x), 0.0, 1)
    assert hold == pytest.approx(-9.81 * (b.S0 + q @ b.G @ q), rel=1e-9)


def test_amplifier_quantises_saturates_and_lags(base):
    plant = HardwarePlant(hw(base, torque_limit=2.0, dac_bits=8, current_lag=0.001))
    amp = plant.amplifier
    assert amp.lsb == pytest.approx(4.0 / 256)
    assert amp.reference(0.01) == pytest.approx(amp.lsb)
    assert amp.reference(5.0) == 2.0 and amp.reference(-5.0) == -2.0
    plant.advance(1.0, 0.001)
    assert plant.tau_applied == pytest.approx(amp.reference(1.0) * (1 - math.exp(-1.0)), rel=1e-12)


def test_transport_delay_shifts_the_motor_torque(base):
    plant = HardwarePlant(hw(base, delay=0.005, current_lag=0.0, dac_bits=0))
    plant.advance(0.5, 0.004)
    assert plant.tau_applied == 0.0
    plant.advance(0.5, 0.002)
    assert plant.tau_applied == 0.5


def test_backlash_lets_the_hub_lag_the_motor(base):
    p = hw(base, backlash=0.02)
    res = simulate(p, np.full(51, 0.3), 1.0)
    plant = make_plant(p)
    plant.advance(0.5, 0.3)
    assert plant.contact_events >= 1
    assert abs(plant.theta_motor - plant.theta) >= 0.01 - 1e-9  # pressing: at least b apart
    assert res.theta[-1] > 0.2


def test_encoder_quantises_and_the_difference_is_the_servos_rate(base):
    p = hw(base, velocity="difference").replace({"sensor.encoder_counts": 4096})
    rec = record(p, np.full(101, 0.5), 2.0, seed=1)
    res = 2 * math.pi / 4096
    assert np.allclose(rec.theta / res, np.round(rec.theta / res), atol=1e-9)
    assert np.allclose(rec.theta_dot[1:], np.diff(rec.theta) * p.servo.rate, atol=1e-9)


def test_record_is_a_recording_and_is_seeded(base):
    p = base.replace({"sensor.encoder_counts": 4096, "sensor.noise_theta_dot": 0.01,
                      "sensor.noise_tip": 2e-4})
    cmd = np.full(101, 0.5)
    a, b, c = (record(p, cmd, 2.0, seed=s) for s in (3, 3, 4))
    assert isinstance(a, Recording) and len(a) == 101 and a.rate == p.servo.rate
    assert a.tip is not None and a.theta_dot is not None
    assert np.array_equal(a.theta_dot, b.theta_dot) and not np.array_equal(a.theta_dot, c.theta_dot)
    assert "model:\n  type: hardware" in a.params_yaml
    true_tip = a.meta["true"]["tip"]
    assert 1e-4 < np.std(a.tip - true_tip) < 4e-4


def test_factories_pick_the_plant_by_model_type(base):
    assert isinstance(make_plant(base), Plant)
    hp = make_plant(hw(base))
    assert isinstance(hp, HardwarePlant)
    assert make_sensor(hw(base), hp).plant is hp


def test_plant_core_of_the_plant_node_runs_the_hardware_plant(base):
    from flexlink_ros.loop.cores import PlantCore
    core = PlantCore(hw(base).replace({"sensor.encoder_counts": 4096}))
    core.set_command(0.5)
    for _ in range(10):
        core.step()
    s = core.measure()
    assert isinstance(core.plant, HardwarePlant) and s.theta > 0.0


# -- bad input ---------------------------------------------------------------------------------

@pytest.mark.parametrize("over,field", [
    ({"hardware.modes": 5}, "hardware.modes"),
    ({"hardware.mode_shape": "polynomial"}, "hardware.modes"),
    ({"hardware.motor_fraction": 1.0}, "hardware.motor_fraction"),
    ({"hardware.dac_bits": 10, "hardware.torque_limit": 0.0}, "hardware.dac_bits"),
    ({"effects.stiction": {"breakaway": 0.03}}, "effects"),
])
def test_bad_hardware_parameters_name_the_field(base, over, field):
    p = base.replace({"model.type": "hardware", **over})
    with pytest.raises(ParameterError) as e:
        HardwarePlant(p)
    assert field in str(e.value)


def test_unknown_hardware_field_is_refused(base):
    with pytest.raises(ParameterError, match="hardware"):
        base.replace({"hardware.mesh_stifness": 1.0})


def test_hardware_section_is_only_written_when_used(base):
    assert "hardware" not in base.to_dict()
    d = hw(base).to_dict()["hardware"]
    assert set(d) == set(HARDWARE_SCHEMA)


def test_velocity_filter_smooths_the_difference(base):
    p = hw(base, velocity="difference").replace({"sensor.encoder_counts": 1024})
    cmd = np.full(151, 0.5)
    raw = record(p, cmd, 3.0, seed=1)
    smooth = record(p.replace({"hardware.velocity_filter": 0.05}), cmd, 3.0, seed=1)
    assert np.std(np.diff(smooth.theta_dot)) < 0.7 * np.std(np.diff(raw.theta_dot))


def test_encoder_on_the_motor_side_does_not_see_the_backlash(base):
    p = hw(base, backlash=0.02, sensor_side="motor")
    plant = make_plant(p)
    sensor = make_sensor(p, plant)
    plant.advance(0.5, 0.3)
    th, _, _, _ = sensor.measure(plant.theta, plant.theta_dot, 0.0, 0.0)
    assert th == plant.theta_motor != plant.theta

"""The closed loop offline: sampled PD servo (ZOH) + plant, or the second-order model.

This is the same loop the ROS graph runs in lockstep (the plant node calls :class:`Plant`, the
servo node calls :func:`pd_torque`, the sensor model is :class:`Sensor`), so offline results and
recordings agree sample for sample.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..model.second_order import SecondOrderModel
from ..params import Params
from . import kernel as _kernel
from .plant import Plant


def pd_torque(kp: float, kd: float, theta_c: float, theta: float, theta_dot: float) -> float:
    """The servo law tau = Kp (theta_c - theta) - Kd theta_dot (N m)."""
    return kp * (theta_c - theta) - kd * theta_dot


class Sensor:
    """What the hub encoder (and a tip sensor) report: quantisation and seeded Gaussian noise."""

    def __init__(self, params: Params):
        s = params.sensor
        self.resolution = 2.0 * math.pi / s.encoder_counts if s.encoder_counts > 0 else 0.0
        self.noise = (s.noise_theta, s.noise_theta_dot, s.noise_tip)
        self.noisy = any(n > 0 for n in self.noise)
        # a generator costs more than a noise-free 2 s run in the kernel: make it only if used
        self.rng = np.random.default_rng(s.seed) if self.noisy else None
        # rate by backward difference of the measured angle (no tachometer): 0 at the first tick
        self.difference = getattr(s, "velocity", "tachometer") == "difference"
        self.period = params.servo.period
        self._prev: float | None = None
        self.active = self.noisy or self.difference

    def measure(self, theta: float, theta_dot: float, tip: float, tip_rate: float):
        """(theta, theta_dot, tip, tip_rate) as measured; one call per servo tick."""
        if self.noisy:
            e = self.rng.standard_normal(3)
            theta = theta + self.noise[0] * e[0]
            theta_dot = theta_dot + self.noise[1] * e[1]
            tip = tip + self.noise[2] * e[2]
        if self.resolution:
            theta = math.floor(theta / self.resolution + 0.5) * self.resolution
        if self.difference:
            theta_dot = 0.0 if self._prev is None else (theta - self._prev) / self.period
            self._prev = theta
        return theta, theta_dot, tip, tip_rate


@dataclass
class SimResult:
    """A simulated run sampled at the servo ticks t_k = k / rate (k = 0..n).

    ``tau[k]`` is the torque applied on [t_k, t_k+1) (the last entry repeats). Measured signals
    are what the servo saw; the true state is in theta, theta_dot, q, q_dot, tip.
    """

    t: np.ndarray
    theta_c: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    tip: np.ndarray
    tip_rate: np.ndarray
    tau: np.ndarray
    theta_meas: np.ndarray
    theta_dot_meas: np.ndarray
    tip_meas: np.ndarray
    stuck: np.ndarray
    stick_events: int = 0
    slip_events: int = 0
    reversals: int = 0
    wall_time_s: float = 0.0
    model: str = "flexible"
    extra: dict = field(default_factory=dict)

    @property
    def events(self) -> int:
        return self.stick_events + self.slip_events + self.reversals


def command_samples(theta_c, n_ticks: int) -> np.ndarray:
    """The theta_c the servo sees at ticks 0..n_ticks (the last sample is held)."""
    theta_c = np.atleast_1d(np.asarray(theta_c, dtype=float))
    if theta_c.size == 0:
        raise ParameterError("the command has no samples", field="theta_c")
    if not np.all(np.isfinite(theta_c)):
        raise ParameterError("the command has non-finite samples", field="theta_c")
    out = np.full(n_ticks + 1, theta_c[-1])
    m = min(theta_c.size, n_ticks + 1)
    out[:m] = theta_c[:m]
    return out


def _ticks(params: Params, theta_c, duration: float | None) -> tuple[float, int, np.ndarray]:
    """(servo period s, number of ticks n, the command sampled at ticks 0..n) of one run."""
    dt = params.servo.period
    theta_c = np.atleast_1d(np.asarray(theta_c, dtype=float))
    if duration is None:
        duration = (theta_c.size - 1) * dt
    if not (duration > 0 and math.isfinite(duration)):
        raise ParameterError("duration must be > 0", field="duration", value=duration)
    n = int(round(duration / dt))
    return dt, n, command_samples(theta_c, n)


def simulate(params: Params, theta_c, duration: float | None = None, *,
             theta0: float = 0.0, torque_disturbance=None,
             disturbance_substeps: int = 4) -> SimResult:
    """Play the sampled command ``theta_c`` (rad, one sample per servo tick) through the loop.

    ``duration`` defaults to the command's length. The model is chosen by ``model.type``:
    the flexible plant under the 50 Hz ZOH PD servo, or the second-order closed loop.
    ``torque_disturbance(t)`` (N m, flexible model only), if given, is added to the motor
    torque, held over ``disturbance_substeps`` equal parts of each servo period and evaluated
    at their midpoints: physics the plant's options lack, e.g. a drive ripple in time.

    The flexible loop runs in the compiled kernel (:mod:`.kernel`) when it covers every effect
    switched on, else in :func:`simulate_reference`; both give the same result (tested to
    1e-12 rad).
    """
    if params.model.type != "flexible" or not _kernel.covers(params):
        return simulate_reference(params, theta_c, duration, theta0=theta0,
                                  torque_disturbance=torque_disturbance,
                                  disturbance_substeps=disturbance_substeps)
    dt, n, cmd = _ticks(params, theta_c, duration)
    sub = int(disturbance_substeps)
    if sub < 1:
        raise ParameterError("must be >= 1", field="disturbance_substeps", value=sub)
    start = time.perf_counter()
    sensor = Sensor(params)
    C = _kernel.coefficients_for(params, Plant, sensor.resolution)
    if sensor.noisy:  # the reference draws standard_normal(3) per tick: the same stream
        noise = sensor.rng.standard_normal((n + 1, 3)) * np.asarray(sensor.noise)
    else:
        noise = np.zeros((0, 3))
    if torque_disturbance is None:
        dist = np.zeros((0, 1))
    else:
        dist = np.array([[float(torque_disturbance((k + (j + 0.5) / sub) * dt))
                          for j in range(sub)] for k in range(n)]).reshape(n, sub)
    status, rows, counts, _ = _kernel.run_single(C, cmd, noise, dist, float(theta0), dt)
    if status != _kernel.OK:
        # the reference raises the error with its own message, time and state
        return simulate_reference(params, theta_c, duration, theta0=theta0,
                                  torque_disturbance=torque_disturbance,
                                  disturbance_substeps=disturbance_substeps)
    wall = time.perf_counter() - start
    c = rows
    return SimResult(t=np.arange(n + 1) * dt, theta_c=cmd, theta=c[0], theta_dot=c[1], q=c[2],
                     q_dot=c[3], tip=c[4], tip_rate=c[5], tau=c[6], theta_meas=c[7],
                     theta_dot_meas=c[8], tip_meas=c[9], stuck=c[10] != 0.0,
                     stick_events=int(counts[0]), slip_events=int(counts[1]),
                     reversals=int(counts[2]), wall_time_s=wall,
                     model="flexible")


def simulate_reference(params: Params, theta_c, duration: float | None = None, *,
                       theta0: float = 0.0, torque_disturbance=None,
                       disturbance_substeps: int = 4) -> SimResult:
    """:func:`simulate` in plain Python over :class:`Plant` (or the plant ``model.type``
    selects): the readable reference, with the same arguments and results."""
    dt, n, cmd = _ticks(params, theta_c, duration)
    if params.model.type == "second_order":
        if torque_disturbance is not None:
            raise ParameterError("a torque disturbance needs the flexible model (the "
                                 "second-order closed loop has no motor torque)",
                                 field="model.type", value="second_order")
        return _simulate_second_order(params, cmd, n, theta0)
    sub = int(disturbance_substeps)
    if sub < 1:
        raise ParameterError("must be >= 1", field="disturbance_substeps", value=sub)
    start = time.perf_counter()
    from ..hardware import make_plant, make_sensor  # scipy: only when a run needs it
    plant = make_plant(params, theta=theta0)
    sensor = make_sensor(params, plant)
    kp, kd = params.servo.kp, params.servo.kd
    rows = []
    append = rows.append
    phi_L = plant.model.integrals.phi_L
    g2 = getattr(plant, "tip_gain2", 1.0)  # effects.second_mode.tip_gain
    limit = plant.torque_limit
    measure = sensor.measure if (sensor.active or sensor.resolution) else None
    for k in range(n + 1):
        th, q, w, v = plant.theta, plant.q, plant.theta_dot, plant.q_dot
        # q2: second_mode
        tip, tip_rate = phi_L * (q + g2 * plant.q2), phi_L * (v + g2 * plant.q2_dot)
        tm, wm, tipm = measure(th, w, tip, tip_rate)[:3] if measure else (th, w, tip)
        tau = kp * (cmd[k] - tm) - kd * wm  # pd_torque, inlined: this loop is the hot path
        tau = max(-limit, min(limit, tau))
        append((th, w, q, v, tip, tip_rate, tau, tm, wm, tipm, plant.mode == 0))
        if k < n:
            if torque_disturbance is None:
                plant.advance(tau, dt)
            else:
                for j in range(sub):
                    plant.advance(tau + torque_disturbance((k + (j + 0.5) / sub) * dt), dt / sub)
    cols = np.array(rows).T
    wall = time.perf_counter() - start
    t = np.arange(n + 1) * dt
    return SimResult(t=t, theta_c=cmd, theta=cols[0], theta_dot=cols[1], q=cols[2], q_dot=cols[3],
                     tip=cols[4], tip_rate=cols[5], tau=cols[6], theta_meas=cols[7],
                     theta_dot_meas=cols[8], tip_meas=cols[9], stuck=cols[10].astype(bool),
                     stick_events=plant.stick_events, slip_events=plant.slip_events,
                     reversals=plant.reversals, wall_time_s=wall, model="flexible")


def _simulate_second_order(params: Params, cmd: np.ndarray, n: int, theta0: float) -> SimResult:
    start = time.perf_counter()
    model = SecondOrderModel.from_params(params)
    Phi, Gam = model.discretize(params.servo.period)
    x = np.zeros((n + 1, 2))
    x[0, 0] = theta0
    for k in range(n):
        x[k + 1] = Phi @ x[k] + Gam * cmd[k]
    z = np.zeros(n + 1)
    t = np.arange(n + 1) * params.servo.period
    return SimResult(t=t, theta_c=cmd, theta=x[:, 0], theta_dot=x[:, 1], q=z, q_dot=z.copy(),
                     tip=z.copy(), tip_rate=z.copy(), tau=z.copy(), theta_meas=x[:, 0].copy(),
                     theta_dot_meas=x[:, 1].copy(), tip_meas=z.copy(), stuck=np.zeros(n + 1, bool),
                     wall_time_s=time.perf_counter() - start, model="second_order")

"""What the testbed's sensors report: a quantising encoder, a tachometer or the servo's
backward difference, and a tip sensor, with seeded Gaussian noise.

* angle: theta + n_theta (sensor.noise_theta, electrical noise before the counter), rounded to
  the encoder's 2 pi / sensor.encoder_counts (0 counts: no quantisation);
* rate, ``hardware.velocity``:
  - ``tachometer``: the true rate plus sensor.noise_theta_dot;
  - ``difference``: (theta_k - theta_k-1) / (t_k - t_k-1) of the quantised angle, as the servo
    computes it, optionally through a first-order filter y += a (x - y), a = Ts / (Tf + Ts)
    with Tf = hardware.velocity_filter;
* tip: the true tip deflection plus sensor.noise_tip.

``hardware.sensor_side: motor`` puts encoder and tachometer on the motor side of the mesh (the
backlash is then invisible to them); ``hub`` (default) reads the hub.
"""
from __future__ import annotations

import math

import numpy as np

from ..params import Params

_BLOCK = 1024  # noise draws per refill (one rng call per block, not per sample)


class HardwareSensor:
    """Same interface as flexlink_ros.simulation.Sensor: ``measure(theta, theta_dot, tip,
    tip_rate)`` -> (theta, theta_dot, tip, tip_rate) as measured, one call per sample."""

    active = True

    def __init__(self, params: Params, plant):
        s, hw = params.sensor, params.hardware
        self.plant = plant
        self.resolution = 2.0 * math.pi / s.encoder_counts if s.encoder_counts > 0 else 0.0
        self.noise = (s.noise_theta, s.noise_theta_dot, s.noise_tip)
        self.rng = np.random.default_rng(s.seed)
        self.difference = hw["velocity"] == "difference"
        self.filter_tau = hw["velocity_filter"]
        self.motor_side = hw["sensor_side"] == "motor"
        self._buf: list[float] = []
        self._prev: tuple[float, float] | None = None   # (time, quantised angle)
        self._rate = 0.0

    def _normal(self) -> float:
        if not self._buf:
            self._buf = self.rng.standard_normal(_BLOCK).tolist()
        return self._buf.pop()

    def measure(self, theta: float, theta_dot: float, tip: float, tip_rate: float):
        p = self.plant
        if self.motor_side:
            theta, theta_dot = p.theta_motor, p.theta_motor_dot
        nth, nw, ntip = self.noise
        if nth:
            theta += nth * self._normal()
        if self.resolution:
            theta = math.floor(theta / self.resolution + 0.5) * self.resolution
        if self.difference:
            t = p.t
            if self._prev is None or t <= self._prev[0]:
                rate = self._rate
            else:
                ts = t - self._prev[0]
                raw = (theta - self._prev[1]) / ts
                a = ts / (self.filter_tau + ts)
                rate = self._rate + a * (raw - self._rate)
            self._prev = (t, theta)
            self._rate = rate
            theta_dot = rate
        elif nw:
            theta_dot += nw * self._normal()
        if ntip:
            tip += ntip * self._normal()
        return theta, theta_dot, tip, tip_rate

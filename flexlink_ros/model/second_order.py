"""The paper's second-order closed-loop model: theta'' + 2 zeta wn theta' + wn^2 theta = wn^2 theta_c.

It stands for servo + plant together (input theta_c, output theta), so it has no torque, no
friction and no flexible mode. Held inputs (ZOH at the servo rate) are propagated exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import Params
from ..errors import ParameterError


@dataclass(frozen=True)
class SecondOrderModel:
    wn: float    # rad/s
    zeta: float  # 1

    @classmethod
    def from_params(cls, p: Params) -> "SecondOrderModel":
        if p.second_order is None:
            raise ParameterError("section is missing", file=p.source, field="second_order")
        return cls(p.second_order.wn, p.second_order.zeta)

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (A, B) with state [theta, theta_dot] and input theta_c."""
        A = np.array([[0.0, 1.0], [-self.wn ** 2, -2.0 * self.zeta * self.wn]])
        B = np.array([0.0, self.wn ** 2])
        return A, B

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH discretisation (Phi, Gamma) over dt."""
        A, B = self.matrices()
        from scipy.linalg import expm  # scipy is slow to import; only this needs it
        E = expm(np.block([[A, B[:, None]], [np.zeros((1, 3))]]) * dt)
        return E[:2, :2], E[:2, 2]

    @property
    def poles(self) -> np.ndarray:
        return np.roots([1.0, 2.0 * self.zeta * self.wn, self.wn ** 2])

    def step_overshoot(self) -> float:
        """Fractional overshoot of the continuous step response."""
        if self.zeta >= 1.0:
            return 0.0
        return math.exp(-math.pi * self.zeta / math.sqrt(1.0 - self.zeta ** 2))

"""A recording: the signals of one run on the servo tick grid, whatever produced it.

Bags (flexlink_ros.bags) and the offline simulator both produce a :class:`Recording`;
identification and diagnosis consume it. All arrays have the same length, SI units, radians.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import IdentificationError


@dataclass
class Recording:
    name: str                      # bag path or a label
    t: np.ndarray                  # s, servo ticks t_k = t0 + k / rate (uniform)
    theta_c: np.ndarray            # rad, the command the servo used at tick k
    theta: np.ndarray              # rad, measured hub angle at tick k
    theta_dot: np.ndarray          # rad/s, measured hub rate
    tau: np.ndarray                # N m, torque applied on [t_k, t_k+1)
    tip: np.ndarray | None = None  # m, measured tip deflection (None when not recorded)
    rate: float = 50.0             # Hz, servo rate
    params_yaml: str | None = None  # the parameter file the run was made with, if known
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.t)
        for name in ("theta_c", "theta", "theta_dot", "tau", "tip"):
            a = getattr(self, name)
            if a is None:
                continue
            a = np.asarray(a, dtype=float)
            setattr(self, name, a)
            if a.shape != (n,):
                raise IdentificationError(f"{self.name}: signal {name} has {a.shape} samples, "
                                          f"t has {n}")
        self.t = np.asarray(self.t, dtype=float)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def from_sim(cls, res, name: str = "simulation", params_yaml: str | None = None,
                 rate: float = 50.0) -> "Recording":
        """What the sensors of a simulated run reported (measured signals, not the true state)."""
        return cls(name=name, t=res.t.copy(), theta_c=res.theta_c.copy(), theta=res.theta_meas.copy(),
                   theta_dot=res.theta_dot_meas.copy(), tau=res.tau.copy(), tip=res.tip_meas.copy(),
                   rate=rate, params_yaml=params_yaml)

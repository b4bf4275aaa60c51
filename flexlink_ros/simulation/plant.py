"""The continuous plant in place of the hardware: eq. 3 plus the actuator, with true stick-slip.

State [theta, q, theta_dot, q_dot]. Between servo updates the motor torque is constant (ZOH), and
the plant is integrated by classical RK4 with ``model.substeps`` steps per servo period. Coulomb
friction is integrated as a hybrid system, not with sign() or tanh:

* sliding (theta_dot != 0): friction is -cd sign(theta_dot). A step in which theta_dot crosses zero
  is cut at the crossing, located to 1e-13 s by Illinois iteration on re-integrated partial steps.
* stuck: theta and theta_dot stay exactly constant (theta_dot = 0); only the link vibrates, with the
  hub clamped. The hub stays stuck while the torque friction must supply to hold it,
  f_req = tau + Q_theta - Mtq q'' (motor torque, gravity/cogging, and the link's reaction through
  Mtq), is within the breakaway level; the instant it leaves that band is located the same way.

Hardware effects from ``effects:`` are part of the plant: stiction (breakaway > cd), amplifier
torque saturation, input (transport) delay, a tilted axis (gravity), cogging. Backlash and a
second mode are not modelled here and raise ParameterError if requested.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError, SimulationError
from ..model.flexible import FlexibleLinkModel
from ..params import Params

STUCK = 0

_UNSUPPORTED = ("backlash", "second_mode")


@dataclass(frozen=True)
class PlantState:
    t: float
    theta: float
    q: float
    theta_dot: float
    q_dot: float
    stuck: bool
    tip: float          # tip deflection, m
    tip_rate: float     # m/s
    tau: float          # torque currently applied by the amplifier, N m


class Plant:
    """The testbed plant. ``advance(tau, dt)`` applies a motor torque command for dt seconds."""

    def __init__(self, params: Params, theta: float = 0.0, theta_dot: float = 0.0,
                 q: float = 0.0, q_dot: float = 0.0):
        if params.model.type != "flexible":
            raise ParameterError("the plant needs model.type: flexible", file=params.source,
                                 field="model.type", value=params.model.type)
        for name in _UNSUPPORTED:
            if name in params.effects:
                raise ParameterError("effect is not modelled by this plant", file=params.source,
                                     field=f"effects.{name}")
        self.params = params
        self.model = m = FlexibleLinkModel.from_params(params)
        eff = params.effects
        self.h_max = params.servo.period / params.model.substeps
        self.torque_limit = eff["torque_saturation"]["limit"] if "torque_saturation" in eff else math.inf
        self.delay = eff["input_delay"]["delay"] if "input_delay" in eff else 0.0
        self.breakaway = max(m.cd, eff["stiction"]["breakaway"] if "stiction" in eff else 0.0)
        self.tip_limit = params.model.max_tip_fraction * params.link.length
        gp = 0.0
        if "gravity" in eff:
            gp = eff["gravity"]["g"] * math.sin(eff["gravity"]["tilt"])
        cog = eff.get("cogging", {"amplitude": 0.0, "cycles_per_rev": 1, "phase": 0.0})
        (self._acc_slide, self._acc_stuck, self._rk4_slide, self._rk4_stuck) = _make_dynamics(
            m, gp, cog["amplitude"], float(cog["cycles_per_rev"]), cog["phase"])
        self.t = 0.0
        self.theta, self.q, self.theta_dot, self.q_dot = float(theta), float(q), float(theta_dot), float(q_dot)
        self.mode = STUCK if theta_dot == 0.0 else (1 if theta_dot > 0 else -1)
        self.tau_applied = 0.0
        self._queue: list[tuple[float, float]] = []  # (time it takes effect, torque), delay only
        self.stick_events = 0
        self.slip_events = 0
        self.reversals = 0

    # -- public ---------------------------------------------------------------------------
    @property
    def state(self) -> PlantState:
        phi_L = self.model.integrals.phi_L
        return PlantState(self.t, self.theta, self.q, self.theta_dot, self.q_dot,
                          self.mode == STUCK, phi_L * self.q, phi_L * self.q_dot, self.tau_applied)

    @property
    def events(self) -> int:
        """Stick-slip events so far (stops, breakaways and reversals)."""
        return self.stick_events + self.slip_events + self.reversals

    def advance(self, tau: float, dt: float) -> PlantState:
        """Apply motor torque command ``tau`` (N m) from now for ``dt`` seconds."""
        if not (math.isfinite(tau) and dt > 0 and math.isfinite(dt)):
            raise SimulationError(f"bad torque command {tau!r} or interval {dt!r}", time=self.t)
        tau = min(max(tau, -self.torque_limit), self.torque_limit)
        t_end = self.t + dt
        if self.delay <= 0.0:
            self.tau_applied = tau
            self._integrate(tau, dt)
        else:
            self._queue.append((self.t + self.delay, tau))
            while True:
                # apply every queued torque whose time has come, integrate to the next change
                while self._queue and self._queue[0][0] <= self.t + 1e-12:
                    self.tau_applied = self._queue.pop(0)[1]
                nxt = self._queue[0][0] if self._queue else math.inf
                seg_end = min(nxt, t_end)
                if seg_end - self.t > 1e-12:
                    self._integrate(self.tau_applied, seg_end - self.t)
                if seg_end >= t_end - 1e-12:
                    break
        self.t = t_end
        self._check_valid()
        return self.state

    # -- integration ----------------------------------------------------------------------
    def _integrate(self, tau: float, T: float) -> None:
        n = max(1, math.ceil(T / self.h_max - 1e-9))
        h = T / n
        rk4 = self._rk4_slide
        th, q, w, v, d = self.theta, self.q, self.theta_dot, self.q_dot, self.mode
        for _ in range(n):
            if d != STUCK:  # fast path: sliding with no event in this step
                x = rk4(th, q, w, v, tau, d, h)
                if x[2] * d > 0.0:
                    th, q, w, v = x
                    continue
            self.theta, self.q, self.theta_dot, self.q_dot, self.mode = th, q, w, v, d
            self._step(tau, h)
            th, q, w, v, d = self.theta, self.q, self.theta_dot, self.q_dot, self.mode
        self.theta, self.q, self.theta_dot, self.q_dot, self.mode = th, q, w, v, d

    def _step(self, tau: float, h: float) -> None:
        """One RK4 step of length h, cut at every stick-slip event inside it."""
        remaining = h
        for _ in range(64):  # a step holds at most a few events; 64 is a runaway guard
            if remaining <= 1e-15:
                return
            if self.mode == STUCK:
                _, f_req = self._acc_stuck(self.theta, self.q, self.q_dot, tau)
                if abs(f_req) > self.breakaway:
                    self.mode = 1 if f_req > 0 else -1
                    self.slip_events += 1
                    continue
                q, v = self._rk4_stuck(self.theta, self.q, self.q_dot, tau, remaining)
                if abs(self._acc_stuck(self.theta, q, v, tau)[1]) <= self.breakaway:
                    self.q, self.q_dot = q, v
                    return
                s = self._locate_breakaway(tau, remaining)
                self.q, self.q_dot = self._rk4_stuck(self.theta, self.q, self.q_dot, tau, s)
                f_req = self._acc_stuck(self.theta, self.q, self.q_dot, tau)[1]
                self.mode = 1 if f_req > 0 else -1
                self.slip_events += 1
                remaining -= s
            else:
                d = self.mode
                x = self._rk4_slide(self.theta, self.q, self.theta_dot, self.q_dot,
                               tau, d, remaining)
                if x[2] * d > 0.0:
                    self.theta, self.q, self.theta_dot, self.q_dot = x
                    return
                s, x = self._locate_stop(tau, d, remaining)
                self.theta, self.q, self.q_dot = x[0], x[1], x[3]
                self.theta_dot = 0.0
                remaining -= s
                _, f_req = self._acc_stuck(self.theta, self.q, self.q_dot, tau)
                if abs(f_req) <= self.breakaway:
                    self.mode = STUCK
                    self.stick_events += 1
                else:
                    self.mode = 1 if f_req > 0 else -1
                    self.reversals += 1
        raise SimulationError("more than 64 stick-slip events in one integration step "
                              "(friction chattering)", time=self.t, state=self._state_dict())

    def _locate_stop(self, tau, d, h):
        """First s in (0, h] where theta_dot reaches 0 while sliding in direction d."""
        def g(s):
            x = self._rk4_slide(self.theta, self.q, self.theta_dot, self.q_dot, tau, d, s)
            return d * x[2], x
        lo, glo = 0.0, d * self.theta_dot
        if glo <= 0.0:  # just broke loose: find a point where it is moving
            s = h
            for _ in range(60):
                s *= 0.5
                gs, _ = g(s)
                if gs > 0.0:
                    lo, glo = s, gs
                    break
            else:
                return h, g(h)[1]
        hi = h
        ghi, xhi = g(h)
        return _illinois(g, lo, glo, hi, ghi, xhi)

    def _locate_breakaway(self, tau, h):
        """First s in (0, h] where the holding torque leaves the breakaway band."""
        th = self.theta

        def g(s):
            q, v = self._rk4_stuck(th, self.q, self.q_dot, tau, s)
            return self.breakaway - abs(self._acc_stuck(th, q, v, tau)[1]), None
        g0 = self.breakaway - abs(self._acc_stuck(th, self.q, self.q_dot, tau)[1])
        ghi, _ = g(h)
        s, _ = _illinois(g, 0.0, g0, h, ghi, None)
        return s

    def _state_dict(self) -> dict:
        return {"theta": self.theta, "q": self.q, "theta_dot": self.theta_dot, "q_dot": self.q_dot,
                "tip": self.model.integrals.phi_L * self.q}

    def _check_valid(self) -> None:
        isf = math.isfinite
        if not (isf(self.theta) and isf(self.q) and isf(self.theta_dot) and isf(self.q_dot)):
            raise SimulationError("state is not finite (diverged)", time=self.t,
                                  state=self._state_dict())
        tip = self.model.integrals.phi_L * self.q
        if abs(tip) > self.tip_limit:
            raise SimulationError(
                f"tip deflection {tip * 1000:.1f} mm exceeds the one-mode model's validity bound "
                f"{self.tip_limit * 1000:.1f} mm (model.max_tip_fraction = "
                f"{self.params.model.max_tip_fraction} of L)", time=self.t, state=self._state_dict())


def _illinois(g, lo, glo, hi, ghi, xhi, tol=1e-13):
    """Root of g on [lo, hi] with g(lo) > 0 >= g(hi); returns (s, payload at s) on the safe side."""
    side = 0
    for _ in range(100):
        if hi - lo <= tol:
            break
        s = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        gs, xs = g(s)
        if gs > 0.0:
            lo, glo = s, gs
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi, ghi, xhi = s, gs, xs
            if side == 1:
                glo *= 0.5
            side = 1
        if gs == 0.0:
            break
    return hi, xhi


def _make_dynamics(m: FlexibleLinkModel, gp: float, cog_a: float, cog_n: float, cog_ph: float):
    """Accelerations and RK4 steps of the sliding and the stuck hub, as closures over floats (speed)."""
    J, Mtq, Mqq, Kqq, Kc, cq, bv, cd = m.J, m.Mtq, m.Mqq, m.Kqq, m.Kc, m.cq, m.bv, m.cd
    S0, Sphi = m.integrals.S0, m.integrals.Sphi
    lag = m.form == "lagrangian"
    ext = gp != 0.0 or cog_a != 0.0
    sin, cos = math.sin, math.cos

    def acc_slide(th, q, w, v, tau, d):
        r1 = tau - bv * w - cd * d
        if lag:
            m11 = J - Kc * q * q
            r1 += 2.0 * Kc * q * v * w
        else:
            m11 = J
        r2 = -(cq * v + (Kqq + Kc * w * w) * q)
        if ext:
            s = sin(th)
            r1 -= gp * (S0 * s + Sphi * q * cos(th)) + cog_a * sin(cog_n * th + cog_ph)
            r2 -= gp * Sphi * s
        det = m11 * Mqq - Mtq * Mtq
        return (Mqq * r1 - Mtq * r2) / det, (m11 * r2 - Mtq * r1) / det

    def acc_stuck(th, q, v, tau):
        """(q'', f_req) with the hub clamped: f_req is what friction must supply."""
        r1 = tau
        r2 = -(cq * v + Kqq * q)
        if ext:
            s = sin(th)
            r1 -= gp * (S0 * s + Sphi * q * cos(th)) + cog_a * sin(cog_n * th + cog_ph)
            r2 -= gp * Sphi * s
        qdd = r2 / Mqq
        return qdd, r1 - Mtq * qdd

    def rk4_slide(th, q, w, v, tau, d, h):
        a1, b1 = acc_slide(th, q, w, v, tau, d)
        hh = 0.5 * h
        a2, b2 = acc_slide(th + hh * w, q + hh * v, w + hh * a1, v + hh * b1, tau, d)
        a3, b3 = acc_slide(th + hh * (w + hh * a1), q + hh * (v + hh * b1), w + hh * a2,
                           v + hh * b2, tau, d)
        a4, b4 = acc_slide(th + h * (w + hh * a2), q + h * (v + hh * b2), w + h * a3, v + h * b3,
                           tau, d)
        h6 = h / 6.0
        return (th + h * (w + h6 * (a1 + a2 + a3)), q + h * (v + h6 * (b1 + b2 + b3)),
                w + h6 * (a1 + 2.0 * (a2 + a3) + a4), v + h6 * (b1 + 2.0 * (b2 + b3) + b4))

    def rk4_stuck(th, q, v, tau, h):
        hh = 0.5 * h
        b1 = acc_stuck(th, q, v, tau)[0]
        b2 = acc_stuck(th, q + hh * v, v + hh * b1, tau)[0]
        b3 = acc_stuck(th, q + hh * (v + hh * b1), v + hh * b2, tau)[0]
        b4 = acc_stuck(th, q + h * (v + hh * b2), v + h * b3, tau)[0]
        h6 = h / 6.0
        return q + h * (v + h6 * (b1 + b2 + b3)), v + h6 * (b1 + 2.0 * (b2 + b3) + b4)

    return acc_slide, acc_stuck, rk4_slide, rk4_stuck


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

Hardware effects from ``effects:`` are part of the plant: stiction (breakaway > cd), Stribeck
friction (below), amplifier torque saturation, input (transport) delay, a tilted axis
(gravity), cogging, and (on their own hybrid integrator, at the end of this file, because
they add states) backlash between motor and hub and a second flexible mode. Each effect's
module in ``flexlink_ros/effects/`` documents it, gives the numbers the plant takes from its
section (``effects.plant_numbers``) and names the functions here that integrate its term
(``plant_terms``); the terms stay inline in the RK4 closures, which a call per term would slow.

Stribeck friction (``effects.stribeck``, static level fs >= cd, Stribeck velocity vs): while
sliding the friction torque falls from fs at rest to cd with speed,

    f(theta_dot) = sign(theta_dot) (cd + (fs - cd) exp(-(theta_dot / vs)^2))     [N m]

(the exponential Stribeck curve, exponent 2), and the stuck hub breaks away above fs, exactly as
with ``stiction``. With fs = cd it is the Coulomb plant. The compiled kernel has it too; the
batch simulator runs it member by member; it does not run together with backlash or a second mode.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .. import effects as _effects
from ..effects import PLANT_NUMBERS
from ..errors import ParameterError, SimulationError
from ..model.flexible import FlexibleLinkModel
from ..params import Params

STUCK = 0

#: Effects that add states: integrated by _ExtendedPlant (flexlink_ros/effects/*.py, extended).
EXTENDED = tuple(name for name, e in _effects.EFFECTS.items() if e.extended)


_INCOMPATIBLE = tuple((name, e.incompatible) for name, e in _effects.EFFECTS.items()
                      if e.incompatible)


def _check_compatible(effects, source) -> None:
    """ParameterError when two present effects are declared incompatible in the plant."""
    for name, others in _INCOMPATIBLE:
        if name in effects and any(o in effects for o in others):
            raise ParameterError("is not supported together with " + " or ".join(
                f"effects.{o}" for o in others), file=source, field=f"effects.{name}")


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
        self.params = params
        self.model = m = FlexibleLinkModel.from_params(params)
        eff = params.effects
        self.h_max = params.servo.period / params.model.substeps
        _check_compatible(eff, params.source)
        numbers = _effects.plant_numbers(eff, m.cd, math.sin)  # flexlink_ros/effects/*.py
        self.torque_limit = numbers.get("torque_limit", PLANT_NUMBERS["torque_limit"])
        self.delay = numbers.get("delay", PLANT_NUMBERS["delay"])
        self.breakaway = max(m.cd, numbers.get("breakaway", PLANT_NUMBERS["breakaway"]))
        self.tip_limit = params.model.max_tip_fraction * params.link.length
        self.coefficients = Coefficients.from_model(m, eff, numbers)
        (self._acc_slide, self._acc_stuck, self._rk4_slide, self._rk4_stuck) = make_dynamics(
            self.coefficients, math.sin, math.cos)
        self.t = 0.0
        self.theta, self.q, self.theta_dot, self.q_dot = float(theta), float(q), float(theta_dot), float(q_dot)
        self.mode = STUCK if theta_dot == 0.0 else (1 if theta_dot > 0 else -1)
        self.tau_applied = 0.0
        self._queue: list[tuple[float, float]] = []  # (time it takes effect, torque), delay only
        self.stick_events = 0
        self.slip_events = 0
        self.reversals = 0
        # second mode and backlash states (stay 0 / equal to the hub without those effects)
        self.q2 = self.q2_dot = 0.0
        sm = eff.get("second_mode")
        self.tip_gain2 = float(sm.get("tip_gain", 1.0)) if sm is not None else 1.0
        self.theta_motor, self.theta_motor_dot = self.theta, self.theta_dot
        self.contact = 0
        self.contact_events = 0
        self._ext = _ExtendedPlant(self, params) if any(e in eff for e in EXTENDED) else None

    # -- public ---------------------------------------------------------------------------
    @property
    def state(self) -> PlantState:
        phi_L = self.model.integrals.phi_L
        return PlantState(self.t, self.theta, self.q, self.theta_dot, self.q_dot,
                          self.mode == STUCK, phi_L * (self.q + self.tip_gain2 * self.q2),
                          phi_L * (self.q_dot + self.tip_gain2 * self.q2_dot), self.tau_applied)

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
                    self.t = seg_end  # so that the torque queued for seg_end is applied next
                if seg_end >= t_end - 1e-12:
                    break
        self.t = t_end
        self._check_valid()
        return self.state

    # -- integration ----------------------------------------------------------------------
    def _integrate(self, tau: float, T: float) -> None:
        if self._ext is not None:
            self._ext.integrate(tau, T)
            return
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
        self.t += T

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
            inside = _first_inside(g, h)
            if inside is None:
                return h, g(h)[1]
            lo, glo = inside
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
                "tip": self.model.integrals.phi_L * (self.q + self.tip_gain2 * self.q2)}

    def _check_valid(self) -> None:
        isf = math.isfinite
        if not (isf(self.theta) and isf(self.q) and isf(self.theta_dot) and isf(self.q_dot)):
            raise SimulationError("state is not finite (diverged)", time=self.t,
                                  state=self._state_dict())
        tip = self.model.integrals.phi_L * (self.q + self.tip_gain2 * self.q2)
        if abs(tip) > self.tip_limit:
            raise SimulationError(
                f"tip deflection {tip * 1000:.1f} mm exceeds the one-mode model's validity bound "
                f"{self.tip_limit * 1000:.1f} mm (model.max_tip_fraction = "
                f"{self.params.model.max_tip_fraction} of L)", time=self.t, state=self._state_dict())


def _first_inside(g, h):
    """(s, g(s)) for the first s = h/2, h/4, ... with g(s) > 0, or None after 60 halvings.

    Right after an event a guard starts on its boundary (g(0) <= 0); the root search needs a
    bracket that starts inside.
    """
    s = h
    for _ in range(60):
        s *= 0.5
        gs, _ = g(s)
        if gs > 0.0:
            return s, gs
    return None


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


@dataclass(frozen=True)
class Coefficients:
    """Everything the equations of motion need, as floats (one plant) or arrays (a batch)."""

    J: object
    Mtq: object
    Mqq: object
    Kqq: object
    Kc: object
    cq: object
    bv: object
    cd: object
    S0: object      # first moment int rho_bar (r + x), for gravity
    Sphi: object    # int rho_bar phi, for gravity on the mode
    gp: object      # in-plane gravity g sin(tilt), m/s^2
    cog_a: object   # cogging amplitude, N m
    cog_n: object   # cogging cycles per revolution
    cog_ph: object  # cogging phase, rad
    lagrangian: bool
    st_excess: float = 0.0   # Stribeck fs - cd, N m (one plant only: not in batches)
    st_velocity: float = 1.0  # Stribeck velocity vs, rad/s

    @classmethod
    def from_model(cls, m: FlexibleLinkModel, effects, numbers=None) -> "Coefficients":
        """The coefficients of model m with the effects' plant numbers
        (``effects.plant_numbers``; computed from ``effects`` when not given)."""
        if numbers is None:
            numbers = _effects.plant_numbers(effects, m.cd, math.sin)
        n = {**PLANT_NUMBERS, **numbers}
        return cls(m.J, m.Mtq, m.Mqq, m.Kqq, m.Kc, m.cq, m.bv, m.cd, m.integrals.S0,
                   m.integrals.Sphi, n["gp"], n["cog_a"], n["cog_n"], n["cog_ph"],
                   m.form == "lagrangian", n["st_excess"], n["st_velocity"])

    def subset(self, idx) -> "Coefficients":
        """The coefficients of the batch members idx (arrays only)."""
        return Coefficients(*(getattr(self, f)[idx] for f in _ARRAY_FIELDS), self.lagrangian)


_ARRAY_FIELDS = ("J", "Mtq", "Mqq", "Kqq", "Kc", "cq", "bv", "cd", "S0", "Sphi", "gp", "cog_a",
                 "cog_n", "cog_ph")


def make_dynamics(c: Coefficients, sin, cos):
    """Accelerations and RK4 steps of the sliding and the stuck hub.

    Closures over the coefficients: plain floats with math.sin for one plant (speed), numpy
    arrays with np.sin for a batch; the arithmetic is the same. Stribeck friction (module
    docstring) exists for one plant only (math.exp).
    """
    J, Mtq, Mqq, Kqq, Kc, cq, bv, cd = c.J, c.Mtq, c.Mqq, c.Kqq, c.Kc, c.cq, c.bv, c.cd
    S0, Sphi, gp, cog_a, cog_n, cog_ph = c.S0, c.Sphi, c.gp, c.cog_a, c.cog_n, c.cog_ph
    lag = c.lagrangian
    st_excess, st_velocity = c.st_excess, c.st_velocity
    stribeck = not hasattr(st_excess, "shape") and st_excess != 0.0
    exp = math.exp
    ext = bool((gp != 0.0).any() or (cog_a != 0.0).any()) if hasattr(gp, "any") else (
        gp != 0.0 or cog_a != 0.0)
    # reciprocals multiply: a division on every stage's dependency chain is what the compiled
    # kernel (which repeats these expressions) waits on
    Mtq_sq, inv_Mqq = Mtq * Mtq, 1.0 / Mqq

    def acc_slide(th, q, w, v, tau, d):
        # the terms in theta_dot last: the kernel's chain from one RK4 stage to the next
        if stribeck:  # d (cd + (fs - cd) exp(-(w/vs)^2)); d = sign(w) while sliding
            x = w / st_velocity
            r1 = tau - (cd + st_excess * exp(-x * x)) * d - bv * w
        else:
            r1 = tau - cd * d - bv * w
        if lag:
            kq = Kc * q
            m11 = J - kq * q
            r1 = r1 + 2.0 * kq * v * w
            r2 = -(cq * v + Kqq * q + kq * w * w)
        else:  # the same r2, one multiplication fewer without Kc q at hand
            m11 = J
            r2 = -(cq * v + (Kqq + Kc * w * w) * q)
        if ext:
            s = sin(th)
            # no augmented assignment: with arrays it would write into the caller's tau
            r1 = r1 - (gp * (S0 * s + Sphi * q * cos(th)) + cog_a * sin(cog_n * th + cog_ph))
            r2 = r2 - gp * Sphi * s
        inv_det = 1.0 / (m11 * Mqq - Mtq_sq)
        return (Mqq * r1 - Mtq * r2) * inv_det, (m11 * r2 - Mtq * r1) * inv_det

    def acc_stuck(th, q, v, tau):
        """(q'', f_req) with the hub clamped: f_req is what friction must supply."""
        r1 = tau
        r2 = -(cq * v + Kqq * q)
        if ext:
            s = sin(th)
            # no augmented assignment: with arrays it would write into the caller's tau
            r1 = r1 - (gp * (S0 * s + Sphi * q * cos(th)) + cog_a * sin(cog_n * th + cog_ph))
            r2 = r2 - gp * Sphi * s
        qdd = r2 * inv_Mqq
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


# -- backlash and a second flexible mode ---------------------------------------------------------
#
# Both effects add states, so they run on their own hybrid integrator; a plant without them never
# reaches this code (the fast path above is unchanged).
#
# second_mode: a second modal coordinate q2 (same units as q) with modal mass Mqq, stiffness
#   Mqq w2^2 (w2 = effects.second_mode.frequency, the clamped frequency), damping ratio
#   effects.second_mode.damping, hub coupling Mtq2 = coupling * Mtq and tip gain
#   tip_gain * phi(L) (a higher mode's tip gain and hub coupling are independent: for the
#   clamped-free second mode of this link, normalised to modal mass Mqq, coupling 0.16 and tip
#   gain -0.40):
#       theta: (J - Kc q^2) theta'' + Mtq q'' + Mtq2 q2'' - 2 Kc q q' theta' = tau - ...
#       q2:    Mtq2 theta'' + Mqq q2'' + c2 q2' + K2 q2 = 0,  tip = phi(L) (q + tip_gain q2)
#   It is linear (no centrifugal or gravity terms: its amplitude is small).
# backlash: a dead band of total width w between the motor and the hub. The actuator inertia Jm
#   is split: Jr = motor_fraction Jm turns with the motor, the rest stays with the hub and link.
#   Motor torque, viscous and Coulomb friction (stiction) and cogging act on the motor; gravity
#   and the link act on the hub; the encoder reads the hub. In contact the two move as one body
#   (the equations above, exactly); the contact is left when the contact torque would have to
#   pull; in the gap motor and hub move independently (the hub without friction); the gap closes
#   with an inelastic impact that conserves angular momentum (the link coordinates take no
#   impulse). The motor starts in the middle of the gap.

_LOCKED = 2  # contact mode without backlash: motor and hub are one body (or a gapless mesh)


def _largest_eigenvalue(M, k_diag) -> float:
    """Largest w^2 of the pencil K - w^2 M (M symmetric positive definite, K diagonal), 1/s^2."""
    import numpy as np  # only when a second mode is in the model
    w2 = np.linalg.eigvals(np.linalg.solve(np.asarray(M, float), np.diag(k_diag))).real
    return float(max(np.max(w2), 1e-12))


class _ExtendedPlant:
    """Hybrid integrator of the plant with backlash and/or a second mode (states as tuples).

    State x = (theta, q, theta_dot, q_dot, q2, q2_dot, delta, theta_motor_dot) with
    delta = theta_motor - theta in [-width/2, width/2] (kept relative: the gap is small against
    the angles, and contact tests on the difference would lose digits). Modes: contact c (+1/-1:
    the motor presses the hub in that direction, 0: in the gap, _LOCKED: no backlash) and
    friction d (0 stuck, +-1 sliding) of the body carrying friction: the motor, which is the
    whole rotor while in contact.
    """

    def __init__(self, plant: "Plant", params: Params):
        m = plant.model
        eff = params.effects
        src = params.source
        self.plant = plant
        self.lag = m.form == "lagrangian"
        self.Mtq, self.Mqq, self.Kqq, self.Kc, self.cq = m.Mtq, m.Mqq, m.Kqq, m.Kc, m.cq
        self.bv, self.cd, self.brk = m.bv, m.cd, plant.breakaway
        c = plant.coefficients
        self.gp, self.S0, self.Sphi = float(c.gp), float(c.S0), float(c.Sphi)
        self.cog_a, self.cog_n, self.cog_ph = float(c.cog_a), float(c.cog_n), float(c.cog_ph)
        sm = eff.get("second_mode")
        if sm is not None:
            self.M2 = m.Mqq
            self.K2 = m.Mqq * sm["frequency"] ** 2
            self.c2 = 2.0 * sm["damping"] * math.sqrt(self.K2 * self.M2)
            self.Mtq2 = sm["coupling"] * m.Mtq
        else:
            self.M2, self.K2, self.c2, self.Mtq2 = 1.0, 0.0, 0.0, 0.0
        bl = eff.get("backlash")
        Jm = params.actuator.inertia
        self.gap, self.Jr = 0.0, 0.0
        if bl is not None:
            frac = bl["motor_fraction"]
            if not 0.0 < frac < 1.0:
                raise ParameterError("must be between 0 and 1 (exclusive)", file=src,
                                     field="effects.backlash.motor_fraction", value=frac)
            self.gap = 0.5 * bl["width"]
            self.Jr = frac * Jm
        self.J = m.J                    # motor + hub + link (in contact)
        self.Jh = m.J - self.Jr         # hub + link (in the gap)
        self.Je = self.Jh - m.Mtq ** 2 / m.Mqq - self.Mtq2 ** 2 / self.M2  # seen by impulses
        if self.Je <= 0.0:  # the mass matrix must stay positive definite
            field = "effects.second_mode.coupling" if sm is not None else "actuator.inertia"
            raise ParameterError(
                f"makes the mass matrix singular: the modes take more than the hub inertia "
                f"{self.Jh:.4g} kg m^2", file=src, field=field,
                value=sm["coupling"] if sm is not None else Jm)
        self.backlash = self.gap > 0.0
        self.contact = 0 if self.backlash else _LOCKED
        # compliant mesh (module comment): k from the locked-mesh frequency of the motor side
        wm_lock = float(bl.get("mesh_frequency", 0.0)) if bl is not None else 0.0
        self.compliant = wm_lock > 0.0
        self.k_mesh = self.Jr * wm_lock ** 2
        self.c_mesh = (2.0 * float(bl.get("mesh_damping", 0.1)) * math.sqrt(self.k_mesh * self.Jr)
                       if self.compliant else 0.0)
        self.h_max = min(plant.h_max, self._step_bound())
        if self.compliant:
            self._rk4_compliant = self._make_compliant()
        self._rk4_one_body, self._acc_one = self._make_one_body()
        self._rk4_gap = self._make_one_body(gap=True)[0]
        self.mode = plant.mode
        self.x = (plant.theta, plant.q, plant.theta_dot, plant.q_dot, 0.0, 0.0, 0.0,
                  plant.theta_dot)
        if self.backlash and plant.theta_dot != 0.0:  # a moving start: the motor pushes
            self.contact = 1 if plant.theta_dot > 0 else -1
            self.x = self.x[:6] + (self.contact * self.gap, plant.theta_dot)

    def _step_bound(self) -> float:
        """Largest RK4 step that keeps the fast oscillators accurate, s.

        RK4 on an undamped oscillator loses (h w)^6 / 144 of its amplitude per step (an
        artificial damping ratio (h w)^5 / 144) and shifts its frequency by (h w)^4 / 120: at
        h w = 0.3 that is 2e-5 of damping, negligible against a 0.1 % mode; the mesh (damping
        ratio ~0.1) is held to h w = 0.6. w is each oscillator's highest frequency: the second
        mode's with the hub free, the mesh's with motor and hub both free.
        """
        bound = math.inf
        if self.Mtq2 != 0.0:
            M = ((self.Jh, self.Mtq, self.Mtq2), (self.Mtq, self.Mqq, 0.0),
                 (self.Mtq2, 0.0, self.M2))
            bound = 0.3 / math.sqrt(_largest_eigenvalue(M, (0.0, self.Kqq, self.K2)))
        if self.compliant:
            w_mesh = math.sqrt(self.k_mesh * (1.0 / self.Jr + 1.0 / self.Je))
            bound = min(bound, 0.6 / w_mesh)
        return bound

    # -- forces ---------------------------------------------------------------------------
    def _external(self, th, q, dl):
        """(gravity torque on the hub, cogging torque on the motor, gravity on the q row)."""
        gh = gq = cg = 0.0
        if self.gp != 0.0:
            s = math.sin(th)
            gh = self.gp * (self.S0 * s + self.Sphi * q * math.cos(th))
            gq = self.gp * self.Sphi * s
        if self.cog_a != 0.0:
            cg = self.cog_a * math.sin(self.cog_n * (th + dl) + self.cog_ph)
        return gh, cg, gq

    def _solve(self, m11, r1, r2, r3):
        """Accelerations of [[m11, Mtq, Mtq2], [Mtq, Mqq, 0], [Mtq2, 0, M2]] a = r (Schur)."""
        a = (r1 - self.Mtq * r2 / self.Mqq - self.Mtq2 * r3 / self.M2) / (
            m11 - self.Mtq ** 2 / self.Mqq - self.Mtq2 ** 2 / self.M2)
        return a, (r2 - self.Mtq * a) / self.Mqq, (r3 - self.Mtq2 * a) / self.M2

    def mesh_torque(self, x, c):
        """Torque of a compliant mesh on the hub (N m): k (delta - c b) + c_m delta' in
        contact, 0 in the gap (Kelvin-Voigt)."""
        if c == 0:
            return 0.0
        b = 0.0 if c == _LOCKED else c * self.gap
        return self.k_mesh * (x[6] - b) + self.c_mesh * (x[7] - x[2])

    def deriv_compliant(self, x, tau, c, d):
        """dx/dt with a compliant mesh: motor and hub are always two bodies (d: the motor's
        friction mode; the hub has no friction)."""
        th, q, w, v, q2, v2, dl, wm = x
        gh, cg, gq = self._external(th, q, dl)
        tm = self.mesh_torque(x, c)
        r1 = tm - gh
        m11 = self.Jh
        if self.lag:
            m11 -= self.Kc * q * q
            r1 += 2.0 * self.Kc * q * v * w
        r2 = -(self.cq * v + self.Kqq * q) - gq - self.Kc * w * w * q
        r3 = -(self.c2 * v2 + self.K2 * q2)
        a, b, b2 = self._solve(m11, r1, r2, r3)
        am = 0.0 if d == STUCK else (tau - self.bv * wm - self.cd * d - cg - tm) / self.Jr
        return (w, v, a, b, v2, b2, wm - w, am)

    def _make_compliant(self):
        """RK4 of deriv_compliant on plain floats (the hot path of a compliant mesh)."""
        Jh, Jr, Mtq, Mqq = self.Jh, self.Jr, self.Mtq, self.Mqq
        Kqq, Kc, cq = self.Kqq, self.Kc, self.cq
        Mtq2, M2, K2, c2, bv, cd = self.Mtq2, self.M2, self.K2, self.c2, self.bv, self.cd
        k, cm, gap = self.k_mesh, self.c_mesh, self.gap
        a2, a3 = Mtq / Mqq, Mtq2 / M2
        schur = Mtq * a2 + Mtq2 * a3
        lag = self.lag
        ext = self.gp != 0.0 or self.cog_a != 0.0
        external = self._external

        def rk4(x, tau, c, d, h):
            b = 0.0 if c == _LOCKED else c * gap
            contact = c != 0
            free = d != STUCK

            def acc(th, q, w, v, q2, v2, dl, wm):
                tm = k * (dl - b) + cm * (wm - w) if contact else 0.0
                r1 = tm
                r2 = -(cq * v + (Kqq + Kc * w * w) * q)
                cg = 0.0
                if ext:
                    gh, cg, gq = external(th, q, dl)
                    r1 -= gh
                    r2 -= gq
                r3 = -(c2 * v2 + K2 * q2)
                m11 = Jh
                if lag:
                    m11 -= Kc * q * q
                    r1 += 2.0 * Kc * q * v * w
                a = (r1 - a2 * r2 - a3 * r3) / (m11 - schur)
                am = (tau - bv * wm - cd * d - cg - tm) / Jr if free else 0.0
                return a, (r2 - Mtq * a) / Mqq, (r3 - Mtq2 * a) / M2, am

            th, q, w, v, q2, v2, dl, wm = x
            hh = 0.5 * h
            A1, B1, C1, D1 = acc(th, q, w, v, q2, v2, dl, wm)
            w2, v_2, u2, m2 = w + hh * A1, v + hh * B1, v2 + hh * C1, wm + hh * D1
            A2, B2, C2, D2 = acc(th + hh * w, q + hh * v, w2, v_2, q2 + hh * v2, u2,
                                 dl + hh * (wm - w), m2)
            w3, v3, u3, m3 = w + hh * A2, v + hh * B2, v2 + hh * C2, wm + hh * D2
            A3, B3, C3, D3 = acc(th + hh * w2, q + hh * v_2, w3, v3, q2 + hh * u2, u3,
                                 dl + hh * (m2 - w2), m3)
            w4, v4, u4, m4 = w + h * A3, v + h * B3, v2 + h * C3, wm + h * D3
            A4, B4, C4, D4 = acc(th + h * w3, q + h * v3, w4, v4, q2 + h * u3, u4,
                                 dl + h * (m3 - w3), m4)
            h6 = h / 6.0
            return (th + h6 * (w + 2.0 * (w2 + w3) + w4), q + h6 * (v + 2.0 * (v_2 + v3) + v4),
                    w + h6 * (A1 + 2.0 * (A2 + A3) + A4), v + h6 * (B1 + 2.0 * (B2 + B3) + B4),
                    q2 + h6 * (v2 + 2.0 * (u2 + u3) + u4), v2 + h6 * (C1 + 2.0 * (C2 + C3) + C4),
                    dl + h6 * ((wm - w) + 2.0 * ((m2 - w2) + (m3 - w3)) + (m4 - w4)),
                    wm + h6 * (D1 + 2.0 * (D2 + D3) + D4))
        return rk4

    def deriv(self, x, tau, c, d):
        """dx/dt in contact mode c and friction mode d."""
        if self.compliant:
            return self.deriv_compliant(x, tau, c, d)
        th, q, w, v, q2, v2, dl, wm = x
        gh, cg, gq = self._external(th, q, dl)
        r2 = -(self.cq * v + self.Kqq * q) - gq
        r3 = -(self.c2 * v2 + self.K2 * q2)
        if c != 0:  # one body: in contact, or no backlash
            if d == STUCK:
                return (0.0, v, 0.0, r2 / self.Mqq, v2, r3 / self.M2, 0.0, 0.0)
            r1 = tau - self.bv * w - self.cd * d - gh - cg
            m11 = self.J
        else:  # in the gap: hub and link free, the motor on its own
            r1 = -gh
            m11 = self.Jh
        if self.lag:
            m11 -= self.Kc * q * q
            r1 += 2.0 * self.Kc * q * v * w
        a, b, b2 = self._solve(m11, r1, r2 - self.Kc * w * w * q, r3)
        if c != 0:
            return (w, v, a, b, v2, b2, 0.0, a)
        am = 0.0 if d == STUCK else (tau - self.bv * wm - self.cd * d - cg) / self.Jr
        return (w, v, a, b, v2, b2, wm - w, am)

    def rk4(self, x, tau, c, d, h):
        if self.compliant:
            return self._rk4_compliant(x, tau, c, d, h)
        if c != 0 and d != STUCK:
            return self._rk4_one_body(x, tau, d, h)
        if c == 0:
            return self._rk4_gap(x, tau, d, h)
        return self._rk4_generic(x, tau, c, d, h)

    def _rk4_generic(self, x, tau, c, d, h):
        f = self.deriv
        k1 = f(x, tau, c, d)
        k2 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1)), tau, c, d)
        k3 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2)), tau, c, d)
        k4 = f(tuple(xi + h * ki for xi, ki in zip(x, k3)), tau, c, d)
        h6 = h / 6.0
        return tuple(xi + h6 * (a + 2.0 * (b + e) + g) for xi, a, b, e, g in zip(x, k1, k2, k3, k4))

    def _make_one_body(self, gap: bool = False):
        """RK4 on plain floats (the hot paths): motor, hub and link sliding as one body, or
        (``gap``) hub and link free in the dead band with the motor on its own."""
        J, Mtq, Mqq, Kqq, Kc, cq = self.J, self.Mtq, self.Mqq, self.Kqq, self.Kc, self.cq
        Jh, Jr = self.Jh, self.Jr
        Mtq2, M2, K2, c2, bv, cd = self.Mtq2, self.M2, self.K2, self.c2, self.bv, self.cd
        a2, a3 = Mtq / Mqq, Mtq2 / M2
        schur = Mtq * a2 + Mtq2 * a3
        lag = self.lag
        ext = self.gp != 0.0 or self.cog_a != 0.0
        external = self._external

        def acc(th, q, w, v, q2, v2, tau, d, dl):
            r1 = tau - bv * w - cd * d
            r2 = -(cq * v + (Kqq + Kc * w * w) * q)
            if ext:
                gh, cg, gq = external(th, q, dl)
                r1 -= gh + cg
                r2 -= gq
            r3 = -(c2 * v2 + K2 * q2)
            m11 = J
            if lag:
                m11 -= Kc * q * q
                r1 += 2.0 * Kc * q * v * w
            a = (r1 - a2 * r2 - a3 * r3) / (m11 - schur)
            return a, (r2 - Mtq * a) / Mqq, (r3 - Mtq2 * a) / M2

        def acc_gap(th, q, w, v, q2, v2, tau, d, dl, wm):
            r1 = 0.0
            r2 = -(cq * v + (Kqq + Kc * w * w) * q)
            cg = 0.0
            if ext:
                gh, cg, gq = external(th, q, dl)
                r1 = -gh
                r2 -= gq
            r3 = -(c2 * v2 + K2 * q2)
            am = 0.0 if d == STUCK else (tau - bv * wm - cd * d - cg) / Jr
            m11 = Jh
            if lag:
                m11 -= Kc * q * q
                r1 += 2.0 * Kc * q * v * w
            a = (r1 - a2 * r2 - a3 * r3) / (m11 - schur)
            return a, (r2 - Mtq * a) / Mqq, (r3 - Mtq2 * a) / M2, am

        def rk4_gap(x, tau, d, h):
            th, q, w, v, q2, v2, dl, wm = x
            hh = 0.5 * h
            A1, B1, C1, D1 = acc_gap(th, q, w, v, q2, v2, tau, d, dl, wm)
            w2, v_2, u2, m2 = w + hh * A1, v + hh * B1, v2 + hh * C1, wm + hh * D1
            A2, B2, C2, D2 = acc_gap(th + hh * w, q + hh * v, w2, v_2, q2 + hh * v2, u2, tau, d,
                                     dl + hh * (wm - w), m2)
            w3, v3, u3, m3 = w + hh * A2, v + hh * B2, v2 + hh * C2, wm + hh * D2
            A3, B3, C3, D3 = acc_gap(th + hh * w2, q + hh * v_2, w3, v3, q2 + hh * u2, u3, tau, d,
                                     dl + hh * (m2 - w2), m3)
            w4, v4, u4, m4 = w + h * A3, v + h * B3, v2 + h * C3, wm + h * D3
            A4, B4, C4, D4 = acc_gap(th + h * w3, q + h * v3, w4, v4, q2 + h * u3, u4, tau, d,
                                     dl + h * (m3 - w3), m4)
            h6 = h / 6.0
            return (th + h6 * (w + 2.0 * (w2 + w3) + w4), q + h6 * (v + 2.0 * (v_2 + v3) + v4),
                    w + h6 * (A1 + 2.0 * (A2 + A3) + A4), v + h6 * (B1 + 2.0 * (B2 + B3) + B4),
                    q2 + h6 * (v2 + 2.0 * (u2 + u3) + u4), v2 + h6 * (C1 + 2.0 * (C2 + C3) + C4),
                    dl + h6 * ((wm - w) + 2.0 * ((m2 - w2) + (m3 - w3)) + (m4 - w4)),
                    wm + h6 * (D1 + 2.0 * (D2 + D3) + D4))

        if gap:
            return rk4_gap, acc

        def rk4(x, tau, d, h):
            th, q, w, v, q2, v2, dl, _ = x
            hh = 0.5 * h
            A1, B1, C1 = acc(th, q, w, v, q2, v2, tau, d, dl)
            w2, v_2, u2 = w + hh * A1, v + hh * B1, v2 + hh * C1
            A2, B2, C2 = acc(th + hh * w, q + hh * v, w2, v_2, q2 + hh * v2, u2, tau, d, dl)
            w3, v3, u3 = w + hh * A2, v + hh * B2, v2 + hh * C2
            A3, B3, C3 = acc(th + hh * w2, q + hh * v_2, w3, v3, q2 + hh * u2, u3, tau, d, dl)
            w4, v4, u4 = w + h * A3, v + h * B3, v2 + h * C3
            A4, B4, C4 = acc(th + h * w3, q + h * v3, w4, v4, q2 + h * u3, u4, tau, d, dl)
            h6 = h / 6.0
            wn = w + h6 * (A1 + 2.0 * (A2 + A3) + A4)
            return (th + h6 * (w + 2.0 * (w2 + w3) + w4), q + h6 * (v + 2.0 * (v_2 + v3) + v4),
                    wn, v + h6 * (B1 + 2.0 * (B2 + B3) + B4),
                    q2 + h6 * (v2 + 2.0 * (u2 + u3) + u4), v2 + h6 * (C1 + 2.0 * (C2 + C3) + C4),
                    dl, wn)
        return rk4, acc

    def holding(self, x, tau, c):
        """(friction torque that holds the stuck body, contact torque on the hub, N m)."""
        th, q, w, v, q2, v2, dl, wm = x
        gh, cg, gq = self._external(th, q, dl)
        if self.compliant:  # the stuck body is the motor alone
            tm = self.mesh_torque(x, c)
            return tau - cg - tm, tm
        if c == 0:
            return tau - cg, 0.0
        link = (self.Mtq * (-(self.cq * v + self.Kqq * q) - gq) / self.Mqq
                - self.Mtq2 * (self.c2 * v2 + self.K2 * q2) / self.M2)
        return tau - gh - cg - link, link + gh

    def contact_torque(self, x, tau, c, d):
        """Torque the motor applies on the hub in contact (c times it >= 0 while pushing)."""
        if d == STUCK:
            return self.holding(x, tau, c)[1]
        th, q, w, v, q2, v2, dl, wm = x
        cg = self._external(th, q, dl)[1] if self.cog_a else 0.0
        a = self._acc_one(th, q, w, v, q2, v2, tau, d, dl)[0]
        return tau - self.bv * w - self.cd * d - cg - self.Jr * a

    def guards(self, x, tau, c, d):
        """[(value, event)]: each value stays > 0 until its event happens."""
        out = []
        if self.compliant:
            if d == STUCK:
                out.append((self.brk - abs(self.holding(x, tau, c)[0]), "breakaway"))
            else:
                out.append((d * x[7], "stop"))
            if c == 0:
                out.append((self.gap - abs(x[6]), "close"))
            elif c != _LOCKED:
                out.append((c * x[6] - self.gap, "leave"))
            return out
        if d == STUCK:
            out.append((self.brk - abs(self.holding(x, tau, c)[0]), "breakaway"))
        else:
            out.append((d * (x[2] if c != 0 else x[7]), "stop"))
        if c == 0:
            out.append((self.gap - abs(x[6]), "close"))
        elif c != _LOCKED:
            out.append((c * self.contact_torque(x, tau, c, d), "separate"))
        return out

    # -- integration ----------------------------------------------------------------------
    def integrate(self, tau: float, T: float) -> None:
        p = self.plant
        n = max(1, math.ceil(T / self.h_max - 1e-9))
        h = T / n
        for _ in range(n):
            self._step(tau, h)
        th, q, w, v, q2, v2, dl, wm = self.x
        p.theta, p.q, p.theta_dot, p.q_dot, p.q2, p.q2_dot = th, q, w, v, q2, v2
        p.theta_motor, p.theta_motor_dot = th + dl, wm
        p.contact = self.contact
        if self.contact != 0 or self.compliant:  # the friction mode of the motor (or rotor)
            p.mode = self.mode
        else:
            p.mode = STUCK if w == 0.0 else (1 if w > 0 else -1)

    def _step(self, tau: float, h: float) -> None:
        remaining = h
        for _ in range(64):  # a runaway guard, as in Plant._step
            if remaining <= 1e-15:
                return
            c, d, x = self.contact, self.mode, self.x
            g0 = self.guards(x, tau, c, d)
            # force conditions act at once; kinematic ones sit at 0 right after their event
            now = [ev for g, ev in g0 if g < 0.0 and ev in ("breakaway", "separate")]
            if now and self._transition(now[0], tau, start=True):
                continue
            x1 = self.rk4(x, tau, c, d, remaining)
            g1 = self.guards(x1, tau, c, d)
            bad = [i for i, (g, ev) in enumerate(g1)
                   if g < 0.0 or (g == 0.0 and ev != "breakaway")]
            if not bad:
                self.x = x1
                return
            best_s, best_ev = math.inf, None
            for i in bad:
                s = self._locate(i, tau, c, d, remaining, g0[i][0])
                if s < best_s:
                    best_s, best_ev = s, g0[i][1]
            if best_s > 0.0:
                self.x = self.rk4(x, tau, c, d, best_s)
            remaining -= best_s
            self._transition(best_ev, tau, start=False)
        raise SimulationError("more than 64 stick-slip, contact or impact events in one "
                              "integration step (chattering)", time=self.plant.t,
                              state=self.plant._state_dict())

    def _locate(self, i, tau, c, d, h, g_start):
        """First s in [0, h] at which guard i reaches zero."""
        x0 = self.x

        def g(s):
            return self.guards(self.rk4(x0, tau, c, d, s), tau, c, d)[i][0], None
        lo, glo = 0.0, g_start
        if glo <= 0.0:  # on the boundary right after an event: find where it is inside
            inside = _first_inside(g, h)
            if inside is None:
                # a stop that never started to move ends the step; a gap that never opened
                # closes again at once
                return h if self.guards(x0, tau, c, d)[i][1] == "stop" else 0.0
            lo, glo = inside
        ghi, _ = g(h)
        return _illinois(g, lo, glo, h, ghi, None)[0]

    def _transition(self, ev: str, tau: float, start: bool) -> bool:
        """Apply event ev to the current state; False when nothing changes."""
        p = self.plant
        c, d = self.contact, self.mode
        th, q, w, v, q2, v2, dl, wm = self.x
        if ev == "breakaway":
            f = self.holding(self.x, tau, c)[0]
            if start and abs(f) <= self.brk:
                return False  # (a located breakaway sits on the band's edge: it goes)
            self.mode = 1 if f > 0 else -1
            p.slip_events += 1
            return True
        if ev == "close" and self.compliant:  # contact begins; the mesh takes it up
            self.contact = 1 if dl > 0 else -1
            self.x = (th, q, w, v, q2, v2, self.contact * self.gap, wm)
            p.contact_events += 1
            return True
        if ev == "leave":  # a compliant mesh relaxes into the gap
            self.contact = 0
            self.x = (th, q, w, v, q2, v2, c * self.gap, wm)
            p.contact_events += 1
            return True
        if ev == "stop":
            # the motor stops; a rigid mesh in contact stops the hub with it
            w_hub = 0.0 if (c != 0 and not self.compliant) else w
            self.x = (th, q, w_hub, v, q2, v2, dl, 0.0)
            f = self.holding(self.x, tau, c)[0]
            if abs(f) <= self.brk:
                self.mode = STUCK
                p.stick_events += 1
            else:
                self.mode = 1 if f > 0 else -1
                p.reversals += 1
            return True
        if ev == "separate":
            wm_new = w if d != STUCK else 0.0
            xs = (th, q, w, v, q2, v2, c * self.gap, wm_new)
            if start:  # part only if the gap then opens (relative acceleration inwards)
                k = self.deriv(xs, tau, 0, d)
                if c * (k[7] - k[2]) >= 0.0:
                    return False
            self.contact = 0
            self.x = xs
            p.contact_events += 1
            return True
        if ev == "close":
            side = 1 if dl > 0 else -1
            Je = self.Je - (self.Kc * q * q if self.lag else 0.0)
            w_new = (self.Jr * wm + Je * w) / (self.Jr + Je)  # inelastic, momentum conserved
            dw = w_new - w
            self.x = (th, q, w_new, v - self.Mtq / self.Mqq * dw, q2,
                      v2 - self.Mtq2 / self.M2 * dw, side * self.gap, w_new)
            self.contact = side
            p.contact_events += 1
            if w_new != 0.0:
                self.mode = 1 if w_new > 0 else -1
            else:
                f = self.holding(self.x, tau, side)[0]
                self.mode = STUCK if abs(f) <= self.brk else (1 if f > 0 else -1)
            return True
        raise AssertionError(ev)

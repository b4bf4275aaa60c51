"""The hardware-grade testbed plant: N flexible modes, a compliant mesh with backlash, Stribeck
stick-slip, amplifier dynamics, gravity, cogging and torque ripple, as one hybrid system.

An independent implementation of the testbed (it shares the parameter schema and the definitions
of the beam coefficients with flexlink_ros.model, not the equations' code). Coordinates: motor
angle theta_m, hub angle theta, modal amplitudes q_i (1/m^2, phi_i(L) = 2 L^3); with a rigid mesh
(hardware.mesh_frequency: 0) motor and hub are one body and theta_m = theta.

Equations (Lagrange, kinetic energy to second order in q; see modes.py for the coefficients)::

    hub + link: (J_h - q^T Kc q) theta'' + m^T q'' - 2 (q^T Kc q') theta' = T_hub + Q_theta
    modes:      m_i theta'' + M_i q_i'' + C_i q_i' + K_i q_i + theta'^2 (Kc q)_i = Q_i
    motor:      J_r theta_m'' = i (1 + e sin(n_r theta_m)) - A sin(n_c theta_m + p) - f - tau_mesh

with T_hub = tau_mesh (compliant mesh) or, rigid, the motor terms of the last row acting on the
whole rotor J = Jm + J_beam. Gravity in the plane g_p = g sin(tilt) (theta = 0 hangs down)::

    V_g = g_p [-(S0 + q^T G q) cos theta + (s^T q) sin theta],  Q = -dV_g/d(theta, q)

``model.form: paper`` drops the two O(q^2) terms of the hub row (constant mass matrix, eq. 3);
``model.centrifugal_stiffening: false`` drops Kc altogether.

Hybrid integration: classical RK4 (``hardware.integrator: rk4``) or Lawson's exponential RK4
(``exponential``, exponential.py) with steps of at most ``hardware.max_step``, both on the
compiled equations of codegen.py; the amplifier's current lag is exact inside each step. Every mode change is an event located to
1e-13 s by Illinois iteration on re-integrated partial steps: the friction body (motor, or the
rotor when rigid) stops (its rate reaches 0) or breaks away (the torque needed to hold it,
including the mesh or, rigid, the link's reaction m^T q'', leaves +-breakaway), and the teeth
touch or part.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError, SimulationError
from ..params import Params
from .amplifier import Amplifier
from .codegen import generate
from .exponential import LawsonStepper
from .friction import StribeckFriction
from .gear import GearMesh
from .modes import MAX_MODES, modal_beam

STUCK = 0
FREE = 2          # no dry friction at all: never sticks
_EVENT_TOL = 1e-13


@dataclass(frozen=True)
class HardwareState:
    """Same fields as flexlink_ros.simulation.PlantState, plus the hardware's own states."""

    t: float
    theta: float
    q: float            # mode 1 amplitude, 1/m^2
    theta_dot: float
    q_dot: float
    stuck: bool
    tip: float          # tip deflection of all modes, m
    tip_rate: float     # m/s
    tau: float          # motor torque now (amplifier output), N m
    theta_motor: float
    theta_motor_dot: float
    modes: tuple        # all modal amplitudes q_1..q_N
    contact: int        # mesh contact: +1/-1 pressing, 0 in the gap


class TipGain:
    """What consumers of a plant read from ``plant.model``: tip = integrals.phi_L (q + q2)."""

    def __init__(self, phi_L: float):
        self.integrals = self
        self.phi_L = phi_L


def _illinois(g, lo, glo, hi, ghi, tol=_EVENT_TOL):
    """Root of g on [lo, hi] with g(lo) > 0 >= g(hi); returns the point on the event side."""
    side = 0
    for _ in range(200):
        if hi - lo <= tol:
            break
        s = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        gs = g(s)
        if gs > 0.0:
            lo, glo = s, gs
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi, ghi = s, gs
            if side == 1:
                glo *= 0.5
            side = 1
            if gs == 0.0:
                break
    return hi


class HardwarePlant:
    """The hardware-grade plant. ``advance(tau_command, dt)`` plays a servo command for dt s.

    The public attributes mirror :class:`flexlink_ros.simulation.Plant` (theta, theta_dot, q,
    q_dot, q2, q2_dot, tau_applied, mode, stick/slip/reversal counts, model.integrals.phi_L),
    with q the first mode and q2 the sum of the higher ones, so tip = phi_L (q + q2).
    """

    def __init__(self, params: Params, theta: float = 0.0, theta_dot: float = 0.0):
        hw = params.hardware
        src = params.source
        if hw is None:
            raise ParameterError("model.type hardware needs the hardware section", file=src,
                                 field="hardware")
        if params.effects:
            raise ParameterError("effects: belongs to the flexible plant; the hardware plant "
                                 "takes its effects from the hardware section", file=src,
                                 field="effects", value=", ".join(params.effects))
        self.params = params
        if not 1 <= hw["modes"] <= MAX_MODES:
            raise ParameterError(f"must be 1..{MAX_MODES}", file=src, field="hardware.modes",
                                 value=hw["modes"])
        if hw["mode_shape"] == "polynomial" and hw["modes"] != 1:
            raise ParameterError("mode_shape polynomial (eq. 3's phi) has one mode: set "
                                 "hardware.modes: 1", file=src, field="hardware.modes",
                                 value=hw["modes"])
        self.beam = beam = modal_beam(params.link, hw["modes"], hw["mode_shape"])
        self.n = n = beam.n
        self.model = TipGain(beam.phi_L)
        Jm = params.actuator.inertia
        self.rigid = hw["mesh_frequency"] == 0.0
        if self.rigid:
            self.Jr = 0.0
            self.Jh = Jm + beam.J_beam
            self.mesh = GearMesh(0.0, 0.0, 0.0)
        else:
            f = hw["motor_fraction"]
            if not 0.0 < f < 1.0:
                raise ParameterError("must be between 0 and 1 (exclusive)", file=src,
                                     field="hardware.motor_fraction", value=f)
            self.Jr = f * Jm
            self.Jh = (1.0 - f) * Jm + beam.J_beam
            self.mesh = GearMesh.from_locked_frequency(self.Jr, hw["mesh_frequency"],
                                                       hw["mesh_damping"], hw["backlash"])
        self.backlash = (not self.rigid) and self.mesh.half_gap > 0.0
        a = params.actuator
        brk = max(hw["breakaway"], a.coulomb)
        self.friction = StribeckFriction(a.viscous, a.coulomb, brk, hw["stribeck_velocity"],
                                         hw["stribeck_exponent"])
        if hw["dac_bits"] > 0 and hw["torque_limit"] <= 0.0:
            raise ParameterError("a DAC needs a full scale: set hardware.torque_limit > 0",
                                 file=src, field="hardware.dac_bits", value=hw["dac_bits"])
        self.amplifier = Amplifier(hw["torque_limit"], hw["dac_bits"], hw["delay"],
                                   hw["current_lag"])
        self.h_max = min(hw["max_step"], params.servo.period)
        self.tip_limit = params.model.max_tip_fraction * params.link.length
        self.torque_limit = math.inf  # the servo does not clip: the amplifier saturates
        zeta = [params.link.structural_damping] + [hw["higher_mode_damping"]] * (n - 1)
        wc = beam.clamped_frequencies
        Md = [float(beam.M[i, i]) for i in range(n)]
        self._M = Md
        self._K = [float(beam.K[i, i]) for i in range(n)]
        self._C = [2.0 * zeta[i] * wc[i] * Md[i] for i in range(n)]
        self._m = [float(v) for v in beam.m]
        kc_on = params.model.centrifugal_stiffening
        self._Kc = [[float(beam.Kc[i, j]) if kc_on else 0.0 for j in range(n)] for i in range(n)]
        self._lag = params.model.form == "lagrangian" and kc_on
        self._gp = hw["g"] * math.sin(hw["tilt"])
        self._G = [[float(beam.G[i, j]) for j in range(n)] for i in range(n)]
        self._s = [float(v) for v in beam.s]
        self._S0 = beam.S0
        self._cog = (hw["cogging_amplitude"], float(hw["cogging_cycles"]), hw["cogging_phase"])
        self._rip = (hw["ripple_amplitude"], float(hw["ripple_cycles"]))
        self._schur = sum(self._m[i] ** 2 / Md[i] for i in range(n))
        if self.Jh - self._schur <= 0.0:
            raise ParameterError("the modes take more than the hub-side inertia: the mass "
                                 "matrix is singular", file=src, field="hardware.motor_fraction",
                                 value=hw["motor_fraction"])
        self._deriv = self._make_deriv()
        self._body = 3 + n if self.rigid else 2 + n   # index of the friction body's rate
        self.integrator = hw["integrator"]
        self._lawson = LawsonStepper(self) if self.integrator == "exponential" else None
        # state x = [theta_m, theta, q_1..q_N, w_m, w, v_1..v_N]
        self.x = (float(theta), float(theta)) + (0.0,) * n + (float(theta_dot),) * 2 + (0.0,) * n
        self.t = 0.0
        self.i = 0.0          # motor torque (current-loop output), N m
        self.u = 0.0          # current-loop reference, N m
        self._queue: list[tuple[float, float]] = []
        if self.friction.frictionless:
            self.d = FREE
        else:
            self.d = STUCK if theta_dot == 0.0 else (1 if theta_dot > 0 else -1)
        self.c = 0 if self.backlash else 1
        self.stick_events = self.slip_events = self.reversals = self.contact_events = 0
        self._publish()

    # -- public -------------------------------------------------------------------------------
    @property
    def state(self) -> HardwareState:
        n, x = self.n, self.x
        q = tuple(x[2:2 + n])
        v = x[4 + n:]
        phi_L = self.beam.phi_L
        return HardwareState(self.t, x[1], q[0], x[3 + n], v[0], self.d == STUCK,
                             phi_L * sum(q), phi_L * sum(v), self.i, x[0], x[2 + n], q,
                             self.c)

    @property
    def events(self) -> int:
        """Stick-slip events so far (stops, breakaways and reversals)."""
        return self.stick_events + self.slip_events + self.reversals

    @property
    def mode(self) -> int:
        """0 while the friction body is stuck, else +-1 (2: no dry friction, moving freely)."""
        return self.d

    def advance(self, tau: float, dt: float) -> HardwareState:
        """Play the servo's torque command ``tau`` (N m) from now for ``dt`` seconds."""
        if not (math.isfinite(tau) and dt > 0 and math.isfinite(dt)):
            raise SimulationError(f"bad torque command {tau!r} or interval {dt!r}", time=self.t)
        t_end = self.t + dt
        amp = self.amplifier
        if amp.delay <= 0.0:
            self.u = amp.reference(tau)
            self._integrate(dt)
        else:
            self._queue.append((self.t + amp.delay, amp.reference(tau)))
            while True:
                while self._queue and self._queue[0][0] <= self.t + 1e-12:
                    self.u = self._queue.pop(0)[1]
                nxt = self._queue[0][0] if self._queue else math.inf
                seg_end = min(nxt, t_end)
                if seg_end - self.t > 1e-12:
                    self._integrate(seg_end - self.t)
                self.t = seg_end
                if seg_end >= t_end - 1e-12:
                    break
        self.t = t_end
        self._publish()
        return self.state

    def energy(self) -> float:
        """Kinetic + strain + mesh + gravity + cogging energy, J (conserved without losses)."""
        n, x = self.n, self.x
        thm, th, q = x[0], x[1], x[2:2 + n]
        wm, w, v = x[2 + n], x[3 + n], x[4 + n:]
        Kc, G = self._Kc, self._G
        qKq = sum(q[i] * Kc[i][j] * q[j] for i in range(n) for j in range(n))
        m11 = self.Jh - (qKq if self._lag else 0.0)
        T = 0.5 * m11 * w * w + w * sum(self._m[i] * v[i] for i in range(n)) \
            + 0.5 * sum(self._M[i] * v[i] * v[i] for i in range(n)) + 0.5 * self.Jr * wm * wm
        V = 0.5 * sum(self._K[i] * q[i] * q[i] for i in range(n))
        if not self.rigid:
            V += self.mesh.energy(thm - th)
        if self._gp:
            qGq = sum(q[i] * G[i][j] * q[j] for i in range(n) for j in range(n))
            V += self._gp * (-(self._S0 + qGq) * math.cos(th)
                             + sum(self._s[i] * q[i] for i in range(n)) * math.sin(th))
        A, nc, ph = self._cog
        if A:
            V -= A / nc * math.cos(nc * thm + ph)
        return T + V

    # -- equations of motion ------------------------------------------------------------------
    def _make_deriv(self):
        """Compile the accelerations and the RK4 step for this plant (codegen.generate)."""
        n, fr, mesh = self.n, self.friction, self.mesh
        A, nc, ph = self._cog
        er, nr = self._rip
        k = {"n": n, "M": self._M, "K": self._K, "C": self._C, "m": self._m, "s": self._s,
             "Kc": self._Kc, "G": self._G, "kc_on": any(any(r) for r in self._Kc),
             "lag": self._lag, "Jh": self.Jh, "schur": self._schur, "gp": self._gp,
             "S0": self._S0, "A": A, "nc": nc, "ph": ph, "er": er, "nr": nr,
             "bv": fr.viscous, "Fc": fr.coulomb, "dF": fr.breakaway - fr.coulomb,
             "ivs": 1.0 / fr.velocity, "ex": fr.exponent, "km": mesh.stiffness,
             "cm": mesh.damping, "b": mesh.half_gap, "iJr": 1.0 / self.Jr if self.Jr else 0.0,
             "rigid": self.rigid}
        self.source, ns = generate(k)
        self._acc, self._rk4_raw = ns["acc"], ns["rk4"]
        return self._acc

    def _holding(self, x, tm, c):
        """Torque friction must supply to keep the stuck friction body still, N m."""
        n = self.n
        thm, th = x[0], x[1]
        A, nc, ph = self._cog
        er, nr = self._rip
        te = tm * (1.0 + er * math.sin(nr * thm)) if er else tm
        if A:
            te -= A * math.sin(nc * thm + ph)
        if not self.rigid:
            tg = self.mesh.torque(thm - th, x[2 + n] - x[3 + n], c)
            return te - tg
        # rigid: the hub's acceleration is 0, the link's reaction m^T q'' acts on it
        qdd = self._acc(*x, tm, c, STUCK)[2:]
        Qth = 0.0
        if self._gp:
            q = x[2:2 + n]
            G = self._G
            qGq = sum(q[i] * G[i][j] * q[j] for i in range(n) for j in range(n))
            Qth = -self._gp * ((self._S0 + qGq) * math.sin(th)
                               + sum(self._s[i] * q[i] for i in range(n)) * math.cos(th))
        return te + Qth - sum(self._m[i] * qdd[i] for i in range(n))

    def _body_rate(self, x):
        return x[3 + self.n] if self.rigid else x[2 + self.n]

    def _guards(self, x, tm, c, d):
        """[(value, kind)]: each value stays > 0 until its event."""
        out = []
        if d == STUCK:
            out.append((self.friction.breakaway - abs(self._holding(x, tm, c)), "breakaway"))
        elif d != FREE:
            out.append((d * self._body_rate(x), "stop"))
        if self.backlash:
            dl = x[0] - x[1]
            b = self.mesh.half_gap
            out.append((b - abs(dl), "onset") if c == 0 else (c * dl - b, "loss"))
        return out

    # -- integration --------------------------------------------------------------------------
    def _torque(self, i0, s):
        return self.amplifier.torque_at(i0, self.u, s)

    def _rk4(self, x, i0, c, d, h):
        if self._lawson is not None:
            return self._lawson.step(x, i0, c, d, h)
        amp = self.amplifier
        if amp.lag > 0.0:
            u = self.u
            return self._rk4_raw(x, i0, amp.torque_at(i0, u, 0.5 * h), amp.torque_at(i0, u, h),
                                 c, d, h)
        u = self.u
        return self._rk4_raw(x, u, u, u, c, d, h)

    def _integrate(self, T: float) -> None:
        n = max(1, math.ceil(T / self.h_max - 1e-9))
        h = T / n
        if self._lawson is not None and self._lawson.regular_h == 0.0:
            self._lawson.regular_h = h
        for _ in range(n):
            self._step(h)

    def _step(self, h: float) -> None:
        """One RK4 step of length h, cut at every event inside it."""
        d = self.d
        if d != STUCK:  # fast path: moving, and no event in this step
            x1 = self._rk4(self.x, self.i, self.c, d, h)
            ok = d == FREE or d * x1[self._body] > 0.0
            if ok and self.backlash:
                dl, b, c = x1[0] - x1[1], self.mesh.half_gap, self.c
                ok = (b - abs(dl) > 0.0) if c == 0 else (c * dl - b > 0.0)
            if ok:
                self.x, self.i = x1, self._torque(self.i, h)
                return
        remaining = h
        for _ in range(64):  # runaway guard: a step holds at most a few events
            if remaining <= 1e-15:
                return
            x, c, d, i0 = self.x, self.c, self.d, self.i
            t0 = i0 if self.amplifier.lag > 0.0 else self.u
            g0 = None
            if d == STUCK:
                g0 = self._guards(x, t0, c, d)
                if g0[0][0] < 0.0:  # breaks loose at once
                    self._transition("breakaway")
                    continue
            x1 = self._rk4(x, i0, c, d, remaining)
            i1 = self._torque(i0, remaining)
            g1 = self._guards(x1, i1, c, d)
            bad = [k for k, (g, kind) in enumerate(g1)
                   if g < 0.0 or (g == 0.0 and kind != "breakaway")]
            if not bad:
                self.x, self.i = x1, i1
                return
            if g0 is None:
                g0 = self._guards(x, t0, c, d)
            best, kind = math.inf, None
            for k in bad:
                sk = self._locate(k, remaining, g0[k][0])
                if sk < best:
                    best, kind = sk, g0[k][1]
            if best > 0.0:
                self.x = self._rk4(x, i0, c, d, best)
                self.i = self._torque(i0, best)
            remaining -= best
            self._transition(kind)
        raise SimulationError("more than 64 stick-slip or contact events in one integration "
                              "step (chattering)", time=self.t, state=self._state_dict())

    def _locate(self, k, h, g_start):
        """First s in [0, h] where guard k reaches zero (re-integrating from the step start)."""
        x0, c, d, i0 = self.x, self.c, self.d, self.i

        def g(s):
            return self._guards(self._rk4(x0, i0, c, d, s), self._torque(i0, s), c, d)[k][0]
        lo, glo = 0.0, g_start
        if glo <= 0.0:  # sits on the boundary right after an event: find where it is inside
            s = h
            for _ in range(60):
                s *= 0.5
                gs = g(s)
                if gs > 0.0:
                    lo, glo = s, gs
                    break
            else:
                # never inside: a stop that never started moving ends the step; a mesh
                # boundary that is left at once is crossed now
                return h if self._guards(x0, i0, c, d)[k][1] == "stop" else 0.0
        return _illinois(g, lo, glo, h, g(h))

    def _transition(self, kind: str) -> None:
        n, x = self.n, self.x
        tm = self.i if self.amplifier.lag > 0.0 else self.u
        if kind == "breakaway":
            f = self._holding(x, tm, self.c)
            self.d = 1 if f > 0 else -1
            self.slip_events += 1
        elif kind == "stop":
            x = list(x)
            x[2 + n] = 0.0
            if self.rigid:
                x[3 + n] = 0.0
            self.x = x = tuple(x)
            f = self._holding(x, tm, self.c)
            if abs(f) <= self.friction.breakaway:
                self.d = STUCK
                self.stick_events += 1
            else:
                self.d = 1 if f > 0 else -1
                self.reversals += 1
        elif kind == "onset":
            dl = x[0] - x[1]
            self.c = 1 if dl > 0 else -1
            self.contact_events += 1
        elif kind == "loss":
            self.c = 0
            self.contact_events += 1
        else:  # pragma: no cover
            raise AssertionError(kind)

    # -- outputs ------------------------------------------------------------------------------
    def _publish(self) -> None:
        n, x = self.n, self.x
        self.theta_motor, self.theta = x[0], x[1]
        self.theta_motor_dot, self.theta_dot = x[2 + n], x[3 + n]
        self.q, self.q_dot = x[2], x[4 + n]
        self.q2 = sum(x[3:2 + n]) if n > 1 else 0.0
        self.q2_dot = sum(x[5 + n:]) if n > 1 else 0.0
        self.tau_applied = self.i if self.amplifier.lag > 0.0 else self.u
        self.contact = self.c
        isf = math.isfinite
        if not all(isf(v) for v in x):
            raise SimulationError("state is not finite (diverged)", time=self.t,
                                  state=self._state_dict())
        tip = self.beam.phi_L * (self.q + self.q2)
        if abs(tip) > self.tip_limit:
            raise SimulationError(
                f"tip deflection {tip * 1000:.1f} mm exceeds model.max_tip_fraction = "
                f"{self.params.model.max_tip_fraction} of L ({self.tip_limit * 1000:.1f} mm)",
                time=self.t, state=self._state_dict())

    def _state_dict(self) -> dict:
        n, x = self.n, self.x
        return {"theta": x[1], "theta_motor": x[0], "theta_dot": x[3 + n],
                "tip": self.beam.phi_L * sum(x[2:2 + n]), "contact": self.c, "friction": self.d}

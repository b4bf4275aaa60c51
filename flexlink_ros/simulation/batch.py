"""Many parameter sets at once: the same loop as :func:`simulate`, vectorised over a batch.

Identification (Jacobians, sweeps) and optimisation (robustness, insensitivity curves) need
hundreds of simulations of the same command with different parameters. :func:`simulate_batch`
runs them in lock step with numpy: the same RK4 steps, the same stick-slip event location
(Illinois iteration run on the members that have an event, all at once), the same ZOH PD
servo. Results agree with :func:`simulate` to round-off (the tests check 1e-9 rad).

The batch is deterministic: sensor noise is not drawn (identification compares noise-free
model output with noisy data). Encoder quantisation, being part of the loop, is simulated.
Effects that are not vectorised (input delay and any effect outside BATCH_EFFECTS) make the
batch fall back to one :func:`simulate` call per member, which is correct but slower. Each
effect's module (``flexlink_ros/effects/``) says which it is (``batch_fields`` or
``batch_reason``) and gives its coefficients for the vectorised step.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from ..errors import ParameterError, SimulationError
from ..model.flexible import LinkIntegrals, link_integrals
from ..params import LinkParams, Params
from .. import effects as _effects
from . import kernel as _kernel
from .closed_loop import command_samples, simulate
from .plant import Coefficients, STUCK, make_dynamics

#: Effects the vectorised batch runs (each effect module says, flexlink_ros/effects/*.py).
BATCH_EFFECTS = _effects.batch_effects()
# Fields that may vary across the batch without leaving the vectorised path.
VECTOR_FIELDS = tuple(f"link.{f}" for f in ("length", "width", "thickness", "youngs_modulus",
                                             "density", "hub_radius", "tip_mass",
                                             "structural_damping", "stiffness_scale")) + (
    "actuator.inertia", "actuator.viscous", "actuator.coulomb", "servo.kp", "servo.kd",
    "second_order.wn", "second_order.zeta") + _effects.batch_fields()
#: Integer fields, rounded when a member's values are written (the member-by-member path).
_INT_FIELDS = ("sensor.encoder_counts", "model.substeps") + _effects.int_fields()


@dataclass
class BatchResult:
    """Signals of B runs on the servo ticks: arrays of shape (B, n + 1)."""

    t: np.ndarray
    theta_c: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    tip: np.ndarray
    tau: np.ndarray
    events: np.ndarray          # (B,) stick-slip events per member
    wall_time_s: float = 0.0
    vectorized: bool = True
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return self.theta.shape[0]


def _batch_size(values: dict, theta_c: np.ndarray) -> int:
    sizes = {np.size(v) for v in values.values()}
    if theta_c.ndim == 2:
        sizes.add(theta_c.shape[0])
    sizes.discard(1)
    if len(sizes) > 1:
        raise ParameterError(f"batch members disagree in number: {sorted(sizes)}", field="values")
    return sizes.pop() if sizes else 1


def simulate_batch(params: Params, theta_c, duration: float | None = None, *,
                   values: dict[str, np.ndarray] | None = None) -> BatchResult:
    """Simulate B variants of ``params`` playing ``theta_c``.

    The flexible loop runs member by member in the compiled kernel (:mod:`.kernel`) when it
    covers the effects switched on; :func:`simulate_batch_reference` is the numpy version it
    is tested against (same results to 1e-12 rad).

    Parameters
    ----------
    params : Params
        The base parameter set (model type, form, servo rate and substeps are shared).
    theta_c : array, shape (n + 1,) or (B, n + 1)
        Command samples at the servo rate, one row per member or one for all.
    duration : float, optional
        Simulated time, s (default: the command's length).
    values : dict of dotted field name -> array of shape (B,)
        The fields that differ between members, e.g. ``{'actuator.coulomb': cds}``.

    Returns
    -------
    BatchResult with arrays of shape (B, n + 1).
    """
    return _simulate_batch(params, theta_c, duration, values, use_kernel=True)


def simulate_batch_reference(params: Params, theta_c, duration: float | None = None, *,
                             values: dict[str, np.ndarray] | None = None) -> BatchResult:
    """:func:`simulate_batch` vectorised over the members with numpy: the readable reference."""
    return _simulate_batch(params, theta_c, duration, values, use_kernel=False)


def _simulate_batch(params, theta_c, duration, values, use_kernel: bool) -> BatchResult:
    values = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in (values or {}).items()}
    theta_c = np.asarray(theta_c, dtype=float)
    B = _batch_size(values, theta_c)
    dt = params.servo.period
    n_cmd = theta_c.shape[-1]
    if duration is None:
        duration = (n_cmd - 1) * dt
    if not (duration > 0 and math.isfinite(duration)):
        raise ParameterError("duration must be > 0", field="duration", value=duration)
    n = int(round(duration / dt))
    rows = theta_c if theta_c.ndim == 2 else theta_c[None, :]
    cmd = np.stack([command_samples(r, n) for r in rows])
    cmd = np.broadcast_to(cmd, (B, n + 1))
    for name in values:
        if name not in VECTOR_FIELDS and not name.startswith(("sensor.", "model.")):
            return _fallback(params, cmd, duration, values, B)
        if name.startswith("effects."):
            effect = name.split(".")[1]
            if effect not in params.effects:
                raise ParameterError("varies an effect the base parameters do not switch on",
                                     file=params.source, field=name)
    if any(name.startswith(("sensor.", "model.")) for name in values):
        return _fallback(params, cmd, duration, values, B)
    if any(e not in BATCH_EFFECTS for e in params.effects) or (
            getattr(params.sensor, "velocity", "tachometer") != "tachometer"):
        return _fallback(params, cmd, duration, values, B)
    start = time.perf_counter()
    if params.model.type == "second_order":
        res = _second_order_batch(params, cmd, n, values, B)
    elif use_kernel and _kernel.covers(params):
        res = _kernel_batch(params, cmd, n, values, B)
    else:
        res = _flexible_batch(params, cmd, n, values, B)
    res.wall_time_s = time.perf_counter() - start
    return res


def _value(params: Params, values: dict, name: str, B: int) -> np.ndarray:
    v = values.get(name)
    if v is None:
        return np.full(B, float(_field(params, name)))
    return np.broadcast_to(v, (B,)).astype(float)


_LAST_DICT: list = [None, None]  # [params, params.to_dict()]: params are frozen


def _field(params: Params, name: str):
    """params.get(name), with the last parameter set's dict kept (a batch reads ~30 fields)."""
    if _LAST_DICT[0] is not params:
        _LAST_DICT[:] = [params, params.to_dict()]
    node = _LAST_DICT[1]
    for part in name.split("."):
        if not isinstance(node, dict) or part not in node:
            return params.get(name)  # raises its error
        node = node[part]
    return node


def _fallback(params, cmd, duration, values, B) -> BatchResult:
    start = time.perf_counter()
    runs = []
    quiet = {"sensor.noise_theta": 0.0, "sensor.noise_theta_dot": 0.0, "sensor.noise_tip": 0.0}
    for i in range(B):
        upd = dict(quiet)
        upd.update({k: (v[i] if v.size > 1 else v[0]).item() for k, v in values.items()})
        for k in _INT_FIELDS:
            if k in upd:
                upd[k] = int(round(upd[k]))
        runs.append(simulate(params.replace(upd), cmd[i], duration))
    stack = lambda a: np.stack([getattr(r, a) for r in runs])  # noqa: E731
    return BatchResult(t=runs[0].t, theta_c=np.array(cmd), theta=stack("theta"),
                       theta_dot=stack("theta_dot"), q=stack("q"), q_dot=stack("q_dot"),
                       tip=stack("tip"), tau=stack("tau"),
                       events=np.array([r.events for r in runs]),
                       wall_time_s=time.perf_counter() - start, vectorized=False)


def _second_order_batch(params, cmd, n, values, B) -> BatchResult:
    wn = _value(params, values, "second_order.wn", B)
    zeta = _value(params, values, "second_order.zeta", B)
    dt = params.servo.period
    M = np.zeros((B, 3, 3))
    M[:, 0, 1] = 1.0
    M[:, 1, 0] = -wn ** 2
    M[:, 1, 1] = -2.0 * zeta * wn
    M[:, 1, 2] = wn ** 2
    E = expm(M * dt)
    Phi, Gam = E[:, :2, :2], E[:, :2, 2]
    x = np.zeros((B, 2))
    out = np.zeros((n + 1, B, 2))
    for k in range(n):
        x = np.einsum("bij,bj->bi", Phi, x) + Gam * cmd[:, k, None]
        out[k + 1] = x
    z = np.zeros((B, n + 1))
    return BatchResult(t=np.arange(n + 1) * dt, theta_c=np.array(cmd), theta=out[:, :, 0].T.copy(),
                       theta_dot=out[:, :, 1].T.copy(), q=z, q_dot=z.copy(), tip=z.copy(),
                       tau=z.copy(), events=np.zeros(B, int))


def _coefficients(params: Params, values: dict, B: int) -> tuple[Coefficients, LinkIntegrals, dict]:
    link = LinkParams(**{f: _value(params, values, f"link.{f}", B)
                         for f in LinkParams.__dataclass_fields__})
    I = link_integrals(link, params.model.mode_shape)
    Jm = _value(params, values, "actuator.inertia", B)
    cq = 2.0 * link.structural_damping * np.sqrt(I.Kqq * I.Mqq)
    Kc = I.Kc if params.model.centrifugal_stiffening else np.zeros(B)
    eff = params.effects
    cd = _value(params, values, "actuator.coulomb", B)
    bodies = {name: {f: _value(params, values, f"effects.{name}.{f}", B) for f in body}
              for name, body in eff.items()}
    n = _effects.plant_numbers(bodies, cd, np.sin)  # flexlink_ros/effects/*.py
    c = Coefficients(Jm + I.J_beam, I.Mtq, I.Mqq, I.Kqq, Kc, cq,
                     _value(params, values, "actuator.viscous", B), cd, I.S0, I.Sphi,
                     n.get("gp", np.zeros(B)), n.get("cog_a", np.zeros(B)),
                     n.get("cog_n", np.ones(B)), n.get("cog_ph", np.zeros(B)),
                     params.model.form == "lagrangian")
    breakaway = np.maximum(cd, n.get("breakaway", cd))
    limit = n.get("torque_limit", np.full(B, np.inf))
    extra = {"breakaway": breakaway, "limit": limit, "tip_limit":
             params.model.max_tip_fraction * link.length}
    return c, I, extra


def _flexible_batch(params: Params, cmd, n, values, B) -> BatchResult:
    c, I, extra = _coefficients(params, values, B)
    breakaway, limit = extra["breakaway"], extra["limit"]
    kp = _value(params, values, "servo.kp", B)
    kd = _value(params, values, "servo.kd", B)
    counts = params.sensor.encoder_counts
    res_q = 2.0 * math.pi / counts if counts > 0 else 0.0
    dt = params.servo.period
    h = dt / params.model.substeps
    st = _BatchState(c, breakaway, B)
    out = np.empty((6, n + 1, B))
    for k in range(n + 1):
        th_m = np.floor(st.th / res_q + 0.5) * res_q if res_q else st.th
        tau = np.clip(kp * (cmd[:, k] - th_m) - kd * st.w, -limit, limit)
        out[:, k] = (st.th, st.w, st.q, st.v, I.phi_L * st.q, tau)
        if k < n:
            for _ in range(params.model.substeps):
                st.step(tau, h)
            bad = ~np.isfinite(st.q) | ~np.isfinite(st.th) | (np.abs(I.phi_L * st.q) > extra["tip_limit"])
            if bad.any():
                i = int(np.argmax(bad))
                raise SimulationError(
                    f"batch member {i} left the model's validity range (non-finite state or "
                    f"|tip| > model.max_tip_fraction of L: tip {float(I.phi_L[i] * st.q[i]):.4f} m)",
                    time=(k + 1) * dt)
    tr = lambda a: np.ascontiguousarray(a.T)  # noqa: E731
    return BatchResult(t=np.arange(n + 1) * dt, theta_c=np.array(cmd), theta=tr(out[0]),
                       theta_dot=tr(out[1]), q=tr(out[2]), q_dot=tr(out[3]), tip=tr(out[4]),
                       tau=tr(out[5]), events=st.events)


def _kernel_batch(params: Params, cmd, n, values, B) -> BatchResult:
    """_flexible_batch in the compiled kernel (the same coefficients, one member at a time)."""
    c, I, extra = _coefficients(params, values, B)
    counts = params.sensor.encoder_counts
    dt = params.servo.period
    Cb = np.zeros((B, _kernel.N_COEF))  # slots of effects the batch lacks stay 0
    K = _kernel
    for slot, name in ((K.J, "J"), (K.MTQ, "Mtq"), (K.MQQ, "Mqq"), (K.KQQ, "Kqq"), (K.KC, "Kc"),
                       (K.CQ, "cq"), (K.BV, "bv"), (K.CD, "cd"), (K.S0, "S0"), (K.SPHI, "Sphi"),
                       (K.GP, "gp"), (K.COG_A, "cog_a"), (K.COG_N, "cog_n"),
                       (K.COG_PH, "cog_ph")):
        Cb[:, slot] = getattr(c, name)
    Cb[:, K.LAG] = 1.0 if c.lagrangian else 0.0
    Cb[:, K.EXT] = (c.gp != 0.0) | (c.cog_a != 0.0)
    Cb[:, K.BRK] = extra["breakaway"]
    Cb[:, K.LIMIT] = extra["limit"]
    Cb[:, K.DELAY] = 0.0  # input_delay is not in BATCH_EFFECTS (it takes the fallback)
    Cb[:, K.H_MAX] = dt / params.model.substeps
    Cb[:, K.TIP_LIMIT] = extra["tip_limit"]
    Cb[:, K.PHI_L] = I.phi_L
    Cb[:, K.KP] = _value(params, values, "servo.kp", B)
    Cb[:, K.KD] = _value(params, values, "servo.kd", B)
    Cb[:, K.RES] = 2.0 * math.pi / counts if counts > 0 else 0.0
    Cb[:, K.TIP2] = 1.0  # no second mode in the batch (BATCH_EFFECTS)
    out, events, status, _ = _kernel.run_batch(Cb, np.ascontiguousarray(cmd), dt)
    if status.any():  # the reference raises its own error (member, time, tip)
        return _flexible_batch(params, cmd, n, values, B)
    return BatchResult(t=np.arange(n + 1) * dt, theta_c=np.array(cmd), theta=out[0],
                       theta_dot=out[1], q=out[2], q_dot=out[3], tip=out[4], tau=out[5],
                       events=events)


class _BatchState:
    """State of every member and the vectorised hybrid step (see plant.Plant._step)."""

    def __init__(self, c: Coefficients, breakaway: np.ndarray, B: int):
        self.c = c
        self.breakaway = breakaway
        self.th, self.q, self.w, self.v = (np.zeros(B) for _ in range(4))
        self.mode = np.zeros(B, dtype=float)  # 0 stuck, +-1 sliding direction
        self.events = np.zeros(B, dtype=int)
        self.dyn = make_dynamics(c, np.sin, np.cos)

    def _dyn(self, idx):
        return make_dynamics(self.c.subset(idx), np.sin, np.cos)

    def step(self, tau: np.ndarray, h: float) -> None:
        rem = np.full(self.th.shape, h)
        # Fast path for every member: one RK4 step in its current mode.
        acc_slide, acc_stuck, rk4_slide, rk4_stuck = self.dyn
        d = self.mode
        sliding = d != STUCK
        _, f_req = acc_stuck(self.th, self.q, self.v, tau)
        breaking = (~sliding) & (np.abs(f_req) > self.breakaway)
        x = rk4_slide(self.th, self.q, self.w, self.v, tau, d, h)
        qs, vs = rk4_stuck(self.th, self.q, self.v, tau, h)
        _, f_end = acc_stuck(self.th, qs, vs, tau)
        ok_slide = sliding & (x[2] * d > 0.0)
        ok_stuck = (~sliding) & (~breaking) & (np.abs(f_end) <= self.breakaway)
        self.th = np.where(ok_slide, x[0], self.th)
        self.q = np.where(ok_slide, x[1], np.where(ok_stuck, qs, self.q))
        self.w = np.where(ok_slide, x[2], self.w)
        self.v = np.where(ok_slide, x[3], np.where(ok_stuck, vs, self.v))
        rem[ok_slide | ok_stuck] = 0.0
        todo = np.nonzero(rem > 0.0)[0]
        for _ in range(64):
            if todo.size == 0:
                return
            self._events(todo, tau[todo], rem)
            todo = todo[rem[todo] > 1e-15]
        raise SimulationError("more than 64 stick-slip events in one integration step")

    def _events(self, idx, tau, rem) -> None:
        """Advance members idx (each with an event inside rem[idx]) to their next event."""
        acc_slide, acc_stuck, rk4_slide, rk4_stuck = self._dyn(idx)
        th, q, w, v, d = self.th[idx], self.q[idx], self.w[idx], self.v[idx], self.mode[idx]
        brk = self.breakaway[idx]
        H = rem[idx]
        s_done = np.zeros(idx.size)
        stuck = d == STUCK
        # 1. stuck members whose holding torque is already outside the band break loose now
        _, f0 = acc_stuck(th, q, v, tau)
        loose = stuck & (np.abs(f0) > brk)
        d = np.where(loose, np.sign(f0), d)
        stuck &= ~loose
        # 2. stuck members: accept the step or locate the breakaway instant
        if stuck.any():
            qs, vs = rk4_stuck(th, q, v, tau, H)
            _, fe = acc_stuck(th, qs, vs, tau)
            hold = stuck & (np.abs(fe) <= brk)
            go = stuck & ~hold

            def g_stuck(s):
                qq, vv = rk4_stuck(th, q, v, tau, s)
                return brk - np.abs(acc_stuck(th, qq, vv, tau)[1])
            s = _illinois_batch(g_stuck, np.zeros_like(H), brk - np.abs(f0), H, brk - np.abs(fe), go)
            qq, vv = rk4_stuck(th, q, v, tau, np.where(go, s, H))
            q = np.where(stuck, qq, q)
            v = np.where(stuck, vv, v)
            _, f_at = acc_stuck(th, q, v, tau)
            d = np.where(go, np.sign(f_at), d)
            s_done = np.where(hold, H, np.where(go, s, s_done))
            self.events[idx[go]] += 1
        # 3. sliding members (including those that just broke loose in 1.)
        sl = (~stuck) & (d != STUCK)
        if sl.any():
            x = rk4_slide(th, q, w, v, tau, d, H)
            keep = sl & (x[2] * d > 0.0)
            stop = sl & ~keep
            lo = np.zeros_like(H)
            glo = d * w
            need_lo = stop & (glo <= 0.0)
            if need_lo.any():  # just broke loose: find a time at which it moves
                trial = H.copy()
                for _ in range(60):
                    trial = np.where(need_lo, 0.5 * trial, trial)
                    gt = d * rk4_slide(th, q, w, v, tau, d, trial)[2]
                    found = need_lo & (gt > 0.0)
                    lo = np.where(found, trial, lo)
                    glo = np.where(found, gt, glo)
                    need_lo &= ~found
                    if not need_lo.any():
                        break

            def g_slide(s):
                return d * rk4_slide(th, q, w, v, tau, d, s)[2]
            s = _illinois_batch(g_slide, lo, glo, H, d * x[2], stop & (glo > 0.0))
            s = np.where(stop & ~(glo > 0.0), H, s)
            xs = rk4_slide(th, q, w, v, tau, d, np.where(stop, s, H))
            th = np.where(sl, xs[0], th)
            q = np.where(sl, xs[1], q)
            w = np.where(keep, xs[2], np.where(stop, 0.0, w))
            v = np.where(sl, xs[3], v)
            _, f_at = acc_stuck(th, q, v, tau)
            sticks = stop & (np.abs(f_at) <= brk)
            d = np.where(sticks, 0.0, np.where(stop, np.sign(f_at), d))
            s_done = np.where(keep, H, np.where(stop, s, s_done))
            self.events[idx[stop]] += 1
        self.events[idx[loose]] += 1
        self.th[idx], self.q[idx], self.w[idx], self.v[idx], self.mode[idx] = th, q, w, v, d
        rem[idx] = H - s_done


def _illinois_batch(g, lo, glo, hi, ghi, active, tol=1e-13, iters=100):
    """Vectorised Illinois: root of g in [lo, hi] with g(lo) > 0 >= g(hi), for members `active`."""
    lo, glo, hi, ghi = lo.copy(), glo.copy(), hi.copy(), ghi.copy()
    side = np.zeros(lo.shape)
    act = active.copy()
    for _ in range(iters):
        act &= (hi - lo) > tol
        if not act.any():
            break
        denom = ghi - glo
        s = np.where(denom != 0.0, hi - ghi * (hi - lo) / np.where(denom != 0.0, denom, 1.0),
                     0.5 * (lo + hi))
        s = np.where((s > lo) & (s < hi), s, 0.5 * (lo + hi))
        s = np.where(act, s, hi)
        gs = g(s)
        pos = act & (gs > 0.0)
        neg = act & ~(gs > 0.0)
        ghi = np.where(pos & (side == -1), 0.5 * ghi, ghi)
        glo = np.where(neg & (side == 1), 0.5 * glo, glo)
        lo = np.where(pos, s, lo)
        glo = np.where(pos, gs, glo)
        hi = np.where(neg, s, hi)
        ghi = np.where(neg, gs, ghi)
        side = np.where(pos, -1, np.where(neg, 1, side))
        act &= gs != 0.0
    return hi

"""The numba-compiled functions of :mod:`.kernel` (imported only when a simulation needs them).

Each function repeats its namesake in :mod:`.plant` / :mod:`.closed_loop` operation for
operation; see :mod:`.kernel` for the layout of the coefficient vector C and the state S.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernel import (A2, A3, BAD_TORQUE, BRK, BV, C2, CD, CHATTER, COG_A, COG_N, COG_PH, CQ,
                     DELAY, DIFF, EXT, GAP, GP, H_MAX, INVALID, J, JE, JH, JR, K2, KC, KD, KP, KQQ,
                     LAG, LIMIT, M2, MQQ, MTQ, MTQ2, N_STATE, OK, PHI_L, RES, S0, SCHUR, SPHI,
                     ST_EX, ST_V, TIP2, TIP_LIMIT, XT)

jit = njit(cache=True, nogil=True, error_model="numpy")
# inlined by numba itself: LLVM leaves some calls in place, and a call passes the coefficient
# tuple element by element
jit_inline = njit(cache=True, nogil=True, error_model="numpy", inline="always")


@jit
def as_tuple(C):
    """The coefficient vector as a tuple: constants the compiler keeps in registers (an array
    would be re-read after every store to the state, which might alias it)."""
    return (C[0], C[1], C[2], C[3], C[4], C[5], C[6], C[7], C[8], C[9], C[10], C[11], C[12],
            C[13], C[14], C[15], C[16], C[17], C[18], C[19], C[20], C[21], C[22], C[23], C[24],
            C[25], C[26], C[27], C[28], C[29], C[30], C[31], C[32], C[33], C[34], C[35], C[36],
            C[37], C[38], C[39], C[40])


# -- forces and accelerations (plant.make_dynamics) -------------------------------------


@jit
def _forces(C, th, q):
    """(torque on the hub row, force on the q row) of the external effects: gravity, cogging."""
    s = math.sin(th)
    f1 = C[GP] * (C[S0] * s + C[SPHI] * q * math.cos(th)) + C[COG_A] * math.sin(
        C[COG_N] * th + C[COG_PH])
    return f1, C[GP] * C[SPHI] * s

@jit
def acc_slide_g(C, th, q, w, v, tau, d, general):
    """acc_slide; ``general`` False (a constant: LLVM inlines this and folds it) leaves out
    Stribeck friction and the external torques, for a caller whose coefficients have neither.
    (Not inlined by numba itself: its inlining of every stage's copy multiplies the compile
    time.)"""
    if general and C[ST_EX] != 0.0:  # Stribeck: d (cd + (fs - cd) exp(-(w/vs)^2))
        x = w / C[ST_V]
        r1 = tau - (C[CD] + C[ST_EX] * math.exp(-x * x)) * d - C[BV] * w
    else:
        r1 = tau - C[CD] * d - C[BV] * w  # tau - cd d: the same in every stage of a step
    if C[LAG] != 0.0:
        kq = C[KC] * q
        m11 = C[J] - kq * q
        r1 = r1 + 2.0 * kq * v * w
        r2 = -(C[CQ] * v + C[KQQ] * q + kq * w * w)  # q is ready before w, v: w last
    else:
        m11 = C[J]
        r2 = -(C[CQ] * v + (C[KQQ] + C[KC] * w * w) * q)
    if general and C[EXT] != 0.0:
        f1, f2 = _forces(C, th, q)
        r1 = r1 - f1
        r2 = r2 - f2
    Mqq, Mtq = C[MQQ], C[MTQ]
    inv_det = 1.0 / (m11 * Mqq - Mtq * Mtq)
    return (Mqq * r1 - Mtq * r2) * inv_det, (m11 * r2 - Mtq * r1) * inv_det


@jit
def acc_slide(C, th, q, w, v, tau, d):
    return acc_slide_g(C, th, q, w, v, tau, d, True)


@jit
def acc_stuck(C, th, q, v, tau):
    r1 = tau
    r2 = -(C[CQ] * v + C[KQQ] * q)
    if C[EXT] != 0.0:
        f1, f2 = _forces(C, th, q)
        r1 = r1 - f1
        r2 = r2 - f2
    qdd = r2 * (1.0 / C[MQQ])  # loop-invariant: off the dependency chain
    return qdd, r1 - C[MTQ] * qdd


@jit_inline
def rk4_slide_g(C, th, q, w, v, tau, d, h, general):
    a1, b1 = acc_slide_g(C, th, q, w, v, tau, d, general)
    hh = 0.5 * h
    a2, b2 = acc_slide_g(C, th + hh * w, q + hh * v, w + hh * a1, v + hh * b1, tau, d, general)
    a3, b3 = acc_slide_g(C, th + hh * (w + hh * a1), q + hh * (v + hh * b1), w + hh * a2,
                       v + hh * b2, tau, d, general)
    a4, b4 = acc_slide_g(C, th + h * (w + hh * a2), q + h * (v + hh * b2), w + h * a3,
                       v + h * b3, tau, d, general)
    h6 = h / 6.0
    return (th + h * (w + h6 * (a1 + a2 + a3)), q + h * (v + h6 * (b1 + b2 + b3)),
            w + h6 * (a1 + 2.0 * (a2 + a3) + a4), v + h6 * (b1 + 2.0 * (b2 + b3) + b4))


@jit_inline
def rk4_slide(C, th, q, w, v, tau, d, h):
    return rk4_slide_g(C, th, q, w, v, tau, d, h, True)


@jit
def rk4_stuck(C, th, q, v, tau, h):
    hh = 0.5 * h
    b1 = acc_stuck(C, th, q, v, tau)[0]
    b2 = acc_stuck(C, th, q + hh * v, v + hh * b1, tau)[0]
    b3 = acc_stuck(C, th, q + hh * (v + hh * b1), v + hh * b2, tau)[0]
    b4 = acc_stuck(C, th, q + h * (v + hh * b2), v + h * b3, tau)[0]
    h6 = h / 6.0
    return q + h * (v + h6 * (b1 + b2 + b3)), v + h6 * (b1 + 2.0 * (b2 + b3) + b4)


# -- event location (plant._locate_stop, _locate_breakaway, _first_inside, _illinois) ---


@jit
def locate_stop(C, th, q, w, v, tau, d, h):
    """(s, state at s): first s in (0, h] where theta_dot reaches 0 sliding in direction d."""
    lo, glo = 0.0, d * w
    if glo <= 0.0:
        s = h
        found = False
        for _ in range(60):
            s *= 0.5
            x = rk4_slide(C, th, q, w, v, tau, d, s)
            if d * x[2] > 0.0:
                lo, glo = s, d * x[2]
                found = True
                break
        if not found:
            return h, rk4_slide(C, th, q, w, v, tau, d, h)
    hi = h
    xhi = rk4_slide(C, th, q, w, v, tau, d, h)
    ghi = d * xhi[2]
    side = 0
    for _ in range(100):
        if hi - lo <= 1e-13:
            break
        s = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        xs = rk4_slide(C, th, q, w, v, tau, d, s)
        gs = d * xs[2]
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


@jit
def locate_breakaway(C, th, q, v, tau, h):
    """First s in (0, h] where the holding torque leaves the breakaway band."""
    brk = C[BRK]
    lo, glo = 0.0, brk - abs(acc_stuck(C, th, q, v, tau)[1])
    qh, vh = rk4_stuck(C, th, q, v, tau, h)
    hi, ghi = h, brk - abs(acc_stuck(C, th, qh, vh, tau)[1])
    side = 0
    for _ in range(100):
        if hi - lo <= 1e-13:
            break
        s = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        qs, vs = rk4_stuck(C, th, q, v, tau, s)
        gs = brk - abs(acc_stuck(C, th, qs, vs, tau)[1])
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


# -- the hybrid step (plant.Plant._step) and _integrate -----------------------------------


@jit
def hybrid_step(C, S, tau, h):
    """One RK4 step of length h cut at every event; S = [th, q, w, v, mode, stick, slip,
    reversals, t]. Returns False after 64 events in the step (chattering)."""
    brk = C[BRK]
    remaining = h
    for _ in range(64):
        if remaining <= 1e-15:
            return True
        th, q, w, v, mode = S[0], S[1], S[2], S[3], S[4]
        if mode == 0.0:
            f_req = acc_stuck(C, th, q, v, tau)[1]
            if abs(f_req) > brk:
                S[4] = 1.0 if f_req > 0 else -1.0
                S[6] += 1
                continue
            q1, v1 = rk4_stuck(C, th, q, v, tau, remaining)
            if abs(acc_stuck(C, th, q1, v1, tau)[1]) <= brk:
                S[1], S[3] = q1, v1
                return True
            s = locate_breakaway(C, th, q, v, tau, remaining)
            q1, v1 = rk4_stuck(C, th, q, v, tau, s)
            S[1], S[3] = q1, v1
            f_req = acc_stuck(C, th, q1, v1, tau)[1]
            S[4] = 1.0 if f_req > 0 else -1.0
            S[6] += 1
            remaining -= s
        else:
            x = rk4_slide(C, th, q, w, v, tau, mode, remaining)
            if x[2] * mode > 0.0:
                S[0], S[1], S[2], S[3] = x
                return True
            s, x = locate_stop(C, th, q, w, v, tau, mode, remaining)
            S[0], S[1], S[3] = x[0], x[1], x[3]
            S[2] = 0.0
            remaining -= s
            f_req = acc_stuck(C, S[0], S[1], S[3], tau)[1]
            if abs(f_req) <= brk:
                S[4] = 0.0
                S[5] += 1
            else:
                S[4] = 1.0 if f_req > 0 else -1.0
                S[7] += 1
    return False


@jit
def integrate(C, S, tau, T):
    n = max(1, math.ceil(T / C[H_MAX] - 1e-9))
    h = T / n
    th, q, w, v, d = S[0], S[1], S[2], S[3], S[4]
    for _ in range(n):
        if d != 0.0:  # fast path: sliding with no event in this step
            x = rk4_slide(C, th, q, w, v, tau, d, h)
            if x[2] * d > 0.0:
                th, q, w, v = x
                continue
        S[0], S[1], S[2], S[3], S[4] = th, q, w, v, d
        if not hybrid_step(C, S, tau, h):
            return False
        th, q, w, v, d = S[0], S[1], S[2], S[3], S[4]
    S[0], S[1], S[2], S[3], S[4] = th, q, w, v, d
    S[8] += T
    return True


@jit
def advance(C, S, Q, tau, dt):
    """Plant.advance: clamp, (delay queue), integrate, check. Q = [head, tail, tau_applied,
    (time, torque) pairs...]. Returns a status code."""
    if not (math.isfinite(tau) and dt > 0 and math.isfinite(dt)):
        return BAD_TORQUE
    limit = C[LIMIT]
    tau = min(max(tau, -limit), limit)
    t_end = S[8] + dt
    if C[DELAY] <= 0.0:
        if not _integrate(C, S, tau, dt):
            return CHATTER
    else:
        tail = int(Q[1])
        Q[3 + 2 * tail] = S[8] + C[DELAY]
        Q[4 + 2 * tail] = tau
        Q[1] = tail + 1
        while True:
            while Q[0] < Q[1] and Q[3 + 2 * int(Q[0])] <= S[8] + 1e-12:
                Q[2] = Q[4 + 2 * int(Q[0])]
                Q[0] += 1
            nxt = Q[3 + 2 * int(Q[0])] if Q[0] < Q[1] else math.inf
            seg_end = min(nxt, t_end)
            if seg_end - S[8] > 1e-12:
                if not _integrate(C, S, Q[2], seg_end - S[8]):
                    return CHATTER
                S[8] = seg_end
            if seg_end >= t_end - 1e-12:
                break
    S[8] = t_end
    if not (math.isfinite(S[0]) and math.isfinite(S[1]) and math.isfinite(S[2])
            and math.isfinite(S[3])):
        return INVALID
    if abs(C[PHI_L] * (S[1] + C[TIP2] * S[9])) > C[TIP_LIMIT]:
        return INVALID
    return OK


@jit
def _integrate(C, S, tau, T):
    """Plant._integrate: the extended plant's integrator when it has backlash or a 2nd mode."""
    if C[XT] != 0.0:
        return ext_integrate(C, S, tau, T)
    return integrate(C, S, tau, T)


# -- backlash and a second mode (plant._ExtendedPlant) -------------------------------------
#
# The state x = (th, q, w, v, q2, v2, dl, wm) lives in S[0:4] and S[9:13]; the contact mode c
# in S[13] (+-1 pressing, 0 in the gap, LOCKED without backlash), the friction mode d of the
# motor side in S[14]; S[4] is the hub's mode as Plant reports it. Guards are numbered in the
# order _ExtendedPlant.guards lists them; events are the codes below.

LOCKED = 2.0
BREAKAWAY, STOP, CLOSE, SEPARATE, NONE = 0, 1, 2, 3, -1


@jit
def new_state(C, theta0):
    """The state vector of a plant at rest at theta0 (the motor mid-gap with backlash)."""
    S = np.zeros(N_STATE)
    S[0] = theta0
    S[13] = 0.0 if C[GAP] > 0.0 else LOCKED
    return S


@jit
def _x8(S):
    return (S[0], S[1], S[2], S[3], S[9], S[10], S[11], S[12])


@jit
def _set_x8(S, x):
    S[0], S[1], S[2], S[3], S[9], S[10], S[11], S[12] = x


@jit
def ext_external(C, th, q, dl):
    """(gravity torque on the hub, cogging torque on the motor, gravity on the q row)."""
    gh = gq = cg = 0.0
    if C[GP] != 0.0:
        s = math.sin(th)
        gh = C[GP] * (C[S0] * s + C[SPHI] * q * math.cos(th))
        gq = C[GP] * C[SPHI] * s
    if C[COG_A] != 0.0:
        cg = C[COG_A] * math.sin(C[COG_N] * (th + dl) + C[COG_PH])
    return gh, cg, gq


@jit
def ext_solve(C, m11, r1, r2, r3):
    Mtq, Mqq, Mtq2, M2_ = C[MTQ], C[MQQ], C[MTQ2], C[M2]
    a = (r1 - Mtq * r2 / Mqq - Mtq2 * r3 / M2_) / (m11 - Mtq ** 2 / Mqq - Mtq2 ** 2 / M2_)
    return a, (r2 - Mtq * a) / Mqq, (r3 - Mtq2 * a) / M2_


@jit
def ext_deriv(C, x, tau, c, d):
    th, q, w, v, q2, v2, dl, wm = x
    gh, cg, gq = ext_external(C, th, q, dl)
    r2 = -(C[CQ] * v + C[KQQ] * q) - gq
    r3 = -(C[C2] * v2 + C[K2] * q2)
    if c != 0.0:
        if d == 0.0:
            return (0.0, v, 0.0, r2 / C[MQQ], v2, r3 / C[M2], 0.0, 0.0)
        r1 = tau - C[BV] * w - C[CD] * d - gh - cg
        m11 = C[J]
    else:
        r1 = -gh
        m11 = C[JH]
    if C[LAG] != 0.0:
        m11 -= C[KC] * q * q
        r1 += 2.0 * C[KC] * q * v * w
    a, b, b2 = ext_solve(C, m11, r1, r2 - C[KC] * w * w * q, r3)
    if c != 0.0:
        return (w, v, a, b, v2, b2, 0.0, a)
    am = 0.0 if d == 0.0 else (tau - C[BV] * wm - C[CD] * d - cg) / C[JR]
    return (w, v, a, b, v2, b2, wm - w, am)


@jit
def ext_acc_one(C, th, q, w, v, q2, v2, tau, d, dl):
    r1 = tau - C[BV] * w - C[CD] * d
    r2 = -(C[CQ] * v + (C[KQQ] + C[KC] * w * w) * q)
    if C[EXT] != 0.0:
        gh, cg, gq = ext_external(C, th, q, dl)
        r1 -= gh + cg
        r2 -= gq
    r3 = -(C[C2] * v2 + C[K2] * q2)
    m11 = C[J]
    if C[LAG] != 0.0:
        m11 -= C[KC] * q * q
        r1 += 2.0 * C[KC] * q * v * w
    a = (r1 - C[A2] * r2 - C[A3] * r3) / (m11 - C[SCHUR])
    return a, (r2 - C[MTQ] * a) / C[MQQ], (r3 - C[MTQ2] * a) / C[M2]


@jit
def ext_acc_gap(C, th, q, w, v, q2, v2, tau, d, dl, wm):
    r1 = 0.0
    r2 = -(C[CQ] * v + (C[KQQ] + C[KC] * w * w) * q)
    cg = 0.0
    if C[EXT] != 0.0:
        gh, cg, gq = ext_external(C, th, q, dl)
        r1 = -gh
        r2 -= gq
    r3 = -(C[C2] * v2 + C[K2] * q2)
    am = 0.0 if d == 0.0 else (tau - C[BV] * wm - C[CD] * d - cg) / C[JR]
    m11 = C[JH]
    if C[LAG] != 0.0:
        m11 -= C[KC] * q * q
        r1 += 2.0 * C[KC] * q * v * w
    a = (r1 - C[A2] * r2 - C[A3] * r3) / (m11 - C[SCHUR])
    return a, (r2 - C[MTQ] * a) / C[MQQ], (r3 - C[MTQ2] * a) / C[M2], am


@jit
def ext_rk4_gap(C, x, tau, d, h):
    th, q, w, v, q2, v2, dl, wm = x
    hh = 0.5 * h
    A1, B1, C1, D1 = ext_acc_gap(C, th, q, w, v, q2, v2, tau, d, dl, wm)
    w2, v_2, u2, m2 = w + hh * A1, v + hh * B1, v2 + hh * C1, wm + hh * D1
    A2_, B2, C2_, D2 = ext_acc_gap(C, th + hh * w, q + hh * v, w2, v_2, q2 + hh * v2, u2, tau, d,
                                   dl + hh * (wm - w), m2)
    w3, v3, u3, m3 = w + hh * A2_, v + hh * B2, v2 + hh * C2_, wm + hh * D2
    A3_, B3, C3, D3 = ext_acc_gap(C, th + hh * w2, q + hh * v_2, w3, v3, q2 + hh * u2, u3, tau, d,
                                  dl + hh * (m2 - w2), m3)
    w4, v4, u4, m4 = w + h * A3_, v + h * B3, v2 + h * C3, wm + h * D3
    A4, B4, C4, D4 = ext_acc_gap(C, th + h * w3, q + h * v3, w4, v4, q2 + h * u3, u4, tau, d,
                                 dl + h * (m3 - w3), m4)
    h6 = h / 6.0
    return (th + h6 * (w + 2.0 * (w2 + w3) + w4), q + h6 * (v + 2.0 * (v_2 + v3) + v4),
            w + h6 * (A1 + 2.0 * (A2_ + A3_) + A4), v + h6 * (B1 + 2.0 * (B2 + B3) + B4),
            q2 + h6 * (v2 + 2.0 * (u2 + u3) + u4), v2 + h6 * (C1 + 2.0 * (C2_ + C3) + C4),
            dl + h6 * ((wm - w) + 2.0 * ((m2 - w2) + (m3 - w3)) + (m4 - w4)),
            wm + h6 * (D1 + 2.0 * (D2 + D3) + D4))


@jit
def ext_rk4_one(C, x, tau, d, h):
    th, q, w, v, q2, v2, dl, _ = x
    hh = 0.5 * h
    A1, B1, C1 = ext_acc_one(C, th, q, w, v, q2, v2, tau, d, dl)
    w2, v_2, u2 = w + hh * A1, v + hh * B1, v2 + hh * C1
    A2_, B2, C2_ = ext_acc_one(C, th + hh * w, q + hh * v, w2, v_2, q2 + hh * v2, u2, tau, d, dl)
    w3, v3, u3 = w + hh * A2_, v + hh * B2, v2 + hh * C2_
    A3_, B3, C3 = ext_acc_one(C, th + hh * w2, q + hh * v_2, w3, v3, q2 + hh * u2, u3, tau, d, dl)
    w4, v4, u4 = w + h * A3_, v + h * B3, v2 + h * C3
    A4, B4, C4 = ext_acc_one(C, th + h * w3, q + h * v3, w4, v4, q2 + h * u3, u4, tau, d, dl)
    h6 = h / 6.0
    wn = w + h6 * (A1 + 2.0 * (A2_ + A3_) + A4)
    return (th + h6 * (w + 2.0 * (w2 + w3) + w4), q + h6 * (v + 2.0 * (v_2 + v3) + v4),
            wn, v + h6 * (B1 + 2.0 * (B2 + B3) + B4),
            q2 + h6 * (v2 + 2.0 * (u2 + u3) + u4), v2 + h6 * (C1 + 2.0 * (C2_ + C3) + C4),
            dl, wn)


@jit
def _axpy8(x, a, k):
    return (x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2], x[3] + a * k[3],
            x[4] + a * k[4], x[5] + a * k[5], x[6] + a * k[6], x[7] + a * k[7])


@jit
def ext_rk4(C, x, tau, c, d, h):
    if c != 0.0 and d != 0.0:
        return ext_rk4_one(C, x, tau, d, h)
    if c == 0.0:
        return ext_rk4_gap(C, x, tau, d, h)
    k1 = ext_deriv(C, x, tau, c, d)
    k2 = ext_deriv(C, _axpy8(x, 0.5 * h, k1), tau, c, d)
    k3 = ext_deriv(C, _axpy8(x, 0.5 * h, k2), tau, c, d)
    k4 = ext_deriv(C, _axpy8(x, h, k3), tau, c, d)
    h6 = h / 6.0
    return (x[0] + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            x[1] + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            x[2] + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            x[3] + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
            x[4] + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
            x[5] + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
            x[6] + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
            x[7] + h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]))


@jit
def ext_holding(C, x, tau, c):
    """(friction torque that holds the stuck body, contact torque on the hub, N m)."""
    th, q, w, v, q2, v2, dl, wm = x
    gh, cg, gq = ext_external(C, th, q, dl)
    if c == 0.0:
        return tau - cg, 0.0
    link = (C[MTQ] * (-(C[CQ] * v + C[KQQ] * q) - gq) / C[MQQ]
            - C[MTQ2] * (C[C2] * v2 + C[K2] * q2) / C[M2])
    return tau - gh - cg - link, link + gh


@jit
def ext_contact_torque(C, x, tau, c, d):
    if d == 0.0:
        return ext_holding(C, x, tau, c)[1]
    th, q, w, v, q2, v2, dl, wm = x
    cg = ext_external(C, th, q, dl)[1] if C[COG_A] != 0.0 else 0.0
    a = ext_acc_one(C, th, q, w, v, q2, v2, tau, d, dl)[0]
    return tau - C[BV] * w - C[CD] * d - cg - C[JR] * a


@jit
def ext_guards(C, x, tau, c, d):
    """(g0, event0, g1, event1): each value stays > 0 until its event; event1 NONE if absent."""
    if d == 0.0:
        g0, e0 = C[BRK] - abs(ext_holding(C, x, tau, c)[0]), BREAKAWAY
    else:
        g0, e0 = d * (x[2] if c != 0.0 else x[7]), STOP
    g1, e1 = 0.0, NONE
    if c == 0.0:
        g1, e1 = C[GAP] - abs(x[6]), CLOSE
    elif c != LOCKED:
        g1, e1 = c * ext_contact_torque(C, x, tau, c, d), SEPARATE
    return g0, e0, g1, e1


@jit
def _guard(C, x, tau, c, d, i):
    g = ext_guards(C, x, tau, c, d)
    return g[0] if i == 0 else g[2]


@jit
def ext_locate(C, x0, tau, c, d, h, g_start, i, event):
    """_ExtendedPlant._locate: first s in [0, h] at which guard i reaches zero."""
    lo, glo = 0.0, g_start
    if glo <= 0.0:
        s = h
        found = False
        for _ in range(60):
            s *= 0.5
            gs = _guard(C, ext_rk4(C, x0, tau, c, d, s), tau, c, d, i)
            if gs > 0.0:
                lo, glo = s, gs
                found = True
                break
        if not found:
            return h if event == STOP else 0.0
    hi = h
    ghi = _guard(C, ext_rk4(C, x0, tau, c, d, h), tau, c, d, i)
    side = 0
    for _ in range(100):
        if hi - lo <= 1e-13:
            break
        s = hi - ghi * (hi - lo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        gs = _guard(C, ext_rk4(C, x0, tau, c, d, s), tau, c, d, i)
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


@jit
def ext_transition(C, S, ev, tau, start):
    """_ExtendedPlant._transition on S; False when nothing changes."""
    c, d = S[13], S[14]
    x = _x8(S)
    th, q, w, v, q2, v2, dl, wm = x
    if ev == BREAKAWAY:
        f = ext_holding(C, x, tau, c)[0]
        if start and abs(f) <= C[BRK]:
            return False
        S[14] = 1.0 if f > 0 else -1.0
        S[6] += 1
        return True
    if ev == STOP:
        if c != 0.0:
            x = (th, q, 0.0, v, q2, v2, dl, 0.0)
        else:
            x = (th, q, w, v, q2, v2, dl, 0.0)
        _set_x8(S, x)
        f = ext_holding(C, x, tau, c)[0]
        if abs(f) <= C[BRK]:
            S[14] = 0.0
            S[5] += 1
        else:
            S[14] = 1.0 if f > 0 else -1.0
            S[7] += 1
        return True
    if ev == SEPARATE:
        wm_new = w if d != 0.0 else 0.0
        xs = (th, q, w, v, q2, v2, c * C[GAP], wm_new)
        if start:
            k = ext_deriv(C, xs, tau, 0.0, d)
            if c * (k[7] - k[2]) >= 0.0:
                return False
        S[13] = 0.0
        _set_x8(S, xs)
        S[15] += 1
        return True
    # CLOSE
    side = 1.0 if dl > 0 else -1.0
    Je = C[JE] - (C[KC] * q * q if C[LAG] != 0.0 else 0.0)
    Jr = C[JR]
    w_new = (Jr * wm + Je * w) / (Jr + Je)
    dw = w_new - w
    x = (th, q, w_new, v - C[MTQ] / C[MQQ] * dw, q2, v2 - C[MTQ2] / C[M2] * dw, side * C[GAP],
         w_new)
    _set_x8(S, x)
    S[13] = side
    S[15] += 1
    if w_new != 0.0:
        S[14] = 1.0 if w_new > 0 else -1.0
    else:
        f = ext_holding(C, x, tau, side)[0]
        S[14] = 0.0 if abs(f) <= C[BRK] else (1.0 if f > 0 else -1.0)
    return True


@jit
def ext_step(C, S, tau, h):
    """_ExtendedPlant._step; False after 64 events in the step (chattering)."""
    remaining = h
    for _ in range(64):
        if remaining <= 1e-15:
            return True
        c, d = S[13], S[14]
        x = _x8(S)
        g00, e0, g01, e1 = ext_guards(C, x, tau, c, d)
        # force conditions act at once; kinematic ones sit at 0 right after their event
        now = NONE
        if g00 < 0.0 and (e0 == BREAKAWAY or e0 == SEPARATE):
            now = e0
        elif e1 != NONE and g01 < 0.0 and (e1 == BREAKAWAY or e1 == SEPARATE):
            now = e1
        if now != NONE and ext_transition(C, S, now, tau, True):
            continue
        x1 = ext_rk4(C, x, tau, c, d, remaining)
        g10, _, g11, _ = ext_guards(C, x1, tau, c, d)
        bad0 = g10 < 0.0 or (g10 == 0.0 and e0 != BREAKAWAY)
        bad1 = e1 != NONE and (g11 < 0.0 or (g11 == 0.0 and e1 != BREAKAWAY))
        if not (bad0 or bad1):
            _set_x8(S, x1)
            return True
        best_s, best_ev = math.inf, NONE
        if bad0:
            s = ext_locate(C, x, tau, c, d, remaining, g00, 0, e0)
            if s < best_s:
                best_s, best_ev = s, e0
        if bad1:
            s = ext_locate(C, x, tau, c, d, remaining, g01, 1, e1)
            if s < best_s:
                best_s, best_ev = s, e1
        if best_s > 0.0:
            _set_x8(S, ext_rk4(C, x, tau, c, d, best_s))
        remaining -= best_s
        ext_transition(C, S, best_ev, tau, False)
    return False


@jit
def ext_integrate(C, S, tau, T):
    """_ExtendedPlant.integrate: then the hub's mode as Plant reports it."""
    n = max(1, math.ceil(T / C[H_MAX] - 1e-9))
    h = T / n
    for _ in range(n):
        if not ext_step(C, S, tau, h):
            return False
    if S[13] != 0.0:
        S[4] = S[14]
    else:
        w = S[2]
        S[4] = 0.0 if w == 0.0 else (1.0 if w > 0 else -1.0)
    return True


# -- the closed loop (closed_loop.simulate_reference) -------------------------------------


@jit
def loop(C_array, cmd, noise, dist, theta0, dt, rows, counts, fail):
    C = as_tuple(C_array)
    n = cmd.size - 1
    S = new_state(C, theta0)
    n_adv = n * max(1, dist.shape[1])
    Q = np.zeros(3 + 2 * (n_adv + 1)) if C[DELAY] > 0.0 else np.zeros(3)
    phi_L, kp, kd, limit, res = C[PHI_L], C[KP], C[KD], C[LIMIT], C[RES]
    noisy = noise.shape[0] > 0
    sub = dist.shape[1]
    difference = C[DIFF] != 0.0
    prev = 0.0
    status = OK
    for k in range(n + 1):
        th, q, w, v = S[0], S[1], S[2], S[3]
        tip, tip_rate = phi_L * (q + C[TIP2] * S[9]), phi_L * (v + C[TIP2] * S[10])
        tm, wm, tipm = th, w, tip
        if noisy:
            tm = th + noise[k, 0]
            wm = w + noise[k, 1]
            tipm = tip + noise[k, 2]
        if res != 0.0:
            tm = math.floor(tm / res + 0.5) * res
        if difference:  # Sensor.measure: 0 at the first tick
            wm = 0.0 if k == 0 else (tm - prev) / dt
            prev = tm
        tau = kp * (cmd[k] - tm) - kd * wm
        tau = max(-limit, min(limit, tau))
        rows[0, k], rows[1, k], rows[2, k], rows[3, k] = th, w, q, v
        rows[4, k], rows[5, k], rows[6, k], rows[7, k] = tip, tip_rate, tau, tm
        rows[8, k], rows[9, k] = wm, tipm
        rows[10, k] = 1.0 if S[4] == 0.0 else 0.0
        if k < n:
            if dist.shape[0] == 0:
                status = advance(C, S, Q, tau, dt)
            else:
                for j in range(sub):
                    status = advance(C, S, Q, tau + dist[k, j], dt / sub)
                    if status != OK:
                        break
            if status != OK:
                break
    counts[0], counts[1], counts[2], counts[3] = int(S[5]), int(S[6]), int(S[7]), int(S[15])
    fail[0], fail[1], fail[2], fail[3], fail[4] = S[8], S[0], S[1], S[2], S[3]
    return status


@jit
def batch(Cb, cmd, dt, out, events, status, fail_tick):
    """simulate_batch's loop, member by member: no noise, exact theta_dot, quantised theta."""
    B, n1 = cmd.shape
    n = n1 - 1
    buf = np.zeros((6, n1))
    for i in range(B):
        C = as_tuple(Cb[i])
        S = np.zeros(N_STATE)
        Q = np.zeros(3 + 2 * (n + 1)) if C[DELAY] > 0.0 else np.zeros(3)
        phi_L, kp, kd, limit, res = C[PHI_L], C[KP], C[KD], C[LIMIT], C[RES]
        for k in range(n + 1):
            th_m = math.floor(S[0] / res + 0.5) * res if res != 0.0 else S[0]
            tau = kp * (cmd[i, k] - th_m) - kd * S[2]
            tau = min(max(tau, -limit), limit)
            buf[0, k], buf[1, k], buf[2, k] = S[0], S[2], S[1]
            buf[3, k], buf[4, k], buf[5, k] = S[3], phi_L * S[1], tau
            if k < n:
                st = advance(C, S, Q, tau, dt)
                if st != OK:
                    status[i] = st
                    fail_tick[i] = k + 1
                    break
        out[:, i, :] = buf  # one member's rows at once (scattered writes cost more)
        events[i] = int(S[5] + S[6] + S[7])


# -- the batch in pairs: two members advance side by side ------------------------------------
#
# One member's RK4 step is a chain of dependent operations (each stage waits for the previous
# one's reciprocal of the mass matrix determinant) the processor waits on. Stepping two members
# together, stage by stage, gives it independent work to overlap. Each member's arithmetic is
# the scalar kernel's, operation for operation, so the results are identical to :func:`batch`;
# a stuck member steps alone (the stuck hub's RK4 without event, or hybrid_step), and a member
# whose step has an event takes the scalar :func:`hybrid_step` for that step, as
# :func:`integrate` does.


@jit_inline
def rk4_slide2(C0, C1, th0, q0, w0, v0, tau0, d0, th1, q1, w1, v1, tau1, d1, h, general):
    """rk4_slide_g of two members, their stages interleaved."""
    hh = 0.5 * h
    g = general
    a1, b1 = acc_slide_g(C0, th0, q0, w0, v0, tau0, d0, g)
    e1, f1 = acc_slide_g(C1, th1, q1, w1, v1, tau1, d1, g)
    a2, b2 = acc_slide_g(C0, th0 + hh * w0, q0 + hh * v0, w0 + hh * a1, v0 + hh * b1, tau0, d0, g)
    e2, f2 = acc_slide_g(C1, th1 + hh * w1, q1 + hh * v1, w1 + hh * e1, v1 + hh * f1, tau1, d1, g)
    a3, b3 = acc_slide_g(C0, th0 + hh * (w0 + hh * a1), q0 + hh * (v0 + hh * b1), w0 + hh * a2,
                         v0 + hh * b2, tau0, d0, g)
    e3, f3 = acc_slide_g(C1, th1 + hh * (w1 + hh * e1), q1 + hh * (v1 + hh * f1), w1 + hh * e2,
                         v1 + hh * f2, tau1, d1, g)
    a4, b4 = acc_slide_g(C0, th0 + h * (w0 + hh * a2), q0 + h * (v0 + hh * b2), w0 + h * a3,
                         v0 + h * b3, tau0, d0, g)
    e4, f4 = acc_slide_g(C1, th1 + h * (w1 + hh * e2), q1 + h * (v1 + hh * f2), w1 + h * e3,
                         v1 + h * f3, tau1, d1, g)
    h6 = h / 6.0
    return ((th0 + h * (w0 + h6 * (a1 + a2 + a3)), q0 + h * (v0 + h6 * (b1 + b2 + b3)),
             w0 + h6 * (a1 + 2.0 * (a2 + a3) + a4), v0 + h6 * (b1 + 2.0 * (b2 + b3) + b4)),
            (th1 + h * (w1 + h6 * (e1 + e2 + e3)), q1 + h * (v1 + h6 * (f1 + f2 + f3)),
             w1 + h6 * (e1 + 2.0 * (e2 + e3) + e4), v1 + h6 * (f1 + 2.0 * (f2 + f3) + f4)))


@jit_inline
def _tau(C, th, w, cmd_k):
    """The servo's torque (quantised angle, exact rate) and the amplifier clamp."""
    res = C[RES]
    th_m = math.floor(th / res + 0.5) * res if res != 0.0 else th
    tau = C[KP] * (cmd_k - th_m) - C[KD] * w
    limit = C[LIMIT]
    return min(max(tau, -limit), limit)


@jit_inline
def _record(out, i, k, C, th, q, w, v, tau):
    out[0, i, k], out[1, i, k], out[2, i, k] = th, w, q
    out[3, i, k], out[4, i, k], out[5, i, k] = v, C[PHI_L] * q, tau


@jit
def _event_step(C, S, th, q, w, v, d, tau, h):
    """hybrid_step from a member's state in locals (its counts stay in S): (ok, th, q, w, v, d)."""
    S[0], S[1], S[2], S[3], S[4] = th, q, w, v, d
    ok = hybrid_step(C, S, tau, h)
    return ok, S[0], S[1], S[2], S[3], S[4]


@jit_inline
def _step(C, S, th, q, w, v, d, tau, h, general):
    """One step of integrate() for one member: the sliding fast path, hybrid_step's first
    test for a stuck hub (holds through the step), else hybrid_step. (ok, th, q, w, v, d)."""
    if d != 0.0:
        x = rk4_slide_g(C, th, q, w, v, tau, d, h, general)
        if x[2] * d > 0.0:
            return True, x[0], x[1], x[2], x[3], d
    else:
        brk = C[BRK]
        if abs(acc_stuck(C, th, q, v, tau)[1]) <= brk:
            q1, v1 = rk4_stuck(C, th, q, v, tau, h)
            if abs(acc_stuck(C, th, q1, v1, tau)[1]) <= brk:
                return True, th, q1, w, v1, d
    return _event_step(C, S, th, q, w, v, d, tau, h)


@jit_inline
def _invalid(C, th, q, w, v):
    """advance()'s check of the state after a servo period (no second mode in the batch)."""
    if not (math.isfinite(th) and math.isfinite(q) and math.isfinite(w) and math.isfinite(v)):
        return True
    return abs(C[PHI_L] * q) > C[TIP_LIMIT]


@jit
def batch_pairs(Cb, cmd, dt, out, events, status, fail_tick):
    """:func:`batch` two members at a time (no input delay: the batch never has one).

    The state lives in locals; S0, S1 hold the event counts and serve hybrid_step. When both
    members slide they take rk4_slide2 together; otherwise (one of them stuck) each takes its
    own :func:`_step`. A pair with neither gravity nor cogging (nor Stribeck friction, which
    the batch never has) runs a copy of the loop compiled without them.
    """
    B = cmd.shape[0]
    S0 = np.zeros(N_STATE)
    S1 = np.zeros(N_STATE)
    for i0 in range(0, B, 2):
        i1 = i0 + 1 if i0 + 1 < B else i0  # an odd last member runs twice, written once
        if (Cb[i0, EXT] == 0.0 and Cb[i1, EXT] == 0.0 and Cb[i0, ST_EX] == 0.0
                and Cb[i1, ST_EX] == 0.0):
            _pair(Cb, cmd, dt, out, events, status, fail_tick, i0, i1, S0, S1, False)
        else:
            _pair(Cb, cmd, dt, out, events, status, fail_tick, i0, i1, S0, S1, True)


@jit_inline
def _pair(Cb, cmd, dt, out, events, status, fail_tick, i0, i1, S0, S1, general):
    """Members i0 and i1 of :func:`batch_pairs` through the whole command."""
    n = cmd.shape[1] - 1
    nsub = max(1, math.ceil(dt / Cb[i0, H_MAX] - 1e-9))
    h = dt / nsub
    C0, C1 = as_tuple(Cb[i0]), as_tuple(Cb[i1])
    S0[:] = 0.0
    S1[:] = 0.0
    th0 = q0 = w0 = v0 = d0 = 0.0
    th1 = q1 = w1 = v1 = d1 = 0.0
    live0 = live1 = True
    for k in range(n + 1):
        tau0 = _tau(C0, th0, w0, cmd[i0, k])
        tau1 = _tau(C1, th1, w1, cmd[i1, k])
        if live0:
            _record(out, i0, k, C0, th0, q0, w0, v0, tau0)
        if live1:
            _record(out, i1, k, C1, th1, q1, w1, v1, tau1)
        if k == n:
            break
        if live0 and not math.isfinite(tau0):
            status[i0], fail_tick[i0], live0 = BAD_TORQUE, k + 1, False
        if live1 and not math.isfinite(tau1):
            status[i1], fail_tick[i1], live1 = BAD_TORQUE, k + 1, False
        if not (live0 or live1):
            break
        for _ in range(nsub):
            if d0 != 0.0 and d1 != 0.0:
                x0, x1 = rk4_slide2(C0, C1, th0, q0, w0, v0, tau0, d0,
                                    th1, q1, w1, v1, tau1, d1, h, general)
                ok0 = ok1 = True
                if x0[2] * d0 > 0.0:
                    th0, q0, w0, v0 = x0
                else:
                    ok0, th0, q0, w0, v0, d0 = _event_step(C0, S0, th0, q0, w0, v0, d0, tau0, h)
                if x1[2] * d1 > 0.0:
                    th1, q1, w1, v1 = x1
                else:
                    ok1, th1, q1, w1, v1, d1 = _event_step(C1, S1, th1, q1, w1, v1, d1, tau1, h)
            else:
                ok0, th0, q0, w0, v0, d0 = _step(C0, S0, th0, q0, w0, v0, d0, tau0, h, general)
                ok1, th1, q1, w1, v1, d1 = _step(C1, S1, th1, q1, w1, v1, d1, tau1, h, general)
            if live0 and not ok0:
                status[i0], fail_tick[i0], live0 = CHATTER, k + 1, False
            if live1 and not ok1:
                status[i1], fail_tick[i1], live1 = CHATTER, k + 1, False
        if live0 and _invalid(C0, th0, q0, w0, v0):
            status[i0], fail_tick[i0], live0 = INVALID, k + 1, False
        if live1 and _invalid(C1, th1, q1, w1, v1):
            status[i1], fail_tick[i1], live1 = INVALID, k + 1, False
        if not (live0 or live1):
            break
    events[i0] = int(S0[5] + S0[6] + S0[7])
    events[i1] = int(S1[5] + S1[6] + S1[7])

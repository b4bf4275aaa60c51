"""Lawson's exponential RK4 (integrating-factor RK4) for the hardware plant.

The stiff part of the plant is linear: the gear mesh (a few hundred rad/s), the higher modes and
the current loop. With y = [positions, velocities (, motor torque)] and A the linear part of the
current hybrid mode (mass matrix at q = 0, mesh spring and damper while in contact, modal
stiffness and damping, viscous friction, the current-loop lag), y' = A y + N(t, y) where
N = f - A y is everything else (centrifugal and foreshortening terms, gravity, cogging, ripple,
dry friction, the constant parts). Classical RK4 applied to v = exp(-A t) y gives, with
E = exp(A h / 2) (Lawson 1967)::

    n1 = N(y0)
    n2 = N(E y0 + h/2 E n1)
    n3 = N(E y0 + h/2 n2)
    n4 = N(E^2 y0 + h E n3)
    y1 = E^2 y0 + h/6 (E^2 n1 + 2 E (n2 + n3) + n4)

Fourth order for any A, exact for the linear part, so the step is limited by the slow nonlinear
terms only, not by the mesh frequency. N is evaluated with the same compiled accelerations as
the plain RK4 (f exact, A only a splitting), so both integrators converge to the same solution.
"""
from __future__ import annotations

import numpy as np

from .codegen import compile_lawson

SPLIT_DAMPING = 1.0  # 1/s, see LawsonStepper._build
PARTIAL_CACHE = 32   # exponentials of partial steps kept


class LawsonStepper:
    """exp-RK4 steps for one plant; matrices per hybrid mode (contact, stuck), cached by h."""

    def __init__(self, plant):
        self.p = plant
        self.m = 2 + plant.n
        self.lag = plant.amplifier.lag > 0.0
        self._A: dict = {}
        self._E: dict = {}
        self._partial: dict = {}
        self._compiled: dict = {}
        self.regular_h = 0.0  # the plant's full step length (compiled on first use)

    # -- the linear part --------------------------------------------------------------------
    def _build(self, contact: bool, stuck: bool):
        """(A, forcing columns G = [b_u, g_c, g_d], eigen-decomposition or None).

        The constant forcing of a hybrid mode is g = u b_u + c g_c + d g_d (motor torque
        command, mesh preload -k c b, Coulomb level -d Fc); it is integrated exactly through
        phi_1(A s) (a Lawson step alone is inaccurate for a large constant forcing).
        """
        p, m = self.p, self.m
        M0 = np.zeros((m, m))
        K0 = np.zeros((m, m))
        C0 = np.zeros((m, m))
        M0[1, 1] = p.Jh
        M0[1, 2:] = M0[2:, 1] = p._m
        M0[2:, 2:] = np.diag(p._M)
        K0[2:, 2:] = np.diag(p._K)
        C0[2:, 2:] = np.diag(p._C)
        e = np.zeros(m)      # where the motor torque acts
        f_c = np.zeros(m)    # mesh preload per unit c
        if p.rigid:
            C0[1, 1] = p.friction.viscous
            e[1] = 1.0
            free = list(range(2, m)) if stuck else [1] + list(range(2, m))
        else:
            M0[0, 0] = p.Jr
            C0[0, 0] = p.friction.viscous
            if contact:
                k, c = p.mesh.stiffness, p.mesh.damping
                K0[:2, :2] += [[k, -k], [-k, k]]
                C0[:2, :2] += [[c, -c], [-c, c]]
                kb = k * p.mesh.half_gap
                f_c[0], f_c[1] = kb, -kb
            e[0] = 1.0
            free = list(range(1, m)) if stuck else list(range(m))
        size = 2 * m + (1 if self.lag else 0)
        A = np.zeros((size, size))
        G = np.zeros((size, 3))
        A[:m, m:2 * m] = np.eye(m)
        rows = [m + i for i in free]
        Mi = np.linalg.inv(M0[np.ix_(free, free)])
        A[np.ix_(rows, range(m))] = -Mi @ K0[free, :]
        A[np.ix_(rows, range(m, 2 * m))] = -Mi @ C0[free, :]
        if self.lag:
            A[rows, 2 * m] = Mi @ e[free]
            A[2 * m, 2 * m] = -1.0 / p.amplifier.lag
            G[2 * m, 0] = 1.0 / p.amplifier.lag
        else:
            G[rows, 0] = Mi @ e[free]
        G[rows, 1] = Mi @ f_c[free]
        if not stuck:
            G[rows, 2] = -p.friction.coulomb * (Mi @ e[free])
        if p.rigid:  # the motor coordinate mirrors the hub
            A[m, :] = A[m + 1, :]
            G[m, :] = G[m + 1, :]
        if stuck:  # the friction body does not move
            body = 1 if p.rigid else 0
            A[body, :] = 0.0
            A[0, :] = 0.0
        lam, V = np.linalg.eig(A)
        if np.linalg.cond(V) > 1e8:
            # a free body without viscous friction (the hub in the gap, or bv = 0) makes A
            # defective; a splitting damping of 1/s on its velocity (given back in N = f - A y)
            # makes it diagonalisable without changing the solution
            for r in range(m, 2 * m):
                if not A[r].any() or A[r, r] == 0.0:
                    A[r, r] -= SPLIT_DAMPING
            lam, V = np.linalg.eig(A)
        eig = None
        if np.linalg.cond(V) < 1e8:
            Vi = np.linalg.inv(V)
            eig = (lam, V, Vi, Vi @ G)
        return A, G, eig

    def matrix(self, contact: bool, stuck: bool):
        key = (contact, stuck)
        out = self._A.get(key)
        if out is None:
            out = self._A[key] = self._build(contact, stuck)
        return out

    def _exps(self, contact: bool, stuck: bool, h: float):
        """E = exp(A h/2), E^2, their velocity columns, and phi-responses to G over h/2, h."""
        key = (contact, stuck, h)
        out = self._E.get(key) or self._partial.get(key)
        if out is None:
            A, G, eig = self.matrix(contact, stuck)
            hh = 0.5 * h
            if eig is not None:
                lam, V, Vi, ViG = eig
                z = lam * hh
                ez = np.exp(z)
                E = ((V * ez) @ Vi).real
                with np.errstate(divide="ignore", invalid="ignore"):
                    ph1 = np.where(np.abs(z) > 1e-8, (ez - 1.0) / lam, hh * (1.0 + 0.5 * z))
                    ph2 = np.where(np.abs(z) > 1e-8, (ez * ez - 1.0) / lam, h * (1.0 + z))
                P1 = (V @ (ph1[:, None] * ViG)).real
                P2 = (V @ (ph2[:, None] * ViG)).real
            else:  # defective A (no viscous friction): the block-matrix exponential
                from scipy.linalg import expm   # here: the default plant never needs scipy
                s = A.shape[0]
                B = np.zeros((s + 3, s + 3))
                B[:s, :s] = A
                B[:s, s:] = G
                X = expm(hh * B)
                E, P1 = X[:s, :s], X[:s, s:]
                P2 = P1 + E @ P1
            E2 = E @ E
            m = self.m
            out = (E, E2, np.ascontiguousarray(E[:, m:]), np.ascontiguousarray(E2[:, m:]),
                   np.ascontiguousarray(A[m:, :]), np.ascontiguousarray(G[m:, :]), P1, P2)
            if h != self.regular_h:
                if len(self._partial) >= PARTIAL_CACHE:
                    self._partial.clear()
                self._partial[key] = out
            else:
                self._E[key] = out
        return out

    # -- one step ---------------------------------------------------------------------------
    def step(self, x: tuple, i0: float, c: int, d: int, h: float) -> tuple:
        """The state after h seconds from x (motor torque i0 at the start; see plant.py).

        The regular step lengths run compiled straight-line code (codegen.generate_lawson);
        other lengths (partial steps of event location) the same formulas in numpy.
        """
        key = (c != 0, d == 0, h)
        fast = self._compiled.get(key)
        if fast is None and h == self.regular_h and len(self._compiled) < 16:
            fast = self._compiled[key] = compile_lawson(
                self._exps(*key), self.m, self.lag, self.p._acc, h)
        if fast is not None:
            return fast(x, i0, self.p.u, c, d, d if d in (1, -1) else 0)
        return self.step_numpy(x, i0, c, d, h)

    def step_numpy(self, x: tuple, i0: float, c: int, d: int, h: float) -> tuple:
        """The Lawson step in numpy (any h)."""
        p = self.p
        E, E2, El, E2l, Al, Gl, P1, P2 = self._exps(c != 0, d == 0, h)
        m2 = 2 * self.m
        acc = p._acc
        u = p.u
        dd = d if d in (1, -1) else 0
        w = np.array([u, float(c), float(dd)])
        gl = Gl @ w
        p1, p2 = P1 @ w, P2 @ w
        if self.lag:
            y0 = np.array(x + (i0,))

            def N(y):
                yl = y.tolist()
                r = np.empty(m2 // 2 + 1)
                r[:-1] = acc(*yl[:m2], yl[m2], c, d)
                r -= Al @ y + gl
                r[-1] = 0.0  # the current loop is linear: all of it is in A and G
                return r
        else:
            y0 = np.array(x)

            def N(y):
                return np.array(acc(*y.tolist(), u, c, d)) - Al @ y - gl
        hh = 0.5 * h
        mo = self.m
        n1 = N(y0)
        Ey = E @ y0 + p1
        n2 = N(Ey + hh * (El @ n1))
        y3 = Ey.copy()
        y3[mo:] += hh * n2
        n3 = N(y3)
        EEy = E2 @ y0 + p2
        n4 = N(EEy + h * (El @ n3))
        y1 = EEy + (h / 6.0) * (E2l @ n1 + 2.0 * (El @ (n2 + n3)))
        y1[mo:] += (h / 6.0) * n4
        return tuple(y1[:m2].tolist())

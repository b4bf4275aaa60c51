"""A global bound on robust slews: min over every 50 Hz command of the worst grid figure, as an LP.

The servo samples theta_c at its ticks and holds it (ZOH), so over [0, tf] every command the
plant can see is the n = tf * rate numbers c_0..c_{n-1}, then the target. On the linear design
model, eq. 3 with the constant mass matrix M(0) and no centrifugal stiffening, the loop is
linear except for Coulomb friction. While the hub slides forward friction is the constant
torque -cd, so from break-away to the first stop each plant's state at every RK4 point is an
affine function of the command: :class:`ForwardSlidingLoop` builds those maps, the plant's own
scheme (classical RK4, ``model.substeps`` steps per servo period, torque held), exactly.

:func:`certificate_lp` then bounds, by one linear programme (HiGHS), the best a command of the
class below can do on a grid of plants (frequency, Coulomb level, tip mass):

    t* = min over commands of max over plants p of max(residual_p / tip_target,
                                                      |final error_p| / error_target)

with the figures replaced by necessary conditions that are linear in the command (docstring of
:func:`certificate_lp`). t* > 1 is a certificate: no command of the class meets both targets
on that grid of the linear design model. t* <= 1 is not a design: the LP's command is played
on the stick-slip plant to see what it does there.

The class (every grid plant, the linear design model): the hub stays at rest until the
command first exceeds its stiction band cd / Kp, which happens at tick ``start`` for the
widest band on the grid; samples before lie in [-band_lo, band_max]; afterwards the command
stays above the widest band; from break-away to tf the hub slides forward (theta_dot >= 0 at
every RK4 point); after tf it slides forward to one stop within ``stop_window`` s and stays
there (no reversal, no second break-away), with |tau| <= the torque bound and the stage
accelerations below ``acc_bound``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from ..errors import OptimizationError
from ..model.flexible import FlexibleLinkModel
from ..params import Params


def _linear_matrices(m: FlexibleLinkModel) -> tuple[np.ndarray, np.ndarray]:
    """(A, b): x' = A x + b f for x = [theta, q, theta_dot, q_dot], f the net hub torque (N m).

    Eq. 3 about q = 0 with the mass matrix M(0) and without Kc: exact for ``form: paper`` with
    ``centrifugal_stiffening: false``; the Lagrangian form adds O(q^2) terms.
    """
    M = np.array([[m.J, m.Mtq], [m.Mtq, m.Mqq]])
    Minv = np.linalg.inv(M)
    A = np.zeros((4, 4))
    A[:2, 2:] = np.eye(2)
    A[2:, :2] = -Minv @ np.diag([0.0, m.Kqq])
    A[2:, 2:] = -Minv @ np.diag([m.bv, m.cq])
    b = np.zeros(4)
    b[2:] = Minv[:, 0]
    return A, b


def rk4_maps(A: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, g) of one classical RK4 step of x' = A x + b f with f held: x+ = R x + g f.

    R = I + Z + Z^2/2 + Z^3/6 + Z^4/24, g = h (I + Z/2 + Z^2/6 + Z^3/24) b, Z = h A: the RK4
    stages of a linear system with a constant input, multiplied out.
    """
    Z = h * A
    I = np.eye(A.shape[0])
    Z2 = Z @ Z
    Z3 = Z2 @ Z
    R = I + Z + Z2 / 2.0 + Z3 / 6.0 + Z3 @ Z / 24.0
    g = h * (I + Z / 2.0 + Z2 / 6.0 + Z3 / 24.0) @ b
    return R, g


@dataclass
class ForwardSlidingLoop:
    """Affine maps from the effective command to the states of P plants at every RK4 point.

    With the hub sliding forward friction is -cd, which is the servo seeing the command
    c_k - cd / Kp; a hub at rest from t = 0 until break-away is the same as that loop driven
    by c_k = cd / Kp until then. So plant p's state at RK4 point m (m = 0 .. ns (n + post),
    time m h) is ``E[p, m] @ c_p + f[p, m]`` for its effective command c_p (n,) (the target
    after tf), as long as it slides forward.

    Attributes
    ----------
    E : (P, M + 1, 4, n) ;  f : (P, M + 1, 4)
        States [theta, q, theta_dot, q_dot] at the RK4 points.
    tau_E, tau_f : (P, n + post, n), (P, n + post)
        The servo torque at each tick (the command's own sample c_k, not the effective one,
        enters through ``Kp``: add ``Kp c_k`` to ``-Kfb x`` where the plant is at rest).
    """

    params: list[Params]
    tf: float
    target: float
    post: float = 1.0
    E: np.ndarray = field(init=False, repr=False)
    f: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        p0 = self.params[0]
        self.rate = p0.servo.rate
        self.dt = 1.0 / self.rate
        self.ns = int(p0.model.substeps)
        self.h = self.dt / self.ns
        self.n = int(round(self.tf * self.rate))
        if abs(self.n * self.dt - self.tf) > 1e-9:
            raise OptimizationError(f"tf = {self.tf!r} s is not a whole number of servo periods")
        self.n_post = int(round(self.post * self.rate))
        self.kp, self.kd = p0.servo.kp, p0.servo.kd
        self.models = [FlexibleLinkModel.from_params(p) for p in self.params]
        self.cd = np.array([m.cd for m in self.models])
        self.phi_L = np.array([m.integrals.phi_L for m in self.models])
        self.clamped_frequency = np.array([m.clamped_frequency for m in self.models])
        self._build()

    def _build(self):
        P, n, ns = len(self.models), self.n, self.ns
        ticks = n + self.n_post
        Mpts = ticks * ns
        E = np.zeros((P, Mpts + 1, 4, n))
        f = np.zeros((P, Mpts + 1, 4))
        Kfb = np.array([self.kp, 0.0, self.kd, 0.0])
        self.A, self.bvec, self.R, self.g = [], [], [], []
        for i, m in enumerate(self.models):
            A, b = _linear_matrices(m)
            R, g = rk4_maps(A, b, self.h)
            self.A.append(A), self.bvec.append(b), self.R.append(R), self.g.append(g)
        R = np.array(self.R)          # (P, 4, 4)
        g = np.array(self.g)          # (P, 4)
        Zc = np.zeros((P, 4, n))      # d state / d c
        z0 = np.zeros((P, 4))         # constant part
        pt = 0
        for k in range(ticks):
            # net torque on the tick: Kp c_k - Kfb x_k - cd (c_k = target after tf)
            tc = -np.einsum("j,pjn->pn", Kfb, Zc)
            t0 = -z0 @ Kfb - self.cd
            if k < n:
                tc[:, k] += self.kp
            else:
                t0 = t0 + self.kp * self.target
            for _ in range(ns):
                Zc = np.einsum("pij,pjn->pin", R, Zc) + g[:, :, None] * tc[:, None, :]
                z0 = np.einsum("pij,pj->pi", R, z0) + g * t0[:, None]
                pt += 1
                E[:, pt], f[:, pt] = Zc, z0
        self.E, self.f = E, f

    def states(self, c: np.ndarray) -> np.ndarray:
        """States (P, M + 1, 4) at the RK4 points for effective commands c of shape (n,) or (P, n)."""
        c = np.asarray(c, dtype=float)
        if c.ndim == 1:
            return np.einsum("pmin,n->pmi", self.E, c) + self.f
        return np.einsum("pmin,pn->pmi", self.E, c) + self.f

    def tick(self, k: int) -> int:
        """Index of tick k among the RK4 points."""
        return k * self.ns


def effective_command(theta_c: np.ndarray, band: float) -> np.ndarray:
    """The command a forward-sliding loop sees for a hub at rest until break-away.

    Before the first sample above the stiction band ``band`` = cd / Kp (rad) the hub stays at
    rest, which the forward-sliding loop reproduces with c_k = band; from then on c_k is the
    command itself.
    """
    c = np.array(theta_c, dtype=float)
    above = np.flatnonzero(c > band)
    k0 = int(above[0]) if above.size else c.size
    c[:k0] = band
    return c


def linear_design_params(params: Params) -> Params:
    """The parameter set of the linear design model (eq. 3 with M(0), no centrifugal term)."""
    return params.replace({"model.form": "paper", "model.centrifugal_stiffening": False})


def grid_params(params: Params, frequency_errors, coulomb_errors, tip_mass_errors):
    """(list of Params, list of (frequency, coulomb, tip-mass) errors) of the product grid.

    The frequency error e scales the link stiffness by (1 + e)^2 (clamped frequency by 1 + e),
    as in :mod:`.insensitivity`; Coulomb level and tip mass by (1 + e).
    """
    base = linear_design_params(params)
    out, errors = [], []
    for c in coulomb_errors:
        for mt in tip_mass_errors:
            for fe in frequency_errors:
                out.append(base.replace({
                    "link.stiffness_scale": base.link.stiffness_scale * (1.0 + fe) ** 2,
                    "actuator.coulomb": base.actuator.coulomb * (1.0 + c),
                    "link.tip_mass": base.link.tip_mass * (1.0 + mt)}))
                errors.append((float(fe), float(c), float(mt)))
    return out, errors


def friction_tip_gains(loop: ForwardSlidingLoop, ticks: int, resolution: int = 64) -> np.ndarray:
    """G[p, i] = int |g_pi(s)| ds: tip at tick n + i per unit friction torque after tf, m / (N m s)^0.

    After tf the command is constant and the linear loop is driven by the friction torque
    F(t), |F| <= cd whatever the hub does (sliding: cd; at rest: the holding torque, within
    the breakaway level cd). g_pi(s) is the tip at tick n + i for a unit torque impulse at
    tf + s (exact exponentials between ticks, the ZOH servo at the ticks), so the friction
    moves that tip by at most cd G[p, i] from the frictionless response. The integral is a
    midpoint sum with ``resolution`` points per servo period.
    """
    dt = loop.dt
    P = len(loop.models)
    Kfb = np.array([loop.kp, 0.0, loop.kd, 0.0])
    out = np.zeros((P, ticks + 1))
    sig = (np.arange(resolution) + 0.5) / resolution * dt
    for p in range(P):
        A, b = loop.A[p], loop.bvec[p]
        E = expm(np.block([[A, b[:, None]], [np.zeros((1, 5))]]) * dt)
        Ad, Bd = E[:4, :4], E[:4, 4]   # ZOH: the hub angle is a free integrator (A singular)
        Acl = Ad - np.outer(Bd, Kfb)
        # state at the end of the tick an impulse at offset sigma lands in
        kicks = np.array([expm(A * (dt - s)) @ b for s in sig])    # (res, 4)
        # accumulate: G[i] = sum_j int over tick j of |tip of Acl^(i-1-j) kick(sigma)|
        pw = [np.eye(4)]
        for _ in range(ticks):
            pw.append(Acl @ pw[-1])
        tip_rows = np.array([loop.phi_L[p] * pw_i[1] for pw_i in pw])   # (ticks + 1, 4)
        resp = np.abs(tip_rows @ kicks.T) * (dt / resolution)          # (ticks + 1, res)
        per_tick = resp.sum(axis=1)                                     # lag l = i - 1 - j
        for i in range(1, ticks + 1):
            out[p, i] = per_tick[:i].sum()
    return out


def _acc_bound(models, torque_bound: float, tip_cap: float) -> float:
    """Bound on |theta''| near a stop: |tau| <= torque_bound, |tip| <= tip_cap,
    |tip rate| <= 2 omega tip_cap, |theta_dot| <= 0.1 rad/s (rad/s^2)."""
    out = 0.0
    for m in models:
        q = tip_cap / m.integrals.phi_L
        v = 2.0 * m.clamped_frequency * q
        det = m.J * m.Mqq - m.Mtq ** 2
        a = (m.Mqq * (torque_bound + m.cd + 0.1 * m.bv) + abs(m.Mtq) * (m.cq * v + m.Kqq * q)) / det
        out = max(out, a)
    return out


TIP_TARGET_M = 1.5e-3               # issue 16 (b): residual tip over the whole grid
ERROR_TARGET_RAD = math.radians(0.1)  # issue 16 (c): final error everywhere on the grid


@dataclass
class CertificateResult:
    """The LP's optimum and the command that attains it.

    ``bound`` is t*: no command of the class keeps every plant's necessary conditions within
    t times the targets for t < bound (on the linear design model, on that grid).
    """

    bound: float
    theta_c: np.ndarray            # (n,) the LP's command samples (then the target)
    status: str
    targets: tuple[str, ...]
    start: int
    plants: int
    rows: int
    columns: int
    solve_time_s: float
    acc_bound: float
    worst: dict = field(default_factory=dict)


def certificate_lp(params: Params, tf: float = 2.0, target: float = math.pi / 2,
                   torque_bound: float = 0.25, *, frequency_errors=(0.0,),
                   coulomb_errors=(0.0,), tip_mass_errors=(0.0,),
                   targets: tuple[str, ...] = ("residual", "error"), start: int = 0,
                   tip_target: float = TIP_TARGET_M, error_target: float = ERROR_TARGET_RAD,
                   residual_ticks: int = 25, stop_window: float = 1.0,
                   tip_cap: float = 0.02, slide_check: str = "substeps",
                   nominal_index: int | None = None) -> CertificateResult:
    """min t over commands of the class (module docstring) s.t. every plant's necessary
    conditions hold within t times the targets. One LP (HiGHS).

    Necessary conditions (every plant p of the grid, linear in the command):

    * residual (``'residual'`` in targets): the residual tip is the max |tip| over the ticks
      of [tf, tf + 4 s]. After tf the loop is linear but for friction F(t), |F| <= cd, so for
      each of the first ``residual_ticks`` ticks i after tf
      |tip_free_i(x_tf)| <= t tip_target + cd G_i (:func:`friction_tip_gains`), whatever the
      hub does after tf (reversals and sticking included).
    * final error (``'error'``): the hub slides forward to one stop within ``stop_window`` and
      stays there, so it ends at theta_inf >= theta(tf), and the travel theta_inf - theta(tf)
      is at most sum_i max(dtheta_i, 0) over the forward loop's RK4 steps after tf plus the
      last partial step, <= h max_i max(w_i, 0) + h^2 A / 2 (A = stage-acceleration bound of
      :func:`_acc_bound`). Hence theta(tf) - target <= t error_target and
      target - theta(tf) - travel bound <= t error_target.
    * the class: theta_dot >= 0 at every RK4 point (``slide_check='substeps'``) or tick
      (``'ticks'``, a relaxation) from 0 to tf and at the points after tf the error bound uses;
      the start as in the module docstring (tick ``start``); |tau_k| <= torque_bound on the
      nominal plant at the ticks of [0, tf).

    Dropping conditions or plants only lowers t*, so every subset of the grid gives a valid
    (weaker) bound.
    """
    plist, errs = grid_params(params, frequency_errors, coulomb_errors, tip_mass_errors)
    post = stop_window if "error" in targets else 0.0
    loop = ForwardSlidingLoop(plist, tf, target, post=max(post, 1.0 / params.servo.rate))
    P, n, ns, h = len(plist), loop.n, loop.ns, loop.h
    kp = loop.kp
    if not 0 <= start < n:
        raise OptimizationError(f"start = {start}: must be a tick in [0, {n})")
    bands = loop.cd / kp
    levels = sorted(set(np.round(bands, 15)))
    d_lo, d_max = levels[0], levels[-1]
    level_of = [levels.index(round(b, 15)) for b in bands]
    L = len(levels)
    # variables: theta_c (n), s[j, k] for k < start (L * start), t
    nv = n + L * start + 1
    it = nv - 1

    def sel(j):
        """(n, nv): effective command of cd level j from the variables."""
        S = np.zeros((n, nv))
        for k in range(n):
            if k < start:
                S[k, n + j * start + k] = 1.0
            else:
                S[k, k] = 1.0
        return S

    sels = [sel(j) for j in range(L)]
    rows, rhs = [], []
    extra_cols = []   # (block of rows, block of extra-variable columns) for the travel slacks

    def add(Arows, b):
        rows.append(np.atleast_2d(Arows))
        rhs.append(np.atleast_1d(b))

    if nominal_index is None:
        nominal_index = int(np.argmin([abs(a) + abs(b) + abs(c) for a, b, c in errs]))
    Kfb = np.array([kp, 0.0, loop.kd, 0.0])
    # torque on the nominal plant, ticks 0..n-1: Kp theta_c_k - Kfb x_k
    p0 = nominal_index
    Sp = sels[level_of[p0]]
    Xk = loop.E[p0, ::ns][:n]                       # (n, 4, n)
    T = -np.einsum("j,kjn->kn", Kfb, Xk) @ Sp
    T[np.arange(n), np.arange(n)] += kp
    t0 = -loop.f[p0, ::ns][:n] @ Kfb
    add(T, torque_bound - t0)
    add(-T, torque_bound + t0)
    # the start: samples before tick `start` in [-d_lo, d_max], s between max(theta_c, d_j)
    # and its chord; theta_c >= d_max from tick `start` on
    for k in range(n):
        if k < start:
            e = np.zeros(nv); e[k] = 1.0
            add(e, d_max); add(-e, d_lo)
            for j, dj in enumerate(levels):
                sjk = n + j * start + k
                a = np.zeros(nv); a[k] = 1.0; a[sjk] = -1.0
                add(a, 0.0)                                     # s >= theta_c
                a = np.zeros(nv); a[sjk] = -1.0
                add(a, -dj)                                     # s >= d_j
                slope = (d_max - dj) / (d_max + d_lo)
                a = np.zeros(nv); a[sjk] = 1.0; a[k] = -slope
                add(a, dj + slope * d_lo)                       # s <= chord
        else:
            e = np.zeros(nv); e[k] = -1.0
            add(e, -d_max)
    # forward sliding up to tf
    pts = np.arange(1, n * ns + 1) if slide_check == "substeps" else np.arange(ns, n * ns + 1, ns)
    for p in range(P):
        S = sels[level_of[p]]
        add(-(loop.E[p, pts, 2] @ S), loop.f[p, pts, 2])
    m_tf = n * ns
    eye_target = np.array([target, 0.0, 0.0, 0.0])
    A_bound = _acc_bound(loop.models, torque_bound, tip_cap)
    G = friction_tip_gains(loop, residual_ticks) if "residual" in targets else None
    n_travel = int(round(stop_window / h)) if "error" in targets else 0
    for p in range(P):
        S = sels[level_of[p]]
        Ex, fx = loop.E[p, m_tf] @ S, loop.f[p, m_tf]          # x_tf = Ex v + fx
        if "residual" in targets:
            E5 = expm(np.block([[loop.A[p], loop.bvec[p][:, None]], [np.zeros((1, 5))]])
                      * loop.dt)
            Acl = E5[:4, :4] - np.outer(E5[:4, 4], Kfb)
            M = np.eye(4)
            for i in range(residual_ticks + 1):
                row = loop.phi_L[p] * M[1]                      # tip_i = row . (x_tf - target)
                a = row @ Ex
                c0 = row @ (fx - eye_target)
                slack = loop.cd[p] * G[p, i]
                for sg in (1.0, -1.0):
                    r = sg * a.copy(); r[it] -= tip_target
                    add(r, slack - sg * c0)
                M = Acl @ M
        if "terminal" in targets or "amplitude" in targets:
            # clamped-mode amplitude at tf in a 16-gon around the circle (outer: a relaxation)
            # and |theta(tf) - target|, both within t times the targets
            w = loop.clamped_frequency[p]
            for ang in np.arange(16) * math.pi / 16:
                row = loop.phi_L[p] * (math.cos(ang) * np.eye(4)[1] + math.sin(ang) / w * np.eye(4)[3])
                a, c0 = row @ Ex, row @ fx
                for sg in (1.0, -1.0):
                    r = sg * a.copy(); r[it] -= tip_target
                    add(r, -sg * c0)
        if "terminal" in targets or "hub_error" in targets:
            for sg in (1.0, -1.0):
                r = sg * Ex[0].copy(); r[it] -= error_target
                add(r, sg * (target - fx[0]))
        if "stop" in targets:
            # hub at rest at tf on every plant
            add(Ex[2], -fx[2]); add(-Ex[2], fx[2])
        if "error" in targets:
            # the hub ends at theta_inf >= theta(tf): theta(tf) - target <= t eps
            r = Ex[0].copy(); r[it] -= error_target
            add(r, target - fx[0])
            # theta_inf - theta(tf) <= sup of the forward loop's theta over [tf, tf + W] minus
            # theta(tf) <= max_i theta_i - theta(tf) + h^2 A' / 8 (samples h apart, |theta''|
            # <= A' = 1.2 A on the RK4 polynomials), so target - theta(tf) - m_p <= t eps + that
            idx = np.arange(m_tf + 1, m_tf + n_travel + 1)
            Eth = loop.E[p, idx, 0] @ S - Ex[0]
            fth = loop.f[p, idx, 0] - fx[0]
            extra_cols.append((Ex[0], fx[0], Eth, fth))
    A_dense = np.vstack(rows)
    b_dense = np.concatenate(rhs)
    from scipy import sparse
    from scipy.optimize import linprog
    nrow0 = A_dense.shape[0]
    n_extra = len(extra_cols)
    blocks = [sparse.hstack([sparse.csr_matrix(A_dense), sparse.csr_matrix((nrow0, n_extra))])]
    b_all = [b_dense]
    slack = h * h * 1.2 * A_bound / 8.0
    for col, (ex0, fx0, Eth, fth) in enumerate(extra_cols):
        K = Eth.shape[0]
        # m_p >= theta_i - theta(tf):  Eth v - m_p <= -fth
        blocks.append(sparse.hstack([sparse.csr_matrix(Eth), sparse.csr_matrix(
            (np.full(K, -1.0), (np.arange(K), np.full(K, col))), shape=(K, n_extra))]))
        b_all.append(-fth)
        # target - theta(tf) - m_p - t eps <= slack
        r = -ex0.copy(); r[it] -= error_target
        ext = np.zeros(n_extra); ext[col] = -1.0
        blocks.append(sparse.hstack([sparse.csr_matrix(r), sparse.csr_matrix(ext)]))
        b_all.append(np.array([slack - target + fx0]))
    A_ub = sparse.vstack(blocks).tocsr()
    b_ub = np.concatenate(b_all)
    cost = np.zeros(nv + n_extra); cost[it] = 1.0
    bounds = [(None, None)] * (nv - 1) + [(0, None)] + [(0, None)] * n_extra
    import time
    t_start = time.perf_counter()
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
    wall = time.perf_counter() - t_start
    theta_c = res.x[:n] if res.x is not None else np.full(n, np.nan)
    return CertificateResult(bound=float(res.fun) if res.status == 0 else math.inf,
                             theta_c=theta_c, status=res.message, targets=tuple(targets),
                             start=start, plants=P, rows=A_ub.shape[0],
                             columns=A_ub.shape[1], solve_time_s=wall, acc_bound=A_bound)


@dataclass
class StopResult:
    """The mixed-integer bound: the best worst final error with each plant's stop chosen."""

    bound: float                   # t*: min over the class of max_p |final error_p| / eps
    theta_c: np.ndarray
    stop_times_s: list             # each plant's stop (s after tf) in the optimum
    status: str
    plants: int
    binaries: int
    solve_time_s: float
    mip_gap: float


def stop_milp(params: Params, tf: float = 2.0, target: float = math.pi / 2,
              torque_bound: float = 0.25, *, frequency_errors=(0.0,), coulomb_errors=(0.0,),
              tip_mass_errors=(0.0,), start: int = 0, error_target: float = ERROR_TARGET_RAD,
              stop_window: float = 1.0, tip_cap: float = 0.02,
              time_limit: float = 300.0) -> StopResult:
    """min t s.t. every plant's hub ends within t * error_target of the target, as a MILP.

    The class: as :func:`certificate_lp`'s (the same start, |tau| <= torque_bound on the
    nominal plant over [0, tf), theta_dot >= 0 at every RK4 point up to tf), and after tf
    each plant's hub slides forward to one stop within ``stop_window`` s and stays there.
    Binary z_pi = 1 says plant p stops in RK4 step i after tf: theta_dot >= 0 at every point
    up to i, theta_dot <= 0 at point i + 1 (the plant cuts the step at the crossing), and the
    final angle lies in [theta_i, theta_i + h max(theta_dot_i, 0) + h^2 A / 2] (the RK4
    partial step to the stop). The forward loop is exact up to the stop, so this is the
    exact set of final angles of the class up to that last partial step. Big-M bounds:
    |theta_dot| <= 20 rad/s, |theta - target| <= 2 rad on the forward loop.
    """
    from scipy import sparse
    from scipy.optimize import LinearConstraint, milp

    plist, errs = grid_params(params, frequency_errors, coulomb_errors, tip_mass_errors)
    loop = ForwardSlidingLoop(plist, tf, target, post=stop_window + 2.0 / params.servo.rate)
    P, n, ns, h = len(plist), loop.n, loop.ns, loop.h
    kp = loop.kp
    bands = loop.cd / kp
    levels = sorted(set(np.round(bands, 15)))
    d_lo, d_max = levels[0], levels[-1]
    level_of = [levels.index(round(b, 15)) for b in bands]
    L = len(levels)
    nI = int(round(stop_window / h))          # stop steps i = 0..nI-1 after tf
    nv_c = n + L * start                      # command and start variables
    # columns: [command (nv_c), t, Theta_p (P), z_pi (P * nI)]
    it = nv_c
    iTh = nv_c + 1
    iz = iTh + P
    nv = iz + P * nI
    rows, lo_b, hi_b = [], [], []

    def add(row, lo, hi):
        row = row if sparse.issparse(row) else sparse.csr_matrix(np.atleast_2d(row))
        rows.append(row)
        k = row.shape[0]
        lo_b.append(np.broadcast_to(np.asarray(lo, float), (k,)).copy())
        hi_b.append(np.broadcast_to(np.asarray(hi, float), (k,)).copy())

    def pad(dense_rows):
        """Rows over the command block, zero elsewhere."""
        d = np.atleast_2d(dense_rows)
        return sparse.hstack([sparse.csr_matrix(d), sparse.csr_matrix((d.shape[0], nv - nv_c))])

    def sel(j):
        S = np.zeros((n, nv_c))
        for k in range(n):
            S[k, n + j * start + k if k < start else k] = 1.0
        return S

    sels = [sel(j) for j in range(L)]
    inf = np.inf
    p0 = int(np.argmin([abs(a) + abs(b) + abs(c) for a, b, c in errs]))
    Kfb = np.array([kp, 0.0, loop.kd, 0.0])
    Xk = loop.E[p0, ::ns][:n]
    T = -np.einsum("j,kjn->kn", Kfb, Xk) @ sels[level_of[p0]]
    T[np.arange(n), np.arange(n)] += kp
    t0 = -loop.f[p0, ::ns][:n] @ Kfb
    add(pad(T), -torque_bound - t0, torque_bound - t0)
    for k in range(n):
        if k < start:
            e = np.zeros(nv_c); e[k] = 1.0
            add(pad(e), -d_lo, d_max)
            for j, dj in enumerate(levels):
                sjk = n + j * start + k
                a = np.zeros(nv_c); a[sjk] = 1.0; a[k] = -1.0
                add(pad(a), 0.0, inf)
                a = np.zeros(nv_c); a[sjk] = 1.0
                add(pad(a), dj, inf)
                slope = (d_max - dj) / (d_max + d_lo)
                a = np.zeros(nv_c); a[sjk] = 1.0; a[k] = -slope
                add(pad(a), -inf, dj + slope * d_lo)
        else:
            e = np.zeros(nv_c); e[k] = 1.0
            add(pad(e), d_max, inf)
    m_tf = n * ns
    A_bound = _acc_bound(loop.models, torque_bound, tip_cap)
    Mw, Mth = 20.0, 2.0
    for p in range(P):
        S = sels[level_of[p]]
        add(pad(loop.E[p, 1:m_tf + 1, 2] @ S), -loop.f[p, 1:m_tf + 1, 2], inf)
        zc = iz + p * nI + np.arange(nI)
        r = np.zeros(nv); r[zc] = 1.0
        add(r, 1.0, 1.0)                                        # one stop
        for i in range(nI):
            m = m_tf + i                                        # the stop step starts at m
            # theta_dot >= 0 at point m unless stopped in an earlier step: w_m + Mw sum_{i'<i} z >= 0
            r = np.zeros(nv); r[:nv_c] = loop.E[p, m, 2] @ S; r[zc[:i]] = Mw
            add(r, -loop.f[p, m, 2], inf)
            # z_pi = 1: theta_dot <= 0 at point m + 1
            r = np.zeros(nv); r[:nv_c] = loop.E[p, m + 1, 2] @ S; r[zc[i]] = Mw
            add(r, -inf, Mw - loop.f[p, m + 1, 2])
            # z_pi = 1: theta_m <= Theta_p <= theta_m + h w_m + h^2 A / 2
            r = np.zeros(nv); r[iTh + p] = 1.0; r[:nv_c] = -(loop.E[p, m, 0] @ S); r[zc[i]] = -Mth
            add(r, loop.f[p, m, 0] - Mth, inf)
            r = np.zeros(nv); r[iTh + p] = 1.0
            r[:nv_c] = -(loop.E[p, m, 0] + h * loop.E[p, m, 2]) @ S; r[zc[i]] = Mth
            add(r, -inf, loop.f[p, m, 0] + h * loop.f[p, m, 2] + 0.5 * h * h * A_bound + Mth)
        # |target - Theta_p| <= t eps
        r = np.zeros(nv); r[iTh + p] = 1.0; r[it] = error_target
        add(r, target, inf)
        r = np.zeros(nv); r[iTh + p] = 1.0; r[it] = -error_target
        add(r, -inf, target)
    A = sparse.vstack(rows).tocsr()
    cons = LinearConstraint(A, np.concatenate(lo_b), np.concatenate(hi_b))
    c = np.zeros(nv); c[it] = 1.0
    integrality = np.zeros(nv); integrality[iz:] = 1
    lb = np.full(nv, -inf); ub = np.full(nv, inf)
    lb[it] = 0.0
    lb[iz:], ub[iz:] = 0.0, 1.0
    from scipy.optimize import Bounds
    import time
    t_start = time.perf_counter()
    res = milp(c, constraints=cons, integrality=integrality, bounds=Bounds(lb, ub),
               options={"time_limit": time_limit, "disp": False})
    wall = time.perf_counter() - t_start
    x = res.x
    stops = []
    if x is not None:
        for p in range(P):
            z = x[iz + p * nI: iz + (p + 1) * nI]
            stops.append(float(np.argmax(z) * h))
    gap = float(getattr(res, "mip_gap", float("nan")) or 0.0)
    bound = float(res.fun) if x is not None else math.inf
    dual = getattr(res, "mip_dual_bound", None)
    return StopResult(bound=bound if res.status == 0 else (float(dual) if dual is not None
                                                           else bound),
                      theta_c=x[:n] if x is not None else np.full(n, np.nan), stop_times_s=stops,
                      status=res.message, plants=P, binaries=P * nI, solve_time_s=wall,
                      mip_gap=gap)

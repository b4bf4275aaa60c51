"""A global bound on robust slews: min over every 50 Hz command of the worst grid figure, as an LP.

The servo samples theta_c at its ticks and holds it (ZOH), so over [0, tf] every command the
plant can see is the n = tf * rate numbers c_0..c_{n-1}, then the target. On the linear design
model, eq. 3 with the constant mass matrix M(0) and no centrifugal stiffening, the loop is
linear except for Coulomb friction. While the hub slides forward friction is the constant
torque -cd, so from break-away to the first stop each plant's state at every RK4 point is an
affine function of the command: :class:`ForwardSlidingLoop` builds those maps, the plant's own
scheme (classical RK4, ``model.substeps`` steps per servo period, torque held), exactly.

:func:`certificate_lp` (a linear programme) and :func:`stop_milp` (a mixed-integer one, for
hubs that stop at times of their own after tf), both solved by HiGHS, then bound the best a
command of the class below can do on a grid of plants (frequency, Coulomb level, tip mass):

    t* = min over commands of max over plants p of figure_p / target

with each figure a necessary condition linear in the command (their docstrings). t* > 1 is a
certificate: no command of the class meets that target on those plants of the linear design
model. Dropping plants or conditions only lowers t*, so a subset of the grid is a valid bound.

The class (every plant considered): the command first exceeds the widest stiction band at
tick ``start`` (callers minimise over it), lies in [-band_lo, band_max] before and stays above
the widest band after; each hub stays at rest until the command leaves its own band cd / Kp
and slides forward (theta_dot >= 0 at every RK4 point) from then to tf; |tau| <= the torque
bound on the nominal plant over [0, tf). Before ``start`` the effective command of each band
is only known to lie between max(c_k, band) and its chord (a relaxation). docs/optimization.md
states what the bounds prove and what they do not.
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
        """States (P, M + 1, 4) at the RK4 points for effective commands c, (n,) or (P, n)."""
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
    """G[p, i] = int |g_pi(s)| ds (m per N m): how far friction can move the tip at tick n + i.

    After tf the command is constant and the linear loop is driven by the friction torque
    F(t), |F| <= cd whatever the hub does (sliding: cd; at rest: the holding torque, within
    the breakaway level cd). g_pi(s) is the tip at tick n + i for a unit torque impulse at
    tf + s (exact exponentials between ticks, the ZOH servo at the ticks), so friction moves
    that tip by at most cd G[p, i] from the frictionless response. Midpoint sum with
    ``resolution`` points per servo period.
    """
    dt = loop.dt
    Kfb = np.array([loop.kp, 0.0, loop.kd, 0.0])
    out = np.zeros((len(loop.models), ticks + 1))
    sig = (np.arange(resolution) + 0.5) / resolution * dt
    for p in range(len(loop.models)):
        A, b = loop.A[p], loop.bvec[p]
        Acl = _sampled_loop(A, b, Kfb, dt)
        kicks = np.array([expm(A * (dt - s)) @ b for s in sig]).T   # (4, res): at the next tick
        M = np.eye(4)
        per_lag = np.zeros(ticks)
        for lag in range(ticks):
            per_lag[lag] = np.sum(np.abs(loop.phi_L[p] * (M[1] @ kicks))) * dt / resolution
            M = Acl @ M
        out[p, 1:] = np.cumsum(per_lag)
    return out


def _sampled_loop(A: np.ndarray, b: np.ndarray, Kfb: np.ndarray, dt: float) -> np.ndarray:
    """The frictionless ZOH PD loop over one servo period (exact exponentials), error states."""
    E = expm(np.block([[A, b[:, None]], [np.zeros((1, 5))]]) * dt)
    return E[:4, :4] - np.outer(E[:4, 4], Kfb)


def acceleration_bound(models, torque_bound: float, tip_cap: float) -> float:
    """A bound on |theta''| of the forward loop near a stop (rad/s^2), for the class's
    |tau| <= torque_bound, |tip| <= tip_cap, |tip rate| <= 2 omega tip_cap and
    |theta_dot| <= 0.1 rad/s."""
    out = 0.0
    for m in models:
        q = tip_cap / m.integrals.phi_L
        v = 2.0 * m.clamped_frequency * q
        det = m.J * m.Mqq - m.Mtq ** 2
        a = (m.Mqq * (torque_bound + m.cd + 0.1 * m.bv) + abs(m.Mtq) * (m.cq * v + m.Kqq * q)) / det
        out = max(out, a)
    return out


TIP_TARGET_M = 1.5e-3                 # issue 16 (b): residual tip over the whole grid
ERROR_TARGET_RAD = math.radians(0.1)  # issue 16 (c): final error everywhere on the grid


class _Program:
    """Rows lo <= A x <= hi over [command variables | extra columns], built block by block.

    The command variables are theta_c_0..theta_c_{n-1} and, for ticks before ``start``, one
    effective command s_jk per stiction level j (module docstring); ``sel(j)`` maps them to
    level j's effective command.
    """

    def __init__(self, params: Params, loop: ForwardSlidingLoop, start: int,
                 torque_bound: float, target: float, slide_points: str = "substeps"):
        n, ns, kp = loop.n, loop.ns, loop.kp
        if not 0 <= start < n:
            raise OptimizationError(f"start = {start}: must be a tick in [0, {n})")
        nominal = linear_design_params(params)
        d_nom = nominal.actuator.coulomb / kp
        bands = loop.cd / kp
        self.levels = sorted(set(np.round(np.r_[bands, d_nom], 15)))
        self.level_of = [self.levels.index(round(b, 15)) for b in bands]
        self.n, self.start, self.loop = n, start, loop
        self.nc = n + len(self.levels) * start
        self.dense: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.sels = [self._sel(j) for j in range(len(self.levels))]
        self._start_rows()
        self._torque_rows(nominal, d_nom, torque_bound, target)
        pts = (np.arange(1, n * ns + 1) if slide_points == "substeps"
               else np.arange(ns, n * ns + 1, ns))
        for p in range(len(loop.models)):
            self.add(loop.E[p, pts, 2] @ self.sel_of(p), -loop.f[p, pts, 2], np.inf)

    def _sel(self, j: int) -> np.ndarray:
        S = np.zeros((self.n, self.nc))
        for k in range(self.n):
            S[k, self.n + j * self.start + k if k < self.start else k] = 1.0
        return S

    def sel_of(self, p: int) -> np.ndarray:
        return self.sels[self.level_of[p]]

    def add(self, rows, lo, hi):
        rows = np.atleast_2d(rows)
        k = rows.shape[0]
        self.dense.append((rows, np.broadcast_to(np.asarray(lo, float), (k,)).copy(),
                           np.broadcast_to(np.asarray(hi, float), (k,)).copy()))

    def _start_rows(self):
        """Before tick `start`: theta_c in [-d_lo, d_max] and max(theta_c, d_j) <= s_jk <=
        its chord over that interval; from `start` on theta_c >= d_max."""
        d_lo, d_max = self.levels[0], self.levels[-1]
        n, nc, K = self.n, self.nc, self.start
        for k in range(n):
            e = np.zeros(nc); e[k] = 1.0
            if k >= K:
                self.add(e, d_max, np.inf)
                continue
            self.add(e, -d_lo, d_max)
            for j, dj in enumerate(self.levels):
                c = n + j * K + k
                a = np.zeros(nc); a[c] = 1.0; a[k] = -1.0
                self.add(a, 0.0, np.inf)
                a = np.zeros(nc); a[c] = 1.0
                self.add(a, dj, np.inf)
                slope = (d_max - dj) / (d_max + d_lo)
                a = np.zeros(nc); a[c] = 1.0; a[k] = -slope
                self.add(a, -np.inf, dj + slope * d_lo)

    def _torque_rows(self, nominal: Params, d_nom: float, torque_bound: float, target: float):
        """|Kp theta_c_k - Kfb x_k| <= torque_bound on the nominal plant, ticks of [0, tf)."""
        lp = ForwardSlidingLoop([nominal], self.loop.tf, target, post=self.loop.dt)
        n, ns = self.n, self.loop.ns
        Kfb = np.array([lp.kp, 0.0, lp.kd, 0.0])
        S = self.sels[self.levels.index(round(d_nom, 15))]
        T = -np.einsum("j,kjn->kn", Kfb, lp.E[0, ::ns][:n]) @ S
        T[np.arange(n), np.arange(n)] += lp.kp
        t0 = -lp.f[0, ::ns][:n] @ Kfb
        self.add(T, -torque_bound - t0, torque_bound - t0)

    def solve(self, cost: np.ndarray, extra: list, n_extra: int, integrality=None,
              bounds=None, time_limit: float = 600.0):
        """milp (HiGHS) over the rows; ``extra`` holds sparse rows over the extra columns."""
        from scipy import sparse
        from scipy.optimize import Bounds, LinearConstraint, milp

        A = np.vstack([r for r, _, _ in self.dense])
        lo = np.concatenate([a for _, a, _ in self.dense])
        hi = np.concatenate([b for _, _, b in self.dense])
        blocks = [sparse.hstack([sparse.csr_matrix(A), sparse.csr_matrix((A.shape[0], n_extra))])]
        los, his = [lo], [hi]
        for rows, lo_e, hi_e in extra:
            blocks.append(rows)
            los.append(lo_e); his.append(hi_e)
        M = sparse.vstack(blocks).tocsr()
        nv = self.nc + n_extra
        lb, ub = (np.full(nv, -np.inf), np.full(nv, np.inf)) if bounds is None else bounds
        import time
        t0 = time.perf_counter()
        res = milp(cost, constraints=LinearConstraint(M, np.concatenate(los), np.concatenate(his)),
                   integrality=integrality, bounds=Bounds(lb, ub),
                   options={"time_limit": time_limit, "disp": False})
        return res, time.perf_counter() - t0, M.shape


@dataclass
class CertificateResult:
    """A bound t* and the command that attains it.

    No command of the class keeps every plant's conditions within t times the targets for
    t < ``bound`` (on the linear design model, on that grid of plants). ``theta_c`` is the
    optimum's command (n samples; then the target).
    """

    bound: float
    theta_c: np.ndarray
    status: str
    figures: tuple
    start: int
    plants: int
    shape: tuple
    solve_time_s: float
    stop_times_s: list = field(default_factory=list)
    dual_bound: float = float("nan")


def certificate_lp(params: Params, tf: float = 2.0, target: float = math.pi / 2,
                   torque_bound: float = 0.25, *, frequency_errors=(0.0,),
                   coulomb_errors=(0.0,), tip_mass_errors=(0.0,),
                   figures: tuple = ("amplitude", "hub_error"), start: int = 0,
                   tip_target: float = TIP_TARGET_M, error_target: float = ERROR_TARGET_RAD,
                   residual_ticks: int = 25, slide_points: str = "substeps") -> CertificateResult:
    """t* = min over the class of max over plants of the figures at tf, by one LP (HiGHS).

    Figures (each within t times its target, on every plant):

    * ``amplitude``: the clamped mode's amplitude at tf, phi(L) sqrt(q^2 + (q_dot / w)^2),
      within a 16-gon around the circle (outer, so a relaxation): the residual tip of a hub
      at rest from tf on.
    * ``hub_error``: |target - theta(tf)|: the final error of a hub at rest from tf on.
    * ``residual``: a necessary condition of the residual tip whatever the hub does after tf:
      |tip_free_i(x_tf)| <= t tip_target + cd G_i for the first ``residual_ticks`` ticks after
      tf (:func:`friction_tip_gains`).
    """
    plist, _ = grid_params(params, frequency_errors, coulomb_errors, tip_mass_errors)
    loop = ForwardSlidingLoop(plist, tf, target, post=1.0 / params.servo.rate)
    prog = _Program(params, loop, start, torque_bound, target, slide_points)
    nc, it, m_tf = prog.nc, prog.nc, loop.n * loop.ns
    Kfb = np.array([loop.kp, 0.0, loop.kd, 0.0])
    G = friction_tip_gains(loop, residual_ticks) if "residual" in figures else None
    rows, los, his = [], [], []

    def add(a, c0, scale, slack=0.0):
        """|a x + c0| <= scale t + slack."""
        for sg in (1.0, -1.0):
            rows.append(np.r_[sg * a, -scale]); los.append(-np.inf); his.append(slack - sg * c0)

    for p in range(len(plist)):
        S = prog.sel_of(p)
        Ex, fx = loop.E[p, m_tf] @ S, loop.f[p, m_tf]
        if "amplitude" in figures:
            w = loop.clamped_frequency[p]
            for ang in np.arange(16) * math.pi / 16:
                row = loop.phi_L[p] * np.array([0.0, math.cos(ang), 0.0, math.sin(ang) / w])
                add(row @ Ex, row @ fx, tip_target)
        if "hub_error" in figures:
            add(-Ex[0], target - fx[0], error_target)
        if "residual" in figures:
            Acl = _sampled_loop(loop.A[p], loop.bvec[p], Kfb, loop.dt)
            M = np.eye(4)
            err = fx - np.array([target, 0.0, 0.0, 0.0])
            for i in range(residual_ticks + 1):
                row = loop.phi_L[p] * M[1]
                add(row @ Ex, row @ err, tip_target, loop.cd[p] * G[p, i])
                M = Acl @ M
    from scipy import sparse
    R = np.array(rows)
    extra = [(sparse.csr_matrix(np.hstack([R[:, :nc], R[:, nc:]])), np.array(los), np.array(his))]
    cost = np.zeros(nc + 1); cost[it] = 1.0
    lb = np.full(nc + 1, -np.inf); ub = np.full(nc + 1, np.inf); lb[it] = 0.0
    res, wall, shape = prog.solve(cost, extra, 1, bounds=(lb, ub))
    ok = res.x is not None and res.status == 0
    _no_answer(res, ok, start, "LP")
    return CertificateResult(bound=float(res.fun) if ok else math.inf,
                             theta_c=res.x[:loop.n] if ok else np.full(loop.n, np.nan),
                             status=res.message, figures=tuple(figures), start=start,
                             plants=len(plist), shape=shape, solve_time_s=wall)


def _no_answer(res, ok: bool, start: int, what: str) -> None:
    """Only a proved infeasibility may become an infinite bound (no command of the class with
    that start); a limit or a numerical failure is no certificate."""
    if not ok and res.status != 2:
        raise OptimizationError(f"{what} at start tick {start}: HiGHS gave no bound "
                                f"(status {res.status}: {res.message})")


def stop_milp(params: Params, tf: float = 2.0, target: float = math.pi / 2,
              torque_bound: float = 0.25, *, frequency_errors=(0.0,), coulomb_errors=(0.0,),
              tip_mass_errors=(0.0,), start: int = 0, error_target: float = ERROR_TARGET_RAD,
              stop_window: float = 0.5, tip_cap: float = 0.02, rate_cap: float = 2.0,
              angle_cap: float = 0.2, time_limit: float = 600.0,
              residual: bool = False, tip_target: float = TIP_TARGET_M) -> CertificateResult:
    """t* = min over the class of max over plants of |final error| / error_target, a MILP.

    The class is :func:`certificate_lp`'s, and after tf each plant's hub slides forward to one
    stop within ``stop_window`` s and stays there, with the forward loop within
    |theta_dot| <= rate_cap and |theta - target| <= angle_cap over that window (these caps
    are the big-M constants). Binary z_pi = 1 says plant p stops in RK4 step i after tf:
    theta_dot >= 0 at every RK4 point up to i and <= 0 at point i + 1 (the plant cuts that
    step at the crossing), and the final angle lies in [theta_i, theta_i + h max(theta_dot_i,
    0) + h^2 A / 2] (the partial RK4 step to the stop, A of :func:`acceleration_bound`). The
    forward loop is exact up to the stop, so these are the final angles of the class up to
    that last partial step.

    ``residual`` adds the residual tip (an approximation, not a certificate): |tip| <= t
    tip_target at the ticks while the hub still slides (exact), and the clamped ring from the
    state at the start of the stop step within a 16-gon (the stop state itself is up to one
    RK4 step later); the tip stays within ``tip_cap`` over the window (its big-M).
    """
    from scipy import sparse

    plist, _ = grid_params(params, frequency_errors, coulomb_errors, tip_mass_errors)
    loop = ForwardSlidingLoop(plist, tf, target, post=stop_window + 2.0 / params.servo.rate)
    prog = _Program(params, loop, start, torque_bound, target)
    P, h, nc = len(plist), loop.h, prog.nc
    m_tf = loop.n * loop.ns
    nI = int(round(stop_window / h))
    # extra columns: t, Theta_p (P), z_pi (P nI)
    it, iTh, iz = 0, 1, 1 + P
    n_extra = 1 + P + P * nI
    A_bound = acceleration_bound(loop.models, torque_bound, tip_cap)
    half = 0.5 * h * h * A_bound
    data: list[tuple[np.ndarray, dict, float, float]] = []   # (command row, extra coefs, lo, hi)

    def add(cmd_row, coefs, lo, hi):
        data.append((cmd_row, coefs, lo, hi))

    zero = np.zeros(nc)
    for p in range(P):
        S = prog.sel_of(p)
        th = loop.E[p, :, 0] @ S; fth = loop.f[p, :, 0]
        w = loop.E[p, :, 2] @ S; fw = loop.f[p, :, 2]
        zc = [iz + p * nI + i for i in range(nI)]
        add(zero, {c: 1.0 for c in zc}, 1.0, 1.0)
        for m in range(m_tf, m_tf + nI + 1):
            add(w[m], {}, -rate_cap - fw[m], rate_cap - fw[m])
            add(th[m], {}, target - angle_cap - fth[m], target + angle_cap - fth[m])
        for i in range(nI):
            m = m_tf + i
            # sliding at point m unless the stop came in an earlier step
            add(w[m], {c: rate_cap for c in zc[:i]}, -fw[m], np.inf)
            # stop in step i: theta_dot <= 0 at point m + 1
            add(w[m + 1], {zc[i]: 2 * rate_cap}, -np.inf, 2 * rate_cap - fw[m + 1])
            # stop in step i: theta_m <= Theta_p <= theta_m + h w_m + h^2 A / 2
            big = 2 * angle_cap + 2 * h * rate_cap
            add(-th[m], {iTh + p: 1.0, zc[i]: -big}, fth[m] - big, np.inf)
            add(-(th[m] + h * w[m]), {iTh + p: 1.0, zc[i]: big}, -np.inf,
                fth[m] + h * fw[m] + half + big)
        if residual:
            tip = loop.phi_L[p] * (loop.E[p, :, 1] @ S); ftip = loop.phi_L[p] * loop.f[p, :, 1]
            tipr = loop.phi_L[p] * (loop.E[p, :, 3] @ S); ftipr = loop.phi_L[p] * loop.f[p, :, 3]
            om = loop.clamped_frequency[p]
            big = 4 * tip_cap
            for i in range(nI + 1):
                m = m_tf + i
                add(tip[m], {}, -tip_cap - ftip[m], tip_cap - ftip[m])
                if i % loop.ns == 0:
                    # a tick while still sliding (no stop in an earlier step)
                    for sg in (1.0, -1.0):
                        add(sg * tip[m], {it: -tip_target, **{c: -big for c in zc[:i]}},
                            -np.inf, -sg * ftip[m])
                if i == nI:
                    continue
                for ang in np.arange(16) * math.pi / 16:
                    a = math.cos(ang) * tip[m] + math.sin(ang) / om * tipr[m]
                    a0 = math.cos(ang) * ftip[m] + math.sin(ang) / om * ftipr[m]
                    for sg in (1.0, -1.0):
                        add(sg * a, {it: -tip_target, zc[i]: big}, -np.inf, big - sg * a0)
        add(zero, {iTh + p: 1.0, it: error_target}, target, np.inf)
        add(zero, {iTh + p: 1.0, it: -error_target}, -np.inf, target)
    cmd = np.array([d[0] for d in data])
    ri, ci, vals = [], [], []
    for r, (_, coefs, _, _) in enumerate(data):
        for c, v in coefs.items():
            ri.append(r); ci.append(c); vals.append(v)
    ext = sparse.csr_matrix((vals, (ri, ci)), shape=(len(data), n_extra))
    rows = sparse.hstack([sparse.csr_matrix(cmd), ext]).tocsr()
    extra = [(rows, np.array([d[2] for d in data]), np.array([d[3] for d in data]))]
    nv = nc + n_extra
    cost = np.zeros(nv); cost[nc + it] = 1.0
    integrality = np.zeros(nv); integrality[nc + iz:] = 1
    lb = np.full(nv, -np.inf); ub = np.full(nv, np.inf)
    lb[nc + it] = 0.0
    lb[nc + iz:], ub[nc + iz:] = 0.0, 1.0
    res, wall, shape = prog.solve(cost, extra, n_extra, integrality=integrality, bounds=(lb, ub),
                                  time_limit=time_limit)
    x = res.x
    dual = getattr(res, "mip_dual_bound", None)
    stops = []
    if x is not None:
        for p in range(P):
            stops.append(float(np.argmax(x[nc + iz + p * nI: nc + iz + (p + 1) * nI]) * h))
    optimal = res.status == 0 and x is not None
    if dual is None:
        _no_answer(res, optimal, start, "MILP")
    return CertificateResult(
        bound=float(res.fun) if optimal else (float(dual) if dual is not None else math.inf),
        theta_c=x[:loop.n] if x is not None else np.full(loop.n, np.nan), status=res.message,
        figures=("final_error_after_stop",), start=start, plants=P, shape=shape,
        solve_time_s=wall, stop_times_s=stops,
        dual_bound=float(dual) if dual is not None else float("nan"))

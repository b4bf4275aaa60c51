"""Input shapers (ZV, ZVD, EI) on the servo's sampling grid, and their residual vibration.

An input shaper is a train of impulses A_i at times t_i (sum A_i = 1) convolved with a command.
For a mode with natural frequency wn and damping ratio zeta the residual vibration after the
last impulse, relative to the unshaped command's, is (Singer and Seering 1990)::

    V(wn, zeta) = |sum_i A_i exp(s (t_i - t_last))|,   s = wn (zeta + j sqrt(1 - zeta^2))

* ZV (zero vibration): A = [1, K] / (1 + K) at [0, T/2], K = exp(-zeta pi / sqrt(1 - zeta^2)),
  T = 2 pi / wd (Smith's posicast; Singer-Seering).
* ZVD (zero vibration and derivative): A = [1, 2K, K^2] / (1 + K)^2 at [0, T/2, T].
* EI (extra insensitive, Singhose, Seering and Singer): three impulses at [0, T/2, T] whose
  vibration at the design frequency is the tolerance V (5 %), a local maximum, so that it
  vanishes at two frequencies either side; undamped A = [(1+V)/4, (1-V)/2, (1+V)/4]. For a
  damped mode see :func:`ei`.

* Two-hump EI (Singhose, Seering and Singer 1994): four impulses at [0, T/2, T, 3T/2] whose
  vibration has two humps of height V and three zeros; undamped A1 = A4 =
  (3 X^2 + 2 X + 3 V^2) / (16 X), A2 = A3 = 1/2 - A1, X = (V^2 (sqrt(1 - V^2) + 1))^(1/3).
* SI (specified insensitivity, Singhose, Seering and Singer 1996): impulses on the servo grid,
  the shortest train whose vibration stays below V over a specified band of frequencies
  wn (1 -+ w); found here as a linear programme in the amplitudes for each candidate length
  (|z| <= V imposed on the 16 sides of a polygon inside the circle).

The servo samples theta_c at its rate, so impulse times must be whole ticks. The half period
T/2 is rounded to the grid ONCE and the impulses are placed at multiples of it (rounding each
impulse separately would break the spacing that cancels the vibration). Multi-mode shapers
convolve the single-mode shapers (times add, amplitudes multiply).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import OptimizationError
from .design_models import Mode

SHAPERS = ("zv", "zvd", "ei", "ei2", "si")


@dataclass(frozen=True)
class Shaper:
    """Impulses (amplitudes sum to 1, times in s from 0), designed for ``modes``."""

    name: str
    amplitudes: np.ndarray
    times: np.ndarray
    modes: tuple[Mode, ...] = ()
    rate: float | None = None   # grid the times lie on (None: continuous times)

    @property
    def duration(self) -> float:
        """Time of the last impulse, s."""
        return float(self.times[-1])

    def residual_vibration(self, wn: float, zeta: float = 0.0) -> float:
        """V(wn, zeta): residual vibration of a mode, relative to the unshaped command's."""
        return residual_vibration(self.amplitudes, self.times, wn, zeta)

    def tick_offsets(self, rate: float) -> np.ndarray:
        """Impulse times as whole servo ticks (raises if they are not on that grid)."""
        k = self.times * rate
        ki = np.round(k).astype(int)
        if np.max(np.abs(k - ki)) > 1e-6:
            raise OptimizationError(f"shaper {self.name}: impulse times {self.times} are not on "
                                    f"the {rate:g} Hz grid; design it with rate={rate:g}")
        return ki

    def apply(self, theta_c: np.ndarray, rate: float) -> np.ndarray:
        """Shape servo-rate samples: sum_i A_i theta_c[k - m_i], each copy held at its end.

        The result is longer than the input by the shaper's duration in ticks.
        """
        theta_c = np.asarray(theta_c, dtype=float)
        offsets = self.tick_offsets(rate)
        n = theta_c.size + int(offsets[-1])
        out = np.zeros(n)
        for a, m in zip(self.amplitudes, offsets):
            shifted = np.empty(n)
            shifted[:m] = 0.0  # theta_c(0) = 0 before each copy starts
            shifted[m:m + theta_c.size] = theta_c
            shifted[m + theta_c.size:] = theta_c[-1]
            out += a * shifted
        return out

    def to_dict(self) -> dict:
        return {"name": self.name, "amplitudes": self.amplitudes, "times_s": self.times,
                "duration_s": self.duration, "rate_hz": self.rate,
                "modes": [{"name": m.name, "wn_rad_s": m.wn, "zeta": m.zeta} for m in self.modes]}


def residual_vibration(amplitudes, times, wn: float, zeta: float = 0.0) -> float:
    """V of impulses (A_i, t_i) on a mode (wn rad/s, zeta); 1 for a single unit impulse."""
    A = np.asarray(amplitudes, dtype=float)
    t = np.asarray(times, dtype=float)
    s = wn * complex(zeta, math.sqrt(max(0.0, 1.0 - zeta * zeta)))
    return float(abs(np.sum(A * np.exp(s * (t - t[-1])))) / abs(np.sum(A)))


def _vibration(A: np.ndarray, t: np.ndarray, wn: np.ndarray, zeta: float) -> np.ndarray:
    """residual_vibration for an array of frequencies at once."""
    s = np.asarray(wn, dtype=float)[:, None] * complex(zeta, math.sqrt(max(0.0, 1 - zeta * zeta)))
    return np.abs(np.exp(s * (t - t[-1])[None, :]) @ A) / abs(np.sum(A))


def _half_period(mode: Mode, rate: float | None) -> float:
    if not (mode.wn > 0 and math.isfinite(mode.wn)):
        raise OptimizationError(f"mode {mode.name}: natural frequency {mode.wn!r} must be > 0")
    if not (0.0 <= mode.zeta < 1.0):
        raise OptimizationError(f"mode {mode.name}: damping ratio {mode.zeta!r} must be in [0, 1) "
                                "for an oscillatory mode")
    half = math.pi / mode.wd
    if rate is None:
        return half
    ticks = max(1, int(round(half * rate)))  # rounded once; impulses at multiples of it
    return ticks / rate


def _k(mode: Mode) -> float:
    return math.exp(-mode.zeta * math.pi / math.sqrt(1.0 - mode.zeta ** 2))


def zv(mode: Mode, rate: float | None = None) -> Shaper:
    """Zero-vibration shaper for one mode (times on the ``rate`` grid if given)."""
    th, K = _half_period(mode, rate), _k(mode)
    return Shaper("zv", np.array([1.0, K]) / (1.0 + K), np.array([0.0, th]), (mode,), rate)


def zvd(mode: Mode, rate: float | None = None) -> Shaper:
    """Zero-vibration-and-derivative shaper for one mode."""
    th, K = _half_period(mode, rate), _k(mode)
    return Shaper("zvd", np.array([1.0, 2.0 * K, K * K]) / (1.0 + K) ** 2,
                  np.array([0.0, th, 2.0 * th]), (mode,), rate)


def ei(mode: Mode, rate: float | None = None, tolerance: float = 0.05) -> Shaper:
    """Extra-insensitive shaper: a vibration hump of height ``tolerance`` at wn, zeros either side.

    Impulses at [0, T/2, T] (T/2 on the grid). Undamped: A = [(1+V)/4, (1-V)/2, (1+V)/4]
    (Singhose et al.), whose vibration has its local maximum V exactly at wn. Damped: the same
    geometric weighting by K = exp(-zeta pi / sqrt(1 - zeta^2)) per half period that turns the
    undamped ZVD [1, 2, 1]/4 into the damped [1, 2K, K^2]/(1+K)^2, i.e.
    A ~ [(1+V')/4, (1-V')/2 K, (1+V')/4 K^2], with V' chosen (by bisection) so that the hump
    around wn peaks at the tolerance; with damping the hump sits slightly off wn and the two
    zeros become near-zeros (about 1 % at zeta = 0.12).
    """
    if not (0.0 < tolerance < 1.0):
        raise OptimizationError(f"EI tolerance {tolerance!r} must be in (0, 1)")
    th = _half_period(mode, rate)
    K = _k(mode)
    t = np.array([0.0, th, 2.0 * th])
    local = np.linspace(-0.08, 0.08, 161)  # the hump lies between the two (near-)zeros

    def amplitudes(v):
        A = np.array([(1.0 + v) / 4.0, (1.0 - v) / 2.0 * K, (1.0 + v) / 4.0 * K * K])
        return A / A.sum()

    def hump(v):
        A = amplitudes(v)
        V = _vibration(A, t, mode.wn * (1.0 + local), mode.zeta)
        i = int(np.argmax(V))
        # refine the flat top between the neighbouring grid points (golden section)
        a, b = local[max(i - 1, 0)], local[min(i + 1, local.size - 1)]
        g = (math.sqrt(5.0) - 1.0) / 2.0
        for _ in range(30):
            c, d = b - g * (b - a), a + g * (b - a)
            vc, vd = _vibration(A, t, mode.wn * (1.0 + np.array([c, d])), mode.zeta)
            if vc > vd:
                b = d
            else:
                a = c
        return max(float(V[i]), float(_vibration(A, t, mode.wn * (1.0 + np.array([a])),
                                                 mode.zeta)[0]))

    if hump(0.999) < tolerance:
        raise OptimizationError(f"EI shaper for mode {mode.name}: damping ratio {mode.zeta:.3g} "
                                f"is too high for a vibration tolerance of {tolerance:g}")
    lo, hi = 0.0, 0.999
    for _ in range(45):
        mid = 0.5 * (lo + hi)
        if hump(mid) > tolerance:
            hi = mid
        else:
            lo = mid
    return Shaper("ei", amplitudes(lo), t, (mode,), rate)


def ei2(mode: Mode, rate: float | None = None, tolerance: float = 0.05) -> Shaper:
    """Two-hump extra-insensitive shaper: four impulses at [0, T/2, T, 3T/2].

    The undamped amplitudes of Singhose et al. (humps of height ``tolerance``, zeros at wn
    and either side), weighted by K = exp(-zeta pi / sqrt(1 - zeta^2)) per half period for a
    damped mode (as ZVD and :func:`ei` are): with damping the humps sink a little below the
    tolerance (0.044 and 0.042 for V = 0.05 at zeta = 0.033, the testbed's flexible mode).
    """
    if not (0.0 < tolerance < 1.0):
        raise OptimizationError(f"two-hump EI tolerance {tolerance!r} must be in (0, 1)")
    th, K = _half_period(mode, rate), _k(mode)
    V = tolerance
    X = (V * V * (math.sqrt(1.0 - V * V) + 1.0)) ** (1.0 / 3.0)
    a1 = (3.0 * X * X + 2.0 * X + 3.0 * V * V) / (16.0 * X)
    a2 = 0.5 - a1
    A = np.array([a1, a2 * K, a2 * K * K, a1 * K ** 3])
    return Shaper("ei2", A / A.sum(), np.array([0.0, th, 2.0 * th, 3.0 * th]), (mode,), rate)


def si(mode: Mode, rate: float | None = None, tolerance: float = 0.05,
       insensitivity: float = 0.2, max_duration_periods: float = 4.0) -> Shaper:
    """Specified-insensitivity shaper: vibration <= tolerance for wn (1 -+ insensitivity).

    Impulses sit on a grid of spacing dt (the servo period, or T/40 without a rate); for
    n = 2, 3, ... grid points the amplitudes A >= 0 (sum 1) are a feasible point of the linear
    programme Re(e^{-j phi_m} sum_i A_i exp(s (t_i - t_last))) <= V cos(pi/16) for 16
    directions phi_m and 41 frequencies across the band (that polygon contains the circle of
    radius V cos(pi/16) and lies inside |z| <= V, so every solution meets the bound); the first
    feasible n is the shortest such shaper on the grid.
    """
    from scipy.optimize import linprog

    if not (0.0 < tolerance < 1.0):
        raise OptimizationError(f"SI tolerance {tolerance!r} must be in (0, 1)")
    if not (0.0 < insensitivity < 1.0):
        raise OptimizationError(f"SI insensitivity {insensitivity!r} must be in (0, 1)")
    _half_period(mode, rate)  # checks the mode
    T = 2.0 * math.pi / mode.wd
    dt = 1.0 / rate if rate is not None else T / 40.0
    wn = mode.wn * np.linspace(1.0 - insensitivity, 1.0 + insensitivity, 41)
    sdir = complex(mode.zeta, math.sqrt(max(0.0, 1.0 - mode.zeta ** 2)))
    phis = np.arange(16) * (2.0 * math.pi / 16)
    bound = tolerance * math.cos(math.pi / 16)
    n_max = int(math.ceil(max_duration_periods * T / dt)) + 1

    def solve(n):
        t = np.arange(n) * dt
        E = np.exp(wn[:, None] * sdir * (t - t[-1])[None, :])          # (41, n)
        rows = (np.exp(-1j * phis)[:, None, None] * E[None]).real.reshape(-1, n)
        res = linprog(np.zeros(n), A_ub=rows, b_ub=np.full(rows.shape[0], bound),
                      A_eq=np.ones((1, n)), b_eq=[1.0], bounds=[(0.0, None)] * n,
                      method="highs")
        return (t, np.asarray(res.x, dtype=float)) if res.status == 0 else None

    # feasibility grows with n (a shorter train is a longer one with leading zeros): bracket
    # from 1.25 periods up, then bisect; nothing shorter than ZV's half period can hold a band
    lo = max(1, int(math.floor(0.5 * T / dt)))
    hi = min(n_max, int(math.ceil(1.25 * T / dt)) + 1)
    best = solve(hi)
    while best is None and hi < n_max:
        lo, hi = hi, min(n_max, int(math.ceil(1.5 * hi)))
        best = solve(hi)
    if best is not None:
        while hi - lo > 1:
            mid = (lo + hi) // 2
            found = solve(mid)
            if found is None:
                lo = mid
            else:
                hi, best = mid, found
        t, A = best
        keep = A > 1e-12
        keep[0] = keep[-1] = True
        return Shaper("si", A[keep] / A[keep].sum(), t[keep] - t[keep][0], (mode,), rate)
    raise OptimizationError(f"SI shaper for mode {mode.name}: no train of up to "
                            f"{max_duration_periods:g} periods keeps the vibration below "
                            f"{tolerance:g} over +-{insensitivity:g}")


def convolve(a: Shaper, b: Shaper, name: str | None = None) -> Shaper:
    """The shaper that applies a then b (times add, amplitudes multiply, equal times merged)."""
    times = (a.times[:, None] + b.times[None, :]).ravel()
    amps = (a.amplitudes[:, None] * b.amplitudes[None, :]).ravel()
    key = np.round(times * 1e9).astype(np.int64)
    uniq, inv = np.unique(key, return_inverse=True)
    merged = np.zeros(uniq.size)
    np.add.at(merged, inv, amps)
    t = np.zeros(uniq.size)
    np.maximum.at(t, inv, times)
    rate = a.rate if a.rate == b.rate else None
    return Shaper(name or a.name, merged, t, a.modes + b.modes, rate)


def design_shaper(kind: str, modes, rate: float | None = None, tolerance: float = 0.05) -> Shaper:
    """A ZV, ZVD, EI, two-hump EI or SI (+-20 %) shaper for one or more modes.

    Several modes: the single-mode shapers convolved, slowest mode first.
    """
    if kind not in SHAPERS:
        raise OptimizationError(f"shaper {kind!r}: must be one of {', '.join(SHAPERS)}")
    modes = list(modes)
    if not modes:
        raise OptimizationError("a shaper needs at least one mode to cancel")
    one = {"zv": zv, "zvd": zvd, "ei": lambda m, r: ei(m, r, tolerance),
           "ei2": lambda m, r: ei2(m, r, tolerance), "si": lambda m, r: si(m, r, tolerance)}[kind]
    shaper = one(modes[0], rate)
    for m in modes[1:]:
        shaper = convolve(shaper, one(m, rate), kind)
    return shaper


def insensitivity_band(shaper: Shaper, mode: Mode, tolerance: float = 0.05,
                       span: float = 0.6, points: int = 6001) -> tuple[float, float]:
    """Relative frequency errors (lo < 0 < hi) around mode.wn within which V <= tolerance.

    Scans wn (1 + e) for |e| <= span and returns the edges of the band that contains e = 0
    (nan if V at the design frequency already exceeds the tolerance).
    """
    e = np.linspace(-span, span, points)
    V = _vibration(shaper.amplitudes, shaper.times, mode.wn * (1.0 + e), mode.zeta)
    tol = tolerance * (1.0 + 1e-9)  # EI sits exactly at the tolerance at e = 0
    V = np.where(V <= tol, np.minimum(V, tolerance), V)
    i0 = int(np.argmin(np.abs(e)))
    if V[i0] > tolerance:
        return float("nan"), float("nan")
    lo = i0
    while lo > 0 and V[lo - 1] <= tolerance:
        lo -= 1
    hi = i0
    while hi < points - 1 and V[hi + 1] <= tolerance:
        hi += 1

    def edge(i_in, i_out):  # linear interpolation of the crossing
        if i_out < 0 or i_out >= points:
            return float(e[i_in])
        v0, v1 = V[i_in] - tolerance, V[i_out] - tolerance
        return float(e[i_in] + (e[i_out] - e[i_in]) * v0 / (v0 - v1))

    return edge(lo, lo - 1), edge(hi, hi + 1)

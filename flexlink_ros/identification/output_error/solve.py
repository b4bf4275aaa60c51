"""The least-squares driver of an output-error fit and its result.

Two ways to minimise 1/2 |r(u)|^2 over the bounded coordinates u, both on the Jacobian of
:meth:`OutputErrorProblem.jacobian`:

* ``method='trf'``: scipy.optimize.least_squares, trust-region reflective with bounds and
  ``x_scale='jac'``, to convergence (ftol / xtol); what the grey-box identification uses.
* ``method='lm'``: a Levenberg-Marquardt loop with Marquardt's diagonal scaling and a fixed
  budget of Jacobians (``max_iter``), forward differences with steps relative to the
  coordinate, and optionally Jacobian columns already known from a previous fit, kept up to
  date by Broyden's rank-one update (Broyden 1965) so that an iteration simulates only the new
  parameters; what the diagnosis uses for its many warm-started refits.

Uncertainty: cov(u) = s^2 (J^T J)^-1 (identification.statistics.covariance), mapped to the
parameters' units by d value / d u; optionally the Newey-West (Bartlett-kernel) sandwich estimate
per residual series, taken where it is larger (the residuals of a closed loop with friction are
autocorrelated: the sensor noise moves the real hub through the servo).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .. import statistics as st
from .parameters import FreeParameter
from .problem import OutputErrorProblem

METHODS = ("trf", "lm")


@dataclass
class Uncertainty:
    """Covariance of the estimates in the parameters' units and what follows from it."""

    covariance: np.ndarray       # (n, n), units of the parameters
    stderr: np.ndarray           # (n,) sqrt of the diagonal (robust where asked and larger)
    correlation: np.ndarray      # (n, n), nan where a parameter is unbounded
    coordinates: st.Covariance   # the covariance of u (condition number, rank)
    scale: np.ndarray            # d value / d u of each coordinate


def uncertainty(J: np.ndarray, r: np.ndarray, free: list[FreeParameter], values: np.ndarray, *,
                robust_blocks: list[int] | None = None, lags: int = 25) -> Uncertainty:
    """Covariance and standard errors of a least-squares estimate.

    Parameters
    ----------
    J, r : ndarray, shapes (N, n) and (N,)
        The Jacobian d r / d u and the weighted residuals r at the estimate.
    free, values : list of FreeParameter, ndarray (n,)
        The coordinates' parameters and their estimates in units (d value / d u maps the
        covariance of u to units).
    robust_blocks : list of int, optional
        Row counts of the residual series in r, in order: then each standard error is the
        larger of the white-residual one and the Newey-West one with ``lags`` lags.
    """
    cov = st.covariance(J, r)
    D = np.array([f.dvalue_du(float(v)) for f, v in zip(free, values)], float)
    cov_units = cov.cov * np.outer(D, D)
    with np.errstate(invalid="ignore"):
        sd = np.sqrt(np.diag(cov_units))
    if robust_blocks is not None:
        hac = newey_west_stderr(J, r, robust_blocks, lags) * np.abs(D)
        sd = np.where(np.isfinite(hac) & (hac > sd), hac, sd)
    return Uncertainty(cov_units, sd, st.correlation_matrix(cov_units), cov, D)


def newey_west_stderr(J: np.ndarray, r: np.ndarray, blocks: list[int], lags: int = 25) -> np.ndarray:
    """Newey-West (Bartlett) standard errors of the least-squares estimate, in coordinates.

    cov = B M B with B = (J^T J)^-1 and M = sum over series and lags |l| <= L of
    (1 - |l| / (L + 1)) sum_t g_t g_(t-l)^T, g_t = J_t r_t: the sandwich estimate that stays
    valid when the residual is autocorrelated (Newey and West 1987). ``blocks`` are the row
    counts of the series in r (no lag crosses two series).
    """
    p = J.shape[1]
    norms = np.linalg.norm(J, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    Jn = J / safe
    try:
        B = np.linalg.pinv(Jn.T @ Jn, rcond=1e-12)
    except np.linalg.LinAlgError:
        return np.full(p, np.nan)
    M = np.zeros((p, p))
    k = 0
    for n in blocks:
        G = Jn[k:k + n] * r[k:k + n, None]
        k += n
        M += G.T @ G
        for lag in range(1, min(lags, n - 1) + 1):
            w = 1.0 - lag / (lags + 1.0)
            C = G[lag:].T @ G[:-lag]
            M += w * (C + C.T)
    cov = B @ M @ B
    dof = max(r.size - p, 1)
    cov *= r.size / dof
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.clip(np.diag(cov), 0, None)) / safe


@dataclass
class OutputErrorResult:
    """Result of :func:`solve`.

    ``values`` holds every free parameter (model parameters and initial angles, in the order of
    ``free``) in its unit; ``cost`` is 1/2 |r|^2 with the weights the fit used; ``jacobian``
    (d r / d u) belongs to ``u`` when not None. ``status`` says why the fit stopped.
    """

    free: list[FreeParameter]
    u: np.ndarray
    values: np.ndarray
    cost: float
    residual: np.ndarray
    jacobian: np.ndarray | None
    success: bool
    status: str          # 'converged', 'budget' or 'start_failed'
    message: str
    iterations: int
    nfev: int
    njev: int
    n_simulations: int
    uncertainty: Uncertainty | None = None

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.free]

    @property
    def stderr(self) -> np.ndarray | None:
        return None if self.uncertainty is None else self.uncertainty.stderr

    @property
    def covariance(self) -> np.ndarray | None:
        return None if self.uncertainty is None else self.uncertainty.covariance

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])


def solve(problem: OutputErrorProblem, u0: np.ndarray | None = None, *, method: str = "trf",
          sigma: dict | None = None, jac_step: float | np.ndarray = 1e-3, central: bool = True,
          max_nfev: int = 40, ftol: float = 1e-6, xtol: float = 1e-6, loss: str = "linear",
          verbose: int = 0, max_iter: int = 8, known_columns: dict | None = None,
          final_jacobian: bool = False, robust: bool = False,
          covariance: bool = True) -> OutputErrorResult:
    """Minimise 1/2 |r(u)|^2 of an output-error problem within its bounds.

    Parameters
    ----------
    problem : OutputErrorProblem
    u0 : ndarray, optional
        Start coordinates (default: the free parameters' starts), clipped to the bounds.
    method : {'trf', 'lm'}
        See the module docstring.
    sigma : dict signal -> float, optional
        Weights (default: the problem's).
    jac_step : float or ndarray
        'trf': finite-difference step of each coordinate. 'lm': step relative to
        max(|u|, 1) (large enough to step over the small discontinuities that friction events
        make in the output).
    central : bool
        'trf': central differences (else forward). 'lm' always differences forward.
    max_nfev, ftol, xtol, loss, verbose
        'trf': least_squares' options (gtol is 1e-10: the cost is not smooth enough for it).
    max_iter : int
        'lm': Jacobians at most.
    known_columns : dict name -> ndarray, optional
        'lm': Jacobian columns already known (from a previous fit at a nearby point), corrected
        by Broyden updates instead of being simulated.
    final_jacobian : bool
        'lm': also take the Jacobian at the optimum when the last step moved (for standard
        errors).
    robust : bool
        Standard errors also from the Newey-West estimate per series (the larger is kept).
    covariance : bool
        Compute the uncertainty (False: a caller that reweights and takes its own).

    Returns
    -------
    OutputErrorResult
        With ``uncertainty`` whenever a Jacobian at the optimum is at hand (and asked for).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)} (got {method!r})")
    sims0 = problem.player.n_simulations
    nfev0, njev0 = problem.nfev, problem.njev
    x = np.clip(problem.u0 if u0 is None else np.asarray(u0, float), problem.lower, problem.upper)
    sg = problem.sigma if sigma is None else dict(sigma)
    if method == "trf":
        steps = np.broadcast_to(np.asarray(jac_step, float), x.shape).copy()
        res = least_squares(lambda u: problem.residual(u, sg)[0], x,
                            jac=lambda u: problem.jacobian(u, steps, central=central, sigma=sg),
                            bounds=(problem.lower, problem.upper), method="trf", x_scale="jac",
                            loss=loss, max_nfev=max_nfev, ftol=ftol, xtol=xtol, gtol=1e-10,
                            verbose=verbose)
        u, r, J, it = res.x, res.fun, res.jac, int(res.nfev)
        success, message = bool(res.success), str(res.message)
        status = "converged" if res.status > 0 else "budget"
        cost = 0.5 * float(r @ r)
    else:
        u, r, J, it, status, message = _levenberg_marquardt(
            problem, x, sg, float(jac_step), max_iter, known_columns, final_jacobian)
        success = status == "converged"
        cost = 0.5 * float(r @ r) if r is not None else math.inf
        if r is None:
            r = np.zeros(0)
    values = problem.values(u)
    unc = None
    if covariance and J is not None and J.size:
        unc = uncertainty(J, r, problem.free, values,
                          robust_blocks=problem.row_blocks if robust else None)
    return OutputErrorResult(problem.free, np.asarray(u, float), values, cost, r, J, success,
                             status, message, it, problem.nfev - nfev0, problem.njev - njev0,
                             problem.player.n_simulations - sims0, unc)


def _levenberg_marquardt(problem, x, sigma, h_rel, max_iter, known_columns, final_jacobian):
    """The budgeted LM loop: (u, r, J at u or None, iterations, status, message)."""
    lo, hi = problem.lower, problem.upper
    r, ok = problem.residual(x, sigma)
    if not ok or not np.all(np.isfinite(r)):
        return x, None, None, 0, "start_failed", "the model cannot be simulated at the start values"
    cost = 0.5 * float(r @ r)
    lam = 1e-2
    it = 0
    J = None
    names = [f.name for f in problem.free]
    known = np.array([known_columns is not None and n in known_columns for n in names], bool)
    Jk = None
    if known.any():
        Jk = np.column_stack([known_columns[n] if k else np.zeros(r.size)
                              for n, k in zip(names, known)])

    def jacobian(xv):
        steps = problem.relative_steps(xv, h_rel)
        if Jk is None:
            return problem.jacobian(xv, steps, central=False, sigma=sigma)
        Jn = Jk.copy()
        fresh = problem.jacobian(xv, steps, central=False, sigma=sigma, columns=~known)
        Jn[:, ~known] = fresh[:, ~known]
        return Jn

    status, message = "budget", f"{max_iter} Jacobians used"
    if x.size:
        for it in range(1, max_iter + 1):
            J = jacobian(x)
            g = J.T @ r
            A = J.T @ J
            d = np.diag(A).copy()
            d[d <= 0] = 1.0
            improved = False
            for _ in range(6):
                try:
                    step = -np.linalg.solve(A + lam * np.diag(d), g)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                xn = np.clip(x + step, lo, hi)
                rn, okn = problem.residual(xn, sigma)
                okn = okn and bool(np.all(np.isfinite(rn)))
                if okn and 0.5 * float(rn @ rn) < cost:
                    rel = (cost - 0.5 * float(rn @ rn)) / max(cost, 1e-300)
                    if Jk is not None:  # Broyden update of the reused columns
                        dx = xn - x
                        dd = float(dx @ dx)
                        if dd > 0:
                            Jk[:, known] += np.outer(rn - r - J @ dx, dx[known]) / dd
                    x, r = xn, rn
                    cost = 0.5 * float(r @ r)
                    lam = max(lam / 3.0, 1e-7)
                    improved = True
                    break
                lam *= 4.0
            if not improved or rel < 1e-5:
                status = "converged"
                message = ("relative cost decrease below 1e-5" if improved
                           else "no step within the damping range lowers the cost")
                J = None if improved else J  # J still belongs to x when nothing moved
                break
            J = None
        if final_jacobian and J is None:
            J = jacobian(x)
    else:
        status, message = "converged", "no free parameters"
    return x, r, J, it, status, message


__all__ = ["METHODS", "OutputErrorResult", "Uncertainty", "newey_west_stderr", "solve",
           "uncertainty"]

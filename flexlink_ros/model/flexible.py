"""The flexible link model of the paper's eq. 3, derived from the Lagrangian.

Generalised coordinates x = [theta, q]: hub angle (rad) and the amplitude q (1/m^2) of the single
assumed mode phi(x) = 3 L x^2 - x^3 (units m^3), so the transverse deflection is y = phi q and the
tip deflection is phi(L) q = 2 L^3 q. Mass density rho_bar = rho + Mt delta(x - L). Foreshortening
g(x) = -1/2 int_0^x phi'^2 gives the centrifugal stiffening Kc.

Kinetic energy (to second order in q)::

    T = 1/2 (J - Kc q^2) theta'^2 + Mtq theta' q' + 1/2 Mqq q'^2,    V = 1/2 Kqq q^2

with J = Jm + int rho_bar (r + x)^2, Mtq = int rho_bar (r + x) phi (the same in both rows: the
paper's eq. 2 prints int x phi in one row, a typo), Mqq = int rho_bar phi^2, Kqq = EI int phi''^2,
Kc = -(int rho_bar phi^2 + 2 int rho_bar (r + x) g). Lagrange's equations::

    theta: (J - Kc q^2) theta'' + Mtq q'' - 2 Kc q q' theta' = tau - bv theta' - f_coulomb
    q:     Mtq theta'' + Mqq q'' + cq q' + (Kqq + Kc theta'^2) q = 0

``mode_shape`` (``model.mode_shape``) chooses phi: ``polynomial`` is eq. 3's assumed mode above
(closed forms); ``clamped_free`` is the first eigenmode of the beam clamped at the hub with the
point tip mass, computed by Rayleigh-Ritz (:func:`clamped_free_mode`) and scaled so that
phi(L) = 2 L^3 as well, so q keeps its units and meaning (tip deflection per unit q).

``form='lagrangian'`` (the default) keeps the two O(q^2) terms of the theta row, so energy is
conserved exactly by the continuous model; ``form='paper'`` is eq. 3 as printed, with constant
M = [[J, Mtq], [Mtq, Mqq]], which drifts in energy at O(q^2 theta'). The default is the
consistent form because the simulator stands in for hardware, which conserves energy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import Legendre, Polynomial

from ..params import Params, LinkParams


def phi(x, L):
    """Assumed mode shape phi(x) = 3 L x^2 - x^3 (m^3)."""
    return 3.0 * L * x ** 2 - x ** 3


def foreshortening(x, L):
    """g(x) = -1/2 int_0^x phi'^2 = -6 L^2 x^3 + 9/2 L x^4 - 9/10 x^5 (m^5)."""
    return -6.0 * L ** 2 * x ** 3 + 4.5 * L * x ** 4 - 0.9 * x ** 5


@dataclass(frozen=True)
class LinkIntegrals:
    """The beam integrals of the Lagrangian (SI units; q has units 1/m^2)."""

    J_beam: float   # int rho_bar (r + x)^2            kg m^2
    Mtq: float      # int rho_bar (r + x) phi          kg m^4
    Mqq: float      # int rho_bar phi^2                kg m^6
    Kqq: float      # EI int phi''^2                   N m^5
    Kc: float       # -(int rho_bar phi^2 + 2 int rho_bar (r + x) g)   kg m^6
    S0: float       # int rho_bar (r + x)   (first moment, gravity)    kg m
    Sphi: float     # int rho_bar phi       (gravity on the mode)      kg m^3
    phi_L: float    # phi(L) = 2 L^3, tip deflection per unit q       m^3


MODE_SHAPES = ("polynomial", "clamped_free")

#: Ritz basis size of the clamped-free mode: xi^2 P_j(2 xi - 1), j < RITZ_BASIS (degrees 2..11).
#: The first frequency converges from above as the basis grows (1.5e-7 high at 4 functions,
#: 4e-13 at 6); at 10 it equals the exact eigenvalue to rounding and the integrals agree with
#: the exact eigenfunction's to about 1e-13 (test/test_mode_shape.py asserts 1e-10).
RITZ_BASIS = 10


def link_integrals(link: LinkParams, shape: str = "polynomial") -> LinkIntegrals:
    """The beam integrals of the Lagrangian for mode shape ``shape`` (module docstring).

    ``polynomial``: closed forms of eq. 3's phi (checked against quadrature in the tests);
    ``clamped_free``: :func:`clamped_free_integrals`. The link fields may be numpy arrays (one
    entry per batch member); the clamped-free integrals are then computed member by member.
    """
    if shape == "polynomial":
        return _polynomial_integrals(link)
    if shape != "clamped_free":
        raise ValueError(f"model.mode_shape must be one of {', '.join(MODE_SHAPES)}, got {shape!r}")
    fields = ("length", "hub_radius", "rho", "tip_mass", "EI")
    values = [np.asarray(getattr(link, f), dtype=float) for f in fields]
    if all(v.ndim == 0 for v in values):
        return clamped_free_integrals(*(float(v) for v in values))
    cols = np.broadcast_arrays(*values)
    rows = [clamped_free_integrals(*(float(c.flat[i]) for c in cols))
            for i in range(cols[0].size)]
    return LinkIntegrals(**{name: np.array([getattr(r, name) for r in rows]).reshape(cols[0].shape)
                            for name in LinkIntegrals.__dataclass_fields__})


@dataclass(frozen=True)
class RitzMode:
    """The clamped-free first mode as a polynomial in xi = x / L (phi in m^3, phi(L) = 2 L^3).

    ``phi`` and ``g`` (foreshortening, m^5) are Legendre series in xi on [0, 1]; ``frequency`` is the
    Rayleigh quotient of the mode (clamped hub), rad/s.
    """

    length: float
    phi: Legendre
    g: Legendre
    frequency: float

    def shape(self, x):
        """phi(x), m^3."""
        return self.phi(np.asarray(x) / self.length)

    def foreshortening(self, x):
        """g(x) = -1/2 int_0^x phi'^2, m^5."""
        return self.g(np.asarray(x) / self.length)


UNIT = [0.0, 1.0]


def _ritz_basis(n: int) -> list[Legendre]:
    """xi^2 P_j(2 xi - 1), j = 0..n-1: spans x^2..x^(n+1), all with y(0) = y'(0) = 0; the
    shifted Legendre factor keeps the Gram matrices far better conditioned than monomials."""
    xi2 = Polynomial([0.0, 0.0, 1.0]).convert(kind=Legendre, domain=UNIT)
    return [xi2 * Legendre.basis(j, domain=UNIT) for j in range(n)]


@lru_cache(maxsize=1)
def _unit_gauss(order: int = 2 * RITZ_BASIS) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1]; exact up to degree 2 order - 1, which
    covers every integrand of the Ritz mode (degree <= 2 (RITZ_BASIS + 1) + 1)."""
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * (x + 1.0), 0.5 * w


def _definite(p: Legendre) -> float:
    """int_0^1 p(xi) dxi, exact for a polynomial."""
    P = p.integ()
    return float(P(1.0) - P(0.0))


@lru_cache(maxsize=8)
def _ritz_gram(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gram matrices of the basis on [0, 1], independent of the link: (int psi_i psi_j,
    int psi_i'' psi_j'', psi_i(1), Legendre coefficients of psi_i as rows)."""
    basis = _ritz_basis(n)
    dd = [b.deriv(2) for b in basis]
    G0 = np.empty((n, n))
    G2 = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            G0[i, j] = G0[j, i] = _definite(basis[i] * basis[j])
            G2[i, j] = G2[j, i] = _definite(dd[i] * dd[j])
    end = np.array([b(1.0) for b in basis])
    width = max(len(b.coef) for b in basis)
    coef = np.zeros((n, width))
    for i, b in enumerate(basis):
        coef[i, :len(b.coef)] = b.coef
    return G0, G2, end, coef


@lru_cache(maxsize=256)
def clamped_free_mode(L: float, rho: float, Mt: float, EI: float,
                      n_basis: int = RITZ_BASIS) -> RitzMode:
    """First eigenmode of the Euler-Bernoulli beam clamped at x = 0 with a point tip mass Mt.

    Rayleigh-Ritz on the admissible polynomials of :func:`_ritz_basis` (they satisfy the
    geometric conditions y(0) = y'(0) = 0; the free-end conditions are natural): with
    xi = x / L, the stationary points of EI int y''^2 / (int rho_bar y^2) are the generalised
    eigenvectors of::

        K_ij = EI / L^3 int_0^1 psi_i'' psi_j'' dxi
        M_ij = rho L int_0^1 psi_i psi_j dxi + Mt psi_i(1) psi_j(1)

    Every integral is exact (antiderivatives of the Legendre series, which keep the Gram
    matrices' digits better than a power basis). The lowest eigenvector is the mode, scaled
    to phi(L) = 2 L^3 (eq. 3's tip value); its frequency is the mode's Rayleigh quotient.
    """
    from scipy.linalg import eigh  # here: the loop nodes import this module and start without scipy

    G0, G2, end, coef = _ritz_gram(n_basis)
    K = EI / L ** 3 * G2
    M = rho * L * G0 + Mt * np.outer(end, end)
    _, vec = eigh(K, M, subset_by_index=[0, 0])
    a = vec[:, 0]
    mode = Legendre(a @ coef, domain=UNIT)
    mode = mode * (2.0 * L ** 3 / float(mode(1.0)))
    dphi = mode.deriv()      # d phi / d xi = L phi'(x)
    g = (dphi * dphi * (-0.5 / L)).integ(lbnd=0.0)   # -1/2 int_0^x phi'^2 dx, in xi
    g = g - float(g(0.0))
    xq, wq = _unit_gauss()
    w2 = (EI / L ** 3 * np.sum(wq * mode.deriv(2)(xq) ** 2)
          / (rho * L * np.sum(wq * mode(xq) ** 2) + Mt * float(mode(1.0)) ** 2))
    return RitzMode(length=L, phi=mode, g=g, frequency=float(math.sqrt(w2)))


def clamped_free_integrals(L: float, r: float, rho: float, Mt: float, EI: float) -> LinkIntegrals:
    """The beam integrals of the Lagrangian with the clamped-free first mode phi (m^3).

    Parameters are the link's length L (m), hub radius r (m), mass per length rho (kg/m), tip
    mass Mt (kg) and bending stiffness EI (N m^2, stiffness_scale included). Integrals over
    x in [0, L] with rho_bar = rho + Mt delta(x - L) of the polynomial mode of
    :func:`clamped_free_mode` and its foreshortening g, by Gauss-Legendre quadrature (exact for
    these degrees; x = L xi, dx = L dxi, phi'' = phi_xi_xi / L^2).
    """
    mode = clamped_free_mode(float(L), float(rho), float(Mt), float(EI))
    xq, wq = _unit_gauss()
    ph, ddph, g = mode.phi(xq), mode.phi.deriv(2)(xq), mode.g(xq)
    arm = r + L * xq                                   # r + x on the nodes
    phL, gL = float(mode.phi(1.0)), float(mode.g(1.0))

    def mass_int(f: np.ndarray, tip: float) -> float:   # int rho_bar f dx
        return float(rho * L * np.sum(wq * f) + Mt * tip)

    Mqq = mass_int(ph * ph, phL * phL)
    return LinkIntegrals(
        J_beam=rho * (L ** 3 / 3 + r * L ** 2 + r ** 2 * L) + Mt * (r + L) ** 2,
        Mtq=mass_int(arm * ph, (r + L) * phL),
        Mqq=Mqq,
        Kqq=float(EI / L ** 3 * np.sum(wq * ddph ** 2)),
        Kc=-(Mqq + 2.0 * mass_int(arm * g, (r + L) * gL)),
        S0=rho * (r * L + L ** 2 / 2) + Mt * (r + L),
        Sphi=mass_int(ph, phL),
        phi_L=2.0 * L ** 3,    # the scaling of the mode (phL equals it to rounding)
    )


def _polynomial_integrals(link: LinkParams) -> LinkIntegrals:
    """Closed forms of the beam integrals of eq. 3's phi (checked against quadrature)."""
    L, r, rho, Mt = link.length, link.hub_radius, link.rho, link.tip_mass
    return LinkIntegrals(
        J_beam=rho * (L ** 3 / 3 + r * L ** 2 + r ** 2 * L) + Mt * (r + L) ** 2,
        Mtq=rho * (0.75 * r * L ** 4 + 0.55 * L ** 5) + 2.0 * Mt * (r + L) * L ** 3,
        Mqq=rho * 33.0 / 35.0 * L ** 7 + 4.0 * Mt * L ** 6,
        Kqq=12.0 * link.EI * L ** 3,
        Kc=L ** 5 * (15 * rho * L ** 2 + 105 * rho * L * r + 56 * Mt * L + 336 * Mt * r) / 70.0,
        S0=rho * (r * L + L ** 2 / 2) + Mt * (r + L),
        Sphi=rho * 0.75 * L ** 4 + 2.0 * Mt * L ** 3,
        phi_L=2.0 * L ** 3,
    )


def link_integrals_quadrature(link: LinkParams, order: int = 12) -> LinkIntegrals:
    """The same integrals by Gauss-Legendre quadrature of the definitions (independent check)."""
    L, r, rho, Mt = link.length, link.hub_radius, link.rho, link.tip_mass
    xg, wg = np.polynomial.legendre.leggauss(order)
    x = 0.5 * L * (xg + 1.0)
    w = 0.5 * L * wg

    def integral(f):  # int_0^L rho f dx + Mt f(L)
        return float(rho * np.sum(w * f(x)) + Mt * f(np.array(L)))

    ph = lambda s: phi(s, L)  # noqa: E731
    phi_xx = lambda s: 6.0 * L - 6.0 * s  # noqa: E731
    return LinkIntegrals(
        J_beam=integral(lambda s: (r + s) ** 2),
        Mtq=integral(lambda s: (r + s) * ph(s)),
        Mqq=integral(lambda s: ph(s) ** 2),
        Kqq=float(link.EI * np.sum(w * phi_xx(x) ** 2)),
        Kc=-(integral(lambda s: ph(s) ** 2) + 2.0 * integral(lambda s: (r + s) * foreshortening(s, L))),
        S0=integral(lambda s: r + s),
        Sphi=integral(ph),
        phi_L=float(ph(np.array(L))),
    )


@dataclass(frozen=True)
class FlexibleLinkModel:
    """Coefficients of eq. 3 for one parameter set, plus the linear-algebra views of them.

    Use :meth:`from_params`. ``Kc`` is zero when centrifugal stiffening is switched off.
    """

    J: float        # Jm + J_beam, kg m^2
    Mtq: float
    Mqq: float
    Kqq: float
    Kc: float
    cq: float       # modal damping, from structural_damping of the clamped mode
    bv: float
    cd: float
    form: str
    integrals: LinkIntegrals
    length: float
    mode_shape: str = "polynomial"

    @classmethod
    def from_params(cls, p: Params) -> "FlexibleLinkModel":
        I = link_integrals(p.link, p.model.mode_shape)
        cq = 2.0 * p.link.structural_damping * math.sqrt(I.Kqq * I.Mqq)
        Kc = I.Kc if p.model.centrifugal_stiffening else 0.0
        return cls(J=p.actuator.inertia + I.J_beam, Mtq=I.Mtq, Mqq=I.Mqq, Kqq=I.Kqq, Kc=Kc, cq=cq,
                   bv=p.actuator.viscous, cd=p.actuator.coulomb, form=p.model.form, integrals=I,
                   length=p.link.length, mode_shape=p.model.mode_shape)

    # -- eq. 3 matrices ---------------------------------------------------------------------
    def mass_matrix(self, q: float = 0.0) -> np.ndarray:
        """M(q); constant in the paper's form."""
        m11 = self.J - (self.Kc * q * q if self.form == "lagrangian" else 0.0)
        return np.array([[m11, self.Mtq], [self.Mtq, self.Mqq]])

    def damping_matrix(self) -> np.ndarray:
        """C = diag(bv, cq) (viscous hub friction, structural damping)."""
        return np.diag([self.bv, self.cq])

    def stiffness_matrix(self) -> np.ndarray:
        """K = diag(0, Kqq)."""
        return np.diag([0.0, self.Kqq])

    def centrifugal_matrix(self) -> np.ndarray:
        """Kc of eq. 3: multiplies theta_dot^2 in the stiffness, acts on q only."""
        return np.diag([0.0, self.Kc])

    def input_matrix(self) -> np.ndarray:
        """B: the motor torque acts on the theta row."""
        return np.array([1.0, 0.0])

    # -- derived figures --------------------------------------------------------------------
    @property
    def clamped_frequency(self) -> float:
        """Flexible mode with the hub held still, rad/s."""
        return math.sqrt(self.Kqq / self.Mqq)

    @property
    def hub_free_frequency(self) -> float:
        """Flexible mode with the hub free (no servo, no friction), rad/s."""
        return math.sqrt(self.Kqq / (self.Mqq - self.Mtq ** 2 / self.J))

    def modal_frequencies(self) -> np.ndarray:
        """Undamped frequencies of the pencil (K, M(0)) with a free hub, rad/s (0 = rigid body)."""
        w2 = np.linalg.eigvals(np.linalg.solve(self.mass_matrix(0.0), self.stiffness_matrix()))
        return np.sqrt(np.sort(np.abs(w2.real)))

    def tip_deflection(self, q):
        """Tip deflection phi(L) q, m."""
        return self.integrals.phi_L * q

    def energy(self, theta_dot: float, q: float, q_dot: float) -> float:
        """Kinetic plus strain energy of the Lagrangian, J."""
        m11 = self.J - self.Kc * q * q
        return (0.5 * m11 * theta_dot ** 2 + self.Mtq * theta_dot * q_dot
                + 0.5 * self.Mqq * q_dot ** 2 + 0.5 * self.Kqq * q * q)

    def linearized(self, kp: float = 0.0, kd: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Continuous state-space (A, B) about rest with state [theta, q, theta_dot, q_dot].

        With kp, kd the continuous PD loop is closed (B then maps theta_c); Coulomb friction is
        left out (it is not linearisable at rest).
        """
        M = self.mass_matrix(0.0)
        C = self.damping_matrix() + np.diag([kd, 0.0])
        K = self.stiffness_matrix() + np.diag([kp, 0.0])
        Minv = np.linalg.inv(M)
        A = np.zeros((4, 4))
        A[:2, 2:] = np.eye(2)
        A[2:, :2] = -Minv @ K
        A[2:, 2:] = -Minv @ C
        Bm = np.zeros(4)
        Bm[2:] = Minv @ np.array([1.0, 0.0]) * (kp if kp else 1.0)
        return A, Bm

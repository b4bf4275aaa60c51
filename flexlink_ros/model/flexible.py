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

``form='lagrangian'`` (the default) keeps the two O(q^2) terms of the theta row, so energy is
conserved exactly by the continuous model; ``form='paper'`` is eq. 3 as printed, with constant
M = [[J, Mtq], [Mtq, Mqq]], which drifts in energy at O(q^2 theta'). The default is the
consistent form because the simulator stands in for hardware, which conserves energy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


def link_integrals(link: LinkParams) -> LinkIntegrals:
    """Closed forms of the beam integrals (checked against quadrature in the tests)."""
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

    @classmethod
    def from_params(cls, p: Params) -> "FlexibleLinkModel":
        I = link_integrals(p.link)
        cq = 2.0 * p.link.structural_damping * math.sqrt(I.Kqq * I.Mqq)
        Kc = I.Kc if p.model.centrifugal_stiffening else 0.0
        return cls(J=p.actuator.inertia + I.J_beam, Mtq=I.Mtq, Mqq=I.Mqq, Kqq=I.Kqq, Kc=Kc, cq=cq,
                   bv=p.actuator.viscous, cd=p.actuator.coulomb, form=p.model.form, integrals=I,
                   length=p.link.length)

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

"""The link as N flexible modes: clamped-free eigenfunctions with a tip mass, or eq. 3's shape.

The link is an Euler-Bernoulli beam clamped to the hub at radius r, with a point tip mass Mt.
Its transverse deflection is y(x, t) = sum_i phi_i(x) q_i(t). Every mode is scaled so that
phi_i(L) = 2 L^3 (the tip value of eq. 3's phi = 3 L x^2 - x^3), so the q_i have the units of
eq. 3's q (1/m^2) and the tip deflection is 2 L^3 sum_i q_i.

Clamped-free eigenfunctions with a tip mass (no rotary inertia), beta^4 = rho omega^2 / EI,
mu = Mt / (rho L), z = beta L, from y(0) = y'(0) = 0, EI y''(L) = 0, EI y'''(L) = -Mt omega^2 y(L)::

    1 + cos z cosh z + mu z (cos z sinh z - sin z cosh z) = 0
    phi(x) = cosh bx - cos bx - s (sinh bx - sin bx),   s = (cosh z + cos z) / (sinh z + sin z)

They are orthogonal in the mass inner product int rho_bar phi_i phi_j (rho_bar includes the tip
mass), so the modal mass and stiffness matrices are diagonal. The coefficients of the Lagrangian
(kinetic energy to second order in q, foreshortening u(x) = sum_ij g_ij(x) q_i q_j with
g_ij = -1/2 int_0^x phi_i' phi_j')::

    T = 1/2 (J - q^T Kc q) theta'^2 + theta' m^T q' + 1/2 q'^T M q'
    m_i = int rho_bar (r + x) phi_i,  M_ij = int rho_bar phi_i phi_j,  K_ij = EI int phi_i'' phi_j''
    Kc_ij = -(M_ij + 2 int rho_bar (r + x) g_ij),  G_ij = int rho_bar g_ij (gravity)

All integrals are Gauss-Legendre quadratures of these definitions; the foreshortening ones are
integrated by parts, int w g_ij = -1/2 int W phi_i' phi_j' with W(x) = int_x^L w (the tip mass
included), so no nested quadrature is needed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..params import LinkParams

MAX_MODES = 4
QUADRATURE_ORDER = 64


def frequency_function(z: float, mu: float) -> float:
    """Clamped-free frequency equation with tip mass, divided by cosh z (bounded for large z)."""
    return (1.0 / math.cosh(z) + math.cos(z)
            + mu * z * (math.cos(z) * math.tanh(z) - math.sin(z)))


def clamped_free_roots(mu: float, n: int) -> np.ndarray:
    """The first n roots z_i = beta_i L of the frequency equation (mu = Mt / (rho L)).

    Brackets by a scan in steps of 0.01 (the roots are spaced by about pi), refined by Brent.
    """
    # imported here: every node imports this package, and scipy.optimize costs about 1 s of
    # start-up per process; only a hardware-grade plant needs it
    from scipy.optimize import brentq
    roots = []
    z, f = 1e-6, frequency_function(1e-6, mu)
    while len(roots) < n:
        z1 = z + 0.01
        f1 = frequency_function(z1, mu)
        if f == 0.0:
            roots.append(z)
        elif f * f1 < 0.0:
            roots.append(brentq(frequency_function, z, z1, args=(mu,), xtol=1e-15, rtol=1e-15))
        z, f = z1, f1
    return np.array(roots)


def _clamped_free_shape(z: float, L: float):
    """phi, phi', phi'' of one eigenfunction (unscaled) as functions of x."""
    b = z / L
    s = (math.cosh(z) + math.cos(z)) / (math.sinh(z) + math.sin(z))

    def phi(x):
        bx = b * x
        return np.cosh(bx) - np.cos(bx) - s * (np.sinh(bx) - np.sin(bx))

    def dphi(x):
        bx = b * x
        return b * (np.sinh(bx) + np.sin(bx) - s * (np.cosh(bx) - np.cos(bx)))

    def ddphi(x):
        bx = b * x
        return b * b * (np.cosh(bx) + np.cos(bx) - s * (np.sinh(bx) + np.sin(bx)))
    return phi, dphi, ddphi


def _polynomial_shape(L: float):
    """Eq. 3's assumed mode phi = 3 L x^2 - x^3 and its derivatives."""
    return (lambda x: 3.0 * L * x ** 2 - x ** 3, lambda x: 6.0 * L * x - 3.0 * x ** 2,
            lambda x: 6.0 * L - 6.0 * x)


@dataclass(frozen=True)
class ModalBeam:
    """Modal coefficients of the link (SI; q in 1/m^2, phi_L = 2 L^3 for every mode).

    Attributes are numpy arrays over the modes (vectors) or mode pairs (matrices).
    """

    shape: str
    n: int
    roots: np.ndarray        # z_i = beta_i L (clamped_free), empty for polynomial
    J_beam: float            # int rho_bar (r + x)^2, kg m^2
    S0: float                # int rho_bar (r + x), kg m (gravity on the hub)
    m: np.ndarray            # hub coupling int rho_bar (r + x) phi_i, kg m^4
    M: np.ndarray            # modal mass matrix, kg m^6
    K: np.ndarray            # modal stiffness matrix EI int phi_i'' phi_j'', N m^5
    Kc: np.ndarray           # centrifugal / foreshortening matrix, kg m^6
    G: np.ndarray            # int rho_bar g_ij (gravity on the foreshortening), kg m^5
    s: np.ndarray            # int rho_bar phi_i (gravity on the modes), kg m^3
    phi_L: float             # tip value of every mode, m^3

    @property
    def clamped_frequencies(self) -> np.ndarray:
        """Modal frequencies with the hub held, rad/s (sqrt of K_ii / M_ii)."""
        return np.sqrt(np.diag(self.K) / np.diag(self.M))

    def hub_free_frequencies(self, J_hub: float) -> np.ndarray:
        """Flexible frequencies with a free hub of inertia J_hub (motor + clamp), rad/s."""
        n = self.n
        Mfull = np.zeros((n + 1, n + 1))
        Mfull[0, 0] = J_hub + self.J_beam
        Mfull[0, 1:] = Mfull[1:, 0] = self.m
        Mfull[1:, 1:] = self.M
        Kfull = np.zeros((n + 1, n + 1))
        Kfull[1:, 1:] = self.K
        from scipy.linalg import eigh
        w2 = eigh(Kfull, Mfull, eigvals_only=True)
        return np.sqrt(np.sort(np.abs(w2))[1:])


def modal_beam(link: LinkParams, n_modes: int, shape: str = "clamped_free",
               order: int = QUADRATURE_ORDER) -> ModalBeam:
    """Build the modal model of the link.

    Parameters
    ----------
    link : LinkParams
        Length L, rho, EI (with stiffness_scale), hub radius r, tip mass Mt.
    n_modes : int
        1..4 for clamped_free; 1 for polynomial.
    shape : {'clamped_free', 'polynomial'}
    order : int
        Gauss-Legendre points on [0, L].
    """
    if not 1 <= n_modes <= MAX_MODES:
        raise ParameterError(f"must be 1..{MAX_MODES}", field="hardware.modes", value=n_modes)
    if shape == "polynomial" and n_modes != 1:
        raise ParameterError("mode_shape polynomial (eq. 3's phi) has one mode: set "
                             "hardware.modes: 1", field="hardware.modes", value=n_modes)
    L, r, rho, Mt, EI = link.length, link.hub_radius, link.rho, link.tip_mass, link.EI
    phi_L = 2.0 * L ** 3
    if shape == "clamped_free":
        roots = clamped_free_roots(Mt / (rho * L), n_modes)
        shapes = []
        for z in roots:
            f, df, ddf = _clamped_free_shape(float(z), L)
            c = phi_L / float(f(np.array(L)))
            shapes.append((lambda x, f=f, c=c: c * f(x), lambda x, f=df, c=c: c * f(x),
                           lambda x, f=ddf, c=c: c * f(x)))
    elif shape == "polynomial":
        roots = np.array([])
        shapes = [_polynomial_shape(L)]
    else:
        raise ParameterError("must be clamped_free or polynomial", field="hardware.mode_shape",
                             value=shape)
    xg, wg = np.polynomial.legendre.leggauss(order)
    x = 0.5 * L * (xg + 1.0)
    w = 0.5 * L * wg
    P = np.array([sh[0](x) for sh in shapes])      # (n, order)
    dP = np.array([sh[1](x) for sh in shapes])
    ddP = np.array([sh[2](x) for sh in shapes])
    PL = np.array([float(sh[0](np.array(L))) for sh in shapes])

    def mass_int(f):  # int rho_bar f = rho int f + Mt f(L), f given on the nodes and at L
        fx, fL = f
        return rho * np.sum(w * fx, axis=-1) + Mt * fL

    arm = r + x
    J_beam = float(mass_int(((arm ** 2), (r + L) ** 2)))
    S0 = float(mass_int((arm, r + L)))
    m = mass_int((arm * P, (r + L) * PL))
    M = rho * (P * w) @ P.T + Mt * np.outer(PL, PL)
    K = EI * (ddP * w) @ ddP.T
    # W(x) = int_x^L w rho_bar: for w = (r + x) and w = 1
    W_arm = rho * (r * (L - x) + 0.5 * (L ** 2 - x ** 2)) + Mt * (r + L)
    W_one = rho * (L - x) + Mt
    H = -0.5 * (dP * (w * W_arm)) @ dP.T        # int rho_bar (r + x) g_ij
    G = -0.5 * (dP * (w * W_one)) @ dP.T        # int rho_bar g_ij
    Kc = -(M + 2.0 * H)
    s = mass_int((P, PL))
    return ModalBeam(shape=shape, n=n_modes, roots=np.asarray(roots), J_beam=J_beam, S0=S0,
                     m=np.asarray(m), M=M, K=K, Kc=Kc, G=G, s=np.asarray(s), phi_L=phi_L)

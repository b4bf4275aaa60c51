"""A finite-element model of the link: an independent check of the modal model (modes.py).

About 50-100 elements converge the four lowest frequencies to 1e-7; far more lose digits to
the conditioning of the generalised eigenproblem (stiffness grows as n^4).

Euler-Bernoulli beam, ``n_elements`` cubic Hermite elements (nodal deflection and slope),
consistent mass; the tip mass is a point mass on the last deflection. Clamped at the hub
(x = 0) for the clamped frequencies; with the hub free, the generalised coordinates are the hub
angle theta and the nodal deflections, the deflection of a beam point being (r + x) theta + y(x),
and the hub carries the motor inertia. Element matrices (length l, standard textbook forms)::

    K_e = EI / l^3 [[12, 6l, -12, 6l], [6l, 4l^2, -6l, 2l^2], [-12, -6l, 12, -6l], [6l, 2l^2, -6l, 4l^2]]
    M_e = rho l / 420 [[156, 22l, 54, -13l], [22l, 4l^2, 13l, -3l^2], [54, 13l, 156, -22l],
                       [-13l, -3l^2, -22l, 4l^2]]
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import eigh

from ..params import LinkParams


def beam_matrices(link: LinkParams, n_elements: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, K, R) of the whole beam, DOFs [w0, w0', w1, w1', ...]; R is the rigid rotation
    (r + x_k, 1) of the nodes about the motor axis."""
    L, rho, EI, Mt, r = link.length, link.rho, link.EI, link.tip_mass, link.hub_radius
    l = L / n_elements
    ke = EI / l ** 3 * np.array([[12, 6 * l, -12, 6 * l], [6 * l, 4 * l * l, -6 * l, 2 * l * l],
                                 [-12, -6 * l, 12, -6 * l], [6 * l, 2 * l * l, -6 * l, 4 * l * l]])
    me = rho * l / 420.0 * np.array([[156, 22 * l, 54, -13 * l], [22 * l, 4 * l * l, 13 * l, -3 * l * l],
                                     [54, 13 * l, 156, -22 * l],
                                     [-13 * l, -3 * l * l, -22 * l, 4 * l * l]])
    nd = 2 * (n_elements + 1)
    M = np.zeros((nd, nd))
    K = np.zeros((nd, nd))
    for e in range(n_elements):
        s = slice(2 * e, 2 * e + 4)
        M[s, s] += me
        K[s, s] += ke
    M[nd - 2, nd - 2] += Mt
    x = np.linspace(0.0, L, n_elements + 1)
    R = np.empty(nd)
    R[0::2] = r + x
    R[1::2] = 1.0
    return M, K, R


def clamped_frequencies(link: LinkParams, n_elements: int = 60, n: int = 4) -> np.ndarray:
    """Lowest n frequencies of the link clamped at the hub, rad/s."""
    M, K, _ = beam_matrices(link, n_elements)
    w2 = eigh(K[2:, 2:], M[2:, 2:], eigvals_only=True, subset_by_index=[0, n - 1])
    return np.sqrt(w2)


def hub_free_frequencies(link: LinkParams, J_hub: float, n_elements: int = 60,
                         n: int = 4) -> np.ndarray:
    """Lowest n flexible frequencies with a free hub of inertia J_hub (motor + clamp), rad/s."""
    M, K, R = beam_matrices(link, n_elements)
    nf = M.shape[0] - 2
    Mg = np.zeros((nf + 1, nf + 1))
    Mg[0, 0] = J_hub + R @ M @ R
    Mg[0, 1:] = Mg[1:, 0] = (M @ R)[2:]
    Mg[1:, 1:] = M[2:, 2:]
    Kg = np.zeros_like(Mg)
    Kg[1:, 1:] = K[2:, 2:]
    w2 = eigh(Kg, Mg, eigvals_only=True, subset_by_index=[0, n])
    return np.sqrt(np.abs(w2[1:]))

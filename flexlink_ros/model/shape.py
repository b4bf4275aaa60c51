"""The deflected shape of the link from the modal state, for display (no ROS import).

Assumed-mode kinematics of :mod:`flexlink_ros.model.flexible`: a point at arc length s along
the link (clamped at the hub radius r) sits, in the frame that turns with the hub, at
x = r + s + g(s) q^2 (foreshortening, :func:`~flexlink_ros.model.flexible.foreshortening`) and
y = phi(s) q (:func:`~flexlink_ros.model.flexible.phi`), with q the modal coordinate (1/m^2).
With ``mode_shape='clamped_free'`` phi and g are those of the Ritz mode
(:func:`~flexlink_ros.model.flexible.clamped_free_mode`).
"""
from __future__ import annotations

import numpy as np

from ..params import LinkParams
from .flexible import clamped_free_mode, foreshortening, phi


def link_shape(link: LinkParams, q: float, points: int = 21,
               mode_shape: str = "polynomial") -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of ``points`` points from the clamp to the tip in the hub frame, m.

    Parameters
    ----------
    link : LinkParams
        Length L and hub radius r.
    q : float
        Modal coordinate of the deflection, 1/m^2 (the tip deflection is phi(L) q, m).
    points : int
        Number of points along the link (>= 2).
    mode_shape : {'polynomial', 'clamped_free'}
        ``model.mode_shape`` of the model whose q this is.
    """
    s = np.linspace(0.0, link.length, max(2, int(points)))
    if mode_shape == "clamped_free":
        mode = clamped_free_mode(link.length, link.rho, link.tip_mass, link.EI)
        return link.hub_radius + s + mode.foreshortening(s) * q * q, mode.shape(s) * q
    x = link.hub_radius + s + foreshortening(s, link.length) * q * q
    y = phi(s, link.length) * q
    return x, y

"""The deflected shape of the link from the modal state, for display (no ROS import).

Assumed-mode kinematics of :mod:`flexlink_ros.model.flexible`: a point at arc length s along
the link (clamped at the hub radius r) sits, in the frame that turns with the hub, at
x = r + s + g(s) q^2 (foreshortening, :func:`~flexlink_ros.model.flexible.foreshortening`) and
y = phi(s) q (:func:`~flexlink_ros.model.flexible.phi`), with q the modal coordinate (1/m^2).
"""
from __future__ import annotations

import numpy as np

from ..params import LinkParams
from .flexible import foreshortening, phi


def link_shape(link: LinkParams, q: float, points: int = 21) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of ``points`` points from the clamp to the tip in the hub frame, m.

    Parameters
    ----------
    link : LinkParams
        Length L and hub radius r.
    q : float
        Modal coordinate of the deflection, 1/m^2 (the tip deflection is phi(L) q, m).
    points : int
        Number of points along the link (>= 2).
    """
    s = np.linspace(0.0, link.length, max(2, int(points)))
    x = link.hub_radius + s + foreshortening(s, link.length) * q * q
    y = phi(s, link.length) * q
    return x, y

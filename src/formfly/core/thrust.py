"""Measures of a thrust sequence: fuel and include angles (Wu et al. 2010, Eq. 21).

Pure functions on node thrust accelerations a_k (m/s², shape (n, 3)).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def node_weights(n: int, hold: str) -> Array:
    """Quadrature weights of node thrusts over the horizon, in units of Δt.

    ``zoh``: a_k acts for a whole interval, weight 1. ``foh``: the trapezoid rule, ½ at both ends.
    """
    w = np.ones(n)
    if hold == "foh":
        w[[0, -1]] = 0.5
    return w


def delta_v(a: ArrayLike, dt: float, hold: str = "zoh") -> float:
    """Δv = Σ_k w_k |a_k| Δt, m/s: the fuel the node thrusts command (Wu et al. 2010, Eq. 46)."""
    a = np.asarray(a, dtype=float)
    return float(node_weights(len(a), hold) @ np.linalg.norm(a, axis=1) * dt)


def include_angles(a: ArrayLike, threshold: float) -> Array:
    """Angle between successive thrust vectors, rad, where both are on (Eq. 21).

    Parameters
    ----------
    a : (n, 3) array_like
        Node thrust accelerations.
    threshold : float
        A node is *on* when |a_k| > threshold (same unit as a).

    Returns
    -------
    (n − 1,) ndarray
        θ_k = ∠(a_k, a_{k−1}) for k = 1 … n−1; NaN where either node is off.
    """
    a = np.asarray(a, dtype=float)
    on = np.sqrt(np.einsum("ij,ij->i", a, a)) > threshold
    both = on[1:] & on[:-1]
    # atan2(|a×b|, a·b) is accurate at small angles, where arccos of the cosine is not (the
    # cross product by components: np.cross costs five times as much on rows of three)
    (x1, y1, z1), (x0, y0, z0) = a[1:].T, a[:-1].T
    cx, cy, cz = y1 * z0 - z1 * y0, z1 * x0 - x1 * z0, x1 * y0 - y1 * x0
    theta = np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), x1 * x0 + y1 * y0 + z1 * z0)
    return np.where(both, theta, np.nan)


def angle_between(u: ArrayLike, v: ArrayLike) -> float:
    """Angle between two (3,) vectors, rad (atan2 form; on floats: numpy's cross and norm
    cost tens of µs on 3-vectors)."""
    u1, u2, u3 = np.asarray(u, dtype=float).tolist()
    v1, v2, v3 = np.asarray(v, dtype=float).tolist()
    c1, c2, c3 = u2 * v3 - u3 * v2, u3 * v1 - u1 * v3, u1 * v2 - u2 * v1
    return math.atan2(math.sqrt(c1 * c1 + c2 * c2 + c3 * c3), u1 * v1 + u2 * v2 + u3 * v3)

"""Quasi-nonsingular relative orbital elements (ROE) ↔ the deputy's classical elements.

D'Amico, *Autonomous Formation Flying in Low Earth Orbit*, PhD thesis, TU Delft (2010),
Ch. 2, the quasi-nonsingular ROE (also D'Amico & Montenbruck, J. Guid. Control Dyn. 29(3),
2006, 554–563). For a chief with elements (a, e, i, Ω, ω, M) and a deputy with (a_d, e_d,
i_d, Ω_d, ω_d, M_d), u = ω + M the mean argument of latitude:

    δa   = (a_d − a) / a
    δλ   = (u_d − u) + (Ω_d − Ω) cos i
    δe_x = e_d cos ω_d − e cos ω
    δe_y = e_d sin ω_d − e sin ω
    δi_x = i_d − i
    δi_y = (Ω_d − Ω) sin i

The map is exact (a change of coordinates, not a linearization) and nonsingular for a circular
chief; it is singular for an equatorial one (sin i = 0: Ω_d − Ω = δi_y / sin i). The ROE
describe the relative orbit's geometry to first order in their size: for a near-circular chief
the relative motion in the chief's RM frame is, with φ = u − arg δe and θ = u − arg δi,

    x ≈ a (δa − |δe| cos φ),   y ≈ a (δλ + 2 |δe| sin φ),   z ≈ a |δi| sin θ,

a bounded (closed) relative orbit when δa = 0: the deputy's period is the chief's.

Units: a in m, angles in rad; here the ROE are *dimensional*, ``roe_m`` = a × [δa, δλ, δe_x,
δe_y, δi_x, δi_y], m. Element vectors are ordered [a, e, i, Ω, ω, M] (the order of the
``brahe`` package's ``state_oe_to_roe``, whose ROE are the dimensionless ones). Functions
broadcast over leading dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

_TWO_PI = 2.0 * np.pi


def _wrap_pi(angle: Array) -> Array:
    """An angle in [−π, π), rad."""
    return np.remainder(angle + np.pi, _TWO_PI) - np.pi


def elements_to_roe(chief_oe: ArrayLike, target_oe: ArrayLike) -> Array:
    """Dimensional quasi-nonsingular ROE of a deputy relative to a chief (D'Amico 2010, Ch. 2).

    Parameters
    ----------
    chief_oe, target_oe : (..., 6) array_like
        Classical elements [a (m), e, i, Ω, ω, M (rad)] of the chief and of the deputy.

    Returns
    -------
    (..., 6) ndarray
        a × [δa, δλ, δe_x, δe_y, δi_x, δi_y], m, with δλ and the node difference Ω_d − Ω in it
        wrapped to [−π, π).
    """
    c = np.asarray(chief_oe, dtype=float)
    d = np.asarray(target_oe, dtype=float)
    a, e, i, raan, argp, m = np.moveaxis(c, -1, 0)
    a_d, e_d, i_d, raan_d, argp_d, m_d = np.moveaxis(d, -1, 0)
    d_raan = _wrap_pi(raan_d - raan)
    roe = np.stack(
        [
            (a_d - a) / a,
            _wrap_pi((argp_d + m_d) - (argp + m) + d_raan * np.cos(i)),
            e_d * np.cos(argp_d) - e * np.cos(argp),
            e_d * np.sin(argp_d) - e * np.sin(argp),
            i_d - i,
            d_raan * np.sin(i),
        ],
        axis=-1,
    )
    return a[..., None] * roe


def roe_to_elements(chief_oe: ArrayLike, roe_m: ArrayLike) -> Array:
    """The deputy's classical elements from the chief's and dimensional ROE (inverse of
    :func:`elements_to_roe`).

        a_d = a (1 + δa),   i_d = i + δi_x,   Ω_d = Ω + δi_y / sin i,
        e_d (cos ω_d, sin ω_d) = e (cos ω, sin ω) + (δe_x, δe_y),
        M_d = u + δλ − (Ω_d − Ω) cos i − ω_d.

    Parameters
    ----------
    chief_oe : (..., 6) array_like
        [a (m), e, i, Ω, ω, M (rad)] of the chief; sin i ≠ 0 (the map is singular for an
        equatorial chief).
    roe_m : (..., 6) array_like
        a × [δa, δλ, δe_x, δe_y, δi_x, δi_y], m.

    Returns
    -------
    (..., 6) ndarray
        [a_d (m), e_d, i_d, Ω_d, ω_d, M_d (rad)], Ω_d, ω_d and M_d in [0, 2π); ω_d = 0 when
        e_d = 0.
    """
    c = np.asarray(chief_oe, dtype=float)
    a, e, i, raan, argp, m = np.moveaxis(c, -1, 0)
    da, dl, dex, dey, dix, diy = np.moveaxis(np.asarray(roe_m, dtype=float) / a[..., None], -1, 0)
    ex, ey = e * np.cos(argp) + dex, e * np.sin(argp) + dey
    argp_d = np.arctan2(ey, ex)
    d_raan = diy / np.sin(i)
    u_d = argp + m + dl - d_raan * np.cos(i)
    return np.stack(
        [
            a * (1.0 + da),
            np.hypot(ex, ey),
            i + dix,
            np.remainder(raan + d_raan, _TWO_PI),
            np.remainder(argp_d, _TWO_PI),
            np.remainder(u_d - argp_d, _TWO_PI),
        ],
        axis=-1,
    )

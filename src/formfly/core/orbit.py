"""Two-body orbit geometry on plain arrays: elements ↔ ECI state, Kepler propagation, RM frame.

Wu et al. (2010) §2. Textbook reference for the element conversions and Kepler's
equation: Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed. (2013),
Algorithms 2 (KepEqtnE), 9 (RV2COE) and 10 (COE2RV); Curtis, *Orbital Mechanics for
Engineering Students*, §2 and §4 for the RM (Hill) frame.

Units: m, m/s, rad, s; μ in m³/s². Functions broadcast over leading dimensions. Elliptic orbits
only (0 ≤ e < 1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def mean_to_eccentric(mean_anomaly: ArrayLike, e: ArrayLike, tol: float = 1e-14) -> Array:
    """Solve Kepler's equation M = E − e sin E for E by Newton's method (Vallado Alg. 2).

    Parameters
    ----------
    mean_anomaly : array_like
        Mean anomaly M, rad (any real value).
    e : array_like
        Eccentricity, 0 ≤ e < 1.
    tol : float
        Convergence tolerance on |ΔE|, rad.

    Returns
    -------
    ndarray
        Eccentric anomaly E, rad, in the same revolution as M.
    """
    m = np.asarray(mean_anomaly, dtype=float)
    e = np.asarray(e, dtype=float)
    # Reduce to [-π, π) for a robust start, restore the revolution count afterwards.
    m_wrapped = np.remainder(m + np.pi, 2.0 * np.pi) - np.pi
    # Vallado's start, E₀ = M ± e, converges for every elliptic e.
    ecc = m_wrapped + np.where(m_wrapped < 0.0, -e, e)
    for _ in range(60):
        f = ecc - e * np.sin(ecc) - m_wrapped
        step = f / (1.0 - e * np.cos(ecc))
        ecc = ecc - step
        if np.all(np.abs(step) < tol):
            break
    return ecc + (m - m_wrapped)


def eccentric_to_true(ecc_anomaly: ArrayLike, e: ArrayLike) -> Array:
    """True anomaly ν from eccentric anomaly E: tan(ν/2) = √((1+e)/(1−e)) tan(E/2)."""
    E = np.asarray(ecc_anomaly, dtype=float)
    e = np.asarray(e, dtype=float)
    nu = 2.0 * np.arctan2(np.sqrt(1.0 + e) * np.sin(E / 2.0), np.sqrt(1.0 - e) * np.cos(E / 2.0))
    # Keep the revolution of E so that ν(t) is continuous along a propagation.
    return nu + 2.0 * np.pi * np.round((E - nu) / (2.0 * np.pi))


def true_to_eccentric(true_anomaly: ArrayLike, e: ArrayLike) -> Array:
    """Eccentric anomaly E from true anomaly ν (inverse of :func:`eccentric_to_true`)."""
    nu = np.asarray(true_anomaly, dtype=float)
    e = np.asarray(e, dtype=float)
    E = 2.0 * np.arctan2(np.sqrt(1.0 - e) * np.sin(nu / 2.0), np.sqrt(1.0 + e) * np.cos(nu / 2.0))
    return E + 2.0 * np.pi * np.round((nu - E) / (2.0 * np.pi))


def mean_to_true(mean_anomaly: ArrayLike, e: ArrayLike) -> Array:
    """True anomaly ν from mean anomaly M (Kepler's equation, then the half-angle relation)."""
    return eccentric_to_true(mean_to_eccentric(mean_anomaly, e), e)


def true_to_mean(true_anomaly: ArrayLike, e: ArrayLike) -> Array:
    """Mean anomaly M = E − e sin E from true anomaly ν."""
    E = true_to_eccentric(true_anomaly, e)
    return E - np.asarray(e, dtype=float) * np.sin(E)


def perifocal_to_eci_matrix(i: ArrayLike, raan: ArrayLike, argp: ArrayLike) -> Array:
    """Direction-cosine matrix [P Q W] from perifocal to ECI components, R3(−Ω) R1(−i) R3(−ω).

    Returns
    -------
    (..., 3, 3) ndarray
        Columns P (to perigee), Q, W (orbit normal).
    """
    i, raan, argp = (np.asarray(x, dtype=float) for x in (i, raan, argp))
    cO, sO = np.cos(raan), np.sin(raan)
    cw, sw = np.cos(argp), np.sin(argp)
    ci, si = np.cos(i), np.sin(i)
    P = np.stack([cO * cw - sO * sw * ci, sO * cw + cO * sw * ci, sw * si], axis=-1)
    Q = np.stack([-cO * sw - sO * cw * ci, -sO * sw + cO * cw * ci, cw * si], axis=-1)
    W = np.stack([sO * si, -cO * si, ci * np.ones_like(cO)], axis=-1)
    return np.stack([P, Q, W], axis=-1)


def elements_to_rv(
    mu: float,
    a: ArrayLike,
    e: ArrayLike,
    i: ArrayLike,
    raan: ArrayLike,
    argp: ArrayLike,
    true_anomaly: ArrayLike,
) -> tuple[Array, Array]:
    """ECI position and velocity from classical elements (Vallado Alg. 10, COE2RV).

    Parameters
    ----------
    mu : float
        Gravitational parameter, m³/s².
    a, e, i, raan, argp, true_anomaly : array_like
        Semimajor axis (m), eccentricity, inclination, right ascension of the ascending node,
        argument of perigee, true anomaly (rad). Broadcast together.

    Returns
    -------
    r, v : (..., 3) ndarray
        Position (m) and velocity (m/s) in ECI.
    """
    a, e, nu = (np.asarray(x, dtype=float) for x in (a, e, true_anomaly))
    p = a * (1.0 - e**2)
    radius = p / (1.0 + e * np.cos(nu))
    sqrt_mu_p = np.sqrt(mu / p)
    pqw = perifocal_to_eci_matrix(i, raan, argp)
    r_pf = np.stack([radius * np.cos(nu), radius * np.sin(nu), np.zeros_like(radius)], axis=-1)
    v_pf = np.stack(
        [-sqrt_mu_p * np.sin(nu), sqrt_mu_p * (e + np.cos(nu)), np.zeros_like(radius)], axis=-1
    )
    r = np.einsum("...ij,...j->...i", pqw, r_pf)
    v = np.einsum("...ij,...j->...i", pqw, v_pf)
    return r, v


def rv_to_elements(
    mu: float, r: ArrayLike, v: ArrayLike, tol: float = 1e-11
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """Classical elements from an ECI state (Vallado Alg. 9, RV2COE), elliptic orbits.

    Singular cases follow Vallado's convention so that the round trip through
    :func:`elements_to_rv` closes: for an equatorial orbit (i below ``tol``) Ω = 0 and the node
    line is ECI x; for a circular orbit (e below ``tol``) ω = 0 and ν is measured from the node
    line (argument of latitude).

    Returns
    -------
    a, e, i, raan, argp, true_anomaly : ndarray
        m and rad; Ω, ω, ν in [0, 2π).
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    rn = np.linalg.norm(r, axis=-1)
    v2 = np.sum(v * v, axis=-1)
    h = np.cross(r, v)
    hn = np.linalg.norm(h, axis=-1)
    h_hat = h / hn[..., None]
    a = 1.0 / (2.0 / rn - v2 / mu)
    e_vec = ((v2 - mu / rn)[..., None] * r - np.sum(r * v, axis=-1)[..., None] * v) / mu
    e = np.linalg.norm(e_vec, axis=-1)
    # atan2, not arccos(h_z / h): arccos loses the inclination of a near-equatorial orbit
    i = np.arctan2(np.hypot(h[..., 0], h[..., 1]), h[..., 2])
    node = np.stack([-h[..., 1], h[..., 0], np.zeros_like(hn)], axis=-1)
    node_n = np.linalg.norm(node, axis=-1)
    equatorial = node_n < tol * hn
    node_hat = np.where(
        equatorial[..., None],
        np.array([1.0, 0.0, 0.0]),
        node / np.where(equatorial, 1.0, node_n)[..., None],
    )
    raan = np.where(equatorial, 0.0, np.arctan2(node_hat[..., 1], node_hat[..., 0]))
    circular = e < tol
    e_hat = np.where(circular[..., None], node_hat, e_vec / np.where(circular, 1.0, e)[..., None])

    def angle(frm: Array, to: Array) -> Array:
        sin = np.sum(np.cross(frm, to) * h_hat, axis=-1)
        cos = np.sum(frm * to, axis=-1)
        return np.remainder(np.arctan2(sin, cos), 2.0 * np.pi)

    argp = np.where(circular, 0.0, angle(node_hat, e_hat))
    nu = angle(e_hat, r / rn[..., None])
    return a, e, i, np.remainder(raan, 2.0 * np.pi), argp, nu


def kepler_propagate(
    mu: float,
    a: float,
    e: float,
    i: float,
    raan: float,
    argp: float,
    mean_anomaly0: float,
    t: ArrayLike,
) -> tuple[Array, Array]:
    """ECI states of a Keplerian orbit at times t, vectorized: M(t) = M₀ + n t, n = √(μ/a³).

    Parameters
    ----------
    mu : float
        m³/s².
    a, e, i, raan, argp, mean_anomaly0 : float
        Elements at t = 0 (m, rad).
    t : array_like
        Times since epoch, s, any shape.

    Returns
    -------
    r, v : (..., 3) ndarray
        ECI position (m) and velocity (m/s) at each time.
    """
    t = np.asarray(t, dtype=float)
    n = np.sqrt(mu / a**3)
    nu = mean_to_true(mean_anomaly0 + n * t, e)
    return elements_to_rv(mu, a, e, i, raan, argp, nu)


def radial_state(
    mu: float, a: float, e: float, mean_anomaly0: float, t: ArrayLike
) -> tuple[Array, Array, Array, Array]:
    """Chief radius and orbit rate at times t, from the true anomaly alone.

    R = p / (1 + e cos ν), Ṙ = √(μ/p) e sin ν, ω_o = θ̇ = h / R², ω̇_o = −2 Ṙ ω_o / R.

    Returns
    -------
    R, R_dot, omega_o, omega_o_dot : ndarray
        m, m/s, rad/s, rad/s².
    """
    nu = mean_to_true(mean_anomaly0 + np.sqrt(mu / a**3) * np.asarray(t, dtype=float), e)
    p = a * (1.0 - e**2)
    h = np.sqrt(mu * p)
    radius = p / (1.0 + e * np.cos(nu))
    radius_dot = np.sqrt(mu / p) * e * np.sin(nu)
    omega_o = h / radius**2
    return radius, radius_dot, omega_o, -2.0 * radius_dot * omega_o / radius


def rm_matrix(r: ArrayLike, v: ArrayLike) -> Array:
    """Direction-cosine matrix C_RM←ECI of the chief's RM (Hill) frame (guide, "Conventions").

    Rows: x̂ = R/|R| (radial out), ŷ = ẑ × x̂, ẑ = h/|h| (orbit normal).

    Parameters
    ----------
    r, v : (..., 3) array_like
        Chief ECI position and velocity.

    Returns
    -------
    (..., 3, 3) ndarray
        v_RM = C @ v_ECI.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    x_hat = r / np.linalg.norm(r, axis=-1, keepdims=True)
    h = np.cross(r, v)
    z_hat = h / np.linalg.norm(h, axis=-1, keepdims=True)
    y_hat = np.cross(z_hat, x_hat)
    return np.stack([x_hat, y_hat, z_hat], axis=-2)


def orbit_rate(r: ArrayLike, v: ArrayLike) -> tuple[Array, Array]:
    """Orbit rate ω_o = |h| / R² and its rate ω̇_o = −2 Ṙ ω_o / R, from the chief's ECI state."""
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    rn = np.linalg.norm(r, axis=-1)
    omega = np.linalg.norm(np.cross(r, v), axis=-1) / rn**2
    r_dot = np.sum(r * v, axis=-1) / rn
    return omega, -2.0 * r_dot * omega / rn


def rm_frame_motion(
    r: ArrayLike, v: ArrayLike, a: ArrayLike, jerk: ArrayLike
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """Motion of the chief's RM frame for any chief acceleration (docs/closed_loop.md).

    The frame x̂ = r/R, ẑ = h/|h| turns at ω = [ω_x, 0, ω_z] (RM components) with
    ω_z = |h|/R² and ω_x = R (a · ẑ)/|h|: a Keplerian chief (a ∥ r) has ω_x = 0 and
    ω̇_z = −2 Ṙ ω_z / R; a chief perturbed by J2 has neither. Derivatives from ḣ = r × a:
    d|h|/dt = ẑ · ḣ, ω̇_z = (ẑ · ḣ)/R² − 2 ω_z Ṙ/R, and
    ω̇_x = [Ṙ (a·ẑ) + R (ȧ·ẑ + a·ż̇)]/|h| − ω_x d|h|/dt / |h|, ż̇ = (ḣ − ẑ (ẑ·ḣ))/|h|.

    Parameters
    ----------
    r, v : (..., 3) array_like
        Chief ECI position (m) and velocity (m/s).
    a, jerk : (..., 3) array_like
        Chief ECI acceleration (m/s²) and its time derivative (m/s³).

    Returns
    -------
    R, R_dot, omega_z, omega_z_dot, omega_x, omega_x_dot : ndarray
        m, m/s, rad/s, rad/s², rad/s, rad/s².
    """
    r, v, a, jerk = (np.asarray(u, dtype=float) for u in (r, v, a, jerk))
    radius = np.linalg.norm(r, axis=-1)
    radius_dot = np.sum(r * v, axis=-1) / radius
    h = np.cross(r, v)
    hn = np.linalg.norm(h, axis=-1)
    z = h / hn[..., None]
    h_dot = np.cross(r, a)
    hn_dot = np.sum(z * h_dot, axis=-1)
    z_dot = (h_dot - z * hn_dot[..., None]) / hn[..., None]
    w_z = hn / radius**2
    w_z_dot = hn_dot / radius**2 - 2.0 * w_z * radius_dot / radius
    a_n = np.sum(a * z, axis=-1)
    w_x = radius * a_n / hn
    w_x_dot = (
        radius_dot * a_n
        + radius * (np.sum(jerk * z, axis=-1) + np.sum(a * z_dot, axis=-1))
        - w_x * hn_dot
    ) / hn
    return radius, radius_dot, w_z, w_z_dot, w_x, w_x_dot


def _frame_rate(r_chief: Array, v_chief: Array, a_chief: ArrayLike | None) -> Array:
    """ω of the RM frame in RM components, [ω_x, 0, ω_z]; ω_x = 0 without a_chief (Kepler)."""
    omega, _ = orbit_rate(r_chief, v_chief)
    w_x = np.zeros_like(omega)
    if a_chief is not None:
        h = np.cross(r_chief, v_chief)
        hn = np.linalg.norm(h, axis=-1)
        a_n = np.sum(np.asarray(a_chief, dtype=float) * h, axis=-1) / hn
        w_x = np.linalg.norm(r_chief, axis=-1) * a_n / hn
    return np.stack([w_x, np.zeros_like(omega), omega], axis=-1)


def eci_to_rm(
    r_chief: ArrayLike,
    v_chief: ArrayLike,
    r: ArrayLike,
    v: ArrayLike,
    a_chief: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """Relative state of a deputy in the chief's RM frame (the desired trajectory's, among others).

    ρ = C (r − r_c), ρ̇ = C (v − v_c) − ω^RM × ρ, ω^RM = [ω_x, 0, ω_o]: the velocity is the
    derivative seen in the rotating frame. ω_x = R (a_c · ẑ)/|h| is zero for a Keplerian chief
    (no ``a_chief``); pass the chief's acceleration for a perturbed one.

    Parameters
    ----------
    r_chief, v_chief, r, v : (..., 3) array_like
        ECI states of the chief and the deputy.
    a_chief : (..., 3) array_like, optional
        The chief's ECI acceleration, m/s².

    Returns
    -------
    rho, rho_dot : (..., 3) ndarray
        RM position (m) and velocity (m/s).
    """
    r_chief, v_chief = np.asarray(r_chief, dtype=float), np.asarray(v_chief, dtype=float)
    c = rm_matrix(r_chief, v_chief)
    rho = np.einsum("...ij,...j->...i", c, np.asarray(r, dtype=float) - r_chief)
    w = _frame_rate(r_chief, v_chief, a_chief)
    rho_dot = np.einsum("...ij,...j->...i", c, np.asarray(v, dtype=float) - v_chief) - np.cross(
        w, rho
    )
    return rho, rho_dot


def rm_to_eci(
    r_chief: ArrayLike,
    v_chief: ArrayLike,
    rho: ArrayLike,
    rho_dot: ArrayLike,
    a_chief: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """Deputy ECI state from its RM relative state; the inverse of :func:`eci_to_rm`."""
    r_chief, v_chief = np.asarray(r_chief, dtype=float), np.asarray(v_chief, dtype=float)
    rho = np.asarray(rho, dtype=float)
    c = rm_matrix(r_chief, v_chief)
    w = _frame_rate(r_chief, v_chief, a_chief)
    r = r_chief + np.einsum("...ji,...j->...i", c, rho)
    v = v_chief + np.einsum(
        "...ji,...j->...i", c, np.asarray(rho_dot, dtype=float) + np.cross(w, rho)
    )
    return r, v

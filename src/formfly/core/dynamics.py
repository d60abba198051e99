"""Equations of motion on plain arrays: relative translation, attitude, and the coupled model.

Wu et al. (2010) Eq. 1–11; SPEC §4. The chief enters only through its radius R, orbit rate
ω_o and orbit-rate derivative ω̇_o at the current time (see :func:`formfly.core.orbit.radial_state`).

States
------
relative (6): x = [r; v], r the deputy's RM position (m), v = ṙ seen in RM (m/s).
coupled (13): X = [r; v; q̄; ω], q̄ scalar-last attitude of BF relative to RM, ω the inertial
angular velocity of BF in BF components (rad/s).

All functions broadcast over leading dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.core.attitude import attitude_matrix, quat_kinematics

Array = NDArray[np.float64]


def relative_gravity_terms(
    r: ArrayLike, R: ArrayLike, omega_o: ArrayLike, omega_o_dot: ArrayLike, mu: float
) -> Array:
    """Q(r) of the relative dynamics r̈ + 2Cṙ + Q = a (Wu et al. 2010, Eq. 2–4).

    Q = [μ(R+x)/ρ³ − μ/R² − x ω_o² − y ω̇_o,  μy/ρ³ − y ω_o² + x ω̇_o,  μz/ρ³],
    ρ = |[R + x, y, z]|: exact two-body differential gravity plus the centrifugal and Euler
    terms of the rotating RM frame.

    Parameters
    ----------
    r : (..., 3) array_like
        RM position, m.
    R, omega_o, omega_o_dot : array_like
        Chief radius (m), orbit rate (rad/s) and its derivative (rad/s²).
    mu : float
        m³/s².

    Returns
    -------
    (..., 3) ndarray, m/s²
    """
    r = np.asarray(r, dtype=float)
    R = np.asarray(R, dtype=float)
    w = np.asarray(omega_o, dtype=float)
    wd = np.asarray(omega_o_dot, dtype=float)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    rho3 = ((R + x) ** 2 + y**2 + z**2) ** 1.5
    g = mu / rho3
    return np.stack(
        [
            g * (R + x) - mu / R**2 - x * w**2 - y * wd,
            g * y - y * w**2 + x * wd,
            g * z,
        ],
        axis=-1,
    )


def relative_rhs(
    x: ArrayLike,
    a: ArrayLike,
    R: ArrayLike,
    omega_o: ArrayLike,
    omega_o_dot: ArrayLike,
    mu: float,
) -> Array:
    """ẋ of the nonlinear relative dynamics (Wu et al. 2010, Eq. 1): r̈ = a − 2Cṙ − Q.

    C ṙ = ω_o [−ẏ, ẋ, 0] is half the Coriolis term.

    Parameters
    ----------
    x : (..., 6) array_like
        [r; v] in RM, m and m/s.
    a : (..., 3) array_like
        Thrust acceleration in RM, m/s².
    R, omega_o, omega_o_dot : array_like
        Chief geometry at this time (m, rad/s, rad/s²).
    mu : float

    Returns
    -------
    (..., 6) ndarray
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1 and np.ndim(R) == 0 and np.ndim(omega_o) == 0 and np.ndim(omega_o_dot) == 0:
        return np.array(
            _relative_rhs_one(
                x.tolist(),
                np.asarray(a, dtype=float).tolist(),
                float(R),
                float(omega_o),
                float(omega_o_dot),
                mu,
            )
        )
    r, v = x[..., :3], x[..., 3:6]
    w = np.asarray(omega_o, dtype=float)
    coriolis = (
        2.0 * w[..., None] * np.stack([-v[..., 1], v[..., 0], np.zeros_like(v[..., 0])], axis=-1)
    )
    acc = (
        np.asarray(a, dtype=float)
        - coriolis
        - relative_gravity_terms(r, R, omega_o, omega_o_dot, mu)
    )
    return np.concatenate([v, acc], axis=-1)


def _relative_rhs_one(x: list, a: list, R: float, w: float, wd: float, mu: float) -> list:
    """:func:`relative_rhs` for one state on plain floats (the integrators' hot path)."""
    rx, ry, rz, vx, vy, vz = x
    px = R + rx
    g = mu / (px * px + ry * ry + rz * rz) ** 1.5
    return [
        vx,
        vy,
        vz,
        a[0] + 2.0 * w * vy - (g * px - mu / (R * R) - rx * w * w - ry * wd),
        a[1] - 2.0 * w * vx - (g * ry - ry * w * w + rx * wd),
        a[2] - g * rz,
    ]


def relative_jacobian(
    r: ArrayLike, R: ArrayLike, omega_o: ArrayLike, omega_o_dot: ArrayLike, mu: float
) -> Array:
    """∂ẋ/∂x of :func:`relative_rhs`, for linearizing about a reference trajectory.

    A = [[0, I], [−∂Q/∂r, −2C]], ∂Q/∂r = μ(I/ρ³ − 3 p pᵀ/ρ⁵) + [[−ω_o², −ω̇_o, 0],
    [ω̇_o, −ω_o², 0], [0, 0, 0]], p = [R + x, y, z]. The thrust enters as B = [0; I].

    Returns
    -------
    (..., 6, 6) ndarray
    """
    r = np.asarray(r, dtype=float)
    R = np.asarray(R, dtype=float)
    w = np.asarray(omega_o, dtype=float)
    wd = np.asarray(omega_o_dot, dtype=float)
    p = np.concatenate([(R + r[..., 0])[..., None], r[..., 1:3]], axis=-1)
    rho2 = np.sum(p * p, axis=-1)
    rho = np.sqrt(rho2)
    gravity_gradient = (mu / rho**3)[..., None, None] * (
        np.eye(3) - 3.0 * p[..., :, None] * p[..., None, :] / rho2[..., None, None]
    )
    zero = np.zeros_like(w)
    frame = np.stack(
        [
            np.stack([-(w**2), -wd, zero], axis=-1),
            np.stack([wd, -(w**2), zero], axis=-1),
            np.stack([zero, zero, zero], axis=-1),
        ],
        axis=-2,
    )
    dq_dr = gravity_gradient + frame
    coriolis = (
        2.0 * w[..., None, None] * np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    )
    shape = (*np.broadcast_shapes(r.shape[:-1], R.shape, w.shape), 6, 6)
    jac = np.zeros(shape)
    jac[..., :3, 3:] = np.eye(3)
    jac[..., 3:, :3] = -dq_dr
    jac[..., 3:, 3:] = -coriolis
    return jac


def euler_rhs(
    w: ArrayLike, inertia: ArrayLike, torque: ArrayLike, inertia_inv: ArrayLike | None = None
) -> Array:
    """ω̇ of the rigid body, J ω̇ + ω × Jω = T + T_d (Wu et al. 2010, Eq. 8; Euler's equations).

    Parameters
    ----------
    w : (..., 3) array_like
        Inertial angular velocity, BF components, rad/s.
    inertia : (3, 3) array_like
        J about the centre of mass in BF, kg m².
    torque : (..., 3) array_like
        Total external torque T + T_d, BF, N m.
    inertia_inv : (3, 3) array_like, optional
        J⁻¹, if already known.

    Returns
    -------
    (..., 3) ndarray, rad/s²
    """
    w = np.asarray(w, dtype=float)
    J = np.asarray(inertia, dtype=float)
    J_inv = np.linalg.inv(J) if inertia_inv is None else np.asarray(inertia_inv, dtype=float)
    h = w @ J.T
    return (np.asarray(torque, dtype=float) - np.cross(w, h)) @ J_inv.T


def j2_acceleration(r: ArrayLike, mu: float, j2: float, radius: float) -> Array:
    """Acceleration of the Earth's J2 zonal harmonic at ECI position r, m/s².

    a = −(3/2) J2 μ R²/|r|⁵ [x(1 − 5z²/|r|²), y(1 − 5z²/|r|²), z(3 − 5z²/|r|²)]
    (Vallado 2013, Eq. 8-30). An extension beyond the paper's Keplerian model.
    """
    r = np.asarray(r, dtype=float)
    rn2 = np.sum(r * r, axis=-1)
    rn = np.sqrt(rn2)
    f = -1.5 * j2 * mu * radius**2 / rn**5
    z2 = r[..., 2] ** 2 / rn2
    return f[..., None] * np.stack(
        [r[..., 0] * (1 - 5 * z2), r[..., 1] * (1 - 5 * z2), r[..., 2] * (3 - 5 * z2)], axis=-1
    )


def thrust_acceleration_rm(q: ArrayLike, thrust: ArrayLike, mass: float) -> Array:
    """Thrust acceleration in RM of the body-fixed −x thruster, a = Mᵀ(q̄) [−u, 0, 0]ᵀ / m_d.

    Wu et al. (2010) Eq. 9 and 11: the thrust direction is the attitude.

    Parameters
    ----------
    q : (..., 4) array_like
        Attitude of BF relative to RM.
    thrust : array_like
        Thrust magnitude u ≥ 0, N.
    mass : float
        Deputy mass, kg.
    """
    return -(np.asarray(thrust, dtype=float)[..., None] / mass) * attitude_matrix(q)[..., 0, :]


def coupled_rhs(
    state: ArrayLike,
    thrust: ArrayLike,
    torque: ArrayLike,
    R: ArrayLike,
    omega_o: ArrayLike,
    omega_o_dot: ArrayLike,
    mass: float,
    inertia: ArrayLike,
    mu: float,
    inertia_inv: ArrayLike | None = None,
) -> Array:
    """Ẋ of the coupled 13-state model (Wu et al. 2010, Eq. 9–11).

    The translational acceleration is the thrust u along the *actual* body −x axis,
    a = Mᵀ(q̄)[−1, 0, 0]ᵀ u / m_d; the attitude follows q̄̇ = ½ Ξ(q̄)(ω − M(q̄)[0, 0, ω_o]ᵀ) and
    Euler's equations with the applied torque.

    Parameters
    ----------
    state : (..., 13) array_like
        [r (m); v (m/s); q̄; ω (rad/s)].
    thrust : array_like
        u, N (≥ 0).
    torque : (..., 3) array_like
        T + T_d in BF, N m.
    R, omega_o, omega_o_dot : array_like
        Chief geometry at this time.
    mass : float
        kg.
    inertia : (3, 3) array_like
        kg m².
    mu : float
        m³/s².
    inertia_inv : (3, 3) array_like, optional

    Returns
    -------
    (..., 13) ndarray
    """
    X = np.asarray(state, dtype=float)
    if X.ndim == 1 and np.ndim(thrust) == 0 and np.ndim(R) == 0:
        J = np.asarray(inertia, dtype=float)
        J_inv = np.linalg.inv(J) if inertia_inv is None else np.asarray(inertia_inv, dtype=float)
        return np.array(
            _coupled_rhs_one(
                X.tolist(),
                float(thrust),
                np.asarray(torque, dtype=float).tolist(),
                float(R),
                float(omega_o),
                float(omega_o_dot),
                mass,
                J.tolist(),
                J_inv.tolist(),
                mu,
            )
        )
    q = X[..., 6:10]
    w = X[..., 10:13]
    a = thrust_acceleration_rm(q, thrust, mass)
    w_o = np.asarray(omega_o, dtype=float)
    w_frame = np.stack([np.zeros_like(w_o), np.zeros_like(w_o), w_o], axis=-1)
    return np.concatenate(
        [
            relative_rhs(X[..., :6], a, R, omega_o, omega_o_dot, mu),
            quat_kinematics(q, w, w_frame),
            euler_rhs(w, inertia, torque, inertia_inv),
        ],
        axis=-1,
    )


def _coupled_rhs_one(
    X: list,
    u: float,
    T: list,
    R: float,
    w_o: float,
    wd_o: float,
    mass: float,
    J: list,
    J_inv: list,
    mu: float,
    axis_b: list | None = None,
    a_extra: list | None = None,
) -> list:
    """:func:`coupled_rhs` for one state on plain floats, M(q̄) written out (Eq. 10).

    ``axis_b`` (unit, body axes) replaces the nominal thruster axis [−1, 0, 0] (a misaligned
    thruster); ``a_extra`` (RM, m/s²) adds a disturbance acceleration (e.g. differential J2).
    """
    q1, q2, q3, q4 = X[6:10]
    wx, wy, wz = X[10:13]
    s = q4 * q4 - (q1 * q1 + q2 * q2 + q3 * q3)
    # first row of M (the body x axis in RM) and third column (M [0, 0, 1]ᵀ)
    m00, m01, m02 = s + 2.0 * q1 * q1, 2.0 * (q1 * q2 + q4 * q3), 2.0 * (q1 * q3 - q4 * q2)
    m12, m22 = 2.0 * (q2 * q3 + q4 * q1), s + 2.0 * q3 * q3
    if axis_b is None:
        k = -u / mass
        a = [k * m00, k * m01, k * m02]
    else:
        # a = Mᵀ b u / m, the rows of M being the body axes in RM
        m10, m11 = 2.0 * (q2 * q1 - q4 * q3), s + 2.0 * q2 * q2
        m20, m21 = 2.0 * (q3 * q1 + q4 * q2), 2.0 * (q3 * q2 - q4 * q1)
        b0, b1, b2 = (c * u / mass for c in axis_b)
        a = [b0 * m00 + b1 * m10 + b2 * m20, b0 * m01 + b1 * m11 + b2 * m21,
             b0 * m02 + b1 * m12 + b2 * m22]  # fmt: skip
    if a_extra is not None:
        a = [a[0] + a_extra[0], a[1] + a_extra[1], a[2] + a_extra[2]]
    translation = _relative_rhs_one(X[:6], a, R, w_o, wd_o, mu)
    # ω̃ = ω − M(q̄) [0, 0, ω_o]ᵀ ; q̄̇ = ½ Ξ(q̄) ω̃
    a1, a2, a3 = wx - m02 * w_o, wy - m12 * w_o, wz - m22 * w_o
    qdot = [
        0.5 * (q4 * a1 - q3 * a2 + q2 * a3),
        0.5 * (q3 * a1 + q4 * a2 - q1 * a3),
        0.5 * (-q2 * a1 + q1 * a2 + q4 * a3),
        -0.5 * (q1 * a1 + q2 * a2 + q3 * a3),
    ]
    hx = J[0][0] * wx + J[0][1] * wy + J[0][2] * wz
    hy = J[1][0] * wx + J[1][1] * wy + J[1][2] * wz
    hz = J[2][0] * wx + J[2][1] * wy + J[2][2] * wz
    bx = T[0] - (wy * hz - wz * hy)
    by = T[1] - (wz * hx - wx * hz)
    bz = T[2] - (wx * hy - wy * hx)
    wdot = [
        J_inv[0][0] * bx + J_inv[0][1] * by + J_inv[0][2] * bz,
        J_inv[1][0] * bx + J_inv[1][1] * by + J_inv[1][2] * bz,
        J_inv[2][0] * bx + J_inv[2][1] * by + J_inv[2][2] * bz,
    ]
    return translation + qdot + wdot

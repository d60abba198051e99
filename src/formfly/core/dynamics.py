"""Equations of motion on plain arrays: relative translation, attitude, and the coupled model.

Wu et al. (2010) Eq. 1–11. The chief enters only through its radius R and the motion
of its RM frame at the current time: the rate ω_o about RM z and its derivative ω̇_o (for a
Keplerian chief, :func:`formfly.core.orbit.radial_state`), and — for a chief perturbed by J2
(docs/closed_loop.md) — the rate ω_x about RM x, its derivative, and the Earth's pole in RM
components (:func:`formfly.core.orbit.rm_frame_motion`). One set of equations serves both: the
Keplerian case is ω_x = 0 and no J2.

States
------
relative (6): x = [r; v], r the deputy's RM position (m), v = ṙ seen in RM (m/s).
coupled (13): X = [r; v; q̄; ω], q̄ scalar-last attitude of BF relative to RM, ω the inertial
angular velocity of BF in BF components (rad/s).

All functions broadcast over leading dimensions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.constants import R_EARTH
from formfly.core.attitude import attitude_matrix, cross_matrix, quat_kinematics

Array = NDArray[np.float64]


def relative_gravity_terms(
    r: ArrayLike,
    R: ArrayLike,
    omega_o: ArrayLike,
    omega_o_dot: ArrayLike,
    mu: float,
    *,
    omega_x: ArrayLike = 0.0,
    omega_x_dot: ArrayLike = 0.0,
    j2: float = 0.0,
    radius: float = R_EARTH,
    pole: ArrayLike | None = None,
) -> Array:
    """Q(r) of the relative dynamics r̈ + 2Cṙ + Q = a (Wu et al. 2010, Eq. 2–4), any chief.

    For a Keplerian chief (the paper's model, ``omega_x = 0``, ``j2 = 0``)
    Q = [μ(R+x)/ρ³ − μ/R² − x ω_o² − y ω̇_o,  μy/ρ³ − y ω_o² + x ω̇_o,  μz/ρ³], ρ = |[R + x, y, z]|.
    In general (a J2 chief, whose RM frame also turns about its x axis)
    −Q = Δg(r) − ω̇ × r − ω × (ω × r), with ω = [ω_x, 0, ω_o] the RM frame's inertial rate in RM
    components (its y component is zero for any chief: ŷ stays in the orbit plane), ω̇ its rate,
    and Δg = g(R x̂ + r) − g(R x̂) the differential gravity (point mass, plus J2 when ``j2`` ≠ 0
    with the Earth's pole ``pole`` in RM components).

    Parameters
    ----------
    r : (..., 3) array_like
        RM position, m.
    R, omega_o, omega_o_dot : array_like
        Chief radius (m), the frame's rate about RM z = h/R² (rad/s) and its derivative (rad/s²).
    mu : float
        m³/s².
    omega_x, omega_x_dot : array_like
        The frame's rate about RM x, R (a_chief · ẑ)/h (rad/s), and its derivative; zero for a
        Keplerian chief.
    j2, radius : float
        Zonal harmonic and its reference radius (m); j2 = 0 is the two-body model.
    pole : (..., 3) array_like
        ECI ẑ in RM components (needed when j2 ≠ 0).

    Returns
    -------
    (..., 3) ndarray, m/s²
    """
    r = np.asarray(r, dtype=float)
    R = np.asarray(R, dtype=float)
    wz = np.asarray(omega_o, dtype=float)
    wdz = np.asarray(omega_o_dot, dtype=float)
    wx = np.asarray(omega_x, dtype=float)
    wdx = np.asarray(omega_x_dot, dtype=float)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    rho3 = ((R + x) ** 2 + y**2 + z**2) ** 1.5
    g = mu / rho3
    # ω × r and ω × (ω × r), ω̇ × r with ω = [ω_x, 0, ω_z]
    cx, cy, cz = -wz * y, wz * x - wx * z, wx * y
    q = np.stack(
        [
            g * (R + x) - mu / R**2 - wdz * y - wz * cy,
            g * y + wdz * x - wdx * z + wz * cx - wx * cz,
            g * z + wdx * y + wx * cy,
        ],
        axis=-1,
    )
    if j2:
        k = np.asarray(pole, dtype=float)
        p = np.concatenate([(R + x)[..., None], r[..., 1:3]], axis=-1)
        p0 = np.zeros_like(p)
        p0[..., 0] = R
        q = q - (j2_acceleration(p, mu, j2, radius, k) - j2_acceleration(p0, mu, j2, radius, k))
    return q


def relative_rhs(
    x: ArrayLike,
    a: ArrayLike,
    R: ArrayLike,
    omega_o: ArrayLike,
    omega_o_dot: ArrayLike,
    mu: float,
    **frame: Any,
) -> Array:
    """ẋ of the nonlinear relative dynamics (Wu et al. 2010, Eq. 1): r̈ = a − 2ω × ṙ − Q.

    For a Keplerian chief ω × ṙ = C ṙ = ω_o [−ẏ, ẋ, 0]. The keywords of
    :func:`relative_gravity_terms` (``omega_x``, ``omega_x_dot``, ``j2``, ``radius``, ``pole``)
    describe a perturbed chief's frame and the J2 field (docs/closed_loop.md).

    Parameters
    ----------
    x : (..., 6) array_like
        [r; v] in RM, m and m/s.
    a : (..., 3) array_like
        Thrust (and any other non-gravitational) acceleration in RM, m/s².
    R, omega_o, omega_o_dot : array_like
        Chief geometry at this time (m, rad/s, rad/s²).
    mu : float

    Returns
    -------
    (..., 6) ndarray
    """
    x = np.asarray(x, dtype=float)
    if (
        not frame
        and x.ndim == 1
        and np.ndim(R) == 0
        and np.ndim(omega_o) == 0
        and np.ndim(omega_o_dot) == 0
    ):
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
    wz = np.asarray(omega_o, dtype=float)
    wx = np.asarray(frame.get("omega_x", 0.0), dtype=float)
    # 2 ω × v, ω = [ω_x, 0, ω_z]
    coriolis = 2.0 * np.stack(
        [-wz * v[..., 1], wz * v[..., 0] - wx * v[..., 2], wx * v[..., 1]], axis=-1
    )
    acc = (
        np.asarray(a, dtype=float)
        - coriolis
        - relative_gravity_terms(r, R, omega_o, omega_o_dot, mu, **frame)
    )
    return np.concatenate([v, acc], axis=-1)


def _relative_rhs_one(
    x: list,
    a: list,
    R: float,
    w: float,
    wd: float,
    mu: float,
    wx: float = 0.0,
    wdx: float = 0.0,
    c2: float = 0.0,
    pole: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> list:
    """:func:`relative_rhs` for one state on plain floats (the integrators' hot path).

    ``wx``, ``wdx``: the frame's rate about RM x and its derivative; ``c2`` = (3/2) J2 μ R_E²
    (zero: two-body); ``pole``: ECI ẑ in RM components.
    """
    rx, ry, rz, vx, vy, vz = x
    px = R + rx
    g = mu / (px * px + ry * ry + rz * rz) ** 1.5
    gx, gy, gz = mu / (R * R) - g * px, -g * ry, -g * rz
    if c2:
        jx, jy, jz = _j2_one(px, ry, rz, c2, pole)
        j0x, j0y, j0z = _j2_one(R, 0.0, 0.0, c2, pole)
        gx, gy, gz = gx + jx - j0x, gy + jy - j0y, gz + jz - j0z
    # r̈ = Δg + a − 2 ω × v − ω̇ × r − ω × (ω × r), ω = [wx, 0, w]
    cx, cy, cz = -w * ry, w * rx - wx * rz, wx * ry
    return [
        vx,
        vy,
        vz,
        a[0] + gx + 2.0 * w * vy + wd * ry + w * cy,
        a[1] + gy - 2.0 * (w * vx - wx * vz) - (wd * rx - wdx * rz) - (w * cx - wx * cz),
        a[2] + gz - 2.0 * wx * vy - wdx * ry - wx * cy,
    ]


def _j2_one(x: float, y: float, z: float, c2: float, pole) -> tuple[float, float, float]:
    """:func:`j2_acceleration` at one point on plain floats, c2 = (3/2) J2 μ R_E²."""
    kx, ky, kz = pole
    r2 = x * x + y * y + z * z
    zk = x * kx + y * ky + z * kz
    f = -c2 / (r2 * r2 * math.sqrt(r2))
    s = f * (1.0 - 5.0 * zk * zk / r2)
    t = 2.0 * f * zk
    return s * x + t * kx, s * y + t * ky, s * z + t * kz


def relative_jacobian(
    r: ArrayLike,
    R: ArrayLike,
    omega_o: ArrayLike,
    omega_o_dot: ArrayLike,
    mu: float,
    **frame: Any,
) -> Array:
    """∂ẋ/∂x of :func:`relative_rhs`, for linearizing about a reference trajectory.

    A = [[0, I], [−∂Q/∂r, −2[ω×]]], −∂Q/∂r = ∇g(p) − [ω̇×] − [ω×]², p = [R + x, y, z], with
    ∇g = −μ(I/ρ³ − 3 p pᵀ/ρ⁵) (+ the J2 gradient, :func:`j2_gradient`). For a Keplerian chief
    [ω̇×] + [ω×]² = [[−ω_o², −ω̇_o, 0], [ω̇_o, −ω_o², 0], [0, 0, 0]]. The thrust enters as
    B = [0; I]. Keywords as in :func:`relative_gravity_terms`.

    Returns
    -------
    (..., 6, 6) ndarray
    """
    r = np.asarray(r, dtype=float)
    R = np.asarray(R, dtype=float)
    wz = np.asarray(omega_o, dtype=float)
    wdz = np.asarray(omega_o_dot, dtype=float)
    wx = np.asarray(frame.get("omega_x", 0.0), dtype=float)
    wdx = np.asarray(frame.get("omega_x_dot", 0.0), dtype=float)
    p = np.concatenate([(R + r[..., 0])[..., None], r[..., 1:3]], axis=-1)
    rho2 = np.sum(p * p, axis=-1)
    rho = np.sqrt(rho2)
    grad_g = -(mu / rho**3)[..., None, None] * (
        np.eye(3) - 3.0 * p[..., :, None] * p[..., None, :] / rho2[..., None, None]
    )
    j2 = frame.get("j2", 0.0)
    if j2:
        grad_g = grad_g + j2_gradient(p, mu, j2, frame.get("radius", R_EARTH), frame["pole"])
    shape = np.broadcast_shapes(r.shape[:-1], R.shape, wz.shape, wx.shape, wdz.shape, wdx.shape)
    w = np.zeros((*shape, 3))
    w[..., 0], w[..., 2] = wx, wz
    wd = np.zeros((*shape, 3))
    wd[..., 0], wd[..., 2] = wdx, wdz
    W = cross_matrix(w)
    jac = np.zeros((*np.broadcast_shapes(shape, grad_g.shape[:-2]), 6, 6))
    jac[..., :3, 3:] = np.eye(3)
    jac[..., 3:, :3] = grad_g - cross_matrix(wd) - W @ W
    jac[..., 3:, 3:] = -2.0 * W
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


def j2_acceleration(
    r: ArrayLike,
    mu: float,
    j2: float,
    radius: float,
    pole: ArrayLike | None = None,
) -> Array:
    """Acceleration of the Earth's J2 zonal harmonic at position r, m/s² (docs/closed_loop.md).

    a = −(3/2) J2 μ R²/|r|⁵ [(1 − 5Z²/|r|²) r + 2 Z k̂], Z = r · k̂, k̂ the Earth's pole; in ECI
    (k̂ = ẑ, the default) this is [x(1 − 5z²/|r|²), y(1 − 5z²/|r|²), z(3 − 5z²/|r|²)] (Vallado
    2013, Eq. 8-30). Written with k̂ it holds in any frame, e.g. RM with k̂ = C_RM←ECI ẑ. An
    extension beyond the paper's Keplerian model.

    Parameters
    ----------
    r : (..., 3) array_like
        Position from the Earth's centre, m.
    mu, j2, radius : float
        m³/s², –, m.
    pole : (..., 3) array_like, optional
        Unit pole in the components of r; default [0, 0, 1] (ECI).
    """
    r = np.asarray(r, dtype=float)
    k = np.array([0.0, 0.0, 1.0]) if pole is None else np.asarray(pole, dtype=float)
    rn2 = np.sum(r * r, axis=-1)
    f = -1.5 * j2 * mu * radius**2 / rn2**2.5
    zk = np.sum(r * k, axis=-1)
    return f[..., None] * ((1.0 - 5.0 * zk**2 / rn2)[..., None] * r + 2.0 * zk[..., None] * k)


def j2_gradient(
    r: ArrayLike,
    mu: float,
    j2: float,
    radius: float,
    pole: ArrayLike | None = None,
) -> Array:
    """∂a_J2/∂r of :func:`j2_acceleration`, (..., 3, 3), 1/s².

    With f = −(3/2) J2 μ R²/|r|⁵, s = 1 − 5Z²/|r|²:
    ∂a_i/∂r_j = −5 a_i r_j/|r|² + f [s δ_ij − 10 (Z k_j/|r|² − Z² r_j/|r|⁴) r_i + 2 k_i k_j].
    """
    r = np.asarray(r, dtype=float)
    k = np.array([0.0, 0.0, 1.0]) if pole is None else np.asarray(pole, dtype=float)
    k = np.broadcast_to(k, r.shape)
    rn2 = np.sum(r * r, axis=-1)
    f = -1.5 * j2 * mu * radius**2 / rn2**2.5
    zk = np.sum(r * k, axis=-1)
    s = 1.0 - 5.0 * zk**2 / rn2
    bracket = s[..., None] * r + 2.0 * zk[..., None] * k  # a / f
    ds = -10.0 * (zk[..., None] * k / rn2[..., None] - (zk**2 / rn2**2)[..., None] * r)
    outer = lambda u, w: u[..., :, None] * w[..., None, :]  # noqa: E731
    inner = (
        s[..., None, None] * np.eye(3)
        + outer(r, ds)
        + 2.0 * outer(k, k)
        - 5.0 * outer(bracket, r) / rn2[..., None, None]
    )
    return f[..., None, None] * inner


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
    **frame: Any,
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
    **frame
        A perturbed chief's frame and field, as in
        :func:`relative_gravity_terms` (``omega_x``, ``omega_x_dot``, ``j2``, ``radius``,
        ``pole``); the attitude kinematics then use ω_RM = [ω_x, 0, ω_o].

    Returns
    -------
    (..., 13) ndarray
    """
    X = np.asarray(state, dtype=float)
    if not frame and X.ndim == 1 and np.ndim(thrust) == 0 and np.ndim(R) == 0:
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
    w_x = np.broadcast_to(np.asarray(frame.get("omega_x", 0.0), dtype=float), w_o.shape)
    w_frame = np.stack([w_x, np.zeros_like(w_o), w_o], axis=-1)
    return np.concatenate(
        [
            relative_rhs(X[..., :6], a, R, omega_o, omega_o_dot, mu, **frame),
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
    wx_o: float = 0.0,
    wdx_o: float = 0.0,
    c2: float = 0.0,
    pole: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> list:
    """:func:`coupled_rhs` for one state on plain floats, M(q̄) written out (Eq. 10).

    ``axis_b`` (unit, body axes) replaces the nominal thruster axis [−1, 0, 0] (a misaligned
    thruster); ``a_extra`` (RM, m/s²) adds a disturbance acceleration (e.g. differential drag);
    ``wx_o``, ``wdx_o``, ``c2``, ``pole`` describe a J2 chief's frame and field as in
    :func:`_relative_rhs_one`.
    """
    q1, q2, q3, q4 = X[6:10]
    wx, wy, wz = X[10:13]
    s = q4 * q4 - (q1 * q1 + q2 * q2 + q3 * q3)
    # M written out: its rows are the body axes in RM
    m00, m01, m02 = s + 2.0 * q1 * q1, 2.0 * (q1 * q2 + q4 * q3), 2.0 * (q1 * q3 - q4 * q2)
    m10, m11, m12 = 2.0 * (q2 * q1 - q4 * q3), s + 2.0 * q2 * q2, 2.0 * (q2 * q3 + q4 * q1)
    m20, m21, m22 = 2.0 * (q3 * q1 + q4 * q2), 2.0 * (q3 * q2 - q4 * q1), s + 2.0 * q3 * q3
    if axis_b is None:
        k = -u / mass
        a = [k * m00, k * m01, k * m02]
    else:
        # a = Mᵀ b u / m
        b0, b1, b2 = (c * u / mass for c in axis_b)
        a = [b0 * m00 + b1 * m10 + b2 * m20, b0 * m01 + b1 * m11 + b2 * m21,
             b0 * m02 + b1 * m12 + b2 * m22]  # fmt: skip
    if a_extra is not None:
        a = [a[0] + a_extra[0], a[1] + a_extra[1], a[2] + a_extra[2]]
    translation = _relative_rhs_one(X[:6], a, R, w_o, wd_o, mu, wx_o, wdx_o, c2, pole)
    # ω̃ = ω − M(q̄) [ω_x, 0, ω_o]ᵀ ; q̄̇ = ½ Ξ(q̄) ω̃
    a1 = wx - m02 * w_o - m00 * wx_o
    a2 = wy - m12 * w_o - m10 * wx_o
    a3 = wz - m22 * w_o - m20 * wx_o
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

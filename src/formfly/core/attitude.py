"""Quaternion attitude algebra, scalar-last, exactly as Wu et al. (2010) Eq. 5–10.

Conventions (Shuster, "A survey of attitude representations", J. Astronaut. Sci. 41(4), 1993):

* q̄ = [q1, q2, q3, q4] = [q; q4], q4 the scalar part; the attitude of the body frame (BF)
  relative to the reference frame (RM in formfly).
* M(q̄) maps reference components to body components (Eq. 10). SciPy's
  ``Rotation.from_quat(q̄).as_matrix()`` is the *transpose*, Mᵀ(q̄).
* p̄ ⊗ q̄ is defined so that M(p̄ ⊗ q̄) = M(p̄) M(q̄).

Every function accepts arrays with leading batch dimensions: a quaternion is ``(..., 4)``, a
vector ``(..., 3)``, and the results broadcast accordingly. All angles in rad, rates in rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]


def cross_matrix(w: ArrayLike) -> Array:
    """Cross-product matrix [w×], so that [w×] v = w × v.

    Parameters
    ----------
    w : (..., 3) array_like

    Returns
    -------
    (..., 3, 3) ndarray
    """
    w = np.asarray(w, dtype=float)
    if w.ndim == 1:  # one vector: plain floats, no stacking overhead
        x, y, z = w.tolist()
        return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    z = np.zeros_like(w[..., 0])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], axis=-1),
            np.stack([w[..., 2], z, -w[..., 0]], axis=-1),
            np.stack([-w[..., 1], w[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def cross(u: ArrayLike, v: ArrayLike) -> Array:
    """u × v of two (3,) vectors, written out (numpy's cross costs ~20 µs on two 3-vectors:
    the closed loop calls this thousands of times per run). Stacks: :func:`numpy.cross`."""
    u1, u2, u3 = np.asarray(u, dtype=float).tolist()
    v1, v2, v3 = np.asarray(v, dtype=float).tolist()
    return np.array([u2 * v3 - u3 * v2, u3 * v1 - u1 * v3, u1 * v2 - u2 * v1])


def attitude_matrix(q: ArrayLike) -> Array:
    """Attitude matrix M(q̄) = (q4² − qᵀq) I₃ + 2 q qᵀ − 2 q4 [q×] (Wu et al. 2010, Eq. 10).

    Maps reference-frame (RM) components to body-frame (BF) components: v_B = M(q̄) v_RM.

    Parameters
    ----------
    q : (..., 4) array_like
        Unit quaternion, scalar last.

    Returns
    -------
    (..., 3, 3) ndarray
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:  # one quaternion: the matrix written out
        q1, q2, q3, q4 = q.tolist()
        d = q4 * q4 - q1 * q1 - q2 * q2 - q3 * q3
        return np.array([
            [d + 2 * q1 * q1, 2 * (q1 * q2 + q4 * q3), 2 * (q1 * q3 - q4 * q2)],
            [2 * (q2 * q1 - q4 * q3), d + 2 * q2 * q2, 2 * (q2 * q3 + q4 * q1)],
            [2 * (q3 * q1 + q4 * q2), 2 * (q3 * q2 - q4 * q1), d + 2 * q3 * q3],
        ])  # fmt: skip
    v = q[..., :3]
    s = q[..., 3]
    eye = np.eye(3)
    return (
        (s**2 - np.sum(v * v, axis=-1))[..., None, None] * eye
        + 2.0 * v[..., :, None] * v[..., None, :]
        - 2.0 * s[..., None, None] * cross_matrix(v)
    )


def xi_matrix(q: ArrayLike) -> Array:
    """Ξ(q̄) = [q4 I₃ + [q×]; −qᵀ], the 4×3 matrix of the kinematics (Wu et al. 2010, Eq. 6).

    Parameters
    ----------
    q : (..., 4) array_like

    Returns
    -------
    (..., 4, 3) ndarray
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:  # one quaternion: the matrix written out
        q1, q2, q3, q4 = q.tolist()
        return np.array([[q4, -q3, q2], [q3, q4, -q1], [-q2, q1, q4], [-q1, -q2, -q3]])
    v = q[..., :3]
    top = q[..., 3][..., None, None] * np.eye(3) + cross_matrix(v)
    return np.concatenate([top, -v[..., None, :]], axis=-2)


def omega_matrix(w: ArrayLike) -> Array:
    """Ω(ω) = [[−[ω×], ω], [−ωᵀ, 0]], so that Ω(ω) q̄ = Ξ(q̄) ω (Wu et al. 2010, Eq. 5).

    Parameters
    ----------
    w : (..., 3) array_like
        Angular velocity, rad/s.

    Returns
    -------
    (..., 4, 4) ndarray
    """
    w = np.asarray(w, dtype=float)
    top = np.concatenate([-cross_matrix(w), w[..., :, None]], axis=-1)
    bottom = np.concatenate([-w, np.zeros_like(w[..., :1])], axis=-1)[..., None, :]
    return np.concatenate([top, bottom], axis=-2)


def quat_product(p: ArrayLike, q: ArrayLike) -> Array:
    """Quaternion product p̄ ⊗ q̄ = [p4 q + q4 p − p × q; p4 q4 − pᵀq].

    Chosen so that M(p̄ ⊗ q̄) = M(p̄) M(q̄): the rotation q̄ first, then p̄.

    Parameters
    ----------
    p, q : (..., 4) array_like

    Returns
    -------
    (..., 4) ndarray
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    if p.ndim == 1 and q.ndim == 1:
        p1, p2, p3, p4 = p.tolist()
        q1, q2, q3, q4 = q.tolist()
        return np.array([
            p4 * q1 + q4 * p1 - (p2 * q3 - p3 * q2),
            p4 * q2 + q4 * p2 - (p3 * q1 - p1 * q3),
            p4 * q3 + q4 * p3 - (p1 * q2 - p2 * q1),
            p4 * q4 - (p1 * q1 + p2 * q2 + p3 * q3),
        ])  # fmt: skip
    pv, ps = p[..., :3], p[..., 3:]
    qv, qs = q[..., :3], q[..., 3:]
    vec = ps * qv + qs * pv - np.cross(pv, qv)
    sca = ps * qs - np.sum(pv * qv, axis=-1, keepdims=True)
    return np.concatenate([vec, sca], axis=-1)


def quat_inverse(q: ArrayLike) -> Array:
    """Inverse (conjugate) of a unit quaternion, q̄⁻¹ = [−q; q4]."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_normalize(q: ArrayLike) -> Array:
    """Unit quaternion q̄ / |q̄|."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def error_quaternion(q: ArrayLike, q_target: ArrayLike) -> Array:
    """Error quaternion δq̄ = q̄ ⊗ q̄_e⁻¹ (Wu et al. 2010, Eq. 47).

    Its vector part equals Ξᵀ(q̄_e) q̄ and its scalar part q̄ᵀ q̄_e.

    Parameters
    ----------
    q : (..., 4) array_like
        Actual attitude.
    q_target : (..., 4) array_like
        Target attitude q̄_e.

    Returns
    -------
    (..., 4) ndarray
    """
    return quat_product(q, quat_inverse(q_target))


def quat_kinematics(q: ArrayLike, w_body: ArrayLike, w_frame_ref: ArrayLike) -> Array:
    """q̄̇ = ½ Ξ(q̄) ω̃, ω̃ = ω − M(q̄) ω_o^RM (Wu et al. 2010, Eq. 5–7).

    Parameters
    ----------
    q : (..., 4) array_like
        Attitude of BF relative to the (rotating) reference frame.
    w_body : (..., 3) array_like
        Inertial angular velocity of BF, BF components, rad/s.
    w_frame_ref : (..., 3) array_like
        Inertial angular velocity of the reference frame in its own components, rad/s
        (for RM: [0, 0, ω_o]).

    Returns
    -------
    (..., 4) ndarray
    """
    q = np.asarray(q, dtype=float)
    w_rel = np.asarray(w_body, dtype=float) - np.einsum(
        "...ij,...j->...i", attitude_matrix(q), np.asarray(w_frame_ref, dtype=float)
    )
    return 0.5 * np.einsum("...ij,...j->...i", xi_matrix(q), w_rel)


def to_rotation(q: ArrayLike) -> Rotation:
    """SciPy ``Rotation`` of the body frame in the reference frame.

    ``to_rotation(q).apply(v_B)`` gives reference components, i.e. the rotation matrix is
    Mᵀ(q̄): SciPy's scalar-last quaternion is formfly's q̄ unchanged, only the meaning of the
    matrix is transposed.
    """
    return Rotation.from_quat(np.asarray(q, dtype=float))


def from_rotation(rotation: Rotation) -> Array:
    """Quaternion q̄ (scalar last) of a SciPy ``Rotation`` whose matrix is Mᵀ(q̄)."""
    return np.asarray(rotation.as_quat(), dtype=float)


def body_minus_x_axis(q: ArrayLike) -> Array:
    """Direction of the body −x axis (the thrust direction) in reference components.

    Mᵀ(q̄) [−1, 0, 0]ᵀ = −(first row of M(q̄)) (Wu et al. 2010, Eq. 9).
    """
    return -attitude_matrix(q)[..., 0, :]


def rotated(q: ArrayLike, axis: ArrayLike, angle: float) -> Array:
    """The attitude q̄ turned by ``angle`` (rad) about the unit ``axis`` (RM components),
    as q̄ ⊗ r̄ (scalar last), on q̄'s hemisphere.

    A body turned by the rotation R (about n by φ, in RM) has C_RM←BF' = R C_RM←BF, so
    M' = M Rᵀ = M(q̄) M(r̄) = M(q̄ ⊗ r̄) with r̄ = [n sin(φ/2); cos(φ/2)].
    """
    q = np.asarray(q, dtype=float)
    half = 0.5 * angle
    r = np.empty(4)  # (not np.r_: this runs at every attitude step, where np.r_ costs most)
    r[:3] = np.asarray(axis, dtype=float) * math.sin(half)
    r[3] = math.cos(half)
    out = quat_product(q, r)
    return out if out @ q >= 0.0 else -out

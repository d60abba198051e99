"""Quaternion algebra identities (docs/guide.md, "Conventions"), by hypothesis, against SciPy."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from formfly.core import attitude as att

component = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def unit_quaternions(draw):
    q = np.array([draw(component) for _ in range(4)])
    if np.linalg.norm(q) < 1e-3:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    return q / np.linalg.norm(q)


vectors = st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3).map(np.array)


#: The identities below compare two sums of at most 16 products of entries ≤ 1 (unit
#: quaternions, rotation matrices) or ≤ 3.5 (the vectors): each side rounds to ≤ 16 u · 3.5
#: ≈ 6e-15 in any order, with or without FMA (Higham's bound, u = eps / 2), and chained once
#: (a product, then its matrix) to about twice that; the atol 1e-13 and 1e-12 are 8-80 times
#: it, while a wrong sign, transposition or convention is off by O(1).


@given(unit_quaternions(), unit_quaternions())
def test_product_composes_attitude_matrices(p, q):
    assert np.allclose(
        att.attitude_matrix(att.quat_product(p, q)),
        att.attitude_matrix(p) @ att.attitude_matrix(q),
        atol=1e-12,  # (rounding of the products chained: ~1e-14, see above)
    )


@given(unit_quaternions(), vectors)
def test_omega_q_equals_xi_w(q, w):
    assert np.allclose(att.omega_matrix(w) @ q, att.xi_matrix(q) @ w, atol=1e-13)  # (≤ 6e-15)


@given(unit_quaternions(), unit_quaternions())
def test_error_quaternion_parts(q, qe):
    dq = att.error_quaternion(q, qe)
    assert np.allclose(dq[:3], att.xi_matrix(qe).T @ q, atol=1e-13)  # (4 products: ≤ 1e-15)
    assert np.isclose(dq[3], q @ qe, atol=1e-13)
    # and it is the rotation from the target to the actual body: M(δq̄) = M(q̄) M(q̄_e)ᵀ
    assert np.allclose(
        att.attitude_matrix(dq), att.attitude_matrix(q) @ att.attitude_matrix(qe).T, atol=1e-12
    )  # (chained: ~1e-14)


@given(unit_quaternions())
def test_attitude_matrix_against_scipy(q):
    M = att.attitude_matrix(q)
    # (SciPy normalizes q again and sums in its order: a few eps of entries ≤ 1)
    assert np.allclose(M, Rotation.from_quat(q).as_matrix().T, atol=1e-13)
    assert np.allclose(att.to_rotation(q).as_matrix(), M.T, atol=1e-13)
    q_back = att.from_rotation(att.to_rotation(q))
    assert np.allclose(att.attitude_matrix(q_back), M, atol=1e-13)
    assert np.allclose(M @ M.T, np.eye(3), atol=1e-13)
    assert np.isclose(np.linalg.det(M), 1.0)


@given(unit_quaternions())
def test_inverse_and_identity(q):
    ident = att.quat_product(q, att.quat_inverse(q))
    assert np.allclose(ident, [0.0, 0.0, 0.0, 1.0], atol=1e-13)  # (4 products: ≤ 1e-15)


@given(unit_quaternions(), vectors, vectors)
def test_kinematics_rate_is_tangent_and_matches_rotation(q, w, v):
    """q̄̇ ⟂ q̄ (norm kept), and the finite-difference rotation rate equals ω − M ω_o."""
    w_frame = np.array([0.0, 0.0, v[2] * 1e-3])
    qdot = att.quat_kinematics(q, w, w_frame)
    assert abs(qdot @ q) < 1e-13  # (0 exactly; rounding of 4 products ≤ 1.75: ≤ 1e-15)
    h = 1e-6
    q2 = att.quat_normalize(q + h * qdot)
    # relative rate ω̃ in body components from M(q̄(t+h)) M(q̄(t))ᵀ ≈ I − h[ω̃×]
    dM = (att.attitude_matrix(q2) @ att.attitude_matrix(q).T - np.eye(3)) / h
    w_rel = np.array([dM[1, 2], dM[2, 0], dM[0, 1]])
    assert np.allclose(w_rel, w - att.attitude_matrix(q) @ w_frame, atol=1e-5)


@given(unit_quaternions())
def test_body_minus_x_axis(q):
    d = att.body_minus_x_axis(q)
    assert np.allclose(att.attitude_matrix(q) @ d, [-1.0, 0.0, 0.0], atol=1e-13)  # (≤ 6e-15)


def test_batched_shapes():
    q = np.tile([0.0, 0.0, 0.0, 1.0], (5, 2, 1))
    assert att.attitude_matrix(q).shape == (5, 2, 3, 3)
    assert att.xi_matrix(q).shape == (5, 2, 4, 3)
    assert att.quat_product(q, q).shape == (5, 2, 4)


@given(unit_quaternions(), vectors.filter(lambda v: np.linalg.norm(v) > 0.1), st.floats(-3.0, 3.0))
def test_rotated_turns_the_body_about_an_rm_axis(q, axis, angle):
    """rotated(q, n, φ) is the body turned by φ about n (RM): its −x axis turns by SciPy's
    rotation about n, the turn about n by −φ undoes it, and it stays on q's hemisphere."""
    n = axis / np.linalg.norm(axis)
    q2 = att.rotated(q, n, angle)
    turn = Rotation.from_rotvec(n * angle)
    # (sin and cos of |φ| ≤ 3 and two chained products: ~1e-14 on unit vectors)
    assert np.allclose(att.body_minus_x_axis(q2), turn.apply(att.body_minus_x_axis(q)), atol=1e-12)
    back = att.rotated(q2, n, -angle)
    assert np.allclose(back, q, atol=1e-12) or np.allclose(back, -q, atol=1e-12)
    assert q2 @ q >= 0.0


def test_the_light_parts_do_not_load_the_planner():
    """``import formfly.core.orbit`` (or formfly itself) leaves CVXPY unloaded until a plan is
    asked for (it took 1.2–1.5 s of every import)."""
    import subprocess
    import sys

    code = (
        "import sys, formfly, formfly.core.orbit, formfly.scenario\n"
        "assert 'cvxpy' not in sys.modules, 'cvxpy loaded'\n"
        "formfly.plan\n"
        "assert 'cvxpy' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)

"""Rigid-body conservation laws and the thrust–attitude coupling of the 13-state model."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from formfly import propagate_coupled, propagate_relative
from formfly.core.attitude import attitude_matrix, body_minus_x_axis, from_rotation


def _inertial_momentum(formation, t, X, J):
    """H in ECI: C_ECI←RM(t) Mᵀ(q̄) J ω."""
    C = formation.chief_state(t).rm_matrix  # RM ← ECI
    M = attitude_matrix(X[:, 6:10])  # BF ← RM
    h_body = X[:, 10:13] @ J.T
    return np.einsum("nji,nkj,nk->ni", C, M, h_body)


def test_torque_free_tumbling_conserves_momentum_and_energy(paper, paper_formation):
    J = paper.deputy.inertia_kgm2
    X0 = np.concatenate(
        [paper.deputy.r0_m, paper.deputy.v0_mps, paper.deputy.q0, [0.05, -0.08, 0.12]]
    )  # near the intermediate axis: a real tumble
    t = np.linspace(0.0, 1000.0, 1001)
    X = propagate_coupled(paper_formation, paper.deputy.mass_kg, J, X0, t)
    H = _inertial_momentum(paper_formation, t, X, J)
    energy = 0.5 * np.einsum("ni,ij,nj->n", X[:, 10:], J, X[:, 10:])
    # (the reference integrator at rtol = atol = 1e-12 over 1000 s: measured 2e-11 for H, 1e-12
    # for E, 1e-11 for |q̄|; a missing gyroscopic term changes H by O(1) within seconds)
    assert np.max(np.linalg.norm(H - H[0], axis=1)) < 1e-9 * np.linalg.norm(H[0])
    assert np.max(np.abs(energy - energy[0])) < 1e-9 * energy[0]
    assert np.max(np.abs(np.linalg.norm(X[:, 6:10], axis=1) - 1.0)) < 1e-10
    # the body really tumbles: ω in body axes changes by a large fraction
    assert np.max(np.linalg.norm(X[:, 10:] - X[0, 10:], axis=1)) > 0.3 * np.linalg.norm(X0[10:])


def _attitude_with_minus_x_along(d):
    """q̄ whose body −x axis points along the RM direction d."""
    x_b = -d / np.linalg.norm(d)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x_b[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y_b = np.cross(helper, x_b)
    y_b /= np.linalg.norm(y_b)
    z_b = np.cross(x_b, y_b)
    # columns are the body axes in RM: the matrix is Mᵀ (RM ← BF)
    return from_rotation(Rotation.from_matrix(np.column_stack([x_b, y_b, z_b])))


@settings(max_examples=4)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 0.1
    ),
    st.floats(0.05, 0.4),
)
def test_fixed_pointing_thrust_equals_relative_dynamics(paper, paper_formation, d, u):
    """−x_b held along a fixed RM direction d with constant thrust u moves the deputy exactly as
    the relative dynamics with a = u d / m (Eq. 9, 11)."""
    d = np.array(d) / np.linalg.norm(d)
    m, J = paper.deputy.mass_kg, paper.deputy.inertia_kgm2
    q0 = _attitude_with_minus_x_along(d)
    assert np.allclose(body_minus_x_axis(q0), d, atol=1e-12)  # (unit vectors: a few eps)
    chief = paper_formation.chief

    def hold_torque(t, X):
        # keep ω = M(q̄)[0, 0, ω_o(t)] so that q̄ stays fixed relative to the turning RM frame
        _, w, wd = chief.radial(t)
        M = attitude_matrix(X[6:10])
        w_des, wdot_des = M @ [0.0, 0.0, w], M @ [0.0, 0.0, wd]
        omega = X[10:]
        return J @ wdot_des + np.cross(omega, J @ omega) + 0.1 * J @ (w_des - omega)

    _, w0, _ = chief.radial(0.0)
    X0 = np.concatenate(
        [paper.deputy.r0_m, paper.deputy.v0_mps, q0, attitude_matrix(q0) @ [0, 0, w0]]
    )
    t = np.linspace(0.0, 600.0, 61)
    X = propagate_coupled(paper_formation, m, J, X0, t, thrust=lambda t, X: u, torque=hold_torque)
    ref = propagate_relative(paper_formation, X0[:6], t, acceleration=lambda t, x: u * d / m)
    # held to integrator accuracy (the rate loop integrates the integrators' 1e-12 absolute
    # tolerance on rates of 1e-3 rad/s: measured up to 3.3e-8 over random d and u); a hold
    # torque without its feed-forward lets the body drift with the frame, ω_o t ≈ 0.7 rad
    drift = np.max(np.abs(X[:, 6:10] - q0))
    assert drift < 1e-6
    # the thrust points off d by at most 4 × that (|δθ| ≈ 2 |δq̄| ≤ 4 max |δq̄_i|): the motions
    # part by that angle's share of the thrust, over and above the integrators' 1e-6 m and
    # 1e-9 m/s (measured: 2e-8 m and 1.7e-9 m/s at u = 0.4 N, δq̄ = 3.3e-8); a thrust model
    # off in magnitude or direction parts them by (u/m) t = 1.2 m/s
    off = 4 * drift * (u / m)
    assert np.max(np.abs(X[:, :3] - ref[:, :3])) < 1e-6 + off * t[-1] ** 2 / 2
    assert np.max(np.abs(X[:, 3:6] - ref[:, 3:6])) < 1e-9 + off * t[-1]
    # the thrust did move the deputy: ½ a t² at 600 s is metres
    free = propagate_relative(paper_formation, X0[:6], t)
    assert np.max(np.abs(X[:, :3] - free[:, :3])) > 0.1 * 0.5 * (u / m) * 600.0**2


@given(
    st.lists(st.floats(-3.0, 3.0), min_size=13, max_size=13),
    st.floats(0.0, 0.4),
    st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3),
)
def test_single_state_fast_path_equals_batched_equations(paper, X, u, T):
    """The unrolled one-state right-hand side and the array implementation are the same math."""
    from formfly.core.dynamics import coupled_rhs

    X = np.array(X)
    X[:3] *= 300.0
    X[6:10] = (
        X[6:10] / max(np.linalg.norm(X[6:10]), 1e-9)
        if np.linalg.norm(X[6:10]) > 1e-3
        else [0, 0, 0, 1]
    )
    J = paper.deputy.inertia_kgm2 + np.array([[0, 0.5, 0], [0.5, 0, 0], [0, 0, 0]])
    args = (6.87e6, 1.1e-3, -2e-9)
    one = coupled_rhs(X, u, T, *args, 200.0, J, 3.986e14)
    batch = coupled_rhs(
        X[None],
        np.array([u]),
        np.array(T)[None],
        *(np.array([a]) for a in args),
        200.0,
        J,
        3.986e14,
    )[0]
    # the same math in other orders: rounding of the largest term an entry sums, the two
    # gravities μ/R² = 8.4 m/s² that cancel to the relative one or the largest entry (measured
    # ≤ 1.9 eps of it over 20 000 draws; elementwise rtol 1e-12 failed on 15 cancelling entries);
    # a wrong term is off by its own size
    scale = max(3.986e14 / args[0] ** 2, np.max(np.abs(batch)))
    assert np.allclose(one, batch, rtol=0, atol=16 * np.finfo(float).eps * scale)

"""The nonlinear relative dynamics (Eq. 1–4) against Basilisk, Kepler differencing and their
own Jacobian (Wu et al. 2010; docs/guide.md, "Conventions")."""

import numpy as np
import pytest
from bsk_reference import propagate_two_spacecraft
from hypothesis import given
from hypothesis import strategies as st

from formfly import propagate_relative
from formfly.core.dynamics import relative_jacobian, relative_rhs
from formfly.core.orbit import eci_to_rm


@pytest.mark.parametrize("case", ["paper", "eccentric"])
def test_relative_motion_matches_basilisk_over_one_orbit(
    case, paper, paper_formation, eccentric_formation
):
    """Chief and deputy as two Basilisk spacecraft, differenced and rotated into RM, against
    formfly's relative dynamics from the same initial relative state: 1 cm over an orbit."""
    formation = paper_formation if case == "paper" else eccentric_formation
    x0 = np.concatenate([paper.deputy.r0_m, paper.deputy.v0_mps])
    rc0, vc0 = formation.chief.state(0.0)
    rd0, vd0 = formation.rm_to_eci(0.0, x0[:3], x0[3:])
    period = formation.chief.period_s
    t, ((rc, vc), (rd, vd)) = propagate_two_spacecraft([(rc0, vc0), (rd0, vd0)], period)
    rho, rho_dot = eci_to_rm(rc, vc, rd, vd)
    ours = propagate_relative(formation, x0, t)
    assert t[-1] > period - 10.0
    assert np.max(np.abs(ours[:, :3] - rho)) < 1e-2
    assert np.max(np.abs(ours[:, 3:] - rho_dot)) < 1e-5
    # and the relative motion is not trivially small: the test could fail
    assert np.max(np.abs(rho)) > 500.0


@pytest.mark.parametrize("case", ["paper", "eccentric"])
def test_desired_trajectory_is_natural_relative_motion(case, paper_formation, eccentric_formation):
    """Kepler differencing of the target orbit and the integrated relative dynamics from
    r_d(0), v_d(0) agree to 1 mm over two orbits."""
    formation = paper_formation if case == "paper" else eccentric_formation
    t = np.linspace(0.0, 2.0 * formation.chief.period_s, 401)
    desired = formation.desired_state6(t)
    ours = propagate_relative(formation, desired[0], t)
    assert np.max(np.abs(ours[:, :3] - desired[:, :3])) < 1e-3
    assert np.max(np.abs(ours[:, 3:] - desired[:, 3:])) < 1e-6


def test_desired_state_satisfies_unforced_dynamics(paper_formation):
    """d/dt of the Kepler-differenced desired state equals the relative RHS with a = 0."""
    t = np.linspace(0.0, 6000.0, 25)
    h = 0.1  # central difference: truncation ~1e-9, round-off on 7000-km positions ~1e-8 m
    xd = paper_formation.desired_state6(t)
    fd = (paper_formation.desired_state6(t + h) - paper_formation.desired_state6(t - h)) / (2 * h)
    cs = paper_formation.chief_state(t)
    rhs = relative_rhs(xd, np.zeros(3), cs.R, cs.omega_o, cs.omega_o_dot, paper_formation.mu)
    # each desired state differences two Kepler ECI states of size R and V, ~5 eps of them
    # rounded in each, and the difference divides by 2h: 20 eps / h of R (3e-7 m/s) and of V
    # (3e-10 m/s²) with 2× room over the ~1e-7 and 3e-11 measured; truncation is h² n³ |x| / 6
    # ≈ 2e-9 m/s and 2e-12 m/s²; a frame term missed is n |x| ≈ 1 m/s or n² |x| ≈ 1e-3 m/s²
    rounding = 20 * np.finfo(float).eps / h
    V = np.max(np.linalg.norm(cs.v_eci, axis=-1))
    assert np.max(np.abs(fd[:, :3] - rhs[:, :3])) < rounding * np.max(cs.R)  # on ~1 m/s
    assert np.max(np.abs(fd[:, 3:] - rhs[:, 3:])) < rounding * V  # m/s², on ~6e-4 m/s²


@given(
    st.lists(st.floats(-5e3, 5e3), min_size=3, max_size=3),
    st.floats(6.6e6, 4.2e7),
    st.floats(1e-5, 1.2e-3),
    st.floats(-1e-6, 1e-6),
)
def test_jacobian_matches_finite_differences(r, R, w, wd):
    mu = 3.986e14
    x = np.concatenate([r, [0.3, -0.2, 0.1]])
    J = relative_jacobian(np.array(r), R, w, wd, mu)
    eps = np.array([1e-2] * 3 + [1e-5] * 3)
    fd = np.empty((6, 6))
    for j in range(6):
        dx = np.zeros(6)
        dx[j] = eps[j]
        fd[:, j] = (
            relative_rhs(x + dx, np.zeros(3), R, w, wd, mu)
            - relative_rhs(x - dx, np.zeros(3), R, w, wd, mu)
        ) / (2 * eps[j])
    scale = np.max(np.abs(J)) + 1e-30
    assert np.max(np.abs(J - fd)) < 1e-6 * scale


def test_relative_rhs_is_zero_at_the_chief(paper_formation):
    """Q(0) = 0: the chief itself is an equilibrium of the relative dynamics."""
    R, w, wd = paper_formation.chief.radial(123.0)
    # (there μ/R² − g R cancels two gravities of 8.4 m/s²: exactly 0 at this time, one ulp of
    # them, 1.8e-15, at 31 % of the orbit's times; 4 eps of μ/R² bounds it, a chief that is not
    # an equilibrium is off by metres per second squared)
    gravity = paper_formation.mu / R**2
    assert np.allclose(
        relative_rhs(np.zeros(6), np.zeros(3), R, w, wd, paper_formation.mu),
        0.0,
        atol=4 * np.finfo(float).eps * gravity,
    )

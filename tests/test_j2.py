"""The μ + J2 dynamics model (docs/closed_loop.md, "One dynamics model for everything") against
Basilisk, finite differences and itself."""

import math

import numpy as np
import pytest
from bsk_reference import basilisk_j2_constants, propagate_two_spacecraft
from hypothesis import given
from hypothesis import strategies as st

import formfly
from formfly.core.dynamics import j2_acceleration, j2_gradient, relative_rhs
from formfly.core.orbit import eci_to_rm
from formfly.geometry import Formation, J2Orbit, gravity


@pytest.fixture(scope="module")
def j2_scenario(paper):
    return paper.with_overrides({"dynamics.j2": True})


@pytest.fixture(scope="module")
def basilisk_formation(j2_scenario):
    """formfly's J2 model with exactly the constants Basilisk integrates."""
    c = basilisk_j2_constants()
    orbit = lambda el: J2Orbit(el, c["mu"], c["j2"], c["radius"])  # noqa: E731
    return Formation(orbit(j2_scenario.chief), orbit(j2_scenario.target))


def test_j2_relative_motion_matches_basilisk_over_one_orbit(j2_scenario, basilisk_formation):
    """Chief and deputy as two Basilisk spacecraft under point mass + J2, differenced into the
    chief's actual RM frame, against formfly's J2 relative dynamics: 1 cm over an orbit."""
    f = basilisk_formation
    c = basilisk_j2_constants()
    x0 = np.r_[j2_scenario.deputy.r0_m, j2_scenario.deputy.v0_mps]
    rc0, vc0 = f.chief.state(0.0)
    rd0, vd0 = f.rm_to_eci(0.0, x0[:3], x0[3:])
    period = f.chief.period_s
    t, ((rc, vc), (rd, vd)) = propagate_two_spacecraft([(rc0, vc0), (rd0, vd0)], period, j2=True)
    a_chief = gravity(rc, c["mu"], c["j2"], c["radius"])
    rho, rho_dot = eci_to_rm(rc, vc, rd, vd, a_chief)
    ours = formfly.propagate_relative(f, x0, t)
    assert t[-1] > period - 10.0
    assert np.max(np.abs(ours[:, :3] - rho)) < 1e-2
    assert np.max(np.abs(ours[:, 3:] - rho_dot)) < 1e-5
    # the J2 terms matter at this scale: the two-body model misses Basilisk's J2 truth by metres
    kepler = formfly.propagate_relative(Formation.from_scenario(j2_scenario, j2=0.0), x0, t)
    assert np.max(np.abs(kepler[:, :3] - rho)) > 1.0


@pytest.mark.parametrize("t", [0.0, 437.0, 2900.0])
def test_j2_desired_state_is_natural_motion(j2_scenario, t):
    """The target's J2 motion differenced into the chief's J2 RM frame satisfies the J2
    relative dynamics with a = 0; the two-body equations do not (by ~1e-5 m/s²)."""
    f = Formation.from_scenario(j2_scenario)
    h = 0.5
    xd = f.desired_state6(t + h)
    fd = (f.desired_state6(t + 2 * h) - f.desired_state6(t)) / (2 * h)
    rhs = f.rhs(t + h, xd, np.zeros(3))
    # (the central difference's truncation h² n³ |x| / 6 ≈ 6e-8 m/s and h² n⁴ |x| / 6 ≈ 6e-11
    # m/s² at |x| ≈ 1 km, n = 1.1e-3 rad/s; measured 6.5e-8 and 9e-11: 15× room, and 1e-4 below
    # the two-body model's 1e-5 m/s² miss)
    assert np.max(np.abs(fd[:3] - rhs[:3])) < 1e-6
    assert np.max(np.abs(fd[3:] - rhs[3:])) < 1e-9
    kepler = Formation.from_scenario(j2_scenario, j2=0.0).rhs(t + h, xd, np.zeros(3))
    assert np.max(np.abs(fd[3:] - kepler[3:])) > 1e-7


def test_frame_rates_are_the_derivatives_of_each_other(j2_scenario):
    """ω_x ≠ 0 for a J2 chief; ω̇_x and ω̇_o match central differences of ω_x and ω_o."""
    f = Formation.from_scenario(j2_scenario)
    t = np.linspace(10.0, 5000.0, 9)
    h = 0.5
    cs, cp, cm = f.chief_state(t), f.chief_state(t + h), f.chief_state(t - h)
    assert np.max(np.abs(cs.omega_x)) > 1e-7  # R a_n / h: ~4e-7 rad/s here
    assert np.allclose((cp.omega_x - cm.omega_x) / (2 * h), cs.omega_x_dot, rtol=1e-5, atol=1e-15)
    assert np.allclose((cp.omega_o - cm.omega_o) / (2 * h), cs.omega_o_dot, rtol=1e-5, atol=1e-14)
    # the frame's unit vectors really turn at ω = [ω_x, 0, ω_o]: dC/dt = −[ω×] C
    dC = (cp.rm_matrix - cm.rm_matrix) / (2 * h)
    w = np.stack([cs.omega_x, 0 * t, cs.omega_o], axis=-1)
    W = formfly.core.attitude.cross_matrix(w)
    # (the central difference's truncation h² |C‴| / 6 ≈ h² |ω|³ / 6 = 5.5e-11, measured 5.7e-11
    # with the rates' own change: twice it; rounding is eps / h ≈ 4e-16; a missing ω_x (4e-7
    # rad/s) is 4e-7 off)
    truncation = h**2 * np.max(np.linalg.norm(w, axis=-1)) ** 3 / 6
    assert np.max(np.abs(dC + W @ cs.rm_matrix)) < 2 * truncation


def test_two_body_is_the_special_case(paper):
    """With ω_x = 0 and no J2, the general equations are the paper's Eq. 1–4 term by term."""
    f = Formation.from_scenario(paper)
    x = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    R, w, wd = f.chief.radial(321.0)
    general = relative_rhs(x, np.zeros(3), R, w, wd, f.mu, omega_x=0.0, j2=0.0)
    px = R + x[0]
    rho3 = (px**2 + x[1] ** 2 + x[2] ** 2) ** 1.5
    mu = f.mu
    paper_eq = np.r_[
        x[3:],
        -(mu * px / rho3 - mu / R**2 - x[0] * w**2 - x[1] * wd) + 2 * w * x[4],
        -(mu * x[1] / rho3 - x[1] * w**2 + x[0] * wd) - 2 * w * x[3],
        -mu * x[2] / rho3,
    ]
    # (the same terms arranged otherwise: rounding of the two gravities μ/R² = 8.4 m/s² that
    # cancel to the relative one, 16 eps of them; elementwise rtol would not bound that
    # difference of 1e-3 m/s²; a wrong term is ω² x ≈ 1e-3 m/s² off)
    assert np.allclose(general, paper_eq, rtol=0, atol=16 * np.finfo(float).eps * mu / R**2)


@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 0.1
    ),
    st.floats(6.6e6, 4.3e7),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 0.1
    ),
)
def test_j2_gradient_matches_finite_differences(direction, radius, pole):
    """∂a_J2/∂r against central differences, any position and any pole direction."""
    r = np.asarray(direction) / np.linalg.norm(direction) * radius
    k = np.asarray(pole) / np.linalg.norm(pole)
    args = (3.986e14, 1.08262668e-3, 6378137.0, k)
    grad = j2_gradient(r, *args)
    h = 1.0
    fd = np.array(
        [(j2_acceleration(r + h * e, *args) - j2_acceleration(r - h * e, *args)) / (2 * h)
         for e in np.eye(3)]
    ).T  # fmt: skip
    assert np.allclose(grad, fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(grad)))


def test_j2_acceleration_is_frame_independent(j2_scenario):
    """a_J2 computed in ECI and rotated into RM equals a_J2 written in RM with the pole there."""
    f = Formation.from_scenario(j2_scenario)
    cs = f.chief_state(np.array([0.0, 800.0]))
    a_eci = j2_acceleration(cs.r_eci, f.mu, f.j2, f.radius)
    r_rm = np.einsum("...ij,...j->...i", cs.rm_matrix, cs.r_eci)
    a_rm = j2_acceleration(r_rm, f.mu, f.j2, f.radius, cs.pole_rm)
    assert np.allclose(np.einsum("...ij,...j->...i", cs.rm_matrix, a_eci), a_rm, rtol=1e-12)


def test_paper_scenario_keeps_the_two_body_model(paper):
    f = Formation.from_scenario(paper)
    assert f.j2 == 0.0 and not paper.dynamics.j2
    p = formfly.plan(paper)
    assert p.summary["delta_v_mps"] == pytest.approx(0.67967, abs=5e-6)


def test_j2_plan_is_consistent_with_the_j2_dynamics(j2_scenario):
    """A plan made with dynamics.j2 lands in the box when its thrust is flown through the J2
    relative dynamics by an independent integrator (DOP853 on the model's rhs)."""
    p = formfly.plan(j2_scenario)
    assert p.status == "optimal" and p.hold == "zoh"
    f = Formation.from_scenario(j2_scenario)
    x0 = np.r_[j2_scenario.deputy.r0_m, j2_scenario.deputy.v0_mps]
    t_f = j2_scenario.guidance.t_f_s

    def flown(model: Formation) -> np.ndarray:
        # node by node: the held thrust is constant on each interval, so DOP853 integrates a
        # smooth field there instead of shrinking its steps at every jump (9 s, not 47 s)
        x = x0
        for t0, t1 in zip(p.t[:-1], p.t[1:], strict=True):
            a = p.thrust_at(0.5 * (t0 + t1))
            x = formfly.propagate_relative(model, x, [t0, t1], lambda t, x, a=a: a)[-1]
        return x

    err = flown(f) - f.desired_state6(t_f)
    assert np.all(np.abs(err[:3]) <= 0.05) and np.all(np.abs(err[3:]) <= 4e-4)
    # and the same thrust flown without J2 misses: the model matters
    kepler = Formation.from_scenario(j2_scenario, j2=0.0)
    assert np.max(np.abs(flown(kepler) - kepler.desired_state6(t_f))[:3]) > 0.5
    assert math.isfinite(p.summary["objective_mps"])


@given(st.lists(st.floats(0.0, 3000.0), min_size=1, max_size=8))
def test_the_tabulated_chief_is_the_chief(j2_scenario, times):
    """Formation.tabulate fills the scalar frame queries' cache in one vectorized call: its
    answers (from the table, or computed and cached on a miss) are those of a fresh chief, to
    what the frame does within the cache's microsecond (rates' derivatives of order 1e-9 rad/s²
    change by ~1e-18 in it)."""
    cached = Formation.from_scenario(j2_scenario)
    cached.tabulate(np.r_[times[::2], 0.5 * np.arange(20)])
    close = {"rtol": 1e-11, "atol": 1e-17}
    fresh = Formation.from_scenario(j2_scenario)  # (chief_state computes at every call)
    for t in [*times, *times]:  # asked twice: the second answer is a cache hit
        R, w, wd, kwargs = cached.frame_at(t)
        cs = fresh.chief_state(t)
        np.testing.assert_allclose([R, w, wd], [cs.R, cs.omega_o, cs.omega_o_dot], **close)
        np.testing.assert_allclose(kwargs["pole"], cs.pole_rm, rtol=0, atol=2e-9)  # ω · 1 µs
        np.testing.assert_allclose(
            [kwargs["omega_x"], kwargs["omega_x_dot"]], [cs.omega_x, cs.omega_x_dot], **close
        )
        w_frame, wd_frame = cached.frame_rate(t)
        np.testing.assert_allclose(w_frame, [cs.omega_x, 0.0, cs.omega_o], **close)
        np.testing.assert_allclose(wd_frame, [cs.omega_x_dot, 0.0, cs.omega_o_dot], **close)

"""The navigation limit of the hit rate (formfly.navigation.box_probability, coast_covariance,
formfly.simulation.navigation_limited_hit_probability): each against an independent
reference — the error function, sampling, and finite differences of an independent
propagation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import formfly
from formfly.navigation import box_probability, coast_covariance
from formfly.simulation import navigation_limited_hit_probability

#: scipy's Genz integration stops at an absolute error of 1e-5 (``abseps``); ten times that
GENZ_TOLERANCE = 1e-4


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0.05, 5.0), min_size=1, max_size=6),
    st.lists(st.floats(0.05, 5.0), min_size=6, max_size=6),
)
def test_box_probability_of_independent_axes_is_the_product_of_error_functions(sigmas, boxes):
    n = len(sigmas)
    cov = np.diag(np.square(sigmas))
    box = np.array(boxes[:n])
    expected = math.prod(
        math.erf(b / (s * math.sqrt(2.0))) for s, b in zip(sigmas, box, strict=True)
    )
    assert box_probability(cov, box) == pytest.approx(expected, abs=GENZ_TOLERANCE)


def test_box_probability_of_correlated_axes_matches_sampling():
    rng = np.random.default_rng(7)
    L = rng.normal(size=(6, 6))
    cov = L @ L.T / 6.0 + 0.1 * np.eye(6)
    box = np.array([1.0, 1.5, 0.8, 2.0, 1.2, 1.0])
    n = 400_000
    e = rng.multivariate_normal(np.zeros(6), cov, size=n)
    sampled = float(np.mean(np.all(np.abs(e) <= box, axis=1)))
    # five binomial standard errors of the sample, plus the integration's own
    tol = 5.0 * math.sqrt(sampled * (1.0 - sampled) / n) + GENZ_TOLERANCE
    assert box_probability(cov, box) == pytest.approx(sampled, abs=tol)


def test_a_zero_covariance_is_in_the_box():
    assert box_probability(np.zeros((6, 6)), np.ones(6)) == 1.0


def test_coast_covariance_is_phi_p_phi_transpose_of_an_independent_propagation():
    """Without process noise, P(t1) = Φ P Φᵀ, Φ by central differences of
    formfly.propagate_relative (DOP853 at rtol 1e-12: its error is far below the differences'
    O(h²) truncation, ~1e-8 relative at h = 1 m and 1 mm/s over 300 s of near-linear motion)."""
    scn = formfly.load_scenario("wu2010")
    f = formfly.Formation.from_scenario(scn)
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    t = np.array([100.0, 400.0])
    steps = np.r_[1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3]
    phi = np.empty((6, 6))
    for i, h in enumerate(steps):
        dx = np.zeros(6)
        dx[i] = h
        hi = formfly.propagate_relative(f, x0 + dx, t)[-1]
        lo = formfly.propagate_relative(f, x0 - dx, t)[-1]
        phi[:, i] = (hi - lo) / (2.0 * h)
    rng = np.random.default_rng(3)
    L = rng.normal(size=(6, 6)) * np.r_[0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4][:, None]
    P = L @ L.T
    got = coast_covariance(f, P, t[0], t[1], q_accel=0.0, x=x0)
    want = phi @ P @ phi.T
    # the filter's RK4 at 1 s steps and the differences: 1e-6 of the largest entry
    assert np.max(np.abs(got - want)) <= 1e-6 * np.max(np.abs(want))


def test_the_navigation_limit_is_one_with_perfect_knowledge_and_falls_with_the_sensor():
    scn = formfly.load_scenario("wu2010")
    f = formfly.Formation.from_scenario(scn)
    assert navigation_limited_hit_probability(scn, f, None) == 1.0
    t_c = scn.guidance.t_f_s - 2 * scn.guidance.Ts_s
    # a settled estimate a hundredth of the box is in it; one as large as the box mostly not
    box = scn.guidance.box
    small = navigation_limited_hit_probability(
        scn, f, (t_c, np.diag((0.01 * box) ** 2), np.zeros(6))
    )
    large = navigation_limited_hit_probability(scn, f, (t_c, np.diag(box**2), np.zeros(6)))
    assert small > 0.999 and large < 0.5

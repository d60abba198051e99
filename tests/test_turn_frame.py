"""The turn-rate limit measured inertially (``guidance.turn_frame = "inertial"``).

The body turns inertially at up to ω_max while the RM frame turns at ω_o about its normal. The
planner writes its turn limits on thrusts taken into I, the RM frame of node 0 held inertially
(:func:`formfly.guidance.planner.turn_frames`), and the pointing turns about RM axes at the rate
that keeps the inertial one under its bound (:func:`formfly.attitude.pointing.rm_slew_rate`).
Both are checked here against the ECI geometry of the chief itself, computed apart from them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import formfly
from formfly.attitude.pointing import rm_slew_rate
from formfly.core.attitude import body_minus_x_axis
from formfly.geometry import Formation
from formfly.guidance.planner import THRUST_ON_FRACTION, Planner


def _angles(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.einsum("...i,...i", u, v))


@settings(max_examples=200, deadline=None)
@given(
    axis=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: sum(x * x for x in v) > 1e-3
    ),
    w=st.floats(1e-3, 0.1),
    share=st.tuples(st.floats(0.0, 0.1), st.floats(0.0, 0.9), st.floats(0.0, 0.9)),
)
def test_the_rm_rate_keeps_the_inertial_rate_under_its_bound_and_reaches_it(axis, w, share):
    """|r â + ω_f| ≤ ω at every corner of the frame's rate box (ω_x of either sign, ω_o at
    either end of its range), so on the whole box (|r â + ω_f|² is convex in ω_f); and at the
    worst corner the bound is met (r is the largest such rate). 1e-12: the rounding of one
    square root and a few products of numbers of order ω."""
    a = np.asarray(axis) / np.linalg.norm(axis)
    wx = share[0] * w
    lo, hi = sorted((share[1] * w, share[2] * w))
    r = rm_slew_rate(a, w, (wx, lo, hi))
    rates = [np.linalg.norm(r * a + np.array([sx * wx, 0.0, wo]))
             for sx in (-1.0, 1.0) for wo in (lo, hi)]  # fmt: skip
    assert max(rates) <= w * (1.0 + 1e-12)
    assert max(rates) >= w * (1.0 - 1e-9)


def test_a_turn_about_the_orbit_normal_gains_or_loses_the_frames_rate():
    """About the normal with the frame the body turns at ω − ω_o relative to RM, against it
    at ω + ω_o, across it at √(ω² − ω_o²): the inertial rate is the sum of the two."""
    w, wo = 0.01, 0.001
    z, x = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    assert rm_slew_rate(z, w, (0.0, wo, wo)) == pytest.approx(w - wo, rel=1e-12)
    assert rm_slew_rate(-z, w, (0.0, wo, wo)) == pytest.approx(w + wo, rel=1e-12)
    assert rm_slew_rate(x, w, (0.0, wo, wo)) == pytest.approx(math.sqrt(w * w - wo * wo))


@pytest.fixture(scope="module")
def slow_leo_plan():
    """The paper's scenario (LEO, ω_o = 0.063°/s) with a slow body (0.5°/s, the frame an
    eighth of it) in the exact formulation, the first burns within reach of the initial axis."""
    scn = formfly.load_scenario("wu2010", {
        "guidance.omega_max_deg_s": 0.5, "guidance.N": 250, "guidance.relaxation": "exact",
        "guidance.respect_initial_attitude": True,
    })  # fmt: skip
    planner = Planner(scn)
    plan = planner.plan()
    assert plan.feasible, plan.message
    return scn, planner, plan


def test_the_plans_turns_are_the_bodys_own_inertial_turns(slow_leo_plan):
    """Between consecutive burning nodes, the angle of the thrusts in ECI (the chief's own RM
    matrices at the middles of their intervals, where the pointing holds a zero-order-hold
    node) is within ω_max Ts: the exact formulation's fixed point aims EXACT_MARGIN inside the
    limit, and a node above 1 % of a_max holds it to the solver's 1e-7 of a_max over 1e-2,
    1e-5 rad. The same pairs measured in RM differ from it by up to the frame's turn over a
    node, ω_o Ts (triangle inequality), and by more than half of it somewhere: the frames
    differ."""
    scn, _, plan = slow_leo_plan
    g = scn.guidance
    formation = Formation.from_scenario(scn)
    C = formation.chief_state(plan.t[:-1] + 0.5 * g.Ts_s).rm_matrix
    a_eci = np.einsum("kji,kj->ki", C, plan.a)
    on = np.linalg.norm(plan.a, axis=1) > 1e-2 * g.a_max_mps2
    pair = on[1:] & on[:-1]
    assert pair.sum() > 10
    theta = g.omega_max_rad_s * g.Ts_s
    inertial = _angles(a_eci[1:], a_eci[:-1])[pair]
    assert np.all(inertial <= theta + 1e-5)
    rm = _angles(plan.a[1:], plan.a[:-1])[pair]
    w_o = float(np.max(formation.chief_state(plan.t).omega_o))
    assert np.all(np.abs(rm - inertial) <= w_o * g.Ts_s * (1.0 + 1e-6) + 1e-9)
    assert np.max(np.abs(rm - inertial)) > 0.5 * w_o * g.Ts_s
    assert plan.summary["include_angle_violations"] == 0
    assert plan.summary["turn_frame"] == "inertial"


def test_the_first_burn_is_within_the_bodys_inertial_reach(slow_leo_plan):
    """Node k is pointed at by t_k + Ts/2: its ECI direction lies within (k + ½) ω_max Ts of
    the initial body axis held in ECI (1e-3 rad: the planner's reach tolerance)."""
    scn, _, plan = slow_leo_plan
    g = scn.guidance
    formation = Formation.from_scenario(scn)
    on = np.flatnonzero(np.linalg.norm(plan.a, axis=1) > THRUST_ON_FRACTION * g.a_max_mps2)
    k = int(on[0])
    C0 = formation.chief_state(np.array([0.0])).rm_matrix[0]
    Ck = formation.chief_state(np.array([plan.t[k] + 0.5 * g.Ts_s])).rm_matrix[0]
    d0 = C0.T @ body_minus_x_axis(scn.deputy.q0)
    angle = _angles(Ck.T @ plan.a[k], d0)
    assert angle <= (k + 0.5) * g.omega_max_rad_s * g.Ts_s + 1e-3


def test_the_rm_frame_is_the_papers_measure(slow_leo_plan):
    """``turn_frame = "rm"`` measures turns between RM components, as the paper's Eq. 41: the
    planner takes nothing into another frame. The inertial planner's frames are rotations:
    they keep every thrust's length and come back exactly (1e-12: a few rounded products)."""
    scn, planner, _ = slow_leo_plan
    rm = Planner(scn.with_overrides({"guidance.turn_frame": "rm"}))
    rng = np.random.default_rng(0)
    a = rng.normal(size=(rm.n, 3))
    assert np.array_equal(rm.to_turn_frame(a), a)
    b = planner.to_turn_frame(a)
    assert np.allclose(np.linalg.norm(b, axis=1), np.linalg.norm(a, axis=1), rtol=1e-12)
    assert np.allclose(planner.from_turn_frame(b), a, rtol=0.0, atol=1e-12 * np.abs(a).max())
    assert not np.allclose(b, a)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**16), w_deg=st.floats(0.2, 1.0))
def test_the_pointing_keeps_the_bodys_inertial_rate_under_its_bound(paper, seed, w_deg):
    """A schedule over random burns and coasts (the paper's low orbit, where the frame turns at
    a third to a sixteenth of these bodies' rates), sampled densely: the target's inertial rate
    |ω_e| (the RM-relative turn plus the frame's own rate) stays under the bound it was given.
    1e-9: the rounding of the profile's slopes; every turn is timed so that its peak is at
    most the bound."""
    from formfly.attitude.pointing import PointingSchedule
    from formfly.policy import frame_rate_bounds

    formation = Formation.from_scenario(paper)
    rng = np.random.default_rng(seed)
    N, Ts = 60, 5.0
    t = Ts * np.arange(N + 1)
    a = np.zeros((N, 3))
    on = rng.random(N) < 0.4
    a[on] = rng.normal(size=(int(on.sum()), 3)) * 1e-3
    w = math.radians(w_deg)
    bounds = frame_rate_bounds(formation, t[-1])
    schedule = PointingSchedule(t, a, "zoh", 1e-6, paper.deputy.q0, 0.0, formation, w,
                                frame_rate=bounds)  # fmt: skip
    rates = [np.linalg.norm(schedule.at(s).omega) for s in np.linspace(0.0, t[-1], 3001)]
    assert max(rates) <= w * (1.0 + 1e-9)

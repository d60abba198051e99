"""The closed loop's parts, each alone: plant, navigation, guidance trigger and calibration,
pointing profiles, reachable cones."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import formfly
from formfly.attitude.pointing import _trapezoid, hermite_peak
from formfly.core.atmosphere import drag_acceleration
from formfly.guidance.planner import THRUST_ON_FRACTION
from formfly.guidance.program import INITIAL_CONE_MAX, reachable_cones, turn_origins
from formfly.navigation import chi2_average_bounds
from formfly.simulation import (
    Disturbances,
    InfeasiblePlan,
    MpcGuidance,
    Plant,
    ThrustCalibration,
    simulate,
)
from formfly.studies import random_attitude


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


unit3 = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1)


@given(
    st.lists(st.booleans(), min_size=2, max_size=40),
    st.integers(0, 10),
    st.floats(0.001, 0.2),
    unit3,
)
def test_a_node_after_a_coast_is_reached_from_the_burn_before_it(on, k_start, growth, d0):
    """turn_origins: node j whose previous node coasts, after a burn i ≥ k_start, turns from
    i's direction by (j − i) growth; every other node from d₀ by its own ψ_j."""
    n = len(on)
    rng = np.random.default_rng(n)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    burns = np.where(np.array(on)[:, None], dirs, 0.0)
    d0 = _unit(d0)
    half0 = (np.arange(n) - k_start + 0.5) * growth
    origins, half = turn_origins(half0, d0, k_start, growth, burns)
    for j in range(n):
        earlier = [i for i in range(k_start, j) if on[i]]
        if earlier and earlier[-1] < j - 1:
            i = earlier[-1]
            assert np.allclose(origins[j], dirs[i]) and half[j] == pytest.approx((j - i) * growth)
        else:
            assert np.allclose(origins[j], d0) and half[j] == half0[j]


@given(
    st.lists(st.booleans(), min_size=2, max_size=40),
    st.integers(0, 10),
    st.integers(0, 40),
    st.floats(0.001, 0.2),
    unit3,
)
def test_a_trim_node_is_reached_from_the_node_before_it(on, k_start, chain_from, growth, d0):
    """turn_origins with a chained phase: from ``chain_from`` on, node j whose previous node
    j − 1 ≥ k_start burns turns from j − 1's direction by one node's growth; the coasts'
    rule and d₀'s hold for every other node, as without the phase."""
    n = len(on)
    rng = np.random.default_rng(n + chain_from)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    burns = np.where(np.array(on)[:, None], dirs, 0.0)
    d0 = _unit(d0)
    half0 = (np.arange(n) - k_start + 0.5) * growth
    plain = turn_origins(half0, d0, k_start, growth, burns)
    origins, half = turn_origins(half0, d0, k_start, growth, burns, chain_from)
    for j in range(n):
        if j >= chain_from and j - 1 >= k_start and on[j - 1]:
            assert np.allclose(origins[j], dirs[j - 1]) and half[j] == pytest.approx(growth)
        else:
            assert np.allclose(origins[j], plain[0][j]) and half[j] == plain[1][j]


def _fly_draws(paper, monkeypatch, runs):
    """Fly draws ``runs`` of the seed-1 Monte Carlo (relative GPS, J2, drag), each asserted
    to land; returns every re-plan the loop made: (guidance, the rung that answered, node,
    body axis, plan)."""
    from formfly.montecarlo import draw, run_seed

    replans = []
    real = MpcGuidance.update

    def recording(self, node, x, axis, covariance=None):
        new = real(self, node, x, axis, covariance)
        if new is not None:
            replans.append((self, self.rung, node, axis, new))
        return new

    monkeypatch.setattr(MpcGuidance, "update", recording)
    for run in runs:
        overrides, disturbances, _ = draw(paper, run_seed(1, run))
        result = simulate(formfly.load_scenario("wu2010", overrides), disturbances=disturbances)
        assert result.summary["landed"], run
    return replans


def test_the_trim_phase_turns_no_faster_than_the_body(paper, monkeypatch):
    """The loop's trim phase (its last nodes at 30 % of a_max) follows its burn node by node.
    Two draws of the 1000-draw Monte Carlo (seed 1: runs 773 and 868, relative GPS, J2, drag)
    ended 6.4 and 10.9 boxes out: their last re-plans turned the trim 5–6° per node against
    the plan's 3.2° (the paper's pair limit is slack on nodes below their σ̃), the body
    followed late, and the trim's 5° pointing gate dropped the thrust. Now both land, and
    every consistent plan the loop flies keeps each pointed trim node within one node's
    turn (at its rung's rate) of the node before."""
    # (each rung plans at its own rate: rungs 1–3 with the whole ω_max)
    plans = [
        (mpc.trim_node, mpc.ladder[rung].theta_cone, new.a, mpc.policy)
        for mpc, rung, _, _, new in _fly_draws(paper, monkeypatch, (773, 868))
        if new.summary.get("consistent")
    ]
    worst = []
    for trim, theta, a, policy in plans:
        norms = np.linalg.norm(a, axis=1)
        pointed = norms > policy.pointing_threshold_fraction * paper.guidance.a_max_mps2
        for j in range(trim, len(a)):
            if pointed[j] and pointed[j - 1]:
                turn = math.acos(np.clip(a[j] @ a[j - 1] / (norms[j] * norms[j - 1]), -1, 1))
                worst.append(turn - theta)
    assert len(worst) > 20 and max(worst) <= 1e-3  # the planner's reach tolerance, rad


def test_a_trim_re_plan_may_point_off_the_body_axis_as_far_as_it_can_turn(paper):
    """Re-plans inside the trim phase are held by the chain (each pointed node within one
    node's turn of the one before, from the body's axis), not by a fixed cone about the axis:
    an error to correct that lies sideways (a velocity kick across the last burn's axis, a
    third of what the trim's cap delivers over the nodes left) is answered by a trim re-plan
    that points beyond 2.5° (the fixed cone once used) from the axis the body has, and every
    node it points at lies within the body's reach from that axis ((j − k + ½) turns of the
    planner's rate)."""
    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    k = mpc.trim_node + 1
    norms = np.linalg.norm(plan.a, axis=1)
    last = np.flatnonzero(norms[:k] > 0)[-1]
    axis = plan.a[last] / norms[last]
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    g = paper.guidance
    dv = 0.3 * mpc.policy.trim_fraction * g.a_max_mps2 * (g.N - k) * g.Ts_s
    new = mpc.update(k, plan.x_flown[k] + np.r_[0.0, 0.0, 0.0, *(side * dv)], axis)
    assert new is not None and mpc.rung < len(mpc.ladder) - 1  # (the box kept)
    a = new.a[k:]
    n = np.linalg.norm(a, axis=1)
    pointed = np.flatnonzero(n > mpc.policy.pointing_threshold_fraction * g.a_max_mps2)
    angle = np.arccos(np.clip(a[pointed] @ axis / n[pointed], -1.0, 1.0))
    assert np.degrees(angle.max()) > 2.5
    reach = (pointed + 0.5) * mpc.ladder[mpc.rung].theta_cone
    assert np.all(angle <= reach + 1e-3)  # the planner's reach tolerance, rad


def test_a_plan_turns_the_body_between_burns_no_faster_than_it_can(paper):
    """Across a coast the body turns from the last node it points at to the next: a plan whose
    next burn lies further than the coast's turn allows is not flyable, whatever the cones
    from the axis now say. Over a family of horizons and seeded initial attitudes, the loop's
    first plans keep every such turn within reach (the program's coast cones and the
    a-posteriori check); one of them (N = 170, attitude 1) turned 22° too far before."""
    worst, planned = [], 0
    for n, seed in [(170, 1), (155, 3), (160, 7), (180, 11), (200, 5)]:
        scn = paper.with_overrides({"guidance.N": n, "deputy.q0": random_attitude(seed).tolist()})
        mpc = MpcGuidance(scn, formfly.Formation.from_scenario(scn), frame_rate_max=0.0)
        try:  # (the first plan, with the largest margins that have one)
            a = mpc.first_plan(None, formfly.core.attitude.body_minus_x_axis(scn.deputy.q0)).a
        except InfeasiblePlan:
            continue
        planner = mpc.ladder[0]
        planned += 1
        norms = np.linalg.norm(a, axis=1)
        pointed = np.flatnonzero(
            norms > mpc.policy.pointing_threshold_fraction * scn.guidance.a_max_mps2
        )
        for i, j in itertools.pairwise(pointed):
            if j > i + 1:
                turn = math.acos(np.clip(a[i] @ a[j] / (norms[i] * norms[j]), -1.0, 1.0))
                worst.append(turn - (j - i) * planner.theta_cone)
    assert planned >= 4
    assert max(worst) <= 1e-3  # the planner's reach tolerance, rad


@given(unit3, unit3, st.floats(0.0, 4.0))
def test_reachable_cones_stay_inside_the_reachable_cap(d0, goal, rate):
    """Every admissible direction of node j's cone lies within ψ_j of d₀ (the cap the body
    can reach), wider caps than 89° included; the axes move towards the goal."""
    d0, goal = _unit(d0), _unit(goal)
    half = (np.arange(60) + 1.0) * math.radians(rate)
    axes, radius, constrained = reachable_cones(half, d0, goal)
    angle_axis = np.arccos(np.clip(axes @ d0, -1, 1))
    psi = np.maximum(half, math.radians(0.5))
    c = constrained
    # (arccos near 1 is ill-conditioned: the ≤ 3 eps rounding of a unit vectors' cosine becomes
    # √(6 eps) = 3.6e-8 rad; the test's arccos and the cone's own, with 2× room; a cone wider
    # than its cap by one node's growth is 1e-3 rad and more out)
    near_one = 4 * math.sqrt(6 * np.finfo(float).eps)
    assert np.all(angle_axis[c] + radius[c] <= psi[c] + near_one)
    assert np.all(radius <= INITIAL_CONE_MAX + 1e-12)  # (89° is capped: a few eps at most)
    # nodes that can point anywhere are free; within the convex cap every node keeps a cone,
    # and past it every node whose goal lies beyond the cap
    psi_c = np.maximum(half, math.radians(0.5))
    beyond = goal @ d0 < math.cos(INITIAL_CONE_MAX)
    assert np.all(~constrained[half >= math.pi])
    assert np.all(constrained[psi_c <= INITIAL_CONE_MAX])
    assert np.all(
        constrained[(half < math.pi)] == ((psi_c <= INITIAL_CONE_MAX) | beyond)[half < math.pi]
    )
    # past the convex cap the axis heads to the goal, and gets no further than the goal
    to_goal = np.arccos(np.clip(goal @ d0, -1, 1))
    assert np.all(angle_axis <= to_goal + near_one)  # (two arccos near 1 again)


@given(st.floats(0.0, 1.5), st.floats(0.0, 1.0))
def test_hermite_peak_is_the_profile_maximum(m0, m1):
    tau = np.linspace(0.0, 1.0, 20001)
    a, b = m0 + m1 - 2.0, 3.0 - 2.0 * m0 - m1
    slope = (3 * a * tau + 2 * b) * tau + m0
    assert hermite_peak(m0, m1) == pytest.approx(slope.max(), abs=1e-6)


@pytest.mark.parametrize("ramp", [0.05, 0.2, 0.5])
def test_trapezoid_is_a_rest_to_rest_turn(ramp):
    """s(0) = 0, s(1) = 1, zero rate at both ends, and s', s'' the derivatives of s."""
    tau = np.linspace(0.0, 1.0, 4001)
    s, ds, dds = np.array([_trapezoid(x, ramp) for x in tau]).T
    assert s[0] == pytest.approx(0.0) and s[-1] == pytest.approx(1.0)
    # (the closed form's rate at τ = 1 cancels terms of order 1 / (1 − ramp) ≤ 2: a few eps)
    assert ds[0] == pytest.approx(0.0) and ds[-1] == pytest.approx(0.0, abs=1e-12)
    assert ds.max() == pytest.approx(1.0 / (1.0 - ramp))
    assert np.allclose(np.gradient(s, tau)[1:-1], ds[1:-1], atol=2e-3)
    inner = (np.abs(tau - ramp) > 1e-3) & (np.abs(tau - 1 + ramp) > 1e-3)
    assert np.allclose(np.gradient(ds, tau)[inner][2:-2], dds[inner][2:-2], atol=5e-2 / ramp)


@pytest.mark.parametrize(("slew_deg", "turn_deg"), [(10.0, 1.0), (10.0, 0.5), (15.0, 2.0)])
def test_a_burn_after_a_slew_from_rest_starts_its_turn_from_rest(slew_deg, turn_deg):
    """The target slews from rest to a burn's first direction, then turns with the burn: the
    turn starts from rest (no step in rate for the tracker to overshoot; the first release
    stepped to the turn's rate at once, and the body peaked over ω_max), and no target rate
    exceeds the slew limit."""
    from formfly.attitude import PointingSchedule, align_minus_x

    formation = formfly.Formation.from_scenario(formfly.load_scenario("wu2010"))
    Ts, n = 5.0, 12
    angles = np.radians(slew_deg + turn_deg * np.arange(n))
    a = 1e-3 * np.c_[np.cos(angles), np.sin(angles), np.zeros(n)]
    a[0] = 0.0  # a coast, then a burn turning by turn_deg per node
    q0 = align_minus_x(np.array([0.0, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    slew = math.radians(0.7)
    schedule = PointingSchedule(np.arange(n + 1) * Ts, a, "zoh", 5e-5, q0, 0.0, formation, slew)
    t = np.arange(0.0, 40.0, 0.01)
    rate = np.array([np.linalg.norm(schedule.at(ti).rate_rm) for ti in t])
    assert rate.max() <= slew * (1.0 + 1e-9)  # (the limit by construction: a few eps over it)
    # the slew from rest ends at rest, where the rate (past its first peak) starts to rise
    rise = int(np.argmax(rate > 0.5 * slew))
    fall = rise + int(np.argmax(np.diff(rate[rise:]) < 0.0))  # the ramp down
    end = fall + int(np.argmax(np.diff(rate[fall:]) > 0.0))
    assert rise > 0 and end > fall > rise and t[end] < 30.0 and rate[end] < 0.02 * slew
    # 0.01 s later the burn's turn is under way but still near rest (the step to its rate the
    # first release made is 86–100 % of the slew limit in these cases)
    assert 0.0 < rate[end + 1] < 0.02 * slew


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(0.4, 1.0), min_size=4, max_size=10))
def test_turns_of_different_sizes_do_not_step_the_target_rate(shares):
    """A burn whose per-node turns differ (share × ω Ts each, in one plane): the target's rate
    relative to RM is continuous at every node's key, where one constant-rate turn hands over
    to the next (each reached from the last's end rate: a step there is one the tracker
    overshoots), and the target still points along each node's thrust at its key."""
    from formfly.attitude import PointingSchedule, align_minus_x

    formation = formfly.Formation.from_scenario(formfly.load_scenario("wu2010"))
    Ts, omega = 5.0, math.radians(0.8)
    angles = np.r_[0.0, np.cumsum(np.asarray(shares) * omega * Ts)]
    n = len(angles)
    a = 1e-3 * np.c_[np.cos(angles), np.sin(angles), np.zeros(n)]
    q0 = align_minus_x(np.array([0.0, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    schedule = PointingSchedule(np.arange(n + 1) * Ts, a, "zoh", 5e-5, q0, 0.0, formation)
    # across 2h the rate moves by at most 2h |ω̇|; a cubic Hermite of slopes m0 ≤ 3, m1 = 1
    # over a turn of at most ω Ts in Ts has |s''| ≤ 8, so |ω̇| ≤ 8 ω / Ts (a step from one
    # turn's mean rate to the next would be |Δshare| ω, a million times more for shares
    # 1e-5 apart)
    h = 1e-6
    for k in range(1, n - 1):
        t_key = (k + 0.5) * Ts
        before, after = schedule.at(t_key - h).rate_rm, schedule.at(t_key + h).rate_rm
        assert np.linalg.norm(after - before) <= 2.0 * h * 8.0 * omega / Ts + 1e-12
        d = schedule.at(t_key).direction
        assert math.acos(min(1.0, float(d @ a[k]) / np.linalg.norm(a[k]))) <= 1e-6


@settings(max_examples=20, deadline=None)
@given(
    st.floats(5.0, 170.0),  # the slew to the burn, deg
    st.integers(2, 6),  # burning nodes
    st.floats(0.2, 1.0),  # each node's turn, as a share of omega Ts
    st.floats(1.0, 20.0),  # Ts, s
)
def test_a_slew_flown_early_waits_at_its_burn_and_reaches_the_next_node_on_time(
    slew_deg, burns, share, Ts
):
    """A coast, then a burn turning share × ω Ts per node. The slew across the coast is flown
    early, and the target then *waits* on the first burn's direction: from the burn's start it
    points along that node's thrust until the middle of its interval (a zoh node's key), or
    until the turn to the second node must leave to reach that node's key at the peak-rate
    bound (from rest, a Hermite of slopes (0, 1), 4/3 of its mean rate at its peak), if that
    is earlier. It reaches the second node's key on time, never over the bound. (Started at
    the slew's early arrival, that turn flew the first node off its direction by up to a
    node's turn: random run 58 of seed 1, 0.9 deg, two boxes of velocity; started at the
    first key, it was stretched and came late.) Exact geometry: 1e-9 rad is a few hundred
    rounding errors of the composed unit rotations; the rate by construction, to a few eps."""
    from formfly.attitude import PointingSchedule, align_minus_x
    from formfly.attitude.pointing import MIN_SLEW_S, RAMP_S, hermite_peak

    formation = formfly.Formation.from_scenario(formfly.load_scenario("wu2010"))
    omega = math.radians(0.8)
    slew = 0.95 * omega
    # a coast long enough for the slew (φ/ω + RAMP_S, at least MIN_SLEW_S) with a node to spare
    coast = math.ceil((math.radians(slew_deg) / slew + RAMP_S + MIN_SLEW_S) / Ts) + 1
    turn = share * omega * Ts
    angles = math.radians(slew_deg) + np.arange(burns) * turn
    a = np.zeros((coast + burns, 3))
    a[coast:] = 1e-3 * np.c_[np.cos(angles), np.sin(angles), np.zeros(burns)]
    q0 = align_minus_x(np.array([0.0, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    t_nodes = np.arange(len(a) + 1) * Ts
    schedule = PointingSchedule(t_nodes, a, "zoh", 5e-5, q0, 0.0, formation, slew)
    d_first, d_second = (a[k] / np.linalg.norm(a[k]) for k in (coast, coast + 1))
    t_second = t_nodes[coast + 1] + 0.5 * Ts
    leave = min(t_nodes[coast] + 0.5 * Ts, t_second - hermite_peak(0.0, 1.0) * turn / slew)
    for t in np.linspace(t_nodes[coast], leave, 7):
        d = schedule.at(float(t)).direction
        assert np.linalg.norm(np.cross(d, d_first)) <= 1e-9 and d @ d_first > 0.0
    d = schedule.at(float(t_second)).direction
    assert np.linalg.norm(np.cross(d, d_second)) <= 1e-9 and d @ d_second > 0.0
    for t in np.linspace(t_nodes[coast], t_second, 200):
        assert np.linalg.norm(schedule.at(float(t)).rate_rm) <= slew * (1.0 + 1e-9)


@settings(max_examples=20, deadline=None)
@given(
    st.floats(5.0, 120.0),  # the tail's direction from the last burn's, deg
    st.floats(0.02, 0.9),  # the tail's thrust, as a share of the pointed threshold
    st.integers(1, 4),  # burning nodes before the tail
    st.floats(1.0, 20.0),  # Ts, s
)
def test_a_tail_after_the_last_pointed_burn_is_pointed_at(tail_deg, share, burns, Ts):
    """Nodes under the pointed threshold do not steer the target while a pointed burn is still
    to come; after the plan's last pointed burn (``tail_above``), they do: the target leaves
    the last burn's direction for the tail's and points along it by the plan's end (a tail
    long enough for the turn), never over the rate bound. Without ``tail_above`` the target
    holds the last burn's direction. Exact geometry: 1e-9 rad."""
    from formfly.attitude import PointingSchedule, align_minus_x
    from formfly.attitude.pointing import MIN_SLEW_S, RAMP_S

    formation = formfly.Formation.from_scenario(formfly.load_scenario("wu2010"))
    slew = 0.95 * math.radians(0.8)
    threshold = 5e-5
    # a tail long enough for the turn: from the burn it continues, the first tail node's turn
    # is stretched over the keys it overruns (a Hermite peaking at 4/3 of its mean rate, and
    # more from the burn's own turn rate), so twice φ/ω with the ramps and a node to spare
    tail = math.ceil((2 * math.radians(tail_deg) / slew + RAMP_S + MIN_SLEW_S) / Ts) + 2
    a = np.zeros((burns + tail, 3))
    a[:burns] = [1e-3, 0.0, 0.0]
    phi = math.radians(tail_deg)
    a[burns:] = share * threshold * np.array([math.cos(phi), math.sin(phi), 0.0])
    q0 = align_minus_x(np.array([0.0, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    t_nodes = np.arange(len(a) + 1) * Ts
    held = PointingSchedule(t_nodes, a, "zoh", threshold, q0, 0.0, formation, slew)
    pointed = PointingSchedule(t_nodes, a, "zoh", threshold, q0, 0.0, formation, slew,
                               tail_above=1e-3 * threshold)  # fmt: skip
    d_burn, d_tail = np.array([1.0, 0.0, 0.0]), a[-1] / np.linalg.norm(a[-1])
    t_last = t_nodes[-1]
    d = held.at(float(t_last)).direction
    assert np.linalg.norm(np.cross(d, d_burn)) <= 1e-9 and d @ d_burn > 0.0
    d = pointed.at(float(t_last)).direction
    assert np.linalg.norm(np.cross(d, d_tail)) <= 1e-9 and d @ d_tail > 0.0
    for t in np.linspace(0.0, t_nodes[-1], 300):
        assert np.linalg.norm(pointed.at(float(t)).rate_rm) <= slew * (1.0 + 1e-9)


def test_plant_applies_the_thrust_errors_and_differential_drag(paper):
    """One attitude step of the plant: a 2 % weak thruster delivers 98 % of the commanded Δv;
    differential drag is C (a_D,deputy − a_D,chief), and zero for equal B at the chief."""
    scn = paper.with_overrides({"dynamics.drag": True, "dynamics.deputy_ballistic_m2_kg": 0.02})
    f = formfly.Formation.from_scenario(scn)
    plant = Plant(scn, f, Disturbances(thrust_scale=0.98), n_steps=4, T=0.5, n_sub=5)
    X = paper.deputy.initial_state.tolist()
    ref = Plant(paper, f, Disturbances(), n_steps=4, T=0.5, n_sub=5)
    free, _ = ref.step(0, X, 0.0, np.zeros(3))
    pushed, _ = ref.step(0, X, 0.4, np.zeros(3))
    weak, _ = plant.step(0, X, 0.4, np.zeros(3))
    dv_nominal = np.array(pushed[3:6]) - np.array(free[3:6])
    a_drag = np.array(plant.extra_acceleration(0, X))
    dv_weak = np.array(weak[3:6]) - np.array(free[3:6]) - a_drag * 0.5
    assert np.linalg.norm(dv_weak) == pytest.approx(0.98 * np.linalg.norm(dv_nominal), rel=1e-6)
    # the drag part against a direct evaluation in ECI, also later in the run and with a J2
    # chief (whose frame also turns about RM x)
    for model in (scn, scn.with_overrides({"dynamics.j2": True})):
        f = formfly.Formation.from_scenario(model)
        plant = Plant(model, f, Disturbances(), n_steps=4, T=0.5, n_sub=5)
        for j in (0, 3):
            a_drag = np.array(plant.extra_acceleration(j, X))
            cs = f.chief_state(0.5 * j)
            rd, vd = f.rm_to_eci(0.5 * j, np.array(X[:3]), np.array(X[3:6]))
            a_eci = drag_acceleration(rd, vd, 0.02) - drag_acceleration(cs.r_eci, cs.v_eci, 0.01)
            # (the same drag by the plant's scalar path and the batch one, a few eps apart,
            # rotated: ~1e-15 relative; the chief's drag left out is half of it)
            assert np.allclose(a_drag, cs.rm_matrix @ a_eci, rtol=1e-9, atol=1e-15)
            assert 1e-9 < np.linalg.norm(a_drag) < 1e-5


def test_thrust_calibration_recovers_a_weak_thruster(paper):
    """Fly Δv through the model with a 3 % weak thruster; the calibration's ŝ finds 0.97."""
    f = formfly.Formation.from_scenario(paper)
    grid = formfly.Planner(paper, formation=f).grid
    cal = ThrustCalibration(grid, paper.guidance.a_max_mps2 * paper.guidance.Ts_s)
    from formfly.guidance.discretize import push

    x = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    rng = np.random.default_rng(3)
    cal.observe(0, x)
    for k in range(40):
        a_cmd = 1.8e-3 * _unit(rng.normal(size=3))
        a = np.zeros((grid.N, 3))
        a[k] = 0.97 * a_cmd
        x = push(grid, x, a, "zoh", k)[k + 1]
        cal.commanded(k + 1, a_cmd * grid.Ts)
        cal.observe(k + 1, x)
    # with exact states, ŝ − 1 is the true −3 % shrunk by the prior only: S / (w₀ + S)
    S = 40 * (1.8e-3 * grid.Ts) ** 2
    w0 = ThrustCalibration.PRIOR_NODES * (paper.guidance.a_max_mps2 * grid.Ts) ** 2
    assert cal.scale - 1.0 == pytest.approx(-0.03 * S / (w0 + S), rel=1e-3)


def test_mpc_keeps_a_plan_that_still_lands(paper):
    """The event trigger: from the plan's own predicted state the MPC does not re-plan; a
    1 m error off that state makes it re-plan."""
    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    k = 40
    x_k = plan.x_flown[k]
    axis = plan.a[k] / np.linalg.norm(plan.a[k])
    assert mpc.update(k, x_k, axis) is None and mpc.counts["replans"] == 0
    new = mpc.update(k + 1, plan.x_flown[k + 1] + np.r_[1.0, 0, 0, 0, 0, 0], axis)
    assert new is not None and mpc.counts["replans"] == 1 and new.summary["k_start"] == k + 1


def test_every_node_replanning_replans_a_plan_that_still_lands(paper):
    """``guidance.replan = "every-node"``: from the plan's own predicted state, where the
    event trigger keeps the plan, the MPC re-plans, and the new plan still lands from there
    with about the same fuel (it is the same program from the same state)."""
    scn = paper.with_overrides({"guidance.replan": "every-node"})
    mpc = MpcGuidance(scn, formfly.Formation.from_scenario(scn), frame_rate_max=1.1e-3)
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(scn.deputy.q0))
    k = 40
    axis = plan.a[k] / np.linalg.norm(plan.a[k])
    new = mpc.update(k, plan.x_flown[k], axis)
    assert new is not None and mpc.counts["replans"] == 1 and new.summary["k_start"] == k
    assert all(new.summary["in_box"])
    rest = lambda p: np.sum(np.linalg.norm(p.a[k:], axis=1)) * scn.guidance.Ts_s  # noqa: E731
    assert rest(new) == pytest.approx(rest(plan), rel=0.02)


def _reduced_margins_flight(paper):
    """The paper's scenario at N = 175 from attitude seed 25 of the robustness study, where the
    nominal margins have no plan: its scenario, the MPC and its first plan (reduced margins)."""
    scn = paper.with_overrides({"guidance.N": 175, "deputy.q0": random_attitude(25).tolist()})
    mpc = MpcGuidance(scn, formfly.Formation.from_scenario(scn), frame_rate_max=1.1e-3)
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(scn.deputy.q0))
    return scn, mpc, plan


def _last_burn_axis(plan, k):
    """The unit thrust direction of the plan's last burn at or before node ``k``."""
    burns = np.flatnonzero(np.linalg.norm(plan.a[: k + 1], axis=1) > 1e-6)
    return plan.a[burns[-1]] / np.linalg.norm(plan.a[burns[-1]])


def _flown_miss(mpc, p):
    """Plan ``p``'s flown terminal error, in boxes (its worst axis)."""
    return float(np.max(np.abs(p.x_flown[-1] - mpc.desired_N) / mpc.box))


def _offset_to(mpc, plan, k, dx, level):
    """The plan's state at node ``k`` moved along ``dx`` until the worst component of the
    predicted terminal error is ``level`` boxes: the push is affine in the state at these
    offsets, so the scale is the smallest positive root over the components and signs."""
    base = mpc.predicted_miss(k, plan.x_flown[k]) / mpc.box
    per = mpc.predicted_miss(k, plan.x_flown[k] + dx) / mpc.box - base
    with np.errstate(divide="ignore"):
        roots = np.r_[(level - base) / per, (-level - base) / per]
    return plan.x_flown[k] + np.min(roots[roots > 0]) * dx


def test_the_noise_aware_band_holds_before_the_trim_phase_and_not_in_it(paper):
    """A predicted terminal error 0.9 of the box, outside the band (three quarters) by less
    than its own 1σ: before the trim phase the plan is kept (the estimate's noise is not
    chased), and re-planned without the covariance; in the trim phase it is re-planned with
    it too (there the filter reveals the last burns' real outcome, and a kept plan would
    ride to the box's edge)."""
    f = formfly.Formation.from_scenario(paper)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    axis0 = formfly.core.attitude.body_minus_x_axis(paper.deputy.q0)

    def fresh():
        mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
        return mpc, mpc.first_plan(x0, axis0)

    mpc, plan = fresh()
    assert 0.0 < mpc.policy.replan_band < 0.9
    for k, kept in ((40, True), (mpc.trim_node + 1, False)):
        # a velocity offset that puts the worst predicted component at 0.9 of the box; then
        # a covariance whose 1σ carried to t_f is at least 0.3 of the box on every component,
        # so that band + 1σ > 0.9 everywhere
        x = _offset_to(mpc, plan, k, np.r_[0.0, 0.0, 0.0, 1e-4, 0.0, 0.0], 0.9)
        # (affine to ~1e-8 of the box: the push's nonlinearity is the offset's drift over
        # the orbit's radius, 0.1 m against 6900 km)
        assert np.max(np.abs(mpc.predicted_miss(k, x) / mpc.box)) == pytest.approx(0.9, abs=1e-6)
        P = np.diag([1e-4] * 3 + [1e-8] * 3)
        P *= (0.3 / np.min(mpc.predicted_sigma(k, x, P) / mpc.box)) ** 2
        burning = np.flatnonzero(np.linalg.norm(plan.a[k:], axis=1) > 1e-6)
        axis = plan.a[k + burning[0]] / np.linalg.norm(plan.a[k + burning[0]])
        assert k >= mpc.trim_node or mpc.reachable(k, axis)
        got = mpc.update(k, x, axis, P)
        assert (got is None) == kept and mpc.counts["replans"] == (0 if kept else 1)
        if kept:  # the same state without the covariance: the plain band re-plans
            assert mpc.update(k, x, axis) is not None
        mpc, plan = fresh()


def test_a_first_plan_flown_with_reduced_margins_is_kept_on_its_own_course(paper):
    """Flown with reduced margins (``margin_scale`` s < 1), the first plan aims at
    1 − s (1 − W) of the box, further out than the nominal band 1 − W for s < ⅔. The band is
    scaled with the other margins (1 − s W), so the plan, flown on its own predicted states,
    is kept; a state that puts its predicted error past that band is re-planned. (With the
    band held at 1 − W, this plan was re-planned at node 1, every margin given up, and the
    flight missed by 33 boxes.)"""
    scn, mpc, plan = _reduced_margins_flight(paper)
    s = mpc.policy.margin_scale
    assert 0.0 < s < 2.0 / 3.0
    assert mpc.policy.box_fraction < mpc.policy.replan_band
    # (the same affine map of s as the policy's: equal to rounding)
    band = 1.0 - s * (1.0 - mpc.nominal.replan_band)
    assert mpc.policy.replan_band == pytest.approx(band, abs=1e-12)
    k = 1
    axis = formfly.core.attitude.body_minus_x_axis(scn.deputy.q0)
    assert mpc.reachable(k, axis)
    # (the plan's own state at node 1 predicts its aim: above the nominal band, inside its own)
    aimed = np.max(np.abs(mpc.predicted_miss(k, plan.x_flown[k]) / mpc.box))
    assert mpc.nominal.replan_band < aimed < mpc.policy.replan_band
    assert mpc.update(k, plan.x_flown[k], axis) is None and mpc.counts["replans"] == 0
    # a state that predicts the error halfway between its band and the box's edge: re-planned
    level = 0.5 * (1.0 + mpc.policy.replan_band)
    x = _offset_to(mpc, plan, k + 1, np.r_[0.0, 0.0, 0.0, 1e-4, 0.0, 0.0], level)
    mpc.update(k + 1, x, axis)
    assert mpc.counts["replans"] == 1


def test_mpc_replans_a_plan_whose_burns_the_body_cannot_reach(paper):
    """The reach trigger: on course, but with the body turned away from the plan's remaining
    burns further than it can turn by then, the MPC re-plans, and the new plan's burns all lie
    within reach of that axis; turned by less than one node's reach, it keeps the plan."""
    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    k = 40
    d = plan.a[k] / np.linalg.norm(plan.a[k])
    side = _unit(np.cross(d, [0.0, 0.0, 1.0]))
    step = mpc.ladder[0].theta_cone  # one node's reach, rad
    near = math.cos(0.5 * step) * d + math.sin(0.5 * step) * side
    assert mpc.reachable(k, near)
    assert mpc.update(k, plan.x_flown[k], near) is None and mpc.counts["replans"] == 0
    away = -d  # the body pointing against the burn under way
    assert not mpc.reachable(k + 1, away)
    new = mpc.update(k + 1, plan.x_flown[k + 1], away)
    assert new is not None and mpc.counts["replans_unreachable"] == 1
    assert mpc.reachable(k + 1, away)  # the new plan is flyable from where the body points


@pytest.fixture(scope="module")
def gps_run(paper):
    scn = paper.with_overrides({"navigation.sensor": "relative-gps", "dynamics.j2": True})
    return simulate(scn, disturbances=Disturbances(seed=11))


def test_filtered_navigation_is_consistent_and_better_than_the_sensor(gps_run):
    """In the closed loop (J2 model, thrust known to the filter), the filter's time-averaged
    NEES lies within the χ² bounds of a consistent filter (or below: a conservative one), and
    its velocity error ends well under the sensor's 0.5 mm/s."""
    s = gps_run.summary
    assert s["navigation_sensor"] == "relative-gps"
    _, hi = chi2_average_bounds(6, 1000)
    assert 0.3 * 6 < s["navigation_mean_nees"] < hi
    est = gps_run.trajectory[:, -6:]
    truth = gps_run.trajectory[:, 1:7]
    rms_v = np.sqrt(np.mean((est[400:, 3:] - truth[400:, 3:]) ** 2))
    assert rms_v < 0.5e-3 / 3
    assert np.all(np.abs(s["navigation_terminal_velocity_error_mps"]) < 3 * np.array(
        s["navigation_terminal_sigma"][3:]
    ))  # fmt: skip


def test_relative_gps_run_lands_on_the_paper_scenario_with_j2(gps_run):
    s = gps_run.summary
    assert s["dynamics"] == "mu+J2"
    assert s["landed"], s["notes"]


def test_trim_replan_aims_inside_the_box_within_the_bodys_reach(paper):
    """A re-plan in the trim phase whose 25 % aim is out of reach aims halfway between the
    tightest reachable error and the box's edge: inside the box by a margin, where the
    fuel-optimal plan to the whole box ends on its edge; and every node it points at lies
    within the body's reach from the axis it has now ((j − k + ½) turns of the plan's rate)."""
    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    k = paper.guidance.N - 4
    axis = plan.a[k] / np.linalg.norm(plan.a[k])
    # late, an along-track velocity error of a third of what the trim's cap delivers over
    # the four intervals left: within the box's reach, not within the aim's
    dv = 0.3 * mpc.policy.trim_fraction * paper.guidance.a_max_mps2 * 4 * paper.guidance.Ts_s
    x = plan.x_flown[k] + np.r_[0.0, 0.0, 0.0, 0.0, dv, 0.0]
    new = mpc.update(k, x, axis)
    assert new is not None and mpc.rung == 2  # the margins' aim is out of reach

    edge = mpc.ladder[2].replan(x, axis, k_start=k)  # fuel-optimal to the whole box
    assert _flown_miss(mpc, edge) > 0.99
    assert _flown_miss(mpc, new) < 0.9
    # the margin costs fuel (10 % here), up to the re-plans' own gap to their optima
    gap = mpc.ladder[2].options.gap_tolerance
    assert new.summary["delta_v_mps"] >= edge.summary["delta_v_mps"] * (1 - gap)
    a = new.a[k:]
    norms = np.linalg.norm(a, axis=1)
    live = norms > mpc.policy.pointing_threshold_fraction * paper.guidance.a_max_mps2
    angle = np.arccos(np.clip(a[live] @ axis / norms[live], -1.0, 1.0))
    reach = (np.flatnonzero(live) + 0.5) * mpc.ladder[2].theta_cone + 1e-3
    assert np.all(angle <= reach)


def test_whole_box_rungs_aim_halfway_inside_the_box_throughout(paper):
    """Mid-flight, long before the trim phase, the whole-box rung aims halfway between the
    tightest reachable error and the box's edge, not at the edge itself: a loop that re-plans
    to the edge rides it with no room for the execution errors still to come."""
    from functools import partial

    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    k = paper.guidance.N // 2
    assert k < mpc.trim_node
    burning = np.flatnonzero(np.linalg.norm(plan.a[k:], axis=1) > 1e-6)[0] + k
    axis = plan.a[burning] / np.linalg.norm(plan.a[burning])
    x = plan.x_flown[k] + np.r_[0.0, 0.0, 0.0, 0.0, 0.02, 0.0]

    edge = mpc.ladder[2].replan(x, axis, k_start=k)  # fuel-optimal to the whole box
    halfway = mpc._halfway_plan(2, x, axis, k)
    closest = mpc.halfway_planners[2][0].replan(x, axis, k_start=k)
    assert _flown_miss(mpc, edge) > 0.99
    b_star, ended = _flown_miss(mpc, closest), _flown_miss(mpc, halfway)
    assert b_star < 0.5  # so the aim is (1 + b*)/2 of the box, inside by a margin
    assert ended <= 0.5 * (1.0 + b_star) + 1e-3 and ended < 0.8
    # rung 2 is the halfway plan alone; rung 3 tries it (with the trim cap, then without)
    # before its own edge, then about the plan being flown, then afresh
    mpc.rung = 2
    tried = [(r, fn) for r, fn, _ in mpc._rungs(k) if r in (2, 3)]
    assert [r for r, _ in tried] == [2, 3, 3, 3, 3, 3]
    assert all(isinstance(fn, partial) for _, fn in tried[:3])
    assert tried[2][1].keywords == {"trimmed": False}


def test_trim_phase_rungs_aim_at_the_tightest_reachable_error(paper):
    """In the trim phase no large burn follows, so rung 2's halfway plan aims at the closest
    approach's error b* itself (plus the planner's edge slack), not halfway to the box's edge:
    from a state 1.75 velocity boxes off, three nodes into the trim phase, the plan ends within
    the slack of b*, and nearer the box's centre than the mid-flight rule's (1 + b*)/2."""
    from formfly.simulation import TIGHT_AIM_SLACK

    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    k = mpc.trim_node + 3
    axis = _last_burn_axis(plan, k)
    x = plan.x_flown[k] + np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 6e-4]

    assert np.max(np.abs(mpc.predicted_miss(k, x)) / mpc.box) > 1.5
    reach = _flown_miss(mpc, mpc.halfway_planners[2][0].replan(x, axis, k_start=k))
    assert mpc.policy.box_fraction < reach < 0.5
    tight = mpc._halfway_plan(2, x, axis, k)
    # (the aim is b* + slack on the program's model; its push through the dynamics differs
    # by the solver's tolerance, 1e-7 in program units, far inside a second slack)
    assert _flown_miss(mpc, tight) <= reach + 2.0 * TIGHT_AIM_SLACK
    # (with b* < 0.5 the halfway aim (1 + b*)/2 lies over 0.24 boxes beyond b* + 2 slack)
    assert _flown_miss(mpc, tight) < 0.5 * (1.0 + reach) - 0.24


def test_a_flight_with_reduced_margins_aims_its_halfway_rungs_as_the_nominal_policy(paper):
    """The halfway rungs look for the tightest aim still reachable; flown with reduced margins,
    the policy's aim 1 − s (1 − W) is what the first plan gave up to exist, not a floor for
    them. At the trim phase's first node, from a state 1.2 boxes off, rung 2 ends within the
    slack of b*, under the reduced aim (held at it, the plan ended at that aim, 0.906)."""
    from formfly.simulation import TIGHT_AIM_SLACK

    _, mpc, plan = _reduced_margins_flight(paper)
    assert mpc.policy.margin_scale < 1.0
    k = mpc.trim_node
    axis = _last_burn_axis(plan, k)
    x = _offset_to(mpc, plan, k, np.r_[0.0, 0.0, 0.0, 1e-4, 0.0, 0.0], 1.2)

    reach = _flown_miss(mpc, mpc.halfway_planners[2][0].replan(x, axis, k_start=k))
    assert reach + 2.0 * TIGHT_AIM_SLACK < mpc.policy.box_fraction
    tight = mpc._halfway_plan(2, x, axis, k)
    # (b* + slack on the program's model; the push through the dynamics differs by the
    # solver's tolerance, far inside a second slack; or the nominal aim, if b* is inside it)
    assert _flown_miss(mpc, tight) <= max(reach, mpc.nominal.box_fraction) + 2.0 * TIGHT_AIM_SLACK


def test_a_fallback_ending_nearer_the_edge_than_the_plan_flown_keeps_that_plan(paper, monkeypatch):
    """A re-plan off the band whose fallback rung answers with a plan ending nearer the box's
    edge than the plan being flown (which the body reaches and can fly) keeps that plan, and
    the rung is not taken; a fallback that ends nearer the centre is flown."""
    f = formfly.Formation.from_scenario(paper)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    axis0 = formfly.core.attitude.body_minus_x_axis(paper.deputy.q0)
    k = 120

    def flown_from(aim):
        mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
        plan = mpc.first_plan(x0, axis0)
        mpc.rung = 2  # (the halfway rung first)
        burns = np.flatnonzero(np.linalg.norm(plan.a[k:], axis=1) > 1e-6)
        axis = plan.a[k + burns[0]] / np.linalg.norm(plan.a[k + burns[0]])
        assert mpc.reachable(k, axis)
        # off the band (three quarters of the box), inside the box: a velocity offset that
        # puts the worst component at 0.9
        x = _offset_to(mpc, plan, k, np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 1e-5], 0.9)
        active = float(np.max(np.abs(mpc.predicted_miss(k, x)) / mpc.box))
        assert mpc.policy.replan_band < active < 1.0

        def answer(rung, x, axis, node, trimmed=True):  # rung 2 aims at `aim` of the box
            planner = mpc.halfway_planners[2][1]
            planner.aim_at(aim)
            return planner.replan(x, axis, k_start=node)

        monkeypatch.setattr(mpc, "_halfway_plan", answer)
        return mpc, mpc.update(k, x, axis), active

    mpc, new, active = flown_from(0.999)
    assert new is None and mpc.counts["replans_kept_nearer"] == 1 and mpc.rung == 2
    assert mpc.counts["replan_fallbacks"] == {}
    mpc, new, active = flown_from(0.5)
    assert new is not None and mpc.counts["replans_kept_nearer"] == 0
    assert _flown_miss(mpc, new) < active


def test_the_predicted_terminal_sigma_is_the_estimates_covariance_carried_by_the_plan(paper):
    """MpcGuidance.predicted_sigma against an independent carry of the estimate's covariance:
    the transition from a mid-maneuver node to t_f under the plan's thrust by central
    differences of formfly.propagate_relative (DOP853), σ = √diag(Φ P Φᵀ). The guidance's
    one-sided differences of the compiled RK4 push differ by its step error and the motion's
    curvature over 1σ, both far below 1e-3 of σ (RK4 at Ts/2 on a 5677 s orbit; σ ~ mm
    against the orbit's 6900 km)."""
    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    plan = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    k = 120
    x = plan.x_flown[k]
    P = np.diag([3e-3**2] * 3 + [5e-5**2] * 3)
    P[0, 3] = P[3, 0] = 0.5 * 3e-3 * 5e-5  # (a position-velocity correlation)
    got = mpc.predicted_sigma(k, x, P)

    def carried(x_k):
        # node by node: the held thrust is constant on each interval, so DOP853 integrates a
        # smooth field there instead of shrinking its steps at every jump
        for t0, t1 in zip(plan.t[k:-1], plan.t[k + 1 :], strict=True):
            a = plan.thrust_at(0.5 * (t0 + t1))
            x_k = formfly.propagate_relative(f, x_k, [t0, t1], lambda t, y, a=a: a)[-1]
        return x_k

    phi = np.empty((6, 6))
    for i, h in enumerate([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3]):
        dx = np.zeros(6)
        dx[i] = h
        phi[:, i] = (carried(x + dx) - carried(x - dx)) / (2.0 * h)
    want = np.sqrt(np.diag(phi @ P @ phi.T))
    assert np.allclose(got, want, rtol=1e-3, atol=0.0)


def test_the_ladder_asks_for_the_box_again_after_a_closest_approach(paper):
    """The ladder is sticky for margins, not for the box: after a re-plan on the closest
    approach (rung 4) the next one starts at the physical limits (rung 3) again, and before it
    gives the box up it plans rung 3 afresh, about the natural motion."""
    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    last = len(mpc.ladder) - 1
    mpc.rung = last
    order = [r for r, _, _ in mpc._rungs(100)]
    assert order[0] == last - 1 and order[-1] == last
    names = [getattr(p, "__name__", "") for _, p, _ in mpc._rungs(100)]
    assert names.count("_fresh_plan") == 1
    # (about the flown plan first: its directions are where the body is turning)
    assert names.index("_active_plan") == names.index("_fresh_plan") - 1
    mpc.rung = 1
    assert next(r for r, _, _ in mpc._rungs(100)) == 1  # (a margin given up stays given up)


def test_a_plan_about_the_flown_plan_keeps_the_box_when_rung_3s_own_ones_fail(paper, monkeypatch):
    """Before the box is given up, rung 3 is planned about the plan being flown: where its own
    re-plan and its fresh plan (about the natural motion) have no answer but that one has, the
    re-plan flies it and the box is kept (no closest approach counted). The planner is
    replaced by one that answers only about the flown plan, so the ladder itself is tested."""
    from dataclasses import replace

    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    first = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    physical = mpc.ladder[len(mpc.ladder) - 2]
    refused = replace(first, status="infeasible", a=None, x=None, x_flown=None, sigma=None)
    real = type(physical).plan
    asked = []

    def only_about_the_flown_plan(self, x, axis=None, k_start=0, reference=None):
        if self is not physical:
            return refused  # (the halfway planners too: no other answer)
        about_flown = reference is not None and np.array_equal(reference, first.a)
        asked.append(about_flown)
        return real(self, x, axis, k_start, reference) if about_flown else refused

    monkeypatch.setattr(physical, "replan", lambda *args, **kwargs: refused)
    monkeypatch.setattr(type(physical), "plan", only_about_the_flown_plan)
    mpc.rung = len(mpc.ladder) - 2  # (the physical limits last answered)
    k = 40
    axis = first.a[k] / np.linalg.norm(first.a[k])
    new = mpc._replan(k, first.x_flown[k], axis, None)
    assert asked == [True]  # (asked about the flown plan once; the fresh plan not needed)
    assert new is not None and new.feasible
    assert mpc.counts["replan_box_given_up"] == 0 and mpc.rung == len(mpc.ladder) - 2


def test_a_closest_approach_no_nearer_than_the_flown_plan_leaves_it_flown(paper, monkeypatch):
    """Where no rung with the box answers, the closest approach replaces the plan being flown
    only if it ends nearer the box. Every planner but the closest approach's is made to
    refuse; the closest approach's own answer is then judged against the active plan's
    predicted miss: a miss the active plan beats keeps the active plan (a failed re-plan,
    counted in ``replans_kept_active``, the box not given up while that plan lands), and one
    it does not beat is flown (the box given up)."""
    from dataclasses import replace

    f = formfly.Formation.from_scenario(paper)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    first = mpc.first_plan(x0, formfly.core.attitude.body_minus_x_axis(paper.deputy.q0))
    closest = mpc.ladder[-1]
    refused = replace(first, status="infeasible", a=None, x=None, x_flown=None, sigma=None)
    real = type(closest).plan

    def only_the_closest(self, x, axis=None, k_start=0, reference=None):
        return real(self, x, axis, k_start, reference) if self is closest else refused

    monkeypatch.setattr(type(closest), "plan", only_the_closest)
    monkeypatch.setattr(
        type(closest), "replan", lambda self, x, axis, k_start=0: self.plan(x, axis, k_start)
    )
    k = 40
    axis = first.a[k] / np.linalg.norm(first.a[k])
    x = first.x_flown[k]
    assert real(closest, x, axis, k, None).a is not None  # (the closest approach answers)
    # the active plan predicted on target, nearer than any closest approach: kept
    assert mpc._replan(k, x, axis, None, active_miss=0.0) is None
    assert mpc.active is first
    assert mpc.counts["replans_kept_active"] == 1 and mpc.counts["replan_box_given_up"] == 0
    # predicted further: the closest approach is flown, and the box counted as given up
    # (each solve's projection onto the body's reach differs: "further" is taken as without
    # bound, so that any of them is nearer)
    new = mpc._replan(k, x, axis, None, active_miss=math.inf)
    assert new is not None and mpc.active is new and mpc.rung == len(mpc.ladder) - 1
    assert mpc.counts["replan_box_given_up"] == 1


def test_the_first_plan_flies_half_the_longest_time_reserve_that_fits(paper):
    """The policy's reserve R = π / ω_p in whole nodes; the first plan asks rung 0 with 2R, R,
    R/2, R/4 in turn and flies half the first that has a plan the body can fly, at most R: a
    reserve that just fits would leave the burns before it at the edge of their feasibility.
    The reserve's nodes before the trim phase coast (the planner's THRUST_ON_FRACTION).
    """
    from formfly.simulation import RESERVE_HALVINGS

    f = formfly.Formation.from_scenario(paper)
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    axis = formfly.core.attitude.body_minus_x_axis(paper.deputy.q0)
    mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
    nominal = mpc.nominal.reserve_nodes
    assert nominal * paper.guidance.Ts_s >= math.pi / (
        mpc.nominal.plan_rate_fraction * paper.guidance.omega_max_rad_s
    )
    plan = mpc.first_plan(x0, axis)
    R, trim = mpc.policy.reserve_nodes, mpc.trim_node
    probe = MpcGuidance(paper, f, frame_rate_max=1.1e-3)

    def fits(nodes):
        probe.ladder[0].set_reserve(nodes)
        trial = probe.ladder[0].plan(x0, axis)
        return trial.a is not None and not probe._unflyable(trial, 0, axis)

    candidates = [(2 * nominal) >> j for j in range(RESERVE_HALVINGS + 2)]
    longest = next(n for n in candidates if fits(n))
    assert longest < 2 * nominal  # (the paper's horizon: not every candidate fits)
    assert R == min(longest // 2, nominal) > 0
    # (a coast by the planner's measure: at most THRUST_ON_FRACTION of a_max, its cap, and the
    # solver's tolerance on the cap's row and cone, tolerances.row_slack and cone_slack: 6e-6
    # of a_max on the paper's plans, within 1 % of the cap)
    coast = 1.01 * THRUST_ON_FRACTION * mpc.u_max_mps2
    assert np.max(np.linalg.norm(plan.a[trim - R : trim], axis=1)) <= coast


def test_a_late_shortfall_gives_the_time_reserve_back_at_rung_0(paper):
    """A burn that falls short early is corrected with the reserve kept. One that falls short
    in the last nodes before the reserve has no plan with it (its burns are at rung 0's cap):
    the re-plan gives the reserve back (for good, ``reserve_released_node``), and rung 0
    answers with every other margin, burning in the reserve's nodes, aimed at W of the box."""
    f = formfly.Formation.from_scenario(paper)
    g = paper.guidance
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    axis0 = formfly.core.attitude.body_minus_x_axis(paper.deputy.q0)
    for late in (False, True):
        mpc = MpcGuidance(paper, f, frame_rate_max=1.1e-3)
        plan = mpc.first_plan(x0, axis0)
        R, trim = mpc.policy.reserve_nodes, mpc.trim_node
        assert R > 0
        burns = np.flatnonzero(np.linalg.norm(plan.a, axis=1) > 0.5 * g.a_max_mps2)
        k = trim - R - 3 if late else int(burns[0]) + 2  # (inside a burn, late or first)
        u = plan.a[k] / np.linalg.norm(plan.a[k])
        x = plan.x_flown[k] - np.r_[0.0, 0.0, 0.0, 0.5 * g.a_max_mps2 * g.Ts_s * u]
        new = mpc.update(k, x, u)
        assert new is not None and mpc.rung == 0
        reserve = np.linalg.norm(new.a[trim - R : trim], axis=1)
        end = float(np.max(np.abs(new.x_flown[-1] - mpc.desired_N) / mpc.box))
        # (aimed at W of the box; the plan's consistency allows its nonlinear push a tenth of
        # the box off the linear prediction)
        assert end <= mpc.policy.box_fraction + 0.1
        if late:
            assert mpc.counts["reserve_released_node"] == k
            assert mpc.ladder[0].options.reserve_nodes == 0
            assert np.max(reserve) > 0.1 * g.a_max_mps2
        else:
            assert mpc.counts["reserve_released_node"] is None
            assert np.max(reserve) <= 1.01 * THRUST_ON_FRACTION * g.a_max_mps2  # (its cap)

"""The pointing's chain of turns (formfly.guidance.program.count_unflyable): the burns a body
turning at a bounded rate cannot reach in time, which the paper's pair limit (Eq. 41) lets a
plan contain next to a smaller burn."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from formfly.guidance.program import count_unflyable, project_flyable


def _unflyable_reference(a, d0, k, growth, above, tol):
    """The same chain from its definition, as array arithmetic: the pointed nodes j ≥ k in
    order, the first reached from d0 by (j − k + ½) growth, each next from the one before by
    (j − i) growth."""
    norms = np.linalg.norm(a, axis=1)
    nodes = np.flatnonzero((norms > above) & (np.arange(len(a)) >= k))
    if nodes.size == 0:
        return 0
    units = a[nodes] / norms[nodes, None]
    origins = np.vstack([d0, units[:-1]])
    steps = np.diff(np.r_[k - 0.5, nodes])
    angles = np.arccos(np.clip(np.einsum("ij,ij->i", units, origins), -1.0, 1.0))
    return int(np.sum(angles > np.minimum(steps * growth, math.pi) + tol))


#: Random chains: plans of full burns, trickles below the pointing threshold and coasts, a
#: turn per node, a pointing threshold.
chains = given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 40),
    growth=st.floats(1e-3, 1.0),
    above=st.sampled_from([1e-3, 0.05, 0.5]),
)


def _random_chain(seed, n):
    """Node thrusts (n, 3), a unit axis and a start node, from ``seed``."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 3)) * rng.choice([0.0, 1e-4, 1.0], size=(n, 1))
    d0 = rng.normal(size=3)
    return a, d0 / np.linalg.norm(d0), int(rng.integers(0, n))


@chains
def test_compiled_chain_counts_as_its_definition(seed, n, growth, above):
    """The compiled pass counts what the chain's definition counts, over plans of full burns,
    trickles below the pointing threshold and coasts, from any start node."""
    a, d0, k = _random_chain(seed, n)
    tol = 1e-3
    assert count_unflyable(a, d0, k, growth, above, tol) == _unflyable_reference(
        a, d0, k, growth, above, tol
    )


def test_the_paper_pair_limit_admits_a_turn_the_chain_refuses():
    """Eq. 41 bounds the turn through σ, not |a|: two consecutive burns of 0.126 and 0.321
    a_max, 108° apart (a pair of a random study's first plan), meet it with σ = 0.4 on both
    (|a_k| ≤ σ_k holds: the relaxation pays fuel it does not burn) where the limit
    θ = ω_max Ts is 4°. The chain counts the second burn as out of reach, and a turn of θ
    between burns as in reach."""
    theta = math.radians(4.0)
    kappa = math.cos(theta)
    a1 = np.array([0.126, 0.0, 0.0])
    turn = math.radians(108.0)
    a2 = 0.321 * np.array([math.cos(turn), math.sin(turn), 0.0])
    sigma = 0.4
    lhs = np.linalg.norm(np.r_[(math.sqrt(3) / 2) * (a2 - a1), 0.5 * (a2 + a1)])
    rhs = math.sqrt(1.0 - kappa / 2.0) * (sigma + sigma) / math.sqrt(2.0)
    assert max(np.linalg.norm(a1), np.linalg.norm(a2)) <= sigma and lhs <= rhs
    d0 = a1 / np.linalg.norm(a1)
    a = np.vstack([a1, a2])
    assert count_unflyable(a, d0, 0, theta, 1e-3, 1e-6) == 1
    a_turn = np.vstack([a1, 0.321 * np.array([math.cos(theta), math.sin(theta), 0.0])])
    assert count_unflyable(a_turn, d0, 0, theta * (1 + 1e-9), 1e-3, 1e-6) == 0


def test_an_unflyable_relaxed_first_plan_is_flown_in_the_exact_formulation(paper):
    """The paper's scenario at N = 150 from a random attitude (seed 11): rung 0's plan in the
    paper's relaxation has a burn the pointing cannot turn the body to in time. The loop's
    first plan is then the exact formulation's from the same start, with its include angles
    within the limit, every burn in the chain's reach, and its end state, flown through the
    nonlinear model, in the terminal box."""
    from formfly.core.attitude import body_minus_x_axis
    from formfly.geometry import Formation
    from formfly.simulation import MpcGuidance
    from formfly.studies import random_attitude

    scn = paper.with_overrides({"guidance.N": 150, "deputy.q0": random_attitude(11).tolist()})
    mpc = MpcGuidance(scn, Formation.from_scenario(scn), frame_rate_max=1.2e-3)
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    axis = body_minus_x_axis(scn.deputy.q0)
    mpc.ladder[0].set_reserve(0)  # (N = 150 has no room for the time reserve: given up)
    relaxed = mpc.ladder[0].plan(x0, axis)
    assert relaxed.summary["formulation"] == "wu2010"
    assert mpc.unflyable_turns(relaxed, 0, axis) > 0
    plan = mpc.first_plan(x0, axis)
    assert plan.status == "optimal" and plan.summary["formulation"] == "exact"
    assert plan.summary["include_angle_violations"] == 0
    assert mpc.unflyable_turns(plan, 0, axis) == 0
    assert mpc.counts["replans_exact"] == 1
    assert plan.summary["consistent"]
    assert np.all(np.abs(plan.x_flown[-1] - mpc.desired_N) <= mpc.box)


def _paper_mpc(paper, **overrides):
    from formfly.core.attitude import body_minus_x_axis
    from formfly.geometry import Formation
    from formfly.simulation import MpcGuidance

    scn = paper.with_overrides(overrides) if overrides else paper
    mpc = MpcGuidance(scn, Formation.from_scenario(scn), frame_rate_max=1.2e-3)
    mpc.ladder[0].set_reserve(0)  # (rung 0 as after a first plan without the time reserve)
    return scn, mpc, body_minus_x_axis(scn.deputy.q0)


def test_the_reach_trigger_asks_what_the_body_can_turn_to(paper):
    """The trigger checks a plan's burns at the body's rate, whichever rung made it.

    A burn at node j beyond rung 0's cones, (j + ½) ω_p Ts with ω_p the plan's reserve rate,
    is still within reach of the body. The body's cones are (j + ½) ω_s Ts, with ω_s the
    pointing's rate relative to RM, faster. So the trigger keeps the plan: the plan's slower
    rate is a reserve the body's lag may use. It is not a bound that each node must keep.
    A burn beyond the body's cones is out of reach for a plan of any rung.
    """
    scn, mpc, axis = _paper_mpc(paper)
    j = 10
    slow, body = mpc.ladder[0].theta_cone, mpc.slew_rate * scn.guidance.Ts_s
    assert body > slow
    # the two cones' edges at node j are well clear of each other: 0.3° against the check's
    # 1 mrad tolerance and the tracker's lag, ω_s T / 2 = 0.19°
    assert (j + 0.5) * (body - slow) / 2 > math.radians(0.3)
    other = np.cross(axis, [0.0, 0.0, 1.0])
    other /= np.linalg.norm(other)
    from dataclasses import replace

    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    plan = mpc.ladder[0].plan(x0, axis)

    def burn_at(angle: float) -> np.ndarray:
        # (drawn in the turn frame, where the cones are: the axis held inertially from node 0,
        # and taken back into RM at node j's pointing time, as a plan's thrusts are)
        a = np.zeros((scn.guidance.N, 3))
        a[j] = scn.guidance.a_max_mps2 * (math.cos(angle) * axis + math.sin(angle) * other)
        return mpc.ladder[0].from_turn_frame(a)

    between = burn_at((j + 0.5) * 0.5 * (slow + body))  # past rung 0's edge, inside the body's
    beyond = burn_at((j + 0.5) * body + math.radians(0.5))  # past the body's edge by 0.5°
    # (0.5°: more than the 1 mrad tolerance and the 0.19° lag together)
    for rung in (0, 3):
        mpc.active_planner = mpc.ladder[rung]
        mpc.active = replace(plan, a=between)
        assert mpc.reachable(0, axis)
        mpc.active = replace(plan, a=beyond)
        assert not mpc.reachable(0, axis)


def test_a_margined_rung_whose_plan_the_body_cannot_fly_hands_over(paper):
    """A rung of margins (0–2) whose answer still has burns the pointing cannot turn the body
    to in time, after its exact twin, gives no answer: the next rung is asked. The physical
    limits (rung 3) answer with what they have."""
    scn, mpc, axis = _paper_mpc(paper)
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    good = mpc.ladder[0].plan(x0, axis)
    assert mpc.unflyable_turns(good, 0, axis) == 0
    bad_a = good.a.copy()
    on = np.flatnonzero(np.linalg.norm(bad_a, axis=1) > 0.5 * scn.guidance.a_max_mps2)
    bad_a[on[1]] = -bad_a[on[0]]  # one node after a burn, the opposite way: 180° in one node
    from dataclasses import replace

    bad = replace(good, a=bad_a)
    assert mpc.unflyable_turns(bad, 0, axis) > 0
    mpc.active = good
    mpc._unhelpful.update(id(t) for t in (mpc._twin(p) for p in mpc.ladder) if t is not None)
    for rung in (0, 1, 2):
        source = mpc.ladder[rung]
        assert mpc._rung_plan(rung, lambda *_: bad, source, x0, axis, 0) is None
    assert mpc._rung_plan(3, lambda *_: bad, mpc.ladder[3], x0, axis, 0) is bad


@chains
def test_a_plan_turned_onto_the_chain_is_flyable_and_keeps_what_was_flyable(seed, n, growth, above):
    """project_flyable turns every burn out of reach onto the chain and nothing else: the
    chain then counts no burn out of reach (with the slack a chain check adds, 1e-9 rad over
    the 1e-3 of the projection: the rotation's rounding is ~1e-15), every magnitude is kept,
    nodes below the pointing threshold or before the start are untouched, and the leading
    burns that were in reach are unchanged, to rounding."""
    a, d0, k = _random_chain(seed, n)
    tol = 1e-3
    turned = project_flyable(a, d0, k, growth, above, tol)
    assert count_unflyable(turned, d0, k, growth, above, tol + 1e-9) == 0
    assert np.allclose(np.linalg.norm(turned, axis=1), np.linalg.norm(a, axis=1), rtol=1e-12)
    norms = np.linalg.norm(a, axis=1)
    untouched = (norms <= above) | (np.arange(n) < k)
    assert np.array_equal(turned[untouched], a[untouched])
    if count_unflyable(a, d0, k, growth, above, tol) == 0:
        assert np.allclose(turned, a, rtol=0.0, atol=1e-12)


def test_a_burn_out_of_reach_is_turned_onto_the_bound_towards_its_origin():
    """A single burn 90° from the axis two nodes ahead, with 10° a node: it is turned in the
    plane of the axis and the burn to (2 + ½) × 10° from the axis (the chain's bound), its
    magnitude kept."""
    growth = math.radians(10.0)
    a = np.zeros((4, 3))
    a[2] = [0.0, 0.3, 0.0]
    d0 = np.array([1.0, 0.0, 0.0])
    turned = project_flyable(a, d0, 0, growth, 1e-3, 0.0)
    bound = 2.5 * growth
    assert np.allclose(turned[2], 0.3 * np.array([math.cos(bound), math.sin(bound), 0.0]))
    assert np.array_equal(turned[[0, 1, 3]], a[[0, 1, 3]])

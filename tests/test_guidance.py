"""The fuel-optimal plan (Wu et al. 2010, §3.1): residuals, ordering, solvers, scaling,
consistency against an independent ECI propagation, formulations, infeasibility."""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_runs import RUN_296
from scipy.integrate import solve_ivp
from tolerances import cone_slack, row_slack

from formfly import Formation
from formfly.cli import main
from formfly.constants import MU_EARTH
from formfly.core.dynamics import relative_jacobian, relative_rhs
from formfly.core.thrust import include_angles
from formfly.guidance import PlanOptions, plan
from formfly.guidance.banded import TOL_GAP_REL
from formfly.guidance.discretize import Grid, discretize, push
from formfly.guidance.planner import (
    REACH_TOLERANCE_RAD,
    THRUST_ON_FRACTION,
    Planner,
    into_turn_frame,
)
from formfly.guidance.program import MIN_CONE, OBJECTIVE_TOL_MPS, Scaling

A_MAX = 0.002


@pytest.fixture(scope="module")
def paper_plan(paper):
    return plan(paper)


@pytest.fixture(scope="module")
def none_plan(paper):
    return plan(paper, formulation="none")


def _box(scn):
    g = scn.guidance
    return np.r_[[g.box_position_m] * 3, [g.box_velocity_mps] * 3]


def test_paper_plan_is_optimal_consistent_and_in_box(paper, paper_plan):
    s = paper_plan.summary
    assert paper_plan.status == "optimal" and s["consistent"]
    assert all(s["in_box"])
    # the flown (nonlinear) terminal state inside the box and within a tenth of it of the plan's
    err = paper_plan.x_flown[-1] - paper_plan.desired[-1]
    assert np.all(np.abs(err) <= _box(paper))
    assert np.all(np.abs(paper_plan.x_flown[-1] - paper_plan.x[-1]) <= _box(paper) / 10)
    assert s["control_hold"] == "zoh" and s["N"] == 200 and s["Ts_s"] == 5.0
    assert s["propellant_kg"] == pytest.approx(200.0 * s["delta_v_mps"] / (400.0 * 9.81))


def test_constraint_residuals(paper, paper_plan):
    """Dynamics of the discrete model to 1e-8 (scaled), every cone, the terminal box."""
    p = paper_plan
    lin = p.linearization
    scale = Scaling().state_weights()
    # the plan's states obey x_{k+1} = x̄_{k+1} + Φ_k (x_k − x̄_k) + Γ_k (a_k − ā_k)
    dx = p.x - lin.x_ref
    da = p.a - lin.a_ref
    pred = np.einsum("kij,kj->ki", lin.Phi, dx[:-1]) + np.einsum("kij,kj->ki", lin.Gamma_minus, da)
    # (p.x is this recursion itself, compiled: rounding of |x| ≤ 10 program units, ~1e-14 a
    # step over 200; 1e-8 is far above it, a wrong Φ or Γ entry far below its 1e-4 and up)
    assert np.max(np.abs((dx[1:] - pred) * scale)) < 1e-8
    norms = np.linalg.norm(p.a, axis=1)
    # to the solver's feasibility tolerance in program units (thrust unit a_max here): a node
    # whose σ did not bound its thrust would be off by a fraction of a_max
    assert np.all(norms <= p.sigma + cone_slack(p, 4) * A_MAX)
    assert np.all(p.sigma <= A_MAX * (1 + row_slack(p)))
    # the paper's relaxed direction-rate cone (Eq. 41), in units of a_max
    kappa = math.cos(paper.guidance.omega_max_rad_s * paper.guidance.Ts_s)
    a = p.a / A_MAX
    sig = p.sigma / A_MAX
    lhs = np.linalg.norm(
        np.hstack([math.sqrt(3) / 2 * (a[1:] - a[:-1]), 0.5 * (a[1:] + a[:-1])]), axis=1
    )
    rhs = math.sqrt(1 - kappa / 2) * (sig[1:] + sig[:-1]) / math.sqrt(2)
    # (the program's pair cone row for row, SOC(7); a wrong κ moves rhs by percents)
    assert np.all(lhs <= rhs + cone_slack(p, 7))
    assert np.all(np.abs(p.x[-1] - p.desired[-1]) <= _box(paper))


def test_discretization_matches_independent_variational_integration(paper, paper_plan):
    """Φ_k, Γ_k of the batched RK4 against DOP853 on the variational equations, per interval."""
    lin = paper_plan.linearization
    grid = Grid.build(Formation.from_scenario(paper), 5.0, 200)
    chief = Formation.from_scenario(paper).chief
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    for k in (0, 57, 199):
        a_k = lin.a_ref[k]

        def rhs(t, z, a_k=a_k):
            x, phi, gam = z[:6], z[6:42].reshape(6, 6), z[42:].reshape(6, 3)
            R, w, wd = chief.radial(t)
            A = relative_jacobian(x[:3], R, w, wd, 3.986e14)
            return np.r_[
                relative_rhs(x, a_k, R, w, wd, 3.986e14), (A @ phi).ravel(), (A @ gam + B).ravel()
            ]

        z0 = np.r_[lin.x_ref[k], np.eye(6).ravel(), np.zeros(18)]
        sol = solve_ivp(
            rhs, (grid.t[k], grid.t[k + 1]), z0, method="DOP853", rtol=1e-12, atol=1e-14
        )
        z = sol.y[:, -1]
        # (np.allclose's default rtol 1e-5 is the bound on these entries of order 1-1000: no
        # rounding near it; RK4's error is (n h)⁵ ≈ 1e-13 of the state, a wrong term ≥ 1e-4)
        assert np.allclose(z[:6], lin.x_ref[k + 1], atol=1e-9)
        assert np.allclose(z[6:42].reshape(6, 6), lin.Phi[k], atol=1e-11)
        assert np.allclose(z[42:].reshape(6, 3), lin.Gamma_minus[k], atol=1e-11)


def test_ordering_of_formulations(paper_plan, none_plan):
    # the relaxation is no dearer, up to each solve's relative gap (2.6e-3 m/s cheaper here)
    paper_objective = paper_plan.summary["objective_mps"]
    assert none_plan.summary["objective_mps"] <= paper_objective * (1 + 2 * TOL_GAP_REL)
    for p in (paper_plan, none_plan):
        # (a plan's Δv exceeds its objective by at most OBJECTIVE_TOL_MPS, the a-posteriori
        # check's; a σ not bounding a node's thrust is off by up to a_max Δt = 0.01 m/s)
        assert p.summary["delta_v_mps"] <= p.summary["objective_mps"] + OBJECTIVE_TOL_MPS


def test_two_solvers_agree(paper):
    clarabel = plan(paper, options=PlanOptions(solvers=("CLARABEL",)))
    ecos = plan(paper, options=PlanOptions(solvers=("ECOS",)))
    assert clarabel.summary["solver"] == "CLARABEL" and ecos.summary["solver"] == "ECOS"
    assert ecos.status == "optimal"
    rel = (
        abs(clarabel.summary["objective_mps"] - ecos.summary["objective_mps"])
        / clarabel.summary["objective_mps"]
    )
    assert rel < 1e-5


def test_rescaling_does_not_change_the_plan(paper, paper_plan):
    other = plan(paper, options=PlanOptions(scaling=Scaling(length_m=1.0, velocity_mps=0.01)))
    assert other.status == "optimal"
    assert other.summary["objective_mps"] == pytest.approx(
        paper_plan.summary["objective_mps"], rel=1e-6
    )
    assert np.max(np.abs(other.a - paper_plan.a)) < 1e-4 * A_MAX


def _eci_two_body_flight(scn, p):
    """Fly the plan's thrust on the deputy in ECI under point-mass gravity, independently of the
    relative dynamics: r̈ = −μ r / |r|³ + C_RM←ECI(t)ᵀ a_RM(t)."""
    f = Formation.from_scenario(scn)
    mu = f.mu
    r0, v0 = f.rm_to_eci(0.0, scn.deputy.r0_m, scn.deputy.v0_mps)
    y = np.r_[r0, v0]
    for k in range(scn.guidance.N):
        t0, t1 = p.t[k], p.t[k + 1]

        def rhs(t, y, k=k):
            C = f.chief_state(t).rm_matrix
            a_rm = p.a[k] if p.hold == "zoh" else p.thrust_at(t)
            return np.r_[y[3:], -mu * y[:3] / np.linalg.norm(y[:3]) ** 3 + C.T @ a_rm]

        y = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-12, atol=1e-9).y[:, -1]
    r, v = f.eci_to_rm(p.t[-1], y[:3], y[3:])
    return np.r_[r, v]


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_consistency_against_independent_eci_propagation(paper, hold):
    p = plan(paper, hold=hold)
    assert p.status == "optimal"
    xf = _eci_two_body_flight(paper, p)
    box = _box(paper)
    assert np.all(np.abs(xf - p.desired[-1]) <= box), (xf - p.desired[-1]) / box
    assert np.all(np.abs(xf - p.x[-1]) <= box / 10)
    # and the planner's own nonlinear push agrees with the independent flight far more closely
    assert np.max(np.abs(xf[:3] - p.x_flown[-1, :3])) < 1e-5


@pytest.mark.parametrize(("trim_nodes", "reserve_nodes"), [(0, 30), (10, 25)])
def test_a_time_reserve_coasts_on_the_target_orbit_into_the_box(paper, trim_nodes, reserve_nodes):
    """PlanOptions.reserve_nodes: the nodes before the trim phase (before t_f without one)
    coast by the planner's measure, no thrust above THRUST_ON_FRACTION of a_max beyond the
    solver's tolerance on σ ≤ cap and |a| ≤ σ, and the plan, flown in ECI independently of
    the relative dynamics, still ends in the box: the deputy coasts on the target's natural
    orbit."""
    opts = PlanOptions(trim_nodes=trim_nodes, trim_fraction=0.3)
    p = Planner(paper, options=replace(opts, reserve_nodes=reserve_nodes)).plan()
    assert p.status == "optimal"
    N = paper.guidance.N
    window = slice(N - trim_nodes - reserve_nodes, N - trim_nodes)
    # (|a| ≤ σ + the cone's slack, σ ≤ cap + the row's)
    held = THRUST_ON_FRACTION * A_MAX + (cone_slack(p, 4) + row_slack(p)) * A_MAX
    assert np.all(np.linalg.norm(p.a[window], axis=1) <= held)
    assert np.any(np.linalg.norm(p.a[: window.start], axis=1) > 0.5 * A_MAX)
    xf = _eci_two_body_flight(paper, p)
    assert np.all(np.abs(xf - p.desired[-1]) <= _box(paper)), (xf - p.desired[-1]) / _box(paper)


def test_first_linearization_alone_is_not_enough(paper):
    """Linearized once (about the natural motion), the plan misses its own prediction by
    millimetres — the reason for the successive linearization (Wu et al. 2010, §3.1)."""
    p = plan(paper, options=PlanOptions(max_iterations=1))
    gap = np.abs(np.array(p.summary["consistency_position_m"]))
    assert gap.max() > 1e-3
    assert not p.summary["consistent"]


def test_short_horizon_is_infeasible_api_and_cli(paper, capsys, tmp_path):
    scn = paper.with_overrides({"guidance.N": 60})
    p = plan(scn)
    assert p.status == "infeasible" and p.a is None
    assert "thrust bound" in p.message and "shortest feasible horizon" in p.message
    n_min = int(p.message.split("N = ")[-1].split()[0])
    assert 60 < n_min < 200
    assert plan(paper.with_overrides({"guidance.N": n_min})).status == "optimal"
    assert (
        plan(
            paper.with_overrides({"guidance.N": n_min - 1}),
            options=PlanOptions(suggest_horizon=False),
        ).status
        == "infeasible"
    )
    status = main(["plan", "--set", "guidance.N=60", "--out", str(tmp_path), "--json"])
    out, err = capsys.readouterr()
    assert status == 3
    assert err.count("\n") == 1 and "infeasible" in err
    assert '"status": "infeasible"' in out


def test_include_angles_on_hand_made_sequences():
    a = np.array(
        [[1.0, 0, 0], [1.0, 0.1, 0], [0, 0, 0], [0, 1.0, 0], [0, 2.0, 0], [-1e-9, 1e-9, 0]]
    )
    theta = include_angles(a, threshold=1e-6)
    assert theta[0] == pytest.approx(math.atan(0.1))
    assert np.isnan(theta[1]) and np.isnan(theta[2])  # a zero node breaks the pair
    assert theta[3] == pytest.approx(0.0, abs=1e-15)  # (parallel: their cross product is 0)
    assert np.isnan(theta[4])  # below threshold
    tiny = include_angles(np.array([[1.0, 0, 0], [1.0, 1e-9, 0]]), 0.0)
    assert tiny[0] == pytest.approx(1e-9, rel=1e-6)  # the atan2 form resolves tiny angles
    assert include_angles(np.array([[1.0, 0, 0], [-1.0, 0, 0]]), 0.0)[0] == pytest.approx(math.pi)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_include_angles_are_the_angles_between_successive_thrusts(seed):
    """Against arccos of the normalized dot products (well conditioned away from 0 and π:
    angles there are drawn from 0.05–3.09 rad), random magnitudes across the threshold;
    angle_between of each pair is the same angle."""
    from formfly.core.thrust import angle_between

    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    a = rng.normal(size=(n, 3)) * rng.choice([1e-4, 1.0], size=(n, 1))
    theta = include_angles(a, threshold=1e-2)
    u = a / np.linalg.norm(a, axis=1, keepdims=True)
    cos = np.sum(u[1:] * u[:-1], axis=1)
    on = np.linalg.norm(a, axis=1) > 1e-2
    both = on[1:] & on[:-1]
    assert np.array_equal(np.isnan(theta), ~both)
    ok = both & (np.abs(cos) < math.cos(0.05))
    # (arccos's relative condition 1/(θ sin θ) ≤ 400 on 0.05-3.09 rad times a few eps in cos:
    # 1e-13; 1e-9 is no machine's rounding, a wrong angle is off by O(1))
    np.testing.assert_allclose(theta[ok], np.arccos(cos[ok]), rtol=1e-9)
    for k in np.flatnonzero(np.abs(cos) < math.cos(0.05)):
        assert angle_between(a[k + 1], a[k]) == pytest.approx(np.arccos(cos[k]), rel=1e-9)


def test_exact_meets_the_limit_where_wu2010_does_not(paper):
    scn = paper.with_overrides({"guidance.omega_max_deg_s": 0.1, "guidance.N": 150})
    wu = plan(scn)
    exact = plan(scn, formulation="exact")
    assert wu.status == "optimal" and wu.summary["include_angle_violations"] > 0
    assert exact.status == "optimal" and exact.summary["include_angle_violations"] == 0
    theta = include_angles(exact.a, exact.summary["include_angle_threshold_mps2"])
    assert np.nanmax(theta) <= scn.guidance.omega_max_rad_s * scn.guidance.Ts_s
    assert all(exact.summary["in_box"]) and exact.summary["consistent"]
    # it pays for the limit: no cheaper than the unlimited lower bound (up to both solves'
    # relative gap; it pays 5.9e-4 m/s more here)
    unlimited = plan(scn, formulation="none").summary["delta_v_mps"]
    assert exact.summary["delta_v_mps"] >= unlimited * (1 - 2 * TOL_GAP_REL)


@pytest.mark.parametrize("seed", range(3))
def test_every_pass_of_the_exact_descent_meets_the_limit(paper, monkeypatch, seed):
    """The exact cones are an inner approximation: once the restoration has an iterate inside
    them, every pass without buffers answers thrusts whose burning pairs are within the
    limit, however far from a fixed point. Slow bodies (0.2-1 deg/s) of random thrust, horizon
    and initial attitude, every answer of every pass checked. Slack: the descent aims
    EXACT_MARGIN / 2 inside the limit, and an answer meets a cone's rows to Clarabel's
    tol_feas (1e-7) times (1 + sqrt 2) for its 3 rows, times 3 for the program's size
    (tolerances.row_slack): an angle error of that over the smaller node's |a~|."""
    from formfly.guidance.planner import EXACT_MARGIN
    from formfly.guidance.program import SOLVER_OPTIONS
    from formfly.studies import random_attitude

    rng = np.random.default_rng(seed)
    scn = paper.with_overrides({
        "guidance.omega_max_deg_s": float(rng.uniform(0.4, 1.0)),
        "guidance.N": int(rng.integers(200, 320)),
        "guidance.a_max_mps2": float(rng.uniform(0.002, 0.004)),
        "guidance.relaxation": "exact", "guidance.respect_initial_attitude": True,
        "deputy.q0": list(random_attitude(int(rng.integers(0, 1000)))),
    })  # fmt: skip
    answers = []
    solve = Planner._solve

    def recorded(self, data, form):
        solution = solve(self, data, form)
        if form == "exact" and solution.status == "optimal":
            answers.append((data.buffered, self.to_turn_frame(solution.a)))
        return solution

    monkeypatch.setattr(Planner, "_solve", recorded)
    result = Planner(scn).plan()
    g = scn.guidance
    theta = g.omega_max_rad_s * g.Ts_s
    descent = [a for buffered, a in answers if not buffered]
    assert descent, [r["include_angle_violations"] for r in result.summary["history"]]
    tol = 3 * (1 + math.sqrt(2)) * SOLVER_OPTIONS["CLARABEL"]["tol_feas"]
    for a in descent:
        size = np.linalg.norm(a, axis=1) / g.a_max_mps2
        on = size > 1e-3  # (THRUST_ON_FRACTION: the pairs the summary counts)
        pair = on[1:] & on[:-1]
        angles = include_angles(a, 1e-3 * g.a_max_mps2)[pair]
        slack = tol / np.minimum(size[1:], size[:-1])[pair]
        assert np.all(angles <= theta * (1 - 0.5 * EXACT_MARGIN) + slack)


def test_exact_fuel_within_one_percent_of_wu2010_without_violations(paper_plan, paper):
    assert paper_plan.summary["include_angle_violations"] == 0
    exact = plan(paper, formulation="exact")
    assert exact.summary["include_angle_violations"] == 0
    assert exact.summary["delta_v_mps"] <= 1.01 * paper_plan.summary["delta_v_mps"]
    assert exact.summary["delta_v_mps"] >= 0.99 * paper_plan.summary["delta_v_mps"]


@pytest.mark.parametrize("formulation", ["wu2010", "exact"])
def test_respect_initial_attitude(paper, paper_plan, formulation):
    from formfly.core.attitude import body_minus_x_axis

    # the paper's first burn is ~32° off the initial axis
    assert paper_plan.summary["first_burn_angle_from_initial_axis_deg"] > 20.0
    p = plan(paper, formulation=formulation, respect_initial_attitude=True)
    assert p.status == "optimal" and p.summary["consistent"]
    d0 = body_minus_x_axis(paper.deputy.q0)
    theta = paper.guidance.omega_max_rad_s * paper.guidance.Ts_s
    norms = np.linalg.norm(p.a, axis=1)

    def beyond(k):
        """How far past its cone node k may point: the cone row's slack over |ã_k| sin r,
        r ≥ MIN_CONE the cone's radius (4.7e-4 rad at full thrust), at most the planner's
        REACH_TOLERANCE_RAD (1 mrad, which "consistent" certifies); a cone one node too wide
        lets a burn θ = 0.07 rad further."""
        angle = cone_slack(p, 4) / (norms[k] / A_MAX * math.sin(MIN_CONE))
        return min(angle, REACH_TOLERANCE_RAD)

    # node k's direction is reached by the middle of its interval, where the pointing centres
    # it: within (k + 1/2) omega_max Ts of the initial axis — and the first burns chase that
    # bound (the paper's first burn wants to be 32 degrees away). The angles the body turns:
    # in the frame the plan measures turns in (inertial, the initial axis held there)
    a_turn = into_turn_frame(p.turn_frames, p.a)
    used = []
    for k in range(20):
        if norms[k] > 1e-3 * A_MAX:
            angle = math.acos(np.clip(a_turn[k] @ d0 / norms[k], -1, 1))
            assert angle <= (k + 0.5) * theta + beyond(k)
            used.append(angle / ((k + 0.5) * theta))
    assert max(used) > 0.99
    first = p.summary["first_burn_node"]
    assert p.summary["first_burn_angle_from_initial_axis_deg"] <= math.degrees(
        (first + 0.5) * theta + beyond(first)
    )
    # (the cones cost fuel: 7.2e-3 m/s here; up to both solves' relative gap when they don't)
    assert (
        p.summary["delta_v_mps"] >= paper_plan.summary["delta_v_mps"] * (1 - 2 * TOL_GAP_REL)
        or formulation == "exact"
    )


@pytest.mark.parametrize(("formulation", "k"), [("none", 40), ("none", 170), ("wu2010", 20)])
def test_replan_from_a_flown_node_reproduces_the_tail(paper, formulation, k):
    """Bellman: re-planning from the flown state at node k gives the rest of the same plan.

    Exact for ``none``; for ``wu2010`` only where the dropped pair cone between the last flown
    node and node k was not active (inside a full-thrust arc, node 20): the paper's cone couples
    magnitudes of neighbours, so on a ramp the tail may legitimately change.
    """
    planner = Planner(paper, formulation=formulation)
    first = planner.plan()
    tail = planner.replan(first.x_flown[k], k_start=k)
    assert tail.status == "optimal"
    assert np.max(np.abs(tail.a[k:] - first.a[k:])) < 1e-3 * A_MAX  # solver tolerance 1e-7
    assert np.all(tail.a[:k] == 0.0)  # (flown nodes are no variables of the re-plan: held at 0)
    assert tail.summary["delta_v_mps"] == pytest.approx(
        first.summary["delta_v_mps"] - 5.0 * np.linalg.norm(first.a[:k], axis=1).sum(), rel=1e-6
    )


def test_replan_from_a_perturbed_start_is_consistent(paper):
    planner = Planner(paper)
    planner.plan()
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps] + np.r_[2.0, -1.0, 0.5, 0.01, 0.0, -0.005]
    again = planner.replan(x0)
    fresh = Planner(paper).plan(x0)
    assert again.status == fresh.status == "optimal"
    assert again.summary["consistent"] and all(again.summary["in_box"])
    assert again.summary["objective_mps"] == pytest.approx(fresh.summary["objective_mps"], rel=1e-6)


def test_push_agrees_with_reference_integrator(paper):
    """The planner's fixed-step RK4 flight against DOP853 at tight tolerance (zoh thrust)."""
    from formfly import propagate_relative

    f = Formation.from_scenario(paper)
    grid = Grid.build(f, 5.0, 40)
    rng = np.random.default_rng(3)
    a = rng.uniform(-A_MAX, A_MAX, (40, 3))
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    ours = push(grid, x0, a, "zoh")
    ref = [x0]
    for k in range(40):
        ref.append(
            propagate_relative(
                f, ref[-1], [grid.t[k], grid.t[k + 1]], acceleration=lambda t, x, k=k: a[k]
            )[-1]
        )
    # (RK4 at h = 2.5 s: local error (n h)⁵ ≈ 2e-13 of ~1 km, 1.3e-8 m over 80 steps at most;
    # DOP853 at rtol 1e-12 adds 1e-9 m; a wrong term of the dynamics is metres off)
    assert np.max(np.abs(ours - np.array(ref))[:, :3]) < 1e-7
    lin = discretize(grid, ours, a, "zoh")
    assert lin.Phi.shape == (40, 6, 6)


@pytest.mark.parametrize("backend", ["direct", "cvxpy"])
def test_numerical_failure_falls_back_to_second_solver(paper, monkeypatch, backend):
    """A solver error on the first solvers is retried with ECOS on the same scaled problem,
    whether the program reaches the solvers directly (formfly's banded solver, then Clarabel,
    then ECOS) or through CVXPY (Clarabel, then ECOS: CVXPY does not call formfly's)."""
    import cvxpy

    from formfly.guidance.program import ConicProgram

    if backend == "cvxpy":
        real_solve = cvxpy.Problem.solve

        def flaky(self, *args, solver=None, **kwargs):
            if solver == "CLARABEL":
                raise cvxpy.error.SolverError("simulated numerical failure")
            return real_solve(self, *args, solver=solver, **kwargs)

        monkeypatch.setattr(cvxpy.Problem, "solve", flaky)
    else:
        real_run = ConicProgram.run
        monkeypatch.setattr(
            ConicProgram,
            "run",
            lambda self, solver, gap=None, warm=None: (
                ("solver_error", None)
                if solver in ("BANDED", "CLARABEL")
                else real_run(self, solver, gap, warm)
            ),
        )
    p = plan(paper, options=PlanOptions(backend=backend))
    assert p.status == "optimal" and p.summary["solver"] == "ECOS"
    failed = [["BANDED", "solver_error"]] if backend == "direct" else []
    assert p.summary["solver_attempts"] == [
        *failed, ["CLARABEL", "solver_error"], ["ECOS", "optimal"]
    ]  # fmt: skip
    assert all(p.summary["in_box"])


def _program_residuals(scn, p):
    """In SI, from the plan itself: σ_k − |a_k| (≥ 0), |a_k| − a_max (≤ 0), and the linear
    model's terminal error against the box (≤ 1)."""
    norms = np.linalg.norm(p.a, axis=1)
    box = np.r_[[scn.guidance.box_position_m] * 3, [scn.guidance.box_velocity_mps] * 3]
    return p.sigma - norms, norms - scn.guidance.a_max_mps2, np.abs(p.x[-1] - p.desired[-1]) / box


def _check_optimal_plan(scn, p):
    sigma_gap, over, terminal = _program_residuals(scn, p)
    a_max = scn.guidance.a_max_mps2
    assert np.all(sigma_gap >= -1e-4 * a_max)
    assert np.all(over <= 1e-4 * a_max)
    assert np.all(terminal <= 1.0 + 1e-3)
    assert p.summary["objective_mps"] >= p.summary["delta_v_mps"] - 1e-6


@pytest.mark.parametrize(
    "overrides",
    [
        {"guidance.a_max_mps2": 1e-4, "guidance.Ts_s": 50.0},  # a long, saturated burn
        {"guidance.a_max_mps2": 0.1},  # the first release: "optimal_inaccurate", exit 3
        {"guidance.a_max_mps2": 1.0},
        {"guidance.a_max_mps2": 10.0},
        {"guidance.a_max_mps2": 1e6},  # the first release: "optimal", objective < Δv
        {"guidance.Ts_s": 1000.0, "guidance.N": 10, "attitude.T_s": 0.5},
    ],
    ids=["amax1e-4-Ts50", "amax0.1", "amax1", "amax10", "amax1e6", "Ts1000"],
)
def test_plans_are_optimal_and_meet_their_constraints_whatever_the_thrust_level(paper, overrides):
    """The program is scaled to the maneuver (thrust unit min(a_max, need)), so an a_max far
    above what the maneuver needs plans as cleanly as the paper's, meeting its own constraints."""
    scn = paper.with_overrides(overrides)
    p = plan(scn, options=PlanOptions(suggest_horizon=False))
    assert p.status == "optimal", p.summary["solver_attempts"]
    _check_optimal_plan(scn, p)


@settings(max_examples=12, deadline=None)
@given(
    st.floats(-4.0, 1.0),  # log10 a_max, m/s²
    st.floats(math.log10(0.5), 3.0),  # log10 Ts, s
    st.integers(10, 100),
)
def test_any_thrust_level_and_node_spacing_plans_or_is_infeasible(paper, log_a, log_ts, N):
    """Over a_max 1e-4 to 10 m/s² and Ts 0.5 to 1000 s the answer is a plan that meets its
    constraints, or infeasible: never a solver's numerical failure."""
    Ts = 10.0**log_ts
    scn = paper.with_overrides({
        "guidance.a_max_mps2": 10.0**log_a, "guidance.Ts_s": Ts, "guidance.N": N,
        "attitude.T_s": Ts / max(1, math.ceil(Ts / 0.5)),
    })  # fmt: skip
    p = plan(scn, options=PlanOptions(suggest_horizon=False, diagnose=False))
    assert p.status in ("optimal", "infeasible"), p.summary["solver_attempts"]
    if p.status == "optimal":
        _check_optimal_plan(scn, p)


def test_a_horizon_longer_than_a_feasible_one_is_feasible_however_far_the_drift(paper):
    """The target is a natural orbit, so a plan that reaches it at N nodes coasts on it to any
    later t_f: every longer horizon at the same Ts has a plan. On run 296 the program
    linearized about the natural motion alone, 188 km from the target at N = 1100, asked 3.7 %
    more than a_max (its second-order error) and was called infeasible up to N = 4000, though
    N = 732 plans. Linearized about a flight that reaches the target, it plans, and the plan
    flown through the nonlinear dynamics ends in the box."""
    from formfly.random_study import feasible

    quiet = PlanOptions(diagnose=False, suggest_horizon=False)
    scn = paper.with_overrides(RUN_296)
    assert plan(scn.with_overrides({"guidance.N": 732}), options=quiet).status == "optimal"
    longer = scn.with_overrides({"guidance.N": 1100})
    p = plan(longer, options=quiet)
    assert p.status == "optimal", p.summary["solver_attempts"]
    assert p.summary["first_reference"] == "reaching"
    _check_optimal_plan(longer, p)
    assert np.all(np.abs(p.x_flown[-1] - p.desired[-1]) <= _box(longer))
    # the random study's horizon probe (first thrust in reach of q̄₀) agrees: run 296 was drawn
    # at N = 1208 and refused
    assert feasible(scn, 1208)


@settings(max_examples=15, deadline=None)
@given(
    st.floats(6778.0, 42164.0),  # chief a, km: LEO to GEO
    st.floats(0.0, 0.3),  # chief e
    st.floats(0.0, 360.0),  # mean anomaly at t = 0, deg
    st.floats(100.0, 3000.0),  # initial range, m
    st.floats(0.0, 0.3),  # initial relative speed, m/s
    st.integers(0, 2**32 - 1),  # directions
    st.sampled_from([1.0, 5.0, 20.0]),  # Ts, s
    st.floats(0.05, 3.0),  # horizon, orbits
)
def test_the_reaching_reference_flies_into_the_box(paper, a_km, e, m_deg, r, v, seed, Ts, orbits):
    """Gauss–Newton shooting through the nonlinear dynamics (Planner.reaching_reference) ends
    inside the terminal box within its REACH_STEPS, over orbits from LEO to GEO, e to 0.3,
    ranges to 3 km, speeds to 0.3 m/s and horizons of 0.05–3 orbits; an unbounded thrust,
    so nothing but the shooting itself can fail."""
    e = min(e, 1.0 - 6578.0 / a_km)  # (perigee above 200 km)
    rng = np.random.default_rng(seed)
    u, w = rng.normal(size=(2, 3))
    period = 2.0 * math.pi * math.sqrt((a_km * 1e3) ** 3 / MU_EARTH)
    N = int(np.clip(orbits * period / Ts, 10, 1500))
    orbit = {"a_km": a_km, "e": e, "mean_anomaly_deg": m_deg}
    scn = paper.with_overrides(
        {f"{body}.{k}": x for body in ("chief", "target") for k, x in orbit.items()}
        | {"deputy.r0_m": list(r * u / np.linalg.norm(u)),
           "deputy.v0_mps": list(v * w / np.linalg.norm(w)),
           "guidance.Ts_s": Ts, "guidance.N": N}
    )  # fmt: skip
    planner = Planner(scn, options=PlanOptions(diagnose=False, suggest_horizon=False))
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    a = planner.reaching_reference(x0)
    x_N = push(planner.grid, x0, np.zeros((planner.n, 3)) if a is None else a, planner.hold)[-1]
    assert np.all(np.abs(x_N - planner.desired[-1]) <= _box(scn))


def test_a_solver_answer_that_breaks_its_constraints_is_a_numerical_failure(
    paper, monkeypatch, capsys, tmp_path
):
    """An answer failing the a-posteriori check is not a plan: with every solver failing it,
    `plan` says so (numerical failure, not infeasibility) and exits 5, not 3."""
    import formfly.guidance.program as program

    monkeypatch.setattr(program, "constraints_hold", lambda *_: False)
    p = plan(paper)
    assert p.status == program.CONSTRAINTS_VIOLATED and p.a is None
    assert p.summary["solver_attempts"] == [
        ["BANDED", "constraints_violated"], ["CLARABEL", "constraints_violated"],
        ["ECOS", "constraints_violated"],
    ]  # fmt: skip
    status = main(["plan", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 5
    assert err.count("\n") == 1 and "numerical failure, not a proof of infeasibility" in err


def test_an_infeasible_later_linearization_is_not_diagnosed_as_a_short_horizon(paper, monkeypatch):
    """When the program linearized about the natural motion is feasible and only a later
    linearization (about the plan's own trajectory) is not, the diagnosis says so, instead of
    suggesting the same N as the shortest feasible horizon (seen at N = 100 000)."""
    from formfly.guidance.planner import Planner
    from formfly.guidance.program import ProgramSolution

    real = Planner._solve
    calls = []

    def second_fails(self, data, form):
        calls.append(form)
        if len(calls) == 2:  # the second linearization
            return ProgramSolution("infeasible", None, None, math.nan, "CLARABEL", 0.0, [])
        return real(self, data, form)

    monkeypatch.setattr(Planner, "_solve", second_fails)
    p = plan(paper)
    assert p.status == "infeasible" and len(calls) == 2
    assert "feasible linearized once" in p.message
    assert "shortest feasible horizon" not in p.message


@pytest.mark.parametrize("cones_to_blame", [True, False])
def test_an_infeasible_pass_is_blamed_on_its_moved_cones_only_when_freeing_them_plans(
    paper, monkeypatch, cones_to_blame
):
    """A pass after the first draws its reachable cones from the previous pass's thrust
    directions (moved past the 89° cap towards them, reached from its burns after a coast).
    When such a pass is infeasible, the diagnosis blames those cones only if the same pass
    with cones drawn from the axis alone is feasible; otherwise the linearization, as before.
    (The solver is replaced by one that refuses the passes the test names, so the attribution
    is checked whatever answer a machine's floating point gives.)"""
    from formfly.guidance.program import ProgramSolution

    real = Planner._solve
    calls = []

    def refuse(self, data, form):
        # (zero rows: no direction to draw from, as in a pass from no previous plan)
        calls.append(bool(np.any(data.d_goal) or np.any(data.burns)))
        drawn_from_plan = calls[-1]
        if drawn_from_plan or (not cones_to_blame and len(calls) > 1):
            return ProgramSolution("infeasible", None, None, math.nan, "CLARABEL", 0.0, [])
        return real(self, data, form)

    monkeypatch.setattr(Planner, "_solve", refuse)
    scn = paper.with_overrides({"guidance.relaxation": "exact",
                                "guidance.respect_initial_attitude": True})  # fmt: skip
    p = plan(scn, options=PlanOptions(suggest_horizon=False))
    assert p.status == "infeasible"
    # pass 1 from the axis (no previous directions), pass 2 from pass 1's, then the check
    assert calls[:2] == [False, True] and len(calls) >= 3
    blamed = "reachable cones drawn from the first pass's thrust directions" in p.message
    assert blamed == cones_to_blame, p.message
    assert ("linearized once" in p.message) != cones_to_blame

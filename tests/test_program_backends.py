"""The program assembled directly in conic form against the CVXPY reference formulation.

Both receive the same numbers (the ProgramData of real plans and re-plans, captured over a
family of scenarios) and must agree: the same status, the same optimum, and each answer
feasible in the *other* formulation's constraints — which checks the direct assembly row by
row against CVXPY's canonicalization of the readable model.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import EPS, buffer_slack, clarabel_feasibility

import formfly.guidance.planner as planner_module
from formfly.guidance import PlanOptions, plan
from formfly.guidance.planner import Planner
from formfly.guidance.program import (
    SOLVER_OPTIONS,
    VIOLATION_TOL,
    ConicProgram,
    ProgramData,
    Scaling,
    SocpProgram,
    get_program,
    program_memory_bytes,
    solve,
)


def _captured(monkeypatch, make_plans):
    """Every (shape, data) the planner solves while ``make_plans()`` runs."""
    seen = []
    real = planner_module.solve

    def recording(shape, data, *args, **kwargs):
        seen.append((shape, data))
        return real(shape, data, *args, **kwargs)

    monkeypatch.setattr(planner_module, "solve", recording)
    make_plans()
    monkeypatch.undo()
    return seen


def _family_programs(paper, monkeypatch):
    """Programs of first plans, re-plans mid-maneuver (flown nodes held), trim phases with
    capped thrust and cones, the exact relaxation and the closest-approach objective."""
    from formfly.studies import random_attitude

    def plans():
        for over in ({}, {"guidance.N": 150}, {"guidance.a_max_mps2": 0.005},
                     {"guidance.respect_initial_attitude": True,
                      "deputy.q0": list(random_attitude(3))}):  # fmt: skip
            scn = paper.with_overrides(over)
            planner = Planner(scn)
            first = planner.plan()
            k = scn.guidance.N // 3
            planner.replan(first.x_flown[k] + np.r_[0.5, -0.2, 0.1, 1e-3, 0, -1e-3], k_start=k)
        plan(paper, formulation="exact", respect_initial_attitude=True)
        trim = PlanOptions(trim_nodes=40, trim_fraction=0.5, trim_cone_rad=math.radians(20))
        planner = Planner(paper, respect_initial_attitude=True, options=trim)
        first = planner.plan()
        planner.replan(first.x_flown[180], initial_axis=[1.0, 0.0, 0.0], k_start=180)
        short = paper.with_overrides({"guidance.N": 60})  # out of reach: the closest approach
        Planner(short, options=PlanOptions(objective="miss", diagnose=False)).plan()
        plan(short, options=PlanOptions(suggest_horizon=False, diagnose=False))  # infeasible

    return _captured(monkeypatch, plans)


def _values_into(program: SocpProgram, conic: ConicProgram) -> None:
    """The direct answer's variables, set on the CVXPY program (CVXPY refuses a nonnegative
    variable at -1e-12: those are clipped, after checking they are within tolerance)."""
    x = conic.x
    program.u.value = x[conic.i_a.ravel()]
    program.sigma.value = x[conic.i_sigma]
    for variable, index in ((program.miss, conic.i_miss), (program.nu, conic.i_nu)):
        if variable is not None:
            # x ≥ 0 rows held to Clarabel's residual (7e-7 on these programs, measured down to
            # -1.04e-7); a missing or sign-flipped row leaves a buffer of order one negative
            assert np.min(x[index]) >= -clarabel_feasibility(conic)
            variable.value = np.maximum(x[index], 0.0)


def _reference_into(conic: ConicProgram, program: SocpProgram) -> None:
    """The CVXPY answer's variables, as the direct program's x."""
    x = np.zeros(conic.nvar)
    x[conic.i_a.ravel()] = program.u.value
    x[conic.i_sigma] = program.sigma.value
    for variable, index in ((program.miss, conic.i_miss), (program.nu, conic.i_nu)):
        if variable is not None:
            x[index] = variable.value
    x[conic.i_e] = conic.G_scaled @ program.u.value + conic.h_scaled  # not a CVXPY variable
    conic.x = x


def test_direct_program_equals_the_cvxpy_formulation_over_a_family(paper, monkeypatch):
    """Same status; the same optimum and fuel (1e-6 relative; 1e-5 for the closest
    approach's miss and for the exact cones; and where those have buffers, also what the
    buffers' price makes of the solver's tolerance on their cones, :func:`buffer_slack`);
    and each answer passes the *other* program's a-posteriori check (residuals ≤
    VIOLATION_TOL), with the same objective value there."""
    cases = _family_programs(paper, monkeypatch)
    shapes = {(s[2], s[3], s[4]) for s, _ in cases}
    assert {"wu2010", "exact"} <= {f for f, _, _ in shapes} and ("wu2010", True, "fuel") in shapes
    assert any(s[4] == "miss" for s, _ in cases) and any(d.k_start > 0 for _, d in cases)
    assert any(d.sigma_cap is not None for _, d in cases)
    statuses = set()
    for shape, data in cases:
        fast = solve(shape, data, backend="direct", cached=False)
        ref = solve(shape, data, backend="cvxpy", cached=False)
        assert fast.status == ref.status, (shape, ref.attempts, fast.attempts)
        statuses.add(ref.status)
        if ref.status != "optimal":
            continue
        rel = 1e-5 if shape[2] == "exact" else 1e-6
        reference = get_program.__wrapped__(*shape, "CLARABEL", "cvxpy")
        conic = get_program.__wrapped__(*shape, "", "direct")
        for program in (reference, conic):
            program.set_data(data, Scaling())
        assert reference.run("CLARABEL")[0] == conic.run("CLARABEL")[0] == "optimal"
        optimum_direct = conic.q @ conic.x
        buffers = buffer_slack(conic, data.penalty) if shape[2] == "exact" and data.buffered else 0
        if shape[4] == "fuel":  # (with ``miss``, the fuel is a 1e-3 tie-break: not compared)
            # (program units to m/s: σ̃ is σ / unit, over Δt a node)
            per_unit = Scaling().thrust_unit(data) * data.dt
            assert fast.objective == pytest.approx(ref.objective, rel=rel, abs=buffers * per_unit)
        # (the miss, in boxes, is known to the solver's feasibility tolerance over a box
        # of 2e-4 program units: 1e-5 too)
        rel = 1e-5 if shape[4] == "miss" else rel
        # (abs: each answer is within Clarabel's absolute gap tol_gap_abs of the optimum, so
        # the two within twice that when the optimum is below 1; the values here are 10-90)
        gap_abs = 2 * SOLVER_OPTIONS["CLARABEL"]["tol_gap_abs"] + buffers
        assert optimum_direct == pytest.approx(reference.problem.value, rel=rel, abs=gap_abs)
        # the direct answer meets the CVXPY model's own constraints (program units) ...
        clipped = conic.x.copy()
        for index in (conic.i_miss, conic.i_nu):
            if index is not None:
                clipped[index] = np.maximum(clipped[index], 0.0)
        _values_into(reference, conic)
        assert reference.max_violation() <= VIOLATION_TOL, shape
        # the clipped point's objective: the very same sum in CVXPY's order, rounding only
        # (≤ nvar eps Σ|q x|, 1e-13 relative with q, x ≥ 0); a dropped or mispriced term of
        # the objective moves it by its share of the optimum, 1e-7 at the least (a 1e4-priced
        # buffer of 1e-9)
        assert reference.problem.objective.value == pytest.approx(conic.q @ clipped, rel=1e-9)
        # ... and the CVXPY answer the direct program's rows
        reference.run("CLARABEL")
        _reference_into(conic, reference)
        assert conic.max_violation() <= VIOLATION_TOL, shape
        # (the same point's objective again, in two summation orders: rounding only, as above)
        assert conic.q @ conic.x == pytest.approx(reference.problem.value, rel=1e-9)
    assert {"optimal", "infeasible"} <= statuses  # (and both agree on the harder ones)


def _cone_residual(s, zero, nonneg, dims):
    """How far s is outside {0}^zero × R₊^nonneg × SOC(dims…), written out."""
    parts = [np.abs(s[:zero]), -s[zero : zero + nonneg], [0.0]]
    row = zero + nonneg
    for d in dims:
        parts.append([np.linalg.norm(s[row + 1 : row + d]) - s[row]])
        row += d
    return float(np.max(np.concatenate(parts)))


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(0, 6),
    st.integers(0, 8),
    st.lists(st.integers(1, 7), max_size=6),
)
def test_the_compiled_residual_is_the_cone_residual(seed, zero, nonneg, dims):
    """The a-posteriori check's compiled residual against the same written out in numpy
    (s = b − A x by a dense product), on random sparse A and every mix of equations, linear
    rows and cones; a NaN anywhere is a violation."""
    from formfly.guidance.program import _cone_violation

    rng = np.random.default_rng(seed)
    m, n = zero + nonneg + sum(dims), int(rng.integers(1, 9))
    if m == 0:
        return
    A = sp.random_array((m, n), density=0.5, format="csc", rng=rng)
    b, x = rng.normal(size=m), rng.normal(size=n)
    dims = np.asarray(dims, dtype=np.int64)
    got = _cone_violation(A.indptr, A.indices, A.data, x, b, zero, nonneg, dims)
    # each side's rounding ≤ (n + d) u (|b| + |A| |x|) (Higham's bound on a sum of n ≤ 8
    # products, then a norm of d ≤ 7 entries): 32 eps of that covers both with a factor 2;
    # a wrong row, sign or cone boundary is off by O(1)
    size = max(1.0, np.max(np.abs(b) + abs(A).toarray() @ np.abs(x)))
    expected = _cone_residual(b - A.toarray() @ x, zero, nonneg, dims)
    assert got == pytest.approx(expected, abs=32 * EPS * size)
    x[rng.integers(n)] = np.nan
    # (NaN where it reaches s through A's stored entries: a dense product would also spread
    # it through a column with none, 0 × NaN, a variable the residual rightly never reads)
    if A.nnz and np.isnan(b - A @ x).any():
        assert _cone_violation(A.indptr, A.indices, A.data, x, b, zero, nonneg, dims) == math.inf


def test_max_violation_is_the_programs_cone_residual(paper):
    """The program's a-posteriori check is that residual of its own rows (random points)."""
    g = paper.guidance
    rng = np.random.default_rng(3)
    for formulation, respect in (("wu2010", True), ("exact", False)):
        n = 12
        program = ConicProgram(n, "zoh", formulation, respect, "fuel")
        directions = rng.normal(size=(n, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        data = ProgramData(
            G=rng.normal(0.0, 1e3, (6, 3 * n)), offset=rng.normal(0.0, [50.0] * 3 + [0.05] * 3),
            box=g.box, a_max=g.a_max_mps2, theta_max=g.omega_max_rad_s * g.Ts_s, dt=g.Ts_s,
            directions=directions, d0=directions[0], d_goal=directions, burns=directions,
        )  # fmt: skip
        program.set_data(data, Scaling())
        for scale in (1e-3, 1.0):
            program.x = rng.normal(0.0, scale, program.nvar)
            A = program.matrix()
            s = program.b - A.toarray() @ program.x
            expected = _cone_residual(s, program.zero, program.nonneg, program.soc_dims)
            # the same residual summed in two orders (a compiled loop, a BLAS product): each
            # ≤ nvar u (|b| + |A| |x|) off, twice that for both, again for a cone's norm; a
            # wrong row is off by a relative O(1)
            size = np.max(np.abs(program.b) + abs(A) @ np.abs(program.x))
            rounding = 4 * program.nvar * EPS * size
            assert program.max_violation() == pytest.approx(expected, rel=0, abs=rounding)


def test_direct_program_memory_grows_as_n():
    """The coefficient pattern has O(n) entries (6 dense terminal rows, fixed-size cones per
    node), so the memory estimate is linear; the CVXPY reference's is quadratic."""
    sizes = [ConicProgram(n, "zoh", "wu2010", True).rows.size for n in (100, 200, 400)]
    per_node = np.diff(sizes) / np.diff([100, 200, 400])
    assert per_node[0] == per_node[1]  # exactly linear
    assert program_memory_bytes(2e5) < 0.1 * program_memory_bytes(2e5, backend="cvxpy")


def test_a_long_horizon_with_initial_attitude_cones_plans(paper):
    """N = 6400 (t_f = 32 000 s) with the initial-attitude cones plans cleanly: past their cap
    the cones are σ̃ ≥ 0, not a twin of the thrust cone (6000 twins stalled Clarabel "almost
    solved", and ECOS too)."""
    scn = paper.with_overrides({"guidance.N": 6400, "guidance.respect_initial_attitude": True})
    p = plan(scn, options=PlanOptions(suggest_horizon=False, diagnose=False))
    assert p.status == "optimal", p.summary["solver_attempts"]
    # (the first solver of the list answers: no fallback)
    assert p.summary["solver_attempts"] == [[PlanOptions().solvers[0], "optimal"]]
    assert all(p.summary["in_box"]) and p.summary["consistent"]


def test_a_solver_plugs_in_at_one_seam(paper, monkeypatch):
    """Solvers are called through one registry (``CONIC_SOLVERS``). QOCO, called there on the
    family's programs, reaches Clarabel's optimum (1e-6 relative) with an answer that passes
    the a-posteriori check on at least 80 % of the feasible ones (on the others it answers
    "inaccurate" and the next solver of the list answers); on an infeasible program it
    certifies nothing (QOCO has no infeasibility detection), and the next solver says
    "infeasible". A solver
    registered by the user is the one a plan calls."""
    from formfly.guidance import program as program_module

    cases = _family_programs(paper, monkeypatch)
    compared = infeasible = solved = 0
    for shape, data in cases:
        if shape[2] == "exact" or shape[4] == "miss":
            continue  # (their 1e4-priced buffers need tighter tolerances than QOCO's 1e-7)
        ref = solve(shape, data, solvers=("CLARABEL",), cached=False)
        qoco = solve(shape, data, solvers=("QOCO",), cached=False)
        if ref.status == "optimal":
            compared += 1
            if qoco.status == "optimal":
                assert qoco.objective == pytest.approx(ref.objective, rel=1e-6)
                solved += 1
            else:  # (QOCO "inaccurate" on a few: the next solver answers for it)
                both = solve(shape, data, solvers=("QOCO", "CLARABEL"), cached=False)
                assert both.status == "optimal" and both.solver == "CLARABEL"
        elif ref.status == "infeasible":
            assert qoco.status != "optimal"
            both = solve(shape, data, solvers=("QOCO", "CLARABEL"), cached=False)
            assert both.status == "infeasible" and both.solver == "CLARABEL"
            infeasible += 1
    assert compared >= 8 and infeasible >= 1 and solved >= 0.8 * compared

    calls = []

    def counting(*args):
        calls.append(args[3:5])
        return program_module.CONIC_SOLVERS["CLARABEL"](*args)

    monkeypatch.setattr(program_module, "CONIC_SOLVERS", dict(program_module.CONIC_SOLVERS))
    program_module.register_solver("counting", counting)
    mine = plan(paper, options=PlanOptions(solvers=("COUNTING",)))
    assert mine.status == "optimal" and calls and all(z == 6 for z, _ in calls)
    assert mine.summary["delta_v_mps"] == pytest.approx(plan(paper).summary["delta_v_mps"])


def test_a_looser_duality_gap_keeps_the_constraints_and_bounds_the_fuel(paper, monkeypatch):
    """``gap_tolerance`` (the closed loop's 1e-4) on the family's programs, for each solver
    that takes it, directly and through CVXPY: the answer passes the a-posteriori check (the
    feasibility tolerance, and the terminal box, are not loosened), and its fuel lies between
    the optimum (Clarabel at 1e-7; 1e-6 below it allowed) and the optimum plus the gap. The
    banded solver stops in fewer iterations. A registered solver without the keyword is
    still called, at its own tolerance."""
    from formfly.guidance import banded
    from formfly.guidance import program as program_module

    gap = 1e-4
    iterations = {}
    real_ipm = banded._ipm

    def counting_ipm(*args):
        code, it = real_ipm(*args)
        iterations.setdefault(args[12], []).append(it)  # (its tol_rel argument)
        return code, it

    checked = through_cvxpy = 0
    for shape, data in _family_programs(paper, monkeypatch):
        if shape[2] == "exact" or shape[4] == "miss":
            continue  # (QOCO and ECOS at 1e-7 on their priced buffers: test_banded's family)
        ref = solve(shape, data, solvers=("CLARABEL",), cached=False)
        if ref.status != "optimal":
            continue
        monkeypatch.setattr(banded, "_ipm", counting_ipm)
        tight = solve(shape, data, solvers=("BANDED",), cached=False)
        for solver in ("BANDED", "CLARABEL", "QOCO", "ECOS"):
            loose = solve(shape, data, solvers=(solver,), cached=False, gap_tolerance=gap)
            if solver == "BANDED":
                assert tight.status == loose.status == "optimal"
            if loose.status != "optimal":  # (QOCO, ECOS "inaccurate": the next solver answers)
                continue
            assert (
                ref.objective * (1 - 1e-6) <= loose.objective <= ref.objective * (1 + gap + 1e-6)
            ), solver
            checked += 1
        monkeypatch.undo()
        if through_cvxpy < 2:  # (CVXPY's canonicalization is slow: two shapes)
            via = solve(shape, data, solvers=("CLARABEL",), backend="cvxpy", gap_tolerance=gap)
            assert via.status == "optimal"
            assert via.objective <= ref.objective * (1 + gap + 1e-6)
            through_cvxpy += 1
    assert checked >= 24
    assert np.mean(iterations[gap]) < np.mean(iterations[banded.TOL_GAP_REL]) - 3

    handed = []

    def without_keyword(A, b, q, zero, nonneg, soc_dims):
        handed.append(zero)
        return program_module.CONIC_SOLVERS["CLARABEL"](A, b, q, zero, nonneg, soc_dims)

    monkeypatch.setattr(program_module, "CONIC_SOLVERS", dict(program_module.CONIC_SOLVERS))
    program_module.register_solver("plain", without_keyword)
    assert not program_module.takes_keyword(without_keyword, "tol_gap_rel")
    mine = plan(paper, options=PlanOptions(solvers=("PLAIN",), gap_tolerance=gap))
    assert mine.status == "optimal" and mine.summary["solver"] == "PLAIN" and handed


def test_a_formulation_is_one_object(paper, monkeypatch):
    """A formulation builds its own constraints in both forms of the program: one registered
    under a new name (here the paper's pairs again) plans the paper scenario exactly as
    ``wu2010`` does, through the direct program and through CVXPY; every shipped formulation
    is such an object."""
    from formfly.guidance import program as program_module

    assert set(program_module.TURN_LIMITS) == set(program_module.FORMULATIONS)

    class Pairs(program_module.Wu2010Pairs):
        name = "pairs"

    monkeypatch.setitem(program_module.TURN_LIMITS, "pairs", Pairs())
    ours = plan(paper, formulation="pairs")
    again = plan(paper, formulation="pairs", options=PlanOptions(backend="cvxpy"))
    reference = plan(paper)
    assert ours.status == again.status == "optimal"
    # (the same numbers through the same solver, only the name differs: the same arithmetic,
    # bit for bit up to summation; a formulation that built other rows is off by ≥ 1e-6)
    assert ours.summary["delta_v_mps"] == pytest.approx(reference.summary["delta_v_mps"], 1e-9)
    assert again.summary["delta_v_mps"] == pytest.approx(reference.summary["delta_v_mps"], 1e-6)
    with pytest.raises(ValueError, match="formulation must be one of"):
        plan(paper, formulation="nonsense")


def test_a_replan_without_its_flown_nodes_is_the_same_program(paper):
    """Shrinking horizon: a re-plan from node k solves the program of its live nodes alone
    (the flown ones were held at zero thrust). Over re-plans from early, middle and late
    nodes of four scenarios, the full program and the live one reach the same optimum
    (1e-6 relative) and the same thrust (5e-5 a_max: within the solver's 1e-7 tolerance on
    a fuel-optimal thrust that is nearly flat across near-equal solutions)."""
    from formfly.guidance.planner import _padded, live_data
    from formfly.studies import random_attitude

    seen = []
    compared = 0
    for over in ({}, {"guidance.N": 150}, {"guidance.a_max_mps2": 0.005},
                 {"deputy.q0": list(random_attitude(3))}):  # fmt: skip
        scn = paper.with_overrides(over)
        planner = Planner(scn, respect_initial_attitude=True)
        first = planner.plan()
        real = planner._solve

        def recording(data, form, real=real, n=planner.n):
            seen.append((n, form, data))
            return real(data, form)

        planner._solve = recording
        for k in (1, 40, 120, scn.guidance.N - 2):
            planner.replan(first.x_flown[k] + np.r_[0.3, -0.1, 0.1, 1e-3, 0, -1e-3], k_start=k)
    for n, form, data in seen:
        k = data.k_start
        full = solve((n, "zoh", form, True, "fuel"), data, solvers=("CLARABEL",), cached=False)
        live = solve((n - k, "zoh", form, True, "fuel"), live_data(data), solvers=("CLARABEL",))
        live = _padded(live, k)
        assert live.status == full.status
        if full.status != "optimal":
            continue
        compared += 1
        assert live.objective == pytest.approx(full.objective, rel=1e-6)
        assert np.max(np.abs(live.a - full.a)) <= 5e-5 * data.a_max
        assert np.all(live.a[:k] == 0.0)
    assert compared >= 10


def test_an_iterate_carries_over_to_the_live_program(paper):
    """A re-plan's warm start maps the last solve's iterate onto the program of fewer nodes:
    an answer of the full program (k flown nodes held at zero), carried over to the live
    program of the same data, has exactly the live program's own slacks, row by row (every
    block's rows and every variable land where the live program has them), for re-plans
    early, in the middle and at the end, with and without initial-attitude cones, in
    wu2010, exact and the closest-approach objective."""
    from formfly.guidance.banded import Iterate
    from formfly.guidance.planner import live_data

    checked = 0
    for over, form, respect, objective in (
        ({}, "wu2010", True, "fuel"),
        ({"guidance.N": 150}, "wu2010", False, "fuel"),
        ({}, "exact", True, "fuel"),
        ({"guidance.N": 80}, "wu2010", True, "miss"),
    ):
        scn = paper.with_overrides(over)
        options = PlanOptions(objective=objective, diagnose=False, suggest_horizon=False)
        planner = Planner(scn, formulation=form, respect_initial_attitude=respect,
                          options=options)  # fmt: skip
        first = planner.plan()
        n = planner.n
        for k in (1, n // 3, n - 2):
            seen = []
            real = planner._solve

            def recording(data, f, real=real, seen=seen):
                seen.append((f, data))
                return real(data, f)

            planner._solve = recording
            planner.replan(first.x_flown[k] + np.r_[0.3, -0.1, 0.1, 1e-3, 0, -1e-3], k_start=k)
            planner._solve = real
            f, data = seen[0]
            full = ConicProgram(n, "zoh", f, respect, objective)
            full.set_data(data, Scaling())
            live = ConicProgram(n - k, "zoh", f, respect, objective)
            live.set_data(live_data(data), Scaling())
            x = np.random.default_rng(k).normal(size=full.nvar)
            slack = full.b - full.matrix() @ x
            carried = live.carry_over(Iterate(x, slack, -slack, np.ones(6), 1.0), full)
            own = live.b - live.matrix() @ carried.x
            # the same slacks summed over the full and the live rows: ≤ nvar u (|b| + |A||x|)
            # each (full.nvar bounds both programs' rows); twice that, a factor 2 more; a row
            # or a variable landing in the wrong place is off by O(|own|)
            size = max(np.max(np.abs(full.b) + abs(full.matrix()) @ np.abs(x)), 1.0)
            assert np.allclose(carried.s, own, rtol=0, atol=4 * full.nvar * EPS * size)
            assert np.array_equal(carried.z, -carried.s) and np.all(carried.y == 1.0)
            checked += 1
    assert checked == 12
    with pytest.raises(ValueError):
        ConicProgram(10, "zoh", "wu2010", True).carry_over(
            Iterate(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(6), 1.0),
            ConicProgram(12, "zoh", "exact", True),
        )


def test_ctrl_c_during_an_ecos_solve_reaches_python():
    """ECOS catches SIGINT itself during its iterations and returns exit flag -4 with no
    exception, so that a Ctrl-C landing in a fallback solve was lost and the run went on to
    the end (exit 0). The solver call raises it again. The signal is sent halfway through a
    solve of a random LP of 1000 variables, timed first on this machine: ECOS spends its
    first part in setup before the iterations that check for it (on a loaded machine a
    signal sent at a fixed 0.2 s landed there, and ECOS answered a status of its own)."""
    import os
    import signal
    import threading
    import time

    from formfly.guidance.program import CONIC_SOLVERS

    rng = np.random.default_rng(0)
    n, m = 1000, 2000
    A = sp.random(m, n, density=0.01, random_state=1, format="csc")
    b, q = rng.random(m) + 1.0, rng.standard_normal(n)
    started = time.perf_counter()
    CONIC_SOLVERS["ECOS"](A, b, q, 0, m, [])
    solve_s = time.perf_counter() - started
    timer = threading.Timer(0.5 * solve_s, os.kill, (os.getpid(), signal.SIGINT))
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            for _ in range(20):  # (a solve that ends before the signal: once more)
                CONIC_SOLVERS["ECOS"](A, b, q, 0, m, [])
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)

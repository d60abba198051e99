"""formfly's banded interior point against Clarabel, and its cone algebra against its
definitions.

The algebra (Nesterov–Todd scaling, Jordan product, step to the boundary) is checked on
random cone points; the solver on the programs of real plans and re-plans (the family of
test_program_backends) and on random node-chained programs, feasible and infeasible.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from test_program_backends import _family_programs
from tolerances import EPS

from formfly.guidance import banded
from formfly.guidance.program import (
    CONIC_SOLVERS,
    Scaling,
    constraints_hold,
    get_program,
    solve,
)


def _cone_point(rng, nlin, dims):
    """A random point strictly inside R₊^nlin × SOC(dims)."""
    x = [rng.uniform(0.1, 3.0, nlin)]
    for d in dims:
        tail = rng.normal(size=d - 1)
        x.append(np.r_[np.linalg.norm(tail) + rng.uniform(0.05, 2.0), tail])
    return np.concatenate(x)


def _offsets(nlin, dims):
    return (nlin + np.r_[0, np.cumsum(dims)]).astype(np.int64)


def _W(nlin, off, w, wbar, eta, inverse=False):
    """The scaling as a dense matrix, column by column through _scale."""
    m = off[-1]
    out = np.empty((m, m))
    for j in range(m):
        e = np.zeros(m)
        e[j] = 1.0
        col = np.empty(m)
        banded._scale(e, col, nlin, off, w, wbar, eta, inverse)
        out[:, j] = col
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6), st.integers(0, 3), st.lists(st.integers(1, 7), max_size=4))
def test_nt_scaling_maps_z_and_s_to_one_point(seed, nlin, dims):
    """W z = W⁻¹ s = λ (the defining property of the NT scaling), W is symmetric, W W⁻¹ = I,
    and the one-pass W² and W⁻² equal W applied twice."""
    rng = np.random.default_rng(seed)
    dims = np.asarray(dims, dtype=np.int64)
    off = _offsets(nlin, dims)
    s, z = _cone_point(rng, nlin, dims), _cone_point(rng, nlin, dims)
    m = len(s)
    w, wbar, eta = np.empty(nlin), np.empty(m), np.empty(len(dims))
    banded._nt_scaling(s, z, nlin, off, w, wbar, eta)
    W, Winv = _W(nlin, off, w, wbar, eta), _W(nlin, off, w, wbar, eta, inverse=True)
    # (points ≥ 0.05 inside, eigenvalues 0.05-12: κ(W) ≲ √(κ(s) κ(z)) ≤ 240, so m ≤ 31 rows
    # round to m eps κ ≈ 2e-12 of entries of order one; 1e-9 is no rounding of any machine,
    # a wrong scaling misses λ by O(1))
    assert np.allclose(W @ z, Winv @ s, rtol=1e-9, atol=1e-9)
    assert np.allclose(W, W.T, atol=1e-10) and np.allclose(W @ Winv, np.eye(m), atol=1e-9)
    v = rng.normal(size=m)
    for inverse, M in ((False, W @ W), (True, Winv @ Winv)):
        out = np.empty(m)
        banded._w2(v, out, nlin, off, w, wbar, eta, inverse)
        assert np.allclose(out, M @ v, rtol=1e-9, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6), st.integers(0, 3), st.lists(st.integers(1, 7), max_size=4))
def test_jordan_product_inverse_and_step_to_the_boundary(seed, nlin, dims):
    """λ \\ (λ ∘ u) = u; the step α of _max_step puts x + α d on the cone's boundary (its
    smallest eigenvalue 0) and x + 0.9 α d inside."""
    rng = np.random.default_rng(seed)
    dims = np.asarray(dims, dtype=np.int64)
    off = _offsets(nlin, dims)
    lam = _cone_point(rng, nlin, dims)
    u = rng.normal(size=len(lam))
    prod, back = np.empty(len(u)), np.empty(len(u))
    banded._circ(lam, u, prod, nlin, off)
    banded._arrow_solve(lam, prod, back, nlin, off)
    # (the arrow matrix's condition ≤ λmax/λmin ≤ 240 here: ~d eps κ ≈ 1e-13; a wrong product
    # or solve is off by O(|u|))
    assert np.allclose(back, u, rtol=1e-8, atol=1e-8)

    def smallest(x):  # the smallest eigenvalue of x in the product cone
        parts = [x[:nlin]]
        for c in range(len(dims)):
            a, b = off[c], off[c + 1]
            parts.append([x[a] - np.linalg.norm(x[a + 1 : b])])
        return min(np.min(p, initial=math.inf) for p in parts)

    d = 3.0 * rng.normal(size=len(lam))
    alpha = banded._max_step(lam, d, nlin, off)
    if math.isfinite(alpha):
        # (x₀ − |x₁| at the boundary cancels to ~eps |x|, and a near-double root of the step's
        # quadratic, off by √eps in α, is off by ~eps in the eigenvalue; a wrong root misses
        # the boundary by O(|x|))
        assert abs(smallest(lam + alpha * d)) <= 1e-8 * (1 + np.max(np.abs(lam + alpha * d)))
        assert smallest(lam + 0.9 * alpha * d) > 0.0
    else:
        assert smallest(lam + 1e6 * d) >= -1e-6 * 1e6


def test_family_programs_reach_the_reference_optimum(paper, monkeypatch):
    """On the programs of the family (first plans, re-plans, trim phases, exact cones, the
    closest-approach objective) the banded solver's answers are the reference solvers': where
    it says optimal, the same optimum (qᵀx, 1e-6 relative) and an answer that passes the
    a-posteriori check; where it says infeasible, so does Clarabel; it never says optimal on
    an infeasible program. It answers at least 90 % of the feasible ones itself; on the
    others (programs on the edge of feasibility, without an interior) it gives up and the
    list's next solver answers.

    The reference optimum is that of the reference answer (Clarabel at 1e-9, QOCO at 1e-7)
    with the smaller constraint residual: on the exact cones' priced buffers Clarabel stops
    up to 6e-6 below the optimum, its residual 1e-7 (inside its tolerance), where QOCO and
    this solver agree to 1e-8 with residuals of 1e-10."""
    from formfly.guidance import program as program_module

    cases = _family_programs(paper, monkeypatch)
    default = program_module.SOLVER_OPTIONS["CLARABEL"]
    tight = {**default, **{key: 1e-9 for key in ("tol_feas", "tol_gap_abs", "tol_gap_rel")}}
    feasible = answered = infeasible = 0
    for shape, data in cases:
        program = get_program.__wrapped__(*shape, "", "direct")
        program.set_data(data, Scaling())
        answers = {}
        for solver in ("CLARABEL", "QOCO", "BANDED"):
            if solver == "CLARABEL":  # tight, or where it cannot reach 1e-9, its default
                monkeypatch.setitem(program_module.SOLVER_OPTIONS, "CLARABEL", tight)
                status, _ = program.run(solver)
                monkeypatch.setitem(program_module.SOLVER_OPTIONS, "CLARABEL", default)
                if status not in ("optimal", "infeasible"):
                    status, _ = program.run(solver)
            else:
                status, _ = program.run(solver)
            if status == "optimal" and constraints_hold(program, data):
                answers[solver] = (program.max_violation(), float(program.q @ program.x))
            elif solver == "BANDED":
                assert status != "optimal", shape  # (its answers pass the check)
            answers[solver + "_status"] = status
        if answers["CLARABEL_status"] == "optimal":
            feasible += 1
            if "BANDED" in answers:
                answered += 1
                reference = min(answers[s] for s in ("CLARABEL", "QOCO") if s in answers)[1]
                # (abs: each answer within the absolute gap TOL_GAP_ABS of the optimum, for
                # an optimum below 1; those here are 10-90 and the relative part holds them)
                gap_abs = 2 * banded.TOL_GAP_ABS
                assert answers["BANDED"][1] == pytest.approx(reference, rel=1e-6, abs=gap_abs)
            else:
                both = solve(shape, data, solvers=("BANDED", "CLARABEL"), cached=False)
                assert both.status == "optimal" and both.solver == "CLARABEL"
        else:
            assert answers["BANDED_status"] != "optimal", shape
            infeasible += answers["CLARABEL_status"] == "infeasible"
        if answers["BANDED_status"] == "infeasible":
            assert answers["CLARABEL_status"] == "infeasible", shape
    assert feasible >= 10 and infeasible >= 1 and answered >= 0.9 * feasible


def _chain_program(rng, n, reach):
    """A random node-chained program in the plan's form: per node ã_k (3), σ̃_k, with
    |ã_k| ≤ σ̃_k ≤ 1, |ã_k − ã_{k−1}| ≤ σ̃_k + σ̃_{k−1} (a pair cone), and six dense
    equations G ã = g; g = G ã* of a random ã* scaled by ``reach`` (beyond 1: infeasible
    for large enough reach). min Σ σ̃. Returns the conic form (A, b, q, zero, nonneg, dims)."""
    G = rng.normal(size=(6, 3 * n)) / math.sqrt(n)
    a_star = rng.normal(size=(n, 3))
    a_star /= np.maximum(np.linalg.norm(a_star, axis=1, keepdims=True), 1.0)
    g = reach * G @ a_star.ravel()
    ia = np.arange(3 * n).reshape(n, 3)
    isig = 3 * n + np.arange(n)
    rows, cols, vals, b = [], [], [], []
    r = 0

    def add(row, col, val):
        rows.append(row), cols.append(col), vals.append(val)

    for i in range(6):  # G ã + s = g, s = 0
        for j in range(3 * n):
            add(r, j, G[i, j])
        b.append(g[i])
        r += 1
    for k in range(n):  # σ̃_k ≤ 1
        add(r, isig[k], 1.0)
        b.append(1.0)
        r += 1
    for k in range(n):  # (σ̃_k, ã_k) ∈ SOC(4)
        add(r, isig[k], -1.0)
        b.append(0.0)
        for i in range(3):
            add(r + 1 + i, ia[k, i], -1.0)
            b.append(0.0)
        r += 4
    for k in range(1, n):  # (σ̃_k + σ̃_{k−1}, ã_k − ã_{k−1}) ∈ SOC(4)
        add(r, isig[k], -1.0), add(r, isig[k - 1], -1.0)
        b.append(0.0)
        for i in range(3):
            add(r + 1 + i, ia[k, i], -1.0), add(r + 1 + i, ia[k - 1, i], 1.0)
            b.append(0.0)
        r += 4
    A = sp.csc_array((vals, (rows, cols)), shape=(r, 4 * n))
    q = np.r_[np.zeros(3 * n), np.ones(n)]
    return A, np.asarray(b), q, 6, n, (4,) * (2 * n - 1)


def test_random_chained_programs_against_clarabel():
    """Random programs of the plan's shape (20 seeds, 5–120 nodes): every feasible one
    (reach 0.5) solved to Clarabel's optimum (1e-6) with its equations met to 1e-7; every
    infeasible one (reach 40) never called optimal, and at least half of them certified
    infeasible by the solver itself (the others end as ``user_limit``: the next solver
    certifies them)."""
    certified = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(5, 120))
        for reach in (0.5, 40.0):
            args = _chain_program(rng, n, reach)
            ref_status, ref_x, _ = CONIC_SOLVERS["CLARABEL"](*args)
            status, x, _ = banded.solve_banded(*args)
            if reach < 1.0:
                assert ref_status == status == "optimal", (seed, n)
                A, b, q = args[:3]
                assert q @ x == pytest.approx(q @ ref_x, rel=1e-6)
                # the solver's own stopping test, TOL_FEAS max(1, |b|∞), recomputed here in
                # another summation order: plus that rounding, 3n eps Σ|G x| (Higham); an
                # equation it did not meet is off by its whole right-hand side
                rounding = 3 * n * EPS * np.max(abs(A[:6]) @ np.abs(x))
                pres = banded.TOL_FEAS * max(1.0, np.max(np.abs(b)))
                assert np.max(np.abs(A[:6] @ x - b[:6])) <= pres + rounding
            else:
                assert ref_status == "infeasible" and status in ("infeasible", "user_limit")
                certified += status == "infeasible"
    assert certified >= 10


def test_a_program_without_a_band_is_declined():
    """A dense coupling (every variable in one cone) is not this solver's: it says
    ``solver_error`` without solving, and the list's next solver answers."""
    rng = np.random.default_rng(0)
    n = 120
    A = sp.csc_array(np.vstack([-np.eye(n)[:1] * 0 - 1.0, rng.normal(size=(n, n))]))
    b = np.r_[10.0, np.zeros(n)]
    q = rng.normal(size=n)
    status, x, _ = banded.solve_banded(A, b, q, 0, 0, (n + 1,))
    assert status == "solver_error" and x is None


def _scipy_bandwidth(A, zero, nlin, dims):
    """SciPy's reverse Cuthill–McKee on the variables' adjacency (two variables of one
    linear row or cone are neighbours), and the half-bandwidth it gives."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    G = sp.csr_array(A)[zero:]
    m, n = G.shape
    group = np.r_[np.arange(nlin), nlin + np.repeat(np.arange(len(dims)), dims)]
    B = sp.csr_array((np.ones(m), (group, np.arange(m))), shape=(group[-1] + 1, m))
    incidence = (B @ sp.csr_array((np.ones(G.nnz), G.indices, G.indptr), shape=(m, n))) != 0
    pattern = sp.csr_array(incidence.T.astype(float) @ incidence.astype(float))
    order = reverse_cuthill_mckee(pattern, symmetric_mode=True)
    position = np.empty(n, dtype=np.int64)
    position[order] = np.arange(n)
    rows, cols = pattern.nonzero()
    return pattern, int(np.max(np.abs(position[rows] - position[cols])))


@pytest.mark.parametrize("seed", range(6))
def test_the_ordering_is_a_permutation_as_narrow_as_scipys(seed):
    """formfly's compiled Cuthill–McKee (no adjacency matrix built) on random node-chained
    programs: a permutation of the variables; its half-bandwidth, recomputed here from the
    variables' adjacency, is what it reports and no wider than SciPy's
    ``reverse_cuthill_mckee`` on the same graph."""
    rng = np.random.default_rng(seed)
    A, _, _, zero, nonneg, dims = _chain_program(rng, int(rng.integers(5, 150)), 0.5)
    A = sp.csc_array(A)
    dims = np.asarray(dims, dtype=np.int64)
    position, bw = banded._ordering(A, zero, nonneg, dims)
    assert np.array_equal(np.sort(position), np.arange(A.shape[1]))
    pattern, bw_scipy = _scipy_bandwidth(A, zero, nonneg, dims)
    rows, cols = pattern.nonzero()
    assert bw == int(np.max(np.abs(position[rows] - position[cols])))
    assert bw <= bw_scipy


def test_warm_started_replans_reach_the_optimum_in_fewer_iterations(paper, monkeypatch):
    """The closed loop's re-plans start from the last solve's kept iterate
    (:class:`banded.WarmStart`). Over the loops of the paper run and of runs with relative
    GPS navigation and J2 (dozens of re-plans), each program a warm start answered is solved
    again cold, and by Clarabel at 1e-7: the warm and the cold answers both lie between the
    optimum (1e-6 below allowed) and the optimum plus the loop's gap, and the warm starts
    take at least 3 iterations fewer on average than the cold starts of the same programs."""
    from formfly import simulation
    from formfly.guidance import program as program_module

    iterations = []
    real_ipm = banded._ipm

    def counting_ipm(*args):
        code, it = real_ipm(*args)
        iterations.append(it)
        return code, it

    answered = []
    real_banded = program_module.CONIC_SOLVERS["BANDED"]

    def recording(A, b, q, zero, nonneg, soc_dims, tol_gap_rel=None, warm_start=None):
        out = real_banded(A, b, q, zero, nonneg, soc_dims, tol_gap_rel, warm_start)
        if warm_start is not None and warm_start.warm and out[0] == "optimal":
            answered.append(((A.copy(), b.copy(), q.copy(), zero, nonneg, soc_dims), out[1],
                             iterations[-1]))  # fmt: skip
        return out

    monkeypatch.setattr(banded, "_ipm", counting_ipm)
    monkeypatch.setitem(program_module.CONIC_SOLVERS, "BANDED", recording)
    gps = {"navigation.sensor": "relative-gps", "dynamics.j2": True}
    # (and with twice the sensor's noise, a loop that re-plans more: the sample of warm starts
    # the mean below is taken over)
    noisy = {**gps, "navigation.position_sigma_m": 0.04, "navigation.velocity_sigma_mps": 0.001}
    for over in ({}, gps, noisy):
        assert simulation.simulate(paper.with_overrides(over)).landed
    gap = simulation.MPC_GAP_TOLERANCE
    warm, cold = [], []
    for args, x_warm, warm_iterations in answered:
        status, x_cold, _ = banded.solve_banded(*args, gap)
        ref_status, x_ref, _ = CONIC_SOLVERS["CLARABEL"](*args)
        assert status == ref_status == "optimal"
        optimum = args[2] @ x_ref
        for x in (x_warm, x_cold):
            assert optimum * (1 - 1e-6) <= args[2] @ x <= optimum * (1 + gap + 1e-6)
        warm.append(warm_iterations)
        cold.append(iterations[-1])
    assert len(warm) >= 30
    assert np.mean(warm) <= np.mean(cold) - 3, (np.mean(warm), np.mean(cold))

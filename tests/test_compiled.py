"""The compiled integrators (formfly.core.compiled) against their plain-float references."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formfly.core.compiled import rk4_coupled_compiled
from formfly.geometry import Formation
from formfly.guidance.discretize import Grid, push, push_reference
from formfly.simulation import rk4_coupled, simulate


@pytest.fixture(scope="module", params=[False, True], ids=["two-body", "j2"])
def grid(request, paper):
    scn = paper.with_overrides({"dynamics.j2": request.param})
    return Grid.build(Formation.from_scenario(scn), 5.0, 40, 0.0, 2), scn


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["zoh", "foh"]), st.integers(0, 39))
def test_compiled_push_is_the_reference(grid, seed, hold, k_start):
    """Same arithmetic, same order: the same node states to rounding (random thrusts up to
    5 mm/s², any start node, both holds, two-body and J2)."""
    g, scn = grid
    rng = np.random.default_rng(seed)
    n = g.N if hold == "zoh" else g.N + 1
    a = rng.uniform(-5e-3, 5e-3, size=(n, 3))
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps] + rng.normal(0.0, [10.0] * 3 + [0.01] * 3)
    fast, slow = push(g, x0, a, hold, k_start), push_reference(g, x0, a, hold, k_start)
    assert np.all(np.isnan(fast[:k_start])) and np.all(np.isnan(slow[:k_start]))
    # (bit-identical on this machine; 1e-13 leaves a libm's ulp in sqrt or pow per stage over
    # 80 RK4 steps, ~4e-14, BLAS plays no part; a different formula is off by 1e-6 and up)
    np.testing.assert_allclose(fast[k_start:], slow[k_start:], rtol=1e-13, atol=1e-12)
    # flown only to a node: the same states to there, nothing after
    k_end = int(rng.integers(k_start, g.N + 1))
    short = push(g, x0, a, hold, k_start, k_end=k_end)
    np.testing.assert_array_equal(short[: k_end + 1], fast[: k_end + 1])
    assert np.all(np.isnan(short[k_end + 1 :]))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["zoh", "foh"]), st.integers(0, 39))
def test_compiled_discretization_is_the_vectorized_one(grid, seed, hold, k_start):
    """The variational equations of every interval (compiled, interval by interval) against
    the numpy reference (vectorized over the intervals): Φ_k, Γ⁻_k, Γ⁺_k to rounding, and the
    condensed terminal map of both; random thrusts and states, both holds, any start node."""
    from formfly.guidance.discretize import condense, discretize, discretize_reference

    g, scn = grid
    rng = np.random.default_rng(seed)
    n = g.N if hold == "zoh" else g.N + 1
    a = rng.uniform(-5e-3, 5e-3, size=(n, 3))
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps] + rng.normal(0.0, [10.0] * 3 + [0.01] * 3)
    x_ref = push(g, x0, a, hold)
    fast, slow = (
        discretize(g, x_ref, a, hold, k_start),
        discretize_reference(g, x_ref, a, hold, k_start),
    )
    for name in ("Phi", "Gamma_minus", "Gamma_plus"):
        f, s = getattr(fast, name), getattr(slow, name)
        # (the vectorized one sums its 6-term products in numpy's order: a few eps of the
        # largest entry, measured 3e-18 of it; a wrong variational term is off by ≥ 1e-9)
        np.testing.assert_allclose(f, s, rtol=1e-12, atol=1e-12 * np.max(np.abs(s)))
    # the condensed map against its recursion written out: Ψ_N = I, Ψ_k = Ψ_{k+1} Φ_k
    G, psi = np.zeros((n, 6, 3)), np.eye(6)
    for k in range(g.N - 1, k_start - 1, -1):
        G[k] += psi @ slow.Gamma_minus[k]
        if hold == "foh":
            G[k + 1] += psi @ slow.Gamma_plus[k]
        psi = psi @ slow.Phi[k]
    # and the discrete linear model's states against theirs
    from formfly.guidance.discretize import linear_states

    da = rng.uniform(-1e-3, 1e-3, size=a.shape)
    dx0 = rng.normal(0.0, [1.0] * 3 + [1e-3] * 3)
    x, dx = [x_ref[k_start] + dx0], dx0.copy()
    for k in range(k_start, g.N):
        dx = slow.Phi[k] @ dx + slow.Gamma_minus[k] @ da[k]
        if hold == "foh":
            dx = dx + slow.Gamma_plus[k] @ da[k + 1]
        x.append(x_ref[k + 1] + dx)
    ours = linear_states(fast, x_ref[k_start] + dx0, a + da)
    assert np.all(np.isnan(ours[:k_start]))
    # (40 steps of 12-term sums on km-sized states: ≤ 40·12 u × 1e3 m ≈ 5e-11 m, under atol)
    np.testing.assert_allclose(ours[k_start:], np.array(x), rtol=1e-12, atol=1e-9)
    tmap = condense(fast)
    G = G.transpose(1, 0, 2).reshape(6, 3 * n)
    # (the same products over ≤ 40 nodes in another order: ≤ 40·6 u ≈ 3e-14 of the largest)
    np.testing.assert_allclose(tmap.G, G, rtol=1e-11, atol=1e-12 * np.max(np.abs(G)))
    np.testing.assert_allclose(tmap.Psi0, psi, rtol=1e-11, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans(), st.booleans())
def test_compiled_plant_step_is_the_reference(grid, seed, misaligned, extra):
    """One attitude step of the 13-state plant: thrust, torque, a misaligned thruster and an
    extra acceleration (drag) held; the state and the peak body rate agree to rounding."""
    g, scn = grid
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    x = [*rng.normal(0.0, 50.0, 3), *rng.normal(0.0, 0.05, 3), *(q / np.linalg.norm(q))]
    x += list(rng.normal(0.0, 0.01, 3))
    J = np.asarray(scn.deputy.inertia_kgm2, dtype=float)
    axis = rng.normal([-1.0, 0.0, 0.0], 0.01) if misaligned else None
    args = (
        x, float(rng.uniform(0.0, 0.2)), list(rng.normal(0.0, 0.01, 3)), g.frame.array[:11],
        0.1, 5, scn.deputy.mass_kg, J, np.linalg.inv(J),
        None if axis is None else list(axis / np.linalg.norm(axis)),
        list(rng.normal(0.0, 1e-6, 3)) if extra else None,
    )  # fmt: skip
    (x_fast, w_fast), (x_slow, w_slow) = rk4_coupled_compiled(*args), rk4_coupled(*args)
    # (the same arithmetic in the same order: bit-identical here; 1e-13 is a libm's ulp per
    # stage over 5 steps with room, atol a 1e-13 of the smallest entries, rates of 0.01)
    np.testing.assert_allclose(x_fast, x_slow, rtol=1e-13, atol=1e-15)
    assert w_fast == pytest.approx(w_slow, rel=1e-13)


def test_the_paper_run_on_either_plant_integrator_is_the_same(paper):
    """The integrator is passed in: the plain-float reference flies the paper run to the same
    terminal state as the compiled default."""
    fast = simulate(paper, mode="open-loop")
    slow = simulate(paper, mode="open-loop", integrator=rk4_coupled)
    # (step for step the same arithmetic, as above; 1e-9 leaves a libm ulp at each of the
    # run's plant steps, and the Δv sums the same plan's commands)
    np.testing.assert_allclose(fast.trajectory[-1], slow.trajectory[-1], rtol=1e-9, atol=1e-9)
    assert fast.summary["delta_v_mps"] == pytest.approx(slow.summary["delta_v_mps"], rel=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 190.0), st.sampled_from([None, 300.0]))
def test_compiled_filter_prediction_is_the_generic_one(grid, seed, t, bias_time_s):
    """The filter's RK4 of the state and its transition matrix on the model's frame rows
    (compiled) against the same RK4 through the model's rhs and jacobian (any model object):
    the compiled Jacobian, J2 gradient included, is the array one."""
    from formfly.navigation import RelativeNavigationFilter

    _, scn = grid
    model = Formation.from_scenario(scn)
    rng = np.random.default_rng(seed)
    x = np.r_[rng.normal(0.0, 100.0, 3), rng.normal(0.0, 0.1, 3)]
    a = rng.normal(0.0, 2e-3, 3)
    n = 6 if bias_time_s is None else 9  # with a thrust bias: the augmented state [r, v, p]
    xa = np.r_[x, rng.normal(0.0, 0.01, n - 6)]
    phi = np.eye(n) + rng.normal(0.0, 0.01, (n, n))

    class Generic:  # the model without its frame rows: the filter's generic path
        rhs, jacobian = model.rhs, model.jacobian

    fast = RelativeNavigationFilter(model, x, np.eye(6), bias_time_s=bias_time_s)
    slow = RelativeNavigationFilter(Generic(), x, np.eye(6), bias_time_s=bias_time_s)
    (x1, p1), (x2, p2) = fast._rk4(t, 0.5, xa, phi, a), slow._rk4(t, 0.5, xa, phi, a)
    # (the J2 gradient is summed in another order: 3e-15 relative measured, 0 for Φ; a missing
    # J2 Jacobian term, 1e-3 n² ≈ 1e-9 /s² over 0.5 s, moves Φ by 3e-10, above rtol)
    np.testing.assert_allclose(x1, x2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(p1, p2, rtol=1e-10, atol=1e-13)

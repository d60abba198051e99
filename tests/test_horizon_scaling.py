"""Long horizons at the paper's t_f: the node checks and solves that made the closed loop's time
grow faster than N (benchmarks/bench_horizon_scaling.py measures the speed; nothing here is
timed)."""

import math

import numpy as np
import pytest

from formfly import load_scenario
from formfly.guidance import banded
from formfly.guidance.planner import SINGLE_STEP_MAX_S, default_substeps
from formfly.guidance.program import MIN_CONE, count_unreachable, reach_angles, turn_origins
from formfly.simulation import simulate


def _unreachable_arrays(a, d0, k, growth, cap, on_above, pointed_above, chain_from, tol):
    """The reach check as array arithmetic: the program's cones (reach_angles, turn_origins),
    floored at MIN_CONE as the program floors them."""
    norms = np.linalg.norm(a, axis=1)
    on = (norms > on_above) & (np.arange(len(a)) >= k)
    half = reach_angles(len(a), k, growth, cap)
    burns = None
    if cap is None:
        pointed = norms > pointed_above
        burns = np.where(pointed[:, None], a / np.maximum(norms, 1e-300)[:, None], 0.0)
    origins, half = turn_origins(half, d0, k, growth, burns, chain_from)
    reach = np.clip(half, MIN_CONE, math.pi)
    cos = np.einsum("ij,ij->i", a, origins) / np.maximum(norms, 1e-300)
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    return int(np.sum(on & (angle > reach + tol)))


def test_compiled_reach_check_counts_as_the_program_cones():
    """count_unreachable (one compiled pass, the loop's check at every node) counts the nodes
    the arrays' composition of the program's cone functions counts: burns, coasts, the
    chained trim phase, the trim cap, nodes below the pointing threshold."""
    rng = np.random.default_rng(7)
    for _ in range(400):
        n = int(rng.integers(1, 50))
        # a mix of full burns, trickles and coasts
        a = rng.normal(size=(n, 3)) * rng.choice([0.0, 1e-4, 1.0], size=(n, 1))
        d0 = rng.normal(size=3)
        d0 /= np.linalg.norm(d0)
        args = (
            a,
            d0,
            int(rng.integers(0, n)),
            float(rng.uniform(1e-3, 0.5)),
            None if rng.random() < 0.7 else float(rng.uniform(0.0, 1.0)),
            1e-3,
            float(rng.choice([1e-3, 0.05, 0.5])),
            None if rng.random() < 0.5 else int(rng.integers(0, n + 2)),
            1e-3,
        )
        assert count_unreachable(*args) == _unreachable_arrays(*args)


def test_reach_check_grants_the_program_floor():
    """A burn within MIN_CONE of the axis is reachable even where the half step of turn is
    narrower (a node period under 2 MIN_CONE / ω): the program's cones allow it, and a check
    that did not let no plan at Ts = 1 s be consistent."""
    growth = 0.2 * MIN_CONE  # half a step: a tenth of the floor
    a = np.zeros((4, 3))
    a[0] = [math.cos(0.9 * MIN_CONE), math.sin(0.9 * MIN_CONE), 0.0]
    d0 = np.array([1.0, 0.0, 0.0])
    assert count_unreachable(a, d0, 0, growth, None, 1e-3, 1e-3, None, 0.0) == 0
    a[0] = [math.cos(1.1 * MIN_CONE), math.sin(1.1 * MIN_CONE), 0.0]
    assert count_unreachable(a, d0, 0, growth, None, 1e-3, 1e-3, None, 0.0) == 1


def test_schur_gram_loop_and_blas_agree():
    """The Schur complement's Gram product: the loop (a few equations) and BLAS (a formation's
    many keep-out rows) give one lower triangle."""
    rng = np.random.default_rng(3)
    for meq in (1, 6, banded.SCHUR_LOOP_ROWS, banded.SCHUR_LOOP_ROWS + 5):
        V = rng.normal(size=(300, meq))
        S = np.zeros((meq, meq))
        banded._gram(V, S)
        lower = np.tril_indices(meq)
        np.testing.assert_allclose(S[lower], (V.T @ V)[lower], rtol=1e-12, atol=1e-12)
    x, y = rng.normal(size=20_000), rng.normal(size=20_000)
    assert banded._dot(x, y) == pytest.approx(float(x @ y), rel=1e-12)


def test_default_substeps_keep_the_step_of_the_paper_period():
    """Two RK4 steps a node interval at the paper's Ts = 5 s (and above), one once a single
    step is no longer than those two."""
    assert default_substeps(5.0) == 2
    assert default_substeps(10.0) == 2
    assert default_substeps(SINGLE_STEP_MAX_S + 0.1) == 2
    assert default_substeps(SINGLE_STEP_MAX_S) == 1
    assert default_substeps(0.5) == 1


@pytest.mark.parametrize(("N", "Ts"), [(1000, 1.0), (2000, 0.5)])
def test_long_horizon_paper_runs_land(N, Ts):
    """The paper run at t_f = 1000 s with 1000 and 2000 nodes (Ts = 0.5 s: one attitude step
    per node) lands, its first plan consistent in the successive linearization's first
    iterations (it had run all 30 there, never consistent), its re-plans none failed."""
    run = simulate(load_scenario("wu2010", {"guidance.N": N, "guidance.Ts_s": Ts}))
    s = run.summary
    assert s["landed"], s["notes"]
    first = run.first_plan.summary
    assert first["consistent"] and first["iterations"] <= 3
    assert s["replan_failures"] == 0
    # the fuel of the paper run at Ts = 5 s is 0.72 m/s: a finer grid flies about the same
    assert 0.6 < s["delta_v_mps"] < 0.8

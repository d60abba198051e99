"""Several deputies: the scenario format, the keep-out rows of the program, the joint plan, and
the closed loop of the shipped four-deputy scenario, each checked against an independent
computation (the discrete model's states, CVXPY's formulation, a fine-grid push of the plans'
thrust, the trajectory file's own positions)."""

from __future__ import annotations

import copy
import csv
import json

import numpy as np
import pytest
from formation_cases import random_cluster
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from tolerances import cone_slack, row_slack, sum_rounding

from formfly.cli import main
from formfly.formation_loop import (
    FormationInfeasible,
    _verdict,
    plan_formation,
    simulate_formation,
)
from formfly.guidance.discretize import Grid, condense, discretize, linear_states, push
from formfly.guidance.formation import Conflict, Separation, check_separation
from formfly.guidance.keep_out import (
    CHIEF,
    fine_times,
    half_spaces,
    hermite_positions,
    node_position_maps,
    program_rows,
)
from formfly.guidance.planner import Planner, PlanOptions
from formfly.scenario import ScenarioError, load_scenario

KEEP_OUT = 20.0


@pytest.fixture(scope="module")
def formation4():
    return load_scenario("formation4")


def _as_formation(paper, deputies, formation=None):
    raw = copy.deepcopy(paper.raw)
    deputy, target = raw.pop("deputy"), raw.pop("target")
    raw["deputies"] = [
        dict(copy.deepcopy(deputy), target=copy.deepcopy(target), **d) for d in deputies
    ]
    if formation is not None:
        raw["formation"] = formation
    return raw


# -- the scenario -------------------------------------------------------------------------------
def test_each_deputy_of_deputies_is_the_single_deputy_scenario(paper):
    raw = _as_formation(paper, [{"name": "a"}, {"name": "b", "r0_m": [-600.0, 100.0, -70.0]}])
    scn = load_scenario(raw)
    assert scn.is_formation and scn.deputy_names == ["a", "b"]
    assert scn.formation.keep_out_m == KEEP_OUT  # the default
    alone = scn.for_deputy(0)
    assert not alone.is_formation
    assert alone.to_si_dict() == paper.to_si_dict()
    np.testing.assert_array_equal(scn.for_deputy(1).deputy.r0_m, [-600.0, 100.0, -70.0])
    # the single [deputy] keeps working, with no formation
    assert not paper.is_formation and paper.formation is None and paper.deputy_names == ["deputy"]


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (lambda raw, paper: raw.update(deputy=paper.raw["deputy"]), "deputy"),
        (lambda raw, paper: raw["deputies"][1].update(name="a"), "deputies[1].name"),
        (lambda raw, paper: raw["deputies"][1].update(name="x/y"), "deputies[1].name"),
        (lambda raw, paper: raw.update(deputy={"mass_kg": 5.0}), "deputy"),  # (a --set)
        (lambda raw, paper: raw["deputies"][1].pop("target"), "deputies[1].target"),
        (lambda raw, paper: raw["deputies"][0].update(mass_kg=-1.0), "deputies[0].mass_kg"),
        (lambda raw, paper: raw["formation"].update(keep_out_m=-5.0), "formation.keep_out_m"),
        (lambda raw, paper: raw["deputies"][1]["target"].update(a_km=6000.0),
         "deputies[1].target.a_km"),
    ],
)  # fmt: skip
def test_bad_formations_name_the_key(paper, change, key):
    raw = _as_formation(paper, [{"name": "a"}, {"name": "b"}], {"keep_out_m": 10.0})
    change(raw, paper)
    with pytest.raises(ScenarioError) as err:
        load_scenario(raw)
    assert err.value.key == key


def test_formation_keys_need_deputies(paper):
    with pytest.raises(ScenarioError) as err:
        load_scenario({**paper.raw, "formation": {"keep_out_m": 5.0}})
    assert err.value.key == "formation"


# -- the keep-out rows of the program ------------------------------------------------------------
@pytest.mark.parametrize(("hold", "k_start"), [("zoh", 0), ("zoh", 37), ("foh", 0)])
def test_node_position_maps_are_the_discrete_models_states(paper, paper_formation, hold, k_start):
    """r_k = r̄_k + Ψ_k (x₀ − x̄_k₀) + S_k (a − ā) against the discrete model's own recursion."""
    rng = np.random.default_rng(3)
    grid = Grid.build(paper_formation, 5.0, 200, 0.0, 2)
    n_u = 200 if hold == "zoh" else 201
    a_ref = rng.normal(0.0, 5e-4, (n_u, 3))
    x0 = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps]
    disc = discretize(grid, push(grid, x0, a_ref, hold, k_start), a_ref, hold, k_start)
    a = a_ref + rng.normal(0.0, 3e-4, a_ref.shape)
    a[:k_start] = 0.0
    x1 = x0 + np.r_[rng.normal(0, 2.0, 3), rng.normal(0, 0.01, 3)]
    nodes = np.array([k_start, k_start + 1, 120, 120, 200])
    S, Psi = node_position_maps(disc, nodes)
    a_flat = disc.a_ref.copy()
    a_flat[:k_start] = 0.0
    dx, da = x1 - disc.x_ref[k_start], (a - a_flat).ravel()
    r = disc.x_ref[nodes, :3] + Psi @ dx + S @ da
    x_lin = linear_states(disc, x1, a)
    # rounding of the map's 3 n_u + 6 terms and of the recursion's 200 steps of 12, each of
    # the size of the positions' terms (1.3 km: 2e-9 m; measured 1e-13); a map off by one
    # node or a Γ⁺ term misses by metres
    size = np.max(np.abs(disc.x_ref[nodes, :3]) + np.abs(Psi) @ np.abs(dx) + np.abs(S) @ np.abs(da))
    np.testing.assert_allclose(
        r, x_lin[nodes, :3], rtol=0, atol=sum_rounding(3 * n_u + 6 + 12 * 200, size)
    )
    # the terminal node's map is the condensed program's own: products Ψ_{k+1} Γ_k of 6 terms
    # over 200 nodes in another order, rounding of the largest entry's size (measured 5e-15
    # of it; small entries are differences, elementwise relative rounding would not bound them)
    tmap = condense(disc)
    atol = sum_rounding(6 * 200, np.max(np.abs(tmap.G[:3])))
    np.testing.assert_allclose(S[-1], tmap.G[:3], rtol=0, atol=atol)


def test_keep_out_rows_hold_in_both_formulations(paper):
    """A plan kept 30 m from a point its fuel-optimal path passes 3 m from: the direct program
    (formfly's banded solver) and CVXPY's formulation (Clarabel) agree, and the half-spaces hold
    on the plan's node positions."""
    free = Planner(paper).plan()
    r = free.x_flown[:, :3]
    other = np.tile(r[100] + [3.0, 0.0, 0.0], (len(r), 1))
    assert np.linalg.norm(r - other, axis=1).min() == pytest.approx(3.0)
    answers = []
    for backend in ("direct", "cvxpy"):
        planner = Planner(paper, options=PlanOptions(backend=backend))
        planner.keep_out = keep = half_spaces(r, [other], 30.0, 0.0, 1, watch=3.0)
        plan = planner.plan()
        assert plan.feasible
        # rows of the linearization it was solved on, evaluated at its thrust
        M, h = program_rows(plan.linearization, plan.x[0], keep)
        assert np.min(M @ plan.a.ravel() + h) > -1e-4  # program tolerance: 1e-5 of 100 m
        assert np.min(keep.margin(plan.x[:, :3])) > -1e-4
        answers.append(plan.summary["delta_v_mps"])
    assert answers[0] == pytest.approx(answers[1], rel=1e-5)
    assert answers[0] > free.summary["delta_v_mps"] * 1.2  # going round costs fuel


def test_a_softened_keep_out_is_exact_where_it_can_hold_and_answers_where_it_cannot(paper):
    """The closed loop's re-plans soften the half-spaces (an exact penalty): where the hard
    program has an answer the softened one is that answer; where it has none (a point that the
    plan's first nodes cannot avoid) the softened one answers, the same in both formulations."""
    from dataclasses import replace

    free = Planner(paper).plan()
    r = free.x_flown[:, :3]
    around = np.tile(r[100] + [3.0, 0.0, 0.0], (len(r), 1))
    hard = half_spaces(r, [around], 30.0, 0.0, 1, watch=3.0)
    answers = {}
    for soft in (False, True):
        planner = Planner(paper)
        planner.keep_out = replace(hard, soft=soft)
        answers[soft] = planner.plan().summary["delta_v_mps"]
    assert answers[True] == pytest.approx(answers[False], rel=1e-5)
    # a point 3 m from node 2: no plan keeps 30 m from it there
    stuck = np.tile(r[2] + [3.0, 0.0, 0.0], (len(r), 1))
    keep = half_spaces(r, [stuck], 30.0, 0.0, 1, watch=1.0)
    planner = Planner(paper, options=PlanOptions(diagnose=False))
    planner.keep_out = keep
    assert planner.plan().status == "infeasible"
    dv = []
    for backend in ("direct", "cvxpy"):
        planner = Planner(paper, options=PlanOptions(backend=backend))
        planner.keep_out = replace(keep, soft=True)
        plan = planner.plan()
        assert plan.feasible and all(plan.summary["in_box"])
        assert np.min(keep.margin(plan.x[:, :3])) < -1.0  # (it had to enter)
        dv.append(plan.summary["delta_v_mps"])
    assert dv[0] == pytest.approx(dv[1], rel=1e-4)


def test_keep_out_rows_of_a_re_plan_mid_maneuver_hold_in_both_formulations(paper):
    """A re-plan from node 40 (the direct program of its live nodes alone, the CVXPY one of all
    nodes with the flown ones held at zero), kept 15 m from a point its free path passes 2 m
    from at node 100: the same Δv, more than the free re-plan's, and the half-spaces hold from
    node 41 on."""
    free = Planner(paper).plan()
    x40 = free.x_flown[40]
    r = free.x_flown[:, :3]
    other = np.tile(r[100] + [0.0, 2.0, 0.0], (len(r), 1))
    keep = half_spaces(r, [other], 15.0, 0.0, 41, watch=3.0)
    alone = Planner(paper).plan(x40, k_start=40).summary["delta_v_mps"]
    dv = []
    for backend in ("direct", "cvxpy"):
        planner = Planner(paper, options=PlanOptions(backend=backend))
        planner.keep_out = keep
        plan = planner.plan(x40, k_start=40)
        # flown: held at 0 (direct: no variables; CVXPY: |ã| ≤ σ̃ ≤ 0 to the cone's and the
        # row's slack, in thrust units ≤ a_max; a flown node left free burns ~a_max)
        assert plan.feasible
        _, h = program_rows(plan.linearization, x40, keep)
        held = cone_slack(plan, 4, h / 100.0) + row_slack(plan, h / 100.0)
        assert np.max(np.abs(plan.a[:40])) <= held * paper.guidance.a_max_mps2
        assert np.min(keep.margin(plan.x[:, :3])) > -1e-4
        dv.append(plan.summary["delta_v_mps"])
    assert dv[0] == pytest.approx(dv[1], rel=1e-5)
    assert dv[0] > alone + 0.1


def test_an_unknown_position_is_a_conflict():
    """A trajectory with a NaN is never called apart (the check's comparisons are written so
    that NaN fails them)."""
    t = np.arange(5.0)
    a = np.tile([0.0, 100.0, 0.0], (5, 1))
    b = np.tile([0.0, 50.0, 0.0], (5, 1))
    b[3] = np.nan
    sep = check_separation(t, [a, b], KEEP_OUT, KEEP_OUT)
    pair, chief = sep.conflicts  # (b and a; b and the chief)
    assert (pair.i, pair.j, chief.i, chief.j) == (0, 1, 1, CHIEF)
    for c in (pair, chief):
        assert c.t_s == 3.0 and np.isnan(c.distance_m) and "NaN" in c.describe(["a", "b"])
    assert np.isnan(sep.pair_min[0, 1])


@given(
    arrays(np.float64, (3, 12, 3), elements=st.floats(-80.0, 80.0)),
    st.floats(1.0, 40.0),
    st.floats(1.0, 40.0),
)
def test_half_spaces_lie_outside_the_keep_out(points, d, dc):
    """Any point meeting n̂ᵀ(r − r_j) ≥ d is at least d from r_j, wherever the iterate was
    (coincident iterates included: then the nearest node's direction is used)."""
    own, other, trial = points
    own[3] = other[3]  # (an iterate on the other body)
    keep = half_spaces(own, [None, other], d, dc, 0, watch=1e6)
    assert set(np.unique(keep.others)) == {1, CHIEF}
    assert np.allclose(np.linalg.norm(keep.normals, axis=1), 1.0)
    ok = keep.margin(trial) >= 0
    target = np.where((keep.others == CHIEF)[:, None], 0.0, other[keep.nodes])
    dist = np.linalg.norm(trial[keep.nodes] - target, axis=1)
    need = np.where(keep.others == CHIEF, dc, d)
    # (points within 160 m of each other: a norm and a dot product round to ~1e-13 m; a
    # half-space that does not exclude the ball lets points in by metres)
    assert np.all(dist[ok] >= need[ok] - 1e-9)


def test_hermite_interpolant_is_the_motion_between_nodes(paper, paper_formation):
    """Between nodes the plan's motion, from its node states alone, agrees with the thrust
    pushed through the nonlinear dynamics on the plant's 0.1 s grid."""
    plan = Planner(paper).plan()
    fine = fine_times(plan.t, 0.1)
    r_fine = hermite_positions(plan.t, plan.x_flown, fine)
    grid = Grid.build(paper_formation, 0.1, 200 * 50, 0.0, 1)
    x_fine = push(grid, plan.x_flown[0], np.repeat(plan.a, 50, axis=0), "zoh")
    np.testing.assert_allclose(r_fine, x_fine[:, :3], rtol=0, atol=1e-5)


# -- the joint plan ------------------------------------------------------------------------------
def _pushed_separation(fp, keep_out, chief) -> Separation:
    """The plans' thrust pushed on the plant's 0.1 s grid through the nonlinear dynamics (no
    interpolation), and their separation there."""
    positions = []
    for p in fp.plans:
        formation = p.scenario and Planner(p.scenario).formation
        grid = Grid.build(formation, 0.1, 200 * 50, 0.0, 1)
        positions.append(push(grid, p.x_flown[0], np.repeat(p.a, 50, axis=0), "zoh")[:, :3])
    return check_separation(np.arange(len(positions[0])) * 0.1, positions, keep_out, chief)


def test_the_shipped_formation_needs_its_keep_out_and_the_joint_plan_keeps_it(formation4):
    fp = plan_formation(formation4)
    s = fp.summary
    # planned alone, two pairs pass well inside the keep-out
    alone = fp.independent_separation
    assert alone.min_pair_m < 0.5 * KEEP_OUT and len(alone.conflicts) >= 2
    assert fp.status == "optimal" and not fp.conflicts
    # the joint plans, pushed on the plant's grid: apart at every step, each in its box
    pushed = _pushed_separation(fp, KEEP_OUT, KEEP_OUT)
    assert pushed.min_pair_m >= KEEP_OUT and pushed.min_chief_m >= KEEP_OUT
    assert pushed.min_pair_m == pytest.approx(fp.separation.min_pair_m, abs=1e-4)
    for p in fp.plans:
        assert all(p.summary["in_box"])
    # keeping apart costs fuel, and the summary says how much
    assert s["delta_v_mps"] > s["independent_delta_v_mps"]
    assert s["safety_delta_v_mps"] == pytest.approx(s["delta_v_mps"] - s["independent_delta_v_mps"])


@pytest.mark.parametrize("seed", range(20))
def test_random_clusters_keep_apart_or_say_which_pair(seed):
    """20 seeded clusters of 3-5 deputies (the last five drawn with no spacing, so that some
    start or end closer than the keep-out): every plan called optimal keeps the keep-out on
    the plant's grid, pushed independently; every other names the pairs."""
    spacing = 1.2 if seed < 15 else 0.0
    scn = random_cluster(seed, KEEP_OUT, spacing)
    fp = plan_formation(scn)
    assert fp.status in ("optimal", "not_separable")
    if fp.feasible:
        pushed = _pushed_separation(fp, KEEP_OUT, KEEP_OUT)
        assert pushed.min_pair_m >= KEEP_OUT and pushed.min_chief_m >= KEEP_OUT
        assert all(all(p.summary["in_box"]) for p in fp.plans)
    else:
        assert fp.conflicts
        for c in fp.conflicts:
            assert c.describe(scn.deputy_names) in fp.message
            assert c.distance_m < c.required_m


def test_the_random_family_exercises_the_keep_out():
    """Of the first 15 clusters, most have plans alone that come too close (so the keep-out is
    exercised) and all are separated; of the last five, some cannot be (both branches of the
    randomized test run)."""
    crossing = 0
    for seed in range(15):
        fp = plan_formation(random_cluster(seed, KEEP_OUT))
        crossing += bool(fp.independent_separation.conflicts)
        assert fp.feasible
    assert crossing >= 8
    refused = sum(
        not plan_formation(random_cluster(s, KEEP_OUT, 0.0)).feasible for s in range(15, 20)
    )
    assert 1 <= refused < 5


def test_deputies_released_too_close_are_reported_not_separable(paper, capsys):
    raw = _as_formation(paper, [{"name": "a"}, {"name": "b", "r0_m": [-650.0, 118.0, -75.0]}])
    fp = plan_formation(load_scenario(raw))
    assert fp.status == "not_separable"
    assert "a and b" in fp.message and fp.conflicts[0].t_s == 0.0
    path = json.dumps(raw)
    status = main(["plan", _write(path), "--json", "--out", _tmp()])
    out, err = capsys.readouterr()
    assert status == 3
    assert err.count("\n") == 1 and "not separable" in err and "a and b" in err
    assert json.loads(out)["status"] == "not_separable"


def test_a_deputy_with_no_plan_alone_makes_the_formation_infeasible(formation4, capsys):
    """At N = 130 (650 s) some deputy of formation4 has no plan even alone: the joint plan
    says which, with the single-deputy diagnosis, and the closed loop is refused (exit 3)."""
    short = formation4.with_overrides({"guidance.N": 130})
    fp = plan_formation(short)
    assert fp.status == "infeasible" and "no plan even alone for d" in fp.message
    assert "shortest feasible horizon" in fp.message
    with pytest.raises(FormationInfeasible):
        simulate_formation(short)
    status = main(["plan", "formation4", "--set", "guidance.N=130", "--out", _tmp()])
    _, err = capsys.readouterr()
    assert status == 3 and err.count("\n") == 1 and "infeasible" in err


def test_a_deputy_that_cannot_go_round_the_chief_is_reported_not_separable(paper, paper_formation):
    """A deputy whose way to its slot passes 56 m from the chief, asked to keep 145 m (its
    start and slot are 150 m out, so only the program can tell): not separable, and the
    message names the chief, where and how close."""
    from formfly.constants import MU_EARTH
    from formfly.core.orbit import rv_to_elements, true_to_mean

    r, v = paper_formation.rm_to_eci(0.0, np.array([0.0, 150.0, 0.0]), np.zeros(3))
    a, e, i, raan, argp, nu = rv_to_elements(MU_EARTH, r, v)
    target = {"a_km": float(a) / 1e3, "e": float(e), "i_deg": float(np.degrees(i)),
              "raan_deg": float(np.degrees(raan)), "argp_deg": float(np.degrees(argp)),
              "mean_anomaly_deg": float(np.degrees(true_to_mean(nu, e))) % 360.0}  # fmt: skip
    raw = _as_formation(paper, [{"name": "solo", "r0_m": [0.0, -150.0, 0.0],
                                 "v0_mps": [0.0, 0.0, 0.0]}],
                        {"chief_keep_out_m": 145.0})  # fmt: skip
    raw["deputies"][0]["target"] = target
    fp = plan_formation(load_scenario(raw))
    assert fp.independent_separation.min_chief_m < 60.0  # (alone it passes close)
    assert fp.status == "not_separable" and "the chief" in fp.message
    (c,) = fp.conflicts
    assert c.j == CHIEF and c.distance_m < 60.0 < c.required_m
    # with room to go round (130 m) it is separated, and pays for it
    raw["formation"]["chief_keep_out_m"] = 130.0
    fp = plan_formation(load_scenario(raw))
    assert fp.feasible and fp.separation.min_chief_m >= 130.0
    assert fp.summary["delta_v_mps"] > 1.5 * fp.summary["independent_delta_v_mps"]


def _tmp():
    import tempfile

    return tempfile.mkdtemp()


def _write(raw_json: str) -> str:
    import tomli_w

    path = f"{_tmp()}/formation.toml"
    with open(path, "wb") as fh:
        tomli_w.dump(json.loads(raw_json), fh)
    return path


# -- the closed loop -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """``formfly run formation4`` through the CLI: (exit status, summary, out folder)."""
    out = tmp_path_factory.mktemp("formation4")
    status = main(["run", "formation4", "--json", "--out", str(out)])
    return status, json.loads((out / "summary.json").read_text()), out


@pytest.mark.xdist_group("formation_flown")  # (its module fixture once, in one worker)
def test_the_shipped_formation_lands_every_deputy_kept_apart(flown):
    status, s, _ = flown
    assert status == 0
    assert s["landed"] and s["keep_out_kept"] and s["notes"][0].startswith("landed")
    assert [d["name"] for d in s["deputies"]] == ["d1", "d2", "d3", "d4"]
    for d in s["deputies"]:
        assert d["landed"] and all(d["in_box"]) and d["delta_v_mps"] > 0
        assert d["min_separation_m"] >= KEEP_OUT
    assert s["min_separation_m"] >= KEEP_OUT and s["min_chief_separation_m"] >= KEEP_OUT
    assert s["plan"]["independent_min_separation_m"] < KEEP_OUT  # (alone they would collide)


@pytest.mark.xdist_group("formation_flown")  # (its module fixture once, in one worker)
def test_the_formation_files_carry_the_deputy_column(flown):
    """trajectory.csv and plan.csv have a deputy column first; the separation recomputed from
    trajectory.csv's own positions, at every attitude step, keeps the keep-out and is the
    summary's."""
    _, s, out = flown
    with open(out / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header, rows = rows[0], rows[1:]
    assert header[0] == "deputy" and header[1] == "t_s"
    ix = [header.index(c) for c in ("x_m", "y_m", "z_m")]
    names = sorted({r[0] for r in rows})
    assert names == ["d1", "d2", "d3", "d4"]
    pos = {n: np.array([[float(r[i]) for i in ix] for r in rows if r[0] == n]) for n in names}
    least = min(
        np.linalg.norm(pos[a] - pos[b], axis=1).min()
        for i, a in enumerate(names) for b in names[i + 1 :]
    )  # fmt: skip
    assert least >= KEEP_OUT
    assert least == pytest.approx(s["min_separation_m"], abs=0.05)
    with open(out / "plan.csv", newline="") as fh:
        plan_rows = list(csv.reader(fh))
    assert plan_rows[0][:2] == ["deputy", "t_s"] and len(plan_rows) == 1 + 4 * 201
    for name in ("formation_trajectories_3d", "formation_separation", "d1_fig04_position_error"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    assert "formation_separation.png" in (out / "report.html").read_text()


def test_a_flight_that_breaks_the_keep_out_says_so_first_and_exits_6(capsys):
    """Flown open loop (the joint plans, no re-plan), formation4's deputies drift off their
    plans and two come within 14 m: the run's first line and its exit status say so."""
    out = _tmp()
    status = main(["run", "formation4", "--set", 'guidance.mode="open-loop"', "--out", out])
    text, _ = capsys.readouterr()
    assert status == 6
    assert text.splitlines()[0].startswith("KEEP-OUT VIOLATED")
    s = json.loads(open(f"{out}/summary.json").read())
    assert not s["keep_out_kept"] and s["min_separation_m"] < KEEP_OUT and s["conflicts"]
    worst = min(d["min_separation_m"] for d in s["deputies"])
    assert worst == pytest.approx(s["min_separation_m"])


def test_a_keep_out_violation_is_the_verdicts_first_word():
    s = {"keep_out_kept": False, "landed": True, "deputies": [{"name": "a", "landed": True}]}
    sep = Separation(np.zeros(1), np.zeros(1), np.zeros(1), [Conflict(0, 1, 10.0, 12.0, 20.0)])
    assert _verdict(s, ["a", "b"], sep).startswith("KEEP-OUT VIOLATED")


def test_the_closed_loop_refuses_a_formation_it_cannot_separate(paper):
    raw = _as_formation(paper, [{"name": "a"}, {"name": "b", "r0_m": [-650.0, 118.0, -75.0]}])
    with pytest.raises(FormationInfeasible) as err:
        simulate_formation(load_scenario(raw))
    assert err.value.plan.status == "not_separable"


def test_campaigns_take_one_deputy(capsys):
    status = main(["montecarlo", "formation4", "--runs", "2"])
    _, err = capsys.readouterr()
    assert status == 2 and err.count("\n") == 1 and "deputies" in err


def test_describe_gives_every_deputys_slot(capsys, formation4):
    status = main(["describe", "formation4", "--json"])
    out, _ = capsys.readouterr()
    assert status == 0
    s = json.loads(out)
    assert [d["name"] for d in s["deputies"]] == ["d1", "d2", "d3", "d4"]
    slots = np.array([d["desired_state_tf"][:3] for d in s["deputies"]])
    # each slot is its own target's desired state, and the slots keep the keep-out
    for i, d in enumerate(s["deputies"]):
        alone = Planner(formation4.for_deputy(i)).desired[-1]
        # (the same computation, its JSON floats round-trip: equal to assert_allclose's rtol
        # 1e-7; another target's slot is metres away)
        np.testing.assert_allclose(d["desired_state_tf"], alone, atol=1e-9)
    gaps = [np.linalg.norm(a - b) for i, a in enumerate(slots) for b in slots[i + 1 :]]
    assert min(gaps) > KEEP_OUT


def test_several_deputies_fly_on_formflys_plant_only(capsys):
    status = main(["run", "formation4", "--plant", "basilisk", "--out", _tmp()])
    _, err = capsys.readouterr()
    assert status == 2 and err.count("\n") == 1 and "simulation.plant" in err

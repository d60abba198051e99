"""``formfly study random``: the ROE conversion, the scenario generator's ranges, its shortest
horizon, the reproducing ``--set`` keys, and a small seeded slice flown through the CLI."""

import csv
import json
import math
import shlex
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import formfly
import formfly.random_study as rs
from formfly.cli import main
from formfly.constants import MU_EARTH, R_EARTH
from formfly.core.roe import elements_to_roe, roe_to_elements
from formfly.montecarlo import run_seed
from formfly.scenario import apply_overrides, load_scenario, scenario_from_dict
from formfly.studies import random_scenario, study_names

BASE = load_scenario("wu2010")
ANGLES = (2, 3, 4, 5)  # i, Ω, ω, M in an element vector [a, e, i, Ω, ω, M]


def wrap(angle):
    return np.remainder(np.asarray(angle) + np.pi, 2 * np.pi) - np.pi


ANY_ANGLE = st.floats(0.0, 2 * math.pi)


def chief_orbits(raan=ANY_ANGLE):
    """Chief elements over the generator's ranges: a, e (perigee floor), i, Ω, ω, M."""
    return st.builds(
        lambda a, e_share, i, raan, argp, m: np.array(
            [a, e_share * min(0.3, 1 - rs.PERIGEE_MIN_KM * 1e3 / a), i, raan, argp, m]
        ),
        st.floats(6.7e6, 4.2164e7),
        st.floats(0.0, 1.0),
        st.floats(math.radians(1.0), math.radians(179.0)),
        raan,
        ANY_ANGLE,
        ANY_ANGLE,
    )


roes = st.lists(st.floats(-3000.0, 3000.0), min_size=6, max_size=6).map(np.array)


# float64 angles of ~2π carry 2π·2⁻⁵² ≈ 1.4e-15 rad; times a ≤ 4.3e7 m that is 6e-8 m, so a
# round trip holds to 1e-6 m, and elements to 1e-12 (relative for a, rad for the angles)
@settings(max_examples=80)
@given(chief_orbits(), roes)
def test_roe_round_trip_over_random_chief_orbits(chief, roe_m):
    target = roe_to_elements(chief, roe_m)
    np.testing.assert_allclose(elements_to_roe(chief, target), roe_m, rtol=0, atol=1e-6)
    again = roe_to_elements(chief, elements_to_roe(chief, target))
    np.testing.assert_allclose(again[:2], target[:2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(wrap(again[[*ANGLES]] - target[[*ANGLES]]), 0, atol=1e-12)


def test_roe_of_identical_orbits_is_zero_and_delta_a_is_the_axis_ratio():
    chief = np.array([7.0e6, 0.01, 1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(elements_to_roe(chief, chief), np.zeros(6))
    target = chief.copy()
    target[0] = 7.0e6 + 35.0
    np.testing.assert_allclose(elements_to_roe(chief, target), [35.0, 0, 0, 0, 0, 0], atol=1e-9)


# Ω at least 0.05 rad from 0: brahe takes Ω_d − Ω unwrapped, so a deputy node across 0 / 2π
# from the chief's differs from ours by 2π there (|Ω_d − Ω| = |δi_y| / (a sin i) ≤ 0.026 rad
# for these ROE); it wraps δλ and δi_y to [0, 2π), so those are compared modulo 2π
@settings(max_examples=40)
@given(chief_orbits(raan=st.floats(0.05, 2 * math.pi - 0.05)), roes)
def test_roe_against_brahe(chief, roe_m):
    """brahe's quasi-nonsingular ROE are the dimensionless ones, [δa, δλ, δe_x, δe_y, δi_x, δi_y];
    they agree to 1e-9 of the ROE's size (both are the same closed-form map in float64)."""
    bh = pytest.importorskip("brahe")
    target = roe_to_elements(chief, roe_m)
    theirs = np.asarray(bh.state_oe_to_roe(chief, target, bh.AngleFormat.RADIANS))
    ours = elements_to_roe(chief, target) / chief[0]
    scale = max(float(np.linalg.norm(ours)), 1e-12)
    diff = theirs - ours
    diff[[1, 4, 5]] = wrap(diff[[1, 4, 5]])
    assert np.max(np.abs(diff)) <= 1e-9 * scale
    back = np.asarray(bh.state_roe_to_oe(chief, roe_m / chief[0], bh.AngleFormat.RADIANS))
    assert abs(back[0] - target[0]) <= 1e-9 * target[0]
    assert abs(back[1] - target[1]) <= 1e-9 * max(target[1], 1e-12) + 1e-15
    # angles: relative to the ROE's angular size (δ/a), a few 1e-4 rad here
    assert np.max(np.abs(wrap(back[[*ANGLES]] - target[[*ANGLES]]))) <= 1e-9 * scale + 1e-15


def draw(seed, run=0, **kw):
    return rs.draw_random_scenario(np.random.default_rng(run_seed(seed, run)), BASE, **kw)


def flown(d):
    return scenario_from_dict(apply_overrides(BASE.raw, d.keys))


@settings(max_examples=8)
@given(st.integers(0, 2**31 - 1))
def test_drawn_keys_inside_the_documented_ranges(seed):
    # (the keys' ranges: the relaxation's horizon, the same keys, without the flyable search)
    d = draw(seed, horizon="relaxed")
    k = d.keys
    assert list(k) == list(rs.KEYS)
    scn = flown(d)  # validates: every key of the scenario's own bounds
    lo, hi = rs.A_KM
    assert lo <= k["chief.a_km"] <= hi
    assert 0.0 <= k["chief.e"] <= rs.E_MAX
    assert k["chief.a_km"] * (1 - k["chief.e"]) >= rs.PERIGEE_MIN_KM * (1 - 1e-12)
    assert rs.I_DEG[0] <= k["chief.i_deg"] <= rs.I_DEG[1]
    for key in ("raan_deg", "argp_deg", "mean_anomaly_deg"):
        assert 0.0 <= k[f"chief.{key}"] < 360.0 and 0.0 <= k[f"target.{key}"] < 360.0
    assert k["target.a_km"] == pytest.approx(k["chief.a_km"], rel=1e-15)  # δa = 0
    assert d.roe_m[0] == 0.0
    assert rs.RELATIVE_SIZE_M[0] <= d.relative_size_m <= rs.RELATIVE_SIZE_M[1]
    assert d.cross_track_m >= rs.CROSS_TRACK_MIN * d.relative_size_m
    assert rs.R0_M[0] * (1 - 1e-12) <= np.linalg.norm(k["deputy.r0_m"]) <= rs.R0_M[1] * (1 + 1e-12)
    assert np.linalg.norm(k["deputy.v0_mps"]) <= rs.V0_MAX_MPS
    assert rs.A_MAX_MPS2[0] <= k["guidance.a_max_mps2"] <= rs.A_MAX_MPS2[1]
    assert rs.OMEGA_MAX_DEG_S[0] <= k["guidance.omega_max_deg_s"] <= rs.OMEGA_MAX_DEG_S[1]
    ts = k["guidance.Ts_s"]
    assert rs.TS_S[0] <= ts <= rs.TS_S[1] and (ts / k["attitude.T_s"]).is_integer()
    assert rs.MASS_KG[0] <= k["deputy.mass_kg"] <= rs.MASS_KG[1]
    ix, iy, iz = k["deputy.inertia_kgm2"]
    assert ix + iy > iz and iy + iz > ix and ix + iz > iy
    # a uniform-density box: the product of its edges (from the moments) ∝ mass, with the
    # paper's deputy's density (exact algebra: 1e-9 covers the float rounding)
    m = k["deputy.mass_kg"]

    def volume(moments, mass):
        a2, b2, c2 = (6 / mass) * np.array(
            [moments[1] + moments[2] - moments[0], moments[0] + moments[2] - moments[1],
             moments[0] + moments[1] - moments[2]]
        )  # fmt: skip
        return math.sqrt(a2 * b2 * c2)

    paper = volume(rs.PAPER_INERTIA_KGM2, rs.PAPER_MASS_KG) / rs.PAPER_MASS_KG
    assert volume((ix, iy, iz), m) / m == pytest.approx(paper, rel=1e-9)
    assert np.linalg.norm(k["deputy.q0"]) == pytest.approx(1.0, abs=1e-12)
    assert k["deputy.q0"][3] >= 0.0
    assert math.degrees(np.linalg.norm(k["deputy.w0_radps"])) <= rs.W0_MAX_DEG_S
    assert rs.BOX_POSITION_M[0] <= k["guidance.box_position_m"] <= rs.BOX_POSITION_M[1]
    assert rs.BOX_VELOCITY_MPS[0] <= k["guidance.box_velocity_mps"] <= rs.BOX_VELOCITY_MPS[1]
    f_lo, f_hi = rs.HORIZON_FACTOR
    assert f_lo <= d.horizon_factor <= f_hi
    assert k["guidance.N"] == math.ceil(d.horizon_factor * d.n_min) <= rs.N_MAX
    assert d.n_min >= rs.N_MIN_FLOOR
    assert scn.guidance.N == k["guidance.N"]


def test_the_generator_is_deterministic_in_its_rng():
    # (the flyable horizon's determinism: the slice's rows drawn again, below)
    a = random_scenario(np.random.default_rng(run_seed(3, 1)), horizon="relaxed")
    b = random_scenario(np.random.default_rng(run_seed(3, 1)), horizon="relaxed")
    c = random_scenario(np.random.default_rng(run_seed(3, 2)), horizon="relaxed")
    assert a == b and a != c
    with pytest.raises(ValueError, match="horizon must be one of"):
        random_scenario(np.random.default_rng(0), horizon="longest")


@pytest.mark.parametrize("seed", [0, 5])
def test_target_relative_orbit_propagated_is_bounded_and_in_range(seed):
    """The target's motion relative to the chief, integrated (DOP853 on the nonlinear relative
    equations, not the generator's Kepler differencing) over one chief period from its initial
    relative state: its size and cross-track share in the drawn ranges, and closed (δa = 0)."""
    d = draw(seed, horizon="relaxed")
    scn = flown(d)
    formation = formfly.Formation.from_scenario(scn)
    period = 2 * math.pi * math.sqrt(scn.chief.a_m**3 / MU_EARTH)
    t = np.linspace(0.0, period, 4001)
    x0 = np.concatenate(formation.desired_state(0.0))
    x = formfly.propagate_relative(formation, x0, t)
    size = float(np.max(np.linalg.norm(x[:, :3], axis=1)))
    # the generator samples 1440 points an orbit: a smooth maximum sampled at spacing h (rad of
    # the fastest phase, ≤ 3 × 2π/1440 at e = 0.3's perigee) is low by ≤ h²/8 ≈ 2e-5 relative
    assert rs.RELATIVE_SIZE_M[0] * (1 - 1e-4) <= size <= rs.RELATIVE_SIZE_M[1] * (1 + 1e-4)
    assert size == pytest.approx(d.relative_size_m, rel=1e-4)
    assert np.max(np.abs(x[:, 2])) >= rs.CROSS_TRACK_MIN * size * (1 - 1e-4)
    # same period (δa = 0): the relative orbit closes; DOP853 at rtol 1e-12 over ~1e4 s keeps
    # a km-class state to far under a millimetre
    assert np.max(np.abs(x[-1, :3] - x[0, :3])) < 1e-3


def test_shortest_horizon_is_the_shortest():
    d = draw(11)
    scn = flown(d)
    n = d.n_min_relaxed
    assert rs.feasible(scn, n)
    assert not rs.feasible(scn, n - 1)
    # the search from either side finds it (from far below, and from above it)
    assert rs.shortest_horizon(scn, rs.N_MAX, n_start=2) == n
    assert rs.shortest_horizon(scn, rs.N_MAX, n_start=3 * n) == n
    assert rs.shortest_horizon(scn, n - 1) is None
    # the drawn N_min: the shortest the body can fly, from the relaxation's up
    assert d.n_min >= n and rs.flyable(scn, d.n_min)
    assert d.n_min == n or not rs.flyable(scn, d.n_min - 1)
    assert rs.shortest_flyable_horizon(scn, rs.N_MAX, n) == d.n_min
    assert rs.shortest_flyable_horizon(scn, d.n_min - 1, n) is None


def _worst_turn_excess(scn, plan, d0):
    """The largest excess, rad, of a turn the body must fly for ``plan`` over ω_max times the
    time it has, measured in ECI apart from the planner's turn frame: the chief's own RM
    matrices at the middles of the intervals (where the pointing holds a zero-order-hold node),
    from the initial axis at t = 0 to the first burn, then from each burn to the next."""
    g = scn.guidance
    chief = flown_formation(scn).chief_state
    C = chief(plan.t[:-1] + 0.5 * g.Ts_s).rm_matrix
    a = np.einsum("kji,kj->ki", C, plan.a)
    prev, t_prev, worst = chief(np.array([0.0])).rm_matrix[0].T @ d0, 0.0, -math.inf
    for k in np.flatnonzero(np.linalg.norm(plan.a, axis=1) > 1e-3 * g.a_max_mps2):
        u = a[k] / np.linalg.norm(a[k])
        angle = math.atan2(np.linalg.norm(np.cross(prev, u)), float(prev @ u))
        t = (k + 0.5) * g.Ts_s
        worst = max(worst, angle - g.omega_max_rad_s * (t - t_prev))
        prev, t_prev = u, t
    return worst


def flown_formation(scn):
    from formfly.geometry import Formation

    return Formation.from_scenario(scn)


def test_the_flyable_horizon_has_a_plan_the_body_turns_through_and_the_relaxations_has_not():
    """Run 0 of seed 11 (ω_max = 1.6°/s, Ts = 19.5 s): at the drawn N_min the paper's
    relaxation has a plan, but one whose chain of turns, measured in ECI, runs over ω_max by
    degrees (it bounds a turn through σ, not |a|); the exact formulation planned from it turns
    within ω_max Ts of every burn before, to the program's narrowest cone (0.5°, the tolerance
    the count grants), and N_min − 1 has no plan of either kind."""
    from formfly.core.attitude import body_minus_x_axis
    from formfly.guidance.planner import Planner, PlanOptions
    from formfly.guidance.program import MIN_CONE

    d = draw(11)
    scn = flown(d).with_overrides({"guidance.N": d.n_min})
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    d0 = body_minus_x_axis(scn.deputy.q0)
    quiet = {"diagnose": False, "suggest_horizon": False}
    relaxed = Planner(scn, respect_initial_attitude=True, hold="zoh", options=PlanOptions(**quiet))
    plan = relaxed.plan(x0, d0)
    assert plan.a is not None
    assert _worst_turn_excess(scn, plan, d0) > math.radians(5.0)
    exact = Planner(scn, formulation="exact", respect_initial_attitude=True, hold="zoh",
                    options=PlanOptions(**quiet, exact_any_solver=True))  # fmt: skip
    flyable = exact.plan(x0, d0, reference=plan.a)
    assert flyable.a is not None
    assert _worst_turn_excess(scn, flyable, d0) <= MIN_CONE
    assert not rs.flyable(flown(d), d.n_min - 1)


def test_the_set_keys_reproduce_the_scenario():
    d = draw(2, horizon="relaxed")
    text = rs.set_arguments(d.keys)
    args = shlex.split(text)
    assert args[::2] == ["--set"] * len(d.keys)
    again = load_scenario("wu2010", args[1::2])
    assert again.raw == apply_overrides(BASE.raw, d.keys)
    command = shlex.split(rs.run_command("wu2010", text))
    assert command[:3] == ["formfly", "run", "wu2010"] and command[3:] == args


def test_user_overrides_apply_on_top_and_take_part_in_the_search():
    user = {"guidance.a_max_mps2": 0.004, "deputy.isp_s": 300.0}
    d = draw(4, overrides=user)
    scn = scenario_from_dict(apply_overrides(BASE.raw, {**d.keys, **user}))
    assert scn.guidance.a_max_mps2 == 0.004
    n = d.n_min_relaxed
    assert rs.feasible(scn, n) and not rs.feasible(scn, n - 1)
    assert rs.flyable(scn, d.n_min) and (d.n_min == n or not rs.flyable(scn, d.n_min - 1))


def fake_result(landed, scale=None, limit=1.0):
    """What the study reads of a run: its summary (errors zero: only the class is under test),
    with the navigation's limit ``limit``."""
    summary = {
        "navigation_limited_hit_probability": limit,
        "terminal_position_error_m": [0.0, 0.0, 0.0],
        "terminal_velocity_error_mps": [0.0, 0.0, 0.0],
        "in_box": [landed] * 6,
        "landed": landed,
        "notes": ["fake"],
        "delta_v_mps": 1.0,
    }
    if scale is not None:
        summary["margin_scale"] = scale
    return types.SimpleNamespace(summary=summary)


def test_classes_exit_status_and_the_campaign_goes_on(tmp_path, monkeypatch, capsys):
    """Each outcome of a flight is a class (a fake ``simulate`` and horizon search: the
    classification, not the loop, is under test); an exception in one row does not stop the
    others."""
    import formfly.simulation as sim

    outcomes = {
        0: RuntimeError("solver blew up"),
        1: sim.InfeasiblePlan(
            types.SimpleNamespace(status="infeasible", message="no plan here", summary={})
        ),
        2: fake_result(True, 0.5),
        3: fake_result(True),
    }
    calls = []

    def fake_simulate(scn, **kw):
        run = int(scn.name.rsplit("-", 1)[1])
        calls.append(run)
        outcome = outcomes[run]
        if isinstance(outcome, BaseException):
            raise outcome
        return outcome

    monkeypatch.setattr(sim, "simulate", fake_simulate)
    # (nor the horizon search: the relaxation's N_min is taken as flyable)
    monkeypatch.setattr(rs, "shortest_flyable_horizon", lambda scn, n_cap, n_from, c=None: n_from)
    out = tmp_path / "fake"
    argv = ["study", "random", "--runs", "4", "--seed", "7", "--workers", "1", "--out", str(out)]
    status = main(argv)
    stdout = capsys.readouterr().out
    assert sorted(calls) == [0, 1, 2, 3]
    rows = {int(r["run"]): r for r in csv.DictReader(open(out / "results.csv"))}
    assert [rows[i]["class"] for i in range(4)] == [
        "failed", "refused", "landed_reduced_margins", "landed"
    ]  # fmt: skip
    assert "solver blew up" in rows[0]["message"] and "no plan here" in rows[1]["message"]
    assert status == 5  # none missed, one failed: as robustness
    first = stdout.splitlines()[0]
    assert "1 landed, 1 landed_reduced_margins, 1 refused, 0 missed, 1 failed" in first
    assert "landed 2 of 2 flown (100.0 %)" in first
    # each row not landed is listed with its reproducing command
    assert stdout.count("formfly run wu2010 --set") == 2
    # a miss makes it 4; the same folder is another campaign, so a new one. The miss says what
    # its sensor allowed, and the summary has the mean limit over the flown runs
    outcomes[3] = fake_result(False, limit=0.9)
    status = main([*argv[:-1], str(tmp_path / "fake2")])
    assert status == 4
    stdout = capsys.readouterr().out
    summary = json.loads((tmp_path / "fake2" / "summary.json").read_text())
    assert summary["navigation_limited_hit_rate"] == pytest.approx(0.95, rel=1e-12)  # (1 + 0.9)/2
    assert "navigation limit 95.0 %" in stdout.splitlines()[0]
    assert "(navigation limit 90.0 %)" in stdout


@pytest.fixture(scope="module")
def slice_run(tmp_path_factory):
    """Four scenarios of seed 1 flown through the CLI, on two workers, a user key on top."""
    out = tmp_path_factory.mktemp("random") / "s1"
    argv = ["study", "random", "--runs", "4", "--seed", "1", "--workers", "2", "--out", str(out),
            "--set", "deputy.isp_s=300.0", "--set", "guidance.box_velocity_mps=0.002"]  # fmt: skip
    status = main(argv)
    return argv, out, status


@pytest.mark.xdist_group("random_slice")  # (its module fixture once, in one worker)
def test_slice_results_columns_and_counts(slice_run, capsys):
    _, out, status = slice_run
    with open(out / "results.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        header, rows = reader.fieldnames, list(reader)
    assert header == ["run", "seed", "point", *rs.ROW_KEYS]
    assert [int(r["run"]) for r in rows] == list(range(4))
    assert [int(r["seed"]) for r in rows] == [run_seed(1, j) for j in range(4)]
    summary = json.loads((out / "summary.json").read_text())
    counts = summary["counts"]
    assert sum(counts.values()) == len(rows) == 4
    assert all(r["class"] in rs.CLASSES for r in rows)
    assert counts == {c: sum(r["class"] == c for r in rows) for c in rs.CLASSES}
    expected = 4 if counts["missed"] else 5 if counts["failed"] else 0
    assert status == expected
    assert (out / "study_random.png").stat().st_size > 0
    for r in rows:
        if r["class"] == "failed" and not r["set_keys"]:
            continue  # the draw itself failed
        assert float(r["guidance.box_velocity_mps"]) == 0.002  # the user's key won
        assert "--set deputy.isp_s=300.0" in r["set_keys"]
        n, n_min = int(r["N"]), int(r["N_min"])
        assert 1.1 * n_min <= n <= rs.N_MAX and n == math.ceil(float(r["horizon_factor"]) * n_min)
        if r["class"] in rs.FLOWN:
            pos = max(abs(float(r[f"terminal_position_error_m_{i}"])) for i in range(3))
            assert float(r["terminal_position_error_boxes"]) == pytest.approx(
                pos / float(r["guidance.box_position_m"]), rel=1e-12
            )
            assert (r["landed"] == "True") == (r["class"] != "missed")


@pytest.mark.xdist_group("random_slice")  # (its module fixture once, in one worker)
def test_slice_rows_reproduce_from_their_set_keys(slice_run):
    """Every row's set_keys give the scenario it flew: drawn again from (seed, run), with the
    user's keys on top."""
    _, out, _ = slice_run
    user = {"deputy.isp_s": 300.0, "guidance.box_velocity_mps": 0.002}
    rows = list(csv.DictReader(open(out / "results.csv", newline="")))
    # (the two drawn fastest: every draw searches the flyable horizon again)
    for r in sorted(rows, key=lambda r: float(r["draw_time_s"]))[:2]:
        args = shlex.split(r["set_keys"])[1::2]
        d = rs.draw_random_scenario(
            np.random.default_rng(int(r["seed"])), BASE, user, name=f"random-1-{r['run']}"
        )
        assert load_scenario("wu2010", args).raw == apply_overrides(BASE.raw, {**d.keys, **user})
        assert int(r["N_min"]) == d.n_min and int(r["N_min_relaxed"]) == d.n_min_relaxed


@pytest.mark.xdist_group("random_slice")  # (its module fixture once, in one worker)
def test_slice_resumes_without_flying_again(slice_run, capsys):
    argv, out, status = slice_run
    before = (out / "results.csv").read_text()
    assert main(argv) == status
    stdout = capsys.readouterr().out
    assert "resumed: 4 of 4" in stdout
    assert (out / "results.csv").read_text() == before


def test_random_is_a_study_and_takes_no_grid(capsys):
    assert "random" in study_names()
    assert main(["study", "random", "--grid", "guidance.N=[1]", "--runs", "1"]) == 2
    assert main(["study", "amax", "--runs", "3"]) == 2
    assert "only study random" in capsys.readouterr().err


def test_chief_perigee_floor_is_300_km():
    assert rs.PERIGEE_MIN_KM == pytest.approx(R_EARTH / 1e3 + 300.0)

"""Pointing, the sliding-mode tracker and the closed loop (docs/guide.md, "The closed loop")."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formfly import Formation, load_scenario
from formfly.attitude import PointingSchedule, SlidingModeController, align_minus_x
from formfly.attitude.pointing import TargetState
from formfly.cli import main
from formfly.core.attitude import attitude_matrix, body_minus_x_axis, xi_matrix
from formfly.core.compiled import rk4_coupled_compiled
from formfly.simulation import TRAJECTORY_COLUMNS, rk4_coupled, simulate

unit = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1)
quat = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1)


@given(quat, unit)
def test_target_points_minus_x_along_command_by_the_smallest_rotation(q_prev, d):
    q_prev = np.array(q_prev) / np.linalg.norm(q_prev)
    d = np.array(d) / np.linalg.norm(d)
    q = align_minus_x(q_prev, d)
    assert np.allclose(body_minus_x_axis(q), d, atol=1e-9)  # (unit vectors: a few eps)
    # the slew is the smallest rotation: its angle equals the angle between the two −x axes
    slew = attitude_matrix(q) @ attitude_matrix(q_prev).T
    angle = math.acos(np.clip((np.trace(slew) - 1) / 2, -1, 1))
    between = math.acos(np.clip(body_minus_x_axis(q_prev) @ d, -1, 1))
    # (acos near 0 or π turns a few eps in its argument into √(2 · few eps) ≈ 3e-8 rad; a
    # rotation that is not the smallest one is off by O(1))
    assert angle == pytest.approx(between, abs=1e-6)


@pytest.fixture(scope="module")
def paper_schedule(paper, paper_formation):
    from formfly.guidance import plan

    p = plan(paper)
    return PointingSchedule(
        p.t,
        p.a,
        p.hold,
        1e-3 * 0.002,
        paper.deputy.q0,
        0.0,
        paper_formation.chief,
        0.8 * paper.guidance.omega_max_rad_s,
    )


def test_target_rate_matches_finite_difference(paper_formation, paper_schedule):
    """ω_e and ω̇_e are the derivatives of q̄_e(t), the RM frame's rotation included."""
    chief = paper_formation.chief
    z = np.array([0.0, 0.0, 1.0])
    h = 1e-3
    for t in np.linspace(0.7, 997.0, 53):
        tgt = paper_schedule.at(t)
        qp, qm = paper_schedule.at(t + h).q, paper_schedule.at(t - h).q
        q_dot = (qp - qm) / (2 * h)
        # q̄̇ = ½ Ξ(q̄)(ω_e − M ẑ ω_o)  ⇒  ω_e = 2 Ξᵀ q̄̇ + M ẑ ω_o
        w_fd = 2 * xi_matrix(tgt.q).T @ q_dot + attitude_matrix(tgt.q) @ z * chief.radial(t)[1]
        # (a central difference at h = 1 ms: rounding eps/h ≈ 2e-13, truncation h² ω‴/6, and
        # np.allclose's default rtol 1e-5 of ω; a missing frame rate ω_o is 1e-3 rad/s off)
        assert np.allclose(w_fd, tgt.omega, atol=1e-8), t
        wd_fd = (paper_schedule.at(t + h).omega - paper_schedule.at(t - h).omega) / (2 * h)
        assert np.allclose(wd_fd, tgt.omega_dot, atol=1e-7), t
    # (the limit holds by construction: rounding only, a few eps)
    assert paper_schedule.max_slew_rate() <= 0.8 * math.radians(0.8) * (1 + 1e-9)


@pytest.mark.parametrize("rate_limit", [False, True])
def test_controller_brings_a_90_degree_error_to_a_tenth_of_a_degree(
    paper, paper_formation, rate_limit
):
    """A target fixed in the turning RM frame, 90° away. With the paper's gains the body turns
    at k|δq| ≈ 2.4°/s on the sliding surface, over ω_max; the rate limit keeps it under."""
    chief = paper_formation.chief
    J = paper.deputy.inertia_kgm2
    omega_max = math.radians(0.8)
    ctrl = SlidingModeController(
        0.06, 0.02 * np.eye(3), np.full(3, 0.008), J, omega_max=omega_max if rate_limit else None
    )
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    qe = np.r_[
        np.array([1.0, 1.0, 0.0]) / math.sqrt(2) * math.sin(math.pi / 4), math.cos(math.pi / 4)
    ]
    z = np.array([0.0, 0.0, 1.0])
    X = np.r_[np.zeros(6), q0, attitude_matrix(q0) @ z * chief.radial(0.0)[1]].tolist()
    T = 0.5
    w_peak = 0.0
    for j in range(int(500 / T)):
        t = j * T
        _, w_o, wd_o = chief.radial(t)
        M = attitude_matrix(qe)
        target = TargetState(qe, M @ z * w_o, M @ z * wd_o, body_minus_x_axis(qe), np.zeros(3))
        out = ctrl(np.array(X[6:10]), np.array(X[10:13]), target, w_o)
        if j == 0:
            # (a quaternion built from sin and cos of π/4: a few eps of 90°)
            assert math.degrees(out.error_angle) == pytest.approx(90.0, abs=1e-6)
        rows = paper_formation.frame_table(t + T / 10 * np.arange(11)).array
        X, peak = rk4_coupled(
            X, 0.0, out.torque.tolist(), rows, T / 5, 5, 200.0, J.tolist(),
            np.linalg.inv(J).tolist(),
        )  # fmt: skip
        w_peak = max(w_peak, peak)
    assert math.degrees(out.error_angle) < 0.1
    assert np.all(np.abs(out.s) <= 0.008)
    if rate_limit:
        assert w_peak <= omega_max
    else:
        assert w_peak > 2.0 * omega_max


def test_torque_free_plant_conserves_momentum(paper, paper_formation):
    """The closed loop's fixed-step RK4 plant, torque- and thrust-free, for 1000 s."""
    J = paper.deputy.inertia_kgm2
    X = np.r_[paper.deputy.r0_m, paper.deputy.v0_mps, paper.deputy.q0, 0.02, -0.03, 0.05].tolist()

    def momentum(t, X):
        C = paper_formation.chief_state(t).rm_matrix
        return C.T @ attitude_matrix(np.array(X[6:10])).T @ J @ np.array(X[10:13])

    H0, E0 = momentum(0.0, X), 0.5 * np.array(X[10:]) @ J @ np.array(X[10:])
    for j in range(2000):
        rows = paper_formation.frame_table(j * 0.5 + 0.05 * np.arange(11)).array
        X, _ = rk4_coupled_compiled(
            X, 0.0, [0.0, 0.0, 0.0], rows, 0.1, 5, 200.0, J.tolist(), np.linalg.inv(J).tolist()
        )
    H, E = momentum(1000.0, X), 0.5 * np.array(X[10:]) @ J @ np.array(X[10:])
    # RK4's local error (|ω| h)⁵ / 120 ≈ 8e-14 at |ω| h = 6e-3 rad, 8e-10 over 10 000 steps
    # (measured 7e-12 for H, 2e-14 for E); a first-order error would be (|ω| h)² = 4e-5 a step
    assert np.linalg.norm(H - H0) < 1e-9 * np.linalg.norm(H0)
    assert abs(E - E0) < 1e-9 * E0


def test_halving_the_step_moves_the_terminal_state_less_than_a_millimetre(paper):
    coarse = simulate(paper, mode="open-loop", step_s=0.1)
    fine = simulate(paper, mode="open-loop", step_s=0.05)
    dr = coarse.trajectory[-1, 1:4] - fine.trajectory[-1, 1:4]
    dv = coarse.trajectory[-1, 4:7] - fine.trajectory[-1, 4:7]
    assert np.max(np.abs(dr)) < 1e-3
    assert np.max(np.abs(dv)) < 1e-6
    assert "0.1 s" in coarse.summary["integrator"]


@pytest.fixture(scope="module")
def mpc_run(paper):
    return simulate(paper)


def test_mpc_lands_in_the_box_with_the_planned_fuel(paper, mpc_run):
    s = mpc_run.summary
    assert s["guidance_mode"] == "mpc" and all(s["in_box"])
    err = mpc_run.trajectory[-1, 1:7] - Formation.from_scenario(paper).desired_state6(1000.0)
    assert np.all(np.abs(err[:3]) <= 0.05) and np.all(np.abs(err[3:]) <= 0.0004)
    assert abs(s["delta_v_mps"] / s["plan"]["delta_v_mps"] - 1.0) < 0.03
    # applied Δv equals the integral of the applied thrust in the trajectory
    a = mpc_run.trajectory[:-1, TRAJECTORY_COLUMNS.index("ax_mps2") :][:, :3]
    # (the same 2000 terms summed in two orders: ≤ 2000 eps ≈ 4e-13 relative; one row's thrust
    # missed or doubled is ~1e-3 of Δv)
    assert np.linalg.norm(a, axis=1).sum() * 0.5 == pytest.approx(s["delta_v_mps"], rel=1e-9)
    from formfly.simulation import MPC_FINAL_NODES

    # the plan is checked at every node but the final approach, re-planned when it drifts
    assert s["replan_checks"] == 199 - MPC_FINAL_NODES
    assert 0 < s["replans"] < s["replan_checks"]
    assert s["replan_failures"] == 0 and s["replan_box_given_up"] == 0
    assert s["landed"] and s["notes"][0].startswith("landed")
    assert s["max_body_rate_deg_s"] < 0.8 and not s["body_rate_exceeds_omega_max"]


def test_open_loop_miss_is_reported(paper):
    run = simulate(paper, mode="open-loop")
    s = run.summary
    miss = np.abs(np.array(s["terminal_position_error_m"]))
    assert not all(s["in_box"]) and miss.max() > 1.0  # the paper's open loop: tens of metres
    assert not s["landed"] and s["notes"][0].startswith("MISSED the terminal box")
    # the reported peak rate is the trajectory's (sampled at every RK4 stage, so ≥ the rows')
    rows_peak = run.column("body_rate_deg_s").max()
    assert rows_peak <= s["max_body_rate_deg_s"] <= rows_peak * 1.05
    assert s["body_rate_exceeds_omega_max"] == (s["max_body_rate_deg_s"] > 0.8)


def test_mpc_with_rate_limit_and_torque_bound_lands(paper):
    scn = paper.with_overrides({"attitude.rate_limit": True, "attitude.torque_max_Nm": 0.05})
    run = simulate(scn)
    s = run.summary
    assert all(s["in_box"]) and s["max_body_rate_deg_s"] <= 0.8
    # (each component is clipped to ±0.05 N m: exactly the bound, 1e-12 spare)
    assert s["max_torque_Nm"] <= 0.05 + 1e-12 and s["torque_limited_steps"] > 0


def test_mpc_recovers_from_a_kick(paper):
    run = simulate(paper, kick=(500.0, np.r_[1.0, -1.0, 1.0, 0.01, -0.01, 0.01]))
    s = run.summary
    assert all(s["in_box"]), s
    j = int(500.0 / 0.5)
    # the kick really happened: a 1 m jump between two rows
    assert np.linalg.norm(run.trajectory[j, 1:4] - run.trajectory[j - 1, 1:4]) > 1.5


def test_run_command_writes_contract_files(capsys, tmp_path):
    """The shipped scenario, end to end through ``formfly run``."""
    import csv

    status = main(["run", "--out", str(tmp_path), "--json"])
    out, _ = capsys.readouterr()
    assert status == 0
    s = json.loads(out)
    for key in (
        "terminal_position_error_m",
        "terminal_velocity_error_mps",
        "in_box",
        "delta_v_mps",
        "max_body_rate_deg_s",
        "max_pointing_error_deg",
        "mean_pointing_error_deg",
        "guidance_mode",
        "replans",
        "replan_failures",
        "wall_time_s",
        "plan",
    ):
        assert key in s, key
    assert all(s["in_box"]) and s["plan"]["status"] == "optimal"
    header = next(csv.reader((tmp_path / "trajectory.csv").open()))
    contract = [
        "t_s",
        "x_m",
        "y_m",
        "z_m",
        "vx_mps",
        "vy_mps",
        "vz_mps",
        "q1",
        "q2",
        "q3",
        "q4",
        "wx_radps",
        "wy_radps",
        "wz_radps",
        "ax_mps2",
        "ay_mps2",
        "az_mps2",
        "qe1",
        "qe2",
        "qe3",
        "qe4",
        "wex_radps",
        "wey_radps",
        "wez_radps",
        "Tx_Nm",
        "Ty_Nm",
        "Tz_Nm",
    ]
    assert header[: len(contract)] == contract
    for n in range(3, 11):
        assert list(tmp_path.glob(f"fig{n:02d}_*.png")), n
    html = (tmp_path / "report.html").read_text()
    assert "fig03_trajectory_3d.png" in html and "landed: terminal error" in html


@settings(max_examples=10)
@given(st.floats(0.0, 1.0))
def test_schedule_is_continuous(paper_schedule, frac):
    """No jumps in the target attitude between attitude steps (except none at all)."""
    t = 1 + frac * 990
    a, b = paper_schedule.at(t).q, paper_schedule.at(t + 0.5).q
    assert 2 * math.asin(
        min(1.0, np.linalg.norm(a[:3] * b[3] - b[:3] * a[3] - np.cross(a[:3], b[:3])))
    ) < math.radians(0.8)


@pytest.mark.parametrize(
    "overrides",
    [
        {"guidance.N": 150},  # 15 % above the shortest feasible horizon: thrust near saturation
        {"guidance.a_max_mps2": 0.005},  # short burns, long coasts, large turns between them
        {"attitude_seed": 104},  # random initial attitudes: the first burn far from −x_b
        {"attitude_seed": 117},
        # near the shortest horizon, a burn planned after a coast too short for the body to
        # turn through: these lost every rung at once before the reach trigger
        {"guidance.N": 155, "attitude_seed": 19},
        {"guidance.N": 160, "attitude_seed": 8},
        # one attitude step a node, a light body six times the paper's rate: each turn between
        # nodes spans one held torque (its feedforward the target's mean acceleration over it;
        # with the one at the step's start the body spun at five times omega_max)
        {
            "guidance.Ts_s": 0.5,
            "guidance.N": 2000,
            "guidance.omega_max_deg_s": 4.76,
            "deputy.inertia_kgm2": [1.8, 0.8, 2.1],
        },
    ],
    ids=["N150", "amax5", "q104", "q117", "N155-q19", "N160-q8", "Ts0.5-fast-light"],
)
def test_mpc_lands_off_the_paper_numbers(paper, overrides):
    """Perfect navigation, no dispersion: scenarios the first release missed by metres (and
    random attitudes outside the robustness study's seeds) land, with no re-plan giving the box
    up and the body under ω_max."""
    from formfly.studies import random_attitude

    overrides = dict(overrides)
    if "attitude_seed" in overrides:
        overrides["deputy.q0"] = random_attitude(overrides.pop("attitude_seed")).tolist()
    scn = paper.with_overrides(overrides)
    run = simulate(scn)
    s = run.summary
    assert s["landed"], s["notes"]
    assert s["replan_box_given_up"] == 0
    # (the target turns at 0.95 omega_max at most: the tracker's overshoot fits in the rest)
    assert s["max_body_rate_deg_s"] <= math.degrees(scn.guidance.omega_max_rad_s)


def test_run_exit_status_tells_a_miss_and_an_infeasible_plan(tmp_path, capsys):
    """A flown miss exits 4 and says so first; an infeasible first plan exits 3 with the
    planner's diagnosis (and the JSON summary), before flying."""
    status = main(["run", "--set", 'guidance.mode="open-loop"', "--out", str(tmp_path / "ol")])
    out, _ = capsys.readouterr()
    assert status == 4 and out.splitlines()[0].startswith("MISSED the terminal box")
    s = json.loads((tmp_path / "ol" / "summary.json").read_text())
    assert s["landed"] is False and (tmp_path / "ol" / "report.html").exists()
    status = main(["run", "--set", "guidance.N=60", "--json", "--out", str(tmp_path / "inf")])
    out, err = capsys.readouterr()
    assert status == 3
    assert "no feasible plan for N = 60" in err and "shortest feasible horizon" in err
    assert json.loads(out)["landed"] is False


@pytest.mark.parametrize("seed", [3, 8])
def test_a_plan_without_room_for_the_margins_is_flown_with_the_largest_that_fit(
    tmp_path, capsys, seed
):
    """N = 150 from a random attitude: the fuel-optimal plan exists at the physical limits
    (checked with the planner alone) but not with the loop's nominal margins. By default the
    run flies the largest share of them that has a plan the body can fly, says so on its first
    line and in ``margin_scale``; the bisection's answer has one, and one step more margin
    does not.
    ``guidance.require_margins = true`` refuses before flying (exit 3), names the margins and
    gives the shortest horizon that has room for them, which does."""
    from formfly.guidance import plan
    from formfly.simulation import MARGIN_SCALE_STEPS, MpcGuidance
    from formfly.studies import random_attitude

    q0 = random_attitude(seed).tolist()
    scn = load_scenario("wu2010", {"guidance.N": 150, "deputy.q0": q0})
    at_limits = plan(scn, respect_initial_attitude=True)
    assert at_limits.status == "optimal" and at_limits.a is not None
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    axis = body_minus_x_axis(scn.deputy.q0)
    # flown by default, with reduced margins, said first
    args = ["run", "--set", "guidance.N=150", "--set", f"deputy.q0={q0}", "--json"]
    status = main([*args, "--out", str(tmp_path / "reduced")])
    out, err = capsys.readouterr()
    s = json.loads(out)
    assert status in (0, 4) and status == (0 if s["landed"] else 4)
    assert 0.0 < s["margin_scale"] < 1.0 and "REDUCED MARGINS" in s["notes"][0]
    mpc = MpcGuidance(scn, Formation.from_scenario(scn), frame_rate_max=1.2e-3)
    step = 0.5**MARGIN_SCALE_STEPS
    for scale, flies in ((s["margin_scale"], True), (s["margin_scale"] + step, False)):
        # (a plan with a turn the body cannot fly is no plan of those margins)
        trial = mpc._rung0(mpc.nominal.scaled(scale)).plan(x0, axis)
        assert (trial.a is not None and not mpc._unflyable(trial, 0, axis)) == flies
    # refused on request
    strict = [*args, "--set", "guidance.require_margins=true"]
    status = main([*strict, "--out", str(tmp_path / "margins")])
    out, err = capsys.readouterr()
    assert status == 3
    assert err.startswith("formfly: infeasible: a plan exists only without the closed loop's")
    s = json.loads(out)
    assert s["landed"] is False and s["status"] == "infeasible"
    n_min = int(err.split("shortest feasible horizon at Ts = 5 s: N = ")[1].split()[0])
    assert 150 < n_min <= 200
    # the horizon it names has a first plan with every margin, and the one before it none
    for n, feasible in ((n_min, True), (n_min - 1, False)):
        longer = scn.with_overrides({"guidance.N": n})
        mpc = MpcGuidance(longer, Formation.from_scenario(longer), frame_rate_max=1.2e-3)
        mpc.ladder[0].set_reserve(0)  # (the time reserve is no margin a refusal asks for)
        assert (mpc.ladder[0].plan(x0, axis).a is not None) == feasible


@pytest.mark.parametrize(("omega_max_deg_s", "mass_kg"), [(0.2, 2000.0), (0.8, 200.0), (5.0, 20.0)])
def test_scaled_tracker_gains_settle_in_two_over_k_for_any_slew_demand_and_inertia(
    paper, paper_formation, omega_max_deg_s, mass_kg
):
    """The paper's gains carried to another ω_max (formfly.scenario.scaled_tracker_gains) and a
    deputy of another size (inertia ∝ m^(5/3), a uniform body): an error of up to 5° decays to
    e⁻¹ in the tracker's time constant 2/k, flown through the coupled dynamics, and the
    corrective rate stays under ω_max. The bound: the reaching phase (ε/G) and the torque held
    for T lag the surface's exp(−k t/2) by at most ε/G + T; the small-angle δq ≈ θ/2 at 5° is
    0.1 %."""
    from formfly.scenario import scaled_tracker_gains

    gains = scaled_tracker_gains(omega_max_deg_s, 0.5)
    k, G, eps = gains["k"], gains["G"], gains["epsilon"]
    chief = paper_formation.chief
    J = paper.deputy.inertia_kgm2 * (mass_kg / 200.0) ** (5.0 / 3.0)
    ctrl = SlidingModeController(k, G * np.eye(3), np.full(3, eps), J)
    # (an error whose corrective rate k θ/2 is at most half of ω_max: 5°, or less for a body
    # slower than the paper's, which keeps the paper's k)
    theta0 = min(math.radians(5.0), math.radians(omega_max_deg_s) / k)
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    qe = np.r_[axis * math.sin(theta0 / 2), math.cos(theta0 / 2)]
    z = np.array([0.0, 0.0, 1.0])
    X = np.r_[np.zeros(6), q0, attitude_matrix(q0) @ z * chief.radial(0.0)[1]].tolist()
    T, tau = 0.5, 2.0 / k
    t_e, w_peak = None, 0.0
    for j in range(int(6 * tau / T) + 1):
        t = j * T
        _, w_o, wd_o = chief.radial(t)
        M = attitude_matrix(qe)
        target = TargetState(qe, M @ z * w_o, M @ z * wd_o, body_minus_x_axis(qe), np.zeros(3))
        out = ctrl(np.array(X[6:10]), np.array(X[10:13]), target, w_o)
        if t_e is None and out.error_angle <= theta0 / math.e:
            t_e = t
        rows = paper_formation.frame_table(t + T / 10 * np.arange(11)).array
        X, peak = rk4_coupled(
            X, 0.0, out.torque.tolist(), rows, T / 5, 5, mass_kg, J.tolist(),
            np.linalg.inv(J).tolist(),
        )  # fmt: skip
        w_peak = max(w_peak, peak)
    assert t_e is not None
    assert tau - T <= t_e <= tau + eps / G + T
    assert out.error_angle <= theta0 * math.exp(-5.0) * 1.1  # (five time constants later)
    # the corrective rate k δq of that error, plus the frame's own: under ω_max
    assert w_peak <= math.radians(omega_max_deg_s)


def test_the_first_run_of_a_process_says_what_it_spent_compiling():
    """``compile_time_s``: in a fresh interpreter the first run compiles formfly's kernels (or
    loads them from numba's disk cache) and says how long that took, a part of its wall time;
    a second run of the same process finds them in memory and spends nothing on it. (Run in
    a subprocess: this suite's worker has compiled everything long before.)"""
    import subprocess
    import sys

    script = (
        "import json; from formfly import load_scenario; from formfly.simulation import simulate\n"
        "s = load_scenario('wu2010')\n"
        "print(json.dumps([(r.summary['compile_time_s'], r.summary['wall_time_s'])"
        " for r in (simulate(s), simulate(s))]))"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    (first, first_wall), (second, _) = json.loads(out.stdout.splitlines()[-1])
    assert 0.0 < first < first_wall
    assert second == 0.0

"""The closed loop's policy (formfly.policy): its values scale with the scenario's physics as
their derivations say, the trim's window keeps its error within the budget in the real
dynamics, and the filter's time constant is that of the filter itself."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import formfly
from formfly.navigation import RelativeGPS, RelativeNavigationFilter
from formfly.policy import FINAL_NODES, WINDOW_BUDGET, MpcPolicy, filter_time_constant_s


@pytest.fixture(scope="module")
def paper():
    return formfly.load_scenario("wu2010")


@settings(max_examples=25, deadline=None)
@given(
    a_max=st.floats(3e-4, 3e-2),
    w_deg=st.floats(0.2, 5.0),
    per_node=st.integers(1, 40),
    delta=st.floats(0.01, 0.5),
    xi=st.floats(1e-4, 5e-3),
    k=st.floats(0.01, 0.5),
)
def test_the_policy_is_in_the_scenarios_units(paper, a_max, w_deg, per_node, delta, xi, k):
    """The trim lasts as long in seconds whatever the node period (its nodes cover it); its
    thrust in m/s² does not depend on a_max unless capped by it; every reserve is a fraction
    in [0, 1); the trim gate passes the expected pointing error."""
    scn = paper.with_overrides({
        "guidance.a_max_mps2": a_max, "guidance.omega_max_deg_s": w_deg,
        "guidance.Ts_s": 0.5 * per_node, "guidance.N": 400, "guidance.box_position_m": delta,
        "guidance.box_velocity_mps": xi, "attitude.k": k,
    })  # fmt: skip
    p = MpcPolicy.from_scenario(scn)
    Ts = scn.guidance.Ts_s
    assert p.trim_time_s >= 2.0 / k and p.trim_time_s >= (FINAL_NODES + 1) * Ts
    if p.trim_nodes < scn.guidance.N - 1:  # (else the whole horizon but its first node)
        assert (p.trim_nodes - 1) * Ts < p.trim_time_s <= p.trim_nodes * Ts + 1e-9 * Ts
    weaker = MpcPolicy.from_scenario(scn.with_overrides({"guidance.a_max_mps2": 2.0 * a_max}))
    if p.trim_fraction < 0.5:  # (not capped at a_max in either)
        assert weaker.trim_fraction * 2 * a_max == pytest.approx(p.trim_fraction * a_max)
    assert 0.0 < p.thrust_fraction < 1.0 and 0.0 < p.box_fraction < p.replan_band < 1.0
    # (the expected pointing error: the half-step of a re-plan's first node, the held torque's lag)
    lag = math.degrees(p.plan_rate_fraction * scn.guidance.omega_max_rad_s * (0.5 + Ts) / 2)
    assert p.trim_gate_deg >= min(lag, p.pointing_gate_deg)


def test_margin_scale_zero_is_the_physical_limits_and_one_the_nominal(paper):
    p = MpcPolicy.from_scenario(paper)
    assert p.scaled(1.0) == p
    z = p.scaled(0.0)
    assert (z.thrust_fraction, z.pointing_rate_fraction, z.trim_fraction) == (1.0, 1.0, 1.0)
    # the plan's turn rate at the limits is the body's in RM, not ω_max (the next test)
    assert z.plan_rate_fraction == p.physical_rate_fraction < 1.0
    assert z.box_fraction == pytest.approx(0.999)
    assert z.replan_band == 1.0  # (no band left for the window at the physical limits)
    half = p.scaled(0.5)
    names = ("thrust_fraction", "plan_rate_fraction", "trim_fraction", "box_fraction",
             "replan_band")  # fmt: skip
    for name in names:
        assert getattr(p, name) <= getattr(half, name) <= getattr(z, name)


@given(s=st.floats(0.01, 1.0))
def test_a_scaled_plan_aims_inside_its_own_band(paper, s):
    """At every margin scale the re-plan band lies above the aim, by s times the nominal room
    between them: a plan is not re-planned for ending where it was aimed. (From s = 0.01 up:
    below 4/3 · 10⁻³ the aim is held at the planner's edge, 0.999 of the box.)"""
    nominal = MpcPolicy.from_scenario(paper)
    p = nominal.scaled(s)
    room = nominal.replan_band - nominal.box_fraction
    assert p.box_fraction < p.replan_band <= 1.0
    # (two affine maps of s: equal to rounding, a few ulps of 1)
    assert p.replan_band - p.box_fraction == pytest.approx(s * room, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(
    a_km=st.floats(6800.0, 42164.0),
    e=st.floats(0.0, 0.3),
    w_deg=st.floats(0.2, 5.0),
    s=st.floats(0.0, 1.0),
)
def test_the_plans_turn_rate_never_outruns_the_body(paper, a_km, e, w_deg, s):
    """With turns measured in RM (``turn_frame = "rm"``) the reachable cones are drawn in RM,
    which turns at the chief's ω_o: a body at ω_max turns a direction in RM at ω_max − |ω_o|
    at worst. At every margin scale the plan's cones grow no faster than the pointing turns
    the body relative to RM (its share of ω_max less the frame's peak rate, floored at a
    quarter of ω_max as the pointing's), for any orbit and slew rate (a perigee above the
    Earth's surface: a (1 − e) > 6500 km). Measured inertially (the default), the cones and
    the pointing's bound are both the body's own rate: the plan's is at most the pointing's."""
    from formfly.geometry import Formation
    from formfly.policy import MIN_BODY_RATE_FRACTION, peak_frame_rate

    a_km = max(a_km, 6500.0 / (1.0 - e))
    scn = paper.with_overrides({
        "chief.a_km": a_km, "chief.e": e, "target.a_km": a_km, "target.e": e,
        "guidance.omega_max_deg_s": w_deg,
    })  # fmt: skip
    w = scn.guidance.omega_max_rad_s
    p = MpcPolicy.from_scenario(scn).scaled(s)
    # (1e-12: the floating point of one subtraction and one product of fractions near 1)
    assert p.plan_rate_fraction <= p.pointing_rate_fraction * (1.0 + 1e-12)
    rm = scn.with_overrides({"guidance.turn_frame": "rm"})
    p = MpcPolicy.from_scenario(rm).scaled(s)
    frame = peak_frame_rate(Formation.from_scenario(rm), rm.guidance.t_f_s)
    body = max(p.pointing_rate_fraction * w - frame, MIN_BODY_RATE_FRACTION * w)
    assert p.plan_rate_fraction * w <= body * (1.0 + 1e-12)


def test_the_trims_worst_window_stays_within_the_budget_in_the_dynamics(paper):
    """The last two intervals at the trim's full cap, the calibrated thrust 3σ_c weak and
    pointed the whole trim gate off, against the same intervals flown exactly: the terminal
    difference, integrated by formfly.propagate_relative (DOP853), is within the window budget
    of the velocity and position boxes, at the paper's node period, a long one and a short one
    (the derivation neglects the orbit's motion over t_u: 40 s of a 5677 s orbit at most, a
    1e-2 correction, under the 1 % allowed)."""
    for overrides in ({}, {"guidance.Ts_s": 20.0, "guidance.N": 50}, {"guidance.Ts_s": 1.0}):
        scn = paper.with_overrides(overrides)
        p = MpcPolicy.from_scenario(scn)
        f = formfly.Formation.from_scenario(scn)
        g = scn.guidance
        t_u = (FINAL_NODES + 1) * g.Ts_s
        a = p.trim_fraction * g.a_max_mps2
        sigma_c = scn.navigation.thrust_sigma_fraction  # (calibrated in flight)
        gate = math.radians(p.trim_gate_deg)
        u = np.array([0.0, 1.0, 0.0])
        off = (1.0 - 3.0 * sigma_c) * np.array([0.0, math.cos(gate), math.sin(gate)])
        x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
        t = np.array([0.0, t_u])
        exact = formfly.propagate_relative(f, x0, t, acceleration=lambda t, x, a=a, u=u: a * u)[-1]
        flown = formfly.propagate_relative(
            f, x0, t, acceleration=lambda t, x, a=a, off=off: a * off
        )[-1]
        err = np.abs(flown - exact)
        assert np.max(err[3:]) <= 1.01 * WINDOW_BUDGET * g.box_velocity_mps
        assert np.max(err[:3]) <= 1.01 * WINDOW_BUDGET * g.box_position_m


def test_the_filters_time_constant_is_that_of_its_own_steady_state(paper):
    """The Riccati solution's decay time against the filter run fix by fix: from P₀ = R to its
    steady prior (3000 fixes, far past its time constant), the error's slowest mode shrinking
    by (I − K) Φ each fix."""
    scn = paper.with_overrides({"navigation.sensor": "relative-gps"})
    f = formfly.Formation.from_scenario(scn)
    nav = scn.navigation
    gps = RelativeGPS(nav.position_sigma_m, nav.velocity_sigma_mps, nav.rate_hz)
    flt = RelativeNavigationFilter.from_fix(
        f, np.zeros(6), gps.R, q_accel=nav.process_noise_m2ps3, max_step=1.0
    )
    for _ in range(3000):
        flt.predict(flt.t, gps.period_s)
        prior = flt.P.copy()
        flt.update(flt.x, gps.R)
    K = prior @ np.linalg.inv(prior + gps.R)
    rho = np.max(np.abs(np.linalg.eigvals((np.eye(6) - K) @ flt.Phi)))
    tau = -gps.period_s / math.log(rho)
    # the chief's frame turns by 3000 s of its 5677 s orbit between the two Φ: the transition
    # over one fix differs by ω² Δt² ~ 1e-6 of itself; the time constant by as little
    assert filter_time_constant_s(scn, f) == pytest.approx(tau, rel=1e-3)

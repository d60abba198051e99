"""The closed loop's policy: every margin, gate, band and phase of the MPC, from the scenario.

User documentation: ``docs/closed_loop.md`` ("The policy, derived").

The MPC of :mod:`formfly.simulation` keeps margins (thrust and turn-rate reserves, an aim
inside the box), gates its thrust on the pointing error, re-plans when the predicted terminal
error leaves a band, and ends with a trim phase of small thrust. None of these is a number of
nodes or a share of the paper's a_max: :meth:`MpcPolicy.from_scenario` computes each from the
scenario's own physics (thrust, slew rate, node period, the tracker's gains, the navigation
sensor and the thrust errors it declares), with the derivation next to it and in
:attr:`MpcPolicy.derivation`.

Chosen rather than derived: the **window budget** W = ¼ of the box, the plan's and the
pointing's turn rates and the main gate. After the last re-plan the loop has no correction
left (the last node is never re-planned, and the re-plan before it acts over the two intervals
that follow), so the execution error of those intervals goes straight into the terminal state.
The trim phase's thrust is capped so that this error stays within W of the box; the plans aim
at W of the box; and a plan whose predicted terminal error stays within 1 − W of the box (plus
its own 1σ, before the trim phase) is kept.

Inputs, with the scenario's keys:

=========  ===========================================  ======================================
symbol     meaning                                      key
=========  ===========================================  ======================================
a          largest thrust acceleration                  ``guidance.a_max_mps2``
ω          largest turn rate                            ``guidance.omega_max_deg_s``
Ts, T      node period, attitude period                 ``guidance.Ts_s``, ``attitude.T_s``
δ, ξ       terminal box half-widths                     ``guidance.box_position_m``, ``…_mps``
k          the tracker's sliding-surface gain           ``attitude.k``
σ_f        thrust-magnitude error, 1σ, as declared:      the larger of
           before the loop's in-flight calibration      ``montecarlo.thrust_magnitude_sigma``
                                                        and ``navigation.thrust_sigma_fraction``
σ_c        the same after the calibration               ``navigation.thrust_sigma_fraction``
σ_θ        thruster axis error, 1σ                      ``navigation.thrust_sigma_deg``
=========  ===========================================  ======================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from formfly.scenario import Scenario

#: The uncorrectable window's error budget, as a share of the box (module docstring): the one
#: value chosen rather than derived.
WINDOW_BUDGET = 0.25
#: No thrust while the body −x axis is further than this from the commanded direction, outside
#: the trim phase (degrees; a chosen value, see :meth:`MpcPolicy.from_scenario`).
POINTING_GATE_DEG = 20.0
#: The plan's and the pointing's turn rates, as fractions of ω_max (chosen values, see
#: :meth:`MpcPolicy.from_scenario`); the plan's is capped at the body's rate in RM.
NOMINAL_PLAN_RATE, NOMINAL_POINTING_RATE = 0.8, 0.95
#: The body's turn rate relative to RM is taken as at least this share of ω_max, where the
#: frame turns nearly as fast as the body may (a chosen floor, the pointing's and the plan's).
MIN_BODY_RATE_FRACTION = 0.25
#: Final approach: no re-plan at the last node, which would have one interval to act in.
FINAL_NODES = 1
#: The tracker's attitude error has settled after this many of its time constants 2/k.
SETTLING_TIME_CONSTANTS = 1.0


def _frame_samples(formation: Any, t_f: float) -> Any:
    """The chief over the maneuver, 64 samples an orbit (at least 9): an eccentric orbit's
    frame turns fastest at perigee, which a few samples of a long maneuver could miss."""
    n = max(9, math.ceil(64.0 * t_f / formation.chief.period_s) + 1)
    return formation.chief_state(t_f * np.linspace(0.0, 1.0, n))


def peak_frame_rate(formation: Any, t_f: float) -> float:
    """The RM frame's largest rate |ω_o| over the maneuver, rad/s."""
    return float(np.max(np.abs(_frame_samples(formation, t_f).omega_o)))


def frame_rate_bounds(formation: Any, t_f: float) -> tuple[float, float, float]:
    """max |ω_x|, min ω_o and max ω_o of the RM frame over the maneuver, rad/s (the bounds
    :func:`~formfly.attitude.pointing.rm_slew_rate` turns into a rate relative to RM)."""
    cs = _frame_samples(formation, t_f)
    w_o = np.asarray(cs.omega_o, dtype=float)
    w_x = np.abs(np.asarray(cs.omega_x, dtype=float))
    return float(np.max(w_x)), float(np.min(w_o)), float(np.max(w_o))


def tracker_time_constant_s(k: float) -> float:
    """The sliding-mode tracker's attitude-error time constant 2/k, s.

    On the sliding surface s = ω̃ + k sgn(δq₄) δq = 0 the error quaternion's vector part obeys
    δq̇ ≈ ½ ω̃ = −(k/2) δq, so it decays as exp(−k t / 2) (Wu et al. 2010, Eq. 47–50;
    Crassidis, Vadali & Markley 2000).

    Parameters
    ----------
    k : float
        Sliding-surface gain, 1/s.
    """
    return 2.0 / k


def filter_time_constant_s(scenario: Scenario, formation: Any) -> float:
    """The relative-navigation filter's velocity time constant in steady coast, s (0: truth).

    The filter (:class:`~formfly.navigation.RelativeNavigationFilter`, the scenario's sensor
    and process noise, the formation's model) is run on its covariance alone, a fix every
    1/rate_hz: its steady prior covariance solves the discrete Riccati equation. With the
    steady gain K = P⁻ (P⁻ + R)⁻¹ an estimate error evolves from fix to fix as
    e⁺ = (I − K) Φ e, so its slowest mode decays with the time constant −Δt / ln ρ, ρ the
    spectral radius of (I − K) Φ. It is how long the estimate needs, after a burn, to see
    its outcome.

    Parameters
    ----------
    scenario : Scenario
    formation : Formation
        The dynamics model the filter predicts with.
    """
    nav = scenario.navigation
    if nav.sensor != "relative-gps":
        return 0.0
    from scipy.linalg import solve_discrete_are

    from formfly.navigation import RelativeGPS, RelativeNavigationFilter

    gps = RelativeGPS(nav.position_sigma_m, nav.velocity_sigma_mps, nav.rate_hz)
    dt, R = gps.period_s, gps.R
    f = RelativeNavigationFilter.from_fix(
        formation, np.zeros(6), R, q_accel=nav.process_noise_m2ps3, max_step=1.0
    )
    f.predict(0.0, dt)  # one fix interval's transition Φ, from the start of the maneuver
    Q = f.process_noise(dt)
    # the steady prior P⁻ = Φ (P⁻ − P⁻ (P⁻ + R)⁻¹ P⁻) Φᵀ + Q (H = I), the Riccati equation
    prior = solve_discrete_are(f.Phi.T, np.eye(6), Q, R)
    gain = prior @ np.linalg.inv(prior + R)
    # the estimate's error after a fix, e⁺ = (I − K) Φ e: its slowest mode sets the time
    rho = float(np.max(np.abs(np.linalg.eigvals((np.eye(6) - gain) @ f.Phi))))
    return -dt / math.log(rho)


def physical_rate(scenario: Scenario, formation: Any) -> float:
    """The fastest the body turns a direction in the planners' turn frame, a share of ω_max.

    Turns measured inertially (``guidance.turn_frame = "inertial"``): the pointing's share.
    Measured in RM, the body turns a direction fixed in RM at its own rate less the frame's,
    so the cones (in RM) grow no faster than the pointing's share less the frame's peak rate
    over ω_max (at least :data:`MIN_BODY_RATE_FRACTION`)."""
    g = scenario.guidance
    if g.turn_frame != "rm":
        return NOMINAL_POINTING_RATE
    rate = NOMINAL_POINTING_RATE - peak_frame_rate(formation, g.t_f_s) / g.omega_max_rad_s
    return max(rate, MIN_BODY_RATE_FRACTION)


@dataclass(frozen=True)
class MpcPolicy:
    """The MPC's margins, gates, band and trim, in the scenario's physical terms.

    Build it with :meth:`from_scenario`; :meth:`scaled` gives the same policy with every
    margin scaled by one factor (the closed loop's flight with reduced margins). All fractions
    are of the scenario's own a_max, ω_max or box.
    """

    #: plan with this fraction of a_max (rung 0 of the ladder) ...
    thrust_fraction: float
    #: ... and turn between nodes, and grow the reachable cones, at this fraction of ω_max ...
    plan_rate_fraction: float
    #: ... while the target attitude may turn, inertially, at up to this fraction of ω_max
    pointing_rate_fraction: float
    #: the re-plans aim at this fraction of the terminal box
    box_fraction: float
    #: keep the active plan while its predicted terminal error is within this fraction of the
    #: box
    replan_band: float
    #: the terminal trim phase's length, s, and in nodes (the whole nodes that cover it)
    trim_time_s: float
    trim_nodes: int
    #: its thrust cap, as a fraction of a_max
    trim_fraction: float
    #: no thrust while the body axis is further than this from the command, deg (outside and
    #: inside the trim phase)
    pointing_gate_deg: float
    trim_gate_deg: float
    #: nodes below this fraction of a_max do not steer the target attitude
    pointing_threshold_fraction: float
    #: no re-plan at the last this many nodes
    final_nodes: int = FINAL_NODES
    #: the time reserve, s, and in nodes: rung 0's plans coast that long before the trim
    #: phase, and the re-plans give it back when rung 0 has no plan with it (the first plan
    #: flies half the longest that fits, :meth:`formfly.simulation.MpcGuidance.first_plan`)
    reserve_time_s: float = 0.0
    reserve_nodes: int = 0
    #: the fastest the body can turn a direction relative to RM, as a fraction of ω_max: the
    #: pointing's share less the frame's peak rate (the plan's turn rate at margin scale 0)
    physical_rate_fraction: float = 1.0
    #: 1: the nominal margins; < 1: every margin scaled by it (:meth:`scaled`)
    margin_scale: float = 1.0
    #: one line per value: how it follows from the scenario
    derivation: dict[str, str] = field(default_factory=dict, compare=False)
    #: the inputs, SI (for the report)
    inputs: dict[str, float] = field(default_factory=dict, compare=False)

    @classmethod
    def from_scenario(cls, scenario: Scenario, formation: Any = None) -> MpcPolicy:
        """The policy of a scenario, each value derived from its physics.

        Parameters
        ----------
        scenario : Scenario
        formation : Formation, optional
            The dynamics model (for the navigation filter's time constant); default the
            scenario's.

        Notes
        -----
        With W the window budget (:data:`WINDOW_BUDGET`) and the module's symbols:

        * **uncorrectable window** t_u = (final_nodes + 1) Ts: the last re-plan acts over the
          two intervals after it, and nothing corrects their execution error;
        * **execution error per unit thrust** ε = 3σ_c + sin θ_t, with θ_t the trim gate and
          σ_c the thrust-magnitude error left once the loop has calibrated the scale in
          flight;
        * **trim gate** θ_t = max(asin 3σ_c, 3σ_θ + ω_p (T + Ts) / 2), at most the main gate:
          the direction error is let add no more than the 3σ magnitude error, or else the
          expected pointing error passes (3σ of the thruster's axis error, the lag of a torque
          held for T on a turn at the plan's rate ω_p, and a re-plan's first node, which may
          lie half a node's turn from the axis: the reachable cone's half step);
        * **trim thrust** a_t = min(W ξ / (ε t_u), W δ / (ε t_u² / 2), a): the window's worst
          execution error, the trim at full cap throughout, stays within W of the velocity
          and position boxes;
        * **trim time** t_trim = SETTLING_TIME_CONSTANTS · 2/k + τ_nav, at least t_u: the
          body settles on the trim's direction (the tracker's time constant), and the filter
          sees the outcome of the last large burn (its velocity time constant,
          :func:`filter_time_constant_s`; 0 with perfect navigation);
        * **thrust reserve** 1 − thrust_fraction = 3σ_f + (1 − cos θ_g): what a thruster 3σ
          weak, flown at the edge of the main gate θ_g, falls short by;
        * **aim** W of the box; **band** 1 − W: the window adds at most W;
        * **pointed nodes**: above W a_t (a quarter of the trim's cap), so that every trim
          node that corrects steers the body;
        * **time reserve** t_r = π / ω_p, ω_p = f_p ω the plan's turn rate: the longest turn
          a correction can ask of the body (a burn's execution error may need thrust opposite
          to it) at the rate rung 0 plans with. Fuel-optimal plans end their last burn at the
          last node they may burn in, so an error of that burn leaves a re-plan no time to
          turn; a reserve of t_r lets rung 0 make that correction with its margins (at most
          the nodes before the trim phase less one; the first plan flies half the longest
          reserve that fits, up to t_r);
        * **turn-rate reserves**: the plan turns at 0.8 ω (at most the body's rate in RM,
          0.95 ω less the frame's peak rate) and the target attitude at 0.95 ω:
          the body catches up on a plan it lags with the 15 % between them, and on the
          pointing with the last 5 % (chosen values, as the main gate θ_g =
          :data:`POINTING_GATE_DEG`; a misdirected thrust beyond it is wasted, and the
          re-plans make it up).
        """
        from formfly.geometry import Formation

        g, att, nav = scenario.guidance, scenario.attitude, scenario.navigation
        formation = formation or Formation.from_scenario(scenario)
        W = WINDOW_BUDGET
        a, w, Ts, T = g.a_max_mps2, g.omega_max_rad_s, g.Ts_s, att.T_s
        delta, xi = g.box_position_m, g.box_velocity_mps
        # the thruster's uncertainty as the scenario declares it: before the loop has calibrated
        # the scale, its dispersion; in the trim, after the calibration, the filter's model
        sigma_f = max(scenario.montecarlo["thrust_magnitude_sigma"], nav.thrust_sigma_fraction)
        sigma_c = nav.thrust_sigma_fraction
        sigma_axis = math.radians(nav.thrust_sigma_deg)
        plan_rate, pointing_rate = NOMINAL_PLAN_RATE, NOMINAL_POINTING_RATE
        t_u = (FINAL_NODES + 1) * Ts
        # the pointing error to expect in the trim: the lag of a torque held for T on a turn at
        # the plan's rate, and a re-plan's first node half a node's turn from the axis (the
        # reachable cone's half step), besides 3σ of the thruster's axis error
        lag = plan_rate * w * (T + Ts) / 2.0
        trim_gate = min(max(math.asin(min(3.0 * sigma_c, 1.0)), 3.0 * sigma_axis + lag),
                        math.radians(POINTING_GATE_DEG))  # fmt: skip
        eps = 3.0 * sigma_c + math.sin(trim_gate)
        a_trim = min(W * xi / (eps * t_u), W * delta / (eps * t_u**2 / 2.0), a)
        tau_att = tracker_time_constant_s(att.k)
        tau_nav = filter_time_constant_s(scenario, formation)
        t_trim = max(SETTLING_TIME_CONSTANTS * tau_att + tau_nav, t_u)
        trim_nodes = min(math.ceil(t_trim / Ts - 1e-9), g.N - 1)
        # (the body's rate in the turn frame: physical_rate)
        physical = physical_rate(scenario, formation)
        reserve_time = math.pi / (min(plan_rate, physical) * w)
        reserve_nodes = max(0, min(math.ceil(reserve_time / Ts - 1e-9), g.N - trim_nodes - 1))
        gate = math.radians(POINTING_GATE_DEG)
        reserve = min(3.0 * sigma_f + (1.0 - math.cos(gate)), 0.5)
        derivation = {
            "window": f"t_u = {FINAL_NODES + 1} Ts = {t_u:g} s after the last re-plan, "
            f"its error within W = {W:g} of the box",
            "trim_gate_deg": f"max(asin 3σ_c, 3σ_θ + ω_p (T + Ts)/2) = "
            f"max({math.degrees(math.asin(min(3 * sigma_c, 1))):.3g}, "
            f"{math.degrees(3 * sigma_axis + lag):.3g}) deg, at most the main gate",
            "trim_fraction": f"min(W ξ / (ε t_u), 2 W δ / (ε t_u²), a) / a with ε = 3σ_c + "
            f"sin θ_t = {eps:.3g}",
            "trim_time_s": f"2/k + τ_nav = {tau_att:.3g} + {tau_nav:.3g} s (at least t_u)",
            "thrust_fraction": f"1 − (3σ_f + 1 − cos θ_g) = 1 − ({3 * sigma_f:.3g} + "
            f"{1 - math.cos(gate):.3g})",
            "box_fraction": "W",
            "replan_band": "1 − W",
            "pointing_threshold_fraction": "W × trim_fraction",
            "plan_rate_fraction": "chosen: 0.8 (the body catches up with the 15 % below the "
            f"pointing's 0.95), at most the body's rate in RM, {physical:.3g}",
            "physical_rate_fraction": "0.95 (turns measured inertially; in RM: less the RM "
            "frame's peak rate over ω_max)",
            "pointing_rate_fraction": "chosen: 0.95 (5 % for the tracker's overshoot)",
            "pointing_gate_deg": f"chosen: {POINTING_GATE_DEG:g} (thrust beyond it wasted, "
            "made up by the re-plans)",
            "reserve_time_s": f"π / ω_p = {reserve_time:.4g} s ({reserve_nodes} nodes before "
            "the trim; the first plan flies half the longest that fits, up to it)",
        }
        inputs = {
            "a_max_mps2": a, "omega_max_rad_s": w, "Ts_s": Ts, "T_s": T,
            "box_position_m": delta, "box_velocity_mps": xi, "k": att.k,
            "sigma_f": sigma_f, "sigma_c": sigma_c, "sigma_axis_rad": sigma_axis,
            "tracker_time_constant_s": tau_att, "filter_time_constant_s": tau_nav,
        }  # fmt: skip
        return cls(
            thrust_fraction=1.0 - reserve,
            plan_rate_fraction=min(plan_rate, physical),
            physical_rate_fraction=physical,
            pointing_rate_fraction=pointing_rate,
            box_fraction=W,
            replan_band=1.0 - W,
            trim_time_s=t_trim,
            trim_nodes=trim_nodes,
            trim_fraction=a_trim / a,
            pointing_gate_deg=POINTING_GATE_DEG,
            trim_gate_deg=math.degrees(trim_gate),
            pointing_threshold_fraction=W * a_trim / a,
            reserve_time_s=reserve_nodes * Ts,
            reserve_nodes=reserve_nodes,
            derivation=derivation,
            inputs=inputs,
        )

    def scaled(self, s: float) -> MpcPolicy:
        """The policy with every margin scaled by s ∈ [0, 1] from the nominal (this one).

        s = 1 is this policy; s = 0 plans at the physical limits: the whole a_max, the whole
        box, no trim cap, the pointing at ω_max and the plan at the body's own rate in RM. In
        between, each reserve is s times the nominal one: thrust 1 − s (1 − f_a), pointing
        rate 1 − s (1 − f_p), aim 1 − s (1 − f_box), trim cap 1 − s (1 − f_trim), and the
        plan's turn rate ω_b − s (ω_b − f_ω), ω_b = ``physical_rate_fraction``: not towards
        ω_max, since the cones are drawn in RM, where the body turns at its rate less the
        frame's. The re-plan band is a margin too (the window's W kept between it and the
        box's edge): it becomes 1 − s (1 − f_band), and stays above the aim by
        s (f_band − f_box) of the box. Held at 1 − W, it lay under the aim of every scale
        below (1 − 2W)/(1 − W) = ⅔, so the first plan, aimed outside the band, was re-planned
        at the first node and its margins given up for the physical limits (the paper's
        scenario at N = 175 from attitude seed 25 of the robustness study, flown at
        s = 0.125, was re-planned at every node from node 1 and missed by 33 boxes). Gates
        and the trim's length are not margins of the plan and stay. A
        scaled policy has no time reserve: the first plan gives the reserve up, halving it,
        before it scales any margin (:meth:`formfly.simulation.MpcGuidance.first_plan`).
        """
        s = float(min(max(s, 0.0), 1.0))
        base = self.margin_scale

        def shrink(f: float) -> float:
            return 1.0 - s * (1.0 - f)

        if base != 1.0:
            raise ValueError("scale the nominal policy (margin_scale = 1)")
        if s == 1.0:
            return self
        return replace(
            self.with_reserve(0),
            thrust_fraction=shrink(self.thrust_fraction),
            plan_rate_fraction=self.physical_rate_fraction
            - s * (self.physical_rate_fraction - self.plan_rate_fraction),
            pointing_rate_fraction=shrink(self.pointing_rate_fraction),
            box_fraction=min(shrink(self.box_fraction), 0.999),
            replan_band=shrink(self.replan_band),
            trim_fraction=shrink(self.trim_fraction),
            margin_scale=s,
        )

    def with_reserve(self, nodes: int) -> MpcPolicy:
        """The same policy with a time reserve of ``nodes`` nodes (``reserve_time_s`` their
        time, nodes · Ts; 0: none)."""
        return replace(self, reserve_nodes=nodes, reserve_time_s=nodes * self.inputs["Ts_s"])

    def summary(self) -> dict[str, Any]:
        """The values, for the run summary (``policy``)."""
        keys = (
            "thrust_fraction", "plan_rate_fraction", "pointing_rate_fraction", "box_fraction",
            "replan_band", "trim_time_s", "trim_nodes", "trim_fraction", "pointing_gate_deg",
            "trim_gate_deg", "pointing_threshold_fraction", "final_nodes", "margin_scale",
            "reserve_time_s", "reserve_nodes",
        )  # fmt: skip
        return {k: getattr(self, k) for k in keys} | {
            "tracker_time_constant_s": self.inputs.get("tracker_time_constant_s"),
            "filter_time_constant_s": self.inputs.get("filter_time_constant_s"),
        }

"""The multi-rate closed loop of Wu et al. (2010), Fig. 2, as a schedule of parts.

User documentation: ``docs/closed_loop.md``.

Parts, each with its rate, inputs and outputs, testable alone:

==================  ===========  ==========================================================
part                rate         does
==================  ===========  ==========================================================
:class:`Plant`      step h       the true 13-state motion (Eq. 9–11) in the formation's
                    (T / 5)      model (two-body or μ + J2), plus what the model leaves
                                 out: differential drag, thrust-magnitude and -axis errors;
                                 the integrator is passed in (:func:`rk4_coupled`)
navigation          T, fixes at  :class:`TruthNavigation` (the paper's perfect knowledge)
                    rate_hz      or :class:`FilteredNavigation` (relative-GPS fixes through
                                 the EKF of :mod:`formfly.navigation`, driven by the same
                                 model and the commanded thrust)
guidance            Ts           :class:`OpenLoopGuidance` (the paper's: one plan) or
                                 :class:`MpcGuidance` (event-triggered re-plans)
pointing            T            :class:`Pointing`: the target attitude from the active
                                 plan (:class:`~formfly.attitude.PointingSchedule`)
attitude control    T            the sliding-mode tracker (Eq. 47–50), torque held for T
==================  ===========  ==========================================================

:func:`simulate` steps them: at every attitude step the navigation part observes the plant,
at every node the guidance part may re-plan from the estimate, the pointing part gives the
target, the controller the torque, and the plant moves on under that torque and the thrust
along its *actual* body −x axis.

The MPC, and why (measured on the robustness family of ``formfly study robustness``):

* **re-plan when it matters** (event trigger): at every node the active plan's remaining
  thrust is pushed from the estimated state through the model; the loop re-plans only when the
  predicted terminal error leaves :data:`REPLAN_BAND` of the box, or when a remaining burn
  lies beyond the body's reach from its axis now (:meth:`MpcGuidance.reachable`: a plan's
  cones bound each node's distance from the axis it was planned from, not the path between
  burns, and a reversal after a short coast was found out only when no rung could fly it).
  Re-planning every Ts moved the fuel-optimal (degenerate) final burns between near-equal
  solutions faster than the body could follow;
* **plans the body can fly**: every re-plan starts within reach of the *current* body −x axis
  (cones that grow at the rate a slew from rest achieves, their axes moving towards where the
  plan wants to point once wider than 89°), with turns between nodes at most
  :data:`PLAN_RATE_FRACTION` ω_max Ts; a re-plan in the middle of a burn continues the turn
  already under way (:class:`~formfly.attitude.PointingSchedule` ``continue_turn``) instead of
  restarting it from rest, which had made the body turn at two thirds of the planned rate;
* **the first plan keeps every margin**: a scenario whose plan exists only without them is
  refused before flying (exit 3), with the horizon that has room for them (flown, such plans
  mostly missed the box: their execution errors had no authority left to be corrected with;
  ``guidance.require_margins = false`` flies them anyway);
* **margins, given up one by one**: the re-plans aim at :data:`MPC_BOX_FRACTION` of the box
  with :data:`MPC_THRUST_FRACTION` of a_max; when that is infeasible the ladder gives up the
  thrust margin, then the aim, then the slew margins; its last rung, the closest approach,
  gives the box up and is counted as such (``replan_box_given_up``). The whole-box rungs aim
  halfway between the tightest reachable terminal error and the box's edge first (a
  fuel-optimal plan ends on its box's edge, with no room for the errors still to come), and
  the trim phase's burn turns node by node no faster than the plan's rate (:data:`MPC_TRIM`);
* **thrust projected** on the actual axis, u = m max(0, a_cmdᵀ(−x_b)), none beyond
  :data:`POINTING_GATE_DEG`: a misdirected thruster spends no fuel the wrong way.

``open-loop`` is the paper's loop: the initial plan, thrust magnitude |a_cmd| along the actual
axis.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np
from numba.core import event as numba_event
from numpy.typing import NDArray

from formfly.attitude import PointingSchedule, SlidingModeController
from formfly.constants import J2_EARTH, R_EARTH
from formfly.core.atmosphere import drag_acceleration
from formfly.core.attitude import attitude_matrix, body_minus_x_axis, rotated
from formfly.core.compiled import rk4_coupled_compiled
from formfly.core.dynamics import _coupled_rhs_one, j2_acceleration
from formfly.geometry import Formation, frame_tuples
from formfly.guidance.discretize import push
from formfly.guidance.formation import MAX_RESOLVES, KeepApart
from formfly.guidance.planner import THRUST_ON_FRACTION, Plan, Planner, PlanOptions, check_memory
from formfly.guidance.program import MIN_CONE
from formfly.navigation import RelativeGPS, RelativeNavigationFilter
from formfly.policy import (
    FINAL_NODES,
    MIN_BODY_RATE_FRACTION,
    MpcPolicy,
    frame_rate_bounds,
    peak_frame_rate,
)
from formfly.scenario import Scenario

Array = NDArray[np.float64]

#: Final approach: no re-plan at the last node (it would have one interval to act in).
MPC_FINAL_NODES = FINAL_NODES
#: A first plan without the nominal margins: the margin scale is bisected this many times
#: between the physical limits (0) and the nominal margins (1), a resolution of 1/64 of every
#: reserve, at one plan each.
MARGIN_SCALE_STEPS = 6
#: In the trim phase rung 2's halfway plan aims at the tightest reachable error b* plus this, in
#: boxes (:meth:`MpcGuidance._halfway_plan`): the planner's own slack at the box's edge
#: (``PlanOptions.box_fraction`` = 0.999), so that the two programs' solver tolerances
#: cannot make the second infeasible where the first reached b*.
TIGHT_AIM_SLACK = 1e-3
#: The first plan asks rung 0 with twice the policy's time reserve R, then R, and halves it
#: this many times more (to R/4) before it gives the reserve up, one plan each; it flies half
#: the longest that fits, R to R/8 (:meth:`MpcGuidance.first_plan`). A chosen value: R/8 is
#: the time of a 22.5° turn at the plan's rate; shorter reserves were not tried.
RESERVE_HALVINGS = 2
#: The MPC's solvers, in order: formfly's banded interior point answers the loop's re-plans,
#: 2–3 times faster than QOCO or Clarabel on them with the same answers (docs/guide.md, "Speed");
#: a program it does not solve goes to Clarabel, which solves it or says "infeasible".
MPC_SOLVERS = ("BANDED", "CLARABEL")
#: The relative duality gap at which the MPC's plans stop (PlanOptions ``gap_tolerance``):
#: the fuel of a plan is then at most 0.01 % above its optimum, far below what navigation
#: and execution errors cost, while the feasibility tolerance, and with it the terminal box,
#: stays that of every plan (1e-7). An interior point's last iterations only close the gap on
#: the flat fuel optimum: measured on 81 programs of four Monte Carlo runs, 20.2 iterations
#: on average at 1e-7 and 13.8 at 1e-4, the objective then 0.8–50 ppm above the optimum.
#: Stopping a re-plan's solver early is standard in fast MPC (Wang & Boyd, "Fast model
#: predictive control using online optimization", IEEE TCST 2010).
MPC_GAP_TOLERANCE = 1e-4
#: Each re-plan starts from the last solve's iterate (PlanOptions ``warm_start``): measured on
#: the paper run with J2 and relative GPS, 5–16 iterations a solve, 8.3 on average, against
#: 12–18 and 13.8 from the cold start (docs/solver.md).
MPC_WARM_START = True
#: The exact-formulation twin's passes at most (:meth:`MpcGuidance._flyable`), a chosen bound on
#: a re-plan's cost: from its relaxed plan the iteration has its directions already, and a
#: twin still in its restoration (buffers on, :class:`~formfly.guidance.program.ExactCones`)
#: after this many is flown only if it has fewer unflyable turns than the relaxed plan.
TWIN_PASSES = 10
TRAJECTORY_COLUMNS = [
    "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "q1", "q2", "q3", "q4",
    "wx_radps", "wy_radps", "wz_radps", "ax_mps2", "ay_mps2", "az_mps2",
    "qe1", "qe2", "qe3", "qe4", "wex_radps", "wey_radps", "wez_radps",
    "Tx_Nm", "Ty_Nm", "Tz_Nm",
    "thrust_N", "cmd_ax_mps2", "cmd_ay_mps2", "cmd_az_mps2", "pointing_error_deg",
    "tracking_error_deg", "body_rate_deg_s",
    "est_x_m", "est_y_m", "est_z_m", "est_vx_mps", "est_vy_mps", "est_vz_mps",
]  # fmt: skip


@dataclass
class RunResult:
    """A closed-loop run: the sampled trajectory (per attitude step), plans and summary."""

    trajectory: Array  #: (n, len(TRAJECTORY_COLUMNS)) rows at t = 0, T, 2T, … t_f
    summary: dict[str, Any]
    first_plan: Plan
    desired: Array  #: (n, 6) desired relative state at the trajectory's times
    scenario: Scenario = field(repr=False)

    def column(self, name: str) -> Array:
        return self.trajectory[:, TRAJECTORY_COLUMNS.index(name)]

    @property
    def t(self) -> Array:
        return self.trajectory[:, 0]

    @property
    def landed(self) -> bool:
        return bool(self.summary["landed"])


@dataclass(frozen=True)
class Disturbances:
    """What reality adds to the scenario's model in a closed-loop run (Monte Carlo dispersions).

    All zero/nominal by default. The relative-navigation sensor and the force model are the
    scenario's (``[navigation]``, ``[dynamics]``); these are the errors on top:

    * ``nav_position_sigma_m``, ``nav_velocity_sigma_mps``: white noise added to the relative
      state guidance sees at each node (on top of the navigation part's estimate);
    * ``nav_attitude_sigma_rad``, ``nav_rate_sigma_radps``: attitude-knowledge errors, drawn at
      every attitude step;
    * ``thrust_scale``, ``thrust_axis_body``: the thruster's actual magnitude factor and axis;
    * ``j2``: differential J2 in the plant *only*, while the model stays two-body (the
      unmodelled-J2 experiment; with ``dynamics.j2`` the model has it);
    * ``seed``: of the sensor and noise streams.
    """

    nav_position_sigma_m: float = 0.0  #: per axis, RM
    nav_velocity_sigma_mps: float = 0.0  #: per axis, RM
    nav_attitude_sigma_rad: float = 0.0  #: per axis, small rotation of the estimate
    nav_rate_sigma_radps: float = 0.0  #: per axis, body
    thrust_scale: float = 1.0  #: actual / commanded thrust magnitude
    thrust_axis_body: tuple[float, float, float] = (-1.0, 0.0, 0.0)  #: actual thrust direction
    j2: bool = False  #: differential J2 in the plant only (the model stays two-body)
    seed: int = 0  #: of the navigation-noise stream


# -- plant ----------------------------------------------------------------------------------------
# fmt: off
def rk4_coupled(x: list, u: float, torque: list, rows: Array, h: float, n: int, mass: float,
                J: Array, J_inv: Array, axis_b: list | None = None,
                a_extra: list | None = None) -> tuple[list, float]:
    """n classical RK4 steps of h of the coupled model with thrust u and torque held.

    ``rows`` holds the frame's motion at the 2n + 1 half-steps (:attr:`FrameTable.array`
    rows); ``axis_b`` and ``a_extra`` as in :func:`formfly.core.dynamics._coupled_rhs_one`.
    Returns the state and the largest inertial body rate at the step points (rad/s); the
    quaternion is renormalized at the end (RK4 drifts by ~1e-12 per step). The plain-float
    reference of the plant's default, :func:`formfly.core.compiled.rk4_coupled_compiled`.
    """
    rows = frame_tuples(rows)
    J, J_inv = np.asarray(J).tolist(), np.asarray(J_inv).tolist()
    w_peak = 0.0
    f = _coupled_rhs_one
    for i in range(n):
        R0, w0, wd0, mu, *e0 = rows[2 * i]
        R1, w1, wd1, _, *e1 = rows[2 * i + 1]
        R2, w2, wd2, _, *e2 = rows[2 * i + 2]
        k1 = f(x, u, torque, R0, w0, wd0, mass, J, J_inv, mu, axis_b, a_extra, *e0)
        k2 = f([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)], u, torque, R1, w1, wd1,
               mass, J, J_inv, mu, axis_b, a_extra, *e1)
        k3 = f([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)], u, torque, R1, w1, wd1,
               mass, J, J_inv, mu, axis_b, a_extra, *e1)
        k4 = f([a + h * b for a, b in zip(x, k3, strict=True)], u, torque, R2, w2, wd2,
               mass, J, J_inv, mu, axis_b, a_extra, *e2)
        x = [a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e)
             for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)]
        w_peak = max(w_peak, math.sqrt(x[10] ** 2 + x[11] ** 2 + x[12] ** 2))
    norm = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
    x[6:10] = [c / norm for c in x[6:10]]
    return x, w_peak
# fmt: on


Integrator = Callable[..., tuple[list, float]]


class Plant:
    """The true motion of the deputy: 13 states under the true forces, thrust and torque.

    Rate: one call of :meth:`step` per attitude step T, integrated in ``n_sub`` fixed steps by
    the ``integrator`` (default :func:`formfly.core.compiled.rk4_coupled_compiled`, compiled;
    any function of its signature can be passed in, e.g. the plain-float :func:`rk4_coupled`).
    The force model is the formation's (two-body or μ + J2, tabulated at every half-step of
    the run once), plus, held over each attitude step:

    * differential drag (``dynamics.drag``): a_D,deputy − a_D,chief rotated into RM, exponential
      atmosphere (:func:`formfly.core.atmosphere.drag_acceleration`), ballistic coefficients
      from ``[dynamics]``; never in the guidance model;
    * differential J2 in the plant only (``Disturbances.j2``, the unmodelled-J2 experiment);
    * the thruster's actual magnitude factor and axis (``Disturbances``).

    Inputs of :meth:`step`: the state X (13,), thrust magnitude u (N, ≥ 0), torque (BF, N m).
    Limitation: constant mass (the paper's). The same interface in Basilisk:
    :class:`formfly.basilisk_plant.BasiliskPlant` (``simulation.plant = "basilisk"``).
    """

    name = "formfly"

    def __init__(
        self,
        scenario: Scenario,
        formation: Formation,
        disturbances: Disturbances,
        n_steps: int,
        T: float,
        n_sub: int,
        integrator: Integrator | None = None,
    ) -> None:
        dep = scenario.deputy
        self.formation = formation
        self.mass = dep.mass_kg
        self.J = np.asarray(dep.inertia_kgm2, dtype=float)
        self.J_inv = np.linalg.inv(self.J)
        self.T, self.n_sub = T, n_sub
        self.h = T / n_sub
        self.integrator = integrator or rk4_coupled_compiled
        self.scale = disturbances.thrust_scale
        axis = tuple(disturbances.thrust_axis_body)
        self.axis_b = None if axis == (-1.0, 0.0, 0.0) else list(axis)
        half = 0.5 * self.h * np.arange(2 * n_steps * n_sub + 1)
        self.rows = formation.frame_table(half).array
        self._per_step = 2 * n_sub
        dyn = scenario.dynamics
        self.drag = dyn.drag
        self.B = (dyn.deputy_ballistic_m2_kg, dyn.chief_ballistic_m2_kg)
        self.plant_j2 = disturbances.j2 and not formation.j2
        self._chief = None
        if self.drag or self.plant_j2:
            t = T * np.arange(n_steps + 1)
            cs = self._chief = formation.chief_state(t)
            # the chief's side of the differential forces, and the frame's rate, at every step
            self._w_frame = np.stack([cs.omega_x, np.zeros_like(cs.R), cs.omega_o], axis=-1)
            self._chief_extra = np.zeros((n_steps + 1, 3))
            if self.drag:
                self._chief_extra -= drag_acceleration(cs.r_eci, cs.v_eci, self.B[1])
            if self.plant_j2:
                self._chief_extra -= j2_acceleration(cs.r_eci, formation.mu, J2_EARTH, R_EARTH)

    def thrust_direction(self, q: Array) -> Array:
        """The actual thrust direction in RM for attitude q̄ (the misaligned axis if any)."""
        if self.axis_b is None:
            return body_minus_x_axis(q)
        return attitude_matrix(q).T @ np.asarray(self.axis_b)

    def extra_acceleration(self, j: int, X: list) -> list | None:
        """Differential drag (and plant-only J2) in RM at attitude step j, m/s²."""
        if self._chief is None:
            return None
        cs = self._chief
        C, (wx, wy, wz) = cs.rm_matrix[j], self._w_frame[j]
        # the deputy's ECI state (formfly.core.orbit.rm_to_eci, the cross product written out)
        x, y, z, vx, vy, vz = X[:6]
        rd = cs.r_eci[j] + C.T @ np.array([x, y, z])
        vd = cs.v_eci[j] + C.T @ np.array([vx + wy * z - wz * y, vy + wz * x - wx * z,
                                           vz + wx * y - wy * x])  # fmt: skip
        a = self._chief_extra[j].copy()  # minus the chief's drag and J2 (plant-only J2)
        if self.drag:
            a += drag_acceleration(rd, vd, self.B[0])
        if self.plant_j2:
            a += j2_acceleration(rd, self.formation.mu, J2_EARTH, R_EARTH)
        return (C @ a).tolist()

    def step(self, j: int, X: list, u: float, torque: Array) -> tuple[list, float]:
        """Advance the state over attitude step j (t = jT to (j + 1)T); returns X and peak |ω|."""
        i = j * self._per_step
        rows = self.rows[i : i + self._per_step + 1]
        return self.integrator(
            X, u * self.scale, torque.tolist(), rows, self.h, self.n_sub, self.mass, self.J,
            self.J_inv, self.axis_b, self.extra_acceleration(j, X),
        )  # fmt: skip


# -- navigation -----------------------------------------------------------------------------------
class TruthNavigation:
    """Perfect relative navigation (the paper's assumption), with optional white errors.

    Rate: every attitude step. ``observe(t, X)`` gives the estimate of the relative state (6,)
    and ``attitude(X)`` that of q̄, ω (with ``Disturbances`` noise if any); ``propagate`` is
    a no-op. ``error`` is the estimate minus the truth at the last observation.
    """

    sensor = "truth"

    def __init__(self, disturbances: Disturbances) -> None:
        d = disturbances
        self.rng = np.random.default_rng(d.seed)
        self.sig = (d.nav_position_sigma_m, d.nav_velocity_sigma_mps)
        self.sig_att = (d.nav_attitude_sigma_rad, d.nav_rate_sigma_radps)
        self.x = np.zeros(6)
        self.error = np.zeros(6)

    def observe(self, t: float, X: list) -> Array:
        self.x = np.array(X[:6])
        self.error = np.zeros(6)
        return self.x

    @property
    def covariance(self) -> Array:
        """The covariance of the estimate guidance sees (6, 6): its white errors, if any."""
        sig_r, sig_v = self.sig
        return np.diag([sig_r**2] * 3 + [sig_v**2] * 3)

    def guidance_state(self) -> Array:
        """The estimate handed to guidance at a node (plus the white errors, if any)."""
        sig_r, sig_v = self.sig
        if sig_r == 0.0 and sig_v == 0.0:
            return self.x
        return self.x + np.concatenate(
            [self.rng.normal(0.0, sig_r, 3), self.rng.normal(0.0, sig_v, 3)]
        )

    def attitude(self, X: list) -> tuple[Array, Array]:
        q, w = np.array(X[6:10]), np.array(X[10:13])
        sig_q, sig_w = self.sig_att
        if sig_q == 0.0 and sig_w == 0.0:
            return q, w
        dq = self.rng.normal(0.0, sig_q, 3)
        angle = math.sqrt(float(dq @ dq))
        q_est = rotated(q, dq / max(angle, 1e-300), angle)
        return q_est, w + self.rng.normal(0.0, sig_w, 3)

    def propagate(self, t: float, dt: float, a_cmd: Array) -> None:
        """Advance the estimate over [t, t + dt] with the commanded acceleration (no-op)."""


class FilteredNavigation(TruthNavigation):
    """Relative-GPS fixes through the EKF of :mod:`formfly.navigation`.

    Rates: fixes at ``navigation.rate_hz`` (the sensor, :class:`~formfly.navigation.RelativeGPS`),
    a prediction every attitude step with the *commanded* thrust acceleration along the
    *estimated* axis, in the formation's model (the guidance model: J2 if ``dynamics.j2``,
    never drag). The filter starts from the first fix (x̂₀ = z₀, P₀ = R).
    """

    sensor = "relative-gps"

    def __init__(self, scenario: Scenario, formation: Formation, disturbances: Disturbances):
        super().__init__(disturbances)
        nav = scenario.navigation
        self.gps = RelativeGPS(nav.position_sigma_m, nav.velocity_sigma_mps, nav.rate_hz)
        self.formation = formation
        self.q = nav.process_noise_m2ps3
        self.thrust_sigma = (nav.thrust_sigma_fraction, math.radians(nav.thrust_sigma_deg))
        self.bias_time_s = nav.bias_time_s
        self.filter: RelativeNavigationFilter | None = None
        self.next_fix = 0.0
        self.fixes = 0
        self.nees_sum = 0.0

    def observe(self, t: float, X: list) -> Array:
        x_true = np.array(X[:6])
        if t >= self.next_fix - 1e-9:
            z = self.gps.measure(x_true, self.rng)
            if self.filter is None:
                self.filter = RelativeNavigationFilter.from_fix(
                    self.formation, z, self.gps.R, t0=t, q_accel=self.q,
                    thrust_sigma_fraction=self.thrust_sigma[0],
                    thrust_pointing_sigma_rad=self.thrust_sigma[1], max_step=1.0,
                    bias_time_s=self.bias_time_s,
                )  # fmt: skip
            else:
                self.filter.update(z, self.gps.R)
            self.fixes += 1
            self.nees_sum += self.filter.nees(x_true)
            self.next_fix += self.gps.period_s
        self.x = self.filter.x.copy()
        self.error = self.x - x_true
        return self.x

    def propagate(self, t: float, dt: float, a_cmd: Array) -> None:
        self.filter.predict(t, dt, a_cmd)

    @property
    def sigma(self) -> Array:
        return self.filter.sigma

    @property
    def covariance(self) -> Array:
        """The filter's covariance of the relative state (6, 6), m², m²/s, m²/s²."""
        return self.filter.P[:6, :6].copy()


def make_navigation(
    scenario: Scenario, formation: Formation, disturbances: Disturbances
) -> TruthNavigation:
    """The navigation part the scenario asks for (``navigation.sensor``)."""
    if scenario.navigation.sensor == "relative-gps":
        return FilteredNavigation(scenario, formation, disturbances)
    return TruthNavigation(disturbances)


# -- guidance -------------------------------------------------------------------------------------
class InfeasiblePlan(Exception):
    """The initial plan of a run is infeasible; carries the plan (and its message)."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        super().__init__(plan.message or plan.status)


class OpenLoopGuidance:
    """The paper's loop: one plan at t = 0, flown to the end (rate: once)."""

    mode = "open-loop"

    def __init__(self, scenario: Scenario, formation: Formation) -> None:
        self.planner = Planner(scenario, formation=formation)
        self.active: Plan | None = None
        self.counts: dict[str, Any] = {"replans": 0, "replan_failures": 0}

    def first_plan(self, x0: Array, axis: Array) -> Plan:
        plan = self.planner.plan(x0, axis)
        if plan.a is None:
            raise InfeasiblePlan(plan)
        self.active = plan
        return plan

    def adopt(self, plan: Plan) -> Plan:
        """Fly a first plan made elsewhere (a formation's joint plan, from :attr:`planner`)."""
        self.active = plan
        return plan

    @property
    def planners(self) -> list[Planner]:
        return [self.planner]

    def update(
        self, node: int, x: Array, axis: Array, covariance: Array | None = None
    ) -> Plan | None:
        return None

    expected_scale = 1.0

    def applied(self, node: int, dv_cmd: Array) -> None:
        """The open loop learns nothing from what it flew."""

    def thrust(self, a_cmd: Array, axis: Array, mass: float, t: float = 0.0) -> float:
        """u = m |a_cmd|, along whatever axis the body has (the paper's loop)."""
        return mass * math.sqrt(float(a_cmd @ a_cmd))


class ThrustCalibration:
    """In-flight estimate of the thrust scale ŝ = actual / commanded (rate: every node).

    Over each node interval the loop reports the Δv it commanded (along the estimated axis);
    at the next node the estimated state is compared with the model's prediction from the
    previous node under that Δv (held over the interval). The velocity residual r projected on
    the commanded Δv gives ŝ − 1 by recursive least squares,
    ŝ = 1 + Σ rᵀΔv_c / (w₀ + Σ |Δv_c|²), with the prior ŝ = 1 worth :attr:`PRIOR_NODES`
    full-thrust nodes, w₀ = PRIOR_NODES (a_max Ts)². The residual also holds navigation noise,
    drag and misalignment; projected on Δv_c and averaged over a burn they fall well under the
    scale error itself. Limitation: one scale for the whole run (no drift).
    """

    PRIOR_NODES = 4.0

    def __init__(self, grid: Any, prior_dv: float) -> None:
        self.grid = grid
        self.num = 0.0
        self.den = self.PRIOR_NODES * prior_dv**2
        self.prev: tuple[int, Array] | None = None
        self.dv: tuple[int, Array] | None = None

    @property
    def scale(self) -> float:
        return 1.0 + self.num / self.den

    def commanded(self, node: int, dv_cmd: Array) -> None:
        self.dv = (node, np.asarray(dv_cmd, dtype=float))

    def observe(self, node: int, x: Array) -> None:
        if self.prev is not None and self.dv is not None and self.dv[0] == node:
            k, x_prev = self.prev
            dv = self.dv[1]
            if k == node - 1 and float(dv @ dv) > 0.0:
                a = np.zeros((self.grid.N, 3))
                a[k] = dv / self.grid.Ts
                # (to this node only: the rest of the horizon is not compared)
                predicted = push(self.grid, x_prev, a, "zoh", k, k_end=node)[node]
                r = x[3:] - predicted[3:]
                self.num += float(r @ dv)
                self.den += float(dv @ dv)
        self.prev = (node, np.array(x, dtype=float))


class MpcGuidance:
    """Event-triggered MPC over the remaining horizon (rate: a check at every node).

    Its margins, gates, band and trim are an :class:`~formfly.policy.MpcPolicy`, derived from
    the scenario's physics (:meth:`~formfly.policy.MpcPolicy.from_scenario`). The ladder of
    planners, most margin first (all respect the current body axis):

    0. aim at the policy's ``box_fraction`` of the box, with its ``thrust_fraction`` of a_max,
       ``plan_rate_fraction`` of ω_max between nodes and for the reachable cones, and the
       terminal trim phase;
    1. the same with the whole a_max;
    2. the whole box as well;
    3. the whole ω_max as well between nodes: the physical limits (its reachable cones still
       grow at the plan's rate, below the pointing's, for a slew's ramps);
    4. the closest approach (minimum terminal error in boxes): the box given up.

    Rung 2 is :meth:`_halfway_plan` (the closest approach's error b*, then the cheapest plan
    to (1 + b*)/2 of the box), and rung 3 tries the same under the physical limits (with the
    trim cap, then without it) before aiming at the whole box, re-planned about its own last
    plan, then about the plan being flown (:meth:`_active_plan`), then afresh
    (:meth:`_fresh_plan`). Rung 4 is weighed against the plan being flown, each as the body
    can fly it (:meth:`_last_resort`). The first plan is rung 0's. Where rung 0 has no plan
    but one exists at the physical limits, the loop flies with the largest margins that have
    one (:meth:`first_plan`: every margin scaled by one factor, ``margin_scale``), or, with
    ``guidance.require_margins``, refuses (:class:`InfeasiblePlan`). Later re-plans start
    from the rung last used (a margin given up is not retried).

    Every plan of rungs 0–3 is checked against the chain of turns the pointing flies
    (:meth:`unflyable_turns`). The paper's relaxation bounds a turn through σ, not |a|, so a
    plan may turn between two burns faster than the body can; such a plan is re-planned from
    the same start in the exact formulation (:meth:`_flyable`, the rung's *twin*: the include
    angle itself bounded, at the pointing's rate) and the twin's plan is flown
    if it has fewer such turns and its burns lie within the body's reach (``replans_exact``
    counts them). A rung of margins (0–2) whose answer still has such turns gives no answer, and
    the next rung is asked; the physical limits (rung 3) answer with what they have. A rung that
    needed its twin re-plans with the twin first from then on. The
    physical rungs' cones grow at the pointing's rate (:attr:`slew_rate`): with turns measured
    inertially (``guidance.turn_frame``), ``pointing_rate_fraction`` ω_max, the pointing
    turning about RM axes at the rate that keeps the inertial one under it; measured in RM,
    that less the frame's peak rate, how fast the target attitude turns in RM. The reach
    trigger (:meth:`reachable`) checks the active plan in the cones of
    the planner that made it (``active_planner``), grown at the body's rate: the plan's slower
    rate is a reserve for the body's lag, not a bound to keep at every node.
    """

    mode = "mpc"

    def __init__(
        self,
        scenario: Scenario,
        formation: Formation,
        frame_rate_max: float,
        policy: MpcPolicy | None = None,
    ) -> None:
        g = scenario.guidance
        self.scenario, self.formation, self.frame_rate_max = scenario, formation, frame_rate_max
        #: turns measured inertially: the RM frame's rate bounds, for the pointing's turns
        #: about RM axes (:func:`~formfly.attitude.pointing.rm_slew_rate`); None: in RM
        self.frame_rate = (
            frame_rate_bounds(formation, g.t_f_s) if g.turn_frame == "inertial" else None
        )
        #: the nominal policy (margin_scale 1), derived from the scenario
        self.nominal = policy or MpcPolicy.from_scenario(scenario, formation)
        self.require_margins = g.require_margins
        self.every_node = g.replan == "every-node"
        self.N = g.N
        self.active: Plan | None = None
        self.u_max_mps2 = g.a_max_mps2
        #: A formation's keep-out (:class:`~formfly.guidance.formation.KeepApart`, set by
        #: :func:`formfly.formation_loop.simulate_formation`): re-plans keep from the others'
        #: current plans, and a plan that comes too close to one is re-planned; None: alone.
        self.keep_apart: KeepApart | None = None
        self.replan_times: list[float] = []  #: wall time of each re-plan, s
        self.counts: dict[str, Any] = {
            "replans": 0,
            "replans_keep_out": 0,
            "replans_keep_out_softened": 0,
            "replans_unreachable": 0,
            "replan_checks": 0,
            "replan_failures": 0,
            "replan_box_given_up": 0,
            "replan_fallbacks": {},
            "replan_failed_nodes": [],
            "replans_exact": 0,
            "replans_kept_active": 0,
            "replans_kept_nearer": 0,
            "reserve_released_node": None,
        }
        self._twins: dict[int, Planner] = {}
        self._sticky: set[int] = set()
        self._unhelpful: set[int] = set()
        self._build(self.nominal)
        self.calibration = ThrustCalibration(self.ladder[0].grid, g.a_max_mps2 * g.Ts_s)

    def _twin(self, planner: Planner) -> Planner | None:
        """The exact formulation's planner with ``planner``'s scenario and options (built on
        first use, then kept): where a plan of the paper's relaxation turns faster than the
        body can follow, the same rung re-planned with the include angle itself bounded."""
        if planner.formulation == "exact":
            return None
        twin = self._twins.get(id(planner))
        if twin is None:
            scn, g = planner.scenario, planner.scenario.guidance
            if g.omega_max_rad_s > self.slew_rate:
                # its include-angle limit at the pointing's rate relative to RM: the turns it
                # admits are the ones the body flies
                scn = scn.with_overrides({"guidance.omega_max_deg_s": math.degrees(self.slew_rate)})
            twin = Planner(
                scn,
                # (a bounded number of passes: a twin is asked at a re-plan, inside the loop)
                options=replace(planner.options, max_iterations=TWIN_PASSES, exact_any_solver=True),
                formulation="exact",
                respect_initial_attitude=True,
                hold="zoh",
                formation=planner.formation,
            )
            self._twins[id(planner)] = twin
        return twin

    def _flyable(self, planner: Planner, plan: Plan, x: Array, axis: Array, node: int) -> Plan:
        """``plan``, or its exact-formulation twin's from the same start if ``plan`` has turns
        the body cannot fly and the twin's has fewer (counted: ``replans_exact``)."""
        if plan.a is None:
            return plan
        bad = self.unflyable_turns(plan, node, axis)
        if bad == 0:
            return plan
        twin = self._twin(planner)
        if twin is None or id(twin) in self._unhelpful:
            return plan
        other = self._twin_plan(twin, planner, x, axis, node, plan.a)
        if other is None or self.unflyable_turns(other, node, axis) >= bad:
            # (not asked again for this rung: on long horizons each pass is a Clarabel solve
            # of the whole program, and a twin that did not help at one node seldom does at
            # the next)
            self._unhelpful.add(id(twin))
            return plan
        self.counts["replans_exact"] += 1
        self._sticky.add(id(twin))
        return other

    def _twin_plan(
        self, twin: Planner, source: Planner, x: Array, axis: Array, node: int, reference: Array
    ) -> Plan | None:
        """``twin``'s plan from x at ``node``, linearized about ``reference``, with ``source``'s
        keep-out half-spaces and aim; None unless its burns lie within the body's reach (a twin
        stopped at TWIN_PASSES may leave some out of it: the reach trigger would re-plan it at
        the next node)."""
        twin.keep_out = source.keep_out  # (a formation's half-spaces, as its sibling's)
        twin.aim_at(source.options.box_fraction)  # (a halfway planner's aim moves)
        twin.set_reserve(source.options.reserve_nodes)  # (rung 0's reserve is given back)
        plan = twin.plan(x, axis, node, reference=reference)
        if plan.a is None or not self._within_reach(plan.a, node, axis, source):
            return None
        return plan

    def _planner(
        self, policy: MpcPolicy, scn: Scenario, cone_fraction: float | None = None, **opts: Any
    ) -> Planner:
        """A planner of the ladder: the scenario's limits ``scn``, the policy's cones (growing
        at ``cone_fraction`` of ω_max, default the plan's turn rate) and pointed nodes, the
        MPC's solver settings."""
        g = self.scenario.guidance
        cone = policy.plan_rate_fraction if cone_fraction is None else cone_fraction
        quiet = {
            "suggest_horizon": False,
            "diagnose": False,
            "solvers": MPC_SOLVERS,
            "gap_tolerance": MPC_GAP_TOLERANCE,
            "warm_start": MPC_WARM_START,
        }
        return Planner(
            scn,
            options=PlanOptions(
                **{**quiet, **opts},
                cone_rate_radps=g.omega_max_rad_s * cone,
                pointed_above_mps2=policy.pointing_threshold_fraction * g.a_max_mps2,
            ),
            respect_initial_attitude=True,
            hold="zoh",
            formation=self.formation,
        )

    def _limits(self, policy: MpcPolicy) -> tuple[Scenario, Scenario, dict[str, Any]]:
        """Rung 0's scenario (the policy's thrust and turn-rate reserves), rung 1's (the whole
        a_max), and the trim phase's planner options."""
        g = self.scenario.guidance
        slow = {
            "guidance.omega_max_deg_s": math.degrees(g.omega_max_rad_s * policy.plan_rate_fraction)
        }
        margins = self.scenario.with_overrides(
            {**slow, "guidance.a_max_mps2": g.a_max_mps2 * policy.thrust_fraction}
        )
        trim = {"trim_nodes": policy.trim_nodes, "trim_fraction": policy.trim_fraction}
        return margins, self.scenario.with_overrides(slow), trim

    def _rung0(self, policy: MpcPolicy) -> Planner:
        margins, _, trim = self._limits(policy)
        return self._planner(policy, margins, box_fraction=policy.box_fraction,
                             reserve_nodes=policy.reserve_nodes, **trim)  # fmt: skip

    def _build(self, policy: MpcPolicy) -> None:
        """The ladder, the halfway planners, the gates and the trim phase of ``policy``."""
        g, w_max = self.scenario.guidance, self.scenario.guidance.omega_max_rad_s
        self.policy = policy
        # the target's peak rate, rad/s, in the frame turns are measured in: inertially, the
        # pointing's share of ω_max (the pointing turns about RM axes at the rate that keeps
        # the inertial one under it); in RM, that share less the frame's own rate (at least
        # MIN_BODY_RATE_FRACTION of ω_max)
        self.slew_rate = policy.pointing_rate_fraction * w_max
        if self.frame_rate is None:
            self.slew_rate = max(self.slew_rate - self.frame_rate_max,
                                 MIN_BODY_RATE_FRACTION * w_max)  # fmt: skip
        _, full_thrust, trim = self._limits(policy)
        aim = {"box_fraction": policy.box_fraction, **trim}
        # rungs 3 and 4, the physical limits, grow their reachable cones at the pointing's
        # rate: the target attitude turns that fast, and a plan reachable only there is still
        # one the body can fly (at the plan's slower rate, small per-node turns, ω_max Ts of a
        # degree or so, left re-plans with no answer that a fresh plan at the physical limits
        # had)
        # (relative to RM, as the pointing turns them: the frame's own rate taken off)
        physical = min(policy.pointing_rate_fraction, self.slew_rate / w_max)
        self.ladder = [
            self._rung0(policy),
            self._planner(policy, full_thrust, **aim),
            self._planner(policy, full_thrust, **trim),
            self._planner(policy, self.scenario, physical, diagnose=True, suggest_horizon=True),
            self._planner(policy, self.scenario, physical, objective="miss"),
        ]
        #: In place of rung 2 (the whole box): the tightest aim still reachable under rung 1's
        #: limits, found by the closest approach, then the cheapest plan to the aim halfway
        #: between it and the box's edge. A fuel-optimal plan ends on the edge of its box, and
        #: a loop that re-plans to the edge rides it with no room for the execution errors
        #: still to come (measured: runs ended 1.000–1.001 boxes out). Rung 3 (the physical
        #: limits) tries the same with its limits before aiming at the edge. (The closest
        #: approach is not flown itself: with fuel nearly free its σ are slack, and the wu2010
        #: turn limit with them.)
        # (keyed by the planners' ids: these planners are new)
        self._twins, self._sticky, self._unhelpful = {}, set(), set()
        self.halfway_planners = {
            rung: (
                self._planner(policy, scn, cone, objective="miss", **trim),
                self._planner(policy, scn, cone, **trim),
            )
            for rung, scn, cone in ((2, full_thrust, None), (3, self.scenario, physical))
        }
        #: Rung 3's halfway plan without the trim cap, tried where the capped one's closest
        #: approach cannot reach the box, before aiming at the edge (which has no cap either):
        #: a plan that needs full thrust into its last nodes still keeps half its room to the
        #: edge (random run 17 of seed 2: rung 3 re-planned to the edge at each of the last
        #: 109 nodes and ended 1.06 position and 1.11 velocity boxes out).
        self.untrimmed_halfway = (
            self._planner(policy, self.scenario, physical, objective="miss"),
            self._planner(policy, self.scenario, physical),
        )
        self.rung = 0
        self.active_planner: Planner = self.ladder[0]  #: the planner whose plan is flown
        self.box = self.ladder[0].box
        self.desired_N = self.ladder[0].desired[-1]
        self.gate = math.cos(math.radians(policy.pointing_gate_deg))
        self.trim_gate = math.cos(math.radians(policy.trim_gate_deg))
        self.trim_node = g.N - policy.trim_nodes  #: first node of the trim phase
        self.t_trim = self.trim_node * g.Ts_s  #: start of the trim phase, s

    def first_plan(self, x0: Array, axis: Array) -> Plan:
        """The first plan, with the largest margins that have one.

        Rung 0 with the nominal policy first. Without a plan there, the physical limits are
        asked (the whole a_max and box, no trim cap, turns at the body's rate in RM:
        :meth:`MpcPolicy.scaled` (0); ``formfly plan --set guidance.respect_initial_attitude=true``
        solves it with the cones at ω_max, which ignores the frame's rate); none
        there either, and the run is refused with that plan's diagnosis (the binding limit,
        the shortest feasible horizon). Otherwise the margin scale s is bisected between the
        two (:data:`MARGIN_SCALE_STEPS` halvings, a full plan at each: feasibility shrinks
        monotonically as every margin grows with s) and the ladder is rebuilt with the largest
        s that plans; the summary's ``margin_scale`` says which, and its first line that the
        margins were reduced. ``guidance.require_margins = true`` refuses instead
        (:class:`InfeasiblePlan`, saying which margins are missing).

        A plan the body cannot fly (:meth:`unflyable_turns`, after its exact twin) counts as
        none, at every scale: the margins are bisected for a plan that exists *and* can be
        flown. If the physical limits' plan of the paper's relaxation cannot be flown, its
        exact twin's is asked at the same limits (:meth:`_flown_at`), and if that one can,
        each scale's twin is asked the same way and the flown plan's re-plans start from the
        twin. If neither can be flown, the nominal plan is flown (no margin would help), or
        without one the largest scale that plans. Flyability is not monotone in the margins
        as feasibility is, so this bisection finds a flyable scale, not always the largest.

        Before any of this, rung 0 plans with twice the policy's time reserve R
        (``reserve_nodes``), then R, halved :data:`RESERVE_HALVINGS` times, until a plan the
        body can fly fits, and flies half that reserve (at most R): a reserve that just fits
        leaves the burns before it at the edge of their feasibility. A reserve that fits at
        no length is given up (``policy.reserve_nodes`` in the summary is the one flown, 0 for
        none) and the margins are kept: the reserve is the first thing a tight horizon gives
        up.
        """
        if self._reserved_first_plan(x0, axis):
            return self.active
        plan = self.ladder[0].plan(x0, axis)
        nominal = None if plan.a is None else self._flyable(self.ladder[0], plan, x0, axis, 0)
        if nominal is not None and (self.require_margins or not self._unflyable(nominal, 0, axis)):
            self.active = nominal
            return self.active
        if self.require_margins:
            for rung in range(1, len(self.ladder) - 1):
                if self.ladder[rung].plan(x0, axis).a is not None:
                    raise InfeasiblePlan(self._margin_refusal(plan, x0, axis))
            raise InfeasiblePlan(self.ladder[3].plan(x0, axis))
        limits = self.nominal.scaled(0.0)
        physical = self._rung0(limits).plan(x0, axis)
        if physical.a is None:
            diagnosis = Planner(
                self.scenario,
                options=replace(self.ladder[3].options, cone_rate_radps=None),
                respect_initial_attitude=True,
                hold="zoh",
                formation=self.formation,
            ).plan(x0, axis)
            if diagnosis.a is None:
                raise InfeasiblePlan(diagnosis)
            physical = diagnosis  # (the planner's own defaults found the plan: it is flown)
        exact = False  # (whether the plans the body can fly are the exact twin's)
        flyable = True  # (whether the scale's plan must be one the body can fly)
        if self._unflyable(physical, 0, axis):
            # the physical limits' relaxed plan turns faster than the body can: their exact
            # twin (the include angle itself bounded) is asked at the same limits
            twin = self._flown_at(limits, physical, x0, axis)
            if twin is not None:
                physical, exact = twin, True
            elif nominal is not None:
                # no margin scale has a plan the body can fly: the nominal one is flown
                self.active = nominal
                return self.active
            else:
                flyable = False  # (none flies: the largest scale that plans is flown)
        # the largest scale whose plan exists and the body can fly (a plan it cannot is no plan
        # of those margins: run 64 of the random study's seed 2 had none at the nominal margins,
        # flew the first scale that planned, with three turns out of the body's reach, and
        # missed by 3800 boxes)
        lo, best = 0.0, (limits, physical)
        hi = 1.0
        for _ in range(MARGIN_SCALE_STEPS):
            mid = 0.5 * (lo + hi)
            policy = self.nominal.scaled(mid)
            planner = self._rung0(policy)
            trial = planner.plan(x0, axis)
            if exact:  # (its twin, if it has turns the body cannot fly)
                trial = self._flyable(planner, trial, x0, axis, 0)
            if trial.a is not None and not (flyable and self._unflyable(trial, 0, axis)):
                lo, best = mid, (policy, trial)
            else:
                hi = mid
        policy, plan = best
        self._build(policy)
        self.ladder[0].remember(plan)  # (its re-plans linearize about the plan flown)
        if plan.summary.get("formulation") == "exact":
            # rung 0's re-plans start from its twin, as after a twin's re-plan (_rung_plan)
            self._sticky.add(id(self._twin(self.ladder[0])))
        self.active = self._flyable(self.ladder[0], plan, x0, axis, 0)
        return self.active

    def _reserved_first_plan(self, x0: Array, axis: Array) -> bool:
        """Rung 0's first plan with half the longest time reserve that fits (of twice the
        policy's, the policy's, and that halved :data:`RESERVE_HALVINGS` times; at most the
        policy's), one the body can fly; False, the reserve given up (rung 0 then without
        one, and the state of the exact twins as before the trials), if none fits."""
        rung0 = self.ladder[0]
        kept = (set(self._sticky), set(self._unhelpful), self.counts["replans_exact"])

        def flyable(reserve: int) -> Plan | None:
            rung0.set_reserve(reserve)
            plan = rung0.plan(x0, axis)
            if plan.a is not None:
                plan = self._flyable(rung0, plan, x0, axis, 0)
                if not self._unflyable(plan, 0, axis):
                    return plan
            self._sticky, self._unhelpful = set(kept[0]), set(kept[1])
            self.counts["replans_exact"] = kept[2]
            return None

        # the longest that fits, from twice the policy's down; flown: half of it, at most the
        # policy's (a reserve that just fits leaves the burns before it at the edge of their
        # feasibility, with no time to spare for a correction before the reserve)
        longest = 2 * self.nominal.reserve_nodes
        for _ in range(RESERVE_HALVINGS + 2):
            if longest < 2:
                break
            if flyable(longest) is not None:
                reserve = min(longest // 2, self.nominal.reserve_nodes)
                plan = flyable(reserve)
                if plan is not None:
                    self.policy = self.policy.with_reserve(reserve)
                    self.active = plan
                    return True
                break
            longest //= 2
        self.give_up_reserve()
        return False

    def give_up_reserve(self) -> None:
        """Fly without the time reserve from the first plan on (``policy.reserve_nodes`` 0)."""
        self.ladder[0].set_reserve(0)
        self.policy = self.policy.with_reserve(0)

    def _give_back_reserve(self, x: Array, axis: Array, node: int) -> Plan | None:
        """Rung 0 re-planned from x at ``node`` with its time reserve given back to the plan
        (for good: a margin given up is not retried), where it has no plan with it."""
        self.ladder[0].set_reserve(0)
        self.counts["reserve_released_node"] = node
        return self.ladder[0].replan(x, axis, k_start=node)

    def _flown_at(self, policy: MpcPolicy, plan: Plan, x0: Array, axis: Array) -> Plan | None:
        """``plan`` (from node 0), or its exact twin's, as the ladder of ``policy`` would fly
        it (:meth:`_flyable`, at that policy's pointing rate), if the body can fly it; None if
        not. The ladder is built for the question and the one in use put back (it made the
        nominal plan, and its planners remember it)."""
        kept = dict(self.__dict__)
        try:
            self._build(policy)
            flown = self._flyable(self.ladder[0], plan, x0, axis, 0)
            return None if self._unflyable(flown, 0, axis) else flown
        finally:
            self.__dict__.update(kept)

    def adopt(self, plan: Plan) -> Plan:
        """Fly a first plan made elsewhere from rung 0's planner (a formation's joint plan)."""
        self.rung, self.active, self.active_planner = 0, plan, self.ladder[0]
        return plan

    @property
    def planners(self) -> list[Planner]:
        """Every planner of the ladder (a formation's half-spaces are set on all)."""
        pairs = [*self.halfway_planners.values(), self.untrimmed_halfway]
        return [*self.ladder, *(p for pair in pairs for p in pair)]

    def _margin_refusal(self, plan: Plan, x0: Array, axis: Array) -> Plan:
        """Rung 0's infeasible plan, its message saying that a plan exists only without the
        margins, with rung 0's diagnosis (binding limit, shortest horizon with them)."""
        g, pol = self.ladder[0].scenario.guidance, self.nominal
        diagnosis = Planner(
            self.ladder[0].scenario,
            options=replace(self.ladder[0].options, diagnose=True, suggest_horizon=True),
            respect_initial_attitude=True,
            hold="zoh",
            formation=self.ladder[0].formation,
        ).plan(x0, axis)
        why = " ".join((diagnosis.message or diagnosis.status).split())
        message = (
            "a plan exists only without the closed loop's margins, which keep "
            f"{1 - pol.thrust_fraction:.0%} of a_max and {1 - pol.plan_rate_fraction:.0%} of "
            f"ω_max in reserve, aim at {pol.box_fraction:.0%} of the box and cap the last "
            f"{pol.trim_time_s:.3g} s at {pol.trim_fraction:.2g} a_max to correct execution "
            f"errors (planned with a_max = {g.a_max_mps2:.4g} m/s², ω_max = "
            f"{math.degrees(g.omega_max_rad_s):.3g} deg/s): {why}"
        )
        return replace(
            plan,
            status="infeasible",
            message=message,
            summary={**plan.summary, "status": "infeasible", "message": message},
        )

    def _count_rung(self, rung: int) -> None:
        if rung:
            fb = self.counts["replan_fallbacks"]
            fb[str(rung)] = fb.get(str(rung), 0) + 1

    def predicted_sigma(
        self, node: int, x: Array, covariance: Array, end: Array | None = None
    ) -> Array:
        """1σ of the predicted terminal state (6,) for an estimate x of covariance P at
        ``node``: √diag(Φ P Φᵀ), Φ the active plan's push from the node to t_f, linearized by
        one-sided differences of 1σ along each axis (the push is smooth, and over the
        remaining horizon near-linear at these scales). ``end``: x's own push to t_f, if the
        caller has it (:meth:`update` does)."""
        grid = self.ladder[self.rung].grid
        a, hold = self.active.a, self.active.hold
        base = self._pushed_end(node, x) if end is None else end
        sig = np.sqrt(np.maximum(np.diag(covariance), 0.0))
        phi = np.empty((6, 6))
        for i in range(6):
            if sig[i] == 0.0:
                phi[:, i] = 0.0
                continue
            dx = np.zeros(6)
            dx[i] = sig[i]
            phi[:, i] = (push(grid, x + dx, a, hold, node)[-1] - base) / sig[i]
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", phi, covariance, phi), 0.0))

    def _pushed_end(self, node: int, x: Array) -> Array:
        """The active plan's remaining thrust pushed from x at ``node``: the state at t_f."""
        grid = self.ladder[self.rung].grid
        return push(grid, x, self.active.a, self.active.hold, node)[-1]

    def _boxes_out(self, end: Array) -> float:
        """The terminal error of a state at t_f, in boxes (its worst axis)."""
        return float(np.max(np.abs(end - self.desired_N) / self.box))

    def predicted_miss(self, node: int, x: Array) -> Array:
        """The active plan's remaining thrust pushed from x at ``node``: terminal error (6,)."""
        return self._pushed_end(node, x) - self.desired_N

    def update(
        self, node: int, x: Array, axis: Array, covariance: Array | None = None
    ) -> Plan | None:
        """At a node: keep the active plan (on course, its burns within the body's reach), or
        re-plan from x (estimate) and the body axis.

        ``covariance`` is the estimate's (6, 6), if the navigation has one: before the trim
        phase, a predicted terminal error outside the band by less than its own 1σ, the
        estimate's error carried to t_f (:meth:`predicted_sigma`), is not taken as one. A
        re-plan there would chase the estimate's noise: each turns the body after a
        correction the next estimate takes back. (Measured at twice the default GPS noise,
        draws of seed 2: the runs that missed with the plain band, 9 of 10 land, and 80
        re-plans a run fall to 25.)

        In the trim phase the band is the plain one. The trim phase lasts the filter's
        settling time after the last large burn (:attr:`~formfly.policy.MpcPolicy.trim_time_s`),
        so a predicted error that grows there is mostly the filter revealing that burn's real
        outcome, not noise, and the trim's nodes are the last that can correct it; a chase
        there costs trim-capped thrust only, and the time reserve before the trim has left
        the body time to turn. With the 1σ added, a plan whose predicted error drifts to the
        box's edge is kept until a re-plan is too late (500 draws of seed 3 at twice the
        default GPS noise, this alone changed: 95.8 % land with the 1σ in the trim phase,
        98.4 % without it)."""
        self.calibration.observe(node, x)
        if not 0 < node < self.N - self.policy.final_nodes:
            return None
        self.counts["replan_checks"] += 1
        end = self._pushed_end(node, x)  # (one push serves the miss and its 1σ)
        miss = end - self.desired_N
        band = self.policy.replan_band * self.box
        if covariance is not None and np.any(covariance) and node < self.trim_node:
            band = band + self.predicted_sigma(node, x, covariance, end)
        on_course = np.all(np.abs(miss) <= band)
        # (in the trim phase its own cone keeps re-plans by the axis, and its gate holds off
        # the thrust the body cannot point)
        if self.every_node:
            on_course = False  # (re-plan regardless; counted as a re-plan off course)
        apart = self.keep_apart
        if apart is not None:
            # half-spaces about the active plan against the others' current plans; a plan
            # that now comes too close to one (the other re-planned) is re-planned itself
            own = self.active.x_flown[:, :3]
            if on_course and apart.violations(own, node + 1):
                on_course = False
                self.counts["replans_keep_out"] += 1
        if on_course and (node >= self.trim_node or self.reachable(node, axis)):
            return None
        if apart is not None:  # (set only when a re-plan follows)
            apart.prepare(own, node + 1)
        if on_course:
            self.counts["replans_unreachable"] += 1
        self.counts["replans"] += 1
        started = time.perf_counter()
        try:
            return self._replan(node, x, axis, apart, self._boxes_out(end))
        finally:
            self.replan_times.append(time.perf_counter() - started)

    def _replan(
        self,
        node: int,
        x: Array,
        axis: Array,
        apart: KeepApart | None,
        active_miss: float = math.inf,
    ) -> Plan | None:
        """A re-plan from x at ``node``: the ladder's rungs from the one last used.

        ``active_miss`` is the active plan's predicted terminal error from x, in boxes (inf:
        none given). Where no rung with the box answers, the closest approach (the last rung)
        is weighed against the plan being flown, each as the body can fly it
        (:meth:`_last_resort`).

        An answer of a fallback rung (1–3) that ends no nearer the box than the plan being
        flown, which the body still reaches and can fly, is not flown: that plan is kept
        (``replans_kept_nearer``; the rung is not taken either). Rungs 2 and 3 aim halfway
        between the tightest reachable error and the box's edge, or at the edge, so a plan
        that left the band but still ends inside the box could be replaced by one ending
        nearer the edge (default Monte Carlo of seed 1, draws the plain band re-planned in the
        trim phase: the kept plans predicted at 0.8 of the box, their replacements at 0.95,
        flown to 1.0–1.14). Not in a formation, where the plan being flown may have come too
        close to another's."""
        new = None
        last = len(self.ladder) - 1
        for rung, planner, source in self._rungs(node):
            new = self._rung_plan(rung, planner, source, x, axis, node)
            if rung == last:
                new, kept, miss = self._last_resort(new, node, x, axis, active_miss)
                if kept:
                    # the plan being flown ends nearer the box: it is kept (turned onto the
                    # body's reach where it had left it); a failure of the re-plan, counted,
                    # and the box given up only if that plan misses it too
                    self.counts["replans_kept_active"] += 1
                    self.counts["replan_box_given_up"] += miss > 1.0
                    self.counts["replan_failures"] += 1
                    self.counts["replan_failed_nodes"].append(node)
                    if new is not None:
                        self.active = new
                    return new
            for _ in range(MAX_RESOLVES - 1):
                # (a node the answer entered without a half-space gets one, and it is re-solved)
                if apart is None or new is None or new.a is None:
                    break
                if not apart.entered(new, node + 1):
                    break
                new = planner(x, axis, node)
            if new is not None and new.a is not None:
                if 0 < rung < last and self._nearer_kept(new, node, axis, apart, active_miss):
                    self.counts["replans_kept_nearer"] += 1
                    return None
                self.rung, self.active_planner = rung, source
                self._count_rung(rung)
                break
            new = None
        if new is None:
            self.counts["replan_failures"] += 1
            self.counts["replan_failed_nodes"].append(node)
            return None
        if apart is not None and apart.violations(new.x_flown[:, :3], node + 1):
            # (a softened re-plan that enters the margin: counted; the flight is checked)
            self.counts["replans_keep_out_softened"] += 1
        if self.rung == last:
            # the closest approach: the box is given up on this re-plan (a failure, counted)
            self.counts["replan_box_given_up"] += 1
            self.counts["replan_failures"] += 1
            self.counts["replan_failed_nodes"].append(node)
        self.active = new
        return new

    def _nearer_kept(
        self, new: Plan, node: int, axis: Array, apart: KeepApart | None, active_miss: float
    ) -> bool:
        """Whether the plan being flown, predicted ``active_miss`` boxes out, is kept rather
        than ``new`` (:meth:`_replan`): it ends no farther from the box, the body reaches its
        burns and can fly its turns, and no formation's half-spaces are in play."""
        if apart is not None or self.active is None or self.active.a is None:
            return False
        if new.x_flown is None or active_miss > self._boxes_out(new.x_flown[-1]):
            return False
        return self._active_flyable(node, axis)

    def _active_flyable(self, node: int, axis: Array) -> bool:
        """Whether the body, at ``axis`` at ``node``, reaches the plan being flown's burns and
        can fly its turns (:meth:`reachable`, :meth:`unflyable_turns`)."""
        return self.reachable(node, axis) and not self._unflyable(self.active, node, axis)

    def _as_flown(self, plan: Plan, node: int, x: Array, axis: Array) -> tuple[Plan, float]:
        """``plan`` as the body can fly it from x at ``node``, and its terminal error in boxes.

        A burn the pointing cannot turn the body to in time (:meth:`unflyable_turns`) is
        turned onto the body's reach (:meth:`~formfly.guidance.planner.Planner.
        flyable_projection`, the same chain, rate and slack); the plan's thrusts are then
        pushed from x through the dynamics. Unchanged, ``plan`` itself is returned."""
        a = plan.a
        if self.unflyable_turns(plan, node, axis):
            a = self.ladder[0].flyable_projection(a, axis, node, *self._chain())
        flown = push(self.ladder[self.rung].grid, x, a, plan.hold, node)
        miss = self._boxes_out(flown[-1])
        if a is plan.a:
            return plan, miss
        return replace(plan, a=a, x=flown, x_flown=flown, sigma=None), miss

    def _last_resort(
        self, closest: Plan | None, node: int, x: Array, axis: Array, active_miss: float
    ) -> tuple[Plan | None, bool, float]:
        """The closest approach ``closest`` or the plan being flown, whichever the body can
        fly nearer the box: (the plan to fly, None to keep the active one as it is; whether
        it is the active one; its terminal error in boxes).

        Each is taken as the body can fly it (:meth:`_as_flown`): the closest approach pays
        σ above |a| (fuel is nearly free in it), so the paper's turn limit is slack and it can
        turn between burns faster than the body; the plan being flown may have a burn that
        the body, lagging, no longer reaches. Flown as planned, either can end far from the
        box that the other still reaches:

        * random run 9 of seed 2, node 824 of 1119: every rung infeasible, the closest
          approach 225 boxes out, the plan flown predicted at 0.75 of the box;
        * random run 93 of seed 1, node 565 of 602: the plan flown 0.5 boxes out but a burn
          out of the body's reach, the closest approach 3.6 boxes out as planned and 32 as
          the body can fly it.
        """
        best: tuple[Plan | None, bool, float] = (closest, False, math.inf)
        if closest is not None and closest.a is not None:
            plan, miss = self._as_flown(closest, node, x, axis)
            best = (plan, False, miss)
        if self.active is not None and self.active.a is not None:
            reached = self._active_flyable(node, axis)
            if reached and active_miss <= best[2]:
                return None, True, active_miss
            if not reached:
                plan, miss = self._as_flown(self.active, node, x, axis)
                if miss <= best[2]:
                    return (None if plan is self.active else plan), True, miss
        return best

    def unflyable_turns(self, plan: Plan, node: int, axis: Array) -> int:
        """How many burns of ``plan`` the pointing cannot turn the body to in time.

        The chain of :func:`~formfly.guidance.program.count_unflyable`: from ``axis`` at
        ``node`` to the first burn the policy points at, then from each to the next, at the
        pointing's peak rate (:attr:`slew_rate`), within the program's
        narrowest cone (:data:`~formfly.guidance.program.MIN_CONE`) and the body's tracking
        lag (:meth:`reachable`), in the planners' turn frame. The paper's turn limit (Eq. 41)
        bounds the turn through σ,
        so a plan of the ``wu2010`` relaxation that pays σ above |a| may turn by any angle
        between two smaller burns, and the planner's cones about the axis (:meth:`reachable`)
        do not see it. Reported for the first plan (``first_plan_unflyable_turns``).
        """
        return self.ladder[0].unflyable_turns(plan.a, axis, node, *self._chain())

    def _chain(self) -> tuple[float, float, float]:
        """The pointing's chain of turns (:meth:`unflyable_turns`, :meth:`_as_flown`): the
        turn per node (rad), the thrust above which a node is pointed at (m/s²) and the slack
        (rad): the program's narrowest cone and the body's tracking lag. (Every planner of the
        ladder has the grid's turn frame; rung 0's measures it.)"""
        above, lag = self._pointed_above_and_lag()
        return self.slew_rate * self.scenario.guidance.Ts_s, above, MIN_CONE + lag

    def _pointed_above_and_lag(self) -> tuple[float, float]:
        """The thrust above which a node is pointed at (m/s²), and the body's tracking lag
        (rad): a torque held for T behind a target turning at the pointing's rate trails it
        by about ω_s T / 2, whatever the node period."""
        above = self.policy.pointing_threshold_fraction * self.u_max_mps2
        return above, self.slew_rate * self.scenario.attitude.T_s / 2.0

    def reachable(self, node: int, axis: Array) -> bool:
        """Whether every remaining burn of the active plan lies within reach of the body now.

        Burns are the nodes above the policy's ``pointing_threshold_fraction`` of a_max (the
        ones the body points at); node j is within reach from node k if it lies within
        (j − k + ½) ω_r Ts of ``axis`` (the reachable cones of the planner that made the plan,
        :meth:`Planner.unreachable_nodes`), ω_r the faster of that planner's cone rate and the
        pointing's rate relative to RM (:attr:`slew_rate`): the trigger asks whether the body
        can still fly the plan, and the body turns at the pointing's rate. Rung 0 plans its
        cones at the slower plan rate so that the body, lagging the plan (a slew's ramp, an
        initial rate to take out), catches up with the difference; a trigger at the plan's
        rate took that reserve away at the first node (measured on random run 68 of seed 1:
        the first burn, 52 nodes ahead and 0.4° past the plan-rate cone, was re-planned at 12
        of the first 18 nodes, a node later each time, and the run missed by 42 boxes; with the
        body's rate it lands).

        Parameters
        ----------
        node : int
            The node now, k.
        axis : (3,) array
            Unit body −x axis now, RM.
        """
        return self._within_reach(self.active.a, node, axis, self.active_planner)

    def _within_reach(self, a: Array, node: int, axis: Array, planner: Planner) -> bool:
        """Whether the burns of the node thrusts ``a`` lie within the body's reach of ``axis``
        at ``node`` (:meth:`reachable`, for any plan), in the reachable cones of ``planner``,
        the planner whose plan ``a`` is (its origins after a coast, its trim cap), grown at the
        faster of its rate and the body's. (A plan of rung 3 checked in rung 0's cones was "out
        of reach" at every node while the body flew it on time: random run 9 of seed 1
        re-planned at 417 of its 419 nodes and missed by 61 boxes.)"""
        above, lag = self._pointed_above_and_lag()
        pointed = np.linalg.norm(a, axis=1) > above
        # the planner's own a-posteriori reach check, on the burns the body points at, with the
        # body's tracking lag granted (without it, at Ts = 0.5 s the trigger fired every second
        # node of a slew for 0.1° of lag)
        burns = np.where(pointed[:, None], a, 0.0)
        body = self.slew_rate * self.scenario.guidance.Ts_s
        growth = max(planner.theta_cone, body)
        return planner.unreachable_nodes(burns, axis, node, slack_rad=lag, growth_rad=growth) == 0

    def _rung_plan(
        self,
        rung: int,
        planner: Callable[[Array, Array, int], Plan | None],
        source: Planner,
        x: Array,
        axis: Array,
        node: int,
    ) -> Plan | None:
        """One rung's answer, one the body can fly where one exists (:meth:`_flyable`).

        A rung whose relaxed plan had to be replaced by its exact twin's re-plans with the
        twin first, from the active plan: a relaxed re-plan, linearized about its own last
        plan, would turn the same way again, and plans that alternate between the two
        formulations turn the target attitude back and forth at every node (measured on the
        paper's scenario at N = 150: the body's rate overshot ω_max)."""
        closest = rung == len(self.ladder) - 1  # (the closest approach: the box given up)
        twin = self._twins.get(id(source))
        if not closest and twin is not None and id(twin) in self._sticky:
            if planner == source.replan:
                new = self._twin_plan(twin, source, x, axis, node, self.active.a)
                if new is not None:
                    return new
        new = planner(x, axis, node)
        if new is None or closest:
            return new
        new = self._flyable(source, new, x, axis, node)
        if rung < len(self.ladder) - 2 and self._unflyable(new, node, axis):
            # a plan the body cannot turn to in time is no answer of this rung's margins: the
            # next rung is asked (the physical limits, rung 3, answer whatever they have)
            return None
        return new

    def _unflyable(self, plan: Plan | None, node: int, axis: Array) -> bool:
        """Whether ``plan`` has thrust and burns the pointing cannot turn to in time."""
        return (
            plan is not None and plan.a is not None and self.unflyable_turns(plan, node, axis) > 0
        )

    def _rungs(
        self, node: int
    ) -> list[tuple[int, Callable[[Array, Array, int], Plan | None], Planner]]:
        """The rungs a re-plan at ``node`` tries, in order, from the one last used: (rung, how
        it plans, the planner whose plan it is)."""
        rungs = []
        # the closest approach is no margin: after it, the box is asked for again
        first = min(self.rung, len(self.ladder) - 2)
        for r, p in enumerate(self.ladder):
            if r < first:
                continue
            if r == 0 and p.options.reserve_nodes > 0:
                # rung 0 with its time reserve, then with the reserve given back
                rungs += [(r, p.replan, p), (r, self._give_back_reserve, p)]
                continue
            if r in self.halfway_planners:
                rungs.append((r, partial(self._halfway_plan, r), self.halfway_planners[r][1]))
            if r == len(self.ladder) - 2:
                untrimmed = partial(self._halfway_plan, r, trimmed=False)
                rungs.append((r, untrimmed, self.untrimmed_halfway[1]))
            # rung 2 is the halfway plan alone; rung 3 aims at its edge only after its halfway
            if r != 2:
                rungs.append((r, p.replan, p))
            if r == len(self.ladder) - 2:
                # before the box is given up, the physical limits planned about the plan
                # being flown, then afresh about the natural motion (a re-plan can lose a plan
                # that exists: its linearization, and the goals its reachable cones move to,
                # are those of the rung's own last plan, which may be long stale)
                rungs.append((r, self._active_plan, p))
                rungs.append((r, self._fresh_plan, p))
        return rungs

    def _active_plan(self, x: Array, axis: Array, node: int) -> Plan | None:
        """Rung 3 planned from x at ``node``, linearized about the plan being flown.

        The reachable cones wider than the convex cap move towards the reference's burn
        directions (:func:`~formfly.guidance.program.reachable_cones`). About the flown
        plan, those are the directions the body is already turning to; about a stale plan of
        rung 3's own or the natural motion, they can be directions no plan from here can
        meet, and the program is infeasible where a plan exists (random run 53 of seed 1: at
        node 459 of 646, a slew of 169° left, rung 3's re-plan and its fresh plan were
        infeasible and this plan consistent at its first pass)."""
        if self.active is None or self.active.a is None:
            return None
        return self.ladder[len(self.ladder) - 2].plan(x, axis, node, reference=self.active.a)

    def _fresh_plan(self, x: Array, axis: Array, node: int) -> Plan | None:
        """Rung 3 planned anew from x at ``node``, about the natural motion."""
        return self.ladder[len(self.ladder) - 2].plan(x, axis, node)

    def _halfway_plan(
        self, rung: int, x: Array, axis: Array, node: int, trimmed: bool = True
    ) -> Plan | None:
        """The margins' aim out of reach: aim halfway between the tightest reachable terminal
        error b* (in boxes, the closest approach) and the box's edge, under the limits of
        ``rung`` (2: rung 1's; 3: the physical ones), with the trim phase's cap or (rung 3,
        ``trimmed=False``) without it; None if even b* is out of the box.

        In the trim phase rung 2 aims at b* itself (plus :data:`TIGHT_AIM_SLACK`), and
        halfway only if that has no plan: halfway keeps the fuel and the room that later burns
        need, and no large burn follows the trim. (Default Monte Carlo of seed 1, draws
        re-planned in the trim phase: the halfway plans ended at 0.95–0.98 of the velocity box
        where the tightest aim was a half.) Rung 3 keeps the halfway aim: a plan with no room
        left, at the physical limits, has no turn-rate reserve to be flown with either
        (random run 9 of seed 1: its rung-3 re-plans of the trim phase, aimed at b*, were
        flown further out at each node, 0.79 to 1.32 boxes; aimed halfway, it lands).

        Neither aim is tighter than the nominal policy's (a quarter of the box: aiming nearer
        the centre spends fuel for nothing). A flight with reduced margins aims its rungs 0
        and 1 further out, at 1 − s (1 − ¼), but that is what its first plan gave up to
        exist, not a floor here: held at it, these rungs could not tighten the end game
        (the robustness study's families, the band scaled: 252 of 270 land with that floor,
        257 without)."""
        closest_planner, aim_planner = (
            self.halfway_planners[rung] if trimmed else self.untrimmed_halfway
        )
        closest = closest_planner.replan(x, axis, k_start=node)
        if closest.a is None or closest.x_flown is None:
            return None
        reach = self._boxes_out(closest.x_flown[-1])
        if reach >= 1.0:
            return None
        halfway = 0.5 * (1.0 + reach)
        if rung == 2 and node >= self.trim_node and reach + TIGHT_AIM_SLACK < halfway:
            aim_planner.aim_at(max(self.nominal.box_fraction, reach + TIGHT_AIM_SLACK))
            tight = aim_planner.replan(x, axis, k_start=node)
            if tight.a is not None:
                return tight
        aim_planner.aim_at(max(self.nominal.box_fraction, halfway))
        return aim_planner.replan(x, axis, k_start=node)

    def thrust(self, a_cmd: Array, axis: Array, mass: float, t: float = 0.0) -> float:
        """u = m max(0, a_cmd · axis) / ŝ at time t, zero beyond the pointing gate (the trim
        phase's narrower one from ``t_trim``), at most m a_max.

        ŝ is the thrust scale estimated in flight (:class:`ThrustCalibration`): a thruster
        1 % weak would otherwise leave the fuel-optimal final burn, flown at the edge of the
        margin, short by 1 % — the whole velocity box.
        """
        a_norm = math.sqrt(float(a_cmd @ a_cmd))
        along = float(axis @ a_cmd)
        gate = self.trim_gate if t >= self.t_trim - 1e-9 else self.gate
        if a_norm == 0.0 or along < gate * a_norm:
            return 0.0
        return mass * min(along / self.calibration.scale, self.u_max_mps2)

    def applied(self, node: int, dv_cmd: Array) -> None:
        """The commanded Δv (RM, m/s) of the interval ending at ``node``, for the calibration."""
        self.calibration.commanded(node, dv_cmd)

    @property
    def expected_scale(self) -> float:
        """The thrust the loop expects per unit commanded: the calibrated scale ŝ."""
        return self.calibration.scale


# -- pointing -------------------------------------------------------------------------------------
class Pointing:
    """The target attitude from the active plan (rate: every attitude step).

    Rebuilt on every new plan from the target the body is tracking now (continuity), continuing
    a turn under way if the body is in a burn; nodes at or under ``point_above`` (m/s², the
    policy's ``pointing_threshold_fraction`` of a_max) do not steer it (a re-plan's trickle
    must not turn the body from the real burn), except after the plan's last node above it:
    there the nodes above ``tail_above`` steer it (nothing after them needs the body, and a
    tail flown wherever the body points is flown off its direction node after node).
    """

    def __init__(
        self,
        plan: Plan,
        q0: Array,
        formation: Formation,
        point_above: float,
        slew_rate: float,
        frame_rate: tuple[float, float, float] | None = None,
        tail_above: float | None = None,
    ) -> None:
        self.formation = formation
        self.point_above = point_above
        self.tail_above = tail_above
        self.slew = slew_rate
        self.frame_rate = frame_rate
        self.plan = plan
        self.schedule = PointingSchedule(
            plan.t, plan.a, plan.hold, self.point_above, q0, 0.0, formation, slew_rate,
            frame_rate=frame_rate, tail_above=tail_above,
        )  # fmt: skip
        self._last: tuple[PointingSchedule | None, float, Any] = (None, math.nan, None)

    def burning(self, t: float, dt: float) -> bool:
        """Whether the active plan was burning over the last attitude step."""
        return float(np.linalg.norm(self.plan.thrust_at(t - 0.5 * dt))) > self.point_above

    def retarget(self, plan: Plan, t: float, dt: float) -> None:
        now = self.at(t)
        burning = self.burning(t, dt)
        self.schedule = PointingSchedule(
            plan.t, plan.a, plan.hold, self.point_above, now.q, t, self.formation, self.slew,
            rate_start=now.rate_rm, continue_turn=burning, frame_rate=self.frame_rate,
            tail_above=self.tail_above,
        )  # fmt: skip
        self.plan = plan

    def at(self, t: float):
        # the loop asks for t + T at one step (the mean feedforward) and for the same t at the
        # next (and at a re-plan, of the old schedule): the last answer is kept for its
        # schedule and time, so that each attitude step evaluates the schedule once
        schedule, t_last, state = self._last
        if schedule is not self.schedule or t_last != t:
            state = self.schedule.at(t)
            self._last = (self.schedule, t, state)
        return state


# -- the loop -------------------------------------------------------------------------------------
class FlightSoftware:
    """formfly's side of the loop, its parts stepped at their rates: navigation and attitude
    control at every attitude step T, guidance at every node Ts. The plant is the caller's:
    formfly's :class:`Plant` or Basilisk's (:func:`simulate`), or a Basilisk simulation that
    hosts these parts as its own Python modules (:mod:`formfly.basilisk_modules`).

    At attitude step j (t = jT), in this order: :meth:`navigate` (the plant's state X is
    observed), :meth:`guide` (a re-plan, at a node), :meth:`control` (thrust u, N, along the
    body −x axis, and torque, BF, N m, to hold over the step); once the plant has flown the
    step, :meth:`flown`. Everything is recorded in :attr:`rows` (:data:`TRAJECTORY_COLUMNS`)
    and :attr:`stats`.

    Parameters
    ----------
    scenario, formation, disturbances
        As for :func:`simulate`.
    mode : {"mpc", "open-loop"}
    plant
        What flies the commands: its ``mass``, ``scale`` (the thruster's actual factor) and
        ``thrust_direction`` (for the record).
    X0 : list
        The plant's initial 13-state.
    guidance : MpcGuidance or OpenLoopGuidance, optional
        Made by the caller (default: one of ``mode`` for the scenario) ...
    first : Plan, optional
        ... with its first plan, made by its own planners (default: its ``first_plan``).

    Raises
    ------
    InfeasiblePlan
        No first plan (built with the object).
    """

    def __init__(
        self,
        scenario: Scenario,
        formation: Formation,
        disturbances: Disturbances,
        mode: str,
        plant: Any,
        X0: list,
        guidance: MpcGuidance | OpenLoopGuidance | None = None,
        first: Plan | None = None,
    ) -> None:
        g, att, dep = scenario.guidance, scenario.attitude, scenario.deputy
        self.formation, self.plant = formation, plant
        self.T = T = att.T_s
        self.per_node = round(g.Ts_s / T)
        self.n_steps = g.N * self.per_node
        # the filter's RK4 and the pointing ask for the chief at every half attitude step: one
        # vectorized computation instead of thousands of scalar ones (a perturbed chief)
        formation.tabulate(0.5 * T * np.arange(2 * self.n_steps + 1))
        self.nav = nav = make_navigation(scenario, formation, disturbances)
        #: the last node a correction acts from: the node before the final ones, where no
        #: re-plan follows (the open loop's: its only one, node 0)
        self.correction_node = g.N - FINAL_NODES - 1 if mode == "mpc" else 0
        self.correction_covariance: tuple[float, Array, Array] | None = None
        frame_rate_max = peak_frame_rate(formation, g.t_f_s)
        if guidance is None:
            guidance = (
                MpcGuidance(scenario, formation, frame_rate_max)
                if mode == "mpc"
                else OpenLoopGuidance(scenario, formation)
            )
        self.guidance = guidance
        self.controller = SlidingModeController(
            att.k, att.G, att.epsilon, dep.inertia_kgm2,
            omega_max=g.omega_max_rad_s if att.rate_limit else None,
            torque_max=att.torque_max_Nm,
        )  # fmt: skip
        nav.observe(0.0, X0)
        q_est, _ = nav.attitude(X0)
        if first is not None:  # (a formation's joint plan, made with guidance's own planners)
            self.first = guidance.adopt(first)
        else:
            first = guidance.first_plan(nav.guidance_state(), body_minus_x_axis(q_est))
            self.first = first
        # (after the first plan: flown with reduced margins, its policy is the scaled one; the
        # open loop has no policy of its own and points as the MPC's nominal one would)
        policy = guidance.policy if mode == "mpc" else MpcPolicy.from_scenario(scenario, formation)
        slew = (
            guidance.slew_rate if mode == "mpc" else policy.plan_rate_fraction * g.omega_max_rad_s
        )
        # (the MPC's own frame-rate bounds; the open loop's computed here)
        if mode == "mpc":
            frame_rate = guidance.frame_rate
        else:
            frame_rate = (
                frame_rate_bounds(formation, g.t_f_s) if g.turn_frame == "inertial" else None
            )
        # (the MPC points at its plan's tail after the last pointed node too, down to the
        # planner's own threshold of a burning node)
        self.pointing = Pointing(
            first, dep.q0, formation, policy.pointing_threshold_fraction * g.a_max_mps2, slew,
            frame_rate, tail_above=THRUST_ON_FRACTION * g.a_max_mps2 if mode == "mpc" else None,
        )  # fmt: skip
        self.threshold = first.summary["include_angle_threshold_mps2"]
        self.rows: list[list] = []
        self.stats = {"rate_limited": 0, "torque_limited": 0, "w_peak": 0.0,
                      "thrust_time": 0.0, "pointing_sum": 0.0, "pointing_max": 0.0,
                      "dv": 0.0}  # fmt: skip
        self._dv_node = np.zeros(3)

    def navigate(self, j: int, X: list) -> None:
        """Rate T: observe the plant's state X at step j (the estimate and what the loop sees
        of the attitude)."""
        self._X = X
        self._x_est = self.nav.observe(j * self.T, X)
        self._q, self._w = self.nav.attitude(X)
        self._axis = body_minus_x_axis(self._q)

    def guide(self, j: int) -> None:
        """Rate Ts: at a node, keep the active plan or re-plan (the pointing follows)."""
        node, at_node = divmod(j, self.per_node)
        if at_node == 0 and j < self.n_steps:
            if node == self.correction_node:
                # the estimate's covariance where the last correction acts from (the node
                # limit of the sensor, navigation_limited_hit_probability)
                self.correction_covariance = (j * self.T, self.nav.covariance, self.nav.x)
            new = self.guidance.update(
                node, self.nav.guidance_state(), self._axis, self.nav.covariance
            )
            if new is not None:
                self.pointing.retarget(new, j * self.T, self.T)

    def control(self, j: int) -> tuple[float, Array] | None:
        """Rate T: the torque of the tracker and the thrust along the body axis for step j,
        (u, torque); recorded. None at the last step (recorded, nothing to fly)."""
        T, X, q, axis, plant, stats = self.T, self._X, self._q, self._axis, self.plant, self.stats
        t = j * T
        target = self.pointing.at(t)
        # the torque is held over the step, so its feedforward is the target's mean angular
        # acceleration over the step, not the one at its start: a turn whose rate profile
        # spans a step or two (a node period equal to T, a fast body) would otherwise be
        # accelerated by its peak for a whole step (random run 87 of seed 1, Ts = T = 0.5 s:
        # the body spun at 23 deg/s, five times its omega_max, 1.5 s into the run). For a
        # profile smooth over T the two agree to O(T) of its jerk.
        ahead = self.pointing.at(t + T)
        target = replace(target, omega_dot=(ahead.omega - target.omega) / T)
        w_frame, _ = self.formation.frame_rate(t)
        ctrl = self.controller(q, self._w, target, w_frame)
        stats["rate_limited"] += ctrl.rate_limited
        stats["torque_limited"] += ctrl.torque_limited
        last = j == self.n_steps
        a_cmd = np.zeros(3) if last else self.guidance.active.thrust_at(t + 0.5 * T)
        u = self.guidance.thrust(a_cmd, axis, plant.mass, t)
        a_norm = math.sqrt(float(a_cmd @ a_cmd))
        cos_err = float(axis @ a_cmd) / a_norm if a_norm > 0.0 else 1.0
        on = a_norm > self.threshold
        err = math.degrees(math.acos(min(1.0, max(-1.0, cos_err)))) if on else 0.0
        if u > 0.0 and on:
            stats["thrust_time"] += T
            stats["pointing_sum"] += err * T
            stats["pointing_max"] = max(stats["pointing_max"], err)
        q_true = np.array(X[6:10])
        a_applied = plant.thrust_direction(q_true) * (u * plant.scale / plant.mass)
        body_rate = math.sqrt(X[10] * X[10] + X[11] * X[11] + X[12] * X[12])
        self.rows.append([
            t, *X, *a_applied, *target.q, *target.omega, *ctrl.torque, u * plant.scale, *a_cmd,
            err, math.degrees(ctrl.error_angle), math.degrees(body_rate), *self._x_est,
        ])  # fmt: skip
        if last:
            return None
        node, at_node = divmod(j, self.per_node)
        stats["dv"] += u * plant.scale / plant.mass * T
        self._dv_node = (self._dv_node if at_node else np.zeros(3)) + axis * (u / plant.mass * T)
        if at_node == self.per_node - 1:
            self.guidance.applied(node + 1, self._dv_node)
        self._u = u
        return u, ctrl.torque

    def flown(self, j: int, peak: float) -> None:
        """After the plant has flown step j (its peak body rate, rad/s): the filter moves on
        with the thrust the loop expects (commanded, times the calibrated scale, along the
        estimated axis)."""
        self.stats["w_peak"] = max(self.stats["w_peak"], peak)
        expected = self._u * self.guidance.expected_scale / self.plant.mass
        self.nav.propagate(j * self.T, self.T, self._axis * expected)


def simulate(
    scenario: Scenario,
    *,
    mode: str | None = None,
    step_s: float | None = None,
    kick: tuple[float, Array] | None = None,
    disturbances: Disturbances | None = None,
    progress: Callable[[int, int], None] | None = None,
    formation: Formation | None = None,
    integrator: Integrator | None = None,
) -> RunResult:
    """Fly the scenario in closed loop: the parts of this module, stepped in turn.

    Parameters
    ----------
    scenario : Scenario
    mode : {"mpc", "open-loop"}, optional
        Overrides ``guidance.mode``.
    step_s : float, optional
        Plant step, s (must divide T); default ``simulation.step_s`` or T / 5.
    kick : (t, dx), optional
        At time t (snapped to the next attitude step) add dx (6,: m, m/s) to the relative state —
        an unmodelled disturbance for robustness tests.
    disturbances : Disturbances, optional
        Thrust errors, attitude-knowledge noise, plant-only J2 (Monte Carlo).
    progress : callable, optional
        Called as progress(step, n_steps) after every attitude step.
    formation : Formation, optional
        The dynamics model (default: the scenario's, two-body or μ + J2).
    integrator : callable, optional
        The plant's integrator, with the signature of :func:`rk4_coupled` (its default).

    Returns
    -------
    RunResult
        ``summary["landed"]`` says whether all six axes ended inside the box;
        ``summary["compile_time_s"]`` is the part of the run spent compiling formfly's
        kernels or loading them from numba's disk cache (:func:`compile_timer`): the first
        run of a process pays it, later ones find them in memory (0).

    Raises
    ------
    InfeasiblePlan
        No plan from the initial state, within the physical limits, reaches the box.
    """
    with compile_timer() as compiled:
        result = _fly(scenario, mode, step_s, kick, disturbances, progress, formation, integrator)
    result.summary["compile_time_s"] = compiled.duration if compiled.done else 0.0
    return result


def compile_timer() -> AbstractContextManager[Any]:
    """A context that times numba's compiler lock while it is open: ``.done`` (it was
    taken), ``.duration`` (s). numba takes the lock to compile a kernel for new argument
    types or to load it from the disk cache, never to call compiled code, so the time is
    what a run spent on compilation (numba's event API, ``numba:compiler_lock``; nested
    acquisitions are counted once)."""
    return numba_event.install_listener("numba:compiler_lock", numba_event.TimingListener())


def _fly(
    scenario: Scenario,
    mode: str | None,
    step_s: float | None,
    kick: tuple[float, Array] | None,
    disturbances: Disturbances | None,
    progress: Callable[[int, int], None] | None,
    formation: Formation | None,
    integrator: Integrator | None,
) -> RunResult:
    """:func:`simulate`'s flight."""
    wall0 = time.perf_counter()
    scenario.require_single_deputy(
        "simulate flies one deputy (Scenario.for_deputy), all of them: simulate_formation"
    )
    g, att, dep = scenario.guidance, scenario.attitude, scenario.deputy
    mode = mode or g.mode
    if mode not in ("mpc", "open-loop"):
        raise ValueError(f"mode must be 'mpc' or 'open-loop', not {mode!r}")
    check_memory(scenario, programs=2 if mode == "mpc" else 1)
    formation = formation or Formation.from_scenario(scenario)
    dist = disturbances or Disturbances()
    T = att.T_s
    h = step_s or scenario.simulation.step_s or T / 5.0
    n_sub = max(1, round(T / h))
    per_node = round(g.Ts_s / T)
    n_steps = g.N * per_node

    if scenario.simulation.plant == "basilisk":
        # formfly's parts as Basilisk modules in a Basilisk simulation (formfly.basilisk_modules)
        if kick is not None or integrator is not None:
            raise ValueError("kick and integrator are formfly's plant's, not Basilisk's")
        from formfly.basilisk_modules import hosted_run

        fsw, plant = hosted_run(scenario, formation, dist, mode, n_sub, progress)
    else:
        X = dep.initial_state.tolist()
        plant = Plant(scenario, formation, dist, n_steps, T, n_sub, integrator)
        fsw = FlightSoftware(scenario, formation, dist, mode, plant, X)
        kick_step = None if kick is None else math.ceil(kick[0] / T - 1e-9)
        for j in range(n_steps + 1):
            if kick_step is not None and j == kick_step:
                X[:6] = (np.asarray(X[:6]) + np.asarray(kick[1], dtype=float)).tolist()
            fsw.navigate(j, X)
            fsw.guide(j)
            command = fsw.control(j)
            if command is None:  # (the last step: recorded, not flown)
                break
            X, peak = plant.step(j, X, *command)
            fsw.flown(j, peak)
            if progress is not None:
                progress(j + 1, n_steps)

    guidance, nav, first, rows, stats = fsw.guidance, fsw.nav, fsw.first, fsw.rows, fsw.stats
    traj = np.array(rows)
    desired = formation.desired_state6(traj[:, 0])
    summary = _summary(
        scenario, formation, guidance, nav, first, traj, desired, stats, plant, n_steps, wall0
    )
    summary["navigation_limited_hit_probability"] = navigation_limited_hit_probability(
        scenario, formation, fsw.correction_covariance
    )
    return RunResult(traj, summary, first, desired, scenario)


def navigation_limited_hit_probability(
    scenario: Scenario, formation: Formation, correction: tuple[float, Array, Array] | None
) -> float:
    """The best hit probability the navigation allows for the burns flown: the probability
    that the terminal state lies in the box if the last correction were perfect.

    The last correction acts from the estimate at its node t_c (``correction``: t_c and the
    estimate's error covariance P_c there). Perfect, it puts the *estimated* state on the
    target, so the true terminal error is the estimate's error at t_c carried to t_f without
    fixes, e(t_f) = Φ(t_f, t_c) e(t_c) + the unmodelled acceleration's response, of covariance
    P_f = Φ P_c Φᵀ + Q (:func:`~formfly.navigation.coast_covariance`, the filter's own
    prediction). The probability is that of N(0, P_f) in the box
    (:func:`~formfly.navigation.box_probability`). With perfect navigation it is 1.

    Parameters
    ----------
    scenario : Scenario
    formation : Formation
    correction : (t_c, P_c, x_c) or None
        The node's time, the estimate's covariance and the estimate (the linearization
        point); None (no correction node reached): 1.
    """
    from formfly.navigation import box_probability, coast_covariance

    if correction is None:
        return 1.0
    t_c, P_c, x_c = correction
    q = scenario.navigation.process_noise_m2ps3 if scenario.navigation.sensor != "truth" else 0.0
    P_f = coast_covariance(formation, P_c, t_c, scenario.guidance.t_f_s, q, x_c)
    return box_probability(P_f, scenario.guidance.box)


def _summary(scenario, formation, guidance, nav, first, traj, desired, stats, plant, n_steps,
             wall0) -> dict[str, Any]:  # fmt: skip
    """The run summary (docs/guide.md, "The closed loop"), with the verdict first in ``notes``."""
    g, att = scenario.guidance, scenario.attitude
    err_f = traj[-1, 1:7] - desired[-1]
    box = g.box
    in_box = (np.abs(err_f) <= box).tolist()
    landed = all(in_box)
    plan_dv = first.summary["delta_v_mps"]
    w_peak = stats["w_peak"]
    summary: dict[str, Any] = {
        "landed": landed,
        "terminal_position_error_m": err_f[:3].tolist(),
        "terminal_velocity_error_mps": err_f[3:].tolist(),
        "in_box": in_box,
        "terminal_error_in_boxes": float(np.max(np.abs(err_f) / box)),
        "delta_v_mps": stats["dv"],
        "delta_v_plan_ratio": stats["dv"] / plan_dv if plan_dv > 0 else math.nan,
        "max_body_rate_deg_s": math.degrees(w_peak),
        "omega_max_deg_s": math.degrees(g.omega_max_rad_s),
        "body_rate_exceeds_omega_max": bool(w_peak > g.omega_max_rad_s),
        "max_pointing_error_deg": stats["pointing_max"],
        "mean_pointing_error_deg": (
            stats["pointing_sum"] / stats["thrust_time"] if stats["thrust_time"] > 0 else 0.0
        ),
        "guidance_mode": guidance.mode,
        "margin_scale": getattr(getattr(guidance, "policy", None), "margin_scale", 1.0),
        **guidance.counts,
        "thrust_scale_estimate": getattr(getattr(guidance, "calibration", None), "scale", 1.0),
        "dynamics": "mu+J2" if formation.j2 else "two-body",
        "drag_in_plant": scenario.dynamics.drag,
        "navigation_sensor": nav.sensor,
        "navigation_terminal_position_error_m": nav.error[:3].tolist(),
        "navigation_terminal_velocity_error_mps": nav.error[3:].tolist(),
        "rate_limit": att.rate_limit,
        "rate_limited_steps": stats["rate_limited"],
        "torque_max_Nm": att.torque_max_Nm,
        "torque_limited_steps": stats["torque_limited"],
        "max_torque_Nm": float(np.max(np.abs(traj[:, TRAJECTORY_COLUMNS.index("Tx_Nm") :][:, :3]))),
        "integrator": f"{'Basilisk ' if plant.name == 'basilisk' else ''}RK4, fixed step "
        f"{plant.h:g} s ({plant.n_sub} per attitude step of "
        f"{att.T_s:g} s)",
        "plant": plant.name,
        "attitude_steps": n_steps,
        "wall_time_s": time.perf_counter() - wall0,
        "plan": first.summary,
    }
    if isinstance(guidance, MpcGuidance):
        summary["policy"] = guidance.policy.summary()
        times = guidance.replan_times
        summary["replan_time_median_s"] = float(np.median(times)) if times else None
        summary["replan_time_max_s"] = max(times) if times else None
        axis0 = body_minus_x_axis(scenario.deputy.q0)
        summary["first_plan_unflyable_turns"] = guidance.unflyable_turns(first, 0, axis0)
    if isinstance(nav, FilteredNavigation):
        summary["navigation_terminal_sigma"] = nav.sigma.tolist()
        summary["navigation_mean_nees"] = nav.nees_sum / max(nav.fixes, 1)
    notes = [_verdict(landed, err_f, box, summary["margin_scale"])]
    if summary.get("replan_box_given_up"):
        notes.append(
            f"{summary['replan_box_given_up']} re-plans gave the box up (closest approach)"
        )
    if not landed and summary.get("first_plan_unflyable_turns"):
        notes.append(
            f"the first plan turns faster than the pointing can follow at "
            f"{summary['first_plan_unflyable_turns']} burns (first_plan_unflyable_turns)"
        )
    if summary["body_rate_exceeds_omega_max"]:
        notes.append(
            f"the body turned at up to {summary['max_body_rate_deg_s']:.2f} deg/s, above "
            f"omega_max = {summary['omega_max_deg_s']:g} deg/s"
            + ("" if att.rate_limit else " (attitude.rate_limit = true keeps it under)")
        )
    summary["notes"] = notes
    return summary


def _verdict(landed: bool, err: Array, box: Array, margin_scale: float = 1.0) -> str:
    """One line: landed or missed, and by how much against the box; and whether the loop flew
    with reduced margins (``margin_scale`` < 1)."""
    pos = np.abs(err[:3]) / box[:3]
    vel = np.abs(err[3:]) / box[3:]
    reduced = (
        ""
        if margin_scale >= 1.0
        else f" (flown with REDUCED MARGINS: margin_scale = {margin_scale:.3g} of the nominal, "
        "the largest with a plan)"
    )
    if landed:
        return (
            f"landed: terminal error {pos.max():.0%} of the position box and {vel.max():.0%} of "
            f"the velocity box (worst axes)" + reduced
        )
    return (
        f"MISSED the terminal box: position {np.max(np.abs(err[:3])):.3g} m "
        f"({pos.max():.2g} x the box), velocity {np.max(np.abs(err[3:])) * 1e3:.3g} mm/s "
        f"({vel.max():.2g} x the box)" + reduced
    )

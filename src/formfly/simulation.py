"""The multi-rate closed loop of SPEC §7 (Wu et al. 2010, Fig. 2): plan, point, track, push.

Rates
-----
* orbit control every Ts: the plan (``open-loop``: the initial plan throughout; ``mpc``: a
  re-plan from the current state over the remaining horizon at every node);
* attitude control every T: the target attitude from the plan's thrust directions
  (:class:`~formfly.attitude.PointingSchedule`), the sliding-mode torque, held for T;
* the plant: the coupled 13-state model (Eq. 9–11) with the thrust along the *actual* body −x
  axis, integrated by classical RK4 at a fixed step h (default T / 5 = 0.1 s; the tests show
  that halving it moves the terminal state by far less than a millimetre).

The MPC design (``guidance.mode = "mpc"``), and why:

* **re-plan every Ts** from the current state (perfect navigation), the first thrust constrained
  to within ω_max Ts of the *current* body −x axis (``respect_initial_attitude`` at every
  re-plan), so every commanded direction is reachable; a failed re-plan keeps the last feasible
  plan (counted in ``replan_failures``);
* **a tighter aim** (:data:`MPC_BOX_FRACTION` of the box): execution errors (pointing lag, the
  thrust's turn across a node) have room before they leave the box;
* **attitude feedforward**: the target's ω_e and ω̇_e enter the controller, so the body does not
  lag a turning target by 2ω/k (SPEC §7);
* **magnitude shaped by the pointing error**: the thrust is the projection of the commanded
  acceleration on the actual −x axis, u = m max(0, a_cmdᵀ(−x_b)), and zero beyond
  :data:`POINTING_GATE_DEG`: a misdirected thruster does not spend fuel in the wrong direction,
  and the next re-plan makes up what is missing.

``open-loop`` is the paper's loop: the initial plan, thrust magnitude |a_cmd| along the actual
axis.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formfly.attitude import PointingSchedule, SlidingModeController
from formfly.attitude.pointing import rotated
from formfly.constants import J2_EARTH, R_EARTH
from formfly.core.attitude import attitude_matrix, body_minus_x_axis
from formfly.core.dynamics import _coupled_rhs_one, j2_acceleration
from formfly.core.orbit import rm_matrix
from formfly.geometry import Formation
from formfly.guidance.planner import Plan, Planner, PlanOptions
from formfly.scenario import Scenario

Array = NDArray[np.float64]

#: The MPC re-plans aim at this fraction of the terminal box ...
MPC_BOX_FRACTION = 0.5
#: ... and plan with this fraction of a_max, keeping authority in reserve for the loop.
MPC_THRUST_FRACTION = 0.9
#: Final approach: no re-plans in the last nodes. A re-plan there can only chase navigation
#: noise (a 1 cm position error corrected in one 5 s step is 2 mm/s, five boxes of velocity).
MPC_FINAL_NODES = 4
#: The target attitude turns relative to RM at most at this fraction of ω_max (SPEC §7).
SLEW_RATE_FRACTION = 0.8
#: Nodes below this fraction of a_max do not steer the target attitude.
POINTING_THRESHOLD_FRACTION = 0.05
#: No thrust while the body −x axis is further than this from the commanded direction (mpc).
POINTING_GATE_DEG = 20.0

TRAJECTORY_COLUMNS = [
    "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "q1", "q2", "q3", "q4",
    "wx_radps", "wy_radps", "wz_radps", "ax_mps2", "ay_mps2", "az_mps2",
    "qe1", "qe2", "qe3", "qe4", "wex_radps", "wey_radps", "wez_radps",
    "Tx_Nm", "Ty_Nm", "Tz_Nm",
    "thrust_N", "cmd_ax_mps2", "cmd_ay_mps2", "cmd_az_mps2", "pointing_error_deg",
    "tracking_error_deg", "body_rate_deg_s",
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


@dataclass(frozen=True)
class Disturbances:
    """What reality adds to the paper's model in a closed-loop run (Monte Carlo dispersions).

    All zero/nominal by default. Navigation errors are white, drawn per use: the relative state
    at every re-plan, attitude and rate at every attitude step.
    """

    nav_position_sigma_m: float = 0.0  #: per axis, RM
    nav_velocity_sigma_mps: float = 0.0  #: per axis, RM
    nav_attitude_sigma_rad: float = 0.0  #: per axis, small rotation of the estimate
    nav_rate_sigma_radps: float = 0.0  #: per axis, body
    thrust_scale: float = 1.0  #: actual / commanded thrust magnitude
    thrust_axis_body: tuple[float, float, float] = (-1.0, 0.0, 0.0)  #: actual thrust direction
    j2: bool = False  #: differential J2 on chief and deputy in the plant (planner stays Keplerian)
    seed: int = 0  #: of the navigation-noise stream


# fmt: off
def _rk4_coupled(x: list, u: float, torque: list, t: float, h: float, n: int, chief, mass: float,
                 J: list, J_inv: list, mu: float, axis_b: list | None = None,
                 a_extra: list | None = None) -> tuple[list, float]:
    """n RK4 steps of the coupled model with thrust u and torque held; returns the state and the
    largest inertial body rate seen at the stage points (rad/s). ``axis_b`` and ``a_extra`` as
    in :func:`formfly.core.dynamics._coupled_rhs_one`."""
    w_peak = 0.0
    args = (mass, J, J_inv, mu, axis_b, a_extra)
    for _ in range(n):
        R0, w0, wd0 = chief.radial(t)
        R1, w1, wd1 = chief.radial(t + 0.5 * h)
        R2, w2, wd2 = chief.radial(t + h)
        k1 = _coupled_rhs_one(x, u, torque, R0, w0, wd0, *args)
        k2 = _coupled_rhs_one([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)], u, torque,
                              R1, w1, wd1, *args)
        k3 = _coupled_rhs_one([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)], u, torque,
                              R1, w1, wd1, *args)
        k4 = _coupled_rhs_one([a + h * b for a, b in zip(x, k3, strict=True)], u, torque,
                              R2, w2, wd2, *args)
        x = [a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e)
             for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)]
        t += h
        w_peak = max(w_peak, math.sqrt(x[10] ** 2 + x[11] ** 2 + x[12] ** 2))
    # keep the quaternion on the unit sphere (RK4 drifts by ~1e-12 per step)
    norm = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
    x[6:10] = [c / norm for c in x[6:10]]
    return x, w_peak
# fmt: on


def simulate(
    scenario: Scenario,
    *,
    mode: str | None = None,
    step_s: float | None = None,
    kick: tuple[float, Array] | None = None,
    disturbances: Disturbances | None = None,
    progress: Callable[[int, int], None] | None = None,
    formation: Formation | None = None,
) -> RunResult:
    """Fly the scenario in closed loop (SPEC §7).

    Parameters
    ----------
    scenario : Scenario
    mode : {"mpc", "open-loop"}, optional
        Overrides ``guidance.mode``.
    step_s : float, optional
        RK4 step, s (must divide T); default ``simulation.step_s`` or T / 5.
    kick : (t, dx), optional
        At time t (snapped to the next attitude step) add dx (6,: m, m/s) to the relative state —
        an unmodelled disturbance for robustness tests.
    disturbances : Disturbances, optional
        Navigation noise, thrust errors and J2 in the plant (Monte Carlo).
    progress : callable, optional
        Called as progress(step, n_steps) after every attitude step.
    formation : Formation, optional

    Returns
    -------
    RunResult
    """
    wall0 = time.perf_counter()
    g, att, dep = scenario.guidance, scenario.attitude, scenario.deputy
    mode = mode or g.mode
    if mode not in ("mpc", "open-loop"):
        raise ValueError(f"mode must be 'mpc' or 'open-loop', not {mode!r}")
    formation = formation or Formation.from_scenario(scenario)
    chief = formation.chief
    T = att.T_s
    h = step_s or scenario.simulation.step_s or T / 5.0
    n_sub = max(1, round(T / h))
    h = T / n_sub
    per_node = round(g.Ts_s / T)
    n_steps = g.N * per_node
    mass, mu = dep.mass_kg, formation.mu
    J = dep.inertia_kgm2
    J_l, J_inv_l = J.tolist(), np.linalg.inv(J).tolist()
    controller = SlidingModeController(
        att.k,
        att.G,
        att.epsilon,
        J,
        omega_max=g.omega_max_rad_s if att.rate_limit else None,
        torque_max=att.torque_max_Nm,
    )

    dist = disturbances or Disturbances()
    nav = np.random.default_rng(dist.seed)
    sig_r, sig_v = dist.nav_position_sigma_m, dist.nav_velocity_sigma_mps
    sig_q, sig_w = dist.nav_attitude_sigma_rad, dist.nav_rate_sigma_radps
    axis_b = None if dist.thrust_axis_body == (-1.0, 0.0, 0.0) else list(dist.thrust_axis_body)
    J2 = J2_EARTH if dist.j2 else 0.0

    def estimate_state(x: Array) -> Array:
        if sig_r == 0.0 and sig_v == 0.0:
            return x
        return x + np.r_[nav.normal(0.0, sig_r, 3), nav.normal(0.0, sig_v, 3)]

    def estimate_attitude(q: Array, w: Array) -> tuple[Array, Array]:
        if sig_q == 0.0 and sig_w == 0.0:
            return q, w
        dq = nav.normal(0.0, sig_q, 3)
        q_est = rotated(q, dq / max(np.linalg.norm(dq), 1e-300), float(np.linalg.norm(dq)))
        return q_est, w + nav.normal(0.0, sig_w, 3)

    x0 = estimate_state(np.r_[dep.r0_m, dep.v0_mps])
    fallbacks_ladder: list[Planner] = []
    if mode == "mpc":
        # plan with margins the loop needs: a tighter aim, authority and turning rate in reserve;
        # when they make a re-plan infeasible, give them up one by one
        slow = {"guidance.omega_max_deg_s": math.degrees(g.omega_max_rad_s) * SLEW_RATE_FRACTION}
        margins = scenario.with_overrides(
            {**slow, "guidance.a_max_mps2": g.a_max_mps2 * MPC_THRUST_FRACTION}
        )
        full = scenario.with_overrides(slow)
        quiet = {"suggest_horizon": False, "diagnose": False}

        def mpc_planner(scn: Scenario, **opts: Any) -> Planner:
            return Planner(
                scn,
                options=PlanOptions(**quiet, **opts),
                respect_initial_attitude=True,
                formation=formation,
            )

        planner = mpc_planner(margins, box_fraction=MPC_BOX_FRACTION, solvers=("CLARABEL",))
        fallbacks_ladder = [
            mpc_planner(full, box_fraction=MPC_BOX_FRACTION, solvers=("CLARABEL",)),
            mpc_planner(full),
            mpc_planner(full, objective="miss"),
        ]
    else:
        planner = Planner(scenario, formation=formation)
    q_est0, _ = estimate_attitude(np.asarray(dep.q0), np.asarray(dep.w0_radps))
    first = planner.plan(x0, body_minus_x_axis(q_est0))
    if first.a is None:
        raise InfeasiblePlan(first)
    active = first
    threshold = first.summary["include_angle_threshold_mps2"]
    # the body turns for burns that matter: a trickle of thrust (a re-plan's small correction
    # during a coast) must not turn it away from the next real burn
    point_above = POINTING_THRESHOLD_FRACTION * g.a_max_mps2
    slew = SLEW_RATE_FRACTION * g.omega_max_rad_s
    schedule = PointingSchedule(first.t, first.a, first.hold, point_above, dep.q0, 0.0, chief, slew)

    X = dep.initial_state.tolist()
    rows = []
    replans = failures = 0
    ladder_used: dict[int, int] = {}
    ladder = [planner, *fallbacks_ladder]
    rung_now = 0
    replan_log: list[tuple[int, str, int]] = []
    rate_limited_steps = torque_limited_steps = 0
    w_peak = 0.0
    thrust_time = 0.0
    pointing_sum = 0.0
    pointing_max = 0.0
    dv = 0.0
    gate = math.cos(math.radians(POINTING_GATE_DEG))
    kick_step = None if kick is None else math.ceil(kick[0] / T - 1e-9)

    for j in range(n_steps + 1):
        t = j * T
        if kick_step is not None and j == kick_step:
            X[:6] = (np.asarray(X[:6]) + np.asarray(kick[1], dtype=float)).tolist()
        node, at_node = divmod(j, per_node)
        if mode == "mpc" and at_node == 0 and 0 < node < g.N - MPC_FINAL_NODES:
            replans += 1
            q_now, _ = estimate_attitude(np.array(X[6:10]), np.array(X[10:13]))
            x_now, axis_now = estimate_state(np.array(X[:6])), body_minus_x_axis(q_now)
            # the ladder is sticky: once a margin has been given up it is not retried
            for rung in range(rung_now, len(ladder)):
                new = ladder[rung].replan(x_now, axis_now, k_start=node)
                if new.a is not None:
                    rung_now = rung
                    if rung:
                        ladder_used[rung] = ladder_used.get(rung, 0) + 1
                    break
            replan_log.append((node, new.status, new.summary.get("iterations")))
            if new.a is not None:
                active = new
                now = schedule.at(t)
                schedule = PointingSchedule(
                    new.t,
                    new.a,
                    new.hold,
                    point_above,
                    now.q,
                    t,
                    chief,
                    slew,
                    rate_start=now.rate_rm,
                )
            else:
                failures += 1
        target = schedule.at(t)
        q_true, w_true = np.array(X[6:10]), np.array(X[10:13])
        q, w = estimate_attitude(q_true, w_true)  # what the attitude loop sees
        _, w_o, _ = chief.radial(t)
        ctrl = controller(q, w, target, w_o)
        rate_limited_steps += ctrl.rate_limited
        torque_limited_steps += ctrl.torque_limited
        axis = body_minus_x_axis(q)
        a_cmd = active.thrust_at(t + 0.5 * T) if j < n_steps else np.zeros(3)
        a_norm = float(np.linalg.norm(a_cmd))
        cos_err = float(axis @ a_cmd) / a_norm if a_norm > 0.0 else 1.0
        if mode == "mpc":
            u = mass * max(0.0, float(axis @ a_cmd)) if cos_err >= gate else 0.0
        else:
            u = mass * a_norm
        err = math.degrees(math.acos(min(1.0, max(-1.0, cos_err)))) if a_norm > threshold else 0.0
        if u > 0.0 and a_norm > threshold:
            thrust_time += T
            pointing_sum += err * T
            pointing_max = max(pointing_max, err)
        u_true = u * dist.thrust_scale
        thrust_dir = (
            body_minus_x_axis(q_true)
            if axis_b is None
            else attitude_matrix(q_true).T @ np.asarray(axis_b)
        )
        a_applied = thrust_dir * (u_true / mass)
        rows.append([
            t, *X, *a_applied, *target.q, *target.omega, *ctrl.torque, u_true, *a_cmd, err,
            math.degrees(ctrl.error_angle), math.degrees(float(np.linalg.norm(w_true))),
        ])  # fmt: skip
        if j == n_steps:
            break
        dv += u_true / mass * T
        a_extra = None
        if J2:
            # differential J2 (deputy minus chief), held over the attitude step
            rc, vc = chief.state(t)
            C = rm_matrix(rc, vc)
            rd = rc + C.T @ np.asarray(X[:3])
            dj2 = j2_acceleration(rd, mu, J2, R_EARTH) - j2_acceleration(rc, mu, J2, R_EARTH)
            a_extra = (C @ dj2).tolist()
        X, peak = _rk4_coupled(
            X, u_true, ctrl.torque.tolist(), t, h, n_sub, chief, mass, J_l, J_inv_l, mu, axis_b,
            a_extra,
        )  # fmt: skip
        w_peak = max(w_peak, peak)
        if progress is not None:
            progress(j + 1, n_steps)

    traj = np.array(rows)
    desired = formation.desired_state6(traj[:, 0])
    err_f = traj[-1, 1:7] - desired[-1]
    box = np.r_[[g.box_position_m] * 3, [g.box_velocity_mps] * 3]
    plan_dv = first.summary["delta_v_mps"]
    summary = {
        "terminal_position_error_m": err_f[:3].tolist(),
        "terminal_velocity_error_mps": err_f[3:].tolist(),
        "in_box": (np.abs(err_f) <= box).tolist(),
        "delta_v_mps": dv,
        "delta_v_plan_ratio": dv / plan_dv if plan_dv > 0 else math.nan,
        "max_body_rate_deg_s": math.degrees(w_peak),
        "omega_max_deg_s": math.degrees(g.omega_max_rad_s),
        "body_rate_exceeds_omega_max": bool(w_peak > g.omega_max_rad_s),
        "max_pointing_error_deg": pointing_max,
        "mean_pointing_error_deg": pointing_sum / thrust_time if thrust_time > 0 else 0.0,
        "guidance_mode": mode,
        "replans": replans,
        "replan_failures": failures,
        # re-plans answered by each rung of the fallback ladder: 1 full thrust (aim 50 % of
        # the box), 2 full thrust and box, 3 closest approach; once down, the loop stays down
        "replan_fallbacks": {str(k): v for k, v in sorted(ladder_used.items())},
        "replan_failed_nodes": [n for n, st, _ in replan_log if st != "optimal"],
        "rate_limit": att.rate_limit,
        "rate_limited_steps": rate_limited_steps,
        "torque_max_Nm": att.torque_max_Nm,
        "torque_limited_steps": torque_limited_steps,
        "max_torque_Nm": float(np.max(np.abs(traj[:, TRAJECTORY_COLUMNS.index("Tx_Nm") :][:, :3]))),
        "integrator": f"RK4, fixed step {h:g} s ({n_sub} per attitude step of {T:g} s)",
        "attitude_steps": n_steps,
        "wall_time_s": time.perf_counter() - wall0,
        "plan": first.summary,
    }
    notes = []
    if summary["body_rate_exceeds_omega_max"]:
        notes.append(
            f"the body turned at up to {summary['max_body_rate_deg_s']:.2f} deg/s, above "
            f"omega_max = {summary['omega_max_deg_s']:g} deg/s"
            + ("" if att.rate_limit else " (attitude.rate_limit = true keeps it under)")
        )
    if not all(summary["in_box"]):
        notes.append("the deputy ended outside the terminal box")
    summary["notes"] = notes
    return RunResult(traj, summary, first, desired, scenario)


class InfeasiblePlan(Exception):
    """The initial plan of a run is infeasible; carries the plan (and its message)."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        super().__init__(plan.message or plan.status)

"""The fuel-optimal relative-orbit plan (Wu et al. 2010 §3.1), consistent with the
nonlinear dynamics.

:class:`Planner` (and the one-call :func:`plan`) runs successive linearization: linearize the
relative dynamics about a reference (first the natural motion from the initial state, or,
where the program is infeasible about it, a flight that reaches the target:
:meth:`Planner.reaching_reference`),
discretize exactly, solve the condensed SOCP
(:mod:`formfly.guidance.program`), fly the planned thrust through the *nonlinear* dynamics with
perfect pointing, and repeat about that flown trajectory until the plan is **consistent**:

* the flown terminal state lies inside the terminal box on every axis, and
* it is within a tenth of the box (δ/10, ξ/10) of the plan's own terminal state.

For ``exact`` the loop also updates the include-angle cones from the previous iterate until no
pair of burning nodes exceeds ω_max Δt. Everything the user needs to judge the plan is measured
after the last solve (:func:`measure`).

A :class:`Planner` keeps its grid, its canonicalized program and its last linearization, so a
re-plan from a new state (:meth:`Planner.replan`, the MPC use) is one solve and one check.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.constants import G0
from formfly.core.attitude import body_minus_x_axis
from formfly.core.thrust import angle_between, include_angles, node_weights
from formfly.geometry import Formation
from formfly.guidance.discretize import (
    Discretization,
    Grid,
    condense,
    discretize,
    linear_states,
    n_controls,
    push,
)
from formfly.guidance.keep_out import KeepOut, program_rows
from formfly.guidance.program import (
    BACKENDS,
    INITIAL_CONE_MAX,
    SOLVERS,
    TURN_LIMITS,
    ProgramData,
    ProgramSolution,
    Scaling,
    TurnLimit,
    available_memory_bytes,
    count_unflyable,
    count_unreachable,
    largest_fitting_n,
    least_norm,
    program_memory_bytes,
    project_flyable,
    solve,
)
from formfly.scenario import Scenario, ScenarioError

Array = NDArray[np.float64]

#: A node is "on" (burning) when |a_k| exceeds this fraction of a_max (the plan summary's
#: ``include_angle_threshold_mps2``).
THRUST_ON_FRACTION = 1e-3
#: The exact formulation aims this fraction inside the include-angle limit, so that solver
#: tolerance on its bilinear constraint (≈1e-8 / sin θ rad) cannot count as a violation. Its
#: restoration aims the whole margin inside, its descent half of it: an iterate the
#: restoration brought within its own cones (to the solver's tolerance, ≪ θ EXACT_MARGIN / 2)
#: lies strictly inside the descent's, so that the descent's first pass has a feasible start.
EXACT_MARGIN = 1e-3
#: Price of the exact formulation's cone buffer per unit of ã (the program's objective counts
#: a node at full thrust as 1): start, growth per pass, cap. The buffers only restore a start
#: that breaks the limit (:class:`~formfly.guidance.program.ExactCones`); a price above the
#: fuel a turn faster than ω_max would save ends it. The cap is chosen: on the slow-body
#: plan of tests/test_turn_frame.py (ω_max = 0.5°/s, N = 250) at 3e3 three pairs stayed
#: 0.2 % over the limit through all 30 passes, at 1e4 the limit was met at pass 9 and the
#: plan done at pass 10, and at 3e4 Clarabel and ECOS answered ``optimal_inaccurate`` at
#: pass 8.
EXACT_PENALTY = (1e2, 3.0, 1e4)
#: The exact formulation's descent (hard cones, every pass flyable) is done when its
#: objective changes by less than this fraction between passes: 0.01 % of the fuel, under the
#: 0.1 % the box aim (``box_fraction``) already leaves.
EXACT_OBJECTIVE_TOL = 1e-4
#: Slack of the a-posteriori reachability check of :meth:`Planner.unreachable_nodes`, rad.
REACH_TOLERANCE_RAD = 1e-3
#: Gauss–Newton steps of :meth:`Planner.reaching_reference` at most: a cap, not a tuning.
#: Newton's step converges quadratically once inside the linearization's reach (a 216 km
#: drift reached the box in 3 steps: run 296 of the random study's seed 2 at N = 1208), so
#: a shooting still outside the box after 10 has not entered that reach.
REACH_STEPS = 10
#: Longest horizon the infeasibility diagnosis searches, steps.
HORIZON_SEARCH_MAX = 4000
#: The columns of :meth:`Plan.node_table` (``plan.csv``).
NODE_TABLE_COLUMNS = [
    "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
    "ax_mps2", "ay_mps2", "az_mps2", "sigma_mps2",
]  # fmt: skip


@dataclass
class Plan:
    """A planned maneuver: node thrusts, the plan's states, and what was measured.

    Attributes
    ----------
    status : str
        ``optimal``, ``infeasible``, or the solver's word.
    t : (N + 1,) ndarray
        Node times, s.
    x : (N + 1, 6) ndarray or None
        The plan's states (the discrete linear model), RM, m and m/s.
    x_flown : (N + 1, 6) ndarray or None
        The planned thrust flown through the nonlinear dynamics with perfect pointing.
    desired : (N + 1, 6) ndarray
        Desired relative state at the nodes.
    a : (n, 3) ndarray or None
        Node thrust accelerations, RM, m/s² (n = N for ``zoh``, N + 1 for ``foh``).
    sigma : (n,) ndarray or None
        The program's slack σ_k, m/s².
    hold : str
        ``zoh`` or ``foh``.
    summary : dict
        The plan summary (docs/guide.md, "The plan": files in ``--out``).
    message : str
        For an infeasible plan: which limit binds and the shortest feasible horizon.
    """

    status: str
    t: Array
    x: Array | None
    x_flown: Array | None
    desired: Array
    a: Array | None
    sigma: Array | None
    hold: str
    summary: dict[str, Any]
    message: str = ""
    scenario: Scenario | None = field(default=None, repr=False)
    #: The last linearization (reference, Φ_k, Γ_k) the plan was solved on.
    linearization: Discretization | None = field(default=None, repr=False)
    #: (n, 3, 3) C_RM←I per control: the frame its turn limit is measured in
    #: (:func:`turn_frames`; None: RM)
    turn_frames: Array | None = field(default=None, repr=False)

    def include_angles(self) -> Array:
        """Include angle between consecutive burning nodes, in the frame the plan's turn
        limit is measured in (rad; NaN where either node coasts)."""
        if self.a is None:
            raise ValueError(f"no thrust in a plan with status {self.status!r}")
        a = into_turn_frame(self.turn_frames, self.a)
        return include_angles(a, self.summary["include_angle_threshold_mps2"])

    @property
    def feasible(self) -> bool:
        return self.status == "optimal"

    def thrust_at(self, t: ArrayLike) -> Array:
        """Planned thrust acceleration a(t) per the hold, (..., 3) m/s²; zero outside [t₀, t_f]."""
        if self.a is None:
            raise ValueError(f"no thrust in a plan with status {self.status!r}")
        Ts = self.t[1] - self.t[0]
        if np.ndim(t) == 0:  # (one time, at every attitude step: the same arithmetic on floats)
            s = (float(t) - float(self.t[0])) / float(Ts)
            if not 0.0 <= s < len(self.t) - 1:
                return np.zeros(3)
            k = min(max(math.floor(s), 0), len(self.t) - 2)
            if self.hold == "zoh":
                return self.a[k].copy()
            lam = s - k
            return (1.0 - lam) * self.a[k] + lam * self.a[k + 1]
        t = np.asarray(t, dtype=float)
        s = (t - self.t[0]) / Ts
        k = np.clip(np.floor(s).astype(int), 0, len(self.t) - 2)
        inside = (s >= 0.0) & (s < len(self.t) - 1)
        if self.hold == "zoh":
            out = self.a[k]
        else:
            lam = (s - k)[..., None]
            out = (1.0 - lam) * self.a[k] + lam * self.a[k + 1]
        return np.where(inside[..., None], out, 0.0)

    def node_table(self) -> Array:
        """Rows k = 0 … N of ``plan.csv`` (columns :data:`NODE_TABLE_COLUMNS`): t, x, v, a_k
        (as the hold applies it), σ_k."""
        n_nodes = len(self.t)
        a = np.zeros((n_nodes, 3))
        sigma = np.zeros(n_nodes)
        a[: len(self.a)] = self.a
        sigma[: len(self.sigma)] = self.sigma
        return np.column_stack([self.t, self.x, a, sigma])


def measure(
    a: Array,
    sigma: Array,
    x_flown_N: Array,
    desired_N: Array,
    scenario: Scenario,
    hold: str,
    a_turn: Array | None = None,
) -> dict[str, Any]:
    """The plan summary's measured quantities (docs/guide.md, "The plan"); the include angles
    between the thrusts ``a_turn`` in the turn frame (default ``a``, turns measured in RM)."""
    g = scenario.guidance
    dt = g.Ts_s
    threshold = THRUST_ON_FRACTION * g.a_max_mps2
    theta = include_angles(a if a_turn is None else a_turn, threshold)
    limit = g.omega_max_rad_s * dt
    on = ~np.isnan(theta)
    norms = np.linalg.norm(a, axis=1)
    weights = node_weights(len(sigma), hold)
    dv = float(weights @ norms * dt)  # (delta_v, Eq. 46, on the norms at hand)
    err = x_flown_N - desired_N
    box = _box(scenario)
    return {
        "delta_v_mps": dv,
        "objective_mps": float(weights @ sigma * dt),
        "propellant_kg": scenario.deputy.mass_kg * dv / (scenario.deputy.isp_s * G0),
        "include_angle_max_deg": float(np.degrees(np.max(theta[on]))) if on.any() else 0.0,
        "include_angle_limit_deg": math.degrees(limit),
        "include_angle_violations": int(np.sum(theta[on] > limit)),
        "include_angle_threshold_mps2": threshold,
        "terminal_position_error_m": err[:3].tolist(),
        "terminal_velocity_error_mps": err[3:].tolist(),
        "in_box": (np.abs(err) <= box).tolist(),
        "thrust_max_mps2": float(np.max(norms)),
        "burning_nodes": int(np.sum(norms > threshold)),
    }


def into_turn_frame(R: Array | None, a: Array) -> Array:
    """Node vectors (n, 3) from RM into the turn frame of :func:`turn_frames` (R None: RM)."""
    a = np.asarray(a, dtype=float)
    return a if R is None else np.einsum("kji,kj->ki", R, a)


def turn_frames(
    formation: Formation, t: Array, hold: str, n: int, turn_frame: str
) -> tuple[Array | None, Array | None]:
    """C_RM←I at each control's pointing time and at each node time, I = RM of t[0] held
    inertially; (None, None) for ``turn_frame = "rm"``.

    The body turns inertially at up to ω_max, but RM turns too, at ω_o about its normal (and
    ω_x about the radial with J2): a direction fixed in RM turns inertially at ω_o, and
    a turn in RM of ω_max Ts may need (ω_max + ω_o) Ts of the body. In the turn frame I the
    angle between two nodes' directions is the body's own turn, so the paper's turn limit
    (Eq. 41), the exact cones and the reachable cones written on the program's variables in
    I bound what the body really turns. A zero-order-hold control is pointed at the middle of
    its interval, a first-order one at its node (:mod:`formfly.attitude.pointing`).

    Parameters
    ----------
    formation : Formation
        The chief's motion (two-body or J2).
    t : (N + 1,) array
        Node times, s.
    hold : {"zoh", "foh"}
    n : int
        Number of controls.
    turn_frame : {"inertial", "rm"}

    Returns
    -------
    R : (n, 3, 3) ndarray or None
        v_RM = R_k v_I at control k's pointing time.
    R_nodes : (N + 1, 3, 3) ndarray or None
        The same at the node times.
    """
    if turn_frame == "rm":
        return None, None
    t = np.asarray(t, dtype=float)
    C0 = formation.chief_state(t[:1]).rm_matrix[0]
    Ts = float(t[1] - t[0])
    t_point = t[:n] + (0.5 * Ts if hold == "zoh" else 0.0)
    R = formation.chief_state(t_point).rm_matrix @ C0.T
    R_nodes = formation.chief_state(t).rm_matrix @ C0.T
    return R, R_nodes


def live_data(data: ProgramData) -> ProgramData:
    """The numbers of a re-plan from node k = ``data.k_start`` for the program of its live
    nodes k … n − 1 alone (zoh: node j's thrust acts on interval j only), as from node 0."""
    k = data.k_start
    cut = lambda v: None if v is None else np.asarray(v)[k:]  # noqa: E731
    goal, keep = data.d_goal, data.keep_out
    return replace(
        data,
        G=np.asarray(data.G)[:, 3 * k :],
        k_start=0,
        directions=cut(data.directions),
        burning=cut(data.burning),
        d_goal=goal if goal is None or np.ndim(goal) == 1 else cut(goal),
        burns=cut(data.burns),
        sigma_cap=cut(data.sigma_cap),
        chain_from=None if data.chain_from is None else max(0, data.chain_from - k),
        keep_out=None if keep is None else (np.asarray(keep[0])[:, 3 * k :], keep[1]),
    )


def _padded(solution: ProgramSolution, k: int) -> ProgramSolution:
    """A live-node solution with the k flown nodes in front again, at zero thrust."""
    if solution.a is None:
        return solution
    a, sigma = np.zeros((k + len(solution.a), 3)), np.zeros(k + len(solution.sigma))
    a[k:], sigma[k:] = solution.a, solution.sigma
    return replace(solution, a=a, sigma=sigma)


def node_directions(a: Array, threshold: float) -> Array:
    """Unit thrust direction of every node; a coasting node takes its nearest burn's.

    The axes of the exact formulation's cones. Zero rows where nothing burns at all.
    """
    norms = np.linalg.norm(a, axis=1)
    on = np.flatnonzero(norms > threshold)
    if on.size == 0:
        return np.zeros_like(a)
    nodes = np.arange(len(a))
    after = np.searchsorted(on, nodes)  # the first burn at or after each node ...
    lo, hi = on[np.maximum(after - 1, 0)], on[np.minimum(after, on.size - 1)]
    nearest = np.where(np.abs(nodes - lo) <= np.abs(hi - nodes), lo, hi)  # (a tie: the earlier)
    return a[nearest] / norms[nearest][:, None]


@dataclass(frozen=True)
class PlanOptions:
    """Numerical settings of :func:`plan` (the physics comes from the scenario)."""

    max_iterations: int = 30
    #: RK4 steps per node interval of the discretization and of every push through the
    #: nonlinear dynamics (None: :func:`default_substeps` of the node period).
    substeps: int | None = None
    #: The program aims at this fraction of the terminal box, so that solver tolerance (~1e-6 m
    #: at the box's corner, where fuel-optimal plans end) cannot carry the flown state past it.
    box_fraction: float = 0.999
    scaling: Scaling = field(default_factory=Scaling)
    solvers: tuple[str, ...] = SOLVERS
    #: ``direct`` (the program assembled in conic form, memory linear in N) or ``cvxpy`` (the
    #: reference formulation through CVXPY; memory grows as N²)
    backend: str = BACKENDS[0]
    #: ``fuel`` (the paper's) or ``miss``: the closest approach to the box when it is out of
    #: reach (the closed loop's last resort); its plans are judged on consistency alone.
    objective: str = "fuel"
    #: On infeasibility, say which limit binds (extra solves; the MPC loop skips it) ...
    diagnose: bool = True
    #: ... and search the shortest feasible N (CLI: yes; studies: no).
    suggest_horizon: bool = True
    #: With ``respect_initial_attitude``: node j after the start lies within (j + ½) ω Ts of
    #: the initial axis, the reachable cones growing at this ω, rad/s (None: ω_max).
    cone_rate_radps: float | None = None
    #: With ``respect_initial_attitude``: the nodes the body points at are those above this
    #: thrust, m/s² (None: every burning node); a node after a coast between them is reached
    #: from the burn before the coast (:func:`~formfly.guidance.program.turn_origins`). The
    #: small nodes of a burn's tail leave the wu2010 turn limit slack (σ above |a| costs
    #: little), so the turn that counts is the body's, from the last node it points at.
    pointed_above_mps2: float | None = None
    #: A terminal trim phase: the last ``trim_nodes`` nodes thrust at most ``trim_fraction`` of
    #: a_max, so that the final approach has authority both ways (throttle up or down) and an
    #: execution error in its last intervals is a fraction of one full-thrust interval's.
    trim_nodes: int = 0
    trim_fraction: float = 1.0
    #: A time reserve: the ``reserve_nodes`` nodes before the trim phase (before t_f without
    #: one) coast (at most THRUST_ON_FRACTION of a_max), so that the plan's burns end that
    #: much earlier and the closed loop can give the time back to a late correction
    #: (:attr:`formfly.policy.MpcPolicy.reserve_nodes`). The target is a natural relative
    #: orbit, so a deputy on it at the reserve's start stays on it to t_f.
    reserve_nodes: int = 0
    #: With ``respect_initial_attitude`` and a trim phase: a re-plan that starts inside the
    #: trim phase keeps every node within this angle of the axis the body has now, rad (None:
    #: only the reachable cones). The trim's small thrust leaves the wu2010 turn limit slack
    #: (σ above |a| costs little), so without it a trim plan may zig-zag between nodes by
    #: more than the body can follow in the little time left.
    trim_cone_rad: float | None = None
    #: The relative duality gap at which the solvers stop (None: their settings, 1e-7 of
    #: the objective). The gap bounds how far a plan's fuel is above the optimum; the
    #: feasibility tolerance, and so the terminal box, does not change with it. The closed
    #: loop's plans stop at :data:`formfly.simulation.MPC_GAP_TOLERANCE`.
    gap_tolerance: float | None = None
    #: A shrinking-horizon re-plan starts from the last solve's iterate, its flown nodes
    #: dropped, where the solver takes one (formfly's banded interior point:
    #: :class:`~formfly.guidance.banded.WarmStart`); False: every solve starts cold.
    warm_start: bool = True
    #: Solve the exact formulation with every solver of ``solvers``, those it avoids included
    #: (:attr:`~formfly.guidance.program.TurnLimit.avoid_solvers`): for a bounded number of
    #: passes (the closed loop's twins) a pair left 0.1 % over the limit does not matter, and
    #: formfly's banded solver answers a long horizon in milliseconds where Clarabel takes
    #: a large part of a second.
    exact_any_solver: bool = False


#: The longest RK4 step the plans take in one step a node interval, s: the paper's 5 s node
#: period takes two of 2.5 s, at a local error of order (n h)⁵ ≈ 1e-12 of the state
#: (:mod:`formfly.guidance.discretize`).
SINGLE_STEP_MAX_S = 2.5


def default_substeps(Ts: float) -> int:
    """RK4 steps per node interval: two, as at the paper's Ts = 5 s, or one where a single
    step is no longer than :data:`SINGLE_STEP_MAX_S`. (The closed loop pushes the active
    plan to the horizon's end at every node, O(N) a node: at Ts = 0.5 s two steps of 0.25 s
    spent twice the time for no digit the solver sees.)"""
    return 1 if Ts <= SINGLE_STEP_MAX_S else 2


def keep_out_program_rows(rows: int) -> int:
    """The program's keep-out rows for ``rows`` half-spaces: a few sizes, so that successive
    solves re-use their programs (6, 12, 18, then multiples of 16; with the six terminal
    equations formfly's banded solver takes up to 512, :data:`~formfly.guidance.banded.
    MAX_DENSE_ROWS`, and Clarabel answers beyond)."""
    if rows <= 0:
        return 0
    for size in (6, 12, 18):
        if rows <= size:
            return size
    return 16 * math.ceil(rows / 16)


def _box(scenario: Scenario) -> Array:
    return scenario.guidance.box


@dataclass
class _Run:
    """What one planning call knows besides its solves: start, timing, start state, history."""

    start: float  #: perf_counter at the call
    solve_time: float  #: s, solver alone
    x0: Array
    d0: Array  #: unit body −x axis at the start node
    k_start: int
    history: list[dict[str, Any]]
    #: a pass after the first was infeasible with its reachable cones moved towards the
    #: previous pass's directions, and feasible with those nodes left free (the diagnosis)
    moved_cones_infeasible: bool = False
    #: what the first pass linearized about: ``natural-motion`` (zero thrust),
    #: ``reaching`` (:meth:`Planner.reaching_reference`, after an infeasible pass about the
    #: natural motion) or ``previous-plan`` (the caller's reference)
    first_reference: str = "natural-motion"

    def times(self) -> dict[str, float]:
        return {"solve_time_s": self.solve_time, "plan_time_s": time.perf_counter() - self.start}


@dataclass
class _Solve:
    """One solve of the successive linearization and what it was solved on."""

    solution: ProgramSolution | None
    disc: Discretization | None
    tmap: Any
    x_flown: Array | None  #: its thrust flown through the nonlinear dynamics
    consistent: bool


class Planner:
    """The fuel-optimal planner of one scenario on one node grid, built once, solved many times.

    Parameters
    ----------
    scenario : Scenario
    t0 : float
        Time of node 0, s since the scenario epoch; the grid is t0 + k Ts, k = 0 … N.
    formulation, hold, respect_initial_attitude : optional
        Override ``guidance.relaxation``, ``guidance.control_hold`` and
        ``guidance.respect_initial_attitude``.
    options : PlanOptions, optional
    formation : Formation, optional
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        t0: float = 0.0,
        formulation: str | None = None,
        hold: str | None = None,
        respect_initial_attitude: bool | None = None,
        options: PlanOptions | None = None,
        formation: Formation | None = None,
    ) -> None:
        g = scenario.guidance
        scenario.require_single_deputy(
            "plan one deputy (Scenario.for_deputy), or all with formfly.plan_formation"
        )
        self.scenario = scenario
        self.options = options or PlanOptions()
        self.formulation = formulation or g.relaxation
        if self.formulation not in TURN_LIMITS:
            raise ValueError(
                f"formulation must be one of {tuple(TURN_LIMITS)}, not {self.formulation!r}"
            )
        #: the formulation's object: its constraints, and how the planner iterates with it
        self.turn = TURN_LIMITS[self.formulation]
        self.hold = hold or g.control_hold
        self.respect = (
            g.respect_initial_attitude
            if respect_initial_attitude is None
            else respect_initial_attitude
        )
        self.formation = formation or Formation.from_scenario(scenario)
        substeps = self.options.substeps or default_substeps(g.Ts_s)
        self.grid = Grid.build(self.formation, g.Ts_s, g.N, t0, substeps)
        self.desired = self.formation.desired_state6(self.grid.t)
        self.box = _box(scenario)
        self.theta_max = g.omega_max_rad_s * g.Ts_s
        rate = self.options.cone_rate_radps
        self.theta_cone = self.theta_max if rate is None else rate * g.Ts_s
        self.n = n_controls(g.N, self.hold)
        self.threshold = THRUST_ON_FRACTION * g.a_max_mps2
        #: ``guidance.turn_frame``: the frame the program measures turns in
        self.turn_frame = g.turn_frame
        #: (n, 3, 3) C_RM←I at each node's pointing time and (N + 1, 3, 3) at the node times,
        #: I the RM frame of node 0 held inertially (None: turns measured in RM)
        self._R, self._R_nodes = turn_frames(self.formation, self.grid.t, self.hold, self.n,
                                             g.turn_frame)  # fmt: skip
        self._sigma_cap = None
        self._chain_from = None  # the trim phase's first node: its burn followed node by node
        self._caps()
        self._last: tuple[Array, int] | None = None  # (a, k_start) of the last plan
        self._warm: tuple[tuple, Any] | None = None  # (shape, iterate) of the last solve
        self._last_tmap = None
        #: A formation's keep-out half-spaces on this deputy's node positions
        #: (:mod:`formfly.guidance.keep_out`), set by the caller before a plan; None: none.
        self.keep_out: KeepOut | None = None

    def _caps(self) -> None:
        """Each node's thrust cap, a fraction of a_max: the trim phase's, and the planner's
        coast threshold (THRUST_ON_FRACTION) over the time reserve before it
        (PlanOptions.trim_nodes, reserve_nodes)."""
        o = self.options
        self._sigma_cap = None
        self._chain_from = None
        if o.trim_nodes <= 0 and o.reserve_nodes <= 0:
            return
        self._sigma_cap = np.ones(self.n)
        trim = max(0, self.n - o.trim_nodes)
        if o.trim_nodes > 0:
            self._sigma_cap[trim:] = o.trim_fraction
            self._chain_from = trim
        # (a coast by the planner's own measure, THRUST_ON_FRACTION of a_max, not a cap of
        # zero: the banded interior point keeps its cones' interiors, and a cone of none
        # left its duality gap no bound on the objective, 2.6e-4 above the optimum at 1e-4)
        self._sigma_cap[max(0, trim - o.reserve_nodes) : trim] = THRUST_ON_FRACTION

    def set_reserve(self, nodes: int) -> None:
        """Coast the ``nodes`` nodes before the trim phase in the next solves
        (PlanOptions.reserve_nodes; 0: give the reserve back to the plan)."""
        nodes = max(0, int(nodes))
        if nodes != self.options.reserve_nodes:
            self.options = replace(self.options, reserve_nodes=nodes)
            self._caps()
            self._warm = None  # (the last iterate burns where the new caps forbid it)

    def _keep_out_data(self, data: ProgramData, disc: Discretization, x0: Array) -> None:
        """The keep-out half-spaces of the nodes still to fly, as rows of this linearization."""
        keep = self.keep_out
        if keep is None or not len(keep):
            return
        live = keep.nodes > disc.k_start
        if not live.all():
            keep = KeepOut(keep.nodes[live], keep.normals[live], keep.bounds[live],
                           keep.others[live], keep.soft)  # fmt: skip
        if len(keep):
            M, h = program_rows(disc, x0, keep)
            if self._R is not None:  # (rows on the thrusts in the turn frame, as G's)
                K = len(h)
                M = np.einsum("rki,kij->rkj", M.reshape(K, self.n, 3), self._R).reshape(K, -1)
            data.keep_out = (M, h)

    def remember(self, plan: Plan) -> None:
        """Take ``plan`` (one of this planner's, from node 0) as the last: the next
        :meth:`replan` linearizes about it and starts cold (a formation's joint plan keeps the
        plan of its cheapest sweep, which need not be the last solved)."""
        if plan.a is None or plan.linearization is None:
            return
        disc = plan.linearization  # (from node 0: the joint plan's plans all are)
        self._last, self._last_tmap, self._warm = (plan.a, 0), (disc, condense(disc)), None

    # -- the turn frame ------------------------------------------------------------------------
    def to_turn_frame(self, a: Array) -> Array:
        """Node vectors (n, 3) from RM into the frame the program measures turns in."""
        return into_turn_frame(self._R, a)

    def from_turn_frame(self, a: Array) -> Array:
        """Node vectors (n, 3) from the turn frame back into RM."""
        return a if self._R is None else np.einsum("kij,kj->ki", self._R, a)

    def axis_to_turn_frame(self, d: Array, k: int) -> Array:
        """A direction in RM at node time t_k, in the turn frame."""
        d = np.asarray(d, dtype=float)
        return d if self._R_nodes is None else self._R_nodes[k].T @ d

    def unflyable_turns(
        self, a: Array, d0: Array, k_start: int, growth: float, pointed_above: float,
        tolerance: float,
    ) -> int:  # fmt: skip
        """:func:`~formfly.guidance.program.count_unflyable` of node thrusts ``a`` (RM) from the
        axis ``d0`` (RM) at node ``k_start``, both taken into this planner's turn frame: how
        many burns above ``pointed_above`` a body turning ``growth`` rad a node cannot point
        at in time, within ``tolerance`` rad."""
        a_turn, axis = self.to_turn_frame(a), self.axis_to_turn_frame(d0, k_start)
        return count_unflyable(a_turn, axis, k_start, growth, pointed_above, tolerance)

    def flyable_projection(
        self, a: Array, d0: Array, k_start: int, growth: float, pointed_above: float,
        tolerance: float,
    ) -> Array:  # fmt: skip
        """:func:`~formfly.guidance.program.project_flyable` of node thrusts ``a`` (RM) from
        the axis ``d0`` (RM) at node ``k_start``, in this planner's turn frame: the thrusts
        (RM) with every burn the body cannot point at in time turned onto its reach."""
        a_turn, axis = self.to_turn_frame(a), self.axis_to_turn_frame(d0, k_start)
        turned = project_flyable(a_turn, axis, k_start, growth, pointed_above, tolerance)
        return self.from_turn_frame(turned)

    def _shape(self, n: int, form: str, data: ProgramData) -> tuple:
        shape = (n, self.hold, form, self.respect, self.options.objective)
        if data.keep_out is None:
            return shape
        soft = bool(self.keep_out is not None and self.keep_out.soft)
        return (*shape, keep_out_program_rows(len(data.keep_out[1])), soft)

    # -- one solve -------------------------------------------------------------------------------
    def _data(
        self,
        tmap,
        x_start: Array | None,
        form: str,
        d0: Array,
        k_start: int,
        previous: Array | None,
        exact_pass: int,
        chain: bool = False,
        descent: bool = False,
    ) -> ProgramData:
        g = self.scenario.guidance
        successive = TURN_LIMITS[form].successive  # (exact: margins, and the last iterate's axes)
        # every direction the program compares across nodes is in the turn frame: the map
        # from the thrusts to the terminal state takes them there (G_k C_RM←I,k), and the axis
        # now and the previous iterate's directions are brought into it
        G = tmap.G
        if self._R is not None:
            G = np.einsum("rki,kij->rkj", G.reshape(6, self.n, 3), self._R).reshape(6, -1)
        d0 = self.axis_to_turn_frame(d0, k_start)
        if previous is not None:
            previous = self.to_turn_frame(previous)
        data = ProgramData(
            G=G,
            offset=tmap.offset(x_start) - self.desired[-1],
            box=self.box * self.options.box_fraction,
            a_max=g.a_max_mps2,
            theta_max=(
                (self._descent_limit() if descent else self.theta_max * (1.0 - EXACT_MARGIN))
                if successive
                else self.theta_max
            ),
            dt=g.Ts_s,
            d0=d0,
            k_start=k_start,
            d_goal=self._goals(previous),
            burns=self._burns(previous),
            # the exact formulation's margin applies to the cones too: a chain of nodes at
            # the cones' edges is a chain of include angles at the limit
            theta_cone=self.theta_cone * (1.0 - EXACT_MARGIN) if successive else self.theta_cone,
            cone_cap=self._cone_cap(k_start),
            sigma_cap=self._sigma_cap,
            # the trim's chained cones follow this plan's own previous iterate only: a stale
            # reference's trim directions could make infeasible a program the next iterate
            # satisfies
            chain_from=self._chain_from if chain else None,
            buffered=not descent,
        )
        if successive:
            data.directions = node_directions(previous, self.threshold)
            data.burning = np.linalg.norm(previous, axis=1) > self.threshold
            data.penalty = min(EXACT_PENALTY[0] * EXACT_PENALTY[1] ** exact_pass, EXACT_PENALTY[2])
        return data

    def _goals(self, a: Array | None) -> Array | None:
        """Each node's direction in thrusts a (a coast: its nearest burn's), for the cones."""
        if a is None or not self.respect:
            return None
        return node_directions(np.asarray(a, dtype=float), self.threshold)

    def _burns(self, a: Array | None) -> Array | None:
        """Unit directions of the burning nodes of thrusts a (zero rows: coasting)."""
        if a is None or not self.respect:
            return None
        a = np.asarray(a, dtype=float)
        norms = np.linalg.norm(a, axis=1)
        above = self.options.pointed_above_mps2
        on = norms > (self.threshold if above is None else max(above, self.threshold))
        return np.where(on[:, None], a / np.maximum(norms, 1e-300)[:, None], 0.0)

    def _cone_cap(self, k_start: int) -> float | None:
        """The trim phase's cap on the reachable cones, if this solve starts inside it."""
        o = self.options
        in_trim = o.trim_nodes > 0 and k_start >= self.n - o.trim_nodes
        return o.trim_cone_rad if in_trim else None

    def unreachable_nodes(
        self,
        a: Array,
        d0: Array,
        k_start: int = 0,
        slack_rad: float = 0.0,
        growth_rad: float | None = None,
    ) -> int:
        """Burning nodes further than the body can turn by then: from d₀, or, after a coast,
        from the burn before it (:func:`~formfly.guidance.program.count_unreachable`, the
        cones of :func:`~formfly.guidance.program.reach_angles` and
        :func:`~formfly.guidance.program.turn_origins`).

        Zero unless ``respect_initial_attitude``: then a plan is flyable from the start only
        without such nodes, and the successive linearization iterates until there are none.
        ``slack_rad`` widens every cone beyond the solver's tolerance (the closed loop's
        trigger grants the body its tracking lag); ``growth_rad`` is the cones' turn per node
        (default the planner's own, :attr:`theta_cone`; the trigger's is the body's).
        """
        if not self.respect:
            return 0
        above = self.options.pointed_above_mps2
        # (the reach is never narrower than the program's MIN_CONE floor, a ray having no
        # interior: at a node period under 2 MIN_CONE / ω_p, 1.6 s at the paper's rates, a
        # check without it found every plan's first burn out of reach, so that the successive
        # linearization never became consistent and ran all its iterations, 30 solves a plan.
        # Cones narrowed to the half step in the program instead made the paper loop at
        # Ts = 0.5 s re-plan at nearly every node and miss: the floor absorbs the tracker's
        # lag. 1 mrad of slack: the solver's tolerance on a cone face, 1e-7 of a_max, is an
        # angle of 1e-7 / (|a_k| / a_max) on small nodes.)
        a, d0 = self.to_turn_frame(a), self.axis_to_turn_frame(d0, k_start)
        return count_unreachable(
            a, d0, k_start, self.theta_cone if growth_rad is None else growth_rad,
            self._cone_cap(k_start), self.threshold,
            self.threshold if above is None else max(above, self.threshold), self._chain_from,
            REACH_TOLERANCE_RAD + slack_rad,
        )  # fmt: skip

    def _solve(self, data: ProgramData, form: str) -> ProgramSolution:
        o = self.options
        k = data.k_start
        avoid = () if o.exact_any_solver else TURN_LIMITS[form].avoid_solvers
        solvers = tuple(name for name in o.solvers if name not in avoid) or o.solvers
        if k > 0 and self.hold == "zoh" and o.backend == "direct":
            # shrinking horizon: the nodes already flown are no variables of the program (a
            # direct program of n − k nodes is built in a fraction of a millisecond) ...
            shape = self._shape(self.n - k, form, data)
            # ... and it starts from the last solve's iterate, its flown nodes dropped
            # (banded.WarmStart: the first plan, at k = 0, always starts cold)
            warm = self._warm if o.warm_start else None
            if warm is not None and (warm[0][1:] != shape[1:] or warm[0][0] < shape[0]):
                warm = None
            solution = solve(shape, live_data(data), o.scaling, solvers, backend="direct",
                             gap_tolerance=o.gap_tolerance, warm=warm)  # fmt: skip
            self._keep(shape, solution)
            return self._in_rm(_padded(solution, k))
        shape = self._shape(self.n, form, data)
        solution = solve(shape, data, o.scaling, solvers, backend=o.backend,
                         gap_tolerance=o.gap_tolerance)  # fmt: skip
        self._keep(shape, solution)
        return self._in_rm(solution)

    def _in_rm(self, solution: ProgramSolution) -> ProgramSolution:
        """The answer's thrusts in RM (the program's are in the turn frame)."""
        if solution.a is None or self._R is None:
            return solution
        return replace(solution, a=self.from_turn_frame(solution.a))

    def _keep(self, shape: tuple, solution: ProgramSolution) -> None:
        """Keep an answer's iterate for the next re-plan to start from (or forget the last)."""
        if solution.status == "optimal" and solution.iterate is not None:
            self._warm = (shape, solution.iterate)
        elif solution.status == "optimal":
            self._warm = None

    def _include_angles(self, a: Array) -> Array:
        """Each burning node's angle to the burn before it, in the turn frame (NaN: none)."""
        return include_angles(self.to_turn_frame(a), self.threshold)

    def _violations(self, theta: Array) -> int:
        """How many of the include angles ``theta`` exceed the limit."""
        return int(np.nansum(theta > self.theta_max))

    def _descent_limit(self) -> float:
        """The exact descent's pair limit: half of :data:`EXACT_MARGIN` inside θ."""
        return self.theta_max * (1.0 - 0.5 * EXACT_MARGIN)

    # -- the successive linearization --------------------------------------------------------------
    def plan(
        self,
        x0: ArrayLike | None = None,
        initial_axis: ArrayLike | None = None,
        k_start: int = 0,
        reference: ArrayLike | None = None,
    ) -> Plan:
        """Plan from state x0 at node ``k_start`` to the terminal box, consistent (module doc).

        Parameters
        ----------
        x0 : (6,) array_like, optional
            State at node ``k_start`` (RM, m, m/s); default the scenario's r₀, v₀.
        initial_axis : (3,) array_like, optional
            Body −x axis in RM at that node, for ``respect_initial_attitude``; default that of q̄₀.
        k_start : int
            First node still to fly; earlier node thrusts are held at zero.
        reference : (n, 3) array_like, optional
            Node thrusts to linearize about first (a previous plan); default none: the natural
            motion, and if the program is infeasible about it, :meth:`reaching_reference`
            (the summary's ``first_reference`` says which).

        Returns
        -------
        Plan
        """
        start = time.perf_counter()
        scn = self.scenario
        x0 = (
            np.r_[scn.deputy.r0_m, scn.deputy.v0_mps] if x0 is None else np.asarray(x0, dtype=float)
        )
        d0 = self._initial_axis(initial_axis)
        if reference is not None:
            return self._finish(*self._successive(start, x0, d0, k_start, reference, True))
        run, chosen = self._successive(start, x0, d0, k_start, np.zeros((self.n, 3)), False)
        first_pass_infeasible = (
            not run.history
            and chosen.solution is not None
            and chosen.solution.status == "infeasible"
        )
        # an infeasible first pass about the natural motion is no proof: that motion may drift
        # hundreds of km from the target (run 296 of the random study's seed 2 at N = 1100:
        # 188 km in 5.5 h on an e = 0.09 orbit), and the model's second-order error there alone
        # put the least peak thrust that reaches the box 3.7 % above a_max. The verdict is the
        # one about a trajectory that ends at the target.
        reach = self.reaching_reference(x0, k_start) if first_pass_infeasible else None
        if reach is not None:
            again, chosen = self._successive(start, x0, d0, k_start, reach, False)
            again.solve_time += run.solve_time
            again.first_reference = "reaching"
            run = again
        return self._finish(run, chosen)

    def reaching_reference(self, x0: ArrayLike, k_start: int = 0) -> Array | None:
        """Node thrusts whose flight through the nonlinear dynamics ends at the target.

        Gauss–Newton shooting: from no thrust, each step adds the least-norm thrust that
        cancels the flown terminal miss under the dynamics linearized about the last flight
        (the 6 × 6 normal matrix of the terminal map, in the program's units: the
        :class:`~formfly.guidance.program.Scaling` weights), until the miss is inside the
        terminal box. The thrust bound is ignored: the reference is only where the program
        linearizes, and the program bounds the thrust. Newton converges quadratically once its
        step is inside the linearization's reach, so a reference that is not in the box after
        :data:`REACH_STEPS` steps will not be; the nearest flight found is returned.

        Parameters
        ----------
        x0 : (6,) array_like
            State at node ``k_start`` (RM, m, m/s).
        k_start : int
            First node still to fly; earlier nodes stay at zero thrust.

        Returns
        -------
        (n, 3) ndarray or None
            RM, m/s²; None when the natural motion already ends inside the box (it is the
            reference then).
        """
        x0 = np.asarray(x0, dtype=float)
        P = self.options.scaling.state_weights()
        box = P * self.box
        a = np.zeros((self.n, 3))
        best: tuple[float, Array] | None = None
        for step in range(REACH_STEPS + 1):
            x = push(self.grid, x0, a, self.hold, k_start)
            miss = P * (x[-1] - self.desired[-1])
            size = float(np.max(np.abs(miss) / box))  # (in boxes)
            if step == 0 and size <= 1.0:
                return None
            if not np.isfinite(size):
                break
            if best is None or size < best[0]:
                best = (size, a.copy())
            if size <= 1.0:
                break
            tmap = condense(discretize(self.grid, x, a, self.hold, k_start))
            G = P[:, None] * tmap.G[:, 3 * k_start :]
            a[k_start:] += least_norm(G, -miss).reshape(-1, 3)
        return None if best is None else best[1]

    def _successive(
        self,
        start: float,
        x0: Array,
        d0: Array,
        k_start: int,
        reference: ArrayLike,
        from_plan: bool,
    ) -> tuple[_Run, _Solve]:
        """The successive linearization from ``reference`` (node thrusts): a previous plan's
        (``from_plan``: its directions draw the first pass's cones and its turn limit starts
        the exact formulation's passes) or one only to linearize about (the natural motion's
        zero thrust, :meth:`reaching_reference`'s): the first pass is then drawn as from no
        thrust at all."""
        grid, hold = self.grid, self.hold
        a_ref = np.array(reference, dtype=float)
        a_ref[:k_start] = 0.0
        x_ref = push(grid, x0, a_ref, hold, k_start)
        solve_time = 0.0
        solution: ProgramSolution | None = None
        history: list[dict[str, Any]] = []
        consistent = False
        moved_cones = False
        exact_pass = 0
        descent = False  # (exact: an iterate met the limit; the cones drop their buffers)
        best: tuple | None = None
        for iteration in range(1, self.options.max_iterations + 1):
            disc = discretize(grid, x_ref, a_ref, hold, k_start)
            tmap = condense(disc)
            # exact: the first pass (from no reference) is the paper's relaxation, for the axes
            form = self.formulation
            if self.turn.successive and solution is None and not from_plan:
                form = self.turn.start_from
            previous = (
                solution.a
                if solution is not None
                else (a_ref if from_plan else np.zeros_like(a_ref))
            )
            data = self._data(tmap, None, form, d0, k_start, previous, exact_pass,
                              chain=solution is not None, descent=descent)  # fmt: skip
            self._keep_out_data(data, disc, x0)
            exact_pass += TURN_LIMITS[form].successive
            solution = self._solve(data, form)
            solve_time += solution.solve_time_s
            if descent and solution.status != "optimal":
                # the pair cones hold the last iterate, but the rest of the program moved
                # with it (the dynamics relinearized about it, against a box it meets at its
                # edge; the reachable cones drawn from its burns): with buffers the pass is
                # feasible again, and the restoration goes on
                data.buffered, descent = True, False
                solution = self._solve(data, form)
                solve_time += solution.solve_time_s
            if solution.status != "optimal":
                if (
                    best is not None
                    and TURN_LIMITS[form].successive
                    and history[-1]["formulation"] == form
                ):
                    # a pass with buffers is feasible whatever its start: a failure after an
                    # earlier exact pass is numerical (Clarabel's and ECOS's
                    # optimal_inaccurate), and the passes before it stand
                    solution = best[1].solution
                    break
                if solution.status == "infeasible" and self.options.diagnose:
                    moved_cones = self._moved_cones_infeasible(data, form)
                break
            x_flown = push(grid, x0, solution.a, hold, k_start)
            gap = x_flown[-1] - tmap.terminal_state(solution.a)
            consistent = self._consistent(x_flown[-1], gap)
            consistent &= self.unreachable_nodes(solution.a, d0, k_start) == 0
            theta = self._include_angles(solution.a) if self.turn.limits_turn else None
            violations = 0 if theta is None else self._violations(theta)
            # (the descent starts from an iterate inside its cones: every pair within them)
            inside = theta is not None and not np.any(theta > self._descent_limit())
            descent = descent or (TURN_LIMITS[form].successive and inside)
            history.append(_history_row(iteration, form, solution, gap, violations, consistent))
            if TURN_LIMITS[form].successive:
                history[-1]["cone_buffers"] = bool(data.buffered)
            rank = (not consistent, violations, solution.objective)
            if best is None or rank < best[0]:
                best = (rank, _Solve(solution, disc, tmap, x_flown, consistent))
            a_ref, x_ref = solution.a, x_flown
            if self._done(history, form, consistent, violations, solution.objective):
                break
        if best is not None and solution.status == "optimal":
            chosen = best[1]
        else:  # the last solve failed: report it (no thrust)
            chosen = _Solve(solution, None, None, None, False)
        first = "previous-plan" if from_plan else "natural-motion"
        run = _Run(start, solve_time, x0, d0, k_start, history, moved_cones, first)
        return run, chosen

    def _moved_cones_infeasible(self, data: ProgramData, form: str) -> bool:
        """Whether an infeasible pass is feasible with its reachable cones drawn as the first
        pass draws them, from the axis alone: without the goals that move the cones past the
        convex cap towards the previous pass's directions, and without the burns a node after
        a coast is reached from (:func:`~formfly.guidance.program.reachable_cones`,
        :func:`~formfly.guidance.program.turn_origins`). Then those cones, not the
        linearization, lost the plan. One more solve, on the diagnosis's path only."""
        # (a pass from no previous plan has zero rows: nothing drawn from a plan)
        if not (np.any(data.d_goal) or np.any(data.burns)):
            return False
        return self._solve(replace(data, d_goal=None, burns=None), form).status == "optimal"

    def aim_at(self, box_fraction: float) -> None:
        """Aim the next solves at this fraction of the terminal box (PlanOptions.box_fraction)."""
        self.options = replace(self.options, box_fraction=float(box_fraction))

    def replan(
        self,
        x0: ArrayLike,
        initial_axis: ArrayLike | None = None,
        k_start: int = 0,
    ) -> Plan:
        """Re-plan from a new state, re-using the last linearization (the MPC step).

        One solve with the new start mapped through the stored transition Ψ, one nonlinear
        check; only if that plan is not consistent does it fall back to :meth:`plan` from the
        last thrusts.
        """
        if self._last is None or self.turn.successive:
            ref = None if self._last is None else self._last[0]
            return self.plan(x0, initial_axis, k_start, reference=ref)
        start = time.perf_counter()
        x0 = np.asarray(x0, dtype=float)
        d0 = self._initial_axis(initial_axis)
        a_last, k_last = self._last
        disc, tmap = self._last_tmap
        if k_start != k_last:
            # shift the stored linearization to the new start node: same Φ, Γ, re-condensed
            disc = type(disc)(
                disc.hold,
                disc.x_ref,
                disc.a_ref,
                disc.Phi,
                disc.Gamma_minus,
                disc.Gamma_plus,
                k_start,
            )
            tmap = condense(disc)
        data = self._data(tmap, x0, self.formulation, d0, k_start, a_last, 0)
        self._keep_out_data(data, disc, x0)
        solution = self._solve(data, self.formulation)
        if solution.status != "optimal":
            return self.plan(x0, initial_axis, k_start, reference=a_last)
        x_flown = push(self.grid, x0, solution.a, self.hold, k_start)
        gap = x_flown[-1] - tmap.terminal_state(solution.a, x0)
        consistent = self._consistent(x_flown[-1], gap)
        consistent &= self.unreachable_nodes(solution.a, d0, k_start) == 0
        if not consistent:
            return self.plan(x0, initial_axis, k_start, reference=solution.a)
        theta = self._include_angles(solution.a)
        row = _history_row(1, self.formulation, solution, gap, self._violations(theta), True)
        run = _Run(
            start, solution.solve_time_s, x0, d0, k_start, [{**row, "reused_linearization": True}]
        )
        return self._finish(run, _Solve(solution, disc, tmap, x_flown, consistent))

    # -- helpers ---------------------------------------------------------------------------------
    def _initial_axis(self, initial_axis: ArrayLike | None) -> Array:
        """Unit body −x axis at the start node: the given one, or that of the scenario's q̄₀."""
        d0 = (
            body_minus_x_axis(self.scenario.deputy.q0)
            if initial_axis is None
            else np.asarray(initial_axis, float)
        )
        return d0 / np.linalg.norm(d0)

    def _consistent(self, x_flown_N: Array, gap: Array) -> bool:
        in_box = self.options.objective == "miss" or np.all(
            np.abs(x_flown_N - self.desired[-1]) <= self.box
        )
        return bool(in_box and np.all(np.abs(gap) <= self.box / 10.0))

    def _done(self, history, form, consistent, violations, objective) -> bool:
        if not self.turn.successive:
            return consistent
        previous = history[-2]["objective_mps"] if len(history) > 1 else math.inf
        settled = abs(previous - objective) <= EXACT_OBJECTIVE_TOL * objective
        return consistent and TURN_LIMITS[form].successive and violations == 0 and settled

    def _finish(self, run: _Run, chosen: _Solve) -> Plan:
        """The :class:`Plan` of one planning call: the chosen solve, measured, or the failure."""
        solution = chosen.solution
        base = {
            "formulation": self.formulation,
            "control_hold": self.hold,
            "turn_frame": self.turn_frame,
            "respect_initial_attitude": self.respect,
            "N": self.scenario.guidance.N,
            "Ts_s": self.scenario.guidance.Ts_s,
            "t0_s": float(self.grid.t[run.k_start]),
            "k_start": run.k_start,
            "iterations": len(run.history)
            + (solution is not None and solution.status != "optimal"),
            "box_fraction": self.options.box_fraction,
            "solver": solution.solver if solution else None,
            "solver_attempts": [list(x) for x in solution.attempts] if solution else [],
            "warm_started": bool(solution.warm_started) if solution else False,
            "history": run.history,
            "first_reference": run.first_reference,
        }
        if solution is None or solution.status != "optimal":
            return self._failed_plan(run, solution, base)
        return self._solved_plan(run, chosen, base)

    def _failed_plan(self, run: _Run, solution: ProgramSolution | None, base: dict) -> Plan:
        status = solution.status if solution else "solver_error"
        message = ""
        kept_apart = self.keep_out is not None and len(self.keep_out) > 0
        if status == "infeasible" and kept_apart:
            # (the diagnosis's probes have no keep-out: they would blame something else)
            message = "no plan that keeps the keep-out half-spaces"
        elif status == "infeasible" and self.options.diagnose:
            message = self.diagnose_infeasible(run.x0, run.d0, run.k_start,
                                               run.moved_cones_infeasible)  # fmt: skip
        elif status != "infeasible":
            tried = ", ".join(f"{s} {w}" for s, w in (solution.attempts if solution else []))
            message = (
                f"no solver returned a plan that meets its own constraints ({tried or status}): "
                "a numerical failure, not a proof of infeasibility"
            )
        summary = {"status": status, **base, "message": message, **run.times()}
        return Plan(
            status, self.grid.t, None, None, self.desired, None, None, self.hold, summary,
            message, self.scenario,
        )  # fmt: skip

    def _solved_plan(self, run: _Run, chosen: _Solve, base: dict) -> Plan:
        solution, disc = chosen.solution, chosen.disc
        self._last = (solution.a, run.k_start)
        self._last_tmap = (disc, chosen.tmap)
        x_plan = linear_states(disc, run.x0, solution.a)
        x_flown = chosen.x_flown
        # (in the turn frame: the angles the body turns, the axis at k_start held there)
        a_turn = self.to_turn_frame(solution.a)
        measured = measure(
            solution.a,
            solution.sigma,
            x_flown[-1],
            self.desired[-1],
            self.scenario,
            self.hold,
            a_turn=a_turn,
        )
        burning = np.flatnonzero(np.linalg.norm(solution.a, axis=1) > self.threshold)
        d0_turn = self.axis_to_turn_frame(run.d0, run.k_start)
        first_angle = (
            math.degrees(angle_between(a_turn[burning[0]], d0_turn)) if burning.size else 0.0
        )
        gap = x_flown[-1] - x_plan[-1]
        status, message = "optimal", ""
        if self.turn.successive and measured["include_angle_violations"]:
            status = "not_converged"
            message = (
                f"the exact formulation did not reach zero include-angle violations in "
                f"{len(run.history)} iterations (best: {measured['include_angle_violations']})"
            )
        summary = {
            "status": status,
            **measured,
            **base,
            "message": message,
            "consistent": chosen.consistent,
            "consistency_position_m": gap[:3].tolist(),
            "consistency_velocity_mps": gap[3:].tolist(),
            "first_burn_node": int(burning[0]) if burning.size else None,
            "first_burn_angle_from_initial_axis_deg": first_angle,
            **run.times(),
        }
        return Plan(
            status, self.grid.t, x_plan, x_flown, self.desired, solution.a, solution.sigma,
            self.hold, summary, message, self.scenario, disc, self._R,
        )  # fmt: skip

    # -- infeasibility -----------------------------------------------------------------------------
    def feasible_once(
        self,
        x0: Array,
        d0: Array,
        k_start: int = 0,
        formulation: str | None = None,
        respect: bool | None = None,
        cached: bool = True,
    ) -> bool:
        """Whether one linearization is feasible (no iterations): about the natural motion, and
        if not, about :meth:`reaching_reference` (as :meth:`plan`'s first pass).

        ``cached=False`` compiles a program used once and dropped (the horizon search's
        probes, of other sizes: kept, they would add up in memory)."""
        form = formulation or self.formulation
        form = TURN_LIMITS[form].start_from or form
        respect = self.respect if respect is None else respect
        shape = (self.n, self.hold, form, respect, "fuel")
        o = self.options

        def feasible_about(a_ref: Array) -> bool:
            x_ref = push(self.grid, x0, a_ref, self.hold, k_start)
            tmap = condense(discretize(self.grid, x_ref, a_ref, self.hold, k_start))
            data = self._data(tmap, None, form, d0, k_start, None, 0)
            answer = solve(shape, data, o.scaling, o.solvers, cached=cached, backend=o.backend,
                           gap_tolerance=o.gap_tolerance)  # fmt: skip
            return answer.status == "optimal"

        if feasible_about(np.zeros((self.n, 3))):
            return True
        reach = self.reaching_reference(x0, k_start)
        return reach is not None and feasible_about(reach)

    def diagnose_infeasible(
        self, x0: Array, d0: Array, k_start: int = 0, moved_cones: bool = False
    ) -> str:
        """One line: which limit binds, and the shortest feasible horizon at the given Ts.

        ``moved_cones``: the pass that failed was feasible with its goal-moved reachable
        cones left free (:meth:`_moved_cones_infeasible`), which the message then blames."""
        g = self.scenario.guidance
        if moved_cones:
            return (
                f"no feasible plan for N = {g.N}, Ts = {g.Ts_s:g} s: the reachable cones drawn "
                "from the first pass's thrust directions (moved towards them past the convex "
                f"cap of {math.degrees(INITIAL_CONE_MAX):g} deg, or reached from its burns "
                "after a coast) admit no plan, though the cones drawn from the axis alone "
                "admit one; a longer horizon, a faster body "
                "(guidance.omega_max_deg_s) or an initial attitude nearer the first burns may "
                "plan"
            )
        if self.feasible_once(x0, d0, k_start):
            # every diagnosis below is one linearization (feasible_once): here that program is
            # feasible, and only the plan's own (successive) linearization lost the box
            return (
                f"no feasible plan for N = {g.N}, Ts = {g.Ts_s:g} s: the program is feasible "
                "linearized once (about the natural motion, or a flight that reaches the "
                "target), but not about the plan's own trajectory "
                "(the successive linearization moved the box out of reach); a longer horizon "
                "or a smaller maneuver may plan"
            )
        if self.respect and self.feasible_once(x0, d0, k_start, respect=False):
            binds = "the initial-attitude limit (guidance.respect_initial_attitude = true) binds"
        elif self.turn.limits_turn and self.feasible_once(x0, d0, k_start, TurnLimit.name, False):
            binds = (
                f"the thrust-direction rate limit (guidance.omega_max_deg_s = "
                f"{math.degrees(g.omega_max_rad_s):g}) binds; without it the box is reachable"
            )
        else:
            binds = (
                f"the thrust bound (guidance.a_max_mps2 = {g.a_max_mps2:g}) binds: no thrust "
                f"within it reaches the box in t_f = {g.t_f_s:g} s"
            )
        text = f"no feasible plan for N = {g.N}, Ts = {g.Ts_s:g} s: {binds}"
        if self.options.suggest_horizon and k_start == 0:
            n_min = shortest_feasible_horizon(self, x0, d0)
            if n_min is None:
                limit = horizon_search_limit()
                text += f"; no horizon up to N = {limit} is feasible" + (
                    " (longer ones would not fit in memory)" if limit < HORIZON_SEARCH_MAX else ""
                )
            else:
                text += (
                    f"; shortest feasible horizon at Ts = {g.Ts_s:g} s: N = {n_min} "
                    f"(t_f = {n_min * g.Ts_s:g} s)"
                )
        return text


def _history_row(
    iteration: int,
    form: str,
    solution: ProgramSolution,
    gap: Array,
    violations: int,
    consistent: bool,
) -> dict[str, Any]:
    """What one solve of the successive linearization measured (the summary's ``history``)."""
    return {
        "iteration": iteration,
        "formulation": form,
        "solver": solution.solver,
        "objective_mps": solution.objective,
        "gap_position_m": float(np.max(np.abs(gap[:3]))),
        "gap_velocity_mps": float(np.max(np.abs(gap[3:]))),
        "include_angle_violations": violations,
        "consistent": consistent,
    }


def _size(n_bytes: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes / 1e6:.2g} MB"


def check_memory(scenario: Scenario, programs: int = 1, backend: str = BACKENDS[0]) -> None:
    """Refuse, before anything is allocated, a horizon whose programs would not fit in memory.

    Parameters
    ----------
    scenario : Scenario
    programs : int
        Programs of N nodes the caller builds (``plan``: 3, its own and an infeasibility
        diagnosis's two; the MPC: 2, its fuel and its closest-approach programs).
    backend : str
        How the programs reach the solver (:data:`~formfly.guidance.program.BACKENDS`).

    Raises
    ------
    ScenarioError
        On ``guidance.N``, with the estimate (:func:`program_memory_bytes`), the memory
        available and the largest N that fits.
    """
    N = scenario.guidance.N
    need = program_memory_bytes(N, programs, backend)
    # (a float estimate before anything of size N exists: any N gets an answer)
    have = available_memory_bytes()
    if have is not None and need > have:
        grows = "N²" if backend == "cvxpy" else "N"
        fits = largest_fitting_n(have, programs, backend)
        raise ScenarioError(
            "guidance.N",
            N,
            f"planning needs about {_size(need)} of memory (it grows as {grows}), more than "
            f"the {_size(have)} available; N ≤ {fits} fits (a longer guidance.Ts_s keeps t_f "
            "with fewer nodes)",
        )


def horizon_search_limit() -> int:
    """The longest horizon the search probes: :data:`HORIZON_SEARCH_MAX`, or less if a
    program that long would not fit in the memory available now."""
    have = available_memory_bytes()
    return HORIZON_SEARCH_MAX if have is None else min(HORIZON_SEARCH_MAX, largest_fitting_n(have))


def shortest_feasible_horizon(planner: Planner, x0: Array, d0: Array) -> int | None:
    """Smallest N at the scenario's Ts whose program is feasible: doubling, then bisection.

    Each probe is one linearization (:meth:`Planner.feasible_once`): about the natural motion,
    and where that is infeasible, about a trajectory that reaches the target.
    """
    scn = planner.scenario

    def ok(N: int) -> bool:
        probe = Planner(
            scn.with_overrides({"guidance.N": N}),
            t0=planner.grid.t0,
            formulation=planner.formulation,
            hold=planner.hold,
            respect_initial_attitude=planner.respect,
            options=planner.options,
            formation=planner.formation,
        )
        return probe.feasible_once(x0, d0, cached=False)

    limit = horizon_search_limit()
    lo, hi = scn.guidance.N, scn.guidance.N
    while not ok(hi):
        if hi >= limit:
            return None
        lo, hi = hi, min(hi * 2, limit)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def plan(
    scenario: Scenario,
    *,
    x0: ArrayLike | None = None,
    t0: float = 0.0,
    initial_axis: ArrayLike | None = None,
    formulation: str | None = None,
    hold: str | None = None,
    respect_initial_attitude: bool | None = None,
    options: PlanOptions | None = None,
    formation: Formation | None = None,
) -> Plan:
    """Plan the fuel-optimal maneuver of a scenario, consistent with the nonlinear dynamics.

    The one-call form of :class:`Planner`: ``formfly.plan(load_scenario("wu2010"))``.

    Parameters
    ----------
    scenario : Scenario
    x0 : (6,) array_like, optional
        Start state (RM, m and m/s) at ``t0``; default the scenario's r₀, v₀.
    t0 : float
        Start time, s since the scenario epoch; the horizon ends N Ts after it.
    initial_axis : (3,) array_like, optional
        Body −x axis in RM at ``t0``; default that of the scenario's q̄₀.
    formulation, hold, respect_initial_attitude : optional
        Override ``guidance.relaxation``, ``guidance.control_hold``,
        ``guidance.respect_initial_attitude``.
    options : PlanOptions, optional
    formation : Formation, optional

    Returns
    -------
    Plan
        ``plan.status`` is ``optimal``, ``infeasible`` (with ``plan.message``),
        ``not_converged`` (exact formulation), or the solver's word.
    """
    # the plan's program, and on infeasibility the diagnosis's two (other formulation, no cones)
    o = options or PlanOptions()
    check_memory(scenario, programs=3 if o.diagnose else 1, backend=o.backend)
    planner = Planner(
        scenario,
        t0=t0,
        formulation=formulation,
        hold=hold,
        respect_initial_attitude=respect_initial_attitude,
        options=options,
        formation=formation,
    )
    return planner.plan(x0, initial_axis)

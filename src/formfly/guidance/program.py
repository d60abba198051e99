"""The fuel-optimal second-order cone program (Wu et al. 2010, §3.1), built once, re-solved.

Formulation, scaling and solver choice are separate steps:

1. **Scaling** (:class:`Scaling`): thrust in units of a_max, the terminal position in units of
   ``length_m`` (100 m) and velocity in ``velocity_mps`` (0.1 m/s). Interior-point solvers then
   see numbers of order one whatever the scenario; ECOS and QOCO reach ``optimal`` only so.
2. **Formulation**, written twice: :class:`ConicProgram` assembles it directly in the conic
   form the solvers take (its sparsity pattern built once per shape; memory linear in n; the
   default), and :class:`SocpProgram` is the same program as a CVXPY problem whose data enter
   as :class:`cvxpy.Parameter` (DPP), the readable reference (its compilation grows as n²).
   Both get their numbers from :func:`scaled_numbers`, and a test holds them equal:

   * variables ã_k = a_k / a_max (3 per node), σ̃_k = σ_k / a_max;
   * |ã_k| ≤ σ̃_k ≤ 1                                                    (Eq. 23–26)
   * |P (G ã + h)| ≤ box, per axis: the condensed dynamics and terminal box  (Eq. 19–20)
   * ``wu2010``: |[(√3/2)(ã_k − ã_{k−1}); ½(ã_k + ã_{k−1})]| ≤ √(1 − κ/2)(σ̃_{k−1} + σ̃_k)/√2,
     κ = cos(ω_max Δt)                                                   (Eq. 29–41)
   * ``exact``: both nodes of a pair within ω_max Δt / 2 of the bisector b of their directions
     in the previous iterate, |(I − bbᵀ) ã| ≤ tan(ω_max Δt / 2) bᵀ ã (successive
     convexification from inside, :class:`ExactCones`): every answer meets the include-angle
     limit itself, and the planner iterates until the fuel settles;
   * ``none``: no direction-rate limit (the fuel lower bound);
   * optionally (``respect_initial_attitude``) cos((k+½) ω_max Δt)|ã_k| ≤ d₀ᵀ ã_k for the first
     nodes (while the half-angle is at most 89°): node k lies in the cone the body can reach
     from its initial −x axis d₀ by t_{k+1}; a node after a coast, in the cone it can reach
     from the burn before the coast (:func:`turn_origins`);
   * nodes before ``k_start`` (already flown, in a re-plan) are held at zero;
   * several deputies: keep-out half-spaces n̂ᵀ r_k ≥ b on node positions, each a dense row
     M a + h ≥ 0 of the condensed program (:mod:`formfly.guidance.keep_out`), optionally
     softened at :data:`KEEP_OUT_PENALTY` per unit entered;
   * objective Σ_k w_k Δt σ̃_k (Eq. 46), w_k = 1 (``zoh``) or the trapezoid's (``foh``).

3. **Solver** (:func:`solve`): Clarabel first; on anything but a clean ``optimal`` or
   ``infeasible`` the same scaled problem goes to a second conic solver (ECOS), called
   directly on the same (A, b, q) or through CVXPY. The answer says which solver answered.
   The direct program calls its solvers through one registry, :data:`CONIC_SOLVERS`
   (Clarabel, ECOS, QOCO; :func:`register_solver` adds one), named in
   ``PlanOptions.solvers``.
"""

from __future__ import annotations

import inspect
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from numba import njit
from numpy.typing import NDArray

from formfly.core.thrust import node_weights

Array = NDArray[np.float64]

FORMULATIONS = ("wu2010", "none", "exact")  # (their objects: TURN_LIMITS)
#: ``fuel``: Σ σ (the paper's); ``miss``: the smallest terminal error (in boxes), when the box
#: itself cannot be reached (the closed loop's last resort).
OBJECTIVES = ("fuel", "miss")
#: The initial-attitude cones stop at this half-angle: the set of directions within more than
#: 90° of an axis is not convex.
INITIAL_CONE_MAX = math.radians(89.0)
#: The narrowest reachable cone, rad: a numerical floor, not a pointing tolerance. The cone
#: ‖a‖ cos r ≤ d·a has the interior t² − ‖x‖² = tan² r (d·a)² in its second-order form; at
#: r = 1e-3 that is 1e-6 of the thrust squared, a hundred times Clarabel's feasibility
#: tolerance (1e-8), so an interior-point solver still sees a cone and not a ray. Above it
#: the cones are what the body reaches, ½ ω Ts by the middle of the first node: a floor in
#: degrees (it was 0.5°) let a slow body's plan put its first node a whole node's turn from
#: the axis (random run 17 of seed 2, 0.21°/s and 3 s nodes: 0.49° against the 0.30° the
#: body turns by mid-node), and the body flew every burn half a node behind the plan.
MIN_CONE = 1e-3
#: Weight of the fuel (per node, in a_max Δt) against the miss (in boxes) in ``miss``.
MISS_FUEL_WEIGHT = 1e-3
#: An answer whose constraint residuals exceed this (program units: 1e-5 of the thrust unit,
#: 1 mm, 1 µm/s) is not a plan, whatever the solver's status (:func:`constraints_hold`) ...
VIOLATION_TOL = 1e-5
#: ... nor one whose fuel objective is below the Δv it commands by more than this, m/s.
OBJECTIVE_TOL_MPS = 1e-6
#: Price of a softened keep-out (``keep_out_soft``) per program unit of length (100 m), in
#: the fuel objective's units (a_max Δt per node): 1 m inside the half-spaces costs as much as
#: 10 nodes at full thrust (0.1 m/s at the paper's a_max and Ts), above what keeping out costs
#: (a plan sent 27 m round a point pays 0.6 m/s, 0.02 m/s per metre): an exact penalty, where
#: the half-spaces can be met they are (tested), and the program stays scaled (1e4 was as
#: exact, but with it one deputy of the J2 + GPS family of docs/formation.md missed).
KEEP_OUT_PENALTY = 1e3
#: The status of an answer the solver called optimal that fails :func:`constraints_hold`.
CONSTRAINTS_VIOLATED = "constraints_violated"
#: Solvers tried in order; the first is the default, the next ones the fallback. ``BANDED``,
#: formfly's own interior point on the program's node band (:mod:`formfly.guidance.banded`),
#: answers 2–3× faster than Clarabel; where it does not solve (a program with no interior,
#: or one it cannot certify infeasible), Clarabel answers, then ECOS. Through CVXPY
#: (``backend = "cvxpy"``) the names CVXPY does not know are skipped.
SOLVERS = ("BANDED", "CLARABEL", "ECOS")
#: Solver settings. In program units (100 m, 0.1 m/s, a_max) a feasibility tolerance of 1e-7 is
#: 10 µm and 10 µm/s at the terminal box — 5000 and 40 times inside it. Clarabel's default 1e-8
#: stalls at ~5e-8 on the terminal rows (a box 5e-5 of the drift it must cancel) and reports
#: "almost solved" on feasible, well-posed plans.
SOLVER_OPTIONS: dict[str, dict[str, float]] = {
    "CLARABEL": {
        "tol_feas": 1e-7,
        "tol_gap_abs": 1e-7,
        "tol_gap_rel": 1e-7,
        "equilibrate_enable": False,
    },
    "QOCO": {"abstol": 1e-7, "reltol": 1e-7},
}
#: Each solver's name for its relative duality-gap tolerance, which a plan may set apart from
#: the others (:attr:`~formfly.guidance.planner.PlanOptions.gap_tolerance`): the closed loop's
#: re-plans stop at a looser gap, the feasibility tolerance kept.
GAP_SETTING = {"CLARABEL": "tol_gap_rel", "ECOS": "reltol", "QOCO": "reltol"}


#: Memory of planning through the direct program (:class:`ConicProgram`), bytes per node and
#: program: its coefficients (about 60 per node), the solver's factorization and the planner's
#: per-node arrays. Measured peak resident memory of a plan (``wu2010``, initial-attitude cones
#: on) above the interpreter's: 0.16 GB at N = 6400 and 0.62 GB at N = 25 600, i.e. 24 kB per
#: node; 40 kB bounds it with room.
PROGRAM_BYTES_PER_NODE = 40e3
#: The same through CVXPY (``backend = "cvxpy"``), bytes per n²: CVXPY's DPP map from the
#: parameters to the solver's matrices grows as n² (its restructuring of the cone rows builds
#: index arrays of variables × parameters entries). Measured peak of a plan: 0.67 GB at
#: N = 400 and 2.2 GB at N = 800; 3.2 kB n² bounds both.
CVXPY_BYTES_PER_NODE_SQUARED = 3.2e3
#: The interpreter, numpy, CVXPY and matplotlib before any program, bytes.
BASE_MEMORY_BYTES = 0.3e9


def program_memory_bytes(n: float, programs: int = 1, backend: str = "direct") -> float:
    """Peak memory, bytes, of planning with ``programs`` programs of n nodes.

    An estimate from :data:`PROGRAM_BYTES_PER_NODE` (or, through CVXPY,
    :data:`CVXPY_BYTES_PER_NODE_SQUARED`), upper bounds on the measured plans, in floating
    point so that any n, however large, gets an answer before anything is allocated.
    """
    n = float(n)
    per_program = (
        CVXPY_BYTES_PER_NODE_SQUARED * n**2 if backend == "cvxpy" else (PROGRAM_BYTES_PER_NODE * n)
    )
    return BASE_MEMORY_BYTES + programs * per_program


def available_memory_bytes() -> float | None:
    """Memory available to a new process now, bytes (Linux ``MemAvailable``; otherwise the
    physical memory; None if neither is known)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def largest_fitting_n(available: float, programs: int = 1, backend: str = "direct") -> int:
    """The largest n whose :func:`program_memory_bytes` fits in ``available`` bytes."""
    room = max(available - BASE_MEMORY_BYTES, 0.0) / programs
    if backend == "cvxpy":
        return int(math.sqrt(room / CVXPY_BYTES_PER_NODE_SQUARED))
    return int(room / PROGRAM_BYTES_PER_NODE)


@dataclass(frozen=True)
class Scaling:
    """Units of the scaled program (positions in hundreds of m, thrust in units of a_max)."""

    length_m: float = 100.0
    velocity_mps: float = 0.1

    def state_weights(self) -> Array:
        """Diagonal P with P x in program units (read-only)."""
        return _state_weights(self.length_m, self.velocity_mps)

    def thrust_unit(self, data: ProgramData) -> float:
        """The program's unit of acceleration, m/s²: a_max, or less when a_max far exceeds
        what the maneuver needs.

        The need is Δv_ref / Δt, where Δv_ref = Σ_k |a_k| Δt of the least-squares thrust that
        cancels the terminal offset (G a = −offset): the acceleration of the whole maneuver
        flown in one node, which no fuel-optimal plan exceeds by much. With a_max ≫ that, thrust
        in units of a_max would be numbers of 1e-6 and less, under the solvers' tolerances
        (measured at a_max = 1e6 m/s²: an "optimal" answer whose objective, 0.18 m/s, was
        below the Δv it commanded, 0.82 m/s).
        """
        P = self.state_weights()
        G = P[:, None] * data.G[:, 3 * data.k_start :]  # (the live nodes' columns)
        a_ls = least_norm(G, -P * data.offset).reshape(-1, 3)
        need = float(np.sum(np.linalg.norm(a_ls, axis=1)))  # Δv_ref / Δt, m/s²
        return float(min(data.a_max, max(need, 1e-3 * data.a_max)))


def least_norm(G: Array, b: Array) -> Array:
    """The x of least 2-norm with G x = b, for a wide G of few rows (a terminal map: 6).

    Through the normal matrix, x = Gᵀ (G Gᵀ)⁻¹ b (6× faster than a least-squares solve of
    the whole G); by least squares where G Gᵀ is singular (fewer than six independent
    directions left)."""
    try:
        return G.T @ np.linalg.solve(G @ G.T, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(G, b, rcond=None)[0]


@lru_cache(maxsize=16)
def _state_weights(length_m: float, velocity_mps: float) -> Array:
    P = np.array([1.0 / length_m] * 3 + [1.0 / velocity_mps] * 3)
    P.flags.writeable = False
    return P


@dataclass
class ProgramData:
    """Numbers of one solve, SI units (the program scales them)."""

    G: Array  #: (6, 3 n) terminal map per unit acceleration (m/s²)
    offset: Array  #: (6,) terminal state minus desired for zero thrust
    box: Array  #: (6,) half-widths δ, δ, δ, ξ, ξ, ξ
    a_max: float
    theta_max: float  #: include-angle limit ω_max Δt, rad
    dt: float
    directions: Array | None = None  #: (n, 3) exact: unit directions û_k of the previous iterate
    #: (n,) exact: the nodes that burn in the previous iterate (None: all)
    burning: Array | None = None
    penalty: float = 1e3  #: exact: price of the cone buffer per unit of ã, against Σ σ̃
    #: exact: the cones have buffers (the restoration), or none (the descent: hard cones)
    buffered: bool = True
    d0: Array | None = None  #: (3,) initial body −x axis in RM (respect_initial_attitude)
    k_start: int = 0  #: first live node (a re-plan mid-maneuver); earlier nodes are held at 0
    #: (n, 3) where each node's thrust was headed in the previous iterate (unit, RM; zero rows:
    #: nowhere): once its reachable cap is wider than the convex cap, the cone's axis moves
    #: from d₀ towards it (see :func:`reachable_cones`)
    d_goal: Array | None = None
    #: (n, 3) the previous iterate's burning nodes (unit, RM; zero rows: coasting): a node after
    #: a coast is reached from the burn before it (see :func:`turn_origins`)
    burns: Array | None = None
    #: Growth of the reachable cones per node, rad (default: ``theta_max``, the body turning at
    #: ω_max from the start; a slew from rest that ramps its rate up reaches less)
    theta_cone: float | None = None
    #: Cap on the reachable cones' half-angles, rad (None: none): a re-plan inside the terminal
    #: trim phase keeps its thrust near the axis the body has now
    cone_cap: float | None = None
    #: (n,) caps on σ̃_k = σ_k / a_max (a terminal trim phase: a gentle final approach); None: 1
    sigma_cap: Array | None = None
    #: First node of a chained phase (the terminal trim), None: none. There a node whose
    #: predecessor burns in the previous iterate is reached from that node's direction, by one
    #: node's turn (see :func:`turn_origins`)
    chain_from: int | None = None
    #: Keep-out half-spaces of a formation (M (K, 3 n), h (K,)), m: M a + h ≥ 0, each row
    #: n̂ᵀ r_k − b of one node's position, affine in the thrusts (:mod:`formfly.guidance.
    #: formation`); None: none
    keep_out: tuple[Array, Array] | None = None


@dataclass
class ProgramSolution:
    status: str
    a: Array | None  #: (n, 3) m/s²
    sigma: Array | None  #: (n,) m/s²
    objective: float  #: Σ w_k Δt σ_k, m/s (the fuel part, whatever the program's objective)
    solver: str
    solve_time_s: float
    attempts: list[tuple[str, str]]
    #: the answering solver's iterate to start a later re-plan from (program coordinates of
    #: this shape's direct program; None: the solver keeps none) ...
    iterate: Any = None
    #: ... and whether this answer was itself started from one
    warm_started: bool = False


# -- the direction-rate formulations -------------------------------------------------------------
class TurnLimit:
    """A direction-rate formulation: the constraints it adds to the program, written once for
    each form of it (CVXPY, :class:`SocpProgram`; conic, :class:`ConicProgram`) and the numbers
    it takes from a solve's data (:func:`scaled_numbers`). This one, ``none``, adds nothing:
    the fuel lower bound. Subclasses override what they add."""

    name = "none"
    #: whether it limits the thrust direction's turn at all (``none``: no)
    limits_turn = False
    #: whether it is linearized about the previous iterate's directions, the planner iterating
    #: it to a fixed point (``exact``), from a first pass of ``start_from``
    successive = False
    start_from: str | None = None
    #: solvers its iteration does not use (they are skipped in ``PlanOptions.solvers``)
    avoid_solvers: tuple[str, ...] = ()

    def numbers(self, v: ScaledNumbers, n: int, data: ProgramData) -> None:
        """Set this formulation's scaled numbers of one solve on v."""

    def cvxpy_constraints(self, program: SocpProgram, a: Any, sigma: Any) -> tuple[list, Any]:
        """(constraints, objective term or None) on the CVXPY variables ã (n, 3), σ̃ (n)."""
        return [], None

    def cvxpy_set(self, program: SocpProgram, v: ScaledNumbers) -> None:
        """Set the CVXPY parameters from v."""

    def conic_variables(self, program: ConicProgram, nvar: int) -> int:
        """Allocate this formulation's variables from column nvar; the new count."""
        return nvar

    def conic_linear(self, program: ConicProgram) -> None:
        """Add its linear-inequality rows."""

    def conic_cones(self, program: ConicProgram) -> None:
        """Add its cone rows and their sizes (n > 1)."""

    def conic_constants(self, program: ConicProgram) -> None:
        """Fill the coefficients no solve changes."""

    def conic_fill(self, program: ConicProgram, v: ScaledNumbers) -> None:
        """Fill one solve's coefficients (n > 1)."""

    def conic_objective(self, program: ConicProgram, q: Array, v: ScaledNumbers) -> None:
        """Add its terms to the objective's coefficients q."""


class Wu2010Pairs(TurnLimit):
    """The paper's relaxed include-angle limit on consecutive nodes (Eq. 29–41):
    |[(√3/2)(ã_k − ã_{k−1}); ½(ã_k + ã_{k−1})]| ≤ √(1 − κ/2)(σ̃_{k−1} + σ̃_k)/√2,
    κ = cos(ω_max Δt). A pair whose earlier node is already flown (held at 0) is not the
    program's to limit: there the weight w_k = 1 − c turns the cone into |ã_k| ≤ σ̃_k."""

    name = "wu2010"
    limits_turn = True

    def numbers(self, v, n, data):
        kappa = math.cos(data.theta_max)
        v.c_pair = math.sqrt(1.0 - kappa / 2.0) / math.sqrt(2.0)
        v.w_pair = np.where(np.arange(1, n) - 1 < data.k_start, 1.0 - v.c_pair, 0.0)

    def cvxpy_constraints(self, program, a, sigma):
        n = program.n
        # √(1 − κ/2)/√2 (parameter names are C identifiers: code generation)
        program.c_pair = cp.Parameter(nonneg=True, name="c_pair")
        program.w_pair = cp.Parameter(n - 1, nonneg=True, name="flown_pair")
        z = cp.hstack([(math.sqrt(3.0) / 2.0) * (a[1:] - a[:-1]), 0.5 * (a[1:] + a[:-1])])
        rhs = program.c_pair * (sigma[1:] + sigma[:-1]) + cp.multiply(program.w_pair, sigma[1:])
        return [cp.SOC(rhs, z, axis=1)], None

    def cvxpy_set(self, program, v):
        program.c_pair.value, program.w_pair.value = v.c_pair, v.w_pair

    def conic_cones(self, program):
        n = program.n
        # t = c(σ̃_k + σ̃_{k+1}) + w σ̃_{k+1}; z = [√3/2 (ã_{k+1} − ã_k); ½ (ã_{k+1} + ã_k)]
        base = 7 * np.arange(n - 1)[:, None]
        t_rows = np.repeat(base, 2, axis=1)
        t_cols = np.c_[program.i_sigma[:-1], program.i_sigma[1:]]
        z_rows = base + 1 + np.r_[0, 1, 2, 0, 1, 2, 3, 4, 5, 3, 4, 5][None, :]
        a0, a1 = program.i_a[:-1], program.i_a[1:]
        z_cols = np.c_[a1, a0, a1, a0]
        program._add("pairs", np.c_[t_rows, z_rows], np.c_[t_cols, z_cols], 7 * (n - 1), "pair")
        program.soc_dims += [7] * (n - 1)

    def conic_constants(self, program):
        if program.n > 1:  # z's coefficients: √3/2 (ã_{k+1} − ã_k), ½ (ã_{k+1} + ã_k)
            h3 = math.sqrt(3.0) / 2.0
            pairs = program._coefficients("pairs", (program.n - 1, 14))
            pairs[:, 2:] = -np.array([h3] * 3 + [-h3] * 3 + [0.5] * 6)

    def conic_fill(self, program, v):
        pairs = program._coefficients("pairs", (program.n - 1, 14))
        pairs[:, 0] = -v.c_pair  # t = c σ̃_k + (c + w) σ̃_{k+1}
        pairs[:, 1] = -(v.c_pair + v.w_pair)


class ExactCones(TurnLimit):
    """Successive convexification of the include angle itself, from inside: both nodes of a
    pair within θ/2 of the bisector b_k of their directions in the previous iterate,
    |(I − b bᵀ) ã| ≤ tan(θ/2) · bᵀã for ã = ã_{k−1} and ã = ã_k, b = (û_{k−1} + û_k)/|·|.

    Two vectors within θ/2 of one axis are within θ of each other (triangle inequality on
    the sphere), so every iterate that meets these cones meets the include-angle limit
    itself: the cones are an inner convex approximation of it, not a linearization that holds
    only at a fixed point. And an iterate that meets the limit meets the next pass's cones
    (a pair φ ≤ θ apart lies φ/2 from its bisector), so from the first such iterate on every
    pass has a start inside its pair cones and keeps the limit. A coasting node (ã = 0) meets
    any cone. A pair of a burn and a coast takes the burn's own direction as its axis (the
    coast's borrowed one, :func:`~formfly.guidance.planner.node_directions`, may be another
    burn's); two coasts, the bisector of what they borrowed. (b, f, g) is an orthonormal
    frame, so the cone reads |[fᵀã, gᵀã]| ≤ tan(θ/2) bᵀã; a pair whose previous directions are
    opposite (no bisector) is held about each node's neighbour's direction at θ instead.

    A buffer ν_k ≥ 0 on each pair (virtual control) keeps a start that violates the limit
    feasible, at a price that grows every pass (an exact penalty, the *restoration*); once an
    iterate meets the limit, the planner drops the buffers (``ProgramData.buffered``), and
    every pass after it (the *descent*) answers a plan within the limit. The rest of the
    program moves with the iterate (the dynamics relinearized about it, the reachable cones
    drawn from its burns), so the fuel need not fall at every pass, and a descent pass with
    no answer is solved again with buffers."""

    name = "exact"
    limits_turn = True
    successive = True
    start_from = "wu2010"  # the first pass (from no reference): the paper's relaxation, for axes
    # On a flat fuel optimum each pass may land anywhere on the optimal face, and the next
    # pass's cones follow it. A plan's passes stay with Clarabel (then ECOS);
    # ``PlanOptions.exact_any_solver`` lifts it (the closed loop's twins, the random study's
    # probes). docs/solver.md has what each solver's passes give (ω_max = 0.1°/s, N = 150:
    # all three meet the limit from pass 14).
    avoid_solvers = ("BANDED", "QOCO")

    def numbers(self, v, n, data):
        axes = np.asarray(data.directions, dtype=float)
        on = np.ones(n, bool) if data.burning is None else np.asarray(data.burning, bool)
        before, after = axes[:-1], axes[1:]
        # a pair's axis: its bisector where both nodes burn (or both coast, on their nearest
        # burns' directions); where one burns, that node's own direction, so that the
        # previous iterate lies inside the pair's cones whatever the coast borrowed
        lone_before, lone_after = on[:-1] & ~on[1:], on[1:] & ~on[:-1]
        total = np.where(lone_before[:, None], 2.0 * before, before + after)
        total = np.where(lone_after[:, None], 2.0 * after, total)
        length = np.linalg.norm(total, axis=1, keepdims=True)
        # (a bisector from two unit vectors: |û + û'| = 2 cos(φ/2) ≥ 1e-6 for φ ≤ 180° − 1e-4°)
        bisected = length[:, 0] > 1e-6
        b = total / np.maximum(length, 1e-300)
        radius = np.where(bisected, math.tan(0.5 * data.theta_max), math.tan(data.theta_max))
        frames = []
        # node k about b (no bisector: about û_{k−1}); node k−1 about b (or û_k); a pair with
        # no axis at all is left free (zero rows give 0 ≤ 0)
        for u in (before, after):
            axis = np.where(bisected[:, None], b, u)
            f, g = _normals(axis)
            frames.append((axis * radius[:, None], f, g))
        v.frames, v.penalty = tuple(frames), data.penalty
        v.buffer = 1.0 if data.buffered else 0.0

    def cvxpy_constraints(self, program, a, sigma):
        n = program.n
        program.penalty = cp.Parameter(nonneg=True, name="buffer_price")
        program.buffer = cp.Parameter(nonneg=True, name="buffer_on")
        nu = program.nu = cp.Variable(n - 1, nonneg=True, name="cone_buffer")
        program.frames, cons = [], []
        for nodes in (a[1:], a[:-1]):
            U = cp.Parameter((n - 1, 3), name="axis_tan_theta")
            F = cp.Parameter((n - 1, 3), name="normal_1")
            H = cp.Parameter((n - 1, 3), name="normal_2")
            along = cp.sum(cp.multiply(U, nodes), axis=1) + program.buffer * nu
            across = cp.vstack(
                [cp.sum(cp.multiply(F, nodes), axis=1), cp.sum(cp.multiply(H, nodes), axis=1)]
            ).T
            cons.append(cp.SOC(along, across, axis=1))
            program.frames.append((U, F, H))
        return cons, program.penalty * cp.sum(nu)

    def cvxpy_set(self, program, v):
        for (U, F, H), values in zip(program.frames, v.frames, strict=True):
            U.value, F.value, H.value = values
        program.penalty.value = v.penalty
        program.buffer.value = v.buffer

    def conic_variables(self, program, nvar):
        n = program.n
        program.i_nu = np.arange(nvar, nvar + n - 1)
        return nvar + n - 1

    def conic_linear(self, program):
        program._add("nu_nonneg", np.arange(program.n - 1), program.i_nu, program.n - 1, "pair")

    def conic_cones(self, program):
        n = program.n
        # along = U·node + c ν (c = 1 with buffers, 0 without); across = [F·node, H·node]:
        # for node k+1, then for node k
        base = 3 * np.arange(n - 1)[:, None]
        for name, nodes in (("exact_next", program.i_a[1:]), ("exact_prev", program.i_a[:-1])):
            rows = np.c_[np.repeat(base, 4, axis=1), np.repeat(base + 1, 3, axis=1),
                         np.repeat(base + 2, 3, axis=1)]  # fmt: skip
            cols = np.c_[nodes, program.i_nu, nodes, nodes]
            program._add(name, rows, cols, 3 * (n - 1), "pair")
            program.soc_dims += [3] * (n - 1)

    def conic_constants(self, program):
        program._fill("nu_nonneg", -np.ones(program.n - 1))

    def conic_fill(self, program, v):
        for name, (U, F, H) in zip(("exact_next", "exact_prev"), v.frames, strict=True):
            program._fill(name, -np.c_[U, np.full(program.n - 1, v.buffer), F, H])

    def conic_objective(self, program, q, v):
        q[program.i_nu] = v.penalty


#: The formulations by name (``guidance.relaxation``), in the order of :data:`FORMULATIONS`.
TURN_LIMITS: dict[str, TurnLimit] = {t.name: t for t in (Wu2010Pairs(), TurnLimit(), ExactCones())}


class _ProgramShape:
    """What both formulations of the program share: its shape, checked."""

    def __init__(
        self,
        n: int,
        hold: str,
        formulation: str,
        respect_initial_attitude: bool,
        objective: str = "fuel",
        keep_out_rows: int = 0,
        keep_out_soft: bool = False,
    ):
        if formulation not in TURN_LIMITS:
            raise ValueError(
                f"formulation must be one of {tuple(TURN_LIMITS)}, not {formulation!r}"
            )
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, not {objective!r}")
        self.n, self.hold, self.formulation, self.objective = n, hold, formulation, objective
        self.turn = TURN_LIMITS[formulation]  #: the formulation's constraints, both forms
        self.respect_initial_attitude = respect_initial_attitude
        #: rows of keep-out half-spaces (a formation's; padded rows are slack)
        self.keep_out_rows = keep_out_rows
        #: whether they may be entered at :data:`KEEP_OUT_PENALTY` (the closed loop's re-plans,
        #: whose start may already be inside the margin): then the program always has an answer
        self.keep_out_soft = bool(keep_out_soft and keep_out_rows)
        self.weights = node_weights(n, hold)  # the objective's quadrature is Δv's (Eq. 46)
        self._build()

    def _build(self) -> None:
        raise NotImplementedError


class SocpProgram(_ProgramShape):
    """The parametrized SOCP for one shape (nodes, hold, formulation, initial-attitude flag)."""

    def _build(self) -> None:
        n, objective = self.n, self.objective
        respect_initial_attitude = self.respect_initial_attitude
        u = cp.Variable(3 * n, name="a_scaled")
        a = cp.reshape(u, (n, 3), order="C")
        sigma = cp.Variable(n, name="sigma_scaled")
        self.miss = self.nu = None  # the miss objective's and the exact cones' variables
        self.G = cp.Parameter((6, 3 * n), name="G_scaled")
        self.h = cp.Parameter(6, name="offset_scaled")
        self.box = cp.Parameter(6, nonneg=True, name="box_scaled")
        weights = self.weights
        # σ̃ ≤ 1 on live nodes, 0 on nodes already flown (a re-plan mid-maneuver)
        self.sigma_max = cp.Parameter(n, nonneg=True, name="sigma_max")
        if objective == "fuel":
            terminal = cp.abs(self.G @ u + self.h) <= self.box
            objective = weights @ sigma
        else:
            # the closest approach: the terminal error in units of the box, fuel as tie-break
            miss = self.miss = cp.Variable(nonneg=True, name="miss_in_boxes")
            terminal = cp.abs(self.G @ u + self.h) <= self.box * miss
            objective = miss + MISS_FUEL_WEIGHT * (weights @ sigma) / n
        cons = [cp.SOC(sigma, a, axis=1), sigma <= self.sigma_max, terminal]
        if self.keep_out_rows:  # a formation's keep-out half-spaces, M̃ ã + h̃ ≥ 0
            self.keep_M = cp.Parameter((self.keep_out_rows, 3 * n), name="keep_out_map")
            self.keep_h = cp.Parameter(self.keep_out_rows, name="keep_out_offset")
            if self.keep_out_soft:
                soft = cp.Variable(self.keep_out_rows, nonneg=True, name="keep_out_slack")
                cons.append(self.keep_M @ u + self.keep_h + soft >= 0)
                self.keep_price = cp.Parameter(nonneg=True, name="keep_out_price")
                objective = objective + self.keep_price * cp.sum(soft)
            else:
                cons.append(self.keep_M @ u + self.keep_h >= 0)
        turn_cons, turn_cost = self.turn.cvxpy_constraints(self, a, sigma)
        cons += turn_cons
        if turn_cost is not None:
            objective = objective + turn_cost
        if respect_initial_attitude:
            # cos((j+½)θ)|ã_k| ≤ d₀ᵀ ã_k + w_k σ̃_k, j = k − k_start, in the form
            # |cos((j+½)θ) ã_k| ≤ d₀ᵀ ã_k + w_k σ̃_k (well scaled up to 90°). Rows past the cap
            # (wider cones are not convex): d₀ → 0, cos → 0, w = 1, i.e. σ̃_k ≥ 0, which the
            # thrust cone implies (cos → 1 would repeat the thrust cone itself: with thousands
            # of such twins Clarabel stalled "almost solved", at N = 6400)
            self.D0 = cp.Parameter((n, 3), name="initial_axis")
            self.C0 = cp.Parameter((n, 1), nonneg=True, name="initial_cone_cos")
            self.W0 = cp.Parameter(n, nonneg=True, name="initial_cone_off")
            lhs0 = cp.sum(cp.multiply(self.D0, a), axis=1) + cp.multiply(self.W0, sigma)
            cons.append(cp.SOC(lhs0, cp.multiply(self.C0, a), axis=1))
        self.u, self.a, self.sigma = u, a, sigma
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        assert self.problem.is_dcp(dpp=True)

    def set_data(self, data: ProgramData, scaling: Scaling) -> None:
        """Scale the numbers of one solve into the parameters."""
        v = scaled_numbers(self.n, self.formulation, self.respect_initial_attitude, data, scaling,
                           self.keep_out_rows)  # fmt: skip
        self.unit = v.unit
        self.sigma_max.value, self.G.value, self.h.value, self.box.value = (
            v.sigma_max, v.G, v.h, v.box
        )  # fmt: skip
        self.turn.cvxpy_set(self, v)
        if self.keep_out_rows:
            self.keep_M.value, self.keep_h.value = v.keep_M, v.keep_h
            if self.keep_out_soft:
                self.keep_price.value = KEEP_OUT_PENALTY * v.a_max_units
        if self.respect_initial_attitude:
            self.D0.value, self.C0.value, self.W0.value = v.D0, v.C0[:, None], v.W0

    def values(self) -> tuple[Array, Array] | None:
        """(ã, σ̃) of the last solve, program units (None: no answer)."""
        if self.a.value is None or self.sigma.value is None:
            return None
        return np.asarray(self.a.value, dtype=float), np.asarray(self.sigma.value, dtype=float)

    def max_violation(self) -> float:
        """The largest constraint residual of the last answer, program units."""
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            # CVXPY's SOC residual divides by |x|, zero on a coasting node (a harmless warning)
            warnings.simplefilter("ignore")
            return max(float(np.max(c.violation(), initial=0.0)) for c in self.problem.constraints)

    def run(
        self, solver: str, gap_tolerance: float | None = None, warm_start: Any = None
    ) -> tuple[str, float | None]:
        """Solve with ``solver`` through CVXPY: (CVXPY status, solver time in s or None);
        ``gap_tolerance``: its relative duality gap (:data:`GAP_SETTING`), if not its default.
        (``warm_start`` is not used: CVXPY's solvers here start cold.)"""
        options = dict(SOLVER_OPTIONS.get(solver, {}))
        if gap_tolerance is not None and solver in GAP_SETTING:
            options[GAP_SETTING[solver]] = gap_tolerance
        try:
            with warnings.catch_warnings():
                # cvxpy warns on inaccurate solutions; the status says so and is reported
                warnings.simplefilter("ignore")
                self.problem.solve(solver=solver, warm_start=False, **options)
        except cp.error.SolverError:
            return "solver_error", None
        stats = self.problem.solver_stats
        return str(self.problem.status), None if stats is None else stats.solve_time


@dataclass
class ScaledNumbers:
    """The numbers of one solve in program units, for either formulation of the program."""

    unit: float  #: the program's unit of acceleration, m/s² (:meth:`Scaling.thrust_unit`)
    sigma_max: Array  #: (n,) caps on σ̃ (0 on flown nodes)
    G: Array  #: (6, 3n) scaled terminal map
    h: Array  #: (6,) scaled terminal offset
    box: Array  #: (6,) scaled box half-widths
    c_pair: float = 0.0  #: wu2010: √(1 − κ/2)/√2
    w_pair: Array | None = None  #: wu2010: (n − 1,) 1 − c on pairs whose earlier node is flown
    #: exact: for node k, then node k−1, about their pair's bisector: (U tan(θ/2), F, H),
    #: each (n−1, 3)
    frames: tuple[tuple[Array, Array, Array], ...] = ()
    penalty: float = 0.0  #: exact: the cone buffer's price
    buffer: float = 1.0  #: exact: the buffers' coefficient in the cones (0: hard cones)
    D0: Array | None = None  #: initial-attitude cones: (n, 3) axes (zero rows: no cone)
    C0: Array | None = None  #: (n,) cosines of their radii (0: no cone)
    W0: Array | None = None  #: (n,) 1 where a node has no cone (then |ã_k| ≤ σ̃_k alone)
    a_max_units: float = 1.0  #: a_max in the program's thrust unit (a_max / unit)
    keep_M: Array | None = None  #: keep-out: (K, 3n) M unit / L (padded rows zero) ...
    keep_h: Array | None = None  #: ... (K,) h / L (padded rows 1): M̃ ã + h̃ ≥ 0


def scaled_numbers(
    n: int,
    formulation: str,
    respect_initial_attitude: bool,
    data: ProgramData,
    scaling: Scaling,
    keep_out_rows: int = 0,
) -> ScaledNumbers:
    """Scale the numbers of one solve (SI, :class:`ProgramData`) into program units."""
    P = scaling.state_weights()
    live = np.arange(n) >= data.k_start
    cap = np.ones(n) if data.sigma_cap is None else np.asarray(data.sigma_cap, float)
    unit = scaling.thrust_unit(data)
    v = ScaledNumbers(
        unit=unit,
        sigma_max=np.where(live, cap * (data.a_max / unit), 0.0),
        G=(P[:, None] * data.G) * unit,
        h=P * data.offset,
        box=P * data.box,
        a_max_units=data.a_max / unit,
    )
    TURN_LIMITS[formulation].numbers(v, n, data)
    if keep_out_rows:
        # position rows in the program's length unit; rows past the data's are slack (0 ≥ −1)
        v.keep_M, v.keep_h = np.zeros((keep_out_rows, 3 * n)), np.ones(keep_out_rows)
        if data.keep_out is not None:
            M, h = data.keep_out
            rows = len(h)
            if rows > keep_out_rows:
                raise ValueError(f"{rows} keep-out rows for a program of {keep_out_rows}")
            v.keep_M[:rows] = np.asarray(M) * (unit / scaling.length_m)
            v.keep_h[:rows] = np.asarray(h) / scaling.length_m
    if respect_initial_attitude:
        growth = data.theta_max if data.theta_cone is None else data.theta_cone
        half = reach_angles(n, data.k_start, growth, data.cone_cap)
        # (the trim phase's cap keeps every node near the axis now: no coast's cone there)
        burns = data.burns if data.cone_cap is None else None
        origins, half = turn_origins(half, data.d0, data.k_start, growth, burns, data.chain_from)
        axes, radius, constrained = reachable_cones(half, origins, data.d_goal)
        cone = live & constrained
        v.D0 = np.where(cone[:, None], axes, 0.0)
        v.C0 = np.where(cone, np.cos(radius), 0.0)
        v.W0 = (~cone).astype(float)
    return v


class ConicProgram(_ProgramShape):
    """The same program as :class:`SocpProgram`, assembled directly in conic form.

    min qᵀx  s.t.  b − A x ∈ K,  K = {0}⁶ × R₊^l × SOC(4)ⁿ × …, the standard form of Clarabel
    (and of ECOS, which takes the equations apart). The sparsity pattern (row and column of
    every coefficient, the cones) is built once per shape from index arithmetic; a solve fills
    in the coefficients (:func:`scaled_numbers`, the very numbers the CVXPY parameters get) and
    hands (A, b, q) to the solver. Memory grows as n: CVXPY's parametrized map (kept as the
    readable reference, and tested equal) grows as n² (its restructuring of the cone rows
    makes index arrays of variables × parameter entries).

    Variables x = [ã (3n, node-major), σ̃ (n), miss (``miss`` objective), ν (n − 1, ``exact``),
    e (6: the scaled terminal error), p (K keep-out rows), s (K, softened keep-out)]. Rows, in
    order: the equations e = G̃ ã + h and p = M̃ ã + h̃ (+ s); the linear inequalities (σ̃ ≤
    σ̃_max; the terminal box on e, both signs; miss ≥ 0; p ≥ 0; s ≥ 0; ν ≥ 0); the cones
    (|ã_k| ≤ σ̃_k; the wu2010 pairs or the exact cones; the initial-attitude cones).
    """

    def _build(self) -> None:
        n, objective = self.n, self.objective
        k = np.arange(n)
        self.i_a = np.arange(3 * n).reshape(n, 3)  # column of ã_k,i
        self.i_sigma = 3 * n + k
        nvar = 4 * n
        self.i_miss = None
        if objective == "miss":
            self.i_miss, nvar = nvar, nvar + 1
        self.i_nu = None  # the turn limit's own variables (exact: the cone buffers ν)
        nvar = self.turn.conic_variables(self, nvar)
        # the scaled terminal error e = G̃ ã + h as 6 variables of their own: the dense map
        # becomes 6 equations, and the box acts on e alone (two opposite inequalities on the
        # dense rows themselves, a slab 5e-4 wide at offsets of order 1, stalled Clarabel)
        self.i_e, nvar = np.arange(nvar, nvar + 6), nvar + 6
        # a formation's keep-out half-spaces: each dense row an equation with a slack of its
        # own, p = M̃ ã + h̃ ≥ 0 (dense rows enter formfly's banded solver only as equations)
        K = self.keep_out_rows
        self.i_keep, nvar = np.arange(nvar, nvar + K), nvar + K
        # (softened: p = M̃ ã + h̃ + s, s ≥ 0 at a price)
        K_soft = K if self.keep_out_soft else 0
        self.i_soft, nvar = np.arange(nvar, nvar + K_soft), nvar + K_soft
        self.nvar = nvar
        # (block name, first row, rows) and the coefficient pattern, filled block by block
        self._rows: list[Array] = []
        self._cols: list[Array] = []
        self._blocks: dict[str, tuple[int, int]] = {}  # name: (first row, first coefficient)
        self._heights: dict[str, tuple[int, str]] = {}  # name: (rows, per node/pair/once)
        self._carry_maps: dict[tuple, tuple] = {}  # carry_over's index maps, by source
        self.m = self._nnz = 0
        self._add("terminal_map", np.r_[np.repeat(np.arange(6), 3 * n), np.arange(6)],
                  np.r_[np.tile(np.arange(3 * n), 6), self.i_e], 6, "once")  # fmt: skip
        if K:  # M̃ ã − p (+ s_soft) + s = −h̃, s = 0
            rows = np.r_[np.repeat(np.arange(K), 3 * n), np.arange(K), np.arange(K_soft)]
            cols = np.r_[np.tile(np.arange(3 * n), K), self.i_keep, self.i_soft]
            self._add("keep_out_map", rows, cols, K, "once")
        self.zero = self.m
        self._linear(n)
        self.nonneg = self.m - self.zero
        self.soc_dims: list[int] = []
        self._cones(n)
        self._soc_dims = np.asarray(self.soc_dims, dtype=np.int64)  # (max_violation's)
        self.rows = np.concatenate(self._rows)
        self.cols = np.concatenate(self._cols)
        # A's CSC pattern, once per shape: a solve only gathers its coefficients into it
        self._csc_order = np.lexsort((self.rows, self.cols))
        self._csc_indices = self.rows[self._csc_order]
        self._csc_indptr = np.r_[0, np.cumsum(np.bincount(self.cols, minlength=self.nvar))]
        repeated = (np.diff(self.cols[self._csc_order]) == 0) & (np.diff(self._csc_indices) == 0)
        if repeated.any():
            raise RuntimeError("the program's pattern repeats a coefficient")
        self.b = np.zeros(self.m)
        self.q = np.zeros(self.nvar)
        self.coef = np.zeros(len(self.rows))
        self._fill_constants(n)
        self._A: sp.csc_array | None = None
        self.x: Array | None = None
        self.unit = 1.0

    # --- the pattern ---------------------------------------------------------------------------

    def _add(self, name: str, rows: Array, cols: Array, height: int, per: str) -> None:
        """A block of ``height`` rows; ``rows`` relative to its first row, node by node
        (``per`` = ``node``), pair by pair (``pair``: nodes k, k + 1) or ``once``."""
        self._blocks[name] = (self.m, self._nnz)
        self._heights[name] = (height, per)
        self._rows.append(np.asarray(rows, dtype=np.int64).ravel() + self.m)
        self._cols.append(np.asarray(cols, dtype=np.int64).ravel())
        self._nnz += self._rows[-1].size
        self.m += height

    def _linear(self, n: int) -> None:
        k = np.arange(n)
        self._add("sigma_max", k, self.i_sigma, n, "node")  # σ̃_k + s = σ̃_max
        # the box: ±e (− box miss) + s = box (or 0)
        for sign in ("plus", "minus"):
            rows, cols = np.arange(6), self.i_e
            if self.i_miss is not None:
                rows, cols = np.r_[rows, np.arange(6)], np.r_[cols, np.full(6, self.i_miss)]
            self._add(f"terminal_{sign}", rows, cols, 6, "once")
        if self.i_miss is not None:
            self._add("miss_nonneg", [0], [self.i_miss], 1, "once")
        if self.keep_out_rows:  # p ≥ 0
            K = self.keep_out_rows
            self._add("keep_out", np.arange(K), self.i_keep, K, "once")
            if self.keep_out_soft:  # s_soft ≥ 0
                self._add("keep_out_soft", np.arange(K), self.i_soft, K, "once")
        self.turn.conic_linear(self)

    def _cones(self, n: int) -> None:
        # |ã_k| ≤ σ̃_k: rows [σ̃_k, ã_k] of cone k
        rows = np.arange(4 * n).reshape(n, 4)
        self._add("thrust", rows, np.c_[self.i_sigma, self.i_a], 4 * n, "node")
        self.soc_dims += [4] * n
        if n > 1:
            self.turn.conic_cones(self)
        if self.respect_initial_attitude:
            # D0·ã_k + W0 σ̃_k ≥ |C0 ã_k|
            base = 4 * np.arange(n)[:, None]
            rows = np.c_[np.repeat(base, 4, axis=1), base + 1, base + 2, base + 3]
            cols = np.c_[self.i_a, self.i_sigma, self.i_a]
            self._add("initial", rows, cols, 4 * n, "node")
            self.soc_dims += [4] * n

    # --- the numbers ---------------------------------------------------------------------------

    def _fill(self, name: str, values: Array) -> None:
        start = self._blocks[name][1]
        values = np.asarray(values, dtype=float).ravel()
        self.coef[start : start + len(values)] = values

    def _coefficients(self, name: str, shape: tuple[int, int]) -> Array:
        """A block's coefficients as a writable (rows of the pattern, entries) view."""
        start = self._blocks[name][1]
        return self.coef[start : start + shape[0] * shape[1]].reshape(shape)

    def _row(self, name: str) -> int:
        return self._blocks[name][0]

    def _fill_constants(self, n: int) -> None:
        """The coefficients no solve changes (filled once per shape)."""
        self._fill("sigma_max", np.ones(n))
        self._coefficients("terminal_map", (1, 18 * n + 6))[0, 18 * n :] = -1.0  # (−e)
        for sign, s in (("plus", 1.0), ("minus", -1.0)):
            if self.i_miss is None:  # ±e + s = box
                self._fill(f"terminal_{sign}", np.full(6, s))
        if self.i_miss is not None:
            self._fill("miss_nonneg", [-1.0])
        if self.keep_out_rows:
            K = self.keep_out_rows
            coef = self._coefficients("keep_out_map", (1, K * (3 * n + 1) + len(self.i_soft)))
            coef[0, 3 * n * K : 3 * n * K + K] = -1.0
            coef[0, 3 * n * K + K :] = 1.0
            self._fill("keep_out", -np.ones(K))
            if self.keep_out_soft:
                self._fill("keep_out_soft", -np.ones(K))
        self.turn.conic_constants(self)
        self._fill("thrust", -np.ones(4 * n))

    def set_data(self, data: ProgramData, scaling: Scaling) -> None:
        """Fill the coefficients of one solve (A x + s = b, s ∈ K: A = −(cone rows))."""
        n = self.n
        v = scaled_numbers(n, self.formulation, self.respect_initial_attitude, data, scaling,
                           self.keep_out_rows)  # fmt: skip
        self.unit = v.unit
        b = np.zeros(self.m)
        if self.keep_out_rows:
            K = self.keep_out_rows
            self._coefficients("keep_out_map", (K, 3 * n))[:] = v.keep_M
            row = self._row("keep_out_map")
            b[row : row + K] = -v.keep_h
        self.G_scaled, self.h_scaled = v.G, v.h
        # G̃ ã − e + s = −h, s = 0 (the −1 on e filled once per shape)
        self._coefficients("terminal_map", (6, 3 * n))[:] = v.G
        b[:6] = -v.h
        b[self._row("sigma_max") : self._row("sigma_max") + n] = v.sigma_max
        for sign, s in (("plus", 1.0), ("minus", -1.0)):
            row = self._row(f"terminal_{sign}")
            if self.i_miss is not None:  # ±e − box miss + s = 0
                self._fill(f"terminal_{sign}", np.r_[np.full(6, s), -v.box])
            else:
                b[row : row + 6] = v.box
        if n > 1:
            self.turn.conic_fill(self, v)
        if self.respect_initial_attitude:
            initial = self._coefficients("initial", (n, 7))  # −[D0, W0, C0, C0, C0]
            initial[:, :3] = -v.D0
            initial[:, 3] = -v.W0
            initial[:, 4:] = -v.C0[:, None]
        q = np.zeros(self.nvar)
        if self.objective == "fuel":
            q[self.i_sigma] = self.weights
        else:
            q[self.i_miss] = 1.0
            q[self.i_sigma] = MISS_FUEL_WEIGHT * self.weights / n
        self.turn.conic_objective(self, q, v)
        # (in a_max Δt per 100 m whatever the program's thrust unit: σ̃ is σ / unit)
        q[self.i_soft] = KEEP_OUT_PENALTY * v.a_max_units
        self.b, self.q = b, q
        self.x = self._A = None

    def matrix(self) -> sp.csc_array:
        """A, (m, variables), CSC (no coefficient repeats in the pattern), built once per
        solve's data."""
        if self._A is None:
            self._A = sp.csc_array(
                (self.coef[self._csc_order], self._csc_indices, self._csc_indptr),
                shape=(self.m, self.nvar),
            )
        return self._A

    def carry_over(self, iterate: Any, source: ConicProgram) -> Any:
        """An iterate of ``source`` (this program's shape with ``source.n`` ≥ n nodes) as one
        of this program: the shrinking horizon of a later re-plan, whose first
        ``source.n − n`` nodes are flown. Node and pair blocks keep their last nodes, the
        others every row; the equations' multipliers as they are."""
        from formfly.guidance.banded import Iterate

        key = (source.n, tuple(source._heights.items()))
        maps = self._carry_maps.get(key)
        if maps is None:
            maps = self._carry_maps[key] = self._carry_map(source)
        rows_new, rows_old, variables_new, variables_old = maps
        x = np.zeros(self.nvar)
        x[variables_new] = iterate.x[variables_old]
        s, z = np.zeros(self.m), np.zeros(self.m)
        s[rows_new], z[rows_new] = iterate.s[rows_old], iterate.z[rows_old]
        return Iterate(x, s, z, np.array(iterate.y, dtype=float), iterate.mu0)

    def _carry_map(self, source: ConicProgram) -> tuple[Array, Array, Array, Array]:
        """(rows here, their rows in ``source``, variables here, theirs in ``source``)."""
        dk = source.n - self.n
        if dk < 0 or list(source._heights) != list(self._heights):
            raise ValueError("an iterate carries over only to fewer nodes of the same shape")
        rows_new, rows_old = [], []
        for name, (height, per) in self._heights.items():
            first_new, first_old = self._blocks[name][0], source._blocks[name][0]
            old_height = source._heights[name][0]
            if old_height < height or (per == "once" and old_height != height):
                raise ValueError(f"block {name} of {old_height} rows does not carry over")
            rows_new.append(first_new + np.arange(height))
            # (a block's rows run node by node or pair by pair: the flown ones come first)
            rows_old.append(first_old + old_height - height + np.arange(height))
        rows_new, rows_old = np.concatenate(rows_new), np.concatenate(rows_old)
        variables_new = [self.i_a.ravel(), self.i_sigma, self.i_e]
        variables_old = [source.i_a[dk:].ravel(), source.i_sigma[dk:], source.i_e]
        if self.i_miss is not None:
            variables_new.append([self.i_miss])
            variables_old.append([source.i_miss])
        if self.i_nu is not None:
            variables_new.append(self.i_nu)
            variables_old.append(source.i_nu[dk:])
        if self.keep_out_rows:
            variables_new += [self.i_keep, self.i_soft]
            variables_old += [source.i_keep, source.i_soft]
        return rows_new, rows_old, np.concatenate(variables_new), np.concatenate(variables_old)

    # --- solving and checking ------------------------------------------------------------------

    def run(
        self, solver: str, gap_tolerance: float | None = None, warm_start: Any = None
    ) -> tuple[str, float | None]:
        """Solve with ``solver`` called directly (:data:`CONIC_SOLVERS`): (status in CVXPY's
        words, solver time in s). ``gap_tolerance``: the relative duality gap to stop at,
        for a solver that takes ``tol_gap_rel`` (one that does not keeps its own, tighter:
        :func:`register_solver`); ``warm_start`` (a :class:`~formfly.guidance.banded.WarmStart`)
        for one that takes ``warm_start``."""
        call = CONIC_SOLVERS.get(solver)
        if call is None:
            raise ValueError(f"solver must be one of {tuple(CONIC_SOLVERS)}, not {solver!r}")
        settings = solver_keywords(call, gap_tolerance, warm_start)
        try:
            status, x, seconds = call(self.matrix(), self.b, self.q, self.zero, self.nonneg,
                                      self.soc_dims, **settings)  # fmt: skip
        except Exception:  # a solver that raises has not answered: the next one is tried
            return "solver_error", None
        self.x = np.asarray(x, dtype=float) if status in _ANSWERED and x is not None else None
        return status, seconds

    def values(self) -> tuple[Array, Array] | None:
        """(ã, σ̃) of the last solve, program units (None: no answer)."""
        if self.x is None:
            return None
        return self.x[self.i_a], self.x[self.i_sigma]

    def max_violation(self) -> float:
        """The largest constraint residual of the last answer, program units: how far
        s = b − A x is outside K (negative linear slacks, cones' |s₁| − s₀)."""
        if self.x is None:
            return math.inf
        A = self.matrix()
        return _cone_violation(A.indptr, A.indices, A.data, self.x, self.b, self.zero,
                               self.nonneg, self._soc_dims)  # fmt: skip


@njit(cache=True)
def _cone_violation(indptr, indices, data, x, b, zero, nonneg, dims) -> float:
    """max over the rows of s = b − A x (A in CSC) of how far s is outside {0}^zero ×
    R₊^nonneg × SOC(dims…): |s_i| on the equations, −s_i on the linear rows, |s₁| − s₀ on the
    cones; inf if anything is NaN. (Compiled: the numpy of it was a tenth of a re-plan.)"""
    s = b.copy()
    for j in range(len(x)):
        xj = x[j]
        for p in range(indptr[j], indptr[j + 1]):
            s[indices[p]] -= data[p] * xj
    worst = 0.0
    for i in range(zero):
        worst = max(worst, abs(s[i]))
    for i in range(zero, zero + nonneg):
        worst = max(worst, -s[i])
    row = zero + nonneg
    for d in dims:
        acc = 0.0
        for i in range(row + 1, row + d):
            acc += s[i] * s[i]
        worst = max(worst, math.sqrt(acc) - s[row])
        row += d
    for i in range(len(s)):
        if s[i] != s[i]:
            return math.inf
    return worst


#: Clarabel's status words in CVXPY's (as CVXPY's own interface maps them).
CLARABEL_STATUS = {
    "Solved": cp.OPTIMAL,
    "PrimalInfeasible": cp.INFEASIBLE,
    "DualInfeasible": cp.UNBOUNDED,
    "AlmostSolved": cp.OPTIMAL_INACCURATE,
    "AlmostPrimalInfeasible": cp.INFEASIBLE_INACCURATE,
    "AlmostDualInfeasible": cp.UNBOUNDED_INACCURATE,
    "MaxIterations": cp.USER_LIMIT,
    "MaxTime": cp.USER_LIMIT,
}
#: ECOS's exit flags in CVXPY's words.
ECOS_STATUS = {
    0: cp.OPTIMAL,
    1: cp.INFEASIBLE,
    2: cp.UNBOUNDED,
    10: cp.OPTIMAL_INACCURATE,
    11: cp.INFEASIBLE_INACCURATE,
    12: cp.UNBOUNDED_INACCURATE,
    -1: cp.USER_LIMIT,
}
#: ECOS's exit flag for a solve it stopped on SIGINT: ECOS catches Ctrl-C itself during its
#: iterations and returns, so that Python never sees it; :func:`_ecos` raises it again.
ECOS_SIGINT = -4
_ANSWERED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
#: QOCO's status words in CVXPY's. QOCO certifies no infeasibility: an infeasible program
#: ends in a numerical error, and the next solver of the list has to say it.
QOCO_STATUS = {
    "QOCO_SOLVED": cp.OPTIMAL,
    "QOCO_SOLVED_INACCURATE": cp.OPTIMAL_INACCURATE,
    "QOCO_MAX_ITER": cp.USER_LIMIT,
}

# -- the solvers, called directly on the conic form -------------------------------------------
#: A conic solver: (A, b, q, zero, nonneg, soc_dims) of min qᵀx s.t. b − A x ∈ {0}^zero ×
#: R₊^nonneg × SOC(soc_dims…) → (status in CVXPY's words, x or None, solver time in s or None).
#: One that also takes the keyword ``tol_gap_rel`` (a float: the relative duality gap to stop
#: at) is handed a plan's :attr:`~formfly.guidance.planner.PlanOptions.gap_tolerance`; one that
#: takes ``warm_start`` (a :class:`~formfly.guidance.banded.WarmStart`), a re-plan's start.
ConicSolver = Callable[..., tuple[str, Any, Any]]


@cache
def takes_keyword(solve_fn: ConicSolver, keyword: str) -> bool:
    """Whether a conic solver takes ``keyword`` (by name, or as any keyword)."""
    try:
        parameters = inspect.signature(solve_fn).parameters.values()
    except (TypeError, ValueError):  # (a callable without a signature: not handed it)
        return False
    return any(p.name == keyword or p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters)


def solver_keywords(
    solve_fn: ConicSolver, tol_gap_rel: float | None = None, warm_start: Any = None
) -> dict[str, Any]:
    """The optional keywords to hand ``solve_fn``: those given that it takes."""
    given = {"tol_gap_rel": tol_gap_rel, "warm_start": warm_start}
    return {k: v for k, v in given.items() if v is not None and takes_keyword(solve_fn, k)}


def _clarabel(A, b, q, zero, nonneg, soc_dims, tol_gap_rel=None):
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in SOLVER_OPTIONS.get("CLARABEL", {}).items():
        setattr(settings, key, value)
    if tol_gap_rel is not None:
        settings.tol_gap_rel = tol_gap_rel
    cones = [clarabel.ZeroConeT(zero), clarabel.NonnegativeConeT(nonneg)]
    cones += [clarabel.SecondOrderConeT(d) for d in soc_dims]
    P = sp.csc_array((A.shape[1], A.shape[1]))
    result = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
    status = CLARABEL_STATUS.get(str(result.status), "solver_error")
    return status, result.x, float(result.solve_time)


def _ecos(A, b, q, zero, nonneg, soc_dims, tol_gap_rel=None):
    import ecos

    dims = {"l": nonneg, "q": list(soc_dims), "e": 0}
    # ECOS takes the equations apart: A_eq x = b_eq
    equations, cones = sp.csc_matrix(A[:zero]), sp.csc_matrix(A[zero:])
    gap = {} if tol_gap_rel is None else {"reltol": tol_gap_rel}
    result = ecos.solve(q, cones, b[zero:], dims, equations, b[:zero], verbose=False, **gap)
    info = result["info"]
    if int(info["exitFlag"]) == ECOS_SIGINT:
        raise KeyboardInterrupt  # (a Ctrl-C during the solve: the user's, not a solver error)
    status = ECOS_STATUS.get(int(info["exitFlag"]), "solver_error")
    return status, result["x"], float(info.get("timing", {}).get("runtime", math.nan))


def _qoco(A, b, q, zero, nonneg, soc_dims, tol_gap_rel=None):
    import qoco

    options = dict(SOLVER_OPTIONS.get("QOCO", {}))
    if tol_gap_rel is not None:
        options["reltol"] = tol_gap_rel
    solver = qoco.QOCO()
    equations, cones = sp.csc_matrix(A[:zero]), sp.csc_matrix(A[zero:])
    solver.setup(
        A.shape[1], cones.shape[0], zero, None, q, equations, b[:zero], cones, b[zero:], nonneg,
        len(soc_dims), np.asarray(soc_dims, dtype=np.int32), verbose=0, **options,
    )  # fmt: skip
    result = solver.solve()
    status = QOCO_STATUS.get(str(result.status), "solver_error")
    return status, result.x, float(result.solve_time_sec)


#: Solvers only the direct program calls (not CVXPY's).
_DIRECT_ONLY = frozenset({"BANDED"})


def _banded(A, b, q, zero, nonneg, soc_dims, tol_gap_rel=None, warm_start=None):
    from formfly.guidance.banded import solve_banded  # (numba compiles it on first use)

    return solve_banded(A, b, q, zero, nonneg, soc_dims, tol_gap_rel, warm_start)


#: The solvers :class:`ConicProgram` calls, by name: the one seam a solver plugs in at
#: (:func:`register_solver`). ``BANDED`` is formfly's own interior point on the program's
#: node band (:mod:`formfly.guidance.banded`).
CONIC_SOLVERS: dict[str, ConicSolver] = {
    "CLARABEL": _clarabel,
    "ECOS": _ecos,
    "QOCO": _qoco,
    "BANDED": _banded,
}


def register_solver(name: str, solve_fn: ConicSolver) -> None:
    """Make a conic solver available to the direct program under ``name`` (for
    ``PlanOptions.solvers``): it is called as ``solve_fn(A, b, q, zero, nonneg, soc_dims)``
    and answers (status in CVXPY's words, x, solver time in s); see :data:`ConicSolver`. If
    it takes the keyword ``tol_gap_rel``, a plan's ``gap_tolerance`` is handed to it."""
    CONIC_SOLVERS[name.upper()] = solve_fn


def reach_angles(n: int, k_start: int, growth: float, cap: float | None = None) -> Array:
    """ψ_k = (k − k_start + ½) growth: how far from d₀ the body can have turned the thrust by
    the middle of node k's interval, at most ``cap`` (rad) if given.

    The pointing centres each zoh node's direction on the middle of its interval and turns
    between them (:mod:`formfly.attitude.pointing`), so node k_start's direction must be
    reached half a step after the plan starts, not a whole one: a first node one whole step
    out is flown lagging the plan by up to a step's turn across its interval (measured: with
    (k − k_start + 1), tight runs re-planned at every node against that lag). (A ``foh`` node's
    direction is pointed at its node itself, where the half step is generous.)
    """
    half = (np.arange(n) - k_start + 0.5) * growth
    return half if cap is None else np.minimum(half, cap)


def turn_origins(
    half: Array,
    d0: Array,
    k_start: int,
    growth: float,
    burns: Array | None,
    chain_from: int | None = None,
) -> tuple[Array, Array]:
    """Where each node's turn starts from, and how far it can have got: (origins, ψ).

    A node right after a coast cannot be reached from the axis now d₀ if the body is still
    flying the burn before the coast: the body leaves that burn's last node i only at i. So
    node j after a coast (its previous node not burning) that follows a burn i ≥ k_start is
    reached from i's direction, by ψ_j = (j − i) growth (both directions are pointed at the
    middle of their intervals); every other node from d₀, by ``half[j]``. By the triangle
    inequality the coast's cone implies d₀'s, for a node i itself within its own cone. Without
    it a plan could end a burn late and still turn 110° in a coast that allows 90° (measured:
    the next re-plan found that burn out of reach, and the next, until no rung but the last
    could land).

    From ``chain_from`` on (the terminal trim phase), a node whose predecessor j − 1 ≥ k_start
    burns is reached from j − 1's direction, by one node's ``growth``: the body follows the
    burn node by node. The paper's pair limit does not hold there: on the trim's small thrust
    a node a little below its σ̃ may turn by half again the limit (measured: 4.5–6° per node
    against 3.2°, which the body followed too late for the trim's 5° pointing gate; the
    dropped thrust ended 1000-draw Monte Carlo runs 2.5–11 boxes out).

    Parameters
    ----------
    half : (n,) array
        ψ_j from d₀ (:func:`reach_angles`), rad.
    d0 : (3,) array
        Unit axis now.
    k_start : int
        First live node.
    growth : float
        Turn per node, rad.
    burns : (n, 3) array, optional
        Unit directions of the burning nodes (zero rows: not burning), e.g. the previous
        iterate's; None: every node is reached from d₀.
    chain_from : int, optional
        First node of the chained phase; None: none.

    Returns
    -------
    origins : (n, 3) ndarray
    half : (n,) ndarray, rad
    """
    n = len(half)
    origins = np.tile(np.asarray(d0, dtype=float), (n, 1))
    half = np.array(half, dtype=float)
    if burns is None:
        return origins, half
    nodes = np.arange(n)
    on = (np.einsum("ij,ij->i", burns, burns) > 0.25) & (nodes >= k_start)  # (unit or zero rows)
    last = np.maximum.accumulate(np.where(on, nodes, -1))
    before = np.empty(n, dtype=np.int64)  # the last burning node strictly before j
    before[0], before[1:] = -1, last[:-1]
    # after a coast; and in the chained phase also right after a burning node (j − i = 1)
    follows = (before >= k_start) & (before < nodes - 1)
    if chain_from is not None:
        follows |= (before >= k_start) & (nodes >= chain_from)
    origins[follows] = burns[before[follows]]
    half[follows] = (nodes[follows] - before[follows]) * growth
    return origins, half


def count_unreachable(
    a: Array,
    d0: Array,
    k_start: int,
    growth: float,
    cap: float | None,
    on_above: float,
    pointed_above: float,
    chain_from: int | None,
    tolerance: float,
) -> int:
    """How many burning nodes of thrusts ``a`` lie beyond the body's reach: the cones of
    :func:`reach_angles` and :func:`turn_origins`, never narrower than :data:`MIN_CONE` (as
    the program's, :func:`reachable_cones`), checked in one compiled pass.

    The planner's a-posteriori check of every plan, and the closed loop's at every node
    (:meth:`formfly.guidance.planner.Planner.unreachable_nodes`): as numpy array arithmetic
    it cost 0.45 ms a call at N = 2000, a second of a run that checks at each of its 2000
    nodes; this pass only reads ``a``. Tested equal to the arrays' composition.

    Parameters
    ----------
    a : (n, 3) array
        Node thrusts, m/s².
    d0 : (3,) array
        Unit axis at node ``k_start``.
    k_start : int
        First live node; nodes before it are not checked.
    growth : float
        Turn per node, rad.
    cap : float, optional
        The trim phase's cap on ψ (rad); with it every node is reached from d₀ (no coasts).
    on_above : float
        Nodes above this thrust are checked (m/s²) ...
    pointed_above : float
        ... and those above this one are pointed at: a node after a coast is reached from the
        last of them (:func:`turn_origins` ``burns``).
    chain_from : int, optional
        First node of the chained phase (:func:`turn_origins`).
    tolerance : float
        Slack on every reach, rad.

    Returns
    -------
    int
    """
    count = _count_unreachable(
        np.ascontiguousarray(a, dtype=float), np.asarray(d0, dtype=float), int(k_start),
        float(growth), -1.0 if cap is None else float(cap), float(on_above),
        float(pointed_above), -1 if chain_from is None else int(chain_from), MIN_CONE,
        float(tolerance),
    )  # fmt: skip
    return int(count)


def count_unflyable(
    a: Array, d0: Array, k_start: int, growth: float, pointed_above: float, tolerance: float
) -> int:
    """How many pointed nodes of thrusts ``a`` the pointing cannot turn to in time.

    The pointing (:class:`~formfly.attitude.pointing.PointingSchedule`) points the body at
    each node above ``pointed_above`` at the middle of its interval and turns from one such
    node to the next at its peak rate; so the first one, j₁, must lie within
    (j₁ − k_start + ½) ``growth`` of the axis now d₀ and every next one j within
    (j − i) ``growth`` of the one before it, i. This is the chain the body flies, stricter
    than the planner's cones about d₀ (:func:`count_unreachable`). The paper's pair limit
    (Eq. 41) bounds the turn through σ, not |a|: a plan that pays σ above |a| (fuel it does
    not burn) may turn by any angle between two burns smaller than σ (tested: 108° in one
    node between burns of 0.13 and 0.32 a_max, with σ = 0.4, against a 4° limit).

    Parameters
    ----------
    a : (n, 3) array
        Node thrusts, m/s².
    d0 : (3,) array
        Unit axis at node ``k_start``.
    k_start : int
        First live node.
    growth : float
        The pointing's turn per node, rad.
    pointed_above : float
        The nodes above this thrust are pointed at, m/s².
    tolerance : float
        Slack on every turn, rad.

    Returns
    -------
    int
    """
    a = np.ascontiguousarray(a, dtype=float)
    d0 = np.asarray(d0, dtype=float)
    args = (int(k_start), float(growth), float(pointed_above), float(tolerance))
    return int(_count_unflyable(a, d0, *args))


def project_flyable(
    a: Array, d0: Array, k_start: int, growth: float, pointed_above: float, tolerance: float
) -> Array:
    """Node thrusts ``a`` with every pointed node turned onto the chain the body can fly.

    The chain of :func:`count_unflyable`: the first pointed node j₁ within
    (j₁ − k_start + ½) ``growth`` + ``tolerance`` of d₀, each next one within (j − i)
    ``growth`` + ``tolerance`` of the one before it (as turned). A node further out is
    rotated towards its origin, along the great circle between them, onto that bound; its
    magnitude is kept. It is what a body turning at the pointing's peak rate can thrust when
    it is pointed at a plan it cannot follow, so pushed through the dynamics it predicts what
    flying such a plan achieves (the closed loop's last resort, when nothing reaches the box).
    Nodes at or below ``pointed_above`` are left as they are.

    Returns
    -------
    (n, 3) ndarray
        A copy of ``a``; :func:`count_unflyable` of it is 0.
    """
    out = np.array(a, dtype=float)
    origin = np.asarray(d0, dtype=float)
    steps = 0.5
    for j in range(int(k_start), out.shape[0]):
        norm = float(np.linalg.norm(out[j]))
        if norm <= pointed_above:
            steps += 1.0
            continue
        d = out[j] / norm
        bound = min(steps * growth, math.pi) + tolerance
        angle = math.acos(min(max(float(d @ origin), -1.0), 1.0))
        if angle > bound:
            # along the great circle from the origin to d, stopped at the bound
            perp = d - math.cos(angle) * origin
            perp_norm = float(np.linalg.norm(perp))
            if perp_norm < 1e-12:  # (d opposite the origin: any great circle)
                perp = _normals(origin[None, :])[0][0]
            else:
                perp = perp / perp_norm
            d = math.cos(bound) * origin + math.sin(bound) * perp
            out[j] = norm * d
        origin, steps = d, 1.0
    return out


@njit(cache=True, error_model="numpy")
def _count_unflyable(a, d0, k_start, growth, pointed_above, tolerance):
    """:func:`count_unflyable`'s pass."""
    count = 0
    ox, oy, oz = d0[0], d0[1], d0[2]
    steps = 0.5  # nodes from the last pointed direction (from d₀: half a step to the middle)
    for j in range(k_start, a.shape[0]):
        ax, ay, az = a[j, 0], a[j, 1], a[j, 2]
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm > pointed_above:
            cos = (ax * ox + ay * oy + az * oz) / norm
            if math.acos(min(max(cos, -1.0), 1.0)) > min(steps * growth, math.pi) + tolerance:
                count += 1
            ox, oy, oz = ax / norm, ay / norm, az / norm
            steps = 1.0
        else:
            steps += 1.0
    return count


@njit(cache=True, error_model="numpy")
def _count_unreachable(a, d0, k_start, growth, cap, on_above, pointed_above, chain_from, floor,
                       tolerance):  # fmt: skip
    """:func:`count_unreachable`'s pass (``cap`` < 0: none; ``chain_from`` < 0: none)."""
    count = 0
    before = -1  # the last pointed node (≥ k_start) strictly before j
    for j in range(k_start, a.shape[0]):
        ax, ay, az = a[j, 0], a[j, 1], a[j, 2]
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        half = (j - k_start + 0.5) * growth
        ox, oy, oz = d0[0], d0[1], d0[2]
        if cap >= 0.0:
            half = min(half, cap)
        elif before >= k_start and (before < j - 1 or 0 <= chain_from <= j):
            # after a coast (or in the chained phase): from the pointed node before it
            bx, by, bz = a[before, 0], a[before, 1], a[before, 2]
            nb = max(math.sqrt(bx * bx + by * by + bz * bz), 1e-300)
            ox, oy, oz = bx / nb, by / nb, bz / nb
            half = (j - before) * growth
        reach = min(max(half, floor), math.pi)
        if norm > on_above:
            cos = (ax * ox + ay * oy + az * oz) / max(norm, 1e-300)
            if math.acos(min(max(cos, -1.0), 1.0)) > reach + tolerance:
                count += 1
        if cap < 0.0 and norm > pointed_above:
            before = j
    return count


def reachable_cones(half: Array, d0: Array, d_goal: Array | None = None) -> tuple[Array, Array]:
    """Convex cones inside the directions the body can reach from d₀, one per node.

    The thrust axis can reach, by node j, the cap of angular radius ψ_j = ``half[j]`` around
    d₀ (turning at ω_max). A cap wider than 90° is not convex, so node j is constrained to a
    cone of radius r_j = min(ψ_j, 89°) about an axis e_j that has moved α_j = ψ_j − r_j from d₀
    along the great circle towards its goal g_j: α_j + r_j ≤ ψ_j keeps the cone inside the
    reachable cap, so a body that turns towards g_j can fly it. A node without a goal beyond
    the cap (no ``d_goal``, a zero row, or a goal within 89° of d₀) keeps its axis at d₀ and
    is left free past the cap; so is every node with ψ_j ≥ 180°, which can point anywhere.
    (The planner checks a posteriori that free nodes stay within reach, and iterates.) A node
    with ψ_j ≤ 0 must thrust within :data:`MIN_CONE` of d₀ (a cone of radius zero, a ray,
    has no interior, and interior-point solvers answer "inaccurate" on it).

    Parameters
    ----------
    half : (n,) array
        ψ_j, rad.
    d0 : (3,) or (n, 3) array
        Unit axis now, or each node's origin (:func:`turn_origins`).
    d_goal : (n, 3) or (3,) array, optional
        Unit goals (the previous iterate's node directions); zero rows: none.

    Returns
    -------
    axes : (n, 3) ndarray
    radius : (n,) ndarray, rad
    constrained : (n,) bool ndarray
    """
    half = np.maximum(np.asarray(half, dtype=float), MIN_CONE)
    n = len(half)
    d0 = np.broadcast_to(np.asarray(d0, dtype=float), (n, 3))
    radius = np.minimum(half, INITIAL_CONE_MAX)
    goal = np.zeros((n, 3)) if d_goal is None else np.broadcast_to(d_goal, (n, 3))
    cos_g = np.minimum(np.maximum(np.einsum("ij,ij->i", goal, d0), -1.0), 1.0)
    # a goal inside the convex cap needs no moving cone: past the cap such a node stays free
    # (goals are unit or zero rows)
    has_goal = (np.einsum("ij,ij->i", goal, goal) > 0.25) & (cos_g < math.cos(INITIAL_CONE_MAX))
    perp = goal - cos_g[:, None] * d0
    norm = np.sqrt(np.einsum("ij,ij->i", perp, perp))
    along = norm > 1e-9
    perp /= np.where(along, norm, 1.0)[:, None]
    if not along.all():  # a goal opposite d₀ (or none): any great circle will do
        perp[~along] = _normals(d0[~along])[0]
    alpha = np.where(has_goal, np.minimum(half - radius, np.arccos(cos_g)), 0.0)
    axes = np.cos(alpha)[:, None] * d0 + np.sin(alpha)[:, None] * perp
    free = (half >= math.pi) | (~has_goal & (half > INITIAL_CONE_MAX))
    return axes, radius, ~free


def _normals(e: Array) -> tuple[Array, Array]:
    """Two unit vectors completing each row of e to an orthonormal frame (zero rows: zero)."""
    helper = np.where(np.abs(e[:, [0]]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    f = np.cross(e, helper)
    norm = np.linalg.norm(f, axis=1, keepdims=True)
    f = np.where(norm > 0.0, f / np.maximum(norm, 1e-300), 0.0)
    return f, np.cross(e, f)


#: How the program reaches the solver: ``direct`` (:class:`ConicProgram`, the default: memory
#: linear in n, no per-solve mapping) or ``cvxpy`` (:class:`SocpProgram`, the readable
#: reference formulation).
BACKENDS = ("direct", "cvxpy")


@lru_cache(maxsize=64)
def get_program(
    n: int,
    hold: str,
    formulation: str,
    respect_initial_attitude: bool,
    objective: str = "fuel",
    solver: str = SOLVERS[0],
    backend: str = BACKENDS[0],
    keep_out_rows: int = 0,
    keep_out_soft: bool = False,
) -> SocpProgram | ConicProgram:
    """The cached program of one shape (and, through CVXPY, one solver), re-used after.

    Through CVXPY, one instance per solver, because CVXPY keeps a single solving chain per
    problem: switching solvers on one instance would canonicalize it again on every switch.
    The direct program serves every solver (call with ``solver=""``).
    """
    if backend == "direct":
        return ConicProgram(n, hold, formulation, respect_initial_attitude, objective,
                            keep_out_rows, keep_out_soft)  # fmt: skip
    if backend != "cvxpy":
        raise ValueError(f"backend must be one of {BACKENDS}, not {backend!r}")
    return SocpProgram(n, hold, formulation, respect_initial_attitude, objective, keep_out_rows,
                       keep_out_soft)  # fmt: skip


def solve(
    shape: tuple[int, str, str, bool, str],
    data: ProgramData,
    scaling: Scaling | None = None,
    solvers: tuple[str, ...] = SOLVERS,
    cached: bool = True,
    backend: str = BACKENDS[0],
    gap_tolerance: float | None = None,
    warm: tuple[tuple, Any] | None = None,
) -> ProgramSolution:
    """Solve the program of a shape for one data set; on a numerical failure, the next solver.

    Parameters
    ----------
    shape : (n, hold, formulation, respect_initial_attitude, objective[, keep_out_rows,
        keep_out_soft])
    data : ProgramData
    scaling : Scaling, optional
    solvers : tuple of str
        Tried in order until one answers ``optimal`` or ``infeasible``.
    cached : bool
        Build through :func:`get_program`'s cache (re-used by later solves of the shape), or
        build a program for this solve alone.
    backend : str
        One of :data:`BACKENDS`.
    gap_tolerance : float, optional
        The relative duality gap the solvers stop at (default: their settings,
        :data:`SOLVER_OPTIONS`, 1e-7).
    warm : (shape, iterate), optional
        An earlier answer's :attr:`ProgramSolution.iterate` and its shape (as many nodes or
        more: :meth:`ConicProgram.carry_over`), for a solver that starts from one (the
        direct backend only).

    Returns
    -------
    ProgramSolution
        ``status`` is ``"optimal"``, ``"infeasible"``, or the last solver's word when none
        succeeded; ``solver`` names the one that answered.
    """
    from formfly.guidance.banded import WarmStart

    scaling = scaling or Scaling()
    attempts: list[tuple[str, str]] = []
    total = 0.0
    status, solver, program = "solver_error", solvers[0], None
    if backend == "cvxpy":  # (formfly's own solver is called on the conic form only)
        solvers = tuple(name for name in solvers if name not in _DIRECT_ONLY) or SOLVERS[1:]
    warm_start = None
    for solver in solvers:
        key = "" if backend == "direct" else solver
        if program is None or key:  # (the direct program serves every solver: set once)
            build = get_program if cached else get_program.__wrapped__
            program = build(*shape[:5], key, backend, *shape[5:])
            program.set_data(data, scaling)
            if backend == "direct":  # (a solver that keeps its iterate keeps it here)
                start = None
                if warm is not None:
                    source = get_program(*warm[0][:5], "", backend, *warm[0][5:])
                    start = program.carry_over(warm[1], source)
                warm_start = WarmStart(start)
        t0 = time.perf_counter()
        status, seconds = program.run(solver, gap_tolerance, warm_start)
        if warm_start is not None and not takes_keyword(CONIC_SOLVERS[solver], "warm_start"):
            warm_start = WarmStart(warm_start.start)  # (this solver kept nothing)
        wall = time.perf_counter() - t0
        total += wall if seconds is None or not math.isfinite(seconds) else seconds
        if status == cp.OPTIMAL and not constraints_hold(program, data):
            status = CONSTRAINTS_VIOLATED  # the solver's word is not taken for it
        attempts.append((solver, status))
        if status in (cp.OPTIMAL, cp.INFEASIBLE):
            break
    if status != cp.OPTIMAL:
        return ProgramSolution(status, None, None, math.nan, solver, total, attempts)
    a, sigma = _thrusts(program)
    fuel = float(program.weights @ sigma) * data.dt
    kept = None if warm_start is None else warm_start.kept
    started = warm_start is not None and warm_start.warm
    return ProgramSolution("optimal", a, sigma, fuel, solver, total, attempts, kept, started)


def _thrusts(program: SocpProgram | ConicProgram) -> tuple[Array, Array]:
    """(a, σ) of the last solve, m/s²."""
    a, sigma = program.values()
    return a * program.unit, np.maximum(sigma, 0.0) * program.unit


def constraints_hold(program: SocpProgram | ConicProgram, data: ProgramData) -> bool:
    """Whether the last solve's answer meets its own program, checked a posteriori.

    Every constraint's residual in program units (thrust in the program's unit, 100 m,
    0.1 m/s) is at most :data:`VIOLATION_TOL`, and the fuel objective Σ w_k σ_k Δt is not
    below the Δv the thrusts command, Σ w_k |a_k| Δt, by more than :data:`OBJECTIVE_TOL_MPS`:
    σ_k ≥ |a_k| is what makes the objective the fuel (Eq. 23–26).
    """
    if program.values() is None:
        return False
    worst = program.max_violation()
    a, sigma = _thrusts(program)
    fuel = float(program.weights @ sigma) * data.dt
    dv = float(program.weights @ np.linalg.norm(a, axis=1)) * data.dt
    return bool(np.isfinite(worst) and worst <= VIOLATION_TOL and fuel >= dv - OBJECTIVE_TOL_MPS)

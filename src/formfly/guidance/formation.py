"""Joint plans of several deputies that keep their distance: sequential convex programming.

Each deputy keeps its own program of the single-deputy planner (its thrust, turn limit,
initial-attitude cones and terminal box: :class:`~formfly.guidance.planner.Planner`); the
programs are coupled only by the keep-out half-spaces of :mod:`formfly.guidance.keep_out`.

The iteration (Gauss–Seidel over the deputies, as in Morgan, Chung & Hadaegh, JGCD 2014):

0. every deputy's fuel-optimal plan alone (the independent plans: the fuel lower bound);
1. the first sweep, by priority: deputy i = 1 … D in turn plans with half-spaces about its
   previous iterate against the chief and the deputies planned before it in this sweep, at
   distance ``keep_out + margin`` (prioritized planning). After it every pair is apart at
   every node, each deputy having kept from those before it. A deputy with no such plan goes
   first and the sweep starts again (at most D times);
2. later sweeps: each deputy in turn re-plans against every other deputy's *current*
   trajectory. The half-spaces are drawn through its own last plan, which meets them, so each
   program has an answer and the pairs stay apart; the sweeps repeat, the half-spaces moving
   with the trajectories, until the flown trajectories (the planned thrust through the
   nonlinear dynamics) keep ``keep_out`` at every instant on the fine grid and the total Δv
   has settled; a pair too close between nodes gets that deficit added to its distance.

It ends with a verdict: ``optimal`` (separated: the cheapest sweep that kept apart, once the
fuel has settled or at the last sweep), ``not_separable`` (which pairs,
where and how close: the start or the slots themselves closer than the keep-out distance, a
deputy with no plan that keeps from the others, or no separation in
:data:`MAX_SWEEPS` sweeps), or ``infeasible`` (a deputy has no plan even alone). Never a plan
that violates the keep-out called optimal.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.guidance.keep_out import (
    CHIEF,
    KeepOut,
    bodies,
    fine_times,
    half_spaces,
    hermite_positions,
    near_nodes,
    separations,
)
from formfly.guidance.planner import Plan, Planner

Array = NDArray[np.float64]

#: Most Gauss–Seidel sweeps of the joint plan.
MAX_SWEEPS = 12
#: Most solves of one deputy in a sweep (or a closed-loop re-plan), each with the half-spaces
#: of the nodes its last answer entered (a node without a half-space is free in the program).
MAX_RESOLVES = 4
#: A node of the linear model may miss its half-space by this much in the flown trajectory
#: (the linearization's error, m) before it needs a half-space of its own.
NODE_TOLERANCE_M = 1e-3
#: The sweeps stop once the total Δv changes by less than this fraction between two sweeps
#: (and the flown trajectories keep their distance).
DV_SETTLED = 1e-3


@dataclass
class Conflict:
    """Two bodies closer than they must be: deputy indices (``j`` = :data:`CHIEF` for the
    chief), the time of the closest approach, s, the distance there and the distance required,
    m."""

    i: int
    j: int
    t_s: float
    distance_m: float
    required_m: float

    def describe(self, names: list[str]) -> str:
        other = "the chief" if self.j == CHIEF else names[self.j]
        if not math.isfinite(self.distance_m):
            return f"{names[self.i]} and {other}: no position at t = {self.t_s:g} s (NaN)"
        return (
            f"{names[self.i]} and {other}: {self.distance_m:.3g} m apart at t = {self.t_s:g} s "
            f"(keep-out {self.required_m:g} m)"
        )

    def as_dict(self, names: list[str]) -> dict[str, Any]:
        return {
            "deputy": names[self.i],
            "other": "chief" if self.j == CHIEF else names[self.j],
            "t_s": self.t_s,
            "distance_m": self.distance_m,
            "keep_out_m": self.required_m,
        }


@dataclass
class Separation:
    """Least distances of D trajectories on a fine grid (:func:`check_separation`)."""

    t: Array  #: (m,) the grid, s
    pair: Array  #: (m,) the least pairwise distance at each time, m (inf: one deputy)
    chief: Array  #: (m,) the least deputy–chief distance at each time, m
    conflicts: list[Conflict]  #: every pair (and deputy–chief) closer than required
    #: (D, D) each pair's least distance, m (inf on the diagonal; NaN: a position missing)
    pair_min: Array | None = None

    @property
    def min_pair_m(self) -> float:
        return float(np.min(self.pair))

    @property
    def min_chief_m(self) -> float:
        return float(np.min(self.chief))


def check_separation(
    t: Array,
    positions: list[Array],
    keep_out: float,
    chief_keep_out: float,
) -> Separation:
    """Pairwise and chief distances of positions sampled at times t, and the conflicts: for
    each pair closer than ``keep_out`` (deputy–chief: ``chief_keep_out``) its closest point.
    A position that is not a number is a conflict too (distance NaN): nothing unknown passes."""
    pair, chief = separations(positions)
    D = len(positions)
    conflicts = []

    def closest(d: Array) -> int:
        bad = ~np.isfinite(d) & ~np.isposinf(d)
        return int(np.argmax(bad)) if bad.any() else int(np.argmin(d))

    for i in range(D):
        for j in range(i + 1, D):
            m = closest(pair[i, j])
            if not pair[i, j, m] >= keep_out:
                conflicts.append(Conflict(i, j, float(t[m]), float(pair[i, j, m]), keep_out))
        m = closest(chief[i])
        if not chief[i, m] >= chief_keep_out:
            conflicts.append(Conflict(i, CHIEF, float(t[m]), float(chief[i, m]), chief_keep_out))
    least = np.min(pair.reshape(D * D, -1), axis=0) if D > 1 else np.full(len(t), np.inf)
    pair_min = np.array([[pair[i, j, closest(pair[i, j])] for j in range(D)] for i in range(D)])
    return Separation(np.asarray(t, float), least, np.min(chief, axis=0), conflicts, pair_min)


def flown_separation(
    plans: list[Plan], keep_out: float, chief_keep_out: float, step: float
) -> Separation:
    """:func:`check_separation` of the plans' flown trajectories (planned thrust through the
    nonlinear dynamics) on the grid of ``step`` (the plant's)."""
    states = [p.x_flown for p in plans]
    return sampled_separation(plans[0].t, states, keep_out, chief_keep_out, step)


def sampled_separation(
    t: Array, states: list[Array], keep_out: float, chief_keep_out: float, step: float
) -> Separation:
    """:func:`check_separation` of trajectories sampled at times t (states (len(t), ≥ 6): RM
    position and velocity first), on the grid of ``step``: between the samples by their cubic
    Hermite interpolant."""
    fine = fine_times(t, step)
    positions = [hermite_positions(t, x[:, :6], fine) for x in states]
    return check_separation(fine, positions, keep_out, chief_keep_out)


@dataclass
class FormationPlan:
    """The plans of a formation's deputies and how they were reached.

    ``status`` is ``optimal`` (every deputy planned, the flown trajectories apart),
    ``not_separable`` (``conflicts`` says which pairs) or ``infeasible`` (a deputy has no plan
    even alone: ``message``). ``independent`` holds each deputy's plan alone (the fuel lower
    bound), ``separation`` the joint plans' on the fine grid, ``independent_separation`` the
    independent ones'.
    """

    status: str
    names: list[str]
    plans: list[Plan]
    independent: list[Plan]
    separation: Separation | None
    independent_separation: Separation | None
    conflicts: list[Conflict]
    message: str
    sweeps: int
    history: list[dict[str, Any]]
    plan_time_s: float
    keep_out_m: float
    chief_keep_out_m: float
    margin_m: float
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return self.status == "optimal"


def _dv(plans: list[Plan]) -> float:
    return float(sum(p.summary.get("delta_v_mps", math.nan) for p in plans))


def _pre_check(
    x0s: list[Array], desired_f: list[Array], box_m: float, keep_out: float, chief: float,
    t0: float, tf: float,
) -> list[Conflict]:  # fmt: skip
    """What no plan can change: starts (and slots, within the box) closer than the keep-out."""
    conflicts = []
    D = len(x0s)
    # (starts; slots, each anywhere in its box: √3 δ from its centre)
    for points, slack, t in ((x0s, 0.0, t0), (desired_f, math.sqrt(3.0) * box_m, tf)):
        for i in range(D):
            for j in range(i + 1, D):
                d = float(np.linalg.norm(points[i][:3] - points[j][:3]))
                if d + 2 * slack < keep_out:
                    conflicts.append(Conflict(i, j, t, d, keep_out))
            d = float(np.linalg.norm(points[i][:3]))
            if d + slack < chief:
                conflicts.append(Conflict(i, CHIEF, t, d, chief))
    return conflicts


def joint_plan(
    planners: list[Planner],
    names: list[str],
    keep_out: float,
    chief_keep_out: float,
    margin: float,
    step: float,
    x0s: list[ArrayLike] | None = None,
    axes: list[ArrayLike | None] | None = None,
    max_sweeps: int = MAX_SWEEPS,
) -> FormationPlan:
    """Plan every deputy to its slot, keeping ``keep_out`` between deputies and
    ``chief_keep_out`` from the chief at every instant (module docstring).

    Parameters
    ----------
    planners : list of Planner
        One per deputy, on the same node grid; their ``keep_out`` is set here.
    names : list of str
    keep_out, chief_keep_out : float
        Distances to keep at every instant, m (0: none).
    margin : float
        The plans keep ``keep_out + margin`` at their nodes, m.
    step : float
        The fine grid the flown trajectories are checked on, s (the plant's step).
    x0s, axes : lists, optional
        Start states (6,) and body −x axes; default each scenario's.
    max_sweeps : int
    """
    start = time.perf_counter()
    D = len(planners)
    x0s = [
        np.r_[p.scenario.deputy.r0_m, p.scenario.deputy.v0_mps] if x is None else np.asarray(x)
        for p, x in zip(planners, x0s or [None] * D, strict=True)
    ]
    axes = axes or [None] * D
    for p in planners:
        p.keep_out = None
    independent = [p.plan(x, a) for p, x, a in zip(planners, x0s, axes, strict=True)]
    t = planners[0].grid.t

    def result(status, plans, conflicts, message, sweeps, history, sep, ind_sep) -> FormationPlan:
        return FormationPlan(
            status, names, plans, independent, sep, ind_sep, conflicts, message, sweeps,
            history, time.perf_counter() - start, keep_out, chief_keep_out, margin,
        )  # fmt: skip

    failed = [i for i, p in enumerate(independent) if not p.feasible]
    if failed:
        why = "; ".join(f"{names[i]}: {independent[i].message or independent[i].status}"
                        for i in failed)  # fmt: skip
        return result("infeasible", independent, [], f"no plan even alone for {why}", 0, [],
                      None, None)  # fmt: skip
    ind_sep = flown_separation(independent, keep_out, chief_keep_out, step)
    box = float(planners[0].box[0])
    fixed = _pre_check(x0s, [p.desired[-1] for p in planners], box, keep_out, chief_keep_out,
                       float(t[0]), float(t[-1]))  # fmt: skip
    if fixed:
        message = "not separable (starts or slots): " + "; ".join(c.describe(names) for c in fixed)
        return result("not_separable", independent, fixed, message, 0, [], None, ind_sep)
    plans = list(independent)
    history = [{"sweep": 0, "delta_v_mps": _dv(plans), "min_separation_m": ind_sep.min_pair_m,
                "min_chief_separation_m": ind_sep.min_chief_m,
                "conflicts": len(ind_sep.conflicts)}]  # fmt: skip
    if not ind_sep.conflicts:  # the independent plans are already apart
        return result("optimal", plans, [], "", 0, history, ind_sep, ind_sep)
    d_plan = keep_out + margin if keep_out > 0 else 0.0
    dc_plan = chief_keep_out + margin if chief_keep_out > 0 else 0.0
    order = list(range(D))
    for restart in range(D):  # the first sweep, by priority
        apart = [KeepApart([p], d_plan, dc_plan) for p in planners]
        plans = list(independent)
        failed = None
        for rank, i in enumerate(order):
            apart[i].others = [plans[j].x_flown[:, :3] if j in order[:rank] else None
                               for j in range(D)]  # fmt: skip
            new = _keep_apart(apart[i], planners[i], plans[i], x0s[i], axes[i])
            if not new.feasible:
                failed = (i, new)
                break
            plans[i] = new
        if failed is None:
            break
        i, new = failed
        conflicts = _blocking(planners[i].keep_out, i, plans, t)
        for p in apart:
            p.clear()
        if order[0] == i or restart == D - 1:
            message = (
                f"not separable: {names[i]} has no plan that keeps from "
                + ("the chief" if order[0] == i else "the deputies planned before it")
                + f" ({new.status}, priority order {', '.join(names[k] for k in order)})"
                + (": " + "; ".join(c.describe(names) for c in conflicts) if conflicts else "")
            )
            return result("not_separable", plans, conflicts, message, 1, history, None,
                          ind_sep)  # fmt: skip
        order.remove(i)  # it goes first: the others keep from it
        order.insert(0, i)
    sweep, sep, dv_last = 1, flown_separation(plans, keep_out, chief_keep_out, step), math.inf
    best = None  # (Δv, sweep, plans, separation) of the cheapest sweep found apart
    stopped = ""
    while True:
        dv = _dv(plans)
        if not sep.conflicts and (best is None or dv < best[0]):
            best = (dv, sweep, list(plans), sep)
        history.append({"sweep": sweep, "delta_v_mps": dv, "min_separation_m": sep.min_pair_m,
                        "min_chief_separation_m": sep.min_chief_m,
                        "conflicts": len(sep.conflicts),
                        "order": [names[k] for k in order]})  # fmt: skip
        settled = abs(dv - dv_last) <= DV_SETTLED * dv
        dv_last = dv
        if (not sep.conflicts and settled) or sweep >= max_sweeps:
            break
        for c in sep.conflicts:  # too close between nodes: that pair keeps the deficit more
            deficit = c.required_m - c.distance_m
            for a, b in ((c.i, c.j), (c.j, c.i)):
                if a != CHIEF:
                    apart[a].extra[b] = apart[a].extra.get(b, 0.0) + deficit
        # later sweeps: every deputy against every other's current plan; its own last plan
        # meets these half-spaces (they are drawn through it), so each program has an answer
        kept, sweep = list(plans), sweep + 1
        for i in order:
            apart[i].others = [None if j == i else plans[j].x_flown[:, :3] for j in range(D)]
            new = _keep_apart(apart[i], planners[i], plans[i], x0s[i], axes[i])
            if not new.feasible:  # (numerically): the last sweep's plans stand
                plans, sweep = kept, sweep - 1
                stopped = f"{names[i]}: {new.status} in sweep {sweep + 1}"
                history.append({"sweep": sweep + 1, "stopped": stopped})
                break
            plans[i] = new
        else:
            sep = flown_separation(plans, keep_out, chief_keep_out, step)
            continue
        sep = flown_separation(plans, keep_out, chief_keep_out, step)
        break
    for p in apart:
        p.clear()
    if best is not None and (sep.conflicts or best[0] < _dv(plans)):
        _, sweep, plans, sep = best  # (the cheapest sweep that kept apart)
    for p, plan in zip(planners, plans, strict=True):
        p.remember(plan)  # (a later re-plan starts from the plan returned, not a discarded one)
    if sep.conflicts:
        message = f"not separable in {sweep} sweeps: " + "; ".join(
            c.describe(names) for c in sep.conflicts
        )
        return result("not_separable", plans, sep.conflicts, message, sweep, history, sep,
                      ind_sep)  # fmt: skip
    return result("optimal", plans, [], stopped and f"stopped early ({stopped})", sweep,
                  history, sep, ind_sep)  # fmt: skip


class KeepApart:
    """One deputy's side of the keep-out: half-spaces against the others' current trajectories,
    set on that deputy's planners, and the check of an answer (one object per deputy; the
    joint plan and the closed loop's re-plans share it).

    Parameters
    ----------
    planners : list of Planner
        This deputy's planners (the closed loop's ladder): all get the same half-spaces.
    distance, chief_distance : float
        What the plans keep at their nodes, m (the keep-out plus the margin; 0: none).
    soft : bool
        Let the programs enter the half-spaces at a price (an exact penalty) rather than have
        no answer: the closed loop's re-plans, whose start may lie inside the margin already.
    """

    def __init__(
        self, planners: list[Planner], distance: float, chief_distance: float, soft: bool = False
    ) -> None:
        self.planners = planners
        #: the half-spaces may be entered at a price (the closed loop's re-plans)
        self.soft = soft
        self.distance, self.chief_distance = distance, chief_distance
        #: the other deputies' current node positions (None: this deputy), set by the caller
        self.others: list[Array | None] = []
        #: per other body, nodes near-active in an earlier answer: they keep a half-space
        self.memory: dict[int, Array] = {}
        #: per other body, distance added after a pair was found too close between nodes, m
        self.extra: dict[int, float] = {}
        self.keep: KeepOut | None = None

    def prepare(self, own: Array, k_from: int) -> KeepOut:
        """Half-spaces about this deputy's trajectory ``own`` (node positions) on the nodes
        from ``k_from``, set on every planner."""
        self.keep = half_spaces(own, self.others, self.distance, self.chief_distance, k_from,
                                memory=self.memory, extra=self.extra, soft=self.soft)  # fmt: skip
        for p in self.planners:
            p.keep_out = self.keep
        return self.keep

    def clear(self) -> None:
        for p in self.planners:
            p.keep_out = None

    def violations(self, own: Array, k_from: int) -> dict[int, Array]:
        """Per other body, the nodes from ``k_from`` where ``own`` is closer than it must be
        (by more than :data:`NODE_TOLERANCE_M`)."""
        out = {}
        k = np.arange(len(own))
        for j, r, d in bodies(own, self.others, self.distance, self.chief_distance):
            need = d + self.extra.get(j, 0.0) - NODE_TOLERANCE_M
            with np.errstate(invalid="ignore"):
                inside = (np.linalg.norm(own - r, axis=1) < need) & (k >= k_from)
            if inside.any():
                out[j] = inside
        return out

    def entered(self, plan: Plan, k_from: int) -> bool:
        """Whether ``plan`` came too close at nodes that had no half-space; if so, those nodes
        and its near-active ones join the memory and the half-spaces are set again about it
        (the caller re-solves)."""
        own = plan.x_flown[:, :3]
        held = {j: np.zeros(len(own), bool) for j in range(-1, len(self.others))}
        if self.keep is not None:
            for j in held:
                held[j][self.keep.nodes[self.keep.others == j]] = True
        bad = self.violations(own, k_from)
        entered = any(np.any(v & ~held[j]) for j, v in bad.items())
        for j, near in near_nodes(own, self.others, self.distance, self.chief_distance).items():
            self.memory[j] = self.memory.get(j, np.zeros(len(own), bool)) | near
        if entered:
            self.prepare(own, k_from)
        return entered


def _keep_apart(apart: KeepApart, planner: Planner, last: Plan, x0: Array, axis: Any) -> Plan:
    """One deputy's plan in a sweep: half-spaces about its last iterate, re-solved while the
    answer enters nodes that had none (:meth:`KeepApart.entered`)."""
    apart.prepare(last.x_flown[:, :3], 1)
    new = planner.plan(x0, axis, reference=last.a)
    for _ in range(MAX_RESOLVES - 1):
        if not new.feasible or not apart.entered(new, 1):
            break
        new = planner.plan(x0, axis, reference=new.a)
    return new


def _blocking(keep: KeepOut | None, i: int, plans: list[Plan], t: Array) -> list[Conflict]:
    """The bodies deputy i's half-spaces kept it from that its last iterate comes too close
    to, each at their closest node: what a deputy with no plan could not keep away from."""
    if keep is None or not len(keep):
        return []
    own = plans[i].x_flown[:, :3]
    out = []
    for j in np.unique(keep.others).tolist():
        other = np.zeros_like(own) if j == CHIEF else plans[j].x_flown[:, :3]
        dist = np.linalg.norm(own - other, axis=1)
        mine = keep.others == j
        need = float(np.max(keep.bounds[mine] - np.einsum("ij,ij->i", keep.normals[mine],
                                                          other[keep.nodes[mine]])))  # fmt: skip
        m = int(np.nanargmin(dist))
        if dist[m] < need:
            out.append(Conflict(i, j, float(t[m]), float(dist[m]), need))
    return out

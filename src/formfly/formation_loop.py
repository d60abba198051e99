"""Several deputies at once: the joint plan and the closed loop of a formation (``[[deputies]]``).

Each deputy is the single-deputy problem of :meth:`Scenario.for_deputy <formfly.scenario.
Scenario.for_deputy>`: its own state, attitude, thruster, target slot, planners, pointing,
sliding-mode tracker, navigation and plant (formfly's). They share the chief, the node grid and
the attitude steps, and are coupled by the keep-out only:

* **first plan**: the joint plan of :func:`formfly.guidance.formation.joint_plan`
  (sequential convex programming over the deputies' programs; each deputy's program is the
  one its loop would plan its first plan with, rung 0 of the MPC ladder with its margins);
* **re-plans**: at a node, deputy 1, then 2, …, D, in turn (Gauss–Seidel). A deputy that
  re-plans keeps the half-spaces about its active plan against every other deputy's *current*
  plan (the latest, so deputy i sees the re-plans of deputies before it at this node). Plans are
  shared through one flight computer (centralized): every deputy's loop reads the others'
  active plans. A deputy whose active plan is too close to another's current plan (that one
  re-planned) re-plans too (counted as ``replans_keep_out``).

The flown separation is measured on the plant's grid: the recorded states at every attitude
step, and between them, to the plant's step, their cubic Hermite interpolant (RK4's own error
is of the same order, well under a micrometre).

Limitation: formfly's plant only (Basilisk's hosts one deputy).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formfly.core.attitude import body_minus_x_axis
from formfly.geometry import Formation
from formfly.guidance.formation import (
    FormationPlan,
    KeepApart,
    Separation,
    joint_plan,
    sampled_separation,
)
from formfly.guidance.planner import NODE_TABLE_COLUMNS, Planner, check_memory
from formfly.scenario import Scenario, ScenarioError
from formfly.simulation import (
    TRAJECTORY_COLUMNS,
    Disturbances,
    FlightSoftware,
    InfeasiblePlan,
    MpcGuidance,
    OpenLoopGuidance,
    Plant,
    RunResult,
    _summary,
    make_navigation,
    peak_frame_rate,
)

Array = NDArray[np.float64]

#: The closed loop's re-plans keep the keep-out plus this fraction of the plan margin (the
#: first plan keeps all of it): the active plan's half-spaces then have room left for the
#: navigation and tracking errors of the next re-plan, as the MPC aims at a quarter of the
#: box. With the whole margin, re-plans from a noisy estimate rode their half-spaces at full
#: thrust and put burns off: over 20 clusters with J2 and relative GPS, 85 of 88 deputies
#: landed either way, but the worst miss was 3.93 boxes with the whole margin and 1.07 with
#: half (the least distance flown 20.44 m).
REPLAN_MARGIN_FRACTION = 0.5
#: How the deputies share their plans in the closed loop (the summary says it).
COORDINATION = (
    "centralized, sequential: at a node the deputies re-plan in turn, each against the "
    "others' current plans"
)


class FormationInfeasible(Exception):
    """No joint first plan: a deputy has none alone, or the deputies cannot be separated."""

    def __init__(self, plan: FormationPlan) -> None:
        super().__init__(plan.message)
        self.plan = plan


def _plant_step(scenario: Scenario) -> float:
    att = scenario.attitude
    return scenario.simulation.step_s or att.T_s / 5.0


def _distances(scenario: Scenario) -> tuple[float, float, float]:
    spec = scenario.formation
    return spec.keep_out_m, spec.chief_keep_out_m, spec.plan_margin_m


def _require_formation(scenario: Scenario) -> None:
    if not scenario.is_formation:
        raise ValueError("the scenario has a single [deputy]: use formfly.simulation.simulate")


def plan_formation(scenario: Scenario) -> FormationPlan:
    """The joint plan of a formation scenario (``formfly plan``), with its summary."""
    _require_formation(scenario)
    subs = [scenario.for_deputy(i) for i in range(len(scenario.deputies))]
    check_memory(scenario, programs=len(subs))
    planners = [Planner(s) for s in subs]
    keep, chief, margin = _distances(scenario)
    fp = joint_plan(planners, scenario.deputy_names, keep, chief, margin,
                        _plant_step(scenario))  # fmt: skip
    fp.summary = formation_plan_summary(fp)
    return fp


def formation_plan_summary(fp: FormationPlan) -> dict[str, Any]:
    """The plan summary of a formation: the verdict, the fuel price of keeping apart, the
    separations, and each deputy's plan summary under ``deputies``."""
    dv = sum(p.summary.get("delta_v_mps", math.nan) for p in fp.plans)
    dv_alone = sum(p.summary.get("delta_v_mps", math.nan) for p in fp.independent)
    sep, alone = fp.separation, fp.independent_separation
    return {
        "status": fp.status,
        "message": fp.message,
        "keep_out_m": fp.keep_out_m,
        "chief_keep_out_m": fp.chief_keep_out_m,
        "plan_margin_m": fp.margin_m,
        "delta_v_mps": dv,
        "independent_delta_v_mps": dv_alone,
        "safety_delta_v_mps": dv - dv_alone,
        "safety_delta_v_fraction": (dv - dv_alone) / dv_alone if dv_alone > 0 else math.nan,
        # (the joint plans', when there are: none for a formation refused at its start)
        "min_separation_m": None if sep is None else sep.min_pair_m,
        "min_chief_separation_m": None if sep is None else sep.min_chief_m,
        "independent_min_separation_m": None if alone is None else alone.min_pair_m,
        "independent_min_chief_separation_m": None if alone is None else alone.min_chief_m,
        "independent_conflicts": (
            [] if alone is None else [c.as_dict(fp.names) for c in alone.conflicts]
        ),
        "conflicts": [c.as_dict(fp.names) for c in fp.conflicts],
        "sweeps": fp.sweeps,
        "history": fp.history,
        "method": "sequential convex programming: each deputy's SOCP with keep-out "
        "half-spaces about the previous iterate, Gauss-Seidel over the deputies",
        "plan_time_s": fp.plan_time_s,
        "deputies": [
            {"name": name, **p.summary, "independent_delta_v_mps": q.summary.get("delta_v_mps")}
            for name, p, q in zip(fp.names, fp.plans, fp.independent, strict=True)
        ],
    }


def plan_table(plans: list, names: list[str]) -> tuple[list[str], list[str], Array]:
    """(header, deputy names per row, rows) of plan.csv for several deputies."""
    rows, who = [], []
    for name, p in zip(names, plans, strict=True):
        table = p.node_table()
        rows.append(table)
        who += [name] * len(table)
    return ["deputy", *NODE_TABLE_COLUMNS], who, np.vstack(rows)


@dataclass
class FormationRunResult:
    """A formation's closed-loop run: each deputy's :class:`~formfly.simulation.RunResult`,
    the joint first plan, the flown separation and the summary."""

    names: list[str]
    runs: list[RunResult]
    plan: FormationPlan
    separation: Separation
    summary: dict[str, Any]
    scenario: Scenario = field(repr=False)

    @property
    def landed(self) -> bool:
        return bool(self.summary["landed"])

    @property
    def kept_apart(self) -> bool:
        return bool(self.summary["keep_out_kept"])

    def trajectory_table(self) -> tuple[list[str], list[str], Array]:
        """(header, deputy names per row, rows) of trajectory.csv."""
        who = [n for n, r in zip(self.names, self.runs, strict=True) for _ in r.trajectory]
        return ["deputy", *TRAJECTORY_COLUMNS], who, np.vstack([r.trajectory for r in self.runs])


def simulate_formation(
    scenario: Scenario,
    *,
    mode: str | None = None,
    disturbances: list[Disturbances] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> FormationRunResult:
    """Fly every deputy of a formation in closed loop, kept apart (module docstring).

    Parameters
    ----------
    scenario : Scenario
        With ``[[deputies]]``.
    mode : {"mpc", "open-loop"}, optional
        Overrides ``guidance.mode``.
    disturbances : list of Disturbances, optional
        One per deputy (default: none, deputy i's navigation noise seeded with i).
    progress : callable, optional
        progress(step, n_steps) after every attitude step.

    Raises
    ------
    FormationInfeasible
        No joint first plan (its ``plan`` says why: a deputy alone, or which pairs).
    """
    wall0 = time.perf_counter()
    _require_formation(scenario)
    if scenario.simulation.plant != "formfly":
        raise ScenarioError(
            "simulation.plant", scenario.simulation.plant,
            "flies one deputy; several deputies fly on formfly's plant",
        )  # fmt: skip
    g, att = scenario.guidance, scenario.attitude
    mode = mode or g.mode
    if mode not in ("mpc", "open-loop"):
        raise ValueError(f"mode must be 'mpc' or 'open-loop', not {mode!r}")
    names = scenario.deputy_names
    D = len(names)
    subs = [scenario.for_deputy(i) for i in range(D)]
    check_memory(scenario, programs=(2 if mode == "mpc" else 1) * D)
    formations = [Formation.from_scenario(s) for s in subs]
    # (each deputy's sensor has its own noise stream)
    dists = disturbances or [Disturbances(seed=i) for i in range(D)]
    T = att.T_s
    h = _plant_step(scenario)
    n_sub = max(1, round(T / h))
    per_node = round(g.Ts_s / T)
    n_steps = g.N * per_node
    keep, chief, margin = _distances(scenario)

    guidances = [
        MpcGuidance(s, f, peak_frame_rate(f, g.t_f_s)) if mode == "mpc" else OpenLoopGuidance(s, f)
        for s, f in zip(subs, formations, strict=True)
    ]
    first_planners = [gd.ladder[0] if mode == "mpc" else gd.planner for gd in guidances]
    # the first plans start where each deputy's loop believes it is, as one deputy's does
    # (FlightSoftware then makes the same first estimate: the sensors are seeded)
    x0s, axes = [], []
    for s, f, d in zip(subs, formations, dists, strict=True):
        nav = make_navigation(s, f, d)
        nav.observe(0.0, s.deputy.initial_state.tolist())
        q_est, _ = nav.attitude(s.deputy.initial_state.tolist())
        x0s.append(nav.guidance_state())
        axes.append(body_minus_x_axis(q_est))
    if mode == "mpc":
        # (a formation's loops fly without the time reserve: one deputy's first plan searches
        # its length over four plans, and a joint plan is a sequence of programs for all)
        for gd in guidances:
            gd.give_up_reserve()
    joint = joint_plan(first_planners, names, keep, chief, margin, h, x0s=x0s, axes=axes)
    if joint.status == "infeasible" and mode == "mpc":
        # (the loop's first planner keeps margins and says nothing: its diagnosis, as alone)
        joint.message = "; ".join(
            f"{names[i]}: {_refusal(guidances[i], x0s[i], axes[i])}"
            for i, p in enumerate(joint.independent) if not p.feasible
        )  # fmt: skip
    joint.summary = formation_plan_summary(joint)
    if not joint.feasible:
        raise FormationInfeasible(joint)
    plants = [
        Plant(s, f, d, n_steps, T, n_sub) for s, f, d in zip(subs, formations, dists, strict=True)
    ]
    X = [s.deputy.initial_state.tolist() for s in subs]
    fsws = [
        FlightSoftware(s, f, d, mode, plant, x, guidance=gd, first=p)
        for s, f, d, plant, x, gd, p in zip(subs, formations, dists, plants, X, guidances,
                                             joint.plans, strict=True)
    ]  # fmt: skip
    if mode == "mpc":
        for gd in guidances:
            # (soft: a re-plan from a state already inside the margin enters it at a price)
            m = REPLAN_MARGIN_FRACTION * margin
            gd.keep_apart = KeepApart(gd.planners, keep + m if keep > 0 else 0.0,
                                      chief + m if chief > 0 else 0.0, soft=True)  # fmt: skip
    for j in range(n_steps + 1):
        at_node = j % per_node == 0
        for i, fsw in enumerate(fsws):
            fsw.navigate(j, X[i])
            if mode == "mpc" and at_node:
                fsw.guidance.keep_apart.others = [
                    None if k == i else fsws[k].guidance.active.x_flown[:, :3] for k in range(D)
                ]
            fsw.guide(j)
            command = fsw.control(j)
            if command is None:  # (the last step: recorded, not flown)
                continue
            X[i], peak = plants[i].step(j, X[i], *command)
            fsw.flown(j, peak)
        if progress is not None and j < n_steps:
            progress(j + 1, n_steps)

    runs = []
    for s, f, fsw, plant in zip(subs, formations, fsws, plants, strict=True):
        traj = np.array(fsw.rows)
        desired = f.desired_state6(traj[:, 0])
        summary = _summary(s, f, fsw.guidance, fsw.nav, fsw.first, traj, desired, fsw.stats,
                           plant, n_steps, wall0)  # fmt: skip
        runs.append(RunResult(traj, summary, fsw.first, desired, s))
    # (the runs' separation on the plant's grid: module docstring)
    sep = sampled_separation(runs[0].t, [r.trajectory[:, 1:7] for r in runs], keep, chief, h)
    summary = _run_summary(scenario, names, runs, joint, sep, mode, wall0)
    return FormationRunResult(names, runs, joint, sep, summary, scenario)


def _refusal(guidance: MpcGuidance, x0: Array, axis: Array) -> str:
    """Why a deputy's loop has no first plan: its own first plan's refusal (the binding limit,
    or a plan only without the margins, which a formation does not fly)."""
    try:
        guidance.first_plan(x0, axis)
    except InfeasiblePlan as exc:
        return " ".join((exc.plan.message or exc.plan.status).split())
    return "a plan exists only without the closed loop's margins, which a formation keeps"


def _run_summary(scenario, names, runs, joint, sep, mode, wall0) -> dict[str, Any]:
    keep, chief, _ = _distances(scenario)
    D = len(names)
    per = []
    for i, (name, run) in enumerate(zip(names, runs, strict=True)):
        mine = [c for c in sep.conflicts if i in (c.i, c.j)]
        others = [sep.pair_min[i, k] for k in range(D) if k != i]  # (the plant's grid)
        per.append({
            "name": name,
            **run.summary,
            "min_separation_m": float(min(others)) if others else math.inf,
            "min_chief_separation_m": float(np.min(np.linalg.norm(run.trajectory[:, 1:4],
                                                                  axis=1))),
            "keep_out_conflicts": len(mine),
        })  # fmt: skip
    landed = all(r.landed for r in runs)
    kept = not sep.conflicts
    summary: dict[str, Any] = {
        "landed": landed,
        "keep_out_kept": kept,
        "deputies_landed": sum(r.landed for r in runs),
        "deputies": per,
        "min_separation_m": sep.min_pair_m,
        "min_chief_separation_m": sep.min_chief_m,
        "keep_out_m": keep,
        "chief_keep_out_m": chief,
        "separation_checked_on": f"the plant's grid, every {sep.t[1] - sep.t[0]:g} s",
        "conflicts": [c.as_dict(names) for c in sep.conflicts],
        "delta_v_mps": float(sum(r.summary["delta_v_mps"] for r in runs)),
        "guidance_mode": mode,
        "coordination": COORDINATION
        if mode == "mpc"
        else "none: each deputy flies its joint plan open loop",
        "replans": int(sum(r.summary["replans"] for r in runs)),
        "replan_failures": int(sum(r.summary["replan_failures"] for r in runs)),
        "replans_keep_out": int(sum(r.summary.get("replans_keep_out", 0) for r in runs)),
        "replans_keep_out_softened": int(
            sum(r.summary.get("replans_keep_out_softened", 0) for r in runs)
        ),
        "max_body_rate_deg_s": max(r.summary["max_body_rate_deg_s"] for r in runs),
        "plant": "formfly",
        "wall_time_s": time.perf_counter() - wall0,
        "plan": joint.summary,
    }
    summary["notes"] = [_verdict(summary, names, sep)]
    return summary


def _verdict(s: dict[str, Any], names: list[str], sep: Separation) -> str:
    """One line: every deputy landed and kept apart, or what failed."""
    D = len(names)
    parts = []
    if not s["keep_out_kept"]:
        worst = min(sep.conflicts, key=lambda c: c.distance_m / c.required_m)
        pairs = f"{len(sep.conflicts)} pair" + ("s" if len(sep.conflicts) > 1 else "")
        parts.append(f"KEEP-OUT VIOLATED ({pairs}): " + worst.describe(names))
    if not s["landed"]:
        missed = [d["name"] for d in s["deputies"] if not d["landed"]]
        parts.append(f"MISSED the terminal box: {', '.join(missed)} of {D} deputies")
    if parts:
        return "; ".join(parts)
    return (
        f"landed: all {D} deputies in their boxes, closest approach {s['min_separation_m']:.3g} m "
        f"between deputies and {s['min_chief_separation_m']:.4g} m from the chief (keep-out "
        f"{s['keep_out_m']:g} m and {s['chief_keep_out_m']:g} m)"
    )

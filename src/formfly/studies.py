"""The paper's parameter studies (SPEC §9; Wu et al. 2010, Fig. 11–16) as resumable campaigns.

Each study is a grid over scenario keys (or a study parameter), one plan per point. A point
whose program is infeasible is a row with status ``infeasible`` — never a crash, never dropped.

=================  ==========================================  ==================================
study              grid (default)                              measures
=================  ==========================================  ==================================
``amax``           guidance.a_max_mps2: 1.0 … 4.0 mm/s², 13    fuel against the thrust bound
``steps``          guidance.Ts_s × guidance.N: {3,4,5,6,8} s   fuel over the (Ts, N) grid
                   × {100,150,200,250}
``maneuver-time``  maneuver_time_s × guidance.Ts_s:            fuel against t_f = N Ts, several
                   {500 … 1500} s × {4, 5, 10} s (N = t_f/Ts)  (N, Ts) with the same product
``include-angle``  guidance.N: 130 … 300 by 10 (Ts = 5 s)      max include angle, share over the
                                                               limit, against N
``shooting-angle`` shooting_angle_deg: 0 … 350 by 10           fuel against the direction of the
                                                               initial velocity error (SD frame)
=================  ==========================================  ==================================
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formfly.campaign import Campaign
from formfly.geometry import Formation
from formfly.scenario import Scenario, ScenarioError, scenario_from_dict


@dataclass(frozen=True)
class StudyDef:
    name: str
    axes: tuple[tuple[str, tuple[float, ...]], ...]  #: (key, default values), outer first
    title: str


_A_MAX = tuple(float(v) for v in np.round(np.linspace(1e-3, 4e-3, 13), 8))
_PHI = tuple(float(a) for a in range(0, 360, 10))
_T_F = (500.0, 600.0, 700.0, 800.0, 1000.0, 1200.0, 1500.0)
STUDIES: dict[str, StudyDef] = {
    "amax": StudyDef("amax", (("guidance.a_max_mps2", _A_MAX),),
                     "Fuel against the thrust bound (Fig. 11)"),
    "steps": StudyDef("steps", (("guidance.Ts_s", (3.0, 4.0, 5.0, 6.0, 8.0)),
                                ("guidance.N", (100, 150, 200, 250))),
                      "Fuel over the step size and number of steps (Fig. 12)"),
    "maneuver-time": StudyDef("maneuver-time",
                              (("maneuver_time_s", _T_F), ("guidance.Ts_s", (4.0, 5.0, 10.0))),
                              "Fuel against the maneuver time N Ts (Fig. 13)"),
    "include-angle": StudyDef("include-angle", (("guidance.N", tuple(range(130, 301, 10))),),
                              "Include-angle statistics against N (Fig. 14-15)"),
    "shooting-angle": StudyDef("shooting-angle",
                               (("shooting_angle_deg", _PHI),),
                               "Fuel against the shooting angle (Fig. 16)"),
}  # fmt: skip

#: Plan summary keys written per point, after the varying columns and ``point``.
ROW_KEYS = [
    "status", "delta_v_mps", "objective_mps", "propellant_kg", "include_angle_max_deg",
    "include_angle_limit_deg", "include_angle_violations", "include_angle_share_over",
    "include_angle_threshold_mps2",
    *[f"terminal_position_error_m_{i}" for i in range(3)],
    *[f"terminal_velocity_error_mps_{i}" for i in range(3)],
    "control_hold", "N", "Ts_s", "iterations", "consistent", "solver", "solve_time_s",
    "plan_time_s", "message",
]  # fmt: skip
#: Columns that measure time, not physics (excluded when comparing campaigns).
TIMING_KEYS = ("solve_time_s", "plan_time_s", "wall_time_s")


def parse_grid(text: str, study: StudyDef) -> tuple[str, tuple[float, ...]]:
    """``KEY=[v1, v2, …]`` or ``KEY=start:stop:count`` (inclusive linspace)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    known = [k for k, _ in study.axes]
    if not sep or key not in known:
        raise ScenarioError(
            "--grid", text, f"expected KEY=VALUES with KEY one of {', '.join(known)}"
        )
    values = values.strip()
    try:
        if ":" in values and not values.startswith("["):
            start, stop, count = values.split(":")
            n = int(count)
            if n < 1:
                raise ValueError
            grid = tuple(float(v) for v in np.linspace(float(start), float(stop), n))
        else:
            parsed = tomllib.loads(f"v = {values}")["v"]
            if not isinstance(parsed, list) or not parsed:
                raise ValueError
            grid = tuple(parsed)
        if not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in grid
        ):
            raise ValueError
    except (ValueError, tomllib.TOMLDecodeError):
        raise ScenarioError(
            "--grid", text, "values must be a TOML list of numbers or start:stop:count"
        ) from None
    if key == "guidance.N":
        if not all(float(v).is_integer() for v in grid):
            raise ScenarioError("--grid", text, "guidance.N takes whole numbers")
        grid = tuple(int(v) for v in grid)
    return key, grid


def shooting_velocity(scenario: Scenario, formation: Formation, angle_deg: float) -> np.ndarray:
    """v₀ for shooting angle φ (SPEC §9): keep r₀ and |v_e0|, turn v_e0 in the SD frame.

    X_s along r_e0 = r₀ − r_d0, Z_s along r_e0 × v_e0, Y_s = Z_s × X_s;
    v_e0(φ) = |v_e0| (cos φ Y_s + sin φ X_s), v₀ = v_d0 + v_e0(φ).
    """
    r_d0, v_d0 = formation.desired_state(0.0)
    r_e = scenario.deputy.r0_m - r_d0
    v_e = scenario.deputy.v0_mps - v_d0
    x_s = r_e / np.linalg.norm(r_e)
    z_s = np.cross(r_e, v_e)
    z_s /= np.linalg.norm(z_s)
    y_s = np.cross(z_s, x_s)
    phi = math.radians(angle_deg)
    return v_d0 + np.linalg.norm(v_e) * (math.cos(phi) * y_s + math.sin(phi) * x_s)


def _overrides(raw: dict, point: dict) -> dict[str, Any]:
    """Scenario overrides of one point (file units)."""
    values = dict(point["values"])
    out: dict[str, Any] = {}
    if "maneuver_time_s" in values:
        out["guidance.N"] = round(values.pop("maneuver_time_s") / values["guidance.Ts_s"])
    if "shooting_angle_deg" in values:
        scn = scenario_from_dict(raw)
        v0 = shooting_velocity(scn, Formation.from_scenario(scn), values.pop("shooting_angle_deg"))
        out["deputy.v0_mps"] = [float(v) for v in v0]
    out.update(values)
    return out


def evaluate_point(context: dict, point: dict) -> dict[str, Any]:
    """One plan of a study (top level, so that process pools and Dask can ship it)."""
    from formfly.guidance import PlanOptions, plan
    from formfly.scenario import apply_overrides

    scn = scenario_from_dict(apply_overrides(context["scenario"], point["overrides"]))
    result = plan(scn, options=PlanOptions(suggest_horizon=False))
    s = result.summary
    pairs = 0
    if result.a is not None:
        norms = np.linalg.norm(result.a, axis=1)
        on = norms > s["include_angle_threshold_mps2"]
        pairs = int(np.sum(on[1:] & on[:-1]))
    row = {**point["values"], **{k: v for k, v in s.items() if k != "history"}}
    row["N"], row["Ts_s"] = scn.guidance.N, scn.guidance.Ts_s
    if pairs:
        row["include_angle_share_over"] = s["include_angle_violations"] / pairs
    return row


def build_study(
    name: str, scenario: Scenario, out: Path, grids: list[str] | None = None
) -> Campaign:
    """The campaign of study ``name`` on ``scenario``, with optional ``--grid`` overrides."""
    if name not in STUDIES:
        raise ScenarioError("study", name, f"unknown study (known: {', '.join(STUDIES)})")
    study = STUDIES[name]
    axes = dict(study.axes)
    for text in grids or []:
        key, values = parse_grid(text, study)
        axes[key] = values
    keys = [k for k, _ in study.axes]
    points = []
    for index, combo in enumerate(itertools.product(*(axes[k] for k in keys))):
        values = dict(zip(keys, combo, strict=True))
        point = {"index": index, "values": values}
        if "maneuver_time_s" in values:
            n = values["maneuver_time_s"] / values["guidance.Ts_s"]
            if abs(n - round(n)) > 1e-9:
                raise ScenarioError(
                    "--grid",
                    f"maneuver_time_s={values['maneuver_time_s']}",
                    f"not a whole number of steps of Ts = {values['guidance.Ts_s']} s",
                )
        point["overrides"] = _overrides(scenario.raw, point)
        scenario.with_overrides(point["overrides"])  # every point is validated before any runs
        points.append(point)
    header = [*keys, "point", *ROW_KEYS]
    identity = {
        "kind": f"study:{name}",
        "scenario": scenario.raw,
        "grid": {k: list(axes[k]) for k in keys},
    }
    return Campaign(out, identity, points, header, evaluate_point, {"scenario": scenario.raw})


def study_figure(name: str, rows: list[dict[str, Any]], scenario: Scenario, path: Path) -> Path:
    """The study's figure in the paper's form; infeasible points drawn as red crosses."""
    from formfly.figures import study_plot

    return study_plot(STUDIES[name], rows, scenario, path)

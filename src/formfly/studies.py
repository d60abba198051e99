"""The paper's parameter studies (Wu et al. 2010, Fig. 11–16) as resumable campaigns.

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

The closed-loop study ``robustness`` (:data:`CLOSED_LOOP`) is a *family*, not a grid: each of
its axes is varied alone from the given scenario, one closed-loop run
(:func:`formfly.simulation.simulate`, perfect navigation, no dispersion) per point:

=======================  ============================  =========================================
axis (``--grid`` key)    family (default)              varies
=======================  ============================  =========================================
``guidance.N``           150, 200, 300 (Ts unchanged)  the horizon
``guidance.a_max_mps2``  0.002, 0.005 m/s²             the thrust bound
``attitude_seed``        0 … 9                         ``deputy.q0``: a uniform random unit
                                                       quaternion (:func:`random_attitude`)
``shooting_angle_deg``   0 … 330 by 30                 ``deputy.v0_mps``, as ``shooting-angle``
=======================  ============================  =========================================

27 points; status ``landed`` (all six axes in the terminal box), ``missed``, ``infeasible``
(the loop's first plan; the row says why) or ``failed`` (the first plan's solver gave no
answer — not a proof of infeasibility).
"""

from __future__ import annotations

import itertools
import math
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formfly.campaign import Campaign
from formfly.geometry import Formation
from formfly.random_study import NAME as RANDOM_STUDY
from formfly.random_study import random_scenario  # noqa: F401  (the public generator)
from formfly.scenario import Scenario, ScenarioError, apply_overrides, scenario_from_dict


@dataclass(frozen=True)
class Axis:
    """One axis of a study: a scenario key, or a study parameter that derives scenario keys."""

    key: str  #: the ``--grid`` key and the results column
    values: tuple[float, ...]  #: the default grid (or family) values
    #: a study parameter's scenario overrides (file units) from the base scenario as written
    #: and the point's values; ``None``: ``key`` is itself a scenario key
    derive: Callable[[dict, dict[str, Any]], dict[str, Any]] | None = None
    integer: bool = False  #: whole numbers only (``--grid`` checks)
    minimum: float | None = None  #: the smallest value ``--grid`` takes
    #: what a family's point on this axis varies (the ``varies`` column); default ``key``
    varies: str | None = None
    #: extra values a point records beside the axis value (e.g. the drawn ``deputy.q0``)
    record: Callable[[Any], dict[str, Any]] | None = None
    #: the results columns of ``record`` (a list is flattened to ``name_0``, ``name_1`` …)
    record_columns: tuple[str, ...] = ()


@dataclass(frozen=True)
class Curve:
    """One curve of a grid study's figure: ``scale * row[key]`` against the figure's x."""

    key: str
    label: str
    style: str = "o-"
    scale: float = 1.0
    twin: bool = False  #: on a second y axis (right)
    marker_size: float | None = None  #: points (None: matplotlib's)


@dataclass(frozen=True)
class StudyFigure:
    """How a grid study is drawn (:func:`formfly.figures.study_plot` reads it)."""

    x: Callable[[dict[str, Any]], float]  #: x of a row (feasible or not)
    xlabel: Callable[[Scenario], str]
    curves: tuple[Curve, ...]
    ylabel: str = "delta-v, m/s"
    twin_ylabel: str = ""
    #: one curve per value of this column (its label from ``series_label``); None: one set
    series: str | None = None
    series_label: Callable[[float], str] = str
    #: a horizontal limit line: (value, label) for a scenario; None: none
    limit: Callable[[Scenario], tuple[float, str]] | None = None
    xlim: tuple[float, float] | None = None


@dataclass(frozen=True)
class StudyDef:
    """One study, whole: its axes, how a point is evaluated, its columns and its figure.

    A new study is one entry in :data:`STUDIES` or :data:`CLOSED_LOOP`; nothing else in the
    package branches on study names.
    """

    name: str
    axes: tuple[Axis, ...]  #: outer first
    title: str
    #: one point → one row (top level, so that process pools and Dask can ship it)
    evaluate: Callable[[dict, dict], dict[str, Any]]
    row_keys: tuple[str, ...]  #: the evaluation's columns, after the varying ones
    #: ``False``: a grid (every combination of the axes), one plan per point; ``True``: a family
    #: (each axis varied alone from the scenario), one closed-loop run per point.
    family: bool = False
    figure: StudyFigure | None = None  #: a grid study's figure (families share theirs)

    def axis(self, key: str) -> Axis:
        return next(a for a in self.axes if a.key == key)

    def overrides(self, raw: dict, values: dict[str, Any]) -> dict[str, Any]:
        """Scenario overrides (file units) of the point ``values``: each axis's own."""
        values = dict(values)
        out: dict[str, Any] = {}
        for axis in self.axes:
            if axis.key not in values:
                continue
            value = values.pop(axis.key)
            for key in axis.record(value) if axis.record else ():
                values.pop(key, None)  # the row's copy of what the axis derives
            out.update(
                axis.derive(raw, {**values, axis.key: value}) if axis.derive else {axis.key: value}
            )
        out.update(values)
        return out

    def columns(self, keys: list[str]) -> list[str]:
        """The varying columns of ``keys`` (axes), each followed by what its axis records."""
        cols: list[str] = []
        for key in keys:
            cols += [key, *self.axis(key).record_columns]
        return cols


def _steps_of_maneuver_time(raw: dict, values: dict[str, Any]) -> dict[str, Any]:
    """N = t_f / Ts, which must be whole."""
    ts = values.get("guidance.Ts_s", raw.get("guidance", {}).get("Ts_s"))
    n = values["maneuver_time_s"] / ts
    if abs(n - round(n)) > 1e-9:
        raise ScenarioError(
            "--grid",
            f"maneuver_time_s={values['maneuver_time_s']}",
            f"not a whole number of steps of Ts = {ts} s",
        )
    return {"guidance.N": round(n)}


def _velocity_of_shooting_angle(raw: dict, values: dict[str, Any]) -> dict[str, Any]:
    scn = scenario_from_dict(raw)
    v0 = shooting_velocity(scn, Formation.from_scenario(scn), values["shooting_angle_deg"])
    return {"deputy.v0_mps": [float(v) for v in v0]}


def _drawn_attitude(seed: int) -> dict[str, Any]:
    """``deputy.q0`` drawn from ``seed`` (file units): what the axis derives and records."""
    return {"deputy.q0": [float(v) for v in random_attitude(seed)]}


def _attitude_of_seed(raw: dict, values: dict[str, Any]) -> dict[str, Any]:
    return _drawn_attitude(values["attitude_seed"])


def _steps_axis(values: tuple[int, ...]) -> Axis:
    return Axis("guidance.N", values, integer=True, minimum=1)


def _shooting_axis(values: tuple[float, ...]) -> Axis:
    return Axis("shooting_angle_deg", values, derive=_velocity_of_shooting_angle)


def _dv(label: str = "delta-v") -> Curve:
    return Curve("delta_v_mps", label)


def _ts_label(ts: float) -> str:
    return f"Ts = {ts:g} s"


def _include_angle_limit(scn: Scenario) -> tuple[float, str]:
    g = scn.guidance
    return math.degrees(g.omega_max_rad_s * g.Ts_s), r"limit $\omega_{max} T_s$"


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
TIMING_KEYS = (
    "solve_time_s",
    "plan_time_s",
    "wall_time_s",
    "replan_time_median_s",
    "replan_time_max_s",
    "compile_time_s",
)

#: Run-summary keys written per point of a closed-loop study, after the varying columns,
#: ``point`` and ``varies`` (the scenario key of the point's axis).
FLIGHT_ROW_KEYS = [
    "status", "landed",
    *[f"in_box_{i}" for i in range(6)],
    *[f"terminal_position_error_m_{i}" for i in range(3)],
    *[f"terminal_velocity_error_mps_{i}" for i in range(3)],
    "terminal_position_error_inf_m", "terminal_velocity_error_inf_mps",
    "delta_v_mps", "plan_delta_v_mps", "delta_v_plan_ratio",
    "replans", "replan_failures", "replan_fallbacks",
    *[f"replan_fallbacks_{i}" for i in (1, 2, 3, 4)],
    "replan_box_given_up",
    "max_body_rate_deg_s", "max_pointing_error_deg", "mean_pointing_error_deg",
    "guidance_mode", "N", "Ts_s", "a_max_mps2", "plan_status", "wall_time_s", "message",
]  # fmt: skip


def parse_grid(text: str, study: StudyDef) -> tuple[str, tuple[float, ...]]:
    """``KEY=[v1, v2, …]`` or ``KEY=start:stop:count`` (inclusive linspace).

    In a family (``study.family``) ``KEY=[]`` drops the axis.
    """
    key, sep, values = text.partition("=")
    key = key.strip()
    known = [a.key for a in study.axes]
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
            if not isinstance(parsed, list) or not (parsed or study.family):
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
    axis = study.axis(key)
    if axis.integer:
        low = axis.minimum
        if not all(float(v).is_integer() and (low is None or v >= low) for v in grid):
            at_least = "" if low is None else f" >= {low:g}"
            raise ScenarioError("--grid", text, f"{key} takes whole numbers{at_least}")
        grid = tuple(int(v) for v in grid)
    return key, grid


def random_attitude(seed: int) -> np.ndarray:
    """A uniform random unit quaternion (scalar last, scalar part >= 0) from ``seed`` alone.

    Four standard normals from ``numpy.random.default_rng(seed)``, normalized: the normal
    distribution in R⁴ is isotropic, so the direction is uniform on S³, i.e. a uniform rotation.
    """
    q = np.random.default_rng(seed).standard_normal(4)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def shooting_velocity(scenario: Scenario, formation: Formation, angle_deg: float) -> np.ndarray:
    """v₀ for shooting angle φ (docs/studies.md): keep r₀ and |v_e0|, turn v_e0 in the SD frame.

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


def _first_plan_diagnosis(scn: Scenario, first: Any) -> str:
    """One line on why the loop's first plan failed: its own message, else a diagnosis.

    The closed loop plans with margins and skips the (costly) diagnosis; the same program is
    planned again here with the diagnosis on, and the margins are named.
    """
    from formfly.guidance import PlanOptions, plan

    if first.message:
        return " ".join(str(first.message).split())
    summary = first.summary or {}
    g = scn.guidance
    if first.status != "infeasible":
        return f"the closed loop's first plan ended with solver status {first.status!r}"
    planned = getattr(first, "scenario", None) or scn
    message = ""
    try:
        again = plan(
            planned,
            respect_initial_attitude=summary.get("respect_initial_attitude"),
            options=PlanOptions(box_fraction=summary.get("box_fraction", 0.999)),
        )
        if again.status == "infeasible":
            message = " ".join(again.message.split())
    except Exception:  # the diagnosis is a courtesy: the row must be written all the same
        message = ""
    message = message or f"no feasible plan for N = {g.N}, Ts = {g.Ts_s:g} s"
    pg = planned.guidance
    margins = []
    if not math.isclose(pg.a_max_mps2, g.a_max_mps2, rel_tol=1e-12):
        margins.append(f"a_max at {pg.a_max_mps2 / g.a_max_mps2:.0%} of guidance.a_max_mps2")
    if not math.isclose(pg.omega_max_rad_s, g.omega_max_rad_s, rel_tol=1e-12):
        margins.append(
            f"omega_max at {pg.omega_max_rad_s / g.omega_max_rad_s:.0%} of guidance.omega_max_deg_s"
        )
    if summary.get("box_fraction", 1.0) < 0.99:
        margins.append(f"aiming at {summary['box_fraction']:.0%} of the box")
    if summary.get("respect_initial_attitude") and not g.respect_initial_attitude:
        margins.append("first thrust within reach of deputy.q0")
    if margins:
        message += f" [the closed loop's first plan: {', '.join(margins)}]"
    return message


def evaluate_flight(context: dict, point: dict) -> dict[str, Any]:
    """One closed-loop run of a family (top level, so that process pools and Dask can ship it)."""
    from formfly.simulation import InfeasiblePlan, simulate

    wall0 = time.perf_counter()
    scn = scenario_from_dict(apply_overrides(context["scenario"], point["overrides"]))
    g = scn.guidance
    row: dict[str, Any] = {
        **point["values"],
        "varies": point["varies"],
        "guidance_mode": g.mode,
        "N": g.N,
        "Ts_s": g.Ts_s,
        "a_max_mps2": g.a_max_mps2,
    }
    try:
        result = simulate(scn)
    except InfeasiblePlan as exc:
        first = exc.plan
        return {
            **row,
            "status": "infeasible" if first.status == "infeasible" else "failed",
            "landed": False,
            "plan_status": first.status,
            "message": _first_plan_diagnosis(scn, first),
            "wall_time_s": time.perf_counter() - wall0,
        }
    s = result.summary
    pos = [float(v) for v in s["terminal_position_error_m"]]
    vel = [float(v) for v in s["terminal_velocity_error_mps"]]
    in_box = [bool(v) for v in s["in_box"]]
    landed = bool(s.get("landed", all(in_box)))
    fallbacks = {str(k): int(v) for k, v in (s.get("replan_fallbacks") or {}).items()}
    plan_summary = s.get("plan") or {}
    return {
        **row,
        "status": "landed" if landed else "missed",
        "landed": landed,
        "in_box": in_box,
        "terminal_position_error_m": pos,
        "terminal_velocity_error_mps": vel,
        "terminal_position_error_inf_m": max(abs(v) for v in pos),
        "terminal_velocity_error_inf_mps": max(abs(v) for v in vel),
        "delta_v_mps": s.get("delta_v_mps"),
        "plan_delta_v_mps": plan_summary.get("delta_v_mps"),
        "delta_v_plan_ratio": s.get("delta_v_plan_ratio"),
        "replans": s.get("replans"),
        "replan_failures": s.get("replan_failures"),
        "replan_fallbacks": sum(fallbacks.values()),
        **{f"replan_fallbacks_{i}": fallbacks.get(str(i), 0) for i in (1, 2, 3, 4)},
        "replan_box_given_up": s.get("replan_box_given_up", 0),
        "max_body_rate_deg_s": s.get("max_body_rate_deg_s"),
        "max_pointing_error_deg": s.get("max_pointing_error_deg"),
        "mean_pointing_error_deg": s.get("mean_pointing_error_deg"),
        "guidance_mode": s.get("guidance_mode", g.mode),
        "plan_status": plan_summary.get("status", "optimal"),
        "message": "; ".join(s.get("notes") or []),
        "wall_time_s": time.perf_counter() - wall0,
    }


_A_MAX = tuple(float(v) for v in np.round(np.linspace(1e-3, 4e-3, 13), 8))
_PHI = tuple(float(a) for a in range(0, 360, 10))
_T_F = (500.0, 600.0, 700.0, 800.0, 1000.0, 1200.0, 1500.0)
_TS = Axis("guidance.Ts_s", (4.0, 5.0, 10.0))

#: The paper's plan studies (Fig. 11–16): grids, one plan per point.
STUDIES: dict[str, StudyDef] = {
    s.name: s
    for s in (
        StudyDef(
            "amax", (Axis("guidance.a_max_mps2", _A_MAX),),
            "Fuel against the thrust bound (Fig. 11)", evaluate_point, tuple(ROW_KEYS),
            figure=StudyFigure(
                x=lambda r: r["guidance.a_max_mps2"] * 1e3,
                xlabel=lambda scn: "thrust acceleration bound a_max, mm/s$^2$",
                curves=(
                    _dv("delta-v (actual)"),
                    Curve("objective_mps", "objective", "s--", marker_size=4),
                ),
            ),
        ),
        StudyDef(
            "steps",
            (Axis("guidance.Ts_s", (3.0, 4.0, 5.0, 6.0, 8.0)), _steps_axis((100, 150, 200, 250))),
            "Fuel over the step size and number of steps (Fig. 12)", evaluate_point,
            tuple(ROW_KEYS),
            figure=StudyFigure(
                x=lambda r: r["N"], xlabel=lambda scn: "number of steps N", curves=(_dv(),),
                series="guidance.Ts_s", series_label=_ts_label,
            ),
        ),
        StudyDef(
            "maneuver-time",
            (Axis("maneuver_time_s", _T_F, derive=_steps_of_maneuver_time), _TS),
            "Fuel against the maneuver time N Ts (Fig. 13)", evaluate_point, tuple(ROW_KEYS),
            figure=StudyFigure(
                x=lambda r: r["N"] * r["Ts_s"], xlabel=lambda scn: "maneuver time N Ts, s",
                curves=(_dv(),), series="guidance.Ts_s", series_label=_ts_label,
            ),
        ),
        StudyDef(
            "include-angle", (_steps_axis(tuple(range(130, 301, 10))),),
            "Include-angle statistics against N (Fig. 14-15)", evaluate_point, tuple(ROW_KEYS),
            figure=StudyFigure(
                x=lambda r: r["N"],
                xlabel=lambda scn: f"number of steps N (Ts = {scn.guidance.Ts_s:g} s)",
                curves=(
                    Curve("include_angle_max_deg", "max include angle"),
                    Curve("include_angle_share_over", "share over the limit", "s--", 100.0,
                          twin=True, marker_size=4),
                ),
                ylabel="include angle, deg", twin_ylabel="pairs over the limit, %",
                limit=_include_angle_limit,
            ),
        ),
        StudyDef(
            "shooting-angle", (_shooting_axis(_PHI),),
            "Fuel against the shooting angle (Fig. 16)", evaluate_point, tuple(ROW_KEYS),
            figure=StudyFigure(
                x=lambda r: r["shooting_angle_deg"], xlabel=lambda scn: "shooting angle, deg",
                curves=(_dv(),), xlim=(0.0, 360.0),
            ),
        ),
    )
}  # fmt: skip

#: Closed-loop studies: families of scenarios, each axis varied alone (one run per point).
CLOSED_LOOP: dict[str, StudyDef] = {
    "robustness": StudyDef(
        "robustness",
        (
            _steps_axis((150, 200, 300)),
            Axis("guidance.a_max_mps2", (0.002, 0.005)),
            Axis(
                "attitude_seed", tuple(range(10)), derive=_attitude_of_seed, integer=True,
                minimum=0, varies="deputy.q0",
                record=_drawn_attitude,
                record_columns=tuple(f"deputy.q0_{i}" for i in range(4)),
            ),
            _shooting_axis(tuple(float(a) for a in range(0, 360, 30))),
        ),
        "Closed-loop landing over a family of scenarios",
        evaluate_flight,
        tuple(FLIGHT_ROW_KEYS),
        family=True,
    ),
}  # fmt: skip


def _point(study: StudyDef, scenario: Scenario, index: int, values: dict[str, Any]) -> dict:
    """One validated point: its values (with what its axes record) and its overrides."""
    for key in list(values):
        axis = study.axis(key)
        if axis.record:
            values.update(axis.record(values[key]))
    point: dict[str, Any] = {"index": index, "values": values}
    point["overrides"] = study.overrides(scenario.raw, values)
    scenario.with_overrides(point["overrides"])  # every point is validated before any runs
    return point


def _points(study: StudyDef, axes: dict, scenario: Scenario) -> list[dict]:
    """A grid's every combination, or a family's axes each varied alone, in axis order."""
    keys = [a.key for a in study.axes]
    if not study.family:
        combos = itertools.product(*(axes[k] for k in keys))
        return [
            _point(study, scenario, i, dict(zip(keys, c, strict=True)))
            for i, c in enumerate(combos)
        ]
    points = []
    for axis in study.axes:
        for value in axes[axis.key]:
            point = _point(study, scenario, len(points), {axis.key: value})
            point["varies"] = axis.varies or axis.key
            points.append(point)
    return points


def study_names() -> list[str]:
    """Every study ``formfly study`` takes: the paper's plan studies, then the closed-loop ones,
    then ``random`` (closed-loop runs over drawn scenarios, :mod:`formfly.random_study`)."""
    return [*STUDIES, *CLOSED_LOOP, RANDOM_STUDY]


def study_definition(name: str) -> StudyDef:
    """The study called ``name``, from :data:`STUDIES` or :data:`CLOSED_LOOP`."""
    known = {**STUDIES, **CLOSED_LOOP}
    if name not in known:
        raise ScenarioError("study", name, f"unknown study (known: {', '.join(known)})")
    return known[name]


def build_study(
    name: str, scenario: Scenario, out: Path, grids: list[str] | None = None
) -> Campaign:
    """The campaign of study ``name`` on ``scenario``, with optional ``--grid`` overrides."""
    study = study_definition(name)
    axes = {a.key: a.values for a in study.axes}
    for text in grids or []:
        key, values = parse_grid(text, study)
        axes[key] = values
    keys = [a.key for a in study.axes]
    fixed = ["point", "varies"] if study.family else ["point"]
    header = [*study.columns(keys), *fixed, *study.row_keys]
    identity = {
        "kind": f"study:{name}",
        "scenario": scenario.raw,
        "grid": {k: list(axes[k]) for k in keys},
    }
    points = _points(study, axes, scenario)
    return Campaign(out, identity, points, header, study.evaluate, {"scenario": scenario.raw})


def study_figure(name: str, rows: list[dict[str, Any]], scenario: Scenario, path: Path) -> Path:
    """The study's figure in the paper's form; infeasible points marked along the x axis."""
    from formfly.figures import robustness_plot, study_plot

    study = study_definition(name)
    if study.family:
        return robustness_plot(rows, scenario, path)
    return study_plot(study, rows, scenario, path)


def point_label(row: dict[str, Any]) -> str:
    """What a family's point varies: ``guidance.N = 300``, ``deputy.q0 (attitude_seed 3)``."""
    if row.get("attitude_seed") is not None:
        return f"deputy.q0 (attitude_seed {row['attitude_seed']})"
    if row.get("shooting_angle_deg") is not None:
        return f"shooting_angle_deg = {row['shooting_angle_deg']:g}"
    key = row.get("varies")
    return f"{key} = {row.get(key)}" if key in row else str(key)


def robustness_summary(rows: list[dict[str, Any]], scenario: Scenario) -> dict[str, Any]:
    """Points, feasible (flown), landed, the landing rate landed / feasible, and what missed."""
    g = scenario.guidance
    flown = [r for r in rows if r.get("status") in ("landed", "missed")]
    landed = [r for r in flown if r.get("landed")]
    rate = len(landed) / len(flown) if flown else None

    def brief(r: dict[str, Any], *keys: str) -> dict[str, Any]:
        return {"point": r["point"], "varies": r.get("varies"), "label": point_label(r)} | {
            k: r.get(k) for k in keys
        }

    errors = ("terminal_position_error_inf_m", "terminal_velocity_error_inf_mps")
    by_varies: dict[str, dict[str, int]] = {}
    for r in rows:
        group = by_varies.setdefault(
            str(r.get("varies")), {"points": 0, "feasible": 0, "landed": 0}
        )
        group["points"] += 1
        group["feasible"] += r.get("status") in ("landed", "missed")
        group["landed"] += r.get("status") in ("landed", "missed") and bool(r.get("landed"))
    return {
        "points": len(rows),
        "feasible": len(flown),
        "landed": len(landed),
        "missed": len(flown) - len(landed),
        "infeasible": sum(r.get("status") == "infeasible" for r in rows),
        "failed": sum(r.get("status") not in ("landed", "missed", "infeasible") for r in rows),
        "landing_rate": rate,
        "landing_rate_percent": None if rate is None else 100.0 * rate,
        "box_position_m": g.box_position_m,
        "box_velocity_mps": g.box_velocity_mps,
        "by_varies": by_varies,
        "missed_points": [
            brief(r, *errors, *[f"in_box_{i}" for i in range(6)])
            for r in flown
            if not r.get("landed")
        ],
        "infeasible_points": [
            brief(r, "status", "message")
            for r in rows
            if r.get("status") not in ("landed", "missed")
        ],
    }


def format_robustness(summary: dict[str, Any], out: Path) -> str:
    """The text report: the landing rate on the first line, then what missed and why not flown."""
    rate = summary["landing_rate_percent"]
    percent = "n/a" if rate is None else f"{rate:.1f} %"
    failed = f", {summary['failed']} failed" if summary["failed"] else ""
    lines = [
        f"robustness: {summary['landed']} of {summary['feasible']} feasible points landed "
        f"({percent}), {summary['infeasible']} infeasible{failed}"
    ]
    box_r, box_v = summary["box_position_m"], summary["box_velocity_mps"]
    for m in summary["missed_points"]:
        lines.append(
            f"  missed     point {m['point']:>2}  {m['label']}: |dr|inf = "
            f"{m['terminal_position_error_inf_m']:.3g} m (box {box_r:g} m), |dv|inf = "
            f"{m['terminal_velocity_error_inf_mps'] * 1e3:.3g} mm/s (box {box_v * 1e3:g} mm/s)"
        )
    for m in summary["infeasible_points"]:
        lines.append(f"  {m['status']:<10} point {m['point']:>2}  {m['label']}: {m['message']}")
    lines.append(f"{summary['points']} points, files in {out}")
    return "\n".join(lines)

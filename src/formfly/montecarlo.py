"""Monte Carlo campaigns: closed-loop runs when reality differs from the model.

Each run draws its dispersions from a generator seeded by (campaign seed, run index) — the same
for every guidance mode of that run, so modes are compared on identical draws — and flies the
scenario with :func:`formfly.simulation.simulate`. The defaults are a LEO formation as flown:
J2 in the model and the plant, differential drag in the plant only, relative-GPS navigation
through the filter, thrust and attitude errors.

=================================  ============  ===============================================
key (``montecarlo.*``)             default       what it does
=================================  ============  ===============================================
``sensor``                         relative-gps  the navigation sensor flown, unless the scenario
                                                 sets ``navigation.sensor`` itself
``j2``                             true          J2 in the guidance model *and* the plant
                                                 (sets ``dynamics.j2``)
``drag``                           true          differential drag in the plant only (sets
                                                 ``dynamics.drag``)
``ballistic_sigma_fraction``       0.2           each spacecraft's ballistic coefficient
                                                 B (1 + σ·N(0, 1)), per run (floor 0.05 B)
``thrust_magnitude_sigma``         0.01          thrust scale 1 + σ·N(0, 1), per run
``thrust_misalignment_sigma_deg``  0.1           thruster axis tilted off body −x by N(0, σ)
                                                 about each transverse axis, per run
``initial_attitude_sigma_deg``     2.0           true initial attitude off q̄₀ by N(0, σ) per axis
``initial_rate_sigma_deg_s``       0.01          true initial rate ω₀ + N(0, σ) per axis
``nav_attitude_sigma_deg``         0.01          attitude-knowledge error (small rotation) per
                                                 axis, every attitude step
``nav_rate_sigma_deg_s``           0.001         body-rate knowledge error per axis
``nav_position_sigma_m``           0             extra white error on the relative position
                                                 guidance sees at each node (on top of the
                                                 navigation part's estimate)
``nav_velocity_sigma_mps``         0             the same on the relative velocity
``modes``                          both          guidance modes flown on each draw
=================================  ============  ===============================================

Each run also records the navigation filter's terminal estimation error, so that a miss can be
told apart as navigation (the estimate was off) or control (the estimate was right, the deputy
was not).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from formfly.campaign import Campaign
from formfly.core.attitude import rotated
from formfly.scenario import GuidanceSpec, Scenario, apply_overrides, scenario_from_dict

#: Run-summary keys written per run, after ``run``, ``seed`` and ``point``.
ROW_KEYS = [
    "guidance_mode", "in_box_all",
    *[f"terminal_position_error_m_{i}" for i in range(3)],
    *[f"terminal_velocity_error_mps_{i}" for i in range(3)],
    *[f"in_box_{i}" for i in range(6)],
    "delta_v_mps", "delta_v_plan_ratio", "max_body_rate_deg_s", "max_pointing_error_deg",
    "mean_pointing_error_deg", "replans", "replan_failures", "status", "wall_time_s",
    "thrust_scale", "thrust_misalignment_deg", "initial_attitude_error_deg",
    "initial_rate_error_deg_s", "landed", "replan_box_given_up", "navigation_sensor",
    *[f"navigation_terminal_position_error_m_{i}" for i in range(3)],
    *[f"navigation_terminal_velocity_error_mps_{i}" for i in range(3)],
    "ballistic_ratio_deputy", "ballistic_ratio_chief",
    "navigation_limited_hit_probability", "margin_scale",
]  # fmt: skip


def run_seed(seed: int, run: int) -> int:
    """The integer seed of run ``run`` in campaign ``seed``: reproducible on its own."""
    return int(np.random.SeedSequence([seed, run]).generate_state(1, dtype=np.uint64)[0] >> 1)


def draw(scenario: Scenario, seed: int) -> tuple[dict[str, Any], Any, dict[str, float]]:
    """One run's dispersions: scenario overrides, simulation disturbances, what was drawn."""
    from formfly.simulation import Disturbances

    mc = scenario.montecarlo
    rng = np.random.default_rng(seed)
    scale = 1.0 + mc["thrust_magnitude_sigma"] * rng.standard_normal()
    tilt = np.radians(mc["thrust_misalignment_sigma_deg"]) * rng.standard_normal(2)
    axis_b = np.array([-1.0, tilt[0], tilt[1]])
    axis_b /= np.linalg.norm(axis_b)
    dq = np.radians(mc["initial_attitude_sigma_deg"]) * rng.standard_normal(3)
    angle = float(np.linalg.norm(dq))
    q0 = rotated(scenario.deputy.q0, dq / angle, angle) if angle > 0 else scenario.deputy.q0
    dw = np.radians(mc["initial_rate_sigma_deg_s"]) * rng.standard_normal(3)
    nav_seed = int(rng.integers(2**62))
    ballistic = np.maximum(1.0 + mc["ballistic_sigma_fraction"] * rng.standard_normal(2), 0.05)
    dyn = scenario.dynamics
    overrides = {
        "deputy.q0": [float(v) for v in q0],
        "deputy.w0_radps": [float(v) for v in scenario.deputy.w0_radps + dw],
        "dynamics.j2": bool(mc["j2"]),
        "dynamics.drag": bool(mc["drag"]),
        "dynamics.deputy_ballistic_m2_kg": float(dyn.deputy_ballistic_m2_kg * ballistic[0]),
        "dynamics.chief_ballistic_m2_kg": float(dyn.chief_ballistic_m2_kg * ballistic[1]),
    }
    if "sensor" not in scenario.raw.get("navigation", {}):
        overrides["navigation.sensor"] = mc["sensor"]
    disturbances = Disturbances(
        nav_position_sigma_m=mc["nav_position_sigma_m"],
        nav_velocity_sigma_mps=mc["nav_velocity_sigma_mps"],
        nav_attitude_sigma_rad=math.radians(mc["nav_attitude_sigma_deg"]),
        nav_rate_sigma_radps=math.radians(mc["nav_rate_sigma_deg_s"]),
        thrust_scale=float(scale),
        thrust_axis_body=tuple(float(v) for v in axis_b),
        seed=nav_seed,
    )
    drawn = {
        "thrust_scale": float(scale),
        "thrust_misalignment_deg": math.degrees(math.acos(-axis_b[0])),
        "initial_attitude_error_deg": math.degrees(angle),
        "initial_rate_error_deg_s": math.degrees(float(np.linalg.norm(dw))),
        "ballistic_ratio_deputy": float(ballistic[0]),
        "ballistic_ratio_chief": float(ballistic[1]),
    }
    return overrides, disturbances, drawn


def evaluate_run(context: dict, point: dict) -> dict[str, Any]:
    """One closed-loop run of the campaign (top level, for process pools and Dask)."""
    from formfly.simulation import InfeasiblePlan, simulate

    scn = scenario_from_dict(context["scenario"])
    overrides, disturbances, drawn = draw(scn, point["seed"])
    flown = scenario_from_dict(apply_overrides(context["scenario"], overrides))
    row: dict[str, Any] = {"run": point["run"], "seed": point["seed"], **drawn}
    try:
        result = simulate(flown, mode=point["mode"], disturbances=disturbances)
    except InfeasiblePlan as exc:
        return {
            **row,
            "guidance_mode": point["mode"],
            "status": exc.plan.status,
            "in_box_all": False,
        }
    s = result.summary
    return {
        **row,
        **{k: v for k, v in s.items() if k not in ("plan", "notes")},
        "status": "done",
        "in_box_all": all(s["in_box"]),
    }


def build_montecarlo(scenario: Scenario, out: Path, runs: int, seed: int) -> Campaign:
    """The campaign of ``runs`` draws, each flown in every mode of ``montecarlo.modes``."""
    modes = scenario.montecarlo["modes"]
    points = [
        {"index": run * len(modes) + m, "run": run, "seed": run_seed(seed, run), "mode": mode}
        for run in range(runs)
        for m, mode in enumerate(modes)
    ]
    header = ["run", "seed", "point", *ROW_KEYS]
    identity = {"kind": "montecarlo", "scenario": scenario.raw, "runs": runs, "seed": seed}
    return Campaign(out, identity, points, header, evaluate_run, {"scenario": scenario.raw})


def miss_split(rows: list[dict[str, Any]], guidance: GuidanceSpec) -> dict[str, int]:
    """Misses told apart: ``navigation`` when the loop's own estimate ended inside the box
    (x̂ − x_d within it: the loop believed it had landed), ``control`` otherwise."""
    box = guidance.box.tolist()
    nav = control = 0
    for r in rows:
        if r.get("in_box_all"):
            continue
        err = [r[f"terminal_position_error_m_{i}"] for i in range(3)] + [
            r[f"terminal_velocity_error_mps_{i}"] for i in range(3)
        ]
        est = [r.get(f"navigation_terminal_position_error_m_{i}", 0.0) for i in range(3)] + [
            r.get(f"navigation_terminal_velocity_error_mps_{i}", 0.0) for i in range(3)
        ]
        believed = [abs(e + n) <= b for e, n, b in zip(err, est, box, strict=True)]
        nav += all(believed)
        control += not all(believed)
    return {"misses_navigation": nav, "misses_control": control}


def summarize(rows: list[dict[str, Any]], scenario: Scenario, seed: int) -> dict[str, Any]:
    """The Monte Carlo summary (docs/montecarlo.md) for the first mode; ``by_mode`` for all."""
    g = scenario.guidance

    def stats(sel: list[dict[str, Any]]) -> dict[str, Any]:
        flown = [r for r in sel if r.get("status") == "done"]
        pos = [max(abs(r[f"terminal_position_error_m_{i}"]) for i in range(3)) for r in flown]
        vel = [max(abs(r[f"terminal_velocity_error_mps_{i}"]) for i in range(3)) for r in flown]
        dv = [r["delta_v_mps"] for r in flown]

        def p95(x):
            return float(np.percentile(x, 95)) if x else None

        return {
            "runs": len(sel),
            "hit_rate": sum(bool(r.get("in_box_all")) for r in sel) / len(sel) if sel else None,
            "delta_v_mps_mean": float(np.mean(dv)) if dv else None,
            "delta_v_mps_p95": p95(dv),
            "terminal_position_error_m_p95": p95(pos),
            "terminal_velocity_error_mps_p95": p95(vel),
            "position_hit_rate": (sum(p <= g.box_position_m for p in pos) / len(sel))
            if sel
            else None,
            "velocity_hit_rate": (sum(v <= g.box_velocity_mps for v in vel) / len(sel))
            if sel
            else None,
            "infeasible_first_plans": len(sel) - len(flown),
            # the best the sensor allows for the burns flown (the mean over the flown runs of
            # each run's probability of ending in the box were its last correction perfect)
            "navigation_limited_hit_rate": (
                float(np.mean([r["navigation_limited_hit_probability"] for r in flown]))
                if flown and all("navigation_limited_hit_probability" in r for r in flown)
                else None
            ),
            "reduced_margin_runs": sum(float(r.get("margin_scale", 1.0)) < 1.0 for r in flown),
            **miss_split(flown, g),
        }

    modes = scenario.montecarlo["modes"]
    by_mode = {m: stats([r for r in rows if r.get("guidance_mode") == m]) for m in modes}
    return {
        **by_mode[modes[0]],
        "guidance_mode": modes[0],
        "seed": seed,
        "by_mode": by_mode,
        "dispersions": scenario.montecarlo,
    }

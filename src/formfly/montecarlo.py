"""Monte Carlo campaigns: closed-loop runs when reality differs from the model.

Each run draws its dispersions from a generator seeded by (campaign seed, run index) — the same
for every guidance mode of that run, so modes are compared on identical draws — and flies the
scenario with :func:`formfly.simulation.simulate`:

=================================  =========  ==================================================
key (``montecarlo.*``)             default    what it does
=================================  =========  ==================================================
``nav_position_sigma_m``           0.01       relative-position estimate error per axis (RM),
                                              drawn at every re-plan
``nav_velocity_sigma_mps``         2e-5       relative-velocity estimate error per axis
``nav_attitude_sigma_deg``         0.01       attitude estimate error (small rotation) per axis,
                                              every attitude step
``nav_rate_sigma_deg_s``           0.001      body-rate estimate error per axis
``thrust_magnitude_sigma``         0.01       thrust scale 1 + σ·N(0, 1), per run
``thrust_misalignment_sigma_deg``  0.1        thruster axis tilted off body −x by N(0, σ) about
                                              each transverse axis, per run
``initial_attitude_sigma_deg``     2.0        true initial attitude off q̄₀ by N(0, σ) per axis
``initial_rate_sigma_deg_s``       0.01       true initial rate ω₀ + N(0, σ) per axis
``j2``                             true       differential J2 on chief and deputy in the plant;
                                              the planner keeps its Keplerian model
``modes``                          both       guidance modes flown on each draw
=================================  =========  ==================================================

Differential drag is not modelled.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from formfly.attitude.pointing import rotated
from formfly.campaign import Campaign
from formfly.scenario import Scenario, apply_overrides, scenario_from_dict

#: Run-summary keys written per run, after ``run``, ``seed`` and ``point``.
ROW_KEYS = [
    "guidance_mode", "in_box_all",
    *[f"terminal_position_error_m_{i}" for i in range(3)],
    *[f"terminal_velocity_error_mps_{i}" for i in range(3)],
    *[f"in_box_{i}" for i in range(6)],
    "delta_v_mps", "delta_v_plan_ratio", "max_body_rate_deg_s", "max_pointing_error_deg",
    "mean_pointing_error_deg", "replans", "replan_failures", "status", "wall_time_s",
    "thrust_scale", "thrust_misalignment_deg", "initial_attitude_error_deg",
    "initial_rate_error_deg_s",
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
    overrides = {
        "deputy.q0": [float(v) for v in q0],
        "deputy.w0_radps": [float(v) for v in scenario.deputy.w0_radps + dw],
    }
    disturbances = Disturbances(
        nav_position_sigma_m=mc["nav_position_sigma_m"],
        nav_velocity_sigma_mps=mc["nav_velocity_sigma_mps"],
        nav_attitude_sigma_rad=math.radians(mc["nav_attitude_sigma_deg"]),
        nav_rate_sigma_radps=math.radians(mc["nav_rate_sigma_deg_s"]),
        thrust_scale=float(scale),
        thrust_axis_body=tuple(float(v) for v in axis_b),
        j2=bool(mc["j2"]),
        seed=nav_seed,
    )
    drawn = {
        "thrust_scale": float(scale),
        "thrust_misalignment_deg": math.degrees(math.acos(-axis_b[0])),
        "initial_attitude_error_deg": math.degrees(angle),
        "initial_rate_error_deg_s": math.degrees(float(np.linalg.norm(dw))),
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


def summarize(rows: list[dict[str, Any]], scenario: Scenario, seed: int) -> dict[str, Any]:
    """CONTRACT's Monte Carlo summary for the first mode, and ``by_mode`` for all of them."""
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

"""Human-readable text of summaries, for the terminal."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _vec(v: list[float] | None, scale: float = 1.0, fmt: str = "+.4f") -> str:
    if v is None:
        return "-"
    return "[" + ", ".join(format(x * scale, fmt) for x in v) + "]"


def format_plan(s: dict[str, Any], out: Path | None = None) -> str:
    """Plan summary as a short table."""
    lines = [
        f"plan: {s['status']}  ({s['formulation']}, {s['control_hold']}, N = {s['N']}, "
        f"Ts = {s['Ts_s']:g} s; solver {s.get('solver')}, {s['iterations']} iterations)"
    ]
    if s.get("message"):
        lines.append(f"  {s['message']}")
    if "delta_v_mps" in s:
        lines += [
            f"  delta-v           {s['delta_v_mps']:.6f} m/s   "
            f"(objective {s['objective_mps']:.6f} m/s)",
            f"  propellant        {s['propellant_kg'] * 1e3:.3f} g",
            f"  include angle     max {s['include_angle_max_deg']:.3f} deg, limit "
            f"{s['include_angle_limit_deg']:.3f} deg, {s['include_angle_violations']} over "
            f"(burning: |a| > {s['include_angle_threshold_mps2']:.1e} m/s^2)",
            f"  terminal error    r {_vec(s['terminal_position_error_m'], 100.0, '+.3f')} cm   "
            f"v {_vec(s['terminal_velocity_error_mps'], 1e3, '+.4f')} mm/s  "
            f"(nonlinear, perfect pointing)",
            f"  in box            {'all axes' if all(s['in_box']) else s['in_box']}   "
            f"consistent: {s['consistent']}",
            f"  first burn        {s['first_burn_angle_from_initial_axis_deg']:.1f} deg from "
            f"the initial body -x axis",
        ]
    lines.append(
        f"  time              solver {s['solve_time_s'] * 1e3:.0f} ms, plan "
        f"{s['plan_time_s'] * 1e3:.0f} ms"
    )
    if out is not None:
        lines.append(f"  files in          {out}")
    return "\n".join(lines)

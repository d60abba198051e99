"""Human-readable text of summaries, for the terminal."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _vec(v: list[float] | None, scale: float = 1.0, fmt: str = "+.4f") -> str:
    if v is None:
        return "-"
    return "[" + ", ".join(format(x * scale, fmt) for x in v) + "]"


def position_text(v: list[float] | None) -> str:
    """A position vector, m: in cm while every component is under 1 m, in m past it."""
    if v is None:
        return "-"
    if max(abs(x) for x in v) < 1.0:
        return f"{_vec(v, 100.0, '+.3f')} cm"
    return f"{_vec(v, 1.0, '+.3f')} m"


AXES = ("x", "y", "z", "vx", "vy", "vz")


def axes_out(in_box: list[bool]) -> str:
    """The RM axes outside the box, e.g. ``y, vx``."""
    return ", ".join(a for a, ok in zip(AXES, in_box, strict=True) if not ok)


def in_box_text(in_box: list[bool]) -> str:
    """``all axes``, or ``NOT all axes: out on y, vx``."""
    return "all axes" if all(in_box) else f"NOT all axes: out on {axes_out(in_box)}"


def plural(n: int, word: str) -> str:
    """``1 iteration``, ``2 iterations``."""
    return f"{n} {word}" + ("" if n == 1 else "s")


def fallbacks_text(fallbacks: dict[str, int] | None) -> str:
    """Re-plans answered per fallback rung, e.g. ``rung 1: 39, rung 4: 2`` (``none``)."""
    if not fallbacks:
        return "none"
    return ", ".join(f"rung {r}: {n}" for r, n in sorted(fallbacks.items()))


def format_plan(s: dict[str, Any], out: Path | None = None) -> str:
    """Plan summary as a short table."""
    lines = [
        f"plan: {s['status']}  ({s['formulation']}, {s['control_hold']}, N = {s['N']}, "
        f"Ts = {s['Ts_s']:g} s; solver {s.get('solver')}, {plural(s['iterations'], 'iteration')})"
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
            f"  terminal error    r {position_text(s['terminal_position_error_m'])}   "
            f"v {_vec(s['terminal_velocity_error_mps'], 1e3, '+.4f')} mm/s  "
            f"(nonlinear, perfect pointing)",
            f"  in box            {in_box_text(s['in_box'])}   consistent: {s['consistent']}",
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


def format_run(s: dict[str, Any], out: Path | None = None) -> str:
    """Run summary as a short table."""
    p = s["plan"]
    box = in_box_text(s["in_box"])
    lines = [
        s["notes"][0] if s.get("notes") else ("landed" if s.get("landed") else "MISSED"),
        f"run: {s['guidance_mode']}  ({p['formulation']}, {p['control_hold']}, N = {p['N']}, "
        f"Ts = {p['Ts_s']:g} s; {s['integrator']})",
        f"  terminal error    r {position_text(s['terminal_position_error_m'])}   "
        f"v {_vec(s['terminal_velocity_error_mps'], 1e3, '+.4f')} mm/s",
        f"  in box            {box}",
        f"  delta-v           {s['delta_v_mps']:.6f} m/s applied, first plan "
        f"{p['delta_v_mps']:.6f} m/s (x{s['delta_v_plan_ratio']:.4f})",
        f"  body rate         max {s['max_body_rate_deg_s']:.3f} deg/s (omega_max "
        f"{s['omega_max_deg_s']:g} deg/s, rate limit {'on' if s['rate_limit'] else 'off'})",
        f"  pointing error    max {s['max_pointing_error_deg']:.3f} deg, mean "
        f"{s['mean_pointing_error_deg']:.3f} deg while thrusting",
        f"  re-plans          {s['replans']}"
        + (f" of {s['replan_checks']} checks" if "replan_checks" in s else "")
        + f" ({s['replan_failures']} failed, {s.get('replan_box_given_up', 0)} gave the box "
        f"up; fallbacks {fallbacks_text(s.get('replan_fallbacks'))})",
        f"  model             {s.get('dynamics', 'two-body')}"
        + (", drag in the plant" if s.get("drag_in_plant") else "")
        + f"; navigation {s.get('navigation_sensor', 'truth')}"
        + (
            f" (terminal estimate error v {_vec(s['navigation_terminal_velocity_error_mps'], 1e3, '+.4f')} mm/s)"  # noqa: E501
            if s.get("navigation_sensor") == "relative-gps"
            else ""
        ),
        f"  wall time         {s['wall_time_s']:.2f} s",
    ]
    lines += [f"  note: {n}" for n in s.get("notes", [])[1:]]
    if out is not None:
        lines.append(f"  files in          {out}")
    return "\n".join(lines)


def write_report_html(path: Path, summary: dict[str, Any], figures: list[Path]) -> Path:
    """One self-contained page: the summary table and the figures (linked, same folder)."""
    import html

    def rows(d: dict[str, Any], prefix: str = "") -> list[str]:
        out = []
        for k, v in d.items():
            if isinstance(v, dict) and k != "replan_fallbacks":
                out += rows(v, f"{prefix}{k}.")
            elif k not in ("history",):
                out.append(
                    f"<tr><th>{html.escape(prefix + k)}</th><td>{html.escape(str(v))}</td></tr>"
                )
        return out

    verdict = "inside" if all(summary["in_box"]) else "outside"
    body = [
        "<!doctype html><html><head><meta charset='utf-8'><title>formfly run</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}"
        "table{border-collapse:collapse;font-size:13px}"
        "th,td{border:1px solid #ccc;padding:2px 6px;text-align:left}"
        "img{max-width:100%;margin:1em 0;border:1px solid #eee}</style></head><body>",
        f"<h1>formfly run — {html.escape(summary['plan'].get('formulation', ''))}, "
        f"{html.escape(summary['guidance_mode'])}</h1>",
        f"<p>Terminal state <b>{verdict}</b> the box. Wu et al., Aerosp. Sci. Technol. 14 (2010), "
        "Fig. 3–10 as reproduced by formfly.</p>",
        "<table>",
        *rows(summary),
        "</table>",
    ]
    for fig in figures:
        body.append(f"<h3>{html.escape(fig.stem)}</h3><img src='{html.escape(fig.name)}'>")
    body.append("</body></html>")
    path.write_text("\n".join(body), encoding="utf-8")
    return path

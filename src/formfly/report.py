"""Human-readable text of summaries, for the terminal."""

from __future__ import annotations

import html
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


#: Captions of the run figures, by file stem (the paper's figure numbers where it has one).
FIGURE_CAPTIONS = {
    "fig03_trajectory_3d": "Fig. 3 — the flown relative trajectory in the RM frame (chief at the "
    "origin), with the desired one.",
    "fig04_position_error": "Fig. 4 — position error against the desired state, RM axes; the "
    "zoom on the last 10 % of the maneuver shows the terminal box.",
    "fig05_velocity_error": "Fig. 5 — velocity error against the desired state, RM axes, with the "
    "zoom and the box.",
    "fig06_target_quaternion": "Fig. 6 — the target attitude q̄_e (BF relative to RM, scalar "
    "last) the pointing computes from the active plan.",
    "fig07_target_angular_velocity": "Fig. 7 — the target angular velocity ω_e, body frame.",
    "fig08_thrust_components": "Fig. 8 — the applied thrust acceleration, RM components.",
    "fig09_thrust_magnitude": "Fig. 9 — the thrust magnitude, against a_max.",
    "fig10_include_angle": "Fig. 10 — the include angle between consecutive thrust directions, "
    "against its limit ω_max Ts.",
    "attitude_tracking": "Attitude tracking: the error angle between the body and its target, and "
    "the body rate against ω_max.",
    "plan_trajectory_3d": "The first plan: its relative trajectory in the RM frame, the thrust "
    "flown through the nonlinear dynamics with perfect pointing.",
    "plan_thrust_components": "The first plan: node thrust accelerations, RM components.",
    "plan_thrust_magnitude": "The first plan: thrust magnitude |a_k| and slack σ_k, against a_max.",
    "plan_include_angle": "The first plan: include angle between consecutive burning nodes, "
    "against the limit it was planned with.",
}


def report_rows(s: dict[str, Any], box: tuple[float, float] | None = None) -> list[tuple[str, str]]:
    """The report's table of key figures: (quantity, value with its unit), sensible digits.

    ``box``: the terminal box's half-widths (m, m/s), shown beside the errors.
    """
    p = s["plan"]
    box_r, box_v = box if box is not None else (None, None)
    rows = [
        (
            "scenario",
            f"{p.get('formulation')}, {p.get('control_hold')}, N = {p.get('N')}, "
            f"Ts = {p.get('Ts_s'):g} s, t_f = {p.get('N') * p.get('Ts_s'):g} s",
        ),
        (
            "closed loop",
            f"{s['guidance_mode']}; model {s.get('dynamics', 'two-body')}"
            + (", drag in the plant" if s.get("drag_in_plant") else "")
            + f"; navigation {s.get('navigation_sensor', 'truth')}",
        ),
        (
            "terminal position error (x, y, z)",
            position_text(s["terminal_position_error_m"])
            + (f" — box ±{box_r * 100:g} cm" if box_r else ""),
        ),
        (
            "terminal velocity error (vx, vy, vz)",
            f"{_vec(s['terminal_velocity_error_mps'], 1e3, '+.3f')} mm/s"
            + (f" — box ±{box_v * 1e3:g} mm/s" if box_v else ""),
        ),
        (
            "worst axis, in boxes",
            f"{s['terminal_error_in_boxes']:.2f} ({in_box_text(s['in_box'])})",
        ),
        (
            "Δv applied",
            f"{s['delta_v_mps']:.4f} m/s — first plan {p['delta_v_mps']:.4f} m/s "
            f"({(s['delta_v_plan_ratio'] - 1) * 100:+.1f} %)",
        ),
        (
            "body rate, largest",
            f"{s['max_body_rate_deg_s']:.3f} °/s — ω_max {s['omega_max_deg_s']:g} °/s",
        ),
        (
            "pointing error while thrusting",
            f"mean {s['mean_pointing_error_deg']:.2f}°, largest {s['max_pointing_error_deg']:.1f}°",
        ),
    ]
    if s["guidance_mode"] == "mpc":
        rows.append(
            (
                "re-plans",
                f"{s['replans']} of {s.get('replan_checks', 0)} checks; "
                f"{s['replan_failures']} failed, {s.get('replan_box_given_up', 0)} gave the "
                f"box up; fallbacks {fallbacks_text(s.get('replan_fallbacks'))}",
            )
        )
        if s.get("thrust_scale_estimate") is not None:
            rows.append(("thrust scale estimated in flight", f"{s['thrust_scale_estimate']:.4f}"))
    if s.get("navigation_sensor") == "relative-gps":
        rows.append(
            (
                "filter's terminal velocity error",
                f"{_vec(s['navigation_terminal_velocity_error_mps'], 1e3, '+.3f')} mm/s",
            )
        )
    rows.append(("wall time", f"{s['wall_time_s']:.1f} s"))
    return rows


def write_report_html(
    path: Path,
    summary: dict[str, Any],
    figures: list[Path],
    box: tuple[float, float] | None = None,
) -> Path:
    """One self-contained page a GNC engineer can send on: the verdict, the key figures with
    their units, and every figure with its caption (images in the same folder)."""
    s = summary
    verdict = s["notes"][0] if s.get("notes") else ("landed" if s.get("landed") else "MISSED")
    title = f"formfly run — {s['guidance_mode']}, {s['plan'].get('formulation', '')}"
    intro = (
        "Wu, Cao, Xing, Zheng and Zhang, Aerospace Science and Technology 14 (2010): "
        "fuel-optimal formation initialization with a body-fixed thruster, flown in closed "
        "loop by formfly. Errors are against the desired state at t_f, in the chief's RM frame "
        "(x radial, y along-track, z cross-track)."
    )
    return _write_page(path, title, verdict, bool(s.get("landed")), intro, report_rows(s, box),
                       s.get("notes", [])[1:], figures)  # fmt: skip


def _write_page(
    path: Path, title: str, verdict: str, ok: bool, intro: str, rows: list[tuple[str, str]],
    notes: list[str], figures: list[Path],
) -> Path:  # fmt: skip
    colour = "#1a7f37" if ok else "#b42318"
    table = "\n".join(
        f"<tr><th scope='row'>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in rows
    )
    items = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
    body = [
        "<!doctype html>",
        "<html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;"
        "padding:0 1em;color:#1f2328}h1{font-size:1.5em}"
        ".verdict{font-size:1.2em;font-weight:600;padding:.6em 1em;border-left:6px solid "
        f"{colour};background:#f6f8fa}}"
        "table{border-collapse:collapse;margin:1em 0}th,td{border-bottom:1px solid #d0d7de;"
        "padding:4px 10px;text-align:left;vertical-align:top}th{font-weight:500;color:#57606a}"
        "figure{margin:2em 0}img{max-width:100%;border:1px solid #eaeef2}"
        "figcaption{color:#57606a;font-size:.95em}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p class='verdict' id='verdict'>{html.escape(verdict)}</p>",
        f"<p>{html.escape(intro)}</p>",
        f"<table id='key-figures'>{table}</table>",
    ]
    if items:
        body.append(f"<ul class='notes'>{items}</ul>")
    for fig in figures:
        caption = _caption(fig.stem)
        body.append(
            f"<figure><img src='{html.escape(fig.name)}' alt='{html.escape(caption)}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    body.append(
        "<p><small>Every number above is in summary.json; the trajectory row by row "
        "in trajectory.csv.</small></p></body></html>"
    )
    path.write_text("\n".join(body), encoding="utf-8")
    return path


def _caption(stem: str) -> str:
    """A figure's caption by its file stem; a deputy's figure (``d1_fig04_…``) names it."""
    if stem in FIGURE_CAPTIONS:
        return FIGURE_CAPTIONS[stem]
    name, _, rest = stem.partition("_")
    if rest in FIGURE_CAPTIONS:
        return f"Deputy {name}: " + FIGURE_CAPTIONS[rest]
    return stem.replace("_", " ")


def formation_rows(s: dict[str, Any]) -> list[tuple[str, str]]:
    """The formation report's key figures: the plan's price of keeping apart, the flown
    separation, and one row per deputy."""
    p = s["plan"]
    rows = [
        ("closed loop", f"{s['guidance_mode']}; {s['coordination']}"),
        (
            "least distance flown",
            f"{s['min_separation_m']:.2f} m between deputies (keep-out {s['keep_out_m']:g} m), "
            f"{s['min_chief_separation_m']:.1f} m from the chief (keep-out "
            f"{s['chief_keep_out_m']:g} m); {s['separation_checked_on']}",
        ),
        (
            "planned alone",
            f"Δv {p['independent_delta_v_mps']:.4f} m/s in all; least distance "
            f"{p['independent_min_separation_m']:.2f} m "
            f"({len(p['independent_conflicts'])} pairs inside the keep-out)",
        ),
        (
            "joint plan",
            f"Δv {p['delta_v_mps']:.4f} m/s in all, {p['safety_delta_v_fraction'] * 100:+.1f} % "
            f"for keeping apart; least distance {p['min_separation_m']:.2f} m; "
            f"{plural(p['sweeps'], 'sweep')}, {p['plan_time_s']:.2f} s",
        ),
        ("Δv applied", f"{s['delta_v_mps']:.4f} m/s in all"),
    ]
    for d in s["deputies"]:
        rows.append((
            f"deputy {d['name']}",
            f"{'landed' if d['landed'] else 'MISSED'} at {d['terminal_error_in_boxes']:.2f} "
            f"boxes; Δv {d['delta_v_mps']:.4f} m/s; least distance {d['min_separation_m']:.2f} m; "
            f"{plural(d['replans'], 're-plan')}",
        ))  # fmt: skip
    rows.append(("wall time", f"{s['wall_time_s']:.1f} s"))
    return rows


def write_formation_report_html(path: Path, summary: dict[str, Any], figures: list[Path]) -> Path:
    """The report page of a formation's run (:func:`write_report_html`'s form)."""
    s = summary
    D = len(s["deputies"])
    title = f"formfly run — {D} deputies, {s['guidance_mode']}"
    intro = (
        "Several deputies initialized at once, each with its body-fixed thruster, kept apart "
        "by formfly's joint plan (sequential convex programming with keep-out half-spaces) "
        "and its closed loop. Positions in the chief's RM frame (x radial, y along-track, z "
        "cross-track)."
    )
    ok = bool(s.get("landed")) and bool(s.get("keep_out_kept"))
    return _write_page(path, title, s["notes"][0], ok, intro, formation_rows(s),
                       s["notes"][1:], figures)  # fmt: skip


def format_formation_plan(s: dict[str, Any], out: Path | None = None) -> str:
    """A formation's plan summary as a short table."""
    lines = [
        f"plan: {s['status']}  ({len(s['deputies'])} deputies, "
        f"{plural(s['sweeps'], 'sweep')}, {s['plan_time_s']:.2f} s)"
    ]
    if s.get("message"):
        lines.append(f"  {s['message']}")
    if s["status"] != "infeasible":
        lines.append(
            f"  planned alone     delta-v {s['independent_delta_v_mps']:.6f} m/s, least distance "
            f"{_m(s['independent_min_separation_m'])} (keep-out {s['keep_out_m']:g} m)"
        )
    if s["status"] == "optimal":
        lines.append(
            f"  joint plan        delta-v {s['delta_v_mps']:.6f} m/s "
            f"({s['safety_delta_v_fraction'] * 100:+.2f} %), least distance "
            f"{_m(s['min_separation_m'])}, from the chief {_m(s['min_chief_separation_m'])}"
        )
        for d in s["deputies"]:
            lines.append(
                f"  {d['name']:<17} delta-v {d['delta_v_mps']:.6f} m/s (alone "
                f"{d['independent_delta_v_mps']:.6f}), in box {in_box_text(d['in_box'])}"
            )
    if out is not None:
        lines.append(f"  files in          {out}")
    return "\n".join(lines)


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} m"


def format_formation_run(s: dict[str, Any], out: Path | None = None) -> str:
    """A formation's run summary as a short table."""
    lines = [s["notes"][0], f"run: {s['guidance_mode']}, {len(s['deputies'])} deputies; "
             f"{s['coordination']}"]  # fmt: skip
    for label, value in formation_rows(s)[1:]:
        lines.append(f"  {label:<22} {value}")
    if out is not None:
        lines.append(f"  files in               {out}")
    return "\n".join(lines)


#: Chromium's flags for a headless page on a machine without network or display.
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
]  # fmt: skip


def render_in_browser(
    page_path: Path, screenshot: Path, chromium: str, width: int = 1200, height: int = 900
) -> dict[str, Any]:
    """Open a report in headless Chromium (Playwright), take a screenshot, say what it saw.

    Parameters
    ----------
    page_path : Path
        The ``report.html`` to open.
    screenshot : Path
        Where to write the PNG of the first screen.
    chromium : str
        The browser's executable (e.g. Debian's ``/usr/bin/chromium``).

    Returns
    -------
    dict
        ``console_errors`` (console messages of type error and uncaught page errors),
        ``images``, ``images_loaded`` (all decoded with a size), ``verdict`` (its text).
    """
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(Path(page_path).resolve().as_uri())
            page.wait_for_load_state("load")
            seen = {
                "console_errors": errors,
                "images": page.evaluate("document.images.length"),
                "images_loaded": page.evaluate(
                    "Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)"
                ),
                "verdict": page.inner_text("#verdict"),
            }
            page.screenshot(path=str(screenshot))
        finally:
            browser.close()
    return seen

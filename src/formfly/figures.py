"""Figures in the paper's form (Wu et al. 2010, Fig. 3–16), as PNG files.

Each function takes computed results, draws one figure with matplotlib's non-interactive Agg
backend and returns the path written. Units in every axis label.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from formfly.core.thrust import include_angles
from formfly.guidance.planner import THRUST_ON_FRACTION, Plan

DPI = 130


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, bbox_inches="tight")  # legends placed beside the axes
    plt.close(fig)
    return path


def _components(
    t, y, labels: list[str], ylabel: str, title: str, path: Path, step: bool = False
) -> Path:
    """Time histories of a few components on one axis (Fig. 6–8)."""
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    for i, label in enumerate(labels):
        if step:
            ax.step(t, y[:, i], where="post", label=label)
        else:
            ax.plot(t, y[:, i], label=label)
    ax.set_xlabel("t, s")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


def _stairs_t(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Times and node values of the thrust as the hold applies it (for step or line plots)."""
    if plan.hold == "zoh":
        return plan.t, np.vstack([plan.a, plan.a[-1:]])
    return plan.t, plan.a


def _trajectory_3d(
    r, desired, a, title: str, flown_label: str, thrust_label: str, path: Path, arrows: int = 40
) -> Path:
    """A relative trajectory in RM with the desired orbit and thrust arrows (Fig. 3)."""
    fig = plt.figure(figsize=(7.0, 6.0))
    ax = fig.add_subplot(projection="3d")
    ax.plot(
        desired[:, 0],
        desired[:, 1],
        desired[:, 2],
        "--",
        color="0.5",
        lw=1.0,
        label="desired $r_d(t)$",
    )
    ax.plot(r[:, 0], r[:, 1], r[:, 2], color="C0", lw=1.6, label=flown_label)
    ax.scatter(*r[0, :3], color="C2", s=30, label="start")
    ax.scatter(*desired[-1, :3], color="C3", marker="x", s=40, label="target at $t_f$")
    norms = np.linalg.norm(a, axis=1)
    on = np.flatnonzero(norms > 1e-3 * max(norms.max(), 1e-30))
    if on.size:
        pick = on[:: max(1, on.size // arrows)]
        scale = 0.08 * np.ptp(r[:, :3], axis=0).max() / norms.max()
        ax.quiver(
            r[pick, 0],
            r[pick, 1],
            r[pick, 2],
            a[pick, 0] * scale,
            a[pick, 1] * scale,
            a[pick, 2] * scale,
            color="C1",
            lw=0.8,
            label=thrust_label,
        )
    ax.set_xlabel("x (radial), m")
    ax.set_ylabel("y (along-track), m")
    ax.set_zlabel("z (normal), m")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plan_trajectory_3d(plan: Plan, path: Path) -> Path:
    """Fig. 3 (planned): the planned relative trajectory in RM with thrust arrows."""
    return _trajectory_3d(
        plan.x,
        plan.desired,
        plan.a[: len(plan.t) - 1],
        "Planned relative trajectory (RM frame)",
        "plan",
        "thrust direction",
        path,
    )


def plan_thrust_components(plan: Plan, path: Path) -> Path:
    """Fig. 8 (planned): the three RM components of the thrust acceleration."""
    t, a = _stairs_t(plan)
    return _components(
        t,
        a * 1e3,
        ["$a_x$", "$a_y$", "$a_z$"],
        "thrust acceleration, mm/s$^2$",
        f"Planned thrust components ({plan.hold})",
        path,
        plan.hold == "zoh",
    )


def plan_thrust_magnitude(plan: Plan, path: Path) -> Path:
    """Fig. 9 (planned): |a_k| and the slack σ_k against a_max."""
    t, a = _stairs_t(plan)
    sigma = np.r_[plan.sigma, plan.sigma[-1:]] if plan.hold == "zoh" else plan.sigma
    a_max = plan.scenario.guidance.a_max_mps2
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    draw = (lambda *p, **k: ax.step(*p, where="post", **k)) if plan.hold == "zoh" else ax.plot
    draw(t, sigma * 1e3, color="C1", lw=1.0, ls="--", label=r"slack $\sigma_k$")
    draw(t, np.linalg.norm(a, axis=1) * 1e3, color="C0", label=r"$|a_k|$")
    ax.axhline(a_max * 1e3, color="C3", lw=1.0, label=r"$a_{max}$")
    ax.set_xlabel("t, s")
    ax.set_ylabel("thrust acceleration, mm/s$^2$")
    ax.set_ylim(bottom=0.0, top=a_max * 1.15e3)
    ax.set_title("Planned thrust magnitude")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    return _save(fig, path)


def plan_include_angle(plan: Plan, path: Path) -> Path:
    """Fig. 10 (planned): the include angle between successive burning thrusts vs ω_max Ts."""
    g = plan.scenario.guidance
    theta = np.degrees(plan.include_angles())  # (in the frame the limit is measured in)
    limit = math.degrees(g.omega_max_rad_s * g.Ts_s)
    t = plan.t[1 : len(plan.a)]
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    ax.plot(t, theta, "o", ms=3, color="C0", label="include angle (both nodes burning)")
    over = theta > limit
    if np.any(over):
        ax.plot(t[over], theta[over], "o", ms=4, color="C3", label="over the limit")
    ax.axhline(limit, color="C3", lw=1.0, label=r"$\omega_{max} T_s$")
    ax.set_xlabel("t, s")
    ax.set_ylabel("include angle, deg")
    ax.set_title(f"Include angle ({plan.summary['include_angle_violations']} over the limit)")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


def plan_figures(plan: Plan, out: Path) -> list[Path]:
    """All figures of a plan, into folder ``out``."""
    return [
        plan_trajectory_3d(plan, out / "plan_trajectory_3d.png"),
        plan_thrust_components(plan, out / "plan_thrust_components.png"),
        plan_thrust_magnitude(plan, out / "plan_thrust_magnitude.png"),
        plan_include_angle(plan, out / "plan_include_angle.png"),
    ]


# --- closed-loop run (Fig. 3–10) ---------------------------------------------------------------


def _run_xyz(run, prefix: str) -> np.ndarray:
    from formfly.simulation import TRAJECTORY_COLUMNS

    names = {
        "r": ["x_m", "y_m", "z_m"],
        "v": ["vx_mps", "vy_mps", "vz_mps"],
        "a": ["ax_mps2", "ay_mps2", "az_mps2"],
        "qe": ["qe1", "qe2", "qe3", "qe4"],
        "we": ["wex_radps", "wey_radps", "wez_radps"],
    }[prefix]
    return run.trajectory[:, [TRAJECTORY_COLUMNS.index(n) for n in names]]


def run_trajectory_3d(run, path: Path) -> Path:
    """Fig. 3: the flown relative trajectory in RM with the applied thrust as arrows."""
    return _trajectory_3d(
        _run_xyz(run, "r"),
        run.desired,
        _run_xyz(run, "a"),
        f"Relative trajectory, closed loop ({run.summary['guidance_mode']})",
        "flown",
        "applied thrust",
        path,
    )


def _tracking(run, path: Path, which: str) -> Path:
    """Fig. 4 / 5: actual minus desired relative position or velocity, and the last 10 %."""
    g = run.scenario.guidance
    idx = slice(0, 3) if which == "r" else slice(3, 6)
    err = run.trajectory[:, 1:7][:, idx] - run.desired[:, idx]
    scale, unit = (1.0, "m") if which == "r" else (1e3, "mm/s")
    box = (g.box_position_m if which == "r" else g.box_velocity_mps) * scale
    t = run.t
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(10.0, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    tail = t >= 0.9 * t[-1]
    for i, name in enumerate("xyz"):
        ax.plot(t, err[:, i] * scale, label=f"$\\delta {name}$")
        zoom.plot(t[tail], err[tail, i] * scale, label=f"$\\delta {name}$")
    zoom.axhspan(-box, box, color="C2", alpha=0.12, label="terminal box")
    # scaled to the data and the box together: linear inside the box, logarithmic beyond, so
    # that an open-loop miss of metres and a landing inside centimetres both show, box drawn
    reach = max(float(np.max(np.abs(err[tail]))) * scale, box)
    zoom.set_yscale("symlog", linthresh=box, linscale=2.0)
    zoom.set_ylim(-1.5 * reach, 1.5 * reach)
    quantity = "position" if which == "r" else "velocity"
    for a in (ax, zoom):
        a.set_xlabel("t, s")
        a.set_ylabel(f"{quantity} error (RM), {unit}")
        a.grid(alpha=0.3)
    ax.set_title(f"Relative {quantity} tracking error (actual - desired)")
    zoom.set_title("last 10 %: linear inside the box, log beyond")
    ax.legend(fontsize=8, loc="best")
    zoom.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5))  # beside, not on, data
    return _save(fig, path)


def run_position_error(run, path: Path) -> Path:
    """Fig. 4: relative position tracking error."""
    return _tracking(run, path, "r")


def run_velocity_error(run, path: Path) -> Path:
    """Fig. 5: relative velocity tracking error."""
    return _tracking(run, path, "v")


def run_target_quaternion(run, path: Path) -> Path:
    """Fig. 6: the target quaternion q̄_e (BF relative to RM)."""
    return _components(
        run.t,
        _run_xyz(run, "qe"),
        [f"$q_{{e{i}}}$" for i in range(1, 5)],
        "target quaternion",
        "Target attitude $\\bar q_e$ (scalar last, relative to RM)",
        path,
    )


def run_target_rate(run, path: Path) -> Path:
    """Fig. 7: the target's inertial angular velocity ω_e (target axes)."""
    return _components(
        run.t,
        np.degrees(_run_xyz(run, "we")),
        [f"$\\omega_{{e{n}}}$" for n in "xyz"],
        "target angular velocity, deg/s",
        "Target angular velocity $\\omega_e$ (inertial, target axes)",
        path,
    )


def run_thrust_components(run, path: Path) -> Path:
    """Fig. 8: the implemented thrust acceleration, RM components."""
    return _components(
        run.t,
        _run_xyz(run, "a") * 1e3,
        ["$a_x$", "$a_y$", "$a_z$"],
        "thrust acceleration (RM), mm/s$^2$",
        "Implemented thrust acceleration, RM frame components (along the actual body -x axis)",
        path,
        step=True,
    )


def run_thrust_magnitude(run, path: Path) -> Path:
    """Fig. 9: the implemented thrust magnitude against a_max."""
    a_max = run.scenario.guidance.a_max_mps2
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    ax.step(run.t, np.linalg.norm(_run_xyz(run, "a"), axis=1) * 1e3, where="post", label="|a|")
    ax.axhline(a_max * 1e3, color="C3", lw=1.0, label="$a_{max}$")
    ax.set_ylim(0.0, a_max * 1.15e3)
    ax.set_xlabel("t, s")
    ax.set_ylabel("thrust acceleration, mm/s$^2$")
    ax.set_title("Implemented thrust magnitude")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center")
    return _save(fig, path)


def run_include_angle(run, path: Path) -> Path:
    """Fig. 10: the include angle between the implemented thrust at successive nodes."""
    g = run.scenario.guidance
    per_node = round(g.Ts_s / run.scenario.attitude.T_s)
    a = _run_xyz(run, "a")[:-1:per_node]
    theta = np.degrees(include_angles(a, THRUST_ON_FRACTION * g.a_max_mps2))
    t = run.t[:-1:per_node][1:]
    limit = math.degrees(g.omega_max_rad_s * g.Ts_s)
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    ax.plot(t, theta, "o", ms=3, label="include angle (both burning)")
    ax.axhline(limit, color="C3", lw=1.0, label=r"$\omega_{max} T_s$")
    ax.set_xlabel("t, s")
    ax.set_ylabel("include angle, deg")
    ax.set_title("Include angle of the implemented thrust")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


def run_attitude_tracking(run, path: Path) -> Path:
    """Pointing error while thrusting, tracking error and body rate against ω_max."""
    from formfly.simulation import TRAJECTORY_COLUMNS as C

    tr = run.trajectory
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(7.0, 5.6), sharex=True)
    ax.semilogy(
        run.t,
        np.maximum(tr[:, C.index("tracking_error_deg")], 1e-4),
        lw=1.0,
        label="body vs target",
    )
    mass = run.scenario.deputy.mass_kg
    thrusting = tr[:, C.index("thrust_N")] > 1e-3 * run.scenario.guidance.a_max_mps2 * mass
    ax.semilogy(
        run.t[thrusting],
        np.maximum(tr[thrusting, C.index("pointing_error_deg")], 1e-4),
        ".",
        ms=2,
        label="thrust axis vs commanded (while thrusting)",
    )
    ax.set_ylabel("angle, deg")
    ax.set_title("Attitude tracking and thrust pointing")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    bx.plot(run.t, tr[:, C.index("body_rate_deg_s")], lw=1.0, label="|omega| body")
    bx.axhline(
        math.degrees(run.scenario.guidance.omega_max_rad_s),
        color="C3",
        lw=1.0,
        label=r"$\omega_{max}$",
    )
    bx.set_xlabel("t, s")
    bx.set_ylabel("body rate, deg/s")
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8)
    return _save(fig, path)


RUN_FIGURES = {
    "fig03_trajectory_3d": run_trajectory_3d,
    "fig04_position_error": run_position_error,
    "fig05_velocity_error": run_velocity_error,
    "fig06_target_quaternion": run_target_quaternion,
    "fig07_target_angular_velocity": run_target_rate,
    "fig08_thrust_components": run_thrust_components,
    "fig09_thrust_magnitude": run_thrust_magnitude,
    "fig10_include_angle": run_include_angle,
    "attitude_tracking": run_attitude_tracking,
}


def run_figures(run, out: Path) -> list[Path]:
    """The paper's Fig. 3–10 of a closed-loop run, and the attitude-tracking figure."""
    return [draw(run, out / f"{name}.png") for name, draw in RUN_FIGURES.items()]


# --- studies (Fig. 11–16) and Monte Carlo ------------------------------------------------------


def study_plot(study, rows, scenario, path: Path) -> Path:
    """A grid study's figure as its :class:`~formfly.studies.StudyFigure` describes it.

    Each curve against ``figure.x`` over the feasible rows (one set per ``figure.series``
    value); infeasible points as crosses along the x axis, one row of crosses per series.
    """
    spec = study.figure
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    twin = ax.twinx() if any(c.twin for c in spec.curves) else None
    series = [None] if spec.series is None else sorted({r[spec.series] for r in rows})
    n_bad = 0
    for i, value in enumerate(series):
        sel = [r for r in rows if spec.series is None or r[spec.series] == value]
        ok = sorted(
            (r for r in sel if r.get("status") == "optimal" and r.get("delta_v_mps") is not None),
            key=spec.x,
        )
        bad = [r for r in sel if r.get("status") != "optimal"]
        n_bad += len(bad)
        name = "" if value is None else spec.series_label(value)
        for j, curve in enumerate(spec.curves):
            color = f"C{i}" if spec.series is not None else f"C{j}"
            style = {} if curve.marker_size is None else {"ms": curve.marker_size}
            (twin if curve.twin else ax).plot(
                [spec.x(r) for r in ok],
                [curve.scale * (r.get(curve.key) or 0.0) for r in ok],
                curve.style,
                color=color,
                label=name or curve.label,
                **style,
            )
        if bad:
            # along the x axis (x in data, y in axes units), whatever the curves' range; one row
            # per series, so that points infeasible in several series do not hide each other
            ax.plot(
                [spec.x(r) for r in bad], [0.03 + 0.05 * i] * len(bad), "x",
                color=f"C{i}" if spec.series is not None else "C3", ms=7, mew=2,
                label=f"infeasible, {name}" if name else "infeasible",
                clip_on=False, transform=ax.get_xaxis_transform(),
            )  # fmt: skip
    if spec.limit is not None:
        level, label = spec.limit(scenario)
        ax.axhline(level, color="C3", lw=1.0, label=label)
    ax.set_xlabel(spec.xlabel(scenario))
    ax.set_ylabel(spec.ylabel)
    if spec.xlim is not None:
        ax.set_xlim(*spec.xlim)
    ax.set_title(f"{study.title} — {n_bad} of {len(rows)} infeasible")
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    legend_ax = ax
    if twin is not None:  # one legend for both y axes, drawn on the upper one
        twin.set_ylabel(spec.twin_ylabel)
        twin.set_ylim(bottom=0)
        more, more_labels = twin.get_legend_handles_labels()
        handles, labels, legend_ax = handles + more, labels + more_labels, twin
    if len(series) > 1:  # many series: the legend beside the axes
        kw = {"loc": "center left", "bbox_to_anchor": (1.02 + 0.1 * (twin is not None), 0.5)}
    else:
        kw = {"loc": "best"}
    legend_ax.legend(handles, labels, fontsize=8, **kw)
    return _save(fig, path)


def _short_label(row) -> str:
    """A family point's tick label: N = 300, a_max = 5 mm/s², q0 #3, φ = 30°."""
    if row.get("attitude_seed") is not None:
        return f"q0 #{row['attitude_seed']}"
    if row.get("shooting_angle_deg") is not None:
        return f"φ = {row['shooting_angle_deg']:g}°"
    if row.get("guidance.a_max_mps2") is not None:
        return f"a_max = {row['guidance.a_max_mps2'] * 1e3:g} mm/s²"
    if row.get("guidance.N") is not None:
        return f"N = {row['guidance.N']}"
    return str(row.get("varies"))


def robustness_plot(rows, scenario, path: Path) -> Path:
    """Closed-loop family: terminal |position| and |velocity| errors (∞-norm) per point against
    the box, one colour and marker per varied key, hollow where the point missed; points not
    flown as red crosses."""
    from matplotlib.lines import Line2D

    g = scenario.guidance
    fig, axes = plt.subplots(2, 1, figsize=(10.5, 6.6), sharex=True)
    groups = list(dict.fromkeys(str(r.get("varies")) for r in rows))
    style = {
        group: ("osD^vP*"[i % 7], f"C{[0, 1, 2, 4, 5, 6, 8, 9][i % 8]}")  # C3 (red): not flown
        for i, group in enumerate(groups)
    }
    panels = (
        ("terminal_position_error_inf_m", 100.0, g.box_position_m, "cm", "position"),
        ("terminal_velocity_error_inf_mps", 1e3, g.box_velocity_mps, "mm/s", "velocity"),
    )
    is_flown = lambda r: r.get("status") in ("landed", "missed")  # noqa: E731
    bad = [r["point"] for r in rows if not is_flown(r)]
    for ax, (key, scale, box, unit, what) in zip(axes, panels, strict=True):
        for r in rows:
            if is_flown(r) and r.get(key) is not None:
                marker, color = style[str(r.get("varies"))]
                ax.plot(
                    r["point"],
                    max(r[key] * scale, 1e-6),
                    marker,
                    color=color,
                    mfc=color if r.get("landed") else "none",
                    mew=1.4,
                    ms=6,
                )
        ax.axhline(box * scale, color="k", lw=1.2)
        ax.set_yscale("log")
        if bad:
            y0 = ax.get_ylim()[0]
            ax.plot(bad, [y0] * len(bad), "x", color="C3", ms=8, mew=2, clip_on=False)
        for r0, r1 in itertools.pairwise(rows):
            if r0.get("varies") != r1.get("varies"):
                ax.axvline(0.5 * (r0["point"] + r1["point"]), color="0.6", lw=0.8, ls=":")
        ax.set_ylabel(f"|{what} error|$_\\infty$, {unit}")
        ax.grid(alpha=0.3, which="both")
    handles = [
        Line2D([], [], ls="", marker=m, color=c, label=group) for group, (m, c) in style.items()
    ]
    handles += [
        Line2D([], [], ls="", marker="o", color="0.4", mfc="none", label="hollow: missed"),
        Line2D([], [], color="k", lw=1.2, label="terminal box"),
        Line2D([], [], ls="", marker="x", color="C3", mew=2, label="not flown"),
    ]
    axes[0].legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[1].set_xticks([r["point"] for r in rows])
    axes[1].set_xticklabels([_short_label(r) for r in rows], rotation=90, fontsize=7)
    axes[1].set_xlabel("point (what varies from the scenario)")
    flown = [r for r in rows if is_flown(r)]
    landed = sum(bool(r.get("landed")) for r in flown)
    axes[0].set_title(
        f"Closed-loop robustness — {landed} of {len(flown)} flown points landed, "
        f"{len(bad)} not flown"
    )
    return _save(fig, path)


def montecarlo_figures(rows, scenario, out: Path) -> list[Path]:
    """Histograms of Δv and terminal errors per mode, and terminal-error scatter with the box."""
    g = scenario.guidance
    modes = sorted({r["guidance_mode"] for r in rows})
    rows = [
        r for r in rows if r.get("status") == "done"
    ]  # a run whose first plan failed has no flight
    paths = []
    fig, axes = plt.subplots(1, 3, figsize=(12.0, 3.6))
    for i, mode in enumerate(modes):
        sel = [r for r in rows if r["guidance_mode"] == mode]
        pos = [
            max(abs(r[f"terminal_position_error_m_{k}"]) for k in range(3)) / g.box_position_m
            for r in sel
        ]
        vel = [
            max(abs(r[f"terminal_velocity_error_mps_{k}"]) for k in range(3)) / g.box_velocity_mps
            for r in sel
        ]
        kw = {"alpha": 0.6, "color": f"C{i}", "label": mode}
        axes[0].hist([r["delta_v_mps"] for r in sel], bins=20, **kw)
        axes[1].hist(np.log10(np.maximum(pos, 1e-3)), bins=20, **kw)
        axes[2].hist(np.log10(np.maximum(vel, 1e-3)), bins=20, **kw)
    axes[0].set_xlabel("applied delta-v, m/s")
    axes[1].set_xlabel("log10 |terminal position error|_inf / box")
    axes[2].set_xlabel("log10 |terminal velocity error|_inf / box")
    for a in axes[1:]:
        a.axvline(0.0, color="k", lw=1.0)
    for a in axes:
        a.set_ylabel("runs")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"Monte Carlo, {len(rows) // max(len(modes), 1)} runs")
    paths.append(_save(fig, out / "montecarlo_histograms.png"))

    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.4))
    for i, mode in enumerate(modes):
        sel = [r for r in rows if r["guidance_mode"] == mode]
        for a, (key, scale) in zip(
            axes,
            (("terminal_position_error_m", 100.0), ("terminal_velocity_error_mps", 1e3)),
            strict=True,
        ):
            a.scatter(
                [r[f"{key}_0"] * scale for r in sel],
                [r[f"{key}_1"] * scale for r in sel],
                s=12,
                color=f"C{i}",
                alpha=0.7,
                label=mode,
            )
    for a, box, unit in zip(
        axes, (g.box_position_m * 100, g.box_velocity_mps * 1e3), ("cm", "mm/s"), strict=True
    ):
        a.add_patch(
            plt.Rectangle(
                (-box, -box), 2 * box, 2 * box, fill=False, color="k", lw=1.2, label="box"
            )
        )
        a.set_xlabel(f"x error, {unit}")
        a.set_ylabel(f"y error, {unit}")
        a.set_xscale("symlog", linthresh=box)
        a.set_yscale("symlog", linthresh=box)
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    axes[0].set_title("terminal position error (radial, along-track)")
    axes[1].set_title("terminal velocity error")
    paths.append(_save(fig, out / "montecarlo_terminal_scatter.png"))
    return paths


# --- formations (several deputies) --------------------------------------------------------------


def formation_trajectories_3d(
    names: list[str],
    trajectories: list[np.ndarray],
    slots: list[np.ndarray],
    path: Path,
    title: str,
    dashed: list[np.ndarray] | None = None,
    dashed_label: str = "planned alone",
) -> Path:
    """Every deputy's relative trajectory in RM, 3-D: start, slot at t_f (and, dashed, another
    set of trajectories of the same deputies: their plans alone)."""
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    for i, (name, r) in enumerate(zip(names, trajectories, strict=True)):
        colour = f"C{i % 10}"
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color=colour, lw=1.5, label=name)
        ax.scatter(*r[0, :3], color=colour, s=25, marker="o")
        ax.scatter(*slots[i][:3], color=colour, s=45, marker="x")
        if dashed is not None:
            q = dashed[i]
            ax.plot(q[:, 0], q[:, 1], q[:, 2], "--", color=colour, lw=0.8, alpha=0.7,
                    label=f"{name}, {dashed_label}")  # fmt: skip
    ax.set_xlabel("x (radial), m")
    ax.set_ylabel("y (along-track), m")
    ax.set_zlabel("z (normal), m")
    ax.set_title(title + "\n(o start, x slot at $t_f$)")
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    return _save(fig, path)


def formation_separation(
    curves: list[tuple[str, np.ndarray, np.ndarray]],
    chief_curves: list[tuple[str, np.ndarray, np.ndarray]],
    keep_out: float,
    chief_keep_out: float,
    path: Path,
) -> Path:
    """The least distance between any two deputies against time (each curve: label, t, d),
    with the keep-out line; below, the least deputy–chief distance with its keep-out."""
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    for label, t, d in curves:
        ax.plot(t, d, lw=1.3, label=label)
    if keep_out > 0:
        ax.axhline(keep_out, color="C3", ls="--", lw=1.0, label=f"keep-out {keep_out:g} m")
    ax.set_ylabel("least pairwise distance, m")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("Separation between the deputies")
    for label, t, d in chief_curves:
        bx.plot(t, d, lw=1.3, label=label)
    if chief_keep_out > 0:
        bx.axhline(chief_keep_out, color="C3", ls="--", lw=1.0,
                   label=f"keep-out {chief_keep_out:g} m")  # fmt: skip
    bx.set_ylabel("least distance to the chief, m")
    bx.set_xlabel("t, s")
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8)
    return _save(fig, path)


def formation_plan_figures(fp, out: Path) -> list[Path]:
    """The joint plan: trajectories in 3-D (the plans alone dashed) and the separations."""
    slots = [p.desired[-1] for p in fp.plans]
    figs = [
        formation_trajectories_3d(
            fp.names, [p.x_flown for p in fp.plans], slots, out / "formation_plan_3d.png",
            "Joint plan, every deputy (RM frame)", dashed=[p.x_flown for p in fp.independent],
        )
    ]  # fmt: skip
    alone = fp.independent_separation  # (the plans alone, checked on the same grid)
    curves = [("planned alone", alone.t, alone.pair)]
    chief = [("planned alone", alone.t, alone.chief)]
    if fp.feasible:
        joint = fp.separation
        curves.append(("joint plan", joint.t, joint.pair))
        chief.append(("joint plan", joint.t, joint.chief))
    figs.append(formation_separation(curves, chief, fp.keep_out_m, fp.chief_keep_out_m,
                                     out / "formation_plan_separation.png"))  # fmt: skip
    return figs


def formation_run_figures(result, out: Path) -> list[Path]:
    """A formation's closed-loop run: the flown trajectories in 3-D (the plans alone dashed),
    the separations of the plans alone, the joint plan and the flight, and each deputy's
    position error (Fig. 4) and thrust magnitude (Fig. 9)."""
    fp = result.plan
    figs = [
        formation_trajectories_3d(
            result.names, [r.trajectory[:, 1:4] for r in result.runs],
            [r.desired[-1] for r in result.runs], out / "formation_trajectories_3d.png",
            f"Closed loop ({result.summary['guidance_mode']}), every deputy (RM frame)",
            dashed=[p.x_flown for p in fp.independent],
        )
    ]  # fmt: skip
    alone, sep = fp.independent_separation, result.separation
    curves = [("planned alone", alone.t, alone.pair), ("joint plan", fp.separation.t,
              fp.separation.pair), ("flown, closed loop", sep.t, sep.pair)]  # fmt: skip
    chief = [("planned alone", alone.t, alone.chief), ("joint plan", fp.separation.t,
             fp.separation.chief), ("flown, closed loop", sep.t, sep.chief)]  # fmt: skip
    figs.append(formation_separation(curves, chief, fp.keep_out_m, fp.chief_keep_out_m,
                                     out / "formation_separation.png"))  # fmt: skip
    for name, run in zip(result.names, result.runs, strict=True):
        figs.append(run_position_error(run, out / f"{name}_fig04_position_error.png"))
        figs.append(run_thrust_magnitude(run, out / f"{name}_fig09_thrust_magnitude.png"))
    return figs


#: ``study random``: marker, colour and whether filled, per outcome class.
_RANDOM_STYLE = {
    "landed": ("o", "C0", True),
    "landed_reduced_margins": ("s", "C1", True),
    "missed": ("D", "C3", False),
    "refused": ("x", "0.45", True),
    "failed": ("X", "C4", True),
}


def random_study_plot(rows, path: Path) -> Path:
    """``study random``: terminal position and velocity errors (∞-norm, in boxes, log scale)
    against a_max, one marker per outcome class, the box edge at 1; scenarios not flown
    (refused, failed) as crosses along the bottom; the legend below the axes."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter, LogLocator

    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.4), sharey=True)
    panels = (("terminal_position_error_boxes", "position"),
              ("terminal_velocity_error_boxes", "velocity"))  # fmt: skip
    flown = [r for r in rows if r.get(panels[0][0]) is not None and r.get("a_max_mps2")]
    values = [r[k] for r in flown for k, _ in panels if r[k] > 0]
    lo = min([0.1, *values]) / 2.0
    hi = max([2.0, *values]) * 2.0
    for ax, (key, what) in zip(axes, panels, strict=True):
        for r in flown:
            marker, color, filled = _RANDOM_STYLE.get(r.get("class"), ("o", "k", True))
            ax.plot(r["a_max_mps2"] * 1e3, max(r[key], lo), marker, color=color,
                    mfc=color if filled else "none", mew=1.4, ms=6)  # fmt: skip
        for r in rows:
            if r.get("class") in ("refused", "failed") and r.get("a_max_mps2"):
                marker, color, _ = _RANDOM_STYLE[r["class"]]
                ax.plot(r["a_max_mps2"] * 1e3, 0.04, marker, color=color, ms=8, mew=2,
                        clip_on=False, transform=ax.get_xaxis_transform())  # fmt: skip
        ax.axhline(1.0, color="k", lw=1.2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(lo, hi)
        a_mm = [r["a_max_mps2"] * 1e3 for r in rows if r.get("a_max_mps2")]
        ax.set_xlim(min([0.3, *a_mm]) / 1.2, max([30.0, *a_mm]) * 1.2)  # the drawn range
        ax.yaxis.set_major_locator(LogLocator(base=10.0))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.set_xlabel("thrust acceleration bound a_max, mm/s$^2$")
        ax.set_title(f"terminal {what} error")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("|terminal error|$_\\infty$ / box half-width")
    counts = {c: sum(r.get("class") == c for r in rows) for c in _RANDOM_STYLE}
    handles = [
        Line2D([], [], ls="", marker=m, color=c, mfc=c if f else "none", mew=1.4,
               label=f"{name.replace('_', ' ')} ({counts[name]})")
        for name, (m, c, f) in _RANDOM_STYLE.items()
    ]  # fmt: skip
    handles.append(Line2D([], [], color="k", lw=1.2, label="box edge (1)"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
               bbox_to_anchor=(0.5, -0.06), frameon=False)  # fmt: skip
    landed = counts["landed"] + counts["landed_reduced_margins"]
    fig.suptitle(
        f"Random scenarios, closed loop — {landed} of {landed + counts['missed']} flown landed, "
        f"{counts['refused'] + counts['failed']} not flown (crosses at the bottom)"
    )
    return _save(fig, path)

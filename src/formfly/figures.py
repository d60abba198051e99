"""Figures in the paper's form (Wu et al. 2010, Fig. 3–16), as PNG files.

Each function takes computed results, draws one figure with matplotlib's non-interactive Agg
backend and returns the path written. Units in every axis label.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from formfly.core.thrust import include_angles
from formfly.guidance.planner import Plan

DPI = 130


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _stairs_t(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Times and node values of the thrust as the hold applies it (for step or line plots)."""
    if plan.hold == "zoh":
        return plan.t, np.vstack([plan.a, plan.a[-1:]])
    return plan.t, plan.a


def plan_trajectory_3d(plan: Plan, path: Path, arrows: int = 40) -> Path:
    """Fig. 3: the planned relative trajectory in RM with thrust arrows, and the desired orbit."""
    fig = plt.figure(figsize=(7.0, 6.0))
    ax = fig.add_subplot(projection="3d")
    x, d = plan.x, plan.desired
    ax.plot(d[:, 0], d[:, 1], d[:, 2], "--", color="0.5", lw=1.0, label="desired $r_d(t)$")
    ax.plot(x[:, 0], x[:, 1], x[:, 2], color="C0", lw=1.6, label="plan")
    ax.scatter(*x[0, :3], color="C2", s=30, label="start")
    ax.scatter(*d[-1, :3], color="C3", marker="x", s=40, label="target at $t_f$")
    a = plan.a[: len(plan.t) - 1]
    norms = np.linalg.norm(a, axis=1)
    on = np.flatnonzero(norms > 1e-3 * max(norms.max(), 1e-30))
    if on.size:
        pick = on[:: max(1, on.size // arrows)]
        span = np.ptp(x[:, :3], axis=0).max()
        scale = 0.08 * span / norms.max()
        ax.quiver(
            x[pick, 0],
            x[pick, 1],
            x[pick, 2],
            a[pick, 0] * scale,
            a[pick, 1] * scale,
            a[pick, 2] * scale,
            color="C1",
            lw=0.8,
            label="thrust direction",
        )
    ax.set_xlabel("x (radial), m")
    ax.set_ylabel("y (along-track), m")
    ax.set_zlabel("z (normal), m")
    ax.set_title("Planned relative trajectory (RM frame)")
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plan_thrust_components(plan: Plan, path: Path) -> Path:
    """Fig. 8 (planned): the three RM components of the thrust acceleration."""
    t, a = _stairs_t(plan)
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    style = {"where": "post"} if plan.hold == "zoh" else {}
    draw = ax.step if plan.hold == "zoh" else ax.plot
    for i, name in enumerate("xyz"):
        draw(t, a[:, i] * 1e3, label=f"$a_{name}$", **style)
    ax.set_xlabel("t, s")
    ax.set_ylabel("thrust acceleration, mm/s$^2$")
    ax.set_title(f"Planned thrust components ({plan.hold})")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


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
    theta = np.degrees(include_angles(plan.a, plan.summary["include_angle_threshold_mps2"]))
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

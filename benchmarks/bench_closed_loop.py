"""Closed-loop speed: the paper run (1000 s, T = 0.5 s) in open-loop and MPC mode.

formfly integrates the 13-state plant with a fixed-step RK4, compiled by numba (5 steps per
attitude period). The straightforward reference swaps that integrator, and nothing else, for one
``solve_ivp`` call per attitude step on the array right-hand side — what one writes first —
through the plant's ``integrator=`` seam; the plain-float RK4 (``rk4_coupled``, the compiled
one's reference) is timed through the same seam. The MPC line also gives the re-plans: the
event-triggered loop re-plans only when the predicted miss leaves the band. The last line flies
the same MPC run on Basilisk's plant (``simulation.plant = "basilisk"``), beside formfly's.

Run: ``python benchmarks/bench_closed_loop.py``.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

import formfly.simulation as sim
from formfly import load_scenario
from formfly.core.dynamics import coupled_rhs


def reference_step(x, u, torque, rows, h, n, mass, J, J_inv, axis_b=None, a_extra=None):
    """One attitude step by solve_ivp (RK45, rtol 1e-10) on the array right-hand side, the
    frame's motion interpolated linearly between the tabulated half-steps (two-body plant)."""
    assert axis_b is None and a_extra is None
    J, J_inv = np.array(J), np.array(J_inv)
    table = np.array([r[:3] for r in rows])
    mu = rows[0][3]
    s = np.linspace(0.0, h * n, len(rows))

    def rhs(tt, X):
        R, w, wd = (np.interp(tt, s, table[:, i]) for i in range(3))
        return coupled_rhs(X, u, torque, R, w, wd, mass, J, mu, J_inv)

    sol = solve_ivp(rhs, (0.0, h * n), np.array(x), rtol=1e-10, atol=1e-12)
    y = sol.y[:, -1]
    y[6:10] /= np.linalg.norm(y[6:10])
    return y.tolist(), float(np.max(np.linalg.norm(sol.y[10:13], axis=0)))


#: Paper runs whose re-plans are pooled for the median.
REPEATS = 5


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    scn = load_scenario("wu2010")
    sim.simulate(scn, mode="open-loop")  # warm: canonicalize the programs once
    print("closed-loop benchmark, paper scenario (1000 s, T = 0.5 s, 2000 attitude steps)")
    for mode in ("open-loop", "mpc"):
        ours, t_ours = timed(lambda mode=mode: sim.simulate(scn, mode=mode))
        ref, t_ref = timed(
            lambda mode=mode: sim.simulate(scn, mode=mode, integrator=reference_step)
        )
        dr = np.max(np.abs(ours.trajectory[-1, 1:4] - ref.trajectory[-1, 1:4]))
        s = ours.summary
        extra = (
            f"   re-plans {s['replans']} of {s['replan_checks']} checks" if mode == "mpc" else ""
        )
        _, t_plain = timed(
            lambda mode=mode: sim.simulate(scn, mode=mode, integrator=sim.rk4_coupled)
        )
        print(
            f"{mode:9s}: formfly {t_ours:6.2f} s   plain-float RK4 plant {t_plain:6.2f} s   "
            f"reference (per-step solve_ivp) {t_ref:6.2f} s   ratio x{t_ref / t_ours:.1f}   "
            f"terminal states differ by {dr * 1e3:.3f} mm   landed: {s['landed']}{extra}"
        )
    event, t_event = timed(lambda: sim.simulate(scn))
    every, t_every = timed(
        lambda: sim.simulate(scn.with_overrides({"guidance.replan": "every-node"}))
    )
    dv_e, dv_n = event.summary["delta_v_mps"], every.summary["delta_v_mps"]
    print(
        f"mpc, event trigger {t_event:6.2f} s ({event.summary['replans']} re-plans)   every node "
        f"{t_every:6.2f} s ({every.summary['replans']} re-plans)   ratio x{t_every / t_event:.1f}"
        f"   delta-v {dv_e:.5f} against {dv_n:.5f} m/s ({100 * (dv_e / dv_n - 1):+.2f} %)   "
        f"landed: {event.summary['landed']} / {every.summary['landed']}"
    )
    # the re-plans of the paper run, each timed whole (every rung it tried), pooled over
    # REPEATS runs (this machine's speed varies by tens of percent from minute to minute):
    # the shipped path (formfly's banded interior point, warm-started, stopping at the loop's
    # gap), the same cold at the solvers' default gap (the path before), and QOCO first
    times, update = [], sim.MpcGuidance.update

    def timed_update(self, node, x, axis):
        t0 = time.perf_counter()
        new = update(self, node, x, axis)
        if new is not None:
            times.append(time.perf_counter() - t0)
        return new

    shipped = (sim.MPC_SOLVERS, sim.MPC_GAP_TOLERANCE, sim.MPC_WARM_START)
    paths = {
        "shipped": shipped,
        "cold, gap 1e-7": (shipped[0], None, False),
        "QOCO first": (("QOCO", "CLARABEL"), shipped[1], shipped[2]),
    }
    sim.MpcGuidance.update = timed_update
    try:
        for overrides in ({}, {"navigation.sensor": "relative-gps", "dynamics.j2": True}):
            label = "paper run" if not overrides else "paper run, J2 and relative GPS"
            for name, (solvers, gap, warm) in paths.items():
                sim.MPC_SOLVERS, sim.MPC_GAP_TOLERANCE, sim.MPC_WARM_START = solvers, gap, warm
                pooled, medians = [], []
                for _ in range(REPEATS if not overrides else 2):
                    times.clear()
                    sim.simulate(scn.with_overrides(overrides))
                    pooled += times
                    medians.append(np.median(times))
                print(
                    f"re-plans of the {label} ({name}): {len(times)} a run, median "
                    f"{np.median(pooled) * 1e3:.2f} ms (per run {min(medians) * 1e3:.2f}–"
                    f"{max(medians) * 1e3:.2f}), max {max(pooled) * 1e3:.1f} ms"
                )
    finally:
        sim.MpcGuidance.update = update
        sim.MPC_SOLVERS, sim.MPC_GAP_TOLERANCE, sim.MPC_WARM_START = shipped
    for label, overrides in (
        ("mpc, J2 model and plant", {"dynamics.j2": True}),
        ("mpc, J2 + drag + relative GPS", {"dynamics.j2": True, "dynamics.drag": True,
                                           "navigation.sensor": "relative-gps"}),
    ):  # fmt: skip
        run, t_run = timed(lambda o=overrides: sim.simulate(scn.with_overrides(o)))
        print(f"{label:30s}: {t_run:6.2f} s   landed: {run.summary['landed']}")
    # the same loop on Basilisk's plant (formfly.basilisk_plant), beside formfly's
    from formfly.basilisk_plant import basilisk_available

    if basilisk_available():
        basilisk = scn.with_overrides({"simulation.plant": "basilisk"})
        sim.simulate(basilisk)  # (Basilisk's first import and set-up, not timed)
        ours, t_ours = timed(lambda: sim.simulate(scn))
        theirs, t_theirs = timed(lambda: sim.simulate(basilisk))
        dv = theirs.summary["delta_v_mps"] / ours.summary["delta_v_mps"] - 1.0
        print(
            f"mpc on Basilisk's plant: {t_theirs:6.2f} s   on formfly's {t_ours:.2f} s   ratio "
            f"x{t_theirs / t_ours:.1f}   landed: {theirs.summary['landed']}   delta-v "
            f"{theirs.summary['delta_v_mps']:.6f} against {ours.summary['delta_v_mps']:.6f} "
            f"m/s ({100 * dv:+.4f} %)"
        )
    else:
        print("mpc on Basilisk's plant: not measured (pip install 'formfly[basilisk]')")


if __name__ == "__main__":
    main()

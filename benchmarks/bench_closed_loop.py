"""Closed-loop speed: the paper run (1000 s, T = 0.5 s) in open-loop and MPC mode.

formfly integrates the 13-state plant with a fixed-step RK4 on plain floats (5 steps per attitude
period). The straightforward reference replaces that integrator, and nothing else, by one
``solve_ivp`` call per attitude step on the array right-hand side — what one writes first.

Run: ``python benchmarks/bench_closed_loop.py``.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

import formfly.simulation as sim
from formfly import load_scenario
from formfly.core.dynamics import coupled_rhs


def reference_step(x, u, torque, t, h, n, chief, mass, J, J_inv, mu, axis_b=None, a_extra=None):
    """One attitude step by solve_ivp (RK45, rtol 1e-10) on the array right-hand side (the
    nominal plant: no misalignment, no disturbance acceleration)."""
    assert axis_b is None and a_extra is None
    J, J_inv = np.array(J), np.array(J_inv)

    def rhs(tt, X):
        R, w, wd = chief.radial(tt)
        return coupled_rhs(X, u, torque, R, w, wd, mass, J, mu, J_inv)

    sol = solve_ivp(rhs, (t, t + h * n), np.array(x), rtol=1e-10, atol=1e-12)
    y = sol.y[:, -1]
    y[6:10] /= np.linalg.norm(y[6:10])
    return y.tolist(), float(np.max(np.linalg.norm(sol.y[10:13], axis=0)))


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
        original = sim._rk4_coupled
        sim._rk4_coupled = reference_step
        try:
            ref, t_ref = timed(lambda mode=mode: sim.simulate(scn, mode=mode))
        finally:
            sim._rk4_coupled = original
        dr = np.max(np.abs(ours.trajectory[-1, 1:4] - ref.trajectory[-1, 1:4]))
        print(
            f"{mode:9s}: formfly {t_ours:6.2f} s   reference (per-step solve_ivp) {t_ref:6.2f} s"
            f"   ratio x{t_ref / t_ours:.1f}   terminal states differ by {dr * 1e3:.3f} mm   "
            f"in box: {all(ours.summary['in_box'])}"
        )


if __name__ == "__main__":
    main()

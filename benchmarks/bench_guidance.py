"""Guidance speed on the paper scenario (N = 200): formfly against the straightforward reference.

The reference is what one writes first: per-interval ``solve_ivp`` calls for the discretization
(variational equations) and the nonlinear check, and a CVXPY problem rebuilt on every call with a
Python loop over the nodes (states as variables, one constraint per node). It runs the same
successive linearization (same number of iterations) and must reach the same objective.

formfly: vectorized RK4 discretization, condensed program built once and re-solved with new
numbers — assembled directly in the solver's conic form (``backend = "direct"``, the default)
or through CVXPY Parameters (``backend = "cvxpy"``, the reference formulation); a re-plan
re-uses the last linearization. The direct program is timed with each solver first (formfly's
banded interior point, the default; Clarabel, the default before it; QOCO), all in one run.

Run: ``python benchmarks/bench_guidance.py``.
"""

from __future__ import annotations

import math
import statistics
import time

import cvxpy as cp
import numpy as np
from scipy.integrate import solve_ivp

from formfly import Formation, load_scenario
from formfly.core.dynamics import relative_jacobian, relative_rhs
from formfly.guidance import plan
from formfly.guidance.planner import Planner


def timed(fn, repeat):
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


class ReferencePlanner:
    """A direct transcription with per-node Python loops and per-interval solve_ivp calls."""

    def __init__(self, scn):
        self.scn = scn
        self.f = Formation.from_scenario(scn)
        g = scn.guidance
        self.N, self.dt = g.N, g.Ts_s
        self.t = np.arange(self.N + 1) * self.dt
        self.xd = self.f.desired_state6(self.t[-1])
        self.x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
        self.mu = self.f.mu

    def fly(self, a):
        x = [self.x0]
        for k in range(self.N):

            def rhs(t, x, k=k):
                R, w, wd = self.f.chief.radial(t)
                return relative_rhs(x, a[k], R, w, wd, self.mu)

            x.append(
                solve_ivp(rhs, (self.t[k], self.t[k + 1]), x[-1], rtol=1e-10, atol=1e-10).y[:, -1]
            )
        return np.array(x)

    def discretize(self, x_ref, a_ref):
        B = np.vstack([np.zeros((3, 3)), np.eye(3)])
        Phi, Gam, c = [], [], []
        for k in range(self.N):

            def rhs(t, z, k=k):
                x, P, G = z[:6], z[6:42].reshape(6, 6), z[42:].reshape(6, 3)
                R, w, wd = self.f.chief.radial(t)
                A = relative_jacobian(x[:3], R, w, wd, self.mu)
                return np.r_[
                    relative_rhs(x, a_ref[k], R, w, wd, self.mu),
                    (A @ P).ravel(),
                    (A @ G + B).ravel(),
                ]

            z0 = np.r_[x_ref[k], np.eye(6).ravel(), np.zeros(18)]
            z = solve_ivp(rhs, (self.t[k], self.t[k + 1]), z0, rtol=1e-10, atol=1e-12).y[:, -1]
            P, G = z[6:42].reshape(6, 6), z[42:].reshape(6, 3)
            Phi.append(P)
            Gam.append(G)
            c.append(z[:6] - P @ x_ref[k] - G @ a_ref[k])
        return Phi, Gam, c

    def solve(self, Phi, Gam, c, x0):
        g = self.scn.guidance
        L, V, amax = 100.0, 0.1, g.a_max_mps2
        x = [cp.Variable(6) for _ in range(self.N + 1)]
        a = [cp.Variable(3) for _ in range(self.N)]
        s = [cp.Variable() for _ in range(self.N)]
        P = np.r_[[1 / L] * 3, [1 / V] * 3]
        cons = [cp.multiply(P, x[0] - x0) == 0]
        for k in range(self.N):
            cons.append(
                cp.multiply(P, x[k + 1] - Phi[k] @ x[k] - Gam[k] @ (amax * a[k]) - c[k]) == 0
            )
            cons += [cp.norm(a[k]) <= s[k], s[k] <= 1]
        kappa = math.cos(g.omega_max_rad_s * self.dt)
        for k in range(1, self.N):
            z = cp.hstack([math.sqrt(3) / 2 * (a[k] - a[k - 1]), 0.5 * (a[k] + a[k - 1])])
            cons.append(cp.norm(z) <= math.sqrt(1 - kappa / 2) * (s[k] + s[k - 1]) / math.sqrt(2))
        box = 0.999 * np.r_[[g.box_position_m] * 3, [g.box_velocity_mps] * 3]
        cons.append(cp.abs(cp.multiply(P, x[self.N] - self.xd)) <= P * box)
        prob = cp.Problem(cp.Minimize(sum(s)), cons)
        prob.solve(solver="CLARABEL")
        return np.array([ak.value for ak in a]) * amax, prob.value * amax * self.dt

    def plan(self, iterations=2, x0=None):
        x0 = self.x0 if x0 is None else x0
        a = np.zeros((self.N, 3))
        x_ref = self.fly(a)
        for _ in range(iterations):
            Phi, Gam, c = self.discretize(x_ref, a)
            a, obj = self.solve(Phi, Gam, c, x0)
            x_ref = self.fly(a)
        return a, obj, (Phi, Gam, c)


def main() -> None:
    from formfly.guidance import PlanOptions
    from formfly.guidance.program import get_program

    scn = load_scenario("wu2010")
    print("formfly guidance benchmark, paper scenario (N = 200, wu2010, zoh), medians")
    ours = {}
    # the direct program with formfly's banded solver first (the default), with Clarabel
    # first and QOCO first at the same seam, and through CVXPY (Clarabel)
    variants = {
        "banded": PlanOptions(),
        "clarabel": PlanOptions(solvers=("CLARABEL", "ECOS")),
        "qoco": PlanOptions(solvers=("QOCO", "CLARABEL")),
        "cvxpy": PlanOptions(backend="cvxpy"),
    }
    for backend, options in variants.items():
        get_program.cache_clear()
        _, t_cold = timed(lambda o=options: plan(scn, options=o), repeat=1)
        ours[backend], t_warm = timed(lambda o=options: plan(scn, options=o), repeat=15)
        planner = Planner(scn, options=options)
        planner.plan()
        rng = np.random.default_rng(0)
        x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
        starts = iter([x0 + rng.normal(scale=[1, 1, 1, 0.005, 0.005, 0.005]) for _ in range(15)])
        re, t_re = timed(lambda p=planner, s=starts: p.replan(next(s)), repeat=15)
        o = ours[backend].summary
        print(
            f"{backend:8s}: first plan of a session {t_cold * 1e3:6.0f} ms   "
            f"warm plan ({o['iterations']} linearizations) {t_warm * 1e3:6.1f} ms "
            f"(solver {o['solve_time_s'] * 1e3:.1f} ms)   re-plan {t_re * 1e3:5.1f} ms "
            f"(consistent={re.summary['consistent']})   objective {o['objective_mps']:.9f} m/s"
        )
        ours[backend] = (ours[backend], t_warm, t_re)
    direct, t_d, re_d = ours["banded"]
    for name in ("clarabel", "qoco", "cvxpy"):
        other, t_o, re_o = ours[name]
        rel = abs(other.summary["objective_mps"] / direct.summary["objective_mps"] - 1)
        print(
            f"banded against {name}: warm plan x{t_o / t_d:.2f}, re-plan x{re_o / re_d:.2f}, "
            f"objectives agree to {rel:.1e}"
        )

    iters = direct.summary["iterations"]
    ref = ReferencePlanner(scn)
    (_, obj_ref, lin), t_ref = timed(lambda: ref.plan(iterations=iters), repeat=3)
    rel = abs(obj_ref - direct.summary["objective_mps"]) / obj_ref
    print(
        f"whole plan ({iters} linearizations): formfly {t_d * 1e3:7.1f} ms   "
        f"reference {t_ref * 1e3:8.0f} ms   speed-up x{t_ref / t_d:.0f}   "
        f"objective agreement {rel:.1e}"
    )
    rng = np.random.default_rng(0)
    starts = [ref.x0 + rng.normal(scale=[1, 1, 1, 0.005, 0.005, 0.005]) for _ in range(3)]
    it_ref = iter(starts)
    _, t_re_ref = timed(lambda: ref.solve(*lin, next(it_ref)), repeat=3)
    print(
        f"re-plan from a new start, same grid: formfly {re_d * 1e3:6.1f} ms   "
        f"reference (rebuild + solve, discretization reused) {t_re_ref * 1e3:7.0f} ms   "
        f"speed-up x{t_re_ref / re_d:.0f}"
    )


if __name__ == "__main__":
    main()

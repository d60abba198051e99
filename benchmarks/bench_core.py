"""Core speed: Kepler propagation at 10⁵ times and the coupled right-hand side.

Each figure is printed beside a straightforward reference measured in the same run:

* Kepler: one call per time (a Python loop over ``KeplerOrbit.state(t_k)``, i.e. Newton's method
  and the element conversion on scalars) against one vectorized call over all times.
* Coupled RHS: a textbook implementation a user would write (SciPy ``Rotation`` for Mᵀ(q̄),
  ``np.cross``, ``np.linalg.solve`` for Euler's equations, the chief from an ECI Kepler state)
  against formfly's ``coupled_rhs`` on one state, and per-call loops against one batched call
  over 10⁴ states.

Run: ``python benchmarks/bench_core.py``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from scipy.spatial.transform import Rotation

from formfly import Formation, load_scenario
from formfly.core.dynamics import coupled_rhs


def best_of(fn, repeat=5, number=1):
    """Median wall time of ``number`` calls, over ``repeat`` runs, in s per call."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def reference_coupled_rhs(t, X, u, T, formation, mass, J):
    """What one writes first: every quantity rebuilt with general-purpose tools per call."""
    r, v, q, w = X[:3], X[3:6], X[6:10], X[10:13]
    rc, vc = formation.chief.state(t)
    R = np.linalg.norm(rc)
    h = np.linalg.norm(np.cross(rc, vc))
    w_o = h / R**2
    wd_o = -2.0 * (rc @ vc / R) * w_o / R
    M = Rotation.from_quat(q).as_matrix().T
    a = M.T @ np.array([-u / mass, 0.0, 0.0])
    mu = formation.mu
    rho = np.linalg.norm([R + r[0], r[1], r[2]])
    Q = np.array(
        [
            mu * (R + r[0]) / rho**3 - mu / R**2 - r[0] * w_o**2 - r[1] * wd_o,
            mu * r[1] / rho**3 - r[1] * w_o**2 + r[0] * wd_o,
            mu * r[2] / rho**3,
        ]
    )
    C = w_o * np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    acc = a - 2.0 * C @ v - Q
    w_rel = w - M @ np.array([0.0, 0.0, w_o])
    qv, q4 = q[:3], q[3]
    xi = np.vstack([q4 * np.eye(3) + np.cross(np.eye(3), qv), -qv])  # rows e_i × q: [q×]
    qdot = 0.5 * xi @ w_rel
    wdot = np.linalg.solve(J, T - np.cross(w, J @ w))
    return np.concatenate([v, acc, qdot, wdot])


def main() -> None:
    scn = load_scenario("wu2010")
    f = Formation.from_scenario(scn)
    chief = f.chief
    print("formfly core benchmarks (median wall time, this machine)")

    # --- Kepler propagation at 10⁵ times -------------------------------------------------------
    n = 100_000
    t = np.linspace(0.0, 10.0 * chief.period_s, n)
    vec = best_of(lambda: chief.state(t), repeat=5)
    n_loop = 5_000  # the loop is timed on a subset and scaled: it is linear in n
    loop = best_of(lambda: [chief.state(tk) for tk in t[:n_loop]], repeat=3) * (n / n_loop)
    r_vec, _ = chief.state(t[:n_loop])
    r_loop = np.array([chief.state(tk)[0] for tk in t[:n_loop]])
    assert np.max(np.abs(r_vec - r_loop)) < 1e-6
    print(
        f"Kepler, {n} times:  vectorized {vec * 1e3:8.2f} ms   per-call loop {loop * 1e3:8.1f} ms"
        f"   speed-up x{loop / vec:,.0f}"
    )

    # --- coupled right-hand side -----------------------------------------------------------------
    X = scn.deputy.initial_state.copy()
    X[10:] = [0.01, -0.02, 0.005]
    J = scn.deputy.inertia_kgm2
    J_inv = np.linalg.inv(J)
    T = np.array([1e-3, -2e-3, 5e-4])
    m, mu = scn.deputy.mass_kg, f.mu
    t0 = 321.0
    ref_out = reference_coupled_rhs(t0, X, 0.3, T, f, m, J)
    R, w, wd = chief.radial(t0)
    ours_out = coupled_rhs(X, 0.3, T, R, w, wd, m, J, mu, J_inv)
    assert np.allclose(ref_out, ours_out, rtol=1e-9, atol=1e-15), "reference disagrees"
    ref = best_of(lambda: reference_coupled_rhs(t0, X, 0.3, T, f, m, J), number=2000)

    def ours_with_chief():
        R, w, wd = chief.radial(t0)
        return coupled_rhs(X, 0.3, T, R, w, wd, m, J, mu, J_inv)

    ours = best_of(ours_with_chief, number=20_000)
    print(
        f"coupled RHS, one state (chief geometry included):  formfly {ours * 1e6:6.2f} us"
        f"   reference {ref * 1e6:7.1f} us   speed-up x{ref / ours:.1f}"
    )

    nb = 10_000
    rng = np.random.default_rng(0)
    XB = np.tile(X, (nb, 1))
    XB[:, :6] += rng.normal(scale=[100, 100, 100, 0.1, 0.1, 0.1], size=(nb, 6))
    tb = rng.uniform(0.0, 1000.0, nb)
    uB = rng.uniform(0.0, 0.4, nb)
    TB = rng.normal(scale=1e-3, size=(nb, 3))

    def batched():
        cs = f.chief_state(tb)
        return coupled_rhs(XB, uB, TB, cs.R, cs.omega_o, cs.omega_o_dot, m, J, mu, J_inv)

    def loop_fast():
        out = np.empty((nb, 13))
        for k in range(nb):
            R, w, wd = chief.radial(tb[k])
            out[k] = coupled_rhs(XB[k], uB[k], TB[k], R, w, wd, m, J, mu, J_inv)
        return out

    # μ/ρ³ − μ/R² cancels to ~1e-3 of its 8 m/s² terms: agreement to round-off of those terms
    assert np.allclose(batched(), loop_fast(), rtol=1e-9, atol=1e-13)
    b = best_of(batched, repeat=5)
    lf = best_of(loop_fast, repeat=3)
    lr = best_of(
        lambda: [reference_coupled_rhs(tb[k], XB[k], uB[k], TB[k], f, m, J) for k in range(1000)],
        repeat=3,
    ) * (nb / 1000)
    print(
        f"coupled RHS, {nb} states:  batched {b * 1e3:7.2f} ms   per-call loop (formfly) "
        f"{lf * 1e3:7.1f} ms (x{lf / b:.0f})   per-call loop (reference) {lr * 1e3:7.1f} ms "
        f"(x{lr / b:.0f})"
    )


if __name__ == "__main__":
    main()

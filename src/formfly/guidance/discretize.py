"""Exact discretization of the linearized relative dynamics along a reference, and its condensing.

The paper writes the dynamics as Ẋ = Φ(X) + B a (Wu et al. 2010, Eq. 44) and
says only that they "can be easily converted into discrete form". A convex program needs linear
dynamics, so formfly linearizes the nonlinear relative dynamics (Eq. 1–4) about a reference
trajectory x̄(t) flown with a reference thrust ā(t):

    δẋ = A(t) δx + B δa,   A = ∂f/∂x along x̄ (:func:`formfly.core.dynamics.relative_jacobian`),
    B = [0; I],

and discretizes it *exactly* for the stated hold of a between nodes t_k = k Δt:

* ``zoh``: a(t) = a_k on [t_k, t_{k+1}); δx_{k+1} = Φ_k δx_k + Γ_k δa_k, Γ_k = ∫ Φ(t_{k+1}, τ) B dτ.
* ``foh``: a(t) = (1 − λ) a_k + λ a_{k+1}, λ = (t − t_k)/Δt;
  δx_{k+1} = Φ_k δx_k + Γ⁻_k δa_k + Γ⁺_k δa_{k+1}, with the weights (1 − λ), λ inside Γ∓.

The dynamics are those of the formation's model (:class:`~formfly.geometry.Formation`): the
paper's two-body Eq. 1–4, or with ``dynamics.j2`` the J2 field and the J2 chief's frame motion,
tabulated once per grid (:class:`Grid`).

Φ_k and Γ_k come from the variational equations Φ̇ = AΦ, Γ̇ = AΓ + Bλ(t), integrated together with
x̄ by classical RK4 for *all* intervals at once (one batched evaluation per stage) — the
successive-convexification practice of Malyuta et al., "Convex optimization for trajectory
generation", IEEE Control Systems 42(5), 2022, §"Discretization". The reference itself is a
single-shooting push of ā through the nonlinear dynamics (:func:`push`) with the same RK4 steps,
so it is dynamically feasible and the discrete model has no defect terms.

Only the terminal state is constrained (Eq. 19–20), so the program is *condensed*: the terminal
state is an affine map of the node thrusts, x_N = x̄_N + Ψ₀ δx₀ + Σ_k G_k δa_k, with Ψ_k the
transition from t_k to t_N (:func:`condense`).

Step size: RK4 with ``substeps`` steps per node interval. At Δt = 5 s and the chief's orbit rate
n ≈ 1.1e-3 rad/s the local error is of order (n h)⁵ ≈ 1e-12 of the state: a single step per
interval is already at the millimetre's millionth; two are used by default, and one at node
periods of 2.5 s or less (:func:`formfly.guidance.planner.default_substeps`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from formfly.core.compiled import (
    condense_compiled,
    discretize_rk4,
    linear_states_compiled,
    push_rk4,
)
from formfly.core.dynamics import _relative_rhs_one, relative_jacobian, relative_rhs
from formfly.geometry import Formation, FrameTable

Array = NDArray[np.float64]

HOLDS = ("zoh", "foh")


@dataclass(frozen=True)
class Grid:
    """A node grid t_k = t₀ + k Δt, k = 0 … N, with the RM frame's motion at every RK4 stage.

    The frame's motion (R, ω, ω̇, and for J2 the pole) does not depend on the plan, so the
    dynamics model tabulates it once per grid at the half-steps t₀ + i h/2 (h = Δt / substeps)
    and every iteration reads it by index.
    """

    t0: float
    Ts: float
    N: int
    substeps: int
    mu: float
    frame: FrameTable  #: at the (2 N substeps + 1) half-steps
    frame_kwargs: dict  #: the perturbed-frame keywords of the vectorized dynamics (J2)

    @classmethod
    def build(
        cls, formation: Formation, Ts: float, N: int, t0: float = 0.0, substeps: int = 2
    ) -> Grid:
        """Tabulate the frame along N intervals of Ts from t0."""
        h = Ts / substeps
        t_half = t0 + 0.5 * h * np.arange(2 * N * substeps + 1)
        table = formation.frame_table(t_half)
        kwargs = {}
        if formation.j2:
            kwargs = {"j2": formation.j2, "radius": formation.radius}
        return cls(t0, Ts, N, substeps, formation.mu, table, kwargs)

    def _kwargs(self, idx: Array) -> dict:
        if not self.frame_kwargs:
            return {}
        f = self.frame
        return {
            **self.frame_kwargs,
            "omega_x": f.omega_x[idx],
            "omega_x_dot": f.omega_x_dot[idx],
            "pole": f.pole[idx],
        }

    @property
    def t(self) -> Array:
        """Node times, (N + 1,), s."""
        return self.t0 + self.Ts * np.arange(self.N + 1)


def n_controls(N: int, hold: str) -> int:
    """Number of thrust nodes: N for ``zoh`` (a_0 … a_{N−1}), N + 1 for ``foh`` (a_0 … a_N)."""
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, not {hold!r}")
    return N if hold == "zoh" else N + 1


def push(
    grid: Grid, x0: Array, a_nodes: Array, hold: str, k_start: int = 0, k_end: int | None = None
) -> Array:
    """Fly node thrusts through the *nonlinear* relative dynamics (Eq. 1–4), perfect pointing.

    Single shooting from x0 with RK4 at the grid's step, compiled
    (:func:`formfly.core.compiled.push_rk4`; the hot path of every iteration and of the MPC's
    check at every node). :func:`push_reference` is the same on plain floats.

    Parameters
    ----------
    grid : Grid
    x0 : (6,) array
        State at t₀, RM, m and m/s.
    a_nodes : (n_controls, 3) array
        Thrust accelerations at the nodes, m/s², applied per ``hold``.
    hold : {"zoh", "foh"}
    k_start : int
        Node at which x0 is given (a re-plan mid-maneuver); earlier rows of the result are NaN.
    k_end : int, optional
        Last node to fly to (default N); later rows of the result are NaN.

    Returns
    -------
    (N + 1, 6) ndarray
        The state at every node.
    """
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, not {hold!r}")
    end = grid.N if k_end is None else int(k_end)
    if not k_start <= end <= grid.N:
        raise ValueError(f"k_end must lie in [k_start, N] = [{k_start}, {grid.N}], not {end}")
    out = np.full((grid.N + 1, 6), np.nan)
    push_rk4(
        grid.frame.array, np.asarray(x0, dtype=float), np.asarray(a_nodes, dtype=float),
        hold == "foh", int(k_start), end, grid.substeps, grid.Ts / grid.substeps, out,
    )  # fmt: skip
    return out


def push_reference(grid: Grid, x0: Array, a_nodes: Array, hold: str, k_start: int = 0) -> Array:
    """:func:`push` on plain floats (the reference the compiled one is tested against)."""
    m = grid.substeps
    h = grid.Ts / m
    F = grid.frame.rows
    a = np.asarray(a_nodes, dtype=float).tolist()
    x = [float(v) for v in x0]
    out = [[math.nan] * 6] * k_start + [x]
    for k in range(k_start, grid.N):
        a_k = a[k]
        a_next = a[k + 1] if hold == "foh" else a_k
        for j in range(m):
            i = 2 * (k * m + j)
            lam0, lam1 = j / m, (j + 0.5) / m
            lam2 = (j + 1.0) / m
            u0 = [a_k[c] + lam0 * (a_next[c] - a_k[c]) for c in range(3)]
            u1 = [a_k[c] + lam1 * (a_next[c] - a_k[c]) for c in range(3)]
            u2 = [a_k[c] + lam2 * (a_next[c] - a_k[c]) for c in range(3)]
            k1 = _relative_rhs_one(x, u0, *F[i])
            x2 = [x[c] + 0.5 * h * k1[c] for c in range(6)]
            k2 = _relative_rhs_one(x2, u1, *F[i + 1])
            x3 = [x[c] + 0.5 * h * k2[c] for c in range(6)]
            k3 = _relative_rhs_one(x3, u1, *F[i + 1])
            x4 = [x[c] + h * k3[c] for c in range(6)]
            k4 = _relative_rhs_one(x4, u2, *F[i + 2])
            x = [x[c] + h / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]) for c in range(6)]
        out.append(x)
    return np.array(out)


@dataclass(frozen=True)
class Discretization:
    """Φ_k, Γ_k of every interval along a reference (x̄_k, ā_k); see the module docstring."""

    hold: str
    x_ref: Array  #: (N + 1, 6) reference node states
    a_ref: Array  #: (n_controls, 3) reference node thrusts
    Phi: Array  #: (N, 6, 6)
    Gamma_minus: Array  #: (N, 6, 3): weight of a_k in interval k (zoh: the only one)
    Gamma_plus: Array  #: (N, 6, 3): weight of a_{k+1} in interval k (zoh: zeros)
    k_start: int = 0  #: first live interval; earlier ones are identity (already flown)


def discretize(
    grid: Grid, x_ref: Array, a_ref: Array, hold: str, k_start: int = 0
) -> Discretization:
    """Exact discretization of the dynamics linearized along a reference: the RK4 of the
    variational equations of every interval, compiled (:func:`formfly.core.compiled.
    discretize_rk4`; :func:`discretize_reference` is the same arithmetic in numpy, vectorized
    over the intervals, and tested equal).

    Parameters and returns: those of :func:`discretize_reference`.
    """
    N = grid.N
    a_ref = np.asarray(a_ref, dtype=float)
    x_ref = np.asarray(x_ref, dtype=float)
    Phi = np.broadcast_to(np.eye(6), (N, 6, 6)).copy()
    Gm, Gp = np.zeros((N, 6, 3)), np.zeros((N, 6, 3))
    discretize_rk4(grid.frame.array, x_ref, a_ref, hold == "foh", int(k_start), N,
                   grid.substeps, grid.Ts / grid.substeps, Phi, Gm, Gp)  # fmt: skip
    if hold == "zoh":
        Gm, Gp = Gm + Gp, np.zeros_like(Gp)  # a constant thrust weighs (1 − λ) + λ = 1
    return Discretization(hold, x_ref, a_ref, Phi, Gm, Gp, k_start)


def discretize_reference(
    grid: Grid, x_ref: Array, a_ref: Array, hold: str, k_start: int = 0
) -> Discretization:
    """Exact discretization of the dynamics linearized along a reference, all intervals at once.

    Parameters
    ----------
    grid : Grid
    x_ref : (N + 1, 6) array
        Reference node states, normally ``push(grid, x0, a_ref, hold)``.
    a_ref : (n_controls, 3) array
        Reference node thrusts, m/s².
    hold : {"zoh", "foh"}
    k_start : int
        First interval to discretize; earlier ones (already flown) get Φ = I, Γ = 0.

    Returns
    -------
    Discretization
    """
    N, m = grid.N, grid.substeps
    h = grid.Ts / m
    mu = grid.mu
    a_ref = np.asarray(a_ref, dtype=float)
    live = np.arange(k_start, N)
    a_k = a_ref[live]
    a_next = a_ref[live + 1] if hold == "foh" else a_k
    B = np.zeros((6, 3))
    B[3:] = np.eye(3)
    x = np.array(x_ref[live], dtype=float)
    n_live = len(live)
    Phi = np.broadcast_to(np.eye(6), (n_live, 6, 6)).copy()
    Gm = np.zeros((n_live, 6, 3))
    Gp = np.zeros((n_live, 6, 3))
    base = 2 * m * live

    fr = grid.frame

    def f(x, Phi, Gm, Gp, idx, lam):
        R, w, wd = fr.R[idx], fr.omega_o[idx], fr.omega_o_dot[idx]
        kw = grid._kwargs(idx)
        u = a_k + lam * (a_next - a_k)
        A = relative_jacobian(x[:, :3], R, w, wd, mu, **kw)
        return (
            relative_rhs(x, u, R, w, wd, mu, **kw),
            A @ Phi,
            A @ Gm + (1.0 - lam) * B,
            A @ Gp + lam * B,
        )

    for j in range(m):
        idx = base + 2 * j
        lams = (j / m, (j + 0.5) / m, (j + 1.0) / m)
        state = (x, Phi, Gm, Gp)
        k1 = f(*state, idx, lams[0])
        s2 = tuple(s + 0.5 * h * d for s, d in zip(state, k1, strict=True))
        k2 = f(*s2, idx + 1, lams[1])
        s3 = tuple(s + 0.5 * h * d for s, d in zip(state, k2, strict=True))
        k3 = f(*s3, idx + 1, lams[1])
        s4 = tuple(s + h * d for s, d in zip(state, k3, strict=True))
        k4 = f(*s4, idx + 2, lams[2])
        x, Phi, Gm, Gp = (
            s + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
            for s, d1, d2, d3, d4 in zip(state, k1, k2, k3, k4, strict=True)
        )
    if hold == "zoh":
        Gm, Gp = Gm + Gp, np.zeros_like(Gp)  # a constant thrust weighs (1 − λ) + λ = 1
    Phi_all = np.broadcast_to(np.eye(6), (N, 6, 6)).copy()
    Gm_all = np.zeros((N, 6, 3))
    Gp_all = np.zeros((N, 6, 3))
    Phi_all[live], Gm_all[live], Gp_all[live] = Phi, Gm, Gp
    return Discretization(
        hold, np.asarray(x_ref, dtype=float), a_ref, Phi_all, Gm_all, Gp_all, k_start
    )


@dataclass(frozen=True)
class TerminalMap:
    """The condensed program's only dynamics: x_N = x_N_ref + Psi0 (x₀ − x̄₀) + G (a − ā).

    ``G`` is (6, 3 n_controls), columns ordered a_0x, a_0y, a_0z, a_1x, ….
    """

    G: Array
    Psi0: Array
    x_N_ref: Array
    a_ref_flat: Array
    x0_ref: Array

    def terminal_state(self, a_nodes: Array, x0: Array | None = None) -> Array:
        """x_N predicted by the linear model for node thrusts ``a_nodes`` (and start x0)."""
        x = self.x_N_ref + self.G @ (np.ravel(a_nodes) - self.a_ref_flat)
        if x0 is not None:
            x = x + self.Psi0 @ (np.asarray(x0, dtype=float) - self.x0_ref)
        return x

    def offset(self, x0: Array | None = None) -> Array:
        """Terminal state for zero thrust under the linear model: x_N = G a + offset."""
        return self.terminal_state(np.zeros_like(self.a_ref_flat), x0)


def condense(disc: Discretization) -> TerminalMap:
    """Eliminate the states: Ψ_N = I, Ψ_k = Ψ_{k+1} Φ_k, G_k = Ψ_{k+1} Γ⁻_k + Ψ_k Γ⁺_{k−1}.

    From ``disc.k_start`` on; ``Psi0`` is then Ψ at that node, the sensitivity of x_N to the
    state there.
    """
    nu = disc.a_ref.shape[0]
    G = np.zeros((nu, 6, 3))
    psi = np.empty((6, 6))
    condense_compiled(np.ascontiguousarray(disc.Phi), np.ascontiguousarray(disc.Gamma_minus),
                      np.ascontiguousarray(disc.Gamma_plus), disc.hold == "foh",
                      int(disc.k_start), G, psi)  # fmt: skip
    a_ref = disc.a_ref.copy()
    a_ref[: disc.k_start] = 0.0  # flown nodes have zero columns in G and no say in x_N
    return TerminalMap(
        G=G.transpose(1, 0, 2).reshape(6, 3 * nu),
        Psi0=psi,
        x_N_ref=disc.x_ref[-1].copy(),
        a_ref_flat=a_ref.ravel(),
        x0_ref=disc.x_ref[disc.k_start].copy(),
    )


def linear_states(disc: Discretization, x0: Array, a_nodes: Array) -> Array:
    """Node states of the discrete linear model: δx_{k+1} = Φ_k δx_k + Γ⁻_k δa_k + Γ⁺_k δa_{k+1}."""
    N, k0 = disc.Phi.shape[0], disc.k_start
    da = np.ascontiguousarray(np.asarray(a_nodes, dtype=float) - disc.a_ref)
    dx = np.asarray(x0, dtype=float) - disc.x_ref[k0]
    out = np.full((N + 1, 6), np.nan)
    linear_states_compiled(
        np.ascontiguousarray(disc.Phi), np.ascontiguousarray(disc.Gamma_minus),
        np.ascontiguousarray(disc.Gamma_plus), disc.hold == "foh", int(k0),
        np.ascontiguousarray(disc.x_ref), dx, da, out,
    )  # fmt: skip
    return out

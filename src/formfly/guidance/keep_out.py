"""Keep-out half-spaces: collision avoidance between deputies, linearized for the convex program.

A deputy i must keep |r_i(t) − r_j(t)| ≥ d from every other deputy j and |r_i(t)| ≥ d_c from
the chief (the RM origin) at every instant. The set is not convex; sequential convex
programming for swarms (Morgan, Chung & Hadaegh, "Model predictive control of swarms of
spacecraft using sequential convex programming", JGCD 37(6), 2014; Augugliaro, Schoellig &
D'Andrea, IROS 2012) replaces it, at node k, by the half-space through the previous iterate

    n̂ᵀ (r_i,k − r_j,k) ≥ d,   n̂ = (r̄_i,k − r_j,k) / |r̄_i,k − r_j,k|,

with r̄_i the previous iterate of deputy i and r_j the other's current trajectory. The
half-space lies inside the keep-out's complement (|r_i − r_j| ≥ n̂ᵀ(r_i − r_j) ≥ d), so any
trajectory that satisfies it is safe at the node; iterating moves n̂ with the trajectory.

The program is condensed (only thrusts are variables), so node k's position is an affine map
of the thrusts, r_k = r̄_k + Ψ_k (x₀ − x̄_k₀) + S_k (a − ā), from the discretization
(:func:`node_position_maps`); each half-space becomes one dense row M a + h ≥ 0 of the program
(:attr:`formfly.guidance.program.ProgramData.keep_out`). Only nodes within
(1 + :data:`WATCH_FRACTION`) keep-out distances of another body in the previous iterate get a
row: the rest are free, and a later iterate that comes closer there gets rows there.

Nodes alone do not bound the motion between them: :func:`min_separation` checks trajectories on
a fine grid, between nodes by the cubic Hermite interpolant of the node states (exact to
Δt⁴/384 max|r⁗|, under a micrometre here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from formfly.guidance.discretize import Discretization

Array = NDArray[np.float64]

#: A node gets a half-space when the previous iterate passes within this fraction of the
#: keep-out distance beyond it (the near-active nodes): each half-space is a dense row of the
#: condensed program, so the rows are kept few; a node the next iterate enters anyway gets one
#: then (:func:`formfly.guidance.formation.joint_plan` re-solves).
WATCH_FRACTION = 0.25
#: The chief, as the "other" of a half-space.
CHIEF = -1


@dataclass(frozen=True)
class KeepOut:
    """Half-spaces n̂ᵀ r_k ≥ b on one deputy's node positions (RM, m).

    Attributes
    ----------
    nodes : (K,) int array
        The node k of each half-space.
    normals : (K, 3) array
        Unit normals n̂.
    bounds : (K,) array
        b, m: the other body's n̂ᵀ r_j,k plus the distance to keep.
    others : (K,) int array
        Which body each half-space keeps away from: a deputy's index, or :data:`CHIEF`.
    soft : bool
        Whether the program may enter them at a price (:data:`~formfly.guidance.program.
        KEEP_OUT_PENALTY`, an exact penalty) rather than have no answer: the closed loop's
        re-plans, whose start may already lie inside the margin.
    """

    nodes: NDArray[np.int64]
    normals: Array
    bounds: Array
    others: NDArray[np.int64]
    soft: bool = False

    def __len__(self) -> int:
        return len(self.nodes)

    def margin(self, r: Array) -> Array:
        """n̂ᵀ r_k − b of node positions r (N + 1, 3), per half-space (≥ 0: kept)."""
        return np.einsum("ij,ij->i", self.normals, r[self.nodes]) - self.bounds


def half_spaces(
    own: Array,
    others: list[Array | None],
    distance: float,
    chief_distance: float,
    k_from: int,
    watch: float = WATCH_FRACTION,
    memory: dict[int, Array] | None = None,
    extra: dict[int, float] | None = None,
    soft: bool = False,
) -> KeepOut:
    """The keep-out half-spaces of one deputy about its previous iterate.

    Parameters
    ----------
    own : (N + 1, 3) array
        This deputy's previous iterate (node positions, RM, m).
    others : list of (N + 1, 3) arrays or None
        The other deputies' current node positions, by index (None: this deputy itself, or a
        deputy with no plan).
    distance, chief_distance : float
        Least distance to keep from another deputy and from the chief, m (0: none).
    k_from : int
        First node constrained (the nodes before are flown or fixed).
    watch : float
        Nodes closer than (1 + ``watch``) times the distance in the previous iterate get one.
    memory : dict, optional
        Per other body, nodes that get a half-space whatever the previous iterate (bool
        arrays): those near-active in an earlier iterate. Without them an iterate pushed away
        loses its half-spaces and the next one falls back onto the other body (iterates
        alternate).
    extra : dict, optional
        Per other body, distance to add, m (a pair found too close between nodes).
    """
    own = np.asarray(own, dtype=float)
    nodes, normals, bounds, who = [], [], [], []
    k = np.arange(own.shape[0])
    for j, r, d in bodies(own, others, distance, chief_distance):
        d = d + (extra or {}).get(j, 0.0)
        sep = own - r
        dist = np.linalg.norm(sep, axis=1)  # (NaN on nodes a trajectory does not cover)
        with np.errstate(invalid="ignore"):
            near = dist < (1.0 + watch) * d
        if memory is not None and j in memory:
            near |= memory[j]
        near &= k >= k_from
        if not near.any():
            continue
        n = _unit_separations(sep, dist)
        nodes.append(k[near])
        normals.append(n[near])
        bounds.append(np.einsum("ij,ij->i", n[near], r[near]) + d)
        who.append(np.full(int(near.sum()), j))
    if not nodes:
        return KeepOut(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0),
                       np.zeros(0, np.int64), soft)  # fmt: skip
    return KeepOut(
        np.concatenate(nodes), np.concatenate(normals), np.concatenate(bounds),
        np.concatenate(who), soft,
    )  # fmt: skip


def near_nodes(
    own: Array, others: list[Array | None], distance: float, chief_distance: float,
    watch: float = WATCH_FRACTION,
) -> dict[int, Array]:  # fmt: skip
    """Per other body (deputy index or :data:`CHIEF`), the nodes where ``own`` passes within
    (1 + ``watch``) times the distance to keep (bool arrays): what ``memory`` records."""
    out = {}
    for j, r, d in bodies(own, others, distance, chief_distance):
        with np.errstate(invalid="ignore"):
            out[j] = np.linalg.norm(own - r, axis=1) < (1.0 + watch) * d
    return out


def bodies(
    own: Array, others: list[Array | None], distance: float, chief_distance: float
) -> list[tuple[int, Array, float]]:
    """The bodies one deputy keeps from, (index or :data:`CHIEF`, node positions, distance):
    the other deputies with a trajectory, and the chief at the RM origin; those with a
    distance of 0 (not enforced) left out."""
    out = [(j, np.asarray(r, float), distance) for j, r in enumerate(others) if r is not None]
    out.append((CHIEF, np.zeros_like(own), chief_distance))
    return [(j, r, d) for j, r, d in out if d > 0.0]


def _unit_separations(sep: Array, dist: Array) -> Array:
    """Unit separations; where two iterates coincide (no direction), the nearest node's, or
    the radial axis if none has one."""
    scale = max(float(np.nanmax(dist, initial=0.0)), 1.0)
    with np.errstate(invalid="ignore"):
        ok = dist > 1e-9 * scale
    if not ok.any():
        return np.tile([1.0, 0.0, 0.0], (len(sep), 1))
    idx = np.arange(len(sep))
    good = idx[ok]
    nearest = good[np.clip(np.searchsorted(good, idx), 0, len(good) - 1)]
    use = np.where(ok, idx, nearest)
    return sep[use] / dist[use][:, None]


def node_position_maps(disc: Discretization, nodes: Array) -> tuple[Array, Array]:
    """Node positions as affine maps of the thrusts and the start: (S, Ψ), with
    r_k = r̄_k + Ψ_k (x₀ − x̄_k₀) + S_k (a − ā).

    The forward recursion of the discrete model, Ψ_{k+1} = Φ_k Ψ_k, S_{k+1} = Φ_k S_k + Γ⁻_k e_k
    (+ Γ⁺_k e_{k+1}, ``foh``), from the discretization's first live node k₀ (Ψ = I, S = 0).

    Returns
    -------
    S : (len(nodes), 3, 3 n) array
    Psi : (len(nodes), 3, 6) array
    """
    nodes = np.asarray(nodes, dtype=np.int64)
    n_u = disc.a_ref.shape[0]
    k0 = disc.k_start
    S_out = np.zeros((len(nodes), 3, 3 * n_u))
    Psi_out = np.zeros((len(nodes), 3, 6))
    if len(nodes) == 0:
        return S_out, Psi_out
    wanted: dict[int, list[int]] = {}
    for i, k in enumerate(nodes.tolist()):
        wanted.setdefault(k, []).append(i)
    foh = disc.hold == "foh"
    S = np.zeros((6, 3 * n_u))
    Psi = np.eye(6)
    for i in wanted.get(k0, []):
        Psi_out[i] = Psi[:3]
    for k in range(k0, int(nodes.max())):
        c = 3 * (k + 1)  # columns that can be non-zero before this step
        S[:, :c] = disc.Phi[k] @ S[:, :c]
        S[:, 3 * k : 3 * k + 3] += disc.Gamma_minus[k]
        if foh:
            S[:, 3 * k + 3 : 3 * k + 6] += disc.Gamma_plus[k]
        Psi = disc.Phi[k] @ Psi
        for i in wanted.get(k + 1, []):
            S_out[i], Psi_out[i] = S[:3], Psi[:3]
    return S_out, Psi_out


def program_rows(disc: Discretization, x0: Array, keep: KeepOut) -> tuple[Array, Array]:
    """The half-spaces as rows of the program, M a + h ≥ 0 (m), on this linearization."""
    S, Psi = node_position_maps(disc, keep.nodes)
    a_ref = np.array(disc.a_ref, dtype=float)
    a_ref[: disc.k_start] = 0.0
    k0 = disc.k_start
    dx0 = np.asarray(x0, dtype=float) - disc.x_ref[k0]
    M = np.einsum("ij,ijc->ic", keep.normals, S)
    r0 = disc.x_ref[keep.nodes, :3] + Psi @ dx0 - S @ a_ref.ravel()
    h = np.einsum("ij,ij->i", keep.normals, r0) - keep.bounds
    return M, h


def hermite_positions(t: Array, x: Array, t_fine: Array) -> Array:
    """Positions at ``t_fine`` from node states x (N + 1, 6) at node times t: the cubic Hermite
    interpolant of position and velocity on each interval."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    idx = np.clip(np.searchsorted(t, t_fine, side="right") - 1, 0, len(t) - 2)
    h = t[idx + 1] - t[idx]
    s = ((t_fine - t[idx]) / h)[:, None]
    h = h[:, None]
    p0, v0, p1, v1 = x[idx, :3], x[idx, 3:6], x[idx + 1, :3], x[idx + 1, 3:6]
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1


def fine_times(t: Array, step: float) -> Array:
    """The node times and every ``step`` between them (the plant's grid)."""
    t = np.asarray(t, float)
    per = max(1, round((t[1] - t[0]) / step))
    s = np.arange(per) / per
    inner = (t[:-1, None] + (t[1:] - t[:-1])[:, None] * s[None, :]).ravel()
    return np.r_[inner, t[-1]]


def separations(positions: list[Array]) -> tuple[Array, Array]:
    """Pairwise and chief distances of positions (each (m, 3), the same times).

    Returns
    -------
    pair : (D, D, m) array
        |r_i − r_j| (inf on the diagonal).
    chief : (D, m) array
        |r_i|.
    """
    P = np.stack(positions)
    pair = np.linalg.norm(P[:, None] - P[None, :], axis=-1)
    D = len(positions)
    pair[np.arange(D), np.arange(D)] = np.inf
    return pair, np.linalg.norm(P, axis=-1)

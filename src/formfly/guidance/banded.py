"""A primal-dual interior-point solver for the plan's cone program that exploits its band.

The fuel program of :mod:`formfly.guidance.program` couples each node only with its
neighbours (the thrust cone |ã_k| ≤ σ̃_k, the wu2010 pair cone of nodes k−1 and k, the exact
cones, the initial-attitude cone), plus six dense equations: the condensed terminal map. After
eliminating the slacks, the Newton system of an interior-point method is

    [H  Cᵀ] [Δx]   [r₁]        H = Gᵀ W⁻² G   (W: the Nesterov–Todd scaling of every cone)
    [C  0 ] [Δy] = [r₂],       C: the 6 equations,

and H, in a node-major order of the variables, is *banded*: half-bandwidth 7 for wu2010 (two
nodes of 4 variables). A banded Cholesky factor costs O(n b²) and the six dense rows enter
through a 6 × 6 Schur complement, so one iteration is O(n) — about a hundred thousand flops at
N = 200, where a general sparse solver (Clarabel, QOCO) factors the whole KKT matrix with
its cone blocks. The order is found once per sparsity pattern (reverse Cuthill–McKee), so the
solver serves any program whose H is banded, and declines (``solver_error``: the next solver
of the list answers) any other.

Method: the infeasible-start Mehrotra predictor–corrector of CVXOPT's ``coneqp``
(Vandenberghe 2010, "The CVXOPT linear and quadratic cone program solvers", §7–8) for the
linear objective, with NT scaling recomputed from (s, z) at every iteration, and its
initial point (two least-squares solves with W = I, shifted into the cone); a proximal
primal regularization (:data:`REGULARIZATION`) and iterative refinement keep the normal
equations' factor accurate near the optimum. It has no homogeneous embedding: it says
``infeasible`` only on a Farkas certificate of its dual iterates (:data:`TOL_INFEASIBLE`);
a program it cannot solve otherwise (no interior, or an infeasible one whose dual does not
run off along a certificate) stalls and ends as ``user_limit``, and the caller's next solver
(Clarabel) answers. Every answer is also checked by
:func:`formfly.guidance.program.constraints_hold`, as every solver's is. docs/solver.md has
the measurements.

Limitations: standard form with zero, nonnegative and second-order cones only; no exponential
or semidefinite cones; the dense rows must be equations (at most :data:`MAX_DENSE_ROWS`).
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Half-bandwidth above which a program is not this solver's (the next solver answers).
MAX_BANDWIDTH = 48
#: Most equations the Schur complement takes: the six terminal ones and up to 512 keep-out
#: rows of a formation (measured at N = 200: 53 keep-out rows cost 20 ms a solve here, where
#: Clarabel's sparse factorization of the same program took 0.75 s; 270 rows, 0.12 s).
MAX_DENSE_ROWS = 6 + 512
MAX_ITERATIONS = 60
#: Stopping tolerances, in the program's units (the same as Clarabel's settings there).
TOL_FEAS = 1e-7
TOL_GAP_ABS = 1e-7
TOL_GAP_REL = 1e-7
#: The dual residual a solve stops at: TOL_FEAS, or this fraction of the relative gap when
#: that is looser (a re-plan's, ``tol_gap_rel``). The dual residual r_d bounds nothing the
#: plan flies (the constraints are the primal's, held to TOL_FEAS whatever the gap); it only
#: widens the duality bound on the fuel, by r_dᵀx, so a solve that stops at a gap of 1e-4
#: of the objective need not hold it to 1e-7. Measured on the 72 programs of the paper loop
#: and of the loop with J2 and relative GPS (gap 1e-4): 627 → 555 iterations, the fuel at
#: most 3.9e-5 above the optimum either way (fraction 1: 544, 4.3e-5; 0.01: 586).
DUAL_GAP_FRACTION = 0.1
#: Steps below this fraction, this many times in a row, end the solve (``user_limit``): a
#: program on the edge of feasibility (every node at full thrust) has no interior, and an
#: infeasible-start method without the homogeneous embedding creeps there; Clarabel's
#: embedding does not, and is the next solver.
STALL_STEP = 0.1
STALL_ITERATIONS = 8
#: Fraction of the step to the cone's boundary taken.
STEP_FRACTION = 0.99
#: Primal regularization ρ (program units, of order one): the Newton system solved is that
#: of a proximal step, (H + ρI) Δx + Cᵀ Δy = …, its first block ρΔx + CᵀΔy + GᵀΔz = b_x.
#: H is nearly singular along every burning node's magnitude (the fuel optimum is flat
#: there) while the barrier spreads its other eigenvalues to 1e10: without ρ the Cholesky
#: factor loses those directions near the optimum. The step's error in the dual residual is
#: ρ |Δx|, which vanishes as the iterates converge (Friedlander & Orban 2012). Measured on
#: random node-chained programs: 30 of 30 solved with 1e-6, 28 with 1e-7, 20 with 1e-8.
REGULARIZATION = 1e-6
#: The Schur complement's Gram product Vᵀ V is a loop up to this many equations, BLAS beyond
#: (:func:`_gram`).
SCHUR_LOOP_ROWS = 32
#: Iterative-refinement steps per Newton solve, at most.
REFINEMENT_STEPS = 2
#: ... while the unreduced residual is above this fraction of the feasibility tolerance (so
#: the direction's error cannot hold the residuals above it).
REFINE_BELOW = 0.1
#: ... once μ is below this fraction of the first iteration's (before, the unreduced
#: residual of a direction is ~1e-13 of its right-hand side: measured on the paper's programs,
#: it reaches the refinement's threshold only below 1e-5).
REFINE_BELOW_MU = 1e-3
#: A dual iterate (y, z) with |Cᵀy + Gᵀz| ≤ this · |beqᵀy + hᵀz|, beqᵀy + hᵀz < 0, z in the
#: cone, certifies primal infeasibility (Farkas; Clarabel's default relative tolerance).
TOL_INFEASIBLE = 1e-8
#: A solve keeps its first iterate (after the start) whose gap sᵀz is below this fraction of
#: the objective, for the next re-plan to start from (:class:`WarmStart`): well centred, and
#: near enough to the optimum that a re-plan's changed numbers leave it close. (A last
#: iterate is no start: its slacks and multipliers sit on the cones' boundaries, where the
#: next steps are blocked.) Measured on 71 successive re-plans of four Monte Carlo runs, at
#: the loop's gap 1e-4: 13.8 iterations from the cold start, 8.2 from the kept one (each
#: re-plan started from the last warm-started one's), none failed; 8.2–9.5 for kept gaps
#: from 1e-3 to 1e-1.
WARM_KEEP_GAP = 1e-2
#: ... and its slacks and multipliers, mapped onto the next program, are pushed at least this
#: far inside their cones (program units; where a re-plan's changed cones left them out).
WARM_INTERIOR = 1e-3

_CODES = {0: "optimal", 1: "user_limit", 2: "solver_error", 3: "infeasible"}


# -- the cone arithmetic (linear rows first, then second-order cones) -------------------------


@njit(cache=True, error_model="numpy")
def _nt_scaling(s, z, nlin, off, w, wbar, eta):
    """Nesterov–Todd scaling at (s, z): w (linear rows) = √(s/z); per cone c, η_c and w̄."""
    for i in range(nlin):
        w[i] = math.sqrt(s[i] / z[i])
    for c in range(len(off) - 1):
        a, b = off[c], off[c + 1]
        ss = s[a] * s[a]
        zz = z[a] * z[a]
        for i in range(a + 1, b):
            ss -= s[i] * s[i]
            zz -= z[i] * z[i]
        ss, zz = math.sqrt(max(ss, 1e-300)), math.sqrt(max(zz, 1e-300))
        dot = 0.0
        for i in range(a, b):
            dot += (s[i] / ss) * (z[i] / zz)
        gamma = math.sqrt(max((1.0 + dot) / 2.0, 1e-300))
        wbar[a] = (s[a] / ss + z[a] / zz) / (2.0 * gamma)
        for i in range(a + 1, b):
            wbar[i] = (s[i] / ss - z[i] / zz) / (2.0 * gamma)
        eta[c] = math.sqrt(ss / zz)


@njit(cache=True, error_model="numpy")
def _scale(v, out, nlin, off, w, wbar, eta, inverse):
    """out = W v (inverse: W⁻¹ v); W = η W̄, W̄ = [[w̄₀, w̄₁ᵀ], [w̄₁, I + w̄₁w̄₁ᵀ/(1 + w̄₀)]]."""
    if inverse:  # (the branch outside the loops: numba does not unswitch them)
        for i in range(nlin):
            out[i] = v[i] / w[i]
    else:
        for i in range(nlin):
            out[i] = v[i] * w[i]
    for c in range(len(off) - 1):
        a, b = off[c], off[c + 1]
        sign = -1.0 if inverse else 1.0
        dot = 0.0
        for i in range(a + 1, b):
            dot += wbar[i] * v[i]
        f = eta[c] if not inverse else 1.0 / eta[c]
        out[a] = f * (wbar[a] * v[a] + sign * dot)
        k = sign * v[a] + dot / (1.0 + wbar[a])
        for i in range(a + 1, b):
            out[i] = f * (v[i] + k * wbar[i])


@njit(cache=True, error_model="numpy")
def _circ(u, v, out, nlin, off):
    """out = u ∘ v, the Jordan product of each cone."""
    for i in range(nlin):
        out[i] = u[i] * v[i]
    for c in range(len(off) - 1):
        a, b = off[c], off[c + 1]
        dot = 0.0
        for i in range(a, b):
            dot += u[i] * v[i]
        for i in range(a + 1, b):
            out[i] = u[a] * v[i] + v[a] * u[i]
        out[a] = dot


@njit(cache=True, error_model="numpy")
def _arrow_solve(lam, v, out, nlin, off):
    """out = λ \\ v: the u with λ ∘ u = v."""
    for i in range(nlin):
        out[i] = v[i] / lam[i]
    for c in range(len(off) - 1):
        a, b = off[c], off[c + 1]
        det = lam[a] * lam[a]
        dot = 0.0
        for i in range(a + 1, b):
            det -= lam[i] * lam[i]
            dot += lam[i] * v[i]
        u0 = (lam[a] * v[a] - dot) / det
        for i in range(a + 1, b):
            out[i] = (v[i] - u0 * lam[i]) / lam[a]
        out[a] = u0


@njit(cache=True, error_model="numpy")
def _max_step(x, dx, nlin, off):
    """The largest α with x + α dx in the cone (inf: the whole ray)."""
    alpha = math.inf
    for i in range(nlin):
        if dx[i] < 0.0:
            alpha = min(alpha, -x[i] / dx[i])
    for c in range(len(off) - 1):
        p, q = off[c], off[c + 1]
        a = dx[p] * dx[p]
        b = x[p] * dx[p]
        cc = x[p] * x[p]
        for i in range(p + 1, q):
            a -= dx[i] * dx[i]
            b -= x[i] * dx[i]
            cc -= x[i] * x[i]
        cc = max(cc, 0.0)
        disc = b * b - a * cc
        if a < 0.0 or (b < 0.0 and disc >= 0.0):
            root = math.sqrt(max(disc, 0.0)) - b
            if root > 0.0:
                alpha = min(alpha, cc / root)
        if dx[p] < 0.0:
            alpha = min(alpha, -x[p] / dx[p])
    return alpha


@njit(cache=True, error_model="numpy")
def _push_inside(x, nlin, off, margin):
    """Each linear row at least ``margin``, each cone's x₀ at least |x₁| + ``margin``: a
    warm start's point inside the cone, changed only where it was not."""
    for i in range(nlin):
        x[i] = max(x[i], margin)
    for c in range(len(off) - 1):
        a, b = off[c], off[c + 1]
        r = 0.0
        for i in range(a + 1, b):
            r += x[i] * x[i]
        x[a] = max(x[a], math.sqrt(r) + margin)


@njit(cache=True, error_model="numpy")
def _shift_into_cone(x, nlin, off):
    """x + (1 + α) e when x is not inside the cone by α (CVXOPT's start)."""
    worst = -math.inf
    for i in range(nlin):
        worst = max(worst, -x[i])
    for c in range(len(off) - 1):
        a, b = off[c], off[c + 1]
        r = 0.0
        for i in range(a + 1, b):
            r += x[i] * x[i]
        worst = max(worst, math.sqrt(r) - x[a])
    if worst >= -1e-8:
        for i in range(nlin):
            x[i] += 1.0 + worst
        for c in range(len(off) - 1):
            x[off[c]] += 1.0 + worst


# -- the banded Newton system -----------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _pattern(Gp, Gi, nlin, off, bw):
    """Where each product of H = Gᵀ W⁻² G lands, from G's pattern alone (rows in solving
    order, columns already in band order). The band is stored flat: band[j, d] = H[j + d, j]
    at j (bw + 1) + d.

    Per linear row (from ``lin_start``), the pairs (r ≤ p) of its entries (``lin_p``,
    ``lin_r``) and the flat index ``lin_idx`` their product Gx_p Gx_r adds to. Per cone c,
    its ``count[c]`` distinct variables (sorted) and the block A_c stored by variable at
    ``astart[c]`` (``a_pos[p]``: where entry p goes); its pairs (a ≥ b) at ``pstart[c]``,
    their flat indices ``pidx``. Returned in that order (a tuple numba passes on)."""
    nsoc = len(off) - 1
    width = bw + 1
    lin_start = np.zeros(nlin + 1, dtype=np.int64)
    for i in range(nlin):
        k = Gp[i + 1] - Gp[i]
        lin_start[i + 1] = lin_start[i] + k * (k + 1) // 2
    lin_idx = np.empty(lin_start[-1], dtype=np.int64)
    lin_p = np.empty(lin_start[-1], dtype=np.int64)
    lin_r = np.empty(lin_start[-1], dtype=np.int64)
    for i in range(nlin):
        t = lin_start[i]
        for p in range(Gp[i], Gp[i + 1]):
            for r in range(Gp[i], p + 1):
                hi, lo = max(Gi[p], Gi[r]), min(Gi[p], Gi[r])
                lin_idx[t], lin_p[t], lin_r[t] = lo * width + (hi - lo), p, r
                t += 1
    vstart = np.zeros(nsoc + 1, dtype=np.int64)
    for c in range(nsoc):
        vstart[c + 1] = vstart[c] + (Gp[off[c + 1]] - Gp[off[c]])  # (an upper bound)
    cols = np.empty(vstart[-1], dtype=np.int64)
    count = np.zeros(nsoc, dtype=np.int64)
    for c in range(nsoc):  # the cone's distinct variables, sorted (insertion)
        base, k = vstart[c], 0
        for p in range(Gp[off[c]], Gp[off[c + 1]]):
            col, seen = Gi[p], False
            for t in range(k):
                if cols[base + t] == col:
                    seen = True
                    break
            if not seen:
                t = k
                while t > 0 and cols[base + t - 1] > col:
                    cols[base + t] = cols[base + t - 1]
                    t -= 1
                cols[base + t] = col
                k += 1
        count[c] = k
    astart = np.zeros(nsoc + 1, dtype=np.int64)
    pstart = np.zeros(nsoc + 1, dtype=np.int64)
    for c in range(nsoc):
        astart[c + 1] = astart[c] + (off[c + 1] - off[c]) * count[c]
        pstart[c + 1] = pstart[c] + count[c] * (count[c] + 1) // 2
    a_pos = np.full(len(Gi), -1, dtype=np.int64)
    pidx = np.empty(pstart[-1], dtype=np.int64)
    for c in range(nsoc):
        nl, base, d = count[c], vstart[c], off[c + 1] - off[c]
        for i in range(off[c], off[c + 1]):
            for p in range(Gp[i], Gp[i + 1]):
                for t in range(nl):
                    if cols[base + t] == Gi[p]:
                        a_pos[p] = astart[c] + t * d + (i - off[c])
                        break
        t = pstart[c]
        for a in range(nl):
            for b in range(a + 1):
                pa, pb = cols[base + a], cols[base + b]
                pidx[t] = pb * width + (pa - pb)
                t += 1
    return lin_start, lin_idx, lin_p, lin_r, count, astart, a_pos, pstart, pidx


@njit(cache=True, error_model="numpy")
def _values(Gx, off, pattern, lin_val, ablk, kval):
    """The numbers of one solve the assembly reuses at every iteration: each linear pair's
    Gx_p Gx_r, each cone's block A_c and the constant K_c = A_cᵀ J A_c (J = diag(−1, 1, …,
    1)) of its pairs: H's share of cone c is η_c⁻² (2 u uᵀ + K_c), u = A_cᵀ ŵ, ŵ = J w̄
    (W⁻² = η⁻²(2ŵŵᵀ − J))."""
    lin_p, lin_r, count, astart, a_pos, pstart = (pattern[2], pattern[3], pattern[4],
                                                  pattern[5], pattern[6], pattern[7])  # fmt: skip
    for t in range(len(lin_val)):
        lin_val[t] = Gx[lin_p[t]] * Gx[lin_r[t]]
    ablk[:] = 0.0
    for p in range(len(Gx)):
        if a_pos[p] >= 0:
            ablk[a_pos[p]] += Gx[p]
    for c in range(len(off) - 1):
        nl, d, ab, t = count[c], off[c + 1] - off[c], astart[c], pstart[c]
        for a in range(nl):
            for b in range(a + 1):
                acc = -ablk[ab + a * d] * ablk[ab + b * d]
                for i in range(1, d):
                    acc += ablk[ab + a * d + i] * ablk[ab + b * d + i]
                kval[t] = acc
                t += 1


@njit(cache=True, error_model="numpy")
def _assemble(flat, nlin, w, off, wbar, eta, pattern, lin_val, ablk, kval, u):
    """The band of H = Gᵀ W⁻² G, flat (:func:`_pattern`)."""
    lin_start, lin_idx, count = pattern[0], pattern[1], pattern[4]
    astart, pstart, pidx = pattern[5], pattern[7], pattern[8]
    flat[:] = 0.0
    for i in range(nlin):
        f = 1.0 / (w[i] * w[i])
        for t in range(lin_start[i], lin_start[i + 1]):
            flat[lin_idx[t]] += f * lin_val[t]
    for c in range(len(off) - 1):
        nl, lo, d, ab = count[c], off[c], off[c + 1] - off[c], astart[c]
        e2 = 1.0 / (eta[c] * eta[c])
        for a in range(nl):
            acc = wbar[lo] * ablk[ab + a * d]
            for i in range(1, d):
                acc -= wbar[lo + i] * ablk[ab + a * d + i]
            u[a] = acc
        t = pstart[c]
        for a in range(nl):
            ua = 2.0 * e2 * u[a]
            for b in range(a + 1):
                flat[pidx[t]] += ua * u[b] + e2 * kval[t]
                t += 1


@njit(cache=True, error_model="numpy")
def _cholesky(band):
    """In-place banded Cholesky H = L Lᵀ (band[j, d] = L[j + d, j], band[j, 0] = 1/L[j, j]),
    right-looking. A pivot lost to rounding (the normal equations near the optimum) is
    replaced by a huge one, which fixes that direction (the remedy of LP interior-point
    codes); False if H is not positive definite."""
    n, bw = band.shape[0], band.shape[1] - 1
    big = max(1.0, np.max(band[:, 0]))
    for j in range(n):
        p = band[j, 0]
        if not p > 1e-30 * big:
            if p < -1e-8 * big or p != p:
                return False
            p = 1e64
        d = 1.0 / math.sqrt(p)
        band[j, 0] = d  # (the reciprocal: the solves multiply)
        top = min(bw, n - 1 - j)
        for i in range(1, top + 1):
            band[j, i] *= d
        for i in range(1, top + 1):
            lij = band[j, i]
            for k in range(i, top + 1):
                band[j + i, k - i] -= lij * band[j, k]
    return True


@njit(cache=True, error_model="numpy")
def _forward(L, v):
    """v ← L⁻¹ v (column-oriented)."""
    n, bw = L.shape[0], L.shape[1] - 1
    for j in range(n):
        vj = v[j] * L[j, 0]
        v[j] = vj
        for d in range(1, min(bw, n - 1 - j) + 1):
            v[j + d] -= L[j, d] * vj


@njit(cache=True, error_model="numpy")
def _backward(L, v):
    """v ← L⁻ᵀ v."""
    n, bw = L.shape[0], L.shape[1] - 1
    for i in range(n - 1, -1, -1):
        s = v[i]
        for d in range(1, min(bw, n - 1 - i) + 1):
            s -= L[i, d] * v[i + d]
        v[i] = s * L[i, 0]


@njit(cache=True, error_model="numpy")
def _dot(a, b):
    """aᵀb as a plain loop. (numba's np.dot calls BLAS, and OpenBLAS splits a dot product
    of more than 10 000 entries, the cone rows from N ≈ 800 on, across its threads: on a
    loaded machine each of the iteration's products then waited for them.)"""
    acc = 0.0
    for i in range(len(a)):
        acc += a[i] * b[i]
    return acc


@njit(cache=True, error_model="numpy")
def _gram(V, S):
    """The lower triangle of S = Vᵀ V, V (n, meq). A loop of O(n meq²) while meq is at most
    :data:`SCHUR_LOOP_ROWS`; BLAS beyond, where a formation's keep-out rows make it a real
    matrix product. (OpenBLAS splits Vᵀ V across its threads once n meq² is large: with the
    six terminal rows, from N ≈ 500 on; measured on the paper's first plan at N = 1000,
    2 cores shared with other work: 80–430 ms of CPU a solve with the BLAS product, 23 ms
    with the loop, the same iterations.)"""
    n, meq = V.shape
    if meq > SCHUR_LOOP_ROWS:
        S[:, :] = V.T @ V
        return
    for a in range(meq):
        for b in range(a + 1):
            S[a, b] = 0.0
    for j in range(n):
        for a in range(meq):
            va = V[j, a]
            for b in range(a + 1):
                S[a, b] += va * V[j, b]


@njit(cache=True, error_model="numpy")
def _schur(L, C, V, S):
    """V = L⁻¹ Cᵀ (n, meq), S = Vᵀ V = C H⁻¹ Cᵀ, S overwritten by its Cholesky factor
    (lower triangle). False: the equations are (numerically) dependent."""
    n, bw = L.shape[0], L.shape[1] - 1
    meq = C.shape[0]
    V[:, :] = C.T
    for j in range(n):
        for r in range(meq):
            V[j, r] *= L[j, 0]
        for d in range(1, min(bw, n - 1 - j) + 1):
            f = L[j, d]
            for r in range(meq):
                V[j + d, r] -= f * V[j, r]
    _gram(V, S)
    for j in range(meq):
        s = S[j, j]
        for k in range(j):
            s -= S[j, k] * S[j, k]
        if not s > 0.0:
            return False
        S[j, j] = math.sqrt(s)
        for i in range(j + 1, meq):
            t = S[i, j]
            for k in range(j):
                t -= S[i, k] * S[j, k]
            S[i, j] = t / S[j, j]
    return True


@njit(cache=True, error_model="numpy")
def _w2(v, out, nlin, off, w, wbar, eta, inverse):
    """out = W² v (inverse: W⁻² v) in one pass: W̄² = 2w̄w̄ᵀ − J, W̄⁻² = 2ŵŵᵀ − J."""
    if inverse:
        for i in range(nlin):
            out[i] = v[i] / (w[i] * w[i])
    else:
        for i in range(nlin):
            out[i] = v[i] * w[i] * w[i]
    sign = -1.0 if inverse else 1.0
    for c in range(len(off) - 1):
        a, b = off[c], off[c + 1]
        f = 1.0 / (eta[c] * eta[c]) if inverse else eta[c] * eta[c]
        dot = wbar[a] * v[a]
        for i in range(a + 1, b):
            dot += sign * wbar[i] * v[i]
        out[a] = f * (2.0 * wbar[a] * dot - v[a])
        for i in range(a + 1, b):
            out[i] = f * (2.0 * sign * wbar[i] * dot + v[i])


@njit(cache=True, error_model="numpy")
def _gx(Gp, Gi, Gx, x, out):
    """out = G x."""
    for i in range(len(Gp) - 1):
        acc = 0.0
        for p in range(Gp[i], Gp[i + 1]):
            acc += Gx[p] * x[Gi[p]]
        out[i] = acc


@njit(cache=True, error_model="numpy")
def _kkt_once(L, V, S, G, nlin, off, w, wbar, eta, bx, by, bz, dx, dy, dz, t, f):
    """Solve Cᵀ Δy + Gᵀ Δz = bx, C Δx = by, G Δx − W² Δz = bz into (dx, dy, dz), C through
    V = L⁻¹Cᵀ and the Schur factor S (:func:`_schur`); t (rows) and f (variables) are
    scratch."""
    Gp, Gi, Gx, Tp, Ti, Tx = G
    n, m, meq = len(bx), len(bz), len(by)
    _w2(bz, t, nlin, off, w, wbar, eta, True)
    _gx(Tp, Ti, Tx, t, f)
    for j in range(n):
        f[j] += bx[j]  # bx + Gᵀ W⁻² bz
    _forward(L, f)
    for r in range(meq):
        dy[r] = -by[r]
    for j in range(n):  # dy = Vᵀ f − by
        fj = f[j]
        for r in range(meq):
            dy[r] += V[j, r] * fj
    for i in range(meq):  # S⁻¹ by its factor
        acc = dy[i]
        for k in range(i):
            acc -= S[i, k] * dy[k]
        dy[i] = acc / S[i, i]
    for i in range(meq - 1, -1, -1):
        acc = dy[i]
        for k in range(i + 1, meq):
            acc -= S[k, i] * dy[k]
        dy[i] = acc / S[i, i]
    for j in range(n):  # dx = f − V dy
        acc = f[j]
        for r in range(meq):
            acc -= V[j, r] * dy[r]
        dx[j] = acc
    _backward(L, dx)
    _gx(Gp, Gi, Gx, dx, t)
    for i in range(m):
        t[i] -= bz[i]
    _w2(t, dz, nlin, off, w, wbar, eta, True)


@njit(cache=True, error_model="numpy")
def _kkt_solve(L, C, V, S, G, nlin, off, w, wbar, eta, bx, by, bz, dx, dy, dz, tol_x, tol_z,
               refine, work):  # fmt: skip
    """:func:`_kkt_once`, refined on the unreduced system while its residual is above
    tol_x (the first block, the dual's) or tol_z (the others, the primal's): the normal
    equations lose digits as W spreads near the optimum, and a direction's error is left in
    the residual it was to remove. At most ``refine`` steps (0: none checked). ``work``:
    scratch (rows, variables, then the residual and the correction)."""
    Gp, Gi, Gx, Tp, Ti, Tx = G
    t, f, ex, ey, ez, gdx, cx, cy, cz = work
    n, m, meq = len(bx), len(bz), len(by)
    _kkt_once(L, V, S, G, nlin, off, w, wbar, eta, bx, by, bz, dx, dy, dz, t, f)
    for _ in range(refine):
        _gx(Tp, Ti, Tx, dz, ex)
        for j in range(n):
            cty = 0.0
            for r in range(meq):
                cty += C[r, j] * dy[r]
            ex[j] = bx[j] - cty - ex[j] - REGULARIZATION * dx[j]
        err_z = 0.0
        for r in range(meq):
            acc = by[r]
            for j in range(n):
                acc -= C[r, j] * dx[j]
            ey[r] = acc
            err_z = max(err_z, abs(acc))
        _w2(dz, ez, nlin, off, w, wbar, eta, False)
        _gx(Gp, Gi, Gx, dx, gdx)
        err_x = 0.0
        for i in range(m):
            ez[i] += bz[i] - gdx[i]
            err_z = max(err_z, abs(ez[i]))
        for j in range(n):
            err_x = max(err_x, abs(ex[j]))
        if err_x <= tol_x and err_z <= tol_z:
            break
        _kkt_once(L, V, S, G, nlin, off, w, wbar, eta, ex, ey, ez, cx, cy, cz, t, f)
        for j in range(n):
            dx[j] += cx[j]
        for r in range(meq):
            dy[r] += cy[r]
        for i in range(m):
            dz[i] += cz[i]


@njit(cache=True, error_model="numpy")
def _factor(band, C, V, S, nlin, off, w, wbar, eta, pattern, lin_val, ablk, kval, u):
    _assemble(band.reshape(-1), nlin, w, off, wbar, eta, pattern, lin_val, ablk, kval, u)
    band[:, 0] += REGULARIZATION
    if not _cholesky(band):
        return False
    return _schur(band, C, V, S)


@njit(cache=True, error_model="numpy")
def _max_abs(v):
    out = 0.0
    for i in range(len(v)):
        out = max(out, abs(v[i]))
    return out


@njit(cache=True, error_model="numpy")
def _ipm(G, pattern, h, C, beq, q, nlin, off, bw, max_iter, tol_feas, tol_abs, tol_rel, x_out,
         warm, keep):  # fmt: skip
    """The predictor–corrector loop on min qᵀx s.t. C x = beq, G x + s = h, s ∈ K; the
    last iterate in x_out. Returns (code, iterations); code 0 optimal, 1 no convergence,
    2 numerical failure, 3 infeasible (a Farkas certificate). Its memory is allocated once,
    here: the iterations allocate nothing. (Only integers come back: boxing a returned
    array calls into Python, where a Ctrl-C's KeyboardInterrupt would be lost inside
    numba.)

    ``warm`` = (use, x, s, z, y, μ₀): start there (s and z pushed inside the cones,
    :data:`WARM_INTERIOR`), not from the least-squares point, with μ₀ the first iteration's
    μ of the solve it came from (the refinement's threshold). ``keep`` = (x, s, z, y, info):
    the first iterate after the start with sᵀz ≤ :data:`WARM_KEEP_GAP` of the objective is
    copied there, info[0] its μ₀ and info[1] 1 once kept."""
    Gp, Gi, Gx, Tp, Ti, Tx = G
    n, m, meq = len(q), len(h), C.shape[0]
    nsoc = len(off) - 1
    degree = nlin + nsoc
    count = pattern[4]
    lin_val = np.empty(len(pattern[1]))
    ablk, kval = np.empty(pattern[5][-1]), np.empty(pattern[7][-1])
    u = np.empty(max(1, np.max(count)) if nsoc else 1)
    _values(Gx, off, pattern, lin_val, ablk, kval)
    band = np.zeros((n, bw + 1))
    V = np.zeros((n, meq))
    S = np.zeros((meq, meq))
    work = (np.empty(m), np.empty(n), np.empty(n), np.empty(meq), np.empty(m), np.empty(m),
            np.empty(n), np.empty(meq), np.empty(m))  # fmt: skip
    x, y, z, s = np.zeros(n), np.zeros(meq), np.zeros(m), np.zeros(m)
    dx, dy, dz, dsv = np.empty(n), np.empty(meq), np.empty(m), np.empty(m)
    bx, by, bz = np.zeros(n), np.zeros(meq), np.zeros(m)
    lam, ds, tmp, tmp2 = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    rx, ry, rz = np.empty(n), np.empty(meq), np.empty(m)
    # the start: least squares with W = I (w = 1, w̄ = e, η = 1), shifted into the cone
    w = np.ones(nlin)
    wbar = np.zeros(m)
    for c in range(nsoc):
        wbar[off[c]] = 1.0
    eta = np.ones(nsoc)
    scale_b = max(1.0, _max_abs(h), _max_abs(beq) if meq else 1.0)
    # (the dual residual absolute: program units are of order one, and a residual scaled by
    # a large penalty in q would let the optimum slip by xᵀ r_x)
    tol_x, tol_z = REFINE_BELOW * tol_feas, REFINE_BELOW * tol_feas * scale_b
    tol_dual = max(tol_feas, DUAL_GAP_FRACTION * tol_rel)  # (DUAL_GAP_FRACTION)
    use, xw, sw, zw, yw, mu0w = warm
    if not use and not _factor(band, C, V, S, nlin, off, w, wbar, eta, pattern, lin_val,
                               ablk, kval, u):  # fmt: skip
        return 2, 0
    if use:
        x[:] = xw
        s[:] = sw
        z[:] = zw
        y[:] = yw
        _push_inside(s, nlin, off, WARM_INTERIOR)
        _push_inside(z, nlin, off, WARM_INTERIOR)
    else:
        _kkt_solve(band, C, V, S, G, nlin, off, w, wbar, eta, bx, beq, h, x, y, s, tol_x,
                   tol_z, REFINEMENT_STEPS, work)  # fmt: skip
        s *= -1.0  # (Δz = G x − h)
        for j in range(n):
            bx[j] = -q[j]
        _kkt_solve(band, C, V, S, G, nlin, off, w, wbar, eta, bx, by, bz, dx, y, z, tol_x,
                   tol_z, REFINEMENT_STEPS, work)  # fmt: skip
        _shift_into_cone(s, nlin, off)
        _shift_into_cone(z, nlin, off)
    x_keep, s_keep, z_keep, y_keep, info = keep
    info[1] = 0.0
    stalled = 0
    mu0 = 1.0
    for it in range(max_iter):
        _gx(Tp, Ti, Tx, z, rx)
        for j in range(n):
            cty = 0.0
            for r in range(meq):
                cty += C[r, j] * y[r]
            rx[j] += q[j] + cty
        for r in range(meq):
            acc = -beq[r]
            for j in range(n):
                acc += C[r, j] * x[j]
            ry[r] = acc
        _gx(Gp, Gi, Gx, x, rz)
        for i in range(m):
            rz[i] += s[i] - h[i]
        gap = _dot(s, z)
        pcost = _dot(q, x)
        dcost = -_dot(beq, y) - _dot(h, z)
        pres = max(_max_abs(ry), _max_abs(rz)) / scale_b
        dres = _max_abs(rx)
        # the gap both as sᵀz and as the costs' difference (which also carries the
        # residuals: a dual residual scaled by a large |q| alone would pass a wrong x)
        size = max(1.0, min(abs(pcost), abs(dcost)))
        cost_gap = abs(pcost - dcost)
        gap_ok = (gap <= tol_abs or gap <= tol_rel * size) and (
            cost_gap <= tol_abs or cost_gap <= tol_rel * size
        )
        if it == 0:
            mu0 = mu0w if use else gap / degree
        elif info[1] == 0.0 and gap <= WARM_KEEP_GAP * size:
            x_keep[:] = x
            s_keep[:] = s
            z_keep[:] = z
            y_keep[:] = y
            info[0], info[1] = mu0, 1.0
        if pres <= tol_feas and dres <= tol_dual and gap_ok:
            x_out[:] = x
            return 0, it
        farkas = _dot(beq, y) + _dot(h, z)
        if farkas < 0.0:
            worst = 0.0  # |Cᵀy + Gᵀz| = |rx − q|
            for j in range(n):
                worst = max(worst, abs(rx[j] - q[j]))
            if worst <= -TOL_INFEASIBLE * farkas:
                return 3, it
        mu = gap / degree
        # (the normal equations' error grows as μ falls: none to check while μ is large)
        refine = REFINEMENT_STEPS if mu < REFINE_BELOW_MU * mu0 else 0
        _nt_scaling(s, z, nlin, off, w, wbar, eta)
        if not _factor(band, C, V, S, nlin, off, w, wbar, eta, pattern, lin_val, ablk, kval, u):
            return 2, it
        _scale(z, lam, nlin, off, w, wbar, eta, False)  # λ = W z
        # predictor: d_s = −λ∘λ, so bz = −r_z + s and Δs = −s − W² Δz (not refined: it only
        # sets σ and the second-order term)
        for j in range(n):
            bx[j] = -rx[j]
        for r in range(meq):
            by[r] = -ry[r]
        for i in range(m):
            bz[i] = s[i] - rz[i]
        _kkt_solve(band, C, V, S, G, nlin, off, w, wbar, eta, bx, by, bz, dx, dy, dz,
                   tol_x, tol_z, 0, work)  # fmt: skip
        _w2(dz, tmp2, nlin, off, w, wbar, eta, False)
        for i in range(m):
            dsv[i] = -s[i] - tmp2[i]
        alpha = min(1.0, _max_step(s, dsv, nlin, off), _max_step(z, dz, nlin, off))
        sigma = (1.0 - alpha) ** 3
        # corrector: d_s = −λ∘λ − (W⁻¹Δs_a)∘(WΔz_a) + σμe
        _scale(dz, tmp, nlin, off, w, wbar, eta, False)  # W Δz_a
        _scale(dsv, tmp2, nlin, off, w, wbar, eta, True)  # W⁻¹ Δs_a
        _circ(tmp2, tmp, ds, nlin, off)
        _circ(lam, lam, tmp, nlin, off)
        for i in range(m):
            ds[i] = -(ds[i] + tmp[i])
        for i in range(nlin):
            ds[i] += sigma * mu
        for c in range(nsoc):
            ds[off[c]] += sigma * mu
        _arrow_solve(lam, ds, tmp, nlin, off)  # λ \ d_s
        _scale(tmp, tmp2, nlin, off, w, wbar, eta, False)  # W (λ \ d_s)
        for i in range(m):
            bz[i] = -rz[i] - tmp2[i]
        _kkt_solve(band, C, V, S, G, nlin, off, w, wbar, eta, bx, by, bz, dx, dy, dz,
                   tol_x, tol_z, refine, work)  # fmt: skip
        _w2(dz, tmp, nlin, off, w, wbar, eta, False)
        for i in range(m):
            dsv[i] = tmp2[i] - tmp[i]  # Δs = W (λ \ d_s) − W² Δz
        alpha = min(1.0, STEP_FRACTION * min(_max_step(s, dsv, nlin, off),
                                             _max_step(z, dz, nlin, off)))  # fmt: skip
        stalled = stalled + 1 if alpha < STALL_STEP else 0
        if not alpha > 1e-10 or stalled >= STALL_ITERATIONS:
            return 1, it
        for j in range(n):
            x[j] += alpha * dx[j]
        for r in range(meq):
            y[r] += alpha * dy[r]
        for i in range(m):
            z[i] += alpha * dz[i]
            s[i] += alpha * dsv[i]
    return 1, max_iter


# -- the order of the variables and the program's structure ----------------------------------


class _Structure:
    """What one sparsity pattern fixes, found once: the variables' order (reverse
    Cuthill–McKee on the cones' incidence), the presolved rows, and index maps that take the
    numbers of a solve (A's CSC data, b, q) straight to the solver's arrays, so a re-solve of
    the same pattern builds no sparse matrix."""

    def __init__(self, A: sp.csc_array, live: NDArray[np.bool_], zero: int, nonneg: int,
                 dims: NDArray[np.int64], position: NDArray[np.int64],
                 bw: int) -> None:  # fmt: skip
        m, n = A.shape
        self.bw, self.position, self.zero = bw, position, zero
        rows, self.nlin, self.dims = _presolve(m - zero, live[zero:], nonneg, dims)
        self.rows = (rows + zero).astype(np.int64)  # (rows of b)
        self.off = (self.nlin + np.r_[0, np.cumsum(self.dims)]).astype(np.int64)
        nnz = A.nnz
        self.Gp, self.Tp = np.empty(len(rows) + 1, np.int64), np.empty(n + 1, np.int64)
        self.Gi, self.g_entry = np.empty(nnz, np.int64), np.empty(nnz, np.int64)
        self.Ti, self.t_entry = np.empty(nnz, np.int64), np.empty(nnz, np.int64)
        c_row, c_col, c_entry = (np.empty(nnz, np.int64) for _ in range(3))
        nc = _index_maps(A.indptr.astype(np.int64), A.indices.astype(np.int64), m, zero,
                         self.rows, position, self.Gp, self.Gi, self.g_entry, self.Tp,
                         self.Ti, self.t_entry, c_row, c_col, c_entry)  # fmt: skip
        ng = self.Gp[-1]
        self.Gi, self.g_entry = self.Gi[:ng], self.g_entry[:ng]
        self.Ti, self.t_entry = self.Ti[:ng], self.t_entry[:ng]
        self.c_row, self.c_col, self.c_entry = c_row[:nc], c_col[:nc], c_entry[:nc]
        self.pattern = _pattern(self.Gp, self.Gi, self.nlin, self.off, bw)


@njit(cache=True, error_model="numpy")
def _index_maps(Ap, Ai, m, zero, rows, position, Gp, Gi, g_entry, Tp, Ti, t_entry,
                c_row, c_col, c_entry):  # fmt: skip
    """From A's CSC pattern: G (the cone rows ``rows``, in that order; columns in band
    positions, entries in A's column order) as CSR with each entry's index in A's data;
    Gᵀ the same way (rows ascending within a column); the equations' entries. Returns the
    equations' entry count."""
    n = len(Ap) - 1
    rowpos = np.full(m, -1, dtype=np.int64)
    for k in range(len(rows)):
        rowpos[rows[k]] = k
    Gp[:] = 0
    Tp[:] = 0
    nc = 0
    for j in range(n):
        for p in range(Ap[j], Ap[j + 1]):
            k = rowpos[Ai[p]]
            if k >= 0:
                Gp[k + 1] += 1
                Tp[position[j] + 1] += 1
            elif Ai[p] < zero:
                c_row[nc], c_col[nc], c_entry[nc] = Ai[p], position[j], p
                nc += 1
    for k in range(len(rows)):
        Gp[k + 1] += Gp[k]
    for j in range(n):
        Tp[j + 1] += Tp[j]
    fill = Gp[:-1].copy()
    for j in range(n):
        for p in range(Ap[j], Ap[j + 1]):
            k = rowpos[Ai[p]]
            if k >= 0:
                Gi[fill[k]], g_entry[fill[k]] = position[j], p
                fill[k] += 1
    tfill = Tp[:-1].copy()
    for k in range(len(rows)):  # (rows ascending within each column of Gᵀ)
        for t in range(Gp[k], Gp[k + 1]):
            c = Gi[t]
            Ti[tfill[c]], t_entry[tfill[c]] = k, g_entry[t]
            tfill[c] += 1
    return nc


#: Structures by pattern, the most recent last. Each shrinking-horizon re-plan is a new
#: pattern, and a structure costs about 2.5 kB per node: the cache holds at most
#: :data:`_MAX_STRUCTURES` of them and at most :data:`_MAX_STRUCTURE_BYTES` in all.
_STRUCTURES: dict[tuple, tuple[_Structure | None, int, tuple]] = {}
_MAX_STRUCTURES = 64
_MAX_STRUCTURE_BYTES = 64 * 2**20


def _structure_bytes(st: _Structure | None) -> int:
    if st is None:
        return 0
    arrays = [v for v in vars(st).values() if isinstance(v, np.ndarray)]
    return sum(a.nbytes for a in arrays) + sum(a.nbytes for a in st.pattern)


def _structure(A: sp.csc_array, b: Array, zero: int, nonneg: int, dims: NDArray[np.int64]):
    """The :class:`_Structure` of A's pattern (None: H is not banded within
    :data:`MAX_BANDWIDTH`)."""
    # a cone row is live if it has a nonzero coefficient or a nonzero b (the presolve)
    live = np.zeros(A.shape[0], dtype=bool)
    live[A.indices[A.data != 0]] = True
    live |= b != 0
    # the key: the sizes, the live rows and a sample of the pattern; a hit is then checked
    # against the whole pattern it was built for (cheaper than hashing the pattern each solve)
    digest = hashlib.blake2b(digest_size=20)
    for part in (live, dims, A.indptr, A.indices[:: max(1, A.nnz // 64)]):
        digest.update(np.ascontiguousarray(part).view(np.uint8))
    key = (A.shape, A.nnz, zero, nonneg, len(dims), digest.digest())
    if key in _STRUCTURES:
        structure, size, pattern = _STRUCTURES[key]
        if np.array_equal(pattern[0], A.indptr) and np.array_equal(pattern[1], A.indices):
            del _STRUCTURES[key]
            _STRUCTURES[key] = (structure, size, pattern)  # (now the most recent)
            return structure
    found = _ordering(A, zero, nonneg, dims)
    structure = None if found is None else _Structure(A, live, zero, nonneg, dims, *found)
    pattern = (A.indptr.copy(), A.indices.copy())
    size = _structure_bytes(structure) + pattern[0].nbytes + pattern[1].nbytes
    while _STRUCTURES and (
        len(_STRUCTURES) >= _MAX_STRUCTURES
        or sum(v[1] for v in _STRUCTURES.values()) + size > _MAX_STRUCTURE_BYTES
    ):
        _STRUCTURES.pop(next(iter(_STRUCTURES)))
    _STRUCTURES[key] = (structure, size, pattern)
    return structure


def _ordering(A: sp.csc_array, zero: int, nlin: int, dims: NDArray[np.int64]):
    """(position of each variable, half-bandwidth) for A's cone rows, or None."""
    m, n = A.shape
    group = np.full(m, -1, dtype=np.int64)  # the equations are no group: the Schur part
    group[zero : zero + nlin] = np.arange(nlin)
    group[zero + nlin :] = nlin + np.repeat(np.arange(len(dims)), dims)
    position = np.empty(n, dtype=np.int64)
    bw = _cuthill_mckee(A.indptr.astype(np.int64), A.indices.astype(np.int64), group,
                        nlin + len(dims), position)  # fmt: skip
    if bw > MAX_BANDWIDTH:
        return None
    return position, int(bw)


@njit(cache=True, error_model="numpy")
def _cuthill_mckee(Ap, Ai, group, ngroups, position):
    """Reverse Cuthill–McKee on the graph whose nodes are the variables and whose edges join
    two variables of one group (a linear row, or a cone); ``position`` gets each variable's
    place. Returns the half-bandwidth of the normal matrix in that order. (The algorithm of
    SciPy's ``reverse_cuthill_mckee``: components in order of their lowest-degree variable,
    breadth first, each node's new neighbours by increasing degree; here without building
    the variables' adjacency matrix.)"""
    n = len(Ap) - 1
    # the variables of each group (columns ascending, repeats dropped)
    gcount = np.zeros(ngroups + 1, dtype=np.int64)
    last = np.full(ngroups, -1, dtype=np.int64)
    for j in range(n):
        for p in range(Ap[j], Ap[j + 1]):
            g = group[Ai[p]]
            if g >= 0 and last[g] != j:
                last[g] = j
                gcount[g + 1] += 1
    gstart = np.cumsum(gcount)
    gvars = np.empty(gstart[-1], dtype=np.int64)
    fill = gstart[:-1].copy()
    last[:] = -1
    for j in range(n):
        for p in range(Ap[j], Ap[j + 1]):
            g = group[Ai[p]]
            if g >= 0 and last[g] != j:
                last[g] = j
                gvars[fill[g]] = j
                fill[g] += 1
    # the groups of each variable
    vcount = np.zeros(n + 1, dtype=np.int64)
    for t in range(len(gvars)):
        vcount[gvars[t] + 1] += 1
    vstart = np.cumsum(vcount)
    vgroups = np.empty(vstart[-1], dtype=np.int64)
    vfill = vstart[:-1].copy()
    for g in range(ngroups):
        for t in range(gstart[g], gstart[g + 1]):
            v = gvars[t]
            vgroups[vfill[v]] = g
            vfill[v] += 1
    # degree: distinct neighbours, itself included (the pattern's row count)
    mark = np.full(n, -1, dtype=np.int64)
    degree = np.zeros(n, dtype=np.int64)
    for v in range(n):
        mark[v] = v
        d = 1
        for t in range(vstart[v], vstart[v + 1]):
            g = vgroups[t]
            for r in range(gstart[g], gstart[g + 1]):
                u = gvars[r]
                if mark[u] != v:
                    mark[u] = v
                    d += 1
        degree[v] = d
    by_degree = np.argsort(degree, kind="mergesort")
    order = np.empty(n, dtype=np.int64)
    visited = np.zeros(n, dtype=np.bool_)
    head = tail = 0
    for start in by_degree:
        if visited[start]:
            continue
        visited[start] = True
        order[tail] = start
        tail += 1
        while head < tail:
            v = order[head]
            head += 1
            first = tail
            for t in range(vstart[v], vstart[v + 1]):
                g = vgroups[t]
                for r in range(gstart[g], gstart[g + 1]):
                    u = gvars[r]
                    if not visited[u]:
                        visited[u] = True
                        # insert by degree among this node's new neighbours (stable)
                        k = tail
                        while k > first and degree[order[k - 1]] > degree[u]:
                            order[k] = order[k - 1]
                            k -= 1
                        order[k] = u
                        tail += 1
    for k in range(n):
        position[order[n - 1 - k]] = k
    bw = 0
    for g in range(ngroups):
        lo, hi = n, -1
        for r in range(gstart[g], gstart[g + 1]):
            lo = min(lo, position[gvars[r]])
            hi = max(hi, position[gvars[r]])
        if hi >= 0:
            bw = max(bw, hi - lo)
    return bw


@dataclass
class Iterate:
    """A primal–dual point of a program in standard form, in the program's own coordinates:
    x its variables; s and z one entry per row of A (the equations' entries unused); y one
    per equation; and ``mu0``, the first iteration's μ of the solve it comes from."""

    x: Array
    s: Array
    z: Array
    y: Array
    mu0: float


@dataclass
class WarmStart:
    """What a solve starts from and leaves for the next (:func:`solve_banded`).

    ``start``: an :class:`Iterate` of *this* program to start from (None: the cold start);
    the caller maps a previous program's onto it
    (:meth:`formfly.guidance.program.ConicProgram.carry_over`). ``kept``: set by the solve,
    its iterate at :data:`WARM_KEEP_GAP` (None if it kept none); ``warm``: whether the
    answer came from ``start`` (a warm start that does not end optimal or infeasible is
    solved again from the cold start)."""

    start: Iterate | None = None
    kept: Iterate | None = None
    warm: bool = False


def solve_banded(
    A: sp.sparray,
    b: Array,
    q: Array,
    zero: int,
    nonneg: int,
    soc_dims: tuple[int, ...],
    tol_gap_rel: float | None = None,
    warm_start: WarmStart | None = None,
) -> tuple[str, Array | None, float]:
    """Solve min qᵀx s.t. b − A x ∈ {0}^zero × R₊^nonneg × SOC(d₁) × …, the standard form
    :data:`formfly.guidance.program.CONIC_SOLVERS` hands its solvers.

    Parameters
    ----------
    A : (m, n) sparse array
        Constraint matrix, its rows in cone order (equations first). CSC is taken as it is
        (a CSC ``A`` of a pattern met before costs no set-up).
    b : (m,) array
    q : (n,) array
        Linear objective.
    zero, nonneg : int
        Number of equations and of nonnegative rows.
    soc_dims : tuple of int
        Sizes of the second-order cones that follow.
    tol_gap_rel : float, optional
        Relative duality gap at which it stops (default :data:`TOL_GAP_REL`). The gap
        bounds how far the objective is above the optimum; the primal feasibility
        tolerance (:data:`TOL_FEAS`, the constraints) does not change with it, the dual
        residual's follows it (:data:`DUAL_GAP_FRACTION`).
    warm_start : WarmStart, optional
        Start from ``warm_start.start``, and keep this solve's iterate in
        ``warm_start.kept`` for the next.

    Returns
    -------
    status : str
        In CVXPY's words. ``optimal``; ``infeasible`` (a Farkas certificate);
        ``user_limit`` (no convergence: a stall or :data:`MAX_ITERATIONS`); or
        ``solver_error``: the program is not of its kind (more than :data:`MAX_DENSE_ROWS`
        equations, or H not banded within :data:`MAX_BANDWIDTH`), or the factorization
        failed.
    x : (n,) array or None
        The solution when optimal.
    seconds : float
        Wall time of the call.
    """
    t0 = time.perf_counter()
    if zero > MAX_DENSE_ROWS:
        return "solver_error", None, time.perf_counter() - t0
    A = sp.csc_array(A)
    if not A.has_canonical_format:  # (summed in a copy: the caller's matrix stays as it was)
        A = A.copy()
        A.sum_duplicates()
    b = np.asarray(b, dtype=float)
    st = _structure(A, b, int(zero), int(nonneg), np.asarray(soc_dims, dtype=np.int64))
    if st is None:
        return "solver_error", None, time.perf_counter() - t0
    data = A.data.astype(float, copy=False)
    C = np.zeros((zero, A.shape[1]))
    C[st.c_row, st.c_col] = data[st.c_entry]
    qp = np.empty(len(q))
    qp[st.position] = q
    n, m = len(q), len(st.rows)
    x = np.empty(n)
    keep = (np.empty(n), np.empty(m), np.empty(m), np.empty(zero), np.zeros(2))
    cold = (False, keep[0], keep[1], keep[2], keep[3], 1.0)
    start = cold
    if warm_start is not None and warm_start.start is not None:
        it = warm_start.start  # (into the solver's order: variables by band, presolved rows)
        xw = np.empty(n)
        xw[st.position] = it.x
        start = (True, xw, it.s[st.rows], it.z[st.rows], np.array(it.y, float), it.mu0)
    args = (
        (st.Gp, st.Gi, data[st.g_entry], st.Tp, st.Ti, data[st.t_entry]), st.pattern,
        b[st.rows], C,
        b[:zero], qp, st.nlin, st.off, st.bw, MAX_ITERATIONS, TOL_FEAS, TOL_GAP_ABS,
        TOL_GAP_REL if tol_gap_rel is None else float(tol_gap_rel), x,
    )  # fmt: skip
    code, _ = _ipm(*args, start, keep)
    if start[0] and code not in (0, 3):  # (a warm start that failed: the cold one)
        start = cold
        code, _ = _ipm(*args, start, keep)
    if warm_start is not None:
        warm_start.warm = bool(start[0])
        warm_start.kept = None
        if keep[4][1] == 1.0:
            s_kept, z_kept = np.zeros(A.shape[0]), np.zeros(A.shape[0])
            s_kept[st.rows], z_kept[st.rows] = keep[1], keep[2]
            warm_start.kept = Iterate(keep[0][st.position], s_kept, z_kept, keep[3].copy(),
                                      float(keep[4][0]))  # fmt: skip
    status = _CODES[int(code)]
    return status, (x[st.position] if code == 0 else None), time.perf_counter() - t0


def _presolve(m: int, live: NDArray[np.bool_], nlin: int, dims: NDArray[np.int64]):
    """The rows in solving order: the linear rows, then the first row of every second-order
    cone whose other rows are all zero (|0| ≤ t is t ≥ 0: a linear row; the program's nodes
    without an initial-attitude cone), then the other cones. ``live``: the rows with a
    nonzero coefficient or right-hand side; ``m`` the cone rows' count. (rows, linear
    count, dims)."""
    if len(dims) == 0:
        return np.arange(m), nlin, dims
    first = nlin + np.r_[0, np.cumsum(dims)[:-1]]
    trivial = np.add.reduceat(live[nlin:].astype(np.int64), first - nlin) == live[first]
    cone = np.repeat(np.arange(len(dims)), dims)
    rows = np.r_[np.arange(nlin), first[trivial], nlin + np.flatnonzero(~trivial[cone])]
    return rows, nlin + int(trivial.sum()), dims[~trivial]

"""Compiled (numba) fixed-step integrators: the loop's hot paths, on plain arrays.

The same arithmetic as the plain-float reference functions they mirror, and tested equal to
them:

* :func:`push_rk4` — :func:`formfly.guidance.discretize.push`: the planned thrust flown
  through the nonlinear relative dynamics (Wu et al. 2010, Eq. 1–4, or with J2), RK4;
* :func:`rk4_coupled_compiled` — :func:`formfly.simulation.rk4_coupled`: the 13-state coupled
  model (Eq. 1–10) of the plant over one attitude step, RK4;
* :func:`discretize_rk4` and :func:`condense_compiled` —
  :func:`formfly.guidance.discretize.discretize` and :func:`~formfly.guidance.discretize.condense`:
  the variational equations of every interval and the terminal map they condense to;
* :func:`rk4_state_stm` — the navigation filter's generic RK4 of the relative state and its
  transition matrix through the model's ``rhs`` and ``jacobian``
  (:class:`formfly.navigation.RelativeNavigationFilter`).

The frame's motion enters as rows of :func:`formfly.geometry.frame_array`,
[R, ω_o, ω̇_o, μ, ω_x, ω̇_x, c2, pole (3)] at every half step (c2 = (3/2) J2 μ R_E², zero for
two-body). Compiled once per machine (``cache=True``: later processes load the machine code).
The compiled functions write their arrays into the caller's and return scalars only: boxing
a returned array calls back into Python, and a Ctrl-C arriving then is lost inside numba.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]


@njit(cache=True)
def _j2(x: float, y: float, z: float, c2: float, kx: float, ky: float, kz: float):
    """J2 acceleration at a point (RM components), pole (kx, ky, kz); c2 = (3/2) J2 μ R_E²."""
    r2 = x * x + y * y + z * z
    zk = x * kx + y * ky + z * kz
    f = -c2 / (r2 * r2 * math.sqrt(r2))
    s = f * (1.0 - 5.0 * zk * zk / r2)
    t = 2.0 * f * zk
    return s * x + t * kx, s * y + t * ky, s * z + t * kz


@njit(cache=True)
def relative_rhs_row(x: Array, ax: float, ay: float, az: float, f: Array, out: Array) -> None:
    """ẋ of the relative dynamics (Eq. 1–4, or with J2) into ``out`` (6,), frame row f (10,).

    r̈ = Δg + a − 2 ω × v − ω̇ × r − ω × (ω × r), ω = [ω_x, 0, ω_o] (RM components).
    """
    R, w, wd, mu, wx, wdx, c2 = f[0], f[1], f[2], f[3], f[4], f[5], f[6]
    rx, ry, rz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    px = R + rx
    g = mu / (px * px + ry * ry + rz * rz) ** 1.5
    gx, gy, gz = mu / (R * R) - g * px, -g * ry, -g * rz
    if c2 != 0.0:
        jx, jy, jz = _j2(px, ry, rz, c2, f[7], f[8], f[9])
        j0x, j0y, j0z = _j2(R, 0.0, 0.0, c2, f[7], f[8], f[9])
        gx, gy, gz = gx + jx - j0x, gy + jy - j0y, gz + jz - j0z
    cx, cy, cz = -w * ry, w * rx - wx * rz, wx * ry
    out[0], out[1], out[2] = vx, vy, vz
    out[3] = ax + gx + 2.0 * w * vy + wd * ry + w * cy
    out[4] = ay + gy - 2.0 * (w * vx - wx * vz) - (wd * rx - wdx * rz) - (w * cx - wx * cz)
    out[5] = az + gz - 2.0 * wx * vy - wdx * ry - wx * cy


@njit(cache=True)
def push_rk4(
    F: Array, x0: Array, a: Array, foh: bool, k_start: int, N: int, m: int, h: float, out: Array
) -> None:
    """Node thrusts a (n_controls, 3) flown from x0 at node k_start, ``m`` RK4 steps of h per
    interval, thrust held (zoh) or interpolated (foh); the node states into ``out``
    (N + 1, 6), rows before k_start left as they are. F: frame rows at every half step
    (2 N m + 1, 10)."""
    x = x0.copy()
    out[k_start] = x
    k1, k2, k3, k4, y = np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    for k in range(k_start, N):
        nxt = k + 1 if foh else k
        # (the thrust's components as scalars: array temporaries here were a third of the time)
        ax, ay, az = a[k, 0], a[k, 1], a[k, 2]
        dx, dy, dz = a[nxt, 0] - ax, a[nxt, 1] - ay, a[nxt, 2] - az
        for j in range(m):
            i = 2 * (k * m + j)
            l0, l1, l2 = j / m, (j + 0.5) / m, (j + 1.0) / m
            relative_rhs_row(x, ax + l0 * dx, ay + l0 * dy, az + l0 * dz, F[i], k1)
            for c in range(6):
                y[c] = x[c] + 0.5 * h * k1[c]
            relative_rhs_row(y, ax + l1 * dx, ay + l1 * dy, az + l1 * dz, F[i + 1], k2)
            for c in range(6):
                y[c] = x[c] + 0.5 * h * k2[c]
            relative_rhs_row(y, ax + l1 * dx, ay + l1 * dy, az + l1 * dz, F[i + 1], k3)
            for c in range(6):
                y[c] = x[c] + h * k3[c]
            relative_rhs_row(y, ax + l2 * dx, ay + l2 * dy, az + l2 * dz, F[i + 2], k4)
            for c in range(6):
                x[c] = x[c] + h / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])
        out[k + 1] = x


@njit(cache=True)
def _coupled_rhs_row(X, u, T, f, mass, J, J_inv, axis_b, a_extra, out):
    """ẋ of the 13-state coupled model (Eq. 1–10) into ``out``: thrust u (N) along the body
    axis ``axis_b`` (unit, body; [−1, 0, 0] nominal), torque T (BF), extra acceleration
    a_extra (RM, m/s²), frame row f."""
    q1, q2, q3, q4 = X[6], X[7], X[8], X[9]
    wx, wy, wz = X[10], X[11], X[12]
    s = q4 * q4 - (q1 * q1 + q2 * q2 + q3 * q3)
    # M(q̄) written out: its rows are the body axes in RM
    m00, m01, m02 = s + 2.0 * q1 * q1, 2.0 * (q1 * q2 + q4 * q3), 2.0 * (q1 * q3 - q4 * q2)
    m10, m11, m12 = 2.0 * (q2 * q1 - q4 * q3), s + 2.0 * q2 * q2, 2.0 * (q2 * q3 + q4 * q1)
    m20, m21, m22 = 2.0 * (q3 * q1 + q4 * q2), 2.0 * (q3 * q2 - q4 * q1), s + 2.0 * q3 * q3
    b0, b1, b2 = axis_b[0] * u / mass, axis_b[1] * u / mass, axis_b[2] * u / mass
    ax = b0 * m00 + b1 * m10 + b2 * m20 + a_extra[0]
    ay = b0 * m01 + b1 * m11 + b2 * m21 + a_extra[1]
    az = b0 * m02 + b1 * m12 + b2 * m22 + a_extra[2]
    relative_rhs_row(X[:6], ax, ay, az, f, out[:6])
    w_o, wx_o = f[1], f[4]
    # ω̃ = ω − M(q̄) [ω_x, 0, ω_o]ᵀ ; q̄̇ = ½ Ξ(q̄) ω̃
    a1 = wx - m02 * w_o - m00 * wx_o
    a2 = wy - m12 * w_o - m10 * wx_o
    a3 = wz - m22 * w_o - m20 * wx_o
    out[6] = 0.5 * (q4 * a1 - q3 * a2 + q2 * a3)
    out[7] = 0.5 * (q3 * a1 + q4 * a2 - q1 * a3)
    out[8] = 0.5 * (-q2 * a1 + q1 * a2 + q4 * a3)
    out[9] = -0.5 * (q1 * a1 + q2 * a2 + q3 * a3)
    # J ω̇ = T − ω × J ω
    hx = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    hy = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    hz = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    bx = T[0] - (wy * hz - wz * hy)
    by = T[1] - (wz * hx - wx * hz)
    bz = T[2] - (wx * hy - wy * hx)
    out[10] = J_inv[0, 0] * bx + J_inv[0, 1] * by + J_inv[0, 2] * bz
    out[11] = J_inv[1, 0] * bx + J_inv[1, 1] * by + J_inv[1, 2] * bz
    out[12] = J_inv[2, 0] * bx + J_inv[2, 1] * by + J_inv[2, 2] * bz


@njit(cache=True)
def _rk4_coupled(X, u, T, F, h, n, mass, J, J_inv, axis_b, a_extra, x):
    """The state after n steps into x (13,); returns the peak body rate."""
    k1, k2, k3, k4, y = np.empty(13), np.empty(13), np.empty(13), np.empty(13), np.empty(13)
    x[:] = X
    w_peak = 0.0
    for i in range(n):
        _coupled_rhs_row(x, u, T, F[2 * i], mass, J, J_inv, axis_b, a_extra, k1)
        for c in range(13):
            y[c] = x[c] + 0.5 * h * k1[c]
        _coupled_rhs_row(y, u, T, F[2 * i + 1], mass, J, J_inv, axis_b, a_extra, k2)
        for c in range(13):
            y[c] = x[c] + 0.5 * h * k2[c]
        _coupled_rhs_row(y, u, T, F[2 * i + 1], mass, J, J_inv, axis_b, a_extra, k3)
        for c in range(13):
            y[c] = x[c] + h * k3[c]
        _coupled_rhs_row(y, u, T, F[2 * i + 2], mass, J, J_inv, axis_b, a_extra, k4)
        for c in range(13):
            x[c] = x[c] + h / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])
        w_peak = max(w_peak, math.sqrt(x[10] ** 2 + x[11] ** 2 + x[12] ** 2))
    norm = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
    for c in range(6, 10):
        x[c] /= norm
    return w_peak


_NOMINAL_AXIS = np.array([-1.0, 0.0, 0.0])
_NO_EXTRA = np.zeros(3)


def rk4_coupled_compiled(
    x: list,
    u: float,
    torque: list,
    rows: Array,
    h: float,
    n: int,
    mass: float,
    J: Array,
    J_inv: Array,
    axis_b: list | None = None,
    a_extra: list | None = None,
) -> tuple[list, float]:
    """:func:`formfly.simulation.rk4_coupled`, compiled: n RK4 steps of h, thrust u (N) and
    torque (BF, N m) held; ``rows`` the (2n + 1, 10) frame rows of the step's half steps.
    Returns the state (13,) and the largest inertial body rate at the step points (rad/s)."""
    X = np.empty(13)
    w_peak = _rk4_coupled(
        np.asarray(x, dtype=float), float(u), np.asarray(torque, dtype=float),
        np.asarray(rows, dtype=float), float(h), int(n), float(mass),
        np.asarray(J, dtype=float), np.asarray(J_inv, dtype=float),
        _NOMINAL_AXIS if axis_b is None else np.asarray(axis_b, dtype=float),
        _NO_EXTRA if a_extra is None else np.asarray(a_extra, dtype=float), X,
    )  # fmt: skip
    return X.tolist(), w_peak


@njit(cache=True)
def relative_jacobian_row(x: Array, f: Array, out: Array) -> None:
    """∂ẋ/∂x of :func:`relative_rhs_row` into ``out`` (6, 6), frame row f (10,); the same as
    :func:`formfly.core.dynamics.relative_jacobian`: A = [[0, I], [∇g − [ω̇×] − [ω×]², −2[ω×]]]."""
    R, w, wd, mu, wx, wdx, c2 = f[0], f[1], f[2], f[3], f[4], f[5], f[6]
    p0, p1, p2 = R + x[0], x[1], x[2]
    rho2 = p0 * p0 + p1 * p1 + p2 * p2
    g = -mu / (rho2 * math.sqrt(rho2))
    out[:, :] = 0.0
    # ∇g = g (I − 3 p pᵀ/ρ²), written into the lower-left block (allocation-free: this runs
    # four times per RK4 step of every interval's variational equations)
    for i in range(3):
        pi = p0 if i == 0 else (p1 if i == 1 else p2)
        for j in range(3):
            pj = p0 if j == 0 else (p1 if j == 1 else p2)
            out[3 + i, j] = g * ((1.0 if i == j else 0.0) - 3.0 * pi * pj / rho2)
    if c2 != 0.0:
        k0, k1, k2 = f[7], f[8], f[9]
        fj = -c2 / rho2**2.5
        zk = p0 * k0 + p1 * k1 + p2 * k2
        s = 1.0 - 5.0 * zk * zk / rho2
        for i in range(3):
            pi = p0 if i == 0 else (p1 if i == 1 else p2)
            ki = k0 if i == 0 else (k1 if i == 1 else k2)
            bracket = s * pi + 2.0 * zk * ki
            for j in range(3):
                pj = p0 if j == 0 else (p1 if j == 1 else p2)
                kj = k0 if j == 0 else (k1 if j == 1 else k2)
                ds = -10.0 * (zk * kj / rho2 - (zk * zk / (rho2 * rho2)) * pj)
                inner = (s if i == j else 0.0) + pi * ds + 2.0 * ki * kj
                inner -= 5.0 * bracket * pj / rho2
                out[3 + i, j] += fj * inner
    # − [ω̇×] − [ω×]², ω = [ω_x, 0, ω_o]; −2[ω×] in the lower-right block
    out[3, 0] += w * w
    out[3, 1] += wd
    out[3, 2] -= w * wx
    out[4, 0] -= wd
    out[4, 1] += w * w + wx * wx
    out[4, 2] += wdx
    out[5, 0] -= wx * w
    out[5, 1] -= wdx
    out[5, 2] += wx * wx
    out[3, 4] = 2.0 * w
    out[4, 3] = -2.0 * w
    out[4, 5] = 2.0 * wx
    out[5, 4] = -2.0 * wx
    for i in range(3):
        out[i, 3 + i] = 1.0


@njit(cache=True)
def _variational(y, u, lam, f, dy, A):
    """The derivative of y = [x (6), Φ (36), Γ⁻ (18), Γ⁺ (18)] (row-major): ẋ = f(x, u),
    Φ̇ = A Φ, Γ̇⁻ = A Γ⁻ + (1 − λ) B, Γ̇⁺ = A Γ⁺ + λ B, B = [0; I], A = ∂f/∂x."""
    relative_rhs_row(y[:6], u[0], u[1], u[2], f, dy[:6])
    relative_jacobian_row(y[:6], f, A)
    # A = [[0, I], [A21, A22]]: the products by rows of blocks, without temporaries
    for base, cols in ((6, 6), (42, 3), (60, 3)):
        for i in range(3):  # top rows: the lower rows of the matrix
            for j in range(cols):
                dy[base + i * cols + j] = y[base + (3 + i) * cols + j]
        for i in range(3, 6):
            for j in range(cols):
                acc = 0.0
                for r in range(6):
                    acc += A[i, r] * y[base + r * cols + j]
                dy[base + i * cols + j] = acc
    for c in range(3):
        dy[42 + (3 + c) * 3 + c] += 1.0 - lam
        dy[60 + (3 + c) * 3 + c] += lam


@njit(cache=True)
def discretize_rk4(
    F: Array, x_ref: Array, a: Array, foh: bool, k_start: int, N: int, m: int, h: float,
    Phi: Array, Gm: Array, Gp: Array,
) -> None:  # fmt: skip
    """:func:`formfly.guidance.discretize.discretize_reference`, compiled: for every interval
    k ≥ k_start the state and the variational equations from x_ref[k] over ``m`` RK4 steps of
    h (thrust a[k] held, or interpolated to a[k + 1] with ``foh``), into Phi (N, 6, 6), Gm and
    Gp (N, 6, 3): Φ_k and the weights of a_k and a_{k+1}. F: frame rows at every half step."""
    n = 78  # x (6), Φ (36), Γ⁻ (18), Γ⁺ (18)
    Y, Z = np.empty(n), np.empty(n)
    K = np.empty((4, n))
    A = np.empty((6, 6))
    u = np.empty(3)
    for k in range(k_start, N):
        nxt = k + 1 if foh else k
        Y[:] = 0.0
        Y[:6] = x_ref[k]
        for c in range(6):
            Y[6 + 7 * c] = 1.0
        for j in range(m):
            i = 2 * (k * m + j)
            for st in range(4):
                lam = (j + (0.0, 0.5, 0.5, 1.0)[st]) / m
                for c in range(3):
                    u[c] = a[k, c] + lam * (a[nxt, c] - a[k, c])
                d = (0.0, 0.5 * h, 0.5 * h, h)[st]
                for c in range(n):
                    Z[c] = Y[c] + d * K[st - 1, c] if st else Y[c]
                _variational(Z, u, lam, F[i + (0, 1, 1, 2)[st]], K[st], A)
            w = h / 6.0
            for c in range(n):
                Y[c] += w * (K[0, c] + 2.0 * K[1, c] + 2.0 * K[2, c] + K[3, c])
        for r in range(6):
            for c in range(6):
                Phi[k, r, c] = Y[6 + 6 * r + c]
            for c in range(3):
                Gm[k, r, c] = Y[42 + 3 * r + c]
                Gp[k, r, c] = Y[60 + 3 * r + c]


@njit(cache=True)
def condense_compiled(
    Phi: Array, Gm: Array, Gp: Array, foh: bool, k_start: int, G: Array, psi: Array
) -> None:
    """:func:`formfly.guidance.discretize.condense`'s recursion, compiled: Ψ_N = I,
    Ψ_k = Ψ_{k+1} Φ_k, G_k += Ψ_{k+1} Γ⁻_k (+ G_{k+1} += Ψ_{k+1} Γ⁺_k with foh), into G
    (n_controls, 6, 3, zeroed by the caller) and psi (6, 6: Ψ at k_start)."""
    psi[:, :] = 0.0
    for c in range(6):
        psi[c, c] = 1.0
    for k in range(Phi.shape[0] - 1, k_start - 1, -1):
        G[k] += psi @ Gm[k]
        if foh:
            G[k + 1] += psi @ Gp[k]
        psi[:, :] = psi @ Phi[k]


@njit(cache=True)
def linear_states_compiled(
    Phi: Array, Gm: Array, Gp: Array, foh: bool, k0: int, x_ref: Array, dx0: Array, da: Array,
    out: Array,
) -> None:  # fmt: skip
    """:func:`formfly.guidance.discretize.linear_states`'s recursion, compiled:
    δx_{k+1} = Φ_k δx_k + Γ⁻_k δa_k (+ Γ⁺_k δa_{k+1}), node states x̄_k + δx_k into out
    (N + 1, 6) from row k0."""
    dx, nx = dx0.copy(), np.empty(6)
    for c in range(6):
        out[k0, c] = x_ref[k0, c] + dx[c]
    for k in range(k0, Phi.shape[0]):
        for r in range(6):
            acc = 0.0
            for c in range(6):
                acc += Phi[k, r, c] * dx[c]
            for c in range(3):
                acc += Gm[k, r, c] * da[k, c]
                if foh:
                    acc += Gp[k, r, c] * da[k + 1, c]
            nx[r] = acc
        dx[:] = nx
        for c in range(6):
            out[k + 1, c] = x_ref[k + 1, c] + dx[c]


@njit(cache=True)
def _state_stm_derivatives(x, phi, a, f, tau, dx, dphi, A):
    """ẋ and φ̇ = A φ; with a thrust bias (tau > 0) x = [r, v, p], the thrust a + |a| p and
    ṗ = −p / tau (a first-order Gauss–Markov bias, the filter's augmented state)."""
    if tau > 0.0:
        a_norm = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
        relative_rhs_row(
            x[:6], a[0] + a_norm * x[6], a[1] + a_norm * x[7], a[2] + a_norm * x[8], f, dx[:6]
        )
        for c in range(3):
            dx[6 + c] = -x[6 + c] / tau
        A[:, :] = 0.0
        relative_jacobian_row(x[:6], f, A[:6, :6])
        for c in range(3):
            A[3 + c, 6 + c] = a_norm
            A[6 + c, 6 + c] = -1.0 / tau
    else:
        relative_rhs_row(x, a[0], a[1], a[2], f, dx)
        relative_jacobian_row(x, f, A)
    dphi[:, :] = A @ phi


def rk4_state_stm(
    x: Array, phi: Array, a: Array, f0: Array, f1: Array, f2: Array, h: float, tau: float = 0.0
) -> tuple[Array, Array]:
    """One RK4 step of h of the relative state x and its transition matrix φ, ẋ = f(x, a),
    φ̇ = A(x) φ, the thrust a (3,) held; frame rows at t, t + h/2, t + h. x is (6,), or (9,)
    with a thrust bias of time constant tau > 0 (s). The navigation filter's prediction
    (:class:`formfly.navigation.RelativeNavigationFilter`). Returns (x, φ) after the step."""
    x_new, phi_new = np.empty_like(x), np.empty_like(phi)
    _rk4_state_stm(x, phi, a, f0, f1, f2, h, tau, x_new, phi_new)
    return x_new, phi_new


@njit(cache=True)
def _rk4_state_stm(x, phi, a, f0, f1, f2, h, tau, x_new, phi_new):
    n = x.shape[0]
    A = np.empty((n, n))
    k1x, k2x, k3x, k4x = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    k1p, k2p, k3p, k4p = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    _state_stm_derivatives(x, phi, a, f0, tau, k1x, k1p, A)
    _state_stm_derivatives(x + 0.5 * h * k1x, phi + 0.5 * h * k1p, a, f1, tau, k2x, k2p, A)
    _state_stm_derivatives(x + 0.5 * h * k2x, phi + 0.5 * h * k2p, a, f1, tau, k3x, k3p, A)
    _state_stm_derivatives(x + h * k3x, phi + h * k3p, a, f2, tau, k4x, k4p, A)
    x_new[:] = x + (h / 6.0) * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    phi_new[:, :] = phi + (h / 6.0) * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)

"""Numerical propagation of the relative and coupled dynamics of a formation.

The right-hand sides of the formation's dynamics model (:class:`~formfly.geometry.Formation`:
two-body, or μ + J2), integrated with SciPy's DOP853 (Hairer's 8th-order Dormand–Prince pair)
at tight tolerances. These are the reference integrations against which plans are checked; the
closed-loop simulation steps the same model with its own fixed-step multi-rate integrator.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from formfly.core.dynamics import coupled_rhs
from formfly.geometry import Formation

Array = NDArray[np.float64]

#: Default tolerances of the reference integrations: relative positions of ~1 km are then
#: accurate to far below a millimetre over several orbits.
RTOL = 1e-12
ATOL = 1e-12


def _integrate(rhs: Callable, x0: Array, t_eval: Array, rtol: float, atol: float) -> Array:
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size < 1:
        raise ValueError("t_eval must be a non-empty 1-D array of times")
    if t_eval.size == 1:
        return np.asarray(x0, dtype=float)[None, :].copy()
    sol = solve_ivp(
        rhs,
        (t_eval[0], t_eval[-1]),
        np.asarray(x0, dtype=float),
        method="DOP853",
        t_eval=t_eval,
        rtol=rtol,
        atol=atol,
    )
    if not sol.success:
        raise RuntimeError(f"integration failed: {sol.message}")
    return sol.y.T


def propagate_relative(
    formation: Formation,
    x0: ArrayLike,
    t_eval: ArrayLike,
    acceleration: Callable[[float, Array], ArrayLike] | None = None,
    rtol: float = RTOL,
    atol: float = ATOL,
) -> Array:
    """Integrate the nonlinear relative dynamics (Wu et al. 2010, Eq. 1–4) in the RM frame.

    Parameters
    ----------
    formation : Formation
        Supplies the chief's geometry.
    x0 : (6,) array_like
        [r; v] at ``t_eval[0]``, m and m/s.
    t_eval : (n,) array_like
        Output times, s, increasing.
    acceleration : callable, optional
        a(t, x) → (3,) thrust acceleration in RM, m/s². Default: none (natural motion).
    rtol, atol : float
        DOP853 tolerances.

    Returns
    -------
    (n, 6) ndarray
    """
    zero = np.zeros(3)

    def rhs(t: float, x: Array) -> Array:
        a = zero if acceleration is None else acceleration(t, x)
        return formation.rhs(t, x, a)

    return _integrate(rhs, x0, t_eval, rtol, atol)


def propagate_coupled(
    formation: Formation,
    mass: float,
    inertia: ArrayLike,
    x0: ArrayLike,
    t_eval: ArrayLike,
    thrust: Callable[[float, Array], float] | None = None,
    torque: Callable[[float, Array], ArrayLike] | None = None,
    rtol: float = RTOL,
    atol: float = ATOL,
) -> Array:
    """Integrate the coupled 13-state model (Wu et al. 2010, Eq. 9–11) with continuous laws.

    Parameters
    ----------
    formation : Formation
    mass : float
        Deputy mass, kg.
    inertia : (3, 3) array_like
        kg m².
    x0 : (13,) array_like
        [r; v; q̄; ω].
    t_eval : (n,) array_like
        Output times, s.
    thrust : callable, optional
        u(t, X) ≥ 0, N, along the body −x axis. Default: no thrust.
    torque : callable, optional
        T(t, X), BF, N m. Default: torque-free.

    Returns
    -------
    (n, 13) ndarray
    """
    mu = formation.mu
    J = np.asarray(inertia, dtype=float)
    J_inv = np.linalg.inv(J)
    zero = np.zeros(3)

    def rhs(t: float, X: Array) -> Array:
        R, w, wd, kwargs = formation.frame_at(t)
        u = 0.0 if thrust is None else thrust(t, X)
        T = zero if torque is None else torque(t, X)
        return coupled_rhs(X, u, T, R, w, wd, mass, J, mu, J_inv, **kwargs)

    return _integrate(rhs, x0, t_eval, rtol, atol)

"""The variable-structure (sliding-mode) attitude tracker (Wu et al. 2010, §3.2, Eq. 47–50;
Crassidis, Vadali & Markley, J. Guid. Control Dyn. 23(3), 2000, 564–572).

    s = (ω − ω_e) + k sgn(δq4) δq
    T = ω × Jω + J { ω̇_e − k sgn(δq4) δq̇ − G Θ(s) },   Θ_i = sat(s_i / ε_i)

so that ṡ = −G Θ: s reaches its boundary layer and, on it, δq decays as exp(−k t / 2).

The closed loop holds the torque for the attitude period T, so it passes ω̇_e as the target's
mean acceleration over the step, (ω_e(t + T) − ω_e(t)) / T
(:meth:`formfly.simulation.FlightSoftware.control`): held for T, the torque then takes ω from
ω_e(t) to ω_e(t + T), where the instantaneous ω̇_e(t), held, overshoots a rate profile that
changes within a step.

formfly keeps attitudes relative to the *rotating* RM frame. The error quaternion δq̄ = q̄ ⊗ q̄_e⁻¹
is the same whichever frame both are referred to, but its kinematics must then use rates
relative to that frame:

    δq̇ = ½ [ Ξᵀ(q̄_e) Ξ(q̄) ω̃ − Ξᵀ(q̄) Ξ(q̄_e) ω̃_e ],   ω̃ = ω − M(q̄) ẑ ω_o,  ω̃_e = ω_e − M(q̄_e) ẑ ω_o.

Options, both off by default as in the paper:

* ``rate_limit``: on s = 0 the body turns at ω_e − k sgn(δq4) δq, which for a large error exceeds
  ω_max (k = 0.06 rad/s per unit δq: 3.4°/s at 90°). With the limit the term k sgn(δq4) δq is
  capped to r = 0.9 ω_max − |ω_e| in norm (and its derivative taken accordingly), so that the
  body stays under ω_max;
* ``torque_max``: each torque component clipped to ±torque_max (N m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.attitude.pointing import TargetState
from formfly.core.attitude import attitude_matrix, cross, xi_matrix

Array = NDArray[np.float64]

#: With ``rate_limit``, the body is kept under this fraction of ω_max.
RATE_LIMIT_FRACTION = 0.9


@dataclass(frozen=True)
class ControlOutput:
    torque: Array  #: N m, body axes
    s: Array  #: sliding variable, rad/s
    error_angle: float  #: rotation angle between body and target, rad
    rate_limited: bool  #: the approach-rate cap was active
    torque_limited: bool  #: a torque component was clipped


def sliding_mode_torque(
    q: ArrayLike,
    w: ArrayLike,
    target: TargetState,
    omega_o: float | ArrayLike,
    inertia: ArrayLike,
    k: float,
    G: ArrayLike,
    epsilon: ArrayLike,
    rate_cap: float | None = None,
    torque_max: float | None = None,
) -> ControlOutput:
    """Torque of the variable-structure controller (Eq. 47–50), frame rotation accounted for.

    Parameters
    ----------
    q : (4,) array_like
        Body attitude relative to RM.
    w : (3,) array_like
        Body inertial rate, body axes, rad/s.
    target : TargetState
        q̄_e, ω_e, ω̇_e (inertial rate of the target, target axes).
    omega_o : float or (3,) array_like
        Inertial rate of the RM frame, rad/s: ω_o about RM z (two-body), or the vector
        [ω_x, 0, ω_o] in RM components (a J2 chief).
    inertia : (3, 3) array_like
    k, G, epsilon
        Gains: k (1/s), G (3×3, rad/s²), boundary layer ε (3,) rad/s.
    rate_cap : float, optional
        Cap on |k sgn(δq4) δq|, rad/s (the ``rate_limit`` option).
    torque_max : float, optional
        Per-axis torque bound, N m.
    """
    q = np.asarray(q, dtype=float)
    w = np.asarray(w, dtype=float)
    J = np.asarray(inertia, dtype=float)
    qe = target.q
    xi_q, xi_e = xi_matrix(q), xi_matrix(qe)
    dq = xi_e.T @ q
    dq4 = float(q @ qe)
    sg = 1.0 if dq4 >= 0.0 else -1.0
    # the RM frame's inertial rate in RM components: [0, 0, ω_o] (two-body) or [ω_x, 0, ω_o]
    w_frame = np.array([0.0, 0.0, omega_o]) if np.ndim(omega_o) == 0 else np.asarray(omega_o)
    w_rel = w - attitude_matrix(q) @ w_frame
    we_rel = target.omega - attitude_matrix(qe) @ w_frame
    dq_dot = 0.5 * (xi_e.T @ xi_q @ w_rel - xi_q.T @ xi_e @ we_rel)
    c = k * sg * dq
    c_dot = k * sg * dq_dot
    rate_limited = False
    if rate_cap is not None:
        norm_c = math.sqrt(float(c @ c))
        if norm_c > rate_cap:
            rate_limited = True
            c_hat = c / norm_c
            c_dot = (rate_cap / norm_c) * (c_dot - c_hat * (c_hat @ c_dot))
            c = c_hat * rate_cap
    s = (w - target.omega) + c
    theta = np.minimum(np.maximum(s / np.asarray(epsilon, dtype=float), -1.0), 1.0)
    torque = cross(w, J @ w) + J @ (target.omega_dot - c_dot - np.asarray(G, dtype=float) @ theta)
    torque_limited = False
    if torque_max is not None:
        clipped = np.minimum(np.maximum(torque, -torque_max), torque_max)
        torque_limited = bool(np.any(clipped != torque))
        torque = clipped
    error_angle = 2.0 * math.atan2(math.sqrt(float(dq @ dq)), abs(dq4))
    return ControlOutput(torque, s, error_angle, rate_limited, torque_limited)


class SlidingModeController:
    """The tracker with its gains and options bound (see :func:`sliding_mode_torque`).

    Parameters
    ----------
    k, G, epsilon
        Gains (scenario ``[attitude]``).
    inertia : (3, 3) array_like
    omega_max : float, optional
        Rate bound ω_max (rad/s); given, the ``rate_limit`` option is on.
    torque_max : float, optional
        Per-axis torque bound, N m.
    """

    def __init__(
        self,
        k: float,
        G: ArrayLike,
        epsilon: ArrayLike,
        inertia: ArrayLike,
        omega_max: float | None = None,
        torque_max: float | None = None,
    ) -> None:
        self.k, self.G, self.epsilon = (
            k,
            np.asarray(G, dtype=float),
            np.asarray(epsilon, dtype=float),
        )
        self.inertia = np.asarray(inertia, dtype=float)
        self.omega_max, self.torque_max = omega_max, torque_max

    def __call__(
        self, q: ArrayLike, w: ArrayLike, target: TargetState, omega_o: float | ArrayLike
    ) -> ControlOutput:
        cap = None
        if self.omega_max is not None:
            w_e = math.sqrt(float(target.omega @ target.omega))
            cap = max(RATE_LIMIT_FRACTION * self.omega_max - w_e, 0.1 * self.omega_max)
        return sliding_mode_torque(
            q, w, target, omega_o, self.inertia, self.k, self.G, self.epsilon, cap, self.torque_max
        )

"""Thrust pointing: from planned thrust directions to a smooth target attitude q̄_e(t), ω_e, ω̇_e.

SPEC §6–7. The thruster fires along body −x, so the target attitude is any attitude whose −x_b
axis lies along the planned thrust direction; the roll about that axis is free and is chosen so
that every slew is the *smallest* rotation from the previous target (rotation about d_prev × d).

Time profile (the lessons of SPEC §7):

* a zero-order-hold thrust jumps direction at a node, which no body of finite rate follows, so
  each turn between two burning nodes is *centred on its node*: node k's direction is held at the
  middle of its interval (``zoh``) or at its node (``foh``) and the body turns smoothly between;
* a burn that starts after a coast is pointed *before* it starts (a keyframe at its start), and
  a burn that ends holds its direction to the end of its interval;
* during a coast the body turns towards the *next* burn at once, at the slew-rate bound (just
  under ω_max; never in less than ``MIN_SLEW_S``), and waits there: a re-plan that moves the
  burn finds the body ready, not in mid-slew;
* between the keys of two burning nodes the target turns at constant rate (at most ω_max Ts per
  Ts, so never faster than the plan allows); a turn from rest — the first, or across a coast —
  follows a cubic smoothstep, so ω_e starts and ends at the frame's rate; ω_e and ω̇_e are the
  exact derivatives of q̄_e(t) within each turn (the RM frame's own rotation at ω_o
  about z included): ω_e = M(q̄_e)(n φ ṡ + ẑ ω_o), ω̇_e = −[ω̃×] ω_e + M(q̄_e)(n φ s̈ + ẑ ω̇_o),
  ω̃ = M(q̄_e) n φ ṡ the target's rate relative to RM.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.core.attitude import attitude_matrix, body_minus_x_axis, quat_product
from formfly.geometry import KeplerOrbit

Array = NDArray[np.float64]

#: Shortest slew from rest, s (several attitude-control periods).
MIN_SLEW_S = 10.0


def align_minus_x(q_prev: ArrayLike, direction: ArrayLike) -> Array:
    """Target attitude with −x_b along ``direction``: the smallest rotation from ``q_prev``.

    Parameters
    ----------
    q_prev : (4,) array_like
        Previous target (BF relative to RM, scalar last).
    direction : (3,) array_like
        Desired thrust direction in RM (any length > 0).

    Returns
    -------
    (4,) ndarray
        q̄_e, on the same hemisphere as ``q_prev`` (q̄_eᵀ q̄_prev ≥ 0).
    """
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    q_prev = np.asarray(q_prev, dtype=float)
    axis, angle = _slew(body_minus_x_axis(q_prev), d)
    return rotated(q_prev, axis, angle)


def rotated(q: Array, axis: Array, angle: float) -> Array:
    """The attitude q̄ turned by ``angle`` about ``axis`` (RM components), as q̄ ⊗ r̄.

    A body turned by the rotation R (about n by φ, in RM) has C_RM←BF' = R C_RM←BF, so
    M' = M Rᵀ = M(q̄) M(r̄) = M(q̄ ⊗ r̄) with r̄ = [n sin(φ/2); cos(φ/2)].
    """
    half = 0.5 * angle
    r = np.r_[axis * math.sin(half), math.cos(half)]
    out = quat_product(q, r)
    return out if out @ q >= 0.0 else -out


def _slew(d_from: Array, d_to: Array) -> tuple[Array, float]:
    """Unit axis and angle of the smallest rotation taking d_from to d_to (RM components)."""
    cross = np.cross(d_from, d_to)
    s = np.linalg.norm(cross)
    angle = math.atan2(s, float(d_from @ d_to))
    if s > 1e-12:
        return cross / s, angle
    if angle < 1.0:  # already aligned
        return np.array([0.0, 0.0, 1.0]), 0.0
    # opposite: any axis perpendicular to d_from
    helper = np.array([1.0, 0.0, 0.0]) if abs(d_from[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    axis = np.cross(d_from, helper)
    return axis / np.linalg.norm(axis), math.pi


@dataclass(frozen=True)
class TargetState:
    """The target at one time: q̄_e (BF relative to RM), ω_e and ω̇_e (inertial, target axes)."""

    q: Array
    omega: Array
    omega_dot: Array
    direction: Array  #: −x axis of the target in RM
    rate_rm: Array  #: the target's rate relative to RM, RM components (for a continuous re-plan)


@dataclass(frozen=True)
class _Segment:
    t_a: float
    t_b: float
    q_a: Array  #: target attitude at t_a
    axis: Array  #: rotation axis in RM
    angle: float  #: total rotation, rad
    linear: bool = False  #: constant rate (between burning nodes) rather than smoothstep
    m0: float = 0.0  #: initial slope of the cubic (0: smoothstep, from rest)


class PointingSchedule:
    """Target attitude along a plan's thrust directions, from a given target state at t_start.

    Parameters
    ----------
    t_nodes : (N + 1,) array_like
        Plan node times, s.
    a_nodes : (n, 3) array_like
        Node thrust accelerations of the plan, RM, m/s².
    hold : {"zoh", "foh"}
    threshold : float
        |a_k| above which node k burns, m/s².
    q_start : (4,) array_like
        Target attitude at ``t_start`` (continuity with what the body is tracking).
    t_start : float
        s; nodes before it are ignored.
    chief : KeplerOrbit
        For the RM frame's rotation rate ω_o(t) and ω̇_o(t).
    slew_rate_max : float, optional
        Peak rate of the target relative to RM, rad/s (normally just under ω_max). A turn that
        its keyframe leaves too little time for is stretched to respect it (the body then
        arrives late), and keyframes it overruns are skipped.
    rate_start : (3,) array_like, optional
        The target's rate relative to RM at ``t_start`` (RM components): a re-planned schedule
        continues the motion already under way instead of restarting from rest (its first turn
        is a cubic Hermite with that initial rate along its axis).
    """

    def __init__(
        self,
        t_nodes: ArrayLike,
        a_nodes: ArrayLike,
        hold: str,
        threshold: float,
        q_start: ArrayLike,
        t_start: float,
        chief: KeplerOrbit,
        slew_rate_max: float | None = None,
        rate_start: ArrayLike | None = None,
    ) -> None:
        self.chief = chief
        t_nodes = np.asarray(t_nodes, dtype=float)
        a = np.asarray(a_nodes, dtype=float)
        Ts = float(t_nodes[1] - t_nodes[0])
        norms = np.linalg.norm(a, axis=1)
        burning = norms > threshold
        # (time, direction, continues): ``continues`` marks a key reached from the previous
        # burning node's key, a turn of at most ω_max Ts flown at constant rate; other turns
        # (from rest, across coasts) follow a smoothstep
        keys: list[tuple[float, Array, bool]] = []
        first_live = True
        for k in range(len(a)):
            t_k = t_nodes[k]
            if t_k < t_start - 1e-9 or not burning[k]:
                continue
            d = a[k] / norms[k]
            t_key = t_k + (0.5 * Ts if hold == "zoh" else 0.0)
            prev_burns = k > 0 and burning[k - 1] and t_nodes[k - 1] >= t_start - 1e-9
            if not prev_burns and not first_live and t_k > t_start + 1e-9:
                keys.append((t_k, d, False))  # pointed before the burn starts after a coast
            keys.append((max(t_key, t_start), d, prev_burns))
            next_burns = k + 1 < len(a) and burning[k + 1]
            if not next_burns and hold == "zoh" and k + 1 < len(t_nodes):
                keys.append((t_nodes[k + 1], d, False))  # held to the end of its interval
            first_live = False
        # turns are built lazily as time reaches them: a re-planned schedule (every Ts in the
        # MPC loop) is mostly discarded long before its last key
        self._keys = keys
        self._next_key = 0
        self._slew_rate_max = slew_rate_max
        self._rate_start = None if rate_start is None else np.asarray(rate_start, dtype=float)
        self._segments: list[_Segment] = []
        self._starts: list[float] = []
        self._q = np.asarray(q_start, dtype=float) / np.linalg.norm(q_start)
        self._t = float(t_start)

    def _build_until(self, t: float) -> None:
        """Turn keys into segments until the segments cover time t (or the keys run out)."""
        while self._next_key < len(self._keys) and self._t <= t + 1e-9:
            t_key, d, continues = self._keys[self._next_key]
            self._next_key += 1
            if t_key < self._t - 1e-9:
                continue  # overrun by a stretched turn
            q, t0 = self._q, self._t
            axis, angle = _slew(body_minus_x_axis(q), d)
            if self._slew_rate_max is not None and angle > 0.0:
                # a smoothstep peaks at 1.5× its mean rate, a constant-rate turn at 1×
                fastest = t0 + (1.0 if continues else 1.5) * angle / self._slew_rate_max
                # a slew from rest or across a coast is flown early (but never in less than
                # MIN_SLEW_S, which the held-torque loop could not follow)
                t_key = max(t_key, fastest) if continues else max(fastest, t0 + MIN_SLEW_S)
            if t_key - t0 > 1e-9:
                m0 = 0.0
                if (
                    not self._segments
                    and self._rate_start is not None
                    and angle > 1e-12
                    and not continues
                ):
                    # initial slope of the Hermite profile, in units of angle / duration
                    m0 = float(np.clip(self._rate_start @ axis * (t_key - t0) / angle, 0.0, 1.5))
                self._segments.append(_Segment(t0, t_key, q, axis, angle, continues, m0))
                self._starts.append(t0)
            # else: no time to turn, a step in the target that the controller will see
            self._q, self._t = rotated(q, axis, angle), t_key

    def at(self, t: float) -> TargetState:
        """q̄_e, ω_e, ω̇_e at time t (s)."""
        self._build_until(t)
        _, w_o, wd_o = self.chief.radial(t)
        z = np.array([0.0, 0.0, 1.0])
        i = bisect.bisect_right(self._starts, t) - 1
        if not self._segments or i < 0 or t >= self._segments[i].t_b:
            # holding: no turn at all, before the first turn, or after the last
            if not self._segments:
                q = self._q
            else:
                q = self._segments[0].q_a if i < 0 else self._hold_after(i)
            M = attitude_matrix(q)
            return TargetState(q, M @ z * w_o, M @ z * wd_o, body_minus_x_axis(q), np.zeros(3))
        seg = self._segments[i]
        dur = seg.t_b - seg.t_a
        tau = (t - seg.t_a) / dur
        if seg.linear:
            s, s_dot, s_ddot = tau, 1.0 / dur, 0.0
        else:
            # cubic Hermite: s(0) = 0, s'(0) = m0, s(1) = 1, s'(1) = 0 (m0 = 0: smoothstep)
            c3, c2, c1 = seg.m0 - 2.0, 3.0 - 2.0 * seg.m0, seg.m0
            s = ((c3 * tau + c2) * tau + c1) * tau
            s_dot = ((3.0 * c3 * tau + 2.0 * c2) * tau + c1) / dur
            s_ddot = (6.0 * c3 * tau + 2.0 * c2) / dur**2
        q = rotated(seg.q_a, seg.axis, seg.angle * s)
        M = attitude_matrix(q)
        w_rel = M @ seg.axis * (seg.angle * s_dot)  # relative to RM, target axes
        omega = w_rel + M @ z * w_o
        omega_dot = -np.cross(w_rel, omega) + M @ (seg.axis * (seg.angle * s_ddot) + z * wd_o)
        rate_rm = seg.axis * (seg.angle * s_dot)
        return TargetState(q, omega, omega_dot, body_minus_x_axis(q), rate_rm)

    def _hold_after(self, i: int) -> Array:
        """The attitude held after segment i: the next segment's start, or the final one."""
        return self._segments[i + 1].q_a if i + 1 < len(self._segments) else self._q

    def max_slew_rate(self) -> float:
        """Largest rate of the target relative to RM over the whole schedule, rad/s."""
        self._build_until(math.inf)
        rates = [(1.0 if s.linear else 1.5) * s.angle / (s.t_b - s.t_a) for s in self._segments]
        return max(rates, default=0.0)

"""Thrust pointing: from planned thrust directions to a smooth target attitude q̄_e(t), ω_e, ω̇_e.

Wu et al. (2010), §3.2; docs/closed_loop.md. The thruster fires along body −x, so the target
attitude is any attitude whose −x_b axis lies along the planned thrust direction; the roll about
that axis is free and is chosen so that every slew is the *smallest* rotation from the previous
target (rotation about d_prev × d).

Time profile (what the closed loop measured, docs/closed_loop.md):

* a zero-order-hold thrust jumps direction at a node, which no body of finite rate follows, so
  each turn between two burning nodes is *centred on its node*: node k's direction is held at the
  middle of its interval (``zoh``) or at its node (``foh``) and the body turns smoothly between;
* a burn that starts after a coast is pointed *before* it starts (a keyframe at its start), and
  a burn that ends holds its direction to the end of its interval;
* during a coast the body turns towards the *next* burn at once, at the slew-rate bound (just
  under ω_max; never in less than ``MIN_SLEW_S``), and waits there: a re-plan that moves the
  burn finds the body ready, not in mid-slew. It waits until the burn's first key, or until
  the turn to the burn's second node must leave (from rest, at 4/3 of that turn's mean rate
  at its peak) to reach its own key at the bound, if that is earlier;
* the slew-rate bound is the body's inertial rate where the schedule is given the frame's
  rate range (``frame_rate``, the closed loop with ``guidance.turn_frame = "inertial"``): a turn
  about an RM axis â is flown at most at :func:`rm_slew_rate`, under which |r â + ω_f| stays
  within the bound, so a turn with the frame's rotation is slower in RM and one against it
  faster;
* between the keys of two burning nodes the target turns at the turn's mean rate (at most ω_max
  Ts per Ts, so never faster than the plan allows), reached from the rate the turn before ended
  with along a cubic Hermite, so that turns of different sizes do not step the rate at their
  key (a step the tracker overshoots); a turn from rest — the first, or across a coast —
  follows a cubic smoothstep, so ω_e starts and ends at the frame's rate; ω_e and ω̇_e are the
  exact derivatives of q̄_e(t) within each turn (the RM frame's own rotation at ω_o
  included, ω_f = [ω_x, 0, ω_o]): ω_e = M(q̄_e)(n φ ṡ + ω_f), ω̇_e = −[ω̃×] ω_e + M(q̄_e)(n φ s̈ + ω̇_f),
  ω̃ = M(q̄_e) n φ ṡ the target's rate relative to RM.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.core.attitude import attitude_matrix, body_minus_x_axis, cross, rotated
from formfly.geometry import Formation, KeplerOrbit

Array = NDArray[np.float64]

#: Shortest slew from rest, s (several attitude-control periods).
MIN_SLEW_S = 10.0
#: Ramp-up (and ramp-down) time of a slew from rest to rest, s.
RAMP_S = 5.0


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
    d = d / math.sqrt(float(d @ d))
    q_prev = np.asarray(q_prev, dtype=float)
    axis, angle = _slew(body_minus_x_axis(q_prev), d)
    return rotated(q_prev, axis, angle)


def _slew(d_from: Array, d_to: Array) -> tuple[Array, float]:
    """Unit axis and angle of the smallest rotation taking d_from to d_to (RM components)."""
    normal = cross(d_from, d_to)
    s = math.sqrt(float(normal @ normal))
    angle = math.atan2(s, float(d_from @ d_to))
    if s > 1e-12:
        return normal / s, angle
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
    m1: float = 0.0  #: final slope of the cubic (1: it hands over to a constant-rate turn)
    ramp: float = 0.0  #: > 0: a trapezoid from rest to rest, this fraction of it per ramp


def rm_slew_rate(
    axis: Array, inertial_rate: float, frame_rate: tuple[float, float, float], floor: float = 0.0
) -> float:
    """Largest rate r of a turn about a fixed RM axis whose inertial rate stays under a bound.

    The body's inertial rate is r â + ω_f, ω_f = [ω_x, 0, ω_o] the RM frame's (RM
    components), so |r â + ω_f|² = r² + 2 r c + |ω_f|² ≤ ω² gives
    r = −c + √(c² + ω² − |ω_f|²), c = â·ω_f: ω − ω_o for a turn about the orbit normal with
    the frame, ω + ω_o against it, √(ω² − ω_o²) across it. r falls as c grows, so ω_x (whose
    sign changes round a J2 orbit) is taken along â, and ω_o at both ends of its range.

    Parameters
    ----------
    axis : (3,) array
        Unit rotation axis, RM.
    inertial_rate : float
        The bound on the body's inertial rate ω, rad/s.
    frame_rate : (float, float, float)
        max |ω_x|, min ω_o, max ω_o over the maneuver, rad/s.
    floor : float
        The least rate returned (a frame turning faster than ω leaves no r for some axes).
    """
    wx, wo_lo, wo_hi = frame_rate
    rate = math.inf
    for wo in (wo_lo, wo_hi):
        c = abs(float(axis[0])) * wx + float(axis[2]) * wo
        disc = c * c + inertial_rate * inertial_rate - wx * wx - wo * wo
        rate = min(rate, -c + math.sqrt(max(disc, 0.0)))
    return max(rate, floor)


def _trapezoid(tau: float, ramp: float) -> tuple[float, float, float]:
    """s, ds/dτ, d²s/dτ² of a rest-to-rest trapezoid in τ ∈ [0, 1], ramps of ``ramp`` each.

    Peak slope v = 1/(1 − ramp): s = vτ²/(2ρ) on [0, ρ], vρ/2 + v(τ − ρ) on [ρ, 1 − ρ],
    1 − v(1 − τ)²/(2ρ) on [1 − ρ, 1].
    """
    v = 1.0 / (1.0 - ramp)
    if tau < ramp:
        return v * tau * tau / (2.0 * ramp), v * tau / ramp, v / ramp
    if tau > 1.0 - ramp:
        r = 1.0 - tau
        return 1.0 - v * r * r / (2.0 * ramp), v * r / ramp, -v / ramp
    return v * ramp / 2.0 + v * (tau - ramp), v, 0.0


def _peak_factor(seg: _Segment) -> float:
    """Peak rate of a segment's profile over its mean rate."""
    if seg.linear:
        return 1.0
    if seg.ramp > 0.0:
        return 1.0 / (1.0 - seg.ramp)
    return hermite_peak(seg.m0, seg.m1)


def hermite_peak(m0: float, m1: float) -> float:
    """Largest slope on [0, 1] of the cubic with s(0) = 0, s(1) = 1, s'(0) = m0, s'(1) = m1.

    s = a τ³ + b τ² + m0 τ, a = m0 + m1 − 2, b = 3 − 2 m0 − m1; an interior maximum of s' sits
    at τ* = −b / (3a) when a < 0. Smoothstep (0, 0): 1.5; linear (1, 1): 1.
    """
    a, b = m0 + m1 - 2.0, 3.0 - 2.0 * m0 - m1
    peak = max(m0, m1)
    if a < 0.0:
        tau = -b / (3.0 * a)
        if 0.0 < tau < 1.0:
            peak = max(peak, (3.0 * a * tau + 2.0 * b) * tau + m0)
    return peak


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
    chief : Formation or KeplerOrbit
        The dynamics model: its ``frame_rate(t)`` gives the RM frame's inertial rate and its
        derivative (RM components).
    slew_rate_max : float, optional
        Peak rate of the target relative to RM, rad/s (normally just under ω_max). A turn that
        its keyframe leaves too little time for is stretched to respect it (the body then
        arrives late), and keyframes it overruns are skipped.
    frame_rate : (float, float, float), optional
        With it, ``slew_rate_max`` bounds the target's *inertial* rate: each turn about its
        RM axis is flown at most at :func:`rm_slew_rate` of it (max |ω_x|, min ω_o, max ω_o
        of the RM frame over the maneuver, rad/s). Without it, ``slew_rate_max`` is the rate
        relative to RM.
    rate_start : (3,) array_like, optional
        The target's rate relative to RM at ``t_start`` (RM components): a re-planned schedule
        continues the motion already under way instead of restarting from rest (its first turn
        is a cubic Hermite with that initial rate along its axis).
    tail_above : float, optional
        After the plan's last node above ``threshold`` (from ``t_start``; all its live nodes if
        none is), the nodes above this burn too, m/s²: no burn after them needs the body, and
        a tail of small thrust flown wherever the body points is flown off its direction by
        as much as the gate lets through, the same way node after node.
    """

    def __init__(
        self,
        t_nodes: ArrayLike,
        a_nodes: ArrayLike,
        hold: str,
        threshold: float,
        q_start: ArrayLike,
        t_start: float,
        chief: Formation | KeplerOrbit,
        slew_rate_max: float | None = None,
        rate_start: ArrayLike | None = None,
        continue_turn: bool = False,
        frame_rate: tuple[float, float, float] | None = None,
        tail_above: float | None = None,
    ) -> None:
        self.chief = chief
        self._frame_rate = frame_rate
        t_nodes = np.asarray(t_nodes, dtype=float)
        a = np.asarray(a_nodes, dtype=float)
        Ts = float(t_nodes[1] - t_nodes[0])
        norms = np.linalg.norm(a, axis=1)
        burning = norms > threshold
        if tail_above is not None and tail_above < threshold:
            live = t_nodes[: len(a)] >= t_start - 1e-9
            pointed = np.flatnonzero(burning & live)
            after = pointed[-1] if len(pointed) else np.argmax(live) - 1
            burning |= (np.arange(len(a)) > after) & live & (norms > tail_above)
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
            # a re-plan in the middle of a burn continues the turn already under way at
            # constant rate, as between two burning nodes (not a new turn from rest)
            prev_burns = prev_burns or (first_live and continue_turn and t_k <= t_start + Ts)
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
        self._t_free = self._t  #: when the target got to self._q (< self._t: it waits there)
        self._at_rest = self._rate_start is None  #: the target's rate at self._t is zero
        #: the target's rate relative to RM at self._t (RM components)
        self._rate_end = np.zeros(3) if self._rate_start is None else self._rate_start

    def _build_until(self, t: float) -> None:
        """Turn keys into segments until the segments cover time t (or the keys run out)."""
        while self._next_key < len(self._keys) and self._t <= t + 1e-9:
            t_key, d, continues = self._keys[self._next_key]
            self._next_key += 1
            if t_key < self._t - 1e-9:
                continue  # overrun by a stretched turn
            q, t0 = self._q, self._t
            axis, angle = _slew(body_minus_x_axis(q), d)
            rate_max = self._rate_about(axis)
            if continues and self._at_rest and self._t_free < t0 and rate_max:
                # the turn to a burn's second node after the wait on its first starts from
                # rest, a cubic Hermite of slopes (0, 1) that peaks at hermite_peak(0, 1) = 4/3
                # of its mean rate: it leaves the wait as late as it can and still reach its
                # key at the peak-rate bound (started at the wait's end, a turn at the plan's
                # 0.8 ω_max per node against the pointing's 0.95 was stretched and reached its
                # key late, and the burn's next turns could not make that up)
                lead = hermite_peak(0.0, 1.0) * angle / rate_max
                t0 = max(self._t_free, min(t0, t_key - lead))
            # the first turn of a re-planned schedule starts at the rate already under way (a
            # cubic Hermite from it); a continued turn hands over at constant rate (m1 = 1)
            first = not self._segments and self._rate_start is not None and angle > 1e-12
            rate0 = float(self._rate_start @ axis) if first else 0.0
            m1 = 1.0 if continues else 0.0
            # a continued turn is flown at constant rate, unless the target is at rest (a slew
            # to the burn's first direction just ended): then it starts from rest (m0 = 0)
            # instead of stepping to the turn's rate, a step the tracker overshoots
            linear = continues and not first and not self._at_rest
            # the initial slope's cap: 1.5 from a re-plan's motion, 3 (the Fritsch–Carlson
            # bound, under which the cubic stays monotone) when carried from the turn before
            m0_cap = 1.5
            if linear and angle > 1e-12:
                # from the rate the last turn ended with (a cubic Hermite to this turn's mean
                # rate): consecutive turns of different sizes would step the rate at the key
                first, linear, m0_cap = True, False, 3.0
                rate0 = max(float(self._rate_end @ axis), 0.0)
            # a slew from rest to rest (no rate under way, none handed over) is a trapezoid:
            # RAMP_S up to the peak rate, constant, RAMP_S down; it reaches the angle φ at peak
            # rate ω in φ/ω + RAMP_S (a smoothstep would take 1.5 φ/ω)
            trapezoid = not continues and rate0 <= 1e-9
            t_due = t_key  #: when the plan wants the body there
            dur = max(t_key - t0, 1e-9)
            if rate_max is not None and angle > 0.0:
                if trapezoid:
                    fastest = t0 + angle / rate_max + RAMP_S
                else:
                    # the profile peaks at hermite_peak × its mean rate (linear 1)
                    m0 = float(np.clip(rate0 * dur / angle, 0.0, m0_cap)) if first else 0.0
                    peak = 1.0 if linear else hermite_peak(m0, m1)
                    fastest = t0 + peak * angle / rate_max
                # a slew from rest or across a coast is flown early (but never in less than
                # MIN_SLEW_S, which the held-torque loop could not follow)
                t_key = max(t_key, fastest) if continues else max(fastest, t0 + MIN_SLEW_S)
            if t_key - t0 > 1e-9:
                m0 = 0.0
                if first:
                    # initial slope of the Hermite profile, in units of angle / duration
                    m0 = float(np.clip(rate0 * (t_key - t0) / angle, 0.0, m0_cap))
                ramp = min(RAMP_S / (t_key - t0), 0.5) if trapezoid else 0.0
                if first and not linear and continues and abs(m0 - 1.0) < 1e-3:
                    linear = True  # (the rate carried is the turn's own)
                self._segments.append(_Segment(t0, t_key, q, axis, angle, linear, m0, m1, ramp))
                self._starts.append(t0)
                self._at_rest = m1 == 0.0
                end_slope = 1.0 if linear else (0.0 if ramp > 0.0 else m1)
                self._rate_end = axis * (angle * end_slope / (t_key - t0))
            else:
                self._rate_end = np.zeros(3)
            # else: no time to turn, a step in the target that the controller will see
            # a slew flown early waits at its direction until the key is due: the next turn (a
            # burn's turn to its next node) starts from there, not from the early arrival
            # (random run 58 of seed 1: the turn from a burn's first node to its second began
            # at the end of the coast's slew, 300 s early, and the first node was flown 0.9 deg
            # off its direction, two boxes of velocity at 0.47 a_max over a 15.5 s node)
            # (a continued turn is never early: its key is only ever stretched later)
            self._q, self._t = rotated(q, axis, angle), max(t_key, t_due)
            self._t_free = t_key

    def _rate_about(self, axis: Array) -> float | None:
        """The peak rate relative to RM of a turn about ``axis`` (RM), rad/s (None: no bound)."""
        w = self._slew_rate_max
        if w is None or self._frame_rate is None:
            return w
        # (a frame turning nearly as fast as the body: at least a quarter of the bound)
        return rm_slew_rate(axis, w, self._frame_rate, floor=0.25 * w)

    def at(self, t: float) -> TargetState:
        """q̄_e, ω_e, ω̇_e at time t (s)."""
        self._build_until(t)
        w_f, wd_f = self.chief.frame_rate(t)
        i = bisect.bisect_right(self._starts, t) - 1
        if not self._segments or i < 0 or t >= self._segments[i].t_b:
            # holding: no turn at all, before the first turn, or after the last
            if not self._segments:
                q = self._q
            else:
                q = self._segments[0].q_a if i < 0 else self._hold_after(i)
            M = attitude_matrix(q)
            return TargetState(q, M @ w_f, M @ wd_f, body_minus_x_axis(q), np.zeros(3))
        seg = self._segments[i]
        dur = seg.t_b - seg.t_a
        tau = (t - seg.t_a) / dur
        if seg.linear:
            s, s_dot, s_ddot = tau, 1.0 / dur, 0.0
        elif seg.ramp > 0.0:
            s, s_dot, s_ddot = _trapezoid(tau, seg.ramp)
            s_dot, s_ddot = s_dot / dur, s_ddot / dur**2
        else:
            # cubic Hermite: s(0) = 0, s'(0) = m0, s(1) = 1, s'(1) = m1 (0, 0: smoothstep)
            c3, c2, c1 = seg.m0 + seg.m1 - 2.0, 3.0 - 2.0 * seg.m0 - seg.m1, seg.m0
            s = ((c3 * tau + c2) * tau + c1) * tau
            s_dot = ((3.0 * c3 * tau + 2.0 * c2) * tau + c1) / dur
            s_ddot = (6.0 * c3 * tau + 2.0 * c2) / dur**2
        q = rotated(seg.q_a, seg.axis, seg.angle * s)
        M = attitude_matrix(q)
        w_rel = M @ seg.axis * (seg.angle * s_dot)  # relative to RM, target axes
        omega = w_rel + M @ w_f
        omega_dot = -cross(w_rel, omega) + M @ (seg.axis * (seg.angle * s_ddot) + wd_f)
        rate_rm = seg.axis * (seg.angle * s_dot)
        return TargetState(q, omega, omega_dot, body_minus_x_axis(q), rate_rm)

    def _hold_after(self, i: int) -> Array:
        """The attitude held after segment i: the next segment's start, or the final one."""
        return self._segments[i + 1].q_a if i + 1 < len(self._segments) else self._q

    def max_slew_rate(self) -> float:
        """Largest rate of the target relative to RM over the whole schedule, rad/s."""
        self._build_until(math.inf)
        rates = [_peak_factor(s) * s.angle / (s.t_b - s.t_a) for s in self._segments]
        return max(rates, default=0.0)

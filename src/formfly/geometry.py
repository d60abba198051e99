"""The dynamics model of a formation: chief orbit, RM frame motion, relative dynamics, desired
trajectory — one object for the planner, the plant, the navigation filter and the references.

The object layer over :mod:`formfly.core.orbit` and :mod:`formfly.core.dynamics` (Wu et al.
2010, §2; the J2 model: docs/closed_loop.md, "One dynamics model for everything"). A
:class:`Formation` is built from a scenario and answers, at any times t (s since the scenario
epoch):

* the chief's ECI state and the motion of its RM frame (:meth:`Formation.frame`): radius R,
  the frame's rates ω = [ω_x, 0, ω_o] and their derivatives, the Earth's pole in RM;
* the relative dynamics ẋ = f(t, x, a) and their Jacobian (:meth:`Formation.rhs`,
  :meth:`Formation.jacobian`), and the same numbers tabulated for fixed-step integrators
  (:meth:`Formation.frame_table`);
* the desired relative trajectory r_d(t), v_d(t): the natural motion of a spacecraft on the
  deputy's *target* orbit, differenced against the chief and expressed in RM.

Two force models, chosen by ``dynamics.j2``:

* **two-body** (the paper's, the default): chief and target are :class:`KeplerOrbit` (closed
  form); ω_x = 0 and Eq. 1–4 hold as the paper writes them;
* **μ + J2**: chief and target are :class:`J2Orbit` (integrated numerically from
  their osculating elements at t = 0); the RM frame is the chief's actual one, turning about x
  too, and the relative dynamics carry the differential J2 field.

Either way the desired trajectory satisfies the relative dynamics with a = 0 to the integration
tolerance, because target and chief move under the same field the relative dynamics use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from formfly.constants import J2_EARTH, MU_EARTH, R_EARTH
from formfly.core import orbit as core
from formfly.core.dynamics import j2_acceleration, j2_gradient, relative_jacobian, relative_rhs
from formfly.scenario import OrbitElements, Scenario

Array = NDArray[np.float64]


class ChiefState(NamedTuple):
    """The chief and its RM frame at one or many times (leading dimensions follow t)."""

    r_eci: Array  #: (..., 3) m
    v_eci: Array  #: (..., 3) m/s
    rm_matrix: Array  #: (..., 3, 3) C_RM←ECI
    R: Array  #: m
    R_dot: Array  #: m/s
    omega_o: Array  #: rate of RM about its z axis, |h|/R², rad/s
    omega_o_dot: Array  #: rad/s²
    omega_x: Array  #: rate of RM about its x axis, R (a·ẑ)/|h| (0 for a Keplerian chief), rad/s
    omega_x_dot: Array  #: rad/s²
    pole_rm: Array  #: (..., 3) the Earth's pole (ECI ẑ) in RM components
    a_eci: Array  #: (..., 3) the chief's acceleration, m/s²


def gravity(r: ArrayLike, mu: float, j2: float = 0.0, radius: float = R_EARTH) -> Array:
    """Point-mass gravity plus (if j2 ≠ 0) the J2 zonal term at ECI position r, m/s²."""
    r = np.asarray(r, dtype=float)
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    g = -mu * r / rn**3
    return g + j2_acceleration(r, mu, j2, radius) if j2 else g


def gravity_gradient(r: ArrayLike, mu: float, j2: float = 0.0, radius: float = R_EARTH) -> Array:
    """∂g/∂r of :func:`gravity`, (..., 3, 3), 1/s²: μ(3 r̂r̂ᵀ − I)/r³ (+ the J2 gradient)."""
    r = np.asarray(r, dtype=float)
    rn = np.linalg.norm(r, axis=-1)
    u = r / rn[..., None]
    grad = (mu / rn**3)[..., None, None] * (3.0 * u[..., :, None] * u[..., None, :] - np.eye(3))
    return grad + j2_gradient(r, mu, j2, radius) if j2 else grad


class _ElementsGeometry:
    """Sizes of an orbit from its elements at t = 0 (osculating, for a perturbed one)."""

    elements: OrbitElements
    mu: float

    @property
    def mean_motion(self) -> float:
        """n = √(μ/a³), rad/s."""
        return math.sqrt(self.mu / self.elements.a_m**3)

    @property
    def period_s(self) -> float:
        """P = 2π/n, s."""
        return 2.0 * math.pi / self.mean_motion

    @property
    def perigee_altitude_m(self) -> float:
        """a(1 − e) − R_⊕, m."""
        return self.elements.perigee_radius_m - R_EARTH

    @property
    def apogee_altitude_m(self) -> float:
        """a(1 + e) − R_⊕, m."""
        return self.elements.apogee_radius_m - R_EARTH


@dataclass(frozen=True)
class KeplerOrbit(_ElementsGeometry):
    """A two-body orbit given by its classical elements at t = 0.

    Parameters
    ----------
    elements : OrbitElements
        SI elements (m, rad), mean anomaly at t = 0.
    mu : float
        Gravitational parameter, m³/s².
    """

    elements: OrbitElements
    mu: float = MU_EARTH

    def state(self, t: ArrayLike) -> tuple[Array, Array]:
        """ECI position and velocity at times t, vectorized Kepler propagation."""
        el = self.elements
        return core.kepler_propagate(
            self.mu, el.a_m, el.e, el.i_rad, el.raan_rad, el.argp_rad, el.mean_anomaly_rad, t
        )

    j2: float = 0.0  #: always zero: the two-body field
    radius: float = R_EARTH

    def frame_rate(self, t: float) -> tuple[Array, Array]:
        """The RM frame's inertial rate [0, 0, ω_o] and its derivative, RM components."""
        _, w, wd = self.radial(t)
        return np.array([0.0, 0.0, w]), np.array([0.0, 0.0, wd])

    def radial(self, t: float) -> tuple[float, float, float]:
        """(R, ω_o, ω̇_o) at one time, on plain floats: the integrators' hot path.

        The same formulas as :func:`formfly.core.orbit.radial_state`, without array overhead.
        """
        el = self.elements
        e = el.e
        m = el.mean_anomaly_rad + self.mean_motion * t
        ecc = m + e * math.sin(m) if e < 0.8 else m - math.remainder(m, 2.0 * math.pi) + math.pi
        for _ in range(50):
            step = (ecc - e * math.sin(ecc) - m) / (1.0 - e * math.cos(ecc))
            ecc -= step
            if abs(step) < 1e-14:
                break
        p = el.a_m * (1.0 - e * e)
        radius = el.a_m * (1.0 - e * math.cos(ecc))
        # sin ν = √(1−e²) sin E / (1 − e cos E), so Ṙ = √(μ/p) e sin ν.
        radius_dot = math.sqrt(self.mu * el.a_m) * e * math.sin(ecc) / radius
        omega = math.sqrt(self.mu * p) / radius**2
        return radius, omega, -2.0 * radius_dot * omega / radius


@dataclass(frozen=True)
class J2Orbit(_ElementsGeometry):
    """An orbit under μ + J2, from its *osculating* classical elements at t = 0.

    Integrated by SciPy's DOP853 (rtol 1e-12, atol 1e-6 m) with dense output, forwards from
    t = 0 and extended on demand; evaluating it at many times costs one interpolation. Times
    before 0 are not supported.

    Parameters
    ----------
    elements : OrbitElements
    mu, j2, radius : float
        m³/s², the zonal coefficient, its reference radius (m).
    """

    elements: OrbitElements
    mu: float = MU_EARTH
    j2: float = J2_EARTH
    radius: float = R_EARTH
    _solution: dict = field(default_factory=dict, compare=False, repr=False)

    #: Every extension integrates at least this far ahead, s.
    CHUNK_S = 3000.0

    def _dense(self, t_max: float):
        sol = self._solution.get("sol")
        if sol is not None and self._solution["t_max"] >= t_max:
            return sol
        el = self.elements
        y0 = np.concatenate(
            core.elements_to_rv(
                self.mu, el.a_m, el.e, el.i_rad, el.raan_rad, el.argp_rad,
                core.mean_to_true(el.mean_anomaly_rad, el.e),
            )
        )  # fmt: skip
        span = max(t_max, self._solution.get("t_max", 0.0) * 2.0, self.CHUNK_S)
        mu, j2, radius = self.mu, self.j2, self.radius

        def rhs(_t: float, y: Array) -> Array:
            return np.concatenate([y[3:], gravity(y[:3], mu, j2, radius)])

        out = solve_ivp(
            rhs, (0.0, span), y0, method="DOP853", rtol=1e-12, atol=1e-6, dense_output=True
        )
        if not out.success:
            raise RuntimeError(f"J2 orbit integration failed: {out.message}")
        self._solution.update(sol=out.sol, t_max=span)
        return out.sol

    def state(self, t: ArrayLike) -> tuple[Array, Array]:
        """ECI position and velocity at times t ≥ 0 (s), m and m/s."""
        t = np.asarray(t, dtype=float)
        if np.any(t < 0.0):
            raise ValueError("a J2 orbit is propagated forwards from t = 0 only")
        y = np.asarray(self._dense(float(np.max(t, initial=0.0)) + 1.0)(t.ravel()), dtype=float)
        y = y.T.reshape(*t.shape, 6)
        return y[..., :3], y[..., 3:]


Orbit = KeplerOrbit | J2Orbit


def frame_array(R, omega_o, omega_o_dot, mu, omega_x, omega_x_dot, c2, pole) -> Array:
    """The frame's motion as rows [R, ω_o, ω̇_o, μ, ω_x, ω̇_x, c2, pole (3)], (..., 10): the
    layout of the fixed-step integrators (:mod:`formfly.core.compiled`); scalars broadcast.
    c2 = (3/2) J2 μ R_E² (zero: two-body)."""
    R = np.asarray(R, dtype=float)
    columns = [np.broadcast_to(np.asarray(v, dtype=float), R.shape)
               for v in (R, omega_o, omega_o_dot, mu, omega_x, omega_x_dot, c2)]  # fmt: skip
    pole = np.broadcast_to(np.asarray(pole, dtype=float), (*R.shape, 3))
    return np.concatenate([np.stack(columns, axis=-1), pole], axis=-1)


def frame_tuples(array: ArrayLike) -> list[tuple]:
    """:func:`frame_array` rows as plain-float tuples ``(R, ω_o, ω̇_o, μ, ω_x, ω̇_x, c2,
    pole)``, the arguments of :func:`formfly.core.dynamics._relative_rhs_one` after the state
    and the acceleration (the plain-float reference integrators)."""
    return [(*r[:7], tuple(r[7:])) for r in np.asarray(array, dtype=float).tolist()]


class FrameTable(NamedTuple):
    """The RM frame's motion tabulated at fixed times, for fixed-step integrators."""

    t: Array
    R: Array
    omega_o: Array
    omega_o_dot: Array
    omega_x: Array
    omega_x_dot: Array
    pole: Array  #: (n, 3)
    #: (n, 10) rows of :func:`frame_array`, for the compiled integrators
    array: Array

    @property
    def rows(self) -> list[tuple]:
        """The rows as plain-float tuples (:func:`frame_tuples`)."""
        return frame_tuples(self.array)


@dataclass(frozen=True)
class Formation:
    """The dynamics model of a formation: a chief, the deputy's target orbit and their field.

    Parameters
    ----------
    chief : KeplerOrbit or J2Orbit
    target : KeplerOrbit or J2Orbit
        The deputy's desired natural orbit, under the same field as the chief.
    """

    chief: Orbit
    target: Orbit
    #: The frame's :func:`frame_array` row at the scalar times asked for lately (a perturbed
    #: chief only): the navigation filter's RK4 asks for its frame four times a step at three
    #: times, and the plant and the pointing ask again. A pure function of t, so cached.
    _at: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, mu: float = MU_EARTH, j2: float | None = None
    ) -> Formation:
        """The formation of a validated scenario: two-body, or μ + J2 if ``dynamics.j2``.

        ``j2`` overrides the scenario's choice with a coefficient (0: two-body).
        """
        if j2 is None:
            j2 = J2_EARTH if scenario.dynamics.j2 else 0.0
        if j2:
            return cls(J2Orbit(scenario.chief, mu, j2), J2Orbit(scenario.target, mu, j2))
        return cls(KeplerOrbit(scenario.chief, mu), KeplerOrbit(scenario.target, mu))

    @property
    def mu(self) -> float:
        return self.chief.mu

    @property
    def j2(self) -> float:
        """The field's J2 (0: the paper's two-body model)."""
        return self.chief.j2

    @property
    def radius(self) -> float:
        return self.chief.radius

    def _field(self) -> tuple[float, float, float]:
        return self.mu, self.j2, self.radius

    @property
    def c2(self) -> float:
        """(3/2) J2 μ R_E², the J2 coefficient of the integrators' rows (0: two-body)."""
        return 1.5 * self.j2 * self.mu * self.radius**2

    def _rows(self, cs: ChiefState) -> Array:
        """:func:`frame_array` rows of chief states."""
        return frame_array(cs.R, cs.omega_o, cs.omega_o_dot, self.mu, cs.omega_x,
                           cs.omega_x_dot, self.c2, cs.pole_rm)  # fmt: skip

    def chief_state(self, t: ArrayLike) -> ChiefState:
        """The chief's ECI state, RM frame and the frame's motion at times t."""
        r, v = self.chief.state(t)
        a = gravity(r, *self._field())
        jerk = np.einsum("...ij,...j->...i", gravity_gradient(r, *self._field()), v)
        radius, radius_dot, w, wd, wx, wdx = core.rm_frame_motion(r, v, a, jerk)
        C = core.rm_matrix(r, v)
        return ChiefState(
            r_eci=r,
            v_eci=v,
            rm_matrix=C,
            R=radius,
            R_dot=radius_dot,
            omega_o=w,
            omega_o_dot=wd,
            omega_x=wx,
            omega_x_dot=wdx,
            pole_rm=C[..., :, 2],
            a_eci=a,
        )

    def frame_kwargs(self, cs: ChiefState) -> dict[str, Any]:
        """The perturbed-frame keywords of :mod:`formfly.core.dynamics` (empty for two-body)."""
        if not self.j2:
            return {}
        return {
            "omega_x": cs.omega_x,
            "omega_x_dot": cs.omega_x_dot,
            "j2": self.j2,
            "radius": self.radius,
            "pole": cs.pole_rm,
        }

    def rhs(self, t: ArrayLike, x: ArrayLike, a: ArrayLike) -> Array:
        """ẋ of the relative dynamics at times t (Eq. 1–4, or with J2), RM, (..., 6).

        Parameters
        ----------
        t : array_like
            s; broadcasts with the leading dimensions of x.
        x : (..., 6) array_like
            [r; v], m and m/s.
        a : (..., 3) array_like
            Non-gravitational acceleration (thrust) in RM, m/s².
        """
        R, w, wd, kwargs = self.frame_at(t)
        return relative_rhs(x, a, R, w, wd, self.mu, **kwargs)

    def frame_at(self, t: ArrayLike) -> tuple[Any, Any, Any, dict[str, Any]]:
        """(R, ω_o, ω̇_o, perturbed-frame keywords) at t: the chief arguments of
        :mod:`formfly.core.dynamics` (plain floats on the two-body fast path)."""
        if np.ndim(t) == 0:
            if not self.j2:
                R, w, wd = self.chief.radial(float(t))
                return R, w, wd, {}
            row = self._chief_at(float(t))
            kwargs = {"omega_x": row[4], "omega_x_dot": row[5], "j2": self.j2,
                      "radius": self.radius, "pole": row[7:]}  # fmt: skip
            return row[0], row[1], row[2], kwargs
        cs = self.chief_state(t)
        return cs.R, cs.omega_o, cs.omega_o_dot, self.frame_kwargs(cs)

    def _chief_at(self, t: float) -> Array:
        """The :func:`frame_array` row at one time t, cached (perturbed chief).

        Keyed by the microsecond: a time reached by summing steps (t + h/2 + h/2) finds the
        entry tabulated at the same instant (:meth:`tabulate`); the frame turns by 1e-9 rad
        in a microsecond.
        """
        key = round(t * 1e6)
        row = self._at.get(key)
        if row is None:
            if len(self._at) > 65536:  # a long loop: start the cache afresh
                self._at.clear()
            row = self._at[key] = self._rows(self.chief_state(t))
        return row

    def frame_row(self, t: float) -> Array:
        """The frame's motion at one time t as a :attr:`FrameTable.array` row (10,), for
        compiled integrators (:mod:`formfly.core.compiled`)."""
        if not self.j2:
            R, w, wd = self.chief.radial(float(t))
            return frame_array(R, w, wd, self.mu, 0.0, 0.0, 0.0, (0.0, 0.0, 1.0))
        return self._chief_at(float(t))

    def tabulate(self, t: ArrayLike) -> None:
        """Compute the chief at times t in one vectorized call, for :meth:`frame_at` and
        :meth:`frame_rate` to answer later scalar calls at those times from (a perturbed chief;
        nothing to do for a Keplerian one, whose frame is closed-form)."""
        if not self.j2:
            return
        t = np.asarray(t, dtype=float).ravel()
        rows = self._rows(self.chief_state(t))
        self._at.update((round(float(ti) * 1e6), row) for ti, row in zip(t, rows, strict=True))

    def jacobian(self, t: ArrayLike, x: ArrayLike) -> Array:
        """∂ẋ/∂x of :meth:`rhs`, (..., 6, 6)."""
        R, w, wd, kwargs = self.frame_at(t)
        return relative_jacobian(np.asarray(x, dtype=float)[..., :3], R, w, wd, self.mu, **kwargs)

    def frame_rate(self, t: float) -> tuple[Array, Array]:
        """The RM frame's inertial rate [ω_x, 0, ω_o] and its derivative, RM components."""
        if not self.j2:
            return self.chief.frame_rate(t)
        row = self._chief_at(float(t))
        return np.array([row[4], 0.0, row[1]]), np.array([row[5], 0.0, row[2]])

    def frame_table(self, t: ArrayLike) -> FrameTable:
        """:class:`FrameTable` at times t: the frame's motion for fixed-step integrators."""
        t = np.asarray(t, dtype=float)
        if not self.j2:
            el = self.chief.elements
            R, _, w, wd = core.radial_state(self.mu, el.a_m, el.e, el.mean_anomaly_rad, t)
            zero = np.zeros_like(R)
            pole = np.broadcast_to([0.0, 0.0, 1.0], (*R.shape, 3))
            array = frame_array(R, w, wd, self.mu, zero, zero, 0.0, pole)
            return FrameTable(t, R, w, wd, zero, zero, pole, array)
        cs = self.chief_state(t)
        return FrameTable(
            t, cs.R, cs.omega_o, cs.omega_o_dot, cs.omega_x, cs.omega_x_dot, cs.pole_rm,
            self._rows(cs),
        )  # fmt: skip

    def chief_acceleration(self, rc: Array) -> Array | None:
        """The chief's ECI acceleration at ECI position rc where it turns the RM frame (the
        J2 field's: ω_x), m/s²; None for a two-body chief (ω_x = 0)."""
        return gravity(rc, *self._field()) if self.j2 else None

    def desired_state(self, t: ArrayLike) -> tuple[Array, Array]:
        """Desired relative trajectory r_d(t), v_d(t) in RM: the target's natural motion
        differenced against the chief's under the same field.

        Returns
        -------
        r_d, v_d : (..., 3) ndarray
            m and m/s.
        """
        rc, vc = self.chief.state(t)
        rt, vt = self.target.state(t)
        return core.eci_to_rm(rc, vc, rt, vt, self.chief_acceleration(rc))

    def desired_state6(self, t: ArrayLike) -> Array:
        """[r_d; v_d] as one (..., 6) array."""
        return np.concatenate(self.desired_state(t), axis=-1)

    def rm_to_eci(self, t: ArrayLike, r: ArrayLike, v: ArrayLike) -> tuple[Array, Array]:
        """A deputy's ECI state from its RM relative state at times t."""
        rc, vc = self.chief.state(t)
        return core.rm_to_eci(rc, vc, r, v, self.chief_acceleration(rc))

    def eci_to_rm(self, t: ArrayLike, r: ArrayLike, v: ArrayLike) -> tuple[Array, Array]:
        """A deputy's RM relative state from its ECI state at times t."""
        rc, vc = self.chief.state(t)
        return core.eci_to_rm(rc, vc, r, v, self.chief_acceleration(rc))

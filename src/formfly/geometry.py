"""Orbit geometry of a formation: the chief's Kepler orbit, its RM frame, the desired trajectory.

The object layer over :mod:`formfly.core.orbit` (SPEC §3–4). A :class:`Formation` is built from
a scenario and answers, at any times t (s since the scenario epoch):

* the chief's ECI state, RM frame, radius R, Ṙ, orbit rate ω_o and ω̇_o;
* the desired relative trajectory r_d(t), v_d(t): the natural motion of a spacecraft on the
  deputy's *target* orbit, differenced against the chief and expressed in RM (SPEC §4). Because
  both are exact Kepler solutions it satisfies the relative dynamics (Wu et al. 2010, Eq. 1)
  with a = 0 to round-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.constants import MU_EARTH, R_EARTH
from formfly.core import orbit as core
from formfly.scenario import OrbitElements, Scenario

Array = NDArray[np.float64]


class ChiefState(NamedTuple):
    """The chief at one or many times (leading dimensions follow t)."""

    r_eci: Array  #: (..., 3) m
    v_eci: Array  #: (..., 3) m/s
    rm_matrix: Array  #: (..., 3, 3) C_RM←ECI
    R: Array  #: m
    R_dot: Array  #: m/s
    omega_o: Array  #: rad/s
    omega_o_dot: Array  #: rad/s²


@dataclass(frozen=True)
class KeplerOrbit:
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

    def state(self, t: ArrayLike) -> tuple[Array, Array]:
        """ECI position and velocity at times t, vectorized Kepler propagation."""
        el = self.elements
        return core.kepler_propagate(
            self.mu, el.a_m, el.e, el.i_rad, el.raan_rad, el.argp_rad, el.mean_anomaly_rad, t
        )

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
class Formation:
    """A chief and the deputy's target orbit: everything geometric a plan needs.

    Parameters
    ----------
    chief : KeplerOrbit
    target : KeplerOrbit
        The deputy's desired natural orbit.
    """

    chief: KeplerOrbit
    target: KeplerOrbit

    @classmethod
    def from_scenario(cls, scenario: Scenario, mu: float = MU_EARTH) -> Formation:
        """The formation of a validated scenario."""
        return cls(KeplerOrbit(scenario.chief, mu), KeplerOrbit(scenario.target, mu))

    @property
    def mu(self) -> float:
        return self.chief.mu

    def chief_state(self, t: ArrayLike) -> ChiefState:
        """The chief's ECI state, RM frame and orbit rate at times t (SPEC §3)."""
        r, v = self.chief.state(t)
        omega, omega_dot = core.orbit_rate(r, v)
        radius = np.linalg.norm(r, axis=-1)
        return ChiefState(
            r_eci=r,
            v_eci=v,
            rm_matrix=core.rm_matrix(r, v),
            R=radius,
            R_dot=np.sum(r * v, axis=-1) / radius,
            omega_o=omega,
            omega_o_dot=omega_dot,
        )

    def desired_state(self, t: ArrayLike) -> tuple[Array, Array]:
        """Desired relative trajectory r_d(t), v_d(t) in RM by Kepler differencing (SPEC §4).

        Returns
        -------
        r_d, v_d : (..., 3) ndarray
            m and m/s.
        """
        rc, vc = self.chief.state(t)
        rt, vt = self.target.state(t)
        return core.eci_to_rm(rc, vc, rt, vt)

    def desired_state6(self, t: ArrayLike) -> Array:
        """[r_d; v_d] as one (..., 6) array."""
        return np.concatenate(self.desired_state(t), axis=-1)

    def rm_to_eci(self, t: ArrayLike, r: ArrayLike, v: ArrayLike) -> tuple[Array, Array]:
        """A deputy's ECI state from its RM relative state at times t."""
        rc, vc = self.chief.state(t)
        return core.rm_to_eci(rc, vc, r, v)

    def eci_to_rm(self, t: ArrayLike, r: ArrayLike, v: ArrayLike) -> tuple[Array, Array]:
        """A deputy's RM relative state from its ECI state at times t."""
        rc, vc = self.chief.state(t)
        return core.eci_to_rm(rc, vc, r, v)

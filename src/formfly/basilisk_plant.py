"""Basilisk as the plant: the chief and the deputy as Basilisk spacecraft hubs.

:func:`add_formation` puts them (with the Earth and the deputy's force/torque effector) in a
Basilisk task; :func:`formfly_state` turns their state messages into formfly's 13-state.
``simulation.plant = "basilisk"`` flies formfly's loop with its parts as Basilisk modules
over them (:mod:`formfly.basilisk_modules`). :class:`BasiliskPlant` puts the same hubs
behind the interface of :class:`formfly.simulation.Plant` (``step``), for open-loop
comparisons with formfly's plant. Basilisk is an optional extra
(``pip install formfly[basilisk]``).

Inputs of :meth:`BasiliskPlant.step`, held over the attitude step T:

* the thrust magnitude u (N) along the deputy's body −x axis (or the misaligned axis of
  ``Disturbances.thrust_axis_body``), times the thruster's actual scale, as the deputy's
  ``ExtForceTorque.extForce_B``. An external force in the body frame, not a
  ``thrusterDynamicEffector``: the paper's thruster is throttled continuously and has no mass
  flow in the model (constant mass), which Basilisk's thruster (on-pulses, rise times,
  propellant) would add;
* the control torque (BF, N m) as ``extTorquePntB_B``.

Outputs: the 13-state X of formfly (RM relative position and velocity, q̄ of BF relative to
RM, ω_BN in BF), computed from Basilisk's inertial states (``scStateOutMsg``: r_BN_N, v_BN_N,
σ_BN, ω_BN_B) in the RM frame of Basilisk's own chief.

Forces:

* Earth gravity with the formation's constants (μ = 3.986e14, and with ``dynamics.j2`` the
  zonal J2 = 1.08262668e-3 at R_E = 6378.137 km through Basilisk's spherical-harmonics
  model, pole along ECI ẑ; no SPICE, so Basilisk's planet frame is ECI);
* differential drag (``dynamics.drag``) and plant-only J2 (``Disturbances.j2``) as formfly's
  plant has them: a_deputy − a_chief of formfly's exponential atmosphere (or J2) applied to
  the deputy as an inertial external force, held over T; the chief flies the gravity field
  alone, so the RM frame (where the box is) is the same chief's in both plants.

Rates: one Basilisk task at the plant step h = T / n_sub (Basilisk's RK4, as formfly's);
:meth:`step` advances the simulation by T.

Limitations: constant mass; no gravity-gradient torque (neither model has one); drag through
formfly's atmosphere, not Basilisk's ``dragDynamicEffector``.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from formfly.constants import J2_EARTH, R_EARTH
from formfly.core.atmosphere import drag_acceleration
from formfly.core.attitude import attitude_matrix, body_minus_x_axis
from formfly.core.dynamics import j2_acceleration
from formfly.core.orbit import eci_to_rm, rm_matrix, rm_to_eci

Array = NDArray[np.float64]

#: What to do without Basilisk (the CLI's exit-2 message names the key).
INSTALL_HINT = "Basilisk is not installed: pip install 'formfly[basilisk]' (the bsk package)"


class BasiliskMissing(ImportError):
    """``simulation.plant = "basilisk"`` without Basilisk installed."""


def basilisk_available() -> bool:
    """Whether Basilisk can be imported (found, not imported: that takes a second)."""
    return importlib.util.find_spec("Basilisk") is not None


@cache
def import_basilisk() -> dict[str, Any]:
    """Basilisk's modules this plant uses, or :class:`BasiliskMissing` with the install hint."""
    try:
        from Basilisk.simulation import extForceTorque, spacecraft
        from Basilisk.simulation.sphericalHarmonicsGravityModel import (
            SphericalHarmonicsGravityModel,
        )
        from Basilisk.utilities import (
            RigidBodyKinematics,
            SimulationBaseClass,
            macros,
            simIncludeGravBody,
        )
    except ImportError as exc:  # (bsk is an optional extra)
        raise BasiliskMissing(INSTALL_HINT) from exc
    return {
        "spacecraft": spacecraft, "extForceTorque": extForceTorque,
        "SphericalHarmonics": SphericalHarmonicsGravityModel, "rbk": RigidBodyKinematics,
        "SimulationBaseClass": SimulationBaseClass, "macros": macros,
        "simIncludeGravBody": simIncludeGravBody,
    }  # fmt: skip


def _earth(bsk: dict[str, Any], factory: Any, formation: Any) -> Any:
    """The central Earth on the formation's constants: μ, and with J2 the zonal harmonic
    (normalized C̄20 = −J2/√5) at its equatorial radius; ``factory`` a gravBodyFactory."""
    earth = factory.createEarth()
    earth.isCentralBody = True
    earth.mu = formation.mu
    if formation.j2:
        model = bsk["SphericalHarmonics"]()
        model.cBar = [[1.0], [0.0, 0.0], [-formation.j2 / math.sqrt(5.0), 0.0, 0.0]]
        model.sBar = [[0.0], [0.0, 0.0], [0.0, 0.0, 0.0]]
        model.maxDeg = 2
        earth.gravityModel = model
        earth.radEquator = formation.radius  # (initBody copies μ and it onto the model)
    return earth


@dataclass
class FormationHubs:
    """What :func:`add_formation` put in the simulation (keep it alive while it runs: Basilisk
    holds no reference to the gravity factory and the Earth)."""

    chief: Any  #: spacecraft.Spacecraft
    deputy: Any  #: spacecraft.Spacecraft
    effector: Any  #: extForceTorque.ExtForceTorque on the deputy
    gravity: Any  #: the gravBodyFactory
    earth: Any


def add_formation(sim: Any, task: str, scenario: Any, formation: Any, X0: Any) -> FormationHubs:
    """Add the chief and the deputy hubs, the Earth, and the deputy's ``ExtForceTorque``
    (thrust as ``extForce_B``, torque as ``extTorquePntB_B``) to Basilisk task ``task`` of
    ``sim``, from the scenario and formfly's initial 13-state X0 (module doc)."""
    bsk = import_basilisk()
    factory = bsk["simIncludeGravBody"].gravBodyFactory()
    earth = _earth(bsk, factory, formation)
    r_c, v_c = (np.asarray(s, dtype=float) for s in formation.chief.state(0.0))
    X0 = np.asarray(X0, dtype=float)
    a_c = formation.chief_acceleration(r_c)
    r_d, v_d = rm_to_eci(r_c, v_c, X0[:3], X0[3:6], a_c)
    C_RN = np.asarray(rm_matrix(r_c, v_c))
    sigma0 = bsk["rbk"].C2MRP(attitude_matrix(X0[6:10]) @ C_RN)

    def hub(tag, r, v, mass, inertia, sigma, omega):
        sc = bsk["spacecraft"].Spacecraft()
        sc.ModelTag = tag
        sc.hub.mHub = float(mass)
        sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
        sc.hub.IHubPntBc_B = np.asarray(inertia, dtype=float).tolist()
        sc.hub.r_CN_NInit = np.asarray(r, dtype=float).tolist()
        sc.hub.v_CN_NInit = np.asarray(v, dtype=float).tolist()
        sc.hub.sigma_BNInit = np.asarray(sigma, dtype=float).reshape(3, 1).tolist()
        sc.hub.omega_BN_BInit = np.asarray(omega, dtype=float).reshape(3, 1).tolist()
        factory.addBodiesTo(sc)
        sim.AddModelToTask(task, sc, 100)
        return sc

    dep = scenario.deputy
    chief = hub("chief", r_c, v_c, 1.0, np.eye(3), [0.0] * 3, [0.0] * 3)
    deputy = hub("deputy", r_d, v_d, dep.mass_kg, dep.inertia_kgm2, sigma0, X0[10:13])
    effector = bsk["extForceTorque"].ExtForceTorque()
    effector.ModelTag = "deputy_thrust_torque"
    deputy.addDynamicEffector(effector)
    # (before the hubs in the task: it reads the commands of the last flight-software step,
    # which the hubs then integrate over this one)
    sim.AddModelToTask(task, effector, 200)
    return FormationHubs(chief, deputy, effector, factory, earth)


def differential_force(scenario: Any, formation: Any, disturbances: Any) -> Any:
    """The plant's extras as a function of the chief's and the deputy's ECI states,
    (r_c, v_c, r_d, v_d) → m (a_deputy − a_chief) of differential drag (``dynamics.drag``)
    and plant-only J2 (``Disturbances.j2``), ECI, N, as formfly's plant has them; None if
    the scenario has neither."""
    dyn = scenario.dynamics
    plant_j2 = disturbances.j2 and not formation.j2
    if not (dyn.drag or plant_j2):
        return None
    mass, B = scenario.deputy.mass_kg, (dyn.deputy_ballistic_m2_kg, dyn.chief_ballistic_m2_kg)

    def force(r_c: Array, v_c: Array, r_d: Array, v_d: Array) -> list[float]:
        a = np.zeros(3)
        if dyn.drag:
            a += drag_acceleration(r_d, v_d, B[0]) - drag_acceleration(r_c, v_c, B[1])
        if plant_j2:
            mu = formation.mu
            a += j2_acceleration(r_d, mu, J2_EARTH, R_EARTH) - j2_acceleration(
                r_c, mu, J2_EARTH, R_EARTH
            )
        return (mass * a).tolist()

    return force


def formfly_state(
    r_c: Array,
    v_c: Array,
    r_d: Array,
    v_d: Array,
    sigma_BN: Array,
    omega_BN_B: Array,
    formation: Any,
    q_last: Array | None = None,
) -> list:
    """formfly's 13-state X (RM relative position and velocity, q̄ of BF relative to RM, ω in
    BF) from Basilisk's inertial states of chief and deputy (``SCStatesMsg``: r_BN_N,
    v_BN_N, σ_BN, ω_BN_B), in the RM frame of that chief; q̄'s sign follows ``q_last``."""
    rbk = import_basilisk()["rbk"]
    rho, rho_dot = eci_to_rm(r_c, v_c, r_d, v_d, formation.chief_acceleration(r_c))
    C_RN = np.asarray(rm_matrix(r_c, v_c))
    C_BR = np.asarray(rbk.MRP2C(np.asarray(sigma_BN, dtype=float))) @ C_RN.T  # M(q̄): RM → BF
    q = Rotation.from_matrix(C_BR.T).as_quat()  # (SciPy's matrix is Mᵀ, scalar last)
    if q_last is not None and q @ q_last < 0.0:  # (the same attitude, kept continuous)
        q = -q
    return [*rho, *rho_dot, *q, *np.asarray(omega_BN_B, dtype=float)]


class ActualThruster:
    """The deputy's thruster as it is, and the plant's step, for the loop's record
    (:class:`~formfly.simulation.FlightSoftware`'s ``plant``): formfly's plant interface
    without the integration (``name``, ``mass``, ``scale``, ``h``, ``n_sub``,
    ``thrust_direction``). Its scale and axis are ``Disturbances.thrust_scale`` and
    ``thrust_axis_body`` (a Monte Carlo run's errors; nominal by default)."""

    name = "basilisk"

    def __init__(self, scenario: Any, disturbances: Any, n_sub: int) -> None:
        self.mass = scenario.deputy.mass_kg
        self.scale = disturbances.thrust_scale
        self.axis_b = np.asarray(disturbances.thrust_axis_body, dtype=float)
        self.T, self.n_sub = scenario.attitude.T_s, n_sub
        self.h = self.T / n_sub

    def thrust_direction(self, q: Array) -> Array:
        """The actual thrust direction in RM for attitude q̄ (as formfly's plant has it)."""
        if tuple(self.axis_b) == (-1.0, 0.0, 0.0):
            return body_minus_x_axis(q)
        return attitude_matrix(q).T @ self.axis_b


class BasiliskPlant(ActualThruster):
    """The true motion of chief and deputy in Basilisk (module doc): formfly's
    :class:`~formfly.simulation.Plant` interface (``step``, and the thruster's record of
    :class:`ActualThruster`).

    Parameters
    ----------
    scenario, formation, disturbances, n_steps, T, n_sub
        As for :class:`formfly.simulation.Plant`.
    X0 : (13,) array_like
        The deputy's initial state, formfly's convention.
    """

    name = "basilisk"

    def __init__(
        self,
        scenario: Any,
        formation: Any,
        disturbances: Any,
        n_steps: int,
        T: float,
        n_sub: int,
        X0: Any,
    ) -> None:
        super().__init__(scenario, disturbances, n_sub)
        self.T, self.h = T, T / n_sub  # (the step asked for)
        bsk = import_basilisk()
        self.formation = formation
        self._extra = differential_force(scenario, formation, disturbances)
        self._ns = bsk["macros"].sec2nano
        sim = self.sim = bsk["SimulationBaseClass"].SimBaseClass()
        process = sim.CreateNewProcess("plant")
        process.addTask(sim.CreateNewTask("dynamics", self._ns(self.h)))
        self.hubs = add_formation(sim, "dynamics", scenario, formation, X0)
        self.chief, self.deputy = self.hubs.chief, self.hubs.deputy
        self.effector = self.hubs.effector
        sim.InitializeSimulation()
        self._t_ns = 0
        self._X: list | None = None
        self._q_last = np.asarray(X0[6:10], dtype=float)

    def states(self) -> tuple[Array, Array, Array, Array, Array, Array]:
        """Basilisk's inertial states now: r_c, v_c, r_d, v_d (ECI, m, m/s), σ_BN, ω_BN_B."""
        c = self.chief.scStateOutMsg.read()
        d = self.deputy.scStateOutMsg.read()
        return (np.array(c.r_BN_N), np.array(c.v_BN_N), np.array(d.r_BN_N),
                np.array(d.v_BN_N), np.array(d.sigma_BN), np.array(d.omega_BN_B))  # fmt: skip

    def state(self) -> list:
        """formfly's 13-state X of the deputy from Basilisk's states (module doc)."""
        X = formfly_state(*self.states(), self.formation, self._q_last)
        self._q_last = np.array(X[6:10])
        return X

    def _set_deputy(self, X: list) -> None:
        """Put formfly's state X into the deputy's hub (a kick applied by the loop)."""
        r_c, v_c, *_ = self.states()
        r_d, v_d = rm_to_eci(r_c, v_c, X[:3], X[3:6], self.formation.chief_acceleration(r_c))
        manager = self.deputy.dynManager
        manager.getStateObject(self.deputy.hub.nameOfHubPosition).setState(
            np.asarray(r_d).reshape(3, 1).tolist()
        )
        manager.getStateObject(self.deputy.hub.nameOfHubVelocity).setState(
            np.asarray(v_d).reshape(3, 1).tolist()
        )

    def step(self, j: int, X: list, u: float, torque: Array) -> tuple[list, float]:
        """Advance over attitude step j with thrust u (N) and torque held: (X, peak |ω|)."""
        if self._X is not None and list(X[:6]) != list(self._X[:6]):
            self._set_deputy(X)
        r_c, v_c, r_d, v_d, _, omega0 = self.states()
        self.effector.extForce_B = (self.axis_b * (u * self.scale)).reshape(3, 1).tolist()
        self.effector.extTorquePntB_B = np.asarray(torque, dtype=float).reshape(3, 1).tolist()
        if self._extra is not None:
            force = self._extra(r_c, v_c, r_d, v_d)
            self.effector.extForce_N = np.reshape(force, (3, 1)).tolist()
        self._t_ns += self._ns(self.T)
        self.sim.ConfigureStopTime(self._t_ns)
        self.sim.ExecuteSimulation()
        X_new = self.state()
        self._X = list(X_new)  # (a copy: the caller may change the X it is handed, a kick)
        peak = max(float(np.linalg.norm(omega0)), float(np.linalg.norm(X_new[10:13])))
        return X_new, peak

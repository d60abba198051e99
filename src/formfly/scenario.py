"""Scenarios: the TOML format (docs/scenario.md), loading, ``--set``, validation.

A scenario file carries its units in its key names (``a_km``, ``i_deg``, …); loading validates
every value and converts it to SI (m, s, kg, rad) in the frozen dataclasses below, which is what
the rest of formfly uses. Validation is declarative (pydantic models, strict types, no NaN or
infinity) plus the physical checks a flight-dynamics engineer would make: 0 ≤ e < 1, perigee
above the Earth's surface, positive mass, a realizable inertia tensor, a unit quaternion.

Every problem is raised as :class:`ScenarioError`, which names the key and the offending value.

Defaults: ``[chief]``, ``[target]`` and the deputy's initial relative state (``r0_m``,
``v0_mps``) define a problem and are required; every other key defaults to the paper's value
(Wu et al. 2010, §4).
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from formfly.constants import R_EARTH

Array = NDArray[np.float64]

#: Quaternions whose norm differs from 1 by at most this are normalized; worse ones rejected.
QUATERNION_NORM_TOLERANCE = 1e-3


class ScenarioError(ValueError):
    """A scenario value that is missing, of the wrong type or shape, or non-physical.

    Attributes
    ----------
    key : str
        Dotted scenario key, e.g. ``"guidance.N"``.
    value : Any
        The offending value as given.
    reason : str
        What is wrong with it.
    """

    def __init__(self, key: str, value: Any, reason: str) -> None:
        self.key = key
        self.value = value
        self.reason = reason
        super().__init__(f"{key} = {_show(value)}: {reason}")


def _show(value: Any, limit: int = 80) -> str:
    """One-line rendering of a value for an error message."""
    try:
        text = json.dumps(value, allow_nan=True, default=repr)
    except (TypeError, ValueError):
        text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ---------------------------------------------------------------------------------------------
# The file format, as written (units in the key names)
# ---------------------------------------------------------------------------------------------

_STRICT = ConfigDict(
    extra="forbid",
    strict=True,
    allow_inf_nan=False,
    frozen=True,
    validate_default=True,
    use_attribute_docstrings=True,  # each key's docstring is its reference (docs/scenario.md)
)
Positive = Annotated[float, Field(gt=0.0)]
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]


def _finite_numbers(value: Any, shape_name: str) -> Array:
    """Numbers only (no bool, no string), finite; raise ValueError with a plain message."""

    def check(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ValueError(f"expected a {shape_name} of numbers")
        if not math.isfinite(x):
            raise ValueError("must be finite (no nan or inf)")
        return float(x)

    if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
        return np.array([[check(x) for x in row] for row in value])
    if isinstance(value, list):
        return np.array([check(x) for x in value])
    return np.array(check(value))


class _Orbit(BaseModel):
    model_config = _STRICT
    a_km: Positive
    """Semi-major axis, km."""
    e: Annotated[float, Field(ge=0.0, lt=1.0)]
    """Eccentricity, 0 ≤ e < 1 (perigee above the Earth's surface)."""
    i_deg: Annotated[float, Field(ge=0.0, le=180.0)]
    """Inclination, deg."""
    raan_deg: float
    """Right ascension of the ascending node, deg."""
    argp_deg: float
    """Argument of perigee, deg."""
    mean_anomaly_deg: float
    """Mean anomaly at t = 0, deg."""


class _Deputy(BaseModel):
    model_config = _STRICT
    mass_kg: Positive = 200.0
    """Deputy mass, kg (the paper's 200 kg; constant in the plan, decreasing in the plant)."""
    inertia_kgm2: Any = Field(default_factory=lambda: [37.25, 18.32, 38.95])
    """Deputy inertia, kg m²: 3 principal moments or a symmetric 3 × 3 matrix (positive definite,
    triangle inequality).
    """
    isp_s: Positive = 400.0
    """Specific impulse of the thruster, s (propellant use)."""
    r0_m: Vector3
    """Initial relative position, RM frame (x radial, y along-track, z cross-track), m. Required."""
    v0_mps: Vector3
    """Initial relative velocity, derivative seen in RM, m/s. Required."""
    q0: Annotated[list[float], Field(min_length=4, max_length=4)] = Field(
        default_factory=lambda: [0.0, -0.8165, -0.4082, 0.4082]
    )
    """Initial attitude q̄₀, BF relative to RM, scalar last; normalized within 1e-3 of unit norm,
    refused beyond.
    """
    w0_radps: Vector3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Initial body rate relative to inertial space, body axes, rad/s."""

    @field_validator("inertia_kgm2")
    @classmethod
    def _inertia(cls, value: Any) -> list:
        J = _finite_numbers(value, "3-vector or 3x3 list")
        if J.shape == (3,):
            J = np.diag(J)
        if J.shape != (3, 3):
            raise ValueError("expected 3 principal moments or a 3x3 matrix")
        if not np.allclose(J, J.T, rtol=1e-12, atol=0.0):
            raise ValueError("inertia matrix must be symmetric")
        moments = np.linalg.eigvalsh(J)
        if moments[0] <= 0.0:
            raise ValueError("inertia must be positive definite")
        if moments[0] + moments[1] < moments[2] * (1.0 - 1e-12):
            raise ValueError("principal moments violate the triangle inequality J1 + J2 >= J3")
        return J.tolist()

    @field_validator("q0")
    @classmethod
    def _unit_quaternion(cls, q: list[float]) -> list[float]:
        norm = math.sqrt(sum(x * x for x in q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise ValueError(
                f"quaternion norm {norm:.6g} is not within {QUATERNION_NORM_TOLERANCE:g} of 1"
            )
        return [x / norm for x in q]


class _Guidance(BaseModel):
    model_config = _STRICT
    a_max_mps2: Positive = 0.002
    """Thrust acceleration bound a_max (|a_k| ≤ σ_k ≤ a_max, Eq. 23–26), m/s²."""
    omega_max_deg_s: Positive = 0.8
    """Largest turn rate of the thrust direction ω_max, deg/s: the include-angle limit ω_max Ts
    between nodes (Eq. 29–41).
    """
    Ts_s: Positive = 5.0
    """Guidance step Ts between nodes, s; a whole multiple of attitude.T_s."""
    N: Annotated[int, Field(ge=2)] = 200
    """Number of steps; the maneuver lasts t_f = N Ts. Refused (exit 2) if its program would not
    fit in memory.
    """
    box_position_m: Positive = 0.05
    """Terminal box half-width δ on each position axis, m."""
    box_velocity_mps: Positive = 0.0004
    """Terminal box half-width ξ on each velocity axis, m/s."""
    relaxation: Literal["wu2010", "none", "exact"] = "wu2010"
    """Direction-rate limit: "wu2010" (the paper's SOC relaxation, Eq. 41), "none" (no limit: the
    fuel lower bound), "exact" (successive convexification to the include-angle limit itself).
    """
    control_hold: Literal["zoh", "foh"] = "zoh"
    """Thrust between nodes: "zoh" (held, the paper's) or "foh" (linear)."""
    turn_frame: Literal["inertial", "rm"] = "inertial"
    """Frame the turn-rate limit ω_max is measured in: "inertial" (the body's own rate: the
    angle between two nodes' directions held inertially, the RM frame's rotation over the node
    counted) or "rm" (the paper's: the angle between their RM components, which a body in a
    fast-turning frame may need up to ω_max + ω_o to fly).
    """
    respect_initial_attitude: bool = False
    """Plan: keep node k within (k + ½) ω_max Ts of the initial body −x axis, so the plan can be
    flown from t = 0 (the closed loop always does).
    """
    mode: Literal["mpc", "open-loop"] = "mpc"
    """Closed loop: "mpc" (checked every Ts, re-planned when off course or out of the body's
    reach) or "open-loop" (the paper's: the first plan flown).
    """
    require_margins: bool = False
    """mpc: true refuses (exit 3) a first plan that has no room for the loop's nominal margins
    (its thrust and turn-rate reserves, aim and trim cap, derived from the scenario:
    formfly.policy); false flies with the largest share of them that has a plan
    (summary margin_scale), refusing only where no plan exists at the physical limits.
    """
    replan: Literal["event", "every-node"] = "event"
    """mpc: "event" re-plans when the active plan's predicted terminal error leaves the policy's
    band (three quarters of the box; before the trim phase, plus the error's own 1σ from the
    estimate's covariance) or a burn leaves the body's reach; "every-node" re-plans at every
    node (Ts).
    """


#: The paper's tracker (Wu et al. 2010, §4): k, G, ε for its ω_max and attitude period T.
PAPER_TRACKER = {"k": 0.06, "G": 0.02, "epsilon": 0.008, "omega_max_deg_s": 0.8, "T_s": 0.5}


def scaled_tracker_gains(omega_max_deg_s: float, T_s: float) -> dict[str, float]:
    """The paper's sliding-mode gains carried to another slew demand and attitude period.

    The tracker's error dynamics (Eq. 47–50) are normalized by the inertia already: the torque
    is J times an angular acceleration, so k (1/s), G (rad/s²) and ε (rad/s) mean the same
    for any J. What changes with the scenario is the slew demand ω_max and the period T the
    torque is held. With r = max(1, ω_max / 0.8°/s):

    * k = 0.06 r: a body faster than the paper's keeps the paper's corrective rate k δq for a
      given attitude error as a share of its ω_max (the paper's 5° error asks 0.15°/s of
      0.8°/s), so its error decays in 2/k, faster. A slower body keeps the paper's k: its
      error still decays in 33 s, the feedforward leaves it errors of a fraction of a degree,
      whose corrective rate (0.06 × 1° = 0.06°/s) stays inside even a 0.2°/s body's ω_max.
      (Slowing k with ω_max as well left such bodies lagging their plans by more than the
      re-plans' reach, re-planning at every node: ``formfly study random`` scenarios with
      ω_max Ts of about a degree);
    * ε = 0.008 r: the boundary layer the same share of the slew rate;
    * G T / ε: inside the layer ṡ = −(G/ε) s, and held for T this is stable and equally
      damped when G T/ε is the paper's (1.25).

    Parameters
    ----------
    omega_max_deg_s : float
        Largest turn rate, deg/s.
    T_s : float
        Attitude control period, s.

    Returns
    -------
    dict
        ``k`` (1/s), ``G`` (rad/s², times I), ``epsilon`` (rad/s); the paper's values at its
        0.8°/s and 0.5 s.
    """
    p = PAPER_TRACKER
    r = max(1.0, omega_max_deg_s / p["omega_max_deg_s"])
    eps = p["epsilon"] * r
    return {"k": p["k"] * r, "G": p["G"] * r * p["T_s"] / T_s, "epsilon": eps}


class _Attitude(BaseModel):
    model_config = _STRICT
    k: Positive | None = None
    """Sliding-mode gain k of the sliding surface s = ω̃ + k q̃ (Eq. 47–50), 1/s (absent: the
    paper's 0.06, raised with an ω_max above the paper's, formfly.scenario.scaled_tracker_gains).
    """
    G: Any = None
    """Sliding-mode gain matrix G: a scalar (G I), 3 diagonal entries, or a 3 × 3 positive-
    definite matrix, rad/s² (absent: the paper's 0.02, raised with ω_max and scaled with T).
    """
    epsilon: Any = None
    """Boundary-layer width ε of the saturation (scalar or one per axis), rad/s (absent: the
    paper's 0.008, raised with an ω_max above the paper's).
    """
    T_s: Positive = 0.5
    """Attitude control period T, s (the torque is held for T); divides guidance.Ts_s."""
    rate_limit: bool = False
    """Cap the sliding surface's approach rate so the body stays under ω_max (off in the paper)."""
    torque_max_Nm: Positive | None = None
    """Per-axis torque bound, N m (absent: unlimited, as in the paper)."""

    @field_validator("G")
    @classmethod
    def _gain_matrix(cls, value: Any) -> list | None:
        if value is None:
            return None
        G = _finite_numbers(value, "scalar, 3-vector or 3x3 list")
        if G.ndim == 0:
            G = G * np.eye(3)
        elif G.shape == (3,):
            G = np.diag(G)
        if G.shape != (3, 3):
            raise ValueError("expected a scalar, 3 diagonal entries or a 3x3 matrix")
        if np.any(np.linalg.eigvals(G).real <= 0.0):
            raise ValueError("gain matrix must be positive definite")
        return G.tolist()

    @field_validator("epsilon")
    @classmethod
    def _boundary_layer(cls, value: Any) -> list | None:
        if value is None:
            return None
        eps = _finite_numbers(value, "scalar or 3-vector")
        if eps.ndim == 0:
            eps = np.full(3, float(eps))
        if eps.shape != (3,):
            raise ValueError("expected a scalar or 3 values")
        if np.any(eps <= 0.0):
            raise ValueError("boundary-layer widths must be > 0")
        return eps.tolist()


NonNegative = Annotated[float, Field(ge=0.0)]


class _MonteCarlo(BaseModel):
    """Dispersions of a Monte Carlo campaign (1σ; docs/montecarlo.md says what each does)."""

    model_config = _STRICT
    nav_position_sigma_m: NonNegative = 0.0
    """Extra white error on the relative position guidance sees at each node, on top of the
    navigation estimate, m (1σ).
    """
    nav_velocity_sigma_mps: NonNegative = 0.0
    """The same on the relative velocity, m/s (1σ)."""
    nav_attitude_sigma_deg: NonNegative = 0.01
    """Attitude-knowledge error per axis at every attitude step, deg (1σ)."""
    nav_rate_sigma_deg_s: NonNegative = 0.001
    """Body-rate knowledge error per axis at every attitude step, deg/s (1σ)."""
    thrust_magnitude_sigma: Annotated[float, Field(ge=0.0, lt=0.5)] = 0.01
    """Actual thrust = commanded × (1 + σ N(0, 1)), one draw per run."""
    thrust_misalignment_sigma_deg: Annotated[float, Field(ge=0.0, le=10.0)] = 0.1
    """Thruster axis tilted off body −x by N(0, σ) about each transverse axis, per run, deg."""
    initial_attitude_sigma_deg: Annotated[float, Field(ge=0.0, le=30.0)] = 2.0
    """True initial attitude = q̄₀ turned by N(0, σ) per axis, deg."""
    initial_rate_sigma_deg_s: NonNegative = 0.01
    """True initial rate = ω₀ + N(0, σ) per axis, deg/s."""
    j2: bool = True
    """J2 in the guidance model and the plant (sets dynamics.j2)."""
    drag: bool = True
    """Differential drag in the plant (sets dynamics.drag)."""
    ballistic_sigma_fraction: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.2
    """Each spacecraft's ballistic coefficient × (1 + σ N(0, 1)), per run (floored at 5 %)."""
    sensor: Literal["truth", "relative-gps"] = "relative-gps"
    """Navigation sensor flown (navigation.sensor), unless the scenario sets navigation.sensor
    itself.
    """
    modes: Annotated[list[Literal["mpc", "open-loop"]], Field(min_length=1)] = Field(
        default_factory=lambda: ["mpc", "open-loop"]
    )
    """Guidance modes flown on each draw."""


class _Simulation(BaseModel):
    model_config = _STRICT
    step_s: Positive | None = None
    """Fixed RK4 step of the plant, s; divides attitude.T_s (absent: T / 5)."""
    plant: Literal["formfly", "basilisk"] = "formfly"
    """What integrates the true motion: formfly's compiled RK4, or Basilisk spacecraft hubs
    (``pip install formfly[basilisk]``)."""


class _Dynamics(BaseModel):
    model_config = _STRICT
    j2: bool = False
    """J2 in the dynamics model (planner, plant, navigation, desired trajectory); false is the
    paper's two-body model.
    """
    drag: bool = False
    """Differential drag in the plant only (exponential atmosphere): the guidance does not model
    it.
    """
    chief_ballistic_m2_kg: Positive = 0.01
    """Chief ballistic coefficient C_D A / m, m²/kg (with dynamics.drag)."""
    deputy_ballistic_m2_kg: Positive = 0.01
    """Deputy ballistic coefficient C_D A / m, m²/kg (with dynamics.drag)."""


class _Navigation(BaseModel):
    model_config = _STRICT
    sensor: Literal["truth", "relative-gps"] = "truth"
    """"truth": perfect knowledge (the paper's assumption); "relative-gps": relative position and
    velocity fixes through the EKF.
    """
    rate_hz: Annotated[float, Field(gt=0.0, le=100.0)] = 1.0
    """Fix rate of the relative-GPS sensor, Hz."""
    position_sigma_m: Positive = 0.02
    """1σ white noise per axis of a position fix, m (carrier-phase differential GPS)."""
    velocity_sigma_mps: Positive = 0.0005
    """1σ white noise per axis of a velocity fix, m/s."""
    process_noise_m2ps3: NonNegative = 3e-11
    """Spectral density of the white acceleration the filter's model lacks (drag, solar pressure),
    per axis, m²/s³.
    """
    thrust_sigma_fraction: Annotated[float, Field(ge=0.0, lt=0.5)] = 0.003
    """The filter's 1σ model of the thrust magnitude error, as a fraction of the thrust."""
    thrust_sigma_deg: Annotated[float, Field(ge=0.0, le=10.0)] = 0.1
    """The filter's 1σ model of the thrust direction error, deg."""
    bias_time_s: Positive = 120.0
    """Time constant of the filter's thrust-error state, s."""


class _FormationDeputy(_Deputy):
    """One deputy of a formation: the keys of ``[deputy]``, a name and its own target orbit."""

    name: Annotated[str, Field(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9_-]+$")]
    """The deputy's name (the ``deputy`` column of the output files, and its figures' file
    names): letters, digits, ``_`` and ``-``. Required, unique."""
    target: _Orbit
    """This deputy's desired natural orbit (its formation slot), classical elements at t = 0.
    Required."""


class _Formation(BaseModel):
    model_config = _STRICT
    keep_out_m: NonNegative = 20.0
    """Least distance between any two deputies at every instant, m (0: not enforced)."""
    chief_keep_out_m: NonNegative = 20.0
    """Least distance between each deputy and the chief at every instant, m (0: not enforced)."""
    plan_margin_m: NonNegative = 1.0
    """The plans keep keep_out_m + plan_margin_m at their nodes: room for the motion between
    nodes and the closed loop's tracking and navigation errors, m."""


class _ScenarioFile(BaseModel):
    model_config = _STRICT
    name: Annotated[str, Field(min_length=1)] = "scenario"
    """Scenario name, used in output folder names."""
    chief: _Orbit
    """The chief's orbit: classical elements at t = 0. Required."""
    target: _Orbit | None = None
    """The deputy's desired natural orbit, classical elements at t = 0. Required, unless
    [[deputies]] gives the deputies instead."""
    deputy: _Deputy | None = None
    """The deputy spacecraft. Required, unless [[deputies]] gives the deputies instead."""
    deputies: Annotated[list[_FormationDeputy], Field(min_length=1)] | None = None
    """Several deputies, each a table of the [deputy] keys plus ``name`` and its own
    [deputies.target] orbit (TOML: one [[deputies]] table per deputy); replaces [deputy] and
    [target]."""
    formation: _Formation = Field(default_factory=_Formation)
    """Collision avoidance between the deputies of [[deputies]]."""
    guidance: _Guidance = Field(default_factory=_Guidance)
    """The plan and the closed loop's guidance."""
    attitude: _Attitude = Field(default_factory=_Attitude)
    """The sliding-mode attitude tracker."""
    simulation: _Simulation = Field(default_factory=_Simulation)
    """The plant: what integrates the true motion, and its step."""
    dynamics: _Dynamics = Field(default_factory=_Dynamics)
    """The dynamics model and the plant's perturbations."""
    navigation: _Navigation = Field(default_factory=_Navigation)
    """Relative navigation."""
    montecarlo: _MonteCarlo = Field(default_factory=_MonteCarlo)
    """Monte Carlo dispersions (1σ)."""


# ---------------------------------------------------------------------------------------------
# The scenario in SI units, as the rest of formfly uses it
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OrbitElements:
    """Classical elements at t = 0, SI: m and rad."""

    a_m: float
    e: float
    i_rad: float
    raan_rad: float
    argp_rad: float
    mean_anomaly_rad: float

    @property
    def perigee_radius_m(self) -> float:
        """r_p = a (1 − e), m."""
        return self.a_m * (1.0 - self.e)

    @property
    def apogee_radius_m(self) -> float:
        """r_a = a (1 + e), m."""
        return self.a_m * (1.0 + self.e)


@dataclass(frozen=True)
class DeputySpec:
    """The deputy: mass properties, propulsion and initial state (RM frame, scalar-last q̄)."""

    mass_kg: float
    inertia_kgm2: Array
    isp_s: float
    r0_m: Array
    v0_mps: Array
    q0: Array
    w0_radps: Array

    @property
    def initial_state(self) -> Array:
        """The 13-state X₀ = [r₀; v₀; q̄₀; ω₀]."""
        return np.concatenate([self.r0_m, self.v0_mps, self.q0, self.w0_radps])


@dataclass(frozen=True)
class FormationMember:
    """One deputy of a formation (``[[deputies]]``): its name, spacecraft and target orbit."""

    name: str
    deputy: DeputySpec
    target: OrbitElements


@dataclass(frozen=True)
class FormationSpec:
    """Collision avoidance of a formation (``[formation]``), m (docs/formation.md)."""

    keep_out_m: float = 20.0
    chief_keep_out_m: float = 20.0
    plan_margin_m: float = 1.0


@dataclass(frozen=True)
class GuidanceSpec:
    """Planner settings (docs/guide.md, "The plan"): thrust, rate bounds, grid, terminal box. SI."""

    a_max_mps2: float
    omega_max_rad_s: float
    Ts_s: float
    N: int
    box_position_m: float
    box_velocity_mps: float
    #: Direction-rate formulation: ``wu2010`` (the paper's relaxation), ``none``, ``exact``.
    relaxation: str = "wu2010"
    #: How a_k acts between nodes: ``zoh`` (constant) or ``foh`` (linear between nodes).
    control_hold: str = "zoh"
    #: Frame of the turn-rate limit: ``inertial`` (the body's rate) or ``rm`` (the paper's).
    turn_frame: str = "inertial"
    #: First burns within reach of the initial body −x axis (ω_max per Ts of turning).
    respect_initial_attitude: bool = False
    #: Closed loop: ``mpc`` (checked every Ts, re-planned when off course or out of reach) or
    #: ``open-loop`` (fly the initial plan).
    mode: str = "mpc"
    #: ``mpc``: refuse (exit 3) a first plan that has no room for the loop's nominal margins;
    #: false flies with the largest share of them that has a plan (``margin_scale``).
    require_margins: bool = False
    #: ``mpc``: ``event`` (re-plan when off course or out of reach) or ``every-node``.
    replan: str = "event"

    @property
    def t_f_s(self) -> float:
        """Maneuver time t_f = N Ts, s."""
        return self.N * self.Ts_s

    @property
    def box(self) -> Array:
        """The terminal box's half-widths (δ, δ, δ, ξ, ξ, ξ), m and m/s: the one source for
        planner, closed loop, Monte Carlo and report."""
        return np.array([self.box_position_m] * 3 + [self.box_velocity_mps] * 3, dtype=float)


@dataclass(frozen=True)
class AttitudeSpec:
    """Sliding-mode tracker gains (Wu et al. 2010, Eq. 47–50): k, G (3×3), ε (3), period T, s."""

    k: float
    G: Array
    epsilon: Array
    T_s: float
    #: Cap the approach rate so the body stays under ω_max (off in the paper).
    rate_limit: bool = False
    #: Per-axis torque bound, N m; None: unlimited (the paper).
    torque_max_Nm: float | None = None


@dataclass(frozen=True)
class SimulationSpec:
    """Closed-loop integration: fixed RK4 step (s), None means T / 5; the plant, ``formfly`` or
    ``basilisk``."""

    step_s: float | None = None
    plant: str = "formfly"


@dataclass(frozen=True)
class DynamicsSpec:
    """The force model (``[dynamics]``): J2 in the model *and* the plant; drag in the plant only.

    Ballistic coefficients B = C_D A / m, m²/kg, for the differential drag of the plant.
    """

    j2: bool = False
    drag: bool = False
    chief_ballistic_m2_kg: float = 0.01
    deputy_ballistic_m2_kg: float = 0.01


@dataclass(frozen=True)
class NavigationSpec:
    """Relative navigation (``[navigation]``): ``truth`` or ``relative-gps`` fixes and a filter.

    σ per axis, 1σ; fixes at ``rate_hz``. The filter's model of what it does not know: a white
    acceleration of spectral density ``process_noise_m2ps3`` (m²/s³ per axis) for the forces
    its model leaves out, and the thrust's execution error, ``thrust_sigma_fraction`` of its
    magnitude and ``thrust_sigma_deg`` of its direction (1σ), which persist over a burn and
    scale with the thrust: estimated with the state as an error per unit thrust (a
    Gauss–Markov process of time constant ``bias_time_s``).
    """

    sensor: str = "truth"
    rate_hz: float = 1.0
    position_sigma_m: float = 0.02
    velocity_sigma_mps: float = 0.0005
    process_noise_m2ps3: float = 3e-11
    thrust_sigma_fraction: float = 0.003
    thrust_sigma_deg: float = 0.1
    bias_time_s: float = 120.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario in SI units.

    Build one with :func:`load_scenario`; derive variants with :meth:`with_overrides`.
    """

    name: str
    chief: OrbitElements
    target: OrbitElements
    deputy: DeputySpec
    guidance: GuidanceSpec
    attitude: AttitudeSpec
    simulation: SimulationSpec
    #: The scenario as written (file units) after overrides; the source of :meth:`with_overrides`.
    raw: dict = field(repr=False, compare=False)
    #: Where it came from: a file path or ``"<builtin>/NAME"``.
    source: str = field(default="<dict>", compare=False)
    #: Monte Carlo dispersions, in file units (the ``montecarlo.*`` keys).
    montecarlo: dict = field(default_factory=dict, compare=False)
    dynamics: DynamicsSpec = field(default_factory=DynamicsSpec)
    navigation: NavigationSpec = field(default_factory=NavigationSpec)
    #: The deputies of ``[[deputies]]`` (empty for a single ``[deputy]``; then ``deputy`` and
    #: ``target`` are the first member's).
    deputies: tuple[FormationMember, ...] = ()
    #: The keep-out distances (``[formation]``); None for a single ``[deputy]``.
    formation: FormationSpec | None = None

    @property
    def is_formation(self) -> bool:
        """Whether the scenario gives its deputies as ``[[deputies]]``."""
        return bool(self.deputies)

    @property
    def deputy_names(self) -> list[str]:
        """The deputies' names (a single ``[deputy]``: ``["deputy"]``)."""
        return [m.name for m in self.deputies] or ["deputy"]

    def require_single_deputy(self, use: str) -> None:
        """Refuse a formation where one deputy is taken (:class:`ScenarioError` on
        ``deputies``); ``use`` says what takes one and what takes all."""
        if self.is_formation:
            raise ScenarioError("deputies", f"{len(self.deputies)} deputies", use)

    def for_deputy(self, i: int) -> Scenario:
        """The single-deputy scenario of deputy i of ``[[deputies]]``: its ``[deputy]`` and
        ``[target]``, every other section shared (what one deputy's planner and loop take)."""
        if not self.is_formation:
            if i != 0:
                raise IndexError(f"a single-deputy scenario has no deputy {i}")
            return self
        raw = copy.deepcopy(self.raw)
        member = raw.pop("deputies")[i]
        raw.pop("formation", None)
        member.pop("name")
        raw["target"] = member.pop("target")
        raw["deputy"] = member
        return scenario_from_dict(raw, source=self.source)

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A new scenario with ``{"section.key": value}`` overrides applied (file units)."""
        return scenario_from_dict(apply_overrides(self.raw, overrides), source=self.source)

    def to_si_dict(self) -> dict[str, Any]:
        """Plain-JSON view in SI units (for summaries)."""

        def plain(obj: Any) -> Any:
            if isinstance(obj, np.ndarray):
                return obj.tolist()
            if hasattr(obj, "__dataclass_fields__"):
                return {k: plain(getattr(obj, k)) for k in obj.__dataclass_fields__}
            return obj

        return {
            "name": self.name,
            "chief": plain(self.chief),
            "target": plain(self.target),
            "deputy": plain(self.deputy),
            "guidance": plain(self.guidance),
            "attitude": plain(self.attitude),
            "simulation": plain(self.simulation),
            "dynamics": plain(self.dynamics),
            "navigation": plain(self.navigation),
            **(
                {"deputies": [plain(m) for m in self.deputies], "formation": plain(self.formation)}
                if self.is_formation
                else {}
            ),
        }


def _orbit_si(o: _Orbit) -> OrbitElements:
    return OrbitElements(
        a_m=o.a_km * 1e3,
        e=o.e,
        i_rad=math.radians(o.i_deg),
        raan_rad=math.radians(o.raan_deg),
        argp_rad=math.radians(o.argp_deg),
        mean_anomaly_rad=math.radians(o.mean_anomaly_deg),
    )


def _key_of(loc: tuple) -> str:
    key = ""
    for part in loc:
        if isinstance(part, int):
            key += f"[{part}]"
        elif "[" in str(part) or "function-" in str(part):
            continue  # pydantic's internal union/validator markers
        else:
            key += ("." if key else "") + str(part)
    return key or "scenario"


def _lookup(raw: Any, loc: tuple) -> Any:
    node = raw
    for part in loc:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return None
    return node


def _error_from_pydantic(exc: ValidationError, raw: dict) -> ScenarioError:
    err = exc.errors(include_url=False)[0]
    loc = tuple(err["loc"])
    key = _key_of(loc)
    kind = err["type"]
    value = err.get("input")
    if kind == "extra_forbidden":
        return ScenarioError(key, value, "unknown key")
    if kind == "missing":
        return ScenarioError(key, None, "missing required key")
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if kind in ("too_short", "too_long"):
        value = _lookup(raw, loc)
    return ScenarioError(key, value, msg[0].lower() + msg[1:])


def _divides(whole: float, part: float) -> bool:
    ratio = whole / part
    return abs(ratio - round(ratio)) < 1e-9 * max(1.0, ratio) and round(ratio) >= 1


def _check_physics(model: _ScenarioFile) -> None:
    """Checks that involve more than one key: perigee above the Earth's surface, and rates that
    nest (the attitude period divides Ts, the integration step divides the attitude period)."""
    T, Ts = model.attitude.T_s, model.guidance.Ts_s
    if Ts < T:
        raise ScenarioError(
            "guidance.Ts_s", Ts, f"is shorter than the attitude period attitude.T_s = {T}, "
            "of which it must be a whole multiple"
        )  # fmt: skip
    if not _divides(Ts, T):
        raise ScenarioError(
            "attitude.T_s", T, f"must divide guidance.Ts_s = {Ts} a whole number of times"
        )
    step = model.simulation.step_s
    if step is not None and not _divides(T, step):
        raise ScenarioError(
            "simulation.step_s", step, f"must divide attitude.T_s = {T} a whole number of times"
        )
    orbits = [("chief", model.chief), ("target", model.target)]
    orbits += [(f"deputies[{i}].target", d.target) for i, d in enumerate(model.deputies or [])]
    for section, orbit in orbits:
        if orbit is None:
            continue
        perigee_m = orbit.a_km * 1e3 * (1.0 - orbit.e)
        if perigee_m <= R_EARTH:
            # Blame a when even a circular orbit of that size would be inside the Earth.
            key, value = ("a_km", orbit.a_km) if orbit.a_km * 1e3 <= R_EARTH else ("e", orbit.e)
            raise ScenarioError(
                f"{section}.{key}",
                value,
                f"perigee radius {perigee_m / 1e3:.3f} km (a_km = {orbit.a_km}, e = {orbit.e}) "
                f"is below the Earth's surface ({R_EARTH / 1e3} km)",
            )


def _check_deputies(model: _ScenarioFile, raw: dict) -> None:
    """Either [deputy] and [target], or [[deputies]] (unique names), never both."""
    if model.deputies is None:
        for key in ("target", "deputy"):
            if getattr(model, key) is None:
                raise ScenarioError(key, None, "missing required key (or give [[deputies]])")
        if "formation" in raw:
            raise ScenarioError("formation", raw["formation"], "applies to [[deputies]] only")
        return
    for key in ("target", "deputy"):
        if getattr(model, key) is not None:
            raise ScenarioError(
                key, raw.get(key), "[[deputies]] replaces [deputy] and [target]: give one of them"
            )
    seen: set[str] = set()
    for i, d in enumerate(model.deputies):
        if d.name in seen:
            raise ScenarioError(f"deputies[{i}].name", d.name, "is the name of another deputy")
        seen.add(d.name)


def _deputy_si(d: _Deputy) -> DeputySpec:
    return DeputySpec(
        mass_kg=d.mass_kg,
        inertia_kgm2=np.array(d.inertia_kgm2, dtype=float),
        isp_s=d.isp_s,
        r0_m=np.array(d.r0_m, dtype=float),
        v0_mps=np.array(d.v0_mps, dtype=float),
        q0=np.array(d.q0, dtype=float),
        w0_radps=np.array(d.w0_radps, dtype=float),
    )


def scenario_from_dict(raw: dict, source: str = "<dict>") -> Scenario:
    """Validate a scenario given as a dict in file units (as parsed from TOML).

    Raises
    ------
    ScenarioError
        For any invalid key or value.
    """
    if not isinstance(raw, dict):
        raise ScenarioError("scenario", raw, "expected a table")
    if "deputies" in raw:  # (before the models: a [deputy] key set by --set is this mistake)
        for key in ("deputy", "target"):
            if key in raw:
                why = "[[deputies]] replaces [deputy] and [target]: set them in each [[deputies]]"
                raise ScenarioError(key, raw[key], why)
    try:
        model = _ScenarioFile.model_validate(raw)
    except ValidationError as exc:
        raise _error_from_pydantic(exc, raw) from None
    _check_deputies(model, raw)
    _check_physics(model)
    g, att = model.guidance, model.attitude
    gains = scaled_tracker_gains(g.omega_max_deg_s, att.T_s)  # (for the gains not given)
    members = tuple(
        FormationMember(d.name, _deputy_si(d), _orbit_si(d.target)) for d in model.deputies or ()
    )
    if members:
        deputy, target = members[0].deputy, members[0].target
    else:
        deputy, target = _deputy_si(model.deputy), _orbit_si(model.target)
    return Scenario(
        name=model.name,
        chief=_orbit_si(model.chief),
        target=target,
        deputy=deputy,
        deputies=members,
        formation=FormationSpec(**model.formation.model_dump()) if members else None,
        guidance=GuidanceSpec(
            a_max_mps2=g.a_max_mps2,
            omega_max_rad_s=math.radians(g.omega_max_deg_s),
            Ts_s=g.Ts_s,
            N=g.N,
            box_position_m=g.box_position_m,
            box_velocity_mps=g.box_velocity_mps,
            relaxation=g.relaxation,
            control_hold=g.control_hold,
            turn_frame=g.turn_frame,
            respect_initial_attitude=g.respect_initial_attitude,
            mode=g.mode,
            require_margins=g.require_margins,
            replan=g.replan,
        ),
        attitude=AttitudeSpec(
            k=att.k if att.k is not None else gains["k"],
            G=np.array(att.G, dtype=float) if att.G is not None else gains["G"] * np.eye(3),
            epsilon=(
                np.array(att.epsilon, dtype=float)
                if att.epsilon is not None
                else np.full(3, gains["epsilon"])
            ),
            T_s=att.T_s,
            rate_limit=att.rate_limit,
            torque_max_Nm=att.torque_max_Nm,
        ),
        simulation=SimulationSpec(step_s=model.simulation.step_s, plant=model.simulation.plant),
        montecarlo=model.montecarlo.model_dump(),
        dynamics=DynamicsSpec(**model.dynamics.model_dump()),
        navigation=NavigationSpec(**model.navigation.model_dump()),
        raw=copy.deepcopy(raw),
        source=source,
    )


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one ``section.key=value`` override; the value is a TOML value, else a string.

    >>> parse_override("guidance.N=140")
    ('guidance.N', 140)
    """
    key, sep, value_text = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError("--set", text, "expected section.key=value")
    try:
        value = tomllib.loads(f"v = {value_text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = value_text.strip()
    return key, value


def apply_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    """A deep copy of ``raw`` with dotted-key overrides set (file units)."""
    out = copy.deepcopy(raw)
    for key, value in overrides.items():
        parts = key.split(".")
        if len(parts) > 2 or not all(parts):
            raise ScenarioError(key, value, "override keys are 'key' or 'section.key'")
        node = out
        if len(parts) == 2:
            section = node.setdefault(parts[0], {})
            if not isinstance(section, dict):
                raise ScenarioError(key, value, f"'{parts[0]}' is not a section")
            node = section
        node[parts[-1]] = value
    return out


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with formfly."""
    folder = resources.files("formfly") / "scenarios"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def _read_toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("scenario", source, f"not valid TOML ({exc})") from None


def load_scenario(
    scenario: str | Path | dict = "wu2010", overrides: dict[str, Any] | list[str] | None = None
) -> Scenario:
    """Load and validate a scenario by shipped name, file path or dict.

    Parameters
    ----------
    scenario : str, Path or dict
        ``"wu2010"`` (or another name from :func:`builtin_scenarios`), a path to a TOML file, or
        a dict in file units.
    overrides : dict or list of str, optional
        ``{"guidance.N": 140}`` or ``["guidance.N=140"]`` (the CLI's ``--set``).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Unreadable file, invalid TOML, unknown key, wrong type or shape, non-physical value.
    """
    if isinstance(scenario, dict):
        raw, source = scenario, "<dict>"
    else:
        name = str(scenario)
        path = Path(name)
        if path.suffix != ".toml" and path.name == name and name in builtin_scenarios():
            source = f"<builtin>/{name}"
            text = (resources.files("formfly") / "scenarios" / f"{name}.toml").read_text("utf-8")
        else:
            source = str(path)
            try:
                text = path.read_text(encoding="utf-8")
            except FileNotFoundError:
                known = ", ".join(builtin_scenarios())
                raise ScenarioError(
                    "scenario", name, f"no such file or shipped scenario (shipped: {known})"
                ) from None
            except (OSError, UnicodeDecodeError) as exc:
                reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
                raise ScenarioError("scenario", name, f"cannot read file ({reason})") from None
        raw = _read_toml(text, source)
    if overrides:
        if isinstance(overrides, list):
            overrides = dict(parse_override(item) for item in overrides)
        raw = apply_overrides(raw, overrides)
    return scenario_from_dict(raw, source=source)


# ---------------------------------------------------------------------------------------------
# The reference of every key, generated from the models above (docs/scenario.md)
# ---------------------------------------------------------------------------------------------
def _bounds(metadata: list) -> str:
    text = ""
    for meta in metadata:
        for inner in getattr(meta, "metadata", [meta]):  # a FieldInfo inside an Annotated
            for attr, sign in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤")):
                if getattr(inner, attr, None) is not None:
                    text += f", {sign} {getattr(inner, attr):g}"
    return text


def _type_words(ann: Any, metadata: list) -> str:
    """A key's type and bounds, in words: 'number, > 0', 'integer, ≥ 2', 'one of …'."""
    import types
    import typing

    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if origin is typing.Annotated:
        return _type_words(args[0], [*metadata, *args[1:]])
    if origin is Literal:
        return "one of " + ", ".join(json.dumps(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        kinds = [a for a in args if a is not type(None)]
        return _type_words(kinds[0], metadata) + (" or absent" if len(kinds) < len(args) else "")
    if origin is list:
        lengths = [getattr(m, "max_length", None) for m in metadata if getattr(m, "max_length", 0)]
        inner = _type_words(args[0], [])
        count = f"{lengths[0]} " if lengths else ""
        plural = {"number": "numbers"}.get(inner, inner)
        return f"list of {count}{plural}" + ("" if lengths else ", at least one")
    names = {float: "number", int: "integer", bool: "true or false", str: "string"}
    if ann is Any:
        return "number or list"
    return names.get(ann, getattr(ann, "__name__", str(ann))) + _bounds(metadata)


def _type_text(field: Any) -> str:
    return _type_words(field.annotation, list(field.metadata))


def _default_text(field: Any) -> str:
    from pydantic_core import PydanticUndefined

    if field.default_factory is not None:
        value = field.default_factory()
    elif field.default is PydanticUndefined:
        return "required"
    else:
        value = field.default
    if value is None:
        return "absent"
    return json.dumps(value)


def _model_of(ann: Any) -> Any:
    """A section's model, its Optional stripped (``[target]``, ``[deputy]``)."""
    import types
    import typing

    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        kinds = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(kinds) == 1:
            return kinds[0]
    return ann


def key_reference() -> list[dict[str, str]]:
    """Every scenario key: ``key``, ``type``, ``default``, ``meaning`` (its docstring), in the
    order of the file format; generated from the validation models, so it cannot drift."""
    rows = []
    for section, info in _ScenarioFile.model_fields.items():
        model = _model_of(info.annotation)
        if section == "deputies":
            rows.append({"key": "[[deputies]]", "type": "array of tables", "default": "absent",
                         "meaning": info.description})  # fmt: skip
            for key in ("name", "target"):
                sub = _FormationDeputy.model_fields[key]
                rows.append({
                    "key": f"deputies[].{key}", "type": "table" if key == "target" else
                    _type_text(sub), "default": _default_text(sub),
                    "meaning": (sub.description or "") + (
                        " Keys: those of [target]." if key == "target" else ""),
                })  # fmt: skip
            rows.append({"key": "deputies[].…", "type": "", "default": "",
                         "meaning": "Every key of [deputy], with its default."})  # fmt: skip
            continue
        if isinstance(model, type) and issubclass(model, BaseModel):
            rows.append(
                {"key": f"[{section}]", "type": "table", "default": "", "meaning": info.description}
            )  # fmt: skip
            for key, sub in model.model_fields.items():
                rows.append({
                    "key": f"{section}.{key}", "type": _type_text(sub),
                    "default": _default_text(sub), "meaning": sub.description or "",
                })  # fmt: skip
        else:
            rows.append({
                "key": section, "type": _type_text(info), "default": _default_text(info),
                "meaning": info.description or "",
            })  # fmt: skip
    for row in rows:
        row["meaning"] = " ".join((row["meaning"] or "").split())
    return rows


def key_reference_markdown() -> str:
    """:func:`key_reference` as a Markdown table (the body of docs/scenario.md)."""
    lines = ["| key | type | default | meaning |", "| --- | --- | --- | --- |"]
    for r in key_reference():
        key = f"**`{r['key']}`**" if r["type"] == "table" else f"`{r['key']}`"
        plain = r["default"] in ("", "required", "absent")
        default = r["default"] if plain else f"`{r['default']}`"
        meaning = r["meaning"].replace("|", "\\|")
        lines.append(f"| {key} | {r['type']} | {default} | {meaning} |")
    return "\n".join(lines) + "\n"


KEYS_BEGIN = "<!-- scenario-keys: generated by formfly.scenario.update_key_reference -->"
KEYS_END = "<!-- end of scenario-keys -->"


def update_key_reference(path: str | Path) -> bool:
    """Rewrite the table between :data:`KEYS_BEGIN` and :data:`KEYS_END` in ``path``
    (docs/scenario.md) from :func:`key_reference_markdown`; whether it changed."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    head, rest = text.split(KEYS_BEGIN, 1)
    _, tail = rest.split(KEYS_END, 1)
    new = f"{head}{KEYS_BEGIN}\n{key_reference_markdown()}{KEYS_END}{tail}"
    path.write_text(new, encoding="utf-8")
    return new != text

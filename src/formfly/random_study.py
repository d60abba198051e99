"""The ``random`` study: closed-loop runs over randomly drawn scenarios (``formfly study random``).

Each scenario is drawn by :func:`random_scenario` from a generator seeded by (campaign seed, run
index) (:func:`formfly.montecarlo.run_seed`), so that every one is reproducible on its own and
does not depend on the executor; it is reported as the ``--set`` keys that reproduce it with
``formfly run``. Each is flown in closed loop by :func:`formfly.simulation.simulate` (the
scenario's ``guidance.mode``, its navigation; no dispersion) and classed:

=========================  ========================================================================
class                      meaning
=========================  ========================================================================
``landed``                 all six axes in the terminal box, flown with the nominal margins
``landed_reduced_margins`` landed, the run summary's ``margin_scale`` < 1 (the loop flew with
                           reduced margins)
``refused``                the loop's first plan is infeasible (:class:`~formfly.simulation.
                           InfeasiblePlan`): not flown, the row says why
``missed``                 flown, ended outside the box
``failed``                 anything else: the first plan's solver gave no answer, or an exception
                           (the row holds its message; the campaign goes on)
=========================  ========================================================================
"""

from __future__ import annotations

import math
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formfly.campaign import Campaign
from formfly.constants import MU_EARTH, R_EARTH
from formfly.core.attitude import body_minus_x_axis
from formfly.core.orbit import eci_to_rm, kepler_propagate
from formfly.core.roe import roe_to_elements
from formfly.scenario import Scenario, apply_overrides, scenario_from_dict

#: The study's name (``formfly study random``).
NAME = "random"
#: Default number of scenarios (``--runs``).
DEFAULT_RUNS = 100

# -- the ranges (random_scenario's docstring says why) -----------------------------------------
#: Chief semi-major axis, km: low LEO to GEO (log-uniform).
A_KM = (6700.0, 42164.0)
#: Chief eccentricity bound, and its perigee radius floor (R_E + 300 km), km.
E_MAX = 0.3
PERIGEE_MIN_KM = R_EARTH / 1e3 + 300.0
#: Chief inclination, deg (uniform; the ROE are singular at 0° and 180°).
I_DEG = (1.0, 179.0)
#: The target's relative orbit: its largest distance from the chief over an orbit, m
#: (log-uniform), and its least cross-track share (max |z| / size).
RELATIVE_SIZE_M = (100.0, 2000.0)
CROSS_TRACK_MIN = 0.1
#: The deputy's initial distance from the chief, m (log-uniform), and speed bound, m/s.
R0_M = (100.0, 3000.0)
V0_MAX_MPS = 0.3
#: Thrust acceleration bound, m/s², and thrust-direction rate bound, deg/s (log-uniform).
A_MAX_MPS2 = (3e-4, 3e-2)
OMEGA_MAX_DEG_S = (0.2, 5.0)
#: Guidance step, s (log-uniform, rounded to a whole multiple of attitude.T_s = 0.5 s).
TS_S = (0.5, 20.0)
ATTITUDE_T_S = 0.5
#: Deputy mass, kg (log-uniform), and the paper's 200 kg deputy the inertia is scaled from.
MASS_KG = (20.0, 2000.0)
PAPER_MASS_KG = 200.0
PAPER_INERTIA_KGM2 = (37.25, 18.32, 38.95)
#: Each edge of the deputy's equivalent box is scaled by a log-uniform factor within this
#: ratio either way (then the volume restored): its aspect.
ASPECT = 1.5
#: Initial body rate bound, deg/s.
W0_MAX_DEG_S = 1.0
#: Terminal box half-widths: position, m, and velocity, m/s (log-uniform).
BOX_POSITION_M = (0.01, 0.5)
BOX_VELOCITY_MPS = (1e-4, 5e-3)
#: The flown horizon N = ⌈f N_min⌉, f uniform in this range.
HORIZON_FACTOR = (1.1, 2.0)
#: The longest horizon flown (a run's cost grows with N: see random_scenario), and the
#: shortest N_min kept (the loop's trim phase is its last 6 nodes).
N_MAX = 1500
N_MIN_FLOOR = 20
#: Guidance steps drawn per scenario before the scenario itself is drawn again, and the
#: scenarios drawn before giving up.
TS_DRAWS = 4
SCENARIO_DRAWS = 40
#: Samples per orbit of the target's relative orbit (its size and cross-track share).
ORBIT_SAMPLES = 1440

#: The keys random_scenario draws, in column order.
KEYS = (
    "name",
    "chief.a_km", "chief.e", "chief.i_deg", "chief.raan_deg", "chief.argp_deg",
    "chief.mean_anomaly_deg",
    "target.a_km", "target.e", "target.i_deg", "target.raan_deg", "target.argp_deg",
    "target.mean_anomaly_deg",
    "deputy.mass_kg", "deputy.inertia_kgm2", "deputy.r0_m", "deputy.v0_mps", "deputy.q0",
    "deputy.w0_radps",
    "guidance.a_max_mps2", "guidance.omega_max_deg_s", "guidance.Ts_s", "guidance.N",
    "guidance.box_position_m", "guidance.box_velocity_mps",
    "attitude.T_s",
)  # fmt: skip
_VECTOR_SIZE = {
    "deputy.inertia_kgm2": 3, "deputy.r0_m": 3, "deputy.v0_mps": 3, "deputy.q0": 4,
    "deputy.w0_radps": 3,
}  # fmt: skip
ROE_COLUMNS = tuple(f"roe_{c}_m" for c in ("da", "dlambda", "dex", "dey", "dix", "diy"))


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _unit(rng: np.random.Generator) -> np.ndarray:
    """A direction uniform on the sphere (isotropic normals, normalized)."""
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def _wrap_deg(angle_rad: float) -> float:
    return float(math.degrees(angle_rad) % 360.0)


def relative_orbit(chief_oe: np.ndarray, target_oe: np.ndarray, samples: int = ORBIT_SAMPLES):
    """The target's two-body motion relative to the chief over one chief period, RM frame, m.

    Parameters
    ----------
    chief_oe, target_oe : (6,) array_like
        [a (m), e, i, Ω, ω, M (rad)] at t = 0.
    samples : int
        Times over the period (uniform in time).

    Returns
    -------
    (samples, 3) ndarray
        RM positions (x radial, y along-track, z cross-track), m.
    """
    t = np.linspace(0.0, 2.0 * math.pi * math.sqrt(chief_oe[0] ** 3 / MU_EARTH), samples)
    rc, vc = kepler_propagate(MU_EARTH, *chief_oe, t)
    rt, vt = kepler_propagate(MU_EARTH, *target_oe, t)
    return eci_to_rm(rc, vc, rt, vt)[0]


def _size(rho: np.ndarray) -> tuple[float, float]:
    """Largest distance from the chief, and largest cross-track |z|, m."""
    return float(np.max(np.linalg.norm(rho, axis=1))), float(np.max(np.abs(rho[:, 2])))


@dataclass(frozen=True)
class RandomDraw:
    """One drawn scenario: its ``--set`` keys and what was found on the way."""

    keys: dict[str, Any]  #: the ``--set`` keys (file units), :data:`KEYS`
    n_min: int  #: shortest horizon at the drawn Ts with a plan the body can fly (from q̄₀)
    horizon_factor: float  #: the drawn f; N = ⌈f N_min⌉
    scenario_draws: int  #: scenarios drawn until this one (1: the first)
    ts_draws: int  #: guidance steps drawn for this scenario
    roe_m: tuple[float, ...]  #: the target's ROE, a × [δa, δλ, δe_x, δe_y, δi_x, δi_y], m
    relative_size_m: float  #: the target's largest distance from the chief over an orbit
    cross_track_m: float  #: its largest cross-track |z| over an orbit
    #: shortest horizon with a plan of the paper's relaxation (Eq. 41), flyable or not
    n_min_relaxed: int = 0
    probes: int = 0  #: feasibility probes of the horizon searches
    draw_time_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


def _plane_vector(rng: np.random.Generator, lo: float, hi: float) -> np.ndarray:
    """A 2-vector of norm uniform in [lo, hi] and phase uniform in [0, 2π)."""
    norm, phase = rng.uniform(lo, hi), rng.uniform(0.0, 2.0 * math.pi)
    return norm * np.array([math.cos(phase), math.sin(phase)])


def _draw_orbit_keys(
    rng: np.random.Generator,
) -> tuple[dict[str, Any], np.ndarray, tuple[float, ...], float, float]:
    """The chief's elements and the target's, from ROE of a drawn size and shape."""
    a_m = _log_uniform(rng, *A_KM) * 1e3
    e = float(rng.uniform(0.0, min(E_MAX, 1.0 - PERIGEE_MIN_KM * 1e3 / a_m)))
    i = math.radians(rng.uniform(*I_DEG))
    raan, argp, m = (float(v) for v in rng.uniform(0.0, 2.0 * math.pi, 3))
    chief = np.array([a_m, e, i, raan, argp, m])
    size = _log_uniform(rng, *RELATIVE_SIZE_M)
    while True:  # the shape: δa = 0, δλ, δe and δi (the δi part at least a quarter of δe's)
        de, di = _plane_vector(rng, 0.0, 1.0), _plane_vector(rng, 0.25, 1.0)
        shape = np.array([0.0, rng.uniform(-1.0, 1.0), *de, *di])
        roe = shape * size
        for _ in range(4):  # scaled to the drawn size; its map is linear to ~size / a
            rho = relative_orbit(chief, roe_to_elements(chief, roe))
            roe = roe * size / _size(rho)[0]
        target = roe_to_elements(chief, roe)
        got, z = _size(relative_orbit(chief, target))
        if RELATIVE_SIZE_M[0] <= got <= RELATIVE_SIZE_M[1] and z >= CROSS_TRACK_MIN * got:
            break
    keys: dict[str, Any] = {}
    for prefix, oe in (("chief", chief), ("target", target)):
        keys |= {
            f"{prefix}.a_km": float(oe[0] / 1e3),
            f"{prefix}.e": float(oe[1]),
            f"{prefix}.i_deg": float(math.degrees(oe[2])),
            f"{prefix}.raan_deg": _wrap_deg(oe[3]),
            f"{prefix}.argp_deg": _wrap_deg(oe[4]),
            f"{prefix}.mean_anomaly_deg": _wrap_deg(oe[5]),
        }
    return keys, chief, tuple(float(v) for v in roe), got, z


def _inertia(rng: np.random.Generator, mass: float) -> list[float]:
    """Principal moments of a uniform-density box of this mass: the paper's deputy's box (its
    edges from its moments), its volume ∝ mass (so I ∝ m^(5/3)), each edge × a log-uniform
    factor in [1/ASPECT, ASPECT] and the volume restored. Any box keeps the triangle
    inequality (I_x + I_y − I_z = m c²/6 > 0)."""
    ix, iy, iz = PAPER_INERTIA_KGM2
    # I_x = m (b² + c²)/12, I_y = m (a² + c²)/12, I_z = m (a² + b²)/12
    sq = 6.0 / PAPER_MASS_KG * np.array([iy + iz - ix, ix + iz - iy, ix + iy - iz])
    u = rng.uniform(-math.log(ASPECT), math.log(ASPECT), 3)
    sq = sq * np.exp(2.0 * (u - u.mean())) * (mass / PAPER_MASS_KG) ** (2.0 / 3.0)
    a2, b2, c2 = sq
    return [float(mass * (b2 + c2) / 12), float(mass * (a2 + c2) / 12),
            float(mass * (a2 + b2) / 12)]  # fmt: skip


def _horizon_estimate_s(scn: Scenario) -> float:
    """A rough maneuver time, s: a double integrator's, from rest-to-rest over the initial
    position error plus cancelling the initial velocity error, at a_max (orbital motion and the
    turns left out); the horizon search starts from half of it."""
    from formfly.geometry import Formation

    r_d, v_d = Formation.from_scenario(scn).desired_state(0.0)
    a = scn.guidance.a_max_mps2
    dr = float(np.linalg.norm(scn.deputy.r0_m - r_d))
    dv = float(np.linalg.norm(scn.deputy.v0_mps - v_d))
    return dv / a + 2.0 * math.sqrt(dr / a)


def feasible(scn: Scenario, n: int, formation: Any = None) -> bool:
    """Whether a plan of ``n`` steps exists at the physical limits from the initial attitude.

    One linearization (``Planner.feasible_once``: about the natural motion, or where that is
    infeasible, about a flight that reaches the target), the first thrust
    within reach of q̄₀ (``respect_initial_attitude``), zero-order hold (the MPC's).

    Parameters
    ----------
    scn : Scenario
        The scenario; its ``guidance.N`` is replaced by ``n``.
    n : int
        Number of steps of the probe (≥ 2).
    formation : Formation, optional
        The dynamics model (default: the scenario's), shared by the probes of one search.

    Returns
    -------
    bool
    """
    from formfly.guidance.planner import Planner, PlanOptions

    probe = Planner(
        scn.with_overrides({"guidance.N": int(n)}),
        respect_initial_attitude=True,
        hold="zoh",
        options=PlanOptions(diagnose=False, suggest_horizon=False),
        formation=formation,
    )
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    return probe.feasible_once(x0, body_minus_x_axis(scn.deputy.q0), cached=False)


#: The horizons a draw's N_min can be (draw_random_scenario's ``horizon``).
HORIZONS = ("flyable", "relaxed")
#: Passes of the exact formulation in a flyability probe (:func:`flyable`). A horizon the
#: body can fly settles in a few (run 1 of seed 1 at N = 396: its relaxed plan has a turn out
#: of reach, its exact plan none after 2 passes); one it cannot keeps about as many at every
#: pass (N = 394: 13 out of reach in the relaxed plan, 11 after 30 exact passes, 14–15 pairs
#: over the limit at each), and a probe that is not flyable is the costly one.
#: The search's answer is the shortest horizon found flyable so: a horizon flyable only
#: after more passes is counted as not flyable, and the drawn N is longer for it.
FLYABLE_EXACT_PASSES = 10


def turns_out_of_reach(planner: Any, plan: Any, d0: np.ndarray) -> int:
    """How many burns of ``plan`` (one of ``planner``'s, from node 0) a body turning at ω_max
    cannot point at in time: the chain of turns from ``d0`` to the first burn and from each
    burn to the next, at ω_max Ts per node, in the planner's turn frame
    (:meth:`~formfly.guidance.planner.Planner.unflyable_turns`). Burns are the nodes above the
    planner's own ``include_angle_threshold``; a turn within the program's narrowest cone
    (:data:`~formfly.guidance.program.MIN_CONE`, 1e-3 rad) of the limit is one the exact
    formulation's reachable cones themselves admit, so it counts as flown."""
    from formfly.guidance.program import MIN_CONE

    g = planner.scenario.guidance
    growth = g.omega_max_rad_s * g.Ts_s
    return planner.unflyable_turns(plan.a, d0, 0, growth, planner.threshold, MIN_CONE)


def flyable(scn: Scenario, n: int, formation: Any = None) -> bool:
    """Whether a plan of ``n`` steps exists at the physical limits that a body turning at
    ω_max can fly.

    :func:`feasible` first. The paper's relaxation bounds a turn through σ, not |a| (Eq. 41),
    so its plan may turn between two burns faster than ω_max (measured on the slow bodies of
    the random study: 40° in one 15 s node at 0.25°/s, on a burn of 0.17 a_max): the plan is
    made (successive linearization) and its turns counted (:func:`turns_out_of_reach`); if
    any is out of reach, the exact formulation (the include angle itself bounded, successive
    convexification, from that plan) is asked, and its plan must have none.

    Parameters
    ----------
    scn : Scenario
        The scenario; its ``guidance.N`` is replaced by ``n``.
    n : int
        Number of steps of the probe (≥ 2).
    formation : Formation, optional
        The dynamics model (default: the scenario's), shared by the probes of one search.

    Returns
    -------
    bool
    """
    from formfly.guidance.planner import Planner, PlanOptions

    if not feasible(scn, n, formation):
        return False
    probe = scn.with_overrides({"guidance.N": int(n)})
    x0 = np.r_[scn.deputy.r0_m, scn.deputy.v0_mps]
    d0 = body_minus_x_axis(scn.deputy.q0)
    quiet = PlanOptions(diagnose=False, suggest_horizon=False)
    relaxed = Planner(probe, respect_initial_attitude=True, hold="zoh", options=quiet,
                      formation=formation)  # fmt: skip
    plan = relaxed.plan(x0, d0)
    if plan.a is None:
        return False
    if turns_out_of_reach(relaxed, plan, d0) == 0:
        return True
    twin = Planner(
        probe,
        formulation="exact",
        respect_initial_attitude=True,
        hold="zoh",
        options=PlanOptions(
            diagnose=False,
            suggest_horizon=False,
            exact_any_solver=True,
            max_iterations=FLYABLE_EXACT_PASSES,
        ),
        formation=formation,
    )
    answer = twin.plan(x0, d0, reference=plan.a)
    return answer.a is not None and turns_out_of_reach(twin, answer, d0) == 0


def shortest_horizon(
    scn: Scenario, n_cap: int, n_start: int | None = None, counter: list[int] | None = None
) -> int | None:
    """The smallest N ≤ ``n_cap`` at the scenario's Ts for which :func:`feasible` holds.

    From ``n_start`` (default: half the double-integrator estimate): halving while feasible,
    else doubling until feasible, then bisection, so that N_min is feasible and N_min − 1 was
    probed infeasible (N = 1 counts as infeasible: guidance.N ≥ 2).

    Parameters
    ----------
    scn : Scenario
    n_cap : int
        The longest horizon probed.
    n_start : int, optional
        The first probe.
    counter : list of one int, optional
        Incremented once per probe.

    Returns
    -------
    int or None
        N_min, or None if ``n_cap`` is not feasible.
    """
    from formfly.geometry import Formation

    formation = Formation.from_scenario(scn)
    ts = scn.guidance.Ts_s

    def ok(n: int) -> bool:
        if counter is not None:
            counter[0] += 1
        return n >= 2 and feasible(scn, n, formation)

    if n_start is None:
        n_start = int(0.5 * _horizon_estimate_s(scn) / ts)
    n_start = min(max(n_start, 2), n_cap)
    if ok(n_start):
        lo, hi = n_start // 2, n_start
        while lo >= 2 and ok(lo):
            lo, hi = lo // 2, lo
        lo = max(lo, 1)
    else:
        lo, hi = n_start, min(2 * n_start, n_cap)
        while not ok(hi):
            if hi >= n_cap:
                return None
            lo, hi = hi, min(2 * hi, n_cap)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def shortest_flyable_horizon(
    scn: Scenario, n_cap: int, n_from: int, counter: list[int] | None = None
) -> int | None:
    """The smallest N in [``n_from``, ``n_cap``] for which :func:`flyable` holds.

    ``n_from`` is the relaxation's N_min (:func:`shortest_horizon`): no shorter horizon has a
    plan at all. Galloping from it (n_from + 1, + 2, + 4, …), then bisection, so that N_min is
    flyable and N_min − 1 was probed not flyable (or is under ``n_from``). Most scenarios fly
    within a few nodes of the relaxation's N_min, and a probe that is not flyable is the
    costly one (every pass of the exact formulation), so the search probes near it first.

    Parameters
    ----------
    scn : Scenario
    n_cap : int
        The longest horizon probed.
    n_from : int
        The first probe: the relaxation's shortest horizon.
    counter : list of one int, optional
        Incremented once per probe.

    Returns
    -------
    int or None
        N_min, or None if no horizon up to ``n_cap`` is flyable.
    """
    from formfly.geometry import Formation

    formation = Formation.from_scenario(scn)

    def ok(n: int) -> bool:
        if counter is not None:
            counter[0] += 1
        return flyable(scn, n, formation)

    if ok(n_from):
        return n_from
    lo, step = n_from, 1
    while True:
        hi = min(n_from + step, n_cap)
        if hi <= lo:
            return None
        if ok(hi):
            break
        lo, step = hi, 2 * step
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def _base_raw(base: Scenario | dict | str | None) -> dict:
    from formfly.scenario import load_scenario

    if isinstance(base, Scenario):
        return base.raw
    return load_scenario("wu2010" if base is None else base).raw


def draw_random_scenario(
    rng: np.random.Generator,
    base: Scenario | dict | str | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    n_max: int = N_MAX,
    name: str = "random",
    horizon: str = "flyable",
) -> RandomDraw:
    """One scenario drawn by :func:`random_scenario`, with what was found on the way.

    Parameters
    ----------
    rng, base, overrides, n_max
        As :func:`random_scenario`.
    name : str
        The drawn ``name`` key (the study's: ``random-<seed>-<run>``).
    horizon : {"flyable", "relaxed"}
        Which N_min the horizon is drawn from: the shortest a body turning at ω_max can fly
        (:func:`shortest_flyable_horizon`, the study's), or the paper's relaxation's
        (:func:`shortest_horizon` alone: the same keys, faster, but a slow body may be drawn
        under every horizon it can fly).

    Returns
    -------
    RandomDraw

    Raises
    ------
    RuntimeError
        No scenario of :data:`SCENARIO_DRAWS` had a horizon in range.
    """
    if horizon not in HORIZONS:
        raise ValueError(f"horizon must be one of {HORIZONS}, not {horizon!r}")
    start = time.perf_counter()
    raw = _base_raw(base)
    user = dict(overrides or {})
    probes = [0]
    for scenario_draw in range(1, SCENARIO_DRAWS + 1):
        keys, _, roe, size, z = _draw_orbit_keys(rng)
        keys["name"] = name
        d = _log_uniform(rng, *R0_M)
        keys["deputy.r0_m"] = [float(v) for v in d * _unit(rng)]
        keys["deputy.v0_mps"] = [float(v) for v in rng.uniform(0.0, V0_MAX_MPS) * _unit(rng)]
        mass = _log_uniform(rng, *MASS_KG)
        keys["deputy.mass_kg"] = mass
        keys["deputy.inertia_kgm2"] = _inertia(rng, mass)
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        keys["deputy.q0"] = [float(v) for v in (-q if q[3] < 0 else q)]
        w0 = math.radians(rng.uniform(0.0, W0_MAX_DEG_S))
        keys["deputy.w0_radps"] = [float(v) for v in w0 * _unit(rng)]
        keys["guidance.a_max_mps2"] = _log_uniform(rng, *A_MAX_MPS2)
        keys["guidance.omega_max_deg_s"] = _log_uniform(rng, *OMEGA_MAX_DEG_S)
        keys["guidance.box_position_m"] = _log_uniform(rng, *BOX_POSITION_M)
        keys["guidance.box_velocity_mps"] = _log_uniform(rng, *BOX_VELOCITY_MPS)
        keys["attitude.T_s"] = ATTITUDE_T_S
        factor = float(rng.uniform(*HORIZON_FACTOR))
        n_cap = int(n_max // factor)
        for ts_draw in range(1, TS_DRAWS + 1):
            steps = round(_log_uniform(rng, *TS_S) / ATTITUDE_T_S)
            keys["guidance.Ts_s"] = max(steps, 1) * ATTITUDE_T_S
            keys["guidance.N"] = 2
            scn = scenario_from_dict(apply_overrides(raw, {**keys, **user}))
            n_start = int(0.5 * _horizon_estimate_s(scn) / scn.guidance.Ts_s)
            if n_start > n_cap:
                continue  # far too long at this Ts even by the estimate: no probe
            n_relaxed = shortest_horizon(scn, n_cap, n_start, probes)
            if n_relaxed is None or n_relaxed < N_MIN_FLOOR:
                continue
            n_min = n_relaxed
            if horizon == "flyable":
                n_min = shortest_flyable_horizon(scn, n_cap, n_relaxed, probes)
            if n_min is None:
                continue
            keys["guidance.N"] = math.ceil(factor * n_min)
            return RandomDraw(
                keys={k: keys[k] for k in KEYS},
                n_min=n_min,
                n_min_relaxed=n_relaxed,
                horizon_factor=factor,
                scenario_draws=scenario_draw,
                ts_draws=ts_draw,
                roe_m=roe,
                relative_size_m=size,
                cross_track_m=z,
                probes=probes[0],
                draw_time_s=time.perf_counter() - start,
            )
    raise RuntimeError(
        f"no scenario of {SCENARIO_DRAWS} drawn had a feasible horizon N_min in "
        f"[{N_MIN_FLOOR}, N_max / f] with N_max = {n_max}"
    )


def random_scenario(
    rng: np.random.Generator,
    base: Scenario | dict | str | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    n_max: int = N_MAX,
    horizon: str = "flyable",
) -> dict[str, Any]:
    """A random scenario as the ``--set`` keys that give it (file units), deterministic in ``rng``.

    Every physically meaningful key of a single-deputy scenario is drawn; the other keys
    (attitude-controller gains, navigation, dynamics, the thruster's I_sp) are the base
    scenario's, and ``overrides`` (the user's ``--set``) apply on top of the drawn keys — they
    take part in the horizon search (e.g. ``dynamics.j2 = true`` searches the J2 model's
    horizon). The draws, and why each range:

    - **chief orbit**: a log-uniform in [6700, 42164] km (low LEO to GEO; log so that each
      decade of altitude gets its share); e uniform in [0, min(0.3, 1 − 6678.137 km / a)],
      perigee ≥ R_E + 300 km (below it drag would end the orbit in days) — so with a ≥ 9540 km
      an elliptical chief up to e = 0.3 (the relative dynamics are those of any elliptic
      chief); i uniform in [1°, 179°] (any plane; within 1° of equatorial the ROE below are
      singular, Ω_d − Ω = δi_y / sin i); Ω, ω, M uniform in [0°, 360°).
    - **target's relative orbit** (:mod:`formfly.core.roe`, D'Amico 2010): δa = 0 (same
      period: a bounded natural relative orbit), shape δλ uniform in [−1, 1], |δe| uniform in
      [0, 1], |δi| uniform in [0.25, 1] (a cross-track part), phases of δe and δi uniform,
      scaled so that the target's largest distance from the chief over an orbit (two-body
      propagation, 1440 samples) is a log-uniform size in [100, 2000] m (formation baselines
      from close inspection to a km-class formation); a shape whose largest cross-track |z| is
      under 10 % of that size is drawn again.
    - **deputy's initial state**: r₀ uniform in direction, |r₀| log-uniform in [100, 3000] m
      from the chief (the formation's scale); v₀ uniform in direction, |v₀| uniform in
      [0, 0.3] m/s (a deployment or drift residual of a few dm/s).
    - **deputy**: mass log-uniform in [20, 2000] kg (microsatellite to a large platform); its
      principal moments those of a uniform-density box scaled from the paper's 200 kg,
      [37.25, 18.32, 38.95] kg m², volume ∝ mass (I ∝ m^(5/3)), each edge × a log-uniform
      factor in [1/1.5, 1.5] then the volume restored (any box meets the triangle inequality);
      the attitude tracker's torque is J times its gains, so the gains need no retuning for
      the mass (they are the base scenario's: ``wu2010`` leaves them absent, scaled with ω_max
      and attitude.T_s by :func:`formfly.scenario.scaled_tracker_gains`).
      q̄₀ uniform on SO(3) (four normals normalized, q₄ ≥ 0); ω₀ uniform in direction, |ω₀|
      uniform in [0, 1]°/s (a detumbled body).
    - **guidance**: a_max log-uniform in [0.3, 30] mm/s² (cold gas or electric on a large
      platform to a strong chemical thruster on a small one); ω_max log-uniform in [0.2, 5]°/s
      (a slow large body to an agile small one); Ts log-uniform in [0.5, 20] s rounded to a
      whole multiple of attitude.T_s = 0.5 s (kept at the paper's); box half-widths
      log-uniform, position in [1, 50] cm, velocity in [0.1, 5] mm/s (a tight docking-class
      box to a loose station-keeping one).
    - **horizon**: N = ⌈f N_min⌉ with f uniform in [1.1, 2], N_min the shortest horizon at
      the drawn Ts with a plan at the physical limits that a body turning at ω_max can fly
      (:func:`shortest_flyable_horizon`, :func:`flyable`), searched up from the shortest with
      a plan of the paper's relaxation (:func:`shortest_horizon`: first thrust within reach
      of q̄₀, zero-order hold, one linearization: :func:`feasible`). The relaxation
      bounds a turn through σ, not |a|, and its N_min alone put slow bodies below any horizon
      they can fly: the eight runs of seeds 1 and 2 drawn so that missed by 80–6000 boxes and
      were probed were each drawn under their flyable N_min (e.g. N = 258 against 433 at
      0.22°/s). A run's cost
      grows with N (the re-plans over the remaining horizon; about 25 s at N = 1000 on one
      core), so N ≤ ``n_max`` (1500): a drawn Ts whose N_min exceeds ``n_max`` / f, or is under
      20 (the loop's trim phase is its last 6 nodes), is drawn again (up to 4 times; long
      maneuvers thus fly at the longer steps), then the whole scenario is (up to 40 times, else
      RuntimeError).

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness: the same generator state gives the same scenario.
    base : Scenario, dict or str, optional
        The scenario the keys are set on (default ``wu2010``).
    overrides : dict, optional
        Keys set on top of the drawn ones (file units), as the flight will be.
    n_max : int
        Longest horizon.
    horizon : {"flyable", "relaxed"}
        As :func:`draw_random_scenario`.

    Returns
    -------
    dict
        ``{"chief.a_km": …, …, "guidance.N": …}``: every key of :data:`KEYS` (``name`` is
        ``"random"``).
    """
    return draw_random_scenario(rng, base, overrides, n_max=n_max, horizon=horizon).keys


# -- the study ----------------------------------------------------------------------------------


def toml_value(value: Any) -> str:
    """A value as TOML (``--set`` syntax): floats exact (repr), lists, booleans, strings."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def set_arguments(keys: dict[str, Any]) -> str:
    """``--set K=V …`` for these keys, shell-quoted."""
    return " ".join(f"--set {shlex.quote(f'{k}={toml_value(v)}')}" for k, v in keys.items())


def run_command(source: str, set_keys: str) -> str:
    """The ``formfly run`` command line that flies one scenario."""
    return f"formfly run {shlex.quote(source)} {set_keys}"


def _columns() -> list[str]:
    cols = []
    for k in KEYS:
        n = _VECTOR_SIZE.get(k)
        cols += [f"{k}_{i}" for i in range(n)] if n else [k]
    return cols


#: Columns of results.csv after ``run``, ``seed`` and ``point``: the outcome, then the flown keys.
ROW_KEYS = [
    "class", "landed", "margin_scale",
    "terminal_position_error_boxes", "terminal_velocity_error_boxes",
    *[f"terminal_position_error_m_{i}" for i in range(3)],
    *[f"terminal_velocity_error_mps_{i}" for i in range(3)],
    "delta_v_mps", "plan_delta_v_mps", "N", "N_min", "N_min_relaxed", "horizon_factor",
    "N_over_N_min",
    "Ts_s", "t_f_s", "a_max_mps2", "replans", "replan_failures", "replan_box_given_up",
    "max_body_rate_deg_s", "plan_status", "navigation_limited_hit_probability",
    "relative_size_m", "cross_track_m", *ROE_COLUMNS, "r0_distance_m", "v0_speed_mps",
    "chief_perigee_altitude_km", "scenario_draws", "ts_draws", "horizon_probes",
    "draw_time_s", "wall_time_s", "message",
    *_columns(),
    "set_keys",
]  # fmt: skip
#: Outcome classes, in report order.
CLASSES = ("landed", "landed_reduced_margins", "refused", "missed", "failed")
FLOWN = ("landed", "landed_reduced_margins", "missed")


def _message(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def evaluate_random(context: dict, point: dict) -> dict[str, Any]:
    """Draw one scenario and fly it (top level, so that process pools and Dask can ship it)."""
    from formfly.simulation import InfeasiblePlan, simulate

    wall0 = time.perf_counter()
    user = context["overrides"]
    row: dict[str, Any] = {"run": point["run"], "seed": point["seed"]}
    try:
        draw = draw_random_scenario(
            np.random.default_rng(point["seed"]), context["scenario"], user,
            n_max=context["n_max"], name=f"random-{context['campaign_seed']}-{point['run']}",
        )  # fmt: skip
        keys = {**draw.keys, **user}
        scn = scenario_from_dict(apply_overrides(context["scenario"], keys))
    except Exception as exc:  # the campaign goes on: the row says what went wrong
        return {**row, "class": "failed", "landed": False, "message": _message(exc),
                "wall_time_s": time.perf_counter() - wall0}  # fmt: skip
    g, c = scn.guidance, scn.chief
    row |= {
        **{k: keys.get(k) for k in KEYS},
        "set_keys": set_arguments(keys),
        "N": g.N, "N_min": draw.n_min, "N_min_relaxed": draw.n_min_relaxed,
        "horizon_factor": draw.horizon_factor,
        "N_over_N_min": g.N / draw.n_min, "Ts_s": g.Ts_s, "t_f_s": g.t_f_s,
        "a_max_mps2": g.a_max_mps2,
        "relative_size_m": draw.relative_size_m, "cross_track_m": draw.cross_track_m,
        **dict(zip(ROE_COLUMNS, draw.roe_m, strict=True)),
        "r0_distance_m": float(np.linalg.norm(scn.deputy.r0_m)),
        "v0_speed_mps": float(np.linalg.norm(scn.deputy.v0_mps)),
        "chief_perigee_altitude_km": (c.a_m * (1.0 - c.e) - R_EARTH) / 1e3,
        "scenario_draws": draw.scenario_draws, "ts_draws": draw.ts_draws,
        "horizon_probes": draw.probes, "draw_time_s": draw.draw_time_s,
    }  # fmt: skip
    try:
        result = simulate(scn)
    except InfeasiblePlan as exc:
        from formfly.studies import _first_plan_diagnosis

        first = exc.plan
        return {
            **row,
            "class": "refused" if first.status == "infeasible" else "failed",
            "landed": False,
            "plan_status": first.status,
            "message": _first_plan_diagnosis(scn, first),
            "wall_time_s": time.perf_counter() - wall0,
        }
    except Exception as exc:
        return {**row, "class": "failed", "landed": False, "message": _message(exc),
                "wall_time_s": time.perf_counter() - wall0}  # fmt: skip
    s = result.summary
    pos = [float(v) for v in s["terminal_position_error_m"]]
    vel = [float(v) for v in s["terminal_velocity_error_mps"]]
    landed = bool(s.get("landed", all(s["in_box"])))
    scale = float(s.get("margin_scale", 1.0))
    return {
        **row,
        "class": ("landed_reduced_margins" if scale < 1.0 else "landed") if landed else "missed",
        "landed": landed,
        "margin_scale": scale,
        "terminal_position_error_boxes": max(abs(v) for v in pos) / g.box_position_m,
        "terminal_velocity_error_boxes": max(abs(v) for v in vel) / g.box_velocity_mps,
        "terminal_position_error_m": pos,
        "terminal_velocity_error_mps": vel,
        "delta_v_mps": s.get("delta_v_mps"),
        "plan_delta_v_mps": (s.get("plan") or {}).get("delta_v_mps"),
        "replans": s.get("replans"),
        "replan_failures": s.get("replan_failures"),
        "replan_box_given_up": s.get("replan_box_given_up", 0),
        "max_body_rate_deg_s": s.get("max_body_rate_deg_s"),
        "plan_status": (s.get("plan") or {}).get("status", "optimal"),
        # the best the sensor allows for the burns flown (1 with perfect navigation): a miss
        # whose probability is well under 1 is the navigation's as much as the loop's
        "navigation_limited_hit_probability": s.get("navigation_limited_hit_probability"),
        "message": "; ".join(s.get("notes") or []),
        "wall_time_s": time.perf_counter() - wall0,
    }


def build_random_study(
    scenario: Scenario,
    out: Path,
    runs: int = DEFAULT_RUNS,
    seed: int = 0,
    overrides: dict[str, Any] | None = None,
    *,
    source: str = "wu2010",
    n_max: int = N_MAX,
) -> Campaign:
    """The campaign of ``runs`` random scenarios from campaign seed ``seed``.

    Parameters
    ----------
    scenario : Scenario
        The base scenario (without ``overrides``): every key the generator does not draw.
    out : Path
        Folder for ``results.csv`` and ``campaign.json`` (resumable).
    runs, seed : int
        Scenario j is drawn from ``numpy.random.default_rng(run_seed(seed, j))``.
    overrides : dict, optional
        The user's ``--set`` keys (file units), set on top of the drawn ones.
    source : str
        How the base scenario is named on the command line (the reproducing commands).
    n_max : int
        Longest horizon (:func:`random_scenario`).
    """
    from formfly.montecarlo import run_seed

    scenario.require_single_deputy("formfly study random takes a single [deputy]")
    user = dict(overrides or {})
    scenario_from_dict(apply_overrides(scenario.raw, user))  # bad --set: refused before any run
    points = [{"index": j, "run": j, "seed": run_seed(seed, j)} for j in range(runs)]
    header = ["run", "seed", "point", *ROW_KEYS]
    identity = {
        "kind": f"study:{NAME}", "scenario": scenario.raw, "overrides": user, "runs": runs,
        "seed": seed, "n_max": n_max,
    }  # fmt: skip
    context = {
        "scenario": scenario.raw, "overrides": user, "n_max": n_max, "campaign_seed": seed,
        "source": source,
    }  # fmt: skip
    return Campaign(out, identity, points, header, evaluate_random, context)


def random_summary(rows: list[dict[str, Any]], source: str, seed: int) -> dict[str, Any]:
    """Counts by class, the landed rate (landed either way / flown), and every row that did not
    land with its reproducing command."""
    counts = {c: sum(r.get("class") == c for r in rows) for c in CLASSES}
    flown = sum(counts[c] for c in FLOWN)
    landed = counts["landed"] + counts["landed_reduced_margins"]
    rate = landed / flown if flown else None
    keys = ("run", "class", "N", "N_min", "horizon_factor", "terminal_position_error_boxes",
            "terminal_velocity_error_boxes", "navigation_limited_hit_probability", "message",
            "set_keys")  # fmt: skip
    limits = [r.get("navigation_limited_hit_probability") for r in rows if r.get("class") in FLOWN]
    limits = [float(v) for v in limits if v not in (None, "")]
    return {
        "study": NAME,
        "seed": seed,
        "points": len(rows),
        "counts": counts,
        "flown": flown,
        "landed": landed,
        "landing_rate": rate,
        "landing_rate_percent": None if rate is None else 100.0 * rate,
        # the mean over the flown scenarios of the best hit probability their sensor allows
        # (as the Monte Carlo's): the landed rate the navigation alone would leave
        "navigation_limited_hit_rate": float(np.mean(limits)) if limits else None,
        "not_landed": [
            {
                **{k: r.get(k) for k in keys},
                "command": run_command(source, r["set_keys"]) if r.get("set_keys") else None,
            }
            for r in rows
            if r.get("class") not in ("landed", "landed_reduced_margins")
        ],
    }


def format_random(summary: dict[str, Any], out: Path) -> str:
    """The text report: counts by class and the landed rate first, then every row that did not
    land, with the command that reproduces it."""
    counts = summary["counts"]
    rate = summary["landing_rate_percent"]
    percent = "n/a" if rate is None else f"{rate:.1f} %"
    lines = [
        f"random: {summary['points']} scenarios (seed {summary['seed']}): "
        + ", ".join(f"{counts[c]} {c}" for c in CLASSES)
        + f"; landed {summary['landed']} of {summary['flown']} flown ({percent})"
        + (
            f"; navigation limit {100.0 * limit:.1f} %"
            if (limit := summary.get("navigation_limited_hit_rate")) is not None and limit < 1.0
            else ""
        )
    ]
    for m in summary["not_landed"]:
        where = f"  {m['class']:<8} run {m['run']:>3}"
        if m["N"] is not None:
            where += f" (N = {m['N']}, N_min = {m['N_min']}, f = {m['horizon_factor']:.2f})"
        if m["class"] == "missed":
            what = (f"{m['terminal_position_error_boxes']:.3g} boxes in position, "
                    f"{m['terminal_velocity_error_boxes']:.3g} in velocity")  # fmt: skip
            limit = m.get("navigation_limited_hit_probability")
            if limit not in (None, "") and float(limit) < 1.0:
                what += f" (navigation limit {100.0 * float(limit):.1f} %)"
        else:
            what = m["message"] or ""
        lines.append(f"{where}: {what}")
        if m["command"]:
            lines.append(f"      {m['command']}")
    lines.append(f"{summary['points']} scenarios, files in {out}")
    return "\n".join(lines)

"""Seeded clusters of deputies for the formation tests (and the family in docs/formation.md).

A cluster: 3-5 deputies released within a cube of ±40 m about a point near the paper's deputy,
each sent to a random slot on the paper's target relative orbit (a phase within ±0.15 rad of
the target's, so slots up to ~300 m apart along-track, and a cross-track oscillation of up to
±40 m), in a random order: their plans alone may cross, or not. Starts, and slots at t_f, are
drawn at least ``spacing`` × the keep-out apart (0: anywhere, and then some clusters start or
end closer than the keep-out, which no plan can change).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from formfly.constants import MU_EARTH
from formfly.core.orbit import rv_to_elements, true_to_mean
from formfly.geometry import Formation
from formfly.scenario import Scenario, load_scenario

#: The paper's target relative orbit: x ≈ −A cos(nt + δ), y ≈ 2A sin(nt + δ), m.
TARGET_AMPLITUDE_M = 495.0


def slot_elements(formation: Formation, phase: float, cross_m: float) -> dict:
    """Classical elements (file units) of the natural orbit through the RM state of phase δ
    on the paper's target relative ellipse, with a cross-track oscillation of cross_m."""
    n, A = formation.chief.mean_motion, TARGET_AMPLITUDE_M
    rho = np.array([-A * math.cos(phase), 2 * A * math.sin(phase), 0.0])
    rho_dot = np.array([A * n * math.sin(phase), 2 * A * n * math.cos(phase), cross_m * n])
    r, v = formation.rm_to_eci(0.0, rho, rho_dot)
    a, e, i, raan, argp, nu = rv_to_elements(MU_EARTH, r, v)
    return {
        "a_km": float(a) / 1e3, "e": float(e), "i_deg": math.degrees(float(i)),
        "raan_deg": math.degrees(float(raan)), "argp_deg": math.degrees(float(argp)),
        "mean_anomaly_deg": math.degrees(float(true_to_mean(nu, e))) % 360.0,
    }  # fmt: skip


def _spread(rng, draw, D: int, least: float, tries: int = 2000) -> list:
    """D draws at least ``least`` apart (rejection sampling)."""
    points: list = []
    for _ in range(tries):
        p = draw()
        if all(np.linalg.norm(p[0] - q[0]) >= least for q in points):
            points.append(p)
            if len(points) == D:
                return points
    raise RuntimeError("no room for the cluster")


def random_cluster(seed: int, keep_out_m: float = 20.0, spacing: float = 1.2) -> Scenario:
    """A seeded cluster of 3-5 deputies (module docstring)."""
    rng = np.random.default_rng(seed)
    base = load_scenario("wu2010")
    formation = Formation.from_scenario(base)
    raw = copy.deepcopy(base.raw)
    deputy = raw.pop("deputy")
    raw.pop("target")
    D = int(rng.integers(3, 6))
    centre = np.array(deputy["r0_m"]) + rng.uniform(-20.0, 20.0, 3)
    v0 = np.array(deputy["v0_mps"]) + rng.normal(0.0, 0.02, 3)
    t_f = base.guidance.t_f_s
    n, A = formation.chief.mean_motion, TARGET_AMPLITUDE_M
    least = spacing * keep_out_m

    def slot():  # (its position at t_f, to space the slots, and its phase and cross-track)
        phase, cross = rng.uniform(-0.15, 0.15), rng.uniform(-40.0, 40.0)
        u = n * t_f + phase
        where = np.array([-A * math.cos(u), 2 * A * math.sin(u), cross * math.sin(n * t_f)])
        return where, (phase, cross)

    starts = _spread(rng, lambda: (centre + rng.uniform(-40.0, 40.0, 3), None), D, least)
    slots = _spread(rng, slot, D, least)
    order = rng.permutation(D)
    deputies = []
    for k in range(D):
        member = dict(deputy, name=f"d{k + 1}")
        member["r0_m"] = starts[k][0].tolist()
        member["v0_mps"] = v0.tolist()
        member["target"] = slot_elements(formation, *slots[order[k]][1])
        deputies.append(member)
    raw.update(name=f"cluster{seed}", deputies=deputies,
               formation={"keep_out_m": keep_out_m, "chief_keep_out_m": keep_out_m})  # fmt: skip
    return load_scenario(raw)

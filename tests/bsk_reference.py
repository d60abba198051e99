"""Independent reference: Basilisk spacecraft under point-mass Earth gravity, optionally plus J2.

With ``j2=True`` the Earth uses Basilisk's spherical-harmonics gravity model truncated at degree
2 with only the zonal C̄20 of Basilisk's ``supportData/LocalGravData/GGM03S-J2-only.txt`` (all
other coefficients of that file are zero). Three facts about Basilisk (checked against 2.12.1)
shape this set-up:

* ``GravBodyData.initBody`` overwrites the model's ``muBody`` and ``radEquator`` with the body's
  ``mu`` and ``radEquator`` (``SphericalHarmonicsGravityModel::initializeParameters(body)``), so
  the file's μ = 3.986004415e14 and R = 6378136.3 m are *not* what is integrated. We set the
  body's μ to the paper's 3.986e14 and its radius to the file's 6378136.3 m (the radius GGM03S's
  C̄20 refers to; Basilisk's default would be 6378136.6 m).
* With no ``planetBodyInMsg`` connected (no SPICE), the planet's J20002Pfix is the zero payload,
  which Basilisk replaces by the identity, and J20002Pfix_dot is zero: the planet-fixed frame is
  ECI, the pole is ECI ẑ and does not move. A zonal field would not care about spin anyway.
* The support file is not shipped in the wheel (Basilisk downloads it on first use). We load
  it with ``useSphericalHarmonicsGravityModel`` when a local copy exists and otherwise set the
  same coefficient, copied from that file, directly on the model, so the suite runs offline.

:func:`basilisk_j2_constants` reads the J2, radius and μ back from Basilisk's initialised model.
"""

import math
from pathlib import Path

import numpy as np
from Basilisk.simulation import spacecraft
from Basilisk.simulation.sphericalHarmonicsGravityModel import SphericalHarmonicsGravityModel
from Basilisk.utilities import SimulationBaseClass, macros, simIncludeGravBody
from Basilisk.utilities.supportDataTools import dataFetcher

from formfly.constants import MU_EARTH

#: GGM03S-J2-only.txt, header: reference radius (m); row (2, 0): normalised C̄20.
GGM03S_RADIUS_M = 6378136.3
GGM03S_C20_BAR = -4.841692638330e-04
_GGM03S_J2_REL = "supportData/LocalGravData/GGM03S-J2-only.txt"


def _local_ggm03s_j2_file() -> Path | None:
    """Basilisk's GGM03S-J2-only.txt if already on disk (source tree or download cache)."""
    candidates = [
        dataFetcher.local_support_path(_GGM03S_J2_REL),
        Path(dataFetcher.POOCH.abspath) / _GGM03S_J2_REL,
    ]
    return next((p for p in candidates if p is not None and p.is_file()), None)


def _create_earth(gravity, j2: bool):
    """The central Earth: μ = MU_EARTH, point mass or point mass + J2 in an ECI-fixed frame."""
    earth = gravity.createEarth()
    earth.isCentralBody = True
    earth.mu = MU_EARTH  # the paper's μ, not Basilisk's default
    if j2:
        path = _local_ggm03s_j2_file()
        if path is not None:
            earth.useSphericalHarmonicsGravityModel(str(path), 2)
        else:
            model = SphericalHarmonicsGravityModel()
            model.cBar = [[1.0], [0.0, 0.0], [GGM03S_C20_BAR, 0.0, 0.0]]
            model.sBar = [[0.0], [0.0, 0.0], [0.0, 0.0, 0.0]]
            model.maxDeg = 2
            earth.gravityModel = model
        # initBody copies these onto the harmonics model (overriding the file's μ and radius)
        earth.radEquator = GGM03S_RADIUS_M
    return earth


def basilisk_j2_constants() -> dict[str, float]:
    """J2, reference radius and μ exactly as Basilisk's J2 model uses them.

    The Earth is built as in :func:`propagate_two_spacecraft` with ``j2=True`` and initialised
    with ``GravBodyData.initBody``; the values are read back from the C++ model:
    J2 = −√5 C̄20. Keys match :func:`formfly.core.dynamics.j2_acceleration`'s arguments, so
    ``j2_acceleration(r, **basilisk_j2_constants())`` is formfly's J2 with Basilisk's numbers.
    """
    earth = _create_earth(simIncludeGravBody.gravBodyFactory(), j2=True)
    earth.initBody(0)  # what GravityEffector::Reset does at InitializeSimulation
    model = earth.gravityModel
    c20 = model.cBar[2][0]
    others = [*model.cBar[1], *model.cBar[2][1:], *(s for row in model.sBar for s in row)]
    if model.maxDeg != 2 or any(others):
        raise RuntimeError("the Basilisk J2 model holds more than the zonal C̄20")
    return {"j2": -math.sqrt(5.0) * c20, "radius": model.radEquator, "mu": model.muBody}


def propagate_two_spacecraft(states0, duration_s, step_s=0.25, sample_s=10.0, *, j2=False):
    """Propagate several spacecraft from ECI states with Basilisk (RK4, point-mass gravity).

    ``j2=True`` adds the Earth's J2 zonal harmonic only (constants: :func:`basilisk_j2_constants`),
    pole along ECI ẑ. Returns the sample times and, per spacecraft, (r, v) arrays of shape (n, 3).
    """
    sim = SimulationBaseClass.SimBaseClass()
    process = sim.CreateNewProcess("dynamics")
    process.addTask(sim.CreateNewTask("task", macros.sec2nano(step_s)))
    gravity = simIncludeGravBody.gravBodyFactory()
    earth = _create_earth(gravity, j2)
    recorders = []
    for k, (r0, v0) in enumerate(states0):
        sc = spacecraft.Spacecraft()
        sc.ModelTag = f"sc{k}"
        sim.AddModelToTask("task", sc)
        gravity.addBodiesTo(sc)
        sc.hub.r_CN_NInit = np.asarray(r0, dtype=float)
        sc.hub.v_CN_NInit = np.asarray(v0, dtype=float)
        rec = sc.scStateOutMsg.recorder(macros.sec2nano(sample_s))
        sim.AddModelToTask("task", rec)
        recorders.append(rec)
    sim.InitializeSimulation()
    if j2 and (earth.gravityModel.muBody != MU_EARTH or earth.planetBodyInMsg.isLinked()):
        raise RuntimeError("Basilisk's J2 model is not on the paper's μ in an ECI-fixed frame")
    sim.ConfigureStopTime(macros.sec2nano(duration_s))
    sim.ExecuteSimulation()
    t = recorders[0].times() * macros.NANO2SEC
    return t, [(np.array(rec.r_BN_N), np.array(rec.v_BN_N)) for rec in recorders]

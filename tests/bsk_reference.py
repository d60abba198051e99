"""Independent reference: two Basilisk spacecraft under point-mass Earth gravity."""

import numpy as np
from Basilisk.simulation import spacecraft
from Basilisk.utilities import SimulationBaseClass, macros, simIncludeGravBody

from formfly.constants import MU_EARTH


def propagate_two_spacecraft(states0, duration_s, step_s=0.25, sample_s=10.0):
    """Propagate several spacecraft from ECI states with Basilisk (RK4, point-mass gravity).

    Returns the sample times and, per spacecraft, (r, v) arrays of shape (n, 3).
    """
    sim = SimulationBaseClass.SimBaseClass()
    process = sim.CreateNewProcess("dynamics")
    process.addTask(sim.CreateNewTask("task", macros.sec2nano(step_s)))
    gravity = simIncludeGravBody.gravBodyFactory()
    earth = gravity.createEarth()
    earth.isCentralBody = True
    earth.mu = MU_EARTH  # the paper's μ, not Basilisk's default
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
    sim.ConfigureStopTime(macros.sec2nano(duration_s))
    sim.ExecuteSimulation()
    t = recorders[0].times() * macros.NANO2SEC
    return t, [(np.array(rec.r_BN_N), np.array(rec.v_BN_N)) for rec in recorders]

"""formfly's flight software inside a Basilisk simulation, built in Basilisk's own style.

The chief and the deputy are Basilisk spacecraft; formfly's navigation, guidance (plan and
event-triggered MPC re-plans) and sliding-mode attitude control are three Basilisk Python
modules at their own rates (T = 0.5 s, Ts = 5 s), reading the spacecraft state messages and
writing the deputy's force and torque commands to an ExtForceTorque effector.

Run: ``python examples/basilisk_hosted.py`` (needs ``pip install 'formfly[basilisk]'``).
The test suite runs it too (tests/test_basilisk_plant.py).
"""

from __future__ import annotations

import numpy as np
from Basilisk.utilities import SimulationBaseClass, macros

import formfly
from formfly.basilisk_modules import make_modules
from formfly.basilisk_plant import ActualThruster, add_formation
from formfly.geometry import Formation
from formfly.simulation import Disturbances, FlightSoftware


def run(scenario_name: str = "wu2010") -> dict:
    scenario = formfly.load_scenario(scenario_name)
    T, Ts = scenario.attitude.T_s, scenario.guidance.Ts_s
    formation = Formation.from_scenario(scenario)
    X0 = scenario.deputy.initial_state.tolist()

    scSim = SimulationBaseClass.SimBaseClass()
    # dynamics first (higher priority), then the flight software reads what they produced
    dynProcess = scSim.CreateNewProcess("dynamicsProcess", 10)
    dynProcess.addTask(scSim.CreateNewTask("dynamicsTask", macros.sec2nano(T / 5.0)))
    fswProcess = scSim.CreateNewProcess("fswProcess", 5)
    fswProcess.addTask(scSim.CreateNewTask("navigationTask", macros.sec2nano(T)), 30)
    fswProcess.addTask(scSim.CreateNewTask("guidanceTask", macros.sec2nano(Ts)), 20)
    fswProcess.addTask(scSim.CreateNewTask("controlTask", macros.sec2nano(T)), 10)

    # the two spacecraft, the Earth, and the deputy's force/torque effector
    hubs = add_formation(scSim, "dynamicsTask", scenario, formation, X0)

    # formfly's flight software: the first plan is made here, from the initial state
    nominal = Disturbances()  # (the thruster as the flight software knows it)
    thruster = ActualThruster(scenario, nominal, 5)
    fsw = FlightSoftware(scenario, formation, nominal, "mpc", thruster, X0)
    navigation, guidance, control = make_modules(fsw, T, X0)
    navigation.ModelTag = "formflyNavigation"
    guidance.ModelTag = "formflyGuidance"
    control.ModelTag = "formflyAttitudeControl"
    scSim.AddModelToTask("navigationTask", navigation)
    scSim.AddModelToTask("guidanceTask", guidance)
    scSim.AddModelToTask("controlTask", control)

    # messages: states in, commands out
    navigation.chiefStateInMsg.subscribeTo(hubs.chief.scStateOutMsg)
    navigation.deputyStateInMsg.subscribeTo(hubs.deputy.scStateOutMsg)
    hubs.effector.cmdForceBodyInMsg.subscribeTo(control.cmdForceOutMsg)
    hubs.effector.cmdTorqueInMsg.subscribeTo(control.cmdTorqueOutMsg)
    deputyLog = hubs.deputy.scStateOutMsg.recorder(macros.sec2nano(Ts))
    scSim.AddModelToTask("dynamicsTask", deputyLog)

    scSim.InitializeSimulation()
    scSim.ConfigureStopTime(macros.sec2nano(fsw.n_steps * T))
    scSim.ExecuteSimulation()

    rows = np.array(fsw.rows)
    t_f = rows[-1, 0]
    desired = formation.desired_state6(np.array([t_f]))[0]
    error = rows[-1, 1:7] - desired
    box = scenario.guidance.box
    landed = bool(np.all(np.abs(error) <= box))
    dv = fsw.stats["dv"]
    worst_r, worst_v = np.max(np.abs(error[:3]) / box[:3]), np.max(np.abs(error[3:]) / box[3:])
    print(
        f"{'landed' if landed else 'missed'}: terminal error {worst_r:.0%}"
        f" of the position box, {worst_v:.0%} of the velocity box;"
        f" delta-v {dv:.6f} m/s; {fsw.guidance.counts['replans']} re-plans;"
        f" {len(deputyLog.times())} deputy states logged by Basilisk"
    )
    return {"landed": landed, "rows": rows, "delta_v_mps": dv, "error": error}


if __name__ == "__main__":
    run()

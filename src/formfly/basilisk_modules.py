"""formfly's flight software as Basilisk Python modules, for a Basilisk user's own simulation.

Three ``sysModel.SysModel`` modules share one :class:`formfly.simulation.FlightSoftware` (the
scenario's navigation, guidance, pointing and sliding-mode tracker) and run at their own task
rates, reading and writing Basilisk messages:

* ``Navigation`` (rate T) reads ``chiefStateInMsg`` and ``deputyStateInMsg``
  (``SCStatesMsg``), turns them into formfly's 13-state in the chief's RM frame and hands it
  to formfly's navigation (the filter first moves on over the last step);
* ``Guidance`` (rate Ts) keeps the active plan or re-plans, at every node;
* ``AttitudeControl`` (rate T) writes ``cmdForceOutMsg`` (``CmdForceBodyMsg``: the thrust,
  along body −x) and ``cmdTorqueOutMsg`` (``CmdTorqueBodyMsg``: the sliding-mode torque).

Connect the two command messages to an ``ExtForceTorque`` on the deputy
(``cmdForceBodyInMsg``, ``cmdTorqueInMsg``), the state messages to the two spacecraft'
``scStateOutMsg``, and put the three modules in tasks of a process that runs after the
dynamics (a lower priority): at each T the dynamics integrate to t, then navigation observes
the state at t, guidance re-plans at a node, and attitude control writes the commands the
effector holds over the next T, the order of :func:`formfly.simulation.simulate`.
``examples/basilisk_hosted.py`` assembles exactly that, in Basilisk's own style, and the test
suite runs it: its trajectory is that of ``simulate`` on Basilisk's plant to 1e-8 m.

Limitations: the modules share Python objects between them (formfly's estimate and plan are
not Basilisk message types); one deputy; the thruster's actual scale and axis are the
plant's business (the commands are along body −x).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from formfly.basilisk_plant import ActualThruster, add_formation, formfly_state, import_basilisk


def _sys_model() -> Any:
    from Basilisk.architecture import sysModel

    return sysModel.SysModel


def _messaging() -> Any:
    from Basilisk.architecture import messaging

    return messaging


def make_modules(fsw: Any, T: float, X0: list) -> tuple[Any, Any, Any]:
    """The three modules over one :class:`~formfly.simulation.FlightSoftware` (module doc),
    its attitude step T (s) and the deputy's initial 13-state X0 (the quaternion's sign)."""
    SysModel, messaging = _sys_model(), _messaging()
    step_ns = round(T * 1e9)

    class Navigation(SysModel):
        """Rate T: formfly's 13-state from the two SCStatesMsg, observed by formfly's
        navigation (the filter first moves on over the last step)."""

        def __init__(self) -> None:
            super().__init__()
            self.chiefStateInMsg = messaging.SCStatesMsgReader()
            self.deputyStateInMsg = messaging.SCStatesMsgReader()
            self.fsw = fsw
            self.X = list(X0)
            self._w_last = 0.0

        def Reset(self, CurrentSimNanos: int) -> None:
            if not (self.chiefStateInMsg.isLinked() and self.deputyStateInMsg.isLinked()):
                raise RuntimeError("formfly Navigation: connect both SCStatesMsg inputs")

        def UpdateState(self, CurrentSimNanos: int) -> None:
            j = round(CurrentSimNanos / step_ns)
            if j > fsw.n_steps:  # (the maneuver is over: nothing more to observe)
                return
            c, d = self.chiefStateInMsg(), self.deputyStateInMsg()
            q_last = np.array(self.X[6:10])
            X = formfly_state(np.array(c.r_BN_N), np.array(c.v_BN_N), np.array(d.r_BN_N),
                              np.array(d.v_BN_N), np.array(d.sigma_BN),
                              np.array(d.omega_BN_B), fsw.formation, q_last)  # fmt: skip
            w = math.sqrt(X[10] ** 2 + X[11] ** 2 + X[12] ** 2)
            if j > 0:
                fsw.flown(j - 1, max(self._w_last, w))
            self._w_last = w
            self.X = X
            fsw.navigate(j, X)

    class Guidance(SysModel):
        """Rate Ts: formfly's guidance at each node (keep the plan, or re-plan)."""

        def __init__(self) -> None:
            super().__init__()
            self.fsw = fsw

        def UpdateState(self, CurrentSimNanos: int) -> None:
            j = round(CurrentSimNanos / step_ns)
            if j <= fsw.n_steps:
                fsw.guide(j)

    class AttitudeControl(SysModel):
        """Rate T: the sliding-mode torque and the thrust along body −x, as messages."""

        def __init__(self) -> None:
            super().__init__()
            self.cmdForceOutMsg = messaging.CmdForceBodyMsg()
            self.cmdTorqueOutMsg = messaging.CmdTorqueBodyMsg()
            self.fsw = fsw

        def Reset(self, CurrentSimNanos: int) -> None:
            self._write(0.0, np.zeros(3), CurrentSimNanos)

        def UpdateState(self, CurrentSimNanos: int) -> None:
            j = round(CurrentSimNanos / step_ns)
            command = fsw.control(j) if j <= fsw.n_steps else None
            # (after the maneuver: no thrust, no torque)
            u, torque = command if command is not None else (0.0, np.zeros(3))
            self._write(u, torque, CurrentSimNanos)

        def _write(self, u: float, torque: Any, t_ns: int) -> None:
            force = messaging.CmdForceBodyMsgPayload()
            force.forceRequestBody = [-float(u), 0.0, 0.0]
            self.cmdForceOutMsg.write(force, t_ns, self.moduleID)
            cmd = messaging.CmdTorqueBodyMsgPayload()
            cmd.torqueRequestBody = [float(v) for v in torque]
            self.cmdTorqueOutMsg.write(cmd, t_ns, self.moduleID)

    return Navigation(), Guidance(), AttitudeControl()


def make_thruster(thruster: ActualThruster, extra: Any) -> Any:
    """A Basilisk module (rate T, after :class:`AttitudeControl`) that turns the commanded
    force into the actual one (scale and axis of ``thruster``) for the effector's
    ``cmdForceBodyInMsg``, and writes ``extra(chief_state, deputy_state)`` (the plant's
    differential drag and plant-only J2, N, ECI, from the two states; None: none) to its
    ``cmdForceInertialInMsg``."""
    SysModel, messaging = _sys_model(), _messaging()

    class Thruster(SysModel):
        def __init__(self) -> None:
            super().__init__()
            self.cmdForceInMsg = messaging.CmdForceBodyMsgReader()
            self.chiefStateInMsg = messaging.SCStatesMsgReader()
            self.deputyStateInMsg = messaging.SCStatesMsgReader()
            self.forceOutMsg = messaging.CmdForceBodyMsg()
            self.forceInertialOutMsg = messaging.CmdForceInertialMsg()

        def Reset(self, CurrentSimNanos: int) -> None:
            self.forceOutMsg.write(messaging.CmdForceBodyMsgPayload(), CurrentSimNanos,
                                   self.moduleID)  # fmt: skip
            self.forceInertialOutMsg.write(messaging.CmdForceInertialMsgPayload(),
                                           CurrentSimNanos, self.moduleID)  # fmt: skip

        def UpdateState(self, CurrentSimNanos: int) -> None:
            u = -self.cmdForceInMsg().forceRequestBody[0]  # (commanded along body −x)
            actual = messaging.CmdForceBodyMsgPayload()
            actual.forceRequestBody = (thruster.axis_b * (u * thruster.scale)).tolist()
            self.forceOutMsg.write(actual, CurrentSimNanos, self.moduleID)
            if extra is not None:
                c, d = self.chiefStateInMsg(), self.deputyStateInMsg()
                force = extra(np.array(c.r_BN_N), np.array(c.v_BN_N), np.array(d.r_BN_N),
                              np.array(d.v_BN_N))  # fmt: skip
                inertial = messaging.CmdForceInertialMsgPayload()
                inertial.forceRequestInertial = [float(f) for f in force]
                self.forceInertialOutMsg.write(inertial, CurrentSimNanos, self.moduleID)

    return Thruster()


def hosted_run(
    scenario: Any,
    formation: Any,
    disturbances: Any,
    mode: str,
    n_sub: int,
    progress: Any = None,
) -> tuple[Any, Any]:
    """Fly the scenario in a Basilisk simulation that hosts formfly's flight software
    (module doc), ``simulation.plant = "basilisk"``: a dynamics process (the hubs and the
    effector, at h = T / n_sub), then a flight-software process (navigation, guidance,
    attitude control, and the actual thruster). Returns (the
    :class:`~formfly.simulation.FlightSoftware`, its :class:`ActualThruster`); the run is in
    the former's ``rows`` and ``stats``. ``progress(step, n_steps)`` is called at each node."""
    from formfly.basilisk_plant import differential_force
    from formfly.simulation import FlightSoftware

    macros = import_basilisk()["macros"]
    g, T = scenario.guidance, scenario.attitude.T_s
    h = T / n_sub
    X0 = scenario.deputy.initial_state.tolist()
    sim = import_basilisk()["SimulationBaseClass"].SimBaseClass()
    dynamics = sim.CreateNewProcess("dynamics", 10)  # (higher priority: it runs first)
    dynamics.addTask(sim.CreateNewTask("dynamicsTask", macros.sec2nano(h)))
    fsw_process = sim.CreateNewProcess("fsw", 5)
    for name, rate, priority in (("navigationTask", T, 40), ("guidanceTask", g.Ts_s, 30),
                                 ("controlTask", T, 20), ("thrusterTask", T, 10)):  # fmt: skip
        fsw_process.addTask(sim.CreateNewTask(name, macros.sec2nano(rate)), priority)
    hubs = add_formation(sim, "dynamicsTask", scenario, formation, X0)
    thruster = ActualThruster(scenario, disturbances, n_sub)
    fsw = FlightSoftware(scenario, formation, disturbances, mode, thruster, X0)
    navigation, guidance, control = make_modules(fsw, T, X0)
    actual = make_thruster(thruster, differential_force(scenario, formation, disturbances))
    for task, module, tag in (
        ("navigationTask", navigation, "formflyNavigation"),
        ("guidanceTask", guidance, "formflyGuidance"),
        ("controlTask", control, "formflyAttitudeControl"),
        ("thrusterTask", actual, "thruster"),
    ):
        module.ModelTag = tag
        sim.AddModelToTask(task, module)
    for reader in (navigation.chiefStateInMsg, actual.chiefStateInMsg):
        reader.subscribeTo(hubs.chief.scStateOutMsg)
    for reader in (navigation.deputyStateInMsg, actual.deputyStateInMsg):
        reader.subscribeTo(hubs.deputy.scStateOutMsg)
    actual.cmdForceInMsg.subscribeTo(control.cmdForceOutMsg)
    hubs.effector.cmdForceBodyInMsg.subscribeTo(actual.forceOutMsg)
    hubs.effector.cmdForceInertialInMsg.subscribeTo(actual.forceInertialOutMsg)
    hubs.effector.cmdTorqueInMsg.subscribeTo(control.cmdTorqueOutMsg)
    sim.InitializeSimulation()
    for node in range(1, g.N + 1):  # (node by node: the progress, and Ctrl-C between nodes)
        sim.ConfigureStopTime(macros.sec2nano(node * g.Ts_s))
        sim.ExecuteSimulation()
        if progress is not None:
            progress(node * fsw.per_node, fsw.n_steps)
    return fsw, thruster

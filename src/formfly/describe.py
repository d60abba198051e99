"""The ``describe`` summary: a scenario's orbits, the desired relative state and the initial error.

What ``formfly describe --json`` prints; :func:`describe` lists its keys.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formfly.geometry import Formation
from formfly.scenario import Scenario


def describe(scenario: Scenario) -> dict[str, Any]:
    """Summary of a scenario's geometry, as ``describe --json`` prints it.

    Returns
    -------
    dict
        ``chief_period_s``, ``chief_perigee_altitude_m``, ``chief_apogee_altitude_m``,
        ``target_period_s``, ``t_f_s``, ``desired_state_t0``, ``desired_state_tf`` (RM, m and
        m/s), ``initial_error`` (initial minus desired state at t = 0), ``initial_error_norm``
        (|r_e| m, |v_e| m/s) and ``scenario`` (SI values after overrides). Several deputies
        (``[[deputies]]``): those of the first at the top level, and every deputy's under
        ``deputies`` (``name``, ``target_period_s``, ``desired_state_t0``,
        ``desired_state_tf``, ``initial_error``, ``initial_error_norm``).
    """
    if scenario.is_formation:
        members = [_deputy_geometry(scenario.for_deputy(i)) for i in range(len(scenario.deputies))]
        summary = describe(scenario.for_deputy(0))
        summary.update(name=scenario.name, source=scenario.source,
                       scenario=scenario.to_si_dict())  # fmt: skip
        summary["deputies"] = [{"name": n, **m} for n, m in zip(scenario.deputy_names, members,
                                                                strict=True)]  # fmt: skip
        return summary
    formation = Formation.from_scenario(scenario)
    t_f = scenario.guidance.t_f_s
    desired = formation.desired_state6(np.array([0.0, t_f]))
    x0 = np.concatenate([scenario.deputy.r0_m, scenario.deputy.v0_mps])
    error = x0 - desired[0]
    return {
        "name": scenario.name,
        "source": scenario.source,
        "chief_period_s": formation.chief.period_s,
        "chief_perigee_altitude_m": formation.chief.perigee_altitude_m,
        "chief_apogee_altitude_m": formation.chief.apogee_altitude_m,
        "target_period_s": formation.target.period_s,
        "t_f_s": t_f,
        "desired_state_t0": desired[0].tolist(),
        "desired_state_tf": desired[1].tolist(),
        "initial_error": error.tolist(),
        "initial_error_norm": [float(np.linalg.norm(error[:3])), float(np.linalg.norm(error[3:]))],
        "policy": _policy(scenario, formation),
        "scenario": scenario.to_si_dict(),
    }


def _policy(scenario: Scenario, formation: Formation) -> dict[str, Any]:
    """The closed loop's nominal policy for the scenario, with how each value follows."""
    from formfly.policy import MpcPolicy

    policy = MpcPolicy.from_scenario(scenario, formation)
    return {**policy.summary(), "derivation": policy.derivation}


def _deputy_geometry(scenario: Scenario) -> dict[str, Any]:
    formation = Formation.from_scenario(scenario)
    desired = formation.desired_state6(np.array([0.0, scenario.guidance.t_f_s]))
    error = np.concatenate([scenario.deputy.r0_m, scenario.deputy.v0_mps]) - desired[0]
    return {
        "target_period_s": formation.target.period_s,
        "desired_state_t0": desired[0].tolist(),
        "desired_state_tf": desired[1].tolist(),
        "initial_error": error.tolist(),
        "initial_error_norm": [float(np.linalg.norm(error[:3])), float(np.linalg.norm(error[3:]))],
    }


def _vec(v: list[float], fmt: str) -> str:
    return "[" + ", ".join(format(x, fmt) for x in v) + "]"


def format_describe(summary: dict[str, Any]) -> str:
    """Human-readable text of a :func:`describe` summary."""
    scn = summary["scenario"]
    g, d = scn["guidance"], scn["deputy"]
    lines = [
        f"scenario {summary['name']}  ({summary['source']})",
        "",
        "chief orbit",
        f"  a = {scn['chief']['a_m'] / 1e3:.6f} km   e = {scn['chief']['e']:.6g}   "
        f"i = {np.degrees(scn['chief']['i_rad']):.5f} deg",
        f"  period {summary['chief_period_s']:.3f} s   perigee altitude "
        f"{summary['chief_perigee_altitude_m'] / 1e3:.3f} km   apogee altitude "
        f"{summary['chief_apogee_altitude_m'] / 1e3:.3f} km",
        f"target orbit: a = {scn['target']['a_m'] / 1e3:.6f} km   e = {scn['target']['e']:.6g}",
        "",
        f"deputy: {d['mass_kg']:g} kg, Isp {d['isp_s']:g} s, thrust bound "
        f"{g['a_max_mps2'] * d['mass_kg']:g} N ({g['a_max_mps2']:g} m/s^2)",
        f"maneuver: N = {g['N']} x Ts = {g['Ts_s']:g} s, t_f = {summary['t_f_s']:g} s; "
        f"rate bound {np.degrees(g['omega_max_rad_s']):g} deg/s; box "
        f"{g['box_position_m']:g} m, {g['box_velocity_mps']:g} m/s",
        "",
        "desired relative state (RM; m, m/s)",
        f"  t = 0    r_d = {_vec(summary['desired_state_t0'][:3], '12.4f')}"
        f"  v_d = {_vec(summary['desired_state_t0'][3:], '9.6f')}",
        f"  t = t_f  r_d = {_vec(summary['desired_state_tf'][:3], '12.4f')}"
        f"  v_d = {_vec(summary['desired_state_tf'][3:], '9.6f')}",
        f"initial error  r_e = {_vec(summary['initial_error'][:3], '12.4f')}"
        f"  v_e = {_vec(summary['initial_error'][3:], '9.6f')}",
        f"  |r_e| = {summary['initial_error_norm'][0]:.4f} m   "
        f"|v_e| = {summary['initial_error_norm'][1]:.6f} m/s",
    ]
    if "deputies" in summary:
        f = scn["formation"]
        lines[5] = "target orbits: one per deputy, its slot (below)"
        lines[-6:] = [
            "",
            f"{len(summary['deputies'])} deputies, keep-out {f['keep_out_m']:g} m between them "
            f"and {f['chief_keep_out_m']:g} m from the chief (plans: +{f['plan_margin_m']:g} m)",
            "  deputy   r0 (RM, m)                                  slot at t_f (RM, m)",
        ]
        for d, m in zip(scn["deputies"], summary["deputies"], strict=True):
            lines.append(
                f"  {m['name']:<8} {_vec(d['deputy']['r0_m'], '10.3f')}   "
                f"{_vec(m['desired_state_tf'][:3], '10.3f')}"
            )
    if "policy" in summary:
        p = summary["policy"]
        lines += [
            "",
            "closed-loop policy (mpc, nominal margins; formfly.policy)",
            f"  plan with {p['thrust_fraction']:.3g} a_max, turn at {p['plan_rate_fraction']:.3g}"
            f" omega_max (pointing {p['pointing_rate_fraction']:.3g}), aim at "
            f"{p['box_fraction']:.3g} of the box, re-plan outside {p['replan_band']:.3g} of it",
            f"  trim: the last {p['trim_time_s']:.4g} s ({p['trim_nodes']} nodes) at most "
            f"{p['trim_fraction']:.3g} a_max, gate {p['trim_gate_deg']:.3g} deg (elsewhere "
            f"{p['pointing_gate_deg']:.3g} deg)",
            f"  time reserve: {p['reserve_time_s']:.4g} s ({p['reserve_nodes']} nodes) of coast "
            "before the trim (the first plan flies half the longest that fits, up to it)",
            f"  tracker time constant 2/k = {p['tracker_time_constant_s']:.4g} s "
            f"({p['tracker_time_constant_s'] / g['Ts_s']:.3g} node periods); navigation filter "
            f"{p['filter_time_constant_s']:.4g} s",
        ]
    return "\n".join(lines)

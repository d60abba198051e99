"""Basilisk as the plant (formfly.basilisk_plant): the same commands through both plants, the
closed loop flown on Basilisk, the Monte Carlo on it, and the option without Basilisk."""

import csv

import numpy as np
import pytest

from formfly.basilisk_plant import BasiliskPlant
from formfly.cli import main
from formfly.geometry import Formation
from formfly.montecarlo import build_montecarlo
from formfly.simulation import Disturbances, Plant, simulate


def _commands(j: int) -> tuple[float, np.ndarray]:
    """Thrust (N) in on/off arcs up to 0.02 N, and a torque turning the body all the while."""
    u = 0.02 * max(0.0, np.sin(j / 150.0))
    torque = 1e-4 * np.array([np.sin(j / 40.0), np.cos(j / 55.0), np.sin(j / 70.0)])
    return u, torque


@pytest.mark.parametrize(
    "overrides, disturbances",
    [
        ({}, Disturbances()),
        ({"dynamics.j2": True}, Disturbances()),
        (
            {
                "dynamics.j2": True,
                "dynamics.drag": True,
                "dynamics.deputy_ballistic_m2_kg": 0.05,
                "dynamics.chief_ballistic_m2_kg": 0.005,
            },
            Disturbances(thrust_scale=1.01, thrust_axis_body=(-0.99995, 0.01, 0.0)),
        ),
    ],
    ids=["keplerian", "j2", "j2-drag-misaligned"],
)
def test_both_plants_fly_the_same_commands_to_the_same_state(paper, overrides, disturbances):
    """The same thrust and torque, open loop for 1000 s (2000 attitude steps, thrust arcs of
    up to 0.02 N, the body turning throughout): formfly's RK4 and Basilisk's hubs end within
    1 cm and 0.01 mm/s, the attitude within 1e-4°, the body rate within 1e-9 rad/s. The third
    case adds a differential drag (ballistic coefficients ten times apart: centimetres over
    the run) and a thruster 1 % strong and 0.6° off its axis."""
    scn = paper.with_overrides(overrides)
    formation = Formation.from_scenario(scn)
    T, n_sub, n = scn.attitude.T_s, 5, 2000
    X0 = scn.deputy.initial_state.tolist()
    ours = Plant(scn, formation, disturbances, n, T, n_sub)
    theirs = BasiliskPlant(scn, formation, disturbances, n, T, n_sub, X0)
    X1, X2 = list(X0), list(X0)
    for j in range(n):
        u, torque = _commands(j)
        X1, _ = ours.step(j, X1, u, torque)
        X2, _ = theirs.step(j, X2, u, torque)
    X1, X2 = np.array(X1), np.array(X2)
    assert np.linalg.norm(X1[:3] - X0[:3]) > 100.0  # (the commands moved the deputy)
    assert np.max(np.abs(X1[:3] - X2[:3])) <= 1e-2
    assert np.max(np.abs(X1[3:6] - X2[3:6])) <= 1e-5
    angle = 2.0 * np.degrees(np.arccos(min(1.0, abs(float(X1[6:10] @ X2[6:10])))))
    assert angle <= 1e-4
    # (both step the rotational dynamics by RK4 at the same 0.1 s: measured 1e-19 rad/s on
    # rates of 2e-4; a different inertia or torque frame is 1e-5 rad/s and more off)
    assert np.max(np.abs(X1[10:] - X2[10:])) <= 1e-9


def test_the_paper_run_lands_on_the_basilisk_plant(paper):
    """The closed loop on Basilisk's plant (perfect navigation): lands, its Δv within 3 % of
    the run on formfly's plant (measured: the same to 1e-6), the summary naming the plant."""
    ours = simulate(paper)
    theirs = simulate(paper.with_overrides({"simulation.plant": "basilisk"}))
    assert theirs.summary["plant"] == "basilisk" and ours.summary["plant"] == "formfly"
    assert theirs.landed and ours.landed
    assert theirs.summary["delta_v_mps"] == pytest.approx(ours.summary["delta_v_mps"], rel=0.03)
    # the RM trajectory, from Basilisk's inertial states, is formfly's to a millimetre
    assert np.max(np.abs(theirs.trajectory[:, 1:4] - ours.trajectory[:, 1:4])) <= 1e-3


def test_a_monte_carlo_on_the_basilisk_plant(paper, tmp_path):
    """Two draws of the default dispersions (J2, drag, relative GPS, thrust errors) through the
    campaign machinery on each plant: the same landings, terminal errors within 1 mm and
    1e-3 mm/s."""
    scn = paper.with_overrides({"montecarlo.modes": ["mpc"]})
    rows = {}
    for plant in ("formfly", "basilisk"):
        flown = scn.with_overrides({"simulation.plant": plant})
        build_montecarlo(flown, tmp_path / plant, 2, seed=1).run(1, progress=False)
        with open(tmp_path / plant / "results.csv") as f:
            rows[plant] = sorted(csv.DictReader(f), key=lambda r: int(r["run"]))
    assert len(rows["basilisk"]) == 2
    for ours, theirs in zip(rows["formfly"], rows["basilisk"], strict=True):
        assert ours["landed"] == theirs["landed"]
        for axis in range(3):
            key = f"terminal_position_error_m_{axis}"
            assert float(ours[key]) == pytest.approx(float(theirs[key]), abs=1e-3)
            key = f"terminal_velocity_error_mps_{axis}"
            assert float(ours[key]) == pytest.approx(float(theirs[key]), abs=1e-6)


def test_without_basilisk_the_option_says_how_to_install_it(monkeypatch, capsys, tmp_path):
    """No Basilisk: ``run --plant basilisk`` (and ``--set simulation.plant="basilisk"``) exits 2
    with one line naming the key, the value and the install command; formfly's plant runs."""
    import formfly.basilisk_plant as bp

    monkeypatch.setattr(bp, "basilisk_available", lambda: False)
    for args in (["--plant", "basilisk"], ["--set", 'simulation.plant="basilisk"']):
        assert main(["run", *args, "--out", str(tmp_path / "b")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "simulation.plant" in err and "basilisk" in err
        assert "pip install 'formfly[basilisk]'" in err
    assert main(["run", "--plant", "formfly", "--json", "--out", str(tmp_path / "f")]) == 0


def test_the_basilisk_hosted_example_flies_formflys_modules(paper):
    """examples/basilisk_hosted.py: formfly's navigation, guidance and attitude control as
    Basilisk Python modules at T and Ts, reading the spacecraft' state messages and writing
    the effector's force and torque messages. It lands, and its trajectory is that of
    ``simulate`` on Basilisk's plant (the same schedule) to 1e-6 m over the whole run."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "examples" / "basilisk_hosted.py"
    spec = importlib.util.spec_from_file_location("basilisk_hosted", path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    hosted = example.run("wu2010")
    reference = simulate(paper.with_overrides({"simulation.plant": "basilisk"}))
    assert hosted["landed"] and reference.landed
    assert hosted["rows"].shape == reference.trajectory.shape
    # (the same modules on the same plant and schedule: the same arithmetic, so no rounding of
    # its own; a module skipped or a step late moves the deputy by metres)
    assert np.max(np.abs(hosted["rows"][:, 1:14] - reference.trajectory[:, 1:14])) <= 1e-6
    assert hosted["delta_v_mps"] == pytest.approx(reference.summary["delta_v_mps"], rel=1e-9)


def test_a_state_changed_between_steps_is_flown_from_on_both_plants(paper):
    """Plant.step flies from the X it is given: a kick of 0.5 m and 1 mm/s written into X
    between steps (as ``simulate``'s kick does) is taken up by Basilisk's hubs too."""
    formation = Formation.from_scenario(paper)
    T, n_sub, n = paper.attitude.T_s, 5, 200
    X0 = paper.deputy.initial_state.tolist()
    ours = Plant(paper, formation, Disturbances(), n, T, n_sub)
    theirs = BasiliskPlant(paper, formation, Disturbances(), n, T, n_sub, X0)
    X1, X2 = list(X0), list(X0)
    kick = np.array([0.5, 0.0, 0.0, 0.0, 1e-3, 0.0])
    for j in range(n):
        if j == 100:
            X1[:6] = (np.asarray(X1[:6]) + kick).tolist()
            X2[:6] = (np.asarray(X2[:6]) + kick).tolist()
        u, torque = _commands(j)
        X1, _ = ours.step(j, X1, u, torque)
        X2, _ = theirs.step(j, X2, u, torque)
    assert np.max(np.abs(np.array(X1[:3]) - np.array(X2[:3]))) <= 1e-3
    assert np.max(np.abs(np.array(X1[3:6]) - np.array(X2[3:6]))) <= 1e-6

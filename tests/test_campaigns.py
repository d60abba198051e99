"""Studies and Monte Carlo campaigns: grids, infeasible rows, resume after a kill, executors."""

import csv
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from formfly import Formation, load_scenario
from formfly.cli import main
from formfly.guidance.program import OBJECTIVE_TOL_MPS
from formfly.scenario import parse_override
from formfly.studies import STUDIES, TIMING_KEYS, shooting_velocity


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def physics(rows):
    """Rows without the columns that measure time."""
    return [
        {k: v for k, v in r.items() if not any(k.startswith(t) for t in TIMING_KEYS)} for r in rows
    ]


@pytest.mark.parametrize("name", list(STUDIES))
def test_study_with_default_grid(name, tmp_path, capsys, paper):
    status = main(["study", name, "--out", str(tmp_path), "--workers", "2", "--json"])
    out, _ = capsys.readouterr()
    assert status == 0
    rows = json.loads(out)
    expected = int(np.prod([len(a.values) for a in STUDIES[name].axes]))
    assert len(rows) == expected == len(read_rows(tmp_path / "results.csv"))
    header = next(csv.reader((tmp_path / "results.csv").open()))
    assert header[: len(STUDIES[name].axes)] == [a.key for a in STUDIES[name].axes]
    assert (tmp_path / f"study_{name.replace('-', '_')}.png").stat().st_size > 10_000
    statuses = {r["status"] for r in rows}
    assert statuses <= {"optimal", "infeasible"}
    for r in rows:
        if r["status"] == "infeasible":
            assert "binds" in r["message"] and r["delta_v_mps"] is None
        else:
            # (the a-posteriori check's bound on Δv over the fuel objective; a σ that does
            # not bound its node's thrust is off by up to a_max Δt, 0.01 m/s)
            assert r["delta_v_mps"] <= r["objective_mps"] + OBJECTIVE_TOL_MPS
    if name == "amax":
        # a larger thrust bound only enlarges the feasible set: the optimum cannot get worse
        ok = [r for r in rows if r["status"] == "optimal"]
        objective = [r["objective_mps"] for r in sorted(ok, key=lambda r: r["guidance.a_max_mps2"])]
        assert all(b <= a * (1 + 1e-6) for a, b in itertools.pairwise(objective))
        assert rows[0]["status"] == "infeasible"  # 1 mm/s² cannot do it in 1000 s
    if name == "steps":
        assert any(r["status"] == "infeasible" for r in rows)  # short horizons
    if name == "include-angle":
        # near the shortest feasible horizon the paper's relaxation is loose: it breaks the limit
        shortest = min(rows, key=lambda r: r["guidance.N"])
        assert shortest["include_angle_violations"] > 0
        assert shortest["include_angle_max_deg"] > shortest["include_angle_limit_deg"]
        for r in rows:
            share = r["include_angle_share_over"]
            assert (share > 0) == (r["include_angle_violations"] > 0)


def test_shooting_angle_frame_keeps_the_error_speed(paper):
    f = Formation.from_scenario(paper)
    _, v_d0 = f.desired_state(0.0)
    v_e = paper.deputy.v0_mps - v_d0
    speeds = [np.linalg.norm(shooting_velocity(paper, f, phi) - v_d0) for phi in range(0, 360, 30)]
    # (a rotation in the shooting plane keeps the norm to a few eps; a wrong frame changes it
    # by O(1))
    assert np.allclose(speeds, np.linalg.norm(v_e), rtol=1e-12)
    # the paper's own v0 is one of the shooting angles (v_e0 lies in the X_s-Y_s plane)
    matches = [
        np.linalg.norm(shooting_velocity(paper, f, phi / 10) - paper.deputy.v0_mps)
        for phi in range(3600)
    ]
    assert min(matches) < 1e-3 * np.linalg.norm(v_e)


def test_killed_study_resumes_without_losing_points(tmp_path, capsys):
    out = tmp_path / "amax"
    cmd = [sys.executable, "-m", "formfly", "study", "amax", "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    results = out / "results.csv"
    # killed once three points are written, however long the machine takes to get there (a
    # fixed deadline failed on a loaded machine, where the first run also compiles the
    # kernels); the cap only keeps a hung study from hanging the suite
    deadline = time.monotonic() + 1200
    while proc.poll() is None and time.monotonic() < deadline:
        if results.exists() and len(results.read_text().splitlines()) >= 4:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = read_rows(results)
    assert 3 <= len(before) < 13
    status = main(["study", "amax", "--out", str(out), "--workers", "1", "--json"])
    _, err = capsys.readouterr()
    assert status == 0 and f"{len(before)} of 13 points already done" in err
    resumed = read_rows(results)
    fresh_dir = tmp_path / "fresh"
    main(["study", "amax", "--out", str(fresh_dir), "--workers", "1", "--json"])
    capsys.readouterr()
    assert physics(resumed) == physics(read_rows(fresh_dir / "results.csv"))
    # the points finished before the kill were kept, not recomputed
    kept = {r["point"]: r["plan_time_s"] for r in before}
    assert all(r["plan_time_s"] == kept[r["point"]] for r in resumed if r["point"] in kept)


@pytest.fixture(scope="module")
def small_mc_scenario(tmp_path_factory, paper):
    import tomli_w

    path = tmp_path_factory.mktemp("mc") / "small.toml"
    raw = dict(paper.raw)
    raw["guidance"] = {**raw["guidance"], "N": 90, "Ts_s": 10.0}
    path.write_text(tomli_w.dumps(raw))
    return path


def test_montecarlo_is_the_same_on_every_executor(small_mc_scenario, tmp_path, capsys):
    from dask.distributed import LocalCluster

    runs = ["montecarlo", str(small_mc_scenario), "--runs", "2", "--seed", "7", "--json"]
    assert main([*runs, "--out", str(tmp_path / "one"), "--workers", "1"]) == 0
    assert main([*runs, "--out", str(tmp_path / "pool"), "--workers", "2"]) == 0
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        assert (
            main([*runs, "--out", str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address])
            == 0
        )
    outs = capsys.readouterr().out.strip().splitlines()
    one, pool, dask = (
        physics(read_rows(tmp_path / d / "results.csv")) for d in ("one", "pool", "dask")
    )
    assert len(one) == 4 and one == pool == dask
    assert all(r["status"] == "done" for r in one)
    assert {r["guidance_mode"] for r in one} == {"mpc", "open-loop"}
    # the two modes of a run fly the same draw
    by_run = {}
    for r in one:
        by_run.setdefault(r["run"], set()).add(r["thrust_scale"])
    assert all(len(v) == 1 for v in by_run.values())
    summary = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert summary["runs"] == 2 and set(summary["by_mode"]) == {"mpc", "open-loop"}
    assert 0.0 <= summary["hit_rate"] <= 1.0 and summary["dispersions"]["j2"] is True
    assert (tmp_path / "one" / "montecarlo_terminal_scatter.png").exists()
    assert outs  # --json printed the summary


def test_montecarlo_without_dispersions_is_the_nominal_run(small_mc_scenario, tmp_path, capsys):
    from formfly.simulation import simulate

    quiet = ["--set", "montecarlo.j2=false", "--set", "montecarlo.modes=['mpc']"]
    quiet += ["--set", "montecarlo.drag=false", "--set", "montecarlo.sensor='truth'"]
    for key in (
        "ballistic_sigma_fraction",
        "nav_position_sigma_m",
        "nav_velocity_sigma_mps",
        "nav_attitude_sigma_deg",
        "nav_rate_sigma_deg_s",
        "thrust_magnitude_sigma",
        "thrust_misalignment_sigma_deg",
        "initial_attitude_sigma_deg",
        "initial_rate_sigma_deg_s",
    ):
        quiet += ["--set", f"montecarlo.{key}=0.0"]
    assert (
        main(
            [
                "montecarlo",
                str(small_mc_scenario),
                "--runs",
                "1",
                "--out",
                str(tmp_path),
                "--workers",
                "1",
                "--json",
                *quiet,
            ]
        )
        == 0
    )
    capsys.readouterr()
    row = read_rows(tmp_path / "results.csv")[0]
    # (the nominal run of the same scenario: its declared dispersions size the loop's margins)
    keys = dict(parse_override(v) for v in quiet[1::2])
    nominal = simulate(load_scenario(small_mc_scenario, keys)).summary
    # zero dispersions are exact no-ops (× 1, + 0, identity rotations) and the run is flown in
    # this process (one worker), the CSV's repr round-trips: the same arithmetic, equal but
    # for 1e-9 of room; one dispersion left on moves Δv by 1e-4 and up
    assert float(row["delta_v_mps"]) == pytest.approx(nominal["delta_v_mps"], rel=1e-9)
    assert float(row["terminal_position_error_m_0"]) == pytest.approx(
        nominal["terminal_position_error_m"][0], abs=1e-9
    )


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (
            ["study", "amax", "--grid", "guidance.a_max_mps2=[-0.001]"],
            "guidance.a_max_mps2 = -0.001",
        ),
        (["study", "amax", "--grid", "guidance.bogus=[1]"], "--grid"),
        (["study", "amax", "--grid", "guidance.a_max_mps2=abc"], "--grid"),
        (["study", "steps", "--grid", "guidance.N=[100.5]"], "whole numbers"),
        (["study", "maneuver-time", "--grid", "maneuver_time_s=[333]"], "whole number of steps"),
        (
            ["montecarlo", "--runs", "2", "--set", "montecarlo.nav_position_sigma_m=-1"],
            "montecarlo.nav_position_sigma_m = -1",
        ),
        (["montecarlo", "--runs", "2", "--set", "montecarlo.modes=['fast']"], "montecarlo.modes"),
        (["montecarlo", "--runs", "0"], "--runs"),
        (["study", "nope"], "invalid choice"),
    ],
)
def test_bad_campaign_input_exits_2(argv, needle, capsys, tmp_path):
    try:
        status = main([*argv, "--out", str(tmp_path)])
    except SystemExit as exc:
        status = exc.code
    _, err = capsys.readouterr()
    assert status == 2 and needle in err and err.count("\n") == 1


def test_out_folder_of_another_campaign_is_refused(tmp_path, capsys):
    assert (
        main(
            [
                "study",
                "amax",
                "--out",
                str(tmp_path),
                "--workers",
                "1",
                "--grid",
                "guidance.a_max_mps2=[0.002]",
            ]
        )
        == 0
    )
    status = main(
        [
            "study",
            "amax",
            "--out",
            str(tmp_path),
            "--workers",
            "1",
            "--grid",
            "guidance.a_max_mps2=[0.003]",
        ]
    )
    _, err = capsys.readouterr()
    assert status == 2 and "holds a different campaign" in err


def test_a_new_study_is_one_entry(tmp_path, capsys, paper, monkeypatch):
    """A study registered as one StudyDef (a derived axis, its figure) runs through the CLI
    with nothing else changed: the axis's overrides reach the plan, the figure is drawn."""
    import formfly.studies as studies

    def omega_of_ratio(raw, values):
        return {"guidance.omega_max_deg_s": raw["guidance"]["omega_max_deg_s"] * values["ratio"]}

    entry = studies.StudyDef(
        "slew-rate",
        (studies.Axis("ratio", (0.5, 1.0), derive=omega_of_ratio),),
        "Fuel against the slew-rate bound",
        studies.evaluate_point,
        tuple(studies.ROW_KEYS),
        figure=studies.StudyFigure(
            x=lambda r: r["ratio"],
            xlabel=lambda scn: "omega_max / scenario's",
            curves=(studies.Curve("delta_v_mps", "delta-v"),),
        ),
    )
    monkeypatch.setitem(studies.STUDIES, "slew-rate", entry)
    status = main(["study", "slew-rate", "--out", str(tmp_path), "--workers", "1", "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert status == 0 and [r["ratio"] for r in rows] == [0.5, 1.0]
    # the include-angle limit is omega_max Ts: the derived override is what was planned
    base = math.degrees(paper.guidance.omega_max_rad_s) * paper.guidance.Ts_s
    limits = [r["include_angle_limit_deg"] for r in rows]
    assert limits == pytest.approx([0.5 * base, base], rel=1e-12)  # (a few roundings: ~4 eps)
    assert (tmp_path / "study_slew_rate.png").stat().st_size > 10_000

"""``formfly study robustness``: the family of scenarios, its rows, resume and exit status.

A full closed-loop run takes ~8 s at N = 200, so the runs here use a cheap base scenario
(N = 90, Ts = 10 s: ~2 s a run) and a family cut down with ``--grid KEY=[]``.
"""

import csv
import json
import re

import numpy as np
import pytest

from formfly import Formation
from formfly.cli import main
from formfly.scenario import apply_overrides
from formfly.studies import (
    CLOSED_LOOP,
    STUDIES,
    build_study,
    random_attitude,
    shooting_velocity,
    study_names,
)

CHEAP = ["--set", "guidance.N=90", "--set", "guidance.Ts_s=10.0"]
AXES = ("guidance.N", "guidance.a_max_mps2", "attitude_seed", "shooting_angle_deg")
VARYING = ["guidance.N", "guidance.a_max_mps2", "attitude_seed"]
VARYING += [f"deputy.q0_{i}" for i in range(4)] + ["shooting_angle_deg"]


def family(**axes):
    """``--grid`` arguments keeping only the given axes (by their key, dots as ``__``)."""
    args = []
    for key in AXES:
        args += ["--grid", f"{key}={axes.get(key.replace('.', '__'), [])}"]
    return args


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def study(capsys, out, *argv):
    status = main(["study", "robustness", *argv, "--out", str(out), "--workers", "1"])
    stdout, stderr = capsys.readouterr()
    return status, stdout, stderr


def changed_keys(base, raw):
    """``section.key`` of every value that differs between two raw scenarios."""
    keys = set()
    for section in base.keys() | raw.keys():
        a, b = base.get(section), raw.get(section)
        if not (isinstance(a, dict) or isinstance(b, dict)):
            keys |= {section} if a != b else set()
            continue
        a, b = a or {}, b or {}
        keys |= {f"{section}.{k}" for k in a.keys() | b.keys() if a.get(k) != b.get(k)}
    return keys


def test_default_family_varies_one_thing_at_a_time(paper, tmp_path):
    assert "robustness" in study_names() and "robustness" not in STUDIES
    campaign = build_study("robustness", paper, tmp_path / "never-run")
    points = campaign.points
    assert len(points) == 27 and [p["index"] for p in points] == list(range(27))
    assert not (tmp_path / "never-run").exists()  # building runs nothing
    assert campaign.header[: len(VARYING) + 4] == [*VARYING, "point", "varies", "status", "landed"]
    by = {}
    for p in points:
        by.setdefault(p["varies"], []).append(p)
        # one scenario key per point, and the flown scenario differs from the base in it alone
        (key,) = p["overrides"]
        assert key == {"shooting_angle_deg": "deputy.v0_mps"}.get(p["varies"], p["varies"])
        assert changed_keys(paper.raw, apply_overrides(paper.raw, p["overrides"])) <= {key}
        paper.with_overrides(p["overrides"])  # valid
    assert {k: len(v) for k, v in by.items()} == {
        "guidance.N": 3,
        "guidance.a_max_mps2": 2,
        "deputy.q0": 10,
        "shooting_angle_deg": 12,
    }
    assert [p["overrides"]["guidance.N"] for p in by["guidance.N"]] == [150, 200, 300]
    assert [p["overrides"]["guidance.a_max_mps2"] for p in by["guidance.a_max_mps2"]] == [
        0.002,
        0.005,
    ]
    # random attitudes: unit quaternions, reproducible from their seed alone, all different
    seeds = [p["values"]["attitude_seed"] for p in by["deputy.q0"]]
    assert seeds == list(range(10))
    q0 = np.array([p["overrides"]["deputy.q0"] for p in by["deputy.q0"]])
    assert np.allclose(np.linalg.norm(q0, axis=1), 1.0, atol=1e-14)  # (normalized: a few eps)
    assert np.array_equal(q0, [random_attitude(s) for s in seeds])
    assert np.array_equal(q0, np.array([p["values"]["deputy.q0"] for p in by["deputy.q0"]]))
    assert np.all(q0[:, 3] >= 0.0) and len({tuple(q) for q in q0}) == 10
    # the shooting-angle states: every 30 deg, r0 and |v_e0| kept
    f = Formation.from_scenario(paper)
    _, v_d0 = f.desired_state(0.0)
    phis = [p["values"]["shooting_angle_deg"] for p in by["shooting_angle_deg"]]
    assert phis == [float(a) for a in range(0, 360, 30)]
    for p, phi in zip(by["shooting_angle_deg"], phis, strict=True):
        v0 = np.array(p["overrides"]["deputy.v0_mps"])
        # (the study's own call of the same function: the same arithmetic, ~1 ulp of 1 m/s
        # allowed; another angle's velocity is centimetres per second away)
        assert np.allclose(v0, shooting_velocity(paper, f, phi), rtol=0, atol=1e-15)
        # (a rotation in the shooting plane keeps the norm to a few eps)
        assert np.linalg.norm(v0 - v_d0) == pytest.approx(
            np.linalg.norm(paper.deputy.v0_mps - v_d0), rel=1e-12
        )
        assert np.array_equal(paper.with_overrides(p["overrides"]).deputy.r0_m, paper.deputy.r0_m)


def test_random_attitudes_are_uniform_rotations():
    q = np.array([random_attitude(s) for s in range(4000)])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    # uniform on the unit 3-sphere (up to sign): E[q_i^2] = 1/4, vector part centred
    assert np.allclose(np.mean(q**2, axis=0), 0.25, atol=0.02)
    assert np.allclose(np.mean(q[:, :3], axis=0), 0.0, atol=0.03)
    assert np.array_equal(random_attitude(7), random_attitude(7))


def test_grid_replaces_and_drops_parts_of_the_family(paper, tmp_path):
    grids = ["guidance.N=[120, 160]", "attitude_seed=[5]", "shooting_angle_deg=[]"]
    points = build_study("robustness", paper, tmp_path, grids).points
    assert [(p["varies"], next(iter(p["values"].values()))) for p in points] == [
        ("guidance.N", 120),
        ("guidance.N", 160),
        ("guidance.a_max_mps2", 0.002),
        ("guidance.a_max_mps2", 0.005),
        ("deputy.q0", 5),
    ]


@pytest.mark.parametrize(
    ("grid", "needle"),
    [
        ("attitude_seed=[1.5]", "whole numbers"),
        ("attitude_seed=[-1]", "whole numbers"),
        ("guidance.N=[100.5]", "whole numbers"),
        ("guidance.Ts_s=[4]", "--grid"),
        ("guidance.a_max_mps2=[-0.001]", "guidance.a_max_mps2 = -0.001"),
    ],
)
def test_bad_family_input_exits_2(grid, needle, tmp_path, capsys):
    status, _, err = study(capsys, tmp_path, "--grid", grid)
    assert status == 2 and needle in err and err.count("\n") == 1


def test_an_empty_axis_is_refused_outside_a_family(tmp_path, capsys):
    status = main(["study", "amax", "--grid", "guidance.a_max_mps2=[]", "--out", str(tmp_path)])
    _, err = capsys.readouterr()
    assert status == 2 and "--grid" in err


def test_study_end_to_end_with_an_infeasible_point_and_resume(tmp_path, capsys):
    argv = [*CHEAP, *family(guidance__N=[60, 90], attitude_seed=[3]), "--json"]
    status, out, _ = study(capsys, tmp_path, *argv)
    rows = json.loads(out)  # --json: the rows, as for the other studies
    csv_rows = read_rows(tmp_path / "results.csv")
    assert len(rows) == len(csv_rows) == 3
    assert list(csv_rows[0])[: len(VARYING) + 2] == [*VARYING, "point", "varies"]
    infeasible, flown, turned = rows
    # N = 60 at Ts = 10 s cannot reach the box: a row with the first plan's one-line reason
    assert infeasible["guidance.N"] == 60 and infeasible["status"] == "infeasible"
    assert infeasible["landed"] is False and infeasible["delta_v_mps"] is None
    assert infeasible["message"].startswith("no feasible plan for N = 60")
    assert "\n" not in infeasible["message"]
    for row in (flown, turned):
        in_box = [row[f"in_box_{i}"] for i in range(6)]
        assert row["landed"] == all(in_box)
        assert row["status"] == ("landed" if row["landed"] else "missed")
        assert row["terminal_position_error_inf_m"] == max(
            abs(row[f"terminal_position_error_m_{i}"]) for i in range(3)
        )
        assert row["terminal_velocity_error_inf_mps"] == max(
            abs(row[f"terminal_velocity_error_mps_{i}"]) for i in range(3)
        )
        assert row["delta_v_mps"] > 0 and row["plan_delta_v_mps"] > 0 and row["replans"] > 0
        assert row["N"] == 90 and row["wall_time_s"] > 0
    # blank where not varied
    assert flown["guidance.N"] == 90 and flown["attitude_seed"] is None
    assert flown["deputy.q0_0"] is None and flown["shooting_angle_deg"] is None
    assert turned["guidance.N"] is None and turned["varies"] == "deputy.q0"
    assert turned["attitude_seed"] == 3
    assert [turned[f"deputy.q0_{i}"] for i in range(4)] == list(random_attitude(3))
    # the summary and the exit status agree with the rows
    summary = json.loads((tmp_path / "summary.json").read_text())
    landed = sum(r["landed"] for r in rows)
    assert summary["points"] == 3 and summary["feasible"] == 2 and summary["infeasible"] == 1
    assert summary["landed"] == landed and summary["landing_rate"] == landed / 2
    assert summary["landing_rate_percent"] == pytest.approx(50.0 * landed)
    assert [m["point"] for m in summary["missed_points"]] == [
        r["point"] for r in rows if r["status"] == "missed"
    ]
    assert summary["infeasible_points"][0]["message"] == infeasible["message"]
    assert status == (0 if landed == 2 else 4)
    assert (tmp_path / "study_robustness.png").stat().st_size > 10_000

    # re-running with the same --out flies nothing again
    before = (tmp_path / "results.csv").read_text()
    status2, text, err = study(capsys, tmp_path, *argv[:-1])
    assert status2 == status and "3 of 3 points already done" in err
    assert (tmp_path / "results.csv").read_text() == before
    first = text.splitlines()[0]
    assert re.fullmatch(
        rf"robustness: {landed} of 2 feasible points landed \({50.0 * landed:.1f} %\), "
        r"1 infeasible",
        first,
    )
    assert "infeasible point  0  guidance.N = 60: no feasible plan" in text

    # a kill loses only the points in flight: drop a row, and only it is computed again
    lines = before.splitlines()
    (tmp_path / "results.csv").write_text("\n".join([lines[0], *lines[2:]]) + "\n")
    _, _, err = study(capsys, tmp_path, *argv)
    assert "2 of 3 points already done" in err
    after = read_rows(tmp_path / "results.csv")
    assert after[1:] == csv_rows[1:]  # kept as they were, wall times included
    assert {k: v for k, v in after[0].items() if k != "wall_time_s"} == {
        k: v for k, v in csv_rows[0].items() if k != "wall_time_s"
    }


def test_a_point_flown_outside_the_box_exits_4(tmp_path, capsys):
    # the paper's open loop: the first burn 32 deg off the initial axis, nothing corrects it
    argv = [*CHEAP, "--set", "guidance.mode='open-loop'", *family(shooting_angle_deg=[0])]
    status, text, _ = study(capsys, tmp_path, *argv)
    (row,) = read_rows(tmp_path / "results.csv")
    assert row["status"] == "missed" and row["landed"] == "False"
    assert row["guidance_mode"] == "open-loop" and row["varies"] == "shooting_angle_deg"
    assert status == 4
    lines = text.splitlines()
    assert lines[0] == "robustness: 0 of 1 feasible points landed (0.0 %), 0 infeasible"
    assert lines[1].lstrip().startswith("missed") and "shooting_angle_deg = 0" in lines[1]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["missed"] == 1 and summary["missed_points"][0]["point"] == 0


def _fake(statuses):
    """An evaluator returning the given statuses in point order (no flight)."""

    def evaluate(context, point):
        status = statuses[point["index"]]
        landed = status == "landed"
        row = {**point["values"], "varies": point["varies"], "status": status, "landed": landed}
        if status in ("landed", "missed"):
            err = 0.01 if landed else 1.0
            row |= {
                "terminal_position_error_inf_m": err,
                "terminal_velocity_error_inf_mps": err / 100,
                "in_box": [landed] * 6,
            }
        else:
            row["message"] = f"{status}: why"
        return row

    return evaluate


@pytest.mark.parametrize(
    ("statuses", "expected", "first"),
    [
        (["landed", "landed", "infeasible"], 0, "2 of 2 feasible points landed (100.0 %)"),
        (["infeasible", "infeasible", "infeasible"], 0, "0 of 0 feasible points landed (n/a)"),
        (["landed", "missed", "infeasible"], 4, "1 of 2 feasible points landed (50.0 %)"),
        (["landed", "failed", "missed"], 4, "1 of 2 feasible points landed (50.0 %)"),
        (["landed", "failed", "landed"], 5, "2 of 2 feasible points landed (100.0 %)"),
    ],
)
def test_exit_status_follows_the_rows(statuses, expected, first, tmp_path, capsys, monkeypatch):
    import dataclasses

    fake = dataclasses.replace(CLOSED_LOOP["robustness"], evaluate=_fake(statuses))
    monkeypatch.setitem(CLOSED_LOOP, "robustness", fake)
    status, text, _ = study(capsys, tmp_path, *family(shooting_angle_deg=[0, 90, 180]))
    assert status == expected
    assert text.splitlines()[0].startswith(f"robustness: {first}, ")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["points"] == 3 and summary["missed"] == statuses.count("missed")
    assert len(summary["infeasible_points"]) == 3 - summary["feasible"]


def test_closed_loop_studies_are_families():
    assert all(s.family for s in CLOSED_LOOP.values())
    assert not any(s.family for s in STUDIES.values())

"""The command line: describe, and bad input as docs/guide.md says (exit 2, one line, no
traceback)."""

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formfly import Formation, load_scenario
from formfly.cli import main


def run_cli(capsys, *argv):
    """Run ``formfly ARGV`` in-process; (exit status, stdout, stderr)."""
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def test_describe_json_contract_keys(capsys, paper):
    status, out, err = run_cli(capsys, "describe", "--json")
    assert status == 0 and err == ""
    summary = json.loads(out)
    for key in (
        "chief_period_s",
        "desired_state_t0",
        "desired_state_tf",
        "initial_error",
        "t_f_s",
        "scenario",
    ):
        assert key in summary
    # the chief's period from Kepler's third law, independently
    assert summary["chief_period_s"] == pytest.approx(
        2 * math.pi * math.sqrt(paper.chief.a_m**3 / 3.986e14)
    )
    assert summary["t_f_s"] == 1000.0
    x0 = np.concatenate([paper.deputy.r0_m, paper.deputy.v0_mps])
    assert np.allclose(np.array(summary["initial_error"]) + summary["desired_state_t0"], x0)
    # the desired state at t_f is the natural motion from t = 0
    from formfly import propagate_relative

    f = Formation.from_scenario(paper)
    xf = propagate_relative(f, summary["desired_state_t0"], [0.0, 1000.0])[-1]
    assert np.allclose(xf, summary["desired_state_tf"], atol=1e-6)
    assert summary["scenario"]["guidance"]["omega_max_rad_s"] == pytest.approx(math.radians(0.8))


def test_describe_text_and_overrides(capsys):
    status, out, _ = run_cli(
        capsys, "describe", "--set", "guidance.N=140", "--set", "guidance.Ts_s=5"
    )
    assert status == 0
    assert "t_f = 700 s" in out and "perigee altitude 492.444 km" in out


def test_describe_from_file(capsys, tmp_path, paper):
    import tomli_w

    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(dict(paper.raw, name="fromfile")))
    status, out, _ = run_cli(capsys, "describe", str(path), "--json")
    assert status == 0 and json.loads(out)["name"] == "fromfile"


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["describe", "--set", "guidance.N=1"], "guidance.N = 1"),
        (["describe", "--set", "chief.e=1.5"], "chief.e = 1.5"),
        (["describe", "--set", "deputy.colour=3"], "deputy.colour = 3: unknown key"),
        (["describe", "--set", "deputy.r0_m=[1, nan, 2]"], "deputy.r0_m[1] = NaN"),
        (["describe", "--set", "guidance.Ts_s=abc"], 'guidance.Ts_s = "abc"'),
        (["describe", "--set", "guidance.Ts_s=0.001"], "guidance.Ts_s = 0.001: is shorter"),
        (["describe", "--set", "nonsense"], "--set"),
        (["describe", "no/such/file.toml"], "no/such/file.toml"),
        (["describe", "--bogus"], "unrecognized arguments"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv, needle):
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse's own usage errors leave through SystemExit
        status = exc.code
    _, err = capsys.readouterr()
    assert status == 2
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


@given(
    st.sampled_from(["guidance.N", "chief.e", "deputy.q0", "deputy.inertia_kgm2", "attitude.G"]),
    st.sampled_from(["-1", "1e400", "nan", "[1,2]", "'x'", "[[1]]", "true", "{a=1}", "0"]),
)
def test_cli_bad_values_never_traceback(key, value):
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main(["describe", "--set", f"{key}={value}"])
    if status != 0:
        assert status == 2
        assert err.getvalue().count("\n") == 1 and key in err.getvalue()
    else:
        load_scenario("wu2010", [f"{key}={value}"])  # really valid


def test_console_script_subprocess():
    """The installed entry point, as a user runs it: exit 2 and one stderr line, no traceback."""
    bad = subprocess.run(
        [sys.executable, "-m", "formfly", "describe", "--set", "deputy.mass_kg=-5"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        "formfly: error: deputy.mass_kg = -5: input should be greater than 0"
    ]
    good = subprocess.run(
        [sys.executable, "-m", "formfly", "describe", "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert good.returncode == 0 and json.loads(good.stdout)["name"] == "wu2010"


PLAN_SUMMARY_KEYS = [
    "status",
    "delta_v_mps",
    "objective_mps",
    "propellant_kg",
    "include_angle_max_deg",
    "include_angle_limit_deg",
    "include_angle_violations",
    "include_angle_threshold_mps2",
    "terminal_position_error_m",
    "terminal_velocity_error_mps",
    "control_hold",
    "N",
    "Ts_s",
    "solve_time_s",
    "plan_time_s",
]


def test_plan_command_writes_contract_files(capsys, tmp_path):
    """The shipped scenario's plan, end to end through the CLI."""
    import csv

    status, out, err = run_cli(capsys, "plan", "--out", str(tmp_path), "--json")
    assert status == 0, err
    summary = json.loads(out)
    assert summary == json.loads((tmp_path / "summary.json").read_text())
    for key in PLAN_SUMMARY_KEYS:
        assert key in summary, key
    assert summary["status"] == "optimal" and summary["control_hold"] == "zoh"
    rows = list(csv.reader((tmp_path / "plan.csv").open()))
    assert rows[0] == [
        "t_s",
        "x_m",
        "y_m",
        "z_m",
        "vx_mps",
        "vy_mps",
        "vz_mps",
        "ax_mps2",
        "ay_mps2",
        "az_mps2",
        "sigma_mps2",
    ]
    table = np.array(rows[1:], dtype=float)
    assert table.shape == (201, 11)
    assert np.allclose(table[:, 0], np.arange(201) * 5.0)
    # Δv recomputed from the CSV's thrust columns
    assert np.sum(np.linalg.norm(table[:-1, 7:10], axis=1)) * 5.0 == pytest.approx(
        summary["delta_v_mps"]
    )
    for name in (
        "plan_trajectory_3d",
        "plan_thrust_components",
        "plan_thrust_magnitude",
        "plan_include_angle",
    ):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000


def test_plan_text_output(capsys, tmp_path):
    status, out, _ = run_cli(
        capsys, "plan", "--out", str(tmp_path), "--set", "guidance.control_hold='foh'"
    )
    assert status == 0
    assert "plan: optimal" in out and "foh" in out and "in box            all axes" in out


@pytest.mark.parametrize(
    ("command", "N"),
    [("plan", "10000000"), ("run", "10000000"), ("plan", "99999999999999999999999")],
)
def test_a_horizon_that_does_not_fit_in_memory_is_refused_before_building(command, N, tmp_path):
    """A horizon whose programs would not fit in memory (40 kB per node and program: 1.2 TB at
    N = 10⁷) is refused with the estimate and the largest N that fits (exit 2, one line, in
    seconds), before anything is allocated — it used to grow until killed, or to print a
    MemoryError traceback."""
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "formfly", command, "--set", f"guidance.N={N}",
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True, check=False, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert time.perf_counter() - t0 < 30.0  # (the acceptance bound is 5 s; CI machines vary)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert lines[0].startswith(f"formfly: error: guidance.N = {N}: planning needs about ")
    assert "(it grows as N)" in lines[0] and "available; N ≤ " in lines[0]


def test_the_memory_estimate_bounds_the_growth_of_a_measured_plan():
    """Peak resident memory of plans measured in fresh processes (N = 400 and 3200,
    initial-attitude cones on) grows by less than the estimate's growth, and by more than a
    quarter of it: memory linear in N, and an estimate that is a bound, not a wild one."""
    from formfly.guidance.program import program_memory_bytes

    def peak(n: int) -> float:
        code = (
            "import formfly\n"
            # warm first: the compiled integrators' loading (numba, LLVM) peaks on its own
            "formfly.plan(formfly.load_scenario('wu2010', {'guidance.N': 20}))\n"
            "open('/proc/self/clear_refs', 'w').write('5')\n"  # the peak, reset to now
            f"s = formfly.load_scenario('wu2010', {{'guidance.N': {n},"
            " 'guidance.respect_initial_attitude': True})\n"
            "assert formfly.plan(s).status == 'optimal'\n"
            # VmHWM, the process's own peak (ru_maxrss keeps the forking parent's across exec)
            "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0])\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
        )
        return float(done.stdout.split()[-2]) * 1024.0  # "VmHWM:  142000 kB"

    small, large = peak(400), peak(3200)
    assert small < program_memory_bytes(400, programs=1)
    growth = program_memory_bytes(3200) - program_memory_bytes(400)
    assert 0.25 * growth < large - small < growth


def test_terminal_text_units_and_plurals():
    """Positions past 1 m in m, not thousands of cm; "1 iteration"; fallbacks per rung."""
    from formfly.report import fallbacks_text, in_box_text, plural, position_text

    assert position_text([-8.492, 12.232, -21.825]) == "[-8.492, +12.232, -21.825] m"
    assert position_text([0.0227, -0.0194, 0.0092]) == "[+2.270, -1.940, +0.920] cm"
    assert plural(1, "iteration") == "1 iteration" and plural(2, "iteration") == "2 iterations"
    assert fallbacks_text({"4": 2, "1": 39}) == "rung 1: 39, rung 4: 2"
    assert fallbacks_text({}) == "none"
    assert in_box_text([True, False, True, False, True, True]) == "NOT all axes: out on y, vx"


def test_progress_is_a_few_lines_when_stderr_is_not_a_terminal(tmp_path):
    """Piped to a log, `run` writes at most one progress line per 10 %, no carriage returns
    (tqdm's bar wrote 16 KB of them)."""
    done = subprocess.run(
        [sys.executable, "-m", "formfly", "run", "--out", str(tmp_path / "run")],
        capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr
    assert len(done.stderr.splitlines()) <= 10


def test_a_resumed_study_says_so_on_stdout(capsys, tmp_path):
    out = str(tmp_path / "amax")
    assert main(["study", "amax", "--out", out]) == 0
    first = capsys.readouterr().out
    assert "resumed:" not in first
    assert main(["study", "amax", "--out", out]) == 0
    again = capsys.readouterr().out
    assert "resumed: 13 of 13 points were already in" in again


def test_a_failed_run_leaves_no_file_of_an_earlier_one(capsys, tmp_path, monkeypatch):
    """A refused run (exit 3) in a folder that held a landed run leaves only its own summary:
    no stale "inside the box" report, figures or trajectory. The default folder names the
    mode, so an open-loop run does not overwrite the mpc one."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--set", 'guidance.mode="open-loop"']) == 4  # the paper's open loop misses
    folder = tmp_path / "out" / "run-wu2010-open-loop"
    assert (folder / "report.html").exists() and (folder / "trajectory.csv").exists()
    assert main(["run", "--set", 'guidance.mode="open-loop"', "--set", "guidance.N=60"]) == 3
    assert sorted(p.name for p in folder.iterdir()) == ["summary.json"]
    assert json.loads((folder / "summary.json").read_text())["status"] == "infeasible"
    assert not (tmp_path / "out" / "run-wu2010").exists()
    capsys.readouterr()


def _interrupt(argv, when, timeout=120):
    """Start ``formfly ARGV``, send Ctrl-C (SIGINT) once ``when(lines)`` holds (``lines``: its
    stderr so far, read as it comes); (status, stderr)."""
    import signal
    import threading
    import time

    # (Ctrl-C as at a terminal: a suite started as a background job has SIGINT ignored, and a
    # child inherits that, so that Python never raises KeyboardInterrupt in it and the command
    # runs to its end)
    proc = subprocess.Popen(
        [sys.executable, "-m", "formfly", *argv],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    start = time.monotonic()
    while not when(lines) and time.monotonic() - start < timeout and proc.poll() is None:
        time.sleep(0.1)
    assert proc.poll() is None, "finished before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    reader.join(timeout=60)
    return proc.returncode, "".join(lines)


def test_ctrl_c_in_a_campaign_keeps_the_finished_points_and_resumes(tmp_path):
    """Ctrl-C mid-campaign (two worker processes): one line saying what was kept and how to
    resume, exit 130, no traceback; the same command then flies only what is missing."""
    out = tmp_path / "mc"
    argv = ["montecarlo", "--runs", "4", "--workers", "2", "--set", 'montecarlo.modes=["mpc"]',
            "--set", 'navigation.sensor="truth"', "--out", str(out)]  # fmt: skip
    results = out / "results.csv"

    def one_row(_lines):
        return results.exists() and len(results.read_text().splitlines()) >= 2

    status, err = _interrupt(argv, one_row)
    assert status == 130 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        f"formfly: interrupted; the points finished so far are in {out}/results.csv; "
        "the same command resumes from them"
    )
    kept = len(results.read_text().splitlines()) - 1
    assert 1 <= kept < 4
    again = subprocess.run(
        [sys.executable, "-m", "formfly", *argv, "--json"],
        capture_output=True, text=True, check=True, timeout=300,
    )  # fmt: skip
    assert json.loads(again.stdout)["resumed"] == kept
    assert len(results.read_text().splitlines()) - 1 == 4


def test_ctrl_c_in_a_run_says_nothing_was_written(tmp_path):
    out = tmp_path / "run"
    # (a run long enough, 10 000 s of relative GPS with J2 in 2000 nodes, to be still flying
    # when interrupted: its first progress line comes 2 s in, at the first tenth after that,
    # 10 % of a 19 s flight on two cores)
    argv = ["run", "--set", 'navigation.sensor="relative-gps"', "--set", "dynamics.j2=true",
            "--set", "guidance.N=2000", "--out", str(out)]  # fmt: skip
    # (interrupted in flight: after its first progress line, whatever the machine's load)
    status, err = _interrupt(argv, lambda lines: any("formfly run" in x for x in lines))
    assert status == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == (
        f"formfly: interrupted; nothing of this run was written in {out}"
    )
    assert not (out / "summary.json").exists()

"""The exported C solver (``formfly export-solver``): compiled with the system's compiler and
called from Python, it gives the Python planner's plans, on the loop's own programs and on a
family of initial states and attitudes; its solve calls no allocator."""

import json
import math
import subprocess

import numpy as np
import pytest

import formfly.simulation as simulation
from formfly import load_scenario
from formfly.cli import main
from formfly.export import ExportedSolver, compiler, export_solver, recording_programs
from formfly.guidance import banded
from formfly.guidance.program import CONIC_SOLVERS, register_solver

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler on this machine")


class _FirstPlanOnly(Exception):
    """Stops a run once its first plan is made (the progress callback raises it)."""


def _first_plan_programs(scenario):
    """The programs of the closed loop's first plan of ``scenario`` (its successive
    iterates), without flying the run."""

    def stop(step, total):
        raise _FirstPlanOnly

    with recording_programs() as seen:
        try:
            simulation.simulate(scenario, progress=stop)
        except _FirstPlanOnly:
            pass
    return seen


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    info = export_solver(load_scenario("wu2010"), out)
    return out, info, ExportedSolver(out)


#: The C solver against the Python banded solver, both at one gap: the same iterations (it is
#: a transliteration) summed in other orders (C loops; BLAS dot and gemm in numba), so they
#: agree to the rounding of the last Newton steps, measured 3e-14 of the objective on three
#: OpenBLAS kernels; 1e-9 leaves that 1e4 of room (the KKT's condition near the optimum),
#: and a solver that stopped elsewhere would differ by up to the gap, 1e-4.
SAME_ITERATIONS_REL = 1e-9


def _printed_9g(value: float) -> float:
    """Half a unit in the last digit of ``value`` printed as %.9g (the example's output):
    0.5 × 10^(e − 8), e its decimal exponent; up to 5e-9 of it."""
    return 0.5 * 10.0 ** (math.floor(math.log10(abs(value))) - 8)


def _thrust_scale(program):
    """σ̃_max of the program (the b of its σ̃ ≤ σ̃_max rows), for thrust tolerances."""
    return float(np.max(program.b[program.zero : program.zero + program.nonneg]))


def test_the_c_solver_gives_the_python_plan_on_a_family(exported):
    """Every program of the exported shape met by the first plans of 8 scenarios (the paper's
    and seven with seeded random initial attitudes and start offsets up to 20 %): the C
    solver answers optimal, with the Python banded solver's objective to 1e-9 and its
    variables to 1e-6 σ̃_max (both at the loop's duality gap); and no further above
    Clarabel's optimum (at 1e-7) than that gap allows, nor below it by more than 1e-6.
    (One loaded solver solves them in turn: their initial-attitude cones differ, so cones
    go dead and live between solves of its static workspace.)"""
    _out, _info, solver = exported
    base = load_scenario("wu2010")
    rng = np.random.default_rng(7)
    scenarios = [base]
    for _ in range(7):
        q = rng.normal(size=4)
        scale = 1.0 + rng.uniform(-0.2, 0.2, size=3)
        scenarios.append(
            base.with_overrides(
                {
                    "deputy.q0": (q / np.linalg.norm(q)).tolist(),
                    "deputy.r0_m": (np.asarray(base.deputy.r0_m) * scale).tolist(),
                }
            )
        )
    checked = 0
    for scn in scenarios:
        for program in _first_plan_programs(scn):
            if program.status != "optimal" or not solver.fits(
                program.A, program.zero, program.nonneg, program.soc_dims
            ):
                continue
            status, x, _ = solver(*program.args())
            assert status == "optimal"
            gap = program.gap_tolerance()
            assert gap == simulation.MPC_GAP_TOLERANCE
            py_status, x_py, _ = banded.solve_banded(*program.args(), gap)
            ref_status, x_ref, _ = CONIC_SOLVERS["CLARABEL"](*program.args())
            assert py_status == ref_status == "optimal"
            q = program.q
            assert q @ x == pytest.approx(q @ x_py, rel=SAME_ITERATIONS_REL)
            optimum = q @ x_ref
            assert optimum * (1 - 1e-6) <= q @ x <= optimum * (1 + gap + 1e-6)
            assert np.max(np.abs(x - x_py)) <= 1e-6 * _thrust_scale(program)
            checked += 1
    assert checked >= 8, checked


def test_the_loop_flies_the_c_solvers_first_plan(exported, monkeypatch):
    """The closed loop with the C solver first on its list: the same first plan (thrust to
    1e-6 a_max) and the same landing as with the Python solver, the Δv within the loop's
    gap (the C solver keeps no iterate, so the next re-plan starts cold where Python's
    starts warm: two answers, each within the gap of its program's optimum)."""
    _out, _info, solver = exported
    scenario = load_scenario("wu2010")
    reference = simulation.simulate(scenario)
    register_solver("EXPORTED_TEST", solver)
    try:
        monkeypatch.setattr(simulation, "MPC_SOLVERS", ("EXPORTED_TEST", *simulation.MPC_SOLVERS))
        with_c = simulation.simulate(scenario)
    finally:
        CONIC_SOLVERS.pop("EXPORTED_TEST")
    a_max = scenario.guidance.a_max_mps2
    assert with_c.first_plan.summary["solver"] == "EXPORTED_TEST"  # (not its fallback)
    assert reference.first_plan.summary["solver"] == "BANDED"
    assert np.max(np.abs(with_c.first_plan.a - reference.first_plan.a)) <= 1e-6 * a_max
    assert with_c.landed and reference.landed
    assert with_c.summary["delta_v_mps"] == pytest.approx(
        reference.summary["delta_v_mps"], rel=simulation.MPC_GAP_TOLERANCE
    )


def test_a_program_of_another_shape_is_declined(exported):
    """A program with one node fewer is not the exported shape: ``solver_error``, so the
    planner's next solver answers."""
    _out, _info, solver = exported
    shorter = load_scenario("wu2010").with_overrides({"guidance.N": 199})
    program = next(p for p in _first_plan_programs(shorter) if p.status == "optimal")
    assert not solver.fits(program.A, program.zero, program.nonneg, program.soc_dims)
    assert solver(*program.args())[0] == "solver_error"


def test_the_solve_calls_no_allocator_and_the_example_checks_itself(exported):
    """Flight-code property: every symbol the compiled solver needs from outside is
    arithmetic or a compiler's memory loop (no allocator, no I/O, no other library); its
    example (the first plan, solved 50 times) exits 0 only when it matches the Python
    objective."""
    out, info, _solver = exported
    undefined = subprocess.run(
        ["nm", "-u", str(out / "formfly_solver.o")], capture_output=True, text=True, check=True
    ).stdout.split()
    names = {word.split("@")[0] for word in undefined if word != "U"}
    allowed = {"sqrt", "fabs", "memset", "memcpy", "memmove", "__stack_chk_fail"}
    assert names <= allowed, names - allowed
    assert "sqrt" in names  # (the listing is read: the method needs its square roots)
    from formfly.export import run_example

    example = run_example(out)
    assert example["matches"] and example["status"] == "optimal"
    # (the example prints its objective to 9 digits: that rounding, and the same iterations)
    assert example["objective"] == pytest.approx(
        info["objective"], rel=SAME_ITERATIONS_REL, abs=_printed_9g(info["objective"])
    )
    # the loop's re-plan, as the loop solves it: its duality gap, in the code and the record
    assert info["settings"]["tol_gap_rel"] == simulation.MPC_GAP_TOLERANCE
    define = f"#define FF_TOL_GAP_REL {simulation.MPC_GAP_TOLERANCE!r}\n"
    assert define in (out / "formfly_problem.h").read_text()


def test_a_folder_exported_anew_loads_its_new_solver(tmp_path):
    """One process, one folder, two shapes: exporting N = 150 over the N = 200 export builds
    and loads a new library (the old one stays loaded in the process), whose sizes are the
    new pattern's; the old shape's programs are declined and the new one's solved."""
    folder = tmp_path / "c"
    base = load_scenario("wu2010")
    export_solver(base, folder)
    old = ExportedSolver(folder)
    old_program = next(p for p in _first_plan_programs(base) if p.status == "optimal")
    assert old(*old_program.args())[0] == "optimal"
    shorter = base.with_overrides({"guidance.N": 150})
    info = export_solver(shorter, folder)
    new = ExportedSolver(folder)
    assert new._lib.formfly_size_n() == info["variables"] != old._lib.formfly_size_n()
    assert new(*old_program.args())[0] == "solver_error"
    program = next(p for p in _first_plan_programs(shorter) if p.status == "optimal")
    status, x, _ = new(*program.args())
    assert status == "optimal"
    assert program.q @ x == pytest.approx(info["objective"], rel=SAME_ITERATIONS_REL)


def test_export_solver_command(tmp_path, capsys):
    """``formfly export-solver --build --json``: the files, the example built and matching;
    bad input exits 2 with one line."""
    out = tmp_path / "c"
    status = main(["export-solver", "--out", str(out), "--build", "--json"])
    captured = capsys.readouterr()
    assert status == 0
    summary = json.loads(captured.out)
    assert summary["example"]["matches"] and summary["nodes"] == 200
    for name in summary["files"]:
        assert (out / name).exists(), name
    status = main(["export-solver", "--out", str(tmp_path / "d"), "--set", "guidance.N=-3"])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and "guidance.N" in err

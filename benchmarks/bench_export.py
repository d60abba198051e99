"""The exported C solver (``formfly export-solver``) against the Python solvers, on the same
programs: the paper run's first plan (N = 200) and each of its re-plans, every re-plan's shape
exported and compiled on its own (a shrinking horizon changes the shape).

For each program: the C solve as the exported example times it (no Python in the loop: the
mean of 50 solves, best of 5 runs), the C solve called from Python through ctypes (with the
gather of A's numbers), and in the same run formfly's banded solver in numba, QOCO and
Clarabel called directly (each the best of 7, or of 3 for the last two: this machine's
speed varies by tens of percent from one minute to the next). Every solver stops at the
loop's relative duality gap (``MPC_GAP_TOLERANCE``, recorded with each program), and the
first plan is also timed at the solvers' default 1e-7. Needs a C compiler (``cc``).

Run: ``python benchmarks/bench_export.py``.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from formfly import load_scenario
from formfly.export import ExportedSolver, compiler, loop_programs, run_example, write_solver
from formfly.guidance import banded
from formfly.guidance.program import CONIC_SOLVERS


def best_of(fn, repeat=7):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, min(times), statistics.median(times)


def main() -> None:
    if compiler() is None:
        print("no C compiler: nothing to measure")
        return
    scn = load_scenario("wu2010")
    programs = [p for p in loop_programs(scn) if p.status == "optimal"]
    # the first plan's last iterate (N = 200), then one program per re-plan
    first = [p for p in programs if p.same_shape(programs[0])][-1]
    replans = [p for p in programs if not p.same_shape(programs[0])]
    print("exported C solver against the Python solvers, paper run (wu2010, mpc); ms per solve")
    print(
        f"{'program':>18s} {'nodes':>5s} {'C (example)':>12s} {'C via ctypes':>13s} "
        f"{'banded numba':>13s} {'QOCO':>7s} {'Clarabel':>9s} {'iterations':>10s} "
        f"{'rel. objective':>15s}"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, program in enumerate([first, *replans]):
            nodes = (program.A.shape[1] - 6) // 4
            folder = Path(tmp) / f"p{k}"
            info = write_solver(program, folder, "wu2010", nodes=nodes)
            c_ms = min(run_example(folder)["solve_ms"] for _ in range(5))
            solver = ExportedSolver(folder)
            (status, x, _), c_py, _ = best_of(lambda s=solver, p=program: s(*p.args()))
            gap = program.gap_tolerance()
            _, t_banded, _ = best_of(lambda p=program, g=gap: banded.solve_banded(*p.args(), g))
            _, t_qoco, _ = best_of(
                lambda p=program, g=gap: CONIC_SOLVERS["QOCO"](*p.args(), tol_gap_rel=g), 3
            )
            _, t_clar, _ = best_of(
                lambda p=program, g=gap: CONIC_SOLVERS["CLARABEL"](*p.args(), tol_gap_rel=g),
                3,
            )
            rel = (abs(program.q @ x - info["objective"]) / max(1.0, abs(info["objective"]))
                   if x is not None else float("nan"))  # fmt: skip
            label = "first plan" if k == 0 else f"re-plan {k}"
            if status != "optimal":
                label += f" ({status})"
            print(
                f"{label:>18s} {nodes:5d} {c_ms:12.2f} {c_py * 1e3:13.2f} "
                f"{t_banded * 1e3:13.2f} {t_qoco * 1e3:7.2f} {t_clar * 1e3:9.2f} "
                f"{solver.iterations:10d} {rel:15.1e}"
            )
            rows.append((k, c_ms, c_py, t_banded))
    re = rows[1:]
    if re:
        print(
            f"re-plans ({len(re)}): C median {statistics.median(r[1] for r in re):.2f} ms "
            f"(via ctypes {statistics.median(r[2] for r in re) * 1e3:.2f} ms), banded numba "
            f"median {statistics.median(r[3] for r in re) * 1e3:.2f} ms"
        )
    print(f"first plan (N = 200): C {rows[0][1]:.2f} ms, banded numba {rows[0][3] * 1e3:.2f} ms")
    with tempfile.TemporaryDirectory() as tmp:
        tight = replace(first, tol_gap_rel=None)
        write_solver(tight, tmp, "wu2010", nodes=(first.A.shape[1] - 6) // 4)
        c_ms = min(run_example(tmp)["solve_ms"] for _ in range(5))
        _, t_banded, _ = best_of(lambda: banded.solve_banded(*tight.args()))
    print(
        f"first plan at the default gap {banded.TOL_GAP_REL:.0e} (plans outside the loop): "
        f"C {c_ms:.2f} ms, banded numba {t_banded * 1e3:.2f} ms"
    )


if __name__ == "__main__":
    main()

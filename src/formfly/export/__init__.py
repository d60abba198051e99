"""Flight-style C code of the closed loop's plan solver (``formfly export-solver``).

The MPC of :mod:`formfly.simulation` solves, at every plan and re-plan, one cone program in
the standard form min qᵀx s.t. b − A x ∈ K (:mod:`formfly.guidance.program`). For one
scenario the program's *shape* (its size and A's sparsity pattern) is fixed by the number of
nodes; only its numbers change. :func:`export_solver` writes C99 code of formfly's banded
interior point (:mod:`formfly.guidance.banded`) specialized to one shape:

- ``formfly_solver.c`` / ``formfly_solver.h``: the method, the same arithmetic as the Python
  solver; ``formfly_solve(A_data, b, q, x, &iterations)``;
- ``formfly_problem.h``: the shape, generated — sizes, the variables' band order, the index
  maps from A's CSC numbers to the solver's arrays, and where each product of the normal
  matrix lands — as ``static const`` arrays;
- ``formfly_example.c`` with ``formfly_example_data.h``: the scenario's first plan as data,
  solved and checked against the Python objective (``make run``);
- ``Makefile``, ``README.md``, ``export.json`` (the shape, the sizes, the solver settings)
  and ``pattern.npz`` (A's pattern, which :class:`ExportedSolver` checks every call against).

Every array is static: the solve calls no allocator (a test checks the compiled object's
undefined symbols). :class:`ExportedSolver` compiles the code with the system's C compiler and
calls it through :mod:`ctypes`, as a conic solver of the planner's seam
(:func:`formfly.guidance.program.register_solver`).

Why not cvxpygen: its 1.0.2 release bundles QOCO 0.2.2, whose generated solver answers only
the first solve of a program (every later one ends in a numerical error or a wrong optimum);
with QOCO 0.3.2's sources in place it is right but solves the paper's N = 200 program in
18.6–20.5 ms on a 2-core machine, no faster than the QOCO library (docs/export.md).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import re
import shutil
import subprocess
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from formfly.guidance import banded
from formfly.guidance.program import CONIC_SOLVERS, solver_keywords

Array = NDArray[np.float64]

#: The files :func:`export_solver` writes.
EXPORT_FILES = (
    "formfly_solver.c",
    "formfly_solver.h",
    "formfly_problem.h",
    "formfly_example.c",
    "formfly_example_data.h",
    "Makefile",
    "README.md",
    "export.json",
    "pattern.npz",
)
#: Status words of the C solver's codes (CVXPY's, as the Python solvers answer).
C_STATUS = {0: "optimal", 1: "user_limit", 2: "solver_error", 3: "infeasible"}
#: The compiler flags of :func:`compile_solver` and of the Makefile.
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-Wall", "-Wextra")


class ExportError(Exception):
    """The solver cannot be exported or built (the message says why)."""


@dataclass(frozen=True)
class ConicData:
    """One program in standard form: min qᵀx s.t. b − A x ∈ {0}^zero × R₊^nonneg × SOC…"""

    A: sp.csc_array
    b: Array
    q: Array
    zero: int
    nonneg: int
    soc_dims: tuple[int, ...]
    status: str  #: what the loop's solver answered
    #: the relative duality gap the loop asked the solver to stop at (None: its default)
    tol_gap_rel: float | None = None

    def args(self) -> tuple:
        return self.A, self.b, self.q, self.zero, self.nonneg, self.soc_dims

    def gap_tolerance(self) -> float:
        """The relative gap its solver stops at: the loop's, or the banded solver's default."""
        return banded.TOL_GAP_REL if self.tol_gap_rel is None else float(self.tol_gap_rel)

    def same_shape(self, other: ConicData) -> bool:
        return (
            self.A.shape == other.A.shape
            and self.zero == other.zero
            and self.nonneg == other.nonneg
            and self.soc_dims == other.soc_dims
            and np.array_equal(self.A.indptr, other.A.indptr)
            and np.array_equal(self.A.indices, other.A.indices)
        )


@contextmanager
def recording_programs():
    """Record every program the direct planner hands a conic solver while the block runs:
    yields the list it fills with :class:`ConicData`."""
    seen: list[ConicData] = []
    saved = dict(CONIC_SOLVERS)

    def recorder(solve: Callable) -> Callable:
        def call(A, b, q, zero, nonneg, soc_dims, tol_gap_rel=None, warm_start=None):
            settings = solver_keywords(solve, tol_gap_rel, warm_start)
            status, x, seconds = solve(A, b, q, zero, nonneg, soc_dims, **settings)
            A = sp.csc_array(A, copy=True)
            seen.append(ConicData(A, np.array(b, dtype=float), np.array(q, dtype=float),
                                  int(zero), int(nonneg), tuple(int(d) for d in soc_dims),
                                  str(status), tol_gap_rel))  # fmt: skip
            return status, x, seconds

        return call

    try:
        for name, solve in saved.items():
            CONIC_SOLVERS[name] = recorder(solve)
        yield seen
    finally:
        CONIC_SOLVERS.clear()
        CONIC_SOLVERS.update(saved)


def loop_programs(scenario: Any) -> list[ConicData]:
    """The programs the scenario's closed loop solves (its plan and every re-plan), in
    order. Flies the run once (:func:`formfly.simulation.simulate`)."""
    from formfly.simulation import simulate

    with recording_programs() as seen:
        simulate(scenario)
    return list(seen)


# -- the shape, as C -------------------------------------------------------------------------


def _c_array(name: str, values: NDArray, ctype: str = "int") -> str:
    values = np.asarray(values).ravel()
    if values.size == 0:  # (C has no empty arrays: one unused element)
        values = np.zeros(1, dtype=values.dtype)
    if ctype == "double":
        body = ", ".join(repr(float(v)) for v in values)
    else:
        body = ", ".join(str(int(v)) for v in values)
    lines, line = [], ""
    for item in body.split(", "):
        if len(line) + len(item) > 92:
            lines.append(line.rstrip())
            line = ""
        line += item + ", "
    lines.append(line.rstrip().rstrip(","))
    head = f"static const {ctype} {name}[{values.size}] = {{\n    "
    return head + "\n    ".join(lines) + "\n};\n"


@dataclass(frozen=True)
class Shape:
    """Everything about one program shape the C solver needs, computed by the Python solver's
    own functions (:mod:`formfly.guidance.banded`) with every cone kept (no presolve: the
    shape must hold for any numbers in the pattern)."""

    program: ConicData
    structure: Any  #: banded._Structure

    @classmethod
    def of(cls, program: ConicData) -> Shape:
        A = program.A
        if not (isinstance(A, sp.csc_array) and A.has_canonical_format):
            raise ExportError("the program's matrix is not canonical CSC (sorted, summed)")
        if program.zero > banded.MAX_DENSE_ROWS:
            raise ExportError(f"the program has {program.zero} equations; the banded solver "
                              f"takes at most {banded.MAX_DENSE_ROWS}")  # fmt: skip
        dims = np.asarray(program.soc_dims, dtype=np.int64)
        found = banded._ordering(A, program.zero, program.nonneg, dims)
        if found is None:
            raise ExportError("the program's normal matrix is not banded: not the banded "
                              "solver's kind")  # fmt: skip
        live = np.ones(A.shape[0], dtype=bool)
        st = banded._Structure(A, live, program.zero, program.nonneg, dims, *found)
        return cls(program, st)

    def header(self, scenario_name: str) -> str:
        st, p = self.structure, self.program
        (lin_start, lin_idx, lin_p, lin_r, count, astart, a_pos, pstart, pidx) = st.pattern
        m_a, n = p.A.shape
        sizes = {
            "FF_N": n,
            "FF_M_A": m_a,
            "FF_NNZ_A": p.A.nnz,
            "FF_ZERO": p.zero,
            "FF_NONNEG": p.nonneg,
            "FF_M": len(st.rows),
            "FF_NLIN": st.nlin,
            "FF_NSOC": len(st.dims),
            "FF_MEQ": p.zero,
            "FF_BW": st.bw,
            "FF_NNZ": len(st.g_entry),
            "FF_NC": len(st.c_entry),
            "FF_NLINPAIRS": len(lin_idx),
            "FF_NABLK": int(astart[-1]),
            "FF_NPAIRS": int(pstart[-1]),
            "FF_NLMAX": int(np.max(count, initial=1)),
        }
        settings = {
            "FF_MAX_ITERATIONS": banded.MAX_ITERATIONS,
            "FF_TOL_FEAS": banded.TOL_FEAS,
            "FF_TOL_GAP_ABS": banded.TOL_GAP_ABS,
            "FF_TOL_GAP_REL": p.gap_tolerance(),
            "FF_DUAL_GAP_FRACTION": banded.DUAL_GAP_FRACTION,
            "FF_TOL_INFEASIBLE": banded.TOL_INFEASIBLE,
            "FF_STALL_STEP": banded.STALL_STEP,
            "FF_STALL_ITERATIONS": banded.STALL_ITERATIONS,
            "FF_STEP_FRACTION": banded.STEP_FRACTION,
            "FF_REGULARIZATION": banded.REGULARIZATION,
            "FF_REFINEMENT_STEPS": banded.REFINEMENT_STEPS,
            "FF_REFINE_BELOW": banded.REFINE_BELOW,
            "FF_REFINE_BELOW_MU": banded.REFINE_BELOW_MU,
        }
        out = [
            "/* formfly_problem.h: the program shape of scenario "
            f"'{scenario_name}', generated by `formfly export-solver`. Do not edit. */",
            "#ifndef FORMFLY_PROBLEM_H",
            "#define FORMFLY_PROBLEM_H",
            "",
            "/* sizes: A is FF_M_A x FF_N with FF_NNZ_A entries; the solver's cone rows",
            " * FF_M (FF_NLIN linear, then FF_NSOC second-order cones), FF_MEQ equations,",
            " * normal matrix half-bandwidth FF_BW */",
        ]
        out += [f"#define {k} {v}" for k, v in sizes.items()]
        out += ["", "/* the solver's settings (formfly.guidance.banded; the loop's duality gap) */"]
        out += [f"#define {k} {v!r}" for k, v in settings.items()]
        out.append("")
        arrays = {
            "ff_off": st.off,
            "ff_Gp": st.Gp,
            "ff_Gi": st.Gi,
            "ff_Tp": st.Tp,
            "ff_Ti": st.Ti,
            "ff_g_entry": st.g_entry,
            "ff_t_entry": st.t_entry,
            "ff_rows": st.rows,
            "ff_c_row": st.c_row,
            "ff_c_col": st.c_col,
            "ff_c_entry": st.c_entry,
            "ff_position": st.position,
            "ff_lin_start": lin_start,
            "ff_lin_idx": lin_idx,
            "ff_lin_p": lin_p,
            "ff_lin_r": lin_r,
            "ff_count": count,
            "ff_astart": astart,
            "ff_a_pos": a_pos,
            "ff_pstart": pstart,
            "ff_pidx": pidx,
        }
        for name, values in arrays.items():
            if np.max(np.abs(values), initial=0) >= 2**31:
                raise ExportError(f"{name} does not fit a C int")
            out.append(_c_array(name, values))
        out.append("#endif")
        return "\n".join(out) + "\n"


def _example_data(program: ConicData, objective: float) -> str:
    return "\n".join([
        "/* formfly_example_data.h: one program of the exported shape (the scenario's first",
        " * plan) and the objective formfly's Python solver found for it. Generated. */",
        _c_array("ex_A_data", program.A.data, "double"),
        _c_array("ex_b", program.b, "double"),
        _c_array("ex_q", program.q, "double"),
        f"static const double ex_objective = {objective!r};",
        "",
    ])  # fmt: skip


_EXAMPLE_C = r"""/* formfly_example.c: solve the exported scenario's first plan, check it, time it.
 * Build and run: make run. Exit status 0 when the objective matches formfly's Python
 * solver to 1e-6 (relative). */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include <math.h>
#include <stdio.h>
#include <time.h>

#include "formfly_example_data.h"
#include "formfly_problem.h"
#include "formfly_solver.h"

static double x[FF_N];

int main(void) {
    int iterations = 0, status = 0, repeats = 50;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < repeats; k++) status = formfly_solve(ex_A_data, ex_b, ex_q, x, &iterations);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double ms = ((t1.tv_sec - t0.tv_sec) * 1e3 + (t1.tv_nsec - t0.tv_nsec) * 1e-6) / repeats;
    double objective = 0.0;
    for (int j = 0; j < FF_N; j++) objective += ex_q[j] * x[j];
    double rel = fabs(objective - ex_objective) / fmax(1.0, fabs(ex_objective));
    printf("status %d, %d iterations, objective %.9g (Python %.9g, rel. diff %.1e), "
           "%.3f ms per solve\n", status, iterations, objective, ex_objective, rel, ms);
    return status == FF_OPTIMAL && rel <= 1e-6 ? 0 : 1;
}
"""

_MAKEFILE = """# Build the exported solver (a static library and a shared one) and its example.
CC ?= cc
CFLAGS ?= {cflags}

all: libformfly_solver.a libformfly_solver.so formfly_example

formfly_solver.o: formfly_solver.c formfly_solver.h formfly_problem.h
\t$(CC) $(CFLAGS) -c formfly_solver.c -o $@

libformfly_solver.a: formfly_solver.o
\tar rcs $@ $^

libformfly_solver.so: formfly_solver.o
\t$(CC) -shared $^ -o $@ -lm

formfly_example: formfly_example.c formfly_example_data.h libformfly_solver.a
\t$(CC) $(CFLAGS) formfly_example.c libformfly_solver.a -o $@ -lm

run: formfly_example
\t./formfly_example

clean:
\trm -f *.o *.a *.so formfly_example

.PHONY: all run clean
"""

_README = """# The plan solver of scenario `{name}`, exported by formfly

Generated by `formfly export-solver` (formfly {version}). C99, no dynamic allocation, no
dependency beyond `<math.h>`.

- Program: min qᵀx subject to b − A x ∈ {{0}}^{zero} × R₊^{nonneg} × {nsoc} second-order cones;
  A is {m} × {n} with {nnz} entries in a fixed CSC pattern (`pattern.npz`: `indptr`, `indices`).
  It is a plan program of the closed loop of `{name}`{at_nodes}.
- Call: `int formfly_solve(const double *A_data, const double *b, const double *q, double *x,
  int *iterations)` (`formfly_solver.h`): `A_data` the {nnz} numbers of A in the pattern's
  order. Returns 0 optimal, 1 no convergence, 2 numerical failure, 3 infeasible.
- Build: `make` (static and shared library, the example); `make run` solves the scenario's
  first plan and checks the objective against formfly's Python solver.
- Not re-entrant: the workspace is static, {kib:.0f} KiB.
"""


def export_solver(scenario: Any, out: Path | str) -> dict[str, Any]:
    """Write the C solver of the scenario's closed-loop plan program into ``out``.

    The shape is that of the loop's first plan (the scenario's N nodes); a re-plan with
    fewer nodes left is another shape (:func:`write_solver` writes any program's).

    Parameters
    ----------
    scenario : Scenario
    out : path
        Folder (created).

    Returns
    -------
    dict
        What was written (also ``export.json``): the shape, its sizes, the workspace, the
        Python solver's objective on the first plan, the files.
    """
    scenario = scenario.with_overrides({"guidance.mode": "mpc"})
    programs = loop_programs(scenario)
    solved = [p for p in programs if p.status == "optimal"]
    if not solved:
        raise ExportError("the scenario's closed loop solved no program")
    chosen = solved[0]
    info = write_solver(chosen, out, scenario.name, nodes=scenario.guidance.N)
    info["programs_of_this_shape_in_the_run"] = sum(p.same_shape(chosen) for p in programs)
    Path(out, "export.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return info


def write_solver(
    program: ConicData, out: Path | str, label: str, nodes: int | None = None
) -> dict[str, Any]:
    """Write the C solver of ``program``'s shape into ``out`` (the files of
    :data:`EXPORT_FILES`), with ``program`` as the example's data.

    Parameters
    ----------
    program : ConicData
        One program of the shape (e.g. from :func:`loop_programs`).
    out : path
        Folder (created).
    label : str
        What the shape is of (the scenario's name), for the headers.
    nodes : int, optional
        The program's node count, for the README and ``export.json``.
    """
    from formfly import __version__

    shape = Shape.of(program)
    status, x, _ = banded.solve_banded(*program.args(), program.gap_tolerance())
    if status != "optimal":
        raise ExportError(f"formfly's banded solver does not solve the program ({status})")
    objective = float(program.q @ x)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    source = resources.files("formfly.export")
    for name in ("formfly_solver.c", "formfly_solver.h"):
        (out / name).write_text(source.joinpath(name).read_text(encoding="utf-8"),
                                encoding="utf-8")  # fmt: skip
    (out / "formfly_problem.h").write_text(shape.header(label), encoding="utf-8")
    (out / "formfly_example_data.h").write_text(_example_data(program, objective), "utf-8")
    (out / "formfly_example.c").write_text(_EXAMPLE_C, encoding="utf-8")
    (out / "Makefile").write_text(_MAKEFILE.format(cflags=" ".join(CFLAGS)), encoding="utf-8")
    np.savez(out / "pattern.npz", indptr=program.A.indptr, indices=program.A.indices,
             shape=np.asarray(program.A.shape), zero=program.zero, nonneg=program.nonneg,
             soc_dims=np.asarray(program.soc_dims))  # fmt: skip
    workspace = _workspace_bytes(shape)
    info = {
        "scenario": label,
        "formfly": __version__,
        "nodes": nodes,
        "variables": int(program.A.shape[1]),
        "rows": int(program.A.shape[0]),
        "nonzeros": int(program.A.nnz),
        "equations": program.zero,
        "nonnegative_rows": program.nonneg,
        "second_order_cones": len(program.soc_dims),
        "half_bandwidth": shape.structure.bw,
        "workspace_bytes": workspace,
        "objective": objective,
        "settings": {
            "tol_feas": banded.TOL_FEAS,
            "tol_gap_abs": banded.TOL_GAP_ABS,
            "tol_gap_rel": program.gap_tolerance(),
            "max_iterations": banded.MAX_ITERATIONS,
        },
        "files": list(EXPORT_FILES),
    }
    (out / "export.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    readme = _README.format(
        name=label, version=__version__, zero=program.zero, nonneg=program.nonneg,
        nsoc=len(program.soc_dims), m=program.A.shape[0], n=program.A.shape[1],
        nnz=program.A.nnz, kib=workspace / 1024,
        at_nodes=f" with {nodes} nodes" if nodes is not None else "",
    )  # fmt: skip
    (out / "README.md").write_text(readme, encoding="utf-8")
    return info


def _workspace_bytes(shape: Shape) -> int:
    """The static workspace of formfly_solver.c, bytes (its declarations, counted)."""
    st, p = shape.structure, shape.program
    n, m, meq = p.A.shape[1], len(st.rows), max(p.zero, 1)
    lin_idx, count, astart, pstart = st.pattern[1], st.pattern[4], st.pattern[5], st.pattern[7]
    doubles = (
        2 * len(st.g_entry)  # Gx, Tx
        + 8 * n + 16 * m + 7 * meq  # the vectors
        + meq * n + n * (st.bw + 1) + n * meq + meq * meq  # Ceq, band, V, S
        + max(len(lin_idx), 1) + max(int(astart[-1]), 1) + max(int(pstart[-1]), 1)
        + max(int(np.max(count, initial=1)), 1) + max(st.nlin, 1) + max(len(st.dims), 1)
    )  # fmt: skip
    return 8 * doubles


# -- building and calling --------------------------------------------------------------------


def compiler() -> str | None:
    """The C compiler :func:`compile_solver` uses ($CC, else cc, gcc or clang), or None."""
    import os

    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def compile_solver(folder: Path | str) -> Path:
    """Compile an exported folder's solver into a shared library, with the Makefile's flags;
    returns its path. The library's name carries a digest of its sources and flags
    (``libformfly_solver-<digest>.so``): a folder exported anew builds and loads a new
    library, never the one a process already holds for the old shape. Raises
    :class:`ExportError` when no C compiler is found or the build fails."""
    folder = Path(folder)
    sources = [folder / n for n in ("formfly_solver.c", "formfly_solver.h", "formfly_problem.h")]
    digest = hashlib.sha256(" ".join(CFLAGS).encode())
    for path in sources:
        digest.update(path.read_bytes())
    lib = folder / f"libformfly_solver-{digest.hexdigest()[:16]}.so"
    if lib.exists():
        return lib
    cc = compiler()
    if cc is None:
        raise ExportError("no C compiler found (set CC, or install cc, gcc or clang)")
    obj = folder / "formfly_solver.o"
    for cmd in ([cc, *CFLAGS, "-c", str(sources[0]), "-o", str(obj)],
                [cc, "-shared", str(obj), "-o", str(lib), "-lm"]):  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise ExportError(f"{' '.join(cmd)} failed: {done.stderr.strip()}")
    return lib


def run_example(folder: Path | str) -> dict[str, Any]:
    """Compile an exported folder's example with :func:`compiler` and run it: the first
    plan solved 50 times. Returns ``status``, ``iterations``, ``objective``, ``solve_ms``
    (mean wall time of one solve) and ``matches`` (objective within 1e-6 of the Python
    solver's, relative)."""
    folder = Path(folder)
    cc = compiler()
    if cc is None:
        raise ExportError("no C compiler found (set CC, or install cc, gcc or clang)")
    exe = folder / "formfly_example"
    cmd = [cc, *CFLAGS, str(folder / "formfly_example.c"), str(folder / "formfly_solver.c"),
           "-o", str(exe), "-lm"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise ExportError(f"{' '.join(cmd)} failed: {done.stderr.strip()}")
    done = subprocess.run([str(exe)], capture_output=True, text=True)
    found = re.search(
        r"status (\d+), (\d+) iterations, objective (\S+) .* ([\d.]+) ms per solve",
        done.stdout,
    )
    if found is None:
        raise ExportError(f"the example printed no result: {done.stdout.strip()!r}")
    code, iterations, objective, ms = found.groups()
    return {
        "status": C_STATUS.get(int(code), "solver_error"),
        "iterations": int(iterations),
        "objective": float(objective),
        "solve_ms": float(ms),
        "matches": done.returncode == 0,
    }


def _canonical(A: sp.sparray) -> sp.csc_array:
    """A as CSC with sorted, summed entries (a copy when it was not: the caller's matrix is
    left as it was)."""
    A = sp.csc_array(A)
    if not A.has_canonical_format:
        A = A.copy()
        A.sum_duplicates()
    return A


class ExportedSolver:
    """An exported solver, compiled and loaded; call it as a conic solver of the planner's
    seam: ``solver(A, b, q, zero, nonneg, soc_dims) -> (status, x, seconds)``.

    A program of another shape gets ``solver_error`` (the planner's next solver answers)."""

    def __init__(self, folder: Path | str) -> None:
        folder = Path(folder)
        self._lib = ctypes.CDLL(str(compile_solver(folder).resolve()))
        double_p = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
        self._lib.formfly_solve.argtypes = [double_p, double_p, double_p, double_p,
                                            ctypes.POINTER(ctypes.c_int)]  # fmt: skip
        self._lib.formfly_solve.restype = ctypes.c_int
        pattern = np.load(folder / "pattern.npz")
        self.indptr, self.indices = pattern["indptr"], pattern["indices"]
        self.shape = tuple(int(v) for v in pattern["shape"])
        self.zero, self.nonneg = int(pattern["zero"]), int(pattern["nonneg"])
        self.soc_dims = tuple(int(d) for d in pattern["soc_dims"])
        self.iterations = 0  #: of the last call
        built = (self._lib.formfly_size_m(), self._lib.formfly_size_n(),
                 self._lib.formfly_size_nnz())  # fmt: skip
        if built != (*self.shape, len(self.indices)):
            raise ExportError(f"{folder}: the compiled solver's sizes {built} are not those "
                              f"of pattern.npz {(*self.shape, len(self.indices))}")  # fmt: skip

    def fits(self, A: sp.sparray, zero: int, nonneg: int, soc_dims: tuple) -> bool:
        """Whether a program has the exported shape."""
        A = _canonical(A)
        return (
            A.shape == self.shape
            and (zero, nonneg, tuple(soc_dims)) == (self.zero, self.nonneg, self.soc_dims)
            and np.array_equal(A.indptr, self.indptr)
            and np.array_equal(A.indices, self.indices)
        )

    def __call__(self, A, b, q, zero, nonneg, soc_dims) -> tuple[str, Array | None, float]:
        t0 = time.perf_counter()
        A = _canonical(A)
        m, n = self.shape
        if not self.fits(A, zero, nonneg, soc_dims) or len(b) != m or len(q) != n:
            return "solver_error", None, time.perf_counter() - t0
        x = np.empty(self.shape[1])
        its = ctypes.c_int(0)
        code = self._lib.formfly_solve(np.ascontiguousarray(A.data, dtype=float),
                                       np.ascontiguousarray(b, dtype=float),
                                       np.ascontiguousarray(q, dtype=float), x,
                                       ctypes.byref(its))  # fmt: skip
        self.iterations = its.value
        status = C_STATUS.get(int(code), "solver_error")
        return status, (x if code == 0 else None), time.perf_counter() - t0

"""Tolerances the tests derive from a stated source, not from one machine's rounding.

Rounding: machine epsilon times the size of what was summed (Higham's bound on a sum of n
products, n u Σ|a_i b_i|, u = eps / 2). The solvers: an answer called optimal meets its rows
to the feasibility tolerance times the program's size, as each solver measures it (the
banded solver: ‖r‖∞ ≤ TOL_FEAS max(1, ‖b‖∞); Clarabel 0.11, info.rs: ‖A x + s − b‖∞ ≤
tol_feas max(1, ‖b‖∞ + ‖x‖∞ + ‖s‖∞), equilibration off as the program runs it), and a
second-order cone's residual of d rows is up to 1 + √(d − 1) times a row's.
"""

import math

import numpy as np

from formfly.guidance import banded
from formfly.guidance.discretize import condense
from formfly.guidance.program import SOLVER_OPTIONS, ConicProgram, Scaling

#: Machine epsilon (2u: twice the unit roundoff of one float64 operation).
EPS = float(np.finfo(float).eps)


def clarabel_feasibility(conic: ConicProgram) -> float:
    """How far Clarabel's "Solved" answer (``conic.x``) may be outside one row of ``conic``,
    program units: tol_feas max(1, ‖b‖∞ + ‖x‖∞ + ‖s‖∞), with s = b − A x standing for its
    slack inside the cone (they differ by the residual itself, 1e-7 of the bound)."""
    x = conic.x
    s = conic.b - conic.matrix() @ x
    size = np.max(np.abs(conic.b)) + np.max(np.abs(x)) + np.max(np.abs(s))
    return SOLVER_OPTIONS["CLARABEL"]["tol_feas"] * max(1.0, size)


def buffer_slack(conic: ConicProgram, penalty: float) -> float:
    """How far two Clarabel answers of one exact-cone program *with buffers* may differ in
    objective, program units. Each buffer ν_k sits in the two 3-row cones of its pair, which
    an answer meets only to (1 + √2) :func:`clarabel_feasibility` (a cone's residual off
    its rows'): ν_k may be that much under what the cones ask, and at its price that lowers
    the objective by ``penalty`` times as much, on each of the n − 1 pairs; two answers, each
    on its own side, twice that. The fuel part moves by the same at most (the buffers and σ
    trade at the price)."""
    pairs = len(conic.i_nu) if conic.i_nu is not None else 0
    return 2.0 * penalty * pairs * (1.0 + math.sqrt(2.0)) * clarabel_feasibility(conic)


def row_slack(plan, *b_parts) -> float:
    """How far the solver's answer of a fuel plan may sit outside one row of its program,
    program units: the feasibility tolerance (banded's TOL_FEAS, Clarabel's tol_feas, both
    1e-7) times max(1, ‖b‖∞) for the banded solver, ‖b‖∞ + ‖x‖∞ + ‖s‖∞ ≤ 3 max(1, ‖b‖∞) for
    Clarabel (x and s are thrusts and σ ≤ 1, box-sized errors and slacks). b's entries: the
    scaled terminal offset (5.2 for the paper's first plan, so 1.5e-6 in all), σ̃_max ≤ 1, the
    box, and any further rows given in ``b_parts`` (program units, e.g. keep-out h / 100 m)."""
    disc = plan.linearization
    offset = condense(disc).offset(plan.x[disc.k_start]) - plan.desired[-1]
    size = max([1.0, np.max(np.abs(Scaling().state_weights() * offset))]
               + [np.max(np.abs(part)) for part in b_parts])  # fmt: skip
    tol = max(banded.TOL_FEAS, SOLVER_OPTIONS["CLARABEL"]["tol_feas"])
    return 3 * tol * size


def cone_slack(plan, dim: int, *b_parts) -> float:
    """:func:`row_slack` for a second-order cone of ``dim`` rows: |s₁ − r₁| − (s₀ − r₀) ≤ (1 +
    √(dim − 1)) ‖r‖∞ off the solver's slack s, which lies inside the cone."""
    return (1.0 + math.sqrt(dim - 1)) * row_slack(plan, *b_parts)


def sum_rounding(n: int, magnitude: float) -> float:
    """How far two evaluations of one sum of n terms (in two orders, or one by BLAS) may
    differ, the terms' absolute values adding up to ``magnitude``: each is within n u of it,
    so 2 n u = n eps apart; a factor 2 of room, 2 n eps · magnitude."""
    return 2 * n * EPS * magnitude

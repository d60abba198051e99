/* formfly_solver.h: the interface of a solver exported by `formfly export-solver`.
 *
 * It solves one program shape, the one written into formfly_problem.h:
 *
 *     minimize qᵀx  subject to  b − A x ∈ {0}^FF_ZERO × R₊^FF_NONNEG × SOC(d₁) × …
 *
 * with A (FF_M_A × FF_N) given as the numbers of its fixed CSC pattern (FF_NNZ_A values in
 * the pattern's order: column by column, rows ascending), the same standard form formfly's
 * Python planner hands its conic solvers. The method is formfly's banded interior point
 * (formfly.guidance.banded): Mehrotra predictor-corrector with Nesterov-Todd scaling on the
 * normal equations, whose matrix is banded in the exported variable order.
 *
 * Flight-code properties: every array is static and sized at generation; the solve calls no
 * allocator, no I/O and no library beyond <math.h> (sqrt); it is not re-entrant (one static
 * workspace). C99.
 */
#ifndef FORMFLY_SOLVER_H
#define FORMFLY_SOLVER_H

#ifdef __cplusplus
extern "C" {
#endif

/* status codes, the same as formfly.guidance.banded's */
#define FF_OPTIMAL 0     /* converged to the tolerances */
#define FF_NO_CONVERGENCE 1 /* stalled or out of iterations (the program may be infeasible) */
#define FF_NUMERICAL 2   /* the normal equations' factorization failed */
#define FF_INFEASIBLE 3  /* a Farkas certificate of primal infeasibility */

/* Solve the program of the exported shape.
 *   A_data     FF_NNZ_A numbers of A, in the exported CSC pattern's order
 *   b          FF_M_A
 *   q          FF_N
 *   x          FF_N, written: the solution when the status is FF_OPTIMAL
 *   iterations written when not NULL
 * Returns the status. */
int formfly_solve(const double *A_data, const double *b, const double *q, double *x,
                  int *iterations);

/* The sizes, for a caller that holds no copy of formfly_problem.h. */
int formfly_size_n(void);
int formfly_size_m(void);
int formfly_size_nnz(void);

#ifdef __cplusplus
}
#endif
#endif

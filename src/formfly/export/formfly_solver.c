/* formfly_solver.c: formfly's banded interior point for one program shape, in C99.
 *
 * The same arithmetic as formfly/guidance/banded.py (each function names its Python twin);
 * docs/solver.md and docs/export.md of formfly describe the method. The shape (sizes, the
 * variable order, the band's index maps) comes from formfly_problem.h, written by
 * `formfly export-solver`; nothing here depends on a scenario.
 *
 * Variables are solved in the exported band order: x_solver[position[j]] = x[j].
 * The cone rows are G x + s = h (G = the cone rows of A, h = their b), the equations
 * C x = beq (the first FF_ZERO rows). Linear rows first, then the second-order cones, whose
 * rows start at off[c].
 */
#include <math.h>
#include <string.h>

#include "formfly_problem.h"
#include "formfly_solver.h"

#define N FF_N
#define M FF_M
#define NLIN FF_NLIN
#define NSOC FF_NSOC
#define MEQ FF_MEQ
#define BW FF_BW
#define WIDTH (FF_BW + 1)
#define MEQ1 (FF_MEQ > 0 ? FF_MEQ : 1)
#define NLIN1 (FF_NLIN > 0 ? FF_NLIN : 1)
#define NSOC1 (FF_NSOC > 0 ? FF_NSOC : 1)
#define NLP1 (FF_NLINPAIRS > 0 ? FF_NLINPAIRS : 1)
#define NAB1 (FF_NABLK > 0 ? FF_NABLK : 1)
#define NPR1 (FF_NPAIRS > 0 ? FF_NPAIRS : 1)

/* -- the static workspace (the whole of the solver's memory) ----------------------------- */
static double Gx[FF_NNZ], Tx[FF_NNZ], h[M], Ceq[MEQ1 * N], CeqT[N * MEQ1], beq[MEQ1], qp[N];
static double lin_val[NLP1], ablk[NAB1], kval[NPR1], u_work[FF_NLMAX > 0 ? FF_NLMAX : 1];
static double band[N * WIDTH], V[N * MEQ1], S[MEQ1 * MEQ1];
static double w[NLIN1], wbar[M], eta[NSOC1];
static double xv[N], yv[MEQ1], zv[M], sv[M];
static double lam[M], ds[M], tmp[M], tmp2[M], rz[M], rx[N], ry[MEQ1];
static double bxv[N], byv[MEQ1], bzv[M];
static double dxv[N], dyv[MEQ1], dzv[M], dsv[M];
/* the Newton solves' own */
static double kt[M], kf[N], ex[N], ey[MEQ1], ez[M], gdx[M], cx[N], cy[MEQ1], cz[M];

/* Each cone's end as this solve's numbers have it: a cone whose rows after the first are
 * all zero (no coefficient, zero b: the plan's nodes without an initial-attitude cone) is
 * the linear row t >= 0, and is solved as one (the Python solver's presolve, without
 * changing the shape). Its other rows stay exactly zero in every vector (all start zeroed;
 * no kernel writes them). */
static int cone_end[NSOC1];

static double max2(double a, double b) { return a > b ? a : b; }
static double min2(double a, double b) { return a < b ? a : b; }

/* -- the cone arithmetic ----------------------------------------------------------------- */

/* _nt_scaling: w (linear rows) = sqrt(s/z); per cone c, eta_c and w̄ */
static void nt_scaling(const double *s, const double *z) {
    for (int i = 0; i < NLIN; i++) w[i] = sqrt(s[i] / z[i]);
    for (int c = 0; c < NSOC; c++) {
        int a = ff_off[c], b = cone_end[c];
        double ss = s[a] * s[a], zz = z[a] * z[a];
        for (int i = a + 1; i < b; i++) {
            ss -= s[i] * s[i];
            zz -= z[i] * z[i];
        }
        ss = sqrt(max2(ss, 1e-300));
        zz = sqrt(max2(zz, 1e-300));
        double dot = 0.0;
        for (int i = a; i < b; i++) dot += (s[i] / ss) * (z[i] / zz);
        double gamma = sqrt(max2((1.0 + dot) / 2.0, 1e-300));
        wbar[a] = (s[a] / ss + z[a] / zz) / (2.0 * gamma);
        for (int i = a + 1; i < b; i++) wbar[i] = (s[i] / ss - z[i] / zz) / (2.0 * gamma);
        eta[c] = sqrt(ss / zz);
    }
}

/* _scale: out = W v (inverse: W⁻¹ v) */
static void scale(const double *v, double *out, int inverse) {
    for (int i = 0; i < NLIN; i++) out[i] = inverse ? v[i] / w[i] : v[i] * w[i];
    double sign = inverse ? -1.0 : 1.0;
    for (int c = 0; c < NSOC; c++) {
        int a = ff_off[c], b = cone_end[c];
        double dot = 0.0;
        for (int i = a + 1; i < b; i++) dot += wbar[i] * v[i];
        double f = inverse ? 1.0 / eta[c] : eta[c];
        double k = sign * v[a] + dot / (1.0 + wbar[a]);
        out[a] = f * (wbar[a] * v[a] + sign * dot);
        for (int i = a + 1; i < b; i++) out[i] = f * (v[i] + k * wbar[i]);
    }
}

/* _circ: out = u ∘ v */
static void circ(const double *u, const double *v, double *out) {
    for (int i = 0; i < NLIN; i++) out[i] = u[i] * v[i];
    for (int c = 0; c < NSOC; c++) {
        int a = ff_off[c], b = cone_end[c];
        double dot = 0.0;
        for (int i = a; i < b; i++) dot += u[i] * v[i];
        for (int i = a + 1; i < b; i++) out[i] = u[a] * v[i] + v[a] * u[i];
        out[a] = dot;
    }
}

/* _arrow_solve: out = λ \ v */
static void arrow_solve(const double *l, const double *v, double *out) {
    for (int i = 0; i < NLIN; i++) out[i] = v[i] / l[i];
    for (int c = 0; c < NSOC; c++) {
        int a = ff_off[c], b = cone_end[c];
        double det = l[a] * l[a], dot = 0.0;
        for (int i = a + 1; i < b; i++) {
            det -= l[i] * l[i];
            dot += l[i] * v[i];
        }
        double u0 = (l[a] * v[a] - dot) / det;
        for (int i = a + 1; i < b; i++) out[i] = (v[i] - u0 * l[i]) / l[a];
        out[a] = u0;
    }
}

/* _max_step: the largest α with x + α dx in the cone (HUGE_VAL: the whole ray) */
static double max_step(const double *x, const double *dx) {
    double alpha = HUGE_VAL;
    for (int i = 0; i < NLIN; i++)
        if (dx[i] < 0.0) alpha = min2(alpha, -x[i] / dx[i]);
    for (int c = 0; c < NSOC; c++) {
        int p = ff_off[c], q = cone_end[c];
        double a = dx[p] * dx[p], b = x[p] * dx[p], cc = x[p] * x[p];
        for (int i = p + 1; i < q; i++) {
            a -= dx[i] * dx[i];
            b -= x[i] * dx[i];
            cc -= x[i] * x[i];
        }
        cc = max2(cc, 0.0);
        double disc = b * b - a * cc;
        if (a < 0.0 || (b < 0.0 && disc >= 0.0)) {
            double root = sqrt(max2(disc, 0.0)) - b;
            if (root > 0.0) alpha = min2(alpha, cc / root);
        }
        if (dx[p] < 0.0) alpha = min2(alpha, -x[p] / dx[p]);
    }
    return alpha;
}

/* _shift_into_cone: x + (1 + α) e when x is not inside the cone by α */
static void shift_into_cone(double *x) {
    double worst = -HUGE_VAL;
    for (int i = 0; i < NLIN; i++) worst = max2(worst, -x[i]);
    for (int c = 0; c < NSOC; c++) {
        int a = ff_off[c], b = cone_end[c];
        double r = 0.0;
        for (int i = a + 1; i < b; i++) r += x[i] * x[i];
        worst = max2(worst, sqrt(r) - x[a]);
    }
    if (worst >= -1e-8) {
        for (int i = 0; i < NLIN; i++) x[i] += 1.0 + worst;
        for (int c = 0; c < NSOC; c++) x[ff_off[c]] += 1.0 + worst;
    }
}

/* -- the banded Newton system ------------------------------------------------------------ */

/* _values: the linear pairs' Gx_p Gx_r, the cones' blocks A_c and K_c = A_cᵀ J A_c */
static void values(void) {
    for (int t = 0; t < FF_NLINPAIRS; t++) lin_val[t] = Gx[ff_lin_p[t]] * Gx[ff_lin_r[t]];
    for (int t = 0; t < FF_NABLK; t++) ablk[t] = 0.0;
    for (int p = 0; p < FF_NNZ; p++)
        if (ff_a_pos[p] >= 0) ablk[ff_a_pos[p]] += Gx[p];
    for (int c = 0; c < NSOC; c++) {
        int nl = ff_count[c], d = ff_off[c + 1] - ff_off[c], ab = ff_astart[c];
        int t = ff_pstart[c];
        for (int a = 0; a < nl; a++)
            for (int b = 0; b <= a; b++) {
                double acc = -ablk[ab + a * d] * ablk[ab + b * d];
                for (int i = 1; i < d; i++) acc += ablk[ab + a * d + i] * ablk[ab + b * d + i];
                kval[t++] = acc;
            }
    }
}

/* _assemble: band = Gᵀ W⁻² G, flat (band[j WIDTH + d] = H[j + d, j]) */
static void assemble(void) {
    for (int i = 0; i < N * WIDTH; i++) band[i] = 0.0;
    for (int i = 0; i < NLIN; i++) {
        double f = 1.0 / (w[i] * w[i]);
        for (int t = ff_lin_start[i]; t < ff_lin_start[i + 1]; t++)
            band[ff_lin_idx[t]] += f * lin_val[t];
    }
    for (int c = 0; c < NSOC; c++) {
        int nl = ff_count[c], lo = ff_off[c], d = ff_off[c + 1] - ff_off[c];
        int ab = ff_astart[c], t = ff_pstart[c];
        double e2 = 1.0 / (eta[c] * eta[c]);
        for (int a = 0; a < nl; a++) {
            double acc = wbar[lo] * ablk[ab + a * d];
            for (int i = 1; i < d; i++) acc -= wbar[lo + i] * ablk[ab + a * d + i];
            u_work[a] = acc;
        }
        for (int a = 0; a < nl; a++) {
            double ua = 2.0 * e2 * u_work[a];
            for (int b = 0; b <= a; b++) {
                band[ff_pidx[t]] += ua * u_work[b] + e2 * kval[t];
                t++;
            }
        }
    }
}

/* _cholesky: in place, band[j WIDTH] = 1/L[j, j]; a pivot lost to rounding fixes its
 * direction (a huge pivot); 0 if H is not positive definite. (Columns before the last BW
 * have all BW neighbours: their loops have constant bounds, which the compiler unrolls.) */
static int cholesky(void) {
    double big = 1.0;
    for (int j = 0; j < N; j++) big = max2(big, band[j * WIDTH]);
    for (int j = 0; j < N; j++) {
        double p = band[j * WIDTH];
        if (!(p > 1e-30 * big)) {
            if (p < -1e-8 * big || p != p) return 0;
            p = 1e64;
        }
        double d = 1.0 / sqrt(p);
        double *col = band + j * WIDTH;
        col[0] = d;
        if (j < N - BW) {
            for (int i = 1; i <= BW; i++) col[i] *= d;
            for (int i = 1; i <= BW; i++) {
                double lij = col[i];
                double *target = band + (j + i) * WIDTH - i;
                for (int k = i; k <= BW; k++) target[k] -= lij * col[k];
            }
        } else {
            int top = N - 1 - j;
            for (int i = 1; i <= top; i++) col[i] *= d;
            for (int i = 1; i <= top; i++) {
                double lij = col[i];
                double *target = band + (j + i) * WIDTH - i;
                for (int k = i; k <= top; k++) target[k] -= lij * col[k];
            }
        }
    }
    return 1;
}

/* _forward: v ← L⁻¹ v */
static void forward(double *v) {
    for (int j = 0; j < N; j++) {
        const double *col = band + j * WIDTH;
        double vj = v[j] * col[0];
        v[j] = vj;
        if (j < N - BW)
            for (int d = 1; d <= BW; d++) v[j + d] -= col[d] * vj;
        else
            for (int d = 1; d < N - j; d++) v[j + d] -= col[d] * vj;
    }
}

/* _backward: v ← L⁻ᵀ v */
static void backward(double *v) {
    for (int i = N - 1; i >= 0; i--) {
        const double *col = band + i * WIDTH;
        double s = v[i];
        if (i < N - BW)
            for (int d = 1; d <= BW; d++) s -= col[d] * v[i + d];
        else
            for (int d = 1; d < N - i; d++) s -= col[d] * v[i + d];
        v[i] = s * col[0];
    }
}

/* _schur: V = L⁻¹ Cᵀ (N × MEQ1, row-major), S = Vᵀ V = C H⁻¹ Cᵀ and its Cholesky factor
 * (lower, in place); 0 if the equations are numerically dependent */
static int schur(void) {
    for (int i = 0; i < N * MEQ1; i++) V[i] = CeqT[i];
    for (int a = 0; a < MEQ; a++)
        for (int b = 0; b <= a; b++) S[a * MEQ1 + b] = 0.0;
    for (int j = 0; j < N; j++) {
        const double *col = band + j * WIDTH;
        double *vj = V + j * MEQ1;
        for (int r = 0; r < MEQ; r++) vj[r] *= col[0];
        int top = j < N - BW ? BW : N - 1 - j;
        for (int d = 1; d <= top; d++) {
            double f = col[d];
            double *vd = V + (j + d) * MEQ1;
            for (int r = 0; r < MEQ; r++) vd[r] -= f * vj[r];
        }
        /* row j of V is final: its share of Vᵀ V */
        for (int a = 0; a < MEQ; a++)
            for (int b = 0; b <= a; b++) S[a * MEQ1 + b] += vj[a] * vj[b];
    }
    for (int j = 0; j < MEQ; j++) {
        double s = S[j * MEQ1 + j];
        for (int k = 0; k < j; k++) s -= S[j * MEQ1 + k] * S[j * MEQ1 + k];
        if (!(s > 0.0)) return 0;
        S[j * MEQ1 + j] = sqrt(s);
        for (int i = j + 1; i < MEQ; i++) {
            double t = S[i * MEQ1 + j];
            for (int k = 0; k < j; k++) t -= S[i * MEQ1 + k] * S[j * MEQ1 + k];
            S[i * MEQ1 + j] = t / S[j * MEQ1 + j];
        }
    }
    return 1;
}

/* _w2: out = W² v (inverse: W⁻² v) */
static void w2(const double *v, double *out, int inverse) {
    for (int i = 0; i < NLIN; i++) out[i] = inverse ? v[i] / (w[i] * w[i]) : v[i] * w[i] * w[i];
    double sign = inverse ? -1.0 : 1.0;
    for (int c = 0; c < NSOC; c++) {
        int a = ff_off[c], b = cone_end[c];
        double f = inverse ? 1.0 / (eta[c] * eta[c]) : eta[c] * eta[c];
        double dot = wbar[a] * v[a];
        for (int i = a + 1; i < b; i++) dot += sign * wbar[i] * v[i];
        out[a] = f * (2.0 * wbar[a] * dot - v[a]);
        for (int i = a + 1; i < b; i++) out[i] = f * (2.0 * sign * wbar[i] * dot + v[i]);
    }
}

/* out = G x (rows of G) */
static void g_times(const double *x, double *out) {
    for (int i = 0; i < M; i++) {
        double acc = 0.0;
        for (int p = ff_Gp[i]; p < ff_Gp[i + 1]; p++) acc += Gx[p] * x[ff_Gi[p]];
        out[i] = acc;
    }
}

/* out = Gᵀ z */
static void gt_times(const double *z, double *out) {
    for (int j = 0; j < N; j++) {
        double acc = 0.0;
        for (int p = ff_Tp[j]; p < ff_Tp[j + 1]; p++) acc += Tx[p] * z[ff_Ti[p]];
        out[j] = acc;
    }
}

/* _kkt_once: Cᵀ Δy + Gᵀ Δz = bx (+ρΔx), C Δx = by, G Δx − W² Δz = bz */
static void kkt_once(const double *bx, const double *by, const double *bz, double *dx,
                     double *dy, double *dz) {
    w2(bz, kt, 1);
    gt_times(kt, kf);
    for (int j = 0; j < N; j++) kf[j] += bx[j];
    forward(kf);
    for (int r = 0; r < MEQ; r++) {
        double acc = 0.0;
        for (int j = 0; j < N; j++) acc += V[j * MEQ1 + r] * kf[j];
        dy[r] = acc - by[r];
    }
    for (int i = 0; i < MEQ; i++) {
        double acc = dy[i];
        for (int k = 0; k < i; k++) acc -= S[i * MEQ1 + k] * dy[k];
        dy[i] = acc / S[i * MEQ1 + i];
    }
    for (int i = MEQ - 1; i >= 0; i--) {
        double acc = dy[i];
        for (int k = i + 1; k < MEQ; k++) acc -= S[k * MEQ1 + i] * dy[k];
        dy[i] = acc / S[i * MEQ1 + i];
    }
    for (int j = 0; j < N; j++) {
        double acc = kf[j];
        for (int r = 0; r < MEQ; r++) acc -= V[j * MEQ1 + r] * dy[r];
        dx[j] = acc;
    }
    backward(dx);
    g_times(dx, kt);
    for (int i = 0; i < M; i++) kt[i] -= bz[i];
    w2(kt, dz, 1);
}

static double max_abs(const double *v, int n) {
    double m = 0.0;
    for (int i = 0; i < n; i++) m = max2(m, fabs(v[i]));
    return m;
}

/* _kkt_solve: kkt_once, refined on the unreduced system (at most `refine` steps) */
static void kkt_solve(const double *bx, const double *by, const double *bz, double *dx,
                      double *dy, double *dz, double tol_x, double tol_z, int refine) {
    kkt_once(bx, by, bz, dx, dy, dz);
    for (int step = 0; step < refine; step++) {
        gt_times(dz, ex);
        for (int j = 0; j < N; j++) {
            double cty = 0.0;
            for (int r = 0; r < MEQ; r++) cty += CeqT[j * MEQ1 + r] * dy[r];
            ex[j] = bx[j] - cty - ex[j] - FF_REGULARIZATION * dx[j];
        }
        for (int r = 0; r < MEQ; r++) {
            double acc = 0.0;
            for (int j = 0; j < N; j++) acc += Ceq[r * N + j] * dx[j];
            ey[r] = by[r] - acc;
        }
        w2(dz, ez, 0);
        g_times(dx, gdx);
        for (int i = 0; i < M; i++) ez[i] += bz[i] - gdx[i];
        double err_z = max2(max_abs(ez, M), max_abs(ey, MEQ));
        if (max_abs(ex, N) <= tol_x && err_z <= tol_z) break;
        kkt_once(ex, ey, ez, cx, cy, cz);
        for (int j = 0; j < N; j++) dx[j] += cx[j];
        for (int r = 0; r < MEQ; r++) dy[r] += cy[r];
        for (int i = 0; i < M; i++) dz[i] += cz[i];
    }
}

/* _factor */
static int factor(void) {
    assemble();
    for (int j = 0; j < N; j++) band[j * WIDTH] += FF_REGULARIZATION;
    if (!cholesky()) return 0;
    return schur();
}

static double dot(const double *a, const double *b, int n) {
    double acc = 0.0;
    for (int i = 0; i < n; i++) acc += a[i] * b[i];
    return acc;
}

/* _ipm: the predictor-corrector loop; the last iterate in xv */
static int ipm(int *iterations) {
    const int degree = NLIN + NSOC;
    *iterations = 0;
    values();
    for (int i = 0; i < NLIN; i++) w[i] = 1.0;
    for (int i = 0; i < M; i++) wbar[i] = 0.0;
    for (int c = 0; c < NSOC; c++) {
        wbar[ff_off[c]] = 1.0;
        eta[c] = 1.0;
    }
    if (!factor()) return FF_NUMERICAL;
    double scale_b = max2(1.0, max2(max_abs(h, M), MEQ ? max_abs(beq, MEQ) : 1.0));
    double tol_x = FF_REFINE_BELOW * FF_TOL_FEAS, tol_z = FF_REFINE_BELOW * FF_TOL_FEAS * scale_b;
    /* the dual residual widens only the fuel's duality bound: a tenth of a looser gap */
    double tol_dual = max2(FF_TOL_FEAS, FF_DUAL_GAP_FRACTION * FF_TOL_GAP_REL);
    /* the start: least squares with W = I, shifted into the cone */
    for (int j = 0; j < N; j++) bxv[j] = 0.0;
    kkt_solve(bxv, beq, h, xv, yv, sv, tol_x, tol_z, FF_REFINEMENT_STEPS);
    for (int i = 0; i < M; i++) sv[i] = -sv[i];
    for (int j = 0; j < N; j++) bxv[j] = -qp[j];
    for (int r = 0; r < MEQ; r++) byv[r] = 0.0;
    for (int i = 0; i < M; i++) bzv[i] = 0.0;
    kkt_solve(bxv, byv, bzv, dxv, yv, zv, tol_x, tol_z, FF_REFINEMENT_STEPS);
    shift_into_cone(sv);
    shift_into_cone(zv);
    int stalled = 0;
    double mu0 = 1.0;
    for (int it = 0; it < FF_MAX_ITERATIONS; it++) {
        *iterations = it;
        gt_times(zv, rx);
        for (int j = 0; j < N; j++) {
            double cty = 0.0;
            for (int r = 0; r < MEQ; r++) cty += CeqT[j * MEQ1 + r] * yv[r];
            rx[j] += qp[j] + cty;
        }
        for (int r = 0; r < MEQ; r++) {
            double acc = 0.0;
            for (int j = 0; j < N; j++) acc += Ceq[r * N + j] * xv[j];
            ry[r] = acc - beq[r];
        }
        g_times(xv, rz);
        for (int i = 0; i < M; i++) rz[i] += sv[i] - h[i];
        double gap = dot(sv, zv, M);
        double pcost = dot(qp, xv, N);
        double dcost = -dot(beq, yv, MEQ) - dot(h, zv, M);
        double pres = max2(MEQ ? max_abs(ry, MEQ) : 0.0, max_abs(rz, M)) / scale_b;
        double dres = max_abs(rx, N);
        double size = max2(1.0, min2(fabs(pcost), fabs(dcost)));
        double cost_gap = fabs(pcost - dcost);
        int gap_ok = (gap <= FF_TOL_GAP_ABS || gap <= FF_TOL_GAP_REL * size) &&
                     (cost_gap <= FF_TOL_GAP_ABS || cost_gap <= FF_TOL_GAP_REL * size);
        if (pres <= FF_TOL_FEAS && dres <= tol_dual && gap_ok) return FF_OPTIMAL;
        double farkas = dot(beq, yv, MEQ) + dot(h, zv, M);
        if (farkas < 0.0) {
            double worst = 0.0; /* |Cᵀy + Gᵀz| = |rx − q| */
            for (int j = 0; j < N; j++) worst = max2(worst, fabs(rx[j] - qp[j]));
            if (worst <= -FF_TOL_INFEASIBLE * farkas) return FF_INFEASIBLE;
        }
        double mu = gap / degree;
        if (it == 0) mu0 = mu;
        int refine = mu < FF_REFINE_BELOW_MU * mu0 ? FF_REFINEMENT_STEPS : 0;
        nt_scaling(sv, zv);
        if (!factor()) return FF_NUMERICAL;
        scale(zv, lam, 0); /* λ = W z */
        /* predictor: bz = −r_z + s, Δs = −s − W² Δz */
        for (int j = 0; j < N; j++) bxv[j] = -rx[j];
        for (int r = 0; r < MEQ; r++) byv[r] = -ry[r];
        for (int i = 0; i < M; i++) bzv[i] = sv[i] - rz[i];
        kkt_solve(bxv, byv, bzv, dxv, dyv, dzv, tol_x, tol_z, 0);
        w2(dzv, tmp2, 0);
        for (int i = 0; i < M; i++) dsv[i] = -sv[i] - tmp2[i];
        double alpha = min2(1.0, min2(max_step(sv, dsv), max_step(zv, dzv)));
        double sigma = (1.0 - alpha) * (1.0 - alpha) * (1.0 - alpha);
        /* corrector: d_s = −λ∘λ − (W⁻¹Δs_a)∘(WΔz_a) + σμe */
        scale(dzv, tmp, 0);
        scale(dsv, tmp2, 1);
        circ(tmp2, tmp, ds);
        circ(lam, lam, tmp);
        for (int i = 0; i < M; i++) ds[i] = -(ds[i] + tmp[i]);
        for (int i = 0; i < NLIN; i++) ds[i] += sigma * mu;
        for (int c = 0; c < NSOC; c++) ds[ff_off[c]] += sigma * mu;
        arrow_solve(lam, ds, tmp);
        scale(tmp, tmp2, 0); /* W (λ \ d_s) */
        for (int i = 0; i < M; i++) bzv[i] = -rz[i] - tmp2[i];
        kkt_solve(bxv, byv, bzv, dxv, dyv, dzv, tol_x, tol_z, refine);
        w2(dzv, tmp, 0);
        for (int i = 0; i < M; i++) dsv[i] = tmp2[i] - tmp[i];
        alpha = min2(1.0, FF_STEP_FRACTION * min2(max_step(sv, dsv), max_step(zv, dzv)));
        stalled = alpha < FF_STALL_STEP ? stalled + 1 : 0;
        if (!(alpha > 1e-10) || stalled >= FF_STALL_ITERATIONS) return FF_NO_CONVERGENCE;
        for (int j = 0; j < N; j++) xv[j] += alpha * dxv[j];
        for (int r = 0; r < MEQ; r++) yv[r] += alpha * dyv[r];
        for (int i = 0; i < M; i++) {
            zv[i] += alpha * dzv[i];
            sv[i] += alpha * dsv[i];
        }
    }
    *iterations = FF_MAX_ITERATIONS;
    return FF_NO_CONVERGENCE;
}

static void clear(double *v, int n) {
    for (int i = 0; i < n; i++) v[i] = 0.0;
}

/* every row-sized vector to zero (the dead rows of a cone stay so) */
static void clear_vectors(void) {
    double *rows[] = {wbar, zv, sv, lam, ds, tmp, tmp2, rz, bzv, dzv, dsv, kt, ez, gdx, cz};
    for (unsigned k = 0; k < sizeof rows / sizeof rows[0]; k++) clear(rows[k], M);
}

/* -- the interface ------------------------------------------------------------------------ */

int formfly_solve(const double *A_data, const double *b, const double *q, double *x,
                  int *iterations) {
    int its = 0;
    for (int p = 0; p < FF_NNZ; p++) {
        Gx[p] = A_data[ff_g_entry[p]];
        Tx[p] = A_data[ff_t_entry[p]];
    }
    for (int i = 0; i < M; i++) h[i] = b[ff_rows[i]];
    for (int r = 0; r < MEQ; r++) beq[r] = b[r];
    for (int i = 0; i < MEQ1 * N; i++) Ceq[i] = 0.0;
    for (int i = 0; i < MEQ1 * N; i++) CeqT[i] = 0.0;
    for (int t = 0; t < FF_NC; t++) {
        Ceq[ff_c_row[t] * N + ff_c_col[t]] = A_data[ff_c_entry[t]];
        CeqT[ff_c_col[t] * MEQ1 + ff_c_row[t]] = A_data[ff_c_entry[t]];
    }
    for (int j = 0; j < N; j++) qp[ff_position[j]] = q[j];
    for (int c = 0; c < NSOC; c++) {
        int live = 0;
        for (int i = ff_off[c] + 1; i < ff_off[c + 1] && !live; i++) {
            live = h[i] != 0.0;
            for (int p = ff_Gp[i]; p < ff_Gp[i + 1]; p++) live |= Gx[p] != 0.0;
        }
        cone_end[c] = live ? ff_off[c + 1] : ff_off[c] + 1;
    }
    clear_vectors();
    int status = ipm(&its);
    if (iterations) *iterations = its;
    if (status == FF_OPTIMAL)
        for (int j = 0; j < N; j++) x[j] = xv[ff_position[j]];
    return status;
}

int formfly_size_n(void) { return FF_N; }
int formfly_size_m(void) { return FF_M_A; }
int formfly_size_nnz(void) { return FF_NNZ_A; }

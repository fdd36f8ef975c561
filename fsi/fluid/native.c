/* fsi.fluid native kernels: the two grid-sized passes of a Lai-Peskin step that are not FFTs.
 *
 *   fsi_rhs            the explicit right-hand side (stencils in physical space), one fused pass
 *   fsi_solve_factors  the solve's per-mode factors, once per time step size
 *   fsi_solve_project  the implicit viscous solve and the projection (Fourier space), one pass
 *
 * Both schemes (collocated and staggered MAC) share them; the equations are written out in
 * fsi/fluid/operators.py (the one place a reader should look), this file only evaluates them.
 * Built once by fsi/fluid/native.py with the system C compiler, cached, called through ctypes.
 * Single-threaded: FFTW's threads are the only ones a step uses.
 *
 * Layout. A scalar grid array is n^d doubles in C order (axis d-1 fastest); a vector one is its
 * components back to back. A spectral array (real-to-complex layout) is, per component,
 * n^(d-1) * (n/2 + 1) complex numbers stored as (re, im) pairs.
 */

#include <stddef.h>
#include <stdint.h>

/* One build runs everywhere: on x86-64 Linux the two kernels are cloned for AVX-512, AVX2 and
 * the baseline, and the loader picks the best the CPU has (an ifunc), so a cache shared between
 * machines never holds code a CPU cannot run. The clones give bitwise the same results: no
 * reductions across a vector, and no fused multiply-adds (-ffp-contract=off). */
#if defined(__x86_64__) && defined(__linux__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#endif
#endif
#ifndef CLONES
#define CLONES
#endif

#define MAXD 3

/* A stencil point x - e_a + e_b (a, b axes, or -1 for no such term: (-1, -1) is x, (-1, b)
 * is x + e_b, (a, -1) is x - e_a) lies on a grid line (a run along axis D-1) offset along the
 * leading axes, coded ROW in {0, ..., 3^(D-1) - 1}, at a shift SHIFT in {-1, 0, 1} along it.
 * Both are compile-time constants once the loops below are unrolled, so the compiler sees that
 * x, x +- e_{D-1} read one line pointer at k - 1, k, k + 1. */
#define P3(a) ((a) == 0 ? 1 : 3)
#define LEAD(D, a) ((a) >= 0 && (a) < (D) - 1)
#define ROW(D, a, b) (((D) == 2 ? 1 : 4) - (LEAD(D, a) ? P3(a) : 0) + (LEAD(D, b) ? P3(b) : 0))
#define SHIFT(D, a, b) (((b) == (D) - 1) - ((a) == (D) - 1))

/* The lines one output line reads: per component c and line code, of u and w; f's own line. */
typedef struct {
    const double *u[MAXD][9], *w[MAXD][9], *f[MAXD];
} line_t;

/* Index k + s along a periodic line of n (k in [0, n), s in {-1, 0, 1}). */
static inline long wrap(long q, long n) { return q < 0 ? q + n : (q >= n ? q - n : q); }

#define IN(k, s) ((k) + (s))
#define WR(k, s) wrap((k) + (s), n)
#define U(AT, k, c, a, b) R->u[c][ROW(D, a, b)][AT(k, SHIFT(D, a, b))]
#define W(AT, k, c, a, b) R->w[c][ROW(D, a, b)][AT(k, SHIFT(D, a, b))]

/* The fused body at point k of the line, all components at once; AT is IN (the interior) or
 * WR (the two ends). With s = j (collocated) or i (staggered):
 *   out_i = a_v u_i + c_f f_i + c_nb sum_j (u_i(x + e_j) + u_i(x - e_j))
 *         + c_adv sum_j [(w_j(x) + w_j(x + e_s)) w_i(x + e_j)
 *                        - (w_j(x - e_j) + w_j(x - e_j + e_s)) w_i(x - e_j)]            */
#define BODY(AT, k)                                                                              \
    {                                                                                            \
    double res[MAXD];                                                                            \
    _Pragma("GCC unroll 3") for (int i = 0; i < D; i++) {                                        \
        double acc = a_v * U(AT, k, i, -1, -1);                                                         \
        if (HAS_F) acc += c_f * R->f[i][(k)];                                                      \
        if (HAS_NB) {                                                                            \
            double t = 0.0;                                                                      \
            _Pragma("GCC unroll 3") for (int j = 0; j < D; j++) t += U(AT, k, i, -1, j) + U(AT, k, i, j, -1); \
            acc += c_nb * t;                                                                     \
        }                                                                                        \
        if (HAS_ADV) {                                                                           \
            double t = 0.0;                                                                      \
            _Pragma("GCC unroll 3") for (int j = 0; j < D; j++) {                                \
                int s = STAG ? i : j;                                                            \
                double Fp = W(AT, k, j, -1, -1) + W(AT, k, j, -1, s);                                          \
                double Fm = W(AT, k, j, j, -1) + W(AT, k, j, j, s);                                            \
                t += Fp * W(AT, k, i, -1, j) - Fm * W(AT, k, i, j, -1);                                        \
            }                                                                                    \
            acc += c_adv * t;                                                                    \
        }                                                                                        \
        res[i] = acc;                                                                            \
    }                                                                                            \
    _Pragma("GCC unroll 3") for (int i = 0; i < D; i++) out[i * N + (k)] = res[i];              \
    }

static inline __attribute__((always_inline)) void
line(const int D, const int STAG, const int HAS_F, const int HAS_NB, const int HAS_ADV,
     double *restrict out, long n, long N, const line_t *restrict R, double a_v, double c_nb,
     double c_f, double c_adv)
{
    BODY(WR, 0) /* the two ends of the line: wrapped indices */
    BODY(WR, n - 1)
    /* out never overlaps the inputs (the caller guarantees it): tell the vectorizer, which
     * otherwise gives up on runtime alias checks for this many streams. */
    if (n < 18) { /* a short line: one loop */
#pragma GCC ivdep
        for (long k = 1; k < n - 1; k++) BODY(IN, k)
        return;
    }
    /* Else in blocks of 8 points: one from k = 1, then those starting where u's line is 64-byte
     * aligned (an AVX-512 load then spans one cache line, not two), and one ending at n - 2,
     * with no scalar remainder. Blocks may overlap: a point done twice gets the same value.
     * Measured: the pass 6-20% faster than one loop from k = 1. */
    long k0 = 1 + (long)((64 - (uintptr_t)(R->u[0][ROW(D, -1, -1)] + 1) % 64) % 64) / 8;
    long k1 = k0 + (n - 1 - k0) / 8 * 8;
#pragma GCC ivdep
    for (long k = 1; k < 9; k++) BODY(IN, k)
#pragma GCC ivdep
    for (long k = k0; k < k1; k++) BODY(IN, k)
#pragma GCC ivdep
    for (long k = n - 9; k < n - 1; k++) BODY(IN, k)
}

#define LINE(D, S, F, NB, ADV) line(D, S, F, NB, ADV, out + L * nrow, n, Nout, &R, a_v, c_nb, c_f, c_adv)
/* Two specialisations per (D, scheme): substep 1 (no neighbour sum) and the general body, which
 * serves every other call with zero coefficients (see fsi_rhs). */
#define DISPATCH(D, S)                                                                           \
    if (c_nb == 0.0)                                                                             \
        LINE(D, S, 1, 0, 1);                                                                     \
    else                                                                                         \
        LINE(D, S, 1, 1, 1);

/* R's line pointers of u and w for output line L of ``lines`` (runs along axis d-1): the
 * neighbour lines along the leading axes are periodic, except axis 0 of a slab (ghost = 1: u
 * and w then carry one ghost row of axis 0 on each side, read there, never wrapped). Nin is
 * the length of one component of u and w. */
static inline void line_rows(line_t *R, int d, long n, long L, int ghost, const double *u, const double *w,
                             long Nin)
{
    long row = (d == 2) ? n : n * n; /* elements per row of axis 0 */
    long m[2] = {L / (row / n), (d == 2) ? 0 : L % n}, step[2] = {row, n};
    long shift[2][3] = {{0, 0, 0}, {0, 0, 0}};
    for (int a = 0; a < d - 1; a++) {
        int wrap_a = !(ghost && a == 0);
        shift[a][0] = (wrap_a && m[a] == 0) ? (n - 1) * step[a] : -step[a];
        shift[a][2] = (wrap_a && m[a] == n - 1) ? -(n - 1) * step[a] : step[a];
    }
    long base = (ghost ? row : 0) + L * n;
    for (int r = 0; r < ((d == 2) ? 3 : 9); r++) { /* line code r = (o_0 + 1) + 3 (o_1 + 1) */
        long delta = base + shift[0][r % 3] + ((d == 3) ? shift[1][r / 3] : 0);
        for (int c = 0; c < d; c++) {
            R->u[c][r] = u + c * Nin + delta;
            R->w[c][r] = w + c * Nin + delta;
        }
    }
}

/* The driver of fsi_rhs and of the distributed fsi_rhs_slab (native_slab.c): ``lines`` grid
 * lines (runs along axis d-1) of the output. ghost = 0: the whole periodic grid, every axis
 * wrapped. ghost = 1: a slab of lines / n^(d-2) rows of axis 0, whose inputs u and w carry one
 * ghost row on each side of axis 0 (read there, never wrapped); f and out are the slab's own
 * rows. A missing f or w is read as u with a zero coefficient (diagnostics only: the steps
 * pass all three). */
static inline __attribute__((always_inline)) void
rhs_lines(int d, long n, long lines, int ghost, int staggered, double *out, long nrow, const double *u,
          const double *w, const double *f, double a_v, double c_nb, double c_f, double c_adv)
{
    long row = (d == 2) ? n : n * n;      /* elements per row of axis 0 */
    long N = lines * n, Nout = lines * nrow;
    long Nin = N + (ghost ? 2 * row : 0); /* per component of u and w */
    long base0 = ghost ? row : 0;          /* line 0 of the own rows, in u and w */
    if (!w || c_adv == 0.0) w = u, c_adv = 0.0;
    int f_is_u = (!f || c_f == 0.0);
    if (f_is_u) c_f = 0.0;
    line_t R;
    for (long L = 0; L < lines; L++) {
        line_rows(&R, d, n, L, ghost, u, w, Nin);
        long base = base0 + L * n;
        for (int c = 0; c < d; c++) R.f[c] = f_is_u ? u + c * Nin + base : f + c * N + L * n;
        if (d == 2 && !staggered) {
            DISPATCH(2, 0)
        } else if (d == 2) {
            DISPATCH(2, 1)
        } else if (!staggered) {
            DISPATCH(3, 0)
        } else {
            DISPATCH(3, 1)
        }
    }
}

/* For each component u_i of u (all d of them; vector arrays only), with x +- e_j the periodic
 * neighbours:
 *
 *   out_i = a_v u_i + c_nb sum_j (u_i(x + e_j) + u_i(x - e_j)) + c_f f_i
 *         + c_adv sum_j [F_ij(x) w_i(x + e_j) - F_ij(x - e_j) w_i(x - e_j)],
 *   F_ij(x) = w_j(x) + w_j(x + e_s),   s = j (collocated) or s = i (staggered).
 *
 * w and f may be NULL when their coefficient is 0 (u is then read in their place, times 0);
 * the neighbour sum is skipped when c_nb = 0. out must not overlap u, w or f. Its grid lines are nrow >= n doubles apart (n + 2: the padded layout of
 * an in-place real FFT, which writes the spectrum over the right-hand side); the inputs are
 * dense. */
CLONES void fsi_rhs(int d, long n, int staggered, double *out, long nrow, const double *u, const double *w,
             const double *f, double a_v, double c_nb, double c_f, double c_adv)
{
    rhs_lines(d, n, (d == 2) ? n : n * n, 0, staggered, out, nrow, u, w, f, a_v, c_nb, c_f, c_adv);
}

/* The step's sums over ``lines`` grid lines of a vector field u (each component on its own
 * grid, as L_h acts) and a force density f, into out[0..3]:
 *   sum f . u,   sum u . u,   sum u . (nb(u) - 2 d u),   max over x of sum_i u_i^2,
 * with nb(u)_i the sum of u_i's 2 d neighbours (so the third is h^2 sum u . L_h u). ghost as in
 * rhs_lines (u carries ghost rows of axis 0; f does not). One pass instead of numpy's six.
 * Each line's products go to a line buffer and are summed in 8 lanes (vectorised, a fixed
 * order: the same sums every run); the lines' sums are added in order. */
static inline __attribute__((always_inline)) void
sums_lines(const int D, long n, long lines, int ghost, const double *u, const double *f, double *out,
           double *buf)
{
    long row = (D == 2) ? n : n * n, N = lines * n, Nin = N + (ghost ? 2 * row : 0);
    double total[3] = {0.0, 0.0, 0.0}, big = 0.0;
    line_t R;
    double *lap = buf, *prod = buf + D * n;
    for (long L = 0; L < lines; L++) {
        line_rows(&R, D, n, L, ghost, u, u, Nin);
        line(D, 0, 0, 1, 0, lap, n, n, &R, -2.0 * D, 1.0, 0.0, 0.0); /* nb(u) - 2 D u */
        const double *uc[MAXD], *fc[MAXD];
        for (int c = 0; c < D; c++) uc[c] = R.u[c][ROW(D, -1, -1)], fc[c] = f + c * N + L * n;
        double lane[4][8] = {{0.0}};
        for (int q = 0; q < 3; q++) {
            for (long k = 0; k < n; k++) {
                double t = 0.0;
                _Pragma("GCC unroll 3") for (int c = 0; c < D; c++)
                    t += (q == 0 ? fc[c][k] : q == 1 ? uc[c][k] : lap[c * n + k]) * uc[c][k];
                prod[k] = t;
            }
            long k = 0;
            for (; k + 8 <= n; k += 8)
                for (int j = 0; j < 8; j++) {
                    lane[q][j] += prod[k + j];
                    if (q == 1) lane[3][j] = prod[k + j] > lane[3][j] ? prod[k + j] : lane[3][j];
                }
            for (; k < n; k++) {
                lane[q][0] += prod[k];
                if (q == 1) lane[3][0] = prod[k] > lane[3][0] ? prod[k] : lane[3][0];
            }
        }
        for (int q = 0; q < 3; q++) {
            double t = 0.0;
            for (int j = 0; j < 8; j++) t += lane[q][j];
            total[q] += t;
        }
        for (int j = 0; j < 8; j++) big = lane[3][j] > big ? lane[3][j] : big;
    }
    out[0] = total[0], out[1] = total[1], out[2] = total[2], out[3] = big;
}

/* sums_lines on the whole periodic grid; buf holds (d + 1) n doubles. */
CLONES void fsi_step_sums(int d, long n, const double *u, const double *f, double *out, double *buf)
{
    if (d == 2)
        sums_lines(2, n, n, 0, u, f, out, buf);
    else
        sums_lines(3, n, n * n, 0, u, f, out, buf);
}

/* The Fourier-space solve works on a box of the spectral grid (the whole of it in serial, a
 * rank's part when distributed): component arrays of shape s[0] x s[1] (x s[2]), the last
 * axis fastest, and per axis j a table tab_j (3, s[j]) holding Re D_j, Im D_j and lam_j over
 * the box's wavenumber indices along j. A line is the box's run along its last axis. */
typedef struct {
    long lines, nl;
    const double *tab[MAXD];
    long len[MAXD];
} box_t;

static box_t make_box(int d, const long *s, const double *tab0, const double *tab1, const double *tab2)
{
    box_t b;
    b.nl = s[d - 1];
    b.lines = (d == 2) ? s[0] : s[0] * s[1];
    b.tab[0] = tab0, b.tab[1] = tab1, b.tab[2] = tab2;
    for (int j = 0; j < d; j++) b.len[j] = s[j];
    return b;
}

/* The leading axes' symbols for line L: (Re D, Im D) of axes 0 (and 1), and their sum of
 * |D|^2 and of lam. */
static inline void line_symbols(int d, const box_t *b, long L, double *r0, double *i0, double *r1, double *i1,
                                double *lead2, double *lead_l)
{
    long k0 = (d == 2) ? L : L / b->len[1], k1 = (d == 2) ? 0 : L % b->len[1];
    const double *t0 = b->tab[0];
    *r0 = t0[k0], *i0 = t0[b->len[0] + k0];
    double l0 = t0[2 * b->len[0] + k0], l1 = 0.0;
    *r1 = 0.0, *i1 = 0.0;
    if (d == 3) {
        const double *t1 = b->tab[1];
        *r1 = t1[k1], *i1 = t1[b->len[1] + k1], l1 = t1[2 * b->len[1] + k1];
    }
    *lead2 = *r0 * *r0 + *i0 * *i0 + *r1 * *r1 + *i1 * *i1;
    *lead_l = l0 + l1;
}

/* The per-mode factors of the solve, two planes of one value per mode m of the box:
 * ag[m] = a = scale / (1 - q lambda(k)), ag[modes + m] = g = a / |D|^2 (0 where D = 0), with
 * lambda(k) = sum_j lam_j(k_j), |D|^2 = sum_j |D_j(k_j)|^2. They depend on dt only through q:
 * a stepper computes them once per time step size, and its solves then divide nothing (two
 * divisions a mode were a third of the solve's time). */
CLONES void fsi_solve_factors(int d, const long *s, const double *tab0, const double *tab1, const double *tab2,
                              double q, double scale, double *ag)
{
    box_t b = make_box(d, s, tab0, tab1, tab2);
    const double *last = b.tab[d - 1], *Lr = last, *Li = last + b.nl, *Ll = last + 2 * b.nl;
    for (long L = 0; L < b.lines; L++) {
        double r0, i0, r1, i1, lead2, lead_l;
        line_symbols(d, &b, L, &r0, &i0, &r1, &i1, &lead2, &lead_l);
        double *fa = ag + L * b.nl, *fg = fa + b.lines * b.nl;
        for (long k = 0; k < b.nl; k++) {
            double s2 = lead2 + Lr[k] * Lr[k] + Li[k] * Li[k];
            double a = scale / (1.0 - q * (lead_l + Ll[k]));
            fa[k] = a;
            fg[k] = (s2 > 0.0) ? a / s2 : 0.0;
        }
    }
}

/* In place on the box's spectral array U (d components), mode by mode, with the factors of
 * fsi_solve_factors:
 *
 *   U_j <- a (U_j - conj(D_j) (D . U) / |D|^2),   D_j(k) = D_j(k_j) complex,
 *
 * i.e. U <- P A^{-1} U (A = 1 - q L_h) with P the orthogonal projection onto fields with
 * D . U = 0; where |D|^2 = 0 no pressure acts and U <- a U. */
CLONES void fsi_solve_project(int d, const long *s, double *U, const double *tab0, const double *tab1,
                              const double *tab2, const double *ag)
{
    box_t b = make_box(d, s, tab0, tab1, tab2);
    long nl = b.nl, M = b.lines * nl; /* complex entries per component */
    const double *restrict Lr = b.tab[d - 1], *restrict Li = Lr + nl;
    for (long L = 0; L < b.lines; L++) {
        double r0, i0, r1, i1, lead2, lead_l;
        line_symbols(d, &b, L, &r0, &i0, &r1, &i1, &lead2, &lead_l);
        /* restrict, ivdep: the factors, symbols and components never overlap (the vectorizer
         * otherwise gives up on the 3D loop, for want of so many runtime alias checks). */
        const double *restrict fa = ag + L * nl, *restrict fg = fa + M;
        double *restrict u0 = U + 2 * (L * nl), *restrict u1 = u0 + 2 * M, *restrict u2 = u1 + 2 * M;
        /* t = (D . U) a/|D|^2, then U_j <- a U_j - conj(D_j) t */
        if (d == 2) {
#pragma GCC ivdep
            for (long k = 0; k < nl; k++) {
                double rl = Lr[k], il = Li[k], a = fa[k], g = fg[k];
                double xr = u0[2 * k], xi = u0[2 * k + 1], yr = u1[2 * k], yi = u1[2 * k + 1];
                double tr = (r0 * xr - i0 * xi + rl * yr - il * yi) * g;
                double ti = (r0 * xi + i0 * xr + rl * yi + il * yr) * g;
                u0[2 * k] = a * xr - (r0 * tr + i0 * ti);
                u0[2 * k + 1] = a * xi - (r0 * ti - i0 * tr);
                u1[2 * k] = a * yr - (rl * tr + il * ti);
                u1[2 * k + 1] = a * yi - (rl * ti - il * tr);
            }
        } else {
#pragma GCC ivdep
            for (long k = 0; k < nl; k++) {
                double rl = Lr[k], il = Li[k], a = fa[k], g = fg[k];
                double xr = u0[2 * k], xi = u0[2 * k + 1], yr = u1[2 * k], yi = u1[2 * k + 1];
                double zr = u2[2 * k], zi = u2[2 * k + 1];
                double tr = (r0 * xr - i0 * xi + r1 * yr - i1 * yi + rl * zr - il * zi) * g;
                double ti = (r0 * xi + i0 * xr + r1 * yi + i1 * yr + rl * zi + il * zr) * g;
                u0[2 * k] = a * xr - (r0 * tr + i0 * ti);
                u0[2 * k + 1] = a * xi - (r0 * ti - i0 * tr);
                u1[2 * k] = a * yr - (r1 * tr + i1 * ti);
                u1[2 * k + 1] = a * yi - (r1 * ti - i1 * tr);
                u2[2 * k] = a * zr - (rl * tr + il * ti);
                u2[2 * k + 1] = a * zi - (rl * ti - il * tr);
            }
        }
    }
}

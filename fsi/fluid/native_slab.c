/* fsi.fluid native kernels on one rank's slab of a distributed grid (fsi/fluid/distributed.py).
 *
 *   fsi_rhs_slab   fsi_rhs on rows [r0, r0 + m0) of axis 0, from inputs carrying one ghost
 *                  row on each side of axis 0 (no wrap along axis 0)
 *
 * The solve is native.c's fsi_solve_factors / fsi_solve_project on the rank's spectral box.
 * The stencil body is native.c's own (included, not copied): the same expressions, evaluated in
 * the same order, so a slab's right-hand side is bitwise the serial one on the same rows.
 */

#include "native.c"

/* out (d, m0, n[, n]) <- the right-hand side of fsi_rhs at the slab's rows; u and w are
 * (d, m0 + 2, n[, n]): ghost row, the m0 own rows, ghost row. f is (d, m0, n[, n]). Axes 1..d-1
 * are periodic as in fsi_rhs; axis 0 reads the ghost rows. out overlaps none of the inputs. */
CLONES void fsi_rhs_slab(int d, long n, long m0, int staggered, double *out, const double *u,
                         const double *w, const double *f, double a_v, double c_nb, double c_f,
                         double c_adv)
{
    long per_row = (d == 2) ? 1 : n; /* lines per row of axis 0 */
    long row = per_row * n;          /* elements per row of axis 0 */
    long N = m0 * row, Nin = (m0 + 2) * row;
    long lines = m0 * per_row;
    long nrow = n, Nout = N; /* dense output lines (native.c's LINE reads these) */
    if (!w || c_adv == 0.0) w = u, c_adv = 0.0;
    int f_is_u = (!f || c_f == 0.0);
    if (f_is_u) c_f = 0.0;
    int flags = 1 | ((c_nb != 0.0) << 1) | 4;
    int used[1 + 2 * MAXD + MAXD * MAXD], nused = 0, offs[1 + 2 * MAXD + MAXD * MAXD][3];
    for (int a = -1; a < d; a++) {
        for (int b = -1; b < d; b++) {
            int o[3] = {0, 0, 0};
            if (a >= 0 && b >= 0 && a == b) continue;
            if (a >= 0) o[a] -= 1;
            if (b >= 0) o[b] += 1;
            used[nused] = code(o);
            offs[nused][0] = o[0], offs[nused][1] = o[1], offs[nused][2] = o[2];
            nused++;
        }
    }
    line_t R;
    for (long L = 0; L < lines; L++) {
        long m1 = (d == 2) ? 0 : L % per_row;
        long plus[2], minus[2];
        plus[0] = row, minus[0] = -row; /* axis 0: the ghost rows are there, no wrap */
        if (d == 3) {
            plus[1] = (m1 == n - 1) ? -(n - 1) * n : n;
            minus[1] = (m1 == 0) ? (n - 1) * n : -n;
        }
        long base = L * n + row; /* line L of the own rows, in the ghosted inputs */
        for (int q = 0; q < nused; q++) {
            long delta = base;
            for (int a = 0; a < d - 1; a++)
                delta += (offs[q][a] > 0) ? plus[a] : (offs[q][a] < 0) ? minus[a] : 0;
            long shift = offs[q][d - 1];
            for (int c = 0; c < d; c++) {
                ref_t ru = {u + c * Nin + delta, shift}, rw = {w + c * Nin + delta, shift};
                R.u[c][used[q]] = ru;
                R.w[c][used[q]] = rw;
            }
        }
        for (int c = 0; c < d; c++) {
            ref_t rf = {f_is_u ? u + c * Nin + base : f + c * N + L * n, 0};
            R.f[c] = rf;
        }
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

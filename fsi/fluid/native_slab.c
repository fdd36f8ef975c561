/* fsi.fluid native kernels on one rank's slab of a distributed grid (fsi/fluid/distributed.py).
 *
 *   fsi_rhs_slab        fsi_rhs on rows [r0, r0 + m0) of axis 0, from inputs carrying one
 *                       ghost row on each side of axis 0 (no wrap along axis 0)
 *   fsi_step_sums_slab  fsi_step_sums on the slab's own rows (u ghosted the same way)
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
    rhs_lines(d, n, m0 * ((d == 2) ? 1 : n), 1, staggered, out, n, u, w, f, a_v, c_nb, c_f, c_adv);
}

/* fsi_step_sums on the slab: u (d, m0 + 2, n[, n]) ghosted as above, f (d, m0, n[, n]); the
 * rank's partial sums (and max), to be reduced over the ranks. buf holds (d + 1) n doubles. */
CLONES void fsi_step_sums_slab(int d, long n, long m0, const double *u, const double *f, double *out, double *buf)
{
    if (d == 2)
        sums_lines(2, n, m0, 1, u, f, out, buf);
    else
        sums_lines(3, n, m0 * n, 1, u, f, out, buf);
}

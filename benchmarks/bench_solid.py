"""Cost of the solid's pieces in the coupled loop: assembly, Newton, a re-solve.

The disk of the seed (r = 0.2 in the unit box) with boundary spacing h/2 for a fluid
grid h = 1/n. A re-solve is what the immersed-boundary loop asks once per time step:
the boundary moves by a small increment (here 1e-4 r, radial mode 2) from the
last solution. Target: a re-solve <= 3 residual assemblies at n = 128, P1.

    python benchmarks/bench_solid.py [n ...]        (default 64 128 256; ~1-2 min)
"""

import sys
import time

import numpy as np
from mpi4py import MPI

from fsi.solid import NeoHookean, QuasiStaticSolid, disk_mesh

R = 0.2
comm = MPI.COMM_WORLD


def best(f, repeat):
    f()  # warm-up
    ts = []
    for _ in range(repeat):
        comm.barrier()
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return min(ts)


def newton_iteration(solid):
    """One full Newton iteration: tangent assembly, factorisation + solve, residual."""
    solid._jac_ready = False
    solid._jacobian_callback(None, solid._x, solid._A, solid._A)
    ksp = solid.snes.getKSP()
    ksp.setOperators(solid._A, solid._A)
    ksp.solve(solid._b, solid._dx)
    solid.assemble_residual()


def run(n, degree):
    mesh = disk_mesh(centre=(0.5, 0.5), radius=R, spacing=1 / (2 * n), comm=comm)
    row = {}
    for reuse in (False, True):
        solid = QuasiStaticSolid(mesh, NeoHookean(E=2.138e7, nu=0.27), degree=degree,
                                 reuse_jacobian=reuse)
        X = solid.boundary_points
        u_b = np.zeros_like(X)
        u_b[:, 1] = -0.1 * (X[:, 1] - 0.5) * np.abs(X[:, 1] - 0.5) / R  # a non-affine squeeze
        solid.solve(u_b)
        # The boundary's increment: 1e-4 r along the radial mode 2 (the oscillation's).
        theta = np.arctan2(X[:, 1] - 0.5, X[:, 0] - 0.5)
        d = 1e-4 * R * np.cos(2 * theta)[:, None] * np.c_[np.cos(theta), np.sin(theta)]
        if not reuse:
            row["dofs"] = solid.num_dofs
            row["res"] = best(solid.assemble_residual, 10)
            row["newton"] = best(lambda: newton_iteration(solid), 2)
            solid.solve(u_b)  # back to a consistent state and factorisation
        # The steady loop: two steps to settle (the first refreshes the tangent the big
        # initial solve left behind, the second gives the predictor a history to
        # extrapolate), then time enough steps to include the occasional tangent refresh.
        solid.solve(u_b + d)
        solid.solve(u_b + 2 * d)
        steps, its = 40 if reuse else 3, []
        t = time.perf_counter()
        for k in range(3, steps + 3):
            solid.solve(u_b + k * d)
            its.append(solid.newton_iterations)
        row["reuse" if reuse else "fresh"] = ((time.perf_counter() - t) / steps, np.mean(its))
    return row


def main(ns):
    if comm.rank == 0:
        print(f"solid benchmark on {comm.size} rank(s); times in ms; re-solve after a 1e-4 r "
              "boundary increment (Newton iterations in brackets, the predictor counted)")
        print(f"{'n':>4} {'P':>2} {'dofs':>8} {'residual':>9} {'Newton it':>10} "
              f"{'re-solve':>15} {'re-solve reuse':>15} {'reuse/residual':>15}")
    for n in ns:
        for degree in (1, 2):
            r = run(n, degree)
            if comm.rank == 0:
                ratio = r["reuse"][0] / r["res"]
                print(f"{n:4d} {degree:2d} {r['dofs']:8d} {1e3 * r['res']:9.2f} "
                      f"{1e3 * r['newton']:10.1f} {1e3 * r['fresh'][0]:10.1f} ({r['fresh'][1]:.1f})"
                      f" {1e3 * r['reuse'][0]:10.2f} ({r['reuse'][1]:.1f}) {ratio:15.2f}",
                      flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [64, 128, 256])

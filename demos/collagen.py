# # A collagen fibril relaxing in saline: the seed's showcase
#
# The cross-section of a collagen fibril, a disk of radius $r = 0.2$ cm in a 1 cm periodic box
# of NaCl solution, is squeezed by 10% across its top and bottom caps,
#
# $$ x(s, 0) = X(s) + \lambda\,[0,\ r \sin s]^T, \qquad
#    \lambda = -\tfrac{1}{10} \text{ where } |X_2 - \tfrac12|/r \ge 1/\sqrt2,\ 0 \text{ otherwise}, $$
#
# and let go. The fibril is a generalised Neo-Hookean solid,
# $\psi = \frac{\mu}{2}(\bar I_1 - 3) + \frac{\kappa}{2}(J - 1)^2$, solved quasistatically by
# Newton at every step; the fluid is the seed's collocated spectral Navier-Stokes scheme; the
# two exchange boundary forces through Peskin's delta function. Table 1 gives the five
# solutions (density, viscosity) and the fibril's modulus in each.
#
# `make demo` runs the whole study (`fsi study collagen`, with figures). This script runs it
# in-process, so it also runs under `mpirun -n 2` (the solid's mesh is distributed);
# `FSI_DEMO_QUICK=1` runs cases I and V briefly on a coarse grid.

# +
import logging
import os
import tempfile

from mpi4py import MPI

from fsi.runner import run_case
from fsi.studies import collagen
from fsi.studies.batch import summary_table

logging.basicConfig(format="%(message)s")  # fsi's warnings as plain lines, the same all through

quick = os.environ.get("FSI_DEMO_QUICK") == "1"
# One folder for all ranks (under mpirun): rank 0 makes it and tells the others.
comm = MPI.COMM_WORLD
out = os.environ.get("FSI_DEMO_OUT") or comm.bcast(tempfile.mkdtemp(prefix="fsi-collagen-") if comm.rank == 0 else None)
# -

# ## The cases
#
# `collagen.cases()` turns Table 1 into five validated cases in CGS units; `--set`-style
# overrides change any value.

# +
overrides = ["fluid.n=32", "time.t_end=0.05e-3", "output.fields=false"] if quick else []
cases = collagen.cases(quick=quick, overrides=overrides)
if quick:
    cases = [c for c in cases if c.name in ("I", "V")]
summaries = [run_case(c, f"{out}/{c.name}") for c in cases]
# -

# ## Summary
#
# Stiffer fibrils oscillate faster: the period scales like $r\sqrt{\rho/E}$.

# +
if comm.rank == 0:
    print(summary_table(summaries))
    print(f"output in {out}")
# -

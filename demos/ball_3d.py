# # A soft ball in a periodic box: the same loop in 3D
#
# Nothing in the Lai-Peskin loop knows the dimension: the fluid is a periodic $n^3$ grid, the
# delta function is a product of three 1D kernels, and the solid is a tetrahedral gmsh ball
# with the seed's generalised Neo-Hookean energy (no plane-strain embedding in 3D). The ball,
# squeezed by 10% along $x_2$ ($u = (0, \lambda (X_2 - c_2), 0)$, $\lambda = -1/10$), springs back and
# oscillates, damped by the fluid.
#
# Run: `python demos/ball_3d.py`, or `mpirun -n 2 python demos/ball_3d.py` (the solid's mesh
# is distributed); `FSI_DEMO_QUICK=1` for a few steps on a coarse grid.

# +
import logging
import os
import tempfile

from mpi4py import MPI

from fsi import config as cfg
from fsi.io import read_series
from fsi.runner import run_case

logging.basicConfig(format="%(message)s")  # fsi's warnings as plain lines, the same all through

quick = os.environ.get("FSI_DEMO_QUICK") == "1"
# One folder for all ranks (under mpirun): rank 0 makes it and tells the others.
comm = MPI.COMM_WORLD
out = os.environ.get("FSI_DEMO_OUT") or comm.bcast(tempfile.mkdtemp(prefix="fsi-ball-") if comm.rank == 0 else None)
# -

# ## The case
#
# `fsi case ball`'s: Table 1's case I materials (water, E = 2.138 MPa) in a 1 cm box; a coarse
# grid is enough to see the dynamics. (`fsi case cylinder` is the same for a short fibre
# segment, its axis along $x_3$.)

# +
data = cfg.TEMPLATES["ball"]
quick_settings = ["fluid.n=16", "time.t_end=1e-5", "output.fields=false", "output.snapshot_times=[0.0]"]
case = cfg.case_from_dict(cfg.apply_overrides(data, quick_settings if quick else []))
summary = run_case(case, out)
# -

# ## The result
#
# The strain energy flows into the fluid's kinetic energy and back, and is lost to viscosity.

# +
if comm.rank == 0:
    s = read_series(f"{out}/series.csv")
    print(f"{summary['markers']} markers, {summary['steps']} steps: E/E0 at the end {s['energy_ratio'][-1]:.4f}, "
          f"energy budget error {abs(s['budget_error']).max():.2e}")
# -

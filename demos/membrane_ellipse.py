# # The spring-membrane ellipse: the classic immersed-boundary benchmark
#
# A closed elastic curve of zero-rest-length springs, stretched into a thin ellipse with
# semi-axes $a = 7/20$ and $b = 5/28$, sits in a periodic unit box of viscous fluid at rest
# (IBAMR's set-up: $\rho = 1$, $\mu = 0.01$, stiffness $K = 1$). The membrane's energy
#
# $$ E = \frac{K}{2} \sum_a \frac{|X_{a+1} - X_a|^2}{\Delta s} $$
#
# pulls it inwards everywhere, but the fluid is incompressible: the enclosed area
# $\pi a b = \pi/16$ cannot change, so the curve oscillates about the circle of radius
# $\sqrt{ab} = 1/4$, the viscosity damping it (at IBAMR's end time, t = 0.55, it is still
# swinging: its shape mode has changed sign). The same Lai-Peskin loop as the collagen study
# carries it: only the structure differs (a few lines of numpy instead of the FE solid).
#
# Run: `python demos/membrane_ellipse.py` (a few seconds; `FSI_DEMO_QUICK=1` for a shorter run),
# under MPI as `mpirun -n 2 python demos/membrane_ellipse.py`.

# +
import logging
import math
import os
import tempfile

import numpy as np
from mpi4py import MPI

from fsi import config as cfg
from fsi.io import read_series
from fsi.runner import run_case

logging.basicConfig(format="%(message)s")  # fsi's warnings as plain lines, the same all through

quick = os.environ.get("FSI_DEMO_QUICK") == "1"
# -

# ## The case
#
# One section per concern, as in a case file; `dt = "auto"` takes a safety factor times the
# explicit coupling's stability scale $\sqrt{\rho h^3 / (K \ell)}$.

# +
case = cfg.case_from_dict({
    "name": "membrane",
    "fluid": {"n": 32 if quick else 128, "density": 1.0, "viscosity": 0.01},
    "solid": {"kind": "membrane", "centre": [0.5, 0.5], "semi_axes": [7 / 20, 5 / 28], "stiffness": 1.0},
    "time": {"t_end": 0.05 if quick else 0.55},
    "output": {"fields": False, "snapshot_times": [], "progress_seconds": 5.0},
})
# One folder for all ranks (under mpirun): rank 0 makes it and tells the others.
comm = MPI.COMM_WORLD
out = os.environ.get("FSI_DEMO_OUT") or comm.bcast(tempfile.mkdtemp(prefix="fsi-membrane-") if comm.rank == 0 else None)
summary = run_case(case, out)
# -

# ## The result
#
# The mean radius $\sqrt{A/\pi}$ measures the leak through the membrane; the shape mode
# (the boundary's quadrupole) measures how round it has become.

# +
if comm.rank == 0:  # rank 0 writes the series (and reads it here)
    series = read_series(f"{out}/series.csv")
    radius = math.sqrt(series["area"][-1] / math.pi)
    print(f"t = {series['t'][-1]:.3f}: mean radius {radius:.5f} (area-preserving value 0.25), "
          f"shape mode {series['shape'][-1]:+.4f} (started at {series['shape'][0]:+.4f})")
    power = np.abs(series["power_structure"] + series["power_fluid"])
    print(f"power identity: max |P_structure + P_fluid| / max |P| = "
          f"{np.max(power) / np.max(np.abs(series['power_fluid'])):.1e}")
# -

# # Your own strain energy: a Gent disk
#
# The solid in `fsi` is defined by one function: the strain energy density
# $\psi(F)$ per reference volume, a UFL expression of the deformation gradient
# $F = I + \nabla u$ (in 2D embedded as a $3\times3$ tensor with $F_{33} = 1$:
# plane strain). The first Piola stress $P = \partial\psi/\partial F$, the weak
# form $\int_{\Omega_0} P : \nabla v \, dX = 0$ and its Newton tangent are all
# derived from $\psi$ by UFL; nothing is written by hand.
#
# Here we drop in the compressible Gent energy, which stiffens as the first
# invariant approaches a limit (finite chain extensibility):
#
# $$\psi = -\frac{\mu J_m}{2} \ln\Big(1 - \frac{\bar I_1 - 3}{J_m}\Big)
#          + \frac{\kappa}{2}(J - 1)^2, \qquad \bar I_1 = J^{-2/3}\,\mathrm{tr}(F^T F).$$
#
# For $J_m \to \infty$ it is the seed's Neo-Hookean. We squeeze a disk by 10 % in
# $y$ through its boundary (as the immersed-boundary coupling does), compare the
# boundary forces with the Neo-Hookean ones, and check Newton's third law: the
# reactions sum to zero. Last, the Gent disk relaxes in water in a coupled run.
#
# Run: `python demos/user_energy.py` (or under `mpirun -n 2`); `FSI_DEMO_QUICK=1`
# for a coarse mesh (a second or two).

# +
import logging
import os

import numpy as np
import ufl
from mpi4py import MPI

from fsi.solid import Material, NeoHookean, QuasiStaticSolid, disk_mesh

logging.basicConfig(format="%(message)s")  # fsi's warnings as plain lines, the same all through

quick = os.environ.get("FSI_DEMO_QUICK", "0") == "1"
E, nu = 2.138e7, 0.27  # collagen, case I of the seed (dyn/cm^2)
ref = NeoHookean(E=E, nu=nu)
mu, kappa, Jm = ref.mu, ref.kappa, 3.0
# -

# The user's material: one function of F.

# +
def gent(F):
    J = ufl.det(F)
    I1bar = J ** (-2.0 / 3.0) * ufl.tr(F.T * F)
    return -mu * Jm / 2 * ufl.ln(1 - (I1bar - 3) / Jm) + kappa / 2 * (J - 1) ** 2


materials = {"gent": Material(psi=gent, name="gent", modulus=mu), "neo-hookean": ref}
# -

# Mesh, boundary data and solves.

# +
mesh = disk_mesh(centre=(0.5, 0.5), radius=0.2, spacing=1 / 32 if quick else 1 / 256,
                 comm=MPI.COMM_WORLD)
rank0 = MPI.COMM_WORLD.rank == 0
results = {}
for name, material in materials.items():
    solid = QuasiStaticSolid(mesh, material, degree=1)
    X = solid.boundary_points
    u_b = np.zeros_like(X)
    u_b[:, 1] = -0.1 * (X[:, 1] - 0.5)  # the smooth variant of the seed's squeeze
    F = solid.solve(u_b)
    results[name] = F
    energy = solid.strain_energy()  # collective: every rank calls it
    if rank0:
        print(f"{name:12s} energy {energy:.6e} erg/cm, Newton its "
              f"{solid.newton_iterations}, |sum F| / max|F| = "
              f"{np.abs(F.sum(axis=0)).max() / np.abs(F).max():.1e}")
# -

# Gent stiffens with stretch, so it needs larger holding forces than Neo-Hookean
# for the same squeeze; both balance exactly.

# +
ratio = np.linalg.norm(results["gent"]) / np.linalg.norm(results["neo-hookean"])
if rank0:
    print(f"|F_gent| / |F_neo-hookean| = {ratio:.4f}")
for F in results.values():
    assert np.abs(F.sum(axis=0)).max() <= 1e-8 * np.abs(F).max()
assert ratio > 1.0
# -

# ## The same energy in a coupled run
#
# `run_case` takes the material in place of the case's `solid.material`: the Gent disk,
# pre-squeezed, relaxing in water (the collagen study's case I otherwise). The case's
# `solid.E`, `solid.nu` set the automatic time step (the wave speed): for Gent they are its
# small-strain values. What the solid gives, the fluid receives, every step.

# +
import tempfile  # noqa: E402

from fsi import config as cfg  # noqa: E402
from fsi.io import read_series  # noqa: E402
from fsi.runner import run_case  # noqa: E402
from fsi.studies import collagen  # noqa: E402

comm = MPI.COMM_WORLD
out = os.environ.get("FSI_DEMO_OUT") or comm.bcast(tempfile.mkdtemp(prefix="fsi-gent-") if rank0 else None)
data = collagen.case_data(collagen.TABLE1[0])
data["fluid"]["n"] = 32 if quick else 128
data["time"]["t_end"] = 2e-5 if quick else 0.3e-3
data["output"] = {"fields": False, "snapshot_times": []}
summary = run_case(cfg.case_from_dict(data), f"{out}/gent", material=materials["gent"])
if rank0:
    s = read_series(f"{out}/gent/series.csv")
    power = np.max(np.abs(s["power_structure"] + s["power_fluid"])) / np.max(np.abs(s["power_fluid"]))
    print(f"coupled Gent disk: {summary['steps']} steps, E/E0 at the end {s['energy_ratio'][-1]:.4f}, "
          f"power identity to {power:.1e}")
    assert power < 1e-10
# -

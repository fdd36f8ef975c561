"""The hyperelastic solid (seed section 2.2): UFL energies, gmsh meshes, PETSc SNES.

    from fsi.solid import disk_mesh, NeoHookean, QuasiStaticSolid
    mesh = disk_mesh(centre=(0.5, 0.5), radius=0.2, spacing=h)
    solid = QuasiStaticSolid(mesh, NeoHookean(E=2.138e7, nu=0.27), degree=1)
    X = solid.boundary_points          # (M, dim) reference coordinates, fixed order
    F = solid.solve(u_b)               # u_b (M, dim) -> reaction forces (M, dim)
    solid.strain_energy()
"""

from fsi.solid.materials import (HolzapfelGasserOgden, Material, MooneyRivlin, NeoHookean,
                                 SaintVenantKirchhoff, elastic_moduli, make_material)
from fsi.solid.meshes import (SolidMesh, ball_mesh, cylinder_mesh, disk_mesh, ellipse_mesh,
                              load_mesh, polygon_mesh)
from fsi.solid.solver import QuasiStaticSolid, cauchy_stress, check_material, von_mises

__all__ = ["HolzapfelGasserOgden", "Material", "MooneyRivlin", "NeoHookean", "QuasiStaticSolid",
           "SaintVenantKirchhoff", "SolidMesh", "ball_mesh", "cylinder_mesh", "disk_mesh",
           "cauchy_stress", "check_material", "elastic_moduli", "ellipse_mesh", "load_mesh", "make_material", "polygon_mesh",
           "von_mises"]

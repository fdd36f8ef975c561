"""Solid fields for ParaView (XDMF, and VTX where dolfinx has ADIOS2) and matplotlib (plot
data gathered to rank 0)."""

from pathlib import Path

import dolfinx
import numpy as np
from dolfinx import fem
from dolfinx.io import XDMFFile

from fsi.solid import compat
from fsi.solid.solver import cauchy_stress, von_mises


class _Fields:
    """Displacement on the mesh's P1 nodes; per cell the Cauchy stress's six components and von
    Mises.

    P1 and DG0 because XDMF writes only fields matching the mesh geometry (or cell data) at
    both dolfinx versions; the stress as scalars because dolfinx 0.5.2's XDMF writes a DG0
    (3, 3) tensor on a 2D mesh as node data, one cell's value at each node, none of them its
    own (measured). The whole tensor also in 2D: plane strain has sigma_zz != 0, which von
    Mises (and a pressure) computed from the file need. The expressions are compiled once.
    """

    COMPONENTS = ("xx", "yy", "zz", "xy", "xz", "yz")

    def __init__(self, solid):
        msh, dim = solid.mesh.mesh, solid.dim
        self.solid = solid
        self.u1 = fem.Function(compat.function_space(msh, "Lagrange", 1, (dim,)),
                               name="displacement")
        W = compat.function_space(msh, "DG", 0, (3, 3))
        S = compat.function_space(msh, "DG", 0)
        self._sigma = fem.Function(W)
        self.stress = [fem.Function(S, name=f"stress_{c}") for c in self.COMPONENTS]
        self.vm = fem.Function(S, name="von_mises")
        # Each component copied from the tensor (one expression, not six): S's dof of a cell
        # takes W's block of the same cell.
        self._pick = [3 * "xyz".index(c[0]) + "xyz".index(c[1]) for c in self.COMPONENTS]
        tdim = msh.topology.dim
        cells = msh.topology.index_map(tdim).size_local + msh.topology.index_map(tdim).num_ghosts
        self._from = np.empty(cells, dtype=np.int64)
        self._from[compat.adjacency_array(S.dofmap.list, cells)[:, 0]] = compat.adjacency_array(W.dofmap.list,
                                                                                             cells)[:, 0]
        sig3 = cauchy_stress(solid.material, solid.u)
        self._sig = compat.expression(sig3, compat.interpolation_points(W))
        self._vm = compat.expression(von_mises(sig3), compat.interpolation_points(S))

    @property
    def cell_fields(self):
        return [*self.stress, self.vm]

    def update(self):
        self.u1.interpolate(self.solid.u)
        self._sigma.interpolate(self._sig)
        sig = self._sigma.x.array.reshape(-1, 9)[self._from]
        for f, k in zip(self.stress, self._pick):
            f.x.array[:] = sig[:, k]
        self.vm.interpolate(self._vm)


def _fields(solid):
    """The solid's output fields, built once a solid (spaces, JIT-compiled expressions) and
    shared by the field files and the plot data."""
    if getattr(solid, "_output_fields", None) is None:
        solid._output_fields = _Fields(solid)
    return solid._output_fields


class SolidOutput:
    """An XDMF file opened once; ``write(t)`` appends the solid's fields at time t. Where
    dolfinx has ADIOS2 (Debian 13's does, Debian 12's does not) they also go to VTX folders
    beside it (VTX wants one element a file): ``<stem>_displacement.bp`` and ``<stem>_cells.bp``
    (the stress components and von Mises)."""

    def __init__(self, solid, path):
        self.solid = solid
        self.fields = f = _fields(solid)
        self.file = XDMFFile(solid.comm, str(path), "w")
        self.vtx = []
        try:
            self.file.write_mesh(solid.mesh.mesh)
            if dolfinx.common.has_adios2:
                from dolfinx.io import VTXWriter

                p = Path(path)
                for name, funcs in (("displacement", [f.u1]), ("cells", f.cell_fields)):
                    self.vtx.append(VTXWriter(solid.comm, str(p.with_name(f"{p.stem}_{name}.bp")), funcs))
        except Exception:
            self.close()  # no file left open half-written
            raise

    def write(self, t):
        self.fields.update()
        f = self.fields
        for func in (f.u1, *f.cell_fields):
            self.file.write_function(func, float(t))
        for w in self.vtx:
            w.write(float(t))

    def close(self):
        self.file.close()
        for w in self.vtx:
            w.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def plot_data(solid):
    """{"points": (Nv, 2) deformed, "triangles": (Nc, 3), "von_mises": (Nc,)} on rank 0
    (None elsewhere). Vertices are numbered by the mesh's input (gmsh) node index, triangles
    ordered by theirs: the same arrays on any number of ranks."""
    if solid.dim != 2:
        raise ValueError("plot_data is for 2D solids")
    f = _fields(solid)
    f.update()
    msh = solid.mesh.mesh
    n_cells = msh.topology.index_map(2).size_local
    n_all = n_cells + msh.topology.index_map(2).num_ghosts
    geo = compat.adjacency_array(msh.geometry.dofmap, n_all)[:n_cells, :3]
    v1 = compat.adjacency_array(f.u1.function_space.dofmap.list, n_all)[:n_cells]
    s0 = compat.adjacency_array(f.vm.function_space.dofmap.list, n_all)[:n_cells, 0]
    # P1 dofs and geometry nodes follow the same reference-vertex order in a cell.
    x_def = np.zeros((len(msh.geometry.x), 2))
    u1 = f.u1.x.array.reshape(-1, 2)
    x_def[geo.ravel()] = msh.geometry.x[geo.ravel(), :2] + u1[v1.ravel()]
    gid = np.asarray(msh.geometry.input_global_indices, dtype=np.int64)
    local = (gid[geo], x_def[geo.ravel()].reshape(-1, 3, 2), f.vm.x.array[s0])
    parts = solid.comm.gather(local, root=0)
    if solid.comm.rank != 0:
        return None
    tri_g = np.concatenate([p[0] for p in parts])
    xy = np.concatenate([p[1] for p in parts]).reshape(-1, 2)
    vm = np.concatenate([p[2] for p in parts])
    nodes, inverse = np.unique(tri_g.ravel(), return_inverse=True)
    points = np.zeros((len(nodes), 2))
    points[inverse] = xy
    # The triangles in an order of their own, not the partition's: each from its least vertex
    # (its orientation kept), then by their vertices.
    tri = inverse.reshape(-1, 3).astype(np.int64)
    tri = np.take_along_axis(tri, (np.argmin(tri, axis=1)[:, None] + np.arange(3)) % 3, axis=1)
    order = np.lexsort(tri.T[::-1])
    return {"points": points, "triangles": tri[order], "von_mises": vm[order]}

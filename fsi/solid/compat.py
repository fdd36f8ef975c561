"""Everything that differs between dolfinx 0.5 (Debian 12) and 0.9 (Debian 13).

One module, few branches: each helper tests for the newer API by feature (not by
version number) and falls back to the older one. Written against dolfinx's own
sources at both tags. The rest of ``fsi.solid`` calls only these helpers for the
APIs listed here; everything else it uses is the same at both tags
(``fem.petsc.assemble_*``/``create_*``, ``fem.dirichletbc``,
``fem.locate_dofs_topological``, ``mesh.exterior_facet_indices``, ``io.XDMFFile``).
"""

import contextlib
import inspect
import logging

import numpy as np
from dolfinx import fem
from dolfinx import __version__ as DOLFINX_VERSION  # noqa: F401  (re-exported for reports)
from dolfinx.io import gmshio

# 0.9: fem.functionspace(mesh, (family, degree, shape)); 0.5: FunctionSpace,
# VectorFunctionSpace, TensorFunctionSpace with a (family, degree) tuple.
_NEW_SPACES = hasattr(fem, "functionspace")


def function_space(mesh, family, degree, shape=()):
    """A Lagrange/DG space of scalars (shape ()), vectors (d,) or tensors (d, d) (0.5 compiles a
    new element: quietly, as a form)."""
    shape = tuple(shape)
    with _quiet_compiler():
        if _NEW_SPACES:
            return fem.functionspace(mesh, (family, degree, shape) if shape else (family, degree))
        if len(shape) == 0:
            return fem.FunctionSpace(mesh, (family, degree))
        if len(shape) == 1:
            return fem.VectorFunctionSpace(mesh, (family, degree), dim=shape[0])
        return fem.TensorFunctionSpace(mesh, (family, degree), shape=shape)


def petsc_vector(u):
    """The PETSc Vec sharing memory with a Function's dof array."""
    x = u.x
    return x.petsc_vec if hasattr(x, "petsc_vec") else u.vector


def interpolation_points(V):
    """Reference points at which V's element interpolates (method in 0.5, property later)."""
    ip = V.element.interpolation_points
    return ip() if callable(ip) else ip


# The C compiler's flags for the generated kernels: dolfinx's own (-O2 -g0) and
# -fno-math-errno, which lets sqrt and pow be inlined and vectorised (errno is the only thing
# it drops; results are bitwise the same). Measured at n = 128 (19 488 dofs), dolfinx 0.5:
# a residual assembly 2.26 -> 1.52 ms; on 0.9 no change either way (its kernels were already
# as fast). -ffast-math would change results and NaN semantics: not used.
JIT_FLAGS = ["-O2", "-g0", "-fno-math-errno"]


def _jit(callable_):
    """The keyword of ``callable_`` that takes jit options (0.5: jit_params, 0.9: jit_options)."""
    names = inspect.signature(callable_).parameters
    key = "jit_options" if "jit_options" in names else "jit_params"
    return {key: {"cffi_extra_compile_args": list(JIT_FLAGS)}}


@contextlib.contextmanager
def _quiet_compiler():
    """A new form's compile without its chatter: distutils (under cffi) sets the root logger to
    INFO and logs each gcc command line there, so a user's own script saw them among its output
    (the CLI filters them itself). Its root-logger messages below WARNING are dropped while it
    compiles, and the root logger's level is put back after."""
    root = logging.getLogger()
    level, drop = root.level, lambda record: record.levelno >= logging.WARNING
    root.addFilter(drop)
    try:
        yield
    finally:
        root.removeFilter(drop)
        root.setLevel(level)


def form(ufl_form):
    """fem.form with :data:`JIT_FLAGS`."""
    with _quiet_compiler():
        return fem.form(ufl_form, **_jit(fem.form))


def expression(expr, points):
    """fem.Expression with :data:`JIT_FLAGS`."""
    with _quiet_compiler():
        return fem.Expression(expr, points, **_jit(fem.Expression.__init__))


def eval_expression(expr, mesh, cells):
    """Values of a compiled Expression on cells: (ncells, npoints * value_size)."""
    cells = np.asarray(cells, dtype=np.int32)
    if "mesh" in inspect.signature(expr.eval).parameters:  # 0.8+: eval(mesh, entities)
        return expr.eval(mesh, cells)
    return expr.eval(cells)


def adjacency_array(adj, num_rows):
    """A fixed-width adjacency (dofmap.list, geometry.dofmap) as a 2D int array.

    0.9 stores these as 2D numpy arrays already; 0.5 as an AdjacencyList.
    """
    if isinstance(adj, np.ndarray):
        return adj.reshape(num_rows, -1)
    return np.asarray(adj.array).reshape(num_rows, -1)


def model_to_mesh(model, comm, rank, gdim):
    """(mesh, cell_tags, facet_tags) from a gmsh model on ``rank``, partitioned the same way
    every time (:func:`repeatable_partitioner`).

    0.5 and 0.9 return a 3-tuple; later versions a MeshData named tuple. 0.9 takes a
    ``partitioner``; 0.5 hard-wires ``create_mesh``'s default, so it is swapped for the call.
    """
    if comm.size == 1:
        res = gmshio.model_to_mesh(model, comm, rank, gdim=gdim)
    elif "partitioner" in inspect.signature(gmshio.model_to_mesh).parameters:
        res = gmshio.model_to_mesh(model, comm, rank, gdim=gdim, partitioner=repeatable_partitioner())
    else:
        import functools

        original = gmshio.create_mesh
        gmshio.create_mesh = functools.partial(original, partitioner=repeatable_partitioner())
        try:
            res = gmshio.model_to_mesh(model, comm, rank, gdim=gdim)
        finally:
            gmshio.create_mesh = original
    if hasattr(res, "facet_tags"):
        return res.mesh, res.cell_tags, res.facet_tags
    return tuple(res)[:3]


def repeatable_partitioner():
    """A cell partitioner giving the same partition on every call, so that a run and its
    resumed continuation (or two runs) on the same ranks are bitwise equal: dolfinx's SCOTCH
    partitioner does not (measured on 0.5.2: a new partition of the same mesh each call, even
    on one rank with its fixed seed). When one rank holds the whole dual graph (a mesh made by
    gmsh on one rank), the cells in reverse Cuthill-McKee order are cut into equal chunks, and
    each cell is ghosted to the ranks owning its dual-graph neighbours; otherwise dolfinx's
    default graph partitioner is used.
    """
    from dolfinx import cpp, graph
    from mpi4py import MPI

    default = graph.partitioner()

    def partition(comm, nparts, g, ghosting):
        comm = comm if isinstance(comm, MPI.Comm) else MPI.COMM_WORLD
        n = g.num_nodes
        if comm.allreduce(int(n > 0), op=MPI.SUM) > 1:
            return default(comm, nparts, g, ghosting)
        if n == 0:
            return cpp.graph.AdjacencyList_int32(np.zeros(0, np.int32), np.zeros(1, np.int32))
        import scipy.sparse as sp
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        offsets, cols = np.asarray(g.offsets, dtype=np.int64), np.asarray(g.array, dtype=np.int64)
        rows = np.repeat(np.arange(n), np.diff(offsets))
        adj = sp.csr_matrix((np.ones(len(cols), np.int8), (rows, cols)), shape=(n, n))
        order = reverse_cuthill_mckee(adj, symmetric_mode=True)
        owner = np.empty(n, dtype=np.int64)
        owner[order] = np.arange(n) * nparts // n
        if not ghosting:
            return cpp.graph.AdjacencyList_int32(owner.astype(np.int32), np.arange(n + 1, dtype=np.int32))
        # The owner first, then the ranks that need the cell as a ghost.
        other = owner[cols] != owner[rows]
        ghost = np.unique(np.column_stack([rows[other], owner[cols[other]]]), axis=0)
        entries = np.concatenate([np.column_stack([np.arange(n), np.full(n, -1)]), ghost])
        key = np.lexsort((entries[:, 1], entries[:, 0]))
        entries = entries[key]
        data = np.where(entries[:, 1] < 0, owner[entries[:, 0]], entries[:, 1])
        counts = np.bincount(entries[:, 0], minlength=n)
        offs = np.concatenate([[0], np.cumsum(counts)])
        return cpp.graph.AdjacencyList_int32(data.astype(np.int32), offs.astype(np.int32))

    return cpp.mesh.create_cell_partitioner(partition)

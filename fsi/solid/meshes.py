"""Solid meshes from gmsh: built on rank 0, distributed by dolfinx, facets tagged.

Every builder returns a :class:`SolidMesh` (the dolfinx mesh plus its cell and facet
tags; it forwards attribute access to the dolfinx mesh, so ``m.geometry`` and
``m.comm`` work). Boundary facet tags: 1 for a closed curve/surface (disk, ellipse,
ball); the cylinder tags its side 1, its ends 2 (at the centre - length/2 along the
axis) and 3; a polygon tags edge i (from vertex i to i+1) as i + 1.
"""

import contextlib
import io
import itertools
import math
import os
import tempfile

import numpy as np
from mpi4py import MPI

from fsi.errors import ConfigError
from fsi.solid import compat


class SolidMesh:
    """A dolfinx mesh with its gmsh physical tags."""

    def __init__(self, mesh, cell_tags=None, facet_tags=None):
        self.mesh = mesh
        self.cell_tags = cell_tags
        self.facet_tags = facet_tags

    @property
    def dim(self):
        return self.mesh.geometry.dim

    def __getattr__(self, name):  # only called for names not found on SolidMesh
        return getattr(self.__dict__["mesh"], name)


_CURVED = ("has curved cells (a degree-{order} geometry, e.g. gmsh's Mesh.ElementOrder = {order}): fsi's solid "
           "takes straight-sided ones (order 1)")


def as_solid_mesh(mesh):
    if not isinstance(mesh, SolidMesh):
        if not (hasattr(mesh, "topology") and hasattr(mesh, "geometry")):
            raise ConfigError(f"mesh must be a dolfinx mesh or an fsi.solid SolidMesh (e.g. disk_mesh(...)), "
                              f"got {type(mesh).__name__}")
        mesh = SolidMesh(mesh)
    problem = cell_problem(mesh.mesh.topology.cell_type.name, mesh.mesh.topology.dim, mesh.mesh.geometry.dim)
    if problem:
        raise ConfigError(f"the solid's mesh {problem}")
    order = mesh.mesh.geometry.cmap.degree
    if order != 1:  # under a P1 displacement its curved cells fail the patch test (1.2% off, measured)
        raise ConfigError(f"the solid's mesh {_CURVED.format(order=order)}")
    return mesh


def cell_problem(cell, tdim, gdim):
    """What is wrong with a solid mesh of ``cell``s (a name: "triangle", ...) of dimension
    ``tdim`` in ``gdim``-D space (None: nothing). The solid fills its region with simplices: a
    quadrilateral's Q1 field has no constant F, which the solver's one-point quadrature and
    its output assume."""
    if tdim == 2 and gdim == 3:
        return ("has 2D cells in 3D space: a 3D solid needs tetrahedra (gmsh: generate(3)), and a 2D one lies "
                "in the plane z = 0")
    if tdim != gdim or tdim not in (2, 3):
        return (f"has {tdim}D cells in {gdim}D space: the solid needs cells that fill its region "
                f"(triangles in 2D, tetrahedra in 3D)")
    if cell not in ("triangle", "tetrahedron"):
        return f"has {cell} cells: fsi's solid takes {'triangles' if tdim == 2 else 'tetrahedra'}"
    return None


def _positive(name, value):
    try:  # a number, not a string or a bool that float() would take
        ok = not isinstance(value, (str, bytes, bool, np.bool_)) and math.isfinite(float(value)) and float(value) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(f"mesh parameter {name} = {value!r} must be a positive number")
    return float(value)


def _point(name, value, dim):
    # Numbers, not strings or bools (which a float conversion would take) nor nested lists.
    raw = np.asarray(value, dtype=object)
    items = [value] if isinstance(value, str) or raw.ndim > 1 else list(raw.ravel())
    ok = all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
             for x in items)
    p = np.array(items, dtype=float) if ok else np.array([np.nan])
    if p.size != dim or not np.all(np.isfinite(p)):
        raise ConfigError(f"mesh parameter {name} = {value!r} must be {dim} finite numbers")
    return p


@contextlib.contextmanager
def _gmsh_session():
    import gmsh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("fsi")
        yield gmsh
    finally:
        gmsh.finalize()


def _build(comm, gdim, build, size):
    """Run ``build(gmsh)`` on rank 0 (it meshes the model at element sizes up to ``size``),
    check the sizes, then distribute."""
    comm = MPI.COMM_WORLD if comm is None else comm
    if comm.rank == 0:
        with _gmsh_session() as gmsh:
            error = None
            try:
                build(gmsh)
                _check_sizes(gmsh, gdim, size)
            except Exception as e:  # noqa: BLE001  (re-raised on every rank below)
                error = f"gmsh failed: {e}"
            comm.bcast(error, root=0)
            if error:
                raise ConfigError(error)
            mesh, ct, ft = compat.model_to_mesh(gmsh.model, comm, 0, gdim)
    else:
        error = comm.bcast(None, root=0)
        if error:
            raise ConfigError(error)
        mesh, ct, ft = compat.model_to_mesh(None, comm, 0, gdim)
    return SolidMesh(mesh, ct, ft)


def _check_sizes(gmsh, dim, size):
    """gmsh's mesher may leave a region far coarser than asked (measured: a disk of radius 0.2 at
    spacing 2e-4 came back as its boundary's triangulation, edges 0.3 long): refused."""
    _, cell_nodes = gmsh.model.mesh.getElementsByType(2 if dim == 2 else 4)  # triangles, tetrahedra
    if not len(cell_nodes):
        raise RuntimeError("it made no cells")
    tags, xyz, _ = gmsh.model.mesh.getNodes()
    pos = np.zeros((int(tags.max()) + 1, 3))
    pos[tags] = xyz.reshape(-1, 3)
    cells = pos[cell_nodes.reshape(-1, dim + 1)]
    longest = max(float(np.linalg.norm(cells[:, i] - cells[:, j], axis=1).max())
                  for i, j in itertools.combinations(range(dim + 1), 2))
    if longest > 4 * size:
        raise RuntimeError(f"its longest edge is {longest:.3g}, {longest / size:.0f} times the spacing {size:g} asked "
                           f"for: the mesher did not fill the interior (gmsh fails so at very fine spacings; a "
                           f"coarser spacing, or a graded interior_spacing, meshes)")


def _grade(gmsh, curves_or_surfaces, dim, spacing, interior_spacing):
    """Mesh size = spacing at the boundary, growing linearly to interior_spacing."""
    if interior_spacing is None or interior_spacing <= spacing:
        gmsh.option.setNumber("Mesh.MeshSizeMin", spacing)
        gmsh.option.setNumber("Mesh.MeshSizeMax", spacing)
        return
    f = gmsh.model.mesh.field
    dist = f.add("Distance")
    f.setNumbers(dist, "CurvesList" if dim == 2 else "SurfacesList", curves_or_surfaces)
    try:  # gmsh >= 4.11 renamed NumPointsPerCurve to Sampling
        f.setNumber(dist, "Sampling", 200)
    except Exception:  # noqa: BLE001
        f.setNumber(dist, "NumPointsPerCurve", 200)
    th = f.add("Threshold")
    f.setNumber(th, "InField", dist)
    f.setNumber(th, "SizeMin", spacing)
    f.setNumber(th, "SizeMax", interior_spacing)
    f.setNumber(th, "DistMin", 0.0)
    f.setNumber(th, "DistMax", 3.0 * (interior_spacing - spacing))  # growth rate 1/3
    f.setAsBackgroundMesh(th)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)


def ellipse_mesh(centre=(0.5, 0.5), semi_axes=(0.2, 0.18), spacing=0.01, interior_spacing=None,
                 comm=None):
    """A 2D ellipse (axes along x and y), boundary tag 1, boundary node spacing ~ ``spacing``.

    The boundary is split evenly into nodes (transfinite curves), so markers are
    nearly equispaced; ``interior_spacing`` > spacing grades the interior coarser.
    """
    c = _point("centre", centre, 2)
    a, b = (_positive("semi_axes", s) for s in np.ravel(semi_axes)[:2])
    h = _positive("spacing", spacing)
    hi = None if interior_spacing is None else _positive("interior_spacing", interior_spacing)
    # Ramanujan's perimeter; the quarter arcs get equal node counts.
    perimeter = math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))
    nq = max(2, int(round(perimeter / 4 / h)))

    def build(gmsh):
        g = gmsh.model.geo
        o = g.addPoint(c[0], c[1], 0)
        pts = [g.addPoint(c[0] + a, c[1], 0), g.addPoint(c[0], c[1] + b, 0),
               g.addPoint(c[0] - a, c[1], 0), g.addPoint(c[0], c[1] - b, 0)]
        arcs = []
        for i in range(4):
            p, q = pts[i], pts[(i + 1) % 4]
            major = pts[0] if a >= b else pts[1]
            arcs.append(g.addEllipseArc(p, o, major, q))
        loop = g.addCurveLoop(arcs)
        surf = g.addPlaneSurface([loop])
        g.synchronize()
        for arc in arcs:
            gmsh.model.mesh.setTransfiniteCurve(arc, nq + 1)
        gmsh.model.addPhysicalGroup(1, arcs, 1)
        gmsh.model.addPhysicalGroup(2, [surf], 1)
        _grade(gmsh, arcs, 2, h, hi)
        gmsh.model.mesh.generate(2)

    return _build(comm, 2, build, max(h, hi or h))


def disk_mesh(centre=(0.5, 0.5), radius=0.2, spacing=0.01, interior_spacing=None, comm=None):
    """A 2D disk, boundary tag 1, equispaced boundary nodes at about ``spacing``."""
    r = _positive("radius", radius)
    return ellipse_mesh(centre, (r, r), spacing, interior_spacing, comm)


def _polygon_problem(v):
    """Why the closed polyline through the vertices v (n, 2) bounds no simple polygon (None: it does)."""
    n, a, b = len(v), v, np.roll(v, -1, axis=0)  # edge i runs from a[i] to b[i]
    scale = float(np.ptp(v, axis=0).max())
    if np.any(np.linalg.norm(b - a, axis=1) <= 1e-12 * scale):
        return "two consecutive vertices coincide"

    def side(q):  # [i, j]: which side of edge i's line the point q[j] is on (0: on it)
        e, r = (b - a)[:, None, :], q[None, :, :] - a[:, None, :]
        return e[..., 0] * r[..., 1] - e[..., 1] * r[..., 0]

    one_side = side(a) * side(b) > 0  # [i, j]: edge j wholly on one side of edge i's line
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    boxes_apart = np.any((lo[:, None, :] > hi[None, :, :]) | (lo[None, :, :] > hi[:, None, :]), axis=2)
    gap = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    meet = ~(one_side | one_side.T | boxes_apart) & (gap > 1) & (gap < n - 1)  # not the same or adjacent edges
    if np.any(meet):
        i, j = (int(k) for k in np.argwhere(meet)[0])
        return f"edges {i} and {j} (those from vertex {i} and from vertex {j}) cross or touch"
    area = 0.5 * float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
    if abs(area) <= 1e-12 * scale**2:
        return "they enclose no area (all on one line)"
    return None


def polygon_mesh(vertices, spacing, comm=None):
    """A 2D polygon (vertices counter-clockwise); edge i (vertex i to i+1) tagged i + 1."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.all(np.isfinite(v)):
        raise ConfigError(f"polygon vertices must be >= 3 finite 2D points, got {vertices!r}")
    problem = _polygon_problem(v)
    if problem:  # gmsh itself aborts the process on these
        raise ConfigError(f"polygon vertices {vertices!r}: {problem}; a simple polygon is required")
    h = _positive("spacing", spacing)

    def build(gmsh):
        g = gmsh.model.geo
        pts = [g.addPoint(x, y, 0, h) for x, y in v]
        lines = [g.addLine(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]
        surf = g.addPlaneSurface([g.addCurveLoop(lines)])
        g.synchronize()
        for i, line in enumerate(lines):
            gmsh.model.addPhysicalGroup(1, [line], i + 1)
        gmsh.model.addPhysicalGroup(2, [surf], 1)
        gmsh.model.mesh.generate(2)

    return _build(comm, 2, build, h)


def ball_mesh(centre=(0.5, 0.5, 0.5), radius=0.2, spacing=0.05, comm=None):
    """A 3D ball (gmsh OpenCASCADE), boundary tag 1."""
    c = _point("centre", centre, 3)
    r = _positive("radius", radius)
    h = _positive("spacing", spacing)

    def build(gmsh):
        vol = gmsh.model.occ.addSphere(c[0], c[1], c[2], r)
        gmsh.model.occ.synchronize()
        surfs = [s for _, s in gmsh.model.getBoundary([(3, vol)], oriented=False)]
        gmsh.model.addPhysicalGroup(2, surfs, 1)
        gmsh.model.addPhysicalGroup(3, [vol], 1)
        _grade(gmsh, surfs, 3, h, None)
        gmsh.model.mesh.generate(3)

    return _build(comm, 3, build, h)


def cylinder_mesh(centre=(0.5, 0.5, 0.5), radius=0.2, length=1.0, axis=(0, 0, 1), spacing=0.05,
                  comm=None):
    """A 3D circular cylinder; side tag 1, end at centre - length/2 axis tag 2, other end 3."""
    c = _point("centre", centre, 3)
    ax = _point("axis", axis, 3)
    if np.linalg.norm(ax) == 0:
        raise ConfigError("cylinder axis must be nonzero")
    ax = ax / np.linalg.norm(ax)
    r, L = _positive("radius", radius), _positive("length", length)
    h = _positive("spacing", spacing)
    base = c - L / 2 * ax

    def build(gmsh):
        vol = gmsh.model.occ.addCylinder(*base, *(L * ax), r)
        gmsh.model.occ.synchronize()
        groups = {1: [], 2: [], 3: []}
        for _, s in gmsh.model.getBoundary([(3, vol)], oriented=False):
            s_along = float(np.dot(np.asarray(gmsh.model.occ.getCenterOfMass(2, s)) - c, ax))
            groups[2 if s_along < -L / 4 else 3 if s_along > L / 4 else 1].append(s)
        for tag, surfs in groups.items():
            gmsh.model.addPhysicalGroup(2, surfs, tag)
        gmsh.model.addPhysicalGroup(3, [vol], 1)
        _grade(gmsh, None, 3, h, None)
        gmsh.model.mesh.generate(3)

    return _build(comm, 3, build, h)


def _drop_unused_nodes(gmsh, top):
    """Clear the mesh of every entity none of whose nodes a tagged cell uses (an untagged body, a
    built-in Circle's centre point, a meshio file's stray point), the nodes then renumbered
    1..N: dolfinx reads all the model's nodes, and one that no cell uses crashed it (SIGSEGV;
    or an AssertionError)."""
    tagged = {t for g in gmsh.model.getPhysicalGroups(top) for t in gmsh.model.getEntitiesForPhysicalGroup(top, g[1])}
    used = np.unique(np.concatenate([np.asarray(n, dtype=np.int64) for t in tagged
                                     for n in gmsh.model.mesh.getElements(top, t)[2]] or [np.zeros(0, np.int64)]))
    cleared = False
    for d in range(top, -1, -1):  # from the top: a boundary's mesh stays while its entity's does
        idle = [(d, t) for _, t in gmsh.model.getEntities(d) if not (d == top and t in tagged)
                and not np.isin(gmsh.model.mesh.getNodes(d, t, includeBoundary=False)[0], used).any()]
        if idle:
            gmsh.model.mesh.clear(idle)
            cleared = True
    if cleared:
        # A physical group on a cleared entity (a Physical Curve round an untagged body) would
        # be an empty tag to dolfinx (a bare AssertionError): it keeps the entities left.
        for d, tag in gmsh.model.getPhysicalGroups():
            entities = gmsh.model.getEntitiesForPhysicalGroup(d, tag)
            live = [int(e) for e in entities if len(gmsh.model.mesh.getElements(d, int(e))[0])]
            if len(live) < len(entities):
                name = gmsh.model.getPhysicalName(d, tag)
                gmsh.model.removePhysicalGroups([(d, tag)])
                if live:
                    gmsh.model.addPhysicalGroup(d, live, tag)
                    gmsh.model.setPhysicalName(d, tag, name)
    tags = gmsh.model.mesh.getNodes()[0]
    if cleared or len(tags) and tags.max() != len(tags):  # (a msh2 file's stray point leaves a gap)
        gmsh.model.mesh.renumberNodes()  # (only then: else the same partition and results as before)
    stray = len(tags) - len(used)  # (renumbering keeps the count)
    if stray:
        raise _Outside(f"{stray} of its nodes belong to no cell, among the cells' own; remove them")


class _Outside(ValueError):
    """The geometry is not where (or of the dimension) the case needs: said as it is."""


def _within(gmsh, box):
    if box is None:
        return
    lo, hi, dim = box
    if gmsh.model.getDimension() != dim:
        raise _Outside(f"its geometry is {gmsh.model.getDimension()}D, the case {dim}D (fluid.dim)")
    bb = np.array(gmsh.model.getBoundingBox(-1, -1)).reshape(2, 3)[:, :dim]
    tol = 1e-6 * (hi - lo)  # OpenCASCADE pads its bounding boxes by 1e-7
    if bb[0].min() < lo - tol or bb[1].max() > hi + tol:
        spans = " x ".join(f"[{a:.6g}, {b:.6g}]" for a, b in bb.T)
        raise _Outside(f"its geometry spans {spans}; along each axis it must lie within [{lo:.6g}, {hi:.6g}] (the "
                       f"box less the kernel's margin): place it in the box, in the case's units (cm)")


def load_mesh(path, comm=None, gdim=None, spacing=None, box=None, name=None):
    """A mesh from a file: gmsh ``.msh`` (physical groups become tags), a gmsh ``.geo``
    (meshed here; with ``spacing``, uniformly at that size, its own point sizes overridden:
    gmsh caps point sizes at the model's bounding-box diagonal, so a scale factor on them
    would not scale a small geometry's mesh), or any format meshio reads (converted to
    .msh; its ``gmsh:physical`` data become tags).

    ``gdim`` defaults to 2 when every node has z = 0, else 3. ``box = (lo, hi, dim)``: the
    geometry must be of dimension dim and lie in [lo, hi]^dim, checked before a .geo is meshed
    (a geometry in metres meshed at a cm-box's spacing would take minutes and gigabytes).
    ``name``: what its errors call the file (default "mesh PATH"; a case's "solid.mesh_file = ...").
    """
    path = os.fspath(path)
    name = name or f"mesh {path}"
    comm = MPI.COMM_WORLD if comm is None else comm
    ext = os.path.splitext(path)[1].lower()
    if comm.rank == 0:
        error = None if os.path.isfile(path) else f"{name}: no such file"
    else:
        error = None
    error = comm.bcast(error, root=0)
    if error:
        raise ConfigError(error)
    if spacing is not None:
        spacing = _positive("spacing", spacing)

    def build(gmsh):
        nonlocal gdim
        if ext in (".msh", ".geo"):
            gmsh.open(path)
            _within(gmsh, box)
            if ext == ".geo":
                if spacing is not None:
                    gmsh.option.setNumber("Mesh.MeshSizeMin", spacing)
                    gmsh.option.setNumber("Mesh.MeshSizeMax", spacing)
                gmsh.model.mesh.generate(gmsh.model.getDimension())
        else:
            import meshio

            with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stderr(io.StringIO()):
                # (meshio prints a warning per untagged block, "Appending zeros...", to stderr: the
                # missing tags are made below)
                tmp_msh = os.path.join(tmp, "converted.msh")
                meshio.write(tmp_msh, meshio.read(path), file_format="gmsh22", binary=False)
                gmsh.open(tmp_msh)
                _within(gmsh, box)
        if gdim is None:
            _, xyz, _ = gmsh.model.mesh.getNodes()
            gdim = 2 if np.allclose(xyz.reshape(-1, 3)[:, 2], 0.0) else 3
        # Its cells (the highest dimension with elements: a model's volume may have none), checked
        # before dolfinx reads them (a surface mesh in 3D: a bare AssertionError there).
        cells = max((d for d in (1, 2, 3) if len(gmsh.model.mesh.getElementTypes(d))), default=0)
        if not cells:
            raise _Outside("it has no cells")
        types = gmsh.model.mesh.getElementTypes(cells)
        kinds = sorted({gmsh.model.mesh.getElementProperties(t)[0].split()[0].lower()
                        for t in types})  # "triangle", "quadrilateral", ...
        problem = next(filter(None, (cell_problem(k, cells, gdim) for k in kinds)), None)
        if problem and cells < gdim and ext == ".msh" and gmsh.model.getPhysicalGroups():
            problem += (f" (gmsh saves only its physical groups' elements, and this file's are all of lower "
                        f"dimension: give the domain a Physical {'Surface' if gdim == 2 else 'Volume'}, or save it "
                        f"with Mesh.SaveAll = 1)")
        if problem:
            raise _Outside(f"it {problem}")
        order = max(gmsh.model.mesh.getElementProperties(t)[2] for t in types)
        if order != 1:
            raise _Outside(f"it {_CURVED.format(order=order)}")
        top = gmsh.model.getDimension()
        if not gmsh.model.getPhysicalGroups(top):
            # No cell tags (a .geo without Physical Surface, a meshio file without gmsh:physical):
            # the whole domain is the solid, as gmsh itself would mesh it; tag 1.
            gmsh.model.addPhysicalGroup(top, [t for _, t in gmsh.model.getEntities(top)], 1)
        _drop_unused_nodes(gmsh, top)

    if comm.rank == 0:
        with _gmsh_session() as gmsh:
            try:
                build(gmsh)
                error = None
            except _Outside as e:
                error = f"{name}: {e}"
            except Exception as e:  # noqa: BLE001
                error = f"{name}: could not read it: {e}"
            comm.bcast((error, gdim), root=0)
            if error:
                raise ConfigError(error)
            mesh, ct, ft = compat.model_to_mesh(gmsh.model, comm, 0, gdim)
    else:
        error, gdim = comm.bcast(None, root=0)
        if error:
            raise ConfigError(error)
        mesh, ct, ft = compat.model_to_mesh(None, comm, 0, gdim)
    return SolidMesh(mesh, ct, ft)

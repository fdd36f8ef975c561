"""The quasistatic hyperelastic solid (seed section 2.2), solved by PETSc SNES.

Given the displacement of the boundary dofs, Newton finds the interior from the
weak form R(u; v) = d/du [int psi(F) dX](v) = 0 (R and its tangent derived by UFL
from the material's energy). The boundary reaction, the nodal forces the
surroundings exert on the solid to hold it there, is the residual rows of the
boundary dofs at the solution: F_a = int P : grad N_a dX (minus any applied load).

A solve starts with a predictor, at no assembly's cost: the last few solutions (and the
residuals they converged to) extrapolated, polynomially in the solve index, to the new
boundary values, at the order whose extrapolated boundary lands nearest the prescribed
one (order 0, the last solution itself, when the boundary moves unevenly); then one
tangent step carries what is left of the boundary increment and of the residual into
the interior (the lifting). In a time loop the boundary moves smoothly and order 4 wins:
its predictor leaves Newton 24x less residual than the tangent step alone (order 3: 9x;
collagen case I, n = 128, steps 300-400, where the boundary's 5th differences already grow:
noise, so no higher order). SNES then iterates from there.
In SNES the boundary rows are k (x - g) with k I in the Jacobian (k a stiffness
scale, so they weigh like forces in the residual norm). The reaction is read off
the residual evaluation that tests convergence: no extra assembly.
"""

import contextlib
import logging
import math
import re
import sys
import warnings

import basix
import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from dolfinx.mesh import create_unit_cube, create_unit_square, exterior_facet_indices
from mpi4py import MPI
from petsc4py import PETSc
from ufl.corealg.traversal import unique_pre_traversal

from fsi import petsc_options
from fsi.errors import ConfigError, MaterialDomainError, SolidSolveError
from fsi.solid import compat
from fsi.solid.materials import as_material
from fsi.solid.meshes import as_solid_mesh

REFRESH_ITERATIONS = 3  # see _newton: when a reused tangent is refreshed
REFRESH_BUDGET = 96

_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items()
            if isinstance(v, int) and not k.startswith("_")}


def embed_plane_strain(F):
    """The 3x3 deformation gradient of a 2x2 in-plane one: F33 = 1 (plane strain)."""
    if ufl.shape(F) == (3, 3):
        return F
    return ufl.as_matrix([[F[0, 0], F[0, 1], 0], [F[1, 0], F[1, 1], 0], [0, 0, 1]])


def cauchy_stress(material, u):
    """3x3 Cauchy stress sigma = P F^T / J, with P = d psi / d F derived by UFL."""
    dim = ufl.shape(u)[0]
    F = ufl.variable(embed_plane_strain(ufl.Identity(dim) + ufl.grad(u)))
    P = ufl.diff(material.psi(F), F)
    return P * F.T / ufl.det(F)


def _number(name, value, ok, allowed, integer=False):
    """ConfigError naming the parameter, its value and what is allowed, unless value is a real
    (an integer if ``integer``) number for which ok(value) holds."""
    kinds = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    if isinstance(value, bool) or not isinstance(value, kinds) or not np.isfinite(value) or not ok(value):
        raise ConfigError(f"{name} = {value!r} is invalid: {allowed} is required")


# A fixed deformation away from I at which psi and P fingerprint a material (see _probe_material).
_FINGERPRINT_F = np.array([[1.1, 0.13, 0.02], [-0.07, 0.95, 0.03], [0.01, -0.02, 1.04]])


def _rotation(axis, angle):
    """The rotation by ``angle`` about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


# (F, R F) for a rotation R: a frame-indifferent psi gives psi(R F) = psi(F). In 3D a general F
# and axis; in 2D a plane-strain F (F33 = 1) and R about x3, the motions a 2D solid has (an
# energy of F's in-plane block is objective there, and need not be under other rotations).
_PLANE_F = np.array([[1.1, 0.13, 0.0], [-0.07, 0.95, 0.0], [0.0, 0.0, 1.0]])
_OBJECTIVITY_PROBE = {3: (_FINGERPRINT_F, _rotation((1.0, 2.0, 3.0), 0.7) @ _FINGERPRINT_F),
                      2: (_PLANE_F, _rotation((0.0, 0.0, 1.0), 0.7) @ _PLANE_F)}


def _probe_material(material, msh, comm) -> tuple[float, float, np.ndarray]:
    """Check a material's psi before any form is built, at F = I, and return its stiffness scale
    (``material.modulus``, else psi's shear stiffness there), that shear stiffness, and its fingerprint: psi and P at a
    fixed F != I (a checkpoint records it: a resume with another material is refused, whatever
    it is called). A ConfigError names the material when psi is not a UFL scalar of the 3x3 F,
    or psi or its first two derivatives are not finite at F = I (e.g. a sqrt(I1 - 3)); a
    warning when P(I) != 0 (a pre-stressed reference, or a forgotten term) or psi(I) != 0
    (E/E0 would count that offset), and when psi is not frame-indifferent (psi(R F) != psi(F)
    for a rotation R: a rigid rotation would strain it, e.g. a small-strain energy of sym(F - I))."""
    name = getattr(material, "name", type(material).__name__)
    tdim = msh.topology.dim
    problem = material.dimension_problem(tdim)
    if problem:
        raise ConfigError(f"material {name!r}: {problem}")

    def psi_at(value):  # psi of a constant F, as a ufl.variable (as in the forms: ufl.diff(psi, F) works)
        F = ufl.variable(fem.Constant(msh, value))
        psi = material.psi(F)
        if not isinstance(psi, ufl.core.expr.Expr) or ufl.shape(psi) != ():
            got = f"shape {ufl.shape(psi)}" if isinstance(psi, ufl.core.expr.Expr) else type(psi).__name__
            raise ConfigError(f"material {name!r}: psi(F) must be a scalar UFL expression of F, got {got}")
        if isinstance(psi, ufl.constantvalue.ConstantValue):  # UFL folded it: 0 * tr(F) is Zero
            raise ConfigError(f"material {name!r}: psi(F) = {psi} does not depend on F (a constant, or made of "
                              f"derivatives of F such as grad(F), which a psi(F) does not take): no stress and "
                              f"no stiffness")
        odd = sorted({float(n) for n in unique_pre_traversal(psi)
                      if isinstance(n, ufl.constantvalue.RealValue) and not math.isfinite(float(n))}, key=str)
        if odd:  # else the C compiler's many lines, about the literal "nan"
            raise ConfigError(f"material {name!r}: psi(F) holds the number(s) {', '.join(map(str, odd))} (a "
                              f"parameter that is nan or inf?)")
        return F, psi

    try:
        with _quiet_ufl():  # e.g. math.log(J) makes UFL log a line for every failed float()
            F, psi = psi_at(np.eye(3))
            P = ufl.diff(psi, F)
            shear = ufl.diff(P[0, 1], F)[0, 1]
            G, psi_G = psi_at(_FINGERPRINT_F)
            P_G = ufl.diff(psi_G, G)
            (_, Fo), (_, RFo) = (psi_at(F) for F in _OBJECTIVITY_PROBE[tdim])
            probe = ufl.as_vector([psi, shear] + [P[i, j] for i in range(3) for j in range(3)]
                                  + [psi_G] + [P_G[i, j] for i in range(3) for j in range(3)] + [Fo, RFo])
            V0 = compat.function_space(msh, "DG", 0)
            # Compiled on every rank (a collective), evaluated where there is a cell.
            expr = compat.expression(probe, compat.interpolation_points(V0))
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001  (the user's code: say what it was given)
        raise ConfigError(f"material {name!r}: psi(F) failed ({type(e).__name__}: {e}); F is the 3x3 "
                          f"deformation gradient, a ufl.variable (in 2D plane strain: F33 = 1, so "
                          f"use ufl.Identity(3) and ufl functions, not numpy or math)") from None
    local = (compat.eval_expression(expr, msh, [0])[0]
             if msh.topology.index_map(tdim).size_local > 0 else None)
    values = next(v for v in comm.allgather(local) if v is not None)  # the same on every rank
    fingerprint, (psi_F, psi_rotated), values = values[11:21].copy(), values[21:23], values[:11]
    psi0, mu0, P0 = values[0], values[1], np.abs(values[2:]).max()
    if not np.all(np.isfinite(values)):
        raise ConfigError(f"material {name!r}: psi or its derivatives are not finite at F = I (psi = {psi0}, "
                          f"d2psi/dF01^2 = {mu0}, max |P| = {P0}); e.g. a sqrt(I1 - 3) or a log is not "
                          f"differentiable there")
    if mu0 < 0:
        raise ConfigError(f"material {name!r}: its shear stiffness at F = I is {mu0:.6g} < 0: the material is "
                          f"unstable at rest (check the sign of its shear term)")
    modulus = material.modulus if material.modulus is not None else mu0
    if not modulus > 0:
        raise ConfigError(f"material {name!r}: its shear stiffness at F = I is {mu0:.6g}, not positive: psi resists "
                          f"no shear at rest (psi(F) takes the deformation gradient F, not C = F^T F; a purely "
                          f"volumetric psi has no shear stiffness). A material that truly stiffens from zero "
                          f"runs with Material(..., modulus=...), the stiffness scale of the solver's tolerances")
    said = comm.rank == 0  # the values are the same on every rank: said once, not once a rank
    if said and (P0 > 1e-10 * modulus or abs(psi0) > 1e-10 * modulus):
        warnings.warn(f"material {name!r} is not stress-free or not zero at F = I (max |P(I)| = {P0:.3e}, "
                      f"psi(I) = {psi0:.3e}, modulus {modulus:.3e}): a pre-stressed reference, or a "
                      f"forgotten term (e.g. the J^(-2/3) of Ibar1, or the -3)?", stacklevel=3)
    if said and abs(psi_rotated - psi_F) > 1e-8 * (abs(psi_F) + 1e-2 * modulus):
        rotation = "about x3 (of a plane-strain F) " if tdim == 2 else ""
        warnings.warn(f"material {name!r} is not frame-indifferent: psi(R F) = {psi_rotated:.6g} but psi(F) = "
                      f"{psi_F:.6g} for a rotation R {rotation}(at a fixed F != I), so a rigid rotation would strain "
                      f"it; write psi through C = F^T F or its invariants (a small-strain energy of "
                      f"sym(F - I) is not objective)", stacklevel=3)
    return float(modulus), float(mu0), fingerprint


def check_material(material, dim, comm=MPI.COMM_WORLD):
    """The solver's check of a material's psi (_probe_material), on a one-cell mesh of dimension
    ``dim``: a bad energy is named before a long mesh build. Rank 0 checks, every rank raises
    its ConfigError; warnings are left to the solver's own check (the compiled probe is cached)."""
    error = None
    if comm.rank == 0:
        cell = (create_unit_square(MPI.COMM_SELF, 1, 1) if dim == 2
                else create_unit_cube(MPI.COMM_SELF, 1, 1, 1))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _probe_material(material, cell, MPI.COMM_SELF)
        except ConfigError as e:
            error = str(e)
    error = comm.bcast(error, root=0)
    if error is not None:
        raise ConfigError(error)


@contextlib.contextmanager
def _quiet_ufl():
    """UFL's log below ERROR, and its warnings, off for a while (ufl 2022 logs to "UFL"; later
    ones log to "ufl" or warn)."""
    loggers = [logging.getLogger(n) for n in ("UFL", "ufl")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", module=r"ufl(\.|$)")
            yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def von_mises(sigma):
    s = sigma - ufl.tr(sigma) / 3 * ufl.Identity(3)
    return ufl.sqrt(1.5 * ufl.inner(s, s))


class QuasiStaticSolid:
    """A hyperelastic body whose boundary dofs are prescribed; Newton solves the rest.

    Args:
        mesh: a :class:`~fsi.solid.meshes.SolidMesh` (or a bare dolfinx mesh).
        material: a :class:`~fsi.solid.materials.Material`, or any form solid.material takes
            (fsi.solid.materials.as_material: a function psi(F), "file.py:name", ...).
        degree: Lagrange degree of the displacement.
        petsc_prefix: options prefix of the SNES (``-solid_snes_monitor`` etc.).
        reuse_jacobian: keep the factorised Jacobian across Newton iterations and
            solves while Newton contracts by at least ``reuse_ratio`` per iteration
            (modified Newton); refresh it otherwise, and retry a failed solve fresh.
        quadrature_degree: fixed in the measure; default 1 for P1 (F is constant
            per cell, so one point is exact) and 2 (degree - 1) above.
        dirichlet_tags: facet tags whose dofs are prescribed; None: the whole boundary.
        traction_tags: facet tags that may carry a dead-load traction (per reference
            length/area) in :meth:`solve`; ``body_force=True`` adds a body force per
            reference volume.
        rtol: converged when the interior residual norm <= rtol * the reaction norm
            (out-of-balance forces a tiny fraction of the forces holding the body)
            and the boundary dofs sit at their values.
        max_bisections: a failed solve is retried along the boundary path from the
            last solution, halving the increment up to this many times.
    """

    def __init__(self, mesh, material, degree=1, petsc_prefix="solid_", reuse_jacobian=False,
                 quadrature_degree=None, dirichlet_tags=None, traction_tags=(), body_force=False,
                 rtol=1e-8, atol=0.0, max_iterations=30, max_bisections=4,
                 reuse_ratio=0.7):
        material = as_material(material)  # a Material, a function psi(F), a subclass, "file.py:name", ...
        if isinstance(degree, bool) or not (isinstance(degree, (int, np.integer)) and 1 <= degree <= 4):
            raise ConfigError(f"solid degree = {degree!r} must be an integer in 1..4")
        if not isinstance(reuse_jacobian, (bool, np.bool_)):
            raise ConfigError(f"reuse_jacobian = {reuse_jacobian!r} must be True or False")
        if not (isinstance(petsc_prefix, str) and re.fullmatch(r"[A-Za-z0-9_]*", petsc_prefix)):
            raise ConfigError(f"petsc_prefix = {petsc_prefix!r} must be a string of letters, digits and "
                              f"underscores (PETSc's options prefix, e.g. 'solid_')")
        _number("rtol", rtol, lambda x: x > 0, "a positive number")
        _number("atol", atol, lambda x: x >= 0, "a number >= 0")
        _number("reuse_ratio", reuse_ratio, lambda x: 0 < x < 1, "a number in (0, 1)")
        _number("max_iterations", max_iterations, lambda x: x >= 1, "an integer >= 1", integer=True)
        _number("max_bisections", max_bisections, lambda x: x >= 0, "an integer >= 0", integer=True)
        if quadrature_degree is not None:
            _number("quadrature_degree", quadrature_degree, lambda x: x >= 1, "an integer >= 1 (or None)",
                    integer=True)
        self.material = material
        self.mesh = as_solid_mesh(mesh)
        msh = self.mesh.mesh
        self.comm = msh.comm
        self.dim = dim = msh.geometry.dim
        self.degree = int(degree)
        self.reuse_jacobian = bool(reuse_jacobian)
        self.rtol, self.atol, self.max_iterations = float(rtol), float(atol), int(max_iterations)
        self.max_bisections, self.reuse_ratio = int(max_bisections), float(reuse_ratio)
        q = quadrature_degree or (1 if degree == 1 else 2 * (degree - 1))
        self.quadrature_degree = int(q)

        self.V = V = compat.function_space(msh, "Lagrange", self.degree, (dim,))
        self.u = u = fem.Function(V, name="displacement")
        self._x = compat.petsc_vector(u)
        v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
        dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": q})

        # The energy is the only physics; residual and tangent are its derivatives. psi is
        # checked first (a user's own: a clear error before UFL's deep in the forms).
        modulus, self.shear_modulus, self.material_fingerprint = _probe_material(material, msh, self.comm)
        F = ufl.Identity(dim) + ufl.grad(u)
        F3 = ufl.variable(embed_plane_strain(F))  # a variable, as in the check: ufl.diff(psi, F) works
        energy = material.psi(F3) * dx
        residual = ufl.derivative(energy, u, v)
        self._traction = self._set_up_loads(traction_tags, body_force, v, dx, q)
        for form_load in self._load_forms:
            residual = residual - form_load
        self._energy_form = compat.form(energy)
        self._residual_form = compat.form(residual)
        self._jacobian_form = compat.form(ufl.derivative(residual, u, du))
        # det F at the quadrature points: the inversion check.
        cell = getattr(basix.CellType, msh.topology.cell_type.name)
        qpts, _ = basix.make_quadrature(cell, q)
        self._detF = compat.expression(ufl.det(F3), qpts)
        tdim = msh.topology.dim
        self._owned_cells = np.arange(msh.topology.index_map(tdim).size_local, dtype=np.int32)

        self._set_up_boundary(dirichlet_tags)
        self._b = fem_petsc.create_vector(self._residual_form)
        # Serial: block (node) storage, for _NestedDissectionCholesky's blocked factorisation;
        # it also assembles faster (measured: 4.9 against 8.3 ms at 19 488 dofs). AIJ when the
        # solves are parallel (SuperLU_DIST takes AIJ only) or the options name a factorisation
        # of the user's own (-<prefix>pc_type, ..._factor_mat_solver_type or _ordering_type:
        # PETSc's reordering Cholesky, say, factors AIJ only).
        _insert_command_line_options(petsc_prefix)
        given = PETSc.Options().getAll()  # not hasName: that marks an option used (petsc_options.unused)
        self._blocked = self.comm.size == 1 and not any(
            petsc_prefix + k in given for k in ("pc_type", "pc_factor_mat_solver_type",
                                                "pc_factor_mat_ordering_type"))
        self._A = fem_petsc.create_matrix(self._jacobian_form, "baij" if self._blocked else None)
        # The tangent's boundary columns before they are eliminated: their mat-vec lifts a
        # boundary increment into the interior's right-hand side (see _predict). A column
        # subset, not a copy of the whole tangent: the same sums (the other columns' terms are
        # exact zeros), one matrix fewer (the step's time unchanged within noise, measured).
        self._K_b = None  # made at the first tangent assembly, with _gap_vec
        self._A.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
        self._set_up_snes(petsc_prefix)

        # Boundary rows weigh k (x - g): k ~ the stiffness diagonal, modulus h^(d-2).
        vol = self.comm.allreduce(fem.assemble_scalar(compat.form(1.0 * dx)), op=MPI.SUM)
        ncell = msh.topology.index_map(tdim).size_global
        self._k = modulus * (vol / ncell) ** ((dim - 2) / dim)
        self._g = np.zeros(len(self._own_rows))  # target values of the owned boundary rows
        self._g_full = np.zeros((self.num_boundary_dofs, dim))
        self._gap_tol = 1e-13 * float(np.ptp(self.boundary_points, axis=0).max())
        # Round-off floor of the residual: P(I + grad u) cancels to ~eps * modulus, so
        # nodal forces carry ~eps * modulus * h^(d-1) of noise however small the load.
        h = (vol / ncell) ** (1.0 / dim)
        self._atol_floor = (10 * np.finfo(float).eps * modulus * h ** (dim - 1)
                            * np.sqrt(self.num_dofs))
        self._reaction = np.zeros((self.num_boundary_dofs, dim))
        self._reaction_rows = np.zeros(len(self._own_rows))
        self._cached_b = None  # unconstrained residual at the current state, when known
        self._history = []  # [(boundary values, dofs, residual)] of the last solves, oldest first
        self._dx = self._x.duplicate()
        # SNES iterates on its own vector: the callbacks copy each point they are given into
        # _x (u's dofs, which the forms read), and a line search's base point must survive
        # the evaluation of its trial points.
        self._xs = self._x.duplicate()
        self._f0 = self._b.duplicate()
        self._lift = self._b.duplicate()
        self._fnorms = []
        self._jac_ready = self._stale = self._full_newton = False
        self._extra_its = 0
        self._jac_x = None  # with reuse_jacobian: the dof array the tangent was assembled at
        self.newton_iterations = 0
        self.residual_norms = []
        self._outputs = {}

    # -- set-up ---------------------------------------------------------------------
    def _set_up_loads(self, traction_tags, body_force, v, dx, q):
        msh, dim = self.mesh.mesh, self.dim
        self._load_forms = []
        constants = {}
        tags = self._facet_tags("traction_tags", traction_tags)
        if tags:
            ds = ufl.Measure("ds", domain=msh, subdomain_data=self.mesh.facet_tags,
                             metadata={"quadrature_degree": max(q, 2 * self.degree)})
            for tag in tags:
                constants[tag] = fem.Constant(msh, np.zeros(dim, dtype=PETSc.ScalarType))
                self._load_forms.append(ufl.inner(constants[tag], v) * ds(tag))
        self._body = None
        if body_force:
            self._body = fem.Constant(msh, np.zeros(dim, dtype=PETSc.ScalarType))
            self._load_forms.append(ufl.inner(self._body, v) * dx)
        return constants

    def _facet_tags(self, name, tags):
        """``tags`` as a tuple of ints, each a facet tag of the mesh on some rank (else ConfigError:
        a load or boundary on no facet would act on nothing, silently). The same on every rank."""
        given = tuple(np.atleast_1d(np.asarray(tags, dtype=object))) if tags is not None else ()
        if not given:
            return ()
        if not all(isinstance(t, (int, np.integer)) and not isinstance(t, bool) for t in given):
            raise ConfigError(f"{name} = {tags!r} must be integer facet tags")
        ft = self.mesh.facet_tags
        if ft is None:
            raise ConfigError(f"{name} need a mesh with facet tags")
        known = sorted(set().union(*self.comm.allgather(set(int(v) for v in np.unique(ft.values)))))
        missing = [int(t) for t in given if int(t) not in known]
        if missing:
            raise ConfigError(f"{name} = {tuple(int(t) for t in given)}: tag(s) {missing} are not facet tags of "
                              f"this mesh (its tags: {known})")
        return tuple(int(t) for t in given)

    def _set_up_boundary(self, dirichlet_tags):
        """Prescribed dofs, their fixed global order, and the index maps to use it fast."""
        msh, V, dim = self.mesh.mesh, self.V, self.dim
        tdim = msh.topology.dim
        msh.topology.create_connectivity(tdim - 1, tdim)
        if dirichlet_tags is None:
            facets = exterior_facet_indices(msh.topology)
        else:
            tags = np.array(self._facet_tags("dirichlet_tags", dirichlet_tags), dtype=np.int32)
            ft = self.mesh.facet_tags
            facets = ft.indices[np.isin(ft.values, tags)]
        blocks = fem.locate_dofs_topological(V, tdim - 1, facets)  # owned + ghost
        imap = V.dofmap.index_map
        self._bs = bs = V.dofmap.index_map_bs
        n_owned = imap.size_local
        gl = imap.local_to_global(blocks).astype(np.int64)
        xyz = V.tabulate_dof_coordinates()[blocks, :dim]
        owned = blocks < n_owned
        # Gather (global index, coordinates) of the owned ones everywhere.
        parts = self.comm.allgather((gl[owned], xyz[owned]))
        g_all = np.concatenate([p[0] for p in parts])
        x_all = np.concatenate([p[1] for p in parts])
        if g_all.size == 0:
            raise ConfigError("the solid has no prescribed boundary dofs (check dirichlet_tags)")
        order = _geometric_order(x_all)
        self._global_order = g_all[order]
        points = x_all[order].copy()
        points.flags.writeable = False
        self.boundary_points = points
        self.num_boundary_dofs = len(points)
        sorter = np.argsort(self._global_order)
        pos = sorter[np.searchsorted(self._global_order, gl, sorter=sorter)]
        self._bc_blocks, self._bc_pos = blocks, pos
        self._facets, self._enclosing = self._facet_markers(facets, blocks, pos)
        self._own_blocks, self._own_pos = blocks[owned], pos[owned]
        self._own_rows = (bs * self._own_blocks[:, None] + np.arange(bs)).ravel()
        self._own_rows_global = (bs * gl[owned][:, None] + np.arange(bs)).ravel().astype(
            PETSc.IntType)
        interior = np.ones(V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts, bool)
        interior[blocks] = False
        self._interior_rows = (bs * np.flatnonzero(interior[:n_owned])[:, None]
                               + np.arange(bs)).ravel()

    def _facet_markers(self, facets, blocks, pos):
        """The prescribed facets as marker indices, the same on every rank: their vertices' rows
        (F, d) sorted, for the bridge's sampling (None above degree 1: a facet's dofs are then
        more than its vertices), and :attr:`enclosing_simplices`."""
        msh, tdim = self.mesh.mesh, self.mesh.mesh.topology.dim
        top = msh.topology
        top.create_connectivity(tdim - 1, 0)
        top.create_connectivity(tdim, 0)
        f2c, f2v, c2v = top.connectivity(tdim - 1, tdim), top.connectivity(tdim - 1, 0), top.connectivity(tdim, 0)
        marker = dict(zip(blocks.tolist(), pos.tolist()))
        xyz = self.V.tabulate_dof_coordinates()[:, :tdim]
        rows, outward = [], []
        for f in facets:
            c = f2c.links(f)[0]
            # A Lagrange cell's first dofs are its vertices', in its vertex order (any degree).
            cv, cd = list(c2v.links(c)), self.V.dofmap.cell_dofs(c)
            ends = [int(cd[cv.index(v)]) for v in f2v.links(f)]
            rows.append([marker[d] for d in ends])
            outward.extend(_outward_pieces(ends, cd, xyz, marker, self.degree))
        rows = np.array(rows, dtype=np.int64).reshape(-1, tdim)
        rows = np.concatenate(self.comm.allgather(rows))
        enclosing = _closed(np.concatenate(self.comm.allgather(np.array(outward, np.int64).reshape(-1, tdim))))
        return (np.unique(np.sort(rows, axis=1), axis=0) if self.degree == 1 else None), enclosing

    @property
    def boundary_facets(self):
        """The prescribed boundary's facets (F, d) as indices into :attr:`boundary_points`, every
        rank (P1; None above: the bridge then samples no facet)."""
        return self._facets

    @property
    def enclosing_simplices(self):
        """The prescribed boundary as segments (2D) or triangles (3D) through all its markers
        (above P1: each facet split at its dofs' lattice), as indices into :attr:`boundary_points`, each
        ordered so that its normal points out of the solid (the same rows on every rank); None
        when the prescribed facets do not close (dirichlet_tags naming part of the boundary)."""
        return self._enclosing

    def _set_up_snes(self, prefix):
        # The command line's -<prefix> options are in PETSc's database already (__init__).
        snes = PETSc.SNES().create(self.comm)
        snes.setOptionsPrefix(prefix)
        snes.setType("newtonls")
        snes.setFunction(self._residual_callback, self._b)
        snes.setJacobian(self._jacobian_callback, self._A)
        snes.setConvergenceTest(self._convergence_test)
        snes.setTolerances(max_it=self.max_iterations)
        # Full Newton steps: the predictor starts each solve close, and a solve that fails (a
        # NaN residual from an inverted element, no convergence) is bisected (_solve_path; with
        # a reused tangent, first retried with a fresh one). newtonls's default backtracking
        # search costs a tangent product per iteration (0.6 ms at n = 128): the coupled step
        # 4-6% dearer for the same iterations and the same results to 1e-12 (collagen study,
        # measured). -<prefix>snes_linesearch_type still wins: the default is put in PETSc's
        # options only for setFromOptions below, and taken out again (petsc4py 3.18 has no
        # SNES.getLineSearch), so no other object with this prefix inherits it.
        opts, key = PETSc.Options(), prefix + "snes_linesearch_type"
        default_search = key not in opts.getAll()
        if default_search:
            opts.setValue(key, "basic")
        ksp = snes.getKSP()
        ksp.setType("preonly")
        pc = ksp.getPC()
        # The boundary rows and columns are eliminated, so the tangent is symmetric. Serial:
        # PETSc's own Cholesky in nested-dissection order (_NestedDissectionCholesky); measured
        # at n = 128, 19 488 dofs (refactorisation / back-solve, ms): 26 / 2.6, against 52 / 1.4
        # for PCCHOLESKY's own nd ordering, LU 114 / 4.95, MUMPS, CHOLMOD, UMFPACK 84-151 /
        # 2.0-3.7; per step of the collagen study ~10% cheaper than PCCHOLESKY's. Parallel:
        # SuperLU_DIST's LU, else MUMPS's. MUMPS schedules its parallel factorisation
        # dynamically: measured, one 2-rank run in three of the same case differed
        # from the others by round-off from some step on, so a resumed run could not be bitwise
        # the uninterrupted one; SuperLU_DIST never did.
        if self._blocked:
            pc.setType("python")
            pc.setPythonContext(_NestedDissectionCholesky())
        elif self.comm.size == 1:  # the options change it (see self._blocked)
            pc.setType("cholesky")
            pc.setFactorSolverType("petsc")
            pc.setFactorOrdering("nd")
        elif PETSc.Sys.hasExternalPackage("superlu_dist"):
            pc.setType("lu")
            pc.setFactorSolverType("superlu_dist")
        elif PETSc.Sys.hasExternalPackage("mumps"):
            pc.setType("lu")
            pc.setFactorSolverType("mumps")
        else:
            raise ConfigError("a parallel solid needs PETSc with SuperLU_DIST or MUMPS for its LU solves")
        refused = None
        try:
            snes.setFromOptions()  # the command line (-solid_...) overrides the defaults above
        except PETSc.Error as e:
            refused = e
        finally:
            if default_search:
                opts.delValue(key)
        if refused is not None:  # named once the default above is out of the options again
            raise ConfigError(petsc_options.refusal(refused, prefix)) from None
        # -<prefix>snes_max_it wins over max_iterations, which the convergence test reads too.
        self.max_iterations = int(snes.getTolerances()[3])
        if self.max_iterations < 1:
            raise ConfigError(f"-{prefix}snes_max_it = {self.max_iterations}: at least 1 is required (Newton "
                              f"iterates from its predictor)")
        self._prefix = prefix
        self.snes = snes

    # -- SNES callbacks -------------------------------------------------------------
    def _assemble(self, x, b):
        if x.handle != self._x.handle:
            x.copy(self._x)
        self._x.ghostUpdate(PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        with b.localForm() as b_local:
            b_local.set(0.0)
        fem_petsc.assemble_vector(b, self._residual_form)
        b.ghostUpdate(PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)

    def _residual_callback(self, snes, x, b):
        self._assemble(x, b)
        arr = b.getArray()
        self._reaction_rows = arr[self._own_rows].copy()
        gap = x.getArray(readonly=True)[self._own_rows] - self._g
        arr[self._own_rows] = self._k * gap
        b.stateIncrease()  # written through numpy: drop PETSc's cached norms
        self._gap2 = float(gap @ gap)

    def _jacobian_callback(self, snes, x, A, P):
        h = self._fnorms
        contracting = len(h) < 2 or h[-1] <= self.reuse_ratio * h[-2]
        if self.reuse_jacobian and self._jac_ready and contracting and not self._stale and not self._full_newton:
            return  # the matrix is unchanged, so the PC keeps its factorisation
        if x.handle != self._x.handle:
            x.copy(self._x)
        self._assemble_tangent(A)
        self._jac_ready, self._stale, self._extra_its = True, False, 0

    def _assemble_tangent(self, A):
        """A <- the tangent at the current state, boundary rows k I."""
        self._x.ghostUpdate(PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        if self.reuse_jacobian:  # a lagged tangent is part of the state (see state())
            self._jac_x = self.u.x.array.copy()
        A.zeroEntries()
        fem_petsc.assemble_matrix(A, self._jacobian_form)
        A.assemble()
        if self._K_b is None:
            lo, hi = A.getOwnershipRange()
            self._rows_is = PETSc.IS().createStride(hi - lo, lo, 1, comm=self.comm)
            order = np.argsort(self._own_rows_global, kind="stable")
            self._cols_is = PETSc.IS().createGeneral(self._own_rows_global[order], comm=self.comm)
            self._cols_order = order  # the owned boundary rows in the columns' (sorted) order
            self._K_b = A.createSubMatrix(self._rows_is, self._cols_is)
            self._gap_vec = self._K_b.createVecRight()
        else:  # into the same matrix: its pattern is set
            A.createSubMatrix(self._rows_is, self._cols_is, submat=self._K_b)
        # Rows and columns: symmetric (Cholesky); _predict carries du_b into the interior.
        A.zeroRowsColumns(self._own_rows_global, diag=self._k)

    def _convergence_test(self, snes, it, norms):
        xnorm, step, fnorm = norms
        self._fnorms.append(fnorm)
        R = PETSc.SNES.ConvergedReason
        if not np.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN
        react2, gap2 = self.comm.allreduce(
            np.array([self._reaction_rows @ self._reaction_rows, self._gap2]), op=MPI.SUM)
        gap = np.sqrt(gap2)
        tol = max(self.atol, self._atol_floor, self.rtol * np.sqrt(react2))
        if gap <= self._gap_tol and fnorm <= tol:
            return R.CONVERGED_FNORM_ABS
        if it > 0 and gap <= self._gap_tol and step <= 1e-11 * xnorm:
            return R.CONVERGED_SNORM_RELATIVE
        if it >= self.max_iterations:
            return R.DIVERGED_MAX_IT
        return R.ITERATING

    # -- public API -----------------------------------------------------------------
    @property
    def num_dofs(self):
        return self.V.dofmap.index_map.size_global * self._bs

    def set_loads(self, traction=None, body_force=None):
        """Dead loads: traction {tag: vector} (or one vector if one tag), body force vector."""
        traction = traction if traction is not None else {}
        if not isinstance(traction, dict):
            if not self._traction:
                raise ConfigError("traction given but the solid was built with traction_tags=()")
            if len(self._traction) != 1:
                raise ConfigError("give traction as {tag: vector} when several tags carry loads")
            traction = {next(iter(self._traction)): traction}
        unknown = set(traction) - set(self._traction)
        if unknown:
            raise ConfigError(f"traction on tags {sorted(unknown)}: the solid was built with "
                              f"traction_tags={sorted(self._traction)}")
        if body_force is not None and self._body is None:
            raise ConfigError("body_force given but the solid was built with body_force=False")
        # Every value checked before any is applied: a bad one changes nothing.
        values = {tag: self._vector(traction.get(tag, np.zeros(self.dim)), f"traction[{tag}]")
                  for tag in self._traction}
        body = None if body_force is None else self._vector(body_force, "body_force")
        self._cached_b = None  # the loads change the residual
        self._history = []  # and the map from boundary values to solutions
        for tag, c in self._traction.items():
            c.value[:] = values[tag]
        if body is not None:
            self._body.value[:] = body

    def _loads(self):
        """The current dead loads' values (traction per tag, body force or None): part of state()."""
        return ([c.value.copy() for c in self._traction.values()],
                None if self._body is None else self._body.value.copy())

    def _set_load_values(self, loads):
        for c, value in zip(self._traction.values(), loads[0]):
            c.value[:] = value
        if loads[1] is not None:
            self._body.value[:] = loads[1]

    def _vector(self, value, name):
        a = np.asarray(value, dtype=float).ravel()
        if a.shape != (self.dim,) or not np.all(np.isfinite(a)):
            raise ConfigError(f"{name} must be {self.dim} finite numbers, got {value!r}")
        return a

    def solve(self, u_b=None, traction=None, body_force=None):
        """Prescribe the boundary displacement u_b (M, dim) (None: zero), solve, and
        return the boundary reaction forces (M, dim), the same on every rank.

        Raises SolidSolveError (state restored) if Newton fails or an element inverts.
        """
        M, dim = self.num_boundary_dofs, self.dim
        error = None
        try:
            if np.iscomplexobj(u_b):
                raise TypeError("complex")
            u_b = np.zeros((M, dim)) if u_b is None else np.array(u_b, dtype=float)  # a copy
        except (TypeError, ValueError):
            error = f"boundary displacement u_b must be an (M, dim) = {(M, dim)} array of real numbers, got {u_b!r}"
        else:
            if u_b.shape != (M, dim):
                error = f"boundary displacement has shape {u_b.shape}, expected {(M, dim)}"
            elif not np.all(np.isfinite(u_b)):
                error = "boundary displacement has non-finite entries"
        self._agree(error)
        memory = self.state()  # the loads too
        if traction is not None or body_force is not None:
            self.set_loads(traction, body_force)
        try:
            self._solve_path(self._g_full, u_b, 0)
        except SolidSolveError:
            self.set_state(memory)  # all of it, the loads and the lagged tangent too: as if never called
            raise
        self._reaction = self._gather_reaction(self._reaction_rows)
        return self._reaction.copy()

    def _gather_reaction(self, rows):
        """The reactions (M, dim) on every rank from this rank's owned boundary rows."""
        react = np.zeros((self.num_boundary_dofs, self.dim))
        react[self._own_pos] = np.asarray(rows).reshape(-1, self._bs)
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, react, op=MPI.SUM)
        return react

    def _agree(self, error):
        """Raise ConfigError(error) on every rank if any rank has one (the others say so)."""
        if self.comm.allreduce(error is not None, op=MPI.LOR):
            raise ConfigError(error or "bad input on another rank (its own error says which)")

    def _solve_path(self, b0, b1, depth):
        """Reach boundary values b1 from the solution at b0, halving the step on failure."""
        saved = self.u.x.array.copy(), self._cached_b, self._g_full
        try:
            self._newton(b1)
            return
        except SolidSolveError:
            if self.reuse_jacobian and self._jac_ready:
                self._restore(*saved)
                # A stale tangent may be to blame: once more, a fresh one every iteration (a
                # kink in psi, e.g. fibres that bear tension only, defeats the lagged one even
                # where the residual contracts at first).
                self._jac_ready, self._full_newton = False, True
                try:
                    self._newton(b1)
                    return
                except SolidSolveError:
                    pass
                finally:
                    self._full_newton = False
            if depth >= self.max_bisections:
                raise
            self._restore(*saved)
        mid = 0.5 * (b0 + b1)
        self._solve_path(b0, mid, depth + 1)
        self._solve_path(mid, b1, depth + 1)

    # Extrapolation from the last k + 1 solutions (newest first) to the next, order k.
    _EXTRAPOLATE = ((1.0,), (2.0, -1.0), (3.0, -3.0, 1.0), (4.0, -6.0, 4.0, -1.0), (5.0, -10.0, 10.0, -5.0, 1.0))

    def _predict(self, u_b):
        """x <- the predictor (module docstring) for boundary values u_b."""
        x, arr = self._x, self.u.x.array
        past = self._history[::-1]
        # The order whose extrapolated boundary misses u_b least, the highest of those that
        # tie to round-off (a path straight in the boundary values need not be straight in the
        # interior). The same on every rank (boundary values are replicated), so every rank
        # takes the same predictor. miss[0] is the boundary increment itself.
        miss = [np.linalg.norm(u_b - sum(c * p[0] for c, p in zip(coef, past)))
                for coef in self._EXTRAPOLATE[:len(past)]]
        order = max(p for p, m in enumerate(miss) if m <= min(miss) + 1e-10 * miss[0]) if miss else 0
        if order > 0:
            coef = self._EXTRAPOLATE[order]
            arr[:] = sum(c * p[1] for c, p in zip(coef, past))
            x.stateIncrease()
            # The residual there, to first order: the same combination of the residuals the
            # solves converged to (which the combination amplifies, in norm up to 16x at order 4).
            residual = sum(c * p[2] for c, p in zip(coef, past))
        else:
            if self._cached_b is None:
                self._assemble(x, self._b)
                self._cached_b = self._b.getArray().copy()
            residual = self._cached_b
        self._fnorms = []
        self._jacobian_callback(None, x, self._A, self._A)
        # F0: boundary rows k (x_b - g); the interior rows the residual at x (the kept one, or
        # its extrapolation) less K_ib (x_b - g), the coupling the eliminated columns no longer
        # carry.
        gap = x.getArray(readonly=True)[self._own_rows] - self._g
        self._gap_vec.getArray()[:] = gap[self._cols_order]
        self._gap_vec.stateIncrease()
        self._K_b.mult(self._gap_vec, self._lift)
        f0 = self._f0.getArray()
        f0[:] = residual - self._lift.getArray(readonly=True)
        f0[self._own_rows] = self._k * gap
        self._f0.stateIncrease()
        ksp = self.snes.getKSP()
        ksp.setOperators(self._A, self._A)
        ksp.solve(self._f0, self._dx)
        x.axpy(-1.0, self._dx)
        x.ghostUpdate(PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        arr.reshape(-1, self._bs)[self._bc_blocks] = u_b[self._bc_pos]
        x.stateIncrease()

    def _newton(self, u_b):
        self._g_full = u_b
        self._g = u_b[self._own_pos].ravel()
        self._predict(u_b)
        self._fnorms = []
        self._x.copy(self._xs)
        self.snes.solve(None, self._xs)
        self._xs.copy(self._x)
        self._x.ghostUpdate(PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        reason = self.snes.getConvergedReason()
        self.newton_iterations = 1 + self.snes.getIterationNumber()
        self.residual_norms = list(self._fnorms)
        if reason <= 0:
            given = petsc_options.given(self._prefix)  # a -solid_pc_type ilu, say, may be the cause
            norms = (f"residual norms {[f'{r:.3e}' for r in self._fnorms[-4:]]}" if self._fnorms else
                     "the residual not finite at its first point (the predictor's)")  # SNES tests NaN first
            raise SolidSolveError(
                f"solid Newton solve failed: SNES reason {_REASONS.get(reason, reason)} "
                f"({reason}) after {self.newton_iterations} iterations, {norms}; worst J = {self._safe_min_j():.4g}"
                + (f" (PETSc options given: {' '.join(given)})" if given else ""))
        # Exactly the prescribed values (Newton leaves them within an ulp or so).
        arr = self.u.x.array
        arr.reshape(-1, self._bs)[self._bc_blocks] = u_b[self._bc_pos]
        self._x.stateIncrease()
        worst = self.min_jacobian()
        if not worst > 0:
            raise SolidSolveError(f"solid inverted: worst J = det F = {worst:.4g} <= 0 "
                                  f"(Newton converged, {self.newton_iterations} iterations)")
        b = self._b.getArray()
        b[self._own_rows] = self._reaction_rows  # the unconstrained residual, for next time
        self._cached_b = b.copy()
        self._history = (self._history + [(u_b, arr.copy(), self._cached_b)])[-len(self._EXTRAPOLATE):]
        # A reused tangent is refreshed at the next solve (at the converged state) when
        # it left SNES more than REFRESH_ITERATIONS iterations, or when the iterations since
        # the last refresh add up to REFRESH_BUDGET. A refresh (assembly + blocked Cholesky,
        # 35 ms at n = 128) costs ~15 back-solves or ~10 Newton iterations: in the collagen study
        # (case II, steps 0-130) a solid step took 34.7 / 32.3 / 32.7 / 34.0 / 35.2 ms with
        # REFRESH_ITERATIONS = 2 / 3 / 4 / 5 / 6, and the budget (48-200) changed nothing.
        its = self.snes.getIterationNumber()
        self._extra_its += its
        self._stale = self.reuse_jacobian and (its > REFRESH_ITERATIONS or self._extra_its >= REFRESH_BUDGET)

    def _restore(self, arr, cached_b=None, g_full=None):
        self.u.x.array[:] = arr
        self._x.stateIncrease()
        self._cached_b = cached_b
        self._history = []
        if g_full is not None:
            self._g_full = g_full

    def _safe_min_j(self):
        self._x.ghostUpdate(PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        return self.min_jacobian()

    def min_jacobian(self):
        """min det F over the quadrature points of every cell (global), current state."""
        local = compat.eval_expression(self._detF, self.mesh.mesh, self._owned_cells)
        m = float(np.min(local)) if local.size else np.inf
        if np.isnan(local).any():
            m = -np.inf  # a NaN J (e.g. J^(-2/3) of a negative J) is an inversion too
        return self.comm.allreduce(m, op=MPI.MIN)

    def reaction(self):
        """The reaction forces (M, dim) of the last solve."""
        return self._reaction.copy()

    def strain_energy(self):
        """Total strain energy int psi dX of the current state (global, every rank).

        Raises MaterialDomainError where it is not finite: psi is used outside its domain (its
        stress, and so the solve, may be finite there: Gent's log past its limit)."""
        E = self.comm.allreduce(fem.assemble_scalar(self._energy_form), op=MPI.SUM)
        if not math.isfinite(E):
            name = getattr(self.material, "name", type(self.material).__name__)
            raise MaterialDomainError(f"the strain energy is {E}: material {name!r}: psi is not finite somewhere "
                                      f"in the solid, used outside its domain or at a singularity there (e.g. a log "
                                      f"or a power of a negative number: Gent's ln(1 - (I1 - 3)/Jm) at or past its "
                                      f"limit)")
        return E

    # The state is everything the next solve's result depends on, as one flat array of this
    # rank's share: the displacement, the kept residual, the boundary values, the last
    # solutions and their residuals (the predictor's), and with reuse_jacobian the state the
    # lagged tangent was assembled at (set_state assembles it there again: the same matrix, so
    # the same factors). After a header:
    # -2 (this layout), n_u, n_b, n_g, n_history, has_b, has_jac, jac_ready, stale, extra_its,
    # n_loads; fsi before the loads were state wrote the 9 from n_u to extra_its.
    _HEADER, _LAYOUT = 11, -2

    def state(self):
        """This rank's whole solver state as one flat float array (for checkpoints): equal
        states give bitwise equal next solves."""
        n_u, g = self.u.x.array.size, np.asarray(self._g_full, dtype=float).ravel()
        b = self._cached_b if self._cached_b is not None else np.zeros(0)
        jac = self._jac_x if (self._jac_x is not None and self._jac_ready) else np.zeros(0)
        traction, body = self._loads()
        loads = [np.ravel(t) for t in traction] + ([] if body is None else [np.ravel(body)])
        n_loads = sum(x.size for x in loads)
        head = [self._LAYOUT, n_u, b.size, g.size, len(self._history), self._cached_b is not None, jac.size > 0,
                self._jac_ready, self._stale, self._extra_its, n_loads]
        parts = [np.array(head, dtype=float), self.u.x.array, b, g, jac]
        for g_past, u_past, b_past in self._history:
            parts += [np.ravel(g_past), u_past, b_past]
        parts += loads  # the dead loads' values, last
        return np.concatenate([np.asarray(p, dtype=float).ravel() for p in parts])

    def set_state(self, arr):
        """Restore a :meth:`state` (or a bare displacement dof array: then the memory of past
        solves is dropped)."""
        a = np.asarray(arr, dtype=float).ravel()
        n_u, M, n_res = self.u.x.array.size, self.num_boundary_dofs * self.dim, self._b.getLocalSize()
        n_loads = sum(c.value.size for c in self._traction.values()) + (0 if self._body is None else self.dim)
        # Checked on every rank, then agreed: a rank that raised alone would leave the others
        # waiting in the collectives below.
        bare = a.size == n_u
        # This layout, or that of fsi before the loads were part of the state (a 9-number
        # header from n_u on, no loads: the solid's current loads stay).
        current = a.size > 0 and a[0] == self._LAYOUT
        header, stored_loads = (self._HEADER, n_loads) if current else (self._HEADER - 2, 0)
        head = (np.nan_to_num(a[header - 9 - current: header], nan=-1, posinf=-1, neginf=-1).astype(np.int64)
                if a.size >= header else np.zeros(9 + current, int))
        n_b, n_hist, has_b, has_jac = int(head[1]), int(head[3]), bool(head[4]), bool(head[5])
        size = header + n_u * (1 + has_jac) + n_b + M + n_hist * (M + n_u + n_res) + stored_loads
        fits = (head[0] == n_u and n_b in (0, n_res) and head[2] == M and 0 <= n_hist <= len(self._EXTRAPOLATE)
                and a.size == size and (not current or head[9] == n_loads))
        error = None
        if not np.all(np.isfinite(a)):
            error = f"a solid state must be finite, got {int(np.sum(~np.isfinite(a)))} non-finite entries"
        elif not bare and not fits:
            error = (f"a solid state of size {a.size} does not fit this solid ({n_u} dofs on this rank, "
                     f"{self.num_boundary_dofs} boundary points): another mesh or rank count?")
        self._agree(error)
        if self.comm.allreduce(bare, op=MPI.LOR):  # a bare displacement (on some rank: on all)
            self._restore(a.copy())
            self._g_full = self.boundary_displacement()
            self._jac_ready = False
            return
        pos = header

        def take(n):
            nonlocal pos
            pos += n
            return a[pos - n: pos].copy()

        u, b, g = take(n_u), take(n_b), take(M).reshape(-1, self.dim)
        jac = take(n_u) if has_jac else None
        history = [(take(M).reshape(-1, self.dim), take(n_u), take(n_res)) for _ in range(n_hist)]
        if stored_loads:
            loads = take(stored_loads)
            sizes = np.cumsum([c.value.size for c in self._traction.values()])
            self._set_load_values((np.split(loads[: sizes[-1] if len(sizes) else 0], sizes[:-1]),
                                   None if self._body is None else loads[loads.size - self.dim:]))
        if has_jac:  # the lagged tangent, assembled where it was
            self.u.x.array[:] = jac
            self._x.stateIncrease()
            self._assemble_tangent(self._A)
        self._restore(u, b if has_b else None, g)
        self._g = g[self._own_pos].ravel()
        self._history = history
        self._jac_ready = bool(head[6]) and (has_jac or not self.reuse_jacobian)
        self._stale, self._extra_its = bool(head[7]), int(head[8])
        self._reaction = self._gather_reaction(b[self._own_rows] if has_b else np.zeros(len(self._own_rows)))

    def boundary_displacement(self):
        """The boundary dofs' current displacement (M, dim), the same on every rank."""
        out = np.zeros((self.num_boundary_dofs, self.dim))
        out[self._own_pos] = self.u.x.array.reshape(-1, self._bs)[self._own_blocks]
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)
        return out

    def assemble_residual(self):
        """Unconstrained residual of this rank's owned dofs at the current state."""
        self._assemble(self._x, self._b)
        return self._b.getArray().copy()

    def assemble_jacobian(self, bcs=False):
        """A new assembled tangent matrix (PETSc Mat) at the current state."""
        self._x.ghostUpdate(PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        A = fem_petsc.assemble_matrix(self._jacobian_form)
        A.assemble()
        if bcs:
            A.zeroRows(self._own_rows_global, diag=self._k)
        return A

    def displacement_at(self, point):
        """Displacement (dim,) at the dof nearest ``point`` (a node of the mesh)."""
        p = self._vector(point, "point")
        n_owned = self.V.dofmap.index_map.size_local
        xyz = self.V.tabulate_dof_coordinates()[:n_owned, :self.dim]
        d = np.linalg.norm(xyz - p, axis=1)
        i = int(np.argmin(d)) if len(d) else -1
        best = self.comm.allreduce((d[i] if i >= 0 else np.inf, self.comm.rank), op=MPI.MINLOC)
        val = self.u.x.array.reshape(-1, self._bs)[i].copy() if self.comm.rank == best[1] else None
        return self.comm.bcast(val, root=best[1])

    # -- output ---------------------------------------------------------------------
    def write_fields(self, out, t=0.0):
        """Append displacement, Cauchy stress and von Mises at time t to ``out``: a
        :class:`~fsi.solid.output.SolidOutput` or a path (.xdmf; opened once, kept open)."""
        from fsi.solid.output import SolidOutput

        if not isinstance(out, SolidOutput):
            key = str(out)
            if key not in self._outputs:
                self._outputs[key] = SolidOutput(self, key)
            out = self._outputs[key]
        out.write(t)

    def plot_data(self):
        """Deformed vertices (Nv, 2), triangles (Nc, 3), per-cell von Mises: on rank 0."""
        from fsi.solid.output import plot_data

        return plot_data(self)

    def close(self):
        for out in self._outputs.values():
            out.close()
        self._outputs = {}


class _NestedDissectionCholesky:
    """A PETSc Python PC: Cholesky of the tangent (BAIJ, a block a node), factored as a copy
    permuted into a nested-dissection order of its nodes. PCCHOLESKY cannot reorder a blocked
    matrix, and on AIJ with the same ordering (the same fill) it factors in scalar code; here
    PETSc's blocked kernels run: the factorisation 2x faster (24 against 52 ms at 19 488 dofs),
    though the back-solve is 1.8x slower (2.6 against 1.4 ms)."""

    def __init__(self):
        self._order = None
        self._ksp = PETSc.KSP().create(PETSc.COMM_SELF)
        self._ksp.setType("preonly")
        pc = self._ksp.getPC()
        pc.setType("cholesky")
        pc.setFactorSolverType("petsc")
        pc.setFactorOrdering("natural")

    def setUp(self, pc):
        A, _ = pc.getOperators()
        if self._order is None or self._order.getSize() != A.getSize()[0]:
            # The order of the nodes (for BAIJ one index a node), each node's dofs together.
            bs, nodes = A.getBlockSize(), A.getOrdering("nd")[0].getIndices()
            if bs > 1 and len(nodes) * bs == A.getSize()[0]:
                nodes = (bs * nodes[:, None] + np.arange(bs)).ravel()
            self._index = nodes.astype(PETSc.IntType)
            self._order = PETSc.IS().createGeneral(self._index, comm=PETSc.COMM_SELF)
            self._b, self._x = A.createVecs()
            self._P = None
        # P[i, j] = A[index[i], index[j]], into the same matrix each time: the factorisation's
        # symbolic phase is then done once (measured: 24 against 28 ms a refresh).
        self._P = A.createSubMatrix(self._order, self._order, submat=self._P)
        self._ksp.setOperators(self._P)
        self._ksp.setUp()

    def apply(self, pc, b, x):
        self._b.getArray()[:] = b.getArray(readonly=True)[self._index]
        self._b.stateIncrease()
        self._ksp.solve(self._b, self._x)
        out = x.getArray()
        if self._ksp.getConvergedReason() < 0:  # e.g. a zero pivot: Newton sees the failure
            out[:] = np.nan
        else:
            out[self._index] = self._x.getArray(readonly=True)
        x.stateIncrease()


def _insert_command_line_options(prefix):
    """Copy ``-<prefix>...`` options from sys.argv into PETSc's options database.

    petsc4py reads the command line only if initialised with it before dolfinx
    imports PETSc; this makes ``-solid_snes_monitor`` work regardless.
    """
    opts = PETSc.Options()
    have = opts.getAll()  # not hasName: that marks an option used (petsc_options.unused)
    for key, value in petsc_options.split(sys.argv[1:], prefix)[0]:
        if key not in have:
            opts.setValue(key, "" if value is None else value)


def _outward_pieces(ends, cell_dofs, xyz, marker, degree):
    """The boundary facet whose vertex dofs are ``ends`` (of the cell with ``cell_dofs``, dof
    coordinates ``xyz``) as segments or triangles of markers, normal outward (the cell's other
    vertex lies behind it): above degree 1, those of the Lagrange lattice of the facet's dofs."""
    tdim = len(ends)
    other = next(int(d) for d in cell_dofs[:tdim + 1] if int(d) not in ends)
    x = xyz[ends]
    if tdim == 2:  # outward already: the cell on the left of a -> b
        outward = np.cross(x[1] - x[0], xyz[other] - x[0]) > 0
    else:  # outward already: the cell behind (a, b, c)
        outward = np.dot(np.cross(x[1] - x[0], x[2] - x[0]), xyz[other] - x[0]) < 0
    if not outward:
        ends = [ends[0], ends[2], ends[1]] if tdim == 3 else ends[::-1]
    if degree == 1:
        return [[marker[d] for d in ends]]
    # Each of the facet's dofs at its lattice point: degree x its coordinates along the facet's
    # edges from its first vertex (straight-sided cells: meshes.py).
    x, p = xyz[ends], degree
    T = (x[1:] - x[0]).T
    lam = np.linalg.lstsq(T, (xyz[cell_dofs] - x[0]).T, rcond=None)[0]
    on = np.linalg.norm(T @ lam - (xyz[cell_dofs] - x[0]).T, axis=0) <= 1e-9 * np.linalg.norm(T)
    at = {tuple(np.rint(p * lam[:, k]).astype(int)): marker[int(cell_dofs[k])] for k in np.flatnonzero(on)}
    if tdim == 2:
        return [[at[(i,)], at[(i + 1,)]] for i in range(p)]
    up = [[at[i, j], at[i + 1, j], at[i, j + 1]] for i in range(p) for j in range(p - i)]
    down = [[at[i + 1, j], at[i + 1, j + 1], at[i, j + 1]] for i in range(p - 1) for j in range(p - 1 - i)]
    return up + down


def _closed(simplices):
    """``simplices`` (outward rows) once each, in a partition-independent order, if they close a
    surface (each directed edge, or in 2D each marker as start, met by its reverse); else None."""
    if simplices.shape[1] == 3:  # each triangle from its least marker (cyclic: orientation kept)
        simplices = np.array([np.roll(r, -int(np.argmin(r))) for r in simplices]).reshape(-1, 3)
    simplices = np.unique(simplices, axis=0)
    if simplices.shape[1] == 2:
        closes = np.array_equal(np.sort(simplices[:, 0]), np.sort(simplices[:, 1]))
    else:
        edges = np.concatenate([simplices[:, [0, 1]], simplices[:, [1, 2]], simplices[:, [2, 0]]])
        closes = np.array_equal(np.unique(edges, axis=0), np.unique(edges[:, ::-1], axis=0)) and len(
            np.unique(edges, axis=0)) == len(edges)
    return simplices if closes else None


def _geometric_order(x):
    """A partition-independent order of boundary points.

    2D: by angle about the centroid, then radius (along a star-shaped boundary);
    3D: lexicographic. The centroid is summed in a sorted order, so it is bitwise the
    same however the points were gathered.
    """
    lex = np.lexsort(x.T[::-1])
    if x.shape[1] != 2:
        return lex
    c = x[lex].mean(axis=0)
    d = x - c
    return np.lexsort((np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0])))

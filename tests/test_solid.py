"""The hyperelastic solid: derivatives, patch test, reactions, Cook's membrane, MPI, errors."""

import contextlib
import math
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import ufl
from dolfinx import fem
from dolfinx.mesh import create_unit_cube, create_unit_square
from mpi4py import MPI

from fsi.errors import ConfigError, SolidSolveError
from fsi.solid import (HolzapfelGasserOgden, Material, MooneyRivlin, NeoHookean, QuasiStaticSolid,
                       SaintVenantKirchhoff, ball_mesh, cylinder_mesh, disk_mesh, load_mesh,
                       make_material, polygon_mesh)
from fsi.solid import compat
from fsi.solid.solver import embed_plane_strain

ROOT = Path(__file__).resolve().parents[1]


def gent(F):
    # A user's own energy (Gent, compressible): one function of F.
    J = ufl.det(F)
    I1bar = ufl.tr(F.T * F) * J ** (-2.0 / 3.0)
    return -0.5 * 1.0 * 5.0 * ufl.ln(1 - (I1bar - 3) / 5.0) + 2.0 / 2 * (J - 1) ** 2


MATERIALS = {
    "neo-hookean": lambda: NeoHookean(E=1.0, nu=0.3),
    "svk": lambda: SaintVenantKirchhoff(E=1.0, nu=0.3),
    "mooney-rivlin": lambda: MooneyRivlin(c10=0.3, c01=0.1, kappa=2.0),
    "hgo": lambda: HolzapfelGasserOgden(mu=0.5, kappa=2.0, k1=1.0, k2=2.0, dispersion=0.1,
                                        fibres=[(1, 1, 0), (1, -1, 0)]),
    "user-gent": lambda: Material(psi=gent, name="gent"),
}


def _smooth(x, dim, seed, amp):
    rng = np.random.default_rng(seed)
    k = rng.uniform(0.5, 2.0, size=(dim, dim))
    ph = rng.uniform(0, 2 * np.pi, size=dim)
    return np.array([amp * np.sin(np.pi * (x[:dim].T @ k[i]) + ph[i]) for i in range(dim)])


# -- derivatives ------------------------------------------------------------------------------
# Every material in 2D and 3D; the user's Gent energy in 2D (one user material check).
@pytest.mark.parametrize("name, dim", [(m, d) for m in MATERIALS for d in (2, 3) if (m, d) != ("user-gent", 3)])
def test_taylor_jacobian(name, dim):
    """|R(u + e w) - R(u) - e J(u) w| = O(e^2): the tangent is the residual's derivative."""
    comm = MPI.COMM_SELF
    msh = create_unit_square(comm, 3, 3) if dim == 2 else create_unit_cube(comm, 2, 2, 2)
    solid = QuasiStaticSolid(msh, MATERIALS[name](), degree=1)
    u, V = solid.u, solid.V
    # A stretch along x (fibres in tension, away from the HGO kink) plus a smooth field.
    u.interpolate(lambda x: _smooth(x, dim, 1, 0.05) + np.vstack([0.2 * x[0]] + [0 * x[0]] * (dim - 1)))
    u0 = u.x.array.copy()
    w = fem.Function(V)
    w.interpolate(lambda x: _smooth(x, dim, 2, 1.0))
    R0 = solid.assemble_residual()
    A = solid.assemble_jacobian()
    Jw = compat.petsc_vector(w).duplicate()
    A.mult(compat.petsc_vector(w), Jw)
    jw = Jw.getArray().copy()
    eps = 1e-2 * 0.5 ** np.arange(5)
    err = []
    for e in eps:
        u.x.array[:] = u0 + e * w.x.array
        err.append(np.linalg.norm(solid.assemble_residual() - R0 - e * jw))
    u.x.array[:] = u0
    order = np.polyfit(np.log(eps), np.log(err), 1)[0]
    assert order >= 1.9, f"{name} {dim}D Taylor order {order:.3f}, errors {err}"


# -- patch test -------------------------------------------------------------------------------
def neo_hookean_piola(Fin, mu, kappa):
    """Closed-form first Piola stress of the seed's Neo-Hookean, plane strain (numpy)."""
    F = np.eye(3)
    F[:2, :2] = Fin
    J = np.linalg.det(F)
    Finv_T = np.linalg.inv(F).T
    I1 = np.trace(F.T @ F)
    P = mu * J ** (-2 / 3) * (F - I1 / 3 * Finv_T) + kappa * (J - 1) * J * Finv_T
    return P[:2, :2]


def test_affine_patch():
    """Affine boundary data: affine interior to 1e-10, side reactions = P n x length."""
    mat = NeoHookean(E=3.0, nu=0.3)
    m = polygon_mesh([(0, 0), (1, 0), (1, 1), (0, 1)], spacing=0.25, comm=MPI.COMM_WORLD)
    solid = QuasiStaticSolid(m, mat, degree=1, rtol=1e-13)
    G = np.array([[0.12, 0.05], [-0.07, -0.09]])
    c = np.array([0.01, -0.02])
    X = solid.boundary_points
    R = solid.solve(X @ G.T + c)
    xyz = solid.V.tabulate_dof_coordinates()[:, :2]
    exact = xyz @ G.T + c
    assert np.abs(solid.u.x.array.reshape(-1, 2) - exact).max() < 1e-10
    P = neo_hookean_piola(np.eye(2) + G, mat.mu, mat.kappa)
    tol = 1e-8 * np.linalg.norm(P)
    corners = {(0, 0), (1, 0), (1, 1), (0, 1)}
    is_corner = np.array([tuple(np.round(p, 12)) in corners for p in X])
    sides = [(0, 0.0, (-1, 0)), (0, 1.0, (1, 0)), (1, 0.0, (0, -1)), (1, 1.0, (0, 1))]
    for axis, val, n in sides:
        on = np.isclose(X[:, axis], val)
        s = np.sort(X[on, 1 - axis])
        # Interior nodes of a side carry its traction over all but half its end edges.
        length = 1.0 - (s[1] - s[0]) / 2 - (s[-1] - s[-2]) / 2
        got = R[on & ~is_corner].sum(axis=0)
        assert np.linalg.norm(got - P @ np.array(n) * length) <= tol * length, (axis, val)
    for corner in corners:
        i = np.flatnonzero(np.all(np.isclose(X, corner), axis=1))[0]
        share = np.zeros(2)
        for axis, val, n in sides:
            if np.isclose(corner[axis], val):
                s = np.sort(X[np.isclose(X[:, axis], val), 1 - axis])
                end = (s[1] - s[0]) if np.isclose(corner[1 - axis], s[0]) else (s[-1] - s[-2])
                share += P @ np.array(n) * end / 2
        assert np.linalg.norm(R[i] - share) <= tol
    psi = (mat.mu / 2 * (np.trace((np.eye(2) + G).T @ (np.eye(2) + G)) + 1)
           / np.linalg.det(np.eye(2) + G) ** (2 / 3) - 1.5 * mat.mu
           + mat.kappa / 2 * (np.linalg.det(np.eye(2) + G) - 1) ** 2)
    assert abs(solid.strain_energy() - psi) <= 1e-10 * psi


def test_zero_displacement_zero_force():
    m = disk_mesh(spacing=0.05, comm=MPI.COMM_WORLD)
    solid = QuasiStaticSolid(m, NeoHookean(E=2.0e7, nu=0.27))
    R = solid.solve(np.zeros_like(solid.boundary_points))
    assert np.abs(R).max() <= 1e-9 and abs(solid.strain_energy()) <= 1e-12
    assert solid.newton_iterations <= 1


def test_virtual_work():
    """sum_a F_a . du_a = d/de E(u_b + e du_b) for a random smooth boundary perturbation."""
    m = disk_mesh(spacing=0.04, comm=MPI.COMM_WORLD)
    solid = QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.27), rtol=1e-13)
    X = solid.boundary_points
    ub = np.zeros_like(X)
    ub[:, 1] = -0.1 * (X[:, 1] - 0.5)
    du = _smooth(X.T, 2, 7, 0.02).T
    F = solid.solve(ub)
    work = float(np.sum(F * du))
    e = 1e-4
    solid.solve(ub + e * du)
    Ep = solid.strain_energy()
    solid.solve(ub - e * du)
    Em = solid.strain_energy()
    fd = (Ep - Em) / (2 * e)
    assert abs(work - fd) <= 1e-6 * abs(work), (work, fd)


# -- Cook's membrane --------------------------------------------------------------------------
COOK_REF = 23.96  # vertical displacement of the loaded edge's midpoint (48, 52) per unit load


def cook(spacing, degree, load, **kw):
    m = load_mesh(ROOT / "meshes" / "cook.geo", spacing=spacing, comm=MPI.COMM_WORLD)
    # Plane strain E = 15/16, nu = 1/4 is the classic plane stress E = 1, nu = 1/3.
    solid = QuasiStaticSolid(m, NeoHookean(E=15 / 16, nu=1 / 4), degree=degree,
                             dirichlet_tags=(1,), traction_tags=(3,), **kw)
    solid.solve(None, traction=(0.0, load / 16.0))
    return solid


def test_loads_change_nothing_when_refused_or_failed():
    """A bad load value, or a solve that fails with new loads, leaves the loads (and the state)
    as they were."""
    solid = cook(8.0, 1, 1e-4, body_force=True, max_bisections=0)
    loads, state = solid._loads(), solid.state()
    with pytest.raises(ConfigError, match="body_force"):
        solid.set_loads(traction=(0.0, 1.0), body_force=(1.0, np.nan))
    with pytest.raises(SolidSolveError):
        solid.solve(None, traction=(0.0, 50.0))  # far past what the membrane can carry
    for a, b in zip(solid._loads()[0] + [solid._loads()[1]], loads[0] + [loads[1]]):
        assert np.array_equal(a, b)
    assert np.array_equal(solid.state(), state)


def test_cook_small_load():
    eps = 1e-4
    vals = [cook(h, 2, eps).displacement_at((48, 52))[1] / eps for h in (4.0, 2.0)]
    err = [abs(v / COOK_REF - 1) for v in vals]
    assert err[-1] < 0.005 and err[-1] < err[0] + 1e-4, vals


@pytest.mark.slow
def test_cook_small_load_refinement():
    eps = 1e-4
    for degree, hs in ((1, (2.0, 1.0, 0.5)), (2, (4.0, 2.0, 1.0))):
        vals = [cook(h, degree, eps).displacement_at((48, 52))[1] / eps for h in hs]
        # Converging (the changes shrink) to the reference within 0.5 %.
        assert abs(vals[2] - vals[1]) < abs(vals[1] - vals[0]), (degree, vals)
        assert abs(vals[-1] / COOK_REF - 1) < 0.005, (degree, vals)


def test_newton_quadratic():
    """A large load: Newton's residuals fall quadratically, log r_{k+1} / log r_k -> 2."""
    solid = cook(4.0, 1, 0.3, rtol=1e-15, max_bisections=0)
    r = np.array(solid.residual_norms)
    r = r / r[0] if r[0] > 0 else r
    # The asymptotic range: below 1e-2 of the first, above round-off.
    pairs = [(a, b) for a, b in zip(r[:-1], r[1:]) if a < 1e-2 and b > 1e-13]
    assert len(pairs) >= 1, r
    slope = np.polyfit(np.log([a for a, _ in pairs]), np.log([b for _, b in pairs]), 1)[0] \
        if len(pairs) > 1 else np.log(pairs[0][1]) / np.log(pairs[0][0])
    assert slope >= 1.8, (slope, r)


@pytest.mark.parametrize("reuse", [False, True])
def test_predictor_extrapolates_smooth_paths(reuse):
    """Along an evenly stepped smooth boundary path the predictor extrapolates the last five
    solutions (order 4): Newton's first residual shrinks like the step to the power >= 4.5 (5 in
    theory), against 2 (here 2.4) for the tangent step alone (the same solve from the same
    state with the memory dropped), and the answers agree to tolerance."""
    m = disk_mesh(spacing=0.05, comm=MPI.COMM_WORLD)
    solid = QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.3), rtol=1e-10, reuse_jacobian=reuse)
    d = solid.boundary_points - 0.5
    shape = np.column_stack([d[:, 0] * d[:, 1], 0.5 * d[:, 0] ** 2 - d[:, 1] ** 2])  # smooth, nonaffine

    def u_b(s):
        return s * shape + 0.1 * s**2 * d[:, ::-1] + 0.3 * s**3 * shape[:, ::-1]

    steps, extrapolated, tangent = [0.08, 0.04, 0.02], [], []
    for ds in steps:
        solid.set_state(np.zeros_like(solid.u.x.array))
        for k in range(1, 6):
            solid.solve(u_b(1 + ds * k))
        u = solid.u.x.array.copy()
        R3 = solid.solve(u_b(1 + 6 * ds))
        extrapolated.append(solid.residual_norms[0])
        solid.set_state(u)  # the displacement alone: the memory of past solves dropped
        R0 = solid.solve(u_b(1 + 6 * ds))
        tangent.append(solid.residual_norms[0])
        assert np.abs(R3 - R0).max() <= 1e-8 * np.abs(R0).max()
    rate = lambda r: np.polyfit(np.log(steps), np.log(r), 1)[0]  # noqa: E731
    assert rate(extrapolated) >= 4.5 and 1.8 <= rate(tangent) <= 2.6, (extrapolated, tangent)  # 1.5: a stale lift
    assert extrapolated[-1] <= 0.01 * tangent[-1], (extrapolated, tangent)


def test_predictor_rows_extrapolate_polynomials_exactly():
    """Row k of the predictor's table takes the last k + 1 values of a path to its next value:
    exact for every polynomial of degree <= k, not for degree k + 1 (row k is order k's)."""
    for k, row in enumerate(QuasiStaticSolid._EXTRAPOLATE):
        assert len(row) == k + 1
        past = -np.arange(1.0, k + 2)  # the last values at steps -1, -2, ...; the next at 0
        for degree in range(k + 2):
            next_value = sum(c * t**degree for c, t in zip(row, past))
            assert (next_value == 0.0 ** degree) == (degree <= k), (k, degree, next_value)


def test_predictor_on_a_straight_path():
    """Boundary values moving along a straight line: every extrapolation order of at least 1
    hits them to round-off, and the predictor takes the highest (the interior's path is not
    straight): from the fourth step on each solve converges at its first residual."""
    m = disk_mesh(spacing=0.025, comm=MPI.COMM_WORLD)
    solid = QuasiStaticSolid(m, NeoHookean(E=2e7, nu=0.27), reuse_jacobian=True)
    X = solid.boundary_points - 0.5
    u_b = np.column_stack([np.zeros(len(X)), -0.5 * X[:, 1] * np.abs(X[:, 1])])  # a squeeze
    solid.solve(u_b)
    theta = np.arctan2(X[:, 1], X[:, 0])
    d = 2e-5 * np.cos(2 * theta)[:, None] * np.column_stack([np.cos(theta), np.sin(theta)])
    its = []
    for k in range(1, 9):
        solid.solve(u_b + k * d)
        its.append(solid.newton_iterations)
    assert its[3:] == [1] * 5, its


def test_a_retry_with_fresh_tangents_ends_with_them(monkeypatch):
    """A solve whose lagged-tangent attempt fails is retried with a fresh tangent every
    iteration; that mode ends with the retry, so the solves after it reuse their tangent again
    (had it stayed on, every later iteration would have refactorised)."""
    from fsi.errors import SolidSolveError

    m = disk_mesh(spacing=0.05, comm=MPI.COMM_WORLD)
    solid = QuasiStaticSolid(m, NeoHookean(E=2e7, nu=0.27), reuse_jacobian=True)
    X = solid.boundary_points - 0.5
    u_b = np.column_stack([np.zeros(len(X)), -0.2 * X[:, 1] * np.abs(X[:, 1])])
    solid.solve(u_b)
    newton, modes = solid._newton, []

    def first_fails(g):  # the lagged attempt fails (as a kink in psi can make it), the retry not
        modes.append(solid._full_newton)
        if len(modes) == 1:
            raise SolidSolveError("injected")
        return newton(g)

    monkeypatch.setattr(solid, "_newton", first_fails)
    solid.solve(1.01 * u_b)
    assert modes == [False, True] and solid._full_newton is False
    monkeypatch.setattr(solid, "_newton", newton)
    assembled = []
    tangent = solid._assemble_tangent
    monkeypatch.setattr(solid, "_assemble_tangent", lambda A: assembled.append(1) or tangent(A))
    solid.solve(1.3 * u_b)  # a step that takes Newton iterations: the retry's tangent serves them
    assert solid.newton_iterations >= 3 and len(assembled) <= 1, (solid.newton_iterations, assembled)


def test_user_pc_from_options():
    """PETSc options name a factorisation of the user's own (PCCHOLESKY reordering by nested
    dissection, which factors AIJ only; or LU): it replaces the blocked default, and the
    answer is the same to the tolerance."""
    from petsc4py import PETSc

    m = disk_mesh(spacing=0.05, comm=MPI.COMM_WORLD)
    ours = QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.3), rtol=1e-12)
    opts = PETSc.Options()
    assert ours.snes.getKSP().getPC().getType() == "python"
    u_b = 0.05 * (ours.boundary_points - 0.5) ** 2
    R0 = ours.solve(u_b)
    for given, pc_type in (({"pc_factor_mat_ordering_type": "rcm"}, "cholesky"), ({"pc_type": "lu"}, "lu")):
        for key, value in given.items():
            opts["mine_" + key] = value
        try:
            theirs = QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.3), rtol=1e-12, petsc_prefix="mine_")
        finally:
            for key in given:
                opts.delValue("mine_" + key)
        pc = theirs.snes.getKSP().getPC()
        assert pc.getType() == pc_type and theirs._A.getType() == "seqaij"
        assert np.abs(theirs.solve(u_b) - R0).max() <= 1e-9 * np.abs(R0).max()


@pytest.mark.parametrize("search", ["basic", "bt"])
def test_line_search_base_point_survives_its_trials(search):
    """Evaluating the residual at a trial point leaves SNES's iterate where it was (a
    backtracking search steps from it: X - lambda Y, not from the last trial), with the
    default full steps and with a user's -<prefix>snes_linesearch_type bt; and the default
    leaves no option behind for other objects with the prefix."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    if search == "bt":
        opts["ls_snes_linesearch_type"] = "bt"
    try:
        m = create_unit_square(MPI.COMM_WORLD, 8, 8)
        s = QuasiStaticSolid(m, HolzapfelGasserOgden(k1=5.0, k2=20.0, fibres=[[1, 1], [1, -1]], mu=1.0, kappa=5.0),
                             petsc_prefix="ls_", max_bisections=0, max_iterations=50)
    finally:
        opts.delValue("ls_snes_linesearch_type")
    assert not opts.hasName("ls_snes_linesearch_type")
    moved, trials, residual = [], [0], s._residual_callback

    def watched(snes, x, b):
        before = snes.getSolution().getArray(readonly=True).copy()
        trials[0] += x.handle != snes.getSolution().handle
        residual(snes, x, b)
        moved.append(np.abs(snes.getSolution().getArray(readonly=True) - before).max())

    s.snes.setFunction(watched, s._b)
    X = s.boundary_points
    R = s.solve(np.column_stack([0.2 * X[:, 0] * np.sin(3 * X[:, 1]), 0.2 * X[:, 1] ** 2]))
    assert trials[0] > 0 and max(moved) == 0.0
    assert np.all(np.isfinite(R)) and s.residual_norms[-1] <= 1e-8 * np.linalg.norm(R)


@pytest.mark.parametrize("name", ["neo-hookean", "hgo", "user-gent"])
def test_kernel_flags_change_nothing(name):
    """The solver's kernels are compiled with compat.JIT_FLAGS (-fno-math-errno, for speed):
    their residual and tangent are bitwise those of dolfinx's default flags."""
    from dolfinx.fem import petsc as fem_petsc

    mesh = create_unit_square(MPI.COMM_WORLD, 6, 6)
    V = compat.function_space(mesh, "Lagrange", 1, (2,))
    u, v, du = fem.Function(V), ufl.TestFunction(V), ufl.TrialFunction(V)
    u.interpolate(lambda x: _smooth(x, 2, 3, 0.1))
    F3 = embed_plane_strain(ufl.Identity(2) + ufl.grad(u))
    residual = ufl.derivative(MATERIALS[name]().psi(F3) * ufl.dx, u, v)
    for a in (residual, ufl.derivative(residual, u, du)):
        ours, default = compat.form(a), fem.form(a)
        if a is residual:
            x, y = (fem_petsc.assemble_vector(f).getArray() for f in (ours, default))
        else:
            x, y = (fem_petsc.assemble_matrix(f) for f in (ours, default))
            for m in (x, y):
                m.assemble()
            x, y = x.getValuesCSR()[2], y.getValuesCSR()[2]
        assert np.abs(y).max() > 0
        np.testing.assert_array_equal(x, y)


# -- parallel ---------------------------------------------------------------------------------
@pytest.mark.mpi
def test_parallel_matches_serial():
    """The distributed solve gives a serial (COMM_SELF) solve's energy and forces to 1e-10."""
    mat = NeoHookean(E=2.0e7, nu=0.27)
    kw = dict(rtol=1e-13)
    dist = QuasiStaticSolid(disk_mesh(spacing=0.02, comm=MPI.COMM_WORLD), mat, degree=2, **kw)
    ser = QuasiStaticSolid(disk_mesh(spacing=0.02, comm=MPI.COMM_SELF), mat, degree=2, **kw)
    assert np.array_equal(dist.boundary_points, ser.boundary_points)
    X = dist.boundary_points
    ub = np.zeros_like(X)
    ub[:, 1] = -0.1 * (X[:, 1] - 0.5) * (np.abs(X[:, 1] - 0.5) / 0.2) ** 0.5
    ub[:, 0] = 0.01 * np.sin(8 * np.arctan2(X[:, 1] - 0.5, X[:, 0] - 0.5))
    Fd, Fs = dist.solve(ub), ser.solve(ub)
    Ed, Es = dist.strain_energy(), ser.strain_energy()
    assert abs(Ed - Es) <= 1e-10 * abs(Es)
    assert np.abs(Fd - Fs).max() <= 1e-10 * np.abs(Fs).max()
    # Every rank holds the same full arrays.
    assert np.array_equal(MPI.COMM_WORLD.bcast(Fd, root=0), Fd)


# -- errors and I/O ---------------------------------------------------------------------------
@pytest.mark.parametrize("kw, word", [(dict(E=-1.0, nu=0.3), "E"), (dict(E=1.0, nu=0.5), "nu"),
                                      (dict(mu=0.0, kappa=1.0), "mu"),
                                      (dict(mu=1.0, kappa=-2.0), "kappa"),
                                      (dict(E=1.0, mu=1.0), "either")])
def test_bad_parameters(kw, word):
    with pytest.raises(ConfigError, match=word):
        NeoHookean(**kw)


@pytest.mark.parametrize("kw", [dict(rtol=0.0), dict(rtol="1e-8"), dict(atol=-1.0), dict(reuse_ratio=1.0),
                                dict(max_iterations=0), dict(max_iterations=2.5), dict(max_bisections=-1),
                                dict(quadrature_degree=0), dict(rtol=float("nan"))])
def test_bad_solver_parameters_name_themselves(kw):
    (name, value), = kw.items()
    m = create_unit_square(MPI.COMM_WORLD, 2, 2)
    with pytest.raises(ConfigError, match=rf"^{name} = .* is invalid: .* is required"):
        QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.3), **kw)


def test_unknown_material():
    with pytest.raises(ConfigError, match="unknown material 'rubberish'.*neo-hookean"):
        make_material("rubberish", E=1.0, nu=0.3)
    assert isinstance(make_material("Neo-Hookean", E=1.0, nu=0.3), NeoHookean)


def test_a_material_from_a_users_file(tmp_path):
    """make_material("file.py:name") runs the file as python would (a module beside it imports, a
    dataclass under postponed annotations works); a Material subclass gets E and nu if it takes
    them, else none; whatever the user's code raises (sys.exit too) is one ConfigError."""
    (tmp_path / "helper.py").write_text("SHEAR = 3.0\n")
    (tmp_path / "mine.py").write_text(
        "from __future__ import annotations\n"
        "from dataclasses import dataclass\n"
        "import helper\n"
        "from fsi.solid import Material, NeoHookean\n"
        "@dataclass\nclass Params:\n    mu: float = helper.SHEAR\n"
        "class Plain(Material):\n    def psi(self, F):\n        return Params().mu * (F[0, 0] - 1) ** 2\n"
        "class Stiff(NeoHookean):\n    pass\n"
        "class Fails(Material):\n    def __init__(self, E, nu):\n        raise ValueError('no')\n"
        "import sys\n"
        "def leave():\n    sys.exit(3)\n")
    plain = make_material(f"{tmp_path}/mine.py:Plain", E=2.0, nu=0.3)
    assert type(plain).__name__ == "Plain"
    stiff = make_material(f"{tmp_path}/mine.py:Stiff", E=2.0, nu=0.3)
    assert stiff.mu == NeoHookean(E=2.0, nu=0.3).mu
    with pytest.raises(ConfigError, match=r"^solid.material = '.*mine.py:Fails': Fails\(\*\*\{'E': 2.0, 'nu': 0.3\}\) "
                                          r"failed: ValueError: no$"):
        make_material(f"{tmp_path}/mine.py:Fails", E=2.0, nu=0.3)
    (tmp_path / "only_e.py").write_text("from fsi.solid import NeoHookean\n"
                                        "class OnlyE(NeoHookean):\n    def __init__(self, E):\n"
                                        "        super().__init__(E=E, nu=0.25)\n")
    assert make_material(f"{tmp_path}/only_e.py:OnlyE", E=2.0, nu=0.3).mu == NeoHookean(E=2.0, nu=0.25).mu
    # Two files' own helpers of one name: each file gets its own (and sys.path is as it was).
    import sys

    path = list(sys.path)
    for k, shear in ((1, 3.0), (2, 5.0)):
        (tmp_path / f"p{k}").mkdir()
        (tmp_path / f"p{k}" / "params.py").write_text(f"MU = {shear}\n")
        (tmp_path / f"p{k}" / "mat.py").write_text("from params import MU\nfrom fsi.solid import NeoHookean\n"
                                                   "made = NeoHookean(mu=MU, kappa=10.0)\n")
    assert [make_material(f"{tmp_path}/p{k}/mat.py:made").mu for k in (1, 2)] == [3.0, 5.0]
    assert sys.path == path
    (tmp_path / "leaves.py").write_text("import sys\nsys.exit(3)\n")
    with pytest.raises(ConfigError, match=r"running .*leaves.py failed: SystemExit: 3$"):
        make_material(f"{tmp_path}/leaves.py:psi", E=2.0, nu=0.3)
    with pytest.raises(ConfigError, match=r"cannot read .*nothere.py: No such file"):
        make_material(f"{tmp_path}/nothere.py:psi", E=2.0, nu=0.3)


def test_inverted_configuration_restores_state():
    m = disk_mesh(spacing=0.05, comm=MPI.COMM_WORLD)
    solid = QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.3), max_bisections=1)
    X = solid.boundary_points
    ub = np.zeros_like(X)
    ub[:, 1] = -0.05 * (X[:, 1] - 0.5)
    F_ok = solid.solve(ub)
    before = solid.state()
    mirror = ub.copy()
    mirror[:, 0] = -2 * (X[:, 0] - 0.5)  # reflect x: no orientation-preserving map exists
    with pytest.raises(SolidSolveError, match="J"):
        solid.solve(mirror)
    assert np.array_equal(solid.state(), before)
    assert np.allclose(solid.solve(ub), F_ok, rtol=0, atol=1e-9 * np.abs(F_ok).max())
    with pytest.raises(ConfigError, match="shape"):
        solid.solve(ub[:-1])


@pytest.mark.mpi
def test_meshes_3d_and_output(tmp_path):
    b = ball_mesh(spacing=0.15, comm=MPI.COMM_WORLD)
    assert b.dim == 3 and np.all(b.facet_tags.values == 1)
    c = cylinder_mesh(spacing=0.25, comm=MPI.COMM_WORLD)
    tags = set(np.concatenate(MPI.COMM_WORLD.allgather(c.facet_tags.values)).tolist())
    assert tags == {1, 2, 3}
    m = disk_mesh(spacing=0.05, interior_spacing=0.1, comm=MPI.COMM_WORLD)
    solid = QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.3))
    X = solid.boundary_points
    ub = np.zeros_like(X)
    ub[:, 1] = -0.05 * (X[:, 1] - 0.5)
    solid.solve(ub)
    path = MPI.COMM_WORLD.bcast(str(tmp_path / "solid.xdmf"), root=0)
    solid.write_fields(path, 0.0)
    solid.write_fields(path, 1.0)
    solid.close()
    data = solid.plot_data()
    if MPI.COMM_WORLD.rank == 0:
        assert os.path.getsize(path) > 0
        # VTX folders beside the XDMF exactly where dolfinx has ADIOS2 (Debian 13: yes, 12: no).
        import dolfinx

        bp = sorted(p.name for p in Path(path).parent.glob("solid_*.bp"))
        want = ["solid_cells.bp", "solid_displacement.bp"]
        assert bp == (want if dolfinx.common.has_adios2 else []), bp
        assert data["triangles"].shape[1] == 3 and len(data["von_mises"]) == len(data["triangles"])
        assert np.all(data["von_mises"] > 0)
        # The deformed points are the boundary displaced as prescribed.
        assert abs(np.ptp(data["points"][:, 1]) - 0.4 * 0.95) < 1e-9
    # The stress written is the whole 3x3 one (plane strain: sigma_zz != 0), the von Mises
    # written beside it is that tensor's.
    from fsi.solid.output import _fields

    f = _fields(solid)
    sig = f._sigma.x.array.reshape(-1, 3, 3)
    assert np.min(np.abs(sig[:, 2, 2])) > 0 and np.allclose(sig[:, :2, 2], 0) and np.allclose(sig[:, 2, :2], 0)
    dev = sig - np.trace(sig, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
    vm = np.sqrt(1.5 * np.sum(dev * dev, axis=(1, 2)))
    assert np.allclose(vm, f.vm.x.array, rtol=1e-12, atol=0)
    # And in the file: each stress component and von Mises one value a cell, and von Mises the
    # components' (dolfinx 0.5.2 wrote a DG0 tensor on a 2D mesh as node data, wrong values).
    cells = m.mesh.topology.index_map(2).size_global
    if MPI.COMM_WORLD.rank == 0:
        written = _xdmf_cell_fields(path, time_index=1)
        assert sorted(written) == ["stress_xx", "stress_xy", "stress_xz", "stress_yy", "stress_yz", "stress_zz",
                                   "von_mises"]
        assert all(a.shape == (cells,) for a in written.values())
        xx, yy, zz, xy = (written[f"stress_{c}"] for c in ("xx", "yy", "zz", "xy"))
        assert np.min(np.abs(zz)) > 0 and np.all(written["stress_xz"] == 0) and np.all(written["stress_yz"] == 0)
        vm_file = np.sqrt(0.5 * ((xx - yy) ** 2 + (yy - zz) ** 2 + (zz - xx) ** 2) + 3 * xy ** 2)
        np.testing.assert_allclose(vm_file, written["von_mises"], rtol=1e-12)
    mine = np.concatenate(MPI.COMM_WORLD.allgather(f.vm.x.array[:m.mesh.topology.index_map(2).size_local]))
    if MPI.COMM_WORLD.rank == 0:
        np.testing.assert_array_equal(np.sort(written["von_mises"]), np.sort(mine))


def _xdmf_cell_fields(path, time_index):
    """{name: values} of the cell-centred attributes at one time of a dolfinx XDMF file (read
    from its XML and HDF5: ParaView's view of it); a node-centred one fails."""
    import xml.etree.ElementTree as ET

    import h5py

    grids = [g for g in ET.parse(path).iter("Grid") if g.find("Time") is not None]
    times = sorted({g.find("Time").get("Value") for g in grids}, key=float)
    out = {}
    for g in grids:
        if g.find("Time").get("Value") != times[time_index]:
            continue
        for a in g.iter("Attribute"):
            if a.get("Center") != "Cell":
                assert a.get("Name") == "displacement", (a.get("Name"), a.get("Center"))
                continue
            h5, dataset = a.find("DataItem").text.strip().split(":")
            with h5py.File(Path(path).parent / h5) as fh:
                out[a.get("Name")] = np.asarray(fh[dataset]).ravel()
    return out




def test_state_carries_the_loads_and_reactions():
    """A fresh solid restored from a loaded one's state continues bitwise (the dead loads are
    part of the state), and reports the same reactions at once."""
    a = cook(8.0, 1, 1e-3, reuse_jacobian=True)
    b = QuasiStaticSolid(load_mesh(ROOT / "meshes" / "cook.geo", spacing=8.0, comm=MPI.COMM_WORLD),
                         NeoHookean(E=15 / 16, nu=1 / 4), dirichlet_tags=(1,), traction_tags=(3,),
                         reuse_jacobian=True)
    b.set_state(a.state())
    np.testing.assert_array_equal(b.reaction(), a.reaction())
    for load in (2e-3, 3e-3):
        np.testing.assert_array_equal(b.solve(None), a.solve(None))  # the same loads, kept
        a.set_loads(traction=(0.0, load / 16.0))
        b.set_loads(traction=(0.0, load / 16.0))
    np.testing.assert_array_equal(b.solve(None), a.solve(None))


@pytest.mark.mpi
def test_bad_state_or_boundary_values_raise_on_every_rank():
    """A state or u_b bad on one rank only raises on every rank (no rank left waiting in a
    collective); a non-finite state is refused; the solid solves on afterwards."""
    comm = MPI.COMM_WORLD
    solid = QuasiStaticSolid(create_unit_square(comm, 4, 4), NeoHookean(E=1.0, nu=0.3), reuse_jacobian=True)
    ub = 0.01 * solid.boundary_points
    solid.solve(ub)
    good = solid.state()
    last = comm.rank == comm.size - 1
    for bad in (good[:-1], np.where(np.arange(good.size) == 3, np.nan, good)):
        with pytest.raises(ConfigError, match="does not fit|must be finite" if last else "another rank"):
            solid.set_state(bad if last else good)
    bad_ub = np.where(last, np.nan, ub)
    with pytest.raises(ConfigError, match="non-finite" if last else "another rank"):
        solid.solve(bad_ub)
    with pytest.raises(ConfigError, match=r"u_b must be an \(M, dim\)"):
        solid.solve("abc")
    solid.set_state(good)
    first = solid.solve(1.1 * ub)
    solid.set_state(good)  # as if the failures never happened: the same solve, bitwise
    np.testing.assert_array_equal(solid.solve(1.1 * ub), first)


@pytest.mark.parametrize("kw, match", [
    (dict(dirichlet_tags=(1, 42)), r"dirichlet_tags = \(1, 42\): tag\(s\) \[42\] are not facet tags"),
    (dict(dirichlet_tags=(1.7,)), "dirichlet_tags = .* must be integer facet tags"),
    (dict(traction_tags=(99,)), r"traction_tags = \(99,\): tag\(s\) \[99\]"),
    (dict(reuse_jacobian="no"), "reuse_jacobian = 'no' must be True or False"),
    (dict(degree=True), "solid degree = True"),
    (dict(petsc_prefix="-solid_"), "petsc_prefix = '-solid_' must be"),
    (dict(petsc_prefix=None), "petsc_prefix = None must be")])
def test_bad_tags_and_flags_name_themselves(kw, match):
    m = load_mesh(ROOT / "meshes" / "cook.geo", spacing=16.0, comm=MPI.COMM_WORLD)
    with pytest.raises(ConfigError, match=match):
        QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.3), **kw)


def test_traction_without_traction_tags_says_so():
    solid = QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 2, 2), NeoHookean(E=1.0, nu=0.3))
    with pytest.raises(ConfigError, match=r"built with traction_tags=\(\)"):
        solid.solve(None, traction=(0.0, 1.0))


def test_snes_max_it_option_is_the_solids_max_iterations():
    """-<prefix>snes_max_it wins over max_iterations, and the solid's own convergence test (and
    attribute) follow it: one limit, not two."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    opts["cap_snes_max_it"] = 1
    try:
        solid = QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 4, 4), NeoHookean(E=1.0, nu=0.3),
                                 petsc_prefix="cap_", max_iterations=30, max_bisections=0, rtol=1e-14)
        assert solid.max_iterations == 1
        # A failure names the options given (they may be its cause, not the case).
        with pytest.raises(SolidSolveError, match=r"DIVERGED_MAX_IT.*\(PETSc options given: -cap_snes_max_it\)$"):
            solid.solve(0.2 * (solid.boundary_points - 0.5) ** 2)
        opts["cap_snes_max_it"] = 0  # no Newton at all: refused, not a failed solve blamed on the case
        with pytest.raises(ConfigError, match=r"^-cap_snes_max_it = 0: at least 1 is required"):
            QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 2, 2), NeoHookean(E=1.0, nu=0.3), petsc_prefix="cap_")
    finally:
        opts.delValue("cap_snes_max_it")


def _gent_readme(F, mu=1.0e6, Jm=50.0, kappa=5.0e6):  # the README's snippet
    J = ufl.det(F)
    I1 = ufl.tr(F.T * F) * J ** (-2 / 3)
    return -mu / 2 * Jm * ufl.ln(1 - (I1 - 3) / Jm) + kappa / 2 * (J - 1) ** 2


def test_a_users_energy_needs_no_modulus():
    """The README's Gent, no modulus given: the solver takes psi's shear stiffness at F = I (mu),
    so the rest state and a small squeeze converge (with the old default modulus 1 the
    round-off of a mu = 1e6 material never met the tolerance floor)."""
    import warnings

    m = create_unit_square(MPI.COMM_WORLD, 4, 4)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # stress-free at F = I: no warning of ours
        solid = QuasiStaticSolid(m, Material(psi=_gent_readme, name="gent"))
    assert solid._k == pytest.approx(1.0e6, rel=1e-12)  # modulus = mu (times h^(d-2) = 1 in 2D)
    solid.solve(None)
    solid.solve(1e-9 * solid.boundary_points)
    assert solid.newton_iterations <= 3


@pytest.mark.parametrize("psi, match", [
    (lambda F: 0.0, "must be a scalar UFL expression of F, got float"),
    (lambda F: F[0, :], r"got shape \(3,\)"),
    (lambda F: ufl.tr(F.T * F - ufl.Identity(2)), r"psi\(F\) failed .*ufl.Identity\(3\)"),
    (lambda F: ufl.sqrt(ufl.tr(F.T * F) - 3), "not finite at F = I"),
    (lambda F: np.trace(F), r"psi\(F\) failed")])
def test_a_bad_energy_is_named_before_any_form(psi, match):
    m = create_unit_square(MPI.COMM_WORLD, 2, 2)
    with pytest.raises(ConfigError, match=rf"^material 'mine': .*{match}"):
        QuasiStaticSolid(m, Material(psi=psi, name="mine", modulus=1.0))


def test_an_energy_not_stress_free_at_rest_warns():
    def forgot(F):  # the J^(-2/3) of Ibar1 forgotten: P(I) = mu I != 0
        return 0.5 * (ufl.tr(F.T * F) - 3) + 0.5 * (ufl.det(F) - 1) ** 2
    with pytest.warns(UserWarning, match="not stress-free or not zero at F = I"):
        QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 2, 2), Material(psi=forgot, name="forgot"))


@pytest.mark.parametrize("material", [
    NeoHookean(E=2.0, nu=0.3), SaintVenantKirchhoff(E=2.0, nu=0.3), MooneyRivlin(E=2.0, nu=0.3),
    HolzapfelGasserOgden(k1=1.0, k2=2.0, fibres=[[1.0, 1.0], [1.0, -0.5]], E=2.0, nu=0.3, dispersion=0.1),
    Material(psi=_gent_readme, name="gent")], ids=lambda m: m.name)
def test_the_shipped_energies_are_frame_indifferent(material):
    """No warning of ours for the shipped energies (their psi(R F) = psi(F) to round-off)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 2, 2), material)


def test_an_energy_not_frame_indifferent_warns():
    """Small-strain linear elasticity written as psi(F): stress-free at F = I (so the earlier
    check passes), but a rigid rotation strains it; the warning says so and shows the two values."""
    def linear(F, mu=1.0, lam=2.0):
        eps = ufl.sym(F - ufl.Identity(3))
        return mu * ufl.inner(eps, eps) + lam / 2 * ufl.tr(eps) ** 2
    with pytest.warns(UserWarning, match=r"'small' is not frame-indifferent: psi\(R F\) = [-0-9.e]+ but psi\(F\)"):
        QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 2, 2), Material(psi=linear, name="small"))


def test_frame_indifference_is_judged_by_the_rotations_the_solid_has():
    """An energy of F's in-plane block (2D users write J as F00 F11 - F01 F10) is objective under
    the rotations about x3 that a plane-strain solid has: no warning in 2D; in 3D it is not."""
    import warnings

    def in_plane(F, mu=1.0, lam=2.0):
        J = F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]
        I1 = F[0, 0] ** 2 + F[0, 1] ** 2 + F[1, 0] ** 2 + F[1, 1] ** 2
        return mu / 2 * (I1 - 2) - mu * ufl.ln(J) + lam / 2 * ufl.ln(J) ** 2
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 2, 2), Material(psi=in_plane, name="plane"))
    with pytest.warns(UserWarning, match="'plane' is not frame-indifferent"):
        QuasiStaticSolid(create_unit_cube(MPI.COMM_WORLD, 1, 1, 1), Material(psi=in_plane, name="plane"))


def test_petsc_options_it_refuses_are_a_config_error():
    """A library user's options under the solid's prefix that PETSc refuses: a ConfigError with
    PETSc's reason, not a PETSc.Error traceback."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    opts.setValue("bad_pc_type", "bogus")
    try:
        with pytest.raises(ConfigError, match=r"^PETSc refused the options -bad_\.\.\. \(-bad_pc_type bogus\): "
                                              r"Unable to find requested PC type bogus$"):
            QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 2, 2), NeoHookean(E=1.0, nu=0.3),
                             petsc_prefix="bad_")
    finally:
        opts.delValue("bad_pc_type")


def test_material_parameters_must_be_numbers():
    with pytest.raises(ConfigError, match=r"E = '1e6' is invalid: need a number .*got str"):
        NeoHookean(E="1e6", nu=0.3)


@pytest.mark.mpi
def test_a_rank_without_cells_builds_the_solid(tmp_path):
    """One triangle on however many ranks: the ranks that own no cell take part in every
    collective of the set-up (the material probe's compile is one)."""
    comm = MPI.COMM_WORLD
    path = comm.bcast(str(tmp_path / "one.geo"), root=0)
    if comm.rank == 0:
        Path(path).write_text("Point(1) = {0, 0, 0, 1};\nPoint(2) = {1, 0, 0, 1};\nPoint(3) = {0, 1, 0, 1};\n"
                              "Line(1) = {1, 2};\nLine(2) = {2, 3};\nLine(3) = {3, 1};\n"
                              "Curve Loop(1) = {1, 2, 3};\nPlane Surface(1) = {1};\n"
                              "Physical Curve(1) = {1, 2, 3};\nPhysical Surface(1) = {1};\n")
    comm.barrier()
    m = load_mesh(path, spacing=10.0, comm=comm)
    assert comm.allreduce(m.mesh.topology.index_map(2).size_local) == 1
    solid = QuasiStaticSolid(m, NeoHookean(E=1.0, nu=0.3))
    assert solid.strain_energy() == 0.0 and solid.material_fingerprint.shape == (10,)


def test_a_solid_refuses_a_non_mesh_a_complex_displacement_and_names_a_nan_state():
    with pytest.raises(ConfigError, match="mesh must be a dolfinx mesh or an fsi.solid SolidMesh .*got NoneType"):
        QuasiStaticSolid(None, NeoHookean(E=1.0, nu=0.3))
    solid = QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 2, 2), NeoHookean(E=1.0, nu=0.3))
    with pytest.raises(ConfigError, match="array of real numbers"):
        solid.solve(np.zeros(solid.boundary_points.shape, dtype=complex))
    with pytest.raises(ConfigError, match="a solid state must be finite, got"):
        solid.set_state(np.full_like(solid.state(), np.nan))


def test_a_users_energy_errors_name_the_material(tmp_path):
    """What a user's energy gets wrong is one line naming it: math on a UFL expression (without
    UFL's log of every failed float(), 28 807 lines before), psi of ufl.grad(F), an energy unstable
    at rest (not told to give a modulus), a subclass without psi or with parameters of its own
    names; psi may differentiate by F (F is a ufl.variable wherever psi is called)."""
    import logging
    import math

    m = create_unit_square(MPI.COMM_WORLD, 2, 2)

    class Counter(logging.Handler):
        records = 0

        def emit(self, record):
            Counter.records += 1

    handler = Counter()
    for name in ("UFL", "ufl"):
        logging.getLogger(name).addHandler(handler)
    try:
        with warnings.catch_warnings(record=True) as said:  # a later UFL warns instead
            warnings.simplefilter("always")
            with pytest.raises(ConfigError, match=r"^material 'mathlog': psi\(F\) failed .*not numpy or math\)$"):
                QuasiStaticSolid(m, Material(psi=lambda F: math.log(ufl.det(F)), name="mathlog"))
    finally:
        for name in ("UFL", "ufl"):
            logging.getLogger(name).removeHandler(handler)
    assert Counter.records == 0 and not said, [str(w.message) for w in said]
    with pytest.raises(ConfigError, match=r"^material 'gradF': psi\(F\) = 0 does not depend on F \(a constant, "
                                          r"or made of derivatives of F such as grad\(F\)"):
        QuasiStaticSolid(m, Material(psi=lambda F: ufl.inner(ufl.grad(F), ufl.grad(F)), name="gradF"))
    unstable = NeoHookean(E=2.0, nu=0.3)
    with pytest.raises(ConfigError, match=r"^material 'negative': its shear stiffness at F = I is -0.769231 < 0: "
                                          r"the material is unstable at rest"):
        QuasiStaticSolid(m, Material(psi=lambda F: -unstable.psi(F), name="negative", modulus=1.0))

    def by_diff(F):  # W's stress by ufl.diff, used in psi itself
        W = unstable.psi(F)
        return W + 0 * ufl.inner(ufl.diff(W, F), ufl.diff(W, F))
    solid = QuasiStaticSolid(m, by_diff)  # a bare function is a Material too
    assert solid.material.name == "by_diff" and solid.shear_modulus == pytest.approx(unstable.mu, rel=1e-12)
    solid.solve(1e-3 * solid.boundary_points)
    ref = QuasiStaticSolid(m, unstable)
    ref.solve(1e-3 * ref.boundary_points)
    assert solid.strain_energy() == pytest.approx(ref.strain_energy(), rel=1e-12)
    (tmp_path / "mats.py").write_text(
        "from fsi.solid import Material\n"
        "class NoPsi(Material):\n    pass\n"
        "class Own(Material):\n    def __init__(self, young, poisson):\n        pass\n")
    with pytest.raises(ConfigError, match=r"mats.py:NoPsi': NoPsi defines no psi\(self, F\): a Material subclass defines"):
        make_material(f"{tmp_path}/mats.py:NoPsi", E=2.0, nu=0.3)
    with pytest.raises(ConfigError, match=r"Own\(\*\*\{\}\) failed: TypeError: .*'young' and 'poisson' \(a Material "
                                          r"subclass is made with those of the case's E and nu"):
        make_material(f"{tmp_path}/mats.py:Own", E=2.0, nu=0.3)


def test_a_users_subclass_takes_solid_params(tmp_path):
    """solid.params reach a Material subclass's __init__ beside the E and nu it takes; a Material
    already made takes none, and E or nu among them are refused (they are solid.E, solid.nu)."""
    from fsi.solid.materials import as_material

    (tmp_path / "g.py").write_text("from fsi.solid import NeoHookean\n"
                                   "class Gent(NeoHookean):\n    def __init__(self, E, nu, Jm=50.0):\n"
                                   "        super().__init__(E=E, nu=nu)\n        self.Jm = Jm\n"
                                   "made = Gent(E=1.0, nu=0.3)\n")
    gent = as_material(f"{tmp_path}/g.py:Gent", {"E": 2.0, "nu": 0.3}, "solid.material", own={"Jm": 3.0})
    assert (gent.Jm, gent.mu) == (3.0, NeoHookean(E=2.0, nu=0.3).mu)
    with pytest.raises(ConfigError, match=r"^solid.params = \{'Jm': 3.0\}: solid.material = '.*g.py:made': made is a "
                                          r"Material already made"):
        as_material(f"{tmp_path}/g.py:made", {"E": 2.0, "nu": 0.3}, "solid.material", own={"Jm": 3.0})
    with pytest.raises(ConfigError, match=r"^solid.params = \{'E': 3.0\}: E and nu are solid.E and solid.nu"):
        as_material(f"{tmp_path}/g.py:Gent", {"E": 2.0, "nu": 0.3}, "solid.material", own={"E": 3.0})


def test_a_builtins_params_come_from_the_case():
    """solid.params reach a built-in's __init__ beside solid.E and solid.nu: holzapfel-gasser-ogden's
    fibres (the collagen tissue model) and mooney-rivlin's split; the material made is the one made
    directly (its psi and P at a test F, bitwise); a bad value names solid.params and the parameter
    when the case is read."""
    from fsi import config as cfg
    from fsi.runner import case_material
    from fsi.solid.solver import _probe_material

    hgo = {"k1": 5e6, "k2": 3.0, "fibres": [[1.0, 1.0], [1.0, -1.0]], "dispersion": 0.1, "tension_only": False}
    case = cfg.case_from_dict({"solid": {"material": "holzapfel-gasser-ogden", "params": hgo}})
    made = case_material(case)
    direct = HolzapfelGasserOgden(E=case.solid.E, nu=case.solid.nu, **hgo)
    cell = create_unit_square(MPI.COMM_SELF, 1, 1)
    assert np.array_equal(_probe_material(made, cell, MPI.COMM_SELF)[2], _probe_material(direct, cell, MPI.COMM_SELF)[2])
    softer = case_material(cfg.case_from_dict({"solid": {"material": "holzapfel-gasser-ogden",
                                                         "params": hgo | {"k1": 1e6}}}))
    assert not np.array_equal(_probe_material(softer, cell, MPI.COMM_SELF)[2], _probe_material(made, cell, MPI.COMM_SELF)[2])
    mr = case_material(cfg.case_from_dict({"solid": {"material": "mooney-rivlin", "params": {"c01_fraction": 0.3}}}))
    assert mr.c01 == pytest.approx(0.3 * mr.mu / 2, rel=1e-15)
    for bad, match in (({"tension_only": 1.0}, r"tension_only = 1.0: true or false is required"),
                       ({"fibres": [[1.0, 0.0], [0.0]]}, r"fibres must be nonzero 2- or 3-vectors, all of one length, got \[\[1.0, 0.0\], \[0.0\]\]"),
                       ({"k1": -1.0}, r"material parameter k1 = -1.0 is invalid: need k1 >= 0")):
        with pytest.raises(ConfigError, match=r"^solid.params = \{.*\}: solid.material = 'holzapfel-gasser-ogden': .*"
                                              + match):  # with the case, before a run
            cfg.case_from_dict({"solid": {"material": "holzapfel-gasser-ogden", "params": hgo | bad}})
    with pytest.raises(ConfigError, match="fibres must be nonzero"):  # no fibre at all: not an HGO material
        HolzapfelGasserOgden(mu=1e6, kappa=3e6, k1=1e7, k2=2.0, fibres=np.zeros((0, 3)))
    # A built-in's required parameters given as keywords of make_material, not in own= (solid.params).
    from fsi.solid.materials import make_material

    made = make_material("holzapfel-gasser-ogden", E=2.138e7, nu=0.27, k1=5e6, k2=3.0, fibres=[[1.0, 0.0]])
    assert isinstance(made, HolzapfelGasserOgden) and (made.k1, made.k2) == (5e6, 3.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"radius": "0.2"}, r"radius = '0.2' must be a positive number"),  # float() would take the string
    ({"radius": True}, r"radius = True must be a positive number"),
    ({"spacing": "0.05"}, r"spacing = '0.05' must be a positive number"),
    ({"centre": ("0.5", "0.5")}, r"centre = \('0.5', '0.5'\) must be 2 finite numbers"),
    ({"centre": (True, 0.5)}, r"centre = \(True, 0.5\) must be 2 finite numbers"),
    ({"centre": [[0.5], 0.5]}, r"centre = \[\[0.5\], 0.5\] must be 2 finite numbers"),
    ({"centre": [[0.5], [0.5]]}, r"centre = \[\[0.5\], \[0.5\]\] must be 2 finite numbers"),
    ({"radius": np.True_}, r"radius = (np.)?True_? must be a positive number"),
])
def test_mesh_parameters_are_numbers(kwargs, match):
    with pytest.raises(ConfigError, match="^mesh parameter " + match):
        disk_mesh(**kwargs)


@pytest.mark.parametrize("fibres, tension_only, dispersion, isochoric", [
    ([[1, 0]], True, 0.0, False), ([[1, 0]], True, 0.2, False), ([[1, 0], [1, 0]], True, 0.0, False),
    ([[1, 0.2], [1, -0.2]], True, 0.0, False), ([[1, 1], [1, -1]], True, 0.1, False),
    ([[1, 1], [1, -1]], False, 0.0, False), ([[1, 2, 2]], True, 0.0, False),
    ([[1, -1]], True, 0.0, False),  # one family, not symmetric about x: its stiffest direction in (pi/2, pi)
    ([[1, 0]], True, 0.2, True), ([[1, 1], [1, -1]], True, 0.1, True), ([[1, 1], [1, -1]], False, 0.0, True),
    ([[1, 2, 2]], True, 0.0, True)])
def test_fibre_modulus_is_the_energys_stiffest_direction(fibres, tension_only, dispersion, isochoric):
    """HolzapfelGasserOgden.fibre_modulus (the auto dt's fibre term) is the largest second
    derivative of the fibres' energy along a uniaxial strain (either sign) over directions n,
    measured on the UFL energy itself by central differences of psi(I + eps n n) less the
    matrix's, on the stretching side of each family."""
    dim = len(fibres[0])
    k1, eps = 1e7, 1e-5
    hgo = HolzapfelGasserOgden(mu=1e6, kappa=3e6, k1=k1, k2=2.0, fibres=fibres, dispersion=dispersion,
                               tension_only=tension_only, isochoric=isochoric)
    matrix = NeoHookean(mu=1e6, kappa=3e6)
    msh = create_unit_square(MPI.COMM_SELF, 1, 1) if dim == 2 else create_unit_cube(MPI.COMM_SELF, 1, 1, 1)
    F = fem.Constant(msh, np.eye(3))
    energy = compat.form((hgo.psi(ufl.variable(F)) - matrix.psi(ufl.variable(F))) * ufl.dx)

    def fibre_psi(n, e):
        F.value[:] = np.eye(3) + e * np.outer(n, n)
        return fem.assemble_scalar(energy)  # the cell's measure is 1

    best = 0.0
    angles = np.linspace(0, np.pi, 181)
    directions = ([np.array([np.cos(t), np.sin(t), 0.0]) for t in angles] if dim == 2 else
                  [np.array([np.sin(p) * np.cos(t), np.sin(p) * np.sin(t), np.cos(p)]) for p in angles[::6]
                   for t in angles[::3]] + [np.array([1.0, 2.0, 2.0]) / 3])
    for n in directions:
        # One-sided second differences on each side: a tension-only family has a kink at eps = 0.
        sides = [(fibre_psi(n, 2 * s * eps) - 2 * fibre_psi(n, s * eps)) / eps**2 for s in (1, -1)]  # psi(0) = 0
        best = max(best, *sides)
    assert hgo.fibre_modulus(dim) == pytest.approx(best, rel=2e-3)


def test_a_mesh_file_without_cell_tags_is_one_domain(tmp_path, capfd):
    """A .geo without Physical Surface, or a meshio file without gmsh:physical data, is the
    whole domain, tagged 1 (before: refused, "tag the domain"), and meshio's warnings about the
    missing tags are not printed."""
    import meshio

    geo = tmp_path / "square.geo"
    geo.write_text("Point(1) = {0.35, 0.35, 0, 1};\nPoint(2) = {0.65, 0.35, 0, 1};\nPoint(3) = {0.65, 0.65, 0, 1};\n"
                   "Point(4) = {0.35, 0.65, 0, 1};\nLine(1) = {1, 2};\nLine(2) = {2, 3};\nLine(3) = {3, 4};\n"
                   "Line(4) = {4, 1};\nCurve Loop(1) = {1, 2, 3, 4};\nPlane Surface(1) = {1};\n")
    square = load_mesh(geo, spacing=0.05, comm=MPI.COMM_SELF)
    x, cells = square.geometry.x, square.geometry.dofmap
    cells = compat.adjacency_array(cells, square.topology.index_map(2).size_local)
    vtu = tmp_path / "square.vtu"
    meshio.write(vtu, meshio.Mesh(x, [("triangle", cells)]))  # no cell data at all
    capfd.readouterr()
    again = load_mesh(vtu, comm=MPI.COMM_SELF)
    assert "Appending zeros" not in capfd.readouterr().err
    for m in (square, again):
        assert set(m.cell_tags.values) == {1} and len(m.cell_tags.values) == m.topology.index_map(2).size_local
        area = fem.assemble_scalar(compat.form(1.0 * ufl.dx(domain=m.mesh)))
        assert area == pytest.approx(0.09, rel=1e-12)


@pytest.mark.mpi
def test_a_mesh_with_nodes_no_cell_uses_loads_without_them(tmp_path):
    """dolfinx reads every node of the model and crashed (SIGSEGV) on one no cell uses: a
    built-in Circle's centre point (a .geo without Physical Surface), an untagged second body
    beside a tagged one, a meshio file whose first point is stray. Each loads as its cells
    alone (area: the circle's polygon, the tagged square), on every rank."""
    import meshio

    comm = MPI.COMM_WORLD
    circle = "Point(1) = {0.5, 0.5, 0, 0.01};\nPoint(2) = {0.7, 0.5, 0, 0.01};\nPoint(3) = {0.3, 0.5, 0, 0.01};\n" \
             "Circle(1) = {2, 1, 3};\nCircle(2) = {3, 1, 2};\nCurve Loop(1) = {1, 2};\nPlane Surface(1) = {1};\n"
    square = "Point(4) = {0.1, 0.1, 0, 1};\nPoint(5) = {0.2, 0.1, 0, 1};\nPoint(6) = {0.2, 0.2, 0, 1};\n" \
             "Point(7) = {0.1, 0.2, 0, 1};\nLine(3) = {4, 5};\nLine(4) = {5, 6};\nLine(5) = {6, 7};\nLine(6) = {7, 4};\n" \
             "Curve Loop(2) = {3, 4, 5, 6};\nPlane Surface(2) = {2};\n"
    paths = {"circle": tmp_path / "circle.geo", "two": tmp_path / "two.geo", "tagged": tmp_path / "tagged.geo"}
    if comm.rank == 0:
        paths["circle"].write_text(circle)
        paths["two"].write_text(circle + square + "Physical Surface(7) = {2};\n")
        # Tags on what is dropped (the untagged body's boundary, the centre point): kept where
        # they still mark something, gone where not (an empty tag crashed dolfinx).
        paths["tagged"].write_text(circle + square + "Physical Surface(7) = {2};\nPhysical Curve(8) = {1, 2, 3};\n"
                                   "Physical Point(9) = {1};\n")
    comm.barrier()

    def area(m):
        return comm.allreduce(fem.assemble_scalar(compat.form(1.0 * ufl.dx(domain=m.mesh))))

    disk = load_mesh(paths["circle"], comm=comm)
    n = comm.allreduce(disk.topology.index_map(0).size_local)
    assert area(disk) == pytest.approx(math.pi * 0.04, rel=2e-3) and n > 100
    assert area(load_mesh(paths["two"], comm=comm)) == pytest.approx(0.01, rel=1e-12)
    tagged = load_mesh(paths["tagged"], comm=comm)
    assert area(tagged) == pytest.approx(0.01, rel=1e-12)
    facets = np.concatenate(comm.allgather(tagged.facet_tags.values[tagged.facet_tags.values == 8]))
    side = comm.allreduce(fem.assemble_scalar(compat.form(1.0 * ufl.ds(domain=tagged.mesh, subdomain_data=tagged.facet_tags,
                                                                       subdomain_id=8))))
    assert len(facets) > 0 and side == pytest.approx(0.1, rel=1e-12)  # line 3: the square's bottom
    if comm.size == 1:  # a meshio file: a stray point first, then the disk's own
        x = disk.geometry.x
        cells = compat.adjacency_array(disk.geometry.dofmap, disk.topology.index_map(2).size_local)
        meshio.write(tmp_path / "stray.vtu", meshio.Mesh(np.vstack([[0.9, 0.9, 0.0], x]), [("triangle", cells + 1)]))
        stray = load_mesh(tmp_path / "stray.vtu", comm=comm)
        assert area(stray) == pytest.approx(area(disk), rel=1e-12)
        assert stray.topology.index_map(0).size_local == n


def test_a_new_elements_compile_says_nothing(tmp_path):
    """dolfinx 0.5 compiles a new element too (a degree-3 space, say): its gcc lines went to a
    user's log as a form's did. Run with a fresh JIT cache (HOME), so the compile happens."""
    code = ("import logging; logging.basicConfig(level=logging.INFO)\n"
            "from mpi4py import MPI; from dolfinx.mesh import create_unit_square; from fsi.solid import compat\n"
            "V = compat.function_space(create_unit_square(MPI.COMM_SELF, 1, 1), 'Lagrange', 3, (2,))\n"
            "print(V.dofmap.index_map.size_local)\n")
    env = dict(os.environ, HOME=str(tmp_path), XDG_CACHE_HOME=str(tmp_path / "cache"))  # 0.5 reads XDG first
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and p.stdout.split() == ["16"], p.stderr
    assert "gcc" not in p.stderr and "build_ext" not in p.stderr, p.stderr
    if not hasattr(fem, "functionspace"):  # 0.5: the element was compiled, into the fresh cache
        assert any((tmp_path / "cache").rglob("libffcx_elements_*.so")), list((tmp_path / "cache").rglob("*"))


def test_a_new_forms_compile_says_nothing(caplog):
    """The JIT's first compile of a form (distutils under cffi) logs each gcc command line at INFO
    on the root logger, which it sets to INFO: a user's script saw them. compat.form drops them
    and leaves the root logger's level as it was."""
    import logging
    import time

    caplog.set_level(logging.WARNING)  # the root logger's level, as logging.basicConfig leaves it
    caplog.handler.setLevel(logging.NOTSET)  # and a handler that would show all that reaches it
    m = create_unit_square(MPI.COMM_SELF, 2, 2)
    compat.form(time.time() * ufl.dx(domain=m))  # a constant no form had: compiled now
    assert not [r for r in caplog.records if r.name == "root" and r.levelno < logging.WARNING], caplog.text
    assert logging.getLogger().level == logging.WARNING


@contextlib.contextmanager
def _gmsh_disk(size, recombine=False):
    """A gmsh session holding a disk of radius 0.2 at (0.5, 0.5), meshed at ``size`` (quadrilaterals
    with ``recombine``)."""
    import gmsh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("disk")
        gmsh.model.occ.addDisk(0.5, 0.5, 0, 0.2, 0.2)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.RecombineAll", int(recombine))
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.model.mesh.generate(2)
        yield gmsh
    finally:
        gmsh.finalize()


def test_a_mesh_that_is_not_triangles_or_tetrahedra_is_refused_by_name(tmp_path):
    """Quadrilaterals ran until the output crashed (and one quadrature point is not exact for
    Q1); a surface mesh of a sphere failed in dolfinx with a bare AssertionError; line cells
    were blamed on the material. Each is refused, saying what the cells are and what is needed."""
    import meshio
    from dolfinx.mesh import CellType

    with _gmsh_disk(0.05, recombine=True) as gmsh:
        gmsh.write(str(tmp_path / "quad.msh"))
        gmsh.clear()
        gmsh.model.add("surface")
        gmsh.model.occ.addSphere(0.5, 0.5, 0.5, 0.2)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.RecombineAll", 0)
        gmsh.model.mesh.generate(2)  # its surface alone: no tetrahedra
        gmsh.write(str(tmp_path / "sphere_surface.msh"))
    pts = np.array([[0.4, 0.5, 0.0], [0.5, 0.5, 0.0], [0.6, 0.5, 0.0]])
    meshio.write(tmp_path / "lines.vtu", meshio.Mesh(pts, [("line", np.array([[0, 1], [1, 2]]))]))
    for name, said in (("quad.msh", "it has quadrilateral cells: fsi's solid takes triangles"),
                       ("sphere_surface.msh", "it has 2D cells in 3D space: a 3D solid needs tetrahedra (gmsh: "
                                              "generate(3)), and a 2D one lies in the plane z = 0"),
                       ("lines.vtu", "it has 1D cells in 2D space")):
        with pytest.raises(ConfigError, match=f"^mesh {re.escape(str(tmp_path / name))}: {re.escape(said)}"):
            load_mesh(tmp_path / name, comm=MPI.COMM_SELF)
    (tmp_path / "points.geo").write_text("Point(1) = {0.4, 0.5, 0, 1};\nPoint(2) = {0.6, 0.5, 0, 1};\n")
    with pytest.raises(ConfigError, match=r"^mesh .*points\.geo: it has no cells$"):
        load_mesh(tmp_path / "points.geo", comm=MPI.COMM_SELF)
    with pytest.raises(ConfigError, match=r"^mine: no such file$"):
        load_mesh(tmp_path / "none.msh", comm=MPI.COMM_SELF, name="mine")
    quads = create_unit_square(MPI.COMM_SELF, 2, 2, CellType.quadrilateral)
    with pytest.raises(ConfigError, match=r"^the solid's mesh has quadrilateral cells: fsi's solid takes triangles$"):
        QuasiStaticSolid(quads, NeoHookean(E=1e6, nu=0.3))


def test_a_psi_that_is_constant_or_holds_a_nan_is_named():
    """psi(F) = 0 * tr(F) (UFL folds it to 0) failed deep in UFL ('NoneType' has no attribute
    'ufl_cargo'); a nan parameter gave pages of gcc errors about the literal. Both are named;
    so is a psi with no shear stiffness at rest (one written for C instead of F)."""
    m = create_unit_square(MPI.COMM_SELF, 2, 2)
    nan = float("nan")
    for psi, said in ((lambda F: 0 * ufl.tr(F), "psi(F) = 0 does not depend on F"),
                      (lambda F: ufl.as_ufl(1e3), "psi(F) = 1000.0 does not depend on F"),
                      (lambda F: 1e6 * (ufl.tr(F.T * F) - 3) + nan * (ufl.det(F) - 1) ** 2,
                       "psi(F) holds the number(s) nan (a parameter that is nan or inf?)"),
                      (lambda F: 1e6 * (ufl.tr(F) - 3) + 1e6 * (ufl.det(F) - 1) ** 2,
                       "its shear stiffness at F = I is 0, not positive: psi resists no shear at rest (psi(F) "
                       "takes the deformation gradient F, not C = F^T F")):
        with pytest.raises(ConfigError, match=f"^material '<lambda>': {re.escape(said)}"):
            QuasiStaticSolid(m, psi)


def test_a_psi_outside_its_domain_is_named_by_the_energy():
    """Gent's ln(1 - (I1 - 3)/Jm) is NaN past its limit while its stress stays finite: Newton
    converges and the energy was NaN, silently (a coupled run then blamed its time step). The
    energy now raises, saying why; the state is the solve's."""
    def gent(F, Jm=0.05):
        J = ufl.det(F)
        return -1e6 / 2 * Jm * ufl.ln(1 - (ufl.tr(F.T * F) * J ** (-2 / 3) - 3) / Jm) + 5e6 / 2 * (J - 1) ** 2

    s = QuasiStaticSolid(disk_mesh(radius=0.2, spacing=0.04, comm=MPI.COMM_SELF), gent)
    X = s.boundary_points
    u = np.zeros_like(X)
    u[:, 1] = 0.02 * (X[:, 1] - 0.5)
    s.solve(u)
    assert 0 < s.strain_energy() < np.inf
    u[:, 1] = 0.5 * (X[:, 1] - 0.5)
    R = s.solve(u)
    assert np.all(np.isfinite(R)) and np.array_equal(s.boundary_displacement(), u)
    with pytest.raises(SolidSolveError, match=r"^the strain energy is nan: material 'gent': psi is not finite "
                                              r"somewhere in the solid, used outside its domain or at a singularity "
                                              r"there \(e\.g\. a log"):
        s.strain_energy()


def test_an_unknown_material_that_looks_like_a_file_gets_a_hint():
    """material="gent.py" (the ":name" forgotten) or "gent.py:gent " (a space) is not a file's
    material: the error says how one is named."""
    from fsi.solid.materials import as_material

    for name in ("gent.py", "gent.py:gent "):
        with pytest.raises(ConfigError, match=r'; your own is "file\.py:name" \(the file, a colon, the name of its '
                                              r'psi or Material; no spaces\)$'):
            as_material(name)
    with pytest.raises(ConfigError, match=r"^unknown material 'gnet'; known: [a-z, -]+$"):
        as_material("gnet")


def test_a_mesh_gmsh_leaves_coarse_inside_is_refused():
    """gmsh 4.8 meshed a disk of radius 0.2 at spacing 2e-4 as its boundary's triangulation alone
    (8 546 cells, edges 0.3 long, instead of ~7e6), and the solid would have been that, silently.
    The builders' size check refuses a mesh whose edges are far longer than asked: here a model
    meshed at 0.1 checked against 0.01; at its own size it passes."""
    from fsi.solid.meshes import _check_sizes

    with _gmsh_disk(0.1) as gmsh:
        _check_sizes(gmsh, 2, 0.1)
        with pytest.raises(RuntimeError, match=r"^its longest edge is 0\.\d+, \d+ times the spacing 0\.01 asked for: "
                                               r"the mesher did not fill the interior"):
            _check_sizes(gmsh, 2, 0.01)
    graded = disk_mesh(radius=0.2, spacing=2e-4, interior_spacing=0.01, comm=MPI.COMM_SELF)  # the graded way
    assert graded.topology.index_map(2).size_global > 20000


def test_a_geo_of_two_untagged_surfaces_is_one_domain(tmp_path):
    """Every surface of an untagged .geo is the solid, not its first alone (gmsh then aborted)."""
    geo = tmp_path / "two.geo"
    pts = [(0.35, 0.35), (0.5, 0.35), (0.65, 0.35), (0.65, 0.65), (0.5, 0.65), (0.35, 0.65)]
    geo.write_text("".join(f"Point({i + 1}) = {{{x}, {y}, 0, 1}};\n" for i, (x, y) in enumerate(pts))
                   + "Line(1) = {1, 2};\nLine(2) = {2, 5};\nLine(3) = {5, 6};\nLine(4) = {6, 1};\n"
                     "Line(5) = {2, 3};\nLine(6) = {3, 4};\nLine(7) = {4, 5};\n"
                     "Curve Loop(1) = {1, 2, 3, 4};\nPlane Surface(1) = {1};\n"
                     "Curve Loop(2) = {5, 6, 7, -2};\nPlane Surface(2) = {2};\n")
    m = load_mesh(geo, spacing=0.05, comm=MPI.COMM_SELF)
    assert set(m.cell_tags.values) == {1} and len(m.cell_tags.values) == m.topology.index_map(2).size_local
    assert fem.assemble_scalar(compat.form(1.0 * ufl.dx(domain=m.mesh))) == pytest.approx(0.09, rel=1e-12)


def test_the_quiet_compile_keeps_warnings_and_the_root_level_and_covers_expressions(caplog):
    """Only the compiler's chatter (below WARNING) is dropped, the root logger's level is put back
    whatever the compile set it to, and an Expression's compile is as quiet as a form's."""
    import logging
    import time

    caplog.set_level(logging.WARNING)
    with compat._quiet_compiler():
        logging.getLogger().warning("kept")
        logging.getLogger().setLevel(logging.INFO)  # as distutils' set_verbosity does
    assert "kept" in caplog.text and logging.getLogger().level == logging.WARNING
    caplog.clear()
    caplog.handler.setLevel(logging.NOTSET)
    m = create_unit_square(MPI.COMM_SELF, 2, 2)
    compat.expression(time.time() * ufl.SpatialCoordinate(m)[0], np.array([[1 / 3, 1 / 3]]))  # compiled now
    assert not [r for r in caplog.records if r.name == "root" and r.levelno < logging.WARNING], caplog.text


def test_a_reflected_boundary_fails_saying_the_residual_was_never_finite():
    """A boundary displacement that reflects the disk (x -> -x about its centre) inverts every
    path to it: SNES finds the first residual NaN before any norm is taken, and the error said
    "residual norms []". It says the residual was not finite at the predictor; the state stays."""
    s = QuasiStaticSolid(disk_mesh(radius=0.2, spacing=0.05, comm=MPI.COMM_SELF), NeoHookean(E=1e6, nu=0.3))
    X = s.boundary_points
    u = np.zeros_like(X)
    u[:, 0] = -2 * (X[:, 0] - 0.5)
    with pytest.raises(SolidSolveError, match=r"DIVERGED_FNORM_NAN \(-4\) after 1 iterations, the residual not finite "
                                              r"at its first point \(the predictor's\); worst J = "):
        s.solve(u)
    assert not s.boundary_displacement().any() and abs(s.strain_energy()) <= 1e-6  # round-off on 0.9


@pytest.mark.parametrize("vertices, said", [
    ([(0.3, 0.3), (0.5, 0.5), (0.7, 0.7)], "they enclose no area (all on one line)"),
    ([(0.3, 0.3), (0.7, 0.7), (0.7, 0.3), (0.3, 0.7)], "edges 0 and 2 (those from vertex 0 and from vertex 2) cross"),
    ([(0.3, 0.3), (0.7, 0.3), (0.7, 0.5), (0.5, 0.3), (0.3, 0.5)], "edges 0 and 2 (those from vertex 0 and from "
                                                                   "vertex 2) cross or touch"),
    ([(0.3, 0.3), (0.7, 0.3), (0.7, 0.3), (0.3, 0.7)], "two consecutive vertices coincide")])
def test_a_polygon_that_is_not_simple_is_refused_before_gmsh(vertices, said):
    """Collinear or self-crossing vertices made gmsh abort the whole process; they are named
    first. A non-convex simple polygon (a notch), either way round, meshes."""
    with pytest.raises(ConfigError, match=f"^polygon vertices .*: {re.escape(said)}"):
        polygon_mesh(vertices, 0.05, comm=MPI.COMM_SELF)
    notch = [(0.3, 0.3), (0.7, 0.3), (0.7, 0.7), (0.5, 0.4), (0.3, 0.7)]
    for v in (notch, notch[::-1]):
        m = polygon_mesh(v, 0.05, comm=MPI.COMM_SELF)
        area = fem.assemble_scalar(compat.form(1.0 * ufl.dx(domain=m.mesh)))
        assert area == pytest.approx(0.16 - 0.5 * 0.4 * 0.3, rel=1e-12)


def test_a_curved_mesh_is_refused(tmp_path):
    """A second-order gmsh mesh was read with a curved (degree-2) geometry under the P1
    displacement: a uniform compression's energy came out 1.2% off its closed form (3D ball). It
    is refused, naming the order."""
    with _gmsh_disk(0.1) as gmsh:
        gmsh.model.mesh.setOrder(2)
        gmsh.write(str(tmp_path / "curved.msh"))
    said = r"curved cells \(a degree-2 geometry, e\.g\. gmsh's Mesh\.ElementOrder = 2\): fsi's solid takes straight-sided"
    with pytest.raises(ConfigError, match=f"^mesh {re.escape(str(tmp_path / 'curved.msh'))}: it has {said}"):
        load_mesh(tmp_path / "curved.msh", comm=MPI.COMM_SELF)  # named with its file, before dolfinx reads it
    with _gmsh_disk(0.1) as gmsh:
        gmsh.model.mesh.setOrder(2)
        gmsh.model.addPhysicalGroup(2, [1], 1)
        m = compat.model_to_mesh(gmsh.model, MPI.COMM_SELF, 0, 2)[0]  # a dolfinx mesh of one's own
    with pytest.raises(ConfigError, match=f"^the solid's mesh has {said}"):
        QuasiStaticSolid(m, NeoHookean(E=1e6, nu=0.3))


def test_a_msh_whose_physical_groups_miss_its_domain_is_told_how(tmp_path):
    """gmsh saves only the elements of physical groups: a .msh with a Physical Curve and no
    Physical Surface holds line cells alone. The refusal says why and what to do."""
    geo = tmp_path / "d.geo"
    geo.write_text('SetFactory("OpenCASCADE");\nDisk(1) = {0.5, 0.5, 0, 0.2};\nPhysical Curve(5) = {1};\n')
    with _gmsh_disk(0.1) as gmsh:
        gmsh.clear()
        gmsh.open(str(geo))
        gmsh.model.mesh.generate(2)
        gmsh.write(str(tmp_path / "d.msh"))
    with pytest.raises(ConfigError, match=r"^mesh .*d\.msh: it has 1D cells in 2D space: .* \(gmsh saves only its physical "
                                          r"groups' elements, and this file's are all of lower dimension: give the "
                                          r"domain a Physical Surface, or save it with Mesh\.SaveAll = 1\)$"):
        load_mesh(tmp_path / "d.msh", comm=MPI.COMM_SELF)


@pytest.mark.parametrize("isochoric", [False, True])
def test_hgo_energy_is_its_closed_form_and_an_unstretched_fibre_bears_nothing(isochoric):
    """The HGO energy at constant F's against its formula in numpy (two families, dispersion,
    tension only), to round-off. With the full invariants (the default) a fibre across which the
    solid is squeezed (F = diag(1, 0.9, 1), the fibre along x3: not stretched) bears nothing; the
    isochoric invariants of the 2006 model (isochoric = true) put it in tension, J^(-2/3) > 1:
    with stiff fibres that made a walkthrough's squeezed cylinder 10.6x the energy without."""
    mu, kappa, k1, k2, d = 1e6, 3e6, 5e7, 10.0, 0.1
    fibres = np.array([[0.0, 0.6, 0.8], [0.0, -0.6, 0.8]])
    hgo = HolzapfelGasserOgden(mu=mu, kappa=kappa, k1=k1, k2=k2, fibres=fibres, dispersion=d, isochoric=isochoric)
    msh = create_unit_cube(MPI.COMM_SELF, 1, 1, 1)
    F = fem.Constant(msh, np.eye(3))
    energy = compat.form(hgo.psi(ufl.variable(F)) * ufl.dx)

    def closed(Fv, material_d=d, families=fibres):
        J, C = np.linalg.det(Fv), Fv.T @ Fv
        s = J ** (-2 / 3) if isochoric else 1.0
        psi = mu / 2 * (np.trace(C) * J ** (-2 / 3) - 3) + kappa / 2 * (J - 1) ** 2
        for a in families:
            E = material_d * (s * np.trace(C) - 3) + (1 - 3 * material_d) * (s * a @ C @ a - 1)
            psi += k1 / (2 * k2) * (np.exp(k2 * max(E, 0.0) ** 2) - 1)
        return psi

    rng = np.random.default_rng(3)
    for Fv in [np.diag([1.1, 0.95, 1.2]), np.eye(3) + 0.15 * rng.standard_normal((3, 3))]:
        F.value[:] = Fv
        assert fem.assemble_scalar(energy) == pytest.approx(closed(Fv), rel=1e-13)
    axial = HolzapfelGasserOgden(mu=mu, kappa=kappa, k1=k1, k2=k2, fibres=[[0, 0, 1]], isochoric=isochoric)
    matrix = NeoHookean(mu=mu, kappa=kappa)
    F.value[:] = np.diag([1.0, 0.9, 1.0])
    fibre = fem.assemble_scalar(compat.form((axial.psi(ufl.variable(F)) - matrix.psi(ufl.variable(F))) * ufl.dx))
    tense = k1 / (2 * k2) * (np.exp(k2 * (0.9 ** (-2 / 3) - 1) ** 2) - 1)
    assert fibre == (pytest.approx(tense, rel=1e-12) if isochoric else 0.0)


def test_a_3d_solid_refuses_2_vector_fibres_from_python_too():
    """run_case(material=HolzapfelGasserOgden(fibres=[[1, 0]])) on a 3D solid took the fibre as
    (1, 0, 0) while a case file's 2-vectors are refused there: refused alike, naming the
    material; a 2D solid takes them (in plane)."""
    made = HolzapfelGasserOgden(E=2.138e7, nu=0.27, k1=5e6, k2=10.0, fibres=[[1, 0]])
    with pytest.raises(ConfigError, match=r"^material 'holzapfel-gasser-ogden': the fibres of a 3D solid need 3 "
                                          r"components, e\.g\. fibres = \[\[0, 0, 1\]\] along x3"):
        QuasiStaticSolid(create_unit_cube(MPI.COMM_WORLD, 1, 1, 1), made)
    assert QuasiStaticSolid(create_unit_square(MPI.COMM_WORLD, 1, 1), made).dim == 2

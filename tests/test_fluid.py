"""The periodic Navier-Stokes fluid: operators, the Lai-Peskin step, convergence, input checks."""

import os
import re
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from fsi.fluid import NavierStokes, PeriodicGrid, native
from fsi.fluid.fft import wisdom_path

TWO_PI = 2 * np.pi
ROOT = Path(__file__).resolve().parents[1]
SCHEMES = ("collocated", "staggered")


def fitted_orders(h, err):
    h, err = np.asarray(h), np.asarray(err)
    return np.log(err[1:] / err[:-1]) / np.log(h[1:] / h[:-1])


def assert_divergence_free(ns, *fields):
    for v in fields:
        assert np.abs(ns.divergence(v)).max() <= 1e-12 * np.abs(v).max()


def sample(ns, *components):
    """The vector field whose component i is components[i](x, y[, z]) at component i's points."""
    X = ns.velocity_coordinates()
    return np.array([c(*X[i]) for i, c in enumerate(components)])


def random_field(grid, seed, kmax=3):
    """A smooth random vector field: random Fourier coefficients for |k_j| <= kmax."""
    rng = np.random.default_rng(seed)
    x = grid.coordinates() * (TWO_PI / grid.length)
    v = np.zeros(grid.vector_shape)
    for i in range(grid.dim):
        for k in np.ndindex(*(2 * kmax + 1,) * grid.dim):
            phase = sum((kj - kmax) * xj for kj, xj in zip(k, x))
            v[i] += rng.standard_normal() * np.cos(phase) + rng.standard_normal() * np.sin(phase)
    return v / np.abs(v).max()


# -- an independent oracle: the seed's scheme written literally with numpy.fft ----------------
def reference_step(grid, rho, mu, v, f, dt):
    n, h, d = grid.n, grid.h, grid.dim
    ks = np.meshgrid(*[np.fft.fftfreq(n, 1.0 / n)] * d, indexing="ij")
    s = [np.where((k == 0) | (np.abs(k) == n // 2), 0.0, np.sin(2 * np.pi * k / n) / h) for k in ks]
    lam = sum(-4 * np.sin(np.pi * k / n) ** 2 / h**2 for k in ks)
    s2 = sum(sj**2 for sj in s)
    inv_s2 = np.where(s2 > 0, 1 / np.where(s2 > 0, s2, 1), 0)

    def D(u, j):
        return np.fft.ifftn(1j * s[j] * np.fft.fftn(u)).real

    def S(w):
        return np.array([sum(0.5 * w[j] * D(w[i], j) + 0.5 * D(w[i] * w[j], j) for j in range(d))
                         for i in range(d)])

    def solve(rhs_hat):  # P A^{-1}, A = 1 - dt/2 nu L_h
        u = rhs_hat / (1 - 0.5 * dt * mu / rho * lam)
        div = sum(sj * uj for sj, uj in zip(s, u))
        return np.array([np.fft.ifftn(uj - sj * div * inv_s2).real for sj, uj in zip(s, u)])

    fft = lambda w: np.array([np.fft.fftn(wi) for wi in w])  # noqa: E731
    v_half = solve(fft(v + 0.5 * dt * (f / rho - S(v))))
    v_new = solve((1 + 0.5 * dt * mu / rho * lam) * fft(v) + dt * fft(f / rho - S(v_half)))
    return v_half, v_new


def reference_step_staggered(grid, rho, mu, v, f, dt):
    """The staggered (MAC) scheme written literally: Morinishi et al.'s Div and Adv forms with
    their interpolations (np.roll), the MAC projection with numpy.fft."""
    n, h, d = grid.n, grid.h, grid.dim
    ks = np.meshgrid(*[np.fft.fftfreq(n, 1.0 / n)] * d, indexing="ij")
    D = [(1 - np.exp(-2j * np.pi * k / n)) / h for k in ks]  # (D.u)[m] = sum_j (u_j[m] - u_j[m-e_j])/h
    lam = sum(-4 * np.sin(np.pi * k / n) ** 2 / h**2 for k in ks)
    D2 = sum(abs(Dj) ** 2 for Dj in D)
    inv_D2 = np.where(D2 > 1e-300, 1 / np.where(D2 > 1e-300, D2, 1), 0)

    def N(w):
        out = []
        for i in range(d):
            acc = 0.0
            for j in range(d):
                def shift(u, axis, by):  # u[m + by e_axis]
                    return np.roll(u, -by, axis)
                U_p = 0.5 * (w[j] + shift(w[j], i, 1))  # u_j along x_i, at u_i's point + h/2 e_j
                U_m = shift(U_p, j, -1)  # ... at u_i's point - h/2 e_j
                wi_p, wi_m = shift(w[i], j, 1), shift(w[i], j, -1)
                div = (U_p * 0.5 * (w[i] + wi_p) - U_m * 0.5 * (wi_m + w[i])) / h
                adv = 0.5 * (U_p * (wi_p - w[i]) / h + U_m * (w[i] - wi_m) / h)
                acc = acc + 0.5 * (div + adv)
            out.append(acc)
        return np.array(out)

    def solve(rhs_hat):
        u = rhs_hat / (1 - 0.5 * dt * mu / rho * lam)
        div = sum(Dj * uj for Dj, uj in zip(D, u))
        return np.array([np.fft.ifftn(uj - np.conj(Dj) * div * inv_D2).real for Dj, uj in zip(D, u)])

    fft = lambda w: np.array([np.fft.fftn(wi) for wi in w])  # noqa: E731
    v_half = solve(fft(v + 0.5 * dt * (f / rho - N(v))))
    v_new = solve((1 + 0.5 * dt * mu / rho * lam) * fft(v) + dt * fft(f / rho - N(v_half)))
    return v_half, v_new, N


REFERENCES = {"collocated": reference_step, "staggered": lambda *a: reference_step_staggered(*a)[:2]}


@pytest.mark.parametrize("dim,n", [(2, 16), (3, 8)])
def test_staggered_step_equals_the_mac_scheme_written_literally(dim, n):
    grid = PeriodicGrid(n, 1.3, dim)
    rng = np.random.default_rng(12)
    ns = NavierStokes(grid, 1.7, 0.3, scheme="staggered")
    f = rng.standard_normal(grid.vector_shape)
    dt = 0.4 * grid.h
    for v in (ns.project(rng.standard_normal(grid.vector_shape)), rng.standard_normal(grid.vector_shape)):
        ref_half, ref_new, N = reference_step_staggered(grid, 1.7, 0.3, v, f, dt)
        v_half, v_new = ns.step(v, f, dt)
        assert np.abs(v_half - ref_half).max() <= 1e-12 * np.abs(ref_half).max()
        assert np.abs(v_new - ref_new).max() <= 1e-12 * np.abs(ref_new).max()
        assert_divergence_free(ns, v_half, v_new)
        adv = N(v)
        assert np.abs(ns.advection(v) - adv).max() <= 1e-12 * np.abs(adv).max()


@pytest.mark.parametrize("dim,n", [(2, 16), (3, 8)])
def test_step_equals_the_seed_scheme_written_spectrally(dim, n):
    grid = PeriodicGrid(n, 1.3, dim)
    rng = np.random.default_rng(1)
    ns = NavierStokes(grid, 1.7, 0.3)
    v = ns.project(rng.standard_normal(grid.vector_shape))
    f = rng.standard_normal(grid.vector_shape)
    dt = 0.4 * grid.h
    ref_half, ref_new = reference_step(grid, 1.7, 0.3, v, f, dt)
    v_half, v_new = ns.step(v, f, dt)
    assert np.abs(v_half - ref_half).max() <= 1e-12 * np.abs(ref_half).max()
    assert np.abs(v_new - ref_new).max() <= 1e-12 * np.abs(ref_new).max()
    # A non-divergence-free input is taken as it is (no hidden projection of v^n).
    w = rng.standard_normal(grid.vector_shape)
    ref_half, ref_new = reference_step(grid, 1.7, 0.3, w, f, dt)
    v_half, v_new = ns.step(w, f, dt)
    assert np.abs(v_new - ref_new).max() <= 1e-12 * np.abs(ref_new).max()
    assert_divergence_free(ns, v_half, v_new)


@pytest.mark.parametrize("dim,n", [(2, 16), (3, 8)])
def test_stencils_equal_their_fourier_symbols(dim, n):
    grid = PeriodicGrid(n, 0.7, dim)
    ops = NavierStokes(grid, 1.0, 1.0).ops
    u = np.random.default_rng(2).standard_normal(grid.shape)
    ks = ops.wavenumbers()
    u_hat = np.fft.rfftn(u)
    for j, sj in enumerate(ops.d0_symbols()):
        ref = np.fft.irfftn(1j * sj * u_hat, u.shape, axes=range(dim))
        assert np.abs(ops.d0(u, j, np.empty_like(u)) - ref).max() <= 1e-12 * np.abs(ref).max()
        assert np.all(sj[(ks[j] == 0) | (np.abs(ks[j]) == n // 2)] == 0.0)  # exactly: no pressure there
    ref = np.fft.irfftn(ops.laplacian_symbol() * u_hat, u.shape, axes=range(dim))
    assert np.abs(ops.laplacian(u) - ref).max() <= 1e-12 * np.abs(ref).max()


def rhs_by_formula(u, w, f, a_v, c_nb, c_f, c_adv, staggered):
    """native.rhs's formula in numpy, term by term in the kernel's order (so bitwise equal)."""
    def at(a, *shifts):  # a(x + sum of s e_j) for (j, s) in shifts
        for j, s in shifts:
            a = np.roll(a, -s, axis=j)
        return a
    d, out = u.shape[0], np.empty_like(u)
    for i in range(d):
        acc = a_v * u[i] + c_f * f[i]
        t = 0.0
        for j in range(d):
            t = t + (at(u[i], (j, 1)) + at(u[i], (j, -1)))
        acc = acc + c_nb * t
        t = 0.0
        for j in range(d):
            s = i if staggered else j
            Fp, Fm = w[j] + at(w[j], (s, 1)), at(w[j], (j, -1)) + at(w[j], (j, -1), (s, 1))
            t = t + (Fp * at(w[i], (j, 1)) - Fm * at(w[i], (j, -1)))
        out[i] = acc + c_adv * t
    return out


@pytest.mark.parametrize("staggered", [False, True])
@pytest.mark.parametrize("dim,n", [(2, 18), (2, 26), (2, 64), (3, 20)])
def test_rhs_kernel_equals_its_formula_at_any_alignment(dim, n, staggered):
    """The fused right-hand side (native.c: lines cut into blocks of 8 points placed by the
    input's alignment) bitwise equals its formula, the inputs at every 8-byte offset from a
    64-byte boundary."""
    from fsi.fluid import native
    shape = (dim,) + (n,) * dim
    size, rng = int(np.prod(shape)), np.random.default_rng(n)
    raw = np.empty(3 * size + 32)
    start = -raw.ctypes.data % 64 // 8  # raw[start] on a 64-byte boundary
    for offset in range(8):
        u, w, f = (raw[start + offset + k * (size + 8):][:size].reshape(shape) for k in range(3))
        for a in (u, w, f):
            a[...] = rng.standard_normal(shape)
        coefs = (0.7, 0.3, 1.1, -0.4)
        got = native.rhs(np.empty(shape), u, w, f, *coefs, staggered)
        assert got.tobytes() == rhs_by_formula(u, w, f, *coefs, staggered).tobytes()


@pytest.mark.parametrize("dim,n", [(2, 16), (3, 8)])
def test_mac_stencils_equal_their_fourier_symbols(dim, n):
    grid = PeriodicGrid(n, 0.7, dim)
    ops = NavierStokes(grid, 1.0, 1.0, scheme="staggered").ops
    rng = np.random.default_rng(13)
    v, p = rng.standard_normal(grid.vector_shape), rng.standard_normal(grid.shape)
    axes = tuple(range(1, dim + 1))
    D, G = ops.divergence_symbols(), ops.gradient_symbols()
    v_hat, p_hat = np.fft.rfftn(v, axes=axes), np.fft.rfftn(p)
    ref = np.fft.irfftn(sum(Dj * vj for Dj, vj in zip(D, v_hat)), p.shape, axes=range(dim))
    assert np.abs(ops.divergence(v, np.empty(grid.shape)) - ref).max() <= 1e-12 * np.abs(ref).max()
    ref = np.array([np.fft.irfftn(Gj * p_hat, p.shape, axes=range(dim)) for Gj in G])
    assert np.abs(ops.gradient(p) - ref).max() <= 1e-12 * np.abs(ref).max()
    # D G = L_h (the compact pressure Laplacian), and |D_j| vanishes only at k_j = 0.
    assert np.abs(sum(Dj * Gj for Dj, Gj in zip(D, G)) - ops.laplacian_symbol()).max() <= 1e-9 / grid.h**2
    for k, Dj in zip(ops.wavenumbers(), D):
        assert np.all((np.abs(Dj) == 0) == (k == 0))
    lap = ops.laplacian(v)
    ref = np.fft.irfftn(ops.laplacian_symbol() * v_hat, grid.shape, axes=axes)
    assert np.abs(lap - ref).max() <= 1e-12 * np.abs(ref).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_mac_projection_projects_every_mode_but_the_mean(dim):
    grid = PeriodicGrid(8, 1.0, dim)
    ns = NavierStokes(grid, 1.0, 0.0, scheme="staggered")
    idx = np.indices(grid.shape)
    # Checkerboards (Nyquist combinations), which the collocated D0 cannot see, are projected.
    v = np.zeros(grid.vector_shape)
    v[0] = (-1.0) ** idx[0] + 0.5 * (-1.0) ** idx.sum(axis=0)
    assert np.abs(ns.divergence(v)).max() > 1.0
    w = ns.project(v)
    assert_divergence_free(ns, w)
    assert np.abs(w - v).max() > 0.1
    col = NavierStokes(grid, 1.0, 0.0)
    assert np.abs(col.project(v) - v).max() <= 1e-14  # (the collocated scheme leaves them alone)
    # Only the mean gets no pressure; a projection; random fields come out MAC-divergence-free.
    mean = np.ones(grid.vector_shape) * np.arange(1, dim + 1).reshape((-1,) + (1,) * dim)
    assert np.abs(ns.project(mean) - mean).max() <= 1e-14
    r = np.random.default_rng(14).standard_normal(grid.vector_shape)
    w = ns.project(r)
    assert_divergence_free(ns, w)
    assert np.abs(ns.project(w) - w).max() <= 1e-14
    assert abs(np.vdot(w, r - w)) <= 1e-12 * np.vdot(r, r)  # orthogonal


def taylor_green_error(n, nu, T, cfl, scheme="collocated"):
    """Max error at time T of the 2D Taylor-Green vortex on [0, 2 pi]^2 (each component at its
    own points)."""
    grid = PeriodicGrid(n, TWO_PI, 2)
    ns = NavierStokes(grid, 1.0, nu, scheme=scheme)
    shape = sample(ns, lambda x, y: np.sin(x) * np.cos(y), lambda x, y: -np.cos(x) * np.sin(y))
    steps = int(round(T / (cfl * grid.h)))
    dt = T / steps
    v, f = shape.copy(), np.zeros(grid.vector_shape)
    for _ in range(steps):
        v_half, v = ns.step(v, f, dt)
        assert_divergence_free(ns, v_half, v)
    return np.abs(v - shape * np.exp(-2 * nu * T)).max(), grid.h


@pytest.mark.parametrize("scheme", SCHEMES)
def test_taylor_green_converges_at_order_two(scheme):
    runs = [taylor_green_error(n, nu=0.05, T=1.0, cfl=0.5, scheme=scheme) for n in (16, 32, 64)]
    err, h = zip(*runs)
    orders = fitted_orders(h, err)
    print(scheme, "Taylor-Green errors", err, "orders", orders)
    assert np.all(orders >= 1.9)


def abc(x, y, z):
    return np.array([np.sin(z) + np.cos(y), np.sin(x) + np.cos(z), np.sin(y) + np.cos(x)])


def abc_error(n, nu, T, cfl, scheme="collocated"):
    """Max error at time T of the 3D ABC (Beltrami) flow, A = B = C = 1, on [0, 2 pi]^3.

    curl v = v, so v . grad v = grad |v|^2/2: the advection is a gradient, balanced by the
    pressure, and v decays as exp(-nu t).
    """
    grid = PeriodicGrid(n, TWO_PI, 3)
    ns = NavierStokes(grid, 1.0, nu, scheme=scheme)
    shape = sample(ns, *(lambda *x, i=i: abc(*x)[i] for i in range(3)))
    steps = int(round(T / (cfl * grid.h)))
    dt = T / steps
    v, f = shape.copy(), np.zeros(grid.vector_shape)
    for _ in range(steps):
        v_half, v = ns.step(v, f, dt)
    assert_divergence_free(ns, v_half, v)
    return np.abs(v - shape * np.exp(-nu * T)).max(), grid.h


@pytest.mark.parametrize("scheme", SCHEMES)
def test_abc_flow_converges_at_order_two(scheme):
    runs = [abc_error(n, nu=0.1, T=0.4, cfl=0.5, scheme=scheme) for n in (16, 32, 64)]
    err, h = zip(*runs)
    orders = fitted_orders(h, err)
    print(scheme, "ABC errors", err, "orders", orders)
    assert np.all(orders >= 1.9)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("k", [3, 7])
def test_shear_mode_decays_at_the_amplification_factor(dim, scheme, k):
    """A shear mode, component i varying along x_j only (j != i): divergence-free in both
    schemes, and its advection vanishes exactly (collocated: v_j = 0 and D0_i v_i = 0; staggered:
    F_ii = 2 v_i is constant along x_i and F_il = 0 for l != i). L_h acts on it as lambda(k) =
    -4 sin^2(pi k/N)/h^2 (a shift of the grid commutes with L_h), so with q = (dt/2) nu lambda:
    v^{n+1/2} = v^n/(1 - q) and v^{n+1} = v^n (1 + q)/(1 - q)."""
    n, L, rho, mu, dt = 16, 1.5, 1.3, 0.02, 0.05
    grid = PeriodicGrid(n, L, dim)
    ns = NavierStokes(grid, rho, mu, scheme=scheme)
    X = ns.velocity_coordinates()
    lam = -4 * np.sin(np.pi * k / n) ** 2 / grid.h**2
    q = 0.5 * dt * mu / rho * lam
    for i, j in [(0, dim - 1), (dim - 1, 0)]:
        v = np.zeros(grid.vector_shape)
        v[i] = np.sin(TWO_PI * k * X[i][j] / L + 0.3)
        assert np.abs(ns.advection(v)).max() <= 1e-13
        v_half, v_new = ns.step(v, np.zeros_like(v), dt)
        assert np.abs(v_half - v / (1 - q)).max() <= 1e-12
        assert np.abs(v_new - v * (1 + q) / (1 - q)).max() <= 1e-12
        assert abs(v_new).max() < 0.99 * abs(v).max()  # it does decay


@pytest.mark.parametrize("scheme", SCHEMES)
def test_mean_force_changes_mean_velocity_exactly(scheme):
    grid = PeriodicGrid(16, 2.0, 2)
    rho, dt = 1.4, 0.03
    ns = NavierStokes(grid, rho, 0.05, scheme=scheme)
    v = ns.project(random_field(grid, 3))
    f = np.random.default_rng(4).standard_normal(grid.vector_shape) + np.array([2.0, -3.0])[:, None, None]
    v_half, v_new = ns.step(v, f, dt)
    expected = v.mean(axis=(1, 2)) + dt * f.mean(axis=(1, 2)) / rho
    assert np.abs(v_new.mean(axis=(1, 2)) - expected).max() <= 1e-12
    expected = v.mean(axis=(1, 2)) + 0.5 * dt * f.mean(axis=(1, 2)) / rho
    assert np.abs(v_half.mean(axis=(1, 2)) - expected).max() <= 1e-12


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("dim,n", [(2, 32), (3, 12)])
def test_advection_conserves_energy_and_momentum_exactly(dim, n, scheme):
    grid = PeriodicGrid(n, TWO_PI, dim)
    ns = NavierStokes(grid, 1.0, 0.0, scheme=scheme)
    rng = np.random.default_rng(15)
    for v in (ns.project(random_field(grid, 16, kmax=3)), ns.project(rng.standard_normal(grid.vector_shape))):
        adv = ns.advection(v)
        scale = np.abs(adv).max() * np.abs(v).max() * v.size
        assert abs(np.vdot(v, adv)) <= 1e-14 * scale  # sum_x v . N(v) = 0: no energy from advection
        assert np.abs(adv.sum(axis=tuple(range(1, dim + 1)))).max() <= 1e-14 * np.abs(adv).max() * v[0].size
    # The skew-symmetry does not need a divergence-free field: a random v conserves energy too.
    v = rng.standard_normal(grid.vector_shape)
    adv = ns.advection(v)
    assert abs(np.vdot(v, adv)) <= 1e-14 * np.abs(adv).max() * np.abs(v).max() * v.size


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("dim,n", [(2, 32), (3, 12)])
def test_inviscid_energy_change_is_third_order_in_dt(dim, n, scheme):
    grid = PeriodicGrid(n, TWO_PI, dim)
    ns = NavierStokes(grid, 1.0, 0.0, scheme=scheme)
    v = ns.project(random_field(grid, 5, kmax=2))
    e0 = ns.kinetic_energy(v)
    dts = np.array([0.08, 0.04, 0.02, 0.01])
    change = []
    for dt in dts:
        v_half, v_new = ns.step(v, np.zeros_like(v), dt)
        assert_divergence_free(ns, v_half, v_new)
        change.append(abs(ns.kinetic_energy(v_new) - e0))
    orders = fitted_orders(dts, change)
    print("inviscid |dE|", change, "orders", orders)
    assert np.all(orders >= 2.9)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_energy_budget_of_a_step_closes(scheme):
    # Crank-Nicolson: dE = dt (power of f - rho N(v_half) at v_bar) - dt dissipation(v_bar).
    grid = PeriodicGrid(16, 1.0, 2)
    ns = NavierStokes(grid, 1.1, 0.01, scheme=scheme)
    v = ns.project(random_field(grid, 6))
    f = np.random.default_rng(7).standard_normal(grid.vector_shape)
    dt = 0.01
    v_half, v_new = ns.step(v, f, dt)
    v_bar = 0.5 * (v + v_new)
    power = np.vdot(f - ns.density * ns.advection(v_half), v_bar) * grid.h**2
    expected = dt * (power - ns.dissipation_rate(v_bar))
    change = ns.kinetic_energy(v_new) - ns.kinetic_energy(v)
    assert abs(change - expected) <= 1e-12 * ns.kinetic_energy(v)
    assert ns.dissipation_rate(v_bar) > 0


def test_no_pressure_on_modes_where_every_d0_symbol_vanishes():
    grid = PeriodicGrid(8, 1.0, 2)
    ns = NavierStokes(grid, 1.0, 0.0)
    i, j = np.indices(grid.shape)
    # mean, Nyquist in x, in y, and both: each component separately, no divergence felt.
    v = np.array([1.0 + (-1.0) ** i + 0.5 * (-1.0) ** (i + j), 2.0 - (-1.0) ** j + 0.25 * (-1.0) ** i])
    assert np.abs(ns.project(v) - v).max() <= 1e-14
    w = ns.project(random_field(grid, 8))
    assert np.abs(ns.project(w) - w).max() <= 1e-14  # a projection
    assert_divergence_free(ns, w)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_buffers_inputs_untouched_and_loop_aliasing(scheme):
    grid = PeriodicGrid(16, 1.0, 2)
    ns, fresh = NavierStokes(grid, 1.0, 0.01, scheme=scheme), NavierStokes(grid, 1.0, 0.01, scheme=scheme)
    v0 = ns.project(random_field(grid, 9))
    f0 = random_field(grid, 10)
    v, f = v0.copy(), f0.copy()
    a_half, a_new = ns.step(v, f, 0.01)
    assert np.array_equal(v, v0) and np.array_equal(f, f0)
    # The outputs fed back as inputs (v the v_new buffer, f the v_half buffer) equal copies.
    ref = [r.copy() for r in fresh.step(a_new.copy(), a_half.copy(), 0.01)]
    b_half, b_new = ns.step(a_new, a_half, 0.01)
    assert b_half is a_half and b_new is a_new  # documented: the same two buffers each step
    assert np.array_equal(b_half, ref[0]) and np.array_equal(b_new, ref[1])
    # v the v_half buffer itself.
    ref = fresh.step(b_half.copy(), f, 0.01)
    assert np.array_equal(ns.step(b_half, f, 0.01)[1], ref[1])


def test_an_input_passed_again_is_read_anew_and_checked_again_if_reinterpreted():
    """The step remembers the last arrays it read in place: the same array passed again is read
    with its new values, and one given another shape or dtype in place is checked again."""
    grid = PeriodicGrid(16, 1.0, 2)
    ns, fresh = NavierStokes(grid, 1.0, 0.01), NavierStokes(grid, 1.0, 0.01)
    v, f = ns.project(random_field(grid, 12)), random_field(grid, 13)
    ns.step(v, f, 0.01)
    f *= 2.0
    assert np.array_equal(ns.step(v, f, 0.01)[1], fresh.step(v.copy(), f.copy(), 0.01)[1])
    v.shape = (2, 8, 32)
    with pytest.raises(ValueError, match="^v must have shape"):
        ns.step(v, f, 0.01)
    v.shape = grid.vector_shape
    f.dtype = np.int64  # the same bytes, now integers: converted like any integer input
    assert np.array_equal(ns.step(v, f, 0.01)[1], fresh.step(v.copy(), f.astype(np.float64), 0.01)[1])
    f.dtype = np.float64
    f[0, 3, 4] = np.nan
    with pytest.raises(ValueError, match=r"^f must be finite"):
        ns.step(v, f, 0.01)
    # The same object, shape and strides, its memory moved (resize without the reference check):
    # read where it is now.
    f[0, 3, 4] = 0.0
    ns.step(v, f, 0.01)
    values = v.copy() * 0.5
    v.resize((2, 16, 160), refcheck=False)
    v.resize((2, 16, 16), refcheck=False)
    v[...] = values
    assert np.array_equal(ns.step(v, f, 0.01)[1], fresh.step(values, f.copy(), 0.01)[1])


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("dim,n", [(2, 128), (3, 24)])
def test_a_step_allocates_no_grid_sized_array(dim, n, scheme):
    grid = PeriodicGrid(n, 1.0, dim)
    ns = NavierStokes(grid, 1.0, 0.01, scheme=scheme)
    v = ns.project(random_field(grid, 11, kmax=1))
    f = np.ones(grid.vector_shape)
    ns.step(v, f, 0.01)
    tracemalloc.start()
    try:
        v_half, v_new = ns.step(v, f, 0.01)
        ns.step(v_new, v_half, 0.02)  # a new dt, and inputs that alias the outputs
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    print("peak traced bytes in a step", peak)
    # What remains is small Python objects.
    assert peak < np.zeros(grid.shape).nbytes / 4


def test_wisdom_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert wisdom_path() == tmp_path / "fsi" / "fftw_wisdom"
    NavierStokes(PeriodicGrid(10, 1.0, 2), 1.0, 0.1)
    assert wisdom_path().stat().st_size > 0


def test_vorticity():
    grid = PeriodicGrid(32, TWO_PI, 2)
    ns = NavierStokes(grid, 1.0, 0.1)
    x, y = grid.coordinates()
    v = np.array([np.sin(x) * np.cos(y), -np.cos(x) * np.sin(y)])
    # D0 cos = -sin(h)/h sin: omega = 2 sin(h)/h sin x sin y exactly.
    assert np.abs(ns.vorticity(v) - 2 * np.sin(grid.h) / grid.h * np.sin(x) * np.sin(y)).max() < 1e-13
    grid3 = PeriodicGrid(16, TWO_PI, 3)
    x, y, z = grid3.coordinates()
    abc = np.array([np.sin(z) + np.cos(y), np.sin(x) + np.cos(z), np.sin(y) + np.cos(x)])
    w = NavierStokes(grid3, 1.0, 0.1).vorticity(abc)
    assert np.abs(w - np.sin(grid3.h) / grid3.h * abc).max() < 1e-13  # Beltrami, discretely


def test_staggered_vorticity_on_the_edges():
    grid = PeriodicGrid(32, TWO_PI, 2)
    ns = NavierStokes(grid, 1.0, 0.1, scheme="staggered")
    h = grid.h
    v = sample(ns, lambda x, y: np.sin(x) * np.cos(y), lambda x, y: -np.cos(x) * np.sin(y))
    x, y = grid.coordinates() + h / 2  # the cell corners m h + h/2 (1, 1)
    sigma = np.sin(h / 2) / (h / 2)  # (u(x + h/2) - u(x - h/2))/h of sin, cos: exactly sigma cos, -sigma sin
    assert np.abs(ns.vorticity(v) - 2 * sigma * np.sin(x) * np.sin(y)).max() < 1e-13
    grid3 = PeriodicGrid(16, TWO_PI, 3)
    ns3 = NavierStokes(grid3, 1.0, 0.1, scheme="staggered")
    h = grid3.h
    w = ns3.vorticity(sample(ns3, *(lambda *x, i=i: abc(*x)[i] for i in range(3))))
    X = grid3.coordinates()
    for k in range(3):  # component k on the edges parallel to x_k: m h + h/2 (sum of e_i, i != k)
        edge = X + h / 2 * (1 - np.eye(3)[k]).reshape(3, 1, 1, 1)
        assert np.abs(w[k] - np.sin(h / 2) / (h / 2) * abc(*edge)[k]).max() < 1e-13  # Beltrami


def test_staggered_layout_and_coordinates():
    grid = PeriodicGrid(8, 2.0, 3)
    ns = NavierStokes(grid, 1.0, 0.1, scheme="staggered")
    assert ns.scheme == "staggered" and "staggered" in repr(ns)
    assert np.array_equal(ns.offsets, 0.5 * np.eye(3))
    X = ns.velocity_coordinates()
    assert X.shape == (3, 3) + grid.shape
    for i in range(3):
        assert np.allclose(X[i], grid.coordinates() + grid.h * ns.offsets[i].reshape(3, 1, 1, 1))
    assert np.array_equal(NavierStokes(grid, 1.0, 0.1).offsets, np.zeros((3, 3)))


def test_native_kernels_are_built_once_into_the_cache(tmp_path):
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    code = "from fsi.fluid import native; native.library(); print('ok')"
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
    assert len(list((tmp_path / "fsi").glob("native-*.so"))) == 1
    # A damaged cache entry (truncated) is not fatal: the kernels are built afresh.
    so, = (tmp_path / "fsi").glob("native-*.so")
    so.write_bytes(so.read_bytes()[:100])
    code = ("import numpy as np; from fsi.fluid import native; u = np.ones((2, 8, 8)); "
            "print(native.rhs(np.empty((2, 8, 8)), u, u, u, 1.0, 0.0, 1.0, 0.0, False).sum())")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "256.0", out.stderr
    assert so.stat().st_size > 100  # and the cache entry repaired, for the next process


def test_stale_native_builds_are_pruned(tmp_path, monkeypatch):
    """A build (re)made into the cache removes the builds unused for STALE_DAYS days (an old
    source version's), and keeps the recently used ones and anything not a build of ours."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    folder = tmp_path / "fsi"
    folder.mkdir()
    now = time.time()
    ages = {"native-0123456789abcdef.so": 31, "native-slab-0123456789abcdef.so": 40,
            "native-fedcba9876543210.so": 29, "mine-0123456789abcdef.txt": 400, "fftw_wisdom": 400}
    for name, days in ages.items():
        (folder / name).write_bytes(b"x")
        os.utime(folder / name, (now - days * 86400,) * 2)
    lib = native._load(b"a source no cache holds", native.SOURCE, "native")
    assert lib.fsi_rhs  # the real kernels, built now
    left = {p.name for p in folder.iterdir() if not p.name.startswith(".")}
    built = left - set(ages)
    assert len(built) == 1 and re.fullmatch(r"native-[0-9a-f]{16}\.so", next(iter(built)))
    assert left - built == {"native-fedcba9876543210.so", "mine-0123456789abcdef.txt", "fftw_wisdom"}
    assert now - (folder / next(iter(built))).stat().st_mtime < 3600  # loaded: marked used


@pytest.mark.parametrize("name", ["mac", "Staggered", 3, None])
def test_unknown_scheme_names_the_value_and_the_choices(name):
    with pytest.raises(ValueError, match=r"^scheme\b") as info:
        NavierStokes(PeriodicGrid(8, 1.0, 2), 1.0, 0.1, scheme=name)
    msg = str(info.value)
    assert repr(name) in msg and "'collocated'" in msg and "'staggered'" in msg


GRID = PeriodicGrid(8, 1.0, 2)
GOOD = np.zeros(GRID.vector_shape)
NAN = GOOD.copy()
NAN[1, 2, 3] = np.nan
INF = GOOD.copy()
INF[0, 0, 0] = -np.inf


@pytest.mark.parametrize("call,needle", [
    (lambda: NavierStokes("grid", 1.0, 0.1), "grid"),
    (lambda: NavierStokes(GRID, 0.0, 0.1), "density"),
    (lambda: NavierStokes(GRID, -1.0, 0.1), "density"),
    (lambda: NavierStokes(GRID, np.inf, 0.1), "density"),
    (lambda: NavierStokes(GRID, 1.0, -0.1), "viscosity"),
    (lambda: NavierStokes(GRID, 1.0, np.nan), "viscosity"),
    (lambda: NavierStokes(GRID, 1.0, 0.1, threads=0), "threads"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).step(GOOD, GOOD, 0.0), "dt"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).step(GOOD, GOOD, -0.1), "dt"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).step(GOOD, GOOD, np.nan), "dt"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).step(GOOD[:, :4], GOOD, 0.1), "v"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).step(GOOD, GOOD[0], 0.1), "f"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).step(NAN, GOOD, 0.1), "v"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).step(GOOD, INF, 0.1), "f"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).step(GOOD + 0j, GOOD, 0.1), "v"),
    (lambda: NavierStokes(GRID, 1.0, 0.1).project(NAN), "v"),
    (lambda: NavierStokes(GRID, 1.0, 0.1, scheme="mac"), "scheme"),
    (lambda: NavierStokes(GRID, 1.0, 0.1, scheme="staggered").step(NAN, GOOD, 0.1), "v"),
    (lambda: NavierStokes(GRID, 1.0, 0.1, scheme="staggered").step(GOOD, GOOD[:, :4], 0.1), "f"),
])
def test_bad_input_raises_naming_it(call, needle):
    with pytest.raises(ValueError, match=rf"^{needle}\b") as info:
        call()
    print(info.value)


def test_taylor_green_demo_runs_quick(tmp_path):
    env = dict(os.environ, FSI_DEMO_QUICK="1")
    out = subprocess.run([sys.executable, str(ROOT / "demos" / "taylor_green.py")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "error" in out.stdout
    assert not any(tmp_path.iterdir())  # writes nothing


@pytest.mark.parametrize("shapes", [[(2, 8, 8)], [(2, 256, 256), (2, 256, 129), (3,)], [(5,), (7, 3)]])
def test_empty_block_arrays_are_aligned_disjoint_and_writable(shapes):
    from fsi.fluid.fft import empty_block
    arrays = empty_block(shapes)
    assert [a.shape for a in arrays] == [tuple(s) for s in shapes]
    for i, a in enumerate(arrays):
        assert a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable
        assert a.ctypes.data % 64 == 0
        a[...] = i
    for i, a in enumerate(arrays):  # no array overwrote another
        assert (a == i).all()


@pytest.mark.skipif(not Path("/sys/kernel/mm/transparent_hugepage/enabled").exists()
                    or "[never]" in Path("/sys/kernel/mm/transparent_hugepage/enabled").read_text(),
                    reason="this kernel has no transparent huge pages")
def test_big_blocks_are_advised_as_huge_pages():
    from fsi.fluid.fft import empty_block
    a, = empty_block([(2, 256, 256)])
    a[...] = 1.0  # touched: private anonymous memory (a shared mapping would be shmem, never huge)
    assert a.ctypes.data % (2 << 20) == 0
    fields, lo, hi = {}, None, None
    for line in Path("/proc/self/smaps").read_text().splitlines():  # the mapping holding a
        head = line.split()[0]
        if "-" in head and all(c in "0123456789abcdef-" for c in head):
            lo, hi = (int(x, 16) for x in head.split("-"))
        elif lo <= a.ctypes.data < hi:
            fields[head.rstrip(":")] = line.split()[1:]
    assert "hg" in fields["VmFlags"] and int(fields["Anonymous"][0]) >= a.nbytes // 1024


@pytest.mark.parametrize("dim,n", [(2, 8), (2, 10), (2, 64), (3, 12)])
def test_energetics_equal_their_definitions(dim, n):
    """NavierStokes.energetics (one C pass) against numpy's sums, on odd-sized lines too (n = 10,
    12: not a multiple of the kernel's 8 lanes)."""
    g = PeriodicGrid(n, 1.3, dim)
    ns = NavierStokes(g, 1.7, 0.03)
    rng = np.random.default_rng(n)
    v, f = rng.standard_normal(g.vector_shape), rng.standard_normal(g.vector_shape)
    v[(0,) * (dim + 1)] = 9.0  # a clear max
    want = (float(np.sum(f * v)) * g.h**dim, ns.kinetic_energy(v), ns.dissipation_rate(v),
            float(np.sqrt(np.max(np.sum(v * v, axis=0)))))
    got = ns.energetics(v, f)
    assert got == pytest.approx(want, rel=1e-13)
    assert got[3] == want[3]  # a max is exact
    assert ns.energetics(np.asfortranarray(v), f.astype(np.float32)) == pytest.approx(
        ns.energetics(v, f.astype(np.float32).astype(np.float64)), rel=1e-15)
    with pytest.raises(ValueError, match="f must have shape"):
        ns.energetics(v, f[0])


def test_finite_input_whose_sums_overflow_raises_before_writing():
    """v and f finite, but their sums overflow: the step raises (naming both) and writes neither
    output, as for a non-finite input."""
    from fsi.fluid.navier_stokes import NonFiniteInput

    ns = NavierStokes(PeriodicGrid(8, 1.0, 2), 1.0, 0.01)
    v_half, v_new = ns.step(np.zeros((2, 8, 8)), np.zeros((2, 8, 8)), 0.1)
    before = v_half.copy(), v_new.copy()
    with pytest.raises(NonFiniteInput, match="finite, but their sums overflow"):
        ns.step(np.zeros((2, 8, 8)), np.full((2, 8, 8), 2e307), 1.0)
    assert np.array_equal(v_half, before[0]) and np.array_equal(v_new, before[1])


@pytest.mark.parametrize("kwargs, key", [({"length": True}, "length"), ({"dim": 3.0}, "dim")])
def test_grid_refuses_bools_and_float_dims(kwargs, key):
    with pytest.raises(ValueError, match=f"^{key} must be"):
        PeriodicGrid(8, **kwargs)


@pytest.mark.parametrize("dim, n, where", [(2, 10, 9), (2, 10, 0), (3, 12, 11)])
def test_energetics_max_speed_anywhere_on_a_line(dim, n, where):
    """max |v| is exact wherever on a grid line it lies: also past the kernel's last whole block
    of 8 lanes (n not a multiple of 8), which a maximum at the line's start never reaches."""
    grid = PeriodicGrid(n, 1.3, dim)
    ns = NavierStokes(grid, 1.7, 0.03)
    rng = np.random.default_rng(n + where)
    v, f = rng.standard_normal(grid.vector_shape), rng.standard_normal(grid.vector_shape)
    v[(1,) + (n // 2,) * (dim - 1) + (where,)] = 9.0
    assert ns.energetics(v, f)[3] == float(np.sqrt(np.max(np.sum(v * v, axis=0))))


def test_a_viscosity_over_density_that_overflows_is_refused():
    with pytest.raises(ValueError, match=r"viscosity / density must be finite, got 0\.01 / 1e-320"):
        NavierStokes(PeriodicGrid(8, 1.0, 2), 1e-320, 0.01)

"""The immersed-boundary bridge: kernel moments, adjointness, force/torque/power, accuracy."""

import math

import numpy as np
import pytest

from fsi.errors import ConfigError
from fsi.fluid.grid import PeriodicGrid
from fsi.ib import Markers
from fsi.ib.kernels import COLLOCATED_KERNELS, get_kernel

FIRST_MOMENT = ["peskin4", "roma3", "bao6"]
BAO_K = 59.0 / 60.0 - math.sqrt(29.0) / 20.0
# The kernels' known sum-of-squares constants. cos4: (4 + 2 Σcos + Σcos²)/16 = 3/8 as well.
# bao6: at r = 0 the weights are (K/8 - 1/16, 1/4, 5/8 - K/4, 1/4, K/8 - 1/16) (Bao et al.).
SUM_OF_SQUARES = {
    "peskin4": 3.0 / 8.0,
    "cos4": 3.0 / 8.0,
    "roma3": 1.0 / 2.0,
    "bao6": 2 * (BAO_K / 8 - 1 / 16) ** 2 + 2 / 16 + (5 / 8 - BAO_K / 4) ** 2,
}


def positions(grid, rng, m=40):
    """Random points anywhere (outside the box too), exactly on nodes, and across the edges."""
    L, h, d = grid.length, grid.h, grid.dim
    pts = [rng.uniform(-L, 2 * L, (m, d)),
           rng.integers(0, grid.n, (8, d)) * h,  # exactly on nodes
           rng.integers(-grid.n, 2 * grid.n, (4, d)) * h]  # on nodes of periodic images
    edge = np.array([0.0, L, -1e-17, L - 1e-15, 0.3 * h, L - 0.3 * h, L - 1.5 * h, 2.5 * h])
    pts.append(np.stack([rng.permutation(edge) for _ in range(d)], axis=1))
    return np.concatenate(pts)


def min_image(d, L):
    return d - L * np.round(d / L)


def entries(m):
    """(row, node coordinates (nnz, dim), weight) of the operator's nonzeros."""
    J = m.operator.tocoo()
    x = np.stack(np.unravel_index(J.col, m.grid.shape), axis=1) * m.grid.h
    return J.row, x, J.data


def first_moment_1d(kernel, r):
    """Σ_j (j - r) φ(r - j), straight from φ (no stencil, no operator)."""
    j = np.floor(r)[:, None] + np.arange(-4, 6)
    return ((j - r[:, None]) * kernel.phi(r[:, None] - j)).sum(axis=1)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", COLLOCATED_KERNELS)
def test_moments_through_the_operator(name, dim, rng):
    grid = PeriodicGrid(16, 1.3, dim)
    m = Markers(grid, positions(grid, rng), name)
    J = m.operator
    assert np.abs(np.asarray(J.sum(axis=1)).ravel() - 1.0).max() <= 1e-14  # Σ_x δ_h h^d = 1
    row, x, w = entries(m)
    d = min_image(x - m.X[row], grid.length) / grid.h  # in units of h
    moment = np.stack([np.bincount(row, w * d[:, j], minlength=m.M) for j in range(dim)], axis=1)
    if name in FIRST_MOMENT:
        assert np.abs(moment).max() <= 1e-14
    else:
        # cos4: the product kernel's moment in direction j is the 1D moment at X_j / h.
        exact = np.stack([first_moment_1d(m.kernel, m.X[:, j] / grid.h) for j in range(dim)], axis=1)
        assert np.abs(moment - exact).max() <= 1e-14
        assert np.abs(moment).max() > 1e-3
    # Σ_x (δ_h h^d)² = C^dim: the product of the 1D sums of squares.
    sq = np.asarray(J.multiply(J).sum(axis=1)).ravel()
    assert np.abs(sq - SUM_OF_SQUARES[name] ** dim).max() <= 1e-14


def test_cos4_first_moment_is_about_two_percent_of_h():
    k = get_kernel("cos4")
    r = np.linspace(0.0, 1.0, 20001)
    m1 = first_moment_1d(k, r)
    assert np.abs(first_moment_1d(k, r + 7.0) - m1).max() <= 1e-13  # periodic in r
    assert 0.015 < np.abs(m1).max() < 0.025  # about 0.02 h (0.0211 h)
    assert np.abs(first_moment_1d(get_kernel("peskin4"), r)).max() <= 1e-15


@pytest.mark.parametrize("name", COLLOCATED_KERNELS)
def test_kernel_identities_in_1d(name, rng):
    k = get_kernel(name)
    r = np.concatenate([rng.uniform(-3.0, 3.0, 500), np.arange(-3.0, 3.5, 0.5)])
    j = np.floor(r)[:, None] + np.arange(-4, 6)
    phi = k.phi(r[:, None] - j)
    assert np.abs(phi.sum(axis=1) - 1.0).max() <= 1e-14
    assert np.abs((phi**2).sum(axis=1) - SUM_OF_SQUARES[name]).max() <= 1e-14
    assert k.sum_of_squares == pytest.approx(SUM_OF_SQUARES[name], rel=1e-15)
    assert np.all(k.phi(np.array([-k.width / 2, k.width / 2, 5.0, -5.0])) == 0.0)
    if name != "roma3":  # the even-odd condition: half the weight on even nodes
        even = (j % 2 == 0)
        assert np.abs((phi * even).sum(axis=1) - 0.5).max() <= 1e-14
    if name == "bao6":  # second moment K, third moment zero (Bao, Kaye & Peskin 2016)
        d = r[:, None] - j
        assert np.abs((d**2 * phi).sum(axis=1) - BAO_K).max() <= 1e-13
        assert np.abs((d**3 * phi).sum(axis=1)).max() <= 1e-13
    # the fast stencil is φ itself
    first, w = k.stencil(r)
    first_ref, w_ref = k.stencil_from_phi(r)
    assert np.array_equal(first, first_ref)
    assert np.abs(w - w_ref).max() <= 1e-15
    # φ' against a central difference
    x = rng.uniform(-k.width / 2 - 0.2, k.width / 2 + 0.2, 500)
    e = 1e-6
    assert np.abs((k.phi(x + e) - k.phi(x - e)) / (2 * e) - k.dphi(x)).max() <= 1e-7


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", COLLOCATED_KERNELS)
def test_adjoint_power_and_total_force(name, dim, rng):
    grid = PeriodicGrid(16, 0.7, dim)
    m = Markers(grid, positions(grid, rng), name)
    v = rng.standard_normal(grid.vector_shape)
    F = rng.standard_normal((m.M, dim))
    J = m.operator
    for i in range(dim):
        lhs, rhs = (J @ v[i].ravel()) @ F[:, i], v[i].ravel() @ (J.T @ F[:, i])
        assert abs(lhs - rhs) <= 1e-14 * np.abs(v[i]).sum() * np.abs(F[:, i]).sum()
    U, f = m.interpolate(v), m.spread(F)
    assert U.shape == (m.M, dim) and f.shape == grid.vector_shape
    hd = grid.h**dim
    power_solid, power_fluid = np.sum(F * U), -np.sum(f * v) * hd
    assert abs(power_solid - power_fluid) <= 1e-12 * abs(power_solid)
    total = f.reshape(dim, -1).sum(axis=1) * hd
    assert np.abs(total + F.sum(axis=0)).max() <= 1e-14 * np.abs(F).sum()


def torque(x, force):
    return np.cross(x, force) if x.shape[-1] == 3 else x[..., 0] * force[..., 1] - x[..., 1] * force[..., 0]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", COLLOCATED_KERNELS)
def test_torque(name, dim, rng):
    # A marker cloud well inside the box: node coordinates need no unwrapping.
    grid = PeriodicGrid(16, 1.0, dim)
    X = 0.5 + rng.uniform(-0.25, 0.25, (30, dim))
    F = rng.standard_normal((30, dim))
    m = Markers(grid, X, name)
    f = m.spread(F)
    x = np.moveaxis(grid.coordinates(), 0, -1)
    T_fluid = torque(x, np.moveaxis(f, 0, -1)).reshape(-1, *([3] if dim == 3 else [])).sum(axis=0) * grid.h**dim
    T_solid = torque(X, F).sum(axis=0)
    err = np.abs(T_fluid + T_solid).max() / (np.abs(X).sum(axis=1)[:, None] * np.abs(F)).sum()
    if name in FIRST_MOMENT:
        assert err <= 1e-14
    else:  # cos4 has no first moment: its torque is off by about 0.02 h |F|
        assert err > 1e-5


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", COLLOCATED_KERNELS)
def test_constant_and_linear_fields(name, dim, rng):
    grid = PeriodicGrid(16, 2.0, dim)
    x = grid.coordinates()
    b = rng.standard_normal(dim)
    const = np.broadcast_to(b.reshape((dim,) + (1,) * dim), grid.vector_shape)
    U = Markers(grid, positions(grid, rng), name).interpolate(const)
    assert np.abs(U - b).max() <= 1e-14 * np.abs(b).max()  # any kernel, anywhere
    # A linear field is not periodic: keep the markers and their stencils off the seam.
    A = rng.standard_normal((dim, dim))
    v = np.einsum("ij,j...->i...", A, x) + const
    X = rng.uniform(3.5 * grid.h, grid.length - 3.5 * grid.h, (50, dim))
    err = np.abs(Markers(grid, X, name).interpolate(v) - (X @ A.T + b)).max()
    if name in FIRST_MOMENT:
        assert err <= 1e-13 * np.abs(v).max()
    else:
        assert err > 1e-4 * grid.h * np.abs(A).max()


def smooth_field(x, L):
    k = 2 * np.pi / L
    dim = x.shape[0]
    if dim == 2:
        return np.stack([np.sin(k * x[0] + 0.3) * np.cos(k * x[1]), np.cos(2 * k * x[0] - k * x[1] + 1.0)])
    return np.stack([np.sin(k * x[0] + 0.3) * np.cos(k * x[1]) * np.cos(k * x[2] - 0.5),
                     np.cos(2 * k * x[0] - k * x[1] + 1.0) + np.sin(k * x[2]),
                     np.sin(k * (x[0] + x[1] + x[2]))])


def fitted_order(h, err):
    return np.polyfit(np.log(h), np.log(err), 1)[0]


@pytest.mark.parametrize("dim,ns", [(2, (16, 32, 64, 128)), (3, (24, 48, 96))])
@pytest.mark.parametrize("name", COLLOCATED_KERNELS)
def test_smooth_field_second_order(name, dim, ns, rng):
    L = 1.0
    X = rng.uniform(-L, 2 * L, (40, dim))  # anywhere: the field is periodic
    exact = smooth_field(X.T, L).T
    # cos4's error has an O(h) part, h Σ_j M1(X_j / h) ∂_j v(X) with M1 its first moment:
    # take it out, and what is left must be second order too.
    e = 1e-6
    grad = [(smooth_field((X + e * np.eye(dim)[j]).T, L) - smooth_field((X - e * np.eye(dim)[j]).T, L)).T / (2 * e)
            for j in range(dim)]
    h, err, raw = [], [], []
    for n in ns:
        grid = PeriodicGrid(n, L, dim)
        U = Markers(grid, X, name).interpolate(smooth_field(grid.coordinates(), L))
        h.append(grid.h)
        err.append(np.abs(U - exact).max())
        if name not in FIRST_MOMENT:
            m1 = sum(grid.h * first_moment_1d(get_kernel(name), X[:, j] / grid.h)[:, None] * grad[j]
                     for j in range(dim))
            raw.append(err[-1])
            err[-1] = np.abs(U - exact - m1).max()
    order = fitted_order(np.array(h), np.array(err))
    print(f"{name} {dim}D errors {['%.2e' % e for e in err]} order {order:.3f}",
          f"uncorrected {['%.2e' % e for e in raw]}")
    assert order >= 1.9
    if raw and dim == 2:  # ... and the O(h) part is really there: the correction matters.
        assert raw[-1] > 1.15 * err[-1]


def test_wrapping_and_moved(rng):
    grid = PeriodicGrid(16, 1.0, 2)
    X = rng.uniform(0, 1, (20, 2))
    m = Markers(grid, X)
    shifted = Markers(grid, X + rng.integers(-3, 4, X.shape) * grid.length)
    assert np.abs((m.operator - shifted.operator).toarray()).max() <= 1e-13
    assert m.kernel.name == "peskin4"
    X2 = X + 0.01
    m2 = m.moved(X2)
    assert m2 is not m and np.array_equal(m.X, X) and np.allclose(m2.X, grid.wrap(X2))
    assert m2.kernel is m.kernel and m2.grid is m.grid
    with pytest.raises(ValueError):
        m.X[0, 0] = 1.0  # read-only: the operator is for these positions
    F = rng.standard_normal((20, 2))
    out = np.full(grid.vector_shape, np.nan)
    assert m.spread(F, out=out) is out and np.array_equal(out, m.spread(F))
    v = rng.standard_normal(grid.vector_shape)
    U = np.empty((20, 2))
    assert m.interpolate(v, out=U) is U and np.array_equal(U, m.interpolate(v))
    empty = Markers(grid, np.zeros((0, 2)))
    assert empty.interpolate(v).shape == (0, 2) and not empty.spread(np.zeros((0, 2))).any()


def test_bad_inputs(rng):
    grid = PeriodicGrid(16, 1.0, 2)
    X = rng.uniform(0, 1, (5, 2))
    with pytest.raises(ConfigError, match="unknown kernel 'peskin5'.*peskin4, cos4, roma3, bao6"):
        Markers(grid, X, "peskin5")
    with pytest.raises(ValueError, match=r"shape \(M, 2\).*got shape \(5, 3\)"):
        Markers(grid, rng.uniform(0, 1, (5, 3)))  # 3D markers on a 2D grid
    with pytest.raises(ValueError, match=r"shape \(M, 3\).*got shape \(5, 2\)"):
        Markers(PeriodicGrid(8, 1.0, 3), X)
    with pytest.raises(ValueError, match=r"got shape \(2,\)"):
        Markers(grid, [0.1, 0.2])
    for bad in (np.nan, np.inf, -np.inf):
        Y = X.copy()
        Y[3, 1] = bad
        with pytest.raises(ValueError, match=rf"finite, got X\[3, 1\] = {bad!r}"):
            Markers(grid, Y)
    with pytest.raises(ValueError, match="real"):
        Markers(grid, [["a", "b"]])
    with pytest.raises(TypeError, match="PeriodicGrid"):
        Markers((16, 1.0, 2), X)
    m = Markers(grid, X)
    with pytest.raises(ValueError, match=r"velocity v must have shape \(2, 16, 16\), got shape \(16, 16\)"):
        m.interpolate(np.zeros((16, 16)))
    with pytest.raises(ValueError, match="velocity v must be real"):
        m.interpolate(np.zeros((2, 16, 16), complex))
    with pytest.raises(ValueError, match=r"forces F must have shape \(5, 2\), got shape \(2, 5\)"):
        m.spread(np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"out must be a C-contiguous float64 array of shape \(2, 16, 16\)"):
        m.spread(np.zeros((5, 2)), out=np.zeros((2, 16, 8)))
    with pytest.raises(ValueError, match=r"out must be a C-contiguous float64 array of shape \(5, 2\)"):
        m.interpolate(np.zeros((2, 16, 16)), out=np.zeros((5, 2), np.float32))
    with pytest.raises(ValueError, match=r"of shape \(5, 2\), got \(5, 2\), dtype float64, not C-contiguous"):
        m.interpolate(np.zeros((2, 16, 16)), out=np.zeros((2, 5)).T)


def test_complex_marker_positions_are_refused():
    from fsi.fluid import PeriodicGrid

    with pytest.raises(ValueError, match="marker positions X must be a real"):
        Markers(PeriodicGrid(8, 1.0, 2), np.array([[0.3 + 1j, 0.4]]))

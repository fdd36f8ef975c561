"""The distributed bridge (fsi.ib.distributed) against the serial Markers on the gathered field,
on however many ranks pytest runs under (`make test` runs it under `mpirun -n 2`; on one rank
the slab is the whole grid). Markers straddle the periodic seam and the slab boundaries."""

import numpy as np
import pytest
from mpi4py import MPI

from fsi.fluid import PeriodicGrid
from fsi.fluid.distributed import DistributedNavierStokes
from fsi.ib import Markers
from fsi.ib.distributed import DistributedMarkers

pytestmark = pytest.mark.mpi

COMM = MPI.COMM_WORLD
CASES = [("collocated", "peskin4"), ("collocated", "roma3"), ("staggered", "peskin4"), ("staggered", "cbs43")]


def _setup(dim, n, seed=3):
    g = PeriodicGrid(n, length=1.0, dim=dim)
    fluid = DistributedNavierStokes(g, 1.0, 0.01, COMM, planner_effort="FFTW_ESTIMATE")
    rng = np.random.default_rng(seed)  # the same on every rank
    X = rng.uniform(0, 1, (60, dim))
    # Across the periodic seam (both sides of x0 = 0 and the other axes) and near every slab
    # boundary of every rank, on both sides of it.
    seam = rng.uniform(0, 1, (12, dim))
    seam[:6, 0] = rng.uniform(-2 * g.h, 2 * g.h, 6)
    seam[6:, -1] = rng.uniform(1 - 2 * g.h, 1 + 2 * g.h, 6)
    bounds = [b for r in COMM.allgather(fluid.local_box) for b in r]
    slab = rng.uniform(0, 1, (4 * len(bounds), dim))
    slab[:, 0] = np.repeat(np.array(bounds) * g.h, 4) + rng.uniform(-2.5 * g.h, 2.5 * g.h, 4 * len(bounds))
    X = np.vstack([X, seam, slab])
    v = rng.standard_normal(g.vector_shape)
    F = rng.standard_normal(X.shape)
    return g, fluid, X, v, F


@pytest.mark.parametrize("layout,kernel", CASES)
@pytest.mark.parametrize("dim,n", [(2, 16), (3, 12)])
def test_equals_serial_markers(dim, n, layout, kernel):
    g, fluid, X, v, F = _setup(dim, n)
    ser = Markers(g, X, kernel=kernel, layout=layout)
    dis = DistributedMarkers(fluid, X, kernel=kernel, layout=layout)
    U_s, U_d = ser.interpolate(v), dis.interpolate(fluid.local_part(v))
    assert np.max(np.abs(U_d - U_s)) <= 1e-12 * np.max(np.abs(U_s))
    # identical on every rank
    assert all(np.array_equal(U_d, u) for u in COMM.allgather(U_d))
    f_s, f_d = ser.spread(F), fluid.gather(dis.spread(F))
    assert np.max(np.abs(f_d - f_s)) <= 1e-12 * np.max(np.abs(f_s))
    assert np.array_equal(f_d, f_s)  # bitwise, in fact: each row summed on its owner in the serial order


@pytest.mark.parametrize("layout,kernel", CASES)
@pytest.mark.parametrize("dim,n", [(2, 16), (3, 12)])
def test_adjoint_and_power_identity(dim, n, layout, kernel):
    g, fluid, X, v, F = _setup(dim, n, seed=5)
    dis = DistributedMarkers(fluid, X, kernel=kernel, layout=layout)
    vl = fluid.local_part(v)
    U = dis.interpolate(vl)
    f = dis.spread(F)
    p_solid = float(np.sum(F * U))
    p_fluid = COMM.allreduce(float(np.sum(f * vl)), op=MPI.SUM) * g.h**dim
    scale = np.sum(np.abs(F)) * np.max(np.abs(U))
    assert abs(p_solid + p_fluid) <= 1e-13 * scale
    # total force: sum_x f h^d = -sum_a F_a on each component (partition of unity)
    total = COMM.allreduce(f.reshape(dim, -1).sum(axis=1), op=MPI.SUM) * g.h**dim
    assert np.max(np.abs(total + F.sum(axis=0))) <= 1e-12 * np.sum(np.abs(F))


def test_first_moment_kernel_interpolates_linear_field():
    """peskin4 has the first-moment property: a linear field (away from the seam) is
    interpolated exactly, markers in every slab."""
    g, fluid, _, _, _ = _setup(2, 32)
    X = np.column_stack([np.linspace(0.2, 0.8, 41), np.full(41, 0.5)])
    c = fluid.velocity_coordinates()  # (dim, dim, m0, n)
    v = np.stack([c[0][0] + 2 * c[0][1], 3 * c[1][1] - c[1][0]])
    U = DistributedMarkers(fluid, X, kernel="peskin4").interpolate(v)
    exact = np.column_stack([X[:, 0] + 2 * X[:, 1], 3 * X[:, 1] - X[:, 0]])
    assert np.max(np.abs(U - exact)) <= 1e-12


def test_bad_input_on_one_rank_raises_on_every_rank():
    """interpolate is collective: a bad ``out`` on one rank only must not leave the others
    waiting in the Allreduce; every rank raises, the bad one naming the parameter."""
    g, fluid, X, v, _ = _setup(2, 16)
    dis = DistributedMarkers(fluid, X)
    vl = fluid.local_part(v)
    bad = COMM.rank == COMM.size - 1
    out = np.empty((dis.M, 3)) if bad else np.empty((dis.M, 2))
    with pytest.raises(ValueError) as err:
        dis.interpolate(vl, out=out)
    assert ("out must be" in str(err.value)) if bad else ("other rank" in str(err.value))
    # and the bridge still works afterwards, on every rank alike
    U = dis.interpolate(vl)
    assert all(np.array_equal(U, u) for u in COMM.allgather(U))

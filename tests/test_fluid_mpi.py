"""The distributed fluid (fsi.fluid.distributed) against the serial stepper, on however many
ranks pytest runs under: `make test` runs these under `mpirun -n 2`; on one rank they check the
slab machinery with a single slab (ghost rows from itself). Every rank runs the serial stepper
on the gathered global field and compares."""

import numpy as np
import pytest
from mpi4py import MPI

from fsi.fluid import NavierStokes, PeriodicGrid
from fsi.fluid.distributed import DistributedNavierStokes

pytestmark = pytest.mark.mpi

COMM = MPI.COMM_WORLD
CASES = [(2, 32), (3, 16)]
SCHEMES = ("collocated", "staggered")
RHO, MU, DT = 1.3, 0.02, 2e-3


def _pair(dim, n, scheme):
    g = PeriodicGrid(n, length=1.0, dim=dim)
    ser = NavierStokes(g, RHO, MU, scheme=scheme, planner_effort="FFTW_ESTIMATE")
    dis = DistributedNavierStokes(g, RHO, MU, COMM, scheme=scheme, planner_effort="FFTW_ESTIMATE")
    return g, ser, dis


def _random_fields(g, ser, seed=7):
    rng = np.random.default_rng(seed)  # the same on every rank
    v = ser.project(rng.standard_normal(g.vector_shape))
    f = 50.0 * rng.standard_normal(g.vector_shape)
    return v, f


def _rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("dim,n", CASES)
def test_step_equals_serial(dim, n, scheme):
    g, ser, dis = _pair(dim, n, scheme)
    v, f = _random_fields(g, ser)
    vs, vl, fl = v.copy(), dis.local_part(v), dis.local_part(f)
    for _ in range(5):
        hs, vs = ser.step(vs, f, DT)
        hl, vl = dis.step(vl, fl, DT)
        assert vl.shape == dis.local_vector_shape
        assert _rel(dis.gather(hl), hs) <= 1e-12
        assert _rel(dis.gather(vl), vs) <= 1e-12
    assert _rel(vs, v) > 1e-3  # the steps did something
    # divergence-free to round-off, on each slab (scale |v|/h)
    scale = np.max(np.abs(vs)) / g.h
    assert np.max(np.abs(dis.divergence(vl))) <= 1e-12 * scale
    assert np.max(np.abs(dis.divergence(hl))) <= 1e-12 * scale


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("dim,n", CASES)
def test_diagnostics_equal_serial(dim, n, scheme):
    g, ser, dis = _pair(dim, n, scheme)
    v, f = _random_fields(g, ser, seed=3)
    raw = v + np.random.default_rng(4).standard_normal(g.vector_shape)  # not divergence-free
    vl, rl = dis.local_part(v), dis.local_part(raw)
    assert dis.kinetic_energy(vl) == pytest.approx(ser.kinetic_energy(v), rel=1e-12)
    assert dis.dissipation_rate(vl) == pytest.approx(ser.dissipation_rate(v), rel=1e-12)
    assert _rel(dis.gather(dis.divergence(rl)), ser.divergence(raw)) <= 1e-12
    assert _rel(dis.gather(dis.vorticity(rl)), ser.vorticity(raw)) <= 1e-12
    assert _rel(dis.gather(dis.advection(rl)), ser.advection(raw)) <= 1e-12
    assert _rel(dis.gather(dis.project(rl)), ser.project(raw)) <= 1e-12
    assert _rel(dis.gather(dis.velocity_coordinates()), ser.velocity_coordinates()) == 0.0
    # The step's fused sums: the numpy definitions, to round-off, serial and distributed alike.
    want = (float(np.sum(f * raw)) * g.h**dim, ser.kinetic_energy(raw), ser.dissipation_rate(raw),
            float(np.sqrt(np.max(np.sum(raw * raw, axis=0)))))
    for got in (ser.energetics(raw, f), dis.energetics(rl, dis.local_part(f))):
        assert got == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("dim,n", CASES)
def test_layout(dim, n):
    g, _, dis = _pair(dim, n, "collocated")
    start, stop = dis.local_box
    boxes = COMM.allgather(dis.local_box)
    assert boxes[0][0] == 0 and boxes[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(boxes, boxes[1:]))  # a partition of axis 0, in rank order
    assert dis.local_slice()[0] == slice(start, stop)
    assert dis.local_vector_shape == (dim, stop - start) + (n,) * (dim - 1)
    x = np.arange(np.prod(g.vector_shape), dtype=float).reshape(g.vector_shape)
    assert np.array_equal(dis.gather(dis.local_part(x)), x)


def test_outputs_are_reused_and_inputs_may_alias():
    g, ser, dis = _pair(2, 32, "staggered")
    v, f = _random_fields(g, ser)
    vl, fl = dis.local_part(v), dis.local_part(f)
    h1, v1 = dis.step(vl, fl, DT)
    expect_h, expect_v = dis.gather(h1), dis.gather(v1)
    h2, v2 = dis.step(v1, h1, DT)  # inputs are the output buffers themselves
    assert h2 is h1 and v2 is v1
    hs, vs = ser.step(expect_v, expect_h, DT)
    assert _rel(dis.gather(v2), vs) <= 1e-12


def test_bad_input_raises_on_every_rank():
    g, ser, dis = _pair(2, 32, "collocated")
    v, f = _random_fields(g, ser)
    vl, fl = dis.local_part(v), dis.local_part(f)
    if COMM.rank == COMM.size - 1:
        fl[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        dis.step(vl, fl, DT)
    with pytest.raises(ValueError, match="shape|on another rank"):
        dis.step(vl[:, :1] if COMM.rank == 0 else vl, dis.local_part(f), DT)


class _FiveRanks(MPI.Intracomm):
    """COMM_SELF claiming 5 ranks: the size rule is checked from n and P alone, before any
    collective call, so it can be tested on any number of ranks."""

    def Get_size(self):
        return 5


def test_too_many_ranks_for_n():
    with pytest.raises(ValueError, match=r"n = 8 over P = 5 ranks needs n >= 2 P"):
        DistributedNavierStokes(PeriodicGrid(8, dim=2), 1.0, 0.1, _FiveRanks(MPI.COMM_SELF))

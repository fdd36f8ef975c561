"""The Lai-Peskin Navier-Stokes stepper on a grid distributed over MPI ranks in slabs.

The same discrete scheme as :class:`fsi.fluid.NavierStokes` (the equations are in
``navier_stokes`` and ``operators``; nothing is restated here), with the grid split into slabs
along axis 0: rank r owns the rows ``local_box = (start, stop)`` of axis 0 of every grid array,
i.e. the local arrays are ``v_global[(slice(None),) + ns.local_slice()]``, shape
``ns.local_vector_shape = (dim, stop - start, n, ..., n)``. Memory and FFT work divide by P.

Per substep:

- the explicit right-hand side (stencils) on the slab, one fused C pass (``native_slab.c``, the
  serial kernel's body) reading one ghost row of v (and v^{n+1/2}) on each side of axis 0;
  the ghost rows come from the two neighbouring ranks by ``MPI.Sendrecv`` (periodic: rank 0's
  lower neighbour is rank P - 1), one strided datatype carrying all d components;
- the forward real FFT of the vector field by mpi4py-fft's ``PFFT`` (slab decomposition on the
  grid's axis 0, planned once; its transposes are MPI all-to-alls), which leaves each rank a box
  of the spectral grid distributed along its last (half-length) axis;
- the pointwise solve and projection on that box (one C pass, the serial one's arithmetic);
- the inverse FFT back to the slab.

The only collectives the step adds to mpi4py-fft's are two small allreduces (the input checks:
shapes and dtypes, then finiteness, so that bad input raises on every rank, never on one).
Diagnostics: ``kinetic_energy``, ``dissipation_rate`` and ``energetics`` are global (allreduce);
``divergence``, ``vorticity``, ``advection`` and ``project`` act on the local slab (the first
three with one ghost exchange).

Slabs may be uneven (mpi4py-fft's split: the first n mod P ranks own one row more); every
rank must own at least one row of axis 0 and one index of the distributed spectral axis, so
n >= 2 P is required (a ValueError naming n and P otherwise, raised identically on every rank
before any collective call). FFTW runs single-threaded by default (``threads=1`` under MPI).

Why a class of its own rather than a ``comm=`` argument on ``NavierStokes``: the serial stepper's
buffers, plans (pyfftw, batched over components, padded backward plans) and kernels are laid
out for the whole grid, and its P = 1 speed is a requirement; the distributed one has other
buffers (ghosted slabs), another FFT engine and other kernels. Both share the operators, the
symbol table and the C stencil body, so the scheme is written once.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from mpi4py import MPI
from mpi4py_fft import PFFT

from fsi.fluid import fft, native
from fsi.fluid.grid import PeriodicGrid
from fsi.fluid.navier_stokes import NonFiniteInput, _positive, _Stepper

class DistributedNavierStokes(_Stepper):
    """Incompressible Navier-Stokes on a periodic grid split in slabs along axis 0 over ``comm``.

    ``ns = DistributedNavierStokes(grid, density, viscosity, comm, scheme="collocated")``; then
    ``v_half, v_new = ns.step(v, f, dt)`` with v, f this rank's slabs (shape
    ``ns.local_vector_shape``), the same semantics and buffer rules as ``NavierStokes.step``
    (the outputs are the stepper's two reused buffers; the inputs may be those buffers). Every
    rank must call every method (each is collective over ``comm``) with its own slab.
    """

    def __init__(self, grid: PeriodicGrid, density: float, viscosity: float, comm=None, *,
                 scheme: str = "collocated", threads: int = 1, planner_effort: str = "FFTW_ESTIMATE"):
        comm = MPI.COMM_WORLD if comm is None else comm
        if not isinstance(comm, MPI.Intracomm):
            raise ValueError(f"comm must be an mpi4py intracommunicator, got {comm!r}")
        super().__init__(grid, density, viscosity, scheme)
        fft.check_planning(threads, planner_effort)
        P = comm.Get_size()
        if grid.n < 2 * P:
            raise ValueError(f"a slab decomposition of n = {grid.n} over P = {P} ranks needs n >= 2 P "
                             f"(every rank owns a row of axis 0 and of the spectral axis 1)")
        self.comm = comm
        self.threads = int(threads)
        d, n = grid.dim, grid.n

        # FFTW_ESTIMATE by default: FFTW_MEASURE's timed choice varied between two processes
        # (even replaying cached wisdom), so one 2-rank run in about 20 differed from the others by
        # round-off from the first step on, and a resumed run could not be bitwise the run it
        # continues; ESTIMATE's plans were the same in 100 runs of 100 and cost 1% here (2D
        # n = 128..512, 3D n = 64 on two ranks: the all-to-alls dominate).
        # mpi4py-fft: one transform of the whole vector field (axes 1..d of (d, n, ..., n), the
        # component axis not distributed: grid=(1, -1) puts the slabs on the grid's axis 0), the
        # untransposed axes collapsed into one FFTW call; planned once. The stencil pass writes
        # straight into the transform's input array and the solve works in place on its output
        # array, so a substep copies only the inverse transform's result into its output buffer.
        self._pfft = PFFT(comm, (d,) + grid.shape, axes=tuple(range(1, d + 1)), dtype=np.float64,
                          grid=(1, -1), collapse=True, threads=self.threads, planner_effort=planner_effort)
        self._phys_slice = tuple(self._pfft.local_slice(False)[1:])
        self._spec_slice = tuple(self._pfft.local_slice(True)[1:])
        r0, r1 = self._phys_slice[0].start, self._phys_slice[0].stop
        self.local_box = (int(r0), int(r1))
        m0 = r1 - r0
        self.local_vector_shape = tuple(self._pfft.shape(False))
        self.local_shape = self.local_vector_shape[1:]
        self._spectral_shape = tuple(self._pfft.shape(True))
        self._m0 = m0
        self._size = n**d

        # Buffers, allocated once: ghosted inputs (one row each side of axis 0), the transform's
        # own input (the rhs) and output (the spectral field), the two outputs.
        ghosted = (d, m0 + 2) + (n,) * (d - 1)
        self._v_pad = np.zeros(ghosted)
        self._h_pad = np.zeros(ghosted)
        self._rhs_buf = self._pfft.forward.input_array
        self._U = self._pfft.forward.output_array
        assert self._rhs_buf.shape == self.local_vector_shape and self._rhs_buf.flags.c_contiguous
        assert self._U.shape == self._spectral_shape and self._U.flags.c_contiguous
        self._v_half = np.empty(self.local_vector_shape)
        self._v_new = np.empty(self.local_vector_shape)
        self._f_in = np.empty(self.local_vector_shape)

        # The spectral box's symbols: the serial table restricted to this rank's index ranges.
        self._box = native.spectral_box(self.ops.symbol_table(), self._spec_slice)

        # Ghost exchange: all d components' row in one strided datatype (d blocks of a row,
        # stride one component). Neighbours on the periodic ring of ranks.
        row = n ** (d - 1)
        self._row = row
        self._ghost_type = MPI.DOUBLE.Create_vector(d, row, (m0 + 2) * row).Commit()
        rank = comm.Get_rank()
        self._lower, self._upper = (rank - 1) % P, (rank + 1) % P
        # The global index k = 0 lives on the rank whose spectral box starts at 0 on every axis.
        self._owns_mean = all(s.start == 0 for s in self._spec_slice)

        lib = native.slab_library()
        self._rhs = functools.partial(lib.fsi_rhs_slab, d, n, m0, int(self.ops.staggered),
                                      self._rhs_buf.ctypes.data)
        self._solve = self._box.step_solver(self._U, self.nu, 1.0 / self._size)

    # -- layout -------------------------------------------------------------------------------
    def local_slice(self):
        """This rank's part of a global grid array: ``x_global[(...,) + ns.local_slice()]``
        (rows local_box of axis 0, all of the others)."""
        return self._phys_slice

    def local_part(self, x_global) -> np.ndarray:
        """This rank's slab of a global scalar or vector grid array (a new C-contiguous array)."""
        x = np.asarray(x_global)
        return np.ascontiguousarray(x[(Ellipsis,) + self._phys_slice])

    def gather(self, x_local) -> np.ndarray:
        """The global array from every rank's slab, on every rank (allgather; outputs, tests)."""
        x = np.asarray(x_local)
        axis = x.ndim - self.grid.dim
        return np.concatenate(self.comm.allgather(x), axis=axis)

    @property
    def offsets(self) -> np.ndarray:
        """(dim, dim): v[i][m] lives at (m + offsets[i]) h, as ``NavierStokes.offsets``."""
        return self.ops.offsets

    def velocity_coordinates(self) -> np.ndarray:
        """(dim, dim, m0, n, ...): the coordinates of each velocity component's points on the slab."""
        return np.ascontiguousarray(self.ops.velocity_coordinates()[(slice(None), slice(None)) + self._phys_slice])

    # -- the step -------------------------------------------------------------------------------
    def step(self, v, f, dt):
        """One Lai-Peskin step on the slab: returns (v^{n+1/2}, v^{n+1}), the reused buffers."""
        dt = _positive("dt", dt)
        v, f = self._fields(v=v, f=f)
        if f.dtype != np.float64 or not f.flags.c_contiguous or np.may_share_memory(f, self._v_half):
            np.copyto(self._f_in, f)  # f is read after v_half is written
            f = self._f_in
        d, h = self.grid.dim, self.grid.h
        q = 0.5 * dt * self.nu
        pv, ph, pf = self._v_pad.ctypes.data, self._h_pad.ctypes.data, f.ctypes.data

        # Substep 1: rhs = v^n + dt/2 (f/rho - N(v^n)).
        self._v_pad[:, 1:-1] = v
        self._exchange(self._v_pad)
        self._rhs(pv, pv, pf, 1.0, 0.0, 0.5 * dt / self.density, -0.125 * dt / h)
        self._forward()
        self._check_finite_inputs(v, f)
        self._solve(dt)
        self._backward(self._v_half)

        # Substep 2: rhs = (1 + dt/2 nu L_h) v^n + dt (f/rho - N(v^{n+1/2})).
        self._h_pad[:, 1:-1] = self._v_half
        self._exchange(self._h_pad)
        c = q / h**2
        self._rhs(pv, ph, pf, 1.0 - 2 * d * c, c, dt / self.density, -0.25 * dt / h)
        self._forward()
        self._solve(dt)
        self._backward(self._v_new)
        return self._v_half, self._v_new

    def _exchange(self, pad):
        """Fill the ghost rows of a ghosted slab from the neighbouring ranks (periodic)."""
        flat, row, m0, t = pad.reshape(-1), self._row, self._m0, self._ghost_type
        # own first row -> lower neighbour's upper ghost; own last row -> upper's lower ghost
        self.comm.Sendrecv([flat[row:], 1, t], self._lower, 0, [flat[(m0 + 1) * row:], 1, t], self._upper, 0)
        self.comm.Sendrecv([flat[m0 * row:], 1, t], self._upper, 1, [flat, 1, t], self._lower, 1)

    def _forward(self):
        """_U <- unnormalised DFT of _rhs_buf (the transform's own arrays)."""
        self._pfft.forward(normalize=False)

    def _backward(self, out):
        """out <- unnormalised inverse DFT of _U (through _rhs_buf, which it overwrites)."""
        self._pfft.backward(output_array=out, normalize=False)

    def _check_finite_inputs(self, v, f):
        # The k = 0 coefficient of each rhs component sums every value of v and f on all ranks;
        # its owner tells everyone (one allreduce), so a bad input raises on every rank.
        bad = self._owns_mean and not np.isfinite(self._U[(slice(None),) + (0,) * self.grid.dim]).all()
        if self.comm.allreduce(bool(bad), op=MPI.LOR):
            self._field("v", v, collective=False)
            self._field("f", f, collective=False)
            raise NonFiniteInput("v and f must be finite: a non-finite value on another rank "
                                 "(or their sums overflowed)")

    # -- diagnostics ----------------------------------------------------------------------------
    def project(self, v):
        """The divergence-free part P v of the slab's global field (a new local array)."""
        v = self._field("v", v)
        self._rhs_buf[...] = v
        self._forward()
        self._box.solve(self._U, self._box.factors(0.0, 1.0 / self._size))
        out = np.empty(self.local_vector_shape)
        self._backward(out)
        return out

    def kinetic_energy(self, v):
        """rho/2 sum_x |v|^2 h^d over the whole grid (allreduce)."""
        v = self._field("v", v)
        local = float(np.vdot(v, v))
        return 0.5 * self.density * self.comm.allreduce(local, op=MPI.SUM) * self.grid.h**self.grid.dim

    def energetics(self, v, f):
        """As ``NavierStokes.energetics`` over the whole grid, from this rank's slabs of v and f
        (one ghost exchange, one allreduce of the sums, one of the max)."""
        v, f = self._fields(v=v, f=f)
        v, f = (np.ascontiguousarray(x, dtype=np.float64) for x in (v, f))
        pad, out, buf = self._ghosted(v), np.empty(4), np.empty((self.grid.dim + 1) * self.grid.n)
        native.slab_library().fsi_step_sums_slab(self.grid.dim, self.grid.n, self._m0, pad.ctypes.data,
                                                 f.ctypes.data, out.ctypes.data, buf.ctypes.data)
        sums = np.append(self.comm.allreduce(out[:3], op=MPI.SUM), self.comm.allreduce(out[3], op=MPI.MAX))
        return self._energetics(sums)

    def dissipation_rate(self, v):
        """-mu sum_x v . L_h v h^d over the whole grid (allreduce), as ``NavierStokes``'s."""
        v = self._field("v", v)
        pad = self._ghosted(v)
        h2 = self.grid.h**2
        lap = np.empty(self.local_vector_shape)
        native.slab_library().fsi_rhs_slab(self.grid.dim, self.grid.n, self._m0, int(self.ops.staggered),
                                           lap.ctypes.data, pad.ctypes.data, None, None,
                                           -2.0 * self.grid.dim / h2, 1.0 / h2, 0.0, 0.0)
        local = float(np.vdot(v, lap))
        return -self.viscosity * self.comm.allreduce(local, op=MPI.SUM) * self.grid.h**self.grid.dim

    def divergence(self, v):
        """The scheme's divergence at the slab's nodes (a new local scalar array)."""
        pad = self._ghosted(self._field("v", v))
        return np.ascontiguousarray(self.ops.divergence(pad, np.empty(pad.shape[1:]))[1:-1])

    def vorticity(self, v):
        """The scheme's curl on the slab (2D a scalar, 3D a vector; points as ``NavierStokes``)."""
        pad = self._ghosted(self._field("v", v))
        w = self.ops.vorticity(pad)
        return np.ascontiguousarray(w[1:-1] if self.grid.dim == 2 else w[:, 1:-1])

    def advection(self, v):
        """The scheme's advection N(v) on the slab (a new local array)."""
        pad = self._ghosted(self._field("v", v))
        out = np.empty(self.local_vector_shape)
        native.slab_library().fsi_rhs_slab(self.grid.dim, self.grid.n, self._m0, int(self.ops.staggered),
                                           out.ctypes.data, pad.ctypes.data, pad.ctypes.data, None,
                                           0.0, 0.0, 0.0, 0.25 / self.grid.h)
        return out

    def _ghosted(self, v):
        pad = np.empty_like(self._v_pad)
        pad[:, 1:-1] = v
        self._exchange(pad)
        return pad

    # -- validation -------------------------------------------------------------------------------
    def _fields(self, **arrays):
        """The step's shape and dtype checks of its inputs, agreed by all ranks in one allreduce
        (finiteness is the step's later, free check)."""
        checked, msg = [], None
        for name, x in arrays.items():
            try:
                checked.append(self._field(name, x, finite=False, collective=False))
            except ValueError as exc:
                msg = msg or str(exc)
        if self.comm.allreduce(msg is not None, op=MPI.LOR):
            raise ValueError(msg or f"{', '.join(arrays)}: bad input on another rank (its own message says which)")
        return checked

    def _field(self, name, x, finite=True, collective=True):
        """Check a local slab. The verdict is agreed by all ranks (one allreduce) before anyone
        raises, so a bad slab on one rank raises on all of them, each with its own message."""
        x = np.asarray(x)
        shape = self.local_vector_shape
        msg, error = None, ValueError
        if x.shape != shape:
            msg = f"{name} must have shape {shape} (this rank's local_vector_shape), got shape {x.shape}"
        elif x.dtype.kind not in "fiu":
            msg = f"{name} must be a real array, got dtype {x.dtype}"
        elif finite:
            bad = ~np.isfinite(x)
            if bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                error = NonFiniteInput
                msg = (f"{name} must be finite, got {int(bad.sum())} non-finite values on rank "
                       f"{self.comm.Get_rank()} (first local {name}[{idx}] = {x[idx]!r})")
        if collective:
            failed = self.comm.allreduce(msg is not None, op=MPI.LOR)
            if failed and msg is None:
                msg = f"{name}: bad input on another rank (its own message says which)"
        if msg is not None:
            raise error(msg)
        return x

    def __repr__(self):
        return (f"DistributedNavierStokes({self.grid!r}, density={self.density!r}, viscosity={self.viscosity!r}, "
                f"scheme={self.scheme!r}, ranks={self.comm.Get_size()}, local_box={self.local_box})")

"""The immersed-boundary bridge on a grid distributed in slabs along axis 0 (issue 7).

``DistributedMarkers(fluid, X, kernel, layout)`` is :class:`fsi.ib.Markers` for the slabs of a
:class:`fsi.fluid.distributed.DistributedNavierStokes` (``fluid.local_box = (start, stop)``):
``interpolate(v_local)`` returns the (M, dim) marker velocities, identical on every rank, and
``spread(F)`` returns this rank's slab of the force density. The operators are the serial
ones (:func:`fsi.ib.markers.build_operator`, :func:`fsi.ib.markers.build_staggered_operators`:
the same stencils, the same staggered half-cell offsets, the same composite kernels) restricted
to the columns of the rows this rank owns.

Markers are replicated, not distributed. Every rank holds all M marker positions and all M
forces. They are small: M is O(n^(d-1)), and the solid already hands every rank the full
(M, dim) force array. Issue 7 says "markers move between ranks as they cross boxes". Here no
marker ever moves between ranks, because every rank always has every marker. The step updates
the positions identically on every rank, since U is the same everywhere after the allreduce,
so nothing needs to migrate and there is no ownership to hand over at a slab boundary or at
the periodic seam. What replication costs: each rank evaluates the 1D stencils of direction 0
for all M markers (O(M w) work), then keeps and assembles only the markers whose stencil
touches its own rows (O(M_local w^d)).

Since the forces are replicated too, a rank can compute the spread force density on its own
rows directly: row x of f = -Jᵀ F / h^d needs only the markers whose stencil covers x, and
this rank has all of them. So the spreading needs no ghost band and no reverse sum of ghost
rows into the neighbours: every contribution to a row is added on the rank that owns it, in
the serial order (marker by marker). The spread slab is therefore bitwise the serial one's
restriction. Interpolation is one sum over the grid: each rank adds the terms of its own rows,
and one ``Allreduce`` of the (M, dim) partial sums completes it (equal to the serial value to
round-off; the order of the additions differs).

Adjointness and the power identity hold globally. The local operator is a set of columns of
the serial J_i, so Σ_a F_a·U_a = -Σ_ranks Σ_(x in slab) f·v h^d (one allreduce of the local
sum), to round-off, on either layout and for any kernel.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI

from fsi.ib.markers import _Bridge, _check_array


def _local_assemble(grid, M, factors, start, stop):
    """The CSR operator (M, (stop - start) n^(d-1)) of the product of 1D factors (direction 0
    first, from :func:`fsi.ib.markers._factor`), restricted to the grid rows [start, stop) of
    axis 0, columns the C-order ravel of the local slab. Each row keeps the serial operator's
    entry order (the non-owned entries dropped)."""
    dim, n = grid.dim, grid.n
    stride0 = n ** (dim - 1)
    idx0, w0 = factors[0]
    row0 = idx0.astype(np.int64) // stride0  # (width0, M): the global rows of direction 0's stencil
    owned0 = (row0 >= start) & (row0 < stop)
    touch = np.flatnonzero(owned0.any(axis=0))  # markers with a stencil point in this slab
    m0 = stop - start
    if touch.size == 0:
        return sp.csr_matrix((M, m0 * stride0))
    cols = ((row0[:, touch] - start) * stride0)
    owned = owned0[:, touch]
    data = w0[:, touch]
    for idx, wT in factors[1:]:
        rows = cols.shape[0] * idx.shape[0]
        cols = (cols[:, None, :] + idx[None, :, touch].astype(np.int64)).reshape(rows, touch.size)
        data = (data[:, None, :] * wT[None, :, touch]).reshape(rows, touch.size)
        owned = np.broadcast_to(owned[:, None, :], (owned.shape[0], idx.shape[0], touch.size)).reshape(rows, touch.size)
    colsT, dataT, ownedT = cols.T, data.T, owned.T  # (touch, per marker): the serial row order
    counts = np.zeros(M, dtype=np.int64)
    counts[touch] = ownedT.sum(axis=1)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    itype = np.int32 if m0 * stride0 < 2**31 and indptr[-1] < 2**31 else np.int64
    return sp.csr_matrix((np.ascontiguousarray(dataT[ownedT]), colsT[ownedT].astype(itype), indptr.astype(itype)),
                         shape=(M, m0 * stride0))


class DistributedMarkers(_Bridge):
    """Markers X (M, dim), replicated on every rank, on ``fluid``'s slab-distributed grid.

    ``DistributedMarkers(fluid, X, kernel="peskin4", layout="collocated")``: ``fluid`` is a
    :class:`~fsi.fluid.distributed.DistributedNavierStokes` (or anything with ``grid``,
    ``comm`` and ``local_box``); X, kernel and layout as for :class:`fsi.ib.Markers`. X must be
    the same on every rank. ``interpolate`` is collective (one allreduce); ``spread`` is local.
    :attr:`operators` are the local ones (M, local nodes): this rank's columns of the serial J_i.
    """

    def __init__(self, fluid, X, kernel="peskin4", layout: str = "collocated"):
        self._fluid, self._comm = fluid, fluid.comm
        self._start, self._stop = (int(b) for b in fluid.local_box)
        grid = fluid.grid
        self._local_shape = (self._stop - self._start,) + (grid.n,) * (grid.dim - 1)
        super().__init__(grid, X, kernel, layout)

    def _assembler(self, grid, M, factors):
        return _local_assemble(grid, M, factors, self._start, self._stop)

    @property
    def local_vector_shape(self) -> tuple:
        return (self._grid.dim,) + self._local_shape

    def moved(self, X_new) -> "DistributedMarkers":
        return DistributedMarkers(self._fluid, X_new, self._kernel, self._layout)

    # --- the bridge ----------------------------------------------------------------------
    def interpolate(self, v_local, out=None) -> np.ndarray:
        """U (M, dim) from this rank's slab of v: local partial sums, one Allreduce (collective).
        The same U on every rank. Bad input on any rank raises on every rank (that rank names
        it), after the Allreduce: raising before it would leave the other ranks waiting there."""
        shape = (self.M, self._grid.dim)
        error = None
        try:
            v = _check_array("velocity v (local slab)", v_local, self.local_vector_shape)
            out = self._check_out("out", out, shape)
        except ValueError as e:
            error = e
        # The partial sums and, last, this rank's error flag: one reduction carries both.
        part = np.zeros(self.M * self._grid.dim + 1)
        if error is None:
            self._interpolate_into(v, part[:-1].reshape(shape))
        else:
            part[-1] = 1.0
        self._comm.Allreduce(MPI.IN_PLACE, part, op=MPI.SUM)
        if error is not None:
            raise error
        if part[-1]:
            raise ValueError(f"interpolate: the input on {int(part[-1])} other rank(s) was bad (see their error)")
        out[...] = part[:-1].reshape(shape)
        return out

    def spread(self, F, out=None) -> np.ndarray:
        """This rank's slab of f = -Σ_a F_a δ_h(x - X_a) from the (replicated) forces F (M, dim).
        Local: no communication (see the module docstring)."""
        F = _check_array("forces F", F, (self.M, self._grid.dim))
        return self._spread_into(F, self._check_out("out", out, self.local_vector_shape))

    def __repr__(self):
        return (f"DistributedMarkers(M={self.M}, kernel={self._kernel.name!r}, layout={self._layout!r}, "
                f"local_box={(self._start, self._stop)}, grid={self._grid!r})")

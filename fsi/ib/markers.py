"""Lagrangian markers on the periodic grid: interpolation and spreading (seed §2.1, §2.3).

For markers X_a and grid nodes x, one sparse matrix J[a, x] = δ_h(x - X_a) h^d (dimensionless;
each row sums to 1) serves both directions of the bridge:

    U_a  = Σ_x v(x) δ_h(x - X_a) h^d        U = J v            (interpolation)
    f(x) = -Σ_a F_a δ_h(x - X_a)             f = -Jᵀ F / h^d    (spreading)

F_a is the nodal force the fluid exerts on the solid (already integrated over the boundary);
the fluid gets the opposite, hence the minus sign. Since spreading uses the transpose of the
very matrix interpolation uses, Σ_a F_a·U_a = -Σ_x f·v h^d holds to round-off: the power the
solid receives is the power the fluid gives (Newton's third law, discretely).

Each velocity component has its own operator. On the collocated grid (``layout="collocated"``,
the seed's scheme) every component lives at the nodes x = m h and all share one operator. On the
staggered MAC grid (``layout="staggered"``) component i lives at the faces x + h/2 e_i (pressure
and MAC divergence at the nodes x = m h), and is interpolated and spread with its own operator
J_i on its own shifted grid; with a composite B-spline kernel, J_i has its own 1D factor per
direction as well (:mod:`fsi.ib.kernels`). Each J_i is a partition of unity and spreading
component i uses J_iᵀ, so adjointness, the power identity and the total force hold on either
layout, for any kernel.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from fsi.fluid.grid import PeriodicGrid
from fsi.ib.kernels import COLLOCATED_KERNELS, CompositeKernel, Kernel, get_kernel


def _check_grid(grid):
    if not isinstance(grid, PeriodicGrid):
        raise TypeError(f"grid must be a PeriodicGrid, got {type(grid).__name__}: {grid!r}")


def _check_positions(grid, X) -> np.ndarray:
    """X as a float (M, dim) array of finite numbers, or a ValueError saying what is wrong."""
    try:
        if np.iscomplexobj(X):  # asarray would drop the imaginary part with a mere warning
            raise TypeError(f"dtype {np.asarray(X).dtype}")
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"marker positions X must be a real (M, {grid.dim}) array: {err}") from None
    if X.ndim != 2 or X.shape[1] != grid.dim:
        raise ValueError(
            f"marker positions X must have shape (M, {grid.dim}) for the {grid.dim}D grid "
            f"{grid!r}, got shape {X.shape}"
        )
    bad = ~np.isfinite(X)
    if bad.any():
        a, j = np.argwhere(bad)[0]
        raise ValueError(f"marker positions X must be finite, got X[{a}, {j}] = {float(X[a, j])!r} "
                         f"({int(bad.any(axis=1).sum())} markers not finite)")
    return X


def _check_array(name, value, shape) -> np.ndarray:
    value = np.asarray(value)
    if value.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {value.shape}")
    if not np.isrealobj(value) or value.dtype == object:
        raise ValueError(f"{name} must be real, got dtype {value.dtype}")
    return np.ascontiguousarray(value, dtype=float)


def build_operator(grid, X, kernels, shift=None, assemble=None) -> sp.csr_matrix:
    """The (M, n^dim) CSR matrix J[a, x] = Π_j φ_j((x_j - X_aj) / h) of markers X on ``grid``.

    ``kernels``: one :class:`Kernel` per direction (the same one for the usual δ_h);
    ``shift``: per-direction offset of the nodes in units of h (nodes at (i + shift_j) h),
    zero by default; staggered grids use it. X must already be wrapped into [0, L).
    Vectorised over markers × stencil, no Python loop over markers. Columns index the C-order
    ravel of a grid scalar, i.e. ``v[i].ravel()``. ``assemble(grid, M, factors)`` makes the matrix
    from the 1D factors (default: all columns; the distributed bridge keeps its slab's).
    """
    assemble = assemble or _assemble
    s = X / grid.h
    if shift is not None:
        s = s - np.asarray(shift, dtype=float)
    if all(k is kernels[0] for k in kernels):
        first, w = kernels[0].stencil(s)  # one call for all directions: (M, dim), (M, dim, width)
        parts = [(first[:, j], w[:, j]) for j in range(grid.dim)]
    else:
        parts = [k.stencil(s[:, j]) for j, k in enumerate(kernels)]
    return assemble(grid, X.shape[0], [_factor(grid, j, f, wj) for j, (f, wj) in enumerate(parts)])


def _index_type(grid):
    return np.int32 if grid.n**grid.dim < 2**31 else np.int64


def _factor(grid, j, first, w):
    """Direction j's stencil as (columns, weights), both (width, M), stencil-offset-major.

    Columns are the periodic images of the stencil nodes, pre-multiplied by the C-order stride
    n^(dim-1-j); offset-major so that numpy's inner loops run over the M markers rather than
    over a stencil of 2-6 points.
    """
    n, itype = grid.n, _index_type(grid)
    width = w.shape[-1]
    idx = ((first[None, :] + np.arange(width)[:, None]) % n).astype(itype) * itype(n ** (grid.dim - 1 - j))
    return idx, np.ascontiguousarray(w.T)


def _assemble(grid, M, factors):
    """The CSR product operator of one 1D factor per direction (from :func:`_factor`)."""
    cols = data = None
    for j, (idx, wT) in enumerate(factors):
        if j == 0:
            cols, data = idx, wT
        else:
            rows = cols.shape[0] * idx.shape[0]
            cols = (cols[:, None, :] + idx[None, :, :]).reshape(rows, M)
            data = (data[:, None, :] * wT[None, :, :]).reshape(rows, M)
    per_row = cols.shape[0]
    indptr = np.arange(0, M * per_row + 1, per_row, dtype=_index_type(grid))
    # n >= 8 exceeds every stencil width, so a row never holds a column twice.
    return sp.csr_matrix((np.ascontiguousarray(data.T).ravel(), np.ascontiguousarray(cols.T).ravel(), indptr),
                         shape=(M, grid.n**grid.dim))


def staggered_offsets(dim) -> np.ndarray:
    """The MAC layout's node offsets in units of h: row i is component i's shift, h/2 e_i."""
    return 0.5 * np.eye(dim)


def build_staggered_operators(grid, X, kernel, assemble=None) -> tuple:
    """One CSR operator per velocity component on the MAC grid: component i at x + h/2 e_i.

    ``kernel``: a 1D :class:`Kernel` (the same φ in every direction, each component on its own
    shifted grid) or a :class:`CompositeKernel` (component i: ``normal`` in direction i on the
    shifted coordinate, ``tangential`` in the others). X must already be wrapped into [0, L).
    Direction j needs only two 1D stencils whatever the component: the shifted one (j = i) and
    the unshifted one (j != i); each is evaluated once and shared by the components.
    ``assemble`` as for :func:`build_operator`.
    """
    assemble = assemble or _assemble
    dim, M = grid.dim, X.shape[0]
    s = X / grid.h
    normal, tangential = kernel.factors(0, 2)  # (k, k) for a 1D kernel
    f_face, w_face = normal.stencil(s - 0.5)  # direction j of component j: nodes at (m + 1/2) h
    f_node, w_node = tangential.stencil(s)  # direction j of the other components: nodes at m h
    face = [_factor(grid, j, f_face[:, j], w_face[:, j]) for j in range(dim)]
    node = [_factor(grid, j, f_node[:, j], w_node[:, j]) for j in range(dim)]
    return tuple(assemble(grid, M, [face[j] if j == i else node[j] for j in range(dim)]) for i in range(dim))


LAYOUTS = ("collocated", "staggered")


class _Bridge:
    """What every bridge shares: the kernel and layout checks, the wrapped positions, the
    read-only views, the operators (one per velocity component) and the component loops. A
    subclass may set ``_assembler(grid, M, factors)`` to keep only some columns (the distributed
    bridge: its slab's)."""

    def __init__(self, grid: PeriodicGrid, X, kernel="peskin4", layout: str = "collocated"):
        _check_grid(grid)
        self._kernel = get_kernel(kernel)
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {', '.join(map(repr, LAYOUTS))}, got {layout!r}")
        if layout == "collocated" and self._kernel.staggered_only:
            raise ValueError(
                f"kernel {self._kernel.name!r} is a composite kernel for staggered (MAC) grids only "
                f"(one factor per direction of each velocity component): use layout='staggered', or a "
                f"collocated kernel ({', '.join(COLLOCATED_KERNELS)})")
        self._layout = layout
        X = grid.wrap(_check_positions(grid, X))
        # np.mod can round a tiny negative coordinate up to exactly L: fold it back.
        X[X >= grid.length] = 0.0
        X.setflags(write=False)
        self._grid = grid
        self._X = X
        self._ops = self._component_operators()

    def _component_operators(self):
        """One operator per velocity component; collocated: all share one."""
        assemble = self._assembler
        if self._layout == "staggered":
            return build_staggered_operators(self._grid, self._X, self._kernel, assemble)
        J = build_operator(self._grid, self._X, (self._kernel,) * self._grid.dim, assemble=assemble)
        return (J,) * self._grid.dim

    _assembler = None  # the builders' default (every column); the distributed bridge keeps its slab

    # --- read-only views -----------------------------------------------------------------
    @property
    def grid(self) -> PeriodicGrid:
        return self._grid

    @property
    def X(self) -> np.ndarray:
        """The wrapped positions, (M, dim), read-only."""
        return self._X

    @property
    def M(self) -> int:
        return self._X.shape[0]

    @property
    def kernel(self) -> "Kernel | CompositeKernel":
        return self._kernel

    @property
    def layout(self) -> str:
        """``"collocated"`` or ``"staggered"``."""
        return self._layout

    @property
    def offsets(self) -> np.ndarray:
        """(dim, dim): row i is the offset of component i's nodes in units of h, i.e. component i
        lives at (m + offsets[i]) h. Zero when collocated; h/2 e_i when staggered."""
        d = self._grid.dim
        return staggered_offsets(d) if self._layout == "staggered" else np.zeros((d, d))

    @property
    def operators(self) -> tuple:
        """(J_0, ..., J_(dim-1)): component i is interpolated with J_i and spread with J_iᵀ; J_i[a, y]
        is the kernel weight of component i's node y (see :attr:`offsets`) for marker a."""
        return self._ops

    # --- the component loops -------------------------------------------------------------
    def _interpolate_into(self, v, out):
        for i, J in enumerate(self._ops):
            out[:, i] = J @ v[i].reshape(-1)
        return out

    def _spread_into(self, F, out):
        g = self._grid
        scale = -1.0 / g.h**g.dim
        for i, J in enumerate(self._ops):
            out[i] = (J.T @ (scale * F[:, i])).reshape(out.shape[1:])
        return out

    @staticmethod
    def _check_out(name, out, shape):
        if out is None:
            return np.empty(shape)
        if (not isinstance(out, np.ndarray) or out.shape != shape or out.dtype != np.float64
                or not out.flags.c_contiguous):  # written in place, also by MPI (a raw buffer)
            desc = (f"{out.shape}, dtype {out.dtype}{'' if out.flags.c_contiguous else ', not C-contiguous'}"
                    if isinstance(out, np.ndarray) else type(out).__name__)
            raise ValueError(f"{name} must be a C-contiguous float64 array of shape {shape}, got {desc}")
        return out


class Markers(_Bridge):
    """Markers X (M, dim) on a :class:`PeriodicGrid`, with their interpolation/spreading operator.

    ``Markers(grid, X, kernel="peskin4", layout="collocated")``; X may lie anywhere (it is
    wrapped periodically), ``kernel`` is a name from :data:`fsi.ib.kernels.KERNELS`, a
    :class:`Kernel` or a :class:`CompositeKernel`. ``layout`` says where the velocity components
    live: ``"collocated"`` (all at the nodes m h, the seed's scheme) or ``"staggered"`` (MAC:
    component i at m h + h/2 e_i; see :attr:`offsets`). The composite B-spline kernels
    (``"cbs43"``, ...) are staggered-only: with ``layout="collocated"`` they raise ValueError.

    A Markers object is immutable: the operator is built once, for one configuration, and
    :meth:`moved` returns a new object for new positions. Nothing of the old operator can be
    reused when markers move, and the Lai-Peskin step needs two configurations alive at once
    (interpolate at X^n, spread and interpolate at X^{n+1/2}); immutable objects make it
    impossible to apply an operator that no longer matches its positions.
    """

    @property
    def operator(self) -> sp.csr_matrix:
        """J (M, n^dim), J[a, x] = δ_h(x - X_a) h^d, shared by every component (collocated only)."""
        if self._layout != "collocated":
            raise ValueError("a staggered Markers has one operator per velocity component: use .operators[i]")
        return self._ops[0]

    def moved(self, X_new) -> "Markers":
        """A new Markers at X_new, same grid, kernel and layout (this one is left as it was)."""
        return Markers(self._grid, X_new, self._kernel, self._layout)

    # --- the bridge ----------------------------------------------------------------------
    def interpolate(self, v, out=None) -> np.ndarray:
        """U_a = Σ_x v(x) δ_h(x - X_a) h^d for a grid vector field v (dim, n, ..., n).

        Returns U (M, dim), written into ``out`` when given.
        """
        g = self._grid
        v = _check_array("velocity v", v, g.vector_shape)
        return self._interpolate_into(v, self._check_out("out", out, (self.M, g.dim)))

    def spread(self, F, out=None) -> np.ndarray:
        """f(x) = -Σ_a F_a δ_h(x - X_a): the fluid's force density from the nodal forces F (M, dim)
        the fluid exerts on the solid.

        Returns f (dim, n, ..., n), written into ``out`` when given (no grid-sized allocation
        beyond one component's temporary).
        """
        g = self._grid
        F = _check_array("forces F", F, (self.M, g.dim))
        return self._spread_into(F, self._check_out("out", out, g.vector_shape))

    def __repr__(self):
        return f"Markers(M={self.M}, kernel={self._kernel.name!r}, layout={self._layout!r}, grid={self._grid!r})"

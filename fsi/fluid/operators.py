"""The fluid's difference operators on the periodic grid, for both schemes (seed section 2.3).

One place for every spatial operator, each in both of its exact forms: stencils in physical
space (the explicit terms: O(N) work, no transform; evaluated in one fused C pass, ``native``)
and Fourier symbols (the implicit viscous solve and the projection, diagonal per mode). On a
periodic grid a stencil is a circulant matrix and the DFT diagonalises it, so the two forms are
the same discrete operator (tests check this to round-off). No dealiasing, as in the seed.
Index notation: u[m] is the value at grid index m, m + e_j the periodic neighbour along axis j,
k_j the integer wavenumber (rfftn layout), N = n points a side.

**Collocated** (``scheme="collocated"``, the seed's): every velocity component at the nodes
x = m h::

    D0_j u    = (u[m + e_j] - u[m - e_j]) / (2h)                    -> i sin(2 pi k_j/N)/h
    L_h u     = sum_j (u[m + e_j] + u[m - e_j] - 2 u[m]) / h^2      -> -sum_j 4 sin^2(pi k_j/N)/h^2
    S_h(v)v_i = 1/2 v_j D0_j v_i + 1/2 D0_j(v_i v_j)                 (summed over j)
              = 1/(4h) sum_j (F_j[m] v_i[m + e_j] - F_j[m - e_j] v_i[m - e_j]),
      F_j[m]  = v_j[m] + v_j[m + e_j]                                (an exact identity)

The D0 symbol vanishes at k_j = 0 and k_j = N/2: the mean and the Nyquist combinations get no
pressure correction.

**Staggered** (``scheme="staggered"``, MAC): velocity component i at the faces x = m h + h/2 e_i
(array v[i][m]), pressure and divergence at the nodes m h::

    (D.u)[m]  = sum_j (u_j[m] - u_j[m - e_j]) / h      -> D_j = (1 - exp(-2 pi i k_j/N))/h
                                                          = exp(-i pi k_j/N) 2i sin(pi k_j/N)/h
    (G p)_j[m] = (p[m + e_j] - p[m]) / h               -> G_j = -conj(D_j)
                                                          = exp(+i pi k_j/N) 2i sin(pi k_j/N)/h
    L_h u_i   the same 5/7-point Laplacian, on component i's own grid (same symbol)
    N(u)_i[m] = 1/(4h) sum_j (F_ij[m] u_i[m + e_j] - F_ij[m - e_j] u_i[m - e_j]),
      F_ij[m] = u_j[m] + u_j[m + e_i]

so D G = L_h (the compact pressure Laplacian), |D_j| = 2 |sin(pi k_j/N)|/h vanishes only at
k_j = 0, and every mode but k = 0 is projected exactly. F_ij/2 is u_j interpolated along x_i to
the point between u_i[m] and u_i[m + e_j] (for j = i, to the node m + e_i). N is the
second-order skew-symmetric form of Morinishi, Lund, Vasilyev & Moin (J. Comput. Phys. 143,
1998): (Div + Adv)/2 with Div_i = delta_j(ubar_j^{x_i} ubar_i^{x_j}) and
Adv_i = avg^{x_j}(ubar_j^{x_i} delta_j u_i), which reduce to the line above.

Both advections are skew-symmetric matrices in u_i (entry F/(4h) above the diagonal, -F/(4h)
below, for any advecting field): sum_m u_i N_i = 0, so they conserve kinetic energy exactly in
space; and for a discretely divergence-free advecting field (v^n and v^{n+1/2} are projected)
sum_m N_i = 0, so they conserve momentum (not for an arbitrary field). Both schemes' stencils share one kernel:
F_ij[m] = w_j[m] + w_j[m + e_s] with s = j (collocated) or s = i (staggered).
"""

from __future__ import annotations

import numpy as np

from fsi.fluid import native
from fsi.fluid.grid import PeriodicGrid


class _Operators:
    """What both schemes share: the kernel, the Laplacian, the wavenumbers, the symbol table.

    ``divergence`` and ``vorticity`` take their shape from the array (periodic along every
    axis): the distributed fluid applies them to a slab with one ghost row on each side of
    axis 0 and keeps the own rows, which read only their +-1 neighbours.

    Whole-grid conveniences (``advection``, ``laplacian``, ``divergence``, ...) return new arrays;
    the step uses :meth:`rhs` and the symbol table directly. Grid arrays are float64.
    """

    scheme = ""
    staggered = False

    def __init__(self, grid: PeriodicGrid):
        self.grid = grid
        self.dim = grid.dim

    # -- physical space -------------------------------------------------------------------
    def rhs(self, out, u, w, f, a_v, c_nb, c_f, c_adv):
        """out_i <- a_v u_i + c_nb sum_j (u_i[m+e_j] + u_i[m-e_j]) + c_f f_i + c_adv 4h N(w)_i,
        one fused pass (see ``native.rhs``). C-contiguous float64, out overlapping nothing."""
        return native.rhs(out, u, w, f, a_v, c_nb, c_f, c_adv, self.staggered)

    def advection(self, v, scale=1.0):
        """scale times the scheme's skew-symmetric advection of v by itself (a new array)."""
        v = np.ascontiguousarray(v, dtype=np.float64)
        return self.rhs(np.empty_like(v), v, v, None, 0.0, 0.0, 0.0, 0.25 * scale / self.grid.h)

    def laplacian(self, u):
        """L_h u for a scalar or vector u (a new array; each component on its own grid)."""
        u = np.ascontiguousarray(u, dtype=np.float64)
        scalar = u.ndim == self.dim
        if scalar:  # the kernel works on vectors: a scalar rides in component 0
            u = np.concatenate([u[None], np.zeros((self.dim - 1,) + u.shape)])
        h2 = self.grid.h**2
        out = self.rhs(np.empty_like(u), u, None, None, -2.0 * self.dim / h2, 1.0 / h2, 0.0, 0.0)
        return out[0] if scalar else out

    @property
    def offsets(self) -> np.ndarray:
        """(dim, dim): row i is the offset of velocity component i's points in units of h, i.e.
        v[i][m] lives at (m + offsets[i]) h: zero (collocated) or e_i/2 (staggered). The same
        convention as ``fsi.ib.Markers.offsets``."""
        return 0.5 * np.eye(self.dim) if self.staggered else np.zeros((self.dim, self.dim))

    def vorticity_offsets(self) -> np.ndarray:
        """(components, dim): the offsets (in h) of :meth:`vorticity`'s points, one row a
        component (one row in 2D): zero (collocated), or the cell edges' (staggered)."""
        rows = 1 if self.dim == 2 else 3
        if not self.staggered:
            return np.zeros((rows, self.dim))
        return np.full((1, 2), 0.5) if self.dim == 2 else 0.5 * (1 - np.eye(3))

    def at_nodes(self, u, offsets) -> np.ndarray:
        """u (components, n, ..., n), component c at (m + offsets[c]) h, averaged to the nodes
        m h (a new array; the identity where an offset is 0): along each axis j with offset
        1/2, u(m h) = (u[m - e_j] + u[m]) / 2. What output files (point data on the nodes)
        and node-based plots need of a staggered field."""
        u = np.array(u, dtype=np.float64)
        for c, off in enumerate(np.asarray(offsets)):
            for j in np.flatnonzero(off):
                u[c] = 0.5 * (u[c] + np.roll(u[c], 1, axis=j))
        return u

    def velocity_coordinates(self) -> np.ndarray:
        """(dim, dim, n, ..., n): [i] are the coordinates of velocity component i's points."""
        x = self.grid.coordinates()
        return np.array([x + self.grid.h * off.reshape((-1,) + (1,) * self.dim) for off in self.offsets])

    # -- Fourier space (rfftn layout: last axis 0..N/2) ------------------------------------
    def wavenumbers(self):
        """Integer wavenumbers per axis, each shaped to broadcast over the spectral grid."""
        n, d = self.grid.n, self.dim
        ks = []
        for j in range(d):
            k = np.fft.rfftfreq(n, 1.0 / n) if j == d - 1 else np.fft.fftfreq(n, 1.0 / n)
            shape = [1] * d
            shape[j] = k.size
            ks.append(np.rint(k).astype(np.int64).reshape(shape))
        return ks

    def _laplacian_1d(self, k):
        return -4.0 * np.sin(np.pi * k / self.grid.n) ** 2 / self.grid.h**2

    def laplacian_symbol(self):
        """L_h -> -sum_j 4 sin^2(pi k_j / N) / h^2, as a full spectral-shaped array."""
        return np.ascontiguousarray(sum(self._laplacian_1d(k) for k in self.wavenumbers()))

    def _divergence_1d(self, k):
        raise NotImplementedError

    def divergence_symbols(self):
        """Per axis the complex symbol D_j of the scheme's divergence (D.u -> sum_j D_j u_j),
        broadcastable over the spectral grid. The projection removes the part along conj(D)."""
        return [self._divergence_1d(k) for k in self.wavenumbers()]

    def symbol_table(self) -> np.ndarray:
        """(dim, 3, n): per axis Re D_j, Im D_j and the Laplacian's lambda_j over the axis'
        wavenumber indices (the last axis' first n//2 + 1 entries): what the C solve reads."""
        n = self.grid.n
        table = np.zeros((self.dim, 3, n))
        for j, k in enumerate(self.wavenumbers()):
            k = k.reshape(-1)
            dj = self._divergence_1d(k)
            table[j, 0, :k.size], table[j, 1, :k.size] = dj.real, dj.imag
            table[j, 2, :k.size] = self._laplacian_1d(k)
        return table


class CollocatedOperators(_Operators):
    """The seed's collocated operators on ``grid`` (``scheme = "collocated"``)."""

    scheme = "collocated"
    staggered = False

    def central_difference(self, u, axis, out):
        """out <- u[m + e_axis] - u[m - e_axis] = 2h D0_axis u (unscaled)."""
        np.subtract(np.roll(u, -1, axis), np.roll(u, 1, axis), out=out)
        return out

    def d0(self, u, axis, out):
        """out <- D0_axis u."""
        self.central_difference(u, axis, out)
        out *= 0.5 / self.grid.h
        return out

    def divergence(self, v, out):
        """out <- sum_j D0_j v_j (scalar, at the nodes)."""
        out[...] = sum(self.d0(v[j], j, np.empty(v.shape[1:])) for j in range(self.dim))
        return out

    def vorticity(self, v):
        """D0 curl of v at the nodes: a scalar D0_x v_y - D0_y v_x in 2D, a vector in 3D."""
        def d(i, j):  # D0_j v_i
            return self.d0(v[i], j, np.empty(v.shape[1:]))
        if self.dim == 2:
            return d(1, 0) - d(0, 1)
        return np.array([d(2, 1) - d(1, 2), d(0, 2) - d(2, 0), d(1, 0) - d(0, 1)])

    def d0_symbols(self):
        """Per axis the real s_j with D0_j -> i s_j, s_j = sin(2 pi k_j / N) / h, broadcastable.

        Exactly zero at k_j = 0 and k_j = N/2 (sin(pi) is 1.2e-16 in floating point; those
        zeros decide which modes get no pressure correction).
        """
        return [self._d0_1d(k) for k in self.wavenumbers()]

    def _d0_1d(self, k):
        n = self.grid.n
        s = np.sin(2 * np.pi * k / n) / self.grid.h
        s[(k == 0) | (np.abs(k) == n // 2)] = 0.0  # fftfreq puts -N/2 on full axes
        return s

    def _divergence_1d(self, k):
        return 1j * self._d0_1d(k)


class StaggeredOperators(_Operators):
    """The MAC operators on ``grid`` (``scheme = "staggered"``): v[i] at the faces m h + h/2 e_i,
    pressure, divergence at the nodes m h; vorticity at the edges (see :meth:`vorticity`)."""

    scheme = "staggered"
    staggered = True

    def _divergence_1d(self, k):
        # 1 - exp(-2 pi i k/N), with sin exactly 0 at k = 0 and N/2 so that the symbol obeys the
        # real FFT's symmetries exactly there (D(-k) = conj D(k) holds elsewhere by parity).
        n, h = self.grid.n, self.grid.h
        theta = 2 * np.pi * k / n
        s = np.sin(theta)
        s[(k == 0) | (np.abs(k) == n // 2)] = 0.0
        return ((1.0 - np.cos(theta)) + 1j * s) / h

    def gradient_symbols(self):
        """Per axis G_j = -conj(D_j) (G = -D^T: the MAC gradient is the divergence's adjoint)."""
        return [-np.conj(dj) for dj in self.divergence_symbols()]

    def divergence(self, v, out):
        """out <- sum_j (v_j[m] - v_j[m - e_j]) / h: the MAC divergence, at the nodes."""
        out[...] = sum(v[j] - np.roll(v[j], 1, j) for j in range(self.dim))
        out /= self.grid.h
        return out

    def gradient(self, p):
        """(G p)_j[m] = (p[m + e_j] - p[m]) / h at face j (a new vector array)."""
        return np.array([np.roll(p, -1, j) - p for j in range(self.dim)]) / self.grid.h

    def vorticity(self, v):
        """The MAC curl, on the cell edges: w_ij[m] = (v_j[m + e_i] - v_j[m] - v_i[m + e_j] + v_i[m])/h
        at m h + h/2 (e_i + e_j). 2D: the scalar w_01 at m h + h/2 (1, 1). 3D: the vector
        (w_12, w_20, w_01), component k at m h + h/2 (sum of e_i, i != k), i.e. on the edges
        parallel to x_k."""
        h = self.grid.h

        def w(i, j):
            return (np.roll(v[j], -1, i) - v[j] - np.roll(v[i], -1, j) + v[i]) / h
        if self.dim == 2:
            return w(0, 1)
        return np.array([w(1, 2), w(2, 0), w(0, 1)])


SCHEMES = {"collocated": CollocatedOperators, "staggered": StaggeredOperators}

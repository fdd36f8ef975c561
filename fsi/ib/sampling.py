"""Facet sampling: bridge points on the boundary facets that have outgrown the grid.

The markers of an FE solid are its boundary dofs. Where the boundary stretches (the seed's
displacement jump stretches four facets to ~1.5 h at n = 128), fluid passes between a facet's two
end markers and the enclosed area drifts. :class:`SampledMarkers` puts bridge points on every
facet longer than ``spacing`` -- the facet's own linear interpolation of its vertex markers,
Y = B X -- and works through them:

    U = A u(Y),    G = Aᵀ F  spread at Y,    A = M⁻¹ Bᵀ W,    M = Bᵀ W B,

with W the samples' quadrature weights (each sub-segment, or sub-triangle, gives its measure
in equal shares to its corners). U is the L2 projection of the fluid's velocity along the
boundary onto the facets' linear functions (M the boundary mass matrix of that quadrature),
so a velocity linear along the facets is carried exactly, and each nodal force is spread
along its facets as the traction it stands for. Σ_a F_a·U_a = Σ_q G_q·u(Y_q) = -Σ_x f·v h^d:
the power identity holds as before. The markers themselves are samples whose rows of B are
unit rows, so M couples only markers joined by a sampled facet: a marker none of whose facets
is sampled keeps U_a = u(X_a), G_a = F_a exactly, and with no long facet the bridge is the
plain :class:`~fsi.ib.Markers` (:func:`bridge` returns that very object).

Measured (collagen case I, staggered cbs54, 1 ms; README): the seed's area drift at n = 64 /
128 falls from 0.038 / 0.055% to 0.026 / 0.020% with ``ib.sample_spacing = 0.75`` (the
default), which samples only the four facets the jump stretches.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fsi.ib.markers import _Bridge, _check_array


def _lattice(nv: int, k: int):
    """Barycentric lattice of a simplex with nv = 2 or 3 vertices cut into k parts a side:
    (points (P, nv), corner weights (P,) summing to 1: each sub-simplex gives its share of the
    measure equally to its corners)."""
    if nv == 2:
        t = np.arange(k + 1) / k
        pts = np.column_stack([1 - t, t])
        w = np.full(k + 1, 1.0 / k)
        w[[0, -1]] = 0.5 / k
        return pts, w
    index = {}
    pts = []
    for i in range(k + 1):
        for j in range(k + 1 - i):
            index[i, j] = len(pts)
            pts.append((k - i - j, i, j))
    w = np.zeros(len(pts))
    share = 1.0 / (3 * k * k)
    for i in range(k):
        for j in range(k - i):
            for c in ((i, j), (i + 1, j), (i, j + 1)):  # upward sub-triangle
                w[index[c]] += share
            if i + j < k - 1:
                for c in ((i + 1, j), (i, j + 1), (i + 1, j + 1)):  # downward one
                    w[index[c]] += share
    return np.array(pts, dtype=float) / k, w


def facet_measures(P):
    """Length (segments) or area (triangles) of facets given their vertices P (F, nv, dim)."""
    if P.shape[1] == 2:
        return np.linalg.norm(P[:, 1] - P[:, 0], axis=1)
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    if P.shape[2] == 2:
        return 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)


def _longest_edge(P):
    nv = P.shape[1]
    return np.max([np.linalg.norm(P[:, (i + 1) % nv] - P[:, i], axis=1) for i in range(nv if nv > 2 else 1)],
                  axis=0)


class Sampling:
    """The samples of a boundary and the two maps through them (module docstring).

    ``B`` (Q, M) places the samples (rows 0..M-1: the markers themselves), ``W`` (Q,) are their
    quadrature weights (summing to the boundary's measure). ``average(u)`` is U = M⁻¹ Bᵀ W u
    (M = Bᵀ W B, factorised once, on the markers of long facets only: the others' rows are
    unit rows, and they get U_a = u_a exactly); ``distribute(F)`` is its transpose
    G = W B M⁻¹ F (G_a = F_a exactly where no facet of a is sampled).
    """

    def __init__(self, B, W, S):
        self.B, self.W, self.S = B, W, S
        self.M = B.shape[1]
        BS = B[:, S].tocsr()
        self._touch = np.flatnonzero(np.diff(BS.indptr))  # the samples on long facets (and their corners)
        self._BS = BS[self._touch]
        self._W_touch = W[self._touch]
        mass = (self._BS.T @ sp.diags(self._W_touch) @ self._BS).tocsc()
        self._lu = spla.splu(mass)

    def average(self, u):
        """U (M, dim) from the samples' values u (Q, dim)."""
        U = np.array(u[: self.M], dtype=float)
        U[self.S] = self._lu.solve(np.ascontiguousarray(self._BS.T @ (self._W_touch[:, None] * u[self._touch])))
        return U

    def distribute(self, F):
        """G (Q, dim): the samples' forces from the markers' F (M, dim); the transpose of average."""
        F = np.asarray(F, dtype=float)
        G = np.zeros((self.B.shape[0], F.shape[1]))
        G[: self.M] = F
        z = self._lu.solve(np.ascontiguousarray(F[self.S]))
        G[self._touch] = self._W_touch[:, None] * (self._BS @ z)
        return G


def sampling(X: np.ndarray, facets: np.ndarray, spacing: float):
    """The :class:`Sampling` of markers X (M, dim) whose boundary is ``facets`` (F, nv) of
    marker indices, every facet cut so that no sample gap exceeds ``spacing``; None when no
    facet needs it."""
    X = np.asarray(X, dtype=float)
    facets = np.asarray(facets, dtype=np.int64)
    M, nv = len(X), facets.shape[1]
    if not spacing > 0:
        raise ValueError(f"sample spacing must be positive, got {spacing!r}")
    P = X[facets]
    k = np.maximum(1, np.ceil(_longest_edge(P) / spacing - 1e-9)).astype(np.int64)
    if k.max() == 1:
        return None
    size = facet_measures(P)
    long = np.flatnonzero(k > 1)
    # Every facet gives each of its corners (markers) the lattice's corner share of its measure.
    corner = 0.5 / k if nv == 2 else 1.0 / (3.0 * k * k)
    W_nodes = np.zeros(M)
    np.add.at(W_nodes, facets.ravel(), np.repeat(corner * size, nv))
    if not np.all(W_nodes > 0):
        raise ValueError(f"{int(np.sum(W_nodes <= 0))} markers belong to no facet of positive measure")
    # The long facets' other lattice points: new samples, each a barycentric mix of its corners.
    bary, owner, W_in = [], [], []
    for kk in np.unique(k[long]):
        sel = long[k[long] == kk]
        pts, w = _lattice(nv, int(kk))
        inner = ~np.isclose(pts.max(axis=1), 1.0)
        bary.append(np.tile(pts[inner], (sel.size, 1)))
        owner.append(np.repeat(sel, int(inner.sum())))
        W_in.append((size[sel, None] * w[inner][None, :]).ravel())
    bary, owner, W_in = np.concatenate(bary), np.concatenate(owner), np.concatenate(W_in)
    n_in = len(W_in)
    corners = facets[owner]  # (n_in, nv)
    rows = np.concatenate([np.arange(M), np.repeat(M + np.arange(n_in), nv)])
    cols = np.concatenate([np.arange(M), corners.ravel()])
    B = sp.csr_matrix((np.concatenate([np.ones(M), bary.ravel()]), (rows, cols)), shape=(M + n_in, M))
    B.eliminate_zeros()  # a sample on a triangle's edge has no weight on the opposite corner
    W = np.concatenate([W_nodes, W_in])
    # Only the markers of long facets couple: M's block on them is factorised (sparse: a
    # facet couples its corners only), the others keep their own values.
    return Sampling(B, W, np.unique(facets[long]))


class SampledMarkers:
    """The bridge through facet samples (module docstring): ``interpolate`` and ``spread`` take
    and return marker arrays (M, dim), as :class:`~fsi.ib.Markers` does; ``inner`` is the plain
    bridge at the samples, ``sampling`` the :class:`Sampling`."""

    def __init__(self, inner, sampling: Sampling):
        self.inner, self.sampling = inner, sampling

    @property
    def M(self) -> int:
        return self.sampling.M

    @property
    def samples(self) -> np.ndarray:
        """The sample positions Y (Q, dim) (the first M are the markers)."""
        return self.inner.X

    def interpolate(self, v, out=None) -> np.ndarray:
        U = self.sampling.average(self.inner.interpolate(v))  # collective when distributed: out
        if out is None:                                        # is checked after it
            return U
        out = _Bridge._check_out("out", out, U.shape)
        out[...] = U
        return out

    def spread(self, F, out=None) -> np.ndarray:
        F = _check_array("forces F", F, (self.M, self.inner.X.shape[1]))
        return self.inner.spread(self.sampling.distribute(F), out=out)


def bridge(make, X, facets=None, spacing=None):
    """``make(X)`` (a plain bridge) when no facet of ``facets`` is longer than ``spacing`` (or
    either is None), else the :class:`SampledMarkers` through the samples."""
    if facets is None or spacing is None or not math.isfinite(spacing):
        return make(X)
    s = sampling(X, facets, spacing)
    if s is None:
        return make(X)
    return SampledMarkers(make(s.B @ X), s)

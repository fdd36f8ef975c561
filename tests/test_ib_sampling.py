"""Facet sampling (fsi.ib.sampling): bridge points on boundary facets longer than a spacing.

The identities the bridge must keep (power, total force, constants) are checked to round-off
through the samples, on segments (2D) and triangles (3D), both layouts; without a long facet
the bridge is the plain one, unchanged.
"""

import math

import numpy as np
import pytest

from fsi.fluid import PeriodicGrid
from fsi.ib import Markers
from fsi.ib.sampling import SampledMarkers, _lattice, bridge, sampling


def closed_curve(M, r=0.3, centre=(0.5, 0.5), stretch=None):
    """M points on a circle, facets (a, a+1); ``stretch`` opens a gap after marker 0 by moving
    markers 1..M//4 along the curve (a long facet, as the seed's jump makes)."""
    t = 2 * math.pi * np.arange(M) / M
    if stretch:
        t[1:] = t[1:] + stretch * (1 - np.arange(1, M) / M)
    X = np.column_stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t)])
    facets = np.column_stack([np.arange(M), (np.arange(M) + 1) % M])
    return X, facets


def sphere(r=0.3, centre=(0.5, 0.5, 0.5), refine=1):
    """An icosahedron (refined) projected on a sphere: vertices and triangles."""
    p = (1 + 5**0.5) / 2
    V = [(-1, p, 0), (1, p, 0), (-1, -p, 0), (1, -p, 0), (0, -1, p), (0, 1, p), (0, -1, -p), (0, 1, -p),
         (p, 0, -1), (p, 0, 1), (-p, 0, -1), (-p, 0, 1)]
    T = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
         (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    V = [np.array(v, float) / np.linalg.norm(v) for v in V]
    for _ in range(refine):
        mid, T2 = {}, []
        for a, b, c in T:
            m = []
            for i, j in ((a, b), (b, c), (c, a)):
                key = (min(i, j), max(i, j))
                if key not in mid:
                    v = V[i] + V[j]
                    mid[key] = len(V)
                    V.append(v / np.linalg.norm(v))
                m.append(mid[key])
            T2 += [(a, m[0], m[2]), (b, m[1], m[0]), (c, m[2], m[1]), (m[0], m[1], m[2])]
        T = T2
    return np.array(centre) + r * np.array(V), np.array(T)


@pytest.mark.parametrize("nv, k", [(2, 1), (2, 3), (2, 7), (3, 1), (3, 2), (3, 5)])
def test_lattice_is_a_quadrature_exact_for_linears(nv, k):
    pts, w = _lattice(nv, k)
    assert pts.shape == ((k + 1) if nv == 2 else (k + 1) * (k + 2) // 2, nv)
    assert np.allclose(pts.sum(axis=1), 1.0, atol=1e-15) and pts.min() >= 0
    assert abs(w.sum() - 1.0) < 1e-15
    # The mean of a linear function over the simplex is its value at the centroid.
    assert np.allclose(w @ pts, np.full(nv, 1.0 / nv), atol=1e-15)


def test_no_long_facet_is_the_plain_bridge():
    grid = PeriodicGrid(64, 1.0, 2)
    X, facets = closed_curve(400)  # spacing 0.3 * 2 pi / 400 = 0.3 h
    plain = []
    b = bridge(lambda Y: plain.append(Markers(grid, Y)) or plain[-1], X, facets, 0.5 * grid.h)
    assert b is plain[0] and sampling(X, facets, 0.5 * grid.h) is None
    assert bridge(lambda Y: "plain", X, None, 0.5 * grid.h) == "plain"


def check_bridge(grid, X, facets, spacing, kernel, layout):
    """The sampled bridge's identities, to round-off (both dimensions)."""
    b = bridge(lambda Y: Markers(grid, Y, kernel, layout), X, facets, spacing)
    assert isinstance(b, SampledMarkers) and b.M == len(X)
    s = sampling(X, facets, spacing)
    B, W = s.B, s.W
    Q = B.shape[0]
    assert np.allclose(B.sum(axis=1), 1.0, atol=1e-15)
    # Constants average to themselves; the unsampled markers keep their own values exactly.
    assert np.allclose(s.average(np.ones((Q, 1))), 1.0, rtol=0, atol=1e-14)
    u = np.random.default_rng(2).standard_normal((Q, grid.dim))
    rest = np.setdiff1d(np.arange(len(X)), s.S)
    assert np.array_equal(s.average(u)[rest], u[rest])
    F0 = np.random.default_rng(3).standard_normal((len(X), grid.dim))
    assert np.array_equal(s.distribute(F0)[rest], F0[rest])
    d = grid.dim
    rng = np.random.default_rng(1)
    v = rng.standard_normal(grid.vector_shape)
    F = rng.standard_normal((len(X), d))
    U, f = b.interpolate(v), b.spread(F)
    # Newton's third law through the samples: the power each side sees.
    power_structure, power_fluid = float(np.sum(F * U)), float(np.sum(f * v)) * grid.h**d
    assert abs(power_structure + power_fluid) <= 1e-13 * np.sum(np.abs(F * U))
    # The total force, and a uniform velocity carried exactly.
    total = f.reshape(d, -1).sum(axis=1) * grid.h**d
    assert np.allclose(total, -F.sum(axis=0), rtol=0, atol=1e-13 * np.abs(F).sum())
    c0 = np.linspace(0.3, -1.7, d)
    uniform = np.broadcast_to(c0.reshape((d,) + (1,) * d), grid.vector_shape).copy()
    assert np.allclose(b.interpolate(uniform), c0, rtol=0, atol=1e-14)
    # The boundary-mass-weighted velocity is the samples' quadrature of u: m.U = W.u(Y).
    m = B.T @ W
    u_samples = b.inner.interpolate(v)
    assert np.allclose(m @ U, W @ u_samples, rtol=1e-13, atol=1e-15)
    # An out array is filled as given, or refused as the plain bridge refuses it.
    out = np.empty((len(X), d))
    assert b.interpolate(v, out=out) is out and np.array_equal(out, U)
    for bad in (np.empty((len(X), d), np.float32), np.empty((1, len(X), d))):
        with pytest.raises(ValueError, match="out must be a C-contiguous float64 array"):
            b.interpolate(v, out=bad)
    return b, B, W


@pytest.mark.parametrize("layout, kernel", [("collocated", "peskin4"), ("staggered", "cbs54")])
def test_identities_through_samples_2d(layout, kernel):
    grid = PeriodicGrid(64, 1.0, 2)
    X, facets = closed_curve(200, stretch=0.6)  # one facet ~ 0.19, about 12 h
    spacing = 0.5 * grid.h
    b, B, W = check_bridge(grid, X, facets, spacing, kernel, layout)
    lengths = np.linalg.norm(X[facets[:, 1]] - X[facets[:, 0]], axis=1)
    assert abs(W.sum() - lengths.sum()) < 1e-13 * lengths.sum()
    # The long facet is cut, and no gap between its consecutive samples exceeds the spacing.
    a, c = facets[np.argmax(lengths)]
    Y = b.samples
    on = np.flatnonzero((B[:, a].toarray().ravel() > 0) & (B[:, c].toarray().ravel() > 0))
    assert on.size >= lengths.max() / spacing - 1
    s = np.sort(np.linalg.norm(Y[on] - X[a], axis=1))
    assert np.diff(np.concatenate([[0.0], s, [lengths.max()]])).max() <= spacing * (1 + 1e-12)


@pytest.mark.parametrize("layout, kernel", [("collocated", "peskin4"), ("staggered", "cbs43")])
def test_identities_through_samples_3d(layout, kernel):
    grid = PeriodicGrid(16, 1.0, 3)
    X, tri = sphere(refine=1)  # edges ~ 0.18 = 3 h
    b, B, W = check_bridge(grid, X, tri, 0.5 * grid.h, kernel, layout)
    e1, e2 = X[tri[:, 1]] - X[tri[:, 0]], X[tri[:, 2]] - X[tri[:, 0]]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum()
    assert abs(W.sum() - area) < 1e-13 * area
    # Every sample lies in the plane of its triangle's vertices (barycentric, weights >= 0).
    assert B.min() >= 0 and len(b.samples) > 10 * len(X)


def test_fe_solid_facets_and_the_seed_jump():
    """The FE solid's facets are its boundary's segments; the seed's jump stretches four of them
    past the default spacing at n = 128 (to about 1.5 h), and those alone are sampled."""
    from fsi.runner import build_structure
    from fsi.studies import collagen
    from fsi import config as cfg

    case = cfg.case_from_dict(cfg.apply_overrides(collagen.case_data(collagen.TABLE1[0]), ["fluid.n=128"]))
    structure, X = build_structure(case)
    facets, X0 = structure.facets, structure.reference_positions
    M = len(X0)
    assert facets.shape == (M, 2)  # a closed curve: as many segments as markers
    assert np.array_equal(np.bincount(facets.ravel(), minlength=M), np.full(M, 2))
    h = case.fluid.length / case.fluid.n
    length0 = np.linalg.norm(X0[facets[:, 1]] - X0[facets[:, 0]], axis=1)
    assert length0.max() < 0.75 * h  # the mesh's own spacing: h/2, nothing sampled
    length = np.linalg.norm(X[facets[:, 1]] - X[facets[:, 0]], axis=1)
    long = np.flatnonzero(length > case.ib.sample_spacing * h)
    assert long.size == 4 and 1.3 * h < length.max() < 1.7 * h, length.max() / h
    B = sampling(X, facets, case.ib.sample_spacing * h).B
    assert B.shape[0] - M == sum(int(np.ceil(length[f] / (0.75 * h))) - 1 for f in long)

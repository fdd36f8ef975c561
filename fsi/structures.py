"""Structures the coupled loop can carry: anything mapping marker positions to marker forces.

A structure has ``reference_positions`` (M, dim), ``forces(X)`` -> (M, dim): the nodal forces
the surroundings (the fluid) exert on the structure to hold it at X (so the fluid receives
their opposite), and ``energy()``: its stored energy at the last X. Two ship: the FE solid
(:class:`FESolid`, seed section 2.2) and a closed curve of springs (:class:`SpringMembrane`,
the classic IB membrane); theirs also tell what they enclose (``enclosing``: the boundary as
outward simplices of markers, for :func:`enclosed_measure`).
"""

from __future__ import annotations

import math

import numpy as np

from fsi.errors import ConfigError


class SpringMembrane:
    """A closed curve of M markers joined by zero-rest-length springs (Peskin's membrane).

    Energy E = K/2 sum_a |X_{a+1} - X_a|^2 / ds with ds the reference arc spacing 2 pi / M
    (in the curve parameter), so the force density is K X_ss. The reaction that holds the
    curve at X is dE/dX.
    """

    newton_iterations = 0

    def __init__(self, X0: np.ndarray, stiffness: float):
        X0 = np.array(X0, dtype=float)  # a copy: the reference stays as given
        if X0.ndim != 2 or X0.shape[0] < 3 or not np.all(np.isfinite(X0)):
            raise ValueError(f"X0 must be an (M >= 3, dim) array of finite positions, got shape {X0.shape}"
                             + ("" if X0.ndim != 2 or X0.shape[0] < 3 else " with non-finite entries"))
        if isinstance(stiffness, bool) or not isinstance(stiffness, (int, float, np.integer, np.floating)) or not (
                0 < stiffness < math.inf):
            raise ValueError(f"stiffness must be a positive finite number, got {stiffness!r}")
        self.reference_positions = X0
        self.stiffness = float(stiffness)
        self.ds = 2 * math.pi / len(X0)
        self._energy = self._compute_energy(X0)
        # The curve's segments, turned so that they enclose a positive area (none in 3D).
        a = np.arange(len(X0))
        segments = np.column_stack([a, np.roll(a, -1)])
        self.enclosing = (None if X0.shape[1] != 2 else
                          segments if enclosed_measure(X0, segments) >= 0 else segments[:, ::-1].copy())

    @classmethod
    def ellipse(cls, centre, semi_axes, markers, stiffness):
        """M = ``markers`` points evenly spaced in the parameter of the ellipse x = c + (a cos s, b sin s)."""
        if isinstance(markers, bool) or not isinstance(markers, (int, np.integer)) or markers < 3:
            raise ValueError(f"markers must be an integer >= 3, got {markers!r}")
        a = np.asarray(semi_axes, dtype=float) if np.ndim(semi_axes) == 1 else None
        if a is None or a.shape != (2,) or not np.all(a > 0) or np.ndim(centre) != 1 or len(centre) != 2:
            raise ValueError(f"an ellipse needs a centre (x, y) and two positive semi_axes, got centre {centre!r}, "
                             f"semi_axes {semi_axes!r}")
        s = np.arange(markers) * 2 * math.pi / markers
        X = np.column_stack([centre[0] + semi_axes[0] * np.cos(s), centre[1] + semi_axes[1] * np.sin(s)])
        return cls(X, stiffness)

    def _compute_energy(self, X):
        d = np.roll(X, -1, axis=0) - X
        return 0.5 * self.stiffness * float(np.sum(d * d)) / self.ds

    def forces(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.shape != self.reference_positions.shape:
            raise ValueError(f"X must have the markers' shape {self.reference_positions.shape}, got {X.shape}")
        self._energy = self._compute_energy(X)
        # dE/dX_a = K (2 X_a - X_{a+1} - X_{a-1}) / ds
        return self.stiffness * (2 * X - np.roll(X, -1, axis=0) - np.roll(X, 1, axis=0)) / self.ds

    def energy(self) -> float:
        return self._energy

    # Membranes hold no state beyond the marker positions.
    def state(self):
        return np.zeros(0)

    def set_state(self, arr):
        pass


class FESolid:
    """The quasistatic FE solid as a structure: markers are its boundary dofs."""

    def __init__(self, solid):
        self.solid = solid
        self.reference_positions = np.asarray(solid.boundary_points, dtype=float)
        self.facets = solid.boundary_facets  # the bridge samples the long ones (fsi.ib.sampling)
        self.enclosing = solid.enclosing_simplices  # what the boundary encloses (enclosed_measure)

    def forces(self, X: np.ndarray) -> np.ndarray:
        return self.solid.solve(X - self.reference_positions)

    def energy(self) -> float:
        return self.solid.strain_energy()

    @property
    def newton_iterations(self) -> int:
        return self.solid.newton_iterations

    def state(self):
        return self.solid.state()

    def set_state(self, arr):
        self.solid.set_state(arr)


def initial_displacement(X: np.ndarray, kind: str, centre, radius: float, compression: float) -> np.ndarray:
    """The pre-deformation of the boundary at reference points X (seed section 3).

    ``seed``: u = (0, lambda (X2 - c2)) with lambda = -compression where |X2 - c2|/r >= 1/sqrt 2
    and 0 elsewhere (the seed's definition: a jump at four points). ``ellipse``: lambda
    everywhere (an ellipse of semi-axes r, (1 - compression) r). ``uniform``: u = -compression
    (X - c), an exact steady state of the coupled problem. ``none``: zero. A function u(X) (a
    user's own, solid.initial = "file.py:name"): its value at X, checked.
    """
    X = np.asarray(X, dtype=float)
    if callable(kind):
        return _users_displacement(X, kind)
    c = np.asarray(centre, dtype=float)
    u = np.zeros_like(X)
    if kind == "none":
        return u
    if kind == "uniform":
        return -compression * (X - c)
    y = X[:, 1] - c[1]
    if kind == "ellipse":
        u[:, 1] = -compression * y
    elif kind == "seed":
        # The tolerance keeps nodes placed exactly at 45 degrees on the compressed side.
        band = np.abs(y) / radius >= 1 / math.sqrt(2) - 1e-12
        u[band, 1] = -compression * y[band]
    else:
        raise ValueError(f"initial = {kind!r}: one of seed, ellipse, uniform, none")
    return u


def _users_displacement(X, fn):
    where = f"solid.initial: {getattr(fn, '__name__', fn)}(X)"
    try:
        u = np.array(fn(X.copy()), dtype=float)
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # the user's own code: whatever it raised (sys.exit too), one line
        raise ConfigError(f"{where} failed: {type(e).__name__}: {e}") from None
    if u.shape != X.shape or not np.all(np.isfinite(u)):
        raise ConfigError(f"{where} must return finite displacements shaped as X, the {X.shape[0]} reference "
                          f"boundary points {X.shape}; got shape {u.shape}"
                          + ("" if u.shape != X.shape else " with non-finite values"))
    return u


def _cones(X, simplices):
    """The boundary's outward simplices with the points' mean as apex (it cancels; taken as the
    origin for round-off): their vertices P (F, d, d) about it and signed measures (F,)."""
    P = X[simplices] - X.mean(axis=0)
    if X.shape[1] == 2:
        return P, 0.5 * (P[:, 0, 0] * P[:, 1, 1] - P[:, 1, 0] * P[:, 0, 1])
    return P, np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])) / 6.0


def enclosed_measure(X: np.ndarray, simplices) -> float:
    """The area (2D) or volume (3D) inside the closed boundary ``simplices`` of points X: its
    segments (a, b), or triangles (a, b, c), each oriented with its normal outward, summing
    (a x b)/2, or a . (b x c)/6 (the divergence theorem for x/d). Exact for the polygon, or
    polyhedron, whatever its shape or place. NaN without simplices."""
    return math.nan if simplices is None else float(np.sum(_cones(X, simplices)[1]))


def shape_mode(X: np.ndarray, simplices) -> float:
    """The enclosed region's quadrupole in the x1-x2 plane, (J11 - J22) / (J11 + J22), J its
    second moments about its centroid: 0 for a circle (a sphere, a cylinder along x3),
    (a^2 - b^2)/(a^2 + b^2) for an ellipse (ellipsoid) of semi-axes a along x1 and b along x2,
    however the boundary's points are spaced (several bodies: their arrangement's too). A
    simplex with apex o has int x x^T = V/((d+1)(d+2)) (sum v v^T + (sum v)(sum v)^T) over its
    vertices v (o = 0 among them). NaN without simplices."""
    if simplices is None:
        return math.nan
    P, V = _cones(X, simplices)
    d = X.shape[1]
    S = P.sum(axis=1)
    volume, first = V.sum(), (V[:, None] * S).sum(axis=0) / (d + 1)
    second = np.einsum("f,fvi,fvj->ij", V, P, P) + np.einsum("f,fi,fj->ij", V, S, S)
    J = second / ((d + 1) * (d + 2)) - np.outer(first, first) / volume
    return float((J[0, 0] - J[1, 1]) / (J[0, 0] + J[1, 1]))

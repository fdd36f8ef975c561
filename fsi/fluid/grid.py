"""The periodic Cartesian grid: n nodes a side at x = i h, h = L/n, in 2D or 3D.

Arrays on the grid have shape ``(n,)*dim`` (scalars) or ``(dim,) + (n,)*dim`` (vectors),
axis j being direction x_j ("ij" indexing).
"""

from __future__ import annotations

import math

import numpy as np


def _check_finite_positive(name, value):
    if isinstance(value, bool) or not (isinstance(value, (int, float, np.integer, np.floating))
                                       and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")


class PeriodicGrid:
    """A periodic box [0, L)^dim with n nodes a side."""

    def __init__(self, n: int, length: float = 1.0, dim: int = 2):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 8 or n % 2:
            raise ValueError(f"n must be an even integer >= 8, got {n!r}")
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        _check_finite_positive("length", length)
        self.n = int(n)
        self.length = float(length)
        self.dim = int(dim)
        self.h = self.length / self.n
        self.shape = (self.n,) * self.dim

    @property
    def vector_shape(self):
        return (self.dim,) + self.shape

    def coordinates(self) -> np.ndarray:
        """Node coordinates, shape (dim, n, ..., n)."""
        x = np.arange(self.n) * self.h
        return np.array(np.meshgrid(*([x] * self.dim), indexing="ij"))

    def wrap(self, X: np.ndarray) -> np.ndarray:
        """Positions mapped into [0, L) (periodic images)."""
        return np.mod(X, self.length)

    def __repr__(self):
        return f"PeriodicGrid(n={self.n}, length={self.length}, dim={self.dim})"

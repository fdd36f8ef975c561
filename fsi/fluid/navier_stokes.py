"""The Lai-Peskin two-substep Navier-Stokes stepper on a periodic grid (seed section 2.3).

With A = 1 - (dt/2) nu L_h, nu = mu/rho, f the force density (the same in both substeps), N(v)
the scheme's skew-symmetric advection, G and D its gradient and divergence::

    substep 1 (backward Euler over dt/2):
        A v^{n+1/2} + (dt/2) G p~/rho = v^n + (dt/2) (f/rho - N(v^n)),        D v^{n+1/2} = 0
    substep 2 (Crank-Nicolson over dt):
        A v^{n+1} + dt G p/rho = (2 - A) v^n + dt (f/rho - N(v^{n+1/2})),       D v^{n+1} = 0

Every operator is diagonal in Fourier space, so each substep is: build the right-hand side in
physical space (stencils, one fused C pass, see ``operators`` and ``native``), one forward FFT,
a pointwise solve with A and the projection P (one C pass), one inverse FFT. Since A is scalar
per mode it commutes with P, and v = P A^{-1} rhs. P removes the component along conj(D(k));
where D(k) = 0 no pressure acts and P is the identity.

Two schemes (``scheme=``):

- ``"collocated"`` (default, the seed's): every component of v at the nodes x = m h; D = D0,
  G = D0, N = S_h. D0 vanishes at the mean and the Nyquist combinations: those modes get no
  pressure correction.
- ``"staggered"`` (MAC): the arrays keep the shape (dim, n, ..., n), but v[i][m] (and f[i][m])
  is component i at the face x = m h + h/2 e_i of the cell around node m; pressure and the MAC
  divergence live at the nodes. In 2D, around node m = (m0, m1)::

                          v[1][m]  at (m0, m1 + 1/2) h
        v[0][m - e0]  ----  p[m], (D.v)[m]  at (m0, m1) h  ----  v[0][m]  at (m0 + 1/2, m1) h
                          v[1][m - e1]  at (m0, m1 - 1/2) h

  D and G = -D^T are the MAC difference operators (symbols 2i sin(pi k/N)/h with the half-cell
  phases exp(-+ i pi k/N)): only k = 0 gets no pressure correction, so every other mode is
  projected exactly; L_h acts on each component's own grid; N is Morinishi et al.'s (1998)
  second-order skew-symmetric form; the vorticity lives on the cell edges (:meth:`vorticity`).
  ``ns.offsets`` (the same convention as ``fsi.ib.Markers(..., layout="staggered").offsets``:
  component i at (m + offsets[i]) h) and ``ns.velocity_coordinates()`` give the points; the
  force density f must be spread onto the same points.

Amplification. On a single divergence-free Fourier mode k whose advection vanishes (a shear
mode: component i varying along one x_j, j != i), with q = (dt/2) nu lambda(k) and lambda(k) =
-sum_j 4 sin^2(pi k_j/N)/h^2 the Laplacian's symbol (the same on every component's grid, since
a shift commutes with L_h) and P acting as the identity on the mode: v^{n+1/2} = v^n / (1 - q),
v^{n+1} = v^n (1 + q)/(1 - q), in both schemes.
"""

from __future__ import annotations

import cmath
import functools
import math

import numpy as np

from fsi.fluid import native
from fsi.fluid.fft import VectorFFT
from fsi.fluid.grid import PeriodicGrid
from fsi.fluid.operators import SCHEMES


class NonFiniteInput(ValueError):
    """The ValueError of a non-finite value in a step's input v or f (it names which): to a
    coupled run the sign that its forces overflowed."""


def _real_number(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return float(value)


def _positive(name, value):
    value = _real_number(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return value


def _non_negative(name, value):
    value = _real_number(name, value)
    if value < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return value


class _Stepper:
    """What both steppers (this serial one and fsi.fluid.distributed's) share: the checked
    physical parameters and the scheme's operators."""

    def __init__(self, grid: PeriodicGrid, density: float, viscosity: float, scheme: str):
        if not isinstance(grid, PeriodicGrid):
            raise ValueError(f"grid must be a PeriodicGrid, got {grid!r}")
        if not isinstance(scheme, str) or scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {tuple(SCHEMES)}, got {scheme!r}")
        self.grid = grid
        self.density = _positive("density", density)
        self.viscosity = _non_negative("viscosity", viscosity)
        self.nu = self.viscosity / self.density
        if not math.isfinite(self.nu):
            raise ValueError(f"viscosity / density must be finite, got {self.viscosity!r} / {self.density!r}")
        self.ops = SCHEMES[scheme](grid)
        self.scheme = self.ops.scheme

    def _energetics(self, sums):
        """energetics' four values from the kernel's sums (f.v, v.v, h^2 v.L_h v, max |v|^2)."""
        g = self.grid
        hd = g.h**g.dim
        return (float(sums[0]) * hd, 0.5 * self.density * float(sums[1]) * hd,
                -self.viscosity * float(sums[2]) * hd / g.h**2, math.sqrt(float(sums[3])))


class NavierStokes(_Stepper):
    """Incompressible Navier-Stokes, constant density and viscosity, periodic box.

    ``ns = NavierStokes(grid, density, viscosity, scheme="collocated", threads=1)``; then
    ``v_half, v_new = ns.step(v, f, dt)`` with ``v`` (velocity v^n) and ``f`` (force density
    f^{n+1/2}) real arrays of shape ``grid.vector_shape``; with ``scheme="staggered"`` v[i] and
    f[i] hold component i at its own faces (module docstring).

    Buffers: ``v_half`` and ``v_new`` are the stepper's own two output buffers, C-contiguous,
    the same objects every step and overwritten by the next call to :meth:`step` (copy what you
    keep). The inputs are only read, never written, and may be those buffers:
    ``v_half, v = ns.step(v, f, dt)`` is the intended loop. A step allocates no grid-sized array.
    Bad input raises ValueError naming the parameter and its value.

    ``scheme`` names the spatial discretisation (its operators are ``self.ops``); ``threads``
    goes to FFTW (keep 1 when cases run side by side); the stencil and solve passes are
    single-threaded C.
    """

    def __init__(self, grid: PeriodicGrid, density: float, viscosity: float, *, scheme: str = "collocated",
                 threads: int = 1, planner_effort: str = "FFTW_MEASURE"):
        super().__init__(grid, density, viscosity, scheme)
        self.threads = threads
        self._fft = VectorFFT(grid.vector_shape, threads=threads, planner_effort=planner_effort)
        self._sym = self.ops.symbol_table()

        # Work arrays, allocated once: the two outputs (each written by its own backward plan)
        # and private copies of v, f for inputs that cannot be read in place.
        self._v_half, self._v_new = self._fft.empty_physical(2)
        self._backward_half = self._fft.plan_backward(self._v_half, planner_effort)
        self._backward_new = self._fft.plan_backward(self._v_new, planner_effort)
        self._v_in, self._f_in = self._fft.empty_physical(2)
        # The C kernels bound to those buffers (built or loaded now, not in the first step):
        # a step passes only its inputs' addresses (see native.rhs, native.SpectralBox).
        lib = native.library()
        self._rhs = functools.partial(lib.fsi_rhs, grid.dim, grid.n, int(self.ops.staggered),
                                      self._fft.physical.ctypes.data, self._fft.row)
        n = grid.n
        self._box = native.spectral_box(self._sym, [slice(0, n)] * (grid.dim - 1) + [slice(0, n // 2 + 1)])
        self._solve = self._box.step_solver(self._fft.spectral, self.nu, 1.0 / self._fft.size)
        self._p_half = self._v_half.ctypes.data
        self._dc = self._fft.spectral[(slice(None),) + (0,) * grid.dim]  # each component's mean (times N^d)
        # Per input (v, f): the last array read in place, with what makes that safe (see _input).
        self._seen = [None, None]
        self._step_sums = functools.partial(lib.fsi_step_sums, grid.dim, grid.n)
        self._sums, self._sums_buf = np.empty(4), np.empty((grid.dim + 1) * grid.n)

    @property
    def fft(self):
        """The FFT backend (plans and buffers; a step does two forward and two backward)."""
        return self._fft

    @property
    def offsets(self) -> np.ndarray:
        """(dim, dim): v[i][m] lives at (m + offsets[i]) h (zero rows when collocated)."""
        return self.ops.offsets

    def velocity_coordinates(self) -> np.ndarray:
        """(dim, dim, n, ..., n): [i] are the coordinates of velocity component i's points."""
        return self.ops.velocity_coordinates()

    # -- the step ---------------------------------------------------------------------------
    def step(self, v, f, dt):
        """One Lai-Peskin step: returns (v^{n+1/2}, v^{n+1}), the stepper's reused buffers.

        Input checks that need a pass over the data (finiteness) are folded into the step: a
        non-finite input makes the mean of the first right-hand side non-finite, which the
        forward FFT gives for free; the step then raises before writing either output.
        """
        if type(dt) is not float or not 0.0 < dt < math.inf:  # the usual dt: two comparisons
            dt = _positive("dt", dt)
        v, pv = self._input(0, "v", v, self._v_in)
        f, pf = self._input(1, "f", f, self._f_in)
        fft, d, h = self._fft, self.grid.dim, self.grid.h
        q = 0.5 * dt * self.nu

        # Substep 1: rhs = v^n + dt/2 (f/rho - N(v^n)); N = c_adv/(4h) sum_j [...] (operators).
        self._rhs(pv, pv, pf, 1.0, 0.0, 0.5 * dt / self.density, -0.125 * dt / h)
        fft.forward()
        if not all(map(cmath.isfinite, self._dc.tolist())):  # (numpy's isfinite: 5x the time)
            self._raise_non_finite(v, f)
        self._solve(dt)
        self._backward_half()

        # Substep 2: rhs = (1 + dt/2 nu L_h) v^n + dt (f/rho - N(v^{n+1/2})),
        # with L_h v = (neighbour sum - 2 dim v) / h^2.
        c = q / h**2
        self._rhs(pv, self._p_half, pf, 1.0 - 2 * d * c, c, dt / self.density, -0.25 * dt / h)
        fft.forward()
        self._solve(dt)
        self._backward_new()
        return self._v_half, self._v_new

    def _input(self, slot, name, x, private):
        """(array, address) of input x as the step reads it (_readable). A loop passes the same
        arrays every step: the last one read in place is remembered (and held, so its memory
        stays put), and is then known by a few attribute checks instead of _readable's numpy
        calls, which, run on caches the step's passes flushed, took 3% of a 2D n = 256 step."""
        seen = self._seen[slot]
        if (seen is not None and x is seen[0] and (x.shape, x.strides) == seen[1] and x.dtype is seen[2]
                and x.ctypes.data == seen[3]):  # the same memory too (resize(refcheck=False) moves it)
            return x, seen[3]
        y = self._readable(name, x, private)
        address = y.ctypes.data
        if y is not private:
            self._seen[slot] = (y, (y.shape, y.strides), y.dtype, address)
        return y, address

    def _readable(self, name, x, private):
        """x as the step can read it: C-contiguous float64, and not a buffer written before its
        last read (v_half, written in substep 1, or the FFT's input); else copied to private."""
        x = self._field(name, x, finite=False)
        if (x.dtype != np.float64 or not x.flags.c_contiguous or np.may_share_memory(x, self._v_half)
                or np.may_share_memory(x, self._fft.physical)):
            np.copyto(private, x)
            return private
        return x

    def _raise_non_finite(self, v, f):
        # The mean of each rhs component (the k = 0 coefficient) sums every value of v and f.
        self._field("v", v)
        self._field("f", f)
        raise NonFiniteInput(f"v and f are finite, but their sums overflow (max |v| = {np.max(np.abs(v)):.3e}, "
                             f"max |f| = {np.max(np.abs(f)):.3e})")

    # -- diagnostics (allocate freely: not in the time loop's hot path) ----------------------
    def project(self, v):
        """The divergence-free part P v of v (the scheme's D; a new array)."""
        v = self._field("v", v)
        np.copyto(self._fft.physical, v)
        self._fft.forward()
        self._box.solve(self._fft.spectral, self._box.factors(0.0, 1.0 / self._fft.size))
        return np.array(self._fft.backward(self._fft.empty_physical()))

    def kinetic_energy(self, v):
        """rho/2 sum_x |v|^2 h^d (each component summed over its own points)."""
        v = self._field("v", v)
        return 0.5 * self.density * float(np.vdot(v, v)) * self.grid.h**self.grid.dim

    def energetics(self, v, f):
        """(power, kinetic energy, dissipation rate, max speed) of a velocity v and a force
        density f in one C pass: sum_x f . v h^d (the rate of work of f on v), rho/2 sum_x |v|^2
        h^d, -mu sum_x v . L_h v h^d (as :meth:`kinetic_energy`, :meth:`dissipation_rate`, to
        round-off: another summation order) and max_x |v|. The coupled loop's per-step sums:
        at 2D n = 256 0.17 ms against 0.64 for the four numpy ones."""
        v = np.ascontiguousarray(self._field("v", v, finite=False), dtype=np.float64)
        f = np.ascontiguousarray(self._field("f", f, finite=False), dtype=np.float64)
        out = self._sums
        self._step_sums(v.ctypes.data, f.ctypes.data, out.ctypes.data, self._sums_buf.ctypes.data)
        return self._energetics(out)

    def dissipation_rate(self, v):
        """-mu sum_x v . L_h v h^d (>= 0): the scheme's viscous power (L_h per component).

        Over a step the Crank-Nicolson substep dissipates exactly
        dt * dissipation_rate((v^n + v^{n+1}) / 2) of kinetic energy.
        """
        v = np.ascontiguousarray(self._field("v", v), dtype=np.float64)
        lap = self.ops.laplacian(v)
        return -self.viscosity * float(np.vdot(v, lap)) * self.grid.h**self.grid.dim

    def divergence(self, v):
        """The scheme's divergence of v at the nodes: D0 (collocated) or MAC (a new array)."""
        v = np.ascontiguousarray(self._field("v", v), dtype=np.float64)
        return self.ops.divergence(v, np.empty(self.grid.shape))

    def vorticity(self, v):
        """The scheme's curl: 2D a scalar, 3D a vector (new arrays). Collocated: the D0 curl at
        the nodes. Staggered: the MAC curl on the cell edges, component k (3D) at
        m h + h/2 (sum of e_i, i != k); in 2D at m h + h/2 (1, 1)."""
        return self.ops.vorticity(np.ascontiguousarray(self._field("v", v), dtype=np.float64))

    def advection(self, v):
        """The scheme's advection N(v) (S_h(v) v when collocated; a new array)."""
        v = np.ascontiguousarray(self._field("v", v), dtype=np.float64)
        return self.ops.advection(v)

    # -- validation ---------------------------------------------------------------------------
    def _field(self, name, x, finite=True):
        x = np.asarray(x)
        shape = self.grid.vector_shape
        if x.shape != shape:
            raise ValueError(f"{name} must have shape {shape} (grid.vector_shape), got shape {x.shape}")
        if x.dtype.kind not in "fiu":
            raise ValueError(f"{name} must be a real array, got dtype {x.dtype}")
        if finite:  # step() defers this pass to a free check on the FFT (see there)
            bad = ~np.isfinite(x)
            if bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                raise NonFiniteInput(f"{name} must be finite, got {int(bad.sum())} non-finite values "
                                     f"(first {name}[{idx}] = {x[idx]!r})")
        return x

    def __repr__(self):
        return (f"NavierStokes({self.grid!r}, density={self.density!r}, viscosity={self.viscosity!r}, "
                f"scheme={self.scheme!r})")

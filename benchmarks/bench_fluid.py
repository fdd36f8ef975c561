"""Milliseconds per Navier-Stokes step: fsi against numpy.fft, and against the FFT floor.

    python benchmarks/bench_fluid.py [--quick] [--threads T]

Columns (best of several repeats, the cases' repeats interleaved so that a change in the
machine's load hits every column alike; single-threaded FFTW unless --threads):

- ``fsi``: ``NavierStokes.step`` (collocated). Its explicit terms are stencils in physical space
  (the same discrete operators as the D0 symbols), one fused C pass per substep, and the
  Fourier-space solve is one C pass, so a step needs only 2 forward + 2 inverse batched vector
  transforms.
- ``floor``: those 4 transforms alone, run as the step runs them (its own plans and buffers,
  forward, backward into v_half, forward, backward into v_new); ``x floor`` = fsi / floor.
  ``floor iso`` times each transform alone, repeated on the same buffers (warmer caches: lower
  once the arrays outgrow the L2 cache), ``x iso`` = fsi / floor iso.
- ``stag``: the same step with ``scheme="staggered"`` (MAC); ``x coll`` = stag / fsi.
- ``np same``: fsi's algorithm with numpy.fft (stencils + numpy's rfftn/irfftn).
- ``np spec``: the step written the obvious pseudo-spectral way with numpy.fft: derivatives by
  the D0 symbols, products in physical space, using the fewest transforms that form allows
  (2D: 24 scalar transforms, 3D: 45).
- ``spec floor``: those pseudo-spectral transforms alone, timed with fsi's pyfftw plans.

Each numpy version is checked against fsi's step to 1e-10 before it is timed. Expect noise:
the machine may be shared.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fsi.fluid import NavierStokes, PeriodicGrid
from fsi.fluid.fft import empty_block
from fsi.fluid.operators import CollocatedOperators


class NumpySpectral:
    """The Lai-Peskin step, pseudo-spectral with numpy.fft (allocating freely, as one would)."""

    def __init__(self, grid, density, viscosity):
        self.grid, self.rho, self.nu = grid, density, viscosity / density
        ops = CollocatedOperators(grid)
        self.s = [np.broadcast_to(sj, ops.laplacian_symbol().shape) for sj in ops.d0_symbols()]
        self.lam = ops.laplacian_symbol()
        s2 = sum(sj**2 for sj in self.s)
        self.inv_s2 = np.where(s2 > 0, 1 / np.where(s2 > 0, s2, 1), 0)

    def fwd(self, u):
        return np.fft.rfftn(u, axes=tuple(range(u.ndim - self.grid.dim, u.ndim)))

    def bwd(self, u_hat):
        axes = tuple(range(u_hat.ndim - self.grid.dim, u_hat.ndim))
        return np.fft.irfftn(u_hat, s=self.grid.shape, axes=axes)

    def advection(self, w, w_hat):
        d = self.grid.dim
        grads = self.bwd(np.array([[1j * self.s[j] * w_hat[i] for j in range(d)] for i in range(d)]))
        pairs = [(i, j) for i in range(d) for j in range(i, d)]
        prod_hat = self.fwd(np.array([w[i] * w[j] for i, j in pairs]))
        P = {p: prod_hat[k] for k, p in enumerate(pairs)}
        conv = np.array([sum(w[j] * grads[i, j] for j in range(d)) for i in range(d)])
        div_hat = np.array([sum(1j * self.s[j] * P[tuple(sorted((i, j)))] for j in range(d)) for i in range(d)])
        return conv, div_hat  # S = conv/2 + bwd(div_hat)/2

    def solve(self, r_hat, dt):
        u = r_hat / (1 - 0.5 * dt * self.nu * self.lam)
        div = sum(sj * uj for sj, uj in zip(self.s, u))
        return u - np.array(self.s) * (div * self.inv_s2)

    def step(self, v, f, dt):
        v_hat = self.fwd(v)
        conv, div_hat = self.advection(v, v_hat)
        r_hat = self.fwd(v + 0.5 * dt * (f / self.rho - 0.5 * conv)) - 0.25 * dt * div_hat
        vh_hat = self.solve(r_hat, dt)
        v_half = self.bwd(vh_hat)
        conv, div_hat = self.advection(v_half, vh_hat)
        r_hat = ((1 + 0.5 * dt * self.nu * self.lam) * v_hat + self.fwd(dt * (f / self.rho - 0.5 * conv))
                 - 0.5 * dt * div_hat)
        return v_half, self.bwd(self.solve(r_hat, dt))


class NumpySame:
    """fsi's own algorithm (stencil right-hand sides, two transforms a substep), numpy.fft."""

    def __init__(self, ns):
        self.ns, self.ops, self.grid = ns, ns.ops, ns.grid
        self.lam = ns.ops.laplacian_symbol()
        self.s = ns.ops.d0_symbols()
        s2 = sum(sj**2 for sj in self.s)
        self.inv_s2 = np.where(s2 > 0, 1 / np.where(s2 > 0, s2, 1), 0)
        self.axes = tuple(range(1, ns.grid.dim + 1))

    def substep(self, rhs, dt):
        u = np.fft.rfftn(rhs, axes=self.axes) / (1 - 0.5 * dt * self.ns.nu * self.lam)
        div = sum(sj * uj for sj, uj in zip(self.s, u))
        u = np.array([uj - sj * div * self.inv_s2 for sj, uj in zip(self.s, u)])
        return np.fft.irfftn(u, s=self.grid.shape, axes=self.axes)

    def step(self, v, f, dt):
        ops, ns = self.ops, self.ns
        v_half = self.substep(v + ops.advection(v, -0.5 * dt) + 0.5 * dt / ns.density * f, dt)
        adv = ops.advection(v_half, -dt)
        lap = ops.laplacian(v)
        return v_half, self.substep(v + 0.5 * dt * ns.nu * lap + adv + dt / ns.density * f, dt)


def best_ms(fns, budget=0.6, repeats=5):
    """Best of ``repeats`` timings of each callable in ``fns`` (a dict; each timing as many calls
    as fit budget/repeats seconds), in ms. The repeats are interleaved: fn a, fn b, ..., a, b..."""
    calls = {}
    for name, fn in fns.items():
        fn()
        t0 = time.perf_counter()
        fn()
        calls[name] = max(1, int(budget / repeats / max(time.perf_counter() - t0, 1e-9)))
    best = dict.fromkeys(fns, np.inf)
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(calls[name]):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls[name])
    return {name: 1e3 * t for name, t in best.items()}


def case(dim, n, threads):
    grid = PeriodicGrid(n, 1.0, dim)
    ns = NavierStokes(grid, 1.0166, 0.009309, threads=threads)  # case III of the seed, CGS
    stag = NavierStokes(grid, 1.0166, 0.009309, scheme="staggered", threads=threads)
    rng = np.random.default_rng(0)
    # The inputs live where fsi's own loop keeps them (huge-page blocks: the stepper's output,
    # the coupling's force density), so that the step is timed as a run uses it.
    v, v_stag, f = empty_block([grid.vector_shape] * 3)
    v[...] = ns.project(rng.standard_normal(grid.vector_shape))
    v_stag[...] = stag.project(v)
    f[...] = rng.standard_normal(grid.vector_shape)
    dt = 0.25 * grid.h
    ref = [r.copy() for r in ns.step(v, f, dt)]
    numpy_spec, numpy_same = NumpySpectral(grid, ns.density, ns.viscosity), NumpySame(ns)
    for other in (numpy_spec, numpy_same):
        for a, b in zip(other.step(v, f, dt), ref):
            assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max(), type(other).__name__

    fft = ns.fft
    # Batched vector transforms the pseudo-spectral form needs (see NumpySpectral): forward
    # d (v^n) + 2 (d(d+1)/2 products + d right-hand side), inverse 2 (d^2 gradients + d).
    spec_fwd = (dim + 2 * (dim * (dim + 1) // 2 + dim)) / dim
    spec_bwd = 2 * (dim * dim + dim) / dim
    out = fft.empty_physical()

    def floor():  # the step's own four transforms, in its order, on its own buffers
        fft.forward()
        ns._backward_half()
        fft.forward()
        ns._backward_new()

    t = best_ms({
        "fsi": lambda: ns.step(v, f, dt),
        "stag": lambda: stag.step(v_stag, f, dt),
        "floor": floor,
        "fwd": fft.forward,
        "bwd": lambda: fft.backward(out),
    })
    t.update(best_ms({
        "np same": lambda: numpy_same.step(v, f, dt),
        "np spec": lambda: numpy_spec.step(v, f, dt),
    }, budget=1.0, repeats=3))
    t["floor iso"] = 2 * t["fwd"] + 2 * t["bwd"]
    t["spec floor"] = spec_fwd * t["fwd"] + spec_bwd * t["bwd"]
    return t


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small grids only")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    cases = [(2, 64), (2, 128)] + ([] if args.quick else [(2, 256), (2, 512), (3, 32), (3, 64), (3, 96)])
    if args.quick:
        cases.append((3, 32))
    cols = [("fsi", 7), ("floor", 7), ("x floor", 7), ("floor iso", 9), ("x iso", 6), ("stag", 7),
            ("x coll", 6), ("np same", 8), ("np spec", 8), ("spec floor", 10), ("vs same", 7), ("vs spec", 7)]
    print(f"ms per step, FFTW threads = {args.threads} (a shared machine: expect 10% noise)")
    print(f"{'case':>7} " + " ".join(f"{name:>{w}}" for name, w in cols))
    for dim, n in cases:
        r = case(dim, n, args.threads)
        r["x floor"], r["x iso"] = r["fsi"] / r["floor"], r["fsi"] / r["floor iso"]
        r["x coll"] = r["stag"] / r["fsi"]
        r["vs same"], r["vs spec"] = r["np same"] / r["fsi"], r["np spec"] / r["fsi"]
        cells = []
        for name, w in cols:
            cells.append(f"{r[name]:{w - 1}.1f}x" if name.startswith("vs") else f"{r[name]:{w}.2f}")
        print(f"{f'{dim}D {n}':>7} " + " ".join(cells), flush=True)


if __name__ == "__main__":
    main()

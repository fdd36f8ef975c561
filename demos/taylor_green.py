# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: light
# ---

# # The Taylor-Green vortex: the fluid solver alone
#
# This demo runs `fsi`'s periodic Navier-Stokes stepper (seed section 2.3) on a flow whose
# exact solution is known, and reports the error and its order of convergence.
#
# Run it as `python demos/taylor_green.py` (n = 32 to 256, both schemes: a few seconds), or with
# `FSI_DEMO_QUICK=1` (or the argument `--quick`) for n = 16, 32 and a shorter time. It writes
# no files.
#
# ## The problem
#
# Incompressible Navier-Stokes in the periodic box $[0, 2\pi)^2$ with constant density
# $\rho$ and viscosity $\mu$ ($\nu = \mu/\rho$):
#
# $$\rho(\partial_t v + v\cdot\nabla v) + \nabla p = \mu \Delta v + f, \qquad \nabla\cdot v = 0.$$
#
# With $f = 0$ the Taylor-Green vortex
#
# $$v(x, y, t) = e^{-2\nu t}\,(\sin x \cos y,\; -\cos x \sin y), \qquad
#   p = \tfrac{\rho}{4} e^{-4\nu t} (\cos 2x + \cos 2y)$$
#
# is an exact solution: its advection $v\cdot\nabla v$ is a gradient, balanced by the pressure,
# and each component is an eigenfunction of the Laplacian with eigenvalue $-2$.
#
# ## The discretisation
#
# On the $n \times n$ grid ($h = 2\pi/n$) the seed replaces $\nabla$ by the central difference
# $D^0$, $\Delta$ by the five-point $L_h$ and the advection by the skew-symmetric
# $S_h(v)v_i = \tfrac12 v_j D^0_j v_i + \tfrac12 D^0_j(v_i v_j)$, which conserves kinetic
# energy. In time, Lai and Peskin's two substeps: backward Euler over $\Delta t/2$ with
# $S_h(v^n)v^n$, then Crank-Nicolson over $\Delta t$ with $S_h(v^{n+1/2})v^{n+1/2}$, each
# projected onto $D^0$-divergence-free fields. All of these are diagonal in Fourier space.
# Both space and time are second order, so with $\Delta t \propto h$ the error at a fixed time
# should fall by four for each halving of $h$.
#
# The demo runs the seed's collocated scheme and the staggered (MAC) one side by side. On the
# MAC grid component $i$ of the velocity lives on the cell faces $x + \tfrac h2 e_i$, the
# divergence and the pressure at the nodes; the divergence is the compact
# $\sum_i (v_i(x + \tfrac h2 e_i) - v_i(x - \tfrac h2 e_i))/h$, so every mode but the mean is
# projected (the collocated $D^0$ cannot see the checkerboards), and the advection is the
# energy-conserving skew-symmetric form of Morinishi et al. (1998). Each component of the exact
# solution is sampled at its own points (`ns.velocity_coordinates()`).

# +
import os
import sys
import time

import numpy as np
from mpi4py import MPI

from fsi.fluid import NavierStokes, PeriodicGrid
# -

# ## Parameters
#
# Water-like values in CGS units would make the vortex barely decay on this time scale; the
# demo picks $\rho = 1$, $\mu = 0.05$ so both the decay and the advection matter.

quick = os.environ.get("FSI_DEMO_QUICK", "") not in ("", "0") or "--quick" in sys.argv[1:]
density, viscosity = 1.0, 0.05
T = 0.5 if quick else 2.0  # final time
cfl = 0.5  # dt = cfl * h, so dt shrinks with h
sizes = (16, 32) if quick else (32, 64, 128, 256)


# ## The exact solution

def taylor_green(ns, t):
    (x0, y0), (x1, y1) = ns.velocity_coordinates()  # component i at its own points
    return np.exp(-2 * ns.nu * t) * np.array([np.sin(x0) * np.cos(y0), -np.cos(x1) * np.sin(y1)])


# ## The time loop
#
# `ns.step` returns its own two buffers (the half step and the new velocity); the loop feeds the
# new velocity straight back in, which the stepper allows. The force density is zero here; in
# the coupled solver it is the immersed boundary's spread force.

def run(n, scheme):
    grid = PeriodicGrid(n, 2 * np.pi, 2)
    ns = NavierStokes(grid, density, viscosity, scheme=scheme)
    steps = int(round(T / (cfl * grid.h)))
    dt = T / steps
    v = taylor_green(ns, 0.0)
    f = np.zeros(grid.vector_shape)
    start = time.perf_counter()
    for _ in range(steps):
        v_half, v = ns.step(v, f, dt)
    elapsed = time.perf_counter() - start
    error = np.abs(v - taylor_green(ns, T)).max()
    divergence = np.abs(ns.divergence(v)).max()
    return grid.h, error, divergence, steps, elapsed


# ## Convergence
#
# The order between two runs is $\log(E_2/E_1)/\log(h_2/h_1)$; it should be close to 2 for
# both schemes, and the divergence (each scheme's own) at round-off.

# The fluid alone runs serially here: under mpirun rank 0 runs it, the other ranks wait.
if MPI.COMM_WORLD.rank == 0:
    print(f"Taylor-Green vortex, T = {T}, dt = {cfl} h, rho = {density}, mu = {viscosity}")
    print(f"{'scheme':>10} {'n':>5} {'steps':>6} {'max error':>12} {'order':>6} {'max |D.v|':>10} {'ms/step':>8}")
    for scheme in ("collocated", "staggered"):
        results = [run(n, scheme) for n in sizes]
        for k, (n, (h, err, div, steps, elapsed)) in enumerate(zip(sizes, results)):
            order = "" if k == 0 else f"{np.log(err / results[k - 1][1]) / np.log(h / results[k - 1][0]):6.2f}"
            print(f"{scheme:>10} {n:5d} {steps:6d} {err:12.3e} {order:>6} {div:10.1e} {1e3 * elapsed / steps:8.2f}")

"""Cost of one coupled step, split into fluid, bridge and solid, next to one residual
assembly of the solid's mesh; and the spring-membrane ellipse step at n = 256, 600 markers.

Both schemes: the seed's collocated one with Peskin's 4-point kernel, and the staggered (MAC)
one with the composite B-spline kernels (issue 6: a staggered step should cost no more than
1.5x a collocated one).

Last, the whole collagen study's wall time: `fsi study collagen` run as a user runs it, in a
temporary folder (--study quick for its --quick form, none to skip it).

Run: python benchmarks/bench_coupled.py [--steps K] [--warmup W] [--graded] [--schemes collocated:peskin4,staggered:cbs54]
     [--study full|quick|none]
"""

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time

from fsi import config as cfg
from fsi.coupling import CoupledSolver
from fsi.errors import SolidSolveError
from fsi.fluid import NavierStokes, PeriodicGrid
from fsi.runner import build_structure, time_step
from fsi.studies import collagen


class _Timed:
    """Forwards one method of an object, adding its wall time to a running total."""

    def __init__(self, obj, method):
        self._obj, self._method, self.seconds = obj, getattr(obj, method), 0.0
        self._name = method

    def __getattr__(self, name):
        if name != self._name:
            return getattr(self._obj, name)

        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return self._method(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0
        return call


def timed_steps(case, steps, warmup=0):
    """Run `warmup` untimed steps, then `steps` steps of the real loop (fsi.coupling.CoupledSolver),
    timing the fluid's step and the structure's solve; the bridge is the rest of the step
    (markers, interpolation, spreading, and the step report's power sums)."""
    fl = case.fluid
    grid = PeriodicGrid(fl.n, fl.length, fl.dim)
    structure, X = build_structure(case)
    fluid = _Timed(NavierStokes(grid, fl.density, fl.viscosity, scheme=fl.scheme), "step")
    solid = _Timed(structure, "forces")
    solver = CoupledSolver(fluid, solid, case.ib.kernel, X0=X)
    dt = time_step(case)
    structure.forces(X)
    for _ in range(warmup):
        solver.step(dt)
    fluid.seconds = solid.seconds = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        solver.step(dt)
    total = time.perf_counter() - t0
    t = {"fluid": fluid.seconds, "bridge": total - fluid.seconds - solid.seconds, "solid": solid.seconds}
    return {k: 1e3 * x / steps for k, x in t.items()}, structure


def row(n, scheme, kernel, args, reference):
    """One table row: case I at n on the scheme with the kernel; returns the step's total (ms)."""
    over = [f"fluid.n={n}", f"fluid.scheme={scheme}", f"ib.kernel={kernel}"]
    over += [f"solid.interior_spacing={args.graded}"] if args.graded else []
    case = collagen.cases(overrides=over)[0]
    try:
        t, structure = timed_steps(case, args.steps, args.warmup)
    except SolidSolveError:  # n = 256: the seed's initial equilibrium does not exist on the h/2 mesh
        case = collagen.cases(overrides=over + ["solid.initial=ellipse"])[0]
        t, structure = timed_steps(case, args.steps, args.warmup)
        kernel += "*"
    solid = structure.solid
    reps = 10
    a = time.perf_counter()
    for _ in range(reps):
        solid.assemble_residual()
    asm = 1e3 * (time.perf_counter() - a) / reps
    total = sum(t.values())
    ratio = f"{total / reference:>8.2f}x" if reference else f"{'-':>9}"
    print(f"{scheme:>11}{kernel:>9}{n:>5}{len(structure.reference_positions):>9}{solid.num_dofs:>9}"
          f"{t['fluid']:>9.2f}{t['bridge']:>9.2f}{t['solid']:>9.2f}{total:>9.2f}{asm:>10.2f}"
          f"{t['solid'] / asm:>11.2f}{ratio}", flush=True)
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=0,
                    help="untimed steps first (the first ~30 are the release's transient, the solid's dearest)")
    ap.add_argument("--graded", type=float, default=0.0, help="interior spacing / h (0: uniform mesh)")
    ap.add_argument("--schemes", default="collocated:peskin4,staggered:cbs43,staggered:cbs54",
                    help="comma-separated scheme:kernel pairs")
    ap.add_argument("--sizes", default="64,128,256", help="comma-separated grid sizes n")
    ap.add_argument("--study", choices=("full", "quick", "none"), default="full",
                    help="time the whole collagen study on its defaults (full), its --quick form, or not")
    args = ap.parse_args()
    schemes = [tuple(x.split(":")) for x in args.schemes.split(",")]
    print(f"collagen case I (seed initial state), P1, boundary spacing h/2, interior spacing "
          f"{args.graded or 'uniform'} h; ms per step over {args.steps} steps after {args.warmup}")
    print(f"{'scheme':>11}{'kernel':>9}{'n':>5}{'markers':>9}{'dofs':>9}{'fluid':>9}{'bridge':>9}{'solid':>9}"
          f"{'total':>9}{'assembly':>10}{'solid/asm':>11}{'vs coll.':>9}")
    for n in (int(x) for x in args.sizes.split(",")):
        reference = None
        for scheme, kernel in schemes:
            total = row(n, scheme, kernel, args, reference)
            reference = reference or (total if scheme == "collocated" else None)
    print("(* the ellipse variant: the seed's initial equilibrium does not exist at n = 256)")
    # The classic membrane at n = 256 with 600 markers.
    spacing = math.pi * (7 / 20 + 5 / 28) * 256 / 600
    case = cfg.case_from_dict({"fluid": {"n": 256, "viscosity": 0.01},
                               "solid": {"kind": "membrane", "spacing": spacing}})
    t, s = timed_steps(case, 5 * args.steps)
    print(f"\nspring-membrane ellipse, n = 256, {len(s.reference_positions)} markers: "
          f"{sum(t.values()):.2f} ms per step (fluid {t['fluid']:.2f}, bridge {t['bridge']:.2f}, "
          f"springs {t['solid']:.2f}); target <= 5 ms")
    if args.study != "none":
        study(args.study == "quick")


def study(quick):
    """The whole study's wall time, `fsi study collagen` as a user runs it (its own summary table
    after it: each case's wall time, and what it computed)."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "fsi", "study", "collagen", "-o", os.path.join(out, "collagen")]
        cmd += ["--quick"] if quick else []
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd[2:])} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    print(f"\nfsi study collagen{' --quick' if quick else ''} (its defaults, {os.cpu_count()} cores): "
          f"{wall:.1f} s wall; its summary:")
    lines = done.stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("case ") and "wall" in line)
    print("\n".join(line for line in lines[head:] if not line.startswith("figures:")))


if __name__ == "__main__":
    main()

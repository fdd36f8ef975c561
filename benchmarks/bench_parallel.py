"""Time per Navier-Stokes step of the distributed fluid on 1 and 2 ranks, and its efficiency.

    python benchmarks/bench_parallel.py [--quick] [--ranks 1,2] [--steps 5] [--repeats 3]

Runs ``mpirun -n P`` of itself for each P and case (3D n = 128, 2D n = 512, both schemes) and
prints one table. Columns (milliseconds per step, best of the repeats, each repeat the slowest
rank's time over ``--steps`` steps between barriers):

- ``serial``: today's ``NavierStokes.step`` (pyfftw, batched transforms), one process;
- ``dist``: ``DistributedNavierStokes.step`` on P ranks (mpi4py-fft slabs, ghost rows);
- ``fft``: the 4 d scalar mpi4py-fft transforms of one distributed step alone;
- ``eff``: T_dist(1) / (P T_dist(P)), the parallel efficiency; ``vs serial``: T_serial / T_dist(P).

FFTW single-threaded everywhere; each stepper plans as runs do (``--planner`` overrides). The
machine has 2 cores and may be shared: efficiencies on 2 ranks are an upper bound on what the
noise lets one see, compare rows run together.

``--coupled``: the coupled 3D case instead (a ball, FE solid, ``--coupled-n`` = 32 by default):
``fsi.runner.Run``'s Lai-Peskin step (``CoupledSolver.step``: bridge, solid solve, fluid) on P
ranks, the serial NavierStokes and Markers at P = 1, DistributedNavierStokes and
DistributedMarkers at P > 1 (the solid mesh distributed by dolfinx). Columns: ``step ms`` (the
slowest rank, best of the repeats), ``eff`` = T(1) / (P T(P)), and the share of the step spent
in the fluid step (``fluid ms``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

CASES_FULL = [(3, 128), (2, 512)]
CASES_QUICK = [(3, 32), (2, 128)]
SCHEMES = ("collocated", "staggered")
MPI_ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")


def _fields(grid, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal(grid.vector_shape), rng.standard_normal(grid.vector_shape)


def _planner(name):
    return {} if name == "default" else {"planner_effort": name}


def worker(dim, n, scheme, steps, repeats, planner, serial):
    """Run under mpirun: print one JSON line (rank 0) with the timings."""
    from mpi4py import MPI

    from fsi.fluid import NavierStokes, PeriodicGrid
    from fsi.fluid.distributed import DistributedNavierStokes

    comm = MPI.COMM_WORLD
    grid = PeriodicGrid(n, dim=dim)
    dt = 1e-4
    out = {"P": comm.size, "dim": dim, "n": n, "scheme": scheme}

    def timed(fn):
        best = np.inf
        for _ in range(repeats):
            comm.Barrier()
            t0 = time.perf_counter()
            for _ in range(steps):
                fn()
            t = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
            best = min(best, t / steps)
        return best

    if serial and comm.rank == 0:
        ns = NavierStokes(grid, 1.0, 0.01, scheme=scheme, **_planner(planner))
        v, f = _fields(grid)
        v = ns.project(v)
        state = {"v": v}

        def step():
            state["v"] = ns.step(state["v"], f, dt)[1]
        step()
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(steps):
                step()
            best = min(best, (time.perf_counter() - t0) / steps)
        out["serial"] = best
        del ns, v, f, state
    comm.Barrier()

    ns = DistributedNavierStokes(grid, 1.0, 0.01, comm, scheme=scheme, **_planner(planner))
    v, f = _fields(grid)
    vl, fl = ns.project(ns.local_part(v)), ns.local_part(f)
    del v, f
    state = {"v": vl}

    def dstep():
        state["v"] = ns.step(state["v"], fl, dt)[1]
    dstep()
    out["dist"] = timed(dstep)

    def ffts():
        for _ in range(2):
            ns._forward()
            ns._backward(ns._v_half)
    out["fft"] = timed(ffts)
    if comm.rank == 0:
        print("RESULT " + json.dumps(out), flush=True)


def coupled_case(n):
    from fsi import config as cfg

    return cfg.case_from_dict({
        "name": "ball", "fluid": {"n": n, "dim": 3, "density": 1.0, "viscosity": 0.01},
        "solid": {"shape": "ball", "centre": [0.5, 0.5, 0.5], "initial": "ellipse", "spacing": 0.7},
        "time": {"t_end": 1.0}, "output": {"fields": False, "snapshot_times": []}})


def worker_coupled(n, steps, repeats, outdir):
    """Run under mpirun: time CoupledSolver.step of the 3D ball case; print one JSON line (rank 0)."""
    from mpi4py import MPI

    from fsi.runner import Run

    comm = MPI.COMM_WORLD
    run = Run(coupled_case(n), outdir, comm)
    solver, dt = run.solver, run.dt
    fluid_time = [0.0]
    step = run.ns.step

    def timed_step(*a):
        t0 = time.perf_counter()
        r = step(*a)
        fluid_time[0] += time.perf_counter() - t0
        return r
    run.ns.step = timed_step
    solver.step(dt)  # warm-up (JIT, first solve)
    best, best_fluid = np.inf, np.inf
    for _ in range(repeats):
        comm.Barrier()
        fluid_time[0] = 0.0
        t0 = time.perf_counter()
        for _ in range(steps):
            solver.step(dt)
        t = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX) / steps
        tf = comm.allreduce(fluid_time[0], op=MPI.MAX) / steps
        if t < best:
            best, best_fluid = t, tf
    out = {"P": comm.size, "n": n, "markers": int(len(solver.X)), "step": best, "fluid": best_fluid,
           "kinetic": float(run.ns.kinetic_energy(solver.v))}
    if comm.rank == 0:
        print("RESULT " + json.dumps(out), flush=True)


def run_coupled(P, n, args):
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["mpirun", "-n", str(P), sys.executable, __file__, "--coupled-worker", str(n), tmp,
               "--steps", str(args.steps), "--repeats", str(args.repeats)]
        p = subprocess.run(cmd, env=MPI_ENV, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stderr[-3000:]}")
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def main_coupled(args, ranks):
    print(f"{'case':<22} {'markers':>7} {'P':>2} {'step ms':>9} {'fluid ms':>9} {'eff':>5} {'E_k after':>12}")
    rows = [run_coupled(P, args.coupled_n, args) for P in ranks]
    t1 = rows[0]["step"] * rows[0]["P"]
    for r in rows:
        label = f"3D ball n = {r['n']}"
        print(f"{label:<22} {r['markers']:>7} {r['P']:>2} {1e3 * r['step']:>9.1f} "
              f"{1e3 * r['fluid']:>9.1f} {t1 / (r['P'] * r['step']):>5.2f} {r['kinetic']:>12.6e}", flush=True)


def run(P, dim, n, scheme, args, serial):
    cmd = [sys.executable, __file__, "--worker", str(dim), str(n), scheme, "--steps", str(args.steps),
           "--repeats", str(args.repeats), "--planner", args.planner] + (["--serial"] if serial else [])
    cmd = ["mpirun", "-n", str(P)] + cmd
    p = subprocess.run(cmd, env=MPI_ENV, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stderr[-3000:]}")
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small grids (3D n = 32, 2D n = 128)")
    ap.add_argument("--ranks", default="1,2")
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--planner", default="default",
                    help="an FFTW planner effort for both steppers; default: each its own (the runs' choice: "
                         "MEASURE serial, ESTIMATE distributed)")
    ap.add_argument("--serial", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--worker", nargs=3, metavar=("DIM", "N", "SCHEME"), help=argparse.SUPPRESS)
    ap.add_argument("--coupled", action="store_true", help="the coupled 3D ball case instead of the fluid alone")
    ap.add_argument("--coupled-n", type=int, default=32)
    ap.add_argument("--coupled-worker", nargs=2, metavar=("N", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.coupled_worker:
        worker_coupled(int(args.coupled_worker[0]), args.steps, args.repeats, args.coupled_worker[1])
        return
    if args.worker:
        dim, n, scheme = args.worker
        worker(int(dim), int(n), scheme, args.steps, args.repeats, args.planner, args.serial)
        return

    ranks = [int(r) for r in args.ranks.split(",")]
    if args.coupled:
        main_coupled(args, ranks)
        return
    print(f"{'case':<16} {'scheme':<11} {'P':>2} {'serial ms':>10} {'dist ms':>9} {'fft ms':>8} "
          f"{'eff':>5} {'vs serial':>9}")
    for dim, n in (CASES_QUICK if args.quick else CASES_FULL):
        for scheme in SCHEMES:
            rows = [run(P, dim, n, scheme, args, serial=(P == ranks[0])) for P in ranks]
            t1, ts = rows[0]["dist"] * rows[0]["P"], rows[0].get("serial")
            for r in rows:
                eff = t1 / (r["P"] * r["dist"])
                print(f"{f'{dim}D n = {n}':<16} {scheme:<11} {r['P']:>2} "
                      f"{(f'{1e3 * ts:.1f}' if ts else ''):>10} {1e3 * r['dist']:>9.1f} {1e3 * r['fft']:>8.1f} "
                      f"{eff:>5.2f} {ts / r['dist']:>9.2f}", flush=True)


if __name__ == "__main__":
    main()

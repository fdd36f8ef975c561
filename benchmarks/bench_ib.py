"""Cost of the immersed-boundary bridge: building the operator(s), interpolating, spreading.

Run: ``.venv/bin/python benchmarks/bench_ib.py [--kernel peskin4,cbs43,...|all] [--layout both]
[--repeat 20]`` (a few seconds). Times are the best of ``repeat`` runs (the machine may be
shared), in ms. Targets (issue 3, for the default 4-point kernel on the collocated grid):
build + interpolate + spread <= 1 ms for 2D n = 256, M = 1 000; <= 30 ms for 3D n = 64,
M = 20 000. An operator has M·Π_j width_j nonzeros, so bao6 (6 points) costs about (6/4)^dim
times as much as peskin4. The staggered (MAC) layout builds one operator per velocity component
(from two shared 1D stencils per direction), so its build costs up to dim times the collocated
one; interpolation and spreading apply one operator per component on either layout. The
composite B-splines are staggered-only; cbs43's operators have 4·3^(dim-1) nonzeros a row
(fewer than peskin4's 4^dim), cbs54's 5·4^(dim-1). Column ``x coll`` is the total over the
same kernel's collocated total (over peskin4's for the staggered-only kernels).
"""

import argparse
import time

import numpy as np

from fsi.fluid.grid import PeriodicGrid
from fsi.ib import KERNELS, Markers
from fsi.ib.sampling import bridge

CASES = ((2, 256, 1_000, 1.0), (2, 256, 10_000, None), (3, 64, 20_000, 30.0))
DEFAULT_KERNELS = "peskin4,cbs43,cbs54"


def best_ms(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def kernel_list(text):
    names = list(KERNELS) if text == "all" else text.split(",")
    unknown = [k for k in names if k not in KERNELS]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown kernel(s) {unknown}; known: {', '.join(KERNELS)}, all")
    return names


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kernel", type=kernel_list, default=kernel_list(DEFAULT_KERNELS),
                   help=f"comma-separated names, or 'all' (default {DEFAULT_KERNELS})")
    p.add_argument("--layout", choices=["collocated", "staggered", "both"], default="both")
    p.add_argument("--repeat", type=int, default=20)
    args = p.parse_args(argv)
    layouts = ["collocated", "staggered"] if args.layout == "both" else [args.layout]
    print(f"best of {args.repeat} (ms)")
    print(f"{'kernel':>8} {'layout':>10} {'dim':>3} {'n':>4} {'M':>6} {'build':>8} {'interp':>8} {'spread':>8} "
          f"{'total':>8} {'x coll':>6} {'target':>7}")
    collocated_total = {}
    for kernel in args.kernel:
        for layout in layouts:
            if layout == "collocated" and KERNELS[kernel].staggered_only:
                continue
            for case in CASES:
                total = row(kernel, layout, case, args.repeat, collocated_total)
                if layout == "collocated":
                    collocated_total[kernel, case] = total
    sampled(args.repeat)


def sampled(repeat, n=256, M=1000):
    """Facet sampling (fsi.ib.sampling) on a closed curve of M markers at ~h/2, peskin4: the plain
    bridge, four facets stretched to ~1.8 h (the seed's jump at n = 128, sampled at the default
    3/4 h), and every facet sampled (spacing h/4)."""
    grid = PeriodicGrid(n, 1.0, 2)
    h, r = grid.h, M * 0.5 * grid.h / (2 * np.pi)
    t = 2 * np.pi * np.arange(M) / M
    for j in range(4):  # open four gaps of ~1.8 h, as the seed's jump does
        t[(j * M) // 4 + 1:] += 1.3 * h / r
    t *= 2 * np.pi / (t[-1] + 2 * np.pi / M)
    X = 0.5 + r * np.column_stack([np.cos(t), np.sin(t)])
    facets = np.column_stack([np.arange(M), (np.arange(M) + 1) % M])
    rng = np.random.default_rng(0)
    v, F = rng.standard_normal(grid.vector_shape), rng.standard_normal((M, 2))
    print(f"\nfacet sampling, 2D n = {n}, closed curve of M = {M} markers, peskin4 (build + interpolate + spread, ms)")
    for label, spacing in (("no facet sampled", 0.75 * h), ("4 stretched facets", 0.75 * h), ("every facet", 0.25 * h)):
        Y = 0.5 + r * np.column_stack([np.cos(2 * np.pi * np.arange(M) / M), np.sin(2 * np.pi * np.arange(M) / M)]) \
            if label == "no facet sampled" else X

        def once(Y=Y, spacing=spacing):
            b = bridge(lambda P: Markers(grid, P), Y, facets, spacing)
            b.interpolate(v)
            b.spread(F)
            return b
        b = once()
        Q = len(b.samples) if hasattr(b, "samples") else M
        print(f"{label:>20}: {best_ms(once, repeat):8.3f}   ({Q} bridge points)")


def row(kernel, layout, case, repeat, collocated_total):
    dim, n, M, target = case
    rng = np.random.default_rng(0)
    grid = PeriodicGrid(n, 1.0, dim)
    X = rng.uniform(0.0, 1.0, (M, dim))
    v = rng.standard_normal(grid.vector_shape)
    F = rng.standard_normal((M, dim))
    U = np.empty((M, dim))
    f = np.empty(grid.vector_shape)
    m = Markers(grid, X, kernel, layout)
    tb = best_ms(lambda: Markers(grid, X, kernel, layout), repeat)
    ti = best_ms(lambda: m.interpolate(v, out=U), repeat)
    ts = best_ms(lambda: m.spread(F, out=f), repeat)
    total = tb + ti + ts
    ref = collocated_total.get((kernel, case), collocated_total.get(("peskin4", case)))
    ratio = "-" if layout == "collocated" or ref is None else f"{total / ref:.2f}"
    checked = target is not None and layout == "collocated" and kernel == "peskin4"
    mark = "-" if not checked else f"{target:g}" + (" ok" if total <= target else " MISS")
    print(f"{kernel:>8} {layout:>10} {dim:>3} {n:>4} {M:>6} {tb:8.3f} {ti:8.3f} {ts:8.3f} {total:8.3f} "
          f"{ratio:>6} {mark:>7}")
    return total


if __name__ == "__main__":
    main()

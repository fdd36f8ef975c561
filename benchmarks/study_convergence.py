"""Grid convergence of the collagen case I (a study, not a test: it prints a table).

E/E0 at t = 0.28 ms for n = 32, 64, 128, 256 with dt proportional to h (auto), for the
smooth ellipse variant, by scheme; the successive differences and the order they fit.
Run: python benchmarks/study_convergence.py [--scheme collocated|staggered] [--kernel K]
     [--initial ellipse|seed] [--n 32 64 128 256] [--t 0.28e-3] [--set section.key=value ...]
(n = 256 takes several minutes.)
"""

import argparse
import tempfile
import time

import numpy as np

from fsi import config as cfg
from fsi.io import read_series
from fsi.runner import run_case
from fsi.studies import collagen


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scheme", default="collocated")
    ap.add_argument("--kernel", default=None)
    ap.add_argument("--initial", default="ellipse")
    ap.add_argument("--n", type=int, nargs="+", default=[32, 64, 128, 256])
    ap.add_argument("--t", type=float, default=0.28e-3)
    ap.add_argument("--set", action="append", default=[], help="a case override, as for fsi run")
    args = ap.parse_args()
    kernel = args.kernel or ("peskin4" if args.scheme == "collocated" else "cbs54")
    print(f"case I, {args.initial} variant, {args.scheme} scheme, kernel {kernel}: E/E0 at t = {args.t * 1e3} ms"
          + (f"; {' '.join(args.set)}" if args.set else ""))
    print(f"{'n':>5}{'E/E0':>10}{'difference':>12}{'area drift':>12}{'wall (s)':>10}")
    ratios = []
    for n in args.n:
        data = cfg.apply_overrides(collagen.case_data(collagen.TABLE1[0]), [
            f"fluid.n={n}", f"fluid.scheme={args.scheme}", f"ib.kernel={kernel}", f"solid.initial={args.initial}",
            f"time.t_end={args.t * 1.01}", "output.fields=false", "output.snapshot_times=[]"] + args.set)
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            run_case(cfg.case_from_dict(data), out)
            s = read_series(f"{out}/series.csv")
        ratios.append(float(np.interp(args.t, s["t"], s["energy_ratio"])))
        diff = f"{ratios[-1] - ratios[-2]:+.4f}" if len(ratios) > 1 else ""
        print(f"{n:>5}{ratios[-1]:>10.4f}{diff:>12}{float(np.interp(args.t, s['t'], s['area_drift'])) * 100:>11.4f}%"
              f"{time.perf_counter() - t0:>10.1f}")
    d = np.diff(ratios)
    if len(d) >= 2 and not (np.all(d > 0) or np.all(d < 0)):
        print("fitted order of the differences: none (they change sign: E/E0 is not monotone in n)")
    elif len(d) >= 2:
        order = -np.polyfit(np.log(args.n[1:]), np.log(np.abs(d)), 1)[0]
        print(f"fitted order of the differences: {order:.2f}" + (" (none: they grow)" if order <= 0 else ""))


if __name__ == "__main__":
    main()

"""The staggered (MAC) scheme coupled to the solid, with composite B-spline kernels (issue 6):
what it buys over the seed's collocated scheme, measured on the collagen cases.

Every test prints its numbers (run with ``-s`` to see them) and puts them in its assertion
messages. CI forms run short or coarse; the long forms are marked slow (``make test-full``).
"""

import math

import numpy as np
import pytest

from fsi import config as cfg
from fsi.errors import SolidSolveError
from fsi.fluid import NavierStokes, PeriodicGrid
from fsi.ib import Markers
from fsi.io import read_series
from fsi.plotting import load_snapshots
from fsi.runner import run_case, stable_dt, time_step
from fsi.studies import collagen

STAGGERED_KERNEL = "cbs54"  # the study's choice (fsi.studies.collagen.SCHEMES)


def case(n=64, t_end=0.3e-3, scheme="staggered", kernel=None, name="I", snapshots=(), sample_spacing=None,
         max_marker_gap=None, **solid):
    """Collagen case ``name`` on the given scheme (kernel: peskin4 collocated, cbs54 staggered)."""
    kernel = kernel or (STAGGERED_KERNEL if scheme == "staggered" else "peskin4")
    data = collagen.case_data(next(s for s in collagen.TABLE1 if s.case == name))
    data["fluid"].update(n=n, scheme=scheme)
    data["ib"]["kernel"] = kernel
    if sample_spacing is not None:
        data["ib"]["sample_spacing"] = sample_spacing
    if max_marker_gap is not None:
        data["ib"]["max_marker_gap"] = max_marker_gap
    data["solid"].update(solid)
    data["time"]["t_end"] = t_end
    data["output"] = {"fields": False, "snapshot_times": list(snapshots), "checkpoint_every": 0}
    return cfg.case_from_dict(data)


_RUNS = {}


def run(tmp_path_factory, **spec):
    """Run a case once per session (several tests read the same run): (series, summary, dir)."""
    key = tuple(sorted(spec.items()))
    if key not in _RUNS:
        c = case(**spec)
        out = tmp_path_factory.mktemp("run")
        summary = run_case(c, out)
        _RUNS[key] = (read_series(out / "series.csv"), summary, out)
    return _RUNS[key]


def run_to_end(tmp_path_factory, n, t_end, scheme="staggered", initial="seed"):
    """A run with a snapshot at its last step (t^{n+1/2} = t_end - dt/2), for the spectra."""
    dt = time_step(case(n=n, t_end=t_end, scheme=scheme))
    return run(tmp_path_factory, n=n, t_end=t_end, scheme=scheme, initial=initial, snapshots=(t_end - 1.5 * dt,))


def drift(tmp_path_factory, **spec):
    """The largest |area drift| over the run (the drift oscillates with the shape: its end value
    can pass through zero)."""
    return float(np.max(np.abs(run(tmp_path_factory, **spec)[0]["area_drift"])))


# --- gradient preservation, with the fluid's own projection -----------------------------------


def circle_markers(r, centre, spacing):
    M = int(math.ceil(2 * math.pi * r / spacing))
    t = 2 * math.pi * np.arange(M) / M
    nrm = np.stack([np.cos(t), np.sin(t)], axis=1)
    return centre + r * nrm, nrm, 2 * math.pi * r / M


def surviving_area_rate(ns, kernel, r=0.27):
    """Spread the nodal forces F_a = p n_a ds_a (p = 1) of a uniform pressure on a circle, project
    with the fluid's own projection, interpolate back: the enclosed area's rate of change
    Σ_a U_a·n_a ds_a, per unit of the unprojected one. Zero if the spread force is a gradient."""
    grid = ns.grid
    X, nrm, ds = circle_markers(r, np.array([0.5, 0.5]) * grid.length + 0.123 * grid.h, 0.5 * grid.h)
    m = Markers(grid, X, kernel, layout="staggered")
    f = m.spread(nrm * ds)
    Pf = ns.project(f)
    # the projection really is one: MAC divergence at round-off
    assert np.abs(ns.divergence(Pf)).max() <= 1e-12 * np.abs(f).max() / grid.h
    rate = np.sum(m.interpolate(Pf) * nrm) * ds
    raw = np.sum(m.interpolate(f) * nrm) * ds
    return abs(rate / raw)


@pytest.mark.parametrize("n", [64, 128, 256])
def test_fluid_projection_keeps_the_spread_pressure_a_gradient(n):
    ns = NavierStokes(PeriodicGrid(n, 1.0, 2), 1.0, 0.01, scheme="staggered", planner_effort="FFTW_ESTIMATE")
    rates = {k: surviving_area_rate(ns, k) for k in ("peskin4", "cbs43", "cbs54", "cbs65")}
    gain = {k: rates["peskin4"] / v for k, v in rates.items()}
    text = (f"n = {n}: surviving area rate {', '.join(f'{k} {v:.2e}' for k, v in rates.items())}; "
            f"peskin4 / kernel {', '.join(f'{k} {v:.0f}x' for k, v in gain.items())}")
    print(text)
    assert gain["cbs43"] >= 30, text
    assert gain["cbs54"] >= 100, text
    assert rates["cbs65"] < rates["cbs54"] < rates["cbs43"], text


# --- the auto time step -------------------------------------------------------------------------


def test_auto_dt_accounts_for_the_kernel():
    from fsi.runner import KERNEL_DT_FACTOR

    base = case(n=128, scheme="collocated", kernel="peskin4")
    scale = (1 / 128) * math.sqrt(0.9969 / 2.138e7)
    assert stable_dt(base) == pytest.approx(scale)  # the reference: the seed's scheme and kernel
    for (scheme, kernel), factor in KERNEL_DT_FACTOR.items():
        c = case(n=128, scheme=scheme, kernel=kernel)
        assert time_step(c) == pytest.approx(0.6 * factor * scale), (scheme, kernel)
        assert 0 < factor <= 1
    # an explicit dt is taken as given
    fixed = case(n=128).replace(time=cfg.TimeConfig(dt=1e-6))
    assert time_step(fixed) == 1e-6


# --- area drift: the seed case ---------------------------------------------------------------


def test_seed_area_drift_ci(tmp_path_factory):
    """CI form of the 1 ms test: 0.1 ms at n = 32 and 64 (max |drift| 0.0159% and 0.0153% on
    dolfinx 0.5.2, 0.0156% and 0.0163% on 0.9: no trend with n, see the 1 ms test); within the
    issue's bound and far below the collocated scheme's."""
    d = {n: drift(tmp_path_factory, n=n, t_end=0.1e-3) for n in (32, 64)}
    col = drift(tmp_path_factory, n=64, t_end=0.1e-3, scheme="collocated")
    text = (f"seed case I, 0.1 ms: max |area drift| staggered/{STAGGERED_KERNEL} n=32 {d[32] * 100:.4f}%, "
            f"n=64 {d[64] * 100:.4f}%; collocated/peskin4 n=64 {col * 100:.4f}%")
    print(text)
    assert max(d.values()) <= 5e-4, text
    assert col > 20 * d[64], text


@pytest.mark.slow
def test_seed_area_drift_1ms(tmp_path_factory):
    """The seed case over 1 ms (issue 6): max |area drift| <= 0.05% at n = 128 and smaller than
    at n = 64, with the staggered scheme and the C^2 composite kernel; at least 100x below the
    collocated scheme. The seed's jump stretches four boundary facets to ~0.7 h (n = 64) and
    ~1.5 h (n = 128); facet sampling (ib.sample_spacing = 0.75, the default) puts bridge points
    on them. Without it the drift grew with n (measured 0.038 / 0.055%), which the test prints
    for the record."""
    d = {n: float(np.max(np.abs(run_to_end(tmp_path_factory, n, 1e-3)[0]["area_drift"]))) for n in (64, 128)}
    # Without sampling the markers are the only bridge points, and the leak guard's 1 h stops
    # the run at n = 128 (a pair 1.02 h apart at step 35): these runs, for the record, allow 2 h.
    bare = {n: drift(tmp_path_factory, n=n, t_end=1e-3, sample_spacing=0.0, max_marker_gap=2.0) for n in (64, 128)}
    col = float(np.max(np.abs(run_to_end(tmp_path_factory, 128, 1e-3, scheme="collocated")[0]["area_drift"])))
    text = (f"seed case I, 1 ms, max |area drift| staggered/{STAGGERED_KERNEL}: n = 64 {d[64] * 100:.4f}%, "
            f"n = 128 {d[128] * 100:.4f}% (without facet sampling {bare[64] * 100:.4f}% / {bare[128] * 100:.4f}%); "
            f"collocated n = 128 {col * 100:.3f}%")
    print(text)
    assert d[128] <= 5e-4 and d[128] < d[64], text
    assert d[128] * 100 < col, text


@pytest.mark.slow
def test_seed_at_n256_fails_clearly_or_runs(tmp_path):
    """At n = 256 the seed's displacement jump spans several elements of the h/2 mesh and its
    initial equilibrium does not exist (measured: Newton diverges, an element inverts): the
    run must say so, as a SolidSolveError naming step 0 and the initial state, not crash. If
    it does run, its drift must meet the n = 128 bound."""
    c = case(n=256, t_end=0.02e-3)
    try:
        summary = run_case(c, tmp_path)
    except SolidSolveError as e:
        text = str(e)
        print("n = 256, seed initial state:", text)
        assert "step 0, t = 0" in text and "solid.initial = 'seed'" in text and "no equilibrium" in text, text
        assert 'try a smaller solid.compression or solid.initial = "ellipse"' in text, text
        return
    print("n = 256, seed initial state ran: drift", summary["area_drift_end"])
    assert abs(summary["area_drift_end"]) <= 5e-4, summary


# --- area drift: the smooth ellipse variant ---------------------------------------------------------


@pytest.mark.parametrize("n", [64, 128, pytest.param(256, marks=pytest.mark.slow)])
def test_ellipse_area_drift(tmp_path_factory, n):
    d = drift(tmp_path_factory, n=n, initial="ellipse")
    text = f"ellipse case I, 0.3 ms, n = {n}, staggered/{STAGGERED_KERNEL}: drift {d * 100:.5f}%"
    print(text)
    assert abs(d) <= 1e-4, text


def test_marker_spacing_quarter_h(tmp_path_factory):
    """solid.spacing is a parameter (h/2 by default); at h/4 the drift is no worse."""
    half = drift(tmp_path_factory, n=64, initial="ellipse")
    quarter = drift(tmp_path_factory, n=64, initial="ellipse", spacing=0.25)
    text = (f"ellipse case I, 0.3 ms, n = 64, staggered/{STAGGERED_KERNEL}: drift at spacing h/2 "
            f"{half * 100:.5f}%, at h/4 {quarter * 100:.5f}%")
    print(text)
    assert abs(quarter) <= abs(half), text


# --- the uniformly compressed disk stays at rest ------------------------------------------------------


def spurious_speed(tmp_path_factory, n, t_end, scheme):
    s = run(tmp_path_factory, n=n, t_end=t_end, scheme=scheme, initial="uniform")[0]
    return float(np.max(s["max_speed"]))


def _check_disk(tmp_path_factory, ns, t_end):
    speeds = {n: (spurious_speed(tmp_path_factory, n, t_end, "collocated"),
                  spurious_speed(tmp_path_factory, n, t_end, "staggered")) for n in ns}
    text = "uniformly compressed disk, max spurious speed (cm/s) over %.3g ms: " % (t_end * 1e3) + "; ".join(
        f"n = {n}: collocated {c:.3e}, staggered/{STAGGERED_KERNEL} {s:.3e} ({c / s:.0f}x)"
        for n, (c, s) in speeds.items())
    print(text)
    for n, (c, s) in speeds.items():
        assert s * 100 <= c, text
    return speeds


def test_uniform_disk_stays_at_rest(tmp_path_factory):
    _check_disk(tmp_path_factory, (64, 128), 0.02e-3)


@pytest.mark.slow
def test_uniform_disk_stays_at_rest_n256(tmp_path_factory):
    _check_disk(tmp_path_factory, (64, 128, 256), 0.05e-3)


# --- both schemes side by side: drift, grid-scale energy, E/E0 -------------------------------------


def high_k_share(velocity):
    """The kinetic energy's share in the modes |k| > N/4 (k the integer wavevector)."""
    dim, n = velocity.shape[0], velocity.shape[1]
    spec = sum(np.abs(np.fft.fftn(velocity[i])) ** 2 for i in range(dim))
    k = np.fft.fftfreq(n, 1.0 / n)
    kk = np.sqrt(sum(np.meshgrid(*[k**2] * dim, indexing="ij")))
    return float(spec[kk > n / 4].sum() / spec.sum())


def scheme_report(tmp_path_factory, n, t_end, initial):
    rep = {}
    for scheme in ("collocated", "staggered"):
        s, summary, out = run_to_end(tmp_path_factory, n, t_end, scheme, initial)
        last = load_snapshots(out)[-1]
        rep[scheme] = {"drift": float(np.max(np.abs(s["area_drift"]))), "high_k": high_k_share(last["velocity"]),
                       "E028": summary["ratio_028ms"], "Eend": summary["ratio_end"]}
    text = f"{initial} case I, n = {n}, {t_end * 1e3:g} ms: " + "; ".join(
        f"{k}: max |area drift| {r['drift'] * 100:.4f}%, KE share |k| > N/4 at the end {r['high_k']:.3f}, "
        f"E/E0 0.28 ms {r['E028']:.4f}, E/E0 at {t_end * 1e3:g} ms {r['Eend']:.4f}" for k, r in rep.items())
    print(text)
    c, s = rep["collocated"], rep["staggered"]
    assert s["drift"] * 30 < c["drift"], text
    assert s["E028"] > c["E028"] + 0.15, text  # the leak no longer drives the relaxation
    return rep, text


@pytest.mark.parametrize("initial", ["seed", "ellipse"])
def test_both_schemes_report(tmp_path_factory, initial):
    """What the grid-scale share measures: 85% of the energy in |k| > N/4 lies within 3 h of
    the boundary (n = 64, ellipse, measured), the kink the boundary's tangential force puts in
    the velocity. The seed's jump points add their own spikes: there the staggered scheme's
    share is no smaller; for the smooth ellipse it is."""
    rep, text = scheme_report(tmp_path_factory, 64, 0.3e-3, initial)
    if initial == "ellipse":
        assert rep["staggered"]["high_k"] < rep["collocated"]["high_k"], text


@pytest.mark.slow
@pytest.mark.parametrize("initial", ["seed", "ellipse"])
def test_both_schemes_report_1ms(tmp_path_factory, initial):
    rep, text = scheme_report(tmp_path_factory, 128, 1e-3, initial)
    assert rep["staggered"]["Eend"] > rep["collocated"]["Eend"] + 0.2, text
    if initial == "ellipse":
        assert rep["staggered"]["high_k"] < 0.7 * rep["collocated"]["high_k"], text


# --- the study on both schemes ---------------------------------------------------------------------


def test_study_compare_schemes(tmp_path):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "fsi", "study", "collagen", "--compare-schemes", "--quick",
                          "-o", str(tmp_path), "--set", "fluid.n=32", "--set", "time.t_end=0.1e-3"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "collocated scheme, kernel peskin4:" in out.stdout and "staggered scheme, kernel cbs54:" in out.stdout
    assert out.stdout.count("V (1.00 M)") == 2
    for scheme, kernel in collagen.SCHEMES.items():
        for s in collagen.TABLE1:
            c = cfg.load_case(tmp_path / scheme / s.case / "case.toml")
            assert (c.fluid.scheme, c.ib.kernel, c.fluid.n) == (scheme, kernel, 32)
        assert (tmp_path / scheme / "fig2_energy_ratio.png").exists()
    # the leak: several tenths of a percent collocated, a hundred times less staggered
    drifts = {k: [abs(read_series(tmp_path / k / s.case / "series.csv")["area_drift"][-1]) for s in collagen.TABLE1]
              for k in collagen.SCHEMES}
    assert max(drifts["staggered"]) * 30 < min(drifts["collocated"]), drifts
    fig = tmp_path / "fig2_compare_schemes.png"
    assert fig.stat().st_size > 30_000
    fig.unlink()
    assert subprocess.run([sys.executable, "-m", "fsi", "plot", str(tmp_path)]).returncode == 0
    assert fig.exists()


def test_staggered_fields_are_written_at_the_nodes():
    """The MAC velocity (faces) and vorticity (cell edges) are averaged to the nodes for the
    files' point data and the plots' speed; the averaging is exact on a Fourier mode: the
    face samples' mean is the node sample times cos(pi k h / L)."""
    from fsi.fluid.operators import StaggeredOperators

    grid = PeriodicGrid(16, 2.0, 2)
    ops = StaggeredOperators(grid)
    k, x = 3, grid.coordinates()
    c = ops.velocity_coordinates()
    faces = np.array([np.cos(2 * np.pi * k * c[i][i] / grid.length) for i in range(2)])
    nodes = ops.at_nodes(faces, ops.offsets)
    damp = math.cos(math.pi * k * grid.h / grid.length)
    for i in range(2):
        assert np.abs(nodes[i] - damp * np.cos(2 * np.pi * k * x[i] / grid.length)).max() < 1e-14
    cell = np.cos(2 * np.pi * k * (x[0] + 0.5 * grid.h) / grid.length) * np.cos(2 * np.pi * (x[1] + 0.5 * grid.h) / grid.length)
    want = damp * math.cos(math.pi * grid.h / grid.length) * np.cos(2 * np.pi * k * x[0] / grid.length) \
        * np.cos(2 * np.pi * x[1] / grid.length)
    assert np.abs(ops.at_nodes(cell[None], ops.vorticity_offsets())[0] - want).max() < 1e-14


def test_staggered_run_writes_node_speed_and_face_velocity(tmp_path):
    from fsi.runner import Run

    c = case(n=32, t_end=2e-5, snapshots=(2e-5,))
    r = Run(c, tmp_path)
    r.execute()
    snap = load_snapshots(tmp_path)[-1]
    v = r.ns._v_half  # the last step's v^{n+1/2}, the snapshot's
    assert np.array_equal(snap["velocity"], v) and np.array_equal(snap["offsets"], r.ns.ops.offsets)
    assert snap["h"] == r.grid.h == c.fluid.length / c.fluid.n  # the grid, without case.toml
    nodes = r.ns.ops.at_nodes(v, r.ns.ops.offsets)
    assert np.array_equal(snap["speed"], np.sqrt(np.sum(nodes * nodes, axis=0)))

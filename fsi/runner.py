"""Run one case: build its pieces from the config, step, write the series, snapshots, fields
and checkpoints; resume from a checkpoint; stop clearly when a run goes wrong.

Quantities in a series row after step n are taken at t^{n+1/2}, where the structure was
solved: strain energy at X^{n+1/2}, kinetic energy and speed of v^{n+1/2}, the dissipation
integrated by the midpoint rule. So E_s + E_k + dissipated is conserved to O(dt^2).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import re
import shutil
import signal
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from fsi import checkpoint, petsc_options
from fsi import config as cfg
from fsi.coupling import CoupledSolver
from fsi.errors import (EXIT_STATUS, ConfigError, FsiError, InstabilityError, Interrupted, MaterialDomainError,
                        SolidSolveError, note_signals)
from fsi.fluid import NavierStokes, PeriodicGrid
from fsi.ib.sampling import facet_measures
from fsi.io import (PVDCollection, SeriesWriter, lock_folder, make_folder, oscillation_period, read_series,
                    save_snapshot, unlock_folder, write_curve, write_vti)
from fsi.structures import FESolid, SpringMembrane, enclosed_measure, initial_displacement, shape_mode
from fsi.user_code import is_reference

log = logging.getLogger("fsi")

COLUMNS = ["step", "t", "strain_energy", "energy_ratio", "kinetic_energy", "dissipated", "budget_error",
           "area", "area_drift", "max_speed", "shape", "marker_gap", "newton_iterations", "power_structure", "power_fluid"]

# The auto dt's kernel factor, per (fluid.scheme, ib.kernel): measured (see stable_dt).
KERNEL_DT_FACTOR = {
    ("collocated", "peskin4"): 1.0,
    ("collocated", "bao6"): 1.0,
    ("staggered", "peskin4"): 0.88,
    ("staggered", "cbs43"): 0.74,
    ("staggered", "cbs54"): 0.81,
    ("staggered", "cbs65"): 0.84,
}


def kernel_dt_factor(scheme: str, kernel: str) -> float:
    """The measured factor of (scheme, kernel); an unmeasured pair gets its scheme's smallest
    (cbs32, cos4, roma3, bao6 staggered: 0.74; cos4, roma3 collocated: 1)."""
    if (scheme, kernel) in KERNEL_DT_FACTOR:
        return KERNEL_DT_FACTOR[(scheme, kernel)]
    return min(f for (s, _), f in KERNEL_DT_FACTOR.items() if s == scheme)


def stable_dt(case: cfg.Case, material=None) -> float:
    """The explicit coupling's time-step scale; ``time.safety`` times it is the auto dt.

    FE solid: k h / c with c = sqrt(E/rho) the solid's wave speed (E: solid_stiffness, with a
    ``material``'s fibres) and k the kernel factor below. Spring membrane: the time scale sqrt(rho h^3 / T) of the grid-scale capillary wave
    of tension T = K l (l the mean semi-axis), times the same k; the wave k = pi/h of
    omega^2 = T k^3 / (2 rho) has 1/omega = that scale / sqrt(pi^3/2), 0.25x it.

    The kernel factor k keeps the auto dt's margin to instability the same for every scheme
    and kernel. Measured (issue 6): collagen case I, 0.3 ms, dt = s h sqrt(rho/E), s raised
    until the run stopped (always the guard max|v| dt/h > time.cfl_limit = 1; a pass at the
    edge, n = 64 ellipse cbs65 at s = 5.75, had gained energy, E/E0 = 1.6, and counts as a
    failure). The largest passing s / the smallest failing s:

        scheme      kernel   n=64 seed   n=64 ellipse  n=128 seed   n=128 ellipse
        collocated  peskin4  3.375/3.5   4.5/4.75      1.625/1.75   3.0/3.125
        collocated  bao6     3.875/4.0   5.5/5.75      1.75/1.875   3.5/3.625
        staggered   peskin4  3.0/3.125   6.0/6.5       1.625/1.75   4.75/5.0
        staggered   cbs43    2.5/2.625   4.25/4.5      1.375/1.5    3.875/4.0
        staggered   cbs54    2.75/2.875  5.0/5.25      1.375/1.5    4.0/4.25
        staggered   cbs65    3.0/3.125   5.5/5.75      1.375/1.5    4.25/4.5

    The seed case is the tighter (its displacement jump starts a velocity spike that trips the
    guard within the first 3-5 steps; the spike grows with n, as E(0) does) and the threshold
    does not follow the support width: among the composite kernels the narrowest, cbs43, is
    the least stable, at n = 64 seed 0.74 x the seed scheme's s. k is, per (scheme, kernel),
    the smallest over the four columns of s_pass(kernel) / s_pass(collocated, peskin4),
    rounded down, at most 1: with the default safety 0.6 every kernel keeps at least the
    seed scheme's margin (2.7x at n = 128 seed) in each of them.

    The table predates facet sampling (ib.sample_spacing, default 0.75 h since): with it,
    collocated peskin4 at n = 64 seed passes 3.25 and fails 3.375, and at n = 128 seed still
    1.625 / 1.75 (re-measured), so the 2.7x margin stands and the n = 64 ratios err on the safe
    side.
    """
    fl, so = case.fluid, case.solid
    k = kernel_dt_factor(fl.scheme, case.ib.kernel)
    if so.kind == "membrane":
        ell = 0.5 * sum(so.semi_axes)
        return k * math.sqrt(fl.density * fl.h**3 / (so.stiffness * ell))
    return k * fl.h * math.sqrt(fl.density / solid_stiffness(case, material))


def solid_stiffness(case: cfg.Case, material=None) -> float:
    """The FE solid's modulus in the auto dt: solid.E, plus a fibre-reinforced material's fibres'
    small-strain tensile modulus at their stiffest direction (HolzapfelGasserOgden.fibre_modulus).
    ``material``: the run's own (the caller's, or a case file's "file.py:name"), else the case's
    built-in. Measured (collagen case I, ellipse, compression 0.05, n = 64; dt in h sqrt(rho/E)):
    neo-Hookean runs 0.3 ms at 4; with fibres of k1 = 23 E, k2 = 1 along x (tension only) the
    run stops at 4 (CFL guard) and runs at 1.5 and 1, where this estimate's auto dt is 0.062."""
    so = case.solid
    if material is None and so.params and not is_reference(so.material):
        from fsi.solid.materials import make_material

        material = make_material(so.material, own=so.params, E=so.E, nu=so.nu)
    fibres = getattr(material, "fibre_modulus", None)
    return so.E + (fibres(case.fluid.dim) if callable(fibres) else 0.0)


def marker_gap(case: cfg.Case) -> float:
    """The leak guard's marker gap in h: ib.max_marker_gap, or for 0 (auto) 2 for a FE solid with
    facet sampling and 1 otherwise (see fsi.config.IBConfig)."""
    if case.ib.max_marker_gap > 0:
        return case.ib.max_marker_gap
    return 2.0 if case.solid.kind == "fe" and case.ib.sample_spacing > 0 else 1.0


def memory_estimate(case: cfg.Case) -> tuple[float, float, float]:
    """(bytes in all, the fluid grid's, the FE solid's) a serial run of ``case`` needs, roughly:
    from peak resident sizes measured here (a process ~0.2 GB; the grid ~90 B a point and
    component, 2D n = 512 / 1024; a P1 mesh node 5.5 kB in 2D, 21 kB in 3D at 9 300 nodes,
    growing as the fill of its factorisation, N^(1/3) more a node; an estimate of 1.22 GB
    against 1.14 GB measured for a 3D ball at n = 48). A graded mesh counts its interior at the
    interior spacing and a band at the boundary's; a mesh file's size is not known before
    meshing: not counted."""
    fl, so = case.fluid, case.solid
    grid = 90.0 * fl.dim * float(fl.n) ** fl.dim
    solid = 0.0
    if so.kind == "fe" and so.shape != "mesh":
        edge = so.spacing * fl.h  # the boundary's
        inner = max(edge, so.interior_spacing * fl.h)
        r, d = so.radius, fl.dim
        if d == 2:
            bulk, skin = math.pi * r**2, 2 * math.pi * r
        elif so.shape == "ball":
            bulk, skin = 4 / 3 * math.pi * r**3, 4 * math.pi * r**2
        else:  # the cylinder, along x3
            bulk, skin = math.pi * r**2 * so.length, 2 * math.pi * r * (so.length + r)
        # The band where the grading leaves the boundary's spacing: about `inner` deep.
        nodes = (1.15 if d == 2 else 1.06) * (bulk / inner**d + skin * (inner - edge) / edge**d)
        solid = 5.5e3 * nodes if d == 2 else 21e3 * nodes * (nodes / 9300) ** (1 / 3)
    return 0.2e9 + grid + solid, grid, solid


def _check_memory(case: cfg.Case, comm) -> None:
    """A ConfigError (on every rank) before any set-up when the case would not fit in memory:
    on each node, its ranks' shares of the case (a process each, the rest divided over all
    ranks) against the node's memory. FSI_MEMORY_CHECK=0 turns it off (a machine whose memory
    this cannot see, or a solver that needs less, e.g. -solid_pc_type gamg)."""
    if os.environ.get("FSI_MEMORY_CHECK", "1") == "0":
        return
    need, grid, solid = memory_estimate(case)
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not Linux: no check
        have = math.inf
    from mpi4py import MPI

    on_node = 1
    if comm.size > 1:
        local = comm.Split_type(MPI.COMM_TYPE_SHARED)
        on_node = local.size
        local.Free()
    node_need = on_node * (0.2e9 + (need - 0.2e9) / comm.size)
    if comm.allreduce(node_need / (0.9 * have), op=MPI.MAX) > 1:
        where = "this machine's" if comm.size == 1 else f"a node's ({on_node} of the {comm.size} ranks on it)"
        raise ConfigError(f"this case needs about {need / 1e9:.3g} GB, more than {where} {have / 1e9:.3g} GB: "
                          f"the fluid grid (fluid.n = {case.fluid.n}, fluid.dim = {case.fluid.dim}) "
                          f"{grid / 1e9:.3g} GB, the solid's mesh (solid.spacing = {case.solid.spacing} h) "
                          f"{solid / 1e9:.3g} GB; give a smaller fluid.n or a larger solid.spacing, or more "
                          f"nodes (FSI_MEMORY_CHECK=0 skips this estimate)")


MAX_STEPS = 1e9  # refused without time.max_steps (time_step)


def time_step(case: cfg.Case, material=None) -> float:
    """The run's dt: ``time.dt``, or with ``"auto"`` ``time.safety`` x :func:`stable_dt` (of the run's
    ``material``, when not the case's); a ConfigError when it is not a positive number, or longer
    than the run (time.t_end)."""
    auto, estimate = case.time.dt == "auto", stable_dt(case, material)
    dt = case.time.safety * estimate if auto else case.time.dt

    def what():  # the dt and where it comes from, for an error (the fibres' modulus only then)
        if not auto:
            return f"time.dt = {dt!r} s"
        so = case.solid
        if so.kind == "membrane":
            stiffness = f"solid.stiffness = {so.stiffness:g}"
        else:
            fibres = solid_stiffness(case, material) - so.E
            stiffness = f"solid.E = {so.E:g}" + (f" and the fibres' modulus {fibres:g}" if fibres else "")
        return (f"the auto time.dt (time.safety x the stability estimate, from {stiffness}, fluid.density = "
                f"{case.fluid.density:g} and fluid.n = {case.fluid.n}) = {dt:.6g} s")

    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"{what()} is not a positive finite number: check those values' magnitudes")
    from mpi4py import MPI

    if not auto and dt > estimate and MPI.COMM_WORLD.rank == 0:  # it may well run (a margin): said, once
        log.warning("%s: time.dt = %g s is above the stability estimate %g s (the auto dt is %g x it): the run may "
                    "stop as unstable", case.name, dt, estimate, case.time.safety)
    if dt > case.time.t_end:
        raise ConfigError(f"{what()} is longer than time.t_end = {case.time.t_end!r} s: the run would be one "
                          f"step past its end or none; give a longer time.t_end or a smaller time.dt")
    steps = case.time.t_end / dt
    if steps > MAX_STEPS and not case.time.max_steps:  # days at the cheapest step: a slip of magnitude
        raise ConfigError(f"{what()}: time.t_end = {case.time.t_end!r} s would take {steps:.3g} steps, more than "
                          f"{MAX_STEPS:.0e}; check those values' magnitudes, or cap the run with time.max_steps")
    return dt


def _warn_odd_choices(case: cfg.Case) -> None:
    """Warn (on rank 0's log) about choices that run but are likely not what was meant."""
    fl, so = case.fluid, case.solid
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if fl.threads > cores:
        log.warning("%s: fluid.threads = %d is more than the %d cores this process may use: FFTW's threads "
                    "share them, which is slower, not faster", case.name, fl.threads, cores)
    if fl.density > 30:  # denser than any liquid: SI units, most likely
        log.warning("%s: fluid.density = %g g/cm^3: fsi's units are CGS (water is 0.997 g/cm^3; %g looks like "
                    "kg/m^3)", case.name, fl.density, fl.density)
    if so.kind == "fe" and so.shape != "mesh":  # a mesh file's: once it is read (Run)
        if not _warn_narrow(case, 2 * so.radius, "diameter 2 solid.radius") and so.shape == "cylinder":
            _warn_narrow(case, so.length, "length solid.length")  # a disk along x3


def _warn_narrow(case: cfg.Case, size: float, what: str) -> bool:
    """Warn when the solid (``size`` cm across, ``what`` says how measured) is narrower than the
    kernel; whether it did."""
    from fsi.ib import KERNELS

    width = KERNELS[case.ib.kernel].width * case.fluid.h
    if size < width:
        log.warning("%s: the solid's %s = %g cm is below the kernel's width (%d h = %g cm): the fluid sees it "
                    "smeared over the kernel; refine fluid.n%s", case.name, what, size, KERNELS[case.ib.kernel].width,
                    width, " (or is the mesh in other units than cm?)" if case.solid.shape == "mesh" else "")
    return size < width


def _warn_own_mesh(case: cfg.Case, ref: np.ndarray, size: float, seed: bool) -> None:
    """What a mesh file's boundary ``ref`` (``size`` cm across) shows that the run will not: nodes
    that coincide (a mesh not conforming there), and the seed's state on a boundary that is not
    its disk."""
    so = case.solid
    twins = len(cKDTree(ref).query_pairs(1e-9 * size))
    if twins:
        log.warning("%s: %d pairs of the mesh file's boundary nodes coincide: it is not conforming there (parts "
                    "meshed apart that touch), so each side is a boundary of its own, and the parts are bodies in "
                    "contact, not one solid", case.name, twins)
    r = np.linalg.norm(ref - np.asarray(so.centre), axis=1)
    if seed and np.max(np.abs(r - so.radius)) > 0.05 * so.radius:
        log.warning("%s: solid.initial = \"seed\" is the seed's pre-deformation of the disk of solid.centre = %s and "
                    "solid.radius = %g (a squeeze along x2 where |X2 - c2| >= r/sqrt 2, none nearer); this mesh's "
                    "boundary lies %.3g to %.3g cm from that centre, and the bands may fold it: set solid.centre and "
                    "solid.radius to its disk, or use \"ellipse\" or \"uniform\" (affine, for any shape), or a u(X) "
                    "of your own", case.name, list(so.centre), so.radius, r.min(), r.max())


def case_material(case: cfg.Case, comm=None):
    """The case's solid.material as a Material: a built-in made with solid.E and solid.nu, or
    the user's own ("file.py:name"), with solid.params, its psi checked (fsi.solid.check_material:
    in seconds, before any mesh is built; its error naming solid.material)."""
    from fsi.solid import check_material
    from fsi.solid.materials import as_material

    so = case.solid
    material = as_material(so.material, {"E": so.E, "nu": so.nu}, "solid.material", own=so.params)
    if is_reference(so.material):
        from mpi4py import MPI

        try:
            check_material(material, case.fluid.dim, comm or MPI.COMM_WORLD)
        except ConfigError as e:
            raise ConfigError(f"solid.material = {so.material!r}: {e}") from None
    return material


def _caller_material(case: cfg.Case, material):
    """The caller's own material as a Material (None: the case's), taken in every form a case
    file's solid.material takes (fsi.solid.materials.as_material)."""
    if material is None:
        return None
    from fsi.solid.materials import as_material

    if case.solid.kind != "fe":
        raise ConfigError(f"material = {material!r} is for an FE solid; solid.kind = {case.solid.kind!r} "
                          f"(a membrane has its solid.stiffness)")
    own = case.solid.params if isinstance(material, str) else None  # a file's, as the case's own would
    return as_material(material, {"E": case.solid.E, "nu": case.solid.nu}, own=own)


def _warn_stiffness(case: cfg.Case, mu):
    """Warn when a material of the user's own is not as stiff as solid.E and solid.nu say: they
    only set the auto time step (its wave speed), which is then too long (or needlessly short)."""
    so = case.solid
    ratio = mu / (so.E / (2 * (1 + so.nu)))
    if case.time.dt == "auto" and not 0.5 <= ratio <= 2:
        log.warning("%s: the material's shear stiffness at F = I, %.4g, is %.3g x that of solid.E = %g, solid.nu = %g "
                    "(E / (2 (1 + nu))), which set the auto time step alone: it is %.2g x the stable one's scale; give "
                    "solid.E and solid.nu the material's small-strain values", case.name, mu, ratio, so.E, so.nu,
                    math.sqrt(ratio))


def initial_state(case: cfg.Case):
    """solid.initial: a built-in's name, or the user's function u(X) it names ("file.py:name")."""
    from fsi import user_code

    kind = case.solid.initial
    if not is_reference(kind):
        return kind
    where = f"solid.initial = {kind!r}"
    fn = user_code.load(kind, where)
    if not callable(fn) or isinstance(fn, type):
        raise ConfigError(f"{where}: {kind.rpartition(':')[2]} is {type(fn).__name__}, not a function u(X)")
    return fn


def build_structure(case: cfg.Case, comm=None, material=None, initial=None):
    """The structure and its initial marker positions; ``material`` (a user's own energy, as
    run_case takes it) replaces the case's solid.material (and its E, nu) in the FE solid;
    ``initial`` (:func:`initial_state`'s, loaded once) the case's solid.initial."""
    material = _caller_material(case, material)
    so, fl = case.solid, case.fluid
    if so.kind == "membrane":
        markers = max(3, int(math.ceil(math.pi * sum(so.semi_axes) / (so.spacing * fl.h))))
        s = SpringMembrane.ellipse(so.centre, so.semi_axes, markers, so.stiffness)
        return s, s.reference_positions.copy()
    from mpi4py import MPI

    from fsi import solid as fe

    comm = comm or MPI.COMM_WORLD
    own = material is not None or is_reference(so.material)
    if material is None:
        material = case_material(case, comm)  # checked there when the case names a file
    else:  # named in seconds, not after a mesh build that can take minutes
        fe.check_material(material, fl.dim, comm)
    spacing = so.spacing * fl.h
    interior = so.interior_spacing * fl.h if so.interior_spacing else None
    builders = {"disk": lambda: fe.disk_mesh(centre=so.centre, radius=so.radius, spacing=spacing, comm=comm,
                                             interior_spacing=interior),
                "ball": lambda: fe.ball_mesh(centre=so.centre, radius=so.radius, spacing=spacing, comm=comm),
                "cylinder": lambda: fe.cylinder_mesh(centre=so.centre, radius=so.radius, length=so.length,
                                                     spacing=spacing, comm=comm)}
    if so.shape in builders:
        try:
            mesh = builders[so.shape]()
        except ConfigError as e:  # its spacings, as the case gives them (in h)
            graded = f", solid.interior_spacing = {so.interior_spacing:g}" if so.interior_spacing else ""
            raise ConfigError(f"solid.spacing = {so.spacing:g}{graded} (in h = {fl.h:g} cm): {e}") from None
    else:
        margin = cfg.kernel_margin(case)
        mesh = fe.load_mesh(so.mesh_file, comm=comm, spacing=spacing, box=(margin, fl.length - margin, fl.dim),
                            name=f"solid.mesh_file = {so.mesh_file!r}")  # a .geo meshed at spacing
    solid = fe.QuasiStaticSolid(mesh, material, degree=so.degree, reuse_jacobian=so.reuse_jacobian,
                                rtol=so.newton_rtol)
    if own and comm.rank == 0:
        _warn_stiffness(case, solid.shear_modulus)
    structure = FESolid(solid)
    X_ref = structure.reference_positions
    kind = initial if initial is not None else initial_state(case)
    if callable(kind) and comm.size > 1:  # a user's u(X) on rank 0 alone: every rank starts alike
        u = error = None
        if comm.rank == 0:
            try:
                u = initial_displacement(X_ref, kind, so.centre, so.radius, so.compression)
            except ConfigError as e:
                error = e
        u, error = comm.bcast((u, error), root=0)
        if error is not None:
            raise error
    else:
        u = initial_displacement(X_ref, kind, so.centre, so.radius, so.compression)
    return structure, X_ref + u


def ratio_at(when, t, r):
    """E/E0 ``r`` interpolated at time ``when`` between the series' rows at ``t``; NaN unless they
    bracket it within a tenth of it (a membrane's step of 6 ms gave 0.28 ms the t = 0 row's 1)."""
    k = int(np.searchsorted(t, when))
    if k >= len(t) or (t[k] > when and (k == 0 or t[k] - t[k - 1] > 0.1 * when)):
        return math.nan
    return float(np.interp(when, t, r))


def neighbour_pairs(X: np.ndarray) -> np.ndarray:
    """Each marker with its nearest neighbours in the reference configuration (dim of them):
    the pairs whose separation the leak guard watches."""
    dim = X.shape[1]
    _, idx = cKDTree(X).query(X, k=dim + 1)
    pairs = np.column_stack([np.repeat(np.arange(len(X)), dim), idx[:, 1:].ravel()])
    return np.unique(np.sort(pairs, axis=1), axis=0)


LONG_RUN_STEPS = 200_000  # more steps than this are warned about (the default study takes about 1000)


class _Progress:
    """Progress on a cadence of wall time: a bar on a TTY, log lines otherwise (rank 0 only)."""

    def __init__(self, name, t_end, every, rank):
        self.name, self.t_end, self.every, self.rank = name, t_end, every, rank
        self.start = self.last = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, step, t, t0, ratio, force=False):
        now = time.perf_counter()
        if self.rank != 0 or (not force and now - self.last < self.every):
            return
        self.last = now
        frac = min(t / self.t_end, 1.0)
        done = (t - t0) / (self.t_end - t0) if self.t_end > t0 else 1.0
        # The run's last line (force) says 0: its t, a sum of steps, may fall an ulp short of t_end.
        eta = 0.0 if force else max(0.0, (now - self.start) * (1 - done) / done) if done > 0 else math.nan
        text = f"{self.name}: step {step} t={t * 1e3:.5g} ms E/E0={ratio:.4f} ETA {eta:.0f} s"  # g: µs runs too
        if self.tty:
            # \x1b[K clears the rest of the line: the text's width varies (t in 5 significant digits)
            sys.stderr.write(f"\r[{'#' * int(30 * frac):<30}] {text}\x1b[K" + ("\n" if force else ""))
            sys.stderr.flush()
        else:
            log.info(text)


def _located(where, text):
    """An InstabilityError of the step check at ``where`` (it says where: the loop adds nothing)."""
    e = InstabilityError(f"{where}: {text}")
    e.where = where
    return e


class Run:
    """One case in one output folder: ``Run(case, out).execute()``; ``resume=True`` continues
    from the folder's checkpoint."""

    def __init__(self, case: cfg.Case, outdir, comm=None, resume: bool = False, material=None, initial=None):
        from mpi4py import MPI

        if not isinstance(case, cfg.Case):
            raise ConfigError(f"case: an fsi.config.Case is required (cfg.load_case(path), cfg.case_from_dict(data)), "
                              f"got {type(case).__name__}")
        if not isinstance(outdir, (str, os.PathLike)):
            raise ConfigError(f"outdir: a folder path is required, got {outdir!r}")
        material = _caller_material(case, material)
        self.case, self.out, self.material = case, Path(outdir), material
        # The case file's own material and initial state ("file.py:name") are loaded now: their
        # errors come before any output.
        so = case.solid
        if material is None and so.kind == "fe" and is_reference(so.material):
            material = case_material(case, comm)
        if initial is not None and not callable(initial):
            raise ConfigError(f"initial = {initial!r}: a function u(X) is required (X: the reference boundary "
                              f"points (M, dim); u: their displacements)")
        if initial is not None and so.kind != "fe":
            raise ConfigError(f"initial = {initial!r} is for an FE solid; solid.kind = {so.kind!r} (a membrane "
                              f"starts as its solid.semi_axes' ellipse)")
        self._caller_initial = self._initial = initial
        if initial is None and so.kind == "fe":
            self._initial = initial_state(case)
        self.comm = comm or MPI.COMM_WORLD
        self.rank = self.comm.rank
        fl = case.fluid
        self._dt_material = material  # the auto dt counts its fibres (solid_stiffness)
        self.dt = time_step(case, material)
        _check_memory(case, self.comm)
        if self.rank == 0:
            _warn_odd_choices(case)
        self._count_steps(0, 0.0)
        if self.n_steps > LONG_RUN_STEPS and self.rank == 0 and not resume:
            log.warning("%s: %d steps to time.t_end = %g s at time.dt = %.3e s: a long run (time.t_end is in "
                        "seconds: 1 ms is 1e-3; time.max_steps caps it)", case.name, self.n_steps,
                        case.time.t_end, self.dt)
        late = [t for t in case.output.snapshot_times if t > case.time.t_end]
        if late and self.rank == 0:  # kept for a resume to a later end, not taken by this run
            log.warning("%s: output.snapshot_times %s are after time.t_end = %g s: not taken by this run",
                        case.name, late, case.time.t_end)
        # A snapshot is of the first step whose midpoint reaches its time (t <= 0: of t = 0).
        steps = {}
        for t in sorted(t for t in case.output.snapshot_times if t <= case.time.t_end):
            steps.setdefault(0 if t <= 0 else min(math.ceil(t / self.dt + 0.5 - 1e-9), self.steps_to_end), []).append(t)
        shared = [ts for ts in steps.values() if len(ts) > 1]
        if shared and self.rank == 0 and not resume:
            log.warning("%s: output.snapshot_times %s fall in one step each (time.dt = %.3e s): one snapshot each",
                        case.name, " and ".join(map(str, shared)), self.dt)
        if resume and not (self.out / checkpoint.NAME).exists():
            raise FsiError(f"--resume {self.out}: no {checkpoint.NAME} there to resume from")
        # A resume is checked (ranks, case) before the set-up. Nothing in the folder changes
        # until the set-up has succeeded: a refused run leaves the earlier one's output whole.
        resumed = self._resumable() if resume else None
        # The record as the checkpoint's run wrote it, read by every rank now, before rank 0
        # rewrites it at the set-up's end (an older checkpoint's dt, the snapshots it asked for).
        self._old_record = self._recorded_case() if resume else None
        flag = "--resume" if resume else "-o"

        def folder():  # held until execute ends (fsi.io.unlock_folder)
            if (Path(outdir) / "study.toml").exists():
                raise FsiError(f"{flag} {outdir}: a study's folder (its study.toml): a run there would mix its "
                               f"output with the study's, and fsi plot could draw neither; give the run a folder "
                               f"of its own")
            make_folder(outdir, flag, own=lambda name: bool(_OUTPUTS.fullmatch(name)) or name in _RECORDS)
            lock_folder(outdir, flag)
        self._on_rank0(folder)
        try:
            self._set_up(case, material, resume, resumed)
        except BaseException:  # a refused set-up leaves the folder free (and its earlier output whole)
            self.close()
            raise

    def _set_up(self, case, material, resume, resumed):
        """Build the fluid, the structure and the loop, solve the initial state, and take the
        folder (its earlier output replaced, or the checkpoint's state read in)."""
        fl = case.fluid
        self.wall0, self.wall_before = time.perf_counter(), 0.0
        self.grid = PeriodicGrid(fl.n, fl.length, fl.dim)
        if self.comm.size > 1:  # the fluid grid in slabs over the ranks (P = 1: today's serial stepper)
            from fsi.fluid.distributed import DistributedNavierStokes

            self.ns = DistributedNavierStokes(self.grid, fl.density, fl.viscosity, self.comm, scheme=fl.scheme,
                                              threads=fl.threads)
        else:
            self.ns = NavierStokes(self.grid, fl.density, fl.viscosity, scheme=fl.scheme, threads=fl.threads)
        self.distributed = self.comm.size > 1
        self.structure, X0 = build_structure(case, self.comm, material, self._initial)
        fe = isinstance(self.structure, FESolid)
        self.fingerprint = self.structure.solid.material_fingerprint if fe else np.zeros(0)
        if resume:
            then = resumed[1].get("material")
            if then is not None and not (then.shape == self.fingerprint.shape
                                         and np.allclose(then, self.fingerprint, rtol=1e-12, atol=0, equal_nan=True)):
                raise FsiError(f"--resume {self.out}: the checkpoint was written with another material (its psi "
                               f"and stress at a test deformation differ); resume with the one it was run with")
        ref = self.structure.reference_positions
        ref_then = resumed[1].get("reference") if resume else None
        if resume and ref_then is None and self.rank == 0:
            log.warning("%s: the checkpoint is an older fsi's: its series' area and shape rows were computed from "
                        "the boundary points about solid.centre; the rows from here on are from the boundary's "
                        "facets (the seed case's shape about 1.4x the older), so the summary's period mixes the "
                        "two: run the case afresh for one", case.name)
        if ref_then is not None and not (ref_then.shape == ref.shape
                                         and np.allclose(ref_then, ref, rtol=0, atol=1e-12 * np.ptp(ref))):
            # The same path may hold another mesh now (the case records the path alone).
            moved = (f"its {ref_then.shape[0]} markers moved by up to {np.max(np.abs(ref_then - ref)):.3g} cm" if
                     ref_then.shape == ref.shape else f"{ref_then.shape[0]} markers then, {ref.shape[0]} now")
            mesh = f" (solid.mesh_file = {case.solid.mesh_file!r})" if case.solid.shape == "mesh" else ""
            raise FsiError(f"--resume {self.out}: the checkpoint was written with another solid's mesh ({moved}); "
                           f"resume with the mesh it was run with{mesh}, or start the case afresh (fsi run -o)")
        if fe and self.rank == 0 and not resume:  # (the run it continues said them)
            extent = np.ptp(ref, axis=0)
            size = float(np.max(extent))
            if case.solid.shape == "mesh":  # its box's narrowest side, else its diameter (a rotated strip, a ring)
                d, simplices = fl.dim, self.structure.enclosing
                diameter = (2 * d * enclosed_measure(ref, simplices) / float(np.sum(facet_measures(ref[simplices])))
                            if simplices is not None else math.inf)
                if not _warn_narrow(case, float(np.min(extent)), "narrowest extent (its mesh file's)"):
                    _warn_narrow(case, diameter, f"diameter {2 * d} {'area / perimeter' if d == 2 else 'volume / surface'} "
                                                 f"(its mesh file's; a strip's: twice its width)")
                _warn_own_mesh(case, ref, size, seed=self._caller_initial is None and case.solid.initial == "seed")
            # Positions returned for displacements: u(X) = x, near X itself, so X + u is near 2 X.
            near = float(np.max(np.linalg.norm(X0 - 2 * ref, axis=1))) if callable(self._initial) else math.inf
            if near < 0.5 * size:
                log.warning("%s: the initial u(X) is within %g cm of X itself (the solid's size is %g cm), so the "
                            "solid starts at X + u(X), near 2 X: u(X) is the displacement x - X of each point X, "
                            "not its position x", case.name, near, size)
        self.pairs = neighbour_pairs(ref)
        coarse = float(np.max(self._gaps(ref), initial=0.0)) / self.grid.h
        if case.solid.shape == "mesh" and case.ib.sample_spacing == 0 and coarse > 1:
            raise ConfigError(f"solid.mesh_file = {case.solid.mesh_file!r}: its boundary nodes lie up to "
                              f"{coarse:.3g} h apart, and ib.sample_spacing = 0 adds no points between them: "
                              f"fluid would leak through; mesh the boundary at <= h, or set ib.sample_spacing")
        if case.solid.shape == "mesh" and coarse > 2 and self.rank == 0 and not resume:
            log.warning("%s: the mesh file's boundary nodes lie up to %.3g h apart: the bridge points between them "
                        "hold the fluid, but the boundary moves only as its nodes do, so it is coarser than the "
                        "grid (the built-in shapes' are h/2 apart: solid.spacing); mesh it at <= h", case.name, coarse)
        # The seed's pre-deformation opens gaps at its jumps (about 1.5 h at n = 128), which
        # its first steps widen a little: the guard allows each pair the larger of the leak
        # guard's gap and twice its initial gap.
        self.marker_gap = marker_gap(case)
        self.max_gap = np.maximum(self.marker_gap * self.grid.h, 2 * self._gaps(X0))
        spacing = case.ib.sample_spacing * self.grid.h if case.ib.sample_spacing > 0 else None
        self.solver = CoupledSolver(self.ns, self.structure, case.ib.kernel, X0=X0, sample_spacing=spacing)
        self.dissipated = 0.0
        self.checkpointed = None  # the step of this run's last checkpoint
        self.rows = 0  # data rows in series.csv
        self.snapshots = 0
        self.snap_times: list[float] = []  # the times of the snapshots written
        self.fields_dir = self.out / "fields"
        self.pvd = PVDCollection(self.out / "fluid.pvd")
        self.membrane_pvd = PVDCollection(self.out / "membrane.pvd")  # a membrane's curve (the FE solid: XDMF)
        try:
            self.structure.forces(X0)
        except SolidSolveError as e:
            own = callable(self._initial)  # a user's u(X): solid.compression is not its size
            given = "run_case's initial" if self._caller_initial is not None else f"solid.initial = {case.solid.initial!r}"
            which = given if own else f"{given}, solid.compression = {case.solid.compression}"
            smaller = "a smaller displacement from your u(X)" if own else "a smaller solid.compression"
            # The seed's jumps: a finer mesh makes them worse (README), the smooth ellipse has none.
            other = ('solid.initial = "ellipse" (the seed\'s jumps have no equilibrium on fine meshes)'
                     if not own and case.solid.initial == "seed" else "a finer mesh (a smaller solid.spacing)")
            raise SolidSolveError(f"{case.name}: step 0, t = 0: the initial deformation ({which}) has no "
                                  f"equilibrium: {e}; try {smaller} or {other}, or check the "
                                  f"material (solid.E = {case.solid.E:g}, solid.nu = {case.solid.nu:g})") from e
        # The first solve has read what it will (a membrane has no PETSc solver at all).
        unread = petsc_options.unused("solid_") if fe else petsc_options.given("solid_")
        if unread and self.rank == 0:
            log.warning("%s: %s %s (%s)", case.name, petsc_options.UNUSED, " ".join(unread),
                        "misspelt, or for a solver type not in use" if fe else
                        "they are for the FE solid's Newton solver; this solid is a membrane")
        self.A0 = self._enclosed(X0)
        try:
            self.E0 = self.structure.energy()
        except SolidSolveError as e:
            raise type(e)(f"{case.name}: step 0, t = 0, the initial state: {e}") from e
        # An unstrained solid's energy is round-off (psi(I) ~ eps mu, dolfinx 0.9): none, so the
        # ratios are NaN, not round-off over round-off.
        if fe and abs(self.E0) <= 1e-12 * case.solid.E * abs(self.A0):
            self.E0 = 0.0
        if self.E0 < 0 and not resume and self.rank == 0:  # not "unstrained": psi is below zero somewhere
            log.warning("%s: the initial strain energy E0 = %g is negative: psi is below zero somewhere (is psi(I) "
                        "not 0? a missing -3, say), so energy_ratio (E/E0) is NaN throughout", case.name, self.E0)
        elif not self.E0 > 0 and not resume and self.rank == 0:
            so = case.solid
            state = ("run_case's initial" if self._caller_initial is not None else f"solid.initial = {so.initial!r}"
                     + (f", solid.compression = {so.compression:g}" if so.initial != "none" else ""))
            log.warning("%s: the initial strain energy E0 = %g: the solid starts unstrained (%s) and the fluid at "
                        "rest, so nothing will move, and energy_ratio (E/E0) is NaN throughout%s", case.name, self.E0,
                        state, "; the built-in states deform the disk of solid.centre and solid.radius, which may "
                        "miss a mesh of your own" if so.shape == "mesh" and self._caller_initial is None else "")
        if self.rank == 0 and case.output.fields:  # also on a resume ([output] may change)
            self.fields_dir.mkdir(exist_ok=True)
        if resume:
            self._resume(*resumed)  # its last check (the series' length) before anything is written
        else:
            if self.rank == 0:  # the set-up has succeeded: an earlier run's output goes
                if (self.out / "series.csv").exists():
                    log.info("%s: %s held an earlier run's output: replaced (%s)", case.name, self.out,
                             earlier_run(self.out, _physics(case, self.material, self._caller_initial)))
                _clear_outputs(self.out)
            self._start(X0)
        if self.rank == 0:  # the folder is this run's from here on
            record = cfg.dumps(self.case, record=True)
            given = [k for k, v in (("material", self.material), ("initial", self._caller_initial)) if v is not None]
            if given:  # not in the file: its header's command alone would run another case
                head, rest = record.split("\n", 1)
                names = " and ".join(f"{k}=..." for k in given)
                record = (f"{head}\n# (with run_case(case, DIR, {names}, resume=True): this run's {' and '.join(given)} "
                          f"came from Python and {'are' if len(given) > 1 else 'is'} not in this file)\n{rest}")
            (self.out / "case.toml").write_text(record)

    # -- state -------------------------------------------------------------------------
    def _start(self, X0):
        if self.rank == 0:
            self.series = SeriesWriter(self.out / "series.csv", COLUMNS)
        first = self._row(0, 0.0, X0, self.E0, 0.0, 0.0, self.structure.newton_iterations, 0.0, 0.0, 0.0)
        self._write_row(first)
        snaps = [t for t in self.case.output.snapshot_times if t <= 0]
        if snaps:
            self._snapshot(0.0, X0, self.solver.v)
        self.pending_snaps = sorted(t for t in self.case.output.snapshot_times if t > 0)
        self.snapped_until = 0.0

    def _resumable(self):
        """The checkpoint's (structure state, the rest), if this run may resume from it."""
        mine, st = checkpoint.read(self.out, self.comm)
        then = str(st.get("case", ""))
        said = physics_changes(then, _physics(self.case, self.material, self._caller_initial))
        if then and said:
            old = _physics_values(then)  # a material or initial of the caller's: _physics names its type
            python = [k for k, mine, pattern in (("material", self.material, r'"\w+\(.*\)"'),
                                                 ("initial", self._caller_initial, r'"function\(.*\)"'))
                      if mine is None and re.fullmatch(pattern, old.get(f"solid.{k}", ""))]
            what = " and ".join({"material": "material", "initial": "initial state"}[k] for k in python)
            hint = (f"; its {what} came from Python: run_case(case, DIR, {', '.join(k + '=...' for k in python)}, "
                    f"resume=True)" if python else "")
            raise FsiError(f"--resume {self.out}: the checkpoint is of another case ({said}); resume with the "
                           f"case it was written with (only {RESUMABLE_CHANGES} may change){hint}")
        return mine, st

    def _resume(self, mine, st):
        s = self.solver
        self._check_checkpoint(st)
        s.v[...] = self.ns.local_part(st["v"]) if self.distributed else st["v"]  # the checkpoint's v is global
        s.X = st["X"].copy()
        s.t, s.step_index = float(st["t"]), int(st["step"])
        self.structure.set_state(mine)
        self.dissipated, self.rows, self.snapshots = float(st["dissipated"]), int(st["rows"]), int(st["snapshots"])
        self.E0, self.A0 = float(st["E0"]), float(st["A0"])
        self.checkpointed = s.step_index
        self._on_rank0(lambda: checkpoint.truncate_series(self.out / "series.csv", self.rows, COLUMNS))
        if self.rank == 0:
            self.series = SeriesWriter(self.out / "series.csv", COLUMNS, append=True)
            for pvd, name in ((self.pvd, "fluid_{:03d}.vti"), (self.membrane_pvd, "membrane_{:03d}.vtu")):
                if pvd.path.exists():
                    pvd.entries = [(float(t), f"fields/{name.format(k)}")
                                   for k, t in enumerate(st["snapshot_times"][: self.snapshots])]
        self.snap_times = list(st["snapshot_times"][: self.snapshots])
        # The dt its steps took.
        if "dt" in st:
            then_dt = float(st["dt"])
            if math.isclose(then_dt, self.dt, rel_tol=1e-12):  # an ulp off (another machine's auto dt):
                self.dt = then_dt  # the run's own, so the resume is bitwise the uninterrupted run
        else:  # an older fsi's checkpoint records none, but its steps took one all through
            k = int(st["step"])
            then_dt = float(st["t"]) / k if k else self.dt
            # t / k is that dt to an ulp or so: the dt itself is this run's, or the one the folder's
            # record (not yet rewritten) gives, whichever it is close to (the record's is kept
            # where a run at its end keeps its steps' dt, so a later resume stays bitwise).
            old = self._old_record
            for dt in (self.dt, None if old is None else time_step(old, self._dt_material)):
                if dt is not None and math.isclose(then_dt, dt, rel_tol=1e-9):
                    then_dt = dt
                    break
        # The requests not taken yet (a checkpoint of an older fsi: those after the last midpoint).
        self.snapped_until = float(st.get("snapped_until", s.t - 0.5 * then_dt))
        self.wall_before = float(st.get("wall_seconds", 0.0))  # older checkpoints: this part only
        self.pending_snaps = sorted(t for t in self.case.output.snapshot_times if t > self.snapped_until)
        old = self._old_record  # unreadable (its files moved, say): not known, not said
        missed = [] if old is None else [t for t in self.case.output.snapshot_times
                                         if t <= self.snapped_until and t not in old.output.snapshot_times]
        if missed and self.rank == 0:  # asked for now, but their time has passed
            log.warning("%s: output.snapshot_times %s are before the checkpoint (t = %.6e s): not taken by this "
                        "resume (a run afresh takes them)", self.case.name, missed, s.t)
        log.info("%s: resumed at step %d, t = %.6e s", self.case.name, s.step_index, s.t)
        since = (int(st.get("dt_since_step", 0)), float(st.get("dt_since_t", 0.0)))  # older checkpoints: 0
        if then_dt != self.dt:
            self._count_steps(s.step_index, s.t)
            if s.step_index < self.n_steps:
                log.info("%s: time.dt = %.6e s from here on (the checkpoint's steps took %.6e s)", self.case.name,
                         self.dt, then_dt)
                since = (s.step_index, s.t)
            else:  # no step left: the run's dt stays the one its steps took (its summary and record say so)
                self.dt = then_dt
                self.case = dataclasses.replace(self.case, time=dataclasses.replace(self.case.time, dt=then_dt))
        self._count_steps(*since)
        if s.step_index >= self.n_steps:
            log.info("%s: nothing to run: the checkpoint is at or past the end asked for (time.t_end = %.6e s, "
                     "time.max_steps = %d: step %d)", self.case.name, self.case.time.t_end,
                     self.case.time.max_steps, self.n_steps)

    def _as_it_ran(self):
        """For a resume hint: a checkpoint resumes on as many ranks as wrote it."""
        return f" (on {self.comm.size} MPI ranks, as it ran)" if self.comm.size > 1 else ""

    def _recorded_case(self):
        """The case of the folder's record (DIR/case.toml, as the checkpoint's run wrote it: a
        resume rewrites it after its set-up), or None if it cannot be read."""
        try:
            return cfg.load_case(self.out / "case.toml")
        except (FsiError, OSError):
            return None

    def _on_rank0(self, check):
        """Run ``check`` (a file check that raises FsiError) on rank 0, the one that writes, and
        raise its error on every rank: the others would otherwise go on into the run's
        collectives and be stopped only by the command line's abort, seconds later."""
        error = None
        if self.rank == 0:
            try:
                check()
            except FsiError as e:
                error = e
        error = self.comm.bcast(error, root=0)
        if error is not None:
            raise error

    def _count_steps(self, step, t):
        """n_steps (all the run's steps, capped by time.max_steps) and steps_to_end, for the
        present dt taken from ``step`` at time ``t`` on (0, 0 unless a resume changed the dt)."""
        self._dt_since = (step, t)
        self.n_steps = self.steps_to_end = step + int(math.ceil((self.case.time.t_end - t) / self.dt - 1e-9))
        if self.case.time.max_steps:
            self.n_steps = min(self.n_steps, self.case.time.max_steps)

    def _check_checkpoint(self, st):
        """The checkpoint's arrays fit this run and are finite, before any is used."""
        shapes = {"v": self.grid.vector_shape, "X": self.solver.X.shape}
        bad = [f"{k} has shape {np.shape(st[k])}, this run {shape}" for k, shape in shapes.items()
               if np.shape(st[k]) != shape]
        bad += [f"{k} is not finite" for k in ("v", "X", "t", "dissipated", "E0", "wall_seconds", "dt")
                if k in st and not np.all(np.isfinite(np.asarray(st[k], dtype=float)))]
        if not bad:
            bad += [f"{k} = {st[k]} is not a count" for k in ("step", "rows", "snapshots")
                    if not (np.ndim(st[k]) == 0 and float(st[k]).is_integer() and st[k] >= 0)]
        if bad:
            raise FsiError(f"--resume {self.out}: the checkpoint does not fit this run ({'; '.join(bad)}); "
                           f"start the case afresh (fsi run -o)")

    def write_checkpoint(self, structure_state=None):
        """The state after the last committed step; ``structure_state`` if the structure itself has
        moved on (a failed step solved it before the step was refused)."""
        s = self.solver
        state = self.structure.state() if structure_state is None else structure_state
        checkpoint.write(self.out, self.comm, state, v=self._global(s.v), X=s.X, t=s.t, step=s.step_index,
                         dissipated=self.dissipated, rows=self.rows, snapshots=self.snapshots, E0=self.E0,
                         A0=self.A0, snapshot_times=np.array(self.snap_times, dtype=float),
                         snapped_until=self.snapped_until, material=self.fingerprint, dt=self.dt,
                         reference=self.structure.reference_positions,
                         dt_since_step=self._dt_since[0], dt_since_t=self._dt_since[1],
                         case=_physics(self.case, self.material, self._caller_initial), wall_seconds=self._wall())
        self.checkpointed = s.step_index  # on file now (rank 0 wrote it or raised)

    def _wall(self) -> float:
        """The run's wall time so far, a resumed run's earlier parts included."""
        return self.wall_before + time.perf_counter() - self.wall0

    # -- output ------------------------------------------------------------------------
    def _global(self, x):
        """A grid field's global array on rank 0 (None elsewhere) from this rank's slab (collective
        when distributed); the field itself when serial."""
        if not self.distributed:
            return x
        parts = self.comm.gather(np.ascontiguousarray(x), root=0)
        return np.concatenate(parts, axis=np.ndim(x) - self.grid.dim) if self.rank == 0 else None

    def _row(self, step, t, X, E, kin, dissipated, iters, p_s, p_f, speed):
        E0, A0 = self.E0, self.A0
        area = self._enclosed(X)
        return {"step": step, "t": t, "strain_energy": E, "energy_ratio": E / E0 if E0 > 0 else math.nan,
                "kinetic_energy": kin, "dissipated": dissipated,
                "budget_error": (E + kin + dissipated - E0) / E0 if E0 > 0 else math.nan,
                "area": area, "area_drift": (area - A0) / A0, "max_speed": speed,
                "shape": shape_mode(X, self.structure.enclosing), "marker_gap": float(np.max(self._gaps(X))) / self.grid.h,
                "newton_iterations": iters, "power_structure": p_s,
                "power_fluid": p_f}

    def _write_row(self, row):
        if self.rank == 0:
            self.series.write(row)
        self.rows += 1

    def _snapshot(self, t, X, v):
        """What the figures need (npz) and the ParaView fields, at time t (collective)."""
        fe = isinstance(self.structure, FESolid)
        plot = self.structure.solid.plot_data() if fe and self.grid.dim == 2 else None
        k = self.snapshots
        if fe and self.case.output.fields:  # a file a snapshot: a resume rewrites only its own
            from fsi.solid.output import SolidOutput

            with SolidOutput(self.structure.solid, self.fields_dir / f"solid_{k:03d}.xdmf") as out:
                out.write(t)
        self.snapshots += 1
        self.snap_times.append(t)
        if self.distributed:  # the slabs' velocity and vorticity gathered on rank 0
            vort = self._global(self.ns.vorticity(v))
            v = self._global(v)
        if self.rank != 0:
            return
        if not self.distributed:
            vort = self.ns.vorticity(v)
        # The files' point data and the plots' speed on the nodes: the staggered scheme's face
        # and edge values averaged there. The snapshot keeps the scheme's own velocity too
        # (component i at (m + offsets[i]) h), for analyses on the scheme's grid.
        ops = self.ns.ops
        v_nodes = ops.at_nodes(v, ops.offsets)
        vort = ops.at_nodes(vort.reshape((-1,) + v.shape[1:]), ops.vorticity_offsets()).reshape(vort.shape)
        arrays = {"t": t, "markers": X, "speed": np.sqrt(np.sum(v_nodes * v_nodes, axis=0)), "vorticity": vort,
                  "velocity": v, "offsets": ops.offsets, "h": self.grid.h}
        if plot is not None:
            arrays.update(points=plot["points"], triangles=plot["triangles"], von_mises=plot["von_mises"])
        save_snapshot(self.out / f"snapshot_{k:03d}.npz", **arrays)
        if self.case.output.fields:
            name = f"fluid_{k:03d}.vti"
            write_vti(self.fields_dir / name, self.grid, {"velocity": v_nodes, "vorticity": vort})
            self.pvd.add(t, f"fields/{name}")
            if not fe:  # the membrane's curve, its markers in order
                name = f"membrane_{k:03d}.vtu"
                write_curve(self.fields_dir / name, X)
                self.membrane_pvd.add(t, f"fields/{name}")

    # -- guards ------------------------------------------------------------------------
    def _smaller_dt(self, factor):
        """A time step to suggest: dt / factor, and no more than the stability estimate's."""
        return min(self.dt / factor, 0.6 * stable_dt(self.case, self._dt_material))

    def _check(self, rep, where):
        """Stop with the step, the time, the quantity and a smaller dt when a run goes wrong."""
        dt, h = self.dt, self.grid.h
        E = self.structure.energy()
        if not all(math.isfinite(x) for x in (E, rep.kinetic, rep.max_speed)):
            raise _located(where, f"the solution is no longer finite (strain energy {E:.3e}, "
                           f"kinetic energy {rep.kinetic:.3e}); the run is unstable: "
                           f"try time.dt = {self._smaller_dt(4):.3e}")
        cfl = rep.max_speed * dt / h
        if cfl > self.case.time.cfl_limit:
            raise _located(where, f"max|v| dt/h = {cfl:.3g} exceeds time.cfl_limit = "
                           f"{self.case.time.cfl_limit}; the run is unstable: "
                           f"try time.dt = {self._smaller_dt(4):.3e}")
        gaps = self._gaps(self.solver.X_half)
        excess = gaps / self.max_gap
        if np.max(excess) > 1:
            k = np.argmax(excess)
            raise _located(where, f"neighbouring markers are {gaps[k] / h:.4g} h apart (more than "
                           f"{self.max_gap[k] / h:.4g} h: the leak guard's {self.marker_gap:g} h (ib.max_marker_gap) "
                           f"or twice the pair's initial gap): fluid leaks through the boundary; use a "
                           f"finer solid.spacing, or a smaller time.dt = {self._smaller_dt(2):.3e} "
                           f"if the boundary is being torn")

    def _enclosed(self, X):
        """The series' area: enclosed by the boundary in 2D, its volume in 3D."""
        return enclosed_measure(X, self.structure.enclosing)

    def _gaps(self, X):
        return np.linalg.norm(X[self.pairs[:, 0]] - X[self.pairs[:, 1]], axis=1)

    def close(self):
        """Free the folder's lock and the series file (execute ends with it; for a Run made but not
        executed, ``with Run(case, out) as run:`` calls it at the block's end)."""
        if self.rank == 0:
            if getattr(self, "series", None) is not None:
                self.series.close()
            unlock_folder(self.out)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- the loop ----------------------------------------------------------------------
    def execute(self) -> dict:
        s, dt, case = self.solver, self.dt, self.case
        if self.rank == 0:
            log.info("%s: n=%d dt=%.3e s (%d steps), %d markers, E0=%.6e", case.name, case.fluid.n, dt,
                     self.n_steps, len(s.X), self.E0)
        stop = {}
        restore_signals = note_signals(stop)
        progress = _Progress(case.name, s.t + (self.n_steps - s.step_index) * dt, case.output.progress_seconds,
                             self.rank)
        t_start, ratio, last = s.t, math.nan, None
        where = f"{case.name}: step {s.step_index + 1}, t = {s.t + 0.5 * dt:.6e} s"  # the step under way
        try:
            while s.step_index < self.n_steps:
                n = s.step_index + 1
                t_half = s.t + 0.5 * dt
                where = f"{case.name}: step {n}, t = {t_half:.6e} s"
                before = self.structure.state()  # the solve's memory at step n - 1, for a failure
                try:
                    rep = s.step(dt, check=lambda r: self._check(r, where))
                except MaterialDomainError as e:  # not the step's size: where the motion went
                    raise MaterialDomainError(f"{where}: {e}; the solid's motion took it there: give psi a wider "
                                              f"domain (Gent's Jm, say), or start it less deformed") from e
                except SolidSolveError as e:
                    raise SolidSolveError(f"{where}: {e}; if the boundary moved too far in one step, "
                                          f"try time.dt = {self._smaller_dt(2):.3e}") from e
                except InstabilityError as e:
                    if getattr(e, "where", None) == where:  # the check's own, which says where already
                        raise
                    raise InstabilityError(f"{where}: {e}; the run is unstable: try time.dt = "
                                           f"{self._smaller_dt(4):.3e}") from e
                E = self.structure.energy()
                row = self._row(n, t_half, s.X_half, E, rep.kinetic, self.dissipated + 0.5 * dt * rep.dissipation,
                                self.structure.newton_iterations, rep.power_structure, rep.power_fluid, rep.max_speed)
                self.dissipated += dt * rep.dissipation
                ratio = row["energy_ratio"]
                if n % case.output.series_every == 0 or n == self.steps_to_end:  # the end is always a row
                    self._write_row(row)
                last = (t_half, s.X_half, rep.v_half)
                if self.pending_snaps and t_half >= self.pending_snaps[0]:
                    self._snapshot(*last)
                    while self.pending_snaps and t_half >= self.pending_snaps[0]:
                        self.pending_snaps.pop(0)
                self.snapped_until = t_half  # every request up to here is taken
                every = case.output.checkpoint_every
                if every and n % every == 0:
                    self.write_checkpoint()
                progress.update(n, t_half, t_start, ratio)
                # A signal is honoured between steps, so the checkpoint is of a whole step.
                # After the last step the run ends anyway: its end (snapshots at t_end) is taken.
                signum = self.comm.allreduce(int(stop.get("sig", 0)), op=_max_op())
                if signum and n < self.n_steps:
                    self.write_checkpoint()
                    raise Interrupted(f"{case.name}: stopped by {signal.Signals(signum).name} after step {n} "
                                      f"(t = {s.t:.6e} s); checkpoint written; continue with --resume {self.out}"
                                      f"{self._as_it_ran()}",
                                      EXIT_STATUS[signum])
            # Snapshots asked for between the last step's midpoint and t_end (t_end itself, often)
            # show that step, at its midpoint time, as every snapshot does (the solid is solved
            # there). A run cut short by time.max_steps leaves them to its resume's steps, which
            # take them where the uninterrupted run does.
            end = s.t * (1 + 1e-12)
            if s.step_index >= self.steps_to_end:
                if last is not None and self.pending_snaps and self.pending_snaps[0] <= end:
                    self._snapshot(*last)
                    self.pending_snaps = [t for t in self.pending_snaps if t > end]
                self.snapped_until = max(self.snapped_until, end)
            self.write_checkpoint()
            summary = self._summary()  # the end's writes, too, fail as the steps' do
        except (InstabilityError, SolidSolveError) as e:
            self.write_checkpoint(before)  # the last good state: the failed step was not committed
            # A checkpoint resumes on as many ranks as wrote it: the command says so.
            launch = f"mpirun -n {self.comm.size} " if self.comm.size > 1 else ""
            again = (f"; go on from it with a smaller time step: {launch}fsi run {self.out / 'case.toml'} --resume "
                     f"{self.out} --set time.dt=..." if "try time.dt" in str(e) else "")
            raise type(e)(f"{e}\n(output so far and a checkpoint of step {s.step_index} are in {self.out}{again})") from e
        except OSError as e:  # a full disk, a quota: no new checkpoint (it would fail too)
            kept = (f"and its checkpoint of step {self.checkpointed}; make room and continue with --resume "
                    f"{self.out}{self._as_it_ran()}" if self.checkpointed is not None else
                    "(no checkpoint yet: run it again)")
            raise FsiError(f"{where}: writing the output failed ({e}); what was written stays in {self.out}, "
                           f"{kept}") from e
        finally:
            restore_signals()
            self.close()  # the run's writes are done (a failed set-up frees the folder in __init__)
        # A part that took no step (a resume already at its end) gives the series' last E/E0.
        progress.update(s.step_index, s.t, t_start, ratio if math.isfinite(ratio) or not summary
                        else summary["ratio_end"], force=True)
        return summary

    def _summary(self) -> dict:
        s, fl = self.solver, self.case.fluid
        summary = None
        if self.rank == 0:
            d = read_series(self.out / "series.csv")
            t, r = d["t"], d["energy_ratio"]
            summary = {
                "name": self.case.name, "n": fl.n, "dt": self.dt, "steps": s.step_index, "markers": len(s.X),
                "dt_since_step": self._dt_since[0],  # 0; or where a resume changed dt: the earlier steps took another
                "E0": self.E0, "period": oscillation_period(t, d["shape"]),
                "ratio_028ms": ratio_at(0.28e-3, t, r),
                "ratio_end": float(r[-1]),
                "area_drift_end": float(d["area_drift"][-1]),  # at the last row's time, as ratio_end
                "wall_seconds": self._wall(),
            }
            (self.out / "summary.toml").write_text("".join(f"{k} = {cfg._toml_value(v)}\n" for k, v in summary.items()))
        return self.comm.bcast(summary, root=0)


# What a run writes in its folder (run.log is fsi study's): a fresh run removes an earlier
# run's, whose checkpoint a --resume would take up and whose snapshots and summary would be
# read as the new run's.
_RECORDS = ("case.toml", "run.log")  # written beside the outputs (run.log by a study)
_OUTPUTS = re.compile(r"(checkpoint\.npz(\.tmp)?|summary\.toml|series\.csv|(fluid|membrane)\.pvd|snapshot_\d{3,}\.npz"
                      r"|fields/(fluid_\d{3,}\.vti|membrane_\d{3,}\.vtu|solid_\d{3,}\.(xdmf|h5)))")
# The VTX folders beside the XDMF files where dolfinx has ADIOS2 (fsi.solid.output).
_OUTPUT_FOLDERS = re.compile(r"fields/solid_\d{3,}_(displacement|cells|cauchy_stress|von_mises)\.bp")


def _clear_outputs(out: Path):
    for path in [*out.glob("*"), *out.glob("fields/*")]:
        name = path.relative_to(out).as_posix()
        if path.is_file() and _OUTPUTS.fullmatch(name):
            path.unlink()
        elif path.is_dir() and _OUTPUT_FOLDERS.fullmatch(name):
            shutil.rmtree(path)


# The run's guards: they stop a run, never change its results, so a resume may change them.
_GUARDS = ("ib.max_marker_gap", "time.cfl_limit")
# The time step: a resume may change it (the steps after the checkpoint take the new one; the
# scheme is one-step, its state v^n and X^n).
_STEP = ("time.dt", "time.safety")


def _physics(case: cfg.Case, material=None, initial=None) -> str:
    """The case's values that a resumed run must share with the checkpoint's (all but the run's
    length, its output and its guards: :func:`_physics_values`), as ``section.key = value``
    lines; a material of the caller's own is named in solid.material's place."""
    d = cfg.case_to_dict(case)
    d.pop("output")
    d["solid"] = cfg.absolute_files(d["solid"])  # the record's paths (cfg.dumps), from any folder
    if material is not None:
        d["solid"]["material"] = f"{type(material).__name__}({getattr(material, 'name', '')})"
    if callable(initial):  # the caller's own (one a case file names is its name there)
        d["solid"]["initial"] = f"function({getattr(initial, '__name__', '')})"
    for key in ("material", "initial"):  # a file's own by its name alone: a resume may be run from
        if is_reference(d["solid"][key]):  # another folder (the material's fingerprint guards the energy)
            d["solid"][key] = "file.py:" + d["solid"][key].rpartition(":")[2]
    d["time"] = {k: v for k, v in d["time"].items() if k not in ("t_end", "max_steps")}
    return "\n".join(f"{sec}.{k} = {cfg._toml_value(v)}" for sec, vals in d.items() if isinstance(vals, dict)
                     for k, v in vals.items())


def earlier_run(out, physics, how=None) -> str:
    """What --resume would have done with the earlier run in ``out`` (said when -o replaces it),
    for a run of the case whose :func:`_physics` is ``physics``: kept it (finished), continued it
    (its checkpoint), or refused it (another case: the checkpoint's own record says). ``how``:
    the resume's words (a study's is its --resume flag), else ``--resume out``."""
    out = Path(out)
    how = how or f"--resume {out}"
    try:
        with np.load(out / checkpoint.NAME) as z:
            then = str(z["case"])
    except (OSError, KeyError, ValueError):
        return "it left no checkpoint to resume from"
    said = physics_changes(then, physics)
    if said:
        return f"it was another case ({said}): {how} would have refused it"
    done = (out / "summary.toml").exists()
    return f"{'it had finished; ' if done else ''}{how} would have {'kept' if done else 'continued'} it"


RESUMABLE_CHANGES = ("time.t_end, time.max_steps, the time step (time.dt, time.safety), the guards "
                     "ib.max_marker_gap and time.cfl_limit, and [output]")


def physics_changes(then: str, now: str) -> str:
    """What differs between two :func:`_physics` texts ("key: old then, new now, ..."; "": nothing),
    the time step aside. A key an older fsi did not write (solid.params, say) is no change where
    ``now`` has its default."""
    old, new = _physics_values(then), _physics_values(now)
    for k in _STEP:
        old.pop(k, None), new.pop(k, None)
    if "solid.mesh_file" in old:  # an older fsi's, relative to the folder it ran from (this one)
        path = tomllib.loads(f"v = {old['solid.mesh_file']}")["v"]
        old["solid.mesh_file"] = cfg._toml_value(cfg.absolute_files({"mesh_file": path})["mesh_file"])
    # An older fsi kept a built-in's optional params at their defaults: this one drops them.
    with contextlib.suppress(KeyError, tomllib.TOMLDecodeError):  # none recorded: nothing to drop
        value = tomllib.loads(f"m = {old['solid.material']}\nv = {old['solid.params']}")
        old["solid.params"] = cfg._toml_value(cfg.without_defaults(value["m"], value["v"]))
    default = _physics_values(_physics(cfg.Case()))
    diff = sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k)
                  and not (k not in old and new.get(k) == default.get(k)))
    return ", ".join(f"{k}: {old.get(k, 'none')} then, {new.get(k, 'none')} now" for k in diff)


def _physics_values(text: str) -> dict:
    """{section.key: value} of a :func:`_physics` text (a checkpoint's, maybe an older fsi's),
    without the guards."""
    pairs = (line.split(" = ", 1) for line in text.splitlines() if " = " in line)
    return {k: v for k, v in pairs if k not in _GUARDS}


def _max_op():
    from mpi4py import MPI

    return MPI.MAX


def run_case(case: cfg.Case, outdir, comm=None, resume: bool = False, material=None, initial=None) -> dict:
    """Run (or with ``resume``, continue) a case in ``outdir``; returns the summary. ``material``:
    your own for the FE solid instead of the case's solid.material, in any form solid.material
    takes (a function psi(F), a Material, a Material subclass made with E and nu, or
    "file.py:name"); solid.E and solid.nu then only set the auto
    time step (the solid's wave speed sqrt(E / rho)): give its small-strain values there.
    ``initial``: a function u(X) of your own (the reference boundary points (M, dim) to their
    displacements) instead of the case's solid.initial."""
    try:
        return Run(case, outdir, comm, resume=resume, material=material, initial=initial).execute()
    finally:  # a failed run too: its --resume, from another process, must find the folder free
        if isinstance(outdir, (str, os.PathLike)):
            unlock_folder(outdir)

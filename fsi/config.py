"""A case: frozen dataclasses, one per case-file section, validated on construction.

A case file is TOML in CGS units (cm, g, s) with the sections ``[fluid]``, ``[solid]``,
``[ib]``, ``[time]``, ``[output]`` and a top-level ``name``. Unknown keys are refused (with
the closest known key suggested); every value is range-checked before any work starts, and
every error is a :class:`fsi.errors.ConfigError` naming ``section.key`` and the value.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import tomllib
import typing
from dataclasses import dataclass, field, fields

from fsi.errors import ConfigError
from fsi.ib import KERNELS as _KERNEL_REGISTRY
from fsi.user_code import is_reference

KERNELS = tuple(_KERNEL_REGISTRY)
SCHEMES = ("collocated", "staggered")
# The built-in materials, each with the solid.params it takes besides solid.E and solid.nu
# (required, optional): the names of its __init__'s keywords (fsi.solid.materials).
MATERIALS = {"neo-hookean": ((), ()), "saint-venant-kirchhoff": ((), ()), "mooney-rivlin": ((), ("c01_fraction",)),
             "holzapfel-gasser-ogden": (("k1", "k2", "fibres"), ("dispersion", "tension_only", "isochoric"))}
# A starting point for the required ones, as a case file spells it (the README's collagen fibres).
PARAMS_EXAMPLE = {"holzapfel-gasser-ogden": "{k1 = 5e6, k2 = 10.0, fibres = [[1, 1], [1, -1]]}"}
INITIAL_STATES = ("seed", "ellipse", "uniform", "none")
# 3D starting points (`fsi case ball`, `fsi case cylinder`; demos/ball_3d.py runs the ball): case
# I's water and collagen (Table 1) in the 1 cm box, squeezed 10% along x2; a 32^3 grid (the
# solid's boundary at 0.7 h: the 3D marker count grows as 1/h^2) shows the dynamics in minutes.
_SOLID_3D = {"centre": [0.5, 0.5, 0.5], "radius": 0.2, "E": 2.138e7, "nu": 0.27, "initial": "ellipse",
             "compression": 0.1, "spacing": 0.7}
TEMPLATES = {shape: {"name": shape, "fluid": {"n": 32, "dim": 3, "density": 0.9969, "viscosity": 0.008911},
                     "solid": {"shape": shape, **_SOLID_3D}, "time": {"t_end": 0.3e-3},
                     "output": {"snapshot_times": [0.0, 0.1e-3, 0.2e-3, 0.3e-3]}}
             for shape in ("ball", "cylinder")}


def _fail(section, key, value, allowed):
    name = f"{section}.{key}" if section else key  # the case's top-level keys have no section
    raise ConfigError(f"{name} = {value!r} is invalid: {allowed}")


def _check(cond, section, key, value, allowed):
    if not cond:
        _fail(section, key, value, allowed)


def _finite(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


class _Section:
    """Validation shared by the sections: types first, then each section's ranges."""

    SECTION = ""

    def __new__(cls, *args, **kwargs):  # FluidConfig(nn=32) from Python: named as a case file's key is
        known = [f.name for f in fields(cls)]
        for k in kwargs:
            if k not in known:
                _unknown(k, known, f"{cls.SECTION}.")
        return super().__new__(cls)

    def __post_init__(self):
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            value = getattr(self, f.name)
            want = hints[f.name]
            value = _coerce(self.SECTION, f.name, value, want)
            object.__setattr__(self, f.name, value)
        self.validate()

    def validate(self):  # pragma: no cover - every section overrides
        pass


def params_problem(params, builtin=None, given=()):
    """What is wrong with solid.params ``params`` (None: nothing): E or nu among them; for the
    built-in material ``builtin``, a name it does not take, or one it needs that neither they
    nor ``given`` (other keywords it is made with) hold. One check for the case and for
    fsi.solid.materials alike."""
    if set(params) & {"E", "nu"}:
        return "E and nu are solid.E and solid.nu (they set the auto time step too); give them there"
    if builtin is None:
        return None
    required, optional = MATERIALS[builtin]
    takes = required + optional
    unknown = sorted(set(params) - set(takes))
    if unknown:
        close = [m for k in unknown for m in difflib.get_close_matches(k, takes, n=1)]
        hint = f"; did you mean {', '.join(repr(m) for m in close)}?" if close else ""
        return (f"{builtin!r} takes {', '.join(takes)} there (besides solid.E and solid.nu), not {', '.join(unknown)}"
                f"{hint}" if takes else
                f"{builtin!r} takes solid.E and solid.nu alone (solid.params are for "
                f"{', '.join(m for m in MATERIALS if any(MATERIALS[m]))} or your own material, "
                f'solid.material = "file.py:name")')
    missing = [k for k in required if k not in params and k not in given]
    if missing:
        example = f"; e.g. params = {PARAMS_EXAMPLE[builtin]}" if builtin in PARAMS_EXAMPLE else ""
        return f"{builtin!r} needs {', '.join(missing)} there (it takes {', '.join(takes)}){example}"
    return None


def without_defaults(builtin, params) -> dict:
    """solid.params less the built-in material ``builtin``'s optional ones at their defaults (all
    of them for a material of your own: None)."""
    if builtin not in MATERIALS:
        return dict(params)
    import inspect

    from fsi.solid.materials import MATERIALS as CLASSES

    defaults = {k: p.default for k, p in inspect.signature(CLASSES[builtin]).parameters.items()
                if k in MATERIALS[builtin][1]}
    return {k: v for k, v in params.items() if not (k in defaults and v == defaults[k])}


def _param(v, depth):
    """A solid.params value as fsi keeps it (numbers as floats), or None if it is none: a number,
    a bool, or a nonempty list of them ``depth`` deep (a fibre direction, a list of those)."""
    if isinstance(v, bool):
        return v if depth == 2 else None  # a flag, not an entry of a list
    if _finite(v):
        return float(v)
    if depth and isinstance(v, (list, tuple)) and v:
        items = [_param(x, depth - 1) for x in v]
        if all(x is not None and not isinstance(x, bool) for x in items) and len({isinstance(x, list) for x in items}) == 1:
            return items
    return None


def _coerce(section, key, value, want):
    """Accept TOML's natural spellings (int for float, list for tuple); refuse the rest."""
    origin = typing.get_origin(want)
    if want is float:
        _check(_finite(value), section, key, value, "a finite number is required")
        return float(value)
    if want is int:
        _check(isinstance(value, int) and not isinstance(value, bool), section, key, value, "an integer is required")
        return value
    if want is bool:
        _check(isinstance(value, bool), section, key, value, "true or false is required")
        return value
    if want is str:
        _check(isinstance(value, str), section, key, value, "a string is required")
        return value
    if origin is tuple:
        _check(isinstance(value, (list, tuple)) and all(_finite(v) for v in value), section, key, value,
               "a list of finite numbers is required")
        return tuple(float(v) for v in value)
    if want is dict:  # solid.params: name = number, true/false, or a list of numbers (or of lists of them)
        _check(isinstance(value, dict) and all(isinstance(k, str) and k.isidentifier() and k.isascii() for k in value),
               section, key, value, "a table of parameter names (ASCII Python identifiers) to values is required")
        for k, v in value.items():
            _check(_param(v, 2) is not None, section, f"{key}.{k}", v,
                   "a finite number, true or false, or a list of numbers (or of lists of them) is required")
        return {k: _param(v, 2) for k, v in value.items()}
    if want == (float | str):  # dt: a number or "auto"
        if isinstance(value, str):
            _check(value == "auto", section, key, value, 'a positive number or "auto" is required')
            return value
        _check(_finite(value), section, key, value, 'a positive number or "auto" is required')
        return float(value)
    raise TypeError(f"no coercion for {want}")  # a programming error, not a user's


@dataclass(frozen=True)
class FluidConfig(_Section):
    """The periodic box and the fluid in it (seed section 2.3)."""

    SECTION = "fluid"
    n: int = 128
    length: float = 1.0
    dim: int = 2
    density: float = 1.0
    viscosity: float = 0.01
    scheme: str = "collocated"
    threads: int = 1

    def validate(self):
        s = self.SECTION
        _check(self.n >= 8 and self.n % 2 == 0, s, "n", self.n, "an even integer >= 8 is required")
        _check(self.dim in (2, 3), s, "dim", self.dim, "2 or 3 is allowed")
        _check(self.length > 0, s, "length", self.length, "a positive length (cm) is required")
        _check(self.density > 0, s, "density", self.density, "a positive density (g/cm^3) is required")
        _check(self.viscosity >= 0, s, "viscosity", self.viscosity, "a non-negative viscosity (g/(cm s)) is required")
        _check(self.scheme in SCHEMES, s, "scheme", self.scheme, f"one of {SCHEMES} is allowed")
        _check(self.threads >= 1, s, "threads", self.threads, "at least 1 thread")

    @property
    def h(self):
        return self.length / self.n


@dataclass(frozen=True)
class SolidConfig(_Section):
    """The immersed structure: an FE hyperelastic body (``kind = "fe"``) or a spring membrane.

    ``spacing`` is the boundary (marker) spacing in units of the grid spacing h;
    ``interior_spacing`` (also in h, 0 for a uniform mesh) grades the disk's mesh inwards. A
    cylinder (3D) of ``radius`` has its axis along x3 and ``length`` (cm), centred at ``centre``.
    ``initial`` picks the pre-deformation: the seed's ("seed", lambda = -compression only where
    |X2 - c2|/r >= 1/sqrt 2), the smooth ellipse ("ellipse", lambda everywhere), a uniform
    compression ("uniform", u = -compression (X - c)), none, or a function u(X) of your own
    ("file.py:name": the reference boundary points (M, dim) to their displacements).
    ``material``: a built-in's name, or your own ("file.py:name": a function psi(F), a Material,
    or a Material subclass, made with E and nu if it takes them); ``params``: the material's
    parameters besides E and nu (a table of numbers, flags and lists, ``{Jm = 5.0}``;
    ``--set solid.params.Jm=5``): keyword arguments of your own psi(F, ...) or subclass's
    __init__, or a built-in's (MATERIALS: mooney-rivlin's c01_fraction; holzapfel-gasser-ogden's
    k1 (dyn/cm^2), k2, fibres (unit reference directions, ``[[1, 1], [1, -1]]``), dispersion,
    tension_only).
    ``newton_rtol``: the solid's Newton stops when the out-of-balance interior forces are below
    it times the boundary reactions. Collagen case I, n = 128: 1e-6 moves E/E0 at 1 ms by 1e-6
    against 1e-8, at 3.6 instead of 4.1 iterations a step; 1e-4, at 2.4, by 6e-5, and case V's
    by 1.6e-3 (measured).
    The membrane (``kind = "membrane"``) is an ellipse of ``semi_axes`` with zero-rest-length
    springs of ``stiffness`` (force units).
    """

    SECTION = "solid"
    kind: str = "fe"
    shape: str = "disk"
    mesh_file: str = ""
    centre: tuple[float, ...] = (0.5, 0.5)
    radius: float = 0.2
    length: float = 0.5
    material: str = "neo-hookean"
    E: float = 2.138e7
    nu: float = 0.27
    degree: int = 1
    spacing: float = 0.5
    interior_spacing: float = 0.0
    initial: str = "seed"
    compression: float = 0.1
    reuse_jacobian: bool = False
    newton_rtol: float = 1e-6
    params: dict = field(default_factory=dict)
    stiffness: float = 1.0
    semi_axes: tuple[float, ...] = (0.35, 0.17857142857142858)

    def validate(self):
        s = self.SECTION
        _check(self.kind in ("fe", "membrane"), s, "kind", self.kind, '"fe" or "membrane" is allowed')
        _check(self.shape in ("disk", "ball", "cylinder", "mesh"), s, "shape", self.shape,
               '"disk", "ball", "cylinder" or "mesh" is allowed')
        _check(self.shape != "mesh" or self.mesh_file, s, "mesh_file", self.mesh_file,
               'a mesh file path is required when shape = "mesh"')
        _check(self.shape != "mesh" or os.path.isfile(self.mesh_file), s, "mesh_file", self.mesh_file,
               "an existing file is required (a relative path is from the current folder)")
        _check(len(self.centre) in (2, 3), s, "centre", self.centre, "2 or 3 coordinates are required")
        _check(self.radius > 0, s, "radius", self.radius, "a positive radius (cm) is required")
        _check(self.length > 0, s, "length", self.length, "a positive length (cm) is required")
        _check(self.shape == "cylinder" or self.length == SolidConfig.length, s, "length", self.length,
               f'the cylinder\'s length (along x3): solid.shape = "cylinder" only (this solid is a {self.shape})')
        _check(not self.interior_spacing or self.shape == "disk", s, "interior_spacing", self.interior_spacing,
               f'the disk\'s graded interior: solid.shape = "disk" only (a {self.shape} is meshed uniformly)')
        _check(self.material in MATERIALS or is_reference(self.material), s, "material", self.material,
               f"one of {tuple(MATERIALS)}, or your own as 'file.py:name' (a function psi(F) or a Material there)")
        _check(self.E > 0, s, "E", self.E, "a positive Young's modulus (dyn/cm^2) is required")
        _check(-1 < self.nu < 0.5, s, "nu", self.nu, "Poisson's ratio must lie in (-1, 0.5)")
        _check(self.degree in (1, 2), s, "degree", self.degree, "1 or 2 is allowed")
        _check(0 < self.spacing <= 1, s, "spacing", self.spacing,
               "the marker spacing (in grid spacings h) must lie in (0, 1]: coarser markers let fluid through")
        _check(self.interior_spacing == 0 or self.interior_spacing >= self.spacing, s, "interior_spacing",
               self.interior_spacing, "0 (uniform mesh) or at least the boundary spacing is required")
        _check(self.initial in INITIAL_STATES or is_reference(self.initial), s, "initial", self.initial,
               f"one of {INITIAL_STATES}, or your own as 'file.py:name' (a function u(X) there)")
        for key in ("material", "initial"):
            value = getattr(self, key)
            _check(not is_reference(value) or os.path.isfile(value.rpartition(":")[0]), s, key, value,
                   "an existing .py file is required (a relative path is from the current folder)")
            _check(not is_reference(value) or self.kind == "fe", s, key, value,
                   'your own is for an FE solid (solid.kind = "fe"); a membrane has its solid.stiffness and '
                   "starts as its solid.semi_axes' ellipse")
        _check(0 <= self.compression < 1, s, "compression", self.compression, "a value in [0, 1) is required")
        _check(not self.params or self.kind == "fe", s, "params", self.params,
               'parameters of an FE solid\'s material (solid.kind = "fe"); a membrane has its solid.stiffness')
        builtin = None if is_reference(self.material) else self.material  # your own's: when it is loaded
        problem = params_problem(self.params, builtin)
        _check(problem is None, s, "params", self.params, problem)
        if builtin is not None and self.params:  # their values: the material's own checks (k1 >= 0, ...)
            from fsi.solid.materials import make_material

            make_material(self.material, own=self.params, E=self.E, nu=self.nu)
            # An optional one at its default is dropped: the same case, written or not (a
            # resume, a study's kept case, compare cases by their records).
            object.__setattr__(self, "params", without_defaults(builtin, self.params))
        _check(0 < self.newton_rtol < 1, s, "newton_rtol", self.newton_rtol,
               "a tolerance in (0, 1): Newton stops when the interior residual is below it times the reaction")
        _check(self.stiffness > 0, s, "stiffness", self.stiffness, "a positive spring stiffness is required")
        _check(len(self.semi_axes) == 2 and min(self.semi_axes) > 0, s, "semi_axes", self.semi_axes,
               "two positive semi-axes are required (the spring membrane's ellipse, 2D)")
        for key in ("semi_axes", "stiffness"):  # the membrane's own: an FE solid would ignore them
            _check(self.kind == "membrane" or getattr(self, key) == getattr(SolidConfig, key), s, key,
                   getattr(self, key), f'the spring membrane\'s: solid.kind = "membrane" only (an FE solid\'s '
                                       f'shape is solid.shape, solid.radius and solid.length)')


@dataclass(frozen=True)
class IBConfig(_Section):
    """The bridge: Peskin's regularised delta function; facet sampling: boundary facets longer
    than ``sample_spacing`` grid spacings get bridge points that close the gap (fsi.ib.sampling;
    0: none); and the leak guard: a run stops when neighbouring markers are more than
    ``max_marker_gap`` grid spacings apart (or twice their initial gap, where the
    pre-deformation opened one; 0: 2 for a FE solid with facet sampling, else 1)."""

    SECTION = "ib"
    kernel: str = "peskin4"
    # 0: auto, 2 h for a FE solid with facet sampling (the collocated scheme's grid-scale boundary
    # noise stretches its marker spacing from h/2 to about h within 0.15 ms: 1 h stopped the
    # default case at step 236 of 987, measured; the samples keep bridge points within
    # sample_spacing along the facets), else 1 h (a membrane's markers are its only bridge points).
    max_marker_gap: float = 0.0
    # 3/4 h: above the meshes' own boundary spacing (h/2 by default, facets up to ~0.6 h), so only
    # facets the deformation stretched are sampled (measured: the seed's jump facets).
    sample_spacing: float = 0.75

    def validate(self):
        _check(self.kernel in KERNELS, self.SECTION, "kernel", self.kernel, f"one of {KERNELS} is allowed")
        # Points closer than h/10 are nothing a kernel (>= 3 h wide) tells apart, and their number
        # grows as 1/spacing (1e-9 filled 24 GB, and the kernel's OOM killer ended the run).
        _check(self.sample_spacing == 0 or self.sample_spacing >= 0.1, self.SECTION, "sample_spacing",
               self.sample_spacing, "0 (no facet sampling) or a distance of at least 0.1 grid spacings h: "
               "boundary facets longer than it get bridge points")
        _check(self.max_marker_gap >= 0, self.SECTION, "max_marker_gap", self.max_marker_gap,
               "0 (auto) or a positive distance in grid spacings h: neighbouring markers further apart stop the run")


@dataclass(frozen=True)
class TimeConfig(_Section):
    """Time stepping. ``dt = "auto"`` takes ``safety`` times the stability estimate."""

    SECTION = "time"
    t_end: float = 1e-3
    dt: float | str = "auto"
    safety: float = 0.6
    max_steps: int = 0
    cfl_limit: float = 1.0

    def validate(self):
        s = self.SECTION
        _check(self.t_end > 0, s, "t_end", self.t_end, "a positive end time (s) is required")
        _check(self.dt == "auto" or self.dt > 0, s, "dt", self.dt, 'a positive number or "auto" is required')
        _check(0 < self.safety <= 4, s, "safety", self.safety, "a factor in (0, 4] is required")
        _check(self.max_steps >= 0, s, "max_steps", self.max_steps, "0 (no limit) or a positive count")
        _check(0 < self.cfl_limit <= 2, s, "cfl_limit", self.cfl_limit,
               "the largest allowed max|v| dt / h, in (0, 2]: beyond it the run is stopped as unstable")


@dataclass(frozen=True)
class OutputConfig(_Section):
    """What a run writes: the series every ``series_every`` steps (and the last), snapshots (for
    the figures) and ParaView fields at ``snapshot_times`` (s), progress every
    ``progress_seconds``, a checkpoint every ``checkpoint_every`` steps (and at the end and on
    any failure)."""

    SECTION = "output"
    series_every: int = 1
    snapshot_times: tuple[float, ...] = (0.0, 0.07e-3, 0.14e-3, 0.28e-3, 0.56e-3, 1e-3)
    fields: bool = True
    progress_seconds: float = 2.0
    checkpoint_every: int = 200

    def validate(self):
        s = self.SECTION
        _check(self.series_every >= 1, s, "series_every", self.series_every, "a positive step count is required")
        _check(all(t >= 0 for t in self.snapshot_times), s, "snapshot_times", self.snapshot_times,
               "non-negative times (s) are required")
        _check(self.progress_seconds > 0, s, "progress_seconds", self.progress_seconds, "a positive interval")
        _check(self.checkpoint_every >= 0, s, "checkpoint_every", self.checkpoint_every,
               "0 (only at the end and on failure) or a positive step count")


SECTIONS = {"fluid": FluidConfig, "solid": SolidConfig, "ib": IBConfig, "time": TimeConfig, "output": OutputConfig}


@dataclass(frozen=True)
class Case:
    name: str = "case"
    fluid: FluidConfig = field(default_factory=FluidConfig)
    solid: SolidConfig = field(default_factory=SolidConfig)
    ib: IBConfig = field(default_factory=IBConfig)
    time: TimeConfig = field(default_factory=TimeConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self):
        _check(isinstance(self.name, str) and self.name.strip() and self.name.isprintable() and "/" not in self.name
               and self.name not in (".", "..") and len(self.name.encode()) <= 200, "", "name", self.name,
               "a non-empty printable string without '/', at most 200 bytes, is required (it names the case's "
               "folder in a study)")
        for key, cls in SECTIONS.items():
            value = getattr(self, key)
            if not isinstance(value, cls):
                raise ConfigError(f"Case({key}={value!r}): an fsi.config.{cls.__name__} is required, got "
                                  f"{type(value).__name__} (case_from_dict builds a case from dicts)")
        self._check_geometry()

    def _check_geometry(self):
        fl, so = self.fluid, self.solid
        _check(len(so.centre) == fl.dim, "solid", "centre", so.centre, f"{fl.dim} coordinates (fluid.dim) required")
        if so.kind == "membrane":
            _check(fl.dim == 2, "fluid", "dim", fl.dim, "the spring membrane is 2D only")
            reaches, size = [max(so.semi_axes)] * 2, ("semi_axes", so.semi_axes)
        else:
            shapes = ("disk", "mesh") if fl.dim == 2 else ("ball", "cylinder", "mesh")
            _check(so.shape in shapes, "solid", "shape", so.shape, f"one of {shapes} in {fl.dim}D")
            if so.material in MATERIALS and so.params:  # a built-in's parameters in this dimension
                from fsi.solid.materials import make_material

                problem = make_material(so.material, own=so.params, E=so.E, nu=so.nu).dimension_problem(fl.dim)
                _check(problem is None, "solid", "params", so.params, problem)
            # Per axis: a cylinder reaches its radius across x1, x2 and its half-length along x3.
            reaches = [so.radius, so.radius, so.length / 2] if so.shape == "cylinder" else [so.radius] * fl.dim
            size = ("length", so.length) if reaches[-1] > so.radius else ("radius", so.radius)
        extent = max(reaches)
        kernel = _KERNEL_REGISTRY[self.ib.kernel]
        _check(fl.scheme == "staggered" or not kernel.staggered_only, "ib", "kernel", self.ib.kernel,
               f'a composite B-spline kernel needs fluid.scheme = "staggered"; with "{fl.scheme}" use one of '
               f"{tuple(k for k, v in _KERNEL_REGISTRY.items() if not v.staggered_only)}")
        margin = kernel_margin(self)
        if so.kind == "fe" and so.shape == "mesh":  # not solid.radius's disk: the file's own extent, where
            # it is read (fsi.solid.load_mesh, against the box less this margin); the centre that
            # a built-in initial state deforms about, in the box
            _check(so.initial not in ("seed", "ellipse", "uniform") or all(0 <= c <= fl.length for c in so.centre),
                   "solid", "centre", so.centre, f"each coordinate must be in the box [0, {fl.length:g}] cm (the "
                   f"centre solid.initial = {so.initial!r} deforms about)")
            return
        # What sets each term, named: a centre is blamed only where some centre would do.
        reach = (f"the solid ({extent:g} cm from its centre: solid.{size[0]}{' / 2' * (size[0] == 'length')}) plus the "
                 f"{self.ib.kernel} kernel's margin of {margin:g} cm ({kernel.width / 2 + 1:g} h, h = fluid.length / "
                 f"fluid.n = {fl.length:g} / {fl.n})")
        if 2 * (extent + margin) > fl.length:  # the three that decide it, named together
            raise ConfigError(
                f"solid.{size[0]} = {size[1]!r}, fluid.n = {fl.n}, fluid.length = {fl.length:g}: the solid does not fit "
                f"in the box: {reach} on each side is {2 * (extent + margin):g} cm, wider than the box: it fits at no "
                f"solid.centre; give a smaller solid.{size[0]}, a larger fluid.length, or a larger fluid.n (a "
                f"thinner margin)")
        spans = [(e + margin, fl.length - e - margin) for e in reaches]
        where = ("in " + ", ".join(f"[{lo:g}, {hi:g}]" for lo, hi in spans) + " cm for x1, x2, x3 in turn"
                 if len(set(spans)) > 1 else f"in [{spans[0][0]:g}, {spans[0][1]:g}] cm")
        _check(all(lo <= c <= hi for c, (lo, hi) in zip(so.centre, spans)), "solid", "centre", so.centre,
               f"each coordinate must be {where}: {reach} must lie inside the box [0, {fl.length:g}]")

    def replace(self, **sections) -> "Case":
        return dataclasses.replace(self, **sections)


def kernel_margin(case: Case) -> float:
    """The kernel reaches width/2 cells beyond a marker (+1 for a staggered shift): the solid
    keeps that margin inside the box, so it never meets its own periodic image."""
    return (_KERNEL_REGISTRY[case.ib.kernel].width / 2 + 1) * case.fluid.h


# ---------------------------------------------------------------- reading and writing


def _unknown(key, known, where):
    close = difflib.get_close_matches(key, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else f"; known: {', '.join(sorted(known))}"
    raise ConfigError(f"unknown key '{where}{key}'{hint}")


def case_from_dict(data: dict) -> Case:
    """Build a validated case from nested dicts (as TOML gives)."""
    if not isinstance(data, dict):
        raise ConfigError(f"a case must be a table of sections, got {type(data).__name__}")
    sections = {}
    for key, value in data.items():
        if key == "name":
            continue
        if key not in SECTIONS:
            _unknown(key, list(SECTIONS) + ["name"], "")
        if not isinstance(value, dict):
            raise ConfigError(f"[{key}] must be a table of keys, got {value!r}")
        sections[key] = SECTIONS[key](**value)  # an unknown key is named there (_Section.__new__)
    return Case(name=data.get("name", "case"), **sections)


def parse_override(text: str) -> tuple[list[str], object]:
    """``section.key=value`` -> (path, value); the value is read as TOML, else as a string."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    path, raw = text.split("=", 1)
    keys = [k.strip() for k in path.split(".")]
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError as e:
        if raw and raw[0] in '[{"\'':  # meant as an array, a table or a quoted string: say why not
            raise ConfigError(f"--set {text!r}: {raw!r} is not a TOML value ({e})") from None
        value = raw  # a bare word: the string (--set solid.material=neo-hookean)
    return keys, value


def apply_overrides(data: dict, overrides) -> dict:
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for text in overrides or ():
        keys, value = parse_override(text)
        if len(keys) == 1 and keys[0] == "name":
            data["name"] = value
            continue
        if len(keys) not in (2, 3):
            raise ConfigError(f"--set {text!r}: expected section.key=value (or section.table.key=value)")
        data.setdefault(keys[0], {})
        if not isinstance(data[keys[0]], dict):
            raise ConfigError(f"--set {text!r}: the case's {keys[0]!r} is not a table of keys, got "
                              f"{data[keys[0]]!r} (a case file's [{keys[0]}] section)")
        if len(keys) == 3:  # one entry of a table-valued key: solid.params.Jm=5
            table = data[keys[0]].get(keys[1], {})
            if not isinstance(table, dict):
                raise ConfigError(f"--set {text!r}: {keys[0]}.{keys[1]} is not a table, got {table!r}")
            data[keys[0]][keys[1]] = {**table, keys[2]: value}
        else:
            data[keys[0]][keys[1]] = value
    return data


def load_case(path, overrides=()) -> Case:
    """Read a TOML case file (a malformed file is reported with its line and column)."""
    if not isinstance(path, (str, os.PathLike)):  # open(5) would read, and then close, file descriptor 5
        raise ConfigError(f"case file: a path is required, got {path!r} ({type(path).__name__})")
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        data = tomllib.loads(raw.decode("utf-8-sig"))  # a byte-order mark (some editors write one) is no error
    except FileNotFoundError:
        raise ConfigError(f"case file {str(path)!r} does not exist") from None
    except OSError as e:  # a folder, no permission
        raise ConfigError(f"case file {str(path)!r} cannot be read: {e.strerror}") from None
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        column = e.start - (raw.rfind(b"\n", 0, e.start) + 1) + 1
        raise ConfigError(f"case file {str(path)!r} is not UTF-8 text: byte 0x{raw[e.start]:02x} at line {line}, "
                          f"column {column}; save it as UTF-8") from None
    except tomllib.TOMLDecodeError as e:
        msg = str(e)
        if msg.endswith("(at end of document)"):  # an unclosed array or table: where the file ends
            lines = raw.split(b"\n")
            msg = msg[: -1] + f", line {len(lines)}, column {len(lines[-1]) + 1})"
        raise ConfigError(f"case file {str(path)!r} is not valid TOML: {msg}") from None
    return case_from_dict(apply_overrides(data, overrides))


def case_to_dict(case: Case) -> dict:
    out = {"name": case.name}
    for key in SECTIONS:
        out[key] = dataclasses.asdict(getattr(case, key))
    return out


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):  # numpy's too: numpy 2 writes np.float64(0.5) for repr, not TOML
        return repr(float(v))
    if isinstance(v, int):
        return repr(int(v))
    if isinstance(v, str):  # a TOML basic string: backslash, quote and control characters escaped
        return '"' + "".join("\\\\" if c == "\\" else '\\"' if c == '"' else
                             f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c for c in v) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (solid.params; its keys are identifiers)
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


# The first line of a run's record of its case (DIR/case.toml): fsi may rewrite such a file,
# never a case file of the user's own (fsi.cli).
RECORD_HEADER = "# fsi's record of the case as run: fsi run DIR/case.toml --resume DIR continues it"


def absolute_files(solid: dict) -> dict:
    """A solid section's files (solid.mesh_file; solid.material and solid.initial as "file.py:name")
    with absolute paths: a record read from another folder still finds them."""
    solid = dict(solid)
    if solid.get("mesh_file"):
        solid["mesh_file"] = os.path.abspath(solid["mesh_file"])
    for key in ("material", "initial"):
        if is_reference(solid.get(key)):
            path, _, name = solid[key].rpartition(":")
            solid[key] = f"{os.path.abspath(path)}:{name}"
    return solid


def dumps(case: Case, record: bool = False) -> str:
    """The case as TOML (``record``: headed as a run's record, its files' paths absolute);
    ``load_case`` reads it back to an equal case (a record: one that finds the same files)."""
    d = case_to_dict(case)
    if record:
        d["solid"] = absolute_files(d["solid"])
    lines = ([RECORD_HEADER] if record else []) + [f"name = {_toml_value(d.pop('name'))}"]
    for section, values in d.items():
        lines.append(f"\n[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"

"""The step's two non-FFT passes in C (``native.c``), built once and cached, called by ctypes.

numpy cannot fuse the ~70 elementwise passes of the stencil right-hand side, which made a step
2-3x its FFT floor; one fused C pass per substep (and one for the Fourier-space solve) brings it
near the floor. The library is compiled on first use with the system C compiler (``$CC``, else
``cc``; Debian's gcc, which scripts/setup.sh installs with g++) and cached as
``$XDG_CACHE_HOME/fsi/native-<hash>.so`` beside FFTW's wisdom, the hash covering the source, the
compiler and its flags: a changed source rebuilds, cases running side by side share one build
(written to a temporary file and renamed, so no one loads half a file). A build is marked
used each time it is loaded; one unused for STALE_DAYS days is removed when another is built.

The flags are portable on purpose (no ``-march=native``: a cache shared between machines must
not hold code another CPU cannot run; on x86-64 Linux the kernels carry AVX-512/AVX2/baseline
clones and the loader picks one at run time) and keep IEEE semantics (``-ffp-contract=off``: no
fused multiply-adds, so results do not depend on the CPU either). A first build takes a few
seconds.

Packaging note: ``native.c`` must ship beside this module (an editable install, as
scripts/setup.sh makes, has it; a wheel needs it listed as package data).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from fsi.fluid.fft import cache_dir, empty_block

SOURCE = Path(__file__).with_name("native.c")
SLAB_SOURCE = Path(__file__).with_name("native_slab.c")  # the distributed fluid's (includes native.c)
FLAGS = ("-O3", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno")

_c = ctypes
_ptr = _c.c_void_p


def compiler() -> list[str]:
    return shlex.split(os.environ.get("CC") or "cc")


def _build(src: Path, out: Path) -> None:
    cmd = compiler() + list(FLAGS) + [str(src), "-o", str(out)]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise RuntimeError(f"fsi.fluid needs a C compiler to build its kernels ({' '.join(cmd)!r} failed: "
                           f"{exc}); install gcc (scripts/setup.sh does) or set CC") from exc
    if res.returncode != 0:
        raise RuntimeError(f"building fsi.fluid's kernels failed: {' '.join(cmd)}\n{res.stderr}")


def _load(source: bytes, main: Path, prefix: str) -> ctypes.CDLL:
    """Build ``main`` (whose text and includes are ``source``) or take it from the cache."""
    try:
        version = subprocess.run(compiler() + ["--version"], capture_output=True, text=True).stdout
    except OSError:
        version = ""
    key = hashlib.sha256(b"\0".join([source, " ".join(compiler() + list(FLAGS)).encode(),
                                     version.encode(), os.uname().machine.encode()])).hexdigest()[:16]
    path = cache_dir() / f"{prefix}-{key}.so"
    for fresh in (False, True):
        try:
            if fresh or not path.exists():
                _build_into_cache(main, path, prefix)
                _prune(path.parent)
            lib = ctypes.CDLL(str(path))
            _touch(path)
            return lib
        except OSError:  # a damaged entry (say, a truncated copy) is built again, once
            if fresh:
                break
    return _build_private(main, prefix)  # a read-only or broken cache: a private build


STALE_DAYS = 30  # a cached build unused this long is removed when another is built
_ENTRY = re.compile(r"[a-z][a-z-]*-[0-9a-f]{16}\.so")


def _touch(path: Path) -> None:
    """Mark a cache entry used (its mtime: what _prune reads)."""
    try:
        os.utime(path)
    except OSError:  # a read-only cache
        pass


def _prune(folder: Path) -> None:
    """Remove the builds in ``folder`` that no process has loaded for STALE_DAYS days: every
    source version leaves its own, and nothing else would ever delete them. A process that has
    one loaded keeps it (Linux maps the file), and a still-wanted one is only rebuilt."""
    cutoff = time.time() - STALE_DAYS * 86400
    for entry in folder.iterdir():
        try:
            if _ENTRY.fullmatch(entry.name) and entry.stat().st_mtime < cutoff:
                entry.unlink()
        except OSError:  # removed meanwhile by another process, or not ours to remove
            pass


def _build_into_cache(main: Path, path: Path, prefix: str) -> None:
    # Written to a temporary file and renamed: processes building side by side never load half
    # a file, and the last rename wins with an equal build.
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{prefix}-", suffix=".so")
    os.close(fd)
    try:
        _build(main, Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _build_private(main: Path, prefix: str) -> ctypes.CDLL:
    """Build into a temporary folder, load, and delete the folder (the loaded library stays)."""
    folder = tempfile.mkdtemp(prefix=f"fsi-{prefix}-")
    try:
        path = Path(folder) / f"{prefix}.so"
        _build(main, path)
        return ctypes.CDLL(str(path))
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@functools.cache
def library() -> ctypes.CDLL:
    """The loaded kernels (built on first use in a process, or taken from the cache)."""
    lib = _load(SOURCE.read_bytes(), SOURCE, "native")
    lib.fsi_rhs.argtypes = [_c.c_int, _c.c_long, _c.c_int, _ptr, _c.c_long, _ptr, _ptr, _ptr,
                            _c.c_double, _c.c_double, _c.c_double, _c.c_double]
    lib.fsi_rhs.restype = None
    lib.fsi_step_sums.argtypes = [_c.c_int, _c.c_long, _ptr, _ptr, _ptr, _ptr]
    lib.fsi_step_sums.restype = None
    lib.fsi_solve_factors.argtypes = [_c.c_int, _ptr, _ptr, _ptr, _ptr, _c.c_double, _c.c_double, _ptr]
    lib.fsi_solve_factors.restype = None
    lib.fsi_solve_project.argtypes = [_c.c_int, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr]
    lib.fsi_solve_project.restype = None
    return lib


@functools.cache
def slab_library() -> ctypes.CDLL:
    """The slab kernels of the distributed fluid (``native_slab.c``, which includes ``native.c``;
    the cache key covers both sources), built and cached like :func:`library`."""
    lib = _load(SOURCE.read_bytes() + b"\0" + SLAB_SOURCE.read_bytes(), SLAB_SOURCE, "native-slab")
    lib.fsi_rhs_slab.argtypes = [_c.c_int, _c.c_long, _c.c_long, _c.c_int, _ptr, _ptr, _ptr, _ptr,
                                 _c.c_double, _c.c_double, _c.c_double, _c.c_double]
    lib.fsi_rhs_slab.restype = None
    lib.fsi_step_sums_slab.argtypes = [_c.c_int, _c.c_long, _c.c_long, _ptr, _ptr, _ptr, _ptr]
    lib.fsi_step_sums_slab.restype = None
    return lib


def _address(x):
    if x is None:
        return None
    if not (x.dtype == np.float64 and x.flags.c_contiguous):
        raise ValueError("native kernels need C-contiguous float64 arrays")  # a bug, not user input
    return x.ctypes.data


def rhs(out, u, w, f, a_v, c_nb, c_f, c_adv, staggered):
    """out_i = a_v u_i + c_nb sum_j (u_i(x+e_j) + u_i(x-e_j)) + c_f f_i + c_adv A_i(w), with
    A_i(w) = sum_j F_ij(x) w_i(x+e_j) - F_ij(x-e_j) w_i(x-e_j), F_ij(x) = w_j(x) + w_j(x+e_s),
    s = i (staggered) or j (collocated); see ``native.c``. All vector grid arrays (dim, n, ..., n),
    float64, C-contiguous, out overlapping none of the others; w and f may be None when their
    coefficient is 0."""
    library().fsi_rhs(out.ndim - 1, out.shape[-1], int(staggered), _address(out), out.shape[-1], _address(u),
                      _address(w), _address(f), a_v, c_nb, c_f, c_adv)
    return out


class SpectralBox:
    """A box of the spectral grid (the whole of it, or a rank's part) with its per-axis symbol
    tables, as the solve kernels read it: ``shape`` (dim,) of one component, ``tables[j]`` the
    (3, shape[j]) rows Re D_j, Im D_j, lambda_j over the box's indices along axis j.

    ``factors(q, scale)`` fills the per-mode factors (a, g) of the solve (``native.c``), and
    ``solve(U, factors)`` applies U <- P A^-1 U in place on a (dim,) + shape complex array.
    """

    def __init__(self, tables):
        self.tables = [np.ascontiguousarray(t, dtype=np.float64) for t in tables]
        self.dim = len(self.tables)
        self.shape = np.array([t.shape[1] for t in self.tables], dtype=np.int64)
        self.modes = int(np.prod(self.shape))
        lib = library()
        ptrs = [t.ctypes.data for t in self.tables] + [None] * (3 - self.dim)
        self._factors = functools.partial(lib.fsi_solve_factors, self.dim, self.shape.ctypes.data, *ptrs)
        self._solve = functools.partial(lib.fsi_solve_project, self.dim, self.shape.ctypes.data)
        self._ptrs = ptrs

    def empty_factors(self) -> np.ndarray:
        return empty_block([(2, self.modes)])[0]

    def factors(self, q, scale, out=None) -> np.ndarray:
        out = self.empty_factors() if out is None else out
        if out.shape != (2, self.modes) or not (out.dtype == np.float64 and out.flags.c_contiguous):
            raise ValueError("the factors array must be C-contiguous float64 of shape (2, modes)")  # a bug
        self._factors(q, scale, out.ctypes.data)
        return out

    def solver(self, U, factors):
        """The no-argument-bound kernel call for fixed U and factors (the step's hot path)."""
        return functools.partial(self._solve, U.ctypes.data, *self._ptrs, factors.ctypes.data)

    def step_solver(self, U, nu, scale):
        """The time step's solve on the fixed array U: a callable of dt doing U <- P A^-1 U scale,
        A = 1 - dt/2 nu L_h, whose per-mode factors are recomputed only when dt changes."""
        factors, last = self.empty_factors(), [None]
        kernel = self.solver(U, factors)

        def solve(dt):
            if dt != last[0]:
                self.factors(0.5 * dt * nu, scale, out=factors)
                last[0] = dt
            kernel()
        return solve

    def solve(self, U, factors):
        if not (U.dtype == np.complex128 and U.flags.c_contiguous and U.shape == (self.dim, *self.shape)):
            raise ValueError("native kernels need a C-contiguous complex128 array of the box's shape")
        self.solver(U, factors)()
        return U


def spectral_box(sym, index_ranges):
    """The :class:`SpectralBox` of the per-axis symbol table ``sym`` ((dim, 3, n)) restricted to
    ``index_ranges`` (one slice per axis; the serial box: ``slice(0, n)``, the last axis
    ``slice(0, n//2 + 1)``)."""
    return SpectralBox([sym[j][:, r] for j, r in enumerate(index_ranges)])


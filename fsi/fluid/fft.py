"""Real FFTs of vector fields on a periodic grid, by pyfftw (serial backend).

Plans are made once (FFTW_MEASURE by default) on buffers allocated once; FFTW's wisdom is
cached between runs in ``$XDG_CACHE_HOME/fsi/fftw_wisdom`` (``~/.cache/fsi`` by default), so a
second run with the same grid plans in milliseconds. Transforms are unnormalised: the caller
folds 1/N^d into its own Fourier-space multipliers, which costs nothing there.
"""

from __future__ import annotations

import math
import mmap
import os
import tempfile
from pathlib import Path

import numpy as np
import pyfftw

_PLANNER_EFFORTS = ("FFTW_ESTIMATE", "FFTW_MEASURE", "FFTW_PATIENT", "FFTW_EXHAUSTIVE")


_HUGE_PAGE = 2 << 20


def empty_block(shapes, dtype=np.float64) -> list[np.ndarray]:
    """New arrays of ``shapes``, back to back in one block of memory, each 64-byte aligned (FFTW's
    SIMD alignment). A block of 1 MB or more is its own anonymous mapping (unmapped with the
    last array), its arrays from a 2 MB boundary on, advised to the kernel as transparent huge
    pages: a step streams several MB through its buffers, and with 4 KB pages the TLB misses
    made the FFTs of a 2D n = 256 step ~10% slower (the step ~3%; measured)."""
    dtype = np.dtype(dtype)
    offsets, total = [], 0
    for shape in shapes:
        offsets.append(total)
        total += -(-math.prod(shape) * dtype.itemsize // 64) * 64
    if total >= _HUGE_PAGE // 2:
        length = -(-total // _HUGE_PAGE) * _HUGE_PAGE
        # Private (not shared with a forked child; and shared memory gets no huge pages).
        block = mmap.mmap(-1, length + _HUGE_PAGE, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
        raw = np.frombuffer(block, dtype=np.uint8)  # holds the mapping open
        start = -raw.ctypes.data % _HUGE_PAGE
        try:  # a hint (Linux): a kernel without transparent huge pages keeps 4 KB ones
            block.madvise(mmap.MADV_HUGEPAGE, start, length)
        except (AttributeError, OSError):
            pass
    else:
        raw = np.empty(total + 64, dtype=np.uint8)
        start = -raw.ctypes.data % 64
    return [raw[start + o:start + o + math.prod(shape) * dtype.itemsize].view(dtype).reshape(shape)
            for o, shape in zip(offsets, shapes)]


def cache_dir() -> Path:
    """fsi's cache: ``$XDG_CACHE_HOME/fsi`` (``~/.cache/fsi`` by default). Only hints live there
    (FFTW wisdom, the built native kernels): deleting it costs time, never correctness."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fsi"


def wisdom_path() -> Path:
    """Where FFTW's wisdom is cached (read each time a plan is made, never required)."""
    return cache_dir() / "fftw_wisdom"


def load_wisdom(path: Path) -> None:
    # Wisdom is a hint: a missing, foreign or corrupt file just means planning from scratch.
    try:
        parts = path.read_bytes().split(b"\0")
        if len(parts) == 3:
            pyfftw.import_wisdom(tuple(parts))
    except (OSError, ValueError, TypeError):
        pass


def save_wisdom(path: Path) -> None:
    # FFTW's wisdom strings are text, so NUL separates the three precisions. Written to a
    # temporary file and renamed: cases running side by side never read half a file.
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".wisdom-")
        with os.fdopen(fd, "wb") as fh:
            fh.write(b"\0".join(pyfftw.export_wisdom()))
        os.replace(tmp, path)
    except OSError:
        if tmp is not None and os.path.exists(tmp):  # a full disk, say: leave no litter
            os.unlink(tmp)
        # a read-only home costs planning time, not correctness


def check_planning(threads, planner_effort) -> None:
    """FFTW's planning options as every fsi transform takes them (ValueError naming the bad one)."""
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    if planner_effort not in _PLANNER_EFFORTS:
        raise ValueError(f"planner_effort must be one of {_PLANNER_EFFORTS}, got {planner_effort!r}")


class VectorFFT:
    """Batched real FFT over the spatial axes of arrays shaped ``(c, n, ..., n)``.

    ``spectral`` (complex, last axis n//2 + 1) is the buffer the plans work on, and
    ``physical`` (real, ``(c, n, ..., n)``) is a view of the same memory: fill ``physical``,
    call :meth:`forward` (in place: the spectrum overwrites it), work on ``spectral`` in place,
    then :meth:`backward` into any aligned array of the physical shape. ``physical`` is the
    padded layout of an in-place real FFT, grid lines ``row = 2 (n//2 + 1)`` doubles apart (not
    C-contiguous): one buffer instead of two keeps a 2D n = 256 step's arrays in the L2 cache.
    The backward transform destroys ``spectral`` (FFTW's c2r always may).
    """

    def __init__(self, shape, threads: int = 1, planner_effort: str = "FFTW_MEASURE"):
        check_planning(threads, planner_effort)
        shape = tuple(int(s) for s in shape)
        self.shape = shape
        self.spectral_shape = shape[:-1] + (shape[-1] // 2 + 1,)
        self.size = math.prod(shape[1:])  # points per component: the 1/N^d of the inverse
        self.spectral, = empty_block([self.spectral_shape], np.complex128)
        self.physical = self.spectral.view(np.float64)[..., :shape[-1]]
        self.row = 2 * self.spectral_shape[-1]
        axes = tuple(range(1, len(shape)))
        self._threads = int(threads)
        path = wisdom_path()
        load_wisdom(path)
        known = pyfftw.export_wisdom()
        # Planning with FFTW_MEASURE scribbles over both buffers: done here, before any data.
        self._forward = pyfftw.FFTW(self.physical, self.spectral, axes=axes, direction="FFTW_FORWARD",
                                    flags=(planner_effort,), threads=int(threads))
        self._backward = pyfftw.FFTW(self.spectral, self.empty_physical(), axes=axes, direction="FFTW_BACKWARD",
                                     flags=(planner_effort, "FFTW_DESTROY_INPUT"), threads=int(threads))
        # Also when the cache has no file yet: this process may hold the wisdom already.
        if pyfftw.export_wisdom() != known or not path.exists():
            save_wisdom(path)

    def plan_backward(self, out: np.ndarray, planner_effort: str = "FFTW_MEASURE"):
        """A backward transform ``spectral`` -> ``out`` planned now, for a fixed output (any
        strides, e.g. a view into a padded array). Returns the no-argument callable that runs it.
        Plan it before the buffers hold data: FFTW_MEASURE overwrites them."""
        path = wisdom_path()
        known = pyfftw.export_wisdom()
        plan = pyfftw.FFTW(self.spectral, out, axes=tuple(range(1, len(self.shape))),
                           direction="FFTW_BACKWARD", flags=(planner_effort, "FFTW_DESTROY_INPUT"),
                           threads=self._threads)
        if pyfftw.export_wisdom() != known:
            save_wisdom(path)
        return plan.execute

    def empty_physical(self, count: int | None = None):
        """A new array the backward plan can write into (same shape and SIMD alignment); with
        ``count``, a list of that many, in one block (see :func:`empty_block`)."""
        arrays = empty_block([self.shape] * (1 if count is None else count))
        return arrays[0] if count is None else arrays

    def forward(self) -> np.ndarray:
        """``spectral`` <- unnormalised DFT of ``physical``; returns ``spectral``."""
        self._forward.execute()
        return self.spectral

    def backward(self, out: np.ndarray) -> np.ndarray:
        """``out`` <- unnormalised inverse DFT of ``spectral`` (which is destroyed); returns out."""
        if self._backward.output_array is not out:
            self._backward.update_arrays(self.spectral, out)
        self._backward.execute()
        return out

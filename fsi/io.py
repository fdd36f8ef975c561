"""Output: the time series (CSV), figure snapshots (npz), fluid fields for ParaView (VTK).

Every row of the series is written whole and flushed, so a killed run leaves whole lines.
The solid writes its own fields (dolfinx owns that mesh: ``fsi.solid``); here is only what
needs no dolfinx.
"""

from __future__ import annotations

import base64
import csv
import io
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from fsi.errors import FsiError


def make_folder(path, flag="-o", own=lambda name: False) -> Path:
    """``-o``'s folder, made if missing, and known to be writable, with the files in it that
    ``own(name)`` says a run writes, appends to or removes (others, a README of the user's, are
    none of its business); an FsiError naming it and why it cannot be (an empty name, a file of
    that name, no permission) instead of an OSError's traceback after the set-up."""
    if not str(path).strip():
        raise FsiError(f"{flag} '': give a folder name (. for this one)")
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise FsiError(f"{flag} {path}: not a folder (a file of that name exists)") from None
    except OSError as e:
        raise FsiError(f"{flag} {path}: cannot make the folder: {e.strerror}") from None
    try:  # tried, not os.access: root passes that on a read-only or immutable folder
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        raise FsiError(f"{flag} {path}: cannot write there (no file can be made in it: {e.strerror})") from None
    for f in path.iterdir():
        try:
            if f.is_file() and own(f.name):
                open(f, "r+b").close()
        except OSError as e:
            raise FsiError(f"{flag} {path}: cannot write there ({f}: {e.strerror})") from None
    return path


LOCK = ".fsi.lock"
_LOCKS: dict[str, object] = {}  # folder -> its open lock file, while this process holds it


def unlock_folder(path) -> None:
    """Free :func:`lock_folder`'s lock on ``path`` (if this process holds it)."""
    f = _LOCKS.pop(os.path.abspath(path), None)
    if f is not None:
        f.close()


def lock_folder(path, flag="-o"):
    """Hold DIR/.fsi.lock while a run or a study writes in DIR: a second one into the same folder
    is refused, naming the first's pid, where both ran and each deleted or mixed the other's
    output. A POSIX record lock: freed when the process ends, however it ends, and the process's
    own (a Python session's run after a failed one there) never conflict. Held until
    :func:`unlock_folder` or the process's end."""
    import fcntl

    held = _LOCKS.get(os.path.abspath(path))
    try:
        same = held is not None and os.fstat(held.fileno()).st_ino == os.stat(Path(path) / LOCK).st_ino
    except (OSError, ValueError):  # the file gone, or the lock's closed
        same = False
    if same:  # this process's already: a second file would free both when either is closed (POSIX)
        return
    unlock_folder(path)  # one on a file since removed: its inode's lock is no other file's
    f = open(Path(path) / LOCK, "a+")
    try:
        fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # EACCES or EAGAIN: held by another process
        f.seek(0)
        pid = f.read().strip() or "?"
        f.close()
        raise FsiError(f"{flag} {path}: another fsi run or study is writing there (pid {pid}); wait for it "
                       f"to end, or give another folder") from None
    f.truncate(0)
    f.write(f"{os.getpid()}\n")
    f.flush()
    _LOCKS[os.path.abspath(path)] = f


class SeriesWriter:
    """Appends rows of named floats to ``series.csv``; one ``write`` call per line."""

    def __init__(self, path, columns, append=False):
        self.path = Path(path)
        self.columns = list(columns)
        self._fh = open(self.path, "a" if append else "w", newline="")
        if not append:
            self._fh.write(",".join(self.columns) + "\n")
            self._fh.flush()

    def write(self, row: dict):
        line = ",".join(_fmt(row[c]) for c in self.columns) + "\n"
        self._fh.write(line)
        self._fh.flush()

    def close(self):
        if not self._fh.closed:
            self._fh.close()


def _fmt(x):
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return repr(float(x))


def read_series(path) -> dict[str, np.ndarray]:
    """The series as columns of floats; a torn last line (a run still writing it) is left out."""
    with open(path, newline="") as fh:
        text = fh.read()
    rows = list(csv.reader(text[: text.rfind("\n") + 1].splitlines()))
    if not rows:
        raise FsiError(f"{path}: no header line (an empty series)")
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    data = np.array(body, dtype=float).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


def write_vti(path, grid, point_data: dict[str, np.ndarray]):
    """A VTK ImageData file (ParaView reads it) with scalar or vector point fields.

    Arrays are (n,)*dim scalars or (dim,)+(n,)*dim vectors in "ij" order; VTK wants x
    fastest, so they are transposed. 2D fields get a z extent of one point.
    """
    n, h, dim = grid.n, grid.h, grid.dim
    extent = f"0 {n - 1} 0 {n - 1} 0 {n - 1 if dim == 3 else 0}"
    parts = []
    for name, a in point_data.items():
        a = np.asarray(a, dtype=np.float64)
        if a.ndim == dim:  # scalar
            flat, ncomp = a.T.ravel(), 1
        else:  # vector: VTK wants 3 components
            comps = [a[i].T.ravel() for i in range(a.shape[0])]
            while len(comps) < 3:
                comps.append(np.zeros_like(comps[0]))
            flat, ncomp = np.column_stack(comps).ravel(), 3
        parts.append(_vtk_array(name, flat, ncomp))
    xml = (
        '<?xml version="1.0"?>\n<VTKFile type="ImageData" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n'
        f'<ImageData WholeExtent="{extent}" Origin="0 0 0" Spacing="{h} {h} {h}">\n'
        f'<Piece Extent="{extent}"><PointData>\n' + "\n".join(parts) + "\n</PointData></Piece>\n"
        "</ImageData>\n</VTKFile>\n"
    )
    Path(path).write_text(xml)


def _vtk_array(name, a, ncomp, kind="Float64", dtype="<f8"):
    raw = np.ascontiguousarray(a, dtype=dtype).tobytes()
    payload = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    return f'<DataArray type="{kind}" Name="{name}" NumberOfComponents="{ncomp}" format="binary">{payload}</DataArray>'


def write_curve(path, points: np.ndarray):
    """A VTK UnstructuredGrid file (.vtu; ParaView and meshio read it): the closed curve of line
    segments through ``points`` (M, dim) in their order, a membrane's markers."""
    X = np.asarray(points, dtype=float)
    M, dim = X.shape
    X3 = np.column_stack([X, np.zeros((M, 3 - dim))]) if dim < 3 else X
    ends = np.column_stack([np.arange(M), (np.arange(M) + 1) % M]).ravel()
    xml = (
        '<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n<UnstructuredGrid>\n'
        f'<Piece NumberOfPoints="{M}" NumberOfCells="{M}">\n'
        f'<Points>{_vtk_array("Points", X3, 3)}</Points>\n<Cells>'
        f'{_vtk_array("connectivity", ends, 1, "Int64", "<i8")}'
        f'{_vtk_array("offsets", 2 * np.arange(1, M + 1), 1, "Int64", "<i8")}'
        f'{_vtk_array("types", np.full(M, 3), 1, "UInt8", "u1")}</Cells>\n'  # 3: VTK_LINE
        "</Piece>\n</UnstructuredGrid>\n</VTKFile>\n"
    )
    Path(path).write_text(xml)


class PVDCollection:
    """A ParaView collection of time-stamped files (``*.pvd``), rewritten at each entry."""

    def __init__(self, path):
        self.path = Path(path)
        self.entries: list[tuple[float, str]] = []

    def add(self, t: float, filename: str):
        self.entries.append((t, filename))
        body = "\n".join(f'<DataSet timestep="{t!r}" file="{f}"/>' for t, f in self.entries)
        self.path.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                             f"<Collection>\n{body}\n</Collection>\n</VTKFile>\n")


def replace_file(path, data, tmp, fsync=False):
    """``data`` (bytes) written to ``tmp`` in one go, then renamed over ``path``: a reader never
    sees half a file. A write that fails (a full disk) removes ``tmp`` (half-written litter takes
    room) and raises one OSError naming ``path``. Files zipped by numpy are built in memory
    first (io.BytesIO) and passed here: numpy's ZipFile on a failing file raised a second time
    when it was collected."""
    path, tmp = Path(path), Path(tmp)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise OSError(e.errno, e.strerror, str(path)) from None
    os.replace(tmp, path)


def save_snapshot(path, **arrays):
    """An npz of what a figure needs at one time (plotting reads these, never the solver)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    replace_file(path, buf.getbuffer(), str(path) + ".tmp.npz")


def oscillation_period(t: np.ndarray, signal: np.ndarray) -> float:
    """The dominant period of a (damped) oscillation sampled at times t.

    The zero-padded spectrum's peak gives a first guess, refined by a least-squares fit of
    a e^{-g t} cos(w t + p) + c: zero crossings would be fooled by the faster wiggles riding
    on the collagen boundary's main shape mode. NaN when under two periods are seen.
    """
    from scipy.optimize import curve_fit

    t = np.asarray(t, dtype=float)
    s = np.asarray(signal, dtype=float)
    if len(t) < 8 or t[-1] <= t[0]:
        return math.nan
    tu = np.linspace(t[0], t[-1], len(t))
    su = np.interp(tu, t, s)
    su = su - su.mean()
    spec = np.abs(np.fft.rfft(su * np.hanning(len(su)), n=16 * len(su)))
    freqs = np.fft.rfftfreq(16 * len(su), d=tu[1] - tu[0])
    k = 1 + int(np.argmax(spec[1:]))
    f0 = freqs[k]
    if f0 * (t[-1] - t[0]) < 2:
        return math.nan

    def model(x, a, g, w, p, c):
        return a * np.exp(-g * x) * np.cos(w * x + p) + c

    guess = (np.max(np.abs(su)), 0.0, 2 * math.pi * f0, 0.0, np.mean(s))
    try:
        popt, _ = curve_fit(model, t - t[0], s, p0=guess, maxfev=20000)
    except RuntimeError:
        return float(1 / f0)
    w = abs(popt[2])
    # A fit that wandered to another mode is not trusted: keep the spectral estimate.
    return float(2 * math.pi / w if abs(w / (2 * math.pi * f0) - 1) < 0.25 else 1 / f0)

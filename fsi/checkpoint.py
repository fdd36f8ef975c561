"""Checkpoints: the whole state of a run in one file, written atomically.

The file (``checkpoint.npz`` in the run's folder) holds the fluid velocity, the marker
positions, each rank's solid state, the step and time, the running sums and the number of
series rows written. It is written to a temporary file, fsynced and renamed over the old
one, so a kill at any moment leaves either the old or the new checkpoint, never a torn one.
Resuming needs the same case (only time.t_end, time.max_steps and [output] may change) and
the same number of MPI ranks (each rank's solid state is its share of the distributed mesh).
"""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path

import numpy as np

from fsi.errors import FsiError
from fsi.io import replace_file

NAME = "checkpoint.npz"


def write(directory, comm, structure_state: np.ndarray, **state):
    """Collective: gathers each rank's structure state; rank 0 writes the file."""
    parts = comm.gather(np.asarray(structure_state), root=0)
    if comm.rank != 0:
        return
    path = Path(directory) / NAME
    tmp = path.with_name(NAME + ".tmp")
    buf = io.BytesIO()
    np.savez(buf, ranks=comm.size, **{f"structure_{r}": p for r, p in enumerate(parts)},
             **{k: np.asarray(v) for k, v in state.items()})
    replace_file(path, buf.getbuffer(), tmp, fsync=True)
    # The rename itself must reach the disk too.
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# What every checkpoint holds (write's keywords and ranks), checked before a resume uses any.
_KEYS = ("ranks", "v", "X", "t", "step", "dissipated", "rows", "snapshots", "E0", "A0", "snapshot_times")


def read(directory, comm) -> tuple[np.ndarray, dict]:
    """(this rank's structure state, the rest) from ``directory``'s checkpoint."""
    path = Path(directory) / NAME
    if not path.exists():
        raise FsiError(f"no checkpoint to resume from: {path} does not exist")
    try:
        with np.load(path) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise FsiError(f"the checkpoint {path} cannot be read ({e})") from None
    missing = [k for k in _KEYS + (f"structure_{comm.rank}",) if k not in data]
    if missing:
        raise FsiError(f"the checkpoint {path} is not an fsi checkpoint (it has no {', '.join(missing)}); "
                       f"start the case afresh (fsi run -o)")
    if int(data["ranks"]) != comm.size:
        n = int(data["ranks"])
        launch = f"mpirun -n {n} fsi run ..." if n > 1 else "fsi run ... (without mpirun)"
        raise FsiError(f"the checkpoint {path} was written by {n} MPI rank(s); resume it with as many: {launch} "
                       f"(this run has {comm.size})")
    mine = data.pop(f"structure_{comm.rank}")
    return mine, {k: v for k, v in data.items() if not k.startswith("structure_")}


def truncate_series(path, rows: int, columns=None):
    """Keep the header and the first ``rows`` data lines; drop any torn last line and any row
    written after the checkpoint (they are computed again). With ``columns``, the header must
    name them and each kept row hold as many numbers: a resume appends to them."""
    path = Path(path)
    afresh = "they are not of one run; start the case afresh (fsi run -o)"
    try:
        with open(path, "rb") as fh:
            lines = fh.read().split(b"\n")
    except OSError as e:
        raise FsiError(f"{path} cannot be read ({e.strerror}): the checkpoint's series is gone; start the case "
                       f"afresh (fsi run -o)") from None
    whole = lines[:-1]  # the text after the last newline is a torn line (or empty)
    if len(whole) < rows + 1:  # a header and the rows the checkpoint counts
        raise FsiError(f"{path} has {max(len(whole) - 1, 0)} whole data rows, fewer than the {rows} its "
                       f"checkpoint counts: {afresh}")
    keep = whole[: rows + 1]
    if columns is not None:
        if keep[0].decode(errors="replace") != ",".join(columns):
            raise FsiError(f"{path}: its header is not a series' ({', '.join(columns)}): {afresh}")
        for i, line in enumerate(keep[1:], start=2):
            try:
                ok = len([float(x) for x in line.split(b",")]) == len(columns)
            except ValueError:
                ok = False
            if not ok:
                raise FsiError(f"{path}, line {i}: not {len(columns)} numbers: {afresh}")
    replace_file(path, b"\n".join(keep) + b"\n", path.with_name(path.name + ".tmp"))

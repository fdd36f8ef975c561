"""`mpirun -n 2` gives the serial run's series: the solid's mesh is distributed by dolfinx,
the forces gathered to every rank, the fluid grid in slabs (DistributedNavierStokes) with the
distributed bridge (fsi.ib.distributed). (Each test launches mpirun itself.)"""

import os
import subprocess
import sys

import numpy as np
import pytest

from fsi import config as cfg
from fsi.io import read_series
from fsi.studies import collagen

MPI_ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")


def _run(case_file, out, ranks):
    cmd = [sys.executable, "-m", "fsi", "run", str(case_file), "-o", str(out)]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks)] + cmd
    p = subprocess.run(cmd, env=MPI_ENV, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return read_series(out / "series.csv")


CASES = {
    "collagen-2d": lambda: cfg.case_from_dict(cfg.apply_overrides(
        collagen.case_data(collagen.TABLE1[0], quick=True),
        ["fluid.n=32", "time.t_end=0.04e-3", "output.fields=false"])),
    "collagen-2d-staggered": lambda: cfg.case_from_dict(cfg.apply_overrides(
        collagen.case_data(collagen.TABLE1[0], quick=True),
        ["fluid.n=32", "time.t_end=0.04e-3", "output.fields=false", "fluid.scheme=staggered", "ib.kernel=cbs43"])),
    # Facet sampling on every rank alike (the facets gathered from the distributed mesh): a
    # spacing below the mesh's own, so that most facets carry bridge points.
    "collagen-2d-sampled": lambda: cfg.case_from_dict(cfg.apply_overrides(
        collagen.case_data(collagen.TABLE1[0], quick=True),
        ["fluid.n=32", "time.t_end=0.04e-3", "output.fields=false", "fluid.scheme=staggered", "ib.kernel=cbs43",
         "ib.sample_spacing=0.3"])),
    "ball-3d-sampled": lambda: cfg.case_from_dict({
        "name": "ball", "fluid": {"n": 16, "dim": 3, "density": 1.0, "viscosity": 0.01},
        "solid": {"shape": "ball", "centre": [0.5, 0.5, 0.5], "initial": "ellipse", "spacing": 0.7},
        "ib": {"sample_spacing": 0.5},
        "time": {"t_end": 0.02e-3}, "output": {"fields": False, "snapshot_times": []}}),
    "ball-3d": lambda: cfg.case_from_dict({
        "name": "ball", "fluid": {"n": 16, "dim": 3, "density": 1.0, "viscosity": 0.01},
        "solid": {"shape": "ball", "centre": [0.5, 0.5, 0.5], "initial": "ellipse", "spacing": 0.7},
        "time": {"t_end": 0.02e-3}, "output": {"fields": False, "snapshot_times": []}}),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_two_ranks_equal_serial(name, tmp_path):
    f = tmp_path / "case.toml"
    f.write_text(cfg.dumps(CASES[name]()))
    serial, parallel = _run(f, tmp_path / "serial", 1), _run(f, tmp_path / "mpi", 2)
    assert len(serial["t"]) == len(parallel["t"]) > 3
    for key in ("strain_energy", "kinetic_energy", "area", "max_speed"):
        a, b = serial[key], parallel[key]  # area: the enclosed volume in 3D
        assert np.all(np.isfinite(a)), key
        assert np.max(np.abs(a - b)) <= 1e-10 * np.max(np.abs(a)), key


def test_a_users_files_on_two_ranks(tmp_path):
    """solid.material and solid.initial from a user's file under mpirun: the serial run's series;
    u(X) is called once, on rank 0 (each rank's own call could differ: a random u, say)."""
    calls = tmp_path / "calls.txt"
    (tmp_path / "mine.py").write_text(
        "import numpy as np\nfrom fsi.solid import NeoHookean\n"
        f"made = NeoHookean(E=2.138e7, nu=0.27)\n"
        "def squeeze(X):\n"
        f"    with open({str(calls)!r}, 'a') as fh:\n        fh.write('called\\n')\n"
        "    u = np.zeros_like(X)\n    u[:, 1] = -0.1 * (X[:, 1] - 0.5)\n    return u\n")
    case = CASES["collagen-2d"]()
    f = tmp_path / "case.toml"
    f.write_text(cfg.dumps(cfg.case_from_dict({**cfg.case_to_dict(case), "solid": {
        **cfg.case_to_dict(case)["solid"], "material": f"{tmp_path}/mine.py:made",
        "initial": f"{tmp_path}/mine.py:squeeze"}})))
    serial = _run(f, tmp_path / "serial", 1)
    assert calls.read_text() == "called\n"
    parallel = _run(f, tmp_path / "mpi", 2)
    assert calls.read_text() == "called\n" * 2
    for key in ("strain_energy", "kinetic_energy", "area", "max_speed"):
        assert np.max(np.abs(serial[key] - parallel[key])) <= 1e-10 * np.max(np.abs(serial[key])), key


def test_an_error_on_one_rank_stops_all_ranks(tmp_path):
    """Rank 0 alone fails (it alone writes the series, and series.csv is a folder): the run must
    not hang with rank 1 waiting in the step's collectives; it stops, non-zero, with the message."""
    f = tmp_path / "case.toml"
    f.write_text(cfg.dumps(CASES["collagen-2d"]()))
    out = tmp_path / "out"
    (out / "series.csv").mkdir(parents=True)
    cmd = ["mpirun", "-n", "2", sys.executable, "-m", "fsi", "run", str(f), "-o", str(out)]
    p = subprocess.run(cmd, env=MPI_ENV, capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    assert "error on rank 0 of 2" in p.stderr and "series.csv" in p.stderr, p.stderr[-3000:]


def test_two_ranks_snapshots_and_fields_equal_serial(tmp_path):
    """Under MPI the snapshots and the fluid .vti fields hold the gathered global velocity; the
    solid's triangles come in one order on any number of ranks (they came in the partition's)."""
    case = cfg.case_from_dict(cfg.apply_overrides(
        collagen.case_data(collagen.TABLE1[0], quick=True),
        ["fluid.n=32", "time.t_end=0.02e-3", "output.fields=true", "output.snapshot_times=[0.0, 0.01e-3]"]))
    f = tmp_path / "case.toml"
    f.write_text(cfg.dumps(case))
    _run(f, tmp_path / "serial", 1), _run(f, tmp_path / "mpi", 2)
    for k in range(2):
        with np.load(tmp_path / "serial" / f"snapshot_{k:03d}.npz") as a, \
                np.load(tmp_path / "mpi" / f"snapshot_{k:03d}.npz") as b:
            assert np.array_equal(a["triangles"], b["triangles"])
            for key in ("velocity", "vorticity", "markers", "points", "von_mises"):
                assert a[key].shape == b[key].shape, key
                assert np.max(np.abs(a[key] - b[key])) <= 1e-10 * max(np.max(np.abs(a[key])), 1e-300), key
        assert (tmp_path / "mpi" / "fields" / f"fluid_{k:03d}.vti").exists()


def test_study_and_plot_refuse_mpirun_and_case_prints_once(tmp_path):
    """fsi study under mpirun ran the whole study on each rank into one folder, its cases failed
    to start MPI and the ranks hung; now refused at once. fsi case prints its case once."""
    base = ["mpirun", "-n", "2", sys.executable, "-m", "fsi"]
    for words in (["study", "collagen", "--quick", "-o", str(tmp_path / "st")], ["plot", str(tmp_path)]):
        p = subprocess.run(base + words, env=MPI_ENV, capture_output=True, text=True, timeout=120)
        assert p.returncode != 0 and f"fsi {words[0]} runs as one process, not under mpirun (2 ranks)" in p.stderr
    assert not (tmp_path / "st").exists()
    p = subprocess.run(base + ["case", "I"], env=MPI_ENV, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.count("[fluid]") == 1
    # mpirun -n 1: one rank, but its launcher's environment made each case's own MPI start fail,
    # and the study then hung.
    p = subprocess.run(base[:2] + ["1"] + base[3:] + ["study", "collagen", "--quick", "-o", str(tmp_path / "st")],
                       env=MPI_ENV, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "fsi study runs as one process, not under mpirun (1 ranks)" in p.stderr, p.stderr
    # fsi plot starts no processes: under mpirun -n 1 it is one process and draws (here: says
    # the empty folder has nothing to draw).
    p = subprocess.run(base[:2] + ["1"] + base[3:] + ["plot", str(tmp_path)], env=MPI_ENV, capture_output=True,
                       text=True, timeout=120)
    assert "runs as one process" not in p.stderr and f"fsi: error: fsi plot {tmp_path}: no output of an fsi run (series.csv) or study" in p.stderr, p.stderr


def test_warnings_are_said_once_on_two_ranks(tmp_path):
    """A time step above the stability estimate and a material that is not frame-indifferent are
    warned about once, by rank 0, not once a rank."""
    (tmp_path / "lin.py").write_text("import ufl\ndef psi(F):\n    e = ufl.sym(F - ufl.Identity(3))\n"
                                     "    return 1e7 * ufl.inner(e, e) + 1e7 * ufl.tr(e) ** 2\n")
    f = tmp_path / "case.toml"
    f.write_text(cfg.dumps(CASES["collagen-2d"]()))
    p = subprocess.run(["mpirun", "-n", "2", sys.executable, "-m", "fsi", "run", str(f), "-o", str(tmp_path / "o"),
                        "--set", "time.dt=1e-5", "--set", "time.max_steps=1",  # it may stop as unstable: no matter
                        "--set", f"solid.material={tmp_path / 'lin.py'}:psi"],
                       env=MPI_ENV, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    said = p.stdout + p.stderr
    assert said.count("is above the stability estimate") == 1 and said.count("is not frame-indifferent") == 1, said


def test_a_file_check_of_rank_0_stops_every_rank_at_once(tmp_path):
    """Checks of the files rank 0 writes (the -o folder, a resume's series) are raised on every
    rank: one line, exit 2, not rank 1 running on into the collectives until the abort."""
    f = tmp_path / "case.toml"
    f.write_text(cfg.dumps(CASES["collagen-2d"]()))
    base = ["mpirun", "-n", "2", sys.executable, "-m", "fsi", "run", str(f)]
    assert subprocess.run(base + ["-o", str(tmp_path / "a")], env=MPI_ENV, capture_output=True, timeout=300).returncode == 0
    (tmp_path / "a" / "series.csv").unlink()
    for extra, message in ((["--resume", str(tmp_path / "a")], "series.csv cannot be read (No such file or directory)"),
                           (["-o", "/proc/x"], "-o /proc/x: cannot make the folder")):
        p = subprocess.run(base + extra, env=MPI_ENV, capture_output=True, text=True, timeout=120)
        assert p.returncode != 0 and p.stderr.count(f"fsi: error: ") == 1 and message in p.stderr, p.stderr
        assert "error on rank 0 of 2" not in p.stderr  # not the abort's

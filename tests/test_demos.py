"""Every demo runs on its short setting (FSI_DEMO_QUICK=1), serially and on 2 MPI ranks."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

DEMOS = sorted((Path(__file__).parent.parent / "demos").glob("*.py"))
MPIRUN = ["mpirun", "-n", "2"]


def _run(cmd, tmp_path, out=True):
    """The demo on its short setting; out=False: into its own temporary folder (under tmp_path),
    as a user runs it, which under mpirun all ranks must share."""
    env = dict(os.environ, FSI_DEMO_QUICK="1", TMPDIR=str(tmp_path),
               OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1")
    env.pop("FSI_DEMO_OUT", None)
    if out:
        env["FSI_DEMO_OUT"] = str(tmp_path)
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, f"{' '.join(cmd)} failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p.stdout


def test_demos_exist():
    assert len(DEMOS) >= 5, [d.name for d in DEMOS]


@pytest.mark.parametrize("demo", DEMOS, ids=lambda p: p.stem)
def test_demo_serial(demo, tmp_path):
    _run([sys.executable, str(demo)], tmp_path)


@pytest.mark.parametrize("demo", DEMOS, ids=lambda p: p.stem)
def test_demo_mpi(demo, tmp_path):
    lines = [ln for ln in _run(MPIRUN + [sys.executable, str(demo)], tmp_path, out=False).splitlines() if ln.strip()]
    assert lines and len(set(lines)) == len(lines), lines  # each result said once, not once a rank

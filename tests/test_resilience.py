"""Issue 8: runs that survive a kill, a blow-up or a typo.

Checkpoint and resume (SIGKILL mid-run, serial and on two MPI ranks; SIGTERM, SIGINT), the
stability guards (each triggered by a crafted case, its message checked), and the input
checks (random case files on disk, by hypothesis).
"""

import dataclasses
import math
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fsi import checkpoint
from fsi import config as cfg
from fsi.errors import ConfigError, FsiError, InstabilityError, SolidSolveError
from fsi.io import read_series
from fsi.runner import COLUMNS, Run, build_structure, run_case, stable_dt
from fsi.structures import enclosed_measure, shape_mode
from fsi.studies import collagen

MPIRUN = ["mpirun", "-n", "2"]
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1"}
QUIET = ["fluid.n=32", "output.fields=false", "output.snapshot_times=[]", "output.progress_seconds=100"]


def collagen_case(*sets) -> cfg.Case:
    """Collagen case I, small: at fluid.n = 32 the solid mesh is coarse too (about 0.3 ms/step)."""
    row = next(s for s in collagen.TABLE1 if s.case == "I")
    return cfg.case_from_dict(cfg.apply_overrides(collagen.case_data(row), QUIET + list(sets)))


def membrane_case(*sets) -> cfg.Case:
    return cfg.case_from_dict(cfg.apply_overrides({}, QUIET + ['solid.kind="membrane"', *sets]))


def write_case(tmp_path, case, name="case.toml"):
    path = tmp_path / name
    path.write_text(cfg.dumps(case))
    return path


def fsi_command(*args, ranks=1):
    return [*(MPIRUN if ranks > 1 else []), sys.executable, "-m", "fsi", *args]


def run_cli(*args, ranks=1, timeout=300):
    return subprocess.run(fsi_command(*args, ranks=ranks), capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **MPI_ENV})


def data_rows(series_path):
    return max(series_path.read_bytes().count(b"\n") - 1, 0)


def descendants(pid):
    """The process ids below ``pid`` (mpirun's ranks get their own process groups)."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    parent[int(d)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                pass
    found, todo = [], [pid]
    while todo:
        me = todo.pop()
        kids = [c for c, pp in parent.items() if pp == me]
        found += kids
        todo += kids
    return found


def _is_rank(pid):
    """Whether process ``pid`` is an fsi rank (python -m fsi), not mpirun or its daemons."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            words = fh.read().split(b"\0")
    except OSError:
        return False
    return b"-m" in words and b"fsi" in words and b"python" in words[0]


def start_and_stop(case_path, out, sig, after_rows, ranks=1, ranks_only=False):
    """Start ``fsi run``; once the series has ``after_rows`` data rows send ``sig`` to it and
    every process below it (mpirun and its ranks; ``ranks_only``: the ranks alone). Returns (its
    return code, its stderr)."""
    p = subprocess.Popen(fsi_command("run", str(case_path), "-o", str(out), ranks=ranks), start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env={**os.environ, **MPI_ENV})
    series = out / "series.csv"
    deadline = time.monotonic() + 300
    try:
        while not (series.exists() and data_rows(series) >= after_rows):
            assert p.poll() is None, f"the run ended before it could be stopped: {p.stderr.read()}"
            assert time.monotonic() < deadline, "the run made no progress"
            time.sleep(0.002)
        for pid in [p.pid, *descendants(p.pid)]:
            try:
                if not ranks_only or _is_rank(pid):
                    os.kill(pid, sig)
            except ProcessLookupError:
                pass
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            for pid in [p.pid, *descendants(p.pid)]:
                os.kill(pid, signal.SIGKILL)
            p.wait()
    return p.returncode, err


def assert_series_equal(got_path, want_path, rtol=1e-12):
    """Every column, row by row, to rtol relative (or rtol times the column's scale, where the
    values pass through zero). Returns the largest relative difference seen."""
    got, want = read_series(got_path), read_series(want_path)
    assert list(got) == COLUMNS and len(got["t"]) == len(want["t"])
    np.testing.assert_array_equal(got["step"], np.arange(len(got["t"])))  # rewritten, not duplicated
    worst = 0.0
    for c in COLUMNS:
        a, b = got[c], want[c]
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), np.nanmax(np.abs(b)) * 1e-6)
        rel = np.where(same, 0.0, np.abs(a - b) / np.where(scale > 0, scale, 1.0))
        assert np.all(rel <= rtol), f"column {c}: relative difference {np.max(rel):.3g} at row {np.argmax(rel)}"
        worst = max(worst, float(np.max(rel)))
    print(f"largest relative difference, resumed vs uninterrupted: {worst:.3g}")
    return worst


def assert_whole_lines(series_path):
    text = series_path.read_bytes()
    assert text.endswith(b"\n"), "a torn last line"
    lines = text.decode().splitlines()
    assert all(len(line.split(",")) == len(COLUMNS) for line in lines), "a torn line"
    return len(lines) - 1


# -- checkpoint and resume --------------------------------------------------------------------
SERIAL_SETS = ("time.t_end=2.4e-3", "output.checkpoint_every=40")  # 593 steps, about 2 s


@pytest.fixture(scope="module")
def serial_reference(tmp_path_factory):
    """The uninterrupted run the interrupted ones are compared with (in this process)."""
    out = tmp_path_factory.mktemp("reference")
    run_case(collagen_case(*SERIAL_SETS), out)
    return out / "series.csv"


def check_kill_and_resume(tmp_path, case, reference, every, ranks):
    path = write_case(tmp_path, case)
    out = tmp_path / "out"
    status, err = start_and_stop(path, out, signal.SIGKILL, after_rows=every + every // 2 + 1, ranks=ranks)
    assert status != 0
    rows = assert_whole_lines(out / "series.csv")
    with np.load(out / checkpoint.NAME) as z:
        step, kept = int(z["step"]), int(z["rows"])
    assert step >= every and step % every == 0 and kept == step + 1  # series_every = 1, plus row 0
    assert rows > kept, "the kill should leave rows past the checkpoint (they are rewritten)"
    with open(out / "series.csv", "ab") as fh:  # as if killed in the middle of a line
        fh.write(b"123,4.5e-0")
    done = run_cli("run", str(path), "--resume", str(out), ranks=ranks)
    assert done.returncode == 0, done.stderr
    assert f"resumed at step {step}" in done.stderr
    assert_whole_lines(out / "series.csv")
    return assert_series_equal(out / "series.csv", reference)


def test_kill9_then_resume_gives_the_same_series(tmp_path, serial_reference):
    check_kill_and_resume(tmp_path, collagen_case(*SERIAL_SETS), serial_reference, every=40, ranks=1)


def test_kill9_then_resume_with_facet_sampling(tmp_path):
    # Most facets carry bridge points at this spacing: the sampling is rebuilt from the
    # positions every step, so a resumed run must still be the uninterrupted one.
    case = collagen_case("time.t_end=1.2e-3", "output.checkpoint_every=40", "ib.sample_spacing=0.3")
    run_case(case, tmp_path / "ref")
    check_kill_and_resume(tmp_path, case, tmp_path / "ref" / "series.csv", every=40, ranks=1)


def test_kill9_then_resume_on_two_ranks(tmp_path):
    # About 4 s per run of these 148 steps on two shared cores.
    case = collagen_case("time.t_end=6e-4", "output.checkpoint_every=20")
    ref = run_cli("run", str(write_case(tmp_path, case, "ref.toml")), "-o", str(tmp_path / "ref"), ranks=2)
    assert ref.returncode == 0, ref.stderr
    check_kill_and_resume(tmp_path, case, tmp_path / "ref" / "series.csv", every=20, ranks=2)


@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_signal_checkpoints_and_exits(tmp_path, serial_reference, sig, status):
    path = write_case(tmp_path, collagen_case(*SERIAL_SETS))
    out = tmp_path / "out"
    code, err = start_and_stop(path, out, sig, after_rows=50)
    assert code == status, err
    assert "Traceback" not in err and f"stopped by {signal.Signals(sig).name} after step" in err
    assert f"continue with --resume {out}" in err
    with np.load(out / checkpoint.NAME) as z:
        step, rows = int(z["step"]), int(z["rows"])
    assert f"after step {step} " in err and step >= 50
    assert data_rows(out / "series.csv") == rows == step + 1  # the step it stopped after, all written
    done = run_cli("run", str(path), "--resume", str(out))
    assert done.returncode == 0, done.stderr
    assert_series_equal(out / "series.csv", serial_reference)


def test_a_signal_to_a_parallel_run_says_to_resume_on_its_ranks(tmp_path):
    """SIGTERM to the ranks of mpirun -n 2: they stop after the same step with a checkpoint, rank
    0 says the resume must run on 2 ranks too (a serial one is refused), and mpirun exits with
    its status, 143. (A signal to mpirun itself reaches the ranks too, but Open MPI 5's mpirun
    stops forwarding their output: the checkpoint is written, its message not shown.)"""
    path = write_case(tmp_path, collagen_case(*SERIAL_SETS))
    out = tmp_path / "out"
    code, err = start_and_stop(path, out, signal.SIGTERM, after_rows=50, ranks=2, ranks_only=True)
    assert code == 143 and "stopped by SIGTERM after step" in err and "(on 2 MPI ranks, as it ran)" in err, (code, err)
    with np.load(out / checkpoint.NAME) as z:  # one step for all ranks: the checkpoint's, all of its rows written
        step, ranks = int(z["step"]), int(z["ranks"])
    assert ranks == 2 and f"after step {step} " in err and data_rows(out / "series.csv") == step + 1, err
    serial = run_cli("run", str(path), "--resume", str(out))
    assert serial.returncode == 2 and "written by 2 MPI rank(s); resume it with as many: mpirun -n 2" in serial.stderr


def test_a_hang_up_under_nohup_or_a_closed_console_lets_the_run_end(tmp_path, serial_reference):
    """SIGHUP ignored when fsi starts (nohup) stays ignored; a console whose reader is gone (a
    ``| head``: SIGPIPE, then EPIPE on every write) stops nothing. Before, PETSc's handler
    aborted the run at its next line of progress, with no final checkpoint or summary."""
    path = write_case(tmp_path, collagen_case(*SERIAL_SETS))
    ignore_hup = lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN)  # noqa: E731 (what nohup does)
    for name, kw in (("nohup", dict(preexec_fn=ignore_hup, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)),
                     ("pipe", dict(stdout=subprocess.PIPE, stderr=subprocess.STDOUT))):
        out = tmp_path / name
        p = subprocess.Popen(fsi_command("run", str(path), "-o", str(out)), **kw)
        try:
            if name == "pipe":  # the reader gone before the first line: the set-up's writes fail too
                p.stdout.close()
            deadline = time.monotonic() + 300
            while not (out / "series.csv").exists() or data_rows(out / "series.csv") < 50:
                assert p.poll() is None and time.monotonic() < deadline, f"{name}: the run ended early"
                time.sleep(0.002)
            p.send_signal(signal.SIGHUP) if name == "nohup" else None
            assert p.wait(timeout=300) == 0, name
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        assert (out / "summary.toml").exists(), name
        assert_series_equal(out / "series.csv", serial_reference)


def test_a_signal_in_the_last_step_lets_the_run_end(tmp_path, monkeypatch):
    """A signal in the last step (a study passing Ctrl-C on, say) stops nothing: the run ends as
    it would have, its snapshot at t_end taken (before, it stopped with that snapshot lost: a
    resume had no step left to take it in)."""
    case = membrane_case("time.dt=1e-3", "time.t_end=0.01", "output.snapshot_times=[0.005, 0.01]")
    check = Run._check

    def signalled(self, rep, where):  # the real SIGTERM, from inside the last step
        if where.startswith(f"{case.name}: step {self.n_steps},"):
            signal.raise_signal(signal.SIGTERM)
        return check(self, rep, where)

    monkeypatch.setattr(Run, "_check", signalled)
    summary = run_case(case, tmp_path)
    assert summary["steps"] == 10 and sorted(p.name for p in tmp_path.glob("snapshot_*.npz")) == [
        "snapshot_000.npz", "snapshot_001.npz"]


def test_resume_refuses_another_case_or_no_checkpoint(tmp_path):
    case = membrane_case("time.t_end=0.05", "output.checkpoint_every=2")
    run_case(case, tmp_path / "a")
    other = membrane_case("time.t_end=0.05", "fluid.viscosity=0.02")
    before = (tmp_path / "a" / "case.toml").read_text()
    with pytest.raises(FsiError, match=r"another case \(fluid\.viscosity: 0\.01 then, 0\.02 now\)"):
        run_case(other, tmp_path / "a", resume=True)
    assert (tmp_path / "a" / "case.toml").read_text() == before  # a refused resume changes nothing
    # The guards are not physics: a resume may change them (and an older fsi's checkpoint holds
    # them among its case's values: a changed default must not refuse it).
    guarded = membrane_case("time.t_end=0.06", "output.checkpoint_every=2", "ib.max_marker_gap=3.0",
                            "time.cfl_limit=0.5")
    run_case(guarded, tmp_path / "a", resume=True)
    with pytest.raises(FsiError, match="no checkpoint.npz there"):
        run_case(case, tmp_path / "empty", resume=True)
    # A longer t_end continues the run: the same rows as a run to the longer end at once.
    longer = membrane_case("time.t_end=0.1")
    run_case(longer, tmp_path / "a", resume=True)
    run_case(longer, tmp_path / "b")
    assert_series_equal(tmp_path / "a" / "series.csv", tmp_path / "b" / "series.csv", rtol=0)


@pytest.mark.mpi
def test_a_stiff_users_material_is_warned_about_once(caplog):
    """The stiffness warning of a user's energy comes from rank 0 alone (under mpirun each rank
    said it), as the run's other warnings do."""
    import logging

    from mpi4py import MPI

    from fsi.solid import NeoHookean

    case = collagen_case()
    stiff = NeoHookean(E=24 * case.solid.E, nu=case.solid.nu)
    with caplog.at_level(logging.WARNING, logger="fsi"):
        build_structure(case, material=stiff.psi)
    said = [r for r in caplog.records if "shear stiffness at F = I" in r.message]
    assert len(said) == (1 if MPI.COMM_WORLD.rank == 0 else 0), said

@pytest.mark.mpi
def test_solid_state_round_trip_is_bitwise():
    """The FE solid's state carries its memory (the last solutions its predictor extrapolates,
    the kept residual, the lagged tangent): a solid restored from it solves the next step
    bitwise as the original."""

    case = collagen_case()
    ub_path = []
    a, X0 = build_structure(case)
    b, _ = build_structure(case)
    rng = np.random.default_rng(0)
    X = X0.copy()
    for k in range(5):
        ub_path.append(X.copy())
        a.forces(X)
        X = X + 1e-4 * rng.standard_normal(X.shape) * (X - 0.5)
    b.forces(X0 + 0.01)  # some other history, to be overwritten
    b.set_state(a.state())
    for k in range(3):
        X = X + 1e-4 * rng.standard_normal(X.shape) * (X - 0.5)
        np.testing.assert_array_equal(b.forces(X), a.forces(X))
        np.testing.assert_array_equal(b.state(), a.state())
    with pytest.raises(ConfigError, match="does not fit this solid"):
        b.set_state(a.state()[:-1])
    # A state of fsi before the dead loads were part of it (a 9-number header, no loads) still
    # restores, to the same next solve.
    c, _ = build_structure(case)
    state = a.state()
    c.set_state(np.concatenate([state[1:10], state[11:]]))  # its layout: no layout code, no loads
    X = X + 1e-4 * rng.standard_normal(X.shape) * (X - 0.5)
    np.testing.assert_array_equal(c.forces(X), a.forces(X))


# -- stability guards -----------------------------------------------------------------------------
def guard_error(tmp_path, case, error):
    out = tmp_path / "out"
    with pytest.raises(error) as info:
        run_case(case, out)
    msg = str(info.value)
    with np.load(out / checkpoint.NAME) as z:
        step = int(z["step"])
    # The step that failed, its time, and the checkpoint kept: the last good step.
    assert f"step {step + 1}, t = " in msg and f"a checkpoint of step {step} are in {out}" in msg
    assert msg.count(", t = ") == 1  # said once, by the check or by the loop, not by both
    assert data_rows(out / "series.csv") == step + 1
    suggested = float(msg.split("time.dt = ")[1].split()[0].rstrip(","))
    # A resume from the checkpoint may take that dt: the message says how.
    assert f"go on from it with a smaller time step: fsi run {out / 'case.toml'} --resume {out} --set time.dt=..." \
        in msg, msg
    return msg, step, suggested


@pytest.mark.mpi
def test_a_parallel_runs_resume_hint_says_mpirun(tmp_path):
    """The command a failed run suggests resumes it as it ran: on 2 ranks with mpirun -n 2 (a
    checkpoint resumes on as many ranks as wrote it), serial without."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    out = Path(comm.bcast(str(tmp_path / "out"), root=0))
    auto = 0.6 * stable_dt(collagen_case())
    with pytest.raises(InstabilityError) as info:
        run_case(collagen_case(f"time.dt={20 * auto!r}", "time.t_end=1e-3"), out)
    msg = str(info.value)
    launch = f"mpirun -n {comm.size} " if comm.size > 1 else ""
    assert f"go on from it with a smaller time step: {launch}fsi run {out / 'case.toml'} --resume {out}" in msg, msg
    assert comm.size > 1 or "mpirun" not in msg


def test_guard_dt_far_too_large_fe(tmp_path):
    auto = 0.6 * stable_dt(collagen_case())
    case = collagen_case(f"time.dt={20 * auto!r}", "time.t_end=1e-3")
    msg, step, dt = guard_error(tmp_path, case, InstabilityError)
    assert "max|v| dt/h" in msg and "exceeds time.cfl_limit = 1.0" in msg and step == 0
    assert dt <= auto * (1 + 1e-3)  # no larger than the stability estimate's


def test_guard_dt_far_too_large_membrane(tmp_path):
    auto = 0.6 * stable_dt(membrane_case())
    case = membrane_case(f"time.dt={20 * auto!r}", "time.t_end=1.0")
    msg, step, dt = guard_error(tmp_path, case, InstabilityError)
    assert "max|v| dt/h" in msg and dt <= auto * (1 + 1e-3)


def test_a_resume_takes_another_dt(tmp_path):
    """A resume may change the time step (a run stopped as unstable goes on with the dt it
    suggests, guard_error): the steps after the checkpoint take the new dt (the series' t steps
    change there), and a later resume counts its steps to t_end from where the dt changed, not
    as if all had taken it."""
    first = 0.6 * stable_dt(membrane_case())
    out, k = tmp_path / "out", 7
    first_summary = run_case(membrane_case(f"time.max_steps={k}", "time.t_end=1.0"), out)
    record, dt = out / "case.toml", first / 2
    more = run_case(cfg.load_case(record, [f"time.dt={dt!r}", f"time.max_steps={k + 20}"]), out, resume=True)
    t = read_series(out / "series.csv")["t"]
    assert more["steps"] == k + 20 and more["dt"] == dt and len(t) == k + 21
    # Row 0 at t = 0, then one a step at its midpoint (where the solid is solved).
    ends = np.concatenate([[0.0], first * np.arange(1, k + 1), k * first + dt * np.arange(1, 21)])
    np.testing.assert_allclose(t, np.concatenate([[0.0], (ends[:-1] + ends[1:]) / 2]), rtol=1e-9)
    end = float(ends[-1] + 10.5 * dt)  # 11 more steps at dt, the last ending past t_end (a float: numpy 2's repr)
    last = run_case(cfg.load_case(record, [f"time.t_end={end!r}", "time.max_steps=0"]), out, resume=True)
    t = read_series(out / "series.csv")["t"]
    assert last["steps"] == k + 31 and end < t[-1] + dt / 2 < end + dt
    with np.load(out / checkpoint.NAME) as z:
        assert (float(z["dt"]), int(z["dt_since_step"]), float(z["dt_since_t"])) == (dt, k, pytest.approx(k * first))
    done = run_case(cfg.load_case(record, [f"time.dt={dt / 3!r}"]), out, resume=True)  # at its end already
    assert done["steps"] == k + 31 and done["dt"] == dt  # the dt its steps took
    assert cfg.load_case(record).time.dt == dt  # its record too
    # The summary table marks the dt as the one from step k on (not the whole run's).
    from fsi.studies.batch import summary_table

    assert done["dt_since_step"] == k and first_summary["dt_since_step"] == 0
    table = summary_table([first_summary, done]).splitlines()
    assert f"{dt:>10.3e}*" in table[3] and f"{first:>10.3e} " in table[2], table
    assert table[-1] == f"dt *: {done['name']} took this dt from step {k} on (a resume changed it; the steps before " \
                        f"took another)", table


def test_guard_non_finite(tmp_path):
    # Springs so stiff that the force spread onto the grid overflows.
    case = membrane_case("solid.stiffness=1e306", "time.dt=1e-3", "time.t_end=0.01")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # the error alone, no numpy overflow warning
        msg, step, dt = guard_error(tmp_path, case, InstabilityError)
    assert "no longer finite" in msg and step == 0


def test_an_unstrained_start_is_warned_about(tmp_path, caplog):
    """solid.initial = "none" (or compression 0): E0 = 0, nothing moves and E/E0 is NaN all
    through; the run says so at its start rather than writing NaNs without a word."""
    import logging

    for sets in (['solid.initial="none"'], ["solid.compression=0.0"]):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="fsi"):
            run_case(collagen_case(*sets, "time.t_end=1e-5"), tmp_path / sets[0][6:13])
        said = [r.message for r in caplog.records if "initial strain energy E0 = 0" in r.message]
        assert len(said) == 1 and "nothing will move" in said[0] and "solid.initial = " in said[0], caplog.text
        assert ("solid.compression" in said[0]) == ("none" not in sets[0]), said  # no part in "none"
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fsi"):
        run_case(collagen_case("time.t_end=1e-5"), tmp_path / "strained")
    assert "initial strain energy" not in caplog.text
    # A psi below zero (its -3 forgotten, so psi(I) < 0) is not "unstrained": said as it is.
    import ufl

    def low(F):
        J = ufl.det(F)
        return 1e6 / 2 * (ufl.tr(F.T * F) * J ** (-2 / 3) - 3.1) + 5e6 / 2 * (J - 1) ** 2

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fsi"), pytest.warns(UserWarning, match=r"psi\(I\) = -5\.000e\+04"):
        run_case(collagen_case("time.t_end=1e-5"), tmp_path / "low", material=low)  # the probe's warning too
    said = [r.message for r in caplog.records if "initial strain energy" in r.message]
    assert len(said) == 1 and "is negative: psi is below zero somewhere" in said[0] and "unstrained" not in said[0], said


def test_guard_solid_fails_by_name(tmp_path):
    """A compression the coarse graded mesh cannot follow (0.66 it still can on Debian 13's mesh, since
    a failed solve's retry takes a fresh tangent each iteration). Where the solve fails depends on
    the mesh gmsh makes (measured: the initial equilibrium itself on Debian 12's gmsh/dolfinx 0.5.2,
    step 4 on Debian 13's): either way the error names the step, the SNES reason and the worst J,
    and a mid-run failure keeps a resumable checkpoint of the last good step."""
    case = collagen_case("solid.compression=0.7", "solid.interior_spacing=1.0", "time.t_end=1e-4")  # graded
    out = tmp_path / "out"
    with pytest.raises(SolidSolveError) as info:
        run_case(case, out)
    msg = str(info.value)
    if msg.startswith("I: step 0, t = 0"):
        assert "has no equilibrium" in msg and "J" in msg and "solid.compression = 0.7" in msg, msg
        assert "check the material (solid.E = 2.138e+07, solid.nu = 0.27)" in msg, msg
        assert 'or solid.initial = "ellipse" (the seed\'s jumps' in msg, msg  # not "a finer mesh": worse for the seed
        return
    with np.load(out / checkpoint.NAME) as z:
        step, rows, v = int(z["step"]), int(z["rows"]), z["v"]
    assert f"step {step + 1}, t = " in msg and f"a checkpoint of step {step} are in {out}" in msg
    assert msg.count(", t = ") == 1  # said once, by the check or by the loop, not by both
    assert data_rows(out / "series.csv") == step + 1 == rows and np.all(np.isfinite(v))
    assert "solid Newton solve failed" in msg and "worst J = " in msg and step >= 1


def test_guard_initial_inversion(tmp_path):
    with pytest.raises(SolidSolveError, match=r"step 0, t = 0: the initial deformation .*J"):
        run_case(collagen_case("solid.compression=0.9"), tmp_path / "out")


def test_guard_markers_drift_apart(tmp_path):
    """The leak guard on a crafted state: after a real step, one marker pulled 3 h off its
    neighbours stops the run, naming the gap and the limit. (A case that tears its boundary at
    a fixed step is too sensitive to the platform's mesh to pin down.)"""
    from fsi.runner import Run

    run = Run(membrane_case("ib.max_marker_gap=1.0", "time.t_end=0.05"), tmp_path / "out")
    rep = run.solver.step(run.dt)
    good = run.solver.X_half.copy()
    X = good.copy()
    X[0] += 3 * run.grid.h
    run.solver.X_half = X
    with pytest.raises(InstabilityError) as info:
        run._check(rep, f"case: step 1, t = {0.5 * run.dt:.6e} s")
    msg = str(info.value)
    assert "step 1, t = " in msg and "neighbouring markers are" in msg and "the leak guard's 1 h (ib.max_marker_gap)" in msg
    gap = float(msg.split("markers are ")[1].split()[0])
    assert gap > 2.5 and "leaks" in msg and "time.dt = " in msg
    run.solver.X_half = good
    run._check(rep, "case: step 1")  # the unperturbed state passes
    run.close()


def test_guard_through_the_cli_is_one_message(tmp_path):
    auto = 0.6 * stable_dt(collagen_case())
    path = write_case(tmp_path, collagen_case(f"time.dt={20 * auto!r}"))
    out = run_cli("run", str(path), "-o", str(tmp_path / "out"))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "fsi: error: I: step 1, t = " in out.stderr and "try time.dt = " in out.stderr


# -- input -------------------------------------------------------------------------------------------
def test_cli_refuses_bad_input_in_one_line(tmp_path):
    typo = tmp_path / "typo.toml"
    typo.write_text('[fluid]\nviscosty = 0.01\n')
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[time]\nt_end = 1e-3\ndt = = 1e-6\n')
    unclosed = tmp_path / "unclosed.toml"
    unclosed.write_text('name = "x"\n[time]\nt_end = [1e-3\n')
    for path, words in [(typo, ["unknown key 'fluid.viscosty'", "did you mean 'viscosity'"]),
                        (bad, ["not valid TOML", "line 4, column 6"]),
                        (unclosed, ["Unclosed array", "line 4, column 1"])]:
        out = run_cli("run", str(path), "-o", str(tmp_path / "out"))
        assert out.returncode == 2 and "Traceback" not in out.stderr
        assert len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert all(w in out.stderr for w in words), out.stderr
    assert not (tmp_path / "out").exists()
    out = run_cli("run", str(typo), "--resume", str(tmp_path / "nowhere"), "--set", "fluid.viscosity=0.01")
    assert out.returncode == 2 and "Traceback" not in out.stderr


KERNELS = [k for k in cfg.KERNELS if not k.startswith("cbs")]
FINITE = dict(allow_nan=False, allow_infinity=False)
VALID = {  # values that are valid alone and together (the geometry stays fixed and inside the box)
    ("fluid", "n"): st.sampled_from([32, 64, 128]),
    ("fluid", "density"): st.floats(0.1, 10),
    ("fluid", "viscosity"): st.floats(0, 1),
    ("solid", "E"): st.floats(1e3, 1e9),
    ("solid", "nu"): st.floats(-0.9, 0.49),
    ("solid", "compression"): st.floats(0, 0.9),
    ("solid", "material"): st.sampled_from([m for m, (required, _) in cfg.MATERIALS.items() if not required]),
    ("solid", "initial"): st.sampled_from(cfg.INITIAL_STATES),
    ("solid", "reuse_jacobian"): st.booleans(),
    ("solid", "spacing"): st.floats(0.1, 1),
    ("ib", "kernel"): st.sampled_from(KERNELS),
    ("ib", "max_marker_gap"): st.floats(0.1, 5),
    ("time", "t_end"): st.floats(1e-6, 1),
    ("time", "dt"): st.one_of(st.just("auto"), st.floats(1e-9, 1e-3)),
    ("time", "safety"): st.floats(0.01, 4),
    ("time", "cfl_limit"): st.floats(0.01, 2),
    ("time", "max_steps"): st.integers(0, 10**6),
    ("output", "checkpoint_every"): st.integers(0, 1000),
    ("output", "series_every"): st.integers(1, 100),
    ("output", "fields"): st.booleans(),
}
WORD = st.text(alphabet="abcdefghijklmnopqrstuvwxyz-", min_size=1, max_size=8)
INVALID = {
    ("fluid", "n"): st.one_of(st.sampled_from([0, 7, 33, -64]), st.booleans(), WORD, st.floats(8, 100)),
    ("fluid", "density"): st.one_of(st.floats(max_value=0), st.just(math.nan), st.just(math.inf), WORD),
    ("fluid", "viscosity"): st.floats(max_value=-1e-300, **FINITE),
    ("solid", "E"): st.floats(max_value=0, **FINITE),
    ("solid", "nu"): st.one_of(st.floats(0.5, 10), st.floats(-10, -1)),
    ("solid", "compression"): st.floats(1, 100),
    ("solid", "material"): WORD.filter(lambda w: w not in cfg.MATERIALS),
    ("solid", "spacing"): st.one_of(st.floats(1.0001, 10), st.floats(-1, 0)),
    ("ib", "kernel"): WORD.filter(lambda w: w not in cfg.KERNELS),
    ("time", "dt"): st.one_of(st.floats(max_value=0, **FINITE), WORD.filter(lambda w: w != "auto")),
    ("time", "safety"): st.one_of(st.floats(4.001, 100), st.floats(-1, 0)),
    ("time", "cfl_limit"): st.floats(2.001, 100),
    ("output", "checkpoint_every"): st.integers(max_value=-1),
    ("output", "fields"): st.one_of(st.integers(0, 1), WORD),
}


def toml_text(data: dict) -> str:
    lines = []
    for section, values in data.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {cfg._toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


@st.composite
def case_files(draw):
    """(a case as nested dicts, the fault put in it: None, ("value", key), ("unknown", key, typo))."""
    keys = draw(st.lists(st.sampled_from(sorted(VALID)), unique=True, max_size=10))
    data = {}
    for sec, key in keys:
        data.setdefault(sec, {})[key] = draw(VALID[sec, key])
    kind = draw(st.sampled_from(["none", "value", "unknown"]))
    if kind == "value":
        sec, key = draw(st.sampled_from(sorted(INVALID)))
        data.setdefault(sec, {})[key] = draw(INVALID[sec, key])
        return data, ("value", f"{sec}.{key}")
    if kind == "unknown":  # a typo: the last letter doubled
        sec, key = draw(st.sampled_from(sorted(VALID)))
        data.setdefault(sec, {})[key + key[-1]] = 1
        return data, ("unknown", f"{sec}.{key}{key[-1]}", key)
    return data, None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(drawn=case_files())
def test_random_case_files_load_or_name_the_key(tmp_path, drawn):
    data, fault = drawn
    path = tmp_path / "random.toml"
    path.write_text(toml_text(data))
    if fault is None:
        case = cfg.load_case(path)
        for sec, values in data.items():
            for key, value in values.items():
                assert getattr(getattr(case, sec), key) == value
        return
    with pytest.raises(ConfigError) as info:
        cfg.load_case(path)
    msg = str(info.value)
    if fault[0] == "value":
        assert fault[1] in msg, msg
    else:
        assert f"unknown key '{fault[1]}'; did you mean '{fault[2]}'?" in msg, msg


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(line=st.integers(0, 40), junk=st.sampled_from(["x = = 1", "= 3", 'k = "open', "n == 2", "[fluid.]", "e = 1e"]))
def test_malformed_case_file_names_line_and_column(tmp_path, line, junk):
    lines = cfg.dumps(cfg.Case()).splitlines()
    line = min(line, len(lines))
    lines.insert(line, junk)
    path = tmp_path / "broken.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match=r"not valid TOML: .*\(at (end of document, )?line \d+, column \d+\)") as info:
        cfg.load_case(path)
    at = int(str(info.value).split("at line ")[1].split(",")[0])
    assert at == line + 1


def test_a_case_file_with_a_byte_order_mark_or_not_utf8(tmp_path):
    """A UTF-8 byte-order mark (some editors write one) reads as the file without it; a byte
    that is not UTF-8 (Latin-1's é, say) is named with its line and column and the fix, where it
    was a byte offset."""
    text = cfg.dumps(cfg.Case())
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert cfg.load_case(tmp_path / "bom.toml") == cfg.Case()
    lines = text.splitlines()
    lines.insert(3, "# viscosit\u00e9 de l'eau")
    (tmp_path / "latin.toml").write_bytes("\n".join(lines).encode("latin-1"))
    with pytest.raises(ConfigError, match=r"latin.toml' is not UTF-8 text: byte 0xe9 at line 4, column 11; "
                                          r"save it as UTF-8$"):
        cfg.load_case(tmp_path / "latin.toml")

def test_resume_keeps_the_fields_already_written(tmp_path):
    """A resumed run rewrites only the snapshots after its checkpoint: the solid's and the
    fluid's field files of the earlier ones are left as they were, and fields switched on at
    the resume get their folder."""
    snaps = "output.snapshot_times=[0.0, 4e-5, 3e-4]"
    out = tmp_path / "out"
    run_case(collagen_case("time.t_end=4e-4", "time.max_steps=40", "output.fields=true", snaps), out)
    fields = out / "fields"  # stopped at step 40 (t = 1.6e-4 s), two snapshots written
    first = {p.name: p.stat().st_mtime_ns for p in fields.glob("*_00[01].*")}
    assert {"solid_000.xdmf", "solid_001.xdmf", "fluid_000.vti", "fluid_001.vti"} <= set(first)
    run_case(collagen_case("time.t_end=4e-4", "output.fields=true", snaps), out, resume=True)
    assert {p.name: p.stat().st_mtime_ns for p in fields.glob("*_00[01].*")} == first
    assert sorted(p.name for p in fields.glob("solid_*.xdmf")) == ["solid_000.xdmf", "solid_001.xdmf", "solid_002.xdmf"]
    off = tmp_path / "off"
    run_case(collagen_case("time.t_end=4e-4", "time.max_steps=40", snaps), off)  # fields off
    assert not (off / "fields").exists()
    run_case(collagen_case("time.t_end=4e-4", "output.fields=true", snaps), off, resume=True)
    assert (off / "fields" / "solid_002.xdmf").exists() and (off / "fields" / "fluid_002.vti").exists()


def test_a_membranes_curve_is_written_for_paraview(tmp_path):
    """A membrane's snapshots write its curve (fields/membrane_*.vtu, membrane.pvd): meshio reads
    the markers of the snapshot, joined in order into a closed curve; a resume keeps the earlier
    entries, a fresh run removes an earlier run's files."""
    import meshio

    common = ["time.dt=0.004", "time.t_end=0.04", "output.fields=true", "output.snapshot_times=[0.0, 0.01, 0.03]"]
    run_case(membrane_case(*common, "time.max_steps=5"), tmp_path)
    run_case(membrane_case(*common), tmp_path, resume=True)
    pvd = (tmp_path / "membrane.pvd").read_text()
    assert pvd.count("<DataSet") == 3, pvd
    for k in range(3):
        with np.load(tmp_path / f"snapshot_{k:03d}.npz") as z:
            X, t = z["markers"], float(z["t"])
        assert f'<DataSet timestep="{t!r}" file="fields/membrane_{k:03d}.vtu"/>' in pvd
        m = meshio.read(tmp_path / "fields" / f"membrane_{k:03d}.vtu")
        assert np.array_equal(m.points[:, :2], X) and not m.points[:, 2].any()
        M = len(X)
        assert np.array_equal(m.cells_dict["line"], np.column_stack([np.arange(M), (np.arange(M) + 1) % M]))
    run_case(membrane_case(*common[:3], "output.snapshot_times=[0.0]"), tmp_path)
    assert sorted(p.name for p in (tmp_path / "fields").glob("membrane_*")) == ["membrane_000.vtu"]
    assert (tmp_path / "membrane.pvd").read_text().count("<DataSet") == 1


def test_fresh_run_clears_an_earlier_runs_output(tmp_path):
    """A fresh run in a used folder leaves nothing of the earlier run: its checkpoint would be
    resumed from (splicing two runs' series), its snapshots and summary read as the new run's.
    Only once its set-up has succeeded (a refused run changes nothing), and only the files a run
    writes (a user's own beside them stay)."""
    out = tmp_path / "out"
    run_case(membrane_case("time.t_end=0.05", "output.checkpoint_every=2",
                           "output.snapshot_times=[0.0, 0.01, 0.02, 0.03]"), out)
    assert len(list(out.glob("snapshot_*.npz"))) == 4 and (out / "checkpoint.npz").exists()
    (out / "snapshot_mine.npz").write_text("a user's")
    before = sorted(p.name for p in out.iterdir())
    record = (out / "case.toml").read_text()
    with pytest.raises(SolidSolveError, match=r"no equilibrium: .*or check the material \(solid\.E = "):
        Run(collagen_case("solid.compression=0.9"), out)  # refused in its set-up
    assert sorted(p.name for p in out.iterdir()) == before
    assert (out / "case.toml").read_text() == record  # still the case of the output beside it
    # An earlier run's VTX folders (dolfinx with ADIOS2, Debian 13) go too; a user's stay.
    for name in ("solid_001_von_mises.bp", "solid_mine.bp"):
        (out / "fields" / name).mkdir(parents=True)
        (out / "fields" / name / "md.0").write_text("data")
    # A fresh run stopped before its first checkpoint (as a kill would stop it).
    longer = membrane_case("time.t_end=0.5", "output.checkpoint_every=1000", "output.snapshot_times=[0.0, 0.01]")
    run = Run(longer, out)
    assert sorted(p.name for p in (out / "fields").iterdir()) == ["solid_mine.bp"]
    assert not (out / "checkpoint.npz").exists() and not (out / "summary.toml").exists()
    assert sorted(p.name for p in out.glob("snapshot_*.npz")) == ["snapshot_000.npz", "snapshot_mine.npz"]
    run.close()
    with pytest.raises(FsiError, match="no checkpoint.npz there"):
        run_case(longer, out, resume=True)


def test_a_resume_refused_for_its_series_changes_nothing(tmp_path):
    """The series' length is a resume's last check: refused there, the folder's case.toml is
    still the case its output was written with (not the longer t_end asked for)."""
    out = tmp_path / "a"
    run_case(membrane_case("time.t_end=0.05", "output.checkpoint_every=2"), out)
    series = out / "series.csv"
    series.write_text("".join(series.read_text().splitlines(keepends=True)[:3]))  # a header, 2 rows
    before = (out / "case.toml").read_text()
    with pytest.raises(FsiError, match="fewer than the"):
        run_case(membrane_case("time.t_end=0.1", "output.checkpoint_every=2"), out, resume=True)
    assert (out / "case.toml").read_text() == before


def test_resume_refuses_a_series_shorter_than_its_checkpoint(tmp_path):
    path = tmp_path / "series.csv"
    path.write_text("step,t\n0,0.0\n1,0.1\n2,0.")  # two whole rows, a torn third
    with pytest.raises(FsiError, match="2 whole data rows, fewer than the 3"):
        checkpoint.truncate_series(path, 3)
    checkpoint.truncate_series(path, 2)
    assert path.read_text() == "step,t\n0,0.0\n1,0.1\n"


def test_snapshot_at_t_end_is_written_once(tmp_path):
    """A snapshot asked for at t_end (after the last step's midpoint) shows the last step; a
    resume to a later end does not take it again."""
    out = tmp_path / "out"
    case = membrane_case("time.dt=0.004", "time.t_end=0.02", "output.snapshot_times=[0.02, 0.04]")
    run_case(case, out)
    times = [float(np.load(p)["t"]) for p in sorted(out.glob("snapshot_*.npz"))]
    assert times == [pytest.approx(0.018)]  # the 5th step's midpoint
    run_case(membrane_case("time.dt=0.004", "time.t_end=0.04", "output.snapshot_times=[0.02, 0.04]"), out,
             resume=True)
    times = [float(np.load(p)["t"]) for p in sorted(out.glob("snapshot_*.npz"))]
    assert times == [pytest.approx(0.018), pytest.approx(0.038)]


@pytest.mark.parametrize("snaps", ["[0.02]", "[0.019, 0.0205]", "[0.0199, 0.04]"])
def test_a_run_cut_by_max_steps_resumes_to_the_same_snapshots(tmp_path, snaps):
    """time.max_steps ends a run before t_end: a request after its last midpoint is left to the
    resume, which takes it where the uninterrupted run does."""
    common = ["time.dt=0.004", "time.t_end=0.04", f"output.snapshot_times={snaps}"]
    run_case(membrane_case(*common), tmp_path / "whole")
    run_case(membrane_case(*common, "time.max_steps=5"), tmp_path / "cut")
    run_case(membrane_case(*common), tmp_path / "cut", resume=True)
    whole, cut = (sorted((tmp_path / d).glob("snapshot_*.npz")) for d in ("whole", "cut"))
    assert [p.name for p in whole] == [p.name for p in cut]
    for a, b in zip(whole, cut):
        with np.load(a) as za, np.load(b) as zb:
            assert all(np.array_equal(za[k], zb[k]) for k in za.files)


def test_a_resumed_runs_wall_time_counts_its_earlier_parts(tmp_path):
    """summary.toml's wall_seconds is the whole run's: a resume adds the checkpoint's (here made
    1000 s, as if the first part had been long) to its own."""
    import time

    common = ["time.dt=0.004", "time.t_end=0.04"]
    first = run_case(membrane_case(*common, "time.max_steps=5"), tmp_path)
    path = tmp_path / checkpoint.NAME
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    assert data["wall_seconds"] == pytest.approx(first["wall_seconds"], abs=0.5)
    data["wall_seconds"] = np.array(1000.0)
    np.savez(path, **data)
    t0 = time.perf_counter()
    whole = run_case(membrane_case(*common), tmp_path, resume=True)
    assert 1000.0 < whole["wall_seconds"] <= 1000.0 + time.perf_counter() - t0


def test_non_finite_forces_stop_with_step_time_and_checkpoint(tmp_path):
    # Springs so stiff that the forces themselves overflow (1e306 overflows only on the grid).
    case = membrane_case("solid.stiffness=1e308", "time.dt=1e-3", "time.t_end=0.01")
    with pytest.raises(InstabilityError) as err, warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # the error alone, no numpy overflow warning
        run_case(case, tmp_path)
    msg = str(err.value)
    assert "step 1, t = 5.000000e-04 s" in msg and "force density spread from the boundary forces is not finite" in msg and "try time.dt" in msg
    assert checkpoint.read(tmp_path, __import__("mpi4py.MPI", fromlist=["MPI"]).COMM_WORLD)[1]["step"] == 0


def test_output_folder_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(FsiError, match="not a folder"):
        run_case(membrane_case("time.t_end=0.01"), tmp_path / "afile")


def test_geo_mesh_is_scaled_and_a_coarse_one_refused_without_sampling(tmp_path):
    """shape = "mesh" (here a square): a .geo is meshed at solid.spacing x h, whatever its own
    point sizes (1 cm = 32 h here; gmsh caps them at the square's diagonal); a boundary coarser
    than h with no facet sampling would leak: refused, naming the keys."""
    def geo(size):
        path = tmp_path / f"disk{size}.geo"
        corners = [(0.35, 0.35), (0.65, 0.35), (0.65, 0.65), (0.35, 0.65)]  # a square, sizes `size`
        path.write_text("".join(f"Point({i + 1}) = {{{x}, {y}, 0, {size}}};\n" for i, (x, y) in enumerate(corners))
                        + "".join(f"Line({i + 1}) = {{{i + 1}, {(i + 1) % 4 + 1}}};\n" for i in range(4))
                        + "Curve Loop(1) = {1, 2, 3, 4};\nPlane Surface(1) = {1};\n"
                          "Physical Curve(1) = {1, 2, 3, 4};\nPhysical Surface(1) = {1};\n")
        return ['solid.shape="mesh"', f'solid.mesh_file="{path}"', 'solid.initial="uniform"', "time.t_end=1e-5"]

    widest = []
    for spacing in (0.5, 1.0):
        run = Run(collagen_case(*geo(1), f"solid.spacing={spacing}"), tmp_path / f"s{spacing}")
        widest.append(np.max(run._gaps(run.structure.reference_positions)) / run.grid.h)
        run.close()
    assert widest == [pytest.approx(0.5, rel=0.05), pytest.approx(1.0, rel=0.05)]
    # A .msh keeps its own sizes: this one's boundary is 0.1 cm = 3.2 h coarse.
    import gmsh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(geo(0.1)[1].split('"')[1])
        gmsh.model.mesh.generate(2)
        gmsh.write(str(tmp_path / "coarse.msh"))
    finally:
        gmsh.finalize()
    coarse = ['solid.shape="mesh"', f'solid.mesh_file="{tmp_path / "coarse.msh"}"', 'solid.initial="uniform"',
              "time.t_end=1e-5"]
    Run(collagen_case(*coarse), tmp_path / "sampled").close()  # coarse, but sampled: it runs
    with pytest.raises(ConfigError, match=r"solid\.mesh_file = .*3\.2 h apart.*ib\.sample_spacing = 0"):
        Run(collagen_case(*coarse, "ib.sample_spacing=0"), tmp_path / "b")


def test_a_mesh_file_outside_the_box_or_of_another_dimension_is_refused(tmp_path):
    """solid.mesh_file's geometry is checked against the box (less the kernel's margin) and
    fluid.dim when it is opened, before a .geo is meshed: Cook's panel (48 x 60, in a 1 cm box)
    meshed at h/2 for minutes into gigabytes; a disk half outside ran; a 3D box in a 2D case
    was a traceback after meshing."""
    from pathlib import Path

    cook = Path(__file__).resolve().parent.parent / "meshes" / "cook.geo"
    (tmp_path / "half.geo").write_text('SetFactory("OpenCASCADE");\nDisk(1) = {0, 0.5, 0, 0.2};\n'
                                       "Physical Surface(1) = {1};\n")
    (tmp_path / "box.geo").write_text('SetFactory("OpenCASCADE");\nBox(1) = {0.4, 0.4, 0.4, 0.2, 0.2, 0.2};\n'
                                      "Physical Volume(1) = {1};\n")
    (tmp_path / "inside.geo").write_text('SetFactory("OpenCASCADE");\nDisk(1) = {0.5, 0.5, 0, 0.2};\n'
                                         "Physical Surface(1) = {1};\n")
    margin = 3 * (1 / 32)  # peskin4: (4 / 2 + 1) h at n = 32
    within = rf"; along each axis it must lie within \[{margin:.6g}, {1 - margin:.6g}\]"
    for name, said in ((cook, r"its geometry spans \[0, 48\] x \[0, 60\]" + within),
                       (tmp_path / "half.geo", r"its geometry spans \[-0.2, 0.2\] x \[0.3, 0.7\]" + within),
                       (tmp_path / "box.geo", r"its geometry is 3D, the case 2D \(fluid.dim\)")):
        case = collagen_case('solid.shape="mesh"', f'solid.mesh_file="{name}"', 'solid.initial="uniform"')
        with pytest.raises(ConfigError, match=rf"^solid.mesh_file = '{re.escape(str(name))}': {said}"):
            run_case(case, tmp_path / "out")
        assert [p.name for p in (tmp_path / "out").iterdir()] == [".fsi.lock"]  # nothing of a run's
    inside = collagen_case('solid.shape="mesh"', f'solid.mesh_file="{tmp_path / "inside.geo"}"', 'solid.initial="uniform"')
    structure, X = build_structure(inside)
    assert np.allclose(np.linalg.norm(structure.reference_positions - 0.5, axis=1), 0.2)
    # A disk touching the margin, as the built-in disk may: OpenCASCADE pads its box by 1e-7.
    (tmp_path / "edge.geo").write_text(f'SetFactory("OpenCASCADE");\nDisk(1) = {{0.5, 0.5, 0, {0.5 - margin!r}}};\n'
                                       "Physical Surface(1) = {1};\n")
    build_structure(collagen_case('solid.shape="mesh"', f'solid.mesh_file="{tmp_path / "edge.geo"}"',
                                  'solid.initial="uniform"'))

def test_study_never_reports_an_earlier_studys_summary(tmp_path):
    """A case that fails now is reported failed, not with the summary a previous study left in
    its folder; cases sharing a name (one folder) are refused before any runs."""
    from fsi.studies import batch

    ok = membrane_case("name=\"m\"", "time.t_end=0.01")
    assert [s["name"] for s in batch.run_cases([ok], tmp_path, poll=0.1, echo=lambda *a: None)] == ["m"]
    blows_up = membrane_case("name=\"m\"", f"time.dt={20 * 0.6 * stable_dt(membrane_case())!r}", "time.t_end=1.0")
    assert batch.run_cases([blows_up], tmp_path, poll=0.1, echo=lambda *a: None) == []
    assert not (tmp_path / "m" / "summary.toml").exists()
    with pytest.raises(ConfigError, match=r"name: the cases of a study need distinct names, got \['m'\]"):
        batch.run_cases([ok, ok], tmp_path / "twice")
    assert not (tmp_path / "twice" / "m").exists()


def test_a_series_row_is_of_the_midpoint_configuration(tmp_path):
    """Each row is at t^{n+1/2}, where the solid is solved: its area and shape are of X^{n+1/2},
    not of the X^{n+1} the step ends at."""
    run = Run(membrane_case("time.t_end=0.01"), tmp_path)
    run.execute()
    s, Xh = read_series(tmp_path / "series.csv"), run.solver.X_half
    assert s["t"][-1] == pytest.approx(run.solver.t - 0.5 * run.dt, rel=1e-12)
    area = run.structure.enclosing
    assert s["area"][-1] == pytest.approx(enclosed_measure(Xh, area), rel=1e-12)
    assert s["shape"][-1] == pytest.approx(shape_mode(Xh, area), rel=1e-12, abs=1e-15)
    assert s["area"][-1] != pytest.approx(enclosed_measure(run.solver.X, area), rel=1e-12)


def test_the_cfl_guard_trips_at_its_limit(tmp_path):
    """max|v| dt/h just under time.cfl_limit passes the step check, just over it stops the run
    (the far-too-large-dt tests do not place the threshold)."""
    run = Run(membrane_case("time.t_end=0.01"), tmp_path)
    rep = run.solver.step(run.dt)
    speed = run.case.time.cfl_limit * run.grid.h / run.dt
    run._check(dataclasses.replace(rep, max_speed=0.99 * speed), "membrane: step 1")
    with pytest.raises(InstabilityError, match="exceeds time.cfl_limit"):
        run._check(dataclasses.replace(rep, max_speed=1.01 * speed), "membrane: step 1")
    run.close()


def test_a_full_disk_stops_the_run_with_its_step_and_loses_nothing(tmp_path):
    """A write fails for real mid-run (a snapshot's file is /dev/full, which refuses every write
    with ENOSPC, as a full disk does): the run stops with one line naming the step, the cause
    and the checkpoint kept; resumed once there is room, the series is the uninterrupted run's
    bitwise, and the snapshot is taken."""
    case = membrane_case("time.t_end=0.5", "output.checkpoint_every=20", "output.snapshot_times=[0.0, 0.1, 0.3]")
    path = write_case(tmp_path, case)
    run_case(case, tmp_path / "whole")
    out = tmp_path / "out"
    out.mkdir()
    full = out / "snapshot_002.npz.tmp.npz"  # where save_snapshot writes before its rename
    full.symlink_to("/dev/full")
    failed = run_cli("run", str(path), "-o", str(out))
    err = failed.stderr
    assert failed.returncode == 2 and "Traceback" not in err, err
    with np.load(out / checkpoint.NAME) as z:
        step = int(z["step"])
    rows = data_rows(out / "series.csv")  # row 0 (t = 0) and steps 1 .. n: step n took the snapshot
    assert 0 < step < rows - 1 and f": step {rows - 1}, t = " in err
    assert f"writing the output failed ([Errno 28] No space left on device: '{out / 'snapshot_002.npz'}')" in err
    assert f"its checkpoint of step {step}; make room and continue with --resume {out}" in err
    assert err.count("\n") == 2  # the progress line and the error: no traceback of numpy's either
    assert not full.is_symlink()  # the half-written file removed (here: the link; so there is room)
    done = run_cli("run", str(path), "--resume", str(out))
    assert done.returncode == 0, done.stderr
    assert_series_equal(out / "series.csv", tmp_path / "whole" / "series.csv", rtol=0)
    assert sorted(p.name for p in out.glob("snapshot_*")) == ["snapshot_000.npz", "snapshot_001.npz",
                                                               "snapshot_002.npz"]


@pytest.mark.parametrize("sets, match", [
    (["time.dt=1e300"], r"time\.dt = 1e\+300 s is longer than time\.t_end = 0\.001 s"),
    (["time.dt=1e-4", "time.t_end=2e-5"], r"time\.dt = 0\.0001 s is longer than time\.t_end = 2e-05 s"),
    (["time.t_end=1e-16"], r"the auto time\.dt .* is longer than time\.t_end = 1e-16 s"),
    (["fluid.density=1e-320"], r"the auto time\.dt .* = 0 s is not a positive finite number")])
def test_a_time_step_longer_than_the_run_or_not_positive_is_refused(tmp_path, sets, match):
    """Before anything is written (a run of no step crashed in its progress report, after its
    first outputs)."""
    with pytest.raises(ConfigError, match=match):
        Run(collagen_case(*sets), tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_the_default_case_runs_to_its_end(tmp_path):
    """`fsi case default` as it is (n = 128, 1 ms, ~2.5 min): with the old leak guard of 1 h its
    boundary noise stopped it at step 236 of 987."""
    summary = run_case(cfg.Case(), tmp_path)
    assert summary["steps"] == 987 and summary["ratio_end"] > 0
    assert data_rows(tmp_path / "series.csv") == 988


def _damage_checkpoint(out, **changes):
    path = out / checkpoint.NAME
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            del data[k]
        else:
            data[k] = v(data[k]) if callable(v) else v
    np.savez(path, **data)


@pytest.mark.parametrize("damage, match", [
    (lambda out: _damage_checkpoint(out, v=None), r"is not an fsi checkpoint \(it has no v\)"),
    (lambda out: _damage_checkpoint(out, v=lambda v: v[:, :16, :16]), r"v has shape \(2, 16, 16\), this run \(2, 32, 32\)"),
    (lambda out: _damage_checkpoint(out, X=lambda X: X[:10]), r"X has shape \(10, 2\), this run \(\d+, 2\)"),
    (lambda out: _damage_checkpoint(out, t=np.nan), "t is not finite"),
    (lambda out: _damage_checkpoint(out, step=-5), "step = -5 is not a count"),
    (lambda out: (out / "series.csv").unlink(), r"series.csv cannot be read \(No such file or directory\)"),
    (lambda out: (out / "series.csv").write_text((out / "series.csv").read_text().replace("energy_ratio", "ratio")),
     "its header is not a series'"),
    (lambda out: (out / "series.csv").write_text((out / "series.csv").read_text().replace("\n1,", "\n1x,", 1)),
     f"series.csv, line 3: not {len(COLUMNS)} numbers")])
def test_a_damaged_checkpoint_or_series_is_refused_before_any_step(tmp_path, damage, match):
    """Foreign or damaged resume data: one error naming what does not fit, before anything is
    run or written (they were KeyErrors, broadcasting errors, or crashes after the whole run)."""
    out = tmp_path / "out"
    run_case(membrane_case("time.t_end=0.05", "output.checkpoint_every=2"), out)
    damage(out)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(FsiError, match=match):
        run_case(membrane_case("time.t_end=0.1", "output.checkpoint_every=2"), out, resume=True)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


@pytest.mark.parametrize("sets, match", [
    (["solid.spacing=0.001"], r"solid's mesh \(solid\.spacing = 0\.001 h\) [0-9.]+ GB"),
    (["fluid.n=65536"], r"the fluid grid \(fluid\.n = 65536, fluid\.dim = 2\) 773 GB")])
def test_a_case_too_big_for_the_machine_is_refused_before_any_set_up(tmp_path, sets, match):
    """A typo'd spacing (0.001 for 0.5: 2.4e8 mesh nodes) or a huge grid: refused at once, with
    the estimate and its parts (gmsh tried to mesh it and took the machine's memory; numpy's
    allocation failed with a traceback)."""
    from fsi.runner import memory_estimate

    case = collagen_case(*sets)
    need, grid, solid = memory_estimate(case)
    assert need == pytest.approx(0.2e9 + grid + solid) and need > 24e9
    with pytest.raises(ConfigError, match=r"^this case needs about [0-9.e+]+ GB, more than this machine's .*" + match):
        Run(case, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    default = memory_estimate(collagen_case("fluid.n=128"))  # the study's: 0.2 GB a process, measured
    assert 0.2e9 < default[0] < 0.3e9
    graded = memory_estimate(collagen_case("fluid.n=128", "solid.interior_spacing=1.0"))
    assert graded[2] < default[2] / 2  # a graded mesh counted at its own spacings


def test_the_memory_check_can_be_turned_off(monkeypatch):
    """FSI_MEMORY_CHECK=0: a machine whose memory the estimate cannot see (or a leaner solver)."""
    from mpi4py import MPI

    from fsi.runner import _check_memory

    monkeypatch.setenv("FSI_MEMORY_CHECK", "0")

    _check_memory(collagen_case("fluid.n=65536"), MPI.COMM_WORLD)  # no error
    monkeypatch.setenv("FSI_MEMORY_CHECK", "1")
    with pytest.raises(ConfigError, match="FSI_MEMORY_CHECK=0 skips this estimate"):
        _check_memory(collagen_case("fluid.n=65536"), MPI.COMM_WORLD)


def test_a_resume_at_or_past_its_end_runs_nothing_and_says_so(tmp_path, caplog):
    """A finished run resumed (make demo twice), or resumed to an earlier t_end: no step, the
    series as it was, a line saying why, and the summary counts the steps the series holds."""
    import logging

    out = tmp_path / "out"
    first = run_case(membrane_case("time.t_end=0.05"), out)
    series = (out / "series.csv").read_bytes()
    for t_end in ("0.05", "0.02"):
        with caplog.at_level(logging.INFO, logger="fsi"):
            again = run_case(membrane_case(f"time.t_end={t_end}"), out, resume=True)
        assert "nothing to run: the checkpoint is at or past the end asked for" in caplog.text
        assert (out / "series.csv").read_bytes() == series and again["steps"] == first["steps"]
        caplog.clear()


def test_snapshot_times_after_the_end_are_said(tmp_path, caplog):
    import logging

    with caplog.at_level(logging.WARNING, logger="fsi"):
        Run(membrane_case("time.t_end=0.05", "output.snapshot_times=[0.0, 0.02, 0.1]"), tmp_path).close()
    assert "output.snapshot_times [0.1] are after time.t_end = 0.05 s: not taken by this run" in caplog.text


@pytest.mark.parametrize("full_file, snaps, kept", [
    ("snapshot_001.npz.tmp.npz", "[0.0, 0.2]", "its checkpoint of step 20"),  # the end's snapshot
    ("checkpoint.npz.tmp", "[0.0]", "(no checkpoint yet: run it again)")])  # a checkpoint itself
def test_a_full_disk_at_the_end_or_in_a_checkpoint_is_one_line(tmp_path, full_file, snaps, kept):
    """The writes after the last step (the snapshot at t_end, the final checkpoint) and every
    checkpoint's fail as the steps' do: one line naming the file, no temporary left behind."""
    case = membrane_case("time.t_end=0.2", "output.checkpoint_every=20", f"output.snapshot_times={snaps}")
    path = write_case(tmp_path, case)
    out = tmp_path / "out"
    out.mkdir()
    (out / full_file).symlink_to("/dev/full")
    failed = run_cli("run", str(path), "-o", str(out))
    err = failed.stderr
    assert failed.returncode == 2 and "Traceback" not in err and "Exception ignored" not in err, err
    target = out / full_file.replace(".tmp.npz", "").replace(".tmp", "")
    assert f"writing the output failed ([Errno 28] No space left on device: '{target}'); " in err and kept in err
    assert not (out / full_file).is_symlink()


def test_an_explicit_dt_above_the_stability_estimate_is_said(tmp_path, caplog):
    """It may run (the estimate keeps a margin), so a warning, not a refusal; the auto dt none."""
    import logging

    auto = stable_dt(membrane_case())
    with caplog.at_level(logging.WARNING, logger="fsi"):
        Run(membrane_case(f"time.dt={2 * auto!r}", "time.t_end=0.05"), tmp_path / "a").close()
    assert "is above the stability estimate" in caplog.text and "the run may stop as unstable" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fsi"):
        Run(membrane_case("time.t_end=0.05"), tmp_path / "b").close()
    assert "stability estimate" not in caplog.text


def _edit_checkpoint(out, **changes):
    """Rewrite DIR's checkpoint with ``changes`` (None: the entry removed), as another fsi or a
    damaged file would have it."""
    with np.load(out / checkpoint.NAME) as z:
        d = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = np.asarray(v)
    np.savez(out / checkpoint.NAME, **d)


def _ulp_off_steps(dt):
    """A step count k whose sum of k steps of dt, divided by k, is not dt (an older checkpoint's
    inferred dt is then an ulp off)."""
    for k in range(3, 60):
        t = 0.0
        for _ in range(k):
            t += dt
        if t / k != dt:
            return k
    raise AssertionError("t / k == dt for every k")


def test_resumes_keep_the_dt_the_steps_took(tmp_path):
    """The dt a checkpoint records is the run's from then on: one an ulp from this machine's
    auto dt is kept (the resume bitwise); a resume capped at its end with another dt keeps the
    checkpoint's; time.safety may change; a non-finite dt is refused."""
    out = tmp_path / "a"
    first = run_case(membrane_case("time.max_steps=3", "time.t_end=1.0"), out)["dt"]
    bumped = float(np.nextafter(first, 1.0))
    _edit_checkpoint(out, dt=bumped)
    assert run_case(cfg.load_case(out / "case.toml", ["time.max_steps=6"]), out, resume=True)["dt"] == bumped
    out = tmp_path / "b"
    run_case(membrane_case("time.max_steps=3", "time.t_end=1.0"), out)
    done = run_case(cfg.load_case(out / "case.toml", [f"time.dt={first / 2!r}"]), out, resume=True)
    assert done["steps"] == 3 and done["dt"] == first
    more = run_case(cfg.load_case(out / "case.toml", ["time.safety=0.3", "time.max_steps=6"]), out, resume=True)
    assert more["steps"] == 6
    _edit_checkpoint(out, dt=np.nan)
    with pytest.raises(FsiError, match="dt is not finite"):
        run_case(cfg.load_case(out / "case.toml", ["time.max_steps=8"]), out, resume=True)


def test_an_older_checkpoint_knows_its_dt_exactly(tmp_path):
    """An older fsi's checkpoint records no dt: t / k is it to an ulp, and the resume takes the
    dt itself (this run's or the record's), not t / k: resumed with the same dt, it counts from
    step 0; resumed at its end with another dt, it keeps the exact one, so a later resume is
    still bitwise the uninterrupted run (it had recorded t / k, and the next resume snapped to it)."""
    dt = 0.6 * stable_dt(membrane_case())
    k = _ulp_off_steps(dt)
    ref = tmp_path / "ref"
    run_case(membrane_case(f"time.max_steps={k + 1}", "time.t_end=1.0"), ref)
    for name in ("same", "other"):
        out = tmp_path / name
        assert run_case(membrane_case(f"time.max_steps={k}", "time.t_end=1.0"), out)["dt"] == dt
        _edit_checkpoint(out, dt=None, dt_since_step=None, dt_since_t=None)
        if name == "same":
            run_case(cfg.load_case(out / "case.toml", [f"time.max_steps={k + 1}"]), out, resume=True)
            with np.load(out / checkpoint.NAME) as z:
                assert int(z["dt_since_step"]) == 0 and float(z["dt_since_t"]) == 0.0 and float(z["dt"]) == dt
        else:
            done = run_case(cfg.load_case(out / "case.toml", [f"time.dt={dt / 2!r}"]), out, resume=True)
            assert done["dt"] == dt and cfg.load_case(out / "case.toml").time.dt == dt
            run_case(cfg.load_case(out / "case.toml", [f"time.max_steps={k + 1}", 'time.dt="auto"']), out,
                     resume=True)
        assert_series_equal(out / "series.csv", ref / "series.csv", rtol=0)


def test_the_auto_dt_counts_the_fibres_of_the_material_run(tmp_path):
    """The auto dt adds the fibres' modulus of the material the run uses: the case's (in 3D, out
    of plane too: 4 k1 for one family), or the caller's instead of the case's; a Run given
    an HGO material from Python steps at its dt, and its guard's smaller dt counts it too."""
    from fsi.runner import time_step
    from fsi.solid import HolzapfelGasserOgden, NeoHookean

    E, nu, k1 = 2.138e7, 0.27, 5e8

    def ball(material="neo-hookean", params=None):
        return cfg.case_from_dict({"fluid": {"n": 16, "dim": 3}, "solid": {
            "shape": "ball", "centre": [0.5, 0.5, 0.5], "E": E, "nu": nu, "material": material,
            "params": params or {}}, "time": {"t_end": 2e-5}})

    hgo = ball("holzapfel-gasser-ogden", {"k1": k1, "k2": 1.0, "fibres": [[0.0, 0.0, 1.0]]})
    assert time_step(hgo) == pytest.approx(time_step(ball()) * (E / (E + 4 * k1)) ** 0.5, rel=1e-3)
    assert time_step(hgo, NeoHookean(E=E, nu=nu)) == time_step(ball())  # the caller's wins
    made = HolzapfelGasserOgden(E=E, nu=nu, k1=k1, k2=1.0, fibres=[[1.0, 0.0]])
    case = collagen_case("time.t_end=1e-4")
    with Run(case, tmp_path / "a", material=made) as run:
        assert run.dt == time_step(case, made) < 0.5 * time_step(case)
    explicit = collagen_case("time.t_end=1e-4", f"time.dt={time_step(case)!r}")
    with Run(explicit, tmp_path / "b", material=made) as run:
        assert run._smaller_dt(1) == pytest.approx(0.6 * stable_dt(explicit, made))


def test_a_resume_says_which_new_snapshot_times_it_cannot_take(tmp_path, caplog):
    """Snapshot times added on a resume that fall before its checkpoint are named (they were
    skipped without a word); those after it are taken."""
    import logging

    out = tmp_path / "out"
    run_case(membrane_case("time.t_end=0.03", "output.snapshot_times=[0.0, 0.02]"), out)
    with caplog.at_level(logging.WARNING, logger="fsi"):
        run_case(membrane_case("time.t_end=0.05", "output.snapshot_times=[0.0, 0.01, 0.02, 0.04]"), out, resume=True)
    said = [r.message for r in caplog.records if "before the checkpoint" in r.message]
    assert len(said) == 1 and "output.snapshot_times [0.01] are before the checkpoint (t = " in said[0], caplog.text
    assert len(list(out.glob("snapshot_*.npz"))) == 3  # 0, 0.02 and 0.04


def test_a_checkpoint_of_two_ranks_is_refused_serially(tmp_path):
    """A checkpoint written by 2 ranks (one structure state each) resumes on 2 ranks only."""
    out = tmp_path / "out"
    run_case(membrane_case("time.max_steps=3", "time.t_end=1.0"), out)
    with np.load(out / checkpoint.NAME) as z:
        s0 = z["structure_0"]
    _edit_checkpoint(out, ranks=2, structure_1=s0[:0])
    with pytest.raises(FsiError, match=r"written by 2 MPI rank\(s\); resume it with as many: mpirun -n 2 fsi run"):
        run_case(cfg.load_case(out / "case.toml", ["time.max_steps=6"]), out, resume=True)


def test_an_older_checkpoint_resumes_with_another_dt(tmp_path):
    """A checkpoint of an older fsi records no dt, but its steps took one: t / step. A resume
    with another dt counts its steps from the checkpoint's, as with a newer checkpoint (it took
    steps past t_end, counted from 0 at the new dt)."""
    out = tmp_path / "out"
    first = run_case(membrane_case("time.max_steps=3", "time.t_end=1.0"), out)["dt"]
    with np.load(out / checkpoint.NAME) as z:
        older = {k: z[k] for k in z.files if k not in ("dt", "dt_since_step", "dt_since_t")}
    np.savez(out / checkpoint.NAME, **older)
    end = 3 * first + 4.5e-3  # 5 more steps of 1e-3
    more = run_case(cfg.load_case(out / "case.toml", ["time.dt=1e-3", "time.max_steps=0", f"time.t_end={end!r}"]), out,
                    resume=True)
    t = read_series(out / "series.csv")["t"]
    assert more["steps"] == 8 and more["dt"] == 1e-3
    np.testing.assert_allclose(np.diff(t)[3:], [(first + 1e-3) / 2] + [1e-3] * 4, rtol=1e-9)  # t: midpoints
    assert t[-1] + 0.5e-3 == pytest.approx(3 * first + 5e-3, rel=1e-12)


def test_the_progress_bar_clears_what_its_last_line_left(monkeypatch):
    """On a TTY each redraw clears the rest of the line: the text's width varies (t in 5
    significant digits), and a shorter line left the end of the longer one on screen."""
    import io

    from fsi import runner

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    monkeypatch.setattr(runner.sys, "stderr", tty)
    progress = runner._Progress("I", 1e-3, 0.0, 0)
    progress.update(100, 0.71056e-3, 0.0, 0.5)
    progress.update(141, 1e-3, 0.0, 0.278, force=True)
    lines = tty.getvalue().split("\r")[1:]
    assert lines[0].endswith(" s\x1b[K") and "t=0.71056 ms" in lines[0], lines
    assert lines[1].endswith("t=1 ms E/E0=0.2780 ETA 0 s\x1b[K\n"), lines


def test_a_resume_says_no_set_up_warning_again_and_reads_past_a_damaged_record(tmp_path, caplog):
    """A resume repeats neither the unstrained-start nor the long-run warning (the run it
    continues said them); a record damaged after the run does not stop its resume (the
    checkpoint holds the case); -o over a run whose checkpoint is gone says so."""
    import logging

    out = tmp_path / "o"
    run_case(collagen_case('solid.initial="none"', "time.max_steps=1", "time.t_end=1.0"), out)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fsi"):
        run_case(collagen_case('solid.initial="none"', "time.max_steps=2", "time.t_end=1.0"), out, resume=True)
    assert "initial strain energy" not in caplog.text and "a long run" not in caplog.text, caplog.text
    out = tmp_path / "m"
    run_case(membrane_case("time.max_steps=3", "time.t_end=1.0"), out)
    (out / "case.toml").write_text("[fluid]\nnn = 1\n")
    assert run_case(membrane_case("time.max_steps=6", "time.t_end=1.0"), out, resume=True)["steps"] == 6
    (out / checkpoint.NAME).unlink()
    with caplog.at_level(logging.INFO, logger="fsi"):
        run_case(membrane_case("time.max_steps=3", "time.t_end=1.0"), out)
    assert "replaced (it left no checkpoint to resume from)" in caplog.text


def test_a_folder_locked_twice_keeps_its_lock_file(tmp_path):
    """lock_folder twice in one process keeps the first lock's file (closing it would drop the
    POSIX lock)."""
    from fsi import io

    io.lock_folder(tmp_path)
    first = io._LOCKS[os.path.abspath(tmp_path)]
    try:
        io.lock_folder(tmp_path)
        assert io._LOCKS[os.path.abspath(tmp_path)] is first and not first.closed
    finally:
        io.unlock_folder(tmp_path)


def test_sigpipe_stays_ignored_after_petsc_starts():
    """note_signals ignores SIGPIPE even once PETSc has installed its own handler (which would
    end the run with exit 59)."""
    code = ("import os, signal, petsc4py; petsc4py.init(); from petsc4py import PETSc\n"
            "from fsi.errors import note_signals\nnote_signals({})\nos.kill(os.getpid(), signal.SIGPIPE)\n"
            "print('alive')\n")
    env = {k: v for k, v in os.environ.items() if k != "PETSC_OPTIONS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0 and out.stdout == "alive\n", (out.returncode, out.stderr[-500:])


def test_a_full_disk_under_mpirun_says_to_resume_on_as_many_ranks(tmp_path):
    """The full-disk stop of a 2-rank run: its message names the step, the checkpoint kept, and
    that the resume runs on 2 ranks, as it ran (a checkpoint resumes on as many ranks as wrote
    it); resumed so, it finishes."""
    case = membrane_case("time.t_end=0.5", "output.checkpoint_every=20", "output.snapshot_times=[0.0, 0.1, 0.3]")
    path = write_case(tmp_path, case)
    out = tmp_path / "out"
    out.mkdir()
    full = out / "snapshot_002.npz.tmp.npz"  # where save_snapshot writes before its rename
    full.symlink_to("/dev/full")
    failed = run_cli("run", str(path), "-o", str(out), ranks=2)
    err = failed.stderr
    assert failed.returncode != 0 and "Traceback" not in err, err
    with np.load(out / checkpoint.NAME) as z:
        step = int(z["step"])
    assert f"its checkpoint of step {step}; make room and continue with --resume {out} (on 2 MPI ranks, as it ran)" \
        in err, err
    done = run_cli("run", str(path), "--resume", str(out), ranks=2)
    assert done.returncode == 0, done.stderr


def test_an_older_checkpoint_is_told_to_mix_the_shape_columns(tmp_path, caplog):
    """A checkpoint of an fsi before the boundary's facets gave the area and shape columns (it
    records no reference markers) resumes, with a warning that its rows and the new ones differ
    in those columns (the summary's period mixes them); a checkpoint of today's does not warn."""
    import logging

    for name, older in (("today", False), ("older", True)):
        out = tmp_path / name
        run_case(membrane_case("time.max_steps=3", "time.t_end=0.02"), out)
        if older:
            _edit_checkpoint(out, reference=None)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="fsi"):
            run_case(cfg.load_case(out / "case.toml", ["time.max_steps=0"]), out, resume=True)
        told = [r.message for r in caplog.records if "older fsi's" in r.message]
        assert told == ([f"{cfg.load_case(out / 'case.toml').name}: the checkpoint is an older fsi's: its series' area "
                         "and shape rows were computed from the boundary points about solid.centre; the rows from "
                         "here on are from the boundary's facets (the seed case's shape about 1.4x the older), so "
                         "the summary's period mixes the two: run the case afresh for one"] if older else []), told

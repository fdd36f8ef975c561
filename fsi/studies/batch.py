"""Run a set of cases, up to ``jobs`` at once, each in its own process and folder.

Each case is ``python -m fsi run DIR/<case>/case.toml -o DIR/<case>`` with its log in
``DIR/<case>/run.log``; this parent shows their progress and collects their summaries.
A failed case does not stop the others; its log tail is reported.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

from fsi import config as cfg
from fsi import petsc_options
from fsi.errors import EXIT_STATUS, ConfigError, FsiError, Interrupted, note_signals
from fsi.io import lock_folder, make_folder, unlock_folder


def _error_line(path: Path) -> str:
    """The error a failed case printed (its first line), else the log's last line."""
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    errors = [ln for ln in lines if ln.startswith("fsi: error:") or "Error" in ln.split(":")[0]]
    return errors[-1] if errors else (lines[-1] if lines else "")


def _last_line(path: Path) -> str:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 400))
            lines = fh.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else ""
    except OSError:
        return ""


def _unused_options_line(path: Path) -> str:
    """A case's log line saying which of its PETSc options went unread (fsi.runner), if any."""
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return next((ln.split(" ", 1)[-1] for ln in lines if petsc_options.UNUSED in ln), "")


def run_cases(cases: list[cfg.Case], outdir, jobs: int = 2, poll: float = 2.0, echo=print,
              extra_args=(), before=None, resume=False, hold=False) -> list[dict]:
    """Run ``cases``, each in ``outdir/<case name>``; their summaries, in the cases' order."""
    return run_case_sets({"": cases}, outdir, jobs, poll, echo, extra_args, before, resume, hold)[""]


def run_case_sets(sets: dict[str, list[cfg.Case]], outdir, jobs: int = 2, poll: float = 2.0,
                  echo=print, extra_args=(), before=None, resume=False, hold=False) -> dict[str, list[dict]]:
    """Run several sets of cases side by side, set ``key``'s in ``outdir/key/<case name>`` (``""``:
    straight in ``outdir``), up to ``jobs`` at once over all sets; the summaries per set.
    ``extra_args`` (command-line words, e.g. the solid's PETSc options) end each case's
    ``fsi run`` command line; ``before()`` is called once the folder is made, before any case.
    ``resume``: a case whose folder holds its summary under the same record is kept as it is; one
    with a checkpoint goes on from it (``fsi run --resume``, which refuses another case's); the
    others run afresh. The study holds ``outdir``'s lock (fsi.io.lock_folder) while it runs, and
    with ``hold`` after it returns too (fsi study's table and figures are written then)."""
    def folder(key, case):  # where a case runs, relative to outdir
        return str(Path(key) / case.name) if key else case.name

    folders = [(folder(key, case), case) for key, cases in sets.items() for case in cases]
    names = [name for name, _ in folders]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:  # one folder for two cases running side by side: each would overwrite the other
        raise ConfigError(f"name: the cases of a study need distinct names, got {twice} more than once "
                          f"(a --set name=... renames every case)")
    run_files = [f for f in ("series.csv", "checkpoint.npz") if (Path(outdir) / f).exists()]
    if run_files:
        raise FsiError(f"-o {outdir}: one run's folder (its {run_files[0]}): a study there would mix its output with "
                       f"the run's, and fsi plot could draw neither; give the study a folder of its own")
    if resume:
        _same_cases(Path(outdir), folders)
    out = make_folder(outdir)  # once the cases are known to fit in it
    lock_folder(out)  # a second study into the same folder is refused
    try:
        return _run_sets(sets, folders, folder, out, jobs, poll, echo, extra_args, before, resume)
    finally:
        if not hold:
            unlock_folder(out)


def _run_sets(sets, folders, folder, out, jobs, poll, echo, extra_args, before, resume):
    from fsi.runner import time_step

    for name, _ in folders:  # a case folder fsi cannot write in: said now, not as a traceback mid-study
        if (out / name).exists():
            make_folder(out / name, own=lambda f: f in ("case.toml", "run.log", "summary.toml"))
    if before is not None:
        before()
    # Longest first (by step count) keeps the jobs busy to the end.
    pending = sorted(folders, key=lambda fc: -fc[1].time.t_end / time_step(fc[1]))
    running: dict[str, tuple[subprocess.Popen, object]] = {}
    failed: dict[str, str] = {}
    env = dict(os.environ, OMP_NUM_THREADS="1")  # the cases run side by side
    # A signal to the study alone (kill PID; Ctrl-C reaches the cases too) is passed on to its
    # cases, which stop after a whole step with a checkpoint; the study waits for them (a second
    # signal too), so none runs on orphaned where a --resume would run the same case beside it.
    stop: dict[str, int] = {}
    restore_signals = note_signals(stop)
    try:
        stopped = _run(pending, running, failed, stop, jobs, poll, out, env, extra_args, resume, echo)
    finally:
        restore_signals()
    if stop:
        early = sum(not (out / name / "checkpoint.npz").exists() for name in stopped)  # in their set-up
        said = f"{len(stopped) - early} running case(s) stopped (after a whole step, with a checkpoint)"
        said += f", {early} in their set-up (no checkpoint: they start afresh)" if early else ""
        raise Interrupted(f"study stopped by {signal.Signals(stop['sig']).name}: {said}, {len(pending)} not "
                          f"started; the same fsi study command with --resume goes on, keeping the cases done",
                          EXIT_STATUS[stop["sig"]])
    summaries: dict[str, list[dict]] = {key: [] for key in sets}
    for key, cases in sets.items():
        for case in cases:
            f = out / folder(key, case) / "summary.toml"
            if f.exists() and folder(key, case) not in failed:
                summaries[key].append(tomllib.loads(f.read_text()))
    if failed:
        names = ", ".join(failed)
        echo(f"{len(failed)} case(s) failed: {names}; see their run.log")
    return summaries


def _same_record(record: Path, text: str) -> bool:
    """Whether the case record ``record`` is ``text``: as written, or as this fsi writes what it
    says (an older fsi's record lacks the keys added since)."""
    if not record.exists():
        return False
    if record.read_text() == text:
        return True
    try:
        return cfg.dumps(cfg.load_case(record), record=True) == text
    except ConfigError:
        return False


def _same_cases(out: Path, folders):
    """--resume: refuse, before anything in ``out`` changes, when a case there that finished or
    has a checkpoint was another case (its record's physics differ: a resume of it would fail,
    after its record and summary had been replaced)."""
    from fsi.runner import RESUMABLE_CHANGES, _physics, physics_changes

    for name, case in folders:
        d = out / name
        record = d / "case.toml"
        if not (record.exists() and ((d / "summary.toml").exists() or (d / "checkpoint.npz").exists())):
            continue
        try:
            then = cfg.load_case(record)
        except ConfigError:  # unreadable now (its files moved, say): the case's own resume decides
            continue
        said = physics_changes(_physics(then), _physics(case))
        if said:
            raise ConfigError(f"--resume {out}: case {name} there is another case ({said}); resume with the "
                              f"settings it ran with (only {RESUMABLE_CHANGES} may change), or give "
                              f"another -o (without --resume, the study starts over there)")


def _run(pending, running, failed, stop, jobs, poll, out, env, extra_args, resume, echo) -> list[str]:
    """The study's loop: cases started up to ``jobs`` at once, their progress echoed, their ends
    noted, until all have run; once a signal is noted in ``stop``, it is passed on to the
    running cases, no more start, and the loop ends when those have stopped (their names)."""
    last_echo, said_unused, stopped, passed = 0.0, "", [], False
    while running or (pending and not stop):
        if stop and not passed:
            passed = True
            for p, _ in running.values():
                if p.poll() is None:
                    p.send_signal(stop["sig"])
        while pending and len(running) < jobs and not stop:
            name, case = pending.pop(0)
            d = out / name
            d.mkdir(parents=True, exist_ok=True)
            record, text = d / "case.toml", cfg.dumps(case, record=True)
            if resume and (d / "summary.toml").exists() and _same_record(record, text):
                echo(f"case {name} done before: kept")
                continue
            again = resume and (d / "checkpoint.npz").exists()
            if not resume and (d / "series.csv").exists():  # said here: the case's own note is in its run.log
                from fsi.runner import _physics, earlier_run

                echo(f"case {name}: the earlier output in {d} is replaced ({earlier_run(d, _physics(case), '--resume')})")
            record.write_text(text)
            (d / "summary.toml").unlink(missing_ok=True)  # an earlier study's: not this run's result
            logf = open(d / "run.log", "a" if again else "w")
            where = ["--resume" if again else "-o", str(d)]
            p = subprocess.Popen([sys.executable, "-m", "fsi", "run", str(record), *where, *extra_args],
                                 stdout=logf, stderr=subprocess.STDOUT, env=env)
            running[name] = (p, logf)
        for name, (p, logf) in list(running.items()):
            if p.poll() is not None:
                logf.close()
                del running[name]
                if passed and p.returncode in (EXIT_STATUS[stop["sig"]], -stop["sig"]):
                    stopped.append(name)  # by the signal passed on (in its set-up: killed, no checkpoint)
                    echo(f"case {name} stopped: {_last_line(out / name / 'run.log') or 'in its set-up'}")
                elif p.returncode != 0:
                    failed[name] = _error_line(out / name / "run.log")
                    echo(f"case {name} FAILED (exit {p.returncode}): {failed[name]}")
                else:
                    echo(f"case {name} done")
                if not said_unused:  # the cases share their PETSc options: said once
                    said_unused = _unused_options_line(out / name / "run.log")
                    if said_unused:
                        echo(said_unused)
        if running and time.monotonic() - last_echo > 10 * poll:
            last_echo = time.monotonic()
            for name in running:
                line = _last_line(out / name / "run.log")
                if line:  # nothing yet while the case sets up
                    echo(f"  {line}")
        time.sleep(min(poll, 0.2) if stop else poll if running else 0)
    return stopped


def summary_table(summaries: list[dict], labels: dict[str, str] | None = None) -> str:
    """The end-of-study table: per case the period, E/E0 at 0.28 ms and at the end, the area
    drift and the wall time."""
    labels = labels or {}
    width = max([12] + [len(labels.get(s["name"], s["name"])) + 2 for s in summaries])  # a sweep's long names
    head = f"{'case':<{width}}{'n':>5}{'dt (s)':>11}{'steps':>7}{'period (ms)':>13}{'E/E0 0.28ms':>13}" \
           f"{'E/E0 end':>10}{'area drift':>12}{'wall (s)':>10}"
    rows = [head, "-" * len(head)]
    for s in summaries:
        period = f"{s['period'] * 1e3:>13.4f}" if math.isfinite(s["period"]) else f"{'-':>13}"
        early = f"{s['ratio_028ms']:>13.4f}" if math.isfinite(s["ratio_028ms"]) else f"{'-':>13}"
        changed = "*" if s.get("dt_since_step") else " "  # (an older fsi's summary has no dt_since_step)
        rows.append(f"{labels.get(s['name'], s['name']):<{width}}{s['n']:>5}{s['dt']:>10.3e}{changed}{s['steps']:>7}"
                    f"{period}{early}{s['ratio_end']:>10.4f}"
                    f"{s['area_drift_end'] * 100:>11.3f}%{s['wall_seconds']:>10.1f}")
    if any(not math.isfinite(s["period"]) for s in summaries):
        rows.append("period -: the run holds under two periods of the shape oscillation (t_end too short)")
    if any(not math.isfinite(s["ratio_028ms"]) for s in summaries):
        rows.append("E/E0 0.28ms -: the run ends before 0.28 ms, or its rows are more than 0.028 ms apart there")
    for s in summaries:
        if s.get("dt_since_step"):
            rows.append(f"dt *: {labels.get(s['name'], s['name'])} took this dt from step {s['dt_since_step']} on "
                        f"(a resume changed it; the steps before took another)")
    return "\n".join(rows)

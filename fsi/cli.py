"""The command line: ``fsi run``, ``fsi study``, ``fsi plot``, ``fsi case``."""

from __future__ import annotations

import argparse
import errno
import logging
import os
import signal
import sys
import threading
import tomllib
import warnings
import zipfile
from pathlib import Path

import fsi
from fsi import petsc_options
from fsi.errors import FsiError, Interrupted


def _rank():
    try:
        from mpi4py import MPI

        return MPI.COMM_WORLD.rank
    except ImportError:  # pragma: no cover - mpi4py is a dependency
        return 0


class _Console:
    """sys.stdout or sys.stderr, whose writes fail quietly once the console is gone (EPIPE: its
    reader closed the pipe, a ``| head``; EIO: the terminal hung up): the run or study goes on to its end,
    its files whole, instead of stopping at its next line of progress. The stream's descriptor
    then points at /dev/null, so the interpreter's last flush succeeds too."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except OSError as e:
            self._gone(e)
            return len(text)

    def flush(self):
        try:
            self._stream.flush()
        except OSError as e:
            self._gone(e)

    def _gone(self, error):
        if error.errno not in (errno.EPIPE, errno.EIO):  # a full disk, say: a real failure, said
            raise error
        _to_devnull(self._stream)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _to_devnull(stream):
    """Point ``stream``'s descriptor at /dev/null: what it still buffers, and the interpreter's
    last flush, then go nowhere instead of failing again."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, stream.fileno())
        os.close(null)
    except (OSError, ValueError):  # no descriptor (a captured stream): its writes still fail quietly
        pass


def _open_closed_streams():
    """A standard stream closed when fsi started (2>&-) is /dev/null instead: else the first file
    the run opens takes its descriptor, and PETSc's and MPI's messages, and fsi's, went into it."""
    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)  # the lowest free descriptor: this one
            if null != fd:  # pragma: no cover - a lower one was free too (opened above)
                os.dup2(null, fd)
                os.close(null)
            setattr(sys, name, open(fd, "r" if fd == 0 else "w", closefd=False))


def _setup_logging():
    # Rank-aware: rank 0 reports progress, other ranks only warnings.
    rank = _rank()
    # Only fsi's own messages at info: the JIT compilers log every compile at info.
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(message)s", datefmt="%H:%M:%S",
                        stream=sys.stderr)
    logging.getLogger("fsi").setLevel(logging.INFO if rank == 0 else logging.WARNING)
    # distutils, compiling a new form for the JIT, sets the root logger to INFO: its gcc command
    # lines then came among fsi's messages. Others' messages below WARNING are not shown.
    for handler in logging.getLogger().handlers:
        handler.addFilter(lambda r: r.levelno >= logging.WARNING or r.name == "fsi" or r.name.startswith("fsi."))
    # Warnings through the log (as dolfinx's import makes them anyway), fsi's own (a user's energy
    # not stress-free, say) as one line each, without fsi's file and source line.
    logging.captureWarnings(True)
    here, default = os.path.dirname(os.path.abspath(__file__)), warnings.formatwarning

    def formatwarning(message, category, filename, lineno, line=None):
        if issubclass(category, UserWarning) and os.path.abspath(filename).startswith(here + os.sep):
            return f"fsi: warning: {message}"
        return default(message, category, filename, lineno, line)
    warnings.formatwarning = formatwarning


def cmd_run(args):
    from fsi import config as cfg
    from fsi.runner import run_case

    if args.case is None:  # --resume DIR alone continues DIR's run as recorded
        if not args.resume:
            raise FsiError("fsi run: give a case file (fsi run CASE.toml -o DIR), or --resume DIR to continue "
                           "DIR's run (its DIR/case.toml)")
        args.case = str(Path(args.resume) / "case.toml")
        if not Path(args.resume).is_dir():
            raise FsiError(f"--resume {args.resume}: no such folder")
        if not Path(args.case).is_file():
            raise FsiError(f"--resume {args.resume}: no case.toml there (not a run's folder?); give the case file "
                           f"too: fsi run CASE.toml --resume {args.resume}")
    case = cfg.load_case(args.case, args.set)
    _keep_users_case_file(Path(args.case), Path(args.resume or args.output), bool(args.resume))
    try:
        summary = run_case(case, args.resume or args.output, resume=bool(args.resume))
    except Interrupted as e:  # collective: every rank stopped after the same step
        from mpi4py import MPI

        if _rank() == 0:
            print(f"fsi: {e}", file=sys.stderr, flush=True)
        # Rank 0 alone exits with the signal's status, once it has said why: Open MPI 5's mpirun
        # tears the job down at the first rank to exit non-zero, and rank 0's message was lost.
        MPI.COMM_WORLD.Barrier()
        return e.status if _rank() == 0 else 0
    from fsi.studies.batch import summary_table

    logging.getLogger("fsi").info("summary:\n%s", summary_table([summary]))  # the study's table, one row
    return 0


# The keys of the first fsi that wrote run records (cd3def7): any record of fsi's has them all.
FIRST_RECORD_KEYS = frozenset(
    ["name"] + [f"fluid.{k}" for k in ("n", "length", "dim", "density", "viscosity", "scheme", "threads")]
    + [f"solid.{k}" for k in ("kind", "shape", "mesh_file", "centre", "radius", "material", "E", "nu", "degree",
                              "spacing", "interior_spacing", "initial", "compression", "reuse_jacobian",
                              "stiffness", "semi_axes")]
    + ["ib.kernel"] + [f"time.{k}" for k in ("t_end", "dt", "safety", "max_steps")]
    + [f"output.{k}" for k in ("series_every", "snapshot_times", "fields", "progress_seconds")])


def _keys(text):
    """The keys of a case file's text, "section.key" ("name" at the top)."""
    keys = set()
    for k, v in tomllib.loads(text).items():
        keys |= {f"{k}.{sub}" for sub in v} if isinstance(v, dict) else {k}
    return keys


def _keep_users_case_file(path: Path, out: Path, resume: bool = False):
    """Refuse to run when out/case.toml, where the run writes its case record, is there but not
    one fsi wrote (the record would overwrite it: the user's comments and layout lost), whether
    it is the case file run or another. A record fsi wrote (headed cfg.RECORD_HEADER; an older
    fsi's, or an untouched ``fsi case``: lines of its own dump, with every key the first records had), the way
    to resume, may be rewritten."""
    from fsi import config as cfg
    from fsi.errors import ConfigError

    record = out / "case.toml"
    if not record.is_file():
        return
    try:
        text = record.read_text()
    except (OSError, UnicodeDecodeError):  # not readable as text: not fsi's
        text = ""
    if text.startswith(cfg.RECORD_HEADER):
        return
    try:  # an older fsi's record (or an untouched fsi case): lines of its own dump, each key of the first records
        dump = cfg.dumps(cfg.load_case(record))
        if set(text.splitlines()) <= set(dump.splitlines()) and _keys(text) >= FIRST_RECORD_KEYS:
            return
    except ConfigError:  # not loadable alone: not known to be fsi's, so kept
        pass
    flag = "--resume" if resume else "-o"
    if path.resolve() == record.resolve():
        fix = "copy it elsewhere and give the copy" if resume else "give another -o folder"
        raise ConfigError(f"{path} is the file the run writes its case record to ({flag} {out}), and fsi did not "
                          f"write it: it would be overwritten, your comments with it; {fix}")
    raise ConfigError(f"{flag} {out}: its case.toml, where the run writes its case record, is not one fsi wrote: it "
                      f"would be overwritten, your comments with it; move it out of {out}, or give another folder")


def _one_process(command):
    """fsi study and fsi plot run as one process: under mpirun each rank would run the whole
    study into the same folder (its cases' own processes then fail to start MPI, and the ranks
    hung at the end)."""
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover - mpi4py is a dependency
        return
    # mpirun -n 1 too: its environment (Open MPI's OMPI_COMM_WORLD_SIZE, MPICH's PMI_SIZE) passed
    # on to the study's own case processes makes their MPI_Init fail, and the study then hung.
    # (Not PMIX_RANK: a singleton's children, a study started from a Python that imported
    # mpi4py, have it too, and run.)
    launched = command == "study" and any(k in os.environ for k in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE"))
    if MPI.COMM_WORLD.size > 1 or launched:
        why = "it starts its cases itself (-j JOBS at once)" if command == "study" else "it needs no ranks"
        raise FsiError(f"fsi {command} runs as one process, not under mpirun ({MPI.COMM_WORLD.size} ranks): "
                       f"{why}; to run one case in parallel use mpirun -n P fsi run CASE.toml")


def cmd_study(args):
    from fsi import plotting
    from fsi.studies import batch, collagen, sweep

    _one_process("study")
    if args.name != ["collagen"]:
        return _own_study(args)
    if args.vary:
        raise FsiError("--vary is for a study of your own case files (fsi study A.toml ... --vary "
                       "section.key=v1,v2); the collagen study's cases are Table 1's")
    if args.compare_schemes:
        return _compare_schemes(args)
    cases = collagen.cases(quick=args.quick, overrides=args.set)  # validated before any run
    sweep.check_user_code(cases)
    out = Path(args.output)
    summaries = batch.run_cases(cases, out, jobs=args.jobs, extra_args=args.solid_options, hold=True,
                                before=lambda: _start_record(out, "collagen"), resume=args.resume)
    if not summaries:
        return _none_finished(out)
    labels = {s.case: f"{s.case} ({s.molar:.2f} M)" for s in collagen.TABLE1}
    table = batch.summary_table(summaries, labels)
    print(table)
    (out / "summary.txt").write_text(table + "\n")
    drawn = plotting.draw_collagen_study(out)
    print(f"figures: {', '.join(str(p) for p in drawn)}")
    if len(drawn) < 2:
        print("fig1_snapshots.png not drawn: case III wrote no snapshots (output.snapshot_times)")
    return 0 if len(summaries) == len(cases) else 1


def _own_study(args):
    """fsi study A.toml [B.toml ...] [--vary ...]: each case in DIR/<name>, the table, the figure."""
    from fsi import plotting
    from fsi.studies import batch, sweep

    if "collagen" in args.name:
        raise FsiError(f"fsi study {' '.join(args.name)}: collagen is a study of its own; give it alone")
    odd = [f for f in args.name if not f.endswith(".toml") and not Path(f).is_file()]
    if odd:
        raise FsiError(f"fsi study {' '.join(odd)}: neither the collagen study nor a case file (.toml)")
    for flag, given in (("--quick", args.quick), ("--compare-schemes", args.compare_schemes)):
        if given:
            raise FsiError(f"{flag} is for the collagen study; a study of your own takes your case files as "
                           f"they are (--set changes any value)")
    sources = sweep.cases(args.name, args.set, args.vary)  # validated before any run
    cases = [case for _, case in sources]
    sweep.check_user_code(cases)
    out = Path(args.output)
    for f, case in sources:  # the study writes each case's record there
        _keep_users_case_file(Path(f), out / case.name)
    summaries = batch.run_cases(cases, out, jobs=args.jobs, extra_args=args.solid_options, hold=True,
                                before=lambda: _start_record(out, "cases", cases), resume=args.resume)
    if not summaries:
        return _none_finished(out)
    table = batch.summary_table(summaries)
    print(table)
    (out / "summary.txt").write_text(table + "\n")
    print(f"figure: {plotting.draw_cases_study(out, [c.name for c in cases])[0]}")
    return 0 if len(summaries) == len(cases) else 1


def _none_finished(out: Path) -> int:
    """A study of which no case finished: no table, no figure (exit 1, as for a failed case)."""
    print(f"no case finished: see each case's run.log under {out}")
    return 1


# Each kind of study's figures in its folder: a study in a folder of another kind removes the
# other kinds' (fsi plot draws by the kind study.toml names).
_FIGURES = {"collagen": ("fig2_energy_ratio.png", "fig1_snapshots.png"),
            "compare-schemes": ("fig2_compare_schemes.png",), "cases": ("fig_energy_ratio.png",)}


def _start_record(out: Path, kind: str, cases=()):
    """DIR/study.toml, written before the cases run (fsi plot reads it): the study's kind (and
    its cases' names); the figures of other kinds in DIR go."""
    from fsi.studies import sweep

    sweep.write_record(out, kind, cases)
    for other, figures in _FIGURES.items():
        for fig in figures if other != kind else ():
            (out / fig).unlink(missing_ok=True)


def _compare_schemes(args):
    """The five cases on each scheme, in DIR/<scheme>/<case>; both tables; the comparison figure."""
    from fsi import plotting
    from fsi.studies import batch, collagen, sweep

    sets = collagen.scheme_cases(quick=args.quick, overrides=args.set)  # all validated before any run
    sweep.check_user_code([c for cases in sets.values() for c in cases])
    out = Path(args.output)
    summaries = batch.run_case_sets(sets, out, jobs=args.jobs, extra_args=args.solid_options, hold=True,
                                    before=lambda: _start_record(out, "compare-schemes"), resume=args.resume)
    if not any(summaries.values()):
        return _none_finished(out)
    labels = {s.case: f"{s.case} ({s.molar:.2f} M)" for s in collagen.TABLE1}
    tables = []
    for scheme, kernel in collagen.SCHEMES.items():
        table = batch.summary_table(summaries[scheme], labels)
        (out / scheme / "summary.txt").write_text(table + "\n")
        tables.append(f"{scheme} scheme, kernel {kernel}:\n{table}")
        if summaries[scheme]:
            plotting.draw_collagen_study(out / scheme)
    text = "\n\n".join(tables)
    print(text)
    (out / "summary.txt").write_text(text + "\n")
    plotting.draw_compare_schemes(out)
    print(f"figure: {out / 'fig2_compare_schemes.png'} (and each scheme's own in {out}/<scheme>/)")
    return 0 if all(len(summaries[k]) == len(v) for k, v in sets.items()) else 1


def cmd_plot(args):
    from fsi import plotting
    from fsi.studies import sweep
    from fsi.studies.collagen import SCHEMES

    _one_process("plot")
    d = Path(args.directory)
    if not d.is_dir():
        what = "not a folder" if d.exists() else "no such folder"
        raise FsiError(f"fsi plot {d}: {what} (give the -o folder of an fsi study or run)")
    try:
        kind, names = sweep.read_record(d)
        if (d / "series.csv").exists():  # one run's folder: its E/E0 and area drift
            here = d.resolve().name  # (fsi plot . has no name of its own)
            name = tomllib.loads((d / "case.toml").read_text()).get("name", here) if (d / "case.toml").exists() \
                else here
            print(f"figure: {plotting.draw_cases_study(d, ['.'], [name])[0]}")
        elif kind == "cases":  # a study of one's own
            path, missing = plotting.draw_cases_study(d, names)
            print(f"figure: {path}" + (f" (no output yet: {', '.join(missing)})" if missing else ""))
        elif kind == "compare-schemes" or (kind is None and any((d / scheme).is_dir() for scheme in SCHEMES)):
            drawn = []
            for scheme in SCHEMES:
                if (d / scheme).is_dir():
                    drawn += plotting.draw_collagen_study(d / scheme)
            plotting.draw_compare_schemes(d)
            print(f"figures: {', '.join(str(p) for p in [d / 'fig2_compare_schemes.png', *drawn])}")
        elif kind is None and not any(d.glob("*/series.csv")):  # nothing of fsi's
            raise FsiError(f"fsi plot {d}: no output of an fsi run (series.csv) or study (study.toml; the collagen "
                           f"study's I..V/series.csv) there")
        else:
            print(f"figures: {', '.join(str(p) for p in plotting.draw_collagen_study(d))}")
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, tomllib.TOMLDecodeError) as e:
        if isinstance(e, OSError) and str(e.filename).endswith(".png"):  # a read-only folder, say
            raise FsiError(f"fsi plot {d}: cannot write the figures there ({e.filename}: {e.strerror})") from None
        # A damaged or foreign file among the study's: say which, not a traceback.
        raise FsiError(f"fsi plot {d}: cannot read the study's output ({type(e).__name__}: {e})") from None
    return 0


def cmd_case(args):
    from fsi import config as cfg
    from fsi.studies import collagen

    rows = {s.case: s for s in collagen.TABLE1}
    if args.name.lower() == "default":
        data = {}
    elif args.name.lower() in cfg.TEMPLATES:
        data = cfg.TEMPLATES[args.name.lower()]
    elif args.name.upper() in rows:  # case III or iii
        data = collagen.case_data(rows[args.name.upper()])
    else:
        raise FsiError(f"case {args.name!r}: 'default', one of the collagen cases {list(rows)}, or a 3D one "
                       f"{list(cfg.TEMPLATES)}")
    case = cfg.case_from_dict(cfg.apply_overrides(data, args.set))
    if _rank() == 0:  # once, also under mpirun
        try:
            sys.stdout.write(cfg.dumps(case))
            sys.stdout.flush()
        except OSError as e:  # fsi case I > my.toml on a full disk: one line, and no second try at exit
            _to_devnull(sys.stdout)
            raise FsiError(f"fsi case: cannot write the case to stdout: {e.strerror}") from None
    return 0


class _Once(argparse.Action):
    """A folder option given once: argparse takes the last of several, and a run went where the
    first was not."""

    def __call__(self, parser, namespace, values, option_string=None):
        if getattr(namespace, self.dest) is not None:
            parser.error(f"{option_string} given twice ({getattr(namespace, self.dest)}, {values}): give one folder")
        setattr(namespace, self.dest, values)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fsi", description=fsi.__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"fsi {fsi.__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    override = dict(action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a case value (repeatable), e.g. --set fluid.n=64")

    r = sub.add_parser("run", help="run one case file",
                       epilog="PETSc options of the solid's Newton solver may stand anywhere on the line, e.g. "
                              "-solid_pc_type lu or -solid_snes_monitor (fsi study passes them to its cases "
                              "too); an option's value is the next word unless that is an option itself or an "
                              "existing file")
    r.add_argument("case", nargs="?", help="a TOML case file (with --resume DIR: DIR/case.toml if not given)")
    where = r.add_mutually_exclusive_group(required=True)
    where.add_argument("-o", "--output", action=_Once, help="output directory")
    where.add_argument("--resume", metavar="DIR", action=_Once, help="continue the run in DIR from its newest checkpoint")
    r.add_argument("--set", **override)
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("study", help="run the collagen study (the seed's Table 1), or a study of your own case files",
                       epilog="fsi study collagen -o DIR runs Table 1's five cases; fsi study A.toml [B.toml ...] "
                              "-o DIR runs your case files (each --vary section.key=v1,v2,... once per value, "
                              "several --vary: every combination), each in DIR/<case name>")
    s.add_argument("name", nargs="+", metavar="collagen|CASE.toml", help="collagen, or your case files")
    s.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=V1,V2,...",
                   help="a study of your own: run each case once per value (repeatable: every combination)")
    s.add_argument("-o", "--output", required=True, action=_Once, help="output directory")
    s.add_argument("--quick", action="store_true", help="a short, coarse form (n = 64, 0.3 ms: well under a minute)")
    s.add_argument("-j", "--jobs", type=int, default=2, help="cases run at once (default 2)")
    s.add_argument("--resume", action="store_true",
                   help="in DIR again: keep the cases done there with the same case, go on from the "
                        "checkpoints of those cut short (a longer time.t_end too), run the rest")
    s.add_argument("--compare-schemes", action="store_true",
                   help="run the cases on both schemes (collocated/peskin4, staggered/cbs54) into "
                        "DIR/collocated and DIR/staggered, and draw DIR/fig2_compare_schemes.png")
    s.add_argument("--set", **override)
    s.set_defaults(func=cmd_study)

    pl = sub.add_parser("plot", help="redraw a study's figures from its saved output (or draw one run's "
                                     "E/E0 and area drift)")
    pl.add_argument("directory")
    pl.set_defaults(func=cmd_plot)

    c = sub.add_parser("case", help="print a case file: 'default', a collagen case (I..V), or a 3D 'ball' "
                                    "or 'cylinder'")
    c.add_argument("name", nargs="?", default="default")
    c.add_argument("--set", **override)
    c.set_defaults(func=cmd_case)
    p.commands = {"run": r, "study": s, "plot": pl, "case": c}  # each one's own usage for its errors
    return p


ERROR_WAIT_SECONDS = 10.0


def _error_agreement():
    """Under MPI (more than one rank), a function to call with an exception escaping the command.

    An error raised on every rank (a guard, a bad case file: the collective ones) is reported
    once, by rank 0, with the usual exit status. An error raised on some ranks only would leave
    the others waiting forever in their next collective call, so: each failing rank enters a
    non-blocking barrier on a communicator of its own (so it can match no barrier of the run)
    and waits up to ERROR_WAIT_SECONDS for the others; if they do not all arrive, it prints its
    message with its rank and calls ``MPI.Abort``, which stops every rank (mpirun exits non-zero).
    None on one rank: nothing to agree on.
    """
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover - mpi4py is a dependency
        return None
    world = MPI.COMM_WORLD
    if world.size == 1:
        return None
    comm = world.Dup()

    def agree(err):
        import time
        import traceback

        req = comm.Ibarrier()
        deadline = time.monotonic() + ERROR_WAIT_SECONDS
        while not req.Test():
            if time.monotonic() > deadline:
                detail = str(err) if isinstance(err, FsiError) else "".join(traceback.format_exception(err)).rstrip()
                print(f"fsi: error on rank {world.rank} of {world.size} (the other ranks did not fail: stopping "
                      f"them all): {detail}", file=sys.stderr, flush=True)
                world.Abort(2 if isinstance(err, FsiError) else 1)
            time.sleep(0.01)
        # every rank failed: rank 0 reports (FsiError) or each raises as it would alone
        if isinstance(err, FsiError) and world.rank != 0:
            sys.exit(2)

    return agree


def _petsc_options(words):
    """The solid's PETSc options among the command-line ``words``, wherever they stand
    (``-solid_snes_monitor``, ``-solid_pc_type lu``; the rule is fsi.petsc_options.split's), set in
    PETSc's options database; returns (the option words as given, the other words). ``fsi study``
    hands the option words on to its cases' command lines, so a value keeps its spaces."""
    options, rest = petsc_options.split(words, "solid_")
    given = [w for key, value in options for w in [f"-{key}"] + ([] if value is None else [value])]
    if options:
        from petsc4py import PETSc

        for key, value in options:
            PETSc.Options().setValue(key, "" if value is None else value)
    return given, rest


def main(argv=None) -> int:
    # A console whose reader is gone (| head) stops nothing: SIGPIPE ignored, as Python itself
    # has it, then EPIPE (_Console); and PETSc, initialised later, told not to put its handler
    # (which aborted the run without its checkpoint) in its place. Before any PETSc import.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    if "-no_signal_handler" not in os.environ.get("PETSC_OPTIONS", ""):
        os.environ["PETSC_OPTIONS"] = (os.environ.get("PETSC_OPTIONS", "") + " -no_signal_handler").strip()
    parser = build_parser()
    solid_options, words = _petsc_options(sys.argv[1:] if argv is None else argv)
    args, extra = parser.parse_known_args(words)
    if extra:
        parser.commands.get(args.command, parser).error(f"unrecognized arguments: {' '.join(extra)} (PETSc options of the solid "
                     f"start with -solid_ and take their value as the next word, e.g. -solid_pc_type lu)")
    args.solid_options = solid_options
    if args.command is None:
        parser.print_help()
        return 0
    if getattr(args, "jobs", 1) < 1:
        parser.commands["study"].error(f"--jobs must be at least 1, got {args.jobs}")
    _open_closed_streams()
    if not isinstance(sys.stdout, _Console):  # a second main() in one process: wrapped already
        sys.stdout, sys.stderr = _Console(sys.stdout), _Console(sys.stderr)
    _setup_logging()
    agree = _error_agreement()
    try:
        if solid_options:
            petsc_options.check("solid_")  # a refused option is said now, before any set-up
        return args.func(args)
    except Interrupted as e:  # a study stopped by a signal, its cases with checkpoints
        print(f"fsi: {e}", file=sys.stderr)
        return e.status
    except FsiError as e:
        if agree is not None:
            agree(e)
        print(f"fsi: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:
        if agree is not None:
            agree(e)
        raise
    except KeyboardInterrupt:  # before the run's own handler is up (set-up), or outside a run
        print("fsi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fsi


def test_version():
    out = subprocess.run([sys.executable, "-m", "fsi", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"fsi {fsi.__version__}"


def test_help_lists_usage(tmp_path):
    out = subprocess.run([sys.executable, "-m", "fsi", "--help"], capture_output=True, text=True, check=True)
    assert "usage: fsi" in out.stdout
    # A subcommand's own errors come with its own usage line.
    bad = subprocess.run([sys.executable, "-m", "fsi", "study", "collagen", "-o", str(tmp_path / "x"), "-j", "0"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("usage: fsi study ") and \
        "fsi study: error: --jobs must be at least 1, got 0" in bad.stderr, bad.stderr
    assert not (tmp_path / "x").exists()
    for words in (["run", "c.toml", "-o", "a", "-o", "b"], ["study", "collagen", "-o", "a", "--output", "b"]):
        twice = subprocess.run([sys.executable, "-m", "fsi", *words], capture_output=True, text=True, cwd=tmp_path)
        assert twice.returncode == 2 and "given twice (a, b): give one folder" in twice.stderr, twice.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_console_streams_closed_full_or_gone(tmp_path):
    """stderr closed when fsi starts (2>&-): a run runs (its descriptor is /dev/null, not the first
    file the run opens) and an error exits 2; stdout on a full disk is an error (ENOSPC is not a
    console gone away: only EPIPE and EIO are written on quietly)."""
    (tmp_path / "c.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=2e-5").stdout)

    def closed(*args):
        return subprocess.run([sys.executable, "-m", "fsi", *args], cwd=tmp_path, preexec_fn=lambda: os.close(2),
                              stdout=subprocess.DEVNULL)

    assert closed("run", "c.toml", "-o", "out").returncode == 0 and (tmp_path / "out" / "summary.toml").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "out"]
    assert closed("case", "VI").returncode == 2
    with open("/dev/full", "w") as full:
        out = subprocess.run([sys.executable, "-m", "fsi", "case", "I"], stdout=full, stderr=subprocess.PIPE, text=True)
    assert out.returncode == 2 and out.stderr == (
        "fsi: error: fsi case: cannot write the case to stdout: No space left on device\n"), out.stderr


def fsi_cli(*args, cwd=None, prefix=()):
    return subprocess.run([*prefix, sys.executable, "-m", "fsi", *args], capture_output=True, text=True, cwd=cwd)


# Root ignores file modes; without CAP_DAC_OVERRIDE (dropped from the process's bounding set,
# which any root may do, in a container too) it keeps to them, as a user does.
KEEPS_TO_MODES = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search"] if os.geteuid() == 0 else []


SERIES_COLUMNS = {"t", "strain_energy", "energy_ratio", "kinetic_energy", "area", "max_speed", "newton_iterations"}


def test_case_prints_a_loadable_case(tmp_path):
    from fsi import config as cfg

    out = fsi_cli("case", "V", "--set", "fluid.n=64")
    assert out.returncode == 0, out.stderr
    (tmp_path / "v.toml").write_text(out.stdout)
    case = cfg.load_case(tmp_path / "v.toml")
    assert case.fluid.n == 64 and case.solid.E == 4.762e7
    assert fsi_cli("case", "v", "--set", "fluid.n=64").stdout == out.stdout  # the name in either case
    bad = fsi_cli("case", "VI")
    assert bad.returncode == 2 and ("case 'VI': 'default', one of the collagen cases ['I', 'II', 'III', 'IV', 'V'], "
                                    "or a 3D one ['ball', 'cylinder']") in bad.stderr, bad.stderr


@pytest.mark.parametrize("shape", ["ball", "cylinder"])
def test_case_prints_a_3d_template_that_runs(tmp_path, shape):
    """`fsi case ball` / `cylinder`: a 3D case (the default one cannot be made 3D by fluid.dim
    alone: its centre is 2D) that loads and, coarsened, runs; its volume at t = 0 is the
    squeezed solid's."""
    import math

    from fsi import config as cfg
    from fsi.io import read_series

    out = fsi_cli("case", shape.upper())
    assert out.returncode == 0, out.stderr
    (tmp_path / "c.toml").write_text(out.stdout)
    case = cfg.load_case(tmp_path / "c.toml")
    assert (case.name, case.fluid.dim, case.solid.shape, case.solid.centre) == (shape, 3, shape, (0.5, 0.5, 0.5))
    run = fsi_cli("run", str(tmp_path / "c.toml"), "-o", str(tmp_path / "r"), "--set", "fluid.n=16",
                  "--set", "time.t_end=1e-5", "--set", "output.fields=false")
    assert run.returncode == 0, run.stderr
    s = read_series(tmp_path / "r" / "series.csv")
    r, L = case.solid.radius, case.solid.length
    volume = 0.9 * (4 / 3 * math.pi * r**3 if shape == "ball" else math.pi * r * r * L)
    assert s["area"][0] == pytest.approx(volume, rel=0.05) and np.all(np.isfinite(s["energy_ratio"]))


def test_run_writes_series_fields_and_summary(tmp_path):
    from fsi.io import read_series

    case = tmp_path / "c.toml"
    case.write_text(fsi_cli("case", "I").stdout)
    out = fsi_cli("run", str(case), "-o", str(tmp_path / "out"), "--set", "fluid.n=32",
                  "--set", "time.t_end=1e-5", "--set", "output.snapshot_times=[0.0, 5e-6]")
    assert out.returncode == 0, out.stderr
    d = tmp_path / "out"
    series = read_series(d / "series.csv")
    assert SERIES_COLUMNS <= set(series) and len(series["t"]) > 2
    assert (d / "summary.toml").exists() and (d / "case.toml").exists()
    assert len(list(d.glob("snapshot_*.npz"))) == 2
    assert len(list((d / "fields").glob("fluid_*.vti"))) == 2 and (d / "fluid.pvd").exists()
    assert len(list((d / "fields").glob("solid_*.xdmf"))) == 2
    import tomllib

    summary = tomllib.loads((d / "summary.toml").read_text())  # the end values: the last row's
    assert summary["area_drift_end"] == series["area_drift"][-1] and summary["ratio_end"] == series["energy_ratio"][-1]
    # The README names every column and every summary key (its paragraph on series.csv).
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    told = readme.split("`series.csv` columns, each at", 1)[1].split("**Long runs.**", 1)[0]
    named = {w.strip() for quoted in re.findall(r"`([^`]+)`", told) for w in quoted.split(",")}
    assert set(series) - named == set() and set(summary) - named == set(), (set(series) | set(summary)) - named


def test_solid_petsc_options_pass_through(tmp_path):
    """PETSc options of the solid on the command line reach its SNES; anything else is refused."""
    case = tmp_path / "c.toml"
    case.write_text(fsi_cli("case", "I").stdout)
    base = ["run", str(case), "-o", str(tmp_path / "out"), "--set", "fluid.n=32", "--set", "time.t_end=5e-6",
            "--set", "output.snapshot_times=[]", "--set", "output.fields=false"]
    out = fsi_cli(*base, "-solid_snes_monitor", "-solid_snes_max_it", "30", "-solid_ksp_view", "ascii:ksp.txt",
                  cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "SNES Function norm" in out.stdout + out.stderr
    assert "PETSc did not use" not in out.stderr  # a viewer read at the end of a solve included
    assert "KSP Object" in (tmp_path / "ksp.txt").read_text()
    # Anywhere on the line: before the case file too (argparse once took "lu" for the case).
    # A flag right before the case file stays a flag (a .toml word is never an option's value).
    before = fsi_cli("run", "-solid_snes_max_it", "30", "-solid_snes_monitor", *base[1:])
    assert before.returncode == 0, before.stderr
    assert "SNES Function norm" in before.stdout + before.stderr
    # PETSc ignores what it does not read: said, and the run goes on.
    # -solid_ksp_gmres_restart: for a KSP type the solid's Newton does not use (it is preonly), though
    # the CLI's check of the options (a default SNES) reads it.
    # A value with ' -solid_' in it (a monitor file's name) makes no option of its own.
    typo = fsi_cli(*base, "-solid_snes_max_it", "30", "-solid_snes_monitr", "-solid_ksp_gmres_restart", "50",
                   "-solid_snes_monitor", f"ascii:{tmp_path / 'm -solid_x.txt'}")
    assert typo.returncode == 0, typo.stderr
    assert typo.stderr.count("PETSc did not use") == 1, typo.stderr
    assert ("I: PETSc did not use -solid_ksp_gmres_restart -solid_snes_monitr (misspelt, or for a solver type not "
            "in use)") in typo.stderr
    assert "SNES Function norm" in (tmp_path / "m -solid_x.txt").read_text()
    membrane = fsi_cli(*base, "--set", "solid.kind=membrane", "--set", "time.t_end=0.02", "-solid_snes_monitor")
    assert membrane.returncode == 0, membrane.stderr
    assert ("PETSc did not use -solid_snes_monitor (they are for the FE solid's Newton solver; this solid is a "
            "membrane)") in membrane.stderr
    for extra in (["--bogus"], ["-solid_snes_monitor", "--bogus"], ["-solid_pc_type=lu"]):
        bad = fsi_cli(*base, *extra)
        assert bad.returncode == 2 and f"fsi run: error: unrecognized arguments: {extra[-1]}" in bad.stderr, extra
        assert bad.stderr.startswith("usage: fsi run "), bad.stderr  # the subcommand's usage, not fsi's


def test_petsc_options_it_refuses_fail_before_running(tmp_path):
    """A solid option PETSc refuses (a misspelt type, a bad number, a type with no value) is one
    line naming it and PETSc's reason, before any set-up (it was a PETSc traceback after the mesh
    and the FFTs)."""
    case = tmp_path / "c.toml"
    case.write_text(fsi_cli("case", "I").stdout)
    for option, reason in ((["-solid_pc_type", "bogus"], "Unable to find requested PC type bogus"),
                           (["-solid_snes_max_it", "abc"], "Input string abc has no integer value"),
                           (["-solid_ksp_type"], "Unable to find requested KSP type")):
        out = fsi_cli("run", str(case), "-o", str(tmp_path / "out"), *option)
        assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
        assert out.stderr.startswith(f"fsi: error: PETSc refused the options -solid_... ({' '.join(option)}): "
                                     f"{reason}"), out.stderr
        assert not (tmp_path / "out").exists()


def test_unusable_paths_are_one_line_errors(tmp_path):
    """A case file that is a folder, an -o that cannot be made (no such parent, a file of that
    name, an empty name) for fsi run and fsi study alike: one line, no traceback, nothing run."""
    case = tmp_path / "c.toml"
    case.write_text(fsi_cli("case", "I", "--set", "fluid.n=32").stdout)
    (tmp_path / "afile").write_text("mine")
    for args, message in (
            (["run", str(tmp_path), "-o", "x"], f"case file '{tmp_path}' cannot be read: Is a directory"),
            (["run", str(case), "-o", "/proc/x"], "-o /proc/x: cannot make the folder: No such file or directory"),
            (["run", str(case), "-o", ""], "-o '': give a folder name"),
            (["study", "collagen", "--quick", "-o", str(tmp_path / "afile")],
             f"-o {tmp_path / 'afile'}: not a folder (a file of that name exists)"),
            (["study", "collagen", "--quick", "-o", "/proc/xx"], "-o /proc/xx: cannot make the folder")):
        out = fsi_cli(*args, cwd=tmp_path)
        assert out.returncode == 2 and out.stderr.startswith(f"fsi: error: {message}"), (args, out.stderr)
        assert out.stderr.count("\n") == 1, out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "c.toml"]


def test_a_users_case_file_is_not_overwritten(tmp_path):
    """fsi run case.toml -o . where case.toml is the user's own: refused (the run's record would
    replace it, comments and all), as is running another case file there; a record fsi wrote is
    the way to go on, and may be rewritten."""
    mine = "# my case, with notes\n" + fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=1e-5").stdout
    (tmp_path / "case.toml").write_text(mine)
    out = fsi_cli("run", "case.toml", "-o", ".", cwd=tmp_path)
    assert out.returncode == 2 and out.stderr.startswith(
        "fsi: error: case.toml is the file the run writes its case record to (-o .), and fsi did not write it"), out.stderr
    assert (tmp_path / "case.toml").read_text() == mine and sorted(p.name for p in tmp_path.iterdir()) == ["case.toml"]
    # Another case file run into a folder that holds the user's own case.toml: refused too.
    (tmp_path / "other.toml").write_text(mine)
    out = fsi_cli("run", "other.toml", "-o", ".", cwd=tmp_path)
    assert out.returncode == 2 and out.stderr.startswith(
        "fsi: error: -o .: its case.toml, where the run writes its case record, is not one fsi wrote"), out.stderr
    assert (tmp_path / "case.toml").read_text() == mine
    (tmp_path / "other.toml").unlink()
    assert fsi_cli("run", "case.toml", "-o", "run", cwd=tmp_path).returncode == 0
    record = tmp_path / "run" / "case.toml"
    longer = fsi_cli("run", str(record), "-o", str(tmp_path / "run"), "--set", "time.t_end=2e-5")
    assert longer.returncode == 0, longer.stderr
    assert "t_end = 2e-05" in record.read_text()
    # An older fsi's record (exactly its own dump, no header) may be rewritten too; with a
    # comment of the user's it is theirs.
    from fsi import cli, config as cfg
    from fsi.errors import ConfigError

    old = tmp_path / "old"
    old.mkdir()
    (old / "case.toml").write_text(cfg.dumps(cfg.Case()))
    cli._keep_users_case_file(old / "case.toml", old)
    # ... one without the keys added since (an older fsi's dump: params, say) too.
    (old / "case.toml").write_text(cfg.dumps(cfg.Case()).replace("params = {}\n", ""))
    cli._keep_users_case_file(old / "case.toml", old)
    cli._keep_users_case_file(tmp_path / "c.toml", old)  # run from another file into it too
    (old / "case.toml").write_text("# mine\n" + cfg.dumps(cfg.Case()))
    with pytest.raises(ConfigError, match="fsi did not write it"):
        cli._keep_users_case_file(old / "case.toml", old)
    # A short file of the user's in fsi's layout is no older fsi's dump (that had every key but
    # those added since): kept, whichever case is run into the folder.
    (old / "case.toml").write_text('name = "mine"\n\n[fluid]\nn = 64\n')
    with pytest.raises(ConfigError, match=r"-o .*old: its case\.toml, where the run writes its case record, is not one "
                                          r"fsi wrote"):
        cli._keep_users_case_file(tmp_path / "c.toml", old)


def test_a_run_with_a_users_file_resumes_from_elsewhere(tmp_path):
    """A run whose material file was named relative to its folder resumes from another folder,
    the file named as it is from there: the record is fsi's (rewritten with the new --set), and
    the material is compared by its fingerprint, not by the path's text."""
    from fsi.io import read_series

    work = tmp_path / "work"
    work.mkdir()
    (work / "mat.py").write_text("from fsi.solid import NeoHookean\nmade = NeoHookean(E=2.138e7, nu=0.27)\n")
    (work / "c.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=2e-5",
                                         "--set", "output.fields=false").stdout)
    first = fsi_cli("run", "c.toml", "-o", "out", "--set", "solid.material=mat.py:made", "--set", "time.max_steps=2",
                    cwd=work)
    assert first.returncode == 0, first.stderr
    again = fsi_cli("run", "work/out/case.toml", "--resume", "work/out", "--set", "time.max_steps=0",
                    "--set", f"solid.material={work}/mat.py:made", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "resumed at step 2" in again.stderr and len(read_series(work / "out" / "series.csv")["t"]) > 3


def test_a_resume_with_no_step_left_reports_the_last_ratio(tmp_path):
    """A resume already at its time.max_steps takes no step: its progress line gives the series'
    last E/E0 and an ETA of 0 s, not nan (the time, a sum of 6 steps here, falls an ulp short of
    6 dt)."""
    (tmp_path / "a.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=1e-4",
                                             "--set", "output.fields=false").stdout)
    first = fsi_cli("run", "a.toml", "-o", "r", "--set", "time.max_steps=6", cwd=tmp_path)
    again = fsi_cli("run", "r/case.toml", "--resume", "r", "--set", "time.max_steps=6", cwd=tmp_path)
    assert first.returncode == 0 and again.returncode == 0, again.stderr
    ratio = [ln.split("E/E0=")[1].split()[0] for ln in first.stderr.splitlines() if "step 6 t=" in ln][-1]
    last = [ln for ln in again.stderr.splitlines() if "step 6 t=" in ln][-1]
    assert f"E/E0={ratio} ETA 0 s" in last, again.stderr
    # --resume DIR alone runs DIR/case.toml, the record: two more steps.
    more = fsi_cli("run", "--resume", "r", "--set", "time.max_steps=8", cwd=tmp_path)
    assert more.returncode == 0 and "step 8 t=" in more.stderr, more.stderr
    (tmp_path / "empty").mkdir()
    for args, said in ((["run", "-o", "x"], "fsi run: give a case file (fsi run CASE.toml -o DIR), or --resume DIR"),
                       (["run", "--resume", "empty"], "--resume empty: no case.toml there (not a run's folder?)"),
                       (["run", "--resume", "nowhere"], "--resume nowhere: no such folder")):
        out = fsi_cli(*args, cwd=tmp_path)
        assert out.returncode == 2 and out.stderr.startswith(f"fsi: error: {said}"), out.stderr
    assert not (tmp_path / "x").exists()


def test_bad_case_fails_before_running(tmp_path):
    case = tmp_path / "c.toml"
    case.write_text('[solid]\nE = -1.0\n')
    out = fsi_cli("run", str(case), "-o", str(tmp_path / "out"))
    assert out.returncode == 2
    assert "solid.E" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "out").exists()


def test_a_study_of_ones_own_case_files(tmp_path):
    """fsi study A.toml B.toml --vary KEY=V1,V2 -o DIR: each file once per value, named after the
    file and the value, in DIR/<name>; the table and the figure; fsi plot DIR redraws it; bad
    requests (a broken material file among them) are one line before any run."""
    import tomllib

    text = fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=2e-5", "--set", "output.fields=false").stdout
    (tmp_path / "sub").mkdir()
    for name in ("a", "b", "sub/a"):  # all named I inside: a study names its cases after their files
        (tmp_path / f"{name}.toml").write_text(text)
    (tmp_path / "raises.py").write_text("import math\nmath.sqrt(-1)\n")
    out = fsi_cli("study", "a.toml", "b.toml", "--vary", "solid.E=1e7,4e7", "-o", "sw", "--set",
                  "output.snapshot_times=[]", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    names = ["a-E=1e7", "a-E=4e7", "b-E=1e7", "b-E=4e7"]
    sw = tmp_path / "sw"
    assert tomllib.loads((sw / "study.toml").read_text())["cases"] == names
    for name in names:
        case = tomllib.loads((sw / name / "case.toml").read_text())
        assert case["name"] == name and case["solid"]["E"] == float(name.split("=")[1])
        assert case["output"]["snapshot_times"] == []
        assert any(line.startswith(name + " ") for line in out.stdout.splitlines()), out.stdout
    (sw / "fig_energy_ratio.png").unlink()
    shutil.rmtree(sw / "b-E=4e7")  # fsi plot draws what is there, and says what is not
    plot = fsi_cli("plot", str(sw))
    assert plot.returncode == 0 and (sw / "fig_energy_ratio.png").stat().st_size > 10_000
    assert plot.stdout == f"figure: {sw / 'fig_energy_ratio.png'} (no output yet: b-E=4e7)\n", plot.stdout
    for args, message in ((["a.toml", "--quick"], "--quick is for the collagen study"),
                          (["collagen", "a.toml"], "collagen is a study of its own; give it alone"),
                          (["collagen", "--vary", "solid.E=1e7"], "--vary is for a study of your own case files"),
                          (["a.toml", "--vary", "solid.E"], "--vary 'solid.E': expected section.key=value1,value2"),
                          (["a.toml", "--vary", "solid.E=1e7,"], "no empty value"),
                          (["a.toml", "--vary", "solid.E=1,2", "--vary", "solid.E=3"], "--vary: each key once"),
                          (["a.toml", "--vary", "solid.EE=1,2"], "unknown key 'solid.EE'"),
                          (["a.toml", "sub/a.toml"], "a study names its cases after their files, and these share a "
                                                     "name; rename one"),
                          (["a.toml", "--vary", "solid.E=1e7,1.0e7"], "the same value more than once (1.0e7, 1e7)"),
                          (["a.toml", "--vary", "solid.E=1e7,10000000"], "the same value more than once"),
                          (["a.toml", "--vary", "solid.mesh_file=x/y,x_y"], "values that name their cases alike"),
                          (["a.toml", "--set", "solid.E=1e7", "--vary", "solid.E=2e7"], "given by --set and by --vary"),
                          (["a.toml", "--set", "name=x"], "names its cases after their files"),
                          (["colagen"], "fsi study colagen: neither the collagen study nor a case file"),
                          (["a.toml", "--set", "solid.material=raises.py:psi", "--vary", "solid.E=1e7,2e7"],
                           "solid.material = 'raises.py:psi': running raises.py failed: ValueError: math domain error"),
                          (["a.toml", "--set", "solid.initial=raises.py:u", "--vary", "solid.E=1e7,2e7"],
                           "solid.initial = 'raises.py:u': running raises.py failed: ValueError: math domain error")):
        bad = fsi_cli("study", *args, "-o", "bad", cwd=tmp_path)
        assert bad.returncode == 2 and message in bad.stderr and "Traceback" not in bad.stderr, (args, bad.stderr)
        assert not (tmp_path / "bad").exists()
    # A case file of the user's own where the study writes a case's record: refused, kept.
    # A case's own file that does not even load alone (a relative material path): kept too.
    own = tmp_path / "own" / "case.toml"
    own.parent.mkdir()
    own.write_text("# mine\n" + text.replace('"neo-hookean"', '"lib/nothere.py:psi"'))
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "mat.py").write_text("from fsi.solid import NeoHookean\nmade = NeoHookean(E=1e7, nu=0.3)\n")
    odd = fsi_cli("run", str(own), "-o", "own", "--set", "solid.material=lib/mat.py:made", cwd=tmp_path)
    assert odd.returncode == 2 and "fsi did not write it" in odd.stderr, odd.stderr
    assert own.read_text().startswith("# mine")
    mine = sw / "case" / "case.toml"  # named "case" after its file: the record would be itself
    mine.parent.mkdir()
    mine.write_text("# my notes\n" + (tmp_path / "a.toml").read_text())
    refused = fsi_cli("study", str(mine), "-o", str(sw))
    assert refused.returncode == 2 and "fsi did not write it" in refused.stderr, refused.stderr
    assert mine.read_text().startswith("# my notes")
    # study.toml says what fsi plot draws: damaged, it says so.
    (sw / "study.toml").write_text('kind = "cases"\ncases = "abc"\n')
    damaged = fsi_cli("plot", str(sw))
    assert damaged.returncode == 2 and "cases must be a non-empty list of case names" in damaged.stderr


def test_a_study_says_its_kind_and_clears_other_kinds_figures(tmp_path):
    """DIR/study.toml names the kind of study there (fsi plot draws by it); a study of one kind in
    a folder of another removes that kind's figures, not its own."""
    from fsi import cli, config as cfg
    from fsi.studies import sweep

    figures = ["fig2_energy_ratio.png", "fig1_snapshots.png", "fig2_compare_schemes.png", "fig_energy_ratio.png"]
    for kind, kept in (("collagen", figures[:2]), ("compare-schemes", figures[2:3]), ("cases", figures[3:])):
        for fig in figures:
            (tmp_path / fig).write_text("old")
        cases = [cfg.Case(name="x")] if kind == "cases" else []
        cli._start_record(tmp_path, kind, cases)
        assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(kept), kind
        assert sweep.read_record(tmp_path) == (kind, ["x"] if kind == "cases" else [])


def test_a_studys_long_values_are_shortened_in_names(tmp_path):
    """A --vary value over 32 characters (a deep path) names its case by its end and a hash."""
    from fsi import config as cfg
    from fsi.studies import sweep

    deep = tmp_path / ("d" * 120) / ("e" * 60)
    deep.mkdir(parents=True)
    for k in (1, 2):
        (deep / f"m{k}.py").write_text("")
    (tmp_path / "a.toml").write_text(cfg.dumps(cfg.Case()))
    made = sweep.cases([str(tmp_path / "a.toml")], (), [f"solid.material={deep}/m1.py:psi,{deep}/m2.py:psi"])
    names = [case.name for _, case in made]
    assert len(set(names)) == 2 and all(len(n.encode()) <= 60 and n.startswith("a-material=~") for n in names), names
    assert [case.solid.material for _, case in made] == [f"{deep}/m1.py:psi", f"{deep}/m2.py:psi"]


def test_a_studys_values_and_names_by_their_rules(tmp_path):
    """--vary splits at the commas outside brackets (an array is one value); a value of 32
    characters names its case whole, one of 33 by its end and a hash; quotes are no part of a
    name."""
    from fsi import config as cfg
    from fsi.studies import sweep

    assert sweep.parse_vary("solid.centre=[0.5,0.5], [0.4,0.6]") == ("solid.centre", ["[0.5,0.5]", "[0.4,0.6]"])
    assert sweep._tag("solid.material", "x" * 32) == "material=" + "x" * 32
    assert sweep._tag("solid.material", "x" * 33).startswith("material=~" + "x" * 16 + "-")
    (tmp_path / "a.toml").write_text(cfg.dumps(cfg.Case()))
    made = sweep.cases([str(tmp_path / "a.toml")], (), ['solid.initial="seed","ellipse"'])
    assert [(c.name, c.solid.initial) for _, c in made] == [("a-initial=seed", "seed"), ("a-initial=ellipse", "ellipse")]
    made = sweep.cases([str(tmp_path / "a.toml")], (), ["solid.centre=[0.5,0.5],[0.45,0.5]"])
    assert [c.solid.centre for _, c in made] == [(0.5, 0.5), (0.45, 0.5)]


def test_a_study_resumes(tmp_path):
    """fsi study ... --resume in the same folder: cases cut short go on from their checkpoints (the
    uninterrupted study's series, bitwise), cases done with the same case are kept, new ones run."""
    from fsi.io import read_series

    (tmp_path / "a.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=2e-5",
                                             "--set", "output.fields=false").stdout)
    study = ["study", "a.toml", "-j", "1", "--vary"]
    whole = fsi_cli(*study, "solid.E=1e7,4e7", "-o", "whole", cwd=tmp_path)
    assert whole.returncode == 0, whole.stderr
    cut = fsi_cli(*study, "solid.E=1e7,4e7", "-o", "cut", "--set", "time.max_steps=2", cwd=tmp_path)
    assert cut.returncode == 0, cut.stderr
    on = fsi_cli(*study, "solid.E=1e7,4e7", "-o", "cut", "--set", "time.max_steps=0", "--resume", cwd=tmp_path)
    assert on.returncode == 0, on.stderr
    for name in ("a-E=1e7", "a-E=4e7"):
        a, b = (read_series(tmp_path / d / name / "series.csv") for d in ("whole", "cut"))
        assert all(np.array_equal(a[k], b[k]) for k in a), name
        log = (tmp_path / "cut" / name / "run.log").read_text()  # the first part's log kept, the resume's after it
        assert re.search(rf"^{name}\s+32\s+\S+\s+2\s", log.split("resumed at step 2")[0], re.M), log  # 2 steps
    more = fsi_cli(*study, "solid.E=1e7,4e7,2e7", "-o", "cut", "--set", "time.max_steps=0", "--resume", cwd=tmp_path)
    assert more.returncode == 0, more.stderr
    assert "case a-E=1e7 done before: kept" in more.stdout and "case a-E=4e7 done before: kept" in more.stdout
    # A case an older fsi recorded (without the keys added since) is kept too, not run again.
    old = tmp_path / "cut" / "a-E=1e7" / "case.toml"
    old.write_text(old.read_text().replace("params = {}\n", ""))
    kept = fsi_cli(*study, "solid.E=1e7,4e7,2e7", "-o", "cut", "--set", "time.max_steps=0", "--resume", cwd=tmp_path)
    assert kept.returncode == 0 and "case a-E=1e7 done before: kept" in kept.stdout, kept.stdout
    assert "case a-E=2e7 done\n" in more.stdout and "a-E=2e7 " in more.stdout.split("wall (s)")[1]
    # Another case under --resume is refused before anything changes (the cases' records and
    # summaries had been replaced before each case's own resume refused it).
    files = {p: p.read_bytes() for p in (tmp_path / "cut").rglob("*") if p.is_file()}
    changed = fsi_cli(*study, "solid.E=1e7,4e7", "-o", "cut", "--set", "solid.nu=0.3", "--resume", cwd=tmp_path)
    assert changed.returncode == 2, changed.stderr
    assert "case a-E=1e7 there is another case (solid.nu: 0.27 then, 0.3 now)" in changed.stderr, changed.stderr
    assert {p: p.read_bytes() for p in (tmp_path / "cut").rglob("*") if p.is_file()} == files
    again = fsi_cli(*study, "solid.E=1e7,4e7", "-o", "cut", cwd=tmp_path)  # no --resume: every case afresh
    assert again.returncode == 0 and "done before" not in again.stdout and again.stdout.count(" done\n") == 2, again.stdout
    # ... and says so on the console, for each finished case it replaces.
    where = Path("cut") / "a-E=1e7"
    assert f"case a-E=1e7: the earlier output in {where} is replaced (it had finished; --resume would have kept it)" \
        in again.stdout, again.stdout
    assert all(line.strip() for line in again.stdout.splitlines()), again.stdout  # no blank progress lines
    assert "resumed" not in (tmp_path / "cut" / "a-E=1e7" / "run.log").read_text()


def test_a_study_stopped_by_a_signal_stops_its_cases(tmp_path):
    """SIGTERM to the study's process alone (kill PID), twice, reaches its running cases: each
    stops after a whole step with a checkpoint, none runs on orphaned, and the study exits 143
    saying how to go on; --resume then goes on from the checkpoints."""
    import os
    import signal
    import time

    (tmp_path / "a.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=0.05",
                                             "--set", "output.fields=false").stdout)
    command = ["study", "a.toml", "--vary", "solid.E=1e7,4e7", "-j", "2", "-o", str(tmp_path / "st")]
    study = subprocess.Popen([sys.executable, "-m", "fsi", *command], cwd=tmp_path, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    logs = [tmp_path / "st" / name / "run.log" for name in ("a-E=1e7", "a-E=4e7")]
    try:
        deadline = time.monotonic() + 120
        while not all(f.exists() and " dt=" in f.read_text() for f in logs):  # both cases stepping
            assert study.poll() is None and time.monotonic() < deadline, "the cases did not start"
            time.sleep(0.2)
        time.sleep(1.0)
        study.send_signal(signal.SIGTERM)
        time.sleep(0.05)
        study.send_signal(signal.SIGTERM)  # an impatient second one: the study still waits for its cases
        stdout, stderr = study.communicate(timeout=120)
    finally:
        if study.poll() is None:
            os.killpg(study.pid, signal.SIGKILL)
    assert study.returncode == 143, (stdout, stderr)
    assert "study stopped by SIGTERM: 2 running case(s) stopped" in stderr and "with --resume goes on" in stderr, stderr
    for log in logs:
        assert "stopped by SIGTERM after step" in log.read_text() and (log.parent / "checkpoint.npz").exists()
        assert f"case {log.parent.name} stopped: " in stdout, stdout

    def cmdline(proc):
        try:
            return (proc / "cmdline").read_bytes().decode(errors="replace")
        except OSError:  # gone meanwhile
            return ""

    assert not [p for p in Path("/proc").iterdir() if p.name.isdigit() and str(tmp_path / "st") in cmdline(p)]
    steps = [int(np.load(log.parent / "checkpoint.npz")["step"]) for log in logs]
    on = fsi_cli(*command, "--set", f"time.max_steps={max(steps) + 3}", "--resume", cwd=tmp_path)
    assert on.returncode == 0, on.stderr
    for log, step in zip(logs, steps):
        assert f"resumed at step {step}," in log.read_text()


def test_a_study_stopped_while_its_case_sets_up_says_so(tmp_path):
    """A study signalled while its case is still in its set-up (a fine mesh being built): the
    case has no checkpoint, and the study says so (it said every running case stopped after a
    whole step, with a checkpoint)."""
    import os
    import signal
    import time

    (tmp_path / "a.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=512", "--set", "output.fields=false").stdout)
    study = subprocess.Popen([sys.executable, "-m", "fsi", "study", "a.toml", "--vary", "solid.E=1e7", "-j", "1",
                              "-o", "st"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "st" / "a-E=1e7" / "run.log").exists():
            assert study.poll() is None and time.monotonic() < deadline, "the case did not start"
            time.sleep(0.05)
        study.send_signal(signal.SIGTERM)
        stdout, stderr = study.communicate(timeout=120)
    finally:
        if study.poll() is None:
            os.killpg(study.pid, signal.SIGKILL)
    assert study.returncode == 143, (stdout, stderr)
    assert not (tmp_path / "st" / "a-E=1e7" / "checkpoint.npz").exists()
    assert ("0 running case(s) stopped (after a whole step, with a checkpoint), 1 in their set-up (no checkpoint: "
            "they start afresh), 0 not started") in stderr, stderr

def test_study_quick_draws_both_figures(tmp_path):
    # The solid's PETSc options reach every case, a value with a space intact (a monitor file).
    monitor = tmp_path / "a folder" / "monitor.txt"
    monitor.parent.mkdir()
    # A study of one's own was here: its record is this study's now, its figure goes.
    (tmp_path / "study.toml").write_text('kind = "cases"\ncases = ["I"]\n')
    (tmp_path / "fig_energy_ratio.png").write_text("old")
    out = fsi_cli("study", "collagen", "--quick", "-o", str(tmp_path), "--set", "fluid.n=32",
                  "-solid_snes_monitor", f"ascii:{monitor}", "-solid_snes_monitr")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "SNES Function norm" in monitor.read_text()
    # An option no case read is said once (from the first case's log), the valid ones not at all.
    said = [ln for ln in out.stdout.splitlines() if "PETSc did not use" in ln]
    assert len(said) == 1 and said[0].endswith("PETSc did not use -solid_snes_monitr (misspelt, or for a solver "
                                               "type not in use)"), out.stdout
    assert "E/E0 0.28ms" in out.stdout and "V (1.00 M)" in out.stdout
    # 0.3 ms holds under two oscillation periods: the table says so instead of printing nan.
    assert "nan" not in out.stdout and "under two periods" in out.stdout, out.stdout
    for fig in ("fig2_energy_ratio.png", "fig1_snapshots.png"):
        assert (tmp_path / fig).stat().st_size > 10_000
    assert (tmp_path / "study.toml").read_text() == 'kind = "collagen"\n'
    assert not (tmp_path / "fig_energy_ratio.png").exists()
    (tmp_path / "fig1_snapshots.png").unlink()
    drawn = fsi_cli("plot", str(tmp_path))
    assert drawn.returncode == 0 and (tmp_path / "fig1_snapshots.png").exists()
    assert drawn.stdout == f"figures: {tmp_path / 'fig2_energy_ratio.png'}, {tmp_path / 'fig1_snapshots.png'}\n"
    # A folder the figures cannot be written to: said as a write, not as an unreadable study.
    (tmp_path / "fig2_energy_ratio.png").chmod(0o444)
    try:
        locked = fsi_cli("plot", str(tmp_path), prefix=KEEPS_TO_MODES)
    finally:
        (tmp_path / "fig2_energy_ratio.png").chmod(0o644)
    assert locked.returncode == 2 and "cannot write the figures there" in locked.stderr, locked.stderr
    assert "fig2_energy_ratio.png: Permission denied" in locked.stderr, locked.stderr
    # Without case III's snapshots Fig. 1 cannot be drawn: the old one goes, not passed off as new.
    for snap in (tmp_path / "III").glob("snapshot_*.npz"):
        snap.unlink()
    assert fsi_cli("plot", str(tmp_path)).returncode == 0
    assert (tmp_path / "fig2_energy_ratio.png").exists() and not (tmp_path / "fig1_snapshots.png").exists()
    missing = fsi_cli("plot", str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and "no such folder" in missing.stderr and "Traceback" not in missing.stderr


def test_petsc_option_words_split_by_one_rule(tmp_path):
    """The CLI and the solid read PETSc options from command-line words alike (fsi.petsc_options):
    a value is the next word unless it is an option or an existing file (a case file)."""
    from fsi import petsc_options

    case = tmp_path / "my.cfg"
    case.write_text("")
    words = ["-solid_pc_type", "lu", "-solid_snes_monitor", "-solid_damping", "-0.5", "case.toml",
             "--bogus", "-solid_x=1", "-other_y", "2", "-solid_flag", str(case), "-solid_view", "ascii:v.toml",
             "-solid_last"]
    pairs, rest = petsc_options.split(words, "solid_")
    assert pairs == [("solid_pc_type", "lu"), ("solid_snes_monitor", None), ("solid_damping", "-0.5"),
                     ("solid_flag", None), ("solid_view", "ascii:v.toml"), ("solid_last", None)]
    assert rest == ["case.toml", "--bogus", "-solid_x=1", "-other_y", "2", str(case)]


def test_plot_reads_a_study_still_writing_and_names_damage(tmp_path):
    """fsi plot on a study whose series ends in a torn line (a case still writing it) and a
    snapshot file half-written beside the others draws from what is whole; a damaged snapshot,
    a run's folder, a file: one line each."""
    import shutil

    study = tmp_path / "st"
    out = fsi_cli("study", "collagen", "--quick", "-o", str(study), "--set", "fluid.n=32",
                  "--set", "time.t_end=4e-5", "--set", "output.snapshot_times=[0.0, 2e-5]", "--set", "output.fields=false")
    assert out.returncode == 0, out.stderr
    series = study / "III" / "series.csv"
    last = series.read_text().splitlines()[-1].split(",")
    series.write_text(series.read_text() + ",".join(last[:-1] + ["1.4e"]))  # all fields, the last torn
    (study / "III" / "snapshot_002.npz.tmp.npz").write_bytes(b"PK\x03")  # being written
    again = fsi_cli("plot", str(study))
    assert again.returncode == 0, again.stderr
    (study / "III" / "snapshot_001.npz").write_bytes(b"PK\x03\x04 torn")
    for target, message in ((study, f"{study / 'III' / 'snapshot_001.npz'} cannot be read"),
                            (series, "not a folder")):
        bad = fsi_cli("plot", str(target))
        assert bad.returncode == 2 and message in bad.stderr and "Traceback" not in bad.stderr, bad.stderr
    # One run's folder: its own E/E0 and area drift.
    one = fsi_cli("plot", str(study / "I"))
    assert one.returncode == 0 and one.stdout == f"figure: {study / 'I' / 'fig_energy_ratio.png'}\n", one.stderr
    # A run into a study's folder, a study into a run's: refused, nothing written (the two would
    # mix, and fsi plot could draw neither).
    before = sorted(p.name for p in study.iterdir()), sorted(p.name for p in (study / "I").iterdir())
    case = tmp_path / "c.toml"
    case.write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=1e-5").stdout)
    for args, said in ((["run", str(case), "-o", str(study)], f"-o {study}: a study's folder (its study.toml)"),
                       (["study", "collagen", "--quick", "-o", str(study / "I")],
                        f"-o {study / 'I'}: one run's folder (its series.csv)")):
        bad = fsi_cli(*args)
        assert bad.returncode == 2 and f"fsi: error: {said}" in bad.stderr, bad.stderr
    assert (sorted(p.name for p in study.iterdir()), sorted(p.name for p in (study / "I").iterdir())) == before


def test_a_folder_that_cannot_be_written_is_said_before_the_set_up(tmp_path):
    """-o into a folder no file can be made in, --resume of a run whose series cannot be
    written, a study into such a folder: one line naming the folder (and the file), exit 2,
    before the set-up (they were tracebacks after it). Read-only modes, kept to (KEEPS_TO_MODES)."""
    (tmp_path / "c.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=2e-5",
                                             "--set", "output.fields=false").stdout)
    first = fsi_cli("run", "c.toml", "-o", "out", "--set", "time.max_steps=2", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "README.txt").write_text("my notes\n")
    (tmp_path / "mine" / "README.txt").chmod(0o444)  # not fsi's: no reason to refuse the folder
    ok = fsi_cli("run", "c.toml", "-o", "mine", "--set", "time.max_steps=1", cwd=tmp_path, prefix=KEEPS_TO_MODES)
    assert ok.returncode == 0, ok.stderr
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    (tmp_path / "out" / "series.csv").chmod(0o444)
    try:
        for args, said in ((["run", "c.toml", "-o", "ro"], "-o ro: cannot write there (no file can be made in it: Permission denied)"),
                           (["run", "out/case.toml", "--resume", "out", "--set", "time.max_steps=3"],
                            "--resume out: cannot write there (out/series.csv: Permission denied)"),
                           (["study", "c.toml", "--vary", "solid.E=1e7,2e7", "-o", "ro"],
                            "-o ro: cannot write there (no file can be made in it: Permission denied)")):
            out = fsi_cli(*args, cwd=tmp_path, prefix=KEEPS_TO_MODES)
            assert out.returncode == 2 and f"fsi: error: {said}" in out.stderr, (args, out.stderr)
            assert "Traceback" not in out.stderr and "step" not in out.stderr, out.stderr
        # A case folder of a study that cannot be written: one line before any case runs.
        study = ["study", "c.toml", "--vary", "solid.E=1e7", "-o", "st", "--set", "time.max_steps=1"]
        assert fsi_cli(*study, cwd=tmp_path).returncode == 0
        (tmp_path / "st" / "c-E=1e7" / "case.toml").chmod(0o444)
        again = fsi_cli(*study, cwd=tmp_path, prefix=KEEPS_TO_MODES)
        assert again.returncode == 2 and f"cannot write there ({Path('st') / 'c-E=1e7' / 'case.toml'}: Permission " \
            "denied)" in again.stderr and "Traceback" not in again.stderr, again.stderr
    finally:
        (tmp_path / "ro").chmod(0o755)
        (tmp_path / "out" / "series.csv").chmod(0o644)


def test_a_second_run_into_a_folder_in_use_is_refused(tmp_path):
    """Two runs into one -o folder at once: the second is refused naming the first's pid (both
    ran, the second deleting the first's series, and the first's summary mixing the second's
    figures); once the first has ended, the folder is free again."""
    import os
    import signal
    import time

    # Long (1 s, ~250 000 steps): still running when the second starts; stopped below.
    (tmp_path / "c.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "output.fields=false",
                                             "--set", "time.t_end=1.0").stdout)
    first = subprocess.Popen([sys.executable, "-m", "fsi", "run", "c.toml", "-o", "out"], cwd=tmp_path,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "out" / "series.csv").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        second = fsi_cli("run", "c.toml", "-o", "out", "--set", "time.max_steps=2", cwd=tmp_path)
        assert second.returncode == 2, second.stderr
        assert f"-o out: another fsi run or study is writing there (pid {first.pid})" in second.stderr, second.stderr
        assert first.poll() is None  # untouched, still running
    finally:
        os.kill(first.pid, signal.SIGTERM)
        first.wait(timeout=120)
    after = fsi_cli("run", "c.toml", "-o", "out", "--set", "time.max_steps=2", cwd=tmp_path)
    assert after.returncode == 0 and "held an earlier run's output: replaced (--resume out would have continued it)" \
        in after.stderr, after.stderr
    last = fsi_cli("run", "c.toml", "-o", "out", "--set", "time.max_steps=2", cwd=tmp_path)  # over a finished run
    assert "replaced (it had finished; --resume out would have kept it)" in last.stderr, last.stderr
    other = fsi_cli("run", "c.toml", "-o", "out", "--set", "time.max_steps=2", "--set", "fluid.n=48", cwd=tmp_path)
    assert "replaced (it was another case (fluid.n: 32 then, 48 now): --resume out would have refused it)" in \
        other.stderr, other.stderr


def test_a_users_material_takes_its_parameters_from_the_case(tmp_path):
    """solid.params: a table of the user's own parameters, given to psi(F, ...) or to a Material
    subclass's __init__; --set solid.params.Jm=... sets one and --vary compares them (cases named
    Jm=...); each value is its own energy (their series differ; the same value twice, bitwise
    alike); a name psi does not take is refused before any run."""
    from fsi.io import read_series

    (tmp_path / "gent.py").write_text(
        "import ufl\n"
        "def gent(F, mu=8.4e6, Jm=50.0, kappa=1.55e7):\n"
        "    J = ufl.det(F)\n"
        "    I1 = ufl.tr(F.T * F) * J ** (-2 / 3)\n"
        "    return -mu / 2 * Jm * ufl.ln(1 - (I1 - 3) / Jm) + kappa / 2 * (J - 1) ** 2\n")
    (tmp_path / "a.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=2e-5",
                                             "--set", "output.fields=false", "--set", "solid.material=gent.py:gent",
                                             "--set", "solid.params.Jm=3", cwd=tmp_path).stdout)
    assert "params = {Jm = 3.0}" in (tmp_path / "a.toml").read_text()
    study = fsi_cli("study", "a.toml", "--vary", "solid.params.Jm=3,1e3", "-o", "st", cwd=tmp_path)
    assert study.returncode == 0, study.stderr
    one = fsi_cli("run", "a.toml", "-o", "one", cwd=tmp_path)  # Jm = 3 from the file itself
    assert one.returncode == 0, one.stderr
    soft, hard, same = (read_series(tmp_path / d / "series.csv")["energy_ratio"]
                        for d in ("st/a-Jm=3", "st/a-Jm=1e3", "one"))
    assert np.array_equal(soft, same) and not np.array_equal(soft, hard)
    bad = fsi_cli("run", "a.toml", "-o", "bad", "--set", "solid.params.Jx=1", cwd=tmp_path)
    assert bad.returncode == 2 and "solid.params = {'Jm': 3.0, 'Jx': 1.0}: solid.material = 'gent.py:gent': " \
        "gent(F, ...) does not take them (got an unexpected keyword argument 'Jx')" in bad.stderr, bad.stderr
    builtin = fsi_cli("case", "I", "--set", "solid.params.Jm=1")
    assert builtin.returncode == 2 and "solid.params = {'Jm': 1.0} is invalid: 'neo-hookean' takes solid.E and " \
        "solid.nu alone" in builtin.stderr, builtin.stderr


def test_a_fibre_reinforced_solid_runs_from_a_case_file(tmp_path):
    """holzapfel-gasser-ogden from a case file, its fibres in solid.params; the auto dt counts the
    fibres' stiffness, the same when the material comes from Python. At the dt of solid.E alone
    stiff fibres (k1 = 23 E, tension only) defeated the lagged tangent at step 73 and its retry
    (only the retry's first tangent was fresh): a fresh one each iteration gets through."""
    from fsi import config as cfg
    from fsi.runner import time_step
    from fsi.solid import HolzapfelGasserOgden

    text = fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=5e-4", "--set", "output.fields=false",
                   "--set", "solid.initial=ellipse", "--set", "solid.compression=0.05",
                   "--set", "solid.material=holzapfel-gasser-ogden",
                   "--set", "solid.params={k1 = 5e8, k2 = 1, fibres = [[1, 0]]}").stdout
    (tmp_path / "a.toml").write_text(text)
    assert "params = {k1 = 500000000.0, k2 = 1.0, fibres = [[1.0, 0.0]]}" in text
    auto = fsi_cli("run", "a.toml", "-o", "auto", cwd=tmp_path)
    assert auto.returncode == 0, auto.stderr
    matrix = cfg.load_case(tmp_path / "a.toml", ["solid.material=neo-hookean", "solid.params={}"])
    fibres = time_step(cfg.load_case(tmp_path / "a.toml"))
    assert fibres == pytest.approx(time_step(matrix) * (2.138e7 / (2.138e7 + 4 * 5e8)) ** 0.5, rel=1e-6)
    made = HolzapfelGasserOgden(E=2.138e7, nu=0.27, k1=5e8, k2=1.0, fibres=[[1.0, 0.0]])
    assert time_step(matrix, made) == fibres  # run_case(matrix, out, material=made) takes the same dt
    old = fsi_cli("run", "a.toml", "-o", "old", "--set", f"time.dt={time_step(matrix)!r}", cwd=tmp_path)
    assert old.returncode == 0, old.stderr
    bad = fsi_cli("study", "a.toml", "--vary", "fluid.n=32,64", "-o", "st", "--set", "solid.params.dispersion=0.5",
                  cwd=tmp_path)  # refused before any case runs, once, not in each case's run.log
    assert bad.returncode == 2 and bad.stderr.count("material parameter dispersion = 0.5 is invalid") == 1, bad.stderr
    assert not (tmp_path / "st" / "a-n=32").exists()


def test_a_new_forms_compilation_is_not_in_the_output(tmp_path):
    """The JIT's first compilation of a form (here a user's energy with a constant of its own)
    no longer prints distutils' 'building ...' and gcc command lines among fsi's messages."""
    import uuid

    value = 1 + int(uuid.uuid4().hex[:8], 16) / 2 ** 40  # a form never compiled before
    (tmp_path / "mine.py").write_text(f"from fsi.solid import NeoHookean\nbase = NeoHookean(E=2.138e7, nu=0.27)\n"
                                      f"def psi(F):\n    return {value!r} * base.psi(F)\n")
    (tmp_path / "c.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.max_steps=1",
                                             "--set", "output.fields=false").stdout)
    out = fsi_cli("run", "c.toml", "-o", "out", "--set", "solid.material=mine.py:psi", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "building 'libffcx" not in out.stderr and "gcc" not in out.stderr, out.stderr
    assert "summary:" in out.stderr  # fsi's own messages still are
    # fsi's own warnings are one line each, without fsi's file and source line.
    (tmp_path / "mine.py").write_text("import ufl\ndef forgot(F):\n    return 1e6 * (ufl.tr(F.T * F) - 3)\n")
    warned = fsi_cli("run", "c.toml", "-o", "out", "--set", "solid.material=mine.py:forgot", cwd=tmp_path)
    said = [ln for ln in warned.stderr.splitlines() if "fsi: warning: material 'forgot' is not stress-free" in ln]
    assert len(said) == 1 and "\n\n" not in warned.stderr, warned.stderr
    assert "UserWarning" not in warned.stderr, warned.stderr


def _lock_is_free(folder) -> bool:
    """Whether another process may take ``folder``'s lock (fsi.io.lock_folder) now."""
    probe = ("import fcntl, sys\nf = open(sys.argv[1], 'a+')\n"
             "try:\n    fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)\n    print('free')\n"
             "except OSError:\n    print('held')\n")
    out = subprocess.run([sys.executable, "-c", probe, str(Path(folder) / ".fsi.lock")], capture_output=True,
                         text=True, check=True)
    return out.stdout.strip() == "free"


def test_a_folder_locked_twice_by_one_process_stays_locked(tmp_path):
    """lock_folder twice on one folder in one process (two Runs there in one session): it stays
    locked until unlocked (before, the second call closed the first's file, and POSIX dropped
    the process's lock on it, the second's too: another process could then take it)."""
    from fsi.io import lock_folder, unlock_folder

    lock_folder(tmp_path)
    lock_folder(tmp_path)
    assert not _lock_is_free(tmp_path)
    unlock_folder(tmp_path)
    assert _lock_is_free(tmp_path)


def test_a_failed_run_and_a_study_free_their_folders_lock(tmp_path):
    """A run that fails in a Python session frees its folder's lock at once (it was held while
    the exception lived, so the --resume its message suggests was refused from a shell); a study
    holds its lock to its end, and with hold=True (fsi study: its table and figures are written
    after) until the caller frees it."""
    from fsi import config as cfg
    from fsi.errors import InstabilityError
    from fsi.io import unlock_folder
    from fsi.runner import run_case
    from fsi.studies import batch, collagen

    case = cfg.case_from_dict(cfg.apply_overrides(collagen.case_data(collagen.TABLE1[0]), [
        "fluid.n=32", "time.dt=5e-5", "time.t_end=1e-3", "output.fields=false"]))
    with pytest.raises(InstabilityError) as failed:
        run_case(case, tmp_path / "run")
    assert _lock_is_free(tmp_path / "run")  # while `failed` still holds the exception
    membrane = cfg.case_from_dict({"name": "m", "fluid": {"n": 32, "viscosity": 0.01},
                                   "solid": {"kind": "membrane"}, "time": {"t_end": 0.01},
                                   "output": {"fields": False}})
    batch.run_cases([membrane], tmp_path / "st", poll=0.1, echo=lambda *a: None)
    assert _lock_is_free(tmp_path / "st")
    batch.run_cases([membrane], tmp_path / "held", poll=0.1, echo=lambda *a: None, hold=True)
    assert not _lock_is_free(tmp_path / "held")
    unlock_folder(tmp_path / "held")
    assert _lock_is_free(tmp_path / "held")


def test_a_run_frees_its_folders_lock_when_it_ends(tmp_path):
    """Run(case, DIR).execute() (as run_case and fsi.benchmarks call it) frees DIR's lock at its
    end: another process may write there, and no open lock file is left for the interpreter's exit."""
    from fsi import config as cfg
    from fsi.runner import Run
    from fsi.studies import collagen

    case = collagen.cases(quick=True, overrides=["fluid.n=32", "time.t_end=1e-5", "output.fields=false"])[0]
    run = Run(case, tmp_path / "out")
    assert not _lock_is_free(tmp_path / "out")
    run.execute()
    assert _lock_is_free(tmp_path / "out") and cfg.load_case(tmp_path / "out" / "case.toml").name == case.name


def test_a_run_not_executed_frees_its_folder_when_closed(tmp_path):
    """Run.close() (or the with block's end) frees the folder of a Run made but not executed, and
    closes its series: another run may write there at once. A Run whose set-up fails frees it
    itself."""
    from fsi.runner import Run, run_case
    from fsi.studies import collagen

    case = collagen.cases(quick=True, overrides=["fluid.n=32", "time.t_end=1e-5", "output.fields=false"])[0]
    with Run(case, tmp_path / "out") as run:
        assert not _lock_is_free(tmp_path / "out") and not run.series._fh.closed
    assert _lock_is_free(tmp_path / "out") and run.series._fh.closed
    run.close()  # twice is harmless
    assert run_case(case, tmp_path / "out")["steps"] > 0
    # A Run whose own set-up fails (the initial state has no equilibrium) frees the folder too.
    from fsi.errors import SolidSolveError

    squeezed = collagen.cases(quick=True, overrides=["fluid.n=32", "solid.compression=0.9"])[0]
    with pytest.raises(SolidSolveError) as failed:
        Run(squeezed, tmp_path / "bad")
    assert _lock_is_free(tmp_path / "bad")  # while `failed` still holds the exception


def test_a_study_whose_console_is_gone_finishes_quietly(tmp_path):
    """A study's stdout closed at once (`fsi study ... | head -0`) still runs its cases and
    draws, and says nothing of the broken pipe on stderr."""
    (tmp_path / "a.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32", "--set", "time.t_end=1e-5",
                                             "--set", "output.fields=false").stdout)
    with open(tmp_path / "err.txt", "w") as errors:
        p = subprocess.Popen([sys.executable, "-m", "fsi", "study", "a.toml", "--vary", "solid.E=1e7,2e7", "-o", "st",
                              "-j", "1"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=errors)
        p.stdout.close()
        code = p.wait(timeout=300)
    err = (tmp_path / "err.txt").read_text()
    assert code == 0 and "Exception ignored" not in err and "BrokenPipe" not in err, err
    assert (tmp_path / "st" / "fig_energy_ratio.png").exists()


def test_the_cli_ignores_sigpipe_itself():
    """fsi.cli.main ignores SIGPIPE (not only `python -m`, which Python starts so): a Python
    that restored the default is not killed by a closed console."""
    code = ("import signal, sys; signal.signal(signal.SIGPIPE, signal.SIG_DFL)\n"
            "from fsi.cli import main\nsys.exit(main(['case', 'I']))\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    p.stdout.close()
    assert p.wait(timeout=120) == 0


def test_odd_folders_and_names(tmp_path):
    """A case.toml in -o that is not text is the user's (refused, one line); a study into a
    folder holding only a run's checkpoint is refused; `fsi case DEFAULT` is `fsi case`."""
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "case.toml").write_bytes(b'name = "\xff"\n')
    (tmp_path / "c.toml").write_text(fsi_cli("case", "I", "--set", "fluid.n=32").stdout)
    out = fsi_cli("run", "c.toml", "-o", "o", cwd=tmp_path)
    assert out.returncode == 2 and "is not one fsi wrote" in out.stderr and "Traceback" not in out.stderr, out.stderr
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "checkpoint.npz").write_bytes(b"")
    out = fsi_cli("study", "collagen", "--quick", "-o", "d", cwd=tmp_path)
    assert out.returncode == 2 and "one run's folder (its checkpoint.npz)" in out.stderr, out.stderr
    assert fsi_cli("case", "DEFAULT").stdout == fsi_cli("case").stdout != ""

"""The coupled FE-IB solver: identities to round-off, budgets, and the physics it must show.

Short forms run in CI; the long forms (the seed's full resolution and time) are marked slow
and run by `make test-full`.
"""

import dataclasses
import math
import re

import numpy as np
import pytest

from fsi import config as cfg
from fsi.coupling import CoupledSolver
from fsi.fluid import NavierStokes, PeriodicGrid
from fsi.io import oscillation_period, read_series
from fsi.ib import Markers
from fsi.runner import build_structure, run_case, stable_dt
from fsi.structures import SpringMembrane, enclosed_measure, initial_displacement, shape_mode
from fsi.studies import collagen


def membrane_case(n=64, t_end=0.05, **time):
    return cfg.case_from_dict({
        "name": "membrane",
        "fluid": {"n": n, "density": 1.0, "viscosity": 0.01},
        "solid": {"kind": "membrane", "semi_axes": [7 / 20, 5 / 28], "stiffness": 1.0},
        "time": {"t_end": t_end, **time},
        "output": {"fields": False, "snapshot_times": []},
    })


def collagen_case(name="I", n=32, t_end=0.02e-3, **solid):
    data = collagen.case_data(next(s for s in collagen.TABLE1 if s.case == name))
    data["fluid"]["n"] = n
    data["time"]["t_end"] = t_end
    data["solid"].update(solid)
    data["output"] = {"fields": False, "snapshot_times": []}
    return cfg.case_from_dict(data)


def power_mismatch(series):
    ps, pf = series["power_structure"][1:], series["power_fluid"][1:]
    return np.max(np.abs(ps + pf)) / np.max(np.abs(pf))


def test_power_identity_membrane(tmp_path):
    run_case(membrane_case(), tmp_path)
    s = read_series(tmp_path / "series.csv")
    assert np.max(np.abs(s["power_fluid"])) > 0
    assert power_mismatch(s) < 1e-12


def test_power_identity_fe_solid(tmp_path):
    run_case(collagen_case(), tmp_path)
    s = read_series(tmp_path / "series.csv")
    assert len(s["t"]) > 5 and power_mismatch(s) < 1e-12


def test_membrane_relaxes_to_area_preserving_circle(tmp_path):
    """IBAMR's ellipse: rho = 1, mu = 0.01, K = 1, n = 128; at t = 0.55 the mean radius
    sqrt(area/pi) is within 1% of sqrt(ab) = 0.25 and the shape has rounded off."""
    run_case(membrane_case(n=128, t_end=0.55), tmp_path)
    s = read_series(tmp_path / "series.csv")
    assert s["t"][-1] == pytest.approx(0.55, abs=1e-3)
    radius = math.sqrt(s["area"][-1] / math.pi)
    assert abs(radius - 0.25) / 0.25 < 0.01, radius
    # The quadrupole q = (a^2 - b^2)/(a^2 + b^2) of an ellipse gives its axis ratio.
    axis_ratio = np.sqrt((1 + np.abs(s["shape"])) / (1 - np.abs(s["shape"])))
    assert axis_ratio[0] == pytest.approx(0.35 / (5 / 28), rel=1e-3)
    assert axis_ratio[-1] < 0.8 * axis_ratio[0], axis_ratio[-1]
    assert np.max(np.abs(s["budget_error"])) < 1e-4


def test_energy_budget_closes(tmp_path):
    """Strain + kinetic + dissipated stays the initial strain energy (to 0.5%), n = 128."""
    run_case(collagen_case(n=128, t_end=0.05e-3), tmp_path)
    s = read_series(tmp_path / "series.csv")
    assert s["energy_ratio"][-1] < 0.999  # energy did move into the fluid
    assert np.max(np.abs(s["budget_error"])) < 5e-3


@pytest.mark.slow
def test_energy_budget_closes_full_run(tmp_path):
    run_case(collagen_case(n=128, t_end=1e-3), tmp_path)
    s = read_series(tmp_path / "series.csv")
    assert np.max(np.abs(s["budget_error"])) < 5e-3


def _period(tmp_path, name, n, t_end):
    run_case(collagen_case(name, n=n, t_end=t_end, initial="ellipse"), tmp_path / name)
    s = read_series(tmp_path / name / "series.csv")
    return oscillation_period(s["t"], s["shape"])


def test_stiffer_fibril_oscillates_faster(tmp_path):
    """Periods of cases I and V in the ratio sqrt(E_I rho_V / (E_V rho_I)), within 5%."""
    tI, tV = _period(tmp_path, "I", 64, 1e-3), _period(tmp_path, "V", 64, 1e-3)
    I, V = collagen.TABLE1[0], collagen.TABLE1[4]
    expected = math.sqrt(I.modulus_mpa * V.density / (V.modulus_mpa * I.density))
    assert math.isfinite(tI) and math.isfinite(tV)
    assert abs(tV / tI / expected - 1) < 0.05, (tI, tV, expected)


def test_uniform_compression_keeps_its_symmetry(tmp_path):
    """A uniformly compressed disk is an exact steady state (uniform stress balanced by a
    pressure jump). The collocated scheme does not keep it at rest: part of the spread force is
    not a discrete gradient and survives the projection, so fluid leaks in (DESIGN.md; issue 6's
    staggered scheme is measured against this). What must hold: the disk stays a disk, the
    spurious flow only changes its area, and the energy budget closes."""
    run_case(collagen_case(n=64, t_end=0.05e-3, initial="uniform"), tmp_path)
    u = read_series(tmp_path / "series.csv")
    assert np.max(np.abs(u["shape"])) < 1e-3
    assert u["area_drift"][-1] > 0 and np.max(np.abs(u["budget_error"])) < 5e-3
    # The leak's rate matches the spurious speed: d(area)/dt ~ perimeter x inflow speed.
    rate = np.gradient(u["area"], u["t"])[-5:].mean()
    assert 0 < rate < 2 * math.pi * 0.2 * np.max(u["max_speed"])


def test_auto_dt_is_the_stated_fraction_of_the_stability_scale():
    case = collagen_case(n=128)
    assert case.time.safety * stable_dt(case) == pytest.approx(0.6 * (1 / 128) * math.sqrt(0.9969 / 2.138e7))


def test_a_run_of_absurdly_many_steps_is_refused(tmp_path):
    """time.dt = 1e-300 (or a density of 1e-300 under the auto dt) would be ~1e296 steps: refused
    naming the values, before any output; with time.max_steps it is the user's to cap."""
    from fsi.errors import ConfigError
    from fsi.runner import time_step

    base = cfg.case_to_dict(collagen_case(n=32))
    for section, key, value in (("time", "dt", 1e-300), ("fluid", "density", 1e-300)):
        data = {**base, section: {**base[section], key: value}}
        case = cfg.case_from_dict(data)
        with pytest.raises(ConfigError, match=r"time.t_end = 2e-05 s would take [0-9.e+]+ steps, more than 1e\+09"):
            run_case(case, tmp_path / key)
        assert not (tmp_path / key).exists()
        capped = cfg.case_from_dict({**data, "time": {**data["time"], "max_steps": 3}})
        assert time_step(capped) > 0

@pytest.mark.parametrize("dt", [-0.1, 0.0, float("nan"), "0.1"])
def test_bad_dt_raises_before_anything_moves(dt):
    """A bad dt is refused naming it, before the structure is solved at a new position."""
    from fsi.structures import SpringMembrane

    grid = PeriodicGrid(16, 1.0, 2)
    membrane = SpringMembrane.ellipse((0.5, 0.5), (0.3, 0.2), 40, 1.0)
    solver = CoupledSolver(NavierStokes(grid, 1.0, 0.01), membrane, "peskin4", v0=np.ones(grid.vector_shape))
    energy, X = membrane.energy(), solver.X.copy()
    with pytest.raises(ValueError, match="dt must be"):
        solver.step(dt)
    assert membrane.energy() == energy and np.array_equal(solver.X, X) and solver.step_index == 0


@pytest.mark.parametrize("spacing", [0.0, -1.0, float("nan"), "1"])
def test_bad_sample_spacing_raises_at_construction(spacing):
    from fsi.structures import SpringMembrane

    grid = PeriodicGrid(16, 1.0, 2)
    with pytest.raises(ValueError, match="sample_spacing must be"):
        CoupledSolver(NavierStokes(grid, 1.0, 0.01), SpringMembrane.ellipse((0.5, 0.5), (0.3, 0.2), 40, 1.0),
                      "peskin4", sample_spacing=spacing)


def test_a_users_material_runs_coupled(tmp_path):
    """run_case(material=...): the FE solid takes the caller's Material instead of the case's
    solid.material. The built-in Neo-Hookean's own energy, given as a user's, runs the same
    series bitwise; a resume with another material is refused."""
    from fsi.errors import ConfigError, FsiError
    from fsi.solid import Material, NeoHookean

    case = collagen_case(n=32, t_end=3e-5)
    builtin = NeoHookean(E=case.solid.E, nu=case.solid.nu)
    mine = Material(psi=builtin.psi, name="mine", modulus=builtin.mu)
    run_case(case, tmp_path / "builtin")
    run_case(case, tmp_path / "mine", material=mine)
    # Its record says the material is not in it, and how to resume (its header's command alone
    # would run the case's solid.material), and still loads as the case.
    from fsi import config as cfg

    lines = (tmp_path / "mine" / "case.toml").read_text().splitlines()
    assert lines[0] == cfg.RECORD_HEADER and lines[1] == (
        "# (with run_case(case, DIR, material=..., resume=True): this run's material came from Python and is not "
        "in this file)"), lines[:2]
    assert cfg.load_case(tmp_path / "mine" / "case.toml") == case
    assert "came from Python" not in (tmp_path / "builtin" / "case.toml").read_text()
    a, b = (read_series(tmp_path / d / "series.csv") for d in ("builtin", "mine"))
    assert all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    with pytest.raises(FsiError, match=r'another case \(solid\.material: "Material\(mine\)" then, "neo-hookean" now\); '
                                      r'.* may change\); its material came from Python: run_case\(case, DIR, '
                                      r'material=\.\.\., resume=True\)$'):
        run_case(case, tmp_path / "mine", resume=True)
    # Another energy under the same name: the checkpoint's fingerprint (psi and P at a test
    # deformation) tells; an equal material (a new object) resumes.
    stiffer = NeoHookean(E=2 * case.solid.E, nu=case.solid.nu)
    before = (tmp_path / "mine" / "case.toml").read_text()
    with pytest.raises(FsiError, match="written with another material"):
        run_case(case, tmp_path / "mine", resume=True, material=Material(psi=stiffer.psi, name="mine"))
    assert (tmp_path / "mine" / "case.toml").read_text() == before  # a refused resume changes nothing
    longer = collagen_case(n=32, t_end=4e-5)
    again = Material(psi=NeoHookean(E=case.solid.E, nu=case.solid.nu).psi, name="mine", modulus=builtin.mu)
    assert run_case(longer, tmp_path / "mine", resume=True, material=again)["steps"] > len(b["t"]) - 1
    # Every form a case file's solid.material takes: a built-in's name and a Material subclass
    # (made with the case's E and nu) bitwise; a bare psi(F) (its modulus probed from psi) to round-off.
    for name, material in (("name", "neo-hookean"), ("subclass", NeoHookean), ("psi", builtin.psi)):
        run_case(case, tmp_path / name, material=material)
        c = read_series(tmp_path / name / "series.csv")
        same = ((lambda x, y: np.allclose(x, y, rtol=1e-7, atol=0, equal_nan=True)) if name == "psi"
                else (lambda x, y: np.array_equal(x, y, equal_nan=True)))
        assert all(same(a[k], c[k]) for k in a), name
    with pytest.raises(ConfigError, match=r"^material: 42 is int, not a function psi\(F\), a Material"):
        run_case(case, tmp_path / "x", material=42)
    assert not (tmp_path / "x").exists()


def test_a_materials_file_runs_coupled(tmp_path):
    """solid.material = "file.py:name" (what fsi run and fsi study take): a Material there, a
    Material subclass (made with the case's E and nu) and a function psi(F) each run the built-in
    Neo-Hookean's series; a changed file is refused on resume; a file that cannot give a material
    is one ConfigError naming solid.material, before any output."""
    from fsi.errors import ConfigError, FsiError

    case = collagen_case(n=32, t_end=3e-5)
    E, nu = case.solid.E, case.solid.nu
    mine = tmp_path / "mine.py"
    source = (f"from fsi.solid import NeoHookean\n"
              f"class Mine(NeoHookean):\n    name = 'mine'\n"
              f"made = NeoHookean(E={E!r}, nu={nu!r})\n"
              f"def psi(F):\n    return made.psi(F)\n")
    mine.write_text(source)
    run_case(case, tmp_path / "builtin")
    a = read_series(tmp_path / "builtin" / "series.csv")
    for attr in ("Mine", "made", "psi"):
        other = dataclasses.replace(case, solid=dataclasses.replace(case.solid, material=f"{mine}:{attr}"))
        run_case(other, tmp_path / attr)
        b = read_series(tmp_path / attr / "series.csv")
        if attr == "psi":  # its modulus (the tolerances' scale) is probed from psi: equal to round-off
            assert all(np.allclose(a[k], b[k], rtol=1e-7, atol=0, equal_nan=True) for k in a)
        else:
            assert all(np.array_equal(a[k], b[k], equal_nan=True) for k in a), attr
    mine.write_text(source.replace(f"E={E!r}", f"E={2 * E!r}"))
    with pytest.raises(FsiError, match="written with another material"):
        run_case(other, tmp_path / "psi", resume=True)
    (tmp_path / "raises.py").write_text("import math\nmath.sqrt(-1)\n")
    for material, message in ((f"{mine}:nope", f"{mine} has no 'nope' "
                                                r"\(it has Mine, NeoHookean, psi\)"),
                              (f"{tmp_path / 'raises.py'}:psi", "running .*raises.py failed: ValueError: math domain")):
        bad = dataclasses.replace(case, solid=dataclasses.replace(case.solid, material=material))
        with pytest.raises(ConfigError, match=f"solid.material = '{material}': {message}"):
            run_case(bad, tmp_path / "bad")
        assert not (tmp_path / "bad").exists()


def test_a_users_material_stiffness_and_a_locking_one_resume(tmp_path, caplog):
    """A user's energy stiffer (or softer) than solid.E and solid.nu say is warned about, for they
    set the auto time step alone; one as stiff is not. A locking energy, not finite at the
    checkpoint's test deformation (its fingerprint NaN), still resumes (NaN != NaN refused it)."""
    import logging

    import ufl

    from fsi.solid import NeoHookean

    case = collagen_case(n=32, t_end=3e-5, initial="none")
    as_said = NeoHookean(E=case.solid.E, nu=case.solid.nu)
    stiff = NeoHookean(E=24 * case.solid.E, nu=case.solid.nu)

    def gent(F, Jm=1e-3):  # locks at I1bar - 3 = Jm: NaN at the test deformation (I1bar - 3 ~ 0.026)
        J = ufl.det(F)
        I1 = ufl.tr(F.T * F) * J ** (-2 / 3)
        return -as_said.mu / 2 * Jm * ufl.ln(1 - (I1 - 3) / Jm) + as_said.kappa / 2 * (J - 1) ** 2
    with caplog.at_level(logging.WARNING, logger="fsi"):
        run_case(case, tmp_path / "stiff", material=stiff.psi)
        said = [r.message for r in caplog.records if "shear stiffness at F = I" in r.message]
        assert len(said) == 1 and "is 24 x that of solid.E" in said[0] and "4.9 x the stable one's" in said[0], said
        caplog.clear()
        first = run_case(dataclasses.replace(case, time=dataclasses.replace(case.time, max_steps=2)),
                         tmp_path / "gent", material=gent)
    assert not [r for r in caplog.records if "shear stiffness at F = I" in r.message]
    assert first["steps"] == 2
    again = run_case(dataclasses.replace(case, time=dataclasses.replace(case.time, max_steps=4)),
                     tmp_path / "gent", resume=True, material=gent)
    assert again["steps"] == 4

@pytest.mark.parametrize("shape", ["disk", "ball"])
def test_a_bad_energy_is_named_before_the_mesh_is_built(tmp_path, monkeypatch, shape):
    """A user's psi that is not a scalar is refused before the solid's mesh is built (a 3D mesh
    at n = 64 took 20 s to build before the error came); a good one runs past the check."""
    import ufl

    from fsi import solid as fe
    from fsi.errors import ConfigError

    built = []
    for name in ("disk_mesh", "ball_mesh"):
        real = getattr(fe, name)
        monkeypatch.setattr(fe, name, lambda *a, _real=real, **k: built.append(1) or _real(*a, **k))
    over = {"shape": shape} if shape == "disk" else {"shape": "ball", "centre": [0.5, 0.5, 0.5]}
    data = cfg.case_to_dict(collagen_case(n=16, t_end=3e-5))
    data["fluid"]["dim"] = len(over.get("centre", [0, 0]))
    data["solid"].update(over)
    case = cfg.case_from_dict(data)
    with pytest.raises(ConfigError, match=r"^material 'vector': psi\(F\) must be a scalar UFL expression of F, "
                                          r"got shape \(3,\)$"):
        run_case(case, tmp_path / "bad", material=fe.Material(psi=lambda F: F[0, :], name="vector"))
    assert not built
    structure, _ = build_structure(case, material=lambda F: 0.5 * (ufl.tr(F.T * F) - 3 - 2 * ufl.ln(ufl.det(F))))
    assert built and structure.solid.shear_modulus == pytest.approx(1.0, rel=1e-12)

def test_a_record_with_relative_files_resumes_from_another_folder(tmp_path, monkeypatch):
    """A case naming its material and initial state by relative paths: the run's record
    (DIR/case.toml) holds them absolute, so `fsi run DIR/case.toml --resume DIR` works from any
    folder (it was refused: "an existing .py file is required")."""
    from fsi.runner import Run

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "mine.py").write_text(
        "import numpy as np\nfrom fsi.solid import NeoHookean\n"
        f"made = NeoHookean(E={collagen_case().solid.E!r}, nu=0.27)\n"
        "def squeeze(X):\n    return -0.05 * (X - np.array([0.5, 0.5]))\n")
    monkeypatch.chdir(tmp_path / "a")
    case = collagen_case(n=32, t_end=3e-5, material="mine.py:made", initial="mine.py:squeeze")
    first = run_case(dataclasses.replace(case, time=dataclasses.replace(case.time, max_steps=2)), "out")
    monkeypatch.chdir(tmp_path / "b")
    record = cfg.load_case(tmp_path / "a" / "out" / "case.toml")
    assert record.solid.material == f"{tmp_path / 'a' / 'mine.py'}:made"
    assert record.solid.initial == f"{tmp_path / 'a' / 'mine.py'}:squeeze"
    longer = dataclasses.replace(record, time=dataclasses.replace(record.time, max_steps=4))
    again = Run(longer, tmp_path / "a" / "out", resume=True).execute()
    assert first["steps"] == 2 and again["steps"] > 2

def test_odd_choices_are_warned_about(tmp_path, caplog):
    """More FFTW threads than cores, and a body narrower than the kernel: they run, with a warning."""
    import logging
    import os

    cores = len(os.sched_getaffinity(0))
    fine = collagen_case(n=32, t_end=3e-5)
    odd = cfg.case_from_dict({**cfg.case_to_dict(fine), "fluid": {**cfg.case_to_dict(fine)["fluid"],
                                                                  "threads": cores + 1},
                              "solid": {**cfg.case_to_dict(fine)["solid"], "radius": 0.06, "spacing": 1.0}})
    with caplog.at_level(logging.WARNING, logger="fsi"):
        run_case(fine, tmp_path / "fine")
        assert not [r for r in caplog.records if "cores" in r.message or "kernel's width" in r.message]
        run_case(odd, tmp_path / "odd")
    said = [r.message for r in caplog.records]
    assert any(f"fluid.threads = {cores + 1} is more than the {cores} cores" in m for m in said), said
    assert any("diameter 2 solid.radius = 0.12 cm is below the kernel's width (4 h = 0.125 cm)" in m
               for m in said), said
    assert not [m for m in said if "CGS" in m or "a long run" in m], said
    # A density in kg/m^3, a t_end in ms taken as seconds: said before the (long) run; capped here.
    from fsi.runner import Run

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fsi"):
        with Run(collagen_case(n=32, t_end=1.0), tmp_path / "long"):
            pass
        slow = collagen_case(n=32, t_end=1e-3)  # (at 1000x the density, dt is 30x longer)
        with Run(cfg.case_from_dict({**cfg.case_to_dict(slow), "fluid": {**cfg.case_to_dict(slow)["fluid"],
                                                                         "density": 997.0}}), tmp_path / "si"):
            pass
    said = [r.message for r in caplog.records]
    assert any(" steps to time.t_end = 1 s at time.dt = " in m and "a long run" in m for m in said), said
    assert any("fluid.density = 997 g/cm^3: fsi's units are CGS" in m for m in said), said


def test_a_mesh_in_other_units_and_positions_for_displacements_are_warned_about(tmp_path, caplog):
    """Two slips the set-up can see: a mesh file narrower than the kernel (in metres, say: the
    radius check is for the built-in shapes), and an initial u(X) that returns positions x, not
    displacements x - X (it moves the boundary by more than half the body's size)."""
    import logging

    import meshio
    from mpi4py import MPI

    from fsi.runner import Run
    from fsi.solid import compat, disk_mesh

    for radius, name in ((0.002, "small"), (0.2, "fine")):
        m = disk_mesh(radius=radius, spacing=radius / 8, comm=MPI.COMM_SELF)
        x = m.geometry.x
        cells = compat.adjacency_array(m.geometry.dofmap, m.topology.index_map(2).size_local)
        meshio.write(tmp_path / f"{name}.vtu", meshio.Mesh(x, [("triangle", cells)]))
    base = cfg.case_to_dict(collagen_case(n=32, t_end=3e-5, initial="none"))
    with caplog.at_level(logging.WARNING, logger="fsi"):
        for name in ("small", "fine"):
            case = cfg.case_from_dict({**base, "solid": {**base["solid"], "shape": "mesh",
                                                         "mesh_file": str(tmp_path / f"{name}.vtu")}})
            with Run(case, tmp_path / name):
                pass
        said = [r.message for r in caplog.records]
        assert [m for m in said if "kernel's width" in m] == [
            "I: the solid's narrowest extent (its mesh file's) = 0.004 cm is below the kernel's width (4 h = 0.125 "
            "cm): the fluid sees it smeared over the kernel; refine fluid.n (or is the mesh in other units than cm?)"]
        caplog.clear()
        # Narrow across, though not along the axes: a strip at 45 degrees, a ring's wall (a box
        # of their own); their diameter 4 area / perimeter says so (a strip's: twice its width).
        occ = 'SetFactory("OpenCASCADE");\n'
        for name, text, diameter in (
                ("strip", occ + "Rectangle(1) = {0.3, 0.495, 0, 0.4, 0.01};\n"
                                "Rotate {{0, 0, 1}, {0.5, 0.5, 0}, Pi/4} {Surface{1};}\n", 4 * 0.004 / 0.82),
                ("ring", occ + "Disk(1) = {0.5, 0.5, 0, 0.2};\nDisk(2) = {0.5, 0.5, 0, 0.195};\n"
                               "BooleanDifference{Surface{1}; Delete;}{Surface{2}; Delete;}\n", 0.01),
                ("square", occ + "Rectangle(1) = {0.35, 0.35, 0, 0.3, 0.3};\n", None)):
            (tmp_path / f"{name}.geo").write_text(text)
            case = cfg.case_from_dict({**base, "solid": {**base["solid"], "shape": "mesh",
                                                         "mesh_file": str(tmp_path / f"{name}.geo")}})
            with Run(case, tmp_path / name):
                pass
            told = [r.message for r in caplog.records if "kernel's width" in r.message]
            if diameter is None:
                assert told == [], told
                continue
            assert len(told) == 1 and told[0].startswith(
                "I: the solid's diameter 4 area / perimeter (its mesh file's; a strip's: twice its width) = "), told
            assert float(told[0].split(" = ")[1].split(" cm")[0]) == pytest.approx(diameter, rel=0.02), told
            caplog.clear()
        case = collagen_case(n=32, t_end=3e-5)
        for name, u in (("positions", lambda X: 0.95 * (X - 0.5) + 0.5), ("displacement", lambda X: 0.05 * (0.5 - X)),
                        ("stretch", lambda X: np.column_stack([1.1 * (X[:, 0] - 0.5), 0 * X[:, 1]])),
                        ("shift", lambda X: np.tile([0.21, 0.0], (len(X), 1)))):  # large, but displacements
            with Run(case, tmp_path / name, initial=u):
                pass
    said = [r.message for r in caplog.records if "u(X)" in r.message]
    assert len(said) == 1 and said[0].startswith("I: the initial u(X) is within 0.01 cm of X itself (the solid's size "
                                                 "is 0.4"), said
    assert said[0].endswith("near 2 X: u(X) is the displacement x - X of each point X, not its position x"), said


def test_a_users_initial_state_runs_coupled(tmp_path):
    """solid.initial = "file.py:name", a function u(X) of the reference boundary points: the
    ellipse variant written as one (or given as run_case's initial) runs the built-in's series
    bitwise; a function that raises, returns the wrong shape or NaN, or is not a function is one
    ConfigError naming solid.initial."""
    from fsi.errors import ConfigError, FsiError

    case = collagen_case(n=32, t_end=3e-5, initial="ellipse")
    assert case.solid.centre[1] == 0.5 and case.solid.compression == 0.1
    mine = tmp_path / "mine.py"
    mine.write_text("import numpy as np\n"
                    "def squeeze(X):\n    u = np.zeros_like(X)\n    u[:, 1] = -0.1 * (X[:, 1] - 0.5)\n    return u\n"
                    "def column(X):\n    return X[:, :1]\n"
                    "def nan(X):\n    return X * np.nan\n"
                    "def fails(X):\n    return 1 / 0\n"
                    "def leaves(X):\n    raise SystemExit(0)\n"
                    "number = 3\n")
    run_case(case, tmp_path / "builtin")
    with_file = lambda name: dataclasses.replace(  # noqa: E731
        case, solid=dataclasses.replace(case.solid, initial=f"{mine}:{name}"))
    run_case(with_file("squeeze"), tmp_path / "mine")

    def squeeze(X):  # the same, from Python: run_case(initial=...) in place of solid.initial
        u = np.zeros_like(X)
        u[:, 1] = -0.1 * (X[:, 1] - 0.5)
        return u

    seed = dataclasses.replace(case, solid=dataclasses.replace(case.solid, initial="seed"))
    run_case(seed, tmp_path / "api", initial=squeeze)
    assert "# (with run_case(case, DIR, initial=..., resume=True): this run's initial came from Python" in (
        tmp_path / "api" / "case.toml").read_text()
    a, b, c = (read_series(tmp_path / d / "series.csv") for d in ("builtin", "mine", "api"))
    assert all(np.array_equal(a[k], b[k], equal_nan=True) and np.array_equal(a[k], c[k], equal_nan=True) for k in a)
    with pytest.raises(FsiError, match=r"another case \(solid.initial: \"function\(squeeze\)\" then, \"seed\" now\)"):
        run_case(seed, tmp_path / "api", resume=True)
    with pytest.raises(ConfigError, match="initial = 3: a function u"):
        run_case(seed, tmp_path / "x", initial=3)
    with pytest.raises(ConfigError, match="is for an FE solid; solid.kind = 'membrane'"):
        run_case(membrane_case(), tmp_path / "x", initial=squeeze)
    for name, message in (("column", r"column\(X\) must return finite displacements shaped as X, the \d+ "
                                     r"reference boundary points \(\d+, 2\); got shape \(\d+, 1\)$"),
                          ("nan", r"nan\(X\) must return .* with non-finite values$"),
                          ("fails", r"fails\(X\) failed: ZeroDivisionError: division by zero$"),
                          ("leaves", r"leaves\(X\) failed: SystemExit: 0$"),
                          ("number", r"= '.*mine.py:number': number is int, not a function u\(X\)$"),
                          ("nope", r"= '.*mine.py:nope': .*mine.py has no 'nope' \(it has column, fails, leaves, nan, squeeze\)$")):
        with pytest.raises(ConfigError, match=r"^solid.initial.*" + message):
            run_case(with_file(name), tmp_path / name)


@pytest.mark.parametrize("scheme, kernel", [("collocated", "peskin4"), ("staggered", "cbs43")])
def test_the_coupled_step_is_the_lai_peskin_step_written_out(scheme, kernel):
    """CoupledSolver.step against the seed's section 2.3 spelled out with the public pieces:
    X^{n+1/2} = X^n + dt/2 U(v^n; X^n); the forces there, spread from there; both fluid
    substeps; X^{n+1} = X^n + dt U(v^{n+1/2}; X^{n+1/2}). The power identity cannot see the
    order of these (it holds at any configuration); this can."""
    grid = PeriodicGrid(32, 1.0, 2)
    ns, ref = NavierStokes(grid, 1.0, 0.01, scheme=scheme), NavierStokes(grid, 1.0, 0.01, scheme=scheme)
    membrane = SpringMembrane.ellipse((0.5, 0.5), (0.3, 0.2), 100, 1.0)
    v0 = ns.project(np.random.default_rng(0).standard_normal(grid.vector_shape))
    solver = CoupledSolver(ns, membrane, kernel, v0=v0)
    dt = 0.5 * grid.h
    X0 = solver.X.copy()
    rep = solver.step(dt)
    Xh = X0 + 0.5 * dt * Markers(grid, X0, kernel, scheme).interpolate(v0)
    F = SpringMembrane(membrane.reference_positions, 1.0).forces(Xh)
    at_half = Markers(grid, Xh, kernel, scheme)
    vh, vn = ref.step(v0, at_half.spread(F), dt)
    U = at_half.interpolate(vh)
    assert np.abs(solver.X_half - Xh).max() <= 1e-14
    assert np.abs(solver.X - (X0 + dt * U)).max() <= 1e-14
    assert np.abs(solver.v - vn).max() <= 1e-13 * np.abs(vn).max()
    assert rep.power_structure == pytest.approx(float(np.sum(F * U)), rel=1e-13)


def test_membrane_forces_on_a_circle_match_the_closed_form():
    """M springs of stiffness K/ds (ds = 2 pi/M) on a circle of radius R: each marker force (the
    one that holds the membrane there; the fluid receives the opposite, inwards) points
    outwards with magnitude K/ds 2 (1 - cos ds) R; the energy is K/2 M (2 R sin(ds/2))^2 / ds."""
    M, R, K = 64, 0.3, 2.5
    membrane = SpringMembrane.ellipse((0.5, 0.5), (R, R), M, K)
    X = membrane.reference_positions
    F, d, ds = membrane.forces(X), X - 0.5, 2 * math.pi / M
    expect = K / ds * 2 * (1 - math.cos(ds)) * R
    assert np.abs(np.sum(F * d, axis=1) / R - expect).max() <= 1e-12 * expect
    assert np.abs(F[:, 0] * d[:, 1] - F[:, 1] * d[:, 0]).max() <= 1e-12 * expect * R  # radial
    assert membrane.energy() == pytest.approx(0.5 * K * M * (2 * R * math.sin(ds / 2)) ** 2 / ds, rel=1e-12)


def test_shape_mode_of_an_ellipse_has_its_sign_however_its_boundary_is_spaced(tmp_path):
    """The series' shape column: (a^2 - b^2)/(a^2 + b^2) for an ellipse of semi-axes a (along x)
    and b, negative when it is longer along y; from the enclosed region's second moments, so
    the same for a mesh whose boundary nodes are h/8 apart on one side and h/2 on the other
    (the markers' own quadrupole gave such a circle 0.0486); in 3D the same, in the x1-x2 plane."""
    from fsi.solid import ball_mesh, load_mesh

    s = np.arange(50) * 2 * math.pi / 50
    for a, b in ((0.35, 0.2), (0.2, 0.35)):
        X = np.column_stack([0.5 + a * np.cos(s), 0.5 + b * np.sin(s)])
        assert shape_mode(X, SpringMembrane(X, 1.0).enclosing) == pytest.approx((a * a - b * b) / (a * a + b * b),
                                                                                rel=1e-12)
    geo = tmp_path / "graded.geo"
    fine, coarse = 1 / 512, 1 / 128
    ring = [(0, fine), (45, fine), (90, coarse), (180, coarse), (270, coarse), (315, fine)]
    geo.write_text(f"Point(1) = {{0.5, 0.5, 0, {coarse}}};\n" + "".join(
        f"Point({k + 2}) = {{{0.5 + 0.2 * math.cos(math.radians(t))!r}, {0.5 + 0.2 * math.sin(math.radians(t))!r}, 0, "
        f"{size}}};\n" for k, (t, size) in enumerate(ring)) + "".join(
        f"Circle({k + 1}) = {{{k + 2}, 1, {(k + 1) % 6 + 2}}};\n" for k in range(6))
        + "Curve Loop(1) = {1, 2, 3, 4, 5, 6};\nPlane Surface(1) = {1};\n")
    from fsi.solid import NeoHookean, QuasiStaticSolid

    solid = QuasiStaticSolid(load_mesh(geo), NeoHookean(E=1.0, nu=0.3))
    X, rows = solid.boundary_points, solid.enclosing_simplices
    gap = np.linalg.norm(np.diff(X[rows], axis=1)[:, 0], axis=1)
    assert gap.max() / gap.min() > 3  # graded indeed
    assert abs(shape_mode(X, rows)) < 1e-4
    squeezed = X + initial_displacement(X, "ellipse", (0.5, 0.5), 0.2, 0.1)
    assert shape_mode(squeezed, rows) == pytest.approx((1 - 0.81) / (1 + 0.81), rel=1e-3)
    ball = QuasiStaticSolid(ball_mesh(centre=(0.5, 0.5, 0.5), radius=0.2, spacing=0.04), NeoHookean(E=1.0, nu=0.3))
    Y = ball.boundary_points + initial_displacement(ball.boundary_points, "ellipse", (0.5, 0.5, 0.5), 0.2, 0.1)
    assert shape_mode(Y, ball.enclosing_simplices) == pytest.approx((1 - 0.81) / (1 + 0.81), rel=2e-2)


def test_the_seed_pre_deformation_and_its_band_edge():
    """The seed's u = (0, -c (X2 - c2)) where |X2 - c2| / r >= 1/sqrt 2, else 0: points at
    45 degrees (as a mesh places them, with round-off) are on the compressed side, points just
    inside are not; the ellipse variant compresses everywhere, uniform radially."""
    r, c, k = 0.2, np.array([0.5, 0.5]), 0.1
    angles = np.radians([0.0, 44.9, 45.0, 135.0, 225.0, 315.0, 60.0, 90.0, 270.0])
    X = c + r * np.column_stack([np.cos(angles), np.sin(angles)])
    u = initial_displacement(X, "seed", c, r, k)
    squeezed = np.array([False, False, True, True, True, True, True, True, True])
    assert np.array_equal(u[:, 0], np.zeros(len(X)))
    assert np.array_equal(u[:, 1], np.where(squeezed, -k * (X[:, 1] - c[1]), 0.0))
    assert np.array_equal(initial_displacement(X, "ellipse", c, r, k)[:, 1], -k * (X[:, 1] - c[1]))
    assert np.array_equal(initial_displacement(X, "uniform", c, r, k), -k * (X - c))


# A C, not star-shaped about any point, away from the box's centre; and a ball off it.
C_SHAPE = [(0.1, 0.1), (0.45, 0.1), (0.45, 0.2), (0.2, 0.2), (0.2, 0.4), (0.45, 0.4), (0.45, 0.5), (0.1, 0.5)]


def _measure(solid, u=None):
    """The assembled area (2D) or volume of the solid's mesh displaced by u: integral of det F."""
    from dolfinx import fem
    from mpi4py import MPI
    import ufl

    msh = solid.mesh.mesh
    J = 1.0 if u is None else ufl.det(ufl.Identity(msh.geometry.dim) + ufl.grad(u))
    return MPI.COMM_WORLD.allreduce(fem.assemble_scalar(fem.form(J * ufl.dx(domain=msh))))


@pytest.mark.mpi
@pytest.mark.parametrize("dim", [2, 3])
def test_the_enclosed_measure_is_what_the_deformed_mesh_fills(dim):
    """The series' area (2D) or volume (3D): what the boundary's outward simplices enclose,
    whatever the solid's shape or place. At the reference positions the mesh's own (assembled),
    under a smooth map x(X) the deformed P1 mesh's (the integral of det F: exact for P1), under
    an affine one det A times it (P1 to P3, whose facets split at their dofs' lattice); the same
    rows on every rank. (The angle sort about solid.centre this replaces gave the C 0.30 of its
    area; about its markers' mean, 1.21 times.)"""
    from dolfinx import fem
    from mpi4py import MPI

    from fsi.solid import NeoHookean, QuasiStaticSolid, ball_mesh, polygon_mesh

    mesh = polygon_mesh(C_SHAPE, 0.02) if dim == 2 else ball_mesh(centre=(0.3, 0.6, 0.4), radius=0.2, spacing=0.06)
    A = np.array([[1.1, 0.2, 0.0], [-0.1, 0.9, 0.1], [0.05, 0.0, 1.2]])[:dim, :dim]

    def smooth(x):  # a swirl and a bulge, no inversion
        y = x.copy()
        y[0] += 0.05 * np.sin(4 * x[1]) + 0.1 * x[0] ** 2
        y[1] += 0.04 * np.cos(3 * x[0] + x[dim - 1])
        return y

    for degree in (1, 2, 3):
        solid = QuasiStaticSolid(mesh, NeoHookean(E=1.0, nu=0.3), degree=degree)
        X, rows = solid.boundary_points, solid.enclosing_simplices
        area = _measure(solid)
        assert np.array_equal(np.concatenate(MPI.COMM_WORLD.allgather(rows)), np.tile(rows, (MPI.COMM_WORLD.size, 1)))
        assert np.array_equal(np.unique(rows), np.arange(len(X)))  # through every marker
        if degree == 1:
            facets = len(solid.boundary_facets)
        assert len(rows) == facets * degree ** (dim - 1)
        assert enclosed_measure(X, rows) == pytest.approx(area, rel=1e-13)
        assert enclosed_measure(X @ A.T + 0.3, rows) == pytest.approx(np.linalg.det(A) * area, rel=1e-13)
        if degree == 1:
            u = fem.Function(solid.V)
            u.interpolate(lambda x: smooth(x[:dim]) - x[:dim])
            assert enclosed_measure(smooth(X.T).T, rows) == pytest.approx(_measure(solid, u), rel=1e-13)
    expected = 0.35 * 0.4 - 0.25 * 0.2 if dim == 2 else 4 / 3 * math.pi * 0.2**3
    assert area == pytest.approx(expected, rel=0.05 if dim == 3 else 1e-12)
    if dim == 2:  # part of the boundary encloses nothing
        assert QuasiStaticSolid(mesh, NeoHookean(E=1.0, nu=0.3), dirichlet_tags=(1, 2)).enclosing_simplices is None


def test_a_membrane_encloses_its_polygon_either_way_round():
    """A membrane's markers given clockwise enclose the same (positive) area as anticlockwise:
    the polygon's, M/2 sin(2 pi/M) a b for an ellipse."""
    M, a, b = 40, 0.3, 0.2
    m = SpringMembrane.ellipse((0.7, 0.4), (a, b), M, 1.0)
    expected = 0.5 * M * math.sin(2 * math.pi / M) * a * b
    for X in (m.reference_positions, m.reference_positions[::-1]):
        assert enclosed_measure(X, SpringMembrane(X, 1.0).enclosing) == pytest.approx(expected, rel=1e-13)


def test_a_ball_run_records_its_volume(tmp_path, monkeypatch):
    """3D's area column: the volume; the series starts at the ball's and stays finite; its
    figure's drift panel says volume (a 2D run's says area)."""
    import matplotlib.figure

    from fsi import plotting

    drawn, save = [], matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda fig, *a, **k: (drawn.append(fig), save(fig, *a, **k)))
    case = cfg.case_from_dict({
        "fluid": {"n": 16, "dim": 3, "density": 1.0, "viscosity": 0.01},
        "solid": {"shape": "ball", "centre": [0.5, 0.5, 0.5], "initial": "ellipse", "spacing": 0.7},
        "time": {"t_end": 0.01e-3}, "output": {"fields": False, "snapshot_times": []}})
    summary = run_case(case, tmp_path)
    s = read_series(tmp_path / "series.csv")
    assert np.all(np.isfinite(s["area"])) and s["area_drift"][0] == 0 and math.isfinite(summary["area_drift_end"])
    assert s["area"][0] == pytest.approx(0.9 * 4 / 3 * math.pi * 0.2**3, rel=0.05)  # "ellipse": 0.9 along x2
    run_case(membrane_case(t_end=0.01), tmp_path / "flat")
    for folder, said in ((tmp_path, "volume drift (V(t) - V(0)) / V(0)  (%)"),
                         (tmp_path / "flat", "area drift (A(t) - A(0)) / A(0)  (%)")):
        plotting.draw_cases_study(folder, ["."])
        assert drawn[-1].axes[1].get_ylabel() == said


def test_the_coupled_solver_checks_its_arguments_at_construction():
    """Marker positions that do not fit the structure (10 of a 50-marker membrane stepped
    quietly), non-finite starts, an unknown kernel (said only at the first step): ValueErrors
    naming them, before any step."""
    grid = PeriodicGrid(32, 1.0, 2)
    ns = NavierStokes(grid, 1.0, 0.01)
    membrane = SpringMembrane.ellipse((0.5, 0.5), (0.3, 0.2), 50, 1.0)
    X = membrane.reference_positions
    nan_v = np.zeros(grid.vector_shape)
    nan_v[0, 3, 4] = np.nan
    for kwargs, match in (({"X0": X[:10]}, r"X0 must be .* reference_positions \(50, 2\), got shape \(10, 2\)"),
                          ({"X0": np.where(X > 0.7, np.nan, X)}, "with non-finite entries"),
                          ({"v0": nan_v}, "v0 has non-finite entries"),
                          ({"t0": np.nan}, "t0 must be finite"), ({"step0": 1.7}, "step0 a count"),
                          ({"step0": -5}, "step0 a count")):
        with pytest.raises(ValueError, match=match):
            CoupledSolver(ns, membrane, "peskin4", **kwargs)
    with pytest.raises(ValueError, match="bogus"):
        CoupledSolver(ns, membrane, "bogus")


def test_the_spring_membrane_checks_its_arguments():
    X = SpringMembrane.ellipse((0.5, 0.5), (0.3, 0.2), 20, 1.0).reference_positions
    for args, match in (((X, "1"), "stiffness must be a positive finite number, got '1'"),
                        ((X, np.ones(3)), "stiffness must be"), ((X, np.inf), "stiffness must be"),
                        ((X, True), "stiffness must be"), ((np.where(X > 0.7, np.nan, X), 1.0), "non-finite")):
        with pytest.raises(ValueError, match=match):
            SpringMembrane(*args)
    for args, match in ((((0.5, 0.5), (0.3, 0.2), 10.5, 1.0), "markers must be an integer >= 3, got 10.5"),
                        (((0.5, 0.5), (0.3, 0.2), "10", 1.0), "markers must be"),
                        (((0.5, 0.5), (-0.3, 0.2), 10, 1.0), "two positive semi_axes"),
                        (((0.5, 0.5), 0.3, 10, 1.0), "two positive semi_axes")):
        with pytest.raises(ValueError, match=match):
            SpringMembrane.ellipse(*args)
    membrane = SpringMembrane(X, 1.0)
    for bad in (X[:10], X.T):
        with pytest.raises(ValueError, match=r"X must have the markers' shape \(20, 2\)"):
            membrane.forces(bad)


def test_a_bad_energy_in_a_case_file_is_named_by_its_key(tmp_path):
    """A case file's own energy that is not a scalar: the error names solid.material and the
    file (it named the function alone), before any output."""
    from fsi.errors import ConfigError

    (tmp_path / "mine.py").write_text("def vector(F):\n    return F[0, :]\n")
    case = collagen_case(n=32, material=f"{tmp_path / 'mine.py'}:vector")
    with pytest.raises(ConfigError, match=rf"^solid.material = '{tmp_path / 'mine.py'}:vector': material 'vector': "
                                          r"psi\(F\) must be a scalar UFL expression of F, got shape \(3,\)$"):
        run_case(case, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_readmes_own_structure_runs(capsys):
    """The README's recipe for a structure of your own (springs with a rest length, in a loop
    of your own) runs as printed: Newton's third law to round-off every step (its own assert),
    and the ring, released from an ellipse, has given energy to the fluid."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("## Your own structure", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    space = {}
    exec(compile(code, "README.md", "exec"), space)
    ring, X0, rep = space["ring"], space["X0"], space["rep"]
    assert capsys.readouterr().out.startswith("t = 0.200: strain energy ")
    start = type(ring)(X0, ring.k, ring.L0)  # the ring as released
    start.forces(X0)
    assert 0 < rep.kinetic and ring.energy() + rep.kinetic < start.energy()  # the rest: dissipated


def test_a_material_past_its_domain_at_the_start_is_named_not_blamed_on_the_time_step(tmp_path):
    """A Gent solid whose initial state is past its limit (Jm = 0.001 against the ellipse's 10%
    compression) has finite forces and a NaN energy: the run said "E0 = nan: the solid starts
    unstrained", then blamed its time step at step 1. It now stops at set-up, naming psi."""
    import ufl

    from fsi.errors import SolidSolveError

    def gent(F, Jm=0.001):
        J = ufl.det(F)
        return -1e6 / 2 * Jm * ufl.ln(1 - (ufl.tr(F.T * F) * J ** (-2 / 3) - 3) / Jm) + 5e6 / 2 * (J - 1) ** 2

    case = collagen_case(n=32, t_end=3e-5, initial="ellipse")
    with pytest.raises(SolidSolveError, match=r"^I: step 0, t = 0, the initial state: the strain energy is nan: "
                                              r"material 'gent': psi is not finite somewhere in the solid"):
        run_case(case, tmp_path / "gent", material=gent)
    assert not (tmp_path / "gent" / "series.csv").exists()


def test_an_unstrained_mesh_of_ones_own_is_told_why(tmp_path, caplog):
    """A mesh file's solid with solid.initial = "none" starts unstrained: the warning adds that
    the built-in states deform the disk of solid.centre and solid.radius, which may miss it."""
    import logging

    from fsi.runner import Run

    path = tmp_path / "sq.geo"
    corners = [(0.35, 0.35), (0.65, 0.35), (0.65, 0.65), (0.35, 0.65)]
    path.write_text("".join(f"Point({i + 1}) = {{{x}, {y}, 0, 1}};\n" for i, (x, y) in enumerate(corners))
                    + "".join(f"Line({i + 1}) = {{{i + 1}, {(i + 1) % 4 + 1}}};\n" for i in range(4))
                    + "Curve Loop(1) = {1, 2, 3, 4};\nPlane Surface(1) = {1};\n")
    base = cfg.case_to_dict(collagen_case(n=32, t_end=1e-5, initial="none"))
    case = cfg.case_from_dict({**base, "solid": {**base["solid"], "shape": "mesh", "mesh_file": str(path)}})
    with caplog.at_level(logging.WARNING, logger="fsi"):
        with Run(case, tmp_path / "o"):
            pass
    assert "may miss a mesh of your own" in caplog.text, caplog.text


def test_a_material_past_its_domain_mid_run_is_not_blamed_on_the_time_step(tmp_path):
    """A psi whose energy is NaN past C22 = 1.002 (its stress finite there, as Gent's past its
    limit) in a solid released from 10% compression along x2: the overshoot gets there mid-run. The run
    stops there, naming the step, the time and psi, with no smaller time.dt offered (the
    motion, not the step, went there); the steps before it are kept."""
    import ufl

    from fsi.errors import MaterialDomainError

    def edgy(F, delta=0.002):  # a log of -1 past C22 = 1 + delta: no stress of its own (a Gent-like
        J, C = ufl.det(F), F.T * F  # log near its limit made Newton diverge there on dolfinx 0.9)
        past = ufl.conditional(ufl.lt(C[1, 1], 1 + delta), 1.0, -1.0)
        return 1e6 / 2 * (ufl.tr(C) * J ** (-2 / 3) - 3) + 5e6 / 2 * (J - 1) ** 2 + 1e-3 * ufl.ln(past)

    with pytest.raises(MaterialDomainError) as caught:
        run_case(collagen_case(n=32, t_end=3e-4, initial="ellipse"), tmp_path / "o", material=edgy)
    said = str(caught.value)
    step = int(said.split("step ", 1)[1].split(",", 1)[0])
    assert said.startswith(f"I: step {step}, t = ") and "material 'edgy': psi is not finite" in said, said
    assert "give psi a wider domain" in said and "time.dt" not in said, said
    assert 1 < step and len(read_series(tmp_path / "o" / "series.csv")["t"]) == step  # rows 0 .. step - 1


def test_a_resume_refuses_a_mesh_file_changed_under_it(tmp_path):
    """The case records the mesh file's path alone: the same path holding another mesh (here
    the square moved by 0.01 cm, the same nodes; then a smaller one) resumed silently (a
    walkthrough's scaled mesh: E/E0 jumped to 22.8). Refused, naming solid.mesh_file; the same
    mesh resumes."""
    from fsi.errors import FsiError

    def square(half, c=0.5):
        corners = [(c - half, c - half), (c + half, c - half), (c + half, c + half), (c - half, c + half)]
        return ("".join(f"Point({i + 1}) = {{{x!r}, {y!r}, 0, 1}};\n" for i, (x, y) in enumerate(corners))
                + "".join(f"Line({i + 1}) = {{{i + 1}, {(i + 1) % 4 + 1}}};\n" for i in range(4))
                + "Curve Loop(1) = {1, 2, 3, 4};\nPlane Surface(1) = {1};\n")

    path = tmp_path / "sq.geo"
    path.write_text(square(0.15))
    base = cfg.case_to_dict(collagen_case(n=32, t_end=3e-5, initial="uniform"))
    solid = {**base["solid"], "shape": "mesh", "mesh_file": str(path)}
    case = cfg.case_from_dict({**base, "solid": solid, "time": {**base["time"], "max_steps": 2}})
    run_case(case, tmp_path / "o")
    go_on = dataclasses.replace(case, time=dataclasses.replace(case.time, max_steps=0))
    for (half, c), said in (((0.15, 0.51), r"its 80 markers moved by up to 0\.01 cm"),
                            ((0.1, 0.5), r"80 markers then, \d+ now")):
        path.write_text(square(half, c))
        with pytest.raises(FsiError, match=rf"^--resume {tmp_path / 'o'}: the checkpoint was written with another "
                                           rf"solid's mesh \({said}\); resume with the mesh it was run with "
                                           rf"\(solid.mesh_file = '{path}'\)"):
            run_case(go_on, tmp_path / "o", resume=True)
    path.write_text(square(0.15))
    assert run_case(go_on, tmp_path / "o", resume=True)["steps"] > 2


def test_the_series_ends_with_the_last_step_whatever_its_cadence(tmp_path):
    """output.series_every = 3 over a run of a step count it does not divide: the series ended
    at the last multiple of 3, and the summary's end (E/E0, drift) was that row's. The last
    step is a row, the same as every = 1 writes, and the summary's end is it."""
    every1 = collagen_case(n=32, t_end=3e-5)
    run_case(every1, tmp_path / "1")
    full = read_series(tmp_path / "1" / "series.csv")
    steps = int(full["step"][-1])
    assert steps % 3 != 0
    every3 = dataclasses.replace(every1, output=dataclasses.replace(every1.output, series_every=3))
    summary = run_case(every3, tmp_path / "3")
    s = read_series(tmp_path / "3" / "series.csv")
    assert list(s["step"]) == [*range(0, steps, 3), steps]
    for k in s:
        assert np.array_equal(s[k], full[k][s["step"].astype(int)], equal_nan=True), k
    assert summary["ratio_end"] == full["energy_ratio"][-1] and summary["area_drift_end"] == full["area_drift"][-1]


def test_e_over_e0_at_028ms_needs_rows_that_resolve_it(tmp_path):
    """The summary's E/E0 at 0.28 ms interpolates between the rows around it only when they lie
    within 0.028 ms of each other: a membrane's first row after t = 0 at ~1 ms gave the t = 0
    row's 1.0000 as 'E/E0 0.28ms'. Now '-', and the table says why."""
    from fsi.runner import ratio_at
    from fsi.studies.batch import summary_table

    t = np.array([0.0, 0.1e-3, 0.27e-3, 0.29e-3, 0.5e-3])
    r = np.array([1.0, 0.9, 0.8, 0.6, 0.5])
    assert ratio_at(0.28e-3, t, r) == pytest.approx(0.7, rel=1e-12)
    assert ratio_at(0.29e-3, t, r) == 0.6  # at a row, whatever the gap before it
    assert math.isnan(ratio_at(0.28e-3, t[[0, 1, 4]], r[[0, 1, 4]]))  # 0.1 .. 0.5 ms: too far apart
    assert math.isnan(ratio_at(0.6e-3, t, r))  # past the end
    summary = run_case(membrane_case(t_end=0.01), tmp_path)
    assert summary["dt"] > 1e-3 and math.isnan(summary["ratio_028ms"])
    assert "E/E0 0.28ms -: the run ends before 0.28 ms, or its rows are more than 0.028 ms apart there" in (
        summary_table([summary]))


def test_a_mesh_files_boundary_is_checked_for_what_the_run_would_not_see(tmp_path, caplog):
    """Two things a mesh file's boundary shows at set-up: nodes that coincide (two rectangles
    sharing an edge, not fragmented: two bodies in contact, not one solid), and the seed's
    state on a boundary that is not the disk of solid.centre and solid.radius (on an L its
    bands fold the boundary back, inverting cells: its set-up then fails, the warning said
    first). Both warned about; the conforming mesh and the disk not."""
    import logging

    from fsi.errors import SolidSolveError
    from fsi.runner import Run

    occ = 'SetFactory("OpenCASCADE");\n'
    halves = occ + "Rectangle(1) = {0.3, 0.4, 0, 0.2, 0.2};\nRectangle(2) = {0.5, 0.4, 0, 0.2, 0.2};\n"
    meshes = {"split": (halves, "uniform"), "joined": (halves + "BooleanFragments{Surface{1, 2}; Delete;}{}\n", "uniform"),
              "ell": (occ + "Rectangle(1) = {0.3, 0.3, 0, 0.4, 0.15};\nRectangle(2) = {0.3, 0.3, 0, 0.15, 0.4};\n"
                            "BooleanUnion{Surface{1}; Delete;}{Surface{2}; Delete;}\n", "seed"),
              "disk": (occ + "Disk(1) = {0.5, 0.5, 0, 0.2};\n", "seed")}
    base = cfg.case_to_dict(collagen_case(n=32, t_end=3e-5))
    told = {}
    for name, (text, initial) in meshes.items():
        (tmp_path / f"{name}.geo").write_text(text)
        case = cfg.case_from_dict({**base, "solid": {**base["solid"], "shape": "mesh", "initial": initial,
                                                     "mesh_file": str(tmp_path / f"{name}.geo")}})
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="fsi"):
            try:
                with Run(case, tmp_path / name):
                    pass
            except SolidSolveError as e:  # the L folded by the seed's bands: the warning came first
                assert name == "ell" and "step 0, t = 0: the initial deformation" in str(e), e
        told[name] = [r.message for r in caplog.records if "coincide" in r.message or "pre-deformation" in r.message]
    assert told["joined"] == told["disk"] == []
    assert len(told["split"]) == 1 and re.match(r"I: \d+ pairs of the mesh file's boundary nodes coincide: it is not "
                                                r"conforming there", told["split"][0]), told
    assert len(told["ell"]) == 1 and told["ell"][0].startswith(
        'I: solid.initial = "seed" is the seed\'s pre-deformation of the disk of solid.centre = [0.5, 0.5] and '
        "solid.radius = 0.2"), told


def test_snapshot_times_in_one_step_are_told(tmp_path, caplog):
    """Snapshot times that the same step takes (the first whose midpoint reaches them) give one
    snapshot: said at set-up, and exactly those: the snapshots written are one per step named."""
    import logging

    case = collagen_case(n=32, t_end=3e-5)
    dt = run_case(case, tmp_path / "dt")["dt"]
    times = [0.0, 0.6 * dt, 1.4 * dt, 2.0 * dt, 2.2 * dt, 4.2 * dt, 3e-5]  # steps 0, 2, 2, 3, 3, 5, the last
    shots = dataclasses.replace(case, output=dataclasses.replace(case.output, snapshot_times=times))
    with caplog.at_level(logging.WARNING, logger="fsi"):
        run_case(shots, tmp_path / "o")
    told = [r.message for r in caplog.records if "fall in one step" in r.message]
    assert told == [f"I: output.snapshot_times {times[1:3]} and {times[3:5]} fall in one step each (time.dt = "
                    f"{dt:.3e} s): one snapshot each"], told
    assert len(list((tmp_path / "o").glob("snapshot_*.npz"))) == 5


def test_a_mesh_files_coarse_boundary_is_told(tmp_path, caplog):
    """A hexagon of six nodes, 0.2 cm (6.4 h) apart, runs with bridge points between them, but
    its boundary moves only as those nodes do: warned, naming the gap; the same hexagon meshed
    at h/2 is not."""
    import logging

    import gmsh

    from fsi.runner import Run

    corners = [(0.5 + 0.2 * math.cos(k * math.pi / 3), 0.5 + 0.2 * math.sin(k * math.pi / 3)) for k in range(6)]
    base = cfg.case_to_dict(collagen_case(n=32, t_end=3e-5, initial="uniform"))
    for name, size in (("coarse", 1.0), ("fine", 1 / 64)):
        geo = tmp_path / f"{name}.msh"
        gmsh.initialize()
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            pts = [gmsh.model.geo.addPoint(x, y, 0, size) for x, y in corners]
            lines = [gmsh.model.geo.addLine(pts[k], pts[(k + 1) % 6]) for k in range(6)]
            gmsh.model.geo.addPlaneSurface([gmsh.model.geo.addCurveLoop(lines)])
            gmsh.model.geo.synchronize()
            gmsh.model.mesh.generate(2)
            gmsh.write(str(geo))
        finally:
            gmsh.finalize()
        case = cfg.case_from_dict({**base, "solid": {**base["solid"], "shape": "mesh", "mesh_file": str(geo)}})
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="fsi"):
            with Run(case, tmp_path / name):
                pass
        told = [r.message for r in caplog.records if "boundary nodes lie up to" in r.message]
        if name == "fine":
            assert told == [], told
        else:
            assert len(told) == 1 and told[0].startswith("I: the mesh file's boundary nodes lie up to 6.4 h apart"), told


def test_a_cylinder_thin_along_its_axis_is_warned_about(caplog):
    """A cylinder shorter than the kernel's width (a disk along x3) ran without a word, while a
    thin one across its axis was warned about: both are."""
    import logging

    from fsi.runner import _warn_odd_choices

    for length, told in ((0.01, True), (0.5, False)):
        case = cfg.case_from_dict(cfg.apply_overrides(cfg.TEMPLATES["cylinder"], ["fluid.n=16", f"solid.length={length}"]))
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="fsi"):
            _warn_odd_choices(case)
        said = [r.message for r in caplog.records if "kernel's width" in r.message]
        assert said == ([f"cylinder: the solid's length solid.length = 0.01 cm is below the kernel's width (4 h = 0.25 "
                         f"cm): the fluid sees it smeared over the kernel; refine fluid.n"] if told else []), said

"""Case files: defaults valid, round trip, unknown keys and bad values refused by name."""

import dataclasses
import math
import os
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fsi import config as cfg
from fsi.errors import ConfigError
from fsi.studies import collagen


def test_default_case_round_trips(tmp_path):
    case = cfg.Case()
    p = tmp_path / "c.toml"
    p.write_text(cfg.dumps(case))
    assert cfg.load_case(p) == case


def test_collagen_cases_in_cgs():
    cases = collagen.cases()
    assert [c.name for c in cases] == ["I", "II", "III", "IV", "V"]
    v = cases[4]
    assert v.solid.E == pytest.approx(4.762e7) and v.fluid.viscosity == pytest.approx(0.9722e-2)
    assert v.fluid.density == 1.0349 and v.solid.nu == 0.27 and v.solid.radius == 0.2


@pytest.mark.parametrize("data, key", [
    ({"fluid": {"nn": 64}}, "fluid.nn"),
    ({"fluid": {"n": 63}}, "fluid.n"),
    ({"fluid": {"viscosity": -1}}, "fluid.viscosity"),
    ({"fluid": {"density": 0}}, "fluid.density"),
    ({"solid": {"E": -2.0e7}}, "solid.E"),
    ({"solid": {"nu": 0.5}}, "solid.nu"),
    ({"solid": {"centre": [0.15, 0.5]}}, "solid.centre"),
    ({"solid": {"spacing": 1.5}}, "solid.spacing"),
    ({"solid": {"material": "rubber"}}, "solid.material"),
    ({"ib": {"kernel": "peskin5"}}, "ib.kernel"),
    ({"ib": {"sample_spacing": 1e-9}}, "ib.sample_spacing"),  # 24 GB of bridge points, then the OOM killer
    ({"solid": {"params": {"\u03bc": 1.0}}}, "solid.params"),  # not a TOML bare key: the record would not load
    ({"solid": {"params": {"k1": 1.0}}}, "solid.params"),  # neo-hookean takes E and nu alone
    ({"solid": {"material": "holzapfel-gasser-ogden", "params": {"k1": 1.0, "k2": 1.0}}}, "solid.params"),  # no fibres
    ({"solid": {"material": "holzapfel-gasser-ogden", "params": {"fibres": [[1, True]]}}}, "solid.params.fibres"),
    ({"solid": {"material": "mooney-rivlin", "params": {"c10": 1.0}}}, "solid.params"),  # c10 and E: one or the other
    ({"solid": {"kind": "membrane", "material": "holzapfel-gasser-ogden",  # a membrane has no material
                "params": {"k1": 1.0, "k2": 1.0, "fibres": [[1, 0]]}}}, "solid.params"),
    ({"time": {"dt": -1e-6}}, "time.dt"),
    ({"time": {"dt": "fast"}}, "time.dt"),
    ({"time": {"t_end": float("nan")}}, "time.t_end"),
    ({"output": {"fields": "yes"}}, "output.fields"),
    ({"solids": {}}, "solids"),
])
def test_bad_values_name_the_key(data, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        cfg.case_from_dict(data)


def test_unknown_key_suggests_the_closest():
    with pytest.raises(ConfigError, match="did you mean 'viscosity'"):
        cfg.case_from_dict({"fluid": {"viscosty": 0.01}})


def test_malformed_toml_reports_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[fluid]\nn = 64\ndensity = = 1\n")
    with pytest.raises(ConfigError, match="line 3"):
        cfg.load_case(p)


def test_numbers_are_written_as_toml_whatever_their_type():
    """A summary's numbers may be numpy scalars (a fitted period): written as TOML numbers on
    numpy 1 and 2 alike (numpy 2's repr is 'np.float64(0.5)'); the period is a Python float."""
    import tomllib

    import numpy as np

    from fsi.io import oscillation_period

    values = {"a": np.float64(0.25), "b": np.float64("nan"), "c": 3, "d": 1e-300, "e": True}
    back = tomllib.loads("".join(f"{k} = {cfg._toml_value(v)}\n" for k, v in values.items()))
    assert back["a"] == 0.25 and math.isnan(back["b"]) and (back["c"], back["d"], back["e"]) == (3, 1e-300, True)
    t = np.linspace(0, 10, 400)
    period = oscillation_period(t, np.exp(-0.1 * t) * np.cos(2 * np.pi * t / 2.5))
    assert type(period) is float and abs(period - 2.5) < 1e-3


def test_overrides_are_toml_values(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(cfg.dumps(cfg.Case()))
    case = cfg.load_case(p, ["fluid.n=64", "time.dt=2e-6", "ib.kernel=bao6", "solid.centre=[0.4, 0.6]"])
    assert (case.fluid.n, case.time.dt, case.ib.kernel, case.solid.centre) == (64, 2e-6, "bao6", (0.4, 0.6))
    with pytest.raises(ConfigError, match="fluid.n"):
        cfg.load_case(p, ["fluid.n=65"])
    # Spaces around the parts; a bare word is a string; a broken array, table or string says so.
    case = cfg.load_case(p, [" fluid . n = 32 ", "solid.material=mooney-rivlin", "solid.mesh_file="])
    assert (case.fluid.n, case.solid.material, case.solid.mesh_file) == (32, "mooney-rivlin", "")
    for text in ("solid.centre=[0.5, 0.5", 'name="open', "solid.centre={x = 1"):
        with pytest.raises(ConfigError, match=rf"^--set {re.escape(repr(text))}: .* is not a TOML value \("):
            cfg.load_case(p, [text])
    # A case file whose section is not a table: said as the case's, not --set's.
    p.write_text("fluid = 3\n")
    with pytest.raises(ConfigError, match=r"the case's 'fluid' is not a table of keys, got 3"):
        cfg.load_case(p, ["fluid.n=32"])


# Property-based: random sections with random (mostly valid) values either load or name a key.
VALUES = st.one_of(st.integers(-5, 300), st.floats(allow_nan=True, allow_infinity=True),
                   st.text(max_size=8), st.booleans(), st.lists(st.floats(0, 1), max_size=3))


@settings(max_examples=200, deadline=None)
@given(section=st.sampled_from(sorted(cfg.SECTIONS)), key=st.sampled_from(
    sorted({f for cls in cfg.SECTIONS.values() for f in cls.__dataclass_fields__} | {"bogus"})), value=VALUES)
def test_random_case_loads_or_names_key(section, key, value):
    try:
        case = cfg.case_from_dict({section: {key: value}})
    except ConfigError as e:
        # The key itself, or a geometry check it broke (e.g. fluid.dim = 3 with a 2D centre).
        named = [f"{section}.{key}", "solid.centre", "solid.shape", "fluid.dim"]
        assert any(k in str(e) for k in named), str(e)
    else:
        got = getattr(getattr(case, section), key)
        if isinstance(value, float) and not isinstance(got, str):
            assert math.isfinite(value) and got == value


def test_a_solid_outside_the_box_names_what_decides_it():
    """A solid that fits at no centre names its size, fluid.n (the margin is in cells) and
    fluid.length, not the centre; one that would fit elsewhere names the centre's interval."""
    for data in ({"solid": {"radius": 0.7}}, {"fluid": {"n": 8}}, {"fluid": {"length": 0.4}}):
        with pytest.raises(ConfigError) as e:
            cfg.case_from_dict(data)
        said = str(e.value)
        assert said.startswith("solid.radius = ") and "fluid.n = " in said and "fluid.length = " in said, said
        assert "the solid does not fit in the box" in said and "it fits at no solid.centre" in said, said
    with pytest.raises(ConfigError) as e:
        cfg.case_from_dict({"fluid": {"n": 8}, "solid": {"kind": "membrane", "semi_axes": [0.2, 0.1]}})
    assert str(e.value).startswith("solid.semi_axes = (0.2, 0.1), fluid.n = 8"), str(e.value)
    with pytest.raises(ConfigError, match=r"solid\.centre = \(0\.15, 0\.5\) is invalid: each coordinate must be in "
                                          r"\[0\.223438, 0\.776563\] cm: the solid \(0\.2 cm from its centre"):
        cfg.case_from_dict({"solid": {"centre": [0.15, 0.5]}})
    # At the interval's ends it fits.
    margin = cfg.kernel_margin(cfg.Case())
    cfg.case_from_dict({"solid": {"centre": [0.2 + margin, 0.8 - margin]}})


def test_staggered_only_kernel_refused_on_collocated_grid():
    with pytest.raises(ConfigError, match="ib.kernel"):
        cfg.case_from_dict({"ib": {"kernel": "cbs43"}})


def test_config_materials_are_the_solids():
    from fsi.solid.materials import MATERIALS

    assert set(cfg.MATERIALS) <= set(MATERIALS)
    import inspect

    for name, (required, optional) in cfg.MATERIALS.items():  # solid.params: keywords of its __init__
        sig = inspect.signature(MATERIALS[name]).parameters
        assert all(sig[k].default is inspect.Parameter.empty for k in required)
        assert all(sig[k].default is not inspect.Parameter.empty for k in optional)


def test_a_builtins_params_round_trip():
    """holzapfel-gasser-ogden's solid.params (a list of fibre directions, a flag) are written to
    a record and read back equal; a missing one is named with what the material takes."""
    params = {"k1": 5e6, "k2": 3, "fibres": [[1, 1], [1, -1]], "tension_only": False}
    case = cfg.case_from_dict({"solid": {"material": "holzapfel-gasser-ogden", "params": params}})
    assert case.solid.params == {"k1": 5e6, "k2": 3.0, "fibres": [[1.0, 1.0], [1.0, -1.0]], "tension_only": False}
    text = cfg.dumps(case)
    assert "params = {k1 = 5000000.0, k2 = 3.0, fibres = [[1.0, 1.0], [1.0, -1.0]], tension_only = false}" in text
    assert cfg.case_from_dict(cfg.tomllib.loads(text)) == case
    with pytest.raises(ConfigError, match=r"^solid.params = \{'k2': 3.0\} is invalid: 'holzapfel-gasser-ogden' needs "
                                          r"k1, fibres there \(it takes k1, k2, fibres, dispersion, tension_only, isochoric\); "
                                          r"e\.g\. params = \{k1 = "):
        cfg.case_from_dict({"solid": {"material": "holzapfel-gasser-ogden", "params": {"k2": 3}}})
    # An optional one given at its default is the same case as one without it (a resume with it
    # was refused as another case).
    bare = {"material": "holzapfel-gasser-ogden", "params": {"k1": 5e6, "k2": 3, "fibres": [[1, 0]]}}
    explicit = {"material": "holzapfel-gasser-ogden",
                "params": bare["params"] | {"tension_only": True, "dispersion": 0}}
    assert cfg.case_from_dict({"solid": explicit}) == cfg.case_from_dict({"solid": bare})
    assert cfg.case_from_dict({"solid": {"material": "mooney-rivlin", "params": {"c01_fraction": 0.25}}}).solid.params == {}
    # The example it gives, as a --set spells it, is a valid case.
    example = cfg.PARAMS_EXAMPLE["holzapfel-gasser-ogden"]
    case = cfg.case_from_dict(cfg.apply_overrides({}, ["solid.material=holzapfel-gasser-ogden",
                                                       f"solid.params={example}"]))
    assert set(case.solid.params) == {"k1", "k2", "fibres"}
    with pytest.raises(ConfigError, match=r"\(besides solid.E and solid.nu\), not kappa$"):
        cfg.case_from_dict({"solid": {"material": "holzapfel-gasser-ogden", "params": params | {"kappa": 1}}})
    fibers = {k: v for k, v in params.items() if k != "fibres"} | {"fibers": [[1, 0]]}  # a misspelling: named
    with pytest.raises(ConfigError, match=r"\(besides solid.E and solid.nu\), not fibers; did you mean 'fibres'\?$"):
        cfg.case_from_dict({"solid": {"material": "holzapfel-gasser-ogden", "params": fibers}})
    with pytest.raises(ConfigError, match=r"is invalid: E and nu are solid.E and solid.nu"):
        cfg.case_from_dict({"solid": {"material": "holzapfel-gasser-ogden", "params": params | {"E": 1}}})
    with pytest.raises(ConfigError, match=r"solid.material = 'mooney-rivlin': material parameter c01_fraction = 1.5"):
        cfg.case_from_dict({"solid": {"material": "mooney-rivlin", "params": {"c01_fraction": 1.5}}})


def test_a_users_own_params_are_checked_as_the_builtins(tmp_path):
    """solid.params for a material of one's own: nu (or E) among them is refused as for a
    built-in (solid.nu sets the auto dt too), and a list mixing numbers and lists is named."""
    (tmp_path / "m.py").write_text("from fsi.solid import NeoHookean\n\nclass M(NeoHookean):\n    pass\n\n\n"
                                   "def psi(F, a=None):\n    pass\n")
    with pytest.raises(ConfigError, match="E and nu are solid.E and solid.nu"):
        cfg.case_from_dict({"solid": {"material": f"{tmp_path}/m.py:M", "params": {"nu": 0.4}}})
    with pytest.raises(ConfigError, match=r"solid\.params\.a = "):
        cfg.case_from_dict({"solid": {"material": f"{tmp_path}/m.py:psi", "params": {"a": [[1.0, 0.0], 0.5]}}})


def test_a_users_files_are_checked(tmp_path):
    """solid.material and solid.initial take 'file.py:name' for a user's own; the file must exist,
    the name be an identifier; anything else names the built-ins."""
    (tmp_path / "mine.py").write_text("")
    assert cfg.case_from_dict({"solid": {"material": f"{tmp_path}/mine.py:gent"}}).solid.material.endswith(":gent")
    with pytest.raises(ConfigError, match=r"^solid.material = '.*nothere.py:gent' is invalid: an existing .py file"):
        cfg.case_from_dict({"solid": {"material": f"{tmp_path}/nothere.py:gent"}})
    for bad in (f"{tmp_path}/mine.py:", f"{tmp_path}/mine.py:1x", f"{tmp_path}/mine.txt:gent", "gent"):
        with pytest.raises(ConfigError, match=r"is invalid: one of \('neo-hookean'.*or your own as 'file.py:name'"):
            cfg.case_from_dict({"solid": {"material": bad}})
        with pytest.raises(ConfigError, match=r"^solid.initial = .* is invalid: one of \('seed'.*or your own as "
                                              r"'file.py:name' \(a function u\(X\) there\)"):
            cfg.case_from_dict({"solid": {"initial": bad}})
    assert cfg.case_from_dict({"solid": {"initial": f"{tmp_path}/mine.py:u"}}).solid.initial.endswith(":u")
    for key in ("initial", "material"):  # a membrane has neither
        with pytest.raises(ConfigError, match=rf"^solid.{key} = .* is invalid: your own is for an FE solid"):
            cfg.case_from_dict({"solid": {"kind": "membrane", key: f"{tmp_path}/mine.py:u"}})
    with pytest.raises(ConfigError, match=r"^solid.initial = '.*nothere.py:u' is invalid: an existing .py file"):
        cfg.case_from_dict({"solid": {"initial": f"{tmp_path}/nothere.py:u"}})


def test_names_and_mesh_files_are_checked_and_strings_round_trip(tmp_path):
    """A case's name names a folder (no '/', printable); a mesh file must exist; any string
    dumps to TOML that loads back equal."""
    for bad in ("a/b", "..", "run\n2", ""):
        with pytest.raises(ConfigError, match="^name = "):
            cfg.case_from_dict({"name": bad})
    with pytest.raises(ConfigError, match=r"^solid\.mesh_file = 'nowhere\.msh' is invalid: an existing file"):
        cfg.case_from_dict({"solid": {"shape": "mesh", "mesh_file": "nowhere.msh"}})
    odd = tmp_path / 'mesh "q"\\x\t.msh'
    odd.write_text("")
    case = cfg.case_from_dict({"name": 'a "quoted" \\ name', "solid": {"shape": "mesh", "mesh_file": str(odd)}})
    (tmp_path / "c.toml").write_text(cfg.dumps(case))
    assert cfg.load_case(tmp_path / "c.toml") == case


def test_a_blank_name_is_refused():
    with pytest.raises(ConfigError, match="name"):
        cfg.case_from_dict({"name": "   "})


def test_the_python_api_refuses_wrong_types_by_name(tmp_path):
    """Wrong types at the Python API are one ConfigError naming the argument, not an
    AttributeError deep inside; load_case(5) no longer reads and closes file descriptor 5 (MPI's,
    in one run: its event loop then logged millions of lines)."""
    import os

    from fsi.runner import run_case

    with pytest.raises(ConfigError, match=r"^Case\(fluid=\{'n': 32\}\): an fsi.config.FluidConfig is required, got dict"):
        cfg.Case(fluid={"n": 32})
    with pytest.raises(ConfigError, match=r"^Case\(time=None\): an fsi.config.TimeConfig is required"):
        cfg.Case(time=None)
    with open(tmp_path / "held", "w") as f:
        fd = f.fileno()
        with pytest.raises(ConfigError, match=rf"^case file: a path is required, got {fd} \(int\)$"):
            cfg.load_case(fd)
        os.fstat(fd)  # still open
    with pytest.raises(ConfigError, match=r"^case: an fsi.config.Case is required .*got str$"):
        run_case("x.toml", tmp_path / "o")
    with pytest.raises(ConfigError, match=r"^outdir: a folder path is required, got None$"):
        run_case(cfg.Case(), None)
    assert not (tmp_path / "o").exists()


def test_a_studys_bad_case_names_its_file_and_vary_values(tmp_path):
    """In a study of several files and --vary values, a bad value is said with the file and the
    --vary values it came from (the message was the key's alone); a bad auto dt names the
    values it is made of."""
    from fsi.runner import time_step
    from fsi.studies import sweep

    good, bad = tmp_path / "a.toml", tmp_path / "b.toml"
    good.write_text(cfg.dumps(cfg.Case()))
    bad.write_text(cfg.dumps(cfg.Case()).replace("viscosity = 0.01", "viscosity = nan"))
    assert "viscosity = nan" in bad.read_text()
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(bad))}: fluid.viscosity = nan is invalid"):
        sweep.cases([good, bad])
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(good))} \(--vary solid.E=abc\): solid.E = 'abc' is invalid"):
        sweep.cases([good], vary=["solid.E=1e7,abc"])
    tiny = cfg.case_from_dict({"solid": {"E": 1e-300}, "time": {"max_steps": 1}})
    with pytest.raises(ConfigError, match=r"from solid.E = 1e-300, fluid.density = 1 and fluid.n = 128\) = "):
        time_step(tiny)


def test_a_checkpoint_of_an_older_fsi_without_a_newer_key_resumes(tmp_path):
    """A key an older fsi's checkpoint does not have (solid.params came later) is no change where
    the case has its default; a value of it is."""
    from fsi.runner import _physics, physics_changes

    case = cfg.case_from_dict({"fluid": {"n": 32}})
    now = _physics(case)
    older = "\n".join(ln for ln in now.splitlines() if not ln.startswith("solid.params"))
    assert older != now and physics_changes(older, now) == ""
    assert physics_changes(now.replace("fluid.n = 32", "fluid.n = 64"), now) == "fluid.n: 64 then, 32 now"
    # An older fsi's relative solid.mesh_file (from the folder it ran in, this one) is the record's absolute one.
    (tmp_path / "disk.geo").write_text("")
    meshed = _physics(dataclasses.replace(case, solid=dataclasses.replace(case.solid, shape="mesh",
                                                                           mesh_file=str(tmp_path / "disk.geo"))))
    relative = meshed.replace(f'"{tmp_path / "disk.geo"}"', f'"{os.path.relpath(tmp_path / "disk.geo")}"')
    assert relative != meshed and physics_changes(relative, meshed) == ""
    (tmp_path / "m.py").write_text("def psi(F, Jm=1.0):\n    pass\n")
    mine = _physics(dataclasses.replace(case, solid=dataclasses.replace(case.solid, material=f"{tmp_path}/m.py:psi",
                                                                         params={"Jm": 5.0})))
    assert physics_changes(older, mine) == 'solid.material: "neo-hookean" then, "file.py:psi" now, ' \
                                           "solid.params: none then, {Jm = 5.0} now"
    # An older fsi recorded a built-in's optional params at their defaults, which a case now drops.
    hgo = {"material": "holzapfel-gasser-ogden", "params": {"k1": 1e6, "k2": 1.0, "fibres": [1.0, 0.0]}}
    now = _physics(cfg.case_from_dict({"fluid": {"n": 32}, "solid": hgo}))
    kept = now.replace("fibres = [1.0, 0.0]}", "fibres = [1.0, 0.0], tension_only = true, dispersion = 0.0}")
    assert kept != now and physics_changes(kept, now) == ""
    other = kept.replace("tension_only = true", "tension_only = false")
    assert physics_changes(other, now).startswith("solid.params: {k1 = 1000000.0, k2 = 1.0, fibres = [1.0, 0.0], "
                                                  "tension_only = false} then")


def test_a_sections_unknown_keyword_from_python_is_named():
    """FluidConfig(nn=32) is refused as the case file's fluid.nn is, with the closest key."""
    with pytest.raises(ConfigError, match=r"^unknown key 'fluid\.nn'; did you mean 'n'\?$"):
        cfg.FluidConfig(nn=32)
    with pytest.raises(ConfigError, match=r"^unknown key 'solid\.radus'; did you mean 'radius'\?$"):
        cfg.SolidConfig(radus=0.1)
    assert dataclasses.replace(cfg.FluidConfig(n=32), n=64).n == 64


def test_a_solid_that_just_fits_the_box_is_taken():
    """A disk whose radius is the box's half less the kernel's margin fits at the centre."""
    margin = cfg.kernel_margin(cfg.Case())
    assert cfg.case_from_dict({"solid": {"radius": 0.5 - margin}}).solid.radius == 0.5 - margin


def test_a_cylinder_has_its_own_length_which_must_fit(tmp_path):
    """The cylinder was always 1 cm long along x3, whatever the box: in the default box its end
    faces met across the periodic boundary, in a smaller one it overlapped its own image, and no
    check saw it. solid.length sets it (along x3, centred), checked against the box per axis;
    it and solid.interior_spacing (the disk's grading) are refused for other shapes."""
    from fsi.runner import build_structure

    small = {"fluid": {"dim": 3, "length": 0.5, "n": 16}, "solid": {"shape": "cylinder", "centre": [0.25] * 3,
                                                                  "radius": 0.05}}
    with pytest.raises(ConfigError, match=r"^solid\.length = 0\.5, fluid\.n = 16, fluid\.length = 0\.5: the solid does "
                                          r"not fit in the box: the solid \(0\.25 cm from its centre: solid\.length / 2\)"):
        cfg.case_from_dict(small)
    with pytest.raises(ConfigError, match=r"^solid\.centre = \(0\.5, 0\.5, 0\.2\) is invalid: each coordinate must be in "
                                          r"\[0\.123438, 0\.876563\], \[0\.123438, 0\.876563\], \[0\.273438, 0\.726562\] "
                                          r"cm for x1, x2, x3 in turn"):
        cfg.case_from_dict({"fluid": {"dim": 3}, "solid": {"shape": "cylinder", "centre": [0.5, 0.5, 0.2],
                                                           "radius": 0.1}})
    off = cfg.case_from_dict({"fluid": {"dim": 3}, "solid": {"shape": "cylinder", "centre": [0.2, 0.5, 0.5],
                                                             "radius": 0.1}})  # off-centre across the axis: fits
    assert off.solid.length == 0.5
    for key, value, said in (("length", 0.3, "the cylinder's length (along x3): solid.shape = \"cylinder\" only"),
                             ("interior_spacing", 2.0, "the disk's graded interior: solid.shape = \"disk\" only")):
        with pytest.raises(ConfigError, match=f"^solid\\.{key} = {value} is invalid: {re.escape(said)}"):
            cfg.case_from_dict({"fluid": {"dim": 3}, "solid": {"shape": "ball", "centre": [0.5] * 3, key: value}})
    short = cfg.case_from_dict({"fluid": {"dim": 3, "n": 16}, "solid": {"shape": "cylinder", "centre": [0.5] * 3,
                                                                         "radius": 0.15, "length": 0.3,
                                                                         "spacing": 1.0, "initial": "none"}})
    structure, X = build_structure(short)
    lo, hi = X.min(axis=0), X.max(axis=0)
    assert np.allclose(lo, [0.35, 0.35, 0.35], atol=1e-12) and np.allclose(hi, [0.65, 0.65, 0.65], atol=1e-12)


def test_the_membranes_keys_are_refused_for_an_fe_solid():
    """solid.semi_axes (or solid.stiffness) on an FE ball ran and was ignored: a user meaning an
    ellipsoid got a sphere. They are the spring membrane's, and said so."""
    for key, value in (("semi_axes", [0.25, 0.15]), ("stiffness", 2.0)):
        with pytest.raises(ConfigError, match=rf"^solid\.{key} = .* is invalid: the spring membrane's: solid\.kind = "
                                              r'"membrane" only \(an FE solid\'s shape is solid\.shape, solid\.radius '
                                              r"and solid\.length\)$"):
            cfg.case_from_dict({"fluid": {"dim": 3}, "solid": {"shape": "ball", "centre": [0.5] * 3, key: value}})
    assert cfg.case_from_dict({"solid": {"kind": "membrane", "semi_axes": [0.3, 0.2], "stiffness": 2.0}}).solid.stiffness == 2.0


def test_a_3d_case_refuses_2_vector_fibres():
    """The README's 2D fibres, [[1, 1], [1, -1]], in a 3D case would lie across a fibre
    segment's axis (padded into the x1-x2 plane): refused, naming the key; 3-vectors run, and
    2D cases keep their 2-vectors."""
    hgo = {"material": "holzapfel-gasser-ogden", "params": {"k1": 5e6, "k2": 10.0}}
    ball = {"shape": "ball", "centre": [0.5] * 3, **hgo}
    for fibres in ([[1, 1], [1, -1]], [0, 1]):
        ball["params"]["fibres"] = fibres
        with pytest.raises(ConfigError, match=r"^solid\.params = .* is invalid: the fibres of a 3D solid need 3 "
                                              r"components, e\.g\. fibres = \[\[0, 0, 1\]\] along x3"):
            cfg.case_from_dict({"fluid": {"dim": 3}, "solid": ball})
    ball["params"]["fibres"] = [[0, 0, 1]]
    assert cfg.case_from_dict({"fluid": {"dim": 3}, "solid": ball}).solid.params["fibres"] == [[0.0, 0.0, 1.0]]
    flat = {**hgo, "params": {**hgo["params"], "fibres": [[1, 1], [1, -1]]}}
    assert cfg.case_from_dict({"solid": flat}).solid.params["fibres"] == [[1.0, 1.0], [1.0, -1.0]]


def test_a_mesh_case_is_not_checked_against_the_disks_radius(tmp_path):
    """A mesh file's solid fits the box by its own extent (checked where it is read): a small
    disk near a corner was refused because solid.radius (the disk's, default 0.2) did not fit
    at its solid.centre. The centre a built-in state deforms about must lie in the box (with
    solid.initial = "none" nothing uses it); the file's extent is still checked."""
    from fsi.runner import build_structure

    geo = tmp_path / "small.geo"
    geo.write_text('SetFactory("OpenCASCADE");\nDisk(1) = {0.12, 0.12, 0, 0.05};\n')
    data = {"fluid": {"n": 64}, "solid": {"shape": "mesh", "mesh_file": str(geo), "centre": [0.12, 0.12],
                                          "initial": "uniform"}}
    case = cfg.case_from_dict(data)
    assert case.solid.radius == 0.2
    _, X0 = build_structure(case)
    assert np.max(np.linalg.norm(X0 - 0.12, axis=1)) == pytest.approx(0.9 * 0.05, rel=1e-3)  # compression 0.1
    with pytest.raises(ConfigError, match=r"^solid\.centre = \(1\.2, 0\.12\) is invalid: each coordinate must be in "
                                          r"the box \[0, 1\] cm \(the centre solid\.initial = 'uniform' deforms about\)"):
        cfg.case_from_dict({**data, "solid": {**data["solid"], "centre": [1.2, 0.12]}})
    small = {"n": 64, "length": 0.3}  # the default centre (0.5, 0.5) outside it: nothing uses it
    unused = cfg.case_from_dict({**data, "fluid": small, "solid": {**data["solid"], "initial": "none", "centre": [0.5, 0.5]}})
    assert unused.solid.centre == (0.5, 0.5)
    geo.write_text('SetFactory("OpenCASCADE");\nDisk(1) = {0.04, 0.12, 0, 0.05};\n')  # past the margin
    with pytest.raises(ConfigError, match=r"solid\.mesh_file = .*small\.geo"):
        build_structure(case)

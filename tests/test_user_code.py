"""A user's own file named in a case ("file.py:name"): each file its own module, with its own
helpers beside it; an interrupt stays an interrupt."""

import sys

import pytest

from fsi.user_code import load


def test_each_file_has_its_own_helper_modules_and_packages(tmp_path, monkeypatch):
    """Helpers beside two files share names (a module, a package with a submodule, a namespace
    package, which has a portion elsewhere on sys.path too): each file gets its own, and none is
    left in sys.modules; a library the file was first to import stays imported."""
    sys.modules.pop("colorsys", None)
    (tmp_path / "elsewhere" / "ns").mkdir(parents=True)  # as a folder of the cwd's would be
    monkeypatch.syspath_prepend(str(tmp_path / "elsewhere"))
    for k in (1, 2):
        d = tmp_path / f"p{k}"
        (d / "params").mkdir(parents=True)
        (d / "params" / "__init__.py").write_text(f"MU = {k}.0\n")
        (d / "params" / "sub.py").write_text(f"NU = {k}.5\n")
        (d / "ns").mkdir()
        (d / "ns" / "mod.py").write_text(f"KAPPA = {k}.25\n")
        (d / "helper.py").write_text(f"C = {k}\n")
        (d / "mat.py").write_text("import colorsys\nimport helper\nfrom params import MU\nfrom params.sub import NU\n"
                                  "from ns.mod import KAPPA\nvalue = (MU, NU, KAPPA, helper.C)\n")
    got = [load(f"{tmp_path}/p{k}/mat.py:value", "solid.material = 'x'") for k in (1, 2)]
    assert got == [(1.0, 1.5, 1.25, 1), (2.0, 2.5, 2.25, 2)]
    assert not {"params", "params.sub", "ns", "ns.mod", "helper"} & set(sys.modules)
    assert "colorsys" in sys.modules


def test_each_file_is_its_own_module(tmp_path):
    """A material and an initial state from two files: each object's module is its own file's
    (dataclasses, typing and pickling look objects up there)."""
    for name in ("a", "b"):
        (tmp_path / f"{name}.py").write_text(f"def f():\n    return {name!r}\n")
    fa, fb = (load(f"{tmp_path}/{name}.py:f", "solid.initial = 'x'") for name in ("a", "b"))
    assert (fa(), fb()) == ("a", "b") and fa.__module__ != fb.__module__
    assert sys.modules[fa.__module__].__file__ == str(tmp_path / "a.py")
    assert sys.modules[fb.__module__].__file__ == str(tmp_path / "b.py")


def test_an_interrupt_in_a_users_file_stays_an_interrupt(tmp_path):
    """Ctrl-C while the user's file runs stops fsi as an interrupt, not as 'the file failed'."""
    (tmp_path / "slow.py").write_text("raise KeyboardInterrupt\n")
    with pytest.raises(KeyboardInterrupt):
        load(f"{tmp_path}/slow.py:psi", "solid.material = 'slow.py:psi'")

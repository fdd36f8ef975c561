"""A user's own code named in a case file as ``"path/file.py:name"`` (solid.material, solid.initial)."""

from __future__ import annotations

from fsi.errors import ConfigError


def is_reference(text) -> bool:
    """Whether ``text`` has the form ``"path/file.py:name"``."""
    path, colon, name = str(text).rpartition(":")
    return bool(colon) and path.endswith(".py") and name.isidentifier()


def _beside(module, folder) -> bool:
    """Whether ``module`` is ``folder/name.py`` (or .pyc, .so) or the package ``folder/name/``."""
    import os

    paths = getattr(module, "__path__", None)
    if paths is not None:  # a package, regular or namespace: its folders (read while folder is on sys.path)
        return any(os.path.dirname(os.path.abspath(p)) == folder for p in paths)
    origin = getattr(module, "__file__", None)
    return bool(origin) and os.path.dirname(os.path.abspath(origin)) == folder


def load(reference: str, where: str):
    """The object ``name`` of the file in ``reference``, the file run as ``python file.py`` would
    (its folder first on sys.path while it runs, so it may import modules beside it; registered
    in sys.modules, as dataclasses need); ``where`` (e.g. "solid.material = '...'") starts every
    error, each one ConfigError line."""
    import hashlib
    import os
    import sys
    import types

    path, _, name = str(reference).rpartition(":")
    full = os.path.abspath(path)
    # A module name per file (a material and an initial state may share a file, or a name); the
    # file is run afresh each time, so an edited file is what a new run gets.
    key = "fsi_user_" + hashlib.sha256(full.encode()).hexdigest()[:16]
    folder = os.path.dirname(full)
    path_before, modules_before = list(sys.path), set(sys.modules)
    sys.path.insert(0, folder)
    try:
        # Compiled from the source each time, not through a __pycache__ (none left in the user's
        # folder, and none stale: an edit within the same second and size would not be seen).
        with open(full, "rb") as fh:
            code = compile(fh.read(), full, "exec")
        module = types.ModuleType(key)
        module.__file__ = full
        sys.modules[key] = module
        exec(code, module.__dict__)
    except BaseException as e:  # the user's own code: whatever it raised (sys.exit too), one line
        sys.modules.pop(key, None)
        if isinstance(e, KeyboardInterrupt):
            raise
        if isinstance(e, OSError) and e.filename == full:
            raise ConfigError(f"{where}: cannot read {path}: {e.strerror or e}") from None
        raise ConfigError(f"{where}: running {path} failed: {type(e).__name__}: {e}") from None
    finally:
        # The folder off sys.path again, and the modules and packages beside the file that it
        # imported forgotten (it keeps them): another file's own 'params.py' or 'params/' is then
        # its own, not this one's. Only those: a library imported first here stays imported.
        added = set(sys.modules) - modules_before - {key}
        beside = {new for new in added if "." not in new and _beside(sys.modules[new], folder)}
        sys.path[:] = path_before
        for new in added:
            if new.partition(".")[0] in beside:
                del sys.modules[new]
    if not hasattr(module, name):
        found = sorted(k for k, v in vars(module).items() if not k.startswith("_") and callable(v))
        raise ConfigError(f"{where}: {path} has no {name!r}" + (f" (it has {', '.join(found)})" if found else ""))
    return getattr(module, name)

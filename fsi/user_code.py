"""A user's own code named in a case file as ``"path/file.py:name"`` (solid.material, solid.initial)."""

from __future__ import annotations

from fsi.errors import ConfigError


def is_reference(text) -> bool:
    """Whether ``text`` has the form ``"path/file.py:name"``."""
    path, colon, name = str(text).rpartition(":")
    return bool(colon) and path.endswith(".py") and name.isidentifier()


def load(reference: str, where: str):
    """The object ``name`` of the file in ``reference`` (the file run as a module); ``where``
    (e.g. "solid.material = '...'") starts every error, each one ConfigError line."""
    import importlib.util

    path, _, name = str(reference).rpartition(":")
    try:
        spec = importlib.util.spec_from_file_location(f"fsi_user_{name}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except OSError as e:
        raise ConfigError(f"{where}: cannot read {path}: {e.strerror or e}") from None
    except Exception as e:  # the user's own code: whatever it raised, said in one line
        raise ConfigError(f"{where}: running {path} failed: {type(e).__name__}: {e}") from None
    if not hasattr(module, name):
        found = sorted(k for k, v in vars(module).items() if not k.startswith("_") and callable(v))
        raise ConfigError(f"{where}: {path} has no {name!r}" + (f" (it has {', '.join(found)})" if found else ""))
    return getattr(module, name)

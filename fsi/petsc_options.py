"""PETSc options of a prefix among command-line words: one rule for the CLI and the solid."""

from __future__ import annotations

import os


def _is_value(word: str) -> bool:
    # Not "-x..." (a negative number is a value), and not an existing file: PETSc's values name
    # files inside viewer strings (ascii:mon.txt), never bare, so a flag right before the case
    # file (-solid_snes_monitor case.toml) stays a flag.
    return not _is_option(word) and not os.path.isfile(word)


def _is_option(word: str) -> bool:
    # "-x...", not a negative number (which is a value)
    try:
        float(word)
        return False
    except ValueError:
        return word.startswith("-")


def split(words, prefix: str) -> tuple[list[tuple[str, str | None]], list[str]]:
    """([(key, value or None)], the other words): each ``-<prefix>key`` (no "=") takes the next
    word as its value unless that word is an option itself or an existing file (the case file);
    keys are returned without the dash."""
    words = list(words)
    pairs, rest, i = [], [], 0
    while i < len(words):
        word = words[i]
        if word.startswith("-" + prefix) and len(word) > len(prefix) + 1 and "=" not in word:
            value = words[i + 1] if i + 1 < len(words) and _is_value(words[i + 1]) else None
            pairs.append((word[1:], value))
            i += 1 if value is None else 2
        else:
            rest.append(word)
            i += 1
    return pairs, rest


def refusal(error, prefix: str) -> str:
    """What a PETSc.Error from setFromOptions says, as one line naming the options of ``prefix``
    (PETSc's own last lines: e.g. "Unable to find requested PC type bogus")."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    given = [f"-{k}" + (f" {v}" if (v := opts.getString(k, "")) else "") for k in _given(prefix)]
    lines = [ln.split("] ", 1)[-1].strip() for ln in str(error).splitlines()[1:]]
    reason = next((ln for ln in reversed(lines) if ln), str(error))
    return f"PETSc refused the options -{prefix}... ({' '.join(sorted(given))}): {reason}"


def check(prefix: str) -> None:
    """Raise ConfigError now if PETSc refuses the options of ``prefix`` in its database (a
    throwaway serial SNES reads them): before any set-up, not after the mesh and the FFTs."""
    from petsc4py import PETSc

    from fsi.errors import ConfigError

    snes = PETSc.SNES().create(PETSc.COMM_SELF)
    try:
        snes.setOptionsPrefix(prefix)
        snes.setFromOptions()
    except PETSc.Error as e:
        raise ConfigError(refusal(e, prefix)) from None
    finally:
        snes.destroy()
    # The throwaway SNES (gmres, ilu) read options the real solver may not: set afresh, they
    # count as unread again (unused() asks after the real solver's first solve).
    opts = PETSc.Options()
    for key in _given(prefix):
        if not opts.hasName(key):  # a piece of a value with spaces, as getAll splits it: no option
            continue
        value = opts.getString(key, "")  # not getAll's value, for that reason
        opts.delValue(key)
        opts.setValue(key, value)


UNUSED = "PETSc did not use"  # how a run's log says so (a study repeats it from its cases' logs)


def unused(prefix: str) -> list[str]:
    """The options of ``prefix`` in PETSc's database that nothing has read so far (misspelt, or
    meant for a solver type not in use), as ``-key`` words: PETSc ignores them without a word.
    petsc4py has no call for it, so PETSc's PetscOptionsUsed is called through the library
    petsc4py is linked to."""
    import ctypes

    from petsc4py import PETSc

    try:
        used = ctypes.CDLL(PETSc.__file__).PetscOptionsUsed  # found among the module's libraries
    except (OSError, AttributeError):  # a PETSc that does not export it: nothing to say
        return []
    unread, opts = [], PETSc.Options()
    for key in _given(prefix):
        flag = ctypes.c_int(0)  # a PetscBool
        # hasName after the flag is read (it marks the option used): is it an option at all, or
        # a piece of a value with spaces, as getAll splits it?
        if used(None, key.encode(), ctypes.byref(flag)) == 0 and not flag.value and opts.hasName(key):
            unread.append("-" + key)
    return sorted(unread)


def _given(prefix: str) -> list[str]:
    """The keys of the options of ``prefix`` in PETSc's database (reading them marks none used;
    their values are opts.getString's: getAll splits a value at its spaces)."""
    from petsc4py import PETSc

    return [k for k in PETSc.Options().getAll() if k.startswith(prefix)]


def given(prefix: str) -> list[str]:
    """The options of ``prefix`` in PETSc's database, as ``-key`` words."""
    return sorted("-" + k for k in _given(prefix))

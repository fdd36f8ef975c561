"""The project's error types: one family, so a caller can catch ``FsiError``."""

import signal

# A run or study stopped by a signal exits as the shell would report it (128 + the signal).
# SIGHUP (a closed terminal, a dropped ssh session) stops it as SIGTERM does, unless it was
# ignored when fsi started (nohup): that choice is the user's, and PETSc's set-up replaces it.
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}
if signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:
    EXIT_STATUS[signal.SIGHUP] = 129


def note_signals(stop: dict):
    """Until the function returned is called, SIGINT, SIGTERM and SIGHUP are noted in
    ``stop["sig"]`` (the first of them), not raised, so a run or study stops where it chooses;
    outside the main thread nothing is caught. SIGPIPE (the console's reader gone: a ``| head``)
    is ignored from here on, as Python ignores it before PETSc's handler, which aborted the run
    without its checkpoint: the run goes on, its console writes failing quietly."""
    try:
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)
        before = {sig: signal.signal(sig, lambda signum, frame: stop.setdefault("sig", signum))
                  for sig in EXIT_STATUS}
    except ValueError:  # not the main thread: no signal handling
        before = {}
    return lambda: [signal.signal(sig, h) for sig, h in before.items()]


class FsiError(Exception):
    """Base of every error fsi raises on purpose."""


class ConfigError(FsiError, ValueError):
    """A case file or a parameter is invalid; the message names the key and its value."""


class SolidSolveError(FsiError, RuntimeError):
    """The solid's Newton solve failed (SNES diverged or an element inverted)."""


class MaterialDomainError(SolidSolveError):
    """The strain energy is not finite where the solve converged: psi used past its domain."""


class InstabilityError(FsiError, RuntimeError):
    """A coupled run went unstable; the message names step, time, quantity, a suggested dt."""


class Interrupted(FsiError):
    """SIGINT, SIGTERM or SIGHUP arrived: the run stopped after a whole step, with a checkpoint."""

    def __init__(self, message, status):
        super().__init__(message)
        self.status = status

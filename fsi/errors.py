"""The project's error types: one family, so a caller can catch ``FsiError``."""

import signal

# A run or study stopped by a signal exits as the shell would report it (128 + the signal).
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


def note_signals(stop: dict):
    """Until the function returned is called, SIGINT and SIGTERM are noted in ``stop["sig"]`` (the
    first of them), not raised, so a run or study stops where it chooses; outside the main thread
    nothing is caught."""
    try:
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


class InstabilityError(FsiError, RuntimeError):
    """A coupled run went unstable; the message names step, time, quantity, a suggested dt."""


class Interrupted(FsiError):
    """SIGINT or SIGTERM arrived: the run stopped after a whole step, with a checkpoint."""

    def __init__(self, message, status):
        super().__init__(message)
        self.status = status

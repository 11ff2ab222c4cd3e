"""The library's own exceptions.

Every error that a user can cause (a bad URDF, an unreachable target, a failed solve)
is raised as a subclass of :class:`FivebarPinError`, with a message that names the file,
the element and the offending value. Errors from Pinocchio, CasADi or IPOPT are wrapped.
"""

from __future__ import annotations


class FivebarPinError(Exception):
    """Base class of every error raised by fivebar_pin."""


class ModelError(FivebarPinError):
    """A mechanism description (URDF / URDF+) is invalid or unsupported."""


class AssemblyError(FivebarPinError):
    """Loop closures cannot be satisfied (unreachable, singular, or no convergence)."""


class ProblemError(FivebarPinError, ValueError):
    """An optimal control problem is ill-posed, or an argument is bad (a wrong type, shape
    or range: bad boundary states, NaN inputs, settings, ...).

    Also a ValueError, so that ``except ValueError`` written for the settings classes
    (which raised ValueError before) keeps working."""


class SolveError(FivebarPinError):
    """The NLP solver failed; the last iterate is kept on the exception as ``result``."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class ResultFileError(FivebarPinError):
    """A saved result is missing, truncated, corrupt, or from another mechanism."""


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal (SIGINT = Ctrl-C, SIGTERM): nothing is retried or saved.

    ``signum``: the signal; the command line exits with 128 + signum (130, 143).
    """

    def __init__(self, signum: int):
        import signal

        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class Cancelled(Exception):
    """The Dask task running a solve was cancelled, or its worker is closing: the run it
    belongs to was interrupted (or its cluster is going away). The solve stopped at its next
    IPOPT iteration instead of running on until the worker is killed; nothing of it is kept.
    Not a :class:`FivebarPinError`, so no task records it as a failed solve of its own."""

"""The ``fivebar-pin`` console script: signals before the command starts end in one line too.

Importing the command line (numpy, CasADi, Pinocchio on first use) and building its parser
take 0.1-0.35 s, outside :func:`fivebar_pin.cli.main`'s own handling. Here SIGTERM is turned
into :class:`~fivebar_pin.errors.Interrupted` before anything is imported, so that Ctrl-C
(SIGINT) or SIGTERM in that window prints one line and exits 130 / 143 (nothing has been
written yet), instead of a KeyboardInterrupt traceback or a silent death.

The other end: once the interpreter is tearing down, Python has given SIGINT and SIGTERM back
to the system (``_PySignal_Fini``, before its garbage collection and module teardown, which
take 0.3-0.5 s after an ``atlas`` run), and a Ctrl-C there killed a process that had
finished its work and printed its result (return code -2). The last of the exit-time
callbacks (:func:`_teardown_ignores_signals`) ignores them for what is left.
"""

from __future__ import annotations

import atexit
import signal
import sys

from .errors import Interrupted


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


_registered = False


def _teardown_ignores_signals() -> None:
    """atexit callback, registered before anything else of the command (so it runs last):
    SIGINT and SIGTERM are ignored from here to the end of the process. The command has
    ended and its exit code is set; Python's handlers would be reset to the system's
    defaults just after this (then a Ctrl-C kills the process: return code -2), and an
    ignored signal stays ignored."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(signum, signal.SIG_IGN)
        except (ValueError, OSError):  # not the main thread; not settable here
            pass


def run() -> int:
    """Entry point of the ``fivebar-pin`` script (exit codes: :mod:`fivebar_pin.cli`)."""
    global _registered
    if not _registered:  # before the command imports anything that registers its own
        atexit.register(_teardown_ignores_signals)
        _registered = True
    try:
        if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
            signal.signal(signal.SIGTERM, _raise_interrupted)
        from .cli import main

        return main()
    except KeyboardInterrupt as exc:  # Interrupted (SIGTERM) is one too
        signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
        command = next((a for a in sys.argv[1:] if not a.startswith("-")), "")
        print(f"fivebar-pin{' ' + command if command else ''}: interrupted "
              f"({signal.Signals(signum).name}) before the command started; nothing was "
              "written", file=sys.stderr)
        return 128 + signum


if __name__ == "__main__":
    sys.exit(run())

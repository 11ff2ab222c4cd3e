"""The ``fivebar-pin`` console script: signals before the command starts end in one line too.

Importing the command line (numpy, CasADi, Pinocchio on first use) and building its parser
take 0.1-0.35 s, outside :func:`fivebar_pin.cli.main`'s own handling. Here SIGTERM is turned
into :class:`~fivebar_pin.errors.Interrupted` before anything is imported, so that Ctrl-C
(SIGINT) or SIGTERM in that window prints one line and exits 130 / 143 (nothing has been
written yet), instead of a KeyboardInterrupt traceback or a silent death.
"""

from __future__ import annotations

import signal
import sys

from .errors import Interrupted


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def run() -> int:
    """Entry point of the ``fivebar-pin`` script (exit codes: :mod:`fivebar_pin.cli`)."""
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

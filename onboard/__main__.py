"""``python -m onboard`` and ``inbc-onboard``: the onboard executable (see ``onboard.cli``); no arguments =
the simulated drive.

SIGINT or SIGTERM while the modules still load (before ``onboard.cli.main`` handles stop signals)
ends the process with one line and exit 130 / 143, not a ``KeyboardInterrupt`` traceback: nothing
was written yet. The handler is installed before anything is imported, because a dependency's
import that catches every exception would otherwise swallow the ``KeyboardInterrupt`` and the
run would go on as if no signal came. It exits through ``os._exit``: an interpreter interrupted
mid-import may otherwise end by re-raising the signal on its way out.

Before anything imports scikit-learn, pandas is marked absent (``onboard.service.lean_imports``):
scikit-learn would load it only to recognise data frames, 28 MB the loop never uses.
"""
import os
import signal
import sys


def _stopped_while_starting(signum: int, _frame: object) -> None:
    name = signal.Signals(signum).name
    os.write(2, f"inbc-onboard: interrupted ({name}) while starting: nothing written\n".encode())
    os._exit(128 + signum)


def run() -> None:
    """The executable: ``python -m onboard`` and the ``inbc-onboard`` console script."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _stopped_while_starting)
    try:
        from onboard.service.lean_imports import keep_out

        keep_out()
        from onboard.cli import main

        code = main(sys.argv[1:])
    except KeyboardInterrupt:  # a SIGINT raised before the handler above was in place
        _stopped_while_starting(signal.SIGINT, None)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    sys.exit(code)


if __name__ == "__main__":
    run()

"""``python -m onboard``: the onboard executable (see ``onboard.cli``); no arguments = the simulated drive.

SIGINT while the modules still load (before ``onboard.cli.main`` handles stop signals) ends the
process with one line and exit 130, not a ``KeyboardInterrupt`` traceback: nothing was written
yet. It exits through ``os._exit``: an interpreter interrupted mid-import may otherwise end by
re-raising the signal (status -2) on its way out.
"""
import os
import sys

try:
    from onboard.cli import main

    code = main(sys.argv[1:])
except KeyboardInterrupt:
    print("inbc-onboard: interrupted (SIGINT) while starting: nothing written", file=sys.stderr, flush=True)
    os._exit(130)
sys.exit(code)

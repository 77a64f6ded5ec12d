"""``python -m onboard``: the onboard executable (see ``onboard.cli``); no arguments = the simulated drive.

SIGINT while the modules still load (before ``onboard.cli.main`` handles stop signals) ends the
process with one line and exit 130, not a ``KeyboardInterrupt`` traceback: nothing was written yet.
"""
import sys

try:
    from onboard.cli import main

    code = main(sys.argv[1:])
except KeyboardInterrupt:
    print("inbc-onboard: interrupted (SIGINT) while starting: nothing written", file=sys.stderr)
    code = 130
sys.exit(code)

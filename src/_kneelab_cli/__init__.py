"""The ``kneelab`` command's entry point, outside the ``kneelab`` package on purpose: importing
kneelab loads numpy and numba (about half a second), and a Ctrl-C in that window must end the
command with one line and exit 130 like a Ctrl-C anywhere else, not with a traceback. Nothing else
lives here; the command line is :mod:`kneelab.cli`."""

import sys


def main() -> int:
    try:
        from kneelab.cli import main as cli_main
    except KeyboardInterrupt:
        print("kneelab: interrupted; nothing was written", file=sys.stderr)
        return 130
    return cli_main()

"""The ``rehab-app`` command (also ``python -m rehab_app``).

Ctrl-C while Python is still loading the tool ends it with one line instead of a
traceback from whichever import it interrupted; once :func:`rehab_app.cli.main` runs, it
handles Ctrl-C itself (a running session is stopped safely and its record finished). A
signal the tool was started with ignored (a background job ignores SIGINT, ``nohup``
SIGHUP) stays ignored throughout.
"""

from __future__ import annotations

import os
import signal
import sys


def _interrupted_while_loading(signum: int, frame: object) -> None:
    sys.stderr.write("rehab-app: interrupted\n")
    sys.stderr.flush()
    os._exit(130)  # nothing has been written yet; nothing to clean up


def main() -> int:
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        from rehab_app.cli import main as cli_main
    else:
        previous = signal.signal(signal.SIGINT, _interrupted_while_loading)
        from rehab_app.cli import main as cli_main

        signal.signal(signal.SIGINT, previous)
    return cli_main()


if __name__ == "__main__":
    sys.exit(main())

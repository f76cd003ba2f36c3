"""``rehab-app``: the command line.

Every error a user can cause is one line on stderr and exit code 2 (invalid input) or 1
(anything else that went wrong); a traceback is a bug. :mod:`~rehab_app.cli.parser` holds
the grammar, :mod:`~rehab_app.cli.commands` and :mod:`~rehab_app.cli.patients` the commands,
:mod:`~rehab_app.cli.options` the option types.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

from rehab_app.cli.options import EXIT_FAILED, EXIT_INVALID
from rehab_app.cli.signals import interrupts_deferred
from rehab_app.errors import InvalidInputError, RehabError
from rehab_app.files import printable


def main(argv: Sequence[str] | None = None) -> int:
    try:
        # Ctrl-C while the grammar and the device load is acted on once they have: raised
        # inside an import's callbacks, a KeyboardInterrupt is swallowed there and the
        # command would go on as if nothing had been pressed.
        with interrupts_deferred():
            from rehab_app.cli.parser import build_parser

            parser = build_parser()
            args = parser.parse_args(argv)
            if getattr(args, "device", None) is not None:
                from rehab_app.device import use

                use(args.device)
            if args.command in SIMULATION_ONLY:
                _refuse_drives(args)
        return args.func(args)
    except InvalidInputError as exc:
        for line in exc.lines():
            print(f"rehab-app: error: {line}", file=sys.stderr)
        return EXIT_INVALID
    except FileExistsError as exc:
        print(f"rehab-app: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except RehabError as exc:
        print(f"rehab-app: error: {printable(str(exc))}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("rehab-app: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, the traceback on request
        if os.environ.get("REHAB_APP_DEBUG"):
            raise
        print(f"rehab-app: internal error: {type(exc).__name__}: {printable(str(exc))[:300]} "
              "(a bug: please report it with the command that caused it; "
              "REHAB_APP_DEBUG=1 shows the traceback)", file=sys.stderr)
        return EXIT_FAILED


SIMULATION_ONLY = ("sweep", "tune", "bench")
"""Commands that run batches of many simulated arms: a device has one arm."""


def _refuse_drives(args) -> None:
    """A profile of real drives (``--device``, or ``REHAB_APP_DEVICE``) for a command that
    runs many simulated arms is refused: never let it look as if it were in use."""
    from rehab_app.device import ENV, current

    kind = current().plant.kind
    if kind != "simulated":
        given = getattr(args, "device", None)
        option, value = (("--device", str(given)) if given is not None
                         else (ENV, os.environ.get(ENV, "")))
        raise InvalidInputError.single(
            option, value, f"a profile whose plant.kind is simulated: {args.command} runs "
            f"batches of many simulated arms, and this profile's plant is {kind} (one "
            "device arm: run a session on it with rehab-app run or serve)")


__all__ = ["main"]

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

                profile = use(args.device)
                if profile.plant.kind != "simulated" and args.command != "drive-sim":
                    # The commands run the simulated arm: never let a profile of real
                    # drives look as if it were in use.
                    raise InvalidInputError.single(
                        "--device", str(args.device), f"a profile whose plant.kind is "
                        f"simulated for {args.command} (this one's is {profile.plant.kind}: "
                        "sessions over CANopen drives run from Python, with "
                        "rehab_app.drives.plant.CanopenArms)")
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


__all__ = ["main"]

"""``python -m rehab_app.cli``: the command line without the launcher's signal handling
(:mod:`rehab_app.__main__`)."""

import sys

from rehab_app.cli import main

sys.exit(main())

"""The compiled laws a controller's configuration selects, by code.

:mod:`rehab_app.engine.kernels.controllers` dispatches on these codes (and the AITSMC on
its adaptation code); each configuration class in :mod:`rehab_app.controllers` names the
law it runs, and its gains write the law's record. Plain integers, so that the
configuration imports no compiler; the engine's kernel cache is keyed on this file too.
"""

from __future__ import annotations

AITSMC, ITSM, PD_GRAVITY, COMPUTED_TORQUE, SMC = 1, 2, 3, 4, 5
"""Law codes (``aitsmc`` and ``aitsmc-paper`` both run ``AITSMC``)."""

ROBUST, PAPER, PAPER_LITERAL = 0, 1, 2
"""AITSMC adaptation codes."""

ADAPTATIONS: dict[str, int] = {"robust": ROBUST, "paper": PAPER, "paper-literal": PAPER_LITERAL}
"""An AITSMC gains' ``adaptation`` → its code."""

N_PHI = 6
"""Entries of the regressor φ, eq. (18) (so of θ and θ̂)."""

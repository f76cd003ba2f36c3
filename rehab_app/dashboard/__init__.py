"""The therapist dashboard: a browser GUI (viser) over the session runner.

This package is the only part of rehab_app that imports viser. ``serve`` runs it;
:class:`Dashboard` is the server with its panels (tests drive it in-process);
:class:`DashboardState` is its logic without a GUI.
"""

from rehab_app.dashboard.form import Validation
from rehab_app.dashboard.server import Dashboard, serve
from rehab_app.dashboard.state import DashboardState

__all__ = ["Dashboard", "DashboardState", "Validation", "serve"]

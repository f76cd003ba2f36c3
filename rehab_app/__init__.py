"""rehab_app: upper-limb rehabilitation sessions with a simulated wearable robot.

The core (everything but :mod:`rehab_app.dashboard`) never imports viser.
"""

from rehab_app.arm import Arm
from rehab_app.controllers import CONTROLLER_NAMES, default_config
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.plant import Plant, SimulatedArms
from rehab_app.engine.runner import Runner, SessionResult, SessionRunner, Status, run_session
from rehab_app.errors import InvalidInputError, RehabError
from rehab_app.protocols import (
    JointMotion,
    Protocol,
    Session,
    load_session,
    paper_reproduction,
    save_session,
)
from rehab_app.subject import Subject

__version__ = "0.2.0"

__all__ = [
    "CONTROLLER_NAMES",
    "LAYOUT",
    "Arm",
    "InvalidInputError",
    "JointMotion",
    "Plant",
    "Protocol",
    "RehabError",
    "Runner",
    "Session",
    "SessionResult",
    "SessionRunner",
    "SimulatedArms",
    "Status",
    "Subject",
    "__version__",
    "default_config",
    "load_session",
    "paper_reproduction",
    "run_session",
    "save_session",
]

"""rehab_app: upper-limb rehabilitation sessions with a simulated wearable robot.

The public names below are imported on first use, so that ``import rehab_app`` (and the
command line) starts without loading the engine (nor even :mod:`typing`: the command
takes over Ctrl-C as soon as it can, see :mod:`rehab_app.__main__`). The core (everything but
:mod:`rehab_app.dashboard`) never imports viser.
"""

from __future__ import annotations

from importlib import import_module

from rehab_app.version import VERSION

__version__ = VERSION

_EXPORTS = {
    "Arm": "rehab_app.arm",
    "CONTROLLER_NAMES": "rehab_app.controllers",
    "default_config": "rehab_app.controllers",
    "LAYOUT": "rehab_app.engine.layout",
    "Plant": "rehab_app.engine.plant",
    "SimulatedArms": "rehab_app.engine.plant",
    "Runner": "rehab_app.engine.runner",
    "SessionResult": "rehab_app.engine.runner",
    "SessionRunner": "rehab_app.engine.runner",
    "Status": "rehab_app.engine.runner",
    "run_session": "rehab_app.engine.runner",
    "InvalidInputError": "rehab_app.errors",
    "RehabError": "rehab_app.errors",
    "JointMotion": "rehab_app.protocols",
    "Protocol": "rehab_app.protocols",
    "Session": "rehab_app.protocols",
    "load_session": "rehab_app.session_files",
    "paper_reproduction": "rehab_app.protocols",
    "save_session": "rehab_app.session_files",
    "Subject": "rehab_app.subject",
}

__all__ = sorted([*_EXPORTS, "__version__"])


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rehab_app' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__

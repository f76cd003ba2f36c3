"""A session's runner on the plant the device profile names: one code path for
``rehab-app run`` and for the live session's process (:mod:`rehab_app.engine.child`).

:func:`device_plant` builds the plant that the profile in use
(:func:`rehab_app.device.current`) says a session drives: ``None`` for the simulation
(the runner's own :class:`~rehab_app.engine.plant.SimulatedArms`), a
:class:`~rehab_app.drives.plant.CanopenArms` for CiA 402 drives over CANopen (it joins
the bus at once; the drives come up when the run starts). :func:`device_runner` is the
:class:`~rehab_app.engine.runner.SessionRunner` on it, the drives' faults made the
runner's (:meth:`~rehab_app.drives.plant.CanopenArms.attach`), the bus closed once the
runner is done with it.

A plant over a bus is ``realtime_critical``: :meth:`~rehab_app.engine.runner.Runner.run`
paces it to the wall clock, headless too (:data:`PACED_ON_DEVICE`), and a loop that falls
behind it by more than the device's ``safety.lag_fault_s`` is a fault.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from rehab_app.device import DeviceProfile, current
from rehab_app.drives.config import CanopenPlant
from rehab_app.engine.runner import SessionRunner
from rehab_app.protocols import Session

if TYPE_CHECKING:
    from rehab_app.drives.plant import CanopenArms

PACED_ON_DEVICE = (
    "A run over a device's drives follows the wall clock, headless too: a real drive "
    "in cyclic synchronous torque expects one SYNC per communication cycle (0x1006 = "
    "1 ms), its heartbeat and timeouts count in wall time, and the arm moves in real "
    "time. The simulated drives step the arm on each SYNC, so they could run faster; a "
    "real drive could not.")
"""Why headless runs over a bus are paced (said once, for the README and the docs)."""


def device_plant(session: Session, device: DeviceProfile | None = None) -> CanopenArms | None:
    """The plant ``session`` drives on ``device`` (default: the profile in use): the
    drives of a ``canopen`` plant, or ``None`` for the simulation."""
    plant = (device or current()).plant
    if not isinstance(plant, CanopenPlant):
        return None
    from rehab_app.drives.plant import CanopenArms

    return CanopenArms(session, plant)


@contextlib.contextmanager
def device_runner(session: Session, device: DeviceProfile | None = None,
                  **options: Any) -> Iterator[SessionRunner]:
    """A :class:`SessionRunner` of ``session`` (``options``: its keyword arguments) on
    the plant of ``device`` (default: the profile in use; see the module docstring);
    the plant is closed on leaving the block."""
    plant = device_plant(session, device)
    try:
        runner = SessionRunner(session, plant=plant, **options)
        if plant is not None:
            plant.attach(runner)
        yield runner
    finally:
        if plant is not None:
            plant.close()

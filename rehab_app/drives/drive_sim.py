"""The ``rehab-app drive-sim`` process: the simulated drives of
:mod:`rehab_app.drives.sim` on the device profile's CAN hub, until SIGTERM or Ctrl-C."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable

import can
import canopen

from rehab_app.drives.config import CanopenPlant
from rehab_app.drives.sim import DriveSimulator
from rehab_app.protocols import Session


def serve(plant: CanopenPlant, session: Session, host_hub: bool,
          announce: Callable[[str], None] = print) -> int:
    """Run the drives until SIGTERM or SIGINT (hosting the bus's hub if ``host_hub``);
    returns the exit code (1 if the bus went away)."""
    from rehab_app.drives.bus import CanHub, open_bus
    from rehab_app.errors import InvalidInputError

    if plant.bus.interface != "hub":
        raise InvalidInputError.single("plant.bus.interface", plant.bus.interface,
                                       "hub: the simulated drives join this machine's "
                                       "CAN hub only")
    for k, joint in enumerate(plant.joints):
        if joint.node_id >= 0x40:
            raise InvalidInputError.single(f"plant.joints[{k}].node_id", joint.node_id,
                                           "at most 63 for the simulated drives (their "
                                           "observer SDO channel is 0x640 + node id)")
    # The drives answer every SYNC: like the live loop, they ask not to wait for a core
    # (the hub's and the bus's threads, started below, inherit it).
    from rehab_app.engine.child import request_realtime_scheduling

    scheduling = request_realtime_scheduling()
    try:
        hub = CanHub(plant.bus.host, plant.bus.port, "plant.bus.").start() if host_hub else None
    except InvalidInputError as exc:
        if exc.fields != ("plant.bus.port",):
            raise
        raise InvalidInputError.single("plant.bus.port", plant.bus.port, "a port no other "
                                       "program listens on, or --join to join the CAN hub "
                                       "serving it") from None
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set())
                for s in (signal.SIGTERM, signal.SIGINT)}
    network = canopen.Network()
    network.listeners.append(_BusEnd())  # type: ignore[arg-type]
    try:
        network.bus = open_bus(plant.bus.port, plant.bus.host, plant.bus.channel, "plant.bus.")
        network.connect()
        simulator = DriveSimulator(network, plant, session)
        simulator.power_up()
        nodes = ", ".join(str(i) for i in plant.node_ids)
        announce(f"drive-sim: CiA 402 drives {nodes} on {plant.bus.host}:{plant.bus.port}"
                 f"{' (hub served here)' if hub else ''}; {scheduling}")
        lost = False
        while not stop.wait(0.2):
            if network.notifier is not None and network.notifier.exception is not None:
                lost = True
                break
        simulator.shutdown()
        return 1 if lost else 0
    finally:
        with contextlib.suppress(Exception):  # the bus may be gone already
            network.disconnect()
        if hub is not None:
            hub.close()
        for s, handler in previous.items():
            signal.signal(s, handler)


class _BusEnd(can.Listener):
    """The bus going away is news for the loop above (the notifier keeps it in its
    ``exception``), not a traceback from the notifier's thread."""

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def on_error(self, exc: Exception) -> None:
        pass

"""Device faults of CANopen drives, each named: what the master saw, on which drive.

A :class:`DriveFault` is what the supervisor records when the device, not the control
law, is at fault: its :attr:`~DriveFault.kind` is one of :data:`KINDS`, its
:attr:`~DriveFault.reason` the sentence for the record ("heartbeat of drive 2 (elbow)
lost: none for 0.31 s, 3 periods of 0.1 s").
"""

from __future__ import annotations

from dataclasses import dataclass

from rehab_app.errors import RehabError

HEARTBEAT_LOST = "heartbeat_lost"
EMCY = "emcy"
PDO_MISSING = "pdo_missing"
BUS_OFF = "bus_off"
LEFT_OPERATION_ENABLED = "left_operation_enabled"
EMERGENCY_STOP_INPUT = "emergency_stop_input"
CONFIGURATION = "configuration"
BRING_UP = "bring_up"
KINDS = (HEARTBEAT_LOST, EMCY, PDO_MISSING, BUS_OFF, LEFT_OPERATION_ENABLED,
         EMERGENCY_STOP_INPUT, CONFIGURATION, BRING_UP)

EMERGENCY_STOP_REASON = "emergency stop pressed on the device"


@dataclass(frozen=True)
class DriveFault:
    """One device fault.

    Attributes:
        kind: One of :data:`KINDS`.
        reason: One line for the record and the operator.
        node_id: The drive's node (None: the bus, or every drive).
        urgent: The drive cannot be relied on to brake the arm under control (it is gone,
            faulted or disabled): quick stop now. Not urgent: the loop's own safe stop
            may still run over the bus (the e-stop button, a bus that still answers).
    """

    kind: str
    reason: str
    node_id: int | None = None
    urgent: bool = True

    def __str__(self) -> str:
        return self.reason


class DriveError(RehabError):
    """The drives could not be brought up or configured (one line: :attr:`fault`)."""

    def __init__(self, fault: DriveFault) -> None:
        super().__init__(fault.reason)
        self.fault = fault

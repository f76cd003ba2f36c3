"""The CANopen master of one arm's CiA 402 drives: bring-up, the cyclic exchange, faults.

:meth:`DriveMaster.start` puts every drive in NMT pre-operational and configures it by
SDO — checks device type 0x1000 (profile 402) and the units the profile states
(0x608F encoder resolution, 0x6091 gear ratio, 0x6076 rated torque; a mismatch is
refused, naming the object), writes 0x6060 = 10 (cyclic synchronous torque), 0x60C2 =
1·10⁻³ s, 0x1006 = 1000 µs, 0x1017 heartbeat time, 0x605A = 2, and the PDO mapping of
:mod:`rehab_app.drives.cia402` (each PDO made invalid through bit 31 of its COB-ID while
its mapping is written, transmission type 1) — then NMT operational and the CiA 402
state machine, one SYNC cycle per step with zero target torque: Disable voltage, then
Shutdown, Switch on, Enable operation (transitions 2, 3, 4; a drive in Fault is reset,
transition 15, only if asked). It returns once *every* drive reports Operation enabled:
nothing moves before.

The cycle, driven by the caller's loop: :meth:`~DriveMaster.sync` sends SYNC and waits
for every drive's TPDO1 and TPDO2 (:class:`Feedback`); the caller computes the torques
and :meth:`~DriveMaster.command` sends each drive's RPDO1, which the drives apply at the
next SYNC. The round trip SYNC → TPDOs received → RPDO sent is measured every cycle.

Faults (:mod:`rehab_app.drives.faults`), checked at each :meth:`~DriveMaster.sync`: bus-off
(the bus's error frames, or the hub connection lost); an EMCY (its code and error
register named); a drive leaving Operation enabled; the device's e-stop input (0x60FD bit
16); TPDOs missing for ``pdo_missing_cycles`` cycles while the drive's heartbeat goes on;
no heartbeat for three heartbeat periods (a drive process killed or stopped). The first
fault is kept (:attr:`DriveMaster.fault`). :meth:`~DriveMaster.stop` ends with Quick stop
(transition 11, then 12) and Disable voltage on every drive.
"""

from __future__ import annotations

import contextlib
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import canopen
import numpy as np

from rehab_app.drives import cia402 as od
from rehab_app.drives import faults
from rehab_app.drives.cia402 import Command, State
from rehab_app.drives.config import CanopenPlant
from rehab_app.drives.faults import DriveError, DriveFault
from rehab_app.exoskeleton import JOINT_NAMES

CAN_ERR_BUSOFF = 0x40
"""Class bit of a SocketCAN error frame's identifier: the controller went bus-off."""


@dataclass(frozen=True)
class Feedback:
    """What the drives reported for one SYNC (arrays of shape ``(n_joints,)``)."""

    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    tau_nm: np.ndarray
    """Torque actual value (0x6077) at the joint, N·m."""
    states: tuple[State, ...]
    complete: bool
    """Every drive's TPDOs arrived (else the missing values are the last ones)."""
    sync_to_tpdo_s: float
    fault: DriveFault | None


class _Node:
    """The master's view of one drive."""

    def __init__(self, node: canopen.RemoteNode, node_id: int, joint: int) -> None:
        self.node, self.node_id, self.joint = node, node_id, joint
        self.name = f"drive {node_id} ({JOINT_NAMES[joint]})"
        self.tpdo1: tuple[int, int, int] | None = None  # statusword, position, torque
        self.tpdo2: tuple[int, int] | None = None  # velocity, digital inputs
        self.status = State.NOT_READY_TO_SWITCH_ON.statusword
        self.position = self.velocity = self.torque = self.inputs = 0
        self.heartbeat_at: float | None = None
        self.missing = 0
        self.emcy: tuple[int, int] | None = None


class DriveMaster:
    """One arm's drives on one bus (see the module docstring).

    Args:
        plant: The device profile's CANopen section.
        bus: An open python-can bus (default: the one ``plant.bus`` names).
    """

    def __init__(self, plant: CanopenPlant, bus: can.BusABC | None = None) -> None:
        self.plant = plant
        self.units = [j.units for j in plant.joints]
        self.network = canopen.Network(bus or _open(plant))
        self.network.listeners.append(_ErrorFrames(self))  # type: ignore[arg-type]
        self.fault: DriveFault | None = None
        self.round_trip_s = float("nan")
        """The last cycle's SYNC → TPDOs received → RPDO sent, s."""
        self._heartbeat_s = plant.heartbeat_ms / 1000.0
        self._arrived = threading.Condition()
        self._sync_at = 0.0
        self._nodes: list[_Node] = []
        for joint, config in enumerate(plant.joints):
            node = canopen.RemoteNode(config.node_id, str(od.EDS))
            node.sdo.RESPONSE_TIMEOUT = plant.sdo_timeout_s
            self.network.add_node(node)
            self._nodes.append(_Node(node, config.node_id, joint))
        for entry in self._nodes:
            node_id = entry.node_id
            self.network.subscribe(0x180 + node_id, self._on_tpdo(entry, 1))
            self.network.subscribe(0x280 + node_id, self._on_tpdo(entry, 2))
            self.network.subscribe(0x700 + node_id, self._on_heartbeat(entry))
            entry.node.emcy.add_callback(self._on_emcy(entry))
        self.network.connect()

    # -- receiving (the notifier's thread) ------------------------------------------------------

    def _on_tpdo(self, entry: _Node, which: int) -> Callable[[int, bytearray, float], None]:
        def received(can_id: int, data: bytearray, timestamp: float) -> None:
            with self._arrived:
                if which == 1 and len(data) == 8:
                    entry.tpdo1 = struct.unpack("<Hih", data)
                elif which == 2 and len(data) == 8:
                    entry.tpdo2 = struct.unpack("<iI", data)
                self._arrived.notify_all()
        return received

    def _on_heartbeat(self, entry: _Node) -> Callable[[int, bytearray, float], None]:
        def received(can_id: int, data: bytearray, timestamp: float) -> None:
            entry.heartbeat_at = time.monotonic()
        return received

    def _on_emcy(self, entry: _Node) -> Callable[[canopen.emcy.EmcyError], None]:
        def received(error: canopen.emcy.EmcyError) -> None:
            if error.code & 0xFF00:  # 0x00xx: error reset, nothing wrong
                entry.emcy = entry.emcy or (error.code, error.register)
        return received

    def _fail(self, fault: DriveFault) -> DriveFault:
        if self.fault is None:
            self.fault = fault
        return self.fault

    # -- bring-up -----------------------------------------------------------------------------

    def start(self, fault_reset: bool = False) -> Feedback:
        """Configure every drive and bring it to Operation enabled (module docstring);
        a :class:`DriveError` naming the drive and what is wrong if that fails. Faults
        seen before are forgotten: a start is a fresh one. Returns the drives' first
        report in Operation enabled (where the arm is)."""
        self.fault = None
        for entry in self._nodes:
            entry.emcy = None
            entry.node.nmt.send_command(0x80)  # NMT enter pre-operational
        for entry in self._nodes:
            try:
                self._configure(entry)
            except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                raise DriveError(self._fail(DriveFault(
                    faults.CONFIGURATION, f"{entry.name} does not answer its configuration "
                    f"over SDO: {exc}", entry.node_id))) from None
        self.network.nmt.send_command(0x01)  # NMT start remote node (all): operational
        deadline = time.monotonic() + self.plant.bring_up_timeout_s
        self.command(np.zeros(len(self._nodes)), Command.DISABLE_VOLTAGE)
        reset_sent: set[int] = set()
        while True:
            feedback = self.sync(bringing_up=True)
            if all(s is State.OPERATION_ENABLED for s in feedback.states) and feedback.complete:
                for entry in self._nodes:
                    if entry.node_id in reset_sent:
                        entry.emcy = None  # the error it announced was reset
                    if entry.heartbeat_at is None:  # none yet: its periods count from now
                        entry.heartbeat_at = time.monotonic()
                return feedback
            if time.monotonic() > deadline:
                named = ", ".join(f"{e.name} in {s.label}"
                                  for e, s in zip(self._nodes, feedback.states, strict=True)
                                  if s is not State.OPERATION_ENABLED)
                raise DriveError(self._fail(DriveFault(
                    faults.BRING_UP, f"the drives did not reach Operation enabled within "
                    f"{self.plant.bring_up_timeout_s:g} s: {named or 'no TPDO received'}")))
            words = []
            for entry, state in zip(self._nodes, feedback.states, strict=True):
                if state is State.FAULT and not fault_reset:
                    raise DriveError(self._fail(DriveFault(
                        faults.BRING_UP, f"{entry.name} is in Fault (error code "
                        f"0x{entry.node.sdo[od.ERROR_CODE].raw:04X}): start it with a "
                        "fault reset once the cause is cleared", entry.node_id)))
                if state is State.FAULT:  # fault reset: bit 7's rising edge (transition 15)
                    words.append(0x80 if entry.node_id in reset_sent else 0x00)
                    reset_sent.add(entry.node_id)
                elif state is State.OPERATION_ENABLED:  # wait there for the others
                    words.append(int(Command.ENABLE_OPERATION))
                else:  # transitions 2, 3, 4 (12 out of Quick stop active); else wait
                    command = od.next_command(state)
                    words.append(int(command if command is not None
                                     else Command.DISABLE_VOLTAGE))
            self._send(np.zeros(len(self._nodes)), words)

    def _configure(self, entry: _Node) -> None:
        sdo, config = entry.node.sdo, self.plant.joints[entry.joint]
        device_type = sdo[od.DEVICE_TYPE].raw
        if device_type & 0xFFFF != 402:
            raise DriveError(self._fail(DriveFault(
                faults.CONFIGURATION, f"{entry.name}: device type 0x1000 = "
                f"0x{device_type:08X} is not a CiA 402 drive", entry.node_id)))
        ratio = config.gear_ratio
        checks = (
            ("0x608F encoder increments per motor revolution",
             sdo[od.ENCODER_RESOLUTION][1].raw / sdo[od.ENCODER_RESOLUTION][2].raw,
             config.counts_per_revolution, "counts_per_revolution"),
            ("0x6091 gear ratio", sdo[od.GEAR_RATIO][1].raw / sdo[od.GEAR_RATIO][2].raw,
             ratio, "gear_ratio"),
            ("0x6076 motor rated torque", sdo[od.RATED_TORQUE].raw / 1000.0,
             config.rated_torque_nm, "rated_torque_nm"))
        for what, drive_value, profile_value, field in checks:
            if abs(drive_value - profile_value) > 1e-9 * max(1.0, abs(profile_value)):
                raise DriveError(self._fail(DriveFault(
                    faults.CONFIGURATION, f"{entry.name}: {what} is {drive_value:g} on the "
                    f"drive but plant.joints[{entry.joint}].{field} is {profile_value:g} "
                    "in the device profile", entry.node_id)))
        sdo[od.MODES_OF_OPERATION].raw = od.CYCLIC_SYNCHRONOUS_TORQUE
        sdo[od.INTERPOLATION_PERIOD][1].raw = 1
        sdo[od.INTERPOLATION_PERIOD][2].raw = -3
        sdo[od.CYCLE_PERIOD].raw = 1000
        sdo[od.QUICK_STOP_OPTION].raw = od.QUICK_STOP_THEN_DISABLE
        sdo[od.HEARTBEAT_TIME].raw = self.plant.heartbeat_ms
        node_id = entry.node_id
        for comm, mapping, cob_id, layout in (
                (od.RPDO1_COMM, od.RPDO1_MAP, 0x200 + node_id, od.RPDO1),
                (od.TPDO1_COMM, od.TPDO1_MAP, 0x180 + node_id, od.TPDO1),
                (od.TPDO2_COMM, od.TPDO2_MAP, 0x280 + node_id, od.TPDO2)):
            sdo[comm][1].raw = cob_id | 0x80000000  # invalid while being mapped
            sdo[mapping][0].raw = 0
            for k, (index, bits) in enumerate(layout, start=1):
                sdo[mapping][k].raw = od.mapping_entry(index, bits)
            sdo[mapping][0].raw = len(layout)
            sdo[comm][2].raw = 1  # synchronous, every SYNC
            sdo[comm][1].raw = cob_id
        if sdo[od.MODES_DISPLAY].raw != od.CYCLIC_SYNCHRONOUS_TORQUE:
            raise DriveError(self._fail(DriveFault(
                faults.CONFIGURATION, f"{entry.name} does not display cyclic synchronous "
                "torque (0x6061 = 10) after 0x6060 was set", entry.node_id)))

    # -- the cycle ------------------------------------------------------------------------------

    def sync(self, bringing_up: bool = False) -> Feedback:
        """SYNC, then every drive's TPDOs (waiting up to ``pdo_timeout_ms``); the
        measurement and the first fault seen (see the module docstring)."""
        with self._arrived:
            for entry in self._nodes:
                entry.tpdo1 = entry.tpdo2 = None
        self._sync_at = time.perf_counter()
        try:
            self.network.sync.transmit()
        except can.CanError as exc:
            self._fail(DriveFault(faults.BUS_OFF, f"bus-off: SYNC could not be sent ({exc})"))
        deadline = time.monotonic() + self.plant.pdo_timeout_ms / 1000.0
        with self._arrived:
            while not all(e.tpdo1 and e.tpdo2 for e in self._nodes):
                left = deadline - time.monotonic()
                if left <= 0 or not self._arrived.wait(left):
                    break
            arrived = [(e.tpdo1, e.tpdo2) for e in self._nodes]
        elapsed = time.perf_counter() - self._sync_at
        for entry, (tpdo1, tpdo2) in zip(self._nodes, arrived, strict=True):
            if tpdo1 is not None:
                entry.status, entry.position, entry.torque = tpdo1
            if tpdo2 is not None:
                entry.velocity, entry.inputs = tpdo2
            entry.missing = 0 if tpdo1 and tpdo2 else entry.missing + 1
        complete = all(t1 and t2 for t1, t2 in arrived)
        self._check(bringing_up)
        u = self.units
        return Feedback(
            q_rad=np.array([u[e.joint].position_rad(e.position) for e in self._nodes]),
            dq_rad_s=np.array([u[e.joint].velocity_rad_s(e.velocity) for e in self._nodes]),
            tau_nm=np.array([u[e.joint].torque_nm(e.torque) for e in self._nodes]),
            states=tuple(od.state_of(e.status) for e in self._nodes), complete=complete,
            sync_to_tpdo_s=elapsed, fault=self.fault)

    def command(self, u_nm: np.ndarray, command: Command = Command.ENABLE_OPERATION) -> None:
        """Each drive's RPDO1: the controlword ``command`` and target torque ``u_nm[j]``
        (N·m at the joint, to thousandths of the rated torque), applied at the next SYNC."""
        self._send(u_nm, [int(command)] * len(self._nodes))
        self.round_trip_s = time.perf_counter() - self._sync_at

    def _send(self, u_nm: np.ndarray, controlwords: list[int]) -> None:
        try:
            for entry, u, word in zip(self._nodes, u_nm, controlwords, strict=True):
                permille = self.units[entry.joint].torque_permille(float(u))
                self.network.send_message(0x200 + entry.node_id,
                                          struct.pack("<Hh", word, permille))
        except can.CanError as exc:
            self._fail(DriveFault(faults.BUS_OFF, f"bus-off: RPDO could not be sent ({exc})"))

    def _check(self, bringing_up: bool) -> None:
        """The faults of the module docstring, the first one kept."""
        notifier = self.network.notifier
        if notifier is not None and notifier.exception is not None:
            self._fail(DriveFault(faults.BUS_OFF, f"bus-off: {notifier.exception}"))
        now = time.monotonic()
        for entry in self._nodes:
            if entry.emcy is not None and not bringing_up:
                self._fail(DriveFault(faults.EMCY, f"EMCY from {entry.name}: "
                                      f"{od.describe_emcy(*entry.emcy)}", entry.node_id))
            silent = None if entry.heartbeat_at is None else now - entry.heartbeat_at
            if (entry.missing and silent is not None
                    and silent > 3 * self._heartbeat_s):
                self._fail(DriveFault(faults.HEARTBEAT_LOST, f"heartbeat of {entry.name} "
                                      f"lost: none for {silent:.2f} s, more than 3 periods "
                                      f"of {self._heartbeat_s:g} s", entry.node_id))
            elif (entry.missing >= self.plant.pdo_missing_cycles and silent is not None
                  and silent <= 1.5 * self._heartbeat_s):
                self._fail(DriveFault(faults.PDO_MISSING, f"TPDOs of {entry.name} missing "
                                      f"for {entry.missing} SYNC cycles (at most "
                                      f"{self.plant.pdo_missing_cycles - 1} allowed) while "
                                      "its heartbeat goes on", entry.node_id))
            if bringing_up or entry.missing:
                continue
            state = od.state_of(entry.status)
            if state is not State.OPERATION_ENABLED:
                self._fail(DriveFault(faults.LEFT_OPERATION_ENABLED, f"{entry.name} left "
                                      f"Operation enabled: it reports {state.label} "
                                      f"(statusword 0x{entry.status:04X})", entry.node_id))
            if entry.inputs & od.EMERGENCY_STOP_INPUT:
                self._fail(DriveFault(faults.EMERGENCY_STOP_INPUT,
                                      faults.EMERGENCY_STOP_REASON, entry.node_id,
                                      urgent=False))

    # -- stopping -------------------------------------------------------------------------------

    def stop(self, timeout_s: float = 5.0) -> tuple[State, ...]:
        """Quick stop (transition 11; the drives ramp down and disable themselves,
        transition 12), SYNC cycles until every drive answering is out of Operation
        enabled and Quick stop active, then Disable voltage on each by SDO. Returns the
        states last reported."""
        deadline = time.monotonic() + timeout_s
        states: tuple[State, ...] = ()
        while time.monotonic() < deadline:
            self._send(np.zeros(len(self._nodes)), [int(Command.QUICK_STOP)] * len(self._nodes))
            feedback = self.sync(bringing_up=True)
            states = feedback.states
            answering = [s for e, s in zip(self._nodes, states, strict=True) if not e.missing]
            if not any(s in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE,
                             State.FAULT_REACTION_ACTIVE) for s in answering):
                break
            if not answering and time.monotonic() > deadline - timeout_s / 2:
                break
        for entry in self._nodes:
            with contextlib.suppress(canopen.SdoAbortedError, canopen.SdoCommunicationError,
                                     can.CanError):
                entry.node.sdo[od.CONTROLWORD].raw = int(Command.DISABLE_VOLTAGE)
        return states

    def close(self) -> None:
        with contextlib.suppress(Exception):  # the bus may be gone already
            self.network.disconnect()

    def __enter__(self) -> DriveMaster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _ErrorFrames(can.Listener):
    """Bus-off from the CAN controller's error frames (SocketCAN's ``CAN_ERR_BUSOFF``)."""

    def __init__(self, master: DriveMaster) -> None:
        self.master = master

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame and msg.arbitration_id & CAN_ERR_BUSOFF:
            self.master._fail(DriveFault(faults.BUS_OFF, "bus-off: the CAN controller "
                                         "left the bus (error frame)"))

    def on_error(self, exc: Exception) -> None:
        self.master._fail(DriveFault(faults.BUS_OFF, f"bus-off: {exc}"))


def _open(plant: CanopenPlant) -> can.BusABC:
    if plant.bus.interface == "hub":
        from rehab_app.drives.bus import open_bus

        return open_bus(plant.bus.port, plant.bus.host, plant.bus.channel, "plant.bus.")
    return can.Bus(interface="socketcan", channel=plant.bus.channel)

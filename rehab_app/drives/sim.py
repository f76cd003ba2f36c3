"""Simulated CiA 402 drives, one per joint, serving the project's arm (``rehab-app
drive-sim``).

Each joint is a canopen ``LocalNode`` with the object dictionary of
:data:`rehab_app.drives.cia402.EDS` on one CAN bus; the arm is the project's own
Pinocchio plant (:class:`rehab_app.engine.plant.SimulatedArms`, stepped open loop by its
:meth:`~rehab_app.engine.plant.SimulatedArms.apply`: the drives' saturation, the
patient's torque, the end stops). On power-up each drive is in Switch on disabled
(transitions 0, 1), sends its boot-up message and enters NMT pre-operational, producing
its heartbeat (0x1017). The master configures it by SDO and drives its CiA 402 state
machine (:func:`rehab_app.drives.cia402.transition`) through the controlword.

Cyclic synchronous torque, in NMT operational: RPDO1 (controlword, target torque) is
latched as it arrives; on each SYNC the arm takes one step of ``plant.dt_s`` with every
joint's torque — the target torque in Operation enabled (mode 10), the quick stop ramp
(a damped hold of where the ramp began, within the joint's effort limit: the
velocity loop of a real drive's quick stop) in Quick stop active and Fault
reaction active — and each drive answers with TPDO1 and TPDO2, the state at the end of
that step. The simulated time advances with SYNC only: the drives wait for the master.
The ramp ends when the joint is slower than :data:`REST_SPEED_RAD_S` (or after
:data:`RAMP_MAX_S`): the holding brake engages and the drive goes to Switch on disabled
(transition 12, quick stop option code 2) or Fault (14). In every other state the power
stage gives no torque and the brake holds the joint where it is.
A master starting a session (NMT enter pre-operational while no drive is powered) finds
the arm placed at the session's start posture, at rest.

Tests inject faults and read the simulation's true state over the bus, by SDO:

* 0x2001 fault injection: sub 1 raises an EMCY with the code written (the drive goes
  to Fault reaction active, then Fault, 0x603F and 0x1001 set); sub 2 drops the next N
  TPDO cycles; sub 3 = 1 leaves Operation enabled (an internal disable: Switch on
  disabled); sub 4 = 1 / 0 presses / releases the device's e-stop button (0x60FD bit
  16; the drive only reports it: acting on it is the master's).
* Both are read and written on a second SDO channel, requests on COB-ID
  :data:`OBSERVER_SDO_RX` + node id and answers on :data:`OBSERVER_SDO_TX` + node id,
  so that an observer never shares the master's (one client per SDO channel, CiA 301);
  :func:`observer_sdo` is its client. Those COB-IDs are the default SDO channel of
  nodes 0x41–0x7F: the simulated drives' node ids stay below 0x40.
* 0x2000 simulation state (read-only): sub 1 joint position (rad), sub 2 joint
  velocity (rad/s), sub 3 steps simulated, sub 4 holding brake engaged, sub 5 torque
  applied over the last step (mN·m).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import canopen
import numpy as np
from canopen.sdo import SdoAbortedError, SdoClient, SdoServer

from rehab_app.drives import cia402 as od
from rehab_app.drives.cia402 import JointUnits, State
from rehab_app.drives.config import CanopenPlant
from rehab_app.engine.plant import SimulatedArms
from rehab_app.protocols import Session

REST_SPEED_RAD_S = 0.02
"""The quick stop ramp ends (brake engaged) below this speed."""
RAMP_MAX_S = 2.0
"""The brake engages after this long on the ramp whatever the speed."""
RAMP_DAMPING_S = 1.0
"""The ramp's damping: the joint's full effort limit at this many rad/s."""
RAMP_STIFFNESS_RAD = 0.1
"""The ramp's stiffness, towards where it started: the full effort limit this far away
(it holds the joint against gravity while it slows down)."""
SDO_OUT_OF_RANGE = 0x06090030
OBSERVER_SDO_RX = 0x640
OBSERVER_SDO_TX = 0x5C0
POWERED = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE)


class _Drive:
    """One joint's drive: its node, CiA 402 state and latched cyclic data."""

    def __init__(self, node: canopen.LocalNode, index: int, units: JointUnits,
                 effort_nm: float) -> None:
        self.node, self.index, self.units, self.effort_nm = node, index, units, effort_nm
        self.node_id = int(node.id or 0)
        self.state = State.SWITCH_ON_DISABLED
        self.controlword = 0
        self.target_permille = 0
        self.mode = 0
        self.inputs = 0
        self.error_code = 0
        self.error_register = 0
        self.drop_cycles = 0
        self.ramp_steps = 0
        self.u_applied_nm = 0.0
        self.operational = False
        self.rpdo: list[canopen.objectdictionary.ODVariable] = []
        self.tpdos: list[tuple[int | None, list[canopen.objectdictionary.ODVariable]]] = []

    def mapping(self, index: int) -> list[canopen.objectdictionary.ODVariable]:
        """The objects a PDO mapping record (0x1600, 0x1A00…) lists, as configured now."""
        count = self.node.get_data(index, 0)[0]
        entries = [struct.unpack("<I", self.node.get_data(index, k))[0]
                   for k in range(1, count + 1)]
        found = [self.node.object_dictionary.get_variable(e >> 16, e >> 8 & 0xFF)
                 for e in entries]
        return [var for var in found if var is not None]

    def cob_id(self, comm: int) -> int | None:
        """A PDO's COB-ID (0x1400/0x1800 sub 1), None while bit 31 marks it invalid."""
        value = struct.unpack("<I", self.node.get_data(comm, 1))[0]
        return None if value & 0x80000000 else value & 0x7FF


class DriveSimulator:
    """The drives of one arm on ``network`` (see the module docstring).

    Args:
        network: A connected canopen network (its notifier thread runs every callback).
        plant: The device profile's CANopen section: node ids, units, heartbeat.
        session: The session whose arm, patient and start posture are simulated.
    """

    def __init__(self, network: canopen.Network, plant: CanopenPlant, session: Session) -> None:
        self.network = network
        self.arms = SimulatedArms([session])
        self.arms.apply(np.zeros((1, 2)))  # compiles the kernels before the first SYNC
        self.arms.reset()
        self.dt_s = self.arms.dt_s
        effort = [j.effort_limit_nm for j in self.arms.arms[0].exoskeleton.joints]
        self.q, self.dq = (a[0].copy() for a in self.arms.true_state())
        self.brake_q = self.q.copy()
        self.steps = 0
        self.drives: list[_Drive] = []
        for index, config in enumerate(plant.joints):
            node = canopen.LocalNode(config.node_id, str(od.EDS))
            network.add_node(node)
            drive = _Drive(node, index, config.units, effort[index])
            self.drives.append(drive)
            node.data_store.setdefault(od.IDENTITY, {})[4] = struct.pack("<I", config.node_id)
            node.data_store[od.ENCODER_RESOLUTION] = {
                1: struct.pack("<I", config.counts_per_revolution), 2: struct.pack("<I", 1)}
            ratio = config.gear_ratio.as_integer_ratio()
            node.data_store[od.GEAR_RATIO] = {1: struct.pack("<I", ratio[0]),
                                              2: struct.pack("<I", ratio[1])}
            node.data_store[od.RATED_TORQUE] = {
                0: struct.pack("<I", round(config.rated_torque_nm * 1000))}
            node.data_store[od.HEARTBEAT_TIME] = {0: struct.pack("<H", plant.heartbeat_ms)}
            observer = SdoServer(OBSERVER_SDO_RX + config.node_id,
                                 OBSERVER_SDO_TX + config.node_id, node)
            observer.network = network
            network.subscribe(observer.rx_cobid, observer.on_request)
            node.add_read_callback(self._reader(drive))
            node.add_write_callback(self._writer(drive))
            network.subscribe(0x200 + config.node_id, self._rpdo_handler(drive))
        network.subscribe(0x80, self._on_sync)
        network.subscribe(0x000, self._on_nmt)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """NMT enter pre-operational (a master starting a session) while no drive is
        powered: the arm is placed at the session's start posture, at rest, as a
        therapist would between two sessions."""
        ours = {0, *(d.node_id for d in self.drives)}
        if len(data) < 2 or data[0] != 0x80 or data[1] not in ours:
            return
        if not any(d.state in POWERED for d in self.drives):
            self.arms.reset()
            self.q, self.dq = (a[0].copy() for a in self.arms.true_state())
            self.brake_q = self.q.copy()

    def power_up(self) -> None:
        """Boot-up message and NMT pre-operational for every drive (heartbeat starts)."""
        for drive in self.drives:
            self.network.send_message(0x700 + drive.node_id, b"\x00")
            drive.node.nmt.send_command(0x80)

    def shutdown(self) -> None:
        for drive in self.drives:
            drive.node.nmt.stop_heartbeat()

    # -- object access ------------------------------------------------------------------------

    def _reader(self, drive: _Drive) -> Callable[..., Any]:
        def read(index: int, subindex: int, od: Any) -> Any:
            return self._value(drive, index, subindex)
        return read

    def _value(self, drive: _Drive, index: int, subindex: int = 0) -> Any:
        j, units = drive.index, drive.units
        live: dict[tuple[int, int], Any] = {
            (od.STATUSWORD, 0): drive.state.statusword,
            (od.CONTROLWORD, 0): drive.controlword,
            (od.MODES_OF_OPERATION, 0): drive.mode,
            (od.MODES_DISPLAY, 0): drive.mode,
            (od.POSITION_ACTUAL, 0): units.position_counts(self.q[j]),
            (od.VELOCITY_ACTUAL, 0): units.velocity_counts(self.dq[j]),
            (od.TARGET_TORQUE, 0): drive.target_permille,
            (od.TORQUE_ACTUAL, 0): units.torque_permille(drive.u_applied_nm),
            (od.DIGITAL_INPUTS, 0): drive.inputs,
            (od.ERROR_CODE, 0): drive.error_code,
            (od.ERROR_REGISTER, 0): drive.error_register,
            (od.SIM_STATE, 1): float(self.q[j]),
            (od.SIM_STATE, 2): float(self.dq[j]),
            (od.SIM_STATE, 3): self.steps & 0xFFFFFFFF,
            (od.SIM_STATE, 4): int(drive.state not in POWERED),
            (od.SIM_STATE, 5): round(drive.u_applied_nm * 1000),
        }
        return live.get((index, subindex))

    def _writer(self, drive: _Drive) -> Callable[..., None]:
        def write(index: int, subindex: int, od: Any, data: bytes) -> None:
            self._write(drive, index, subindex, od.decode_raw(data))
        return write

    def _write(self, drive: _Drive, index: int, subindex: int, value: Any) -> None:
        if index == od.CONTROLWORD:
            self._controlword(drive, value)
        elif index == od.TARGET_TORQUE:
            drive.target_permille = value
        elif index == od.MODES_OF_OPERATION:
            if value not in (0, od.CYCLIC_SYNCHRONOUS_TORQUE):
                raise SdoAbortedError(SDO_OUT_OF_RANGE)  # only CST is simulated
            drive.mode = value
        elif index == od.FAULT_INJECTION:
            if subindex == 1 and value:
                self._fault(drive, value)
            elif subindex == 2:
                drive.drop_cycles = value
            elif subindex == 3 and value and drive.state is State.OPERATION_ENABLED:
                self._enter(drive, State.SWITCH_ON_DISABLED)
            elif subindex == 4:
                bit = od.EMERGENCY_STOP_INPUT
                drive.inputs = drive.inputs | bit if value else drive.inputs & ~bit

    # -- the state machine ----------------------------------------------------------------------

    def _controlword(self, drive: _Drive, controlword: int) -> None:
        option = int.from_bytes(drive.node.get_data(od.QUICK_STOP_OPTION, 0), "little",
                                signed=True)
        state, number = od.transition(drive.state, controlword, drive.controlword, option)
        drive.controlword = controlword
        if number == 15:  # fault reset: the error is gone
            drive.error_code = drive.error_register = 0
            drive.node.emcy.reset()
        if number:
            self._enter(drive, state)

    def _enter(self, drive: _Drive, state: State) -> None:
        was_powered = drive.state in POWERED
        drive.state = state
        if state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            drive.ramp_steps = 0
            self.brake_q[drive.index] = self.q[drive.index]  # the ramp holds from here
        if was_powered and state not in POWERED:
            self.brake_q[drive.index] = self.q[drive.index]  # the brake holds it here
            self.dq[drive.index] = 0.0
        elif not was_powered and state in POWERED:
            self.brake_q[drive.index] = self.q[drive.index]

    def _fault(self, drive: _Drive, code: int) -> None:
        """A drive error (transition 13): EMCY, 0x603F, 0x1001, then Fault (14)."""
        drive.error_code = code
        drive.error_register = 0x01 | {0x2: 0x02, 0x3: 0x04, 0x4: 0x08,
                                       0x8: 0x10}.get(code >> 12, 0x80)
        drive.node.emcy.send(code, drive.error_register)
        if drive.state in POWERED:
            self._enter(drive, State.FAULT_REACTION_ACTIVE)
        else:
            self._enter(drive, State.FAULT)

    # -- the cyclic exchange --------------------------------------------------------------------

    def _rpdo_handler(self, drive: _Drive) -> Callable[[int, bytearray, float], None]:
        def on_rpdo(can_id: int, data: bytearray, timestamp: float) -> None:
            if drive.node.nmt.state != "OPERATIONAL" or drive.cob_id(od.RPDO1_COMM) != can_id:
                return
            if not drive.operational:
                self._start_pdos(drive)
            offset = 0
            for var in drive.rpdo:
                size = len(var) // 8
                self._write(drive, var.index, var.subindex,
                            var.decode_raw(bytes(data[offset:offset + size])))
                offset += size
        return on_rpdo

    def _start_pdos(self, drive: _Drive) -> None:
        """The PDO mapping as the master configured it (read on entering operational)."""
        drive.rpdo = drive.mapping(od.RPDO1_MAP)
        drive.tpdos = [(drive.cob_id(comm), drive.mapping(mapping))
                       for comm, mapping in ((od.TPDO1_COMM, od.TPDO1_MAP),
                                             (od.TPDO2_COMM, od.TPDO2_MAP))]
        drive.operational = True

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        drives = [d for d in self.drives if d.node.nmt.state == "OPERATIONAL"]
        for drive in self.drives:
            if drive not in drives:
                drive.operational = False
            elif not drive.operational:
                self._start_pdos(drive)
        if not drives:
            return
        self._step()
        frames = []
        for drive in drives:
            if drive.drop_cycles > 0:
                drive.drop_cycles -= 1
                continue
            for cob_id, variables in drive.tpdos:
                if cob_id is not None:
                    frames.append((cob_id, b"".join(
                        var.encode_raw(self._value(drive, var.index, var.subindex))
                        for var in variables)))
        send_frames = getattr(self.network.bus, "send_frames", None)
        if send_frames is not None:  # our hub's bus: one write for them all
            with self.network.send_lock:
                send_frames(frames)
        else:
            for cob_id, payload in frames:
                self.network.send_message(cob_id, payload)

    def _torque(self, drive: _Drive) -> float:
        j = drive.index
        if drive.state is State.OPERATION_ENABLED:
            if drive.mode != od.CYCLIC_SYNCHRONOUS_TORQUE:
                return 0.0
            return drive.units.torque_nm(drive.target_permille)
        if drive.state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            limit = drive.effort_nm
            u = -limit * ((self.q[j] - self.brake_q[j]) / RAMP_STIFFNESS_RAD
                          + self.dq[j] / RAMP_DAMPING_S)
            return max(-limit, min(limit, u))
        return 0.0

    def _step(self) -> None:
        """One step of the arm with every powered drive's torque; braked joints held."""
        if not any(d.state in POWERED for d in self.drives):
            for drive in self.drives:
                drive.u_applied_nm = 0.0
            return
        u = np.array([[self._torque(d) for d in self.drives]])
        applied = self.arms.apply(u)[0]
        q, dq = (a[0] for a in self.arms.true_state())
        held = False
        for drive in self.drives:
            j = drive.index
            drive.u_applied_nm = float(applied[j]) if drive.state in POWERED else 0.0
            if drive.state not in POWERED:
                q[j], dq[j], held = self.brake_q[j], 0.0, True
        if held:
            self.arms.set_state(q[None, :], dq[None, :])
        self.q, self.dq = q.copy(), dq.copy()
        self.steps += 1
        for drive in self.drives:
            if drive.state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
                drive.ramp_steps += 1
                if (abs(self.dq[drive.index]) < REST_SPEED_RAD_S
                        or drive.ramp_steps * self.dt_s >= RAMP_MAX_S):
                    end = (State.FAULT if drive.state is State.FAULT_REACTION_ACTIVE
                           else State.SWITCH_ON_DISABLED)  # transitions 14, 12
                    self._enter(drive, end)


def observer_sdo(network: canopen.Network, node_id: int) -> SdoClient:
    """An SDO client on a simulated drive's observer channel (module docstring):
    ``observer_sdo(network, 1)[0x2000][1].raw`` is joint 1's true position."""
    client = SdoClient(OBSERVER_SDO_RX + node_id, OBSERVER_SDO_TX + node_id,
                       canopen.import_od(str(od.EDS), node_id))
    client.network = network
    network.subscribe(client.tx_cobid, client.on_response)
    return client


__all__ = ["DriveSimulator", "observer_sdo"]

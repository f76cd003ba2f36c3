"""The CiA 402 drive profile as this project uses it: objects, state machine and units.

Object dictionary (:data:`EDS`, ``cia402.eds`` beside this module) — CiA 301
communication objects 0x1000 device type, 0x1001 error register, 0x1005 COB-ID SYNC,
0x1006 communication cycle period, 0x1017 producer heartbeat time, 0x1018 identity,
0x1400/0x1600 RPDO1 communication/mapping, 0x1800/0x1A00 TPDO1 and 0x1801/0x1A01 TPDO2;
CiA 402 objects 0x603F error code, 0x6040 controlword, 0x6041 statusword, 0x605A quick
stop option code, 0x6060/0x6061 modes of operation (display), 0x6064 position actual
value, 0x606C velocity actual value, 0x6071 target torque, 0x6076 motor rated torque,
0x6077 torque actual value, 0x608F position encoder resolution, 0x6091 gear ratio,
0x60C2 interpolation time period, 0x60FD digital inputs. 0x2000 (simulation state) and
0x2001 (fault injection) are the simulated drive's own (manufacturer-specific range).

The cyclic exchange (cyclic synchronous torque, mode 10; transmission type 1: on every
SYNC): RPDO1 = controlword (16 bit), target torque (16); TPDO1 = statusword (16),
position actual value (32), torque actual value (16); TPDO2 = velocity actual value
(32), digital inputs (32). Two TPDOs because the four values asked for plus the inputs
do not fit one 8-byte frame.

Units (:class:`JointUnits`): positions in encoder increments of the motor (0x608F) and
velocities in increments per second, the joint turning once per ``gear_ratio`` motor
turns (0x6091); torques in thousandths of the motor's rated torque (0x6076, mN·m), the
joint's torque being the motor's times the gear ratio.
"""

from __future__ import annotations

import enum
import math
import pathlib
from dataclasses import dataclass

EDS = pathlib.Path(__file__).resolve().parent / "cia402.eds"

DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
COB_ID_SYNC = 0x1005
CYCLE_PERIOD = 0x1006
HEARTBEAT_TIME = 0x1017
IDENTITY = 0x1018
RPDO1_COMM, RPDO1_MAP = 0x1400, 0x1600
TPDO1_COMM, TPDO1_MAP = 0x1800, 0x1A00
TPDO2_COMM, TPDO2_MAP = 0x1801, 0x1A01
SIM_STATE = 0x2000
FAULT_INJECTION = 0x2001
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
RATED_TORQUE = 0x6076
TORQUE_ACTUAL = 0x6077
ENCODER_RESOLUTION = 0x608F
GEAR_RATIO = 0x6091
INTERPOLATION_PERIOD = 0x60C2
DIGITAL_INPUTS = 0x60FD

CYCLIC_SYNCHRONOUS_TORQUE = 10
"""0x6060 value of cyclic synchronous torque mode (CST)."""
QUICK_STOP_THEN_DISABLE = 2
"""0x605A: slow down on the quick stop ramp, then Switch on disabled (transition 12)."""
EMERGENCY_STOP_INPUT = 1 << 16
"""0x60FD bit 16 (the first manufacturer-specific input): the device's e-stop button."""

RPDO1 = ((CONTROLWORD, 16), (TARGET_TORQUE, 16))
TPDO1 = ((STATUSWORD, 16), (POSITION_ACTUAL, 32), (TORQUE_ACTUAL, 16))
TPDO2 = ((VELOCITY_ACTUAL, 32), (DIGITAL_INPUTS, 32))


def mapping_entry(index: int, bits: int, subindex: int = 0) -> int:
    """A PDO mapping entry (0x1600/0x1A00 sub-index ≥ 1): index, sub-index, length."""
    return index << 16 | subindex << 8 | bits


class State(enum.Enum):
    """The CiA 402 power drive system states, with the statusword (0x6041) bits that
    identify each: ``(mask, value)``."""

    NOT_READY_TO_SWITCH_ON = (0x4F, 0x00)
    SWITCH_ON_DISABLED = (0x4F, 0x40)
    READY_TO_SWITCH_ON = (0x6F, 0x21)
    SWITCHED_ON = (0x6F, 0x23)
    OPERATION_ENABLED = (0x6F, 0x27)
    QUICK_STOP_ACTIVE = (0x6F, 0x07)
    FAULT_REACTION_ACTIVE = (0x4F, 0x0F)
    FAULT = (0x4F, 0x08)

    @property
    def label(self) -> str:
        return self.name.replace("_", " ").capitalize()

    @property
    def statusword(self) -> int:
        """The statusword a drive in this state reports (bit 4 "voltage enabled" while
        the power stage is on, bit 9 "remote": controlled over the bus)."""
        powered = self in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
                           State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
        return self.value[1] | (0x10 if powered else 0) | 0x200


def state_of(statusword: int) -> State:
    """The state a statusword reports (CiA 402 table of 0x6041 bits 0–3, 5, 6)."""
    for state in State:
        mask, value = state.value
        if statusword & mask == value:
            return state
    return State.NOT_READY_TO_SWITCH_ON


class Command(enum.IntEnum):
    """Controlword (0x6040) device control commands, bits 0–3 and 7."""

    SHUTDOWN = 0x06  # transitions 2, 6, 8
    SWITCH_ON = 0x07  # transition 3 (and 5: disable operation)
    ENABLE_OPERATION = 0x0F  # transitions 4, 16
    DISABLE_VOLTAGE = 0x00  # transitions 7, 9, 10, 12
    QUICK_STOP = 0x02  # transitions 7, 10, 11
    FAULT_RESET = 0x80  # transition 15, on the rising edge of bit 7


def command_of(controlword: int) -> Command | None:
    """The command a controlword gives (bit 7 high: fault reset), None if none."""
    if controlword & 0x80:
        return Command.FAULT_RESET
    if controlword & 0x02 == 0:
        return Command.DISABLE_VOLTAGE
    if controlword & 0x06 == 0x02:
        return Command.QUICK_STOP
    if controlword & 0x07 == 0x06:
        return Command.SHUTDOWN
    if controlword & 0x0F == 0x07:
        return Command.SWITCH_ON
    if controlword & 0x0F == 0x0F:
        return Command.ENABLE_OPERATION
    return None


_TRANSITIONS: dict[tuple[State, Command], tuple[State, int]] = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 2),
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): (State.SWITCHED_ON, 3),
    (State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 7),
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): (State.SWITCH_ON_DISABLED, 7),
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): (State.OPERATION_ENABLED, 4),
    (State.SWITCHED_ON, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 6),
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 10),
    (State.SWITCHED_ON, Command.QUICK_STOP): (State.SWITCH_ON_DISABLED, 10),
    (State.OPERATION_ENABLED, Command.SWITCH_ON): (State.SWITCHED_ON, 5),
    (State.OPERATION_ENABLED, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 8),
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 9),
    (State.OPERATION_ENABLED, Command.QUICK_STOP): (State.QUICK_STOP_ACTIVE, 11),
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 12),
}
"""The standard's transitions by (state, command): ``(next state, number)``."""


def transition(state: State, controlword: int, previous: int,
               quick_stop_option: int = QUICK_STOP_THEN_DISABLE) -> tuple[State, int]:
    """The drive's side of the state machine: ``(next state, transition number)`` on a
    new controlword (0 if it changes nothing). Fault reset acts on the rising edge of
    bit 7 only (transition 15); Quick stop active is left by Disable voltage
    (transition 12, the drive also takes it itself once stopped, see
    :data:`QUICK_STOP_THEN_DISABLE`) or, for option codes 5–8, Enable operation (16)."""
    command = command_of(controlword)
    if state is State.FAULT:
        if command is Command.FAULT_RESET and not previous & 0x80:
            return State.SWITCH_ON_DISABLED, 15
        return state, 0
    if command is Command.FAULT_RESET or command is None:
        return state, 0
    if (state is State.QUICK_STOP_ACTIVE and command is Command.ENABLE_OPERATION
            and 5 <= quick_stop_option <= 8):
        return State.OPERATION_ENABLED, 16
    return _TRANSITIONS.get((state, command), (state, 0))


def next_command(state: State) -> Command | None:
    """The master's step towards Operation enabled from ``state`` (transitions 2, 3, 4;
    12 out of Quick stop active); None where only the drive or a fault reset can move."""
    return {
        State.SWITCH_ON_DISABLED: Command.SHUTDOWN,
        State.READY_TO_SWITCH_ON: Command.SWITCH_ON,
        State.SWITCHED_ON: Command.ENABLE_OPERATION,
        State.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,
    }.get(state)


EMCY_CLASSES = {
    0x00: "error reset or no error", 0x10: "generic error", 0x20: "current",
    0x21: "current, device input side", 0x22: "current inside the device",
    0x23: "current, device output side", 0x30: "voltage", 0x31: "mains voltage",
    0x32: "voltage inside the device", 0x33: "output voltage", 0x40: "temperature",
    0x41: "ambient temperature", 0x42: "device temperature", 0x50: "device hardware",
    0x60: "device software", 0x61: "internal software", 0x62: "user software",
    0x63: "data set", 0x70: "additional modules", 0x80: "monitoring",
    0x81: "communication", 0x82: "protocol error", 0x90: "external error",
    0xF0: "additional functions", 0xFF: "device specific",
}
ERROR_REGISTER_BITS = ("generic", "current", "voltage", "temperature", "communication",
                       "device profile specific", "reserved", "manufacturer specific")


def describe_emcy(code: int, register: int) -> str:
    """An EMCY's error code (CiA 301 table 21, by its high byte or nibble) and error
    register (0x1001 bits) in words: ``0x4310 (temperature), register 0x09 (generic,
    temperature)``."""
    kind = EMCY_CLASSES.get(code >> 8) or EMCY_CLASSES.get(code >> 12 << 4, "unknown")
    bits = [name for bit, name in enumerate(ERROR_REGISTER_BITS) if register >> bit & 1]
    return f"0x{code:04X} ({kind}), register 0x{register:02X} ({', '.join(bits) or 'none'})"


@dataclass(frozen=True)
class JointUnits:
    """One joint's drive units (see the module docstring).

    Args:
        counts_per_revolution: Encoder increments per motor revolution (0x608F).
        gear_ratio: Motor revolutions per joint revolution (0x6091).
        rated_torque_nm: The motor's rated torque (0x6076), N·m.
    """

    counts_per_revolution: int
    gear_ratio: float
    rated_torque_nm: float

    @property
    def counts_per_rad(self) -> float:
        return self.counts_per_revolution * self.gear_ratio / (2.0 * math.pi)

    @property
    def joint_nm_per_permille(self) -> float:
        """Joint torque of one thousandth of the rated torque, N·m (its resolution)."""
        return self.rated_torque_nm * self.gear_ratio / 1000.0

    def position_rad(self, counts: int) -> float:
        return counts / self.counts_per_rad

    def position_counts(self, q_rad: float) -> int:
        return _int32(round(q_rad * self.counts_per_rad))

    def velocity_rad_s(self, counts_per_s: int) -> float:
        return counts_per_s / self.counts_per_rad

    def velocity_counts(self, dq_rad_s: float) -> int:
        return _int32(round(dq_rad_s * self.counts_per_rad))

    def torque_nm(self, permille: int) -> float:
        """Joint torque of a target or actual torque (0x6071, 0x6077)."""
        return permille * self.joint_nm_per_permille

    def torque_permille(self, u_nm: float) -> int:
        """The nearest 0x6071 value to joint torque ``u_nm`` (saturated to INTEGER16)."""
        if not math.isfinite(u_nm):
            return 0
        return max(-32768, min(32767, round(u_nm / self.joint_nm_per_permille)))


def _int32(value: int) -> int:
    return max(-(1 << 31), min((1 << 31) - 1, value))

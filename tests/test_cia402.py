"""The CiA 402 object dictionary shipped with the package, its state machine and units."""

from __future__ import annotations

import math
import tomllib

import canopen
import pytest
from canopen.objectdictionary import datatypes as dt
from hypothesis import given
from hypothesis import strategies as st

from rehab_app.drives import cia402
from rehab_app.drives.cia402 import Command, JointUnits, State, transition
from tests.conftest import REPO

OBJECTS = {  # index: (data type, PDO-mappable) of every object the drives use
    0x1000: (dt.UNSIGNED32, False), 0x1001: (dt.UNSIGNED8, False),
    0x1005: (dt.UNSIGNED32, False), 0x1006: (dt.UNSIGNED32, False),
    0x1017: (dt.UNSIGNED16, False), 0x603F: (dt.UNSIGNED16, False),
    0x6040: (dt.UNSIGNED16, True), 0x6041: (dt.UNSIGNED16, True),
    0x605A: (dt.INTEGER16, False), 0x6060: (dt.INTEGER8, True),
    0x6061: (dt.INTEGER8, True), 0x6064: (dt.INTEGER32, True),
    0x606C: (dt.INTEGER32, True), 0x6071: (dt.INTEGER16, True),
    0x6076: (dt.UNSIGNED32, False), 0x6077: (dt.INTEGER16, True),
    0x60FD: (dt.UNSIGNED32, True),
}


@pytest.fixture(scope="module")
def od():
    return canopen.import_od(str(cia402.EDS), node_id=3)


def test_the_eds_loads_with_canopen_and_holds_every_object_used(od):
    for index, (data_type, mappable) in OBJECTS.items():
        assert od[index].data_type == data_type, hex(index)
        assert od[index].pdo_mappable == mappable, hex(index)
    for record in (0x1018, 0x1400, 0x1600, 0x1800, 0x1801, 0x1A00, 0x1A01, 0x608F, 0x6091,
                   0x60C2, 0x2000, 0x2001):
        assert isinstance(od[record], canopen.objectdictionary.ODRecord), hex(record)
    assert od[0x1000].default & 0xFFFF == 402  # the device profile number
    assert od[0x60C2][1].default == 1 and od[0x60C2][2].default == -3  # 1·10⁻³ s
    assert od[0x6060].default == 0  # no mode until the master sets one


def test_the_pdos_cob_ids_follow_the_node_id_and_the_default_mapping_is_the_documented_one(od):
    assert od[0x1400][1].default == 0x203
    assert od[0x1800][1].default == 0x183 and od[0x1801][1].default == 0x283
    for index, layout in ((0x1600, cia402.RPDO1), (0x1A00, cia402.TPDO1),
                          (0x1A01, cia402.TPDO2)):
        entries = [od[index][k].default for k in range(1, od[index][0].default + 1)]
        assert entries == [cia402.mapping_entry(i, bits) for i, bits in layout]
        assert sum(bits for _, bits in layout) <= 64  # one CAN frame
        for i, bits in layout:
            assert len(od[i]) == bits


def test_the_eds_is_package_data():
    config = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "cia402.eds" in config["tool"]["setuptools"]["package-data"]["rehab_app.drives"]


@pytest.mark.parametrize("state", list(State))
def test_each_states_statusword_reads_back_as_that_state(state):
    assert cia402.state_of(state.statusword) is state


@pytest.mark.parametrize(("start", "command", "end", "number"), [
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN, State.READY_TO_SWITCH_ON, 2),
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON, State.SWITCHED_ON, 3),
    (State.SWITCHED_ON, Command.ENABLE_OPERATION, State.OPERATION_ENABLED, 4),
    (State.OPERATION_ENABLED, Command.SWITCH_ON, State.SWITCHED_ON, 5),
    (State.SWITCHED_ON, Command.SHUTDOWN, State.READY_TO_SWITCH_ON, 6),
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP, State.SWITCH_ON_DISABLED, 7),
    (State.OPERATION_ENABLED, Command.SHUTDOWN, State.READY_TO_SWITCH_ON, 8),
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, 9),
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, 10),
    (State.OPERATION_ENABLED, Command.QUICK_STOP, State.QUICK_STOP_ACTIVE, 11),
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, 12),
    (State.FAULT, Command.FAULT_RESET, State.SWITCH_ON_DISABLED, 15),
])
def test_the_drives_state_machine_takes_the_standards_transitions(start, command, end,
                                                                  number):
    assert transition(start, int(command) | 0x0100, 0) == (end, number)  # bit 8: halt, ignored


def test_nothing_jumps_straight_to_operation_enabled_and_fault_reset_needs_a_rising_edge():
    assert transition(State.SWITCH_ON_DISABLED, Command.ENABLE_OPERATION, 0) == \
        (State.SWITCH_ON_DISABLED, 0)
    assert transition(State.FAULT, Command.FAULT_RESET, Command.FAULT_RESET) == (State.FAULT, 0)
    assert transition(State.FAULT, Command.ENABLE_OPERATION, 0) == (State.FAULT, 0)
    assert transition(State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION, 0) == \
        (State.QUICK_STOP_ACTIVE, 0)  # option code 2: only through Switch on disabled
    assert transition(State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION, 0, 6) == \
        (State.OPERATION_ENABLED, 16)


def test_the_masters_commands_lead_from_switch_on_disabled_to_operation_enabled():
    state, path = State.SWITCH_ON_DISABLED, []
    while state is not State.OPERATION_ENABLED:
        command = cia402.next_command(state)
        assert command is not None
        state, number = transition(state, command, 0)
        path.append(number)
    assert path == [2, 3, 4]
    assert cia402.next_command(State.FAULT) is None


def test_an_emcy_is_described_by_its_code_and_register():
    assert cia402.describe_emcy(0x4310, 0x09) == \
        "0x4310 (temperature), register 0x09 (generic, temperature)"
    assert "communication" in cia402.describe_emcy(0x8130, 0x11)
    assert "unknown" not in cia402.describe_emcy(0xFF01, 0x80)


UNITS = JointUnits(counts_per_revolution=4096, gear_ratio=100.0, rated_torque_nm=0.4)


@given(st.floats(-math.pi, math.pi))
def test_positions_and_velocities_round_trip_within_half_a_count(q):
    half = 0.5 / UNITS.counts_per_rad
    assert abs(UNITS.position_rad(UNITS.position_counts(q)) - q) <= half + 1e-15
    assert abs(UNITS.velocity_rad_s(UNITS.velocity_counts(q)) - q) <= half + 1e-15


@given(st.floats(-40.0, 40.0))
def test_torques_round_trip_within_half_a_thousandth_of_the_rated_torque(u):
    assert abs(UNITS.torque_nm(UNITS.torque_permille(u)) - u) <= \
        0.5 * UNITS.joint_nm_per_permille + 1e-12


def test_torque_per_mille_is_of_the_motors_rated_torque_times_the_gear_ratio():
    assert UNITS.torque_permille(40.0) == 1000  # 0.4 N·m × 100 at the joint
    assert UNITS.torque_permille(1e9) == 32767 and UNITS.torque_permille(math.nan) == 0

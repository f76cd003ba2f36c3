"""The CANopen master against ``rehab-app drive-sim`` as a real child process: bring-up,
the cyclic exchange, every device fault named, and the quick stop that ends each."""

from __future__ import annotations

import json
import math
import os
import signal
import time

import can
import canopen
import numpy as np
import pytest

from rehab_app.drives import cia402 as od
from rehab_app.drives import faults
from rehab_app.drives.bus import open_bus
from rehab_app.drives.cia402 import State
from rehab_app.drives.config import CanopenPlant
from rehab_app.drives.faults import DriveError
from rehab_app.drives.master import DriveMaster
from rehab_app.drives.sim import observer_sdo
from tests.drive_rigs import drives, start_drive_sim, stop

pytestmark = pytest.mark.slow
# Generous for a loaded machine: a cycle may wait long for its TPDOs, and a few may
# come late before that is a fault.
TIMING = {"pdo_timeout_ms": 200.0, "pdo_missing_cycles": 5}


def plant_of(rig: dict) -> CanopenPlant:
    return CanopenPlant.model_validate_json(
        json.dumps(json.loads(rig["profile"].read_text())["plant"]))


class BusEnd(can.Listener):
    """The hub going away, in tests that stop it, is no thread's traceback."""

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def on_error(self, exc: Exception) -> None:
        pass


class Observer:
    """The drive side's true state, read over the bus (0x2000, 0x6041) by SDO."""

    def __init__(self, port: int) -> None:
        self.network = canopen.Network(open_bus(port))
        self.network.listeners.append(BusEnd())
        self.network.connect()
        self.sdo = {i: observer_sdo(self.network, i) for i in (1, 2)}

    def sim(self, node_id: int, sub: int):
        return self.sdo[node_id][od.SIM_STATE][sub].raw

    def state(self, node_id: int) -> State:
        return od.state_of(self.sdo[node_id][od.STATUSWORD].raw)

    def inject(self, node_id: int, sub: int, value: int) -> None:
        self.sdo[node_id][od.FAULT_INJECTION][sub].raw = value

    def at_rest(self, timeout_s: float = 20.0) -> bool:
        """Every joint braked and still, as the simulated arm says."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(self.sim(i, 4) == 1 and self.sim(i, 2) == 0.0 for i in (1, 2)):
                return True
            time.sleep(0.1)
        return False

    def close(self) -> None:
        self.network.disconnect()


@pytest.fixture
def rig(tmp_path):
    with drives(tmp_path, **TIMING) as running:
        observer = Observer(running["port"])
        master = DriveMaster(plant_of(running))
        try:
            yield running, master, observer
        finally:
            master.close()
            observer.close()


def run(master: DriveMaster, cycles: int, u: tuple[float, float] = (0.0, 0.0)):
    """``cycles`` SYNC cycles holding torque ``u``; stops at the first fault."""
    feedback = None
    for _ in range(cycles):
        feedback = master.sync()
        if feedback.fault is not None:
            break
        master.command(np.array(u))
    return feedback


def test_the_drives_come_up_in_operation_enabled_and_exchange_1000_cycles(rig):
    _, master, observer = rig
    assert observer.sim(1, 4) == 1  # braked before the master starts
    master.start()
    assert {observer.state(1), observer.state(2)} == {State.OPERATION_ENABLED}
    steps0 = observer.sim(1, 3)
    trips, incomplete = [], 0
    for _ in range(1000):
        feedback = master.sync()
        assert feedback.fault is None
        incomplete += not feedback.complete
        master.command(np.array([0.0, 5.0]))
        trips.append(master.round_trip_s)
    assert incomplete <= 4  # late TPDOs on a loaded machine, never a fault here
    assert observer.sim(1, 3) - steps0 == 1000  # one simulated step per SYNC
    q_true = observer.sim(2, 1)
    counts_per_rad = 4096 * 100 / (2 * math.pi)
    assert abs(feedback.q_rad[1] - q_true) <= 0.5 / counts_per_rad + 1e-12 or \
        not feedback.complete
    assert feedback.states == (State.OPERATION_ENABLED,) * 2
    assert abs(feedback.tau_nm[1] - 5.0) < 0.025  # 5 N·m to thousandths of 25 N·m
    print(f"SYNC → TPDOs → RPDO: median {np.median(trips) * 1e3:.2f} ms, "
          f"95th percentile {np.percentile(trips, 95) * 1e3:.2f} ms")
    states = master.stop()
    assert set(states) == {State.SWITCH_ON_DISABLED}  # quick stop, transition 12
    assert observer.at_rest()


@pytest.mark.parametrize(("injection", "kind", "words"), [
    ((1, 0x4310), faults.EMCY, "EMCY from drive 1 (shoulder): 0x4310 (temperature)"),
    ((3, 1), faults.LEFT_OPERATION_ENABLED, "drive 1 (shoulder) left Operation enabled"),
    ((4, 1), faults.EMERGENCY_STOP_INPUT, faults.EMERGENCY_STOP_REASON),
    ((2, 50), faults.PDO_MISSING, "TPDOs of drive 1 (shoulder) missing"),
])
def test_each_injected_fault_is_named_and_the_quick_stop_brings_the_arm_to_rest(
        rig, injection, kind, words):
    _, master, observer = rig
    master.start()
    assert run(master, 300, (3.0, 2.0)).fault is None
    observer.inject(1, *injection)
    feedback = run(master, 2000, (3.0, 2.0))
    assert feedback.fault is not None and feedback.fault.kind == kind
    assert words in feedback.fault.reason and feedback.fault.node_id == 1
    master.stop()
    assert observer.at_rest()
    assert observer.state(1) in (State.SWITCH_ON_DISABLED, State.FAULT)
    assert observer.state(2) is State.SWITCH_ON_DISABLED


@pytest.mark.parametrize("how", ["kill", "stop"])
def test_a_drive_process_killed_or_stopped_is_a_lost_heartbeat(rig, how):
    running, master, observer = rig
    master.start()
    assert run(master, 200, (2.0, 1.0)).fault is None
    pid = running["sim"].pid
    os.kill(pid, signal.SIGKILL if how == "kill" else signal.SIGSTOP)
    started = time.monotonic()
    feedback = run(master, 500, (2.0, 1.0))
    assert feedback.fault is not None and feedback.fault.kind == faults.HEARTBEAT_LOST
    assert "heartbeat of drive" in feedback.fault.reason
    assert time.monotonic() - started < 30
    master.stop(timeout_s=2.0)
    if how == "stop":  # continued, the drive acts on what the master sent: disabled
        os.kill(pid, signal.SIGCONT)
        assert observer.at_rest()
        assert {observer.state(1), observer.state(2)} == {State.SWITCH_ON_DISABLED}


def test_the_bus_going_away_is_bus_off(tmp_path):
    with drives(tmp_path, **TIMING) as running:
        master = DriveMaster(plant_of(running))
        try:
            master.start()
            stop(running["hub"])
            feedback = run(master, 100)
            assert feedback.fault is not None and feedback.fault.kind == faults.BUS_OFF
            assert feedback.fault.reason.startswith("bus-off")
        finally:
            master.close()


def test_a_drive_in_fault_is_reset_only_when_asked(rig):
    _, master, observer = rig
    observer.inject(2, 1, 0x2310)  # faulted before the master starts
    with pytest.raises(DriveError, match=r"drive 2 \(elbow\) is in Fault.*0x2310"):
        master.start()
    assert observer.sim(1, 3) == observer.sim(2, 3)  # nothing stepped the arm alone
    master.start(fault_reset=True)
    assert {observer.state(1), observer.state(2)} == {State.OPERATION_ENABLED}
    master.stop()


def test_units_the_drive_disagrees_with_are_refused_naming_the_object(tmp_path):
    with drives(tmp_path, **TIMING) as running:
        plant = plant_of(running)
        joints = (plant.joints[0].model_copy(update={"gear_ratio": 120.0}), plant.joints[1])
        master = DriveMaster(plant.model_copy(update={"joints": joints}))
        try:
            with pytest.raises(DriveError, match=r"0x6091 gear ratio is 100 on the drive "
                                                 r"but plant.joints\[0\].gear_ratio is 120"):
                master.start()
        finally:
            master.close()


def test_no_drive_on_the_bus_is_one_line_naming_the_drive(tmp_path):
    with drives(tmp_path, **TIMING) as running:
        stop(running["sim"])
        plant = plant_of(running).model_copy(update={"sdo_timeout_s": 0.3})
        master = DriveMaster(plant)
        try:
            with pytest.raises(DriveError, match=r"drive 1 \(shoulder\) does not answer"):
                master.start()
        finally:
            master.close()
        running["sim"] = start_drive_sim(running["profile"])  # the rig ends it

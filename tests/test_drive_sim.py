"""``rehab-app drive-sim``: simulated CiA 402 drives in their own process, on the CAN hub,
observed from the bus as a master would (SDO, NMT, SYNC, PDOs, heartbeat, EMCY)."""

from __future__ import annotations

import json
import queue
import struct
import subprocess
import sys
import time

import canopen
import pytest

from rehab_app.drives import cia402 as od
from rehab_app.drives.bus import open_bus
from rehab_app.drives.cia402 import State
from tests.drive_rigs import REPO, drives, environment

pytestmark = pytest.mark.slow
UNITS = od.JointUnits(4096, 100.0, 0.4)  # node 1's, as in urdf/canopen-sim.device.json


class Bus:
    """A test's view of the bus: nodes 1 and 2, and every TPDO and EMCY received."""

    def __init__(self, port: int) -> None:
        self.network = canopen.Network(open_bus(port))
        self.network.connect()
        self.nodes = {}
        for node_id in (1, 2):
            node = canopen.RemoteNode(node_id, str(od.EDS))
            self.network.add_node(node)
            self.nodes[node_id] = node
        self.frames: queue.Queue = queue.Queue()
        for can_id in (0x181, 0x281, 0x182, 0x282, 0x81, 0x82):
            self.network.subscribe(can_id, lambda i, d, t: self.frames.put((i, bytes(d))))

    def close(self) -> None:
        self.network.disconnect()

    def sdo(self, node_id: int, index: int, sub: int | None = None):
        obj = self.nodes[node_id].sdo[index]
        return obj.raw if sub is None else obj[sub].raw

    def write(self, node_id: int, index: int, value, sub: int | None = None) -> None:
        obj = self.nodes[node_id].sdo[index]
        (obj if sub is None else obj[sub]).raw = value

    def state(self, node_id: int) -> State:
        return od.state_of(self.sdo(node_id, od.STATUSWORD))

    def cycle(self, torques: dict[int, int] | None = None, controlword: int = 0x0F) -> dict:
        """RPDO1 to each node (controlword, target torque ‰), a SYNC, and the TPDOs and
        EMCYs received within a second: ``{cob_id: data}``."""
        for node_id, permille in (torques or {}).items():
            self.network.send_message(0x200 + node_id, struct.pack("<Hh", controlword, permille))
        self.network.sync.transmit()
        got: dict = {}
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and not {0x181, 0x281, 0x182, 0x282} <= set(got):
            try:
                can_id, data = self.frames.get(timeout=0.05)
            except queue.Empty:
                continue
            got[can_id] = data
        return got

    def enable(self) -> None:
        """Both drives in CST, NMT operational, Operation enabled (transitions 2, 3, 4)."""
        for node_id in (1, 2):
            self.write(node_id, od.MODES_OF_OPERATION, od.CYCLIC_SYNCHRONOUS_TORQUE)
            for command in (od.Command.SHUTDOWN, od.Command.SWITCH_ON,
                            od.Command.ENABLE_OPERATION):
                self.write(node_id, od.CONTROLWORD, int(command))
            assert self.state(node_id) is State.OPERATION_ENABLED
        self.network.nmt.state = "OPERATIONAL"
        time.sleep(0.05)


@pytest.fixture
def rig(tmp_path):
    with drives(tmp_path) as running:
        bus = Bus(running["port"])
        try:
            yield running, bus
        finally:
            bus.close()


def test_the_drives_boot_pre_operational_with_a_heartbeat_and_hold_the_arm(rig):
    _, bus = rig
    beats = []
    bus.nodes[2].nmt.add_heartbeat_callback(beats.append)
    time.sleep(0.5)
    assert len(beats) >= 3 and set(beats) == {127}  # 100 ms, pre-operational
    for node_id in (1, 2):
        assert bus.state(node_id) is State.SWITCH_ON_DISABLED
        assert bus.sdo(node_id, od.SIM_STATE, 4) == 1  # brake engaged
        assert bus.sdo(node_id, od.DEVICE_TYPE) & 0xFFFF == 402
    assert bus.sdo(1, od.RATED_TORQUE) == 400 and bus.sdo(2, od.RATED_TORQUE) == 250
    assert bus.sdo(1, od.ENCODER_RESOLUTION, 1) == 4096
    bus.network.nmt.state = "OPERATIONAL"
    time.sleep(0.05)
    q0 = bus.sdo(1, od.SIM_STATE, 1)
    for _ in range(20):  # SYNCs and torque, but not Operation enabled: nothing moves
        got = bus.cycle({1: 500, 2: 500})
        assert State.SWITCH_ON_DISABLED is od.state_of(struct.unpack_from("<H", got[0x181])[0])
    assert bus.sdo(1, od.SIM_STATE, 1) == q0 and bus.sdo(1, od.SIM_STATE, 3) == 0


def test_each_sync_steps_the_arm_once_with_the_target_torque_and_answers_with_the_tpdos(rig):
    _, bus = rig
    bus.enable()
    q_start = bus.sdo(2, od.SIM_STATE, 1)
    for n in range(200):
        got = bus.cycle({1: 0, 2: 300})  # 0.3 × 0.25 N·m × 100 = 7.5 N·m at the elbow
        status, counts, torque = struct.unpack("<Hih", got[0x182])
        velocity, inputs = struct.unpack("<iI", got[0x282])
        assert od.state_of(status) is State.OPERATION_ENABLED and inputs == 0
        assert torque == 300
    assert bus.sdo(1, od.SIM_STATE, 3) == 200
    q = bus.sdo(2, od.SIM_STATE, 1)
    assert counts == round(q * 4096 * 100 / (2 * 3.141592653589793))
    assert bus.sdo(2, od.SIM_STATE, 5) == 7500  # mN·m applied
    dq = bus.sdo(2, od.SIM_STATE, 2)
    assert abs(velocity / (4096 * 100 / (2 * 3.141592653589793)) - dq) < 1e-4
    assert q != q_start


def test_quick_stop_ramps_the_joint_to_rest_and_the_brake_holds_it(rig):
    _, bus = rig
    bus.enable()
    for _ in range(300):
        bus.cycle({1: 150, 2: 200})
    assert abs(bus.sdo(1, od.SIM_STATE, 2)) > 0.05  # moving
    for _ in range(3000):
        got = bus.cycle({1: 150, 2: 200}, controlword=int(od.Command.QUICK_STOP))
        states = {od.state_of(struct.unpack_from("<H", got[c])[0]) for c in (0x181, 0x182)}
        if states == {State.SWITCH_ON_DISABLED}:
            break
        assert states <= {State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED}
    assert states == {State.SWITCH_ON_DISABLED}  # transition 11, then 12
    for node_id in (1, 2):
        assert bus.sdo(node_id, od.SIM_STATE, 4) == 1 and bus.sdo(node_id, od.SIM_STATE, 2) == 0
    q = bus.sdo(1, od.SIM_STATE, 1)
    for _ in range(50):
        bus.cycle({1: 1000, 2: 1000})
    assert bus.sdo(1, od.SIM_STATE, 1) == q


def test_an_injected_emcy_faults_the_drive_until_a_fault_reset(rig):
    _, bus = rig
    bus.enable()
    bus.cycle({1: 0, 2: 0})
    bus.write(2, od.FAULT_INJECTION, 0x4310, sub=1)
    emcy = None
    for _ in range(3000):
        got = bus.cycle({1: 0, 2: 0})
        emcy = emcy or got.get(0x82)
        if od.state_of(struct.unpack_from("<H", got[0x182])[0]) is State.FAULT:
            break
    assert emcy is not None and struct.unpack_from("<HB", emcy) == (0x4310, 0x09)
    assert bus.sdo(2, od.ERROR_CODE) == 0x4310 and bus.sdo(2, od.ERROR_REGISTER) == 0x09
    assert bus.state(2) is State.FAULT and bus.sdo(2, od.SIM_STATE, 4) == 1
    assert bus.state(1) is State.OPERATION_ENABLED  # one drive's fault; the master decides
    bus.write(2, od.CONTROLWORD, 0)
    bus.write(2, od.CONTROLWORD, int(od.Command.FAULT_RESET))  # transition 15
    assert bus.state(2) is State.SWITCH_ON_DISABLED and bus.sdo(2, od.ERROR_CODE) == 0


def test_dropped_tpdos_the_estop_input_and_leaving_operation_enabled_are_injected(rig):
    _, bus = rig
    bus.enable()
    bus.write(1, od.FAULT_INJECTION, 3, sub=2)
    seen = [0x181 in bus.cycle({1: 0, 2: 0}) for _ in range(5)]
    assert seen == [False, False, False, True, True]
    bus.write(1, od.FAULT_INJECTION, 1, sub=4)
    velocity, inputs = struct.unpack("<iI", bus.cycle({1: 0, 2: 0})[0x281])
    assert inputs & od.EMERGENCY_STOP_INPUT and bus.sdo(1, od.DIGITAL_INPUTS) == inputs
    bus.write(1, od.FAULT_INJECTION, 1, sub=3)
    got = bus.cycle({1: 0, 2: 0})
    assert od.state_of(struct.unpack_from("<H", got[0x181])[0]) is State.SWITCH_ON_DISABLED
    assert bus.state(2) is State.OPERATION_ENABLED


def test_an_unsupported_mode_is_refused_by_the_drive(rig):
    _, bus = rig
    with pytest.raises(canopen.SdoAbortedError):
        bus.write(1, od.MODES_OF_OPERATION, 1)  # profile position: not simulated


def test_drive_sim_refuses_a_profile_without_canopen_drives():
    proc = subprocess.run([sys.executable, "-m", "rehab_app", "drive-sim", "--device",
                           str(REPO / "urdf" / "rehab_arm.device.json")], capture_output=True,
                          text=True, timeout=120, env=environment())
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--device" in lines[0] and "canopen" in lines[0]


def test_drive_sim_refuses_a_bus_host_beyond_loopback(tmp_path):
    from tests.drive_rigs import canopen_profile

    profile = canopen_profile(tmp_path, 29536)
    data = json.loads(profile.read_text())
    data["plant"]["bus"]["host"] = "0.0.0.0"
    profile.write_text(json.dumps(data))
    proc = subprocess.run([sys.executable, "-m", "rehab_app", "drive-sim", "--device",
                           str(profile)], capture_output=True, text=True, timeout=120,
                          env=environment())
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "plant.bus.host" in lines[0] and "loopback" in lines[0]


def test_drive_sim_on_a_port_already_served_says_to_join(tmp_path):
    from tests.drive_rigs import canopen_profile, hub_process

    with hub_process() as (_, port):
        proc = subprocess.run([sys.executable, "-m", "rehab_app", "drive-sim", "--device",
                               str(canopen_profile(tmp_path, port))], capture_output=True,
                              text=True, timeout=120, env=environment())
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "plant.bus.port" in lines[0] and "--join" in lines[0]

"""The device profile's plant section: the simulation by default, or CANopen drives whose
every bad value is refused naming its field."""

from __future__ import annotations

import copy
import json

import pytest

from rehab_app import device
from rehab_app.drives.config import CanopenPlant, SimulatedPlant
from rehab_app.errors import InvalidInputError
from tests.conftest import REPO

CANOPEN_SIM = REPO / "urdf" / "canopen-sim.device.json"


@pytest.fixture(scope="module")
def data():
    return json.loads(CANOPEN_SIM.read_text())


def test_the_shipped_profile_drives_the_simulation():
    assert isinstance(device.load(device.SHIPPED).plant, SimulatedPlant)


def test_the_shipped_canopen_profile_names_two_drives_on_the_local_hub(data):
    plant = device.load(CANOPEN_SIM).plant
    assert isinstance(plant, CanopenPlant)
    assert plant.node_ids == (1, 2) and plant.bus.interface == "hub"
    assert plant.bus.host == "127.0.0.1"
    # at 1000 thousandths of the rated torque, each joint's effort limit
    assert plant.joints[0].units.torque_nm(1000) == pytest.approx(40.0)
    assert plant.joints[1].units.torque_nm(1000) == pytest.approx(25.0)
    assert device.load(CANOPEN_SIM).safety == device.load(device.SHIPPED).safety


@pytest.mark.parametrize(("change", "field"), [
    (lambda p: p["joints"][0].update(node_id=0), "plant.joints[0].node_id"),
    (lambda p: p["joints"][1].update(node_id=128), "plant.joints[1].node_id"),
    (lambda p: p["joints"][1].update(node_id=1), "plant"),
    (lambda p: p["joints"][0].update(gear_ratio=-100.0), "plant.joints[0].gear_ratio"),
    (lambda p: p["joints"][0].update(counts_per_revolution=0),
     "plant.joints[0].counts_per_revolution"),
    (lambda p: p["joints"][1].update(rated_torque_nm=0.0), "plant.joints[1].rated_torque_nm"),
    (lambda p: p["joints"].pop(), "plant.joints"),
    (lambda p: p["bus"].update(interface="udp_multicast"), "plant.bus"),
    (lambda p: p["bus"].update(port=0), "plant.bus.port"),
    (lambda p: p.update(heartbeat_ms=1), "plant.heartbeat_ms"),
    (lambda p: p.update(pdo_missing_cycles=0), "plant.pdo_missing_cycles"),
    (lambda p: p.update(kind="ethercat"), "plant"),
    (lambda p: p.update(extra=1), "plant.extra"),
])
def test_a_bad_plant_value_is_refused_naming_its_field(data, change, field):
    bad = copy.deepcopy(data)
    change(bad["plant"])
    with pytest.raises(InvalidInputError) as refused:
        device.parse(bad, source="profile.json")
    assert field in refused.value.fields[0] or refused.value.fields[0].startswith(field)
    assert str(refused.value).startswith("profile.json: ")
    assert "\n" not in str(refused.value)


def test_duplicate_node_ids_are_named(data):
    bad = copy.deepcopy(data)
    bad["plant"]["joints"][1]["node_id"] = 1
    with pytest.raises(InvalidInputError, match=r"node_id must differ.*\[1, 1\]"):
        device.parse(bad, source="profile.json")


def test_a_session_is_checked_against_a_profile_of_canopen_drives(capsys, monkeypatch):
    from rehab_app.cli import main

    monkeypatch.setenv(device.ENV, str(device.SHIPPED))  # restored after: --device sets it
    assert main(["validate", str(REPO / "sessions" / "gentle-elbow.json"), "--device",
                 str(CANOPEN_SIM)]) == 0
    assert "valid" in capsys.readouterr().out

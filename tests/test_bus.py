"""The CAN bus between processes: a hub on the loopback interface that python-can joins."""

from __future__ import annotations

import time

import can
import pytest

from rehab_app.drives.bus import CanHub, HubBus, loopback_host, open_bus
from rehab_app.errors import InvalidInputError, RehabError
from tests.drive_rigs import hub_process, start, stop

ECHO = """
import sys
import can
from rehab_app.drives.bus import open_bus
bus = open_bus(port=int(sys.argv[1]))
print("joined", flush=True)
while True:
    msg = bus.recv(timeout=30)
    if msg is None:
        break
    bus.send(can.Message(arbitration_id=msg.arbitration_id + 1, data=bytes(msg.data),
                         is_extended_id=msg.is_extended_id))
"""


def _receive(bus: can.BusABC, can_id: int, timeout_s: float = 10.0) -> can.Message:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = bus.recv(timeout=0.5)
        if msg is not None and msg.arbitration_id == can_id:
            return msg
    raise AssertionError(f"no frame 0x{can_id:X} within {timeout_s} s")


@pytest.fixture
def hub():
    with CanHub(port=0) as running:
        yield running


@pytest.mark.slow
def test_two_processes_exchange_frames_through_a_hub_of_its_own():
    with hub_process() as (_, port):
        echo, _ = start(["-c", ECHO, str(port)], "joined")
        try:
            with open_bus(port=port) as bus:
                for n in range(20):
                    bus.send(can.Message(arbitration_id=0x180, data=bytes([n, 1, 2, 3]),
                                         is_extended_id=False))
                    reply = _receive(bus, 0x181)
                    assert bytes(reply.data) == bytes([n, 1, 2, 3])
                bus.send(can.Message(arbitration_id=0x1ABCDE0, data=b"\x00\xff",
                                     is_extended_id=True))
                reply = _receive(bus, 0x1ABCDE1)
                assert reply.is_extended_id and bytes(reply.data) == b"\x00\xff"
        finally:
            stop(echo)


def test_every_other_client_receives_a_frame_in_order_and_the_sender_does_not(hub):
    with open_bus(port=hub.port) as a, open_bus(port=hub.port) as b, \
            open_bus(port=hub.port) as c:
        for n in range(50):
            a.send(can.Message(arbitration_id=0x200, data=bytes([n]), is_extended_id=False))
        for bus in (b, c):
            got = [_receive(bus, 0x200).data[0] for _ in range(50)]
            assert got == list(range(50))
        assert a.recv(timeout=0.2) is None


def test_a_client_that_leaves_or_stops_reading_does_not_stop_the_others(hub):
    with open_bus(port=hub.port) as a, open_bus(port=hub.port) as b:
        idle = open_bus(port=hub.port)  # joins, then never reads
        leaving = open_bus(port=hub.port)
        leaving.shutdown()
        try:
            payload = bytes(range(8))
            for n in range(30000):  # far more than the idle client's socket buffers hold
                a.send(can.Message(arbitration_id=0x300, data=payload, is_extended_id=False))
                if n % 1000 == 999:
                    _receive(b, 0x300)
            b.send(can.Message(arbitration_id=0x301, data=b"\x01", is_extended_id=False))
            assert bytes(_receive(a, 0x301).data) == b"\x01"
        finally:
            idle.shutdown()


def test_python_cans_own_socketcand_client_joins_the_hub(hub):
    with open_bus(port=hub.port) as ours:
        with can.Bus(interface="socketcand", host="127.0.0.1", port=hub.port,
                     channel="rehab0") as stock:
            stock.send(can.Message(arbitration_id=0x123, data=b"\x0a\x0b",
                                   is_extended_id=False))
            assert bytes(_receive(ours, 0x123).data) == b"\x0a\x0b"
            ours.send(can.Message(arbitration_id=0x124, data=b"", is_extended_id=False))
            assert _receive(stock, 0x124).dlc == 0


def test_a_client_learns_that_the_hub_went_away():
    hub = CanHub(port=0).start()
    bus = open_bus(port=hub.port)
    try:
        hub.close()
        with pytest.raises(can.CanOperationError, match="closed"):
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                bus.recv(timeout=0.5)
    finally:
        bus.shutdown()


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.0.2.1", "example.invalid"])
def test_the_hub_refuses_a_host_beyond_loopback(host):
    with pytest.raises(InvalidInputError, match="--host") as refused:
        CanHub(host=host, port=0)
    assert "loopback" in str(refused.value) and host in str(refused.value)
    with pytest.raises(InvalidInputError, match="loopback"):
        HubBus(host=host, port=1)
    with pytest.raises(InvalidInputError, match=r"plant\.bus\.host"):
        CanHub(host=host, port=0, fields="plant.bus.")


def test_loopback_names_are_accepted():
    assert loopback_host("localhost") in {"127.0.0.1", "::1"}
    assert loopback_host("127.0.0.5") == "127.0.0.5"


def test_a_port_in_use_is_one_line_naming_the_port(hub):
    with pytest.raises(InvalidInputError, match=f"--port.*{hub.port}"):
        CanHub(port=hub.port)
    with pytest.raises(InvalidInputError, match="--port"):
        CanHub(port=70000)


def test_a_bus_without_a_hub_fails_at_once():
    with CanHub(port=0) as hub:
        port = hub.port
    with pytest.raises(RehabError, match=f"no CAN hub answers at 127.0.0.1:{port}"):
        open_bus(port=port)

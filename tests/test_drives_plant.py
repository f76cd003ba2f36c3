"""Sessions over the bus: ``SessionRunner(session, plant=CanopenArms(...))`` against
``rehab-app drive-sim`` in its own process, compared with the direct simulation."""

from __future__ import annotations

import contextlib
import json
import os
import signal

import can
import numpy as np
import pytest

from rehab_app.device import ENV
from rehab_app.drives import faults
from rehab_app.drives.config import CanopenPlant
from rehab_app.drives.plant import CanopenArms
from rehab_app.engine.results import Status
from rehab_app.engine.runner import SessionRunner, run_session
from rehab_app.session_files import session_to_json_data
from tests.drive_rigs import drives, stop
from tests.test_master import TIMING, Observer

pytestmark = pytest.mark.slow

# What the bus changes, and the bound it explains: the drives report positions in
# counts (4096 × 100 per joint turn: 1.5·10⁻⁵ rad) and velocities in counts per second,
# take torques in thousandths of the rated torque (0.04 N·m at the shoulder, 0.025 N·m
# at the elbow: the controller's torque is rounded to that), and the arm takes two steps
# of zero torque while the drives come up (the last bring-up cycle and the first SYNC:
# 2 ms of gravity, about 10⁻⁵ rad). No delay in simulated time: the drives step the arm
# on SYNC with the torque sent before it. The closed loop keeps these small: the
# trajectories agree within 0.05° (0.008° measured).
BOUND_RAD = np.radians(0.05)


@pytest.fixture
def short_paper(paper_session, tmp_path):
    session = paper_session.with_changes(duration_s=3.0)
    path = tmp_path / "short-paper.json"
    path.write_text(json.dumps(session_to_json_data(session)))
    return session, path


def _plant(rig: dict) -> CanopenPlant:
    return CanopenPlant.model_validate_json(
        json.dumps(json.loads(rig["profile"].read_text())["plant"]))


@contextlib.contextmanager
def over_the_bus(short_paper, tmp_path, monkeypatch):
    """The short paper session's runner on ``CanopenArms`` against a drive-sim process,
    with an observer of the drives' side: ``(rig, plant, observer, runner)``."""
    session, path = short_paper
    with drives(tmp_path, sim_args=("--session", str(path)), **TIMING) as rig:
        monkeypatch.setenv(ENV, str(rig["profile"]))  # its limits: the lag measured
        plant = CanopenArms(session, _plant(rig))
        observer = Observer(rig["port"])
        try:
            runner = SessionRunner(session, runs_dir=None, plant=plant)
            plant.attach(runner)
            yield rig, plant, observer, runner
        finally:
            with contextlib.suppress(can.CanError):  # the bus may be gone
                observer.close()
            plant.close()


def test_the_paper_session_over_canopen_follows_the_direct_simulation(short_paper, tmp_path,
                                                                      monkeypatch):
    direct = run_session(short_paper[0], runs_dir=None)
    with over_the_bus(short_paper, tmp_path, monkeypatch) as (_, plant, observer, runner):
        result = runner.run()
        # Cut short of the protocol, both end through the safe stop, at rest.
        assert (result.status, result.reason) == (direct.status, direct.reason)
        assert result.ran_as_planned, result.reason
        assert observer.at_rest()  # quick-stopped and disabled once ended
    q_bus, q_direct = result.joint("q"), direct.joint("q")
    assert q_bus.shape == q_direct.shape
    gap = np.abs(q_bus - q_direct).max()
    timing = plant.bus_timing()
    assert timing["cycles"] == len(result.t) and timing["late_cycles"] <= timing["cycles"]
    assert 0 < timing["round_trip_median_s"] <= timing["round_trip_p95_s"] \
        <= timing["round_trip_max_s"]
    print(f"largest gap {np.degrees(gap):.4f}°; SYNC → TPDOs → RPDO median "
          f"{timing['round_trip_median_s'] * 1e3:.2f} ms, 95th percentile "
          f"{timing['round_trip_p95_s'] * 1e3:.2f} ms, {timing['late_cycles']:g} late; "
          f"paced, lag behind the wall clock at most {result.metrics.lag['max_s']:.2f} s")
    assert result.metrics.bus == timing
    assert gap < BOUND_RAD
    assert np.abs(result.joint("u") - direct.joint("u")).max() < 2.0  # N·m, chattering


def test_the_devices_estop_button_ends_the_session_at_rest_with_its_reason(short_paper,
                                                                            tmp_path,
                                                                            monkeypatch):
    with over_the_bus(short_paper, tmp_path, monkeypatch) as (_, _, observer, runner):
        runner.call_at(1000, lambda: observer.inject(1, 4, 1))
        result = runner.run()
        assert result.status is Status.STOPPED
        assert result.reason == faults.EMERGENCY_STOP_REASON
        assert observer.at_rest()


@pytest.mark.parametrize(("inject", "kind", "words"), [
    ("kill", faults.HEARTBEAT_LOST, "heartbeat of drive"),
    ("stop", faults.HEARTBEAT_LOST, "heartbeat of drive"),
    ("hub", faults.BUS_OFF, "bus-off"),
    ((1, 0x4310), faults.EMCY, "EMCY from drive 1 (shoulder): 0x4310"),
    ((2, 100), faults.PDO_MISSING, "TPDOs of drive 1 (shoulder) missing"),
    ((3, 1), faults.LEFT_OPERATION_ENABLED, "left Operation enabled"),
])
def test_a_device_fault_ends_the_session_as_a_fault_with_its_named_reason(
        short_paper, tmp_path, monkeypatch, inject, kind, words):
    with over_the_bus(short_paper, tmp_path, monkeypatch) as (rig, plant, observer, runner):
        if inject == "kill":
            runner.call_at(1000, rig["sim"].kill)
        elif inject == "hub":
            runner.call_at(1000, lambda: stop(rig["hub"]))
        elif inject == "stop":
            runner.call_at(1000, lambda: os.kill(rig["sim"].pid, signal.SIGSTOP))
        else:
            runner.call_at(1000, lambda: observer.inject(1, *inject))
        result = runner.run()
        assert result.status is Status.FAULT
        assert plant.fault is not None and plant.fault.kind == kind
        assert words in result.reason
        if inject == "stop":  # continued, it acts on what the master sent meanwhile
            os.kill(rig["sim"].pid, signal.SIGCONT)
        if inject not in ("kill", "hub"):  # the drive's side: at rest, disabled
            assert observer.at_rest()

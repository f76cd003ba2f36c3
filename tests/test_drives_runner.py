"""Sessions on the device profile's plant, as a user runs them: ``rehab-app run --device``
and the live session's process over ``rehab-app drive-sim`` (each a real child process),
and the commands that run many simulated arms refusing a profile of drives."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rehab_app import device
from rehab_app.drives.cia402 import State
from rehab_app.drives.plant import CanopenArms
from rehab_app.drives.runner import device_plant, device_runner
from rehab_app.engine.process import LiveSessions
from rehab_app.engine.results import Status
from rehab_app.errors import RehabError
from rehab_app.recording import read_run
from tests.conftest import REPO, SESSIONS
from tests.dashboard_helpers import wait_until
from tests.drive_rigs import drives, environment
from tests.test_master import TIMING, Observer

PAPER = SESSIONS / "paper-reproduction.json"


def _bus_timing_is_whole(bus: dict, steps: int) -> None:
    assert bus["cycles"] == steps and 0 <= bus["late_cycles"] <= bus["cycles"]
    assert 0 < bus["round_trip_median_s"] <= bus["round_trip_p95_s"] <= bus["round_trip_max_s"]


def test_the_simulated_device_builds_no_plant_of_its_own(paper_session):
    assert device_plant(paper_session, device.load(device.SHIPPED)) is None
    with device_runner(paper_session, device.load(device.SHIPPED), runs_dir=None) as runner:
        assert not runner.plant.realtime_critical and runner.plant.record_fields() == {}


@pytest.mark.slow
def test_rehab_app_run_over_the_drives_is_recorded_with_the_bus_timing_and_ends_at_rest(
        tmp_path):
    with drives(tmp_path, **TIMING) as rig:
        observer = Observer(rig["port"])
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "rehab_app.cli", "run", str(PAPER), "--device",
                 str(rig["profile"]), "--duration", "3", "--out", str(tmp_path / "runs")],
                cwd=REPO, capture_output=True, text=True, timeout=300, env=environment())
            assert proc.returncode == 0, proc.stderr
            assert "paper-reproduction: stopped (duration reached)" in proc.stdout
            assert observer.at_rest()  # the drive's side: braked, still
            assert {observer.state(i) for i in (1, 2)} == {State.SWITCH_ON_DISABLED}
        finally:
            observer.close()
    (run,) = (tmp_path / "runs").iterdir()
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "stopped" and metrics["stop_reason"] == "duration reached"
    _bus_timing_is_whole(metrics["bus"], metrics["steps"])
    assert metrics["lag"]["samples"] > 0  # paced to the wall clock, headless too
    assert metrics["scheduling"].startswith(("real-time", "raised priority", "normal"))
    assert read_run(run).metrics.bus == metrics["bus"]
    print(f"bus round trip median {metrics['bus']['round_trip_median_s'] * 1e3:.2f} ms, "
          f"95th percentile {metrics['bus']['round_trip_p95_s'] * 1e3:.2f} ms, "
          f"{metrics['bus']['late_cycles']:g} late cycles; lag behind the wall clock at most "
          f"{metrics['lag']['max_s']:.2f} s ({metrics['realtime_factor']}× real time, "
          f"scheduling {metrics['scheduling']})")


@pytest.mark.slow
def test_a_live_session_over_the_drives_ends_at_rest_on_an_emergency_stop(tmp_path,
                                                                         monkeypatch):
    with drives(tmp_path, **TIMING) as rig:
        monkeypatch.setenv(device.ENV, str(rig["profile"]))  # the live process's device
        observer = Observer(rig["port"])
        live = LiveSessions()
        try:
            session = live.start(_paper(), tmp_path / "runs")
            wait_until(lambda: session.snapshot().sample_count > 100, 120)
            assert session.status is Status.RUNNING
            session.emergency_stop("emergency stop from the test", source="test")
            result = session.wait(timeout=60)
            assert result is not None and result.status is Status.STOPPED
            assert result.reason == "emergency stop from the test"
            assert observer.at_rest()
            assert {observer.state(i) for i in (1, 2)} == {State.SWITCH_ON_DISABLED}
        finally:
            live.close()
            observer.close()
    _bus_timing_is_whole(result.metrics.bus, result.metrics.steps)
    assert read_run(result.run_dir).metrics.bus == result.metrics.bus
    bus, lag = result.metrics.bus, result.metrics.lag
    assert lag is not None and lag["samples"] > 0
    print(f"live over the bus: round trip median {bus['round_trip_median_s'] * 1e3:.2f} ms, "
          f"95th percentile {bus['round_trip_p95_s'] * 1e3:.2f} ms; lag behind the wall "
          f"clock at most {lag['max_s']:.2f} s ({result.metrics.realtime_factor}× real time)")


def _paper():
    from rehab_app.session_files import load_session

    return load_session(PAPER)


@pytest.mark.slow
def test_a_session_is_not_started_with_the_arm_away_from_its_start_posture(tmp_path,
                                                                          monkeypatch):
    with drives(tmp_path, **TIMING) as rig:
        monkeypatch.setenv(device.ENV, str(rig["profile"]))
        session = _paper()
        start = session.protocol.start_posture_deg  # the drives' arm starts at 0°, 0°
        moved = session.with_changes(protocol=session.protocol.model_copy(update={
            "start_posture_deg": start.model_copy(update={"shoulder": 10.0})}))
        with device_runner(moved, runs_dir=None) as runner:
            assert isinstance(runner.plant, CanopenArms)
            with pytest.raises(RehabError, match=r"the arm is not at the session's start "
                                                 r"posture: shoulder 0.0° \(starts at 10.0°\)"):
                runner.run()
        assert runner.result is not None and runner.result.status is Status.FAULT
        assert runner.result.reason.startswith("the session could not start: the arm")
        assert len(runner.result.samples["t"]) == 0  # nothing moved


SWEEP = ["sweep", "--session", str(PAPER), "--out", "never-written"]
TUNE = ["tune", "--session", str(PAPER), "--out", "never-written"]


@pytest.mark.parametrize(("argv", "how"), [
    (SWEEP, "--device"), (TUNE, "--device"),
    (SWEEP, device.ENV), (TUNE, device.ENV), (["bench", "speed"], device.ENV),
])
def test_commands_of_many_simulated_arms_refuse_a_profile_of_drives_in_one_line(
        argv, how, capsys, monkeypatch, tmp_path):
    from rehab_app.cli import main

    monkeypatch.chdir(tmp_path)
    canopen = REPO / "urdf" / "canopen-sim.device.json"
    monkeypatch.setenv(device.ENV, str(canopen if how == device.ENV else device.SHIPPED))
    assert main([*argv, *(["--device", str(canopen)] if how == "--device" else [])]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"rehab-app: error: {how} = ") and "canopen-sim" in line
    assert f"{argv[0]} runs batches of many simulated arms" in line and "canopen" in line
    assert list(tmp_path.iterdir()) == []

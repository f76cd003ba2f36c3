"""Every way a session can end leaves the arm at rest and the reason in its record:
a failure in each part of the loop, a full disk (headless and live), SIGTERM and
SIGHUP, a double Ctrl-C during the final write, Ctrl-C while the tool is loading."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from rehab_app.engine import commands
from rehab_app.engine.arms import ArmBook
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.process import LiveSessions
from rehab_app.engine.ring import SampleRing
from rehab_app.engine.runner import SessionRunner, Status
from rehab_app.recording import RunRecorder, load_samples, read_run
from rehab_app.timing import Pacer
from tests.conftest import REPO, SESSIONS, interactive_signals, short_session
from tests.dashboard_helpers import wait_until
from tests.rigs import small_disk

FAIL_AT_STEP = 1500


def at_rest(samples: dict[str, np.ndarray]) -> bool:
    """The last row is the safe stop's and both joints are (nearly) still."""
    speed = np.degrees(np.abs([samples["dq_shoulder"][-1], samples["dq_elbow"][-1]]))
    return samples["mode"][-1] == 1.0 and speed.max() < 2.0


def _broken(*args, **kwargs):
    raise ValueError("injected failure")


INJECTED = {
    "the live view's ring": (SampleRing, "extend"),
    "the supervisor's bookkeeping": (ArmBook, "notice"),
    "the pacer": (Pacer, "sleep"),
}


@pytest.mark.parametrize("part", list(INJECTED))
def test_a_failure_in_any_part_of_the_loop_brings_the_arm_to_rest(tmp_path, monkeypatch, part):
    owner, name = INJECTED[part]
    paced = part == "the pacer"
    runner = SessionRunner(short_session(duration_s=4.0), runs_dir=tmp_path, keep_samples=True,
                           ring=True)
    runner.call_at(FAIL_AT_STEP, lambda: monkeypatch.setattr(owner, name, _broken))
    with pytest.raises(ValueError, match="injected failure"):
        runner.run(paced=paced)
    result = runner.result
    assert result.status == Status.FAULT
    assert result.reason == "internal error: ValueError: injected failure"
    assert at_rest(result.samples), part
    assert len(result.samples["t"]) > FAIL_AT_STEP
    info = read_run(runner.run_dir)
    assert info.status == "fault" and info.metrics.fault_reason == result.reason


def test_a_recorder_that_fails_stops_recording_and_the_session_safely(tmp_path, monkeypatch):
    """Any failure of the recorder is handled like a full disk: recording stops, control
    goes on, the safe stop brings the arm to rest, the result says why."""
    runner = SessionRunner(short_session(duration_s=4.0), runs_dir=tmp_path, keep_samples=True)
    runner.call_at(FAIL_AT_STEP, lambda: monkeypatch.setattr(RunRecorder, "write", _broken))
    result = runner.run()
    assert result.status == Status.FAULT
    assert result.reason == "record incomplete: internal error: ValueError: injected failure"
    assert at_rest(result.samples) and len(result.samples["t"]) > FAIL_AT_STEP + 100
    assert read_run(runner.run_dir).metrics.fault_reason == result.reason


@pytest.mark.parametrize("part", ["progress", "between", "a gains update"])
def test_a_failure_in_a_callback_or_a_command_brings_the_arm_to_rest(tmp_path, monkeypatch,
                                                                      part):
    runner = SessionRunner(short_session(duration_s=4.0), runs_dir=tmp_path)
    callbacks = {}
    if part == "progress":
        calls = []
        callbacks["progress"] = lambda t, total: calls.append(t) or (
            _broken() if len(calls) > 1 else None)
    elif part == "between":
        calls = []
        callbacks["between"] = lambda: calls.append(1) or (
            _broken() if len(calls) > 5 else None)
    else:
        gains = runner.session.controller.gains
        monkeypatch.setattr(commands, "controller_gains", _broken)
        runner.call_at(FAIL_AT_STEP, lambda: runner.update_gains(gains, source="test"))
    with pytest.raises(ValueError, match="injected failure"):
        runner.run(**callbacks)
    assert runner.result.status == Status.FAULT
    assert at_rest(load_samples(runner.run_dir)), part
    assert read_run(runner.run_dir).metrics.fault_reason == runner.result.reason


@pytest.mark.slow
def test_a_live_session_on_a_full_disk_stops_safely_and_says_why(tmp_path):
    with small_disk(tmp_path) as disk:
        live = LiveSessions()
        try:
            session = live.start(short_session(duration_s=30.0), disk)
            result = session.wait(timeout=120)
            assert result is not None and result.status == Status.FAULT
            assert result.reason.startswith("record incomplete: disk full")
            rows = session.snapshot().samples  # the live view's copy: the disk has none
            assert at_rest({name: rows[:, c] for c, name in enumerate(LAYOUT.columns)})
        finally:
            live.close()


@pytest.mark.slow
def test_sigterm_to_a_live_sessions_process_stops_it_like_stop(tmp_path):
    live = LiveSessions()
    try:
        session = live.start(short_session(duration_s=60.0), tmp_path)
        wait_until(lambda: session.snapshot().sample_count > 50, 60)
        os.kill(session.pid, signal.SIGTERM)
        result = session.wait(timeout=60)
        assert result is not None and result.status == Status.STOPPED
        assert result.reason == "the session's process was ended (SIGTERM)"
        assert at_rest(load_samples(result.run_dir))
    finally:
        live.close()


# -- the command line -------------------------------------------------------------------------


SCRIPT = pathlib.Path(sys.executable).with_name("rehab-app")
COMMAND = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "rehab_app"]


def start_run(tmp_path, seconds: str = "3600",
              ignored: tuple[int, ...] = ()) -> subprocess.Popen:
    return subprocess.Popen(
        [*COMMAND, "run", str(SESSIONS / "gentle-elbow.json"),
         "--duration", seconds, "--out", str(tmp_path / "runs"), "--quiet"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=interactive_signals(ignored))


def wait_for_samples(tmp_path, size: int = 100_000) -> None:
    wait_until(lambda: any(p.stat().st_size > size
                           for p in (tmp_path / "runs").glob("*/samples.csv")), 120)


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "reason"), [
    (signal.SIGTERM, "terminated (SIGTERM)"), (signal.SIGHUP, "hung up (SIGHUP)")])
def test_sigterm_and_sighup_end_a_headless_run_like_stop_with_the_reason(tmp_path, signum,
                                                                         reason):
    proc = start_run(tmp_path)
    wait_for_samples(tmp_path)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum and reason in stderr and "Traceback" not in stderr
    (run,) = (tmp_path / "runs").iterdir()
    info = read_run(run)
    assert info.status == "stopped" and info.metrics.stop_reason == reason
    samples = load_samples(run)
    assert len(samples["t"]) == info.metrics.steps and at_rest(samples)


@pytest.mark.slow
def test_a_signal_the_run_was_started_ignoring_stays_ignored(tmp_path):
    """``nohup rehab-app run …`` ignores SIGHUP: a hang-up does not stop its session;
    SIGTERM still does, like Stop."""
    proc = start_run(tmp_path, ignored=(signal.SIGHUP,))
    wait_for_samples(tmp_path)
    proc.send_signal(signal.SIGHUP)
    time.sleep(1.0)
    assert proc.poll() is None, "a SIGHUP the run ignores stopped it"
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    (run,) = (tmp_path / "runs").iterdir()
    assert read_run(run).metrics.stop_reason == "terminated (SIGTERM)"


@pytest.mark.slow
def test_a_second_ctrl_c_does_not_interrupt_the_final_write(tmp_path):
    for attempt in range(3):
        folder = tmp_path / str(attempt)
        proc = start_run(folder)
        wait_for_samples(folder)
        proc.send_signal(signal.SIGINT)
        time.sleep(0.002 * attempt)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 130 and "Traceback" not in stderr, stderr
        (run,) = (folder / "runs").iterdir()
        info = read_run(run)
        assert info.status == "stopped" and not info.damaged, attempt
        assert len(load_samples(run)["t"]) == info.metrics.steps


def wait_until_importing(proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Wait until the tool's own imports are under way (numpy is mapped into the process):
    a Ctrl-C earlier lands in the interpreter's start-up, which no program can handle."""
    maps = pathlib.Path(f"/proc/{proc.pid}/maps")
    deadline = time.monotonic() + timeout_s
    while "_multiarray_umath" not in maps.read_text(errors="replace"):
        assert proc.poll() is None and time.monotonic() < deadline, "the tool never loaded"
        time.sleep(0.002)


@pytest.mark.skipif(not pathlib.Path("/proc/self/maps").exists(), reason="needs /proc")
@pytest.mark.parametrize("delay_s", [
    0.0, *(pytest.param(d, marks=pytest.mark.slow) for d in (0.05, 0.1, 0.2, 0.4))])
def test_ctrl_c_while_the_tool_loads_is_one_line(tmp_path, delay_s):
    proc = start_run(tmp_path)
    wait_until_importing(proc)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode in (130, -signal.SIGINT), stderr  # a shell shows 130 for both
    assert "Traceback" not in stderr and stderr.count("\n") == 1, stderr
    for run in (tmp_path / "runs").glob("*"):  # begun: then finished, as stopped
        assert read_run(run).status == "stopped"

"""The live session in its own process: commands in, state and samples out, and a
record that survives the dashboard's process."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from rehab_app.engine.process import PARENT_GONE_REASON, LiveSessions
from rehab_app.engine.runner import Status
from rehab_app.recording import load_samples, read_run
from tests.conftest import REPO, short_session
from tests.dashboard_helpers import wait_until


@pytest.fixture
def live():
    sessions = LiveSessions()
    yield sessions
    sessions.close()


def test_closing_ends_the_warm_process_even_while_it_is_still_loading(tmp_path):
    sessions = LiveSessions()
    sessions.warm()
    sessions.close()  # at once: the process is still importing and compiling
    assert not [p for p in multiprocessing.active_children() if p.name == "rehab-live-session"]
    again = LiveSessions()  # and the next one still loads and runs
    try:
        result = again.start(short_session(duration_s=1.0), tmp_path).wait(timeout=120)
        assert result is not None and result.ran_as_planned
    finally:
        again.close()


def test_a_live_session_runs_in_another_process_and_obeys_its_commands(live, tmp_path):
    session = live.start(short_session(duration_s=30.0), tmp_path)
    wait_until(lambda: session.snapshot().sample_count > 20, 60)
    assert session.pid != os.getpid()
    session.pause(source="test")
    wait_until(lambda: session.status == Status.PAUSED, 10)
    held = session.snapshot().protocol_t_s
    time.sleep(0.3)
    assert session.snapshot().protocol_t_s == pytest.approx(held, abs=1e-6)
    session.resume(source="test")
    wait_until(lambda: session.snapshot().protocol_t_s > held + 0.2, 10)
    session.stop("stopped by the test", source="test")
    result = session.wait(timeout=30)
    assert result is not None and result.status == Status.STOPPED
    assert result.reason == "stopped by the test"
    kinds = [(e.kind, e.source) for e in result.events]
    assert ("pause", "test") in kinds and ("resume", "test") in kinds and ("stop", "test") in kinds
    samples = load_samples(result.run_dir)
    assert len(samples["t"]) == result.metrics.steps
    assert result.metrics.lag["samples"] > 100
    assert result.metrics.extra["scheduling"] == session.scheduling
    assert session.scheduling.startswith(("real-time", "raised priority", "normal"))
    snapshot = session.snapshot()
    assert snapshot.status == Status.STOPPED and len(snapshot.samples) > 0


@pytest.mark.slow
def test_the_loop_keeps_time_while_the_dashboards_process_is_busy(live, tmp_path):
    """The viser process may block or be starved; the loop in its own process does not
    notice: here this process holds its interpreter for a second of pure Python."""
    session = live.start(short_session(duration_s=4.0), tmp_path)
    wait_until(lambda: session.snapshot().sample_count > 20, 60)
    t0 = time.perf_counter()
    total = 0
    while time.perf_counter() - t0 < 1.0:  # hold the GIL
        total += sum(range(1000))
    result = session.wait(timeout=30)
    assert result is not None and result.status == Status.COMPLETED
    assert result.metrics.lag["max_s"] < 0.2  # measured: a few ms on a quiet machine


@pytest.mark.slow
def test_when_the_dashboards_process_dies_the_session_stops_safely(tmp_path):
    """kill -9 of the process that started the session: the session's own process sees
    its parent gone, safe-stops the arm and finishes the record with the reason."""
    script = textwrap.dedent(f"""
        import sys, time
        from rehab_app.engine.process import LiveSessions
        from tests.conftest import short_session
        live = LiveSessions()
        s = live.start(short_session(duration_s=60.0), {str(tmp_path)!r})
        while s.snapshot().sample_count < 100:
            time.sleep(0.05)
        print("running", flush=True)
        time.sleep(600)
    """)
    # (its resource tracker then reports, and removes, the shared memory left behind)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout.readline().strip() == "running"
    finally:
        proc.kill()
        proc.wait(timeout=10)
    (run,) = tmp_path.iterdir()
    wait_until(lambda: read_run(run).status != "incomplete", 30)
    info = read_run(run)
    assert info.status == "stopped" and info.metrics.stop_reason == PARENT_GONE_REASON
    samples = load_samples(run)
    assert len(samples["t"]) == info.metrics.steps and samples["mode"][-1] == 1.0
    speed = np.degrees(np.abs([samples["dq_shoulder"][-1], samples["dq_elbow"][-1]]))
    assert speed.max() < 2.0  # at rest

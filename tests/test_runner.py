"""The runner: one loop for a session or a batch, commands in, samples out, records."""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest

from rehab_app.controllers import AitsmcGains, PdGravityGains
from rehab_app.engine.kernels.control import PAUSE_RAMP_S
from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.ring import SampleRing
from rehab_app.engine.runner import Runner, SessionRunner, Status, run_session
from rehab_app.errors import InvalidInputError, SessionStateError
from rehab_app.population import subjects
from rehab_app.recording import load_samples, read_run
from rehab_app.safety import SafetyConfig
from rehab_app.timing import Pacer
from rehab_app.trajectory import sample
from tests.conftest import short_session
from tests.rigs import small_disk


def test_headless_run_completes_and_returns_arrays_and_metrics():
    result = run_session(short_session(duration_s=4.0), runs_dir=None)  # the protocol's own
    assert result.status == Status.COMPLETED and result.reason is None
    assert len(result.t) == 4000
    np.testing.assert_allclose(np.diff(result.t), 0.001, atol=1e-12)
    assert result.joint("q").shape == (4000, 2)
    m = result.metrics
    assert m.steps == 4000 and m.duration_s == pytest.approx(4.0)
    assert m.wall_time_s > 0 and m.realtime_factor == pytest.approx(
        4.0 / m.wall_time_s, rel=1e-2)
    assert max(m.max_abs_error_deg) < 2.0
    assert result.run_dir is None


def test_run_folder_has_the_three_files_with_the_required_fields(tmp_path):
    result = run_session(short_session(duration_s=4.0), runs_dir=tmp_path)
    run = result.run_dir
    assert run.parent == tmp_path and run.name.endswith("-short")
    session = json.loads((run / "session.json").read_text())
    assert session["session"]["name"] == "short"
    assert session["seed"] == 0 and session["software"]["numba"]
    assert session["columns"] == list(LAYOUT.columns)
    assert session["units"]["q_elbow"] == "rad" and session["units"]["u_shoulder"] == "N·m"
    metrics = json.loads((run / "metrics.json").read_text())
    for key in ("status", "fault_reason", "duration_s", "steps", "wall_time_s",
                "realtime_factor", "joints", "rmse_deg", "max_abs_error_deg", "peak_torque_nm",
                "events"):
        assert key in metrics
    assert metrics["status"] == "completed" and metrics["fault_reason"] is None
    assert metrics["joints"] == ["shoulder", "elbow"]
    samples = load_samples(run)
    assert list(samples) == list(LAYOUT.columns)
    assert len(samples["t"]) == metrics["steps"] == 4000
    for column in LAYOUT.columns:  # the CSV holds the values to nine digits
        np.testing.assert_allclose(samples[column], result.samples[column], rtol=1e-8,
                                   atol=1e-12)
    # Metrics are those of the recorded samples.
    e = np.degrees(samples["q_d_elbow"] - samples["q_elbow"])
    assert metrics["rmse_deg"][1] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-5, abs=1e-6)
    assert metrics["peak_torque_nm"][0] == pytest.approx(np.abs(samples["u_shoulder"]).max(),
                                                          rel=1e-6)


def test_runs_are_reproducible_from_the_seed():
    session = short_session(condition={"kind": "resisting", "mean_interval_s": 0.5})
    a = run_session(session, runs_dir=None)
    b = run_session(session, runs_dir=None)
    c = run_session(session.with_changes(seed=9), runs_dir=None)
    np.testing.assert_array_equal(a.joint("u"), b.joint("u"))
    assert not np.array_equal(a.joint("u"), c.joint("u"))


def test_a_runner_starts_once(short):
    runner = SessionRunner(short, runs_dir=None)
    runner.run()
    with pytest.raises(SessionStateError):
        runner.run()


def test_stop_brings_the_arm_to_rest_and_ends_stopped():
    runner = SessionRunner(short_session(duration_s=10.0), runs_dir=None)
    runner.call_at(1500, lambda: runner.stop("therapist pressed Stop", source="test"))
    result = runner.run()
    assert result.status == Status.STOPPED
    assert result.reason == "therapist pressed Stop"
    assert result.metrics.stop_reason == "therapist pressed Stop"
    assert result.metrics.fault_reason is None
    assert result.metrics.stopped_at_s == pytest.approx(1.5)
    mode = result.samples["mode"]
    assert mode[0] == 0 and mode[-1] == 1 and mode[1500] == 1 and mode[1499] == 0
    assert result.metrics.duration_s < 5.0
    assert np.degrees(np.abs(result.joint("dq")[-1])).max() < 2.0
    kinds = [(e.kind, e.source) for e in result.events]
    assert ("stop", "test") in kinds and kinds[-1] == ("end", "")


def test_emergency_stop_is_faster_than_stop():
    def stop_duration(command: str):
        runner = SessionRunner(short_session(duration_s=10.0), runs_dir=None)
        runner.call_at(1500, getattr(runner, command))
        result = runner.run()
        return result.t[result.samples["mode"] == 1][0], result

    t_stop, stopped = stop_duration("stop")
    t_estop, estopped = stop_duration("emergency_stop")
    assert estopped.status == Status.STOPPED and estopped.reason == "emergency stop"
    decel = {}
    for name, (t0, result) in {"stop": (t_stop, stopped), "estop": (t_estop, estopped)}.items():
        speed = np.degrees(np.abs(result.joint("dq"))).max(axis=1)
        after = result.t >= t0
        decel[name] = result.t[after][np.argmax(speed[after] < 2.0)] - t0
    assert decel["estop"] < decel["stop"]


def test_pause_holds_the_arm_and_resume_continues_smoothly():
    runner = SessionRunner(short_session(duration_s=3.0), runs_dir=None)
    runner.call_at(1000, runner.pause)
    runner.call_at(2500, runner.resume)
    result = runner.run()
    assert result.ran_as_planned  # the duration, then the safe stop
    t, q_d, dq_d = result.t, result.joint("q_d"), result.joint("dq_d")
    # Protocol time stopped for a while, so the run is longer than 3 s.
    assert t[-1] > 3.5
    held = (t > 1.7) & (t < 2.4)
    assert np.abs(dq_d[held]).max() < 1e-9
    assert np.ptp(q_d[held], axis=0).max() < 1e-9
    # The reference stays continuous through both transitions.
    assert np.abs(np.diff(q_d, axis=0)).max() < 1e-3
    assert np.abs(np.diff(dq_d, axis=0)).max() < 5e-3
    assert max(result.metrics.max_abs_error_deg) < 2.0


def test_the_arm_is_paused_once_protocol_time_has_stopped():
    runner = SessionRunner(short_session(duration_s=3.0), runs_dir=None)
    seen = {}
    runner.call_at(1000, runner.pause)
    runner.call_at(1200, lambda: seen.setdefault("pausing", runner.status()))
    runner.call_at(1800, lambda: seen.setdefault("paused", runner.status()))
    runner.call_at(1900, runner.resume)
    runner.call_at(2000, lambda: seen.setdefault("resumed", runner.status()))
    runner.run()
    assert seen == {"pausing": Status.RUNNING, "paused": Status.PAUSED,
                    "resumed": Status.RUNNING}


def _paused_run(pauses: list[tuple[int, int]], duration_s: float = 4.0, **kwargs):
    """A short session paused at each ``(step, resume step)`` of ``pauses``."""
    runner = SessionRunner(short_session(duration_s=duration_s), **kwargs)
    for pause, resume in pauses:
        runner.call_at(pause, runner.pause)
        runner.call_at(resume, runner.resume)
    return runner.run()


def test_protocol_time_advances_with_time_stands_still_while_paused_and_continues():
    result = _paused_run([(1000, 2500)], runs_dir=None)
    t, t_protocol, mode = result.t, result.samples["t_protocol"], result.samples["mode"]
    np.testing.assert_allclose(t_protocol[:1000], t[:1000], rtol=0, atol=1e-12)
    held = mode == 2
    assert np.ptp(t_protocol[held]) == 0.0
    # Each row's reference is the protocol's at the row's protocol time.
    q_d, _, _ = sample(result.session.protocol, t_protocol)
    np.testing.assert_allclose(result.joint("q_d"), q_d, rtol=0, atol=1e-12)
    # After the resume's ramp it advances with t again, from where it stood, to the end.
    after = t >= 2.5 + PAUSE_RAMP_S
    np.testing.assert_allclose(np.diff(t_protocol[after]), 0.001, rtol=0, atol=1e-12)
    assert t_protocol[after][0] > t_protocol[held][0]
    assert t_protocol[-1] == pytest.approx(4.0 - 0.001)
    assert t[-1] - t_protocol[-1] == pytest.approx(1.0 + PAUSE_RAMP_S, abs=1e-3)


def test_mode_is_2_only_while_the_arm_is_held_paused():
    result = _paused_run([(1000, 2500)], runs_dir=None)
    t, t_protocol, mode = result.t, result.samples["t_protocol"], result.samples["mode"]
    # Held: from the end of the pause's ramp until the resume, whose ramp starts from rate
    # 0; mode 2 is exactly the rows whose protocol time stood still since the last row.
    np.testing.assert_array_equal(np.flatnonzero(mode == 2), np.arange(1500, 2501))
    np.testing.assert_array_equal(mode[1:] == 2, np.diff(t_protocol) == 0.0)
    assert set(mode[(t >= 1.0) & (t < 1.5)]) == {0.0}  # slowing down: still running
    assert set(mode[(t > 2.5) & (t < 3.0)]) == {0.0}  # speeding up
    assert set(np.unique(mode)) == {0.0, 2.0}
    # A pause resumed before it has come to a halt never holds the arm.
    brief = _paused_run([(1000, 1200)], runs_dir=None)
    assert set(np.unique(brief.samples["mode"])) == {0.0}
    assert brief.metrics.paused_s == 0.0 and brief.metrics.pauses == 0
    # A Stop while held paused: the safe stop, never held paused again.
    runner = SessionRunner(short_session(duration_s=3.0), runs_dir=None)
    runner.call_at(1000, runner.pause)
    runner.call_at(2000, runner.stop)
    stopped = runner.run()
    mode = stopped.samples["mode"]
    assert stopped.status == Status.STOPPED
    np.testing.assert_array_equal(mode[1500:2000], 2.0)
    np.testing.assert_array_equal(mode[2000:], 1.0)


def test_tracking_metrics_cover_the_moving_rows_and_the_time_held_paused_is_reported(tmp_path):
    result = _paused_run([(800, 4000), (6000, 7000)], duration_s=4.0, runs_dir=tmp_path)
    assert result.status == Status.COMPLETED
    mode = result.samples["mode"]
    moving = mode == 0
    e = np.degrees(result.joint("q_d") - result.joint("q"))
    m = result.metrics  # kept to 6 decimals: atol 1e-6
    np.testing.assert_allclose(m.rmse_deg, np.sqrt(np.mean(e[moving] ** 2, axis=0)),
                               rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(m.max_abs_error_deg, np.abs(e[moving]).max(axis=0),
                               rtol=1e-5, atol=1e-6)
    steady = moving & (result.t >= m.steady_after_s)
    np.testing.assert_allclose(m.rmse_steady_deg, np.sqrt(np.mean(e[steady] ** 2, axis=0)),
                               rtol=1e-5, atol=1e-6)
    # Held long enough for it to matter: counting the held rows would change the RMSE.
    everything = np.sqrt(np.mean(e[mode != 1] ** 2, axis=0))
    assert (np.abs(everything - m.rmse_deg) / m.rmse_deg).max() > 0.05
    # Torque metrics still count every row.
    u = result.joint("u")
    np.testing.assert_allclose(m.rms_torque_nm, np.sqrt(np.mean(u**2, axis=0)), rtol=1e-5,
                               atol=1e-6)
    assert m.paused_s == pytest.approx(np.count_nonzero(mode == 2) * 0.001, abs=1e-9)
    assert m.paused_s > 3.0 and m.pauses == 2
    on_disk = read_run(result.run_dir).metrics
    assert on_disk.paused_s == m.paused_s and on_disk.pauses == 2


def test_gains_update_between_steps_reaches_the_controller(short):
    runner = SessionRunner(short, runs_dir=None)
    runner.call_at(100, lambda: runner.update_gains(AitsmcGains(alpha=4.0), source="test"))
    assert AitsmcGains().alpha == 10.0
    before, after = {}, {}
    runner.call_at(99, lambda: before.update(alpha=runner.plant.model["controller"]["alpha"][0]
                                             .copy()))
    runner.call_at(101, lambda: after.update(alpha=runner.plant.model["controller"]["alpha"][0]
                                             .copy()))
    result = runner.run()
    np.testing.assert_array_equal(before["alpha"], [10.0, 10.0])
    np.testing.assert_array_equal(after["alpha"], [4.0, 4.0])
    gains = [e for e in result.events if e.kind == "gains"]
    assert len(gains) == 1 and gains[0].t_s == pytest.approx(0.1) and '"alpha":4.0' in \
        gains[0].detail
    with pytest.raises(InvalidInputError, match="AitsmcGains"):
        runner.update_gains(PdGravityGains())


def test_a_paced_run_follows_the_wall_clock_and_its_ring_grows():
    runner = SessionRunner(short_session(duration_s=1.5), runs_dir=None,
                           keep_samples=False, ring=True)
    counts = []
    thread = threading.Thread(target=lambda: runner.run(paced=True))
    thread.start()
    while thread.is_alive():
        counts.append(runner.snapshot().sample_count)
        thread.join(0.2)
    result = runner.result
    assert result is not None and result.ran_as_planned  # 1.5 s, then the safe stop
    assert result.metrics.wall_time_s >= 1.4  # paced, not as fast as possible
    last = runner.snapshot()
    assert last.sample_count == -(-result.metrics.steps // 10) > 150  # every 10th step
    assert counts[0] < last.sample_count
    assert last.samples.shape[1] == LAYOUT.width
    assert last.status == Status.STOPPED
    assert result.metrics.lag is not None and result.metrics.lag["samples"] > 100


def test_the_same_loop_gives_the_same_numbers_paced_and_headless():
    session = short_session(duration_s=1.0)
    headless = run_session(session, runs_dir=None)
    live = SessionRunner(session, runs_dir=None).run(paced=True)
    np.testing.assert_array_equal(headless.joint("u"), live.joint("u"))


def test_a_batch_gives_each_arm_what_it_would_give_alone():
    sessions = [short_session(subject=s, seed=i, condition={"kind": kind})
                for i, (s, kind) in enumerate(zip(subjects(4, seed=1),
                                                  ["relaxed", "spastic", "rigid", "resisting"],
                                                  strict=True))]
    together = Runner(sessions, keep_samples=True).run()
    for session, result in zip(sessions, together, strict=True):
        alone = run_session(session, runs_dir=None)
        assert result.status == alone.status and result.ran_as_planned
        np.testing.assert_allclose(result.joint("q"), alone.joint("q"), rtol=0, atol=1e-12)
        assert result.metrics.rmse_deg == alone.metrics.rmse_deg


def test_one_arms_fault_stops_that_arm_only(tmp_path, rig):
    rig(saturation_fault_s=10.0)  # let the tracking error grow instead
    calm = short_session(duration_s=3.0)
    weak = short_session(duration_s=3.0, safety=SafetyConfig(torque_limit_nm=(40.0, 1.5)))
    results = Runner([calm, weak, calm], runs_dir=tmp_path, keep_samples=True).run()
    assert [r.status for r in results] == [Status.STOPPED, Status.FAULT, Status.STOPPED]
    assert results[0].ran_as_planned and results[2].ran_as_planned  # the duration reached
    assert results[1].reason.startswith("tracking error ")
    assert len(results[1].t) < 3000 < len(results[0].t) == len(results[2].t)
    for result in results:  # each arm's record has exactly its own rows
        assert read_run(result.run_dir).metrics.steps == len(result.t) == len(
            load_samples(result.run_dir)["t"])
    np.testing.assert_array_equal(results[0].joint("q"), results[2].joint("q"))


def test_ctrl_c_in_a_caller_brings_the_arm_to_rest_and_keeps_every_step(tmp_path):
    """A KeyboardInterrupt in the loop's thread: like Stop (the safe stop runs to rest),
    then it reaches the caller; the record has every step, steps equal rows."""
    runner = SessionRunner(short_session(duration_s=5.0), runs_dir=tmp_path)

    def interrupt():
        raise KeyboardInterrupt

    runner.call_at(1234, interrupt)
    with pytest.raises(KeyboardInterrupt):
        runner.run()
    info = read_run(runner.run_dir)
    assert info.status == "stopped" and info.metrics.stop_reason == "interrupted (Ctrl-C)"
    samples = load_samples(runner.run_dir)
    assert info.metrics.steps == len(samples["t"]) > 1234
    assert samples["mode"][1233] == 0 and samples["mode"][-1] == 1
    assert np.degrees(np.abs([samples["dq_shoulder"][-1], samples["dq_elbow"][-1]])).max() < 2


def test_an_error_in_the_loop_brings_the_arm_to_rest_before_it_is_raised(tmp_path):
    runner = SessionRunner(short_session(duration_s=5.0), runs_dir=tmp_path)

    def bug():
        raise RuntimeError("a bug in the loop")

    runner.call_at(1500, bug)
    with pytest.raises(RuntimeError, match="a bug in the loop"):
        runner.run()
    result = runner.result
    assert result.status == Status.FAULT
    assert result.reason == "internal error: RuntimeError: a bug in the loop"
    assert result.samples["mode"][-1] == 1  # a safe stop ran
    assert np.degrees(np.abs(result.joint("dq")[-1])).max() < 2.0
    info = read_run(runner.run_dir)
    assert info.metrics.fault_reason == result.reason
    assert info.metrics.steps == len(load_samples(runner.run_dir)["t"])


def test_a_record_that_cannot_be_written_stops_the_session_safely(tmp_path, monkeypatch):
    """The disk fills up mid-run: recording stops, control goes on, the safe stop brings
    the arm to rest, and the result (and what could be written) says why."""
    import errno

    from rehab_app.recording import RunRecorder

    write = RunRecorder.write

    def write_until_full(self, rows):
        if self.rows > 1000:
            raise OSError(errno.ENOSPC, "No space left on device")
        write(self, rows)

    monkeypatch.setattr(RunRecorder, "write", write_until_full)
    result = SessionRunner(short_session(duration_s=5.0), runs_dir=tmp_path).run()
    assert result.status == Status.FAULT
    assert result.reason == "record incomplete: disk full"
    assert result.samples["mode"][-1] == 1
    assert np.degrees(np.abs(result.joint("dq")[-1])).max() < 2.0
    info = read_run(result.run_dir)
    assert info.metrics.fault_reason == "record incomplete: disk full"


def test_a_full_disk_for_real(tmp_path):
    """The same on a real file system that fills up."""
    with small_disk(tmp_path) as disk:
        result = SessionRunner(short_session(duration_s=5.0), runs_dir=disk).run()
        assert result.status == Status.FAULT
        assert result.reason.startswith("record incomplete: disk full")
        assert np.degrees(np.abs(result.joint("dq")[-1])).max() < 2.0


def test_sample_ring_returns_the_latest_rows_in_order():
    ring = SampleRing(capacity=8, width=2)
    for i in range(11):
        ring.extend(np.array([[i, -i]]))
    rows = ring.latest(3)
    np.testing.assert_array_equal(rows[:, 0], [8, 9, 10])
    assert ring.latest().shape == (4, 2)  # at most half the capacity
    assert ring.count == 11 and len(ring) == 8


def test_sample_ring_reader_never_sees_torn_windows():
    ring = SampleRing(capacity=1000, width=3)
    stop = threading.Event()

    def writer():
        i = 0
        while not stop.is_set():
            ring.extend(np.array([[i, i, i], [i + 1, i + 1, i + 1]], dtype=float))
            i += 2

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        for _ in range(200):
            rows = ring.latest(200)
            if len(rows) > 1:
                assert (np.diff(rows[:, 0]) == 1).all()
                assert (rows[:, 0] == rows[:, 2]).all()
    finally:
        stop.set()
        thread.join()


def test_interrupted_runs_are_marked_incomplete(tmp_path):
    runner = SessionRunner(short_session(duration_s=2.0), runs_dir=tmp_path)
    seen = {}

    def peek():
        seen["status"] = read_run(runner.run_dir).status
        seen["rows"] = len(load_samples(runner.run_dir)["t"])

    runner.call_at(1200, peek)
    runner.run()
    assert seen["status"] == "incomplete"
    assert 750 <= seen["rows"] <= 1200  # handed to the OS every 0.25 s of simulated time
    assert read_run(runner.run_dir).metrics.ran_as_planned


def test_protocol_time_and_repetition_progress(short):
    runner = SessionRunner(short_session(duration_s=3.0), runs_dir=None)
    runner.run()
    snap = runner.snapshot()
    assert snap.progress == 1.0 and snap.repetition == (1, 1)
    assert math.isclose(snap.protocol_t_s, 3.0)


def test_pacer_lag_statistics_cover_every_wake_up():
    now = [0.0]
    pacer = Pacer(0.001, paced=True, clock=lambda: now[0])
    pacer.start()
    lags_ms = [0.0] * 980 + [2.0] * 15 + [30.0] * 4 + [1500.0]
    for k, lag_ms in enumerate(lags_ms, start=1):
        now[0] = k * 0.001 + lag_ms / 1000
        pacer.record_lag(k)
    stats = pacer.lag_stats()
    assert stats["samples"] == 1000
    assert stats["p50_s"] <= Pacer.LAG_BIN_S
    assert 0.002 <= stats["p99_s"] <= 0.002 + Pacer.LAG_BIN_S
    assert stats["max_s"] == pytest.approx(1.5)
    assert pacer.recent_max_lag_s() == pytest.approx(1.5)


@pytest.mark.slow
def test_the_kernels_run_as_plain_python_with_the_same_numbers(tmp_path):
    """With NUMBA_DISABLE_JIT=1 every kernel runs as the Python it is written in (for a
    debugger); a short session gives the compiled engine's numbers."""
    import subprocess
    import sys

    from tests.conftest import REPO

    code = (
        "import numpy as np, sys\n"
        "from rehab_app.engine.runner import run_session\n"
        "from tests.conftest import short_session\n"
        "s = short_session(duration_s=0.3, condition={'kind': 'resisting', "
        "'mean_interval_s': 0.2}, plant={'encoder': {'resolution_deg': 0.01}})\n"
        f"r = run_session(s, runs_dir={str(tmp_path)!r})\n"
        f"np.save({str(tmp_path / 'q.npy')!r}, r.joint('q'))\n"
    )
    env = {**__import__("os").environ, "NUMBA_DISABLE_JIT": "1"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    plain = np.load(tmp_path / "q.npy")
    compiled = run_session(short_session(duration_s=0.3, condition={
        "kind": "resisting", "mean_interval_s": 0.2}, plant={"encoder": {"resolution_deg": 0.01}}),
        runs_dir=None).joint("q")
    np.testing.assert_allclose(plain, compiled, rtol=0, atol=1e-12)

"""A full disk: the run stops safely and its record still says so — ``metrics.json``
written into the space reserved when the run started, ``samples.csv`` ending at its last
complete row — on a real file system that fills up (a small tmpfs) and, for the rarer
failures, at the operating system's write."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from rehab_app.engine.layout import LAYOUT
from rehab_app.engine.runner import SessionRunner, Status
from rehab_app.errors import RecordingError
from rehab_app.metrics import Metrics
from rehab_app.recording import RESERVE_BYTES, RESERVE_NAME, RunRecorder, load_samples, read_run
from tests.conftest import short_session
from tests.rigs import small_disk

DISK_FULL = "record incomplete: disk full"


def assert_whole_rows(path) -> int:
    """Every line of ``samples.csv`` is a complete row; how many rows."""
    raw = path.read_bytes()
    assert raw.endswith(b"\n"), "samples.csv ends mid-line"
    lines = raw.split(b"\n")[1:-1]
    assert all(line.count(b",") == LAYOUT.width - 1 for line in lines)
    return len(lines)


def test_a_full_disk_leaves_a_record_that_says_so(tmp_path):
    with small_disk(tmp_path) as disk:
        result = SessionRunner(short_session(duration_s=5.0), runs_dir=disk).run()
        assert result.status == Status.FAULT and result.reason == DISK_FULL
        assert np.degrees(np.abs(result.joint("dq")[-1])).max() < 2.0  # brought to rest
        run = result.run_dir
        assert {p.name for p in run.iterdir()} == {"session.json", "samples.csv",
                                                   "metrics.json"}
        info = read_run(run)
        assert info.status == "fault" and info.metrics.fault_reason == DISK_FULL
        kinds = [(e["kind"], e["detail"]) for e in info.metrics.events]
        assert ("fault", DISK_FULL) in kinds and kinds[-1] == ("end", "fault")
        rows = assert_whole_rows(run / "samples.csv")
        assert 0 < rows == info.metrics.extra["samples_recorded"] < info.metrics.steps
        assert info.metrics.steps == len(result.t)
        last = info.metrics.extra["last_sample"]  # the safe stop's end, which the disk lacks
        assert last["t"] == pytest.approx(result.t[-1]) and last["mode"] == 1.0
        assert max(abs(last["dq_shoulder"]), abs(last["dq_elbow"])) < np.radians(2.0)
        samples = load_samples(run)
        np.testing.assert_allclose(samples["q_elbow"], result.samples["q_elbow"][:rows],
                                   rtol=1e-8, atol=1e-12)


def test_a_run_that_cannot_reserve_its_ending_does_not_start(tmp_path):
    with small_disk(tmp_path) as disk:
        free = os.statvfs(disk)
        (disk / "filler").write_bytes(bytes(free.f_bavail * free.f_frsize - RESERVE_BYTES // 2))
        runner = SessionRunner(short_session(duration_s=1.0), runs_dir=disk)
        with pytest.raises(RecordingError, match="cannot start the record in .*: the disk "
                           "is full"):
            runner.run()
        assert runner.result.status == Status.FAULT
        assert runner.result.reason.startswith("the session could not start: cannot start "
                                               "the record in ")
        assert len(runner.result.samples["t"]) == 0  # the arm never moved
        assert [p.name for p in disk.iterdir()] == ["filler"]  # no half-made run folder


def test_a_write_that_fails_part_way_is_cut_back_to_the_last_complete_row(tmp_path,
                                                                          monkeypatch):
    """The operating system takes part of a write, then reports the disk full."""
    recorder = RunRecorder(tmp_path, {"name": "x"}, flush_rows=10)
    recorder.write(np.ones((10, LAYOUT.width)))
    real_write = os.write

    def half_then_full(fd, data):
        if len(data) > 100:
            return real_write(fd, bytes(data[:len(data) // 2]))
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "write", half_then_full)
    with pytest.raises(OSError):
        recorder.write(np.full((10, LAYOUT.width), 2.0))
    monkeypatch.setattr(os, "write", real_write)
    assert assert_whole_rows(tmp_path / "samples.csv") == 10
    assert recorder.rows_on_disk == 10
    recorder.finish(Metrics(status="fault", fault_reason=DISK_FULL))
    assert read_run(tmp_path).metrics.fault_reason == DISK_FULL
    assert not (tmp_path / RESERVE_NAME).exists()


def test_metrics_that_do_not_fit_keep_their_first_and_last_events(tmp_path, monkeypatch):
    import rehab_app.recording as recording

    recorder = RunRecorder(tmp_path, {"name": "x"}, flush_rows=10)
    events = tuple({"t_s": k, "kind": "gains", "detail": "x" * 200, "source": ""}
                   for k in range(500))
    real = recording.write_json

    def full_for_large(path, data):
        if len(data.get("events", [])) > 100:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, data)

    monkeypatch.setattr(recording, "write_json", full_for_large)
    recorder.finish(Metrics(status="stopped", stop_reason="stopped by the user", events=events))
    kept = read_run(tmp_path).metrics
    assert kept.status == "stopped" and len(kept.events) == 41
    assert kept.events[20]["detail"] == "460 events left out: the disk was full"
    assert kept.events[0]["t_s"] == 0 and kept.events[-1]["t_s"] == 499

"""How a run folder is listed (rehab_app.run_folders): with its status only when its files
agree, damaged with why otherwise."""

from __future__ import annotations

import json
import shutil

import pytest

from rehab_app.engine.runner import run_session
from rehab_app.recording import read_run
from rehab_app.run_folders import list_run_folders, run_state
from tests.conftest import short_session


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    return run_session(short_session(1.0), runs_dir=runs, keep_samples=False).run_dir


def _copy(good_run, tmp_path, name="run"):
    run = tmp_path / "runs" / name
    shutil.copytree(good_run, run)
    return run


def _cut_rows(run, keep: int) -> None:
    lines = (run / "samples.csv").read_bytes().splitlines(keepends=True)
    (run / "samples.csv").write_bytes(b"".join(lines[:1 + keep]))


def _metrics(run, **changes) -> None:
    data = json.loads((run / "metrics.json").read_text())
    data.update(changes)
    (run / "metrics.json").write_text(json.dumps(data))


def test_a_whole_run_is_listed_with_its_status(good_run, tmp_path):
    run = _copy(good_run, tmp_path)
    info = run_state(run)
    assert info.status == read_run(run).status in ("completed", "stopped")  # as recorded
    assert info.problem is None
    assert [r.status for r in list_run_folders(tmp_path / "runs")] == [info.status]


def test_a_run_whose_disk_filled_is_listed_with_its_status_and_the_rows_it_kept(good_run,
                                                                               tmp_path):
    run = _copy(good_run, tmp_path)
    _cut_rows(run, 400)
    _metrics(run, status="fault", fault_reason="record incomplete: disk full",
             samples_recorded=400)
    info = run_state(run)
    assert (info.status, info.problem) == ("fault", None)
    _metrics(run, samples_recorded=401)
    assert run_state(run).problem == "samples.csv has 400 rows, metrics.json says 401 recorded"
    _metrics(run, samples_recorded=10**6)
    assert "samples_recorded 1000000 is not a count of rows" in run_state(run).problem


def test_a_run_still_recording_is_incomplete_whatever_its_rows(good_run, tmp_path):
    run = _copy(good_run, tmp_path)
    (run / "metrics.json").write_text('{"status": "incomplete"}')
    _cut_rows(run, 123)
    with open(run / "samples.csv", "ab") as f:
        f.write(b"0.124,0.1")  # a row being written
    assert run_state(run).status == "incomplete" and not run_state(run).damaged
    (run / "samples.csv").unlink()  # not begun yet
    assert run_state(run).status == "incomplete"
    (run / "samples.csv").write_text("t,q\n")  # but not someone else's samples
    assert run_state(run).damaged


def test_rows_are_counted_again_when_the_file_changes(good_run, tmp_path):
    run = _copy(good_run, tmp_path)
    assert not run_state(run).damaged
    _cut_rows(run, 10)
    assert run_state(run).problem.startswith("samples.csv has 10 rows, metrics.json says ")

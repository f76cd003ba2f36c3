"""`rehab-app sweep`: dimensions and gain grids, rows written as they arrive, resuming a
killed sweep, and the same rows on a Dask cluster (a LocalCluster of worker processes on
loopback, started by the test) — even when one of its workers is killed mid-sweep."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from rehab_app.cli import main
from rehab_app.errors import InvalidInputError
from rehab_app.metrics import row_ran_as_planned
from rehab_app.sweeps import GridAxis, SweepFolder, parse_grid, plan, plan_digest
from tests.conftest import REPO, SESSIONS

PAPER = str(SESSIONS / "paper-reproduction.json")
SMALL = ["--session", PAPER, "--subjects", "4", "--controllers", "aitsmc,itsm",
         "--grid", "alpha=5:15:3", "--duration", "4", "--quiet"]
"""24 runs of 4 s: small enough for a test, several batches."""


def _rows(folder) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO((folder / "sweep.csv").read_text())))


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    assert main(["sweep", *SMALL, "--out", str(out)]) == 0
    return _rows(out)


def test_a_grid_is_a_range_or_a_list():
    assert parse_grid("alpha=1:5:5") == GridAxis("alpha", (1.0, 2.0, 3.0, 4.0, 5.0))
    assert parse_grid("gamma_theta=1,10,100") == GridAxis("gamma_theta", (1.0, 10.0, 100.0))
    for bad in ("alpha", "alpha=", "alpha=1:5", "alpha=a,b", "alpha=1:5:0", "Alpha=1",
                "alpha=1,nan", "alpha=1:2:5000"):
        with pytest.raises(InvalidInputError) as refused:
            parse_grid(bad)
        assert "--grid" in str(refused.value)


def test_every_combination_is_one_run_with_every_swept_value_a_column(local_rows):
    assert len(local_rows) == 4 * 2 * 3
    assert [int(r["run"]) for r in local_rows] == list(range(24))
    assert {(r["subject"], r["controller"], r["alpha"]) for r in local_rows} == {
        (str(s), c, f"{a:.1f}") for s in range(4) for c in ("aitsmc", "itsm")
        for a in (5.0, 10.0, 15.0)}
    assert all(row_ran_as_planned(r) for r in local_rows)
    # The gain really changed the run: the same subject and controller, other errors.
    by_alpha = {r["alpha"]: r["rmse_deg_shoulder"] for r in local_rows
                if r["subject"] == "0" and r["controller"] == "itsm"}
    assert len(set(by_alpha.values())) == 3


def test_a_grid_of_a_gain_no_swept_controller_has_is_refused(capsys):
    code = main(["sweep", "--session", PAPER, "--subjects", "1", "--controllers", "pd-gravity",
                 "--grid", "alpha=1,2", "--out", "/tmp/never-written"])
    assert code == 2
    err = capsys.readouterr().err
    assert "--grid" in err and "alpha" in err and "kp_nm_per_rad" in err
    assert not os.path.exists("/tmp/never-written/sweep.csv")


def test_a_grid_value_the_gain_does_not_allow_names_the_gain(capsys):
    code = main(["sweep", "--session", PAPER, "--subjects", "1", "--grid",
                 "sampling_margin=1,3", "--out", "/tmp/never-written"])
    assert code == 2
    assert "sampling_margin" in capsys.readouterr().err


@pytest.mark.slow
def test_an_existing_sweep_is_not_overwritten_and_resume_refuses_another_plan(tmp_path, capsys):
    assert main(["sweep", *SMALL, "--out", str(tmp_path)]) == 0
    before = (tmp_path / "sweep.csv").read_text()
    assert main(["sweep", *SMALL, "--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err
    other = [a if a != "alpha=5:15:3" else "alpha=5:15:4" for a in SMALL]
    assert main(["sweep", *other, "--resume", "--out", str(tmp_path)]) == 2
    assert "other arguments" in capsys.readouterr().err
    assert (tmp_path / "sweep.csv").read_text() == before
    # Resuming a finished sweep runs nothing and changes nothing.
    assert main(["sweep", *SMALL, "--resume", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "sweep.csv").read_text() == before


def test_rows_are_appended_once_and_a_half_written_line_is_dropped(tmp_path):
    from rehab_app.session_files import load_session
    from rehab_app.sweeps import generated_subjects

    runs = plan([load_session(PAPER)], generated_subjects(2, 0), duration_s=2.0)
    columns = [*dict(runs[0].labels), "status"]
    folder = SweepFolder(tmp_path, columns, plan_digest(runs), resume=False)
    folder.write_info(finished=False)
    folder.append([{"run": 0, "status": "completed"}, {"run": 1, "status": "fault"}])
    folder.append([{"run": 1, "status": "fault"}])  # a retried batch: not written twice
    with open(tmp_path / "sweep.csv", "a") as f:
        f.write("2,paper-reproduction,1")  # killed mid-write
    again = SweepFolder(tmp_path, columns, plan_digest(runs), resume=True)
    assert sorted(again.done) == [0, 1]
    assert (tmp_path / "sweep.csv").read_text().endswith("fault\n")
    assert [r["run"] for r in again.finish()] == ["0", "1"]


@pytest.mark.slow
def test_a_sweep_killed_halfway_resumes_to_the_same_table(tmp_path, local_rows):
    """SIGKILL once some rows are on the disk (no chance to clean up), then --resume: the
    table equals the sweep that was never interrupted, row for row."""
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "rehab_app", "sweep", *SMALL, "--workers", "1",
               "--out", str(out)]
    proc = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            csv_path = out / "sweep.csv"
            if csv_path.exists() and csv_path.read_text().count("\n") >= 9:  # ≥ 8 rows
                break
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    partial = _rows(out)
    assert 8 <= len(partial) < 24
    assert json.loads((out / "sweep.json").read_text())["finished"] is False
    assert main(["sweep", *SMALL, "--resume", "--out", str(out)]) == 0
    assert _rows(out) == local_rows
    assert json.loads((out / "sweep.json").read_text())["finished"] is True


@pytest.mark.slow
def test_a_sweep_on_a_local_dask_cluster_equals_the_local_sweep(tmp_path, local_rows):
    pytest.importorskip("distributed")
    assert main(["sweep", *SMALL, "--scheduler", "local:2", "--out", str(tmp_path)]) == 0
    assert _rows(tmp_path) == local_rows
    assert "Dask" in json.loads((tmp_path / "sweep.json").read_text())["where"]


@pytest.mark.slow
def test_killing_a_dask_worker_mid_sweep_loses_no_row_and_repeats_none(tmp_path, local_rows):
    """Two worker processes; once the first rows are in, one worker's process is killed.
    The scheduler runs its batches again on the other (or on its restarted nanny) and
    every run's row is in sweep.csv exactly once, equal to the local sweep's."""
    distributed = pytest.importorskip("distributed")
    from rehab_app.engine.sweep import OUTCOME_COLUMNS, run_sweep
    from rehab_app.session_files import load_session
    from rehab_app.sweeps import generated_subjects

    runs = plan([load_session(PAPER)], generated_subjects(4, 0), controllers=["aitsmc", "itsm"],
                grids=[parse_grid("alpha=5:15:3")], duration_s=4.0)
    folder = SweepFolder(tmp_path, [*dict(runs[0].labels), *OUTCOME_COLUMNS],
                         plan_digest(runs), resume=False)
    folder.write_info(finished=False)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    client = distributed.Client(cluster)
    try:
        pids = client.run(os.getpid)
        killed = []

        def on_rows(rows):
            folder.append(rows)
            if not killed:  # after the first batch: kill a worker that still has work
                victim = max(pids.values())
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)

        run_sweep(runs, workers=2, executor=client.get_executor(pure=False),
                  on_rows=on_rows, max_batch=3)
        assert killed
    finally:
        client.close()
        cluster.close()
    rows = folder.finish()
    assert [int(r["run"]) for r in rows] == list(range(24))  # each exactly once
    assert rows == local_rows


def _garbage_server():
    """A TCP server on 127.0.0.1 that answers every connection with bytes that are not
    Dask's protocol; (port, stop)."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.2)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            with conn:
                conn.sendall(b"\xff" * 64 + b"HTTP/1.1 400 Bad Request\r\n\r\n" * 8)
        server.close()

    threading.Thread(target=serve, daemon=True).start()
    return server.getsockname()[1], stop


def _closed_port() -> int:
    import socket

    with socket.create_server(("127.0.0.1", 0)) as s:
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_scheduler_that_is_not_there_or_not_dask_is_one_line_naming_it(tmp_path):
    port, stop = _garbage_server()
    try:
        for address, why in ((f"tcp://127.0.0.1:{_closed_port()}", "none answered"),
                             (f"tcp://127.0.0.1:{port}", "does not speak Dask's protocol"),
                             ("tcp://127.0.0.1:70000", "a port from 1 to 65535"),
                             ("tcp://127.0.0.1", "tcp://HOST:PORT")):
            out = tmp_path / str(len(address))
            t0 = time.monotonic()
            proc = subprocess.run(
                [sys.executable, "-m", "rehab_app", "sweep", "--session", PAPER, "--subjects",
                 "1", "--duration", "1", "--quiet", "--scheduler", address, "--out", str(out)],
                cwd=REPO, capture_output=True, text=True, timeout=120)
            assert time.monotonic() - t0 < 30.0  # 20 s of connecting, then an internal error
            assert proc.returncode == 2, proc.stderr
            assert proc.stderr.startswith(f"rehab-app: error: --scheduler = '{address}': ")
            assert why in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
            assert not (out / "sweep.csv").exists()  # nothing begun: run it again as it was
    finally:
        stop.set()


def test_a_scheduler_host_that_does_not_resolve_is_one_line(tmp_path, monkeypatch, capsys):
    import socket

    def resolver(host, *args, **kwargs):  # the answer of a resolver, none asked
        if host.endswith(".invalid"):
            raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")
        raise AssertionError(f"only the .invalid name is looked up here, not {host}")

    monkeypatch.setattr(socket, "getaddrinfo", resolver)
    code = main(["sweep", "--session", PAPER, "--subjects", "1", "--duration", "1", "--quiet",
                 "--scheduler", "tcp://scheduler.invalid:8786", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 2
    assert err == ("rehab-app: error: --scheduler = 'tcp://scheduler.invalid:8786': a host "
                   "that resolves: scheduler.invalid does not (Name or service not known)\n")


def test_resume_drops_every_row_the_sweep_could_not_have_written_and_runs_it_again(tmp_path,
                                                                                   capsys):
    args = ["sweep", "--session", PAPER, "--subjects", "3", "--duration", "1", "--quiet",
            "--workers", "1", "--out", str(tmp_path)]
    assert main(args) == 0
    capsys.readouterr()
    good = _rows(tmp_path)
    assert len(good) == 3 and all(r["rmse_deg_elbow"] for r in good)
    rows = [dict(r) for r in good]
    rows.append(dict(good[0], rmse_deg_elbow="0.5"))        # run 0 twice: which is true?
    rows[1] = dict(rows[1], rmse_deg_shoulder="nan")         # never written: empty if none
    rows[2] = dict(rows[2], height_m="1.99")                 # not the plan's subject 2
    rows.append(dict(good[0], run="17"))                     # no run 17 in this plan
    rows.append(dict(good[0], run="٠"))                      # not a run id
    rows.append(dict(good[0], status="great"))               # not an outcome (run 0 again)
    with open(tmp_path / "sweep.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(good[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    assert main([*args, "--resume"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert any("run 0: 2 rows" in line and "run 0 runs again" in line for line in err), err
    expected = [("'1'", "rmse_deg_shoulder 'nan' is not a finite number", "run 1 runs again"),
                ("'2'", "height_m is '1.99'", "run 2 runs again"),
                ("'17'", "its run id is not one of this sweep's runs", "dropped"),
                ("'٠'", "its run id is not one of this sweep's runs", "dropped"),
                ("'0'", "status 'great' is not one of", "run 0 runs again")]
    for run, why, then in expected:
        assert any(f"(run {run}): {why}" in line and then in line for line in err), (run, err)
    assert len(err) == 6  # every kept row was bad: nothing to resume from
    assert _rows(tmp_path) == good  # each run once, as a fresh sweep writes it


def test_a_row_as_the_sweep_writes_it_is_kept():
    from rehab_app.sweep_folder import row_problem

    labels = {"run": 0, "subject": 0, "alpha": None}
    row = {"run": "0", "subject": "0", "alpha": "", "status": "error", "fault_reason": "x",
           "warnings": "0", "stopped_at_s": "", "rmse_deg_elbow": "", "energy_j": "1e-05"}
    assert row_problem(row, labels) is None  # an engine error: every metric empty
    assert row_problem({**row, "status": "fault", "rmse_deg_elbow": "2.5"}, labels) is None
    for change in ({"warnings": "-1"}, {"warnings": "1.5"}, {"energy_j": "inf"},
                   {"energy_j": "1_0"}, {"alpha": "5.0"}, {"status": ""}):
        assert row_problem({**row, **change}, labels) is not None, change

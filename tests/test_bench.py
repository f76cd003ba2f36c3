"""Benchmarks: the peer loop tracks like the engine, the sweep and both benchmark commands
run on a tiny size and produce well-formed output (no timing is asserted)."""

from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import io
import json
import pickle

import numpy as np
import pytest

from rehab_app.bench.common import csv_text, markdown_table
from rehab_app.bench.controller_summary import fault_kind
from rehab_app.bench.controllers import CSV_COLUMNS, ControllersParams, make_runs
from rehab_app.bench.live import LiveResult, lag_drift_ms_per_min, measure_one
from rehab_app.bench.precision import PrecisionParams
from rehab_app.bench.speed import SpeedParams, make_targets, measure_headless
from rehab_app.bench.workload import speed_session
from rehab_app.cli import main
from rehab_app.cli.parser import build_parser
from rehab_app.controllers import CONTROLLER_NAMES
from rehab_app.device import limits_of
from rehab_app.engine.kernels import safety as ks
from rehab_app.engine.runner import Runner, run_session
from rehab_app.engine.sweep import OUTCOME_COLUMNS, run_batch, run_sweep
from rehab_app.population import members, subject_seed
from rehab_app.safety import fault_message
from rehab_app.session_files import list_sessions
from tests.conftest import SESSIONS, short_session


def test_the_peer_loop_computes_what_the_engine_computes():
    """The speed benchmark's peer — a plain MuJoCo loop with the robust AITSMC written
    again in floats — and the engine, on the same session without a patient model (the
    peer has none): the same trajectory to 0.005° and torques to 0.01 N·m (the peer holds
    the Coulomb friction over each step). An independent check of the compiled law."""
    pytest.importorskip("mujoco")
    from rehab_app.bench.peer import run_peer
    from tests.test_plant import NO_PATIENT

    session = speed_session(10.0).with_changes(condition=NO_PATIENT)
    peer = run_peer(session)
    ours = run_session(session, runs_dir=None)
    assert peer.steps == ours.metrics.steps == 10_000
    assert peer.samples.shape == (10_000, 10)
    np.testing.assert_allclose(np.degrees(peer.samples[:, 0:2]), np.degrees(ours.joint("q")),
                               rtol=0, atol=0.005)
    np.testing.assert_allclose(peer.samples[:, 8:10], ours.joint("u"), rtol=0, atol=0.01)
    # The RMSE is about 0.001° now, so the friction difference shows in it: 5 %, or 1e-4°.
    np.testing.assert_allclose(peer.rmse_deg(), ours.metrics.rmse_deg, rtol=0.05, atol=1e-4)


def test_runs_are_self_contained_small_and_seeded_per_subject():
    sessions = [e.session for e in list_sessions(SESSIONS)][:2]
    population = members(3, seed=5)
    runs = make_runs(sessions, population, seed=5, duration_s=1.0)
    assert len(runs) == len(CONTROLLER_NAMES) * len(sessions) * len(population)
    for run in runs:
        labels = dict(run.labels)
        session = run.session()
        assert session.controller.name == labels["controller"]
        assert session.subject == population[labels["subject"]].subject
        assert session.seed == subject_seed(5, labels["subject"])
        assert session.duration_s == 1.0
    assert len({subject_seed(5, i) for i in range(50)}) == 50
    assert len(pickle.dumps(runs[0])) < 5_000
    assert pickle.loads(pickle.dumps(runs[0])) == runs[0]


def test_a_sweep_runs_on_any_executor_and_its_rows_are_the_batch_rows():
    sessions = [e.session for e in list_sessions(SESSIONS) if e.name == "paper-reproduction"]
    runs = make_runs(sessions, members(2, seed=0), seed=0, duration_s=0.5,
                     controllers=("aitsmc", "pd-gravity"))
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as executor:
        rows = run_sweep(runs, executor=executor)
    assert [r["controller"] for r in rows] == ["aitsmc", "pd-gravity"] * 2
    assert rows == run_batch(runs)  # batches of any size give the same rows
    alone = run_session(runs[1].session(), runs_dir=None)
    assert rows[1]["rmse_deg_elbow"] == alone.metrics.rmse_deg[1]
    assert set(rows[0]) == set(dict(runs[0].labels)) | set(OUTCOME_COLUMNS)


def test_an_engine_error_in_a_batch_is_recorded_not_raised(monkeypatch):
    sessions = [e.session for e in list_sessions(SESSIONS)][:1]
    runs = make_runs(sessions, members(2), seed=0, duration_s=0.5, controllers=("aitsmc",))

    def broken_run(self, *args, **kwargs):
        raise FloatingPointError("overflow in the plant")

    monkeypatch.setattr(Runner, "run", broken_run)
    rows = run_batch(runs)
    assert [r["status"] for r in rows] == ["error", "error"]
    assert rows[0]["fault_reason"] == "FloatingPointError: overflow in the plant"


def supervisor_reason(code: int, joint: int, value: float, limit: float, count: int) -> str:
    """The fault reason the supervisor writes (as a run's ``fault_reason``)."""
    fault = np.zeros((), dtype=ks.FAULT)
    fault["code"], fault["joint"] = code, joint
    fault["value"], fault["limit"], fault["count"] = value, limit, count
    return fault_message(fault, limits_of(short_session()), 0.001)


@pytest.mark.parametrize(("code", "joint", "value", "limit", "count", "kind"), [
    (ks.TRACKING_ERROR, 1, 0.215, 0.17, 250, "tracking error"),
    (ks.SATURATION, 0, 40.2, 40.0, 500, "torque saturated on shoulder"),
    (ks.CHATTERING, 1, 0.51, 1.5, 0, "torque chattering on elbow"),
    (ks.SPEED, 0, 3.5, 3.0, 0, "shoulder speed"),
    (ks.RANGE_OF_MOTION, 1, 2.4, 2.2, 0, "range of motion"),
    (ks.ESTIMATE_BOUND, -1, 1.2e4, 1e4, 0, "adaptive estimates norm"),
])
def test_fault_kinds_drop_the_numbers(code, joint, value, limit, count, kind):
    reason = supervisor_reason(code, joint, value, limit, count)
    assert any(c.isdigit() for c in reason), reason  # the reason has numbers to drop
    assert fault_kind(reason) == kind, reason


def test_a_missing_fault_reason_is_of_unknown_kind():
    assert fault_kind(None) == fault_kind("") == "unknown"


@pytest.mark.slow
def test_bench_controllers_command_writes_table_csv_json_and_figures(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["bench", "controllers", "--subjects", "2", "--duration", "2",
                 "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    n_sessions = len(list_sessions(SESSIONS))
    with open(out / "controllers.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == CSV_COLUMNS
        rows = list(reader)
    assert len(rows) == len(CONTROLLER_NAMES) * n_sessions * 2
    assert {r["controller"] for r in rows} == set(CONTROLLER_NAMES)
    assert {r["status"] for r in rows} <= {"completed", "stopped", "fault"}
    for r in rows:
        if r["status"] == "completed":
            # A measured, plausible error (not NaN, not a divergence) over the whole 2 s.
            assert 0.0 < float(r["rmse_deg_elbow"]) < 5.0 and float(r["duration_s"]) == 2.0
        else:
            assert r["fault_reason"]
    data = json.loads((out / "controllers.json").read_text())
    assert set(data["summary"]["by_controller"]) == set(CONTROLLER_NAMES)
    assert len(data["rows"]) == len(rows) and data["machine"]["cpu"]
    for r in rows:  # the first cycle's largest error beside the whole run's RMSE
        if r["status"] == "completed":
            assert 0.0 < float(r["first_cycle_max_error_deg_elbow"]) < 5.0
    assert "first-cycle max error °" in (out / "controllers.md").read_text()
    assert len(data["summary"]["by_controller_and_protocol"]) == len(CONTROLLER_NAMES) * n_sessions
    markdown = (out / "controllers.md").read_text()
    assert printed.strip() == markdown.strip()
    table_rows = [line for line in markdown.splitlines() if line.startswith("| ")]
    for name in CONTROLLER_NAMES:
        assert any(line.startswith(f"| {name} |") for line in table_rows)
    for png in ("controllers-tracking.png", "controllers-effort.png"):
        assert (out / png).read_bytes().startswith(b"\x89PNG")
        assert f"]({png})" in markdown


def test_benchmark_csv_keeps_text_with_commas_quotes_and_missing_values():
    rows = [{"protocol": 'elbow, "slow"', "rmse_deg_elbow": 0.0123, "fault_reason": None},
            {"protocol": "a\nb", "extra": 1}]
    text = csv_text(rows)
    assert text.splitlines()[0] == "protocol,rmse_deg_elbow,fault_reason,extra"
    read = list(csv.DictReader(io.StringIO(text)))
    assert read == [{"protocol": 'elbow, "slow"', "rmse_deg_elbow": "0.0123", "fault_reason": "",
                     "extra": ""},
                    {"protocol": "a\nb", "rmse_deg_elbow": "", "fault_reason": "", "extra": "1"}]
    assert csv_text(rows, ("extra", "protocol")).splitlines()[:2] == ["extra,protocol",
                                                                      ',"elbow, ""slow"""']


def test_markdown_cells_cannot_break_the_table():
    table = markdown_table(["a", "b|c"], [["x | y", "two\nlines"]]).splitlines()
    assert table == ["| a | b\\|c |", "|---|---|", "| x \\| y | two lines |"]


def test_bench_controllers_rejects_a_folder_without_sessions(tmp_path, capsys):
    code = main(["bench", "controllers", "--sessions", str(tmp_path), "--out", str(tmp_path)])
    assert code == 2
    assert "must contain at least one valid session file" in capsys.readouterr().err


@pytest.mark.slow
def test_the_sweep_command_writes_one_row_per_run(tmp_path, capsys):
    out = tmp_path / "sweep"
    code = main(["sweep", "--session", str(SESSIONS / "gentle-elbow.json"), "--subjects", "3",
                 "--conditions", "relaxed,spastic", "--controllers", "aitsmc,pd-gravity",
                 "--duration", "1", "--workers", "2", "--out", str(out), "--quiet"])
    assert code == 0
    with open(out / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 2 * 2
    assert [r["run"] for r in rows] == [str(i) for i in range(12)]
    assert {(r["condition"], r["controller"]) for r in rows} == {
        (c, k) for c in ("relaxed", "spastic") for k in ("aitsmc", "pd-gravity")}
    for column in ("height_m", "mass_kg", "sex", "status", "fault_reason", "rmse_deg_shoulder",
                   "rmse_steady_deg_elbow", "peak_torque_nm_elbow"):
        assert column in rows[0]
    record = json.loads((out / "sweep.json").read_text())
    assert record["runs"] == 12 and record["simulated_s"] == 12.0
    assert record["wall_time_s"] > 0 and record["machine"]["cores"]
    assert "12 runs" in capsys.readouterr().out


@pytest.mark.slow
def test_bench_speed_command_reports_every_figure_against_its_target(tmp_path, capsys):
    pytest.importorskip("mujoco")
    out = tmp_path / "out"
    code = main(["bench", "speed", "--duration", "1", "--repeats", "1", "--live-seconds", "2",
                 "--clients", "0,1", "--population", "4", "--warm-only", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    data = json.loads((out / "speed.json").read_text())
    assert printed.strip() == (out / "speed.md").read_text().strip()
    headless = data["headless"]
    for kind in ("engine", "peer", "engine, unrecorded"):  # 1 s cuts the protocol short:
        steps = headless[kind]["steps"]  # the engine's run ends with the safe stop
        assert (steps == 1000 if kind == "peer" else steps > 1000)
        assert headless[kind]["us_per_step_median"] > 0
    assert headless["ratio_peer_over_engine"] > 0
    parts = headless["breakdown_us_per_step"]
    assert parts["total"] == headless["engine"]["us_per_step_median"]
    assert data["population"]["statuses"] == {"stopped (duration reached)": 4}  # 1 s
    live = data["live"]
    assert [r["clients"] for r in live] == [0, 1]
    for r in live:
        assert r["error"] is None and r["status"] == "ran the whole window", r
        assert r["measured_s"] >= 2.0 and r["wakeups"] > 100
    assert live[1]["messages_per_client"][0] > 0, "the client kept reading the stream"
    for t in data["targets"]:
        assert t["result"] in ("PASS", "MISS", "n/a") and f"| {t['result']} |" in printed


def test_the_speed_benchmark_times_a_short_headless_session_in_each_loop(tmp_path):
    """The headless part of ``bench speed`` (the slow test above runs it all) on 0.2 s:
    each loop timed over the session's steps, the engine's time split into its parts
    (the engine's run also has the safe stop that ends it: 0.2 s cut a protocol short)."""
    pytest.importorskip("mujoco")
    headless = measure_headless(speed_session(0.2), repeats=1, tmp=tmp_path)
    for kind in ("engine", "peer", "engine, unrecorded"):
        figures = headless[kind]
        assert (figures["steps"] == 200 if kind == "peer" else figures["steps"] > 200)
        assert len(figures["us_per_step_all"]) == 1
        assert 0.0 < figures["us_per_step_min"] <= figures["us_per_step_median"]
        assert all(0.0 < e < 1.0 for e in figures["rmse_deg"]), (kind, figures["rmse_deg"])
    assert headless["ratio_peer_over_engine"] == pytest.approx(
        headless["peer"]["us_per_step_median"] / headless["engine"]["us_per_step_median"])
    parts = headless["breakdown_us_per_step"]
    assert parts["total"] == headless["engine"]["us_per_step_median"]
    assert 0.0 < parts["pinocchio.aba (4 calls)"] < parts["total"]
    assert (tmp_path / "timed-0").is_dir(), "the recorded engine run wrote its run folder"


@pytest.mark.parametrize(("which", "params"), [
    ("controllers", ControllersParams), ("precision", PrecisionParams), ("speed", SpeedParams)])
def test_a_benchmark_command_without_options_runs_the_default_parameters(which, params):
    """The command line's defaults are the parameters' defaults (``--out`` aside: it is
    resolved by the command line)."""
    args = build_parser().parse_args(["bench", which, "--out", "somewhere"])
    assert params.from_args(args) == params(out=args.out)
    with pytest.raises(dataclasses.FrozenInstanceError):
        params().out = args.out


def test_bench_speed_rejects_bad_client_counts(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "speed", "--clients", "1,x", "--out", str(tmp_path)])
    assert exit_.value.code == 2
    assert "--clients" in capsys.readouterr().err


def test_targets_say_pass_or_miss_from_the_figures():
    headless = {"engine": {"steps": 60_000, "us_per_step_median": 7.0},
                "peer": {"us_per_step_median": 14.0}, "ratio_peer_over_engine": 2.0}
    population = {"subjects": 100, "session_s": 60.0, "workers": 2, "wall_s": 12.0,
                  "in_command_s": 11.0, "statuses": {"completed": 100}}
    steady = LiveResult(3, "dashboard", browsers=3, measured_s=60.0, p50_ms=0.1, p99_ms=1.2,
                        max_ms=4.0, wakeups=59_000, status="ran the whole window")
    targets = {t.name: t for t in make_targets(headless, population, None, [steady])}
    assert targets["headless 60 s session, recorded, vs the peer"].verdict == "PASS"
    assert targets["population: rehab-app sweep, 100 subjects × 60 s"].verdict == "MISS"
    assert targets["live lag, 3 Chromium tabs"].verdict == "PASS"
    late = dataclasses.replace(steady, max_ms=25.0)
    targets = {t.name: t for t in make_targets(headless, population, None, [late])}
    assert targets["live lag, 3 Chromium tabs"].verdict == "MISS"


def test_lag_drift_ignores_isolated_spikes_but_sees_a_growing_lag():
    t = np.arange(600) * 0.1
    spiky = np.zeros(600)
    spiky[[50, 400, 590]] = 0.004
    assert lag_drift_ms_per_min(t, spiky) == 0.0
    growing = 1e-4 * t  # 0.1 ms more every second
    assert lag_drift_ms_per_min(t, growing) == pytest.approx(6.0, rel=0.05)


@pytest.mark.slow
def test_precision_benchmark_writes_the_table_the_estimators_and_the_population(tmp_path,
                                                                                 capsys):
    """A small `bench precision`: two controllers × 3 sensors × 3 subjects, the estimators,
    one subject × 4 conditions; the default controller's targets are met and the paper's
    law is stopped for chattering, as the README's table says."""
    import json

    from rehab_app.bench.precision import bench_precision

    code = bench_precision(PrecisionParams(population=1, population_duration_s=10.0,
                                           out=tmp_path, controllers=("aitsmc", "aitsmc-paper")))
    data = json.loads((tmp_path / "precision.json").read_text())
    assert code == 0, data["targets"]
    assert len(data["rows"]) == 18 and len(data["estimators"]) == 10
    assert {t["result"] for t in data["targets"]} <= {"PASS", "n/a"}
    ours = [r for r in data["rows"] if r["controller"] == "aitsmc"]
    assert all(r["status"] == "completed" for r in ours)
    paper = [r for r in data["rows"] if r["controller"] == "aitsmc-paper"]
    assert all("torque chattering" in (r["fault_reason"] or "") for r in paper)
    population = data["population"]["rows"]
    assert len(population) == 4 and all(r["theta_growth_per_s"] is not None
                                        for r in population)
    page = (tmp_path / "precision.md").read_text()
    assert "| aitsmc | 0.001° + 0.0005° noise | 1.69 m / 73 kg |" in page
    assert (tmp_path / "precision.csv").read_text().count("\n") == 18 + 10 + 4 + 1
    assert "# Precision benchmark" in capsys.readouterr().out


@pytest.mark.slow
def test_the_live_benchmark_runs_a_window_longer_than_the_watchdogs_time():
    """A client connected before the benchmark's own screen operates first and sends no
    heartbeat: the benchmark takes control and keeps its screen alive, so the session
    runs the whole window (7 s here, past the device's 5 s) instead of being stopped."""
    result = measure_one(1, window_s=7.0)
    assert result.error is None, result.error
    assert result.status == "ran the whole window", result.status
    assert result.measured_s >= 7.0

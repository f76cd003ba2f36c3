"""The session report: figures and metrics of completed, faulted, stopped and interrupted runs."""

from __future__ import annotations

import base64
import html
import json
import pathlib
import re
import shutil

import numpy as np
import pytest

from rehab_app.cli import main
from rehab_app.engine.runner import SessionRunner, Status, run_session
from rehab_app.errors import InvalidInputError
from rehab_app.human import Pulse
from rehab_app.plant import PlantOptions
from rehab_app.report import (
    REPORT_FILE,
    self_contained_html,
    write_report,
    write_report_download,
)
from rehab_app.report_data import read_run_record
from rehab_app.report_figures import envelope
from tests.conftest import SESSIONS, short_session

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def images_of(page: str) -> list[str]:
    return re.findall(r"<img src='([^']+)'", page)


def assert_figures_exist(run_dir: pathlib.Path, page: str) -> list[str]:
    images = images_of(page)
    assert images, "the page shows no figure"
    for name in images:
        path = run_dir / name
        assert path.parent == run_dir, "figures live next to the page"
        assert path.read_bytes().startswith(PNG_MAGIC)
    return images


@pytest.fixture(scope="module")
def completed_run(tmp_path_factory) -> pathlib.Path:
    session = short_session(4.0, description="Flexion <b>&</b> extension")  # the protocol's
    result = run_session(session, runs_dir=tmp_path_factory.mktemp("runs"), keep_samples=False)
    assert result.status == Status.COMPLETED
    return result.run_dir


def test_report_of_a_completed_run_shows_the_figures_and_the_metrics(completed_run):
    path = write_report(completed_run)
    assert path == completed_run / REPORT_FILE
    page = path.read_text(encoding="utf-8")
    images = assert_figures_exist(completed_run, page)
    assert {"report-position.png", "report-velocity.png", "report-torque.png",
            "report-error.png", "report-gain.png"} == set(images)
    metrics = json.loads((completed_run / "metrics.json").read_text())
    for key, digits in (("rmse_deg", 3), ("max_abs_error_deg", 3), ("peak_torque_nm", 2),
                        ("first_cycle_max_error_deg", 3),
                        ("chattering_nm_per_s", 1), ("chattering_rms_nm", 3), ("energy_j", 2)):
        for value in metrics[key]:
            assert f"<td>{value:.{digits}f}</td>" in page, key
    assert "Completed" in page and "incomplete" not in page.lower()
    assert "<link" not in page and "<script" not in page, "the page needs no other resource"


@pytest.mark.slow
def test_the_downloaded_report_is_the_page_with_its_figures_inside(completed_run):
    path, one_file = write_report_download(completed_run)
    linked = images_of(path.read_text(encoding="utf-8"))
    inlined = re.findall(r"<img src='data:image/png;base64,([^']+)'", one_file)
    assert len(inlined) == len(linked) == 5 and images_of(one_file) == [
        f"data:image/png;base64,{data}" for data in inlined]
    for data, name in zip(inlined, linked, strict=True):
        assert base64.b64decode(data) == (completed_run / name).read_bytes()
    assert one_file == self_contained_html(path), "the page on disk inlines to the same file"


def test_report_escapes_the_text_of_the_session_file(completed_run):
    page = write_report(completed_run).read_text(encoding="utf-8")
    assert "Flexion &lt;b&gt;&amp;&lt;/b&gt; extension" in page
    assert "<b>&" not in page


def test_report_of_a_faulted_run_marks_the_stop_and_says_why(tmp_path):
    push = Pulse(start_s=1.0, duration_s=1.0, torque_nm=(0.0, 60.0))
    session = short_session(3.0, plant=PlantOptions(external=(push,)))
    result = run_session(session, runs_dir=tmp_path, keep_samples=False)
    assert result.status == Status.FAULT
    page = write_report(result.run_dir).read_text(encoding="utf-8")
    assert_figures_exist(result.run_dir, page)
    stopped_at = result.metrics.stopped_at_s
    assert ">Fault<" in page
    assert f"at t = {stopped_at:.3f} s" in page
    assert html.escape(result.reason) in page
    assert "safe stop" in page


@pytest.mark.slow
def test_report_of_a_stopped_run_shows_the_reason_given(tmp_path):
    runner = SessionRunner(short_session(3.0), runs_dir=tmp_path, keep_samples=False)

    def stop_after_one_second(t_s: float, total_s: float) -> None:
        if t_s >= 1.0:
            runner.stop("the therapist pressed Stop")

    result = runner.run(progress=stop_after_one_second)
    assert result.status == Status.STOPPED
    page = write_report(result.run_dir).read_text(encoding="utf-8")
    assert ">Stopped<" in page
    assert "The session was stopped at t = " in page
    assert "the therapist pressed Stop" in page


@pytest.mark.slow
def test_report_shows_the_events_and_the_time_held_paused(tmp_path):
    runner = SessionRunner(short_session(3.0), runs_dir=tmp_path, keep_samples=False)
    runner.call_at(500, lambda: runner.pause(source="<therapist's tablet>"))
    runner.call_at(1500, lambda: runner.resume(source="<therapist's tablet>"))
    runner.call_at(2500, lambda: runner.stop("arm <b>tired</b> & sore", source="cli"))
    result = runner.run()
    assert result.status == Status.STOPPED
    page = write_report(result.run_dir).read_text(encoding="utf-8")
    events = page.split("<h3>Events</h3>", 1)[1].split("</table>", 1)[0]
    assert "<th>time (s)</th><th>what</th><th>detail</th><th>who asked</th>" in events
    rows = re.findall(r"<tr><td>([^<]*)</td><td>([^<]*)</td><td>([^<]*)</td><td>([^<]*)</td>"
                      r"</tr>", events)
    tablet = "&lt;therapist&#x27;s tablet&gt;"
    assert rows == [
        ("0.500", "pause", "", tablet),
        ("1.500", "resume", "", tablet),
        ("2.500", "stop", "arm &lt;b&gt;tired&lt;/b&gt; &amp; sore", "cli"),
        (f"{result.metrics.duration_s:.3f}", "end", "stopped", "–"),  # at rest
    ]
    assert "<b>tired" not in page and "<therapist" not in page
    paused_s = result.metrics.paused_s
    assert paused_s == pytest.approx(0.5, abs=2e-3)  # 1.0 s to resume, less the 0.5 s ramp
    assert (f"<tr><th scope='row'>Time held paused</th><td>s</td><td colspan='2'>"
            f"{paused_s:.2f}</td></tr>") in page
    assert "<th scope='row'>Pauses</th><td></td><td colspan='2'>1</td>" in page


@pytest.mark.slow
def test_report_of_an_interrupted_run_uses_the_samples_on_disk(completed_run, tmp_path):
    run_dir = tmp_path / "interrupted"
    shutil.copytree(completed_run, run_dir, ignore=shutil.ignore_patterns("report*"))
    (run_dir / "metrics.json").write_text('{"status": "incomplete"}\n')
    lines = (run_dir / "samples.csv").read_text().splitlines(keepends=True)
    kept = 1200
    (run_dir / "samples.csv").write_text("".join(lines[: kept + 1]) + lines[kept + 1][:20])

    run = read_run_record(run_dir)
    assert run.status == "incomplete" and run.n_samples == kept
    e = np.degrees(run.joint("q_d") - run.joint("q"))
    np.testing.assert_allclose(run.metrics.rmse_deg, np.sqrt(np.mean(e**2, axis=0)),
                               rtol=1e-5)
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert_figures_exist(run_dir, page)
    assert "Incomplete (interrupted)" in page
    assert f"the {kept} samples that reached the disk" in page
    assert f"<td>{run.metrics.rmse_deg[0]:.3f}</td>" in page


def test_report_of_a_run_without_samples_says_so(completed_run, tmp_path):
    run_dir = tmp_path / "empty"
    shutil.copytree(completed_run, run_dir, ignore=shutil.ignore_patterns("report*"))
    (run_dir / "metrics.json").unlink()
    header = (run_dir / "samples.csv").read_text().splitlines()[0]
    (run_dir / "samples.csv").write_text(header + "\n")
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert images_of(page) == []
    assert "no samples were recorded" in page


@pytest.mark.parametrize("make", ["missing", "file", "empty folder", "bad csv"])
def test_a_folder_that_is_not_a_run_is_invalid_input(completed_run, tmp_path, make):
    target = tmp_path / "target"
    if make == "file":
        target.write_text("hello")
    elif make == "empty folder":
        target.mkdir()
    elif make == "bad csv":
        shutil.copytree(completed_run, target, ignore=shutil.ignore_patterns("report*"))
        (target / "samples.csv").write_text("t,q_shoulder\n0.0,1.0\n")
    with pytest.raises(InvalidInputError) as info:
        write_report(target)
    message = str(info.value)
    assert "\n" not in message and str(target) in message
    assert not (target / REPORT_FILE).exists()


def test_cli_report_prints_one_line_error_with_exit_code_2(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a run folder" in err[0]


@pytest.mark.slow
def test_cli_run_with_report_writes_the_report_in_the_run_folder(tmp_path, capsys):
    code = main(["run", str(SESSIONS / "paper-reproduction.json"), "--duration", "1",
                 "--out", str(tmp_path), "--report", "--quiet"])
    assert code == 0
    out = capsys.readouterr().out
    reported = pathlib.Path(re.search(r"report: (\S+)", out).group(1))
    assert reported.name == REPORT_FILE and reported.parent.parent == tmp_path
    assert_figures_exist(reported.parent, reported.read_text(encoding="utf-8"))


def test_envelope_keeps_the_extremes_of_long_series():
    t = np.arange(100_000) * 1e-3
    y = np.sin(t)
    y[54_321] = 7.0  # one-sample spike
    y[12_345] = -5.0
    te, ye = envelope(t, y, max_points=2_000)
    assert len(te) <= 2_000
    assert ye.max() == 7.0 and ye.min() == -5.0
    assert np.all(np.diff(te) >= 0.0), "points stay in time order"
    short_t, short_y = envelope(t[:100], y[:100], max_points=2_000)
    assert np.array_equal(short_t, t[:100]) and np.array_equal(short_y, y[:100])


# -- the clinical summary, the appendix, print ------------------------------------------------


def section(page: str, start: str, end: str) -> str:
    assert start in page, start
    return page.split(start, 1)[1].split(end, 1)[0]


def achieved_rows(page: str) -> dict[str, tuple[str, ...]]:
    table = section(page, "<table class='achieved'>", "</table>")
    rows = re.findall(r"<tr><th scope='row'>([^<]*)</th><td class='num'>([^<]*)</td>"
                      r"<td class='num'>([^<]*)</td><td class='num'>([^<]*)</td>"
                      r"<td class='num'>([^<]*)</td></tr>", table)
    return {row[0]: row[1:] for row in rows}


def clinical_rows(page: str) -> dict[str, str]:
    table = section(page, "<table class='clinical'>", "</table>")
    return dict(re.findall(r"<tr><th scope='row'>([^<]*)</th><td>(.*?)</td></tr>", table,
                           flags=re.S))


PATIENT = {
    "code": "P-0042", "display_name": "Ann <b>Bold</b>", "sex": "female", "height_m": 1.62,
    "mass_kg": 58.0, "birth_year": 1957, "affected_side": "left",
    "diagnosis": "stroke <i>2023</i>",
    "rom_shoulder": {"from_deg": -10.0, "to_deg": 90.0, "measured_on": "2024-03-01"},
    "rom_elbow": {"from_deg": 0.0, "to_deg": 120.0, "measured_on": "2024-03-02"},
}


@pytest.fixture(scope="module")
def patient_run(tmp_path_factory):
    """The whole short protocol (one repetition per joint) run for a patient, with a note."""
    from rehab_app.clinic import NOTE_FILE
    from rehab_app.patients import patient_from_data, prepare

    patient = patient_from_data(PATIENT)
    session = prepare(short_session(duration_s=None, title="Week <2>"), patient)
    result = run_session(session, runs_dir=tmp_path_factory.mktemp("runs"), keep_samples=False)
    assert result.status == Status.COMPLETED
    (result.run_dir / NOTE_FILE).write_text(
        json.dumps({"note": "Tired <b>early</b> & sore\nbetter at the end"}), encoding="utf-8")
    return result, patient


@pytest.mark.slow
def test_report_opens_with_the_clinical_summary_then_figures_then_the_appendix(patient_run):
    result, patient = patient_run
    page = write_report(result.run_dir, patient=patient).read_text(encoding="utf-8")
    order = [page.index(h) for h in ("<h2>Clinical summary</h2>", "<h2>Figures</h2>",
                                     "<h2>Appendix: engineering detail</h2>")]
    assert order == sorted(order)
    appendix = page.split("<h2>Appendix: engineering detail</h2>", 1)[1]
    for detail in ("<h3>Session</h3>", "<h3>Metrics</h3>", "<h3>Events</h3>",
                   "<th scope='row'>Controller</th>", "<th scope='row'>Seed</th>",
                   "<th scope='row'>Software</th>", "<th scope='row'>Computation</th>",
                   "<table class='metrics'>", "<table class='events'>"):
        assert detail in appendix, detail
        assert detail not in page.split("<h2>Appendix", 1)[0], detail
    images = assert_figures_exist(result.run_dir, page)
    assert all(page.index(f"'{name}'") < page.index("<h2>Appendix") for name in images)


@pytest.mark.slow
def test_clinical_summary_shows_the_patient_and_what_was_achieved(patient_run):
    result, patient = patient_run
    page = write_report(result.run_dir, patient=patient).read_text(encoding="utf-8")
    rows = clinical_rows(page)
    assert rows["Patient"] == "P-0042 · Ann &lt;b&gt;Bold&lt;/b&gt;"
    assert rows["Sex"] == "female" and rows["Height"] == "1.62 m" and rows["Mass"] == "58 kg"
    assert rows["Born"] == "1957" and rows["Affected side"] == "left"
    assert rows["Diagnosis"] == "stroke &lt;i&gt;2023&lt;/i&gt;"
    assert rows["Measured range, shoulder"] == "-10–90° (2024-03-01)"
    assert rows["Measured range, elbow"] == "0–120° (2024-03-02)"
    started = json.loads((result.run_dir / "session.json").read_text())["started_at"]
    assert rows["Date and time"] == f"{started[:10]} {started[11:16]}"
    assert rows["Session"] == "Week &lt;2&gt;"
    assert rows["Protocol"] == ("Shoulder from 0° to 30° and back, 1 repetition of 4 s; elbow "
                                "from 10° to 50° and back, 1 repetition of 4 s.")
    assert rows["Outcome"] == "Completed"
    assert rows["Time paused"] == "0.0 s (0 pauses)"
    assert rows["Emergency stops"] == "0" and rows["Stops"] == "None"
    assert rows["Therapist&#x27;s note"] == ("<span class='note'>Tired &lt;b&gt;early&lt;/b&gt; "
                                             "&amp; sore\nbetter at the end</span>")
    assert "<b>" not in page and "<i>" not in page
    m = json.loads((result.run_dir / "metrics.json").read_text())
    achieved = achieved_rows(page)
    assert list(achieved) == ["shoulder", "elbow"]
    for i, joint in enumerate(("shoulder", "elbow")):
        lo, hi = m["range_reached_deg"][i]
        assert achieved[joint] == ("1 / 1", f"{lo:.1f}–{hi:.1f}°", f"{m['rmse_deg'][i]:.3f}",
                                   f"{m['resistance_nm'][i]:.2f}")


@pytest.mark.slow
def test_without_the_record_the_report_shows_the_code_alone(patient_run):
    result, _ = patient_run
    page = write_report(result.run_dir).read_text(encoding="utf-8")
    rows = clinical_rows(page)
    assert rows["Patient"] == "P-0042"
    assert "Sex" not in rows and "Ann" not in page and "Diagnosis" not in rows
    from rehab_app.patients import patient_from_data

    other = patient_from_data({**PATIENT, "code": "P-0007", "display_name": "Someone Else"})
    page = write_report(result.run_dir, patient=other).read_text(encoding="utf-8")
    assert clinical_rows(page)["Patient"] == "P-0042" and "Someone Else" not in page
    assert "The patient record given (P-0007) is not this run's patient" in page


@pytest.mark.slow
def test_a_demo_run_says_so_and_has_no_note(completed_run):
    page = write_report(completed_run).read_text(encoding="utf-8")
    rows = clinical_rows(page)
    assert rows["Patient"] == "Demo run (no patient)"
    assert rows["Therapist&#x27;s note"] == "<span class='muted'>No note</span>"
    assert achieved_rows(page)["elbow"][0] == "1 / 1"  # the whole 4 s cycle


@pytest.mark.slow
def test_clinical_summary_lists_the_stops_with_their_reasons(tmp_path):
    runner = SessionRunner(short_session(3.0), runs_dir=tmp_path, keep_samples=False)
    runner.call_at(400, lambda: runner.pause(source="tablet"))
    runner.call_at(1400, lambda: runner.resume(source="tablet"))
    runner.call_at(2000, lambda: runner.emergency_stop("arm <b>hurts</b>", source="tablet"))
    result = runner.run()
    assert result.status == Status.STOPPED
    rows = clinical_rows(write_report(result.run_dir).read_text(encoding="utf-8"))
    assert rows["Outcome"] == "Stopped: arm &lt;b&gt;hurts&lt;/b&gt;"
    assert rows["Emergency stops"] == "1"
    assert rows["Stops"] == ("<ul class='stops'><li>t = 2.00 s: Emergency stop: arm "
                             "&lt;b&gt;hurts&lt;/b&gt; (asked by tablet)</li></ul>")
    assert rows["Time paused"] == f"{result.metrics.paused_s:.1f} s (1 pause)"


@pytest.mark.slow
def test_report_prints_on_a4_portrait(completed_run):
    page = write_report(completed_run).read_text(encoding="utf-8")
    style = section(page, "<style>", "</style>")
    assert "@page{size:A4 portrait;margin:15mm}" in style
    printing = style.split("@media print{", 1)[1]
    assert "tr,figure,img,.notice{break-inside:avoid;page-break-inside:avoid}" in printing
    assert "max-width:none" in printing
    assert "max-width:100%" in style
    widths = re.findall(r"(?<![-\w])(?:min-)?width:\s*([0-9.]+)(px|rem|em|mm|cm|in)", style)
    assert all(float(v) <= 20 for v, unit in widths if unit in ("rem", "em")), widths
    assert not [w for w in widths if w[1] in ("px", "mm", "cm", "in")], widths
    assert "http" not in page

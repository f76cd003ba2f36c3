"""The progress report of a patient: history table, progress figures, print, escaping."""

from __future__ import annotations

import base64
import html
import re

import pytest

from rehab_app.clinic import Clinic
from rehab_app.engine.runner import SessionRunner, Status
from rehab_app.errors import UnknownNameError
from rehab_app.patients import prepare
from rehab_app.progress_report import (
    _figures,
    latest_rom,
    write_progress_download,
    write_progress_report,
)
from rehab_app.report import self_contained_html
from tests.conftest import short_session

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
JOINTS = ("shoulder", "elbow")

PATIENT = {
    "code": "P-0001", "display_name": "Ann <b>Bold</b>", "sex": "female", "height_m": 1.65,
    "mass_kg": 60.0, "birth_year": 1958, "diagnosis": "stroke <i>left</i>",
    "notes": "likes <script>music</script>",
    "rom_shoulder": {"from_deg": -10.0, "to_deg": 90.0, "measured_on": "2024-01-10"},
    "rom_elbow": {"from_deg": 0.0, "to_deg": 120.0, "measured_on": "2024-01-10"},
}


@pytest.fixture(scope="module")
def clinic(tmp_path_factory):
    """A patient with three sessions of one day (completed, paused, emergency stop), a
    later measured range, and a patient without sessions."""
    root = tmp_path_factory.mktemp("data")
    clinic = Clinic(root / "clinic")
    patient = clinic.add_patient(PATIENT)
    clinic.add_patient({"code": "P-0002", "sex": "male", "height_m": 1.8, "mass_kg": 80.0})
    runs = root / "runs"

    def run(session, *hooks):
        runner = SessionRunner(prepare(session, patient), runs_dir=runs, keep_samples=False)
        for step, action in hooks:
            runner.call_at(step, lambda action=action: action(runner))
        result = runner.run()
        assert clinic.index_run(result.run_dir) is not None
        return result

    first = run(short_session(duration_s=None))
    assert first.status == Status.COMPLETED
    clinic.set_note(first.run_dir, "good <b>effort</b> & focus")
    run(short_session(2.0), (300, lambda r: r.pause(source="tablet")),
        (900, lambda r: r.resume(source="tablet")))
    stopped = run(short_session(3.0),
                  (1200, lambda r: r.emergency_stop("arm <b>hurts</b>", source="tablet")))
    assert stopped.status == Status.STOPPED
    clinic.update_patient("P-0001", {"rom_elbow": {"from_deg": 2.0, "to_deg": 125.0,
                                                   "measured_on": "2024-02-01"}})
    return clinic


@pytest.fixture(scope="module")
def page(clinic, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    path = write_progress_report(clinic, "P-0001", out)
    assert path == out / "P-0001-progress.html"
    return path, path.read_text(encoding="utf-8")


def history_rows(page: str) -> list[list[str]]:
    return [re.findall(r"<td[^>]*>(.*?)</td>", row, flags=re.S)
            for row in re.findall(r"<tr class='run'>(.*?)</tr>", page, flags=re.S)]


def lines(cell: str) -> list[str]:
    return re.findall(r"<div>([^<]*)</div>", cell)


def test_one_history_row_per_session_with_the_clinic_numbers(clinic, page):
    history = clinic.history("P-0001")
    rows = history_rows(page[1])
    assert len(rows) == len(history) == 3
    for row, record in zip(rows, history, strict=True):
        (date, session, outcome, joints, reps, reached, rmse, resistance, stops, paused,
         note) = row
        assert date == f"{record.started_at[:10]}<br>{record.started_at[11:16]}"
        assert html.escape(record.protocol) in session and record.folder.name in session
        assert lines(joints) == list(JOINTS)
        assert lines(reps) == [f"{j.repetitions} / {j.repetitions_planned}"
                               for j in record.joints]
        assert lines(reached) == [f"{j.range_deg[0]:.1f}–{j.range_deg[1]:.1f}°"
                                  for j in record.joints]
        assert lines(rmse) == [f"{j.rmse_deg:.3f}" for j in record.joints]
        assert lines(resistance) == [f"{j.resistance_nm:.2f}" for j in record.joints]
        assert stops == str(record.emergency_stops)
        assert paused == f"{record.paused_s:.1f} s"
        assert outcome.startswith(record.status.capitalize())
        assert html.escape(record.reason) in outcome
        assert html.escape(record.note) in note if record.note else "No note" in note
    completed, held, stopped = rows
    assert lines(completed[4]) == ["1 / 1", "1 / 1"]
    assert completed[2] == "Completed"
    assert completed[10] == "<span class='note'>good &lt;b&gt;effort&lt;/b&gt; &amp; focus</span>"
    assert held[9] != "0.0 s" and held[10] == "<span class='muted'>No note</span>"
    assert stopped[2] == "Stopped: arm &lt;b&gt;hurts&lt;/b&gt;" and stopped[8] == "1"
    assert "3 sessions, from " in page[1]


def test_the_header_shows_the_patient_and_the_measured_ranges(page):
    text = page[1]
    assert "<h1>Progress report: P-0001 · Ann &lt;b&gt;Bold&lt;/b&gt;</h1>" in text
    for label, value in (("Sex", "female"), ("Height", "1.65 m"), ("Mass", "60 kg"),
                         ("Born", "1958"), ("Diagnosis", "stroke &lt;i&gt;left&lt;/i&gt;"),
                         ("Measured range, elbow", "2–125° (2024-02-01)")):
        assert f"<th scope='row'>{label}</th><td>{value}</td>" in text, label
    assert "likes &lt;script&gt;music&lt;/script&gt;" in text
    rom = text.split("<table class='rom'>", 1)[1].split("</table>", 1)[0]
    assert re.findall(r"<tr><td>([^<]*)</td><td>([^<]*)</td>", rom) == [
        ("2024-01-10", "elbow"), ("2024-01-10", "shoulder"), ("2024-02-01", "elbow")]


def test_text_from_the_records_is_escaped(page):
    text = page[1]
    for markup in ("<b>", "<i>", "<script"):
        assert markup not in text, markup
    assert "good &lt;b&gt;effort&lt;/b&gt;" in text and "arm &lt;b&gt;hurts&lt;/b&gt;" in text


def test_the_progress_figures_are_beside_the_page_and_inline_on_request(page):
    path, text = page
    images = re.findall(r"<img src='([^']+)'", text)
    assert images == ["P-0001-progress-range.png", "P-0001-progress-resistance.png"]
    for name in images:
        assert (path.parent / name).read_bytes().startswith(PNG_MAGIC)
    assert "<link" not in text and "<script" not in text and "http" not in text
    one_file = self_contained_html(path)
    inlined = re.findall(r"<img src='data:image/png;base64,([^']+)'", one_file)
    assert len(inlined) == 2 and base64.b64decode(inlined[0]).startswith(PNG_MAGIC)


def test_the_downloaded_progress_report_is_the_page_with_its_figures_inside(clinic, tmp_path):
    path, one_file = write_progress_download(clinic, "P-0001", tmp_path)
    linked = re.findall(r"<img src='([^']+)'", path.read_text(encoding="utf-8"))
    inlined = re.findall(r"<img src='data:image/png;base64,([^']+)'", one_file)
    assert len(inlined) == len(linked) == 2
    for data, name in zip(inlined, linked, strict=True):
        assert base64.b64decode(data) == (tmp_path / name).read_bytes()
    assert "<h1>Progress report: P-0001 · Ann &lt;b&gt;Bold&lt;/b&gt;</h1>" in one_file


def test_sessions_of_one_day_are_separate_points_over_the_latest_measured_range(clinic):
    patient, history = clinic.patient("P-0001"), clinic.history("P-0001")
    rom_history = clinic.rom_history("P-0001")
    figures = {kind: fig for kind, _, fig in _figures(patient, history, rom_history)}
    axes = figures["range"].axes
    assert [ax.get_ylabel().split("\n")[0] for ax in axes] == list(JOINTS)
    for ax, joint in zip(axes, JOINTS, strict=True):
        for line in ax.get_lines():
            assert len(line.get_xdata()) == 3
            ys = [r.joint(joint).range_deg for r in history]
            expected = [hi for _, hi in ys] if line.get_label() == "maximum reached" \
                else [lo for lo, _ in ys]
            assert list(line.get_ydata()) == pytest.approx(expected)
        band = ax.patches[0].get_extents()  # the shaded measured range
        assert band.height > 0
    assert latest_rom(patient, rom_history, "elbow").to_deg == 125.0
    assert "2–125°" in axes[1].get_legend().get_texts()[0].get_text()
    (ax,) = figures["resistance"].axes
    assert [line.get_label() for line in ax.get_lines()] == list(JOINTS)
    for line, joint in zip(ax.get_lines(), JOINTS, strict=True):
        assert list(line.get_ydata()) == pytest.approx(
            [r.joint(joint).resistance_nm for r in history])


def test_the_page_prints_on_a4_portrait(page):
    style = page[1].split("<style>", 1)[1].split("</style>", 1)[0]
    assert "@page{size:A4 portrait;margin:15mm}" in style
    printing = style.split("@media print{", 1)[1]
    assert "tr,figure,img,.notice{break-inside:avoid;page-break-inside:avoid}" in printing
    assert "thead{display:table-header-group}" in printing
    assert "max-width:100%" in style
    assert not re.findall(r"(?<![-\w])width:\s*[0-9.]+(px|mm|cm|in)", style)


def test_a_patient_without_sessions_gets_a_page_that_says_so(clinic, tmp_path):
    path = write_progress_report(clinic, "P-0002", tmp_path)
    text = path.read_text(encoding="utf-8")
    assert "No sessions recorded for this patient yet." in text
    assert "<img" not in text and "<tr class='run'>" not in text and "<h2>Progress" not in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["P-0002-progress.html"]
    assert "@page{size:A4 portrait;margin:15mm}" in text


def test_an_unknown_patient_is_refused(clinic, tmp_path):
    with pytest.raises(UnknownNameError):
        write_progress_report(clinic, "P-9999", tmp_path)
    assert list(tmp_path.iterdir()) == []

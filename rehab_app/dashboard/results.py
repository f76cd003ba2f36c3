"""The finished runs a screen offers: listed by patient, date and session; their files
and reports sent to a browser.

Runs are found by the title the list shows (or a folder's name) among the folders of
``runs_dir``, never by joining a name into a path, so nothing outside it can be read.
"""

from __future__ import annotations

import contextlib
import pathlib

from rehab_app.clinic import Clinic
from rehab_app.errors import InvalidInputError, SessionStateError, UnknownNameError
from rehab_app.files import read_capped, sanitize_name
from rehab_app.recording import RunInfo
from rehab_app.run_folders import list_run_folders

RUN_FILES = ("samples.csv", "metrics.json", "session.json")
"""Files of a run folder that can be downloaded."""

MAX_DOWNLOAD_BYTES = 200_000_000
"""Largest file sent to a browser (a 10-minute session's samples are about 150 MB)."""


def titled(runs: list[RunInfo]) -> dict[str, RunInfo]:
    """Runs by the title a list shows (patient, date, session), made unique."""
    out: dict[str, RunInfo] = {}
    for run in runs:
        title, n = run.title, 1
        while title in out:
            n += 1
            title = f"{run.title} ({n})"
        out[title] = run
    return out


class RunShelf:
    """The run folders of ``runs_dir``, as the results list offers them."""

    def __init__(self, runs_dir: pathlib.Path) -> None:
        self.runs_dir = runs_dir

    def recent(self, limit: int | None = 20) -> list[RunInfo]:
        """Run folders, newest first (damaged ones as such:
        :func:`rehab_app.run_folders.run_state`)."""
        return list_run_folders(self.runs_dir, limit=limit)

    def listed(self, name: str) -> RunInfo:
        """A listed run by the title the list shows, or by its folder's name."""
        runs = titled(self.recent(limit=None))
        found = runs.get(name) or next((r for r in runs.values() if r.label == name), None)
        if found is None:
            raise InvalidInputError.single("run", name, "must be one of the listed runs")
        return found

    def file(self, run_name: str, filename: str) -> bytes:
        """Content of ``filename`` (one of :data:`RUN_FILES`) of the listed run."""
        if filename not in RUN_FILES:
            raise UnknownNameError("file", filename, RUN_FILES)
        run = self.listed(run_name)
        path = run.path / filename
        if not (path.exists() or path.is_symlink()):
            raise InvalidInputError.single("file", filename, f"is missing from run {run_name}")
        size = path.stat().st_size if path.is_file() else 0  # anything else: read_capped says
        if size > MAX_DOWNLOAD_BYTES:
            raise InvalidInputError.single(
                "file", filename, f"is {size / 1e6:.0f} MB, too large to send to a browser "
                f"(at most {MAX_DOWNLOAD_BYTES / 1e6:.0f} MB): it is in the run folder "
                f"{run.label}")
        return read_capped(path, MAX_DOWNLOAD_BYTES)

    def report(self, run_name: str, running: pathlib.Path | None,
               clinic: Clinic) -> tuple[str, bytes]:
        """Write the report of the listed run into its folder and return a self-contained
        copy (figures inlined) as ``(file name, HTML bytes)``; its header has the
        patient's record if the clinic knows them.

        The run still being recorded (``running``) and a damaged run (see
        :func:`rehab_app.run_folders.run_state`) are refused, saying why.
        """
        from rehab_app.report import self_contained_html, write_report

        run = self.listed(run_name)
        if running is not None and running.name == run.path.name:
            raise SessionStateError(
                f"run {run_name} is still running: its report can be made when it ends")
        if run.damaged:
            raise InvalidInputError.single("run", run_name, f"is damaged: {run.problem}")
        patient = None
        if run.patient:
            with contextlib.suppress(InvalidInputError):
                patient = clinic.patient(run.patient)
        path = write_report(run.path, patient)
        return f"{sanitize_name(run_name, 'run')}-report.html", \
            self_contained_html(path).encode("utf-8")


__all__ = ["MAX_DOWNLOAD_BYTES", "RUN_FILES", "RunShelf", "titled"]

"""What a tab's clicks do: the dashboard's commands, each carried out on its state.

A command is given by a tab (``client``; ``None``: a caller that is not a browser, such
as a test) and says why when it is refused: a notification on that tab, or a dialog
listing every problem of a session that cannot be loaded, saved or downloaded. Who may
do what is the state's to decide (:class:`~rehab_app.dashboard.state.DashboardState`);
the commands only turn its answers into what the tab is shown. Files the tab asked for
(a session, a run's file, a report) are sent to it as downloads.

:class:`Commands` is the base of :class:`rehab_app.dashboard.server.Dashboard`, which
supplies :meth:`Commands.tick` and :meth:`Commands.runs_changed`; views call the
commands (:mod:`rehab_app.dashboard.view`), and so do tests.
"""

from __future__ import annotations

import abc
import pathlib
from collections.abc import Callable
from typing import Any, Protocol

import viser

from rehab_app.dashboard import text
from rehab_app.dashboard.desk import patient_problem_text
from rehab_app.dashboard.state import ESTOP_REASON, STOP_REASON, DashboardState
from rehab_app.errors import InvalidInputError, RecordingError, RehabError, SessionStateError
from rehab_app.files import sanitize_name


class Client(Protocol):
    """What a command needs of the tab that gave it (a ``viser.ClientHandle``)."""

    client_id: int

    def add_notification(self, title: str, body: str, **kwargs: Any) -> Any: ...

    def send_file_download(self, filename: str, content: bytes, **kwargs: Any) -> None: ...


class Commands(abc.ABC):
    """The commands a tab gives (see the module docstring), on ``state``."""

    def __init__(self, state: DashboardState) -> None:
        self.state = state

    @abc.abstractmethod
    def tick(self) -> None:
        """Bring every screen up to date now (after an emergency stop)."""

    @abc.abstractmethod
    def runs_changed(self) -> None:
        """The list of runs is to be read again (a note was saved, Refresh was pressed)."""

    def _refused(self, client: Client | None, title: str, exc: Exception) -> None:
        color = "yellow" if isinstance(exc, SessionStateError) else "red"
        _notify(client, title, str(exc), color)

    def _attempt(self, client: Client | None, refused: str, action: Callable[[], object]) -> bool:
        """Do ``action`` on the state; if it is refused (an invalid input, or not now), tell
        ``client`` why under the title ``refused``. Whether it was done."""
        try:
            action()
        except (InvalidInputError, SessionStateError) as exc:
            self._refused(client, refused, exc)
            return False
        return True

    def start(self, client: Client | None) -> bool:
        """Start the edited session (the operator's tab only)."""
        try:
            self.state.start(_id(client))
        except SessionStateError as exc:
            self._refused(client, "Start refused", exc)
            return False
        except RehabError as exc:
            self._refused(client, "Cannot start", exc)
            return False
        return True

    def pause_or_resume(self, client: Client | None) -> None:
        try:
            if self.state.pause_requested:
                self.state.resume(_id(client))
            else:
                self.state.pause(_id(client))
        except SessionStateError as exc:
            self._refused(client, "Refused", exc)

    def stop(self, client: Client | None) -> None:
        try:
            if not self.state.stop(STOP_REASON, _id(client)):
                _notify(client, "Stop", "No session is running.", "gray")
        except SessionStateError as exc:
            self._refused(client, "Stop refused", exc)

    def emergency_stop(self, client: Client | None) -> None:
        """Always accepted, from every tab; it latches until acknowledged."""
        self.state.emergency_stop(_id(client), ESTOP_REASON)
        self.tick()  # every screen shows it now, not at the next tick

    def acknowledge(self, client: Client | None) -> bool:
        try:
            self.state.acknowledge(_id(client))
        except SessionStateError as exc:
            self._refused(client, "Not acknowledged", exc)
            return False
        return True

    def load_choice(self, client: Client | None, label: str) -> bool:
        """Load an entry of the session dropdown."""
        try:
            self.state.load_choice(label, by=_id(client))
        except (InvalidInputError, SessionStateError) as exc:
            self.state.refresh_form()  # put the dropdown back
            self._refused(client, "Not loaded", exc)
            return False
        return True

    def upload(self, client: Client | None, file: viser.UploadedFile) -> bool:
        """Load an uploaded session file; an invalid one changes nothing and every
        problem is listed (a dialog on the tab that uploaded it)."""
        try:
            session = self.state.load_upload(file.name, file.content, by=_id(client))
        except InvalidInputError as exc:
            self._show_problems(client, f"{file.name[:80]} was not loaded", exc)
            return False
        except SessionStateError as exc:
            self._refused(client, "Upload refused", exc)
            return False
        _notify(client, "Session loaded", f"{file.name[:80]}: {session.summary()}", "green")
        return True

    def _show_problems(self, client: Client | None, title: str,
                       exc: InvalidInputError) -> None:
        gui = getattr(client, "gui", None)
        if gui is None:
            _notify(client, title, "; ".join(exc.lines()), "red")
            return
        count = len(exc.problems)
        with gui.add_modal(title) as modal:
            gui.add_markdown(f"{count} problem{'s' if count > 1 else ''} — nothing was "
                             "changed:")
            gui.add_markdown(text.upload_problems(exc.problems))
            close = gui.add_button("Close")

        @close.on_click
        def _(event: viser.GuiEvent) -> None:
            modal.close()

    def download(self, client: Client | None) -> None:
        """Send the edited session, validated, as a JSON file."""
        try:
            name, content = self.state.export()
        except InvalidInputError as exc:
            self._show_problems(client, "Cannot download: the session has problems", exc)
            return
        if client is not None:
            client.send_file_download(name, content, save_immediately=True)

    def save_as(self, client: Client | None, name: str,
                overwrite: bool = False) -> pathlib.Path | None:
        """Save into the sessions folder under the sanitized ``name``; an existing file is
        only replaced after a confirmation (a dialog on the tab that asked)."""
        try:  # who may save is checked before whether the file exists
            path = self.state.save_as(name, overwrite=overwrite, by=_id(client))
        except FileExistsError:
            self._confirm_overwrite(client, name)
            return None
        except InvalidInputError as exc:
            self._show_problems(client, "Not saved: the session has problems", exc)
            return None
        except SessionStateError as exc:
            self._refused(client, "Not saved", exc)
            return None
        note = "" if path.stem == name else f" (the name {name!r} was made safe)"
        _notify(client, "Saved", f"{path.name} in the sessions folder{note}", "green")
        return path

    def _confirm_overwrite(self, client: Client | None, name: str) -> None:
        gui = getattr(client, "gui", None)
        if gui is None:
            _notify(client, "Not saved", f"{self.state.saved_name(name)}.json exists", "red")
            return
        saved = self.state.saved_name(name)
        with gui.add_modal(f"Overwrite {saved}.json?") as modal:
            gui.add_markdown(f"`{text.escape(saved)}.json` already exists in the sessions "
                             "folder.")
            overwrite = gui.add_button("Overwrite", color="red")
            cancel = gui.add_button("Cancel")

        @overwrite.on_click
        def _(event: viser.GuiEvent) -> None:
            modal.close()
            self.save_as(client, name, overwrite=True)

        @cancel.on_click
        def _(event: viser.GuiEvent) -> None:
            modal.close()

    def reset_gains(self, client: Client | None, controller: str) -> None:
        self._attempt(client, "Gains not reset",
                      lambda: self.state.reset_gains(controller, by=_id(client)))

    def apply_live_gains(self, client: Client | None) -> bool:
        """Apply gains now: the running controller takes the edited gains (the engineer's,
        on the operator's screen); a gain that is not valid is shown at its input."""
        try:
            self.state.apply_live_gains(_id(client))
        except InvalidInputError:
            _notify(client, "Gains not applied",
                    "Correct the gains marked in the Gains panel; the session goes on with "
                    "the gains it had.", "red")
            return False
        except SessionStateError as exc:
            self._refused(client, "Gains not applied", exc)
            return False
        _notify(client, "Gains applied", "The running session uses them now; its record "
                "says who changed which gains.", "green")
        return True

    def start_tuning(self, client: Client | None) -> bool:
        """Tune for this patient: the search runs in the background (the operator's)."""
        return self._attempt(client, "Tuning not started",
                             lambda: self.state.start_tuning(_id(client)))

    def apply_tuning(self, client: Client | None) -> bool:
        """Put the proposed gains into the session (the user accepted them)."""
        if not self._attempt(client, "Gains not applied",
                             lambda: self.state.apply_tuning(_id(client))):
            return False
        _notify(client, "Tuned gains applied",
                "A session started with them records that they came from tuning.", "green")
        return True

    def discard_tuning(self, client: Client | None) -> None:
        try:
            self.state.discard_tuning(_id(client))
        except SessionStateError as exc:
            self._refused(client, "Not discarded", exc)

    def select_patient(self, client: Client | None, option: str) -> bool:
        """Choose whom the next session is for (the picker)."""
        return self._attempt(client, "Patient not chosen",
                             lambda: self.state.select_patient(option, by=_id(client)))

    def add_patient(self, client: Client | None,
                    data: dict[str, Any]) -> list[tuple[str, str]]:
        """Add the patient of the New patient dialog; returns its problems, each as the
        record's field (``""`` if none) and plain words (empty: added and selected)."""
        try:
            patient = self.state.add_patient(data, by=_id(client))
        except InvalidInputError as exc:
            return [(problem.field, patient_problem_text(problem))
                    for problem in exc.problems]
        except SessionStateError as exc:
            return [("", str(exc))]
        _notify(client, "Patient added", f"{patient.label} is selected", "green")
        return []

    def save_note(self, client: Client | None, run: str, note: str) -> bool:
        """Keep the therapist's note with a listed run."""
        if not self._attempt(client, "Note not saved",
                             lambda: self.state.set_run_note(run, note, by=_id(client))):
            return False
        self.runs_changed()
        _notify(client, "Note saved", "It is kept with the run and printed in its report.",
                "green")
        return True

    def download_progress_report(self, client: Client | None) -> bool:
        """The selected patient's progress report, as one HTML page."""
        from rehab_app.progress_report import write_progress_report
        from rehab_app.report import self_contained_html

        patient = self.state.desk.patient
        if patient is None:
            _notify(client, "No report", "Choose a patient first.", "yellow")
            return False
        clinic = self.state.desk.clinic
        try:
            path = write_progress_report(clinic, patient.code, clinic.data_dir / "reports")
        except (InvalidInputError, RecordingError, OSError) as exc:
            self._refused(client, "No report", exc)
            return False
        if client is not None:
            client.send_file_download(path.name, self_contained_html(path).encode("utf-8"),
                                      save_immediately=True)
        return True

    def refresh_runs(self, client: Client | None = None) -> None:
        """Read the runs folder again (the Refresh button)."""
        self.runs_changed()

    def download_run(self, client: Client | None, run: str, filename: str) -> bool:
        """Send one file of a listed run folder (any tab may)."""
        try:
            content = self.state.run_file(run, filename)
        except InvalidInputError as exc:
            self._refused(client, "Cannot download", exc)
            return False
        if client is not None:
            client.send_file_download(f"{sanitize_name(run, 'run')}-{filename}", content,
                                      save_immediately=True)
        return True

    def download_report(self, client: Client | None, run: str) -> bool:
        """Write the chosen run's report into its folder and send it as one HTML page."""
        try:
            name, content = self.state.run_report(run)
        except (InvalidInputError, SessionStateError, RecordingError) as exc:
            self._refused(client, "No report", exc)
            return False
        if client is not None:
            client.send_file_download(name, content, save_immediately=True)
        return True


# -- helpers ---------------------------------------------------------------------------------


def _id(client: Client | None) -> int | None:
    return None if client is None else client.client_id


def _notify(client: Client | None, title: str, body: str, color: str) -> None:
    if client is not None:
        client.add_notification(title, body, color=color, auto_close_seconds=8.0)


__all__ = ["Client", "Commands"]

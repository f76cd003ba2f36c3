"""One screen of the dashboard: the GUI of one browser tab, and what it sends.

Each tab gets its own panels (viser's per-client GUI), so that what a tab may do
depends on who it is: the operator edits and runs; a viewer sees everything live,
can press the emergency stop and can take control. Every tab shows the same
:class:`~rehab_app.dashboard.frame.Frame`, computed once per UI tick by the dashboard
(:mod:`.server`): the view only copies what changed into its handles, and turns clicks
into the dashboard's commands (:mod:`.commands`), which say why when they are refused;
its dialogs are in :mod:`.dialogs`.

Layout: a panel docked above the controls holds the emergency stop, the status, the
progress, Start/Pause/Stop and who operates, so none of it scrolls away; the plots are
docked on the left, narrower in a smaller window, or under that panel when the window
is too narrow for the 3D view between them (:mod:`.layout`).

viser 1.1 defines an input's ``value`` setter apart from its getter, which mypy reads as a
read-only property: the writes to it are marked ``type: ignore[misc]``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import viser

from rehab_app.clinic import read_note
from rehab_app.dashboard import dialogs, heartbeat, panels, text
from rehab_app.dashboard.commands import Commands
from rehab_app.dashboard.control import Takeover
from rehab_app.dashboard.fields import PROTOCOL_FIELDS, SUBJECT_FIELDS
from rehab_app.dashboard.frame import Frame
from rehab_app.dashboard.history import ProgressPlots
from rehab_app.dashboard.layout import LAYOUTS, WindowLayout
from rehab_app.dashboard.plots import ClinicalPlots, EngineerPlots
from rehab_app.dashboard.results import titled
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.recording import RunInfo

if TYPE_CHECKING:
    from viser._gui_handles import GuiModalHandle  # not exported by viser 1.1


class ClientView:
    """The panels of one tab (see the module docstring)."""

    def __init__(self, dashboard: Commands, client: viser.ClientHandle,
                 frame: Frame) -> None:
        self.dashboard = dashboard
        self.client = client
        self.id = client.client_id
        gui = client.gui
        values = frame.values
        self.safety = panels.add_safety_panel(gui)
        self.plot_panel = panels.add_plot_panel(gui, LAYOUTS[0][2])
        self.layout = WindowLayout(self.plot_panel.panel, self.safety.panel)
        self.layout.follow(client.camera)  # now: docking the plots resizes the 3D view
        with self.plot_panel.tracking:
            self.plots = ClinicalPlots(gui)
        self.history, history_tab = panels.add_history_tab(gui, self.plot_panel.panel)
        with history_tab:
            self.progress = ProgressPlots(gui)
        self.patient_panel = panels.add_patient_panel(gui, frame.patient_options,
                                                      frame.patient_option)
        self.metrics = panels.add_metrics_panel(gui)
        self.session_panel = panels.add_session_panel(
            gui, values, frame.choices, frame.source, frame.session_name)
        self.protocol_panel = panels.add_protocol_panel(gui, values)
        self.gains_panel = panels.add_gains_panel(gui, values, values["controller.name"])
        self.results = panels.add_results_panel(gui)
        view_folder, self.engineer_view = panels.add_view_panel(gui)
        self.layout.listen(gui, view_folder)
        self.heartbeat = heartbeat.listen(gui, view_folder,
                                          lambda: dashboard.state.heartbeat(self.id))
        self.inputs: panels.Inputs = {**self.session_panel.inputs,
                                      **self.protocol_panel.inputs, **self.gains_panel.inputs}
        self.errors = {**self.session_panel.errors, **self.protocol_panel.errors,
                       **self.gains_panel.errors}
        self.engineer: _Engineer | None = None
        self._sent: dict[tuple[int, str], Any] = {}
        self._form_revision = frame.form_revision
        self._shown_revision = frame.shown_revision
        self._finished_revision = -1
        self._runs: dict[str, RunInfo] = {}
        self._shown_run: str | None = None
        self._note_read: tuple[str | None, str] = (None, "")  # run, its note as on disk
        self._shown_name = frame.session_name
        self._takeover_modal: GuiModalHandle | None = None
        self._asking = dialogs.AskForControl()
        self._history_revision = -1
        self._takeover_asked: Takeover | None = None
        self._edit_revision = frame.edit_revision
        self._tuning_revision: tuple[int, int] = (-1, -1)
        self._connect()

    # -- callbacks ----------------------------------------------------------------------------

    def _connect(self) -> None:
        d, c = self.dashboard, self.client
        for key, handle in self.inputs.items():
            handle.on_update(self._input_callback(key))
        sp, s, r = self.session_panel, self.safety, self.results

        def on_user(command, *args):
            def callback(event: viser.GuiEvent) -> None:
                if event.client is not None:
                    command(c, *(arg() for arg in args))
            return callback

        s.emergency_stop.on_click(lambda event: d.emergency_stop(c))
        s.start.on_click(on_user(d.start))
        s.pause.on_click(on_user(d.pause_or_resume))
        s.stop.on_click(on_user(d.stop))
        s.acknowledge.on_click(on_user(d.acknowledge))
        s.take_control.on_click(on_user(self._take_control))
        sp.choice.on_update(on_user(d.load_choice, lambda: sp.choice.value))
        sp.upload.on_upload(on_user(d.upload, lambda: sp.upload.value))
        sp.download.on_click(on_user(d.download))
        sp.save.on_click(on_user(d.save_as, lambda: sp.save_name.value))
        for name, button in self.gains_panel.reset.items():
            button.on_click(on_user(d.reset_gains, lambda name=name: name))
        self.gains_panel.apply_live.on_click(on_user(d.apply_live_gains))
        r.refresh.on_click(on_user(d.refresh_runs))
        for name, button in r.downloads.items():
            button.on_click(on_user(d.download_run, lambda: r.runs.value,
                                    lambda name=name: name))
        r.report.on_click(on_user(d.download_report, lambda: r.runs.value))
        r.save_note.on_click(on_user(d.save_note, lambda: r.runs.value, lambda: r.note.value))
        pp = self.patient_panel
        pp.choice.on_update(on_user(d.select_patient, lambda: pp.choice.value))
        pp.new.on_click(on_user(self._new_patient))
        self.history.report.on_click(on_user(d.download_progress_report))
        tp = self.gains_panel.tune
        tp.start.on_click(on_user(d.start_tuning))
        tp.apply.on_click(on_user(d.apply_tuning))
        tp.discard.on_click(on_user(d.discard_tuning))
        self.engineer_view.on_update(lambda event: self._toggle_engineer())

    def _input_callback(self, key: str):
        def callback(event: viser.GuiEvent) -> None:
            if event.client is not None:
                self.dashboard.state.set_value(key, event.target.value, by=self.id)

        return callback

    def _take_control(self, client: viser.ClientHandle) -> None:
        state = self.dashboard.state
        if state.operator is None:
            state.take_control(self.id)
        else:
            self._asking.open(client.gui, state, self.id)

    def _show_takeover_question(self, takeover: Takeover | None, operator: bool) -> None:
        """The operator is asked, once per request; a request from another screen
        replaces the question."""
        asked = takeover if operator else None
        if asked == self._takeover_asked:
            return
        if self._takeover_modal is not None:
            self._takeover_modal.close()
            self._takeover_modal = None
        self._takeover_asked = asked
        if asked is None:
            return
        self._takeover_modal = dialogs.ask_to_hand_over(self.client.gui, self.dashboard.state,
                                                        self.id, asked)

    def _new_patient(self, client: viser.ClientHandle) -> None:
        dialogs.new_patient(client.gui, self.dashboard.state.desk.clinic.next_code(),
                            lambda data: self.dashboard.add_patient(self.client, data))

    def _toggle_engineer(self) -> None:
        on = bool(self.engineer_view.value)
        self.gains_panel.folder.visible = on
        if on and self.engineer is None:
            self.engineer = _Engineer(self.client.gui, self.plot_panel.panel)
        elif not on and self.engineer is not None:
            self.engineer.remove()
            self.engineer = None

    # -- showing a frame ----------------------------------------------------------------------

    def _set(self, handle: Any, attr: str, value: Any) -> None:
        """Assign only what changed: every assignment is a message to the browser."""
        key = (id(handle), attr)
        if self._sent.get(key, _UNSET) == value:
            return
        self._sent[key] = value
        setattr(handle, attr, value)

    def show(self, frame: Frame) -> None:
        """Bring this tab up to date with ``frame``."""
        operator = frame.operator == self.id
        with self.client.atomic():
            if frame.form_revision != self._form_revision:
                self._form_revision = frame.form_revision
                self._push_form(frame)
            elif frame.edit_revision != self._edit_revision and frame.edited_by != self.id:
                self._push_values(frame)  # another screen typed: show it here too
            self._edit_revision = frame.edit_revision
            self._show_form(frame, operator)
            self._show_safety(frame, operator)
            if frame.shown_revision != self._shown_revision:
                self._shown_revision = frame.shown_revision
                self.plots.clear()
                if self.engineer is not None:
                    self.engineer.plots.clear()
            self.plots.show(frame.plots)
            self._set(self.metrics, "content", frame.metrics)
            if self.engineer is not None:
                self.engineer.plots.show(frame.plots)
                self._set(self.engineer.loop, "content", frame.loop)
            if frame.runs is not None:
                self._show_runs(frame.runs)
            self._show_selected_run(operator)
            self._show_patient(frame, operator)
            self._show_tuning(frame, operator)
        self._show_takeover_question(frame.takeover, operator)
        self._asking.close_unless(frame.operator)

    def _show_tuning(self, frame: Frame, operator: bool) -> None:
        tp = self.gains_panel.tune
        self._set(tp.start, "disabled", not operator or frame.locked or frame.tuning_running)
        self._set(tp.progress, "visible", frame.tuning_running)
        self._set(tp.progress, "value", frame.tuning_percent)
        self._set(tp.summary, "content", frame.tuning_summary)
        self._set(tp.apply, "visible", frame.tuning_can_apply)
        self._set(tp.apply, "disabled", not operator or frame.locked)
        self._set(tp.discard, "visible", bool(frame.tuning_summary) and not frame.tuning_running)
        self._set(tp.discard, "disabled", not operator)
        if frame.tuning_revision != self._tuning_revision:
            self._tuning_revision = frame.tuning_revision
            shown = frame.tuning_figure is not None
            if shown:
                tp.plot.image = frame.tuning_figure
            self._set(tp.plot, "visible", shown)

    def _push_form(self, frame: Frame) -> None:
        for key, handle in self.inputs.items():
            handle.value = frame.values[key]
            self._sent.pop((id(handle), "value"), None)
        choice = frame.source
        sp = self.session_panel
        self._set(sp.choice, "options", frame.choices)  # a session saved just now is one
        if choice in sp.choice.options:
            sp.choice.value = choice  # type: ignore[misc]  # viser 1.1 typing
        if frame.session_name != self._shown_name:  # a new session: offer its name
            self._shown_name = frame.session_name
            sp.save_name.value = frame.session_name  # type: ignore[misc]  # viser 1.1 typing

    def _push_values(self, frame: Frame) -> None:
        """Copy only the inputs whose value differs (the tab that typed is left alone:
        what it shows is what it typed)."""
        for key, handle in self.inputs.items():
            if handle.value != frame.values[key]:
                handle.value = frame.values[key]

    def _show_form(self, frame: Frame, operator: bool) -> None:
        values = frame.values
        editable = operator and not frame.locked
        for key, handle in self.inputs.items():  # a patient's record sets the body
            live = operator and key in frame.live_gain_keys
            self._set(handle, "disabled", not live and (not editable or (
                frame.patient_selected and key in SUBJECT_KEYS)))
        for joint in JOINT_NAMES:
            moves = bool(values[f"{joint}.moves"])
            for field in PROTOCOL_FIELDS[joint][1:]:
                self._set(self.inputs[field.key], "disabled", not editable or not moves)
        self._set(self.inputs["condition.severity"], "visible",
                  values["condition.kind"] != "relaxed")
        controller = values["controller.name"]
        for name, folder in self.gains_panel.folders.items():
            self._set(folder, "visible", name == controller)
        for button in self.gains_panel.reset.values():
            self._set(button, "disabled", not editable)
        self._set(self.gains_panel.apply_live, "disabled",
                  not (operator and frame.live_gain_keys))
        for key, error in self.errors.items():
            problem = frame.field_problems.get(key)
            self._set(error, "visible", problem is not None)
            if problem is not None:
                self._set(error, "content", panels.field_error_html(*problem))
        for joint, tab in self.protocol_panel.tabs.items():  # a refused value on a tab
            refused = any(key.startswith(f"{joint}.") for key in frame.field_problems)
            self._set(tab, "icon", viser.Icon.ALERT_TRIANGLE if refused else None)
        sp = self.session_panel
        self._set(sp.choice, "options", frame.choices)
        self._set(sp.choice, "disabled", not editable)
        self._set(sp.upload, "disabled", not editable)
        self._set(sp.save, "disabled", not operator)
        self._set(sp.loaded, "content", frame.loaded_note)
        self._set(sp.problems, "content", frame.section_problems["session"])
        self._set(self.protocol_panel.problems, "content", frame.section_problems["protocol"])
        self._set(self.gains_panel.problems, "content", frame.section_problems["controller"])
        self._set(self.protocol_panel.summary, "content", frame.protocol_summary)

    def _show_safety(self, frame: Frame, operator: bool) -> None:
        s = self.safety
        status = frame.status + ("  \n" + frame.watchdog if frame.watchdog else "")
        self._set(s.status, "content", status)
        latched = frame.latch is not None
        self._set(s.acknowledge, "visible", latched)
        self._set(s.acknowledge, "disabled", not operator or frame.locked)
        for button in (s.start, s.pause, s.stop):  # nothing to start or stop until then
            self._set(button, "visible", not latched)
        self._set(s.start, "disabled", not (operator and frame.start_allowed))
        self._set(s.pause, "disabled", not (operator and frame.pause_allowed))
        self._set(s.stop, "disabled", not (operator and frame.stop_allowed))
        label = "Resume" if frame.pausing else "Pause"
        self._set(s.pause, "label", label)
        self._set(s.pause, "icon", viser.Icon.PLAYER_PLAY if frame.pausing
                  else viser.Icon.PLAYER_PAUSE)
        self._set(s.progress, "value", frame.progress)
        self._set(s.progress_text, "content", frame.progress_text)
        self._set(s.role, "content", text.role_text(self.id, frame.operator, frame.takeover))
        self._set(s.take_control, "visible", not operator)
        asked = frame.takeover is not None and frame.takeover.by == self.id
        self._set(s.take_control, "disabled", asked)

    def _show_patient(self, frame: Frame, operator: bool) -> None:
        pp = self.patient_panel
        needle = str(pp.search.value).strip().casefold()
        options = tuple(o for i, o in enumerate(frame.patient_options)
                        if i < 2 or not needle or needle in o.casefold()
                        or o == frame.patient_option)
        self._set(pp.choice, "options", options)
        if pp.choice.value != frame.patient_option and frame.patient_option in options:
            pp.choice.value = frame.patient_option  # type: ignore[misc]  # viser 1.1 typing
        editable = operator and not frame.locked
        self._set(pp.choice, "disabled", not editable)
        self._set(pp.new, "disabled", not editable)
        self._set(pp.profile, "content", frame.patient_profile)
        self._set(self.history.report, "disabled", not frame.patient_selected)
        if frame.history_revision != self._history_revision:
            self._history_revision = frame.history_revision
            self.history.table.content = frame.history_table
            self.progress.show(frame.progress_data)

    def _show_runs(self, runs: tuple[RunInfo, ...]) -> None:
        self._runs = titled(list(runs))
        options = tuple(self._runs) or (panels.NO_RUNS,)
        handle = self.results.runs
        newest_changed = options[0] != handle.options[0]
        self._set(handle, "options", options)
        if newest_changed:
            handle.value = options[0]  # type: ignore[misc]  # viser 1.1 typing
        for button in (*self.results.downloads.values(), self.results.report):
            self._set(button, "disabled", not self._runs)
        self._shown_run = None

    def _show_selected_run(self, operator: bool) -> None:
        """The chosen run's summary and note. A note being typed (it differs from the one
        on disk) stays while the list is refreshed; Save note is offered once it does."""
        name, r = self.results.runs.value, self.results
        run = self._runs.get(name)
        if name != self._shown_run:
            self._shown_run = name
            self._set(r.summary, "content", "" if run is None else text.run_summary(run))
            saved = "" if run is None else read_note(run.path)
            typing = self._note_read[0] == name and r.note.value != self._note_read[1]
            if not typing:
                r.note.value = saved  # type: ignore[misc]  # viser 1.1 typing
            self._note_read = (name, saved)
        unchanged = r.note.value == self._note_read[1]
        self._set(r.save_note, "disabled", not operator or run is None or unchanged)
        self._set(r.note, "disabled", not operator or run is None)


class _Engineer:
    """The engineer's panel: sliding variable, switching gain, the loop's timing."""

    def __init__(self, gui: viser.GuiApi, below: viser.PanelHandle) -> None:
        self.panel = gui.add_panel()
        with self.panel.add_tab("Engineer", viser.Icon.WAVE_SINE):
            self.plots = EngineerPlots(gui)
            self.loop = gui.add_markdown("")
        self.panel.dock_below(below)

    def remove(self) -> None:
        self.panel.remove()


_UNSET = object()
SUBJECT_KEYS = frozenset(field.key for field in SUBJECT_FIELDS)


__all__ = ["ClientView"]


"""GUI panels: functions that build one part of one screen's GUI and return its handles.

Nothing here reacts to anything: :mod:`rehab_app.dashboard.view` attaches the callbacks
(which only submit commands) and refreshes the handles from the state. Inputs are built
from :mod:`rehab_app.dashboard.fields`, so each handle is stored under its field's key,
each with the message beside it that says what is wrong with its value.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from rehab_app.controllers import CONTROLLER_NAMES
from rehab_app.dashboard.field_values import TEXT_KINDS
from rehab_app.dashboard.fields import (
    CONDITION_FIELDS,
    CONTROLLER_FIELD,
    GAIN_FIELDS,
    JOINT_TITLES,
    PROTOCOL_FIELDS,
    SUBJECT_FIELDS,
    Field,
    Kind,
)
from rehab_app.dashboard.results import RUN_FILES
from rehab_app.exoskeleton import JOINT_NAMES

if TYPE_CHECKING:
    # viser 1.1 returns it from add_progress_bar but does not export it.
    from viser._gui_handles import GuiProgressBarHandle

Inputs = dict[str, Any]
"""GUI input handles by field key."""

NO_RUNS = "(no runs yet)"

ESTOP_LABEL = "Emergency stop"
"""The emergency stop's label (the page's Escape key finds the button by it)."""

FIELD_ERROR_CLASS = "rehab-field-error"
"""Class of the message shown under an input whose value is refused (the page marks the
input above it invalid: red border, ``aria-invalid``)."""

SAFETY_PANEL_HEIGHT_PX = 300

APPLY_LIVE_LABEL = "Apply gains now"


def add_input(gui: viser.GuiApi, field: Field, value: Any) -> tuple[Any, viser.GuiHtmlHandle]:
    """One input for ``field`` showing ``value`` (the form's), and the message under it
    (hidden until its value is refused)."""
    if field.kind in TEXT_KINDS:
        handle: Any = gui.add_text(field.label, str(value), hint=field.hint)
    elif field.kind is Kind.CHOICE:
        handle = gui.add_dropdown(field.label, field.choices, initial_value=value,
                                  hint=field.hint)
    elif field.kind is Kind.FLAG:
        handle = gui.add_checkbox(field.label, bool(value), hint=field.hint)
    else:
        raise TypeError(f"no input for {field.kind}")
    error = gui.add_html("", visible=False)
    return handle, error


def field_error_html(plain: str, technical: str) -> str:
    """The message under a refused input: plain words; the technical line as its tooltip."""
    from rehab_app.dashboard.text import escape

    return (f'<div class="{FIELD_ERROR_CLASS}" role="alert" title="{escape(technical)}" '
            f'style="color:#c92a2a;font-size:0.8em;padding:0 0.75em 0.4em 0.75em">'
            f"⚠ {escape(plain)}</div>")


@dataclasses.dataclass
class SafetyPanel:
    """Always in view: the emergency stop, the status, the progress, the run buttons,
    and who operates."""

    panel: viser.PanelHandle
    emergency_stop: viser.GuiButtonHandle
    status: viser.GuiMarkdownHandle
    progress: GuiProgressBarHandle
    progress_text: viser.GuiMarkdownHandle
    acknowledge: viser.GuiButtonHandle
    start: viser.GuiButtonHandle
    pause: viser.GuiButtonHandle
    stop: viser.GuiButtonHandle
    role: viser.GuiMarkdownHandle
    take_control: viser.GuiButtonHandle


def add_safety_panel(gui: viser.GuiApi) -> SafetyPanel:
    """A panel docked above the controls: it never scrolls away with them."""
    panel = gui.add_panel()
    with panel.add_tab("Session", viser.Icon.HEART_RATE_MONITOR):
        estop = gui.add_button(
            f"{ESTOP_LABEL} (Esc)", color="red", icon=viser.Icon.HAND_STOP,
            hint="Stops the motion at once and holds the arm; also the Escape key, from "
                 "anywhere on the page. Every screen can press it.")
        status = gui.add_markdown("**Ready**")
        progress = gui.add_progress_bar(0.0, color="green")
        progress_text = gui.add_markdown("")
        acknowledge = gui.add_button(
            "Acknowledge emergency stop", color="red", icon=viser.Icon.CHECK, visible=False,
            hint="Confirms that the patient and the device have been checked; then a "
                 "session can be started again")
        start = gui.add_button("Start", color="green", icon=viser.Icon.PLAYER_PLAY,
                               disabled=True)
        pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE, disabled=True,
                               hint="Slows the protocol to a halt and holds the arm; "
                                    "Resume goes on")
        stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, disabled=True,
                              hint="Ends the session with a smooth safe stop")
        role = gui.add_markdown("")
        take_control = gui.add_button("Take control", icon=viser.Icon.HAND_CLICK,
                                      visible=False,
                                      hint="Operate the session from this screen")
    panel.dock_above(gui.main_panel)
    panel.set_height(SAFETY_PANEL_HEIGHT_PX)
    # open on a phone's bottom sheet, whose sections start collapsed (page.css pins the stop)
    panel.expand()
    return SafetyPanel(panel, estop, status, progress, progress_text, acknowledge, start,
                       pause, stop, role, take_control)


@dataclasses.dataclass
class PatientPanel:
    search: viser.GuiTextHandle
    choice: viser.GuiDropdownHandle
    new: viser.GuiButtonHandle
    profile: viser.GuiMarkdownHandle


def add_patient_panel(gui: viser.GuiApi, options: tuple[str, ...],
                      selected: str) -> PatientPanel:
    """Whom the session is for: search, the picker, New patient, the chosen profile."""
    with gui.add_folder("Patient"):
        search = gui.add_text("Search", "", hint="Part of a code, name or diagnosis")
        choice = gui.add_dropdown("Patient", options, initial_value=selected,
                                  hint="The session is run for this patient (their arm "
                                       "model and range of motion), or as a demo")
        new = gui.add_button("New patient", icon=viser.Icon.USER_PLUS)
        profile = gui.add_markdown("")
    return PatientPanel(search, choice, new, profile)


@dataclasses.dataclass
class HistoryTab:
    table: viser.GuiHtmlHandle
    report: viser.GuiButtonHandle


def add_history_tab(gui: viser.GuiApi, panel: viser.PanelHandle) -> tuple[HistoryTab, Any]:
    """The selected patient's sessions (a table) and progress; returns the tab's handles
    and the tab (the progress plots go in it)."""
    tab = panel.add_tab("History", viser.Icon.HISTORY)
    with tab:
        report = gui.add_button("Progress report (HTML)", icon=viser.Icon.FILE_REPORT,
                                disabled=True,
                                hint="Every session of the patient with the progress plots, "
                                     "as one printable page")
        table = gui.add_html("")
    return HistoryTab(table, report), tab


@dataclasses.dataclass
class SessionPanel:
    choice: viser.GuiDropdownHandle
    loaded: viser.GuiMarkdownHandle
    upload: viser.GuiUploadButtonHandle
    download: viser.GuiButtonHandle
    save_name: viser.GuiTextHandle
    save: viser.GuiButtonHandle
    inputs: Inputs
    errors: dict[str, viser.GuiHtmlHandle]
    problems: viser.GuiMarkdownHandle


def add_session_panel(gui: viser.GuiApi, values: dict[str, Any], choices: tuple[str, ...],
                      choice: str, name: str) -> SessionPanel:
    """Session file (load, upload, download, save as), subject, condition, controller."""
    with gui.add_folder("Session"):
        dropdown = gui.add_dropdown("Session file", choices, initial_value=choice,
                                    hint="Sessions saved in the sessions folder")
        loaded = gui.add_markdown("")
        upload = gui.add_upload_button("Upload JSON", icon=viser.Icon.UPLOAD,
                                       mime_type="application/json",
                                       hint="Load a session file from this computer")
        download = gui.add_button("Download JSON", icon=viser.Icon.DOWNLOAD,
                                  hint="The session as edited here, as a file")
        save_name = gui.add_text("Save as name", name,
                                 hint="Any name, kept as typed; the file name is made from "
                                 "it (accents dropped, other characters become '-')")
        save = gui.add_button("Save as…", icon=viser.Icon.DEVICE_FLOPPY,
                              hint="Write the session into the sessions folder")
        inputs: Inputs = {}
        errors: dict[str, viser.GuiHtmlHandle] = {}
        for field in (*SUBJECT_FIELDS, *CONDITION_FIELDS, CONTROLLER_FIELD):
            inputs[field.key], errors[field.key] = add_input(gui, field, values[field.key])
        problems = gui.add_markdown("")
    return SessionPanel(dropdown, loaded, upload, download, save_name, save, inputs, errors,
                        problems)


@dataclasses.dataclass
class ProtocolPanel:
    inputs: Inputs
    errors: dict[str, viser.GuiHtmlHandle]
    problems: viser.GuiMarkdownHandle
    summary: viser.GuiMarkdownHandle
    tabs: dict[str, Any]  # by joint (viser 1.1 does not export GuiTabHandle)


def add_protocol_panel(gui: viser.GuiApi, values: dict[str, Any]) -> ProtocolPanel:
    """One tab per joint: range, period, repetitions, ramp and hold."""
    inputs: Inputs = {}
    errors: dict[str, viser.GuiHtmlHandle] = {}
    with gui.add_folder("Protocol"):
        group = gui.add_tab_group()
        tabs = {joint: group.add_tab(JOINT_TITLES[joint]) for joint in JOINT_NAMES}
        for joint, tab in tabs.items():
            with tab:
                for field in PROTOCOL_FIELDS[joint]:
                    inputs[field.key], errors[field.key] = add_input(gui, field,
                                                                     values[field.key])
        problems, summary = gui.add_markdown(""), gui.add_markdown("")
    return ProtocolPanel(inputs, errors, problems, summary, tabs)


@dataclasses.dataclass
class GainsPanel:
    folder: viser.GuiFolderHandle
    folders: dict[str, viser.GuiFolderHandle]
    reset: dict[str, viser.GuiButtonHandle]
    inputs: Inputs
    errors: dict[str, viser.GuiHtmlHandle]
    problems: viser.GuiMarkdownHandle
    apply_live: viser.GuiButtonHandle
    tune: TunePanel


@dataclasses.dataclass
class TunePanel:
    """Tune for this patient: the button, the search's progress, what it proposes."""

    start: viser.GuiButtonHandle
    progress: GuiProgressBarHandle
    summary: viser.GuiMarkdownHandle
    plot: viser.GuiImageHandle
    apply: viser.GuiButtonHandle
    discard: viser.GuiButtonHandle


def add_tune_panel(gui: viser.GuiApi) -> TunePanel:
    with gui.add_folder("Tune for this patient", expand_by_default=True):
        start = gui.add_button("Tune for this patient", icon=viser.Icon.ADJUSTMENTS,
                               hint="Search the gains on this patient's model and "
                               "condition (about 64 short simulated runs); nothing changes "
                               "until you apply what it proposes")
        progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        summary = gui.add_markdown("")
        plot = gui.add_image(np.zeros((8, 8, 3), dtype=np.uint8), label="Error against "
                             "peak torque (Pareto front)", visible=False)
        apply = gui.add_button("Apply the proposed gains", color="green",
                               icon=viser.Icon.CHECK, visible=False)
        discard = gui.add_button("Discard", icon=viser.Icon.X, visible=False)
    return TunePanel(start, progress, summary, plot, apply, discard)


def add_gains_panel(gui: viser.GuiApi, values: dict[str, Any], controller: str) -> GainsPanel:
    """The gains of every controller, one sub-folder each; only the selected one shows
    (and the whole folder only in the engineer view)."""
    folders: dict[str, viser.GuiFolderHandle] = {}
    reset: dict[str, viser.GuiButtonHandle] = {}
    inputs: Inputs = {}
    errors: dict[str, viser.GuiHtmlHandle] = {}
    folder = gui.add_folder("Gains", expand_by_default=False, visible=False)
    with folder:
        for name in CONTROLLER_NAMES:
            sub = gui.add_folder(None, visible=name == controller)
            with sub:
                gui.add_markdown({
                    "aitsmc": "Gains of **aitsmc**, the robust law (p, q, Γ: the paper's)",
                    "aitsmc-paper": "Gains of **aitsmc-paper** (defaults: the paper's, "
                                    "section 4)",
                }.get(name, f"Gains of **{name}**"))
                for field in GAIN_FIELDS[name]:
                    inputs[field.key], errors[field.key] = add_input(gui, field,
                                                                     values[field.key])
                reset[name] = gui.add_button("Reset to defaults", icon=viser.Icon.RESTORE)
            folders[name] = sub
        problems = gui.add_markdown("")
        apply_live = gui.add_button(
            APPLY_LIVE_LABEL, color="orange", icon=viser.Icon.BOLT, disabled=True,
            hint="While a session runs: its controller takes the gains edited above at "
                 "once; the session's record says who changed which gains")
        tune = add_tune_panel(gui)
    return GainsPanel(folder, folders, reset, inputs, errors, problems, apply_live, tune)


def add_metrics_panel(gui: viser.GuiApi) -> viser.GuiMarkdownHandle:
    """Tracking and effort metrics (a table, filled while running)."""
    with gui.add_folder("Metrics"):
        return gui.add_markdown("No session yet.")


@dataclasses.dataclass
class ResultsPanel:
    runs: viser.GuiDropdownHandle
    summary: viser.GuiMarkdownHandle
    note: viser.GuiTextHandle
    save_note: viser.GuiButtonHandle
    downloads: dict[str, viser.GuiButtonHandle]
    report: viser.GuiButtonHandle
    refresh: viser.GuiButtonHandle


def add_results_panel(gui: viser.GuiApi) -> ResultsPanel:
    """Recent run folders, a summary of the chosen one, and its files to download."""
    with gui.add_folder("Results", expand_by_default=False):
        runs = gui.add_dropdown("Run", (NO_RUNS,), hint="Recorded runs, newest first")
        summary = gui.add_markdown("")
        note = gui.add_text("Therapist note", "", multiline=True,
                            hint="How the session went; kept with the run and printed in "
                                 "its report")
        save_note = gui.add_button("Save note", icon=viser.Icon.NOTES, disabled=True)
        downloads = {
            name: gui.add_button(f"Download {name}", icon=viser.Icon.DOWNLOAD, disabled=True)
            for name in RUN_FILES
        }
        report = gui.add_button("Report (HTML)", icon=viser.Icon.FILE_REPORT, disabled=True,
                                hint="Figures, metrics and events of the chosen run, as one "
                                     "page")
        refresh = gui.add_button("Refresh list", icon=viser.Icon.REFRESH)
    return ResultsPanel(runs, summary, note, save_note, downloads, report, refresh)


def add_view_panel(gui: viser.GuiApi) -> tuple[viser.GuiFolderHandle, viser.GuiCheckboxHandle]:
    """This screen's view: clinical (default) or with the engineer's details."""
    with gui.add_folder("View", expand_by_default=False) as folder:
        return folder, gui.add_checkbox(
            "Engineer view", False,
            hint="Also show the gains, the sliding variable, θ̂ᵀφ and the loop's timing "
                 "(this screen only)")


@dataclasses.dataclass
class PlotPanel:
    panel: viser.PanelHandle
    tracking: viser.GuiTabHandle


def add_plot_panel(gui: viser.GuiApi, width_px: float) -> PlotPanel:
    """A panel docked on the left for the live plots."""
    panel = gui.add_panel()
    tracking = panel.add_tab("Tracking", viser.Icon.CHART_LINE)
    panel.dock_left()
    panel.set_width(width_px)
    return PlotPanel(panel, tracking)


@dataclasses.dataclass
class EngineerPanel:
    panel: viser.PanelHandle
    sliding: viser.GuiTabHandle
    loop: viser.GuiMarkdownHandle


__all__ = [
    "APPLY_LIVE_LABEL",
    "ESTOP_LABEL",
    "FIELD_ERROR_CLASS",
    "NO_RUNS",
    "EngineerPanel",
    "GainsPanel",
    "HistoryTab",
    "Inputs",
    "PatientPanel",
    "PlotPanel",
    "ProtocolPanel",
    "ResultsPanel",
    "SafetyPanel",
    "SessionPanel",
    "add_gains_panel",
    "add_history_tab",
    "add_input",
    "add_metrics_panel",
    "add_patient_panel",
    "add_plot_panel",
    "add_protocol_panel",
    "add_results_panel",
    "add_safety_panel",
    "add_session_panel",
    "add_view_panel",
    "field_error_html",
]

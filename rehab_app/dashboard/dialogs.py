"""The dialogs of a tab that are more than a notification: asking for control, the
operator's answer to such a request, and the New patient form.

Each function opens its dialog on one tab's GUI and wires its buttons to the state or
the command they stand for; it returns what the view needs to close the dialog later,
if anything (:mod:`rehab_app.dashboard.view` calls them).
"""

from __future__ import annotations

import datetime as _dt
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import viser

from rehab_app.dashboard import panels, text
from rehab_app.dashboard.control import TAKEOVER_TIMEOUT_S, Takeover, client_name
from rehab_app.dashboard.field_values import read_number
from rehab_app.dashboard.fields import JOINT_TITLES
from rehab_app.dashboard.state import DashboardState
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.patients import SEXES, SIDES

if TYPE_CHECKING:
    # viser 1.1 returns it from add_modal but does not export it.
    from viser._gui_handles import GuiModalHandle


def ask_for_control(gui: viser.GuiApi, state: DashboardState, client_id: int,
                    closed: Callable[[], None]) -> GuiModalHandle:
    """"Take control?": asking makes the operator choose, or lets the time run out.
    ``closed`` is called once either button has closed it (the view closes it itself
    when the question no longer stands)."""
    with gui.add_modal("Take control?") as modal:
        gui.add_markdown(f"{escape_name(state.operator)} operates. It will be asked to "
                         "hand over; without an answer within "
                         f"{TAKEOVER_TIMEOUT_S:g} s, control passes to this screen.")
        ask = gui.add_button("Ask for control", color="orange")
        cancel = gui.add_button("Cancel")

    @ask.on_click
    def _(event: viser.GuiEvent) -> None:
        modal.close()
        closed()
        state.take_control(client_id)

    @cancel.on_click
    def _(event: viser.GuiEvent) -> None:
        modal.close()
        closed()

    return modal


class AskForControl:
    """A viewer's "Take control?" dialog: one at a time, however often Take control is
    pressed, and closed as soon as the screen it names no longer operates (it never
    outlives its question; Escape is the emergency stop, never a way to close it)."""

    def __init__(self) -> None:
        self._open: tuple[GuiModalHandle, int | None] | None = None  # and who operated
        self._lock = threading.Lock()  # clicks come from viser's thread pool

    def open(self, gui: viser.GuiApi, state: DashboardState, client_id: int) -> None:
        with self._lock:
            if self._open is None:
                self._open = (ask_for_control(gui, state, client_id, self._closed),
                              state.operator)

    def close_unless(self, operator: int | None) -> None:
        """Close the dialog unless ``operator`` still operates (called every tick)."""
        with self._lock:
            if self._open is not None and self._open[1] != operator:
                self._open[0].close()
                self._open = None

    def _closed(self) -> None:
        with self._lock:
            self._open = None


def ask_to_hand_over(gui: viser.GuiApi, state: DashboardState, client_id: int,
                     takeover: Takeover) -> GuiModalHandle:
    """The operator's question: hand over to the screen that asked, or keep control."""
    with gui.add_modal(f"{client_name(takeover.by).capitalize()} asks to take control") \
            as modal:
        gui.add_markdown("Hand over, or keep control? Without an answer within "
                         f"{TAKEOVER_TIMEOUT_S:g} s, control passes to it.")
        hand_over = gui.add_button("Hand over", color="orange")
        keep = gui.add_button("Keep control", color="green")

    @hand_over.on_click
    def _(event: viser.GuiEvent) -> None:
        state.answer_takeover(client_id, hand_over=True, asked=takeover.by)

    @keep.on_click
    def _(event: viser.GuiEvent) -> None:
        state.answer_takeover(client_id, hand_over=False, asked=takeover.by)

    return modal


SEX_UNCHOSEN = "(choose)"
"""The Sex list's first entry: the form starts empty, nothing is assumed."""


def new_patient(gui: viser.GuiApi, code_offered: str,
                add: Callable[[dict[str, Any]], list[tuple[str, str]]]) -> None:
    """The New patient dialog: the record's fields, empty but for the code offered;
    Create gives them to ``add``, which adds and selects the patient or returns what is
    wrong, by the record's field: each problem is shown under its input (marked red by
    the page) until that input is changed, and nothing is added."""
    errors: dict[str, viser.GuiHtmlHandle] = {}

    def checked(path: str, handle: Any) -> Any:
        errors[path] = gui.add_html("", visible=False)
        handle.on_update(lambda event: setattr(errors[path], "visible", False))
        return handle

    with gui.add_modal("New patient") as modal:
        code = checked("code", gui.add_text(
            "Code", code_offered, hint="Pseudonymous; no names here (e.g. P-0001)"))
        name = checked("display_name", gui.add_text("Display name (optional)", ""))
        born = checked("birth_year", gui.add_text("Birth year (optional)", ""))
        height = checked("height_m", gui.add_text("Height (m)", "", hint="e.g. 1.72"))
        mass = checked("mass_kg", gui.add_text("Mass (kg)", "", hint="e.g. 64"))
        sex = checked("sex", gui.add_dropdown("Sex", (SEX_UNCHOSEN, *SEXES),
                                              initial_value=SEX_UNCHOSEN))
        side = checked("affected_side", gui.add_dropdown("Affected side", SIDES,
                                                         initial_value="right"))
        diagnosis = checked("diagnosis", gui.add_text("Diagnosis (optional)", ""))
        rom = {joint: (checked(f"rom_{joint}.from_deg", gui.add_text(
                           f"{JOINT_TITLES[joint]} passive range from (°)", "")),
                       checked(f"rom_{joint}.to_deg", gui.add_text(
                           f"{JOINT_TITLES[joint]} passive range to (°)", "")))
               for joint in JOINT_NAMES}
        margin = checked("rom_margin_deg", gui.add_text("Margin inside the range (°)", "5"))
        notes = checked("notes", gui.add_text("Notes (optional)", "", multiline=True))
        problems = gui.add_markdown("")
        create = gui.add_button("Create", color="green", icon=viser.Icon.USER_PLUS)
        cancel = gui.add_button("Cancel")

    def number(handle: Any, optional: bool = False) -> Any:
        text_value = str(handle.value).strip()
        if optional and not text_value:
            return None
        try:
            return read_number(text_value)
        except ValueError:
            return text_value  # the record's validation names it

    def show(found: list[tuple[str, str]]) -> None:
        """Each problem under its input (a whole range's under its 'to'); the others,
        and a summary, above the buttons."""
        for error in errors.values():
            error.visible = False
        left = []
        for path, line in found:
            if path == "sex" and sex.value == SEX_UNCHOSEN:
                line = f"Sex: choose {' or '.join(SEXES)}"
            at = path if path in errors else f"{path}.to_deg"
            if at in errors:
                errors[at].content = panels.field_error_html(line, path)
                errors[at].visible = True
            else:
                left.append(line)
        summary = [f"{len(found)} field{'s' if len(found) > 1 else ''} to correct, "
                   "marked in red above"] if len(found) > len(left) else []
        problems.content = text.colored("  \n".join(
            f"⚠ {text.escape(line)}" for line in summary + left), text.RED)

    @create.on_click
    def _(event: viser.GuiEvent) -> None:
        data: dict[str, Any] = {
            "code": code.value.strip(), "display_name": name.value,
            "sex": "" if sex.value == SEX_UNCHOSEN else sex.value,
            "affected_side": side.value, "diagnosis": diagnosis.value,
            "notes": notes.value, "height_m": number(height),
            "mass_kg": number(mass),
            "rom_margin_deg": number(margin),
        }
        year = number(born, optional=True)
        if year is not None:
            data["birth_year"] = int(year) if isinstance(year, float) and \
                year.is_integer() else year
        today = _dt.date.today().isoformat()
        for joint, (lo, hi) in rom.items():
            a, b = number(lo, True), number(hi, True)
            if a is not None or b is not None:
                data[f"rom_{joint}"] = {"from_deg": a, "to_deg": b, "measured_on": today}
        found = add(data)
        if found:
            show(found)
        else:
            modal.close()

    @cancel.on_click
    def _(event: viser.GuiEvent) -> None:
        modal.close()


def escape_name(client: int | None) -> str:
    return text.escape(client_name(client)).capitalize()


__all__ = ["SEX_UNCHOSEN", "AskForControl", "ask_for_control", "ask_to_hand_over", "escape_name",
           "new_patient"]

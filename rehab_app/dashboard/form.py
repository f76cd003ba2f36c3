"""The session form: what the dashboard's inputs hold, and the session they describe.

Every input has a value under its field's key (:mod:`rehab_app.dashboard.fields`).
Numbers are kept as the **text the user typed**, never rounded or dropped, and read when
the session is built (:mod:`rehab_app.dashboard.field_values`): text that is not a
number is a problem of that field. An input therefore never shows anything but what will
be used, or nothing is used at all.

:meth:`Form.validate` gives the :class:`~rehab_app.protocols.Session` the form describes
(the same checks as a session file) or every problem, each naming its field path. The
form remembers the session it was loaded from, which supplies what it does not edit
(start posture, safety limits, plant options, seed…) and tells whether there are unsaved
changes.

Not thread-safe on its own: :class:`rehab_app.dashboard.state.DashboardState` holds
its lock around every call.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

from rehab_app.controllers import CONTROLLER_NAMES, default_config
from rehab_app.dashboard.field_values import from_gui, reads_as, show_number, to_form, to_json
from rehab_app.dashboard.fields import (
    CUSTOM_SUBJECT,
    DEFAULT_MOTION,
    FIELDS,
    GAIN_FIELDS,
    PROTOCOL_FIELDS,
    SUBJECT_PRESETS,
    Field,
)
from rehab_app.errors import InvalidInputError, Problem, UnknownNameError
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.human import CONDITION_KINDS, condition_from_kind
from rehab_app.protocols import Session
from rehab_app.session_files import session_from_data, session_to_json_data
from rehab_app.subject import Subject


@dataclasses.dataclass(frozen=True)
class Validation:
    """The session the form describes, or why there is none."""

    session: Session | None
    problems: tuple[Problem, ...]

    @property
    def valid(self) -> bool:
        return self.session is not None


# -- the form ------------------------------------------------------------------------------------


class Form:
    """The inputs' values, the session they came from, and what they describe."""

    def __init__(self, session: Session) -> None:
        self._values: dict[str, Any] = {}
        self._base: dict[str, Any] = {}
        self._loaded: dict[str, Any] = {}
        # Configurations kept per controller and per condition kind, so that switching
        # away and back keeps what was loaded or edited.
        self._controllers: dict[str, dict[str, Any]] = {
            name: default_config(name).model_dump(mode="json") for name in CONTROLLER_NAMES
        }
        self._conditions: dict[str, dict[str, Any]] = {
            kind: condition_from_kind(kind).model_dump(mode="json") for kind in CONDITION_KINDS
        }
        self._validation = Validation(None, ())
        self._validated_revision = -1
        self._dirty = False
        self.form_revision = 0
        """Bumped when the form changes other than by typing in an input (load, preset,
        reset, refused edit): the GUI copies the form back into its inputs."""
        self.edit_revision = 0
        """Bumped on every change of the form."""
        for joint in JOINT_NAMES:
            self._set_motion(joint, None)
        for controller in CONTROLLER_NAMES:
            self._set_gains(controller)
        self._values["condition.severity"] = show_number(1.0)
        self.load(session)

    # -- values -------------------------------------------------------------------------------

    def value(self, key: str) -> Any:
        return self._values[key]

    def values(self) -> dict[str, Any]:
        return dict(self._values)

    def set_value(self, key: str, value: Any) -> bool:
        """An input changed (a user typed). Returns whether the form changed."""
        field = FIELDS.get(key)
        if field is None:
            raise UnknownNameError("input", key, FIELDS)
        value = from_gui(field, value)
        if _same(self._values.get(key), value):
            return False
        self._values[key] = value
        self.edit_revision += 1
        if key == "subject.preset":
            self._apply_preset(value)
        elif key.startswith("subject."):
            self._match_preset()
        return True

    def refresh(self) -> None:
        """Ask the GUI to copy the form into its inputs again."""
        self.form_revision += 1

    def reset_gains(self, controller: str) -> None:
        """Put the default gains (the paper's, for the AITSMC) back for ``controller``."""
        if controller not in CONTROLLER_NAMES:
            raise UnknownNameError("controller.name", controller, CONTROLLER_NAMES)
        self._controllers[controller] = default_config(controller).model_dump(mode="json")
        self._set_gains(controller)
        self._changed()

    def set_gains(self, controller: str, gains: dict[str, Any]) -> None:
        """Show ``gains`` (complete, as JSON values) for ``controller`` (tuning's)."""
        if controller not in CONTROLLER_NAMES:
            raise UnknownNameError("controller.name", controller, CONTROLLER_NAMES)
        config = copy.deepcopy(self._controllers.get(controller)
                               or default_config(controller).model_dump(mode="json"))
        config["gains"] = copy.deepcopy(gains)
        self._controllers[controller] = config
        self._set_gains(controller)
        self._changed()

    def _apply_preset(self, name: str) -> None:
        subject = SUBJECT_PRESETS.get(name)
        if subject is None:
            return  # "Custom" (or an unknown entry): keep the numbers
        self._values["subject.height_m"] = show_number(subject.height_m)
        self._values["subject.mass_kg"] = show_number(subject.mass_kg)
        self._values["subject.sex"] = subject.sex
        self._values["subject.anthropometry"] = subject.anthropometry
        self.form_revision += 1

    def _match_preset(self) -> None:
        preset = CUSTOM_SUBJECT
        for name, subject in SUBJECT_PRESETS.items():
            if (
                reads_as(self._values.get("subject.height_m"), subject.height_m)
                and reads_as(self._values.get("subject.mass_kg"), subject.mass_kg)
                and self._values.get("subject.sex") == subject.sex
                and self._values.get("subject.anthropometry") == subject.anthropometry
            ):
                preset = name
                break
        if self._values.get("subject.preset") != preset:
            self._values["subject.preset"] = preset
            self.form_revision += 1

    def _set_motion(self, joint: str, motion: dict[str, Any] | None) -> None:
        """Form values of one joint's motion; ``None`` keeps the shown values (or the
        defaults) and unticks the joint."""
        fields = {f.key.split(".", 1)[1]: f for f in PROTOCOL_FIELDS[joint]}
        shown = motion
        if shown is None:
            if f"{joint}.period_s" in self._values:
                self._values[fields["moves"].key] = False
                return
            shown = DEFAULT_MOTION[joint]
        a, b = shown["range_deg"]
        self._values[fields["moves"].key] = motion is not None
        self._values[fields["from_deg"].key] = show_number(a)
        self._values[fields["to_deg"].key] = show_number(b)
        for name in ("period_s", "repetitions", "ramp_s", "hold_s"):
            value = shown.get(name, DEFAULT_MOTION[joint][name])
            self._values[fields[name].key] = show_number(value)

    def _set_gains(self, controller: str) -> None:
        config = self._controllers[controller]
        for field in GAIN_FIELDS[controller]:
            self._values[field.key] = to_form(field, _get_path(config, _config_path(field)))

    # -- loading ------------------------------------------------------------------------------

    def load(self, session: Session) -> None:
        """Show ``session``; it becomes what unsaved changes are measured against."""
        data = session_to_json_data(session)
        self._base = copy.deepcopy(data)
        protocol = data["protocol"]
        for joint in JOINT_NAMES:
            self._set_motion(joint, protocol.get(joint))
        subject = data["subject"]
        for key in ("height_m", "mass_kg", "sex", "anthropometry"):
            self._values[f"subject.{key}"] = to_form(FIELDS[f"subject.{key}"], subject[key])
        self._match_preset()
        condition = data["condition"]
        self._conditions[condition["kind"]] = copy.deepcopy(condition)
        self._values["condition.kind"] = condition["kind"]
        if "severity" in condition:
            self._values["condition.severity"] = show_number(condition["severity"])
        controller = data["controller"]
        self._controllers[controller["name"]] = copy.deepcopy(controller)
        self._values["controller.name"] = controller["name"]
        self._set_gains(controller["name"])
        self._changed()
        self.mark_saved()

    def show_subject(self, subject: Subject) -> None:
        """Show ``subject``'s body in the subject inputs (a patient was chosen: the
        session is run with the patient's, whatever these say)."""
        data = subject.model_dump(mode="json")
        for key in ("height_m", "mass_kg", "sex", "anthropometry"):
            self._values[f"subject.{key}"] = to_form(FIELDS[f"subject.{key}"], data[key])
        self._match_preset()
        self._changed()

    def mark_saved(self, name: str | None = None,
                   data: dict[str, Any] | None = None, **fields: Any) -> None:
        """What is on file is the form as it is now, or the session ``data`` that was
        written (under ``name``, if given, and with the other top-level ``fields`` it was
        written with, such as its ``title`` and ``description``)."""
        changes = dict(fields)
        if name is not None:
            changes["name"] = name
        if changes:
            self._base.update(changes)
            self._changed()
        if data is None:
            data, _ = self.session_data()
        self._loaded = copy.deepcopy(data)
        self._loaded.update(changes)
        self._validated_revision = -1

    @property
    def session_name(self) -> str:
        """What the loaded (or last saved) session is called: its title (as typed, in any
        script) if it has one, else its file name."""
        return str(self._base.get("title") or self._base.get("name", "session"))

    @property
    def dirty(self) -> bool:
        """The form describes something else than what was loaded or saved."""
        self.validate()
        return self._dirty

    # -- validation ---------------------------------------------------------------------------

    def validate(self) -> Validation:
        """The session the form describes, or its problems (cached per edit)."""
        if self._validated_revision == self.edit_revision:
            return self._validation
        data, problems = self.session_data()
        session = None
        try:
            session = session_from_data(data)
        except InvalidInputError as exc:
            known = {p.field for p in problems}
            problems.extend(p for p in exc.problems if p.field not in known)
        self._validation = Validation(None if problems else session, tuple(problems))
        self._validated_revision = self.edit_revision
        self._dirty = data != self._loaded
        return self._validation

    def session_data(self) -> tuple[dict[str, Any], list[Problem]]:
        """The session's JSON data from the form, and the inputs that are not numbers."""
        form = self._values
        problems: list[Problem] = []
        data = copy.deepcopy(self._base)

        def number(key: str) -> Any:
            return to_json(FIELDS[key], form[key], problems)

        protocol = data.setdefault("protocol", {})
        for joint in JOINT_NAMES:
            if form[f"{joint}.moves"]:
                protocol[joint] = {
                    "range_deg": [number(f"{joint}.from_deg"), number(f"{joint}.to_deg")],
                    **{name: number(f"{joint}.{name}")
                       for name in ("period_s", "repetitions", "ramp_s", "hold_s")},
                }
            else:
                protocol.pop(joint, None)
        subject = data.setdefault("subject", {})
        for key in ("height_m", "mass_kg"):
            subject[key] = number(f"subject.{key}")
        for key in ("sex", "anthropometry"):
            subject[key] = form[f"subject.{key}"]
        kind = form["condition.kind"]
        condition = copy.deepcopy(self._conditions.get(kind, {"kind": kind}))
        if kind != "relaxed":
            condition["severity"] = number("condition.severity")
        data["condition"] = condition
        name = form["controller.name"]
        controller = copy.deepcopy(self._controllers.get(name, {"name": name}))
        for field in GAIN_FIELDS.get(name, ()):
            _set_path(controller, _config_path(field), to_json(field, form[field.key], problems))
        data["controller"] = controller
        return data, problems

    def _changed(self) -> None:
        self.edit_revision += 1
        self.form_revision += 1


# -- helpers -------------------------------------------------------------------------------------


def _config_path(field: Field) -> str:
    return field.path.removeprefix("controller.")


def _same(a: Any, b: Any) -> bool:
    return type(a) is type(b) and a == b


def _get_path(data: dict[str, Any], path: str) -> Any:
    node: Any = data
    for part in path.split("."):
        node = node[part]
    return node


def _set_path(data: dict[str, Any], path: str, value: Any) -> None:
    parts = path.split(".")
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value


__all__ = ["Form", "Validation"]

"""How the dashboard names inputs, settings, numbers and units for a therapist.

``Elbow 'To'``, ``ε boundary layer``, ``α (elbow)`` for an input as it is labelled on
screen; a plain name for a setting that has no input (``Torque limit``); numbers shown
compactly (``170``, not ``170.0``) with a real minus sign (``−5``) and their unit
(``170°``, ``1.5 s``). :mod:`rehab_app.dashboard.messages` and
:mod:`rehab_app.dashboard.endings` build their sentences from these.
"""

from __future__ import annotations

import math
import numbers
import re
from typing import Any

from pydantic import BaseModel

from rehab_app.controllers import CONTROLLER_NAMES, ItsmConfig
from rehab_app.dashboard.fields import FIELDS, JOINT_TITLES, Field, Kind, field_for_problem
from rehab_app.errors import MISSING
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.human import Spastic
from rehab_app.subject import HEIGHT_RANGE_M, MASS_RANGE_KG

MINUS = "\N{MINUS SIGN}"


def _declared_range(model: type[BaseModel], name: str) -> tuple[float, float]:
    """The ``ge``/``le`` bounds pydantic checks for ``model.name``."""
    lo = hi = math.nan
    for bound in model.model_fields[name].metadata:
        lo = getattr(bound, "ge", lo)
        hi = getattr(bound, "le", hi)
    return lo, hi


WHOLE_RANGES: dict[str, tuple[float, float]] = {
    "subject.height_m": HEIGHT_RANGE_M,
    "subject.mass_kg": MASS_RANGE_KG,
    "condition.severity": _declared_range(Spastic, "severity"),
    "controller.nominal_mismatch": _declared_range(ItsmConfig, "nominal_mismatch"),
}
"""Inputs whose whole range is the answer when either end is crossed ("between 1.4 m and
2.1 m"): the subject's anthropometric range, the severity scale, the mass error. Other
inputs name only the bound crossed ("at least 1"): their other end is a sanity cap
(1000 repetitions, a 600 s period) that would only distract."""

SETTING_NAMES: dict[str, str] = {
    "safety.torque_limit_nm": "Torque limit",
    "safety.saturation_fault_s": "Time allowed at full torque",
    "safety.soft_limit_margin_deg": "Range-of-motion margin",
    "safety.velocity_limit_deg_s": "Speed limit",
    "safety.acceleration_limit_deg_s2": "Acceleration limit",
    "safety.tracking_error_deg": "Tracking error limit",
    "safety.tracking_error_window_s": "Time allowed off track",
    "safety.estimate_norm_max": "Bound of the adaptive estimates",
    "safety.chattering_nm": "Chattering limit",
    "safety.chattering_window_s": "Chattering window",
    "safety.chattering_rms_warning_nm": "Torque buzz warning",
    "safety.chattering_rms_fault_nm": "Torque buzz limit",
    "safety.chattering_rms_window_s": "Torque buzz window",
    "safety.lag_warning_s": "Loop lag warning",
    "safety.lag_fault_s": "Loop lag limit",
    "safety.max_reference_speed_deg_s": "Highest planned speed",
    "safety.max_reference_accel_deg_s2": "Highest planned acceleration",
    "safety.operator_timeout_s": "Time allowed without an operator screen",
    "safety.max_pause_s": "Longest pause",
    "safety.safe_stop.decel_s": "Safe-stop deceleration time",
    "safety.safe_stop.emergency_decel_s": "Emergency-stop deceleration time",
    "safety.safe_stop.hold_s": "Safe-stop hold time",
    "safety.safe_stop.kp_nm_per_rad": "Safe-stop stiffness K_p",
    "safety.safe_stop.kd_nms_per_rad": "Safe-stop damping K_d",
    "safety.safe_stop.rest_speed_deg_s": "Speed counted as at rest",
    "safety.safe_stop.max_duration_s": "Time allowed to come to rest",
    "protocol.settle_s": "Rest after the last motion",
    "condition.duration_s": "Length of the resistance bursts",
    "condition.mean_interval_s": "Time between resistance bursts",
    "duration_s": "Session duration",
    "(file)": "The file",
    "": "The file",
}
"""Plain names of session settings that have no input on the dashboard (they come from
a session file or the device profile)."""

_UNITS = {"deg": "°"}
"""Units as shown after a value, where they differ from the label's."""

_PATH_UNITS = (  # longest suffix first
    ("_nms_per_rad", "N·m·s/rad"), ("_nm_per_rad", "N·m/rad"), ("_deg_s2", "°/s²"),
    ("_deg_s", "°/s"), ("_rad_s", "rad/s"), ("_per_s", "1/s"), ("_nm_s", "N·m/s"),
    ("_deg", "°"), ("_nm", "N·m"), ("_hz", "Hz"), ("_kg", "kg"), ("_m", "m"), ("_s", "s"),
)
"""Units read off a setting's name (``velocity_limit_deg_s``: °/s), for settings
without an input."""



# -- names, numbers and units ----------------------------------------------------------------


def joint_label(joint: str) -> str:
    """The joint as a title: ``"elbow"`` → ``"Elbow"`` (also from a field key or path
    naming it: ``"elbow.period_s"``, ``"protocol.elbow.period_s"``); ``""`` if none."""
    for part in re.split(r"[.\[\]]", str(joint)):
        if part in JOINT_TITLES:
            return JOINT_TITLES[part]
    return ""


def number(value: Any) -> str:
    """A number as a therapist reads it: ``170`` (not ``170.0``), ``−5`` with a real minus
    sign, ``0.25``, ``1e−05``; ``NaN`` and ``∞`` for the non-finite."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        text = str(int(value))
    elif isinstance(value, numbers.Real):
        x = float(value)
        if math.isnan(x):
            return "NaN"
        if math.isinf(x):
            return "∞" if x > 0 else MINUS + "∞"
        text = str(int(x)) if x.is_integer() and abs(x) < 1e15 else f"{x:.6g}"
    else:
        return str(value)
    return text.replace("-", MINUS)


def quantity(value: Any, unit: str = "") -> str:
    """A number with its unit: ``170°``, ``1.5 s``, ``84°/s`` (degrees stick to the
    number); a list as ``[20, 100] N·m``."""
    if isinstance(value, list | tuple):
        text = "[" + ", ".join(number(v) for v in value) + "]"
    else:
        text = number(value)
    if not unit:
        return text
    return text + unit if unit.startswith("°") else f"{text} {unit}"


def field_unit(field: Field | None, path: str = "") -> str:
    """The unit of an input's values: its label's parenthesis (``Period (s)`` → ``s``,
    ``From (deg)`` → ``°``), else the unit in the setting's name (``_deg_s`` → ``°/s``);
    ``""`` for a pure number."""
    if field is not None:
        found = re.search(r"\(([^()]*)\)\s*$", field.label)
        if found and _is_unit(found.group(1)):
            return _UNITS.get(found.group(1), found.group(1))
        if field.path:
            return ""
    parts = [p for p in re.split(r"[.\[\]]", path) if p and not p.isdigit()]
    for part in reversed(parts[-2:]):
        for suffix, unit in _PATH_UNITS:
            if part.endswith(suffix):
                return unit
    return ""


def _is_unit(text: str) -> bool:
    return bool(re.fullmatch(r"[A-Za-z°·/²0-9]+", text)) and any(c.isalpha() for c in text)


def input_name(field: Field | None, path: str = "") -> str:
    """The input as the therapist sees it, without its unit: ``Elbow 'To'``, ``Height``,
    ``ε boundary layer``, ``α (elbow)`` for one joint's entry of a per-joint gain. Without
    an input, a plain name of the setting at ``path``."""
    item = re.search(r"\[(\d+)\]$", path)
    if field is None:
        return _setting_name(path)
    joint = field.key.split(".")[0]
    if joint in JOINT_TITLES:
        if field.kind is Kind.FLAG:
            return f"{JOINT_TITLES[joint]} motion"
        return f"{JOINT_TITLES[joint]} '{bare_label(field.label)}'"
    name = bare_label(field.label)
    if item and field.kind is Kind.PER_JOINT and path != field.path:
        k = int(item.group(1))
        if k < len(JOINT_NAMES):
            name += f" ({JOINT_NAMES[k]})"
    return name


def bare_label(label: str) -> str:
    """``K_p (shoulder; elbow) (N·m/rad)`` → ``K_p``; ``p (odd, > q)`` → ``p``."""
    bare = label
    while True:
        stripped = re.sub(r"\s*(\([^()]*\)|\[[^\[\]]*\])\s*$", "", bare)
        if stripped == bare or not stripped:
            return bare.strip()
        bare = stripped


def _setting_name(path: str) -> str:
    if path in SETTING_NAMES:
        return SETTING_NAMES[path]
    posture = re.fullmatch(r"protocol\.start_posture_deg\.(\w+)", path)
    if posture and posture.group(1) in JOINT_TITLES:
        return f"{JOINT_TITLES[posture.group(1)]} start posture"
    motion_range = re.fullmatch(r"protocol\.(\w+)\.range_deg", path)
    if motion_range and motion_range.group(1) in JOINT_TITLES:
        return f"{JOINT_TITLES[motion_range.group(1)]} range"
    motion = re.fullmatch(r"protocol\.(\w+)", path)
    if motion and motion.group(1) in JOINT_TITLES:
        return f"{JOINT_TITLES[motion.group(1)]} motion"
    parts = [p for p in re.split(r"[.\[\]]", path) if p and not p.isdigit()]
    if not parts:
        return "The file"
    name = parts[-1]
    for suffix, _ in _PATH_UNITS:
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
            break
    words = name.replace("_", " ").strip()
    joint = joint_label(".".join(parts[:-1]))
    if joint and words in JOINT_NAMES:
        words = f"{joint} {words}"
    return (words[:1].upper() + words[1:]) or "The file"


def find_field(path: str) -> Field | None:
    """The input a problem is about when the caller had none: the one with that path
    (the controller's dropdown, which ``field_for_problem`` skips), else the first
    controller's whose gains have it (the gains' labels are the same in every
    controller)."""
    for field in FIELDS.values():
        if field.path and field.path == path:
            return field
    for controller in CONTROLLER_NAMES:
        found = field_for_problem(path, controller)
        if found is not None:
            return found
    return None


def _text(value: str, limit: int = 40) -> str:
    shown = "".join(c if c.isprintable() else "�" for c in value)
    if len(shown) > limit:
        shown = shown[: limit - 1] + "…"
    return f"'{shown}'"


def is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _per_joint(value: Any, field: Field | None, path: str) -> bool:
    if not (isinstance(value, list | tuple) and len(value) == len(JOINT_NAMES)):
        return False
    if not all(is_real(v) for v in value):
        return False
    return (field.kind is Kind.PER_JOINT) if field is not None else path.startswith("safety.")


def shown_value(value: Any, unit: str, field: Field | None, path: str) -> str:
    """What follows "is": ``170°``, ``'abc'``, ``empty``, ``missing``, per-joint values
    as ``20 N·m (shoulder), 100 N·m (elbow)``."""
    if value is MISSING:
        return "missing"
    if isinstance(value, str):
        return "empty" if not value.strip() else _text(value)
    if value is None:
        return "empty"
    if isinstance(value, bool):
        return number(value)
    if _per_joint(value, field, path):
        return ", ".join(f"{quantity(v, unit)} ({j})"
                         for v, j in zip(value, JOINT_NAMES, strict=True))
    if isinstance(value, list | tuple):
        if all(is_real(v) for v in value):
            return quantity(value, unit)
        return _text(str(list(value)))
    if is_real(value):
        return quantity(value, unit)
    return _text(repr(value))


__all__ = [
    "MINUS",
    "SETTING_NAMES",
    "WHOLE_RANGES",
    "bare_label",
    "field_unit",
    "find_field",
    "input_name",
    "is_real",
    "joint_label",
    "number",
    "quantity",
    "shown_value",
]

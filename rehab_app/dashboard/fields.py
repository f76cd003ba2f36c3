"""The editable fields of the dashboard: what each GUI input edits in a session file.

Every input has a :class:`Field`: a unique ``key`` (the GUI handle and the form value are
stored under it), the ``label`` shown next to it (with units), the ``path`` of the value
in the session's JSON data (``protocol.elbow.period_s``), and its ``kind``. Errors from
validating the session name the same paths, which is how each error is shown next to its
input.

Angles are in degrees here, as in session files: this is the human edge. Number inputs
are text boxes (:mod:`rehab_app.dashboard.form` reads them): a decimal comma is a decimal
point, and several values are separated by ``;``.
"""

from __future__ import annotations

import dataclasses
import enum

from rehab_app.controllers import CONTROLLER_NAMES
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.human import CONDITION_KINDS
from rehab_app.subject import HEIGHT_RANGE_M, MASS_RANGE_KG, Subject


class Kind(enum.Enum):
    NUMBER = "number"
    INTEGER = "integer"
    PER_JOINT = "per_joint"  # "shoulder; elbow", or one value for both
    NUMBERS = "numbers"  # values separated by ";", or one number
    CHOICE = "choice"
    FLAG = "flag"


@dataclasses.dataclass(frozen=True)
class Field:
    """One GUI input and the session value it edits.

    Attributes:
        key: Unique name of the input (and of its form value).
        label: Text next to the input, with units.
        path: Where the value goes in the session's JSON data; ``""`` for inputs that
            only drive other inputs (the subject preset).
        kind: How the GUI value becomes JSON.
        choices: Allowed values of a ``CHOICE``.
        step: Increment of a number input (also fixes how many decimals can be typed).
        hint: Tooltip.
    """

    key: str
    label: str
    path: str
    kind: Kind
    choices: tuple[str, ...] = ()
    step: float | None = None
    hint: str | None = None

    def matches(self, problem_field: str) -> bool:
        """Whether an error about ``problem_field`` is about this input."""
        p = self.path
        return bool(p) and (
            problem_field == p or problem_field.startswith((p + ".", p + "["))
        )


JOINT_TITLES = {"shoulder": "Shoulder", "elbow": "Elbow"}

DEFAULT_MOTION: dict[str, dict[str, object]] = {
    # The paper's motions (section 4), offered when a joint is switched on.
    "shoulder": {"range_deg": [0.0, 60.0], "period_s": 10.0, "repetitions": 3,
                 "ramp_s": 2.0, "hold_s": 0.0},
    "elbow": {"range_deg": [5.0, 85.0], "period_s": 10.0, "repetitions": 3,
              "ramp_s": 2.0, "hold_s": 0.0},
}


def protocol_fields(joint: str) -> tuple[Field, ...]:
    """The motion of one joint: on/off, range, period, repetitions, ramp, hold."""
    base = f"protocol.{joint}"
    return (
        Field(f"{joint}.moves", "Moves", base, Kind.FLAG,
              hint=f"Untick to hold the {joint} at its start posture"),
        Field(f"{joint}.from_deg", "From (deg)", f"{base}.range_deg[0]", Kind.NUMBER, step=0.5,
              hint="Each cycle goes from this angle to the next and back"),
        Field(f"{joint}.to_deg", "To (deg)", f"{base}.range_deg[1]", Kind.NUMBER, step=0.5),
        Field(f"{joint}.period_s", "Period (s)", f"{base}.period_s", Kind.NUMBER, step=0.5,
              hint="Duration of one cycle, without holds"),
        Field(f"{joint}.repetitions", "Repetitions", f"{base}.repetitions", Kind.INTEGER,
              step=1),
        Field(f"{joint}.ramp_s", "Ramp (s)", f"{base}.ramp_s", Kind.NUMBER, step=0.1,
              hint="Smooth start and smooth end"),
        Field(f"{joint}.hold_s", "Hold (s)", f"{base}.hold_s", Kind.NUMBER, step=0.1,
              hint="Pause at each end of the range"),
    )


PROTOCOL_FIELDS: dict[str, tuple[Field, ...]] = {j: protocol_fields(j) for j in JOINT_NAMES}

SUBJECT_PRESETS: dict[str, Subject] = {
    "Paper subject (1.69 m, 73 kg, male)": Subject(),
    "Small woman (1.55 m, 50 kg)": Subject(height_m=1.55, mass_kg=50.0, sex="female"),
    "Average woman (1.64 m, 62 kg)": Subject(height_m=1.64, mass_kg=62.0, sex="female"),
    "Average man (1.76 m, 78 kg)": Subject(height_m=1.76, mass_kg=78.0, sex="male"),
    "Tall man (1.92 m, 95 kg)": Subject(height_m=1.92, mass_kg=95.0, sex="male"),
}
CUSTOM_SUBJECT = "Custom"

SUBJECT_FIELDS: tuple[Field, ...] = (
    Field("subject.preset", "Subject", "", Kind.CHOICE,
          choices=(*SUBJECT_PRESETS, CUSTOM_SUBJECT)),
    Field("subject.height_m", "Height (m)", "subject.height_m", Kind.NUMBER, step=0.01,
          hint=f"{HEIGHT_RANGE_M[0]:g}–{HEIGHT_RANGE_M[1]:g} m"),
    Field("subject.mass_kg", "Mass (kg)", "subject.mass_kg", Kind.NUMBER, step=0.5,
          hint=f"{MASS_RANGE_KG[0]:g}–{MASS_RANGE_KG[1]:g} kg"),
    Field("subject.sex", "Sex", "subject.sex", Kind.CHOICE, choices=("male", "female")),
    Field("subject.anthropometry", "Anthropometry", "subject.anthropometry", Kind.CHOICE,
          choices=("winter", "de_leva"),
          hint="Segment table: Winter (unisex) or de Leva (by sex)"),
)

CONDITION_FIELDS: tuple[Field, ...] = (
    Field("condition.kind", "Condition", "condition.kind", Kind.CHOICE,
          choices=CONDITION_KINDS),
    Field("condition.severity", "Severity", "condition.severity", Kind.NUMBER, step=0.1,
          hint="Scales the pathological part: 0 (none) to 3"),
)

CONTROLLER_FIELD = Field("controller.name", "Controller", "controller.name", Kind.CHOICE,
                         choices=CONTROLLER_NAMES)


def _gain(controller: str, name: str, label: str, kind: Kind, step: float | None = None,
          hint: str | None = None, choices: tuple[str, ...] = (),
          under: str = "gains") -> Field:
    path = f"controller.{under}.{name}" if under else f"controller.{name}"
    return Field(f"{controller}.{name}", label, path, kind, choices, step, hint)


def _surface_gains(c: str) -> tuple[Field, ...]:
    return (
        _gain(c, "p", "p (odd, > q)", Kind.INTEGER, 2,
              "Exponents q/p and q/(2p−q) of the sliding surface, eq. (10)"),
        _gain(c, "q", "q (odd, < p)", Kind.INTEGER, 2),
        _gain(c, "alpha", "α (shoulder; elbow)", Kind.PER_JOINT, 0.1,
              "Weight of ∫sig(ė)^(q/p) in s, eq. (10)"),
        _gain(c, "beta", "β (shoulder; elbow)", Kind.PER_JOINT, 0.1,
              "Weight of ∫sig(e)^(q/(2p−q)) in s, eq. (10)"),
        _gain(c, "epsilon", "ε boundary layer (rad/s)", Kind.NUMBER, 0.001,
              "Width of the boundary layer of the switching term s/(‖s‖ + ε)"),
    )


def _aitsmc_gains(c: str) -> tuple[Field, ...]:
    return (
        *_surface_gains(c),
        _gain(c, "gamma_M", "Γ_M (shoulder; elbow)", Kind.PER_JOINT, 0.1,
              "Adaptation rate of M̂, eq. (36)"),
        _gain(c, "gamma_C", "Γ_C (shoulder; elbow)", Kind.PER_JOINT, 0.1,
              "Adaptation rate of Ĉ, eq. (36)"),
        _gain(c, "gamma_H", "Γ_H (shoulder; elbow)", Kind.PER_JOINT, 0.1,
              "Adaptation rate of Ĥ, eq. (36)"),
        _gain(c, "gamma_theta", "Γ_θ (one value or six)", Kind.NUMBERS,
              hint="Diagonal of the 6×6 Γ_θ: one value for all, or six separated by ';'"),
        _gain(c, "adaptation", "Adaptation law", Kind.CHOICE,
              choices=("robust", "paper", "paper-literal"),
              hint="robust: sampling-limited ε, no θ̂ adaptation inside it, dead zone and "
              "projection; paper: eq. (36)"),
        _gain(c, "sampling_margin", "κ sampled loop gain (≤ 2)", Kind.NUMBER, 0.1,
              "Robust law: the layer keeps θ̂ᵀφ·dt/(ε·m_min) at most κ; higher is more "
              "precise, 2 is the sampled loop's limit"),
        _gain(c, "dead_zone", "Dead zone δ (rad/s)", Kind.NUMBER, 0.001,
              "Robust law: M̂, Ĉ, Ĥ do not adapt while ‖s‖ < δ"),
        _gain(c, "theta_max", "θ̂ bound", Kind.NUMBER, 1.0,
              "Robust law: upper bound of each θ̂ entry"),
        _gain(c, "estimate_max", "‖M̂‖, ‖Ĉ‖, ‖Ĥ‖ bound", Kind.NUMBER, 1.0,
              "Robust law: bound of the estimates' norms"),
    )


def _mismatch(c: str) -> Field:
    return _gain(c, "nominal_mismatch", "Nominal model mass error (0–0.9)", Kind.NUMBER, 0.05,
                 "Relative mass error of the model this controller is given", under="")


GAIN_FIELDS: dict[str, tuple[Field, ...]] = {
    "aitsmc": _aitsmc_gains("aitsmc"),
    "aitsmc-paper": _aitsmc_gains("aitsmc-paper"),
    "itsm": (
        *_surface_gains("itsm"),
        _gain("itsm", "theta", "θ (six values)", Kind.NUMBERS,
              hint="The known bound θ of eq. (19): six values separated by ';'"),
        _mismatch("itsm"),
    ),
    "pd-gravity": (
        _gain("pd-gravity", "kp_nm_per_rad", "K_p (shoulder; elbow) (N·m/rad)",
              Kind.PER_JOINT, 1.0),
        _gain("pd-gravity", "kd_nms_per_rad", "K_d (shoulder; elbow) (N·m·s/rad)",
              Kind.PER_JOINT, 0.1),
        _mismatch("pd-gravity"),
    ),
    "computed-torque": (
        _gain("computed-torque", "natural_frequency_rad_s", "ω_n (shoulder; elbow) (rad/s)",
              Kind.PER_JOINT, 0.5, "K_p = ω_n², K_d = 2ζω_n"),
        _gain("computed-torque", "damping_ratio", "ζ damping ratio", Kind.NUMBER, 0.05),
        _mismatch("computed-torque"),
    ),
    "smc": (
        _gain("smc", "lambda_per_s", "λ (shoulder; elbow) (1/s)", Kind.PER_JOINT, 0.5,
              "Slope of the surface σ = ė + λe"),
        _gain("smc", "switching_nm", "K (shoulder; elbow) (N·m)", Kind.PER_JOINT, 0.5,
              "Switching gain"),
        _gain("smc", "boundary_layer_rad_s", "φ boundary layer (rad/s)", Kind.NUMBER, 0.01),
        _mismatch("smc"),
    ),
}
"""Gains of each controller, with the paper's names (the defaults are the paper's)."""


def all_fields() -> tuple[Field, ...]:
    fields: list[Field] = [*SUBJECT_FIELDS, *CONDITION_FIELDS, CONTROLLER_FIELD]
    for joint in JOINT_NAMES:
        fields.extend(PROTOCOL_FIELDS[joint])
    for controller in CONTROLLER_NAMES:
        fields.extend(GAIN_FIELDS[controller])
    return tuple(fields)


FIELDS: dict[str, Field] = {f.key: f for f in all_fields()}


def field_for_problem(problem_field: str, controller: str) -> Field | None:
    """The input an error is about: the one with the longest matching path (gains of the
    selected ``controller`` only)."""
    best: Field | None = None
    for field in FIELDS.values():
        if field.path.startswith("controller.") and not field.key.startswith(controller + "."):
            continue
        if field.matches(problem_field) and (best is None or len(field.path) > len(best.path)):
            best = field
    return best


def describe(field: Field) -> str:
    """A label that says where the input is (``Elbow · Period (s)``)."""
    joint = field.key.split(".")[0]
    if joint in JOINT_TITLES:
        if field.kind is Kind.FLAG:
            return f"{JOINT_TITLES[joint]} motion"
        return f"{JOINT_TITLES[joint]} · {field.label}"
    return field.label

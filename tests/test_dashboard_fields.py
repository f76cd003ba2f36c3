"""The table of inputs: every input edits a real field of a session, labels are clear."""

from __future__ import annotations

from typing import Annotated, Literal

import pytest
from pydantic import BaseModel

from rehab_app.controllers import CONFIGS, CONTROLLER_NAMES, Gains, default_config, gain
from rehab_app.controllers.base import JointGain, PositiveGain
from rehab_app.controllers.itsm import Epsilon
from rehab_app.dashboard.fields import (
    CONDITION_FIELDS,
    FIELDS,
    GAIN_FIELDS,
    PROTOCOL_FIELDS,
    SUBJECT_FIELDS,
    SUBJECT_PRESETS,
    Field,
    Kind,
    describe,
    field_for_problem,
    gain_fields,
)
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.protocols import JointMotion, paper_reproduction
from rehab_app.subject import Subject


def test_keys_are_unique():
    keys = [f.key for group in (*PROTOCOL_FIELDS.values(), *GAIN_FIELDS.values())
            for f in group] + [f.key for f in (*SUBJECT_FIELDS, *CONDITION_FIELDS)]
    assert len(keys) == len(set(keys))
    assert len(FIELDS) == len(keys) + 1  # and the controller dropdown


@pytest.mark.parametrize("joint", JOINT_NAMES)
def test_protocol_inputs_edit_every_field_of_a_joint_motion(joint):
    paths = {f.path.removeprefix(f"protocol.{joint}.") for f in PROTOCOL_FIELDS[joint][1:]}
    assert paths == {"range_deg[0]", "range_deg[1]", "period_s", "repetitions", "ramp_s",
                     "hold_s"}
    assert {name for name in JointMotion.model_fields} == {"range_deg", "period_s",
                                                           "repetitions", "ramp_s", "hold_s"}


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
def test_gain_inputs_edit_every_gain_of_their_controller(controller):
    config = default_config(controller)
    gains_model = type(config.gains)
    edited = {f.path.removeprefix("controller.gains.") for f in GAIN_FIELDS[controller]
              if f.path.startswith("controller.gains.")}
    assert edited == set(gains_model.model_fields), "an unedited gain would be invisible"
    others = {f.path.removeprefix("controller.") for f in GAIN_FIELDS[controller]} - {
        f"gains.{name}" for name in edited}
    assert others == set(CONFIGS[controller].model_fields) - {"name", "gains"}


class _TrialGains(Gains):
    """A controller's gains as a new controller would declare them."""

    epsilon: Epsilon = 0.2
    k_new_nm: Annotated[JointGain, gain("K_new", unit="N·m", step=0.25,
                                        description="A gain added to the model")] = 1.0
    weights: Annotated[tuple[PositiveGain, ...], gain("w (several)")] = (1.0, 2.0)
    law: Annotated[Literal["fast", "slow"], gain("Law")] = "fast"
    undeclared: int = 3


class _TrialConfig(BaseModel):
    name: Literal["trial"] = "trial"
    gains: _TrialGains = _TrialGains()
    mismatch_extra: Annotated[float, gain("Extra", step=0.5, ge=0.0, le=1.0)] = 0.5


def test_a_gain_added_to_a_model_is_an_input_with_what_the_model_declares():
    fields = {f.key: f for f in gain_fields("trial", _TrialConfig)}
    assert list(fields) == ["trial.epsilon", "trial.k_new_nm", "trial.weights", "trial.law",
                            "trial.undeclared", "trial.mismatch_extra"]
    assert fields["trial.k_new_nm"] == Field(
        "trial.k_new_nm", "K_new (shoulder; elbow) (N·m)", "controller.gains.k_new_nm",
        Kind.PER_JOINT, step=0.25, hint="A gain added to the model")
    assert fields["trial.epsilon"] == Field(
        "trial.epsilon", "ε boundary layer (rad/s)", "controller.gains.epsilon", Kind.NUMBER,
        step=0.001, hint=FIELDS["itsm.epsilon"].hint)
    assert fields["trial.weights"].kind is Kind.NUMBERS
    assert (fields["trial.law"].kind, fields["trial.law"].choices) == (Kind.CHOICE,
                                                                       ("fast", "slow"))
    assert (fields["trial.undeclared"].label, fields["trial.undeclared"].kind) == (
        "undeclared", Kind.INTEGER)  # no title: its name; still an input
    assert fields["trial.mismatch_extra"].path == "controller.mismatch_extra"


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
def test_every_gain_input_says_what_its_model_field_declares(controller):
    gains = CONFIGS[controller].model_fields["gains"].annotation
    for name, info in gains.model_fields.items():
        field = FIELDS[f"{controller}.{name}"]
        assert info.title and field.label.startswith(info.title), name
        assert field.hint == info.description


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
def test_labels_are_unique_within_a_controller_and_a_joint(controller):
    labels = [f.label for f in GAIN_FIELDS[controller]]
    assert len(labels) == len(set(labels))
    for joint in JOINT_NAMES:
        labels = [f.label for f in PROTOCOL_FIELDS[joint]]
        assert len(labels) == len(set(labels))


def test_number_labels_carry_units_where_the_quantity_has_one():
    for field in (*PROTOCOL_FIELDS["elbow"][1:], *SUBJECT_FIELDS[1:3]):
        if field.key.endswith("repetitions"):
            continue
        assert field.label.endswith(("(deg)", "(s)", "(m)", "(kg)")), field.label


def test_subject_presets_are_valid_subjects_within_the_tables_ranges():
    for subject in SUBJECT_PRESETS.values():
        assert Subject.model_validate(subject.model_dump()) == subject
    assert Subject() in SUBJECT_PRESETS.values(), "the paper's subject is a preset"


def test_choices_are_the_engines_names():
    assert FIELDS["controller.name"].choices == CONTROLLER_NAMES
    assert set(FIELDS["condition.kind"].choices) == {"relaxed", "spastic", "rigid", "resisting"}
    assert FIELDS["aitsmc.adaptation"].kind is Kind.CHOICE


def test_subject_and_condition_paths_exist_in_a_session_file():
    data = paper_reproduction().model_dump(mode="json")
    for field in SUBJECT_FIELDS[1:]:
        section, name = field.path.split(".")
        assert name in data[section]


@pytest.mark.parametrize(("problem", "controller", "label"), [
    ("protocol.elbow.period_s", "aitsmc", "Elbow · Period (s)"),
    ("protocol.shoulder.range_deg[1]", "aitsmc", "Shoulder · To (deg)"),
    ("protocol.elbow", "aitsmc", "Elbow motion"),
    ("controller.gains.alpha[0]", "aitsmc", "α (shoulder; elbow)"),
    ("controller.gains.p", "itsm", "p (odd, > q)"),
    ("controller.gains.kp_nm_per_rad", "pd-gravity", "K_p (shoulder; elbow) (N·m/rad)"),
    ("controller.nominal_mismatch", "smc", "Nominal model mass error (0–0.9)"),
    ("subject.height_m", "aitsmc", "Height (m)"),
    ("condition.severity", "aitsmc", "Severity"),
])
def test_an_error_is_shown_at_its_input(problem, controller, label):
    field = field_for_problem(problem, controller)
    assert field is not None and describe(field) == label
    if field.path.startswith("controller."):
        assert field.key.startswith(controller + ".")


def test_an_error_about_nothing_editable_has_no_input():
    assert field_for_problem("safety.lag_fault_s", "aitsmc") is None
    assert field_for_problem("controller.gains", "aitsmc") is None

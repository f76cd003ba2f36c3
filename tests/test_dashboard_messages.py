"""The dashboard's plain words: sentences made from the problems the real validators give
for bad inputs, and headlines made from the reasons real sessions end with."""

from __future__ import annotations

import copy
import errno
import math
import re

import numpy as np
import pytest

from rehab_app.controllers import CONTROLLER_NAMES
from rehab_app.dashboard.desk import DEMO
from rehab_app.dashboard.endings import clinical_reason
from rehab_app.dashboard.library import BUILTIN_SESSION
from rehab_app.dashboard.fields import FIELDS, JOINT_TITLES, Kind, field_for_problem
from rehab_app.dashboard import messages
from rehab_app.dashboard.messages import plain_problem, technical_problem
from rehab_app.dashboard.server import SHUTDOWN_REASON
from rehab_app.dashboard.state import ESTOP_REASON, STOP_REASON, DashboardState
from rehab_app.dashboard.wording import input_name, joint_label, number, quantity
from rehab_app.device import current
from rehab_app.engine.kernels import safety as codes
from rehab_app.engine.process import PARENT_GONE_REASON
from rehab_app.engine.runner import SessionRunner, Status, record_incomplete
from rehab_app.errors import MISSING, WHOLE, Cause, InvalidInputError, Problem
from rehab_app.protocols import paper_reproduction
from rehab_app.safety import SafetyConfig, fault_message
from rehab_app.session_files import session_from_data, session_to_json_data
from tests.conftest import short_session

TECHNICAL = re.compile(
    r"\b(protocol|controller|subject|condition|safety|plant)\.|range_deg|_deg\b|_s\b|\[\d\]"
    r"|input should|Input should|\d\.0\b"
)
"""What a therapist's sentence never shows: a field path, a JSON key, pydantic's wording,
a number written as ``170.0``."""


@pytest.fixture
def form(tmp_path):
    state = DashboardState(tmp_path / "sessions", tmp_path / "runs", patient=DEMO)
    yield state
    state.close("test over", 0.0)


def sentences(state: DashboardState, edits: dict[str, object]) -> list[tuple[Problem, str]]:
    """Every problem of the form after ``edits``, with its plain sentence."""
    for key, value in edits.items():
        state.set_value(key, value)
    controller = state.value("controller.name")
    return [(p, plain_problem(p, field_for_problem(p.field, controller)))
            for p in state.validate().problems]


def about(state: DashboardState, key: str, value: object, **more: object) -> str:
    """The one sentence about input ``key`` once it is set to ``value``."""
    if key.split(".")[0] in CONTROLLER_NAMES:
        more.setdefault("controller.name", key.split(".")[0])
    found = [s for p, s in sentences(state, {**more, key: value})
             if field_for_problem(p.field, key.split(".")[0]) is FIELDS[key]
             and not _union_echo(p, state.validate().problems)]
    assert len(found) == 1, found
    return found[0]


def _union_echo(problem: Problem, problems) -> bool:
    """pydantic's "not a number" for a per-joint list beside the error of its item."""
    return any(other.field.startswith(problem.field + "[") for other in problems)


def file_problems(**changes: object) -> list[tuple[Problem, str]]:
    """The problems of the paper's session file with ``changes`` (``a.b.c`` paths)."""
    data = session_to_json_data(paper_reproduction())
    for path, value in changes.items():
        node = data
        *parents, last = path.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        if value is MISSING:
            node.pop(last)
        else:
            node[last] = copy.deepcopy(value)
    with pytest.raises(InvalidInputError) as refused:
        session_from_data(data)
    controller = data["controller"]["name"]
    return [(p, plain_problem(p, field_for_problem(p.field, controller)))
            for p in refused.value.problems]


def one_file_problem(**changes: object) -> str:
    (found,) = file_problems(**changes)
    return found[1]


# -- the product owner's examples ------------------------------------------------------------


def test_a_range_beyond_the_joint_limits_says_where_the_joint_moves(form):
    assert about(form, "elbow.to_deg", 170) == (
        "Elbow 'To' is 170°; this elbow moves between −5° and 145°")


def test_a_period_too_short_for_the_range_says_how_fast_the_joint_would_move(tmp_path):
    slow = paper_reproduction().model_copy(
        update={"safety": SafetyConfig(max_reference_speed_deg_s=60.0)})
    state = DashboardState(tmp_path, tmp_path / "runs", session=slow, patient=DEMO)
    try:
        sentence = about(state, "elbow.period_s", 1.5,
                         **{"elbow.from_deg": 10, "elbow.to_deg": 49.5})
    finally:
        state.close("test over", 0.0)
    assert sentence == (
        "Elbow 'Period' is 1.5 s; at this range the elbow would move at 84°/s, faster than "
        "the 60°/s allowed: use a longer period, a smaller range or a longer ramp")


def test_too_few_repetitions_say_how_many_at_least(form):
    assert about(form, "shoulder.repetitions", 0) == "Shoulder 'Repetitions' is 0; at least 1"


def test_a_height_outside_the_anthropometric_range_gives_the_whole_range(form):
    assert about(form, "subject.height_m", 2.5) == "Height is 2.5 m; between 1.4 m and 2.1 m"
    assert about(form, "subject.height_m", 1.2) == "Height is 1.2 m; between 1.4 m and 2.1 m"


def test_text_that_is_not_a_number_is_quoted(form):
    assert about(form, "subject.mass_kg", "abc") == "Mass is 'abc': not a number"


# -- every input -------------------------------------------------------------------------------


PROTOCOL_CASES = [
    ("from_deg", -100, "'From' is −100°", "moves between"),
    ("from_deg", 1000, "'From' is 1000°", "moves between"),
    ("to_deg", -100, "'To' is −100°", "moves between"),
    ("to_deg", 1000.5, "'To' is 1000.5°", "moves between"),
    ("period_s", 0.5, "'Period' is 0.5 s", "; at least 1 s"),
    ("period_s", 1000, "'Period' is 1000 s", "; at most 600 s"),
    ("repetitions", 0, "'Repetitions' is 0", "; at least 1"),
    ("repetitions", 2.5, "'Repetitions' is 2.5", ": a whole number is needed"),
    ("repetitions", 5000, "'Repetitions' is 5000", "; at most 1000"),
    ("ramp_s", 0.1, "'Ramp' is 0.1 s", "; at least 0.2 s"),
    ("ramp_s", 100, "'Ramp' is 100 s", "; at most 60 s"),
    ("hold_s", -1, "'Hold' is −1 s", "; at least 0 s"),
    ("hold_s", 100, "'Hold' is 100 s", "; at most 60 s"),
]


@pytest.mark.parametrize("joint", ["shoulder", "elbow"])
@pytest.mark.parametrize(("name", "value", "said", "allowed"), PROTOCOL_CASES)
def test_every_protocol_input_is_named_as_on_screen_with_value_unit_and_rule(
        form, joint, name, value, said, allowed):
    sentence = about(form, f"{joint}.{name}", value)
    assert sentence.startswith(f"{JOINT_TITLES[joint]} {said}")
    assert allowed in sentence
    assert not TECHNICAL.search(sentence), sentence


def test_joint_limits_are_the_joints_own(form):
    assert about(form, "shoulder.from_deg", -100).endswith(
        "this shoulder moves between −30° and 150°")


@pytest.mark.parametrize(("key", "value", "expected"), [
    ("subject.mass_kg", 20, "Mass is 20 kg; between 35 kg and 150 kg"),
    ("subject.mass_kg", 200.5, "Mass is 200.5 kg; between 35 kg and 150 kg"),
    ("subject.height_m", "", "Height is empty: type a number"),
    ("subject.sex", "other", "Sex is 'other': choose female or male"),
    ("subject.anthropometry", "", "Anthropometry is empty: choose winter or de_leva"),
])
def test_subject_inputs(form, key, value, expected):
    assert about(form, key, value) == expected


def test_the_severity_scale_is_given_whole(form):
    assert about(form, "condition.severity", 4, **{"condition.kind": "spastic"}) == (
        "Severity is 4; between 0 and 3")


GAIN_CASES = [
    ("aitsmc.epsilon", 0, "ε boundary layer is 0 rad/s; more than 0 rad/s"),
    ("aitsmc.p", 8, "p is 8; an odd whole number (1, 3, 5…)"),
    ("aitsmc-paper.alpha", -1, "α is −1; more than 0"),
    ("aitsmc-paper.adaptation", "robust", "Adaptation law is 'robust': choose paper or "
     "paper-literal"),
    ("itsm.theta", "1; 2", "θ has 2 values; six are needed"),
    ("itsm.nominal_mismatch", 1.5, "Nominal model mass error is 1.5; between 0 and 0.9"),
    ("pd-gravity.kp_nm_per_rad", "0; 50", "K_p (shoulder) is 0 N·m/rad; more than 0 N·m/rad"),
    ("computed-torque.damping_ratio", 0, "ζ damping ratio is 0; more than 0"),
    ("smc.boundary_layer_rad_s", -0.5, "φ boundary layer is −0.5 rad/s; more than 0 rad/s"),
]


@pytest.mark.parametrize(("key", "value", "expected"), GAIN_CASES)
def test_a_gain_of_each_controller(form, key, value, expected):
    assert about(form, key, value) == expected


def test_every_controller_has_a_gain_case():
    assert {key.split(".")[0] for key, _, _ in GAIN_CASES} == set(CONTROLLER_NAMES)


def test_p_not_greater_than_q_names_both_and_the_papers_erratum(form):
    ((problem, sentence),) = sentences(form, {"aitsmc.q": 9})
    assert problem.value is WHOLE
    assert sentence == ("p is 9 and q is 9; p must be greater than q (the paper's 'p = 7, "
                        "q = 9' is a known erratum: use p = 9, q = 7)")


@pytest.mark.parametrize("key", [k for k, f in FIELDS.items()
                                 if f.kind in (Kind.NUMBER, Kind.INTEGER, Kind.PER_JOINT,
                                               Kind.NUMBERS)])
@pytest.mark.parametrize("typed", [-1e6, 0, 1e6, "abc", ""])
def test_no_sentence_shows_a_path_or_pydantics_words_and_each_names_its_input(
        form, key, typed):
    field = FIELDS[key]
    edits: dict[str, object] = {key: typed}
    owner = key.split(".")[0]
    if owner in CONTROLLER_NAMES:
        edits = {"controller.name": owner, **edits}
    if owner == "condition":
        edits = {"condition.kind": "spastic", **edits}
    found = sentences(form, edits)
    assert found or typed in (0, 1e6), "every input refuses −1000000, text and nothing"
    label = field.label  # without its unit and its "(shoulder; elbow)"
    while (bare := re.sub(r"\s*(\([^()]*\)|\[[^\]]*\])\s*$", "", label)) not in (label, ""):
        label = bare
    checked = 0
    for problem, sentence in found:
        assert not TECHNICAL.search(sentence), (str(problem), sentence)
        if field_for_problem(problem.field, owner) is not field or problem.value is WHOLE:
            continue
        assert label in sentence, (label, sentence)
        if owner in JOINT_TITLES:
            assert sentence.startswith(JOINT_TITLES[owner])
        shown = {-1e6: "−1000000", 0: "0", 1e6: "1000000", "abc": "'abc'", "": "empty"}[typed]
        assert shown in sentence, (shown, sentence)
        checked += 1
    assert checked or typed in (0, 1e6), "a problem about the input itself was worded"


# -- problems of whole motions, files and the device -------------------------------------------


def test_a_range_under_one_degree_names_both_ends(form):
    ((_, sentence),) = sentences(form, {"elbow.from_deg": 20, "elbow.to_deg": 20.5})
    assert sentence == ("Elbow 'From' is 20° and 'To' is 20.5°; they must be at least 1° "
                        "apart (untick 'Moves' to hold the elbow still)")


def test_a_ramp_longer_than_the_motion_says_what_it_must_fit_in(form):
    found = sentences(form, {"elbow.period_s": 4, "elbow.repetitions": 1, "elbow.ramp_s": 30})
    assert [s for _, s in found] == [
        "Elbow 'Ramp' is 30 s; the smooth start and end (twice the ramp) must fit in the 4 s "
        "of movement (repetitions × cycle)"]


def test_no_moving_joint_says_what_to_tick(form):
    found = sentences(form, {"shoulder.moves": False, "elbow.moves": False})
    assert [s for _, s in found] == ["No joint moves: tick 'Moves' for the shoulder, the "
                                     "elbow or both"]


def test_a_peak_acceleration_over_the_limit(form):
    sentence = about(form, "elbow.period_s", 2,
                     **{"elbow.from_deg": 0, "elbow.to_deg": 40, "elbow.ramp_s": 0.2})
    limit = current().safety.max_reference_accel_deg_s2
    assert re.fullmatch(
        r"Elbow 'Period' is 2 s; at this range the elbow would accelerate at \d+°/s², more "
        rf"than the {limit:g}°/s² allowed: use a longer period or ramp", sentence), sentence


def test_a_start_posture_beyond_the_joint_limits():
    assert one_file_problem(**{"protocol.start_posture_deg.elbow": 170.0}) == (
        "Elbow start posture is 170°; this elbow moves between −5° and 145°")


def test_a_session_loosening_the_devices_limits_is_told_it_may_only_tighten():
    device = current().safety
    assert one_file_problem(**{"safety.velocity_limit_deg_s": 360.0}) == (
        f"Speed limit is 360°/s; this device allows at most {device.velocity_limit_deg_s:g}°/s:"
        " a session may only tighten the device's limits (change them in the device profile)")
    shoulder, elbow = device.torque_limit_nm
    assert one_file_problem(**{"safety.torque_limit_nm": [20.0, 100.0]}) == (
        f"Torque limit is 20 N·m (shoulder), 100 N·m (elbow); this device allows at most "
        f"{shoulder:g} N·m (shoulder), {elbow:g} N·m (elbow): a session may only tighten the "
        "device's limits (change them in the device profile)")
    assert one_file_problem(**{"safety.safe_stop.hold_s": 0.2}).startswith(
        f"Safe-stop hold time is 0.2 s; this device allows at least "
        f"{device.safe_stop.hold_s:g} s:")


@pytest.mark.parametrize(("changes", "expected"), [
    ({"protocol.elbow.period_s": MISSING}, "Elbow 'Period' is missing: it is required"),
    ({"protocol.elbow.repetitions": "10"},
     "Elbow 'Repetitions' is '10': a number is needed, not text (write it without quotes)"),
    ({"protocol.elbow.period_s": True}, "Elbow 'Period' is true: not a number"),
    ({"protocol.elbow.range_deg": [0, 1, 2]}, "Elbow range has 3 values; at most 2"),
    ({"subject.mass_kg": math.inf}, "Mass is ∞ kg: a finite number is needed"),
    ({"controller.name": "pid"},
     "Controller is 'pid': choose aitsmc, aitsmc-paper, itsm, pd-gravity, computed-torque "
     "or smc"),
    ({"condition": {"kind": "resisting", "duration_s": [5, 1]}},
     "Length of the resistance bursts is [5, 1] s; the smaller value comes first"),
    ({"description": "x" * 3000}, "Description is too long: at most 2000 characters"),
    ({"format_version": 9},
     "Format version is 9, which is newer than this software reads (1): upgrade rehab_app"),
])
def test_problems_only_a_file_can_have(changes, expected):
    assert one_file_problem(**changes) == expected


def test_an_unknown_setting_in_a_file_is_named_by_its_path():
    assert one_file_problem(**{"protocol.elbow.speed": 3}) == (
        "'protocol.elbow.speed' is not a setting this software knows (remove it from the file)")


# -- worded from the kind and the context, never from the validators' English ------------------


def reworded(problem: Problem) -> Problem:
    """``problem`` as another pydantic (or a rewritten validator) might word it: the same
    kinds and contexts, other sentences."""
    other = problem.at(problem.field)
    other.causes = [Cause(c.kind, c.ctx, f"worded otherwise ({i})")
                    for i, c in enumerate(problem.causes)]
    return other


FORM_CASES = [
    *(({"controller.name": key.split(".")[0], key: value}) for key, value, _ in GAIN_CASES),
    *(({f"elbow.{name}": value}) for name, value, _, _ in PROTOCOL_CASES),
    {"aitsmc.q": 9}, {"elbow.from_deg": 20, "elbow.to_deg": 20.5},
    {"elbow.period_s": 4, "elbow.repetitions": 1, "elbow.ramp_s": 30},
    {"shoulder.moves": False, "elbow.moves": False}, {"elbow.to_deg": 170},
    {"elbow.period_s": 2, "elbow.from_deg": 0, "elbow.to_deg": 40, "elbow.ramp_s": 0.2},
    {"subject.mass_kg": "abc"}, {"subject.mass_kg": ""}, {"subject.mass_kg": "1,5.0"},
    {"subject.mass_kg": "1e999"}, {"subject.mass_kg": "1e-400"},
    *({"controller.name": "itsm", "itsm.theta": text} for text in ("1, 2", ";", "1; x")),
    {"controller.name": "aitsmc", "aitsmc.gamma_theta": "1; 2"},
    {"controller.name": "pd-gravity", "pd-gravity.kp_nm_per_rad": "1; 2; 3"},
]
FILE_CASES = [
    {"protocol.elbow.period_s": MISSING}, {"protocol.elbow.repetitions": "10"},
    {"protocol.elbow.period_s": True}, {"protocol.elbow.range_deg": [0, 1, 2]},
    {"subject.mass_kg": math.inf}, {"controller.name": "pid"},
    {"condition": {"kind": "resisting", "duration_s": [5, 1]}}, {"description": "x" * 3000},
    {"protocol.elbow.speed": 3}, {"safety.velocity_limit_deg_s": 360.0},
    {"protocol.start_posture_deg.elbow": 170.0}, {"protocol.elbow.repetitions": 2.5},
    {"condition": {"duration_s": [1, 2]}},
]
UNREACHED = {"float_parsing", "int_parsing", "int_from_float", "iterable_type", "sequence_type",
             "list_type", "less_than", "too_short", "not_whole", "peak_speed", "unknown_name"}
"""Kinds worded for completeness that none of these inputs gets (``peak_speed`` has a
test of its own): a new kind must be reached here or listed."""


def test_sentences_come_from_the_kind_and_context_not_from_the_validators_wording(form):
    """Every refusal these inputs get is worded the same when its sentences say
    something else: an upgrade of pydantic that rewords its errors changes nothing."""
    worded: set[str] = set()
    for edits in FORM_CASES:
        for problem, sentence in sentences(form, edits):
            field = field_for_problem(problem.field, form.value("controller.name"))
            assert plain_problem(reworded(problem), field) == sentence, (edits, sentence)
            worded |= {c.kind for c in problem.causes} & set(messages._SENTENCES)
        form.load(paper_reproduction(), BUILTIN_SESSION)
    for changes in FILE_CASES:
        for problem, sentence in file_problems(**changes):
            field = field_for_problem(problem.field, "aitsmc")
            assert plain_problem(reworded(problem), field) == sentence, (changes, sentence)
            worded |= {c.kind for c in problem.causes} & set(messages._SENTENCES)
    unchecked = set(messages._SENTENCES) - worded
    assert unchecked <= UNREACHED, sorted(unchecked - UNREACHED)


# -- whatever the problem ----------------------------------------------------------------------


def test_a_message_no_pattern_knows_keeps_its_words_after_the_input():
    field = FIELDS["elbow.period_s"]
    assert plain_problem(Problem("protocol.elbow.period_s", 7.0, "must be a prime"), field) == (
        "Elbow 'Period' is 7 s: must be a prime")
    assert plain_problem(Problem("plant.motor_gain", 2, "input should be odd"), None) == (
        "Motor gain is 2: must be odd")
    assert plain_problem(Problem("plant", WHOLE, "needs a motor"), None) == "Plant: needs a motor"


ODD_VALUES = [MISSING, WHOLE, None, "", "x" * 500, [], [1, "a"], {"a": 1}, object(), math.nan,
              -math.inf, 10**30, True, np.float64(2.5), (1.0, 2.0, 3.0)]
ODD_PATHS = ["protocol.elbow.range_deg[1]", "subject.height_m", "", "controller.gains.alpha[7]",
             "a..b[", "protocol.knee.x_deg"]


ODD_CONTEXTS = [{}, {"joint": None, "low_deg": "a", "high_deg": [1]}, {"ge": math.nan},
                {"peak": "x", "limit": None, "unit": 3}, {"expected": 5}, {"n": "many"}]


@pytest.mark.parametrize("kind", [*sorted(messages._SENTENCES), "", "unheard_of"])
def test_plain_problem_never_raises(kind):
    """Whatever the kind, its context (missing or odd entries too), the value, the path
    and the input: a sentence, never an exception."""
    for path in ODD_PATHS:
        for value in ODD_VALUES:
            for field in (None, field_for_problem(path, "aitsmc"), FIELDS["aitsmc.alpha"]):
                for ctx in ODD_CONTEXTS:
                    problem = Problem(path, value, "???", kind, ctx)
                    sentence = plain_problem(problem, field)
                    assert isinstance(sentence, str) and sentence, (path, value, field)


def test_odd_values_are_shown_quoted_and_short():
    field = FIELDS["subject.mass_kg"]
    long = plain_problem(Problem("subject.mass_kg", "x" * 500, "input should be a valid number",
                                 "float_type"), field)
    assert long == f"Mass is '{'x' * 39}…': not a number"
    odd = plain_problem(Problem("subject.mass_kg", object(), "input should be a valid number",
                                "float_type"), field)
    assert odd.startswith("Mass is '<object object at ")


def test_a_wording_that_fails_falls_back_to_the_generic_sentence(monkeypatch):
    def broken(context, ctx):
        raise KeyError("a sentence with a bug")

    monkeypatch.setitem(messages._SENTENCES, "joint_limits", broken)
    problem = Problem("protocol.elbow.range_deg[1]", 170.0,
                      "must be within the elbow joint limits [-5, 145] deg", "joint_limits",
                      {"joint": "elbow", "low_deg": -5.0, "high_deg": 145.0})
    assert plain_problem(problem, FIELDS["elbow.to_deg"]) == (
        "Elbow 'To' is 170°: must be within the elbow joint limits [-5, 145] deg")


def test_the_technical_line_is_the_problems_own():
    problem = Problem("protocol.elbow.range_deg[1]", 170.0,
                      "must be within the elbow joint limits [-5, 145] deg")
    assert technical_problem(problem) == (
        "protocol.elbow.range_deg[1] = 170.0: must be within the elbow joint limits "
        "[-5, 145] deg")


def test_numbers_and_names():
    assert [number(v) for v in (170.0, -5, 0.25, 1e-5, math.nan, math.inf, np.int64(3))] == [
        "170", "−5", "0.25", "1e−05", "NaN", "∞", "3"]
    assert quantity(170.0, "°") == "170°" and quantity(1.5, "s") == "1.5 s"
    assert quantity([20.0, 100.0], "N·m") == "[20, 100] N·m"
    assert joint_label("elbow") == "Elbow"
    assert joint_label("protocol.shoulder.period_s") == "Shoulder"
    assert joint_label("subject.mass_kg") == ""
    assert input_name(FIELDS["elbow.to_deg"]) == "Elbow 'To'"
    assert input_name(FIELDS["elbow.moves"]) == "Elbow motion"
    assert input_name(FIELDS["subject.height_m"]) == "Height"
    assert input_name(FIELDS["pd-gravity.kp_nm_per_rad"]) == "K_p"
    assert input_name(FIELDS["smc.lambda_per_s"], "controller.gains.lambda_per_s[1]") == (
        "λ (elbow)")
    assert input_name(None, "safety.velocity_limit_deg_s") == "Speed limit"


# -- how sessions end --------------------------------------------------------------------------


def _fault(code: int, joint: int = -1, value: float = 0.0, limit: float = 0.0,
           count: int = 0) -> str:
    record = np.zeros((), dtype=codes.FAULT)
    record["code"], record["joint"] = code, joint
    record["value"], record["limit"], record["count"] = value, limit, count
    return fault_message(record, current().safety, 0.001)


FAULTS = [
    (codes.TRACKING_ERROR, 1, 0.2, 0.17, 250,
     "The arm did not follow the planned movement (elbow), so it was stopped safely."),
    (codes.TRACKING_ERROR, 0, 0.2, 0.17, 250,
     "The arm did not follow the planned movement (shoulder), so it was stopped safely."),
    (codes.RANGE_OF_MOTION, 1, math.radians(61), math.radians(60), 0,
     "The elbow reached the edge of its allowed range of motion, so it was stopped safely."),
    (codes.RANGE_OF_MOTION, 0, math.radians(-11), math.radians(-10), 0,
     "The shoulder reached the edge of its allowed range of motion, so it was stopped "
     "safely."),
    (codes.SPEED, 1, 2.5, 2.09, 0, "The elbow moved faster than allowed, so it was stopped "
     "safely."),
    (codes.ACCELERATION, 1, 1000.0, 872.0, 0,
     "The measured acceleration of the elbow was implausible (a sensor fault?), so the arm "
     "was stopped safely."),
    (codes.SATURATION, 0, 40.0, 40.0, 500,
     "The robot needed more force than allowed at the shoulder, so it was stopped safely."),
    (codes.CHATTERING, 1, 0.0, 1.0, 40,
     "The controller was unsteady at the elbow (its torque buzzed), so the arm was "
     "stopped safely."),
    (codes.CHATTERING_RMS, 1, 0.8, 0.75, 0,
     "The controller was unsteady at the elbow (its torque buzzed), so the arm was "
     "stopped safely."),
    (codes.NOT_AT_REST, 1, 0.5, 0.035, 0,
     "The arm could not be brought to rest: check the patient and the device."),
    (codes.SIMULATION_UNSTABLE, 1, 5000.0, 1000.0, 0,
     "The simulation of the elbow became unstable, so it was stopped safely: the patient's "
     "or the plant's settings are beyond what it can compute."),
    (codes.REST_NOT_CONFIRMED, 1, 1.4, 0.035, 0,
     "The arm was still moving while its sensors read it at rest (a sensor fault?): check "
     "the patient and the device."),
    (codes.NONFINITE_STATE, -1, 0.0, 0.0, 0,
     "The joint readings became invalid, so the arm was stopped at once."),
    (codes.NONFINITE_TORQUE, -1, 0.0, 0.0, 0,
     "The controller became unstable, so the arm was stopped safely."),
    (codes.NONFINITE_ESTIMATES, -1, 0.0, 0.0, 0,
     "The controller became unstable, so the arm was stopped safely."),
    (codes.ESTIMATE_BOUND, -1, 2000.0, 1000.0, 0,
     "The controller became unstable, so the arm was stopped safely."),
]


@pytest.mark.parametrize(("code", "joint", "value", "limit", "count", "headline"), FAULTS)
def test_every_supervisor_fault_has_a_clinical_headline(code, joint, value, limit, count,
                                                        headline):
    reason = _fault(code, joint, value, limit, count)
    assert clinical_reason(reason, "fault") == (headline, reason)


def test_every_fault_code_is_covered():
    named = {c for c in range(codes.CHATTERING_RMS + 1)
             if c not in (codes.NO_FAULT, codes.STOP_REQUESTED, codes.EMERGENCY_STOP_REQUESTED,
                          codes.EXTERNAL_FAULT, codes.DURATION_REACHED,
                          codes.PROTOCOL_ENDED_MOVING)}
    assert {case[0] for case in FAULTS} == named


def test_a_real_speed_fault():
    session = short_session(duration_s=4.0).with_changes(
        safety=SafetyConfig(velocity_limit_deg_s=15.0))
    result = SessionRunner(session, runs_dir=None).run()
    assert result.status == Status.FAULT
    joint = next(j for j in ("shoulder", "elbow") if result.reason.startswith(j))
    assert clinical_reason(result.reason, result.status.value) == (
        f"The {joint} moved faster than allowed, so it was stopped safely.", result.reason)


def test_a_real_tracking_error_fault(rig):
    rig(saturation_fault_s=10.0)
    session = short_session(duration_s=6.0).with_changes(
        safety=SafetyConfig(torque_limit_nm=(40.0, 1.5)))
    result = SessionRunner(session, runs_dir=None).run()
    assert result.status == Status.FAULT
    assert clinical_reason(result.reason, "fault")[0] == (
        "The arm did not follow the planned movement (elbow), so it was stopped safely.")


def test_a_real_emergency_stop_from_the_dashboard():
    runner = SessionRunner(short_session(duration_s=3.0), runs_dir=None)
    runner.call_at(1000, lambda: runner.emergency_stop(f"{ESTOP_REASON} (screen 1)"))
    result = runner.run()
    assert result.status == Status.STOPPED
    assert clinical_reason(result.reason, result.status.value) == (
        "Emergency stop: the arm was stopped at once and is held.",
        "emergency stop pressed on the dashboard (screen 1)")


def test_a_real_software_error_in_the_loop():
    runner = SessionRunner(short_session(duration_s=3.0), runs_dir=None)
    runner.call_at(500, lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        runner.run()
    reason = runner.reason()
    assert reason.startswith("internal error")
    assert clinical_reason(reason, "fault") == (
        "The session stopped safely because of a software error; please report it.", reason)


DISK_FULL = record_incomplete(OSError(errno.ENOSPC, "No space left on device"))


@pytest.mark.parametrize(("reason", "status", "headline"), [
    (DISK_FULL, "fault",
     "The session stopped safely because its record could not be written (disk full)."),
    (record_incomplete(OSError(errno.EACCES, "Permission denied")), "fault",
     "The session stopped safely because its record could not be written."),
    (f"{STOP_REASON}; {DISK_FULL}", "stopped",
     "Stopped from the dashboard: the arm was brought to rest and held. Also, its record is "
     "incomplete (disk full)."),
    (f"completed; {DISK_FULL}", "completed",
     "Session completed, but its record is incomplete (disk full)."),
    (f"{_fault(codes.NOT_AT_REST, 0, 0.5, 0.035)} (safe stop after: {STOP_REASON})", "fault",
     "The arm could not be brought to rest: check the patient and the device."),
    (f"{_fault(codes.SIMULATION_UNSTABLE, 0, 5000.0, 1000.0)} (safe stop after: no operator "
     "screen connected for 5 s)", "fault",
     "The simulation of the shoulder became unstable, so it was stopped safely: the patient's "
     "or the plant's settings are beyond what it can compute."),
    ("no operator screen connected for 5 s", "stopped",
     "The operator screen was lost, so the arm was stopped safely."),
    ("duration reached", "stopped", "Session finished: the duration it was given was "
     "reached, and the arm was brought to rest."),
    (f"{_fault(codes.REST_NOT_CONFIRMED, 1, 1.4, 0.035)} (safe stop after: duration reached)",
     "fault", "The arm was still moving while its sensors read it at rest (a sensor fault?): "
     "check the patient and the device."),
    ("operator screen not responding for 5 s", "stopped",
     "The operator screen stopped responding, so the arm was stopped safely."),
    (STOP_REASON, "stopped", "Stopped from the dashboard: the arm was brought to rest and held."),
    (ESTOP_REASON, "stopped", "Emergency stop: the arm was stopped at once and is held."),
    (SHUTDOWN_REASON, "stopped", "The dashboard was shut down, so the session was stopped "
     "safely."),
    (PARENT_GONE_REASON, "stopped",
     "The dashboard stopped unexpectedly, so the session was stopped safely."),
    ("the session's process was ended (SIGTERM)", "stopped",
     "The session was ended from outside the dashboard, so the arm was stopped safely."),
    ("the session's process ended unexpectedly (exit code -9)", "fault",
     "The session's program ended unexpectedly: check the patient and the device, and please "
     "report it."),
    ("internal error in the session's process: RuntimeError: boom", "fault",
     "The session stopped safely because of a software error; please report it."),
    ("internal error: the arm could not be brought to rest (the plant failed)", "fault",
     "The arm could not be brought to rest because of a software error: check the patient and "
     "the device, and please report it."),
    ("the session's process did not start", "fault",
     "The session could not start; the arm did not move."),
    ("loop overrun: simulated time 0.80 s behind the wall clock (limit 0.5 s)", "fault",
     "The control loop fell behind real time, so the arm was stopped safely."),
])
def test_the_other_ends_have_clinical_headlines_and_keep_the_reason(reason, status, headline):
    assert clinical_reason(reason, status) == (headline, reason)


def test_a_completed_session_needs_no_detail():
    assert clinical_reason(None, "completed") == ("Session completed.", "")
    assert clinical_reason(None, Status.COMPLETED) == ("Session completed.", "")


@pytest.mark.parametrize(("reason", "status"), [
    ("gremlins in the drive", "fault"), ("(the reason was not recorded)", "stopped"),
    (None, "stopped"), ("", "fault"), (12, None), (object(), "stopped"),
])
def test_an_unknown_reason_is_a_safe_stop_with_the_reason_as_detail(reason, status):
    headline, detail = clinical_reason(reason, status)
    assert headline == "The session was stopped safely."
    assert detail == (str(reason) if reason else "")

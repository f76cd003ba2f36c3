"""Protocols and sessions: reference trajectories, files, and validation messages."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from rehab_app import trajectory
from rehab_app.errors import InvalidInputError
from rehab_app.protocols import JointMotion, Protocol, paper_reproduction
from rehab_app.session_files import list_sessions, load_session, save_session, session_to_json_data
from tests.conftest import SESSIONS, slow_except

DT = 0.001


def _sample(protocol: Protocol, dt: float = DT):
    t = np.arange(0.0, protocol.duration_s + 1.0, dt)
    return (t, *trajectory.sample(protocol, t))


@pytest.mark.parametrize("hold_s", [0.0, 1.5])
def test_reference_is_continuous_and_starts_and_ends_at_rest(hold_s):
    protocol = Protocol(
        start_posture_deg={"shoulder": 0.0, "elbow": 0.0},
        shoulder=JointMotion(range_deg=(0, 60), period_s=8, repetitions=2, ramp_s=2,
                             hold_s=hold_s),
        elbow=JointMotion(range_deg=(20, 100), period_s=5, repetitions=3, ramp_s=1.5),
    )
    _t, q, dq, ddq = _sample(protocol)
    for x in (q, dq, ddq):
        np.testing.assert_allclose(x[0], [0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(x[-1], [0.0, 0.0], atol=1e-12)
    # Continuous: consecutive samples differ by at most (bound on the next derivative)·dt.
    assert np.abs(np.diff(q, axis=0)).max() < 2.0 * DT
    assert np.abs(np.diff(dq, axis=0)).max() < 5.0 * DT
    assert np.abs(np.diff(ddq, axis=0)).max() < 50.0 * DT  # a jump would be ~1 rad/s²
    # Consistent derivatives.
    np.testing.assert_allclose(np.gradient(q, DT, axis=0)[1:-1], dq[1:-1], atol=1e-4)
    # (q̈ is continuous; the jerk is not at the ends of the ramps, hence the tolerance)
    np.testing.assert_allclose(np.gradient(dq, DT, axis=0)[1:-1], ddq[1:-1], atol=1e-2)


def test_reference_stays_within_the_range_and_reaches_both_ends():
    protocol = Protocol(elbow=JointMotion(range_deg=(30, 110), period_s=6, repetitions=3))
    _, q, _, _ = _sample(protocol)
    elbow = np.degrees(q[:, 1])
    assert elbow.min() >= -1e-9 and elbow.max() <= 110 + 1e-9
    assert elbow.max() == pytest.approx(110, abs=0.01)
    np.testing.assert_allclose(q[:, 0], 0.0)  # no shoulder motion: held at the posture


def test_holds_keep_the_joint_still_at_the_ends():
    protocol = Protocol(
        elbow=JointMotion(range_deg=(10, 90), period_s=4, repetitions=2, ramp_s=0.5, hold_s=1.0)
    )
    t, q, dq, _ = _sample(protocol)
    in_hold = (t >= 2.05) & (t <= 2.95)  # first hold at 90°: after 2 s of motion
    np.testing.assert_allclose(dq[in_hold, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.degrees(q[in_hold, 1]), 90.0, atol=1e-9)


def test_duration_and_repetition_counting():
    protocol = Protocol(
        shoulder=JointMotion(range_deg=(0, 40), period_s=10, repetitions=2, hold_s=1),
        elbow=JointMotion(range_deg=(10, 50), period_s=5, repetitions=3),
        settle_s=2.0,
    )
    assert protocol.duration_s == pytest.approx(2 * 12 + 2.0)
    assert trajectory.repetition(protocol, 0.0) == (1, 2)
    assert trajectory.repetition(protocol, 12.5) == (2, 2)
    assert trajectory.repetition(protocol, 100.0) == (2, 2)


def test_shipped_sessions_are_valid_and_the_paper_file_is_the_embedded_default():
    entries = list_sessions(SESSIONS)
    names = {e.name for e in entries}
    assert {"paper-reproduction", "gentle-elbow", "shoulder-elbow", "spastic-elbow"} <= names
    assert all(e.session is not None for e in entries), [e.error for e in entries]
    for entry in entries:
        assert entry.session.name == entry.name
    assert load_session(SESSIONS / "paper-reproduction.json") == paper_reproduction()


def test_session_files_round_trip(tmp_path, short):
    path = save_session(short, tmp_path)
    assert path == tmp_path / "short.json"
    assert load_session(path) == short
    assert json.loads(path.read_text())["format_version"] == 1


def test_save_refuses_to_overwrite_and_to_escape_the_folder(tmp_path, short):
    path = save_session(short, tmp_path)
    before = path.read_bytes()
    with pytest.raises(FileExistsError):
        save_session(short.with_changes(seed=5), tmp_path)
    assert path.read_bytes() == before
    save_session(short.with_changes(seed=5), tmp_path, overwrite=True)
    assert load_session(path).seed == 5
    for bad in ("../evil", "/etc/passwd", "a/b", "nul", "x\x00y", ".hidden", ""):
        with pytest.raises(InvalidInputError) as info:
            save_session(short, tmp_path, name=bad)
        assert info.value.fields == ("name",)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.json"]


def _valid() -> dict:
    return session_to_json_data(paper_reproduction())


def _set(path: str, value):
    def change(data: dict) -> dict:
        node = data
        keys = path.split(".")
        for key in keys[:-1]:
            node = node[int(key)] if isinstance(node, list) else node[key]
        last = keys[-1]
        if value is _DELETE:
            del node[last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
        return data

    return change


_DELETE = object()

INVALID_SESSIONS = [
    # (case, change or raw text, field named in the error)
    ("not json at all", "this is not JSON", "(file)"),
    ("malformed json", '{"format_version": 1,}', "(file)"),
    ("nan literal", '{"format_version": 1, "seed": NaN}', "seed"),
    ("not an object", "[1, 2, 3]", "(file)"),
    ("no format version", _set("format_version", _DELETE), "format_version"),
    ("newer format version", _set("format_version", 2), "format_version"),
    ("unknown field", _set("colour", "blue"), "colour"),
    ("unknown nested field", _set("protocol.elbow.speed", 3), "protocol.elbow.speed"),
    ("range past the joint limit", _set("protocol.elbow.range_deg.1", 170),
     "protocol.elbow.range_deg[1]"),
    ("range of the wrong type", _set("protocol.elbow.range_deg", "wide"),
     "protocol.elbow.range_deg"),
    ("zero period", _set("protocol.elbow.period_s", 0), "protocol.elbow.period_s"),
    ("huge period", _set("protocol.elbow.period_s", 1e308), "protocol.elbow.period_s"),
    ("period too fast for the speed limit", _set("protocol.elbow.period_s", 1.5),
     "protocol.elbow.period_s"),
    ("zero repetitions", _set("protocol.elbow.repetitions", 0), "protocol.elbow.repetitions"),
    ("negative repetitions", _set("protocol.shoulder.repetitions", -3),
     "protocol.shoulder.repetitions"),
    ("fractional repetitions", _set("protocol.elbow.repetitions", 2.5),
     "protocol.elbow.repetitions"),
    ("ramp longer than the motion", _set("protocol.elbow.ramp_s", 40), "protocol.elbow"),
    ("start posture past the limit", _set("protocol.start_posture_deg.elbow", -20),
     "protocol.start_posture_deg.elbow"),
    ("no protocol", _set("protocol", _DELETE), "protocol"),
    ("p equal to q", _set("controller.gains.p", 7), "controller.gains"),
    ("even p", _set("controller.gains.p", 10), "controller.gains.p"),
    ("papers swapped p and q", _set("controller.gains.q", 11), "controller.gains"),
    ("negative epsilon", _set("controller.gains.epsilon", -0.1), "controller.gains.epsilon"),
    ("zero alpha", _set("controller.gains.alpha", 0), "controller.gains.alpha"),
    ("five-entry gamma theta", _set("controller.gains.gamma_theta", [1, 1, 1, 1, 1]),
     "controller.gains.gamma_theta"),
    ("unknown controller", _set("controller.name", "pid"), "controller.name"),
    ("unknown condition", _set("condition.kind", "tired"), "condition.kind"),
    ("subject too tall", _set("subject.height_m", 3.0), "subject.height_m"),
    ("path in the name", _set("name", "../../etc/passwd"), "name"),
    ("negative seed", _set("seed", -1), "seed"),
    ("step too long", _set("plant.dt_s", 0.1), "plant.dt_s"),
]


@pytest.mark.parametrize(("case", "change", "field"), INVALID_SESSIONS,
                         ids=[c[0] for c in INVALID_SESSIONS])
def test_invalid_session_files_are_rejected_naming_the_field(tmp_path, case, change, field):
    path = tmp_path / "bad.json"
    if isinstance(change, str):
        path.write_text(change)
    else:
        path.write_text(json.dumps(change(copy.deepcopy(_valid()))))
    before = path.read_bytes()
    with pytest.raises(InvalidInputError) as info:
        load_session(path)
    error = info.value
    assert any(f == field or f.startswith(field + ".") for f in error.fields), error.lines()
    message = str(error)
    assert str(path) in message and field in message
    assert "\n" not in message
    assert path.read_bytes() == before


def test_messages_name_the_value_and_the_allowed_range(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_set("protocol.elbow.range_deg.1", 170)(_valid())))
    with pytest.raises(InvalidInputError, match=r"range_deg\[1\] = 170.*\[-5, 145\] deg"):
        load_session(path)
    path.write_text(json.dumps(_set("protocol.elbow.period_s", 1.5)(_valid())))
    with pytest.raises(InvalidInputError, match=r"peak speed of .*°/s.*limit"):
        load_session(path)


def test_every_problem_of_a_file_is_reported(tmp_path):
    data = _valid()
    data["seed"] = -1
    data["protocol"]["elbow"]["repetitions"] = 0
    data["subject"]["mass_kg"] = 1000
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InvalidInputError) as info:
        load_session(path)
    assert set(info.value.fields) == {"seed", "protocol.elbow.repetitions", "subject.mass_kg"}
    assert "and 2 more problems" in str(info.value)


def test_missing_and_oversized_files_get_one_line_errors(tmp_path):
    with pytest.raises(InvalidInputError, match="no such file"):
        load_session(tmp_path / "absent.json")
    big = tmp_path / "big.json"
    big.write_bytes(b" " * 2_000_000)
    with pytest.raises(InvalidInputError, match="at most"):
        load_session(big)
    with pytest.raises(InvalidInputError, match="folder"):
        load_session(tmp_path)


def test_a_protocol_needs_at_least_one_motion():
    with pytest.raises(ValueError, match="at least one joint"):
        Protocol()


def test_with_changes_validates_again(short):
    assert short.with_changes(seed=3).seed == 3
    with pytest.raises(InvalidInputError):
        short.with_changes(seed=-3)
    shorter = short.with_changes(duration_s=1.0)
    assert shorter.duration_s == 1.0 and shorter.protocol == short.protocol


PEAK_CASES = [
    Protocol(elbow=JointMotion(range_deg=(5, 85), period_s=10, repetitions=3, ramp_s=2)),
    Protocol(shoulder=JointMotion(range_deg=(0, 90), period_s=16, repetitions=3, ramp_s=3,
                                  hold_s=1)),
    Protocol(elbow=JointMotion(range_deg=(10, 60), period_s=2, repetitions=4, ramp_s=4,
                               hold_s=0.5)),  # the ramps cover everything
    Protocol(elbow=JointMotion(range_deg=(30, 120), period_s=8, repetitions=1, ramp_s=3)),
    Protocol(shoulder=JointMotion(range_deg=(0, 40), period_s=1, repetitions=50, ramp_s=10,
                                  hold_s=5)),
]


@pytest.mark.parametrize("protocol", slow_except({"0", "1", "2", "3"}, [(p,) for p in PEAK_CASES],
                                                [str(i) for i in range(len(PEAK_CASES))]))
def test_peak_speed_and_acceleration_match_a_dense_sampling_of_the_whole_protocol(protocol):
    """The validation's peaks come from the ramps (sampled) and one cycle (closed form);
    a 0.1 ms sampling of the whole protocol finds the same peaks."""
    peaks = trajectory.peaks(protocol)
    t = np.arange(0.0, protocol.duration_s, 1e-4)
    _, dq, ddq = trajectory.sample(protocol, t)
    np.testing.assert_allclose(peaks.speed_rad_s, np.abs(dq).max(axis=0), rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(peaks.acceleration_rad_s2, np.abs(ddq).max(axis=0), rtol=1e-4,
                               atol=1e-9)


def test_validating_a_long_protocol_costs_what_a_short_one_costs():
    """1000 repetitions of a 600 s cycle (about a week) validate with the same samples as
    one repetition: the check looks at the ramps and one cycle, never at the whole length."""
    import tracemalloc

    short = Protocol(elbow=JointMotion(range_deg=(5, 85), period_s=600, repetitions=1,
                                       ramp_s=60))
    long = Protocol(elbow=JointMotion(range_deg=(5, 85), period_s=600, repetitions=1000,
                                      ramp_s=60))
    sizes = []
    for protocol in (short, long):
        tracemalloc.start()
        trajectory.peaks(protocol)
        sizes.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert sizes[1] <= 1.5 * sizes[0] + 1e5
    assert sizes[1] < 20e6  # bytes
    np.testing.assert_allclose(trajectory.peaks(long).speed_rad_s,
                               trajectory.peaks(short).speed_rad_s, rtol=1e-6)

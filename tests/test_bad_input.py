"""Bad input gets a clear error and loses nothing: files, command line, crashes, and
random protocol objects."""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehab_app.dashboard.desk import DEMO
from rehab_app.errors import InvalidInputError
from rehab_app.protocols import Session, paper_reproduction
from rehab_app.recording import load_samples, read_run
from rehab_app.session_files import session_from_data, session_to_json_data
from tests.conftest import REPO, SESSIONS, interactive_signals, slow_except


def _tree(folder: pathlib.Path) -> dict[str, str]:
    """Every file under ``folder`` with a hash of its content."""
    if not folder.exists():
        return {}
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*")) if p.is_file()
    }


def _valid() -> dict:
    return session_to_json_data(paper_reproduction())


def _with(path: str, value) -> str:
    data = _valid()
    node = data
    keys = path.split(".")
    for key in keys[:-1]:
        node = node[key]
    node[keys[-1]] = value
    return json.dumps(data)


# (case, file content or None, CLI arguments, text the one-line error must contain)
CLI_CASES = [
    ("session file: not JSON", "GIF89a\x00\x01", ["run", "{file}"], "must be valid JSON"),
    ("session file: truncated JSON", json.dumps(_valid())[:200],
     ["run", "{file}"], "(file)"),
    ("session file: newer format", _with("format_version", 7), ["validate", "{file}"],
     "format_version = 7"),
    ("session file: unknown field", _with("therapist", "Ann"), ["run", "{file}"],
     "therapist"),
    ("session file: infinite period", _with("protocol", {"elbow": {
        "range_deg": [0, 90], "period_s": 1e999, "repetitions": 2}}), ["run", "{file}"],
     "protocol.elbow.period_s = 'Infinity'"),
    ("session file: string where a number goes", _with("seed", "forty-two"),
     ["run", "{file}"], "seed"),
    ("session file: negative gain", _with("controller", {"name": "pd-gravity", "gains": {
        "kp_nm_per_rad": -5}}), ["validate", "{file}"], "controller.gains.kp_nm_per_rad"),
    ("session file: zero epsilon", _with("controller", {"name": "aitsmc", "gains": {
        "epsilon": 0}}), ["run", "{file}"], "controller.gains.epsilon"),
    ("session file: even q", _with("controller", {"name": "itsm", "gains": {"q": 4}}),
     ["run", "{file}"], "controller.gains.q"),
    ("session file: unknown controller", _with("controller", {"name": "mpc"}),
     ["run", "{file}"], "controller.name"),
    ("session file: unknown condition", _with("condition", {"kind": "asleep"}),
     ["run", "{file}"], "condition.kind"),
    ("session file: range past the shoulder limit", _with("protocol", {"shoulder": {
        "range_deg": [0, 179], "period_s": 20, "repetitions": 1}}), ["run", "{file}"],
     "protocol.shoulder.range_deg[1]"),
    ("session file: speed over the limit", _with("protocol", {"shoulder": {
        "range_deg": [0, 140], "period_s": 2, "repetitions": 3, "ramp_s": 0.5}}),
     ["run", "{file}"], "protocol.shoulder.period_s"),
    ("session file: NUL in the name", _with("name", "a\x00b"), ["run", "{file}"], "name"),
    ("session file: reserved name", _with("name", "con"), ["run", "{file}"], "name"),
    ("session file: huge mass", _with("subject", {"mass_kg": 1e300}), ["run", "{file}"],
     "subject.mass_kg"),
    ("argument: negative duration", None,
     ["run", str(SESSIONS / "gentle-elbow.json"), "--duration", "-1"], "--duration"),
    ("argument: infinite duration", None,
     ["run", str(SESSIONS / "gentle-elbow.json"), "--duration", "inf"], "--duration"),
    ("argument: text duration", None,
     ["run", str(SESSIONS / "gentle-elbow.json"), "--duration", "ten"], "--duration"),
    ("argument: unknown controller", None,
     ["run", str(SESSIONS / "gentle-elbow.json"), "--controller", "../pd"], "--controller"),
    ("argument: huge seed", None,
     ["run", str(SESSIONS / "gentle-elbow.json"), "--seed", "99999999999"], "--seed"),
    ("argument: port out of range", None, ["serve", "--port", "-2"], "--port"),
    ("argument: subject mass NaN", None, ["urdf", "--mass", "nan"], "argument --mass"),
    ("argument: zero subjects", None, ["bench", "controllers", "--subjects", "0"],
     "--subjects"),
    ("argument: session is a folder", None, ["run", str(SESSIONS)], "is a folder"),
]


@pytest.mark.parametrize(("case", "content", "args", "expected"), slow_except(
    {"session file: range past the shoulder limit"},
    CLI_CASES, [c[0] for c in CLI_CASES]))
def test_bad_input_on_the_command_line_is_one_line_exit_2_and_changes_nothing(
    tmp_path, case, content, args, expected
):
    sessions, runs = tmp_path / "sessions", tmp_path / "runs"
    sessions.mkdir()
    bad = sessions / "bad.json"
    if content is not None:
        bad.write_text(content)
    before = (_tree(sessions), _tree(runs), _tree(SESSIONS))
    argv = [a.replace("{file}", str(bad)) for a in args]
    if argv[0] == "run":
        argv += ["--out", str(runs)]
    proc = subprocess.run([sys.executable, "-m", "rehab_app.cli", *argv], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert expected in proc.stderr
    assert (_tree(sessions), _tree(runs), _tree(SESSIONS)) == before


# The same bad value in a session file, through `rehab-app validate` and typed into the
# dashboard's form is refused by each layer naming the same field. (Each layer also has
# its own table: tests/test_protocols.py for files, CLI_CASES above for the command line,
# tests/test_dashboard_state.py for the form.)
ACROSS_LAYERS = [
    # (file path, value, dashboard input, field named)
    ("protocol.elbow.period_s", 1.5, "elbow.period_s", "protocol.elbow.period_s"),
    ("protocol.elbow.repetitions", 0, "elbow.repetitions", "protocol.elbow.repetitions"),
    ("protocol.elbow.range_deg", [5, 170], "elbow.to_deg", "protocol.elbow.range_deg[1]"),
    ("controller.gains.p", 8, "aitsmc.p", "controller.gains.p"),
    ("controller.gains.epsilon", -0.1, "aitsmc.epsilon", "controller.gains.epsilon"),
    ("subject.height_m", 3.0, "subject.height_m", "subject.height_m"),
]


@pytest.mark.parametrize(("path", "value", "key", "field"), slow_except(
    {"protocol.elbow.period_s"}, ACROSS_LAYERS, [c[0] for c in ACROSS_LAYERS]))
def test_every_layer_names_the_same_field_for_the_same_bad_value(tmp_path, tmp_path_factory,
                                                                 path, value, key,
                                                                 field):
    from rehab_app.dashboard.state import DashboardState

    data = _valid()
    node = data
    *parents, last = path.split(".")
    for part in parents:
        node = node[part]
    node[last] = value
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    before = _tree(tmp_path)

    with pytest.raises(InvalidInputError) as info:
        session_from_data(data)
    assert field in info.value.fields

    proc = subprocess.run([sys.executable, "-m", "rehab_app.cli", "validate", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and f"{field} = " in proc.stderr

    state = DashboardState(tmp_path / "sessions", tmp_path / "runs", patient=DEMO,
                           data_dir=tmp_path_factory.mktemp("clinic"))  # opened, not written
    state.set_value(key, value[1] if isinstance(value, list) else value)
    validation = state.validate()
    assert not validation.valid
    assert field in [p.field for p in validation.problems]
    assert _tree(tmp_path) == before  # nothing written by any layer


# -- crashes ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_kill_9_mid_run_leaves_earlier_runs_intact_and_the_partial_run_readable(tmp_path):
    runs = tmp_path / "runs"
    cli = [sys.executable, "-m", "rehab_app.cli", "run", "--out", str(runs), "--quiet"]
    done = subprocess.run([*cli, str(SESSIONS / "gentle-elbow.json"), "--duration", "1"],
                          cwd=REPO, capture_output=True, timeout=120)
    assert done.returncode == 0
    (earlier,) = runs.iterdir()
    earlier_files = _tree(earlier)

    # An hour of simulated time: still running when it is killed, whatever the machine.
    proc = subprocess.Popen([*cli, str(SESSIONS / "gentle-elbow.json"), "--duration", "3600"],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        partial = None
        while time.monotonic() < deadline:
            candidates = [p for p in runs.iterdir() if p != earlier]
            if candidates and (candidates[0] / "samples.csv").exists():
                partial = candidates[0]
                if (partial / "samples.csv").stat().st_size > 200_000:  # a few seconds in
                    break
            time.sleep(0.05)
        assert partial is not None, "the second run never started"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL

    assert _tree(earlier) == earlier_files
    info = read_run(partial)
    assert info.status == "incomplete" and not info.complete
    samples = load_samples(partial)
    t = samples["t"]
    assert len(t) > 1000 and t[-1] < 3600.0
    assert (abs(t[1:] - t[:-1] - 0.001) < 1e-9).all()  # every line up to the last is whole
    assert json.loads((partial / "session.json").read_text())["session"]["name"] == \
        "gentle-elbow"


@pytest.mark.slow
def test_ctrl_c_on_a_headless_run_finishes_the_record_as_stopped(tmp_path):
    runs = tmp_path / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rehab_app.cli", "run", str(SESSIONS / "gentle-elbow.json"),
         "--duration", "3600", "--out", str(runs), "--quiet"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=interactive_signals(),
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        csvs = list(runs.glob("*/samples.csv"))
        if csvs and csvs[0].stat().st_size > 100_000:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "interrupted" in stderr and "Traceback" not in stderr
    (run,) = runs.iterdir()
    info = read_run(run)
    assert info.status == "stopped" and info.metrics.stop_reason == "interrupted (Ctrl-C)"
    samples = load_samples(run)
    assert len(samples["t"]) == info.metrics.steps
    assert samples["mode"][-1] == 1.0  # ended like Stop: through the safe stop
    assert np.degrees(np.abs([samples["dq_shoulder"][-1], samples["dq_elbow"][-1]])).max() < 2.0


# -- random protocol objects ----------------------------------------------------------------

_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-200, max_value=200),
    st.integers(min_value=-10, max_value=1000),
    st.sampled_from([0, 1, 3, 0.5, 1e308, -1e308]),
)
_anything = st.one_of(_numbers, st.text(max_size=5), st.none(), st.booleans(),
                      st.lists(_numbers, max_size=3))
_motion = st.one_of(
    st.none(),
    st.fixed_dictionaries(
        {"range_deg": st.one_of(st.lists(_numbers, min_size=0, max_size=3), _anything),
         "period_s": st.one_of(_numbers, _anything), "repetitions": _numbers},
        optional={"ramp_s": _numbers, "hold_s": _numbers, "extra": _anything},
    ),
    _anything,
)


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    shoulder=_motion,
    elbow=_motion,
    posture=st.one_of(st.none(), st.fixed_dictionaries({"shoulder": _numbers,
                                                        "elbow": _numbers})),
    settle=st.one_of(st.none(), _numbers),
    controller=st.one_of(st.none(), st.fixed_dictionaries(
        {"name": st.sampled_from(["aitsmc", "itsm", "smc", "nope"])},
        optional={"gains": st.dictionaries(
            st.sampled_from(["p", "q", "alpha", "epsilon", "theta", "switching_nm"]),
            _anything, max_size=3)},
    )),
)
def test_random_protocol_objects_validate_or_raise_the_projects_own_error(
    shoulder, elbow, posture, settle, controller
):
    data = copy.deepcopy(_valid())
    protocol: dict = {}
    for key, value in (("shoulder", shoulder), ("elbow", elbow),
                       ("start_posture_deg", posture), ("settle_s", settle)):
        if value is not None:
            protocol[key] = value
    data["protocol"] = protocol
    if controller is not None:
        data["controller"] = controller
    try:
        session = session_from_data(data)
    except InvalidInputError as exc:
        assert exc.problems and all(isinstance(p.field, str) for p in exc.problems)
        assert "\n" not in str(exc)
    else:
        assert isinstance(session, Session)
        assert math.isfinite(session.run_duration_s) and session.run_duration_s > 0

"""``rehab-app`` end to end, as a user runs it (subprocesses)."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

from tests.conftest import REPO, SESSIONS, slow_except

SCRIPT = pathlib.Path(sys.executable).with_name("rehab-app")


def rehab_app(*args: str, cwd: pathlib.Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rehab_app.cli", *args],
        cwd=cwd, capture_output=True, text=True, timeout=300,
    )


def _no_traceback(proc: subprocess.CompletedProcess) -> None:
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout


def test_run_writes_the_three_files_of_a_run(tmp_path):
    proc = rehab_app("run", str(SESSIONS / "paper-reproduction.json"), "--out", str(tmp_path),
                     "--duration", "2")
    assert proc.returncode == 0, proc.stderr
    assert "paper-reproduction: stopped (duration reached)" in proc.stdout  # then at rest
    # the whole run's RMSE beside the steady state's and the first cycle's largest error
    assert "  RMSE shoulder " in proc.stdout and "(steady state shoulder " in proc.stdout
    assert "; first cycle's max error shoulder " in proc.stdout
    (run,) = tmp_path.iterdir()
    assert {p.name for p in run.iterdir()} == {"session.json", "samples.csv", "metrics.json"}
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "stopped" and metrics["stop_reason"] == "duration reached"
    assert metrics["protocol_t_s"] == pytest.approx(2.0, abs=0.002) and metrics["steps"] > 2000
    assert len(metrics["rmse_deg"]) == 2
    session = json.loads((run / "session.json").read_text())
    assert session["session"]["duration_s"] == 2.0


@pytest.mark.slow
def test_run_with_another_controller_and_duration(tmp_path):
    proc = rehab_app("run", str(SESSIONS / "gentle-elbow.json"), "--controller", "pd-gravity",
                     "--duration", "1.5", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "controller pd-gravity" in proc.stdout
    (run,) = tmp_path.iterdir()
    assert json.loads((run / "metrics.json").read_text())["controller"] == "pd-gravity"


def test_console_script_is_installed():
    assert SCRIPT.exists(), "pip install -e . installs the rehab-app script"
    proc = subprocess.run([str(SCRIPT), "--version"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.startswith("rehab_app ")


@pytest.mark.slow
def test_validate_exit_codes(tmp_path):
    assert rehab_app("validate", *map(str, sorted(SESSIONS.glob("*.json")))).returncode == 0
    bad = tmp_path / "bad.json"
    data = json.loads((SESSIONS / "gentle-elbow.json").read_text())
    data["protocol"]["elbow"]["repetitions"] = 0
    data["controller"]["gains"]["p"] = 8
    bad.write_text(json.dumps(data))
    proc = rehab_app("validate", str(bad))
    assert proc.returncode == 2
    _no_traceback(proc)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 2
    assert any("protocol.elbow.repetitions = 0" in line for line in lines)
    assert any("controller.gains.p = 8" in line for line in lines)
    notjson = tmp_path / "notes.json"
    notjson.write_text("hello")
    proc = rehab_app("validate", str(notjson))
    assert proc.returncode == 2 and "must be valid JSON" in proc.stderr


@pytest.mark.slow
def test_list_shows_sessions_with_summaries_and_recent_runs(tmp_path):
    rehab_app("run", str(SESSIONS / "gentle-elbow.json"), "--duration", "0.5", "--out",
              str(tmp_path))
    proc = rehab_app("list", "--runs", str(tmp_path))
    assert proc.returncode == 0
    assert "paper-reproduction" in proc.stdout and "elbow 20→100° × 5 @ 12 s" in proc.stdout
    assert "Recent runs" in proc.stdout and "gentle-elbow" in proc.stdout


def test_list_marks_invalid_files_without_failing(tmp_path):
    (tmp_path / "broken.json").write_text("{")
    proc = rehab_app("list", "--sessions", str(tmp_path), "--runs", str(tmp_path / "none"))
    assert proc.returncode == 0 and "broken  INVALID" in proc.stdout


HELP = [[], ["run"], ["validate"], ["list"], ["serve"], ["urdf"], ["report"], ["bench"],
        ["bench", "controllers"], ["bench", "speed"]]


@pytest.mark.parametrize("args", slow_except({"run"}, [(a,) for a in HELP],
                                             [" ".join(a) or "rehab-app" for a in HELP]))
def test_every_command_has_help(args):
    proc = rehab_app(*args, "--help")
    assert proc.returncode == 0 and "usage: rehab-app" in proc.stdout


BAD_ARGUMENTS = [
    (["run", "sessions/gentle-elbow.json", "--duration", "-5"], "--duration"),
    (["run", "sessions/gentle-elbow.json", "--duration", "nan"], "--duration"),
    (["run", "sessions/gentle-elbow.json", "--controller", "pid"], "unknown controller"),
    (["run", "sessions/gentle-elbow.json", "--condition", "sleepy"], "unknown condition"),
    (["run", "sessions/gentle-elbow.json", "--seed", "-1"], "--seed"),
    (["run", "sessions/absent.json"], "no such file"),
    (["serve", "--port", "70000"], "--port"),
    (["urdf", "--height", "4"], "subject.height_m = 4.0"),
    (["bench", "controllers", "--subjects", "0"], "--subjects"),
    (["frobnicate"], "invalid choice"),
]


@pytest.mark.slow  # the one-line errors of the command line: tests/test_bad_input.py
@pytest.mark.parametrize(("args", "expected"), BAD_ARGUMENTS,
                         ids=[" ".join(a) for a, _ in BAD_ARGUMENTS])
def test_bad_arguments_exit_2_with_one_clear_line(args, expected):
    proc = rehab_app(*args)
    assert proc.returncode == 2
    _no_traceback(proc)
    assert expected in proc.stderr


@pytest.mark.slow
def test_urdf_command_writes_a_subjects_urdf(tmp_path):
    out = tmp_path / "tall.urdf"
    proc = rehab_app("urdf", "--height", "1.9", "--mass", "95", "--sex", "female",
                     "--table", "de_leva", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "1.90 m, 95 kg, female, de_leva" in out.read_text()


@pytest.mark.parametrize("kind", ["a loop of symbolic links", "missing"])
def test_a_device_path_that_cannot_be_read_is_one_line_naming_the_option(tmp_path, capsys,
                                                                         kind, monkeypatch):
    from rehab_app import device
    from rehab_app.cli import main

    monkeypatch.delenv(device.ENV, raising=False)
    path = tmp_path / "rig.device.json"
    if kind != "missing":
        (tmp_path / "other").symlink_to(path)
        path.symlink_to(tmp_path / "other")
    code = main(["validate", str(SESSIONS / "gentle-elbow.json"), "--device", str(path)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "internal error" not in err, err
    assert err.startswith("rehab-app: error: --device") and "rig.device.json" in err, err
    assert device.ENV not in __import__("os").environ  # the shipped profile stays in use

"""The README's commands and example can't rot: CI runs the same test command, and the
Python example runs here."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from tests.conftest import REPO

README = (REPO / "README.md").read_text()


def _bash_blocks() -> list[str]:
    return re.findall(r"```bash\n(.*?)```", README, flags=re.S)


def test_ci_runs_the_readmes_test_command():
    test_command = next(line for block in _bash_blocks() for line in block.splitlines()
                        if "pytest" in line)
    ci = (REPO / ".ci" / "run").read_text()
    assert test_command.strip() in ci.splitlines()


def test_the_readmes_first_command_starts_the_dashboard():
    first = _bash_blocks()[0].strip()
    assert first.startswith("python3 -m venv .venv && .venv/bin/pip install -e .")
    assert first.endswith("rehab-app serve")


NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README, flags=re.S)


def _output_shown(code: str) -> list[str]:
    """What the README says the code prints: the comment of a line that prints
    (``print(x)  # shown``), and comment lines of their own (``# shown``, the output of a
    loop's print)."""
    shown = []
    for line in code.splitlines():
        if line.startswith("# "):
            shown.append(line[2:].strip())
        elif line.lstrip().startswith("print(") and "  # " in line:
            shown.append(line.split("  # ", 1)[1].strip())
    return shown


def _same_output(printed: str, shown: str) -> bool:
    """The same words, and the same numbers to the digits the README shows (a last digit
    off by one, or 0.1 %, for another machine's floating point)."""
    if NUMBER.sub("#", printed) != NUMBER.sub("#", shown):
        return False
    return all(float(a) == pytest.approx(float(b), rel=1e-3, abs=2e-6)
               for a, b in zip(NUMBER.findall(printed), NUMBER.findall(shown), strict=True))


def test_output_comments_are_compared_by_words_and_numbers():
    assert _output_shown('x = 1  # not output\nprint(x)  # 1\nfor i in y:\n    print(i)\n# a 2\n') \
        == ["1", "a 2"]
    assert _same_output("completed [0.003741, 0.014056]", "completed [0.003741, 0.014057]")
    assert not _same_output("completed [0.003741, 0.014056]", "completed [0.003741, 0.015056]")
    assert not _same_output("stopped [0.003741, 0.014056]", "completed [0.003741, 0.014056]")
    assert not _same_output("completed [0.003741]", "completed [0.003741, 0.014056]")


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(_python_blocks())))
def test_the_readmes_python_example_runs_and_prints_what_it_says(index, tmp_path):
    """Run in a folder of its own, where the shipped sessions are, as a user would in a
    checkout; every line it prints is the one the README shows there."""
    code = _python_blocks()[index]
    shown = _output_shown(code)
    assert shown, "the example says what it prints"
    (tmp_path / "sessions").symlink_to(REPO / "sessions")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout.splitlines()
    assert len(printed) == len(shown), (printed, shown)
    for line, expected in zip(printed, shown, strict=True):
        assert _same_output(line, expected), (line, expected)
    assert len(list((tmp_path / "runs").iterdir())) == 1  # run_session(runs_dir="runs") recorded


def test_the_core_imports_without_viser():
    code = ("import sys; sys.modules['viser'] = None; import rehab_app, rehab_app.engine.runner, "
            "rehab_app.cli; assert 'viser' not in {m for m in sys.modules if sys.modules[m]}")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_only_the_dashboard_imports_viser():
    pattern = re.compile(r"^\s*(import viser|from viser\b)", re.M)
    offenders = [
        str(path.relative_to(REPO)) for path in (REPO / "rehab_app").rglob("*.py")
        if "dashboard" not in path.parts and pattern.search(path.read_text())
    ]
    assert offenders == []

"""The README's commands and example can't rot: CI runs the same test command, and the
Python example runs here."""

from __future__ import annotations

import re
import subprocess
import sys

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


def test_the_readmes_python_example_runs_and_prints_what_it_says(tmp_path):
    example = re.search(r"```python\n(.*?)```", README, flags=re.S).group(1)
    said = [m.group(1).strip() for m in re.finditer(r"^print\(.*#(.*)$", example, flags=re.M)]
    assert said, "the example says what its first print shows"
    example = example.replace('runs_dir="runs"', f'runs_dir="{tmp_path}"')
    proc = subprocess.run([sys.executable, "-c", example], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout.splitlines()
    assert printed[0] == said[0]
    assert len(printed) == 3 and all(line.startswith("completed ") for line in printed)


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

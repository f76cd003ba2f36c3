"""What machine a benchmark or a sweep ran on: CPU, cores, load, software, source."""

from __future__ import annotations

import datetime as _dt
import os
import platform
from typing import Any


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS tells)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def source_state() -> dict[str, Any] | None:
    """The git commit of the code measured and the files changed since (``None`` if the
    package is not in a git checkout)."""
    import subprocess

    from rehab_app.arm import REPO_ROOT

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True,
                              timeout=10, check=True).stdout

    try:
        commit = git("rev-parse", "HEAD").strip()
        changed = [line[3:] for line in git("status", "--porcelain", "--", "rehab_app")
                   .splitlines() if line and not line.startswith("??")]
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "modified": changed}


def machine() -> dict[str, Any]:
    """CPU, cores, load and software versions, for the benchmark records."""
    import numba
    import numpy
    import pinocchio

    from rehab_app.recording import software_versions

    try:
        import mujoco

        mujoco_version: str | None = mujoco.__version__
    except ImportError:
        mujoco_version = None

    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "usable_cores": usable_cores(),
        "load_average_1_5_15_min": load,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "pinocchio": pinocchio.__version__,
        "mujoco": mujoco_version,
        "rehab_app": software_versions()["rehab_app"],
        "source": source_state(),
        "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


def machine_line(m: dict[str, Any]) -> str:
    """One line describing the machine of a benchmark."""
    load = m.get("load_average_1_5_15_min")
    return (
        f"{m['cpu']}, {m['usable_cores']} of {m['cores']} cores usable"
        + (f", load {load[0]:g}/{load[1]:g}/{load[2]:g}" if load else "")
        + f"; Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, "
        + f"pinocchio {m['pinocchio']}, "
        + f"mujoco {m['mujoco'] or 'not installed'}; {m['platform']}"
        + _source_text(m.get("source"))
    )


def _source_text(source: dict[str, Any] | None) -> str:
    if not source:
        return ""
    changed = source["modified"]
    return f"; code at {source['commit'][:10]}" + (
        f" with local changes to {', '.join(changed)}" if changed else "")

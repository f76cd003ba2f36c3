"""Child processes for the drive tests: a CAN hub and ``rehab-app drive-sim``, each a real
process the test starts, reads its port from, and always ends."""

from __future__ import annotations

import contextlib
import os
import pathlib
import signal
import subprocess
import sys
from collections.abc import Iterator

REPO = pathlib.Path(__file__).resolve().parent.parent


def environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def start(args: list[str], ready: str, timeout_s: float = 60.0) -> tuple[subprocess.Popen, str]:
    """Start ``python ARGS``; return it and its first stdout line starting with ``ready``
    (the process is killed if that line does not come)."""
    proc = subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=environment(),
                            start_new_session=True)
    try:
        line = _read_line(proc, ready, timeout_s)
    except BaseException:
        stop(proc)
        raise
    return proc, line


def _read_line(proc: subprocess.Popen, ready: str, timeout_s: float) -> str:
    import selectors
    import time

    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    with selectors.DefaultSelector() as selector:
        selector.register(proc.stdout, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if selector.select(timeout=0.5):
                line = proc.stdout.readline()
                if not line:
                    break
                if line.startswith(ready):
                    return line.strip()
    err = proc.stderr.read() if proc.poll() is not None and proc.stderr else ""
    raise AssertionError(f"{ready!r} not printed by the child within {timeout_s} s: {err}")


def stop(proc: subprocess.Popen) -> None:
    """End ``proc`` (continuing it first if it was stopped) and reap it."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGCONT)
            proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


@contextlib.contextmanager
def hub_process() -> Iterator[tuple[subprocess.Popen, int]]:
    """A CAN hub in its own process on a free loopback port: ``(process, port)``."""
    proc, line = start(["-m", "rehab_app.drives.bus", "0"], "CAN hub on")
    try:
        yield proc, int(line.rsplit(":", 1)[1])
    finally:
        stop(proc)


LAG_FAULT_S = 60.0
"""The test profiles' ``safety.lag_fault_s`` (the shipped one: 0.5 s)."""


def canopen_profile(tmp_path: pathlib.Path, port: int, **plant: object) -> pathlib.Path:
    """The shipped simulated-drives profile on hub ``port`` (plant fields changed)."""
    import json

    data = json.loads((REPO / "urdf" / "canopen-sim.device.json").read_text())
    data["plant"]["bus"]["port"] = port
    # A run over the bus follows the wall clock; a loaded test machine may not keep the
    # bus at 1 kHz: the lag is measured (metrics.json's lag), not made a fault.
    data["safety"]["lag_fault_s"] = LAG_FAULT_S
    data["plant"].update(plant)
    path = tmp_path / "canopen.device.json"
    path.write_text(json.dumps(data))
    return path


def start_drive_sim(profile: pathlib.Path, *extra: str) -> subprocess.Popen:
    """``rehab-app drive-sim --join`` on ``profile``'s hub, once its drives are up."""
    proc, _ = start(["-m", "rehab_app", "drive-sim", "--device", str(profile), "--join",
                     *extra], "drive-sim: CiA 402 drives")
    return proc


@contextlib.contextmanager
def drives(tmp_path: pathlib.Path, sim_args: tuple[str, ...] = (),
           **plant: object) -> Iterator[dict]:
    """A hub and the simulated drives, each its own process: ``{"hub", "sim", "port",
    "profile"}`` (``sim`` may be replaced by a test; whatever is there is ended)."""
    with hub_process() as (hub, port):
        profile = canopen_profile(tmp_path, port, **plant)
        rig = {"hub": hub, "port": port, "profile": profile,
               "sim": start_drive_sim(profile, *sim_args)}
        try:
            yield rig
        finally:
            stop(rig["sim"])

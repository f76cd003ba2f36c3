"""Test rigs: device profiles with other limits than the shipped one, a disk that fills up."""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import shutil
import subprocess
from collections.abc import Iterator

import pytest

from rehab_app.device import SHIPPED


def device_profile(folder: pathlib.Path, **safety) -> pathlib.Path:
    """A device profile like the shipped one with some ``safety`` values changed (a test
    rig whose limits are looser or tighter); returns its path."""
    data = json.loads(SHIPPED.read_text())
    stop = safety.pop("safe_stop", {})
    data["safety"].update(safety)
    data["safety"]["safe_stop"].update(stop)
    data["name"] = "test rig"
    path = folder / "test-rig.device.json"
    path.write_text(json.dumps(data))
    return path


@contextlib.contextmanager
def small_disk(folder: pathlib.Path) -> Iterator[pathlib.Path]:
    """A 256 kB tmpfs under ``folder``, unmounted afterwards (the test is skipped where
    it cannot mount one, except in CI, where it fails)."""
    disk = folder / "small-disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)],
                             capture_output=True)
    if mounted.returncode != 0:
        why = f"cannot mount a small tmpfs here: {mounted.stderr.decode(errors='replace')}"
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    try:
        if shutil.disk_usage(disk).total > 1_000_000:
            pytest.skip("the tmpfs mounted here is not small")
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=False)

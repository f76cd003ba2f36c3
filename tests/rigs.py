"""Test rigs: device profiles with other limits than the shipped one."""

from __future__ import annotations

import json
import pathlib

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

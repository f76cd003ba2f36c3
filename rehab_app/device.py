"""The device profile: the exoskeleton's safety limits, supervisor thresholds and safe stop.

Safety limits belong to the device, not to a session, and so does the plant a session
drives (``plant``: the simulation, or servo drives over CANopen). The profile is a JSON file shipped
beside the URDF (``urdf/rehab_arm.device.json``); a site changes it by editing that file
or by giving another one (``--device FILE`` on the command line, ``REHAB_APP_DEVICE`` in
the environment). A session's ``safety`` block may only tighten the profile, field by
field (:func:`rehab_app.safety.loosening` refuses the rest, naming the field); what it
leaves out is the device's. :func:`limits_of` gives a session's effective limits.

The profile in use is one per process (the device does not change while the software
runs): :func:`current` loads the shipped one, or the one :func:`use` chose; child
processes (the live session, sweep workers) find it through the environment.
"""

from __future__ import annotations

import functools
import os
import pathlib
from typing import TYPE_CHECKING

from pydantic import BaseModel, ConfigDict, Field

from rehab_app.drives.config import PlantConfig, SimulatedPlant
from rehab_app.errors import MISSING, WHOLE, InvalidInputError, Problem
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES
from rehab_app.files import display_name, read_json_file
from rehab_app.safety import SafetyConfig, over
from rehab_app.validation import parse_model

if TYPE_CHECKING:
    from rehab_app.protocols import Session

DEVICE_FORMAT_VERSION = 1
SHIPPED = pathlib.Path(__file__).resolve().parent.parent / "urdf" / "rehab_arm.device.json"
ENV = "REHAB_APP_DEVICE"


class DeviceProfile(BaseModel):
    """A device profile file (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    format_version: int = Field(ge=1, le=DEVICE_FORMAT_VERSION)
    name: str = Field(min_length=1, max_length=80)
    description: str = Field("", max_length=2000)
    safety: SafetyConfig
    plant: PlantConfig = Field(default_factory=SimulatedPlant)
    """What the sessions drive: the simulation, or CiA 402 drives over CANopen
    (:mod:`rehab_app.drives.config`)."""


def parse(data: object, source: str) -> DeviceProfile:
    """Validate a device profile's JSON data: every field set, torque limits within the
    URDF's effort limits; every problem names its field."""
    profile = parse_model(DeviceProfile, data, source=source)
    problems = [Problem(path, MISSING, "a device profile sets every limit")
                for path in profile.safety.unset()]
    effort = [j.effort_limit_nm for j in DEFAULT_EXOSKELETON.joints]
    torque = profile.safety.torque_limit_nm
    if torque is not None:
        for name, value, limit in zip(JOINT_NAMES, torque, effort, strict=True):
            if value > limit:
                problems.append(Problem("safety.torque_limit_nm", list(torque),
                                        f"{name}: must be at most the URDF's effort limit "
                                        f"{limit:g} N·m"))
    if problems:
        raise InvalidInputError(problems, source=source)
    return profile


def load(path: pathlib.Path | str = SHIPPED) -> DeviceProfile:
    """Read and validate a device profile file (read again only once it has changed)."""
    path = pathlib.Path(path)
    try:
        seen = os.stat(path)
        version = (seen.st_mtime_ns, seen.st_size, seen.st_ino)
    except OSError:
        version = None  # read_json_file says what is wrong with it
    return _load(path, version)


@functools.lru_cache(maxsize=8)
def _load(path: pathlib.Path, version: tuple[int, int, int] | None) -> DeviceProfile:
    return parse(read_json_file(path), source=str(path))


def use(path: pathlib.Path | str) -> DeviceProfile:
    """Make the profile at ``path`` (``--device``) the one in use, here and in child
    processes. A path that cannot be resolved (a loop of symbolic links) or a profile
    that is refused is one :class:`InvalidInputError` naming ``--device``."""
    try:
        resolved = pathlib.Path(path).resolve()
    except (OSError, RuntimeError):  # RuntimeError: Python before 3.13 on a link loop
        raise InvalidInputError.single("--device", WHOLE, f"{display_name(str(path))} is a "
                                       "loop of symbolic links: give a device profile "
                                       "file") from None
    try:
        profile = load(resolved)
    except InvalidInputError as exc:
        raise InvalidInputError(exc.problems, source=f"--device {exc.source or path}") \
            from None
    os.environ[ENV] = str(resolved)
    return profile


def current() -> DeviceProfile:
    """The profile in use: ``$REHAB_APP_DEVICE`` if set, else the shipped one."""
    chosen = os.environ.get(ENV)
    return load(pathlib.Path(chosen)) if chosen else load(SHIPPED)


def limits_of(session: Session, device: DeviceProfile | None = None) -> SafetyConfig:
    """The effective safety settings of ``session``: the device's, tightened by the
    session's own (every field set)."""
    return over((device or current()).safety, session.safety)

"""The device profile's ``plant`` section: which plant a session drives, and for servo
drives over CANopen, the bus, each joint's node and its units.

``{"kind": "simulated"}`` (the default) is the project's own simulation;
``{"kind": "canopen", "bus": {...}, "joints": [shoulder, elbow], ...}`` is one CiA 402
drive per joint (:mod:`rehab_app.drives.master`). The bus is ``{"interface": "hub",
"host": "127.0.0.1", "port": 29536}`` (this machine's CAN hub,
:mod:`rehab_app.drives.bus`; ``rehab-app drive-sim`` serves one) or ``{"interface":
"socketcan", "channel": "can0"}`` (a CAN adapter of this machine, for a real drive).
This module imports neither python-can nor canopen: the profile loads without them.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from rehab_app.drives.cia402 import JointUnits

DEFAULT_PORT = 29536
"""The CAN hub's TCP port unless the profile says otherwise."""

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class SimulatedPlant(BaseModel):
    """The project's own simulated arm."""

    model_config = _STRICT
    kind: Literal["simulated"] = "simulated"


class HubBusConfig(BaseModel):
    """This machine's CAN hub (loopback only; see :mod:`rehab_app.drives.bus`)."""

    model_config = _STRICT
    interface: Literal["hub"]
    host: str = Field("127.0.0.1", min_length=1, max_length=253)
    port: int = Field(DEFAULT_PORT, ge=1, le=65535)
    channel: str = Field("rehab0", min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_.-]+$")


class SocketcanBusConfig(BaseModel):
    """A Linux SocketCAN interface (``can0``): a real CAN adapter and drives."""

    model_config = _STRICT
    interface: Literal["socketcan"]
    channel: str = Field(min_length=1, max_length=15, pattern=r"^[A-Za-z0-9_.-]+$")


class JointDrive(BaseModel):
    """One joint's CiA 402 drive: its node and units (see :class:`JointUnits`)."""

    model_config = _STRICT
    node_id: int = Field(ge=1, le=127)
    counts_per_revolution: int = Field(ge=1, le=1 << 24)
    gear_ratio: float = Field(gt=0.0, le=10000.0)
    rated_torque_nm: float = Field(gt=0.0, le=1000.0)

    @property
    def units(self) -> JointUnits:
        return JointUnits(self.counts_per_revolution, self.gear_ratio, self.rated_torque_nm)


class CanopenPlant(BaseModel):
    """CiA 402 drives over CANopen, one per joint (shoulder, elbow).

    ``heartbeat_ms`` is each drive's producer heartbeat time (0x1017); a drive silent
    for three of them is lost. ``pdo_missing_cycles`` is how many SYNC cycles in a row
    may pass without a drive's TPDOs before that is a fault; ``pdo_timeout_ms`` how long
    one cycle waits for them.
    """

    model_config = _STRICT
    kind: Literal["canopen"]
    bus: Annotated[HubBusConfig | SocketcanBusConfig, Field(discriminator="interface")]
    joints: tuple[JointDrive, JointDrive]
    heartbeat_ms: int = Field(100, ge=10, le=10000)
    pdo_missing_cycles: int = Field(5, ge=1, le=1000)
    pdo_timeout_ms: float = Field(50.0, gt=0.0, le=10000.0)
    sdo_timeout_s: float = Field(2.0, gt=0.0, le=60.0)
    bring_up_timeout_s: float = Field(10.0, gt=0.0, le=600.0)

    @model_validator(mode="after")
    def _distinct_nodes(self) -> CanopenPlant:
        ids = [j.node_id for j in self.joints]
        if len(set(ids)) != len(ids):
            raise ValueError(f"joints[].node_id must differ from joint to joint, got {ids}")
        return self

    @property
    def node_ids(self) -> tuple[int, ...]:
        return tuple(j.node_id for j in self.joints)


PlantConfig = Annotated[SimulatedPlant | CanopenPlant, Field(discriminator="kind")]

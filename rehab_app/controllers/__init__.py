"""Controllers, selected by name; each is a configuration (gains, and for the model-based
ones the mass error of their nominal model) of a compiled law.

=================== ==========================================================
name                controller
=================== ==========================================================
``aitsmc``          AITSMC with the robust adaptation law (the default)
``aitsmc-paper``    AITSMC with the paper's eq. (36) (``adaptation`` selects E3
                    corrected ``"paper"`` or as printed ``"paper-literal"``)
``itsm``            non-adaptive ITSM of Theorem 1 on the nominal model
``pd-gravity``      PD + nominal gravity compensation
``computed-torque`` computed torque on the nominal model
``smc``             conventional linear-surface sliding mode on the nominal model
=================== ==========================================================
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from rehab_app.controllers.aitsmc import AitsmcGains, PaperAitsmcGains
from rehab_app.controllers.base import GainInfo, Gains, gain
from rehab_app.controllers.baselines import ComputedTorqueGains, PdGravityGains, SmcGains
from rehab_app.controllers.itsm import ItsmGains, SurfaceGains

Mismatch = Annotated[float, gain(
    "Nominal model mass error (0–0.9)", step=0.05, ge=0.0, le=0.9,
    description="Relative mass error of the model this controller is given")]


class _Config(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    @property
    def mismatch(self) -> float:
        """Mass error of the nominal model this controller is given (0: it has none)."""
        return 0.0


class AitsmcConfig(_Config):
    name: Literal["aitsmc"] = "aitsmc"
    gains: AitsmcGains = AitsmcGains()


class AitsmcPaperConfig(_Config):
    name: Literal["aitsmc-paper"] = "aitsmc-paper"
    gains: PaperAitsmcGains = PaperAitsmcGains()


class _NominalConfig(_Config):
    nominal_mismatch: Mismatch = 0.2

    @property
    def mismatch(self) -> float:
        return self.nominal_mismatch


class ItsmConfig(_NominalConfig):
    name: Literal["itsm"] = "itsm"
    gains: ItsmGains = ItsmGains()


class PdGravityConfig(_NominalConfig):
    name: Literal["pd-gravity"] = "pd-gravity"
    gains: PdGravityGains = PdGravityGains()


class ComputedTorqueConfig(_NominalConfig):
    name: Literal["computed-torque"] = "computed-torque"
    gains: ComputedTorqueGains = ComputedTorqueGains()


class SmcConfig(_NominalConfig):
    name: Literal["smc"] = "smc"
    gains: SmcGains = SmcGains()


ControllerConfig = Annotated[
    AitsmcConfig | AitsmcPaperConfig | ItsmConfig | PdGravityConfig | ComputedTorqueConfig
    | SmcConfig,
    Field(discriminator="name"),
]

CONFIGS: dict[str, type[_Config]] = {
    "aitsmc": AitsmcConfig,
    "aitsmc-paper": AitsmcPaperConfig,
    "itsm": ItsmConfig,
    "pd-gravity": PdGravityConfig,
    "computed-torque": ComputedTorqueConfig,
    "smc": SmcConfig,
}
CONTROLLER_NAMES: tuple[str, ...] = tuple(CONFIGS)


def default_config(name: str) -> _Config:
    """The default configuration of controller ``name`` (see each gains model)."""
    if name not in CONFIGS:
        from rehab_app.errors import UnknownNameError

        raise UnknownNameError("controller.name", name, CONTROLLER_NAMES)
    return CONFIGS[name]()


def gains_type(name: str) -> type[Gains]:
    """The gains model of controller ``name``."""
    return CONFIGS[name].model_fields["gains"].annotation  # type: ignore[return-value]


__all__ = [
    "CONFIGS",
    "CONTROLLER_NAMES",
    "AitsmcConfig",
    "AitsmcGains",
    "AitsmcPaperConfig",
    "ComputedTorqueConfig",
    "ComputedTorqueGains",
    "ControllerConfig",
    "GainInfo",
    "Gains",
    "ItsmConfig",
    "ItsmGains",
    "PaperAitsmcGains",
    "PdGravityConfig",
    "PdGravityGains",
    "SmcConfig",
    "SmcGains",
    "SurfaceGains",
    "default_config",
    "gain",
    "gains_type",
]

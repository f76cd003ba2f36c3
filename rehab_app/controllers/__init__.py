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

A controller is one configuration class: its ``name``, its gains model (whose fields
declare what an interface shows, see :mod:`rehab_app.controllers.base`, and whose
``write_record`` fills the compiled law's record), the ``law`` it runs
(:mod:`rehab_app.controllers.laws`), a one-line ``summary`` and the gains tuning searches
(``tuning``; empty: not tuned). :data:`CONFIGS` lists them; the engine, tuning, the CLI
and the dashboard read it, so a new controller is a new class here (plus its union member
below, which a test keeps in step).
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from rehab_app.controllers import laws
from rehab_app.controllers.aitsmc import AitsmcGains, PaperAitsmcGains
from rehab_app.controllers.base import Dimension, GainInfo, Gains, gain
from rehab_app.controllers.baselines import ComputedTorqueGains, PdGravityGains, SmcGains
from rehab_app.controllers.itsm import ItsmGains, SurfaceGains

Mismatch = Annotated[float, gain(
    "Nominal model mass error (0–0.9)", step=0.05, ge=0.0, le=0.9,
    description="Relative mass error of the model this controller is given")]


SAMPLING_MARGIN_MAX = 1.8
"""The largest κ tuning tries for the robust AITSMC: 10 % below the sampled loop's limit."""

_SURFACE = (Dimension("alpha", 1.0, 40.0), Dimension("beta", 0.5, 200.0))


class ControllerBase(BaseModel):
    """A controller: see the module docstring."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    name: str
    gains: Gains
    law: ClassVar[int]
    """The compiled law it runs (a :mod:`rehab_app.controllers.laws` code)."""
    summary: ClassVar[str]
    """What it is, in one line (``rehab-app run --help``, the README's table)."""
    tuning: ClassVar[tuple[Dimension, ...]] = ()
    """The gains ``rehab-app tune`` searches, with their ranges (empty: not tuned)."""

    @property
    def mismatch(self) -> float:
        """Mass error of the nominal model this controller is given (0: it has none)."""
        return 0.0


class AitsmcConfig(ControllerBase):
    name: Literal["aitsmc"] = "aitsmc"
    gains: AitsmcGains = AitsmcGains()
    law = laws.AITSMC
    summary = "AITSMC, robust adaptation (default)"
    tuning = (*_SURFACE, Dimension("sampling_margin", 0.5, SAMPLING_MARGIN_MAX, log=False),
              Dimension("gamma_theta", 1.0, 100.0), Dimension("gamma_H", 1.0, 100.0))


class AitsmcPaperConfig(ControllerBase):
    """Kept for reproduction: its own law and gains are the paper's, so it is not tuned."""

    name: Literal["aitsmc-paper"] = "aitsmc-paper"
    gains: PaperAitsmcGains = PaperAitsmcGains()
    law = laws.AITSMC
    summary = "AITSMC, the paper's eq. (36)"


class _NominalConfig(ControllerBase):
    nominal_mismatch: Mismatch = 0.2

    @property
    def mismatch(self) -> float:
        return self.nominal_mismatch


class ItsmConfig(_NominalConfig):
    name: Literal["itsm"] = "itsm"
    gains: ItsmGains = ItsmGains()
    law = laws.ITSM
    summary = "non-adaptive ITSM of Theorem 1, nominal model"
    tuning = (*_SURFACE, Dimension("epsilon", 0.01, 1.0))


class PdGravityConfig(_NominalConfig):
    name: Literal["pd-gravity"] = "pd-gravity"
    gains: PdGravityGains = PdGravityGains()
    law = laws.PD_GRAVITY
    summary = "PD + nominal gravity compensation"
    tuning = (Dimension("kp_nm_per_rad", 20.0, 600.0), Dimension("kd_nms_per_rad", 1.0, 40.0))


class ComputedTorqueConfig(_NominalConfig):
    name: Literal["computed-torque"] = "computed-torque"
    gains: ComputedTorqueGains = ComputedTorqueGains()
    law = laws.COMPUTED_TORQUE
    summary = "computed torque on the nominal model"
    tuning = (Dimension("natural_frequency_rad_s", 2.0, 40.0),
              Dimension("damping_ratio", 0.5, 2.0, log=False))


class SmcConfig(_NominalConfig):
    name: Literal["smc"] = "smc"
    gains: SmcGains = SmcGains()
    law = laws.SMC
    summary = "linear-surface sliding mode with a boundary layer, nominal model"
    tuning = (Dimension("lambda_per_s", 1.0, 40.0), Dimension("switching_nm", 0.5, 20.0),
              Dimension("boundary_layer_rad_s", 0.005, 0.5))


ControllerConfig = Annotated[
    AitsmcConfig | AitsmcPaperConfig | ItsmConfig | PdGravityConfig | ComputedTorqueConfig
    | SmcConfig,
    Field(discriminator="name"),
]

CONFIGS: dict[str, type[ControllerBase]] = {
    config.model_fields["name"].default: config
    for config in (AitsmcConfig, AitsmcPaperConfig, ItsmConfig, PdGravityConfig,
                   ComputedTorqueConfig, SmcConfig)
}
"""Every controller by name, the default first."""
CONTROLLER_NAMES: tuple[str, ...] = tuple(CONFIGS)


def default_config(name: str) -> ControllerBase:
    """The default configuration of controller ``name`` (see each gains model)."""
    if name not in CONFIGS:
        from rehab_app.errors import UnknownNameError

        raise UnknownNameError("controller.name", name, CONTROLLER_NAMES)
    return CONFIGS[name]()  # type: ignore[call-arg]  # each class defaults name and gains


def gains_type(name: str) -> type[Gains]:
    """The gains model of controller ``name``."""
    return gains_of(CONFIGS[name])


def gains_of(controller: ControllerBase | type[ControllerBase]) -> type[Gains]:
    """The gains model of a controller (its class or a configuration)."""
    cls = controller if isinstance(controller, type) else type(controller)
    return cls.model_fields["gains"].annotation  # type: ignore[return-value]


__all__ = [
    "CONFIGS",
    "CONTROLLER_NAMES",
    "AitsmcConfig",
    "AitsmcGains",
    "AitsmcPaperConfig",
    "ComputedTorqueConfig",
    "ComputedTorqueGains",
    "ControllerBase",
    "ControllerConfig",
    "Dimension",
    "GainInfo",
    "Gains",
    "ItsmConfig",
    "ItsmGains",
    "PaperAitsmcGains",
    "PdGravityConfig",
    "PdGravityGains",
    "SAMPLING_MARGIN_MAX",
    "SmcConfig",
    "SmcGains",
    "SurfaceGains",
    "default_config",
    "gain",
    "gains_of",
    "gains_type",
]

"""What every controller's configuration shares: immutable, validated gains, each
declared once with what a user interface shows of it.

The laws themselves are compiled kernels (:mod:`rehab_app.engine.kernels.controllers`);
these pydantic models are their public configuration (session files, the dashboard).
A gain's field carries its bounds (``ge``/``gt``/``le``/``lt``), its ``title`` (the
paper's symbol, as an input's label), its ``description`` (an input's tooltip) and, in
``json_schema_extra``, its ``unit`` and the ``step`` of a number input: :func:`gain`
builds such a field and :class:`GainInfo` reads it back, so that the dashboard's inputs
are made from the models and a new gain needs no other declaration.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Annotated, Any, TypedDict, Unpack

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from pydantic.fields import FieldInfo
from pydantic.json_schema import JsonDict

from rehab_app.exoskeleton import JOINT_NAMES

PositiveGain = Annotated[float, Field(gt=0.0, le=1e6)]
NonNegativeGain = Annotated[float, Field(ge=0.0, le=1e6)]
JointGain = PositiveGain | tuple[PositiveGain, PositiveGain]
"""One gain for both joints, or ``[shoulder, elbow]``."""


class Bounds(TypedDict, total=False):
    """The bounds of a gain that pydantic checks."""

    ge: float
    gt: float
    le: float
    lt: float


def gain(title: str, *, unit: str | None = None, step: float | None = None,
         description: str | None = None, **bounds: Unpack[Bounds]) -> Any:
    """A gain's field without its default (``Annotated[float, gain(...)] = 0.1``, so that
    a subclass can change the default and keep the rest).

    Args:
        title: The gain's name as a user sees it (``"ε boundary layer"``), without the
            unit and without "(shoulder; elbow)", which an interface adds.
        unit: Its unit (``"rad/s"``), ``None`` for a pure number.
        step: The increment of a number input (it also fixes the decimals one types).
        description: One sentence on what it does (a tooltip).
        bounds: ``ge``, ``gt``, ``le``, ``lt``, checked by pydantic.
    """
    extra: JsonDict = {key: value for key, value in (("unit", unit), ("step", step))
                       if value is not None}
    return Field(title=title, description=description, json_schema_extra=extra or None,
                 **bounds)


@dataclasses.dataclass(frozen=True)
class GainInfo:
    """What :func:`gain` declared of a field (a field declared otherwise: its name as the
    title, no unit, no step)."""

    title: str
    unit: str | None = None
    step: float | None = None
    description: str | None = None

    @classmethod
    def of(cls, name: str, info: FieldInfo) -> GainInfo:
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        step = extra.get("step")
        unit = extra.get("unit")
        return cls(info.title or name, str(unit) if unit is not None else None,
                   float(step) if isinstance(step, int | float) else None, info.description)


class Gains(BaseModel):
    """Base of every controller's gains: immutable, no unknown fields, no NaN/inf."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    def write_record(self, rec: np.void, dt_s: float) -> None:
        """Write these gains into the law's record (a
        :data:`~rehab_app.engine.kernels.controllers.CONTROLLER` record; SI units, the
        derived values the law needs every step computed once here). Used at the start and
        for live gain changes: the law's state is elsewhere."""
        raise NotImplementedError(f"{type(self).__name__} does not say how its law reads it")


def per_joint(value: float | tuple[float, ...], n: int = len(JOINT_NAMES)) -> np.ndarray:
    """``value`` (one for all, or one each) broadcast to shape ``(n,)``."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()


@dataclasses.dataclass(frozen=True)
class Dimension:
    """A gain searched by tuning (both joints alike): its range and whether it is searched
    in log."""

    name: str
    low: float
    high: float
    log: bool = True

    def value(self, u: float) -> float:
        """The gain at ``u`` in [0, 1], to 4 significant digits (gains a person can read)."""
        if self.log:
            v = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            v = self.low + u * (self.high - self.low)
        return min(max(float(f"{v:.4g}"), self.low), self.high)

    def unit(self, value: float) -> float:
        if self.log:
            return (math.log(value) - math.log(self.low)) / (math.log(self.high)
                                                              - math.log(self.low))
        return (value - self.low) / (self.high - self.low)

"""Commands to the arms of a running batch: what the operator (or a script) asks of an
arm, queued from any thread and applied between two chunks of steps, where the kernels
read them at the next step (:mod:`rehab_app.engine.kernels.control`)."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import numpy as np

from rehab_app.engine.arms import ArmBook
from rehab_app.engine.kernels import batch as codes
from rehab_app.engine.model import controller_gains
from rehab_app.engine.results import Event, Status


class Kind(enum.Enum):
    """What a command asks (its value names its event)."""

    PAUSE = "pause"
    RESUME = "resume"
    STOP = "stop"
    ESTOP = "emergency stop"
    FAULT = "fault"
    GAINS = "gains"
    NOTE = "note"


@dataclasses.dataclass(frozen=True)
class Command:
    """A command to arm ``arm``.

    ``arg`` is the reason of a stop or a fault, the new gains (a pydantic model), or a
    note's ``(kind, detail)``; ``source`` is who asked.
    """

    kind: Kind
    arm: int
    arg: Any = None
    source: str = ""


_STOP_REQUESTS = {Kind.FAULT: codes.FAULT_STOP, Kind.ESTOP: codes.EMERGENCY_STOP,
                  Kind.STOP: codes.STOP}


def apply(command: Command, book: ArmBook, data: np.ndarray, model: np.ndarray) -> None:
    """Write ``command`` into its arm's records (``data``: the batch's state, ``model``:
    its constants) and note it in the arm's ``book``; nothing for an arm that has ended.

    A fault outranks an emergency stop, which outranks a Stop, in the same chunk."""
    i, kind, arg = command.arm, command.kind, command.arg
    if Status.of(data["status"][i]).finished:
        return
    t = int(data["k"][i]) * book.dt_s
    if kind in _STOP_REQUESTS:
        request = _STOP_REQUESTS[kind]
        if request >= data["stop_request"][i]:
            data["stop_request"][i] = request
            book.stop_reason = arg
    elif kind is Kind.PAUSE:
        data["pause_request"][i] = codes.PAUSE
    elif kind is Kind.RESUME:
        data["pause_request"][i] = codes.RESUME
    elif kind is Kind.GAINS:
        controller_gains(model["controller"][i], book.session.controller, arg, book.dt_s)
        arg = arg.model_dump_json()
    elif kind is Kind.NOTE:
        note_kind, detail = arg
        book.events.append(Event(t, note_kind, detail, command.source))
        return
    book.events.append(Event(t, kind.value, arg or "", command.source))

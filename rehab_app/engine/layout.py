"""The sample row: one definition of the columns every step records.

Each step of a session records one row: time and protocol time, the reference and the
arm's state per joint, the torques, the controller's telemetry and the mode. The recorder
(CSV header and rows), the metrics, the live plots and the report all read columns
through :data:`LAYOUT` by name; the compiled step writes them through the index constants
below, which are derived from the same list. Nothing else knows the order.

Units are SI (rad, rad/s, N·m, s); angles become degrees only at the human edges.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rehab_app.exoskeleton import JOINT_NAMES


@dataclasses.dataclass(frozen=True)
class Quantity:
    """One recorded quantity: a single column, or one column per joint.

    Attributes:
        name: Column name (per-joint columns are ``<name>_<joint>``).
        unit: SI unit, or ``""`` for a code.
        description: What it is, for the CSV reader and the report.
        per_joint: One column per joint (in :data:`JOINT_NAMES` order) or one in all.
    """

    name: str
    unit: str
    description: str
    per_joint: bool = True

    def columns(self) -> tuple[str, ...]:
        if not self.per_joint:
            return (self.name,)
        return tuple(f"{self.name}_{joint}" for joint in JOINT_NAMES)


QUANTITIES: tuple[Quantity, ...] = (
    Quantity("t", "s", "time since the session started", per_joint=False),
    Quantity("t_protocol", "s", "protocol time: the time of the reference; it slows to a "
             "halt and stands still while the session is paused", per_joint=False),
    Quantity("q_d", "rad", "desired joint angle (during a safe stop: the stop's target)"),
    Quantity("q", "rad", "joint angle (the simulated truth)"),
    Quantity("dq_d", "rad/s", "desired joint speed"),
    Quantity("dq", "rad/s", "joint speed (the simulated truth)"),
    Quantity("u", "N·m", "torque the drives applied (after the supervisor's limits)"),
    Quantity("s", "rad/s", "sliding variable of the controller (NaN if it has none)"),
    Quantity("switching_gain", "N·m", "gain of the switching term (NaN if none)",
             per_joint=False),
    Quantity("tau_hum", "N·m", "the patient's torque on the joint"),
    Quantity("tau_ext", "N·m", "external torques and the mechanical end stops"),
    Quantity("mode", "", "0 while the protocol runs (and while a pause slows it down or "
             "a resume speeds it up), 1 during a safe stop, 2 while paused and held "
             "(protocol time stands still)", per_joint=False),
)


class SampleLayout:
    """Column names, units and positions of a sample row (see the module docstring)."""

    def __init__(self, quantities: tuple[Quantity, ...]) -> None:
        self.quantities = quantities
        self.columns: tuple[str, ...] = tuple(c for q in quantities for c in q.columns())
        self.width = len(self.columns)
        self._index = {name: i for i, name in enumerate(self.columns)}
        self._first: dict[str, int] = {}
        for quantity in quantities:
            self._first[quantity.name] = self._index[quantity.columns()[0]]
        self._by_name = {q.name: q for q in quantities}

    def index(self, column: str) -> int:
        """Position of one column (``"q_elbow"``, ``"t"``)."""
        return self._index[column]

    def first(self, quantity: str) -> int:
        """Position of a quantity's first column (its shoulder column if per joint)."""
        return self._first[quantity]

    def span(self, quantity: str) -> slice:
        """Columns of one quantity: ``rows[..., LAYOUT.span("q")]`` has shape ``(…, 2)``
        for a per-joint quantity."""
        first = self._first[quantity]
        return slice(first, first + len(self._by_name[quantity].columns()))

    def of(self, rows: np.ndarray, quantity: str) -> np.ndarray:
        """The columns of ``quantity`` in ``rows`` (a view): ``(…, n_joints)`` for a
        per-joint quantity, ``(…,)`` otherwise."""
        if self._by_name[quantity].per_joint:
            return rows[..., self.span(quantity)]
        return rows[..., self._first[quantity]]

    def unit(self, column: str) -> str:
        for quantity in self.quantities:
            if column in quantity.columns():
                return quantity.unit
        raise KeyError(column)

    def header(self) -> str:
        """The CSV header line (with its newline)."""
        return ",".join(self.columns) + "\n"


LAYOUT = SampleLayout(QUANTITIES)
"""The sample layout of every record written by this version."""

WIDTH = LAYOUT.width

# Positions for the compiled step (compile-time constants there).
T = LAYOUT.first("t")
T_PROTOCOL = LAYOUT.first("t_protocol")
Q_D = LAYOUT.first("q_d")
Q = LAYOUT.first("q")
DQ_D = LAYOUT.first("dq_d")
DQ = LAYOUT.first("dq")
U = LAYOUT.first("u")
S = LAYOUT.first("s")
SWITCHING_GAIN = LAYOUT.first("switching_gain")
TAU_HUM = LAYOUT.first("tau_hum")
TAU_EXT = LAYOUT.first("tau_ext")
MODE = LAYOUT.first("mode")

MODE_RUNNING, MODE_SAFE_STOP, MODE_PAUSED = 0.0, 1.0, 2.0
"""Values of the ``mode`` column."""

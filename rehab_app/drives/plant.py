"""The :class:`~rehab_app.engine.plant.Plant` of an arm driven by CiA 402 drives over
CANopen: ``SessionRunner(session, plant=CanopenArms(session, plant_config))``.

Each step is one SYNC cycle of :class:`rehab_app.drives.master.DriveMaster`: SYNC and
the drives' TPDOs (the measurement), the compiled control half of a step
(:mod:`rehab_app.drives.kernels`), RPDO1 with the torque. :meth:`CanopenArms.reset`
joins the bus and brings the drives up (nothing moves before every drive reports
Operation enabled, with the arm at the session's start posture). The loop, the
supervisor, the safe stop and the end of a run (only at rest) are the engine's, as for
the simulation; :meth:`CanopenArms.record_fields` gives the run's record the bus's timing.

A device fault (:class:`rehab_app.drives.faults.DriveFault`) is handed to
:attr:`CanopenArms.on_fault` — :meth:`CanopenArms.attach` makes it the runner's fault
(emergency stop for the device's e-stop button), its reason the fault's — and
:meth:`~CanopenArms.advance` returns at once so that the runner acts on it. A fault that
leaves the drives unreliable (``urgent``: gone, faulted, disabled) quick-stops and
disables them at once, and the arm ends as a fault at the next step, the runner's
reason recorded; the device's e-stop button starts the engine's emergency safe stop,
run over the bus. Once the arm has ended the drives are quick-stopped and disabled.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from rehab_app.drives import faults, kernels
from rehab_app.drives.config import CanopenPlant
from rehab_app.drives.faults import DriveError, DriveFault
from rehab_app.drives.master import DriveMaster
from rehab_app.engine.kernels import plant as pk
from rehab_app.engine.kernels.batch import FAULT
from rehab_app.engine.layout import WIDTH
from rehab_app.engine.plant import MAX_CHUNK, SimulatedArms
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.protocols import Session

if TYPE_CHECKING:
    from rehab_app.engine.runner import Runner


START_POSTURE_TOLERANCE_DEG = 2.0
"""How far from the session's start posture the drives may find the arm: the reference
starts there, and a larger step would be a jump of the controller's torque."""


class CanopenArms:
    """One arm on CiA 402 drives (see the module docstring).

    Args:
        session: The session (its reference, controller, supervisor limits).
        plant: The device profile's CANopen section.
        master: The drives' master (default: one on ``plant.bus``, joined by :meth:`reset`).
    """

    n_arms = 1
    realtime_critical = True

    def __init__(self, session: Session, plant: CanopenPlant,
                 master: DriveMaster | None = None) -> None:
        # The engine's own arm record and state (reference, controller, supervisor):
        # built and reset by the simulation's code; its dynamics are not used here.
        self._records = SimulatedArms([session])
        self.model, self.data = self._records.model, self._records.data
        self.dt_s = self._records.dt_s
        self._plant = plant
        self._master = master
        self.on_fault: Callable[[DriveFault], None] | None = None
        self.fault: DriveFault | None = None
        self.round_trips_s: list[float] = []
        """SYNC → TPDOs received → RPDO sent, per cycle."""
        self.late_cycles = 0
        """Cycles whose TPDOs did not all arrive within ``pdo_timeout_ms``."""
        self._x = np.zeros((pk.ROWS, 2))
        self._q = np.zeros(2)
        self._dq = np.zeros(2)
        self._disabled = False

    @property
    def master(self) -> DriveMaster:
        """The drives' master, on ``plant.bus`` (joined at the first :meth:`reset`: a bus
        that does not answer is then the run's reason for not starting)."""
        if self._master is None:
            self._master = DriveMaster(self._plant)
        return self._master

    def attach(self, runner: Runner) -> None:
        """Device faults become ``runner``'s: the e-stop button an emergency stop, every
        other one a fault, each with its named reason."""
        def hand_on(fault: DriveFault) -> None:
            if fault.urgent:
                runner.fault(fault.reason)
            else:
                runner.emergency_stop(fault.reason)
        self.on_fault = hand_on

    def reset(self) -> None:
        """Bring the drives up; refused (:class:`DriveError`, the drives disabled again)
        if the arm is not at the session's start posture: its reference starts there."""
        self._records.reset()
        self.fault = None
        self._disabled = False
        self.round_trips_s.clear()
        self.late_cycles = 0
        feedback = self.master.start()
        start = self._records.true_state()[0][0]
        off = np.degrees(np.abs(feedback.q_rad - start))
        if not (off <= START_POSTURE_TOLERANCE_DEG).all():
            self._stop_drives()
            at = ", ".join(f"{name} {a:.1f}° (starts at {b:.1f}°)" for name, a, b in zip(
                JOINT_NAMES, np.degrees(feedback.q_rad), np.degrees(start), strict=True))
            raise DriveError(DriveFault(
                faults.BRING_UP, f"the arm is not at the session's start posture: {at}; "
                f"bring it there, within {START_POSTURE_TOLERANCE_DEG:g}°, then start"))
        self._q, self._dq = feedback.q_rad, feedback.dq_rad_s

    def advance(self, steps: int, block: np.ndarray) -> int:
        if not 0 < steps <= MAX_CHUNK:
            raise ValueError(f"steps must be in [1, {MAX_CHUNK}], got {steps}")
        master, data = self.master, self.data
        for r in range(steps):
            if self.fault is not None and self.fault.urgent:
                return self._end_at_fault(block, r)
            feedback = master.sync()
            self.late_cycles += not feedback.complete
            self._q, self._dq = feedback.q_rad, feedback.dq_rad_s
            kernels.begin(self.model, data, self._x, self._q, self._dq, block[r, 0])
            if not self._disabled:
                master.command(data["u_applied"][0])
                self.round_trips_s.append(master.round_trip_s)
            ended = kernels.finish(self.model, data, self._x, block[r, 0])
            if ended:
                self._stop_drives()
                return r + 1
            if feedback.fault is not None and self.fault is None:
                self.fault = feedback.fault
                if feedback.fault.urgent:
                    self._stop_drives()
                if self.on_fault is not None:
                    self.on_fault(feedback.fault)
                return r + 1
        return steps

    def _end_at_fault(self, block: np.ndarray, r: int) -> int:
        """After a fault that leaves the drives unreliable (they are quick-stopped and
        disabled): one last step, with the runner's fault request applied, ends the arm
        as a fault — the bus can no longer control it."""
        kernels.begin(self.model, self.data, self._x, self._q, self._dq, block[r, 0])
        self.data["ending"][0] = FAULT
        kernels.finish(self.model, self.data, self._x, block[r, 0])
        return r + 1

    def _stop_drives(self) -> None:
        if not self._disabled:
            self._disabled = True
            self.master.stop()

    def bus_timing(self) -> dict[str, float]:
        """The bus round trip of the run so far, s (median, 95th percentile, largest),
        its cycles and its late cycles."""
        trips = np.asarray(self.round_trips_s)
        if trips.size == 0:
            return {"cycles": 0.0, "late_cycles": float(self.late_cycles)}
        return {"cycles": float(trips.size), "late_cycles": float(self.late_cycles),
                "round_trip_median_s": float(np.median(trips)),
                "round_trip_p95_s": float(np.percentile(trips, 95)),
                "round_trip_max_s": float(trips.max())}

    def record_fields(self) -> dict[str, Any]:
        """``bus``: :meth:`bus_timing`, for the run's ``metrics.json``."""
        return {"bus": self.bus_timing()}

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        """What the drives reported last (the truth is on the device's side)."""
        return self._q.reshape(1, 2).copy(), self._dq.reshape(1, 2).copy()

    def new_block(self, rows: int = MAX_CHUNK) -> np.ndarray:
        return np.zeros((rows, 1, WIDTH))

    def close(self) -> None:
        if self._master is not None:
            self._master.close()



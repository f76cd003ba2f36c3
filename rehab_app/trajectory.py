"""The reference trajectories of a protocol, for the engine and for validation.

The maths is the compiled :mod:`rehab_app.engine.kernels.reference` (its docstring gives
it); this module builds its record from a :class:`rehab_app.protocols.Protocol` and
answers questions about the whole trajectory — the peak speed and acceleration of each
joint — in time independent of the protocol's length: the cycles repeat, so the peaks
are those of the smooth start, one cycle and the smooth end.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import TYPE_CHECKING

import numpy as np

from rehab_app.engine.jit import records
from rehab_app.engine.kernels.reference import REFERENCE, sample_reference
from rehab_app.exoskeleton import JOINT_NAMES

if TYPE_CHECKING:
    from rehab_app.protocols import Protocol

POINTS_PER_PERIOD = 4000
"""Sampling of the smooth start and end for the peaks: a period in 4000 points (each move
of a cycle with holds in 2000) puts a sampled peak within about 1e-6 of the true one."""


def reference_record(protocol: Protocol) -> np.ndarray:
    """The protocol as the reference kernel reads it (a record array of one)."""
    rec = np.zeros(1, REFERENCE)
    r = rec[0]
    r["q0"] = np.radians(protocol.start_posture_deg.array_deg())
    for j, motion in enumerate(protocol.motions()):
        if motion is None:
            continue
        r["moves"][j] = True
        r["a"][j], r["b"][j] = np.radians(motion.range_deg)
        r["period_s"][j] = motion.period_s
        r["hold_s"][j] = motion.hold_s
        r["active_s"][j] = motion.active_s
        r["ramp_s"][j] = motion.ramp_s
    return rec


def sample(protocol: Protocol, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(q_d, q̇_d, q̈_d)`` at protocol times ``t``, each of shape ``(len(t), 2)``, rad."""
    times = np.ascontiguousarray(t, dtype=float).reshape(-1)
    out = np.empty((times.size, 3, len(JOINT_NAMES)))
    sample_reference(records(reference_record(protocol))[0], times, out)
    return out[:, 0], out[:, 1], out[:, 2]


@dataclasses.dataclass(frozen=True)
class Peaks:
    """Largest ``|q̇_d|`` and ``|q̈_d|`` of each joint over the whole protocol."""

    speed_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray


def cycle_peaks(a_rad: float, b_rad: float, period_s: float, hold_s: float):
    """Peak ``|q̇|`` and ``|q̈|`` of the un-ramped cycle, in closed form: the sinusoid's
    ``Aω`` and ``Aω²`` (``A = |b − a|/2``, ``ω = 2π/T``), or each cycloidal move's
    ``2Δ/h`` and ``2πΔ/h²`` (``Δ = |b − a|``, ``h = T/2``)."""
    if hold_s == 0.0:
        amplitude, omega = 0.5 * abs(b_rad - a_rad), 2.0 * math.pi / period_s
        return amplitude * omega, amplitude * omega * omega
    delta, half = abs(b_rad - a_rad), 0.5 * period_s
    return 2.0 * delta / half, 2.0 * math.pi * delta / (half * half)


@functools.lru_cache(maxsize=256)
def peaks(protocol: Protocol) -> Peaks:
    """The peak speed and acceleration of each joint over the whole protocol (cached:
    protocols are immutable, and a sweep checks the same one for every run).

    Between the smooth start and end the reference is the cycle itself, whose peaks are
    exact (:func:`cycle_peaks`); the start and end (at most ``ramp_s`` each) are sampled.
    The cost depends on the ramp and the period, not on the number of repetitions.
    """
    speed = np.zeros(len(JOINT_NAMES))
    accel = np.zeros(len(JOINT_NAMES))
    for j, motion in enumerate(protocol.motions()):
        if motion is None:
            continue
        spacing = motion.period_s / POINTS_PER_PERIOD
        ramp, active = motion.ramp_s, motion.active_s
        n = math.ceil(ramp / spacing) + 1
        sections = [np.linspace(0.0, ramp, n), np.linspace(active - ramp, active, n)]
        steady = active - 2.0 * ramp
        if steady >= motion.cycle_s:
            a, b = np.radians(motion.range_deg)
            speed[j], accel[j] = cycle_peaks(a, b, motion.period_s, motion.hold_s)
        elif steady > 0.0:  # less than a cycle between the ramps: sample it
            sections.append(np.linspace(ramp, active - ramp, math.ceil(steady / spacing) + 1))
        _, dq, ddq = sample(protocol, np.concatenate(sections))
        speed[j] = max(speed[j], np.abs(dq[:, j]).max())
        accel[j] = max(accel[j], np.abs(ddq[:, j]).max())
    return Peaks(speed, accel)


def repetition(protocol: Protocol, t_s: float) -> tuple[int, int]:
    """``(k, N)``: the repetition under way at protocol time ``t_s`` of the longest motion."""
    lead = max((m for m in protocol.motions() if m is not None), key=lambda m: m.active_s)
    k = min(int(t_s // lead.cycle_s) + 1, lead.repetitions)
    return k, lead.repetitions


def repetitions_done(protocol: Protocol, t_s: float, step_s: float = 0.001) -> list[int | None]:
    """Per joint, the repetitions completed by protocol time ``t_s`` (the time of the last
    sample recorded, one ``step_s`` before the end it stands for); ``None`` for a joint
    that does not move."""
    done: list[int | None] = []
    for motion in protocol.motions():
        if motion is None:
            done.append(None)
            continue
        cycles = int((max(t_s, 0.0) + step_s) / motion.cycle_s + 1e-9)
        done.append(min(cycles, motion.repetitions))
    return done

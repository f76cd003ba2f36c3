"""The simulated arms: a batch of human-exoskeleton arms in one Pinocchio model.

N arms (each its own subject, patient condition, controller and seed) are N independent
shoulder–elbow chains on the universe of one ``pinocchio.Model``, built from each arm's
own model with ``addJoint`` / ``appendBodyToJoint`` (the motors' reflected inertia as
``armature``), so one ``pinocchio.aba`` call per RK4 stage advances all of them (chains
do not interact: it equals per-arm ``aba`` to machine precision). A session is the batch
of one arm.

:meth:`SimulatedArms.advance` runs the fixed-step loop: per step, one compiled kernel
(:mod:`rehab_app.engine.kernels.step`: commands, reference, controller, supervisor, the
patient and the sample row) and three RK4 stage kernels around four ``aba`` calls. The
random numbers (sensor noise, the resisting patient's bursts) are drawn by NumPy from
each arm's seed, ahead of the steps that use them.

A driver for a real exoskeleton would implement the same :class:`Plant` protocol: its
``advance`` reads the sensors, calls :func:`rehab_app.engine.kernels.control.control` and
drives the motors, step by step, and it declares itself ``realtime_critical``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from rehab_app.arm import Arm
from rehab_app.engine.jit import records
from rehab_app.engine.kernels import batch
from rehab_app.engine.kernels import human as hk
from rehab_app.engine.kernels import plant as pk
from rehab_app.engine.kernels import step as sk
from rehab_app.engine.layout import WIDTH
from rehab_app.engine.model import arm_record
from rehab_app.human import Resisting
from rehab_app.protocols import Session

MAX_CHUNK = batch.NOISE_ROWS
"""Most steps one :meth:`SimulatedArms.advance` call may run."""


class Plant(Protocol):
    """What the runner drives: ``n_arms`` arms advanced together at ``dt_s``.

    ``model`` and ``data`` are the arms' constants and state records
    (:data:`rehab_app.engine.kernels.batch.ARM`, ``ARM_STATE``); the runner writes
    commands into ``data`` and gain changes into ``model`` between calls of
    :meth:`advance`, and reads status, faults and metrics from ``data``.
    """

    n_arms: int
    dt_s: float
    realtime_critical: bool
    """Lag behind the wall clock is a fault (real hardware), not a warning (simulation)."""
    model: np.ndarray
    data: np.ndarray

    def reset(self) -> None:
        """Every arm at rest at its start posture, at time 0."""

    def advance(self, steps: int, block: np.ndarray) -> int:
        """Run up to ``steps`` steps (at most :data:`MAX_CHUNK`); arm ``i``'s sample of the
        ``r``-th step goes to ``block[r, i]``. Returns the steps run: fewer if an arm
        ended (the others go on at the next call)."""

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q, q̇)`` of every arm now, shape ``(n_arms, 2)`` each, rad and rad/s."""

    def record_fields(self) -> dict[str, Any]:
        """More fields for every arm's ``metrics.json``: how the plant itself ran (a bus's
        timing, ``bus``), read when an arm ends; none for the simulation."""


def batch_model(arms: Sequence[Arm]) -> pin.Model:
    """One Pinocchio model holding the chains of ``arms`` side by side on the universe."""
    model = pin.Model()
    model.gravity = arms[0].model.gravity
    armature: list[float] = []
    for index, arm in enumerate(arms):
        source = arm.model
        parent = 0
        for j in range(1, source.njoints):
            joint = model.addJoint(parent, source.joints[j], source.jointPlacements[j],
                                   f"{source.names[j]}_{index}")
            model.appendBodyToJoint(joint, source.inertias[j], pin.SE3.Identity())
            parent = joint
        armature.extend(np.asarray(source.armature))
    model.armature[:] = armature
    return model


class SimulatedArms:
    """The :class:`Plant` of N simulated arms (see the module docstring).

    Args:
        sessions: One session per arm (all with the same ``plant.dt_s``).
        arms: Each session's arm (built from its subject if not given).
        realtime_critical: Declare lag a fault (for tests of that path).
    """

    def __init__(self, sessions: Sequence[Session], arms: Sequence[Arm] | None = None,
                 realtime_critical: bool = False) -> None:
        if not sessions:
            raise ValueError("a batch needs at least one session")
        dts = {s.plant.dt_s for s in sessions}
        if len(dts) != 1:
            raise ValueError(f"the sessions of a batch must share one step, got {sorted(dts)}")
        self.sessions = tuple(sessions)
        self.arms = tuple(arms) if arms is not None else tuple(Arm(s.subject) for s in sessions)
        self.n_arms = len(sessions)
        self.dt_s = dts.pop()
        self.realtime_critical = realtime_critical
        # Allocated with the kernels' own record type (not by concatenating records):
        # numba recognises a record type by the identity of its dtype object, and a new
        # one costs a slow type check on every kernel call.
        model = np.zeros(self.n_arms, batch.ARM)
        for i, (session, arm) in enumerate(zip(self.sessions, self.arms, strict=True)):
            model[i] = arm_record(session, arm)[0]
        self.model = records(model)
        self.data = records(np.zeros(self.n_arms, batch.ARM_STATE))
        self.x = np.zeros((pk.ROWS, 2 * self.n_arms))
        for i, arm in enumerate(self.arms):
            exo = arm.exoskeleton
            for j, joint in enumerate(exo.joints):
                c = 2 * i + j
                self.x[pk.VISCOUS, c] = joint.viscous_nms_per_rad
                self.x[pk.COULOMB, c] = joint.coulomb_nm
                self.x[pk.INV_VS, c] = 1.0 / exo.coulomb_smoothing_rad_s
        self.x[pk.H] = self.dt_s
        self.pin_model = batch_model(self.arms)
        self.pin_data = self.pin_model.createData()
        self._noisy = [i for i, s in enumerate(self.sessions)
                       if s.plant.encoder.noise_std_deg > 0.0]
        self._resisting = {i: s.condition for i, s in enumerate(self.sessions)
                           if isinstance(s.condition, Resisting)}  # arm: its condition
        self.reset()

    # -- random numbers -----------------------------------------------------------------------

    def _draw_bursts(self, i: int, start: int) -> None:
        """Fill arm ``i``'s burst buffer from slot ``start`` on, in the order NumPy would
        draw them one burst at a time (interval, length, one amplitude factor per joint)."""
        condition = self._resisting[i]
        rng = self._human_rngs[i]
        low, high = condition.duration_s
        buffer = self.data["human"]["bursts"][i]
        for k in range(start, hk.BURSTS):
            buffer[k, 0] = rng.exponential(condition.mean_interval_s)
            buffer[k, 1] = rng.uniform(low, high)
            for j in range(2):
                buffer[k, 2 + j] = rng.uniform(0.5, 1.0)

    def _refill(self, steps: int) -> None:
        """Random numbers for the next ``steps`` steps of every arm that needs them."""
        for i in self._noisy:
            k = int(self.data["k"][i])
            rows = (k + np.arange(steps)) % batch.NOISE_ROWS
            self.data["noise"][i, rows] = self._sensor_rngs[i].standard_normal((steps, 2))
        # A burst lasts at least 0.05 s: a chunk consumes at most steps·dt/0.05 + 1.
        needed = math.ceil(steps * self.dt_s / 0.05) + 2
        human = self.data["human"]
        for i in self._resisting:
            used = int(human["next_burst"][i])
            if hk.BURSTS - used < needed:
                keep = hk.BURSTS - used
                bursts = human["bursts"][i]
                bursts[:keep] = bursts[used:].copy()
                human["next_burst"][i] = 0
                self._draw_bursts(i, keep)

    # -- the protocol -------------------------------------------------------------------------

    def reset(self) -> None:
        self._sensor_rngs, self._human_rngs = [], []
        for session in self.sessions:
            sensor, human = np.random.default_rng(session.seed).spawn(2)
            self._sensor_rngs.append(sensor)
            self._human_rngs.append(human)
        sk.reset(self.model, self.data, self.x)
        for i in self._resisting:
            self._draw_bursts(i, 0)

    def advance(self, steps: int, block: np.ndarray) -> int:
        if not 0 < steps <= MAX_CHUNK:
            raise ValueError(f"steps must be in [1, {MAX_CHUNK}], got {steps}")
        self._refill(steps)
        model, data, x = self.model, self.data, self.x
        aba, pin_model, pin_data = pin.aba, self.pin_model, self.pin_data
        q_in, v_in, tau_in = x[pk.Q_IN], x[pk.V_IN], x[pk.TAU_IN]
        world = pin.Convention.WORLD  # the same result, faster than the default here
        stage = sk.rk4_stage
        sk.begin(model, data, x, block, 0)
        for r in range(steps):
            stage(x, aba(pin_model, pin_data, q_in, v_in, tau_in, world), 1)
            stage(x, aba(pin_model, pin_data, q_in, v_in, tau_in, world), 2)
            stage(x, aba(pin_model, pin_data, q_in, v_in, tau_in, world), 3)
            a = aba(pin_model, pin_data, q_in, v_in, tau_in, world)
            if r == steps - 1:
                sk.finish(model, data, x, a, block, r)
            elif sk.finish_and_begin(model, data, x, a, block, r):
                return r + 1
        return steps

    def apply(self, u: np.ndarray) -> np.ndarray:
        """One step open loop: hold ``u`` (shape ``(n_arms, 2)``, N·m) on the arms, no
        controller or supervisor; returns the torque the drives applied (after their
        saturation). For tests of the plant and system identification."""
        self._refill(1)
        model, data, x = self.model, self.data, self.x
        sk.open_loop_begin(model, data, x, np.ascontiguousarray(u, dtype=float).reshape(-1, 2))
        aba, pin_model, pin_data = pin.aba, self.pin_model, self.pin_data
        q_in, v_in, tau_in = x[pk.Q_IN], x[pk.V_IN], x[pk.TAU_IN]
        for stage in (1, 2, 3):
            sk.rk4_stage(x, aba(pin_model, pin_data, q_in, v_in, tau_in), stage)
        sk.open_loop_finish(model, data, x, aba(pin_model, pin_data, q_in, v_in, tau_in))
        return self.data["u_applied"].copy()

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """What the sensors say now: measured ``(q, q̇)``, shape ``(n_arms, 2)`` each."""
        return self.data["q_m"].copy(), self.data["dq_m"].copy()

    def set_state(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Put the arms at ``q`` (and ``dq``, default rest), shape ``(n_arms, 2)``, keeping
        every other state (open-loop tests start where they need to)."""
        self.x[pk.Q] = np.asarray(q, dtype=float).reshape(-1)
        self.x[pk.DQ] = 0.0 if dq is None else np.asarray(dq, dtype=float).reshape(-1)
        self.data["q_m"] = self.x[pk.Q].reshape(self.n_arms, 2)
        self.data["dq_m"] = self.x[pk.DQ].reshape(self.n_arms, 2)
        estimator = self.data["estimator"]  # the velocity estimators start from this state
        estimator[...] = 0.0
        estimator[:, :, 0] = self.data["q_m"]
        estimator[:, :, 1] = self.data["dq_m"]

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        return (self.x[pk.Q].reshape(self.n_arms, 2).copy(),
                self.x[pk.DQ].reshape(self.n_arms, 2).copy())

    def record_fields(self) -> dict[str, Any]:
        return {}

    def new_block(self, rows: int = MAX_CHUNK) -> np.ndarray:
        """A sample block for :meth:`advance`: shape ``(rows, n_arms, WIDTH)``."""
        return np.zeros((rows, self.n_arms, WIDTH))

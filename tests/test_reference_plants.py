"""The engine's plant against two independent simulations of the same arm, open loop.

(a) MuJoCo on the same URDF (``mj_step``, RK4); (b) the closed-form 2-link dynamics
(:mod:`rehab_app.engine.kernels.dynamics`, itself checked against Pinocchio in
``test_controllers.py``) integrated by a plain-Python RK4 written here, friction at every
stage. The torque sequence swings both joints inside their range (end stops and the
patient model are tested on their own in ``test_plant.py``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rehab_app.arm import Arm
from rehab_app.engine.jit import records
from rehab_app.engine.kernels import dynamics
from rehab_app.engine.model import two_link
from rehab_app.engine.plant import SimulatedArms
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON
from rehab_app.subject import Subject
from tests.conftest import short_session
from tests.test_plant import NO_PATIENT

SUBJECTS = [Subject(), Subject(height_m=1.58, mass_kg=52.0, sex="female",
                               anthropometry="de_leva")]
Q0_DEG = (70.0, 85.0)  # where torque_sequence's swing starts


def torque_sequence(arm: Arm, steps: int = 1500) -> np.ndarray:
    """Feed-forward torques of a swing inside the range (shoulder 50 ± 20°, elbow
    60 ± 25°, from :data:`Q0_DEG`): the arm's inverse dynamics along it, friction included.
    Open loop, the arm follows it roughly, and stays far from its end stops."""
    p = records(np.zeros(1, dynamics.TWO_LINK))
    two_link(arm.model, p[0])
    t = np.arange(steps) * 1e-3
    w = 2 * np.pi * np.array([0.8, 1.3])
    amp = np.radians([20.0, 25.0])
    q = np.radians([50.0, 60.0]) + amp * np.cos(w * t[:, None])
    dq = -amp * w * np.sin(w * t[:, None])
    ddq = -amp * w * w * np.cos(w * t[:, None])
    coulomb = np.array([j.coulomb_nm for j in arm.exoskeleton.joints])
    out = np.zeros((steps, 2))
    for k in range(steps):
        dynamics.inverse_dynamics(p[0], q[k], dq[k], ddq[k], out[k])
        out[k] += coulomb * np.tanh(dq[k] / arm.exoskeleton.coulomb_smoothing_rad_s)
    return out


def inside_the_range(trajectory: np.ndarray) -> bool:
    q = np.degrees(trajectory[:, :2])
    return bool((q[:, 0] > -30).all() and (q[:, 0] < 150).all() and (q[:, 1] > -5).all()
                and (q[:, 1] < 145).all())


def engine_trajectory(arm: Arm, torques: np.ndarray) -> np.ndarray:
    plant = SimulatedArms([short_session(subject=arm.subject, condition=NO_PATIENT)], [arm])
    plant.set_state(np.radians([Q0_DEG]))
    out = []
    for u in torques:
        plant.apply(u[None, :])
        q, dq = plant.true_state()
        out.append(np.concatenate([q[0], dq[0]]))
    return np.array(out)


def closed_form_trajectory(arm: Arm, torques: np.ndarray, dt: float = 1e-3) -> np.ndarray:
    p = records(np.zeros(1, dynamics.TWO_LINK))
    two_link(arm.model, p[0])
    exo = arm.exoskeleton
    viscous = [j.viscous_nms_per_rad for j in exo.joints]
    coulomb = [j.coulomb_nm for j in exo.joints]
    inv_vs = 1.0 / exo.coulomb_smoothing_rad_s

    def acc(q, v, tau):
        t = [tau[i] - viscous[i] * v[i] - coulomb[i] * math.tanh(v[i] * inv_vs) for i in (0, 1)]
        return np.array(dynamics.forward_dynamics(p[0], q[0], q[1], v[0], v[1], t[0], t[1]))

    q, v = np.radians(Q0_DEG), np.zeros(2)
    out = []
    for tau in torques:
        a1 = acc(q, v, tau)
        a2 = acc(q + 0.5 * dt * v, v + 0.5 * dt * a1, tau)
        a3 = acc(q + 0.5 * dt * (v + 0.5 * dt * a1), v + 0.5 * dt * a2, tau)
        a4 = acc(q + dt * (v + 0.5 * dt * a2), v + dt * a3, tau)
        q = q + dt / 6 * (v + 2 * (v + 0.5 * dt * a1) + 2 * (v + 0.5 * dt * a2) + (v + dt * a3))
        v = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        out.append(np.concatenate([q, v]))
    return np.array(out)


def mujoco_trajectory(arm: Arm, torques: np.ndarray, dt: float = 1e-3) -> np.ndarray:
    from rehab_app.bench.mujoco_plant import build_mujoco_model, import_mujoco

    mj = import_mujoco()
    model = build_mujoco_model(arm, dt)
    data = mj.MjData(model)
    data.qpos[:] = np.radians(Q0_DEG)
    exo = arm.exoskeleton
    out = []
    for tau in torques:
        v = data.qvel.copy()
        v_s = exo.coulomb_smoothing_rad_s
        data.qfrc_applied[:] = [tau[i] - j.coulomb_nm * math.tanh(v[i] / v_s)
                                for i, j in enumerate(exo.joints)]
        mj.mj_step(model, data)
        out.append(np.concatenate([data.qpos, data.qvel]))
    return np.array(out)


def without_coulomb_friction() -> Arm:
    exo = DEFAULT_EXOSKELETON
    return Arm(Subject(), dataclasses.replace(
        exo, shoulder=dataclasses.replace(exo.shoulder, coulomb_nm=0.0),
        elbow=dataclasses.replace(exo.elbow, coulomb_nm=0.0)))


@pytest.mark.parametrize("subject", SUBJECTS, ids=["winter-male", "de-leva-female"])
def test_the_plant_follows_the_closed_form_trajectory(subject):
    arm = Arm(subject)
    torques = torque_sequence(arm)
    ours = engine_trajectory(arm, torques)
    theirs = closed_form_trajectory(arm, torques)
    assert np.ptp(ours[:, 0]) > 0.5, "the arm must really move"
    assert inside_the_range(ours), "no end stop: the reference has none"
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=1e-10)


def test_the_plant_equals_mujoco_when_friction_is_viscous():
    pytest.importorskip("mujoco")
    arm = without_coulomb_friction()
    torques = torque_sequence(arm)
    ours = engine_trajectory(arm, torques)
    assert inside_the_range(ours)
    np.testing.assert_allclose(mujoco_trajectory(arm, torques), ours, rtol=0, atol=1e-9)


def test_the_plant_differs_from_mujoco_only_by_its_once_per_step_coulomb_friction():
    """With the drive's Coulomb friction MuJoCo holds it over each step (qfrc_applied)
    where the engine evaluates it at every RK4 stage: a small difference."""
    pytest.importorskip("mujoco")
    arm = Arm()
    torques = torque_sequence(arm)
    difference = np.degrees(np.abs(mujoco_trajectory(arm, torques)[:, :2]
                                   - engine_trajectory(arm, torques)[:, :2]).max())
    assert 0.0 < difference < 0.5

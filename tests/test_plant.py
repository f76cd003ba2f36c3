"""The simulated plant, open loop (SimulatedArms.apply), and the patient models."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from rehab_app.arm import Arm
from rehab_app.engine.plant import SimulatedArms, batch_model
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, Exoskeleton
from rehab_app.human import Pulse, Relaxed, Resisting, Rigid, Spastic
from rehab_app.plant import Encoder, PlantOptions
from rehab_app.population import subjects
from tests.conftest import short_session

NO_PATIENT = Relaxed(passive={"stiffness_nm_per_rad": {"shoulder": 0, "elbow": 0},
                              "damping_nms_per_rad": {"shoulder": 0, "elbow": 0},
                              "end_range_torque_nm": {"shoulder": 0, "elbow": 0}})


def _free_swinging(friction: bool = False) -> Arm:
    """The default arm with end stops out of the way (and optionally no friction)."""
    exo = DEFAULT_EXOSKELETON
    changes = {"lower_deg": -175.0, "upper_deg": 175.0}
    if not friction:
        changes |= {"viscous_nms_per_rad": 0.0, "coulomb_nm": 0.0}
    return Arm(exoskeleton=Exoskeleton(
        shoulder=dataclasses.replace(exo.shoulder, **changes),
        elbow=dataclasses.replace(exo.elbow, **changes),
    ))


def _plant(arm: Arm | None = None, condition=NO_PATIENT, options: PlantOptions | None = None,
           seed: int = 0, q0_rad=(0.0, 0.0)) -> SimulatedArms:
    session = short_session(condition=condition, plant=options or PlantOptions(), seed=seed)
    plant = SimulatedArms([session], None if arm is None else [arm])
    plant.set_state(np.array([q0_rad]))
    return plant


def _energy(arm: Arm, q, dq) -> float:
    kinetic = 0.5 * dq @ arm.mass_matrix(q) @ dq  # includes the rotors (armature)
    return kinetic + pin.computePotentialEnergy(arm.model, arm.data, q)


@pytest.mark.slow
def test_rk4_conserves_energy_without_friction_or_human_torque():
    arm = _free_swinging()
    plant = _plant(arm, q0_rad=(1.2, 0.6))
    e0 = _energy(arm, *[s[0] for s in plant.true_state()])
    for _ in range(3000):  # 3 s of swinging
        plant.apply(np.zeros((1, 2)))
    q, dq = (s[0] for s in plant.true_state())
    assert abs(dq).max() > 1.0  # it really swung
    assert _energy(arm, q, dq) == pytest.approx(e0, rel=1e-8, abs=1e-8)


def test_drive_friction_dissipates_energy():
    arm = _free_swinging(friction=True)
    plant = _plant(arm, q0_rad=(1.2, 0.6))
    energies = []
    for _ in range(3000):
        plant.apply(np.zeros((1, 2)))
        energies.append(_energy(arm, *[s[0] for s in plant.true_state()]))
    assert energies[-1] < energies[0] - 1.0
    assert max(np.diff(energies)) < 1e-9  # friction only ever takes energy out


def test_actuators_saturate_at_the_effort_limit():
    applied = _plant().apply(np.array([[1000.0, -1000.0]]))
    np.testing.assert_allclose(applied, [[40.0, -25.0]])


def test_mechanical_end_stops_hold_the_arm_near_the_hard_limit():
    plant = _plant()
    for _ in range(2000):
        plant.apply(np.array([[0.0, -25.0]]))  # drive the elbow into hyperextension
    q, dq = (s[0] for s in plant.true_state())
    assert math.degrees(q[1]) > -5.0 - 1.0
    assert abs(dq[1]) < 0.05


def test_ideal_sensors_read_the_true_state():
    plant = _plant(q0_rad=(0.3, 0.2))
    plant.apply(np.array([[1.0, 1.0]]))
    np.testing.assert_array_equal(plant.read()[0], plant.true_state()[0])
    np.testing.assert_array_equal(plant.read()[1], plant.true_state()[1])


def test_encoder_quantizes_and_adds_seeded_noise():
    plant = _plant(options=PlantOptions(encoder=Encoder(resolution_deg=0.05)),
                   q0_rad=(0.3, 0.2))
    for _ in range(50):
        plant.apply(np.array([[2.0, 1.0]]))
    counts = np.degrees(plant.read()[0]) / 0.05
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)

    def measurements(seed):
        p = _plant(options=PlantOptions(encoder=Encoder(noise_std_deg=0.02)), seed=seed)
        out = []
        for _ in range(20):
            p.apply(np.zeros((1, 2)))
            out.append(p.read()[0][0])
        return np.array(out)

    np.testing.assert_array_equal(measurements(1), measurements(1))
    assert not np.array_equal(measurements(1), measurements(2))
    assert np.degrees(np.std(measurements(1) - measurements(1).mean(0))) > 0.005


def test_external_pulse_acts_only_during_its_window():
    plant = _plant(options=PlantOptions(external=(
        Pulse(start_s=0.01, duration_s=0.005, torque_nm=(5, 0)),)))
    seen = []
    for _ in range(20):
        plant.apply(np.zeros((1, 2)))
        seen.append(float(plant.data["tau_ext"][0, 0]))
    assert seen.count(5.0) == 5
    assert seen[:10] == [0.0] * 10


def test_the_batch_model_is_the_arms_side_by_side():
    """N chains on one Pinocchio model: one aba call equals each arm's own, to 1e-12."""
    arms = [Arm(s) for s in subjects(5, seed=2)]
    model = batch_model(arms)
    assert model.nq == model.nv == 10
    rng = np.random.default_rng(0)
    q, v, tau = rng.uniform(-1, 2, 10), rng.uniform(-2, 2, 10), rng.uniform(-9, 9, 10)
    together = pin.aba(model, model.createData(), q, v, tau)
    apart = np.concatenate([arm.forward_dynamics(q[2 * i:2 * i + 2], v[2 * i:2 * i + 2],
                                                 tau[2 * i:2 * i + 2])
                            for i, arm in enumerate(arms)])
    np.testing.assert_allclose(together, apart, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(model.armature, np.concatenate([a.model.armature for a in arms]))


def test_the_batch_records_use_the_kernels_own_record_types():
    """numba recognises a record type by its dtype object; a copy of the dtype (as
    ``np.concatenate`` makes) would cost a slow type check on every kernel call."""
    from rehab_app.engine.kernels import batch

    plant = SimulatedArms([short_session(), short_session(seed=1)])
    assert plant.model.dtype is batch.ARM
    assert plant.data.dtype is batch.ARM_STATE


def test_a_batch_steps_each_arm_as_if_it_were_alone():
    sessions = [short_session(subject=s, seed=i) for i, s in enumerate(subjects(3, seed=4))]
    batch = SimulatedArms(sessions)
    alone = [SimulatedArms([s]) for s in sessions]
    torques = np.array([[3.0, 1.0], [-2.0, 4.0], [8.0, -1.0]])
    for _ in range(300):
        batch.apply(torques)
        for i, plant in enumerate(alone):
            plant.apply(torques[i:i + 1])
    q_batch = batch.true_state()[0]
    for i, plant in enumerate(alone):
        np.testing.assert_allclose(q_batch[i], plant.true_state()[0][0], rtol=0, atol=1e-13)


# -- patient models (through the plant: the torque it computes from the true state) -------------


def _patient_torque(condition, q_deg, dq_deg_s, steps: int = 1, seed: int = 0) -> np.ndarray:
    """τ_hum at a held state, one row per step (the plant's clock advances 1 ms a step)."""
    plant = _plant(condition=condition, seed=seed)
    out = []
    for _ in range(steps):
        plant.set_state(np.radians([q_deg]), np.radians([dq_deg_s]))
        plant.apply(np.zeros((1, 2)))
        out.append(plant.data["tau_hum"][0].copy())
    return np.array(out)


def test_relaxed_tissue_pulls_back_towards_rest_and_stiffens_past_the_anatomical_range():
    assert _patient_torque(Relaxed(), (40.0, 60.0), (0, 0))[0, 0] < 0  # flexed → extends back
    inside = _patient_torque(Relaxed(), (0.0, 10.0), (0, 0))[0, 1]
    past = _patient_torque(Relaxed(), (0.0, -10.0), (0, 0))[0, 1]  # elbow hyperextended
    assert past > 1.0 > abs(inside)
    assert np.isfinite(_patient_torque(Relaxed(), (2865.0, -2865.0), (0, 0))).all()


def test_spastic_resistance_depends_on_speed_and_direction():
    # Resists extension (negative elbow speed) beyond 20°/s.
    def spastic_part(elbow_deg_s: float) -> np.ndarray:
        return (_patient_torque(Spastic(), (0.0, 60.0), (0.0, elbow_deg_s))
                - _patient_torque(Relaxed(), (0.0, 60.0), (0.0, elbow_deg_s)))[0]

    slow, fast, flexing = spastic_part(-10.0), spastic_part(-80.0), spastic_part(80.0)
    assert slow[1] == pytest.approx(0.0)
    assert fast[1] == pytest.approx(3.0 * math.radians(60.0))  # gain × (speed − threshold)
    assert flexing[1] == pytest.approx(0.0)


def test_rigid_resistance_opposes_motion_in_both_directions():
    up = _patient_torque(Rigid(), (30.0, 60.0), (20.0, 20.0))[0]
    down = _patient_torque(Rigid(), (30.0, 60.0), (-20.0, -20.0))[0]
    assert (up < down).all()
    assert (down - up > 3.0).all()  # ≈ 2 × resistance (3 and 2 N·m)


@pytest.mark.slow
def test_resistance_bursts_are_reproducible_and_oppose_motion():
    def trace(seed):
        condition = Resisting(mean_interval_s=2.0)
        return (_patient_torque(condition, (20.0, 40.0), (10.0, 10.0), steps=20_000, seed=seed)
                - _patient_torque(Relaxed(), (20.0, 40.0), (10.0, 10.0)))

    a, b = trace(4), trace(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, trace(5))
    assert (a <= 1e-12).all()  # opposes the (positive) motion
    assert (a < -0.5).any() and (np.abs(a) < 1e-12).mean() > 0.3  # bursts, quiet spells between

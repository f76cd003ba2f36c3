"""The generated URDF and its Pinocchio model, checked against an independent closed-form
2-link model written here from the anthropometric and exoskeleton parameters alone."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from rehab_app.arm import DEFAULT_URDF_PATH, GRAVITY_M_S2, Arm, generate_urdf
from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES
from rehab_app.subject import Subject


class ClosedForm2Link:
    """Planar 2-link arm hanging at q = 0, flexion positive (textbook Lagrangian model).

    Link i: mass m_i, CoM at distance c_i from its joint, inertia I_i about the CoM;
    joint i has reflected motor inertia a_i. Built from the segment tables and the
    exoskeleton parameters directly, not from the URDF.
    """

    def __init__(self, subject: Subject, exo=DEFAULT_EXOSKELETON) -> None:
        seg = subject.segments()
        links = []
        for human, joint in ((seg.upper_arm, exo.shoulder), (seg.forearm_hand, exo.elbow)):
            length = human.length_m
            m_exo = joint.link_mass_kg
            c_exo = joint.link_com_fraction * length
            i_exo = m_exo * (length**2 + exo.link_width_m**2) / 12.0
            m = human.mass_kg + m_exo
            c = (human.mass_kg * human.com_m + m_exo * c_exo) / m
            inertia = (
                human.inertia_kgm2 + human.mass_kg * (human.com_m - c) ** 2
                + i_exo + m_exo * (c_exo - c) ** 2
            )
            links.append((m, c, inertia, length))
        (self.m1, self.c1, self.i1, self.l1), (self.m2, self.c2, self.i2, _) = links
        self.a1 = exo.shoulder.reflected_inertia_kgm2
        self.a2 = exo.elbow.reflected_inertia_kgm2
        self.g = GRAVITY_M_S2

    def M(self, q):
        cos2 = math.cos(q[1])
        m2, c2, l1 = self.m2, self.c2, self.l1
        m11 = self.i1 + self.m1 * self.c1**2 + self.i2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cos2)
        m12 = self.i2 + m2 * (c2**2 + l1 * c2 * cos2)
        m22 = self.i2 + m2 * c2**2
        return np.array([[m11 + self.a1, m12], [m12, m22 + self.a2]])

    def C(self, q, dq):
        h = self.m2 * self.l1 * self.c2 * math.sin(q[1])
        return np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])

    def G(self, q):
        s1, s12 = math.sin(q[0]), math.sin(q[0] + q[1])
        g2 = self.g * self.m2 * self.c2 * s12
        return np.array([self.g * (self.m1 * self.c1 + self.m2 * self.l1) * s1 + g2, g2])

    def ddq(self, q, dq, tau):
        return np.linalg.solve(self.M(q), tau - self.C(q, dq) @ dq - self.G(q))


SUBJECTS = [
    Subject(),
    Subject(height_m=1.52, mass_kg=48, sex="female", anthropometry="de_leva"),
    Subject(height_m=1.95, mass_kg=110, sex="male", anthropometry="de_leva"),
    Subject(height_m=1.80, mass_kg=60, sex="female", anthropometry="winter"),
]


def _states(n: int = 25, seed: int = 1):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (
            rng.uniform([-0.5, -0.08], [2.6, 2.5]),
            rng.uniform(-3, 3, 2),
            rng.uniform(-30, 30, 2),
        )


@pytest.mark.parametrize("subject", SUBJECTS, ids=lambda s: s.label())
def test_pinocchio_matches_the_closed_form_model(subject):
    arm, ref = Arm(subject), ClosedForm2Link(subject)
    for q, dq, tau in _states():
        np.testing.assert_allclose(arm.mass_matrix(q), ref.M(q), atol=1e-9)
        np.testing.assert_allclose(arm.coriolis_matrix(q, dq), ref.C(q, dq), atol=1e-9)
        np.testing.assert_allclose(arm.gravity(q), ref.G(q), atol=1e-9)
        np.testing.assert_allclose(arm.forward_dynamics(q, dq, tau), ref.ddq(q, dq, tau),
                                   atol=1e-9)


def test_mdot_minus_2c_is_skew_symmetric(arm):
    """Property 2, with Ṁ from a central difference of M along q̇."""
    h = 1e-6
    for q, dq, _ in _states(10):
        m_dot = (arm.mass_matrix(q + h * dq) - arm.mass_matrix(q - h * dq)) / (2 * h)
        n = m_dot - 2 * arm.coriolis_matrix(q, dq)
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-7)
        x = np.random.default_rng(0).normal(size=2)
        assert abs(x @ n @ x) < 1e-7


def test_reflected_inertia_is_pinocchio_armature(arm):
    np.testing.assert_allclose(arm.model.armature, [0.30, 0.20])
    no_armature = arm.model.copy()
    no_armature.armature[:] = 0.0
    data = no_armature.createData()
    q = np.array([0.4, 0.9])
    pin.crba(no_armature, data, q)
    m_bare = np.triu(data.M) + np.triu(data.M, 1).T
    np.testing.assert_allclose(arm.mass_matrix(q) - m_bare, np.diag([0.30, 0.20]), atol=1e-12)


def test_static_gravity_of_the_papers_subject_matches_the_notes():
    """Human arm only, straight and horizontal: ≈ 10.4 N·m shoulder, ≈ 2.65 N·m elbow."""
    seg = Subject().segments()
    up, fo = seg.upper_arm, seg.forearm_hand
    shoulder = GRAVITY_M_S2 * (up.mass_kg * up.com_m + fo.mass_kg * (up.length_m + fo.com_m))
    elbow = GRAVITY_M_S2 * fo.mass_kg * fo.com_m
    assert shoulder == pytest.approx(10.4, abs=0.05)
    assert elbow == pytest.approx(2.65, abs=0.02)


def test_checked_in_urdf_is_what_the_generator_writes():
    assert DEFAULT_URDF_PATH.read_text() == generate_urdf(Subject())


def test_urdf_loads_in_pinocchio_and_yourdfpy_with_the_same_joints_and_limits(arm):
    import yourdfpy

    urdf = yourdfpy.URDF.load(str(DEFAULT_URDF_PATH), load_meshes=False)
    model = pin.buildModelFromUrdf(str(DEFAULT_URDF_PATH))
    assert tuple(model.names[1:]) == JOINT_NAMES
    assert tuple(urdf.actuated_joint_names) == JOINT_NAMES
    for i, name in enumerate(JOINT_NAMES):
        joint = urdf.joint_map[name]
        assert joint.type == "revolute"
        np.testing.assert_allclose(joint.axis, [0, -1, 0])
        for value, expected in (
            (joint.limit.lower, arm.limits.lower_rad[i]),
            (joint.limit.upper, arm.limits.upper_rad[i]),
            (joint.limit.effort, arm.limits.effort_nm[i]),
            (joint.limit.velocity, arm.limits.velocity_rad_s[i]),
        ):
            assert value == pytest.approx(expected, abs=1e-9)
        assert model.lowerPositionLimit[i] == pytest.approx(arm.limits.lower_rad[i], abs=1e-9)
        assert model.upperPositionLimit[i] == pytest.approx(arm.limits.upper_rad[i], abs=1e-9)
        assert model.effortLimit[i] == pytest.approx(arm.limits.effort_nm[i])
        assert model.velocityLimit[i] == pytest.approx(arm.limits.velocity_rad_s[i])


def test_urdf_uses_only_primitive_geometry_with_colours():
    text = DEFAULT_URDF_PATH.read_text()
    assert "<mesh" not in text
    assert text.count("<color rgba=") == text.count("<visual ")
    assert "ASSUMED" in text


def test_q_zero_hangs_down_and_positive_angles_flex_forward(arm):
    elbow, wrist = arm.elbow_and_wrist_positions([0.0, 0.0])
    assert elbow[2] > wrist[2] and abs(wrist[0]) < 1e-12  # straight down
    forward, wrist = arm.elbow_and_wrist_positions([math.pi / 2, 0.0])
    # Shoulder flexed 90°: the straight arm points forward, level with the shoulder.
    shoulder_z = elbow[2] + arm.segments.upper_arm.length_m
    assert 0 < forward[0] < wrist[0] and wrist[0] > 0.5
    assert forward[2] == pytest.approx(shoulder_z, abs=1e-9)
    assert wrist[2] == pytest.approx(shoulder_z, abs=1e-9)
    elbow_flexed, wrist_flexed = arm.elbow_and_wrist_positions([0.0, math.pi / 2])
    # Elbow flexed 90°: the forearm forward, level with the elbow, which has not moved.
    np.testing.assert_allclose(elbow_flexed, elbow, atol=1e-12)
    assert wrist_flexed[0] > 0.2 and wrist_flexed[2] == pytest.approx(elbow[2], abs=1e-9)


def test_any_subject_generates_a_loadable_urdf(tmp_path):
    for subject in SUBJECTS:
        path = Arm(subject).write_urdf(tmp_path / "arm.urdf")
        model = pin.buildModelFromUrdf(str(path))
        assert model.nv == 2

"""The 3D view: URDF drawn by ViserUrdf, joints posed by name, the ghost, the camera."""

from __future__ import annotations

import re

import numpy as np
import pytest
import viser
import viser.transforms as tf

from rehab_app.arm import (
    GHOST_INFLATE,
    SHOULDER_HEIGHT_FRACTION,
    Arm,
    generate_urdf,
)
from rehab_app.arm import load_yourdfpy as load_urdf
from rehab_app.dashboard.scene import (
    ARM_ROOT,
    GHOST_ROOT,
    ArmView,
    JointFrame,
    PosedUrdf,
    camera_pose,
)
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.subject import Subject


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def _visual_names(text: str) -> list[str]:
    return re.findall(r'<visual name="([^"]*)"', text)


def test_the_ghost_is_the_arm_alone_with_the_same_kinematics():
    text = generate_urdf(Subject())
    ghost = generate_urdf(Subject(), ghost=True)
    assert _visual_names(ghost) == ["upper_arm_skin", "forearm_skin", "hand_skin"]
    assert {"torso_shape", "head", "upper_arm_bar", "shoulder_motor"} <= set(_visual_names(text))
    joints = re.compile(r"<joint .*?</joint>", re.S)
    assert joints.findall(ghost) == joints.findall(text)
    radius = re.compile(r'<visual name="upper_arm_skin">.*?radius="([^"]+)"', re.S)
    assert float(radius.search(ghost)[1]) == pytest.approx(
        GHOST_INFLATE * float(radius.search(text)[1]), rel=1e-5), "a sleeve around the arm"


def test_the_generated_urdf_loads_for_drawing():
    urdf = load_urdf(generate_urdf(Subject()))
    assert set(JOINT_NAMES) <= set(urdf.actuated_joint_names)
    assert len(urdf.scene.geometry) == len(_visual_names(generate_urdf(Subject())))


class _Frame:
    wxyz = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("q", [(0.0, 0.0), (0.4, 1.1), (-0.5, 2.5), (2.6, -0.08)])
def test_setting_a_joint_frame_rotation_matches_yourdfpy_kinematics(q):
    urdf = load_urdf(generate_urdf(Subject()))
    cfg = dict(zip(JOINT_NAMES, q, strict=True))
    urdf.update_cfg(np.array([cfg[name] for name in urdf.actuated_joint_names]))
    for name in JOINT_NAMES:
        joint = urdf.joint_map[name]
        frame = JointFrame(_Frame(), tf.SO3.from_matrix(joint.origin[:3, :3]),
                           np.asarray(joint.axis, dtype=float))
        frame.set_angle(cfg[name])
        expected = urdf.get_transform(joint.child, joint.parent)[:3, :3]
        assert np.allclose(tf.SO3(np.asarray(frame.handle.wxyz)).as_matrix(), expected,
                           atol=1e-12)


def test_joints_are_matched_by_name_whatever_the_order_in_the_urdf(server):
    text = generate_urdf(Subject())
    shoulder = re.search(r'  <joint name="shoulder".*?</joint>\n', text, re.S).group(0)
    elbow = re.search(r'  <joint name="elbow".*?</joint>\n', text, re.S).group(0)
    reordered = text.replace(elbow, "").replace(shoulder, elbow + shoulder)
    normal_urdf, reordered_urdf = load_urdf(text), load_urdf(reordered)
    assert list(reordered_urdf.actuated_joint_names) != list(normal_urdf.actuated_joint_names)
    a = PosedUrdf(server, normal_urdf, "/order_a")
    b = PosedUrdf(server, reordered_urdf, "/order_b")
    q = np.array([0.7, 1.3])  # JOINT_NAMES order: shoulder, elbow
    a.set_q(q)
    b.set_q(q)
    for ja, jb, name in zip(a.joints, b.joints, JOINT_NAMES, strict=True):
        assert ja.handle.name.endswith(name_of_child(name))
        assert np.allclose(ja.handle.wxyz, jb.handle.wxyz)
    a.remove()
    b.remove()


def name_of_child(joint: str) -> str:
    return {"shoulder": "upper_arm", "elbow": "forearm"}[joint]


def test_the_arm_view_poses_the_arm_and_ghost_and_hides_the_ghost_on_request(server):
    view = ArmView(server, Subject())
    frames = view.joint_frame_names()
    assert frames["shoulder"].startswith(ARM_ROOT + "/") and frames["elbow"].endswith("forearm")
    q, q_d = np.array([0.3, 0.9]), np.array([0.35, 1.0])
    view.show(q, q_d)
    arm, ghost = view.arm, view.ghost
    assert ghost.root.name == GHOST_ROOT and ghost.root.visible
    for joint, angle in zip(arm.joints, q, strict=True):
        assert np.isclose(2.0 * np.arccos(np.clip(joint.handle.wxyz[0], -1, 1)), angle)
    for joint, angle in zip(ghost.joints, q_d, strict=True):
        assert np.isclose(2.0 * np.arccos(np.clip(joint.handle.wxyz[0], -1, 1)), angle)
    view.show(q, q_d, ghost=False)
    assert not ghost.root.visible
    view.arm.remove()
    view.ghost.remove()


def test_a_new_subject_redraws_the_arm_and_reframes_the_camera(server):
    # viser lists neither the scene's nodes nor whether a handle was removed publicly.
    nodes = server.scene._handle_from_node_name

    def arm_nodes() -> list[str]:
        return sorted(n for n, h in nodes.items()
                      if n.startswith(ARM_ROOT) and not h._impl.removed)

    view = ArmView(server, Subject())
    first, before = view.arm, arm_nodes()
    tall = Subject(height_m=1.95, mass_kg=90.0)
    view.build(tall)
    assert view.subject == tall and view.arm is not first
    assert first.root._impl.removed
    assert arm_nodes() == before, "the old arm is gone, the new one has the same nodes"
    position, look_at = camera_pose(tall)
    assert np.allclose(server.initial_camera.position, position)
    assert np.allclose(server.initial_camera.look_at, look_at)
    view.build(tall)  # same subject: nothing redrawn
    view.arm.remove()
    view.ghost.remove()


VIEW_ASPECT = 0.75
"""Width/height of the 3D view between the two panels on a 1600×1000 window (narrow)."""


@pytest.mark.parametrize("height_m", [1.40, 1.69, 2.10])
def test_the_camera_looks_at_the_sagittal_plane_from_the_side_and_sees_the_whole_reach(
    height_m,
):
    subject = Subject(height_m=height_m)
    position, look_at = camera_pose(subject)
    assert position[1] < 0.0 == look_at[1], "from −y, at the arm's plane"
    assert position[0] == pytest.approx(look_at[0])
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    assert abs(forward[1]) > 0.98, "looking along y: the x–z plane faces the camera"
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    assert right[0] > 0.99, "flexion (+x) moves the hand to the right of the view"
    half_v = np.radians(40.0) / 2.0
    half_h = np.arctan(VIEW_ASPECT * np.tan(half_v))
    arm = Arm(subject)
    hand = subject.segments().hand_length_m
    shoulder = np.array([0.0, 0.0, SHOULDER_HEIGHT_FRACTION * height_m])
    points = [shoulder]
    # Hanging, the paper's peak, the joint limits' corners.
    for q in ([0.0, 0.0], [1.05, 1.48], [2.6, 0.0], [2.6, 2.5], [-0.5, 0.0], [-0.5, 2.5],
              [1.57, 2.5], [1.57, 0.0]):
        elbow, wrist = arm.elbow_and_wrist_positions(q)
        direction = (wrist - elbow) / np.linalg.norm(wrist - elbow)
        points += [elbow, wrist + hand * direction]
    for p in points:
        v = p - position
        assert abs(np.arctan2(v @ right, v @ forward)) < half_h, f"{p} is off the side"
        assert abs(np.arctan2(v @ up, v @ forward)) < half_v, f"{p} is off the top/bottom"

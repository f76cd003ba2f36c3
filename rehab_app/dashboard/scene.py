"""The 3D view: the exoskeleton + arm URDF, and a translucent ghost at the desired posture.

The ghost is the arm's human segments only, slightly thicker (``generate_urdf(...,
ghost=True)``): a translucent sleeve that surrounds the arm while it tracks and separates
from it when it lags. Both are drawn by ``viser.extras.ViserUrdf`` from the URDF of the
session's subject (:func:`rehab_app.arm.generate_urdf`). Joints are matched by name
between the engine's order (:data:`rehab_app.exoskeleton.JOINT_NAMES`, Pinocchio's) and
yourdfpy's.

Posing does not go through ``ViserUrdf.update_cfg`` (yourdfpy forward kinematics for
every link, ≈ 0.8 ms a call): the frame of a revolute joint is its fixed origin followed
by a rotation of ``q`` about its axis, so only the two joint frames' orientations are
set, as the origin's rotation composed with ``q`` about the axis
(``viser.transforms.SO3``).

The arm moves in the sagittal (world x–z) plane with z up; the camera looks at it from
the subject's right side (−y), so flexion moves the hand to the right of the view.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import viser
import viser.transforms as tf
import yourdfpy
from viser.extras import ViserUrdf

from rehab_app.arm import SHOULDER_HEIGHT_FRACTION, generate_urdf, load_yourdfpy
from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.subject import Subject

ARM_ROOT = "/arm"
GHOST_ROOT = "/ghost"
GHOST_RGBA = (0.30, 0.75, 1.00, 0.30)
@dataclasses.dataclass
class JointFrame:
    """A revolute joint's scene frame: ``origin ⊗ exp(q·axis)``."""

    handle: viser.SceneNodeHandle
    origin: tf.SO3
    axis: np.ndarray
    """Unit vector."""

    def set_angle(self, q_rad: float) -> None:
        self.handle.wxyz = (self.origin @ tf.SO3.exp(q_rad * self.axis)).wxyz


class PosedUrdf:
    """One ViserUrdf whose actuated joints are set by name."""

    def __init__(self, server: viser.ViserServer, urdf: yourdfpy.URDF, root: str,
                 rgba: tuple[float, float, float, float] | None = None,
                 position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.root = server.scene.add_frame(root, show_axes=False, position=position)
        self.viser_urdf = ViserUrdf(server, urdf, root_node_name=root,
                                    mesh_color_override=rgba)
        missing = set(JOINT_NAMES) - set(self.viser_urdf.get_actuated_joint_names())
        if missing:
            raise ValueError(f"the URDF lacks the joints {sorted(missing)}")
        self.viser_urdf.update_cfg(np.zeros(len(self.viser_urdf.get_actuated_joint_names())))
        # ViserUrdf adds one frame per URDF joint (for its child link), in joint_map
        # order, and keeps them in ``_joint_frames`` (it has no public accessor).
        frames = dict(zip(urdf.joint_map, self.viser_urdf._joint_frames, strict=False))
        self.joints: list[JointFrame] = []
        for name in JOINT_NAMES:
            joint = urdf.joint_map[name]
            origin = np.eye(4) if joint.origin is None else joint.origin
            self.joints.append(JointFrame(
                handle=frames[name],
                origin=tf.SO3.from_matrix(origin[:3, :3]),
                axis=np.asarray(joint.axis, dtype=float) / np.linalg.norm(joint.axis),
            ))

    def set_q(self, q_rad: np.ndarray) -> None:
        """Joint angles in :data:`JOINT_NAMES` order, rad."""
        for joint, q in zip(self.joints, q_rad, strict=True):
            joint.set_angle(float(q))

    def remove(self) -> None:
        """Remove the URDF from the scene (removing its root frame removes every node
        under it; ``ViserUrdf.remove`` would then remove children twice)."""
        self.root.remove()


class ArmView:
    """The arm and its ghost for one subject (:meth:`build` again when it changes)."""

    def __init__(self, server: viser.ViserServer, subject: Subject) -> None:
        self.server = server
        self.subject: Subject | None = None
        self.arm: PosedUrdf | None = None
        """The arm in the exoskeleton, posed at ``q`` (``None`` until built)."""
        self.ghost: PosedUrdf | None = None
        """The translucent arm posed at ``q_d``."""
        self._q: np.ndarray | None = None
        self._q_d: np.ndarray | None = None
        self.build(subject)

    def build(self, subject: Subject) -> None:
        """Draw the arm of ``subject`` (replacing the previous one) and frame the camera."""
        if subject == self.subject:
            return
        arm = load_yourdfpy(generate_urdf(subject))
        ghost = load_yourdfpy(generate_urdf(subject, ghost=True))
        if self.arm is not None:
            self.arm.remove()
        if self.ghost is not None:
            self.ghost.remove()
        self.arm = PosedUrdf(self.server, arm, ARM_ROOT)
        self.ghost = PosedUrdf(self.server, ghost, GHOST_ROOT, rgba=GHOST_RGBA)
        self.subject = subject
        self._q = self._q_d = None
        frame_camera(self.server, subject)

    def show(self, q_rad: np.ndarray, q_d_rad: np.ndarray, ghost: bool = True) -> None:
        """Pose the arm at ``q`` and the ghost at ``q_d`` (rad, JOINT_NAMES order); hide
        the ghost when there is no desired posture to show (a safe stop)."""
        assert self.arm is not None and self.ghost is not None
        self.ghost.root.visible = ghost
        if self._q is None or not np.array_equal(q_rad, self._q):
            self.arm.set_q(q_rad)
            self._q = np.array(q_rad, dtype=float)
        if self._q_d is None or not np.array_equal(q_d_rad, self._q_d):
            self.ghost.set_q(q_d_rad)
            self._q_d = np.array(q_d_rad, dtype=float)

    @property
    def q_rad(self) -> np.ndarray | None:
        """The arm's joint angles last shown (rad, JOINT_NAMES order; ``None`` before)."""
        return None if self._q is None else self._q.copy()

    def joint_frame_names(self) -> dict[str, str]:
        """Scene-node name of each joint's frame on the arm (for tests and tools)."""
        assert self.arm is not None
        return {name: j.handle.name for name, j in zip(JOINT_NAMES, self.arm.joints,
                                                     strict=True)}


def light_scene(server: viser.ViserServer) -> None:
    """Light the side view with plain lights instead of viser's environment map.

    The environment map costs seconds of start-up in software-rendered browsers (≈ 10 s
    here before the page answers) and lights the arm from behind; a key light from the
    camera's side and a hemisphere fill show the segments and the exoskeleton clearly.
    """
    scene = server.scene
    scene.configure_environment_map(None)
    scene.configure_default_lights(enabled=True, cast_shadow=False)
    scene.add_light_hemisphere("/lights/fill", sky_color=(255, 255, 255),
                               ground_color=(120, 110, 100), intensity=1.2)
    scene.add_light_directional("/lights/key", intensity=2.0, position=(1.0, -3.0, 3.0))


def camera_pose(subject: Subject) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and look-at point (m) for a side view of the arm's workspace.

    The shoulder is at ``z = 0.818·height``; the arm reaches about 0.44·height around it,
    mostly forward (+x) and down.
    """
    shoulder_z = SHOULDER_HEIGHT_FRACTION * subject.height_m
    reach = 0.44 * subject.height_m
    look_at = np.array([0.2 * reach, 0.0, shoulder_z - 0.12 * reach])
    position = look_at + np.array([0.0, -3.4 * reach, 0.15 * reach])
    return position, look_at


def frame_camera(server: viser.ViserServer, subject: Subject) -> None:
    """Set the initial (and "reset view") camera of every browser to the side view."""
    position, look_at = camera_pose(subject)
    camera = server.initial_camera
    camera.up = (0.0, 0.0, 1.0)
    camera.look_at = look_at
    camera.position = position
    camera.fov = np.radians(40.0)

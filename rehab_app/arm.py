"""The human-exoskeleton arm: URDF generation, and the same arm in Pinocchio and yourdfpy.

Conventions (the whole project uses them):

- Sagittal-plane arm, world ``z`` up, ``x`` forward, ``y`` to the subject's left; the right
  arm's shoulder is the world origin of the kinematic chain (raised to standing height).
- Two revolute joints, ``shoulder`` and ``elbow``, rotating about ``-y`` so that a positive
  angle is flexion (the hand moves forward and up).
- ``q = 0`` is the arm hanging straight down.

Each joint's child is the exoskeleton link; the human segment hangs from it by a fixed
joint. Pinocchio merges fixed-joint bodies into their parent, so the dynamic model has
two bodies whose inertia is human + exoskeleton, plus the motors' reflected inertia as
``model.armature`` (URDF has no field for it).
"""

from __future__ import annotations

import dataclasses
import pathlib
import tempfile
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from rehab_app.exoskeleton import DEFAULT_EXOSKELETON, JOINT_NAMES, ExoJoint, Exoskeleton
from rehab_app.files import atomic_write_text
from rehab_app.subject import ArmSegments, Subject

GRAVITY_M_S2 = 9.81

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_URDF_PATH = REPO_ROOT / "urdf" / "rehab_arm.urdf"
"""The checked-in URDF of the default subject (regenerate with ``rehab-app urdf``)."""

# Shoulder (acromion) height as a fraction of standing height (Winter, fig. 4.1); only
# places the arm in the 3D view, it does not change the dynamics.
SHOULDER_HEIGHT_FRACTION = 0.818
SHOULDER_WIDTH_FRACTION = 0.259

_SKIN = "0.87 0.70 0.58 1"
_EXO = "0.25 0.32 0.40 1"
_MOTOR = "0.85 0.45 0.10 1"
_TORSO = "0.55 0.60 0.66 1"


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """Hard limits of the device, arrays of shape ``(n_joints,)`` in joint order."""

    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_rad_s: np.ndarray
    effort_nm: np.ndarray

    def lower_deg(self) -> np.ndarray:
        return np.round(np.degrees(self.lower_rad), 9)

    def upper_deg(self) -> np.ndarray:
        return np.round(np.degrees(self.upper_rad), 9)


class Arm:
    """One subject wearing one exoskeleton, as a Pinocchio model.

    The Pinocchio ``Data`` is created once and reused; the dynamics helpers below are for
    controllers' nominal models and for tests, not for the plant's inner loop.

    Args:
        subject: Anthropometric input; the paper's subject by default.
        exoskeleton: Device parameters; :data:`DEFAULT_EXOSKELETON` by default.
    """

    def __init__(
        self, subject: Subject | None = None, exoskeleton: Exoskeleton | None = None
    ) -> None:
        self.subject = subject if subject is not None else Subject()
        self.exoskeleton = exoskeleton if exoskeleton is not None else DEFAULT_EXOSKELETON
        self.segments: ArmSegments = self.subject.segments()
        self.urdf_text = generate_urdf(self.subject, self.exoskeleton)
        self.model = pin.buildModelFromXML(self.urdf_text)
        names = tuple(self.model.names[1:])
        if names != JOINT_NAMES:
            raise RuntimeError(f"unexpected joint order in the generated model: {names}")
        self.model.armature[:] = [j.reflected_inertia_kgm2 for j in self.exoskeleton.joints]
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = JOINT_NAMES
        # From the device parameters, exactly (the URDF holds the same values to 1e-9).
        joints = self.exoskeleton.joints
        self.limits = JointLimits(
            lower_rad=np.array([j.lower_rad for j in joints]),
            upper_rad=np.array([j.upper_rad for j in joints]),
            velocity_rad_s=np.array([j.velocity_limit_rad_s for j in joints]),
            effort_nm=np.array([j.effort_limit_nm for j in joints]),
        )

    @property
    def n_joints(self) -> int:
        return self.model.nv

    # -- dynamics (M, C, G of eq. 1) ----------------------------------------------------------

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` including the reflected motor inertia, shape ``(n, n)``."""
        pin.crba(self.model, self.data, q)
        upper = self.data.M
        return np.triu(upper) + np.triu(upper, 1).T

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``C(q, q̇)`` such that ``Ṁ − 2C`` is skew-symmetric (Property 2)."""
        return pin.computeCoriolisMatrix(self.model, self.data, q, dq).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``G(q)``, shape ``(n,)``."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def friction(self, dq: np.ndarray) -> np.ndarray:
        """Drive friction ``F(q̇)``: viscous plus smooth Coulomb."""
        exo = self.exoskeleton
        return np.asarray(self.model.damping) * dq + np.asarray(self.model.friction) * np.tanh(
            dq / exo.coulomb_smoothing_rad_s
        )

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``q̈`` for joint torque ``tau`` (friction not included), via ``pinocchio.aba``."""
        return pin.aba(self.model, self.data, q, dq, tau).copy()

    def elbow_and_wrist_positions(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """World positions of the elbow and wrist joint centres, shape ``(3,)`` each."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        elbow = self.data.oMf[self.model.getFrameId("forearm")].translation.copy()
        wrist = self.data.oMf[self.model.getFrameId("hand")].translation.copy()
        return elbow, wrist

    # -- other views of the same arm ----------------------------------------------------------

    def write_urdf(self, path: pathlib.Path) -> pathlib.Path:
        """Write the URDF atomically to ``path`` and return it."""
        atomic_write_text(path, self.urdf_text)
        return path

    def to_yourdfpy(self):  # -> yourdfpy.URDF
        """The same arm as a ``yourdfpy.URDF`` (for drawing; joints map by name)."""
        return load_yourdfpy(self.urdf_text)


def load_yourdfpy(urdf_text: str):  # -> yourdfpy.URDF (import kept local: it is slow)
    """A ``yourdfpy.URDF`` of URDF text with primitive geometry (no mesh files)."""
    import yourdfpy

    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "arm.urdf"
        path.write_text(urdf_text)
        return yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)


# -- URDF generation -------------------------------------------------------------------------


def _f(x: float) -> str:
    """Stable float formatting, so regenerating the URDF gives the same bytes."""
    text = f"{x:.9f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _inertial(mass: float, com_z: float, i_transverse: float, i_long: float) -> str:
    return (
        "    <inertial>\n"
        f'      <origin xyz="0 0 {_f(com_z)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_f(mass)}"/>\n'
        f'      <inertia ixx="{_f(i_transverse)}" ixy="0" ixz="0" iyy="{_f(i_transverse)}"'
        f' iyz="0" izz="{_f(i_long)}"/>\n'
        "    </inertial>\n"
    )


def _visual(name: str, xyz: tuple[float, float, float], geometry: str, rgba: str,
            rpy: str = "0 0 0") -> str:
    return (
        f'    <visual name="{name}">\n'
        f'      <origin xyz="{" ".join(_f(v) for v in xyz)}" rpy="{rpy}"/>\n'
        f"      <geometry>{geometry}</geometry>\n"
        f'      <material name="{name}_material"><color rgba="{rgba}"/></material>\n'
        "    </visual>\n"
    )


def _revolute(name: str, parent: str, child: str, z: float, joint: ExoJoint) -> str:
    """A flexion joint (about −y) ``z`` below (or above) its parent's origin."""
    return (
        f'  <joint name="{name}" type="revolute">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="0 0 {_f(z)}" rpy="0 0 0"/>\n'
        '    <axis xyz="0 -1 0"/>\n'
        f'    <limit lower="{_f(joint.lower_rad)}" upper="{_f(joint.upper_rad)}"'
        f' effort="{_f(joint.effort_limit_nm)}" velocity="{_f(joint.velocity_limit_rad_s)}"/>\n'
        f'    <dynamics damping="{_f(joint.viscous_nms_per_rad)}"'
        f' friction="{_f(joint.coulomb_nm)}"/>\n'
        "  </joint>\n"
    )


def _cylinder(radius: float, length: float) -> str:
    return f'<cylinder radius="{_f(radius)}" length="{_f(length)}"/>'


def _box(x: float, y: float, z: float) -> str:
    return f'<box size="{_f(x)} {_f(y)} {_f(z)}"/>'


GHOST_INFLATE = 1.3
GHOST_EXTRA_LENGTH_M = 0.02


def generate_urdf(
    subject: Subject, exoskeleton: Exoskeleton = DEFAULT_EXOSKELETON, ghost: bool = False
) -> str:
    """URDF text of ``subject`` wearing ``exoskeleton`` (deterministic output).

    With ``ghost``, the same kinematics but only the human segments are drawn, each
    :data:`GHOST_INFLATE` times thicker and :data:`GHOST_EXTRA_LENGTH_M` longer: a sleeve
    around the arm, for showing a desired posture next to the real one.
    """
    seg = subject.segments()
    upper, fore = seg.upper_arm, seg.forearm_hand
    exo_s, exo_e = exoskeleton.joints
    w = exoskeleton.link_width_m
    h = subject.height_m
    shoulder_z = SHOULDER_HEIGHT_FRACTION * h
    half_shoulders = 0.5 * SHOULDER_WIDTH_FRACTION * h
    torso_len = 0.30 * h

    def bar_inertia(mass: float, length: float) -> float:
        # Thin bar about its centre of mass.
        return mass * (length**2 + w**2) / 12.0

    def human_long_inertia(s) -> float:
        # About the segment's long axis (does not enter sagittal-plane dynamics).
        return 0.5 * s.mass_kg * s.radius_m**2

    exo_y = -(max(upper.radius_m, fore.radius_m) + 0.6 * w)  # bars on the lateral side

    def device(*args, **kwargs) -> str:
        """A visual of the torso or the exoskeleton (not drawn on a ghost)."""
        return "" if ghost else _visual(*args, **kwargs)

    def skin(name: str, along_z: float, radius: float, length: float) -> str:
        """A human segment drawn as a cylinder hanging from its joint."""
        if ghost:
            radius, length = radius * GHOST_INFLATE, length + GHOST_EXTRA_LENGTH_M
        return _visual(name, (0.0, 0.0, along_z), _cylinder(radius, length), _SKIN)

    hand = seg.hand_length_m
    hand_size = (0.45 * hand, 0.15 * hand, 0.9 * hand)
    if ghost:
        hand_size = (hand_size[0] * GHOST_INFLATE, hand_size[1] * GHOST_INFLATE,
                     hand_size[2] + GHOST_EXTRA_LENGTH_M)
    motor_r, motor_len = 0.045, 0.05
    s_gear = f"{exo_s.reflected_inertia_kgm2:g}"
    e_gear = f"{exo_e.reflected_inertia_kgm2:g}"

    parts = [
        '<?xml version="1.0"?>\n',
        "<!-- Generated by rehab_app.arm.generate_urdf; do not edit by hand. -->\n",
        f"<!-- Subject: {subject.label()} (anthropometric table: {subject.anthropometry}). -->\n",
        "<!-- ASSUMED: every exoskeleton value (link masses and inertias, friction, limits,\n"
        f"     reflected motor inertia {s_gear} / {e_gear} kg m^2 applied as Pinocchio armature)\n"
        "     is an assumption: no ULEL parameters are published."
        " See rehab_app/exoskeleton.py. -->\n",
        '<robot name="rehab_arm">\n',
        # Torso and head: fixed base, drawing only.
        '  <link name="torso">\n',
        device("torso_shape", (0.0, half_shoulders, shoulder_z - 0.5 * torso_len - 0.04),
               _box(0.22 * h * 0.6, 2 * half_shoulders - 0.04, torso_len), _TORSO),
        device("head", (0.0, half_shoulders, shoulder_z + 0.12 * h * 0.6 + 0.03),
               '<sphere radius="' + _f(0.065 * h) + '"/>', _SKIN),
        device("shoulder_motor", (0.0, exo_y, shoulder_z), _cylinder(motor_r, motor_len),
               _MOTOR, rpy="1.570796 0 0"),
        "  </link>\n",
        # Shoulder joint and the exoskeleton upper-arm link.
        _revolute("shoulder", "torso", "upper_arm", shoulder_z, exo_s),
        "  <!-- ASSUMED exoskeleton upper-arm link. -->\n",
        '  <link name="upper_arm">\n',
        _inertial(exo_s.link_mass_kg, -exo_s.link_com_fraction * upper.length_m,
                  bar_inertia(exo_s.link_mass_kg, upper.length_m),
                  exo_s.link_mass_kg * w**2 / 6.0),
        device("upper_arm_bar", (0.0, exo_y, -0.5 * upper.length_m),
               _box(w, w * 0.5, upper.length_m), _EXO),
        device("elbow_motor", (0.0, exo_y, -upper.length_m),
               _cylinder(motor_r * 0.8, motor_len), _MOTOR, rpy="1.570796 0 0"),
        "  </link>\n",
        '  <joint name="upper_arm_human_mount" type="fixed">\n',
        '    <parent link="upper_arm"/>\n    <child link="upper_arm_human"/>\n',
        '    <origin xyz="0 0 0" rpy="0 0 0"/>\n',
        "  </joint>\n",
        "  <!-- Human upper arm (anthropometric table). -->\n",
        '  <link name="upper_arm_human">\n',
        _inertial(upper.mass_kg, -upper.com_m, upper.inertia_kgm2, human_long_inertia(upper)),
        skin("upper_arm_skin", -0.5 * upper.length_m, upper.radius_m, upper.length_m),
        "  </link>\n",
        # Elbow joint and the exoskeleton forearm link.
        _revolute("elbow", "upper_arm", "forearm", -upper.length_m, exo_e),
        "  <!-- ASSUMED exoskeleton forearm link. -->\n",
        '  <link name="forearm">\n',
        _inertial(exo_e.link_mass_kg, -exo_e.link_com_fraction * fore.length_m,
                  bar_inertia(exo_e.link_mass_kg, fore.length_m),
                  exo_e.link_mass_kg * w**2 / 6.0),
        device("forearm_bar", (0.0, exo_y, -0.5 * fore.length_m),
               _box(w, w * 0.5, fore.length_m), _EXO),
        "  </link>\n",
        '  <joint name="forearm_human_mount" type="fixed">\n',
        '    <parent link="forearm"/>\n    <child link="forearm_human"/>\n',
        '    <origin xyz="0 0 0" rpy="0 0 0"/>\n',
        "  </joint>\n",
        "  <!-- Human forearm and hand as one rigid segment (anthropometric table). -->\n",
        '  <link name="forearm_human">\n',
        _inertial(fore.mass_kg, -fore.com_m, fore.inertia_kgm2, human_long_inertia(fore)),
        skin("forearm_skin", -0.5 * fore.length_m, 0.85 * fore.radius_m, fore.length_m),
        "  </link>\n",
        '  <joint name="wrist" type="fixed">\n',
        '    <parent link="forearm_human"/>\n    <child link="hand"/>\n',
        f'    <origin xyz="0 0 {_f(-fore.length_m)}" rpy="0 0 0"/>\n',
        "  </joint>\n",
        "  <!-- Hand: drawing only, its mass is part of forearm_human. -->\n",
        '  <link name="hand">\n',
        _visual("hand_skin", (0.0, 0.0, -0.45 * hand), _box(*hand_size), _SKIN),
        "  </link>\n",
        "</robot>\n",
    ]
    return "".join(parts)

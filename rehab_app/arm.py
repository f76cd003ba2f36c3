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
import io
import pathlib
import xml.etree.ElementTree as ET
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

    return yourdfpy.URDF.load(io.StringIO(urdf_text), load_meshes=False,
                              build_scene_graph=True)


# -- URDF generation -------------------------------------------------------------------------


def _f(x: float) -> str:
    """Stable float formatting, so regenerating the URDF gives the same bytes."""
    text = f"{x:.9f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _xyz(*values: float) -> str:
    return " ".join(_f(v) for v in values)


def _origin(parent: ET.Element, xyz: str, rpy: str = "0 0 0") -> None:
    ET.SubElement(parent, "origin", xyz=xyz, rpy=rpy)


def _inertial(link: ET.Element, mass: float, com_z: float, i_transverse: float,
              i_long: float) -> None:
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, _xyz(0.0, 0.0, com_z))
    ET.SubElement(inertial, "mass", value=_f(mass))
    ET.SubElement(inertial, "inertia", ixx=_f(i_transverse), ixy="0", ixz="0",
                  iyy=_f(i_transverse), iyz="0", izz=_f(i_long))


def _visual(link: ET.Element, name: str, xyz: tuple[float, float, float],
            shape: tuple[str, dict[str, str]], rgba: str, rpy: str = "0 0 0") -> None:
    visual = ET.SubElement(link, "visual", name=name)
    _origin(visual, _xyz(*xyz), rpy)
    ET.SubElement(ET.SubElement(visual, "geometry"), shape[0], shape[1])
    material = ET.SubElement(visual, "material", name=f"{name}_material")
    ET.SubElement(material, "color", rgba=rgba)


def _fixed(robot: ET.Element, name: str, parent: str, child: str, z: float = 0.0) -> None:
    joint = ET.SubElement(robot, "joint", name=name, type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    _origin(joint, _xyz(0.0, 0.0, z))


def _revolute(robot: ET.Element, name: str, parent: str, child: str, z: float,
              joint: ExoJoint) -> None:
    """A flexion joint (about −y) ``z`` below (or above) its parent's origin."""
    element = ET.SubElement(robot, "joint", name=name, type="revolute")
    ET.SubElement(element, "parent", link=parent)
    ET.SubElement(element, "child", link=child)
    _origin(element, _xyz(0.0, 0.0, z))
    ET.SubElement(element, "axis", xyz="0 -1 0")
    ET.SubElement(element, "limit", lower=_f(joint.lower_rad), upper=_f(joint.upper_rad),
                  effort=_f(joint.effort_limit_nm), velocity=_f(joint.velocity_limit_rad_s))
    ET.SubElement(element, "dynamics", damping=_f(joint.viscous_nms_per_rad),
                  friction=_f(joint.coulomb_nm))


def _cylinder(radius: float, length: float) -> tuple[str, dict[str, str]]:
    return "cylinder", {"radius": _f(radius), "length": _f(length)}


def _box(x: float, y: float, z: float) -> tuple[str, dict[str, str]]:
    return "box", {"size": _xyz(x, y, z)}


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

    def device(link: ET.Element, *args, **kwargs) -> None:
        """A visual of the torso or the exoskeleton (not drawn on a ghost)."""
        if not ghost:
            _visual(link, *args, **kwargs)

    def skin(link: ET.Element, name: str, along_z: float, radius: float,
             length: float) -> None:
        """A human segment drawn as a cylinder hanging from its joint."""
        if ghost:
            radius, length = radius * GHOST_INFLATE, length + GHOST_EXTRA_LENGTH_M
        _visual(link, name, (0.0, 0.0, along_z), _cylinder(radius, length), _SKIN)

    hand = seg.hand_length_m
    hand_size = (0.45 * hand, 0.15 * hand, 0.9 * hand)
    if ghost:
        hand_size = (hand_size[0] * GHOST_INFLATE, hand_size[1] * GHOST_INFLATE,
                     hand_size[2] + GHOST_EXTRA_LENGTH_M)
    motor_r, motor_len = 0.045, 0.05

    robot = ET.Element("robot", name="rehab_arm")
    # Torso and head: fixed base, drawing only.
    torso = ET.SubElement(robot, "link", name="torso")
    device(torso, "torso_shape", (0.0, half_shoulders, shoulder_z - 0.5 * torso_len - 0.04),
           _box(0.22 * h * 0.6, 2 * half_shoulders - 0.04, torso_len), _TORSO)
    device(torso, "head", (0.0, half_shoulders, shoulder_z + 0.12 * h * 0.6 + 0.03),
           ("sphere", {"radius": _f(0.065 * h)}), _SKIN)
    device(torso, "shoulder_motor", (0.0, exo_y, shoulder_z), _cylinder(motor_r, motor_len),
           _MOTOR, rpy="1.570796 0 0")
    def segment(joint: str, parent: str, z: float, exo: ExoJoint, name: str, human,
                skin_radius_m: float, about: str) -> ET.Element:
        """The ``joint`` (``z`` from ``parent``'s origin), the exoskeleton link ``name``
        it drives and the human segment strapped to it (merged by Pinocchio); returns the
        exoskeleton link."""
        _revolute(robot, joint, parent, name, z, exo)
        robot.append(ET.Comment(f" ASSUMED exoskeleton {name.replace('_', '-')} link. "))
        link = ET.SubElement(robot, "link", name=name)
        _inertial(link, exo.link_mass_kg, -exo.link_com_fraction * human.length_m,
                  bar_inertia(exo.link_mass_kg, human.length_m), exo.link_mass_kg * w**2 / 6.0)
        device(link, f"{name}_bar", (0.0, exo_y, -0.5 * human.length_m),
               _box(w, w * 0.5, human.length_m), _EXO)
        _fixed(robot, f"{name}_human_mount", name, f"{name}_human")
        robot.append(ET.Comment(f" {about} (anthropometric table). "))
        flesh = ET.SubElement(robot, "link", name=f"{name}_human")
        _inertial(flesh, human.mass_kg, -human.com_m, human.inertia_kgm2,
                  human_long_inertia(human))
        skin(flesh, f"{name}_skin", -0.5 * human.length_m, skin_radius_m, human.length_m)
        return link

    upper_arm = segment("shoulder", "torso", shoulder_z, exo_s, "upper_arm", upper,
                        upper.radius_m, "Human upper arm")
    device(upper_arm, "elbow_motor", (0.0, exo_y, -upper.length_m),
           _cylinder(motor_r * 0.8, motor_len), _MOTOR, rpy="1.570796 0 0")
    segment("elbow", "upper_arm", -upper.length_m, exo_e, "forearm", fore, 0.85 * fore.radius_m,
            "Human forearm and hand as one rigid segment")
    _fixed(robot, "wrist", "forearm_human", "hand", -fore.length_m)
    robot.append(ET.Comment(" Hand: drawing only, its mass is part of forearm_human. "))
    link = ET.SubElement(robot, "link", name="hand")
    _visual(link, "hand_skin", (0.0, 0.0, -0.45 * hand), _box(*hand_size), _SKIN)

    ET.indent(robot, space="  ")
    header = (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by rehab_app.arm.generate_urdf; do not edit by hand. -->\n"
        f"<!-- Subject: {_comment(subject.label())} (anthropometric table: "
        f"{subject.anthropometry}). -->\n"
        "<!-- ASSUMED: every exoskeleton value (link masses and inertias, friction, limits,\n"
        f"     reflected motor inertia {exo_s.reflected_inertia_kgm2:g} / "
        f"{exo_e.reflected_inertia_kgm2:g} kg m^2 applied as Pinocchio armature)\n"
        "     is an assumption: no ULEL parameters are published."
        " See rehab_app/exoskeleton.py. -->\n"
    )
    return header + ET.tostring(robot, encoding="unicode") + "\n"


def _comment(text: str) -> str:
    """Text that cannot end an XML comment early."""
    return text.replace("--", "- -")

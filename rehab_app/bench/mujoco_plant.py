"""The same generated URDF in MuJoCo: the speed benchmark's peer and the plant's
cross-check (``tests/test_reference_plants.py``).

MuJoCo is an optional dependency (``pip install 'rehab_app[bench]'``);
:class:`MujocoMissingError` says how to install it.

How the model is made equivalent to the engine's plant
(:class:`rehab_app.engine.plant.SimulatedArms`):

- the URDF (``arm.urdf_text``) is loaded with ``<compiler discardvisual="true"
  fusestatic="false" balanceinertia="false"/>``: no geometry, no contacts, the
  fixed-joint bodies kept as they are (their inertias add up the same);
- ``dof_armature`` is set to the reflected motor inertia (URDF cannot express it);
- MuJoCo's own joint limits and dry friction (``frictionloss``, which its URDF importer
  fills from ``<dynamics friction>``) are switched off: the end stops and the smooth
  Coulomb friction are applied as in the Pinocchio plant;
- ``opt.integrator = RK4``, ``opt.timestep = dt``, gravity ``−9.81 m/s²`` along ``z``;
- the **viscous** friction is MuJoCo's joint damping (``dof_damping``), which RK4
  evaluates at every stage, as the Pinocchio plant does; the **smooth Coulomb** term
  ``F_c·tanh(q̇/v_s)`` goes into ``qfrc_applied`` with the other torques and is therefore
  evaluated **once per step** (at the start of the step), not per stage. That is the only
  modelling difference; it shows as a small trajectory difference while a joint's
  velocity crosses zero.
"""

from __future__ import annotations

from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from rehab_app.arm import Arm
from rehab_app.errors import RehabError

if TYPE_CHECKING:
    import mujoco

MUJOCO_COMPILER = (
    '<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false"/>'
    "</mujoco>"
)


class MujocoMissingError(RehabError, ImportError):
    """MuJoCo is not installed (it is the optional ``bench`` extra)."""


def import_mujoco() -> ModuleType:
    """``import mujoco``, or :class:`MujocoMissingError` with the install command."""
    try:
        import mujoco
    except ImportError as exc:
        raise MujocoMissingError(
            f"MuJoCo is not installed ({exc}); install the benchmark extra: "
            "pip install 'rehab_app[bench]'"
        ) from None
    return mujoco


def mujoco_version() -> str | None:
    """MuJoCo's version, or ``None`` if it is not installed."""
    try:
        return import_mujoco().__version__
    except MujocoMissingError:
        return None


def build_mujoco_model(arm: Arm, dt_s: float) -> mujoco.MjModel:
    """MuJoCo model of ``arm``'s URDF, set up as described in the module docstring."""
    mj = import_mujoco()
    marker = '<robot name="rehab_arm">'
    if marker not in arm.urdf_text:
        raise ValueError("unexpected URDF: no <robot name=\"rehab_arm\"> element")
    model = mj.MjModel.from_xml_string(arm.urdf_text.replace(marker, marker + MUJOCO_COMPILER, 1))
    names = tuple(mj.mj_id2name(model, mj.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt))
    if names != arm.joint_names or model.nv != arm.n_joints:
        raise RuntimeError(f"unexpected joints in the MuJoCo model: {names}")
    joints = arm.exoskeleton.joints
    model.dof_armature[:] = [j.reflected_inertia_kgm2 for j in joints]
    model.dof_damping[:] = [j.viscous_nms_per_rad for j in joints]
    model.dof_frictionloss[:] = 0.0
    model.jnt_limited[:] = 0
    model.opt.integrator = mj.mjtIntegrator.mjINT_RK4
    model.opt.timestep = dt_s
    model.opt.gravity[:] = [0.0, 0.0, -float(np.linalg.norm(arm.model.gravity.linear))]
    return model

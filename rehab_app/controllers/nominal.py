"""The imperfect model a model-based controller is given.

A real device's controller never knows the patient's arm exactly. The nominal model is
the true arm with each body's mass (and with it, its first and second moments of mass)
scaled by ``1 ± mismatch``, the sign drawn per body from the session's seed; the
exoskeleton's reflected inertia and viscous friction are taken as known (datasheet),
Coulomb friction and the patient's own torque are not modelled. The controllers evaluate
it in closed form (:mod:`rehab_app.engine.kernels.dynamics`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from rehab_app.arm import Arm


def mass_factors(mismatch: float, seed: int, n_bodies: int = 2) -> np.ndarray:
    """``1 ± mismatch`` per body, the signs drawn from ``seed``."""
    if not 0.0 <= mismatch <= 0.9:
        raise ValueError(f"mismatch must be in [0, 0.9], got {mismatch}")
    signs = np.random.default_rng(seed).choice([-1.0, 1.0], size=n_bodies)
    return 1.0 + mismatch * signs


def nominal_model(arm: Arm, mismatch: float = 0.2, seed: int = 0) -> pin.Model:
    """A copy of ``arm``'s Pinocchio model with every body's mass scaled by
    :func:`mass_factors` (the arm's own model is not modified)."""
    model = arm.model.copy()
    for body, factor in enumerate(mass_factors(mismatch, seed, model.nbodies - 1), start=1):
        inertia = model.inertias[body]
        model.inertias[body] = pin.Inertia(
            inertia.mass * factor, inertia.lever, inertia.inertia * factor
        )
    return model

"""Baseline controllers to compare the AITSMC against, each on an imperfect nominal model:
their gains (the laws are in :mod:`rehab_app.engine.kernels.controllers`).

- ``pd-gravity``: PD plus nominal gravity compensation, ``u = K_p e + K_d ė + Ḡ(q)``.
- ``computed-torque``: feedback linearisation on the nominal model,
  ``u = M̄(q)(q̈_d + K_d ė + K_p e) + C̄(q, q̇) q̇ + Ḡ(q) + F̄(q̇)``.
- ``smc``: conventional sliding mode on a linear surface ``σ = ė + λe`` with a
  boundary layer, ``u = M̄(q)(q̈_d + λė) + C̄ q̇ + Ḡ + F̄ + K·sat(σ/φ)``; asymptotic, not
  finite-time, convergence on the surface (the paper's introduction).
"""

from __future__ import annotations

from typing import Annotated

import numpy as np

from rehab_app.controllers.base import Gains, JointGain, gain, per_joint


class PdGravityGains(Gains):
    kp_nm_per_rad: Annotated[JointGain, gain("K_p", unit="N·m/rad", step=1.0)] = (150.0, 80.0)
    kd_nms_per_rad: Annotated[JointGain, gain("K_d", unit="N·m·s/rad", step=0.1)] = (15.0, 8.0)

    def write_record(self, rec: np.void, dt_s: float) -> None:
        rec["kp"] = per_joint(self.kp_nm_per_rad)
        rec["kd"] = per_joint(self.kd_nms_per_rad)


class ComputedTorqueGains(Gains):
    """``natural_frequency_rad_s`` is ω_n of the linearised error dynamics."""

    natural_frequency_rad_s: Annotated[JointGain, gain(
        "ω_n", unit="rad/s", step=0.5, description="K_p = ω_n², K_d = 2ζω_n")] = 10.0
    damping_ratio: Annotated[float, gain("ζ damping ratio", step=0.05, gt=0.0, le=10.0)] = 1.0

    def write_record(self, rec: np.void, dt_s: float) -> None:
        wn = per_joint(self.natural_frequency_rad_s)
        rec["kp"] = wn**2
        rec["kd"] = 2.0 * self.damping_ratio * wn


class SmcGains(Gains):
    """``boundary_layer_rad_s`` is φ of ``sat(σ/φ)``."""

    lambda_per_s: Annotated[JointGain, gain(
        "λ", unit="1/s", step=0.5, description="Slope of the surface σ = ė + λe")] = 5.0
    switching_nm: Annotated[JointGain, gain(
        "K", unit="N·m", step=0.5, description="Switching gain")] = (5.0, 3.0)
    boundary_layer_rad_s: Annotated[float, gain(
        "φ boundary layer", unit="rad/s", step=0.01, gt=0.0, le=100.0)] = 0.05

    def write_record(self, rec: np.void, dt_s: float) -> None:
        rec["lam"] = per_joint(self.lambda_per_s)
        rec["switching"] = per_joint(self.switching_nm)
        rec["phi"] = self.boundary_layer_rad_s

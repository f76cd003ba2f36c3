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

from pydantic import Field

from rehab_app.controllers.base import Gains, JointGain


class PdGravityGains(Gains):
    kp_nm_per_rad: JointGain = (150.0, 80.0)
    kd_nms_per_rad: JointGain = (15.0, 8.0)


class ComputedTorqueGains(Gains):
    natural_frequency_rad_s: JointGain = Field(
        10.0, description="ω_n of the linearised error dynamics: K_p = ω_n², K_d = 2ζω_n"
    )
    damping_ratio: float = Field(1.0, gt=0.0, le=10.0)


class SmcGains(Gains):
    lambda_per_s: JointGain = Field(5.0, description="Slope λ of the surface σ = ė + λe")
    switching_nm: JointGain = Field((5.0, 3.0), description="Switching gain K")
    boundary_layer_rad_s: float = Field(0.05, gt=0.0, le=100.0, description="φ of sat(σ/φ)")

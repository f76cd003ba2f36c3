"""Adaptive integral terminal sliding-mode control (AITSMC), paper section 3.3: its gains
and adaptation laws (the maths is in :mod:`rehab_app.engine.kernels.controllers`).

Control, eqs. (34)–(35) with the boundary layer of section 4:
``u = M̂ q̈_r + Ĉ q̇_r + Ĥ + (θ̂ᵀφ)·s/(‖s‖ + ε)``. Adaptation, eq. (36):
``dM̂/dt = Γ_M s q̈_rᵀ`` (E3; printed with ``q̇_r``), ``dĈ/dt = Γ_C s q̇_rᵀ``,
``dĤ/dt = Γ_H s``, ``dθ̂/dt = Γ_θ φ ‖s‖`` with a 6×6 ``Γ_θ`` (E2).

Three adaptation laws are available (``adaptation``):

``"paper"`` (the default of ``aitsmc-paper``)
    Eq. (36) with erratum E3 corrected: the ``M̂`` law uses ``q̈_r``, which is what the
    Lyapunov proof (eqs. 39–40) needs to cancel ``sᵀM̃q̈_r``.
``"paper-literal"``
    Eq. (36) exactly as printed (``dM̂/dt = Γ_M s q̇_rᵀ``), to show the difference.
``"robust"`` (the only law of the ``aitsmc`` controller)
    Our design, for a sampled loop with real sensors. With a boundary layer ``s`` never
    reaches zero, so the paper's laws integrate forever (gain drift), and inside the
    layer the switching term is a velocity feedback of gain ``k = θ̂ᵀφ/ε`` that a loop
    sampled at ``dt`` can only sustain while ``k·dt/λ_min(M) < 2``. The robust law

    1. sizes the boundary layer from the sampling limit:
       ``ε_k = max(ε, θ̂ᵀφ·dt/(κ·m_min))``, where ``m_min`` is the smallest reflected
       motor inertia (a datasheet value that lower-bounds ``λ_min(M)``, since
       ``M = M_arm + diag(armature)``). Inside the layer the switching term is the
       linear feedback ``κ·m_min/dt·s``: κ (``sampling_margin``) sets the precision.
       The default κ = 1.5 keeps the loop gain 25 % below the limit for any arm
       (tuning tries up to 1.8, 10 % below);
    2. adapts ``θ̂`` only while ``‖s‖`` is outside that layer — there the switching
       term is saturated at ``θ̂ᵀφ``, the bound it has to raise — on
       ``‖s‖ − max(δ, ε_k)``, and clips ``θ̂`` to ``[0, θ_max]``. Inside the layer
       ``θ̂`` is constant, so it cannot creep on noise or on the residual error
       (Slotine & Li, *Applied Nonlinear Control*, §8.8: no adaptation inside the
       boundary layer);
    3. drives ``M̂, Ĉ, Ĥ`` with the dead-zoned ``s_Δ = s·max(0, 1 − δ/‖s‖)`` — ``δ``
       (``dead_zone``) a few times the noise of ``s``, so that they keep learning the
       feedforward from real errors but not from sensor noise — and projects them onto
       Frobenius-norm balls of radius ``estimate_max`` (standard parameter projection:
       bounded whatever the noise).

    4. integrates conditionally while the supervisor clips the command (anti-windup:
       a motor at its torque limit cannot act on what the law integrates, and what it
       integrated meanwhile would drive the arm once the limit lets go). For each joint
       ``j`` clipped on side ``σ_j = ±1``, an Euler increment of eq. (10)'s integrals
       whose sign is ``σ_j``, and row ``j`` of eq. (36)'s ``M̂, Ĉ, Ĥ`` while
       ``σ_j·s_j > 0`` (each of its terms moves ``u_j`` along ``s_j``) are skipped, and so
       is ``θ̂``, shared by the joints; what pulls the command back inside is taken. The
       surface stays eq. (10) and the bounds adaptive: only their growth waits while the
       drive cannot follow.

    ``ε`` is then only the smallest layer (default 0.01: the layer is sized from the
    sampling limit as soon as ``θ̂ᵀφ`` exceeds ``ε·κ·m_min/dt`` ≈ 3.6 N·m).

Erratum E1: the paper prints ``p = 7, q = 9``; the defaults here are ``p = 9, q = 7``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import field_validator

from rehab_app.controllers.base import JointGain, PositiveGain, gain, per_joint
from rehab_app.controllers.itsm import Alpha, Beta, Epsilon, SurfaceGains
from rehab_app.controllers.laws import ADAPTATIONS, N_PHI
from rehab_app.validation import refusal

Adaptation = Literal["robust", "paper", "paper-literal"]

ADAPTATION_HINT = ("robust: sampling-limited ε, no θ̂ adaptation inside it, dead zone and "
                   "projection; paper: eq. (36)")


def _rate(symbol: str, estimate: str) -> Any:
    return gain(f"Γ_{symbol}", step=0.1, description=f"Adaptation rate of {estimate}, eq. (36)")


class AitsmcGains(SurfaceGains):
    """Gains of the AITSMC: the paper's section 4 values (p, q, α, β, Γ) and the robust
    law's own (ε, κ, δ and the projection bounds), measured in the README's precision
    table. With the robust law, ε is the smallest boundary layer (it widens with the
    switching gain); ``gamma_theta`` is the diagonal of the 6×6 Γ_θ (erratum E2)."""

    gamma_M: Annotated[JointGain, _rate("M", "M̂")] = 10.0
    gamma_C: Annotated[JointGain, _rate("C", "Ĉ")] = 10.0
    gamma_H: Annotated[JointGain, _rate("H", "Ĥ")] = 10.0
    gamma_theta: Annotated[PositiveGain | tuple[PositiveGain, ...], gain(
        "Γ_θ (one value or six)",
        description="Diagonal of the 6×6 Γ_θ: one value for all, or six separated by ';'",
    )] = 10.0
    adaptation: Annotated[Adaptation, gain("Adaptation law", description=ADAPTATION_HINT)] = (
        "robust")
    alpha: Alpha = 10.0
    beta: Beta = 25.0
    epsilon: Epsilon = 0.01
    sampling_margin: Annotated[float, gain(
        "κ sampled loop gain (≤ 2)", step=0.1, gt=0.0, le=2.0,
        description="Robust law: the layer keeps θ̂ᵀφ·dt/(ε·m_min) at most κ; higher is more "
        "precise, 2 is the sampled loop's limit")] = 1.5
    dead_zone: Annotated[float, gain(
        "Dead zone δ", unit="rad/s", step=0.001, gt=0.0, le=100.0,
        description="Robust law: M̂, Ĉ, Ĥ do not adapt while ‖s‖ < δ")] = 0.01
    theta_max: Annotated[PositiveGain, gain(
        "θ̂ bound", step=1.0, description="Robust law: upper bound of each θ̂ entry")] = 50.0
    estimate_max: Annotated[PositiveGain, gain(
        "‖M̂‖, ‖Ĉ‖, ‖Ĥ‖ bound", step=1.0,
        description="Robust law: bound of the estimates' norms")] = 100.0

    @field_validator("gamma_theta")
    @classmethod
    def _six(cls, value):
        if isinstance(value, tuple) and len(value) != 6:
            raise refusal("one_or_entries",
                          f"must be one value or six (φ has 6 entries), got {len(value)}",
                          want="six", n=len(value))
        return value

    def write_record(self, rec: np.void, dt_s: float) -> None:
        """The surface, then Γ·dt of eq. (36), the adaptation law and the robust law's
        bounds."""
        super().write_record(rec, dt_s)
        rec["gamma_M_dt"] = per_joint(self.gamma_M) * dt_s
        rec["gamma_C_dt"] = per_joint(self.gamma_C) * dt_s
        rec["gamma_H_dt"] = per_joint(self.gamma_H) * dt_s
        rec["gamma_theta_dt"] = per_joint(self.gamma_theta, N_PHI) * dt_s
        rec["adaptation"] = ADAPTATIONS[self.adaptation]
        rec["dead_zone"] = self.dead_zone
        rec["theta_max"] = self.theta_max
        rec["estimate_max"] = self.estimate_max
        rec["sampling_margin"] = self.sampling_margin


class PaperAitsmcGains(AitsmcGains):
    """The AITSMC with the paper's own adaptation law, whatever else is configured."""

    adaptation: Annotated[Literal["paper", "paper-literal"],
                          gain("Adaptation law", description=ADAPTATION_HINT)] = "paper"
    alpha: Alpha = 3.0
    beta: Beta = 1.0
    epsilon: Epsilon = 0.1

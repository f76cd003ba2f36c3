r"""The controllers' laws: AITSMC (paper section 3.3), ITSM (Theorem 1) and three
baselines on a nominal model. One function each; :func:`control` dispatches on ``kind``.

Sliding surface, eq. (10), with ``η = −ė(0)`` so that ``s(0) = 0`` (Remark 2):
``s = ė + α∫sig(ė)^{q/p}dt + β∫sig(e)^{q/(2p−q)}dt + η``; reference signals, eq. (13):
``q̇_r = s + q̇``, ``q̈_r = q̈_d + α·sig(ė)^{q/p} + β·sig(e)^{q/(2p−q)}``; regressor, eq. (18):
``φ = [1, 1+‖s‖, 1+‖s‖‖q̇_r‖, 1+‖q̇_r‖, 1+‖q̇_r‖², 1+‖q̈_r‖]``. The integrals advance by
explicit Euler after ``s`` is used, so ``s(0) = 0`` holds at the first step.

AITSMC control, eqs. (34)–(35) with the boundary layer of section 4:
``u = M̂q̈_r + Ĉq̇_r + Ĥ + (θ̂ᵀφ)·s/(‖s‖ + ε)``; adaptation, eq. (36), explicit Euler:
``dM̂/dt = Γ_M s q̈_rᵀ`` (erratum E3; ``q̇_r`` as printed with ``paper-literal``),
``dĈ/dt = Γ_C s q̇_rᵀ``, ``dĤ/dt = Γ_H s``, ``dθ̂/dt = Γ_θ φ‖s‖`` (6×6 ``Γ_θ``, erratum E2).
The robust law (see :mod:`rehab_app.controllers.aitsmc`) sizes the layer from the
sampling limit, ``ε_k = max(ε, θ̂ᵀφ·dt/(κ·m_min))``, adapts ``θ̂`` only outside it (on
``‖s‖ − max(δ, ε_k)``), drives ``M̂, Ĉ, Ĥ`` with the dead-zoned
``s_Δ = s·max(0, 1 − δ/‖s‖)``, and projects the estimates onto bounded sets. While the
supervisor clips joint ``j``'s command (``|u_j| > u_max_j``) it integrates conditionally:
no increment of eq. (10)'s integrals or of eq. (36) that pushes ``u_j`` further out.

ITSM, eqs. (25)–(26) with the boundary layer: ``u = M̄q̈_r + C̄q̇_r + H̄ + θᵀφ·s/(‖s‖+ε)``
with a fixed ``θ`` and ``H̄ = Ḡ + F̄`` of the nominal model. Baselines: ``pd-gravity``
``u = K_p e + K_d ė + Ḡ``; ``computed-torque`` ``u = M̄(q̈_d + K_d ė + K_p e) + C̄q̇ + Ḡ + F̄``;
``smc`` ``u = M̄(q̈_d + λė) + C̄q̇ + Ḡ + F̄ + K·sat(σ/φ)`` on ``σ = ė + λe``.
"""

from __future__ import annotations

import math

from rehab_app.controllers.laws import (
    AITSMC,
    COMPUTED_TORQUE,
    ITSM,
    N_PHI,
    PAPER_LITERAL,
    PD_GRAVITY,
    ROBUST,
    SMC,
)
from rehab_app.engine.jit import kernel, struct
from rehab_app.engine.kernels import dynamics
from rehab_app.engine.kernels.maths import N_JOINTS, norm2, sig

J = (N_JOINTS,)

CONTROLLER = struct(
    ("kind", "i8"),
    ("dt_s", "f8"),
    # Sliding surface (AITSMC, ITSM).
    ("a_de", "f8"),  # q/p
    ("a_e", "f8"),  # q/(2p − q)
    ("alpha", "f8", J),
    ("beta", "f8", J),
    ("epsilon", "f8"),
    # AITSMC: Γ·dt of eq. (36), the adaptation law and the robust law's bounds.
    ("gamma_M_dt", "f8", J),
    ("gamma_C_dt", "f8", J),
    ("gamma_H_dt", "f8", J),
    ("gamma_theta_dt", "f8", (N_PHI,)),
    ("adaptation", "i8"),
    ("dead_zone", "f8"),
    ("theta_max", "f8"),
    ("estimate_max", "f8"),
    ("sampling_margin", "f8"),  # κ
    ("m_min", "f8"),  # smallest reflected motor inertia, kg·m²
    ("u_max", "f8", J),  # the supervisor's torque limit, N·m (anti-windup)
    # ITSM.
    ("theta", "f8", (N_PHI,)),
    # Baselines.
    ("kp", "f8", J),
    ("kd", "f8", J),
    ("lam", "f8", J),
    ("switching", "f8", J),
    ("phi", "f8"),
)

CONTROLLER_STATE = struct(
    ("int_de", "f8", J),  # ∫ sig(ė)^(q/p) dt
    ("int_e", "f8", J),  # ∫ sig(e)^(q/(2p−q)) dt
    ("eta", "f8", J),
    ("M_hat", "f8", (N_JOINTS, N_JOINTS)),
    ("C_hat", "f8", (N_JOINTS, N_JOINTS)),
    ("H_hat", "f8", J),
    ("theta_hat", "f8", (N_PHI,)),
    # Signals of the last step (telemetry; also the law's scratch space).
    ("e", "f8", J),
    ("de", "f8", J),
    ("s", "f8", J),
    ("dq_r", "f8", J),
    ("ddq_r", "f8", J),
    ("phi", "f8", (N_PHI,)),
    ("ddq_cmd", "f8", J),  # computed torque, smc: the commanded acceleration
    ("switching_gain", "f8"),
)


@kernel
def reset(c, cs, de0) -> None:
    """Start from the first velocity error ``ė(0)``: ``η = −ė(0)``, integrals and all
    estimates zero (section 4)."""
    for j in range(N_JOINTS):
        cs.int_de[j] = 0.0
        cs.int_e[j] = 0.0
        cs.eta[j] = -de0[j]
        cs.H_hat[j] = 0.0
        cs.s[j] = math.nan
        for k in range(N_JOINTS):
            cs.M_hat[j, k] = 0.0
            cs.C_hat[j, k] = 0.0
    for k in range(N_PHI):
        cs.theta_hat[k] = 0.0
    cs.switching_gain = math.nan


@kernel
def reference_signals(c, cs, e, de, dq, ddq_d, s, dq_r, ddq_r) -> None:
    """``s`` (10), ``q̇_r`` and ``q̈_r`` (13) into the last three arrays."""
    for j in range(N_JOINTS):
        s[j] = de[j] + c.alpha[j] * cs.int_de[j] + c.beta[j] * cs.int_e[j] + cs.eta[j]
        dq_r[j] = s[j] + dq[j]
        ddq_r[j] = (ddq_d[j] + c.alpha[j] * sig(de[j], c.a_de)
                    + c.beta[j] * sig(e[j], c.a_e))


@kernel
def integrate(c, cs, e, de, held) -> None:
    """One Euler step of the integrals of eq. (10). ``held[j]`` (−1, 0 or +1): joint
    ``j``'s command is clipped on that side; an increment that would push ``s_j`` (and
    so the command) further that way is skipped (conditional integration)."""
    for j in range(N_JOINTS):
        sig_de = sig(de[j], c.a_de)
        sig_e = sig(e[j], c.a_e)
        if not held[j] * sig_de > 0.0:
            cs.int_de[j] += sig_de * c.dt_s
        if not held[j] * sig_e > 0.0:
            cs.int_e[j] += sig_e * c.dt_s


@kernel
def surface(c, cs, e, de, dq, ddq_d, s, dq_r, ddq_r) -> None:
    """``s`` (10), ``q̇_r`` and ``q̈_r`` (13) into the last three arrays; then one Euler
    step of the integrals."""
    reference_signals(c, cs, e, de, dq, ddq_d, s, dq_r, ddq_r)
    integrate(c, cs, e, de, (0.0, 0.0))


@kernel
def regressor(norm_s: float, dq_r, ddq_r, phi) -> None:
    """``φ(s, q̇_r, q̈_r)`` of eq. (18) into ``phi`` (shape ``(6,)``)."""
    norm_dq_r = norm2(dq_r[0], dq_r[1])
    norm_ddq_r = norm2(ddq_r[0], ddq_r[1])
    phi[0] = 1.0
    phi[1] = 1.0 + norm_s
    phi[2] = 1.0 + norm_s * norm_dq_r
    phi[3] = 1.0 + norm_dq_r
    phi[4] = 1.0 + norm_dq_r * norm_dq_r
    phi[5] = 1.0 + norm_ddq_r


@kernel
def boundary_layer(c, gain: float) -> float:
    """The layer ``ε`` in use: the robust law widens it so that the inner gain
    ``θ̂ᵀφ/ε`` keeps the sampled loop gain at most ``κ`` (limit ≈ 2)."""
    if c.adaptation != ROBUST:
        return c.epsilon
    return max(c.epsilon, gain * c.dt_s / (c.sampling_margin * c.m_min))


@kernel
def _norm_sq(x) -> float:
    """Squared Frobenius norm of a 2×2 matrix or a vector."""
    total = 0.0
    for v in x.flat:
        total += v * v
    return total


@kernel
def _project_matrix(x, bound: float) -> None:
    """Scale the 2×2 ``x`` back onto the ball ``‖x‖ ≤ bound``."""
    norm_sq = _norm_sq(x)
    if norm_sq > bound * bound:
        factor = bound / math.sqrt(norm_sq)
        for i in range(N_JOINTS):
            for j in range(N_JOINTS):
                x[i, j] *= factor


@kernel
def _project_vector(x, bound: float) -> None:
    norm_sq = _norm_sq(x)
    if norm_sq > bound * bound:
        factor = bound / math.sqrt(norm_sq)
        for i in range(x.shape[0]):
            x[i] *= factor


@kernel
def adapt(c, cs, s, norm_s: float, dq_r, ddq_r, phi, epsilon: float, held) -> None:
    """One explicit-Euler step of the adaptation laws, eq. (36). The robust law drives
    ``M̂, Ĉ, Ĥ`` with ``s_Δ`` of width ``δ`` and ``θ̂`` with ``s_Δ`` of width
    ``max(δ, ε)`` (``ε``: the layer in use), then projects. With joint ``i``'s command
    clipped on side ``held[i]`` it does not raise what pushes that command further
    out: row ``i`` of ``M̂, Ĉ, Ĥ`` while ``s_i`` points that way, and the shared ``θ̂``
    (conditional integration; the paper's laws ignore ``held``)."""
    scale = 1.0
    if c.adaptation == ROBUST:
        if norm_s <= c.dead_zone:
            return  # s_Δ = 0 inside the dead zone
        scale = 1.0 - c.dead_zone / norm_s
    m_signal = dq_r if c.adaptation == PAPER_LITERAL else ddq_r  # erratum E3
    winding = False
    for i in range(N_JOINTS):
        s_a = s[i] * scale if c.adaptation == ROBUST else s[i]
        if c.adaptation == ROBUST and held[i] * s_a > 0.0:
            winding = True  # each term of row i moves u_i along s_i: hold the row
            continue
        for j in range(N_JOINTS):
            cs.M_hat[i, j] += c.gamma_M_dt[i] * (s_a * m_signal[j])
            cs.C_hat[i, j] += c.gamma_C_dt[i] * (s_a * dq_r[j])
        cs.H_hat[i] += c.gamma_H_dt[i] * s_a
    if c.adaptation != ROBUST:
        for k in range(N_PHI):
            cs.theta_hat[k] += c.gamma_theta_dt[k] * (norm_s * phi[k])
        return
    # θ̂ bounds the switching term: it grows only while the term is saturated, i.e. with
    # ‖s‖ outside the layer in use (Slotine & Li §8.8), and stays in [0, θ_max].
    excess = norm_s - max(c.dead_zone, epsilon)
    if excess > 0.0 and not winding:
        for k in range(N_PHI):
            cs.theta_hat[k] = min(cs.theta_hat[k] + c.gamma_theta_dt[k] * (excess * phi[k]),
                                  c.theta_max)
    _project_matrix(cs.M_hat, c.estimate_max)
    _project_matrix(cs.C_hat, c.estimate_max)
    _project_vector(cs.H_hat, c.estimate_max)


@kernel
def estimate_norm(c, cs) -> float:
    """Largest Frobenius norm among ``M̂, Ĉ, Ĥ, θ̂`` (0 for a non-adaptive controller)."""
    if c.kind != AITSMC:
        return 0.0
    largest = max(_norm_sq(cs.M_hat), _norm_sq(cs.C_hat), _norm_sq(cs.H_hat),
                  _norm_sq(cs.theta_hat))
    return math.sqrt(largest)


@kernel
def _surface_and_regressor(c, cs, q, dq, q_d, dq_d, ddq_d) -> float:
    """Errors, eqs. (10), (13) and (18) into ``cs``; returns ``‖s‖``. The integrals
    advance once the command is known (:func:`integrate`)."""
    for j in range(N_JOINTS):
        cs.e[j] = q_d[j] - q[j]
        cs.de[j] = dq_d[j] - dq[j]
    reference_signals(c, cs, cs.e, cs.de, dq, ddq_d, cs.s, cs.dq_r, cs.ddq_r)
    norm_s = norm2(cs.s[0], cs.s[1])
    regressor(norm_s, cs.dq_r, cs.ddq_r, cs.phi)
    return norm_s


@kernel
def _clipped_side(c, u_j: float, j: int) -> float:
    """The side (−1, +1) on which the supervisor clips joint ``j``'s command ``u_j``,
    0 if it does not; always 0 for the paper's laws (eq. 36 as printed)."""
    if c.adaptation != ROBUST or abs(u_j) <= c.u_max[j]:
        return 0.0
    return 1.0 if u_j > 0.0 else -1.0


@kernel
def aitsmc(c, cs, q, dq, q_d, dq_d, ddq_d, u) -> None:
    norm_s = _surface_and_regressor(c, cs, q, dq, q_d, dq_d, ddq_d)
    s, dq_r, ddq_r, phi = cs.s, cs.dq_r, cs.ddq_r, cs.phi
    gain = 0.0
    for k in range(N_PHI):
        gain += cs.theta_hat[k] * phi[k]
    epsilon = boundary_layer(c, gain)
    for i in range(N_JOINTS):  # eqs. (34)-(35)
        u[i] = ((cs.M_hat[i, 0] * ddq_r[0] + cs.M_hat[i, 1] * ddq_r[1])
                + (cs.C_hat[i, 0] * dq_r[0] + cs.C_hat[i, 1] * dq_r[1])
                + cs.H_hat[i] + (gain / (norm_s + epsilon)) * s[i])
    held = (_clipped_side(c, u[0], 0), _clipped_side(c, u[1], 1))
    integrate(c, cs, cs.e, cs.de, held)
    adapt(c, cs, s, norm_s, dq_r, ddq_r, phi, epsilon, held)
    cs.switching_gain = gain


@kernel
def itsm(c, cs, nominal, q, dq, q_d, dq_d, ddq_d, u) -> None:
    norm_s = _surface_and_regressor(c, cs, q, dq, q_d, dq_d, ddq_d)
    s, dq_r, ddq_r, phi = cs.s, cs.dq_r, cs.ddq_r, cs.phi
    gain = 0.0
    for k in range(N_PHI):
        gain += c.theta[k] * phi[k]
    m11, m12, m22 = dynamics.mass_matrix(nominal, q[1])
    k_c = dynamics.coriolis_factor(nominal, q[1])
    g1, g2 = dynamics.gravity(nominal, q[0], q[1])
    switching = gain / (norm_s + c.epsilon)
    u[0] = ((m11 * ddq_r[0] + m12 * ddq_r[1])
            + (k_c * dq[1] * dq_r[0] + k_c * (dq[0] + dq[1]) * dq_r[1])
            + g1 + nominal.viscous[0] * dq[0] + switching * s[0])
    u[1] = ((m12 * ddq_r[0] + m22 * ddq_r[1]) - k_c * dq[0] * dq_r[0]
            + g2 + nominal.viscous[1] * dq[1] + switching * s[1])
    integrate(c, cs, cs.e, cs.de, (0.0, 0.0))
    cs.switching_gain = gain


@kernel
def control(c, cs, nominal, q, dq, q_d, dq_d, ddq_d, u) -> None:
    """The commanded torque ``u`` of controller ``c`` from the measured state and the
    reference; advances its state by one step and updates its telemetry."""
    if c.kind == AITSMC:
        aitsmc(c, cs, q, dq, q_d, dq_d, ddq_d, u)
    elif c.kind == ITSM:
        itsm(c, cs, nominal, q, dq, q_d, dq_d, ddq_d, u)
    elif c.kind == PD_GRAVITY:
        g1, g2 = dynamics.gravity(nominal, q[0], q[1])
        u[0] = c.kp[0] * (q_d[0] - q[0]) + c.kd[0] * (dq_d[0] - dq[0]) + g1
        u[1] = c.kp[1] * (q_d[1] - q[1]) + c.kd[1] * (dq_d[1] - dq[1]) + g2
    elif c.kind == COMPUTED_TORQUE:
        ddq_cmd = cs.ddq_cmd
        for j in range(N_JOINTS):
            ddq_cmd[j] = ddq_d[j] + c.kd[j] * (dq_d[j] - dq[j]) + c.kp[j] * (q_d[j] - q[j])
        dynamics.inverse_dynamics(nominal, q, dq, ddq_cmd, u)
    else:  # SMC
        ddq_cmd = cs.ddq_cmd
        for j in range(N_JOINTS):
            de = dq_d[j] - dq[j]
            cs.s[j] = de + c.lam[j] * (q_d[j] - q[j])
            ddq_cmd[j] = ddq_d[j] + c.lam[j] * de
        dynamics.inverse_dynamics(nominal, q, dq, ddq_cmd, u)
        for j in range(N_JOINTS):
            u[j] += c.switching[j] * min(max(cs.s[j] / c.phi, -1.0), 1.0)

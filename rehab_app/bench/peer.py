"""The peer of the speed benchmark: what a user would write instead of this engine.

A plain Python loop around MuJoCo: the same generated URDF (reflected motor inertia as
``dof_armature``, viscous friction as ``dof_damping``, the smooth Coulomb friction added
to ``qfrc_applied`` once per step), ``mj_step`` with RK4 at the session's step, the same
robust AITSMC (eqs. 10, 13, 18, 34–36 with the dead zone, the sampling-limited boundary
layer and projection) and the same reference (sinusoids inside a quintic envelope), in
plain Python floats, recording ``q, q_d, dq, dq_d, u`` of every step into a NumPy array.
No patient model, supervisor or run folder: it does less than the engine's loop.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rehab_app.arm import Arm
from rehab_app.bench.mujoco_plant import build_mujoco_model, import_mujoco
from rehab_app.controllers.aitsmc import AitsmcGains
from rehab_app.protocols import Session


@dataclasses.dataclass(frozen=True)
class PeerRun:
    wall_s: float
    steps: int
    samples: np.ndarray  # (steps, 10): q, q_d, dq, dq_d, u (shoulder, elbow each)

    @property
    def us_per_step(self) -> float:
        return 1e6 * self.wall_s / max(self.steps, 1)

    def rmse_deg(self) -> list[float]:
        e = self.samples[:, 2:4] - self.samples[:, 0:2]
        return [float(x) for x in np.degrees(np.sqrt(np.mean(e * e, axis=0)))]


def _smoothstep(x: float) -> tuple[float, float, float]:
    x = min(max(x, 0.0), 1.0)
    return (x**3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2,
            60 * x * (1 - x) * (1 - 2 * x))


def _aitsmc_gains(session: Session) -> AitsmcGains:
    gains = session.controller.gains
    if not isinstance(gains, AitsmcGains):
        raise ValueError(f"the peer runs the AITSMC, not {session.controller.name}")
    return gains


def _one_value(name: str, value: float | tuple[float, ...]) -> float:
    """A gain the peer applies to both joints (its loop has no per-joint gains)."""
    if isinstance(value, tuple):
        raise ValueError(f"the peer takes one {name} for both joints, got {list(value)}")
    return float(value)


def run_peer(session: Session, arm: Arm | None = None) -> PeerRun:
    """Run ``session``'s protocol (sinusoids without holds) and default gains in the peer
    loop; returns the wall time of the loop and its samples."""
    mj = import_mujoco()
    arm = arm if arm is not None else Arm(session.subject)
    dt = session.plant.dt_s
    model = build_mujoco_model(arm, dt)
    data = mj.MjData(model)
    exo = arm.exoskeleton
    coulomb = [j.coulomb_nm for j in exo.joints]
    inv_vs = 1.0 / exo.coulomb_smoothing_rad_s
    motions = []
    for j, motion in enumerate(session.protocol.motions()):
        q0 = math.radians(session.protocol.start_posture_deg.array_deg()[j])
        if motion is None or motion.hold_s:
            raise ValueError("the peer runs protocols of sinusoids without holds")
        a, b = (math.radians(x) for x in motion.range_deg)
        motions.append((q0, a, b, 2 * math.pi / motion.period_s, motion.active_s,
                        motion.ramp_s))
    g = _aitsmc_gains(session)
    alpha, beta = _one_value("alpha", g.alpha), _one_value("beta", g.beta)
    eps, delta = g.epsilon, g.dead_zone
    a_de, a_e = g.q / g.p, g.q / (2 * g.p - g.q)
    gm, gc = _one_value("gamma_M", g.gamma_M) * dt, _one_value("gamma_C", g.gamma_C) * dt
    gh, gt = _one_value("gamma_H", g.gamma_H) * dt, _one_value("gamma_theta", g.gamma_theta) * dt
    theta_max, est_max = g.theta_max, g.estimate_max
    layer_gain = dt / (g.sampling_margin * min(arm.model.armature))
    M = [[0.0, 0.0], [0.0, 0.0]]
    C = [[0.0, 0.0], [0.0, 0.0]]
    H = [0.0, 0.0]
    theta = [0.0] * 6
    int_de, int_e = [0.0, 0.0], [0.0, 0.0]
    eta = [0.0, 0.0]
    steps = round(session.run_duration_s / dt)
    out = np.empty((steps, 10))

    def reference(j: int, t: float) -> tuple[float, float, float]:
        q0, a, b, w, active, r = motions[j]
        if t >= active:
            return q0, 0.0, 0.0
        amp = 0.5 * (b - a)
        c, s = math.cos(w * t), math.sin(w * t)
        raw, draw, ddraw = a + amp * (1 - c), amp * w * s, amp * w * w * c
        up, dup, ddup = _smoothstep(t / r)
        down, ddown, dddown = _smoothstep((active - t) / r)
        wv = up * down
        dw = (dup * down - up * ddown) / r
        ddw = (ddup * down - 2 * dup * ddown + up * dddown) / (r * r)
        rel = raw - q0
        return q0 + wv * rel, dw * rel + wv * draw, ddw * rel + 2 * dw * draw + wv * ddraw

    data.qpos[:] = [m[0] for m in motions]
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * dt
        q0, q1 = data.qpos
        v0, v1 = data.qvel
        (qd0, dqd0, ddqd0), (qd1, dqd1, ddqd1) = reference(0, t), reference(1, t)
        e0, e1, de0, de1 = qd0 - q0, qd1 - q1, dqd0 - v0, dqd1 - v1
        if k == 0:
            eta = [-de0, -de1]
        sde0 = math.copysign(abs(de0) ** a_de, de0)
        sde1 = math.copysign(abs(de1) ** a_de, de1)
        se0 = math.copysign(abs(e0) ** a_e, e0)
        se1 = math.copysign(abs(e1) ** a_e, e1)
        s0 = de0 + alpha * int_de[0] + beta * int_e[0] + eta[0]
        s1 = de1 + alpha * int_de[1] + beta * int_e[1] + eta[1]
        r0, r1 = s0 + v0, s1 + v1
        rr0 = ddqd0 + alpha * sde0 + beta * se0
        rr1 = ddqd1 + alpha * sde1 + beta * se1
        int_de[0] += sde0 * dt
        int_de[1] += sde1 * dt
        int_e[0] += se0 * dt
        int_e[1] += se1 * dt
        ns = math.hypot(s0, s1)
        nr = math.hypot(r0, r1)
        nrr = math.hypot(rr0, rr1)
        phi = (1.0, 1 + ns, 1 + ns * nr, 1 + nr, 1 + nr * nr, 1 + nrr)
        gain = sum(a * b for a, b in zip(theta, phi, strict=True))
        layer = max(eps, gain * layer_gain)
        k_sw = gain / (ns + layer)
        u0 = M[0][0] * rr0 + M[0][1] * rr1 + C[0][0] * r0 + C[0][1] * r1 + H[0] + k_sw * s0
        u1 = M[1][0] * rr0 + M[1][1] * rr1 + C[1][0] * r0 + C[1][1] * r1 + H[1] + k_sw * s1
        if ns > delta:  # robust adaptation: dead zone, then projection
            scale = 1 - delta / ns
            a0, a1 = s0 * scale, s1 * scale
            for i, si in ((0, a0), (1, a1)):
                M[i][0] += gm * si * rr0
                M[i][1] += gm * si * rr1
                C[i][0] += gc * si * r0
                C[i][1] += gc * si * r1
                H[i] += gh * si
            excess = ns - max(delta, layer)  # θ̂ only outside the layer in use
            if excess > 0:
                for i in range(6):
                    theta[i] = min(theta[i] + gt * excess * phi[i], theta_max)
            for X in (M, C):
                norm = math.sqrt(sum(x * x for row in X for x in row))
                if norm > est_max:
                    for row in X:
                        row[0] *= est_max / norm
                        row[1] *= est_max / norm
            norm = math.hypot(*H)
            if norm > est_max:
                H = [h * est_max / norm for h in H]
        data.qfrc_applied[0] = u0 - coulomb[0] * math.tanh(v0 * inv_vs)
        data.qfrc_applied[1] = u1 - coulomb[1] * math.tanh(v1 * inv_vs)
        mj.mj_step(model, data)
        out[k] = (q0, q1, qd0, qd1, v0, v1, dqd0, dqd1, u0, u1)
    wall = time.perf_counter() - t0
    return PeerRun(wall, steps, out)

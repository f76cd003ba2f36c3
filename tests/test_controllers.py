"""Controller equations against hand-computed values, and the paper's errata pinned."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from pydantic import ValidationError

from rehab_app.controllers import (
    AitsmcConfig,
    AitsmcGains,
    AitsmcPaperConfig,
    ItsmGains,
    PaperAitsmcGains,
    default_config,
)
from rehab_app.controllers.nominal import mass_factors, nominal_model
from rehab_app.engine.controller import ControlLaw
from rehab_app.engine.jit import records
from rehab_app.engine.kernels import controllers as ck
from rehab_app.engine.kernels import dynamics
from rehab_app.engine.kernels.maths import sig
from rehab_app.engine.model import arm_record, two_link
from rehab_app.session_files import session_from_data
from rehab_app.subject import Subject

DT = 0.001


def AITSMC(gains: AitsmcGains, dt: float = DT) -> ControlLaw:
    config = (AitsmcPaperConfig(gains=PaperAitsmcGains(**gains.model_dump(exclude_unset=True)))
              if gains.adaptation != "robust" else AitsmcConfig(gains=gains))
    return ControlLaw(config, dt_s=dt)


def test_signed_power_at_negative_zero_and_positive_arguments():
    for x, expected in ((-8.0, -2.0), (-1e-12, -1e-4), (0.0, 0.0), (1e-12, 1e-4), (8.0, 2.0)):
        assert sig(x, 1 / 3) == pytest.approx(expected, rel=1e-12)
    assert sig(0.0, 7 / 9) == 0.0
    # The real x^(q/p) for odd p, q: (-x)^(7/9) = -(x^(7/9)).
    assert sig(-0.3, 7 / 9) == pytest.approx(-(0.3 ** (7 / 9)))
    assert np.isfinite([sig(-1e300, 7 / 11), sig(1e300, 7 / 11)]).all()


def _hand(x: float, a: float) -> float:
    return math.copysign(abs(x) ** a, x)


def test_first_steps_of_the_paper_law_match_hand_computed_values():
    """s (10), q̇_r and q̈_r (13), φ (18), u (34–35), one step of (36), E3 corrected."""
    gains = AitsmcGains(adaptation="paper")
    ctl = AITSMC(gains, DT)
    q0, dq0 = np.array([0.1, 0.2]), np.array([0.0, 0.0])
    q_d0, dq_d0 = np.array([0.1, 0.2]), np.array([0.02, -0.01])
    ctl.reset(q0, dq0, q_d0, dq_d0)  # η = −ė(0) = [−0.02, 0.01]

    q, dq = np.array([0.1, 0.2]), np.array([0.05, -0.1])
    q_d, dq_d, ddq_d = np.array([0.15, 0.1]), np.array([0.1, 0.0]), np.array([0.2, -0.3])
    u = ctl.compute(q, dq, q_d, dq_d, ddq_d)

    a, b = 7 / 9, 7 / 11
    e = [0.05, -0.1]
    de = [0.05, 0.1]
    eta = [-0.02, 0.01]
    s = [de[i] + eta[i] for i in range(2)]  # the integrals are still zero
    dq_r = [s[i] + dq[i] for i in range(2)]
    ddq_r = [ddq_d[i] + 3.0 * _hand(de[i], a) + 1.0 * _hand(e[i], b) for i in range(2)]
    ns = math.hypot(*s)
    nr = math.hypot(*dq_r)
    nrr = math.hypot(*ddq_r)
    phi = [1.0, 1 + ns, 1 + ns * nr, 1 + nr, 1 + nr**2, 1 + nrr]
    np.testing.assert_allclose(ctl.state["s"], s, rtol=1e-12)
    np.testing.assert_allclose(u, 0.0)  # all estimates start at zero (section 4)

    # One Euler step of eq. (36) with Γ = 10 I and E3 (q̈_r in the M̂ law).
    np.testing.assert_allclose(ctl.state["M_hat"], [[10 * DT * s[i] * ddq_r[j] for j in range(2)]
                                           for i in range(2)], rtol=1e-12)
    np.testing.assert_allclose(ctl.state["C_hat"], [[10 * DT * s[i] * dq_r[j] for j in range(2)]
                                           for i in range(2)], rtol=1e-12)
    np.testing.assert_allclose(ctl.state["H_hat"], [10 * DT * s[i] for i in range(2)], rtol=1e-12)
    np.testing.assert_allclose(ctl.state["theta_hat"], [10 * DT * p * ns for p in phi], rtol=1e-12)
    np.testing.assert_allclose(ctl.state["int_de"], [DT * _hand(x, a) for x in de], rtol=1e-12)
    np.testing.assert_allclose(ctl.state["int_e"], [DT * _hand(x, b) for x in e], rtol=1e-12)

    # Second step, same measurement: u = M̂q̈_r + Ĉq̇_r + Ĥ + θ̂ᵀφ s/(‖s‖ + ε).
    M_hat, C_hat, H_hat, theta = (ctl.state[name].copy()
                                  for name in ("M_hat", "C_hat", "H_hat", "theta_hat"))
    s2 = [de[i] + 3.0 * ctl.state["int_de"][i] + 1.0 * ctl.state["int_e"][i] + eta[i]
          for i in range(2)]
    dq_r2 = [s2[i] + dq[i] for i in range(2)]
    ns2, nr2 = math.hypot(*s2), math.hypot(*dq_r2)
    phi2 = [1.0, 1 + ns2, 1 + ns2 * nr2, 1 + nr2, 1 + nr2**2, 1 + nrr]
    k = sum(t * p for t, p in zip(theta, phi2, strict=True))
    u2 = ctl.compute(q, dq, q_d, dq_d, ddq_d)
    expected = [
        sum(M_hat[i, j] * ddq_r[j] + C_hat[i, j] * dq_r2[j] for j in range(2))
        + H_hat[i] + k * s2[i] / (ns2 + 0.1)
        for i in range(2)
    ]
    np.testing.assert_allclose(u2, expected, rtol=1e-12)
    assert ctl.state["switching_gain"] == pytest.approx(k)


def test_eta_makes_the_sliding_variable_start_at_zero():
    """Remark 2: η = −ė(0) ⇒ s(0) = 0, for any initial velocity error."""
    ctl = AITSMC(AitsmcGains(), DT)
    q, dq = np.array([0.3, 0.1]), np.array([0.4, -0.7])
    q_d, dq_d = np.array([0.2, 0.5]), np.array([-0.1, 0.2])
    ctl.reset(q, dq, q_d, dq_d)
    ctl.compute(q, dq, q_d, dq_d, np.zeros(2))
    np.testing.assert_allclose(ctl.state["s"], 0.0, atol=1e-15)


def test_erratum_e1_p_and_q_as_printed_are_rejected_and_defaults_are_9_and_7():
    gains = AitsmcGains()
    assert (gains.p, gains.q) == (9, 7)
    with pytest.raises(ValidationError, match="erratum"):
        AitsmcGains(p=7, q=9)
    for p, q in ((8, 7), (9, 6), (9, 9), (7, -1), (0, 0)):
        with pytest.raises(ValidationError):
            AitsmcGains(p=p, q=q)
    ctl = AITSMC(gains, DT)
    a_de, a_e = ctl.constants["a_de"], ctl.constants["a_e"]
    assert 0 < a_de < 1 and 0 < a_e < 1
    assert a_de == pytest.approx(7 / 9) and a_e == pytest.approx(7 / 11)


def test_erratum_e2_gamma_theta_has_six_entries():
    AitsmcGains(gamma_theta=(1, 2, 3, 4, 5, 6))
    with pytest.raises(ValidationError, match="six"):
        AitsmcGains(gamma_theta=(1, 2, 3, 4, 5))
    assert AITSMC(AitsmcGains(), DT).state["theta_hat"].shape == (6,)


@pytest.mark.parametrize(("adaptation", "signal"), [("paper", "ddq_r"), ("paper-literal", "dq_r")])
def test_erratum_e3_m_hat_law_uses_ddq_r_unless_paper_literal(adaptation, signal):
    ctl = AITSMC(AitsmcGains(adaptation=adaptation), DT)
    zeros = np.zeros(2)
    ctl.reset(zeros, zeros, zeros, np.array([0.0, 0.0]))
    q, dq = np.array([0.0, 0.0]), np.array([-0.2, 0.1])
    q_d, dq_d, ddq_d = np.array([0.1, -0.1]), zeros, np.array([1.0, 2.0])
    ctl.compute(q, dq, q_d, dq_d, ddq_d)
    s = ctl.state["s"]
    dq_r = s + dq
    ddq_r = ddq_d + 3.0 * np.array([sig(x, 7 / 9) for x in dq_d - dq]) + np.array(
        [sig(x, 7 / 11) for x in q_d - q])
    used = {"ddq_r": ddq_r, "dq_r": dq_r}[signal]
    np.testing.assert_allclose(ctl.state["M_hat"], 10 * DT * np.outer(s, used), rtol=1e-12)
    np.testing.assert_allclose(ctl.state["C_hat"], 10 * DT * np.outer(s, dq_r), rtol=1e-12)


def test_erratum_e5_the_boundary_layer_switching_term_is_a_linear_feedback_inside():
    """Inside ‖s‖ < ε, θ̂ᵀφ·s/(‖s‖+ε) ≈ (θ̂ᵀφ/ε)·s: linear, so only bounded tracking."""
    ctl = AITSMC(AitsmcGains(adaptation="paper", gamma_M=1e-9, gamma_C=1e-9, gamma_H=1e-9),
                 DT)
    zeros = np.zeros(2)
    ctl.reset(zeros, zeros, zeros, zeros)
    ctl.state["theta_hat"][:] = [1.0, 0, 0, 0, 0, 0]
    u_small = ctl.compute(zeros, np.array([-1e-4, 0.0]), zeros, zeros, zeros)
    ratio = u_small[0] / ctl.state["s"][0]
    assert ratio == pytest.approx(1.0 / 0.1, rel=1e-2)


def test_robust_law_does_not_adapt_inside_the_dead_zone():
    ctl = AITSMC(AitsmcGains(), DT)
    zeros = np.zeros(2)
    ctl.reset(zeros, zeros, zeros, zeros)
    ctl.compute(zeros, np.array([-0.005, 0.0]), zeros, zeros, zeros)  # ‖s‖ = 0.005 < δ = 0.01
    assert not ctl.state["theta_hat"].any() and not ctl.state["M_hat"].any()
    ctl.compute(zeros, np.array([-0.3, 0.0]), zeros, zeros, zeros)  # ‖s‖ ≈ 0.3 > δ
    norm_s = np.linalg.norm(ctl.state["s"])
    s_delta = ctl.state["s"] * (1 - 0.01 / norm_s)
    assert ctl.state["H_hat"] == pytest.approx(10 * DT * s_delta)


def test_robust_law_adapts_theta_only_outside_the_layer_in_use():
    """θ̂ grows on ‖s‖ − max(δ, ε_k) (the switching term saturated), and not at all inside
    the widened layer, where M̂, Ĉ, Ĥ still learn from s_Δ."""
    ctl = AITSMC(AitsmcGains(), DT)
    zeros = np.zeros(2)
    ctl.reset(zeros, zeros, zeros, zeros)
    theta = np.full(6, 5.0)
    ctl.state["theta_hat"][:] = theta
    ctl.compute(zeros, np.array([-0.05, 0.0]), zeros, zeros, zeros)
    phi, norm_s = ctl.state["phi"], np.linalg.norm(ctl.state["s"])
    eps_k = ck.boundary_layer(ctl.constants, float(theta @ phi))
    assert 0.01 < norm_s < eps_k  # past the dead zone, inside the widened layer
    np.testing.assert_array_equal(ctl.state["theta_hat"], theta)
    assert ctl.state["H_hat"].any()

    ctl.reset(zeros, zeros, zeros, zeros)
    ctl.state["theta_hat"][:] = theta
    ctl.compute(zeros, np.array([-2.0, 0.0]), zeros, zeros, zeros)
    phi, norm_s = ctl.state["phi"], np.linalg.norm(ctl.state["s"])
    eps_k = ck.boundary_layer(ctl.constants, float(theta @ phi))
    assert norm_s > eps_k
    np.testing.assert_allclose(ctl.state["theta_hat"], theta + 10 * DT * (norm_s - eps_k) * phi,
                               rtol=1e-12)


def test_robust_law_sizes_the_boundary_layer_from_the_sampling_limit():
    for kappa in (0.5, 1.8):
        ctl = AITSMC(AitsmcGains(sampling_margin=kappa), DT)
        m_min = ctl.constants["m_min"]
        assert m_min == pytest.approx(0.2)  # the elbow's reflected inertia
        gain = 1000.0
        eps = ck.boundary_layer(ctl.constants, gain)
        assert eps == pytest.approx(gain * DT / (kappa * m_min))
        assert gain / eps * DT / m_min == pytest.approx(kappa)  # loop gain kept at κ
        assert ck.boundary_layer(ctl.constants, 1e-3) == 0.01  # small gains: the configured ε
    with pytest.raises(ValidationError, match="sampling_margin"):
        AitsmcGains(sampling_margin=2.5)  # the sampled loop's limit is about 2


def test_robust_law_refuses_a_device_without_motor_inertia(paper_session):
    """m_min bounds λ_min(M) from below; without it the layer cannot be sized (a clear
    error, not a ZeroDivisionError on the first step)."""
    from rehab_app.arm import Arm

    arm = Arm()
    arm.model.armature[:] = 0.0
    with pytest.raises(ValueError, match="reflected motor inertia, which is 0"):
        arm_record(paper_session, arm)
    paper = paper_session.with_changes(controller=default_config("aitsmc-paper"))
    assert arm_record(paper, arm)["controller"]["m_min"][0] == 0.0


def test_erratum_e6_lemma_2_needs_r2_plus_alpha_r_plus_beta():
    """On s ≡ 0, ṡ = ë + α·sig(ė)^{q/p} + β·sig(e)^{q/(2p−q)} = 0 (eq. 10): with exponents
    near 1 the error obeys ë + αė + βe = 0, so Lemma 2 needs r² + αr + β Hurwitz, not the
    printed r² + βr + α. Along a solution of the former ``s`` stays at 0; along one of
    the latter it does not."""
    alpha, beta = 3.0, 1.0
    gains = AitsmcGains(p=999, q=997, alpha=alpha, beta=beta)  # exponents 0.998, 0.996
    t = np.arange(0.0, 3.0, DT)

    def drift(a1: float, a0: float) -> float:
        """max |s| along e(t) solving ë + a1·ė + a0·e = 0 from e = 0.1, ė = 0."""
        roots = np.roots([1.0, a1, a0])
        c = np.linalg.solve([[1, 1], roots], [0.1, 0.0])
        e = np.real(c[0] * np.exp(roots[0] * t) + c[1] * np.exp(roots[1] * t))
        de = np.real(c[0] * roots[0] * np.exp(roots[0] * t)
                     + c[1] * roots[1] * np.exp(roots[1] * t))
        ctl = AITSMC(gains, DT)
        zeros = np.zeros(2)
        ctl.reset(zeros, zeros, zeros, zeros)
        ctl.state["eta"][:] = 0.0
        s = []
        for k in range(len(t)):  # q = −e, q̇ = −ė against a zero reference
            ctl.compute(np.array([-e[k], 0.0]), np.array([-de[k], 0.0]), zeros, zeros, zeros)
            s.append(ctl.state["s"][0])
        return float(np.max(np.abs(s)))

    assert drift(alpha, beta) < 2e-3  # r² + αr + β: s stays at 0 (Euler and exponent error)
    assert drift(beta, alpha) > 5e-2  # r² + βr + α, as printed: it does not


def test_robust_law_projects_estimates_onto_their_bounds():
    gains = AitsmcGains(theta_max=2.0, estimate_max=1.0, gamma_H=1e5, gamma_theta=1e5)
    ctl = AITSMC(gains, DT)
    zeros = np.zeros(2)
    ctl.reset(zeros, zeros, zeros, zeros)
    for _ in range(5):
        ctl.compute(zeros, np.array([-5.0, 3.0]), zeros, zeros, zeros)
    assert ctl.state["theta_hat"].max() <= 2.0 + 1e-12
    assert np.linalg.norm(ctl.state["H_hat"]) <= 1.0 + 1e-12


def test_estimates_are_effective_values_not_the_arms_parameters(arm, paper_session):
    """E4: M, C, H vary with the state; the adapted M̂ is not M(q) at any posture."""
    from rehab_app.engine.runner import SessionRunner

    runner = SessionRunner(paper_session.with_changes(duration_s=10.0), runs_dir=None,
                           keep_samples=False)
    runner.run()
    M_hat = runner.arm_state()["controller"]["M_hat"].copy()
    assert np.linalg.norm(M_hat) > 0.1  # it adapted (measured 0.55 after 10 s)
    # Not an inertia matrix: not symmetric, or not positive definite (measured: both).
    asymmetric = np.abs(M_hat - M_hat.T).max() > 0.05
    indefinite = np.linalg.eigvalsh(0.5 * (M_hat + M_hat.T)).min() <= 0.0
    assert asymmetric or indefinite, M_hat
    # And adapting moved it away from every M(q) of the arm's range, not towards one:
    # farther from the nearest than a zero estimate is (measured 0.99 against 0.62 kg·m²;
    # the armature alone keeps ‖M(q)‖ above 0.5, so a mere distance bound would hold for
    # M̂ = 0).
    postures = [np.array([a, b]) for a in np.linspace(-0.5, 2.6, 30)
                for b in np.linspace(0.0, 2.5, 30)]
    nearest = min(np.linalg.norm(M_hat - arm.mass_matrix(q)) for q in postures)
    zero_estimate = min(np.linalg.norm(arm.mass_matrix(q)) for q in postures)
    assert nearest > zero_estimate + 0.2, (nearest, zero_estimate)


def test_itsm_uses_the_nominal_model_and_a_fixed_theta(arm):
    config = default_config("itsm")
    ctl = ControlLaw(config, arm, DT)
    q, dq = np.array([0.4, 0.6]), np.array([0.1, -0.2])
    ctl.reset(q, dq, q, dq)
    u = ctl.compute(q, dq, q, dq, np.zeros(2))  # s = 0, e = 0 ⇒ u = C̄q̇ + Ḡ + F̄
    model = nominal_model(arm, config.nominal_mismatch, seed=0)
    data = model.createData()
    expected = (pin.computeCoriolisMatrix(model, data, q, dq) @ dq
                + pin.computeGeneralizedGravity(model, data, q) + np.asarray(model.damping) * dq)
    np.testing.assert_allclose(u, expected, atol=1e-12)
    assert ItsmGains().theta == (3.0, 1.0, 0.5, 1.0, 0.5, 0.5)


def test_nominal_model_is_deliberately_wrong_by_the_mismatch(arm):
    assert set(np.round(np.abs(mass_factors(0.2, seed=3) - 1), 12)) == {0.2}
    q = np.array([1.0, 0.5])
    wrong = nominal_model(arm, 0.2, seed=3)
    gravity = pin.computeGeneralizedGravity(wrong, wrong.createData(), q)
    assert not np.allclose(gravity, arm.gravity(q))
    exact = nominal_model(arm, 0.0)
    np.testing.assert_allclose(pin.computeGeneralizedGravity(exact, exact.createData(), q),
                               arm.gravity(q), atol=1e-12)


@pytest.mark.parametrize("subject", [Subject(), Subject(height_m=1.58, mass_kg=52.0,
                                                         sex="female", anthropometry="de_leva")],
                         ids=["winter-male", "de-leva-female"])
def test_the_closed_form_dynamics_equal_pinocchio(subject):
    """The nominal models' closed form (kernels/dynamics.py) against Pinocchio's CRBA,
    Coriolis matrix, gravity, RNEA and ABA on the same arm."""
    from rehab_app.arm import Arm

    arm = Arm(subject)
    p = records(np.zeros(1, dynamics.TWO_LINK))
    two_link(arm.model, p[0])
    rng = np.random.default_rng(3)
    out = np.zeros(2)
    for _ in range(20):
        q, dq, ddq = rng.uniform(-1.0, 2.5, 2), rng.uniform(-3, 3, 2), rng.uniform(-9, 9, 2)
        m11, m12, m22 = dynamics.mass_matrix(p[0], q[1])
        np.testing.assert_allclose([[m11, m12], [m12, m22]], arm.mass_matrix(q), atol=1e-12)
        k = dynamics.coriolis_factor(p[0], q[1])
        C = k * np.array([[dq[1], dq[0] + dq[1]], [-dq[0], 0.0]])
        np.testing.assert_allclose(C, arm.coriolis_matrix(q, dq), atol=1e-12)
        np.testing.assert_allclose(dynamics.gravity(p[0], q[0], q[1]), arm.gravity(q),
                                   atol=1e-11)
        dynamics.inverse_dynamics(p[0], q, dq, ddq, out)
        rnea = pin.rnea(arm.model, arm.data, q, dq, ddq) + np.asarray(arm.model.damping) * dq
        np.testing.assert_allclose(out, rnea, atol=1e-10)
        tau = rng.uniform(-20, 20, 2)
        np.testing.assert_allclose(dynamics.forward_dynamics(p[0], *q, *dq, *tau),
                                   arm.forward_dynamics(q, dq, tau), rtol=1e-10, atol=1e-9)
        # Property 2: Ṁ − 2C is skew-symmetric (Ṁ by a central difference along q̇).
        h = 1e-6
        Mp = np.array(dynamics.mass_matrix(p[0], q[1] + h * dq[1]))
        Mm = np.array(dynamics.mass_matrix(p[0], q[1] - h * dq[1]))
        dM = (Mp - Mm) / (2 * h)
        M_dot = np.array([[dM[0], dM[1]], [dM[1], dM[2]]])
        N = M_dot - 2 * C
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7)


@pytest.mark.parametrize("name", ["pd-gravity", "computed-torque", "smc"])
def test_baselines_hold_a_static_posture_with_the_nominal_gravity(arm, name):
    config = default_config(name).model_copy(update={"nominal_mismatch": 0.0})
    ctl = ControlLaw(config, arm, DT)
    q = np.array([0.7, 0.9])
    zeros = np.zeros(2)
    ctl.reset(q, zeros, q, zeros)
    np.testing.assert_allclose(ctl.compute(q, zeros, q, zeros, zeros), arm.gravity(q),
                               atol=1e-9)


def test_gains_update_keeps_the_controllers_state():
    ctl = AITSMC(AitsmcGains(), DT)
    zeros = np.zeros(2)
    ctl.reset(zeros, zeros, zeros, zeros)
    for _ in range(10):
        ctl.compute(zeros, np.array([-1.0, 0.5]), zeros, zeros, zeros)
    theta = ctl.state["theta_hat"].copy()
    ctl.set_gains(AitsmcGains(alpha=5.0, epsilon=0.2))
    np.testing.assert_array_equal(ctl.state["theta_hat"], theta)
    np.testing.assert_array_equal(ctl.constants["alpha"], [5.0, 5.0])


def test_aitsmc_paper_keeps_the_papers_law_whatever_gains_are_given():
    """A partial ``gains`` object for aitsmc-paper still gets the paper's adaptation law;
    the robust law is refused there (it is ``aitsmc``)."""
    session = session_from_data({"format_version": 1, "protocol": {"elbow": {
        "range_deg": [5, 85], "period_s": 10, "repetitions": 1}},
        "controller": {"name": "aitsmc-paper", "gains": {"alpha": 4.0}}})
    assert session.controller.gains.adaptation == "paper"
    assert session.controller.gains.alpha == 4.0
    with pytest.raises(Exception, match="adaptation"):
        session_from_data({"format_version": 1, "protocol": {"elbow": {
            "range_deg": [5, 85], "period_s": 10, "repetitions": 1}},
            "controller": {"name": "aitsmc-paper", "gains": {"adaptation": "robust"}}})

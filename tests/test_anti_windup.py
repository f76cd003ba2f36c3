"""The robust AITSMC's anti-windup: while the supervisor clips its command, the law
stops integrating what pushes the command further out (conditional integration)."""

from __future__ import annotations

import numpy as np
import pytest

from rehab_app.controllers import AitsmcConfig, AitsmcPaperConfig, default_config
from rehab_app.engine.controller import ControlLaw
from rehab_app.engine.runner import Runner, Status
from rehab_app.plant import Encoder
from rehab_app.safety import SafetyConfig
from rehab_app.session_files import load_session
from tests.conftest import SESSIONS

ZEROS = np.zeros(2)


def _step(law: ControlLaw, q, dq) -> np.ndarray:
    law.reset(ZEROS, ZEROS, ZEROS, ZEROS)
    law.state["theta_hat"][:] = 5.0
    return law.compute(np.asarray(q), np.asarray(dq), ZEROS, ZEROS, ZEROS)


def test_robust_law_holds_what_winds_its_clipped_command_up():
    """Shoulder clipped high (s > 0): its ∫sig(ė) and row of M̂, Ĉ, Ĥ and the shared θ̂
    stay put, while its ∫sig(e) (e < 0: it pulls the command back in) and the
    unclipped elbow integrate as without limits."""
    free = AitsmcConfig()
    limited, unlimited = (ControlLaw(free, torque_limit_nm=(1.0, 100.0)), ControlLaw(free))
    q, dq = (0.05, 0.01), (-1.0, 0.2)  # e = (−0.05, −0.01), ė = (1, −0.2)
    u = _step(limited, q, dq)
    _step(unlimited, q, dq)
    assert u[0] > 1.0 and abs(u[1]) < 100.0  # the shoulder is clipped, the elbow is not
    held, ran = limited.state, unlimited.state
    assert ran["int_de"][0] > 0.0 and held["int_de"][0] == 0.0
    assert held["int_e"][0] == ran["int_e"][0] < 0.0
    assert ran["H_hat"][0] > 0.0 and held["H_hat"][0] == 0.0
    assert ran["M_hat"][0].any() and not held["M_hat"][0].any() and not held["C_hat"][0].any()
    assert (ran["theta_hat"] > 5.0).any()
    np.testing.assert_array_equal(held["theta_hat"], np.full(6, 5.0))
    for name in ("int_de", "int_e", "H_hat"):
        assert held[name][1] == ran[name][1] != 0.0  # the elbow as without limits
    np.testing.assert_array_equal(held["M_hat"][1], ran["M_hat"][1])


def test_robust_law_clipped_low_holds_the_other_side():
    """The mirror case: clipped low (s < 0, from η), ė > 0 raises s (taken), e < 0 lowers
    it (held), and nothing of the shoulder's row or θ̂ adapts."""
    law = ControlLaw(AitsmcConfig(), torque_limit_nm=(1.0, 100.0))
    law.reset(ZEROS, np.array([-2.0, 0.0]), ZEROS, ZEROS)  # η = −ė(0) = (−2, 0)
    law.state["theta_hat"][:] = 5.0
    u = law.compute(np.array([0.05, 0.0]), np.array([-1.0, 0.0]), ZEROS, ZEROS, ZEROS)
    assert law.state["s"][0] < 0.0 and u[0] < -1.0
    assert law.state["int_de"][0] > 0.0 and law.state["int_e"][0] == 0.0
    assert law.state["H_hat"][0] == 0.0
    np.testing.assert_array_equal(law.state["theta_hat"], np.full(6, 5.0))


def test_the_papers_law_ignores_the_torque_limits():
    """aitsmc-paper stays eq. (36) as printed: the same state with or without limits."""
    laws = [ControlLaw(AitsmcPaperConfig(), torque_limit_nm=limit)
            for limit in ((0.1, 0.1), None)]
    for law in laws:
        law.reset(ZEROS, ZEROS, ZEROS, ZEROS)
        for k in range(50):
            u = law.compute(np.array([0.05, -0.02]), np.array([-1.0, 0.3]), ZEROS, ZEROS,
                            ZEROS)
        assert np.abs(u).max() > 0.1
    for name in ("int_de", "int_e", "M_hat", "C_hat", "H_hat", "theta_hat"):
        np.testing.assert_array_equal(laws[0].state[name], laws[1].state[name])


SEEDS = range(1, 11)


def _limited_sessions(controller: str) -> list:
    """resisting-elbow with a realistic encoder and torque limits 15 / 6 N·m."""
    base = load_session(SESSIONS / "resisting-elbow.json")
    encoder = Encoder(resolution_deg=0.001, noise_std_deg=0.0005)
    return [base.with_changes(seed=seed, controller=default_config(controller),
                              plant=base.plant.model_copy(update={"encoder": encoder}),
                              safety=SafetyConfig(torque_limit_nm=(15.0, 6.0)))
            for seed in SEEDS]


@pytest.mark.slow
def test_robust_aitsmc_survives_tight_torque_limits_as_often_as_smc():
    """Seeds 1–10, 36 s each: the patient out-pushes a 6 N·m elbow now and then, which
    faults any law for sustained saturation; the robust law must not add chattering
    faults of its own (measured: aitsmc 7/10 completed, smc 6/10; without anti-windup
    aitsmc 3/10 with 3 chattering faults)."""
    results = Runner(_limited_sessions("aitsmc") + _limited_sessions("smc")).run()
    aitsmc, smc = results[:len(SEEDS)], results[len(SEEDS):]
    completed = [sum(r.status == Status.COMPLETED for r in rs) for rs in (aitsmc, smc)]
    assert completed[0] >= max(completed[1], 7), completed
    assert not [r.reason for r in aitsmc if "chattering" in (r.reason or "")]
    assert all("saturated" in r.reason for rs in (aitsmc, smc) for r in rs
               if r.status != Status.COMPLETED)

"""Closed-loop behaviour, headless, with numeric thresholds.

The population test runs 20 generated subjects × the four patient conditions through the
paper's protocol as a sweep (batches of arms on every core).
"""

from __future__ import annotations

import pytest

from rehab_app.controllers import AitsmcPaperConfig, PaperAitsmcGains, default_config
from rehab_app.engine.runner import Status, run_session
from rehab_app.engine.sweep import population_runs, run_sweep
from rehab_app.human import CONDITION_KINDS
from rehab_app.metrics import row_ran_as_planned
from rehab_app.plant import Encoder, PlantOptions
from rehab_app.population import subjects
from rehab_app.session_files import load_session
from tests.conftest import SESSIONS, slow_except

STEADY_RMSE_DEG = 0.05
"""The robust AITSMC's steady-state RMSE bound on any subject and condition (measured:
below 0.004° on the paper's protocol for 40 of them, README's precision table)."""


def test_robust_aitsmc_tracks_the_paper_reproduction(paper_session):
    assert paper_session.controller.name == "aitsmc"
    result = run_session(paper_session, runs_dir=None, keep_samples=False)
    m = result.metrics
    assert result.status == Status.COMPLETED, result.reason
    assert max(m.rmse_steady_deg) <= 0.005, m.rmse_steady_deg  # measured 0.0005°
    assert max(m.max_abs_error_deg) < 0.5
    assert m.peak_torque_nm[0] < 20 and m.peak_torque_nm[1] < 10


@pytest.mark.slow
def test_robust_aitsmc_is_stable_across_a_population_and_every_condition(paper_session):
    runs = population_runs(paper_session, subjects(20, seed=0), seed=0,
                           conditions=CONDITION_KINDS, duration_s=21.0)
    rows = run_sweep(runs)
    assert len(rows) == 80
    steady = [max(r["rmse_steady_deg_shoulder"], r["rmse_steady_deg_elbow"]) for r in rows]
    failures = [(r["subject"], r["condition"], r["status"], r["fault_reason"], s)
                for r, s in zip(rows, steady, strict=True)
                if not row_ran_as_planned(r) or s > STEADY_RMSE_DEG]
    assert not failures, failures
    peak = max(max(r["peak_torque_nm_shoulder"], r["peak_torque_nm_elbow"]) for r in rows)
    assert peak < 30.0  # N·m, well inside the 40 / 25 limits


def test_paper_law_chatters_at_1_khz_and_the_supervisor_stops_it(paper_session):
    """What the paper's own adaptation (E3 corrected) does on the default arm: tracking
    stays good (< 0.1° steady RMSE) but θ̂ grows without bound (gain drift inside the
    boundary layer) until the switching gain exceeds the 1 kHz sampling limit at about
    18 s; the torque then chatters and the supervisor stops the session."""
    session = paper_session.with_changes(controller=AitsmcPaperConfig())
    result = run_session(session, runs_dir=None)
    assert result.status == Status.FAULT
    assert "chattering" in result.reason
    assert 12.0 < result.metrics.stopped_at_s < 25.0
    assert result.metrics.rmse_steady_deg is not None, "no steady-state window was reached"
    assert max(result.metrics.rmse_steady_deg) < 0.1
    gain = result.samples["switching_gain"]
    assert gain[int(5 / 0.001)] < gain[int(15 / 0.001)]  # still growing


def test_paper_literal_law_behaves_like_the_corrected_one_on_this_arm(paper_session):
    """Eq. (36) exactly as printed (M̂ driven by q̇_r, erratum E3): on the default arm it
    also tracks while its gain drifts and is stopped for chattering, at about the same
    time; the printed M̂ law is not what destabilises it here, the gain drift is."""
    literal = AitsmcPaperConfig(gains=PaperAitsmcGains(adaptation="paper-literal"))
    result = run_session(paper_session.with_changes(controller=literal), runs_dir=None,
                         keep_samples=False)
    assert result.status == Status.FAULT and "chattering" in result.reason
    assert 12.0 < result.metrics.stopped_at_s < 25.0


@pytest.mark.parametrize(
    ("name", "steady_rmse_deg"),
    [("itsm", 0.2), ("pd-gravity", 1.5), ("computed-torque", 1.5), ("smc", 0.5)],
)
def test_baselines_track_the_paper_reproduction_with_a_wrong_model(paper_session, name,
                                                                   steady_rmse_deg):
    result = run_session(paper_session.with_changes(controller=default_config(name)),
                         runs_dir=None, keep_samples=False)
    assert result.status == Status.COMPLETED, result.reason
    assert max(result.metrics.rmse_steady_deg) <= steady_rmse_deg


def test_robust_aitsmc_copes_with_a_high_resolution_noisy_encoder(paper_session):
    """0.001° steps (a 17-bit encoder behind a gearbox) and 0.0005° noise: still tracks, and
    the torque is rougher than with ideal sensors (the switching term is a high-gain
    velocity feedback inside the boundary layer, eq. 35) but far below the chattering
    limit (see also tests/test_sensors.py)."""
    options = PlantOptions(encoder=Encoder(resolution_deg=0.001, noise_std_deg=0.0005))
    noisy = run_session(paper_session.with_changes(plant=options, duration_s=21.0),
                        runs_dir=None, keep_samples=False)
    ideal = run_session(paper_session.with_changes(duration_s=21.0), runs_dir=None,
                        keep_samples=False)
    assert noisy.ran_as_planned, noisy.reason
    assert max(noisy.metrics.rmse_steady_deg) <= 0.01
    assert min(noisy.metrics.chattering_rms_nm) > 10 * max(
        ideal.metrics.chattering_rms_nm)
    assert max(noisy.metrics.chattering_rms_nm) < 0.3


def test_a_coarse_encoder_through_the_drives_low_pass_chatters_and_is_stopped(paper_session):
    """A 0.01° encoder differentiated through the drive's 50 Hz low-pass (the first
    version's only estimator): the speed is rough enough for the sampled loop to buzz,
    and the supervisor stops it for chattering. The default Kalman filter completes the
    same session (tests/test_sensors.py)."""
    encoder = Encoder(resolution_deg=0.01, velocity_estimator="low-pass")
    result = run_session(paper_session.with_changes(plant=PlantOptions(encoder=encoder),
                                                    duration_s=21.0),
                         runs_dir=None, keep_samples=False)
    assert result.status == Status.FAULT and "torque chattering" in result.reason


SHIPPED = ["spastic-elbow", "rigid-shoulder", "resisting-elbow", "shoulder-elbow"]


@pytest.mark.parametrize("name", slow_except({"rigid-shoulder", "resisting-elbow"},
                                             [(n,) for n in SHIPPED], SHIPPED))
def test_shipped_sessions_complete(name):
    result = run_session(load_session(SESSIONS / f"{name}.json"), runs_dir=None,
                         keep_samples=False)
    assert result.status == Status.COMPLETED, result.reason
    assert max(result.metrics.rmse_steady_deg) <= STEADY_RMSE_DEG

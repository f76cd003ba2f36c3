"""`rehab-app tune`: the search improves on the default gains for a spastic patient, never
proposes gains that fault, is reproducible, and says what it did."""

from __future__ import annotations

import json
import math

import pytest

from rehab_app.cli import main
from rehab_app.engine.runner import Status, run_session
from rehab_app.errors import InvalidInputError
from rehab_app.session_files import load_session
from rehab_app.tuning import SAMPLING_MARGIN_MAX, SPACES, Candidate, pareto, tune
from tests.conftest import SESSIONS

SPASTIC = SESSIONS / "spastic-elbow.json"


@pytest.fixture(scope="module")
def spastic_result():
    return tune(load_session(SPASTIC), budget=24, duration_s=10.0, seed=0)


def test_tuning_improves_on_the_default_gains_for_a_spastic_patient(spastic_result):
    r = spastic_result
    assert r.current.origin == "current" and r.current.feasible
    assert r.best is not None and r.best.score_deg < 0.9 * r.current.score_deg
    assert len(r.candidates) == 24
    assert {c.origin for c in r.candidates} == {"current", "sobol", "refine"}
    # Inside the search box; the sampled loop gain keeps its 10 % margin to the limit.
    for c in r.candidates:
        for d in SPACES["aitsmc"]:
            assert d.low <= c.gains[d.name] <= d.high
        assert c.gains["sampling_margin"] <= SAMPLING_MARGIN_MAX


def test_the_proposed_gains_do_not_fault_on_the_whole_session(spastic_result):
    """The best gains, run on the full 61 s protocol (not only the 10 s searched)."""
    session = load_session(SPASTIC)
    tuned = session.with_changes(controller={
        "name": "aitsmc", "gains": spastic_result.best_gains().model_dump(mode="json")})
    result = run_session(tuned, runs_dir=None, keep_samples=False)
    assert result.status == Status.COMPLETED, result.reason
    assert max(result.metrics.peak_torque_nm) < 0.8 * 25.0


def test_infeasible_candidates_are_never_the_best():
    """A torque limit the search cannot meet (a session limiting the elbow to 2 N·m):
    every candidate is infeasible and none is proposed."""
    session = load_session(SPASTIC).with_changes(safety={"torque_limit_nm": [40.0, 2.0]})
    result = tune(session, budget=8, duration_s=4.0)
    assert all(not c.feasible for c in result.candidates)
    assert result.best is None and result.best_gains() is None


@pytest.mark.slow
def test_the_search_is_reproducible_with_its_seed(spastic_result):
    again = tune(load_session(SPASTIC), budget=24, duration_s=10.0, seed=0)
    assert [c.gains for c in again.candidates] == [c.gains for c in spastic_result.candidates]
    assert [c.score_deg for c in again.candidates] == [
        c.score_deg for c in spastic_result.candidates]
    other = tune(load_session(SPASTIC), budget=8, duration_s=4.0, seed=1)
    assert other.candidates[1].gains != spastic_result.candidates[1].gains


def test_the_papers_own_law_is_not_tuned():
    from rehab_app.controllers import default_config

    session = load_session(SPASTIC).with_changes(controller=default_config("aitsmc-paper"))
    with pytest.raises(InvalidInputError, match="aitsmc-paper is the paper's own law"):
        tune(session, budget=8)


def _candidate(i: int, score: float, peak: float, feasible: bool = True) -> Candidate:
    return Candidate(i, "sobol", {}, "completed", None, score, (peak, 1.0), (0.0, 0.0),
                     (0.0, 0.0), () if feasible else ("too much",))


def test_the_pareto_front_keeps_only_the_undominated_feasible_candidates():
    cands = [_candidate(0, 1.0, 10.0), _candidate(1, 0.5, 12.0), _candidate(2, 0.7, 13.0),
             _candidate(3, 0.1, 9.0, feasible=False), _candidate(4, 0.2, 20.0),
             _candidate(5, math.inf, 5.0)]
    # 3 is infeasible, 5 was not measured, 2 is beaten by 1 (less error, less torque).
    assert [c.index for c in pareto(cands)] == [0, 1, 4]


@pytest.mark.slow
def test_the_tune_command_prints_the_best_gains_and_writes_the_plot(tmp_path, capsys):
    save = tmp_path / "tuned.json"
    code = main(["tune", "--session", str(SPASTIC), "--budget", "8", "--duration", "4",
                 "--out", str(tmp_path), "--save", str(save), "--quiet"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "best:" in out and "| # | from | gains |" in out
    data = json.loads((tmp_path / "tune.json").read_text())
    assert len(data["candidates"]) == 8 and data["best"]["feasible"]
    assert (tmp_path / "tune.png").stat().st_size > 10_000
    tuned = load_session(save)
    assert tuned.description.startswith("Gains from rehab-app tune (8 candidates, seed 0")
    assert tuned.controller.gains.alpha == pytest.approx(data["best"]["gains"]["alpha"])
    # An existing file is never replaced.
    assert main(["tune", "--session", str(SPASTIC), "--budget", "8", "--out", str(tmp_path),
                 "--save", str(save), "--quiet"]) == 2
    assert "--save" in capsys.readouterr().err

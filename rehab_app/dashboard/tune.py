"""Tuning for this patient, from the dashboard: :func:`rehab_app.tuning.tune` in a thread
of its own (the candidates run in worker processes, so the page stays live), its
progress, and what it proposes.

The job only proposes: the gains reach the form when the user accepts them
(:meth:`rehab_app.dashboard.state.DashboardState.apply_tuning`), and a session started
with them records that they came from tuning.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
from typing import Any

import numpy as np

from rehab_app.protocols import Session
from rehab_app.tuning import TuneResult, describe, trade_off_pixels, tune

BUDGET = 64
DURATION_S = 20.0
_SERIALS = itertools.count(1)


@dataclasses.dataclass
class TuningJob:
    """One search (see the module docstring); read its fields from any thread."""

    session: Session
    started_by: int | None
    budget: int = BUDGET
    duration_s: float = DURATION_S
    done: int = 0
    result: TuneResult | None = None
    error: str | None = None
    figure: np.ndarray | None = None
    revision: int = 0
    """Bumped whenever what the job shows changes."""
    serial: int = dataclasses.field(default_factory=lambda: next(_SERIALS))
    """Tells this search from the one before."""

    def __post_init__(self) -> None:
        self._thread = threading.Thread(target=self._run, name="dashboard-tuning",
                                        daemon=True)

    def start(self) -> TuningJob:
        self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    @property
    def finished(self) -> bool:
        return self.result is not None or self.error is not None

    def wait(self, timeout: float | None = None) -> bool:
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _progress(self, done: int, total: int) -> None:
        self.done = done
        self.revision += 1

    def _run(self) -> None:
        try:
            result = tune(self.session, budget=self.budget, duration_s=self.duration_s,
                          progress=self._progress)
            self.figure = trade_off_pixels(result)
            self.result = result
        except Exception as exc:  # shown to the user; the dashboard goes on
            self.error = f"{type(exc).__name__}: {exc}"
        self.revision += 1

    @property
    def percent(self) -> float:
        return round(100.0 * self.done / self.budget, 1)

    @property
    def proposed_gains(self) -> dict[str, Any] | None:
        """The best candidate's complete gains (JSON values), or None."""
        if self.result is None or self.result.best is None:
            return None
        return self.result.best_gains().model_dump(mode="json")

    def note(self) -> str:
        """What a session started with the proposed gains records."""
        r = self.result
        assert r is not None and r.best is not None
        return (f"gains from tuning for this patient: {len(r.candidates)} candidates of "
                f"{r.duration_s:g} s, seed {r.seed}; {r.score_label} "
                f"{r.current.score_deg:.3g}° with the previous gains, {r.best.score_deg:.3g}° "
                f"with these ({describe(r.best.gains)})")

    def summary(self) -> str:
        """Markdown: the progress, or the proposed gains next to the current ones."""
        if self.error is not None:
            return f"Tuning failed: {self.error}"
        if self.result is None:
            return (f"Tuning {self.session.controller.name} for this patient: "
                    f"{self.done} of {self.budget} candidates ({self.duration_s:g} s each)…")
        r = self.result
        best = r.best
        if best is None:
            return ("No candidate met the limits (torque, chattering, errors, no warning): "
                    "keep the current gains.")
        rows = ["| gain | current | proposed |", "|---|---|---|"]
        for name, value in best.gains.items():
            rows.append(f"| {name} | {r.current.gains[name]:.4g} | **{value:.4g}** |")
        rows.append(f"| {r.score_label.split(' (')[0]} ° | {r.current.score_deg:.3g} | "
                    f"**{best.score_deg:.3g}** |")
        rows.append(f"| peak torque N·m | {max(r.current.peak_torque_nm):.3g} | "
                    f"{max(best.peak_torque_nm):.3g} |")
        feasible = sum(c.feasible for c in r.candidates)
        return (f"{len(r.candidates)} candidates, {feasible} within the limits.\n\n"
                + "\n".join(rows))

"""Reproducible populations of subjects and patient conditions, for tests and benchmarks.

Heights are drawn per sex (adult means and spreads of the order of published European
data: 1.76 ± 0.07 m male, 1.63 ± 0.065 m female), body mass from a body-mass index of
25 ± 4 kg/m², both clipped to the range the controllers are checked on
(1.50–1.95 m, 45–110 kg); the anthropometric table alternates between Winter and de Leva.
Conditions are drawn uniformly from the four kinds with a severity in [0.5, 1.5].
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rehab_app.human import CONDITION_KINDS, Condition, condition_from_kind
from rehab_app.subject import Sex, Subject

HEIGHT_RANGE_M = (1.50, 1.95)
MASS_RANGE_KG = (45.0, 110.0)


@dataclasses.dataclass(frozen=True)
class Member:
    """One simulated patient."""

    index: int
    subject: Subject
    condition: Condition

    def label(self) -> str:
        return f"#{self.index} {self.subject.label()}, {self.condition.summary()}"


def subjects(n: int, seed: int = 0) -> list[Subject]:
    """``n`` subjects drawn from ``seed`` (the same list for the same arguments)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        sex: Sex = "male" if rng.random() < 0.5 else "female"
        mean, sd = (1.76, 0.07) if sex == "male" else (1.63, 0.065)
        height = float(np.clip(rng.normal(mean, sd), *HEIGHT_RANGE_M))
        bmi = float(np.clip(rng.normal(25.0, 4.0), 17.0, 40.0))
        mass = float(np.clip(bmi * height**2, *MASS_RANGE_KG))
        out.append(
            Subject(
                height_m=round(height, 3),
                mass_kg=round(mass, 1),
                sex=sex,
                anthropometry="winter" if i % 2 == 0 else "de_leva",
            )
        )
    return out


def members(n: int, seed: int = 0) -> list[Member]:
    """``n`` patients: subjects of :func:`subjects` with a random condition each."""
    rng = np.random.default_rng([seed, 1])
    out = []
    for i, subject in enumerate(subjects(n, seed)):
        kind = CONDITION_KINDS[int(rng.integers(len(CONDITION_KINDS)))]
        fields = {} if kind == "relaxed" else {"severity": round(float(rng.uniform(0.5, 1.5)), 2)}
        out.append(Member(i, subject, condition_from_kind(kind, **fields)))
    return out


def subject_seed(seed: int, index: int) -> int:
    """Seed of subject ``index`` of a population drawn from ``seed`` (its sensor noise,
    patient behaviour and nominal-model errors)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])

"""A controller is one configuration class: the engine, tuning and the interfaces read
everything about it from there (its law, its gains' record, its tuning space)."""

from __future__ import annotations

import typing
from typing import Annotated, Literal

import numpy as np
import pytest

from rehab_app.controllers import (
    CONFIGS,
    CONTROLLER_NAMES,
    ControllerBase,
    ControllerConfig,
    PdGravityConfig,
    PdGravityGains,
    gain,
    gains_of,
    laws,
)
from rehab_app.engine.jit import records
from rehab_app.engine.kernels import controllers as ck
from rehab_app.engine.model import controller_gains
from rehab_app.engine.runner import run_session
from rehab_app.protocols import paper_reproduction
from rehab_app.tuning import SPACES

LAWS = {laws.AITSMC, laws.ITSM, laws.PD_GRAVITY, laws.COMPUTED_TORQUE, laws.SMC}


def test_the_session_union_holds_exactly_the_listed_controllers():
    union, *_ = typing.get_args(ControllerConfig)
    assert set(typing.get_args(union)) == set(CONFIGS.values())
    assert CONTROLLER_NAMES[0] == "aitsmc", "the default first"


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_controller_names_a_compiled_law_and_says_what_it_is(name):
    config = CONFIGS[name]
    assert config.law in LAWS
    assert config.summary and "\n" not in config.summary
    assert config().name == name


@pytest.mark.parametrize("name", sorted(SPACES))
def test_a_tuning_space_names_gains_of_its_controller_within_their_bounds(name):
    fields = gains_of(CONFIGS[name]).model_fields
    for dimension in SPACES[name]:
        assert dimension.name in fields, dimension
        assert 0 < dimension.low < dimension.high
        for bound in (dimension.low, dimension.high):  # both ends are valid gains
            gains_of(CONFIGS[name])(**{dimension.name: bound})


def test_only_the_papers_own_law_is_not_tuned():
    assert set(CONTROLLER_NAMES) - set(SPACES) == {"aitsmc-paper"}


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_the_gains_record_is_what_the_gains_write_and_the_law_is_the_classes(name):
    config = CONFIGS[name]()
    rec = records(np.zeros(1, ck.CONTROLLER))[0]
    controller_gains(rec, config, config.gains, 0.002)
    assert rec["kind"] == config.law and rec["dt_s"] == 0.002
    other = CONFIGS["smc" if name != "smc" else "pd-gravity"]()
    with pytest.raises(TypeError, match=f"not the gains of controller {name}"):
        controller_gains(rec, config, other.gains, 0.002)


class SoftPdGains(PdGravityGains):
    """A controller declared only here: PD + gravity with softer defaults."""

    kp_nm_per_rad: Annotated[float, gain("K_p", unit="N·m/rad", step=1.0, gt=0.0)] = 90.0


class SoftPdConfig(ControllerBase):
    name: Literal["soft-pd"] = "soft-pd"
    gains: SoftPdGains = SoftPdGains()
    law = laws.PD_GRAVITY
    summary = "PD + gravity with a soft K_p (declared in a test)"

    @property
    def mismatch(self) -> float:
        return 0.2


@pytest.mark.slow
def test_a_controller_declared_outside_the_package_runs_in_the_engine():
    """The engine asks the configuration for its law and its record, not a table of
    names: the same law with the same gains gives the same samples."""
    session = paper_reproduction().with_changes(duration_s=3.0)
    ours = session.model_copy(update={"controller": SoftPdConfig()})
    shipped = session.with_changes(controller=PdGravityConfig(
        gains=PdGravityGains(kp_nm_per_rad=90.0)).model_dump(mode="json"))
    a, b = run_session(ours, runs_dir=None), run_session(shipped, runs_dir=None)
    assert a.joint("q").shape[0] == b.joint("q").shape[0] > 2000
    np.testing.assert_array_equal(a.joint("q"), b.joint("q"))
    np.testing.assert_array_equal(a.joint("u"), b.joint("u"))


def test_the_readme_lists_every_controller_as_it_describes_itself():
    import pathlib
    import re

    readme = (pathlib.Path(__file__).parents[1] / "README.md").read_text(encoding="utf-8")
    rows = dict(re.findall(r"^\| `([a-z-]+)` \| ([^|]+?) \|$", readme, re.MULTILINE))
    assert {name: rows.get(name) for name in CONTROLLER_NAMES} == {
        name: CONFIGS[name].summary for name in CONTROLLER_NAMES}

"""Transport delay in whole steps: sensors to controller, controller to drives."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from rehab_app.controllers import default_config
from rehab_app.engine.plant import SimulatedArms
from rehab_app.engine.runner import Runner, Status
from rehab_app.plant import Encoder, PlantOptions
from tests.conftest import short_session


def _arms(**delays) -> SimulatedArms:
    return SimulatedArms([short_session(plant=PlantOptions(**delays))])


def test_a_two_step_actuator_delay_applies_each_torque_two_steps_later():
    torques = np.column_stack([np.linspace(0.5, 5.0, 10), -np.linspace(0.1, 1.0, 10)])
    plant = _arms(actuator_delay_steps=2)
    applied = np.array([plant.apply(u[None])[0] for u in torques])
    np.testing.assert_array_equal(applied[:2], 0.0)  # nothing had been sent yet
    np.testing.assert_array_equal(applied[2:], torques[:-2])
    prompt = _arms()
    np.testing.assert_array_equal([prompt.apply(u[None])[0] for u in torques], torques)


def test_a_two_step_sensor_delay_gives_the_reading_of_two_steps_ago():
    plant, now = _arms(sensor_delay_steps=2), _arms()
    read, true = [], []
    for k in range(8):
        u = np.array([[3.0 + k, -2.0]])
        plant.apply(u)
        now.apply(u)
        read.append(plant.read()[0][0])
        true.append(now.read()[0][0])
    np.testing.assert_array_equal(read[2:], true[:-2])
    assert not np.array_equal(true[0], true[-1])  # the arm moved


def test_delays_are_whole_steps_within_bounds():
    for bad in (-1, 21, 1.5):
        with pytest.raises(ValidationError):
            PlantOptions(actuator_delay_steps=bad)


@pytest.mark.slow
def test_the_robust_default_does_not_survive_2_ms_of_delay_on_the_paper_session(
        paper_session):
    """A limit of the robust law, measured: 2 ms of transport delay (one step each way, or
    two to the drives), ideal sensors or the realistic encoder, and its elbow buzzes
    until the supervisor stops it at 7.4–7.6 s (the sampled loop's margin κ = 1.5 is
    for a loop without delay); smc, a lower-gain loop, completes in every case."""
    realistic = Encoder(resolution_deg=0.001, noise_std_deg=0.0005)
    delays = ({"sensor_delay_steps": 1, "actuator_delay_steps": 1},
              {"actuator_delay_steps": 2})
    cases = [(name, PlantOptions(encoder=e, **d)) for name in ("aitsmc", "smc")
             for e in (Encoder(), realistic) for d in delays]
    results = Runner([paper_session.with_changes(controller=default_config(name), plant=p)
                      for name, p in cases]).run()
    for (name, _), r in zip(cases, results, strict=True):
        if name == "smc":
            assert r.status == Status.COMPLETED, r.reason
        else:
            assert r.status == Status.FAULT
            assert r.reason.startswith("torque chattering on elbow"), r.reason
            assert 7.0 < r.metrics.stopped_at_s < 8.0, r.metrics.stopped_at_s

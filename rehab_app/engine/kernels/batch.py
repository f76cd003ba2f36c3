"""The records of a batch of arms: each arm's constants (:data:`ARM`) and state
(:data:`ARM_STATE`), composed of every kernel's own records, and the codes of an arm's
status and of the operator's requests.

A batch is an array of :data:`ARM` (the model) and one of :data:`ARM_STATE` (the data),
one record per arm; :mod:`rehab_app.engine.kernels.control` and
:mod:`rehab_app.engine.kernels.step` read and write them.
"""

from __future__ import annotations

from rehab_app.engine.jit import struct
from rehab_app.engine.kernels import (
    controllers,
    delay,
    dynamics,
    human,
    metrics,
    plant,
    reference,
    safety,
)
from rehab_app.engine.kernels.maths import N_JOINTS

J = (N_JOINTS,)

IDLE, RUNNING, PAUSED, STOPPING, COMPLETED, STOPPED, FAULT = range(7)
"""Status codes of an arm (:class:`rehab_app.engine.results.Status` in the same order)."""

NO_REQUEST, STOP, EMERGENCY_STOP, FAULT_STOP = 0, 1, 2, 3
"""``stop_request`` codes: a Stop, an emergency stop, a fault found outside the step."""
PAUSE, RESUME = 1, 2

NOISE_ROWS = 256
"""Encoder noise drawn ahead per arm: the most steps one chunk may run."""

ARM = struct(
    ("dt_s", "f8"),
    ("duration_s", "f8"),  # the run's length in protocol time
    ("protocol_s", "f8"),  # the protocol's own length (the run is cut short if longer)
    ("steady_after_s", "f8"),  # steady-state metrics from here (the first cycle)
    ("reference", reference.REFERENCE),
    ("plant", plant.PLANT),
    ("human", human.HUMAN),
    ("external", human.EXTERNAL),
    ("controller", controllers.CONTROLLER),
    ("nominal", dynamics.TWO_LINK),  # the controller's model of the arm
    ("supervisor", safety.SUPERVISOR),
    ("safe_stop", safety.SAFE_STOP),
)
"""The constants of one arm: its session, subject, device and controller."""

ARM_STATE = struct(
    ("k", "i8"),  # steps done
    ("status", "i8"),
    ("ending", "i8"),  # the status this arm ends with after the current step (0: none)
    ("stop_request", "i8"),
    ("pause_request", "i8"),
    ("tau_steps", "f8"),  # protocol time, in steps
    ("rate", "f8"),  # d(protocol time)/dt: 1 running, 0 paused
    ("rate_from", "f8"),
    ("rate_to", "f8"),
    ("rate_t0", "f8"),
    ("q_m", "f8", J),  # measured state
    ("dq_m", "f8", J),
    ("q_d", "f8", J),  # reference of the current step
    ("dq_d", "f8", J),
    ("ddq_d", "f8", J),
    ("u", "f8", J),  # commanded by the controller
    ("u_safe", "f8", J),  # after the supervisor (or the safe stop)
    ("u_applied", "f8", J),  # after the actuators' saturation
    ("tau_hum", "f8", J),
    ("tau_ext", "f8", J),
    ("e", "f8", J),  # measured tracking error of the step (the supervisor's)
    ("q_mark", "f8", J),  # measured angle at k_mark, for the speed from its difference
    ("k_mark", "i8"),
    ("raw_speed", "f8", J),  # |Δq|/Δt over the last SPEED_WINDOW_STEPS
    ("q", "f8", J),  # true state at the start of the step (the patient model's)
    ("dq", "f8", J),
    ("tau", "f8", J),  # torque held over the step
    ("human", human.HUMAN_STATE),
    ("controller", controllers.CONTROLLER_STATE),
    ("supervisor", safety.SUPERVISOR_STATE),
    ("safe_stop", safety.SAFE_STOP_STATE),
    ("fault", safety.FAULT),
    ("metrics", metrics.METRICS),
    ("noise", "f8", (NOISE_ROWS, N_JOINTS)),  # standard normal draws for the encoder
    ("estimator", "f8", plant.ESTIMATOR_STATE),  # the velocity estimator's state
    ("delay_q", "f8", (delay.SLOTS, N_JOINTS)),  # transport delay lines: the readings,
    ("delay_dq", "f8", (delay.SLOTS, N_JOINTS)),
    ("delay_u", "f8", (delay.SLOTS, N_JOINTS)),  # the torque set points
)
"""The state of one arm."""

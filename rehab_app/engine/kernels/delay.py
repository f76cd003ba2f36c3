"""Transport delay in whole steps, between the sensors and the controller and between
the controller and the drives (:func:`delay`, one delay line for both).

A drive on a fieldbus reads its encoder in one cycle and applies a torque set point in
the next: EtherCAT in distributed-clock mode latches inputs and outputs on the cycle's
sync events (ETG.1000.4, *EtherCAT slave application layer*), CANopen drives apply a
synchronous RPDO at the next SYNC (CiA 301, §7.2.4.2.3), so each way adds one loop
cycle; a controller on a separate computer adds its own. The simulated plant has none
by default (the engine's golden runs); ``plant.sensor_delay_steps`` and
``plant.actuator_delay_steps`` (:class:`rehab_app.plant.PlantOptions`) add them.
"""

from __future__ import annotations

from rehab_app.engine.jit import kernel

MAX_DELAY_STEPS = 20
"""The longest delay each way, in steps (20 ms at 1 kHz)."""
SLOTS = MAX_DELAY_STEPS + 1
"""Values a delay line holds (its shape is ``(SLOTS, n)``)."""


@kernel
def delay(line, k: int, steps: int, x) -> None:
    """``x`` (shape ``(n,)``) in at call ``k``, out the value that went in at call
    ``k − steps`` (in place; before the first ``steps`` calls, what ``line`` was filled
    with at the start). ``line`` holds the input of call ``k`` in slot ``k mod SLOTS``."""
    if steps == 0:
        return
    write = k % SLOTS
    read = (k - steps + SLOTS) % SLOTS
    for j in range(x.shape[0]):
        line[write, j] = x[j]
        x[j] = line[read, j]

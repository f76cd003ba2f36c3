"""One step of an arm whose sensors and motors are CiA 402 drives: the compiled halves
around the bus exchange of :class:`rehab_app.drives.plant.CanopenArms`.

:func:`begin` takes the drives' measurement (TPDOs of this SYNC), runs the control
kernel (:func:`rehab_app.engine.kernels.control.control`: commands → reference →
controller or safe stop → supervisor → ``u_safe``), saturates to the joints' effort
limits and writes the step's sample row; the caller sends ``u_applied`` to the drives
(RPDO1) and calls :func:`finish`: metrics, protocol time, the end of the session — the
engine's own (:func:`rehab_app.engine.kernels.step.end_of_step`: a run ends only at rest,
a duration shorter than the protocol through the safe stop, over the bus). The patient's
and external torques act on the device's side, out of the master's sight: recorded as 0.
"""

from __future__ import annotations

import numpy as np

from rehab_app.engine.jit import kernel
from rehab_app.engine.kernels import metrics
from rehab_app.engine.kernels import plant as pk
from rehab_app.engine.kernels import step as sk
from rehab_app.engine.kernels.control import advance_protocol_time, control
from rehab_app.engine.kernels.maths import N_JOINTS


@kernel
def begin(model, data, x: np.ndarray, q_m: np.ndarray, dq_m: np.ndarray, row) -> None:
    """Control for the measurement ``q_m, dq_m`` (shape ``(n_joints,)``) of arm 0;
    ``x``: plant rows (:mod:`rehab_app.engine.kernels.plant`) the row is recorded from."""
    arm, st = model[0], data[0]
    t = st.k * arm.dt_s
    for j in range(N_JOINTS):
        st.q_m[j] = q_m[j]
        st.dq_m[j] = dq_m[j]
        st.q[j] = q_m[j]
        st.dq[j] = dq_m[j]
        x[pk.Q, j] = q_m[j]
        x[pk.DQ, j] = dq_m[j]
    control(arm, st, t)
    for j in range(N_JOINTS):
        limit = arm.plant.effort[j]
        st.u_applied[j] = min(max(st.u_safe[j], -limit), limit)
        st.tau_hum[j] = 0.0
        st.tau_ext[j] = 0.0
    sk.record_sample(arm, st, x, 0, t, row)


@kernel
def finish(model, data, x: np.ndarray, row) -> bool:
    """Complete the step of ``row`` (``x``: the plant rows :func:`begin` filled); returns
    whether the arm has ended."""
    arm, st = model[0], data[0]
    metrics.add_sample(st.metrics, row, arm.dt_s, arm.steady_after_s)
    st.k += 1
    advance_protocol_time(arm, st)
    return sk.end_of_step(arm, st, x, 0)

"""One controller's compiled law, stepped on inputs you give it.

The session loop runs the controllers inside the compiled step; :class:`ControlLaw` runs
the same kernels (:mod:`rehab_app.engine.kernels.controllers`) one call at a time, on
states and references from anywhere: the controller tests check the paper's equations
with it, and recorded data can be replayed through a law offline.
"""

from __future__ import annotations

import numpy as np

from rehab_app.arm import Arm
from rehab_app.controllers import Gains
from rehab_app.controllers.nominal import nominal_model
from rehab_app.engine.jit import records
from rehab_app.engine.kernels import controllers as ck
from rehab_app.engine.kernels.dynamics import TWO_LINK
from rehab_app.engine.model import controller_gains, smallest_motor_inertia, two_link


class ControlLaw:
    """The law of controller ``config`` for ``arm`` at step ``dt_s``.

    Args:
        config: A controller configuration (:mod:`rehab_app.controllers`).
        arm: The true arm (nominal models are built from it); the paper's subject if None.
        dt_s: Control step.
        seed: Chooses the signs of the nominal model's mass errors.
        torque_limit_nm: The limits the commanded torque will be clipped to, per joint
            (the robust AITSMC's anti-windup reads them); none by default.
    """

    def __init__(self, config, arm: Arm | None = None, dt_s: float = 0.001,
                 seed: int = 0, torque_limit_nm: tuple[float, float] | None = None) -> None:
        arm = arm if arm is not None else Arm()
        self.name = config.name
        self.config = config
        self.dt_s = dt_s
        self._model = records(np.zeros(1, ck.CONTROLLER))
        self._state = records(np.zeros(1, ck.CONTROLLER_STATE))
        self._nominal = records(np.zeros(1, TWO_LINK))
        self.gains = config.gains
        controller_gains(self._model[0], config, config.gains, dt_s)
        self._model["m_min"] = smallest_motor_inertia(config.gains, arm)
        self._model["u_max"] = (np.inf, np.inf) if torque_limit_nm is None else torque_limit_nm
        two_link(nominal_model(arm, config.mismatch, seed), self._nominal[0])
        self._u = np.zeros(2)
        zeros = np.zeros(2)
        self.reset(zeros, zeros, zeros, zeros)

    @property
    def state(self) -> np.void:
        """The law's state record: ``int_de``, ``int_e``, ``eta``, ``M_hat``, ``C_hat``,
        ``H_hat``, ``theta_hat``, and the last ``s`` and ``switching_gain`` (views)."""
        return self._state[0]

    @property
    def constants(self) -> np.void:
        """The law's constants (gains as the kernel reads them: ``a_de``, ``Γ·dt``…)."""
        return self._model[0]

    def reset(self, q, dq, q_d, dq_d) -> None:
        """Start from the first measurement and reference (``η = −ė(0)``, estimates 0)."""
        de0 = np.asarray(dq_d, dtype=float) - np.asarray(dq, dtype=float)
        ck.reset(self._model[0], self._state[0], de0)

    def compute(self, q, dq, q_d, dq_d, ddq_d) -> np.ndarray:
        """The commanded torque for one step; advances the law's state by one step."""
        q, dq, q_d, dq_d, ddq_d = (np.ascontiguousarray(v, dtype=float)
                                   for v in (q, dq, q_d, dq_d, ddq_d))
        ck.control(self._model[0], self._state[0], self._nominal[0], q, dq, q_d, dq_d, ddq_d,
                   self._u)
        return self._u.copy()

    def set_gains(self, gains: Gains) -> None:
        """New gains between two steps; the state (integrals, estimates) is kept."""
        controller_gains(self._model[0], self.config, gains, self.dt_s)
        self.gains = gains

    def estimate_norm(self) -> float:
        """Largest Frobenius norm among the adaptive estimates (0 if there are none)."""
        return float(ck.estimate_norm(self._model[0], self._state[0]))

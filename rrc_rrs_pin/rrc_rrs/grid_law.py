"""The 2-RRC/1-RRS's feed-forward-plus-PD laws: the generic ``closedloop.FeedForwardPD`` with its computed torque.

tau(t) = tau_ff(t) + kp (theta_d(t) - theta) + kd (theta_dot_d(t) - theta_dot).

:class:`BatchedGridLaw` is the generic law itself, with the 2-RRC/1-RRS's
computed torque as feed-forward. :class:`GridTorqueLaw` is the same law for
one run, specialised for the closed-form simulation loop, which calls it
thousands of times a second with three Python floats: it reads the generic
law's folded table c(t) = tau_ff + kp theta_d + kd theta_dot_d as rows of
Python floats, so that a call is one index computation, a linear
interpolation and the PD term in scalar maths (no numpy call at all; the
generic law's array call costs about ten times more).
"""

from __future__ import annotations

import numpy as np

from .. import closedloop
from ..closedloop import FeedForwardPD
from . import dynamics
from ..errors import ParameterError
from .model import Mechanism
from .working_modes import PAPER_MODE, WorkingMode


class GridTorqueLaw:
    """Feed-forward plus PD on a uniform grid, callable as ``law(t, q, v)`` or ``law.actuators(t, theta, theta_dot)``.

    Between grid times the table is interpolated linearly; before the first
    and after the last grid time it holds the end values (as ``np.interp``).

    Attributes:
        t0, step: the grid's first time and spacing [s].
        kp, kd: the PD gains.
        tables: (tau_ff, theta_d, theta_dot_d) as given, each (N, na).
    """

    def __init__(self, mech: Mechanism, t0: float, step: float, tau_ff, theta_d, theta_dot_d, kp: float, kd: float):
        """Args:
            mech: the mechanism (for the actuated joints' indices).
            t0, step: the grid's first time and spacing [s].
            tau_ff: feed-forward torques, shape (N, na) [N m].
            theta_d, theta_dot_d: the desired actuator angles and rates, shape (N, na) [rad, rad/s].
            kp, kd: PD gains [N m/rad], [N m s/rad].

        Raises:
            ParameterError: on a bad step, shapes or non-finite values.
        """
        na = len(mech.actuated)
        if na != 3:  # the unrolled maths below is written for three actuators
            raise ParameterError(f"GridTorqueLaw serves 3 actuators, the mechanism has {na}")
        if np.ndim(kp) or np.ndim(kd) or np.ndim(tau_ff) != 2:
            raise ParameterError("GridTorqueLaw is one run's law: tables (N, 3) and scalar gains (BatchedGridLaw holds B)")
        law = FeedForwardPD(mech, t0, step, tau_ff, theta_d, theta_dot_d, kp, kd)
        rows, slopes = law.combined[:, :, 0], law.slopes[:, :, 0]
        self.t0, self.step, self.kp, self.kd = law.t0, law.step, float(law.kp[0]), float(law.kd[0])
        self.na = na
        self._inv_step = 1.0 / self.step
        self._last = len(rows) - 1
        self._rows = [tuple(row) for row in np.hstack([rows, slopes]).tolist()]
        self.tables = tuple(t[:, :, 0] for t in law.tables)
        self._q_act = [int(i) for i in mech.actuated_q]
        self._v_act = [int(i) for i in mech.actuated_v]

    @property
    def duration(self) -> float:
        """Time span of the table [s]."""
        return self._last * self.step

    def actuators(self, t: float, theta, theta_dot) -> tuple[float, float, float]:
        """Torques [N m] at time t [s] from the actuator angles and rates (3-sequences of floats)."""
        k, f = closedloop.grid_position((t - self.t0) * self._inv_step, self._last)
        c0, c1, c2, d0, d1, d2 = self._rows[k]
        kp, kd = self.kp, self.kd
        return (
            c0 + f * d0 - kp * theta[0] - kd * theta_dot[0],
            c1 + f * d1 - kp * theta[1] - kd * theta_dot[1],
            c2 + f * d2 - kp * theta[2] - kd * theta_dot[2],
        )

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[float, float, float]:
        """Torques [N m] at time t [s] and tree state (q, v): the ``dynamics.TorqueLaw`` interface."""
        q, v = q.tolist(), v.tolist()
        a, b, c = self._q_act
        i, j, k = self._v_act
        return self.actuators(t, (q[a], q[b], q[c]), (v[i], v[j], v[k]))

    @classmethod
    def computed_torque(cls, mech: Mechanism, trajectory, dt: float, mode: WorkingMode = PAPER_MODE,
                        kp: float = 400.0, kd: float = 20.0, duration: float | None = None) -> GridTorqueLaw:
        """Computed torque plus PD along ``trajectory`` on the half-step grid dt/2 (exact at RK4's stages).

        The same law as ``dynamics.computed_torque`` with the same defaults.
        """
        if not dt > 0:
            raise ParameterError(f"dt must be > 0 s, got {dt!r}")
        duration = trajectory.duration if duration is None else duration
        t = np.linspace(0.0, duration, 2 * int(round(duration / dt)) + 1)
        inverse = dynamics.driving_torques(mech, trajectory.sample(t), mode)
        legs = inverse.motion.legs
        return cls(mech, 0.0, duration / (len(t) - 1), inverse.tau, legs.theta, legs.theta_dot, kp, kd)


class BatchedGridLaw(FeedForwardPD):
    """B feed-forward-plus-PD laws at once, for ``rollout.rollout``: the generic ``closedloop.FeedForwardPD``.

    Each of tau_ff, theta_d, theta_dot_d is one table shared by every env,
    shape (N, na), or one per env, shape (B, N, na); kp and kd are scalars or
    shape (B,). Calls take and return component-major arrays (na, B).
    """

    @classmethod
    def computed_torque(
        cls, mech: Mechanism, trajectory, dt: float, kp, kd, mode: WorkingMode = PAPER_MODE, duration: float | None = None
    ) -> BatchedGridLaw:
        """Computed torque along ``trajectory`` on the half-step grid, with B gain pairs (kp, kd each (B,))."""
        single = GridTorqueLaw.computed_torque(mech, trajectory, dt, mode, 0.0, 0.0, duration)
        tau_ff, theta_d, theta_dot_d = single.tables
        return cls(mech, single.t0, single.step, tau_ff, theta_d, theta_dot_d, kp, kd)

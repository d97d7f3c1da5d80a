"""A lean torque law: feed-forward plus PD on the actuators, tabulated on a uniform time grid.

tau(t) = tau_ff(t) + kp (theta_d(t) - theta) + kd (theta_dot_d(t) - theta_dot).

It computes the same torques as ``dynamics.TabulatedTorqueLaw`` but is built
for simulation loops that call it thousands of times a second: the three
tabulated signals are folded at construction into one table
c(t) = tau_ff + kp theta_d + kd theta_dot_d, stored as Python floats with each
row's slope to the next, so that a call is one index computation, a linear
interpolation and the PD term, all in scalar maths (no numpy call at all).
"""

from __future__ import annotations

import numpy as np

from . import dynamics
from ..errors import ParameterError
from .model import Mechanism
from .working_modes import PAPER_MODE, WorkingMode


def grid_position(s: float, last: int) -> tuple[int, float]:
    """(k, f): the grid row at or before position s (in grid steps) and the fraction past it, clamped to [0, last]."""
    if s <= 0.0:
        return 0, 0.0
    if s >= last:
        return last, 0.0
    k = int(s)
    return k, s - k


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
        tau_ff, theta_d, theta_dot_d = (np.asarray(a, dtype=float) for a in (tau_ff, theta_d, theta_dot_d))
        na = len(mech.actuated)
        if na != 3:  # the unrolled maths below is written for three actuators
            raise ParameterError(f"GridTorqueLaw serves 3 actuators, the mechanism has {na}")
        if not step > 0:
            raise ParameterError(f"grid step must be > 0 s, got {step!r}")
        if tau_ff.ndim != 2 or tau_ff.shape[1] != na or len(tau_ff) < 2 or theta_d.shape != tau_ff.shape or theta_dot_d.shape != tau_ff.shape:
            raise ParameterError(
                f"tau_ff, theta_d and theta_dot_d must share a shape (N >= 2, {na}), got "
                f"{tau_ff.shape}, {theta_d.shape}, {theta_dot_d.shape}"
            )
        if not (np.isfinite(kp) and np.isfinite(kd)):
            raise ParameterError(f"PD gains must be finite, got kp={kp!r}, kd={kd!r}")
        combined = tau_ff + kp * theta_d + kd * theta_dot_d
        if not np.all(np.isfinite(combined)):
            raise ParameterError("the torque table contains NaN or infinity")
        slope = np.diff(combined, axis=0, append=combined[-1:])
        self.t0, self.step, self.kp, self.kd = float(t0), float(step), float(kp), float(kd)
        self.na = na
        self._inv_step = 1.0 / self.step
        self._last = len(combined) - 1
        self._rows = [tuple(row) for row in np.hstack([combined, slope]).tolist()]
        self.tables = (tau_ff, theta_d, theta_dot_d)
        self._q_act = [mech.joint_index_q(name) for name in mech.actuated]
        self._v_act = [int(i) for i in mech.actuated_v]

    @property
    def duration(self) -> float:
        """Time span of the table [s]."""
        return self._last * self.step

    def actuators(self, t: float, theta, theta_dot) -> tuple[float, float, float]:
        """Torques [N m] at time t [s] from the actuator angles and rates (3-sequences of floats)."""
        k, f = grid_position((t - self.t0) * self._inv_step, self._last)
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


class BatchedGridLaw:
    """B feed-forward-plus-PD laws at once, for ``rollout.rollout``: the same law as :class:`GridTorqueLaw` per env.

    Each of tau_ff, theta_d, theta_dot_d is one table shared by every env,
    shape (N, na), or one per env, shape (B, N, na); kp and kd are scalars or
    shape (B,). Calls take and return component-major arrays (na, B).

    Attributes:
        batch: B (1 when every table and gain is shared).
        tables: (tau_ff, theta_d, theta_dot_d), each (N, na, B or 1).
        kp, kd: the gains, each (B,) or (1,).
    """

    def __init__(self, mech: Mechanism, t0: float, step: float, tau_ff, theta_d, theta_dot_d, kp, kd):
        """Raises:
            ParameterError: on a bad step, inconsistent shapes or non-finite values.
        """
        na = len(mech.actuated)
        if not step > 0:
            raise ParameterError(f"grid step must be > 0 s, got {step!r}")
        tables = []
        for name, table in (("tau_ff", tau_ff), ("theta_d", theta_d), ("theta_dot_d", theta_dot_d)):
            table = np.asarray(table, dtype=float)
            if table.ndim == 2:
                table = table[None]
            if table.ndim != 3 or table.shape[2] != na or table.shape[1] < 2:
                raise ParameterError(f"{name} must have shape (N >= 2, {na}) or (B, N, {na}), got {np.shape(table)}")
            if not np.all(np.isfinite(table)):
                raise ParameterError(f"{name} contains NaN or infinity")
            tables.append(np.ascontiguousarray(np.moveaxis(table, 0, -1)))  # (N, na, B or 1)
        lengths = {t.shape[0] for t in tables}
        if len(lengths) != 1:
            raise ParameterError(f"the tables must share their number of grid times, got {sorted(lengths)}")
        kp, kd = np.atleast_1d(np.asarray(kp, dtype=float)), np.atleast_1d(np.asarray(kd, dtype=float))
        if kp.ndim != 1 or kd.ndim != 1 or not (np.all(np.isfinite(kp)) and np.all(np.isfinite(kd))):
            raise ParameterError("kp and kd must be finite scalars or 1-D arrays (B,)")
        sizes = {len(a) for a in (kp, kd)} | {t.shape[2] for t in tables}
        sizes.discard(1)
        if len(sizes) > 1:
            raise ParameterError(f"the batch sizes of the tables and gains disagree: {sorted(sizes)}")
        self.batch = sizes.pop() if sizes else 1
        self.t0, self.step, self.na = float(t0), float(step), na
        self.kp, self.kd = kp, kd
        self._inv_step = 1.0 / self.step
        self._last = lengths.pop() - 1
        self.tables = tuple(tables)
        self._tables = [(t, np.diff(t, axis=0, append=t[-1:])) for t in tables]

    def _at(self, t: float):
        k, f = grid_position((t - self.t0) * self._inv_step, self._last)
        return [table[k] + f * slope[k] for table, slope in self._tables]

    def actuators(self, t: float, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """Torques (na, B) [N m] at time t [s] from actuator angles and rates, each (na, B)."""
        tau_ff, theta_d, theta_dot_d = self._at(t)
        return tau_ff + self.kp * (theta_d - theta) + self.kd * (theta_dot_d - theta_dot)

    @classmethod
    def computed_torque(
        cls, mech: Mechanism, trajectory, dt: float, kp, kd, mode: WorkingMode = PAPER_MODE, duration: float | None = None
    ) -> BatchedGridLaw:
        """Computed torque along ``trajectory`` on the half-step grid, with B gain pairs (kp, kd each (B,))."""
        single = GridTorqueLaw.computed_torque(mech, trajectory, dt, mode, 0.0, 0.0, duration)
        tau_ff, theta_d, theta_dot_d = single.tables
        return cls(mech, single.t0, single.step, tau_ff, theta_d, theta_dot_d, kp, kd)

"""The feed-forward-plus-PD torque law on a uniform time grid, for one run or a batch.

    tau(t) = tau_ff(t) + kp (theta_d(t) - theta) + kd (theta_dot_d(t) - theta_dot)

The three tables are folded at construction into c(t) = tau_ff + kp theta_d
+ kd theta_dot_d, so that a call is one grid lookup, a linear interpolation
and the PD term. Between grid times the tables are interpolated linearly;
before the first and after the last grid time they hold their end values
(as ``np.interp``).

:meth:`FeedForwardPD.tracking` builds the law that tracks a reference
motion given in any reduced coordinates: its feed-forward is the reduced
inverse dynamics (S H)^T tau_ff = H^T rnea(q, v, H x_ddot + a0).
"""

from __future__ import annotations

import copy

import numpy as np
import pinocchio as pin

from ._errors import ParameterError
from ._mechanism import Mechanism


def grid_position(s: float, last: int) -> tuple[int, float]:
    """(k, f): the grid row at or before position s (in grid steps) and the fraction past it, clamped to [0, last]."""
    if s <= 0.0:
        return 0, 0.0
    if s >= last:
        return last, 0.0
    k = int(s)
    return k, s - k


def _table(name: str, table, na: int) -> np.ndarray:
    table = np.asarray(table, dtype=float)
    if table.ndim == 2:
        table = table[None]
    if table.ndim != 3 or table.shape[2] != na or table.shape[1] < 2:
        raise ParameterError(f"{name} must have shape (N >= 2, {na}) or (B, N, {na}), got {np.shape(table)}")
    if not np.all(np.isfinite(table)):
        raise ParameterError(f"{name} contains NaN or infinity")
    return np.moveaxis(table, 0, -1)  # (N, na, B or 1)


class FeedForwardPD:
    """Feed-forward plus PD on a uniform grid (module docstring), for one run or B runs at once.

    Each of tau_ff, theta_d, theta_dot_d is one table, shape (N, na), shared
    by every run, or one per run, shape (B, N, na); kp and kd are scalars or
    shape (B,). ``actuators(t, theta, theta_dot)`` takes and returns arrays
    (na,) for one run or (na, B) for B runs; ``law(t, q, v)`` is the
    ``TorqueLaw`` interface of one run.

    Attributes:
        batch: B (1 when every table and gain is shared).
        t0, step: the grid's first time and spacing [s].
        kp, kd: the gains, each (B,) or (1,) [N m/rad, N m s/rad].
        tables: (tau_ff, theta_d, theta_dot_d) as (N, na, B or 1) arrays.
        combined: the folded table c = tau_ff + kp theta_d + kd theta_dot_d, (N, na, B or 1).
        slopes: each row of ``combined``'s step to the next (0 for the last), (N, na, B or 1).
    """

    def __init__(self, mech: Mechanism, t0: float, step: float, tau_ff, theta_d, theta_dot_d, kp, kd):
        """Raises:
        ParameterError: on a bad step, inconsistent shapes or non-finite values.
        """
        na = len(mech.actuated)
        if not (step > 0 and np.isfinite(step)):
            raise ParameterError(f"grid step must be finite and > 0 s, got {step!r}")
        tables = [_table(n, t, na) for n, t in (("tau_ff", tau_ff), ("theta_d", theta_d), ("theta_dot_d", theta_dot_d))]
        lengths = {t.shape[0] for t in tables}
        if len(lengths) != 1:
            raise ParameterError(f"the tables must share their number of grid times, got {sorted(lengths)}")
        kp, kd = np.atleast_1d(np.asarray(kp, dtype=float)), np.atleast_1d(np.asarray(kd, dtype=float))
        if kp.ndim != 1 or kd.ndim != 1 or not (np.all(np.isfinite(kp)) and np.all(np.isfinite(kd))):
            raise ParameterError(f"kp and kd must be finite scalars or 1-D arrays (B,), got {kp!r}, {kd!r}")
        sizes = ({len(kp), len(kd)} | {t.shape[2] for t in tables}) - {1}
        if len(sizes) > 1:
            raise ParameterError(f"the batch sizes of the tables and gains disagree: {sorted(sizes)}")
        self.batch = sizes.pop() if sizes else 1
        self.t0, self.step, self.na = float(t0), float(step), na
        self.kp, self.kd = kp, kd
        self.tables = tuple(tables)
        combined = tables[0] + kp * tables[1] + kd * tables[2]  # (N, na, B or 1)
        self.combined = combined
        self.slopes = np.diff(combined, axis=0, append=combined[-1:])
        self._inv_step = 1.0 / self.step
        self._last = len(combined) - 1
        self._q_act, self._v_act = np.asarray(mech.actuated_q), np.asarray(mech.actuated_v)

    @property
    def duration(self) -> float:
        """Time span of the tables [s]."""
        return self._last * self.step

    def actuators(self, t: float, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """Torques [N m or N] at time t [s] from the actuators' positions and rates, (na,) or (na, B)."""
        k, f = grid_position((t - self.t0) * self._inv_step, self._last)
        c = self.combined[k] + f * self.slopes[k]  # (na, B or 1)
        if theta.ndim == 1:  # one run: the tables and gains are shared (B = 1)
            if self.batch != 1:
                raise ParameterError(f"this law holds {self.batch} runs; pass theta and theta_dot as (na, B) arrays")
            return c[:, 0] - self.kp[0] * theta - self.kd[0] * theta_dot
        return c - self.kp * theta - self.kd * theta_dot

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Torques (na,) at time t [s] and tree state (q, v): the ``TorqueLaw`` interface of one run."""
        return self.actuators(t, q[self._q_act], v[self._v_act])

    def select(self, runs) -> FeedForwardPD:
        """The law of the given runs only (indices into the batch); a shared table or gain stays shared."""
        runs = np.asarray(runs, dtype=int)
        law = copy.copy(self)

        def pick(array):
            return array[..., runs] if array.shape[-1] > 1 else array

        law.kp, law.kd = pick(self.kp), pick(self.kd)
        law.tables = tuple(pick(t) for t in self.tables)
        law.combined, law.slopes = pick(self.combined), pick(self.slopes)
        law.batch = len(runs) if self.batch > 1 else 1
        return law

    @classmethod
    def tracking(cls, coordinates, t, x, x_dot, x_ddot, kp, kd) -> FeedForwardPD:
        """The law that tracks the reference x(t) in ``coordinates``: the reduced inverse dynamics plus PD.

        Args:
            coordinates: a set of reduced coordinates (``closedloop.ActuatedCoordinates`` or any other).
            t: the uniform grid times, shape (N,) [s].
            x, x_dot, x_ddot: the reference on that grid, shape (N, n) each.
            kp, kd: the gains, scalars or (B,).

        Raises:
            ParameterError: on a grid that is not uniform or shapes that disagree.
        """
        t = np.asarray(t, dtype=float)
        x, x_dot, x_ddot = (np.asarray(a, dtype=float) for a in (x, x_dot, x_ddot))
        n = coordinates.size
        if t.ndim != 1 or len(t) < 2 or any(a.shape != (len(t), n) for a in (x, x_dot, x_ddot)):
            raise ParameterError(f"t must be (N >= 2,) and x, x_dot, x_ddot (N, {n}), got {t.shape}, {x.shape}, {x_dot.shape}, {x_ddot.shape}")
        step = (t[-1] - t[0]) / (len(t) - 1)
        if not np.allclose(np.diff(t), step, rtol=1e-9, atol=0.0):
            raise ParameterError("the reference's times must be uniformly spaced")
        mech = coordinates.mech
        model, pdata, cdata = mech.model, mech.create_data(), coordinates.create_data()
        na = len(mech.actuated)
        tau, theta, theta_dot = np.empty((len(t), na)), np.empty((len(t), na)), np.empty((len(t), na))
        for k in range(len(t)):
            p = coordinates.point(cdata, x[k], x_dot[k])
            SH = coordinates.actuation(p.H)
            tau[k] = np.linalg.solve(SH.T, p.H.T @ pin.rnea(model, pdata, p.q, p.v, p.H @ x_ddot[k] + p.a0))
            theta[k], theta_dot[k] = p.q[mech.actuated_q], SH @ x_dot[k]
        return cls(mech, float(t[0]), float(step), tau, theta, theta_dot, kp, kd)


__all__ = ["FeedForwardPD", "grid_position"]

"""Trajectories for any mechanism: a cycloid between two points, in task space or joint space.

The cycloid profile (zero speed and acceleration at both ends, as the
paper's Eq. 30) from p0 to p1 over a duration D:

    p(t) = p0 + (p1 - p0) s(tau),   s = tau - sin(2 pi tau) / (2 pi),   tau = t / D.

In task space the mechanism's own inverse kinematics (assembly with the end
frame on the path, see _task) gives q(t); the tree velocity and acceleration
then solve the closures and the task rows together, in least squares (so the
internal modes are at rest, and their accelerations are set by the
dynamics, see _inverse):

    [J; T] v = [0; x_dot],     [J; T] a = [-Jdot v; x_ddot - Tdot v].

Rotation coordinates use the world angular velocity (see _task), which is
the rotation vector's rate for a frame turning about a fixed axis.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._closures import closure_drift
from ._errors import ParameterError
from ._task import TaskKinematics


@dataclasses.dataclass(frozen=True)
class Cycloid:
    """A cycloidal move from ``start`` to ``end`` over ``duration``.

    Attributes:
        start, end: the two points, shape (n,) [m, rad, or the joints' units].
        duration: [s].
    """

    start: np.ndarray
    end: np.ndarray
    duration: float

    def __post_init__(self):
        start, end = (np.asarray(p, dtype=float) for p in (self.start, self.end))
        if start.shape != end.shape or start.ndim != 1 or not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
            raise ParameterError(f"a cycloid needs two finite points of one size, got {self.start!r} and {self.end!r}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ParameterError(f"a cycloid's duration must be > 0 [s], got {self.duration!r}")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)

    def times(self, samples: int) -> np.ndarray:
        """``samples`` evenly spaced times over [0, duration] [s]."""
        return np.linspace(0.0, self.duration, samples)

    def __call__(self, t) -> np.ndarray:
        """p(t), shape (N, n)."""
        return self.sample(t)[0]

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, p_dot, p_ddot) at times t, each shape (N, n)."""
        tau = np.asarray(t, dtype=float)[:, None] / self.duration
        w = 2 * np.pi
        s = tau - np.sin(w * tau) / w
        s_dot = (1.0 - np.cos(w * tau)) / self.duration
        s_ddot = w * np.sin(w * tau) / self.duration**2
        delta = self.end - self.start
        return self.start + delta * s, delta * s_dot, delta * s_ddot


def task_rates(kin: TaskKinematics, q: np.ndarray, x_dot: np.ndarray, x_ddot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v, a) of an assembled q that give the end frame the rates (x_dot, x_ddot) and keep the closures.

    Raises:
        ParameterError: when the task rates cannot be produced (an inverse singularity).
    """
    V, A = task_rates_many(kin, np.asarray(q, dtype=float)[None], np.asarray(x_dot, dtype=float)[None], np.asarray(x_ddot, dtype=float)[None])
    return V[0], A[0]


def task_rates_many(kin: TaskKinematics, Q: np.ndarray, X_dot: np.ndarray, X_ddot: np.ndarray, jacobians: np.ndarray | None = None,
                    times: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """:func:`task_rates` at N assembled samples: (V, A), each (N, nv), the least-squares solves stacked.

    Args:
        Q: the assemblies, shape (N, nq).
        X_dot, X_ddot: the end frame's rates, shape (N, nx).
        jacobians: [J; T] at each assembly (``TaskPose.jacobian``), shape (N, m + nx, nv), when known.
        times: the samples' times [s], which an error names (else it names the sample's index).

    Raises:
        ParameterError: when the task rates cannot be produced at a sample (an inverse singularity), naming it.
    """
    mech = kin.mech
    model, data = mech.model, kin.data
    compiled = kin._compiled.rates(Q, X_dot, X_ddot) if kin._compiled is not None else None
    if compiled is not None:  # the same solves in the numba kernel (_compiled_ik._rates)
        V, A, miss = compiled
        _check_rates(kin, X_dot, miss > 1e-7, times)
        return V, A
    if jacobians is None:
        jacobians = np.array([np.vstack(kin.jacobians(q)[1:]) for q in Q])
    m = mech.constraint_rows
    # lstsq's minimum-norm solution, its cut-off eps max(rows, nv) s_max: one pseudo-inverse per sample, used twice
    pinv = np.linalg.pinv(jacobians, rtol=np.finfo(float).eps * max(jacobians.shape[1:]))
    rhs = np.concatenate([np.zeros((len(Q), m)), X_dot], axis=1)
    V = np.einsum("kvr,kr->kv", pinv, rhs)
    scale = np.maximum(1.0, np.abs(rhs).max(axis=1))
    _check_rates(kin, X_dot, np.abs(np.einsum("krv,kv->kr", jacobians, V) - rhs).max(axis=1) > 1e-7 * scale, times)
    second = np.empty_like(rhs)
    for k, (q, v) in enumerate(zip(Q, V)):
        drift = closure_drift(mech, data, q, v)  # runs forwardKinematics(q, v, 0)
        pin.updateFramePlacements(model, data)
        frame_drift = pin.getFrameClassicalAcceleration(model, data, kin.frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).vector[kin.rows]
        second[k, :m], second[k, m:] = -drift, X_ddot[k] - frame_drift
    return V, np.einsum("kvr,kr->kv", pinv, second)


def _check_rates(kin: TaskKinematics, X_dot: np.ndarray, miss: np.ndarray, times: np.ndarray | None) -> None:
    """ParameterError naming the first sample whose task rates [J; T] v misses (an inverse singularity)."""
    if miss.any():
        k = int(np.flatnonzero(miss)[0])
        where = "here" if len(X_dot) == 1 and times is None else f"at t = {times[k]:.6g} s" if times is not None else f"at sample {k}"
        raise ParameterError(f"the end frame '{kin.task.frame}' cannot move at {X_dot[k].tolist()} {where}: an inverse singularity")


@dataclasses.dataclass(frozen=True)
class TaskMotion:
    """A consistent motion of the tree along a task path.

    Attributes:
        t: times, shape (N,) [s].
        q, v, a: the tree's motion, shapes (N, nq), (N, nv), (N, nv).
        theta, theta_dot: the actuators' positions and rates, shape (N, na).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray


def task_motion(kin: TaskKinematics, path: Cycloid, t: np.ndarray, q_start: np.ndarray, q: np.ndarray | None = None,
                jacobians: np.ndarray | None = None) -> TaskMotion:  # fmt: skip
    """The tree's motion along a task path: q by assembly (each sample from the previous), then v and a.

    Args:
        kin: the mechanism's task.
        path: the end frame's path (anything with ``sample(t)``).
        t: sample times, shape (N,) [s].
        q_start: a configuration near the first sample's assembly.
        q: the assemblies, shape (N, nq), when they are already known (e.g. from a margin check).
        jacobians: [J; T] at those assemblies (``MotionMargin.jacobians``), when known.

    Raises:
        ClosureError: a sample is out of reach (naming its time).
        ParameterError: the path's rates cannot be produced at a sample (naming its time).
    """
    mech = kin.mech
    t = np.asarray(t, dtype=float)
    x, x_dot, x_ddot = path.sample(t)
    if q is None:
        assembled = kin.solve_path(x, q_start, times=t)
        Q, jacobians = assembled.q, assembled.jacobian
    else:
        Q = np.asarray(q, dtype=float)
    V, A = task_rates_many(kin, Q, x_dot, x_ddot, jacobians, times=t)
    return TaskMotion(t, Q, V, A, mech.actuator_angles(Q), V[:, mech.actuated_v])

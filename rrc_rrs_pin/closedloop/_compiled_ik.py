"""The compiled route of inverse kinematics by assembly: ``TaskKinematics._gauss_newton`` in one numba kernel.

A map's flood, a motion's assembly and a design's evaluation spend their
time in the damped Gauss-Newton of :mod:`._task`: about five Python calls
into Pinocchio and numpy per step and pose (the closures' residual and
Jacobian, the frame's pose and Jacobian, the SVD, the integration). This
module writes the same iteration once more over :mod:`._compiled`'s tree
(joint placements, closure rows and point Jacobians in world axes), so that
K poses are one call:

- the system [r(q); x(q) - x; x_h(q) - held] and its Jacobian [J; T; T_h],
  with T the frame's LOCAL_WORLD_ALIGNED Jacobian rows (the frame origin's
  velocity, then the world angular velocity) and a rotation coordinate's
  error wrapped to (-pi, pi], as ``_task``;
- the Gauss-Newton step -V S^+ U^T e with lstsq's cut-off, the
  Levenberg-Marquardt step -V diag(s / (s^2 + mu^2)) U^T e after a rejected
  one, the cap MAX_TASK_STEP, the acceptance test and the stall test, each
  exactly ``_task``'s; the SVD is a one-sided Jacobi one, warm-started by the
  pose's last right singular vectors.

The kernel decides nothing the Python route would decide differently: a
pose it cannot take (a frame rotation near a half turn, which its log3
does not handle; a Jacobi SVD that does not converge) comes back with
``FAILED`` and the caller solves that pose by the Python route. The two
routes are the same maths and differ by rounding only;
tests/test_compiled_ik.py checks them against each other.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import _compiled

DONE, FAILED = 0, 1
"""A compiled pose's status: solved as the Python route would (converged or not), or to be solved by it."""


class TaskFrame(NamedTuple):
    """The task's end frame on its joint, and the rows of the inverse kinematics."""

    joint: int
    R: np.ndarray  # (3, 3) the frame's placement in its joint
    p: np.ndarray  # (3,)
    rows: np.ndarray  # (nx + nh,) int: indices in [position (3), rotation vector (3)], the task's then the held ones


class IkWork(NamedTuple):
    """One pose's work: the system at q and at a trial, and the SVD."""

    e: np.ndarray  # (mr,)
    A: np.ndarray  # (mr, nv)
    e_trial: np.ndarray  # (mr,)
    A_trial: np.ndarray  # (mr, nv)
    J6: np.ndarray  # (6, nv) the frame's world Jacobian
    B: np.ndarray  # (mr, nv) SVD work
    s: np.ndarray  # (nv,)
    U: np.ndarray  # (mr, nv)
    V: np.ndarray  # (nv, nv) the turning V
    Vs: np.ndarray  # (nv, nv)
    step: np.ndarray  # (nv,)
    trial: np.ndarray  # (nq,)
    target: np.ndarray  # (nx + nh,)


def _system(joints, dofs, closures, kin, cwork, frame, target, q, e, A, J6):
    """e, A <- the system and its Jacobian at q (module docstring); False where the kernel cannot take q."""
    _positions(joints, q, kin)
    if not _closure_rows(dofs, closures, kin, cwork):
        return False
    m, nv = len(cwork.r), A.shape[1]
    for i in range(m):
        e[i] = cwork.r[i]
        for k in range(nv):
            A[i, k] = cwork.J[i, k]
    R, P, j = kin.R, kin.P, frame.joint
    Rf = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            Rf[a, b] = R[j, a, 0] * frame.R[0, b] + R[j, a, 1] * frame.R[1, b] + R[j, a, 2] * frame.R[2, b]
    origin = _add3(_row3i(P, j), _rotate3i(R, j, (frame.p[0], frame.p[1], frame.p[2])))
    rotation = np.zeros(3)
    for i in frame.rows:
        if i >= 3:
            rotation, fine = _log3(Rf)
            if not fine:
                return False
            break
    _point_jacobian(dofs.chain, dofs.kind, dofs.joint, P, kin.AX, j, origin, J6)
    for k in range(len(frame.rows)):
        i = frame.rows[k]
        if i < 3:
            error = origin[i] - target[k]
        else:  # rotation vectors compared modulo a turn, as _task's (error + pi) % (2 pi) - pi
            error = rotation[i - 3] - target[k] + math.pi
            error = error - 2.0 * math.pi * math.floor(error / (2.0 * math.pi)) - math.pi
        e[m + k] = error
        for c in range(nv):
            A[m + k, c] = J6[i, c]
    return True


def _norm(e):
    s = 0.0
    for i in range(len(e)):
        s += e[i] * e[i]
    return math.sqrt(s)


def _solve_pose(joints, dofs, closures, kin, cwork, frame, w, q, tol, max_iter, max_step, stall):
    """Damped Gauss-Newton from q (overwritten with the result) to w.target; (status, residual norm, steps)."""
    if not _system(joints, dofs, closures, kin, cwork, frame, w.target, q, w.e, w.A, w.J6):
        return FAILED, np.inf, 0
    mr, nv = w.A.shape
    norm = _norm(w.e)
    lam, iterations, stopped, moved = 0.0, 0, False, True
    cutoff = 2.220446049250313e-16 * max(mr, nv)
    for a in range(nv):
        for b in range(nv):
            w.V[a, b] = 1.0 if a == b else 0.0
    while not stopped and norm > tol and iterations < max_iter:
        iterations += 1
        if moved:
            if not _jacobi_svd(w.A, w.V, w.B, w.s, w.U, w.Vs):
                return FAILED, norm, iterations
            moved = False
        damped = lam > 1e-10
        mu2 = 0.0
        if damped:
            largest = 0.0
            for a in range(mr):
                for b in range(nv):
                    largest = max(largest, abs(w.A[a, b]))
            mu2 = lam * max(largest, 1e-12) ** 2
        biggest = 0.0
        for k in range(nv):
            w.step[k] = 0.0
        for k in range(nv):
            s = w.s[k]
            if damped:
                weight = s / (s * s + mu2)
            else:
                weight = 1.0 / s if s > cutoff * w.s[0] else 0.0
            if weight == 0.0:
                continue
            projected = 0.0
            for i in range(mr):
                projected -= w.e[i] * w.U[i, k]
            for i in range(nv):
                w.step[i] += weight * projected * w.Vs[i, k]
        for i in range(nv):
            biggest = max(biggest, abs(w.step[i]))
        shrink = min(1.0, max_step / max(biggest, 1e-300))
        for i in range(nv):
            w.step[i] *= shrink
        _integrate_into(joints, q, w.step, w.trial)
        if not _system(joints, dofs, closures, kin, cwork, frame, w.target, w.trial, w.e_trial, w.A_trial, w.J6):
            return FAILED, norm, iterations
        trial_norm = _norm(w.e_trial)
        if trial_norm < norm:
            # an accepted uncapped step that lowers the residual by less than the stall fraction: a
            # least-squares minimum off the closures, the pose is out of reach
            stopped = not shrink < 1.0 and trial_norm > (1.0 - stall) * norm
            q[:] = w.trial
            w.e[:] = w.e_trial
            w.A[:, :] = w.A_trial
            norm, moved = trial_norm, True
            lam = lam * 0.1 if lam > 1e-9 else 0.0
        else:
            lam = max(lam * 100.0, 1e-8)
            stopped = lam > 1e4
    return DONE, norm, iterations


def _solve_many(joints, dofs, closures, kin, cwork, frame, w, X, held, Q, tol, max_iter, max_step, stall, norms, steps, jacobians, status):
    """Every pose k: Q[k] <- its assembly from Q[k] at the task pose X[k] (and the held values), with its
    residual norm, steps, [J; T; T_h] and status."""
    nx = X.shape[1]
    for k in range(len(X)):
        for i in range(nx):
            w.target[i] = X[k, i]
        for i in range(len(held)):
            w.target[nx + i] = held[i]
        status[k], norms[k], steps[k] = _solve_pose(joints, dofs, closures, kin, cwork, frame, w, Q[k], tol, max_iter, max_step, stall)
        jacobians[k] = w.A


_SHARED = (
    "_positions", "_closure_rows", "_point_jacobian", "_integrate_into", "_jacobi_svd", "_log3", "_row3i", "_rotate3i", "_add3",
)  # fmt: skip
"""The tree's compiled functions this kernel calls, from :mod:`._compiled`."""

_KERNEL_FUNCTIONS = ("_system", "_norm", "_solve_pose", "_solve_many")

_kernel: dict[str, object] = {}


def kernel(name: str):
    """The numba-compiled function ``name`` of this kernel (compiled on first use)."""
    if not _kernel:
        import numba

        for function in _SHARED:
            globals()[function] = _compiled.kernel(function)
        for function in _KERNEL_FUNCTIONS:
            globals()[function] = numba.njit(cache=True, error_model="numpy")(globals()[function])
        _kernel.update({function: globals()[function] for function in _KERNEL_FUNCTIONS})
    return _kernel[name]


class CompiledTask:
    """A task's compiled inverse kinematics on one mechanism (one instance serves one thread: it holds scratch).

    Args:
        mech: the mechanism (``_compiled.unsupported_reason(mech)`` must be None).
        frame_id: the task frame's id in mech.model.
        rows: the inverse kinematics' rows (the task's, then the held ones), indices in [position, rotation vector].
    """

    def __init__(self, mech, frame_id: int, rows: np.ndarray):
        tree = _compiled.tree_of(mech)
        self.tree = tree
        frame = mech.model.frames[frame_id]
        self.frame = TaskFrame(int(frame.parentJoint), np.array(frame.placement.rotation), np.array(frame.placement.translation),
                               np.asarray(rows, np.int64))  # fmt: skip
        nv, nj, nq = mech.model.nv, mech.model.njoints, mech.model.nq
        m = int(tree.closures.rows.sum())
        mr = m + len(rows)
        z = np.zeros
        R = z((nj, 3, 3))
        R[0] = np.eye(3)
        self.kin = _compiled.Kinematics(R, z((nj, 3)), z((nv, 3)), z((nj, 3)), z((nj, 3)), z((nj, 3)), z((nj, 3)), z((nj, 3, 1)),
                                        z((nj, 3, 1)), z((3, 3)), z((3, 3)))  # fmt: skip
        self.closure_work = _compiled.ClosureWork(z(m), z((m, nv)), z((6, nv)), z((6, nv)), z(m))
        self.work = IkWork(z(mr), z((mr, nv)), z(mr), z((mr, nv)), z((6, nv)), z((mr, nv)), z(nv), z((mr, nv)), np.eye(nv),
                           z((nv, nv)), z(nv), z(nq), z(len(rows)))  # fmt: skip
        self.shape = (mr, nv)

    def solve_many(self, X, held, Q_guess, tol: float, max_iter: int, max_step: float, stall: float):
        """(q (K, nq), residual norms (K,), steps (K,), [J; T; T_h] (K, mr, nv), status (K,)) from the guesses."""
        X = np.ascontiguousarray(X, dtype=float)
        Q = np.array(Q_guess, dtype=float, order="C")
        K = len(X)
        norms, steps, status = np.zeros(K), np.zeros(K, np.int64), np.zeros(K, np.int64)
        jacobians = np.zeros((K, *self.shape))
        t = self.tree
        kernel("_solve_many")(t.joints, t.dofs, t.closures, self.kin, self.closure_work, self.frame, self.work, X,
                              np.ascontiguousarray(held, dtype=float), Q, float(tol), int(max_iter), float(max_step), float(stall),
                              norms, steps, jacobians, status)  # fmt: skip
        return Q, norms, steps, jacobians, status


__all__ = ["DONE", "FAILED", "CompiledTask", "kernel"]

"""The compiled route of inverse kinematics by assembly: ``TaskKinematics._gauss_newton`` in one numba kernel.

A map's flood, a motion's assembly and a design's evaluation spend their
time in the damped Gauss-Newton of :mod:`._task`: about five Python calls
into Pinocchio and numpy per step and pose (the closures' residual and
Jacobian, the frame's pose and Jacobian, the SVD, the integration). This
module writes the same iteration once more over :mod:`._compiled`'s tree
(joint placements, closure rows and point Jacobians in world axes), so that
K poses, or a whole path with its rates (``_trajectory.task_rates``), are one
call:

- the system [r(q); x(q) - x; x_h(q) - held] and its Jacobian [J; T; T_h],
  with T the frame's LOCAL_WORLD_ALIGNED Jacobian rows (the frame origin's
  velocity, then the world angular velocity) and a rotation coordinate's
  error wrapped to (-pi, pi], as ``_task``;
- the Gauss-Newton step, the minimum-norm least-squares solution of
  A dq = -e, and after a rejected step the Levenberg-Marquardt one,
  (A^T A + mu^2 I)^-1 A^T (-e), the cap MAX_TASK_STEP, the acceptance test
  and the stall test, each ``_task``'s. Where ``_task`` takes both steps
  from an SVD (-V S^+ U^T e with lstsq's cut-off eps max(m, n) s_max, and
  -V diag(s / (s^2 + mu^2)) U^T e), this kernel takes the first from a
  complete orthogonal decomposition (Householder QR with column pivoting,
  cut at the same relative size of its diagonal, then the trailing columns
  rotated away: Golub and Van Loan, Matrix Computations, 4th ed., 5.5.2) and
  the second from a Cholesky factor of A^T A + mu^2 I: the same steps in
  exact arithmetic, a tenth of the work of a Jacobi SVD on the delta's
  21 x 24 system.

The kernel decides nothing the Python route would decide differently: a
pose it cannot take (a frame rotation near a half turn, which its log3
does not handle; a damped system its Cholesky factor refuses) comes back with
``FAILED`` and the caller solves that pose by the Python route. The two
routes are the same maths and differ by rounding only;
tests/test_compiled_ik.py checks them against each other.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import _compiled
from ._compiled import (  # the tree's functions; ik_kernel rebinds each name to its compiled version
    _add3, _cholesky_into, _cholesky_substitute, _closure_drift, _closure_rows, _integrate_into, _log3, _point_acceleration,
    _point_jacobian, _positions, _rotate3i, _row3i, _velocities,
)  # fmt: skip

EPS = float(np.finfo(float).eps)
"""Machine epsilon: lstsq's relative cut-off is EPS max(rows, columns)."""

DONE, FAILED = 0, 1
"""A compiled pose's status: solved as the Python route would (converged or not), or to be solved by it."""


class TaskFrame(NamedTuple):
    """The task's end frame on its joint, and the rows of the inverse kinematics."""

    joint: int
    R: np.ndarray  # (3, 3) the frame's placement in its joint
    p: np.ndarray  # (3,)
    rows: np.ndarray  # (nx + nh,) int: indices in [position (3), rotation vector (3)], the task's then the held ones


class IkWork(NamedTuple):
    """One pose's work: the system at q and at a trial, and the steps' factorisations."""

    e: np.ndarray  # (mr,)
    A: np.ndarray  # (mr, nv)
    e_trial: np.ndarray  # (mr,)
    A_trial: np.ndarray  # (mr, nv)
    J6: np.ndarray  # (6, nv) the frame's world Jacobian
    W: np.ndarray  # (mr, nv) the decomposition, in place
    c: np.ndarray  # (mr,) its right-hand side, turned
    perm: np.ndarray  # (nv,) int: its column order
    Z: np.ndarray  # (nv, nv + 1) the trailing rotations' vectors
    y: np.ndarray  # (nv,)
    G: np.ndarray  # (nv, nv) A^T A + mu^2 I
    L: np.ndarray  # (nv, nv) its Cholesky factor
    g: np.ndarray  # (nv, 1)
    step: np.ndarray  # (nv,)
    trial: np.ndarray  # (nq,)
    target: np.ndarray  # (nx + nh,)


def _frame_origin(kin, frame):
    """The task frame's world origin (a tuple), from the joint placements in kin."""
    return _add3(_row3i(kin.P, frame.joint), _rotate3i(kin.R, frame.joint, (frame.p[0], frame.p[1], frame.p[2])))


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
    origin = _frame_origin(kin, frame)
    rotation = (0.0, 0.0, 0.0)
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


def _minimum_norm_step(A, e, cutoff, w):
    """w.step <- the minimum-norm least-squares solution of A dq = -e (lstsq's, with its relative cut-off) by a
    complete orthogonal decomposition: A P = Q [R11 R12; 0 0], then [R11 R12] = [T 0] Z (module docstring)."""
    m, n = A.shape
    W, c, perm, Z, y = w.W, w.c, w.perm, w.Z, w.y
    for i in range(m):
        c[i] = -e[i]
        for j in range(n):
            W[i, j] = A[i, j]
    for j in range(n):
        perm[j] = j
    rank, first = 0, 0.0
    for k in range(min(m, n)):
        # the pivot: the column of largest norm below row k (recomputed, not downdated: the systems are small)
        best, p = -1.0, k
        for j in range(k, n):
            acc = 0.0
            for i in range(k, m):
                acc += W[i, j] * W[i, j]
            if acc > best:
                best, p = acc, j
        alpha = math.sqrt(best)
        if k == 0:
            first = alpha
        if alpha <= cutoff * first or alpha == 0.0:
            break
        if p != k:
            for i in range(m):
                W[i, k], W[i, p] = W[i, p], W[i, k]
            perm[k], perm[p] = perm[p], perm[k]
        x0 = W[k, k]
        s = -alpha if x0 >= 0.0 else alpha
        v0 = x0 - s
        vtv = alpha * alpha - x0 * x0 + v0 * v0
        W[k, k] = s
        for j in range(k + 1, n):
            acc = v0 * W[k, j]
            for i in range(k + 1, m):
                acc += W[i, k] * W[i, j]
            f = 2.0 * acc / vtv
            W[k, j] -= f * v0
            for i in range(k + 1, m):
                W[i, j] -= f * W[i, k]
        acc = v0 * c[k]
        for i in range(k + 1, m):
            acc += W[i, k] * c[i]
        f = 2.0 * acc / vtv
        c[k] -= f * v0
        for i in range(k + 1, m):
            c[i] -= f * W[i, k]
        rank = k + 1
    r = rank
    # [R11 R12] = [T 0] Z: a reflector per row, from the last, on its diagonal entry and the trailing columns
    for k in range(r - 1, -1, -1):
        alpha2 = W[k, k] * W[k, k]
        for j in range(r, n):
            alpha2 += W[k, j] * W[k, j]
        alpha = math.sqrt(alpha2)
        x0 = W[k, k]
        s = -alpha if x0 >= 0.0 else alpha
        Z[k, 0] = x0 - s
        for j in range(r, n):
            Z[k, 1 + j - r] = W[k, j]
        Z[k, n] = alpha2 - x0 * x0 + Z[k, 0] * Z[k, 0]  # v^T v
        W[k, k] = s
        for i in range(k):
            acc = W[i, k] * Z[k, 0]
            for j in range(r, n):
                acc += W[i, j] * Z[k, 1 + j - r]
            f = 2.0 * acc / Z[k, n] if Z[k, n] > 0.0 else 0.0
            W[i, k] -= f * Z[k, 0]
            for j in range(r, n):
                W[i, j] -= f * Z[k, 1 + j - r]
    for i in range(n):
        y[i] = 0.0
    for i in range(r - 1, -1, -1):  # T w = c
        acc = c[i]
        for j in range(i + 1, r):
            acc -= W[i, j] * y[j]
        y[i] = acc / W[i, i]
    for k in range(r):  # y <- H_(r-1) ... H_0 [w; 0]
        if Z[k, n] > 0.0:
            acc = Z[k, 0] * y[k]
            for j in range(r, n):
                acc += Z[k, 1 + j - r] * y[j]
            f = 2.0 * acc / Z[k, n]
            y[k] -= f * Z[k, 0]
            for j in range(r, n):
                y[j] -= f * Z[k, 1 + j - r]
    for j in range(n):
        w.step[perm[j]] = y[j]


def _damped_step(A, e, mu2, w):
    """w.step <- (A^T A + mu2 I)^-1 A^T (-e), the Levenberg-Marquardt step; False when its factor fails."""
    m, n = A.shape
    G, g = w.G, w.g
    for a in range(n):
        acc = 0.0
        for i in range(m):
            acc -= A[i, a] * e[i]
        g[a, 0] = acc
        for b in range(a + 1):
            acc = 0.0
            for i in range(m):
                acc += A[i, a] * A[i, b]
            G[a, b] = acc
            G[b, a] = acc
        G[a, a] += mu2
    if not _cholesky_into(G, 0, n, w.L):
        return False
    _cholesky_substitute(w.L, n, g, 0)
    for a in range(n):
        w.step[a] = g[a, 0]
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
    lam, iterations, stopped = 0.0, 0, False
    cutoff = EPS * max(mr, nv)
    while not stopped and norm > tol and iterations < max_iter:
        iterations += 1
        if lam > 1e-10:  # after a rejected step: Levenberg-Marquardt's
            largest = 0.0
            for a in range(mr):
                for b in range(nv):
                    largest = max(largest, abs(w.A[a, b]))
            if not _damped_step(w.A, w.e, lam * max(largest, 1e-12) ** 2, w):
                return FAILED, norm, iterations
        else:
            _minimum_norm_step(w.A, w.e, cutoff, w)
        biggest = 0.0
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
            norm = trial_norm
            lam = lam * 0.1 if lam > 1e-9 else 0.0
        else:
            lam = max(lam * 100.0, 1e-8)
            stopped = lam > 1e4
    return DONE, norm, iterations


def _solve_many(joints, dofs, closures, kin, cwork, frame, w, X, held, Q, chain, tol, max_iter, max_step, stall, norms, steps, jacobians, status):
    """Every pose k: Q[k] <- its assembly at X[k] (and the held values) from Q[k], with its residual norm, steps,
    [J; T; T_h] and status. A ``chain`` is a path: pose k starts from pose k - 1's assembly, and the chain stops
    at the first pose that fails or does not converge. Returns how many poses were taken (converged, for a chain)."""
    nx = X.shape[1]
    for k in range(len(X)):
        if chain and k > 0:
            Q[k] = Q[k - 1]
        for i in range(nx):
            w.target[i] = X[k, i]
        for i in range(len(held)):
            w.target[nx + i] = held[i]
        status[k], norms[k], steps[k] = _solve_pose(joints, dofs, closures, kin, cwork, frame, w, Q[k], tol, max_iter, max_step, stall)
        jacobians[k] = w.A
        if chain and (status[k] != DONE or not norms[k] <= tol):
            return k
    return len(X)


def _rates(joints, dofs, closures, kin, cwork, frame, w, Q, X_dot, X_ddot, V, Acc, miss):
    """Every sample k of an assembled path: V[k], Acc[k] <- the minimum-norm solutions of
    [J; T] v = [0; x_dot] and [J; T] a = [-Jdot v; x_ddot - Tdot v] (``_trajectory.task_rates``), and miss[k] <- how
    far [J; T] v misses its right-hand side, relative to max(1, |rhs|) (an inverse singularity where it is large).
    Returns False where the kernel cannot take a sample (its frame near a half turn)."""
    m, nv, nx = len(cwork.r), V.shape[1], X_dot.shape[1]
    rows = m + nx
    A, e = w.A_trial[:rows], w.e_trial[:rows]
    cutoff = EPS * max(rows, nv)
    for k in range(len(Q)):
        if not _system(joints, dofs, closures, kin, cwork, frame, w.target, Q[k], w.e_trial, w.A_trial, w.J6):
            return False
        scale = 1.0
        for i in range(rows):
            e[i] = 0.0 if i < m else -X_dot[k, i - m]
            scale = max(scale, abs(e[i]))
        _minimum_norm_step(A, e, cutoff, w)
        worst = 0.0
        for i in range(rows):
            acc = -e[i]
            for c in range(nv):
                V[k, c] = w.step[c]
                acc -= A[i, c] * w.step[c]
            worst = max(worst, abs(acc))
        miss[k] = worst / scale
        _velocities(joints, V[k], kin)
        _closure_drift(closures, kin, cwork.drift)
        lin, ang = _point_acceleration(kin, frame.joint, _frame_origin(kin, frame))
        for i in range(m):
            e[i] = cwork.drift[i]
        for i in range(nx):
            r = frame.rows[i]
            e[m + i] = -(X_ddot[k, i] - (lin[r] if r < 3 else ang[r - 3]))
        _minimum_norm_step(A, e, cutoff, w)
        for c in range(nv):
            Acc[k, c] = w.step[c]
    return True


_SHARED = (
    "_positions", "_closure_rows", "_point_jacobian", "_integrate_into", "_cholesky_into", "_cholesky_substitute", "_log3", "_row3i",
    "_rotate3i", "_add3", "_velocities", "_closure_drift", "_point_acceleration",
)  # fmt: skip
"""The tree's compiled functions this kernel calls, from :mod:`._compiled`."""

_KERNEL_FUNCTIONS = ("_frame_origin", "_system", "_minimum_norm_step", "_damped_step", "_norm", "_solve_pose", "_solve_many", "_rates")

_kernel: dict[str, object] = {}


def ik_kernel(name: str):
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
        self.kin, self.closure_work = _compiled.kinematics_work(nj, nv), _compiled.closure_work(m, nv)
        self.work = IkWork(z(mr), z((mr, nv)), z(mr), z((mr, nv)), z((6, nv)), z((mr, nv)), z(mr), z(nv, np.int64), z((nv, nv + 1)),
                           z(nv), z((nv, nv)), z((nv, nv)), z((nv, 1)), z(nv), z(nq), z(len(rows)))  # fmt: skip
        self.shape = (mr, nv)

    def solve_many(self, X, held, Q_guess, tol: float, max_iter: int, max_step: float, stall: float, chain: bool = False):
        """(q (K, nq), residual norms (K,), steps (K,), [J; T; T_h] (K, mr, nv), status (K,), count) from the
        guesses; a ``chain`` takes Q_guess[0] only and solves the poses as a path (see ``_solve_many``)."""
        X = np.ascontiguousarray(X, dtype=float)
        Q = np.array(Q_guess, dtype=float, order="C")
        K = len(X)
        norms, steps, status = np.zeros(K), np.zeros(K, np.int64), np.zeros(K, np.int64)
        jacobians = np.zeros((K, *self.shape))
        t = self.tree
        count = ik_kernel("_solve_many")(t.joints, t.dofs, t.closures, self.kin, self.closure_work, self.frame, self.work, X,
                                         np.ascontiguousarray(held, dtype=float), Q, bool(chain), float(tol), int(max_iter),
                                         float(max_step), float(stall), norms, steps, jacobians, status)  # fmt: skip
        return Q, norms, steps, jacobians, status, int(count)

    def rates(self, Q, X_dot, X_ddot):
        """(V, A, miss) of an assembled path (see ``_rates``), or None where the kernel cannot take a sample."""
        Q = np.ascontiguousarray(Q, dtype=float)
        V, A, miss = np.zeros((len(Q), self.shape[1])), np.zeros((len(Q), self.shape[1])), np.zeros(len(Q))
        t = self.tree
        ok = ik_kernel("_rates")(t.joints, t.dofs, t.closures, self.kin, self.closure_work, self.frame, self.work, Q,
                              np.ascontiguousarray(X_dot, dtype=float), np.ascontiguousarray(X_ddot, dtype=float), V, A, miss)  # fmt: skip
        return (V, A, miss) if ok else None


__all__ = ["DONE", "FAILED", "CompiledTask", "ik_kernel"]

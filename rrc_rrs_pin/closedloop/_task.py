"""The task of a mechanism: an end frame and the pose coordinates of it that the actuators control.

A task is a frame of the tree and some of its six world pose coordinates
(:data:`COORDINATES`): the five-bar's tip (x, z), the delta's platform
(x, y, z), the 2-RRC/1-RRS's platform (x, z, ry). Position coordinates are the
frame origin's world position [m]; rotation coordinates are the components of
the rotation vector log3(R) [rad] (the angle, for a frame that turns about a
fixed world axis, as every planar or parallel mechanism here does), and their
rates are the world angular velocity's components.

**Inverse kinematics by assembly.** The pose x is reached by adding a task
closure to the world, T-rows ``task(q) - x = 0``, to the loop closures, and
solving both for every joint at once by damped Gauss-Newton (the actuated
joints are free; they are the answer).

**Held coordinates.** Some pose coordinates outside the task are the
mechanism's to keep, not the actuators' to move: a delta's parallelograms keep
its platform level. Yet its closures alone also admit assemblies with the
platform tilted (the six rods, like a hexapod's legs, close on more than one
platform pose), and a solve may land on one. A task's ``held`` coordinates
join the inverse kinematics as rows ``x_h(q) - value = 0``, so only the
assemblies that keep them are found; they do not enter the indices.

**Singularity indices** at an assembled q, from the generic Jacobians: the
closure Jacobian J (m, nv), the task Jacobian T (nx, nv) and the velocity
basis G (nv, na: J G = 0, S G = I, so v = G theta_dot). Rates are made
commensurate with the task's characteristic length L: a rotation row of T is
multiplied by L, and a revolute actuator's column of G divided by L, so that
T G maps actuator speeds L theta_dot [m/s] to end-frame speeds [m/s].

- the **conditioning index** kappa = 1 / cond(T G) = sigma_min / sigma_max,
  in [0, 1]: 1 where the actuators move the end frame isotropically, 0 at
  either kind of singularity. It is the **margin** of a pose: a pose with
  kappa below the singular tolerance is singular;
- which kind: H (nv, nx) is the task basis, J H = 0, T H = I (the joint rates
  that move the end frame at unit speed). Near an inverse singularity (a leg
  stretched or folded: the actuated map loses rank) |H| blows up; near a
  direct one (the passive Jacobian with the actuators held loses rank) |G|
  does. A singular pose is inverse-singular when |H|_2 has grown more than
  |G|_2, each relative to its value at a reference pose (the map's home),
  else direct-singular;
- ``orientation`` is the sign of det(T G) (square tasks), which flips when a
  motion crosses either kind of singularity.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import pinocchio as pin

from . import _compiled, _compiled_ik
from ._closures import residual_and_jacobian, velocity_basis
from ._errors import ClosureError, ParameterError, SingularConfigurationError, unknown_name_message
from ._mechanism import Mechanism, frame_id

COORDINATES = ("x", "y", "z", "rx", "ry", "rz")
"""The pose coordinates a task may name: world position [m] and rotation vector [rad]."""

TASK_TOLERANCE = 1e-11
"""Residual norm of an inverse-kinematics assembly [m, rad]: the closures' and the task's together."""

MAX_TASK_STEP = 0.3
"""Largest change of any coordinate in one Gauss-Newton step [rad or m]: keeps a warm start on its branch."""

STALL = 0.1
"""A Gauss-Newton step that lowers the residual by less than this fraction has reached a least-squares
minimum [-]: Gauss-Newton converges quadratically onto a reachable pose, and linearly with ratio 1/2 onto
one at a stretched or folded leg (a square-root singularity), so only an unreachable pose crawls slower.
A step capped at MAX_TASK_STEP is not the Gauss-Newton step, and its gain says nothing of reachability
(a leg whose wrist passes near its hip axis must turn its hip by ~pi over a short task step): it never
counts as a stall."""


@dataclasses.dataclass(frozen=True)
class Task:
    """An end frame and the pose coordinates it controls.

    Attributes:
        frame: the frame's name in the tree.
        coordinates: names from :data:`COORDINATES`, in the order of x.
        length: the characteristic length L that turns rotation rates into
            speeds in the indices [m].
        held: {coordinate: value} of pose coordinates outside the task that
            the mechanism keeps at a value (module docstring) [m, rad].
    """

    frame: str
    coordinates: tuple[str, ...]
    length: float = 1.0
    held: Mapping[str, float] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "coordinates", tuple(self.coordinates))
        object.__setattr__(self, "held", {str(k): float(v) for k, v in dict(self.held).items()})
        for name in (*self.coordinates, *self.held):
            if name not in COORDINATES:
                raise ParameterError(f"task of frame '{self.frame}': " + unknown_name_message("coordinate", name, COORDINATES))
        if len(set(self.coordinates)) != len(self.coordinates) or not self.coordinates:
            raise ParameterError(f"task of frame '{self.frame}': coordinates must be distinct names, got {list(self.coordinates)}")
        if both := [name for name in self.held if name in self.coordinates]:
            raise ParameterError(f"task of frame '{self.frame}': {', '.join(both)} cannot be both a task coordinate and held")
        if bad := {k: v for k, v in self.held.items() if not np.isfinite(v)}:
            raise ParameterError(f"task of frame '{self.frame}': a held value must be finite, got {bad}")
        if not np.isfinite(self.length) or self.length <= 0:
            raise ParameterError(f"task of frame '{self.frame}': length must be > 0 [m], got {self.length!r}")

    @property
    def rows(self) -> np.ndarray:
        """Indices of the coordinates in [position (3), rotation vector (3)]."""
        return np.array([COORDINATES.index(c) for c in self.coordinates], dtype=int)

    @property
    def held_rows(self) -> np.ndarray:
        """Indices of the held coordinates in [position (3), rotation vector (3)]."""
        return np.array([COORDINATES.index(c) for c in self.held], dtype=int)

    @property
    def row_scale(self) -> np.ndarray:
        """1 for a position row, L for a rotation row: rates in m/s."""
        return np.where(self.rows >= 3, self.length, 1.0)


def _conditioning(TG: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(kappa = sigma_min / sigma_max, 0 where T G vanishes; sign of det(T G), 0 for a non-square task) of T G (..., nx, na)."""
    s = np.linalg.svd(TG, compute_uv=False)
    largest = s[..., 0]
    conditioning = np.where(largest > 0, s[..., -1] / np.where(largest > 0, largest, 1.0), 0.0)
    square = TG.shape[-1] == TG.shape[-2]
    orientation = np.sign(np.linalg.det(TG)).astype(int) if square else np.zeros(TG.shape[:-2], dtype=int)
    return conditioning, orientation


@dataclasses.dataclass(frozen=True)
class TaskPose:
    """An assembly with the end frame at a pose.

    Attributes:
        q: the tree configuration, shape (nq,).
        residual: the residual norm reached (closures and task) [m, rad].
        iterations: Gauss-Newton steps taken.
        jacobian: [J; T] at q (world axes, T unscaled), shape (m + nx, nv), or None.
    """

    q: np.ndarray
    residual: float
    iterations: int
    jacobian: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class TaskPath:
    """The assemblies of a path's K poses (:meth:`TaskKinematics.solve_path`), as :class:`TaskPose`'s fields stacked.

    Attributes:
        q: shape (K, nq).
        residual: shape (K,) [m, rad].
        iterations: shape (K,).
        jacobian: [J; T] at each q, shape (K, m + nx, nv).
    """

    q: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    jacobian: np.ndarray


@dataclasses.dataclass(frozen=True)
class PoseIndices:
    """The singularity indices of an assembled configuration (module docstring).

    Attributes:
        conditioning: kappa = 1 / cond(T G), in [0, 1] (0 where the actuators are locked).
        orientation: sign of det(T G) for a square task (+1 or -1), else 0.
        inverse_gain: |H|_2, the joint speed per unit end-frame speed [1/m]; inf where H does not exist.
        direct_gain: |G|_2, the joint speed per unit actuator speed L theta_dot [1/m]; inf where G does not exist.
    """

    conditioning: float
    orientation: int
    inverse_gain: float
    direct_gain: float

    @property
    def margin(self) -> float:
        """The singularity margin: kappa."""
        return self.conditioning

    def kind(self, reference: PoseIndices) -> str:
        """"inverse" or "direct": the singularity this pose is nearer, by the gain grown more since ``reference``."""
        return "inverse" if self.inverse_gain * reference.direct_gain > self.direct_gain * reference.inverse_gain else "direct"


class TaskKinematics:
    """A task bound to a mechanism: the frame id and the rows, looked up once.

    Holds a Pinocchio Data (scratch), so one instance serves one thread.

    Args:
        mech: the mechanism.
        task: the end frame and its coordinates.
        compiled: solve by the numba kernel of :mod:`._compiled_ik` where it takes the mechanism (the same
            iteration; a pose it cannot take is solved here), False: always by Pinocchio and numpy.

    Raises:
        ParameterError: the frame is not in the model (naming the closest frame).
    """

    def __init__(self, mech: Mechanism, task: Task, *, compiled: bool = True):
        self.mech, self.task = mech, task
        self.frame = frame_id(mech.model, task.frame)
        self.data = mech.create_data()
        self.rows = task.rows
        # The inverse kinematics' rows: the task's, then the held ones (compared with their values).
        self._ik_rows = np.concatenate([task.rows, task.held_rows])
        self._held_values = np.array(list(task.held.values()), dtype=float)
        self._rotation = self._ik_rows >= 3
        self._compiled = None
        if compiled and _compiled.numba_available() and _compiled.unsupported_reason(mech) is None:
            self._compiled = _compiled_ik.CompiledTask(mech, self.frame, self._ik_rows)
        self.scale = task.row_scale
        self.actuator_scale = np.array([task.length if mech.model.joints[mech.model.getJointId(n)].shortname().startswith(("JointModelR", "JointModelRevolute")) else 1.0
                                        for n in mech.actuated])  # fmt: skip

    def _pose_and_jacobian(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(x, T) of the frame's ``rows`` (the task's by default), from the joint Jacobians already in self.data."""
        model, data = self.mech.model, self.data
        rows = self.rows if rows is None else rows
        pin.updateFramePlacement(model, data, self.frame)
        oMf = data.oMf[self.frame]
        pose = np.concatenate([oMf.translation, pin.log3(oMf.rotation)])
        T = pin.getFrameJacobian(model, data, self.frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return pose[rows], T[rows]

    def coordinates(self, q: np.ndarray) -> np.ndarray:
        """x(q), shape (nx,) [m, rad]."""
        pin.framesForwardKinematics(self.mech.model, self.data, q)
        oMf = self.data.oMf[self.frame]
        return np.concatenate([oMf.translation, pin.log3(oMf.rotation)])[self.rows]

    def jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(closure residual r, closure Jacobian J (m, nv), task Jacobian T (nx, nv)) at q, world axes."""
        r, J = residual_and_jacobian(self.mech, self.data, q)  # computes the joint Jacobians T reads
        return r, J, self._pose_and_jacobian()[1]

    def _system(self, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """([r(q); x(q) - x; x_h(q) - held], [J; T; T_h]) at q: the inverse kinematics' residual and its Jacobian."""
        r, J = residual_and_jacobian(self.mech, self.data, q)
        pose, T = self._pose_and_jacobian(self._ik_rows)
        return np.concatenate([r, self._task_error(pose, np.concatenate([x, self._held_values]))]), np.vstack([J, T])

    def _task_jacobian(self, A: np.ndarray) -> np.ndarray:
        """[J; T] of the inverse kinematics' [J; T; T_h] (..., m + nx + nh, nv): the held rows dropped."""
        return A[..., : A.shape[-2] - len(self._held_values), :]

    def _task_error(self, pose: np.ndarray, x: np.ndarray) -> np.ndarray:
        error = pose - x
        if self._rotation.any():  # compare rotation vectors modulo a turn
            error[self._rotation] = (error[self._rotation] + np.pi) % (2 * np.pi) - np.pi
        return error

    def solve(self, x, q_guess: np.ndarray, *, tol: float = TASK_TOLERANCE, max_iter: int = 40) -> TaskPose:
        """The assembly with the end frame at x, from q_guess: inverse kinematics by assembly.

        Damped Gauss-Newton on [r(q); x(q) - x] over every joint, each step the
        least-squares one (so redundant closure rows and internal modes cost
        nothing), capped at MAX_TASK_STEP and accepted only when it lowers the
        residual (see :meth:`solve_many`, which this is at one pose).

        Raises:
            ClosureError: the residual stays above ``tol``: the pose is out of
                reach from this guess.
        """
        x = np.asarray(x, dtype=float)
        Q, norm, iterations, A = self._gauss_newton(x[None], np.asarray(q_guess, dtype=float)[None], tol, max_iter)
        if not norm[0] <= tol:
            raise ClosureError(
                f"the end frame '{self.task.frame}' cannot reach {dict(zip(self.task.coordinates, np.round(x, 6).tolist()))}: "
                f"residual {norm[0]:.3g} after {iterations[0]} steps (out of reach, or too far from the guess)",
                residual=float(norm[0]), tolerance=tol,
            )  # fmt: skip
        return TaskPose(Q[0], float(norm[0]), int(iterations[0]), self._task_jacobian(A[0]))

    def solve_path(self, X, q_start: np.ndarray, *, times: np.ndarray | None = None, tol: float = TASK_TOLERANCE,
                   max_iter: int = 40) -> TaskPath:  # fmt: skip
        """:meth:`solve` at K poses of a path, each from the last one's assembly (the first from ``q_start``).

        On the compiled route the whole path is one call; a pose the kernel
        cannot take is solved by :meth:`solve` and the path goes on from it.

        Args:
            times: the poses' times [s], which an error names.

        Raises:
            ClosureError: a pose is out of reach from the last one's assembly (naming its time when ``times`` is
                given); its ``index`` attribute is the pose's index in X.
        """
        X = np.asarray(X, dtype=float).reshape(-1, len(self.rows))
        K, m = len(X), self.mech.constraint_rows + len(self.rows)
        path = TaskPath(np.zeros((K, self.mech.model.nq)), np.zeros(K), np.zeros(K, dtype=int), np.zeros((K, m, self.mech.model.nv)))
        q, k = np.asarray(q_start, dtype=float), 0
        while k < K:
            if self._compiled is not None:
                Q, norm, steps, A, _, count = self._compiled.solve_many(X[k:], self._held_values, np.repeat(q[None], K - k, axis=0),
                                                                        tol, max_iter, MAX_TASK_STEP, STALL, chain=True)  # fmt: skip
                done = slice(k, k + count)
                path.q[done], path.residual[done], path.iterations[done] = Q[:count], norm[:count], steps[:count]
                path.jacobian[done] = self._task_jacobian(A[:count])
                if count:
                    q, k = Q[count - 1], k + count
                if k == K:
                    break
            try:  # the pose the kernel stopped at (or every pose, on the numpy route): solved here, or refused
                pose = self.solve(X[k], q, tol=tol, max_iter=max_iter)
            except ClosureError as error:
                if times is not None:
                    error = ClosureError(f"at t = {times[k]:.6g} s: {error}", residual=error.residual, tolerance=error.tolerance)
                error.index = k
                raise error from None
            path.q[k], path.residual[k], path.iterations[k], path.jacobian[k] = pose.q, pose.residual, pose.iterations, pose.jacobian
            q, k = pose.q, k + 1
        return path

    def solve_many(self, X, Q_guess, *, tol: float = TASK_TOLERANCE, max_iter: int = 40) -> list[TaskPose | None]:
        """:meth:`solve` at K poses, each from its own guess: None where a pose is out of reach from its guess.

        The same iteration, pose by pose, as K calls of :meth:`solve`; only the
        linear algebra is stacked over the poses still iterating (one SVD
        call per step for all of them), which is what a map's flood saves: on
        these small systems numpy's per-call overhead sets much of a step's cost.

        Args:
            X: the poses, shape (K, nx) [m, rad].
            Q_guess: the guesses, shape (K, nq).
        """
        X = np.asarray(X, dtype=float).reshape(-1, len(self.rows))
        Q, norm, iterations, A = self._gauss_newton(X, np.asarray(Q_guess, dtype=float).reshape(len(X), -1), tol, max_iter)
        return [TaskPose(Q[i], float(norm[i]), int(iterations[i]), self._task_jacobian(A[i])) if norm[i] <= tol else None
                for i in range(len(X))]  # fmt: skip

    def _gauss_newton(self, X: np.ndarray, Q_guess: np.ndarray, tol: float, max_iter: int) -> tuple[np.ndarray, ...]:
        """The damped Gauss-Newton of :meth:`solve` at K poses, by the compiled kernel where it takes them."""
        if self._compiled is None:
            return self._gauss_newton_numpy(X, Q_guess, tol, max_iter)
        Q, norm, iterations, A, status, _ = self._compiled.solve_many(X, self._held_values, Q_guess, tol, max_iter, MAX_TASK_STEP, STALL)
        if (failed := np.flatnonzero(status != _compiled_ik.DONE)).size:
            Q[failed], norm[failed], iterations[failed], A[failed] = self._gauss_newton_numpy(X[failed], Q_guess[failed], tol, max_iter)
        return Q, norm, iterations, A

    def _gauss_newton_numpy(self, X: np.ndarray, Q_guess: np.ndarray, tol: float, max_iter: int) -> tuple[np.ndarray, ...]:
        """The damped Gauss-Newton of :meth:`solve` at K poses: (q (K, nq), residual norms (K,), steps (K,), [J; T; T_h] (K, ., nv)).

        Both steps come from the SVD A = U S V^T of [J; T] at the current q,
        computed once per accepted step (stacked over the poses whose q moved)
        and kept through the rejections that follow: the Gauss-Newton step is
        lstsq's, -V S^+ U^T e (lstsq's cut-off, eps max(r, c) s_max), and
        Levenberg-Marquardt's, the least-squares solution of [A; mu I] dq = [-e; 0],
        is -V diag(s / (s^2 + mu^2)) U^T e.
        """
        model = self.mech.model
        n = len(X)
        Q = np.array(Q_guess, dtype=float)
        E, A = zip(*(self._system(x, q) for x, q in zip(X, Q)))
        E, A = np.array(E), np.array(A)
        norm = np.array([float(np.linalg.norm(e)) for e in E])
        lam, iterations, stopped = np.zeros(n), np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
        U, S, Vt = np.empty((n, A.shape[1], min(A.shape[1:]))), np.empty((n, min(A.shape[1:]))), np.empty((n, min(A.shape[1:]), A.shape[2]))
        moved = np.ones(n, dtype=bool)  # A changed since its SVD
        cutoff = np.finfo(float).eps * max(A.shape[1:])
        while True:
            active = np.flatnonzero(~stopped & (norm > tol) & (iterations < max_iter))
            if not len(active):
                return Q, norm, iterations, A
            iterations[active] += 1
            fresh = active[moved[active]]
            if len(fresh):
                U[fresh], S[fresh], Vt[fresh] = np.linalg.svd(A[fresh], full_matrices=False)
                moved[fresh] = False
            s = S[active]
            weight = np.divide(1.0, s, out=np.zeros_like(s), where=s > cutoff * s[:, :1])  # the Gauss-Newton step, minimum-norm
            damped = lam[active] > 1e-10
            if damped.any():  # after a rejected step: Levenberg-Marquardt's
                d, sd = active[damped], s[damped]
                mu2 = lam[d] * np.maximum(np.abs(A[d]).max(axis=(1, 2)), 1e-12) ** 2
                weight[damped] = sd / (sd * sd + mu2[:, None])
            projected = np.matmul(-E[active][:, None, :], U[active])[:, 0]
            steps = np.matmul((weight * projected)[:, None, :], Vt[active])[:, 0]
            shrink = np.minimum(1.0, MAX_TASK_STEP / np.maximum(np.abs(steps).max(axis=1), 1e-300))
            steps *= shrink[:, None]
            for step, i, capped in zip(steps, active, shrink < 1.0):
                trial = pin.integrate(model, Q[i], step)
                trial_residual, trial_A = self._system(X[i], trial)
                trial_norm = float(np.linalg.norm(trial_residual))
                if trial_norm < norm[i]:
                    # an accepted uncapped step that lowers the residual by less than STALL: a
                    # least-squares minimum off the closures, the pose is out of reach
                    stopped[i] = not capped and trial_norm > (1.0 - STALL) * norm[i]
                    Q[i], E[i], A[i], norm[i], moved[i] = trial, trial_residual, trial_A, trial_norm, True
                    lam[i] = lam[i] * 0.1 if lam[i] > 1e-9 else 0.0
                else:
                    lam[i] = max(lam[i] * 100.0, 1e-8)
                    stopped[i] = lam[i] > 1e4

    def indices(self, q: np.ndarray, *, gains: bool = True, jacobian: np.ndarray | None = None) -> PoseIndices:
        """The singularity indices at an assembled q (module docstring).

        Args:
            q: an assembled configuration, shape (nq,).
            gains: compute |H| and |G|, which only name the kind of a singular pose (NaN without).
            jacobian: [J; T] at q when known (:attr:`TaskPose.jacobian`), else computed.
        """
        if jacobian is None:
            _, J, T = self.jacobians(q)
        else:
            J, T = jacobian[: self.mech.constraint_rows], jacobian[self.mech.constraint_rows :]
        T = T * self.scale[:, None]
        inverse_gain = direct_gain = np.nan
        if gains:
            A = np.vstack([J, T])
            rhs = np.vstack([np.zeros((len(J), len(T))), np.eye(len(T))])
            H = np.linalg.lstsq(A, rhs, rcond=None)[0]
            inverse_gain = float(np.linalg.norm(H, 2)) if np.abs(A @ H - rhs).max() <= 1e-8 else np.inf
        try:
            G = velocity_basis(self.mech, J) / self.actuator_scale
        except SingularConfigurationError:  # the closures lock the actuators: a direct singularity
            return PoseIndices(0.0, 0, inverse_gain, np.inf)
        conditioning, orientation = _conditioning(T @ G)
        if gains:
            direct_gain = float(np.linalg.norm(G, 2))
        return PoseIndices(float(conditioning), int(orientation), inverse_gain, direct_gain)

    def indices_many(self, jacobians: np.ndarray, G: np.ndarray | None = None, *, gains: bool = False) -> list[PoseIndices]:
        """``indices(q, gains=gains)`` at K assembled poses from their [J; T] (:attr:`TaskPose.jacobian`), stacked.

        One velocity basis and one SVD for all K (and with ``gains``, one
        pseudo-inverse for their task bases H); where the poses' closure
        ranks differ or one locks the actuators, pose by pose instead.

        Args:
            jacobians: shape (K, m + nx, nv).
            G: the velocity bases at the poses (``actuation_bases`` of their J), shape (K, nv, na), when known.
            gains: compute |H| and |G| too (only a singular pose needs them, to name its kind).
        """
        m = self.mech.constraint_rows
        if not len(jacobians):
            return []
        try:
            G = (velocity_basis(self.mech, jacobians[:, :m]) if G is None else G) / self.actuator_scale
        except SingularConfigurationError:
            return [self.indices(None, gains=gains, jacobian=a) for a in jacobians]
        T = jacobians[:, m:] * self.scale[:, None]
        conditioning, orientation = _conditioning(T @ G)
        inverse_gain = direct_gain = np.full(len(jacobians), np.nan)
        if gains:  # as indices(): H = lstsq([J; T], [0; I]), its 2-norm, inf where it misses
            A = np.concatenate([jacobians[:, :m], T], axis=1)
            rhs = np.vstack([np.zeros((m, T.shape[1])), np.eye(T.shape[1])])
            H = np.linalg.pinv(A, rtol=np.finfo(float).eps * max(A.shape[1:])) @ rhs
            inverse_gain = np.where(np.abs(A @ H - rhs).max(axis=(1, 2)) <= 1e-8, np.linalg.norm(H, 2, axis=(1, 2)), np.inf)
            direct_gain = np.linalg.norm(G, 2, axis=(1, 2))
        return [PoseIndices(float(c), int(o), float(i), float(d)) for c, o, i, d in zip(conditioning, orientation, inverse_gain, direct_gain)]

    def check_controlled(self, q: np.ndarray) -> None:
        """ParameterError when the actuators do not control every task coordinate at an assembled q.

        The task Jacobian of the actuators, T G, must have full row rank: a
        coordinate it cannot move (the five-bar's y, the delta's rotations) is
        not the mechanism's to control.
        """
        if len(self.task.coordinates) > len(self.mech.actuated):
            raise ParameterError(f"frame '{self.task.frame}': a task of {len(self.task.coordinates)} coordinates "
                                 f"({', '.join(self.task.coordinates)}) needs as many actuators; the mechanism has "
                                 f"{len(self.mech.actuated)} ({', '.join(self.mech.actuated)})")  # fmt: skip
        _, J, T = self.jacobians(q)
        TG = T @ velocity_basis(self.mech, J)
        size = np.linalg.norm(TG, axis=1)
        dead = [name for name, n in zip(self.task.coordinates, size) if n <= 1e-9 * max(float(size.max()), 1e-300)]
        if dead or np.linalg.matrix_rank(TG, tol=1e-9 * max(float(size.max()), 1e-300)) < len(size):
            raise ParameterError(
                f"the actuators ({', '.join(self.mech.actuated)}) do not control "
                + (f"coordinate(s) {', '.join(dead)}" if dead else f"the coordinates {', '.join(self.task.coordinates)} independently")
                + f" of frame '{self.task.frame}' at the reference pose (the task Jacobian T G has rank "
                f"{np.linalg.matrix_rank(TG)} < {len(size)}); name only coordinates the mechanism moves"
            )

    def check_held(self, q: np.ndarray) -> None:
        """ParameterError when the actuators move a held coordinate at an assembled q (its row of T G does not vanish)."""
        if not self.task.held:
            return
        _, J, T = self.jacobians(q)
        G = velocity_basis(self.mech, J)
        _, T_held = self._pose_and_jacobian(self.task.held_rows)
        scale = float(np.linalg.norm(T @ G, axis=1).max())
        moved = np.linalg.norm(T_held @ G, axis=1)
        if loose := [f"{name} ({m:.3g})" for name, m in zip(self.task.held, moved) if m > 1e-9 * scale]:
            raise ParameterError(
                f"the actuators move the held coordinate(s) {', '.join(loose)} of frame '{self.task.frame}' at the "
                f"reference pose (|row of T G| in brackets, against {scale:.3g} for the task's); hold only "
                "coordinates the mechanism keeps, such as a delta platform's rotations"
            )

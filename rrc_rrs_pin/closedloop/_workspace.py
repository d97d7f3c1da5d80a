"""Workspace and singularity maps of any mechanism over a grid of task poses, and the margin along a motion.

Each grid pose is reached by inverse kinematics by assembly (see _task),
warm-started from a grid neighbour already solved: the grid is flooded from
the home pose, so that the mechanism moves in small steps and stays on one
assembly branch. A working mode is a guess of some passive joints
(a template's [modes]); a revolute of the mode keeps the sign of sin(angle)
of its guess on the branch (it changes only where the joint passes 0 or pi:
stretched or folded, an inverse singularity). A pose whose solution leaves
the branch is solved again from the home configuration; if it still leaves,
the pose is out of reach in this mode.

Each pose is classed (:data:`CLASSES`): unreachable; regular (conditioning
index kappa >= the tolerance); or singular, inverse or direct by the kind
the indices name (see _task).
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Callable, Mapping

import numpy as np

from ._closures import actuation_bases
from ._errors import ClosureError, ParameterError, SingularConfigurationError
from ._mechanism import Mechanism
from ._task import PoseIndices, Task, TaskKinematics, TaskPose

CLASSES = ("regular", "unreachable", "inverse-singular", "direct-singular")
"""Pose classes by code."""

REGULAR, UNREACHABLE, INVERSE_SINGULAR, DIRECT_SINGULAR = range(4)

SEED_POSES = 3
"""The flood tries the SEED_POSES ** nx grid poses nearest the home pose (its 3 x 3 neighbourhood for two
coordinates), nearest first, as its seed until one is reached from home; then the map is empty."""

CROSSING_TIME_TOLERANCE = 1e-9
"""How closely a singularity crossed between two samples is located [s]."""


def grid_axes(bounds: np.ndarray, points) -> list[np.ndarray]:
    """The grid's values along each task coordinate: bounds (nx, 2), points (nx,)."""
    return [np.linspace(lo, hi, int(n)) for (lo, hi), n in zip(np.asarray(bounds, dtype=float), points)]


def grid_poses(axes: list[np.ndarray]) -> np.ndarray:
    """Every grid pose, shape (prod n, nx), the first coordinate slowest (C order)."""
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([m.ravel() for m in mesh])


@dataclasses.dataclass(frozen=True)
class Branch:
    """A working mode: a guess of some joints, and the branch test its passive ones imply.

    Attributes:
        name: the mode's name.
        guess: {joint name: value} [rad or m].
    """

    name: str
    guess: Mapping[str, float]

    def bind(self, mech: Mechanism) -> tuple[np.ndarray, np.ndarray]:
        """(configuration indices, guess values) of the mode's joints; ParameterError on an unknown joint."""
        idx = np.array([mech.joint_index_q(name) for name in self.guess], dtype=int)
        return idx, np.array(list(self.guess.values()), dtype=float)

    def passive(self, mech: Mechanism) -> tuple[np.ndarray, np.ndarray]:
        """(configuration indices, guess values) of the mode's passive joints: the ones the branch test reads."""
        idx, value = self.bind(mech)
        keep = ~np.isin(idx, mech.actuated_q)
        return idx[keep], value[keep]


class TaskMapper:
    """Inverse kinematics and indices over many poses of one mechanism, task and mode.

    Args:
        mech: the mechanism.
        task: the end frame and its coordinates.
        home: a configuration on the wanted branch (e.g. assembled at the task's centre), shape (nq,).
        branch: the working mode, or None (no branch test).
    """

    def __init__(self, mech: Mechanism, task: Task, home: np.ndarray, branch: Branch | None = None):
        self.kin = TaskKinematics(mech, task)
        self.mech, self.task, self.home = mech, task, np.asarray(home, dtype=float)
        self.branch_idx, self.branch_sign = (np.zeros(0, int), np.zeros(0)) if branch is None else branch.passive(mech)
        self.branch_sign = np.sign(np.sin(self.branch_sign))
        self.reference = self.kin.indices(self.home)

    def on_branch(self, q: np.ndarray) -> bool:
        """True when every mode joint keeps the sign of sin(guess)."""
        return bool(self.on_branch_many(np.asarray(q)[None])[0])

    def on_branch_many(self, Q: np.ndarray) -> np.ndarray:
        """:meth:`on_branch` of each configuration of Q (K, nq), shape (K,)."""
        return np.all(np.sign(np.sin(Q[:, self.branch_idx])) == self.branch_sign, axis=1)

    def solve(self, x: np.ndarray, warm: np.ndarray | None, *, retry_home: bool = True) -> np.ndarray | None:
        """q with the end frame at x on the branch, from ``warm`` (then from home); None when out of reach."""
        pose = self.solve_pose(x, warm, retry_home=retry_home)
        return None if pose is None else pose.q

    def solve_pose(self, x: np.ndarray, warm: np.ndarray | None, *, retry_home: bool = True) -> TaskPose | None:
        """The assembly with the end frame at x on the branch (with [J; T] at it), or None when out of reach."""
        starts = (self.home,) if warm is None else (warm, self.home) if retry_home else (warm,)
        for start in starts:
            try:
                pose = self.kin.solve(x, start)
            except ClosureError:
                continue
            if self.on_branch(pose.q):
                return pose
        return None

    def solve_many(self, X: np.ndarray, warm: np.ndarray) -> list[TaskPose | bool]:
        """:meth:`solve_pose` at K poses from their own warm starts (no retry from home), solved together.

        Returns:
            For each pose its assembly on the branch; else True when the solve converged off the branch (the
            pose is reachable, only not by this path), False when it did not converge.
        """
        return [p if p is not None and self.on_branch(p.q) else p is not None for p in self.kin.solve_many(X, warm)]


@dataclasses.dataclass(frozen=True)
class TaskMap:
    """The map of N task poses in one mode.

    Attributes:
        points: the poses, shape (N, nx) [m, rad].
        klass: class codes (:data:`CLASSES`), shape (N,).
        conditioning: kappa (see _task), the margin, shape (N,); NaN where unreachable.
        theta: the actuator positions, shape (N, na); NaN where unreachable.
        tolerance: the singular tolerance used [-].
        q: the assemblies, shape (N, nq); NaN where unreachable.
    """

    points: np.ndarray
    klass: np.ndarray
    conditioning: np.ndarray
    theta: np.ndarray
    tolerance: float
    q: np.ndarray

    @property
    def margin(self) -> np.ndarray:
        """The singularity margin at each pose: kappa, NaN where unreachable."""
        return self.conditioning

    @property
    def regular(self) -> np.ndarray:
        return self.klass == REGULAR

    def counts(self) -> dict[str, int]:
        return {name: int(np.sum(self.klass == code)) for code, name in enumerate(CLASSES)}


def classify_pose(indices: PoseIndices, tolerance: float, reference: PoseIndices) -> int:
    """The class code of a reachable pose; ``reference`` (the home pose's indices) names the kind."""
    if indices.conditioning >= tolerance:
        return REGULAR
    return INVERSE_SINGULAR if indices.kind(reference) == "inverse" else DIRECT_SINGULAR


def task_map(mapper: TaskMapper, axes: list[np.ndarray], tolerance: float, *, max_attempts: int = 2) -> TaskMap:
    """Map a grid of poses by flooding it from the home pose, each pose warm-started from a solved neighbour.

    The first pose solved is the grid pose nearest the home configuration's
    (or, while it is out of reach from home, the next nearest, among
    :data:`SEED_POSES` ** nx);
    each solved pose hands its configuration to its grid neighbours (one step
    along one axis), which are solved in turn. A pose that fails from one
    neighbour is tried again from another, until ``max_attempts`` solves have
    not converged; a solve that converges off the branch spends no attempt,
    as another neighbour's may stay on it (a leg passing near a singular pose
    turns a joint by ~pi between cells). So the map is the part of the grid
    that the mechanism reaches on its branch without leaving it (its
    connected workspace in this mode); the poses it cannot get to are
    unreachable.

    Args:
        mapper: the mechanism, task and mode.
        axes: the grid's values along each task coordinate (see :func:`grid_axes`).
        tolerance: a reachable pose with an index below it is singular [-].
        max_attempts: solves of one pose from different neighbours that do not converge before it is unreachable.

    Returns:
        The map, its poses in C order (:func:`grid_poses`).
    """
    if not np.isfinite(tolerance) or tolerance < 0:
        raise ParameterError(f"the singular tolerance must be >= 0, got {tolerance!r}")
    shape = tuple(len(a) for a in axes)
    points = grid_poses(axes)
    n, na = len(points), len(mapper.mech.actuated)
    klass = np.full(n, UNREACHABLE)
    conditioning = np.full(n, np.nan)
    theta = np.full((n, na), np.nan)
    assemblies = np.full((n, mapper.mech.model.nq), np.nan)
    attempts = np.zeros(n, dtype=int)
    # The flood's seed: the grid pose nearest the home pose, or while none is reached, the next nearest.
    distance = np.sum(((points - mapper.kin.coordinates(mapper.home)) / _spacing(axes)) ** 2, axis=1)
    seeds = iter(np.argsort(distance, kind="stable")[: SEED_POSES ** len(axes)].tolist())
    solved = np.zeros(n, dtype=bool)
    queue = [(next(seeds), mapper.home)]
    while queue:
        # The flood is a FIFO queue of (pose, warm start) entries, each skipped when its pose is solved or out of
        # attempts. Taken one generation (the entries the last one queued) at a time, the outcome of an entry
        # depends only on earlier entries for its own pose: so each round solves the next live entry of every
        # pose at once (solve_many), and the next generation is queued in the entries' order, as one by one.
        entries = collections.defaultdict(list)
        for e, (k, _) in enumerate(queue):
            entries[k].append(e)
        found: dict[int, TaskPose] = {}
        while batch := [(k, es.pop(0)) for k, es in entries.items() if es and not solved[k] and attempts[k] < max_attempts]:
            poses = mapper.solve_many(points[[k for k, _ in batch]], np.array([queue[e][1] for _, e in batch]))
            for (k, e), pose in zip(batch, poses):
                if isinstance(pose, TaskPose):
                    solved[k], found[e] = True, pose
                elif not pose:  # a solve that jumps off the branch spends no attempt: another neighbour may stay on it
                    attempts[k] += 1
        order = sorted(found)
        jacobians = np.array([found[e].jacobian for e in order])
        indices = mapper.kin.indices_many(jacobians)
        singular = [i for i, ind in enumerate(indices) if ind.conditioning < tolerance]
        if singular:  # only a singular pose needs the gains that name its kind
            for i, ind in zip(singular, mapper.kin.indices_many(jacobians[singular], gains=True)):
                indices[i] = ind
        following = []
        for e, ind in zip(order, indices):
            k, pose = queue[e][0], found[e]
            klass[k] = classify_pose(ind, tolerance, mapper.reference)
            conditioning[k] = ind.conditioning
            theta[k] = mapper.mech.actuator_angles(pose.q)
            assemblies[k] = pose.q
            cell = np.unravel_index(k, shape)
            for axis in range(len(shape)):
                for step in (-1, 1):
                    other = list(cell)
                    other[axis] += step
                    if 0 <= other[axis] < shape[axis]:
                        neighbour = int(np.ravel_multi_index(other, shape))
                        if not solved[neighbour] and attempts[neighbour] < max_attempts:
                            following.append((neighbour, pose.q))
        queue = following
        if not queue and not solved.any() and (seed := next(seeds, None)) is not None:
            queue = [(seed, mapper.home)]  # the seed was out of reach: a grid whose nearest pose misses the workspace
    return TaskMap(points, klass, conditioning, theta, tolerance, assemblies)


def _spacing(axes: list[np.ndarray]) -> np.ndarray:
    return np.array([(a[-1] - a[0]) / max(len(a) - 1, 1) or 1.0 for a in axes])


@dataclasses.dataclass(frozen=True)
class MotionMargin:
    """The singularity margin along a sampled task motion.

    Attributes:
        t: the sample times, shape (N,) [s].
        q: the assemblies, shape (N, nq).
        margin: kappa at each sample, shape (N,) [-].
        crossing: None, or {"kind": "inverse" | "direct", "time": t*, "between": [t_k, t_k+1]}
            for the first singularity crossed between two samples.
        jacobians: [J; T] at each assembly, shape (N, m + nx, nv) (``TaskPose.jacobian``).
        bases: (G, N) of ``actuation_bases`` at the assemblies, or None where the closure rank changes along them.
    """

    t: np.ndarray
    q: np.ndarray
    margin: np.ndarray
    crossing: dict | None
    jacobians: np.ndarray | None = None
    bases: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def least(self) -> float:
        """The least margin along the motion: 0 when a singularity is crossed, never a sampled positive value then."""
        return 0.0 if self.crossing is not None else float(np.min(self.margin))

    @property
    def least_time(self) -> float:
        return float(self.crossing["time"]) if self.crossing is not None else float(self.t[int(np.argmin(self.margin))])


def motion_margin(mapper: TaskMapper, path: Callable[[np.ndarray], np.ndarray], t: np.ndarray, q_start: np.ndarray) -> MotionMargin:
    """Assemble a task motion sample by sample (each from the previous), with its margin and any crossing.

    A singularity crossed between two samples shows as a flip of det(T G)'s
    sign (through zero at an inverse singularity, through a pole at a direct
    one) or as a mode joint leaving its branch; the flip is located by
    bisection on t to :data:`CROSSING_TIME_TOLERANCE` and named by the index
    that vanishes there.

    Args:
        mapper: the mechanism, task and mode.
        path: x(t), times (K,) -> poses (K, nx).
        t: the sample times, shape (N,) [s].
        q_start: a configuration near the first sample's assembly.

    Raises:
        ClosureError: a sample is out of reach (naming its time).
    """
    t = np.asarray(t, dtype=float)
    margin, orientation = np.empty(len(t)), np.empty(len(t), dtype=int)
    assembled = mapper.kin.solve_path(path(t), np.asarray(q_start, dtype=float), times=t)
    Q, jacobians = assembled.q, assembled.jacobian
    try:  # one stacked SVD for the margin's indices and for the motion's dynamics (MotionMargin.bases)
        bases = actuation_bases(mapper.mech, jacobians[:, : mapper.mech.constraint_rows])
    except SingularConfigurationError:  # the rank changes along the path: the indices go pose by pose
        bases = None
    for k, ind in enumerate(mapper.kin.indices_many(jacobians, None if bases is None else bases[0])):
        margin[k], orientation[k] = ind.margin, ind.orientation
    crossing = None
    branch = mapper.on_branch_many(Q)
    for k in range(len(t) - 1):
        if branch[k] != branch[k + 1]:
            crossing = {"kind": "inverse", "time": float(0.5 * (t[k] + t[k + 1])), "between": [float(t[k]), float(t[k + 1])]}
            break
        if orientation[k] * orientation[k + 1] < 0:
            crossing = _locate(mapper, path, t[k], t[k + 1], Q[k], orientation[k])
            break
    return MotionMargin(t, Q, margin, crossing, jacobians, bases)


def _locate(mapper: TaskMapper, path, low: float, high: float, q: np.ndarray, sign: int) -> dict:
    """Bisect [low, high] for the flip of det(T G)'s sign; name the index that is smaller at the flip."""
    start = (low, high)
    at_low = at_high = None
    while high - low > CROSSING_TIME_TOLERANCE:
        middle = 0.5 * (low + high)
        q_mid = mapper.kin.solve(path(np.array([middle]))[0], q).q
        ind = mapper.kin.indices(q_mid)
        if ind.orientation == sign:
            low, q, at_low = middle, q_mid, ind
        else:
            high, at_high = middle, ind
    nearest = min((i for i in (at_low, at_high) if i is not None), key=lambda i: i.conditioning, default=None)
    kind = nearest.kind(mapper.reference) if nearest is not None else "inverse"
    return {"kind": kind, "time": 0.5 * (low + high), "between": [float(start[0]), float(start[1])]}

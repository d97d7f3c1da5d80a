"""The compiled route of the reduced dynamics: ActuatedCoordinates and FeedForwardPD in one numba kernel.

``simulate_reduced`` and ``rollout`` on :class:`ActuatedCoordinates` spend
their time in about forty Python calls into Pinocchio and numpy per stage.
This module writes the same stage once more, compiled by numba, so that a
whole run (every step, every stage, the law) is one call:

1. assembly: the prediction q_last (+) [H_last dx + (tau^2 / 2) a0_last],
   tau = (x_dot_last . dx) / |x_dot_last|^2 (``ActuatedCoordinates._prediction``),
   then at most ``NEWTON_STEPS`` chord-Newton steps with the last point's
   J_p^+ (exactly ``ActuatedCoordinates._assemble``'s first stage); the
   steps evaluate the residual alone, the Jacobian only where they stop;
2. J_p's solves by coordinate partitioning (Wehage and Haug 1982): r rows
   and r columns of J_p, picked by complete pivoting at an SVD, whose r x r
   block A is LU-factorised at every point. A particular solution of
   J_p y = b is A^-1 b on the block's columns, J_p's null space is
   N = [-A^-1 B; I], and J_p^+ b (the Newton steps, as on the Python route)
   is that solution minus its N (N^T N)^-1 N^T part. The rank is proved at
   every point from the last SVD (Weyl's inequality, and the Schur
   complement for rows outside the block, :func:`_rank_certified`); where
   the proof fails or the block's pivots fall below ``PARTITION_REFRESH``,
   a one-sided Jacobi SVD decides the rank as the Python route does and
   picks a new partition. So the SVD runs at the first point and then every
   few dozen steps, and a rank change always meets it;
3. the velocity basis G = [I; -A^-1 J_a] (on the passive joints), and the
   zero-momentum basis H = G - N (N^T M N)^-1 N^T M G when J_p has a null
   space N, from one pass over the bodies that forms [G N]^T M [G N]: its
   Schur complement is H^T M H;
4. a0 = -J_p^+ Jdot v on the passive joints (H^T M N = 0 makes H^T rnea blind
   to a0's part along N; the minimum norm is for the next prediction);
5. H^T rnea(q, v, a0) body by body, with the centre-of-mass
   Newton-Euler form: each body's mass m, world inertia I_w = R I_c R^T,
   centre c, and the world Jacobians of c and of its rotation, so that
       H^T M H = sum m (J_c H)^T (J_c H) + (J_w H)^T I_w (J_w H)
       H^T rnea = sum (J_c H)^T m (c_ddot - g) + (J_w H)^T (I_w alpha + w x I_w w),
   with c_ddot, alpha the body's accelerations at a0 (plus the armature's share);
6. the law tau = c(t) - kp theta - kd theta_dot of ``FeedForwardPD``'s
   folded table, and x_ddot = (H^T M H)^-1 (tau - H^T rnea) by Cholesky.

The tree is data (:class:`Tree`, read from the Pinocchio model): per joint
its parent, placement, kind (revolute or prismatic about any axis, or
spherical), index in q and v, and inertia; per closure (3d or 6d) its two
frames. Everything is in world axes. The column of a dof d of joint j at a
point x of a body below j is (w_d x (x - p_j); w_d) for a rotation about
the world axis w_d through the joint origin p_j, and (u_d; 0) for a
translation along u_d. Its rate, which the point's acceleration at a = 0
needs, follows from w_d turning with body j: d w_d/dt = omega_j x w_d, so

    xddot(a = 0) = sum_d v_d [(omega_j x w_d) x (x - p_j) + w_d x (xdot - pdot_j)]   (rotations)
                 + sum_d v_d (omega_j x u_d)                                          (translations),

and the closure rows and drift are ``_closures``'s formulas on these.

The kernel compiles without numba's runtime (``NUMBA_OPTIONS``): it allocates
nothing (its work arrays come from :func:`new_scratch`, a weld's 3x3 algebra
runs on tuples) and returns statuses, not arrays, so no array is reference
counted; the counts' atomic increments at every call's entry, for every array
of the scratch groups a call takes, were half of a small mechanism's stage.
For the same reason of numba's calling convention (a tuple argument is passed
as every field of every array in it), the stage is inlined into the run
(``_INLINED``) and the remaining hot calls take only the arrays they read.

The kernel raises nothing and decides no error itself: any state it cannot take (the
chord Newton does not converge, J_p changes rank, a state is not finite,
H^T M H is not positive definite) ends the compiled run with a status, and
the caller reruns that run by the Python route, which recovers (the damped
assembly) or raises its own error. The two routes are the same maths;
tests/test_closedloop_compiled.py checks each kernel term against
Pinocchio's crba, rnea, frame Jacobians and closure drift, and the compiled
runs against the Python ones.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._closures import RANK_TOLERANCE, _log3_coefficients, closure_jacobian  # _log3_coefficients compiled here too: one Jlog3 series
from ._coordinates import NEWTON_STEPS, ActuatedCoordinates
from ._laws import FeedForwardPD

REVOLUTE, PRISMATIC, SPHERICAL = 0, 1, 2

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}

OK, NOT_ASSEMBLED, RANK_CHANGED, NOT_FINITE, NOT_POSITIVE = 0, 1, 2, 3, 4
"""A compiled run's status: done, or why it stopped (the Python route then reruns it)."""

JACOBI_SWEEPS = 40
"""Sweeps of the one-sided Jacobi SVD before it gives up (a warm start needs one or two) [-]."""

PARTITION_REFRESH = 1e-3
"""The block's LU pivot ratio min |u_ii| / max |u_ii| below which a point takes the SVD and a new partition: the
block has drifted from the well-conditioned choice of complete pivoting (not a rank test: that is
:func:`_rank_certified`'s) [-]."""


class Joints(NamedTuple):
    """The tree's joints as arrays; joint 0 is the world."""

    parent: np.ndarray  # (nj,) int
    kind: np.ndarray  # (nj,) int: REVOLUTE, PRISMATIC, SPHERICAL
    axis: np.ndarray  # (nj, 3): the joint's axis in its placement frame
    place_R: np.ndarray  # (nj, 3, 3): the joint's placement in its parent
    place_p: np.ndarray  # (nj, 3)
    idx_q: np.ndarray  # (nj,) int
    idx_v: np.ndarray  # (nj,) int
    nv: np.ndarray  # (nj,) int


class Dofs(NamedTuple):
    """What the per-body loops need of each velocity dof."""

    chain: np.ndarray  # (nj, depth) int: the dofs that move joint j's body, -1 padded
    kind: np.ndarray  # (nv,) int: the kind of the dof's joint
    joint: np.ndarray  # (nv,) int: the dof's joint


class Bodies(NamedTuple):
    """The inertia of each joint's body, in the joint frame."""

    mass: np.ndarray  # (nj,)
    com: np.ndarray  # (nj, 3): the centre of mass
    inertia: np.ndarray  # (nj, 3, 3): the rotational inertia about it
    massive: np.ndarray  # (nj,) int: 1 when the body has mass or inertia
    armature: np.ndarray  # (nv,)
    gravity: np.ndarray  # (3,)


class Closures(NamedTuple):
    """Each closure's rows (3 or 6) and its two frames on their joints."""

    rows: np.ndarray  # (nc,) int
    joint: np.ndarray  # (nc, 2) int
    R: np.ndarray  # (nc, 2, 3, 3)
    p: np.ndarray  # (nc, 2, 3)


class Actuation(NamedTuple):
    q: np.ndarray  # (na,) int: the actuated joints' indices in q
    v: np.ndarray  # (na,) int: ... in v
    passive: np.ndarray  # (np,) int: the passive indices in v


class Tree(NamedTuple):
    """A kinematic tree and its closures as arrays (module docstring), in small groups: numba copies and
    reference-counts every array of a tuple it passes, so each function takes only the groups it reads."""

    joints: Joints
    dofs: Dofs
    bodies: Bodies
    closures: Closures
    actuation: Actuation


def unsupported_reason(mech) -> str | None:
    """Why ``mech`` has no compiled route (None when it has one)."""
    if mech.base_joint is not None:
        return f"'{mech.base_joint}' is a floating base"
    if not len(mech.passive_v) or not mech.closures:
        return "it has no closure or no passive joint"
    for closure in mech.closures:
        if closure.partial:
            return f"closure '{closure.name}' is a partial ({closure.kind}) closure"
    model = mech.model
    for j in range(1, model.njoints):
        if _joint_kind(model.joints[j]) is None:
            return f"joint '{model.names[j]}' is a {model.joints[j].shortname()}"
    return None


def _joint_kind(joint) -> tuple[int, tuple[float, float, float]] | None:
    name = joint.shortname()
    if name == "JointModelSpherical":
        return SPHERICAL, (0.0, 0.0, 0.0)
    for prefix, kind in (("JointModelR", REVOLUTE), ("JointModelP", PRISMATIC)):
        if name in (prefix + "X", prefix + "Y", prefix + "Z"):
            return kind, _AXES[name[-1]]
    if name == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=float)
        return REVOLUTE, tuple(axis / np.linalg.norm(axis))
    if name == "JointModelPrismaticUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=float)
        return PRISMATIC, tuple(axis / np.linalg.norm(axis))
    return None


def tree_of(mech) -> Tree:
    """The mechanism as arrays; call only when :func:`unsupported_reason` is None."""
    model = mech.model
    nj = model.njoints
    kind, axis = np.zeros(nj, np.int64), np.zeros((nj, 3))
    place_R, place_p = np.tile(np.eye(3), (nj, 1, 1)), np.zeros((nj, 3))
    idx_q, idx_v, nv_j = np.zeros(nj, np.int64), np.zeros(nj, np.int64), np.zeros(nj, np.int64)
    mass, com, inertia = np.zeros(nj), np.zeros((nj, 3)), np.zeros((nj, 3, 3))
    dof_joint, dof_kind = np.zeros(model.nv, np.int64), np.zeros(model.nv, np.int64)
    chains = [[] for _ in range(nj)]
    for j in range(1, nj):
        joint = model.joints[j]
        kind[j], axis[j] = _joint_kind(joint)
        placement = model.jointPlacements[j]
        place_R[j], place_p[j] = placement.rotation, placement.translation
        idx_q[j], idx_v[j], nv_j[j] = joint.idx_q, joint.idx_v, joint.nv
        body = model.inertias[j]
        mass[j], com[j], inertia[j] = body.mass, body.lever, body.inertia
        dof_joint[joint.idx_v : joint.idx_v + joint.nv] = j
        dof_kind[joint.idx_v : joint.idx_v + joint.nv] = kind[j]
        chains[j] = chains[model.parents[j]] + list(range(joint.idx_v, joint.idx_v + joint.nv))
    chain = np.full((nj, max(1, max(len(c) for c in chains))), -1, np.int64)
    for j, dofs in enumerate(chains):
        chain[j, : len(dofs)] = dofs
    massive = ((mass != 0.0) | np.any(inertia != 0.0, axis=(1, 2))).astype(np.int64)
    massive[0] = 0
    nc = len(mech.closures)
    rows, closure_joint = np.zeros(nc, np.int64), np.zeros((nc, 2), np.int64)
    closure_R, closure_p = np.zeros((nc, 2, 3, 3)), np.zeros((nc, 2, 3))
    for c, (closure, cm) in enumerate(zip(mech.closures, mech.constraint_models)):
        rows[c] = closure.rows
        for side, (jid, placement) in enumerate(((cm.joint1_id, cm.joint1_placement), (cm.joint2_id, cm.joint2_placement))):
            closure_joint[c, side] = jid
            closure_R[c, side], closure_p[c, side] = placement.rotation, placement.translation
    return Tree(
        Joints(np.asarray(model.parents, np.int64), kind, axis, place_R, place_p, idx_q, idx_v, nv_j),
        Dofs(chain, dof_kind, dof_joint),
        Bodies(mass, com, inertia, massive, np.asarray(model.armature, float).copy(), np.asarray(model.gravity.linear, float).copy()),
        Closures(rows, closure_joint, closure_R, closure_p),
        Actuation(np.asarray(mech.actuated_q, np.int64), np.asarray(mech.actuated_v, np.int64), np.asarray(mech.passive_v, np.int64)),
    )


# --------------------------------------------------------------------------- small linear algebra


def _copy(src, dst):
    """dst <- src, vectors of one length (a slice assignment between arrays needs numba's runtime)."""
    for i in range(len(src)):
        dst[i] = src[i]


def _copy2(src, dst):
    """dst <- src, matrices of one shape."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


def _dot(a, b):
    s = 0.0
    for i in range(len(a)):
        s += a[i] * b[i]
    return s


# 3x3 matrices as tuples of three row tuples: the weld's algebra allocates nothing (the kernel runs without
# numba's reference counting, which forbids allocation).


def _mat3_of(A):
    """A (3, 3) array as a tuple matrix."""
    return (A[0, 0], A[0, 1], A[0, 2]), (A[1, 0], A[1, 1], A[1, 2]), (A[2, 0], A[2, 1], A[2, 2])


def _mat3_T(A):
    return (A[0][0], A[1][0], A[2][0]), (A[0][1], A[1][1], A[2][1]), (A[0][2], A[1][2], A[2][2])


def _row_times3(a, B):
    """The row a times the tuple matrix B."""
    return (a[0] * B[0][0] + a[1] * B[1][0] + a[2] * B[2][0],
            a[0] * B[0][1] + a[1] * B[1][1] + a[2] * B[2][1],
            a[0] * B[0][2] + a[1] * B[1][2] + a[2] * B[2][2])  # fmt: skip


def _mat3_mul(A, B):
    return _row_times3(A[0], B), _row_times3(A[1], B), _row_times3(A[2], B)


def _mat3_vec(A, v):
    return _dot(A[0], v), _dot(A[1], v), _dot(A[2], v)


def _mat3_axpy(k, A, B):
    """k A + B."""
    return _axpy3(k, A[0], B[0]), _axpy3(k, A[1], B[1]), _axpy3(k, A[2], B[2])


def _skew3(w):
    return (0.0, -w[2], w[1]), (w[2], 0.0, -w[0]), (-w[1], w[0], 0.0)


def _jlog3(S, beta):
    """Jlog3 = I + S / 2 + beta S S for S = [r]x (``_closures``'s series coefficient beta)."""
    identity = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    return _mat3_axpy(beta, _mat3_mul(S, S), _mat3_axpy(0.5, S, identity))


def _log3(E):
    """(log3 of a rotation as a tuple, False when it is too near a half turn for this formula: the caller gives
    up); E a (3, 3) array or tuple matrix."""
    r = 0.5 * (E[2][1] - E[1][2]), 0.5 * (E[0][2] - E[2][0]), 0.5 * (E[1][0] - E[0][1])
    s = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    c = 0.5 * (E[0][0] + E[1][1] + E[2][2] - 1.0)
    if c < -0.99:
        return r, False
    theta = math.atan2(s, c)
    scale = 1.0 + theta * theta / 6.0 if s < 1e-8 else theta / s
    return (r[0] * scale, r[1] * scale, r[2] * scale), True


def _cholesky_into(A, offset, n, L):
    """L[:n, :n] <- the Cholesky factor of A's n x n block at (offset, offset) (its lower triangle); False when
    the block is not positive definite."""
    for i in range(n):
        for j in range(i + 1):
            s = A[offset + i, offset + j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


def _cholesky_substitute(L, n, X, j):
    """Column j of X <- (L L^T)^-1 times it, for the factor L[:n, :n] of :func:`_cholesky_into`."""
    for i in range(n):
        s = X[i, j]
        for k in range(i):
            s -= L[i, k] * X[k, j]
        X[i, j] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = X[i, j]
        for k in range(i + 1, n):
            s -= L[k, i] * X[k, j]
        X[i, j] = s / L[i, i]


def _jacobi_svd(A, V, B, s, U, Vs):
    """One-sided Jacobi SVD of A (m, n), warm-started by the orthogonal V (n, n), which it turns in place.

    Writes B = A V (work), the singular values s in descending order, and U
    (m, n), Vs (n, n) in the same order (U's columns for zero singular
    values are zero). Returns whether the sweeps converged.
    """
    m, n = A.shape
    for i in range(m):
        for k in range(n):
            acc = 0.0
            for l in range(n):
                acc += A[i, l] * V[l, k]
            B[i, k] = acc
    total = 0.0
    for i in range(m):
        for k in range(n):
            total += A[i, k] * A[i, k]
    floor = 1e-30 * max(total, 1e-300)  # a column this small is zero to rounding: turning it changes nothing
    converged = False
    for _ in range(JACOBI_SWEEPS):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha, beta, gamma = 0.0, 0.0, 0.0
                for i in range(m):
                    alpha += B[i, p] * B[i, p]
                    beta += B[i, q] * B[i, q]
                    gamma += B[i, p] * B[i, q]
                if alpha < floor or beta < floor or abs(gamma) <= 1e-15 * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                sn = c * t
                for i in range(m):
                    bp, bq = B[i, p], B[i, q]
                    B[i, p], B[i, q] = c * bp - sn * bq, sn * bp + c * bq
                for i in range(n):
                    vp, vq = V[i, p], V[i, q]
                    V[i, p], V[i, q] = c * vp - sn * vq, sn * vp + c * vq
        if not rotated:
            converged = True
            break
    for k in range(n):
        acc = 0.0
        for i in range(m):
            acc += B[i, k] * B[i, k]
        s[k] = math.sqrt(acc)
    for k in range(n):  # descending order by selection, V's and B's columns alongside (V stays a warm start)
        o = k
        for l in range(k + 1, n):
            if s[l] > s[o]:
                o = l
        if o != k:
            s[k], s[o] = s[o], s[k]
            for i in range(n):
                V[i, k], V[i, o] = V[i, o], V[i, k]
            for i in range(m):
                B[i, k], B[i, o] = B[i, o], B[i, k]
        for i in range(n):
            Vs[i, k] = V[i, k]
        for i in range(m):
            U[i, k] = B[i, k] / s[k] if s[k] > 0.0 else 0.0
    return converged


# --------------------------------------------------------------------------- the tree


def _row3i(A, i):
    """Row i of an (N, 3) array as a tuple (kept in registers, where a view would not be)."""
    return A[i, 0], A[i, 1], A[i, 2]


def _set3(A, i, a):
    """Row i of an (N, 3) array <- the tuple a."""
    A[i, 0], A[i, 1], A[i, 2] = a[0], a[1], a[2]


def _rotate3i(R, j, a):
    """R[j] a for an (N, 3, 3) array R."""
    return (R[j, 0, 0] * a[0] + R[j, 0, 1] * a[1] + R[j, 0, 2] * a[2],
            R[j, 1, 0] * a[0] + R[j, 1, 1] * a[1] + R[j, 1, 2] * a[2],
            R[j, 2, 0] * a[0] + R[j, 2, 1] * a[1] + R[j, 2, 2] * a[2])  # fmt: skip


def _cross3(a, b):
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


def _add3(a, b):
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


def _sub3(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


def _axpy3(k, a, b):
    """k a + b."""
    return k * a[0] + b[0], k * a[1] + b[1], k * a[2] + b[2]


def _rotate3(R, a):
    """R a for a 3x3 array R."""
    return (R[0, 0] * a[0] + R[0, 1] * a[1] + R[0, 2] * a[2],
            R[1, 0] * a[0] + R[1, 1] * a[1] + R[1, 2] * a[2],
            R[2, 0] * a[0] + R[2, 1] * a[1] + R[2, 2] * a[2])  # fmt: skip


def _matmul3_into(A, B, out, k):
    """out[k] <- A B (3x3 each; out is (N, 3, 3))."""
    for i in range(3):
        for j in range(3):
            out[k, i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


def _positions(joints, q, kin):
    """World rotation R[j] and origin P[j] of every joint, and the world axis AX[d] of every dof."""
    _positions_of(joints, q, kin.R, kin.P, kin.AX, kin.tmp, kin.rot)


def _positions_of(joints, q, R, P, AX, tmp, rot):
    """:func:`_positions` on the kinematics' arrays it writes."""
    parent, kinds, axes, place_R, place_p = joints.parent, joints.kind, joints.axis, joints.place_R, joints.place_p
    for j in range(1, len(parent)):
        par = parent[j]
        for a in range(3):
            for b in range(3):
                tmp[a, b] = R[par, a, 0] * place_R[j, 0, b] + R[par, a, 1] * place_R[j, 1, b] + R[par, a, 2] * place_R[j, 2, b]
        _set3(P, j, _add3(_row3i(P, par), _rotate3i(R, par, _row3i(place_p, j))))
        iq, iv, kind = joints.idx_q[j], joints.idx_v[j], kinds[j]
        if kind == SPHERICAL:
            x, y, z, w = q[iq], q[iq + 1], q[iq + 2], q[iq + 3]
            rot[0, 0], rot[0, 1], rot[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
            rot[1, 0], rot[1, 1], rot[1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
            rot[2, 0], rot[2, 1], rot[2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
            _matmul3_into(tmp, rot, R, j)
            for k in range(3):
                AX[iv + k, 0], AX[iv + k, 1], AX[iv + k, 2] = R[j, 0, k], R[j, 1, k], R[j, 2, k]
            continue
        u = _row3i(axes, j)
        _set3(AX, iv, _rotate3(tmp, u))
        if kind == PRISMATIC:
            for a in range(3):
                for b in range(3):
                    R[j, a, b] = tmp[a, b]
            _set3(P, j, _axpy3(q[iq], _row3i(AX, iv), _row3i(P, j)))
            continue
        c, s = math.cos(q[iq]), math.sin(q[iq])
        C = 1.0 - c
        rot[0, 0], rot[0, 1], rot[0, 2] = c + u[0] * u[0] * C, u[0] * u[1] * C - u[2] * s, u[0] * u[2] * C + u[1] * s
        rot[1, 0], rot[1, 1], rot[1, 2] = u[1] * u[0] * C + u[2] * s, c + u[1] * u[1] * C, u[1] * u[2] * C - u[0] * s
        rot[2, 0], rot[2, 1], rot[2, 2] = u[2] * u[0] * C - u[1] * s, u[2] * u[1] * C + u[0] * s, c + u[2] * u[2] * C
        _matmul3_into(tmp, rot, R, j)


def _velocities(joints, v, kin):
    """World angular velocity W[j] of every body and velocity PD[j] of its joint origin, and the sums BA[j],
    BK[j] over the dofs that move body j that give any of its points' acceleration at a = 0 in O(1)
    (:func:`_point_acceleration`): with rate_d = W[j_d] x u_d, the rate of dof d's world axis,
        BA = sum v_d rate_d,   BK = sum_rotations -v_d (rate_d x p_j + u_d x pdot_j) + sum_translations v_d rate_d.
    """
    P, AX, W, PD, BA, BK = kin.P, kin.AX, kin.W, kin.PD, kin.BA, kin.BK
    for j in range(1, len(joints.parent)):
        par = joints.parent[j]
        iv = joints.idx_v[j]
        w = _row3i(W, par)
        pd = _add3(_row3i(PD, par), _cross3(w, _sub3(_row3i(P, j), _row3i(P, par))))
        if joints.kind[j] == PRISMATIC:
            pd = _axpy3(v[iv], _row3i(AX, iv), pd)
        else:
            for k in range(joints.nv[j]):
                w = _axpy3(v[iv + k], _row3i(AX, iv + k), w)
        _set3(W, j, w)
        _set3(PD, j, pd)
        A, K, p = _row3i(BA, par), _row3i(BK, par), _row3i(P, j)
        for k in range(joints.nv[j]):
            u = _row3i(AX, iv + k)
            rate = _cross3(w, u)
            if joints.kind[j] == PRISMATIC:
                K = _axpy3(v[iv + k], rate, K)
            else:
                A = _axpy3(v[iv + k], rate, A)
                K = _axpy3(-v[iv + k], _add3(_cross3(rate, p), _cross3(u, pd)), K)
        _set3(BA, j, A)
        _set3(BK, j, K)


def _jacobian_sums(joints, kin, X, Om, La):
    """Om[j], La[j] (3, k) <- the running sums down the tree that give the world Jacobian of any point x on
    body j times X (nv, k) in O(1): a rotation dof d's column at x is u_d x (x - p_j), so J_lin X = Om x x - La
    with Om = sum u_d X_d and La = sum (u_d x p_j) X_d (a translation adds -u_d X_d to La), and J_ang X = Om."""
    _jacobian_sums_of(joints, kin.P, kin.AX, X, Om, La)


def _jacobian_sums_of(joints, P, AX, X, Om, La):
    """:func:`_jacobian_sums` on the kinematics' arrays it reads."""
    cols = X.shape[1]
    for j in range(1, len(joints.parent)):
        par, iv = joints.parent[j], joints.idx_v[j]
        Oj, Lj, Op, Lp = Om[j], La[j], Om[par], La[par]  # views: free without numba's runtime
        for a in range(3):
            for i in range(cols):
                Oj[a, i] = Op[a, i]
                Lj[a, i] = Lp[a, i]
        p = _row3i(P, j)
        prismatic = joints.kind[j] == PRISMATIC
        for k in range(joints.nv[j]):
            d = iv + k
            u = _row3i(AX, d)
            lever = (-u[0], -u[1], -u[2]) if prismatic else _cross3(u, p)
            for i in range(cols):
                h = X[d, i]
                if h != 0.0:
                    if not prismatic:
                        for a in range(3):
                            Oj[a, i] += u[a] * h
                    for a in range(3):
                        Lj[a, i] += lever[a] * h


def _point_acceleration(kin, body, x):
    """(linear, angular) acceleration of the point x (a tuple) on ``body`` from the sums of :func:`_velocities`:
    BA x x + W x xdot + BK, and BA."""
    w, A = _row3i(kin.W, body), _row3i(kin.BA, body)
    xdot = _add3(_row3i(kin.PD, body), _cross3(w, _sub3(x, _row3i(kin.P, body))))
    return _add3(_add3(_cross3(A, x), _cross3(w, xdot)), _row3i(kin.BK, body)), A


def _column(dof_kind, dof_joint, P, AX, d, x):
    """(linear, angular) world column of dof d at the point x (module docstring)."""
    u = _row3i(AX, d)
    if dof_kind[d] == PRISMATIC:
        return u, (0.0, 0.0, 0.0)
    return _cross3(u, _sub3(x, _row3i(P, dof_joint[d]))), u


def _point_jacobian(chain, dof_kind, dof_joint, P, AX, body, x, J):
    """J (6, nv) <- the world Jacobian of the point x (a tuple) on ``body`` (linear rows, then angular)."""
    J[:, :] = 0.0
    for slot in range(chain.shape[1]):
        d = chain[body, slot]
        if d < 0:
            break
        lin, ang = _column(dof_kind, dof_joint, P, AX, d, x)
        for i in range(3):
            J[i, d], J[3 + i, d] = lin[i], ang[i]


def _frame_points(closures, R, P, c):
    """The world origins (tuples) of closure c's two frames."""
    j1, j2 = closures.joint[c, 0], closures.joint[c, 1]
    p = closures.p
    x1 = _add3(_row3i(P, j1), _rotate3i(R, j1, (p[c, 0, 0], p[c, 0, 1], p[c, 0, 2])))
    x2 = _add3(_row3i(P, j2), _rotate3i(R, j2, (p[c, 1, 0], p[c, 1, 1], p[c, 1, 2])))
    return x1, x2


def _frame_error(closures, R, c):
    """E = R1 R2^T of closure c's two frames (a weld's rotation error), a tuple matrix."""
    j1, j2 = closures.joint[c, 0], closures.joint[c, 1]
    R1 = _mat3_mul(_mat3_of(R[j1]), _mat3_of(closures.R[c, 0]))
    R2 = _mat3_mul(_mat3_of(R[j2]), _mat3_of(closures.R[c, 1]))
    return _mat3_mul(R1, _mat3_T(R2))


def _closure_residual(closures, kin, r):
    """r (m,) <- the closures' residual alone (all that a chord step needs); False near a half turn."""
    return _closure_residual_of(closures, kin.R, kin.P, r)


def _closure_residual_of(closures, R, P, r):
    """:func:`_closure_residual` on the kinematics' arrays it reads."""
    row = 0
    for c in range(len(closures.rows)):
        x1, x2 = _frame_points(closures, R, P, c)
        for i in range(3):
            r[row + i] = x1[i] - x2[i]
        if closures.rows[c] == 6:  # a weld
            rlog, fine = _log3(_frame_error(closures, R, c))
            if not fine:
                return False
            r[row + 3], r[row + 4], r[row + 5] = rlog
        row += closures.rows[c]
    return True


def _closure_rows(dofs, closures, kin, work):
    """work.r (m,), work.J (m, nv) <- the closures' residual and its exact derivative (``_closures``); False near a half turn."""
    return _closure_rows_of(dofs, closures, kin.R, kin.P, kin.AX, work.r, work.J, work.J1, work.J2)


def _closure_rows_of(dofs, closures, R, P, AX, r, J, J1, J2):
    """:func:`_closure_rows` on the arrays it reads and writes."""
    chain, dof_kind, dof_joint = dofs.chain, dofs.kind, dofs.joint
    if not _closure_residual_of(closures, R, P, r):
        return False
    row = 0
    nv = J.shape[1]
    for c in range(len(closures.rows)):
        x1, x2 = _frame_points(closures, R, P, c)
        _point_jacobian(chain, dof_kind, dof_joint, P, AX, closures.joint[c, 0], x1, J1)
        _point_jacobian(chain, dof_kind, dof_joint, P, AX, closures.joint[c, 1], x2, J2)
        for i in range(3):
            for k in range(nv):
                J[row + i, k] = J1[i, k] - J2[i, k]
        if closures.rows[c] == 6:  # Jlog3 (E^T J1_ang - J2_ang)
            Et = _mat3_T(_frame_error(closures, R, c))
            rlog = (r[row + 3], r[row + 4], r[row + 5])
            Jlog = _jlog3(_skew3(rlog), _log3_coefficients(math.sqrt(_dot(rlog, rlog)))[0])
            for k in range(nv):
                u = _sub3(_mat3_vec(Et, (J1[3, k], J1[4, k], J1[5, k])), (J2[3, k], J2[4, k], J2[5, k]))
                J[row + 3, k], J[row + 4, k], J[row + 5, k] = _mat3_vec(Jlog, u)
        row += closures.rows[c]
    return True


def _closure_drift(closures, kin, out):
    """out (m,) <- Jdot v: the residual's second derivative at a = 0 (``_closures.closure_drift``)."""
    R, P, W = kin.R, kin.P, kin.W
    row = 0
    for c in range(len(closures.rows)):
        j1, j2 = closures.joint[c, 0], closures.joint[c, 1]
        x1, x2 = _frame_points(closures, R, P, c)
        lin1, ang1 = _point_acceleration(kin, j1, x1)
        lin2, ang2 = _point_acceleration(kin, j2, x2)
        out[row], out[row + 1], out[row + 2] = _sub3(lin1, lin2)
        if closures.rows[c] == 6:
            E = _frame_error(closures, R, c)
            Et = _mat3_T(E)
            rlog, _ = _log3(E)
            theta = math.sqrt(_dot(rlog, rlog))
            beta, beta_prime = _log3_coefficients(theta)
            S = _skew3(rlog)
            SS = _mat3_mul(S, S)
            Jlog = _jlog3(S, beta)
            Ew1 = _mat3_vec(Et, _row3i(W, j1))
            xi = _sub3(Ew1, _row3i(W, j2))
            xi_dot = _sub3(_sub3(_mat3_vec(Et, ang1), _cross3(xi, Ew1)), ang2)
            r_dot = _mat3_vec(Jlog, xi)
            S_dot = _skew3(r_dot)
            turn = _mat3_axpy(1.0, _mat3_mul(S_dot, S), _mat3_mul(S, S_dot))
            zero = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            Jlog_rate = _mat3_axpy(beta, turn, _mat3_axpy(beta_prime * _dot(rlog, r_dot), SS, _mat3_axpy(0.5, S_dot, zero)))
            out[row + 3], out[row + 4], out[row + 5] = _add3(_mat3_vec(Jlog, xi_dot), _mat3_vec(Jlog_rate, xi))
        row += closures.rows[c]


def _integrate_into(joints, q, dv, out):
    """out <- q (+) dv on the tree's configuration space (Pinocchio's integrate, joint by joint)."""
    for j in range(1, len(joints.parent)):
        iq, iv = joints.idx_q[j], joints.idx_v[j]
        if joints.kind[j] != SPHERICAL:
            out[iq] = q[iq] + dv[iv]
            continue
        wx, wy, wz = dv[iv], dv[iv + 1], dv[iv + 2]
        angle = math.sqrt(wx * wx + wy * wy + wz * wz)
        half = 0.5 * angle
        k = 0.5 - angle * angle / 48.0 if angle < 1e-6 else math.sin(half) / angle
        bx, by, bz, bw = k * wx, k * wy, k * wz, math.cos(half)
        ax, ay, az, aw = q[iq], q[iq + 1], q[iq + 2], q[iq + 3]
        x = aw * bx + ax * bw + ay * bz - az * by
        y = aw * by - ax * bz + ay * bw + az * bx
        z = aw * bz + ax * by - ay * bx + az * bw
        w = aw * bw - ax * bx - ay * by - az * bz
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        out[iq], out[iq + 1], out[iq + 2], out[iq + 3] = x / norm, y / norm, z / norm, w / norm


def _body_into(bodies, kin, body, bw):
    """bw.Iw[body] <- the body's world rotational inertia R I_c R^T and bw.c[body] <- its world centre of mass."""
    R, P, inertia, com = kin.R, kin.P, bodies.inertia, bodies.com
    tmp = bw.ia  # (3, >= 3) work: R I_c
    for a in range(3):
        for l in range(3):
            tmp[a, l] = R[body, a, 0] * inertia[body, 0, l] + R[body, a, 1] * inertia[body, 1, l] + R[body, a, 2] * inertia[body, 2, l]
    for a in range(3):
        for b in range(3):
            bw.Iw[body, a, b] = tmp[a, 0] * R[body, b, 0] + tmp[a, 1] * R[body, b, 1] + tmp[a, 2] * R[body, b, 2]
    _set3(bw.c, body, _add3(_row3i(P, body), _rotate3i(R, body, _row3i(com, body))))


def _inertia_pass(joints, bodies, kin, GN, bw):
    """bw.K <- GN^T M GN body by body (module docstring), keeping each massive body's centre bw.c, world
    inertia bw.Iw and the world Jacobians of its centre and rotation times GN (bw.lin, bw.ang, from
    :func:`_jacobian_sums`: O(1) per body, not O(depth)) for the bias pass."""
    mass, massive, armature = bodies.mass, bodies.massive, bodies.armature
    K, lin, ang, Iw, ia, Om, La = bw.K, bw.lin, bw.ang, bw.Iw, bw.ia, bw.Om, bw.La
    cols = GN.shape[1]
    _jacobian_sums(joints, kin, GN, Om, La)
    K[:, :] = 0.0
    for body in range(1, len(mass)):
        if not massive[body]:
            continue
        m = mass[body]
        _body_into(bodies, kin, body, bw)
        c = _row3i(bw.c, body)
        # This body's planes as views (free without numba's runtime): 2-D indexing in the hot loops below.
        Lb, Ab, Ob, Pb, Ib = lin[body], ang[body], Om[body], La[body], Iw[body]
        for i in range(cols):
            o = (Ob[0, i], Ob[1, i], Ob[2, i])
            oc = _cross3(o, c)
            for a in range(3):
                Lb[a, i] = oc[a] - Pb[a, i]
                Ab[a, i] = o[a]
        for a in range(3):  # ia <- I_w (J_w GN)
            for i in range(cols):
                ia[a, i] = Ib[a, 0] * Ab[0, i] + Ib[a, 1] * Ab[1, i] + Ib[a, 2] * Ab[2, i]
        for i in range(cols):
            l0, l1, l2 = m * Lb[0, i], m * Lb[1, i], m * Lb[2, i]
            a0, a1, a2 = Ab[0, i], Ab[1, i], Ab[2, i]
            for k in range(i, cols):
                K[i, k] += (l0 * Lb[0, k] + l1 * Lb[1, k] + l2 * Lb[2, k]) + (a0 * ia[0, k] + a1 * ia[1, k] + a2 * ia[2, k])
    for d in range(len(armature)):
        if armature[d] != 0.0:
            for i in range(cols):
                for k in range(i, cols):
                    K[i, k] += armature[d] * GN[d, i] * GN[d, k]
    for i in range(cols):
        for k in range(i):
            K[i, k] = K[k, i]


def _zero_momentum(bodies, n, GN, bw, H, Mx):
    """H <- G - N (N^T M N)^-1 N^T M G and Mx <- H^T M H = G^T M G - (N^T M G)^T (N^T M N)^-1 N^T M G, from
    bw.K = [G N]^T M [G N], and each body's Jacobians times G turned into times H; False when N^T M N is not
    positive definite. With no internal mode (N empty), H = G and Mx = G^T M G."""
    K, L, Y, lin, ang = bw.K, bw.L, bw.Y, bw.lin, bw.ang
    k = GN.shape[1] - n
    if k == 0:
        for i in range(n):
            for j in range(n):
                Mx[i, j] = K[i, j]
            for d in range(GN.shape[0]):
                H[d, i] = GN[d, i]
        return True
    if not _cholesky_into(K, n, k, L):
        return False
    for l in range(k):
        for j in range(n):
            Y[l, j] = K[n + l, j]
    for j in range(n):
        _cholesky_substitute(L, k, Y, j)
    for i in range(n):
        for j in range(n):
            s = K[i, j]
            for l in range(k):
                s -= K[n + l, i] * Y[l, j]
            Mx[i, j] = s
    for d in range(GN.shape[0]):
        for i in range(n):
            s = GN[d, i]
            for l in range(k):
                s -= GN[d, n + l] * Y[l, i]
            H[d, i] = s
    for body in range(1, len(bodies.mass)):
        if not bodies.massive[body]:
            continue
        Lb, Ab = lin[body], ang[body]
        for a in range(3):
            for i in range(n):
                s_lin, s_ang = Lb[a, i], Ab[a, i]
                for l in range(k):
                    s_lin -= Lb[a, n + l] * Y[l, i]
                    s_ang -= Ab[a, n + l] * Y[l, i]
                Lb[a, i], Ab[a, i] = s_lin, s_ang
    return True


def _bias_pass(joints, bodies, kin, a0, H, bw, b):
    """b (n,) <- H^T rnea(q, v, a0), body by body from the inertia pass's bodies (module docstring), with
    each centre's acceleration from :func:`_velocities`' sums and a0's share J a0 (:func:`_jacobian_sums`)."""
    W = kin.W
    mass, massive, armature, Iw, lin, ang = bodies.mass, bodies.massive, bodies.armature, bw.Iw, bw.lin, bw.ang
    A0, L0 = kin.A0, kin.L0
    for d in range(len(a0)):
        bw.a0[d, 0] = a0[d]
    _jacobian_sums(joints, kin, bw.a0, A0, L0)
    n = H.shape[1]
    b[:] = 0.0
    g = (bodies.gravity[0], bodies.gravity[1], bodies.gravity[2])
    for body in range(1, len(mass)):
        if not massive[body]:
            continue
        m = mass[body]
        c = _row3i(bw.c, body)
        c_ddot, alpha = _point_acceleration(kin, body, c)
        turn = (A0[body, 0, 0], A0[body, 1, 0], A0[body, 2, 0])
        c_ddot = _sub3(_add3(c_ddot, _cross3(turn, c)), (L0[body, 0, 0], L0[body, 1, 0], L0[body, 2, 0]))
        alpha = _add3(alpha, turn)
        w = _row3i(W, body)
        Iw_w = (Iw[body, 0, 0] * w[0] + Iw[body, 0, 1] * w[1] + Iw[body, 0, 2] * w[2],
                Iw[body, 1, 0] * w[0] + Iw[body, 1, 1] * w[1] + Iw[body, 1, 2] * w[2],
                Iw[body, 2, 0] * w[0] + Iw[body, 2, 1] * w[1] + Iw[body, 2, 2] * w[2])  # fmt: skip
        Iw_alpha = (Iw[body, 0, 0] * alpha[0] + Iw[body, 0, 1] * alpha[1] + Iw[body, 0, 2] * alpha[2],
                    Iw[body, 1, 0] * alpha[0] + Iw[body, 1, 1] * alpha[1] + Iw[body, 1, 2] * alpha[2],
                    Iw[body, 2, 0] * alpha[0] + Iw[body, 2, 1] * alpha[1] + Iw[body, 2, 2] * alpha[2])  # fmt: skip
        force = _sub3(c_ddot, g)
        moment = _add3(Iw_alpha, _cross3(w, Iw_w))
        Lb, Ab = lin[body], ang[body]
        for i in range(n):
            b[i] += m * (Lb[0, i] * force[0] + Lb[1, i] * force[1] + Lb[2, i] * force[2])
            b[i] += Ab[0, i] * moment[0] + Ab[1, i] * moment[1] + Ab[2, i] * moment[2]
    for d in range(len(armature)):
        if armature[d] != 0.0:
            for i in range(n):
                b[i] += H[d, i] * armature[d] * a0[d]


# --------------------------------------------------------------------------- one point, one run


class Kinematics(NamedTuple):
    """World placements and velocities of every joint, and the world axis of every dof."""

    R: np.ndarray  # (nj, 3, 3)
    P: np.ndarray  # (nj, 3)
    AX: np.ndarray  # (nv, 3)
    W: np.ndarray  # (nj, 3)
    PD: np.ndarray  # (nj, 3)
    BA: np.ndarray  # (nj, 3) the running sums of point accelerations at a = 0 (_velocities)
    BK: np.ndarray  # (nj, 3)
    A0: np.ndarray  # (nj, 3, 1) a0's Jacobian sums (_jacobian_sums)
    L0: np.ndarray  # (nj, 3, 1)
    tmp: np.ndarray  # (3, 3) work
    rot: np.ndarray  # (3, 3) work


class WarmStart(NamedTuple):
    """The last point (as ``ActuatedData``), from which the next assembly starts, and the partition of J_p."""

    x: np.ndarray  # (n,)
    q: np.ndarray  # (nq,)
    H: np.ndarray  # (nv, n)
    pinv: np.ndarray  # (np, m)
    V: np.ndarray  # (np, np) right singular vectors of the last SVD of J_p
    rows: np.ndarray  # (m,) int: J_p's rows, the partition's r first
    cols: np.ndarray  # (np,) int: J_p's columns, the partition's r first
    flags: np.ndarray  # (3,) int: has a last point, has its J_p^+, has a partition
    x_dot: np.ndarray  # (n,) its rates
    a0: np.ndarray  # (nv,) its bias (the prediction's second-order term)
    out: np.ndarray  # (2,): its residual (max abs) and conditioning (exact at an SVD, else a lower bound)


class ClosureWork(NamedTuple):
    r: np.ndarray  # (m,)
    J: np.ndarray  # (m, nv)
    J1: np.ndarray  # (6, nv)
    J2: np.ndarray  # (6, nv)
    drift: np.ndarray  # (m,)


class SvdWork(NamedTuple):
    Jp: np.ndarray  # (m, np): the passive columns
    B: np.ndarray  # (m, np)
    s: np.ndarray  # (np,) singular values
    U: np.ndarray  # (m, np)
    Vw: np.ndarray  # (np, np) the turning V
    Vs: np.ndarray  # (np, np) its sorted copy


class PartitionWork(NamedTuple):
    """The partitioned route's work (r = the rank, k = np - r internal modes)."""

    E: np.ndarray  # (m, np) elimination work
    LU: np.ndarray  # (r, r) the block's LU
    piv: np.ndarray  # (r,) int its row swaps
    F: np.ndarray  # (r, k) A^-1 B
    N: np.ndarray  # (np, k) the null-space basis
    NtN: np.ndarray  # (k, k)
    L: np.ndarray  # (k, k) its Cholesky factor
    t: np.ndarray  # (r,) work
    z: np.ndarray  # (k, 1) work
    Jref: np.ndarray  # (m, np) J_p at the last SVD
    bounds: np.ndarray  # (1,) its s_r


class PointWork(NamedTuple):
    GN: np.ndarray  # (nv, n + k) [G N]: the velocity basis being built and the internal modes
    H: np.ndarray  # (nv, n) the zero-momentum basis
    v: np.ndarray  # (nv,)
    a0: np.ndarray  # (nv,)
    dv: np.ndarray  # (nv,)
    q: np.ndarray  # (nq,) the configuration being assembled
    q_next: np.ndarray  # (nq,)
    dp: np.ndarray  # (np,) a passive solve


class BodyWork(NamedTuple):
    """Per massive body, what the bias pass takes from the inertia pass."""

    c: np.ndarray  # (nj, 3) centre of mass, world
    Iw: np.ndarray  # (nj, 3, 3) rotational inertia, world axes
    lin: np.ndarray  # (nj, 3, n + k) Jacobian of the centre times [G N] (then times H in the first n)
    ang: np.ndarray  # (nj, 3, n + k) Jacobian of the rotation, the same
    ia: np.ndarray  # (3, max(n + k, 3)) work
    Om: np.ndarray  # (nj, 3, n + k) running sums of the Jacobians (_inertia_pass)
    La: np.ndarray  # (nj, 3, n + k)
    K: np.ndarray  # (n + k, n + k) [G N]^T M [G N]
    L: np.ndarray  # (n + k, n + k) a Cholesky factor
    Y: np.ndarray  # (k, n) (N^T M N)^-1 N^T M G
    a0: np.ndarray  # (nv, 1) the bias a0 as a column, for its Jacobian sums (a reshape costs two calls)


class StepWork(NamedTuple):
    theta: np.ndarray  # (na,)
    tau: np.ndarray  # (na,)
    Mx: np.ndarray  # (n, n)
    b: np.ndarray  # (n,)
    rhs: np.ndarray  # (n, 1)
    x_ddot: np.ndarray  # (n,)
    y: np.ndarray  # (2 n,) the integrator's state
    yi: np.ndarray  # (2 n,) a stage's state
    K: np.ndarray  # (stages, 2 n) the stages' slopes


class Scratch(NamedTuple):
    """A run's state and work arrays, in the groups the kernel's functions take."""

    kin: Kinematics
    warm: WarmStart
    closure: ClosureWork
    svd: SvdWork
    part: PartitionWork
    point: PointWork
    body: BodyWork
    step: StepWork


def _rank_of(s):
    """The rank by ``_closures.rank_of_singular_values`` (s descending)."""
    rank = 0
    while rank < len(s) and s[rank] > RANK_TOLERANCE * max(s[0], 1.0):
        rank += 1
    return rank


def _pinv_into(s, U, V, rank, out):
    """out (n, m) <- V_r diag(1/s_r) U_r^T."""
    out[:, :] = 0.0
    for k in range(rank):
        inverse = 1.0 / s[k]
        for i in range(out.shape[0]):
            scaled = V[i, k] * inverse
            for j in range(out.shape[1]):
                out[i, j] += scaled * U[j, k]


def _passive_columns(passive, J, Jp):
    """Jp <- J's passive columns."""
    for i in range(J.shape[0]):
        for k in range(len(passive)):
            Jp[i, k] = J[i, passive[k]]


def _svd_of_passive(passive, J, svd, V0):
    """svd.s, svd.U, svd.Vs <- the SVD of J's passive columns, warm-started by V0 (turned in place); returns converged."""
    _passive_columns(passive, J, svd.Jp)
    return _jacobi_svd(svd.Jp, V0, svd.B, svd.s, svd.U, svd.Vs)


def _partition(Jp, r, rows, cols, E):
    """rows, cols <- orderings of J_p's rows and columns whose leading r x r block holds the pivots of Gaussian
    elimination with complete pivoting (coordinate partitioning, Wehage and Haug 1982); E (m, np) is work."""
    m, n = Jp.shape
    for i in range(m):
        rows[i] = i
        for j in range(n):
            E[i, j] = Jp[i, j]
    for j in range(n):
        cols[j] = j
    for k in range(r):
        best, bi, bj = -1.0, k, k
        for i in range(k, m):
            for j in range(k, n):
                a = abs(E[rows[i], cols[j]])
                if a > best:
                    best, bi, bj = a, i, j
        rows[k], rows[bi] = rows[bi], rows[k]
        cols[k], cols[bj] = cols[bj], cols[k]
        p = E[rows[k], cols[k]]
        if p == 0.0:
            return
        for i in range(k + 1, m):
            f = E[rows[i], cols[k]] / p
            if f != 0.0:
                for j in range(k, n):
                    E[rows[i], cols[j]] -= f * E[rows[k], cols[j]]


def _factor_partition(Jp, r, rows, cols, part):
    """LU (partial pivoting) of the block A = J_p[rows[:r], cols[:r]] into part.LU, part.piv; part.N <- the
    null-space basis [-A^-1 B; I] (B = J_p[rows[:r], cols[r:]]) in J_p's column order, and part.L <- the
    Cholesky factor of N^T N. Returns the LU's pivot ratio min |u_ii| / max |u_ii| (0 when A is singular)."""
    n = Jp.shape[1]
    k = n - r
    LU, piv, F, N = part.LU, part.piv, part.F, part.N
    for i in range(r):
        for j in range(r):
            LU[i, j] = Jp[rows[i], cols[j]]
        for j in range(k):
            F[i, j] = Jp[rows[i], cols[r + j]]
    smallest, largest = math.inf, 0.0
    for c in range(r):
        p = c
        for i in range(c + 1, r):
            if abs(LU[i, c]) > abs(LU[p, c]):
                p = i
        piv[c] = p
        if LU[p, c] == 0.0:
            return 0.0
        if p != c:
            for j in range(r):
                LU[c, j], LU[p, j] = LU[p, j], LU[c, j]
            for j in range(k):
                F[c, j], F[p, j] = F[p, j], F[c, j]
        u = LU[c, c]
        smallest, largest = min(smallest, abs(u)), max(largest, abs(u))
        for i in range(c + 1, r):
            f = LU[i, c] / u
            LU[i, c] = f
            if f != 0.0:
                for j in range(c + 1, r):
                    LU[i, j] -= f * LU[c, j]
                for j in range(k):  # the right-hand sides B, eliminated alongside
                    F[i, j] -= f * F[c, j]
    for j in range(k):  # back substitution: F <- A^-1 B
        for i in range(r - 1, -1, -1):
            s = F[i, j]
            for l in range(i + 1, r):
                s -= LU[i, l] * F[l, j]
            F[i, j] = s / LU[i, i]
    for i in range(n):
        for j in range(k):
            N[i, j] = 0.0
    for j in range(k):
        for i in range(r):
            N[cols[i], j] = -F[i, j]
        N[cols[r + j], j] = 1.0
    if k > 0:
        NtN = part.NtN
        for a in range(k):
            for b in range(k):
                s = 1.0 if a == b else 0.0
                for i in range(r):
                    s += F[i, a] * F[i, b]
                NtN[a, b] = s
        _cholesky_into(NtN, 0, k, part.L)  # I + F^T F: positive definite
    return smallest / largest if r > 0 else 1.0


def _lu_solve(LU, piv, r, t):
    """t[:r] <- A^-1 t[:r] from :func:`_factor_partition`'s LU of A."""
    for c in range(r):  # the row swaps first: they moved whole rows of LU, multipliers included
        p = piv[c]
        if p != c:
            t[c], t[p] = t[p], t[c]
    for c in range(r):
        for i in range(c + 1, r):
            t[i] -= LU[i, c] * t[c]
    for i in range(r - 1, -1, -1):
        s = t[i]
        for l in range(i + 1, r):
            s -= LU[i, l] * t[l]
        t[i] = s / LU[i, i]


def _solve_partition(part, r, rows, cols, b, out, minimum_norm):
    """out (np,) <- a solution y of J_p y = b (b in J_p's range) from the block's LU: A^-1 b[rows[:r]] on
    cols[:r], zero on the rest; with ``minimum_norm``, J_p^+ b: y - N (N^T N)^-1 N^T y."""
    _solve_block(part.LU, part.piv, part.N, part.L, part.t, part.z, r, rows, cols, b, out, minimum_norm)


def _solve_block(LU, piv, N, L, t, z, r, rows, cols, b, out, minimum_norm):
    """:func:`_solve_partition` on the partition's arrays it reads."""
    for i in range(r):
        t[i] = b[rows[i]]
    _lu_solve(LU, piv, r, t)
    for i in range(len(out)):
        out[i] = 0.0
    for i in range(r):
        out[cols[i]] = t[i]
    k = N.shape[1]
    if minimum_norm and k > 0:
        for a in range(k):
            s = 0.0
            for i in range(len(out)):
                s += N[i, a] * out[i]
            z[a, 0] = s
        _cholesky_substitute(L, k, z, 0)
        for i in range(len(out)):
            s = 0.0
            for a in range(k):
                s += N[i, a] * z[a, 0]
            out[i] -= s


def _rank_certified(Jp, r, rows, cols, part):
    """(certified, conditioning): whether J_p provably has rank r under ``RANK_TOLERANCE``, as the SVD's count
    would say, and a lower bound on its conditioning s_r / s_1.

    s_r: by Weyl's inequality from the last SVD, s_r(J_p) >= s_r(J_ref) - |J_p - J_ref|_F (part.bounds[0],
    part.Jref), against s_1 <= |J_p|_F. s_(r+1): nothing to bound when r = min(m, np); else, with the block A
    of this point's LU and the rows outside it [C D], s_(r+1) <= (1 + |C A^-1|_F) |D - C A^-1 B|_F (the Schur
    complement), against s_1 >= max |J_p_ij|. Uncertified also once the Weyl bound has lost half its margin,
    so that a new SVD renews it.
    """
    m, n = Jp.shape
    ref, bounds, F = part.Jref, part.bounds, part.F
    moved, norm, largest = 0.0, 0.0, 0.0
    for i in range(m):
        for j in range(n):
            d = Jp[i, j] - ref[i, j]
            moved += d * d
            norm += Jp[i, j] * Jp[i, j]
            largest = max(largest, abs(Jp[i, j]))
    moved, norm = math.sqrt(moved), math.sqrt(norm)
    low = bounds[0] - moved
    if not (low > RANK_TOLERANCE * max(norm, 1.0) and low >= 0.5 * bounds[0]):
        return False, 0.0
    k = n - r
    if r < m and k > 0:
        schur, coupling = 0.0, 0.0
        for i in range(r, m):
            for j in range(k):
                s = Jp[rows[i], cols[r + j]]
                for l in range(r):
                    s -= Jp[rows[i], cols[l]] * F[l, j]
                schur += s * s
        if schur > 0.0:
            t = part.t
            for j in range(r):  # C A^-1, column by column of A^-1
                for l in range(r):
                    t[l] = 1.0 if l == j else 0.0
                _lu_solve(part.LU, part.piv, r, t)
                for i in range(r, m):
                    s = 0.0
                    for l in range(r):
                        s += Jp[rows[i], cols[l]] * t[l]
                    coupling += s * s
            if (1.0 + math.sqrt(coupling)) * math.sqrt(schur) > RANK_TOLERANCE * max(largest, 1.0):
                return False, 0.0
    return True, (low / norm if norm > 0.0 else 1.0)


def _assemble(joints, dofs, closures, actuation, kin, warm, work, svd, part, pw, x, rank, tol, newton_steps):
    """The status of the chord-Newton assembly at x into pw.q from the warm start (``ActuatedCoordinates._assemble``'s first stage)."""
    passive, m = actuation.passive, len(work.r)
    q, dv = pw.q, pw.dv
    if warm.flags[0]:
        num, den = 0.0, 0.0
        for c in range(len(x)):
            num += warm.x_dot[c] * (x[c] - warm.x[c])
            den += warm.x_dot[c] * warm.x_dot[c]
        half_tau2 = 0.5 * (num / den) ** 2 if den > 0.0 else 0.0
        for i in range(len(dv)):
            acc = half_tau2 * warm.a0[i]
            for c in range(len(x)):
                acc += warm.H[i, c] * (x[c] - warm.x[c])
            dv[i] = acc
        _integrate_into(joints, warm.q, dv, q)
    else:
        _copy(warm.q, q)
    for i in range(len(actuation.q)):
        q[actuation.q[i]] = x[i]
    chord = warm.flags[1] != 0  # the last point's J_p^+: the steps need only residuals, J only at the end
    for _ in range(newton_steps):
        _positions(joints, q, kin)
        if not (_closure_residual(closures, kin, work.r) if chord else _closure_rows(dofs, closures, kin, work)):
            return NOT_ASSEMBLED
        if _dot(work.r, work.r) <= tol * tol:
            if chord:
                _closure_rows(dofs, closures, kin, work)
            return OK
        dv[:] = 0.0
        if warm.flags[1]:  # the last point's J_p^+ r, by its partition
            _solve_partition(part, rank, warm.rows, warm.cols, work.r, pw.dp, True)
            for i in range(len(passive)):
                dv[passive[i]] = -pw.dp[i]
        else:  # no last point yet: a fresh least-squares step each time, as the Python route's lstsq
            _copy2(warm.V, svd.Vw)  # J_p's right singular vectors at the reference (new_scratch): a sweep or two
            _svd_of_passive(passive, work.J, svd, svd.Vw)
            _pinv_into(svd.s, svd.U, svd.Vs, _rank_of(svd.s), warm.pinv)
            for i in range(len(passive)):
                acc = 0.0
                for k in range(m):
                    acc += warm.pinv[i, k] * work.r[k]
                dv[passive[i]] = -acc
        _integrate_into(joints, q, dv, pw.q_next)
        _copy(pw.q_next, q)
    return NOT_ASSEMBLED


def _point(tree, S, x, x_dot, rank0, tol, newton_steps):
    """The status of q, v, H, a0 at (x, x_dot) into S.point (as ``ActuatedCoordinates.point``), with H^T M H in
    S.step.Mx and the bodies' Jacobians times H for the bias pass, valid until the next call.

    J_p's solves and null space come from the partition's LU (:func:`_factor_partition`) while
    :func:`_rank_certified` proves the rank unchanged; at the first point, when the proof fails or when the
    block's pivots have fallen below ``PARTITION_REFRESH``, the SVD decides the rank as on the Python route,
    and picks a new partition.
    """
    joints, dofs, bodies, closures, actuation = tree
    kin, warm, work, svd, part, pw, bw = S.kin, S.warm, S.closure, S.svd, S.part, S.point, S.body
    GN, H, v, a0 = pw.GN, pw.H, pw.v, pw.a0
    passive = actuation.passive
    n_p, na, m = len(passive), len(actuation.v), len(work.r)
    k = n_p - rank0
    status = _assemble(joints, dofs, closures, actuation, kin, warm, work, svd, part, pw, x, rank0, tol, newton_steps)
    if status != OK:
        return status
    q = pw.q
    residual = 0.0
    for i in range(m):
        residual = max(residual, abs(work.r[i]))
    _passive_columns(passive, work.J, svd.Jp)
    rows, cols = warm.rows, warm.cols
    fresh, conditioning = not warm.flags[2], 1.0
    if not fresh:
        fresh = _factor_partition(svd.Jp, rank0, rows, cols, part) < PARTITION_REFRESH
        if not fresh:
            certified, conditioning = _rank_certified(svd.Jp, rank0, rows, cols, part)
            fresh = not certified
    if fresh:
        _copy2(warm.V, svd.Vw)
        if not _jacobi_svd(svd.Jp, svd.Vw, svd.B, svd.s, svd.U, svd.Vs):
            return RANK_CHANGED
        rank = _rank_of(svd.s)
        if rank != rank0:
            return RANK_CHANGED
        _copy2(svd.Vs, warm.V)
        _copy2(svd.Jp, part.Jref)
        part.bounds[0] = svd.s[rank - 1] if rank > 0 else 0.0
        _partition(svd.Jp, rank, rows, cols, part.E)
        if not _factor_partition(svd.Jp, rank, rows, cols, part) > 0.0:
            return RANK_CHANGED
        warm.flags[2] = 1
        conditioning = svd.s[rank - 1] / svd.s[0] if rank > 0 else 1.0
    GN[:, :] = 0.0
    dp = pw.dp
    for col in range(na):
        GN[actuation.v[col], col] = 1.0
        _solve_partition(part, rank0, rows, cols, work.J[:, actuation.v[col]], dp, False)
        for i in range(n_p):
            GN[passive[i], col] = -dp[i]
    for i in range(n_p):
        for j in range(k):
            GN[passive[i], na + j] = part.N[i, j]
    _inertia_pass(joints, bodies, kin, GN, bw)
    if not _zero_momentum(bodies, na, GN, bw, H, S.step.Mx):
        return NOT_POSITIVE
    for i in range(len(v)):
        acc = 0.0
        for col in range(na):
            acc += H[i, col] * x_dot[col]
        v[i] = acc
    _velocities(joints, v, kin)
    _closure_drift(closures, kin, work.drift)
    a0[:] = 0.0
    _solve_partition(part, rank0, rows, cols, work.drift, dp, True)
    for i in range(n_p):
        a0[passive[i]] = -dp[i]
    _copy(x_dot, warm.x_dot)
    _copy(a0, warm.a0)
    _copy(x, warm.x)
    _copy(q, warm.q)
    _copy2(H, warm.H)
    warm.flags[0], warm.flags[1] = 1, 1
    warm.out[0] = residual
    warm.out[1] = conditioning
    return OK


def _law(t, theta, theta_dot, combined, slopes, kp, kd, t0, inv_step, run, tau):
    """tau <- FeedForwardPD.actuators of one run (``_laws``): the folded table, linearly interpolated, minus the PD."""
    last = combined.shape[0] - 1
    s = (t - t0) * inv_step
    if s <= 0.0:
        k, f = 0, 0.0
    elif s >= last:
        k, f = last, 0.0
    else:
        k = int(s)
        f = s - k
    column = run if combined.shape[2] > 1 else 0
    gain = run if len(kp) > 1 else 0
    for i in range(len(theta)):
        tau[i] = combined[k, i, column] + f * slopes[k, i, column] - kp[gain] * theta[i] - kd[gain] * theta_dot[i]


def _evaluate(tree, S, t, x, x_dot, law, run, rank0, tol, newton_steps):
    """The status of one reduced state under the law: x_ddot into S.step.x_ddot; S.point (q, v, ...), S.step.tau
    and S.step.Mx hold the rest."""
    status = _point(tree, S, x, x_dot, rank0, tol, newton_steps)
    q, H, a0 = S.point.q, S.point.H, S.point.a0
    step = S.step
    x_ddot, rhs = step.x_ddot, step.rhs
    n = len(x)
    if status != OK:
        return status
    actuated_q = tree.actuation.q
    for i in range(n):
        step.theta[i] = q[actuated_q[i]]
    _law(t, step.theta, x_dot, law[0], law[1], law[2], law[3], law[4][0], law[4][1], run, step.tau)
    _bias_pass(tree.joints, tree.bodies, S.kin, a0, H, S.body, step.b)
    if not _cholesky_into(step.Mx, 0, n, S.body.L):
        return NOT_POSITIVE
    for i in range(n):
        rhs[i, 0] = step.tau[i] - step.b[i]
    _cholesky_substitute(S.body.L, n, rhs, 0)
    for i in range(n):
        x_ddot[i] = rhs[i, 0]
        if not math.isfinite(x_ddot[i]):
            return NOT_FINITE
    return OK


def _run(tree, S, x0, x_dot0, law, run, a, bw, c, semi_implicit, dt, steps, rank0, tol, newton_steps, X, XD, Q, V, TAU, Mx0, start):
    """One reduced simulation into X, XD, Q, V, TAU (steps + 1 rows); returns (status, rows stored, drift).

    Mx0 and start[0] get H^T M H and J_p's conditioning at the start, for the caller's start checks.
    """
    n = len(x0)
    y, yi = S.step.y, S.step.yi
    _copy(x0, y[:n])
    _copy(x_dot0, y[n:])
    stages = 1 if semi_implicit else len(bw)
    K = S.step.K
    drift = 0.0
    for k in range(steps + 1):
        t = k * dt
        # One call site of _evaluate for every stage, which numba inlines: a call passes every field of every
        # array of its scratch groups (hundreds of arguments), a cost the size of a small mechanism's terms.
        for i in range(stages):
            _copy(y, yi)
            for j in range(i):
                if a[i, j] != 0.0:
                    for l in range(2 * n):
                        yi[l] += dt * a[i, j] * K[j, l]
            status = _evaluate(tree, S, t + c[i] * dt, yi[:n], yi[n:], law, run, rank0, tol, newton_steps)
            if status != OK:
                return status, (k if i == 0 else k + 1), drift
            if i == 0:
                if k == 0:
                    _copy2(S.step.Mx, Mx0)
                    start[0] = S.warm.out[1]
                _copy(y[:n], X[k])
                _copy(y[n:], XD[k])
                _copy(S.point.q, Q[k])
                _copy(S.point.v, V[k])
                _copy(S.step.tau, TAU[k])
                drift = max(drift, S.warm.out[0])
                if k == steps:
                    break
            _copy(yi[n:], K[i, :n])
            _copy(S.step.x_ddot, K[i, n:])
        if k == steps:
            break
        if semi_implicit:
            for i in range(n):
                y[n + i] += dt * K[0, n + i]
                y[i] += dt * y[n + i]
        else:
            for i in range(stages):
                for l in range(2 * n):
                    y[l] += dt * bw[i] * K[i, l]
        for i in range(2 * n):
            if not math.isfinite(y[i]):
                return NOT_FINITE, k + 1, drift
    return OK, steps + 1, drift


def _one_run(batch, b):
    """Run b's scratch: views into the batch's (B, ...) scratch arrays."""
    kin, warm, work, svd, part, pw, bw, step = batch
    return Scratch(
        Kinematics(kin.R[b], kin.P[b], kin.AX[b], kin.W[b], kin.PD[b], kin.BA[b], kin.BK[b], kin.A0[b], kin.L0[b], kin.tmp[b], kin.rot[b]),
        WarmStart(warm.x[b], warm.q[b], warm.H[b], warm.pinv[b], warm.V[b], warm.rows[b], warm.cols[b], warm.flags[b], warm.x_dot[b], warm.a0[b], warm.out[b]),
        ClosureWork(work.r[b], work.J[b], work.J1[b], work.J2[b], work.drift[b]),
        SvdWork(svd.Jp[b], svd.B[b], svd.s[b], svd.U[b], svd.Vw[b], svd.Vs[b]),
        PartitionWork(part.E[b], part.LU[b], part.piv[b], part.F[b], part.N[b], part.NtN[b], part.L[b], part.t[b], part.z[b],
                      part.Jref[b], part.bounds[b]),
        PointWork(pw.GN[b], pw.H[b], pw.v[b], pw.a0[b], pw.dv[b], pw.q[b], pw.q_next[b], pw.dp[b]),
        BodyWork(bw.c[b], bw.Iw[b], bw.lin[b], bw.ang[b], bw.ia[b], bw.Om[b], bw.La[b], bw.K[b], bw.L[b], bw.Y[b], bw.a0[b]),
        StepWork(step.theta[b], step.tau[b], step.Mx[b], step.b[b], step.rhs[b], step.x_ddot[b], step.y[b], step.yi[b], step.K[b]),
    )


def _batch(tree, scratch, x0, x_dot0, law, a, bw, c, semi_implicit, dt, steps, rank0, tol, newton_steps, X, XD, Q, V, TAU, Mx0, start, status, drift):
    """B runs, each as :func:`_run` from its own start with its own scratch; status and drift per run."""
    for b in range(x0.shape[0]):
        result = _run(tree, _one_run(scratch, b), x0[b], x_dot0[b], law, b, a, bw, c, semi_implicit, dt, steps, rank0, tol,
                      newton_steps, X[b], XD[b], Q[b], V[b], TAU[b], Mx0[b], start[b : b + 1])  # fmt: skip
        status[b], drift[b] = result[0], result[2]


# --------------------------------------------------------------------------- compilation and the Python face

_KERNEL_FUNCTIONS = (
    "_copy", "_copy2", "_dot", "_mat3_of", "_mat3_T", "_row_times3", "_mat3_mul", "_mat3_vec", "_mat3_axpy", "_skew3", "_jlog3", "_log3",
    "_log3_coefficients", "_cholesky_into", "_cholesky_substitute", "_jacobi_svd", "_row3i", "_set3", "_rotate3i", "_cross3", "_add3",
    "_sub3", "_axpy3", "_rotate3", "_matmul3_into", "_positions", "_velocities", "_jacobian_sums", "_point_acceleration", "_column",
    "_point_jacobian", "_frame_points", "_frame_error", "_closure_residual", "_closure_rows", "_closure_drift", "_integrate_into",
    "_body_into", "_inertia_pass", "_zero_momentum", "_bias_pass", "_rank_of", "_pinv_into", "_passive_columns", "_svd_of_passive",
    "_partition", "_factor_partition", "_lu_solve", "_solve_partition", "_solve_block", "_positions_of", "_jacobian_sums_of",
    "_closure_residual_of", "_closure_rows_of", "_rank_certified", "_assemble", "_point", "_law", "_evaluate",
    "_run", "_one_run", "_batch",
)  # fmt: skip
"""Every function the kernel calls, compiled together (numba resolves the module's globals at compile time)."""

_INLINED = frozenset({
    "_copy", "_copy2", "_row3i", "_set3", "_rotate3", "_rotate3i", "_cross3", "_add3", "_sub3", "_axpy3", "_column", "_dot", "_point_acceleration",
    "_body_into", "_point", "_evaluate", "_assemble", "_positions", "_jacobian_sums", "_closure_residual", "_closure_rows",
    "_solve_partition", "_mat3_of", "_mat3_T", "_row_times3", "_mat3_mul", "_mat3_vec", "_mat3_axpy", "_skew3", "_jlog3", "_one_run",
})  # fmt: skip
"""The 3-vector helpers, inlined into their callers (numba's calls between compiled functions cost more than these);
the stage (_evaluate, _point, _assemble), whose calls would pass the whole scratch; the wrappers that pass the hot calls
only the arrays they read; and _one_run, whose views only a caller in the kernel can take (the kernel returns no new
arrays). The terms' passes stay calls: inlined too, they saved a further 20 % of a small mechanism's stage but took
the compilation from 1 to 3 minutes and 0.5 to 2.2 GB of memory."""

NUMBA_OPTIONS = {"cache": True, "error_model": "numpy", "_nrt": False}
"""The kernel's numba options. Without numba's runtime (``_nrt``, a private option of numba's jit since before
0.60): the kernel allocates nothing, so it needs no reference counts, and their atomic increments at every call
took half of a small mechanism's stage (measured with perf). numba then refuses, at compile time, any
allocation or any new array returned, so the kernel cannot regress silently."""

_compiled: dict[str, object] = {}


def kernel(name: str):
    """The numba-compiled kernel function ``name`` (every function of the kernel is compiled on first use)."""
    if not _compiled:
        import numba

        for function in _KERNEL_FUNCTIONS:
            inline = "always" if function in _INLINED else "never"
            globals()[function] = numba.njit(inline=inline, **NUMBA_OPTIONS)(globals()[function])
        _compiled.update({function: globals()[function] for function in _KERNEL_FUNCTIONS})
    return _compiled[name]


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def kinematics_work(nj: int, nv: int) -> Kinematics:
    """A Kinematics for nj joints and nv dofs, zero but for the world's rotation (R[0] = I)."""
    z = np.zeros
    R = z((nj, 3, 3))
    R[0] = np.eye(3)
    return Kinematics(R, z((nj, 3)), z((nv, 3)), z((nj, 3)), z((nj, 3)), z((nj, 3)), z((nj, 3)), z((nj, 3, 1)), z((nj, 3, 1)),
                      z((3, 3)), z((3, 3)))  # fmt: skip


def closure_work(m: int, nv: int) -> ClosureWork:
    """A ClosureWork for m closure rows and nv dofs."""
    z = np.zeros
    return ClosureWork(z(m), z((m, nv)), z((6, nv)), z((6, nv)), z(m))


def new_scratch(tree: Tree, coordinates, batch: int = 1, stages: int = 1) -> Scratch:
    """The scratch of ``batch`` runs of a tableau of ``stages`` stages, each array (B, ...), every warm start at
    the coordinates' reference point (as ``ActuatedCoordinates.create_data``); :func:`one_run` takes one run's views.

    The reference point (its assembly, basis, J_p's partition and rank proof) is evaluated once and copied to
    every run, so that a run's first point is a chord step from it, as every later point is from the last one:
    the first point's fresh SVD per Newton step cost the delta 200 us per run.
    """
    nv, nj = len(tree.bodies.armature), len(tree.joints.parent)
    n, n_p, m = len(tree.actuation.q), len(tree.actuation.passive), int(tree.closures.rows.sum())
    q = coordinates.q_reference.copy()

    def one(*arrays):
        return tuple(np.array(a)[None] for a in arrays)

    r, k = int(coordinates.rank), n_p - int(coordinates.rank)
    z = np.zeros
    # The Jacobi SVD's start: J_p's right singular vectors at the reference (a sweep or two instead of about ten).
    J = closure_jacobian(coordinates.mech, coordinates.mech.create_data(), q)
    V0 = np.linalg.svd(J[:, tree.actuation.passive])[2].T if n_p else np.eye(n_p)
    seed = Scratch(
        Kinematics(*one(*kinematics_work(nj, nv))),
        WarmStart(*one(q[tree.actuation.q], q, z((nv, n)), z((n_p, m)), V0, np.arange(m), np.arange(n_p),
                       z(3, np.int64), z(n), z(nv), z(2))),
        ClosureWork(*one(*closure_work(m, nv))),
        SvdWork(*one(z((m, n_p)), z((m, n_p)), z(n_p), z((m, n_p)), z((n_p, n_p)), z((n_p, n_p)))),
        PartitionWork(*one(z((m, n_p)), z((r, r)), z(r, np.int64), z((r, k)), z((n_p, k)), z((k, k)), z((k, k)), z(r),
                           z((k, 1)), z((m, n_p)), z(1))),
        PointWork(*one(z((nv, n + k)), z((nv, n)), z(nv), z(nv), z(nv), q, q, z(n_p))),
        BodyWork(*one(z((nj, 3)), z((nj, 3, 3)), z((nj, 3, n + k)), z((nj, 3, n + k)), z((3, max(n + k, 3))),
                      z((nj, 3, n + k)), z((nj, 3, n + k)), z((n + k, n + k)), z((n + k, n + k)), z((k, n)), z((nv, 1)))),
        StepWork(*one(z(n), z(n), z((n, n)), z(n), z((n, 1)), z(n), z(2 * n), z(2 * n), z((stages, 2 * n)))),
    )
    status = kernel("_point")(tree, one_run(seed, 0), q[tree.actuation.q].copy(), np.zeros(n), r, float(coordinates.tol), NEWTON_STEPS)
    if status != OK:  # the reference itself needs the Python route: start fresh, as ActuatedCoordinates would fail alike
        seed.warm.flags[:] = 0
    return Scratch(*(type(group)(*(np.repeat(array, batch, axis=0) for array in group)) for group in seed))


def one_run(scratch: Scratch, b: int) -> Scratch:
    """Run b's scratch as views (:func:`_one_run`, from Python: the kernel's functions cannot return new arrays)."""
    return Scratch(*(type(group)(*(array[b] for array in group)) for group in scratch))


def law_arrays(law) -> tuple:
    """FeedForwardPD's folded table as the kernel takes it."""
    return (
        np.ascontiguousarray(law.combined), np.ascontiguousarray(law.slopes), np.ascontiguousarray(law.kp, dtype=float),
        np.ascontiguousarray(law.kd, dtype=float), np.array([law.t0, 1.0 / law.step]),
    )


def tableau_arrays(tableau) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(a, b, c, semi_implicit) of a ``Tableau``, or of semi-implicit Euler for None."""
    if tableau is None:
        return np.zeros((1, 1)), np.ones(1), np.zeros(1), True
    return np.ascontiguousarray(tableau.a), np.ascontiguousarray(tableau.b), np.ascontiguousarray(tableau.c), False


def applicable(coordinates, law) -> str | None:
    """Why the compiled route cannot take these coordinates and law (None when it can)."""
    if type(coordinates) is not ActuatedCoordinates:
        return f"the coordinates are {type(coordinates).__name__}, not ActuatedCoordinates"
    if type(law) is not FeedForwardPD:
        return f"the law is {type(law).__name__}, not FeedForwardPD"
    if not numba_available():
        return "numba is not installed"
    return unsupported_reason(coordinates.mech)


class CompiledRuns(NamedTuple):
    """B compiled runs, run-major: x, x_dot (B, N, n), q (B, N, nq), v (B, N, nv), tau (B, N, na), all NaN past a stop.

    Attributes beside: Mx0 (B, n, n) and conditioning0 (B,) at the starts, status (B,) (``OK`` or why the run
    stopped) and drift (B,), each run's largest closure residual (max abs) of its stored configurations.
    """

    x: np.ndarray
    x_dot: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    Mx0: np.ndarray
    conditioning0: np.ndarray
    status: np.ndarray
    drift: np.ndarray


def run_batch(coordinates, law, x0, x_dot0, tableau, dt: float, steps: int) -> CompiledRuns:
    """B compiled runs from x0, x_dot0 (B, n) under the law (a ``FeedForwardPD`` of B or 1 runs), by ``tableau``
    (None: semi-implicit Euler) at step dt for ``steps`` steps."""
    tree = tree_of(coordinates.mech)
    B, n = x0.shape
    nq, nv = len(coordinates.q_reference), len(tree.bodies.armature)
    a, b, c, semi = tableau_arrays(tableau)
    scratch = new_scratch(tree, coordinates, B, len(b))
    X, XD = np.full((B, steps + 1, n), np.nan), np.full((B, steps + 1, n), np.nan)
    Q, V, TAU = np.full((B, steps + 1, nq), np.nan), np.full((B, steps + 1, nv), np.nan), np.full((B, steps + 1, n), np.nan)
    Mx0, start, status, drift = np.zeros((B, n, n)), np.zeros(B), np.zeros(B, np.int64), np.zeros(B)
    kernel("_batch")(tree, scratch, np.ascontiguousarray(x0), np.ascontiguousarray(x_dot0), law_arrays(law), a, b, c, semi, float(dt),
                     int(steps), int(coordinates.rank), float(coordinates.tol), NEWTON_STEPS, X, XD, Q, V, TAU, Mx0, start, status, drift)  # fmt: skip
    return CompiledRuns(X, XD, Q, V, TAU, Mx0, start, status, drift)

__all__ = ["CompiledRuns", "Scratch", "Tree", "applicable", "kernel", "new_scratch", "run_batch", "tree_of", "unsupported_reason"]

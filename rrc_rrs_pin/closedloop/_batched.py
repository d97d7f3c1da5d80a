"""Batched tree dynamics along a Motion: the workspace of pools, M X products, and the generalized inertia.

Along a :class:`~._motion.Motion` (q, v, a, G and the internal modes N at
N samples), Pinocchio's ``rneaInParallel`` computes rnea(q, v, a) for all
samples in one C++ call (``DynamicsWorkspace.rnea``), and M X is formed as
rnea(q, 0, X) on a gravity-free copy of the model, which equals M(q) X
exactly and also runs batched (Pinocchio has no batched crba). The linear
algebra on top is stacked numpy. ``_inverse`` builds the driving torques
and reactions on it; this module, the inertia the actuators see:

    J-hat = G^T M G - G^T M N (N^T M N)^-1 N^T M G,

the Schur complement over the internal modes N (J N = 0, S N = 0), whose
acceleration no actuator chooses: N^T (M a + h) = 0 makes it. Without
modes J-hat = G^T M G (the paper's Eq. 25 on the 2-RRC/1-RRS).

The Pinocchio pools live in a :class:`DynamicsWorkspace` that the caller
builds once (about 0.1 ms) and keeps, as Pinocchio's Data: no cache is held
here.
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin

from ._errors import ParameterError
from ._mechanism import Mechanism
from ._motion import Motion, mode_solve


def default_threads() -> int:
    """The cores this process may use: the default thread count of batched calls."""
    return max(1, len(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else max(1, os.cpu_count() or 1)


class DynamicsWorkspace:
    """Pinocchio's batched rnea for one mechanism's tree: its ModelPools and thread count.

    The scratch space of the batched routines, as Pinocchio's Data is of its
    own: build one per mechanism (and per thread of the caller's own) and
    pass it to every call.

    A pool holds a copy of the model; a change of ``mech.model.gravity``
    after the workspace was built is picked up on the next call.

    Attributes:
        mech: the mechanism.
        threads: the C++ threads of each batched call.
    """

    def __init__(self, mech: Mechanism, threads: int | None = None):
        """Args:
            mech: the mechanism.
            threads: C++ threads per batched call; default every core available.

        Raises:
            ParameterError: on a thread count below 1.
        """
        threads = default_threads() if threads is None else threads
        if not (isinstance(threads, (int, np.integer)) and threads >= 1):
            raise ParameterError(f"threads must be an integer >= 1, got {threads!r}")
        self.mech = mech
        self.threads = int(threads)
        self._build()

    def _build(self) -> None:
        model = self.mech.model
        weightless = pin.Model(model)
        weightless.gravity = pin.Motion.Zero()
        self._gravity = model.gravity.vector.copy()
        self._pool = pin.ModelPool(model, self.threads)
        self._weightless = pin.ModelPool(weightless, self.threads)

    def _run(self, weightless: bool, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        if not np.array_equal(self._gravity, self.mech.model.gravity.vector):
            self._build()
        pool = self._weightless if weightless else self._pool
        out = np.zeros((self.mech.model.nv, len(q)), order="F")
        pin.rneaInParallel(self.threads, pool, np.asfortranarray(q.T), np.asfortranarray(v.T), np.asfortranarray(a.T), out)
        return out.T

    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """rnea(q, v, a) of the tree at N samples, shape (N, nv) [N m, N]: one batched C++ call.

        Args:
            q, v, a: shape (N, nq), (N, nv), (N, nv).
        """
        return self._run(False, q, v, a)

    def mass_times(self, q: np.ndarray, X: np.ndarray) -> np.ndarray:
        """M(q) X at N samples, shape (N, nv, k), as gravity-free rnea(q, 0, X): one batched call over N k columns.

        Args:
            q: configurations, shape (N, nq).
            X: velocity-space columns, shape (N, nv, k).
        """
        n, nv, k = X.shape
        if k == 0:
            return np.zeros((n, nv, 0))
        q_rep = np.repeat(q, k, axis=0)  # sample-major: row n k + j is column j of sample n
        columns = np.swapaxes(X, 1, 2).reshape(n * k, nv)
        MX = self._run(True, q_rep, np.zeros_like(columns), columns)
        return np.swapaxes(MX.reshape(n, k, nv), 1, 2)


def _workspace_for(mech: Mechanism, motion: Motion, workspace: DynamicsWorkspace | None) -> DynamicsWorkspace:
    """The workspace to compute ``motion`` in (a fresh one for None), once both are checked against ``mech``."""
    model, na = mech.model, len(mech.actuated)
    if not isinstance(motion, Motion):
        raise ParameterError(f"motion must be a closedloop.Motion (see actuated_motion), got {type(motion).__name__}")
    if motion.q.shape[1] != model.nq or motion.v.shape[1] != model.nv or motion.G.shape[2] != na:
        raise ParameterError(
            f"the motion does not fit this mechanism: q, v, G have shapes {motion.q.shape}, {motion.v.shape}, "
            f"{motion.G.shape}, the mechanism needs (N, {model.nq}), (N, {model.nv}), (N, {model.nv}, {na})"
        )
    if workspace is None:
        return DynamicsWorkspace(mech)
    if workspace.mech is not mech:
        raise ParameterError("the workspace was built for another mechanism: build one with DynamicsWorkspace(mech)")
    return workspace


def _mode_inertia(workspace: DynamicsWorkspace, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """(M N, N^T M N) at the samples, shapes (N, nv, k), (N, k, k)."""
    N = motion.modes
    MN = workspace.mass_times(motion.q, N)
    return MN, np.swapaxes(N, 1, 2) @ MN


def generalized_inertia(mech: Mechanism, motion: Motion, *, workspace: DynamicsWorkspace | None = None) -> np.ndarray:
    """J-hat, the inertia the actuators see, at N samples, shape (N, na, na) [kg m^2, kg].

    G^T M G, less the internal modes' share (module docstring); symmetric.

    Args:
        mech: the mechanism.
        motion: the samples (only q, G and the modes are used).
        workspace: the pools to compute in (default: built for this call).

    Raises:
        ParameterError: when the motion or workspace does not fit the mechanism.
        SingularConfigurationError: when an internal mode carries no inertia.
    """
    workspace = _workspace_for(mech, motion, workspace)
    G = motion.G
    if motion.internal_modes:
        both = workspace.mass_times(motion.q, np.concatenate([G, motion.modes], axis=2))
        na = G.shape[2]
        MG, MN = both[:, :, :na], both[:, :, na:]
        N_T = np.swapaxes(motion.modes, 1, 2)
        NMG = N_T @ MG
        J_hat = np.swapaxes(G, 1, 2) @ MG - np.swapaxes(NMG, 1, 2) @ mode_solve(N_T @ MN, NMG)
    else:
        J_hat = np.swapaxes(G, 1, 2) @ workspace.mass_times(motion.q, G)
    return 0.5 * (J_hat + np.swapaxes(J_hat, 1, 2))  # exact in theory; remove rounding asymmetry

"""The motion of a closed-loop mechanism over N samples, solved once: what the batched dynamics take.

A :class:`Motion` holds the tree's q, v, a and the velocity basis G
(v = G theta_dot, J G = 0, S G = I) at N samples, with their times, and
optionally the internal-mode basis N (J N = 0, S N = 0) and the closure
Jacobian J. Kinematics builds it once; the dynamics read it, and never
re-solve an assembly.

:func:`actuated_motion` builds it for any mechanism from an actuator
trajectory theta(t):

- each sample is assembled by damped Newton from a first-order prediction
  of the previous one, q_k ~ q_{k-1} (+) dq with J_{k-1} dq = 0 and S dq = theta_k - theta_{k-1},
  which keeps the motion on one assembly branch;
- v = G theta_dot and a = G theta_ddot + a_0, where the passive part of a_0
  is the minimum-norm solution of J_p a_0p = -Jdot v;
- G, N and a_0 come from one factorisation per sample (one stacked SVD of
  the passive columns J_p, in ``actuation_bases``, and one solve of the
  positive definite J_p^T J_p + N_p N_p^T, see ``passive_normal_matrix``).

Internal modes (a rod spinning between two ball joints) are handled, not
refused: v keeps them at rest (G is minimum-norm), and their acceleration,
which no actuator chooses, is the one the dynamics dictates,

    N^T (M a + h) = 0,   so   a += N delta,   (N^T M N) delta = -N^T rnea(q, v, a),

with M from crba and rnea at each sample (a few microseconds beside the
assembly). The motion is then the tree's true motion when the modes start
at rest, and says so (``modes_resolved``): the batched dynamics need no
correction, which would cost k batched rnea columns per sample. A Motion
built elsewhere with modes but ``modes_resolved=False`` is corrected there. The 2-RRC/1-RRS's
``TreeMotion`` extends Motion with its legs, pose and working mode, all
from its closed form.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._assembly import assemble, project_configuration
from ._closures import actuation_bases, closure_drift, closure_jacobian
from ._errors import ClosureError, ParameterError, SingularConfigurationError
from ._forward import dense_inertia
from ._mechanism import Mechanism


@dataclasses.dataclass(frozen=True)
class Motion:
    """A mechanism's motion at N samples.

    Attributes:
        q: tree configurations on the closures, shape (N, nq).
        v: tree velocities, J v = 0, shape (N, nv).
        a: tree accelerations, J a + Jdot v = 0, shape (N, nv).
        G: velocity bases, v = G theta_dot, J G = 0, S G = I, shape (N, nv, na).
        t: the samples' times, shape (N,) [s], or None when not known.
        modes: internal-mode bases N (J N = 0, S N = 0), shape (N, nv, k);
            None when the mechanism has none (k = 0).
        modes_resolved: True when a's part along ``modes`` already obeys the
            modes' dynamics N^T (M a + h) = 0 (module docstring; it then
            depends on the model's gravity and inertias at build time).
        J: closure Jacobians in world axes, shape (N, m, nv), when the
            motion was built from them (None for a closed form); the
            reactions reuse them.
        residual: the largest closure residual of q along the samples
            [m, rad], or None when not measured (a closed form).
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    G: np.ndarray
    _: dataclasses.KW_ONLY
    t: np.ndarray | None = None
    modes: np.ndarray | None = None
    modes_resolved: bool = False
    J: np.ndarray | None = None
    residual: float | None = None

    def __post_init__(self):
        n, nv = self.v.shape if self.v.ndim == 2 else (-1, -1)
        checks = [
            ("q", self.q, 2, self.q.shape[1:] if self.q.ndim == 2 else None),
            ("v", self.v, 2, (nv,)),
            ("a", self.a, 2, (nv,)),
            ("G", self.G, 3, (nv,) + self.G.shape[2:]),
        ]
        checks += [(name, value, value.ndim, value.shape[1:]) for name, value in (("t", self.t), ("modes", self.modes), ("J", self.J)) if value is not None]
        for name, value, ndim, tail in checks:
            if value.ndim != ndim or len(value) != n or value.shape[1:] != tail:
                raise ParameterError(
                    f"Motion.{name} has shape {value.shape}; it must stack the same N = {n} samples as v {self.v.shape}"
                )

    @property
    def internal_modes(self) -> int:
        """k, the number of internal modes (0 without ``modes``)."""
        return 0 if self.modes is None else self.modes.shape[2]

    def __len__(self) -> int:
        return len(self.q)

    def _sliced(self, index) -> dict:
        """The per-sample fields at ``index``, for :meth:`__getitem__` (a subclass adds its own)."""
        fields = ("q", "v", "a", "G", "t", "modes", "J")
        return {name: None if getattr(self, name) is None else getattr(self, name)[index] for name in fields}

    def __getitem__(self, index):
        """The motion at some samples: a slice or an index array of the N (a batch, a chunk)."""
        if isinstance(index, (int, np.integer)):
            index = slice(index, index + 1 or None)  # keep the leading sample axis
        return dataclasses.replace(self, **self._sliced(index))


def _bad_shapes(mech: Mechanism, theta, theta_dot, theta_ddot) -> str | None:
    na = len(mech.actuated)
    if not theta.shape == theta_dot.shape == theta_ddot.shape or theta.ndim != 2 or theta.shape[1] != na or not len(theta):
        return f"theta, theta_dot and theta_ddot must all have shape (N, {na}) with N >= 1; got {theta.shape}, {theta_dot.shape}, {theta_ddot.shape}"
    if not (np.isfinite(theta).all() and np.isfinite(theta_dot).all() and np.isfinite(theta_ddot).all()):
        return "theta, theta_dot or theta_ddot contains NaN or infinity"
    return None


def passive_normal_matrix(mech: Mechanism, J: np.ndarray, modes: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(J_p, A) at N stacked samples: the passive columns and A = J_p^T J_p + N_p N_p^T, positive definite.

    N_p, the passive rows of the internal-mode basis, spans the null space of
    J_p, so A x = J_p^T b gives the minimum-norm least-squares solution of
    J_p x = b (the part of x along N_p is 0), and for g orthogonal to N_p,
    J_p A^-1 g is the minimum-norm solution of J_p^T lam = g. One stacked
    solve thus replaces a pseudo-inverse per sample.

    Args:
        mech: the mechanism.
        J: closure Jacobians, shape (N, m, nv).
        modes: internal-mode bases, shape (N, nv, k), or None: every internal mode
            must be in it, or A is singular.

    Returns:
        J_p (N, m, nv - na) and A (N, nv - na, nv - na).
    """
    J_p = J[:, :, mech.passive_v]
    A = np.swapaxes(J_p, 1, 2) @ J_p
    if modes is not None and modes.shape[2]:
        N_p = modes[:, mech.passive_v, :]
        A = A + N_p @ np.swapaxes(N_p, 1, 2)
    return J_p, A


def actuated_motion(mech: Mechanism, theta, theta_dot, theta_ddot, *, q_guess=None, t=None) -> Motion:
    """The motion of any mechanism along an actuator trajectory theta(t), with its rates and accelerations.

    Args:
        mech: the mechanism.
        theta, theta_dot, theta_ddot: actuator positions, rates and
            accelerations, shape (N, na) each [rad or m, /s, /s^2].
        q_guess: a configuration near the first sample's assembly branch,
            shape (nq,); default the model's neutral configuration.
        t: the samples' times, shape (N,) [s], kept in the result.

    Returns:
        The Motion, with its internal-mode bases, closure Jacobians and
        worst assembly residual (module docstring for the method).

    Raises:
        ParameterError: on wrong shapes or non-finite values.
        ClosureError: when a sample does not assemble (the message gives its index).
        SingularConfigurationError: when the closures lock the actuators, or
            the closure rank changes along the samples (a singularity).
    """
    try:
        theta, theta_dot, theta_ddot = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (theta, theta_dot, theta_ddot))
    except (TypeError, ValueError):
        raise ParameterError("theta, theta_dot and theta_ddot must be arrays of numbers") from None
    problem = _bad_shapes(mech, theta, theta_dot, theta_ddot)
    if problem:
        raise ParameterError(problem)
    times = None if t is None else np.atleast_1d(np.asarray(t, dtype=float))
    if times is not None and times.shape != (len(theta),):
        raise ParameterError(f"t must have shape ({len(theta)},), one time per sample; got {times.shape}")
    model, data = mech.model, mech.create_data()
    n, nv = len(theta), model.nv
    Q, J = np.empty((n, model.nq)), np.empty((n, mech.constraint_rows, nv))
    worst = 0.0
    for k in range(n):
        try:
            if k == 0:
                assembly = assemble(mech, theta[0], q_guess)
            else:
                # First-order prediction along the closures: dq_a = dtheta, J_p dq_p = -J_a dtheta.
                step = np.zeros(nv)
                step[mech.actuated_v] = theta[k] - theta[k - 1]
                step[mech.passive_v] = np.linalg.lstsq(J[k - 1][:, mech.passive_v], -J[k - 1] @ step, rcond=None)[0]
                start = pin.integrate(model, Q[k - 1], step)
                start[mech.actuated_q] = theta[k]
                assembly = project_configuration(mech, start, fixed_v=mech.actuated_v, data=data)
        except ClosureError as error:
            raise ClosureError(
                f"sample {k} (theta = {np.round(theta[k], 6).tolist()}): {error}", residual=error.residual, tolerance=error.tolerance
            ) from None
        Q[k] = assembly.q
        J[k] = closure_jacobian(mech, data, assembly.q)
        worst = max(worst, assembly.residual)
    G, N = actuation_bases(mech, J)
    V = np.einsum("nvj,nj->nv", G, theta_dot)
    drift = np.array([closure_drift(mech, data, q, v) for q, v in zip(Q, V)])
    modes = N if N.shape[2] else None
    J_p, normal = passive_normal_matrix(mech, J, modes)
    A = np.einsum("nvj,nj->nv", G, theta_ddot)
    A[:, mech.passive_v] -= np.linalg.solve(normal, np.swapaxes(J_p, 1, 2) @ drift[..., None])[..., 0]
    if modes is not None:
        _resolve_modes(mech, data, Q, V, A, modes)
    return Motion(Q, V, A, G, t=times, modes=modes, modes_resolved=modes is not None, J=J, residual=worst)


def _resolve_modes(mech: Mechanism, data: pin.Data, Q: np.ndarray, V: np.ndarray, A: np.ndarray, modes: np.ndarray) -> None:
    """A += N delta in place, sample by sample, so that N^T (M a + h) = 0 (module docstring)."""
    model = mech.model
    for q, v, a, N in zip(Q, V, A, modes):
        generalized = pin.rnea(model, data, q, v, a)
        MN = dense_inertia(model, data, q) @ N
        a += N @ mode_solve(N.T @ MN, -N.T @ generalized)


MODE_INERTIA_FLOOR = 1e-12
"""Inertia of an internal mode below which it counts as massless [kg m^2 or kg].

A massless mode (a rod of zero mass spinning between two ball joints) moves
no inertia and takes no force, so its acceleration acts on nothing: it gets
zero, the minimum-norm choice, instead of the rounding noise a solve of its
1e-20-sized N^T M N would return."""


def mode_solve(NMN: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """(N^T M N)^-1 rhs, stacked or not, over the modes that carry inertia; massless modes get 0 (MODE_INERTIA_FLOOR).

    Raises:
        SingularConfigurationError: when a massless mode is pushed (rhs along it
            is not negligible): its acceleration would be unbounded.
    """
    w, U = np.linalg.eigh(NMN)
    carried = w > MODE_INERTIA_FLOOR
    if carried.all():
        return np.linalg.solve(NMN, rhs)
    vector = rhs.ndim == NMN.ndim - 1
    projected = np.swapaxes(U, -1, -2) @ (rhs[..., None] if vector else rhs)
    pushed = np.abs(np.where(carried[..., None], 0.0, projected)).max(initial=0.0)
    if pushed > 1e-9 * max(1.0, float(np.abs(rhs).max(initial=0.0))):
        raise SingularConfigurationError(
            f"an internal mode carries no inertia (below {MODE_INERTIA_FLOOR:g}) yet a force of {pushed:.3g} acts along it: "
            "its acceleration is not determined"
        )
    inverse = np.where(carried, 1.0 / np.where(carried, w, 1.0), 0.0)
    solution = U @ (inverse[..., None] * projected)
    return solution[..., 0] if vector else solution

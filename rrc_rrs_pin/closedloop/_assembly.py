"""Assembly: the tree configuration that closes every loop, and consistent v and a.

Assembly solves r(q) = 0 (see _closures) with the actuated joints held at
theta, by damped Newton (Levenberg-Marquardt) on the passive joints:

    dq = argmin |J_f dq + r|^2 + lam |dq|^2,   |dq|_inf <= MAX_STEP,

where lam shrinks after a step that lowers |r| and grows after one that
does not. The damping and the step cap keep Newton from winding joints by
whole turns far from the start; the minimum-norm steps stay near q_guess.
At the end each revolute angle is wrapped to within pi of its value in q_guess.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from ._closures import closure_drift, closure_jacobian, closure_residual, rank_of_singular_values, residual_and_jacobian, velocity_basis
from ._errors import ClosureError, ParameterError
from ._mechanism import Mechanism

ASSEMBLY_TOLERANCE = 1e-12
"""Residual norm an assembly must reach [m, rad]: far below the 1e-10 acceptance bound."""

ASSEMBLY_ACCEPTANCE = 1e-10
"""The loosest residual an assembly may have [m, rad]: ``assemble(tol=...)`` above it is refused, since
the dynamics of a configuration further off the closures mean nothing (see _guards.STATE_TOLERANCE)."""

MAX_STEP = 0.5
"""Largest change of any coordinate in one Newton step [rad or m]."""

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}


@dataclasses.dataclass(frozen=True)
class Assembly:
    """A configuration on the closures.

    Attributes:
        q: the tree configuration, shape (nq,).
        residual: the closure residual norm reached [m, rad].
        iterations: Newton steps taken.
        conditioning: from :func:`assemble` only (NaN otherwise): the passive
            joints' closure Jacobian's smallest kept singular value over its
            largest at q [-]; near 0 at a direct singularity, where the
            actuators no longer fix the passive joints (and the velocity
            basis, the dynamics and the simulators refuse the state).
    """

    q: np.ndarray
    residual: float
    iterations: int
    conditioning: float = math.nan


def _worst_closure(mech: Mechanism, r: np.ndarray) -> str:
    start, worst, name = 0, -1.0, ""
    for closure in mech.closures:
        size = float(np.linalg.norm(r[start : start + closure.rows]))
        if size > worst:
            worst, name = size, closure.name
        start += closure.rows
    return f"closure '{name}' is {worst:.3g} apart"


def _newton(mech: Mechanism, q: np.ndarray, free: np.ndarray, tol: float, max_iter: int, data: pin.Data) -> tuple[np.ndarray, float, int, np.ndarray]:
    model = mech.model
    lam = 1e-8
    r, J = residual_and_jacobian(mech, data, q)
    norm = float(np.linalg.norm(r))
    iteration = 0
    while norm > tol and iteration < max_iter and np.isfinite(norm):
        iteration += 1
        Jf = J[:, free]
        scale = max(float(np.abs(Jf).max()), 1e-12)
        A = np.vstack([Jf, np.sqrt(lam) * scale * np.eye(len(free))])
        b = np.concatenate([-r, np.zeros(len(free))])
        step = np.linalg.lstsq(A, b, rcond=None)[0]
        biggest = float(np.abs(step).max())
        if biggest > MAX_STEP:
            step *= MAX_STEP / biggest
        dv = np.zeros(model.nv)
        dv[free] = step
        trial = pin.integrate(model, q, dv)
        r_trial = closure_residual(mech, data, trial)
        trial_norm = float(np.linalg.norm(r_trial))
        if trial_norm < norm:
            q, norm = trial, trial_norm
            r, J = residual_and_jacobian(mech, data, q)
            lam = max(lam / 10.0, 1e-16)
        else:
            lam *= 100.0
            if lam > 1e6:
                break
    return q, norm, iteration, r


def _wrap_revolutes(mech: Mechanism, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    q = q.copy()
    for joint in mech.model.joints[1:]:
        if joint.shortname() in _REVOLUTE:
            i = joint.idx_q
            if abs(q[i] - reference[i]) > np.pi:  # leave the others (and the held actuators) bit for bit
                q[i] = reference[i] + (q[i] - reference[i] + np.pi) % (2 * np.pi) - np.pi
    return q


def project_configuration(
    mech: Mechanism,
    q: np.ndarray,
    *,
    fixed_v: np.ndarray | None = None,
    tol: float = ASSEMBLY_TOLERANCE,
    max_iter: int = 50,
    data: pin.Data | None = None,
) -> Assembly:
    """Damped Newton onto the closures from ``q``, holding the velocity indices ``fixed_v``.

    Args:
        mech: the mechanism.
        q: the start, shape (nq,).
        fixed_v: velocity indices held fixed (e.g. mech.actuated_v); None moves every joint.
        tol: residual norm to reach [m, rad].
        max_iter: Newton step cap.
        data: a Pinocchio Data to work in (default: a fresh one).

    Raises:
        ClosureError: when the residual stays above ``tol``; the message names
            the residual, the worst closure and the likely cause.
    """
    data = mech.create_data() if data is None else data
    start = np.array(q, dtype=float)
    free = np.setdiff1d(np.arange(mech.model.nv), [] if fixed_v is None else fixed_v)
    q, norm, iterations, r = _newton(mech, start, free, tol, max_iter, data)
    if not norm <= tol:
        if fixed_v is None:
            cause = "the configuration is too far from any assembly (too large a step) or near a singularity"
        else:
            cause = "the held joints' values are probably outside the workspace, or the guess is far from an assembly or near a singularity"
        raise ClosureError(
            f"assembly failed: closure residual {norm:.3g} stayed above the tolerance {tol:.3g} after "
            f"{iterations} damped Newton steps ({_worst_closure(mech, r)}); {cause}",
            residual=norm,
            tolerance=tol,
        )
    return Assembly(_wrap_revolutes(mech, q, start), norm, iterations)


def assemble(mech: Mechanism, theta, q_guess=None, *, tol: float = ASSEMBLY_TOLERANCE, max_iter: int = 100) -> Assembly:
    """The tree configuration with the actuated joints at theta and every closure satisfied.

    Args:
        mech: the mechanism.
        theta: actuator positions, shape (na,) [rad or m].
        q_guess: a configuration near the wanted assembly branch, shape (nq,);
            default the model's neutral configuration. Its actuated entries
            are replaced by theta.
        tol: residual norm to reach [m, rad].
        max_iter: Newton step cap.

    Returns:
        The assembly nearest q_guess: .q (nq,), .residual, .iterations and
        .conditioning (near 0 at a direct singularity: see :class:`Assembly`).

    Raises:
        ParameterError: on a theta or q_guess of the wrong shape or not finite,
            or a ``tol`` that is not in (0, ASSEMBLY_ACCEPTANCE].
        ClosureError: when no assembly is reached (see :func:`project_configuration`).
    """
    model = mech.model
    if mech.base_joint is not None:
        raise ParameterError(f"'{mech.base_joint}' is a floating base: give its pose with closedloop.assemble_floating(mech, theta, base_pose)")
    if not (isinstance(tol, (int, float, np.floating)) and 0.0 < tol <= ASSEMBLY_ACCEPTANCE):
        raise ParameterError(
            f"assemble's tol = {tol!r} must be in (0, {ASSEMBLY_ACCEPTANCE:g}] m/rad: a looser residual is no assembly "
            "(project_configuration projects with any tolerance)"
        )
    try:
        theta = np.asarray(theta, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"theta must be {len(mech.actuated)} numbers for {', '.join(mech.actuated)}, got {theta!r}") from None
    if theta.shape != (len(mech.actuated),) or not np.all(np.isfinite(theta)):
        raise ParameterError(f"theta must be {len(mech.actuated)} finite values for {', '.join(mech.actuated)}, got {theta!r}")
    try:
        q0 = pin.neutral(model) if q_guess is None else np.array(q_guess, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"q_guess must be {model.nq} numbers, got {q_guess!r}") from None
    if q0.shape != (model.nq,) or not np.all(np.isfinite(q0)):
        raise ParameterError(f"q_guess must be {model.nq} finite values, got shape {q0.shape}")
    q0 = pin.normalize(model, q0)
    q0[mech.actuated_q] = theta
    assembly = project_configuration(mech, q0, fixed_v=mech.actuated_v, tol=tol, max_iter=max_iter)
    s = np.linalg.svd(closure_jacobian(mech, mech.create_data(), assembly.q)[:, mech.passive_v], compute_uv=False)
    rank = rank_of_singular_values(s)
    return dataclasses.replace(assembly, conditioning=float(s[rank - 1] / s[0]) if rank else 1.0)


def consistent_velocity(mech: Mechanism, data: pin.Data, q: np.ndarray, theta_dot) -> np.ndarray:
    """v = G theta_dot, shape (nv,): J v = 0, S v = theta_dot, internal modes at rest."""
    return velocity_basis(mech, closure_jacobian(mech, data, q)) @ np.asarray(theta_dot, dtype=float)


def consistent_acceleration(mech: Mechanism, data: pin.Data, q: np.ndarray, v: np.ndarray, theta_ddot) -> np.ndarray:
    """The tree acceleration a with S a = theta_ddot and J a + Jdot v = 0, shape (nv,).

    a = G theta_ddot + a_0, where a_0 has no actuated part and cancels the
    drift: J_p a_0p = -Jdot v, solved in least squares (exact on the closures;
    minimum-norm, so internal modes get no acceleration of their own here).
    """
    J = closure_jacobian(mech, data, q)
    G = velocity_basis(mech, J)
    drift = closure_drift(mech, data, q, v)
    a = G @ np.asarray(theta_ddot, dtype=float)
    a[mech.passive_v] -= np.linalg.lstsq(J[:, mech.passive_v], drift, rcond=None)[0]
    return a

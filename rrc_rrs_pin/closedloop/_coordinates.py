"""Reduced coordinates of a closed-loop mechanism: x of size n, with q(x), H = dq/dx and a0.

A set of coordinates is what the reduced simulator needs of a mechanism:

    q = configuration(x)          the tree configuration on the closures, (nq,)
    H = basis(x)                  the tree velocity v = H x_dot, (nv, n)
    a0 = bias(x, x_dot)           the tree acceleration at x_ddot = 0, (nv,)

so that a = H x_ddot + a0 meets the closures (J H = 0, J a0 + Jdot v = 0),
plus the actuation map S H (na, n): the actuators' rates are S H x_dot.
Any object with ``mech``, ``size``, ``create_data()`` and
``point(data, x, x_dot) -> Point`` is a set of coordinates; subclassing
:class:`Coordinates` adds the three one-call methods above. Like Pinocchio's
Model and Data, the coordinates do not change; the scratch space and the
warm start of an iterative ``configuration`` live in the data object, one
per thread or run.

:class:`ActuatedCoordinates` serves any mechanism, with x = the actuated
joints theta: q(theta) by warm-started assembly, H = the velocity basis,
a0 = ``consistent_acceleration`` at theta_ddot = 0. The 2-RRC/1-RRS supplies
its platform pose (x_p, z_p, gamma) in closed form instead
(``rrc_rrs_pin.rrc_rrs.reduced.PlatformCoordinates``).

Internal modes (a ball-jointed rod spinning about its own axis) are motions
that J and S leave free. They are handled by choosing, among the velocities
with J v = 0 and S v = theta_dot, the one with zero momentum in the modes,
N^T M v = 0:

    H = G - N (N^T M N)^-1 N^T M G,

with G the minimum-norm velocity basis and N the modes' basis. An
axisymmetric rod between two ball joints feels no torque about its axis, so
its axial momentum is conserved, and a motion started with none keeps none:
then this H is exact and the reduced equation is the mechanism's own.
(H^T M N = 0, so which a0 of the family a0 + N beta is used does not change
x_ddot.) The modes' configuration is whatever the assembly's minimum-norm
Newton steps leave, which such a rod's mass distribution does not see; only
that spin angle, and rounding, depend on the warm start.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._assembly import ASSEMBLY_TOLERANCE, project_configuration
from ._closures import (
    actuation_bases,
    closure_drift,
    closure_jacobian,
    numerical_rank,
    rank_of_singular_values,
    residual_and_jacobian,
)
from ._errors import ClosureError, ParameterError, SingularConfigurationError
from ._forward import dense_inertia
from ._mechanism import Mechanism

DIRECT_SINGULARITY_TOLERANCE = 1e-4
"""Smallest singular value of the passive closure Jacobian, relative to its largest, a start may have [-]:
below it the passive joints move 1e4 times faster than the actuators, and a damped assembly
stops about sqrt(its tolerance) = 1e-6 short of the singularity itself."""

NEAR_DIRECT_SINGULARITY = 1e-2
"""J_p's smallest singular value over its largest at the last good point below which a failed assembly is
reported as the direct singularity it almost surely is (the passive joints then move 100 times faster than
the actuators) [-]."""

NEWTON_STEPS = 6
"""Plain Newton steps tried from the predicted configuration before the damped assembly takes over."""


@dataclasses.dataclass(frozen=True)
class Point:
    """The tree's state at one reduced state (x, x_dot).

    Attributes:
        q: configuration, shape (nq,).
        v: velocity H x_dot, shape (nv,).
        H: dq/dx, shape (nv, n).
        a0: tree acceleration at x_ddot = 0, shape (nv,).
    """

    q: np.ndarray
    v: np.ndarray
    H: np.ndarray
    a0: np.ndarray


class Coordinates:
    """Base of a set of reduced coordinates (module docstring): the one-call methods over :meth:`point`.

    Attributes:
        mech: the mechanism.
        size: n, the number of coordinates.
        names: a name per coordinate, for messages.
    """

    mech: Mechanism
    size: int
    names: tuple[str, ...]

    def create_data(self):
        """The scratch space and warm start of one run (None when the coordinates need none)."""
        return None

    def point(self, data, x: np.ndarray, x_dot: np.ndarray) -> Point:
        """q, v, H and a0 at (x, x_dot); ``data`` from :meth:`create_data`."""
        raise NotImplementedError

    def configuration(self, x, data=None) -> np.ndarray:
        """q(x), shape (nq,)."""
        x = self.check(x, "x")
        return self.point(self.create_data() if data is None else data, x, np.zeros(self.size)).q

    def basis(self, x, data=None) -> np.ndarray:
        """H = dq/dx, shape (nv, n)."""
        x = self.check(x, "x")
        return self.point(self.create_data() if data is None else data, x, np.zeros(self.size)).H

    def bias(self, x, x_dot, data=None) -> np.ndarray:
        """a0, the tree acceleration at x_ddot = 0, shape (nv,)."""
        x, x_dot = self.check(x, "x"), self.check(x_dot, "x_dot")
        return self.point(self.create_data() if data is None else data, x, x_dot).a0

    def check_start(self, data, x: np.ndarray) -> None:
        """Raise SingularConfigurationError when x, just evaluated into ``data``, is at a direct singularity.

        The default checks nothing: the simulators also refuse a start whose
        reduced inertia H^T M H is singular.
        """

    def actuation(self, H: np.ndarray) -> np.ndarray:
        """S H, shape (na, n): the actuators' share of the basis (their rates are S H x_dot)."""
        return H[..., self.mech.actuated_v, :]

    def check(self, value, name: str) -> np.ndarray:
        """value as n finite floats; ParameterError naming the coordinates otherwise."""
        value = np.asarray(value, dtype=float)
        if value.shape != (self.size,) or not np.all(np.isfinite(value)):
            raise ParameterError(
                f"{name} must be {self.size} finite values ({', '.join(self.names)}), got {np.array2string(value, precision=6)}"
            )
        return value


@dataclasses.dataclass
class ActuatedData:
    """Scratch of :class:`ActuatedCoordinates` for one run: a Pinocchio Data and the warm start.

    Attributes:
        data: the Pinocchio Data the closure kinematics write into.
        x, q, H: the last assembled coordinates, configuration and basis (the warm start).
        x_dot, a0: the last point's rates and bias, for the prediction's second-order term.
        pinv: the last point's J_p^+, for the next assembly's Newton steps.
        conditioning: the last point's smallest kept singular value of J_p over its largest [-].
    """

    data: pin.Data
    x: np.ndarray
    q: np.ndarray
    H: np.ndarray | None = None
    x_dot: np.ndarray | None = None
    a0: np.ndarray | None = None
    pinv: np.ndarray | None = None
    conditioning: float = 1.0


class ActuatedCoordinates(Coordinates):
    """x = theta, the actuated joints' positions [rad or m]: a set of coordinates for any mechanism.

    q(theta) is the assembly nearest the warm start, predicted to second order
    along the last point's rates (:meth:`_prediction`) and corrected by Newton
    to ``tol``; H and a0 follow the module docstring.
    """

    def __init__(self, mech: Mechanism, q_reference, *, tol: float = ASSEMBLY_TOLERANCE):
        """Args:
            mech: the mechanism.
            q_reference: an assembled configuration on the wanted branch, shape (nq,);
                every run's warm start begins there.
            tol: the assembly's residual norm [m, rad].

        Raises:
            ParameterError: on a q_reference of the wrong shape or not finite.
        """
        q_reference = np.array(q_reference, dtype=float)
        if q_reference.shape != (mech.model.nq,) or not np.all(np.isfinite(q_reference)):
            raise ParameterError(f"q_reference must be {mech.model.nq} finite values, got shape {q_reference.shape}")
        self.mech, self.tol = mech, tol
        self.size, self.names = len(mech.actuated), tuple(mech.actuated)
        self.q_reference = q_reference
        J = closure_jacobian(mech, mech.create_data(), q_reference)
        J_p = J[:, mech.passive_v]
        self.rank = numerical_rank(J_p) if J_p.size else 0
        actuation_bases(mech, J)  # refuses locked actuators at once
        # The reference point (assembly, basis, J_p^+), every run's first warm start: a run's first assembly is a
        # chord step from it, as every later one is from the last point (not a fresh least-squares step each time).
        self._reference = ActuatedData(mech.create_data(), q_reference[mech.actuated_q].copy(), q_reference.copy())
        self.point(self._reference, self._reference.x.copy(), np.zeros(self.size))

    def create_data(self) -> ActuatedData:
        r = self._reference
        return ActuatedData(self.mech.create_data(), r.x.copy(), r.q.copy(), r.H.copy(), r.x_dot.copy(), r.a0.copy(), r.pinv.copy(),
                            r.conditioning)  # fmt: skip

    def _assemble(self, d: ActuatedData, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, J): Newton from the first-order prediction q_last (+) H_last (x - x_last), the damped assembly
        of ``project_configuration`` when it fails. Its steps use the last point's J_p^+ (a chord method:
        at a simulation's pace J_p hardly moves, and the factorisation is the stage's dearest call)."""
        model, passive = self.mech.model, self.mech.passive_v
        guess = d.q if d.H is None else pin.integrate(model, d.q, self._prediction(d, x))
        guess[self.mech.actuated_q] = x
        q, tol2 = guess, self.tol**2
        for _ in range(NEWTON_STEPS):
            r, J = residual_and_jacobian(self.mech, d.data, q)
            if r @ r <= tol2:
                return q, J
            dv = np.zeros(model.nv)
            dv[passive] = -(d.pinv @ r if d.pinv is not None else np.linalg.lstsq(J[:, passive], r, rcond=None)[0])
            q = pin.integrate(model, q, dv)
        q = project_configuration(self.mech, guess, fixed_v=self.mech.actuated_v, tol=self.tol, data=d.data).q
        return q, residual_and_jacobian(self.mech, d.data, q)[1]

    @staticmethod
    def _prediction(d: ActuatedData, x: np.ndarray) -> np.ndarray:
        """The tangent step from the last point to x: H dx + (tau^2 / 2) a0 with tau = (x_dot . dx) / |x_dot|^2.

        Along the last velocity, x = x_last + tau x_dot, q moves by tau H x_dot + tau^2 / 2 (dH/dt x_dot), and
        a0 is that second term's closure-consistent part (J_p^+ of the drift: no component along J_p's null
        space, which the Newton steps leave alone too). A simulation's next stage lies nearly along the last
        velocity, so the prediction lands within O(dx^3) there and the Newton steps have less to do
        (the compiled kernel predicts the same way, so that both routes stay equal to rounding).
        """
        dx = x - d.x
        step = d.H @ dx
        speed2 = float(d.x_dot @ d.x_dot)
        if speed2 > 0.0:
            step += 0.5 * (float(d.x_dot @ dx) / speed2) ** 2 * d.a0
        return step

    def point(self, data: ActuatedData, x: np.ndarray, x_dot: np.ndarray) -> Point:
        mech = self.mech
        try:
            q, J = self._assemble(data, x)
        except ClosureError as error:
            if data.H is None or data.conditioning >= NEAR_DIRECT_SINGULARITY:
                raise
            values = ", ".join(f"{n} = {v:.6g}" for n, v in zip(self.names, x))
            raise SingularConfigurationError(
                f"at ({values}) the mechanism cannot be assembled: the motion reaches a direct singularity (the passive "
                f"joints' closure Jacobian was down to {data.conditioning:.3g} of its largest singular value at the last "
                f"assembled point, where the actuators stop determining the motion); {error}"
            ) from error
        passive = mech.passive_v
        J_p = J[:, passive]
        U, s, Vt = np.linalg.svd(J_p)
        rank = rank_of_singular_values(s)
        if rank != self.rank:
            values = ", ".join(f"{n} = {v:.6g}" for n, v in zip(self.names, x))
            raise SingularConfigurationError(
                f"at ({values}) the passive joints' closure Jacobian has rank {rank}, not {self.rank} as at the reference: "
                f"a direct singularity, where the actuators do not determine the mechanism's motion"
            )
        pinv = Vt[:rank].T @ (U[:, :rank].T / s[:rank, None])  # J_p^+, (np, m)
        G = np.zeros((mech.model.nv, self.size))
        G[mech.actuated_v] = np.eye(self.size)
        G[passive] = -pinv @ J[:, mech.actuated_v]
        if rank < len(passive):  # internal modes: the zero-momentum basis (module docstring)
            N = np.zeros((mech.model.nv, len(passive) - rank))
            N[passive] = Vt[rank:].T
            M = dense_inertia(mech.model, data.data, q)
            MN = M @ N
            G = G - N @ np.linalg.solve(N.T @ MN, MN.T @ G)
        v = G @ x_dot
        a0 = np.zeros(mech.model.nv)  # consistent_acceleration at theta_ddot = 0, with the factorisation at hand
        a0[passive] = -pinv @ closure_drift(mech, data.data, q, v)
        data.x, data.q, data.H, data.pinv = x.copy(), q, G, pinv
        data.x_dot, data.a0 = np.array(x_dot, dtype=float), a0
        data.conditioning = float(s[rank - 1] / s[0]) if rank else 1.0
        return Point(q, v, G, a0)

    def check_start(self, data: ActuatedData, x: np.ndarray) -> None:
        """SingularConfigurationError when the last point's passive Jacobian is nearly rank-deficient (x at a direct singularity)."""
        if not data.conditioning >= DIRECT_SINGULARITY_TOLERANCE:
            values = ", ".join(f"{n} = {v:.6g}" for n, v in zip(self.names, x))
            raise SingularConfigurationError(
                f"the start ({values}) is at a direct singularity: the passive joints' closure Jacobian's smallest "
                f"singular value is {data.conditioning:.3g} of its largest, below {DIRECT_SINGULARITY_TOLERANCE:g}; start away from it"
            )

    def actuation(self, H: np.ndarray) -> np.ndarray:
        """S H = I: the coordinates are the actuators."""
        return np.broadcast_to(np.eye(self.size), H.shape[:-2] + (self.size, self.size))


__all__ = ["ActuatedCoordinates", "ActuatedData", "Coordinates", "Point"]

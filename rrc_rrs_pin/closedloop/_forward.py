"""Constrained forward dynamics: Pinocchio's lcaba, checked on every call, with an exact fallback.

lcaba solves the equations of motion (see _inverse) by proximal iterations
on the closure forces with a damping mu > 0, which redundant closure rows
need (mu = 0 gives NaN). Two things can go wrong, silently in Pinocchio:
- too large a mu converges slowly and stops at the iteration cap, wrong;
- too small a mu loses accuracy to rounding (about eps * sigma_max / mu, with
  sigma_max the largest eigenvalue of the Delassus matrix J M^-1 J^T).
No single mu suits every model: here mu is chosen by measurement, in a
visible step, :meth:`DynamicsSolver.calibrate` at a state the caller names
(``simulate`` calibrates at its start, ``forward_dynamics`` at the state it is
given, so that no result depends on what was computed before). Each candidate mu (relative to
sigma_max) is run there against the exact solution, and the one that meets
``MU_SELECTION_ACCURACY`` in the fewest iterations wins. If no candidate is accurate
enough, every call uses the exact solve below. Every later call reads
``ProximalSettings.iter``; a call that hits the cap, or returns a non-finite
a, is redone by the exact null-space solve of the KKT system:

    a = a_p + Z y,   J a_p = -Jdot v,   (Z^T M Z) y = Z^T (S^T tau - h - M a_p),

with Z an orthonormal basis of null(J). It needs no mu and handles redundant
rows and massless bodies alike, and it is a smooth function of the state
(lcaba's iteration count and fallback are not), which an error-controlled
integrator needs. With Baumgarte gains (Kp, Kd) it enforces
J a + Jdot v = -Kd J v - Kp r instead, r the closure residual.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pinocchio as pin

from ._guards import require_consistent_state
from ._closures import _items, _residual_of_placements, closure_drift, closure_jacobian, rank_of_singular_values
from ._errors import ForwardDynamicsError, ParameterError
from ._mechanism import Mechanism

log = logging.getLogger(__name__)

PROXIMAL_ACCURACY = 1e-12
"""Target accuracy of lcaba's proximal iterations."""

PROXIMAL_MAX_ITER = 40
"""Iteration cap of lcaba; a call that reaches it is redone exactly."""

MU_CANDIDATES = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
"""Candidate dampings, relative to the Delassus matrix's largest eigenvalue [-]."""

MU_SELECTION_ACCURACY = 1e-10
"""Relative error in a that the chosen mu must reach at the measuring state [-]."""

KKT_BALANCE_TOLERANCE = 1e-8
"""Relative equation-of-motion residual beyond which even the exact solve is refused [-]."""


def dense_inertia(model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """The whole mass matrix M(q): ``pin.crba`` fills only its upper triangle, this mirrors it (the one place that does)."""
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def kkt_acceleration(
    mech: Mechanism,
    data: pin.Data,
    q: np.ndarray,
    v: np.ndarray,
    tau_generalized: np.ndarray,
    *,
    baumgarte: tuple[float, float] | None = None,
) -> np.ndarray:
    """The exact constrained acceleration by the null-space KKT solve (module docstring), shape (nv,).

    Args:
        baumgarte: (Kp [1/s^2], Kd [1/s]) closure-error feedback, or None.

    Raises:
        ForwardDynamicsError: when the reduced inertia Z^T M Z is singular and
            the equations of motion cannot be met.
    """
    model = mech.model
    J = closure_jacobian(mech, data, q)
    gamma = closure_drift(mech, data, q, v)
    if baumgarte is not None:
        kp, kd = baumgarte
        gamma = gamma + kd * (J @ v) + kp * _residual_of_placements(_items(mech, data))  # closure_drift left the placements of q
    M = dense_inertia(model, data, q)
    h = pin.nonLinearEffects(model, data, q, v).copy()
    U, s, Vt = np.linalg.svd(J)
    rank = rank_of_singular_values(s)
    a_p = -Vt[:rank].T @ ((U[:, :rank].T @ gamma) / s[:rank])
    Z = Vt[rank:].T
    rhs = Z.T @ (tau_generalized - h - M @ a_p)
    y = np.linalg.lstsq(Z.T @ M @ Z, rhs, rcond=None)[0]
    a = a_p + Z @ y
    balance = float(np.abs(Z.T @ (M @ a + h - tau_generalized)).max(initial=0.0))
    scale = max(1.0, float(np.abs(tau_generalized).max()), float(np.abs(h).max()))
    if not math.isfinite(balance):
        raise ForwardDynamicsError("the state or the torques are not finite", residual=math.inf)
    if not balance <= KKT_BALANCE_TOLERANCE * scale:
        raise ForwardDynamicsError(
            f"no acceleration meets the equations of motion here (residual {balance:.3g} N m): the reduced "
            "inertia is singular, e.g. a free motion of massless bodies",
            residual=balance,
        )
    return a


class DynamicsSolver:
    """Workspace for repeated constrained forward dynamics of one mechanism.

    Holds the Datas, the constraint datas and the proximal settings, so that
    a simulation loop allocates nothing per call (except where a pin 4.1
    fault needs a fresh Data, see ``__init__``).
    """

    def __init__(
        self,
        mech: Mechanism,
        mu: float | None = None,
        baumgarte: tuple[float, float] | None = None,
        *,
        calibrate_at: tuple | None = None,
    ):
        """Args:
            mech: the mechanism.
            mu: proximal damping, > 0 [same units as the Delassus matrix];
                None: measured by :meth:`calibrate`, which lcaba needs first.
            calibrate_at: (q, v, tau) to calibrate at now, when mu is None.
            baumgarte: (Kp [1/s^2], Kd [1/s]) closure-error feedback for
                :meth:`constraint_dynamics`; lcaba in pin 4.1 ignores these gains.
        """
        if mu is not None and not mu > 0:
            raise ParameterError(f"proximal mu must be > 0 (redundant closure rows need it), got {mu!r}")
        self.mech = mech
        self.mu = mu
        self.cmodels = mech.constraint_models
        if baumgarte is not None:
            kp, kd = baumgarte
            if not (kp >= 0 and kd >= 0):
                raise ParameterError(f"Baumgarte gains must be >= 0, got Kp={kp!r}, Kd={kd!r}")
            copies = []
            for cm in mech.constraint_models:
                copy = pin.RigidConstraintModel(
                    cm.type, mech.model, cm.joint1_id, cm.joint1_placement, cm.joint2_id, cm.joint2_placement, cm.reference_frame
                )
                copy.m_baumgarte_parameters.Kp, copy.m_baumgarte_parameters.Kd = float(kp), float(kd)
                copies.append(copy)
            self.cmodels = pin.StdVec_RigidConstraintModel(copies)
        self.cdatas = mech.create_constraint_datas()
        self._renew_data()
        self.settings = pin.ProximalSettings(PROXIMAL_ACCURACY, 1.0 if mu is None else mu, PROXIMAL_MAX_ITER)
        self._S_T = mech.selection.T
        self._kkt_data = mech.create_data()
        self._cd_data = self._cd_cdatas = None
        self.fallbacks = 0
        # Set when no mu is accurate enough, or lcaba cannot hold a closure (a partial kind): then every call is the exact solve.
        self.exact = mech.partial_closures
        # pin 4.1's lcaba, reusing one Data, alternates between right and wrong
        # accelerations when a closure is attached to the universe (seen on a
        # welded xArm7: 4e-12, then 26 rad/s^2 off, then 4e-12 ...). A fresh
        # Data per call is right every time; closures between two moving
        # bodies do not show the fault.
        self._fresh_data = mech.attached_to_world
        if mu is None and calibrate_at is not None:
            self.calibrate(*calibrate_at)

    @property
    def calibrated(self) -> bool:
        """True once lcaba has a damping: given, measured, or not needed (every call exact)."""
        return self.mu is not None or self.exact

    def calibrate(self, q, v, tau) -> float | None:
        """Measure lcaba's damping at the state (q, v) under actuator torques tau, and keep it.

        Each candidate of ``MU_CANDIDATES`` is run there against the exact KKT
        solve; the one that reaches ``MU_SELECTION_ACCURACY`` in the fewest
        iterations wins. When none does, every later call is the exact solve
        (``exact`` becomes True) and None is returned.

        Returns:
            The chosen mu, or None when every call will be exact.
        """
        q, v, tau = (np.asarray(x, dtype=float) for x in (q, v, tau))
        if not self.exact:
            self.mu = self._choose_mu(q, v, self._S_T @ tau)
        return None if self.exact else self.mu

    def _require_calibration(self) -> None:
        if not self.calibrated:
            raise ParameterError(
                "this DynamicsSolver has no lcaba damping yet: pass mu=..., or call calibrate(q, v, tau) at a representative state first"
            )

    def generalized_torque(self, tau: np.ndarray) -> np.ndarray:
        """S^T tau, shape (nv,)."""
        return self._S_T @ tau

    def _renew_data(self) -> None:
        self.data = self.mech.create_data()
        pin.computeJointMinimalOrdering(self.mech.model, self.data, self.mech.constraint_models)

    def _lcaba(self, q, v, tau_generalized, mu):
        if self._fresh_data:
            self._renew_data()
        if self.settings.mu != mu:  # its mu is read-only
            self.settings = pin.ProximalSettings(PROXIMAL_ACCURACY, mu, PROXIMAL_MAX_ITER)
        a = pin.lcaba(self.mech.model, self.data, q, v, tau_generalized, self.mech.constraint_models, self.cdatas, self.settings)
        if self.settings.iter >= PROXIMAL_MAX_ITER:
            # Measured in pin 4.1: after a call stops at the cap, every later
            # call on the same Data is wrong (2e-3 off on the 2-RRC/1-RRS at a
            # mu that is right on a fresh Data). Start again from a fresh one.
            self._renew_data()
        return a

    def _choose_mu(self, q, v, tau_generalized) -> float:
        """The candidate mu that reaches MU_SELECTION_ACCURACY at this state in the fewest iterations."""
        reference = kkt_acceleration(self.mech, self._kkt_data, q, v, tau_generalized)
        D = pin.computeDelassusMatrix(self.mech.model, self.mech.create_data(), q, self.mech.constraint_models, self.mech.create_constraint_datas(), 0.0)
        sigma = float(np.abs(np.linalg.eigvalsh(0.5 * (D + D.T))).max()) if np.isfinite(D).all() else 1.0
        scale = max(1.0, float(np.abs(reference).max()))
        trials = []
        for relative in MU_CANDIDATES:
            mu = relative * sigma
            a = self._lcaba(q, v, tau_generalized, mu)
            error = float(np.abs(a - reference).max()) / scale if math.isfinite(float(np.sum(a))) else math.inf
            converged = self.settings.iter < PROXIMAL_MAX_ITER
            trials.append((not (converged and error <= MU_SELECTION_ACCURACY), self.settings.iter, error, mu))
        trials.sort(key=lambda t: (t[0], t[1] if not t[0] else t[2]))
        failed, iterations, error, mu = trials[0]
        if failed:
            # No damping is accurate here (widely spread inertias, e.g. rods
            # whose spin inertia is 1e-6 of the rest): every call is solved exactly.
            self.exact = True
            log.info("no lcaba damping reaches %.0e here (best %.2g at mu = %.3g): using the exact KKT solve", MU_SELECTION_ACCURACY, error, mu)
        else:
            log.debug("lcaba mu = %.3g (%d iterations, error %.2g; sigma_max %.3g)", mu, iterations, error, sigma)
        return mu

    def kkt(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, *, baumgarte: tuple[float, float] | None = None) -> np.ndarray:
        """Tree acceleration a, shape (nv,), by the exact KKT solve (see :func:`kkt_acceleration`)."""
        return kkt_acceleration(self.mech, self._kkt_data, q, v, self._S_T @ tau, baumgarte=baumgarte)

    def lcaba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Tree acceleration a, shape (nv,), under actuator torques tau: lcaba, or the exact solve if it fails.

        Raises:
            ForwardDynamicsError: when neither lcaba nor the exact solve gives a trustworthy a.
        """
        tau_generalized = self._S_T @ tau
        self._require_calibration()
        if self.exact:
            return kkt_acceleration(self.mech, self._kkt_data, q, v, tau_generalized)
        a = self._lcaba(q, v, tau_generalized, self.mu)
        # A cheap check: one sum is non-finite if any entry is.
        if self.settings.iter < PROXIMAL_MAX_ITER and math.isfinite(float(np.sum(a))):
            return a
        self.fallbacks += 1
        log.debug("lcaba stopped after %d iterations (residual %.3g); exact solve instead", self.settings.iter, self.settings.absolute_residual)
        return kkt_acceleration(self.mech, self._kkt_data, q, v, tau_generalized)

    def constraint_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Tree acceleration a by Pinocchio's constraintDynamics, which honours the Baumgarte gains.

        It runs on a Data of its own: sharing lcaba's, whose joint ordering
        computeJointMinimalOrdering set, gives wrong accelerations. It needs a
        non-singular M (massless bodies make it NaN).
        """
        if self.mech.partial_closures:
            raise ParameterError("constraintDynamics cannot hold a partial closure (hinge, cylinder, planar, distance): stabilise by projection")
        if self._cd_data is None:
            self._cd_data = self.mech.create_data()
            self._cd_cdatas = pin.StdVec_RigidConstraintData([cm.createData() for cm in self.cmodels])
            pin.initConstraintDynamics(self.mech.model, self._cd_data, self.cmodels, self._cd_cdatas)
        if self.mu is None:  # constraintDynamics has no exact route of its own: it needs a damping
            raise ParameterError("constraint_dynamics needs a damping: pass mu=..., or calibrate(q, v, tau) first")
        if self.settings.mu != self.mu:
            self.settings = pin.ProximalSettings(PROXIMAL_ACCURACY, self.mu, PROXIMAL_MAX_ITER)
        a = pin.constraintDynamics(self.mech.model, self._cd_data, q, v, self._S_T @ tau, self.cmodels, self._cd_cdatas, self.settings)
        if not math.isfinite(float(np.sum(a))):
            raise ForwardDynamicsError("constraintDynamics returned a non-finite acceleration (singular mass matrix?)", residual=math.inf)
        return a.copy()


@dataclasses.dataclass(frozen=True)
class ForwardDynamics:
    """Constrained forward dynamics of one state.

    Attributes:
        a: tree acceleration, shape (nv,).
        theta_ddot: actuator accelerations S a, shape (na,).
        reactions: minimum-norm closure reactions lam, shape (m,), world axes.
        mu: the proximal damping lcaba used.
        exact: True when the exact KKT solve gave a (no damping is accurate
            on this mechanism, or lcaba stopped at its cap on this call).
    """

    a: np.ndarray
    theta_ddot: np.ndarray
    reactions: np.ndarray
    mu: float
    exact: bool


def forward_dynamics(mech: Mechanism, q, v, tau, *, mu: float | None = None) -> ForwardDynamics:
    """The tree acceleration a from the state (q, v) and actuator torques tau.

    Args:
        mech: the mechanism.
        q: a configuration on the closures, shape (nq,).
        v: a velocity with J v = 0, shape (nv,).
        tau: actuator torques, shape (na,) [N m or N].
        mu: lcaba's damping; None measures it at this state (see DynamicsSolver.calibrate).

    Raises:
        ParameterError: on wrong shapes or non-finite values.
        ForwardDynamicsError: when no trustworthy a exists.
    """
    model = mech.model
    q, v, tau = (np.asarray(x, dtype=float) for x in (q, v, tau))
    if q.shape != (model.nq,) or v.shape != (model.nv,) or tau.shape != (len(mech.actuated),):
        raise ParameterError(f"q, v, tau must have shapes ({model.nq},), ({model.nv},), ({len(mech.actuated)},); got {q.shape}, {v.shape}, {tau.shape}")
    if not (np.isfinite(q).all() and np.isfinite(v).all() and np.isfinite(tau).all()):
        raise ParameterError("q, v or tau contains NaN or infinity")
    require_consistent_state(mech, q, v, what="forward_dynamics")
    # mu None: calibrated at this very state, so that the answer depends on the state alone.
    solver = DynamicsSolver(mech, mu, calibrate_at=(q, v, tau) if mu is None else None)
    fallbacks = solver.fallbacks
    a = solver.lcaba(q, v, tau).copy()
    data = mech.create_data()
    residual = pin.rnea(model, data, q, v, a).copy() - solver.generalized_torque(tau)
    lam = np.linalg.lstsq(closure_jacobian(mech, data, q).T, residual, rcond=None)[0]
    return ForwardDynamics(a, a[mech.actuated_v], lam, solver.mu, solver.exact or solver.fallbacks > fallbacks)

"""An independent reference motion: SciPy's DOP853 on the exact KKT ODE of MuJoCo's own dynamics.

The state is Pinocchio's (q, v), so that it compares joint by joint with
the simulator; nothing else from Pinocchio or the package enters. The
accelerations are ``MujocoReference.forward`` (MuJoCo's M, bias, site
Jacobians and their derivatives, closed by a least-squares KKT solve), and
a ball joint's quaternion (x, y, z, w) moves by q_dot = q (x) (omega / 2, 0),
omega its local angular velocity, renormalised when read. There is no
projection: at rtol 1e-11 the closures drift by far less than the
simulator's tolerances over a second.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from .mujoco_reference import MujocoReference

RTOL, ATOL = 1e-11, 1e-12
"""The reference's tolerances: the acceptance bound of issue 14 (rtol 1e-11)."""


def _quaternion_rate(quat: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """d/dt of a unit quaternion (x, y, z, w) turning at local angular velocity omega."""
    x, y, z, w = quat
    return 0.5 * np.array(
        [
            w * omega[0] + y * omega[2] - z * omega[1],
            w * omega[1] + z * omega[0] - x * omega[2],
            w * omega[2] + x * omega[1] - y * omega[0],
            -x * omega[0] - y * omega[1] - z * omega[2],
        ]
    )


class ReferenceMotion:
    """The reference solution of a passive (or torque-law) motion, with dense output."""

    def __init__(self, reference: MujocoReference, pin_model, q0, v0, duration: float, law=None, events=None):
        """Args:
            reference: the MuJoCo twin (its forward dynamics).
            pin_model: the Pinocchio model, only for the joints' q and v layout.
            q0, v0: the start, Pinocchio's layout.
            duration: [s].
            law: tau = law(t, q, v), default zero.
            events: SciPy event functions g(t, y), passed through.
        """
        self.nq, self.nv = pin_model.nq, pin_model.nv
        self.balls = [(j.idx_q, j.idx_v) for j in pin_model.joints[1:] if j.shortname() == "JointModelSpherical"]
        self.plain = [(j.idx_q, j.idx_v) for j in pin_model.joints[1:] if j.nq == j.nv == 1]
        self.reference = reference
        na = len(reference.actuated_dofs)
        self.law = law or (lambda t, q, v: np.zeros(na))
        self.evaluations = 0
        self.solution = solve_ivp(
            self._rate, (0.0, duration), np.concatenate([q0, v0]), method="DOP853", rtol=RTOL, atol=ATOL,
            dense_output=True, events=events,
        )  # fmt: skip
        if self.solution.status < 0:
            raise RuntimeError(f"the reference integration failed: {self.solution.message}")

    def _split(self, y):
        q, v = y[: self.nq].copy(), y[self.nq :]
        for iq, _ in self.balls:
            q[iq : iq + 4] /= np.linalg.norm(q[iq : iq + 4])
        return q, v

    def _rate(self, t, y):
        self.evaluations += 1
        q, v = self._split(y)
        qdot = np.zeros(self.nq)
        for iq, iv in self.balls:
            qdot[iq : iq + 4] = _quaternion_rate(q[iq : iq + 4], v[iv : iv + 3])
        for iq, iv in self.plain:
            qdot[iq] = v[iv]
        return np.concatenate([qdot, self.reference.forward(q, v, self.law(t, q, v))])

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) at time t."""
        return self._split(self.solution.sol(t))

"""Singularities as events of a simulation: watched at every step, located in time, then stop or pass.

Two measures of the closure Jacobian J = [J_a | J_p] (actuated and passive
columns), both relative, in [0, 1]:

- **direct**: the passive Jacobian with the actuators held, J_p, loses rank.
  Its internal modes (rod spins, see ``_closures.internal_modes``) make it
  rank-deficient everywhere, so the measure is s_r / s_1, r the rank of J_p
  at the start: the smallest of the singular values that were nonzero.
  Near zero the actuators no longer hold the passive joints.
- **inverse**: the actuated map loses rank: with Z an orthonormal basis of
  null(J) (every motion the closures allow), the actuator rates S Z cover
  fewer than na directions. The measure is the na-th singular value of
  S Z. Near zero some actuator rate is no longer possible (the closures
  lock the actuators, e.g. a four-bar driven by its rocker at a dead point).

A direct singularity where J keeps its rank also drops the actuated map;
it is reported as direct. A measure below ``tolerance`` at a step's end is
an event. A passage through a direct singularity is often far shorter
than a step (a five-bar's distal links swing through alignment in
microseconds), so each step is also checked for a sign change of
det(U^T J_p V), U and V the leading singular vectors of J_p at the step's
start (there the determinant is the product of the singular values, > 0).
Either event is located in time by bisection on the integrator's dense
output.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ._closures import closure_jacobian, numerical_rank, rank_of_singular_values, velocity_owners
from ._errors import SingularConfigurationError
from ._mechanism import Mechanism
from ._simplify import gimbal_measures

SINGULARITY_TOLERANCE = 1e-3
"""Relative singular value below which a simulation meets a singularity [-]: about 2 mrad from
alignment for a planar pair of links of similar lengths."""

GIMBAL_TOLERANCE = 0.1
"""Smallest singular value of a three-revolute ball's unit axes that is an event [-]: about 6 degrees
from gimbal lock, where its joint rates are already ten times the body's angular velocity."""

SINGULARITY_POLICIES = ("continue", "stop")

LOCATION_ITERATIONS = 40
"""Bisection steps that locate a crossing: the step length / 2^40 [s]."""

SHARE = 0.3
"""A joint takes part in a singular direction when its share of it exceeds this [-]."""


@dataclasses.dataclass(frozen=True)
class SingularityEvent:
    """A simulation's pass below the singularity tolerance.

    Attributes:
        kind: "direct", "inverse" or "gimbal" (three revolutes as a ball, see _simplify).
        time: when the measure crossed the tolerance [s].
        singular_value: the relative measure there (the smallest reached, for a stop) [-].
        joints: the joints of the singular direction.
    """

    kind: str
    time: float
    singular_value: float
    joints: tuple[str, ...]

    def __str__(self) -> str:
        what = {
            "direct": "the passive Jacobian with the actuators held",
            "inverse": "the actuated map (actuator rates of the motions the closures allow)",
            "gimbal": "the matrix of the three unit axes of revolutes that act as a ball",
        }[self.kind]
        text = (
            f"{self.kind} singularity at t = {self.time:.6g} s: {what} has relative smallest singular value "
            f"{self.singular_value:.3g}, along {', '.join(self.joints)}"
        )
        if self.kind == "gimbal":
            text += "; load_mechanism(..., merge_ball_joints=True) makes them one spherical joint, which has no gimbal lock"
        return text


class SingularityError(SingularConfigurationError):
    """A simulation reached a singularity; ``event`` says which, when and where."""

    event: SingularityEvent

    def __init__(self, message: str, *, event: SingularityEvent):
        super().__init__(message)
        self.event = event


Measure = Callable[[np.ndarray], tuple[float, tuple[str, ...]]]
"""(relative singular value, joints of its direction) = measure(q)."""


def _joints(owners: list[str], indices: np.ndarray, direction: np.ndarray) -> tuple[str, ...]:
    share = np.abs(direction) / max(float(np.abs(direction).max()), 1e-300)
    return tuple(dict.fromkeys(owners[i] for i, s in zip(indices, share) if s > SHARE))


class SingularityWatch:
    """The direct and inverse measures of one mechanism, and the gimbal lock of each three-revolute ball.

    Measures are keyed by kind ("direct", "inverse") or "gimbal <joint>"; the
    kind of a key is its first word.
    """

    def __init__(self, mech: Mechanism, q0: np.ndarray, extra: dict[str, Measure] | None = None):
        """Args:
            mech: the mechanism.
            q0: the start (it fixes the passive Jacobian's rank, internal modes aside).
            extra: more measures by key; default the gimbal locks (``_simplify.gimbal_measures``).
        """
        self.mech = mech
        self.data = mech.create_data()
        self.owners = velocity_owners(mech.model)
        J = closure_jacobian(mech, self.data, q0)
        self.direct_rank = numerical_rank(J[:, mech.passive_v])
        self.extra = gimbal_measures(mech) if extra is None else dict(extra)
        self._last = None

    @staticmethod
    def tolerance_of(key: str, tolerance: float) -> float:
        """The event threshold of a measure: GIMBAL_TOLERANCE for gimbal locks, else ``tolerance``."""
        return GIMBAL_TOLERANCE if key.startswith("gimbal") else tolerance

    def _direct_and_inverse(self, q: np.ndarray) -> dict[str, tuple[float, tuple[str, ...]]]:
        mech = self.mech
        J, _, _, s, Vt = self._passive(q)
        out = {}
        if self.direct_rank:
            r = self.direct_rank - 1
            out["direct"] = (float(s[r] / s[0]), _joints(self.owners, mech.passive_v, Vt[r]))
        _, s, Vt = np.linalg.svd(J)
        rank = rank_of_singular_values(s)
        SZ = Vt[rank:][:, mech.actuated_v].T  # (na, nv - rank)
        na = len(mech.actuated_v)
        if na:
            U, s_act, _ = np.linalg.svd(SZ)
            value = float(s_act[na - 1]) if len(s_act) >= na else 0.0
            out["inverse"] = (value, _joints(self.owners, mech.actuated_v, U[:, na - 1]))
        return out

    def _passive(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(J, J_p, U, s, Vt) at q, the last one cached: a step's end is measured, tested and anchored at once."""
        if self._last is None or not np.array_equal(self._last[0], q):
            J = closure_jacobian(self.mech, self.data, q)
            J_p = J[:, self.mech.passive_v]
            U, s, Vt = np.linalg.svd(J_p)
            self._last = (q.copy(), J, J_p, U, s, Vt)
        return self._last[1:]

    def anchor(self, q: np.ndarray) -> None:
        """Take J_p's leading singular vectors at q as the frame of :meth:`direct_determinant`."""
        _, _, U, _, Vt = self._passive(q)
        self._U, self._V = U[:, : self.direct_rank], Vt[: self.direct_rank].T

    def direct_determinant(self, q: np.ndarray) -> float:
        """det(U^T J_p(q) V) in the anchored frame: > 0 near the anchor, < 0 past a direct singularity."""
        if not self.direct_rank:
            return 1.0
        return float(np.linalg.det(self._U.T @ self._passive(q)[1] @ self._V))

    def measures(self, q: np.ndarray) -> dict[str, tuple[float, tuple[str, ...]]]:
        """Every measure at q: kind -> (relative singular value, joints)."""
        out = self._direct_and_inverse(q)
        for kind, measure in self.extra.items():
            out[kind] = measure(q)
        return out



def locate(below: Callable[[float], bool], iterations: int = LOCATION_ITERATIONS) -> float:
    """The fraction s in (0, 1] of a step where ``below(s)`` first turns True, by bisection (below(0) False, below(1) True)."""
    low, high = 0.0, 1.0
    for _ in range(iterations):
        middle = 0.5 * (low + high)
        if below(middle):
            high = middle
        else:
            low = middle
    return high

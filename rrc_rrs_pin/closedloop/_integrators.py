"""Runge-Kutta steps over a Butcher tableau, on a vector space or a manifold.

Every loop of the toolkit (the constrained tree simulator, the reduced
simulator, the batched rollouts) steps through :func:`rk_step`, so that a
method is data (a :class:`Tableau`) and not a hand-unrolled loop.

A state is advanced by explicit stages::

    k_i = rate(t + c_i h, y (+) h sum_j a_ij k_j)
    y_next = y (+) h sum_i b_i k_i

where ``(+)`` is ``retract`` (plain addition by default; ``pin.integrate``
on a configuration manifold). On a Lie group whose rates live in the
tangent space at the stage point, ``pullback(y, delta, k)`` maps a stage
rate back to the tangent space at ``y`` (Runge-Kutta-Munthe-Kaas), which
keeps the method's order. An embedded pair (``b_error`` set) also returns
the local error estimate ``h sum_i (b_i - b*_i) k_i``, which
:func:`error_ratio` and :func:`next_step` turn into step-size control;
a tableau with a continuous extension (``dense`` set) gives states inside
the step by :func:`dense_increment`: y(t + s h) = y (+) h sum_i b_i(s) k_i.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

Rate = Callable[[float, np.ndarray], np.ndarray]
"""k = rate(t, y): the state's time derivative (a tangent vector at y)."""

Retract = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""y' = retract(y, delta): move y along the tangent vector delta."""

Pullback = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""k0 = pullback(y, delta, k): a rate at retract(y, delta) expressed at y."""


@dataclasses.dataclass(frozen=True, eq=False)
class Tableau:
    """An explicit Runge-Kutta method.

    Attributes:
        name: its usual name.
        a: the stage coefficients, strictly lower triangular, shape (s, s).
        b: the weights of the propagated solution, shape (s,).
        c: the stage times, shape (s,).
        order: the order of the propagated solution.
        b_error: b - b_hat of an embedded pair, shape (s,), or None.
        fsal: True when the last stage is the next step's first (first same as last).
        dense: the continuous extension, b_i(s) = sum_j dense[i, j] s^(j+1),
            shape (s, p), or None.
    """

    name: str
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    order: int
    b_error: np.ndarray | None = None
    fsal: bool = False
    dense: np.ndarray | None = None

    @property
    def stages(self) -> int:
        return len(self.b)

    @property
    def embedded(self) -> bool:
        return self.b_error is not None


def _tableau(name, a, b, c, order, b_hat=None, fsal=False, dense=None) -> Tableau:
    a, b, c = np.array(a, dtype=float), np.array(b, dtype=float), np.array(c, dtype=float)
    error = None if b_hat is None else b - np.array(b_hat, dtype=float)
    return Tableau(name, a, b, c, order, error, fsal, None if dense is None else np.array(dense, dtype=float))


EULER = _tableau("euler", [[0.0]], [1.0], [0.0], 1)
"""Explicit (forward) Euler."""

RK4 = _tableau(
    "rk4",
    [[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
    [1 / 6, 1 / 3, 1 / 3, 1 / 6],
    [0, 0.5, 0.5, 1],
    4,
)
"""The classical fourth-order method."""

DOPRI5 = _tableau(
    "dopri5",
    [
        [0, 0, 0, 0, 0, 0, 0],
        [1 / 5, 0, 0, 0, 0, 0, 0],
        [3 / 40, 9 / 40, 0, 0, 0, 0, 0],
        [44 / 45, -56 / 15, 32 / 9, 0, 0, 0, 0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0, 0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0, 0],
        [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0],
    ],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0],
    [0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1, 1],
    5,
    b_hat=[5179 / 57600, 0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40],
    fsal=True,
    # Dormand and Prince's fourth-order continuous extension (Hairer, Norsett and
    # Wanner, Solving ODEs I, II.6; the coefficients SciPy's RK45 uses): b_i(1) = b_i.
    dense=[
        [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0, 0, 0, 0],
        [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
        [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
        [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
        [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ],
)
"""Dormand-Prince 5(4): fifth-order solution, fourth-order embedded error estimate, FSAL, dense output."""

# The low-order classics, with the textbook coefficients (Hairer, Norsett and Wanner, Solving
# Ordinary Differential Equations I, 2nd ed., Section II.1; Butcher, Numerical Methods for Ordinary
# Differential Equations, 3rd ed., Section 23): fewer stages per step than RK4, for a fixed step
# that does not need fourth order to meet its accuracy.
MIDPOINT = _tableau("midpoint", [[0, 0], [0.5, 0]], [0, 1], [0, 0.5], 2)
"""The explicit midpoint rule (Runge's second-order method): 2 stages."""

HEUN2 = _tableau("heun2", [[0, 0], [1, 0]], [0.5, 0.5], [0, 1], 2)
"""Heun's second-order method (the explicit trapezoidal rule): 2 stages."""

RK3 = _tableau("rk3", [[0, 0, 0], [0.5, 0, 0], [-1, 2, 0]], [1 / 6, 2 / 3, 1 / 6], [0, 0.5, 1], 3)
"""Kutta's third-order method: 3 stages."""

TABLEAUS = {t.name: t for t in (EULER, MIDPOINT, HEUN2, RK3, RK4, DOPRI5)}
"""Every tableau by name."""


def _add(y: np.ndarray, delta: np.ndarray) -> np.ndarray:
    return y + delta


@dataclasses.dataclass(frozen=True)
class Step:
    """One Runge-Kutta step.

    Attributes:
        y: the state at t + h.
        error: the embedded local error estimate (a tangent vector at y0), or None.
        rates: the stage rates k_i, shape (s, n), all expressed at y0.
    """

    y: np.ndarray
    error: np.ndarray | None
    rates: np.ndarray


def rk_step(
    tableau: Tableau,
    rate: Rate,
    t: float,
    y: np.ndarray,
    h: float,
    *,
    retract: Retract = _add,
    pullback: Pullback | None = None,
    first_rate: np.ndarray | None = None,
) -> Step:
    """Advance y from t to t + h by one step of ``tableau`` (see the module docstring).

    Args:
        tableau: the method.
        rate: k = rate(t, y).
        t, y: the start.
        h: the step.
        retract: y' = retract(y, delta); plain addition by default.
        pullback: maps a stage rate back to y's tangent space, or None when
            the tangent spaces coincide (vector spaces, Euclidean joints).
        first_rate: rate(t, y) when already known (an FSAL method's last stage).
    """
    k0 = rate(t, y) if first_rate is None else first_rate
    k = np.empty((tableau.stages, len(k0)))
    k[0] = k0
    for i in range(1, tableau.stages):
        delta = h * (tableau.a[i, :i] @ k[:i])
        yi = retract(y, delta)
        ki = rate(t + tableau.c[i] * h, yi)
        k[i] = ki if pullback is None else pullback(y, delta, ki)
    y_next = retract(y, h * (tableau.b @ k))
    error = None if tableau.b_error is None else h * (tableau.b_error @ k)
    return Step(y_next, error, k)


def dense_increment(tableau: Tableau, step: Step, h: float, s: float) -> np.ndarray:
    """The tangent increment h sum_i b_i(s) k_i at y0 of the state at t + s h, 0 <= s <= 1.

    Raises:
        ValueError: when the tableau has no continuous extension.
    """
    if tableau.dense is None:
        raise ValueError(f"the {tableau.name} tableau has no continuous extension")
    powers = s ** np.arange(1, tableau.dense.shape[1] + 1)
    return h * ((tableau.dense @ powers) @ step.rates)


def error_ratio(error: np.ndarray, scale: np.ndarray) -> float:
    """max_i |error_i| / scale_i: <= 1 accepts the step (scale_i = atol + rtol |y_i|)."""
    ratio = float(np.max(np.abs(error) / scale, initial=0.0))
    return ratio if np.isfinite(ratio) else np.inf


SAFETY = 0.9
"""Fraction of the step the error estimate allows that the next step takes [-]."""

MIN_FACTOR, MAX_FACTOR = 0.2, 5.0
"""Bounds on the change of the step from one try to the next [-]."""


def next_step(h: float, ratio: float, order: int, *, after_rejection: bool = False) -> float:
    """The next step from the error ratio of this one: h (SAFETY / ratio)^(1/order), bounded.

    ``order`` is the power of h in the error estimate: one more than the
    embedded method's order, i.e. 5 for Dormand-Prince 5(4) (its
    ``Tableau.order``). After a rejection the step may not grow.
    """
    if not np.isfinite(ratio):
        return MIN_FACTOR * h
    factor = MAX_FACTOR if ratio == 0.0 else SAFETY * ratio ** (-1.0 / order)
    return h * min(1.0 if after_rejection else MAX_FACTOR, max(MIN_FACTOR, factor))

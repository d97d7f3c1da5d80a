"""Preconditions the API checks before it computes: bounded work, and a state on the closures.

Two guards, shared by every entry point so that each refuses in the same words:

- :func:`check_work` refuses a request whose size (samples, steps, grid
  points, pairs) exceeds a limit, *before* anything is allocated, so that a
  typo such as ``dt=1e-12`` is one line rather than a MemoryError after
  minutes of swapping. The message names the size, the limit and how to ask
  for more on purpose.
- :func:`require_consistent_state` refuses a configuration off the closures,
  or a velocity that breaks them, within :data:`STATE_TOLERANCE`: the
  dynamics of such a state are numbers without meaning (Pinocchio computes
  them anyway). The message names the residual and the function that builds
  a consistent state.
"""

from __future__ import annotations

import math

import numpy as np

from ._errors import ParameterError

STATE_TOLERANCE = 1e-6
"""Largest closure residual |r(q)|_inf [m, rad] a state may have, and largest
|J v|_inf relative to max(1, (|J| |v|)_inf) a velocity may have. An assembly
reaches 1e-12 and a projected simulation step 1e-9, so a state built by the
toolkit passes with room; 0.3 m or |J v| = 0.77 does not."""


def check_work(product, limit, what: str, how_to_raise: str) -> int:
    """Return ``product`` as an int when it is at most ``limit``; refuse it otherwise.

    Call it with the size computed in floats (``duration / dt``, ``nx * ny *
    nz``), before any array of that size exists: a float never overflows into
    a 5,000-digit integer, and NaN is refused too.

    Example:
        >>> steps = check_work(duration / dt, MAX_STEPS, "the step count duration / dt",
        ...                    "pass a larger dt, or max_steps=N to allow more")   # doctest: +SKIP

    Args:
        product: the size asked for (a number of samples, steps, points, pairs).
        limit: the largest size allowed.
        what: how the message names the size, e.g. "the gain grid's pairs x steps".
        how_to_raise: the sentence that tells how to allow more on purpose.

    Returns:
        ``product`` rounded up to an int.

    Raises:
        ParameterError: when ``product`` is not a number, NaN, or above ``limit``.
    """
    try:
        size = float(product)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{what} must be a number, got {product!r}") from None
    if not size <= float(limit):  # NaN fails here too
        raise ParameterError(f"{what} is {size:.4g}, above the limit of {float(limit):.4g}; {how_to_raise}")
    return int(math.ceil(size)) if size > 0 else 0


def require_consistent_state(mech, q, v=None, *, tol: float = STATE_TOLERANCE, what: str = "", names: tuple[str, str] = ("q", "v")) -> None:
    """Refuse a configuration off the closures, or a velocity that breaks them.

    Args:
        mech: the mechanism (a :class:`~rrc_rrs_pin.closedloop.Mechanism`).
        q: configuration(s), shape (nq,) or (N, nq); already checked finite.
        v: velocity (velocities), shape (nv,) or (N, nv), or None to check q only.
        tol: the tolerance, see :data:`STATE_TOLERANCE` [m, rad; relative for v].
        what: the calling function's name, for the message (e.g. "inverse_dynamics").
        names: what the message calls q and v (e.g. ("q0", "v0") for a start).

    Raises:
        ParameterError: |r(q)|_inf > tol (names the residual and ``assemble`` /
            ``project_configuration``), or the relative |J v|_inf > tol (names it
            and ``consistent_velocity``); the first offending sample of a stack.
    """
    from ._closures import closure_jacobian, closure_residual  # Pinocchio only once a state is checked

    q = np.atleast_2d(np.asarray(q, dtype=float))
    vs = None if v is None else np.atleast_2d(np.asarray(v, dtype=float))
    data = mech.create_data()
    caller = f"{what}: " if what else ""
    for k in range(len(q)):
        where = f" at sample {k}" if len(q) > 1 else ""
        residual = float(np.abs(closure_residual(mech, data, q[k])).max(initial=0.0))
        if not residual <= tol:
            raise ParameterError(
                f"{caller}{names[0]}{where} is off the closures: residual |r(q)| = {residual:.3g} m/rad, above the tolerance "
                f"{tol:.3g}; build {names[0]} with closedloop.assemble(mech, theta) or project_configuration(mech, q)"
            )
        if vs is None:
            continue
        J = closure_jacobian(mech, data, q[k])
        broken = float(np.abs(J @ vs[k]).max(initial=0.0))
        scale = max(1.0, float((np.abs(J) @ np.abs(vs[k])).max(initial=0.0)))
        if not broken <= tol * scale:
            raise ParameterError(
                f"{caller}{names[1]}{where} breaks the closures: |J v| = {broken:.3g}, above the tolerance {tol * scale:.3g}; "
                f"build {names[1]} with closedloop.consistent_velocity(mech, data, q, theta_dot)"
            )

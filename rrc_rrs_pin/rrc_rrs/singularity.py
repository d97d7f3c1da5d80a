"""Singularity indicators of the 2-RRC/1-RRS, vectorised over poses.

The velocity map (see kinematics.py) is Jq theta_dot = Jx x_dot with
Jq = diag(l_i1 sin(alpha_i - theta_i)) and Jx rows n_alpha_i^T dP_i/dx. Two
kinds of singularity follow:

- **inverse** (a leg stretched or folded): sin(alpha_i - theta_i) = 0, where
  leg i's reach r_i = |B_i P_i| equals l_i1 + l_i2 or |l_i1 - l_i2|. Beyond
  those limits the pose is unreachable.
- **direct** (the actuators do not hold the platform): det Jx = 0, with

      det Jx = -b4 cos(alpha1) [sin(alpha2) sin(alpha3 - gamma) + sin(alpha3) sin(alpha2 - gamma)].

The conditioning index is the inverse condition number of the
pose-to-actuator Jacobian J = Jq^-1 Jx, made dimensionally homogeneous by
measuring gamma as an arc of radius b4 (the platform's half-width), so that
every column of J is in rad/m. It lies in [0, 1] and is 0 at either kind.

Unlike :func:`rrc_rrs_pin.rrc_rrs.kinematics.solve_legs`, nothing here raises for an
unreachable or singular pose: maps and motion checks need the values there.

Along a sampled motion, :class:`MotionTracker` follows the signed indicators
(the three knee sines and det Jx) chunk by chunk and raises
:class:`~rrc_rrs_pin.errors.SingularMotionError` where one of them

- is zero at a sample, within the kinematics' tolerances;
- changes sign between two samples: det Jx does where the motion crosses a
  direct singularity that no sample lands on (a torque spike whose size
  depends on the sampling); a knee sine cannot within one working mode,
  since the leg would have to leave its reach, which the reachability check
  catches;
- touches zero between samples without changing sign: at a local minimum of
  |f| over three samples, the parabola through them reaches 0 between the
  outer two. For the inverse kind this test runs on the leg's reach margin,
  which is smooth (quadratic) where the leg touches its stretched or folded
  limit, rather than on the knee sine, which goes like the square root of
  the margin there (a V in time that a parabola does not follow). It is a
  second-order test: a touch shallower than the parabola's error,
  O(dt^3 |d3f/dt3|), can pass.

It also keeps the minimum of the conditioning index and its time, which the
run reports in summary.json.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import ParameterError, SingularMotionError, UnreachablePoseError
from .kinematics import DIRECT_SINGULARITY_TOLERANCE, LEG_SINGULARITY_TOLERANCE, _leg_lengths, leg_geometry, solve_legs
from .parameters import Parameters
from .working_modes import PAPER_MODE, WorkingMode


@dataclasses.dataclass(frozen=True)
class SingularityIndicators:
    """Singularity indicators at N poses (a single pose gives N = 1).

    Attributes:
        reachable: every leg reaches its target, shape (N,).
        reach_margin: signed distance of each leg's reach r_i inside its
            annulus, min(l_i1 + l_i2 - r_i, r_i - |l_i1 - l_i2|), shape (N, 3)
            [m]; negative where the leg cannot reach.
        stretched: where reach_margin is set by the outer limit (the leg is
            near stretched, or beyond it) rather than the inner one (folded),
            shape (N, 3).
        knee_sine: sin(alpha_i - theta_i), signed, shape (N, 3) [-]; zero at
            an inverse singularity, NaN where the leg cannot reach.
        direct_det: det Jx / b4, signed, shape (N,) [-]; zero at a direct
            singularity, NaN where the pose is unreachable.
        conditioning: 1 / cond(J) of the homogeneous pose-to-actuator
            Jacobian, shape (N,), in [0, 1]; NaN where unreachable.
    """

    reachable: np.ndarray
    reach_margin: np.ndarray
    stretched: np.ndarray
    knee_sine: np.ndarray
    direct_det: np.ndarray
    conditioning: np.ndarray


def indicators(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> SingularityIndicators:
    """Reach margins, knee sines, det Jx and the conditioning index at each pose.

    Args:
        params: the mechanism's parameters.
        pose: (x_p, z_p, gamma), shape (3,) or (N, 3) [m, m, rad]; finite.
        mode: the working mode, which picks each leg's inverse-kinematics root.

    Returns:
        The indicators, with a leading axis of N (1 for a single pose).

    Raises:
        ParameterError: when ``pose`` is not of shape (3,) or (N, 3), or not finite.
    """
    pose = np.asarray(pose, dtype=float)
    if pose.shape[-1:] != (3,) or pose.ndim > 2:
        raise ParameterError(f"expected a pose-like array of shape (3,) or (N, 3), got shape {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ParameterError("pose-like input contains NaN or infinity")
    pose = np.atleast_2d(pose)
    g = pose[:, 2]
    l1, l2 = _leg_lengths(params)
    legs = leg_geometry(params, pose, mode)
    outer_gap, inner_gap = (l1 + l2) - legs.r, legs.r - np.abs(l1 - l2)
    reach_margin = np.minimum(outer_gap, inner_gap)
    stretched = outer_gap <= inner_gap
    leg_ok = reach_margin >= 0
    reachable = np.all(leg_ok, axis=1)
    alpha = legs.alpha
    knee_sine = np.where(leg_ok, legs.sin_knee, np.nan)

    a1, a2, a3 = alpha[:, 0], alpha[:, 1], alpha[:, 2]
    Jx = np.zeros((len(pose), 3, 3))
    Jx[:, 0, 0], Jx[:, 0, 1] = np.cos(a1), np.sin(a1)
    # The gamma column is divided by b4: gamma measured as an arc of radius b4.
    Jx[:, 1, 1], Jx[:, 1, 2] = np.sin(a2), np.sin(a2 - g)
    Jx[:, 2, 1], Jx[:, 2, 2] = np.sin(a3), -np.sin(a3 - g)
    direct_det = np.where(reachable, np.linalg.det(Jx), np.nan)

    conditioning = np.full(len(pose), np.nan)
    if np.any(reachable):
        with np.errstate(divide="ignore", invalid="ignore"):
            J = Jx[reachable] / (l1 * knee_sine[reachable])[:, :, None]
        finite = np.all(np.isfinite(J), axis=(1, 2))
        sv = np.linalg.svd(np.where(finite[:, None, None], J, 0.0), compute_uv=False)
        index = np.where(finite & (sv[:, 0] > 0), sv[:, -1] / np.where(sv[:, 0] > 0, sv[:, 0], 1.0), 0.0)
        conditioning[reachable] = index
    return SingularityIndicators(reachable, reach_margin, stretched, knee_sine, direct_det, conditioning)


_TRACKED = 4
"""Columns :class:`MotionTracker` follows: legs 1 to 3, then Jx."""

_AT_SAMPLE_TOLERANCE = np.array([LEG_SINGULARITY_TOLERANCE] * 3 + [DIRECT_SINGULARITY_TOLERANCE])
"""|knee sine| and |det Jx / b4| below these are zero at a sample: the kinematics' own tolerances."""


_TOUCH_TOLERANCE = np.array([1e-13] * 3 + [DIRECT_SINGULARITY_TOLERANCE])
"""A parabola vertex (reach margin [m], det Jx / b4) at or below these is a touch between samples: what the
at-sample test calls zero (a knee sine of 1e-6 is a reach margin of about l1 l2 / r * 1e-12 / 2 ~ 5e-14 m).
Without it, a touch exactly halfway between two samples gives a vertex of +7e-18 (rounding) and passed."""


@dataclasses.dataclass(frozen=True)
class ConditioningMinimum:
    """The least conditioning index along a motion, and where it occurs.

    Attributes:
        value: min of 1 / cond(J) over the samples, in [0, 1].
        time: the sample time of that minimum [s].
        pose: the pose there (x_p, z_p, gamma) [m, m, rad].
    """

    value: float
    time: float
    pose: tuple[float, float, float]

    def to_dict(self) -> dict:
        """{"min", "t", "pose"} as plain floats, as written to summary.json."""
        return {"min": self.value, "t": self.time, "pose": list(self.pose)}


class MotionTracker:
    """Follows the singularity indicators along a motion given chunk by chunk (see the module docstring).

    Example:
        >>> tracker = MotionTracker(params, mode)               # doctest: +SKIP
        >>> for t, pose in chunks: tracker.update(t, pose)      # doctest: +SKIP
        >>> tracker.conditioning_minimum.value                  # doctest: +SKIP
    """

    def __init__(self, params: Parameters, mode: WorkingMode = PAPER_MODE):
        self.params = params
        self.mode = mode
        self._t = np.empty(0)  # the last two samples seen, for checks across chunk boundaries
        self._f = np.empty((0, 2 * _TRACKED))  # [reach margins, det | knee sines, det]
        self._minimum: ConditioningMinimum | None = None

    @property
    def conditioning_minimum(self) -> ConditioningMinimum:
        """The least conditioning index so far and its time.

        Raises:
            ParameterError: before the first update.
        """
        if self._minimum is None:
            raise ParameterError("the tracker has seen no samples yet; call update() first")
        return self._minimum

    def update(self, t, pose) -> SingularityIndicators:
        """Check the next chunk of the motion; its samples follow the previous chunk's in time.

        Args:
            t: the chunk's sample times (n,) [s], increasing.
            pose: the poses there (n, 3) [m, m, rad].

        Returns:
            The chunk's indicators.

        Raises:
            UnreachablePoseError: a sample is out of reach; the message gives its time.
            SingularMotionError: a singularity at or between samples, before
                any unreachable one; the message names its kind, the time
                interval and the leg or Jx.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        finite = np.all(np.isfinite(np.atleast_2d(pose)), axis=1)
        if not np.all(finite):
            k = int(np.argmin(finite))
            raise ParameterError(
                f"the trajectory's pose {np.atleast_2d(pose)[k].tolist()} at t = {t[k]:.4g} s is not finite; "
                "the trajectory's fields overflow the float range there"
            )
        ind = indicators(self.params, pose, self.mode)
        pose = np.atleast_2d(np.asarray(pose, dtype=float))
        unreachable = np.flatnonzero(~ind.reachable)
        stop = int(unreachable[0]) if unreachable.size else len(t)
        times = np.concatenate([self._t, t[:stop]])
        chunk = np.column_stack([ind.reach_margin, ind.direct_det, ind.knee_sine, ind.direct_det])[:stop]
        values = np.concatenate([self._f, chunk])
        _check(times, values[:, :_TRACKED], values[:, _TRACKED:], first_new=len(self._t))
        if unreachable.size:
            try:
                solve_legs(self.params, pose[stop], self.mode)
            except UnreachablePoseError as error:
                raise UnreachablePoseError(
                    f"the trajectory leaves the workspace at t = {t[stop]:.4g} s: {error}",
                    leg=error.leg, pose=error.pose, excess=error.excess, time=float(t[stop]),
                ) from None
        self._t, self._f = times[-2:], values[-2:]
        k = int(np.argmin(ind.conditioning))
        if self._minimum is None or ind.conditioning[k] < self._minimum.value:
            self._minimum = ConditioningMinimum(float(ind.conditioning[k]), float(t[k]), tuple(pose[k].tolist()))
        return ind


def check_motion(t, ind: SingularityIndicators) -> None:
    """Raise at the first singularity met at a sample or crossed between samples of a whole motion.

    The one-call form of :class:`MotionTracker` for a motion whose indicators
    are already computed (a design study evaluates them anyway).

    Args:
        t: the sample times (n,) [s], increasing.
        ind: the indicators at those samples, every pose reachable.

    Raises:
        ParameterError: when a pose is out of reach (check ``ind.reachable`` first).
        SingularMotionError: as :meth:`MotionTracker.update`.
    """
    if not np.all(ind.reachable):
        raise ParameterError("check_motion needs a reachable motion; test ind.reachable first")
    values = np.column_stack([ind.reach_margin, ind.direct_det, ind.knee_sine, ind.direct_det])
    _check(np.atleast_1d(np.asarray(t, dtype=float)), values[:, :_TRACKED], values[:, _TRACKED:], first_new=0)


def _check(t: np.ndarray, f: np.ndarray, at_sample: np.ndarray, first_new: int) -> None:
    """Raise at the earliest singularity that involves a new sample.

    Args:
        t: times (n,) [s].
        f: smooth signed indicators (n, 4): the legs' reach margins [m] and det Jx / b4.
        at_sample: the knee sines and det Jx / b4 (n, 4), tested against the tolerances.
        first_new: index of the first sample not checked before.
    """
    events = []  # (time, column, interval start, interval end, what happens)
    small = np.abs(at_sample[first_new:]) < _AT_SAMPLE_TOLERANCE
    for k, col in (np.argwhere(small) + [first_new, 0])[:1]:
        name = "its knee sine" if col < 3 else "det Jx / b4"
        value = f"{name} is {at_sample[k, col]:.2g}, below {_AT_SAMPLE_TOLERANCE[col]:g}, at a sample"
        events.append((t[k], col, t[k], t[k], value))
    k0 = max(first_new - 1, 0)
    for k, col in (np.argwhere(f[k0:-1] * f[k0 + 1 :] < 0) + [k0, 0])[:1]:
        events.append((t[k], col, t[k], t[k + 1], f"det Jx / b4 changes sign, from {f[k, col]:.2g} to {f[k + 1, col]:.2g}"))
    k0 = max(first_new - 1, 1)  # centre of the first triple with a new sample
    if len(t) - k0 >= 2:
        # Each triple (k-1, k, k+1) with f made positive at its centre; the
        # parabola through it in Newton form: g0 + d01 (t - t0) + c (t - t0)(t - t1).
        sign = np.sign(f[k0:-1])
        g0, g1, g2 = f[k0 - 1 : -2] * sign, f[k0:-1] * sign, f[k0 + 1 :] * sign
        t0, t1, t2 = t[k0 - 1 : -2, None], t[k0:-1, None], t[k0 + 1 :, None]
        d01, d12 = (g1 - g0) / (t1 - t0), (g2 - g1) / (t2 - t1)
        c = (d12 - d01) / (t2 - t0)
        with np.errstate(divide="ignore", invalid="ignore"):
            tv = 0.5 * (t0 + t1) - d01 / (2 * c)
            vertex = g0 + d01 * (tv - t0) + c * (tv - t0) * (tv - t1)
        touch = (g1 < g0) & (g1 <= g2) & (g0 > 0) & (g2 > 0) & (c > 0) & (vertex <= _TOUCH_TOLERANCE) & (tv > t0) & (tv < t2)
        for k, col in (np.argwhere(touch) + [k0, 0])[:1]:
            name = "its reach margin" if col < 3 else "det Jx / b4"
            events.append((t[k - 1], col, t[k - 1], t[k + 1], f"{name} touches zero between samples without changing sign"))
    if events:
        _, col, start, end, what = min(events, key=lambda e: e[0])
        raise _singular_motion_error(int(col), float(start), float(end), what)


def _singular_motion_error(col: int, start: float, end: float, what: str) -> SingularMotionError:
    when = f"at t = {start:.6g} s" if start == end else f"between t = {start:.6g} s and {end:.6g} s"
    if col < 3:
        leg = col + 1
        message = (
            f"inverse singularity of leg {leg} {when}: {what}, so the leg is stretched or folded "
            f"(sin(alpha{leg} - theta{leg}) = 0) and its joint rates are unbounded; change the trajectory or the working mode"
        )
        return SingularMotionError(message, kind="inverse", interval=(start, end), leg=leg)
    message = (
        f"direct singularity of Jx {when}: {what}, so the actuators cannot hold the platform "
        "and the torques are unbounded; change the trajectory or the working mode"
    )
    return SingularMotionError(message, kind="direct", interval=(start, end), leg=None)


__all__ = ["ConditioningMinimum", "MotionTracker", "SingularityIndicators", "check_motion", "indicators"]

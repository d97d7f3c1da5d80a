"""The screening motions: the paper's cycloid (Eq. 30) and a periodic vibration.

Both give the platform pose x = (x_p, z_p, gamma) [m, m, rad] and its first
two time derivatives in closed form, vectorised over times.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._checks import check_work, positive_number, real_number, whole_number
from ..errors import ParameterError, unknown_name_message
from ..tomlfile import dataclass_from_table


@dataclasses.dataclass(frozen=True)
class PoseSamples:
    """Platform motion at N instants.

    Attributes:
        t: times, shape (N,) [s].
        pose: (x_p, z_p, gamma), shape (N, 3) [m, m, rad].
        pose_dot: its rate, shape (N, 3) [m/s, m/s, rad/s].
        pose_ddot: its acceleration, shape (N, 3) [m/s^2, m/s^2, rad/s^2].
    """

    t: np.ndarray
    pose: np.ndarray
    pose_dot: np.ndarray
    pose_ddot: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def _checked_fields(instance, positive: tuple[str, ...]) -> None:
    """Make every field of a frozen trajectory a finite float (or a tuple of them); ``positive`` ones > 0.

    Numpy scalars become plain floats, so ``CycloidTrajectory(T1=np.float32(8))`` works.
    """
    kind = type(instance).__name__
    for field in dataclasses.fields(instance):
        value, what = getattr(instance, field.name), f"{kind} '{field.name}'"
        if isinstance(field.default, tuple):
            if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != len(field.default):
                raise ParameterError(f"{what} must be {len(field.default)} numbers (x_p, z_p, gamma), got {value!r}")
            value = tuple(real_number(v, f"{what}[{k}]") for k, v in enumerate(value))
        elif field.name in positive:
            value = positive_number(value, what)
        else:
            value = real_number(value, what)
        object.__setattr__(instance, field.name, value)


@dataclasses.dataclass(frozen=True)
class CycloidTrajectory:
    """The paper's screening trajectory (Eq. 30), a cycloidal rest-to-rest motion.

    s(t) = t/T1 - sin(2 pi t/T1)/(2 pi), and
    x_p = x_start + x_travel s, z_p = z_start + z_travel s,
    gamma = gamma_travel (s - 1/2). Defaults are the paper's.

    Attributes:
        T1: duration [s].
        x_start, x_travel: x_p at t = 0 and its travel [m].
        z_start, z_travel: z_p at t = 0 and its travel [m].
        gamma_travel: the rotation's travel, centred on 0 [rad].
    """

    T1: float = 20.0
    x_start: float = 0.05
    x_travel: float = -0.1
    z_start: float = 0.18
    z_travel: float = 0.12
    gamma_travel: float = math.pi / 9

    def __post_init__(self) -> None:
        _checked_fields(self, positive=("T1",))

    @property
    def duration(self) -> float:
        """Length of the motion [s]."""
        return self.T1

    def sample(self, t) -> PoseSamples:
        """Pose, rate and acceleration at times ``t`` [s], each (N, 3)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = 2 * math.pi / self.T1
        s = t / self.T1 - np.sin(w * t) / (2 * math.pi)
        s_dot = (1 - np.cos(w * t)) / self.T1
        s_ddot = w * np.sin(w * t) / self.T1
        travel = np.array([self.x_travel, self.z_travel, self.gamma_travel])
        start = np.array([self.x_start, self.z_start, -0.5 * self.gamma_travel])
        with np.errstate(over="ignore", invalid="ignore"):  # huge fields give inf, which the run reports with its time
            return PoseSamples(t, start + s[:, None] * travel, s_dot[:, None] * travel, s_ddot[:, None] * travel)

    @property
    def shortest_period(self) -> float:
        """The shortest time scale of the motion [s]: the whole cycloid, T1."""
        return self.T1

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "trajectory") -> CycloidTrajectory:
        """Build from a TOML table keyed by the field names."""
        return dataclass_from_table(cls, data, source, kind="trajectory key")


@dataclasses.dataclass(frozen=True)
class PeriodicScreening:
    """A vibrating screen's motion: sinusoids about a centre pose, smoothly started.

    x(t) = centre + w(t) amplitude sin(2 pi f t + phase), per coordinate, where
    w rises from 0 to 1 over ``ramp`` seconds as the quintic smoothstep
    10 u^3 - 15 u^4 + 6 u^5 (u = t / ramp), so position, rate and acceleration
    all start from rest.

    Attributes:
        centre: (x_p, z_p, gamma) about which the platform vibrates [m, m, rad].
        amplitude: per-coordinate amplitude [m, m, rad].
        phase: per-coordinate phase [rad].
        frequency: vibration frequency [Hz].
        ramp: start-up time [s].
        duration: length of the motion [s].
    """

    centre: tuple[float, float, float] = (0.0, 0.24, 0.0)
    amplitude: tuple[float, float, float] = (0.01, 0.01, 0.05)
    phase: tuple[float, float, float] = (0.0, math.pi / 2, 0.0)
    frequency: float = 3.0
    ramp: float = 0.5
    duration: float = 2.0

    def __post_init__(self) -> None:
        _checked_fields(self, positive=("frequency", "ramp", "duration"))

    def _envelope(self, t: np.ndarray):
        u = np.clip(t / self.ramp, 0.0, 1.0)
        inside = (t > 0) & (t < self.ramp)
        w = u**3 * (10 - 15 * u + 6 * u**2)
        w_dot = np.where(inside, 30 * u**2 * (1 - u) ** 2 / self.ramp, 0.0)
        w_ddot = np.where(inside, 60 * u * (1 - u) * (1 - 2 * u) / self.ramp**2, 0.0)
        return w, w_dot, w_ddot

    def sample(self, t) -> PoseSamples:
        """Pose, rate and acceleration at times ``t`` [s], each (N, 3)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w, w_dot, w_ddot = (e[:, None] for e in self._envelope(t))
        omega = 2 * math.pi * self.frequency
        A = np.array(self.amplitude)
        arg = omega * t[:, None] + np.array(self.phase)
        with np.errstate(over="ignore", invalid="ignore"):  # as in CycloidTrajectory.sample
            sin, cos = A * np.sin(arg), A * np.cos(arg)
            pose = np.array(self.centre) + w * sin
            pose_dot = w_dot * sin + w * omega * cos
            pose_ddot = w_ddot * sin + 2 * w_dot * omega * cos - w * omega**2 * sin
        return PoseSamples(t, pose, pose_dot, pose_ddot)

    @property
    def shortest_period(self) -> float:
        """The shortest time scale of the motion [s]: the vibration's period 1 / frequency, or the ramp if shorter.

        A ramp far shorter than the sampling step would let the motion jump
        from rest to full amplitude between two samples; counting it here makes
        every sampling rule (``RunConfig``, the gain study's dt) resolve it too.
        """
        return min(1.0 / self.frequency, self.ramp)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "trajectory") -> PeriodicScreening:
        """Build from a TOML table keyed by the field names."""
        return dataclass_from_table(cls, data, source, kind="trajectory key")


MAX_SAMPLE_TIMES = 20_000_000
"""Most times :func:`sample_times` returns at once (160 MB): a longer grid is asked for in chunks."""

TRAJECTORIES = {"cycloid": CycloidTrajectory, "periodic": PeriodicScreening}
"""Trajectory kinds by their config name."""


def trajectory_from_mapping(data: Mapping[str, Any], source: str = "trajectory"):
    """Build a trajectory from a TOML table with ``kind = "cycloid" | "periodic"`` and its fields."""
    data = dict(data)
    kind = data.pop("kind", "cycloid")
    if kind not in TRAJECTORIES:
        raise ParameterError(f"{source}: " + unknown_name_message("trajectory kind", str(kind), TRAJECTORIES))
    return TRAJECTORIES[kind].from_mapping(data, source)


def sample_times(duration: float, samples: int, start: int = 0, stop: int | None = None) -> np.ndarray:
    """Times k * duration / (samples - 1) [s] of ``samples`` equally spaced instants over [0, duration].

    ``start`` and ``stop`` pick the indices k in [start, stop) of one chunk of
    the grid; every chunk holds the very values ``np.linspace(0, duration,
    samples)`` would, so a motion computed chunk by chunk equals one computed whole.

    Raises:
        ParameterError: duration not finite and > 0, samples not an integer >= 2,
            a chunk outside [0, samples), or one longer than MAX_SAMPLE_TIMES.
    """
    duration = positive_number(duration, "duration")
    samples = whole_number(samples, "samples")
    if samples < 2:
        raise ParameterError(f"samples must be >= 2, got {samples}")
    stop = samples if stop is None else whole_number(stop, "stop")
    start = whole_number(start, "start")
    if not 0 <= start <= stop <= samples:
        raise ParameterError(f"chunk [{start}, {stop}) must lie within the {samples} samples")
    check_work(stop - start, MAX_SAMPLE_TIMES, f"the chunk [{start}, {stop}) of sample_times",
               "ask for the grid in chunks with start and stop")  # fmt: skip
    t = np.arange(start, stop) * (duration / (samples - 1))
    if stop == samples and stop > start:
        t[-1] = duration  # as np.linspace: the last instant is the duration exactly
    return t

"""A run's configuration: parameters, trajectory, working mode and sampling, from TOML.

The file has up to three tables, each optional:

    [parameters]          # the paper's symbols; missing ones keep the paper's values
    m0 = 8.5
    [trajectory]          # kind = "cycloid" (Eq. 30, default) or "periodic"
    kind = "periodic"
    frequency = 3.0
    [run]
    working_mode = "RRR"  # three letters R/L, leg 1 first
    samples = 2001        # or dt = 0.01 [s]; not both

Sampling rules (checked by :class:`RunConfig`, so the API and the CLI agree):

- at least :data:`MIN_SAMPLES` samples, so that the statistics and the
  energy of Eq. 29 describe the motion rather than its two end points;
- at least :data:`MIN_SAMPLES_PER_PERIOD` samples per shortest period of the
  motion (the cycloid's T1, a periodic motion's 1 / frequency): a vibration
  sampled more coarsely aliases, and its torques are nonsense;
- at most :data:`MAX_SAMPLES` samples, the bounded work of one run.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from .._checks import whole_number
from ..errors import ParameterError, unknown_name_message
from .parameters import Parameters
from ..tomlfile import dataclass_from_table, read_toml
from .trajectory import CycloidTrajectory, PeriodicScreening, trajectory_from_mapping
from .working_modes import PAPER_MODE, WorkingMode

DEFAULT_SAMPLES = 2001
"""The paper's example sampled at dt = 0.01 s over its 20 s."""

MIN_SAMPLES = 51
"""Fewest samples of a motion: 50 intervals. With 2 samples the paper's cycloid
is at rest at both, and the energy and max |omega| come out as 0."""

MIN_SAMPLES_PER_PERIOD = 50
"""Fewest samples per shortest period: the trapezoid of Eq. 29 then errs by
about (2 pi / 50)^2 / 12 = 0.13 % on a sinusoidal power, and a peak between
two samples is missed by at most 1 - cos(pi / 50) = 0.2 %."""

MAX_SAMPLES = 2_000_000
"""Most samples of one run. Memory was the limit when a run kept every
sample (about 2.1 kB each: 4 GB at this limit); it now streams in chunks, and
its peak RSS stays at about 144 MiB from 2e4 to 2e5 samples (+5 B per added
sample, scripts/bench_cli.py). What still grows is the time, 30 to 60 us per
sample on the 2-core reference machine (1 to 2 min at the limit), and the
CSV, about 360 bytes per sample (0.7 GB at the limit)."""

_TABLES = ("parameters", "trajectory", "run")


@dataclasses.dataclass(frozen=True)
class RunTable:
    """The [run] table as written in a config file.

    Attributes:
        working_mode: three letters R/L, leg 1 first.
        samples: number of samples over the motion, or None.
        dt: sampling interval [s], or None; not together with ``samples``.
    """

    working_mode: str = PAPER_MODE.name
    samples: int | None = None
    dt: float | None = None

    def __post_init__(self) -> None:
        if self.samples is not None and self.dt is not None:
            raise ParameterError("give 'samples' or 'dt', not both")
        if self.dt is not None and not self.dt > 0:
            raise ParameterError(f"'dt' must be > 0 s, got {self.dt!r}")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything one run of the example needs.

    Attributes:
        params: the mechanism's parameters.
        trajectory: the platform's motion.
        mode: the working mode.
        samples: the number of equally spaced samples over the motion, in
            [MIN_SAMPLES, MAX_SAMPLES] and at least MIN_SAMPLES_PER_PERIOD per
            shortest period of the trajectory.

    Raises:
        ParameterError: on a sample count that breaks one of those rules.
    """

    params: Parameters = Parameters()
    trajectory: CycloidTrajectory | PeriodicScreening = CycloidTrajectory()
    mode: WorkingMode = PAPER_MODE
    samples: int = DEFAULT_SAMPLES

    def __post_init__(self) -> None:
        samples = whole_number(self.samples, "'samples'")
        object.__setattr__(self, "samples", samples)
        if samples < MIN_SAMPLES:
            raise ParameterError(
                f"'samples' = {samples} is below the minimum of {MIN_SAMPLES}: fewer samples do not resolve the "
                "motion's statistics and energy"
            )
        if samples > MAX_SAMPLES:
            raise ParameterError(f"'samples' = {samples} exceeds the limit of {MAX_SAMPLES} samples per run")
        period = self.trajectory.shortest_period
        per_period = (samples - 1) * period / self.trajectory.duration
        if per_period < MIN_SAMPLES_PER_PERIOD:
            raise ParameterError(
                f"'samples' = {samples} gives {per_period:.3g} samples per period of {period:.3g} s; "
                f"at least {MIN_SAMPLES_PER_PERIOD} are needed (dt <= {period / MIN_SAMPLES_PER_PERIOD:.3g} s)"
            )

    @property
    def dt(self) -> float:
        """Sampling interval [s]."""
        return self.trajectory.duration / (self.samples - 1)


def samples_for_dt(duration: float, dt: float) -> int:
    """The sample count of a grid of step ``dt`` [s] over ``duration`` [s], refused past MAX_SAMPLES.

    Raises:
        ParameterError: dt > duration / 2 or a grid beyond MAX_SAMPLES; checked
            before any integer is formed, so dt = 1e-300 is one line too.
    """
    intervals = duration / dt
    if intervals < 2:
        raise ParameterError(f"'dt' = {dt!r} s must be at most half the duration, {duration / 2:g} s")
    if not intervals + 1 <= MAX_SAMPLES:
        raise ParameterError(
            f"'dt' = {dt!r} s gives {intervals + 1:.3g} samples over {duration:g} s; the limit is {MAX_SAMPLES} "
            f"(dt >= {duration / (MAX_SAMPLES - 1):.3g} s)"
        )
    return int(round(intervals)) + 1


def load_config(path: str | Path | None) -> RunConfig:
    """Read a run configuration; None gives the paper's example.

    Raises:
        ParameterError: on an unreadable file, bad TOML, an unknown table or
            key, or a bad value; the message names the file and the key.
    """
    if path is None:
        return RunConfig()
    data = read_toml(path, "config")  # first: it refuses a path that is not a str or path-like
    path = Path(path)
    for table in data:
        if table not in _TABLES:
            raise ParameterError(f"{path}: " + unknown_name_message("table", table, _TABLES))
        if not isinstance(data[table], dict):
            raise ParameterError(f"{path}: '{table}' must be a table, like [{table}]")
    params = Parameters.from_mapping(data.get("parameters", {}), source=f"{path} [parameters]")
    trajectory = trajectory_from_mapping(data.get("trajectory", {}), source=f"{path} [trajectory]")
    source = f"{path} [run]"
    run = dataclass_from_table(RunTable, data.get("run", {}), source)
    try:
        mode = WorkingMode.from_name(run.working_mode)
        if run.dt is not None:
            samples = samples_for_dt(trajectory.duration, run.dt)
        else:
            samples = DEFAULT_SAMPLES if run.samples is None else run.samples
        return RunConfig(params, trajectory, mode, samples)
    except ParameterError as error:
        raise ParameterError(f"{source}: {error}") from None


__all__ = [
    "DEFAULT_SAMPLES",
    "MAX_SAMPLES",
    "MIN_SAMPLES",
    "MIN_SAMPLES_PER_PERIOD",
    "RunConfig",
    "RunTable",
    "load_config",
    "samples_for_dt",
]

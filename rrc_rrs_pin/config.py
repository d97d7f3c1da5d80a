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
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from .tomlfile import read_toml
from .errors import ParameterError, unknown_name_message
from .parameters import Parameters
from .trajectory import CycloidTrajectory, PeriodicScreening, trajectory_from_mapping
from .working_modes import PAPER_MODE, WorkingMode

DEFAULT_SAMPLES = 2001
"""The paper's example sampled at dt = 0.01 s over its 20 s."""

_TABLES = ("parameters", "trajectory", "run")
_RUN_KEYS = ("working_mode", "samples", "dt")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything one run of the example needs.

    Attributes:
        params: the mechanism's parameters.
        trajectory: the platform's motion.
        mode: the working mode.
        samples: the number of equally spaced samples over the motion.
    """

    params: Parameters = Parameters()
    trajectory: CycloidTrajectory | PeriodicScreening = CycloidTrajectory()
    mode: WorkingMode = PAPER_MODE
    samples: int = DEFAULT_SAMPLES

    @property
    def dt(self) -> float:
        """Sampling interval [s]."""
        return self.trajectory.duration / (self.samples - 1)


def load_config(path: str | Path | None) -> RunConfig:
    """Read a run configuration; None gives the paper's example.

    Raises:
        ParameterError: on an unreadable file, bad TOML, an unknown table or
            key, or a bad value; the message names the file and the key.
    """
    if path is None:
        return RunConfig()
    path = Path(path)
    data = read_toml(path, "config")
    for table in data:
        if table not in _TABLES:
            raise ParameterError(f"{path}: " + unknown_name_message("table", table, _TABLES))
        if not isinstance(data[table], dict):
            raise ParameterError(f"{path}: '{table}' must be a table, like [{table}]")
    params = Parameters.from_mapping(data.get("parameters", {}), source=f"{path} [parameters]")
    trajectory = trajectory_from_mapping(data.get("trajectory", {}), source=f"{path} [trajectory]")
    run = data.get("run", {})
    for key in run:
        if key not in _RUN_KEYS:
            raise ParameterError(f"{path} [run]: " + unknown_name_message("key", key, _RUN_KEYS))
    mode = WorkingMode.from_name(run["working_mode"]) if "working_mode" in run else PAPER_MODE
    if "samples" in run and "dt" in run:
        raise ParameterError(f"{path} [run]: give 'samples' or 'dt', not both")
    samples = DEFAULT_SAMPLES
    if "samples" in run:
        samples = run["samples"]
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
            raise ParameterError(f"{path} [run]: 'samples' must be an integer >= 2, got {samples!r}")
    elif "dt" in run:
        dt = run["dt"]
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0 < dt <= trajectory.duration / 2:
            raise ParameterError(
                f"{path} [run]: 'dt' must be a number in (0, {trajectory.duration / 2:g}] s, got {dt!r}"
            )
        samples = int(round(trajectory.duration / dt)) + 1
    return RunConfig(params, trajectory, mode, samples)

"""A run config as TOML text that ``python -m rrc_rrs_pin.run --config`` reads back exactly.

Floats are written as Python's repr, the shortest text that reads back to
the same double, so a design written here runs with its very own numbers.
"""

from __future__ import annotations

import dataclasses
import math

from ..rrc_rrs.config import RunConfig
from ..rrc_rrs.trajectory import TRAJECTORIES


def _value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, bool) or not math.isfinite(v):
        raise ValueError(f"cannot write {v!r} as a TOML number")
    return repr(v)


def run_config_toml(config: RunConfig, header: str = "") -> str:
    """The [parameters], [trajectory] and [run] tables of ``config``; ``header`` becomes leading comments."""
    kind = next(k for k, cls in TRAJECTORIES.items() if isinstance(config.trajectory, cls))
    lines = [f"# {line}" for line in header.splitlines()]
    lines += ["", "[parameters]"]
    lines += [f"{k} = {_value(v)}" for k, v in config.params.to_dict().items()]
    lines += ["", "[trajectory]", f"kind = {_value(kind)}"]
    lines += [f"{f.name} = {_value(getattr(config.trajectory, f.name))}" for f in dataclasses.fields(config.trajectory)]
    lines += ["", "[run]", f"working_mode = {_value(config.mode.name)}", f"samples = {config.samples}", ""]
    return "\n".join(lines)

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


def _is_table(value) -> bool:
    return isinstance(value, dict)


def _is_table_array(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _inline(value) -> str:
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_inline(v)}" for k, v in value.items()) + " }"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_inline(x) for x in value) + "]"
    return _value(value)


def tables_toml(data: dict, header: str = "") -> str:
    """TOML text of nested tables (numbers as repr: they read back to the same doubles); ``header`` becomes comments."""
    lines = [f"# {line}" for line in header.splitlines()]

    def emit(prefix: str, table: dict) -> None:
        plain = {k: v for k, v in table.items() if not (_is_table(v) or _is_table_array(v))}
        if prefix and (plain or not table):
            lines.extend(["", f"[{prefix}]"])
        lines.extend(f"{k} = {_inline(v)}" for k, v in plain.items())
        for k, v in table.items():
            name = f"{prefix}.{k}" if prefix else k
            if _is_table(v):
                emit(name, v)
            elif _is_table_array(v):
                for item in v:
                    lines.extend(["", f"[[{name}]]"])
                    lines.extend(f"{ik} = {_inline(iv)}" for ik, iv in item.items())

    emit("", data)
    return "\n".join(lines).lstrip("\n") + "\n"

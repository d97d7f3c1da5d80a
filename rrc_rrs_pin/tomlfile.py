"""The toolkit's one TOML reader: files to tables, and tables to frozen dataclasses.

:func:`read_toml` turns a file into a dict, and every failure into one
:class:`~rrc_rrs_pin.errors.ParameterError` line naming the file: a path that
is not a regular file (a folder, ``/dev/zero``, a FIFO), a file over
:data:`MAX_FILE_BYTES`, bytes that are not UTF-8 (a UTF-8 byte-order mark is
accepted), TOML syntax errors, and nesting too deep for the parser.

:func:`dataclass_from_table` builds a dataclass from a table, driven by the
class's own fields and type hints, so no table needs a hand-written
validator: unknown keys get a "did you mean" hint, each value is checked
against its field's type (numbers must be finite and within the float range,
so 10**400, inf and nan are refused), and the class's ``__post_init__``
applies its own rules (positivity, reach, ...), whose message is prefixed
with the file and table.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ._checks import real_number, whole_number
from .closedloop._files import MAX_FILE_BYTES, read_text_file
from .errors import ParameterError, unknown_name_message


def read_toml(path: str | os.PathLike[str], what: str) -> dict:
    """Parse a TOML file; ``what`` names it in errors ("parameter file", "config", ...).

    Raises:
        ParameterError: when the file is missing, not a regular file, too
            large, not UTF-8 text, not valid TOML, or nested too deeply.
    """
    text = read_text_file(path, what, MAX_FILE_BYTES)  # a byte-order mark, as some editors write, is not TOML's business
    path = Path(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ParameterError(f"{what} {path} is not valid TOML: {error}") from None
    except RecursionError:
        raise ParameterError(f"{what} {path} nests tables or arrays too deeply to read") from None
    except ValueError as error:  # an integer past Python's int-string limit (4300 digits)
        reason = str(error).split(";")[0]
        raise ParameterError(f"{what} {path} holds a value that cannot be read: {reason}") from None


def _value(hint: Any, value: Any, what: str) -> Any:
    """Check and convert one TOML value against a field's type hint."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if value is None and len(options) < len(args):
            return None
        return _value(options[0], value, what)
    if hint is float:
        return real_number(value, what)
    if hint is int:
        return whole_number(value, what)
    if hint is str:
        if not isinstance(value, str):
            raise ParameterError(f"{what} must be a string, got {value!r}")
        return value
    if origin is tuple and args and Ellipsis not in args:
        if not isinstance(value, list) or len(value) != len(args):
            raise ParameterError(f"{what} must be a list of {len(args)} numbers, got {value!r}")
        return tuple(_value(a, v, f"{what}[{k}]") for k, (a, v) in enumerate(zip(args, value)))
    raise TypeError(f"no TOML conversion for a field of type {hint!r}")  # a programming error, not input


def dataclass_from_table(cls: type, table: Mapping[str, Any], source: str, *, kind: str = "key"):
    """Build the dataclass ``cls`` from a TOML table keyed by its field names.

    Missing keys keep the field defaults. ``source`` (e.g. "run.toml
    [parameters]") prefixes every message.

    Args:
        cls: a dataclass whose fields have type hints float, int, str, a
            fixed-length tuple of those, or one of them ``| None``.
        table: the parsed table.
        source: where the table comes from, for messages.
        kind: what a key is called in the unknown-key message ("parameter", ...).

    Raises:
        ParameterError: an unknown key, a value of the wrong type or out of
            range, or a rule of ``cls`` broken; one line naming the source,
            the key and the value.
    """
    if not isinstance(table, Mapping):
        raise ParameterError(f"{source} must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    values = {}
    for key, value in table.items():
        if key not in names:
            raise ParameterError(f"{source}: " + unknown_name_message(kind, key, names))
        values[key] = _value(hints[key], value, f"{source}: '{key}'")
    try:
        return cls(**values)
    except ParameterError as error:
        raise ParameterError(f"{source}: {error}") from None

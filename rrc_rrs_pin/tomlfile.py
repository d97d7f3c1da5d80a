"""Reading the toolkit's TOML files with one-line errors."""

from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import ParameterError


def read_toml(path: str | Path, what: str) -> dict:
    """Parse a TOML file; ``what`` names it in errors ("parameter file", "config", ...).

    Raises:
        ParameterError: when the file is unreadable, not text or not valid TOML.
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except OSError as error:
        raise ParameterError(f"cannot read {what} {path}: {error.strerror or error}") from None
    except UnicodeDecodeError:
        raise ParameterError(f"{what} {path} is not a text file") from None
    except tomllib.TOMLDecodeError as error:
        raise ParameterError(f"{what} {path} is not valid TOML: {error}") from None

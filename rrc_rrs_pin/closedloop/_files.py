"""Reading an input file safely: regular files only, a size limit, and one error line for everything else.

Every loader of the toolkit (URDF, closures TOML, robot.yaml, MJCF, run and
study configs) reads its file through :func:`read_regular_file` or
:func:`read_text_file`, so that a FIFO, a device such as ``/dev/zero``, a
folder, a binary file, an int given as a path or a huge file is refused in
one :class:`ParameterError` line before anything is parsed.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ._errors import ParameterError

MAX_FILE_BYTES = 1 << 20
"""Largest config or closures file read [bytes]: such a file is a few hundred bytes; this keeps /dev/zero-like inputs out."""

MAX_MODEL_BYTES = 64 << 20
"""Largest robot description (URDF, MJCF) read [bytes]."""


def read_regular_file(path, what: str, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes; anything else is one ParameterError line.

    The path is checked before it is opened, and opened without blocking, so
    that a FIFO (which would block ``open`` until a writer comes) or a device
    such as ``/dev/zero`` is refused at once.

    Raises:
        ParameterError: a path that is not a str or path-like, missing,
            unreadable, not a regular file, or larger than ``limit``.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ParameterError(f"the {what} path must be a str or a path, got {path!r} ({type(path).__name__})")
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
        if stat.S_ISDIR(mode):
            raise ParameterError(f"cannot read {what} {path}: Is a directory")
        if not stat.S_ISREG(mode):
            raise ParameterError(f"{what} {path} is not a regular file (a FIFO, a device or a socket)")
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with open(fd, "rb") as handle:
            if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):  # replaced between the two looks
                raise ParameterError(f"{what} {path} is not a regular file")
            raw = handle.read(limit + 1)
    except ParameterError:
        raise
    except OSError as error:
        raise ParameterError(f"cannot read {what} {path}: {error.strerror or error}") from None
    except ValueError as error:  # an embedded NUL in the path
        raise ParameterError(f"cannot read {what} {path!r}: {error}") from None
    if len(raw) > limit:
        raise ParameterError(f"{what} {path} is larger than the limit of {limit} bytes")
    return raw



def read_text_file(path, what: str, limit: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of a regular file (a byte-order mark is dropped); see :func:`read_regular_file`.

    Raises:
        ParameterError: as :func:`read_regular_file`, or when the bytes are not UTF-8 text.
    """
    raw = read_regular_file(path, what, limit)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ParameterError(f"{what} {Path(path)} is not a UTF-8 text file") from None

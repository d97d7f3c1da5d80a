"""Atomic file writers: CSV time series, JSON summaries, and any other file.

Every writer here goes through :func:`atomic_open`: the content is written to
a temporary file in the target's own folder, flushed and fsynced, then moved
over the target with :func:`os.replace`, which is atomic on POSIX and Windows
within one file system. A reader therefore sees either the old file or the
complete new one, never a half-written file. When anything fails, the
temporary file is removed and a file that was already there is left as it
was.

A file that cannot be written (missing or read-only folder, a path through a
regular file, a full disk) raises :class:`OutputError`, which is both an
:class:`~rrc_rrs_pin.errors.RrcRrsError` and an :class:`OSError`, with a
one-line message that names the path.

A set of files that belong together (one run's CSV, JSON and figures) is
written through :class:`OutputSet`: every destination is checked first, the
files are written into a staging folder beside them, on the same file
system, and only when all are complete are they moved into place, one
``os.replace`` each. A failure, an exception or an interrupt before that
leaves the previous set byte-identical and no temporary file behind. The
folder is locked (``flock``) for the whole time, so a second run into it
fails at once with one line instead of interleaving its files.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import ClosedLoopError, OutputError, ParameterError

logger = logging.getLogger(__name__)

__all__ = [
    "CsvStream",
    "OutputError",
    "OutputSet",
    "atomic_open",
    "atomic_write",
    "ensure_directory",
    "read_csv",
    "write_csv",
    "write_json",
]


def _reason(error: OSError) -> str:
    """Return the short reason of an OSError, e.g. "Not a directory"."""
    return error.strerror or str(error) or type(error).__name__


def _output_error(path: Path, error: OSError) -> OutputError:
    """Wrap an OSError into a one-line OutputError naming ``path`` and its folder."""
    return OutputError(
        f"cannot write {path}: {_reason(error)} (check that the folder {path.parent} exists and is writable)",
        path=path,
    )


def ensure_directory(path: str | os.PathLike[str]) -> Path:
    """Create a folder and its parents if missing, and return it.

    Args:
        path: the folder to create.

    Returns:
        The folder as a :class:`~pathlib.Path`.

    Raises:
        OutputError: when the folder cannot be created, e.g. a regular file
            stands in its place or in the place of one of its parents.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"cannot create folder {path}: {_reason(error)}", path=path) from None
    return path


def _create_temporary(path: Path) -> tuple[int, Path]:
    """Create a fresh, hidden temporary file beside ``path`` and return (fd, temp path).

    The file is created with ``os.open(..., 0o666)`` so that the process umask
    applies, as it would for a plain ``open``: unlike :mod:`tempfile`, whose
    files are 0600, the final file then gets the usual permissions.
    """
    for _ in range(100):
        temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        except FileExistsError:
            continue
        return fd, temporary
    raise FileExistsError(f"no free temporary name beside {path}")


def _fsync_directory(folder: Path) -> None:
    """Best-effort fsync of a folder, so that the rename itself survives a crash (POSIX only)."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str],
    mode: str = "w",
    *,
    encoding: str | None = "utf-8",
    newline: str | None = "\n",
) -> Iterator[IO[Any]]:
    """Open a file for writing so that it appears complete or not at all.

    Yields a file object on a temporary file in the target's folder. When the
    ``with`` block ends normally, the file is flushed, fsynced and renamed over
    ``path``. When the block raises (any exception, KeyboardInterrupt too), the
    temporary file is removed, ``path`` keeps its old content (or stays
    absent), and the exception propagates.

    Example:
        >>> with atomic_open(tmp / "notes.txt") as f:   # doctest: +SKIP
        ...     f.write("hello\\n")

    Args:
        path: the file to write. Its folder must exist.
        mode: "w" for text or "wb" for bytes.
        encoding: text encoding; ignored in binary mode.
        newline: newline translation of text mode; "\\n" writes Unix line
            endings on every platform. Ignored in binary mode.

    Yields:
        The open file object.

    Raises:
        OutputError: when the temporary file cannot be created, written or
            moved into place. An OSError raised inside the block is reported
            the same way; any other exception propagates unchanged.
        ParameterError: when ``mode`` is neither "w" nor "wb".
    """
    path = Path(path)
    if mode not in ("w", "wb"):
        raise ParameterError(f"atomic_open mode must be 'w' (text) or 'wb' (bytes), got {mode!r}")
    try:
        fd, temporary = _create_temporary(path)
    except OSError as error:
        raise _output_error(path, error) from None

    try:
        if mode == "wb":
            handle: IO[Any] = os.fdopen(fd, "wb")
        else:
            handle = os.fdopen(fd, "w", encoding=encoding, newline=newline)
    except BaseException:
        os.close(fd)
        _remove_quietly(temporary)
        raise

    try:
        with handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except OutputError:
        _remove_quietly(temporary)
        raise
    except OSError as error:
        _remove_quietly(temporary)
        raise _output_error(path, error) from error
    except BaseException:
        _remove_quietly(temporary)
        raise
    _fsync_directory(path.parent)
    logger.debug("wrote %s", path)


def _remove_quietly(path: Path) -> None:
    """Remove a temporary file, ignoring that it may already be gone."""
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    except OSError as error:  # pragma: no cover - only on exotic file systems
        logger.warning("could not remove temporary file %s: %s", path, _reason(error))


def atomic_write(
    path: str | os.PathLike[str],
    writer: Callable[[IO[Any]], object],
    *,
    binary: bool = False,
) -> Path:
    """Write a file atomically by calling ``writer`` on an open temporary file.

    Args:
        path: the file to write. Its folder must exist.
        writer: called once with the open file object; what it writes becomes
            the file's content. If it raises, nothing is written.
        binary: open the file in bytes mode ("wb") instead of text mode.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        OutputError: when the file cannot be written (see :func:`atomic_open`).
    """
    path = Path(path)
    with atomic_open(path, "wb" if binary else "w") as handle:
        writer(handle)
    return path


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`); return the path."""
    return atomic_write(path, lambda handle: handle.write(data), binary=True)


def _check_header(names: Sequence[str]) -> list[str]:
    """Validate CSV column names: non-empty, unique strings without comma, quote or newline."""
    names = list(names)
    if not names:
        raise ParameterError("a CSV needs at least one column")
    for name in names:
        if not isinstance(name, str) or not name or any(c in name for c in ',"\r\n'):
            raise ParameterError(
                f"CSV column name {name!r} must be a non-empty string without commas, quotes or newlines"
            )
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ParameterError(f"CSV column names must be unique, repeated: {', '.join(duplicates)}")
    return names


def _csv_table(columns: Mapping[str, Any] | Sequence[str], data: Any | None) -> tuple[list[str], np.ndarray]:
    """Return (header, table (N, k)) from either a {name: (N,)} mapping or a header and an (N, k) array."""
    if isinstance(columns, Mapping):
        if data is not None:
            raise ParameterError("write_csv takes either a {name: column} mapping or a header with data, not both")
        names = _check_header(list(columns))
        arrays = []
        for name in names:
            column = np.asarray(columns[name], dtype=float)
            if column.ndim != 1:
                raise ParameterError(f"CSV column '{name}' must be 1-D (N,), got shape {column.shape}")
            arrays.append(column)
        lengths = {name: len(a) for name, a in zip(names, arrays)}
        if len(set(lengths.values())) > 1:
            listing = ", ".join(f"{n}={k}" for n, k in lengths.items())
            raise ParameterError(f"CSV columns must have the same length, got {listing}")
        return names, np.column_stack(arrays)
    if isinstance(columns, str) or data is None:
        raise ParameterError(
            "write_csv needs a {name: column} mapping, or a sequence of column names and a 2-D data array"
        )
    names = _check_header(columns)
    table = np.asarray(data, dtype=float)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ParameterError(f"CSV data must have shape (N, {len(names)}) to match the header, got {table.shape}")
    return names, table


def _check_finite(path, names: list[str], table: np.ndarray, first_row: int = 0) -> None:
    bad = np.argwhere(~np.isfinite(table))
    if bad.size:
        row, col = bad[0]
        raise ParameterError(
            f"cannot write {path}: column '{names[col]}' holds {table[row, col]!r} at row {first_row + row} "
            f"({len(bad)} non-finite value(s) in all); the data must be finite"
        )


def write_csv(
    path: str | os.PathLike[str],
    columns: Mapping[str, Any] | Sequence[str],
    data: Any | None = None,
) -> Path:
    """Write a table of floats to a CSV file, atomically and without loss of precision.

    The first line is the header, e.g. ``t,x_p,z_p,gamma``; each further line
    is one sample. Every value is written as Python's ``repr`` of the float,
    the shortest text that reads back to the very same double, so
    ``float(text) == value`` holds exactly for every cell. Integers are
    written as floats (``3`` becomes ``3.0``).

    Example:
        >>> write_csv(out / "pose.csv", {"t": t, "x_p": x, "z_p": z})   # doctest: +SKIP
        >>> write_csv(out / "tau.csv", ["t", "tau1"], np.column_stack([t, tau1]))   # doctest: +SKIP

    Args:
        path: the CSV file to write. Its folder must exist.
        columns: either a mapping {name: values (N,)} kept in its order, or a
            sequence of k column names when ``data`` is given.
        data: the table (N, k) matching ``columns`` when that is a sequence
            of names; None when ``columns`` is a mapping.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ParameterError: when names are empty, repeated or contain a comma,
            quote or newline; when shapes do not match; or when a value is
            not finite (NaN or inf would hide an upstream failure).
        OutputError: when the file cannot be written.
    """
    path = Path(path)
    names, table = _csv_table(columns, data)
    _check_finite(path, names, table)

    def write(handle: IO[str]) -> None:
        handle.write(",".join(names) + "\n")
        handle.write(_csv_rows(table))

    return atomic_write(path, write)


def _csv_rows(table: np.ndarray) -> str:
    """Rows of a finite (n, k) table as CSV text, each value its float repr (exact round trip)."""
    return "".join(",".join(map(repr, row)) + "\n" for row in table.tolist())


class CsvStream:
    """A CSV written chunk by chunk into an open text file, in the format of :func:`write_csv`.

    Args:
        handle: the open text file, e.g. in an :class:`OutputSet`'s staging folder.
        names: the column names, checked as by :func:`write_csv`.
    """

    def __init__(self, handle: IO[str], names: Sequence[str]):
        self._handle = handle
        self.names = _check_header(names)
        self.rows = 0
        handle.write(",".join(self.names) + "\n")

    def write(self, table: Any) -> None:
        """Append rows (n, k) of finite floats.

        Raises:
            ParameterError: a wrong shape or a non-finite value (naming column and row).
        """
        names, table = _csv_table(self.names, table)
        _check_finite(self._handle.name, names, table, self.rows)
        self._handle.write(_csv_rows(table))
        self.rows += len(table)


def read_csv(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_csv` back into {name: values (N,)}.

    Args:
        path: the CSV file.

    Returns:
        The columns in file order, as float64 arrays.

    Raises:
        ParameterError: when the file cannot be read or is not a rectangular
            table of floats under a header line.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as error:
        raise ParameterError(f"cannot read CSV {path}: {_reason(error)}") from None
    if not lines:
        raise ParameterError(f"CSV {path} is empty; expected a header line")
    names = lines[0].split(",")
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(names):
            raise ParameterError(f"CSV {path} line {number}: {len(cells)} values, the header has {len(names)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise ParameterError(f"CSV {path} line {number} holds a value that is not a float: {line!r}") from None
    table = np.array(rows, dtype=float).reshape(len(rows), len(names))
    return {name: table[:, k].copy() for k, name in enumerate(names)}


def _json_default(value: Any) -> Any:
    """Convert numpy scalars and arrays, and paths, to plain JSON types."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_json(path: str | os.PathLike[str], obj: Any, *, indent: int = 2) -> Path:
    """Write an object as JSON, atomically, ending with a newline.

    Numpy scalars and arrays become plain numbers and lists, and paths become
    strings. NaN and infinity are refused, since strict JSON has no such
    values and they would hide an upstream failure.

    Args:
        path: the JSON file to write. Its folder must exist.
        obj: dicts, lists, strings, numbers, booleans, None, numpy values.
        indent: spaces per nesting level.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ParameterError: when ``obj`` holds a value JSON cannot represent.
        OutputError: when the file cannot be written.
    """
    path = Path(path)
    try:
        text = json.dumps(obj, indent=indent, allow_nan=False, default=_json_default)
    except (TypeError, ValueError) as error:
        # Serialise before opening, so a bad object never even creates a temporary file.
        raise ParameterError(f"cannot write {path} as JSON: {error}") from None
    return atomic_write(path, lambda handle: handle.write(text + "\n"))



MARKER = ".rrc-rrs-pin-set.json"
"""The file in an output folder that names the command owning the set there, and the set's files."""

STALE_PREFIXES = (".staging-",)
"""Names of the temporary folders a killed set leaves; removed under the lock by the next set."""


class OutputSet:
    """Write a set of files into one folder all or nothing (see the module docstring).

    Example:
        >>> with OutputSet("out", ["a.csv", "b.json"], command="run") as staged:   # doctest: +SKIP
        ...     write_csv(staged.path("a.csv"), {"t": t})
        ...     write_json(staged.path("b.json"), summary)

    Entering checks every destination, creates the folder if needed, locks
    it, refuses a folder whose marker names another command, removes the
    staging folders a killed run left, and makes the staging folder; leaving
    normally re-checks the destinations and moves every staged file into
    place, each old file set aside first, so that a failing move puts every
    old file back (the previous set stays byte-identical); leaving by an
    exception, KeyboardInterrupt included, removes the staged files and any
    folder the set created, and re-raises.

    Args:
        folder: the destination folder.
        names: the file names the set writes into ``folder``; None takes
            whatever regular files the staging folder holds at the commit
            (a study whose file names depend on its input).
        command: the command that owns the set, e.g. "run" or "study sweep",
            recorded in the folder's :data:`MARKER` with the set's files; a
            folder marked by another command is refused. None writes no marker.
        extra: further destination files outside the set (e.g. an HTML
            export), each staged beside itself; one that names a file of the
            set is refused.
        needed_bytes: the space the set needs in ``folder`` [bytes]; refused
            up front when the file system reports less free.
        resume: the command writes into ``folder`` itself (a sweep appending
            its results as they arrive, for a re-run to resume): the marker is
            written on entering, and the commit moves only what was staged.

    Raises:
        OutputError: on entering, when a destination cannot be written (a
            file in the folder's place, a folder in a file's place, no write
            permission, too little free space), another run holds the lock,
            the folder holds another command's set, or an extra file is one
            of the set; on leaving, when a staged file is missing or cannot
            be moved (the previous files are then restored).
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        names: Sequence[str] | None,
        *,
        command: str | None = None,
        extra: Sequence[str | os.PathLike[str]] = (),
        needed_bytes: int = 0,
        resume: bool = False,
    ):
        self.folder = Path(folder)
        self.names = None if names is None else list(names)
        self.command = command
        self.extra = [Path(p) for p in extra]
        self.needed_bytes = int(needed_bytes)
        self.resume = bool(resume)
        self._created: list[Path] = []
        self._lock_fd: int | None = None
        self._staging: Path | None = None
        self._extra_staged: dict[Path, Path] = {}
        self._previous: dict | None = None
        self._committed: list[str] = []
        self._wrote_marker = False  # a resumable set marked a folder on entering

    # ------------------------------------------------------------- interface

    @property
    def staging(self) -> Path:
        """The staging folder, inside the destination folder; it exists only within the ``with`` block."""
        if self._staging is None:
            raise ParameterError("the output set is not open; use it in a with block")
        return self._staging

    def path(self, name: str) -> Path:
        """The staging path of one of ``names``; write the file there."""
        if self._staging is None or (self.names is not None and name not in self.names):
            raise ParameterError(f"'{name}' is not a file of this output set (files: {', '.join(self.names or [])})")
        return self._staging / name

    def extra_path(self, destination: str | os.PathLike[str]) -> Path:
        """The staging path of one of the ``extra`` destinations."""
        try:
            return self._extra_staged[Path(destination)]
        except KeyError:
            raise ParameterError(f"{destination} is not an extra file of this output set") from None

    def destinations(self) -> list[Path]:
        """Every final path, folder files first (after the commit of a set of unnamed files: the files committed)."""
        names = self._committed if self.names is None else self.names
        return [self.folder / n for n in names] + self.extra

    def __enter__(self) -> OutputSet:
        try:
            self._check_extra()
            _check_folder_destination(self.folder, self.names or [], self.needed_bytes)
            for path in self.extra:
                _check_folder_destination(path.parent, [path.name], 0)
            self._created = _make_folders(self.folder)
            self._lock_fd = _lock(self.folder)
            self._previous = self._check_owner()
            _remove_stale(self.folder)
            if self.resume and self.command is not None and self._previous is None:
                write_json(self.folder / MARKER, self._marker([]))
                self._wrote_marker = True
            self._staging = Path(tempfile.mkdtemp(prefix=STALE_PREFIXES[0], dir=self.folder))
            for path in self.extra:
                self._created += _make_folders(path.parent)
                fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
                os.close(fd)
                self._extra_staged[path] = Path(name)
        except OSError as error:
            self._discard()
            if isinstance(error, OutputError):
                raise
            raise _output_error(self.folder, error) from None
        except BaseException:
            self._discard()
            raise
        return self

    def __exit__(self, kind, error, traceback) -> None:
        if kind is not None:
            if self.resume and isinstance(error, ClosedLoopError) and self.folder.absolute() in self._created:
                # Refused (bad input found midway, e.g. an empty Pareto set) in a folder this run made:
                # everything in it is this run's, so nothing is left. An interrupt keeps it, to resume.
                shutil.rmtree(self.folder, ignore_errors=True)
            self._discard()
            if isinstance(error, OSError) and not isinstance(error, OutputError):
                # A write into the staging folder failed (full disk, file size limit, ...).
                raise OutputError(
                    f"cannot write the outputs into {self.folder}: {_reason(error)}; the files already there are "
                    "unchanged",
                    path=self.folder,
                ) from error
            return
        try:
            self._commit()
        except BaseException:
            self._discard()
            raise

    # ------------------------------------------------------------- internals

    def _check_extra(self) -> None:
        """Refuse an extra destination that is a file of the set or its marker: it would replace the data."""
        own = {os.path.abspath(self.folder / n) for n in [*(self.names or []), MARKER]}
        inside = os.path.abspath(self.folder)
        for path in self.extra:
            where = os.path.abspath(path)
            if where in own or (self.names is None and os.path.dirname(where) == inside):
                raise OutputError(
                    f"{path} is a file of the output set in {self.folder}; write it elsewhere, or pick another output folder",
                    path=path,
                )

    def _check_owner(self) -> dict | None:
        """The folder's marker, or None; raise when it names another command."""
        marker = self.folder / MARKER
        if not os.path.lexists(marker):
            return None
        try:
            content = json.loads(marker.read_text(encoding="utf-8"))
            owner = content["command"]
        except (OSError, ValueError, KeyError, TypeError):
            raise OutputError(
                f"{marker} is unreadable; {self.folder} may hold another command's outputs: pick another output folder",
                path=self.folder,
            ) from None
        if self.command is not None and owner != self.command:
            raise OutputError(
                f"{self.folder} holds the outputs of 'rrc-rrs-pin {owner}', not of 'rrc-rrs-pin {self.command}'; "
                "pick another output folder (or remove that one)",
                path=self.folder,
            )
        return content

    def _previous_files(self) -> list[str]:
        files = (self._previous or {}).get("files", [])
        return [f for f in files if isinstance(f, str)]

    def _marker(self, files: Sequence[str]) -> dict:
        return {"command": self.command, "files": sorted(set(files))}

    def _staged_names(self) -> list[str]:
        if self.names is not None:
            missing = [n for n in self.names if not (self._staging / n).is_file()]
            if missing:
                raise OutputError(
                    f"the output set in {self.folder} misses {', '.join(missing)}; nothing was replaced", path=self.folder
                )
            return list(self.names)
        return sorted(p.name for p in self._staging.iterdir() if p.is_file() and p.name != MARKER)

    def _commit(self) -> None:
        names = self._staged_names()
        moves = [(self._staging / n, self.folder / n) for n in names]
        if self.command is not None:
            # The old set's files that the new one lacks (a study slice no longer asked for) go too.
            kept = self._previous_files() if self.resume else []
            write_json(self._staging / MARKER, self._marker([*names, *kept]))
            moves.append((self._staging / MARKER, self.folder / MARKER))
        moves += [(staged, destination) for destination, staged in self._extra_staged.items()]
        obsolete = [] if self.resume else [self.folder / f for f in self._previous_files() if f not in names]
        # Re-check now: a folder may have appeared at a destination since the set was opened.
        for _, destination in moves:
            if destination.is_dir():
                raise OutputError(f"cannot write {destination}: a folder of that name is in the way; nothing was replaced", path=destination)
        _replace_all(moves, [p for p in obsolete if os.path.isfile(p) and p.parent == self.folder])
        self._wrote_marker = False  # the commit wrote it again: it stays
        self._extra_staged = {}
        self._committed = names
        _fsync_directory(self.folder)
        self._created = []  # they now hold the set
        self._discard()

    def _discard(self) -> None:
        """Remove staged files and folders this set created; release the lock. Never raises."""
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)
            self._staging = None
        for staged in self._extra_staged.values():
            _remove_quietly(staged)
        self._extra_staged = {}
        if self._wrote_marker:
            # A resumable set that failed before writing anything leaves no claim on the folder.
            with contextlib.suppress(OSError):
                if [p.name for p in self.folder.iterdir()] == [MARKER]:
                    os.unlink(self.folder / MARKER)
            self._wrote_marker = False
        for folder in reversed(self._created):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if still empty: never a folder another run has filled
        self._created = []
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing releases the flock
            self._lock_fd = None


def _aside(path: Path) -> Path:
    """A free hidden name beside ``path`` to park its old content during a commit."""
    return path.with_name(f".{path.name}.{secrets.token_hex(4)}.old.tmp")


def _replace_all(moves: Sequence[tuple[Path, Path]], obsolete: Sequence[Path]) -> None:
    """Move each staged file over its destination and remove ``obsolete``, all or nothing.

    Each old file is first renamed aside (same folder, so same file system);
    when any rename fails, every step done is undone in reverse order, so the
    old files are back under their names, byte-identical (the very inodes).

    Raises:
        OutputError: a rename failed; the previous files are restored.
    """
    undo: list[tuple[Path, Path]] = []  # (from, to) renames that reverse each step
    parked: list[Path] = []
    try:
        for source, destination in [*moves, *((None, p) for p in obsolete)]:
            if os.path.lexists(destination):
                if os.path.isdir(destination) and not os.path.islink(destination):
                    raise IsADirectoryError(21, "a folder of that name is in the way", str(destination))
                old = _aside(destination)
                os.rename(destination, old)
                undo.append((old, destination))
                parked.append(old)
            if source is not None:
                os.replace(source, destination)
                undo.append((destination, source))
    except BaseException as error:  # an interrupt too: never leave half a set
        for origin, target in reversed(undo):
            with contextlib.suppress(OSError):
                os.replace(origin, target)
        if not isinstance(error, OSError):
            raise
        where = getattr(error, "filename", None) or (moves[0][1] if moves else "")
        raise OutputError(
            f"cannot write {where}: {_reason(error)}; the previous outputs were put back unchanged", path=Path(str(where))
        ) from None
    for old in parked:
        _remove_quietly(old)


def _remove_stale(folder: Path) -> None:
    """Remove what a killed set left in ``folder``: staging folders and parked or temporary files.

    Called under the folder's lock, so no living set owns them.
    """
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for entry in entries:
        if entry.name.startswith(STALE_PREFIXES) and entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path, ignore_errors=True)
        elif entry.name.startswith(".") and entry.name.endswith(".tmp") and entry.is_file(follow_symlinks=False):
            _remove_quietly(Path(entry.path))


def _nearest_existing(folder: Path) -> Path:
    """The folder itself or its nearest existing ancestor."""
    path = folder.absolute()
    while not os.path.lexists(path) and path != path.parent:
        path = path.parent
    return path


def _check_folder_destination(folder: Path, names: Sequence[str], needed_bytes: int) -> None:
    """Raise an OutputError now for anything that would make writing ``names`` into ``folder`` fail later."""
    existing = _nearest_existing(folder)
    if not existing.is_dir():
        where = "" if existing == folder.absolute() else f" (for {folder})"
        raise OutputError(f"cannot write into {folder}: {existing} is not a folder{where}", path=folder)
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into {folder}: no write permission on {existing}", path=folder)
    for name in names:
        target = folder / name
        if target.is_dir():
            raise OutputError(f"cannot write {target}: a folder of that name is in the way", path=target)
    if needed_bytes > 0:
        info = os.statvfs(existing)
        free = info.f_bavail * info.f_frsize
        if free < needed_bytes:
            raise OutputError(
                f"cannot write into {folder}: the outputs need about {needed_bytes / 1e6:.3g} MB and only "
                f"{free / 1e6:.3g} MB are free",
                path=folder,
            )


def _make_folders(folder: Path) -> list[Path]:
    """Create ``folder`` and missing parents; return the ones created, outermost first."""
    missing = []
    path = folder.absolute()
    while not path.exists():
        missing.append(path)
        path = path.parent
    created = []
    for path in reversed(missing):
        try:
            path.mkdir()
        except FileExistsError:
            continue  # another process made it meanwhile: not ours to remove
        except OSError as error:
            raise OutputError(f"cannot create folder {path}: {_reason(error)}", path=path) from None
        created.append(path)
    return created


def _lock(folder: Path) -> int:
    """Hold an exclusive flock on the folder itself; return its descriptor."""
    import fcntl

    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise OutputError(
            f"another run is writing into {folder}; wait for it to finish or pick another output folder", path=folder
        ) from None
    return fd

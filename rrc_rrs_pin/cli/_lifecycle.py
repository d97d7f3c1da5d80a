"""What every command promises about its end: one line per error, and exit codes that say why.

- a library error (ClosedLoopError): one line on stderr, exit 2;
- Ctrl-C: exit 130; SIGTERM and SIGHUP: exit 128 + the signal's number; in
  both cases after every ``with`` block has cleaned up (the signals are
  turned into a BaseException that unwinds, as Ctrl-C does);
- a closed or full standard output (``| head``, ``> /dev/full``): one line on
  stderr, exit 2, and no "Exception ignored" at the interpreter's exit.

Used by ``run``, ``gains`` and ``study``, so that the three keep one contract.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Callable, Iterator

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived: unwind, so that every cleanup runs (a BaseException, like Ctrl-C)."""

    signum: int

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum, frame) -> None:
    raise Terminated(signum)


def install_signal_handlers() -> None:
    """Turn SIGTERM and SIGHUP into :class:`Terminated` in this process."""
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, _raise_terminated)


def terminated_exit(prog: str, terminated: Terminated) -> int:
    """Print the one line of a stop by signal and return 128 + its number."""
    print(f"{prog}: stopped by signal {signal.Signals(terminated.signum).name}", file=sys.stderr)
    return 128 + terminated.signum


class StdoutError(OSError):
    """Writing to the standard output failed: it was closed (EPIPE) or its device is full (ENOSPC)."""


class _GuardedStream:
    """The standard output, with its write and flush failures turned into :class:`StdoutError`.

    Without it, an OSError from a print looks like any other OSError, and one
    from the flush at exit becomes "Exception ignored ..." and exit code 120.
    """

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except OSError as error:
            raise StdoutError(error.errno, error.strerror) from None

    def flush(self):
        try:
            return self._stream.flush()
        except OSError as error:
            raise StdoutError(error.errno, error.strerror) from None

    def __getattr__(self, name):
        return getattr(self._stream, name)


def guard_stdout() -> None:
    """Route sys.stdout through :class:`_GuardedStream` (once)."""
    if not isinstance(sys.stdout, _GuardedStream):
        sys.stdout = _GuardedStream(sys.stdout)


def silence_stdout() -> None:
    """Point the standard output at /dev/null, so that the flush at exit cannot fail again."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def stdout_exit(prog: str, error: OSError) -> int:
    """The one line of a standard output that cannot be written; returns exit code 2."""
    silence_stdout()
    import errno

    reason = "it was closed" if error.errno == errno.EPIPE else (error.strerror or str(error))
    print(f"{prog}: error: cannot write to the standard output: {reason}", file=sys.stderr)
    return EXIT_ERROR


def ignore_further_interrupts() -> None:
    """From now on, ignore Ctrl-C: the command is stopping, and a second Ctrl-C (or the terminal's repeat) must
    not cut its cleanup short (the server's shutdown) or kill it at the interpreter's exit, which loses its output."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def quiet_interrupts() -> Iterator[None]:
    """Ignore Ctrl-C for the duration, e.g. while worker processes are spawned.

    A child started meanwhile inherits the ignored SIGINT (Python installs its
    own handler only where SIGINT was not ignored), so that Ctrl-C at the
    terminal, which reaches the whole process group, stops this process and
    lets it shut the workers down, instead of each worker printing its own
    traceback.
    """
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def run_command(prog: str, body: Callable[[], int], interrupted: str = "nothing was written") -> int:
    """Run ``body`` under the contract of the module docstring; return its exit code.

    Args:
        prog: the command's name, prefixing every line.
        body: does the work; returns the exit code; raises ClosedLoopError on bad input.
        interrupted: what the Ctrl-C line says was left, e.g. "nothing was written".
    """
    from ..errors import ClosedLoopError

    install_signal_handlers()
    guard_stdout()
    try:
        code = body()
        sys.stdout.flush()  # here, where a failure is handled, rather than at the interpreter's exit
        return code
    except ClosedLoopError as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    except StdoutError as error:
        return stdout_exit(prog, error)
    except KeyboardInterrupt:
        ignore_further_interrupts()
        print(f"{prog}: interrupted; {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated as terminated:
        return terminated_exit(prog, terminated)

"""The meshcat server process: launched, bound where asked, and tied to its parent's life.

The parent (:func:`start_server`) runs this file as a script,
``python _server.py HOST PORT ZMQ_URL WATCHDOG_FD``, which imports meshcat but
not the toolkit (nor Pinocchio), so the server starts quickly. The child

- serves the page over HTTP on HOST only (tornado's ``listen(port,
  address=HOST)``; meshcat's own bridge listens on every interface whatever
  it prints), 127.0.0.1 unless the caller asks otherwise;
- takes commands over zmq on 127.0.0.1 only, whatever HOST is: only this
  machine drives the scene;
- announces ``zmq_url=`` and ``web_url=`` on stdout, then sends stdout to
  stderr so that later chatter cannot fill a pipe nobody reads;
- dies with its parent: on Linux the kernel sends it SIGKILL when the parent
  dies (``prctl(PR_SET_PDEATHSIG)``, set before ``exec``), and on every
  platform a watchdog thread exits when the pipe WATCHDOG_FD reaches end of
  file, which happens when the parent closes it (:func:`stop_server`) or
  dies, however it dies.

It runs in its own session, so a Ctrl-C in the terminal reaches only the
parent, which then stops it.
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from urllib.parse import urlparse

if __package__:  # imported by the parent; the child, run as a script, needs neither
    from .._checks import listen_address
    from ..errors import ParameterError, ViewerError

SERVER_START_TIMEOUT = 20.0
"""How long to wait for the meshcat server to announce its URLs [s]."""

SERVER_STOP_TIMEOUT = 2.0
"""How long a server may take to exit after its watchdog pipe closes, before it is killed [s]."""

_PR_SET_PDEATHSIG = 1
"""prctl option: the signal the kernel sends this process when its parent dies (linux/prctl.h)."""


@dataclass
class ServerProcess:
    """A running meshcat server.

    Attributes:
        process: the child process.
        log: its stderr, a temporary file.
        watchdog: the write end of the watchdog pipe; closing it stops the server.
        zmq_url: the zmq URL it takes commands on.
        web_url: the page's URL.
    """

    process: subprocess.Popen
    log: object
    watchdog: int | None
    zmq_url: str
    web_url: str


def _die_with_parent() -> None:
    """In the child before exec: ask Linux for SIGKILL when the parent dies (no-op elsewhere)."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def _port_in_use(host: str, port: int) -> bool:
    """Whether binding (host, port) fails with EADDRINUSE, as the server's bind would."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        # Tornado and zmq set SO_REUSEADDR too; without it a socket in
        # TIME_WAIT would look busy here but not to the server.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return True
            raise ViewerError(f"cannot bind {host}:{port}: {exc.strerror}") from exc
    return False


def _zmq_tcp_host_port(zmq_url: str) -> tuple[str, int] | None:
    parsed = urlparse(zmq_url)
    if parsed.scheme != "tcp":
        return None
    if parsed.port is None:
        raise ParameterError(f"zmq_url {zmq_url!r} has no port; expected e.g. 'tcp://127.0.0.1:6001'")
    return parsed.hostname or "127.0.0.1", parsed.port


def checked_host(host) -> str:
    """Return ``host`` if it is a unicast IP address this machine can listen on (see _checks.listen_address)."""
    return listen_address(host, "host")


def start_server(port: int | None, zmq_url: str | None, host: str = "127.0.0.1") -> ServerProcess:
    """Launch the server and wait for its URLs.

    Args:
        port: HTTP port, or None for the first free one from 7000.
        zmq_url: zmq URL, or None for the first free loopback port from 6000.
        host: the address the page listens on.

    Raises:
        ParameterError: a bad port, zmq URL or host.
        ViewerError: the port is taken (``.port`` says which), or the server did not start.
    """
    host = checked_host(host)
    if port is not None:
        if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
            raise ParameterError(f"HTTP port {port!r} must be an integer in 1..65535")
        if _port_in_use(host, port):
            raise ViewerError(f"HTTP port {port} is already in use; pass another port, or port=None to pick a free one", port=port)
    if zmq_url is not None:
        host_port = _zmq_tcp_host_port(zmq_url)
        if host_port is not None and _port_in_use(*host_port):
            raise ViewerError(f"zmq port {host_port[1]} of {zmq_url} is already in use; pass another zmq_url or None")

    log = tempfile.TemporaryFile()
    watch_read, watch_write = os.pipe()
    try:
        proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), host, "" if port is None else str(port), zmq_url or "", str(watch_read)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=log,
            pass_fds=(watch_read,),
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
    finally:
        os.close(watch_read)
    server = ServerProcess(proc, log, watch_write, "", "")
    try:
        announced = _read_announcement(proc, log, port, zmq_url)
    except BaseException:
        stop_server(server)
        raise
    proc.stdout.close()
    server.zmq_url, server.web_url = announced["zmq_url"], announced["web_url"]
    return server


def _read_announcement(proc: subprocess.Popen, log, port, zmq_url) -> dict[str, str]:
    announced: dict[str, str] = {}
    buffer = b""
    deadline = time.monotonic() + SERVER_START_TIMEOUT
    fd = proc.stdout.fileno()
    while len(announced) < 2:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise ViewerError(f"the meshcat server did not start within {SERVER_START_TIMEOUT:g} s")
        ready, _, _ = select.select([fd], [], [], min(remaining, 0.2))
        chunk = os.read(fd, 4096) if ready else b""
        if ready and not chunk:
            proc.wait(timeout=5)
            raise _server_failure(proc.returncode, log, port, zmq_url)
        buffer += chunk
        *lines, buffer = buffer.split(b"\n")
        for line in lines:
            key, _, value = line.decode("utf-8", "replace").strip().partition("=")
            if key in ("zmq_url", "web_url"):
                announced[key] = value
    return announced


def _server_failure(code: int | None, log, port: int | None, zmq_url: str | None) -> ViewerError:
    log.seek(0)
    lines = [ln.strip() for ln in log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    last = lines[-1] if lines else "no output"
    if "Address already in use" in last or "EADDRINUSE" in last:
        if port is not None:
            return ViewerError(f"HTTP port {port} is already in use; pass another port, or port=None to pick a free one", port=port)
        return ViewerError(f"zmq address {zmq_url} is already in use; pass another zmq_url or None")
    return ViewerError(f"the meshcat server exited with code {code}: {last}")


def stop_server(server: ServerProcess) -> None:
    """Stop the server: close its watchdog pipe, give it a moment, then kill it; reap it. Idempotent."""
    proc = server.process
    if server.watchdog is not None:
        with contextlib.suppress(OSError):
            os.close(server.watchdog)
        server.watchdog = None
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=SERVER_STOP_TIMEOUT)
    if proc.poll() is None:
        proc.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=5)
    if proc.stdout is not None and not proc.stdout.closed:
        proc.stdout.close()
    with contextlib.suppress(Exception):
        server.log.close()


# ------------------------------------------------------------------ the child


def _display_host(host: str) -> str:
    """The host part of the printed URL: loopback for a wildcard address, brackets for IPv6."""
    address = ipaddress.ip_address(host)
    if address.is_unspecified:
        return "127.0.0.1" if address.version == 4 else "[::1]"
    return f"[{host}]" if address.version == 6 else host


def _watch(fd: int) -> None:
    """Exit the process once the parent's end of the watchdog pipe is closed."""
    while True:
        try:
            if not os.read(fd, 1):
                break
        except InterruptedError:
            continue
        except OSError:
            break
    os._exit(0)


def _serve(host: str, port: int | None, zmq_url: str | None, watchdog_fd: int) -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # meshcat 0.3.2 imports zmq.eventloop.ioloop
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

    threading.Thread(target=_watch, args=(watchdog_fd,), daemon=True).start()

    class Bridge(ZMQWebSocketBridge):
        """meshcat's bridge with its HTTP server on ``host`` and its zmq socket on loopback."""

        def make_app(self):
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kwargs: listen(port, address=host, **kwargs)
            return app

    # host="127.0.0.1" here is the zmq address; the page's address is Bridge.make_app's.
    bridge = Bridge(zmq_url=zmq_url, host="127.0.0.1", port=port)
    bridge.web_url = f"http://{_display_host(host)}:{bridge.fileserver_port}/static/"
    print("zmq_url=" + bridge.zmq_url, flush=True)
    print("web_url=" + bridge.web_url, flush=True)
    os.dup2(2, 1)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    _host, _port, _zmq, _fd = sys.argv[1:5]
    _serve(_host, int(_port) if _port else None, _zmq or None, int(_fd))

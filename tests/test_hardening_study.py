"""The study command on its cluster: loopback sockets only, quiet workers on Ctrl-C and SIGTERM, one-line
messages for a missing extra, and an executor that starts the cluster only for work that pays for it."""

from __future__ import annotations

import contextlib
import ipaddress
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rrc_rrs_pin.study import AutoExecutor

ROOT = Path(__file__).resolve().parent.parent
SWEEP = ROOT / "rrc_rrs_pin" / "configs" / "studies" / "sweep.toml"


# --------------------------------------------------------------------------- sockets from /proc


def process_tree(pid: int) -> list[int]:
    """``pid`` and every descendant, from /proc/<pid>/task/*/children."""
    found, todo = [], [pid]
    while todo:
        current = todo.pop()
        found.append(current)
        with contextlib.suppress(OSError):
            for task in os.listdir(f"/proc/{current}/task"):
                with open(f"/proc/{current}/task/{task}/children") as handle:
                    todo += [int(c) for c in handle.read().split()]
    return found


def _socket_inodes(pids) -> set[int]:
    inodes = set()
    for pid in pids:
        with contextlib.suppress(OSError):
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                    if target.startswith("socket:["):
                        inodes.add(int(target[8:-1]))
    return inodes


def _address(text: str, v6: bool) -> tuple[str, int]:
    host, port = text.split(":")
    raw = bytes.fromhex(host)
    if v6:  # four little-endian 32-bit words
        raw = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
        return socket.inet_ntop(socket.AF_INET6, raw), int(port, 16)
    return socket.inet_ntop(socket.AF_INET, raw[::-1]), int(port, 16)


def listening_sockets(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket in LISTEN state held by ``pid`` or its descendants."""
    inodes = _socket_inodes(process_tree(pid))
    found = []
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        with contextlib.suppress(OSError), open(table) as handle:
            for line in handle.read().splitlines()[1:]:
                fields = line.split()
                if fields[3] == "0A" and int(fields[9]) in inodes:  # 0A: TCP_LISTEN
                    found.append(_address(fields[1], v6))
    return found


def test_the_socket_reader_sees_a_wildcard_listener():
    """The reader itself: a socket bound on 0.0.0.0 in this process is found, and is not loopback."""
    with socket.socket() as server:
        server.bind(("0.0.0.0", 0))
        server.listen()
        port = server.getsockname()[1]
        assert ("0.0.0.0", port) in listening_sockets(os.getpid())


def _start_study(tmp_path, *args):
    return subprocess.Popen(
        [sys.executable, "-m", "rrc_rrs_pin", "study", *map(str, args)], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, start_new_session=True,
    )  # fmt: skip


def _wait_for_cluster(process, count: int, timeout: float = 90.0) -> list[tuple[str, int]]:
    """The listening sockets once the study's tree holds at least ``count`` of them (scheduler, dashboard, worker)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            pytest.fail(f"the study ended before its cluster was up: {process.communicate()[1]}")
        found = listening_sockets(process.pid)
        if len(found) >= count:
            return found
        time.sleep(0.2)
    process.kill()
    pytest.fail("the study's cluster did not come up")


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_study_on_its_cluster_listens_on_loopback_only_and_stops_quietly(tmp_path, signum, code):
    """Every socket of the study and its workers is on 127.0.0.1; Ctrl-C (to the whole group, as a terminal
    sends it) exits 130, SIGTERM exits 143, each with one line and no worker's traceback; the sweep's folder
    keeps what it finished and resumes."""
    out = tmp_path / "sweep"
    process = _start_study(tmp_path, "sweep", "--config", SWEEP, "--out", out, "--workers", "1", "--quiet")
    sockets = _wait_for_cluster(process, count=4)
    time.sleep(1.0)
    sockets = listening_sockets(process.pid) or sockets
    try:
        assert all(ipaddress.ip_address(host).is_loopback for host, _ in sockets), sockets
    finally:
        if signum == signal.SIGINT:
            os.killpg(process.pid, signum)
        else:
            os.kill(process.pid, signum)
        _, err = process.communicate(timeout=90)
    assert process.returncode == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert (out / ".rrc-rrs-pin-set.json").is_file()  # the folder is the sweep's, so a re-run resumes there


@pytest.mark.parametrize("module", ["dask", "distributed"])
def test_a_missing_study_dependency_is_named_with_the_extra(module):
    """scipy present, dask (or distributed) missing: one line naming it and the extra, exit 2."""
    code = (
        f"import runpy, sys; sys.modules[{module!r}] = None; "
        f"sys.argv = ['study', 'sweep', '--config', {str(SWEEP)!r}, '--out', '/nonexistent/never'];"
        "runpy.run_module('rrc_rrs_pin.study', run_name='__main__')"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert f"no module named {module!r}" in lines[0] and "pip install 'rrc_rrs_pin[study]'" in lines[0]


# --------------------------------------------------------------------------- the default executor


def test_the_default_executor_stays_in_this_process_for_small_batches():
    """Below the threshold nothing starts: every result comes back in order, from this process."""
    with contextlib.ExitStack() as stack:
        auto = AutoExecutor(stack, threshold=1e9)
        assert list(auto.map_unordered(math.sqrt, [1.0, 4.0, 9.0, 16.0])) == [(0, 1.0), (1, 2.0), (2, 3.0), (3, 4.0)]
        assert auto.map(math.sqrt, [16.0, 25.0]) == [4.0, 5.0]
        assert auto.workers == 0 and auto.started_after is None


def test_the_default_executor_never_starts_a_cluster_on_one_core(monkeypatch):
    """One core: a cluster cannot be faster, whatever the estimate."""
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    with contextlib.ExitStack() as stack:
        auto = AutoExecutor(stack, threshold=0.0)
        assert auto.map(math.sqrt, [1.0, 4.0, 9.0]) == [1.0, 2.0, 3.0]
        assert auto.workers == 0


def test_the_default_executor_starts_its_cluster_when_the_rest_is_worth_it():
    """Threshold 0: the two timed items run here, the rest on a loopback LocalCluster, results unchanged."""
    with contextlib.ExitStack() as stack:
        auto = AutoExecutor(stack, threshold=0.0)
        results = dict(auto.map_unordered(math.sqrt, [1.0, 4.0, 9.0, 16.0, 25.0]))
        assert results == {0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0, 4: 5.0}
        assert auto.workers >= 1 and auto.started_after is not None
        assert auto.map(math.sqrt, [36.0, 49.0]) == [6.0, 7.0]  # later batches go to the cluster at once
        assert all(ipaddress.ip_address(h).is_loopback for h, _ in listening_sockets(os.getpid()))

"""The CLI as a subprocess under failures and signals: all-or-nothing outputs, the lock, and the server's life.

Every test drives ``python -m rrc_rrs_pin.run`` and checks its exit code, its
one stderr line, the files it leaves (byte for byte) and, for the meshcat
server, the listening sockets (read from /proc/net) after the signal.
"""

from __future__ import annotations

import fcntl
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rrc_rrs_pin.outputs import MARKER

REPO = Path(__file__).resolve().parents[1]
SHORT_RUN = "[trajectory]\nT1 = 3.0\n[run]\nsamples = 301\n"
"""A quick run: 301 samples of a 3 s cycloid."""
LONG_RUN = "[run]\nsamples = 1000000\n"
"""A run long enough (tens of seconds) to be interrupted while it computes."""
STAGING_TIMEOUT = 60.0  # [s]: until a long run has started writing its CSV
SERVER_TIMEOUT = 90.0  # [s]: until the CLI prints its meshcat URL
EXIT_TIMEOUT = 30.0  # [s]: until the CLI exits after a signal
SOCKET_TIMEOUT = 10.0  # [s]: until an orphaned server would be gone (PDEATHSIG or its watchdog)


def cli(*args, cwd=REPO, preexec_fn=None, **kwargs) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "rrc_rrs_pin.run", *map(str, args)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd, preexec_fn=preexec_fn, **kwargs,
    )  # fmt: skip


def finish(process: subprocess.Popen, timeout: float = 300) -> tuple[int, str, str]:
    stdout, stderr = process.communicate(timeout=timeout)
    return process.returncode, stdout, stderr


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every entry of a folder, hidden ones included, with its bytes."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def one_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.fixture(scope="module")
def previous(tmp_path_factory) -> Path:
    """A complete output set from an earlier quick run."""
    root = tmp_path_factory.mktemp("previous")
    (root / "short.toml").write_text(SHORT_RUN)
    code, _, stderr = finish(cli("--no-viz", "--quiet", "--config", root / "short.toml", "--out", root / "out"))
    assert code == 0, stderr
    return root / "out"


@pytest.fixture
def out(previous, tmp_path) -> Path:
    """A copy of the previous set, to be overwritten (or not) by the test's run."""
    return Path(shutil.copytree(previous, tmp_path / "out"))


@pytest.fixture
def other_config(tmp_path) -> Path:
    """A run whose outputs differ from the previous set's in every file."""
    path = tmp_path / "other.toml"
    path.write_text(SHORT_RUN + "[parameters]\nm0 = 9.0\n")
    return path


def test_a_second_run_replaces_the_whole_set(out, other_config):
    """A successful run replaces every file of the set, and leaves no hidden file."""
    before = snapshot(out)
    code, stdout, stderr = finish(cli("--no-viz", "--quiet", "--config", other_config, "--out", out))
    assert code == 0, stderr
    after = snapshot(out)
    assert set(after) == set(before)
    assert MARKER in before and after[MARKER] == before[MARKER], "the owner marker stays the run's"
    assert all(after[name] != before[name] for name in before if name.endswith((".csv", ".json")) and name != MARKER)
    assert stdout.count("wrote ") == len(before) - 1


def _file_size_limit(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_a_write_failing_partway_leaves_the_previous_set_byte_identical(out, other_config):
    """A file-size limit that breaks the CSV midway (as a full disk would): exit 2, one line, old set intact."""
    before = snapshot(out)
    csv_size = len(before["trajectory.csv"])
    process = cli("--no-viz", "--quiet", "--config", other_config, "--out", out, preexec_fn=_file_size_limit(csv_size // 2))
    code, _, stderr = finish(process)
    assert code == 2
    line = one_line(stderr)
    assert str(out) in line and "File too large" in line
    assert snapshot(out) == before


def test_a_folder_in_place_of_a_figure_is_refused_before_any_work(out, other_config):
    """A folder named fig5_torque.png in --out: exit 2 naming it, and no file of the set changes."""
    (out / "fig5_torque.png").unlink()
    (out / "fig5_torque.png").mkdir()
    before = snapshot_names_and_files(out)
    code, _, stderr = finish(cli("--no-viz", "--config", other_config, "--out", out))
    assert code == 2
    assert "fig5_torque.png" in one_line(stderr) and "folder" in one_line(stderr)
    assert snapshot_names_and_files(out) == before


def snapshot_names_and_files(folder: Path) -> dict[str, bytes | None]:
    return {p.name: (p.read_bytes() if p.is_file() else None) for p in sorted(folder.iterdir())}


def test_a_failing_html_destination_is_found_before_any_work(tmp_path, other_config):
    """--html under a regular file: exit 2 naming it, and --out is not even created."""
    (tmp_path / "blocker").write_text("x")
    html = tmp_path / "blocker" / "animation.html"
    code, stdout, stderr = finish(cli("--no-viz", "--config", other_config, "--out", tmp_path / "new", "--html", html))
    assert code == 2
    assert str(tmp_path / "blocker") in one_line(stderr) and "not a folder" in one_line(stderr)
    assert not (tmp_path / "new").exists() and stdout == ""


def test_a_locked_output_folder_fails_with_one_line(out, other_config):
    """While another run holds --out's lock, a run into it exits 2 with one line and changes nothing."""
    before = snapshot(out)
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        code, _, stderr = finish(cli("--no-viz", "--config", other_config, "--out", out))
    finally:
        os.close(fd)
    assert code == 2
    assert "another run is writing into" in one_line(stderr) and str(out) in one_line(stderr)
    assert snapshot(out) == before


def test_two_concurrent_runs_do_not_interleave(out, other_config, tmp_path):
    """Two runs into one --out: one writes the whole set, the other fails at once with the lock's line."""
    (tmp_path / "long.toml").write_text(LONG_RUN)
    first = cli("--no-viz", "--quiet", "--config", tmp_path / "long.toml", "--out", out)
    wait_for_staging(out)
    code, _, stderr = finish(cli("--no-viz", "--config", other_config, "--out", out))
    first.send_signal(signal.SIGTERM)
    finish(first)
    assert code == 2 and "another run is writing into" in one_line(stderr)


def wait_for_staging(folder: Path) -> Path:
    """Wait until a run has started streaming its CSV into a staging folder inside ``folder``."""
    deadline = time.monotonic() + STAGING_TIMEOUT
    while time.monotonic() < deadline:
        for staging in folder.glob(".staging-*") if folder.exists() else []:
            csv = staging / "trajectory.csv"
            if csv.exists() and csv.stat().st_size > 100_000:
                return staging
        time.sleep(0.05)
    pytest.fail(f"no staging folder with a CSV appeared in {folder}")


@pytest.mark.parametrize(
    "signum, code, words",
    [
        (signal.SIGINT, 130, "interrupted; nothing was written"),
        (signal.SIGTERM, 128 + signal.SIGTERM, "stopped by signal SIGTERM"),
        (signal.SIGHUP, 128 + signal.SIGHUP, "stopped by signal SIGHUP"),
    ],
    ids=["SIGINT", "SIGTERM", "SIGHUP"],
)
def test_a_signal_during_the_computation_leaves_the_previous_set_and_no_temporary(out, tmp_path, signum, code, words):
    """Ctrl-C, SIGTERM or SIGHUP while the CSV streams: the exit code, one line, and the old set byte-identical."""
    before = snapshot(out)
    (tmp_path / "long.toml").write_text(LONG_RUN)
    process = cli("--no-viz", "--quiet", "--config", tmp_path / "long.toml", "--out", out)
    wait_for_staging(out)
    process.send_signal(signum)
    returncode, _, stderr = finish(process, EXIT_TIMEOUT)
    assert returncode == code
    assert words in one_line(stderr)
    assert snapshot(out) == before


def test_an_interrupted_first_run_leaves_no_folder(tmp_path):
    """SIGTERM during the first run into a new --out removes the folder it created."""
    (tmp_path / "long.toml").write_text(LONG_RUN)
    out = tmp_path / "new" / "out"
    process = cli("--no-viz", "--quiet", "--config", tmp_path / "long.toml", "--out", out)
    wait_for_staging(out)
    process.send_signal(signal.SIGTERM)
    assert finish(process, EXIT_TIMEOUT)[0] == 128 + signal.SIGTERM
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]


# --------------------------------------------------------------------------- the server


def listening(port: int) -> set[str]:
    """The local addresses (hex, as in /proc/net/tcp{,6}) with a socket listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as handle:
            for line in handle.readlines()[1:]:
                fields = line.split()
                address, hex_port = fields[1].split(":")
                if fields[3] == "0A" and int(hex_port, 16) == port:
                    found.add(address)
    return found


LOOPBACK_V4 = "0100007F"  # 127.0.0.1 in /proc/net/tcp's byte order
ANY_V4 = "00000000"


def serving_cli(tmp_path: Path, *flags) -> tuple[subprocess.Popen, int, int, str]:
    """Start the CLI serving a quick run; return (process, HTTP port, server pid, its meshcat line)."""
    (tmp_path / "short.toml").write_text(SHORT_RUN)
    process = cli("--quiet", "--config", tmp_path / "short.toml", "--out", tmp_path / "out", *flags)
    deadline = time.monotonic() + SERVER_TIMEOUT
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line:
            break
        if line.startswith("meshcat: "):
            port = int(line.split()[1].rsplit(":", 1)[1].split("/")[0])
            children = Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()
            assert len(children) == 1, children
            return process, port, int(children[0]), line
    process.kill()
    pytest.fail(f"the CLI printed no meshcat URL: {process.stderr.read()}")


def alive(pid: int) -> bool:
    """Whether a process exists and is not a zombie."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in status


@pytest.mark.parametrize(
    "signum, code",
    [(signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGKILL, -signal.SIGKILL)],
    ids=["SIGTERM", "SIGKILL"],
)
def test_the_server_listens_on_loopback_only_and_dies_with_the_cli(tmp_path, signum, code):
    """The page listens on 127.0.0.1 only; after SIGTERM (SIGHUP takes the same handler, tested above while
    computing) or even SIGKILL of the CLI, the server process is gone and nothing listens on its port.
    Ctrl-C while serving (exit 0, port free) is test_run_browser's test_ctrl_c_stops_the_server_and_exits_0."""
    process, port, server, line = serving_cli(tmp_path)
    try:
        assert listening(port) == {LOOPBACK_V4} and "http://127.0.0.1:" in line
        process.send_signal(signum)
        returncode, _, stderr = finish(process, EXIT_TIMEOUT)
    finally:
        if process.poll() is None:
            process.kill()
    assert returncode == code, stderr
    deadline = time.monotonic() + SOCKET_TIMEOUT
    while (alive(server) or listening(port)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(server) and listening(port) == set()
    if signum != signal.SIGKILL:
        assert "Traceback" not in stderr


def test_host_exposes_the_page_deliberately(tmp_path):
    """--host 0.0.0.0 listens on every IPv4 interface, and the CLI says the page is reachable from the network."""
    process, port, server, line = serving_cli(tmp_path, "--host", "0.0.0.0")
    try:
        assert listening(port) == {ANY_V4}
        assert "reachable from the network" in line
    finally:
        process.send_signal(signal.SIGINT)
        finish(process, EXIT_TIMEOUT)
    assert not listening(port)


def test_a_second_ctrl_c_while_stopping_is_no_traceback(tmp_path):
    """Ctrl-C held while serving (the later ones land while the server stops): "stopped", exit 0, no traceback."""
    process, port, server, line = serving_cli(tmp_path)
    try:
        for pause in (0.01, 0.02, 0.04, 0.08, 0.0):  # a held key: the later ones land during the stop and the exit
            process.send_signal(signal.SIGINT)
            time.sleep(pause)
        returncode, stdout, stderr = finish(process, EXIT_TIMEOUT)
    finally:
        if process.poll() is None:
            process.kill()
    assert returncode == 0 and "stopped" in stdout, (returncode, stderr)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    deadline = time.monotonic() + SOCKET_TIMEOUT
    while (alive(server) or listening(port)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(server) and listening(port) == set()
